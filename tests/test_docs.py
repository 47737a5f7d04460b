"""Documentation (issue #12): numpydoc Parameters/Returns on every public function, class and
method of the flat API, the API reference covering every exported name, and the user guide's
code running to the numbers of the simulated machine it describes.

The docs themselves are built with warnings as errors by ``.ci/run``
(``python -m sphinx -W -b html .docs OUT``)."""

from __future__ import annotations

import importlib
import inspect
import pathlib
import re
from typing import Any

import numpy as np
import pytest
from numpydoc.docscrape import NumpyDocString

import gpff_opt

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / ".docs"

# Docstrings in modules this branch may not edit (issue #12 is shared between branches); their
# owners fill them after merging, and the strict xfail then reports the entry to delete here.
PENDING: dict[str, str] = {
}


def _is_none(annotation: Any) -> bool:
    """``-> None`` (and a context manager's ``-> Iterator[None]``): nothing to describe."""
    return (annotation is None or annotation is type(None)
            or annotation in ("None", "NoReturn", "Never", "Iterator[None]", "Generator[None, None, None]"))


def _params(func: Any) -> list[str]:
    """Parameters a caller passes (``*args``/``**kwargs`` as written in numpydoc)."""
    out = []
    for i, p in enumerate(inspect.signature(func).parameters.values()):
        if i == 0 and p.name in ("self", "cls"):
            continue
        out.append({p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name)
    return out


def _documented(doc: NumpyDocString, *sections: str) -> set[str]:
    names = set()
    for section in sections:
        for item in doc[section]:
            names.update(n.strip() for n in item.name.split(","))
    return names


def _problems(func: Any, doc: NumpyDocString, params_doc: NumpyDocString | None = None,
              needs_returns: bool = True, sections: tuple[str, ...] = ("Parameters", "Other Parameters")) -> list[str]:
    """What ``func``'s docstring lacks: undocumented parameters and a missing Returns/Yields."""
    out = []
    names = [n for n in _params(func) if n not in ("*args", "**kwargs")] + \
        [n for n in _params(func) if n in ("*args", "**kwargs")]
    have = _documented(params_doc or doc, *sections)
    missing = [n for n in names if n not in have and n.lstrip("*") not in have]
    if missing:
        out.append(f"Parameters lacks {', '.join(missing)}")
    if needs_returns and not _is_none(inspect.signature(func).return_annotation) and not (doc["Returns"] or doc["Yields"]):
        out.append("no Returns section")
    return out


#: sub-packages whose ``__all__`` is public API beside the flat names (``from gpff_opt.gp import
#: blas_threads``); their names are checked under ``<package>.<name>``
SUBPACKAGES = ("gpff_opt.reference", "gpff_opt.plant", "gpff_opt.gp", "gpff_opt.feedforward", "gpff_opt.io")


def _public_names() -> dict[str, Any]:
    names = {name: getattr(gpff_opt, name) for name in sorted(gpff_opt._EXPORTS)}
    flat = {id(obj) for obj in names.values()}
    for pkg in SUBPACKAGES:
        mod = importlib.import_module(pkg)
        for name in sorted(mod.__all__):
            obj = getattr(mod, name)
            if id(obj) not in flat and (inspect.isfunction(obj) or inspect.isclass(obj)):
                names[f"{pkg}.{name}"] = obj
    return names


def _public_api() -> dict[str, list[str]]:
    """Every public function, class and method of the API → what its docstring lacks."""
    found: dict[str, list[str]] = {}
    for name, obj in _public_names().items():
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            continue  # error classes: a message is their whole interface
        if inspect.isfunction(obj):
            found[name] = _problems(obj, NumpyDocString(inspect.getdoc(obj) or ""))
        elif inspect.isclass(obj):
            cdoc = NumpyDocString(inspect.getdoc(obj) or "")
            init = obj.__init__
            if inspect.isfunction(init) and init.__qualname__.startswith(obj.__name__ + "."):
                is_dc = "__dataclass_fields__" in vars(obj)
                found[f"{name}.__init__"] = _problems(
                    init, cdoc, needs_returns=False,
                    sections=("Parameters", "Other Parameters", "Attributes") if is_dc else
                    ("Parameters", "Other Parameters"))
            for mname in sorted(dir(obj)):
                if mname.startswith("_") and mname != "__call__":
                    continue
                owner = next((c for c in obj.__mro__ if mname in vars(c)), None)
                if owner is None or not owner.__module__.startswith("gpff_opt"):
                    continue  # inherited from the standard library or a dependency
                raw = vars(owner)[mname]
                func = raw.__func__ if isinstance(raw, (staticmethod, classmethod)) else raw
                if not inspect.isfunction(func):
                    continue  # properties and class attributes
                found[f"{name}.{mname}"] = _problems(func, NumpyDocString(inspect.getdoc(func) or ""))
    return found


_API = _public_api()


@pytest.mark.parametrize("qualname", [pytest.param(q, marks=pytest.mark.xfail(reason=PENDING[q], strict=True))
                                      if q in PENDING else q for q in sorted(_API)])
def test_public_docstring_has_parameters_and_returns(qualname):
    assert _API[qualname] == [], f"{qualname}: " + "; ".join(_API[qualname])


def test_pending_entries_are_public_names():
    assert sorted(set(PENDING) - set(_API)) == []


def test_checker_finds_a_missing_section():
    # the checker itself: a function without Parameters/Returns is reported, a complete one is not
    def bare(x, *, y=1):
        """Summary only."""
        return x

    def full(x, *, y=1) -> int:
        """Summary.

        Parameters
        ----------
        x, y : int
            Values.

        Returns
        -------
        int
        """
        return x

    def none(x) -> None:
        """Summary.

        Parameters
        ----------
        x : int
        """

    assert _problems(bare, NumpyDocString(bare.__doc__)) == ["Parameters lacks x, y", "no Returns section"]
    assert _problems(full, NumpyDocString(full.__doc__)) == []
    assert _problems(none, NumpyDocString(none.__doc__)) == []


def test_api_reference_documents_every_public_name():
    # every flat name under ``gpff_opt`` and every sub-package name checked above under its package
    documented, module = [], ""
    for line in (DOCS / "api.rst").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\.\. currentmodule:: ([\w.]+)$", line)
        if m:
            module = m.group(1)
        m = re.match(r"^\.\. auto(?:class|function|exception|data):: (\w+)$", line)
        if m:
            documented.append(m.group(1) if module == "gpff_opt" else f"{module}.{m.group(1)}")
    assert sorted(documented) == sorted(_public_names())


def _guide_code() -> list[str]:
    text = (DOCS / "guide.rst").read_text(encoding="utf-8")
    blocks = []
    for m in re.finditer(r"^\.\. code-block:: python\n((?:\n|   .*\n)+)", text, flags=re.M):
        lines = [ln[4:] if ln.startswith("    ") else ln.strip() for ln in m.group(1).splitlines()]
        blocks.append("\n".join(ln for ln in lines if not ln.startswith(":")))
    return blocks


def test_user_guide_code_runs_and_learns_the_machine(tmp_path, monkeypatch):
    """The guide's blocks, in order, in one namespace: ILCBF at ρ = 0 recovers the simulated
    machine's damping and mass, the GP's θ(ρ*) matches the position-dependent mass the guide
    simulates at positions it never trained on, and the diagnosis writes its report."""
    blocks = _guide_code()
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    ns: dict[str, Any] = {}
    for code in blocks:
        exec(compile(code, str(DOCS / "guide.rst"), "exec"), ns)  # noqa: S102 - the project's own guide
    np.testing.assert_allclose(ns["history"].theta_final, [10.0, ns["mass_at"]([0.0])], rtol=1e-3)
    true_mass = [2.0 + 0.5 * np.sin(2 * np.pi * p / 0.05) for p in (0.0125, 0.03)]  # the guide's machine
    np.testing.assert_allclose(ns["theta"][:, 1], true_mass, rtol=2e-3)
    np.testing.assert_allclose(ns["theta"][:, 0], 10.0, rtol=2e-3)
    assert ns["f"].shape == (ns["ref"].r.shape[0], 1)
    assert ns["d"].verdict == "explained"
    assert (tmp_path / "runs" / "demo" / "report.json").is_file()
