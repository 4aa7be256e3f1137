"""The robot log as MCAP (``goatd record --out run.mcap``): goatd's JSON topics and their ROS 2 messages in the
one file Foxglove, PlotJuggler and ``ros2 bag`` (rosbag2_storage_mcap) open, and training reads back.

Layout
------
* profile ``ros2``; chunked, zstd-compressed, indexed (the mcap library's defaults);
* goatd's topics, each on a channel named ``<json_prefix><topic>`` (``goatd record``: ``/goat_01/goatd/state``,
  the name the bridge gives the same topic in Foxglove), as ``std_msgs/msg/String`` in CDR whose ``data`` is the
  JSON text. Not MCAP's ``json`` encoding: rosbag2 refuses a file whose topics mix serialisation formats, and the
  ``ros2`` profile asks CDR of every channel. The JSON is the record's ``data``, encoded as the JSON Lines log
  encodes it (compact, keys sorted, non-finite numbers ``null``). A message's log time is the record's ``t`` (the
  sender's Unix time), in ns;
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
import struct
from collections.abc import Mapping
from typing import Any, Final

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore

from goatd.base import jsonsafe
from goatd.base.formats import FormatError
from goatd.base.formats.robot_log import (
    SCHEMA,
    TOPIC_CHECKS,
    LogFooter,
    LogHeader,
    LogWriter,
    PathArg,
    Record,
    RobotLog,
)

MAGIC: Final = b"\x89MCAP0\r\n"
HEADER_METADATA: Final = "goatd.header"
FOOTER_METADATA: Final = "goatd.footer"
KEY_PREFIX: Final = "goat/"
STRING: Final = "std_msgs/msg/String"
_STRINGS = get_typestore(Stores.ROS2_HUMBLE)
"""std_msgs/msg/String is the same in every ROS 2 distribution."""
_STRING_SCHEMA: Final = _STRINGS.generate_msgdef(STRING, ros_version=2)[0]


def is_mcap(path: PathArg) -> bool:
    """Whether the file begins with MCAP's magic bytes (whatever its name)."""
    with open(path, "rb") as f:
        return f.read(len(MAGIC)) == MAGIC


class McapLogWriter(LogWriter):
    """Writes one MCAP robot log (see :class:`~goatd.base.formats.robot_log.LogWriter` for the promises), and
    :meth:`write_ros` beside the goatd records. ``json_prefix``: what goatd's topics' channel names begin with
    (default ``goat/<robot_id>/``, the Zenoh keys)."""

    def __init__(self, path: PathArg, *, json_prefix: str | None = None, **options: Any) -> None:
        self._json_prefix = json_prefix
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        super().__init__(path, **options)

    def write_ros(self, topic: str, typename: str, schema_text: str, t: float, cdr: bytes) -> None:
        """One ROS 2 message (CDR) on the channel of ``topic`` (a ROS name, ``/goat_01/odom``), type
        ``typename`` (``nav_msgs/msg/Odometry``) whose ``ros2msg`` definition is ``schema_text``. Not a goatd
        record: the footer's count leaves it out."""
        self._check_open("write_ros()")
        if not topic.startswith("/"):
            raise FormatError(self.path, None, f"ROS topic must be absolute, got {topic!r}")
        self._add(self._channel(topic, "cdr", (typename, schema_text)), t, cdr)
        self._wrote()

    @property
    def json_prefix(self) -> str:
        return f"{KEY_PREFIX}{self.robot_id}/" if self._json_prefix is None else self._json_prefix

    def _start(self) -> None:
        self._mcap = Writer(self._raw)
        self._mcap.start(profile="ros2", library="goatd record")
        self._mcap.add_metadata(
            HEADER_METADATA,
            {
                "schema": SCHEMA,
                "robot_id": self.robot_id,
                "started_unix_s": repr(self.started_unix_s),
                "source": self.source,
                "meta": jsonsafe.dumps(self.meta, sort_keys=True),
                "json_prefix": self.json_prefix,
            },
        )

    def _write_record(self, topic: str, t: float, encoded: Any) -> None:
        text = jsonsafe.dumps(encoded, sort_keys=True)
        cdr = bytes(_STRINGS.serialize_cdr(_STRINGS.types[STRING](data=text), STRING))
        self._add(self._channel(f"{self.json_prefix}{topic}", "cdr", (STRING, _STRING_SCHEMA)), t, cdr)

    def _push(self) -> None:
        self._mcap.flush()  # type: ignore[no-untyped-call]  # ends the chunk in progress: it can be read back

    def _finish(self, t: float, records: int, dropped: dict[str, int]) -> None:
        self._mcap.add_metadata(
            FOOTER_METADATA, {"records": str(records), "dropped": json.dumps(dropped), "t": repr(t)}
        )
        self._mcap.finish()  # type: ignore[no-untyped-call]

    def _channel(self, topic: str, encoding: str, schema: tuple[str, str]) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schemas.get(schema[0], 0)
            if not schema_id:
                schema_id = self._mcap.register_schema(schema[0], "ros2msg", schema[1].encode())
                self._schemas[schema[0]] = schema_id
            channel = self._mcap.register_channel(topic, encoding, schema_id)
            self._channels[topic] = channel
        return channel

    def _add(self, channel: int, t: float, data: bytes) -> None:
        t_ns = round(t * 1e9)
        if not 0 <= t_ns < 1 << 63:  # MCAP's times are unsigned ns; refused before anything reaches the chunk
            raise FormatError(self.path, None, f"t {t!r} s cannot be an MCAP log time (0 to 2^63 ns)")
        sequence = self._sequence.get(channel, 0)
        self._sequence[channel] = sequence + 1
        self._mcap.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=sequence)


