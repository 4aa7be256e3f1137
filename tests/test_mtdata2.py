"""MTData2 items, the output configuration payload, and the gravity direction derived from a sample."""

from __future__ import annotations

import contextlib
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import FrameError
from drivers.interfaces import ImuSample
from drivers.xsens import mtdata2
from drivers.xsens.mtdata2 import EVERY_PACKET_HZ, STANDARD_XDIS, MtData2, Xdi
from drivers.xsens.xbus import build_frame, decode_frame

EXAMPLE = bytes.fromhex(
    "FA FF 36 44 10 20 02 00 01 10 60 04 00 00 27 10 20 10 10 3F 80 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 40 20 0C 00 00 00 00 00 00 00 00 41 1C F5 C3 80 20 0C 00 00 00 00 00 00 00 00 00 00 00 00 E0 20 04 00 00"
    " 00 03 76"
)
EXAMPLE_XDIS = (
    Xdi.PACKET_COUNTER,
    Xdi.SAMPLE_TIME_FINE,
    Xdi.QUATERNION,
    Xdi.ACCELERATION,
    Xdi.RATE_OF_TURN,
    Xdi.STATUS_WORD,
)
G_F32 = struct.unpack(">f", struct.pack(">f", 9.81))[0]
PROPERTY = settings(deadline=None, max_examples=150)

finite = st.floats(allow_nan=False, allow_infinity=False, width=32)
vec3 = st.tuples(finite, finite, finite)


def test_example_frame_decodes_field_by_field() -> None:
    data = mtdata2.decode(decode_frame(EXAMPLE).payload)
    assert data == MtData2(
        packet_counter=1,
        sample_time_fine=10_000,
        quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
        acceleration_m_s2=(0.0, 0.0, G_F32),
        rate_of_turn_rad_s=(0.0, 0.0, 0.0),
        status_word=3,
    )
    assert data.sample_time_fine is not None
    assert data.sample_time_fine * mtdata2.SAMPLE_TIME_FINE_TICK_S == pytest.approx(1.0)


def test_example_frame_is_reproduced_byte_for_byte() -> None:
    data = MtData2(1, 10_000, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81), None, (0.0, 0.0, 0.0), 3)
    assert build_frame(0x36, mtdata2.encode(data, EXAMPLE_XDIS)) == EXAMPLE


def test_standard_frame_is_88_bytes() -> None:
    data = MtData2(0, 0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)
    assert len(build_frame(0x36, mtdata2.encode(data, STANDARD_XDIS))) == 88


def test_unknown_and_other_format_items_are_skipped_by_size() -> None:
    payload = (
        b"\x08\x10\x04"
        + bytes(4)  # Temperature: not decoded
        + b"\x20\x14\x10"
        + bytes(16)  # Quaternion in NED: a format this driver does not read
        + mtdata2.encode(MtData2(packet_counter=7), [Xdi.PACKET_COUNTER])
    )
    data = mtdata2.decode(payload)
    assert data.packet_counter == 7
    assert data.quaternion_wxyz is None
    assert data.skipped == (0x0810, 0x2014)


def test_float64_variant_decodes_into_the_same_field() -> None:
    payload = b"\x80\x23\x18" + struct.pack(">3d", 0.1, -0.2, 0.3)
    assert mtdata2.decode(payload).rate_of_turn_rad_s == (0.1, -0.2, 0.3)


@pytest.mark.parametrize(
    "payload",
    [b"\x10", b"\x10\x20", b"\x10\x20\x02\x00", b"\x10\x20\x03\x00\x00\x00", b"\x20\x10\x0c" + bytes(12)],
)
def test_malformed_items_raise_frame_error(payload: bytes) -> None:
    with pytest.raises(FrameError):
        mtdata2.decode(payload)


def test_encode_rejects_missing_and_unknown_items() -> None:
    with pytest.raises(ValueError):
        mtdata2.encode(MtData2(), [Xdi.QUATERNION])
    with pytest.raises(ValueError):
        mtdata2.encode(MtData2(packet_counter=1), [0x0810])
    with pytest.raises(ValueError):
        mtdata2.encode(MtData2(packet_counter=70_000), [Xdi.PACKET_COUNTER])


