"""Sphinx configuration of the gpff_opt documentation (user guide + API reference).

Build from the repository root (``pip install ".[docs]"`` first)::

    python -m sphinx -W --keep-going -b html .docs .docs/_build/html

``-W`` turns every warning into an error (CI builds it so, see ``.ci/run``). The sources live in
the hidden ``.docs/`` folder because the repository's top level is fixed; they are not part of
the installed package.
"""

from __future__ import annotations

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # document this checkout, not an installed copy

import gpff_opt  # noqa: E402

project = "gpff_opt"
author = "gpff_opt contributors"
copyright = "gpff_opt contributors"
release = version = gpff_opt.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "numpydoc"]
root_doc = "index"
exclude_patterns = ["_build"]
templates_path: list[str] = []

# autodoc: members in source order, signatures with their type hints as written
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "undoc-members": False}
autodoc_preserve_defaults = True

# numpydoc: its own member tables would need autosummary stubs; autodoc lists the members
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True

html_theme = "alabaster"
html_title = f"gpff_opt {release}"
html_static_path: list[str] = []


# The docstrings are plain text for help() as much as for Sphinx: |f| is an absolute value or a
# norm, not an RST substitution. Escape such pairs (outside ``literals``) before docutils reads them.
_LITERAL = re.compile(r"(``.+?``)")
_BARS = re.compile(r"(?<![\\|\w`])\|(?=[^\s|])([^|`]*?[^\s|\\])\|(?![\w|])")


def _escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    for i, line in enumerate(lines):
        if "|" in line and not line.lstrip().startswith(("| ", "+-", "+=")):  # not line blocks, grid tables
            parts = _LITERAL.split(line)
            lines[i] = "".join(p if k % 2 else _BARS.sub(r"\\|\1\\|", p) for k, p in enumerate(parts))


# Dataclass fields are described in their class's Parameters/Attributes section; autodoc would
# list each a second time as a bare attribute.
_FIELDS = {f for name in gpff_opt._EXPORTS for f in getattr(getattr(gpff_opt, name), "__dataclass_fields__", ())}


def _skip_fields(app, what, name, obj, skip, options):
    if what == "class" and name in _FIELDS and not callable(obj) and not isinstance(obj, property):
        return True
    return None


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-skip-member", _skip_fields)
