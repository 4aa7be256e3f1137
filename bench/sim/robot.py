"""The simulated GOAT as its motors and sensors meet it: goals in, physical readings out, in SI units.

:class:`SimRobot` owns one MuJoCo model and its data and is the only code that writes ``ctrl`` or reads
``sensordata``. It knows nothing of Dynamixel IDs, signs or units (that is :mod:`bench.sim.motors`) nor of
noise (that is :mod:`bench.sim.sensors`): here a wheel is a joint turning forward-positive and a winch is a
length of cable paid out.

Faults the bench can inject live here too, because each one is a change to the plant:

* a detached tendon: the cable stops pulling while the winch motor, and so its encoder, carries on;
* a weak wheel: that wheel's goal is scaled (the paper's front-right motor at 0.75);
* a wheel's efficacy: the same for the per-run randomisation (:mod:`bench.sim.randomisation`), kept apart from
  the scenario's faults so that the two multiply instead of overwriting each other;
* a knock: a force on the payload for a short time;
* a stuck winch encoder: the winch keeps reeling, its encoder keeps reporting the length it had when it stuck.

Not thread-safe: the real-time bridge calls it from one thread only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from bench.model.build import load_model, make_data
from bench.model.mjcf import NAMES, WHEELS, WINCHES
from bench.model.params import DEFAULT, GoatParams
from drivers.fake.mti import ImuTruth

WINCH_POSITION_GAIN_PER_S = 10.0
"""Proportional gain of the winch motor's position loop, as the emulated motors' (FirstOrderPlant) use: it
reaches a length goal with a 0.1 s lag once the speed limit lets go."""


SETTLE_S = 4.0
"""After the winches arrive, the frame's slowest bending wave and the payload's swing have died down by then."""


@dataclass(frozen=True, slots=True)
class PlantReadings:
    """The physical quantities behind every sensor of the robot, at :attr:`t_s` of simulated time."""

    t_s: float
    wheel_velocity_rad_s: tuple[float, ...]
    """Wheel joint velocity, forward positive, in model WHEELS order (fl, rl, rr, fr)."""
    wheel_torque_n_m: tuple[float, ...]
    """Torque the wheel motor applies, forward positive."""
    winch_length_m: tuple[float, ...]
    """Cable paid out by each winch (its encoder's length), left then right."""
    winch_rate_m_s: tuple[float, ...]
    winch_tension_n: tuple[float, ...]
    """Pull the cable puts on its spool (0 when slack or detached)."""
    imu: ImuTruth
    """Before the sensor's own noise, bias and quantisation; world frame taken as ENU (x forward at start)."""


class SimRobot:
    """One simulated GOAT, started settled in the circle shape unless told otherwise."""

    def __init__(self, params: GoatParams = DEFAULT) -> None:
        self.params = params
        self.model = load_model(params)
        self.data = make_data(self.model)
        m = self.model
        self._wheel_act = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in NAMES.wheel_actuators]
        self._wheel_dof = [m.jnt_dofadr[_id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in NAMES.wheel_joints]
        self._winch_act = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in NAMES.winch_actuators]
        self._winch_act_adr = [int(m.actuator_actadr[i]) for i in self._winch_act]
        self._winch_gain = [m.actuator_gainprm[i].copy() for i in self._winch_act]
        self._winch_bias = [m.actuator_biasprm[i].copy() for i in self._winch_act]
        self._payload = _id(m, mujoco.mjtObj.mjOBJ_BODY, NAMES.payload_body)
        self._markers = [_id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in NAMES.markers]
        self._acc = _sensor_slice(m, NAMES.imu_accelerometer)
        self._gyro = _sensor_slice(m, NAMES.imu_gyro)
        self._quat = _sensor_slice(m, NAMES.imu_orientation)
        self._steps_per_s = 1.0 / m.opt.timestep
        # Goals, held until changed.
        self._wheel_goal_rad_s = [0.0] * len(WHEELS)
        self._wheel_torque_on = [False] * len(WHEELS)
        self._winch_goal_m = [float(self.data.act[a]) for a in self._winch_act_adr]
        self._winch_speed_limit_m_s = [params.winch_max_speed_m_s] * len(WINCHES)
        self._winch_torque_on = [True] * len(WINCHES)
        # Faults.
        self._wheel_scale = [1.0] * len(WHEELS)
        self._wheel_efficacy = [1.0] * len(WHEELS)
        self._detached = [False] * len(WINCHES)
        self._stuck_length_m: list[float | None] = [None] * len(WINCHES)
        self._knock_force_n = np.zeros(3)
        self._knock_until_s = -math.inf

    # --- time ----------------------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time since the start."""
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    def advance(self, duration_s: float) -> None:
        """Step the physics by ``duration_s`` (rounded to whole steps) under the goals set so far.

        The motor loops are updated once per call, not per physics step: callers step in slices of 5 to 10 ms,
        well inside the winch loop's 0.1 s time constant, and one multi-step call lets MuJoCo run without
        re-taking Python's GIL between steps.
        """
        steps = max(1, round(duration_s * self._steps_per_s))
        self._apply_goals()
        self._apply_knock()
        mujoco.mj_step(self.model, self.data, nstep=steps)
        if not np.all(np.isfinite(self.data.qpos)):
            raise FloatingPointError(f"simulation diverged at t={self.t_s:.3f} s (non-finite positions)")

    def _apply_goals(self) -> None:
        ctrl = self.data.ctrl
        for k, act in enumerate(self._wheel_act):
            if self._wheel_torque_on[k]:
                ctrl[act] = self._wheel_goal_rad_s[k] * self._wheel_scale[k] * self._wheel_efficacy[k]
            else:
                # Torque off: the XM430-W350's 353.5:1 gear train is not back-driven by the frame's weight, so an
                # unpowered wheel is modelled as held still, the same as a zero goal.
                ctrl[act] = 0.0
        for k, act in enumerate(self._winch_act):
            length_m = float(self.data.act[self._winch_act_adr[k]])
            if self._winch_torque_on[k]:
                speed = WINCH_POSITION_GAIN_PER_S * (self._winch_goal_m[k] - length_m)
                limit = self._winch_speed_limit_m_s[k]
                ctrl[act] = max(-limit, min(limit, speed))
            else:
                # A winch without torque is back-driven: the cable pays out under tension. Modelled as holding,
                # because the spool's gear train (258:1) does not back-drive under the frame's pull.
                ctrl[act] = 0.0

    def _apply_knock(self) -> None:
        # Applied per slice, so a knock lasts its duration rounded up to the caller's slice (5 to 10 ms).
        active = self.t_s < self._knock_until_s
        self.data.xfrc_applied[self._payload, :3] = self._knock_force_n if active else 0.0

    # --- goals ---------------------------------------------------------------------------------------------
    def set_wheel(self, index: int, goal_rad_s: float, *, torque_on: bool = True) -> None:
        """Velocity goal of wheel ``index`` (model WHEELS order), forward positive, as its motor's servo sees it."""
        self._wheel_goal_rad_s[index] = float(goal_rad_s)
        self._wheel_torque_on[index] = torque_on

    def set_winch(
        self, index: int, goal_length_m: float, *, speed_limit_m_s: float | None = None, torque_on: bool = True
    ) -> None:
        """Paid-out length the winch's position loop drives to; ``speed_limit_m_s`` caps its reel speed."""
        self._winch_goal_m[index] = float(goal_length_m)
        if speed_limit_m_s is not None:
            self._winch_speed_limit_m_s[index] = min(float(speed_limit_m_s), self.params.winch_max_speed_m_s)
        self._winch_torque_on[index] = torque_on

    def winch_goal_m(self, index: int) -> float:
        return self._winch_goal_m[index]

    def settle_winches(self, lengths_m: tuple[float, float], seconds: float | None = None) -> None:
        """Reel both winches to ``lengths_m`` at full speed and let the frame settle, wheels still: a start pose.

        ``seconds`` defaults to the reel time at full speed plus :data:`SETTLE_S`. The actuator's length range is
        honoured, so an out-of-range request ends at the range's edge. Already there (the circle keyframe),
        nothing is simulated.
        """
        now = self.readings().winch_length_m
        travel_m = max(abs(a - b) for a, b in zip(now, lengths_m, strict=True))
        if travel_m < 1e-6:
            return
        if seconds is None:
            seconds = travel_m / self.params.winch_max_speed_m_s + SETTLE_S
        for k, length in enumerate(lengths_m):
            self.set_winch(k, length)
        for k in range(len(WHEELS)):
            self.set_wheel(k, 0.0)
        for _ in range(round(seconds / 0.01)):
            self.advance(0.01)

    # --- faults --------------------------------------------------------------------------------------------
    def detach_tendon(self, index: int) -> None:
        """The cable of winch ``index`` comes off the frame: no more pull, while the winch keeps turning."""
        act = self._winch_act[index]
        self.model.actuator_gainprm[act, :] = 0.0
        self.model.actuator_biasprm[act, :] = 0.0
        self._detached[index] = True

    def reattach_tendon(self, index: int) -> None:
        act = self._winch_act[index]
        self.model.actuator_gainprm[act, :] = self._winch_gain[index]
        self.model.actuator_biasprm[act, :] = self._winch_bias[index]
        self._detached[index] = False

    def stick_encoder(self, index: int) -> None:
        """The encoder of winch ``index`` reads its present length from now on, whatever the winch does."""
        self._stuck_length_m[index] = float(self.data.act[self._winch_act_adr[index]])

    def scale_wheel(self, index: int, factor: float) -> None:
        """Every later goal of wheel ``index`` is multiplied by ``factor`` (a motor that under-delivers)."""
        self._wheel_scale[index] = float(factor)

    def set_wheel_efficacy(self, index: int, efficacy: float) -> None:
        """Wheel ``index`` delivers ``efficacy`` of every goal, on top of any :meth:`scale_wheel` fault."""
        self._wheel_efficacy[index] = float(efficacy)

    def knock(self, force_n: tuple[float, float, float], duration_s: float) -> None:
        """Push the payload with ``force_n`` (world frame) for ``duration_s`` from now."""
        self._knock_force_n = np.asarray(force_n, dtype=float)
        self._knock_until_s = self.t_s + float(duration_s)

    @property
    def detached(self) -> tuple[bool, ...]:
        return tuple(self._detached)

    # --- readings ------------------------------------------------------------------------------------------
    def readings(self) -> PlantReadings:
        d = self.data
        winch_force = [float(d.actuator_force[a]) for a in self._winch_act]
        acc = d.sensordata[self._acc]
        gyro = d.sensordata[self._gyro]
        quat = d.sensordata[self._quat]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        free = rot.reshape(3, 3) @ acc - np.array([0.0, 0.0, self.params.gravity_m_s2])
        return PlantReadings(
            t_s=self.t_s,
            wheel_velocity_rad_s=tuple(float(d.qvel[dof]) for dof in self._wheel_dof),
            wheel_torque_n_m=tuple(float(d.actuator_force[a]) for a in self._wheel_act),
            winch_length_m=tuple(
                float(d.act[a]) if stuck is None else stuck
                for a, stuck in zip(self._winch_act_adr, self._stuck_length_m, strict=True)
            ),
            winch_rate_m_s=tuple(float(d.act_dot[a]) for a in self._winch_act_adr),
            # The actuator pulls with a negative force (it can only shorten the tendon).
            winch_tension_n=tuple(0.0 if self._detached[k] else max(0.0, -f) for k, f in enumerate(winch_force)),
            imu=ImuTruth(
                quaternion_wxyz=(float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])),
                specific_force_m_s2=(float(acc[0]), float(acc[1]), float(acc[2])),
                free_acceleration_m_s2=(float(free[0]), float(free[1]), float(free[2])),
                rate_of_turn_rad_s=(float(gyro[0]), float(gyro[1]), float(gyro[2])),
            ),
        )

    def marker_positions_m(self) -> NDArray[np.float64]:
        """World positions of the sixteen motion-capture markers, (16, 3), in NAMES.markers order."""
        return np.array(self.data.site_xpos[self._markers])


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = int(mujoco.mj_name2id(model, kind, name))
    if index < 0:
        raise KeyError(f"the GOAT model has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return index


def _sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    sensor = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    start = int(model.sensor_adr[sensor])
    return slice(start, start + int(model.sensor_dim[sensor]))
