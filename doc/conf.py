"""Sphinx configuration of the gradnmpc_ros documentation (rosdoc2's ``doc/`` layout)."""

import pathlib
import sys
import xml.etree.ElementTree as ElementTree

project = 'gradnmpc_ros'
author = 'gradnmpc_ros developers'
copyright = '2026, ' + author  # noqa: A001 (Sphinx's name for it)
# Built in place (``sphinx doc out``): the package beside this folder, its version from
# package.xml. rosdoc2 runs this file from its own build folder and sets both itself.
_root = pathlib.Path(__file__).resolve().parents[1]
if (_root / 'package.xml').is_file():
    sys.path.insert(0, str(_root))
    release = version = ElementTree.parse(_root / 'package.xml').getroot().findtext('version')

extensions = ['myst_parser', 'sphinx.ext.autodoc', 'sphinx.ext.napoleon',
              'sphinx.ext.mathjax']
source_suffix = {'.md': 'markdown', '.rst': 'restructuredtext'}
myst_enable_extensions = ['dollarmath']
myst_heading_anchors = 3
exclude_patterns = ['_build']
napoleon_google_docstring = False
napoleon_numpy_docstring = True
autodoc_member_order = 'bysource'
autodoc_default_options = {'members': True, 'show-inheritance': True}
# Nodes import rclpy; the core and the log tools import numpy, mcap, matplotlib: all present
# where the package is installed. The API pages document the ROS-free core and the log format.
html_theme = 'alabaster'
html_static_path = []


def _norms_are_text(app, what, name, obj, options, lines):
    """Keep the docstrings' plain-text norms ``|x - x_d|``: reST would read them as substitutions."""
    for index, line in enumerate(lines):
        lines[index] = line.replace('|', r'\|')


def _skip_tuple_fields(app, what, name, obj, skip, options):
    """Skip a named tuple's generated field docs: its Attributes section describes them."""
    if (getattr(obj, '__doc__', None) or '').startswith('Alias for field number'):
        return True
    return None


def setup(app):
    """Register the docstring filters."""
    app.connect('autodoc-process-docstring', _norms_are_text)
    app.connect('autodoc-skip-member', _skip_tuple_fields)
    return {'parallel_read_safe': True}
