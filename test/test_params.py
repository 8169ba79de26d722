"""Tests of gradnmpc_ros.ros.params and param_table: tables, descriptors, validation, Markdown."""

import itertools
import math

from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.controller_node import ControllerNode
from gradnmpc_ros.ros import params as P
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

SIM_NAMES = {'model', 'ts', 'x0', 'integrator', 'substeps', 'process_noise', 'seed',
             'cmd_timeout', 'lockstep', 'wait_for_readers', 'lockstep_timeout',
             'wait_for_recorder', 'publish_clock', 'stamped_cmd_vel', 'odom_frame', 'base_frame'}
CONTROLLER_NAMES = {'model', 'ts', 'horizon', 'u_max', 'goal', 'path_speed', 'h0', 'h_min',
                    'refinement', 'error_tolerance', 'initial_sequence', 'seed', 'state_timeout',
                    'interface', 'stamped_cmd_vel', 'publish_predicted', 'diagnostics_period',
                    'tick_on_state', 'wait_for_readers', 'sigma_min_warn', 'reseed',
                    'reseed_threshold', 'reseed_candidates', 'delay_compensation',
                    'actuation_delay', 'divergence_time', 'clock_timeout'}
_names = itertools.count()


@pytest.fixture
def make_node(ros_env, tmp_path):
    """Return ``make(yaml_text=None, name=...) -> Node`` with a params file; destroy after."""
    nodes = []

    def make(yaml_text=None, name=None):
        name = name or f'params_test_{next(_names)}'
        args = []
        if yaml_text is not None:
            path = tmp_path / f'{name}.yaml'
            path.write_text(f'/**/{name}:\n  ros__parameters:\n' + ''.join(
                f'    {line}\n' for line in yaml_text.strip().splitlines()))
            args = ['--ros-args', '--params-file', str(path)]
        node = Node(name, cli_args=args, start_parameter_services=False)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def test_tables_hold_every_parameter_of_both_nodes():
    assert {p.name for p in P.SIM_PARAMS} == SIM_NAMES
    assert {p.name for p in P.CONTROLLER_PARAMS} == CONTROLLER_NAMES
    assert set(P.TABLES) == {'sim', 'controller'}


@pytest.mark.parametrize('spec', list(P.SIM_PARAMS) + list(P.CONTROLLER_PARAMS),
                         ids=lambda s: s.name)
def test_every_entry_is_documented_and_its_default_obeys_its_rule(spec):
    assert spec.description.strip()
    assert spec.check(spec.default) is None
    desc = spec.descriptor()
    assert desc.type == spec.ros_type.value
    assert not desc.dynamic_typing
    assert desc.read_only == spec.read_only


def test_timeouts_say_that_zero_disables_them():
    for table, name in [(P.SIM_PARAMS, 'cmd_timeout'), (P.CONTROLLER_PARAMS, 'state_timeout'),
                        (P.CONTROLLER_PARAMS, 'error_tolerance')]:
        assert '0 disables' in table[name].description or '0 = off' in table[name].description


def test_numeric_descriptors_carry_their_ranges():
    ts = P.SIM_PARAMS['ts'].descriptor()
    assert ts.floating_point_range[0].from_value == 0.0
    assert ts.floating_point_range[0].to_value == 3600.0
    noise = P.SIM_PARAMS['process_noise'].descriptor()
    assert noise.floating_point_range[0].from_value == 0.0
    assert math.isinf(noise.floating_point_range[0].to_value)
    horizon = P.CONTROLLER_PARAMS['horizon'].descriptor()
    assert horizon.integer_range[0].from_value == 1
    assert P.CONTROLLER_PARAMS['refinement'].descriptor().additional_constraints.startswith(
        'one of newton')


def test_a_table_entry_with_a_default_breaking_its_rule_is_refused():
    with pytest.raises(ValueError, match='breaks its rule'):
        P.Param('bad', 'double', -1.0, 'x', min=0.0)
    with pytest.raises(ValueError, match='unknown type'):
        P.Param('bad', 'float', 1.0, 'x')


