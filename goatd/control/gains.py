"""The PID's gains: one loop's of eq. 3, and the named profiles a config chooses between (``control.profile``).

Gains are per control step at ``control.pid_reference_rate_hz`` (the paper's 20 Hz), as eq. 3 states them;
:mod:`goatd.control.pid` rescales the integral and the derivative by the real ``dt``. A profile carries its own
wind-down α with its gains: α decides how much a given K_i can do (its steady share of an error is K_i / (1 − α)),
so gains tuned with one α mean something else with another.
"""

from __future__ import annotations

from dataclasses import dataclass

from goatd.base.schema import setting


@dataclass(frozen=True, slots=True)
class PidGainsSettings:
    """Gains of one loop of eq. 3 (forward velocity or yaw rate), per control step at pid_reference_rate_hz."""

    kp: float = setting(doc="proportional gain K_p (output per unit of error)", ge=0.0, le=20.0)
    ki: float = setting(
        doc="integral gain K_i, per control step at pid_reference_rate_hz (eq. 3's sum, not an integral in s)",
        ge=0.0,
        le=10.0,
    )
    kd: float = setting(
        doc="derivative gain K_d, on one control step's difference at pid_reference_rate_hz (eq. 3)",
        ge=0.0,
        le=10.0,
    )
    integral_limit: float = setting(
        doc=(
            "anti-windup: most the integral term K_i·Σ may add, in the loop's output unit "
            "(m/s forward, rad/s yaw); its sum is clamped so the term never exceeds it"
        ),
        ge=0.0,
        le=10.0,
    )


PROFILE_NAMES: tuple[str, ...] = ("paper", "tuned")
"""The gain profiles a config may choose (``control.profile``)."""


@dataclass(frozen=True, slots=True)
class GainProfile:
    """Both loops' gains of eq. 3 and their wind-down: one named profile, or the set in force."""

    forward: PidGainsSettings = setting(doc="forward-velocity loop; integral_limit in m/s")
    yaw: PidGainsSettings = setting(doc="yaw-rate loop; integral_limit in rad/s")
    wind_down: float = setting(
        doc=(
            "wind-down α of eq. 3 for both loops, per step at pid_reference_rate_hz: each step the integral's past "
            "errors are multiplied by α, a memory of -1/(ln α · pid_reference_rate_hz) (0.95: 1 s, 0.9975: 20 s); "
            "1 = plain sum"
        ),
        ge=0.0,
        le=1.0,
    )


PAPER_GAINS = GainProfile(
    forward=PidGainsSettings(kp=1.0, ki=0.0, kd=0.1, integral_limit=0.2),
    yaw=PidGainsSettings(kp=1.0, ki=0.01, kd=0.01, integral_limit=0.5),
    wind_down=0.9975,
)
"""The paper's gains (forward 1 / 0 / 0.1, yaw 1 / 0.01 / 0.01), with this daemon's anti-windup limits. The paper
does not give its α (only α < 1, "to prevent saturation"); 0.9975 (20 s at 20 Hz) is calibrated on its yaw result:
of the α swept on the simulated circle (reports/closed_loop/wind_down.md), the one whose steady yaw error, 0.101
rad/s, is nearest the paper's 0.11. With 0.95 (1 s) the integral's steady share is 0.2 of the error and the yaw loop
settles at 0.19 rad/s off: K_i 0.01 can only do what the paper shows if the sum remembers for tens of seconds."""

TUNED_GAINS = GainProfile(
    forward=PAPER_GAINS.forward,
    yaw=PidGainsSettings(kp=5.0, ki=0.427, kd=0.00101, integral_limit=0.5),
    wind_down=0.95,
)
"""The paper's forward gains and the yaw gains of ``make tune`` (bench/tune.py, seeds 1 2 3, search seed 0, run on
2026-12-18: the winner of 12 candidates, mean score 2.74 against the paper's 7.9; reports/tune/), with the α the
search ran with, 0.95. Its K_p sits on the search's upper bound (5): the score counts the steady yaw error and the
broken wheel's drift, not the wheel effort or the frame's rocking, which a stiffer loop stirs."""


@dataclass(frozen=True, slots=True)
class ProfilesSettings:
    """The named gain profiles (PROFILE_NAMES): each both loops' gains, per step at pid_reference_rate_hz."""

    paper: GainProfile = setting(PAPER_GAINS, doc="the paper's gains (eq. 3 as published): the default profile")
    tuned: GainProfile = setting(
        TUNED_GAINS, doc="stiffer gains for the same equations: the yaw loop's from the seeded tuning run (make tune)"
    )
