"""Sphinx configuration of the vr_uav documentation (the rosdoc2 layout: doc/conf.py,
doc/index.md). Build with `make docs` (warnings are errors, nitpicky) into build/doc/html."""
from pathlib import Path
import sys

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / '_ext'))
sys.path.insert(0, str(HERE.parent))   # the cores, importable from the checkout

project = 'vr_uav_control'
author = 'vr_uav maintainers'
copyright = '2026, vr_uav maintainers'   # noqa: A001 - Sphinx's name
release = version = '0.1.0'

extensions = [
    'myst_parser',
    'sphinx.ext.autodoc',
    'sphinx.ext.mathjax',
    'literal_docstrings',      # docstrings shown as written (they are not reST)
    'parameter_reference',     # doc/parameters.md must equal the code's tables
]
source_suffix = {'.md': 'markdown'}
root_doc = 'index'
exclude_patterns = ['_build', '_ext']
myst_enable_extensions = []
myst_heading_anchors = 4
nitpicky = True
# Type hints stay out of signatures: they name numpy and dataclass types that have no page.
autodoc_typehints = 'none'
autodoc_default_options = {'members': True, 'undoc-members': False, 'member-order': 'bysource'}
autodoc_mock_imports = []
html_theme = 'alabaster'
html_title = 'vr_uav_control'
html_static_path = []
suppress_warnings = []
# Attribute types of the dataclasses name numpy's classes, which have no page here (the build
# is offline, so no intersphinx): those references are not checked.
nitpick_ignore_regex = [('py:class', r'(numpy|np)\..*')]
