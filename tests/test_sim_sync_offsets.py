"""The sync-tap offsets of a simulated dataset: read from the truth files, round-tripping into goatd train's
--offsets reader, and a truth file without an offset refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.sim import sync_offsets
from policy.data.build import DatasetError, read_offsets

pytestmark = pytest.mark.timeout(30)


def _dataset(root: Path, truths: dict[str, object]) -> None:
    runs = []
    for name, truth in truths.items():
        (root / "train").mkdir(parents=True, exist_ok=True)
        if truth is not None:
            (root / "train" / f"{name}.truth.json").write_text(json.dumps(truth))
        runs.append(
            {"name": name, "split": "train", "robot_log": f"train/{name}.robot.jsonl.gz", "mocap": f"train/{name}.csv"}
        )
    (root / "manifest.json").write_text(json.dumps({"schema": "goatd.dataset/1", "runs": runs}))


def test_the_offsets_come_from_the_truth_files_and_read_back_as_goatd_train_reads_them(tmp_path: Path) -> None:
    _dataset(tmp_path, {"a__s1": {"mocap_clock_minus_robot_clock_s": 4.73}, "b__s2": None})
    out = tmp_path / "offsets.json"
    assert sync_offsets.main([str(tmp_path), "--out", str(out)]) == 0
    # A run without a truth file (a real recording in the same manifest) is left to the alignment.
    assert read_offsets(out) == {"a__s1": 4.73}


def test_a_truth_file_without_an_offset_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _dataset(tmp_path, {"a__s1": {"note": "no offset"}})
    with pytest.raises(DatasetError, match="no clock offset"):
        sync_offsets.sync_offsets(tmp_path)
    assert sync_offsets.main([str(tmp_path)]) == 1
    assert "a__s1.truth.json: no clock offset" in capsys.readouterr().err
