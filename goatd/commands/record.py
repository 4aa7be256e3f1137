"""``goatd record``: everything the robot publishes on Zenoh, written as a robot log for the training pipeline:
MCAP (``--out run.mcap``: goatd's JSON topics and their ROS 2 messages, for Foxglove, PlotJuggler and ``ros2 bag``
too; goatd/base/formats/mcap_log.py) or JSON Lines (any other name; goatd/base/formats/robot_log.py).

Subscribes ``goat/<robot.id>/<topic>`` for each of ``--topics`` (default: the daemon's state, sensors and diag,
the commands cmd/vel, cmd/morph and cmd/reset, and the bench's mocap) and writes each message as a record of a
robot log (goatd/base/formats/robot_log.py): ``t`` is the message's own ``"t"`` when it has a finite one, else the
receive time. A message that is not a JSON object, or a "sensors" message that is not ``goatd.sensors/1``, is
counted as dropped for its topic with a warning on stderr; so is a message the writer could not keep up with.
Once subscribed it says so on stderr (``goatd record: recording ...``). SIGTERM, SIGINT or ``--seconds`` ends
it: the footer is written, and the last stdout line is a JSON summary: records and drops per topic, the path.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Final

from goatd.commands.arguments import CONFIG_SEARCH, find_config
from goatd.commands.signals import stop_event

# Here rather than in goatd.recorder, which imports zenoh and numpy: building the parser must not.
DEFAULT_TOPICS: Final = ("state", "sensors", "diag", "cmd/vel", "cmd/morph", "cmd/reset", "mocap")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help=f"robot id and the zenoh section (default: {CONFIG_SEARCH})")
    # Needed, but checked in run(): tests/test_cli.py parses every command with no arguments.
    parser.add_argument(
        "--out",
        help="file to write (required): .mcap for MCAP with the ROS 2 topics too (recommended), else a robot "
        "log in JSON Lines, .gz for gzip-compressed",
    )
    parser.add_argument("--seconds", type=float, help="stop after this many seconds (default: SIGINT or SIGTERM)")
    parser.add_argument(
        "--topics",
        default=",".join(DEFAULT_TOPICS),
        help=f"comma-separated key suffixes under goat/<robot.id>/ (default: {','.join(DEFAULT_TOPICS)})",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    from goatd.base import schema
    from goatd.base.formats.mcap_log import McapLogWriter
    from goatd.base.formats.robot_log import LogWriter, RobotLogWriter
    from goatd.base.revision import git_revision
    from goatd.daemon import config
    from goatd.recorder import Recorder, RecordError, parse_topics
    from goatd.ros.names import namespace_for
    from goatd.ros.topics import Translator
    from goatd.ros.types import types
    from goatd.zenoh_session import observer, open_session

    if args.out is None:
        print("goatd record: --out is required", file=sys.stderr)
        return 2
    cfg = config.load(find_config(args.config))
    try:
        topics = parse_topics(args.topics)
    except RecordError as exc:
        print(f"goatd record: --topics: {exc}", file=sys.stderr)
        return 2  # bad input, as for argparse's usage errors
    if args.seconds is not None and not args.seconds > 0.0:
        print("goatd record: --seconds must be > 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    # Checked before the session opens so that the refusal is quick; the writer's exclusive open still closes
    # the race with another process creating the file meanwhile.
    if out.exists() and not args.overwrite:
        print(f"goatd record: {out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2

    with stop_event() as stop:
        meta = {"config": schema.to_dict(cfg), "topics": list(topics), "recorder_revision": git_revision()}
        # The session first: if it cannot open, no empty log is left behind to block the next try.
        session = open_session(observer(cfg.zenoh))
        try:
            ros = Translator(
                types(cfg.bridge.distro),
                cfg.bridge.namespace or namespace_for(cfg.robot.id),
                cfg.robot.id,
                cfg.motors.wheels.radius_m,
            )
            try:
                writer: LogWriter
                if out.suffix == ".mcap":
                    writer = McapLogWriter(out, robot_id=cfg.robot.id, source="goatd record", meta=meta,
                                           overwrite=args.overwrite, json_prefix=f"{ros.namespace}/goatd/")  # fmt: skip
                else:
                    writer = RobotLogWriter(
                        out, robot_id=cfg.robot.id, source="goatd record", meta=meta, overwrite=args.overwrite
                    )
            except FileExistsError:
                print(f"goatd record: {out} exists; pass --overwrite to replace it", file=sys.stderr)
                return 2
            except OSError as exc:
                print(f"goatd record: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
                return 1
            recorder = Recorder(session, cfg.robot.id, topics, writer, ros=ros)
            try:
                recorder.start()
                keys = ", ".join(f"goat/{cfg.robot.id}/{t}" for t in topics)
                print(f"goatd record: recording {keys} to {out}", file=sys.stderr, flush=True)
                # Wake now and then to notice a writer thread that failed (a full disk) instead of recording nothing.
                deadline = None if args.seconds is None else time.monotonic() + args.seconds
                while recorder.alive():
                    left = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
                    if left <= 0.0 or stop.wait(left):
                        break
            finally:
                recorder.stop()
        finally:
            session.close()  # type: ignore[no-untyped-call]
    print(json.dumps(recorder.summary(), sort_keys=True), flush=True)
    return 0
