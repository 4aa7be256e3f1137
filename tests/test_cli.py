"""The console script: every subcommand is reachable, and building the parser stays cheap."""

from __future__ import annotations

import subprocess
import sys

from goatd import cli


def test_every_command_has_a_parser() -> None:
    parser = cli.build_parser()
    for words, _module, _help in cli.COMMANDS:
        args = parser.parse_args([*words, *_required(words)])
        assert callable(args._run), words


def _required(words: tuple[str, ...]) -> list[str]:
    # The smallest argument list each command accepts, so parsing succeeds without running anything.
    if words == ("check-config",):
        return ["config/goatd.yaml"]
    if words[0] == "probe":
        return ["--port", "/dev/null"]
    return []


def test_parser_does_not_import_heavy_packages() -> None:
    heavy = "{'torch', 'zenoh', 'serial', 'dynamixel_sdk', 'numpy'}"
    code = f"import sys; from goatd import cli; cli.build_parser(); print(sorted({heavy} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, check=True)
    assert out.stdout.strip() == "[]"


def test_help_lists_the_commands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "goatd", "--help"], capture_output=True, text=True, timeout=30, check=True
    )
    for name in ("check-config", "fake", "probe", "demo"):
        assert name in out.stdout
