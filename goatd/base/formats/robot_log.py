"""The robot log: what ``goatd record`` and the simulator's dataset generator (``goatd data``) both write.

Layout
------
JSON Lines, UTF-8, one JSON object per line, each line ended by ``\\n``; the file is gzip-compressed when its name
ends in ``.gz`` (the reader recognises gzip by its magic bytes, whatever the name).

Line 1, the header::

    {"schema": "goatd.log/1", "robot_id": "goat1", "started_unix_s": 1718000000.25,
     "source": "goatd record", "meta": {...}}

``robot_id`` is the ``<robot_id>`` of the robot's key space ``goat/<robot_id>/...``; ``source`` names the
writer (``"goatd record"``, ``"goatd data"``); ``meta`` is free-form (scenario, seed, config, ...).

Every further line, one record::

    {"topic": "sensors", "t": 1718000000.3, "data": {...}}

``topic`` is the key suffix after ``goat/<robot_id>/`` (``"sensors"``, ``"state"``, ``"diag"``, ``"cmd/vel"``,
``"cmd/morph"``, ...); topics beginning with ``_`` are reserved for the format. ``t`` is the sender's timestamp in
Unix seconds.

The last line, the footer::

    {"topic": "_end", "t": 1718000100.0, "data": {"records": 12345, "dropped": {"sensors": 2}}}

``records`` counts the record lines; ``dropped`` counts, per topic, records the writer was told it lost (a full
queue, a late sample): nothing is lost silently. A file without a footer was cut short (power loss, a crash): the
reader returns every complete line and says so (:attr:`RobotLog.truncated`); a torn last line is skipped and
counted (:attr:`RobotLog.torn_lines`).

Encoding
--------
Compact (no spaces), keys of ``data`` and ``meta`` sorted at every level, floats in Python's shortest round-trip
form, non-ASCII text as UTF-8: the same data always gives the same bytes (gzip files carry no name and no mtime).

**Non-finite numbers.** JSON has no NaN or infinity, and a faulty sensor can produce both. Inside ``data`` and
``meta``, NaN, +inf and -inf are written as ``null`` ("no valid value"): a sensor going bad must not stop the
recording. The reader returns them as ``None``; :func:`goatd.base.formats.sensors.sensors_arrays` turns them
back into NaN (the sign of an infinity is not kept). A record's ``t`` and the header's ``started_unix_s`` must be
finite: the writer raises :class:`~goatd.base.formats.FormatError`, since a record that cannot be placed in time is
useless.

Checked topics
--------------
The container holds any topic's ``data`` as a JSON object. Records of a topic with a schema of its own
(:data:`TOPIC_CHECKS`: the "sensors" topic, :mod:`goatd.base.formats.sensors`, schema ``goatd.sensors/1``) are
checked by the writer before they are written and by the reader again, naming the line and the field, so that a
log never holds a record training cannot read.
"""

from __future__ import annotations

import contextlib
import gzip
import os
import time
import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, Self

from goatd.base import jsonsafe
from goatd.base.formats import FormatError, is_finite_number
from goatd.base.formats.sensors import SENSORS_TOPIC, sensors_problem

SCHEMA: Final = "goatd.log/1"
END_TOPIC: Final = "_end"

TOPIC_CHECKS: Final[Mapping[str, Callable[[Any], str | None]]] = {SENSORS_TOPIC: sensors_problem}
"""The topics whose records are checked on writing and reading, each with its check: what is wrong, or None."""

_GZIP_MAGIC: Final = b"\x1f\x8b"
_READ_CHUNK_BYTES: Final = 1 << 20

PathArg = str | os.PathLike[str]


# --- what the reader returns --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LogHeader:
    schema: str
    robot_id: str
    started_unix_s: float
    source: str
    meta: dict[str, Any]


@dataclass(frozen=True, slots=True)
class LogFooter:
    t: float
    records: int
    dropped: dict[str, int]
    """Records lost before they reached the file, per topic."""


@dataclass(frozen=True, slots=True)
class Record:
    topic: str
    t: float
    """Sender's timestamp, Unix seconds."""
    data: dict[str, Any]
    line: int = 0
    """1-based line of the file it was read from; 0 when it was not read from a file."""


