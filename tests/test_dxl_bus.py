"""The Dynamixel bus driver, through the real dynamixel-sdk, against the byte-exact emulator on a pty."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator, Mapping, Sequence
from functools import partial
from pathlib import Path

import pytest

from drivers.dynamixel import protocol
from drivers.dynamixel.bus import FAST_FAILURES_BEFORE_FALLBACK, DynamixelBus
from drivers.dynamixel.control_table import (
    CURRENT_UNIT_A,
    POSITION_UNIT_RAD,
    PRESENT_BLOCK_SIZE,
    REGISTERS,
    VELOCITY_UNIT_RAD_S,
    OperatingMode,
    decode_register,
    encode_register,
)
from drivers.dynamixel.link import MotorLink
from drivers.dynamixel.settings import MotorsSettings, WinchesSettings
from drivers.dynamixel.units import PresentValues
from drivers.errors import (
    CommandError,
    MotorCorruptReply,
    MotorError,
    MotorHardwareError,
    MotorModelError,
    MotorNoReply,
    PortError,
)
from drivers.fake.motor_plant import MotorCommand, MotorPlant, MotorPresent
from drivers.fake.xm430 import FakeXM430Bus
from goatd.base.errors import GoatdError

pytestmark = pytest.mark.timeout(15)

WHEEL_IDS = (11, 12, 13, 14)
WINCH_IDS = (21, 22)


def settings_for(fake: FakeXM430Bus, **changes: object) -> MotorsSettings:
    # The emulator shares this process (and its GIL) on a possibly loaded CI machine, where whole-process stalls
    # of ~50 ms were seen: the longest adapter latency and a 20 ms margin (reply timeouts of ~52 ms) keep such
    # hiccups from passing for faults, and the read budget has room for every retry, the fallback and the
    # diagnosis. Timing and budget tests pass their own.
    # The geometry is pinned (0.1 m wheels, 1 cm spool) so that the expected values below are round numbers,
    # whatever the config's defaults become.
    defaults = MotorsSettings()
    base: dict[str, object] = {
        "port": fake.path,
        "latency_timer_s": 0.016,
        "reply_margin_s": 0.02,
        "read_budget_s": 1.0,
        "wheels": dataclasses.replace(defaults.wheels, radius_m=0.10),
        "winches": dataclasses.replace(defaults.winches, spool_radius_m=0.01),
    }
    return dataclasses.replace(defaults, **(base | changes))  # type: ignore[arg-type]


@pytest.fixture
def fake() -> Iterator[FakeXM430Bus]:
    with FakeXM430Bus() as bus:
        yield bus


@pytest.fixture
def bus(fake: FakeXM430Bus) -> Iterator[DynamixelBus]:
    driver = DynamixelBus(settings_for(fake))
    driver.open()
    yield driver
    driver.close()


def cycle(bus: DynamixelBus, velocities: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)) -> None:
    bus.read()
    bus.write_wheels(velocities)


def settle(bus: DynamixelBus) -> None:
    """Wait until the emulator has handled everything sent so far: Sync Write has no reply, a read does."""
    bus.read()


def traffic_of_cycles(fake: FakeXM430Bus, bus: DynamixelBus, n: int, period_s: float = 0.0) -> dict[str, int]:
    """Instructions the emulator received for ``n`` read + write_wheels cycles, plus one settling read."""
    cycle(bus)  # the first goal write after bring-up also checks the watchdogs
    settle(bus)
    fake.counts.reset()
    for _ in range(n):
        time.sleep(period_s)
        cycle(bus, (0.1, 0.1, 0.1, 0.1))
    settle(bus)
    return dict(fake.counts())


def recover(bus: DynamixelBus, within_s: float = 2.0) -> None:
    """Cycle until two cycles in a row succeed: stale replies may still be arriving after a fault clears."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            cycle(bus)
            cycle(bus)
            return
        except MotorError:
            if time.monotonic() > deadline:
                raise


class FixedPlant(MotorPlant):
    """Every motor reports the same present values, whatever it is told."""

    def __init__(self, present: Mapping[int, MotorPresent]) -> None:
        self.present = dict(present)

    def step(self, t_s: float, commands: Mapping[int, MotorCommand]) -> Mapping[int, MotorPresent]:
        return {i: self.present.get(i, MotorPresent(0.0, 0.0, 0.0)) for i in commands}


# --- bring-up -----------------------------------------------------------------------------------------------


