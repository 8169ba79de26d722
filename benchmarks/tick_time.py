"""
Print the tick time of Algorithm 1 for each paper example and for the unicycle over M.

Run: ``python benchmarks/tick_time.py [--ticks N] [--repeat R]``. Each row runs the closed loop
from the paper's initial state; the times are those GradientNMPC measures per tick
(``TickDiagnostics.compute_time``). "converging" is the ticks until the state error is below 1e-3;
"all" adds the ticks after it: once the robot is parked its tick repeats bit for bit and is
replayed (a few µs), and where the state still creeps the paper's rule runs its futile 20-step
search unless ``error_tolerance`` is set (the last column sets it to 1e-9). "steady" computes one
tick of the converging phase again and again (the fourth, from the same state and plan, never
replayed) and takes the best mean of five rounds: the number least disturbed by other load on
the machine. The backend column says whether
the compiled kernels (numba) or the numpy reference ran; ``--backend numpy`` forces the latter.
"steady ×" is each row's steady time over the first row's (the unicycle at the paper's M = 10),
timed in the same run: on a shared machine the ratio holds where the microseconds do not.
"""

import argparse
import timeit

from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES
import machine
import numpy as np


def measure(name, horizon, u_max=None, ticks=300, repeat=3, error_tolerance=0.0,
            backend='auto'):
    """Return median and p99 tick time [µs], of the converging ticks, then of all ticks."""
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    times, converging = [], []
    warm_up = GradientNMPC(model, horizon, u_max=u_max, backend=backend,
                           initial_sequence=example.initial_sequence)
    closed_loop(model, warm_up, example.x0, 3)  # numba compiles (or loads its cache) here
    for _ in range(repeat):
        ctrl = GradientNMPC(model, horizon, u_max=u_max, error_tolerance=error_tolerance,
                            initial_sequence=example.initial_sequence, backend=backend)
        traj = closed_loop(model, ctrl, example.x0, ticks)
        times.append(traj.compute_time)
        converging.append(traj.compute_time[:traj.converged_tick() or ticks])
    every, early = np.concatenate(times) * 1e6, np.concatenate(converging) * 1e6
    stats = (np.median(early), np.percentile(early, 99), np.median(every),
             np.percentile(every, 99))
    return warm_up.backend, stats


def steady_tick(name, horizon, u_max=None, backend='auto', rounds=5, number=500):
    """Return the best mean time [µs] of one converging tick repeated from the same plan."""
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ctrl = GradientNMPC(model, horizon, u_max=u_max, backend=backend,
                        initial_sequence=example.initial_sequence)
    x = closed_loop(model, ctrl, example.x0, 3).states[-1]
    plan = ctrl._sequence.copy()

    def tick():
        ctrl._sequence = plan.copy()
        ctrl._repeat = None  # computed, not the replay of a repeated tick
        ctrl.step(x)
    return min(timeit.repeat(tick, number=number, repeat=rounds)) / number * 1e6


def main(argv=None):
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--ticks', type=int, default=300, help='ticks per run (default 300)')
    parser.add_argument('--repeat', type=int, default=3, help='runs per row (default 3)')
    parser.add_argument('--backend', choices=('auto', 'numpy', 'numba'), default='auto',
                        help='where rollouts, Jacobians and D_k run (default auto)')
    args = parser.parse_args(argv)
    rows = [(name, ex.horizon, None) for name, ex in PAPER_EXAMPLES.items()]
    rows += [(name, ex.horizon, ex.u_max) for name, ex in PAPER_EXAMPLES.items() if ex.u_max]
    rows += [('unicycle', horizon, None) for horizon in (20, 50, 100, 200, 500)]
    print('| example | M | u_max | backend | steady µs | steady × | converging median µs '
          '| converging p99 µs | all median µs | all p99 µs | all median µs, tolerance 1e-9 |')
    print('| --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |')
    anchor = None
    for name, horizon, u_max in rows:
        backend, stats = measure(name, horizon, u_max, args.ticks, args.repeat,
                                 backend=args.backend)
        tolerant = measure(name, horizon, u_max, args.ticks, args.repeat, 1e-9, args.backend)[1]
        bound = 'none' if u_max is None else ', '.join(f'{u:g}' for u in u_max)
        steady = steady_tick(name, horizon, u_max, args.backend)
        anchor = anchor or steady
        print(f'| {name} | {horizon} | {bound} | {backend} | {steady:.0f} | '
              f'{steady / anchor:.2f} | '
              + ' | '.join(f'{v:.0f}' for v in stats) + f' | {tolerant[2]:.0f} |', flush=True)


if __name__ == '__main__':
    machine.measured(main)
