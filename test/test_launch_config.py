"""
Static checks of launch/*.launch.py and config/*.yaml (the launch package is not installable).

Launch files: they parse, define generate_launch_description, start executables that setup.py
installs and default to config files that exist. Configs: rcl parses each as a params file, the
nodes' shared parameter table declares every key with a value in range (also for a namespaced
node, through ``/**/``), and the settings are the paper's.
"""

import ast
import pathlib

from gradnmpc_ros import get_model, PAPER_EXAMPLES
from gradnmpc_ros.experiment import Config, EXPERIMENT_DEFAULTS
from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
import gradnmpc_ros_entry
import pytest
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / 'launch').glob('*.launch.py'))
SHARED = REPO / 'gradnmpc_ros' / 'launch_description.py'
CONFIGS = sorted((REPO / 'config').glob('*.yaml'))
# Tracking configs (issue 20) carry a reference section; test_tracks checks them.
PAPER_CONFIGS = [p for p in CONFIGS if 'reference' not in yaml.safe_load(p.read_text())]
TABLES = {'sim': SIM_PARAMS, 'controller': CONTROLLER_PARAMS}


def entry_points():
    """Return the names of every executable (setup.py installs these)."""
    return set(gradnmpc_ros_entry.TOOLS)


def keyword_strings(tree, call, keyword):
    """Return the string values of ``keyword=`` in every call of ``call`` in the tree."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == call:
            for kw in node.keywords:
                if kw.arg == keyword and isinstance(kw.value, ast.Constant):
                    found.append(kw.value.value)
    return found


def test_there_is_a_launch_file_and_a_config_per_paper_example():
    names = {p.name[:-len('.launch.py')] for p in LAUNCH_FILES}
    assert names == set(PAPER_EXAMPLES)
    stems = {p.stem for p in CONFIGS}
    assert set(PAPER_EXAMPLES) <= stems
    assert {'unicycle_constrained', 'double_chain_constrained', 'satellite_constrained',
            'grimm_disturbed'} <= stems


def test_the_shared_launch_description_starts_installed_executables():
    tree = ast.parse(SHARED.read_text(), filename=str(SHARED))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'example_launch_description' in functions
    executables = keyword_strings(tree, 'Node', 'executable')
    assert {'sim', 'controller', 'record', 'fleet'} <= set(executables)
    assert set(executables) <= entry_points(), f'{executables} not all in setup.py'
    assert set(keyword_strings(tree, 'Node', 'package')) == {'gradnmpc_ros'}
    arguments = [n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and getattr(n.func, 'id', None) == 'DeclareLaunchArgument']
    assert set(arguments) == {'config', 'namespace', 'robots', 'processes', 'record', 'output'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_describes_its_example_with_an_existing_config(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    calls = [n for n in ast.walk(functions['generate_launch_description'])
             if isinstance(n, ast.Call) and getattr(n.func, 'id', None) ==
             'example_launch_description']
    assert len(calls) == 1 and getattr(calls[0].args[0], 'id', None) == 'EXAMPLE'
    example = [n.value.value for n in tree.body if isinstance(n, ast.Assign)
               and getattr(n.targets[0], 'id', None) == 'EXAMPLE']
    assert example == [path.name[:-len('.launch.py')]]
    assert (REPO / 'config' / f'{example[0]}.yaml').is_file()


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_config_keys_are_declared_parameters_with_values_in_range(path):
    data = yaml.safe_load(path.read_text())
    assert set(data) - {'reference'} == {'/**/sim', '/**/controller', 'experiment'}
    assert set(data['experiment']['ros__parameters']) <= set(EXPERIMENT_DEFAULTS)
    model = get_model(data['/**/controller']['ros__parameters']['model'])
    dims = {'n': model.state_dim, 'm': model.input_dim}
    for node, table in TABLES.items():
        params = data[f'/**/{node}']['ros__parameters']
        unknown = set(params) - set(table.by_name)
        assert not unknown, f'{node}: undeclared parameters {unknown}'
        values = table.defaults()
        values.update(Config(path).sim if node == 'sim' else Config(path).controller)
        assert table.check_values(values, dims) is None


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
@pytest.mark.parametrize('namespace', ['', '/robot1'])
def test_rcl_parses_the_config_and_the_table_declares_it(ros_env, path, namespace):
    import rclpy
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    try:
        for node_name, table in TABLES.items():
            node = Node(node_name, namespace=namespace or None, context=context)
            try:
                values = table.declare(node)
                raw = yaml.safe_load(path.read_text())[f'/**/{node_name}']['ros__parameters']
                for key, value in raw.items():
                    expected = [float(v) for v in value] if isinstance(value, list) else value
                    assert values[key] == expected, f'{node_name}.{key}'
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _paper(stem):
    """Return the PAPER_EXAMPLES entry a config stem belongs to."""
    return PAPER_EXAMPLES[stem.replace('_constrained', '').replace('_disturbed', '')]


@pytest.mark.parametrize('path', PAPER_CONFIGS, ids=lambda p: p.name)
def test_configs_carry_the_paper_settings(path):
    config = Config(path)
    example = _paper(path.stem)
    sim, ctrl = config.sim, config.controller
    assert sim['model'] == ctrl['model'] == example.model
    assert sim['x0'] == list(example.x0)
    assert sim['ts'] == ctrl['ts'] == 0.01
    assert sim['integrator'] == 'euler'
    assert ctrl['initial_sequence'] == example.initial_sequence
    assert not sim['lockstep'] and not ctrl['tick_on_state'], 'configs ship in real time'
    if path.stem.endswith('_constrained'):
        assert ctrl['u_max'] == list(example.u_max)
    else:
        assert ctrl['u_max'] == []
    if path.stem == 'unicycle_constrained':
        assert ctrl['horizon'] == 100, 'M = 10 takes thousands of seconds to park'
    else:
        assert ctrl['horizon'] == example.horizon
    assert sim['process_noise'] == (example.process_noise if 'disturbed' in path.stem else 0.0)
