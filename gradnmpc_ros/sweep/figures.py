"""
Tables and figures of sweep results (the CSVs of :func:`~gradnmpc_ros.sweep.run_sweep`).

:func:`report` writes into one directory:

- ``summary.md``: per group of cases (the cases that differ only in start and seed), how many
  converged, the median and worst convergence time, the median final error and tick time; and,
  when the sweep varies the horizon M, the table of convergence time against M per bound and
  controller;
- ``convergence_vs_horizon``: convergence time against M, one line per bound and controller,
  cases not converged drawn at the time cap with an x;
- ``starts``: success and convergence time over the initial states, as heat maps when the starts
  are a grid over two state components, else as a scatter of the two that vary most;
- ``distribution``: convergence time over seeds and starts, a box per group, with the share that
  converged.
"""

import math
import pathlib
import statistics

import numpy as np

from .results import read_rows
from .spec import SweepError

__all__ = ['choosing_table', 'group_rows', 'horizon_table', 'report', 'summary_table']

# Columns that tell cases apart without being a condition worth a row of the summary.
_SAMPLES = ('seed',)
_ORDER = ('controller', 'horizon', 'u_max', 'h0', 'h_min', 'refinement', 'initial_sequence',
          'initial_scale', 'reseed', 'process_noise', 'tolerance')


def group_rows(rows):
    """
    Group rows by the conditions that vary (controller, M, bound, ...), not by start and seed.

    Returns
    -------
    varying : list of str
        The condition columns that take more than one value.
    groups : list of (tuple, list of dict)
        (the values of ``varying``, the rows), in sorted order.

    """
    varying = [key for key in _ORDER if len({_key(row[key]) for row in rows}) > 1]
    groups = {}
    for row in rows:
        groups.setdefault(tuple(_key(row[key]) for key in varying), []).append(row)
    return varying, sorted(groups.items(), key=lambda item: item[0])


def _key(value):
    """Sort key: None and inf after numbers, strings after both."""
    if value is None:
        return (2, math.inf, '')
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (0, float(value), '')
    return (1, 0.0, str(value))


def _value(key):
    return None if key[0] == 2 else key[1] if key[0] == 0 else key[2]


def _label(varying, key):
    parts = []
    for name, part in zip(varying, key):
        value = _value(part)
        if name == 'u_max':
            value = 'none' if value is None or value == math.inf else f'{value:g}'
        elif name == 'horizon':
            name = 'M'
        elif name == 'controller':
            parts.append(str(value))
            continue
        parts.append(f'{name} {value:g}' if isinstance(value, float) else f'{name} {value}')
    return ', '.join(parts) or 'all cases'


def _times(rows):
    return [row['convergence_time'] for row in rows if row['converged']]


def _stats(rows):
    times = _times(rows)
    finals = [row['final_error'] for row in rows if row['final_error'] is not None]
    ticks = [row['tick_mean_ms'] for row in rows if row['tick_mean_ms'] is not None]
    return {
        'n': len(rows), 'converged': len(times),
        'median': statistics.median(times) if times else None,
        'worst': max(times) if times else None,
        'final': statistics.median(finals) if finals else None,
        'tick': statistics.mean(ticks) if ticks else None,
        'cap': max(row['max_time'] for row in rows),
    }


def _seconds(value):
    return '-' if value is None else f'{value:.2f}'


def summary_table(rows):
    """Return the per-group Markdown table of a sweep's rows."""
    varying, groups = group_rows(rows)
    lines = ['| cases | converged | median time [s] | worst time [s] | median final \\|x\\| '
             '| mean tick [ms] |', '| --- | ---: | ---: | ---: | ---: | ---: |']
    for key, members in groups:
        s = _stats(members)
        final = '-' if s['final'] is None else f"{s['final']:.3g}"
        tick = '-' if s['tick'] is None else f"{s['tick']:.3g}"
        lines.append(f"| {_label(varying, key)} | {s['converged']}/{s['n']} | "
                     f"{_seconds(s['median'])} | {_seconds(s['worst'])} | {final} | {tick} |")
    return '\n'.join(lines)


