"""The soak (bench/soak.py, ``make soak``), briefly: a smoke test that it runs, injects, recovers and measures. The
hour-long figures come from ``make soak`` alone."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.soak import report_markdown, soak


@pytest.mark.timeout(150)
def test_a_short_soak_injects_faults_recovers_from_them_and_samples_memory(tmp_path: Path) -> None:
    report = soak(20.0, seed=3, tmp=tmp_path)
    assert report.alive
    assert sum(report.faults_injected.values()) >= 1
    assert sum(report.faults_recovered.values()) + len(report.unrecovered) == sum(report.faults_injected.values())
    assert len(report.rss_kb) >= 2 and report.ticks is not None and report.ticks > 0
    assert "faults recovered / injected" in report_markdown(report, when="test")
