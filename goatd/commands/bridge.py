"""``goatd bridge``: goatd's telemetry as ROS 2 topics over rmw_zenoh and as Foxglove channels, and the ROS
graph's ``cmd_vel`` forwarded to the robot (goatd/bridge/app.py says what goes where).

A process of its own, never inside the control tick: it joins goatd's Zenoh network as ``goatd sub`` does (the
config's ``zenoh:`` section, its ``observe`` endpoints on the robot), and the ROS graph as ``bridge:`` says.
Says on stderr what it serves once it is up, tells systemd READY=1, and on SIGTERM or SIGINT (or after
``--seconds``) takes everything down in reverse and prints a JSON summary on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from goatd.commands.arguments import CONFIG_SEARCH, find_config
from goatd.commands.signals import stop_event

if TYPE_CHECKING:
    from goatd.bridge.app import Bridge
    from goatd.bridge.foxglove import FoxgloveServer


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help=f"robot id, zenoh and bridge sections (default: {CONFIG_SEARCH})")
    parser.add_argument("--seconds", type=float, help="stop after this many seconds (default: SIGINT or SIGTERM)")


def run(args: argparse.Namespace) -> int:
    from goatd.bridge.app import Bridge
    from goatd.bridge.foxglove import FoxgloveServer
    from goatd.daemon import config
    from goatd.sdnotify import SdNotifier
    from goatd.zenoh_session import observer, open_session

    if args.seconds is not None and not args.seconds > 0.0:
        print("goatd bridge: --seconds must be > 0", file=sys.stderr)
        return 2
    cfg = config.load(find_config(args.config))
    notifier = SdNotifier()
    with stop_event() as stop:
        goatd_session = open_session(observer(cfg.zenoh))
        try:
            ros_session = open_session(cfg.bridge.ros_session())
            try:
                server = None
                if cfg.bridge.foxglove_port is not None:
                    server = FoxgloveServer(cfg.bridge.foxglove_host, cfg.bridge.foxglove_port, f"goatd {cfg.robot.id}")
                try:
                    bridge = Bridge(cfg, goatd_session, ros_session, server)
                    bridge.start()
                    try:
                        _introduce(bridge, server, cfg.bridge.foxglove_host)
                        notifier.ready(f"bridging {cfg.robot.id} as {bridge.namespace}")
                        stop.wait(args.seconds)
                        notifier.stopping()
                    finally:
                        bridge.stop()
                finally:
                    if server is not None:
                        server.close()
            finally:
                ros_session.close()  # type: ignore[no-untyped-call]
        finally:
            goatd_session.close()  # type: ignore[no-untyped-call]
            notifier.close()
    print(json.dumps(bridge.summary(), sort_keys=True), flush=True)
    return 0


def _introduce(bridge: Bridge, server: FoxgloveServer | None, host: str) -> None:
    lines = [f"goatd bridge: {bridge.robot} as ROS 2 namespace {bridge.namespace} ({bridge.cfg.bridge.distro}, "
             f"domain {bridge.cfg.bridge.domain_id})"]  # fmt: skip
    lines += [f"    {topic:<14} {k}" for topic, k in bridge.keys().items()]
    if bridge.cfg.bridge.forward_cmd_vel:
        lines.append(f"    {bridge.graph.topic('cmd_vel'):<14} geometry_msgs/msg/Twist -> goat/{bridge.robot}/cmd/vel")
    if server is not None:
        lines.append(f"goatd bridge: Foxglove: open ws://{host}:{server.port} (Open connection > Foxglove WebSocket)")
    print("\n".join(lines), file=sys.stderr, flush=True)
