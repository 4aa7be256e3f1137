"""Property test of the driver's receive path: dynamixel-sdk's rxPacket behind MotorLink, fed hostile bytes.

A scripted "motor" on a pty answers each request with random, truncated or corrupted bytes around a valid status
packet. Whatever arrives, only the project's own typed errors may escape, and the next clean exchange succeeds.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.dynamixel.control_table import REGISTERS, Instruction
from drivers.dynamixel.link import SYNC_READ_ADDRESS, SYNC_READ_SIZES, MotorLink
from drivers.dynamixel.protocol import Packet, PacketParser, build_status
from drivers.errors import DriverError, FrameError
from drivers.fake.pty import PtyPort

MOTOR_ID = 7
REGISTER = REGISTERS["present_temperature"]
VALUE = 37

pytestmark = pytest.mark.timeout(120)


class ScriptedMotor:
    """Answers every request with the next scripted bytes (empty: stays silent), except the link's
    resynchronising read after a failure (drivers.dynamixel.link.SYNC_READ_SIZES), which it answers as a motor
    would: the hostile bytes are for the read under test, not for the handshake that follows a failed one."""

    def __init__(self) -> None:
        self.port = PtyPort()
        self.reply = b""
        self._parser = PacketParser()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.port.read(0.02)
                if not data:
                    continue
                for request in self._parser.feed(data):
                    size = _resync_size(request)
                    if size is not None:
                        self.port.write(build_status(MOTOR_ID, 0, bytes(size)))
                    elif self.reply:
                        self.port.write(self.reply)
            except DriverError:
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.port.close()


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[ScriptedMotor, MotorLink]]:
    motor = ScriptedMotor()
    # The scripted motor shares this process and its GIL: generous reply timeouts keep a loaded machine's
    # scheduling from passing for a silent motor (the hostile bytes, not the timing, are under test).
    link = MotorLink(motor.port.path, 1_000_000, latency_timer_s=0.016, reply_margin_s=0.02)
    link.open()
    try:
        yield motor, link
    finally:
        link.close()
        motor.close()


VALID = build_status(MOTOR_ID, 0, bytes([VALUE]))


def _resync_size(request: Packet | FrameError) -> int | None:
    if not isinstance(request, Packet) or request.instruction != Instruction.READ or len(request.params) != 4:
        return None
    address, size = int.from_bytes(request.params[:2], "little"), int.from_bytes(request.params[2:], "little")
    return size if address == SYNC_READ_ADDRESS and size in SYNC_READ_SIZES else None


def _damage(data: bytes, cut: int | None, flips: list[tuple[int, int]]) -> bytes:
    damaged = bytearray(data if cut is None else data[: cut % (len(data) + 1)])
    for index, value in flips:
        if damaged:
            damaged[index % len(damaged)] = value
    return bytes(damaged)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    before=st.binary(max_size=40),
    after=st.binary(max_size=20),
    cut=st.none() | st.integers(min_value=0, max_value=64),
    flips=st.lists(st.tuples(st.integers(min_value=0, max_value=255), st.integers(0, 255)), max_size=3),
)
def test_hostile_replies_raise_only_driver_errors_and_the_link_recovers(
    rig: tuple[ScriptedMotor, MotorLink], before: bytes, after: bytes, cut: int | None, flips: list[tuple[int, int]]
) -> None:
    motor, link = rig
    motor.reply = before + _damage(VALID, cut, flips) + after
    try:
        value = link.read(MOTOR_ID, REGISTER)
    except DriverError:
        pass  # a typed error naming the motor is the contract; anything else fails the test
    else:
        # Garbage may hide the packet, but a value that comes back must be the true one or a checksummed lie.
        assert 0 <= value <= 0xFF
    motor.reply = VALID
    assert link.read(MOTOR_ID, REGISTER) == VALUE


@pytest.mark.parametrize(
    "reply",
    [
        build_status(MOTOR_ID, 0, b""),  # a valid packet too short for the read: IndexError inside the SDK
        build_status(MOTOR_ID + 1, 0, bytes([VALUE])),  # another motor's answer
        build_status(MOTOR_ID, 0, bytes([VALUE, 0, 0, 0])),  # longer than asked for
    ],
)
def test_well_formed_but_wrong_replies_are_typed_errors(rig: tuple[ScriptedMotor, MotorLink], reply: bytes) -> None:
    motor, link = rig
    motor.reply = reply
    with pytest.raises(DriverError):
        link.read(MOTOR_ID, REGISTER)
    motor.reply = VALID
    assert link.read(MOTOR_ID, REGISTER) == VALUE
