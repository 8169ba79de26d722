"""Every executable's --help, and bad start-up arguments as one line and exit 2."""

import os
import pathlib
import subprocess

from gradnmpc_ros.ros import cli
from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, SIM_PARAMS
import gradnmpc_ros_entry
import pytest
import ros_harness

REPO = pathlib.Path(__file__).resolve().parents[1]


def _executables():
    """Return the names of every executable (setup.py installs these, also future ones)."""
    return sorted(gradnmpc_ros_entry.TOOLS)


EXECUTABLES = _executables()

# Words a help must show besides usage and examples: its parameters or its options.
HELP_WORDS = {
    'sim': [p.name for p in SIM_PARAMS] + ['shipped params files', 'unicycle.yaml'],
    'controller': [p.name for p in CONTROLLER_PARAMS] + ['shipped params files'],
    'experiment': ['--lockstep', '--output', 'settle_time', 'max_time', 'unicycle.yaml'],
    'record': ['--output', 'topics', 'parameter_nodes', 'chunk_size', 'compression'],
    'replay': ['--rate', '--what-if', '--set', '--remap'],
    'plot': ['--output', '--format', '--convergence'],
    'paper': ['--only', '--no-run', 'grimm_disturbed'],
    'sweep': ['run', 'report', 'shipped sweeps'],
    'reindex': ['--output', '--overwrite'],
}


def run(name, args, cwd=None, timeout=60, python_path=None):
    """Run an installed executable in the isolated environment; return the finished process."""
    env = dict(os.environ)
    env.update(ros_harness.isolated_environ())
    if python_path:
        env['PYTHONPATH'] = os.pathsep.join([str(python_path), env.get('PYTHONPATH', '')])
    return subprocess.run([str(ros_harness.executable(name))] + list(args), env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, check=False,
                          start_new_session=True)


def test_the_executables_are_found():
    assert set(HELP_WORDS) <= set(EXECUTABLES)


@pytest.mark.parametrize('name', EXECUTABLES)
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_prints_usage_parameters_and_an_example_and_exits_0(ros_env, name, flag):
    # A node that started would spin until killed: the timeout would fail the test.
    done = run(name, [flag], timeout=30)
    assert done.returncode == 0, done.stderr
    text = done.stdout
    assert text.startswith('usage: ') and 'examples:\n  ros2 run gradnmpc_ros ' in text
    assert name in text.splitlines()[0]
    for word in HELP_WORDS.get(name, ()):
        assert word in text, f'{word!r} not in `{name} {flag}`'
    assert done.stderr == ''


def _one_line_exit_2(done, *words):
    assert done.returncode == 2, done.stdout + done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert 'Traceback' not in done.stderr and 'RCLError' not in done.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


BAD_YAML = {
    'malformed': ('/**/controller:\n  ros__parameters:\n    horizon: [3\n', 'not valid YAML'),
    'a list': ('- 1\n- 2\n', 'expected node sections'),
    'value before ros__parameters': ('controller:\n  horizon: 3\n', 'ros__parameters'),
}


@pytest.mark.parametrize('name', ['sim', 'controller', 'record'])
def test_a_missing_params_file_is_one_line_naming_it(ros_env, tmp_path, name):
    done = run(name, ['--ros-args', '--params-file', 'config/unicyle.yaml'], cwd=tmp_path)
    line = _one_line_exit_2(done, 'config/unicyle.yaml', 'no such file')
    assert "did you mean 'unicycle.yaml'?" in line and 'grimm.yaml' in line


@pytest.mark.parametrize('case', sorted(BAD_YAML))
def test_a_malformed_params_file_is_one_line_naming_it(ros_env, tmp_path, case):
    text, reason = BAD_YAML[case]
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    done = run('controller', ['--ros-args', '--params-file', str(path)])
    _one_line_exit_2(done, str(path), reason)


@pytest.mark.parametrize('name, param, value, words', [
    ('controller', 'horizon', 'abc', ["horizon: must be of type integer (got string 'abc')",
                                      '-p horizon:=abc']),
    ('controller', 'h0', '-1.0', ['h0: must be > 0 (got -1)']),
    ('controller', 'actuation_delay', '10.5', ['actuation_delay: must be <= 10 (got 10.5)']),
    ('sim', 'x0', 'zero', ['x0: must be of type double_array']),
    ('record', 'chunk_size', 'big', ['chunk_size: must be of type integer', '-p chunk_size']),
])
def test_a_wrong_typed_or_out_of_range_p_is_one_line_naming_it(
        ros_env, name, param, value, words):
    done = run(name, ['--ros-args', '-p', f'{param}:={value}'])
    _one_line_exit_2(done, *words)


