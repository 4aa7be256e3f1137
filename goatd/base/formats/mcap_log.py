"""The robot log as MCAP (``goatd record --out run.mcap``): goatd's JSON topics and their ROS 2 messages in the
one file Foxglove, PlotJuggler and ``ros2 bag`` (rosbag2_storage_mcap) open, and training reads back.

Layout
------
* profile ``ros2``; chunked, zstd-compressed, indexed (the mcap library's defaults);
* goatd's topics, each on a channel named ``<json_prefix><topic>`` (``goatd record``: ``/goat_01/goatd/state``,
  the name the bridge gives the same topic in Foxglove, so one layout serves both), message encoding ``json``
  without a schema: the record's ``data``, encoded as the JSON Lines log encodes it (compact, keys sorted, non-finite
  numbers ``null``). A message's log time is the record's ``t`` (the sender's Unix time), in ns;
* ROS 2 channels (``/goat_01/odom``...), schema encoding ``ros2msg``, message encoding ``cdr``, added by the writer's
  caller (:meth:`McapLogWriter.write_ros`);
* metadata ``goatd.header`` (``schema`` goatd.log/1, ``robot_id``, ``started_unix_s``, ``source``, ``meta`` as JSON,
  ``json_prefix``) first, and ``goatd.footer`` (``records``: goatd records written, ``dropped``: per topic, JSON)
  at close.

What :mod:`goatd.base.formats.robot_log` promises holds here too: the header is on disk at once; records are
flushed (the chunk in progress finished) and fsync-ed every ``flush_every_records`` records or ``flush_interval_s``,
so a power loss costs at most that much; a file without its footer reads back as truncated, with every complete
chunk; "sensors" records are checked on writing and reading.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, Self

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from goatd.base import jsonsafe
from goatd.base.formats import FormatError, is_finite_number
from goatd.base.formats.robot_log import (
    SCHEMA,
    TOPIC_CHECKS,
    LogFooter,
    LogHeader,
    PathArg,
    Record,
    RobotLog,
    check_topic,
    encode_data,
)

MAGIC: Final = b"\x89MCAP0\r\n"
HEADER_METADATA: Final = "goatd.header"
FOOTER_METADATA: Final = "goatd.footer"
KEY_PREFIX: Final = "goat/"


def is_mcap(path: PathArg) -> bool:
    """Whether the file begins with MCAP's magic bytes (whatever its name)."""
    with open(path, "rb") as f:
        return f.read(len(MAGIC)) == MAGIC


