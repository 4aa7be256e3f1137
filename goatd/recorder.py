"""Recording the robot's Zenoh topics into a robot log (goatd.base.formats.robot_log), for ``goatd record``.

Zenoh runs subscriber callbacks on its own threads, and a robot-log writer (JSON Lines or MCAP) is
not thread-safe. So a callback only copies the payload and its receive time into one bounded queue; a single
writer thread parses, writes and flushes. When the queue is full (the disk or the writer cannot keep up) the
sample is counted as dropped for its topic rather than blocking zenoh's thread: nothing is lost silently, the
footer and the summary list every drop. Each topic may fill only its share of the queue, so a flood on one (a
peer fuzzing ``cmd/vel``) is dropped on that topic and cannot crowd out the robot's ``state`` and ``sensors``.
"""

from __future__ import annotations

import json
import math
import queue
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any, Final

from goatd.base.errors import GoatdError
from goatd.base.formats import FormatError
from goatd.base.formats.mcap_log import McapLogWriter
from goatd.base.formats.robot_log import LogWriter
from goatd.ros.topics import TYPE_OF, Translator
from goatd.zenoh_session import key

QUEUE_SIZE: Final = 10_000
WARNINGS_PER_TOPIC: Final = 10
"""Warnings printed per topic for bad messages; a publisher gone wrong must not flood stderr."""

_WILDCARDS: Final = frozenset("*$?#")
_STOP: Final = object()


class RecordError(GoatdError):
    """The recording cannot be set up as asked (bad topics, a recorder used twice)."""


def parse_topics(text: str) -> tuple[str, ...]:
    """Comma-separated key suffixes, in order, without duplicates; each must name one key, no wildcards."""
    topics: list[str] = []
    for raw in text.split(","):
        topic = raw.strip()
        if not topic:
            continue
        if topic.startswith(("_", "/")) or topic.endswith("/") or "//" in topic or _WILDCARDS & set(topic):
            raise RecordError(
                f"topic {topic!r}: expected a key suffix like 'state' or 'cmd/vel' (no wildcards, "
                "not starting with '_' or '/')"
            )
        if topic not in topics:
            topics.append(topic)
    if not topics:
        raise RecordError("no topics to record")
    return tuple(topics)


def _timestamp(data: dict[str, Any], received_s: float) -> float:
    t = data.get("t")
    if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t):
        return float(t)
    return received_s


