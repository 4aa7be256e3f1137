"""The hardware-in-the-loop bridge: the simulated GOAT, in real time, behind the byte-exact emulators.

One :class:`Bridge` owns a :class:`SimRobot`, the emulated 6-motor XM430 bus and the emulated MTi, each on its
own pseudo-terminal. The physics runs on the thread that calls :meth:`Bridge.run`, in fixed slices scheduled on
absolute deadlines of the monotonic clock; between slices it swaps commands and readings with the emulators
(:class:`~bench.sim.motors.SimMotorPlant`) and refreshes the IMU's truth. The emulators serve on their own
threads and never wait for the physics: they answer with the latest slice's readings, a few milliseconds old
at most, as real motor firmware answers with its last sampled values.

MuJoCo releases the GIL while it steps, so the emulators' threads run during the physics; the Python work per
slice is kept to swaps and a few array reads.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from bench.model.params import DEFAULT, GoatParams
from bench.model.shapes import SHAPES
from bench.sim import link_faults
from bench.sim.link_faults import LinkFault
from bench.sim.motors import SimMotorPlant
from bench.sim.play import Driver, Player
from bench.sim.robot import PlantReadings, SimRobot
from bench.sim.scenario import Drive, Fault, Scenario
from bench.sim.sensors import ImuBias, ImuNoise, MotorNoise, NoiseBurst, noisy_imu, noisy_present, with_accel_bias
from drivers.fake.motor_plant import MotorPresent
from drivers.fake.mti import FakeMti, ImuTruth
from drivers.fake.xm430 import FakeXM430Bus
from goatd.daemon.config import Config

SLICE_S = 0.004
"""Physics slice, two 2 ms steps: motor readings are at most this old, and each 100 Hz IMU sample is at most
this stale."""
RESYNC_AFTER_S = 0.5
"""Fallen this far behind the wall clock (a stalled machine), the bridge stops trying to catch up and resumes
real time from now; each such jump is counted."""


def mocap_rate_hz(requested_hz: float, slice_s: float = SLICE_S) -> float:
    """The frame rate the bridge can keep nearest ``requested_hz``: one frame every whole number of slices (4 ms
    slices give 250, 125, 83.3, 62.5 ... Hz). Frames are stamped and counted at this rate, never the request."""
    every = max(1, round(1.0 / (requested_hz * slice_s)))
    return 1.0 / (every * slice_s)


MocapSink = Callable[[float, int, NDArray[np.float64]], None]
"""Called with (Unix time s, frame number, marker positions (16, 3) m in the world) at the mocap rate."""


@dataclass(slots=True)
class RealTimeStats:
    """How well the bridge held real time."""

    slices: int = 0
    busy_s: float = 0.0
    """Wall time spent computing (physics, swaps, publishing), not sleeping."""
    late_slices: int = 0
    """Slices that started more than one slice late."""
    max_lateness_s: float = 0.0
    resyncs: int = 0
    wall_s: float = 0.0
    """Wall time from the first slice to the end of the last."""
    lateness_s: list[float] = field(default_factory=list)

    def summary(self, slice_s: float) -> dict[str, float]:
        simulated = self.slices * slice_s
        late = np.asarray(self.lateness_s) if self.lateness_s else np.zeros(1)
        return {
            "simulated_s": simulated,
            "wall_s": self.wall_s,
            "simulated_per_wall": simulated / self.wall_s if self.wall_s else 0.0,
            "busy_fraction": self.busy_s / simulated if simulated else 0.0,
            "real_time_capacity": simulated / self.busy_s if self.busy_s else math.inf,
            "late_slices": float(self.late_slices),
            "lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
            "lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "max_lateness_ms": self.max_lateness_s * 1e3,
            "resyncs": float(self.resyncs),
        }


class _HeldCommands(Driver):
    """Without a daemon to forward to, scenario commands are only remembered (what was asked, and when)."""

    def __init__(self) -> None:
        self.last_drive = Drive()
        self.last_morph: tuple[float, float] | None = None

    def drive(self, command: Drive) -> None:
        self.last_drive = command

    def morph(self, tendon_m: tuple[float, float], shape: str | None) -> None:
        self.last_morph = tendon_m


class Bridge:
    """``with Bridge(config) as bridge:`` serves the two ptys; ``bridge.run(stop)`` runs the physics."""

    def __init__(
        self,
        config: Config,
        *,
        scenario: Scenario | None = None,
        seed: int = 0,
        params: GoatParams = DEFAULT,
        slice_s: float = SLICE_S,
        mocap_rate_hz: float = 125.0,
        mocap: MocapSink | None = None,
        driver: Driver | None = None,
        imu_noise: ImuNoise | None = None,
        imu_adapter_latency_s: float | None = None,
    ) -> None:
        if scenario is not None:
            params = replace(params, ground_slope_rad=math.radians(scenario.ground_slope_deg))
        steps = slice_s / params.timestep_s
        if not (steps >= 1 and math.isclose(steps, round(steps), abs_tol=1e-9)):
            raise ValueError(f"slice_s {slice_s} must be a whole number of {params.timestep_s} s physics steps")
        self.config = config
        self.scenario = scenario
        self.slice_s = slice_s
        self.robot = SimRobot(params)
        start = _start_lengths(scenario, params)
        self.robot.settle_winches(start)
        self.t0_sim_s = self.robot.t_s
        self.plant = SimMotorPlant(self.robot, config.motors)
        rng = np.random.default_rng(seed)
        noise = imu_noise or ImuNoise()
        self._noise = noise
        self._bias = ImuBias.draw(noise, rng)
        self._burst = NoiseBurst()
        self._burst_rng = np.random.default_rng(seed + 1)
        self._current_rng = np.random.default_rng(seed + 4)
        self._now_s = self.robot.t_s
        self._imu = self._truth(self.robot.readings())
        self.bus = FakeXM430Bus(self.plant.ids, baudrate=config.motors.baudrate, plant=self.plant)
        self.mti = FakeMti(
            baudrate=config.imu.baudrate,
            rate_hz=config.imu.rate_hz,
            motion=self._imu_motion,
            accel_noise_m_s2=noise.accel_noise_m_s2,
            gyro_noise_rad_s=noise.gyro_noise_rad_s,
            gyro_bias_rad_s=self._bias.gyro_rad_s,
            seed=seed + 2,
            adapter_latency_s=imu_adapter_latency_s,
        )
        self.driver = driver or _HeldCommands()
        timeline = scenario.timeline(seed) if scenario is not None else []
        self.player = Player(self.robot, timeline, self.driver, self._burst)
        self._mocap = mocap
        self._mocap_every = max(1, round(1.0 / (mocap_rate_hz * slice_s)))
        self.mocap_rate_hz = 1.0 / (self._mocap_every * slice_s)
        self._mocap_frame = 0
        self._faults: queue.SimpleQueue[Fault] = queue.SimpleQueue()
        self._unix_origin_s = time.time()
        """Unix time of run time 0 on the wall clock (re-anchored after a resync): the mocap stamps' epoch."""
        self.stats = RealTimeStats()

    # --- lifecycle -----------------------------------------------------------------------------------------
    def __enter__(self) -> Bridge:
        self.bus.start()
        try:
            self.mti.start()
        except BaseException:
            self.bus.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        # Reverse order of start-up.
        self.mti.stop()
        self.bus.stop()

    @property
    def motor_port(self) -> str:
        return self.bus.path

    @property
    def imu_port(self) -> str:
        return self.mti.path

    @property
    def run_time_s(self) -> float:
        """Simulated time since the scenario started (after the start shape settled)."""
        return self.robot.t_s - self.t0_sim_s

    def inject(self, fault: Fault | LinkFault) -> None:
        """Apply ``fault``: a physical one at the next slice, a link fault at once; safe from any thread (a Zenoh
        callback, a test)."""
        if isinstance(fault, LinkFault):
            link_faults.apply(fault, self.bus, self.mti, self.config.motors)
        else:
            self._faults.put(fault)

    # --- the real-time loop --------------------------------------------------------------------------------
    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Run the physics in real time until ``stop`` is set or ``duration_s`` of run time has passed."""
        end_s = math.inf if duration_s is None else duration_s
        if self.scenario is not None:
            end_s = min(end_s, self.scenario.duration_s)
        t0 = started = time.monotonic()
        self._unix_origin_s = time.time() - self.run_time_s
        k = 0
        while not stop.is_set() and self.run_time_s < end_s:
            due = t0 + k * self.slice_s
            now = time.monotonic()
            if now < due:
                stop.wait(due - now)
                continue
            lateness = now - due
            if lateness > RESYNC_AFTER_S:
                self.stats.resyncs += 1
                t0, k = now, 0
                lateness = 0.0
                self._unix_origin_s = time.time() - self.run_time_s  # the lost time is a gap in the stamps
            self._slice()
            done = time.monotonic()
            st = self.stats
            st.slices += 1
            st.busy_s += done - now
            st.lateness_s.append(lateness)
            st.max_lateness_s = max(st.max_lateness_s, lateness)
            if lateness > self.slice_s:
                st.late_slices += 1
            st.wall_s = done - started
            k += 1

    def _slice(self) -> None:
        while True:
            try:
                fault = self._faults.get_nowait()
            except queue.Empty:
                break
            self.player.fault(fault)
        self.player.advance_to(self.run_time_s)
        self.plant.apply(self.robot)
        self.robot.advance(self.slice_s)
        readings = self.robot.readings()
        self.plant.publish(readings, self._motor_noise)
        self._imu = self._truth(readings)
        self._now_s = self.robot.t_s
        if self._mocap is not None:
            if self._mocap_frame % self._mocap_every == 0:
                frame = self._mocap_frame // self._mocap_every
                # Stamped with the moment the frame shows, on the simulation's clock anchored to the wall
                # clock, as a camera system stamps its exposures: a slice run late (catching up after a
                # stall) must not compress the stamps, or velocities from them come out too high.
                self._mocap(self._unix_origin_s + self.run_time_s, frame, self.robot.marker_positions_m())
            self._mocap_frame += 1

    def _motor_noise(self, present: Mapping[int, MotorPresent]) -> dict[int, MotorPresent]:
        """The current sense's noise, as the dataset generator adds it (the emulator quantises the rest)."""
        return noisy_present(present, self._current_rng, MotorNoise(), self._burst.factor(self._now_s))

    # --- IMU -----------------------------------------------------------------------------------------------
    def _truth(self, readings: PlantReadings) -> ImuTruth:
        # The accelerometer bias is added here; the emulator adds white noise and the gyro bias itself.
        return with_accel_bias(readings.imu, self._bias.accel_m_s2)

    def _imu_motion(self, t_s: float) -> ImuTruth:
        """The emulated MTi's motion source (its thread): the latest slice's truth, plus any noise burst."""
        del t_s
        truth = self._imu
        factor = self._burst.factor(self._now_s)
        if factor > 1.0:
            truth = noisy_imu(truth, self._burst_rng, self._noise, None, scale=factor)
        return truth


def _start_lengths(scenario: Scenario | None, params: GoatParams) -> tuple[float, float]:
    if scenario is None:
        return SHAPES["circle"]
    if scenario.start_tendon_m:
        return (scenario.start_tendon_m[0], scenario.start_tendon_m[1])
    return SHAPES[scenario.start_shape]
