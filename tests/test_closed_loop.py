"""The closed-loop experiments (bench/closed_loop.py, bench/closed_loop_report.py): the ground-truth reduction on
made-up motion capture of a robot whose path and heading are known exactly, the variants' configs, the targets on
made-up runs, and a quick run of the real thing (goatd sim, goatd run, one seed, short drives)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench import closed_loop, closed_loop_report
from bench.closed_loop import steady_yaw_error, track_from_mocap, travel_before_off_course
from bench.model.mjcf import NAMES
from goatd.base.contract import KEY_POINTS
from goatd.base.schema import parse_yaml, section
from goatd.control.gains import PAPER_GAINS, TUNED_GAINS
from goatd.control.settings import ControlSettings


def _frames(t_s: np.ndarray, xy: np.ndarray, heading: np.ndarray) -> list[dict[str, object]]:
    """Mocap messages of a rigid 1 m cross (front/back/left/right key points) at the given poses."""
    frames = []
    names = list(NAMES.markers)
    for k, (t, (x, y), h) in enumerate(zip(t_s, xy, heading, strict=True)):
        fwd, left = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
        keys = {"marker_front": fwd * 0.5, "marker_back": -fwd * 0.5, "marker_left": left * 0.5,
                "marker_right": -left * 0.5}  # fmt: skip
        positions = [[0.0, 0.0, 0.2] for _ in names]
        for name in KEY_POINTS:
            px, py = np.array([x, y]) + keys[name]
            positions[names.index(name)] = [float(px), float(py), 0.2]
        frames.append({"seq": k, "t": float(t), "positions_m": positions})
    return frames


def test_a_steady_turn_reads_back_its_yaw_rate_across_the_wrap() -> None:
    t = 1e9 + np.arange(0.0, 12.0, 0.008)
    heading = 0.6 * (t - t[0]) + 3.0  # crosses ±π several times
    track = track_from_mocap(_frames(t, np.zeros((len(t), 2)), heading))
    error, rate = steady_yaw_error(track, 0.8, t[0] + 4.0, t[-1] - 1.0)
    assert rate == pytest.approx(0.6, abs=1e-6) and error == pytest.approx(0.2, abs=1e-6)


def test_travel_stops_counting_when_the_robot_leaves_the_start_line() -> None:
    t = 1e9 + np.arange(0.0, 20.0, 0.008)
    s = t - t[0]
    start_heading = 0.7
    # 0.3 m/s forward, drifting left at 0.05 m/s: 0.5 m off the line after 10 s, 3 m along.
    forward = np.array([math.cos(start_heading), math.sin(start_heading)])
    left = np.array([-forward[1], forward[0]])
    xy = np.outer(0.3 * s, forward) + np.outer(0.05 * s, left) + [2.0, -1.0]
    drifting = track_from_mocap(_frames(t, xy, np.full(len(t), start_heading)))
    travel = travel_before_off_course(drifting, t[0], t[-1], 0.5)
    assert travel.off_course and travel.along_m == pytest.approx(3.0, abs=0.01)
    assert travel.speed_m_s == pytest.approx(0.3, abs=1e-6)
    assert travel.duration_s == pytest.approx(10.0, abs=0.02) and travel.heading_change_deg == pytest.approx(0.0)
    straight = travel_before_off_course(
        track_from_mocap(_frames(t, np.outer(0.3 * s, forward), np.full(len(t), start_heading))), t[0], t[-1], 0.5
    )
    assert not straight.off_course and straight.along_m == pytest.approx(0.3 * s[-1], abs=1e-6)


def test_off_course_is_seen_while_the_robot_drives() -> None:
    t = 1e9 + np.arange(0.0, 13.0, 0.01)
    s = t - t[0]
    # 0.3 m/s along x, drifting left at 0.05 m/s: 0.5 m off the line 10 s in.
    drifting = _frames(t, np.stack([0.3 * s, 0.05 * s], axis=1), np.zeros(len(t)))
    since = closed_loop._off_course_since(drifting, t[0], t[-1])
    assert since == pytest.approx(3.0, abs=0.05)
    assert closed_loop._off_course_since(drifting, t[0], t[0] + 9.0) is None  # not yet, 9 s in
    straight = _frames(t, np.stack([0.3 * s, 0 * s], axis=1), np.zeros(len(t)))
    assert closed_loop._off_course_since(straight, t[0], t[-1]) is None
    assert closed_loop._off_course_since(drifting[:5], t[0], t[4]) is None  # too few frames to tell


@pytest.mark.parametrize("variant", closed_loop.YAW_VARIANTS + closed_loop.WHEEL_VARIANTS, ids=lambda v: v.key)
def test_every_variant_is_a_control_section_the_daemon_accepts(variant: closed_loop.Variant) -> None:
    control = section(ControlSettings, parse_yaml(variant.control_yaml, source="v")["control"], source="v")
    assert control.pid_enabled == variant.key.startswith(("pid_", "heading_hold"))
    assert control.profile == ("tuned" if variant.key == "pid_tuned" else "paper")
    assert control.heading_hold == (variant.key == "heading_hold")
    assert control.width_mode == ("fixed" if variant.key == "fixed_w" else "estimated")
    if variant.key == "pid_tuned":
        assert control.gains == TUNED_GAINS
    elif control.pid_enabled:
        assert control.gains == PAPER_GAINS


# --- the report on made-up runs ---------------------------------------------------------------------------------


def _yaw(variant: str, seed: int, error: float) -> dict[str, Any]:
    t = np.arange(0.0, 20.0, 0.04)
    return {"variant": variant, "seed": seed, "steady_error_rad_s": error, "abs_error_rad_s": abs(error),
            "true_yaw_rate_rad_s": 0.8 - error, "estimated_yaw_rate_rad_s": 0.8 - error, "width_used_m": 0.7,
            "estimated_share": 1.0, "trace": {"t_s": t.tolist(), "yaw_rate_rad_s": [0.8 - error] * len(t)}}  # fmt: skip


def _wheel(variant: str, fault: str, seed: int, along_m: float, off_course: bool) -> dict[str, Any]:
    x = np.linspace(0.0, along_m, 50)
    return {"variant": variant, "fault": fault, "seed": seed, "along_m": along_m, "speed_m_s": 0.38,
            "off_course": off_course, "lateral_end_m": -0.5 if off_course else -0.1, "heading_change_deg": -5.0,
            "duration_s": along_m / 0.38, "max_lateral_m": 0.5 if off_course else 0.1, "driven_s": along_m / 0.38,
            "estimated_speed_m_s": None, "estimated_share": 0.95,
            "path_xy_m": np.stack([x, -0.1 * x], axis=1).tolist(), "start_heading_rad": 0.3}  # fmt: skip


def _runs(seeds: list[int], *, hold_off_course_seed: int | None) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Made-up runs of every variant: the paper's profile 0.10 rad/s off (± 0.01 by seed), the tuned 0.04, each
    closed loop four times the open loop's 1.5 m; heading hold off course on one seed if asked."""
    yaw = [_yaw(v, s, e + 0.01 * (s - 2)) for s in seeds
           for v, e in (("fixed_w", 0.45), ("estimated_w", 0.3), ("pid_paper", 0.10), ("pid_tuned", 0.04))]  # fmt: skip
    wheel = []
    for s in seeds:
        for fault in closed_loop.FAULTS:
            wheel.append(_wheel("open_loop", fault.key, s, 1.5, True))
            wheel.append(_wheel("pid_paper", fault.key, s, 6.0, True))
            wheel.append(_wheel("pid_tuned", fault.key, s, 7.0, True))
            wheel.append(_wheel("heading_hold", fault.key, s, 15.0, s == hold_off_course_seed))
    return yaw, wheel


