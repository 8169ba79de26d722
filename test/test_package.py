"""Tests of the packaging: package.xml, setup.py entry points, the colcon install, layering."""

import ast
import os
import pathlib
import subprocess
import sys

from catkin_pkg.package import parse_package
import gradnmpc_ros_entry
import pytest
import ros_harness

REPO = ros_harness.REPO
SOURCE_DIRS = ('gradnmpc_ros', 'sim_nodes')

# The executables of the team contract: name -> module:function.
CONTRACT = {
    'sim': 'sim_nodes.simulator_node:main',
    'controller': 'gradnmpc_ros.controller_node:main',
    'fleet': 'sim_nodes.fleet:main',
    'experiment': 'gradnmpc_ros.experiment:main',
    'record': 'gradnmpc_ros.logs.recorder_node:main',
    'replay': 'gradnmpc_ros.logs.replay_node:main',
    'plot': 'gradnmpc_ros.logs.plot:main',
    'paper': 'gradnmpc_ros.paper:main',
    'sweep': 'gradnmpc_ros.sweep.cli:main',
    'reindex': 'gradnmpc_ros.logs.reindex:main',
}
# argparse tools: `--help` must work without a ROS graph
TOOLS = ('fleet', 'experiment', 'plot', 'paper', 'sweep', 'reindex')

# Top-level modules whose rosdep key differs from the module name (ROS packages: same name).
ROSDEP_KEYS = {
    'numpy': 'python3-numpy',
    'numba': 'python3-numba',
    'matplotlib': 'python3-matplotlib',
    'yaml': 'python3-yaml',
    'mcap': 'python3-mcap',
    'mcap_ros2': 'python3-mcap-ros2-support',
    'rosbags': 'python3-rosbags',
    'tqdm': 'python3-tqdm',
    'distributed': 'python3-distributed',
    'casadi': 'python3-casadi',
}


@pytest.fixture(scope='module')
def package():
    return parse_package(str(REPO / 'package.xml'))