@pytest.mark.parametrize('name, value, dims, reason', [
    ('ts', 0.0, None, 'ts: must be > 0 (got 0)'),
    ('horizon', 0, None, 'horizon: must be >= 1 (got 0)'),
    ('h0', float('nan'), None, 'h0: must be finite (got nan)'),
    ('refinement', 'gauss', None,
     "refinement: must be one of newton, steepest_descent, levenberg_marquardt (got 'gauss')"),
    ('u_max', [0.3, -0.3], None, 'u_max: elements must be > 0 (got [0.3, -0.3])'),
    ('u_max', [0.3], {'n': 3, 'm': 2},
     'u_max: length must be the input dimension m = 2 or 0 (empty) (got [0.3])'),
    ('goal', [1.0, float('inf'), 0.0], None, 'goal: elements must be finite'),
])
def test_check_values_names_the_rule_and_the_value(name, value, dims, reason):
    got = P.CONTROLLER_PARAMS.check_values({name: value}, dims)
    assert got is not None and got.startswith(reason)


def test_empty_u_max_passes_any_length_rule():
    assert P.CONTROLLER_PARAMS.check_values({'u_max': []}, {'n': 3, 'm': 2}) is None


def test_declare_without_overrides_gives_the_defaults_with_static_types(make_node):
    node = make_node()
    values = P.CONTROLLER_PARAMS.declare(node)
    assert values == P.CONTROLLER_PARAMS.defaults()
    assert node.get_parameter('u_max').type_ == Parameter.Type.DOUBLE_ARRAY
    assert node.describe_parameter('u_max').type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert node.describe_parameter('model').read_only


def test_yaml_empty_list_integers_and_integer_arrays_are_accepted(make_node):
    node = make_node('u_max: []\ngoal: [1, 2, 0]\nts: 1\nhorizon: 25')
    values = P.CONTROLLER_PARAMS.declare(node)
    assert values['u_max'] == []
    assert values['goal'] == [1.0, 2.0, 0.0]
    assert values['ts'] == 1.0 and values['horizon'] == 25
    assert node.get_parameter('u_max').type_ == Parameter.Type.DOUBLE_ARRAY
    assert node.get_parameter('goal').type_ == Parameter.Type.DOUBLE_ARRAY
    assert node.get_parameter('ts').type_ == Parameter.Type.DOUBLE


def test_yaml_u_max_with_values_is_read(make_node):
    node = make_node('u_max: [0.3, 0.3]')
    assert P.CONTROLLER_PARAMS.declare(node)['u_max'] == [0.3, 0.3]


@pytest.mark.parametrize('text, reason', [
    ('h0: -2.0', r'h0: must be > 0 \(got -2\)'),
    ('horizon: ten', r"horizon: must be of type integer \(got string 'ten'\)"),
    ('u_max: [a, b]', r'u_max: must be of type double_array: a list of numbers, one per input'
                      r".* \(got string_array \['a', 'b'\]\)"),
    ('goal: [1.0, .nan, 0.0]', r'goal: elements must be finite'),
])
def test_a_bad_start_up_value_fails_the_declaration_naming_it(make_node, text, reason):
    node = make_node(text)
    with pytest.raises(P.ParameterError, match=reason) as raised:
        P.CONTROLLER_PARAMS.declare(node)
    assert raised.value.name == text.split(':')[0]


def _installed(make_node, hook=None, yaml_text=None):
    node = make_node(yaml_text)
    P.CONTROLLER_PARAMS.declare(node)
    P.CONTROLLER_PARAMS.install(node, lambda: P.CONTROLLER_PARAMS.values(node),
                                dims={'n': 3, 'm': 2}, hook=hook)
    return node


