"""The live evaluation (bench/live_eval.py, bench/sim/truth.py): the truth from made-up motion capture of a robot
whose motion is known exactly, the scoring rules, and a short run of the real thing (goatd sim, goatd run, the
smoke script, one seed) with the motion capture of one segment dropped."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench import live_eval
from bench.sim.drive import Recording
from bench.sim.truth import Estimates, Truth, compare, estimates_from_states, truth_from_mocap
from goatd.base.contract import KEY_POINTS, MARKERS

T0 = 1.7e9
RATE_HZ = 20.0


def _frames(stamps_s: np.ndarray, xy_m: np.ndarray, heading_rad: np.ndarray, rate_hz: float) -> list[dict[str, Any]]:
    """``goatd.mocap/1`` messages of a rigid robot (a ring of frame points, the key points 0.5 m out) at the given
    poses, numbered from 0 at ``rate_hz``."""
    angles = np.linspace(0.0, 2 * math.pi, 12, endpoint=False)
    ring = np.stack([0.35 * np.cos(angles), 0.35 * np.sin(angles), 0.1 * np.sin(3 * angles)], axis=1)
    keys = {"marker_front": (0.5, 0.0), "marker_back": (-0.5, 0.0), "marker_left": (0.0, 0.5),
            "marker_right": (0.0, -0.5)}  # fmt: skip
    body = np.vstack([ring, [[*keys[k], 0.0] for k in KEY_POINTS]]) + np.array([0.0, 0.0, 0.2])
    c, s = np.cos(heading_rad)[:, None], np.sin(heading_rad)[:, None]
    world = np.stack([c * body[:, 0] - s * body[:, 1] + xy_m[:, :1], s * body[:, 0] + c * body[:, 1] + xy_m[:, 1:],
                      np.broadcast_to(body[:, 2], c.shape[:1] + body[:, 2].shape)], axis=-1)  # fmt: skip
    return [{"seq": k, "t": float(t), "frame_rate_hz": rate_hz, "names": list(MARKERS), "positions_m": p.tolist()}
            for k, (t, p) in enumerate(zip(stamps_s, world, strict=True))]  # fmt: skip


def _mocap(t_s: np.ndarray, speed_m_s: float, yaw_rad_s: float) -> list[dict[str, Any]]:
    """Frames, every 10 ms, of a robot driving an arc: forward at ``speed_m_s`` while turning at ``yaw_rad_s``."""
    heading = yaw_rad_s * (t_s - t_s[0])
    xy = (speed_m_s / yaw_rad_s) * np.stack([np.sin(heading), 1.0 - np.cos(heading)], axis=1)
    return _frames(t_s, xy, heading, 100.0)


def _estimates(t_s: np.ndarray, u_x: np.ndarray, yaw: np.ndarray) -> Estimates:
    states = [{"t": float(t), "lin_vel": [float(u), 0.0, 0.0], "ang_vel": [0.0, 0.0, float(w)], "width": 0.5}
              for t, u, w in zip(t_s, u_x, yaw, strict=True)]  # fmt: skip
    return estimates_from_states(states)


def test_truth_is_the_frames_forward_speed_and_yaw_rate_at_the_ticks() -> None:
    frames = _mocap(T0 + np.arange(0.0, 10.0, 0.01), 0.3, -0.7)
    ticks = T0 + 1.003 + np.arange(0.0, 8.0, 1 / RATE_HZ)
    u_x, yaw = truth_from_mocap(frames).at(ticks)
    assert u_x == pytest.approx(np.full(len(ticks), 0.3), abs=1e-4)
    assert yaw == pytest.approx(np.full(len(ticks), -0.7), abs=1e-4)


def test_a_crab_is_read_as_the_frames_side_speed_and_reported_beside_the_estimates() -> None:
    """A rover pointing ahead while it slides right at 0.05 m/s (a weak front wheel): u_y -0.05 in the truth, and
    compare() puts the truth's and the estimate's mean side speeds in the score (no target on them)."""
    t = T0 + np.arange(0.0, 10.0, 0.01)
    xy = np.stack([0.3 * (t - T0), -0.05 * (t - T0)], axis=1)
    truth = truth_from_mocap(_frames(t, xy, np.zeros(len(t)), 100.0))
    ticks = T0 + 1.003 + np.arange(0.0, 8.0, 1 / RATE_HZ)
    assert truth.side_at(ticks) == pytest.approx(np.full(len(ticks), -0.05), abs=1e-4)
    states = [{"t": float(k), "lin_vel": [0.3, -0.01, 0.0], "ang_vel": [0.0, 0.0, 0.0], "width": 0.5} for k in ticks]
    score = compare(truth, estimates_from_states(states), T0 + 1.0, T0 + 9.0, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))
    assert score.u_y_true_m_s == pytest.approx(-0.05, abs=1e-4) and score.u_y_estimate_m_s == pytest.approx(-0.01)
    unknown = Truth(truth.t_s, truth.u_x_m_s, truth.yaw_rate_rad_s)  # a truth without the side speed
    assert np.isnan(unknown.side_at(ticks)).all()


def test_a_simulator_behind_real_time_is_read_at_the_host_time_it_showed_the_motion() -> None:
    # 125 frames a simulated second, computed at 80 % of real time (its stamps, on the simulation's clock, fall
    # behind the host's by 0.2 s every second), each delivered 1-6 ms late and one in fifty 40 ms late.
    simulated = np.arange(0.0, 10.0, 1 / 125)
    xy = np.stack([0.3 * simulated + 0.2 * np.sin(0.5 * math.pi * simulated), 0 * simulated], axis=1)
    resynced = 1.0 * (simulated >= 5.0)  # the stamps re-anchored to the host's clock, 5 s in: no hole in the motion
    frames = _frames(T0 + simulated + resynced, xy, np.zeros(len(simulated)), 125.0)
    delivery = np.random.default_rng(3).uniform(0.001, 0.006, len(simulated)) + 0.04 * (
        np.arange(len(simulated)) % 50 == 7
    )
    truth = truth_from_mocap(frames[::-1], list((T0 + simulated / 0.8 + delivery)[::-1]))  # any arrival order
    host = T0 + np.arange(2.0, 11.0, 1 / RATE_HZ)
    u_x, _ = truth.at(host)
    expected = 0.3 + 0.1 * math.pi * np.cos(0.5 * math.pi * 0.8 * (host - T0))
    assert np.nanmax(np.abs(u_x - expected)) < 0.01 and np.isfinite(u_x).all()
    assert truth.lag_s[-1] == pytest.approx(0.25 * simulated[-1] - 1.0, abs=0.015)  # 0.2 s every host second
    at_stamps, _ = truth_from_mocap(frames).at(host[host < T0 + 9.9])  # the stamps alone are off by the lag
    assert np.nanmax(np.abs(at_stamps - expected[host < T0 + 9.9])) > 0.1


def test_a_hole_in_the_motion_capture_is_neither_bridged_nor_scored() -> None:
    t = T0 + np.arange(0.0, 12.0, 0.01)
    frames = [f for f in _mocap(t, 0.3, 0.5) if not T0 + 5.0 <= f["t"] <= T0 + 7.0]
    truth = truth_from_mocap(frames)
    u_x, yaw = truth.at(T0 + np.array([4.9, 6.0, 7.1]))
    assert np.isnan(u_x[1]) and np.isnan(yaw[1])
    assert u_x[[0, 2]] == pytest.approx([0.3, 0.3], abs=0.02) and yaw[[0, 2]] == pytest.approx([0.5, 0.5], abs=0.02)
    ticks = T0 + np.arange(0.0, 12.0, 1 / RATE_HZ)
    est = _estimates(ticks, np.full(len(ticks), 0.3), np.full(len(ticks), 0.5))
    assert compare(truth, est, T0 + 5.0, T0 + 7.0, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03)).flag == "no truth"
    # A window half covered is under MIN_COVERAGE (0.8) and flagged too; one clear of the hole is scored.
    assert compare(truth, est, T0 + 4.0, T0 + 8.0, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03)).flag == "no truth"
    scored = compare(truth, est, T0 + 1.0, T0 + 4.5, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))
    assert scored.flag is None and scored.u_x_mae_m_s < 1e-3 and scored.yaw_gain == pytest.approx(1.0, abs=1e-3)


def test_errors_and_gains_of_an_estimate_that_under_reads() -> None:
    t = T0 + np.arange(0.0, 10.0, 0.01)
    turning = 0.4 + 0.2 * np.sin(t - T0)
    truth = Truth(t, np.full(len(t), 0.001), turning)
    ticks = T0 + np.arange(1.0, 9.0, 1 / RATE_HZ)
    _, true_yaw = truth.at(ticks)
    est = _estimates(ticks, np.full(len(ticks), 0.011), 0.8 * true_yaw)
    score = compare(truth, est, T0 + 1.0, T0 + 9.0, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))
    assert score.flag is None and score.instants == score.expected
    assert score.yaw_gain == pytest.approx(0.8) and score.yaw_mae_rad_s == pytest.approx(0.2 * np.mean(true_yaw))
    assert score.u_x_mae_m_s == pytest.approx(0.010)
    assert math.isnan(score.u_x_gain)  # the truth stands still: a gain on it would compare noise with noise
    # Ticks without an estimate (null vectors, as the daemon sends them) are not scored as zeros.
    gaps = Estimates(est.t_s, np.where((ticks > T0 + 3.0)[:, None], np.nan, est.lin_vel_m_s), est.ang_vel_rad_s,
                     est.width_m)  # fmt: skip
    assert compare(truth, gaps, T0 + 1.0, T0 + 9.0, rate_hz=RATE_HZ, gain_floor=(0.02, 0.03)).flag == "no estimate"


def test_a_segment_one_seed_could_not_score_is_not_judged() -> None:
    t = T0 + np.arange(0.0, 10.0, 0.01)
    truth = Truth(t, np.full(len(t), 0.3), np.zeros(len(t)))
    ticks = T0 + np.arange(0.0, 10.0, 1 / RATE_HZ)
    good = compare(truth, _estimates(ticks, np.full(len(ticks), 0.3), np.zeros(len(ticks))), T0 + 1, T0 + 9,
                   rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))  # fmt: skip
    slow = compare(truth, _estimates(ticks, np.full(len(ticks), 0.2), np.zeros(len(ticks))), T0 + 1, T0 + 9,
                   rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))  # fmt: skip
    blind = compare(Truth(t[:10], t[:10] * 0, t[:10] * 0), _estimates(ticks, ticks * 0, ticks * 0), T0 + 1, T0 + 9,
                    rate_hz=RATE_HZ, gain_floor=(0.02, 0.03))  # fmt: skip
    summary = live_eval.summarise(["a", "b"], [1, 2], [{"a": good, "b": good}, {"a": slow, "b": blind}])
    a, b = summary["rows"]
    assert a["cells"]["u_x_mae_m_s"]["mean"] == pytest.approx(0.05) and a["cells"]["u_x_gain"]["verdict"] == "FAIL"
    assert a["cells"]["u_x_gain"]["min"] == pytest.approx(2 / 3) and a["cells"]["yaw_gain"]["verdict"] == "n/a"
    assert b["flags"] == {"2": "no truth"} and b["cells"]["u_x_mae_m_s"]["verdict"] == "not judged"
    assert summary["unscored"] == ["b"] and summary["met"] == [] and not summary["all_met"]


def _recording(seed: int, *, estimated: bool) -> Recording:
    """A made-up run of the smoke script: the robot on a steady arc, the daemon reading it exactly or, on a host
    too busy for the link, never."""
    starts = T0 + 2.0 + np.cumsum([0.0] + [s.duration_s for s in live_eval.SMOKE.segments])
    ticks = np.arange(T0, starts[-1] + 1.0, 1 / RATE_HZ)
    states = [{"t": float(t), "lin_vel": [0.3, 0.0, 0.0] if estimated else None, "ang_vel": [0.0, 0.0, 0.5]
               if estimated else None, "width": 0.5, "faults": [] if estimated else ["motors.read"]}
              for t in ticks]  # fmt: skip
    frames = _mocap(T0 + np.arange(0.0, starts[-1] + 1.0 - T0, 0.01), 0.3, 0.5)
    spans = list(zip(starts[:-1].tolist(), starts[1:].tolist(), strict=True))
    return Recording(seed, spans, states, [(f["t"] + 0.002, f) for f in frames])


def test_a_run_a_busy_host_left_unscored_is_set_aside_and_run_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = [_recording(1, estimated=False), _recording(1, estimated=True)]
    monkeypatch.setattr(live_eval, "drive", lambda *args, **kwargs: runs.pop(0))
    _, _, scores, set_aside = live_eval._run_seed(tmp_path, live_eval.SMOKE, 1, "", mute=[], attempts=3)
    assert not runs and all(s.flag is None for s in scores.values())
    assert scores["rover_straight"].u_x_mae_m_s < 1e-3 and scores["rover_yaw_-1.0"].yaw_gain == pytest.approx(1.0)
    assert [r["run"] for r in set_aside] == [1] and set(set_aside[0]["unscored"].values()) == {"no estimate"}
    assert set(set_aside[0]["fault_ticks"]["rover_still"]) == {"motors.read"}
    # With one run allowed, the unscored run is what is reported, flagged.
    runs[:] = [_recording(1, estimated=False)]
    _, _, scores, set_aside = live_eval._run_seed(tmp_path, live_eval.SMOKE, 1, "", mute=[], attempts=1)
    assert not set_aside and scores["rover_straight"].flag == "no estimate"


@pytest.mark.timeout(240)
def test_smoke_run_scores_its_segments_and_flags_the_muted_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    muted = "rover_knock"  # a run that a busy host leaves otherwise unscored is run again (--attempts, 3)
    code = live_eval.main(["--script", "smoke", "--seeds", "1", "--out", str(tmp_path), "--mute-mocap", muted])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "live.png").stat().st_size > 10_000
    report = json.loads((tmp_path / "live.json").read_text())
    scores = report["runs"][0]["scores"]
    assert set(scores) == {s.name for s in live_eval.SMOKE.scored}
    for name, score in scores.items():
        if name == muted:
            assert score["flag"] == "no truth" and score["u_x_mae_m_s"] is None
            continue
        assert score["flag"] is None, name
        assert all(math.isfinite(score[k]) for k in ("u_x_mae_m_s", "yaw_mae_rad_s", "u_x_true_m_s")), name
    # The truth is the robot's motion: it drove at about the commanded 0.3 m/s, and turned at -1 rad/s or so.
    assert 0.2 < scores["rover_straight"]["u_x_true_m_s"] < 0.4
    assert -1.2 < scores["rover_yaw_-1.0"]["yaw_true_rad_s"] < -0.5
    assert math.isfinite(scores["rover_straight"]["u_x_gain"]) and scores["rover_still"]["u_x_gain"] is None
    text = (tmp_path / "live.md").read_text()
    assert f"{muted} (seed 1: **no truth**)" in text and "Not scored: rover_knock." in text


@pytest.mark.timeout(120)
def test_a_daemon_that_does_not_come_up_fails_the_run_with_its_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no_such_estimator.pt"
    code = live_eval.main(["--script", "smoke", "--seeds", "1", "--out", str(tmp_path), "--estimator", str(missing)])
    err = capsys.readouterr().err
    assert code == 1 and "goatd run exited" in err and "no_such_estimator.pt" in err
    assert not (tmp_path / "live.json").exists()


@pytest.mark.parametrize("rate", ["0.5", "500"])
def test_a_control_rate_the_daemon_refuses_is_refused_before_anything_runs(
    tmp_path: Path, rate: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as refused:
        live_eval.main(["--script", "smoke", "--seeds", "1", "--out", str(tmp_path), "--rate", rate])
    assert refused.value.code == 2 and "--rate: 1..200 Hz" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
