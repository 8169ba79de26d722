"""The README tells the truth: its parameter and convergence tables are the generated ones."""

import pathlib
import re

import docs_text
from gradnmpc_ros.ros.params import markdown_table
import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
FRONT = docs_text.README
README = docs_text.DOCS  # the claims live on the front page or in doc/


def section(name):
    """Return the README text between ``<!-- name -->`` and ``<!-- end name -->``."""
    found = re.search(rf'<!-- {name} -->\n(.*?)<!-- end {name} -->', README, re.S)
    assert found, f'README has no section {name!r}'
    return found.group(1).strip()


@pytest.mark.parametrize('node', ['sim', 'controller'])
def test_readme_parameter_tables_are_rendered_from_the_shared_table(node):
    assert section(f'{node} parameters') == markdown_table(node).strip()


def test_readme_convergence_table_is_the_one_paper_wrote():
    written = (REPO / 'docs' / 'convergence.md').read_text()
    rows = '\n'.join(line for line in written.splitlines() if line.startswith('|'))
    assert section('convergence') == rows


def test_readme_opens_with_the_two_commands_and_ci_runs_the_test_one():
    first_block = FRONT.split('```')[1]
    assert 'scripts/demo' in first_block and 'scripts/test' in first_block
    assert 'scripts/test' in (REPO / '.ci' / 'run').read_text()


def test_readme_figures_exist():
    for target in re.findall(r'\]\((docs/[^)]+)\)', README):
        assert (REPO / target).exists(), target