def _imports(path):
    """Return the top-level module names a file imports (absolute imports only)."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def _third_party_imports():
    """Return {module: [files]} of every non-stdlib, non-own import in the package sources."""
    found = {}
    for directory in SOURCE_DIRS:
        for path in sorted((REPO / directory).rglob('*.py')):
            for name in _imports(path):
                if name in sys.stdlib_module_names or name in SOURCE_DIRS:
                    continue
                found.setdefault(name, []).append(str(path.relative_to(REPO)))
    return found


def test_package_xml_is_format_3_ament_python(package):
    assert package.name == 'gradnmpc_ros'
    assert package.package_format == 3
    assert package.get_build_type() == 'ament_python'
    assert {d.name for d in package.test_depends} >= {
        'ament_flake8', 'ament_pep257', 'python3-pytest'}
    package.validate()


def test_exec_depends_cover_every_third_party_import(package):
    declared = {d.name for d in package.exec_depends}
    missing = {}
    for module, files in _third_party_imports().items():
        key = ROSDEP_KEYS.get(module, module)
        if key not in declared:
            missing[module] = (key, files)
    assert not missing, (
        'imports without an exec_depend in package.xml (module: (rosdep key, files)); add the key '
        'there and, if it differs from the module name, to ROSDEP_KEYS here: %r' % missing)


def test_import_scan_sees_real_imports(tmp_path):
    source = tmp_path / 'mod.py'
    source.write_text('import numpy.linalg\nfrom rclpy.node import Node\nfrom . import x\n'
                      'import os\n')
    assert _imports(source) == {'numpy', 'rclpy', 'os'}


def test_setup_entry_points_match_the_contract():
    assert gradnmpc_ros_entry.TOOLS == CONTRACT


def test_setup_cfg_installs_scripts_to_lib_package():
    text = (REPO / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/gradnmpc_ros' in text
    assert 'install_scripts=$base/lib/gradnmpc_ros' in text


def test_build_put_marker_and_executables_where_ros2_run_looks():
    prefix = ros_harness.package_prefix()
    assert (prefix / ros_harness.MARKER).is_file()
    assert (prefix / 'share' / 'gradnmpc_ros' / 'package.xml').is_file()
    shebangs = set()
    for name in CONTRACT:
        path = ros_harness.executable(name)
        assert path.parent == prefix / 'lib' / 'gradnmpc_ros'
        shebangs.add(path.read_text().splitlines()[0])
    # The wrappers run the venv's python (the one running the tests), so children see its packages.
    assert len(shebangs) == 1
    interpreter = pathlib.Path(shebangs.pop()[2:].strip())
    assert interpreter.resolve() == pathlib.Path(sys.executable).resolve()


def test_ament_index_finds_the_package_like_ros2_run(ros_env):
    code = ('from ament_index_python.packages import get_package_prefix as prefix\n'
            'from ament_index_python.packages import get_package_share_directory as share\n'
            "print(prefix('gradnmpc_ros'))\nprint(share('gradnmpc_ros'))")
    out = subprocess.run([sys.executable, '-c', code], env=dict(os.environ, **ros_env),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    prefix, share = out.stdout.split()
    assert pathlib.Path(prefix) == ros_harness.package_prefix()
    assert pathlib.Path(share) == pathlib.Path(prefix) / 'share' / 'gradnmpc_ros'


@pytest.mark.parametrize('folder,pattern', [('config', '*.yaml'), ('config/tracking', '*.yaml'),
                                            ('launch', '*.launch.py'), ('sweeps', '*.yaml')])
def test_config_and_launch_files_are_installed(folder, pattern):
    sources = sorted(p.name for p in (REPO / folder).glob(pattern))
    assert sources, f'no {folder}/{pattern}'
    share = ros_harness.package_prefix() / 'share' / 'gradnmpc_ros' / folder
    installed = sorted(p.name for p in share.glob(pattern))
    assert installed == sources, 'rebuild with scripts/bootstrap'


def _module_file(target):
    """Return the source file of an entry point's module (a package's ``__init__.py``)."""
    module = target.split(':')[0]
    path = REPO.joinpath(*module.split('.'))
    return path / '__init__.py' if path.is_dir() else path.with_suffix('.py')


def _run_python(code):
    """Run code in a fresh venv interpreter with the isolated environment."""
    env = dict(os.environ, **ros_harness.isolated_environ())
    return subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                          timeout=120, cwd=str(REPO))


@pytest.mark.parametrize('name', sorted(CONTRACT))
def test_entry_point_targets_exist_and_import_without_side_effects(name):
    target = CONTRACT[name]
    assert _module_file(target).is_file(), f'{target}: no such module'
    module, func = target.split(':')
    code = ('import importlib, rclpy\n'
            'm = importlib.import_module(%r)\n'
            'assert callable(getattr(m, %r)), "no callable %s"\n'
            'assert not rclpy.ok(), "importing the module initialised rclpy"\n' % (
                module, func, target))
    out = _run_python(code)
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize('name', TOOLS)
def test_installed_tool_answers_help(name):
    with ros_harness.NodeProcess(ros_harness.executable(name), args=['--help']) as proc:
        status = proc.wait(120)
    assert status == 0, proc.output()
    assert 'usage' in proc.output().lower()


def test_import_gradnmpc_ros_does_not_import_rclpy():
    core = sorted(p.stem for p in (REPO / 'gradnmpc_ros' / 'core').glob('*.py')
                  if p.stem != '__init__')
    code = ('import importlib, sys\nimport gradnmpc_ros\n'
            'for name in %r:\n    importlib.import_module("gradnmpc_ros.core." + name)\n'
            'ros = ("rclpy", "rosidl_runtime_py")\n'
            'bad = sorted(m for m in sys.modules if m.split(".")[0] in ros)\n'
            'assert not bad, bad\n' % core)
    out = _run_python(code)
    assert out.returncode == 0, out.stderr
