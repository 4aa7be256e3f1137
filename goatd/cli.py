"""The ``goatd`` console script: argument parsing and dispatch only.

Each subcommand lives in its own module under ``goatd.commands`` exposing ``add_arguments(parser)`` and
``run(args) -> int``, and optionally ``LOG_LEVEL``, its logging threshold without ``-v`` (WARNING if absent).
Every subcommand takes ``-v``; logging is set up once here, before dispatch (goatd/commands/logs.py), and a
command's fatal error is logged through it as its last line. Building the parser imports every command module, so
each keeps its heavy imports (torch, zenoh, the drivers' serial stacks) inside ``run``: ``goatd check-config``
never pays for them (tests/test_cli.py checks it).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from goatd import __version__
from goatd.base.errors import ConfigError, GoatdError
from goatd.commands import logs

# (words on the command line, module under goatd.commands, one-line help)
COMMANDS: tuple[tuple[tuple[str, ...], str, str], ...] = (
    (("check-config",), "check_config", "validate a config file and print it resolved, or its problems"),
    (("fake", "motors"), "fake_motors", "serve an emulated XM430-W350 bus on a pseudo-terminal"),
    (("fake", "imu"), "fake_imu", "serve an emulated Xsens MTi on a pseudo-terminal"),
    (("probe", "motors"), "probe_motors", "scan a Dynamixel bus and list every motor"),
    (("probe", "imu"), "probe_imu", "measure an MTi's sample rate and show its latest sample"),
    (("sim",), "sim", "the simulated robot in real time behind emulated motors and IMU on pseudo-terminals"),
    (("data",), "data", "generate simulated robot logs and motion-capture files for training and testing"),
    (("train",), "train", "train the belief-encoder estimator on a dataset and export its artefact"),
    (("record",), "record", "write the robot's Zenoh topics (state, sensors, diag, commands, mocap) to a robot log"),
    (("run",), "run", "the daemon: sensors to wheel commands every tick, telemetry and commands on Zenoh"),
    (("bridge",), "bridge", "goatd's topics for ROS 2 (rmw_zenoh) and Foxglove; the graph's cmd_vel to the robot"),
    (("sub",), "sub", "the Zenoh telemetry subscriber: a live view of state and diag, or --json lines"),
    (("keys",), "keys", "make the CA and certificates for Zenoh mutual TLS between the robot and its operators"),
    (("demo",), "demo", "the emulated robot driven through the real drivers, no hardware needed"),
    (("eval",), "eval", "score the estimator, the classical baseline and the ablation in the paper's Table I"),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="goatd", description="Onboard runtime of the GOAT robot.")
    parser.add_argument("--version", action="version", version=f"goatd {__version__}")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction[argparse.ArgumentParser]] = {}
    for words, module_name, help_text in COMMANDS:
        if len(words) == 1:
            sub = top.add_parser(words[0], help=help_text, description=help_text)
        else:
            if words[0] not in groups:
                group = top.add_parser(words[0], help=f"{words[0]} subcommands")
                groups[words[0]] = group.add_subparsers(dest="subcommand", required=True, metavar="WHAT")
            sub = groups[words[0]].add_parser(words[1], help=help_text, description=help_text)
        module = importlib.import_module(f"goatd.commands.{module_name}")
        log_level = getattr(module, "LOG_LEVEL", logging.WARNING)
        module.add_arguments(sub)
        sub.add_argument("-v", "--verbose", action="count", default=0, help=logs.verbose_help(log_level))
        sub.set_defaults(_run=module.run, _log_level=log_level)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logs.setup(args.verbose, default=args._log_level)
    try:
        code: int = args._run(args)
    except ConfigError as exc:
        logs.fatal(str(exc))
        return 2  # bad input, as for argparse's usage errors; the unit's RestartPreventExitStatus=2
    except GoatdError as exc:
        logs.fatal(str(exc))
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `goatd probe ... --json | head`: the reader left; say nothing more, and keep Python from complaining.
        sys.stderr.close()
        return 141
    except Exception as exc:
        # A bug: the traceback at error priority too, so that the journal's err view shows why the robot stopped.
        logs.fatal(f"internal error: {type(exc).__name__}: {exc}", exc_info=True)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
