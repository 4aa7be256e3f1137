"""Live readings -> the ``goatd.sensors/1`` record, and -> the estimator's 21 inputs.

Two products of one tick's readings. :func:`sensors_record` is the very record ``goatd record`` logs (and the
simulator's dataset generator writes): the daemon publishes it on ``goat/<id>/sensors``, and training reads it
back through :func:`goatd.base.formats.sensors.sensors_arrays` and :func:`policy.inputs.sensor_inputs`.
:class:`InputVector` computes the same 21 numbers straight from the readings into one preallocated vector, for
the tick, with the pipeline's arithmetic in the pipeline's order (gravity from the quaternion, linear
acceleration = specific force + 9.81 · gravity, the wheel and winch order), so the two agree bit for bit:
``tests/test_daemon_inputs.py`` holds :class:`InputVector` to :func:`inputs_from_record` on random readings.
Why two: the round trip through a record and a one-row array stack cost the tick ~100 µs of Python (issue 14's
profile), more than the network's step. What the robot publishes is still exactly what it stepped with.

The wheel command in a record is the one *in effect while the sample was taken*: the sides written on the
previous tick. That is what the simulated logs hold too (the command held by the driver when the sensors were
sampled).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from drivers.interfaces import ImuSample, MotorSample
from goatd.base.contract import N_INPUTS
from goatd.base.formats.robot_log import Record
from goatd.base.formats.sensors import SENSORS_SCHEMA, SENSORS_TOPIC, sensors_arrays
from goatd.base.layout import WHEELS, WINCHES
from policy.inputs import GRAVITY_M_S2, sensor_inputs

NAN: Final = math.nan


def sensors_record(
    *,
    seq: int,
    t_unix_s: float,
    imu: ImuSample | None,
    imu_age_s: float,
    motors: MotorSample | None,
    wheel_command_m_s: Sequence[float],
    winch_command_m: Sequence[float],
    faults: Sequence[str] = (),
) -> dict[str, Any]:
    """One tick's readings as a ``goatd.sensors/1`` record's data (NaN where a reading is missing: no IMU sample
    yet, or a failed motor read). Values stay Python floats (NaN/inf allowed); JSON encoders write them as null."""
    if imu is None:
        imu_part: dict[str, Any] = {
            "quaternion_wxyz": None,
            "acceleration_m_s2": None,
            "free_acceleration_m_s2": None,
            "rate_of_turn_rad_s": None,
            "age_s": imu_age_s,
        }
    else:
        imu_part = {
            "quaternion_wxyz": list(imu.quaternion_wxyz),
            "acceleration_m_s2": list(imu.acceleration_m_s2),
            "free_acceleration_m_s2": list(imu.free_acceleration_m_s2),
            "rate_of_turn_rad_s": list(imu.rate_of_turn_rad_s),
            "age_s": imu_age_s,
        }
    if motors is None:
        velocity: list[float] | None = None
        current: list[float] | None = None
        tendon: list[float] | None = None
    else:
        velocity = [w.velocity_m_s for w in motors.wheels]
        current = [w.current_a for w in motors.wheels]
        tendon = [w.tendon_length_m for w in motors.winches]
    return {
        "schema": SENSORS_SCHEMA,
        "seq": seq,
        "t": t_unix_s,
        "imu": imu_part,
        "wheels": {
            "command_m_s": [float(v) for v in wheel_command_m_s],
            "velocity_m_s": velocity,
            "current_a": current,
        },
        "winches": {"tendon_length_m": tendon, "command_m": [float(v) for v in winch_command_m]},
        "faults": list(faults),
    }


def inputs_from_record(data: dict[str, Any]) -> npt.NDArray[np.float64]:
    """The 21 inputs (goatd.base.contract.INPUTS order) of one sensors record, by the training pipeline's functions;
    NaN where a reading is missing. Raises goatd.base.formats.FormatError for a record that is not valid."""
    arrays = sensors_arrays([Record(topic=SENSORS_TOPIC, t=float(data["t"]), data=data)])
    row: npt.NDArray[np.float64] = sensor_inputs(arrays)[0]
    return row


class InputVector:
    """The 21 inputs of one tick, written into one vector (:data:`goatd.base.contract.INPUTS` order) that
    :meth:`fill` returns each time: the caller reads it before the next fill."""

    def __init__(self) -> None:
        self._x: npt.NDArray[np.float64] = np.empty(N_INPUTS, dtype=np.float64)

    def fill(
        self, *, imu: ImuSample | None, motors: MotorSample, wheel_command_m_s: Sequence[float]
    ) -> npt.NDArray[np.float64]:
        """The inputs of these readings (NaN in the nine IMU inputs without an IMU sample), as
        ``inputs_from_record(sensors_record(...))`` computes them."""
        if imu is None:
            imu_part = [NAN] * 9
        else:
            # The driver's gravity is policy.inputs.gravity_from_quaternion term for term on Python floats (the
            # same IEEE operations in the same order as numpy's on one row), and so is the sum below.
            gravity = imu.gravity_direction
            ax, ay, az = (float(v) for v in imu.acceleration_m_s2)
            imu_part = [
                *gravity,
                ax + GRAVITY_M_S2 * gravity[0],
                ay + GRAVITY_M_S2 * gravity[1],
                az + GRAVITY_M_S2 * gravity[2],
                *(float(v) for v in imu.rate_of_turn_rad_s),
            ]
        wheels = motors.wheels
        self._x[:] = [
            *imu_part,
            *(float(v) for v in wheel_command_m_s),
            *(w.current_a for w in wheels),
            *(w.velocity_m_s for w in wheels),
            *(w.tendon_length_m for w in motors.winches),
        ]
        return self._x


assert len(WHEELS) == 4 and len(WINCHES) == 2
