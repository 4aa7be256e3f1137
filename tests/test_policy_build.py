"""One run's training arrays from a simulated run, and a dataset directory's runs through the cache."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from bench.sim import scenario as scenarios
from bench.sim.dataset import RunSpec, generate_run
from drivers.dynamixel.settings import MotorsSettings
from drivers.interfaces import ImuSample
from goatd.base.contract import N_INPUTS, N_OUTPUTS
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from policy.data import build
from policy.data.build import BuildOptions, DatasetError, build_run, build_split, resample_targets
from policy.data.frame import FrameTargets

pytestmark = pytest.mark.timeout(90)

# The same runs as tests/test_policy_align.py, generated once per session into the same place.
DYNAMIC = ("g_yawing_in_place", 40.0, 1)
STATIC = ("a_static_circle", 15.0, 2)


def sim_run(factory: pytest.TempPathFactory, scenario: str, duration_s: float, seed: int) -> Path:
    out = factory.getbasetemp() / "policy-sim"
    stem = out / "train" / f"{scenario}__s{seed}"
    if not stem.with_suffix(".truth.json").exists():
        spec = RunSpec(dataclasses.replace(scenarios.load(scenario), duration_s=duration_s), seed, "train")
        generate_run(spec, out, motors=MotorsSettings())
    return stem


def _build(stem: Path) -> build.RunData:
    return build_run(stem.with_suffix(".robot.jsonl.gz"), stem.with_suffix(".mocap.csv"), split="train")


def test_a_dynamic_run_gives_aligned_rows_that_carry_the_log_values(tmp_path_factory: pytest.TempPathFactory) -> None:
    stem = sim_run(tmp_path_factory, *DYNAMIC)
    run = _build(stem)
    arrays = sensors_arrays(read_robot_log(stem.with_suffix(".robot.jsonl.gz")).records("sensors"))
    n = arrays["t"].shape[0]
    assert run.inputs.shape == (n, N_INPUTS) and run.targets.shape == (n, N_OUTPUTS) and run.mask.shape == (n,)
    assert run.name == "g_yawing_in_place__s1" and len(run) == n
    np.testing.assert_array_equal(run.times_s, arrays["t"])
    # The take covers the whole log, so only rows next to a long occlusion (or before the first IMU sample) drop.
    assert run.mask.mean() > 0.9
    assert np.all(np.isfinite(run.inputs[run.mask])) and np.all(np.isfinite(run.targets[run.mask]))
    np.testing.assert_array_equal(run.inputs[:, 6:9], arrays["imu.rate_of_turn_rad_s"])
    np.testing.assert_array_equal(run.inputs[:, 9:11], arrays["wheels.command_m_s"])
    np.testing.assert_array_equal(run.inputs[:, 11:15], arrays["wheels.current_a"])
    np.testing.assert_array_equal(run.inputs[:, 15:19], arrays["wheels.velocity_m_s"])
    np.testing.assert_array_equal(run.inputs[:, 19:21], arrays["winches.tendon_length_m"])
    k = int(np.flatnonzero(run.input_valid)[10])
    sample = ImuSample(
        t_s=0.0,
        packet_counter=0,
        sample_time_s=0.0,
        quaternion_wxyz=tuple(arrays["imu.quaternion_wxyz"][k]),  # type: ignore[arg-type]
        acceleration_m_s2=(0.0, 0.0, 0.0),
        free_acceleration_m_s2=(0.0, 0.0, 0.0),
        rate_of_turn_rad_s=(0.0, 0.0, 0.0),
        status_word=0,
    )
    np.testing.assert_allclose(run.inputs[k, 0:3], sample.gravity_direction, atol=1e-12)
    np.testing.assert_allclose(
        run.inputs[k, 3:6], arrays["imu.acceleration_m_s2"][k] + 9.81 * np.array(sample.gravity_direction)
    )
    # Turning on the spot: the frame's yaw rate target follows the gyro's, which also sees the payload sway.
    left, right = run.mask & (run.inputs[:, 10] > 0.05), run.mask & (run.inputs[:, 10] < -0.05)
    assert left.sum() > 50 and right.sum() > 50
    assert run.targets[left, 41].mean() > 0.1 and run.targets[right, 41].mean() < -0.1
    assert np.corrcoef(run.targets[run.mask, 41], run.inputs[run.mask, 8])[0, 1] > 0.5
    meta = run.meta
    assert (meta["scenario"], meta["kind"], meta["label"]) == ("g_yawing_in_place", "dynamic", "Yawing in Place")
    assert meta["alignment"]["method"] == "xcorr" and meta["alignment"]["confident"]
    json.dumps(meta, allow_nan=False)  # it goes into the cache and the artefact's metadata


def test_a_static_circle_has_the_ring_geometry_in_the_frame(tmp_path_factory: pytest.TempPathFactory) -> None:
    run = _build(sim_run(tmp_path_factory, *STATIC))
    alignment = run.meta["alignment"]
    # The circle settles from its built pose on camera: when that is enough to align on, it must be right.
    if alignment["confident"]:
        truth = json.loads(Path(str(run.meta["robot_log"]).replace(".robot.jsonl.gz", ".truth.json")).read_text())
        assert abs(alignment["offset_s"] - truth["mocap_clock_minus_robot_clock_s"]) < 0.1
    rows = run.targets[run.mask]
    assert rows.shape[0] > 100
    points = rows[:, :36].reshape(-1, 12, 3).mean(axis=0)
    centre = points.mean(axis=0)
    radii = np.linalg.norm(points[:, :2] - centre[:2], axis=1)
    # Loose: the simulated robot is still being tuned. A 1 m ring, flat in the frame, gravity straight down.
    assert np.all(np.abs(radii - 0.5) < 0.06), radii
    assert np.all(np.abs(points[:, 2]) < 0.06), points[:, 2]
    assert np.all(np.abs(rows[:, 36:42]).max(axis=0) < [0.05, 0.05, 0.05, 0.2, 0.2, 0.2])
    down = np.degrees(np.arccos(np.clip(-rows[:, 44], -1.0, 1.0)))
    assert np.all(down < 5.0)
    np.testing.assert_allclose(np.linalg.norm(rows[:, 42:45], axis=1), 1.0, atol=1e-12)


def test_resampling_leaves_times_outside_the_take_nan() -> None:
    times = np.arange(5) * 0.01
    targets = np.tile(np.r_[np.zeros(42), [0.0, 0.0, -2.0]], (5, 1))
    targets[:, 0] = times
    frame = FrameTargets(times, np.zeros((5, 3)), np.tile(np.eye(3), (5, 1, 1)), targets, np.zeros((5, 3)), 0.2)
    out = resample_targets(frame, [-0.001, 0.0, 0.015, 0.04, 0.0401])
    assert np.isnan(out[0]).all() and np.isnan(out[-1]).all()
    np.testing.assert_allclose(out[1:4, 0], [0.0, 0.015, 0.04])
    np.testing.assert_allclose(out[1:4, 42:45], np.tile([0.0, 0.0, -1.0], (3, 1)))  # renormalised


def _dataset(factory: pytest.TempPathFactory, root: Path) -> list[dict[str, str]]:
    """A dataset directory at ``root``: the dynamic run in its training split, the static one in its test split."""
    runs = []
    for spec, split in ((DYNAMIC, "train"), (STATIC, "test")):
        stem = sim_run(factory, *spec)
        files = {}
        for key, suffix in (("robot_log", ".robot.jsonl.gz"), ("mocap", ".mocap.csv")):
            (root / split).mkdir(exist_ok=True)
            # No truth file next to them: the pipeline must not need it.
            shutil.copy2(stem.with_suffix(suffix), root / split / (stem.name + suffix))
            files[key] = f"{split}/{stem.name}{suffix}"
        runs.append({"name": stem.name, "split": split, **files})
    (root / "manifest.json").write_text(json.dumps({"schema": "goatd.dataset/1", "runs": runs}))
    return runs


def test_a_dataset_is_built_per_split_from_its_manifest_and_cached(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = _dataset(tmp_path_factory, tmp_path)
    built = build.build_dataset(tmp_path)
    assert [r.name for r in built["train"]] == ["g_yawing_in_place__s1"]
    assert [r.name for r in built["test"]] == ["a_static_circle__s2"]
    assert (tmp_path / build.CACHE_DIR / "g_yawing_in_place__s1.npz").is_file()

    def refuse(*args: object, **kwargs: object) -> build.RunData:
        raise AssertionError("rebuilt although the cache is current")

    monkeypatch.setattr(build, "build_run", refuse)
    again = build_split(tmp_path, "train")
    np.testing.assert_array_equal(again[0].inputs, built["train"][0].inputs)
    np.testing.assert_array_equal(again[0].targets, built["train"][0].targets)
    np.testing.assert_array_equal(again[0].mask, built["train"][0].mask)
    assert again[0].meta == built["train"][0].meta
    monkeypatch.undo()

    # A changed file, other options or a manual offset each make a new build.
    log = tmp_path / runs[0]["robot_log"]
    os.utime(log, ns=(log.stat().st_atime_ns, log.stat().st_mtime_ns + 1_000_000_000))
    calls: list[str] = []
    real = build.build_run

    def counting(*args: object, **kwargs: object) -> build.RunData:
        calls.append(str(kwargs.get("name")))
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(build, "build_run", counting)
    build_split(tmp_path, "train")
    build_split(tmp_path, "train", options=BuildOptions(ema_time_constant_s=0.1))
    manual = build_split(tmp_path, "train", manual_offsets_s={"g_yawing_in_place__s1": 1.0})
    assert calls == ["g_yawing_in_place__s1"] * 3
    assert manual[0].meta["alignment"]["method"] == "manual"
    assert not math.isclose(manual[0].meta["alignment"]["offset_s"], built["train"][0].meta["alignment"]["offset_s"])


def test_manual_offsets_are_a_json_object_of_finite_seconds(tmp_path: Path) -> None:
    path = tmp_path / "offsets.json"
    path.write_text('{"run_a": 4.73, "run_b": -2}')
    assert build.read_offsets(path) == {"run_a": 4.73, "run_b": -2.0}
    for text, match in (
        ("[4.73]", "JSON object"),
        ('{"run_a": NaN, "run_b": "1 s", "run_c": true, "run_d": 1}', "not for run_a, run_b, run_c$"),
        ("{", "unreadable"),
    ):
        path.write_text(text)
        with pytest.raises(DatasetError, match=match):
            build.read_offsets(path)
    with pytest.raises(DatasetError, match="unreadable"):
        build.read_offsets(tmp_path / "missing.json")


@pytest.mark.parametrize("command", ["train", "eval"])
def test_an_offset_for_a_run_the_dataset_lacks_is_refused_before_any_work(
    command: str, tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from goatd.commands import eval as eval_command
    from goatd.commands import train as train_command

    _dataset(tmp_path_factory, tmp_path)
    offsets = tmp_path / "offsets.json"
    # A typo'd name: the run would silently keep its cross-correlated offset.
    offsets.write_text(json.dumps({"g_yawing_in_place__s1": 4.7, "g_yawing_in_place_s1": 4.7}))
    module = train_command if command == "train" else eval_command
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    argv = ["--data", str(tmp_path), "--offsets", str(offsets), "--out", str(tmp_path / "out")]
    if command == "train":
        assert train_command.run(parser.parse_args(argv)) == 2
        assert "no run named g_yawing_in_place_s1" in capsys.readouterr().err
        assert not (tmp_path / "out").exists()
    else:
        model = tmp_path / "model.pt"
        model.write_bytes(b"")  # never loaded: the offsets are checked first
        with pytest.raises(eval_command.EvalInputError, match=r"no run of .* named g_yawing_in_place_s1$"):
            eval_command.run(parser.parse_args([*argv, "--model", str(model)]))


def test_a_directory_without_a_manifest_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no manifest"):
        build_split(tmp_path, "train")


def test_an_mcap_recording_builds_the_same_run_as_its_json_lines_log(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """goatd record's MCAP and its JSON Lines log are one recording to training: the same rows, bit for bit."""
    from goatd.base.formats.mcap_log import McapLogWriter
    from goatd.base.formats.robot_log import read_robot_log

    stem = sim_run(tmp_path_factory, *DYNAMIC)
    log = read_robot_log(stem.with_suffix(".robot.jsonl.gz"))
    mcap = tmp_path / f"{stem.name}.mcap"
    with McapLogWriter(mcap, robot_id=log.header.robot_id, source=log.header.source, meta=log.header.meta,
                       started_unix_s=log.header.started_unix_s, fsync=False) as writer:  # fmt: skip
        for record in log.records():
            writer.write(record.topic, record.t, record.data)
    from_jsonl, from_mcap = _build(stem), build_run(mcap, stem.with_suffix(".mocap.csv"), split="train")
    for name in ("times_s", "seq", "inputs", "targets", "input_valid", "target_valid"):
        assert np.array_equal(getattr(from_jsonl, name), getattr(from_mcap, name), equal_nan=name != "seq"), name
