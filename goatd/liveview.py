"""The text of ``goatd sub``'s live view: pure functions from the latest messages to lines.

Nothing here touches Zenoh, clocks or the terminal: ``goatd.commands.sub`` gathers what arrived into a
:class:`Snapshot` and prints what these functions return, so the formatting is tested on plain dicts.

Every field is read defensively: a message from another daemon version, or a half-filled one (``lin_vel`` is null
on a tick without an estimate), shows ``-`` where a value is missing or of the wrong type instead of raising.
The text is ASCII only, so that a terminal or pipe with a C locale can print it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

MISSING: Final = "-"
SILENT_AFTER_S: Final = 1.0
"""No state for this long is shown as silence: the daemon publishes at 20 Hz or more, so a second is 20 ticks."""

BOLD_RED: Final = "\x1b[1;31m"
YELLOW: Final = "\x1b[33m"
RESET: Final = "\x1b[0m"


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the subscriber knows at ``now`` (times are Unix seconds of the receiving machine)."""

    robot_id: str
    now: float
    started: float
    state: Mapping[str, Any] | None = None
    state_rx: float | None = None
    state_rate_hz: float | None = None
    diag: Mapping[str, Any] | None = None
    diag_rx: float | None = None
    others: Mapping[str, tuple[int, float | None]] = field(default_factory=dict)
    """Other subscribed topics: topic -> (messages received, measured rate in Hz)."""
    malformed: int = 0
    last_malformed: str | None = None
    dropped: int = 0
    """Messages the zenoh threads could not enqueue because the display fell behind."""


# --- reading fields -----------------------------------------------------------------------------------------


def field_at(message: Mapping[str, Any] | None, *path: str) -> Any:
    """``message[path[0]][path[1]]...``, or None where any step is missing or not a mapping."""
    value: Any = message
    for name in path:
        if not isinstance(value, Mapping):
            return None
        value = value.get(name)
    return value


def number(value: Any) -> float | None:
    """A finite int or float as float, anything else (bool, str, None, NaN) None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def vector(value: Any, length: int = 3) -> tuple[float, ...] | None:
    """A list of ``length`` finite numbers, or None."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != length:
        return None
    numbers = tuple(number(v) for v in value)
    return None if any(v is None for v in numbers) else numbers  # type: ignore[return-value]


def fmt(value: Any, spec: str = ".3f", scale: float = 1.0) -> str:
    x = number(value)
    return MISSING if x is None else format(x * scale, spec)


def fmt_ms(value: Any) -> str:
    """Seconds shown in milliseconds (the loop's figures are a few ms)."""
    return fmt(value, ".2f", 1e3)


def tilt_deg(gravity: Any) -> float | None:
    """Angle between the estimated gravity and the frame's -z (level: 0 deg); None without a usable vector."""
    g = vector(gravity)
    if g is None:
        return None
    norm = math.sqrt(sum(c * c for c in g))
    if norm == 0.0:
        return None
    return math.degrees(math.acos(max(-1.0, min(1.0, -g[2] / norm))))


def faults(state: Mapping[str, Any] | None) -> list[str]:
    value = field_at(state, "faults")
    if not isinstance(value, list):
        return []
    return [str(f) for f in value]


def bus_errors(diag: Mapping[str, Any] | None) -> int | None:
    """Failed bus transactions of every kind (the driver's error counters), None when diag has none."""
    errors = field_at(diag, "bus", "counters", "errors")
    if not isinstance(errors, Mapping):
        return None
    return int(sum(n for n in (number(v) for v in errors.values()) if n is not None))


# --- the view -----------------------------------------------------------------------------------------------


def _highlight(text: str, colour: str, ansi: bool) -> str:
    return f"{colour}{text}{RESET}" if ansi else text


def silence_line(snap: Snapshot) -> str | None:
    """ "no state for N s" when the state topic is quiet (or never spoke), else None."""
    if snap.state_rx is None:
        return f"no state for {snap.now - snap.started:.1f} s (none received yet)"
    age = snap.now - snap.state_rx
    return f"no state for {age:.1f} s" if age >= SILENT_AFTER_S else None


def state_lines(snap: Snapshot, *, ansi: bool = False) -> list[str]:
    s = snap.state
    lines = []
    silent = silence_line(snap)
    if silent is not None:
        lines.append(_highlight(silent, BOLD_RED, ansi))
    if s is None:
        return lines
    age = None if snap.state_rx is None else snap.now - snap.state_rx
    lines.append(
        f"state  {fmt(snap.state_rate_hz, '.1f')} Hz  seq {fmt(field_at(s, 'seq'), '.0f')}  age {fmt(age, '.2f')} s"
    )
    origin = field_at(s, "width_origin")
    lines.append(f"width  {fmt(field_at(s, 'width'))} m" + (f" ({origin})" if isinstance(origin, str) else ""))
    lines.append(
        f"cmd    lin {fmt(field_at(s, 'cmd', 'lin'))} m/s  yaw {fmt(field_at(s, 'cmd', 'yaw'))} rad/s"
        f"   pid lin {fmt(field_at(s, 'pid', 'lin'))}  yaw {fmt(field_at(s, 'pid', 'yaw'))}"
    )
    lines.append(f"wheels left {fmt(field_at(s, 'wheels', 'left'))}  right {fmt(field_at(s, 'wheels', 'right'))} m/s")
    lin = vector(field_at(s, "lin_vel"))
    ang = vector(field_at(s, "ang_vel"))
    lin_text = MISSING if lin is None else " ".join(f"{v:+.3f}" for v in lin)
    lines.append(
        f"lin_vel {lin_text} m/s   yaw rate {fmt(None if ang is None else ang[2], '+.3f')} rad/s"
        f"   tilt {fmt(tilt_deg(field_at(s, 'gravity')), '.1f')} deg"
    )
    found = faults(s)
    if found:
        lines.append("faults " + _highlight(" ".join(found), BOLD_RED, ansi))
    else:
        lines.append("faults " + ("none" if isinstance(field_at(s, "faults"), list) else MISSING))
    return lines


