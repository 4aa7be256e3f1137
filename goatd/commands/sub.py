"""``goatd sub [--config FILE]``: the Zenoh telemetry subscriber, a live view of a robot's state and diag.

Subscribes to ``goat/<robot.id>/<topic>`` for each of ``--topics`` (default ``state,diag``; e.g.
``state,diag,sensors,mocap``; the list replaces the default) on a session opened from the config's ``zenoh:``
section. On a terminal it redraws a live view about five times a second (plain ANSI escapes, no curses); when
stdout is not a terminal it prints one summary line per second instead. ``--json`` prints every message received
as one line ``{"topic": "state", "t_rx": <Unix s>, "data": {...}}``, flushed, for jq or a test.

A payload that is not JSON, or a state/diag message without its schema (goatd.state/1, goatd.diag/1), is counted
and reported (the view's footer, or a line on stderr with ``--json``) and otherwise ignored. SIGINT or SIGTERM,
or ``--seconds`` elapsed, undeclares the subscribers, closes the session and exits 0.
"""

from __future__ import annotations

import argparse
import json
import queue
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final, TextIO

from goatd import liveview
from goatd.base import jsonsafe
from goatd.base.errors import GoatdError
from goatd.commands.arguments import CONFIG_HELP, find_config
from goatd.commands.signals import stop_event

if TYPE_CHECKING:
    from goatd.zenoh_session import ZenohSettings

QUEUE_SIZE: Final = 4096
"""Messages waiting for the main thread: ~13 s of state, sensors and diag at 100 Hz. Beyond it they are dropped
(and counted) rather than letting a stalled terminal grow the process without bound."""
MAX_MESSAGE_BYTES: Final = 1 << 20
"""Far more than any goatd message (a state is ~1 kB); a larger payload is refused unparsed."""
RATE_WINDOW_S: Final = 2.0
VIEW_PERIOD_S: Final = 0.2
SUMMARY_PERIOD_S: Final = 1.0
TOPIC_PATTERN: Final = r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*"
SCHEMAS: Final = {"state": "goatd.state/1", "diag": "goatd.diag/1"}

CLEAR_HOME: Final = "\x1b[H\x1b[2J"
HIDE_CURSOR: Final = "\x1b[?25l"
SHOW_CURSOR: Final = "\x1b[?25h"


class SubscribeError(GoatdError):
    """The subscriber cannot start with these arguments (e.g. a topic that is not a key suffix)."""


class Malformed(GoatdError):
    """A received payload that is not the message its topic carries."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help=CONFIG_HELP)
    parser.add_argument("--json", action="store_true", help="one JSON object per message per line, no view")
    parser.add_argument(
        "--topics",
        type=topics,
        default=("state", "diag"),
        help="comma-separated topics under goat/<id>/ (default: state,diag; e.g. state,diag,sensors,mocap)",
    )
    parser.add_argument("--seconds", type=float, help="stop after this many seconds (default: until Ctrl-C)")


def topics(text: str) -> tuple[str, ...]:
    """``state,diag,cmd/vel`` -> ('state', 'diag', 'cmd/vel'): distinct plain key suffixes (no wildcards, which
    would make the reported topic ambiguous)."""
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names or len(set(names)) != len(names) or not all(re.fullmatch(TOPIC_PATTERN, n) for n in names):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated topics like state,diag, got {text!r}")
    return names


# --- messages -----------------------------------------------------------------------------------------------


def parse(topic: str, payload: bytes) -> Any:
    """The payload's JSON value; raises Malformed for anything else (NaN included: the output must stay JSON)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise Malformed(f"{len(payload)} bytes, more than {MAX_MESSAGE_BYTES}")
    try:
        data = jsonsafe.loads(payload)
    except (UnicodeDecodeError, ValueError) as exc:
        raise Malformed(f"not JSON: {exc}") from None
    schema = SCHEMAS.get(topic)
    if schema is not None:
        if not isinstance(data, dict):
            raise Malformed(f"expected a JSON object, found {type(data).__name__}")
        if data.get("schema") != schema:
            raise Malformed(f"expected schema {schema!r}, found {data.get('schema')!r}")
    return data


class Rate:
    """Messages per second over the last RATE_WINDOW_S of reception times."""

    def __init__(self) -> None:
        self.times: deque[float] = deque()

    def add(self, t: float) -> None:
        self.times.append(t)

    def hz(self, now: float) -> float | None:
        while self.times and self.times[0] < now - RATE_WINDOW_S:
            self.times.popleft()
        if not self.times:
            return 0.0  # silent for the whole window
        gaps = len(self.times) - 1
        span = self.times[-1] - self.times[0]
        if gaps == 0 or span <= 0.0:
            return None  # one message is no rate yet
        if now - self.times[-1] > 2.0 * span / gaps:
            # Quiet for over two periods: count the silence too, so that a stopped publisher reads as slowing down
            # rather than as still running at its last rate.
            return gaps / (now - self.times[0])
        return gaps / span


