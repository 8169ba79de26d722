"""Tests of gradnmpc_ros.logs.plot: the figures written, the convergence table, the CLI."""

import os
from pathlib import Path
import re
import subprocess
import sys

from gradnmpc_ros.logs import plot
from gradnmpc_ros.logs.figures import error_figure
from gradnmpc_ros.logs.mcap_io import LogWriter, MAGIC
from gradnmpc_ros.logs.runs import load_runs
from gradnmpc_ros.logs.timeline import (
    ACTION_MIN_TICKS, ACTION_SPAN, convergence_tick, SETTLED_FRACTION)
from mcap.reader import make_reader
import numpy as np
from plot_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix, line_of, run_data, two_run_logs, write_run)
import pytest

REPO = Path(__file__).resolve().parents[1]

two_runs = pytest.fixture(name='two_runs')(two_run_logs)


def test_plot_runs_writes_every_figure_in_the_format(two_runs, tmp_path):
    (a, _), (b, _) = two_runs
    written = plot.plot_runs([a, b], tmp_path / 'figs', fmt='svg')
    assert sorted(p.name for p in written) == ['errors.svg', 'inputs.svg', 'path.svg',
                                               'states.svg', 'step.svg']
    assert all(p.read_text().lstrip().startswith('<?xml') for p in written)


def test_convergence_tick_is_where_the_error_stays_below_the_tolerance():
    assert convergence_tick([5, 0.5, 2, 0.4, 0.3], 1.0) == 3
    assert convergence_tick([0.1, 0.2], 1.0) == 0
    assert convergence_tick([0.1, 2.0], 1.0) is None
    assert convergence_tick([], 1.0) is None


def test_convergence_table_of_a_log(two_runs):
    (a, first), _ = two_runs
    (row,) = plot.convergence_table(a, tolerance=1.5)
    expected = convergence_tick(first['state_error'], 1.5)
    assert row.converged_tick == expected and row.ticks == 50
    assert row.converged_time == pytest.approx(expected * 0.01)
    assert '| constrained | 50 |' in plot.format_convergence([row])


@pytest.mark.parametrize('goal, goals, used', [
    ((1.0, 0.0, 0.5), (), (1.0, 0.0, 0.5)),                           # the goal parameter
    ((1.0, 0.0, 0.5), ((3.0, 3.0, 0.0), (2.0, -1.0, 0.25)), (2.0, -1.0, 0.25)),  # the last sent
], ids=['parameter', 'topic'])
def test_the_error_from_states_is_to_the_goal_the_log_recorded(tmp_path, goal, goals, used):
    # No state_error topic: |x - x_d| is computed from the states and the log's own goal, not
    # the model's default (the origin) nor any config's.
    data = run_data()
    path = write_run(tmp_path / 'moved.mcap', data, with_state_error=False, goal=goal,
                     goals=goals)
    expected = np.linalg.norm(data['states'] - np.asarray(used), axis=1)
    assert np.max(np.abs(expected - np.linalg.norm(data['states'], axis=1))) > 0.1
    (row,) = plot.convergence_table(path, tolerance=1.5)
    assert (row.converged_tick, row.final_error) == (convergence_tick(expected, 1.5),
                                                     pytest.approx(expected[-1]))
    (ax,) = error_figure(load_runs(path)).axes
    np.testing.assert_allclose(line_of(ax, 'moved: actual').get_ydata(), expected)


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get(
        'PYTHONPATH', '')]), MPLBACKEND='')
    env.pop('MPLBACKEND')
    return subprocess.run([sys.executable, '-m', 'gradnmpc_ros.logs.plot', *map(str, args)],
                          capture_output=True, text=True, timeout=120, env=env)


def test_cli_writes_png_and_prints_the_files(two_runs, tmp_path):
    (a, _), _ = two_runs
    done = _cli(a, '-o', tmp_path / 'out', '--convergence', '1.0')
    assert done.returncode == 0, done.stderr
    assert (tmp_path / 'out' / 'errors.png').read_bytes()[:4] == b'\x89PNG'
    assert '| constrained |' in done.stdout


