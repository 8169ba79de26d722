"""Simulator nodes of gradnmpc_ros (a top-level package beside gradnmpc_ros)."""
