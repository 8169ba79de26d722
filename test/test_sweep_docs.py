"""
The shipped sweeps' results (docs/sweeps) are what the code gives, and what the README says.

The README's section "Choosing M and u_max" quotes figures of these CSVs (its table is rendered
from them, test_readme.py); each figure of its bullets is recomputed here from the rows, and a
sample of the rows is run again with ``run_case``: it must agree on what rounding does not move
(converged or not, the ticks within the spread docs/sweeps/index.md states, the bound), not on the
last bits (issue 17: another CPU, BLAS kernel or backend moves a saturated run by hundreds of
ticks).
"""

import pathlib
import re
import statistics

import docs_text
from gradnmpc_ros.sweep import load_sweep, read_rows, run_case
from gradnmpc_ros.sweep.cli import RERUN_SPREAD, rounding_note
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
DOCS = REPO / 'docs' / 'sweeps'
README = ' '.join(docs_text.DOCS.split())  # the front page and doc/


def rows(name, **match):
    """Return the rows of a shipped sweep's CSV whose columns equal ``match``."""
    found = read_rows(DOCS / name / 'results.csv')
    return [r for r in found if all(r[key] == value for key, value in match.items())]


def one(name, **match):
    """Return the one row of a sweep with these columns."""
    found = rows(name, **match)
    assert len(found) == 1, f'{name} {match}: {len(found)} rows'
    return found[0]


def said(text):
    """Assert the README says ``text`` (whitespace as in prose)."""
    assert ' '.join(text.split()) in README, f'the README does not say {text!r}'


def sweep_names():
    return sorted(p.parent.name for p in DOCS.glob('*/results.csv'))


def test_every_shipped_sweep_has_its_complete_results():
    assert sweep_names() == sorted(p.stem for p in (REPO / 'sweeps').glob('*.yaml'))
    for name in sweep_names():
        cases = {case['case_id'] for case in load_sweep(REPO / 'sweeps' / f'{name}.yaml').cases}
        assert {str(row['case_id']) for row in rows(name)} == cases, name


# The rows a rerun checks besides the two shortest gradient rows of each sweep: a saturated one
# whose time rounding moves most (sweep, horizon, u_max).
SATURATED = {('satellite_horizon_bound', 10, 5.0)}


def sample(name):
    """Return the rows of a sweep that test_sweep_docs runs again."""
    gradient = rows(name, controller='gradient')
    return sorted(gradient, key=lambda r: r['ticks'])[:2] + [
        r for r in gradient if (name, r['horizon'], r['u_max']) in SATURATED]


def test_the_index_states_the_spread_a_rerun_must_keep():
    text = (DOCS / 'index.md').read_text()
    assert rounding_note() in text, 'docs/sweeps/index.md: run sweep docs to restate it'
    assert f'by up to {RERUN_SPREAD:.0%}' in rounding_note()


@pytest.mark.slow
@pytest.mark.parametrize('name', sweep_names())
def test_a_rerun_of_a_shipped_row_agrees_on_what_rounding_does_not_move(name):
    sweep = load_sweep(REPO / 'sweeps' / f'{name}.yaml')
    cases = {case['case_id']: case for case in sweep.cases}
    for row in sample(name):
        again = run_case(cases[row['case_id']])
        where = f"{name} case {row['case']}: shipped {row['ticks']} ticks, now {again['ticks']}"
        assert (again['converged'], again['error']) == (row['converged'], row['error']), where
        assert abs(again['ticks'] - row['ticks']) <= RERUN_SPREAD * row['ticks'], where
        if row['converged']:
            assert again['final_error'] < row['tolerance'], where
        if row['u_max'] == float('inf') and row['model'] != 'grimm':
            # README: without a bound each example lands in M + 2 to M + 4 ticks
            assert 2 <= again['convergence_tick'] - row['horizon'] <= 4, where
            assert again['max_abs_u'] == pytest.approx(row['max_abs_u'], rel=1e-6), where
        else:
            assert again['max_abs_u'] <= row['u_max'], where


def test_without_a_bound_each_example_lands_in_m_plus_2_to_4_ticks_with_inputs_falling_in_m():
    for model in ('unicycle', 'double_chain', 'satellite'):
        for row in rows(f'{model}_horizon_bound', u_max=float('inf')):
            assert 2 <= row['convergence_tick'] - row['horizon'] <= 4, row
    peak = {(model, m): round(one(f'{model}_horizon_bound', horizon=m,
                                  u_max=float('inf'))['max_abs_u'])
            for model in ('unicycle', 'double_chain') for m in (10, 30, 300)}
    said(f"the peak |u| falls with M (unicycle {peak['unicycle', 10]} at M = 10, "
         f"{peak['unicycle', 30]} at 30, {peak['unicycle', 300]} at 300; chain "
         f"{peak['double_chain', 10]}, {peak['double_chain', 30]}, {peak['double_chain', 300]})")


def test_the_tight_bound_and_the_looser_bound_figures():
    tight = one('unicycle_horizon_bound', horizon=10, u_max=0.3)
    assert not tight['converged'] and tight['ticks'] * 0.01 == pytest.approx(400.0)
    share = round(100 * tight['open_loop_ticks'] / tight['ticks'])
    said(f'M = 10 spends {share} % of its ticks open loop')
    said('is not parked after 400 s')
    long = one('unicycle_horizon_bound', horizon=100, u_max=0.3)
    # a saturated run of thousands of ticks: the docs state its spread over rounding
    spread = re.search(r'M = 100 parks in (\d+)-(\d+) s', README)
    assert spread, 'the docs no longer state how long M = 100 takes to park'
    assert int(spread.group(1)) <= long['convergence_time'] <= int(spread.group(2))

    def time(model, bound):
        return one(f'{model}_horizon_bound', horizon=10, u_max=bound)['convergence_time']

    said(f"the unicycle at M = 10 goes from > 400 s (0.3) to {time('unicycle', 1.0):.0f} s (1) "
         f"to {time('unicycle', float('inf')):.2f} s (none); the chain from "
         f"{time('double_chain', 1.0):.0f} s (1) to {time('double_chain', 3.0):.0f} s (3)")
    slowest = {row['convergence_time'] for row in rows('satellite_horizon_bound', horizon=300)}
    assert {f'{t:.0f}' for t in slowest} == {'3'}
    said('the satellite at M = 300 takes 3 s at any bound')