def read_mcap_log(path: PathArg) -> RobotLog:
    """The goatd records of an MCAP robot log (its channels under the header's ``json_prefix``), as
    :func:`~goatd.base.formats.robot_log.read_robot_log` returns a JSON Lines log's; ROS channels are not goatd
    records and are left out. A file cut short reads as ``truncated`` with every complete record before the cut.
    ``Record.line`` is the message's place in the file (1-based, over every channel). ``Record.t`` is the
    record's own ``t`` where it has one (a float s goes through int ns with ~0.2 us of rounding), else the log
    time."""
    header: LogHeader | None = None
    footer: LogFooter | None = None
    channels: dict[int, Channel] = {}
    schemas: dict[int, str] = {}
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
                elif isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Message):
                    number += 1
                    channel = channels.get(record.channel_id)
                    if channel is None or not prefix or not channel.topic.startswith(prefix):
                        continue
                    if channel.message_encoding == "cdr" and schemas.get(channel.schema_id) == STRING:
                        raw = _string(path, number, record.data)
                    elif channel.message_encoding == "json":
                        raw = record.data
                    else:
                        continue
                    topic = channel.topic[len(prefix) :]
                    data = _data(path, number, raw)
                    check = TOPIC_CHECKS.get(topic)
                    problem = None if check is None else check(data)
                    if problem is not None:
                        raise FormatError(path, number, problem)
                    rec = Record(topic=topic, t=_time(record.log_time, data), data=data, line=number)
                    records.append(rec)
                    by_topic.setdefault(topic, []).append(rec)
        except FormatError:
            raise
        except (McapError, EOFError, struct.error) as exc:  # struct.error: a record cut short, its fields unread
            if header is None:
                raise FormatError(path, None, f"not a goatd MCAP log: {exc}") from None
            footer = None  # cut short: what was read stands, the footer (if any came) does not
        except Exception as exc:  # a corrupt chunk: zstd's errors, and whatever else a damaged record raises
            raise FormatError(path, number + 1, f"corrupt MCAP after {number} messages: {exc!r}") from None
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


def _string(path: PathArg, number: int, cdr: bytes) -> bytes:
    try:
        return str(_STRINGS.deserialize_cdr(cdr, STRING).data).encode()  # type: ignore[attr-defined]
    except Exception:  # whatever a malformed CDR makes the decoder raise
        raise FormatError(path, number, "message is not a std_msgs/msg/String") from None


def _time(log_time_ns: int, data: Mapping[str, Any]) -> float:
    t = data.get("t")
    if isinstance(t, int | float) and not isinstance(t, bool) and abs(t * 1e9 - log_time_ns) < 1000.0:
        return float(t)
    return log_time_ns / 1e9


def _data(path: PathArg, number: int, raw: bytes) -> dict[str, Any]:
    try:
        data = jsonsafe.loads(raw)
    except (UnicodeDecodeError, ValueError):
        raise FormatError(path, number, "message is not JSON") from None
    if not isinstance(data, dict):
        raise FormatError(path, number, "message is not a JSON object")
    return data
