"""
gradnmpc_ros: gradient-based NMPC on the predicted state error (Wen & Jung) for ROS 2.

The names here are the ROS-free API: importing this package never imports rclpy, so scripts and
notebooks use it with no ROS graph running. The nodes live in ``gradnmpc_ros.controller_node``,
``sim_nodes`` and ``gradnmpc_ros.logs``.
"""

from .core import *  # noqa: F401,F403
from .core import __all__  # noqa: F401
