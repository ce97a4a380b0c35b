"""Sphinx configuration of the rths documentation (``sphinx-build -W -b html docs docs/_build/html``).

Sphinx with the PyData theme, numpydoc and MyST, as scipy and python-control are documented: the
API pages come from the numpydoc docstrings, the reference of the command line and of the input
files is generated from the code at every build (``_ext/rths_reference.py``), and the pages are
Markdown.  No extension reaches the network (no intersphinx): CI builds the docs with warnings as
errors inside its network fence.
"""

import sys
import types
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "rths"
author = "the rths engineers"
copyright = "2026, " + author

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "rths_reference",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"          # numpydoc's Parameters sections say the types
numpydoc_show_class_members = False
numpydoc_validation_checks: set = set()
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = "rths"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
html_static_path: list = []
# numpydoc's References sections list their papers without citing each in the text
suppress_warnings = ["ref.citation"]


def _skip_type_aliases(app, what, name, obj, skip, options):  # noqa: ARG001 - Sphinx passes them all
    """A type alias (``Trial = tuple[...]``) is no object autodoc can sign: the module text says it."""
    return True if isinstance(obj, types.GenericAlias) else None


def setup(app):
    app.connect("autodoc-skip-member", _skip_type_aliases)
