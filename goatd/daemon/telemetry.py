"""The daemon on Zenoh: its declarations, publishing, and handing commands to the event loop.

Keys, all under ``goat/<robot.id>/``:

* ``state`` (per tick, ``goatd.state/1``), ``sensors`` (per tick, ``goatd.sensors/1``), ``diag`` (1 Hz,
  ``goatd.diag/1``): published, JSON, congestion control DROP, so a slow subscriber loses messages instead of
  blocking the loop (their fields: goatd.daemon.messages and goatd.base.formats.sensors);
* ``cmd/vel``, ``cmd/morph``, ``cmd/reset``, ``cmd/reboot``: subscribed (their schemas: goatd.daemon.commands);
* ``alive``: a liveliness token; ``config``: a queryable answering the resolved config as JSON.

Zenoh runs callbacks on its own threads. A command callback only copies the payload and hands it to the event
loop with ``call_soon_threadsafe``; parsing, validation and counting happen on the loop, so there is never a
lock between zenoh's threads and the tick. At most ``MAX_PENDING_COMMANDS`` wait for the loop at a time: a flood
beyond that is dropped and counted (``flood_dropped``) in zenoh's thread, so it can fill neither memory nor the
loop's time between ticks. A handler that raises (a bug: parsing maps every bad payload to a rejection) is
counted and logged in one line, and the loop goes on.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any, Final

import zenoh

from goatd.base import jsonsafe
from goatd.daemon.commands import COMMANDS
from goatd.zenoh_session import key

log = logging.getLogger("goatd.daemon")

PUBLISHED: Final = ("state", "sensors", "diag")
MAX_PENDING_COMMANDS: Final = 64
"""Commands handed to the loop and not yet handled; an operator sends a few per tick at most."""


def dumps(message: Mapping[str, Any]) -> str:
    """A message as published: compact JSON, non-finite numbers as null."""
    return jsonsafe.dumps(message)


class Telemetry:
    """The daemon's Zenoh declarations on an open session (which the caller owns and closes after close())."""

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        loop: asyncio.AbstractEventLoop,
        handlers: Mapping[str, Callable[[bytes], None]],
        config_json: str,
    ) -> None:
        self.robot_id = robot_id
        self._loop = loop
        self._config_json = config_json
        self.dropped_callbacks = 0
        """Commands that arrived while the loop was closing (not delivered)."""
        self.publish_errors = 0
        self.flood_dropped = 0
        """Commands dropped because MAX_PENDING_COMMANDS were already waiting for the loop."""
        self.handler_errors = 0
        """Commands whose handler raised (logged; a bug, never a bad payload)."""
        self._pending = 0
        self._pending_lock = threading.Lock()
        self._publishers = {
            name: session.declare_publisher(
                key(robot_id, name),
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
                express=True,
            )
            for name in PUBLISHED
        }
        self._subscribers = [
            session.declare_subscriber(key(robot_id, suffix), self._forwarder(handlers[suffix])) for suffix in COMMANDS
        ]
        self._queryable = session.declare_queryable(key(robot_id, "config"), self._on_config_query)
        self._token = session.liveliness().declare_token(key(robot_id, "alive"))

    def publish(self, name: str, message: Mapping[str, Any]) -> None:
        """One message on goat/<id>/<name>; a failed put is counted, never raised (telemetry must not stop the
        wheels' loop)."""
        try:
            self._publishers[name].put(dumps(message))
        except zenoh.ZError as exc:
            self.publish_errors += 1
            log.warning("publishing %s failed: %s", name, exc)

    def close(self) -> None:
        """Undeclare everything (subscribers first, so no callback reaches a closing loop)."""
        for subscriber in self._subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        self._subscribers.clear()
        self._queryable.undeclare()  # type: ignore[no-untyped-call]
        self._token.undeclare()  # type: ignore[no-untyped-call]
        for publisher in self._publishers.values():
            publisher.undeclare()  # type: ignore[no-untyped-call]
        self._publishers.clear()

    def _forwarder(self, handler: Callable[[bytes], None]) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            # A zenoh thread: copy the bytes and leave; the loop does the rest.
            with self._pending_lock:
                if self._pending >= MAX_PENDING_COMMANDS:
                    self.flood_dropped += 1
                    return
                self._pending += 1
            payload = sample.payload.to_bytes()
            try:
                self._loop.call_soon_threadsafe(self._deliver, handler, payload)
            except RuntimeError:  # the loop is closed: we are shutting down
                self.dropped_callbacks += 1
                with self._pending_lock:
                    self._pending -= 1

        return on_sample

    def _deliver(self, handler: Callable[[bytes], None], payload: bytes) -> None:
        # On the loop.
        with self._pending_lock:
            self._pending -= 1
        try:
            handler(payload)
        except Exception as exc:
            self.handler_errors += 1
            if self.handler_errors <= 10 or self.handler_errors % 1000 == 0:  # a line each, not a flood of them
                log.error(
                    "a command handler raised %s: %s (not acted on; %d so far)",
                    type(exc).__name__,
                    exc,
                    self.handler_errors,
                )

    def _on_config_query(self, query: zenoh.Query) -> None:
        # The answer is a string made at bring-up: replying here costs no loop time and takes no lock.
        query.reply(query.key_expr, self._config_json, encoding=zenoh.Encoding.APPLICATION_JSON)
