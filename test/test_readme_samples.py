"""
Every sample output on the README's front page is what its commands print now.

Each sample sits between ``<!-- sample NAME -->`` and ``<!-- end sample NAME -->``: a bash block
of commands and a text block of what they print. The tests run those commands (``ros2 run
gradnmpc_ros EXE`` resolved as ``ros2 run`` does) and compare the output line by line. Only
what differs between two runs of the same commands is masked: log time stamps, the private
domain a tool draws, wall-clock timings, and figures at the level of rounding (a settled error
of 1e-33 is rounding noise; test_paper and test_readme state those as bounds).
"""

import difflib
import os
import pathlib
import re
import shlex
import subprocess
import sys

from gradnmpc_ros.logs.mcap_io import LogReader
import pytest
import ros_harness
from ros_harness import NodeProcess

REPO = pathlib.Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()
# Lines whose numbers differ from run to run (wall clock, drawn domains, rounding level, the
# state a real-time loop happens to be in, the states a lockstep run takes after its stop rule
# held before the nodes stop), as the start of the line or anywhere in it.
VOLATILE = ('experiment: running on', 'replay: what-if on', 'replay: what-if log',
            '  final error', '  tick compute',
            '  convergence      tick', '  max |u|', '  log ', '[demo]', 'sec:', 'nanosec:',
            'sensor_msgs.msg.JointState(')
VOLATILE_ANYWHERE = ('loaded from the disk cache in', 'compiled in')


def sample(name):
    """Return the commands (bash block) and the printed text (text block) of sample ``name``."""
    found = re.search(rf'<!-- sample {name} -->\n(.*?)<!-- end sample {name} -->', README, re.S)
    assert found, f'README has no sample {name!r}'
    body = found.group(1)
    commands = re.search(r'```bash\n(.*?)```', body, re.S)
    printed = re.search(r'```text\n(.*?)```', body, re.S)
    assert commands and printed, f'sample {name!r} needs a bash block and a text block'
    lines = commands.group(1).replace('\\\n', ' ').splitlines()
    return [line.split('  #')[0].strip() for line in lines if line.strip()], printed.group(1)


def normalized(text, volatile=VOLATILE):
    """Mask what differs between runs: time stamps, temp paths, and numbers on volatile lines."""
    out = []
    for line in text.rstrip('\n').splitlines():
        line = re.sub(r'^\[(INFO|WARN|ERROR)\] \[[0-9.]+\]', r'[\1] [T]', line.rstrip())
        if line.lstrip().startswith(tuple(v.strip() for v in volatile)) or \
                any(v in line for v in VOLATILE_ANYWHERE):
            line = re.sub(r'[-+]?\d+(\.\d+)?(e[-+]?\d+)?', '#', line)
        out.append(line)
    return '\n'.join(out)


def run_commands(commands, cwd, timeout=600):
    """Run README commands as a user would, ``ros2 run`` resolved through the ament index."""
    printed = []
    env = dict(ros_harness.isolated_environ())
    env.update(PYTHONUNBUFFERED='1')
    env = {**os.environ, **env}
    for command in commands:
        words = shlex.split(command)
        assert words[:3] == ['ros2', 'run', 'gradnmpc_ros'], command
        done = subprocess.run([str(ros_harness.executable(words[3]))] + words[4:], cwd=cwd,
                              env=env, capture_output=True, text=True, timeout=timeout,
                              check=False)
        assert done.returncode == 0, f'{command}: exit {done.returncode}\n{done.stderr}'
        printed.append(done.stdout)
    return ''.join(printed)


@pytest.mark.slow
def test_record_replay_plot_prints_what_the_readme_shows(tmp_path):
    commands, shown = sample('record-replay-plot')
    got = run_commands(commands, tmp_path)
    assert normalized(got) == normalized(shown), '\n'.join(difflib.unified_diff(
        normalized(shown).splitlines(), normalized(got).splitlines(), 'README', 'printed',
        lineterm=''))
    # and what the commands said they wrote is there
    for path in re.findall(r'(runs/\S+\.(?:mcap|png))', got):
        assert (tmp_path / path).is_file(), path
    # the what-if answered every state of the log, and the log holds every state seen (state 0
    # may be offered twice before the first command: one state, one tick, one answer)
    seen = int(re.search(r'\((\d+) states seen\)', got).group(1))
    replayed, answered = map(int, re.search(
        r'\((\d+) states of /state replayed, (\d+) what-if commands', got).groups())
    log = LogReader(tmp_path / 'runs' / 'unicycle.mcap')
    stamps = {(m.msg.header.stamp.sec, m.msg.header.stamp.nanosec)
              for m in log.messages(['/state'])}
    assert seen == answered == len(stamps) <= replayed <= seen + 1, \
        (seen, replayed, answered, len(stamps))


