"""Sphinx configuration of the API reference (``make docs``): autodoc from the docstrings, furo."""

from __future__ import annotations

import ast
import inspect
import sys
import textwrap
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))

project = "d2coplan"
author = "d2coplan maintainers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.napoleon"]
html_theme = "furo"
html_title = "d2coplan API reference"
autosummary_generate = True
autosummary_imported_members = False  # each object is documented once, in its own module
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True  # the docstrings' "Args:" / "Returns:" sections
napoleon_numpy_docstring = False
napoleon_custom_sections = [("Fields", "params_style")]  # the tensorclasses' fields
exclude_patterns = ["_build"]
templates_path: list[str] = []


def _skip_foreign(app, what, name, obj, skip, options):
    """Leave out what other packages put on our classes (e.g. tensordict's ``@tensorclass``
    methods on ``Scenes`` and ``Episodes``): their docstrings are theirs, documented there."""
    module = getattr(obj, "__module__", None)
    if what == "class" and isinstance(module, str) and not module.startswith("d2coplan"):
        return True
    return None


def _source_docstring(app, what, name, obj, options, lines):
    """``@tensorclass`` replaces a class's ``__doc__`` with its signature: document the class's
    own docstring, read back from its source."""
    doc = getattr(obj, "__doc__", None) or ""
    if what == "class" and doc.startswith(getattr(obj, "__name__", "?") + "("):
        real = ast.get_docstring(ast.parse(textwrap.dedent(inspect.getsource(obj))).body[0])
        if real:
            lines[:] = inspect.cleandoc(real).splitlines()


def setup(app):
    app.connect("autodoc-skip-member", _skip_foreign)
    app.connect("autodoc-process-docstring", _source_docstring, priority=400)  # before napoleon
