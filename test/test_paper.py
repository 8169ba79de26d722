"""The paper reproduction: runs over ROS, the figures, and the table that equals the core."""

import io
import pathlib
import re
import subprocess

import docs_text
from gradnmpc_ros.experiment import Config
from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.paper import error_cell, expected, format_table, logged_backend, paper_exact, \
    ROUNDING_SPREAD, spread_holds, tick_cells, verdict
import pytest
import ros_harness

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / 'config'


@pytest.mark.slow
def test_paper_runs_grimm_over_ros_and_tabulates_what_the_core_predicts(ros_env, tmp_path):
    exe = str(ros_harness.executable('paper'))
    done = subprocess.run([exe, '--only', 'grimm', '--output', str(tmp_path / 'docs'),
                           '--runs', str(tmp_path / 'runs')], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'grimm: converged in' in done.stdout
    assert 'grimm_disturbed: not converged to 0.001, as expected: state noise 0.01 keeps the ' \
        'error at the noise level' in done.stdout
    table = (tmp_path / 'docs' / 'convergence.md').read_text()
    backend = ros_harness.expected_backend()  # the ROS run's from its log, the core's its own
    assert f'Backend: ROS {backend}; core {backend}.' in table.splitlines()[0]
    assert f'(backend {backend}) ->' in done.stdout
    rows = {line.split('|')[3].strip(): [cell.strip() for cell in line.split('|')]
            for line in table.splitlines() if line.startswith('| grimm')}
    assert set(rows) == {'grimm', 'grimm_disturbed'}
    nominal = rows['grimm']
    assert nominal[7] == nominal[9] == '19'   # ROS tick equals the core's tick
    assert rows['grimm_disturbed'][7] == '-'   # noise keeps it near, not below, 1e-3
    figures = tmp_path / 'docs' / 'figures' / 'grimm'
    expected = ['errors.png', 'inputs.png', 'states.png', 'step.png']
    assert sorted(p.name for p in figures.iterdir() if p.is_file()) == expected
    for run in ('grimm', 'grimm_disturbed'):
        assert sorted(p.name for p in (figures / run).iterdir()) == expected
    again = subprocess.run([exe, '--only', 'grimm', '--no-run', '--output',
                            str(tmp_path / 'again'), '--runs', str(tmp_path / 'runs')],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    assert (tmp_path / 'again' / 'convergence.md').read_text() == table


def test_paper_without_logs_to_replot_is_a_clear_error(ros_env, tmp_path):
    exe = str(ros_harness.executable('paper'))
    done = subprocess.run([exe, '--only', 'grimm', '--no-run', '--output', str(tmp_path),
                           '--runs', str(tmp_path / 'none')], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    assert done.stderr.startswith('paper: error:') and 'Traceback' not in done.stderr


def test_the_table_says_the_backend_each_side_reported(tmp_path):
    # The ROS side's from the log (what the controller said on /diagnostics, as the recorder
    # stored it), the core's its own; a log without the record says so.
    with mcap_io.LogWriter(tmp_path / 'said.mcap') as writer:
        writer.add_metadata(mcap_io.BACKEND_METADATA, {'/controller': 'numba'})
        writer.add_metadata(mcap_io.BACKEND_METADATA, {'/controller': 'numpy (why)'})
    with mcap_io.LogWriter(tmp_path / 'silent.mcap'):
        pass
    said = {'ROS': {logged_backend(tmp_path / name) for name in ('said.mcap', 'silent.mcap')},
            'core': {'numba'}}
    assert said['ROS'] == {'numpy (why)', 'not recorded'}
    assert format_table([], 1e-3, said).splitlines()[0].endswith(
        'Backend: ROS not recorded, numpy (why); core numba.')


@pytest.mark.parametrize('stem, code, ok, words', [
    ('grimm', 0, True, 'converged'),
    ('grimm', 1, False, 'FAILED (experiment exit 1'),
    ('grimm_disturbed', 1, True, 'not converged to 0.001, as expected: state noise 0.01'),
    ('grimm_disturbed', 0, True, 'converged'),
    ('grimm_disturbed', 2, False, 'FAILED (experiment exit 2'),
    ('grimm_disturbed', 3, False, 'FAILED, the log is incomplete: INCOMPLETE LOG (/cmd: 269'),
])
def test_only_the_noisy_example_may_miss_the_tolerance(stem, code, ok, words):
    config = Config(CONFIGS / f'{stem}.yaml')
    assert expected(config, code) == ok
    said = (f'experiment {stem}.yaml: INCOMPLETE LOG (/cmd: 269 lost): the run did not '
            'converge as the watcher saw it, its log does not hold it')
    assert verdict(config, code, 1e-3, said).startswith(words)


def test_a_saturated_run_outside_its_stated_spread_is_printed_as_it_is_and_fails():
    out = io.StringIO()
    first, last = ROUNDING_SPREAD['unicycle_constrained']
    assert spread_holds('unicycle_constrained', first, last, out)
    assert tick_cells('unicycle_constrained', first, 0.01) == (f'{first}-{last}', '25-50')
    assert not spread_holds('unicycle_constrained', last + 1, last + 1, out)
    assert tick_cells('unicycle_constrained', last + 1, 0.01) == (str(last + 1), '50.01')
    assert not spread_holds('unicycle_constrained', None, first, out)   # a log cut short
    assert 'OUTSIDE the stated 2500-5000' in out.getvalue()
    assert spread_holds('grimm', 19, 20, out) and tick_cells('grimm', 19, 0.01) == ('19', '0.19')
    # settled errors as bounds; a run that does not converge keeps its 2 digits
    assert error_cell(3e-14, 3e-14) == '< 1e-12' and error_cell(0.0, 1e-28) == '< 1e-20'
    assert error_cell(0.016, None) == '0.016' and error_cell(2e-12, 2e-12) == '2e-12'


def readme_convergence_row(stem):
    """Return the README's convergence-table row of a run, by column name."""
    readme = docs_text.DOCS
    lines = readme.split('<!-- convergence -->\n')[1].split('<!-- end')[0].strip().splitlines()
    names = [cell.strip() for cell in lines[0].strip('|').split('|')]
    for line in lines[2:]:
        row = dict(zip(names, (cell.strip() for cell in line.strip('|').split('|'))))
        if row['run'] == stem:
            return row
    raise AssertionError(f'no README row {stem}')


@pytest.mark.slow
@pytest.mark.parametrize('stem', ['unicycle_constrained', 'double_chain_constrained'])
def test_the_long_rows_ros_tick_is_what_experiment_gives_in_lockstep(ros_env, tmp_path, stem):
    # The long saturated runs (thousands of ticks; the README states their tick's spread over
    # rounding): the lockstep test compares only their first 150 states, so run them whole, as
    # `paper` does (reseed off, to 1e-3), against the core on this machine, exactly.
    from test_readme import core_run, first_tick_below, tick_spread
    first, last = tick_spread(readme_convergence_row(stem)['core: tick'])
    config, errors, _ = core_run(stem, last + 1000)
    core_tick = first_tick_below(errors, 1e-3)
    assert core_tick is not None and first <= core_tick <= last, core_tick
    done = subprocess.run([str(ros_harness.executable('experiment')),
                           str(paper_exact(CONFIGS / f'{stem}.yaml', tmp_path)), '--lockstep',
                           '--tolerance', '1e-3', '--no-record'], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    tick = re.search(r'convergence\s+tick (\d+)', done.stdout)
    assert tick and int(tick.group(1)) == core_tick, done.stdout
    # The run stops soon after the settle time (however soon the watcher sees it): its final
    # error is one the core's closed loop takes from then on.
    settled = errors[core_tick + int(round(
        config.experiment['settle_time'] / config.controller['ts'])):]
    # Compared as the summary prints it (3 digits): rounding its 3 digits again to 2 could
    # give another number than the core's error rounded once (1.9466e-60: '1.95e-60', '2e-60').
    final = re.search(r'final error\s+(\S+)', done.stdout).group(1)
    assert final in {f'{e:.3g}' for e in settled}, done.stdout
