"""Sphinx configuration: ``python -m sphinx -W -b html docs docs/_build/html``."""

project = "granular-ball"
author = "the granular-ball developers"
extensions = ["sphinx.ext.autodoc", "numpydoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
root_doc = "index"
html_theme = "alabaster"
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
myst_heading_anchors = 3
suppress_warnings = ["myst.xref_missing"]


def _plain_bars(app, what, name, obj, options, lines):
    """The docstrings write |x| for a norm or a size, which reStructuredText would read as a
    substitution: escape the bars before numpydoc parses them."""
    lines[:] = [line.replace("|", "\\|") for line in lines]


def setup(app):
    app.connect("autodoc-process-docstring", _plain_bars, priority=100)
