"""The low-latency port handler: its timeout arithmetic, that it waits in the kernel, and its error mapping."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler

from drivers.dynamixel.port import LowLatencyPortHandler, reply_timeout_s
from drivers.errors import PortError
from drivers.fake.pty import PtyPort

pytestmark = pytest.mark.timeout(10)


@pytest.fixture
def pty() -> Iterator[PtyPort]:
    port = PtyPort()
    yield port
    port.close()


@pytest.fixture
def handler(pty: PtyPort) -> Iterator[LowLatencyPortHandler]:
    port = LowLatencyPortHandler(pty.path, latency_timer_s=0.001)
    assert port.setBaudRate(1_000_000)  # a pty refuses low-latency mode: opening must not care
    yield port
    port.closePort()


def test_timeout_is_wire_time_plus_two_latency_periods_plus_margin() -> None:
    # Fast Sync Read of 6 x 10 bytes: 20-byte request, 8 + 6 x 14 = 92-byte reply.
    assert reply_timeout_s(20, 92, 1_000_000, 0.001, 0.0005) == pytest.approx(112e-5 + 0.002 + 0.0005)
    assert reply_timeout_s(0, 14, 57600, 0.016, 0.0) == pytest.approx(14 * 10 / 57600 + 0.032)


def test_packet_timeout_counts_the_instruction_just_sent(handler: LowLatencyPortHandler) -> None:
    handler.writePort([0] * 20)
    handler.setPacketTimeout(92)
    expected_ms = reply_timeout_s(20, 92, 1_000_000, 0.001, handler.margin_s) * 1000.0
    assert handler.packet_timeout == pytest.approx(expected_ms)
    assert handler.getTimeSinceStart() >= 0.0


def test_waiting_for_a_missing_reply_sleeps_instead_of_spinning(pty: PtyPort) -> None:
    port = LowLatencyPortHandler(pty.path, latency_timer_s=0.015)
    port.setBaudRate(1_000_000)
    try:
        ph = PacketHandler(2.0)
        cpu0, wall0 = time.process_time(), time.monotonic()
        _, result, _ = ph.ping(port, 1)  # nobody answers on the master side
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    finally:
        port.closePort()
    assert result == COMM_RX_TIMEOUT
    assert 0.030 <= wall < 0.5, "timeout should be 2 x 15 ms + wire time + margin (upper bound: a loaded CI)"
    assert cpu < 0.25 * wall, f"{cpu * 1e3:.1f} ms CPU in {wall * 1e3:.1f} ms of waiting"


def test_reply_arriving_mid_wait_is_returned_at_once(pty: PtyPort, handler: LowLatencyPortHandler) -> None:
    handler.latency_timer_s = 0.200  # a reply deadline of ~0.4 s, far from the reply 10 ms in
    # A real status packet to Ping ID 1 (model 1020, firmware 46), built with the SDK's own CRC.
    ph = PacketHandler(2.0)
    body = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0xFC, 0x03, 0x2E]
    crc = ph.updateCRC(0, body, len(body))
    reply = bytes([*body, crc & 0xFF, crc >> 8])
    threading.Timer(0.010, pty.write, args=(reply,)).start()
    start = time.monotonic()
    model, result, error = ph.ping(handler, 1)
    elapsed = time.monotonic() - start
    assert (result, error, model) == (COMM_SUCCESS, 0, 1020)
    assert elapsed < 0.200, f"reply at 10 ms was returned after {elapsed * 1e3:.1f} ms"


def test_opening_a_missing_device_is_a_port_error() -> None:
    port = LowLatencyPortHandler("/dev/does-not-exist-goatd")
    with pytest.raises(PortError, match="does-not-exist-goatd"):
        port.setBaudRate(1_000_000)


def test_vanished_device_is_a_port_error_and_frees_the_port(pty: PtyPort, handler: LowLatencyPortHandler) -> None:
    pty.close()
    handler.is_using = True  # as the SDK leaves it mid-transaction
    handler.setPacketTimeout(11)
    with pytest.raises(PortError):
        for _ in range(3):  # the first read may still see the hang-up as readiness
            handler.readPort(11)
    assert handler.is_using is False


def test_closing_twice_is_harmless(handler: LowLatencyPortHandler) -> None:
    handler.closePort()
    handler.closePort()
    with pytest.raises(PortError, match="not open"):
        handler.writePort([0xFF])
