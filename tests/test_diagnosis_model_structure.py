"""Structure of the diagnosis model code (issue #10): no import cycles in gpff_opt (data ↔ model ↔
residual and effects ↔ fastsim were cycles), no library module that names a catalogue problem, and
every catalogue problem providing its own diagnosis_model() (declared as an entry point)."""

from __future__ import annotations

import ast
import importlib
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: command-line layers: they may know the project's catalogue
CLI_MODULES = {"gpff_opt.cli", "gpff_opt.exercise_cli", "gpff_opt.diagnosis.cli"}


def _modules() -> dict:
    mods = {}
    for f in (ROOT / "gpff_opt").rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = f
    return mods


def _imports(name: str, path: pathlib.Path, mods: dict) -> set:
    """Every module of ``mods`` that ``name`` imports, at module level or inside functions."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg
                for _ in range(node.level - 1):
                    base = base.rsplit(".", 1)[0]
                base = base + ("." + node.module if node.module else "")
            else:
                base = node.module or ""
            for a in node.names:
                out.add(base + "." + a.name if base + "." + a.name in mods else base)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {t for t in out if t in mods and t != name and not name.startswith(t + ".")}


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one module (Tarjan)."""
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    index, low, stack, on, out, count = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = count[0]
        count[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_in_the_library():
    mods = _modules()
    graph = {m: _imports(m, p, mods) for m, p in mods.items()}
    # the test can fail: it sees the two cycles this issue removed when they are put back
    assert {"gpff_opt.diagnosis.effects", "gpff_opt.diagnosis.fastsim"} <= set(graph) and graph
    assert _cycles(graph) == []
    assert "gpff_opt.diagnosis.residual" not in graph["gpff_opt.diagnosis.model"]
    assert "gpff_opt.diagnosis.data" not in graph["gpff_opt.diagnosis.model"]
    assert "gpff_opt.diagnosis.fastsim" not in graph["gpff_opt.diagnosis.effects"]


def test_no_library_module_names_the_problem_catalogue():
    offenders = []
    for name, path in _modules().items():
        if name in CLI_MODULES:
            continue
        pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            # the catalogue under either name: problems (checkout) or gpff_opt.problems (installed)
            if isinstance(node, ast.Import) and any(_is_catalogue(a.name) for a in node.names):
                offenders.append(name)
            if isinstance(node, ast.ImportFrom):
                base = ".".join(pkg[:len(pkg) - node.level + 1] if node.level else [])
                mod = ".".join(x for x in (base, node.module or "") if x)
                if _is_catalogue(mod) or any(_is_catalogue(f"{mod}.{a.name}") for a in node.names):
                    offenders.append(name)
    assert offenders == []


def _is_catalogue(module: str) -> bool:
    return module.split(".")[0] == "problems" or module == "gpff_opt.problems" or module.startswith("gpff_opt.problems.")


def test_every_catalogue_problem_provides_its_model_and_declares_the_entry_point():
    tomllib = pytest.importorskip("tomllib")
    problems = importlib.import_module("problems")
    from gpff_opt.diagnosis import MachineModel
    from gpff_opt.diagnosis.model import ENTRY_POINT_GROUP

    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"][ENTRY_POINT_GROUP]
    for entry in problems.CATALOGUE:
        module = problems.load(entry.name)
        model = module.diagnosis_model()
        assert isinstance(model, MachineModel) and model.name == entry.name
        mod_name, fn = eps[entry.name].split(":")
        assert getattr(importlib.import_module(mod_name), fn) is module.diagnosis_model


def test_registered_names_resolve_and_unknown_names_are_named_errors():
    from gpff_opt.diagnosis import load_model, register_model
    from gpff_opt.diagnosis.cli import resolve_model
    from gpff_opt.errors import InputError

    problems = importlib.import_module("problems")
    register_model("test-stage", problems.load("mass-damper").diagnosis_model)
    assert load_model("test-stage").name == "mass-damper"
    assert resolve_model("example1").name == "example1"          # the CLI knows the catalogue
    with pytest.raises(InputError, match="no-such-model"):
        load_model("no-such-model")
    with pytest.raises(InputError, match="--model"):
        resolve_model("no-such-model")
