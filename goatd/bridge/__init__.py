"""``goatd bridge``: goatd's telemetry for the field's tools, in its own process (never inside the control tick).

* ``app``: the bridge: goatd's JSON topics in, ROS 2 messages out over rmw_zenoh, ``cmd_vel`` back to ``cmd/vel``;
* ``foxglove``: the same channels served to Foxglove (and PlotJuggler's Foxglove client) over WebSocket.
"""

from goatd.base.errors import GoatdError


class BridgeError(GoatdError):
    """The bridge cannot serve as configured (the Foxglove port taken, say)."""
