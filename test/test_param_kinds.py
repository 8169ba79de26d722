"""
A value of the wrong kind (a scalar for a list, a list for a scalar, text, a bool, ``[]``).

Every parameter of the table, with each wrong kind, on the command line (``-p``), in a params
file and through SetParameters: one line naming the parameter and what it takes. Then the
executables themselves, a representative set each: exit 2, one line on stderr, no traceback.
"""

import itertools
import os
import pathlib
import subprocess

from gradnmpc_ros.ros import param_kinds
from gradnmpc_ros.ros import params as P
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
import ros_harness
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]

# What rcl reads from `-p name:=TEXT` (and YAML `name: TEXT`), by kind, for each table type:
# every kind but the parameter's own (an integer for a double and [] for an array are the
# lenient forms the table takes).
WRONG = {
    'bool': ['1', '0.5', 'maybe', '[true]', '[]'],
    'integer': ['1.5', 'true', 'ten', '[1]', '[]'],
    'double': ['true', 'fast', '[1.0]', '[]'],
    'string': ['3', '0.5', 'true', '[a]', '[]'],
    'double_array': ['0.3', '0', 'abc', 'true', '[a]', '[true]'],
}
# The same kinds as rclpy parameters, for SetParameters (``ros2 param set``).
WRONG_PARAMETERS = {
    'bool': [(Parameter.Type.INTEGER, 1), (Parameter.Type.DOUBLE, 0.5),
             (Parameter.Type.STRING, 'maybe'), (Parameter.Type.BOOL_ARRAY, [True])],
    'integer': [(Parameter.Type.DOUBLE, 1.5), (Parameter.Type.BOOL, True),
                (Parameter.Type.STRING, 'ten'), (Parameter.Type.INTEGER_ARRAY, [1])],
    'double': [(Parameter.Type.BOOL, True), (Parameter.Type.STRING, 'fast'),
               (Parameter.Type.DOUBLE_ARRAY, [1.0])],
    'string': [(Parameter.Type.INTEGER, 3), (Parameter.Type.DOUBLE, 0.5),
               (Parameter.Type.BOOL, True), (Parameter.Type.STRING_ARRAY, ['a'])],
    'double_array': [(Parameter.Type.DOUBLE, 0.3), (Parameter.Type.INTEGER, 0),
                     (Parameter.Type.STRING, 'abc'), (Parameter.Type.BOOL, True),
                     (Parameter.Type.STRING_ARRAY, ['a']), (Parameter.Type.BOOL_ARRAY, [True])],
}
CASES = [(table_name, spec.name, text) for table_name, table in P.TABLES.items()
         for spec in table for text in WRONG[spec.type]]
LIVE_CASES = [(spec.name, kind, value) for spec in P.CONTROLLER_PARAMS
              for kind, value in WRONG_PARAMETERS[spec.type]]
_names = itertools.count()


def _expects(spec):
    """Return the words every refusal of a wrong kind of ``spec`` starts with."""
    return f'{spec.name}: must be of type {spec.type}'


def test_every_type_of_the_table_has_wrong_kinds_to_try():
    assert set(WRONG) == set(WRONG_PARAMETERS) == set(param_kinds.TYPES)


@pytest.mark.parametrize('param, expected', [
    (Parameter('ts', Parameter.Type.INTEGER, 1), (Parameter.Type.DOUBLE, 1.0)),
    (Parameter('x0', Parameter.Type.INTEGER_ARRAY, [0, 5, 0]),
     (Parameter.Type.DOUBLE_ARRAY, [0.0, 5.0, 0.0])),
    (Parameter('x0', Parameter.Type.NOT_SET), (Parameter.Type.DOUBLE_ARRAY, [])),
    (Parameter('x0', Parameter.Type.BOOL_ARRAY, []), (Parameter.Type.DOUBLE_ARRAY, [])),
    (Parameter('ts', Parameter.Type.STRING, 'fast'), (Parameter.Type.STRING, 'fast')),
])
def test_coerce_takes_the_lenient_yaml_forms(param, expected):
    out = param_kinds.coerce(P.SIM_PARAMS[param.name], param)
    assert (out.type_, list(out.value) if isinstance(out.value, (list, tuple))
            else out.value) == expected


@pytest.fixture
def node_with(ros_env, tmp_path):
    """Return ``make(args) -> Node`` with these ROS arguments; destroy the nodes after."""
    nodes = []

    def make(args):
        node = Node(f'kinds_{next(_names)}', cli_args=['--ros-args', *args],
                    start_parameter_services=False)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


