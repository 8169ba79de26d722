"""
One sweep case: the core's offline closed loop to convergence or the time cap, one row.

The rule is the one of ``experiment`` and ``plot``: the run stops once the state error |x_k - x_d|
has stayed below ``tolerance`` (strictly) for ``settle_time`` simulated seconds (experiment's stop
rule, :attr:`gradnmpc_ros.experiment.watch.Watch.converged`), and the convergence tick is
:func:`gradnmpc_ros.logs.timeline.convergence_tick` of the errors up to there, the function
``experiment`` and ``plot --convergence`` share. A case not settled by ``max_time`` is not
converged.
"""

import functools
import math
import time

import numpy as np

from .ipopt import BaselineUnavailable
from ..core import closed_loop, get_model, GradientNMPC, kernels
from ..logs.timeline import convergence_tick

__all__ = ['columns', 'BaselineUnavailable', 'CHUNK_TICKS', 'PARAMETERS', 'RESULTS', 'run_case',
           'TIMING']

# The closed loop runs in chunks of this many ticks so a settled run stops early. The first
# chunk's noise has the case's seed, chunk j > 0 the seed drawn from SeedSequence((seed, j)):
# a noise-free case is bit for bit one closed_loop() call, a noisy one is fixed by its seed.
CHUNK_TICKS = 1000
PARAMETERS = ('case', 'case_id', 'model', 'controller', 'horizon', 'u_max', 'h0', 'h_min',
              'refinement', 'initial_sequence', 'initial_scale', 'reseed', 'process_noise',
              'seed')
SETTINGS = ('ts', 'integrator', 'tolerance', 'settle_time', 'max_time')
RESULTS = ('backend', 'converged', 'convergence_tick', 'convergence_time', 'max_abs_u',
           'final_error', 'ticks', 'open_loop_ticks', 'tick_mean_ms', 'tick_p99_ms',
           'case_seconds', 'error')
# Wall-clock columns: the only ones that differ between two runs of the same case.
TIMING = ('tick_mean_ms', 'tick_p99_ms', 'case_seconds')


def columns(state_labels):
    """Return the CSV columns of a sweep whose model has these state labels."""
    return PARAMETERS + tuple(f'x0_{label}' for label in state_labels) + SETTINGS + RESULTS


def run_case(case):
    """
    Run one case (a dict from :attr:`Sweep.cases`) and return its row (a dict of columns).

    Deterministic for the case's parameters except the wall-clock columns :data:`TIMING`.
    A case the controller cannot finish (e.g. a non-finite prediction) gives a row with
    ``converged = False`` and the reason in ``error``; :class:`BaselineUnavailable` is raised
    for an IPOPT case without casadi.
    """
    started = time.perf_counter()
    model = get_model(case['model'], ts=case['ts'])
    controller = _controller(case, model)
    row = {key: case[key] for key in PARAMETERS + SETTINGS}
    row['u_max'] = math.inf if case['u_max'] is None else case['u_max']
    if isinstance(row['u_max'], list):
        row['u_max'] = ' '.join(repr(float(v)) for v in row['u_max'])
    row.update({f'x0_{label}': float(v) for label, v in zip(model.state_labels, case['x0'])})
    row.update(dict.fromkeys(RESULTS))
    row['backend'] = getattr(controller, 'backend', 'numpy')
    try:
        row.update(_simulate(case, model, controller))
    except (ValueError, ArithmeticError) as exc:
        row.update(converged=False, error=' '.join(str(exc).split()))
    row['case_seconds'] = time.perf_counter() - started
    return row


def _controller(case, model):
    if case['controller'] == 'ipopt':
        from .ipopt import IpoptNMPC
        weights = case['ipopt']
        return IpoptNMPC(model, case['horizon'], u_max=case['u_max'], goal=case['goal'],
                         initial_sequence=case['initial_sequence'], seed=case['seed'],
                         initial_scale=case['initial_scale'], **weights)
    _warm_up(case['model'], case['ts'], case['backend'])
    return GradientNMPC(model, case['horizon'], u_max=case['u_max'], goal=case['goal'],
                        h0=case['h0'], h_min=case['h_min'], refinement=case['refinement'],
                        initial_sequence=case['initial_sequence'], seed=case['seed'],
                        initial_scale=case['initial_scale'], reseed=case['reseed'],
                        backend=case['backend'])


@functools.lru_cache(maxsize=None)
def _warm_up(model_name, ts, backend):
    """Compile (or load) the model's kernels once per process, outside the timed ticks."""
    if backend != 'numpy':
        kernels.warm_up(get_model(model_name, ts=ts))


def _simulate(case, model, controller):
    """Run chunks of closed_loop() until the error settles or max_time; return the results."""
    ts, tolerance = model.ts, case['tolerance']
    settle, max_ticks = case['settle_time'] - 1e-9, int(math.floor(case['max_time'] / ts + 1e-9))
    goal = controller.goal
    state = np.asarray(case['x0'], dtype=float)
    below = 0 if np.linalg.norm(state - goal) < tolerance else None
    settled = 0 if below is not None and settle <= 0 else None
    parts, done = [], 0
    while settled is None and done < max_ticks:
        steps = min(CHUNK_TICKS, max_ticks - done)
        seed = case['seed'] if not parts else int(
            np.random.SeedSequence((case['seed'], len(parts))).generate_state(1)[0])
        part = closed_loop(model, controller, state, steps, process_noise=case['process_noise'],
                           seed=seed, integrator=case['integrator'], substeps=case['substeps'])
        for k, error in enumerate(part.errors()[1:], start=done + 1):
            if not error < tolerance:
                below = None
            elif below is None:
                below = k
            if below is not None and (k - below) * ts >= settle:
                settled = k
                break
        keep = steps if settled is None else settled - done
        parts.append((part.inputs[:keep], part.open_loop[:keep], part.compute_time[:keep],
                      part.errors()[1:keep + 1]))
        state = part.states[-1]
        done += steps if settled is None else keep
    ticks = done if settled is None else settled
    inputs = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, model.input_dim))
    times = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
    errors = np.concatenate([[np.linalg.norm(np.asarray(case['x0'], dtype=float) - goal)]]
                            + [p[3] for p in parts])
    final = errors[-1]
    tick = None if settled is None else convergence_tick(errors, tolerance)
    return {
        'converged': settled is not None,
        'convergence_tick': tick,
        'convergence_time': None if tick is None else tick * ts,
        'max_abs_u': float(np.abs(inputs).max()) if inputs.size else 0.0,
        'final_error': float(final),
        'ticks': int(ticks),
        'open_loop_ticks': int(sum(int(np.count_nonzero(p[1])) for p in parts)),
        'tick_mean_ms': float(times.mean() * 1e3) if times.size else None,
        'tick_p99_ms': float(np.percentile(times, 99) * 1e3) if times.size else None,
    }
