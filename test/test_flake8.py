"""Style check of the package's Python files with ament_flake8 (99 columns, single quotes)."""

import pathlib

from ament_flake8.main import main_with_errors
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PATHS = ['gradnmpc_ros', 'sim_nodes', 'launch', 'benchmarks', 'test', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    paths = [str(REPO / p) for p in PATHS if (REPO / p).exists()]
    rc, errors = main_with_errors(argv=paths)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
