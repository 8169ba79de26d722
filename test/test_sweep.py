"""Tests of gradnmpc_ros.sweep: sweep files, cases, the CSV and resume, local and Dask runs."""

import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

from gradnmpc_ros import closed_loop, get_model, GradientNMPC
from gradnmpc_ros.experiment import Watch
from gradnmpc_ros.sweep import cli
from gradnmpc_ros.sweep import (columns, load_sweep, parse_sweep, read_rows, run_case, run_sweep,
                                TIMING)
from gradnmpc_ros.sweep.case import CHUNK_TICKS
from gradnmpc_ros.sweep.runner import Progress
import numpy as np
import pytest
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
# Satellite cases converge in well under a second of CPU: the workhorse of these tests.
SMALL = {'model': 'satellite', 'max_time': 3.0,
         'axes': {'horizon': [10, 30], 'u_max': [5.0, 20.0], 'seed': [0, 1]}}


def _write(tmp_path, data, name='s.yaml'):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _csv(path):
    with open(path, newline='') as stream:
        return list(csv.DictReader(stream))


def _deterministic(rows):
    return sorted(tuple((k, v) for k, v in row.items() if k not in TIMING) for row in rows)


def test_the_sweep_api_and_tool_never_import_rclpy():
    code = ('import sys\nfrom gradnmpc_ros.sweep import cli, parse_sweep, run_case\n'
            'from gradnmpc_ros.sweep import figures, ipopt, runner\n'
            'cli.build_parser()\n'
            "run_case(parse_sweep({'model': 'grimm', 'max_time': 0.1}).cases[0])\n"
            "ros = ('rclpy', 'rosidl_runtime_py')\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ros)\n"
            'assert not bad, bad\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


# -- sweep files ----------------------------------------------------------------------------

BAD_FILES = [
    ({'model': 'unicycle', 'horizn': 3}, 'horizn: unknown key'),
    ({'model': 'nope'}, "model: unknown model 'nope'"),
    ({'axes': {}}, 'model: missing'),
    ({'model': 'unicycle', 'axes': {'horizon': [10, 0]}}, 'axes.horizon: horizon must be an '
     'integer >= 1'),
    ({'model': 'unicycle', 'axes': {'horizont': [10]}}, 'axes.horizont: unknown axis'),
    ({'model': 'unicycle', 'axes': {'u_max': [-1]}}, 'axes.u_max: bounds must be > 0'),
    ({'model': 'unicycle', 'axes': {'u_max': [[1, 2, 3]]}}, 'axes.u_max: needs 2 bounds'),
    ({'model': 'unicycle', 'axes': {'h0': {'uniform': [0.1, 1]}}}, 'axes.h0.count: missing'),
    ({'model': 'unicycle', 'axes': {'h0': {'normal': [0, 1]}}}, 'axes.h0.normal: expected'),
    ({'model': 'unicycle', 'axes': {'refinement': 'gauss'}}, 'axes.refinement: must be one of'),
    ({'model': 'unicycle', 'axes': {'controller': 'mpc'}}, 'axes.controller: must be one of'),
    ({'model': 'unicycle', 'axes': {'x0': [1, 2]}}, 'axes.x0: needs 3 numbers'),
    ({'model': 'satellite', 'axes': {'x0': [0.9, 0.9, 0]}}, 'axes.x0: [0.9, 0.9, 0.0] is '
     'outside the domain'),
    ({'model': 'unicycle', 'axes': {'x0': {'box': [[0, 1]], 'count': 3}}}, 'axes.x0.box: must '
     'list 3'),
    ({'model': 'unicycle', 'axes': {'process_noise': -0.1}}, 'axes.process_noise: process_noise '
     'must be'),
    ({'model': 'unicycle', 'axes': {'seed': [0, -1]}}, 'axes.seed: must be an integer >= 0'),
    ({'model': 'unicycle', 'tolerance': 0}, 'tolerance: must be a finite number > 0'),
    ({'model': 'unicycle', 'max_time': 'long'}, 'max_time: must be a finite number'),
    ({'model': 'grimm', 'integrator': 'rk4'}, 'integrator: model'),
    ({'model': 'unicycle', 'ipopt': {'terminal': 1}}, 'ipopt.terminal: unknown key'),
    ({'model': 'unicycle', 'axes': {'horizon': []}}, 'axes.horizon: an empty list'),
    ('model: [unclosed', 'not valid YAML'),
    ('- just a list', 'a sweep file is a mapping'),
]


@pytest.mark.parametrize('data,message', BAD_FILES)
def test_a_bad_sweep_file_exits_2_with_one_line_naming_the_key(tmp_path, capsys, data, message):
    path = _write(tmp_path, data)
    assert cli.main(['run', str(path), '-o', str(tmp_path / 'out.csv')]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f'sweep: error: {path}: ')
    assert message in err
    assert not (tmp_path / 'out.csv').exists()


def test_cases_are_the_product_of_the_axes_in_file_order():
    sweep = parse_sweep({'model': 'unicycle', 'axes': {
        'horizon': [10, 30], 'u_max': [0.3, None, [1, 2]], 'seed': {'range': [0, 2]}}})
    assert len(sweep.cases) == 12
    assert [c['case'] for c in sweep.cases] == list(range(12))
    assert [(c['horizon'], c['u_max'], c['seed']) for c in sweep.cases[:4]] == [
        (10, 0.3, 0), (10, 0.3, 1), (10, None, 0), (10, None, 1)]
    assert sweep.cases[4]['u_max'] == [1.0, 2.0]
    # The unicycle's default start and initial sequence are the paper's.
    assert {tuple(c['x0']) for c in sweep.cases} == {(0.0, 5.0, 0.0)}
    assert {c['initial_sequence'] for c in sweep.cases} == {'random'}
    assert len({c['case_id'] for c in sweep.cases}) == 12


def test_random_axes_are_fixed_by_the_sweep_seed():
    spec = {'model': 'unicycle', 'axes': {
        'h0': {'uniform': [0.5, 1.0], 'count': 3},
        'x0': {'ball': {'center': [0, 0, 0], 'radius': 2.0}, 'count': 20}}}
    first, again = parse_sweep(spec), parse_sweep(spec)
    other = parse_sweep(dict(spec, seed=1))
    assert [c['case_id'] for c in first.cases] == [c['case_id'] for c in again.cases]
    assert first.axes['x0'] != other.axes['x0']
    radii = np.linalg.norm(first.axes['x0'], axis=1)
    assert radii.max() <= 2.0 and radii.min() > 0.0
    assert all(0.5 <= h <= 1.0 for h in first.axes['h0'])


def test_a_case_id_is_what_defines_the_case_not_the_last_bits_of_its_drawn_values(monkeypatch):
    # Drawn starts (a ball) and geomspace go through numpy's vector maths, whose last bits
    # differ between machines: the id hashes the rule, seed and index instead.
    from gradnmpc_ros.sweep import spec as spec_module
    spec = {'model': 'unicycle', 'axes': {
        'h0': {'geomspace': [0.5, 1.0, 2]}, 'seed': [0, 1],
        'x0': {'ball': {'center': [0, 0, 0], 'radius': 2.0}, 'count': 3}}}
    first = parse_sweep(spec)
    plain = spec_module._plain
    monkeypatch.setattr(spec_module, '_plain',
                        lambda values: [float(np.nextafter(v, np.inf)) for v in plain(values)])
    nudged = parse_sweep(spec)
    assert nudged.axes['x0'] != first.axes['x0'] and nudged.axes['h0'] != first.axes['h0']
    ids = [c['case_id'] for c in first.cases]
    assert [c['case_id'] for c in nudged.cases] == ids and len(set(ids)) == 12
    monkeypatch.setattr(spec_module, '_plain', plain)
    reseeded = [c['case_id'] for c in parse_sweep(dict(spec, seed=1)).cases]
    assert not set(reseeded) & set(ids)  # another draw of the starts
    written = dict(spec, axes=dict(spec['axes'], x0=first.axes['x0']))
    assert [c['case_id'] for c in parse_sweep(written).cases] != ids  # values as written
    nudged_by_hand = [[float(np.nextafter(v, np.inf)) for v in x] for x in first.axes['x0']]
    again = parse_sweep(dict(spec, axes=dict(spec['axes'], x0=nudged_by_hand)))
    assert not {c['case_id'] for c in again.cases} & {c['case_id'] for c in parse_sweep(
        written).cases}  # a state written in the file is hashed as written


def test_a_grid_of_initial_states_spans_the_slice():
    sweep = parse_sweep({'model': 'unicycle', 'axes': {
        'x0': {'grid': [{'linspace': [-1, 1, 3]}, [2.0, 3.0], 0.5]}}})
    assert sweep.axes['x0'] == [[x, y, 0.5] for x in (-1.0, 0.0, 1.0) for y in (2.0, 3.0)]


def test_dry_run_lists_the_axes(tmp_path, capsys):
    assert cli.main(['run', str(_write(tmp_path, SMALL)), '--dry-run']) == 0
    out = capsys.readouterr().out
    assert 'sweep s: 8 cases of model satellite' in out
    assert 'horizon: 2 value(s): 10, 30' in out


@pytest.mark.parametrize('path', sorted((REPO / 'sweeps').glob('*.yaml')), ids=lambda p: p.stem)
def test_shipped_sweeps_load(path):
    assert load_sweep(path).cases


# -- one case ---------------------------------------------------------------------------------

def test_a_case_reproduces_the_issue_table_for_the_satellite():
    sweep = parse_sweep({'model': 'satellite', 'max_time': 5.0,
                         'axes': {'horizon': [10, 30, 100], 'u_max': 20.0}})
    times = [run_case(case)['convergence_time'] for case in sweep.cases]
    assert times == pytest.approx([0.26, 0.34, 1.02])


def test_a_noise_free_case_is_one_closed_loop_call_and_stops_when_settled():
    sweep = parse_sweep({'model': 'double_chain', 'max_time': 60.0, 'tolerance': 1e-2,
                         'settle_time': 0.2, 'axes': {'horizon': 100, 'u_max': 1.0}})
    row = run_case(sweep.cases[0])
    assert row['converged'] and row['ticks'] > CHUNK_TICKS  # several chunks
    assert row['ticks'] == row['convergence_tick'] + 20  # stopped once settled for 0.2 s
    model = get_model('double_chain', ts=0.01)
    ctrl = GradientNMPC(model, 100, u_max=1.0)
    traj = closed_loop(model, ctrl, sweep.cases[0]['x0'], row['ticks'])
    assert traj.converged_tick(1e-2) == row['convergence_tick']
    assert float(np.abs(traj.inputs).max()) == row['max_abs_u']
    assert float(traj.errors()[-1]) == row['final_error']
    assert int(traj.open_loop.sum()) == row['open_loop_ticks']


def test_the_convergence_rule_is_experiments_watch():
    # A start that first dips below the tolerance, leaves it, then settles.
    sweep = parse_sweep({'model': 'satellite', 'max_time': 3.0, 'tolerance': 0.2,
                         'settle_time': 0.05, 'axes': {'horizon': 30, 'u_max': 5.0}})
    row = run_case(sweep.cases[0])
    model = get_model('satellite', ts=0.01)
    traj = closed_loop(model, GradientNMPC(model, 30, u_max=5.0), sweep.cases[0]['x0'], 300)
    watch = Watch(np.zeros(3), 0.01, 0.2, 0.05, 3.0)
    for k, state in enumerate(traj.states):
        watch.on_state(k * 0.01, state)
        if watch.converged:
            break
    assert row['converged'] and watch.converged
    assert row['convergence_time'] == pytest.approx(watch.below_since)
    assert row['ticks'] == k


def test_a_case_not_settled_by_max_time_is_not_converged():
    sweep = parse_sweep({'model': 'unicycle', 'max_time': 2.0, 'axes': {'u_max': 0.3}})
    row = run_case(sweep.cases[0])
    assert row['converged'] is False and row['convergence_tick'] is None
    assert row['ticks'] == 200 and row['final_error'] > 1e-3
    assert row['max_abs_u'] <= 0.3


def test_a_noisy_case_is_fixed_by_its_seed():
    spec = {'model': 'grimm', 'max_time': 25.0, 'tolerance': 0.1,
            'axes': {'horizon': 1, 'process_noise': 0.01, 'seed': [0, 0, 3]}}
    rows = [run_case(case) for case in parse_sweep(spec).cases]
    assert rows[0]['final_error'] == rows[1]['final_error']
    assert rows[0]['final_error'] != rows[2]['final_error']


def test_a_noisy_case_draws_each_chunk_of_1000_ticks_from_its_own_seed():
    # README: chunk j > 0 draws its noise from the seed SeedSequence((seed, j)) gives.
    spec = {'model': 'grimm', 'max_time': 25.0, 'tolerance': 0.1,
            'axes': {'horizon': 1, 'process_noise': 0.1, 'seed': 3}}
    case = parse_sweep(spec).cases[0]
    row = run_case(case)
    assert not row['converged'] and row['ticks'] == 2500  # the noise floor: never settles
    model = get_model('grimm', ts=0.01)
    ctrl = GradientNMPC(model, 1, initial_sequence=case['initial_sequence'], seed=3)
    state, inputs = case['x0'], []
    for chunk, steps in enumerate((CHUNK_TICKS, CHUNK_TICKS, 2500 - 2 * CHUNK_TICKS)):
        seed = 3 if chunk == 0 else int(np.random.SeedSequence((3, chunk)).generate_state(1)[0])
        part = closed_loop(model, ctrl, state, steps, process_noise=0.1, seed=seed)
        state = part.states[-1]
        inputs.append(part.inputs)
    assert float(np.linalg.norm(state)) == row['final_error']
    assert float(np.abs(np.concatenate(inputs)).max()) == row['max_abs_u']
    fresh = GradientNMPC(model, 1, initial_sequence=case['initial_sequence'], seed=3)
    one_call = closed_loop(model, fresh, case['x0'], 2500, process_noise=0.1, seed=3)
    assert float(np.linalg.norm(one_call.states[-1])) != row['final_error']


def test_a_case_the_controller_cannot_finish_gives_a_row_with_the_reason(monkeypatch):
    case = parse_sweep({'model': 'satellite', 'max_time': 1.0}).cases[0]

    def broken(*args, **kwargs):
        raise ValueError("model 'satellite' predicted a non-finite state")
    monkeypatch.setattr('gradnmpc_ros.sweep.case.closed_loop', broken)
    row = run_case(case)
    assert row['converged'] is False and 'non-finite' in row['error']


def test_the_ipopt_baseline_runs_the_same_case_within_the_bound():
    # A start the bounded inputs move directly (q3 = 0), which the quadratic NMPC reaches.
    sweep = parse_sweep({'model': 'satellite', 'max_time': 3.0, 'tolerance': 2e-2,
                         'axes': {'controller': ['gradient', 'ipopt'], 'u_max': 1.0,
                                  'x0': [0.3, -0.2, 0.0]}})
    gradient, ipopt = (run_case(case) for case in sweep.cases)
    assert ipopt['backend'] == 'casadi' and ipopt['error'] is None
    assert ipopt['max_abs_u'] == pytest.approx(1.0)  # the box is active, never exceeded
    assert ipopt['converged'] and gradient['converged']
    assert ipopt['open_loop_ticks'] == 0 and ipopt['tick_mean_ms'] > 0


def test_without_casadi_ipopt_cases_are_refused_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, 'casadi', None)
    spec = dict(SMALL, axes={'controller': ['gradient', 'ipopt'], 'u_max': 20.0})
    path = _write(tmp_path, spec)
    assert cli.main(['run', str(path), '-o', str(tmp_path / 'r.csv'), '-j', '1',
                     '--progress', 'none']) == 1
    err = capsys.readouterr().err
    assert 'sweep: 1 ipopt cases refused: casadi is not installed (pip install casadi)' in err
    assert [row['controller'] for row in _csv(tmp_path / 'r.csv')] == ['gradient']


