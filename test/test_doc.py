"""The documentation in doc/ builds with Sphinx (myst, autodoc) and no warning."""

import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_the_documentation_builds_without_a_warning(tmp_path):
    # -W: a warning (a broken reference, a docstring reST cannot read, a page outside every
    # toctree) fails the build; -E: no saved state
    done = subprocess.run(
        [sys.executable, '-m', 'sphinx', '-W', '-E', '-q', '-b', 'html',
         str(REPO / 'doc'), str(tmp_path / 'html')],
        capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    api = (tmp_path / 'html' / 'api.html').read_text()
    # the API pages come from the numpydoc docstrings of the core
    assert 'gradnmpc_ros.core.nmpc.GradientNMPC' in api
    assert 'predicted_error' in api
