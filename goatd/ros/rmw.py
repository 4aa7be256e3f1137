"""A ROS 2 node on a Zenoh session as rmw_zenoh makes one: its liveliness tokens, publishers whose puts carry
rmw_zenoh's attachment, and subscriptions, so ``ros2 topic list`` / ``echo`` under rmw_zenoh see goatd's topics.

The attachment of every put (rmw_zenoh's ``AttachmentData``, Zenoh's own serialisation): the publisher's sequence
number (int64), the source timestamp (int64 ns), the publisher's GID (16 bytes as a sequence: a length byte 0x10
and the bytes). The GID is any 16 bytes unique to the publisher; here the first 16 of the SHA-256 of its token.

Not thread-safe per publisher: one thread publishes on each (the bridge's worker).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext

from goatd.ros.names import DEFAULT_QOS, Graph, Qos
from goatd.ros.types import Types


def attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's attachment bytes (see the module)."""
    payload = zenoh.ext.z_serialize(
        (zenoh.ext.Int64(sequence_number), zenoh.ext.Int64(source_timestamp_ns), bytes(gid))
    )
    return bytes(payload.to_bytes())


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp in ns, GID) from an attachment; ZDeserializeError if it is not one."""
    seq, stamp, gid = zenoh.ext.z_deserialize(tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], zenoh.ZBytes(data))
    return int(seq), int(stamp), bytes(gid)


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One topic of a node, as rmw_zenoh names it: what a publisher and a subscription both need."""

    graph: Graph
    types: Types
    entity_id: int
    topic: str
    typename: str
    qos: Qos = DEFAULT_QOS

    @property
    def type_hash(self) -> str:
        return self.types.type_hash(self.typename)

    def token(self, kind: str) -> str:
        return self.graph.entity_token(
            kind, self.entity_id, self.topic, typename=self.typename, type_hash=self.type_hash, qos=self.qos
        )


class RosPublisher:
    """One topic: a Zenoh publisher on its rmw_zenoh key and the ``MP`` token that announces it."""

    def __init__(self, session: zenoh.Session, endpoint: Endpoint) -> None:
        self.types, self.typename = endpoint.types, endpoint.typename
        self.key = endpoint.graph.data_key(endpoint.topic, endpoint.typename, endpoint.type_hash)
        self.token_key = endpoint.token("MP")
        self.gid = hashlib.sha256(self.token_key.encode()).digest()[:16]
        self.sequence_number = 0
        self.errors = 0
        """Puts that failed (counted, never raised: the bridge must outlive a broken link)."""
        self._publisher = session.declare_publisher(
            self.key,
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE if endpoint.qos.reliable else zenoh.Reliability.BEST_EFFORT,
        )
        self._token = session.liveliness().declare_token(self.token_key)

    def publish(self, message: Any, source_time_ns: int | None = None) -> bytes:
        """Serialise ``message`` to CDR and put it; returns the CDR (the bridge hands the same bytes to Foxglove)."""
        data = self.types.cdr(message)
        self.put(data, source_time_ns)
        return data

    def put(self, cdr: bytes, source_time_ns: int | None = None) -> None:
        self.sequence_number += 1
        stamp = time.time_ns() if source_time_ns is None else source_time_ns
        try:
            self._publisher.put(cdr, attachment=attachment(self.sequence_number, stamp, self.gid))
        except zenoh.ZError:
            self.errors += 1

    def close(self) -> None:
        self._token.undeclare()  # type: ignore[no-untyped-call]
        self._publisher.undeclare()  # type: ignore[no-untyped-call]


class RosSubscription:
    """One topic heard: a Zenoh subscriber on its rmw_zenoh key (any type hash: a Humble ``ros2 topic pub``
    writes none, a Jazzy one its own) and the ``MS`` token. ``on_cdr`` gets the payload's bytes on Zenoh's
    thread and must be quick."""

    def __init__(self, session: zenoh.Session, endpoint: Endpoint, on_cdr: Callable[[bytes], None]) -> None:
        self.key = endpoint.graph.data_key(endpoint.topic, endpoint.typename, "*")
        self.token_key = endpoint.token("MS")
        self._subscriber = session.declare_subscriber(self.key, lambda sample: on_cdr(sample.payload.to_bytes()))
        self._token = session.liveliness().declare_token(self.token_key)

    def close(self) -> None:
        self._token.undeclare()  # type: ignore[no-untyped-call]
        self._subscriber.undeclare()  # type: ignore[no-untyped-call]


class RosNode:
    """A node's token and its entities, numbered in order; :meth:`close` undeclares them in reverse."""

    def __init__(self, session: zenoh.Session, graph: Graph, types: Types) -> None:
        self.session, self.graph, self.types = session, graph, types
        self._entities: list[RosPublisher | RosSubscription] = []
        self._token = session.liveliness().declare_token(graph.node_token())

    def publisher(self, topic: str, typename: str, qos: Qos = DEFAULT_QOS) -> RosPublisher:
        pub = RosPublisher(self.session, self._endpoint(topic, typename, qos))
        self._entities.append(pub)
        return pub

    def subscription(
        self, topic: str, typename: str, on_cdr: Callable[[bytes], None], qos: Qos = DEFAULT_QOS
    ) -> RosSubscription:
        sub = RosSubscription(self.session, self._endpoint(topic, typename, qos), on_cdr)
        self._entities.append(sub)
        return sub

    def _endpoint(self, topic: str, typename: str, qos: Qos) -> Endpoint:
        return Endpoint(self.graph, self.types, len(self._entities) + 1, topic, typename, qos)

    def close(self) -> None:
        for entity in reversed(self._entities):
            entity.close()
        self._entities.clear()
        self._token.undeclare()  # type: ignore[no-untyped-call]