class McapLogWriter:
    """Writes one MCAP robot log; the same interface as :class:`~goatd.base.formats.robot_log.RobotLogWriter`
    (``write``, ``count_drop``, ``flush``, ``close``), plus :meth:`write_ros`. Not thread-safe."""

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
        json_prefix: str | None = None,
    ) -> None:
        """``json_prefix``: what goatd's topics' channel names begin with (default ``goat/<robot_id>/``, the keys)."""
        self.path = Path(path)
        if not isinstance(robot_id, str) or not robot_id or "/" in robot_id:
            raise FormatError(path, None, f"robot_id must be a non-empty string without '/', got {robot_id!r}")
        if not isinstance(meta, Mapping):
            raise FormatError(path, None, f"meta must be a mapping, got {type(meta).__name__}")
        started = time.time() if started_unix_s is None else started_unix_s
        if not is_finite_number(started):
            raise FormatError(path, None, f"started_unix_s must be a finite number, got {started!r}")
        self.robot_id = robot_id
        self.json_prefix = f"{KEY_PREFIX}{robot_id}/" if json_prefix is None else json_prefix
        self._flush_every_records, self._flush_interval_s, self._fsync = flush_every_records, flush_interval_s, fsync
        self._records = 0
        self._dropped: dict[str, int] = {}
        self._since_flush = 0
        self._last_flush_s = time.monotonic()
        self._closed = False
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._raw: IO[bytes] = open(path, "wb" if overwrite else "xb")  # noqa: SIM115 - closed in close()
        try:
            self._mcap = Writer(self._raw)
            self._mcap.start(profile="ros2", library="goatd record")
            self._mcap.add_metadata(
                HEADER_METADATA,
                {
                    "schema": SCHEMA,
                    "robot_id": robot_id,
                    "started_unix_s": repr(float(started)),
                    "source": str(source),
                    "meta": jsonsafe.dumps(encode_data(path, "meta", meta), sort_keys=True),
                    "json_prefix": self.json_prefix,
                },
            )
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
        """One goatd record on the JSON channel of ``topic``."""
        self._check_open("write()")
        check_topic(self.path, topic)
        if not is_finite_number(t):
            raise FormatError(self.path, None, f"record on {topic!r}: t must be a finite number, got {t!r}")
        if not isinstance(data, Mapping):
            raise FormatError(self.path, None, f"record on {topic!r}: data must be a mapping")
        encoded = encode_data(self.path, f"{topic} data", data)
        check = TOPIC_CHECKS.get(topic)
        problem = None if check is None else check(encoded)
        if problem is not None:
            raise FormatError(self.path, None, problem)
        channel = self._channel(f"{self.json_prefix}{topic}", "json", None)
        self._add(channel, t, jsonsafe.dumps(encoded, sort_keys=True).encode())
        self._records += 1
        self._maybe_flush()

    def write_ros(self, topic: str, typename: str, schema_text: str, t: float, cdr: bytes) -> None:
        """One ROS 2 message (CDR) on the channel of ``topic`` (a ROS name, ``/goat_01/odom``), type
        ``typename`` (``nav_msgs/msg/Odometry``) whose ``ros2msg`` definition is ``schema_text``."""
        self._check_open("write_ros()")
        if not topic.startswith("/"):
            raise FormatError(self.path, None, f"ROS topic must be absolute, got {topic!r}")
        channel = self._channel(topic, "cdr", (typename, schema_text))
        self._add(channel, t, cdr)
        self._maybe_flush()

    def count_drop(self, topic: str, n: int = 1) -> None:
        self._check_open("count_drop()")
        check_topic(self.path, topic)
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise FormatError(self.path, None, f"count_drop: n must be an integer >= 1, got {n!r}")
        self._dropped[topic] = self._dropped.get(topic, 0) + n

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the operating system (and the disk when ``fsync``)."""
        self._mcap.flush()  # type: ignore[no-untyped-call]
        if self._fsync:
            os.fsync(self._raw.fileno())
        self._since_flush = 0
        self._last_flush_s = time.monotonic()

    def close(self, t: float | None = None) -> None:
        """The footer metadata, MCAP's summary and footer, and close. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            end_t = time.time() if t is None else t
            footer = {"records": str(self._records), "dropped": json.dumps(dict(sorted(self._dropped.items()))),
                      "t": repr(float(end_t))}  # fmt: skip
            self._mcap.add_metadata(FOOTER_METADATA, footer)
            self._mcap.finish()  # type: ignore[no-untyped-call]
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
        self.close()

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise FormatError(self.path, None, f"{what} after close()")

    def _channel(self, topic: str, encoding: str, schema: tuple[str, str] | None) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = 0
            if schema is not None:
                schema_id = self._schemas.get(schema[0], 0)
                if not schema_id:
                    schema_id = self._mcap.register_schema(schema[0], "ros2msg", schema[1].encode())
                    self._schemas[schema[0]] = schema_id
            channel = self._mcap.register_channel(topic, encoding, schema_id)
            self._channels[topic] = channel
        return channel

    def _add(self, channel: int, t: float, data: bytes) -> None:
        sequence = self._sequence.get(channel, 0)
        self._sequence[channel] = sequence + 1
        t_ns = int(t * 1e9)
        self._mcap.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=sequence)

    def _maybe_flush(self) -> None:
        self._since_flush += 1
        if self._since_flush >= self._flush_every_records or (
            time.monotonic() - self._last_flush_s >= self._flush_interval_s
        ):
            self.flush()