def horizon_table(rows):
    """Return convergence time against M per bound and controller (Markdown), or ''."""
    horizons = sorted({row['horizon'] for row in rows})
    if len(horizons) < 2:
        return ''
    varying, groups = group_rows(rows)
    others = [name for name in varying if name != 'horizon']
    lines = ['| ' + (', '.join(others) or 'cases') + ' | ' +
             ' | '.join(f'M = {m}' for m in horizons) + ' |',
             '| --- |' + ' ---: |' * len(horizons)]
    table = {}
    for key, members in groups:
        named = dict(zip(varying, key))
        other = tuple(named[name] for name in others)
        table.setdefault(other, {})[_value(named.get('horizon', (0, horizons[0], '')))] = members
    for other, cells in table.items():
        texts = []
        for m in horizons:
            members = cells.get(m)
            if not members:
                texts.append('')
                continue
            s = _stats(members)
            if s['converged'] == 0:
                text = f"not in {s['cap']:g} s"
            else:
                text = f"{s['median']:.2f} s"
            if s['n'] > 1:
                text += f" ({s['converged']}/{s['n']})"
            texts.append(text)
        lines.append(f'| {_label(others, other)} | ' + ' | '.join(texts) + ' |')
    return '\n'.join(lines)


def choosing_table(folder, models=('unicycle', 'double_chain', 'satellite'), baseline=30):
    """
    Return the README's "choosing M and u_max" table from ``folder`` (docs/sweeps), or ''.

    One row per model and bound of ``<model>_horizon_bound``: the median time to converge at
    each M; beside it, from ``<model>_ipopt`` at M = ``baseline``, Algorithm 1 and the IPOPT
    NMPC on the same cases to each tolerance, and their mean tick times.
    """
    folder = pathlib.Path(folder)
    found = []
    for model in models:
        sweep, other = (folder / f'{model}_{kind}' / 'results.csv'
                        for kind in ('horizon_bound', 'ipopt'))
        if sweep.exists():
            base = read_rows(other) if other.exists() else []
            found.append((model, read_rows(sweep), [r for r in base if r['horizon'] == baseline]))
    tolerances = sorted({r['tolerance'] for _, _, base in found for r in base}, reverse=True)
    lines = []
    for model, rows, base in found:
        horizons = sorted({row['horizon'] for row in rows})
        if not lines:
            lines = ['| example | u_max | ' + ' | '.join(f'M = {m}' for m in horizons) + ' | ' +
                     ''.join(f'to {tol:g}, M = {baseline}: Algorithm 1 / IPOPT | '
                             for tol in tolerances) +
                     f'tick at M = {baseline} [ms]: Algorithm 1 / IPOPT |',
                     '| --- | --- |' + ' ---: |' * (len(horizons) + len(tolerances) + 1)]
        for bound in sorted({row['u_max'] for row in rows}):
            cells = [_cell([r for r in rows if r['u_max'] == bound and r['horizon'] == m])
                     for m in horizons]
            pair = [[r for r in base if r['u_max'] == bound and r['controller'] == c]
                    for c in ('gradient', 'ipopt')]
            for tol in tolerances:
                cells.append(' / '.join(_cell([r for r in p if r['tolerance'] == tol])
                                        for p in pair) if all(pair) else '')
            ticks = [_stats(p)['tick'] if p else None for p in pair]
            cells.append(' / '.join(f'{t:.2g}' for t in ticks) if None not in ticks else '')
            shown = 'none' if bound == math.inf else f'{bound:g}'
            lines.append(f'| {model} | {shown} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _cell(rows):
    if not rows:
        return ''
    s = _stats(rows)
    if s['converged'] == len(rows):
        return f"{s['median']:.2f} s"
    final = '?' if s['final'] is None else f"{s['final']:.2g}"
    return f"> {s['cap']:g} s (\\|x\\| {final})"


def report(paths, output, fmt='png'):
    """Write summary.md and the figures of the sweep CSVs ``paths`` into ``output``."""
    paths = [paths] if isinstance(paths, (str, pathlib.Path)) else list(paths)
    rows = read_rows(*paths)
    if not rows:
        raise SweepError(f"{', '.join(map(str, paths))}: no rows")
    if 'case_id' not in rows[0] or 'converged' not in rows[0]:
        raise SweepError(f'{paths[0]}: not a sweep CSV (no case_id/converged columns)')
    models = sorted({row['model'] for row in rows})
    if len(models) > 1:
        raise SweepError(f"rows of several models ({', '.join(models)}): report one at a time")
    out = pathlib.Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f'{out}: cannot create the output directory: {exc.strerror}') from None
    written = []
    for name, fig in _figures(rows).items():
        target = out / f'{name}.{fmt}'
        fig.savefig(target, format=fmt, dpi=110)
        written.append(target)
    text = [f'# Sweep of {models[0]}: {len(rows)} cases', '',
            'From ' + ', '.join(f'`{pathlib.Path(p).name}`' for p in paths) +
            f"; converged: |x - x_d| < {rows[0]['tolerance']:g} for "
            f"{rows[0]['settle_time']:g} s (the rule of `experiment` and `plot`), "
            'time from the start; not settled by the cap: not converged.', '',
            summary_table(rows), '']
    pivot = horizon_table(rows)
    if pivot:
        text += ['Median time to converge against the horizon M:', '', pivot, '']
    text += [f'![{path.stem}]({path.name})' for path in written]
    (out / 'summary.md').write_text('\n'.join(text) + '\n')
    return [out / 'summary.md'] + written


