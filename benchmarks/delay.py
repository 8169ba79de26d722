"""
Actuation delay: convergence ticks in real time against lockstep, and a one-tick delay offline.

    benchmarks/delay.py                          # both tables, every config, 1 real-time run each
    benchmarks/delay.py --offline                # only the offline table (seconds)
    benchmarks/delay.py config/unicycle.yaml --runs 3
    benchmarks/delay.py --quick --runs 2         # no real-time runs of the constrained ones

Real time: the installed ``experiment`` runs each config in lockstep once (the reference tick),
then ``--runs`` times in real time with the controller's ``delay_compensation`` true and false
(a copy of the config with that one change), and prints the convergence ticks and the ratio to
lockstep; the goal is at most 1.5. On a private domain (localhost only) of its own (held: no
other run on the machine shares it). Configs whose runs are long in simulated time (the
constrained double chain, 120-200 s) take as long in real time.

Offline: each paper example through ``closed_loop`` with no delay, a one-tick actuation delay
uncompensated, and compensated (``GradientNMPC.step(x, pending)``).
"""

import argparse
import pathlib
import re
import subprocess
import sys
import tempfile

from gradnmpc_ros.ros.isolation import private_domain
import machine
import yaml

REPO = pathlib.Path(__file__).resolve().parents[1]
TICK = re.compile(r'convergence\s+tick (\d+)')
QUICK_SECONDS = 5.0  # [simulated s] --quick runs in real time only the configs faster than this


def experiment_tick(config, mode, extra=None, work=None):
    """Run ``experiment`` on a config (with controller overrides); return its tick or None."""
    from gradnmpc_ros.processes import executable
    path = pathlib.Path(config)
    if extra:
        data = yaml.safe_load(path.read_text())
        for key, section in data.items():
            if key.endswith('controller'):
                section['ros__parameters'].update(extra)
        path = pathlib.Path(work) / path.name
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    done = subprocess.run([str(executable('experiment')), str(path), f'--{mode}', '--no-record'],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    found = TICK.search(done.stdout)
    return int(found.group(1)) if found else None


def real_time_table(configs, runs, quick=False):
    """
    Print lockstep tick, real-time ticks with and without compensation, and the ratio.

    Then the same runs as times: each config's lockstep time (tick x ts; the stated spread of
    a saturated run, ``paper.ROUNDING_SPREAD``) and its real-time runs as a multiple of the
    lockstep run of the same benchmark. ``quick``: no real-time runs of a config whose lockstep
    run takes more than ``QUICK_SECONDS`` simulated seconds, nor of the saturated ones (the
    stated spread of ``paper``, minutes in lockstep too): their cells say so.
    """
    from gradnmpc_ros.experiment import Config
    from gradnmpc_ros.paper import ROUNDING_SPREAD
    print('| config | lockstep tick | real time, compensated | ratio (max) | real time, '
          'uncompensated |')
    print('| --- | --- | --- | --- | --- |')
    times = []
    with tempfile.TemporaryDirectory() as work:
        for config in configs:
            stem, settings = pathlib.Path(config).stem, Config(config)
            ts = settings.controller['ts']
            # --quick: a saturated run (the stated spread, minutes in lockstep too) is not run
            lockstep = None if quick and stem in ROUNDING_SPREAD else \
                experiment_tick(config, 'lockstep')
            if quick and (lockstep is None or lockstep * ts > QUICK_SECONDS):
                on = off = None
            else:
                on = [experiment_tick(config, 'realtime', {'delay_compensation': True}, work)
                      for _ in range(runs)]
                off = [experiment_tick(config, 'realtime', {'delay_compensation': False}, work)
                       for _ in range(runs)]
            ratio = ('n/a' if lockstep in (None, 0) or not on or None in on
                     else f'{max(on) / lockstep:.2f}')
            shown = 'not run (--quick)' if lockstep is None and on is None else lockstep
            print(f'| {stem} | {shown} | {_ticks(on)} | {ratio} | {_ticks(off)} |', flush=True)
            label = stem + (f", M = {settings.controller['horizon']}" if stem in ROUNDING_SPREAD
                            else '') + f" (to {settings.experiment['tolerance']:g})"
            if stem in ROUNDING_SPREAD:
                first, last = ROUNDING_SPREAD[stem]
                stated = f'{first * ts:g}-{last * ts:g} s'
            else:
                stated = 'not converged' if lockstep is None else f'{lockstep * ts:.3g} s'
            if on is None:
                real = f'not run (--quick: over {QUICK_SECONDS:g} simulated s)'
            elif lockstep in (None, 0) or None in on:
                real = 'ticks ' + _ticks(on)
            else:
                low, high = min(on) / lockstep, max(on) / lockstep
                real = (f'{low:.2f}' if low == high else f'{low:.2f}-{high:.2f}') + \
                    ' x lockstep'
            times.append(f'| {label} | {real} | {stated} |')
    print('\n| config | real time | lockstep |')
    print('| --- | ---: | ---: |')
    print('\n'.join(times))


def _ticks(values):
    if values is None:
        return 'not run (--quick)'
    return ', '.join('not converged' if v is None else str(v) for v in values)


def offline_ticks(name, x0=None):
    """Return a paper example's ticks offline: no delay, one tick uncompensated, compensated."""
    from gradnmpc_ros import closed_loop, get_model, GradientNMPC, PAPER_EXAMPLES
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ticks = []
    for delay, compensate in ((0, True), (1, False), (1, True)):
        ctrl = GradientNMPC(model, example.horizon, seed=1,
                            initial_sequence=example.initial_sequence)
        traj = closed_loop(model, ctrl, example.x0 if x0 is None else x0, 2000, delay=delay,
                           compensate=compensate)
        ticks.append(traj.converged_tick(1e-3))
    return ticks


def offline_table():
    """Print convergence ticks offline: no delay, one tick uncompensated, compensated."""
    from gradnmpc_ros import PAPER_EXAMPLES
    print('| example | no delay | 1-tick delay | 1-tick delay, compensated |')
    print('| --- | --- | --- | --- |')
    for name, example in PAPER_EXAMPLES.items():
        row = offline_ticks(name)
        print(f'| {name} (M = {example.horizon}) | ' + ' | '.join(map(str, row)) + ' |')


def main(argv=None):
    """Print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('configs', nargs='*', help='params files (default: config/*.yaml)')
    parser.add_argument('--runs', type=int, default=1, help='real-time runs per setting')
    parser.add_argument('--offline', action='store_true', help='only the offline table')
    parser.add_argument('--quick', action='store_true',
                        help=f'real-time runs only for configs whose lockstep run takes at most '
                        f'{QUICK_SECONDS:g} simulated s')
    args = parser.parse_args(argv)
    offline_table()
    if not args.offline:
        # A private domain, localhost only (as the other benchmarks): no crosstalk, no traffic out.
        domain = private_domain()  # held (and printed) while the benchmark runs
        domain.apply()
        print(f'delay: on {domain.describe()}')
        print()
        configs = args.configs or sorted(str(p) for p in (REPO / 'config').glob('*.yaml'))
        real_time_table(configs, args.runs, args.quick)
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
