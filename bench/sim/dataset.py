"""Training and test data from the simulated GOAT, in the lab's own formats, faster than real time.

One run plays one scenario with one seed, with no emulator or pty in the loop (nothing has to wait for the wall
clock), and writes three files, named after the run:

* ``<run>.robot.jsonl.gz``: a robot log (:mod:`goatd.base.formats.robot_log`) as the daemon's recorder writes it:
  "sensors" records at the control rate with the raw inputs at the resolution the real drivers deliver (the
  XM430's register units converted by the driver's own code, the MTi's float32 fields, IMU noise and bias), and
  "cmd/vel" and "cmd/morph" records for the commands the scenario gave;
* ``<run>.mocap.csv``: the sixteen markers in the OptiTrack Motive CSV export layout, with marker jitter and short
  occlusions like a real capture;
* ``<run>.truth.json``: what the lab would not know: the clock offset between the two files, the fault times,
  and for a randomised scenario every draw (:mod:`bench.sim.randomisation`). The training pipeline must not read
  it for alignment; its tests may, to check the alignment.

The robot log and the mocap take start and stop at different moments, and their clocks disagree by an offset
drawn per run (:data:`CLOCK_OFFSET_RANGE_S`), as in the lab where the two are started by hand on two computers.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from bench.model.mjcf import NAMES
from bench.model.params import DEFAULT
from bench.model.shapes import SHAPES
from bench.sim.mocap import ASSET_NAME
from bench.sim.motors import SimMotorPlant
from bench.sim.play import ClosedLoopDriver, EstimatorDriver, OpenLoopDriver, Player
from bench.sim.randomisation import Draw, EfficacySchedule, draw
from bench.sim.robot import SimRobot
from bench.sim.scenario import Event, Scenario
from bench.sim.sensors import (
    DriverView,
    ImuBias,
    ImuNoise,
    MotorNoise,
    NoiseBurst,
    as_float32,
    mounted,
    noisy_imu,
    noisy_present,
)
from drivers.dynamixel.settings import MotorsSettings
from drivers.fake.mti import ImuTruth
from goatd.base.formats.motive_csv import write_motive_csv
from goatd.base.formats.robot_log import RobotLogWriter
from goatd.base.schema import to_dict
from goatd.control.settings import ControlSettings, rim_speed_limit_m_s
from policy.export import load as load_estimator

SLICE_S = 0.01
"""One IMU sample and one mocap frame per slice (100 Hz); five 2 ms physics steps."""
CLOCK_OFFSET_RANGE_S = (-5.0, 5.0)
"""Mocap PC clock minus robot clock, drawn uniformly per run."""
MOCAP_LEAD_S = (0.5, 3.0)
"""The take starts this long before the robot log, and ends this long after it (drawn separately; at most a fifth
of the run each)."""
MARKER_JITTER_M = 0.0003
"""OptiTrack Prime cameras: sub-millimetre marker noise in a calibrated volume."""
OCCLUSIONS_PER_MARKER_MINUTE = 1.0
OCCLUSION_S = (0.05, 0.3)
EPOCH_UNIX_S = datetime(2026, 6, 1, 10, 0, 0).timestamp()
"""Where the robot's clock starts for the first run; each run starts later, as a day of recordings would."""


@dataclass(frozen=True, slots=True)
class RunSpec:
    scenario: Scenario
    seed: int
    split: str
    estimator: str | None = None
    """A DAgger rollout: the daemon's PID on this estimator artefact's outputs drives (None: the scenario's
    driver, open loop or closed on the truth)."""

    @property
    def name(self) -> str:
        return f"{self.scenario.name}__s{self.seed}"


@dataclass(frozen=True, slots=True)
class RunResult:
    name: str
    split: str
    scenario: str
    kind: str
    label: str
    seed: int
    robot_log: str
    mocap: str
    truth: str
    robot_log_s: float
    simulated_s: float
    """Everything simulated, settling into the start shape included."""
    wall_s: float
    randomisation: dict[str, Any] | None = None
    """Every draw of a randomised run (None: the nominal robot)."""

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_s