def _figures(rows):
    from matplotlib.figure import Figure
    figures = {}
    varying, groups = group_rows(rows)
    if 'horizon' in varying:
        figures['convergence_vs_horizon'] = _vs_horizon(Figure, rows)
    starts = [key for key in rows[0] if key.startswith('x0_')
              and len({row[key] for row in rows}) > 1]
    if len(starts) >= 2:
        figures['starts'] = _starts(Figure, rows, starts)
    if any(len(members) > 1 for _, members in groups):
        figures['distribution'] = _distribution(Figure, varying, groups)
    return figures


def _vs_horizon(Figure, rows):
    varying, groups = group_rows(rows)
    others = [name for name in varying if name != 'horizon']
    lines = {}
    for key, members in groups:
        named = dict(zip(varying, key))
        lines.setdefault(tuple(named[n] for n in others), []).append(
            (_value(named['horizon']), _stats(members)))
    fig = Figure(figsize=(7, 4.5), layout='constrained')
    ax = fig.add_subplot()
    for other, points in lines.items():
        points.sort(key=lambda p: p[0])
        horizon = [p[0] for p in points]
        median = [p[1]['median'] if p[1]['median'] is not None else np.nan for p in points]
        style = '--' if 'ipopt' in other else '-'
        line, = ax.plot(horizon, median, 'o' + style, label=_label(others, other))
        missed = [(m, s['cap']) for m, s in points if s['converged'] < s['n']]
        if missed:
            ax.plot(*zip(*missed), 'x', color=line.get_color(), markersize=10)
    cap = max(row['max_time'] for row in rows)
    ax.axhline(cap, color='0.6', linestyle=':', linewidth=1)
    ax.set_xscale('log')
    ax.set_yscale('log')
    horizons = sorted({row['horizon'] for row in rows})
    ax.set_xticks(horizons, [str(m) for m in horizons])
    ax.minorticks_off()
    ax.set_xlabel('horizon M')
    ax.set_ylabel('time to converge [s] (x: not within the cap)')
    ax.set_title(f"{rows[0]['model']}: convergence time against M")
    ax.legend(fontsize='small')
    ax.grid(True, which='both', alpha=0.3)
    return fig


