"""Time alignment of a robot log with its motion-capture take.

The robot stamps its log with its own Unix clock; Motive stamps a take with the lab PC's wall clock ("Capture
Start Time", local time, ms) plus seconds since the start. The two clocks disagree by an unknown offset, and the
two recordings start and stop at different moments (both are started by hand). The offset is defined as ::

    offset = mocap clock − robot clock,   so a robot time t is the mocap time t + offset

and is found by cross-correlating the robot's motion as its own sensors saw it with the same motion seen by the
cameras, both turned into the same physical quantities:

    channel 1  yaw rate about the world vertical (rad/s, scaled by YAW_RATE_LEVER_M into m/s)
               robot: the IMU's rate of turn rotated into ENU by its quaternion, −g_s · ω_s, stamped t − age_s
               mocap: the compliance-centric frame's angular velocity rotated into the world, ẑ_w · R ω
    channel 2  forward speed (m/s)
               robot: the mean rim speed of the four wheels
               mocap: the frame origin's velocity along the frame's X
    channel 3  shape (m/s)
               robot: the rate of the tendons' mean length
               mocap: the rate of the width W
    channel 4  acceleration (m/s², scaled by ACCEL_WEIGHT_S into m/s)
               robot: the magnitude of the IMU's free acceleration (ENU, gravity removed), stamped t − age_s
               mocap: the magnitude of the frame origin's acceleration

The yaw rate carries turning runs, the speed driving runs, the shape morphs; a rigid payload and wheel slip
change amplitudes, not timing. Both sides go onto one 10 ms grid (robot clock), and for every lag L in the
searched window the normalised (Pearson) correlation over the overlap, pooled over the channels, is::

    ρ(L) = Σ_c cov_c(L) / sqrt(Σ_c var_a,c(L) · Σ_c var_b,c(L))

computed for all lags at once with FFTs of the masked signals, their squares and the masks (only the samples both
recordings have count, so the recordings' different start and stop times and occlusions do no harm). The peak is
refined to a fraction of the grid step by a parabola through it and its neighbours.

With ``acceleration_fallback`` (off by default), the channels are tried in turn, since the acceleration is the
least exact: the payload hangs on cords and
follows the frame's jolts up to ~0.1 s late. Channels 1–3 alone decide wherever they are confident. Where they
are not (a frame that tips into the sphere drops channels 1–2; a slow morph gives a broad peak), all four
pooled; failing that, channels 1–3 and channel 4 alone each peaking at ρ ≥ ``min_correlation`` within
``AGREE_S`` of each other (and of the pooled peak), two independent answers confirming one another.
On make data's simulated set this places all 16 moving training runs, within 0.1 s of the generator's truth
(channels 1–3 alone: 5 left out, both morphs and both rolling spheres among them), and 19 of the 21 moving
held-out runs; the two rolling spheres held out stay unplaced.

Confidence: the peak's height ρ* and its ratio to the best correlation outside its main lobe (the lags around the
peak where ρ > ρ*/2, at least ±0.5 s). A run with no motion (a static shape) has nothing to correlate: ρ* is low
and the ratio near 1. Then :func:`align` falls back to the clock prior (the two clocks agree up to
``prior_offset_s``) and flags the result not confident, or raises :class:`AlignmentError` if asked to; the static
targets hardly depend on the timing, the dynamic ones do. ``manual_offset_s`` overrides everything.

The prior and the window: Motive's start time is naive local time, read here in this machine's time zone unless
``mocap_utc_offset_s`` says otherwise; the search covers ``prior_offset_s ± window_s`` (30 s by default: the
simulator's clocks disagree by up to 5 s, a lab's without time sync by more).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from datetime import timedelta, timezone
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from goatd.base.errors import GoatdError
from goatd.base.formats.motive_csv import MotiveTake
from goatd.base.formats.robot_log import LogHeader
from policy.data.frame import FrameTargets, ema, ema_alpha, width_m
from policy.inputs import world_yaw_rate

FloatArray = npt.NDArray[np.float64]

YAW_RATE_LEVER_M: Final = 0.5
"""Yaw rate × this is the rim speed of a 1 m ring turning on the spot: puts the two channels on one scale."""
GRID_STEP_S: Final = 0.01
SMOOTH_S: Final = 0.2
"""Zero-phase low-pass of both sides before correlating: the payload's yaw sways on its cords and the ring
rings after a step, both lagging the frame; at 0.2 s the correlation follows the slower, lag-free motion."""
SPEED_WEIGHT: Final = 0.3
"""Scale of the forward-speed channel against the yaw channel: the body's speed follows the wheels' with the
mechanical lag of the drive (tens of ms), the yaw rate the frame's within a few ms, so the yaw rate leads
wherever there is turning, and the speed decides only runs that drive straight."""
SHAPE_WEIGHT: Final = 0.5
"""Scale of the shape channel: the rate of the tendons' mean length against the rate of the width W (m/s both).
Reeling 0.6 m of tendon moves W by ~0.2 m, so the two rates differ by a factor of ~3 in size and agree in sign;
the correlation is normalised, and this weight only sets the channel's share against the motion channels. It
is what places a run that morphs standing still, where neither yaw nor speed moves. At 1.0 it outweighed the
motion of a rolling sphere (whose width lags its tendons) and placed those runs a second off with confidence;
at 0.5 morphs still align within ~35 ms and the rolling runs are flagged instead (measured on make data's set)."""
ACCEL_WEIGHT_S: Final = 0.1
"""Scale of the acceleration channel (m/s² → m/s): the magnitude of the payload's free acceleration (the MTi's,
gravity removed) against the magnitude of the frame origin's. The payload hangs on cords, so it follows the
frame's pushes a little late (up to ~0.1 s), and this channel would pull a driving run's offset by that much;
it is only consulted when the motion and shape channels alone are not confident (:func:`align`), which are the
runs where the frame tips, rolls or morphs and knocks and jolts are all there is to go by."""
ACCEL: Final = 3
"""The acceleration channel's column in :class:`MotionSignals`; the columns before it are yaw rate, speed, shape."""
AGREE_S: Final = 0.1
"""Two independent correlations (motion and shape channels; acceleration alone) whose peaks lie this close
confirm each other, where neither stands out from its own side lobes (a slow morph's broad peak)."""
STRONG_CORRELATION: Final = 0.9
STRONG_PEAK_RATIO: Final = 1.2
"""A peak this high is trusted with a smaller margin over the rest: periodic driving (forward and back on a
schedule) leaves side peaks at the period's lag that keep the ratio near 1.4 although the main peak is right."""
DISTINCT_CORRELATION: Final = 0.5
DISTINCT_PEAK_RATIO: Final = 5.0
"""A moderate peak is trusted when nothing else comes near it: one event in an otherwise still run (a tendon
coming off) correlates only partly, as the frame and the payload answer it differently, but at one lag only."""
MIN_MOTION_M_S: Final = 0.01
"""The mocap channels' pooled standard deviation below which the run counts as still (a yaw rate of 0.02 rad/s)."""
WINDOW_S: Final = 30.0
MIN_CORRELATION: Final = 0.6
"""Below this pooled peak correlation the alignment is not trusted."""
MIN_PEAK_RATIO: Final = 1.5
"""The peak must stand this far above the best correlation outside its main lobe."""
MAX_TILT_COS: Final = float(np.cos(np.radians(30.0)))
"""Mocap frames whose Z axis is more than 30° off vertical are left out of the correlation."""
MIN_LOBE_S: Final = 0.5
MIN_VARIANCE_SHARE: Final = 0.01
"""A lag counts only where each side's variance over the overlap is this share of its whole recording's."""
MIN_OVERLAP_FRACTION: Final = 0.5
"""Lags where the recordings overlap by less than this fraction of the shorter one are not considered: the
correlation of a few seconds of overlap can be high by chance."""

Method = Literal["xcorr", "prior", "manual"]


class AlignmentError(GoatdError):
    """The offset between a robot log and its take cannot be found (or not confidently, when that is required)."""


@dataclass(frozen=True, slots=True, eq=False)
class MotionSignals:
    """Motion channels (N, C) at times (N,) on one recording's clock; NaN where unknown."""

    times_s: FloatArray
    values: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class Correlation:
    """The correlation search's result."""

    offset_s: float
    """The lag of the (refined) peak: b's clock minus a's."""
    peak: float
    """ρ at the grid peak."""
    second_peak: float
    """Best ρ outside the peak's main lobe (0 when the window holds nothing outside it)."""
    overlap_s: float
    """How long the two recordings overlap at the peak."""
    lags_s: FloatArray
    correlation: FloatArray
    """ρ at each lag of ``lags_s``; NaN where the overlap is too short."""

    @property
    def peak_ratio(self) -> float:
        return self.peak / max(self.second_peak, 1e-3)


@dataclass(frozen=True, slots=True)
class Alignment:
    """How a take was placed on a robot log's clock."""

    offset_s: float
    """Mocap clock minus robot clock: the take's Unix time of a robot time t is t + offset_s."""
    method: Method
    confident: bool
    """False when the offset is the clock prior because the motion did not give one."""
    prior_offset_s: float
    mocap_start_unix_s: float
    """The take's capture start on the mocap clock, as read from the file."""
    correlation: float
    """Peak pooled correlation (NaN for a manual offset)."""
    peak_ratio: float
    """Peak over the best correlation outside its main lobe (NaN for a manual offset)."""
    xcorr_offset_s: float
    """What the correlation found, even when it was not used (NaN for a manual offset)."""
    window_s: float
    note: str

    def take_time_s(self, robot_unix_s: npt.ArrayLike) -> FloatArray:
        """Robot-clock Unix times → seconds on the take's own axis (its ``Time (Seconds)`` column)."""
        return np.asarray(robot_unix_s, dtype=np.float64) + self.offset_s - self.mocap_start_unix_s

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


# --- the clock prior ----------------------------------------------------------------------------------------


def mocap_start_unix_s(take: MotiveTake, header: LogHeader, *, mocap_utc_offset_s: float | None = None) -> float:
    """The take's capture start as a Unix time on the mocap clock.

    Motive writes local time without a zone: it is read in this machine's zone, or at ``mocap_utc_offset_s``
    east of UTC when given. A take without a readable start time is placed at the robot log's start, and the
    correlation has to find the offset within its window.
    """
    start = take.capture_start
    if start is None:
        return header.started_unix_s
    if mocap_utc_offset_s is not None:
        start = start.replace(tzinfo=timezone(timedelta(seconds=mocap_utc_offset_s)))
    return start.timestamp()


# --- the motion signals -------------------------------------------------------------------------------------


def robot_motion(arrays: dict[str, npt.NDArray[Any]]) -> MotionSignals:
    """The alignment channels from :func:`~goatd.base.formats.sensors.sensors_arrays`, at the records' times."""
    t = np.asarray(arrays["t"], dtype=np.float64)
    yaw = world_yaw_rate(arrays["imu.quaternion_wxyz"], arrays["imu.rate_of_turn_rad_s"])
    accel = np.linalg.norm(np.asarray(arrays["imu.free_acceleration_m_s2"], dtype=np.float64), axis=1)
    yaw_at_t, accel_at_t = _imu_at_record_times(t, np.asarray(arrays["imu.age_s"], dtype=np.float64), yaw, accel)
    speed = np.mean(np.asarray(arrays["wheels.velocity_m_s"], dtype=np.float64), axis=1)
    tendon = np.mean(np.asarray(arrays["winches.tendon_length_m"], dtype=np.float64), axis=1)
    tendon_rate = np.gradient(tendon, t) if t.shape[0] > 1 else np.zeros_like(t)
    return MotionSignals(
        t,
        np.stack(
            [
                YAW_RATE_LEVER_M * yaw_at_t,
                SPEED_WEIGHT * speed,
                SHAPE_WEIGHT * tendon_rate,
                ACCEL_WEIGHT_S * accel_at_t,
            ],
            axis=1,
        ),
    )


def _imu_at_record_times(t: FloatArray, age_s: FloatArray, yaw: FloatArray, accel: FloatArray) -> list[FloatArray]:
    """Each IMU channel put back on the records' times ``t``: a record's IMU sample is ``age_s`` old, so it belongs
    at t − age_s (a few ms of interpolation at 20 Hz). NaN where the yaw rate is missing."""
    ok = np.isfinite(yaw)
    if np.count_nonzero(ok) < 2:
        return [np.full_like(t, np.nan) for _ in (yaw, accel)]
    t_imu = t[ok] - np.nan_to_num(age_s, nan=0.0, posinf=0.0)[ok]
    order = np.argsort(t_imu, kind="stable")
    placed = []
    for values in (yaw, accel):
        at_t = np.interp(t, t_imu[order], values[ok][order], left=np.nan, right=np.nan)
        at_t[~ok] = np.nan
        placed.append(at_t)
    return placed


def origin_acceleration_m_s2(targets: FrameTargets) -> FloatArray:
    """(N, 3) the frame origin's acceleration in the world: central differences of its velocity, itself smoothed."""
    t = targets.times_s
    if t.shape[0] < 3:
        return np.full((t.shape[0], 3), np.nan)
    velocity = ema(np.gradient(targets.origin_m, t, axis=0), ema_alpha(float(np.median(np.diff(t))), 0.05))
    return np.asarray(np.gradient(velocity, t, axis=0), dtype=np.float64)


def mocap_motion(targets: FrameTargets, start_unix_s: float) -> MotionSignals:
    """The alignment channels from the take's frame targets, at the take's frames on the mocap clock."""
    width = width_m(targets.targets)
    t = targets.times_s
    width_rate = np.gradient(width, t) if t.shape[0] > 1 else np.zeros_like(t)
    accel = np.linalg.norm(origin_acceleration_m_s2(targets), axis=1)
    values = np.stack(
        [
            YAW_RATE_LEVER_M * targets.world_yaw_rate_rad_s,
            SPEED_WEIGHT * targets.targets[:, 36],
            SHAPE_WEIGHT * width_rate,
            ACCEL_WEIGHT_S * accel,
        ],
        axis=1,
    )
    # A tipped or rolling frame (the sphere) turns about axes the hanging payload does not follow: its motion
    # channels are not comparable, while its width still is.
    values[targets.rotation[:, 2, 2] < MAX_TILT_COS, :2] = np.nan
    return MotionSignals(t + start_unix_s, values)


# --- the correlation ----------------------------------------------------------------------------------------


def _on_grid(signals: MotionSignals, grid_s: FloatArray) -> FloatArray:
    """Linear interpolation of each channel onto the grid; NaN outside the samples, next to a NaN sample, or
    inside a hole of more than two typical sample intervals (lost samples are not to be invented)."""
    t, v = signals.times_s, signals.values
    out = np.full((grid_s.shape[0], v.shape[1]), np.nan)
    if t.shape[0] < 2:
        return out
    idx = np.searchsorted(t, grid_s, side="right") - 1
    inside = (idx >= 0) & (idx < t.shape[0] - 1)
    lo = np.clip(idx, 0, t.shape[0] - 2)
    hi = lo + 1
    span = t[hi] - t[lo]
    typical = float(np.median(np.diff(t)))
    inside &= span <= 2.0 * typical + 1e-9
    w = np.where(inside, (grid_s - t[lo]) / np.where(span > 0, span, 1.0), 0.0)[:, None]
    values = v[lo] + w * (v[hi] - v[lo])
    out[inside] = values[inside]
    return out


def _per_channel(values: FloatArray, alpha: float) -> FloatArray:
    return np.column_stack([ema(values[:, c], alpha) for c in range(values.shape[1])])


def _xcorr(a: FloatArray, b: FloatArray, size: int) -> FloatArray:
    """c[m] = Σ_i a[i] b[i + m] for every m, index m mod size (size ≥ len(a) + len(b) − 1)."""
    fa = np.fft.rfft(a, size)
    fb = np.fft.rfft(b, size)
    return np.fft.irfft(np.conj(fa) * fb, size)


def cross_correlate(
    a: MotionSignals,
    b: MotionSignals,
    *,
    center_s: float,
    window_s: float,
    step_s: float = GRID_STEP_S,
    min_overlap_fraction: float = MIN_OVERLAP_FRACTION,
    smooth_s: float = SMOOTH_S,
    smooth_per_channel: bool = False,
) -> Correlation:
    """The lag τ in ``center_s ± window_s`` that best matches a(t) with b(t + τ), pooled Pearson over channels.

    Raises :class:`AlignmentError` when no lag in the window overlaps the two recordings long enough.
    """
    if a.values.shape[1] != b.values.shape[1]:
        raise AlignmentError(f"the signals have {a.values.shape[1]} and {b.values.shape[1]} channels")
    if a.times_s.shape[0] < 2 or b.times_s.shape[0] < 2:
        raise AlignmentError("a recording has fewer than two samples")
    t0 = float(a.times_s[0])
    n_a = math.floor((a.times_s[-1] - t0) / step_s) + 1
    grid_a = np.asarray(t0 + step_s * np.arange(n_a), dtype=np.float64)
    # b on the same lattice, shifted by the prior: b_grid[j] is b at (t0 + (j + j0) step + center).
    u0, u1 = float(b.times_s[0]) - center_s - t0, float(b.times_s[-1]) - center_s - t0
    j0 = math.ceil(u0 / step_s)
    n_b = math.floor(u1 / step_s) - j0 + 1
    if n_b < 2:
        raise AlignmentError("the take is too short to correlate")
    grid_b = np.asarray(t0 + center_s + step_s * (j0 + np.arange(n_b)), dtype=np.float64)
    va, vb = _on_grid(a, grid_a), _on_grid(b, grid_b)
    if smooth_s > 0.0:
        alpha = ema_alpha(step_s, smooth_s)
        if smooth_per_channel:
            va, vb = _per_channel(va, alpha), _per_channel(vb, alpha)
        else:
            # One NaN channel blanks the sample's others too (a tipped frame's yaw and speed take its width with
            # them), against the mask's intent. Kept as the default because the shipped estimator's training set
            # was aligned so: fixing it moves offsets by under a millisecond, and that alone changed round 0 and
            # with it the whole DAgger round (README, "Placing the morphs and the rolling spheres").
            va, vb = ema(va, alpha), ema(vb, alpha)
    # Masks per channel: a tipped frame drops its motion channels while its width still counts.
    ma = np.isfinite(va).astype(np.float64)
    mb = np.isfinite(vb).astype(np.float64)
    va = np.where(ma > 0, va, 0.0)
    vb = np.where(mb > 0, vb, 0.0)
    size = 1 << math.ceil(math.log2(n_a + n_b))

    count = np.zeros(size)
    cov = np.zeros(size)
    var_a = np.zeros(size)
    var_b = np.zeros(size)
    with np.errstate(invalid="ignore", divide="ignore"):
        for c in range(va.shape[1]):
            n_c = _xcorr(ma[:, c], mb[:, c], size)
            count = np.maximum(count, n_c)
            n_c = np.maximum(np.round(n_c), 1.0)
            sum_a = _xcorr(va[:, c], mb[:, c], size)
            sum_b = _xcorr(ma[:, c], vb[:, c], size)
            cov += _xcorr(va[:, c], vb[:, c], size) - sum_a * sum_b / n_c
            var_a += _xcorr(va[:, c] ** 2, mb[:, c], size) - sum_a**2 / n_c
            var_b += _xcorr(ma[:, c], vb[:, c] ** 2, size) - sum_b**2 / n_c

    lag_steps = np.arange(-round(window_s / step_s), round(window_s / step_s) + 1)
    m = lag_steps - j0
    # Lags outside the linear-correlation range would read wrapped-around values; they have no overlap anyway.
    in_range = (m >= -(n_a - 1)) & (m <= n_b - 1)
    m = np.mod(m, size)
    n_overlap = np.where(in_range, np.round(count[m]), 0.0)
    enough = (n_overlap >= min_overlap_fraction * min(n_a, n_b)) & (n_overlap >= 3)
    # An overlap where either side hardly moves gives a Pearson ratio of round-off: demand a share of each
    # recording's own variance (per sample) before trusting it.
    total_a = sum(float(np.var(va[ma[:, c] > 0, c])) for c in range(va.shape[1]) if ma[:, c].any())
    total_b = sum(float(np.var(vb[mb[:, c] > 0, c])) for c in range(vb.shape[1]) if mb[:, c].any())
    with np.errstate(invalid="ignore", divide="ignore"):
        per_a = var_a[m] / np.maximum(n_overlap, 1.0)
        per_b = var_b[m] / np.maximum(n_overlap, 1.0)
        moving = (per_a > MIN_VARIANCE_SHARE * total_a) & (per_b > MIN_VARIANCE_SHARE * total_b)
        denominator = np.sqrt(np.clip(var_a[m], 0.0, None) * np.clip(var_b[m], 0.0, None))
        rho = np.where(enough & moving & (denominator > 0), np.clip(cov[m] / denominator, -1.0, 1.0), np.nan)
    lags_s = np.asarray(center_s + step_s * lag_steps, dtype=np.float64)
    if not np.any(np.isfinite(rho)):
        raise AlignmentError(
            f"the recordings do not overlap for {min_overlap_fraction:.0%} of the shorter one at any offset in "
            f"{center_s:+.1f} ± {window_s:.0f} s (a wrong time zone? pass mocap_utc_offset_s or a manual offset)"
        )
    k = int(np.nanargmax(rho))
    peak = float(rho[k])
    refined = float(lags_s[k])
    if 0 < k < rho.shape[0] - 1 and np.isfinite(rho[k - 1]) and np.isfinite(rho[k + 1]):
        left, right = float(rho[k - 1]), float(rho[k + 1])
        curvature = left - 2.0 * peak + right
        if curvature < 0.0:
            refined += step_s * 0.5 * (left - right) / curvature
    # The main lobe: downhill from the peak on both sides to the first valley, and never narrower than
    # ±MIN_LOBE_S; the second peak is the best correlation beyond it.
    lo = k
    while lo > 0 and np.isfinite(rho[lo - 1]) and rho[lo - 1] <= rho[lo]:
        lo -= 1
    hi = k
    while hi < rho.shape[0] - 1 and np.isfinite(rho[hi + 1]) and rho[hi + 1] <= rho[hi]:
        hi += 1
    lobe = max(1, round(MIN_LOBE_S / step_s))
    lo, hi = min(lo, k - lobe), max(hi, k + lobe)
    outside = np.ones(rho.shape[0], dtype=bool)
    outside[max(lo, 0) : hi + 1] = False
    rest = rho[outside & np.isfinite(rho)]
    # Nothing beyond the lobe to compare with, or a peak on the edge of the searchable lags (where the overlap
    # runs out, a classic false maximum): no distinct peak.
    at_edge = k == 0 or k == rho.shape[0] - 1 or not (np.isfinite(rho[k - 1]) and np.isfinite(rho[k + 1]))
    second = peak if at_edge or rest.size == 0 else float(rest.max())
    return Correlation(
        offset_s=refined,
        peak=peak,
        second_peak=max(second, 0.0),
        overlap_s=float(n_overlap[k] * step_s),
        lags_s=lags_s,
        correlation=rho,
    )


def _channels(signals: MotionSignals, which: slice) -> MotionSignals:
    return MotionSignals(signals.times_s, signals.values[:, which])


def _try_correlate(a: MotionSignals, b: MotionSignals, center_s: float, window_s: float) -> Correlation | None:
    try:
        return cross_correlate(a, b, center_s=center_s, window_s=window_s, smooth_per_channel=True)
    except AlignmentError:
        return None


# --- the alignment ------------------------------------------------------------------------------------------


def align(
    arrays: dict[str, npt.NDArray[Any]],
    targets: FrameTargets,
    start_unix_s: float,
    *,
    manual_offset_s: float | None = None,
    prior_offset_s: float = 0.0,
    window_s: float = WINDOW_S,
    min_correlation: float = MIN_CORRELATION,
    min_peak_ratio: float = MIN_PEAK_RATIO,
    on_low_confidence: Literal["prior", "raise"] = "prior",
    acceleration_fallback: bool = False,
) -> Alignment:
    """Place a take (its frame targets, captured from ``start_unix_s`` on the mocap clock) on a robot log's clock.

    ``arrays`` are the log's "sensors" records as :func:`~goatd.base.formats.sensors.sensors_arrays` stacks them.
    With ``manual_offset_s`` the offset is that, no questions asked. Otherwise the cross-correlation decides
    when its peak is at least ``min_correlation`` and ``min_peak_ratio`` times the best correlation outside its
    lobe; when it is not, the result is the prior with ``confident=False`` (``on_low_confidence="prior"``) or
    :class:`AlignmentError` (``"raise"``). Raises :class:`AlignmentError` as well when the recordings do not
    overlap at any offset in the window. ``acceleration_fallback`` tries the acceleration channel where the
    others are not confident (module docstring).
    """
    # What every outcome records about the search, whichever offset it settles on.
    searched = {"prior_offset_s": prior_offset_s, "mocap_start_unix_s": start_unix_s, "window_s": window_s}
    if manual_offset_s is not None:
        if not math.isfinite(manual_offset_s):
            raise AlignmentError(f"manual offset must be finite, got {manual_offset_s!r}")
        return Alignment(
            offset_s=float(manual_offset_s),
            method="manual",
            confident=True,
            correlation=math.nan,
            peak_ratio=math.nan,
            xcorr_offset_s=math.nan,
            note=f"manual offset {manual_offset_s:+.3f} s",
            **searched,
        )
    robot, mocap = robot_motion(arrays), mocap_motion(targets, start_unix_s)
    finite = np.all(np.isfinite(mocap.values[:, :ACCEL]), axis=1)
    motion = float(np.sqrt(np.sum(np.var(mocap.values[finite, :ACCEL], axis=0)))) if finite.sum() > 1 else 0.0

    def trusted(c: Correlation) -> bool:
        clear = c.peak >= min_correlation and c.peak_ratio >= min_peak_ratio and motion >= MIN_MOTION_M_S
        strong = c.peak >= STRONG_CORRELATION and c.peak_ratio >= STRONG_PEAK_RATIO
        distinct = c.peak >= DISTINCT_CORRELATION and c.peak_ratio >= DISTINCT_PEAK_RATIO
        return clear or strong or distinct

    # The motion and shape channels first: where they are clear, the payload's lagging acceleration must not
    # pull the offset. Then with the acceleration added; then the two independent answers confirming each other.
    found = cross_correlate(
        _channels(robot, slice(0, ACCEL)), _channels(mocap, slice(0, ACCEL)), center_s=prior_offset_s, window_s=window_s
    )
    good, how = trusted(found), "yaw-rate/speed/shape"
    if not good and acceleration_fallback:
        pooled = cross_correlate(robot, mocap, center_s=prior_offset_s, window_s=window_s, smooth_per_channel=True)
        if trusted(pooled):
            found, good, how = pooled, True, "yaw-rate/speed/shape/acceleration"
        else:
            accel = _try_correlate(
                _channels(robot, slice(ACCEL, None)), _channels(mocap, slice(ACCEL, None)), prior_offset_s, window_s
            )
            if (
                accel is not None
                and min(found.peak, accel.peak) >= min_correlation
                and abs(found.offset_s - accel.offset_s) <= AGREE_S
                and abs(pooled.offset_s - found.offset_s) <= AGREE_S
            ):
                found, good = pooled, True
                how = f"yaw-rate/speed/shape and acceleration agreeing ({accel.offset_s:+.4f} s alone)"
    summary = (
        f"{how} cross-correlation peak {found.peak:.3f} at {found.offset_s:+.4f} s, "
        f"{found.peak_ratio:.2f}× the best outside its lobe, over {found.overlap_s:.1f} s, "
        f"motion {motion:.4f} m/s"
    )
    found_fields = {"correlation": found.peak, "peak_ratio": found.peak_ratio, "xcorr_offset_s": found.offset_s}
    if good:
        return Alignment(
            offset_s=found.offset_s, method="xcorr", confident=True, note=summary, **found_fields, **searched
        )
    why = (
        f"low confidence ({summary}; needs peak ≥ {min_correlation}, ratio ≥ {min_peak_ratio}, "
        f"motion ≥ {MIN_MOTION_M_S} m/s)"
    )
    if on_low_confidence == "raise":
        raise AlignmentError(f"{why}; pass a manual offset")
    return Alignment(
        offset_s=prior_offset_s,
        method="prior",
        confident=False,
        note=f"{why}; fell back to the clock prior {prior_offset_s:+.3f} s",
        **found_fields,
        **searched,
    )
