"""
Re-seeded plans against fresh starts: convergence ticks and max |u| over many seeds.

    benchmarks/reseed.py                         # 200 seeds, reseed_candidates 1 and 4
    benchmarks/reseed.py --seeds 50 --candidates 1 2 4 8 --models unicycle

For each of the paper's models (unconstrained, the paper's horizon M) and each seed, from each
start state of ``STATES``:

* fresh: a new controller (the paper's initial sequence, that seed) started at the state;
* push: a controller with that seed run from the paper's x0 for ``--park`` ticks (state and
  plan at rounding level), then the plant moved to the state (the plan is spent: it is
  re-seeded, the remark after Theorem 1).

Each run lasts ``--ticks`` ticks of the offline core (:func:`gradnmpc_ros.closed_loop`, the
model as plant, deterministic). The table gives, per model, initial sequence, start kind and
``reseed_candidates`` K: the runs, the share that converged (|x - x_d| < 1e-3 from then on),
the convergence tick (median, p90, max over the converged runs), max |u| of each run (median,
p99, max), the share of runs in which a re-seed happened and the median compute time of tick
0 (the re-seeding tick of a push; wall time, so noisy on a shared machine). K = 1 is a single
random draw per re-seed; larger K draws K and keeps the one with the mildest predicted loop.
Models whose paper initial sequence is 'zeros' are also run with 'random' (``--initial``),
where the push is re-seeded as for the unicycle; with 'zeros' only a stalled search re-seeds.
Take figures under ``flock /work/wt/bench.lock``.
"""

import argparse
import copy
import sys
import time

import machine
import numpy as np

# Start states inside each model's domain, away from the goal (the origin) in every direction.
STATES = {
    'unicycle': [(0.0, 1.0, 0.0), (1.0, 1.0, 1.0), (3.0, -2.0, 0.3)],
    'double_chain': [(1.0, 1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 2.0, 0.0, -2.0)],
    'satellite': [(0.1, 0.1, 0.3), (-0.3, 0.2, 0.0)],
    'grimm': [(1.0, 1.0), (-2.0, 3.0)],
}
TOLERANCE = 1e-3


def runs(name, initial, seed, candidates, ticks, park):
    """Yield (kind, convergence tick or None, max |u|, re-seeded, tick 0 [s]) for one seed."""
    from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES
    example = PAPER_EXAMPLES[name]
    model = get_model(name)

    def make():
        return GradientNMPC(model, example.horizon, initial_sequence=initial, seed=seed,
                            reseed_candidates=candidates)

    parked = make()
    closed_loop(model, parked, example.x0, park)
    for state in STATES[name]:
        for kind, ctrl in (('fresh', make()), ('push', copy.deepcopy(parked))):
            traj = closed_loop(model, ctrl, state, ticks)
            yield (kind, traj.converged_tick(TOLERANCE), float(np.max(np.abs(traj.inputs))),
                   bool(np.any(traj.reseeded != '')), float(traj.compute_time[0]))


def row(label, results):
    """Format one table row from a list of (tick, max |u|, re-seeded, tick 0 [s])."""
    ticks = np.array([r[0] for r in results if r[0] is not None], dtype=float)
    peaks = np.array([r[1] for r in results])
    share = len(ticks) / len(results)
    tick_cells = (['-'] * 3 if not len(ticks) else
                  [f'{np.median(ticks):.0f}', f'{np.percentile(ticks, 90):.0f}',
                   f'{ticks.max():.0f}'])
    peak_cells = [f'{np.median(peaks):.3g}', f'{np.percentile(peaks, 99):.3g}',
                  f'{peaks.max():.3g}']
    reseeded = sum(r[2] for r in results) / len(results)
    first = 1e3 * np.median([r[3] for r in results])
    return (f'| {label} | {len(results)} | {100 * share:.0f} % | ' + ' | '.join(tick_cells)
            + ' | ' + ' | '.join(peak_cells) + f' | {100 * reseeded:.0f} % | {first:.2f} |')


def main(argv=None):
    """Print the table; return 0."""
    from gradnmpc_ros import PAPER_EXAMPLES
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=200, help='seeds 0 .. N-1 (default 200)')
    parser.add_argument('--candidates', type=int, nargs='+', default=[1, 4],
                        help='reseed_candidates values to compare (default 1 4)')
    parser.add_argument('--models', nargs='+', default=list(PAPER_EXAMPLES),
                        choices=list(PAPER_EXAMPLES))
    parser.add_argument('--initial', choices=('paper', 'random', 'both'), default='both',
                        help="initial sequence: the paper's, random, or both (default)")
    parser.add_argument('--ticks', type=int, default=200, help='ticks per run (default 200)')
    parser.add_argument('--park', type=int, default=600,
                        help='ticks from the paper x0 before the push (default 600)')
    args = parser.parse_args(argv)
    print('| model (initial sequence) start, K | runs | converged | tick median | tick p90 | '
          'tick max | max abs u median | p99 | max | re-seeded | tick 0 [ms] |')
    print('| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
          flush=True)
    started = time.monotonic()
    for name in args.models:
        paper = PAPER_EXAMPLES[name].initial_sequence
        initials = {'paper': [paper], 'random': ['random'],
                    'both': sorted({paper, 'random'}, key=lambda s: s != paper)}[args.initial]
        for initial in initials:
            for candidates in args.candidates:
                results = {'fresh': [], 'push': []}
                for seed in range(args.seeds):
                    for kind, *result in runs(name, initial, seed, candidates, args.ticks,
                                              args.park):
                        results[kind].append(result)
                for kind in ('fresh', 'push'):
                    print(row(f'{name} ({initial}) {kind}, K = {candidates}', results[kind]),
                          flush=True)
    print(f'\n{args.seeds} seeds, {time.monotonic() - started:.0f} s', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