def read_mcap_log(path: PathArg) -> RobotLog:
    """The goatd records of an MCAP robot log (its JSON channels under the header's ``json_prefix``), as
    :func:`~goatd.base.formats.robot_log.read_robot_log` returns a JSON Lines log's; ROS channels are not goatd
    records and are left out. A file cut short reads as ``truncated`` with every complete record before the cut.
    ``Record.line`` is the message's place in the file (1-based, over every channel)."""
    header: LogHeader | None = None
    footer: LogFooter | None = None
    channels: dict[int, Channel] = {}
    records: list[Record] = []
    by_topic: dict[str, list[Record]] = {}
    prefix = ""
    number = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Metadata) and record.name == HEADER_METADATA:
                    header = _header(path, record.metadata)
                    prefix = record.metadata.get("json_prefix") or f"{KEY_PREFIX}{header.robot_id}/"
                elif isinstance(record, Metadata) and record.name == FOOTER_METADATA:
                    footer = _footer(path, record.metadata)
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    number += 1
                    channel = channels.get(record.channel_id)
                    if channel is None or channel.message_encoding != "json" or not prefix:
                        continue
                    if not channel.topic.startswith(prefix):
                        continue
                    topic = channel.topic[len(prefix) :]
                    data = _data(path, number, record.data)
                    check = TOPIC_CHECKS.get(topic)
                    problem = None if check is None else check(data)
                    if problem is not None:
                        raise FormatError(path, number, problem)
                    rec = Record(topic=topic, t=record.log_time / 1e9, data=data, line=number)
                    records.append(rec)
                    by_topic.setdefault(topic, []).append(rec)
        except (McapError, EOFError, ValueError) as exc:
            if header is None:
                raise FormatError(path, None, f"not a goatd MCAP log: {exc}") from None
            footer = None  # cut short: what was read stands, the footer (if any came) does not
    if header is None:
        raise FormatError(path, None, f"not a goatd MCAP log: no {HEADER_METADATA} metadata")
    if footer is not None and footer.records != len(records):
        raise FormatError(path, None, f"the footer counts {footer.records} records, the file holds {len(records)}")
    return RobotLog(path=str(path), header=header, footer=footer, torn_lines=0, _records=tuple(records),
                    _by_topic=by_topic)  # fmt: skip


def _header(path: PathArg, fields: Mapping[str, str]) -> LogHeader:
    try:
        if fields["schema"] != SCHEMA:
            raise FormatError(path, None, f"schema {fields['schema']!r}, expected {SCHEMA!r}")
        meta = jsonsafe.loads(fields["meta"])
        return LogHeader(schema=SCHEMA, robot_id=fields["robot_id"], started_unix_s=float(fields["started_unix_s"]),
                         source=fields["source"], meta=meta if isinstance(meta, dict) else {})  # fmt: skip
    except (KeyError, ValueError) as exc:
        raise FormatError(path, None, f"bad {HEADER_METADATA} metadata: {exc}") from None


def _footer(path: PathArg, fields: Mapping[str, str]) -> LogFooter:
    try:
        dropped = jsonsafe.loads(fields["dropped"])
        return LogFooter(t=float(fields["t"]), records=int(fields["records"]), dropped=dict(dropped))
    except (KeyError, ValueError, TypeError) as exc:
        raise FormatError(path, None, f"bad {FOOTER_METADATA} metadata: {exc}") from None


def _data(path: PathArg, number: int, raw: bytes) -> dict[str, Any]:
    try:
        data = jsonsafe.loads(raw)
    except (UnicodeDecodeError, ValueError):
        raise FormatError(path, number, "message is not JSON") from None
    if not isinstance(data, dict):
        raise FormatError(path, number, "message is not a JSON object")
    return data