@pytest.mark.parametrize('name, section, known', [
    ('controller', '/**/controller', 'horizon'),
    ('sim', 'sim', 'seed'),
])
def test_an_unknown_parameter_in_a_file_is_one_line_naming_it_and_the_file(
        ros_env, tmp_path, name, section, known):
    path = tmp_path / 'typo.yaml'
    typo = known[:-1] + known[-1] * 2
    path.write_text(f'{section}:\n  ros__parameters:\n    {typo}: 3\n')
    done = run(name, ['--ros-args', '--params-file', str(path)])
    _one_line_exit_2(done, f'{typo}: no such parameter of {name}', f"did you mean '{known}'?",
                     f'in {path}', f'`{name} --help`')


def test_an_unknown_parameter_on_the_command_line_is_named_with_its_rule(ros_env):
    done = run('record', ['--ros-args', '-p', 'outptu:=x.mcap'])
    _one_line_exit_2(done, 'outptu: no such parameter of record', '-p outptu:=x.mcap')


def test_a_malformed_p_rule_is_one_line_without_rcl_source_locations(ros_env):
    line = _one_line_exit_2(run('sim', ['--ros-args', '-p', 'horizon']), "'-p horizon'")
    assert '.c:' not in line


def test_an_unknown_option_of_a_node_is_refused(ros_env):
    done = run('sim', ['--horizon', '3'])
    assert done.returncode == 2 and 'unrecognized arguments: --horizon 3' in done.stderr


def test_a_user_factory_that_does_not_take_ts_is_one_line_naming_it(ros_env, tmp_path):
    (tmp_path / 'usermodel_without_ts.py').write_text(
        'class Integrator:\n    n = 1\n    m = 1\n\n    def f(self, x, u):\n'
        '        return x + u\n')
    for name in ('sim', 'controller'):
        done = run(name, ['--ros-args', '-p', 'model:=usermodel_without_ts:Integrator'],
                   python_path=tmp_path)
        _one_line_exit_2(done, "model 'usermodel_without_ts:Integrator'", 'factory Integrator()',
                         'factory(ts=0.01)', 'keyword ts')


def test_shipped_configs_resolve_by_name_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = cli.config_dir()
    assert cli.resolve_config('unicycle.yaml') == shipped / 'unicycle.yaml'
    assert cli.resolve_config('grimm') == shipped / 'grimm.yaml'
    figure8 = shipped / 'tracking' / 'unicycle_figure8.yaml'
    assert cli.resolve_config(os.path.join('tracking', 'unicycle_figure8')) == figure8
    (tmp_path / 'unicycle.yaml').write_text('mine')
    assert cli.resolve_config('unicycle.yaml') == pathlib.Path('unicycle.yaml')
    with pytest.raises(cli.StartupError, match='sub/unicycle.yaml: no such file; for the shipped '
                       "config of that name, write just 'unicycle.yaml'"):
        cli.resolve_config(os.path.join('sub', 'unicycle.yaml'))
    source = sorted(p.name for p in (REPO / 'config').glob('*.yaml'))
    assert cli.shipped_configs() == source


def test_a_params_file_with_no_section_for_the_node_is_a_warning(probe, tmp_path):
    path = tmp_path / 'other.yaml'
    path.write_text('controler:\n  ros__parameters:\n    horizon: 3\n')
    expected = f"params file {path} has no section for node 'controller' (it has controler)"
    with ros_harness.NodeProcess('controller', ros_args=['--params-file', str(path)]) as node:
        probe.wait_for(lambda: expected in node.output(), 30, 'the warning', alive=[node])
    shipped = cli.config_dir() / 'unicycle.yaml'
    with ros_harness.NodeProcess('controller', ros_args=['--params-file', str(shipped)]) as node:
        # The first tick (after the check) warns that no state came yet.
        probe.wait_for(lambda: 'no state received yet' in node.output(), 30, 'the first tick',
                       alive=[node])
    assert 'has no section' not in node.output()