@dataclass(frozen=True, slots=True)
class RobotLog:
    path: str
    header: LogHeader
    footer: LogFooter | None
    """None when the file was cut short."""
    torn_lines: int
    """Unreadable last lines skipped (a write cut in the middle of a line)."""
    _records: tuple[Record, ...]
    _by_topic: dict[str, list[Record]] = field(repr=False)

    @property
    def truncated(self) -> bool:
        """True when the footer is missing: the recording did not end cleanly and its tail may be lost."""
        return self.footer is None

    @property
    def dropped(self) -> dict[str, int]:
        """Records the writer reported lost, per topic (empty when unknown, i.e. when truncated)."""
        return {} if self.footer is None else dict(self.footer.dropped)

    def topics(self) -> tuple[str, ...]:
        """The topics present, in order of first appearance."""
        return tuple(self._by_topic)

    def records(self, topic: str | None = None) -> list[Record]:
        """The records of one topic in file order, or all records in file order when ``topic`` is None."""
        if topic is None:
            return list(self._records)
        return list(self._by_topic.get(topic, ()))

    def __len__(self) -> int:
        return len(self._records)


# --- encoding -----------------------------------------------------------------------------------------------


def _dumps(value: Any) -> str:
    return jsonsafe.dumps(value, sort_keys=True)


def encode_data(path: PathArg, what: str, value: Any) -> Any:
    try:
        return jsonsafe.plain(value)
    except jsonsafe.NotJsonError as exc:
        raise FormatError(path, None, f"{what}{exc.where}: {exc.reason}") from None


# --- writing ------------------------------------------------------------------------------------------------


def checked_record(path: PathArg, topic: str, t: float, data: Mapping[str, Any]) -> Any:
    """A record's ``data`` as it is written (JSON-ready, non-finite numbers None), after every check a writer
    makes: the topic, a finite ``t``, a mapping, and the topic's own schema (:data:`TOPIC_CHECKS`)."""
    check_topic(path, topic)
    if not is_finite_number(t):
        raise FormatError(path, None, f"record on {topic!r}: t must be a finite number, got {t!r}")
    if not isinstance(data, Mapping):
        raise FormatError(path, None, f"record on {topic!r}: data must be a mapping")
    encoded = encode_data(path, f"{topic} data", data)
    check = TOPIC_CHECKS.get(topic)
    problem = None if check is None else check(encoded)
    if problem is not None:
        raise FormatError(path, None, problem)
    return encoded


def check_drop(path: PathArg, topic: str, n: Any) -> None:
    """What a writer's ``count_drop`` accepts: a topic and a count >= 1."""
    check_topic(path, topic)
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise FormatError(path, None, f"count_drop: n must be an integer >= 1, got {n!r}")


def check_topic(path: PathArg, topic: Any) -> str:
    if not isinstance(topic, str) or not topic or topic.startswith(("_", "/")) or topic.endswith("/"):
        raise FormatError(
            path, None, f"topic must be a non-empty key suffix not starting with '_' or '/', got {topic!r}"
        )
    return topic


