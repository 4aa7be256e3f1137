"""The scheduler (goatd.daemon.scheduler.TickLoop) with the real controller, on the in-memory fakes.

Most tests run the loop on :class:`SimulatedTime`: a virtual clock, and the bus worker simulated on the loop's own
thread. Time moves only when the loop waits (for a deadline, for a bus job) or spends it (a fake estimator's
step, a scripted slow bus call), so which tick sees a slow call finish is arithmetic: every count asserted
below is exact and no test depends on the machine's load. One test runs the same loop on the real clock and a
real worker thread, and asserts only what load cannot change.

Ticks are 50 ms (20 Hz); the loop starts 3 ms after the IMU's first sample, so no tick falls on an IMU age
threshold, and a command arrives 10 ms after the tick that sends it, so no tick falls on the command timeout.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import itertools
import json
import socket
import time
import uuid
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ParamSpec, TypeVar, cast

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import MotorNoReply, PortError
from drivers.fake.memory import MemoryImu, MemoryMotorBus
from goatd.base.contract import ANGULAR_VELOCITY_SLICE, LINEAR_VELOCITY_SLICE
from goatd.daemon import DaemonError, config
from goatd.daemon.clock import SystemClock
from goatd.daemon.controller import Controller
from goatd.daemon.scheduler import (
    HEALTH_INTERVAL_S,
    STATS_KEPT,
    Percentiles,
    TickLoop,
    Watchdog,
    fit_read_budget,
    motor_names,
)
from goatd.sdnotify import SdNotifier

P = ParamSpec("P")
R = TypeVar("R")

START_S = 1000.0
IMU_LEAD_S = 0.003
PERIOD_S = 0.05
COMMAND_DELAY_S = 0.01
SETTLE_LIMIT_S = 60.0
"""How far a blocking wait on a simulated job (``result()`` with no timeout) may move virtual time."""
FRONT_LEFT = "motors.hardware.wheel.front_left:overheating error"


# --- virtual time ------------------------------------------------------------------------------------------


class SimFuture(concurrent.futures.Future[Any]):
    """A simulated bus job's future: blocking on it moves virtual time until it is done (or the timeout)."""

    def __init__(self, sim: SimulatedTime) -> None:
        super().__init__()
        self._sim = sim

    def result(self, timeout: float | None = None) -> Any:
        self._sim.settle(self, timeout)
        return super().result(timeout=0)

    def exception(self, timeout: float | None = None) -> BaseException | None:
        self._sim.settle(self, timeout)
        return super().exception(timeout=0)


@dataclass
class _Job:
    future: SimFuture
    call: Callable[[], Any]
    submitted_s: float


