"""The daemon on Zenoh: its declarations, publishing, and handing commands to the event loop.

Keys, all under ``goat/<robot.id>/``:

* ``state`` (per tick, ``goatd.state/1``), ``sensors`` (per tick, ``goatd.sensors/1``), ``diag`` (1 Hz,
  ``goatd.diag/1``): published, JSON, congestion control DROP, so a slow subscriber loses messages instead of
  blocking the loop (their fields: goatd.daemon.messages and goatd.base.formats.sensors);
* ``cmd/vel``, ``cmd/morph``, ``cmd/reset``, ``cmd/reboot``: subscribed (their schemas: goatd.daemon.commands);
* ``alive``: a liveliness token; ``config``: a queryable answering the resolved config as JSON.

Commands are not callbacks. Each ``cmd/*`` subscriber holds its samples in a zenoh ring (``RingChannel``, in
zenoh's own Rust code, ``COMMAND_RING`` deep), and the loop takes them out at the start of each tick
(:meth:`Telemetry.poll_commands`): parsing, validation and counting happen on the loop, with no lock between zenoh's
threads and the tick. So a flood of commands costs the loop at most ``COMMAND_RING`` per key per tick and costs
Python nothing at all in between: the ring keeps the newest and drops the oldest without calling into the
interpreter (a callback per sample held the GIL for each one; 20 000 in a burst starved the tick until the
motors' watchdog stopped the wheels). Those the ring drops are not counted, as zenoh does not say; the newest
command, the one that matters, is never among them. A handler that raises (a bug: parsing maps every bad
payload to a rejection) is counted and logged in one line, and the loop goes on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import Any, Final

import zenoh

from goatd.base import jsonsafe
from goatd.daemon.commands import COMMANDS
from goatd.zenoh_session import key

log = logging.getLogger("goatd.daemon")

PUBLISHED: Final = ("state", "sensors", "diag")
COMMAND_RING: Final = 64
"""Commands kept per key between two ticks. An operator sends one or two per tick; the rest is room for a valid
command to survive a burst of garbage on its key (a peer fuzzing cmd/vel at 2 kHz sends ~100 per 20 Hz tick).
The worst a flood can cost a tick is this many parses per key, ~25 µs each."""


def dumps(message: Mapping[str, Any]) -> bytes:
    """A message as published: compact JSON (UTF-8), non-finite numbers as null."""
    return jsonsafe.dumps_compact(message)


class Telemetry:
    """The daemon's Zenoh declarations on an open session (which the caller owns and closes after close())."""

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        handlers: Mapping[str, Callable[[bytes], None]],
        config_json: str,
    ) -> None:
        self.robot_id = robot_id
        self._config_json = config_json
        self.publish_errors = 0
        self.handler_errors = 0
        """Commands whose handler raised (logged; a bug, never a bad payload)."""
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
            (
                session.declare_subscriber(key(robot_id, suffix), zenoh.handlers.RingChannel(COMMAND_RING)),
                handlers[suffix],
            )
            for suffix in COMMANDS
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
        for subscriber, _ in self._subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        self._subscribers.clear()
        self._queryable.undeclare()  # type: ignore[no-untyped-call]
        self._token.undeclare()  # type: ignore[no-untyped-call]
        for publisher in self._publishers.values():
            publisher.undeclare()  # type: ignore[no-untyped-call]
        self._publishers.clear()

    def poll_commands(self) -> int:
        """Hand every command held since the last call to its key's handler, on the caller's thread (the loop's, at
        the start of a tick); at most COMMAND_RING per key. Returns how many were handled."""
        handled = 0
        for subscriber, handler in self._subscribers:
            for _ in range(COMMAND_RING):
                sample = subscriber.try_recv()
                if sample is None:
                    break
                handled += 1
                self._deliver(handler, sample.payload.to_bytes())
        return handled

    def _deliver(self, handler: Callable[[bytes], None], payload: bytes) -> None:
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