class LogWriter(ABC):
    """What every robot-log writer does, whatever its container: checks, counts, the flush policy and the footer's
    figures. A writer subclass puts bytes in its file through four hooks: :meth:`_start` (the header, on the open
    ``_raw`` file), :meth:`_write_record`, :meth:`_push` (everything so far to the operating system) and
    :meth:`_finish` (the footer).

    The header is on disk as soon as the writer exists. Records are flushed to the operating system every
    ``flush_every_records`` records or, on the next write, once ``flush_interval_s`` has passed, and then
    ``os.fsync``-ed when ``fsync`` is true, so that a power loss costs at most about that much; :meth:`flush` does
    it on demand (a daemon with quiet topics may call it from a timer). An existing file is refused
    (:class:`FileExistsError`) unless ``overwrite``. Not thread-safe: one writer, one thread. Use it as a context
    manager, or call :meth:`close` to write the footer.
    """

    def __init__(
        self,
        path: PathArg,
        *,
        robot_id: str,
        source: str,
        meta: Mapping[str, Any],
        started_unix_s: float | None = None,
        flush_every_records: int = 100,
        flush_interval_s: float = 1.0,
        fsync: bool = True,
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        if not isinstance(robot_id, str) or not robot_id or "/" in robot_id:
            raise FormatError(path, None, f"robot_id must be a non-empty string without '/', got {robot_id!r}")
        if not isinstance(source, str):
            raise FormatError(path, None, f"source must be a string, got {source!r}")
        if not isinstance(meta, Mapping):
            raise FormatError(path, None, f"meta must be a mapping, got {type(meta).__name__}")
        started = time.time() if started_unix_s is None else started_unix_s
        if not is_finite_number(started):
            raise FormatError(path, None, f"started_unix_s must be a finite number, got {started!r}")
        if flush_every_records < 1 or not flush_interval_s > 0.0:
            raise FormatError(path, None, "flush_every_records must be >= 1 and flush_interval_s > 0")
        self.robot_id, self.source, self.started_unix_s = robot_id, source, float(started)
        self.meta = encode_data(path, "meta", meta)
        self._flush_every_records = flush_every_records
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._records = 0
        self._dropped: dict[str, int] = {}
        self._since_flush = 0
        self._last_flush_s = time.monotonic()
        self._closed = False
        self._raw: IO[bytes] = open(path, "wb" if overwrite else "xb")  # noqa: SIM115 - closed in close()
        try:
            self._start()
            self.flush()
        except BaseException:
            self._raw.close()
            raise

    @property
    def records_written(self) -> int:
        return self._records

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, topic: str, t: float, data: Mapping[str, Any]) -> None:
        """Append one record. ``data`` may hold numpy values and non-finite floats (written as null)."""
        self._check_open("write()")
        encoded = checked_record(self.path, topic, t, data)
        self._write_record(topic, float(t), encoded)
        self._records += 1
        self._wrote()

    def count_drop(self, topic: str, n: int = 1) -> None:
        """Count ``n`` records of ``topic`` lost before they could be written; the footer reports them."""
        self._check_open("count_drop()")
        check_drop(self.path, topic, n)
        self._dropped[topic] = self._dropped.get(topic, 0) + n

    def flush(self) -> None:
        """Push everything written so far to the operating system (and to the disk when ``fsync``)."""
        self._push()
        if self._fsync:
            os.fsync(self._raw.fileno())
        self._since_flush = 0
        self._last_flush_s = time.monotonic()

    def close(self, t: float | None = None) -> None:
        """Write the footer (at ``t``, Unix s; now when None) and close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            end_t = time.time() if t is None else t
            if not is_finite_number(end_t):
                raise FormatError(self.path, None, f"footer t must be a finite number, got {end_t!r}")
            self._finish(float(end_t), self._records, dict(sorted(self._dropped.items())))
            self._raw.flush()
            if self._fsync:
                os.fsync(self._raw.fileno())
        finally:
            self._raw.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        # The footer is written even when the recording stopped on an exception: what is in the file is complete
        # and its counts are right, which is all the footer claims.
        self.close()

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise FormatError(self.path, None, f"{what} after close()")

    def _wrote(self) -> None:
        """After each message a subclass wrote: flush when the policy says so."""
        self._since_flush += 1
        if self._since_flush >= self._flush_every_records or (
            time.monotonic() - self._last_flush_s >= self._flush_interval_s
        ):
            self.flush()

    @abstractmethod
    def _start(self) -> None: ...

    @abstractmethod
    def _write_record(self, topic: str, t: float, encoded: Any) -> None: ...

    @abstractmethod
    def _push(self) -> None: ...

    @abstractmethod
    def _finish(self, t: float, records: int, dropped: dict[str, int]) -> None: ...


class RobotLogWriter(LogWriter):
    """Writes one robot log as JSON Lines, gzip-compressed when the name ends in ``.gz`` (see :class:`LogWriter`)."""

    def _start(self) -> None:
        self._out: IO[bytes] | gzip.GzipFile = self._raw
        if self.path.name.endswith(".gz"):
            # No file name and mtime 0 in the gzip header, so equal content gives equal bytes.
            self._out = gzip.GzipFile(filename="", mode="wb", fileobj=self._raw, compresslevel=6, mtime=0)
        header_line = (
            f'{{"schema":{_dumps(SCHEMA)},"robot_id":{_dumps(self.robot_id)},'
            f'"started_unix_s":{_dumps(self.started_unix_s)},"source":{_dumps(self.source)},'
            f'"meta":{_dumps(self.meta)}}}\n'
        )
        self._out.write(header_line.encode("utf-8"))

    def _write_record(self, topic: str, t: float, encoded: Any) -> None:
        line = f'{{"topic":{_dumps(topic)},"t":{_dumps(t)},"data":{_dumps(encoded)}}}\n'
        self._out.write(line.encode("utf-8"))

    def _push(self) -> None:
        self._out.flush()  # a GzipFile's flush ends the deflate block, so the bytes so far can be decoded
        if self._out is not self._raw:
            self._raw.flush()

    def _finish(self, t: float, records: int, dropped: dict[str, int]) -> None:
        footer = {"records": records, "dropped": dropped}
        line = f'{{"topic":{_dumps(END_TOPIC)},"t":{_dumps(t)},"data":{_dumps(footer)}}}\n'
        self._out.write(line.encode("utf-8"))
        if self._out is not self._raw:
            self._out.close()  # writes the gzip trailer; leaves the raw file open


# --- reading ------------------------------------------------------------------------------------------------


def _iter_bytes(path: PathArg) -> Iterator[bytes]:
    """The file's decoded bytes in chunks; a gzip stream cut short or corrupt at its end yields what it can."""
    with open(path, "rb") as f:
        first = f.read(_READ_CHUNK_BYTES)
        if not first.startswith(_GZIP_MAGIC):
            chunk = first
            while chunk:
                yield chunk
                chunk = f.read(_READ_CHUNK_BYTES)
            return
        decoder = zlib.decompressobj(wbits=31)
        chunk = first
        while chunk:
            pending = chunk
            while pending:
                out, valid = _decompress_salvaging(decoder, pending)
                yield out
                if not valid:
                    # Garbage where the stream should go on: what a power loss can leave at a file's end.
                    return
                if not decoder.eof:
                    break
                # Concatenated gzip members are one stream (gzip(1) semantics).
                pending = decoder.unused_data
                decoder = zlib.decompressobj(wbits=31)
            chunk = f.read(_READ_CHUNK_BYTES)
        try:
            yield decoder.flush()
        except zlib.error:
            return


