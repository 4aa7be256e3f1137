"""The daemon's 21 inputs are the training pipeline's: the live record goes through the same functions, and a
record logged, read back and built by policy.data gives the very same vector."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.interfaces import ImuSample, MotorSample, WheelState, WinchState
from goatd.base.contract import N_INPUTS
from goatd.base.formats.robot_log import RobotLogWriter, read_robot_log
from goatd.base.formats.sensors import sensors_arrays, sensors_problem
from goatd.daemon.inputs import InputVector, inputs_from_record, sensors_record
from goatd.daemon.telemetry import dumps
from policy.inputs import GRAVITY_M_S2, sensor_inputs

pytestmark = pytest.mark.timeout(30)


def _imu(quaternion: tuple[float, float, float, float], accel: tuple[float, float, float]) -> ImuSample:
    return ImuSample(
        t_s=10.0,
        packet_counter=7,
        sample_time_s=1.25,
        quaternion_wxyz=quaternion,
        acceleration_m_s2=accel,
        free_acceleration_m_s2=(0.01, -0.02, 0.03),
        rate_of_turn_rad_s=(0.1, -0.2, 0.3),
        status_word=0,
    )


def _motors() -> MotorSample:
    return MotorSample(
        t_s=10.0,
        wheels=tuple(WheelState(velocity_m_s=0.1 * (i + 1), current_a=-0.05 * (i + 1)) for i in range(4)),
        winches=(WinchState(1.11, 0.0, 0.2), WinchState(1.13, 0.0, 0.3)),
    )


def _record(imu: ImuSample | None, motors: MotorSample | None = None) -> dict[str, object]:
    return sensors_record(
        seq=3,
        t_unix_s=1_800_000_000.5,
        imu=imu,
        imu_age_s=0.004,
        motors=_motors() if motors is None else motors,
        wheel_command_m_s=(0.2, 0.25),
        winch_command_m=(1.12, 1.12),
        faults=(),
    )


def test_the_record_is_a_valid_sensors_record() -> None:
    assert sensors_problem(_record(_imu((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))) is None
    assert sensors_problem(_record(None)) is None


def test_level_and_still_reads_gravity_down_and_no_linear_acceleration() -> None:
    x = inputs_from_record(_record(_imu((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, GRAVITY_M_S2))))
    assert x.shape == (N_INPUTS,)
    np.testing.assert_allclose(x[0:3], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(x[3:6], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(x[6:9], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(x[9:11], [0.2, 0.25])
    np.testing.assert_allclose(x[11:15], [-0.05, -0.10, -0.15, -0.20])
    np.testing.assert_allclose(x[15:19], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(x[19:21], [1.11, 1.13])


def test_gravity_equals_the_drivers_own_formula_for_a_tilted_unnormalised_quaternion() -> None:
    imu = _imu((0.9, 0.2, -0.3, 0.1), (1.0, -2.0, 9.0))
    x = inputs_from_record(_record(imu))
    np.testing.assert_allclose(x[0:3], imu.gravity_direction, rtol=1e-12)
    np.testing.assert_allclose(x[3:6], np.array(imu.acceleration_m_s2) + GRAVITY_M_S2 * x[0:3], rtol=1e-12)
    assert np.linalg.norm(x[0:3]) == pytest.approx(1.0)


def test_no_imu_sample_yet_gives_nan_imu_inputs_only() -> None:
    x = inputs_from_record(_record(None))
    assert np.isnan(x[0:9]).all()
    assert np.isfinite(x[9:]).all()


def test_logged_and_read_back_the_training_pipeline_builds_identical_inputs(tmp_path: Path) -> None:
    """What `goatd record` would log of the daemon's sensors messages trains on exactly what the daemon stepped."""
    rng = np.random.default_rng(5)
    records = []
    for seq in range(20):
        q = rng.normal(size=4)
        imu = _imu(
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            (float(rng.normal()), float(rng.normal()), 9.81 + float(rng.normal())),
        )
        motors = MotorSample(
            t_s=1.0,
            wheels=tuple(WheelState(float(rng.normal()), float(rng.normal())) for _ in range(4)),
            winches=tuple(WinchState(float(rng.uniform(0.6, 1.7)), 0.0, 0.1) for _ in range(2)),
        )
        record = sensors_record(
            seq=seq,
            t_unix_s=1_800_000_000.0 + 0.05 * seq,
            imu=imu,
            imu_age_s=0.003,
            motors=motors,
            wheel_command_m_s=(float(rng.normal()), float(rng.normal())),
            winch_command_m=(1.0, 1.0),
            faults=("imu.stale",) if seq == 4 else (),
        )
        records.append(record)
    live = np.stack([inputs_from_record(r) for r in records])

    path = tmp_path / "log.jsonl.gz"
    with RobotLogWriter(path, robot_id="t", source="test", meta={}) as writer:
        for r in records:
            # As published: the daemon's JSON, parsed by a recorder.
            writer.write("sensors", float(r["t"]), json.loads(dumps(r)))
    logged = read_robot_log(path).records("sensors")
    trained = sensor_inputs(sensors_arrays(logged))
    np.testing.assert_array_equal(live, trained)