# -- the CSV, resume, parallel and cluster runs ----------------------------------------------

def test_rows_are_written_as_cases_finish_and_read_back(tmp_path):
    sweep = parse_sweep(SMALL)
    summary = run_sweep(sweep, tmp_path / 'r.csv', jobs=1, progress='none')
    assert summary.complete and summary.ran == 8
    rows = read_rows(tmp_path / 'r.csv')
    assert list(rows[0]) == list(columns(('q1', 'q2', 'q3')))
    assert {row['case_id'] for row in rows} == {c['case_id'] for c in sweep.cases}
    assert all(isinstance(row['converged'], bool) for row in rows)
    again = run_sweep(sweep, tmp_path / 'r.csv', jobs=1, progress='none')
    assert again.ran == 0 and again.already_done == 8
    assert len(_csv(tmp_path / 'r.csv')) == 8


def test_a_case_id_of_digits_reads_back_as_the_same_text(tmp_path):
    from gradnmpc_ros.sweep import ResultsFile
    with ResultsFile(tmp_path / 'r.csv', ('case', 'case_id')) as results:
        for index, case_id in enumerate(('0123456789012345', '1234e56789012345')):
            results.append({'case': index, 'case_id': case_id})
    assert [row['case_id'] for row in read_rows(tmp_path / 'r.csv')] == [
        '0123456789012345', '1234e56789012345']


