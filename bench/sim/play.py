"""Plays a scenario's timeline against a :class:`SimRobot`: faults on the plant, commands to whoever drives.

Faults always act on the plant here. Drive and morph commands go to a :class:`Driver`: the dataset generator
drives the robot itself (:class:`OpenLoopDriver`, the paper's wheel mixing with the true width;
:class:`ClosedLoopDriver`, the daemon's PID and limits on the true velocities; or :class:`EstimatorDriver`, the
same on an estimator's outputs, for DAgger's rollouts), while the hardware-in-the-loop bridge forwards them to the
daemon, which drives the robot through the real bytes.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from bench.model.measure import motor_width_m
from bench.model.mjcf import NAMES
from bench.model.params import DEFAULT
from bench.model.shapes import SHAPES
from bench.sim.robot import SimRobot
from bench.sim.scenario import Drive, Event, Fault, Scenario
from bench.sim.sensors import NoiseBurst
from goatd.base.layout import WHEELS, WINCHES
from goatd.control.mixing import WheelMixer, mix, to_wheels
from goatd.control.pid import VelocityPid
from goatd.control.settings import ControlSettings
from goatd.daemon.estimate import EstimatePath, Estimator
from goatd.daemon.inputs import inputs_from_record
from policy.data.frame import EMA_TIME_CONSTANT_S, frame_from_keys


class Driver(ABC):
    """Receives the scenario's commands."""

    @abstractmethod
    def drive(self, command: Drive) -> None: ...

    @abstractmethod
    def morph(self, tendon_m: tuple[float, float], shape: str | None) -> None: ...

    def tick(self, run_time_s: float) -> None:  # noqa: B027 - an optional hook, not an abstract one
        """Called at every step of the timeline, for drivers that repeat their commands."""


class OpenLoopDriver(Driver):
    """Turns commands into wheel and winch goals directly, the way the daemon's feed-forward path does.

    Wheel mixing is the paper's eq. 4 (v_left = v − ωW/2, v_right = v + ωW/2) with W the model's true width
    between the left and right motor pairs, re-measured at every update: the daemon does the same with its
    estimate of W, so logs made this way look like the daemon's own.
    """

    observes = False
    """Whether :meth:`observe` wants each tick's sensors record before :meth:`update`."""

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot
        self.command = Drive()
        self.wheel_command_m_s = (0.0, 0.0)
        """Last (left, right) rim speeds commanded: the two wheel-command inputs of the estimator."""
        self.tendon_command_m = tuple(robot.readings().winch_length_m)

    def drive(self, command: Drive) -> None:
        self.command = command

    def morph(self, tendon_m: tuple[float, float], shape: str | None) -> None:
        del shape
        self.tendon_command_m = tendon_m
        for k, length in enumerate(tendon_m):
            self.robot.set_winch(k, length)

    def width_m(self) -> float:
        return motor_width_m(self.robot.model, self.robot.data)

    def observe(self, record: dict[str, object]) -> None:
        """This tick's sensors record, as the daemon would build it (only where :attr:`observes`)."""

    def update(self) -> None:
        """Recompute the wheel goals from the held command (call at the control rate)."""
        left, right = mix(self.command.lin_m_s, self.command.yaw_rad_s, self.width_m())
        self.wheel_command_m_s = (left, right)
        radius = self.robot.params.wheel_radius_m
        for k, rim in enumerate(to_wheels(left, right)):
            self.robot.set_wheel(k, rim / radius)