class SimulatedTime(concurrent.futures.Executor):
    """TickLoop's clock and its one bus worker, in virtual time.

    The worker runs one job at a time, in order, starting each when it is free and the job has been submitted; a
    job's duration is what its calls pass to :meth:`sleep` (the memory bus's slow and timed-out calls), and its
    future completes when the clock passes its end. The job's code runs on the loop's thread when the worker
    reaches it, so its effects on the fakes appear at its start.
    """

    def __init__(self, start_s: float = START_S) -> None:
        self.now_s = start_s
        self.unix_offset_s = 1.7e9
        self._queue: deque[_Job] = deque()
        self._running: tuple[float, SimFuture, Any, BaseException | None] | None = None
        self._free_s = start_s
        self._in_job = False
        self._job_s = 0.0
        self._oversleep: deque[float] = deque()
        self._last: SimFuture | None = None
        self.closed = False

    # --- the Clock the loop sees --------------------------------------------------------------------------

    def monotonic(self) -> float:
        return self.now_s

    def unix(self) -> float:
        return self.unix_offset_s + self.now_s

    async def sleep_until(self, deadline_s: float, wake: asyncio.Future[Any]) -> None:
        await asyncio.sleep(0)  # callbacks the test scheduled run, as they would while the loop waits
        if wake.done() or deadline_s <= self.now_s:
            return
        late = self._oversleep.popleft() if self._oversleep else 0.0
        self._advance(deadline_s + late)

    async def wait(self, job: concurrent.futures.Future[Any], timeout_s: float) -> bool:
        self._advance(self.now_s + timeout_s, until=job)
        return job.done()

    # --- what the fakes and the tests call ----------------------------------------------------------------

    def sleep(self, seconds: float) -> None:
        """Spend time: inside a bus job the job lasts longer; on the loop's thread the loop is busy that long."""
        if self._in_job:
            self._job_s += seconds
        else:
            self._advance(self.now_s + seconds)

    def oversleep_next(self, seconds: float) -> None:
        """The next wait for a deadline returns this late (the system woke the loop late)."""
        self._oversleep.append(seconds)

    def settle(self, future: concurrent.futures.Future[Any], timeout_s: float | None) -> None:
        self._advance(self.now_s + (SETTLE_LIMIT_S if timeout_s is None else timeout_s), until=future)

    def drain(self) -> None:
        """Let the worker finish every job submitted so far (time moves to the last one's end)."""
        if self._last is not None:
            self.settle(self._last, None)

    # --- the Executor the loop sees -----------------------------------------------------------------------

    def submit(self, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> concurrent.futures.Future[R]:
        if self.closed:
            raise RuntimeError("the simulated worker is shut down")
        future = self._last = SimFuture(self)
        self._queue.append(_Job(future, lambda: fn(*args, **kwargs), self.now_s))
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.closed = True
        if cancel_futures:
            for job in self._queue:
                job.future.cancel()
            self._queue.clear()

    def _advance(self, target_s: float, until: concurrent.futures.Future[Any] | None = None) -> None:
        while until is None or not until.done():
            if self._running is not None:
                ends_s, future, result, error = self._running
                if ends_s > target_s:
                    break
                self._running = None
                self.now_s = max(self.now_s, ends_s)
                self._free_s = ends_s
                if error is None:
                    future.set_result(result)
                else:
                    future.set_exception(error)
                continue
            if not self._queue:
                break
            job = self._queue[0]
            start_s = max(self._free_s, job.submitted_s)
            if start_s > target_s:
                break
            self._queue.popleft()
            if not job.future.set_running_or_notify_cancel():
                continue
            self.now_s = max(self.now_s, start_s)
            self._in_job, self._job_s = True, 0.0
            try:
                result, error = job.call(), None
            except BaseException as exc:
                result, error = None, exc
            finally:
                self._in_job = False
            self._running = (start_s + self._job_s, job.future, result, error)
        if until is None or not until.done():
            self.now_s = max(self.now_s, target_s)


# --- the rig -----------------------------------------------------------------------------------------------


class FakeEstimator:
    """Frame points 0.5 m apart (left/right), forward speed 0; a step may take virtual time."""

    def __init__(self, sleep: Callable[[float], None]) -> None:
        self.metadata: dict[str, object] = {}
        self.sleep = sleep
        self.costs: dict[int, float] = {}
        """Step number -> seconds that step takes."""
        self.steps = 0
        self.resets = 0

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        cost = self.costs.get(self.steps, 0.0)
        self.steps += 1
        if cost:
            self.sleep(cost)
        y = np.zeros(45, dtype=np.float32)
        points = y[:36].reshape(12, 3)
        points[[0, 2], 1] = 0.25
        points[[3, 5], 1] = -0.25
        y[44] = -1.0
        return y

    def reset(self) -> None:
        self.resets += 1


@dataclass
class RecordingWatchdog:
    """Records every watchdog_due call (the tick's start time); each counts as a ping sent."""

    calls: list[float] = field(default_factory=list)
    sent: int = 0
    failures: int = 0

    def watchdog_due(self, now_s: float) -> bool:
        self.calls.append(now_s)
        self.sent += 1
        return True


@dataclass
class Rig:
    sim: SimulatedTime
    bus: MemoryMotorBus
    imu: MemoryImu
    estimator: FakeEstimator
    controller: Controller
    watchdog: RecordingWatchdog = field(default_factory=RecordingWatchdog)
    loop: TickLoop = field(init=False)
    states: list[dict[str, Any]] = field(default_factory=list)
    diags: list[dict[str, Any]] = field(default_factory=list)
    _stop: asyncio.Event | None = None
    _until: int = 0
    _actions: Mapping[int, Callable[[], object]] = field(default_factory=dict)

    def publish(self, name: str, message: Mapping[str, Any]) -> None:
        if name == "diag":
            self.diags.append(dict(message))
        if name != "state":
            return
        self.states.append(dict(message))
        action = self._actions.get(message["seq"])
        if action is not None:
            action()
        if len(self.states) >= self._until and self._stop is not None:
            self._stop.set()

    def run(self, ticks: int, at: Mapping[int, Callable[[], object]] | None = None) -> None:
        """``ticks`` more ticks; ``at[seq]`` runs right after the tick ``seq`` has published its state (so a bus
        script set there applies to that tick's writes and every later call)."""

        async def main() -> None:
            self._stop = asyncio.Event()
            self._until = len(self.states) + ticks
            self._actions = at or {}
            await asyncio.wait_for(self.loop.run(self._stop), timeout=30.0)

        asyncio.run(main())
        self.sim.drain()  # the last tick's writes go out, as they would while the loop waited for the next

    def faults(self) -> list[list[str]]:
        return [s["faults"] for s in self.states]

    def command(self, lin: float, yaw: float = 0.0) -> Callable[[], None]:
        def send() -> None:
            self.sim.sleep(COMMAND_DELAY_S)
            self.controller.on_velocity(json.dumps({"lin": lin, "yaw": yaw}).encode(), self.sim.now_s)

        return send


def _rig(text: str = "", *, watchdog: Watchdog | None = None) -> Rig:
    cfg = fit_read_budget(config.loads("robot: {id: t}\n" + text))  # as goatd run does
    sim = SimulatedTime()
    imu = MemoryImu(rate_hz=100.0, clock=sim.monotonic)
    imu.start()
    sim.sleep(IMU_LEAD_S)
    bus = MemoryMotorBus(cfg.motors, clock=sim.monotonic, sleep=sim.sleep)
    bus.open()
    first = bus.read()
    estimator = FakeEstimator(sim.sleep)
    controller = Controller(
        cfg, estimator, initial_tendon_m=[w.tendon_length_m for w in first.winches], wheel_names=motor_names(bus)
    )
    rig = Rig(sim, bus, imu, estimator, controller)
    rig.loop = TickLoop(controller, bus, imu, rig.publish, watchdog or rig.watchdog, clock=sim, worker=sim)
    return rig


def _tick_s(k: float) -> float:
    return START_S + IMU_LEAD_S + k * PERIOD_S


def _wheels(rig: Rig) -> list[tuple[float, ...]]:
    """The wheel goals the loop wrote (bring-up's and teardown's excluded), in order."""
    return [cast(tuple[float, ...], c.args[0]) for c in rig.bus.calls if c.op == "write_wheels" and c.error is None]


# --- the grid ----------------------------------------------------------------------------------------------


def test_ticks_keep_the_deadline_grid_each_writes_the_wheels_publishes_and_pings() -> None:
    rig = _rig()
    rig.run(30)
    s = rig.loop.stats
    assert (s.ticks, s.overruns, s.skipped_deadlines, s.bus_busy, s.read_timeouts, s.write_errors) == (
        30,
        0,
        0,
        0,
        0,
        0,
    )
    assert [st["seq"] for st in rig.states] == list(range(30))
    assert rig.watchdog.calls == pytest.approx([_tick_s(k) for k in range(30)])
    assert rig.bus.count("read") == 31  # bring-up's first read, then one per tick
    assert len(_wheels(rig)) == 30
    assert rig.bus.winch_writes == [(1.0, 1.0)]  # once, then unchanged goals are not rewritten
    assert rig.faults() == [[]] * 30
    assert rig.states[0]["timing"] is None and rig.states[5]["timing"]["seq"] == 4
    # Health: one motor per HEALTH_INTERVAL_S / 6 (0.83 s: here behind ticks 0 and 17's writes), in ID order.
    health = [c for c in rig.bus.calls if c.op == "health"]
    assert [c.args[0] for c in health] == [(11,), (12,)]
    assert [c.t_s for c in health] == pytest.approx([_tick_s(0), _tick_s(17)])
    assert _tick_s(16) - _tick_s(0) < HEALTH_INTERVAL_S / 6 <= _tick_s(17) - _tick_s(0)
    (diag,) = rig.diags  # once a second
    assert diag["loop"]["ticks"] == 21  # published by tick 20, 1 s after the first
    assert [h["id"] for h in diag["bus"]["health"]] == [11, 12]
    assert diag["bus"]["counters"]["transactions"] > 0 and diag["sd_notify"]["sent"] == diag["loop"]["ticks"]


def test_an_overrun_skips_the_missed_deadlines_instead_of_bursting_to_catch_up() -> None:
    rig = _rig()
    rig.estimator.costs = {5: 0.12}  # tick 5 ends 2.4 periods late
    rig.run(10)
    s = rig.loop.stats
    assert (s.ticks, s.overruns, s.skipped_deadlines) == (10, 1, 2)
    grid = [*range(6), *range(8, 12)]  # deadlines 6 and 7 skipped, then back on the grid
    assert rig.watchdog.calls == pytest.approx([_tick_s(k) for k in grid])
    assert rig.faults() == [[]] * 10  # the estimator's and the bus's state carried on as before


def test_a_late_wake_up_is_lateness_and_past_the_next_deadline_an_overrun() -> None:
    rig = _rig()
    rig.run(8, at={1: lambda: rig.sim.oversleep_next(0.02), 4: lambda: rig.sim.oversleep_next(0.07)})
    s = rig.loop.stats
    assert (s.overruns, s.skipped_deadlines) == (1, 1)
    lateness = [st["timing"]["lateness"] for st in rig.states[1:]]  # each state carries the previous tick's
    assert lateness == pytest.approx([0.0, 0.0, 0.02, 0.0, 0.0, 0.07, 0.0], abs=1e-9)
    assert rig.watchdog.calls == pytest.approx([_tick_s(k) for k in (0, 1, 2.4, 3, 4, 6.4, 7, 8)])


# --- the bus -----------------------------------------------------------------------------------------------


def test_a_read_past_the_timeout_is_abandoned_and_the_next_tick_finds_the_bus_busy() -> None:
    rig = _rig()
    assert rig.loop.read_timeout_s == pytest.approx(0.035)
    rig.run(10, at={4: lambda: rig.bus.slow_next("read", 0.08)})
    faults = rig.faults()
    assert faults[5] == ["motors.timeout"] and faults[6] == ["motors.busy"]
    assert faults[:5] == [[]] * 5 and faults[8:] == [[]] * 2  # the read that came back late is dropped
    # No goals went out on ticks 5 and 6: tick 7 restarts the wheels from what they report.
    assert faults[7] == ["motors.write_gap"] and rig.loop.stats.write_gaps == 1
    s = rig.loop.stats
    assert (s.read_timeouts, s.bus_busy, s.overruns) == (1, 1, 0)
    assert len(_wheels(rig)) == 8  # no goals queued behind the stuck read, nor on the busy tick
    assert rig.states[5]["wheels"]["left"] == 0.0 and rig.states[5]["frame_points"] is None
    assert rig.estimator.resets == 0  # a 150 ms gap is shorter than daemon.estimator_gap_s


def test_a_slow_health_query_keeps_the_bus_busy_for_the_next_read() -> None:
    rig = _rig()
    rig.bus.slow_next("health", 0.07)  # the query behind tick 0's write
    rig.run(4)
    assert rig.faults() == [[], ["motors.busy"], [], []]
    assert rig.loop.stats.bus_busy == 1 and rig.loop.stats.read_timeouts == 0
    assert len(_wheels(rig)) == 4  # writes still go out, queued behind the query


def test_reads_failing_past_the_estimator_gap_hold_the_wheels_then_resume_with_a_fresh_hidden_state() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    rig.run(20, at={1: rig.command(0.2), 5: lambda: rig.bus.time_out_next_read(count=6)})
    faults = rig.faults()
    assert faults[6:12] == [["motors.read"]] * 6 and faults[12:] == [[]] * 8
    assert all(rig.states[k]["wheels"]["left"] == 0.0 for k in range(6, 12))
    assert rig.states[5]["wheels"]["left"] > 0.0 and rig.states[19]["wheels"]["left"] > 0.0
    wheels = _wheels(rig)
    assert len(wheels) == 20 and all(w == (0.0,) * 4 for w in wheels[6:12])  # held at zero, still written
    assert rig.estimator.resets == 1  # 350 ms without a step: reset before the first step after
    assert rig.estimator.steps == 14
    s = rig.loop.stats
    assert (s.read_timeouts, s.bus_busy, s.overruns) == (0, 0, 0)  # each timed-out read fits in the tick
    assert rig.loop.diag()["bus"]["last_error"].startswith("read: MotorNoReply: motors 11, 12, 13, 14, 21, 22")
    assert rig.loop.diag()["estimator"]["resets"] == 1


def test_a_short_read_outage_keeps_the_hidden_state() -> None:
    rig = _rig()
    rig.run(10, at={2: lambda: rig.bus.fail_next("read", count=3)})
    assert rig.faults()[3:6] == [["motors.read"]] * 3
    assert rig.estimator.resets == 0 and rig.estimator.steps == 7


# --- a fast loop rides through a lost reply ------------------------------------------------------------------

FAST = "control: {rate_hz: 200, command_timeout_s: 5.0}\n"


def _left(rig: Rig) -> list[float]:
    return [st["wheels"]["left"] for st in rig.states]


def test_a_failing_read_retries_for_at_most_most_of_the_period() -> None:
    fast = config.loads("robot: {id: t}\n" + FAST)
    assert fit_read_budget(fast).motors.read_budget_s == pytest.approx(0.004)
    paper = config.loads("robot: {id: t}\n")
    assert fit_read_budget(paper) is paper  # the 30 ms default fits a 20 Hz tick


def test_at_200_hz_a_slow_read_and_the_busy_tick_after_it_keep_the_last_goals() -> None:
    rig = _rig(FAST)
    assert rig.loop.read_timeout_s == pytest.approx(0.004)
    rig.run(40, at={1: rig.command(0.2), 30: lambda: rig.bus.slow_next("read", 0.008)})
    faults = rig.faults()
    # Tick 31's read takes 8 ms: abandoned at 4 ms, and tick 32 finds the bus still busy with it.
    assert faults[31] == ["motors.timeout"] and faults[32] == ["motors.busy"]
    assert faults[:31] == [[]] * 31 and faults[33:] == [[]] * 7  # no write gap after 15 ms: no restart
    left = _left(rig)
    assert left[30] > 0.1 and left[31] == left[32] == left[30] and left[33] > left[30]
    assert rig.states[31]["pid"] == rig.states[32]["pid"] == rig.states[30]["pid"]  # the decision still in force
    assert len(_wheels(rig)) == 38  # none queued behind the stuck read
    assert all(w[0] > 0.1 for w in _wheels(rig)[30:])
    assert rig.loop.diag()["bus"]["read_rides"] == 2


@pytest.mark.parametrize(("grace", "ridden"), [("", 2), ("read_grace_s: 0.0, ", 0)])
def test_at_200_hz_reads_failing_past_read_grace_s_hold_the_wheels(grace: str, ridden: int) -> None:
    rig = _rig(f"control: {{{grace}rate_hz: 200, command_timeout_s: 5.0}}\n")
    rig.run(40, at={1: rig.command(0.2), 30: lambda: rig.bus.fail_next("read", count=4)})
    assert rig.faults()[31:35] == [["motors.read"]] * 4
    left = _left(rig)
    cruise = left[30]
    assert cruise > 0.1 and left[31 : 31 + ridden] == [cruise] * ridden  # 5 and 10 ms after the last reading
    assert left[31 + ridden : 35] == [0.0] * (4 - ridden)  # 15 ms: held
    assert [w[0] for w in _wheels(rig)[31:35]] == left[31:35]  # each failed read left the bus free to write
    assert rig.loop.diag()["bus"]["read_rides"] == ridden


def test_at_200_hz_a_lost_bus_holds_the_wheels_at_once() -> None:
    rig = _rig(FAST)
    rig.run(34, at={1: rig.command(0.2), 30: rig.bus.unplug})
    assert rig.faults()[31] == ["motors.lost"] and rig.states[31]["wheels"]["left"] == 0.0
    assert rig.states[30]["wheels"]["left"] > 0.1


def test_read_ahead_s_starts_each_read_before_its_deadline_and_the_tick_takes_its_sample() -> None:
    rig = _rig("daemon: {read_ahead_s: 0.004}\n")
    rig.run(10, at={4: lambda: rig.bus.slow_next("read", 0.01)})
    reads = [c.t_s for c in rig.bus.calls if c.op == "read"][1:]  # bring-up's first read excluded
    assert reads == pytest.approx([_tick_s(0)] + [_tick_s(k) - 0.004 for k in range(1, 10)])  # the first at once
    assert rig.watchdog.calls == pytest.approx([_tick_s(k) for k in range(10)])  # the ticks stay on the grid
    timing = [st["timing"] for st in rig.states[1:]]  # each state carries the previous tick's
    # Tick 5's read took 10 ms from 4 ms before its deadline: the tick waited the last 6 ms of it.
    assert [t["bus"] for t in timing] == pytest.approx([0.0] * 5 + [0.006] + [0.0] * 3, abs=1e-9)
    assert timing[5]["read"] == pytest.approx(0.01) and timing[4]["read"] == pytest.approx(0.0, abs=1e-9)
    assert rig.faults() == [[]] * 10 and len(_wheels(rig)) == 10


@pytest.mark.parametrize(("ahead", "overruns"), [(0.0, 1), (0.002, 0)])
def test_a_read_started_ahead_takes_a_slow_reply_in_the_idle_end_of_the_period(ahead: float, overruns: int) -> None:
    rig = _rig(f"control: {{rate_hz: 200}}\ndaemon: {{read_ahead_s: {ahead}}}\n")
    rig.estimator.costs = dict.fromkeys(range(30), 0.002)  # 2 ms of the 5 ms period in every step
    rig.run(20, at={10: lambda: rig.bus.slow_next("read", 0.0035)})  # tick 11's read
    assert rig.loop.stats.overruns == overruns  # 3.5 + 2 ms from the deadline, or 1.5 + 2 with the read ahead
    assert rig.faults() == [[]] * 20


def test_a_failed_write_is_counted_and_the_winch_goal_written_again() -> None:
    rig = _rig()
    rig.bus.fail_next("write_winches")  # tick 0's: its wheel goals went out first
    rig.run(6, at={2: lambda: rig.bus.fail_next("write_wheels", PortError("adapter unplugged"))})
    # Rewritten on tick 1 after tick 0's failure, and on tick 3 after tick 2's (whose winch goal, had there been
    # one, never went out): unchanged goals are otherwise not rewritten.
    assert rig.bus.winch_writes == [(1.0, 1.0)] * 2
    assert rig.bus.count("write_winches") == 3
    assert rig.loop.stats.write_errors == 2
    assert len(_wheels(rig)) == 5  # tick 2's failed, every other tick's went out
    assert rig.loop.diag()["bus"]["last_error"] == "write: PortError: adapter unplugged"
    # A write error is a bus statistic; the tick after it finds the goals 100 ms old (past 3/4 of the motors'
    # 100 ms Bus Watchdog at 20 Hz) and restarts the wheels from what they report.
    assert rig.faults() == [[], [], [], ["motors.write_gap"], [], []]


# --- motors' hardware errors -------------------------------------------------------------------------------


def test_a_hardware_error_stops_the_wheels_by_name_until_a_commanded_reboot() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    reboot = b'{"motor": "wheel.front_left"}'
    rig.run(16, at={1: rig.command(0.2), 6: lambda: rig.bus.set_hardware_error(11, 0x04),
                    10: lambda: rig.controller.on_reboot(reboot)})  # fmt: skip
    faults = rig.faults()
    assert faults[7:12] == [[FRONT_LEFT]] * 5  # tick 11's read still saw it; its write job rebooted the motor
    assert faults[:7] == [[]] * 7 and faults[12:] == [[]] * 4
    assert all(rig.states[k]["wheels"]["left"] == 0.0 for k in range(7, 12))
    assert rig.states[15]["wheels"]["left"] > 0.0
    assert rig.bus.reboots == [11] and rig.loop.stats.reboots == 1
    assert rig.loop.diag()["faults"] == {"motors.hardware.wheel.front_left": 5}


def test_automatic_reboots_wait_reboot_interval_s_and_a_failed_one_is_counted() -> None:
    rig = _rig("daemon: {reboot_on_hardware_error: true, reboot_interval_s: 1.02}\n")

    def fault() -> None:
        rig.bus.set_hardware_error(13, 0x20)
        rig.bus.fail_next("reboot", MotorNoReply(13, "silent after reboot"))

    rig.run(30, at={2: fault})
    faults = rig.faults()
    hit = [k for k, f in enumerate(faults) if f]
    assert hit == list(range(3, 25))  # tried on tick 3 (failed), again 1.02 s later on tick 24
    assert faults[3] == ["motors.hardware.wheel.rear_right:overload error"]
    s = rig.loop.stats
    assert (s.reboots, s.reboot_failures, s.write_errors) == (2, 1, 0)
    assert rig.bus.reboots == [13]
    assert rig.loop.diag()["bus"]["last_error"].startswith("reboot of motor 13: MotorNoReply")


# --- safety rules through the loop -------------------------------------------------------------------------


def test_a_command_times_out_and_the_wheels_ramp_to_zero() -> None:
    rig = _rig()
    rig.run(24, at={2: rig.command(0.2)})
    faults = rig.faults()
    assert faults[:13] == [[]] * 13 and faults[13:] == [["cmd.timeout"]] * 11  # 0.54 s after the command
    left = [w[0] for w in _wheels(rig)]
    assert max(left) > 0.1
    ramp = left[13:]
    assert all(a >= b for a, b in itertools.pairwise(ramp)) and ramp[-1] == 0.0  # a ramp, not a jump
    assert ramp[0] > 0.0
    assert rig.states[-1]["cmd"] == {"lin": 0.0, "yaw": 0.0}


def test_a_stale_imu_is_flagged_then_stops_the_wheels_until_it_streams_again() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    rig.run(20, at={1: rig.command(0.2), 5: rig.imu.stale, 14: rig.imu.resume})
    faults = rig.faults()
    assert faults[:6] == [[]] * 6
    assert faults[6:10] == [["imu.stale"]] * 4  # 53 ms to 203 ms old
    assert faults[10:15] == [["imu.stale", "imu.stop"]] * 5
    assert faults[15:] == [[]] * 5
    left = [w[0] for w in _wheels(rig)]
    assert left[10] < left[9] and left[14] < left[10]  # ramping down (written every tick), not held
    assert rig.loop.diag()["imu"]["counter_gaps"] == 45
    assert rig.states[19]["wheels"]["left"] > rig.states[15]["wheels"]["left"]


# --- gaps and lost devices --------------------------------------------------------------------------------

ACCEL_STEP_M_S = 1.0 * PERIOD_S
"""control.max_accel_m_s2 (1 m/s^2) times a period: the most a wheel goal may move in one tick."""


def test_after_a_stall_the_wheels_restart_from_what_the_motors_report_under_the_acceleration_limit() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")

    def stall() -> None:
        rig.sim.oversleep_next(1.52)  # the process stopped 1.5 s (SIGSTOP, a swapping Pi)
        rig.sim.drain()  # tick 30's goals went out
        rig.bus.trip_bus_watchdog()  # then the motors' Bus Watchdog zeroed the wheels

    rig.run(50, at={1: rig.command(0.3), 30: stall})
    left = [w[0] for w in _wheels(rig)]
    cruise = left[30]  # before the stall (the fake estimate reads 0 m/s: the PID asks for the rim speed limit)
    assert cruise > 0.3 and left[29] == cruise
    assert left[31] == pytest.approx(ACCEL_STEP_M_S)  # from the 0 the motors report, one period's step
    assert all(b - a <= ACCEL_STEP_M_S + 1e-9 for a, b in itertools.pairwise(left[31:]))
    assert left[-1] == pytest.approx(cruise)  # and back at speed by the ramp
    faults = rig.faults()
    assert faults[31] == ["motors.write_gap"] and faults[32:] == [[]] * 18 and faults[:31] == [[]] * 31
    assert rig.states[31]["wheels"]["left"] == pytest.approx(left[31])  # the state says what was written
    assert rig.loop.diag()["bus"]["write_gaps"] == 1


def test_a_stall_the_motors_ran_through_resumes_from_their_speed_not_from_zero() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    rig.run(30, at={1: rig.command(0.3), 20: lambda: rig.sim.oversleep_next(0.2)})
    left = [w[0] for w in _wheels(rig)]
    assert rig.faults()[21] == ["motors.write_gap"]
    assert left[21] == pytest.approx(left[20]) and left[20] > 0.3  # no watchdog trip: they ran on, so does the ramp


def test_a_lost_bus_holds_the_wheels_is_reopened_with_back_off_and_restarts_them_from_rest() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    rig.run(70, at={1: rig.command(0.3), 19: rig.bus.unplug, 45: rig.bus.plug_in})
    faults = rig.faults()
    back = next(k for k in range(20, 70) if faults[k] != ["motors.lost"])
    # Tick 19's write, then tick 20's read fail with PortError; reopen attempts until one after the re-plug works.
    assert faults[20:back] == [["motors.lost"]] * (back - 20) and back > 46
    opens = [c for c in rig.bus.calls if c.op == "open"][1:]  # bring-up's first
    failed = [c.t_s for c in opens if c.error is not None]
    assert len(failed) >= 4
    waits = [b - a for a, b in itertools.pairwise(failed)]
    assert all(b >= a for a, b in itertools.pairwise(waits)) and waits[-1] >= 0.4 - 1e-9  # 0.1, 0.2, 0.4, ...
    assert opens[-1].error is None
    assert faults[back] == ["motors.write_gap"] and faults[back + 1 :] == [[]] * (69 - back)
    wheels = _wheels(rig)
    left = [w[0] for w in wheels]
    i = len(left) - (70 - back)  # the first goal after the bus came back
    assert left[i] == pytest.approx(ACCEL_STEP_M_S)
    assert len(wheels) == 19 + (70 - back)  # nothing written while it was gone
    lost = rig.loop.diag()["bus"]["lost"]
    assert lost["reopened"] == 1 and lost["lost_s"] is None


def test_a_bus_gone_past_device_lost_exit_s_ends_the_loop_with_the_reason_and_the_watchdog_pings_stop() -> None:
    rig = _rig("daemon: {device_lost_exit_s: 1.0}\n")
    with pytest.raises(DaemonError, match=r"motor bus .* gone for 1\.\d s .*unplugged"):
        rig.run(100, at={5: rig.bus.unplug})
    # Tick 6 found it gone, ticks 7..26 ran without it, tick 27 gave up before publishing anything.
    assert len(rig.states) == 27 and rig.faults()[6:] == [["motors.lost"]] * 21
    assert rig.watchdog.calls[-1] == pytest.approx(_tick_s(26))


def test_a_lost_imu_stops_the_wheels_and_past_device_lost_exit_s_ends_the_loop() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\ndaemon: {device_lost_exit_s: 2.0}\n")
    rig.run(30, at={1: rig.command(0.3), 10: rig.imu.unplug, 20: rig.imu.plug_in})
    faults = rig.faults()
    assert faults[11][0] == "imu.lost" and all(f[0] == "imu.lost" for f in faults[11:21])
    assert "imu.stop" in faults[20] and faults[21:] == [[]] * 9
    assert rig.loop.diag()["imu"]["reopens"] == 1 and rig.loop.diag()["imu"]["lost_s"] is None
    rig.imu.unplug()
    with pytest.raises(DaemonError, match=r"IMU .* gone for 2"):
        rig.run(100)


# --- heading hold through the loop ------------------------------------------------------------------------

BIAS_RAD_S = 0.1
"""The yaw rate the drifting estimate reports beyond what the wheel commands ask (a veer to the left)."""
YAW_Z = ANGULAR_VELOCITY_SLICE.start + 2
LIN_X = LINEAR_VELOCITY_SLICE.start
HOLDING_FAULTS = ("cmd.timeout", "imu.stop", "motors.", "estimator.nonfinite")
"""Faults on whose ticks heading hold must be dropped: every one that stops or holds the wheels, and no estimate."""


class DriftingEstimator(FakeEstimator):
    """Estimates that follow the robot's wheel commands (its inputs 9 and 10, the sides' rim speeds): forward speed
    their mean, yaw rate (right − left) / W (W 0.5 m, as the fake's frame points) plus ``bias_rad_s``, each with a
    first-order lag of ``LAG`` per step; every output NaN on the steps in ``nonfinite``."""

    LAG = 0.3

    def __init__(self, sleep: Callable[[float], None], bias_rad_s: float = BIAS_RAD_S) -> None:
        super().__init__(sleep)
        self.bias_rad_s = bias_rad_s
        self.lin_m_s = 0.0
        self.yaw_rad_s = 0.0
        self.nonfinite: set[int] = set()

    def step(self, x: npt.ArrayLike) -> npt.NDArray[np.float32]:
        index = self.steps
        y = super().step(x)
        left, right = np.asarray(x, dtype=np.float64)[9:11]
        self.lin_m_s += self.LAG * (0.5 * (left + right) - self.lin_m_s)
        self.yaw_rad_s += self.LAG * ((right - left) / 0.5 + self.bias_rad_s - self.yaw_rad_s)
        y[LIN_X], y[YAW_Z] = self.lin_m_s, self.yaw_rad_s
        if index in self.nonfinite:
            y[:] = np.nan
        return y


def _drifting_rig(control: str = "heading_hold: true, command_timeout_s: 10.0") -> tuple[Rig, DriftingEstimator]:
    # The gyro correction off: the rig's IMU does not turn with the fake's veer, so the correction would take the
    # bias away (goatd.daemon.estimate; tests/test_daemon_estimate.py), and heading hold is what is tested here;
    # the line term off, so that the correction is the heading's alone (tests/test_control.py tests the line).
    rig = _rig(f"control: {{{control}, gyro_correction_s: 0.0, heading_line_gain_rad_m: 0.0}}\n")
    estimator = DriftingEstimator(rig.sim.sleep)
    rig.estimator = rig.controller.estimate.estimator = estimator
    return rig, estimator


def _held(state: Mapping[str, Any]) -> tuple[bool, float, float]:
    pid = state["pid"]
    return pid["heading_hold"], pid["heading_error"], pid["heading_correction"]


def test_heading_hold_steers_against_a_yaw_bias_and_keeps_the_heading_error_bounded() -> None:
    rig, _ = _drifting_rig()
    rig.run(200, at={1: rig.command(0.2)})  # 10 s straight ahead: lin 0.2 m/s, yaw 0
    states = rig.states[2:]  # tick 2 is the first with the command
    assert _held(states[0]) == (True, 0.0, 0.0)  # the heading at the command is the one held
    estimated_yaw = np.array([s["ang_vel"][2] for s in states])
    errors = np.array([s["pid"]["heading_error"] for s in states])
    corrections = np.array([s["pid"]["heading_correction"] for s in states])
    assert all(s["pid"]["heading_hold"] for s in states) and all(not s["faults"] for s in states)
    # The error is the heading integrated from the estimated yaw rate, tick by tick with the tick's dt.
    assert errors == pytest.approx(np.concatenate([[0.0], np.cumsum(estimated_yaw[1:] * PERIOD_S)]), abs=1e-9)
    assert np.abs(errors).max() <= 0.5 and np.abs(corrections).max() <= 0.3  # the configured bounds
    assert corrections == pytest.approx(-1.0 * errors)  # heading_gain_per_s 1: unclamped here
    # Veering left, steered right: a negative correction, the right side slower, and the veer cancelled.
    end = states[-40:]
    assert all(s["pid"]["heading_correction"] < 0.0 and s["pid"]["yaw"] < 0.0 for s in end)
    assert all(s["wheels"]["right"] < s["wheels"]["left"] for s in end)
    assert abs(float(np.mean(estimated_yaw[-40:]))) < 0.005
    assert 0.0 < errors[-1] < 0.1 and np.ptp(errors[-40:]) < 0.01  # settled at what cancels the bias

    # The paper's controller on the same robot: eq. 3 leaves a residual yaw rate and the heading walks away.
    paper, _ = _drifting_rig("command_timeout_s: 10.0")
    paper.run(200, at={1: paper.command(0.2)})
    residual = np.array([s["ang_vel"][2] for s in paper.states[2:]])
    assert all(_held(s) == (False, 0.0, 0.0) for s in paper.states)
    # Its leaky integral (the paper profile's α: a 20 s memory) wears the rate down over tens of seconds, not 10.
    assert float(np.mean(residual[-40:])) > 0.02
    assert float(np.sum(residual * PERIOD_S)) > 5 * errors[-1]


def test_heading_hold_is_dropped_on_every_fault_and_yaw_command_and_taken_afresh_after() -> None:
    rig, estimator = _drifting_rig()
    reboot = b'{"motor": "wheel.front_left"}'
    rig.run(
        100,
        at={
            1: rig.command(0.2),
            10: lambda: rig.bus.fail_next("read"),  # motors.read: wheels held
            20: lambda: rig.controller.on_reset(b""),  # estimator reset on request
            30: lambda: estimator.nonfinite.add(estimator.steps),  # a non-finite estimate
            40: rig.command(0.2, 0.5),  # the operator turns ...
            45: rig.command(0.2, 0.0),  # ... and goes straight again
            50: rig.imu.stale,  # imu.stale, then imu.stop: wheels ramp down
            60: rig.imu.resume,
            70: lambda: rig.bus.set_hardware_error(11, 0x04),  # motors.hardware: wheels held
            75: lambda: rig.controller.on_reboot(reboot),
        },
    )
    states = rig.states
    seen = {name.split(":")[0] for s in states for name in s["faults"]}
    assert {"motors.read", "estimator.nonfinite", "imu.stale", "imu.stop", FRONT_LEFT.split(":", maxsplit=1)[0]} <= seen
    assert rig.estimator.resets == 2  # the request and the non-finite output
    for k, s in enumerate(states[2:], start=2):
        dropped = any(name.startswith(HOLDING_FAULTS) for name in s["faults"]) or s["cmd"]["yaw"] != 0.0
        if dropped:
            assert _held(s) == (False, 0.0, 0.0), k
            continue
        assert s["pid"]["heading_hold"], k
        if k == 21 or not states[k - 1]["pid"]["heading_hold"]:
            assert _held(s) == (True, 0.0, 0.0), k  # taken afresh: nothing carried over
        else:
            assert s["pid"]["heading_error"] != 0.0, k  # integrating (the bias keeps it off zero)
    afresh = [k for k, s in enumerate(states) if _held(s) == (True, 0.0, 0.0)]
    assert afresh == [2, 12, 21, 32, 46, 61, 77]  # the command, then the tick after each event's last
    assert states[20]["pid"]["heading_error"] != 0.0  # until the reset request
    assert [s["cmd"]["yaw"] for s in states[41:47]] == [0.5] * 5 + [0.0]
    # The stale IMU that only warns keeps the hold: it integrates through imu.stale until imu.stop.
    warned = [s for s in states if s["faults"] == ["imu.stale"]]
    assert warned and any(s["pid"]["heading_error"] != 0.0 for s in warned)


def test_a_command_timeout_drops_the_held_heading() -> None:
    rig, _ = _drifting_rig("heading_hold: true")
    rig.run(20, at={2: rig.command(0.2)})
    faults = rig.faults()
    assert faults[:13] == [[]] * 13 and faults[13:] == [["cmd.timeout"]] * 7
    assert rig.states[3]["pid"]["heading_hold"] and rig.states[12]["pid"]["heading_error"] != 0.0
    assert all(_held(s) == (False, 0.0, 0.0) for s in rig.states[13:])


# --- the systemd watchdog ----------------------------------------------------------------------------------


def test_the_real_notifier_pings_the_systemd_watchdog_at_its_interval_from_the_ticks() -> None:
    name = f"goatd-test-{uuid.uuid4().hex}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as systemd:
        systemd.bind(b"\0" + name.encode())
        notifier = SdNotifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "150000"})  # a ping due every 75 ms
        rig = _rig(watchdog=notifier)
        rig.run(10, at={4: lambda: rig.bus.slow_next("read", 0.08)})  # a bus fault does not stop the pings
        systemd.setblocking(False)
        received = []
        while True:
            try:
                received.append(systemd.recv(256))
            except BlockingIOError:
                break
        notifier.close()
    assert received == [b"WATCHDOG=1"] * 5  # ticks 0, 2, 4, 6, 8
    assert (notifier.sent, notifier.failures) == (5, 0)
    assert rig.loop.diag()["sd_notify"] == {"sent": 5, "failures": 0}


