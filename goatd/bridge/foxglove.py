"""Foxglove's WebSocket server (foxglove-sdk) with goatd's channels: the ROS 2 ones as ``ros2msg`` schemas and
CDR messages, which PlotJuggler's Foxglove client also takes, and goatd's own JSON topics as ``json``."""

from __future__ import annotations

from typing import Any

import foxglove

from goatd.bridge import BridgeError
from goatd.ros.types import Types


class FoxgloveServer:
    """One server on its own foxglove Context (so that two bridges, or a test and a bridge, never share one)."""

    def __init__(self, host: str, port: int, name: str) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        except RuntimeError as exc:  # foxglove-sdk raises its FoxgloveError as a RuntimeError
            raise BridgeError(
                f"cannot serve Foxglove on {host}:{port}: {exc} (bridge.foxglove_port; null: no server)"
            ) from exc
        self._channels: dict[str, Any] = {}

    @property
    def port(self) -> int:
        return int(self.server.port)

    def ros_channel(self, topic: str, typename: str, types: Types) -> Any:
        schema = foxglove.Schema(name=typename, encoding="ros2msg", data=types.schema(typename).encode())
        return self._channel(topic, lambda: foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                             context=self.context))  # fmt: skip

    def json_channel(self, topic: str) -> Any:
        return self._channel(topic, lambda: foxglove.Channel(topic, message_encoding="json", context=self.context))

    def _channel(self, topic: str, make: Any) -> Any:
        if topic not in self._channels:
            self._channels[topic] = make()
        return self._channels[topic]

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self.server.stop()
