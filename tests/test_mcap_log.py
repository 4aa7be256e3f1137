"""The MCAP robot log (goatd/base/formats/mcap_log.py): what goatd record --out x.mcap writes and training reads."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from goatd.base.formats import FormatError
from goatd.base.formats.mcap_log import McapLogWriter, read_mcap_log
from goatd.base.formats.robot_log import read_robot_log

T0 = 1_766_366_000.123456


def _write(path: Path, n: int = 300, **options: object) -> None:
    with McapLogWriter(path, robot_id="goat-01", source="test", meta={"seed": 1}, json_prefix="/goat_01/goatd/",
                       fsync=False, **options) as writer:  # type: ignore[arg-type]  # fmt: skip
        for i in range(n):
            t = T0 + i * 0.0100003
            writer.write("state", t, {"seq": i, "t": t, "x": float("nan")})
        writer.count_drop("state", 3)


def test_records_come_back_exactly_with_their_times_and_the_footer(tmp_path: Path) -> None:
    _write(tmp_path / "x.mcap")
    log = read_robot_log(tmp_path / "x.mcap")
    assert not log.truncated and log.dropped == {"state": 3} and len(log) == 300
    assert all(r.t == r.data["t"] and r.data["x"] is None for r in log.records())
    assert log.header.robot_id == "goat-01" and log.header.meta == {"seed": 1}


def test_every_channel_is_cdr_with_a_ros2msg_schema_as_the_ros2_profile_and_rosbag2_need(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapLogWriter(path, robot_id="goat-01", source="test", meta={}, fsync=False) as writer:
        writer.write("state", T0, {"t": T0})
        writer.write_ros("/goat_01/odom", "geometry_msgs/msg/Vector3", "float64 x\nfloat64 y\nfloat64 z\n", T0,
                         b"\x00\x01\x00\x00" + bytes(24))  # fmt: skip
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        schemas = {s.id: (s.name, s.encoding) for s in summary.schemas.values()}
        assert set(encodings.values()) == {"cdr"}
        assert all(schemas[c.schema_id][1] == "ros2msg" for c in summary.channels.values())
        assert schemas[next(c.schema_id for c in summary.channels.values() if c.topic == "goat/goat-01/state")][0] == (
            "std_msgs/msg/String"
        )


def test_a_time_mcap_cannot_hold_is_refused_and_the_recording_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapLogWriter(path, robot_id="goat-01", source="test", meta={}, fsync=False) as writer:
        for bad in (-1.0, 1e20):
            with pytest.raises(FormatError, match="cannot be an MCAP log time"):
                writer.write("cmd/vel", bad, {"t": bad})
        writer.write("state", T0, {"t": T0})
    log = read_mcap_log(path)
    assert [r.topic for r in log.records()] == ["state"] and not log.truncated


def test_a_file_cut_anywhere_reads_as_truncated_with_what_came_before_the_cut(tmp_path: Path) -> None:
    whole = tmp_path / "x.mcap"
    _write(whole, flush_every_records=50)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    counts = []
    for k in range(len(data) // 4, len(data), max(1, len(data) // 150)):
        cut.write_bytes(data[:k])
        log = read_mcap_log(cut)
        assert log.truncated
        counts.append(len(log))
    assert counts == sorted(counts) and counts[-1] >= 250  # every flushed chunk of 50 is kept


def test_a_corrupt_chunk_is_a_format_error_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    _write(path, flush_every_records=50)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError):
        read_mcap_log(path)


def test_a_goatd_record_is_its_json_text_in_a_std_msgs_string(tmp_path: Path) -> None:
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "x.mcap"
    _write(path, n=3)
    with path.open("rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert [json.loads(m.data)["seq"] for _, _, _, m in decoded] == [0, 1, 2]