def _starts(Figure, rows, starts):
    spread = sorted(starts, key=lambda key: -np.ptp([row[key] for row in rows]))
    a, b = spread[:2]
    xs, ys = sorted({row[a] for row in rows}), sorted({row[b] for row in rows})
    fig = Figure(figsize=(10, 4.2), layout='constrained')
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    if len(xs) * len(ys) <= len(rows) and len(starts) == 2:
        success = np.full((len(ys), len(xs)), np.nan)
        median = np.full((len(ys), len(xs)), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                here = [row for row in rows if row[a] == x and row[b] == y]
                if here:
                    success[i, j] = len(_times(here)) / len(here)
                    times = _times(here)
                    median[i, j] = statistics.median(times) if times else np.nan
        extent = _edges(xs), _edges(ys)
        shown = left.pcolormesh(*extent, success, vmin=0, vmax=1, cmap='RdYlGn')
        fig.colorbar(shown, ax=left, label='share converged')
        shown = right.pcolormesh(*extent, median, cmap='viridis')
        fig.colorbar(shown, ax=right, label='median time to converge [s]')
    else:
        done = [row for row in rows if row['converged']]
        failed = [row for row in rows if not row['converged']]
        left.scatter([r[a] for r in done], [r[b] for r in done], c='tab:green', s=12,
                     label=f'converged ({len(done)})')
        left.scatter([r[a] for r in failed], [r[b] for r in failed], c='tab:red', marker='x',
                     label=f'not converged ({len(failed)})')
        left.legend(fontsize='small')
        shown = right.scatter([r[a] for r in done], [r[b] for r in done],
                              c=[r['convergence_time'] for r in done], s=14, cmap='viridis')
        fig.colorbar(shown, ax=right, label='time to converge [s]')
    for ax, title in ((left, 'converged'), (right, 'time to converge')):
        ax.set_xlabel(a[3:])
        ax.set_ylabel(b[3:])
        ax.set_title(f"{rows[0]['model']} starts: {title}")
    return fig


def _edges(values):
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mids = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - mids[0]], mids, [2 * values[-1] - mids[-1]]])


def _distribution(Figure, varying, groups):
    rows = [row for _, members in groups for row in members]
    seeds = sorted({row['seed'] for row in rows})
    width = max(6.0, 0.45 * len(groups) + 2)
    fig = Figure(figsize=(width + (4.5 if len(seeds) > 1 else 0), 4.8), layout='constrained')
    if len(seeds) > 1:
        ax, by_seed = fig.subplots(1, 2, width_ratios=[width, 4.5])
        per_seed = [[row for row in rows if row['seed'] == seed] for seed in seeds]
        by_seed.boxplot([_times(members) or [np.nan] for members in per_seed])
        by_seed.set_xticks(range(1, len(seeds) + 1),
                           [f'{seed}\n{len(_times(m))}/{len(m)}' for seed, m in
                            zip(seeds, per_seed)], fontsize='x-small')
        by_seed.set_xlabel('seed (of the initial sequence and the noise)')
        by_seed.set_title('by seed, all groups')
        by_seed.grid(True, axis='y', alpha=0.3)
    else:
        ax = fig.add_subplot()
    data = [_times(members) or [np.nan] for _, members in groups]
    ax.boxplot(data, showfliers=True)
    labels = [f'{_label(varying, key)}\n{len(_times(members))}/{len(members)}'
              for key, members in groups]
    ax.set_xticks(range(1, len(groups) + 1), labels, rotation=60 if len(groups) > 6 else 0,
                  ha='right' if len(groups) > 6 else 'center', fontsize='x-small')
    ax.set_ylabel('time to converge [s]')
    ax.set_title(f"{groups[0][1][0]['model']}: over seeds and starts (label: converged/cases)")
    ax.grid(True, axis='y', alpha=0.3)
    return fig