@pytest.mark.parametrize('table_name, name, text', CASES)
def test_a_wrong_kind_with_p_is_refused_naming_the_parameter_and_its_type(
        node_with, table_name, name, text):
    table = P.TABLES[table_name]
    node = node_with(['-p', f'{name}:={text}'])
    with pytest.raises(P.ParameterError) as refused:
        table.declare(node)
    assert refused.value.name == name
    message = str(refused.value)
    assert message.startswith(_expects(table[name])) and '(got ' in message, message
    assert '\n' not in message


@pytest.mark.parametrize('table_name, name, text', CASES)
def test_a_wrong_kind_in_a_params_file_is_refused_naming_the_parameter_and_its_type(
        node_with, tmp_path, table_name, name, text):
    path = tmp_path / 'kinds.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    {name}: {text}\n')
    with pytest.raises(P.ParameterError) as refused:
        P.TABLES[table_name].declare(node_with(['--params-file', str(path)]))
    assert str(refused.value).startswith(_expects(P.TABLES[table_name][name]))


def test_a_scalar_for_a_list_says_it_takes_a_list_one_element_per_input():
    reason = P.CONTROLLER_PARAMS['u_max'].refusal(0.3)
    assert reason == ('u_max: must be of type double_array: a list of numbers, one per input, '
                      'such as [0.3, ...] (got double 0.3)')
    assert P.SIM_PARAMS['x0'].refusal(0) == (
        'x0: must be of type double_array: a list of numbers, one per state component, such '
        'as [0.0, ...] (got integer 0)')
    assert P.CONTROLLER_PARAMS['horizon'].refusal(10.0) == \
        'horizon: must be of type integer (got double 10.0)'
    assert P.CONTROLLER_PARAMS['publish_predicted'].refusal(1) == \
        'publish_predicted: must be of type bool: true or false (got integer 1)'


@pytest.mark.parametrize('name, kind, value', LIVE_CASES)
def test_set_parameters_refuses_a_wrong_kind_naming_it_and_keeps_the_value(
        controller_table_node, name, kind, value):
    spec = P.CONTROLLER_PARAMS[name]
    before = P.CONTROLLER_PARAMS.values(controller_table_node)
    result = controller_table_node.set_parameters([Parameter(name, kind, value)])[0]
    assert not result.successful
    if spec.read_only:
        assert result.reason == f'Trying to set a read-only parameter: {name}.'
    else:
        assert result.reason.startswith(_expects(spec)) and '(got ' in result.reason, \
            result.reason
    assert P.CONTROLLER_PARAMS.values(controller_table_node) == before
    # the callbacks are not left in a refusing state: a good value is taken right after
    if not spec.read_only:
        assert controller_table_node.set_parameters(
            [Parameter(name, value=controller_table_node.get_parameter(name).value)])[0].successful


# -- through the executables ---------------------------------------------------------------------

def run(name, args, cwd=None, timeout=60):
    """Run an installed executable in the isolated environment; return the finished process."""
    env = dict(os.environ)
    env.update(ros_harness.isolated_environ())
    return subprocess.run([str(ros_harness.executable(name)), *map(str, args)], env=env,
                          cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          check=False, start_new_session=True)


def _refused(done, *words):
    """Assert exit 2 and one stderr line holding ``words``, without a traceback."""
    assert done.returncode == 2, done.stdout + done.stderr
    assert 'Traceback' not in done.stderr, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    for word in words:
        assert word in lines[0], lines[0]


def _params_file(tmp_path, section, values):
    path = tmp_path / 'wrong_kind.yaml'
    path.write_text(yaml.safe_dump({section: {'ros__parameters': values}}))
    return path


