"""Docstring check of the package's Python files with ament_pep257 (the ament convention)."""

import pathlib

from ament_pep257.main import main
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PATHS = ['gradnmpc_ros', 'sim_nodes', 'launch', 'benchmarks', 'test', 'setup.py']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    paths = [str(REPO / p) for p in PATHS if (REPO / p).exists()]
    rc = main(argv=paths)
    assert rc == 0, 'Found code style errors / warnings (printed above)'
