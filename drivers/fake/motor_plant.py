"""The physics behind the emulated motors: how velocity, position and current evolve, in SI units.

The emulated bus (:mod:`drivers.fake.xm430`) owns the control tables and speaks the protocol; whenever it needs
present values it hands the motors' commands to a :class:`MotorPlant` and writes back what the plant reports.
The hook is deliberately narrow (one call, SI in and out) so that a whole-robot simulation can stand in for
:class:`FirstOrderPlant` without knowing anything about Dynamixel units.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass

from drivers.dynamixel.control_table import OperatingMode


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """What one motor's firmware is asked to do, at the output shaft, after direction and homing offset."""

    operating_mode: int
    """An :class:`OperatingMode` value."""
    torque_enabled: bool
    goal_velocity_rad_s: float
    goal_position_rad: float
    goal_current_a: float
    velocity_limit_rad_s: float


@dataclass(frozen=True, slots=True)
class MotorPresent:
    """One motor's measured state at the output shaft."""

    current_a: float
    velocity_rad_s: float
    position_rad: float
    """Multi-turn angle."""


class MotorPlant(ABC):
    """Evolves the motors between two calls.

    Called by the emulator under its own lock, lazily (before it answers a read or applies a write), so an
    implementation needs no locking of its own and must not block.
    """

    @abstractmethod
    def step(self, t_s: float, commands: Mapping[int, MotorCommand]) -> Mapping[int, MotorPresent]:
        """Integrate from the previous call up to ``t_s`` (``time.monotonic()``) under ``commands``, which held
        over that whole interval, and return the state of every motor in ``commands`` at ``t_s``."""


# XM430-W350-T/R at 12 V (e-Manual specifications): stall torque 4.1 N·m at 2.3 A, no-load speed 46 rpm.
XM430_W350_STALL_TORQUE_NM = 4.1
XM430_W350_STALL_CURRENT_A = 2.3
XM430_W350_NO_LOAD_SPEED_RAD_S = 46.0 * 2.0 * math.pi / 60.0

SETTLED_VELOCITY_RAD_S = 1e-9
"""Below this distance from its target a decaying velocity is taken to have arrived. An exponential approach
never gets there in floating point: it sinks into subnormal numbers (about 14 s after a wheel stops, with a
20 ms lag), where every later substep costs more, for ever. Far below what the 0.229 rpm unit can show."""
SETTLED_POSITION_RAD = 1e-12
"""The same for the position loop: closer than this to its goal, a motor is on it (the 4096-per-turn unit is
1.5e-3 rad)."""


@dataclass(slots=True)
class _State:
    velocity_rad_s: float = 0.0
    position_rad: float = 0.0
    current_a: float = 0.0


