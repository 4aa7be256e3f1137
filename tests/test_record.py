"""``goatd record`` end to end: a separate process subscribed on a loopback Zenoh session, fed by a test
publisher, writing a robot log that the training pipeline's reader takes back."""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from helpers import Child, config_file, goatd, peer, wait_until

from goatd.base.formats.robot_log import RobotLogWriter, read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from goatd.recorder import Recorder, RecordError, parse_topics
from goatd.zenoh_session import free_loopback_port

pytestmark = pytest.mark.timeout(120)
START_TIMEOUT_S = 60.0
"""Python, zenoh and the recorder's start, on a loaded 2-core machine."""
MATCH_TIMEOUT_S = 20.0


def sensors(seq: int, t: float) -> dict[str, Any]:
    return {
        "schema": "goatd.sensors/1",
        "seq": seq,
        "t": t,
        "imu": {
            "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0],
            "acceleration_m_s2": [0.0, 0.0, 9.81],
            "free_acceleration_m_s2": [0.0, 0.0, 0.0],
            "rate_of_turn_rad_s": [0.0, 0.0, 0.1 * seq],
            "age_s": None,
        },
        "wheels": {
            "command_m_s": [0.2, 0.2],
            "velocity_m_s": [0.19, 0.18, 0.2, 0.21],
            "current_a": [0.1, 0.1, 0.12, 0.11],
        },
        "winches": {"tendon_length_m": [0.3, 0.31], "command_m": [0.3, 0.3]},
        "faults": ["imu.stale"] if seq == 2 else [],
    }


def test_record_writes_each_topic_and_counts_bad_messages_as_dropped(tmp_path: Path) -> None:
    port = free_loopback_port()
    out = tmp_path / "run.jsonl.gz"
    config = config_file(tmp_path, "rec", listen=port)
    with Child("record", "--config", str(config), "--out", str(out), "--topics", "state,sensors,diag,cmd/vel") as rec:
        rec.wait_stderr(lambda line: "goatd record: recording" in line, START_TIMEOUT_S)
        with peer(port) as session:
            publishers = {t: session.declare_publisher(f"goat/rec/{t}") for t in ("state", "sensors", "diag")}
            # Put only once the recorder's subscriptions have reached this session, or the first puts go nowhere.
            # zenoh's stub types matching_status as bool; at run time it is a MatchingStatus.
            wait_until(
                lambda: all(p.matching_status.matching for p in publishers.values()),  # type: ignore[attr-defined]
                MATCH_TIMEOUT_S,
                "the recorder's subscriptions matched",
            )
            t0 = time.time()
            for seq in range(5):
                publishers["sensors"].put(json.dumps(sensors(seq, t0 + 0.01 * seq)))
            publishers["sensors"].put(json.dumps({"schema": "goatd.sensors/1", "seq": 9}))  # invalid: dropped
            publishers["state"].put(json.dumps({"seq": 1, "t": 1718000000.5, "faults": []}))
            before = time.time()
            publishers["state"].put(json.dumps({"seq": 2, "faults": []}))  # no "t": the receive time
            publishers["state"].put(json.dumps({"seq": 3, "t": "soon"}))  # not a number: the receive time
            publishers["diag"].put(json.dumps({"schema": "goatd.diag/1", "ticks": 10}))
            publishers["diag"].put("[1, 2, 3]")  # JSON but not an object: dropped
            publishers["diag"].put("[" * 5000 + "]" * 5000)  # past the recursion limit: dropped, recording goes on
            publishers["state"].put("{not json")  # dropped; sent last, so its warning means all have arrived
            rec.wait_stderr(lambda line: "'state'" in line and "not JSON" in line, MATCH_TIMEOUT_S)
            for publisher in publishers.values():
                publisher.undeclare()  # type: ignore[no-untyped-call]
        code, lines, err = rec.stop()
    assert code == 0, err
    summary = json.loads(lines[-1])
    assert summary == {
        "path": str(out),
        "records": {"state": 3, "sensors": 5, "diag": 1, "cmd/vel": 0},
        "dropped": {"diag": 2, "sensors": 1, "state": 1},
    }
    log = read_robot_log(out)
    assert log.footer is not None and not log.truncated
    assert log.dropped == {"diag": 2, "sensors": 1, "state": 1}
    assert {topic: len(log.records(topic)) for topic in log.topics()} == {"state": 3, "sensors": 5, "diag": 1}
    assert log.header.robot_id == "rec" and log.header.source == "goatd record"
    assert log.header.meta["topics"] == ["state", "sensors", "diag", "cmd/vel"]
    assert log.header.meta["config"]["robot"]["id"] == "rec"
    states = log.records("state")
    assert states[0].t == 1718000000.5
    assert all(before - 1.0 <= s.t <= time.time() for s in states[1:])
    arrays = sensors_arrays(log.records("sensors"))
    assert list(arrays["seq"]) == [0, 1, 2, 3, 4]
    assert arrays["t"] == pytest.approx([t0 + 0.01 * i for i in range(5)])
    assert [r.t for r in log.records("sensors")] == pytest.approx(list(arrays["t"]))
    assert math.isnan(arrays["imu.age_s"][0]) and list(arrays["faulted"]) == [False, False, True, False, False]
    assert "not an object" in err and "sensors field" in err