def test_output_configuration_uses_every_packet_for_timestamps() -> None:
    config = mtdata2.standard_output_configuration(100)
    assert dict(config)[Xdi.PACKET_COUNTER] == dict(config)[Xdi.SAMPLE_TIME_FINE] == EVERY_PACKET_HZ
    assert {hz for xdi, hz in config if xdi not in (Xdi.PACKET_COUNTER, Xdi.SAMPLE_TIME_FINE)} == {100}
    raw = mtdata2.encode_output_configuration(config)
    assert raw[:4] == b"\x10\x20\xff\xff"
    assert mtdata2.decode_output_configuration(raw) == config
    with pytest.raises(FrameError):
        mtdata2.decode_output_configuration(raw[:-1])


@PROPERTY
@given(
    counter=st.integers(0, 0xFFFF),
    stf=st.integers(0, 0xFFFF_FFFF),
    quat=st.tuples(finite, finite, finite, finite),
    acc=vec3,
    free=vec3,
    gyro=vec3,
    status=st.integers(0, 0xFFFF_FFFF),
    order=st.permutations(STANDARD_XDIS),
)
def test_round_trip(
    *,
    counter: int,
    stf: int,
    quat: tuple[float, float, float, float],
    acc: mtdata2.Vec3,
    free: mtdata2.Vec3,
    gyro: mtdata2.Vec3,
    status: int,
    order: list[Xdi],
) -> None:
    data = MtData2(counter, stf, quat, acc, free, gyro, status)
    assert mtdata2.decode(mtdata2.encode(data, order)) == data


@PROPERTY
@given(st.binary(max_size=300))
def test_decode_raises_only_frame_error(payload: bytes) -> None:
    with contextlib.suppress(FrameError):
        mtdata2.decode(payload)


@PROPERTY
@given(st.lists(st.tuples(st.integers(0, 0xFFFF), st.binary(max_size=40)), max_size=8))
def test_well_formed_items_never_raise_unless_a_known_item_has_the_wrong_size(items: list[tuple[int, bytes]]) -> None:
    payload = b"".join(struct.pack(">HB", xdi, len(data)) + data for xdi, data in items)
    try:
        mtdata2.decode(payload)
    except FrameError:
        assert any(mtdata2.is_decoded(xdi) for xdi, _ in items)


# --- gravity direction --------------------------------------------------------------------------------------


def _sample(q: tuple[float, float, float, float]) -> ImuSample:
    return ImuSample(0.0, 0, 0.0, q, (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)


unit = st.floats(-1.0, 1.0)


@PROPERTY
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 1e-3))
def test_gravity_direction_matches_reference_formula(q: tuple[float, float, float, float]) -> None:
    norm = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / norm for c in q)
    # Reference: up = (2(xz − wy), 2(yz + wx), 1 − 2(x² + y²)), gravity = −g·up.
    up = (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    got = _sample(q).gravity_direction
    assert got == pytest.approx(tuple(-c for c in up), abs=1e-9)
    # Independently: the ENU down axis taken into the sensor frame with the rotation matrix's transpose.
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(got, rot.T @ np.array([0.0, 0.0, -1.0]), atol=1e-9)
    assert math.isclose(math.hypot(*got), 1.0, abs_tol=1e-9)


def test_gravity_direction_level_and_tilted() -> None:
    assert _sample((1.0, 0.0, 0.0, 0.0)).gravity_direction == pytest.approx((0.0, 0.0, -1.0))
    # Rolled +90° about x: the sensor's y axis points up, so gravity lies along −y in the sensor frame.
    half = math.sqrt(0.5)
    assert _sample((half, half, 0.0, 0.0)).gravity_direction == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)
    assert all(math.isnan(c) for c in _sample((0.0, 0.0, 0.0, 0.0)).gravity_direction)
