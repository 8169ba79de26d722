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


def test_the_python_api_example_runs_as_printed(capsys):
    block = re.search(r'## The Python API\n.*?```python\n(.*?)```', README, re.S).group(1)
    lines = block.splitlines()
    # the last line is a placeholder for the reader's own package
    assert 'mypkg.models:bicycle' in lines[-1]
    exec(compile('\n'.join(lines[:-1]), 'README.md', 'exec'), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith('TickDiagnostics(predicted_error_before=')
    tick, shape = printed[1].split(' [')[0].split(' ', 1)
    assert tick == '13' and shape == '(301, 3)'   # the unicycle's tick in the convergence table
