"""goatd's telemetry (``state``, ``sensors``, ``diag``, JSON) as ROS 2 messages, and ROS's ``cmd_vel`` as goatd's.

Frames (REP 103/105 names under the robot's namespace, ``goat_01/...``):
* ``base_link``: the compliance-centric frame the estimator works in (x forward, z up, origin at the frame's
  centre); the odometry's child frame, the frame points' frame;
* ``odom``: the odometry's parent. goatd estimates velocities, not a pose: the pose is left at the origin and its
  covariance at :data:`UNKNOWN_VARIANCE` so that a fusion node (robot_localization) takes the twist only;
* ``imu``: the payload IMU's sensor frame.

Joint states: the four wheels (``wheel_front_left`` ... in goatd's WHEELS order) and the two winches. A wheel's
velocity is its rim speed over ``wheel_radius_m`` (rad/s), its effort the motor current (A, not N·m: the XM430
reports current) and its position NaN (goatd does not read it). A winch's position is its tendon length (m).

A value goatd sent as ``null`` (not finite) becomes NaN, as ROS does for unknown numbers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, Final

import numpy as np

from goatd.base.layout import WHEELS, WINCHES
from goatd.ros.types import DIAGNOSTIC_ARRAY, IMU, JOINT_STATE, MARKER_ARRAY, ODOMETRY, Types

UNKNOWN_VARIANCE: Final = 1.0e6
"""Variance of what goatd does not estimate (the odometry's pose): large, as REP 145 asks for unknowns."""
TWIST_STD: Final = {"linear": 0.02, "angular": 0.03}
"""1-sigma of the estimated twist (m/s, rad/s): the live evaluation's targets for u_x and yaw (make live-eval),
the figures the estimator is held to inside the loop, used on every axis."""
JOINTS: Final = (*(f"wheel_{w}" for w in WHEELS), *(f"winch_{w}" for w in WINCHES))
NAN: Final = float("nan")


def frame(namespace: str, name: str) -> str:
    """A frame id under the robot's namespace, without the leading slash (tf2 refuses one): ``goat_01/odom``."""
    return f"{namespace.strip('/')}/{name}"


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else NAN


def _section(data: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    value = data.get(name)
    return value if isinstance(value, Mapping) else {}


def _vec(values: Any, n: int) -> list[float]:
    if not isinstance(values, Sequence) or len(values) != n:
        return [NAN] * n
    return [_num(v) for v in values]


def stamp(types: Types, t_s: Any) -> Any:
    t = _num(t_s)
    if not math.isfinite(t) or t < 0.0:
        t = 0.0
    sec = math.floor(t)
    nanosec = min(round((t - sec) * 1e9), 999_999_999)
    return types.msg("builtin_interfaces/msg/Time", sec=int(sec), nanosec=int(nanosec))


def _header(types: Types, t_s: Any, frame_id: str) -> Any:
    return types.msg("std_msgs/msg/Header", stamp=stamp(types, t_s), frame_id=frame_id)


def _vector3(types: Types, xyz: Sequence[float]) -> Any:
    return types.msg("geometry_msgs/msg/Vector3", x=xyz[0], y=xyz[1], z=xyz[2])


def _point(types: Types, xyz: Sequence[float]) -> Any:
    return types.msg("geometry_msgs/msg/Point", x=xyz[0], y=xyz[1], z=xyz[2])


def _quaternion(types: Types, xyzw: Sequence[float]) -> Any:
    return types.msg("geometry_msgs/msg/Quaternion", x=xyzw[0], y=xyzw[1], z=xyzw[2], w=xyzw[3])


def _covariance(diagonal: Sequence[float]) -> np.ndarray[Any, np.dtype[np.float64]]:
    n = len(diagonal)
    return np.diag(np.asarray(diagonal, dtype=np.float64)).reshape(n * n)


def odometry(types: Types, state: Mapping[str, Any], namespace: str) -> Any:
    """``nav_msgs/Odometry`` from a ``state``: the estimated twist in ``base_link``; no pose (see the module)."""
    linear = _vec(state.get("lin_vel"), 3)
    angular = _vec(state.get("ang_vel"), 3)
    pose = types.msg(
        "geometry_msgs/msg/PoseWithCovariance",
        pose=types.msg(
            "geometry_msgs/msg/Pose",
            position=_point(types, (0.0, 0.0, 0.0)),
            orientation=_quaternion(types, (0, 0, 0, 1.0)),
        ),
        covariance=_covariance([UNKNOWN_VARIANCE] * 6),
    )
    twist = types.msg(
        "geometry_msgs/msg/TwistWithCovariance",
        twist=types.msg("geometry_msgs/msg/Twist", linear=_vector3(types, linear), angular=_vector3(types, angular)),
        covariance=_covariance([TWIST_STD["linear"] ** 2] * 3 + [TWIST_STD["angular"] ** 2] * 3),
    )
    return types.msg(
        ODOMETRY,
        header=_header(types, state.get("t"), frame(namespace, "odom")),
        child_frame_id=frame(namespace, "base_link"),
        pose=pose,
        twist=twist,
    )


def imu(types: Types, sensors: Mapping[str, Any], namespace: str) -> Any:
    """``sensor_msgs/Imu`` from a ``sensors``: the MTi's orientation (wxyz in goatd, xyzw in ROS), rate of turn
    and specific force. Covariances are unknown (zeros, as the message's comment allows); with no sample yet
    the orientation covariance's first element is -1 (no orientation)."""
    data = _section(sensors, "imu")
    w, x, y, z = _vec(data.get("quaternion_wxyz"), 4)
    orientation_cov = np.zeros(9)
    if not all(math.isfinite(v) for v in (w, x, y, z)):
        orientation_cov[0] = -1.0
    return types.msg(
        IMU,
        header=_header(types, sensors.get("t"), frame(namespace, "imu")),
        orientation=_quaternion(types, (x, y, z, w)),
        orientation_covariance=orientation_cov,
        angular_velocity=_vector3(types, _vec(data.get("rate_of_turn_rad_s"), 3)),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=_vector3(types, _vec(data.get("acceleration_m_s2"), 3)),
        linear_acceleration_covariance=np.zeros(9),
    )


def joint_state(types: Types, sensors: Mapping[str, Any], wheel_radius_m: float) -> Any:
    """``sensor_msgs/JointState`` from a ``sensors``: the four wheels, then the two winches (see the module)."""
    wheels, winches = _section(sensors, "wheels"), _section(sensors, "winches")
    rim = _vec(wheels.get("velocity_m_s"), len(WHEELS))
    current = _vec(wheels.get("current_a"), len(WHEELS))
    tendon = _vec(winches.get("tendon_length_m"), len(WINCHES))
    return types.msg(
        JOINT_STATE,
        header=_header(types, sensors.get("t"), ""),
        name=list(JOINTS),
        position=np.array([NAN] * len(WHEELS) + tendon),
        velocity=np.array([v / wheel_radius_m for v in rim] + [NAN] * len(WINCHES)),
        effort=np.array(current + [NAN] * len(WINCHES)),
    )


def _color(types: Types, r: float, g: float, b: float, a: float = 1.0) -> Any:
    return types.msg("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)


def _marker(
    types: Types,
    header: Any,
    marker_id: int,
    kind: int,
    *,
    scale: float,
    color: Any,
    pts: list[Any],
    add: bool,
    text: str = "",
    z: float = 0.0,
) -> Any:
    """One ``visualization_msgs/Marker`` in namespace ``goatd`` with every field set (rosbags wants them all);
    ``add`` false deletes it instead, so a viewer never keeps a stale shape."""
    marker = types.cls("visualization_msgs/msg/Marker")
    no_bytes = np.zeros(0, dtype=np.uint8)
    return types.msg(
        "visualization_msgs/msg/Marker",
        header=header,
        ns="goatd",
        id=marker_id,
        type=kind,
        action=marker.ADD if add else marker.DELETE,
        pose=types.msg(
            "geometry_msgs/msg/Pose",
            position=_point(types, (0.0, 0.0, z)),
            orientation=_quaternion(types, (0.0, 0.0, 0.0, 1.0)),
        ),
        scale=_vector3(types, (scale, scale, scale)),
        color=color,
        lifetime=types.msg("builtin_interfaces/msg/Duration", sec=0, nanosec=0),
        frame_locked=True,
        points=pts,
        colors=[],
        texture_resource="",
        texture=types.msg(
            "sensor_msgs/msg/CompressedImage",
            header=types.msg("std_msgs/msg/Header", stamp=stamp(types, 0.0), frame_id=""),
            format="",
            data=no_bytes,
        ),
        uv_coordinates=[],
        text=text,
        mesh_resource="",
        mesh_file=types.msg("visualization_msgs/msg/MeshFile", filename="", data=no_bytes),
        mesh_use_embedded_materials=False,
    )


def frame_points(types: Types, state: Mapping[str, Any], namespace: str) -> Any:
    """``visualization_msgs/MarkerArray`` from a ``state``: the 12 estimated frame points (a sphere list, id 0),
    the outline through them (a closed line strip, id 1) and the width W as text (id 2), in ``base_link``. A
    tick without an estimate deletes the points and the outline."""
    header = _header(types, state.get("t"), frame(namespace, "base_link"))
    marker = types.cls("visualization_msgs/msg/Marker")
    raw = state.get("frame_points")
    points = [_vec(p, 3) for p in raw] if isinstance(raw, Sequence) else []
    known = bool(points) and all(math.isfinite(v) for p in points for v in p)
    pts = [_point(types, p) for p in points] if known else []
    width = _num(state.get("width"))
    text = f"W {width:.3f} m" if math.isfinite(width) else "W unknown"
    orange, grey, white = _color(types, 1.0, 0.55, 0.0), _color(types, 0.9, 0.9, 0.9), _color(types, 1.0, 1.0, 1.0)
    return types.msg(
        MARKER_ARRAY,
        markers=[
            _marker(types, header, 0, marker.SPHERE_LIST, scale=0.04, color=orange, pts=pts, add=known),
            _marker(types, header, 1, marker.LINE_STRIP, scale=0.01, color=grey, pts=[*pts, *pts[:1]], add=known),
            _marker(
                types, header, 2, marker.TEXT_VIEW_FACING, scale=0.08, color=white, pts=[], add=True, text=text, z=0.6
            ),
        ],
    )


def mocap_markers(types: Types, mocap: Mapping[str, Any], namespace: str) -> Any:
    """``visualization_msgs/MarkerArray`` from the simulator's (or a motion-capture bridge's) ``mocap``
    (``goatd.mocap/1``): the markers as a sphere list (id 0) in ``mocap``, the capture volume's frame. It is the
    truth beside the estimate, not on top of it: the frame points are in ``base_link``."""
    header = _header(types, mocap.get("t"), frame(namespace, "mocap"))
    marker = types.cls("visualization_msgs/msg/Marker")
    raw = mocap.get("positions_m")
    points = [_vec(p, 3) for p in raw] if isinstance(raw, Sequence) else []
    known = [_point(types, p) for p in points if all(math.isfinite(v) for v in p)]
    blue = _color(types, 0.2, 0.8, 1.0)
    return types.msg(
        MARKER_ARRAY,
        markers=[_marker(types, header, 0, marker.SPHERE_LIST, scale=0.03, color=blue, pts=known, add=bool(known))],
    )


def _kv(types: Types, key: str, value: Any) -> Any:
    """``null`` (unknown) as an empty value, a section as compact JSON, a number as Python writes it."""
    text = (
        ""
        if value is None
        else json.dumps(value, separators=(",", ":"), sort_keys=True)
        if isinstance(value, Mapping | list)
        else str(value)
    )
    return types.msg("diagnostic_msgs/msg/KeyValue", key=key, value=text)


def diagnostic_status(
    types: Types, level: int, name: str, message: str, *, hardware_id: str, values: Mapping[str, Any]
) -> Any:
    return types.msg(
        "diagnostic_msgs/msg/DiagnosticStatus",
        level=level,
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[_kv(types, k, v) for k, v in values.items()],
    )


def diagnostics(types: Types, diag: Mapping[str, Any], faults: Sequence[str], robot_id: str) -> Any:
    """``diagnostic_msgs/DiagnosticArray`` from a ``diag`` and the latest ``state``'s faults: one status each for
    the loop, the motor bus, the IMU, the commands and the faults, named ``goatd: <part>`` (the aggregator's
    convention), ``hardware_id`` the robot id. A level is WARN while a fault of its part is active, ERROR while a
    device is lost."""
    status = types.cls("diagnostic_msgs/msg/DiagnosticStatus")
    ok, warn, error = status.OK, status.WARN, status.ERROR

    def part_level(prefix: str) -> int:
        return int(warn if any(f.startswith(prefix) for f in faults) else ok)

    loop, bus, imu_diag, commands = (_section(diag, name) for name in ("loop", "bus", "imu", "commands"))
    lateness, lost = _section(loop, "lateness_s"), _section(bus, "lost")
    bus_level = error if lost.get("lost_s") is not None else part_level("motors.")
    imu_level = error if imu_diag.get("lost_s") is not None else part_level("imu.")
    statuses = [
        diagnostic_status(
            types,
            ok,
            "goatd: loop",
            f"{_num(diag.get('rate_hz')):g} Hz",
            hardware_id=robot_id,
            values={
                "ticks": loop.get("ticks"),
                "overruns": loop.get("overruns"),
                "skipped_deadlines": loop.get("skipped_deadlines"),
                "lateness_p99_s": lateness.get("p99"),
            },
        ),
        diagnostic_status(
            types,
            bus_level,
            "goatd: motor bus",
            str(bus.get("last_error") or "ok") if bus_level == ok else "lost" if bus_level == error else "fault",
            hardware_id=robot_id,
            values={
                "read_timeouts": bus.get("read_timeouts"),
                "write_errors": bus.get("write_errors"),
                "reboots": bus.get("reboots"),
                "lost_s": lost.get("lost_s"),
            },
        ),
        diagnostic_status(
            types,
            imu_level,
            "goatd: imu",
            "lost" if imu_level == error else "fault" if imu_level == warn else "ok",
            hardware_id=robot_id,
            values={k: imu_diag.get(k) for k in ("frames", "rate_hz", "bad_checksums", "resyncs", "lost_s")},
        ),
        diagnostic_status(
            types,
            ok,
            "goatd: commands",
            str(commands.get("last_rejection") or "ok"),
            hardware_id=robot_id,
            values={
                "received": commands.get("received"),
                "rejected": commands.get("rejected"),
                "clamped": commands.get("clamped"),
            },
        ),
        diagnostic_status(
            types,
            warn if faults else ok,
            "goatd: faults",
            ", ".join(faults) if faults else "none",
            hardware_id=robot_id,
            values={"active": len(faults)},
        ),
    ]
    return types.msg(DIAGNOSTIC_ARRAY, header=_header(types, diag.get("t"), ""), status=statuses)


def velocity_command(twist: Any) -> dict[str, float]:
    """A ``geometry_msgs/Twist`` as goatd's ``cmd/vel``: forward speed ``linear.x`` (m/s) and yaw rate
    ``angular.z`` (rad/s); the other four components have no meaning for a wheeled robot and are ignored.
    Eq. 4's mix turns these into wheel speeds in the daemon."""
    return {"lin": float(twist.linear.x), "yaw": float(twist.angular.z)}
