"""The scheduler: runs the controller every control period, with the motor bus on one worker thread.

:class:`TickLoop` ticks on absolute deadlines ``t0 + k·T`` of a monotonic clock. A tick that ends past the next
deadline is an overrun: the deadlines already past are skipped (no burst of catch-up ticks) and the loop stays on
its grid. Each tick: take the commands that arrived since the last one, collect the previous write's outcome,
read the motors, step the controller, hand the goals to the bus thread, publish ``state`` and ``sensors``, ping
the systemd watchdog; ``diag`` once a second.

The motor bus is synchronous, so every bus call runs on one worker thread: the bus is not thread-safe, and one
thread keeps the read, the write and the occasional health query in order. The loop waits for the read at most
``read_timeout_s`` from its start and never for a write. With ``daemon.read_ahead_s`` the read starts that long
before the tick's deadline (the loop wakes for it, submits it and sleeps on), so a read of its usual length is
waiting when the tick starts and a slow one eats the idle end of the period before it rather than the tick. A
read (or health query) still running at the next tick is not queued behind: that tick has no reading
(``motors.busy``), and no goals are queued behind a stuck read either (the motors' Bus Watchdog stops the wheels
if the bus stays silent). Motor health (temperature, voltage, hardware error) is read one motor per slot, round
robin, behind a tick's write.

A device that is gone (its port vanished: a read raising PortError; the IMU driver's ``lost_since_s``) is a
fault, not an end: the wheels are held (no goals written to a bus that is gone), the bus is reopened on the bus
thread with back-off (goatd.daemon.reconnect; the IMU driver reopens its own port), and the first tick after it
is back restarts the wheels from what they report (``motors.write_gap``). A device gone longer than
``daemon.device_lost_exit_s`` ends the loop with DaemonError: the daemon exits non-zero with the reason, stops
feeding the systemd watchdog on the way, and systemd restarts it.

Two seams make it testable without threads or wall time: the ``clock`` (goatd.daemon.clock: what time it is and
how the loop waits) and the ``worker`` (an executor with one thread on the robot). A test passes a virtual clock
and a worker it steps itself, so which tick sees a slow bus call finish is arithmetic, not load.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from drivers.errors import DriverError, PortError
from drivers.interfaces import Imu, MotorBus, MotorHealth, MotorSample
from goatd.base.layout import WHEELS, WINCHES
from goatd.base.threadname import show_thread_name
from goatd.daemon import DaemonError
from goatd.daemon.clock import Clock, SystemClock
from goatd.daemon.config import Config
from goatd.daemon.controller import ZERO_WHEELS, Controller
from goatd.daemon.messages import diag_message
from goatd.daemon.reconnect import Reconnect

log = logging.getLogger("goatd.daemon")

STATS_KEPT = 2000
"""Recent per-tick figures kept for the diag percentiles (20 s at 100 Hz)."""
HEALTH_INTERVAL_S = 5.0
"""Every motor's temperature, voltage and hardware error is read once in this time, one motor at a time: three
single-motor transactions behind one tick's write, which leave the bus free before the next tick's read even at
100 Hz (all six motors at once, ~18 transactions, held the bus past the next read at 20 Hz)."""
DIAG_INTERVAL_S = 1.0
SHUTDOWN_TIMEOUT_S = 2.0
"""How long teardown waits for the bus thread to zero the wheels and release the port."""
READ_WAIT_FRACTION = 0.8
"""The most of a period the loop waits for a read, and the most a failing read may spend retrying: the tick still
has its work to do, and past the period the next tick's fresh read is worth more than a retry of this one."""


class Watchdog(Protocol):
    """What the loop needs of goatd.sdnotify.SdNotifier: the per-tick watchdog ping and its counters for diag."""

    sent: int
    failures: int

    def watchdog_due(self, now_s: float) -> bool: ...