def test_the_python_api_example_runs_as_printed(capsys):
    block = re.search(r'# The Python API\n.*?```python\n(.*?)```', README, re.S).group(1)
    lines = block.splitlines()
    # the last line is a placeholder for the reader's own package
    assert 'mypkg.models:bicycle' in lines[-1]
    exec(compile('\n'.join(lines[:-1]), 'README.md', 'exec'), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith('TickDiagnostics(predicted_error_before=')
    tick, shape = printed[1].split(' [')[0].split(' ', 1)
    assert tick == '13' and shape == '(301, 3)'   # the unicycle's tick in the convergence table


def blocks(language='bash'):
    """Return the README's fenced code blocks of ``language``, in order."""
    return re.findall(rf'```{language}\n(.*?)```', README, re.S)


def ros_install_blocks():
    """Return the bash blocks of the 'On a ROS 2 Jazzy install' section."""
    part = docs_text.PAGES['install'].split('## On a ROS 2 Jazzy install')[1].split('\n## ')[0]
    return re.findall(r'```bash\n(.*?)```', part, re.S)


def test_readme_paths_resolve_after_cd_ws_in_the_installed_share():
    # After `cd ~/ws` only install/ (colcon's) and names `experiment` resolves exist.
    text = '\n'.join(ros_install_blocks()).replace('\\\n', ' ')
    files = re.findall(r'--params-file (\S+)', text)
    assert files, 'the Jazzy block runs a node with a params file'
    for path in files:
        assert path.startswith('install/gradnmpc_ros/share/gradnmpc_ros/config/'), path
        assert (REPO / 'config' / pathlib.Path(path).name).is_file(), path
    configs = re.findall(r'experiment (\S+)', text)
    assert configs
    for name in configs:
        assert '/' not in name and (REPO / 'config' / name).is_file(), name
    for name in re.findall(r'config:=(\S+)', text):
        assert (REPO / 'config' / name).is_file(), name


def _package_xml_keys():
    xml = re.sub(r'<!--.*?-->', '', (REPO / 'package.xml').read_text(), flags=re.S)
    return set(re.findall(r'<exec_depend>(python3-[\w-]+)</exec_depend>', xml))


def test_readme_install_is_pep668_safe_and_pip_installs_exactly_the_skipped_keys():
    setup = ros_install_blocks()[0]
    skipped = set(re.search(r'--skip-keys "([^"]+)"', setup).group(1).split())
    assert skipped <= _package_xml_keys()
    pip_lines = [line for line in setup.splitlines() if line.lstrip().startswith('pip install')]
    assert len(pip_lines) == 1
    installed = set(pip_lines[0].split('#')[0].split()[2:])
    assert installed == {key[len('python3-'):] for key in skipped}
    # numba is a rosdep key in package.xml, not skipped: rosdep installs it, pip does not.
    assert 'python3-numba' in _package_xml_keys() and 'python3-numba' not in skipped
    assert 'numba' not in installed
    # Ubuntu 24.04 refuses pip outside a venv (PEP 668): the pip line runs in an activated venv
    # that sees the apt packages, and colcon builds with its Python.
    before = setup.split(pip_lines[0])[0]
    assert 'python3 -m venv --system-site-packages' in before
    assert 'source .venv/bin/activate' in before
    assert 'COLCON_IGNORE' in before and 'python -m colcon build' in setup


def test_readme_by_hand_block_runs_the_first_node_in_the_background():
    part = docs_text.PAGES['install'].split('## In a plain venv')[1].split('\n## ')[0]
    (block,) = re.findall(r'```bash\n(.*?)```', part, re.S)
    nodes = [line for line in block.splitlines() if '/controller ' in line or '/sim ' in line]
    assert len(nodes) == 2 and nodes[0].split('#')[0].rstrip().endswith('&'), nodes
    assert 'kill -INT %1' in block


def test_readme_says_what_the_demo_needs_and_how_long_it_took():
    intro = FRONT.split('## Three uses')[0]
    for need in ('python3.11', 'GRADNMPC_PYTHON', 'package index', '`flock`', 'of disk for'):
        assert need in intro, need
    assert re.search(r'took \d+-\d+ s', intro), 'a measured range of the first demo'


def test_readme_choosing_table_is_the_one_sweep_docs_wrote():
    from gradnmpc_ros.sweep.figures import choosing_table
    assert section('choosing') == choosing_table(REPO / 'docs' / 'sweeps')


def test_the_demo_is_one_command_for_the_main_job():
    # Set up (bootstrap), run the closed loop recorded (experiment), plot the log.
    demo = (REPO / 'scripts' / 'demo').read_text()
    steps = [demo.index(step) for step in ('scripts/bootstrap"', '/experiment" unicycle.yaml',
                                           '/plot" "$mcap"')]
    assert steps == sorted(steps)
    assert 'experiment unicycle.yaml' in FRONT.split('## Three uses')[0]


# -- the figures of the README, recomputed from the core ---------------------------------------

def first_tick_below(errors, tolerance):
    """Return the first k with errors[j] < tolerance for every j >= k (None if the last is not)."""
    above = [k for k, e in enumerate(errors) if not e < tolerance]
    if not above:
        return 0
    return None if above[-1] == len(errors) - 1 else above[-1] + 1


def convergence_rows():
    """Return the README's convergence table as dicts of its cells, by column name."""
    lines = section('convergence').splitlines()
    names = [cell.strip() for cell in lines[0].strip('|').split('|')]
    return [dict(zip(names, (cell.strip() for cell in line.strip('|').split('|'))))
            for line in lines[2:]]


def core_run(stem, ticks=None, as_shipped=False):
    """
    Run the offline core on a shipped config; return the config, |x_k - x_d| and the inputs.

    As `paper` does (the printed algorithm, reseed off), or ``as_shipped`` (the config's own
    settings, reseed auto), for ``ticks`` up to the config's max_time.
    """
    from gradnmpc_ros import paper
    from gradnmpc_ros.experiment import Config
    import shared_runs
    config = Config(REPO / 'config' / f'{stem}.yaml')
    limit = int(round(config.experiment['max_time'] / config.controller['ts']))
    # paper's own core_loop, its closed loop shared with the other tests that run it
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(paper, 'closed_loop', shared_runs.closed_loop)
        traj, _ = paper.core_loop(config, limit if ticks is None else min(ticks, limit),
                                  shipped=as_shipped)
    return config, traj.errors(), traj.inputs


CONVERGENCE_STEMS = ['unicycle', 'unicycle_constrained', 'double_chain',
                     'double_chain_constrained', 'satellite', 'satellite_constrained', 'grimm',
                     'grimm_disturbed']
# The long runs (3000 and 14000 ticks) are slow: the mutation runs leave them out.
STEM_PARAMS = [pytest.param(stem, marks=[pytest.mark.slow] if 'constrained' in stem and
                            'satellite' not in stem else []) for stem in CONVERGENCE_STEMS]


def test_the_convergence_table_has_a_row_for_every_shipped_config():
    assert [row['run'] for row in convergence_rows()] == CONVERGENCE_STEMS
    assert sorted(CONVERGENCE_STEMS) == sorted(p.stem for p in (REPO / 'config').glob('*.yaml'))


def tick_spread(cell):
    """Return a tick cell as (first, last): '13' -> (13, 13), '2800-3100' -> (2800, 3100)."""
    first, _, last = cell.partition('-')
    return int(first), int(last or first)


@pytest.mark.parametrize('stem', STEM_PARAMS)
def test_every_convergence_row_is_what_the_core_computes(stem):
    # The core's closed loop on the config's settings (as `paper`: reseed off), to 1e-3: its
    # convergence tick (a saturated run's within the spread the row states, which `paper`
    # writes for any tick in it), and a bound on its error once settled (the ROS run stops at
    # some tick after settle_time); max |u| is test_closed_loop's.
    from gradnmpc_ros.paper import error_cell, tick_cells
    row, = [r for r in convergence_rows() if r['run'] == stem]
    claimed = None if row['core: tick'] == '-' else tick_spread(row['core: tick'])
    config, errors, _ = core_run(stem, None if claimed is None else claimed[1] + 1000)
    ts, settle = config.controller['ts'], config.experiment['settle_time']
    tick = first_tick_below(errors, 1e-3)
    assert (row['core: tick'], row['ROS: time [s]']) == tick_cells(stem, tick, ts), (
        f'{stem}: the core converges at tick {tick}, the README says {row["core: tick"]}')
    assert row['ROS: tick'] == row['core: tick']      # lockstep reproduces the core
    if claimed is not None:     # a spread is a claim, not a licence: narrow, around the tick
        assert claimed[0] <= tick <= claimed[1], f'{stem}: tick {tick}'
        assert claimed[1] <= 2 * claimed[0], row['core: tick']
    assert row['M'] == str(config.controller['horizon'])
    settled = errors[(tick or 0) + int(round(settle / ts)):]
    if tick is not None:
        worst = float(settled.max())
        assert row['final error'] == error_cell(worst, worst), (
            f'{stem}: the settled error reaches {worst:.2g}, the README says '
            f'{row["final error"]}')
    else:
        finals = {f'{e:.2g}' for e in settled}
        assert row['final error'] in finals, (
            f'{stem}: no settled error of the core is {row["final error"]} '
            f'(from {settled[0]:.2g} to {settled[-1]:.2g})')


def delay_rows():
    """Return the README's offline delay table: example -> (no delay, late, compensated)."""
    part = README.split('| example | no delay | 1-tick delay | 1-tick delay, compensated |')[1]
    rows = {}
    for line in part.strip().splitlines()[1:]:
        if not line.strip().startswith('|'):
            break
        name, *cells = [cell.strip() for cell in line.strip().strip('|').split('|')]
        rows[name] = cells
    return rows


def delay_cell_holds(cell, tick):
    """Whether a delay table cell states ``tick``: 'N', 'not in 2000' or 'over N (...)'."""
    if cell.startswith('over '):    # a long run, whose tick depends on rounding
        return tick is None or tick > int(cell.split()[1])
    return tick == (None if cell == 'not in 2000' else int(cell))


def delayed_run(name, delay, compensate, ticks=2000):
    """
    Run a paper example with the command of tick k acting at step k + delay, to 1e-3.

    Written out here (not ``closed_loop(delay=...)``): the plant holds u_d until the first
    command arrives, and the compensating controller is told the inputs the plant applies
    before its command, in order.
    """
    from gradnmpc_ros import get_model, GradientNMPC, PAPER_EXAMPLES
    example = PAPER_EXAMPLES[name]
    model = get_model(name)
    ctrl = GradientNMPC(model, example.horizon, initial_sequence=example.initial_sequence,
                        seed=1)
    applied = [np.asarray(model.equilibrium_input, dtype=float)] * delay
    x, errors = np.asarray(example.x0, dtype=float), []
    for k in range(ticks):
        errors.append(np.linalg.norm(x - ctrl.goal))
        pending = np.array(applied[k:k + delay]) if compensate and delay else None
        applied.append(ctrl.step(x, pending))
        x = model.f(x, applied[k])
    errors.append(np.linalg.norm(x - ctrl.goal))
    return first_tick_below(errors, 1e-3)


def test_the_delay_table_names_the_paper_examples():
    assert list(delay_rows()) == ['unicycle (M = 10)', 'double_chain (M = 10)',
                                  'satellite (M = 10)', 'grimm (M = 1)']


@pytest.mark.parametrize('name', ['unicycle', 'double_chain', 'satellite', 'grimm'])
def test_every_delay_row_is_what_a_delayed_plant_gives(name):
    from gradnmpc_ros import PAPER_EXAMPLES
    label = f'{name} (M = {PAPER_EXAMPLES[name].horizon})'
    got = [delayed_run(name, 0, False), delayed_run(name, 1, False), delayed_run(name, 1, True)]
    cells = delay_rows()[label]
    assert all(map(delay_cell_holds, cells, got)), f'{label}: {got}, the README says {cells}'


@pytest.mark.slow
def test_the_constrained_unicycle_at_the_papers_horizon_is_far_from_parked_at_1000_s():
    # "parks only after some 2000 s of simulated time (when exactly depends on rounding: ...;
    # |x| is a-b at 100 s and c-d at 1000 s)": the unicycle_constrained config at M = 10. When
    # it parks varies over the perturbations by hundreds of seconds, |x| at 100 s by a few %.
    found = re.search(r'parks only after some 2000 s of simulated time\s+\(when exactly depends'
                      r' on rounding: [^;]*; \|x\| is ([\d.]+)-([\d.]+) at 100 s\s+and '
                      r'([\d.]+)-([\d.]+) at 1000 s\)', README)
    assert found, 'the README no longer states the M = 10 figures'
    bounds = [float(b) for b in found.groups()]
    from gradnmpc_ros import get_model, GradientNMPC
    import shared_runs
    model = get_model('unicycle', ts=0.01)
    ctrl = GradientNMPC(model, 10, u_max=(0.3, 0.3), initial_sequence='random', seed=0,
                        reseed='off')
    errors = shared_runs.closed_loop(model, ctrl, (0.0, 5.0, 0.0), 100000).errors()
    assert bounds[0] <= errors[10000] <= bounds[1], f'|x| at 100 s is {errors[10000]:.3g}'
    assert bounds[2] <= errors[100000] <= bounds[3], f'|x| at 1000 s is {errors[100000]:.3g}'


def lockstep_rows():
    """Return the README's real time vs lockstep table: stem -> (label, lockstep cell)."""
    part = README.split('| config | real time | lockstep |')[1]
    rows = {}
    for line in part.strip().splitlines()[1:]:
        if not line.startswith('|'):
            break
        label, _, lockstep = [cell.strip() for cell in line.strip('|').split('|')]
        rows[re.match(r'\w+', label).group(0)] = (label, lockstep)
    return rows


def seconds_spread(text):
    """Return '0.12 s' as (0.12, 0.12), '28-31 s' as (28.0, 31.0)."""
    first, _, last = text.split()[0].partition('-')
    return float(first), float(last or first)


@pytest.mark.parametrize('stem', STEM_PARAMS)
def test_the_lockstep_times_of_readme_and_configs_are_the_shipped_configs_runs(stem):
    # Lockstep equals the core's closed loop (test_controller_node), so the README's lockstep
    # column and each config's "lockstep ... s" comment are the core's tick x ts, to the
    # config's tolerance, with the config as shipped (reseed auto): exactly (3 digits), or
    # within the spread stated for a saturated run, which depends on rounding.
    label, cell = lockstep_rows()[stem]
    first, last = seconds_spread(cell)
    # run past the claimed time (to max_time at most): a later convergence shows as one
    config, errors, _ = core_run(stem, int(last * 110) + 200, as_shipped=True)
    tick = first_tick_below(errors, config.experiment['tolerance'])
    assert tick is not None, f'{stem}: not converged by {len(errors) - 1} ticks'
    seconds = tick * config.controller['ts']
    if first == last:
        assert cell == f'{seconds:.3g} s', f'{stem}: lockstep converges in {seconds:.3g} s, ' \
            f'the README says {cell}'
    else:
        assert first <= seconds <= last and last <= 2 * first, (
            f'{stem}: lockstep converges in {seconds:.3g} s, the README says {cell}')
    tolerance = re.search(r'\(to ([\d.e-]+)\)', label)
    assert tolerance and float(tolerance.group(1)) == config.experiment['tolerance'], label
    horizon = re.search(r'M = (\d+)', label)
    assert not horizon or int(horizon.group(1)) == config.controller['horizon']
    comment = (REPO / 'config' / f'{stem}.yaml').read_text().split('/**/sim')[0]
    assert re.search(r'lockstep ' + re.escape(cell), comment), (
        f'{stem}.yaml says {re.search(r"lockstep [^;.,]*", comment).group(0)!r}, the README '
        f'{cell}')
    if stem == 'double_chain_constrained':  # the lockstep paragraph of Measured
        found = re.search(r'--lockstep --no-record` converged in (\d+)-(\d+) ticks',
                          ' '.join(README.split()))
        assert found and int(found.group(1)) <= tick <= int(found.group(2))
    # the delay section's table of real-time runs: its lockstep tick (or spread)
    delay_table = README.split('| config | lockstep tick |')[1].split('\n\n')[0]
    said = re.search(rf'^\s*\| {stem} \| ([\d-]+) \|', delay_table, re.M)
    assert said, f"{stem}: no row in the delay section's table"
    low, high = tick_spread(said.group(1))
    assert low <= tick <= high and (low == high) == (first == last), (
        f'{stem}: lockstep tick {tick}, the delay table says {said.group(1)}')


def test_the_disagreement_notes_quote_the_convergence_table():
    rows = {row['run']: row for row in convergence_rows()}
    prose = ' '.join(README.split())
    parked = rows['unicycle_constrained']['ROS: time [s]']
    assert f'uses M = 100, which parks in {parked} s' in prose
    assert (f"The constrained chain takes {rows['double_chain_constrained']['ROS: time [s]']} s "
            'at M = 10') in prose
    assert f"unconstrained, which takes {rows['double_chain']['ROS: time [s]']} s here" in prose
    peaks = [round(float(rows[stem]['max abs u']), -1) for stem in ('unicycle', 'double_chain')]
    assert f'(|u| up to {peaks[0]:.0f} for the unicycle, {peaks[1]:.0f} for the chain)' in prose
