"""The fault matrix (bench/faults.py, ``make faults``): one row of it end to end, as its smoke test. The matrix
itself is a benchmark-style run outside the suite; this checks that a row still measures what it says."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.faults import FAULTS, report_markdown, run_fault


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