def _truncated(tmp_path):
    path = write_run(tmp_path / 'full.mcap', run_data())
    data = path.read_bytes()
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
    return tmp_path / 'cut.mcap'


def _corrupt(tmp_path):
    path = write_run(tmp_path / 'full.mcap', run_data())
    data = bytearray(path.read_bytes())
    with open(path, 'rb') as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[1]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    (tmp_path / 'corrupt.mcap').write_bytes(bytes(data))
    return tmp_path / 'corrupt.mcap'


def _file(tmp_path, data):
    path = tmp_path / 'given.mcap'
    path.write_bytes(data)
    return path


def _no_topics(tmp_path):
    with LogWriter(tmp_path / 'nothing.mcap') as writer:
        writer.add_channel('/chatter', 'std_msgs/msg/String')
    return tmp_path / 'nothing.mcap'


BAD = [
    ('missing', lambda p: p / 'missing.mcap', 'no such file'),
    ('empty', lambda p: _file(p, b''), 'empty'),
    ('not mcap', lambda p: _file(p, b'hello'), 'not an MCAP'),
    ('magic only', lambda p: _file(p, MAGIC), 'header'),
    ('truncated', _truncated, 'no MCAP footer.*--allow-truncated'),
    ('corrupt', _corrupt, 'corrupt|CRC|summary'),
    ('nothing to plot', _no_topics, 'nothing to plot'),
]


@pytest.mark.parametrize('case, make, message', BAD, ids=[b[0] for b in BAD])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, case, make, message):
    path = make(tmp_path)
    done = _cli(path, '-o', tmp_path / 'out')
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('plot: error: ')
    assert str(path) in lines[0]
    assert re.search(message, lines[0]), lines[0]


def test_cli_plots_the_complete_chunks_of_a_truncated_log_when_allowed(tmp_path):
    path = _truncated(tmp_path)
    done = _cli(path, '-o', tmp_path / 'out', '--allow-truncated')
    assert done.returncode == 0, done.stderr
    (run,) = load_runs(path, allow_truncated=True)
    assert run.truncated and 0 < len(run.state_t) < 50


def test_cli_help_exits_zero():
    done = _cli('--help')
    assert done.returncode == 0 and '--format' in done.stdout


@pytest.mark.parametrize('window, message', [
    (('--from', '0.3', '--to', '0.1'), r'--from 0.3 s is not before --to 0.1 s'),
    (('--to', '-1'), r'--to -1 is not a time >= 0 s'),
    (('--from', 'nan'), r'--from nan is not a time >= 0 s'),
    (('--from', '100'), r'nothing to plot between --from 100 s and --to the end'),
], ids=['reversed', 'negative', 'nan', 'after the end'])
def test_cli_bad_window_is_one_line_and_exit_2(two_runs, tmp_path, window, message):
    (a, _), _ = two_runs
    done = _cli(a, '-o', tmp_path / 'out', *window)
    assert done.returncode == 2, done.stdout
    assert done.stderr.strip().splitlines() == [f'plot: error: {message}']
    assert not (tmp_path / 'out').exists()


def test_cli_help_states_the_window_rule():
    text = _cli('--help').stdout
    for part in ('--from S', '--to S', f'up to {ACTION_SPAN:g} times',
                 f'{SETTLED_FRACTION:g} of its largest value', f'at least {ACTION_MIN_TICKS}',
                 '--from 0 draws the whole run'):
        assert part in ' '.join(text.split()), part


def test_the_reference_page_states_the_window_rule_of_the_code():
    text = ' '.join((REPO / 'doc' / 'record_replay_plot.md').read_text().split())
    for part in (f'each panel ends at {ACTION_SPAN:g} times the time at which',
                 f'stays below {SETTLED_FRACTION:g} of its largest value',
                 f'at least {ACTION_MIN_TICKS} ticks', '`--from 0` draws the whole run'):
        assert part in text, part