def test_any_start_converges_with_the_quoted_counts_and_times():
    def count(name):
        found = rows(name)
        return f"{sum(bool(r['converged']) for r in found)} of {len(found)}"

    box = rows('unicycle_random_starts')
    starts = {}
    for row in box:
        starts.setdefault((row['x0_x'], row['x0_y'], row['x0_theta']), []).append(row)
    seeds = {len(runs) for runs in starts.values()}
    assert len(seeds) == 1 and {(r['horizon'], r['u_max']) for r in box} == {(100, 1.0)}
    times = [r['convergence_time'] for r in box]
    chain = statistics.median(r['convergence_time'] for r in rows('double_chain_random_starts'))
    said(f"{count('unicycle_random_starts')} unicycle cases from random starts in a 5 m box "
         f'({seeds.pop()} seeds each, median {statistics.median(times):.1f} s, worst '
         f"{max(times):.1f} s at M = 100, u_max = 1), {count('unicycle_start_slice')} on an "
         f"(x, y) grid, {count('double_chain_random_starts')} chain starts in a ball of radius "
         f"25 (median {chain:.0f} s), {count('satellite_random_starts')} satellite attitudes")
    spread = [max(r['convergence_time'] for r in runs) - min(r['convergence_time'] for r in runs)
              for runs in starts.values()]
    said(f"moves a unicycle start's time by {statistics.median(spread):.1f} s (median over "
         f'starts; {max(spread):.1f} s at most)')


def test_grimms_example_stalls_only_at_m_2_with_the_full_step():
    stalled = rows('grimm_horizon_noise', horizon=2, h0=1.0)
    noisy = [r for r in stalled if r['process_noise'] > 0.0]
    assert noisy and not any(r['converged'] for r in noisy)
    assert all(r['converged'] for r in stalled if r['process_noise'] == 0.0)
    levels = sorted({r['process_noise'] for r in noisy})
    per_level = {len([r for r in noisy if r['process_noise'] == level]) for level in levels}
    low = [r['final_error'] for r in noisy if r['process_noise'] <= 0.01]
    high = [r['final_error'] for r in noisy if r['process_noise'] > 0.01]
    tried = ', '.join(f'{v:g}' for v in levels)
    said(f'M = 2 with h0 = 1 stalls near its start (|x| {min(low):.1f}-{max(low):.1f} for '
         f'noise up to 0.01, {min(high):.1f}-{max(high):.1f} at 0.1) under every noise level '
         f'tried ({tried}; {per_level.pop()} seeds each)')
    others = [r for r in rows('grimm_horizon_noise')
              if not (r['horizon'] == 2 and r['h0'] == 1.0) and r['process_noise'] <= 0.01]
    assert all(r['converged'] for r in others)
    times = [r['convergence_time'] for r in others]
    horizons = sorted({r['horizon'] for r in others if r['h0'] == 1.0})
    said(f"M = {', '.join(map(str, horizons))}, and h0 = 0.5 at any M, converge in "
         f'{min(times):g}-{max(times):g} s for noise up to 0.01')
    floor = rows('grimm_horizon_noise', process_noise=0.1)
    assert not any(r['converged'] for r in floor)
    said('at 0.1 no horizon holds |x| < 0.1: the noise floor is about '
         f"{statistics.median(r['final_error'] for r in floor):.2f}, the median final |x|")


def test_ipopt_stops_short_of_1e_3_where_algorithm_1_goes_on():
    finals, met = [], []
    for model in ('unicycle', 'double_chain', 'satellite'):
        name = f'{model}_ipopt'
        finals += [r['final_error'] for r in rows(name, controller='ipopt', horizon=30)]
        met += [(model, r['horizon'], r['u_max'], r['convergence_time'])
                for r in rows(name, controller='ipopt', tolerance=0.001) if r['converged']]
        gradient = {(r['horizon'], r['u_max'], r['tolerance']): r['convergence_time']
                    for r in rows(name, controller='gradient', horizon=30)}
        for (m, bound, tolerance), fine in gradient.items():
            if tolerance == 0.001:
                assert fine - gradient[m, bound, 0.01] <= 0.04 + 1e-9, (model, bound)
    said(f'then stops at |x| = {min(finals) * 1e3:.1f}-{max(finals) * 1e3:.1f}e-3 in every '
         'case at M = 30 and never meets 1e-3')
    assert met == [('double_chain', 10, float('inf'), 0.12)]
    said('only the unbounded chain at M = 10 does, in 0.12 s')
    said('from 1e-2 to 1e-3 it takes at most 0.04 s')

    def to_1e_2(model, bound, controller):
        return one(f'{model}_ipopt', controller=controller, horizon=30, u_max=bound,
                   tolerance=0.01)['convergence_time']

    said(f"unicycle at 1: {to_1e_2('unicycle', 1.0, 'ipopt'):.0f} s against "
         f"{to_1e_2('unicycle', 1.0, 'gradient'):.0f} s; chain at 3: "
         f"{to_1e_2('double_chain', 3.0, 'ipopt'):.1f} s against "
         f"{to_1e_2('double_chain', 3.0, 'gradient'):.1f} s")