class FirstOrderPlant(MotorPlant):
    """Each motor as an independent first-order velocity lag on an unloaded shaft.

    * velocity mode: velocity approaches the goal with ``velocity_time_constant_s``;
    * position modes: a proportional position loop (``position_gain_per_s``) asks for a velocity, then as in
      velocity mode; the goal is never overshot;
    * current mode: the goal current's torque accelerates the shaft against viscous friction;
    * torque off (and PWM mode, not modelled): the shaft coasts down with ``coast_time_constant_s``.

    The requested velocity is clamped to the Velocity Limit and to the no-load speed, which the motor cannot
    exceed at 12 V. Current is what the modelled motion costs, ``(J·accel + b·vel) / k_t``, clamped to the stall
    current. ``inertia_kg_m2`` and ``viscous_friction_nm_s_per_rad`` are plausible, not measured: they put a step
    to full speed at roughly 0.2 A and free running at about 0.1 A.
    """

    def __init__(
        self,
        *,
        velocity_time_constant_s: float = 0.020,
        position_gain_per_s: float = 10.0,
        coast_time_constant_s: float = 0.050,
        torque_constant_nm_per_a: float = XM430_W350_STALL_TORQUE_NM / XM430_W350_STALL_CURRENT_A,
        inertia_kg_m2: float = 1.0e-3,
        viscous_friction_nm_s_per_rad: float = 0.037,
        stall_current_a: float = XM430_W350_STALL_CURRENT_A,
        no_load_speed_rad_s: float = XM430_W350_NO_LOAD_SPEED_RAD_S,
        max_substep_s: float = 0.001,
    ) -> None:
        self.velocity_time_constant_s = velocity_time_constant_s
        self.position_gain_per_s = position_gain_per_s
        self.coast_time_constant_s = coast_time_constant_s
        self.torque_constant_nm_per_a = torque_constant_nm_per_a
        self.inertia_kg_m2 = inertia_kg_m2
        self.viscous_friction_nm_s_per_rad = viscous_friction_nm_s_per_rad
        self.stall_current_a = stall_current_a
        self.no_load_speed_rad_s = no_load_speed_rad_s
        self.max_substep_s = max_substep_s
        self._states: dict[int, _State] = {}
        self._t_s: float | None = None

    def step(self, t_s: float, commands: Mapping[int, MotorCommand]) -> Mapping[int, MotorPresent]:
        dt_s = 0.0 if self._t_s is None else max(0.0, t_s - self._t_s)
        self._t_s = t_s if self._t_s is None else max(self._t_s, t_s)
        # Past a few time constants every motor has settled, so a long gap costs no more than a short one.
        dt_s = min(dt_s, 1.0)
        substeps = max(1, math.ceil(dt_s / self.max_substep_s)) if dt_s > 0.0 else 0
        out: dict[int, MotorPresent] = {}
        for motor_id, command in commands.items():
            state = self._states.setdefault(motor_id, _State())
            for _ in range(substeps):
                self._advance(state, command, dt_s / substeps)
            out[motor_id] = MotorPresent(state.current_a, state.velocity_rad_s, state.position_rad)
        return out

    def _advance(self, state: _State, command: MotorCommand, dt_s: float) -> None:
        v0 = state.velocity_rad_s
        mode = command.operating_mode
        if not command.torque_enabled or mode == OperatingMode.PWM:
            v1 = _settle(v0 * math.exp(-dt_s / self.coast_time_constant_s), 0.0)
            state.position_rad += 0.5 * (v0 + v1) * dt_s
            state.velocity_rad_s, state.current_a = v1, 0.0
            return
        v_max = min(command.velocity_limit_rad_s, self.no_load_speed_rad_s)
        if mode == OperatingMode.CURRENT:
            torque_nm = self.torque_constant_nm_per_a * command.goal_current_a
            accel = (torque_nm - self.viscous_friction_nm_s_per_rad * v0) / self.inertia_kg_m2
            v1 = _settle(_clamp(v0 + accel * dt_s, self.no_load_speed_rad_s), 0.0)
            state.position_rad += 0.5 * (v0 + v1) * dt_s
        elif mode == OperatingMode.VELOCITY:
            v1 = self._lag(v0, _clamp(command.goal_velocity_rad_s, v_max), dt_s)
            state.position_rad += 0.5 * (v0 + v1) * dt_s
        else:
            error_rad = command.goal_position_rad - state.position_rad
            v1 = self._lag(v0, _clamp(self.position_gain_per_s * error_rad, v_max), dt_s)
            travel_rad = 0.5 * (v0 + v1) * dt_s
            if abs(error_rad) < SETTLED_POSITION_RAD and abs(v1) < SETTLED_VELOCITY_RAD_S:
                # On the goal and all but still: stop there, or the approach decays into subnormal numbers.
                travel_rad, v1 = error_rad, 0.0
            elif abs(travel_rad) >= abs(error_rad) and travel_rad * error_rad >= 0.0:
                # Landing on the goal within this step: stop there rather than oscillate about it.
                travel_rad, v1 = error_rad, 0.0
            state.position_rad += travel_rad
        accel = (v1 - v0) / dt_s if dt_s > 0.0 else 0.0
        torque_nm = self.inertia_kg_m2 * accel + self.viscous_friction_nm_s_per_rad * v1
        state.velocity_rad_s = v1
        state.current_a = _clamp(torque_nm / self.torque_constant_nm_per_a, self.stall_current_a)

    def _lag(self, v0: float, goal: float, dt_s: float) -> float:
        return _settle(goal + (v0 - goal) * math.exp(-dt_s / self.velocity_time_constant_s), goal)


def _settle(velocity_rad_s: float, target_rad_s: float) -> float:
    """``target_rad_s`` once an exponential approach is within :data:`SETTLED_VELOCITY_RAD_S` of it."""
    return target_rad_s if abs(velocity_rad_s - target_rad_s) < SETTLED_VELOCITY_RAD_S else velocity_rad_s


def _clamp(value: float, bound: float) -> float:
    return max(-bound, min(bound, value))