class ClosedLoopDriver(OpenLoopDriver):
    """The daemon's own control path on the true velocities: its feed-forward PID (eqs. 2-3) and its wheel mixer
    (eq. 4 with the rim speed and acceleration limits), so that logs carry the wheel commands a robot under
    ``goatd run`` sends, corrections included, and not only the open-loop mix of the scenario's command.

    The measurement is what the estimator would give: the compliance-centric frame's forward speed and yaw rate
    from the key markers (differenced over one control period, smoothed with the targets' 50 ms time constant),
    plus white noise of the held-out estimator's size. W is the model's true width, as in the open loop.
    """

    def __init__(
        self,
        robot: SimRobot,
        control: ControlSettings,
        speed_limit_m_s: float,
        rng: np.random.Generator,
        *,
        noise_lin_m_s: float = 0.02,
        noise_yaw_rad_s: float = 0.02,
    ) -> None:
        super().__init__(robot)
        self.period_s = control.period_s
        self.pid = VelocityPid.from_settings(control)
        self.mixer = WheelMixer.from_settings(control, speed_limit_m_s)
        self._rng = rng
        self._noise = (noise_lin_m_s, noise_yaw_rad_s)
        self._alpha = 1.0 - math.exp(-self.period_s / EMA_TIME_CONSTANT_S)
        self._pose: tuple[NDArray[np.float64], float] | None = None
        self._measured = (0.0, 0.0)

    def update(self) -> None:
        lin, yaw = self._measure()
        c = self.command
        correction = self.pid.update(c.lin_m_s, c.yaw_rad_s, lin, yaw, self.period_s)
        command = self.mixer.step(correction.lin.output, correction.yaw.output, self.width_m(), self.period_s)
        self.wheel_command_m_s = (command.left_m_s, command.right_m_s)
        radius = self.robot.params.wheel_radius_m
        for k, rim in enumerate(command.wheels_m_s):
            self.robot.set_wheel(k, rim / radius)

    def _measure(self) -> tuple[float, float]:
        keys = self.robot.marker_positions_m()[[NAMES.markers.index(k) for k in NAMES.key_markers]]
        origin, rotation = frame_from_keys(keys[0], keys[1], keys[2], keys[3])
        heading = math.atan2(rotation[1, 0], rotation[0, 0])
        if self._pose is not None:
            last_origin, last_heading = self._pose
            raw_lin = float(np.dot(origin - last_origin, rotation[:, 0])) / self.period_s
            raw_yaw = math.remainder(heading - last_heading, math.tau) / self.period_s
            a = self._alpha
            self._measured = (
                self._measured[0] + a * (raw_lin - self._measured[0]),
                self._measured[1] + a * (raw_yaw - self._measured[1]),
            )
        self._pose = (origin, heading)
        noise_lin, noise_yaw = self._noise
        return (
            self._measured[0] + float(self._rng.normal(0.0, noise_lin)),
            self._measured[1] + float(self._rng.normal(0.0, noise_yaw)),
        )


class EstimatorDriver(ClosedLoopDriver):
    """The daemon's control path on an estimator's outputs: DAgger's rollouts, where the estimator under training
    drives, so that the data holds the states its own errors lead to (the PID acting on a low yaw estimate turns
    the robot faster, and the estimator must learn to read that too).

    Per tick, :meth:`observe` gets the sensors record the daemon would have built (the one the log stores) and
    steps the daemon's own estimate path on it (``inputs_from_record``, then goatd.daemon.estimate.EstimatePath:
    the network, the gyro correction where ``control`` enables it, the width with its fallbacks, the velocities;
    DAgger's rollouts turn the correction off, bench.sim.dataset says why). As in the daemon, a record
    without finite inputs skips the step, and a non-finite output or an implausible width resets the hidden
    state. The estimate then feeds :class:`ClosedLoopDriver`'s PID and mixer in place of the truth.
    """

    observes = True

    def __init__(
        self,
        robot: SimRobot,
        control: ControlSettings,
        speed_limit_m_s: float,
        rng: np.random.Generator,
        estimator: Estimator,
    ) -> None:
        super().__init__(robot, control, speed_limit_m_s, rng)
        self.path = EstimatePath(estimator, control)
        self._estimate = (math.nan, math.nan)
        self._width_m = control.fallback_width_m
        self.resets = 0

    def observe(self, record: dict[str, object]) -> None:
        estimate = self.path.step(inputs_from_record(record))
        if estimate.fault in ("estimator.nonfinite", "estimator.width"):
            self._reset()
        self._width_m = estimate.width.width_m
        self._estimate = (estimate.lin_m_s, estimate.yaw_rad_s)

    def _reset(self) -> None:
        self.path.reset()
        self.pid.reset()
        self.resets += 1

    def _measure(self) -> tuple[float, float]:
        return self._estimate

    def width_m(self) -> float:
        return self._width_m


