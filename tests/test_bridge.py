"""``goatd bridge`` end to end, judged by decoders that are not the bridge's: the real daemon on ``goatd sim``
behind mutual TLS, the bridge as its own process, and this test as a plain Zenoh peer of the ROS graph that
subscribes on rmw_zenoh's key expressions and decodes with rosbags' typestore; a Foxglove WebSocket client; and
``goatd record --out x.mcap`` read back with the mcap library and mcap-ros2-support's decoder.

The names and bytes rmw_zenoh expects are checked against values published by others (rmw_zenoh's design, a
token captured from rmw_zenoh_cpp), not against the bridge's own functions.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import shutil
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers import Child, wait_until
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from bench.sim.rig import Daemon, daemon, loopback_keys, loopback_yaml, simulator
from goatd.ros import RosError
from goatd.ros.names import Graph, Qos, namespace_for
from goatd.ros.rmw import attachment, parse_attachment
from goatd.ros.types import types
from goatd.zenoh_session import ZenohSettings, free_loopback_port, key, open_session

ROBOT = "goat-01"
NS = "goat_01"
START_TIMEOUT_S = 60.0
REACT_TIMEOUT_S = 20.0
e2e = pytest.mark.timeout(180)
STORE = get_typestore(Stores.ROS2_HUMBLE)
"""The test's own typestore: the decoder, not the bridge's Types."""


# --- names and bytes, against values published elsewhere -----------------------------------------------------


def test_robot_ids_become_legal_ros_namespaces() -> None:
    assert namespace_for("goat-01") == "/goat_01"
    assert namespace_for("Goat--A_b") == "/Goat_A_b"
    assert namespace_for("01") == "/r_01"
    with pytest.raises(RosError):
        namespace_for("---")


def test_type_hashes_are_the_published_rihs01_values_on_jazzy_and_absent_on_humble() -> None:
    jazzy = types("jazzy")
    # The hashes rmw_zenoh_cpp on Jazzy puts in its keys (ros2 topic info --verbose prints the first).
    assert jazzy.type_hash("std_msgs/msg/String") == (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert jazzy.type_hash("std_msgs/msg/Header") == (
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
    )
    assert types("humble").type_hash("nav_msgs/msg/Odometry") == "TypeHashNotSupported"


def test_keys_and_tokens_are_spelled_as_rmw_zenoh_spells_them() -> None:
    # A publisher token captured from rmw_zenoh_cpp 0.2.13 (Jazzy, domain 87, /talker publishing /chatter, depth 7).
    captured = (
        "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
    )
    graph = Graph(87, "78cf7f7f723020cd89f943acf3eb2710", "/", "talker")
    hash_ = types("jazzy").type_hash("std_msgs/msg/String")
    # The root namespace is "/" in rmw_zenoh; goatd's nodes always have one, so "/" here stands for ''.
    graph = Graph(87, "78cf7f7f723020cd89f943acf3eb2710", "", "talker")
    assert (
        graph.entity_token("MP", 11, "/chatter", typename="std_msgs/msg/String", type_hash=hash_, qos=Qos(depth=7))
        == captured
    )
    assert (
        graph.data_key("/chatter", "std_msgs/msg/String", hash_) == f"87/chatter/std_msgs::msg::dds_::String_/{hash_}"
    )
    ours = Graph(0, "ab", "/goat_01", "goatd_bridge")
    assert ours.node_token() == "@ros2_lv/0/ab/0/0/NN/%/%goat_01/goatd_bridge"
    assert ours.data_key("odom", "nav_msgs/msg/Odometry", "TypeHashNotSupported") == (
        "0/goat_01/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported"
    )


def test_the_attachment_is_two_little_endian_int64_and_a_16_byte_gid_sequence() -> None:
    gid = bytes(range(16))
    data = attachment(5, 1_700_000_000_123_456_789, gid)
    assert data == struct.pack("<qq", 5, 1_700_000_000_123_456_789) + b"\x10" + gid
    assert parse_attachment(data) == (5, 1_700_000_000_123_456_789, gid)


# --- the bridge on the simulated robot -------------------------------------------------------------------------


class Bridged:
    def __init__(self, run: Daemon, bridge: Child, ros: zenoh.Session, foxglove_port: int, config: Path) -> None:
        self.run, self.bridge, self.ros, self.foxglove_port, self.config = run, bridge, ros, foxglove_port, config


@pytest.fixture(scope="module")
def bridged(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bridged]:
    tmp = tmp_path_factory.mktemp("bridge")
    keys = loopback_keys(tmp)
    ros_port, foxglove_port = free_loopback_port(), free_loopback_port()
    with (
        simulator(tmp, ROBOT) as sim,
        daemon(
            tmp,
            sim,
            topics=("state", "sensors", "diag"),
            keep=2000,
            tls=keys["robot"],
            operator_tls=keys["operator"],
            operators=["operator"],
        ) as run,
    ):
        config = tmp / "bridge.yaml"
        config.write_text(
            loopback_yaml(ROBOT, tls=keys["operator"], tls_connect=(run.port,))
            + f"bridge: {{ros_connect: [], ros_listen: ['tcp/127.0.0.1:{ros_port}'], foxglove_port: {foxglove_port}}}\n"
        )
        run.wait_ready()
        with Child("bridge", "--config", str(config)) as bridge:
            bridge.wait_stderr(lambda line: "Foxglove" in line, START_TIMEOUT_S)
            ros = open_session(
                ZenohSettings(
                    connect=(f"tcp/127.0.0.1:{ros_port}",), listen=("tcp/127.0.0.1:0",), multicast_scouting=False
                )
            )
            try:
                yield Bridged(run, bridge, ros, foxglove_port, config)
            finally:
                ros.close()  # type: ignore[no-untyped-call]


def _collect(session: zenoh.Session, key_expr: str, seconds: float) -> list[zenoh.Sample]:
    got: list[zenoh.Sample] = []
    sub = session.declare_subscriber(key_expr, got.append)
    time.sleep(seconds)
    sub.undeclare()  # type: ignore[no-untyped-call]
    return got


def _odom_key() -> str:
    return f"0/{NS}/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported"


@e2e
def test_ros_2_sees_the_node_and_its_topics_by_their_liveliness_tokens(bridged: Bridged) -> None:
    def tokens() -> list[str]:
        return [str(r.ok.key_expr) for r in bridged.ros.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok]

    wait_until(lambda: len(tokens()) >= 8, REACT_TIMEOUT_S, "the bridge's eight tokens")
    found = tokens()
    node = [t for t in found if "/NN/" in t]
    assert len(node) == 1 and node[0].endswith(f"/0/0/NN/%/%{NS}/goatd_bridge")
    zid = node[0].split("/")[2]
    published = {t.split("/")[9]: t for t in found if "/MP/" in t}
    assert set(published) == {
        f"%{NS}%odom",
        f"%{NS}%frame_points",
        f"%{NS}%imu",
        f"%{NS}%joint_states",
        "%diagnostics",
        f"%{NS}%mocap_markers",
    }
    assert published[f"%{NS}%odom"] == (
        f"@ros2_lv/0/{zid}/0/1/MP/%/%{NS}/goatd_bridge/%{NS}%odom/nav_msgs::msg::dds_::Odometry_/"
        "TypeHashNotSupported/2::,5:,:,:,,"
    )
    (heard,) = [t for t in found if "/MS/" in t]
    assert f"/%{NS}%cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported/" in heard


@e2e
def test_every_topic_decodes_with_rosbags_and_carries_goatd_values_of_the_same_tick(bridged: Bridged) -> None:
    run = bridged.run
    first_state, first_sensors = run.messages.count("state"), run.messages.count("sensors")
    samples = _collect(bridged.ros, "0/**", 3.5)  # /diagnostics comes at 1 Hz
    states = {round(s["t"] * 1e9): s for s in run.messages.since("state", first_state)[0]}
    by_key: dict[str, list[zenoh.Sample]] = {}
    for s in samples:
        by_key.setdefault(str(s.key_expr), []).append(s)
    prefix = f"0/{NS}/"
    expected = {
        f"{prefix}{topic}/{dds}/TypeHashNotSupported" if topic else f"0/diagnostics/{dds}/TypeHashNotSupported": name
        for topic, dds, name in (
            ("odom", "nav_msgs::msg::dds_::Odometry_", "nav_msgs/msg/Odometry"),
            ("frame_points", "visualization_msgs::msg::dds_::MarkerArray_", "visualization_msgs/msg/MarkerArray"),
            ("imu", "sensor_msgs::msg::dds_::Imu_", "sensor_msgs/msg/Imu"),
            ("joint_states", "sensor_msgs::msg::dds_::JointState_", "sensor_msgs/msg/JointState"),
            ("mocap_markers", "visualization_msgs::msg::dds_::MarkerArray_", "visualization_msgs/msg/MarkerArray"),
            ("", "diagnostic_msgs::msg::dds_::DiagnosticArray_", "diagnostic_msgs/msg/DiagnosticArray"),
        )
    }
    assert set(by_key) == set(expected), sorted(by_key)
    decoded = {k: [STORE.deserialize_cdr(s.payload.to_bytes(), expected[k]) for s in v] for k, v in by_key.items()}
    # The attachment: a sequence counting up by one per publisher, the source time, one GID per publisher.
    for k, v in by_key.items():
        parsed = [parse_attachment(s.attachment.to_bytes()) for s in v if s.attachment is not None]
        assert len(parsed) == len(v), k
        seqs = [p[0] for p in parsed]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), k
        assert len({p[2] for p in parsed}) == 1 and len(parsed[0][2]) == 16
    # Odometry: the estimated twist of the state with the same stamp, in base_link.
    matched = 0
    for msg, sample in zip(decoded[_odom_key()], by_key[_odom_key()], strict=True):
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        state = _same_tick(states, t_ns)
        if state is None or state["lin_vel"] is None:
            continue
        matched += 1
        assert msg.header.frame_id == f"{NS}/odom" and msg.child_frame_id == f"{NS}/base_link"
        assert msg.twist.twist.linear.x == pytest.approx(state["lin_vel"][0], abs=1e-12)
        assert msg.twist.twist.angular.z == pytest.approx(state["ang_vel"][2], abs=1e-12)
        assert parse_attachment(sample.attachment.to_bytes())[1] == pytest.approx(t_ns, abs=1000)
    assert matched >= 10
    # Frame points: the 12 points of a state, then the closed outline, then W.
    markers = decoded[f"{prefix}frame_points/visualization_msgs::msg::dds_::MarkerArray_/TypeHashNotSupported"][-1]
    t_ns = markers.markers[0].header.stamp.sec * 1_000_000_000 + markers.markers[0].header.stamp.nanosec
    state = _same_tick(states, t_ns)
    assert state is not None
    points = [c for p in markers.markers[0].points for c in (p.x, p.y, p.z)]
    assert len(points) == 36 and points == pytest.approx([c for p in state["frame_points"] for c in p], abs=1e-12)
    assert len(markers.markers[1].points) == 13 and markers.markers[2].text == f"W {state['width']:.3f} m"
    # IMU and joints against the sensors of the same tick.
    sensors = {round(s["t"] * 1e9): s for s in run.messages.since("sensors", first_sensors)[0]}
    imu = decoded[f"{prefix}imu/sensor_msgs::msg::dds_::Imu_/TypeHashNotSupported"][-1]
    joints = decoded[f"{prefix}joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"][-1]
    for msg in (imu, joints):
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        raw = _same_tick(sensors, t_ns)
        if raw is None:
            pytest.skip("the sensors of that tick were not kept")  # the rig keeps a bounded history
        if msg is imu:
            w, x, y, z = raw["imu"]["quaternion_wxyz"]
            assert [imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w] == pytest.approx(
                [x, y, z, w]
            )
            assert imu.angular_velocity.z == pytest.approx(raw["imu"]["rate_of_turn_rad_s"][2])
        else:
            assert list(joints.name) == [
                "wheel_front_left",
                "wheel_rear_left",
                "wheel_rear_right",
                "wheel_front_right",
                "winch_left",
                "winch_right",
            ]
            radius = 0.18  # config/goatd.yaml's motors.wheels.radius_m, the default the bridge's config inherits
            assert list(joints.velocity[:4]) == pytest.approx([v / radius for v in raw["wheels"]["velocity_m_s"]])
            assert list(joints.effort[:4]) == pytest.approx(raw["wheels"]["current_a"])
            assert list(joints.position[4:]) == pytest.approx(raw["winches"]["tendon_length_m"])
            assert all(math.isnan(p) for p in joints.position[:4])
    diag = decoded["0/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/TypeHashNotSupported"][-1]
    names = [s.name for s in diag.status]
    assert names == [
        "goatd: loop",
        "goatd: motor bus",
        "goatd: imu",
        "goatd: commands",
        "goatd: faults",
        "goatd: bridge",
    ]
    assert all(s.hardware_id == ROBOT for s in diag.status)


def _same_tick(by_ns: dict[int, dict[str, Any]], t_ns: int) -> dict[str, Any] | None:
    """The message stamped ``t_ns``: a Unix time in float seconds carries ~0.2 us, so within 1 us."""
    return next((m for n, m in by_ns.items() if abs(n - t_ns) < 1000), None)


def _twist(lin: float, yaw: float) -> bytes:
    vector = STORE.types["geometry_msgs/msg/Vector3"]
    twist = STORE.types["geometry_msgs/msg/Twist"](
        linear=vector(x=lin, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=yaw)
    )
    return bytes(STORE.serialize_cdr(twist, "geometry_msgs/msg/Twist"))


def _goals(run: Daemon) -> dict[int, int]:
    replies = list(run.session.get(key(run.robot, "sim/motors"), timeout=5.0))
    assert replies and replies[0].ok is not None
    return {int(k): int(v["goal_velocity"]) for k, v in json.loads(replies[0].ok.payload.to_string()).items()}


@e2e
def test_a_twist_on_cmd_vel_drives_the_wheels_as_eq_4_mixes_it_and_malformed_cdr_is_counted(bridged: Bridged) -> None:
    run, lin, yaw = bridged.run, 0.15, 0.4
    # A Humble publisher's key, as `ros2 topic pub` under rmw_zenoh would use.
    publisher = bridged.ros.declare_publisher(f"0/{NS}/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported")
    try:
        deadline = time.monotonic() + REACT_TIMEOUT_S
        while time.monotonic() < deadline:
            publisher.put(_twist(lin, yaw))
            latest = run.messages.latest("state")
            if latest is not None and latest["cmd"] == {"lin": lin, "yaw": yaw}:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the daemon never took the Twist as its command")
        first = run.messages.count("state")
        settle = time.monotonic() + 3.0
        while time.monotonic() < settle:
            publisher.put(_twist(lin, yaw))
            time.sleep(0.05)
        states = run.messages.since("state", first)[0]
        mixed = [s for s in states if s["wheels"]["limited"] is None and not s["faults"] and s["cmd"]["yaw"] == yaw]
        # At the emulated motors: the left wheels' sign is -1 (config), so driving forward while turning left shows
        # as every goal forward and the right side's above the left's. A tick lost to a loaded machine holds the
        # wheels at zero, so ask a few times.
        deadline = time.monotonic() + REACT_TIMEOUT_S
        while True:
            publisher.put(_twist(lin, yaw))
            goals = _goals(run)
            left, right = (-goals[11], -goals[12]), (goals[13], goals[14])
            if min(left) > 0 and min(right) > max(left):
                break
            assert time.monotonic() < deadline, goals
            time.sleep(0.05)
        for _ in range(5):
            publisher.put(b"\x00\x01\x00\x00\x01\x02")  # CDR cut short
        publisher.put(b"not cdr at all")
        publisher.put(_twist(float("nan"), 0.0))
    finally:
        publisher.undeclare()  # type: ignore[no-untyped-call]
    assert len(mixed) >= 5, [(s["wheels"]["limited"], s["faults"]) for s in states]
    for s in mixed:
        u_lin, u_yaw = lin + s["pid"]["lin"], yaw + s["pid"]["yaw"]
        assert s["wheels"]["left"] == pytest.approx(u_lin - 0.5 * s["width"] * u_yaw, abs=1e-12)
        assert s["wheels"]["right"] == pytest.approx(u_lin + 0.5 * s["width"] * u_yaw, abs=1e-12)

    # The malformed ones: counted in the bridge's diagnostics, and the bridge still publishes.
    def rejected() -> int:
        got = _collect(bridged.ros, "0/diagnostics/**", 1.5)
        for sample in reversed(got):
            array = STORE.deserialize_cdr(sample.payload.to_bytes(), "diagnostic_msgs/msg/DiagnosticArray")
            status = {s.name: {kv.key: kv.value for kv in s.values} for s in array.status}
            return int(status["goatd: bridge"]["cmd_vel_rejected"])
        return -1

    wait_until(lambda: rejected() >= 7, REACT_TIMEOUT_S, "seven malformed cmd_vel counted")
    assert bridged.bridge.process.poll() is None
    assert _collect(bridged.ros, _odom_key(), 1.0)


@e2e
def test_foxglove_clients_get_the_same_channels_as_ros2msg_and_cdr(bridged: Bridged) -> None:
    import websockets

    wanted = {f"/{NS}/{t}" for t in ("odom", "imu", "joint_states", "frame_points", "mocap_markers")}
    wanted |= {f"/{NS}/goatd/{t}" for t in ("state", "sensors", "diag", "mocap")} | {"/diagnostics"}

    async def talk() -> tuple[list[dict[str, Any]], bytes]:
        uri = f"ws://127.0.0.1:{bridged.foxglove_port}"
        async with websockets.connect(uri, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:  # type: ignore[list-item]
            channels: list[dict[str, Any]] = []
            deadline = time.monotonic() + REACT_TIMEOUT_S
            while time.monotonic() < deadline and len({c["topic"] for c in channels} & wanted) < len(wanted):
                message = await asyncio.wait_for(ws.recv(), timeout=5.0)
                if isinstance(message, str) and json.loads(message).get("op") == "advertise":
                    channels += json.loads(message)["channels"]
            odom = next(c for c in channels if c["topic"] == f"/{NS}/odom")
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": odom["id"]}]}))
            while True:
                message = await asyncio.wait_for(ws.recv(), timeout=5.0)
                if isinstance(message, bytes) and message[0] == 0x01:
                    return channels, message

    channels, frame = asyncio.run(asyncio.wait_for(talk(), timeout=60.0))
    by_topic = {c["topic"]: c for c in channels}
    for topic, typename in (
        (f"/{NS}/odom", "nav_msgs/msg/Odometry"),
        (f"/{NS}/imu", "sensor_msgs/msg/Imu"),
        (f"/{NS}/joint_states", "sensor_msgs/msg/JointState"),
        (f"/{NS}/frame_points", "visualization_msgs/msg/MarkerArray"),
    ):
        assert by_topic[topic]["encoding"] == "cdr" and by_topic[topic]["schemaEncoding"] == "ros2msg"
        assert by_topic[topic]["schemaName"] == typename
    assert by_topic[f"/{NS}/goatd/state"]["encoding"] == "json"
    # The message frame: opcode 1, subscription id (u32), receive time (u64 ns), then the CDR.
    opcode, subscription, _ = struct.unpack_from("<BIQ", frame)
    assert (opcode, subscription) == (1, 7)
    odom = STORE.deserialize_cdr(frame[13:], "nav_msgs/msg/Odometry")
    assert odom.child_frame_id == f"{NS}/base_link"


@e2e
def test_an_mcap_recording_decodes_completely_with_the_mcap_reader(bridged: Bridged, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with Child("record", "--config", str(bridged.config), "--out", str(out), "--seconds", "4") as rec:
        code, stdout, stderr = rec.wait(START_TIMEOUT_S)
    assert code == 0, stderr
    summary = json.loads(stdout[-1])
    assert summary["records"]["state"] > 20 and summary["dropped"] == {} and summary["ros_errors"] == 0
    counts: dict[str, int] = {}
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        # Every message, every channel decoded by mcap-ros2-support (one serialisation, as rosbag2 requires):
        # goatd's own topics are std_msgs/String holding their JSON, the rest the bridge's ROS messages.
        for schema, channel, _, ros_msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert channel.message_encoding == "cdr" and schema is not None and schema.encoding == "ros2msg"
            if channel.topic.startswith(f"/{NS}/goatd/"):
                assert schema.name == "std_msgs/msg/String" and isinstance(json.loads(ros_msg.data), dict)
            elif channel.topic == f"/{NS}/odom":
                assert ros_msg.child_frame_id == f"{NS}/base_link"
            elif channel.topic == "/diagnostics":
                assert ros_msg.status[0].name == "goatd: loop"
        statistics = reader.get_summary().statistics
    assert counts[f"/{NS}/goatd/state"] == summary["records"]["state"]
    assert counts[f"/{NS}/odom"] == counts[f"/{NS}/frame_points"] == summary["records"]["state"]
    assert counts[f"/{NS}/imu"] == counts[f"/{NS}/joint_states"] == summary["records"]["sensors"]
    assert sum(counts.values()) == statistics.message_count
    assert sum(summary["records"].values()) + summary["ros_messages"] == statistics.message_count
    # And the training pipeline's reader takes the same file.
    from goatd.base.formats.robot_log import read_robot_log

    log = read_robot_log(out)
    assert not log.truncated and len(log.records("state")) == summary["records"]["state"]


LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "goat.json"


def _resolve(value: Any, path: str) -> Any:
    """``a.b[2].c`` in a dict (goatd's JSON) or a message object (rosbags')."""
    for part in path.split("."):
        name, _, index = part.partition("[")
        value = value[name] if isinstance(value, dict) else getattr(value, name)
        if index:
            value = value[int(index.rstrip("]"))]
    return value


@e2e
def test_the_committed_foxglove_layout_names_only_what_the_bridge_serves(bridged: Bridged) -> None:
    layout = json.loads(LAYOUT.read_text())
    run = bridged.run
    # A healthy tick's: a faulted one may hold nulls where the layout's fields are.
    state = next(s for s in reversed(run.messages.all("state")) if not s["faults"] and s["lin_vel"] is not None)
    sensors = next(s for s in reversed(run.messages.all("sensors")) if not s["faults"])
    ros_samples = {
        f"/{NS}/odom": ("nav_msgs::msg::dds_::Odometry_", "nav_msgs/msg/Odometry"),
        f"/{NS}/imu": ("sensor_msgs::msg::dds_::Imu_", "sensor_msgs/msg/Imu"),
    }
    decoded = {}
    for topic, (dds, typename) in ros_samples.items():
        got = _collect(bridged.ros, f"0{topic}/{dds}/*", 1.0)
        assert got, topic
        decoded[topic] = STORE.deserialize_cdr(got[-1].payload.to_bytes(), typename)
    json_samples = {f"/{NS}/goatd/state": state, f"/{NS}/goatd/sensors": sensors}
    checked = 0
    for panel, config in layout["configById"].items():
        paths = [p["value"] for p in config.get("paths", [])] + ([config["topicPath"]] if "topicPath" in config else [])
        for path in paths:
            topic = next((t for t in [*json_samples, *decoded] if path.startswith(f"{t}.")), None)
            assert topic is not None, (panel, path)
            sample = json_samples.get(topic) or decoded[topic]
            _resolve(sample, path[len(topic) + 1 :])
            checked += 1
        for topic in config.get("topics", {}):
            assert topic in (f"/{NS}/frame_points", f"/{NS}/mocap_markers"), (panel, topic)
        if "topicToRender" in config:
            assert config["topicToRender"] == "/diagnostics"
    assert checked >= 10


def test_a_taken_foxglove_port_is_a_clear_error_not_a_traceback(tmp_path: Path) -> None:
    import socket

    from helpers import goatd

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        config = tmp_path / "bridge.yaml"
        config.write_text(
            loopback_yaml(ROBOT)
            + f"bridge: {{ros_connect: [], ros_listen: ['tcp/127.0.0.1:0'], foxglove_port: {port}}}\n"
        )
        result = goatd("bridge", "--config", str(config), "--seconds", "1")
    assert result.returncode == 1, result.stderr
    assert f"cannot serve Foxglove on 127.0.0.1:{port}" in result.stderr and "Traceback" not in result.stderr


@e2e
@pytest.mark.skipif(shutil.which("ros2") is None, reason="no ROS 2 here (README: the manual check)")
def test_ros2_topic_echo_under_rmw_zenoh_prints_the_odometry(bridged: Bridged) -> None:
    """Only where a ROS 2 with rmw_zenoh_cpp is installed (never on the CI machine): ros2 itself, as a peer of
    the bridge's ROS session, without a router (ZENOH_ROUTER_CHECK_ATTEMPTS < 0 skips rmw_zenoh's wait for one)."""
    ros_port = int(bridged.config.read_text().split("ros_listen: ['tcp/127.0.0.1:")[1].split("'")[0])
    env = {
        **os.environ,
        "RMW_IMPLEMENTATION": "rmw_zenoh_cpp",
        "ZENOH_ROUTER_CHECK_ATTEMPTS": "-1",
        "ZENOH_CONFIG_OVERRIDE": f'connect/endpoints=["tcp/127.0.0.1:{ros_port}"];scouting/multicast/enabled=false',
    }
    echo = subprocess.run(
        ["ros2", "topic", "echo", "--once", f"/{NS}/odom"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )
    assert echo.returncode == 0, echo.stderr
    assert f"child_frame_id: {NS}/base_link" in echo.stdout


def test_on_jazzy_the_keys_carry_rihs01_hashes_and_bad_samples_cost_only_themselves() -> None:
    """The bridge in this process on two loopback sessions, fed by hand: ``bridge.distro: jazzy`` puts each type's
    RIHS01 hash in its keys; a sample that is not JSON is dropped and counted; a state without an estimate (nulls
    everywhere, as on a faulted tick) still becomes an Odometry of NaNs and a deletion of the frame points."""
    from goatd.bridge.app import Bridge
    from goatd.daemon import config as daemon_config

    goatd_port, ros_port = free_loopback_port(), free_loopback_port()
    cfg = daemon_config.loads(
        loopback_yaml("j1", listen=goatd_port)
        + f"bridge: {{distro: jazzy, ros_connect: [], ros_listen: ['tcp/127.0.0.1:{ros_port}'], foxglove_port: null}}\n"
    )
    goatd_side = open_session(cfg.zenoh)
    ros_side = open_session(cfg.bridge.ros_session())
    peer_settings = ZenohSettings(
        connect=(f"tcp/127.0.0.1:{goatd_port}", f"tcp/127.0.0.1:{ros_port}"),
        listen=("tcp/127.0.0.1:0",),
        multicast_scouting=False,
    )
    peer = open_session(peer_settings)
    bridge = Bridge(cfg, goatd_side, ros_side)
    got: list[zenoh.Sample] = []
    try:
        bridge.start()
        sub = peer.declare_subscriber("0/**", got.append)
        state = peer.declare_publisher(key("j1", "state"))
        deadline = time.monotonic() + REACT_TIMEOUT_S
        while time.monotonic() < deadline and not got:
            state.put(b"{not json")
            state.put(json.dumps({"t": time.time(), "lin_vel": None, "ang_vel": None, "frame_points": None,
                                  "width": None, "faults": ["estimator.inputs"]}))  # fmt: skip
            time.sleep(0.1)
        time.sleep(0.3)
        sub.undeclare()  # type: ignore[no-untyped-call]
    finally:
        bridge.stop()
        for session in (peer, ros_side, goatd_side):
            session.close()  # type: ignore[no-untyped-call]
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    keys = {str(s.key_expr) for s in got}
    odom_hash = jazzy.hash_rihs01("nav_msgs/msg/Odometry")
    assert f"0/j1/odom/nav_msgs::msg::dds_::Odometry_/{odom_hash}" in keys, keys
    assert odom_hash.startswith("RIHS01_") and len(odom_hash) == 7 + 64
    odom = next(s for s in got if "/odom/" in str(s.key_expr))
    decoded = jazzy.deserialize_cdr(odom.payload.to_bytes(), "nav_msgs/msg/Odometry")
    assert math.isnan(decoded.twist.twist.linear.x)
    markers = next(s for s in got if "/frame_points/" in str(s.key_expr))
    array = jazzy.deserialize_cdr(markers.payload.to_bytes(), "visualization_msgs/msg/MarkerArray")
    assert [m.action for m in array.markers] == [2, 2, 0]  # points and outline deleted, the W text kept
    assert bridge.dropped["state"] >= 1 and bridge.received["state"] >= 1
