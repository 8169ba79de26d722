"""Pytest fixtures of the test suite: the isolated ROS environment and a probe node."""

import json
import os
import pathlib
import resource
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
sys.path.insert(1, str(pathlib.Path(__file__).resolve().parents[1]))

import ros_harness  # noqa: E402
import shared_runs  # noqa: E402


def _is_worker(config):
    """Return whether this process is a pytest-xdist worker."""
    return hasattr(config, 'workerinput')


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
    cache = getattr(config, 'cache', None)
    if cache is not None:   # the long closed loops the tests share (shared_runs.py)
        shared_runs.DIRECTORY = cache.mkdir('gradnmpc_core_runs')
    if _is_worker(config):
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
    from rclpy.signals import SignalHandlerOptions
    owned = not rclpy.ok()
    if owned:
        # No rclpy signal handlers: theirs would shut the context down on a SIGTERM and leave
        # pytest running with every later probe failing; Ctrl-C stays pytest's.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ros_harness.isolated_environ()
    finally:
        ros_harness.stop_all()
        if owned:
            rclpy.try_shutdown()
        ros_harness.restore_environ(previous)


@pytest.fixture(scope='module')
def controller_table_node(ros_env):
    """
    Return a node with the controller's parameter table declared and installed (not spun).

    Its set-parameters callback is the controller's (a unicycle's sizes: n = 3, m = 2).
    """
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    from rclpy.node import Node
    node = Node('controller_table', start_parameter_services=False)
    CONTROLLER_PARAMS.declare(node)
    CONTROLLER_PARAMS.install(node, lambda: CONTROLLER_PARAMS.values(node), {'n': 3, 'm': 2})
    yield node
    node.destroy_node()


@pytest.fixture
def probe(ros_env):
    """Return a fresh :class:`ros_harness.Probe`, destroyed after the test."""
    node = ros_harness.Probe()
    try:
        yield node
    finally:
        node.destroy()


# Seconds each test took in the last run (pytest's cache): parallel workers start the longest.
DURATIONS = 'gradnmpc_ros/durations'
# The longest tests' seconds as measured once (scripts/test --durations=60 on a loaded 2-core
# machine), for a fresh clone, which has no last run: its longest tests start first too.
SHIPPED_DURATIONS = pathlib.Path(__file__).resolve().parent / 'durations.json'
_durations = {}
_last_durations = []


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Hand every pytest-xdist worker one copy of the last run's durations (read once)."""
    if not _last_durations:
        cache = getattr(node.config, 'cache', None)
        last = cache.get(DURATIONS, {}) if cache is not None else {}
        shipped = json.loads(SHIPPED_DURATIONS.read_text()) if SHIPPED_DURATIONS.is_file() else {}
        _last_durations.append({**shipped, **last})
    node.workerinput[DURATIONS] = _last_durations[0]


def pytest_collection_modifyitems(config, items):
    """
    In pytest-xdist workers, order the tests longest first, so that the workers finish together.

    The durations are the last run's; a test without one counts as a minute if marked slow. All
    workers get one copy of them and sort stably: they collect the same order (xdist checks).
    """
    if not _is_worker(config):
        return
    last = config.workerinput.get(DURATIONS, {})
    slow = 60.0

    def expected(item):
        if item.nodeid in last:
            return last[item.nodeid]
        return slow if item.get_closest_marker('slow') else 0.0
    items.sort(key=expected, reverse=True)


#: Where to write each test's CPU seconds (its process's and the children it reaped), if set:
#: ``GRADNMPC_TEST_CPU=cpu.json scripts/test`` (one file a worker, ``cpu.json.gwN``), then
#: ``scripts/cpu_report cpu.json*``. CPU is what a 2-core machine's wall time is made of.
CPU_LOG = os.environ.get('GRADNMPC_TEST_CPU')


def _cpu_seconds():
    """Return the user + system CPU of this process and of its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """With ``GRADNMPC_TEST_CPU`` set, add this test's CPU seconds to its worker's file."""
    if not CPU_LOG:
        yield
        return
    before = _cpu_seconds()
    yield
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'main')
    with open(f'{CPU_LOG}.{worker}', 'a') as stream:
        stream.write(json.dumps([item.nodeid, round(_cpu_seconds() - before, 3)]) + '\n')


def pytest_runtest_logreport(report):
    """Add up each test's setup, call and teardown time."""
    _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session, exitstatus):
    """Stop any child process a test left running; keep the tests' durations for the next run."""
    ros_harness.stop_all()
    cache = getattr(session.config, 'cache', None)
    if cache is not None and _durations and not _is_worker(session.config):
        cache.set(DURATIONS, dict(cache.get(DURATIONS, {}), **_durations))