def test_the_front_page_is_read_in_five_minutes():
    # issue 19: at most 250 lines; the reference lives in doc/
    assert len(README.splitlines()) <= 250, len(README.splitlines())


def test_the_demo_prints_what_the_readme_shows():
    # The demo runs in real time: its convergence tick and timings vary from run to run (masked),
    # the rest of its summary is what the lockstep sample prints for the same config.
    commands, shown = sample('demo')
    assert commands == ['scripts/demo']
    demo = (REPO / 'scripts' / 'demo').read_text()
    for line in shown.splitlines():
        if line.startswith('[demo] '):
            label = line[len('[demo] '):].split()[0].rstrip(':')
            assert f'[demo] {label}' in demo, line
    _, lockstep = sample('record-replay-plot')
    # (the log's path is the demo's own folder)
    summary = [line for line in normalized(shown).splitlines()
               if line.startswith('  ') and not line.startswith('  log              ')]
    reference = normalized(lockstep.replace('lockstep', 'real time')).splitlines()
    assert summary and all(line in reference for line in summary), summary


@pytest.mark.slow
def test_a_controller_against_the_simulator_logs_what_the_readme_shows(probe):
    commands, shown = sample('sim-and-controller')
    assert commands == [
        'ros2 run gradnmpc_ros sim --ros-args --params-file unicycle.yaml',
        'ros2 run gradnmpc_ros controller --ros-args --params-file unicycle.yaml',
        'ros2 param set /controller horizon 20',
    ]
    errors = probe.collect('controller/state_error', __import__('std_msgs.msg').msg.Float64)
    with NodeProcess('sim', ros_args=['--params-file', 'unicycle.yaml']) as sim, \
            NodeProcess('controller', ros_args=['--params-file', 'unicycle.yaml']) as ctrl:
        probe.wait_for(lambda: len(errors) >= 3, 60, 'the controller acting', alive=[sim, ctrl])
        probe.set_parameters('/controller', {'horizon': 20})
        probe.wait_for(lambda: 'horizon is now 20' in ctrl.output(), 30, 'the change logged',
                       alive=[ctrl])
        logged = normalized(sim.output() + ctrl.output()).splitlines()
    forced_numpy = os.environ.get('GRADNMPC_BACKEND') == 'numpy'
    for line in normalized(shown).splitlines():
        if line.startswith('[INFO]') and not (forced_numpy and 'numba kernels' in line):
            assert line in logged, f'{line!r} not in\n' + '\n'.join(logged)
    assert 'Set parameter successful' in shown


def _echo_yaml(message):
    """Render a message the way ``ros2 topic echo`` prints it (YAML, fields in order)."""
    import yaml

    def plain(value):
        if hasattr(value, 'get_fields_and_field_types'):
            return {name: plain(getattr(value, name))
                    for name in value.get_fields_and_field_types()}
        if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            return [plain(item) for item in value]
        return value
    return yaml.dump(plain(message), default_flow_style=False, sort_keys=False) + '---\n'


@pytest.mark.slow
def test_a_headless_simulator_echoes_what_the_readme_shows(probe):
    from sensor_msgs.msg import JointState
    commands, shown = sample('headless-sim')
    assert commands == ['ros2 run gradnmpc_ros sim --ros-args -p model:=unicycle',
                        'ros2 topic echo --once /state']
    states = probe.collect('state', JointState)
    with NodeProcess('sim', params={'model': 'unicycle'}) as sim:
        probe.wait_for(lambda: len(states) >= 1, 60, 'a state', alive=[sim])
    assert normalized(_echo_yaml(states[0])) == normalized(shown)


@pytest.mark.slow
def test_the_rclpy_lines_that_stand_in_for_the_cli_work_as_shown(probe, tmp_path):
    block = re.search(r'<!-- sample no-cli -->\n```python\n(.*?)```\n\n?```text\n(.*?)```',
                      README, re.S)
    assert block, 'README has no no-cli sample'
    script = tmp_path / 'cli.py'
    script.write_text(block.group(1))
    errors = probe.collect('controller/state_error', __import__('std_msgs.msg').msg.Float64)
    with NodeProcess('sim', ros_args=['--params-file', 'unicycle.yaml']) as sim, \
            NodeProcess('controller', ros_args=['--params-file', 'unicycle.yaml']) as ctrl:
        probe.wait_for(lambda: len(errors) >= 3, 60, 'the controller acting', alive=[sim, ctrl])
        with NodeProcess([sys.executable, str(script)]) as cli:
            assert cli.wait(120) == 0, cli.output()
            got = cli.output()
        assert probe.get_parameters('/controller', ['horizon']) == {'horizon': 20}
    assert normalized(got) == normalized(block.group(2))
