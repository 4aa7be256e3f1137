"""The estimator's contract: its 21 inputs and 45 outputs, in a fixed, documented order, with units.

Everything that builds an input vector (the training pipeline from robot logs, the daemon from live readings)
or reads an output vector (training targets, the daemon's width and PID, the evaluation) uses these tables; the
exported artefact carries them in its metadata, and the daemon refuses an artefact whose tables differ.

Inputs (SI, sensor frame for the IMU; wheel and winch order as in goatd.base.layout)::

     0- 2  imu.gravity            unit vector of gravity in the sensor frame (from the MTi's orientation)
     3- 5  imu.linear_accel       m/s², specific force plus g·gravity: acceleration with gravity removed, sensor frame
     6- 8  imu.angular_velocity   rad/s, rate of turn, sensor frame
     9-10  wheels.command         m/s, commanded rim speed, left then right
    11-14  wheels.current         A, motor current, forward-driving positive: fl, rl, rr, fr
    15-18  wheels.velocity        m/s, rim speed, forward positive: fl, rl, rr, fr
    19-20  winches.tendon_length  m, winch encoder's tendon length, left then right (untrusted: a tendon can slip
                                  or come off while its encoder still reports)

Outputs, all in the compliance-centric frame (paper §II-A: origin at the mean of the four key points, X from
the back to the front key point, Y from the right to the left key point made orthogonal to X, Z = X × Y)::

     0-35  frame points           m, 12 points × (x, y, z), in FRAME_POINTS order
    36-38  linear velocity        m/s, of the frame's origin, expressed in the frame
    39-41  angular velocity       rad/s, of the frame, expressed in the frame (roll, pitch, yaw rates)
    42-44  gravity                unit vector of gravity, expressed in the frame

The motion-capture markers (names as in the lab's Motive asset and in the simulated robot): six frame points on
each rod, and the four key points that define the frame. Rod A's points 0, 2, 3 and 5 sit on the four wheel
motors' clamps; the width W (paper eq. 5) is the distance between the mean of the two left ones and the mean of
the two right ones.
"""

from __future__ import annotations

from typing import Final

FRAME_POINTS: Final[tuple[str, ...]] = tuple(f"marker_rod_{rod}_{i}" for rod in ("a", "b") for i in range(6))
"""Rod A at 45, 90, 135, 225, 270, 315 degrees from the front (its 45/135/225/315 points on the motor clamps),
rod B at 0, 60, 120, 180, 240 and 300 degrees; counter-clockwise seen from above in the circle shape."""
KEY_POINTS: Final[tuple[str, ...]] = ("marker_front", "marker_back", "marker_left", "marker_right")
MARKERS: Final[tuple[str, ...]] = FRAME_POINTS + KEY_POINTS

WIDTH_LEFT_POINTS: Final[tuple[int, ...]] = (0, 2)
"""Indices into FRAME_POINTS of the points on the front-left and rear-left motors."""
WIDTH_RIGHT_POINTS: Final[tuple[int, ...]] = (3, 5)
"""Indices into FRAME_POINTS of the points on the rear-right and front-right motors."""

INPUTS: Final[tuple[tuple[str, str], ...]] = (
    ("imu.gravity.x", "1"),
    ("imu.gravity.y", "1"),
    ("imu.gravity.z", "1"),
    ("imu.linear_accel.x", "m/s^2"),
    ("imu.linear_accel.y", "m/s^2"),
    ("imu.linear_accel.z", "m/s^2"),
    ("imu.angular_velocity.x", "rad/s"),
    ("imu.angular_velocity.y", "rad/s"),
    ("imu.angular_velocity.z", "rad/s"),
    ("wheels.command.left", "m/s"),
    ("wheels.command.right", "m/s"),
    ("wheels.current.front_left", "A"),
    ("wheels.current.rear_left", "A"),
    ("wheels.current.rear_right", "A"),
    ("wheels.current.front_right", "A"),
    ("wheels.velocity.front_left", "m/s"),
    ("wheels.velocity.rear_left", "m/s"),
    ("wheels.velocity.rear_right", "m/s"),
    ("wheels.velocity.front_right", "m/s"),
    ("winches.tendon_length.left", "m"),
    ("winches.tendon_length.right", "m"),
)
"""(name, unit) of each input, in order."""

OUTPUTS: Final[tuple[tuple[str, str], ...]] = (
    *((f"{point}.{axis}", "m") for point in FRAME_POINTS for axis in "xyz"),
    *((f"linear_velocity.{axis}", "m/s") for axis in "xyz"),
    *((f"angular_velocity.{axis}", "rad/s") for axis in "xyz"),
    *((f"gravity.{axis}", "1") for axis in "xyz"),
)
"""(name, unit) of each output, in order."""

N_INPUTS: Final = len(INPUTS)
N_OUTPUTS: Final = len(OUTPUTS)
UNTRUSTED_INPUTS: Final[tuple[int, ...]] = (19, 20)
"""The tendon lengths: passed through the belief encoder's gate as well as into the recurrent core."""

IMU_GRAVITY_SLICE: Final = slice(0, 3)
IMU_LINEAR_ACCEL_SLICE: Final = slice(3, 6)
IMU_RATE_SLICE: Final = slice(6, 9)
WHEEL_VELOCITY_SLICE: Final = slice(15, 19)
"""The input groups by index, as INPUTS lists them."""

FRAME_POINT_SLICE: Final = slice(0, 36)
LINEAR_VELOCITY_SLICE: Final = slice(36, 39)
ANGULAR_VELOCITY_SLICE: Final = slice(39, 42)
GRAVITY_SLICE: Final = slice(42, 45)
RATE_HZ: Final = 20.0
"""The estimator's step rate, in training and on the robot."""

assert N_INPUTS == 21 and N_OUTPUTS == 45
assert INPUTS[UNTRUSTED_INPUTS[0]][0] == "winches.tendon_length.left"