def generate_run(
    spec: RunSpec,
    out_dir: Path,
    *,
    motors: MotorsSettings,
    robot_id: str = "sim",
    log_rate_hz: float = 20.0,
    run_index: int = 0,
) -> RunResult:
    started = time.perf_counter()
    scenario, seed = spec.scenario, spec.seed
    rng = np.random.default_rng(seed)
    randomised = (
        None
        if scenario.randomise is None
        else draw(scenario.randomise, seed, scenario.duration_s, scenario.name, static=scenario.kind == "static")
    )
    if randomised is not None:
        # A wheel the scenario itself scales keeps its scripted factor alone: drawn on top, the product could land
        # in the held-out efficacies.
        scaled = {e.fault.wheel_scale.wheel for e in scenario.events if e.fault and e.fault.wheel_scale}
        randomised = replace(randomised, efficacy=tuple(c for c in randomised.efficacy if c.wheel not in scaled))
    params = replace(DEFAULT, ground_slope_rad=math.radians(scenario.ground_slope_deg))
    if randomised is not None:
        params = randomised.params(params)
    robot = SimRobot(params)
    start = (
        (scenario.start_tendon_m[0], scenario.start_tendon_m[1])
        if scenario.start_tendon_m
        else SHAPES[scenario.start_shape]
    )
    robot.settle_winches(start)
    t0_sim = robot.t_s
    plant = SimMotorPlant(robot, motors)
    view = DriverView(plant.wheels, plant.winches)
    imu_noise, motor_noise = ImuNoise(), MotorNoise()
    bias = ImuBias.draw(imu_noise, rng)
    mount, efficacy = _randomised_sensors(randomised)
    if randomised is not None:
        bias = ImuBias(randomised.accel_bias_m_s2, randomised.gyro_bias_rad_s)
        motor_noise = MotorNoise(current_noise_a=randomised.current_noise_a)
    burst = NoiseBurst()
    driver: OpenLoopDriver = OpenLoopDriver(robot)
    if spec.estimator is not None:
        # The rollouts drive on the network alone, without the daemon's gyro correction: DAgger wants the states
        # the learner's own errors lead to (a drift it under-reads left uncorrected), and those are what the
        # network must learn to read; the correction is a fixed stage after it, measured live (make live-eval).
        control = replace(ControlSettings(), gyro_correction_s=0.0)
        estimator = load_estimator(spec.estimator, threads=1)
        driver = EstimatorDriver(robot, control, rim_speed_limit_m_s(control, motors.wheels), rng, estimator)
    elif scenario.closed_loop:
        control = ControlSettings()
        driver = ClosedLoopDriver(robot, control, rim_speed_limit_m_s(control, motors.wheels), rng)
    player = Player(robot, scenario.timeline(seed, randomised), driver, burst)

    slices = round(scenario.duration_s / SLICE_S)
    per_tick = max(1, round(1.0 / (log_rate_hz * SLICE_S)))
    # Short runs (tests) get proportionally short leads, so that most of the run is still logged.
    lead = (MOCAP_LEAD_S[0], max(MOCAP_LEAD_S[0], min(MOCAP_LEAD_S[1], scenario.duration_s / 5.0)))
    log_start = int(rng.uniform(*lead) / SLICE_S)
    log_end = slices - int(rng.uniform(*lead) / SLICE_S)
    if log_end - log_start < per_tick:
        raise ValueError(f"{scenario.name}: duration_s {scenario.duration_s} leaves no time for the robot log")
    robot_epoch = EPOCH_UNIX_S + 3600.0 * run_index
    offset_s = float(rng.uniform(*CLOCK_OFFSET_RANGE_S))

    split_dir = out_dir / spec.split
    split_dir.mkdir(parents=True, exist_ok=True)
    log_path = split_dir / f"{spec.name}.robot.jsonl.gz"
    mocap_path = split_dir / f"{spec.name}.mocap.csv"
    truth_path = split_dir / f"{spec.name}.truth.json"
    markers = np.empty((slices, len(NAMES.markers), 3))
    meta = {
        "scenario": scenario.name,
        "kind": scenario.kind,
        "label": scenario.label,
        "seed": seed,
        "simulated": True,
        "motors": _settings_dict(motors),
    }
    if spec.estimator is not None:
        meta["rollout_estimator"] = {"path": spec.estimator, "sha256": _sha256(Path(spec.estimator))}
    imu_sample: ImuTruth | None = None
    imu_t = -math.inf
    seq = 0
    fault_times: list[dict[str, Any]] = []
    writer = RobotLogWriter(
        log_path,
        robot_id=robot_id,
        source="goatd data",
        meta=meta,
        started_unix_s=robot_epoch + log_start * SLICE_S,
        fsync=False,
        # Flushed by count only: a flush ends a deflate block, so flushing on the wall clock would make the bytes
        # (and the dataset's SHA-256) depend on how loaded the machine was.
        flush_interval_s=math.inf,
        overwrite=True,
    )
    with writer:
        for k in range(slices):
            run_t = robot.t_s - t0_sim
            logging = log_start <= k < log_end
            if efficacy is not None:
                efficacy.advance_to(run_t, robot.set_wheel_efficacy)
            for event in player.advance_to(run_t):
                if logging:
                    _write_command(writer, robot_epoch + run_t, event)
                if event.fault is not None:
                    fault_times.append({"run_t_s": run_t, "fault": _fault_name(event)})
            if k % per_tick == 0:
                # The daemon's record holds the wheel command in effect when the tick starts (its own is decided
                # after the estimator's step): log the same, the one before this update.
                in_effect_m_s = driver.wheel_command_m_s
                # Read before the update, as the daemon does; an open-loop update changes nothing the record
                # holds (goals reach the readings only at the next physics step), so its logs are as they were.
                if logging or driver.observes:
                    present = noisy_present(plant.present(robot.readings()), rng, motor_noise, burst.factor(robot.t_s))
                    wheels, winches = view.read(present)
                    sensors = _sensors(
                        seq, robot_epoch + run_t, imu_sample, run_t - imu_t, wheels, winches, driver, in_effect_m_s
                    )
                    driver.observe(sensors)
                driver.update()
                if logging:
                    writer.write("sensors", robot_epoch + run_t, sensors)
                    seq += 1
            robot.advance(SLICE_S)
            if (k + 1) % per_tick == 0:
                # Only the sample just before a control tick is ever logged (the MTi's 100 Hz stream is read at
                # 20 Hz), so only that one is made: the physics is the cost, not this.
                imu_t = robot.t_s - t0_sim
                imu = robot.readings().imu
                if mount is not None:
                    imu = mounted(imu, mount)
                imu_sample = as_float32(noisy_imu(imu, rng, imu_noise, bias, burst.factor(robot.t_s)))
            markers[k] = robot.marker_positions_m()
        # The footer on the robot's clock too, so that a seed always gives the same bytes.
        writer.close(t=robot_epoch + log_end * SLICE_S)

    markers += rng.normal(0.0, MARKER_JITTER_M, markers.shape)
    _occlude(markers, rng)
    mocap_start_unix = robot_epoch + SLICE_S + offset_s
    write_motive_csv(
        mocap_path,
        take_name=spec.name,
        frame_rate_hz=1.0 / SLICE_S,
        start_time=datetime.fromtimestamp(mocap_start_unix),
        marker_names=list(NAMES.markers),
        times_s=np.arange(slices) * SLICE_S,
        positions_m=markers,
        asset_name=ASSET_NAME,
    )
    truth = {
        "note": "ground truth the lab would not have; never use it to align the files",
        "mocap_clock_minus_robot_clock_s": offset_s,
        "mocap_frame0_robot_unix_s": robot_epoch + SLICE_S,
        "robot_log_first_sample_unix_s": robot_epoch + log_start * SLICE_S,
        "faults": fault_times,
        "imu_bias": {"accel_m_s2": list(bias.accel_m_s2), "gyro_rad_s": list(bias.gyro_rad_s)},
        "detached_at_end": list(robot.detached),
    }
    if randomised is not None:
        truth["randomisation"] = randomised.to_dict()
    truth_path.write_text(json.dumps(truth, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return RunResult(
        name=spec.name,
        split=spec.split,
        scenario=scenario.name,
        kind=scenario.kind,
        label=scenario.label,
        seed=seed,
        robot_log=str(log_path.relative_to(out_dir)),
        mocap=str(mocap_path.relative_to(out_dir)),
        truth=str(truth_path.relative_to(out_dir)),
        robot_log_s=(log_end - log_start) * SLICE_S,
        simulated_s=robot.t_s,
        wall_s=time.perf_counter() - started,
        randomisation=None if randomised is None else randomised.to_dict(),
    )


def _randomised_sensors(
    randomised: Draw | None,
) -> tuple[tuple[float, float, float, float] | None, EfficacySchedule | None]:
    """The IMU's mounting rotation and the wheels' efficacy schedule of a randomised run (None, None: nominal)."""
    if randomised is None:
        return None, None
    return randomised.imu_mount_quat_wxyz(), EfficacySchedule(randomised.efficacy)


_IMU_FIELDS = ("quaternion_wxyz", "acceleration_m_s2", "free_acceleration_m_s2", "rate_of_turn_rad_s")


def _sensors(  # noqa: PLR0917 - one record's fields, all required
    seq: int,
    t_unix_s: float,
    imu: ImuTruth | None,
    imu_age_s: float,
    wheels: Any,
    winches: Any,
    driver: OpenLoopDriver,
    wheel_command_m_s: tuple[float, float],
) -> dict[str, Any]:
    return {
        "schema": "goatd.sensors/1",
        "seq": seq,
        "t": t_unix_s,
        # No sample yet: the fields null, as the daemon's record has them (goatd.daemon.inputs.sensors_record).
        "imu": {**dict.fromkeys(_IMU_FIELDS), "age_s": imu_age_s}
        if imu is None
        else {
            "quaternion_wxyz": list(imu.quaternion_wxyz),
            "acceleration_m_s2": list(imu.specific_force_m_s2),
            "free_acceleration_m_s2": list(imu.free_acceleration_m_s2),
            "rate_of_turn_rad_s": list(imu.rate_of_turn_rad_s),
            "age_s": imu_age_s,
        },
        "wheels": {
            "command_m_s": list(wheel_command_m_s),
            "velocity_m_s": [w.velocity_m_s for w in wheels],
            "current_a": [w.current_a for w in wheels],
        },
        "winches": {
            "tendon_length_m": [w.tendon_length_m for w in winches],
            "command_m": list(driver.tendon_command_m),
        },
        "faults": [],
    }


def _write_command(writer: RobotLogWriter, t_unix_s: float, event: Event) -> None:
    if event.drive is not None:
        writer.write("cmd/vel", t_unix_s, {"lin": event.drive.lin_m_s, "yaw": event.drive.yaw_rad_s})
    elif event.morph is not None:
        writer.write("cmd/morph", t_unix_s, {"shape": event.morph})
    elif event.tendon_m:
        writer.write("cmd/morph", t_unix_s, {"tendon": list(event.tendon_m)})


def _fault_name(event: Event) -> str:
    assert event.fault is not None
    given = {k: v for k, v in _settings_dict(event.fault).items() if v is not None}
    return json.dumps(given, sort_keys=True)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _occlude(markers: np.ndarray, rng: np.random.Generator) -> None:
    """Blank short stretches of single markers, as a body part or the payload hides them from the cameras."""
    frames, count, _ = markers.shape
    minutes = frames * SLICE_S / 60.0
    for m in range(count):
        for _ in range(rng.poisson(OCCLUSIONS_PER_MARKER_MINUTE * minutes)):
            start = int(rng.integers(0, frames))
            length = max(1, int(rng.uniform(*OCCLUSION_S) / SLICE_S))
            markers[start : start + length, m, :] = np.nan


def _settings_dict(value: Any) -> Any:
    return to_dict(value)


def dataset_digest(out_dir: Path, results: list[RunResult]) -> str:
    """SHA-256 over every file of the dataset, in run order: the identity the trained model records."""
    digest = hashlib.sha256()
    for result in sorted(results, key=lambda r: (r.split, r.name)):
        for rel in (result.robot_log, result.mocap):
            digest.update(rel.encode())
            digest.update((out_dir / rel).read_bytes())
    return digest.hexdigest()
