"""The problem catalogue as ``gpff_opt.problems`` in a source checkout — one copy under one name.

Installed (``pip install .``), the repository folder ``problems/`` *is* the sub-package
``gpff_opt.problems`` (``pyproject.toml`` maps it there), and no top-level ``problems`` module
exists. In a source checkout the folder sits beside ``gpff_opt/``; this module makes the same
name work there, so that code, entry points (``gpff_opt.problems.mass_damper:diagnosis_model``)
and exercises import the catalogue by one name wherever they run.

The checkout's own short name ``problems`` (tests, benchmarks and scripts run from the repository
root, where it is importable as a folder) is an *alias*: ``import problems.wire_bonder`` returns
the module object ``gpff_opt.problems.wire_bonder`` itself, never a second copy with its own
classes and registries.

Only a source checkout is affected (``gpff_opt/problems`` absent, ``../problems/__init__.py``
present): one finder is put at the front of :data:`sys.meta_path` that answers for exactly the
names ``gpff_opt.problems``, ``problems`` and ``problems.*``; an installed package changes nothing.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path

CANONICAL = "gpff_opt.problems"
ALIAS = "problems"


def source_folder() -> Path | None:
    """The checkout's ``problems/`` folder when ``gpff_opt`` runs from a source checkout, else None."""
    pkg = Path(__file__).resolve().parent
    if (pkg / "problems" / "__init__.py").is_file():  # installed layout: a real sub-package
        return None
    folder = pkg.parent / "problems"
    return folder if (folder / "__init__.py").is_file() else None


class _AliasLoader(importlib.abc.Loader):
    """Loads ``problems[.X]`` as the already imported (or now imported) ``gpff_opt.problems[.X]``."""

    def __init__(self) -> None:
        self._specs: dict[str, importlib.machinery.ModuleSpec] = {}

    def create_module(self, spec):
        module = importlib.import_module(CANONICAL + spec.name[len(ALIAS):])
        self._specs[spec.name] = module.__spec__  # type: ignore[assignment]  # an imported module has one; restored below
        return module

    def exec_module(self, module) -> None:
        module.__spec__ = self._specs.pop(module.__spec__.name)

    def get_code(self, fullname):
        """The canonical module's code (``python -m problems.exercises.build`` runs it as ``__main__``)."""
        canonical = CANONICAL + fullname[len(ALIAS):]
        spec = importlib.util.find_spec(canonical)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "get_code"):
            raise ImportError(f"no code for {canonical!r}")
        return spec.loader.get_code(canonical)


class SourceCatalogueFinder(importlib.abc.MetaPathFinder):
    """``gpff_opt.problems`` → the checkout's ``problems/``; ``problems[.X]`` → an alias of it."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._alias = _AliasLoader()

    def find_spec(self, fullname, path=None, target=None):
        if fullname == CANONICAL:
            return importlib.util.spec_from_file_location(
                CANONICAL, self.folder / "__init__.py", submodule_search_locations=[str(self.folder)])
        if fullname == ALIAS or fullname.startswith(ALIAS + "."):
            canonical = CANONICAL + fullname[len(ALIAS):]
            if canonical not in sys.modules and importlib.util.find_spec(canonical) is None:
                return None
            return importlib.machinery.ModuleSpec(fullname, self._alias,
                                                  is_package=fullname == ALIAS or None)
        return None


def install() -> None:
    """Put the finder first on :data:`sys.meta_path` (once) when running from a source checkout."""
    folder = source_folder()
    if folder is None or any(isinstance(f, SourceCatalogueFinder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, SourceCatalogueFinder(folder))
