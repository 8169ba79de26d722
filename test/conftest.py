"""Pytest fixtures of the test suite: the isolated ROS environment and a probe node."""

import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
sys.path.insert(1, str(pathlib.Path(__file__).resolve().parents[1]))

import ros_harness  # noqa: E402


def pytest_configure(config):
    """
    Register the markers; fix the session's base ROS domain before any pytest-xdist worker starts.

    The main pytest process puts the base domain into ``GRADNMPC_TEST_DOMAIN`` (drawn at random
    if unset), which the workers inherit: worker ``gwN`` then runs on base + N (see
    :func:`ros_harness.process_domain`).
    """
    for marker in ('flake8: style check', 'linter: linter test',
                   'pep257: docstring check', 'slow: takes more than a few seconds'):
        config.addinivalue_line('markers', marker)
    if hasattr(config, 'workerinput'):
        return
    workers = len(getattr(config.option, 'tx', None) or ()) or 1
    try:
        base = ros_harness.choose_base_domain(workers)
    except ValueError as error:
        raise pytest.UsageError(str(error)) from None
    os.environ['GRADNMPC_TEST_DOMAIN'] = str(base)


@pytest.fixture(scope='session')
def ros_env():
    """
    Isolate ROS for the session: domain, localhost discovery, log dir, prefixes; init rclpy.

    Yields
    ------
    dict
        The variables set (``ROS_DOMAIN_ID``, ``ROS_LOG_DIR``, ``AMENT_PREFIX_PATH``, ...).

    """
    previous = ros_harness.apply_isolated_environ()
    import rclpy
    owned = not rclpy.ok()
    if owned:
        rclpy.init()
    try:
        yield ros_harness.isolated_environ()
    finally:
        ros_harness.stop_all()
        if owned:
            rclpy.try_shutdown()
        ros_harness.restore_environ(previous)


@pytest.fixture
def probe(ros_env):
    """Return a fresh :class:`ros_harness.Probe`, destroyed after the test."""
    node = ros_harness.Probe()
    try:
        yield node
    finally:
        node.destroy()


def pytest_sessionfinish(session, exitstatus):
    """Stop any child process a test left running."""
    ros_harness.stop_all()
