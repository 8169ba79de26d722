"""The README tells the truth: its parameter and convergence tables are the generated ones."""

import pathlib
import re

from gradnmpc_ros.ros.params import markdown_table
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()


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
    first_block = README.split('```')[1]
    assert 'scripts/demo' in first_block and 'scripts/test' in first_block
    assert 'scripts/test' in (REPO / '.ci' / 'run').read_text()


def test_readme_figures_exist():
    for target in re.findall(r'\]\((docs/[^)]+)\)', README):
        assert (REPO / target).exists(), target


def test_readme_choosing_table_is_the_one_sweep_docs_wrote():
    from gradnmpc_ros.sweep.figures import choosing_table
    assert section('choosing') == choosing_table(REPO / 'docs' / 'sweeps')