def test_through_the_real_notify_socket_the_pings_stop_while_the_loop_stalls_and_resume_after() -> None:
    name = f"goatd-test-{uuid.uuid4().hex}"
    sent_at: list[float] = []
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as systemd:
        systemd.bind(b"\0" + name.encode())
        systemd.setblocking(False)
        notifier = SdNotifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "80000"})  # a ping due every 40 ms
        rig = _rig(watchdog=notifier)

        def read() -> None:  # each tick (before its own ping): what systemd has received, stamped with the time
            while True:
                try:
                    assert systemd.recv(256) == b"WATCHDOG=1"
                except BlockingIOError:
                    return
                sent_at.append(rig.sim.now_s)

        rig.estimator.costs = {5: 3.0}  # tick 5 stalls 3 s: past WatchdogSec, systemd would kill it
        rig.run(12, at={k: read for k in range(12)})
        notifier.close()
    gaps = [b - a for a, b in itertools.pairwise(sent_at)]
    assert len(sent_at) == 11 and max(gaps) > 3.0  # ticks 0-10's pings; not one while the loop stood
    assert [g for g in gaps if g < 3.0] == pytest.approx([PERIOD_S] * 9, abs=0.02)  # every tick, before and after


def test_a_stalled_tick_stops_the_pings_while_it_lasts() -> None:
    rig = _rig()
    rig.estimator.costs = {3: 1.01}
    rig.run(6)
    calls = rig.watchdog.calls
    assert len(calls) == 6 and calls[4] - calls[3] > 1.0  # nothing in between: systemd would see the stall