@dataclass
class Inbox:
    """Filled on zenoh's threads, emptied on the main thread: the only thing the two share."""

    items: queue.Queue[tuple[str, float, bytes]] = field(default_factory=lambda: queue.Queue(QUEUE_SIZE))
    dropped: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def callback(self, topic: str) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            # A zenoh thread: stamp, copy and leave; parsing and printing happen on the main thread.
            item = (topic, time.time(), sample.payload.to_bytes())
            try:
                self.items.put_nowait(item)
            except queue.Full:
                with self._lock:  # several zenoh threads may drop at once
                    self.dropped += 1

        return on_sample


@dataclass
class Latest:
    """What the view shows: the newest message of each topic and the counts (main thread only)."""

    state: dict[str, Any] | None = None
    state_rx: float | None = None
    diag: dict[str, Any] | None = None
    diag_rx: float | None = None
    counts: dict[str, int] = field(default_factory=dict)
    rates: dict[str, Rate] = field(default_factory=dict)
    malformed: int = 0
    last_malformed: str | None = None

    def take(self, topic: str, t_rx: float, data: Any) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.rates.setdefault(topic, Rate()).add(t_rx)
        if topic == "state":
            self.state, self.state_rx = data, t_rx
        elif topic == "diag":
            self.diag, self.diag_rx = data, t_rx

    def reject(self, topic: str, why: str) -> None:
        self.malformed += 1
        self.last_malformed = f"{topic}: {why}"[:120]


# --- the command --------------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    from goatd.daemon import config

    if args.seconds is not None and not args.seconds > 0:
        print("goatd sub: --seconds must be positive", file=sys.stderr)
        return 2
    cfg = config.load(find_config(args.config))
    with stop_event() as stop:
        return _watch(args, cfg.robot.id, cfg.zenoh, stop)


def _watch(args: argparse.Namespace, robot_id: str, zenoh: ZenohSettings, stop: threading.Event) -> int:
    """The subscribers and the view until ``stop`` is set or ``--seconds`` have passed."""
    from goatd.zenoh_session import key, observer, open_session

    out = sys.stdout
    ansi = not args.json and out.isatty()
    inbox = Inbox()
    latest = Latest()
    started = time.time()
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    period = VIEW_PERIOD_S if ansi else SUMMARY_PERIOD_S
    next_render = time.monotonic() + (0.0 if ansi else period)

    def snapshot() -> liveview.Snapshot:
        now = time.time()
        return liveview.Snapshot(
            robot_id=robot_id,
            now=now,
            started=started,
            state=latest.state,
            state_rx=latest.state_rx,
            state_rate_hz=latest.rates["state"].hz(now) if "state" in latest.rates else None,
            diag=latest.diag,
            diag_rx=latest.diag_rx,
            others={t: (n, latest.rates[t].hz(now)) for t, n in latest.counts.items() if t not in ("state", "diag")},
            malformed=latest.malformed,
            last_malformed=latest.last_malformed,
            dropped=inbox.dropped,
        )

    session = open_session(observer(zenoh))
    subscribers: list[Any] = []
    try:
        subscribers = [session.declare_subscriber(key(robot_id, t), inbox.callback(t)) for t in args.topics]
        if ansi:
            out.write(HIDE_CURSOR)
        while not stop.is_set():
            now_m = time.monotonic()
            if deadline is not None and now_m >= deadline:
                break
            # Short waits so that a signal or the deadline is noticed within 0.1 s.
            wait = min(0.1, max(0.0, next_render - now_m)) if not args.json else 0.1
            try:
                topic, t_rx, payload = inbox.items.get(timeout=wait)
            except queue.Empty:
                pass
            else:
                _handle(topic, t_rx, payload, latest, out if args.json else None)
            if not args.json and time.monotonic() >= next_render:
                next_render += period * max(1, int((time.monotonic() - next_render) / period) + 1)
                _render(out, snapshot(), ansi)
        if not args.json:
            _render(out, snapshot(), ansi)  # the last figures stay on screen or in the log
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
        session.close()  # type: ignore[no-untyped-call]
        if ansi:
            out.write(SHOW_CURSOR)
            out.flush()
    if args.json:
        received = sum(latest.counts.values())
        print(
            f"goatd sub: {received} message(s), {latest.malformed} malformed, {inbox.dropped} dropped",
            file=sys.stderr,
        )
    return 0


def _handle(topic: str, t_rx: float, payload: bytes, latest: Latest, json_out: TextIO | None) -> None:
    try:
        data = parse(topic, payload)
    except Malformed as exc:
        latest.reject(topic, str(exc))
        if json_out is not None:
            print(f"goatd sub: malformed message on {topic}: {exc}", file=sys.stderr, flush=True)
        return
    latest.take(topic, t_rx, data)
    if json_out is not None:
        # BrokenPipeError (the reader left) propagates to goatd.cli, after the finally above closed the session.
        json_out.write(json.dumps({"topic": topic, "t_rx": t_rx, "data": data}, separators=(",", ":")) + "\n")
        json_out.flush()


def _render(out: TextIO, snap: liveview.Snapshot, ansi: bool) -> None:
    if ansi:
        out.write(CLEAR_HOME + "\n".join(liveview.view_lines(snap, ansi=True)) + "\n")
    else:
        out.write(liveview.summary_line(snap) + "\n")
    out.flush()
