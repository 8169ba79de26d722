"""
Tracking error of the shipped tracking configs against the horizon M and the bound u_max.

    benchmarks/tracking.py                                  # every config, M 5 10 20
    benchmarks/tracking.py --configs unicycle_figure8 --horizons 10
    GRADNMPC_BACKEND=numpy benchmarks/tracking.py           # the numpy reference path

Each config's ``reference`` section (:func:`gradnmpc_ros.core.tracks.reference_from_config`)
is tracked by the offline core (:func:`gradnmpc_ros.closed_loop`: the model is the plant,
Euler, no noise, deterministic) from the config's x0, for the reference's duration and
``--after`` seconds more. The error is the distance to r(t_k): the position (x, y) for the
unicycle, the whole state otherwise. RMS and max are taken after the first lap (paths of
several laps: from end_time / laps), the first period (a sinusoid) or the first segment (a
states reference: from its second time). "end" is when the state comes within ``--tolerance``
of the reference's last point and stays (the reference ends at "ref end"). u_max takes the
values of ``BOUNDS``; a path is timed for the bound in "timed for" (its speed falls where the
curvature asks more turning than 0.8 omega_max), the same as the controller's except in the
row that shows a reference too fast for the bound. "ref peak" is the largest feedforward |u|
per channel, "cmd peak" the largest command; "open" counts ticks whose Armijo search found no
decrease (parked after the end, mostly). ms/tick is wall time on a shared machine (noisy).
Take figures under ``flock /work/wt/bench.lock``.
"""

import argparse
import math
import pathlib
import sys
import time

import numpy as np
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = ('unicycle_figure8', 'unicycle_square', 'double_chain_sinusoid', 'satellite_slew')
# (controller bound, bound the path is timed for) per config: the config's, a tighter one, none;
# for the paths also the tighter bound on the reference timed for the config's (not slowed).
UNICYCLE = [((1.0, 2.0),) * 2, ((0.5, 1.0),) * 2, (None, None), ((0.5, 1.0), (1.0, 2.0))]
BOUNDS = {
    'unicycle_figure8': UNICYCLE,
    'unicycle_square': UNICYCLE,
    'double_chain_sinusoid': [(None, None), ((1.0, 1.0, 1.0), None), ((0.2, 0.2, 0.2), None)],
    'satellite_slew': [((20.0, 20.0), None), ((0.2, 0.2), None), (None, None)],
}


def load(name):
    """Return (model, x0, controller parameters, reference section) of a config."""
    from gradnmpc_ros import get_model
    data = yaml.safe_load((REPO / 'config' / 'tracking' / f'{name}.yaml').read_text())
    controller = data['/**/controller']['ros__parameters']
    model = get_model(controller['model'], ts=controller['ts'])
    return model, data['/**/sim']['ros__parameters']['x0'], controller, data['reference']


def measure(name, horizon, u_max, timed_for, after, tolerance):
    """Run one config at one M and bound (path timed for ``timed_for``); return the figures."""
    from gradnmpc_ros import closed_loop, GradientNMPC
    from gradnmpc_ros.core.tracks import first_lap_end, reference_from_config, tracking_error
    model, x0, controller, section = load(name)
    reference = reference_from_config(model, section, timed_for)
    ctrl = GradientNMPC(model, horizon, u_max=u_max,
                        initial_sequence=controller['initial_sequence'], seed=controller['seed'])
    steps = int(math.ceil((reference.end_time - reference.start_time + after) / model.ts))
    start = time.perf_counter()
    run = closed_loop(model, ctrl, x0, steps, reference=reference)
    wall = time.perf_counter() - start
    errors = tracking_error(model, run.states, run.reference)
    window = errors[run.times >= first_lap_end(reference, section)]
    to_goal = np.linalg.norm(run.states - reference.goal, axis=1)
    outside = np.flatnonzero(to_goal >= tolerance)
    end_tick = 0 if not outside.size else int(outside[-1]) + 1
    feedforward = np.zeros(model.input_dim) if reference.inputs is None else \
        np.abs(reference.inputs).max(axis=0)
    return {
        'rms': float(np.sqrt(np.mean(window ** 2))), 'max': float(window.max()),
        'end': run.times[end_tick] if end_tick < len(run.times) else math.nan,
        'ref_end': reference.end_time, 'ref_peak': feedforward,
        'cmd_peak': np.abs(run.inputs).max(axis=0), 'open': int(run.open_loop.sum()),
        'tick_ms': 1e3 * wall / steps}


def cells(vector):
    """Format a vector as (a, b, ...) with three significant digits."""
    return '(' + ', '.join(f'{v:.3g}' for v in vector) + ')'


def main(argv=None):
    """Print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--configs', nargs='+', default=list(CONFIGS), choices=CONFIGS)
    parser.add_argument('--horizons', nargs='+', type=int, default=[5, 10, 20])
    parser.add_argument('--after', type=float, default=3.0,
                        help='seconds run past the reference end (default 3)')
    parser.add_argument('--tolerance', type=float, default=0.01,
                        help='distance to the last point that counts as arrived (default 0.01)')
    args = parser.parse_args(argv)
    from gradnmpc_ros.core import kernels
    print(f"backend: {'numpy' if kernels.forced_numpy() or not kernels.available() else 'numba'}"
          f'; error after the first lap, period or segment')
    print('| config | M | u_max | timed for | RMS [m] | max [m] | end [s] | ref end [s] '
          '| ref peak abs(u) | cmd peak abs(u) | open | ms/tick |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for name in args.configs:
        kind = load(name)[3]['ros__parameters']['kind']
        for u_max, timed_for in BOUNDS[name]:
            for horizon in args.horizons:
                r = measure(name, horizon, u_max, timed_for, args.after, args.tolerance)
                bound = 'none' if u_max is None else cells(u_max)
                timing = '-' if kind not in ('path', 'lemniscate') else \
                    'none' if timed_for is None else cells(timed_for)
                end = '-' if math.isnan(r['end']) else f"{r['end']:.2f}"
                print(f"| {name} | {horizon} | {bound} | {timing} | {r['rms']:.2e} | "
                      f"{r['max']:.2e} | {end} | {r['ref_end']:.2f} | {cells(r['ref_peak'])} | "
                      f"{cells(r['cmd_peak'])} | {r['open']} | {r['tick_ms']:.2f} |",
                      flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
