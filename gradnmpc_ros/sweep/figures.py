"""
Tables and figures of sweep results (the CSVs of :func:`~gradnmpc_ros.sweep.run_sweep`).

:func:`report` writes into one directory:

- ``summary.md``: per group of cases (the cases that differ only in start and seed), how many
  converged, the median and worst convergence time, the median final error and tick time; and,
  when the sweep varies the horizon M, the table of convergence time against M per bound and
  controller;
- ``convergence_vs_horizon``: convergence time against M, a panel per controller and a line
  per bound (and tolerance, ...), each with its colour and marker and set a little apart at
  each M so that equal times stay visible; cases not converged drawn at the labelled time cap
  with an x; the legend below the panels;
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

__all__ = ['choosing_table', 'convergence_rule', 'group_rows', 'horizon_table', 'report',
           'summary_table', 'sweep_figures']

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


def convergence_rule(rows):
    """
    Return what "converged" meant in the rows: ``|x - x_d| < tol for T s``.

    A sweep that ran several tolerances (or settle times) names each, as its table does.
    """
    def each(key, unit=''):
        values = sorted({row[key] for row in rows}, reverse=True)
        text = ' or '.join(f'{v:g}{unit}' for v in values)
        return text if len(values) == 1 else f'{text} (the {key} of the case)'
    return f"|x - x_d| < {each('tolerance')} for {each('settle_time', ' s')}"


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
    for name, fig in sweep_figures(rows).items():
        target = out / f'{name}.{fmt}'
        fig.savefig(target, format=fmt, dpi=110)
        written.append(target)
    text = [f'# Sweep of {models[0]}: {len(rows)} cases', '',
            'From ' + ', '.join(f'`{pathlib.Path(p).name}`' for p in paths) +
            f'; converged: {convergence_rule(rows)} (the rule of `experiment` and `plot`), '
            'time from the start; not settled by the cap: not converged.', '',
            summary_table(rows), '']
    pivot = horizon_table(rows)
    if pivot:
        text += ['Median time to converge against the horizon M:', '', pivot, '']
    text += [f'![{path.stem}]({path.name})' for path in written]
    (out / 'summary.md').write_text('\n'.join(text) + '\n')
    return [out / 'summary.md'] + written


def sweep_figures(rows):
    """Return the figures of a sweep's rows by name (those its conditions call for)."""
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


#: Markers of the series of convergence_vs_horizon, in turn (with the colour cycle).
_MARKERS = ('o', 's', '^', 'D', 'v', 'P', '<', '>')
#: The series of a panel are set apart at each M by at most this share of the gap between two
#: horizons on the log M axis, so that series with equal times (two tolerances reached on the
#: same tick) stay visible side by side.
_DODGE = 0.3
#: A panel holds at most this many series: past it, the first condition splits the panels.
_PANEL_SERIES = 4


def _vs_horizon(Figure, rows):
    """
    Draw the median convergence time against M: a panel per controller, a series per condition.

    Without several controllers, the first condition splits the panels when one panel would
    hold more than :data:`_PANEL_SERIES` series. The other conditions (bound, tolerance, ...)
    keep their colour and marker across the panels; the legend and the cap's label sit
    outside the data.
    """
    from matplotlib.lines import Line2D
    varying, groups = group_rows(rows)
    others = [name for name in varying if name != 'horizon']
    split = 'controller' if 'controller' in others else others[0] if others and len(
        {tuple(dict(zip(varying, key))[n] for n in others) for key, _ in groups}) > \
        _PANEL_SERIES else None
    others = [name for name in others if name != split]
    series, controllers = {}, []
    for key, members in groups:
        named = dict(zip(varying, key))
        panel = named.get(split, (1, 0.0, ''))
        if panel not in controllers:
            controllers.append(panel)
        condition = tuple(named[n] for n in others)
        series.setdefault(condition, {}).setdefault(panel, []).append(
            (_value(named['horizon']), _stats(members)))
    controllers.sort()
    horizons = sorted({row['horizon'] for row in rows})
    gaps = np.diff(np.log10(horizons))
    step = _DODGE * (float(gaps.min()) if len(gaps) else 1.0) / max(len(series) - 1, 1)
    cap = max(row['max_time'] for row in rows)
    fig = Figure(figsize=(5.5 * len(controllers) + 1.5, 4.8 + 0.22 * ((len(series) + 1) // 2)),
                 layout='constrained')
    axes = fig.subplots(1, len(controllers), sharey=True, squeeze=False)[0]
    handles = []
    for i, (condition, by_controller) in enumerate(series.items()):
        color, marker = f'C{i % 10}', _MARKERS[i % len(_MARKERS)]
        shift = 10 ** (step * (i - (len(series) - 1) / 2))
        handles.append(Line2D([], [], color=color, marker=marker,
                              label=_label(others, condition)))
        for ax, controller in zip(axes, controllers):
            points = sorted(by_controller.get(controller, []), key=lambda p: p[0])
            if not points:
                continue
            ax.plot([m * shift for m, _ in points],
                    [s['median'] if s['median'] is not None else np.nan for _, s in points],
                    color=color, marker=marker, label=_label(others, condition))
            missed = [(m * shift, cap) for m, s in points if s['converged'] < s['n']]
            if missed:
                ax.plot(*zip(*missed), 'x', color=color, markersize=10)
    for ax, controller in zip(axes, controllers):
        ax.axhline(cap, color='0.6', linestyle=':', linewidth=1)
        ax.annotate(f'cap {cap:g} s', (1.0, cap), xycoords=('axes fraction', 'data'),
                    xytext=(-4, -10), textcoords='offset points', ha='right',
                    fontsize='x-small', color='0.35')
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xticks(horizons, [str(m) for m in horizons])
        ax.minorticks_off()
        ax.set_xlabel('horizon M')
        ax.set_title(_label([split], (controller,)) if len(controllers) > 1 else '',
                     fontsize='medium')
        ax.grid(True, which='both', alpha=0.3)
    axes[0].set_ylabel('median time to converge [s]')
    fig.suptitle(f"{rows[0]['model']}: convergence time against M")
    handles.append(Line2D([], [], color='0.3', marker='x', markersize=8, linestyle=':',
                          label=f'not converged within the cap ({cap:g} s)'))
    fig.legend(handles=handles, loc='outside lower center', ncols=2, fontsize='small',
               frameon=False)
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
