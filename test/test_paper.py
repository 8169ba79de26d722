"""The paper reproduction: runs over ROS, the figures, and the table that equals the core."""

import subprocess

import pytest
import ros_harness


@pytest.mark.slow
def test_paper_runs_grimm_over_ros_and_tabulates_what_the_core_predicts(ros_env, tmp_path):
    exe = str(ros_harness.executable('paper'))
    done = subprocess.run([exe, '--only', 'grimm', '--output', str(tmp_path / 'docs'),
                           '--runs', str(tmp_path / 'runs')], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    table = (tmp_path / 'docs' / 'convergence.md').read_text()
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
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    assert (tmp_path / 'again' / 'convergence.md').read_text() == table


def test_paper_without_logs_to_replot_is_a_clear_error(ros_env, tmp_path):
    exe = str(ros_harness.executable('paper'))
    done = subprocess.run([exe, '--only', 'grimm', '--no-run', '--output', str(tmp_path),
                           '--runs', str(tmp_path / 'none')], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    assert done.stderr.startswith('paper: error:') and 'Traceback' not in done.stderr