class Recorder:
    """Subscribes ``goat/<robot_id>/<topic>`` for each topic and writes every message to ``writer``.

    :meth:`start` declares the subscribers and starts the writer thread; :meth:`stop` undeclares them, drains
    the queue, writes the footer and closes the writer. The session stays the caller's to close.
    """

    def __init__(
        self,
        session: Any,
        robot_id: str,
        topics: Sequence[str],
        writer: LogWriter,
        *,
        queue_size: int = QUEUE_SIZE,
        flush_interval_s: float = 1.0,
        ros: Translator | None = None,
    ) -> None:
        """``ros``: with an MCAP ``writer``, also write each sample's ROS 2 messages (goatd.ros.topics) beside it."""
        self._session = session
        self._robot_id = robot_id
        self.topics = tuple(topics)
        self._writer = writer
        self._ros = ros if isinstance(writer, McapLogWriter) else None
        self.ros_messages = 0
        self.ros_errors = 0
        """Samples written whose ROS messages could not be made (a bug in a conversion; the sample stays)."""
        self._flush_interval_s = flush_interval_s
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        # Guards _accepting and _full_drops: a callback that passed the check has its sample queued before the
        # stop sentinel, so the drain in stop() sees it.
        self._lock = threading.Lock()
        self._accepting = False
        self._full_drops: dict[str, int] = {}
        self._share = max(1, queue_size // max(1, len(self.topics)))
        """The most samples of one topic the queue holds at a time."""
        self._queued: dict[str, int] = dict.fromkeys(self.topics, 0)
        self.records: dict[str, int] = dict.fromkeys(self.topics, 0)
        self.dropped: dict[str, int] = {}
        self._warnings: dict[str, int] = {}
        self._subscribers: list[Any] = []
        self._thread: threading.Thread | None = None
        self._stopped = False
        self.error: BaseException | None = None
        """An unexpected failure of the writer thread (a full disk); the recording stopped there."""

    def start(self) -> None:
        if self._thread is not None:
            raise RecordError("a Recorder records once")
        self._thread = threading.Thread(target=self._run, name="goatd-record-writer", daemon=True)
        self._thread.start()
        with self._lock:
            self._accepting = True
        for topic in self.topics:
            self._subscribers.append(self._session.declare_subscriber(key(self._robot_id, topic), self._handler(topic)))

    def _handler(self, topic: str) -> Any:
        def on_sample(sample: Any) -> None:
            received_s = time.time()
            payload = bytes(sample.payload.to_bytes())
            with self._lock:
                if not self._accepting:
                    return  # after the end of the recording: outside it, not lost from it
                if self._queued[topic] >= self._share:
                    self._full_drops[topic] = self._full_drops.get(topic, 0) + 1
                    return
                try:
                    self._queue.put_nowait((topic, received_s, payload))
                except queue.Full:
                    self._full_drops[topic] = self._full_drops.get(topic, 0) + 1
                    return
                self._queued[topic] += 1

        return on_sample

    def alive(self) -> bool:
        """False once the writer thread has stopped on an error (see :attr:`error`)."""
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self._flush_interval_s)
                except queue.Empty:
                    # A quiet spell: the writer flushes on its next write only, so push what it holds now.
                    self._writer.flush()
                    continue
                if item is _STOP:
                    return
                with self._lock:
                    self._queued[item[0]] -= 1
                self._write(*item)
        except BaseException as exc:  # reported by stop(); the daemon thread must not die unseen
            self.error = exc

    def _write(self, topic: str, received_s: float, payload: bytes) -> None:
        try:
            data = json.loads(payload)
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            # RecursionError: JSON nested past the interpreter's limit (a fuzzer's "[[[[..."); it would otherwise
            # end the writer thread, and the recording with it.
            self._drop(topic, f"not JSON ({type(exc).__name__}: {str(exc)[:80]})")
            return
        if not isinstance(data, dict):
            self._drop(topic, f"a JSON {type(data).__name__}, not an object")
            return
        try:
            self._writer.write(topic, _timestamp(data, received_s), data)
        except FormatError as exc:
            # E.g. a "sensors" message that is not goatd.sensors/1: the log's reader would refuse the file.
            self._drop(topic, exc.message)
            return
        self.records[topic] += 1
        if self._ros is not None:
            self._write_ros(topic, _timestamp(data, received_s), data)

    def _write_ros(self, topic: str, t: float, data: dict[str, Any]) -> None:
        assert isinstance(self._writer, McapLogWriter) and self._ros is not None
        ros = self._ros
        try:
            made = [(ros.full_name(name), TYPE_OF[name], ros.types.cdr(msg)) for name, msg in ros.messages(topic, data)]
        except Exception as exc:  # the goatd record is written; its ROS view must not end the recording
            self.ros_errors += 1
            if self.ros_errors <= WARNINGS_PER_TOPIC:
                print(f"goatd record: warning: no ROS messages for a {topic!r} sample: {exc!r}", file=sys.stderr)
            return
        for name, typename, cdr in made:
            try:
                self._writer.write_ros(name, typename, ros.types.schema(typename), t, cdr)
            except FormatError:  # a time MCAP cannot hold: the goatd record was refused for it already
                self.ros_errors += 1
                continue
            self.ros_messages += 1

    def _drop(self, topic: str, why: str) -> None:
        self._writer.count_drop(topic)
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        count = self._warnings.get(topic, 0) + 1
        self._warnings[topic] = count
        if count <= WARNINGS_PER_TOPIC:
            more = "; further warnings for this topic suppressed" if count == WARNINGS_PER_TOPIC else ""
            print(f"goatd record: warning: dropped a message on {topic!r}: {why}{more}", file=sys.stderr, flush=True)

    def stop(self) -> None:
        """Undeclare, drain, write the footer, close the writer. Idempotent; re-raises a writer-thread failure."""
        if self._stopped:
            return
        self._stopped = True
        try:
            for subscriber in self._subscribers:
                subscriber.undeclare()
            self._subscribers.clear()
            with self._lock:
                self._accepting = False
            if self._thread is not None:
                # A full queue makes room as the writer thread drains it, unless that thread died: then stop waiting.
                while self._thread.is_alive():
                    try:
                        self._queue.put(_STOP, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                self._thread.join()
            # Nothing is queued after the sentinel (see _lock); a writer thread that died leaves samples behind,
            # and they are counted as lost.
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is not _STOP:
                    if self.error is None:
                        self._write(*item)
                    else:
                        self._count_lost(item[0], 1)
            with self._lock:
                full = dict(self._full_drops)
            for topic, n in full.items():
                self._count_lost(topic, n)
        finally:
            self._writer.close()
        if self.error is not None:
            raise RecordError(f"recording to {self._writer.path} failed: {self.error}") from self.error

    def _count_lost(self, topic: str, n: int) -> None:
        self._writer.count_drop(topic, n)
        self.dropped[topic] = self.dropped.get(topic, 0) + n

    def summary(self) -> dict[str, Any]:
        """Path, records and drops per topic; with ROS channels (MCAP) their message count and conversion errors."""
        summary: dict[str, Any] = {
            "path": str(self._writer.path),
            "records": dict(self.records),
            "dropped": dict(sorted(self.dropped.items())),
        }
        if self._ros is not None:
            summary |= {"ros_messages": self.ros_messages, "ros_errors": self.ros_errors}
        return summary
