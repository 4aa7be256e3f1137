"""The MTi emulator, spoken to over its pty with plain pyserial and the Xbus codec (not the driver)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial

from drivers.fake.mti import DEVICE_ID, PRODUCT_CODE, FakeMti, ImuTruth
from drivers.xsens import mtdata2
from drivers.xsens.messages import ERROR_INVALID_MESSAGE, ERROR_INVALID_PARAMETER, Mid
from drivers.xsens.mtdata2 import Xdi
from drivers.xsens.xbus import Frame, XbusParser, build_frame


class Client:
    def __init__(self, path: str) -> None:
        self.port = serial.Serial(path, 115200, timeout=0.05)
        self.parser = XbusParser()

    def frames(self, duration_s: float) -> list[Frame]:
        end = time.monotonic() + duration_s
        out: list[Frame] = []
        while time.monotonic() < end:
            out += self.parser.feed(self.port.read(4096))
        return out

    def ask(self, mid: int, payload: bytes = b"", timeout_s: float = 1.0) -> Frame:
        self.port.write(build_frame(mid, payload))
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for frame in self.parser.feed(self.port.read(4096)):
                if frame.mid != Mid.MTDATA2:
                    return frame
        raise AssertionError(f"no reply to 0x{mid:02X}")


@pytest.fixture
def fake() -> Iterator[FakeMti]:
    with FakeMti(rate_hz=100.0, seed=1) as device:
        yield device


@pytest.fixture
def client(fake: FakeMti) -> Iterator[Client]:
    c = Client(fake.path)
    yield c
    c.port.close()


def test_streams_standard_items_at_rate(client: Client) -> None:
    frames = [f for f in client.frames(0.5) if f.mid == Mid.MTDATA2]
    assert 40 <= len(frames) <= 60
    samples = [mtdata2.decode(f.payload) for f in frames]
    counters = [s.packet_counter for s in samples]
    assert counters == list(range(counters[0], counters[0] + len(counters)))
    last = samples[-1]
    assert last.quaternion_wxyz == (1.0, 0.0, 0.0, 0.0)
    assert last.acceleration_m_s2 is not None and abs(last.acceleration_m_s2[2] - 9.81) < 0.05
    assert last.rate_of_turn_rad_s is not None and abs(last.rate_of_turn_rad_s[0] - 0.002) < 0.003
    assert last.status_word == 3


def test_config_mode_silences_stream_and_answers_requests(fake: FakeMti, client: Client) -> None:
    assert client.ask(Mid.GO_TO_CONFIG).mid == Mid.GO_TO_CONFIG_ACK
    client.frames(0.05)  # let frames already on the wire drain
    assert not [f for f in client.frames(0.2) if f.mid == Mid.MTDATA2]
    assert not fake.measuring
    assert client.ask(Mid.REQ_DID).payload == DEVICE_ID.to_bytes(4, "big")
    assert client.ask(Mid.REQ_PRODUCT_CODE).payload == PRODUCT_CODE
    assert client.ask(Mid.REQ_FW_REV).mid == Mid.FIRMWARE_REV
    unknown = client.ask(0x77)
    assert (unknown.mid, unknown.payload) == (Mid.ERROR, bytes([ERROR_INVALID_MESSAGE]))


def test_set_output_configuration_is_applied_and_echoed(fake: FakeMti, client: Client) -> None:
    client.ask(Mid.GO_TO_CONFIG)
    config = ((Xdi.PACKET_COUNTER, 0xFFFF), (Xdi.QUATERNION, 50))
    ack = client.ask(Mid.SET_OUTPUT_CONFIGURATION, mtdata2.encode_output_configuration(config))
    assert ack.mid == Mid.SET_OUTPUT_CONFIGURATION_ACK
    assert mtdata2.decode_output_configuration(ack.payload) == config
    assert client.ask(Mid.GO_TO_MEASUREMENT).mid == Mid.GO_TO_MEASUREMENT_ACK
    frames = [f for f in client.frames(0.5) if f.mid == Mid.MTDATA2]
    assert 20 <= len(frames) <= 30
    data = mtdata2.decode(frames[-1].payload)
    assert data.quaternion_wxyz is not None and data.acceleration_m_s2 is None and data.packet_counter is not None


def test_set_output_configuration_refused_in_measurement_and_when_invalid(client: Client) -> None:
    payload = mtdata2.encode_output_configuration(mtdata2.standard_output_configuration(100))
    assert client.ask(Mid.SET_OUTPUT_CONFIGURATION, payload).payload == bytes([ERROR_INVALID_MESSAGE])
    client.ask(Mid.GO_TO_CONFIG)
    bad = mtdata2.encode_output_configuration(((0x0810, 1),))  # an item the emulator cannot produce
    assert client.ask(Mid.SET_OUTPUT_CONFIGURATION, bad).payload == bytes([ERROR_INVALID_PARAMETER])


def test_rate_beyond_the_baud_drops_samples_like_the_device() -> None:
    # 400 Hz of 88-byte frames needs ~352 000 bit/s; 115 200 carries ~130 frames/s.
    with FakeMti(baudrate=115200, rate_hz=400.0) as device:
        client = Client(device.path)
        frames = [f for f in client.frames(0.6) if f.mid == Mid.MTDATA2]
        client.port.close()
    counters = [mtdata2.decode(f.payload).packet_counter or 0 for f in frames]
    assert 50 <= len(frames) <= 100
    assert counters[-1] - counters[0] > 1.8 * len(frames)  # the counter kept the device's 400 Hz
    assert device.samples_lost > 0


def test_motion_hook_drives_the_output() -> None:
    def spinning(t_s: float) -> ImuTruth:
        return ImuTruth((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0 + t_s))

    with FakeMti(rate_hz=100.0, motion=spinning, gyro_noise_rad_s=0.0, gyro_bias_rad_s=(0.0, 0.0, 0.0)) as device:
        client = Client(device.path)
        frames = [f for f in client.frames(0.3) if f.mid == Mid.MTDATA2]
        client.port.close()
    gyro_z = [(mtdata2.decode(f.payload).rate_of_turn_rad_s or (0.0, 0.0, 0.0))[2] for f in frames]
    assert gyro_z[0] >= 1.0 and gyro_z[-1] > gyro_z[0]


def test_start_in_config_mode_is_silent_until_go_to_measurement() -> None:
    with FakeMti(start_in_measurement=False) as device:
        client = Client(device.path)
        assert not client.frames(0.2)
        client.ask(Mid.GO_TO_MEASUREMENT)
        assert [f for f in client.frames(0.2) if f.mid == Mid.MTDATA2]
        client.port.close()


def test_nobody_reading_never_blocks_stop() -> None:
    device = FakeMti(baudrate=2_000_000, rate_hz=400.0)
    device.start()
    time.sleep(0.6)  # ~35 kB offered to a client that never opened the port
    started = time.monotonic()
    device.stop()
    device.stop()
    assert time.monotonic() - started < 1.0
    assert device.samples_lost > 0


def test_disconnect_closes_the_port(fake: FakeMti, client: Client) -> None:
    client.frames(0.05)
    fake.disconnect()
    with pytest.raises(serial.SerialException):
        client.frames(0.2)


def test_mute_sends_nothing_for_a_while_then_streams_on_with_the_counter_run_on(fake: FakeMti, client: Client) -> None:
    before = [mtdata2.decode(f.payload).packet_counter for f in client.frames(0.1) if f.mid == Mid.MTDATA2]
    fake.mute(0.4)
    time.sleep(0.05)  # frames already in the pty
    client.port.reset_input_buffer()
    client.parser = XbusParser()
    assert [f for f in client.frames(0.25) if f.mid == Mid.MTDATA2] == []
    after = [mtdata2.decode(f.payload).packet_counter for f in client.frames(0.4) if f.mid == Mid.MTDATA2]
    assert len(after) >= 15
    assert after[0] - before[-1] >= 30  # the muted window's samples were taken and lost, not delayed
    assert fake.samples_lost >= 30
