"""Tests of gradnmpc_ros.sweep.figures: the summary's rule, convergence_vs_horizon readable."""

from pathlib import Path

from gradnmpc_ros.sweep.figures import convergence_rule, report, sweep_figures
from gradnmpc_ros.sweep.results import read_rows
import numpy as np

REPO = Path(__file__).resolve().parents[1]
IPOPT = REPO / 'docs' / 'sweeps' / 'unicycle_ipopt' / 'results.csv'   # 2 tolerances, 2 M
NOISE = REPO / 'docs' / 'sweeps' / 'grimm_horizon_noise' / 'results.csv'   # 8 series, 5 M


def test_a_sweep_of_two_tolerances_states_each_in_its_summary(tmp_path):
    rows = read_rows(IPOPT)
    assert {row['tolerance'] for row in rows} == {0.01, 0.001}
    assert convergence_rule(rows) == \
        '|x - x_d| < 0.01 or 0.001 (the tolerance of the case) for 0.5 s'
    one = [row for row in rows if row['tolerance'] == 0.001]
    assert convergence_rule(one) == '|x - x_d| < 0.001 for 0.5 s'
    report(IPOPT, tmp_path)
    text = (tmp_path / 'summary.md').read_text()
    assert 'converged: |x - x_d| < 0.01 or 0.001 (the tolerance of the case) for 0.5 s' in text


def _series(ax):
    """Return the drawn series of an axes: (x, y) of each line with markers but the x marks."""
    return [(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for line in ax.lines if line.get_marker() not in ('None', 'x', '')]


def test_convergence_vs_horizon_keeps_every_series_visible_and_its_legend_off_the_data():
    for path, panels in ((IPOPT, ['gradient', 'ipopt']), (NOISE, ['h0 0.5', 'h0 1'])):
        fig = sweep_figures(read_rows(path))['convergence_vs_horizon']
        assert [ax.get_title() for ax in fig.axes] == panels
        fig.draw_without_rendering()   # lays the constrained layout out
        (legend,) = fig.legends
        box = legend.get_window_extent()
        for ax in fig.axes:
            assert ax.get_legend() is None and not box.overlaps(ax.get_window_extent())
            series = _series(ax)
            assert 2 <= len(series) <= 4
            # No two series share a point: equal times at one M are drawn side by side.
            points = [(x, y) for xs, ys in series for x, y in zip(xs, ys) if np.isfinite(y)]
            assert len(set(points)) == len(points)
            # The cap is labelled on the panel and in the legend with its x marks.
            assert any(text.get_text() == f'cap {20 if path == NOISE else 60} s'
                       for text in ax.texts)
        labels = [text.get_text() for text in legend.get_texts()]
        assert labels[-1].startswith('not converged within the cap (')
        assert len(set(labels)) == len(labels)
        styles = {(h.get_color(), h.get_marker()) for h in legend.legend_handles[:-1]}
        assert len(styles) == len(labels) - 1   # each series its own colour and marker