@pytest.mark.parametrize('name, rule, words', [
    ('controller', 'u_max:=0.3', ['u_max: must be of type double_array: a list of numbers, '
                                  'one per input', '(got double 0.3)', '-p u_max:=0.3']),
    ('controller', 'goal:=0', ['goal: must be of type double_array', '(got integer 0)']),
    ('controller', 'horizon:=[]', ['horizon: must be of type integer (got empty list [])']),
    ('controller', 'h0:=true', ['h0: must be of type double (got bool true)']),
    ('sim', 'x0:=0.5', ['x0: must be of type double_array', 'one per state component',
                        '(got double 0.5)', '-p x0:=0.5']),
    ('sim', 'lockstep:=1', ['lockstep: must be of type bool: true or false (got integer 1)']),
    ('fleet', 'u_max:=0.3', ['u_max: must be of type double_array', '-p u_max:=0.3']),
    ('fleet', 'x0:=abc', ['x0: must be of type double_array', "(got string 'abc')",
                          '-p x0:=abc']),
    ('fleet', 'goal:=[1,', ["'-p goal:=[1,'", 'not YAML']),
    ('record', 'topics:=/state', ["topics: must be of type string_array (got string '/state')"]),
    ('record', 'chunk_size:=[1]', ['chunk_size: must be of type integer']),
    ('record', 'chunk_size:=[]', ['chunk_size: must be of type integer (got empty list [])']),
    ('record', 'compression:=gzip', ["compression 'gzip' is not one of"]),
])
def test_a_wrong_kind_with_p_is_one_line_and_exit_2(ros_env, tmp_path, name, rule, words):
    args = ['-o', tmp_path / 'r.mcap'] if name == 'record' else []
    _refused(run(name, [*args, '--ros-args', '-p', rule]), *words)


@pytest.mark.parametrize('name, section, values, words', [
    ('controller', '/**/controller', {'u_max': 0.3}, ['u_max: must be of type double_array']),
    ('sim', '/**/sim', {'x0': 0.5}, ['x0: must be of type double_array']),
    ('fleet', '/**/controller', {'goal': 'home'}, ['goal: must be of type double_array']),
    ('fleet', '/robot1/sim', {'seed': [1]}, ['seed: must be of type integer']),
])
def test_a_wrong_kind_in_a_params_file_is_one_line_naming_the_file(
        ros_env, tmp_path, name, section, values, words):
    path = _params_file(tmp_path, section, values)
    _refused(run(name, ['--ros-args', '--params-file', path]), *words, f'in {path}')


@pytest.mark.parametrize('section, values, words', [
    ('/**/controller', {'u_max': 0.3}, ['controller: u_max: must be of type double_array']),
    ('/**/controller', {'ts': [0.1]}, ['controller: ts: must be of type double']),
    ('/**/sim', {'x0': 'zero'}, ['sim: x0: must be of type double_array']),
])
def test_a_wrong_kind_in_an_experiment_config_is_one_line_and_exit_2(
        ros_env, tmp_path, section, values, words):
    data = yaml.safe_load((REPO / 'config' / 'unicycle.yaml').read_text())
    data[section]['ros__parameters'].update(values)
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data))
    _refused(run('experiment', [path, '--no-record']), str(path), *words)


@pytest.mark.parametrize('name, args, option', [
    ('experiment', ['unicycle.yaml', '--duration', '[1]'], '--duration'),
    ('replay', ['x.mcap', '--rate', 'fast'], '--rate'),
    ('plot', ['x.mcap', '-o', 'out', '--convergence', 'abc'], '--convergence'),
    ('paper', ['--tolerance', '[1]'], '--tolerance'),
    ('sweep', ['run', 'x.yaml', '-j', '2.5'], '--jobs'),
    ('reindex', ['x.mcap', '--overwrite=yes'], '--overwrite'),
])
def test_a_wrong_kind_of_an_option_is_a_usage_error_naming_it(
        ros_env, tmp_path, name, args, option):
    done = run(name, args, cwd=tmp_path)
    assert done.returncode == 2 and 'Traceback' not in done.stderr, done.stderr
    assert option in done.stderr.splitlines()[-1]


def test_ros2_param_set_of_a_wrong_kind_is_refused_and_the_controller_runs_on(probe):
    with ros_harness.NodeProcess('controller') as controller:
        result, = probe.set_parameters('/controller', {'u_max': 0.3}, timeout=30.0)
        assert not result.successful
        assert result.reason.startswith('u_max: must be of type double_array') and \
            '(got double 0.3)' in result.reason
        result, = probe.set_parameters('/controller', {'horizon': [10]})
        assert result.reason == 'horizon: must be of type integer (got integer_array [10])'
        controller.assert_alive('after the refusals')
        result, = probe.set_parameters('/controller', {'u_max': [0.3, 0.3]})
        assert result.successful, result.reason
        assert probe.get_parameters('/controller', ['u_max']) == {'u_max': [0.3, 0.3]}