class Percentiles:
    """The last STATS_KEPT values of one per-tick figure, summarised for diag.

    A ring of floats rather than a deque, and the two percentiles read off one sort: seven summaries took 1.05 ms
    with ``np.fromiter`` and ``np.percentile`` (a fifth of a 200 Hz period, once a second, inside a tick), 0.1 ms
    this way, with np.percentile's values to the bit (its "linear" method, written out in :func:`percentile`)."""

    def __init__(self) -> None:
        self._ring = np.empty(STATS_KEPT, dtype=np.float64)
        self._next = 0
        self._count = 0

    @property
    def values(self) -> npt.NDArray[np.float64]:
        """The values kept (a copy), oldest first."""
        if self._count < STATS_KEPT:
            return self._ring[: self._count].copy()
        return np.roll(self._ring, -self._next)

    def add(self, value: float) -> None:
        self._ring[self._next] = value
        self._next = (self._next + 1) % STATS_KEPT
        self._count = min(self._count + 1, STATS_KEPT)

    def summary(self) -> dict[str, float | None]:
        if not self._count:
            return {"p50": None, "p99": None, "max": None}
        ordered = np.sort(self._ring[: self._count])
        return {"p50": percentile(ordered, 0.5), "p99": percentile(ordered, 0.99), "max": float(ordered[-1])}


def percentile(ordered: npt.NDArray[np.float64], q: float) -> float:
    """``np.percentile(values, 100 q)`` of sorted, finite ``ordered`` (numpy's default "linear" method: its virtual
    index and its two-sided interpolation, so the value is the same to the bit)."""
    n = len(ordered)
    index = (n - 1) * q
    lower = min(math.floor(index), n - 1)
    upper = min(lower + 1, n - 1)
    t = index - lower
    a, b = float(ordered[lower]), float(ordered[upper])
    return b - (b - a) * (1.0 - t) if t >= 0.5 else a + (b - a) * t


@dataclass(slots=True)
class LoopStats:
    """The scheduler's counters since start (diag's ``loop`` and ``bus`` sections)."""

    ticks: int = 0
    overruns: int = 0
    """Ticks whose work ran past the next tick's deadline (the missed deadlines are skipped, not caught up)."""
    skipped_deadlines: int = 0
    bus_busy: int = 0
    """Ticks without a read because the previous bus call was still running."""
    read_timeouts: int = 0
    write_errors: int = 0
    reboots: int = 0
    reboot_failures: int = 0
    write_gaps: int = 0
    """Ticks that found the last wheel goals older than the motors' Bus Watchdog allows (a stall, a lost bus)."""
    period_s: Percentiles = field(default_factory=Percentiles)
    lateness_s: Percentiles = field(default_factory=Percentiles)
    bus_s: Percentiles = field(default_factory=Percentiles)
    policy_s: Percentiles = field(default_factory=Percentiles)
    control_s: Percentiles = field(default_factory=Percentiles)
    publish_s: Percentiles = field(default_factory=Percentiles)
    tick_s: Percentiles = field(default_factory=Percentiles)


Publish = Callable[[str, Mapping[str, Any]], None]


