"""The `fleet` executable: N robots side by side over DDS, each in its namespace, no crosstalk."""

import math

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from ros_harness import expected_backend, NodeProcess, REPO
from sensor_msgs.msg import JointState
from sim_nodes.fleet import _param_rules_to_file, default_processes, robot_namespaces
import yaml

# Robot i starts at X0[i] and is sent to GOALS[i]: if a controller read another robot's state
# or a simulator another robot's command, that robot would not end at its own goal.
X0 = {1: [0.0, 5.0, 0.0], 2: [2.0, -1.0, 0.5], 3: [-1.5, 0.5, -0.3]}
GOALS = {1: [0.0, 0.0, 0.0], 2: [1.0, 1.0, 0.0], 3: [-2.0, 0.0, 0.2]}


def _fleet_params(tmp_path):
    """Write the shipped unicycle config plus a /robot<i> section per robot; return its path."""
    data = yaml.safe_load((REPO / 'config' / 'unicycle.yaml').read_text())
    data.pop('experiment', None)
    for i in X0:
        data[f'/robot{i}/sim'] = {'ros__parameters': {'x0': X0[i]}}
        data[f'/robot{i}/controller'] = {'ros__parameters': {'goal': GOALS[i]}}
    path = tmp_path / 'fleet.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_robots_are_dealt_round_robin_over_the_processes():
    assert robot_namespaces(5) == ['/robot1', '/robot2', '/robot3', '/robot4', '/robot5']
    assert robot_namespaces(5, 'r', 2, 0) == ['/r1', '/r3', '/r5']
    assert robot_namespaces(5, 'r', 2, 1) == ['/r2', '/r4']
    assert robot_namespaces(2, namespace='/site/a/') == ['/site/a/robot1', '/site/a/robot2']


def test_an_empty_prefix_puts_one_robot_at_the_namespace_itself():
    from sim_nodes.fleet import parse_args
    assert robot_namespaces(1, '') == ['']
    assert robot_namespaces(1, '', namespace='/site') == ['/site']
    assert parse_args(['--prefix', '']).prefix == ''
    with pytest.raises(SystemExit):
        parse_args(['--robots', '2', '--prefix', ''])


def test_the_default_is_a_process_per_five_robots_and_at_most_one_per_core():
    assert [default_processes(n, cpus=2) for n in (1, 5, 6, 10, 20)] == [1, 1, 2, 2, 2]
    assert [default_processes(n, cpus=16) for n in (1, 10, 11, 100)] == [1, 2, 3, 16]


def test_a_command_line_parameter_reaches_the_nodes_that_have_it(tmp_path):
    argv = ['fleet', '--robots', '2', '--ros-args', '--params-file', 'a.yaml', '-p',
            'horizon:=20', '-p', 'x0:=[1.0, 2.0, 0.0]', '-p', 'ts:=0.02', '-p', 'horizn:=3',
            '-p', 'use_sim_time:=true']
    out = _param_rules_to_file(argv, tmp_path)
    assert out == ['fleet', '--robots', '2', '--ros-args', '--params-file', 'a.yaml', '-p',
                   'horizn:=3', '-p', 'use_sim_time:=true', '--ros-args', '--params-file',
                   str(tmp_path / 'fleet_parameters.yaml')]
    assert yaml.safe_load((tmp_path / 'fleet_parameters.yaml').read_text()) == {
        '/**/sim': {'ros__parameters': {'x0': [1.0, 2.0, 0.0], 'ts': 0.02}},
        '/**/controller': {'ros__parameters': {'horizon': 20, 'ts': 0.02}}}
    assert _param_rules_to_file(['fleet', '--', '-p', 'horizon:=2'], tmp_path) == [
        'fleet', '--', '-p', 'horizon:=2']


def test_three_robots_in_two_processes_each_reach_their_own_goal(probe, tmp_path):
    states = {i: probe.collect(f'/robot{i}/state', JointState) for i in X0}
    statuses = {}

    def on_diagnostics(msg):
        for status in msg.status:
            statuses[status.name] = {kv.key: kv.value for kv in status.values}
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)

    def error(i):
        if not states[i]:
            return math.inf
        return math.dist(states[i][-1].position, GOALS[i])

    params = _fleet_params(tmp_path)
    with NodeProcess('fleet', args=['--robots', '3', '--processes', '2'],
                     ros_args=['--params-file', params, '-p', 'error_tolerance:=1e-9']) as fleet:
        probe.wait_for(lambda: all(error(i) < 1e-3 for i in X0), 60,
                       'every robot at its own goal', alive=[fleet])
        for i in X0:
            values = probe.get_parameters(f'/robot{i}/controller',
                                          ['goal', 'horizon', 'error_tolerance'])
            assert values == {'goal': GOALS[i], 'horizon': 10, 'error_tolerance': 1e-9}
            assert probe.get_parameters(f'/robot{i}/sim', ['x0']) == {'x0': X0[i]}
        names = [f'/robot{i}/controller: NMPC' for i in X0]
        probe.wait_for(lambda: all(name in statuses for name in names), 20,
                       "every controller's /diagnostics status", alive=[fleet])
        assert {statuses[name]['backend'] for name in names} == {expected_backend()}
        code = fleet.stop()
        output = fleet.output()
    assert code == 0, output
    assert 'Traceback' not in output, output


def test_a_robot_that_fails_to_start_stops_the_whole_fleet_with_exit_2(ros_env, tmp_path):
    # robot 2 (the second process) has a horizon out of range; robot 1 alone would run on
    data = yaml.safe_load((REPO / 'config' / 'unicycle.yaml').read_text())
    data.pop('experiment', None)
    data['/robot2/controller'] = {'ros__parameters': {'horizon': -5}}
    params = tmp_path / 'bad_robot2.yaml'
    params.write_text(yaml.safe_dump(data))
    with NodeProcess('fleet', args=['--robots', '2', '--processes', '2'],
                     ros_args=['--params-file', params]) as fleet:
        code = fleet.wait(40)
        output = fleet.output()
    assert code == 2, output
    assert 'horizon' in output and 'Traceback' not in output, output


def test_every_controller_of_a_fleet_process_reports_its_run_as_it_stops(probe, tmp_path):
    # diagnostics_period far beyond the test: only the reports made on stopping can arrive, one
    # per controller, although the first controller's flush may use the whole flush time.
    reports = probe.collect('/diagnostics', DiagnosticArray, 100)
    states = {i: probe.collect(f'/robot{i}/state', JointState) for i in X0}
    params = _fleet_params(tmp_path)
    with NodeProcess('fleet', args=['--robots', '3', '--processes', '1'],
                     ros_args=['--params-file', params,
                               '-p', 'diagnostics_period:=600.0']) as fleet:
        probe.wait_for(lambda: probe.node.count_publishers('/diagnostics') >= 3 and
                       all(len(states[i]) >= 50 for i in X0), 30,
                       'every robot running half a second', alive=[fleet])
        assert fleet.stop() == 0, fleet.output()

    def names():
        return sorted(status.name for array in list(reports) for status in array.status)
    expected = [f'/robot{i}/controller: NMPC' for i in sorted(X0)]
    probe.wait_for(lambda: names() == expected, 5, 'one final report per controller')
