"""The soak (``make soak``): the daemon for an hour at 100 Hz on ``goatd sim``, driven by a scripted operator, with
a fault injected at random every few seconds, and what that does to its memory, its deadlines and its recovery.

One ``goatd sim`` and one ``goatd run`` (behind mutual TLS, as shipped, at ``control.rate_hz: 100``) for the whole
run. The operator cycles through driving, turning, stopping and morphing. Every ``FAULT_EVERY_S`` (jittered,
seeded) one fault from :data:`FAULTS` is injected and cleared after its hold: link faults on ``sim/fault``, a
burst of malformed or flooded commands, a pause in the commands, a SIGSTOP of the daemon. A fault counts as
recovered when, within ``RECOVERY_S`` of its clearing, ``state`` arrives with no fault at all.

Measured:
- the daemon's resident memory (``VmRSS``), every ``RSS_EVERY_S``: growth after ``WARMUP_S`` (target < 1 MB), and
  beside it what ``diag.process`` says of the Python heap (allocator blocks; tracemalloc's bytes when the daemon
  runs under ``--env PYTHONTRACEMALLOC=1``), so a growth can be placed in Python objects or in native memory;
- ``diag.loop`` overruns and lateness;
- faults injected and recovered.

Writes ``reports/soak/soak.md`` and ``soak.json``. A benchmark-style run outside ``make test``: the suite runs a
short one as a smoke test, which measures nothing.
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.live_eval import LINK_YAML
from bench.report_files import write_report
from bench.sim.rig import Daemon, Operator, RigError, daemon, loopback_keys, operator_session, simulator
from goatd.zenoh_session import key

ROBOT = "soak"
RATE_YAML = "control: {rate_hz: 100}\n"
FAULT_EVERY_S = 6.0
RECOVERY_S = 3.0
RSS_EVERY_S = 10.0
WARMUP_S = 300.0
"""Allocations that settle in the first minutes (caches, zenoh's buffers, the diag percentiles filling up)."""
REPORT_DIR = Path("reports/soak")
SCRIPT_S = 20.0


def _drive(t_s: float) -> tuple[float, float]:
    """The operator's script, repeating every SCRIPT_S: forward, a turn each way, reverse, stand."""
    phase = t_s % SCRIPT_S
    if phase < 6.0:
        return 0.3, 0.0
    if phase < 9.0:
        return 0.2, 0.6
    if phase < 12.0:
        return 0.2, -0.6
    if phase < 16.0:
        return -0.2, 0.0
    return 0.0, 0.0


@dataclass
class Soak:
    run: Daemon
    operator: Operator
    rng: random.Random
    paused: threading.Event
    """Set: the operator sends a standstill instead of its script (it stays connected)."""
    operator_session: Any = None


@dataclass(frozen=True)
class SoakFault:
    name: str
    inject: Callable[[Soak], None]
    clear: Callable[[Soak], None] | None = None
    hold_s: float = 1.0


def _link(fault: dict[str, Any]) -> Callable[[Soak], None]:
    return lambda soak: soak.run.session.put(key(ROBOT, "sim/fault"), json.dumps(fault))


def _reboot(soak: Soak) -> None:
    soak.run.session.put(key(ROBOT, "cmd/reboot"), json.dumps({"motor": "wheel.front_left"}))


def _garbage(soak: Soak) -> None:
    publisher = soak.run.session.declare_publisher(key(ROBOT, "cmd/vel"))
    for _ in range(200):
        publisher.put(bytes(soak.rng.randrange(256) for _ in range(soak.rng.randrange(1, 40))))
    publisher.undeclare()  # type: ignore[no-untyped-call]


def _flood(soak: Soak) -> None:
    publisher = soak.run.session.declare_publisher(key(ROBOT, "cmd/vel"))
    for _ in range(5000):
        publisher.put('{"lin": 0.0, "yaw": 0.0}')
    publisher.undeclare()  # type: ignore[no-untyped-call]


def _pause(soak: Soak) -> None:
    soak.operator.close()


def _unpause(soak: Soak) -> None:
    soak.operator = Operator(soak.operator_session, ROBOT, script=_script(soak.paused))


def _stop(soak: Soak) -> None:
    soak.run.process.send_signal(signal.SIGSTOP)


def _cont(soak: Soak) -> None:
    soak.run.process.send_signal(signal.SIGCONT)


FAULTS: tuple[SoakFault, ...] = (
    SoakFault("one motor silent", _link({"motor_silent": "wheel.rear_right"}), _link({"motors_silent": False})),
    SoakFault("CRC errors", _link({"crc_errors": 5}), hold_s=0.5),
    SoakFault("late replies", _link({"late_replies_s": 0.02}), _link({"late_replies_s": 0.0})),
    SoakFault("stray replies", _link({"stray_replies": 3}), hold_s=0.5),
    SoakFault("hardware error", _link({"hardware_error": {"motor": "wheel.front_left", "error": "overload"}}), _reboot),
    SoakFault("IMU garbage", _link({"imu_garbage": 500}), hold_s=0.5),
    SoakFault("IMU checksum errors", _link({"imu_bad_checksums": 10}), hold_s=0.5),
    SoakFault("IMU muted", _link({"imu_mute_s": 1.0}), hold_s=1.0),
    SoakFault("garbage commands", _garbage, hold_s=0.5),
    SoakFault("command flood", _flood, hold_s=0.5),
    SoakFault("no commands", _pause, _unpause),
    SoakFault("daemon stalled 0.5 s", _stop, _cont, hold_s=0.5),
)


@dataclass
class Report:
    seconds: float
    rate_hz: float
    faults_injected: dict[str, int] = field(default_factory=dict)
    faults_recovered: dict[str, int] = field(default_factory=dict)
    unrecovered: list[str] = field(default_factory=list)
    rss_kb: list[tuple[float, int]] = field(default_factory=list)
    rss_growth_after_warmup_kb: int | None = None
    rss_peak_second_half_over_first_kb: int | None = None
    """The peak RSS of the run's second half after warm-up, less the first half's: about 0 when the memory has
    settled, whatever the allocator's ups and downs within each half."""
    rss_slope_kb_per_h: float | None = None
    """Least-squares slope of RSS after warm-up: less at the mercy of one sample than last minus first."""
    process: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    """``diag.process`` at each RSS sample."""
    py_blocks_growth_after_warmup: int | None = None
    traced_growth_after_warmup_kb: int | None = None
    malloc_in_use_growth_after_warmup_kb: int | None = None
    malloc_heap_growth_after_warmup_kb: int | None = None
    faults: bool = True
    env: dict[str, str] = field(default_factory=dict)
    warmup_s: float = WARMUP_S
    overruns: int | None = None
    skipped_deadlines: int | None = None
    ticks: int | None = None
    lateness_p99_s: float | None = None
    alive: bool = True


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def soak(
    seconds: float,
    seed: int,
    tmp: Path,
    *,
    faults: bool = True,
    env: dict[str, str] | None = None,
    warmup_s: float = WARMUP_S,
) -> Report:
    """``faults`` off: the operator alone, to tell the faults' share of a growth from the loop's own; ``env`` added
    to the daemon's environment (``MALLOC_ARENA_MAX=2``, ``PYTHONTRACEMALLOC=1``)."""
    keys = loopback_keys(tmp)
    report = Report(seconds=seconds, rate_hz=100.0, faults=faults, env=dict(env or {}), warmup_s=warmup_s)
    rng = random.Random(seed)
    with (
        simulator(tmp, ROBOT) as sim,
        daemon(
            tmp,
            sim,
            LINK_YAML + RATE_YAML,
            topics=("state", "diag"),
            keep=4000,
            tls=keys["robot"],
            operator_tls=keys["operator"],
            operators=["operator"],
            env=env,
        ) as run,
    ):
        assert sim.port is not None
        op_session = operator_session(sim.port, tls=keys["operator"], tls_ports=(run.port,))
        started = time.monotonic()
        paused = threading.Event()
        state = Soak(run, Operator(op_session, ROBOT, script=_script(paused)), rng, paused, op_session)
        try:
            next_fault = started + FAULT_EVERY_S
            next_rss = started
            end = started + seconds
            while time.monotonic() < end:
                now = time.monotonic()
                if now >= next_rss:
                    rss = _rss_kb(run.process.pid)
                    if rss is not None:
                        report.rss_kb.append((round(now - started, 1), rss))
                    latest = run.messages.latest("diag")
                    if latest is not None and "process" in latest:
                        report.process.append((round(now - started, 1), latest["process"]))
                    next_rss += RSS_EVERY_S
                if faults and now >= next_fault and now + FAULT_EVERY_S < end:
                    _one_fault(state, rng.choice(FAULTS), report)
                    next_fault = time.monotonic() + FAULT_EVERY_S * rng.uniform(0.5, 1.5)
                if run.process.poll() is not None:
                    report.alive = False
                    break
                time.sleep(0.2)
            diag = run.wait_for("diag", lambda d: True, 5.0)
            loop = diag["loop"]
            report.overruns, report.skipped_deadlines, report.ticks = (
                loop["overruns"],
                loop["skipped_deadlines"],
                loop["ticks"],
            )
            report.lateness_p99_s = loop["lateness_s"]["p99"]
        finally:
            state.operator.close()
            op_session.close()  # type: ignore[no-untyped-call]
    settled = min(warmup_s, seconds / 2)
    after = [(t, kb) for t, kb in report.rss_kb if t >= settled]
    if len(after) >= 2:
        report.rss_growth_after_warmup_kb = after[-1][1] - after[0][1]
        middle = (after[0][0] + after[-1][0]) / 2.0
        first_half = [kb for t, kb in after if t < middle]
        second_half = [kb for t, kb in after if t >= middle]
        if first_half and second_half:
            report.rss_peak_second_half_over_first_kb = max(second_half) - max(first_half)
        slope_kb_per_s = float(np.polyfit([t for t, _ in after], [kb for _, kb in after], 1)[0])
        report.rss_slope_kb_per_h = round(slope_kb_per_s * 3600.0, 1)
    heap = [p for t, p in report.process if t >= settled]
    if len(heap) >= 2:
        report.py_blocks_growth_after_warmup = heap[-1]["py_blocks"] - heap[0]["py_blocks"]
        first, last = heap[0], heap[-1]
        if first.get("traced_kb") is not None and last.get("traced_kb") is not None:
            report.traced_growth_after_warmup_kb = last["traced_kb"] - first["traced_kb"]
        if first.get("malloc_in_use_kb") is not None and last.get("malloc_in_use_kb") is not None:
            report.malloc_in_use_growth_after_warmup_kb = last["malloc_in_use_kb"] - first["malloc_in_use_kb"]
            report.malloc_heap_growth_after_warmup_kb = last["malloc_heap_kb"] - first["malloc_heap_kb"]
    return report


def _script(paused: threading.Event) -> Callable[[float], tuple[float, float]]:
    return lambda t_s: (0.0, 0.0) if paused.is_set() else _drive(t_s)


def _one_fault(soak: Soak, fault: SoakFault, report: Report) -> None:
    report.faults_injected[fault.name] = report.faults_injected.get(fault.name, 0) + 1
    fault.inject(soak)
    time.sleep(fault.hold_s)
    if fault.clear is not None:
        fault.clear(soak)
    cleared = soak.run.messages.count("state")
    try:
        soak.run.messages.wait_for("state", lambda s: not s["faults"], RECOVERY_S, since=cleared)
    except RigError:
        report.unrecovered.append(f"{fault.name} at {time.strftime('%H:%M:%S')}")
        return
    report.faults_recovered[fault.name] = report.faults_recovered.get(fault.name, 0) + 1


def report_markdown(r: Report, *, when: str) -> str:
    injected, recovered = sum(r.faults_injected.values()), sum(r.faults_recovered.values())
    growth = "–" if r.rss_growth_after_warmup_kb is None else f"{r.rss_growth_after_warmup_kb} kB"
    rss = r.rss_kb
    lines = [
        "# Soak",
        "",
        f"`python -m bench.soak` ({when}): {r.seconds / 60:.0f} min at {r.rate_hz:g} Hz, "
        + (f"a fault every ~{FAULT_EVERY_S:g} s" if r.faults else "no faults")
        + (f", daemon environment {' '.join(f'{k}={v}' for k, v in r.env.items())}" if r.env else "")
        + ".",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| daemon alive at the end | {'yes' if r.alive else 'NO'} | yes |",
        f"| RSS growth after {r.warmup_s / 60:.0f} min warm-up | {growth} | < 1 MB |",
        f"| RSS peak, second half after warm-up less the first | {r.rss_peak_second_half_over_first_kb} kB | |",
        f"| RSS slope after warm-up (least squares) | {r.rss_slope_kb_per_h} kB/h | |",
        f"| Python allocator blocks, growth after warm-up | {r.py_blocks_growth_after_warmup} | |",
        f"| tracemalloc's bytes, growth after warm-up | {r.traced_growth_after_warmup_kb} kB | |",
        f"| malloc in use / heap held, growth after warm-up | {r.malloc_in_use_growth_after_warmup_kb} / "
        f"{r.malloc_heap_growth_after_warmup_kb} kB | |",
        f"| RSS first / last | {rss[0][1] if rss else '–'} / {rss[-1][1] if rss else '–'} kB | |",
        f"| ticks, overruns, skipped deadlines | {r.ticks}, {r.overruns}, {r.skipped_deadlines} | |",
        f"| lateness p99 (last 2000 ticks) | {r.lateness_p99_s} s | |",
        f"| faults recovered / injected | {recovered} / {injected} | all |",
        "",
        "| fault | injected | recovered |",
        "|---|---|---|",
    ]
    lines += [f"| {name} | {n} | {r.faults_recovered.get(name, 0)} |" for name, n in sorted(r.faults_injected.items())]
    if r.unrecovered:
        lines += ["", "Not recovered within 3 s: " + ", ".join(r.unrecovered)]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="how long (default 60)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=REPORT_DIR)
    parser.add_argument("--no-faults", action="store_true", help="the operator alone (a diagnosis of a growth)")
    parser.add_argument("--warmup-minutes", type=float, default=WARMUP_S / 60.0)
    parser.add_argument(
        "--env", action="append", default=[], metavar="NAME=VALUE", help="added to the daemon's environment"
    )
    args = parser.parse_args(argv)
    env = dict(item.split("=", 1) for item in args.env)
    with tempfile.TemporaryDirectory(prefix="goatd-soak-") as tmp:
        report = soak(
            args.minutes * 60.0,
            args.seed,
            Path(tmp),
            faults=not args.no_faults,
            env=env,
            warmup_s=args.warmup_minutes * 60.0,
        )
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    text = report_markdown(report, when=when)
    write_report(args.out, "soak", asdict(report), text, indent=2)
    print(text)
    ok = report.alive and not report.unrecovered
    ok = ok and (report.rss_growth_after_warmup_kb is None or report.rss_growth_after_warmup_kb < 1024)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
