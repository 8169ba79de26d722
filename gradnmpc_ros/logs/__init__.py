"""
The MCAP side of gradnmpc_ros: recording, replay and offline plots of a run.

``mcap_io`` is the only package that knows the log format; it needs no ROS graph. The recorder and
replay nodes import rclpy, ``plot`` and ``mcap_io`` do not.
"""