def test_a_partial_last_row_is_dropped_and_its_case_run_again(tmp_path, capsys):
    sweep = parse_sweep(SMALL)
    run_sweep(sweep, tmp_path / 'r.csv', jobs=1, progress='none')
    lines = (tmp_path / 'r.csv').read_text().splitlines(keepends=True)
    (tmp_path / 'r.csv').write_text(''.join(lines[:-1]) + lines[-1][:40])
    summary = run_sweep(sweep, tmp_path / 'r.csv', jobs=1, progress='none')
    assert summary.ran == 1 and 'dropped a partial last row' in capsys.readouterr().err
    rows = _csv(tmp_path / 'r.csv')
    assert len(rows) == 8 and len({row['case_id'] for row in rows}) == 8


def test_a_csv_of_another_sweep_is_refused(tmp_path, capsys):
    run_sweep(parse_sweep(SMALL), tmp_path / 'r.csv', jobs=1, progress='none')
    path = _write(tmp_path, {'model': 'grimm', 'max_time': 1.0})
    assert cli.main(['run', str(path), '-o', str(tmp_path / 'r.csv')]) == 2
    assert "its columns are not this sweep's" in capsys.readouterr().err


def test_a_killed_sweep_resumes_without_running_a_finished_case_twice(tmp_path):
    spec = {'model': 'satellite', 'max_time': 2.0,
            'axes': {'horizon': [10, 30], 'u_max': 20.0, 'seed': {'range': [0, 12]}}}
    path = _write(tmp_path, spec)
    out = tmp_path / 'r.csv'
    argv = [sys.executable, '-m', 'gradnmpc_ros.sweep.cli', 'run', str(path), '-o', str(out),
            '-j', '1', '--progress', 'none']
    child = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and (not out.exists() or len(_csv(out)) < 3):
            assert child.poll() is None, child.stdout.read()
            time.sleep(0.05)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait(10)
    before = _csv(out)
    assert 3 <= len(before) < 24
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f'{len(before)} already in' in again.stderr
    assert f'sweep s: {24 - len(before)} cases run' in again.stdout
    rows = _csv(out)
    assert len(rows) == 24 and len({row['case_id'] for row in rows}) == 24
    assert rows[:len(before)] == before


