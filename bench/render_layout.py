"""What the Foxglove layout (docs/foxglove/goat.json) shows, drawn from a recording: ``python -m bench.render_layout``.

Runs ``goatd sim`` and ``goatd run`` (the rig), drives a short script (forward, a turn each way, a morph to the
rover and back), records it with ``goatd record --out x.mcap`` as a user would, and draws the layout's panels from
that file with matplotlib: the estimated frame points and W, the motion-capture markers, wheel goals against
measured rim speeds, the estimated forward speed and yaw rate against the command and the gyro, the faults. A
picture of the same data, not a screenshot of Foxglove (no display here). Writes ``docs/images/foxglove_layout.png``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from bench.sim.rig import Operator, daemon, simulator, write_config
from goatd.base.formats.robot_log import read_robot_log

ROBOT = "goat-01"
NS = "goat_01"
OUT = Path("docs/images/foxglove_layout.png")


def _script(t_s: float) -> tuple[float, float]:
    if t_s < 4.0:
        return 0.0, 0.0
    if t_s < 10.0:
        return 0.25, 0.0
    if t_s < 14.0:
        return 0.15, 0.6
    if t_s < 18.0:
        return 0.15, -0.6
    return 0.0, 0.0


def record(tmp: Path, seconds: float) -> Path:
    out = tmp / "run.mcap"
    with simulator(tmp, ROBOT) as sim, daemon(tmp, sim, topics=("state",)) as run:
        config = write_config(tmp / "record.yaml", ROBOT, connect=(run.port, *((sim.port,) if sim.port else ())))
        recorder = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "goatd",
                "record",
                "--config",
                str(config),
                "--out",
                str(out),
                "--seconds",
                str(seconds + 2.0),
            ],
            stdout=subprocess.DEVNULL,
        )
        time.sleep(2.0)
        with Operator(run.session, ROBOT, script=_script) as operator:
            time.sleep(seconds / 2)
            operator.morph("sphere")
            time.sleep(seconds / 2)
        recorder.wait(timeout=60)
    return out


def draw(mcap: Path, out: Path) -> None:
    log = read_robot_log(mcap)
    states, sensors = log.records("state"), log.records("sensors")
    store = get_typestore(Stores.ROS2_HUMBLE)
    odom_t, odom_u, odom_w = [], [], []
    mocap = None
    with mcap.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[f"/{NS}/odom", f"/{NS}/mocap_markers"]):
            msg: Any = store.deserialize_cdr(message.data, _type(channel.topic))
            if channel.topic.endswith("odom"):
                odom_t.append(message.log_time / 1e9)
                odom_u.append(msg.twist.twist.linear.x)
                odom_w.append(msg.twist.twist.angular.z)
            else:
                mocap = [(p.x, p.y, p.z) for p in msg.markers[0].points] or mocap
    t0 = states[0].t
    ts = np.array([r.t - t0 for r in states])
    tz = np.array([r.t - t0 for r in sensors])
    fig = plt.figure(figsize=(15, 8.5))
    fig.suptitle(f"docs/foxglove/goat.json's panels, from goatd record --out run.mcap ({ROBOT}, simulated)")
    last = next(r.data for r in reversed(states) if r.data["frame_points"] is not None)
    ax = fig.add_subplot(2, 3, 1, projection="3d")
    pts = np.array(last["frame_points"])
    ring = np.vstack([pts, pts[:1]])
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="0.6")
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], color="tab:orange", s=30)
    ax.set_title(f"/{NS}/frame_points (base_link): W {last['width']:.3f} m")
    if mocap:
        ax2 = fig.add_subplot(2, 3, 4, projection="3d")
        m = np.array(mocap)
        ax2.scatter(m[:, 0], m[:, 1], m[:, 2], color="tab:cyan", s=20)
        ax2.set_title(f"/{NS}/mocap_markers (mocap): the truth")
    ax = fig.add_subplot(2, 3, 2)
    for side in ("left", "right"):
        ax.plot(ts, [r.data["wheels"][side] for r in states], label=f"goal {side}")
    velocity = np.array([r.data["wheels"]["velocity_m_s"] for r in sensors], dtype=float)
    for i, name in enumerate(("front left", "rear left", "rear right", "front right")):
        ax.plot(tz, velocity[:, i], lw=0.8, alpha=0.7, label=name)
    ax.set_title("wheel goals against measured rim speeds, m/s")
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(2, 3, 3)
    ax.plot(np.array(odom_t) - t0, odom_u, label="u_x estimated (odom)")
    ax.plot(ts, [r.data["cmd"]["lin"] for r in states], "--", label="u_x commanded")
    ax.plot(np.array(odom_t) - t0, odom_w, label="yaw estimated (odom)")
    ax.plot(ts, [r.data["cmd"]["yaw"] for r in states], "--", label="yaw commanded")
    gyro = [r.data["imu"]["rate_of_turn_rad_s"][2] if r.data["imu"] else np.nan for r in sensors]
    ax.plot(tz, gyro, lw=0.7, alpha=0.6, label="gyro z (payload)")
    ax.set_title("forward speed m/s, yaw rate rad/s")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(2, 3, 5)
    ax.plot(ts, [r.data["width"] for r in states])
    ax.set_title("W used by the mixing, m")
    ax.set_xlabel("s")
    ax = fig.add_subplot(2, 3, 6)
    faulted = [(r.t - t0, ", ".join(r.data["faults"])) for r in states if r.data["faults"]]
    names = sorted({f for _, fs in faulted for f in fs.split(", ")})
    for i, name in enumerate(names):
        ax.scatter([t for t, fs in faulted if name in fs], [i] * sum(name in fs for _, fs in faulted), s=4)
    ax.set_yticks(range(len(names)), names or ["none"])
    ax.set_title("faults (state.faults)")
    ax.set_xlabel("s")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)


def _type(topic: str) -> str:
    return "nav_msgs/msg/Odometry" if topic.endswith("odom") else "visualization_msgs/msg/MarkerArray"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.render_layout", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=24.0)
    parser.add_argument("--mcap", type=Path, help="draw this recording instead of making one")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="goatd-layout-") as tmp:
        mcap = args.mcap or record(Path(tmp), args.seconds)
        draw(mcap, args.out)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
