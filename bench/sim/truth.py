"""Ground truth from the simulator's motion capture, and the daemon's estimates, as time series to compare.

* :func:`track_from_mocap`: the compliance-centric frame's path in the world (origin and heading), for the
  closed-loop experiments' distances and steady turn rates.
* :func:`truth_from_mocap`: the estimator's own targets, forward velocity u_x and yaw rate in the frame,
  computed from the ``goatd.mocap/1`` messages by the training pipeline's :func:`policy.data.frame.compute_targets`
  (the same frame, central differences and zero-phase EMA), and :meth:`Truth.at` to read them at the instants
  of the daemon's ``state`` messages.
* :func:`estimates_from_states`: the ``state`` messages' estimates as arrays, NaN on a tick without one; and
  :func:`compare`, the estimate against the truth at its ticks over a window (mean absolute errors, gains).

Clocks. The daemon stamps each tick with the host's Unix time when it runs. The simulator stamps each frame with
the moment it shows on the simulation's clock, anchored to the host's at the start and again after each resync
(bench/sim/bridge.py), and numbers it (``seq``, at ``frame_rate_hz``). A simulator that falls behind real time on
a busy host computes each slice later than the host's clock says, by up to half a second before it resyncs, and
the daemon then reads at time t the robot of an earlier stamp. So the velocities are differenced on the frame
numbers (the simulated time, even across a resync), and :func:`host_times` places each frame at the host time
its slice was computed, measured from when the frames arrived: the instant the daemon could see that motion.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from bench.model.mjcf import NAMES
from goatd.base.contract import KEY_POINTS, MARKERS
from policy.data.frame import MAX_GAP_S, compute_targets, frame_from_keys

FloatArray = npt.NDArray[np.float64]

U_X = 36
"""Index of the frame's forward velocity in the estimator's outputs (goatd.base.contract.OUTPUTS)."""
U_Y = 37
"""Index of the frame's side velocity (left positive)."""
YAW = 41
"""Index of the frame's yaw rate (angular velocity about its Z axis)."""


def in_order(frames: Sequence[Mapping[str, Any]]) -> list[int]:
    """Indices of ``goatd.mocap/1`` messages in frame order (by ``seq``, else by stamp), a frame received twice
    kept once."""
    numbered = all("seq" in f for f in frames)
    first: dict[float, int] = {}
    for k, f in enumerate(frames):
        first.setdefault(float(f["seq"] if numbered else f["t"]), k)
    return [first[n] for n in sorted(first)]