def test_a_failed_motor_read_has_no_wheel_inputs() -> None:
    record = sensors_record(
        seq=0,
        t_unix_s=1.0,
        imu=_imu((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81)),
        imu_age_s=math.inf,
        motors=None,
        wheel_command_m_s=(0.0, 0.0),
        winch_command_m=(1.0, 1.0),
    )
    x = inputs_from_record(record)
    assert np.isnan(x[11:21]).all() and np.isfinite(x[0:11]).all()
    assert b'"age_s":null' in dumps(record)


_reading = st.one_of(
    st.floats(-20.0, 20.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300]),
)


@settings(max_examples=300, deadline=None)
@given(
    quaternion=st.one_of(st.tuples(_reading, _reading, _reading, _reading), st.just((0.0, 0.0, 0.0, 0.0))),
    accel=st.tuples(_reading, _reading, _reading),
    rate=st.tuples(_reading, _reading, _reading),
    wheels=st.lists(st.tuples(_reading, _reading), min_size=4, max_size=4),
    tendons=st.tuples(_reading, _reading),
    command=st.tuples(_reading, _reading),
    with_imu=st.booleans(),
)
def test_the_ticks_input_vector_is_the_records_bit_for_bit(
    *,
    quaternion: tuple[float, float, float, float],
    accel: tuple[float, float, float],
    rate: tuple[float, float, float],
    wheels: list[tuple[float, float]],
    tendons: tuple[float, float],
    command: tuple[float, float],
    with_imu: bool,
) -> None:
    """The daemon steps InputVector's vector and publishes the record: the two are one reading, to the bit (NaN
    where the pipeline has NaN, whatever the readings, non-finite and zero quaternions included)."""
    imu = ImuSample(10.0, 7, 1.25, quaternion, accel, (0.0, 0.0, 0.0), rate, 0) if with_imu else None
    motors = MotorSample(
        t_s=10.0,
        wheels=tuple(WheelState(velocity_m_s=v, current_a=a) for v, a in wheels),
        winches=tuple(WinchState(length, 0.0, 0.0) for length in tendons),
    )
    record = sensors_record(
        seq=1,
        t_unix_s=1e9,
        imu=imu,
        imu_age_s=0.004,
        motors=motors,
        wheel_command_m_s=command,
        winch_command_m=(1.0, 1.0),
    )
    with np.errstate(all="ignore"):
        expected = inputs_from_record(record)
        vector = InputVector().fill(imu=imu, motors=motors, wheel_command_m_s=command)
    assert vector.shape == (N_INPUTS,) and vector.dtype == np.float64
    same = (vector == expected) | (np.isnan(vector) & np.isnan(expected))
    assert same.all(), f"differs at {np.flatnonzero(~same)}: {vector[~same]} against {expected[~same]}"
    # Bit for bit, signed zeros included, wherever the value is a number.
    numbers = ~np.isnan(expected)
    assert np.array_equal(vector[numbers].view(np.int64), expected[numbers].view(np.int64))