def _decompress_salvaging(decoder: Any, data: bytes) -> tuple[bytes, bool]:
    """Decompress ``data``; at invalid input, everything that decodes before it, and False."""
    backup = decoder.copy()
    try:
        return decoder.decompress(data), True
    except zlib.error:
        pass
    # The error path only: narrow down to the first bad byte, so that the good data sharing its chunk is kept.
    out: list[bytes] = []
    step = 4096
    start = 0
    while start < len(data):
        piece = data[start : start + step]
        trial = backup.copy()
        try:
            out.append(trial.decompress(piece))
        except zlib.error:
            if step == 1:
                break
            step = 1
            continue
        backup = trial
        start += len(piece)
    with contextlib.suppress(zlib.error):
        out.append(backup.flush())
    return b"".join(out), False


def _iter_lines(path: PathArg) -> Iterator[tuple[int, bytes, bool]]:
    """(1-based line number, line without its newline, whether a newline ended it)."""
    buffer = b""
    number = 0
    for chunk in _iter_bytes(path):
        buffer += chunk
        *lines, buffer = buffer.split(b"\n")
        for line in lines:
            number += 1
            yield number, line, True
    if buffer:
        yield number + 1, buffer, False


def _header(path: PathArg, raw: bytes, terminated: bool) -> LogHeader:
    try:
        obj = jsonsafe.loads(raw)
    except ValueError:
        why = "is cut short" if not terminated else "is not JSON"
        raise FormatError(path, 1, f"not a goatd log: the header line {why}") from None
    if not isinstance(obj, dict):
        raise FormatError(path, 1, "not a goatd log: the header line is not a JSON object")
    schema = obj.get("schema")
    if not isinstance(schema, str) or not schema.startswith("goatd.log/"):
        raise FormatError(path, 1, f"not a goatd log: header field 'schema' is {schema!r}, expected {SCHEMA!r}")
    if schema != SCHEMA:
        raise FormatError(path, 1, f"unsupported goatd log version {schema!r}; this reader knows {SCHEMA!r}")
    robot_id = obj.get("robot_id")
    if not isinstance(robot_id, str) or not robot_id:
        raise FormatError(path, 1, f"header field 'robot_id' must be a non-empty string, got {robot_id!r}")
    started = obj.get("started_unix_s")
    if not is_finite_number(started):
        raise FormatError(path, 1, f"header field 'started_unix_s' must be a finite number, got {started!r}")
    source = obj.get("source")
    if not isinstance(source, str):
        raise FormatError(path, 1, f"header field 'source' must be a string, got {source!r}")
    meta = obj.get("meta")
    if not isinstance(meta, dict):
        raise FormatError(path, 1, f"header field 'meta' must be an object, got {meta!r}")
    return LogHeader(
        schema=schema, robot_id=robot_id, started_unix_s=float(obj["started_unix_s"]), source=source, meta=meta
    )