def diag_lines(snap: Snapshot) -> list[str]:
    d = snap.diag
    if d is None:
        return ["diag   none received yet"]
    age = None if snap.diag_rx is None else snap.now - snap.diag_rx
    loop = field_at(d, "loop")
    temps = [number(field_at(h, "temperature_c")) for h in _list(field_at(d, "bus", "health"))]
    volts = [number(field_at(h, "input_voltage_v")) for h in _list(field_at(d, "bus", "health"))]
    t_max = max((t for t in temps if t is not None), default=None)
    v_min = min((v for v in volts if v is not None), default=None)
    last_error = field_at(d, "bus", "last_error")
    return [
        f"diag   age {fmt(age, '.1f')} s  rate {fmt(field_at(d, 'rate_hz'), '.0f')} Hz"
        f"  ticks {fmt(field_at(loop, 'ticks'), '.0f')}",
        f"loop   period p50 {fmt_ms(field_at(loop, 'period_s', 'p50'))} p99 {fmt_ms(field_at(loop, 'period_s', 'p99'))}"
        f" ms  lateness p50 {fmt_ms(field_at(loop, 'lateness_s', 'p50'))}"
        f" p99 {fmt_ms(field_at(loop, 'lateness_s', 'p99'))} ms",
        f"       overruns {fmt(field_at(loop, 'overruns'), '.0f')}"
        f"  skipped {fmt(field_at(loop, 'skipped_deadlines'), '.0f')}"
        f"  policy step p50 {fmt_ms(field_at(loop, 'policy_s', 'p50'))}"
        f" p99 {fmt_ms(field_at(loop, 'policy_s', 'p99'))} ms",
        f"bus    errors {fmt(bus_errors(d), '.0f')}  retries {fmt(field_at(d, 'bus', 'counters', 'retries'), '.0f')}"
        f"  read timeouts {fmt(field_at(d, 'bus', 'read_timeouts'), '.0f')}"
        f"  write errors {fmt(field_at(d, 'bus', 'write_errors'), '.0f')}"
        + (f"  last: {last_error}" if isinstance(last_error, str) and last_error else ""),
        f"motors max {fmt(t_max, '.0f')} C  min {fmt(v_min, '.1f')} V",
        f"imu    {fmt(field_at(d, 'imu', 'rate_hz'), '.1f')} Hz"
        f"  bad checksums {fmt(field_at(d, 'imu', 'bad_checksums'), '.0f')}",
    ]


def _list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else []


def footer_lines(snap: Snapshot, *, ansi: bool = False) -> list[str]:
    lines = [
        f"{topic + ' ':<7}{count} received  {fmt(rate, '.1f')} Hz"
        for topic, (count, rate) in sorted(snap.others.items())
    ]
    text = f"malformed {snap.malformed}  dropped {snap.dropped}"
    if snap.malformed or snap.dropped:
        text = _highlight(text, YELLOW, ansi)
    if snap.last_malformed:
        text += f"  last: {snap.last_malformed}"
    lines.append(text)
    return lines


def view_lines(snap: Snapshot, *, ansi: bool = False) -> list[str]:
    """The whole live view, top to bottom."""
    return [
        f"goat/{snap.robot_id}   (Ctrl-C to quit)",
        *state_lines(snap, ansi=ansi),
        *diag_lines(snap),
        *footer_lines(snap, ansi=ansi),
    ]


def summary_line(snap: Snapshot) -> str:
    """One line for a non-terminal stdout (a log file, a pipe): the key figures, no escape codes."""
    s, d = snap.state, snap.diag
    parts = [f"goat/{snap.robot_id}"]
    silent = silence_line(snap)
    if silent is not None:
        parts.append(silent)
    if s is not None:
        lin = vector(field_at(s, "lin_vel"))
        ang = vector(field_at(s, "ang_vel"))
        found = faults(s)
        parts.append(
            f"state {fmt(snap.state_rate_hz, '.1f')} Hz seq {fmt(field_at(s, 'seq'), '.0f')}"
            f" W {fmt(field_at(s, 'width'))} m cmd {fmt(field_at(s, 'cmd', 'lin'), '.2f')}"
            f"/{fmt(field_at(s, 'cmd', 'yaw'), '.2f')} vx {fmt(None if lin is None else lin[0], '+.3f')}"
            f" yaw_rate {fmt(None if ang is None else ang[2], '+.3f')}"
            f" tilt {fmt(tilt_deg(field_at(s, 'gravity')), '.1f')} deg"
            f" faults {','.join(found) if found else 'none'}"
        )
    if d is not None:
        loop = field_at(d, "loop")
        parts.append(
            f"loop p99 {fmt_ms(field_at(loop, 'period_s', 'p99'))} ms"
            f" late p99 {fmt_ms(field_at(loop, 'lateness_s', 'p99'))} ms"
            f" overruns {fmt(field_at(loop, 'overruns'), '.0f')} bus errors {fmt(bus_errors(d), '.0f')}"
            f" imu {fmt(field_at(d, 'imu', 'rate_hz'), '.0f')} Hz"
            f" policy p50 {fmt_ms(field_at(loop, 'policy_s', 'p50'))} ms"
        )
    parts.append(f"malformed {snap.malformed} dropped {snap.dropped}")
    return " | ".join(parts)
