"""The wind-down calibration sweep (bench/wind_down.py) on made-up runs: each α's variant is the paper profile
with that α in force, the report's cells are the seeds' mean and spread, the α nearest the paper is marked, and
the turn-tail cases are the old α and the shipped one without and with the reset."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from bench import wind_down
from bench.closed_loop import Variant
from goatd.base.schema import parse_yaml, section
from goatd.control.gains import PAPER_GAINS
from goatd.control.pid import VelocityPid
from goatd.control.settings import ControlSettings


def test_each_alpha_runs_the_paper_gains_with_that_alpha_in_force() -> None:
    for alpha in (0.95, 0.9975, 1.0):
        text = wind_down.variant(alpha).control_yaml
        control = section(ControlSettings, parse_yaml(text, source="variant")["control"], source="variant")
        assert control.profile == "paper" and control.pid_enabled and not control.heading_hold
        assert control.gains.yaw == PAPER_GAINS.yaw and VelocityPid.from_settings(control).yaw.wind_down == alpha


def test_memory_is_the_time_constant_of_the_decay() -> None:
    assert wind_down.memory_s(0.95) == pytest.approx(0.975, abs=0.001)
    assert wind_down.memory_s(0.9975) == pytest.approx(20.0, abs=0.03)
    assert math.isinf(wind_down.memory_s(1.0)) and wind_down.memory_s(0.0) == 0.0


def fake_runs(monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, int]]:
    called: list[tuple[float, int]] = []

    def yaw_run(tmp: Path, variant: Variant, seed: int, **kwargs: Any) -> dict[str, Any]:
        alpha = float(variant.control["wind_down"])
        called.append((alpha, seed))
        error = 0.2 - 0.1 * alpha**20 + 0.001 * seed  # falls with α; seeds differ by a little
        return {"steady_error_rad_s": error, "true_yaw_rate_rad_s": 0.8 - error, "trace": {"t_s": [0.0]}}

    def turn_tail_run(tmp: Path, variant: Variant, seed: int, **kwargs: Any) -> dict[str, Any]:
        kept = variant.control.get("integral_reset_on_sign_change", True)
        after = 0.02 if kept else 0.5 + 0.01 * seed  # without the reset the rover turns on
        return {"variant": variant.key, "seed": seed, "turn_rad": 3.0, "after_rad": after, "after_last_5_s_rad": 0.0}

    monkeypatch.setattr(wind_down, "yaw_run", yaw_run)
    monkeypatch.setattr(wind_down, "turn_tail_run", turn_tail_run)
    return called


def test_the_report_gives_each_alphas_mean_and_spread_and_marks_the_nearest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    called = fake_runs(monkeypatch)
    runs = wind_down.sweep(tmp_path, [0.5, 0.99, 1.0], [1, 2, 3], estimator=None, durations=wind_down.FULL)
    assert called == [(a, s) for s in (1, 2, 3) for a in (0.5, 0.99, 1.0)] and all("trace" not in r for r in runs)
    summary = wind_down.summarise(runs, shipped=0.99)
    by_alpha = {row["alpha"]: row for row in summary["rows"]}
    expected = 0.2 - 0.1 * 0.99**20
    assert by_alpha[0.99]["error_rad_s"] == pytest.approx(expected + 0.002)
    assert (by_alpha[0.99]["error_min_rad_s"], by_alpha[0.99]["error_max_rad_s"]) == pytest.approx(
        (expected + 0.001, expected + 0.003)
    )
    errors = {a: row["error_rad_s"] for a, row in by_alpha.items()}
    assert summary["nearest_alpha"] == 1.0 == min(errors, key=lambda a: abs(errors[a] - wind_down.PAPER_ERROR_RAD_S))
    durations = {"yaw_turn_s": 20.0, "yaw_scored_s": 12.0}
    report = {"summary": summary, "seeds": [1, 2, 3], "revision": "x", "wall_s": 60.0, "durations": durations}
    text = wind_down.markdown({**report, "yaw_command_rad_s": 0.8})
    rows = [line for line in text.splitlines() if line.startswith("| 0") or line.startswith("| 1")]
    assert len(rows) == 3 and "**shipped**" in rows[1] and "nearest the paper's" in rows[2] and "| ∞ |" in rows[2]


def test_main_writes_the_report_and_refuses_an_alpha_out_of_range(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_runs(monkeypatch)
    assert wind_down.main(["--out", str(tmp_path), "--alphas", "0.95", "0.9975", "--seeds", "1"]) == 0
    data = json.loads((tmp_path / "wind_down.json").read_text())
    assert [r["alpha"] for r in data["summary"]["rows"]] == [0.95, 0.9975]
    assert data["summary"]["shipped_alpha"] == PAPER_GAINS.wind_down
    text = (tmp_path / "wind_down.md").read_text()
    assert "**shipped**" in text and len(data["tails"]) == len(wind_down.TAIL_CASES)
    tail_rows = [line for line in text.splitlines() if line.startswith("| α ") and "reset" in line]
    assert len(tail_rows) == 3 and "| 29.2 (29.2–29.2) |" in tail_rows[1] and "| 1.1 (1.1–1.1) |" in tail_rows[2]
    assert wind_down.main(["--out", str(tmp_path), "--alphas", "0.95", "--seeds", "1", "--no-tail"]) == 0
    assert json.loads((tmp_path / "wind_down.json").read_text())["tails"] == []
    with pytest.raises(SystemExit) as exit_info:
        wind_down.main(["--out", str(tmp_path), "--alphas", "1.5"])
    assert exit_info.value.code == 2


def test_the_tail_cases_are_the_old_alpha_and_the_shipped_one_without_and_with_the_reset() -> None:
    controls = [
        section(ControlSettings, parse_yaml(case.control_yaml, source="case")["control"], source="case")
        for case in wind_down.TAIL_CASES
    ]
    assert [c.gains.wind_down for c in controls] == [0.95, PAPER_GAINS.wind_down, PAPER_GAINS.wind_down]
    assert [c.integral_reset_on_sign_change for c in controls] == [True, False, True]
    assert all(c.profile == "paper" and c.pid_enabled and not c.heading_hold for c in controls)