class TickLoop:
    """Runs a Controller at the control rate on absolute deadlines, bus I/O on one worker thread."""

    def __init__(
        self,
        controller: Controller,
        bus: MotorBus,
        imu: Imu,
        publish: Publish,
        notifier: Watchdog,
        *,
        poll_commands: Callable[[], object] = lambda: None,
        extra_diag: Callable[[], Mapping[str, Any]] = dict,
        clock: Clock | None = None,
        worker: concurrent.futures.Executor | None = None,
    ) -> None:
        """``clock`` defaults to :class:`SystemClock`; ``worker`` to one thread, started by the first bus call (so
        it inherits the scheduling of the thread that runs the loop)."""
        self.controller = controller
        self.bus = bus
        self.imu = imu
        self.publish = publish
        self.notifier = notifier
        self.extra_diag = extra_diag
        self.poll_commands = poll_commands
        """Hands the commands that arrived since the last tick to the controller (goatd.daemon.telemetry)."""
        self.clock: Clock = clock if clock is not None else SystemClock()
        self.worker = (
            worker
            if worker is not None
            else concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="goatd-bus", initializer=show_thread_name
            )
        )
        self.period_s = controller.control.period_s
        motors = controller.cfg.motors
        # The driver's own retries fit in read_budget_s; past that (plus the wire) the loop stops waiting so that
        # a hung port cannot eat the tick. Never more than most of the period: the tick still has work to do.
        self.read_timeout_s = min(motors.read_budget_s + 0.005, READ_WAIT_FRACTION * self.period_s)
        self.read_ahead_s = min(controller.cfg.daemon.read_ahead_s, 0.5 * self.period_s)
        """How long before its deadline each tick's read starts (daemon.read_ahead_s, at most half the period)."""
        self.stats = LoopStats()
        self._read_job: concurrent.futures.Future[MotorSample] | None = None
        self._read_started_s = -math.inf
        self._read_ended_s = -math.inf
        """When the latest read started and ended (monotonic s; the end stamped on the bus thread, one float)."""
        self._read_ahead: concurrent.futures.Future[MotorSample] | None = None
        """The read started ahead of the coming tick, until that tick takes it."""
        self._write_job: concurrent.futures.Future[None] | None = None
        self._health: dict[int, MotorHealth] = {}
        self._health_job: concurrent.futures.Future[tuple[MotorHealth, ...]] | None = None
        self._last_health_s = -math.inf
        self._health_ids: list[int | None] = [*sorted(motor_names(bus))] or [None]
        """One motor per health query, round robin; [None]: a bus without named motors, asked for all at once."""
        self._health_next = 0
        self._last_reboot_s: dict[int, float] = {}
        self._last_error: str | None = None
        self._write_ok_s: float | None = None
        """When the latest wheel goals reached the motors (monotonic s); None before the first (set on the bus
        thread: one float, read whole on the loop's)."""
        self.device_lost_exit_s = controller.cfg.daemon.device_lost_exit_s
        self.bus_link = Reconnect(give_up_s=self.device_lost_exit_s)
        self._reopen_job: concurrent.futures.Future[None] | None = None
        self._imu_lost_logged = False
        self._last_timing: dict[str, float | None] | None = None
        """The previous tick's stages (s), sent in this tick's state: a tick's own publishing is timed after it."""

    async def run(self, stop: asyncio.Event) -> None:
        """Tick until ``stop`` is set; a stop never waits out a period."""
        clock = self.clock
        stopped = asyncio.ensure_future(stop.wait())
        t0 = clock.monotonic()
        k = 0
        last_start: float | None = None
        next_diag = t0 + DIAG_INTERVAL_S
        try:
            while not stop.is_set():
                deadline = t0 + k * self.period_s
                if self.read_ahead_s > 0.0:
                    await clock.sleep_until(deadline - self.read_ahead_s, stopped)
                    if stop.is_set():
                        break
                    self._start_read_ahead()
                await clock.sleep_until(deadline, stopped)
                if stop.is_set():
                    break
                start = clock.monotonic()
                lateness = start - deadline
                self.stats.lateness_s.add(lateness)
                dt_s = self.period_s if last_start is None else start - last_start
                if last_start is not None:
                    self.stats.period_s.add(dt_s)
                last_start = start
                await self._tick(start, dt_s, lateness)
                if start >= next_diag:
                    next_diag += DIAG_INTERVAL_S * max(1, math.floor((start - next_diag) / DIAG_INTERVAL_S) + 1)
                    self.publish("diag", self.diag())
                k += 1
                end = clock.monotonic()
                if end > t0 + k * self.period_s:
                    # Overrun: skip the deadlines already past (no burst of catch-up ticks), stay on the grid.
                    self.stats.overruns += 1
                    behind = math.floor((end - t0) / self.period_s) + 1
                    self.stats.skipped_deadlines += behind - k
                    k = behind
        finally:
            stopped.cancel()

    async def _tick(self, start: float, dt_s: float, lateness_s: float) -> None:
        stats = self.stats
        clock = self.clock
        stats.ticks += 1
        self.poll_commands()
        self._collect_write()
        imu_lost = self._check_devices(start)
        sample, fault = await self._read(start)
        t_read = clock.monotonic()
        stats.bus_s.add(t_read - start)
        # None without a reading, or before its end is stamped (done() turns true before the callbacks run).
        took_s = self._read_ended_s - self._read_started_s
        read_s = took_s if sample is not None and took_s >= 0.0 else None
        imu_sample = self.imu.latest()
        age = math.inf if imu_sample is None else clock.monotonic() - imu_sample.t_s
        write_gap_s = 0.0 if self._write_ok_s is None else start - self._write_ok_s
        out = self.controller.step(
            now_s=start,
            dt_s=dt_s,
            t_unix_s=clock.unix(),
            motors=sample,
            motor_fault=fault,
            imu=imu_sample,
            imu_age_s=age,
            imu_fault="imu.lost" if imu_lost else None,
            write_gap_s=write_gap_s,
        )
        if "motors.write_gap" in out.state["faults"]:
            stats.write_gaps += 1
        t_control = clock.monotonic()
        stats.policy_s.add(out.policy_s)
        stats.control_s.add(t_control - t_read - out.policy_s)
        self._submit_writes(out.wheels_m_s, out.winches_m, sample, start)
        out.state["timing"] = self._last_timing
        self.publish("state", out.state)
        self.publish("sensors", out.sensors)
        self.notifier.watchdog_due(start)
        t_end = clock.monotonic()
        stats.publish_s.add(t_end - t_control)
        stats.tick_s.add(t_end - start)
        self._last_timing = {
            "seq": out.state["seq"],
            "lateness": lateness_s,
            "bus": t_read - start,
            "read": read_s,
            "policy": out.policy_s,
            "control": t_control - t_read - out.policy_s,
            "publish": t_end - t_control,
            "tick": t_end - start,
        }

    def _check_devices(self, now_s: float) -> bool:
        """Give up on a device gone too long (DaemonError); whether the IMU is gone now."""
        link = self.bus_link
        if link.expired(now_s):
            raise DaemonError(
                f"the motor bus {self.controller.cfg.motors.port} has been gone for {link.gone_s(now_s):.1f} s "
                f"(daemon.device_lost_exit_s), {link.attempts} reopen attempts: {link.reason}"
            )
        since = self.imu.lost_since_s
        if since is None:
            self._imu_lost_logged = False
            return False
        if not self._imu_lost_logged:
            self._imu_lost_logged = True
            log.error("IMU lost; the driver is reopening it (wheels stop; exit after %g s)", self.device_lost_exit_s)
        if now_s - since > self.device_lost_exit_s:
            raise DaemonError(
                f"the IMU {self.controller.cfg.imu.port} has been gone for {now_s - since:.1f} s "
                f"(daemon.device_lost_exit_s): {self.imu.error}"
            )
        return True

    def _start_read_ahead(self) -> None:
        """Submit the coming tick's read now, if the bus is there and free (else the tick tries as usual)."""
        if not self.bus_link.lost and not self._busy():
            self._read_ahead = self._submit_read()

    def _submit_read(self) -> concurrent.futures.Future[MotorSample]:
        self._read_started_s = self.clock.monotonic()
        self._read_job = self.worker.submit(self.bus.read)
        self._read_job.add_done_callback(self._read_done)
        return self._read_job

    def _read_done(self, job: concurrent.futures.Future[MotorSample]) -> None:
        del job
        self._read_ended_s = self.clock.monotonic()

    async def _read(self, now_s: float) -> tuple[MotorSample | None, str | None]:
        job, self._read_ahead = self._read_ahead, None
        if job is None:
            if self.bus_link.lost and not self._reopen(now_s):
                return None, "motors.lost"
            if self._busy():
                self.stats.bus_busy += 1
                return None, "motors.busy"
            job = self._submit_read()
        left_s = max(0.0, self.read_timeout_s - (now_s - self._read_started_s))
        if not job.done() and not await self.clock.wait(job, left_s):
            self.stats.read_timeouts += 1
            return None, "motors.timeout"
        exc = job.exception()
        if exc is None:
            return job.result(), None
        if isinstance(exc, PortError):
            self._lose_bus(now_s, exc)
            return None, "motors.lost"
        if isinstance(exc, DriverError):
            self._note_error(f"read: {type(exc).__name__}: {exc}")
            return None, "motors.read"
        raise exc

    def _lose_bus(self, now_s: float, exc: DriverError) -> None:
        reason = f"{type(exc).__name__}: {exc}"
        if not self.bus_link.lost:
            log.error(
                "motor bus lost (%s): wheels held, reopening with back-off, exit after %g s",
                reason,
                self.bus_link.give_up_s,
            )
        self._last_error = f"lost: {reason}"
        self.bus_link.lose(now_s, reason)

    def _reopen(self, now_s: float) -> bool:
        """One step of getting a lost bus back: collect the last attempt, start the next when due. True when it is
        back (this tick reads as usual)."""
        job = self._reopen_job
        if job is not None:
            if not job.done():
                return False
            self._reopen_job = None
            exc = job.exception()
            if exc is None:
                attempts = self.bus_link.attempts + 1
                gone_s = self.bus_link.recovered(now_s)
                log.warning("motor bus back after %.1f s (%d attempt(s))", gone_s, attempts)
                return True
            if not isinstance(exc, DriverError):
                raise exc
            self.bus_link.attempt_failed(now_s, f"{type(exc).__name__}: {exc}")
            self._note_error(f"reopen: {type(exc).__name__}: {exc}")
        if self.bus_link.due(now_s) and not self._busy():
            self._reopen_job = self.worker.submit(self._reopen_bus)
        return False

    def _reopen_bus(self) -> None:
        # On the bus thread: release what is left of the old port, then the whole bring-up again (the motors may
        # have been power-cycled meanwhile; bring-up checks and configures each one).
        self.bus.close()
        self.bus.open()

    def _busy(self) -> bool:
        jobs: Iterable[concurrent.futures.Future[Any] | None] = (self._read_job, self._health_job, self._reopen_job)
        return any(j is not None and not j.done() for j in jobs)

    def _submit_writes(
        self,
        wheels: Sequence[float],
        winches: tuple[float, float] | None,
        sample: MotorSample | None,
        now_s: float,
    ) -> None:
        if self.bus_link.lost:
            # Nothing to write to; the winch goal goes out again once the bus is back.
            if winches is not None:
                self.controller.winch_write_failed()
            return
        if self._read_job is not None and not self._read_job.done():
            # The bus thread is stuck in a read: queueing writes behind it would send stale goals later. The
            # motors' Bus Watchdog stops the wheels if the bus stays silent.
            if winches is not None:
                self.controller.winch_write_failed()
            return
        requests = self.controller.reboot_requests
        reboot = requests.pop(0) if requests else self._reboot_candidate(sample, now_s)
        self._write_job = self.worker.submit(self._write, tuple(wheels), winches, reboot)
        if now_s - self._last_health_s >= HEALTH_INTERVAL_S / len(self._health_ids):
            self._last_health_s = now_s
            motor_id = self._health_ids[self._health_next % len(self._health_ids)]
            self._health_next += 1
            self._health_job = self.worker.submit(self.bus.health, None if motor_id is None else [motor_id])
            self._health_job.add_done_callback(self._health_done)

    def _write(self, wheels: tuple[float, ...], winches: tuple[float, float] | None, reboot: int | None) -> None:
        # Runs on the bus thread. The wheels first: they are the time-critical goal.
        self.bus.write_wheels(wheels)
        self._write_ok_s = self.clock.monotonic()
        if winches is not None:
            self.bus.write_winches(winches)
        if reboot is not None:
            log.warning("rebooting motor %d", reboot)
            self.stats.reboots += 1
            try:
                self.bus.reboot(reboot)
            except DriverError as exc:  # not a write error: the goals above went out
                self.stats.reboot_failures += 1
                self._note_error(f"reboot of motor {reboot}: {type(exc).__name__}: {exc}")
                return
            log.warning("motor %d rebooted and configured again", reboot)

    def _collect_write(self) -> None:
        job = self._write_job
        if job is None or not job.done():
            return
        self._write_job = None
        exc = job.exception()
        if exc is None:
            return
        if not isinstance(exc, DriverError):
            raise exc
        self.stats.write_errors += 1
        self.controller.winch_write_failed()
        self._note_error(f"write: {type(exc).__name__}: {exc}")

    def _reboot_candidate(self, sample: MotorSample | None, now_s: float) -> int | None:
        if sample is None or not sample.hardware_errors or not self.controller.cfg.daemon.reboot_on_hardware_error:
            return None
        interval = self.controller.cfg.daemon.reboot_interval_s
        for motor_id, _ in sample.hardware_errors:
            if now_s - self._last_reboot_s.get(motor_id, -math.inf) >= interval:
                self._last_reboot_s[motor_id] = now_s
                return motor_id
        return None

    def _health_done(self, job: concurrent.futures.Future[tuple[MotorHealth, ...]]) -> None:
        # On the bus thread; a tuple assignment is atomic, diag reads whichever is there.
        if not job.cancelled() and job.exception() is None:
            self._health = {**self._health, **{h.motor_id: h for h in job.result()}}

    def _note_error(self, text: str) -> None:
        if text != self._last_error:
            log.warning("motor bus %s", text)
        self._last_error = text

    def shutdown(self) -> None:
        """Wheels to zero, torque off, port released: on the bus thread, after whatever it is doing."""
        try:
            self.worker.submit(self._stop_motors).result(timeout=SHUTDOWN_TIMEOUT_S)
        except concurrent.futures.TimeoutError:
            log.error("the bus thread did not stop the motors within %g s", SHUTDOWN_TIMEOUT_S)
        except DriverError as exc:
            log.error("stopping the motors: %s", exc)
        self.worker.shutdown(wait=False, cancel_futures=True)

    def _stop_motors(self) -> None:
        try:
            self.bus.write_wheels(ZERO_WHEELS)
        except DriverError as exc:
            log.warning("zeroing the wheels before close: %s", exc)
        self.bus.close()

    def diag(self) -> dict[str, Any]:
        counters = getattr(self.bus, "counters", None)
        now_s = self.clock.monotonic()
        imu_since = self.imu.lost_since_s
        return diag_message(
            t_unix_s=self.clock.unix(),
            period_s=self.period_s,
            stats=self.stats,
            bus_last_error=self._last_error,
            bus_counters=counters.snapshot() if counters is not None else None,
            health=[h for _, h in sorted(self._health.items())],
            imu=self.imu.stats(),
            bus_lost={
                "lost_s": self.bus_link.gone_s(now_s) if self.bus_link.lost else None,
                "reason": self.bus_link.reason,
                "attempts": self.bus_link.attempts,
                "reopened": self.bus_link.reopened,
            },
            imu_lost_s=None if imu_since is None else now_s - imu_since,
            controller=self.controller,
            sd_notify=(self.notifier.sent, self.notifier.failures),
            extra=self.extra_diag(),
        )