@pytest.mark.parametrize('param, reason', [
    (Parameter('h0', value=0.0), 'h0: must be > 0 (got 0)'),
    (Parameter('h0', value=-1.0), 'h0 out of range'),
    (Parameter('u_max', value=[0.3]), 'u_max: length must be the input dimension m = 2'),
    (Parameter('goal', value=[0.0, float('nan'), 0.0]), 'goal: elements must be finite'),
    (Parameter('initial_sequence', value='ones'), 'initial_sequence: must be one of zeros'),
    (Parameter('model', value='satellite'), 'read-only'),
    (Parameter('horizon', value='ten'), "horizon: must be of type integer (got string 'ten')"),
    (Parameter('u_max', value=0.3), 'u_max: must be of type double_array: a list of numbers, '
                                    'one per input, such as [0.3, ...] (got double 0.3)'),
])
def test_set_parameters_refuses_a_bad_value_with_its_reason_and_keeps_the_old(
        make_node, param, reason):
    node = _installed(make_node)
    before = node.get_parameter(param.name).value
    result = node.set_parameters([param])[0]
    assert not result.successful
    assert reason in result.reason
    assert node.get_parameter(param.name).value == before


def test_set_parameters_accepts_good_values_and_empty_arrays_of_any_type(make_node):
    node = _installed(make_node, yaml_text='u_max: [0.3, 0.3]')
    assert node.set_parameters([Parameter('horizon', value=40)])[0].successful
    assert node.set_parameters([Parameter('h0', value=2)])[0].successful
    assert node.get_parameter('h0').value == 2.0
    assert node.set_parameters([Parameter('u_max', Parameter.Type.BOOL_ARRAY, [])])[0].successful
    assert list(node.get_parameter('u_max').value) == []
    assert node.set_parameters([Parameter('u_max', value=[1, 2])])[0].successful
    assert list(node.get_parameter('u_max').value) == [1.0, 2.0]
    assert node.set_parameters([Parameter('u_max', Parameter.Type.NOT_SET)])[0].successful
    assert node.get_parameter('u_max').type_ == Parameter.Type.DOUBLE_ARRAY


def test_the_hook_sees_the_merged_values(make_node):
    seen = []
    node = _installed(make_node, hook=lambda values: seen.append(values))
    assert node.set_parameters([Parameter('h_min', value=0.5)])[0].successful
    assert seen[-1]['h_min'] == 0.5 and seen[-1]['horizon'] == 10
    ok = node.set_parameters_atomically(
        [Parameter('h0', value=10.0), Parameter('h_min', value=5.0)])
    assert ok.successful and (seen[-1]['h0'], seen[-1]['h_min']) == (10.0, 5.0)


@pytest.fixture
def satellite_controller(ros_env):
    """Yield a real controller node for the satellite (in this process, not spun)."""
    node = ControllerNode(cli_args=['--ros-args', '-p', 'model:=satellite'],
                          start_parameter_services=False)
    yield node
    node.destroy_node()


def test_the_controller_refuses_a_goal_the_core_refuses_with_the_cores_reason(
        satellite_controller):
    outside = [0.8, 0.8, 0.0]                      # |x| > 1: not a vector quaternion
    with pytest.raises(ValueError) as refused:
        GradientNMPC(get_model('satellite'), 10, goal=outside)
    result = satellite_controller.set_parameters([Parameter('goal', value=outside)])[0]
    assert not result.successful
    assert result.reason == str(refused.value) and 'outside the domain' in result.reason
    assert list(satellite_controller.get_parameter('goal').value) == []
    inside = [0.5, 0.5, 0.0]
    assert satellite_controller.set_parameters([Parameter('goal', value=inside)])[0].successful
    assert list(satellite_controller.get_parameter('goal').value) == inside


def test_markdown_has_one_row_per_parameter_with_range_and_read_only():
    text = P.markdown_table('sim')
    rows = [line for line in text.splitlines() if line.startswith('| `')]
    assert [r.split('`')[1] for r in rows] == [p.name for p in P.SIM_PARAMS]
    assert '| `integrator` | string (read-only) | `euler` | one of euler, rk4 |' in text
    assert '| `cmd_timeout` | double | `0` | >= 0 |' in text
    with pytest.raises(ValueError, match='node must be one of'):
        P.markdown_table('planner')