class Player:
    """Applies each event when its time comes; call :meth:`advance_to` as simulated time goes on."""

    def __init__(self, robot: SimRobot, timeline: Sequence[Event], driver: Driver, burst: NoiseBurst) -> None:
        self.robot = robot
        self.driver = driver
        self.burst = burst
        self._events = list(timeline)
        self._next = 0
        self.applied: list[tuple[float, Event]] = []
        """(simulated time, event) of every event applied so far."""

    def advance_to(self, t_s: float) -> list[Event]:
        """Apply every event due at or before ``t_s`` (run time); return them."""
        due = []
        while self._next < len(self._events) and self._events[self._next].at_s <= t_s:
            event = self._events[self._next]
            self._next += 1
            self._apply(event)
            self.applied.append((t_s, event))
            due.append(event)
        self.driver.tick(t_s)
        return due

    def _apply(self, event: Event) -> None:
        if event.drive is not None:
            self.driver.drive(event.drive)
        elif event.morph is not None:
            self.driver.morph(SHAPES[event.morph], event.morph)
        elif event.tendon_m:
            self.driver.morph((event.tendon_m[0], event.tendon_m[1]), None)
        elif event.fault is not None:
            self.fault(event.fault)

    def fault(self, fault: Fault) -> None:
        """Apply one fault now (also for faults commanded from outside the timeline)."""
        robot = self.robot
        if fault.detach_tendon is not None:
            robot.detach_tendon(WINCHES.index(fault.detach_tendon))
        elif fault.reattach_tendon is not None:
            robot.reattach_tendon(WINCHES.index(fault.reattach_tendon))
        elif fault.stuck_encoder is not None:
            robot.stick_encoder(WINCHES.index(fault.stuck_encoder))
        elif fault.wheel_scale is not None:
            robot.scale_wheel(WHEELS.index(fault.wheel_scale.wheel), fault.wheel_scale.factor)
        elif fault.knock is not None:
            fx, fy, fz = fault.knock.force_n
            robot.knock((fx, fy, fz), fault.knock.duration_s)
        elif fault.noise_burst is not None:
            self.burst.start(robot.t_s, fault.noise_burst.scale, fault.noise_burst.duration_s)


def play_open_loop(
    scenario: Scenario,
    seed: int,
    *,
    seconds: float | None = None,
    check_every_s: float = 1.0,
    check: Callable[[SimRobot, float], None] | None = None,
) -> SimRobot:
    """Play ``scenario`` (for ``seconds`` of run time, default its duration) under :class:`OpenLoopDriver`,
    with no sensors, calling ``check(robot, run_time_s)`` every ``check_every_s``: the stability tests' loop."""
    robot = SimRobot(replace(DEFAULT, ground_slope_rad=math.radians(scenario.ground_slope_deg)))
    start = scenario.start_tendon_m or SHAPES[scenario.start_shape]
    robot.settle_winches((start[0], start[1]))
    t0 = robot.t_s
    driver = OpenLoopDriver(robot)
    player = Player(robot, scenario.timeline(seed), driver, NoiseBurst())
    slice_s = 0.01
    per_tick = 5
    per_check = max(1, round(check_every_s / slice_s))
    total = round((scenario.duration_s if seconds is None else seconds) / slice_s)
    for k in range(total):
        player.advance_to(robot.t_s - t0)
        if k % per_tick == 0:
            driver.update()
        robot.advance(slice_s)
        if check is not None and (k + 1) % per_check == 0:
            check(robot, robot.t_s - t0)
    return robot