def mocap_positions(frames: Sequence[Mapping[str, Any]], markers: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    """Stamps (N,) Unix s and positions (N, len(markers), 3) m of ``goatd.mocap/1`` messages, in frame order."""
    ordered = [frames[k] for k in in_order(frames)]
    t = np.array([f["t"] for f in ordered], dtype=np.float64)
    positions = np.empty((len(ordered), len(markers), 3))
    for k, frame in enumerate(ordered):
        names = list(frame.get("names") or NAMES.markers)
        positions[k] = [frame["positions_m"][names.index(m)] for m in markers]
    return t, positions


# --- the frame's path -------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Track:
    """The compliance-centric frame's path from motion capture."""

    t_s: FloatArray
    """Unix s."""
    xy_m: FloatArray
    """(N, 2) origin, world."""
    heading_rad: FloatArray
    """(N,) yaw of the frame's X axis, unwrapped."""

    def yaw_rate_rad_s(self, smooth_s: float = 0.2) -> FloatArray:
        """Central differences of the heading, averaged over ``smooth_s`` (mocap jitter)."""
        rate = np.gradient(self.heading_rad, self.t_s)
        n = max(1, round(smooth_s / float(np.median(np.diff(self.t_s)))))
        return np.convolve(rate, np.ones(n) / n, mode="same")


def track_from_mocap(frames: Sequence[Mapping[str, Any]]) -> Track:
    """``goatd.mocap/1`` messages -> the frame's path (frames with an occluded key point dropped)."""
    t, keys = mocap_positions(frames, KEY_POINTS)
    origin, rotation = frame_from_keys(keys[:, 0], keys[:, 1], keys[:, 2], keys[:, 3])
    ok = np.isfinite(origin).all(axis=1) & np.isfinite(rotation).all(axis=(1, 2))
    heading = np.unwrap(np.arctan2(rotation[ok, 1, 0], rotation[ok, 0, 0]))
    return Track(t[ok], origin[ok, :2], heading)


# --- the estimator's targets --------------------------------------------------------------------------------


LAG_WINDOW_S = 0.1
"""A frame's host time is the earliest any frame within this window implies: delivery to this process delays
single frames, or the run of them that arrives after a stall of this process (a few ms, tens under load). The
simulator's lag changes meanwhile by the share of real time it misses (20 % on a loaded 2-core host), so the
envelope is up to half the window times that share early (10 ms)."""


def host_times(simulated_s: FloatArray, arrivals_s: FloatArray) -> FloatArray:
    """When each frame's slice was computed on the host's clock (Unix s, non-decreasing), from the frames'
    simulated times (N,) s and the Unix times they arrived here (N,): the simulated time plus the lower envelope
    of (arrival − simulated time) over LAG_WINDOW_S."""
    if len(simulated_s) < 2:
        return np.asarray(arrivals_s, dtype=np.float64).copy()
    offset = arrivals_s - simulated_s
    half = min(len(offset) - 1, round(LAG_WINDOW_S / float(np.median(np.diff(simulated_s))) / 2))
    envelope = sliding_window_view(np.pad(offset, half, mode="edge"), 2 * half + 1).min(axis=1)
    return np.maximum.accumulate(simulated_s + envelope)


@dataclass(frozen=True, slots=True)
class Truth:
    """Forward velocity and yaw rate of the compliance-centric frame, in the frame, at each mocap frame."""

    t_s: FloatArray
    """(N,) Unix s, non-decreasing: when the frame's slice was computed (:func:`host_times`), or its stamp."""
    u_x_m_s: FloatArray
    """(N,) NaN where the markers did not give a frame."""
    yaw_rate_rad_s: FloatArray
    """(N,) rad/s, left positive."""
    max_gap_s: float = MAX_GAP_S
    """Longest interval between two frames across which :meth:`at` interpolates."""
    lag_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(N,) how far the simulator was behind real time at each frame (t_s minus the stamp); empty: not known."""
    u_y_m_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """(N,) the side velocity, left positive (a crab or a slide: heading hold's line term reads its estimate);
    empty: not known."""

    def at(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(u_x, yaw rate) at the instants ``t_s``, linearly interpolated between the two frames around each;
        NaN where there is no frame on one side, or the two are more than ``max_gap_s`` apart."""
        q = np.asarray(t_s, dtype=np.float64)
        if len(self.t_s) < 2:
            return np.full(q.shape, np.nan), np.full(q.shape, np.nan)
        after = np.clip(np.searchsorted(self.t_s, q, side="left"), 1, len(self.t_s) - 1)
        before = after - 1
        inside = (q >= self.t_s[0]) & (q <= self.t_s[-1])
        near = (self.t_s[after] - self.t_s[before]) <= self.max_gap_s + 1e-9
        ok = inside & near
        values = []
        for series in (self.u_x_m_s, self.yaw_rate_rad_s):
            v = np.interp(q, self.t_s, series)
            values.append(np.where(ok & np.isfinite(series[before]) & np.isfinite(series[after]), v, np.nan))
        return values[0], values[1]

    def side_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """u_y at the instants ``t_s``, with :meth:`at`'s rules (NaN everywhere where it is not known)."""
        q = np.asarray(t_s, dtype=np.float64)
        if len(self.u_y_m_s) != len(self.t_s):
            return np.full(q.shape, np.nan)
        side, _ = replace(self, u_x_m_s=self.u_y_m_s).at(q)
        return side


def truth_from_mocap(
    frames: Sequence[Mapping[str, Any]], arrivals_s: Sequence[float] | None = None, max_gap_s: float = MAX_GAP_S
) -> Truth:
    """The training targets u_x and yaw rate from ``goatd.mocap/1`` messages, differenced on the simulated time
    (``seq`` / ``frame_rate_hz``; the stamps in messages without them) and placed on the host's clock by
    :func:`host_times` where the frames' ``arrivals_s`` (Unix s, one per frame) are given, else at their stamps.
    Where frames are missing for more than ``max_gap_s`` (the longest occlusion the training targets fill) the
    take is cut in two and each piece reduced on its own: no velocity is differenced or smoothed across the hole."""
    if not frames:
        empty = np.empty(0)
        return Truth(empty, empty, empty, max_gap_s)
    order = in_order(frames)
    stamps, positions = mocap_positions(frames, MARKERS)
    ordered = [frames[k] for k in order]
    timed = all("seq" in f and "frame_rate_hz" in f for f in ordered)
    simulated = np.array([f["seq"] / f["frame_rate_hz"] for f in ordered]) if timed else stamps
    shown = stamps if arrivals_s is None else host_times(simulated, np.asarray(arrivals_s, dtype=np.float64)[order])
    u_x, u_y, yaw = (np.full(len(stamps), np.nan) for _ in range(3))
    cuts = np.flatnonzero(np.diff(simulated) > max_gap_s) + 1
    for start, stop in zip(np.r_[0, cuts], np.r_[cuts, len(stamps)], strict=True):
        if stop - start < 3:
            continue  # no central difference
        targets = compute_targets(simulated[start:stop] - simulated[start], positions[start:stop]).targets
        u_x[start:stop], u_y[start:stop], yaw[start:stop] = targets[:, U_X], targets[:, U_Y], targets[:, YAW]
    return Truth(shown, u_x, yaw, max_gap_s, shown - stamps if arrivals_s is not None else np.zeros(0), u_y)


# --- the daemon's estimates ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Estimates:
    """The ``state`` messages' estimates, one row per tick."""

    t_s: FloatArray
    """(N,) Unix s of each tick."""
    lin_vel_m_s: FloatArray
    """(N, 3) in the frame; NaN on a tick without an estimate."""
    ang_vel_rad_s: FloatArray
    """(N, 3) in the frame (roll, pitch, yaw rates)."""
    width_m: FloatArray
    """(N,) the W that mixing used."""

    @property
    def estimated(self) -> npt.NDArray[np.bool_]:
        """(N,) whether the tick had an estimate."""
        return np.asarray(np.isfinite(self.lin_vel_m_s).all(axis=1) & np.isfinite(self.ang_vel_rad_s).all(axis=1))

    def window(self, start_s: float, end_s: float) -> npt.NDArray[np.bool_]:
        """(N,) ticks within [start_s, end_s] that had an estimate."""
        return np.asarray((self.t_s >= start_s) & (self.t_s <= end_s) & self.estimated)


def estimates_from_states(states: Sequence[Mapping[str, Any]]) -> Estimates:
    """``goatd.state/1`` messages -> :class:`Estimates` (null vectors become NaN rows)."""

    def vectors(field: str) -> FloatArray:
        rows = [s[field] if s.get(field) is not None else [np.nan] * 3 for s in states]
        return np.array(rows, dtype=np.float64).reshape(len(states), 3)

    t = np.array([s["t"] for s in states], dtype=np.float64)
    width = np.array([np.nan if s.get("width") is None else s["width"] for s in states], dtype=np.float64)
    return Estimates(t, vectors("lin_vel"), vectors("ang_vel"), width)


# --- the estimate against the truth over a window -----------------------------------------------------------

MIN_COVERAGE = 0.8
"""Share of a window's expected ticks that must have an estimate, and a truth at their instants, to be scored."""


@dataclass(frozen=True, slots=True)
class WindowScore:
    """The estimate's u_x and yaw rate against the truth at the ticks of one window; NaN where not scored."""

    flag: str | None
    """None when scored; "no estimate" or "no truth" when fewer than MIN_COVERAGE of the expected ticks had one."""
    expected: int
    """Ticks the window should hold at the daemon's state rate."""
    estimated: int
    """Ticks in the window with an estimate."""
    instants: int
    """Ticks compared: with an estimate, and a truth at their instant."""
    u_x_mae_m_s: float = np.nan
    yaw_mae_rad_s: float = np.nan
    u_x_gain: float = np.nan
    """Σ est·truth / Σ truth² (NaN, n/a, where the truth's RMS is below the caller's floor)."""
    yaw_gain: float = np.nan
    u_x_true_m_s: float = np.nan
    """Mean of the truth; the estimate's mean and the truth's RMS follow."""
    u_x_estimate_m_s: float = np.nan
    u_x_true_rms_m_s: float = np.nan
    yaw_true_rad_s: float = np.nan
    yaw_estimate_rad_s: float = np.nan
    yaw_true_rms_rad_s: float = np.nan
    u_y_true_m_s: float = np.nan
    """Mean side velocity, true and estimated (reported, no target: what heading hold's line term reads)."""
    u_y_estimate_m_s: float = np.nan

    @property
    def coverage(self) -> float:
        """Share of the expected ticks compared."""
        return self.instants / self.expected


def gain(estimate: FloatArray, truth: FloatArray, min_rms: float) -> float:
    """The least-squares gain of ``estimate`` on ``truth`` through the origin, NaN where the truth's RMS is below
    ``min_rms`` (the ratio of two noises there, not a gain)."""
    power = float(np.mean(truth**2))
    return float(np.mean(estimate * truth) / power) if power > 0.0 and np.sqrt(power) >= min_rms else np.nan


def compare(
    truth: Truth, estimates: Estimates, start_s: float, end_s: float, *, rate_hz: float, gain_floor: tuple[float, float]
) -> WindowScore:
    """Score the ticks within [start_s, end_s] against the truth at their instants. ``rate_hz`` is the daemon's
    state rate, ``gain_floor`` the (u_x m/s, yaw rad/s) RMS below which a gain is n/a."""
    expected = max(1, round((end_s - start_s) * rate_hz))
    window = estimates.window(start_s, end_s)
    if window.sum() < MIN_COVERAGE * expected:
        return WindowScore("no estimate", expected, int(window.sum()), 0)
    true_u, true_yaw = truth.at(estimates.t_s[window])
    est_u, est_yaw = estimates.lin_vel_m_s[window, 0], estimates.ang_vel_rad_s[window, 2]
    ok = np.isfinite(true_u) & np.isfinite(true_yaw)
    if ok.sum() < MIN_COVERAGE * expected:
        return WindowScore("no truth", expected, int(window.sum()), int(ok.sum()))
    true_side = truth.side_at(estimates.t_s[window])[ok]
    est_side = estimates.lin_vel_m_s[window, 1][ok]
    side_known = np.isfinite(true_side)
    true_u, true_yaw, est_u, est_yaw = true_u[ok], true_yaw[ok], est_u[ok], est_yaw[ok]
    return WindowScore(
        None,
        expected,
        int(window.sum()),
        int(ok.sum()),
        u_x_mae_m_s=float(np.mean(np.abs(est_u - true_u))),
        yaw_mae_rad_s=float(np.mean(np.abs(est_yaw - true_yaw))),
        u_x_gain=gain(est_u, true_u, gain_floor[0]),
        yaw_gain=gain(est_yaw, true_yaw, gain_floor[1]),
        u_x_true_m_s=float(np.mean(true_u)),
        u_x_estimate_m_s=float(np.mean(est_u)),
        u_x_true_rms_m_s=float(np.sqrt(np.mean(true_u**2))),
        yaw_true_rad_s=float(np.mean(true_yaw)),
        yaw_estimate_rad_s=float(np.mean(est_yaw)),
        yaw_true_rms_rad_s=float(np.sqrt(np.mean(true_yaw**2))),
        u_y_true_m_s=float(np.mean(true_side[side_known])) if side_known.any() else np.nan,
        u_y_estimate_m_s=float(np.mean(est_side[side_known])) if side_known.any() else np.nan,
    )


def state_rate_hz(estimates: Estimates, default_hz: float = 20.0) -> float:
    """The daemon's state rate: the median interval between its ticks (``default_hz`` with fewer than two)."""
    if len(estimates.t_s) < 2:
        return default_hz
    return 1.0 / float(np.median(np.diff(estimates.t_s)))
