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
    assert set(arguments) == {'config', 'namespace', 'robots', 'processes', 'record', 'output',
                              'managed', 'autostart'}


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


# -- the launch description run on stand-ins of launch and launch_ros (not installable) -------

class Action:
    """A stand-in of any launch or launch_ros class: it keeps what it was made with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(Action):
    """The stand-in of launch's substitution: performs to the context's value."""

    def perform(self, context):
        return context[self.args[0]]


def stand_ins(lifecycle=True):
    """Return the modules of launch (and, if ``lifecycle``, launch_ros' lifecycle parts)."""
    import types
    kinds = {
        'launch': ['LaunchDescription'],
        'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction', 'EmitEvent',
                           'RegisterEventHandler', 'LogInfo'],
        'launch.conditions': ['IfCondition'],
        'launch.substitutions': [],
        'launch.events': [],
        'launch_ros': [],
        'launch_ros.actions': ['Node', 'LifecycleNode'],
    }
    if lifecycle:
        kinds.update({'launch_ros.event_handlers': ['OnStateTransition'],
                      'launch_ros.events': [], 'launch_ros.events.lifecycle': ['ChangeState']})
    modules = {}
    for name, classes in kinds.items():
        module = types.ModuleType(name)
        for cls in classes:
            setattr(module, cls, type(cls, (Action,), {}))
        modules[name] = module
    modules['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    modules['launch.events'].matches_action = lambda action: ('matches', action)
    if not lifecycle:
        modules['launch_ros.actions'].LifecycleNode = None  # no lifecycle part to use
    return modules


def launched(monkeypatch, lifecycle=True, **arguments):
    """Run the unicycle example's launch description with ``arguments``; return its actions."""
    import importlib
    import sys
    for name, module in stand_ins(lifecycle).items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.delitem(sys.modules, 'gradnmpc_ros.launch_description', raising=False)
    shared = importlib.import_module('gradnmpc_ros.launch_description')
    monkeypatch.setitem(sys.modules, shared.__name__, shared)  # gone again after the test
    description = shared.example_launch_description('unicycle')
    declared = [a for a in description.args[0] if type(a).__name__ == 'DeclareLaunchArgument']
    context = {a.args[0]: a.kwargs['default_value'] for a in declared}
    context.update({key: str(value) for key, value in arguments.items()})
    opaque = [a for a in description.args[0] if type(a).__name__ == 'OpaqueFunction']
    return opaque[0].kwargs['function'](context)


def by_kind(actions, kind):
    """Return the actions of one stand-in class."""
    return [a for a in actions if type(a).__name__ == kind]


def test_plain_launch_needs_no_lifecycle_part_of_launch_ros(monkeypatch):
    actions = launched(monkeypatch, lifecycle=False)
    assert [a.kwargs['executable'] for a in by_kind(actions, 'Node')] == [
        'sim', 'controller', 'record']
    assert not by_kind(actions, 'EmitEvent') and not by_kind(actions, 'RegisterEventHandler')


def test_managed_launch_brings_the_simulator_up_then_the_controller(monkeypatch):
    from lifecycle_msgs.msg import Transition
    actions = launched(monkeypatch, managed='true')
    nodes = {a.kwargs['executable']: a for a in by_kind(actions, 'LifecycleNode')}
    assert set(nodes) == {'sim', 'controller'}
    assert all(node.kwargs['arguments'] == ['--managed'] for node in nodes.values())
    assert [a.kwargs['executable'] for a in by_kind(actions, 'Node')] == ['record']

    def request(emit):
        event = emit.kwargs['event'].kwargs
        return event['lifecycle_node_matcher'][1], event['transition_id']

    first = [request(e) for e in by_kind(actions, 'EmitEvent')]
    assert first == [(nodes['sim'], Transition.TRANSITION_CONFIGURE)]
    chain = []
    for register in by_kind(actions, 'RegisterEventHandler'):
        handler = register.args[0].kwargs
        chain.append((handler['target_lifecycle_node'], handler['start_state'],
                      handler['goal_state'], *request(handler['entities'][0])))
    assert chain == [
        (nodes['sim'], 'configuring', 'inactive', nodes['sim'], Transition.TRANSITION_ACTIVATE),
        (nodes['sim'], 'activating', 'active', nodes['controller'],
         Transition.TRANSITION_CONFIGURE),
        (nodes['controller'], 'configuring', 'inactive', nodes['controller'],
         Transition.TRANSITION_ACTIVATE),
    ]


def test_managed_launch_without_autostart_leaves_them_unconfigured(monkeypatch):
    actions = launched(monkeypatch, managed='true', autostart='false')
    assert len(by_kind(actions, 'LifecycleNode')) == 2
    assert not by_kind(actions, 'EmitEvent') and not by_kind(actions, 'RegisterEventHandler')


def test_a_managed_fleet_is_started_with_the_flag(monkeypatch):
    actions = launched(monkeypatch, managed='true', robots=3)
    (fleet,) = by_kind(actions, 'Node')
    assert fleet.kwargs['executable'] == 'fleet' and '--managed' in fleet.kwargs['arguments']


def test_a_managed_value_that_is_no_boolean_is_named(monkeypatch):
    with pytest.raises(RuntimeError, match='launch argument managed must be true or false'):
        launched(monkeypatch, managed='yes please')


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