@pytest.mark.parametrize("strict", [False, True])
def test_targets_are_judged_on_the_mean_and_heading_hold_on_every_seed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, strict: bool
) -> None:
    monkeypatch.setattr(closed_loop, "run_all", lambda *a, **k: _runs([1, 2, 3], hold_off_course_seed=None))
    code = closed_loop.main(["--out", str(tmp_path), "--seeds", "1", "2", "3", *(["--strict"] if strict else [])])
    assert code == 0
    report = json.loads((tmp_path / "closed_loop.json").read_text())
    targets = {t["key"]: t for t in report["summary"]["targets"]}
    assert {t["verdict"] for t in targets.values()} == {"met"} and report["summary"]["all_met"]
    paper = targets["yaw_paper"]["value"]
    assert paper["mean"] == pytest.approx(0.10) and paper["min"] == pytest.approx(0.09)
    assert paper["values"] == pytest.approx([0.09, 0.10, 0.11])
    assert targets["ratio_rear_left_0.6"]["value"]["mean"] == pytest.approx(4.0)
    text = (tmp_path / "closed_loop.md").read_text()
    assert "0.100 (0.090–0.110)" in text and "No target missed." in text
    assert (tmp_path / "closed_loop.png").stat().st_size > 10_000
    # Heading hold off course on one seed of three misses its target, whatever the mean; so does a profile whose
    # mean error is above its target though one seed is under it.
    yaw, wheel = _runs([1, 2, 3], hold_off_course_seed=2)
    yaw = [dict(r, abs_error_rad_s=0.06 + 0.01 * (r["seed"] - 2)) if r["variant"] == "pid_tuned" else r for r in yaw]
    monkeypatch.setattr(closed_loop, "run_all", lambda *a, **k: (yaw, wheel))
    code = closed_loop.main(["--out", str(tmp_path), "--seeds", "1", "2", "3", *(["--strict"] if strict else [])])
    assert code == (1 if strict else 0)
    report = json.loads((tmp_path / "closed_loop.json").read_text())
    verdicts = {t["key"]: t["verdict"] for t in report["summary"]["targets"]}
    assert verdicts == {"yaw_paper": "met", "yaw_tuned": "MISSED", "ratio_front_right_0.75": "met",
                        "heading_hold_front_right_0.75": "MISSED", "ratio_rear_left_0.6": "met",
                        "heading_hold_rear_left_0.6": "MISSED"}  # fmt: skip
    assert "Missed: yaw tracking, tuned profile" in (tmp_path / "closed_loop.md").read_text()


