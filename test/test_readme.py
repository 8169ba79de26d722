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


def blocks(language='bash'):
    """Return the README's fenced code blocks of ``language``, in order."""
    return re.findall(rf'```{language}\n(.*?)```', README, re.S)


def ros_install_blocks():
    """Return the bash blocks of the 'On a ROS 2 Jazzy install' section."""
    part = README.split('## On a ROS 2 Jazzy install')[1].split('\n## ')[0]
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
    part = README.split('## In a plain venv')[1].split('\n## ')[0]
    (block,) = re.findall(r'```bash\n(.*?)```', part, re.S)
    nodes = [line for line in block.splitlines() if '/controller ' in line or '/sim ' in line]
    assert len(nodes) == 2 and nodes[0].split('#')[0].rstrip().endswith('&'), nodes
    assert 'kill -INT %1' in block


def test_readme_says_what_the_demo_needs_and_how_long_it_took():
    intro = README.split('## Contents')[0]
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
    assert 'experiment unicycle.yaml' in README.split('## Contents')[0]
