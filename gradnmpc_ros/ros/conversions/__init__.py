"""
Conversions between numpy arrays and the ROS messages the nodes exchange.

Three rooms: :mod:`.messages` builds and reads the message objects (every reader checks the
message and raises :class:`ValueError` naming what is wrong), :mod:`.serialized` writes and
reads the per-step messages as CDR bytes in place, for publishers and raw subscriptions, and
:mod:`.references` reads the references to track (nav_msgs/Path,
trajectory_msgs/JointTrajectory) into the core's Reference. All are handed on here:
``conversions.to_joint_state``, ``conversions.JointStateReader``, ...
"""

from .messages import *  # noqa: F401,F403
from .messages import __all__ as _messages
from .references import *  # noqa: F401,F403
from .references import __all__ as _references
from .serialized import *  # noqa: F401,F403
from .serialized import __all__ as _serialized

__all__ = _messages + _serialized + _references