def fit_read_budget(cfg: Config) -> Config:
    """``cfg`` with ``motors.read_budget_s`` at most :data:`READ_WAIT_FRACTION` of the control period (4 ms at
    200 Hz): a driver retrying past the loop's wait would keep the bus busy for the next ticks, each of them then
    without a reading. The 30 ms default fits a 20 Hz tick as it is."""
    cap_s = READ_WAIT_FRACTION * cfg.control.period_s
    if cfg.motors.read_budget_s <= cap_s:
        return cfg
    log.info(
        "motors.read_budget_s %g s is longer than %g of the %g s period: a failing read gets %.4f s",
        cfg.motors.read_budget_s,
        READ_WAIT_FRACTION,
        cfg.control.period_s,
        cap_s,
    )
    return dataclasses.replace(cfg, motors=dataclasses.replace(cfg.motors, read_budget_s=cap_s))


def motor_names(bus: MotorBus) -> dict[int, str]:
    """Motor ID -> role (wheel.front_left, winch.left, ...) for fault names, from the bus's ``settings`` (a
    DynamixelBus's, or a fake's); empty for a bus without them."""
    settings = getattr(bus, "settings", None)
    if settings is None:
        return {}
    names = {getattr(settings.wheels, w).id: f"wheel.{w}" for w in WHEELS}
    names |= {getattr(settings.winches, w).id: f"winch.{w}" for w in WINCHES}
    return names