def test_an_existing_out_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "run.jsonl"
    out.write_text("precious\n")
    config = str(config_file(tmp_path, "rec"))
    refused = goatd("record", "--config", config, "--out", str(out))
    assert refused.returncode == 2
    assert "exists" in refused.stderr and "--overwrite" in refused.stderr
    assert out.read_text() == "precious\n"
    replaced = goatd("record", "--config", config, "--out", str(out), "--overwrite", "--seconds", "0.3")
    assert replaced.returncode == 0, replaced.stderr
    log = read_robot_log(out)
    assert log.footer is not None and len(log) == 0
    assert json.loads(replaced.stdout.splitlines()[-1])["records"]["mocap"] == 0


class _Payload:
    def __init__(self, text: str) -> None:
        self._bytes = text.encode()

    def to_bytes(self) -> bytes:
        return self._bytes


class _Sample:
    def __init__(self, text: str) -> None:
        self.payload = _Payload(text)


class _Subscriber:
    def undeclare(self) -> None:
        pass


class _Session:
    """Stands in for a zenoh session: keeps the callbacks so that the test can call them as zenoh's threads do."""

    def __init__(self) -> None:
        self.callbacks: dict[str, Callable[[_Sample], None]] = {}

    def declare_subscriber(self, key: str, callback: Callable[[_Sample], None]) -> _Subscriber:
        self.callbacks[key] = callback
        return _Subscriber()


def _held_recorder(release: threading.Event, taken: threading.Event) -> type[Recorder]:
    """A Recorder whose writer thread, once it has taken a message, waits for ``release`` (a disk that stalls)."""

    class SlowRecorder(Recorder):
        def _write(self, topic: str, received_s: float, payload: bytes) -> None:
            taken.set()
            assert release.wait(10)
            super()._write(topic, received_s, payload)

    return SlowRecorder


def test_a_full_queue_counts_drops_instead_of_blocking_zenoh(tmp_path: Path) -> None:
    release, taken = threading.Event(), threading.Event()
    SlowRecorder = _held_recorder(release, taken)
    session = _Session()
    writer = RobotLogWriter(tmp_path / "q.jsonl", robot_id="rec", source="test", meta={}, fsync=False)
    recorder = SlowRecorder(session, "rec", ("state",), writer, queue_size=2)
    recorder.start()
    callback = session.callbacks["goat/rec/state"]
    callback(_Sample('{"seq": 0}'))
    assert taken.wait(5)  # the writer thread holds the first one
    for seq in range(1, 6):
        callback(_Sample(json.dumps({"seq": seq})))  # two fit in the queue, three do not
    release.set()
    recorder.stop()
    log = read_robot_log(tmp_path / "q.jsonl")
    assert [r.data["seq"] for r in log.records("state")] == [0, 1, 2]
    assert log.dropped == {"state": 3}
    assert recorder.summary()["dropped"] == {"state": 3}


def test_topics_are_plain_key_suffixes() -> None:
    assert parse_topics("state, cmd/vel,state,,mocap") == ("state", "cmd/vel", "mocap")
    for bad in ("cmd/*", "_end", "/state", "cmd/", "", "a//b"):
        with pytest.raises(RecordError):
            parse_topics(bad)


def test_a_flood_on_one_topic_is_dropped_there_and_cannot_crowd_out_the_others(tmp_path: Path) -> None:
    release, taken = threading.Event(), threading.Event()
    SlowRecorder = _held_recorder(release, taken)
    session = _Session()
    writer = RobotLogWriter(tmp_path / "f.jsonl", robot_id="rec", source="test", meta={}, fsync=False)
    recorder = SlowRecorder(session, "rec", ("state", "cmd/vel"), writer, queue_size=8)
    recorder.start()
    state, cmd = session.callbacks["goat/rec/state"], session.callbacks["goat/rec/cmd/vel"]
    state(_Sample('{"seq": 0}'))
    assert taken.wait(5)  # the writer is held: everything below waits in the queue
    for _ in range(100):
        cmd(_Sample('{"lin": 0.1, "yaw": 0}'))  # a flood: only its share (4 of 8) is kept
    for seq in range(1, 4):
        state(_Sample(json.dumps({"seq": seq})))  # still room for the robot's own telemetry
    release.set()
    recorder.stop()
    log = read_robot_log(tmp_path / "f.jsonl")
    assert [r.data["seq"] for r in log.records("state")] == [0, 1, 2, 3]
    assert len(log.records("cmd/vel")) == 4
    assert log.dropped == {"cmd/vel": 96}