# --- teardown ----------------------------------------------------------------------------------------------


def test_shutdown_zeroes_the_wheels_and_closes_the_bus_even_when_the_zeroing_write_fails() -> None:
    rig = _rig("control: {command_timeout_s: 5.0}\n")
    rig.run(6, at={1: rig.command(0.2)})
    assert rig.bus.wheel_goal_m_s[0] > 0.0
    rig.bus.fail_next("write_wheels")
    rig.loop.shutdown()
    assert not rig.bus.is_open and rig.bus.wheel_goal_m_s == (0.0,) * 4  # close() stopped them
    assert not any(rig.bus.torque[i] for i in rig.bus.wheel_ids)
    assert rig.sim.closed


# --- the real clock and thread -----------------------------------------------------------------------------


def test_on_the_real_clock_and_thread_a_held_bus_times_out_then_busy_then_recovers() -> None:
    cfg = config.loads("robot: {id: t}\ncontrol: {rate_hz: 50}\n")
    bus = MemoryMotorBus(cfg.motors)
    imu = MemoryImu()
    imu.start()
    bus.open()
    estimator = FakeEstimator(time.sleep)
    controller = Controller(cfg, estimator, initial_tendon_m=(1.0, 1.0), wheel_names=motor_names(bus))
    states: list[dict[str, Any]] = []
    stop = asyncio.Event()

    def publish(name: str, message: Mapping[str, Any]) -> None:
        if name != "state":
            return
        states.append(dict(message))
        if len(states) == 3:
            bus.hold()  # every call not yet begun blocks: tick 2's write, or tick 3's read
        if len(states) == 8:
            bus.release()
        if len(states) == 40:
            stop.set()

    tick = TickLoop(controller, bus, imu, publish, RecordingWatchdog())
    assert isinstance(tick.clock, SystemClock)

    async def main() -> None:
        await asyncio.wait_for(tick.run(stop), timeout=30.0)

    try:
        asyncio.run(main())
    finally:
        bus.release()
        tick.shutdown()
    faults = [s["faults"] for s in states]
    held = faults[3:8]  # from the first read the hold caught to the release: no reading, whatever the load
    assert all(f in (["motors.timeout"], ["motors.busy"]) for f in held), held
    assert ["motors.timeout"] in held and ["motors.busy"] in held
    assert [] in faults[9:]  # released, the bus serves the ticks again
    assert tick.stats.read_timeouts >= 1 and tick.stats.bus_busy >= 1
    assert [s["seq"] for s in states] == list(range(40))
    assert not bus.is_open and bus.wheel_writes[-1] == (0.0,) * 4