def _record(path: PathArg, number: int, obj: Any) -> Record:
    if not isinstance(obj, dict):
        raise FormatError(path, number, "a record must be a JSON object")
    topic = obj.get("topic")
    if not isinstance(topic, str) or not topic:
        raise FormatError(path, number, f"record field 'topic' must be a non-empty string, got {topic!r}")
    t = obj.get("t")
    if not is_finite_number(t):
        raise FormatError(path, number, f"record field 't' must be a finite number, got {t!r}")
    data = obj.get("data")
    if not isinstance(data, dict):
        raise FormatError(path, number, f"record field 'data' must be an object, got {data!r}")
    return Record(topic=topic, t=float(obj["t"]), data=data, line=number)


def _footer(path: PathArg, record: Record) -> LogFooter:
    count = record.data.get("records")
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise FormatError(path, record.line, f"footer field 'records' must be an integer >= 0, got {count!r}")
    dropped = record.data.get("dropped")
    if not isinstance(dropped, dict) or not all(
        isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in dropped.values()
    ):
        raise FormatError(path, record.line, f"footer field 'dropped' must map topics to counts, got {dropped!r}")
    return LogFooter(t=record.t, records=count, dropped=dict(dropped))


def read_robot_log(path: PathArg) -> RobotLog:
    """Read a whole robot log (plain, gzip, or MCAP: :func:`goatd.base.formats.mcap_log.read_mcap_log`).

    A missing footer is not an error: the result says ``truncated``. An unreadable *last* line (cut in the
    middle) is skipped and counted in ``torn_lines``. Anything else wrong raises :class:`FormatError` naming the
    path and the line: a first line that is not a goatd log header, an unreadable line before the last, a record
    missing a field, an invalid "sensors" record, a reserved topic, lines after the footer, or a footer whose
    record count disagrees with the file.
    """
    # Here, not at the top: mcap_log builds on this module's records.
    from goatd.base.formats.mcap_log import is_mcap, read_mcap_log  # noqa: PLC0415

    if is_mcap(path):
        return read_mcap_log(path)
    lines = _iter_lines(path)
    first = next(lines, None)
    if first is None:
        raise FormatError(path, 1, "not a goatd log: the file is empty")
    header = _header(path, first[1], first[2])
    records: list[Record] = []
    by_topic: dict[str, list[Record]] = {}
    footer: LogFooter | None = None
    torn = 0
    # One line of lookahead: only the last line may be torn, any other unreadable line is corruption.
    current = next(lines, None)
    while current is not None:
        number, raw, _ = current
        following = next(lines, None)
        if footer is not None:
            raise FormatError(path, number, "data after the footer")
        try:
            obj = jsonsafe.loads(raw)
        except ValueError:
            if following is None:
                torn += 1
                break
            raise FormatError(path, number, "line is not JSON") from None
        record = _record(path, number, obj)
        if record.topic == END_TOPIC:
            footer = _footer(path, record)
            if footer.records != len(records):
                raise FormatError(
                    path, number, f"the footer counts {footer.records} records, the file holds {len(records)}"
                )
        elif record.topic.startswith("_"):
            raise FormatError(path, number, f"topic {record.topic!r} is reserved")
        else:
            check = TOPIC_CHECKS.get(record.topic)
            problem = None if check is None else check(record.data)
            if problem is not None:
                raise FormatError(path, number, problem)
            records.append(record)
            by_topic.setdefault(record.topic, []).append(record)
        current = following
    return RobotLog(
        path=str(path),
        header=header,
        footer=footer,
        torn_lines=torn,
        _records=tuple(records),
        _by_topic=by_topic,
    )