def test_bring_up_configures_every_motor_then_enables_torque(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    for motor_id in WHEEL_IDS:
        assert fake.register(motor_id, "operating_mode") == OperatingMode.VELOCITY
        assert fake.register(motor_id, "return_delay_time") == 0
        assert fake.register(motor_id, "velocity_limit") == 200  # 4.79 rad/s
        assert fake.register(motor_id, "bus_watchdog") == 5  # 0.1 s in 20 ms steps
        assert fake.register(motor_id, "goal_velocity") == 0
        assert fake.register(motor_id, "torque_enable") == 1
    for motor_id in WINCH_IDS:
        assert fake.register(motor_id, "operating_mode") == OperatingMode.EXTENDED_POSITION
        assert fake.register(motor_id, "return_delay_time") == 0
        assert fake.register(motor_id, "torque_enable") == 1
    assert bus.uses_fast_sync_read
    assert bus.firmware_versions == dict.fromkeys((*WHEEL_IDS, *WINCH_IDS), 46)


def test_wrong_model_is_refused_naming_the_motor() -> None:
    with FakeXM430Bus(model_number=1060) as fake:
        bus = DynamixelBus(settings_for(fake))
        with pytest.raises(MotorModelError) as info:
            bus.open()
        assert info.value.motor_ids == (11,)
        assert "1060 found, expected 1020" in str(info.value)
        assert fake.register(11, "torque_enable") == 0
        bus.close()  # never opened: harmless


def test_motor_with_a_hardware_error_is_reported_at_bring_up(fake: FakeXM430Bus) -> None:
    fake.faults.set_hardware_error(12, 0x01)
    bus = DynamixelBus(settings_for(fake))
    with pytest.raises(MotorHardwareError) as info:
        bus.open()
    assert info.value.motor_ids == (12,)
    assert info.value.names == ("input voltage error",)


def test_missing_motor_at_bring_up_is_named(fake: FakeXM430Bus) -> None:
    fake.faults.silence(22)
    with pytest.raises(MotorNoReply) as info:
        DynamixelBus(settings_for(fake)).open()
    assert info.value.motor_ids == (22,)
    # The wheels already configured are released again rather than left armed.
    assert [fake.register(i, "torque_enable") for i in WHEEL_IDS] == [0, 0, 0, 0]


# --- the control transaction ----------------------------------------------------------------------------------


def test_read_converts_units_and_signs() -> None:
    plant = FixedPlant(
        {
            11: MotorPresent(current_a=0.5, velocity_rad_s=2.0, position_rad=1.0),  # sign -1 wheel
            13: MotorPresent(current_a=-0.25, velocity_rad_s=-1.0, position_rad=-7.0),  # sign +1 wheel
            21: MotorPresent(current_a=-0.3, velocity_rad_s=0.5, position_rad=3.0),
            22: MotorPresent(current_a=0.1, velocity_rad_s=-0.5, position_rad=-5.0),
        }
    )
    with FakeXM430Bus(plant=plant) as fake, DynamixelBus(settings_for(fake)) as bus:
        sample = bus.read()
    velocity_step = 0.1 * VELOCITY_UNIT_RAD_S  # one 0.229 rpm step at the 0.1 m wheel rim
    front_left, _, rear_right, _ = sample.wheels
    assert front_left.velocity_m_s == pytest.approx(-0.2, abs=velocity_step)
    assert front_left.current_a == pytest.approx(-0.5, abs=CURRENT_UNIT_A)
    assert rear_right.velocity_m_s == pytest.approx(-0.1, abs=velocity_step)
    assert rear_right.current_a == pytest.approx(-0.25, abs=CURRENT_UNIT_A)
    left, right = sample.winches
    assert left.tendon_length_m == pytest.approx(0.30 + 0.01 * 3.0, abs=0.01 * POSITION_UNIT_RAD)
    assert left.tendon_rate_m_s == pytest.approx(0.005, abs=0.01 * VELOCITY_UNIT_RAD_S)
    assert left.current_a == pytest.approx(-0.3, abs=CURRENT_UNIT_A)
    assert right.tendon_length_m == pytest.approx(0.30 - 0.01 * 5.0, abs=0.01 * POSITION_UNIT_RAD)
    assert sample.t_s <= time.monotonic()


def test_present_block_decodes_signed_fields() -> None:
    block = (-372).to_bytes(2, "little", signed=True) + (-83).to_bytes(4, "little", signed=True)
    block += (-1_000_000).to_bytes(4, "little", signed=True)
    assert len(block) == PRESENT_BLOCK_SIZE
    assert PresentValues.from_block(block) == PresentValues(current=-372, velocity=-83, position=-1_000_000)


def test_one_register_codec_round_trips_and_refuses_what_does_not_fit() -> None:
    velocity, temperature = REGISTERS["goal_velocity"], REGISTERS["present_temperature"]
    assert encode_register(velocity, -5) == (-5).to_bytes(4, "little", signed=True)
    assert decode_register(velocity, b"\x00" + encode_register(velocity, -5), 1) == -5
    with pytest.raises(ValueError, match="does not fit"):
        encode_register(temperature, 256)
    assert encode_register(temperature, 300, saturate=True) == b"\xff"
    with pytest.raises(ValueError, match="need 4 bytes"):
        decode_register(velocity, b"\x00\x00")


def test_write_wheels_lands_as_goal_velocity_with_sign_radius_and_limit(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_wheels([0.2, -0.1, 0.3, 1.0])
    settle(bus)
    goals = [fake.register(i, "goal_velocity") for i in WHEEL_IDS]
    unit = VELOCITY_UNIT_RAD_S
    # Left wheels turn the other way round; 1 m/s asks for 10 rad/s, beyond the 200-step Velocity Limit.
    assert goals == [round(-2.0 / unit), round(1.0 / unit), round(3.0 / unit), 200]


def test_write_winches_lands_as_goal_position(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_winches([0.35, 0.25])
    settle(bus)
    assert fake.register(21, "goal_position") == round(5.0 / POSITION_UNIT_RAD)
    assert fake.register(22, "goal_position") == round(-5.0 / POSITION_UNIT_RAD)


def test_one_read_and_one_sync_write_per_cycle(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    assert traffic_of_cycles(fake, bus, 10) == {"FAST_SYNC_READ": 10 + 1, "SYNC_WRITE": 10}
    assert bus.counters.retries == 0


def test_a_slow_but_steady_loop_pays_no_watchdog_checks(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    # 40 ms between ticks against the 100 ms watchdog: each tick's read feeds it, so nothing can have tripped.
    assert traffic_of_cycles(fake, bus, 4, period_s=0.04) == {"FAST_SYNC_READ": 4 + 1, "SYNC_WRITE": 4}


def test_old_firmware_reads_with_sync_read(fake: FakeXM430Bus) -> None:
    fake.set_firmware(13, 44)
    with DynamixelBus(settings_for(fake)) as bus:
        assert not bus.uses_fast_sync_read
        assert traffic_of_cycles(fake, bus, 3) == {"SYNC_READ": 3 + 1, "SYNC_WRITE": 3}


def test_repeated_fast_read_failures_fall_back_to_sync_read(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    fake.set_firmware(14, 44)  # e.g. a motor swapped without restarting: it now ignores Fast Sync Read
    for _ in range(FAST_FAILURES_BEFORE_FALLBACK):
        bus.read()  # every tick still gets its sample, through the Sync Read fallback
    assert not bus.uses_fast_sync_read
    assert bus.counters.fast_to_sync_fallbacks == 1
    assert traffic_of_cycles(fake, bus, 3) == {"SYNC_READ": 3 + 1, "SYNC_WRITE": 3}


# --- faults ---------------------------------------------------------------------------------------------------


def test_silent_motor_is_named(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    fake.faults.silence(13)
    with pytest.raises(MotorNoReply) as info:
        bus.read()
    assert info.value.motor_ids == (13,)
    fake.faults.silence(13, silent=False)
    bus.read()


def test_silent_motor_costs_one_attempt_within_the_default_budget(fake: FakeXM430Bus) -> None:
    # Default timing (1 ms latency timer, 4 ms margin, 8 ms budget): a Fast Sync Read that times out takes ~6 ms,
    # so nothing else fits in the budget: no retry, no fallback, no diagnosis pings (which would cost ~85 ms).
    with DynamixelBus(settings_for(fake, latency_timer_s=0.001, reply_margin_s=0.004, read_budget_s=0.008)) as bus:
        cycle(bus)
        settle(bus)  # the Sync Write has no reply: let the emulator take it before counting
        fake.faults.silence(13)
        fake.counts.reset()
        retries = bus.counters.retries  # bring-up may have retried a lost reply on this noisy machine
        start = time.monotonic()
        with pytest.raises(MotorNoReply) as info:
            bus.read()
        elapsed = time.monotonic() - start
        assert info.value.motor_ids == (13,)
        assert dict(fake.counts()) == {"FAST_SYNC_READ": 1}
        assert bus.counters.retries == retries
    assert elapsed < 0.5  # generous: the point is the count above


def test_known_silent_motor_costs_one_read_per_tick_and_is_noticed_when_back(fake: FakeXM430Bus) -> None:
    with DynamixelBus(settings_for(fake, latency_timer_s=0.001, reply_margin_s=0.004, read_budget_s=0.008)) as bus:
        cycle(bus)
        settle(bus)
        fake.faults.silence(13)
        fake.counts.reset()
        ticks = 10
        for _ in range(ticks):
            with pytest.raises(MotorNoReply) as info:
                bus.read()
            assert 13 in info.value.motor_ids
        traffic = fake.counts()
        assert traffic["FAST_SYNC_READ"] + traffic["SYNC_READ"] == ticks  # one read per tick, never more
        assert traffic["PING"] == 0
        assert bus.counters.snapshot()["silent_motors"] == [13]
        fake.faults.silence(13, silent=False)
        recover(bus)  # the next reads succeed: no waiting for a re-check
        assert bus.counters.snapshot()["silent_motors"] == []


def test_diagnosis_pings_are_not_repeated_while_a_motor_is_known_silent(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    fake.faults.silence(13)
    with pytest.raises(MotorNoReply) as info:
        bus.read()  # retries, the Sync Read fallback, then pings find motor 13
    assert info.value.motor_ids == (13,)
    fake.counts.reset()
    for _ in range(5):
        with pytest.raises(MotorNoReply) as info:
            bus.read()
        assert 13 in info.value.motor_ids  # a loaded machine may add a transient timeout of another motor
    # No pings for a silence already known (pinging every motor on each failed tick would be 5 x 6 = 30).
    assert fake.counts()["PING"] <= 2 * len(bus.motor_ids)
    assert bus.counters.snapshot()["silent_motors"] == [13]


def test_fast_read_fallback_survives_a_budget_too_small_for_it(fake: FakeXM430Bus) -> None:
    # With the default budget the Sync Read fallback does not fit after a Fast Sync Read timed out: it is tried
    # first on the next tick instead, so a motor that ignores Fast Sync Read still moves the bus to Sync Read.
    with DynamixelBus(settings_for(fake, latency_timer_s=0.001, reply_margin_s=0.004, read_budget_s=0.008)) as bus:
        fake.set_firmware(14, 44)
        samples = 0
        for _ in range(4 * FAST_FAILURES_BEFORE_FALLBACK):
            try:
                bus.read()
                samples += 1
            except MotorNoReply:
                pass
            if not bus.uses_fast_sync_read:
                break
        assert not bus.uses_fast_sync_read
        assert samples >= FAST_FAILURES_BEFORE_FALLBACK
        recover(bus)


def test_corrupt_reply_is_retried(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    fake.faults.corrupt_crc(12, count=1)
    bus.read()
    assert bus.counters.retries == 1
    assert bus.counters.errors["MotorCorruptReply"] == 1


def test_persistent_corruption_names_the_motor(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    fake.faults.corrupt_crc(12, count=1000)
    with pytest.raises(MotorCorruptReply) as info:
        bus.read()
    assert info.value.motor_ids == (12,)
    fake.faults.clear()
    recover(bus)


def test_late_reply_is_no_reply_then_recovers(fake: FakeXM430Bus) -> None:
    with DynamixelBus(settings_for(fake, latency_timer_s=0.003, reply_margin_s=0.004)) as bus:
        # Later than the whole read() with its retries and diagnosis (~80 ms here), so no stale byte lands in
        # it. The emulator holds the whole bus while a reply is late, so every motor looks silent meanwhile.
        fake.faults.delay_replies(14, 0.6)
        start = time.monotonic()
        with pytest.raises(MotorNoReply) as info:
            bus.read()
        assert time.monotonic() - start < 0.6
        assert 14 in info.value.motor_ids
        fake.faults.clear()
        recover(bus)  # the late replies arrive meanwhile and are discarded


class SteppedPlant(MotorPlant):
    """Winch 21 stands where the test last put it, so a read shows which cycle its reply belongs to; setting
    ``stall_s`` holds the serving thread once, as a descheduled (or GIL-starved) emulator thread would be."""

    def __init__(self) -> None:
        self.position_rad = 0.0
        self.stall_s = 0.0

    def step(self, t_s: float, commands: Mapping[int, MotorCommand]) -> Mapping[int, MotorPresent]:
        stall_s, self.stall_s = self.stall_s, 0.0
        time.sleep(stall_s)
        return {i: MotorPresent(0.0, 0.0, self.position_rad if i == 21 else 0.0) for i in commands}


def test_reads_resynchronise_by_themselves_after_late_replies_and_a_stalled_emulator() -> None:
    """Late replies land amid later requests, then the emulator stalls; once the faults are gone every read must
    come back clean and current (a driver one reply behind would read the previous cycle's position) within a
    few cycles. (Whether the wheels' watchdogs trip meanwhile is not asserted: waiting for a quiet line after a
    late reply is itself bus silence, and a trip is re-armed; test_fake_xm430 checks the emulator's side.)"""
    plant = SteppedPlant()
    period_s, cycles, recovery_cycles = 0.03, 45, 4
    # A read budget with room for one retry at these timeouts (~24 ms, after up to 72 ms waiting for a quiet line).
    with (
        FakeXM430Bus(plant=plant) as fake,
        DynamixelBus(settings_for(fake, latency_timer_s=0.010, reply_margin_s=0.004, read_budget_s=0.15)) as bus,
    ):
        cycle(bus)
        faulty = set(range(8, 14))  # replies 50 ms late: past every deadline, they arrive during later requests
        stall_at = 24  # the emulator thread is held up 80 ms once
        outcome: list[bool] = []
        for k in range(cycles):
            for motor_id in (*WHEEL_IDS, *WINCH_IDS):
                fake.faults.delay_replies(motor_id, 0.05 if k in faulty else 0.0)
            plant.stall_s = 0.08 if k == stall_at else 0.0
            plant.position_rad = 0.01 * k
            start = time.monotonic()
            try:
                sample = bus.read()
                # A read that took long makes the goal write look for a tripped watchdog, which may fail amid
                # the late replies: a failed cycle too.
                bus.write_wheels((0.0, 0.0, 0.0, 0.0))
            except MotorError:
                outcome.append(False)
            else:
                # A reply to an earlier request would show an earlier cycle's position.
                winch = bus.settings.winches
                expected_m = winch.left.zero_length_m + winch.spool_radius_m * plant.position_rad
                outcome.append(abs(sample.winches[0].tendon_length_m - expected_m) < 1e-4)
            time.sleep(max(0.0, start + period_s - time.monotonic()))
    assert not all(outcome[k] for k in faulty), "the late replies should have failed some reads"
    for fault_end in (max(faulty) + 1, stall_at + 1):
        clean_from = fault_end + recovery_cycles
        window = outcome[clean_from : clean_from + 6]
        assert all(window), f"reads after cycle {clean_from}: {outcome[fault_end : clean_from + 6]}"
    assert all(outcome[stall_at + 1 + recovery_cycles :])


def test_hardware_error_is_reported_in_the_sample_and_cleared_by_reboot(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    fake.faults.set_hardware_error(21, 0x24)
    sample = bus.read()  # the other five motors' data is not thrown away
    assert sample.hardware_errors == ((21, ("overheating error", "overload error")),)
    assert len(sample.wheels) == 4 and len(sample.winches) == 2
    assert bus.counters.errors["MotorHardwareError"] == 1
    # Register 70 is read when the alert appears, not on every tick.
    fake.counts.reset()
    for _ in range(5):
        assert bus.read().hardware_errors == ((21, ("overheating error", "overload error")),)
    assert dict(fake.counts()) == {"FAST_SYNC_READ": 5}
    with pytest.raises(MotorHardwareError) as info:  # the explicit check still raises
        bus.check_hardware()
    assert info.value.motor_ids == (21,)
    assert set(info.value.names) == {"overheating error", "overload error"}
    health = {h.motor_id: h for h in bus.health()}
    assert set(health[21].hardware_error) == {"overheating error", "overload error"}
    assert health[21].name == "winch.left"
    assert health[11].hardware_error == ()
    assert health[11].input_voltage_v == pytest.approx(12.0)
    fake.counts.reset()
    (one,) = bus.health([21])  # one motor: three single-register reads, what a tick's spare time holds
    assert one.motor_id == 21 and set(one.hardware_error) == {"overheating error", "overload error"}
    assert dict(fake.counts()) == {"READ": 3}
    with pytest.raises(ValueError, match="99"):
        bus.health([99])
    bus.reboot(21)
    assert fake.register(21, "hardware_error_status") == 0
    assert fake.register(21, "torque_enable") == 1
    assert fake.register(21, "operating_mode") == OperatingMode.EXTENDED_POSITION
    assert bus.read().hardware_errors == ()
    bus.check_hardware()


def test_reboot_keeps_a_winch_tendon_length_across_the_lost_turn_count() -> None:
    # Winch 21 stands 3 turns and 1 rad out: a reboot keeps only the last turn in its position register.
    plant = FixedPlant({21: MotorPresent(0.0, 0.0, 3 * 2 * math.pi + 1.0)})
    with FakeXM430Bus(plant=plant) as fake, DynamixelBus(settings_for(fake)) as bus:
        before = bus.read().winches[0].tendon_length_m
        assert before == pytest.approx(0.30 + 0.01 * (6 * math.pi + 1.0), abs=0.01 * POSITION_UNIT_RAD)
        bus.reboot(21)
        assert fake.register(21, "present_position") < 4096  # the motor forgot the turns
        assert bus.winch_turn_offsets == {21: 3, 22: 0}
        assert bus.read().winches[0].tendon_length_m == pytest.approx(before, abs=2 * 0.01 * POSITION_UNIT_RAD)
        # Goals go out in the motor's own (rebooted) count.
        bus.write_winches([0.35, 0.30])
        settle(bus)
        assert fake.register(21, "goal_position") == round(5.0 / POSITION_UNIT_RAD) - 3 * 4096
        # A second reboot loses nothing more.
        bus.reboot(21)
        assert bus.winch_turn_offsets == {21: 3, 22: 0}


def test_health_and_reboot_make_the_next_goal_write_check_the_watchdogs(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    for single_motor_traffic in (bus.health, lambda: bus.reboot(22)):
        cycle(bus)
        single_motor_traffic()
        bus.read()
        fake.counts.reset()
        bus.write_wheels((0.0, 0.0, 0.0, 0.0))
        settle(bus)
        # One watchdog read per wheel, then the Sync Write (and the settling read).
        assert dict(fake.counts()) == {"READ": 4, "SYNC_WRITE": 1, "FAST_SYNC_READ": 1}
    assert traffic_of_cycles(fake, bus, 3) == {"FAST_SYNC_READ": 3 + 1, "SYNC_WRITE": 3}


def test_stray_packet_before_a_fast_reply_is_dropped_not_blamed(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    errors_before, retries = dict(bus.counters.errors), bus.counters.retries
    fake.faults.stray_replies(12, count=2)  # late answers of motor 12 to an earlier ping
    bus.read()
    assert bus.counters.retries == retries
    assert dict(bus.counters.errors) == errors_before
    assert bus.counters.snapshot()["stray_packets"] == 2


def test_stream_of_stray_packets_cannot_hold_a_read_past_its_deadline(fake: FakeXM430Bus) -> None:
    link = MotorLink(fake.path, 1_000_000, latency_timer_s=0.001)
    link.open()
    try:
        strays = 5000  # tens of milliseconds for Python to parse, against a ~6 ms reply deadline
        fake.faults.stray_replies(99, count=strays)
        with pytest.raises(MotorNoReply) as info:
            link.read(11, REGISTERS["present_temperature"])
        assert info.value.motor_ids == (11,)
        assert 0 < link.counters.stray_packets < strays
        fake.faults.clear()
        deadline = time.monotonic() + 5.0
        while True:  # the rest of the stream drains meanwhile
            try:
                assert link.read(11, REGISTERS["present_temperature"]) == 30
                break
            except (MotorNoReply, MotorCorruptReply):
                assert time.monotonic() < deadline
        assert link.counters.resyncs >= 1
    finally:
        link.close()


def test_tripped_bus_watchdog_is_rearmed(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    rearmed_before = bus.counters.watchdog_rearms
    time.sleep(0.25)  # the bus goes quiet past the 0.1 s watchdog: the wheels stop and lock their goals
    assert fake.register(11, "bus_watchdog") == -1
    cycle(bus, (0.2, 0.2, 0.2, 0.2))
    settle(bus)
    assert [fake.register(i, "bus_watchdog") for i in WHEEL_IDS] == [5, 5, 5, 5]
    assert fake.register(14, "goal_velocity") == round(2.0 / VELOCITY_UNIT_RAD_S)
    assert bus.counters.watchdog_rearms - rearmed_before == 4


# A watchdog of 2 s: the 1.6 s of quiet below makes the goal write look for a tripped one (past 3/4 of it) while
# none can have tripped, so a goal at zero shows the write itself, never the watchdog.
LONG_WATCHDOG_S = 2.0
QUIET_S = 1.6


def _await_sync_write(fake: FakeXM430Bus) -> bool:
    """Whether a Sync Write reached the emulator (within a second): it sends no reply to wait for."""
    deadline = time.monotonic() + 1.0
    while fake.counts()["SYNC_WRITE"] < 1:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_a_wheel_that_cannot_be_asked_about_its_watchdog_never_keeps_a_stop_from_the_others(fake: FakeXM430Bus) -> None:
    with DynamixelBus(settings_for(fake, bus_watchdog_s=LONG_WATCHDOG_S)) as bus:
        cycle(bus, (0.2, 0.2, 0.2, 0.2))
        settle(bus)
        fake.faults.silence(11)  # not yet known to the driver: the watchdog check asks it, and gets no reply
        time.sleep(QUIET_S)
        fake.counts.reset()
        with pytest.raises(MotorNoReply):
            bus.write_wheels((0.0, 0.0, 0.0, 0.0))
        assert _await_sync_write(fake)  # the goals went out all the same
        assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [0, 0, 0, 0]


def test_a_wheel_known_to_be_silent_is_not_asked_before_a_goal_write_and_is_checked_once_it_answers(
    fake: FakeXM430Bus,
) -> None:
    with DynamixelBus(settings_for(fake, bus_watchdog_s=LONG_WATCHDOG_S)) as bus:
        cycle(bus, (0.2, 0.2, 0.2, 0.2))
        settle(bus)
        fake.faults.silence(11)
        with pytest.raises(MotorNoReply):
            bus.read()  # the diagnosis names motor 11
        time.sleep(QUIET_S)
        fake.counts.reset()
        bus.write_wheels((0.0, 0.0, 0.0, 0.0))
        assert _await_sync_write(fake)  # a read would not settle it: motor 11 is still silent
        assert fake.counts()["READ"] == 3  # motors 12-14's watchdogs, not 11's
        assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [0, 0, 0, 0]
        fake.set_register(11, "bus_watchdog", -1)  # its watchdog tripped while it was silent
        fake.faults.silence(11, False)
        bus.read()  # 11 answers again: its watchdog is checked before the next goal write
        bus.write_wheels((0.2, 0.2, 0.2, 0.2))
        settle(bus)
        assert fake.register(11, "bus_watchdog") == round(LONG_WATCHDOG_S / 0.02)  # re-armed
        assert fake.register(11, "goal_velocity") == fake.register(12, "goal_velocity") != 0


def test_vanished_port_is_a_port_error_without_hanging(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    cycle(bus)
    fake.faults.disconnect()
    start = time.monotonic()
    with pytest.raises(PortError):
        cycle(bus)
    assert time.monotonic() - start < 1.0
    bus.close()  # logs instead of raising
    bus.close()


def test_calls_on_a_closed_bus_are_port_errors(fake: FakeXM430Bus) -> None:
    bus = DynamixelBus(settings_for(fake))
    with pytest.raises(PortError, match="not open"):
        bus.read()


# --- commands -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_wheel_command_stops_the_wheels_and_raises(
    fake: FakeXM430Bus, bus: DynamixelBus, bad: float
) -> None:
    bus.write_wheels([0.2, 0.2, 0.2, 0.2])
    settle(bus)
    assert fake.register(14, "goal_velocity") != 0
    with pytest.raises(CommandError, match="finite") as info:
        bus.write_wheels([0.2, bad, 0.2, 0.2])
    assert isinstance(info.value, ValueError) and isinstance(info.value, GoatdError)
    settle(bus)
    assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [0, 0, 0, 0]


def test_wrong_number_of_wheel_velocities_stops_the_wheels(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_wheels([0.2, 0.2, 0.2, 0.2])
    with pytest.raises(CommandError):
        bus.write_wheels([0.2, 0.2])
    settle(bus)
    assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [0, 0, 0, 0]


def test_huge_finite_wheel_command_is_clamped_to_the_limit(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_wheels([1e308, -1e308, 1e308, -1e308])  # overflows to inf on the way to rad/s
    settle(bus)
    assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [-200, 200, 200, -200]


def test_non_finite_winch_command_is_refused_and_changes_no_goal(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_winches([0.35, 0.25])
    settle(bus)
    goals = [fake.register(i, "goal_position") for i in WINCH_IDS]
    for bad in ([math.nan, 0.3], [0.3, math.inf], [0.3]):
        with pytest.raises(CommandError):
            bus.write_winches(bad)
    settle(bus)
    assert [fake.register(i, "goal_position") for i in WINCH_IDS] == goals


# --- close ----------------------------------------------------------------------------------------------------


def test_close_stops_and_releases_wheels_and_keeps_winch_torque(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    bus.write_wheels([0.2, 0.2, 0.2, 0.2])
    bus.close()
    assert [fake.register(i, "goal_velocity") for i in WHEEL_IDS] == [0, 0, 0, 0]
    assert [fake.register(i, "torque_enable") for i in WHEEL_IDS] == [0, 0, 0, 0]
    assert [fake.register(i, "torque_enable") for i in WINCH_IDS] == [1, 1]
    bus.close()


def test_close_releases_winches_when_configured(fake: FakeXM430Bus) -> None:
    winches = dataclasses.replace(WinchesSettings(), keep_torque_on_close=False)
    with DynamixelBus(settings_for(fake, winches=winches)):
        pass
    assert [fake.register(i, "torque_enable") for i in (*WHEEL_IDS, *WINCH_IDS)] == [0] * 6


# --- the Fast Sync Read parser, cross-checked with the emulator's codec ---------------------------------------


def test_fast_reply_parser_locates_the_first_missing_or_damaged_segment() -> None:
    ids = [11, 12, 13]
    data = {i: bytes(range(i, i + PRESENT_BLOCK_SIZE)) for i in ids}
    full = protocol.build_fast_read_reply([protocol.FastReplyEntry(i, 0, data[i]) for i in ids])
    parse = partial(protocol.parse_fast_sync_reply, ids=ids, size=PRESENT_BLOCK_SIZE, check_segment_crcs=True)
    replies, defect = parse(list(full))
    assert defect is None
    assert {i: r.data for i, r in replies.items()} == data

    without_12 = protocol.build_fast_read_reply([protocol.FastReplyEntry(i, 0, data[i]) for i in (11, 13)], 43)
    _, defect = parse(list(without_12))
    assert defect is not None and (defect.index, defect.missing) == (1, True)

    damaged = bytearray(full)
    damaged[8 + 14 + 5] ^= 0xFF  # a data byte of motor 12
    _, defect = parse(list(damaged))
    assert defect is not None and (defect.index, defect.missing) == (1, False)

    _, defect = parse(list(full[:30]))
    assert defect is not None and (defect.index, defect.missing) == (1, True)


def test_a_vanished_adapter_raises_port_error_and_the_bus_reopens_once_it_is_back(tmp_path: Path) -> None:
    # What the daemon's scheduler does with a lost bus (close, then open again with back-off), on the real driver:
    # the link stands for /dev/serial/by-id/..., re-pointed when the re-plugged adapter gets a new tty.
    link = tmp_path / "u2d2"
    with FakeXM430Bus() as first:
        link.symlink_to(first.path)
        bus = DynamixelBus(settings_for(first, port=str(link)))
        bus.open()
        bus.write_wheels((0.2, 0.2, 0.2, 0.2))
        bus.read()
        first.stop()  # the adapter is pulled
        with pytest.raises(PortError):
            bus.read()
        bus.close()  # never raises, whatever is left of the port
        with pytest.raises(PortError):
            bus.open()  # nothing at the path yet
    with FakeXM430Bus() as second:
        link.unlink()
        link.symlink_to(second.path)
        bus.open()  # the whole bring-up again: every motor found and configured
        try:
            sample = bus.read()
            assert all(w.velocity_m_s == 0.0 for w in sample.wheels)  # bring-up zeroed the goals
            bus.write_wheels((0.1, 0.1, 0.1, 0.1))
            assert bus.read() is not None
        finally:
            bus.close()


# --- byte stuffing ------------------------------------------------------------------------------------------

STUFFED_GOAL = -131073
"""A winch goal position whose four bytes are FF FF FD FF: the pattern the e-Manual says a sender must stuff."""


def test_the_sdk_still_sends_unstuffed_packets_so_the_port_must_stuff_them() -> None:
    # If an SDK upgrade fixes txPacket, this fails: remove the port's stuffing then, or every packet holding the
    # pattern is stuffed twice.
    sent: list[bytes] = []

    class Recorder:
        is_using = False

        def clearPort(self) -> None: ...

        def writePort(self, packet: list[int]) -> int:
            sent.append(bytes(packet))
            return len(packet)

    from dynamixel_sdk import PacketHandler

    PacketHandler(2.0).writeTxOnly(Recorder(), 21, REGISTERS["goal_position"].address, 4,
                                   list(encode_register(REGISTERS["goal_position"], STUFFED_GOAL)))  # fmt: skip
    (packet,) = sent
    assert b"\xff\xff\xfd\xff" in packet[7:] and b"\xff\xff\xfd\xfd" not in packet[7:]


def test_a_value_holding_ff_ff_fd_reaches_the_emulated_motor_intact(fake: FakeXM430Bus, bus: DynamixelBus) -> None:
    link = MotorLink(fake.path, 1_000_000, latency_timer_s=0.016, reply_margin_s=0.02)
    bus.close()
    link.open()
    try:
        link.write(21, REGISTERS["goal_position"], STUFFED_GOAL)  # a single Write, acknowledged
        assert fake.register(21, "goal_position") == STUFFED_GOAL
        assert link.read(21, REGISTERS["goal_position"]) == STUFFED_GOAL
        writer = link.sync_writer(REGISTERS["goal_position"], WINCH_IDS)
        writer.write([STUFFED_GOAL, STUFFED_GOAL - 1])  # Sync Write: the pattern straddles nothing else
        deadline = time.monotonic() + 2.0
        while fake.register(22, "goal_position") != STUFFED_GOAL - 1 and time.monotonic() < deadline:
            time.sleep(0.005)  # a Sync Write has no reply to wait for
        assert fake.register(22, "goal_position") == STUFFED_GOAL - 1
        assert fake.register(21, "goal_position") == STUFFED_GOAL
    finally:
        link.close()


# --- a late reply, deterministically ------------------------------------------------------------------------


class ScriptedPort:
    """A port with one XM430's control table behind it, answering every request in full at once, except one
    whose reply the script holds back: that reply then arrives just ahead of the next request's, as a reply
    delayed past its deadline (a USB adapter holding it, a motor slowed down) lands during the next transaction."""

    TABLE = bytes((1020).to_bytes(2, "little")) + bytes(4) + bytes((46,)) + bytes(249)
    """Model number 1020 (XM430-W350) at 0, firmware 46 at 6; zero elsewhere (no hardware error at 70)."""

    def __init__(self, path: str) -> None:
        del path
        self.is_open = self.is_using = False
        self.ser = None
        self.baudrate = 1_000_000
        self.hold_next = False
        self.sent: list[protocol.Packet] = []
        self._buffer = bytearray()
        self._held: list[bytes] = []

    def setBaudRate(self, baudrate: int) -> bool:
        self.is_open = True
        return True

    def closePort(self) -> None:
        self.is_open = False

    def clearPort(self) -> None:
        self._buffer.clear()

    def writePort(self, packet: Sequence[int]) -> int:
        request = protocol.decode_packet(bytes(packet))
        self.sent.append(request)
        address, size = int.from_bytes(request.params[:2], "little"), int.from_bytes(request.params[2:4], "little")
        data = self.TABLE[address : address + size]
        reply = protocol.build_status(request.packet_id, 0, data)
        if self.hold_next:
            self.hold_next = False
            self._held.append(reply)
        else:
            self._buffer += b"".join(self._held) + reply
            self._held.clear()
        return len(packet)

    def setPacketTimeout(self, packet_length: int) -> None: ...

    def setPacketTimeoutMillis(self, msec: float) -> None: ...

    def isPacketTimeout(self) -> bool:
        return not self._buffer  # nothing more is coming: every reply not held is already here

    def readPort(self, length: int) -> bytes:
        out = bytes(self._buffer[:length])
        del self._buffer[:length]
        return out

    def getBytesAvailable(self) -> int:
        return len(self._buffer)


def test_a_late_one_byte_reply_is_never_taken_for_the_next_one_byte_read() -> None:
    ports: list[ScriptedPort] = []
    link = MotorLink(
        "scripted", 1_000_000, port_handler_factory=lambda path: ports.append(ScriptedPort(path)) or ports[-1]
    )
    link.open()
    port = ports[0]
    port.hold_next = True  # the firmware version's reply comes late
    with pytest.raises(MotorNoReply):
        link.read(11, REGISTERS["firmware_version"])
    # Same motor, same reply length: the late firmware version (46 = 0x2E) would read as four hardware error bits.
    assert link.read(11, REGISTERS["hardware_error_status"]) == 0
    assert link.counters.stray_packets == 1  # the late reply, dropped for its length during the resync
    kinds = [
        (p.packet_id, int.from_bytes(p.params[:2], "little"), int.from_bytes(p.params[2:4], "little"))
        for p in port.sent
    ]
    assert kinds == [(11, 6, 1), (11, 0, 11), (11, 70, 1)]  # firmware, the resynchronising read, hardware status
    # In sync again: no further resynchronising read.
    assert link.read(11, REGISTERS["firmware_version"]) == 46 and len(port.sent) == 4
