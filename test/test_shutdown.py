"""
Ctrl-C and SIGTERM stop the nodes cleanly, and the tools with every process they started.

The busy nodes exit 0 without a traceback; every tool that starts processes stops them all
within 2 s and exits 130 (SIGINT) or 143 (SIGTERM).
"""

import os
import pathlib
import signal
import sys
import time

import pytest
import ros_harness
from ros_harness import NodeProcess, process_gone
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NODES = {
    # exe: (parameters making it busy, a topic it publishes on every tick, its type)
    'sim': ({'model': 'unicycle', 'ts': 0.001}, 'state', JointState),
    'controller': ({'model': 'unicycle', 'ts': 0.001, 'horizon': 50}, 'cmd', Float64MultiArray),
}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('exe', sorted(NODES))
def test_a_signal_mid_run_exits_cleanly(probe, exe, sig):
    params, topic, kind = NODES[exe]
    received = probe.collect(topic, kind)
    with NodeProcess(exe, params=params) as node:
        probe.wait_for(lambda: len(received) >= 50, 60, f'{exe} busy on {topic}', alive=[node])
        code = node.stop(sig)
        output = node.output()
    assert code == 0, output
    assert 'Traceback' not in output and 'RCLError' not in output, output


# A node whose timer sends itself SIGINT from inside a finalizer, as the garbage collector may
# run one at any moment: a KeyboardInterrupt raised there is printed as "Exception ignored in
# ... __del__" and swallowed, and the node would tick on forever.
SIGNAL_IN_FINALIZER = """
import os, signal, sys, time
from gradnmpc_ros.ros.spin import run_node
from rclpy.node import Node

class Garbage:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the Python-level handler runs here, inside the finalizer
        print('finalizer finished', flush=True)

class Victim(Node):
    def __init__(self):
        super().__init__('victim')
        self.create_timer(0.05, self.tick)
        self.ticks = 0

    def tick(self):
        self.ticks += 1
        if self.ticks == 3:
            print('signalling', flush=True)
            Garbage()
        print(f'tick {self.ticks} finished', flush=True)

sys.exit(run_node(Victim, name='victim'))
"""


def test_a_signal_that_lands_in_a_finalizer_still_stops_the_node(ros_env):
    with NodeProcess([sys.executable, '-c', SIGNAL_IN_FINALIZER]) as node:
        deadline = time.monotonic() + 60
        while 'signalling' not in node.output() and time.monotonic() < deadline:
            node.assert_alive('the signal')
            time.sleep(0.01)
        # A node that swallowed the signal ticks on forever: wait() fails it at its deadline.
        code = node.wait(60)
    output = node.output()
    assert code == 0, f'exit {code}:\n{output}'
    # the signal interrupted nothing: the finalizer and the tick ran to their end
    assert 'finalizer finished' in output and 'tick 3 finished' in output, output
    assert 'Exception ignored' not in output and 'tick 10 ' not in output, output


def _descendants(pid):
    """Return ``{pid: name}`` of every live process below ``pid`` (the name: its executable)."""
    parents, names = {}, {}
    for entry in pathlib.Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except (OSError, IndexError):
            continue
        if fields[0] != 'Z':
            parents[int(entry.name)] = int(fields[1])
            # an entry point runs as `python <lib>/gradnmpc_ros/<name> ...`
            names[int(entry.name)] = ' '.join(os.path.basename(a.decode(errors='replace'))
                                              for a in argv[:2])
    found, todo = {}, [pid]
    while todo:
        parent = todo.pop()
        for child, ppid in parents.items():
            if ppid == parent and child not in found:
                found[child] = names[child]
                todo.append(child)
    return found


def _has(*names):
    """Return a test of the descendants: each of ``names`` runs below the tool."""
    def under_way(tmp, output, below):
        running = [f' {name} ' for name in below.values()]
        return all(any(f' {name} ' in item for item in running) for name in names)
    return under_way


def _config(stem='unicycle'):
    return ros_harness.package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / f'{stem}.yaml'


def _whatif_input(tmp_path):
    from replay_samples import log_with_changes
    path = tmp_path / 'run.mcap'
    log_with_changes(path)
    return path


def _sweep_file(tmp_path):
    import yaml
    path = tmp_path / 'sweep.yaml'
    path.write_text(yaml.safe_dump({'model': 'satellite', 'max_time': 2.0, 'axes': {
        'horizon': [10, 30], 'u_max': 20.0, 'seed': {'range': [0, 20]}}}))
    return path


def _rows(path):
    try:
        return len(path.read_text().splitlines()) - 1
    except FileNotFoundError:
        return 0


# tool: (its command line in tmp_path, the sign that the run is under way, exit codes for
# SIGINT and SIGTERM). The nodes (fleet's processes too) end this way every time: exit 0.
# Killed (SIGKILL), a tool cannot stop its children: the kernel asks them to (SIGTERM).
def _printed(text, times=1):
    """Return a test of the tool's output: ``text`` printed ``times`` times."""
    return lambda tmp, output, below: output.count(text) >= times


TOOLS = {
    'experiment': (lambda tmp: ['experiment', _config(), '--realtime', '--duration', '60',
                                '--tolerance', '1e-30', '--output', tmp / 'run.mcap'],
                   _has('record', 'controller', 'sim'), (130, 143)),
    'paper': (lambda tmp: ['paper', '--only', 'unicycle', '--output', tmp / 'out',
                           '--runs', tmp / 'runs'],
              _has('experiment', 'record', 'controller', 'sim'), (130, 143)),
    'replay --what-if': (lambda tmp: ['replay', _whatif_input(tmp), '--what-if', '--rate',
                                      '0.1', '-o', tmp / 'whatif.mcap'],
                         _printed('recorded change at t = 0.50 s applied'), (130, 143)),
    'sweep -j 2': (lambda tmp: ['sweep', 'run', _sweep_file(tmp), '-o', tmp / 'rows.csv',
                                '-j', '2', '--progress', 'none'],
                   lambda tmp, output, below: _rows(tmp / 'rows.csv') >= 1, (130, 143)),
    'fleet --processes 2': (lambda tmp: ['fleet', '--robots', '2', '--processes', '2'],
                            _printed('ticking every', 2), (0, 0)),
}


@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=['SIGINT', 'SIGTERM', 'SIGKILL'])
@pytest.mark.parametrize('tool', sorted(TOOLS))
def test_a_signal_stops_every_child_of_a_tool_within_2_s(ros_env, tmp_path, tool, sig):
    command, under_way, codes = TOOLS[tool]
    exe, *args = command(tmp_path)
    below = {}
    with NodeProcess(exe, args=args) as run:
        try:
            deadline = time.monotonic() + 120
            while not under_way(tmp_path, run.output(), below):
                run.assert_alive('the run got under way')
                assert time.monotonic() < deadline, f'{tool} not under way:\n{run.output()}'
                time.sleep(0.05)
                below = _descendants(run.pid)
            below = _descendants(run.pid)
            signalled = time.monotonic()
            os.kill(run.pid, sig)
            code = run.proc.wait(30)
            while not all(process_gone(pid) for pid in below) and \
                    time.monotonic() < signalled + 2.0:
                time.sleep(0.02)
            left = {pid: name for pid, name in below.items() if not process_gone(pid)}
        finally:
            for pid in below:
                if not process_gone(pid):
                    os.kill(pid, signal.SIGKILL)
    output = run.output()
    assert code == {signal.SIGINT: codes[0], signal.SIGTERM: codes[1]}.get(sig, -sig), output
    assert not left, f'{left} still running 2 s after {sig.name} (of {below}):\n{output}'
    assert 'Traceback' not in output, output
