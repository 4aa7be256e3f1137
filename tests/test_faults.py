"""The fault matrix (bench/faults.py, ``make faults``): one row of it end to end, as its smoke test. The matrix
itself is a benchmark-style run outside the suite; this checks that a row still measures what it says."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.faults import FAULTS, GoalWatch, Row, report_markdown, run_fault


@pytest.mark.timeout(120)
def test_a_silent_motor_row_stops_the_wheels_at_the_motors_resumes_and_records_everything(tmp_path: Path) -> None:
    (fault,) = [f for f in FAULTS if f.name == "one motor silent"]
    row = run_fault(fault, tmp_path)
    assert row.survived and row.outcome == "running"
    assert row.stop_s is not None and row.stop_budget_s is not None  # measured at the emulated motors
    assert row.resume_s is not None
    assert "motors.read" in row.reported or "motors.timeout" in row.reported
    assert row.recording_ok, row.recording
    text = report_markdown([row], when="test")
    assert "| one motor silent | running |" in text


def _watch(samples: list[tuple[float, tuple[int, ...]]]) -> GoalWatch:
    """A goal watch holding these polls, stamped as if each goal changed at its poll (no session: never started)."""
    watch = GoalWatch(session=None, robot="x", wheel_ids=(11, 12))  # type: ignore[arg-type]
    watch.samples = samples
    watch.changed_s = {t: t for t, _ in samples}
    return watch


def test_resume_is_timed_to_the_wheels_back_at_speed_for_good_not_to_a_brief_return_between_two_holds() -> None:
    moving = lambda goals: min(goals) >= 80  # noqa: E731
    samples = [(0.0, (100, 100)), (0.02, (0, 0)), (0.04, (100, 100)), (0.06, (0, 0)), (0.08, (0, 0))]
    samples += [(0.1 + 0.02 * k, (10 * k, 10 * k)) for k in range(11)]  # the ramp back: 80 at t = 0.26
    watch = _watch(samples)
    assert watch.final_stretch(0.0, 0.4, moving) == pytest.approx(0.26)
    assert watch.interruptions(0.0, 0.4, moving) == [pytest.approx([0.02, 0.04]), pytest.approx([0.06, 0.26])]
    assert watch.stopped_until(0.0, 0.09) == pytest.approx(0.06)  # the zeros that last, not the first dip
    assert watch.final_stretch(0.0, 0.09, moving) is None  # not back by then


def test_several_runs_of_a_fault_make_one_line_with_the_spread_and_a_count_of_the_runs_met() -> None:
    (fault,) = [f for f in FAULTS if f.name == "one motor silent"]
    rows = [
        Row(fault.name, True, "running", stop, 0.1, None, 0.3 + stop, [[stop, 0.4]], ["motors.read"],
            {"bus.read_timeouts": n}, "122 states", True, stop <= 0.1, "")
        for stop, n in ((0.06, 3), (0.08, 4), (0.12, 3))
    ]  # fmt: skip
    text = report_markdown(rows, when="test")
    assert text.count("| one motor silent |") == 1
    assert "| one motor silent | running (3/3) | 87 ms (60–120) (≤ 100 ms) | 387 ms (360–420) |" in text
    assert "bus.read_timeouts 3–4" in text and "complete 3/3" in text and "met 2/3 |" in text
