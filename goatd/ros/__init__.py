"""goatd as ROS 2 sees it: names, message types and the conversion of goatd's telemetry into ROS 2 messages.

Shared by the bridge (``goatd bridge``: rmw_zenoh and Foxglove) and the recorder's MCAP channels, so that a topic
looks the same live and in a recording. CDR and the type descriptions come from rosbags' typestores; nothing
here packs bytes by hand.
"""

from goatd.base.errors import GoatdError


class RosError(GoatdError):
    """A ROS 2 name, type or message that goatd cannot produce as asked."""