def test_the_distance_ratio_pairs_the_runs_seed_by_seed() -> None:
    wheel = [_wheel("open_loop", "f", 1, 1.0, True), _wheel("open_loop", "f", 2, 2.0, True),
             _wheel("pid_paper", "f", 2, 8.0, True), _wheel("pid_paper", "f", 1, 2.0, True)]  # fmt: skip
    assert closed_loop_report._ratios(wheel, "f", "pid_paper") == [2.0, 4.0]


# --- the real thing ------------------------------------------------------------------------------------------------


@pytest.mark.timeout(240)
def test_quick_run_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = closed_loop.main(["--quick", "--seeds", "4", "5", "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr().err
    report = json.loads((tmp_path / "closed_loop.json").read_text())
    assert report["quick"] and report["seeds"] == [4]
    assert [(r["variant"], r["seed"]) for r in report["yaw"]] == [(v, 4) for v in closed_loop.QUICK_YAW]
    ran = [(r["fault"], r["variant"]) for r in report["broken_wheel"]]
    assert ran == [(f, v) for f, variants in closed_loop.QUICK_WHEEL.items() for v in variants]
    for row in report["yaw"]:
        assert math.isfinite(row["steady_error_rad_s"]) and row["trace"]["t_s"]
    for row in report["broken_wheel"]:
        assert math.isfinite(row["along_m"]) and len(row["path_xy_m"]) > 10 and isinstance(row["off_course"], bool)
    verdicts = {t["key"]: t["verdict"] for t in report["summary"]["targets"]}
    assert verdicts["yaw_tuned"] == "not run" and verdicts["ratio_front_right_0.75"] == "not run"
    assert verdicts["yaw_paper"] in {"met", "MISSED"} and verdicts["heading_hold_front_right_0.75"] in {"met", "MISSED"}
    assert not report["summary"]["all_met"]
    text = (tmp_path / "closed_loop.md").read_text()
    assert "--quick" in text and "## Broken wheel: rover" in text and "Not run: " in text
    assert (tmp_path / "closed_loop.png").stat().st_size > 10_000


@pytest.mark.timeout(120)
def test_a_daemon_that_does_not_come_up_fails_the_run_with_its_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no_such_estimator.pt"
    code = closed_loop.main(["--quick", "--out", str(tmp_path), "--estimator", str(missing)])
    err = capsys.readouterr().err
    assert code == 1 and "goatd run exited" in err and "no_such_estimator.pt" in err
    assert not (tmp_path / "closed_loop.json").exists()
