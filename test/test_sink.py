"""Tests of gradnmpc_ros.logs.sink: a write failure ends the run, a lockstep loop waits for it."""

import os
from pathlib import Path
import signal
import time

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogReader
from mcap.reader import make_reader
import pytest
from record_samples import own_namespace
from ros_harness import executable, NodeProcess
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

ns = pytest.fixture(name='ns')(own_namespace)
CONFIG = str(Path(__file__).resolve().parents[1] / 'config' / 'unicycle.yaml')


def test_full_disk_during_the_run_is_logged_and_exits_1(probe, tmp_path, ns):
    path = tmp_path / 'run.mcap'
    cmd = probe.publisher(f'{ns}/cmd', Float64MultiArray)
    # 'ulimit -f' makes writes past 64 KiB fail with EFBIG, as a full disk fails with ENOSPC.
    limited = ['bash', '-c', 'ulimit -f 64 && exec "$0" "$@"', str(executable('record'))]
    with NodeProcess(limited, args=['-o', str(path), '--topics', 'cmd',
                                    '--compression', 'none'], namespace=ns) as rec:
        probe.wait_for_subscription(cmd, timeout=20)

        def publish_until_exit():
            cmd.publish(Float64MultiArray(data=[float(i) for i in range(1000)]))
            return not rec.alive()
        probe.wait_for(publish_until_exit, 30, 'the recorder to stop on the write failure')
    assert rec.returncode == 1
    assert 'recording failed' in rec.output() and 'File too large' in rec.output()


def test_a_lockstep_loop_waits_for_its_recorder(probe, tmp_path, ns):
    # The recorder is stopped (SIGSTOP) for 3 s in the middle of a lockstep run: the simulator
    # must not step meanwhile (without it the loop ran on and the controller's history of 10
    # commands overwrote what the recorder had not taken), and the log holds the whole run.
    from ros_harness import package_prefix
    config = package_prefix() / 'share' / 'gradnmpc_ros' / 'config' / 'unicycle.yaml'
    path = tmp_path / 'run.mcap'
    states = probe.collect(f'{ns}/state', JointState)
    with NodeProcess('record', args=['-o', str(path)], namespace=ns) as rec, \
            NodeProcess('controller', ros_args=['--params-file', config,
                                                '-p', 'tick_on_state:=true'],
                        namespace=ns) as ctrl, \
            NodeProcess('sim', ros_args=['--params-file', config, '-p', 'lockstep:=true',
                                         '-p', 'wait_for_readers:=3',
                                         '-p', 'wait_for_recorder:=true',
                                         '-p', 'lockstep_timeout:=0.0'], namespace=ns) as sim:
        nodes = [rec, ctrl, sim]
        probe.wait_for(lambda: len(states) > 200, 120, 'the loop running', alive=nodes)
        os.killpg(rec.pid, signal.SIGSTOP)
        try:
            time.sleep(1.0)  # the loop had 1 s to overrun the recorder
            paused = len(states)
            time.sleep(2.0)
            during = len(states) - paused
        finally:
            os.killpg(rec.pid, signal.SIGCONT)
        probe.wait_for(lambda: len(states) > paused + 200, 60, 'the loop resuming',
                       alive=nodes)
        assert sim.stop(signal.SIGINT) == 0 and ctrl.stop(signal.SIGINT) == 0
        assert rec.stop(signal.SIGINT) == 0
    assert during == 0, f'{during} steps while the recorder was stopped'
    log = LogReader(path)
    with open(path, 'rb') as stream:
        records = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    # Nothing of the loop is lost. The predictions are volatile and built once the controller
    # sees a reader: under load its reader can match the recorder a moment before the
    # recorder's matches it, and the first one or two are lost (and counted as such).
    lost = records[mcap_io.LOST_METADATA]
    predictions = {f'{ns}/controller/predicted_path', f'{ns}/controller/predicted_states'}
    assert set(lost) <= predictions and all(int(n) <= 2 for n in lost.values()), records
    stamps = sorted({m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
                     for m in log.messages([f'{ns}/state'])})
    ticks = [round(s / 1e7) for s in stamps]
    assert ticks == list(range(len(ticks))) and len(ticks) > 400, ticks[:5]
    commands = sum(1 for _ in log.raw_messages([f'{ns}/cmd']))
    assert commands in (len(ticks) - 1, len(ticks)), (commands, len(ticks))
