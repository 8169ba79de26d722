"""Tests of gradnmpc_ros_entry: a tool interrupted while it loads ends quietly, 130 or 143."""

import importlib.metadata
import os
import pathlib
import signal
import subprocess
import sys

import gradnmpc_ros_entry
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
SLOW_TOOL = """
print('loading', flush=True)
import time
time.sleep(120)  # a tool whose imports take long (numpy, rclpy, numba on a busy machine)


def main():
    return 0
"""


@pytest.mark.parametrize('sig, status', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_a_tool_loads_ends_it_with_one_line_and_its_status(tmp_path, sig, status):
    (tmp_path / 'slow_tool.py').write_text(SLOW_TOOL)
    code = 'import sys, gradnmpc_ros_entry as e; sys.exit(e.load("slow", "slow_tool:main")())'
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join([str(tmp_path), str(REPO)])}
    with subprocess.Popen([sys.executable, '-c', code], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as tool:
        assert tool.stdout.readline() == 'loading\n'  # it is inside the tool's imports now
        tool.send_signal(sig)
        _, err = tool.communicate(timeout=60)
    assert tool.returncode == status, err
    assert err == f'slow: interrupted ({sig.name}) while starting\n'


def test_the_handlers_are_the_callers_again_once_the_tool_is_loaded():
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    assert gradnmpc_ros_entry.load('join', 'os.path:join') is os.path.join
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_every_executable_has_its_entry_point_and_an_unknown_name_none():
    for name in gradnmpc_ros_entry.TOOLS:
        assert callable(getattr(gradnmpc_ros_entry, name))
    with pytest.raises(AttributeError, match='no attribute'):
        gradnmpc_ros_entry.nonexistent_tool


def test_the_installed_executables_load_their_main_through_the_entry_module():
    scripts = {entry.name: entry.value for entry in
               importlib.metadata.distribution('gradnmpc-ros').entry_points
               if entry.group == 'console_scripts'}
    assert scripts == {name: f'gradnmpc_ros_entry:{name}' for name in gradnmpc_ros_entry.TOOLS}