def test_ctrl_c_inside_a_compiled_kernel_still_exits_130(tmp_path, monkeypatch, capsys):
    # numba's dispatcher turns a KeyboardInterrupt raised while it loads a kernel into a
    # SystemError caused by it (seen in CI: exit 1 with a traceback instead of 130).
    import gradnmpc_ros.sweep.runner as runner
    spec = _write(tmp_path, {'model': 'satellite', 'axes': {'seed': [0]}})

    def interrupted(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as cause:
            raise SystemError('CPUDispatcher returned a result with an exception set') from cause

    monkeypatch.setattr(runner, 'run_sweep', interrupted)
    assert cli.main(['run', str(spec), '-o', str(tmp_path / 'r.csv')]) == 130
    assert 'interrupted' in capsys.readouterr().err

    def broken(*args, **kwargs):
        raise SystemError('a real one')

    monkeypatch.setattr(runner, 'run_sweep', broken)
    with pytest.raises(SystemError, match='a real one'):
        cli.main(['run', str(spec), '-o', str(tmp_path / 'r.csv')])


CTRL_C_MODULE = """
import os
import signal
import time

from gradnmpc_ros.core.systems import Satellite


def satellite(ts=0.01):
    \"\"\"The built-in satellite; the first case to start after 2 rows were written presses
    Ctrl-C (SIGINT to the sweep's process group, as a terminal does) and waits for it.\"\"\"
    rows, pressed = os.environ['SWEEP_ROWS'], os.environ['SWEEP_PRESSED']
    if os.path.exists(rows):
        with open(rows) as table:
            written = sum(1 for _ in table) - 1
        if written >= 2:
            try:
                os.close(os.open(pressed, os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                return Satellite(ts)
            os.killpg(os.getpgrp(), signal.SIGINT)
            time.sleep(60)
    return Satellite(ts)
"""


@pytest.mark.parametrize('jobs', ['1', '2'])
def test_ctrl_c_exits_130_keeping_every_finished_row(tmp_path, jobs):
    # The sweep itself presses Ctrl-C once two rows are written: it cannot finish first.
    (tmp_path / 'sweepctrlc.py').write_text(CTRL_C_MODULE)
    spec = {'model': 'sweepctrlc:satellite', 'max_time': 2.0,
            'axes': {'horizon': [10, 30], 'u_max': 20.0, 'seed': {'range': [0, 12]}}}
    out = tmp_path / 'r.csv'
    env = dict(os.environ, SWEEP_ROWS=str(out), SWEEP_PRESSED=str(tmp_path / 'pressed'),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]))
    argv = [sys.executable, '-m', 'gradnmpc_ros.sweep.cli', 'run', str(_write(tmp_path, spec)),
            '-o', str(out), '-j', jobs, '--progress', 'none']
    # A job started in the background by a non-interactive shell ignores SIGINT, and its
    # children inherit that: the sweep starts with the default, as at a terminal.
    child = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _, err = child.communicate(timeout=300)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
    assert (tmp_path / 'pressed').exists(), err
    assert child.returncode == 130, err
    assert 'sweep: interrupted; the rows written so far are kept' in err
    assert out.read_text().endswith('\n')
    rows = _csv(out)
    assert 2 <= len(rows) < 24 and len({row['case_id'] for row in rows}) == len(rows)


