"""
Rounding: how far the README's computed figures move when only the last bits of the arithmetic do.

    benchmarks/rounding.py                                  # 5 perturbations, minutes
    benchmarks/rounding.py --coretypes Sandybridge Nehalem Prescott --long

Each perturbation runs this script again (``--measure``) in a child process with one change
that moves the rounding and nothing else: none (the reference), the numpy backend
(``GRADNMPC_BACKEND=numpy``), numba compiling for a generic x86-64 (``NUMBA_CPU_NAME=generic``),
a relative jitter of 1e-12 of every start state (with either backend), and each ``--coretypes``
entry as ``OPENBLAS_CORETYPE`` with either backend (kernels of the installed OpenBLAS that this
CPU can run; by hand only, never in tests or CI, and not where the machine already sets it).
Combinations move the saturated runs furthest (on an AMD EPYC: numpy with Nehalem's kernels
gave the constrained unicycle 3909 ticks against 2908 by default). The child runs the offline
core on every shipped config as `paper` does (reseed off, to 1e-3: tick, max |u|, the largest
error once settled) and as shipped (to its experiment tolerance: tick, re-seeds; and to
1e-3), the offline one-tick-delay table, and with ``--long`` the constrained unicycle at
M = 10 (400,000 ticks: the tick it parks, |x| at 100, 1000, 2000 s).

The table gives each figure under every perturbation and its range. A figure with one value
in every column is stated exactly in the README; the saturated runs' ticks are stated by their
range, widened (``ROUNDING_SPREAD`` in gradnmpc_ros/paper.py), and settled errors by a bound.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
NUMPY = {'GRADNMPC_BACKEND': 'numpy'}
PERTURBATIONS = (('default', {}, 0.0), ('numpy', NUMPY, 0.0),
                 ('generic', {'NUMBA_CPU_NAME': 'generic'}, 0.0), ('jitter', {}, 1e-12),
                 ('numpy, jitter', NUMPY, 1e-12))


def jittered(x0, scale):
    """Return x0 times (1 + scale r), r uniform in [-1, 1] from a fixed seed."""
    x0 = np.asarray(x0, dtype=float)
    return x0 * (1.0 + scale * np.random.default_rng(0).uniform(-1.0, 1.0, x0.shape))


def measure(scale, long):
    """Return {figure: value} of this process's rounding."""
    from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES
    from gradnmpc_ros.experiment import Config
    from gradnmpc_ros.paper import core_loop, offline_tick
    sys.path.insert(0, str(REPO / 'benchmarks'))
    from delay import offline_ticks
    figures = {}
    for path in sorted((REPO / 'config').glob('*.yaml')):
        config = Config(path)
        config.sim['x0'] = jittered(config.sim['x0'], scale)
        ticks = int(round(config.experiment['max_time'] / config.controller['ts']))
        tick, max_u, settled, _ = offline_tick(config, 1e-3, ticks)
        figures.update({f'{path.stem}: tick': tick, f'{path.stem}: max abs u': f'{max_u:.3g}',
                        f'{path.stem}: settled error': settled})
        shipped, _ = core_loop(config, ticks, shipped=True)
        figures.update({
            f'{path.stem} as shipped: tick': shipped.converged_tick(
                config.experiment['tolerance']),
            f'{path.stem} as shipped: tick to 1e-3': shipped.converged_tick(1e-3),
            f'{path.stem} as shipped: re-seeds': int(np.count_nonzero(shipped.reseeded != ''))})
    for name, example in PAPER_EXAMPLES.items():
        for label, tick in zip(('no delay', '1-tick delay', 'compensated'),
                               offline_ticks(name, jittered(example.x0, scale))):
            figures[f'{name}, {label}: tick'] = tick
    if long:
        model = get_model('unicycle', ts=0.01)
        ctrl = GradientNMPC(model, 10, u_max=(0.3, 0.3), initial_sequence='random', seed=0,
                            reseed='off')
        traj = closed_loop(model, ctrl, jittered((0.0, 5.0, 0.0), scale), 400000)
        figures['unicycle M = 10, u_max 0.3: tick'] = traj.converged_tick(1e-3)
        for seconds in (100, 1000, 2000):
            figures[f'unicycle M = 10, u_max 0.3: |x| at {seconds} s'] = \
                f'{traj.errors()[seconds * 100]:.2g}'
    figures['backend'] = ctrl.backend if long else GradientNMPC(get_model('grimm'), 1).backend
    return figures


def run_child(env, scale, long):
    """Measure in a child process with ``env`` added; return its figures or the failure."""
    argv = [sys.executable, __file__, '--measure', '--jitter', repr(scale)] + \
        (['--long'] if long else [])
    done = subprocess.run(argv, env={**os.environ, **env}, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    if done.returncode:
        return None, f'exit {done.returncode}: {done.stderr.strip().splitlines()[-1:]}'
    return json.loads(done.stdout), None


def spread(values):
    """Return the range of a figure's values ('-' for None, numbers as min-max)."""
    known = [v for v in values if v is not None]
    if not known:
        return '-'
    if isinstance(known[0], str):
        return ', '.join(sorted(set(map(str, values))))
    low, high = [f'{v:.2g}' if isinstance(v, float) else str(v) for v in (min(known), max(known))]
    text = low if low == high else f'{low} - {high}'
    return text + (', not converged' if len(known) < len(values) else '')


def main(argv=None):
    """Measure under every perturbation and print the figures with their range."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--coretypes', nargs='*', default=[], help='OPENBLAS_CORETYPE values')
    parser.add_argument('--long', action='store_true', help='also the M = 10 unicycle')
    parser.add_argument('--measure', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--jitter', type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(args.jitter, args.long)))
        return 0
    if args.coretypes and 'OPENBLAS_CORETYPE' in os.environ:
        print('rounding: OPENBLAS_CORETYPE is set on this machine; leaving it alone')
        args.coretypes = []
    runs = list(PERTURBATIONS)
    for name in args.coretypes:     # the BLAS kernels matter most on the numpy path: both
        runs += [(name, {'OPENBLAS_CORETYPE': name}, 0.0),
                 (f'numpy, {name}', {**NUMPY, 'OPENBLAS_CORETYPE': name}, 0.0)]
    results = {}
    for label, env, scale in runs:
        figures, failure = run_child(env, scale, args.long)
        if failure:
            print(f'rounding: {label} failed ({failure}); left out')
        else:
            results[label] = figures
            print(f'rounding: {label} measured ({figures["backend"]})', flush=True)
    labels = list(results)
    print('| figure | ' + ' | '.join(labels) + ' | range |')
    print('| --- |' + ' ---: |' * (len(labels) + 1))
    for figure in results[labels[0]]:
        if figure == 'backend':
            continue
        values = [results[label][figure] for label in labels]
        cells = ['-' if v is None else (f'{v:.2g}' if isinstance(v, float) else str(v))
                 for v in values]
        print(f'| {figure} | ' + ' | '.join(cells) + f' | {spread(values)} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