def test_a_failed_read_on_the_real_clock_leaves_no_never_retrieved_future(caplog: pytest.LogCaptureFixture) -> None:
    # The scheduler reads a job's outcome from the job itself; the asyncio wrapper the clock waits on must not be
    # left holding an exception nobody fetched (asyncio logs those at error level when they are collected).
    import gc

    async def wait_for_failure() -> bool:
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as worker:
            job = worker.submit(_raise_no_reply)
            done = await SystemClock().wait(job, 5.0)
            await asyncio.sleep(0)  # let the wrapper's callbacks run
            assert isinstance(job.exception(), MotorNoReply)
            return done

    with caplog.at_level("ERROR", logger="asyncio"):
        assert asyncio.run(wait_for_failure())
        gc.collect()
    assert not [r for r in caplog.records if "never retrieved" in r.getMessage()]


def _raise_no_reply() -> None:
    raise MotorNoReply(11, "no status packet")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.0, 10.0), min_size=1, max_size=50),
    st.integers(0, 2 * STATS_KEPT),
    st.integers(0, 2**32 - 1),
)
def test_diag_percentiles_are_numpys_over_the_last_values_kept(head: list[float], n_more: int, seed: int) -> None:
    values = np.concatenate([head, np.random.default_rng(seed).exponential(0.002, n_more)])
    kept = Percentiles()
    for value in values:
        kept.add(float(value))
    last = values[-STATS_KEPT:]
    np.testing.assert_array_equal(kept.values, last)
    p50, p99 = np.percentile(last, [50.0, 99.0])
    assert kept.summary() == {"p50": float(p50), "p99": float(p99), "max": float(last.max())}
    assert Percentiles().summary() == {"p50": None, "p99": None, "max": None}