def test_two_local_processes_give_the_rows_of_one(tmp_path):
    sweep = parse_sweep(SMALL)
    run_sweep(sweep, tmp_path / 'one.csv', jobs=1, progress='none')
    run_sweep(sweep, tmp_path / 'two.csv', jobs=2, progress='none')
    assert _deterministic(_csv(tmp_path / 'one.csv')) == _deterministic(_csv(tmp_path / 'two.csv'))


def test_a_dask_cluster_gives_the_rows_of_a_local_run_bit_for_bit(tmp_path):
    from distributed import LocalCluster
    sweep = parse_sweep(dict(SMALL, axes=dict(SMALL['axes'], process_noise=[0.0, 1e-3])))
    run_sweep(sweep, tmp_path / 'local.csv', jobs=1, progress='none')
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        summary = run_sweep(sweep, tmp_path / 'dask.csv', scheduler=cluster.scheduler_address,
                            progress='none')
    assert summary.complete and summary.ran == 16
    local, remote = _csv(tmp_path / 'local.csv'), _csv(tmp_path / 'dask.csv')
    assert _deterministic(local) == _deterministic(remote)
    assert {row['process_noise'] for row in remote} == {'0.0', '0.001'}


WHERE_MODULE = """
import os
import pathlib

from gradnmpc_ros.core.systems import Satellite


def satellite(ts=0.01):
    \"\"\"The built-in satellite; each call leaves a file named by the calling process.\"\"\"
    folder = os.environ.get('SWEEP_WHERE')
    if folder:
        pathlib.Path(folder, str(os.getpid())).touch()
    return Satellite(ts)
"""


