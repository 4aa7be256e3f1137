"""The yaw-gain tuning search (bench/tune.py) with made-up scoring functions of known minima: no simulator."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from bench import tune
from bench.closed_loop import Variant
from bench.tune import BOUNDS, Bound, Score, search
from goatd.base import jsonsafe
from goatd.base.schema import parse_yaml, section
from goatd.control.gains import PAPER_GAINS, TUNED_GAINS, PidGainsSettings
from goatd.control.settings import ControlSettings

OPTIMUM = {"kp": 2.4, "ki": 0.04, "kd": 0.006}


def _bowl(optimum: Mapping[str, float]) -> tune.ScoreFunction:
    """A bowl in log-space around ``optimum``, offset a little by the seed (deterministic for a seed)."""

    def score(gains: Mapping[str, float], seed: int) -> Score:
        distance = sum(math.log(gains[k] / optimum[k]) ** 2 for k in optimum)
        return Score(distance + 0.001 * seed, {"distance": distance})

    return score


def _within_bounds(result: tune.Search) -> bool:
    return all(b.low <= c.gains[b.name] <= b.high for c in result.candidates for b in BOUNDS)


def test_the_search_finds_the_minimum_of_a_known_function() -> None:
    result = search(_bowl(OPTIMUM), BOUNDS, [1, 2, 3], rng_seed=5, random_n=40, rounds=6, finalists=3)
    best = result.candidates[result.winner].gains
    for name, value in OPTIMUM.items():
        assert best[name] == pytest.approx(value, rel=0.15), name
    assert _within_bounds(result)
    # The winner is the best of the search seed's ranking too: the finalists carry every seed's score.
    assert result.winner in result.finalists and len(result.finalists) == 3
    assert all(set(result.candidates[i].scores) == {1, 2, 3} for i in result.finalists)
    assert all(set(c.scores) == {1} for c in result.candidates if c.index not in result.finalists)


def test_the_search_is_deterministic_for_a_seed_and_changes_with_it() -> None:
    def gains(rng_seed: int) -> list[dict[str, float]]:
        result = search(_bowl(OPTIMUM), BOUNDS, [1], rng_seed=rng_seed, random_n=6, rounds=1, finalists=1)
        return [c.gains for c in result.candidates]

    assert gains(11) == gains(11)
    assert gains(11) != gains(12)


def test_a_minimum_outside_the_bounds_is_sought_at_the_bound_and_never_beyond() -> None:
    outside = {"kp": 40.0, "ki": 0.0001, "kd": 0.006}
    result = search(_bowl(outside), BOUNDS, [1], rng_seed=2, random_n=20, rounds=4, step=0.3, finalists=1)
    assert _within_bounds(result)
    best = result.candidates[result.winner].gains
    assert best["kp"] == BOUNDS[0].high and best["ki"] == BOUNDS[1].low


def test_gains_are_rounded_before_they_are_scored_and_a_point_is_scored_once() -> None:
    scored: list[dict[str, float]] = []

    def score(gains: Mapping[str, float], seed: int) -> Score:
        scored.append(dict(gains))
        return Score(sum(gains.values()))

    start = [{"kp": 1.23456, "ki": 0.0123456, "kd": 0.0123}, {"kp": 1.23449, "ki": 0.012345, "kd": 0.0123}]
    result = search(score, BOUNDS, [1, 2], rng_seed=0, start=start, random_n=0, rounds=0, finalists=2)
    assert scored == [{"kp": 1.23, "ki": 0.0123, "kd": 0.0123}] * 2  # one point, on its two seeds
    assert len(result.candidates) == 1 and result.finalists == [0]


def test_the_winner_has_the_lowest_mean_over_the_seeds_not_the_best_search_score() -> None:
    lucky, steady = {"kp": 1.0, "ki": 0.01, "kd": 0.01}, {"kp": 2.0, "ki": 0.1, "kd": 0.01}

    def score(gains: Mapping[str, float], seed: int) -> Score:
        if gains == lucky:
            return Score(0.0 if seed == 1 else 10.0)
        return Score(1.0)

    result = search(score, BOUNDS, [1, 2, 3], rng_seed=0, start=[lucky, steady], random_n=0, rounds=0, finalists=2)
    assert result.finalists == [0, 1] and result.winner == 1
    assert result.candidates[0].mean == pytest.approx(20 / 3)


def test_a_linear_bound_round_trips() -> None:
    b = Bound("x", 0.0, 2.0, log=False)
    assert b.from_unit(b.to_unit(0.5)) == 0.5 and b.from_unit(1.5) == 2.0 and b.from_unit(-1.0) == 0.0


def test_the_report_lists_every_candidate_with_its_scores_and_the_winner(tmp_path: Path) -> None:
    result = search(_bowl(OPTIMUM), BOUNDS, [1, 2], rng_seed=3, start=tune.START, random_n=3, rounds=1, finalists=2)
    report = tune.report(result, BOUNDS, {"search_seed": 3, "wall_s": 1.0})
    data = jsonsafe.loads(jsonsafe.dumps(report))
    assert [c["index"] for c in data["candidates"]] == list(range(len(result.candidates)))
    assert len(data["candidates"]) >= 2 + 3  # the two start points and three random ones, then the refinement
    assert [c["stage"] for c in data["candidates"][:5]] == ["start", "start", "random", "random", "random"]
    assert (
        data["winner"]["index"] == result.winner and data["winner"]["gains"] == result.candidates[result.winner].gains
    )
    for c in data["candidates"]:
        seeds = [s["seed"] for s in c["scores"]]
        assert seeds == ([1, 2] if c["finalist"] else [1]) and all("distance" in s for s in c["scores"])
    text = tune.markdown(data)
    rows = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == len(result.candidates)
    assert sum("**winner**" in row for row in rows) == 1
    winner = result.candidates[result.winner].gains
    assert f"kp={winner['kp']:g}, ki={winner['ki']:g}, kd={winner['kd']:g}" in text


def test_the_winner_text_is_config_the_daemon_accepts() -> None:
    gains = {"kp": 2.7, "ki": 0.062, "kd": 0.0041}
    python, config = tune.winner_text(gains).splitlines()
    control = section(ControlSettings, parse_yaml(config, source="winner")["control"], source="winner")
    assert control.profile == "tuned" and control.gains.forward == PAPER_GAINS.forward
    assert control.gains.yaw == PidGainsSettings(kp=2.7, ki=0.062, kd=0.0041, integral_limit=tune.INTEGRAL_LIMIT)
    assert control.gains.wind_down == TUNED_GAINS.wind_down
    assert "yaw=PidGainsSettings(kp=2.7, ki=0.062, kd=0.0041, integral_limit=0.5), wind_down=0.95" in python


def test_the_rig_score_runs_the_candidate_as_the_yaw_override_and_adds_its_scaled_terms(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs: list[tuple[str, Any, int, dict[str, Any]]] = []

    def yaw_run(tmp: Path, variant: Variant, seed: int, **kwargs: Any) -> dict[str, Any]:
        runs.append(("yaw", variant, seed, kwargs))
        return {"abs_error_rad_s": 0.02, "estimated_share": 0.99}

    def broken_wheel_run(tmp: Path, variant: Variant, fault: Any, seed: int, **kwargs: Any) -> dict[str, Any]:
        runs.append(("wheel", variant, seed, {"fault": fault, **kwargs}))
        return {"max_lateral_m": 0.25, "along_m": 5.0, "estimated_share": 0.9}

    monkeypatch.setattr(tune, "yaw_run", yaw_run)
    monkeypatch.setattr(tune, "broken_wheel_run", broken_wheel_run)
    score = tune.rig_score(tmp_path, estimator=None, durations=tune.TUNE)({"kp": 3.0, "ki": 0.2, "kd": 0.02}, 7)
    assert score.value == pytest.approx(0.02 / 0.05 + 0.25 / 0.5)
    assert score.parts["estimated_share"] == 0.9
    (_, turn, turn_seed, _), (_, drive, drive_seed, drive_args) = runs
    assert turn is drive and turn_seed == drive_seed == 7
    assert drive_args["fault"] == tune.FAULT and drive_args["stop_off_course"] is False
    control = section(ControlSettings, parse_yaml(turn.control_yaml, source="variant")["control"], source="variant")
    assert control.pid_enabled and control.profile == "tuned" and not control.heading_hold
    assert control.gains.yaw == PidGainsSettings(kp=3.0, ki=0.2, kd=0.02, integral_limit=tune.INTEGRAL_LIMIT)
    # The candidates are scored with the α the shipped winner was searched with, not the paper profile's.
    assert control.gains.forward == PAPER_GAINS.forward and control.gains.wind_down == TUNED_GAINS.wind_down == 0.95
