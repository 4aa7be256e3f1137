"""The real XsensMti driver against the emulator over a pty (pyserial end to end, nothing mocked)."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from drivers.errors import ImuDeviceError, ImuNoAnswer, PortError
from drivers.fake.mti import FakeMti
from drivers.fake.pty import PtyPort
from drivers.xsens import mtdata2
from drivers.xsens.messages import Mid
from drivers.xsens.mti import XsensMti
from drivers.xsens.settings import ImuSettings
from drivers.xsens.xbus import XbusParser, build_frame

BAUD = 921600
RATE_HZ = 200


def wait_until(predicate: Callable[[], bool], timeout_s: float = 2.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def fake() -> Iterator[FakeMti]:
    # Streams at another rate than the driver will ask for, so applying the configuration is observable.
    with FakeMti(baudrate=BAUD, rate_hz=50.0, seed=2) as device:
        yield device


@pytest.fixture
def imu(fake: FakeMti) -> Iterator[XsensMti]:
    with XsensMti(ImuSettings(port=fake.path, baudrate=BAUD, rate_hz=RATE_HZ, ack_timeout_s=0.5)) as driver:
        assert wait_until(lambda: driver.stats().frames >= 20)
        yield driver


def test_configuration_sequence_and_streaming(fake: FakeMti, imu: XsensMti) -> None:
    mids = fake.received_mids()
    assert mids[0] == Mid.GO_TO_CONFIG
    assert mids.index(Mid.SET_OUTPUT_CONFIGURATION) < mids.index(Mid.GO_TO_MEASUREMENT)
    assert mids[-1] == Mid.GO_TO_MEASUREMENT
    assert fake.output_configuration == mtdata2.standard_output_configuration(RATE_HZ)
    assert imu.info is not None and imu.info.product_code.startswith("MTi")
    sample = imu.latest()
    assert sample is not None
    assert sample.quaternion_wxyz == (1.0, 0.0, 0.0, 0.0)
    assert sample.acceleration_m_s2[2] == pytest.approx(9.81, abs=0.05)
    assert sample.gravity_direction == pytest.approx((0.0, 0.0, -1.0))
    assert sample.sample_time_s > 0 and sample.packet_counter >= 0
    assert imu.age_s() < 0.5
    assert imu.connected and imu.error is None


def test_measured_rate_matches_configuration(imu: XsensMti) -> None:
    time.sleep(1.0)
    stats = imu.stats()
    # Arrival-time rate over a 1 s window: a stalled and then bursting reader (a loaded CI machine, an emulator
    # sharing the process) skews it by some percent; the zero gaps below say no sample was actually lost.
    assert stats.rate_hz == pytest.approx(RATE_HZ, rel=0.15)
    assert (stats.bad_checksums, stats.counter_gaps) == (0, 0)


def _recovers(imu: XsensMti, frames_before: int) -> bool:
    return wait_until(lambda: imu.stats().frames >= frames_before + 20)


def test_garbage_burst_counts_a_resync_and_recovers(fake: FakeMti, imu: XsensMti) -> None:
    before = imu.stats()
    fake.garbage_burst(300)
    assert wait_until(lambda: imu.stats().resyncs > before.resyncs)
    assert _recovers(imu, imu.stats().frames)


def test_bad_checksums_are_counted_and_streaming_recovers(fake: FakeMti, imu: XsensMti) -> None:
    before = imu.stats()
    fake.bad_checksums(4)
    assert wait_until(lambda: imu.stats().bad_checksums >= before.bad_checksums + 4)
    assert _recovers(imu, imu.stats().frames)
    # A corrupted frame is a lost sample: the packet counter says so too.
    assert imu.stats().counter_gaps >= before.counter_gaps + 4


def test_packet_counter_gap_is_counted(fake: FakeMti, imu: XsensMti) -> None:
    before = imu.stats().counter_gaps
    fake.gap(7)
    assert wait_until(lambda: imu.stats().counter_gaps == before + 7)
    assert _recovers(imu, imu.stats().frames)


def test_counter_wrap_around_is_not_a_gap(fake: FakeMti, imu: XsensMti) -> None:
    latest = imu.latest()
    assert latest is not None
    fake.gap(0xFFFF - latest.packet_counter - 30)  # lands the counter just before the wrap
    assert wait_until(lambda: (s := imu.latest()) is not None and s.packet_counter < 1000, timeout_s=3.0)
    gaps = imu.stats().counter_gaps
    time.sleep(0.1)
    assert imu.stats().counter_gaps == gaps


def test_disconnect_is_flagged_without_hanging(fake: FakeMti) -> None:
    imu = XsensMti(ImuSettings(port=fake.path, baudrate=BAUD, rate_hz=RATE_HZ))
    imu.start()
    assert wait_until(lambda: imu.stats().frames > 5)
    fake.disconnect()
    assert wait_until(lambda: not imu.connected)
    assert isinstance(imu.error, PortError)
    assert imu.latest() is not None  # the last sample stays readable; age_s() grows
    started = time.monotonic()
    imu.close()
    imu.close()
    assert time.monotonic() - started < 1.5


def test_a_replugged_device_is_reopened_and_configured_again_at_the_same_path(tmp_path: Path) -> None:
    # The link stands for /dev/serial/by-id/...: udev points it at whatever tty the re-plugged adapter gets.
    link = tmp_path / "imu"
    with FakeMti(baudrate=BAUD, rate_hz=50.0, seed=3) as first:
        link.symlink_to(first.path)
        imu = XsensMti(ImuSettings(port=str(link), baudrate=BAUD, rate_hz=RATE_HZ, ack_timeout_s=0.5))
        imu.start()
        try:
            assert wait_until(lambda: imu.stats().frames > 5)
            first.disconnect()
            assert wait_until(lambda: imu.lost_since_s is not None)
            assert isinstance(imu.error, PortError) and not imu.connected
            time.sleep(0.5)  # unplugged for a while: the reopen attempts find nothing
            assert imu.lost_since_s is not None
            with FakeMti(baudrate=BAUD, rate_hz=50.0, seed=4) as second:
                link.unlink()
                link.symlink_to(second.path)
                assert wait_until(lambda: imu.lost_since_s is None, timeout_s=5.0)
                frames = imu.stats().frames
                assert wait_until(lambda: imu.stats().frames > frames + 20)
                assert imu.connected and imu.error is None and imu.stats().reopens == 1
                # Configured again, not just read: the new device streams at the driver's rate.
                assert second.output_configuration == mtdata2.standard_output_configuration(RATE_HZ)
        finally:
            started = time.monotonic()
            imu.close()
            assert time.monotonic() - started < 1.5


def test_close_while_reopening_returns_promptly(fake: FakeMti) -> None:
    imu = XsensMti(ImuSettings(port=fake.path, baudrate=BAUD, rate_hz=RATE_HZ))
    imu.start()
    assert wait_until(lambda: imu.stats().frames > 5)
    fake.disconnect()
    assert wait_until(lambda: imu.lost_since_s is not None)
    started = time.monotonic()
    imu.close()
    assert time.monotonic() - started < 1.5


def test_latest_and_age_never_take_the_lock(imu: XsensMti) -> None:
    results: list[object] = []
    with imu._lock:  # the reader is now stalled; latest() must not care
        reader = threading.Thread(target=lambda: results.extend([imu.latest(), imu.age_s()]))
        reader.start()
        reader.join(timeout=1.0)
        assert not reader.is_alive()
    assert results[0] is not None


def test_no_configure_uses_the_stored_stream() -> None:
    with (
        FakeMti(baudrate=BAUD, rate_hz=100.0) as device,
        XsensMti(ImuSettings(port=device.path, baudrate=BAUD, configure=False)) as imu,
    ):
        assert wait_until(lambda: imu.stats().frames >= 10)
        assert device.received_mids() == ()
        assert imu.info is None


def test_silent_device_raises_no_answer_within_the_timeout() -> None:
    port = PtyPort()  # nobody serves it
    try:
        imu = XsensMti(ImuSettings(port=port.path, ack_timeout_s=0.1))
        started = time.monotonic()
        with pytest.raises(ImuNoAnswer, match=port.path) as info:
            imu.start()
        assert time.monotonic() - started < 3 * 0.1 + 0.5
        assert "GoToConfig" in str(info.value)
        imu.close()
    finally:
        port.close()


def test_error_reply_raises_device_error() -> None:
    port = PtyPort()
    stop = threading.Event()

    def refuse_everything() -> None:
        parser = XbusParser()
        while not stop.is_set():
            for _ in parser.feed(port.read(0.05)):
                port.write(build_frame(Mid.ERROR, b"\x04"))

    server = threading.Thread(target=refuse_everything, daemon=True)
    server.start()
    try:
        with pytest.raises(ImuDeviceError, match="GoToConfig"):
            XsensMti(ImuSettings(port=port.path, ack_timeout_s=0.5)).start()
    finally:
        stop.set()
        server.join(timeout=1.0)
        port.close()


def test_missing_port_raises_port_error() -> None:
    with pytest.raises(PortError, match="/dev/does-not-exist"):
        XsensMti(ImuSettings(port="/dev/does-not-exist")).start()


def _reads_per_frame(adapter_latency_s: float, seconds: float = 1.0) -> tuple[float, int]:
    """The driver's reads per frame, and its counter gaps, over ``seconds`` of a 100 Hz stream at 115200 bit/s
    that the emulator hands over in ``adapter_latency_s`` pieces (an FTDI's 1 ms latency timer: 11 bytes)."""
    with (
        FakeMti(baudrate=115200, rate_hz=100.0, seed=5, adapter_latency_s=adapter_latency_s) as device,
        XsensMti(ImuSettings(port=device.path, baudrate=115200, rate_hz=100, ack_timeout_s=0.5)) as driver,
    ):
        assert wait_until(lambda: driver.stats().frames >= 10)
        before = driver.stats()
        time.sleep(seconds)
        after = driver.stats()
    return (after.reads - before.reads) / max(1, after.frames - before.frames), after.counter_gaps


def test_a_frame_handed_over_in_pieces_does_not_wake_the_reader_for_every_piece() -> None:
    """88 bytes in 1 ms pieces are eight pieces, and reading each as it comes took 15-16 reads a frame (a first
    byte, then the rest of its piece). The reader sleeps while the rest of a begun frame is on the wire: about 4.
    A stalled host only lowers the count (the pieces pile up and are read together)."""
    reads, gaps = _reads_per_frame(0.001)
    assert reads <= 6.0 and gaps == 0


def test_the_emulator_hands_a_write_over_in_pieces_at_their_wire_times() -> None:
    port = PtyPort(115200, adapter_latency_s=0.001)
    client = os.open(port.path, os.O_RDWR | os.O_NOCTTY)
    try:
        started = time.monotonic()
        writer = threading.Thread(target=port.write, args=(bytes(range(88)),))
        writer.start()
        pieces: list[bytes] = []
        while sum(map(len, pieces)) < 88 and time.monotonic() - started < 2.0:
            pieces.append(os.read(client, 4096))
        writer.join(timeout=2.0)
        took_s = time.monotonic() - started
    finally:
        os.close(client)
        port.close()
    assert b"".join(pieces) == bytes(range(88))
    assert len(pieces) >= 2  # a reader this eager sees several of the eight pieces apart
    assert took_s >= 88 * 10 / 115200 * 0.9  # no sooner than the wire allows