def test_a_dask_sweep_runs_its_cases_on_the_cluster_not_in_the_client(tmp_path, monkeypatch):
    from distributed import Client, LocalCluster
    (tmp_path / 'sweepwhere.py').write_text(WHERE_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
        [str(tmp_path)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    sweep = parse_sweep({'model': 'sweepwhere:satellite', 'max_time': 1.0,
                         'axes': {'horizon': 10, 'u_max': 20.0, 'seed': [0, 1, 2, 3]}})
    where = tmp_path / 'where'
    where.mkdir()
    monkeypatch.setenv('SWEEP_WHERE', str(where))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        with Client(cluster) as client:
            workers = set(client.run(os.getpid).values())
        summary = run_sweep(sweep, tmp_path / 'dask.csv', scheduler=cluster.scheduler_address,
                            progress='none')
    assert summary.complete and summary.ran == 4
    ran = {int(p.name) for p in where.iterdir()}
    assert ran and os.getpid() not in ran and ran <= workers, (ran, workers, os.getpid())


def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    path = _write(tmp_path, SMALL)
    assert cli.main(['run', str(path), '-o', str(tmp_path / 'r.csv'),
                     '--scheduler', 'tcp://127.0.0.1:9']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and '--scheduler tcp://127.0.0.1:9: cannot connect' in err


def test_without_dask_the_scheduler_option_is_refused_with_one_line(tmp_path, monkeypatch,
                                                                    capsys):
    monkeypatch.setitem(sys.modules, 'distributed', None)
    path = _write(tmp_path, SMALL)
    assert cli.main(['run', str(path), '-o', str(tmp_path / 'r.csv'),
                     '--scheduler', 'tcp://127.0.0.1:8786']) == 2
    assert "--scheduler needs dask.distributed (pip install 'dask[distributed]')" in \
        capsys.readouterr().err


def test_progress_has_rate_and_eta_with_tqdm_and_without(monkeypatch, capsys):
    bar = Progress(4, initial=1, style='bar', stream=sys.stderr)
    for _ in range(3):
        bar.update()
    bar.close()
    text = capsys.readouterr().err
    assert '4/4' in text and 'case/s' in text
    monkeypatch.setitem(sys.modules, 'tqdm', None)
    plain = Progress(4, initial=1, stream=sys.stderr, every=0.0)
    assert plain.style == 'plain'
    plain.started -= 2.0
    plain.update()
    line = capsys.readouterr().err
    assert line.startswith('sweep: 2/4 cases (50%), ') and 'cases/s, ETA ' in line


# -- report -------------------------------------------------------------------------------------

def test_report_writes_the_tables_and_figures_of_a_sweep(tmp_path):
    spec = {'model': 'satellite', 'max_time': 1.0, 'axes': {
        'horizon': [10, 30], 'u_max': [5.0, 20.0],
        'x0': {'grid': [{'linspace': [-0.3, 0.3, 3]}, [-0.2, 0.2], 0.5]}}}
    run_sweep(parse_sweep(spec), tmp_path / 'r.csv', jobs=1, progress='none')
    written = cli.main(['report', str(tmp_path / 'r.csv'), '-o', str(tmp_path / 'out')])
    assert written == 0
    names = sorted(p.name for p in (tmp_path / 'out').iterdir())
    assert names == ['convergence_vs_horizon.png', 'distribution.png', 'starts.png',
                     'summary.md']
    text = (tmp_path / 'out' / 'summary.md').read_text()
    rows = read_rows(tmp_path / 'r.csv')
    done = [r for r in rows if r['horizon'] == 10 and r['u_max'] == 20.0 and r['converged']]
    assert f'| M 10, u_max 20 | {len(done)}/6 |' in text
    assert '| u_max | M = 10 | M = 30 |' in text


def test_report_of_no_rows_is_one_line(tmp_path, capsys):
    run_sweep(parse_sweep(dict(SMALL, axes={})), tmp_path / 'r.csv', jobs=1, progress='none')
    (tmp_path / 'r.csv').write_text((tmp_path / 'r.csv').read_text().splitlines()[0] + '\n')
    assert cli.main(['report', str(tmp_path / 'r.csv'), '-o', str(tmp_path / 'out')]) == 2
    assert capsys.readouterr().err.strip().endswith('r.csv: no rows')


def test_docs_runs_the_shipped_sweeps_and_writes_the_index(tmp_path, monkeypatch, capsys):
    shipped = tmp_path / 'sweeps'
    shipped.mkdir()
    _write(shipped, dict(SMALL, description='tiny'), 'tiny.yaml')
    _write(shipped, dict(SMALL, axes={'horizon': 10}), 'other.yaml')
    monkeypatch.setattr(cli, 'sweep_dir', lambda: shipped)
    out = tmp_path / 'docs'
    assert cli.main(['docs', '--output', str(out), '--only', 'tiny', '-j', '1']) == 0
    assert (out / 'tiny' / 'results.csv').exists() and (out / 'tiny' / 'summary.md').exists()
    assert not (out / 'other').exists()
    index = (out / 'index.md').read_text()
    assert '## [tiny](tiny/summary.md): tiny' in index and '| u_max | M = 10 | M = 30 |' in index
    assert cli.main(['docs', '--output', str(out), '--only', 'nope']) == 2
    assert '--only nope: no such shipped sweep (other, tiny)' in capsys.readouterr().err
