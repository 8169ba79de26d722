"""Tests of the test harness itself: probe, child processes, parameter and service calls."""

import os
import pathlib
import re
import signal
import sys

import pytest
import ros_harness
from ros_harness import NodeProcess, NotBuiltError
from std_msgs.msg import String
from std_srvs.srv import Trigger

TALKER = [sys.executable, str(pathlib.Path(__file__).with_name('harness_talker.py'))]


def test_ros_env_isolates_the_graph(ros_env):
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 232
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert pathlib.Path(os.environ['ROS_LOG_DIR']).is_dir()
    assert sys.prefix in os.environ['AMENT_PREFIX_PATH'].split(os.pathsep)
    assert ros_env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']


def test_probe_collects_what_it_publishes(probe):
    received = probe.collect('harness_echo', String)
    pub = probe.publisher('harness_echo', String)
    probe.wait_for_subscription(pub)
    probe.wait_for_publisher('harness_echo')

    def delivered():
        pub.publish(String(data='ping'))
        return any(m.data == 'ping' for m in received)
    probe.wait_for(delivered, 10, 'own message on harness_echo')
    assert all(isinstance(m, String) for m in received)


def test_wait_for_names_what_timed_out(probe):
    with pytest.raises(AssertionError, match='the impossible'):
        probe.wait_for(lambda: False, 0.2, 'the impossible')


def test_node_process_runs_in_isolated_env_and_stops_by_group(probe, ros_env):
    received = probe.collect('/harness_ns/chatter', String)
    with NodeProcess(TALKER, params={'text': 'first words'}, namespace='harness_ns',
                     name='talker') as talker:
        probe.wait_for(lambda: any(m.data == 'first words' for m in received), 20,
                       'the talker text on /harness_ns/chatter', alive=[talker])
        assert talker.alive() and talker.returncode is None
        match = re.search(r'grandchild (\d+) domain (\d+)', talker.output())
        assert match, talker.output()
        assert match.group(2) == ros_env['ROS_DOMAIN_ID']
        grandchild = int(match.group(1))
        assert os.getpgid(grandchild) == talker.pid

        assert probe.get_parameters('/harness_ns/talker', ['text', 'nonexistent']) == {
            'text': 'first words', 'nonexistent': None}
        results = probe.set_parameters('/harness_ns/talker', {'text': 'second words'})
        assert [r.successful for r in results] == [True]
        probe.wait_for(lambda: received[-1].data == 'second words', 10, 'the new text')
        refused = probe.set_parameters('/harness_ns/talker', {'text': 3})
        assert not refused[0].successful and refused[0].reason

        response = probe.call(Trigger, '/harness_ns/talker/reset', Trigger.Request())
        assert response.success and response.message == 'reset 1'

        assert talker.stop() == 0
    assert not talker.alive()
    assert 'talker interrupted' in talker.output()
    assert ros_harness.process_gone(grandchild)


def test_node_process_reports_an_early_death(probe):
    script = 'import sys; print("boom: bad config", flush=True); sys.exit(3)'
    with NodeProcess([sys.executable, '-c', script]) as proc:
        with pytest.raises(AssertionError, match='boom: bad config'):
            probe.wait_for(lambda: False, 20, 'never', alive=[proc])
    assert proc.returncode == 3


def test_stop_kills_a_child_that_ignores_sigint(probe):
    script = ('import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
              'print("ready", flush=True); time.sleep(60)')
    with NodeProcess([sys.executable, '-c', script]) as proc:
        probe.wait_for(lambda: 'ready' in proc.output(), 20, 'ready', alive=[proc])
        assert proc.stop(timeout=0.5) == -signal.SIGKILL


def test_wait_returns_the_exit_status_and_times_out():
    with NodeProcess([sys.executable, '-c', 'import sys; sys.exit(7)']) as proc:
        assert proc.wait(30) == 7
    with NodeProcess([sys.executable, '-c', 'import time; time.sleep(60)']) as proc:
        with pytest.raises(AssertionError, match='did not exit'):
            proc.wait(0.3)
    assert not proc.alive()


def test_missing_executable_has_a_clear_error():
    env = {'AMENT_PREFIX_PATH': sys.prefix}
    with pytest.raises(NotBuiltError, match='scripts/bootstrap'):
        ros_harness.package_prefix(env)
    ros_harness.package_prefix()   # scripts/test builds first: an unbuilt package is an error
    with pytest.raises(NotBuiltError, match="'no_such_exe'"):
        ros_harness.executable('no_such_exe')


def test_node_process_command_line():
    proc = NodeProcess(['prog'], args=['a'], ros_args=['--log-level', 'debug'], namespace='r1',
                       name='n', params={'flag': True, 'x': 1.0, 'k': 2, 'v': [1.0, 2.5],
                                         'model': 'unicycle', 'text': '1'})
    assert proc.command == [
        'prog', 'a', '--ros-args', '-r', '__ns:=/r1', '-r', '__node:=n',
        '-p', 'flag:=true', '-p', 'x:=1.0', '-p', 'k:=2', '-p', 'v:=[1.0, 2.5]',
        '-p', 'model:=unicycle', '-p', 'text:="1"', '--log-level', 'debug']
    assert NodeProcess(['prog']).command == ['prog']
    assert proc.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_each_xdist_worker_takes_its_own_domain_from_the_session_base():
    session = {'GRADNMPC_TEST_DOMAIN': '41', 'PYTEST_XDIST_WORKER_COUNT': '4'}
    domains = [ros_harness.process_domain(dict(session, PYTEST_XDIST_WORKER='gw%d' % k))
               for k in range(4)]
    assert domains == [41, 42, 43, 44]
    assert ros_harness.process_domain({'GRADNMPC_TEST_DOMAIN': '41'}) == 41   # serially
    drawn = {ros_harness.choose_base_domain(4, {}) for _ in range(200)}
    assert min(drawn) >= 1 and max(drawn) + 3 <= 200
    for text, workers in [('230', 4), ('-1', 1), ('robot', 1)]:
        with pytest.raises(ValueError, match='GRADNMPC_TEST_DOMAIN'):
            ros_harness.choose_base_domain(workers, {'GRADNMPC_TEST_DOMAIN': text})


def test_this_process_runs_on_the_domain_of_its_worker(ros_env):
    base = int(os.environ['GRADNMPC_TEST_DOMAIN'])
    assert int(ros_env['ROS_DOMAIN_ID']) == base + ros_harness.worker_index()
