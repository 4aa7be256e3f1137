"""The emulated XM430-W350 bus, driven through the real dynamixel-sdk over its pseudo-terminal."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import dynamixel_sdk.port_handler
import pytest
import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupBulkWrite,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from drivers.dynamixel import protocol
from drivers.dynamixel.control_table import (
    PRESENT_BLOCK_ADDRESS,
    PRESENT_BLOCK_SIZE,
    REGISTERS,
    Instruction,
    OperatingMode,
)
from drivers.fake.motor_plant import FirstOrderPlant, MotorCommand, MotorPresent
from drivers.fake.xm430 import FakeXM430Bus

IDS = (11, 12, 13, 14, 21, 22)
ACCESS_ERROR, DATA_RANGE_ERROR, DATA_LENGTH_ERROR, DATA_LIMIT_ERROR = 7, 4, 5, 6
ALERT = 0x80


def addr(name: str) -> int:
    return REGISTERS[name].address


@dataclass
class Sdk:
    port: PortHandler
    ph: PacketHandler


SDK_LATENCY_TIMER_MS = 80
"""Reply timeout = 2 x this + 2 ms: wide enough for a loaded CI machine, short enough for the timeout tests."""
LATE_S = 0.35
"""A reply delay well past that timeout."""


@pytest.fixture(autouse=True)
def _sdk_timing(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    monkeypatch.setattr(dynamixel_sdk.port_handler, "LATENCY_TIMER", SDK_LATENCY_TIMER_MS)
    # The SDK busy-waits for replies holding the GIL; the default 5 ms switch interval would then delay each of
    # the emulator's replies by up to 5 ms.
    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    yield
    sys.setswitchinterval(previous)


@pytest.fixture
def bus() -> Iterator[FakeXM430Bus]:
    with FakeXM430Bus(IDS) as fake:
        yield fake


@pytest.fixture
def sdk(bus: FakeXM430Bus) -> Iterator[Sdk]:
    port = PortHandler(bus.path)
    assert port.openPort()
    yield Sdk(port, PacketHandler(2.0))
    port.closePort()


def torque_on_velocity_mode(sdk: Sdk, motor_id: int) -> None:
    assert sdk.ph.write1ByteTxRx(sdk.port, motor_id, addr("operating_mode"), OperatingMode.VELOCITY) == (0, 0)
    assert sdk.ph.write1ByteTxRx(sdk.port, motor_id, addr("torque_enable"), 1) == (0, 0)


# --- instructions -------------------------------------------------------------------------------------------


def test_ping_reports_model_and_firmware(sdk: Sdk) -> None:
    assert sdk.ph.ping(sdk.port, 11) == (1020, COMM_SUCCESS, 0)
    assert sdk.ph.ping(sdk.port, 99)[1] == COMM_RX_TIMEOUT


def test_broadcast_ping_finds_every_motor(sdk: Sdk) -> None:
    found, result = sdk.ph.broadcastPing(sdk.port)
    assert result == COMM_SUCCESS
    assert found == {i: [1020, 46] for i in IDS}


def test_read_write_and_signed_values(sdk: Sdk, bus: FakeXM430Bus) -> None:
    assert sdk.ph.read2ByteTxRx(sdk.port, 12, addr("model_number")) == (1020, 0, 0)
    assert sdk.ph.read4ByteTxRx(sdk.port, 12, addr("velocity_limit")) == (200, 0, 0)
    assert sdk.ph.write4ByteTxRx(sdk.port, 12, addr("goal_velocity"), (-150) & 0xFFFFFFFF) == (0, 0)
    assert sdk.ph.read4ByteTxRx(sdk.port, 12, addr("goal_velocity")) == ((-150) & 0xFFFFFFFF, 0, 0)
    assert bus.register(12, "goal_velocity") == -150
    assert sdk.ph.write2ByteTxRx(sdk.port, 12, addr("goal_current"), (-5) & 0xFFFF) == (0, 0)
    assert bus.register(12, "goal_current") == -5


def test_status_data_is_byte_stuffed_on_the_wire(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.set_register(13, "goal_position", 0x00FDFFFF)  # little-endian FF FF FD 00
    assert sdk.ph.read4ByteTxRx(sdk.port, 13, addr("goal_position")) == (0x00FDFFFF, 0, 0)


def test_write_rules(sdk: Sdk, bus: FakeXM430Bus) -> None:
    ph, port = sdk.ph, sdk.port
    torque_on_velocity_mode(sdk, 11)
    assert ph.write1ByteTxRx(port, 11, addr("return_delay_time"), 0) == (0, ACCESS_ERROR)  # EEPROM, torque on
    assert ph.write1ByteTxRx(port, 11, addr("present_temperature"), 1) == (0, ACCESS_ERROR)  # read-only
    assert ph.write4ByteTxRx(port, 11, 660, 0) == (0, DATA_RANGE_ERROR)  # beyond the table
    assert ph.write2ByteTxRx(port, 11, addr("goal_velocity"), 10) == (0, DATA_LENGTH_ERROR)  # half a register
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 201) == (0, DATA_LIMIT_ERROR)  # > Velocity Limit
    assert bus.register(11, "goal_velocity") == 0
    assert ph.write1ByteTxRx(port, 11, addr("torque_enable"), 0) == (0, 0)
    assert ph.write1ByteTxRx(port, 11, addr("return_delay_time"), 0) == (0, 0)  # EEPROM, torque off
    assert bus.register(11, "return_delay_time") == 0


def raw_exchange(port: PortHandler, frame: bytes, replies: int = 1, within_s: float = 1.0) -> list[protocol.Packet]:
    """Send one raw frame and collect up to ``replies`` status packets (fewer if none come within the time)."""
    port.ser.write(frame)
    parser = protocol.PacketParser()
    got: list[protocol.Packet] = []
    deadline = time.monotonic() + within_s
    while len(got) < replies and time.monotonic() < deadline:
        select.select([port.ser.fileno()], [], [], 0.05)
        got += [p for p in parser.feed(port.ser.read(4096)) if isinstance(p, protocol.Packet)]
    return got


def test_malformed_and_unknown_instructions_get_instruction_error(sdk: Sdk) -> None:
    # One at a time, as a half-duplex host sends: a request followed at once by another is not answered.
    read_with_3_parameters = raw_exchange(sdk.port, protocol.build_instruction(11, 0x02, b"\x84\x00\x04"))
    no_such_instruction = raw_exchange(sdk.port, protocol.build_instruction(11, 0x30))
    assert [(p.packet_id, p.error) for p in read_with_3_parameters + no_such_instruction] == [(11, 2), (11, 2)]


def test_broadcast_write_reaches_every_motor_without_status(sdk: Sdk, bus: FakeXM430Bus) -> None:
    assert sdk.ph.write1ByteTxOnly(sdk.port, 0xFE, addr("led"), 1) == COMM_SUCCESS
    time.sleep(0.02)
    assert sdk.port.ser.in_waiting == 0
    assert all(bus.register(i, "led") == 1 for i in IDS)


def test_sync_read_fast_sync_read_and_sync_write(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.counts.reset()
    group = GroupSyncRead(sdk.port, sdk.ph, addr("model_number"), 2)
    for i in IDS:
        assert group.addParam(i)
    assert group.txRxPacket() == COMM_SUCCESS
    assert all(group.getData(i, addr("model_number"), 2) == 1020 for i in IDS)
    assert group.fastSyncRead() == COMM_SUCCESS
    assert all(group.getData(i, addr("model_number"), 2) == 1020 for i in IDS)

    writer = GroupSyncWrite(sdk.port, sdk.ph, addr("goal_velocity"), 4)
    for n, i in enumerate(IDS[:4]):
        assert writer.addParam(i, ((n - 2) * 10 & 0xFFFFFFFF).to_bytes(4, "little"))
    assert writer.txPacket() == COMM_SUCCESS
    time.sleep(0.02)
    assert [bus.register(i, "goal_velocity") for i in IDS] == [-20, -10, 0, 10, 0, 0]
    counts = bus.counts()
    assert (counts["SYNC_READ"], counts["FAST_SYNC_READ"], counts["SYNC_WRITE"]) == (1, 1, 1)


def test_bulk_read_fast_bulk_read_and_bulk_write(sdk: Sdk, bus: FakeXM430Bus) -> None:
    writer = GroupBulkWrite(sdk.port, sdk.ph)
    assert writer.addParam(11, addr("led"), 1, [1])
    assert writer.addParam(12, addr("profile_velocity"), 4, [7, 0, 0, 0])
    assert writer.txPacket() == COMM_SUCCESS
    time.sleep(0.02)
    assert (bus.register(11, "led"), bus.register(12, "profile_velocity")) == (1, 7)

    reader = GroupBulkRead(sdk.port, sdk.ph)
    assert reader.addParam(11, addr("led"), 1)
    assert reader.addParam(12, addr("profile_velocity"), 4)
    assert reader.addParam(13, addr("present_input_voltage"), 2)
    for read in (reader.txRxPacket, reader.fastBulkRead):
        assert read() == COMM_SUCCESS
        assert reader.getData(11, addr("led"), 1) == 1
        assert reader.getData(12, addr("profile_velocity"), 4) == 7
        assert reader.getData(13, addr("present_input_voltage"), 2) == 120


def test_reboot_restores_ram_defaults(sdk: Sdk, bus: FakeXM430Bus) -> None:
    torque_on_velocity_mode(sdk, 14)
    assert sdk.ph.reboot(sdk.port, 14) == (COMM_SUCCESS, 0)
    assert bus.register(14, "torque_enable") == 0
    assert bus.register(14, "operating_mode") == OperatingMode.VELOCITY  # EEPROM survives


def test_reg_write_waits_for_action(sdk: Sdk, bus: FakeXM430Bus) -> None:
    assert sdk.ph.regWriteTxRx(sdk.port, 22, addr("profile_velocity"), 4, [9, 0, 0, 0]) == (COMM_SUCCESS, 0)
    assert (bus.register(22, "registered_instruction"), bus.register(22, "profile_velocity")) == (1, 0)
    assert sdk.ph.action(sdk.port, 0xFE) == COMM_SUCCESS  # broadcast: no status to wait for
    time.sleep(0.02)
    assert (bus.register(22, "registered_instruction"), bus.register(22, "profile_velocity")) == (0, 9)


def test_indirect_addressing(sdk: Sdk, bus: FakeXM430Bus) -> None:
    goal = addr("goal_position")
    for n in range(4):  # Indirect Address 1..4 -> the four bytes of Goal Position
        assert sdk.ph.write2ByteTxRx(sdk.port, 11, 168 + 2 * n, goal + n) == (0, 0)
    bus.set_register(11, "goal_position", 123456)  # the backdoor ignores the position limits
    assert sdk.ph.read4ByteTxRx(sdk.port, 11, 224) == (123456, 0, 0)
    assert sdk.ph.write4ByteTxRx(sdk.port, 11, 224, 5000) == (0, 6)  # beyond Max Position Limit
    assert sdk.ph.write4ByteTxRx(sdk.port, 11, 224, 4000) == (0, 0)
    assert bus.register(11, "goal_position") == 4000


def test_return_delay_time_is_honoured(sdk: Sdk, bus: FakeXM430Bus) -> None:
    for i in IDS:
        bus.set_register(i, "return_delay_time", 254)  # 508 us
    group = GroupSyncRead(sdk.port, sdk.ph, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
    for i in IDS:
        group.addParam(i)
    start = time.monotonic()
    assert group.txRxPacket() == COMM_SUCCESS
    assert time.monotonic() - start >= len(IDS) * 254 * 2e-6


def test_status_return_level(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.set_register(21, "status_return_level", 1)
    assert sdk.ph.write1ByteTxRx(sdk.port, 21, addr("led"), 1)[0] == COMM_RX_TIMEOUT  # applied, not answered
    assert sdk.ph.read1ByteTxRx(sdk.port, 21, addr("led")) == (1, COMM_SUCCESS, 0)
    bus.set_register(21, "status_return_level", 0)
    assert sdk.ph.read1ByteTxRx(sdk.port, 21, addr("led"))[1] == COMM_RX_TIMEOUT
    assert sdk.ph.ping(sdk.port, 21)[1] == COMM_SUCCESS  # Ping is always answered


def test_garbage_on_the_line_is_ignored(sdk: Sdk, bus: FakeXM430Bus) -> None:
    sdk.port.ser.write(bytes(range(256)) + b"\xff\xff\xfd\x00\x0b\x03\x00\x01\x00\x00")  # last one: bad CRC
    time.sleep(0.03)
    assert sdk.ph.ping(sdk.port, 11)[1] == COMM_SUCCESS
    assert bus.counts.frame_errors >= 1
    assert bus.counts()["PING"] == 1


# --- faults -------------------------------------------------------------------------------------------------


def test_silent_motor_times_out_and_fails_the_group(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.faults.silence(12)
    assert sdk.ph.ping(sdk.port, 12)[1] == COMM_RX_TIMEOUT
    group = GroupSyncRead(sdk.port, sdk.ph, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
    for i in IDS:
        group.addParam(i)
    assert group.txRxPacket() == COMM_RX_TIMEOUT
    # The motors after the silent one still answer the Sync Read after the SDK gave up: let them finish and drop
    # their packets, or the next read takes them for its own (and dynamixel-sdk indexes past a short one).
    time.sleep(0.1)
    sdk.port.clearPort()
    assert group.fastSyncRead() == COMM_RX_CORRUPT  # the shared packet arrives short
    bus.faults.silence(12, silent=False)
    assert group.fastSyncRead() == COMM_SUCCESS


def test_corrupt_crc(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.faults.corrupt_crc(13, count=2)
    assert sdk.ph.ping(sdk.port, 13)[1] == COMM_RX_CORRUPT
    group = GroupSyncRead(sdk.port, sdk.ph, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
    for i in IDS:
        group.addParam(i)
    assert group.fastSyncRead() == COMM_RX_CORRUPT
    assert group.fastSyncRead() == COMM_SUCCESS


def test_a_crc_burst_corrupts_every_reply_until_it_is_ended(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.faults.corrupt_crc_for(13, 60.0)  # a noise burst: however many replies are asked for meanwhile
    group = GroupSyncRead(sdk.port, sdk.ph, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
    for i in IDS:
        group.addParam(i)
    assert [sdk.ph.ping(sdk.port, 13)[1] for _ in range(5)] == [COMM_RX_CORRUPT] * 5
    assert group.fastSyncRead() == COMM_RX_CORRUPT
    assert sdk.ph.ping(sdk.port, 12)[1] == COMM_SUCCESS  # only the motor named
    bus.faults.corrupt_crc_for(13, 0.0)
    assert group.fastSyncRead() == COMM_SUCCESS


def test_late_replies(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.faults.delay_replies(14, 0.010)
    start = time.monotonic()
    assert sdk.ph.ping(sdk.port, 14)[1] == COMM_SUCCESS
    assert time.monotonic() - start >= 0.010
    bus.faults.delay_replies(14, LATE_S)
    assert sdk.ph.ping(sdk.port, 14)[1] == COMM_RX_TIMEOUT
    bus.faults.clear()
    time.sleep(LATE_S)  # the bus is busy sending the late reply until then
    assert sdk.ph.ping(sdk.port, 14)[1] == COMM_SUCCESS


class StallingPlant(FirstOrderPlant):
    """A plant whose next step blocks the serving thread once, as a descheduled or GIL-starved thread would."""

    def __init__(self) -> None:
        super().__init__()
        self.stall_s = 0.0

    def step(self, t_s: float, commands: Mapping[int, MotorCommand]) -> Mapping[int, MotorPresent]:
        stall_s, self.stall_s = self.stall_s, 0.0
        time.sleep(stall_s)
        return super().step(t_s, commands)


def test_a_stalled_emulator_answers_only_the_newest_request_and_trips_no_watchdog() -> None:
    # The client sends a request every 50 ms while the serving thread is held up 600 ms: a real motor would have
    # answered each in time and fed its 500 ms watchdog all along. (The client's last request comes ~250 ms in,
    # so its own silence stays under the watchdog even if this machine stretches the sleeps; an emulator that
    # measured silence from when it got round to a packet would see 600 ms and trip.)
    plant = StallingPlant()
    with FakeXM430Bus(IDS, plant=plant) as bus:
        port = PortHandler(bus.path)
        assert port.openPort()
        try:
            sdk = Sdk(port, PacketHandler(2.0))
            torque_on_velocity_mode(sdk, 11)
            assert sdk.ph.write1ByteTxRx(port, 11, addr("bus_watchdog"), 25) == (0, 0)
            pings = [protocol.build_instruction(motor_id, 0x01) for motor_id in IDS]
            plant.stall_s = 0.6
            port.ser.write(pings[0])  # stalls the thread while it works out the answer
            for frame in pings[1:]:
                time.sleep(0.05)
                port.ser.write(frame)
            got = raw_exchange(port, b"", replies=2, within_s=2.0)
            time.sleep(0.05)  # a third reply, were one coming, would be here by now
            extra = port.ser.read(4096)
        finally:
            port.closePort()
        # The first was being answered when the stall hit; of those queued behind it only the newest is answered,
        # so the client is not left reading answers to requests it gave up on.
        assert [p.packet_id for p in got] == [IDS[0], IDS[-1]]
        assert extra == b""
        assert bus.counts.superseded == len(IDS) - 2
        assert bus.register(11, "bus_watchdog") == 25


def test_hardware_error_alert_bit_and_reboot(sdk: Sdk, bus: FakeXM430Bus) -> None:
    torque_on_velocity_mode(sdk, 21)
    bus.faults.set_hardware_error(21, 0x20)  # overload
    assert bus.register(21, "torque_enable") == 0
    assert sdk.ph.ping(sdk.port, 21) == (1020, COMM_SUCCESS, ALERT)
    assert sdk.ph.read1ByteTxRx(sdk.port, 21, addr("hardware_error_status")) == (0x20, COMM_SUCCESS, ALERT)
    result, error = sdk.ph.write1ByteTxRx(sdk.port, 21, addr("torque_enable"), 1)
    assert result == COMM_SUCCESS and error & ALERT and error & 0x7F
    assert bus.register(21, "torque_enable") == 0
    assert sdk.ph.reboot(sdk.port, 21)[0] == COMM_SUCCESS
    assert sdk.ph.read1ByteTxRx(sdk.port, 21, addr("hardware_error_status")) == (0, COMM_SUCCESS, 0)
    assert sdk.ph.write1ByteTxRx(sdk.port, 21, addr("torque_enable"), 1) == (COMM_SUCCESS, 0)


def test_bus_watchdog_trips_and_locks_goals(sdk: Sdk, bus: FakeXM430Bus) -> None:
    ph, port = sdk.ph, sdk.port
    torque_on_velocity_mode(sdk, 11)
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 100) == (0, 0)
    assert ph.write1ByteTxRx(port, 11, addr("bus_watchdog"), 2) == (0, 0)  # 40 ms
    time.sleep(0.15)
    assert bus.register(11, "bus_watchdog") == -1
    assert bus.register(11, "goal_velocity") == 0
    assert ph.read1ByteTxRx(port, 11, addr("bus_watchdog")) == (0xFF, 0, 0)
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 50) == (0, DATA_RANGE_ERROR)
    assert ph.write1ByteTxRx(port, 11, addr("bus_watchdog"), 0) == (0, 0)
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 50) == (0, 0)


def test_the_emulator_stamps_when_a_goal_velocity_changed_by_a_packet_or_the_bus_watchdog(
    sdk: Sdk, bus: FakeXM430Bus
) -> None:
    ph, port = sdk.ph, sdk.port
    torque_on_velocity_mode(sdk, 11)
    before = time.monotonic()
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 100) == (0, 0)
    written = bus.goal_velocity_since_s(11)
    assert before <= written <= time.monotonic()  # the packet's arrival, on the clock every process shares
    assert ph.write4ByteTxRx(port, 11, addr("goal_velocity"), 100) == (0, 0)  # the same value: no change
    assert ph.write4ByteTxRx(port, 12, addr("goal_velocity"), 0) == (0, 0)
    assert bus.goal_velocity_since_s(11) == written
    assert ph.write1ByteTxRx(port, 11, addr("bus_watchdog"), 2) == (0, 0)  # 40 ms
    fed = time.monotonic()
    time.sleep(0.15)
    assert bus.register(11, "goal_velocity") == 0
    # The trip's own deadline, 40 ms after the last packet, not when this thread looked.
    assert fed - 0.01 <= bus.goal_velocity_since_s(11) - 0.04 <= fed
    with pytest.raises(KeyError):
        bus.goal_velocity_since_s(99)


def test_old_firmware_ignores_fast_sync_read(sdk: Sdk, bus: FakeXM430Bus) -> None:
    group = GroupSyncRead(sdk.port, sdk.ph, PRESENT_BLOCK_ADDRESS, PRESENT_BLOCK_SIZE)
    group.addParam(11)
    bus.set_firmware(11, 44)
    assert sdk.ph.ping(sdk.port, 11) == (1020, COMM_SUCCESS, 0)
    assert group.fastSyncRead() == COMM_RX_TIMEOUT
    assert group.txRxPacket() == COMM_SUCCESS


def test_disconnect_takes_the_port_away(sdk: Sdk, bus: FakeXM430Bus) -> None:
    bus.faults.disconnect()
    with pytest.raises(serial.SerialException):
        sdk.port.ser.write(b"\x00")
        sdk.port.ser.read(1)


def test_stop_is_prompt_and_idempotent() -> None:
    fake = FakeXM430Bus((1,))
    fake.start()
    start = time.monotonic()
    fake.stop()
    fake.stop()
    assert time.monotonic() - start < 0.5


# --- physics ------------------------------------------------------------------------------------------------


def test_velocity_converges_to_goal(sdk: Sdk, bus: FakeXM430Bus) -> None:
    torque_on_velocity_mode(sdk, 12)
    assert sdk.ph.write4ByteTxRx(sdk.port, 12, addr("goal_velocity"), 150) == (0, 0)
    time.sleep(0.2)  # ten time constants
    velocity, result, _ = sdk.ph.read4ByteTxRx(sdk.port, 12, addr("present_velocity"))
    assert result == COMM_SUCCESS and abs(velocity - 150) <= 1
    assert sdk.ph.read1ByteTxRx(sdk.port, 12, addr("moving"))[0] == 1
    assert bus.register(12, "present_position") > 0


def test_first_order_plant_in_si() -> None:
    plant = FirstOrderPlant()
    command = MotorCommand(OperatingMode.EXTENDED_POSITION, True, 0.0, 6.0, 0.0, 4.79)
    plant.step(0.0, {1: command})
    for k in range(1, 301):
        present = plant.step(0.01 * k, {1: command})[1]
    assert present.position_rad == pytest.approx(6.0, abs=1e-3)
    assert present.velocity_rad_s == pytest.approx(0.0, abs=1e-2)
    # Settled means exactly on target: an exponential approach left to itself sinks into subnormal floats
    # (slower arithmetic on every later substep, for ever).
    plant.step(10.0, {1: command})
    assert plant.step(20.0, {1: command})[1] == MotorPresent(0.0, 0.0, 6.0)
    stop = MotorCommand(OperatingMode.VELOCITY, True, 0.0, 0.0, 0.0, 4.79)
    plant.step(20.5, {1: MotorCommand(OperatingMode.VELOCITY, True, 3.0, 0.0, 0.0, 4.79)})
    for k in range(1, 41):
        present = plant.step(20.5 + 0.5 * k, {1: stop})[1]
    assert present.velocity_rad_s == 0.0 and present.current_a == 0.0
    spin = MotorCommand(OperatingMode.VELOCITY, True, 100.0, 0.0, 0.0, 100.0)
    assert plant.step(50.0, {1: spin})[1].velocity_rad_s == pytest.approx(46.0 * 2 * 3.14159265 / 60, rel=1e-3)


# --- command line -------------------------------------------------------------------------------------------


def test_goatd_fake_motors_command() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "goatd", "fake", "motors", "--ids", "1,2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert process.stdout is not None
        ready, _, _ = select.select([process.stdout], [], [], 20.0)
        assert ready, "no pty path on stdout"
        path = process.stdout.readline().strip()
        if not path.startswith("/dev/"):
            process.kill()
            pytest.fail(f"goatd fake motors printed {path!r}; stderr:\n{process.communicate(timeout=5.0)[1]}")
        port = PortHandler(path)
        assert port.openPort()
        try:
            ph = PacketHandler(2.0)
            assert ph.ping(port, 1)[:2] == (1020, COMM_SUCCESS)
            assert ph.ping(port, 2)[:2] == (1020, COMM_SUCCESS)
        finally:
            port.closePort()
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=5.0) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=5.0)


def test_an_unstuffed_ff_ff_fd_inside_a_packet_is_one_byte_short_as_the_e_manual_reception_order_implies(
    sdk: Sdk, bus: FakeXM430Bus
) -> None:
    # What dynamixel-sdk 4.1 alone sends for Goal Position -131073 (FF FF FD FF): LEN and CRC over the unstuffed
    # bytes. The e-Manual's reception: header search (skipping FF FF FD FD), LEN bytes, the CRC over them (it
    # matches), then the byte stuffing removed. Whether the firmware removes a byte after FF FF FD that is not FD
    # is UNVERIFIED; the emulator does (the stricter reading), so the Write is one byte short: Data Length Error.
    value = (-131073).to_bytes(4, "little", signed=True)
    assert value == b"\xff\xff\xfd\xff"
    body = bytes((Instruction.WRITE,)) + addr("goal_position").to_bytes(2, "little") + value
    head = protocol.HEADER + bytes((21, len(body) + 2, 0))
    unstuffed = head + body + protocol.crc16(body, protocol.crc16(head)).to_bytes(2, "little")
    bus.set_register(21, "operating_mode", OperatingMode.EXTENDED_POSITION)  # goals past one turn are legal
    before = bus.register(21, "goal_position")
    (reply,) = raw_exchange(sdk.port, unstuffed)
    assert (reply.packet_id, reply.error) == (21, 5)  # Data Length Error
    assert bus.register(21, "goal_position") == before
    # Stuffed as the e-Manual's transmission order says (what goatd's port sends), the same Write lands.
    stuffed = protocol.stuff_instruction(unstuffed)
    assert stuffed == protocol.build_instruction(21, Instruction.WRITE, body[1:])
    (reply,) = raw_exchange(sdk.port, stuffed)
    assert (reply.packet_id, reply.error) == (21, 0)
    assert bus.register(21, "goal_position") == -131073
