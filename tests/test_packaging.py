"""Packaging: the catalogue is installed as ``gpff_opt.problems`` (no top-level ``problems``), and a
source checkout has one copy of each catalogue module whichever name imports it first."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    tomllib = pytest.importorskip("tomllib")
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _package_folders() -> set[str]:
    """Every folder with an ``__init__.py`` below gpff_opt/ and problems/, as its installed name."""
    names = set()
    for top, installed in (("gpff_opt", "gpff_opt"), ("problems", "gpff_opt.problems")):
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            if "__pycache__" in rel or any(p.startswith(".") for p in rel):
                continue
            names.add(".".join((installed, *rel)))
    return names


def test_pyproject_lists_every_package_folder_under_its_installed_name():
    tool = _pyproject()["tool"]["setuptools"]
    assert set(tool["packages"]) == _package_folders()
    assert tool["package-dir"] == {"gpff_opt.problems": "problems"}
    assert not any(p == "problems" or p.startswith("problems.") for p in tool["packages"])


def test_entry_points_name_the_installed_catalogue():
    eps = _pyproject()["project"]["entry-points"]["gpff_opt.diagnosis_models"]
    assert eps and all(v.startswith("gpff_opt.problems.") for v in eps.values())
    import problems

    assert set(eps) == {e.name for e in problems.CATALOGUE}


_ONE_COPY = r"""
import importlib, json, sys
first = sys.argv[1]
importlib.import_module(first)
import problems, problems.wire_bonder, problems.exercises.framework
from problems import mass_damper
import gpff_opt.problems as canon
import gpff_opt.problems.wire_bonder as wb
from gpff_opt.problems.exercises import framework
files = {}
for name, m in list(sys.modules.items()):
    f = getattr(m, "__file__", None)
    if f and ("problems" in name):
        files.setdefault(f, set()).add(id(m))
print(json.dumps({
    "same": [problems is canon, problems.wire_bonder is wb, problems.exercises.framework is framework,
             mass_damper is canon.mass_damper, canon.load("wire-bonder") is wb],
    "names": sorted({m.__name__ for n, m in sys.modules.items() if n.startswith(("problems", "gpff_opt.problems"))}),
    "duplicates": [f for f, ids in files.items() if len(ids) > 1],
    "config_module": wb.Config.__module__,
}))
"""


@pytest.mark.parametrize("first", ["problems", "problems.wire_bonder", "gpff_opt.problems", "gpff_opt"])
def test_source_checkout_loads_one_copy_whichever_name_comes_first(first):
    res = subprocess.run([sys.executable, "-c", _ONE_COPY, first], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert all(out["same"]), out
    assert out["duplicates"] == []
    assert all(n.startswith("gpff_opt.problems") for n in out["names"]), out["names"]
    assert out["config_module"] == "gpff_opt.problems.wire_bonder"


def test_python_dash_m_through_the_short_name_still_runs():
    """``python -m problems.exercises.build --check`` (documented in the exercises) works in a checkout."""
    res = subprocess.run([sys.executable, "-m", "problems.exercises.build", "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


@pytest.mark.slow
def test_wheel_has_no_top_level_problems_and_its_catalogue_works(tmp_path):
    """Build the wheel (pip, no dependencies), check its file list, install it into a folder and
    use the catalogue and an entry point from there (the source tree is not on sys.path)."""
    wheels = tmp_path / "wheels"
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                         capture_output=True, text=True, timeout=600)
    if res.returncode != 0 and ("No matching distribution" in res.stderr or "Could not find a version" in res.stderr):
        pytest.skip(f"cannot build a wheel here (build dependencies unavailable): {res.stderr.strip()[-200:]}")
    assert res.returncode == 0, res.stderr
    (whl,) = wheels.glob("gpff_opt-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    tops = {n.split("/")[0] for n in names}
    assert "problems" not in tops and not any(t.startswith("problems") for t in tops), tops
    assert {t for t in tops if not t.endswith(".dist-info")} == {"gpff_opt"}
    for f in ("gpff_opt/problems/__init__.py", "gpff_opt/problems/catalogue.py", "gpff_opt/problems/wire_bonder.py",
              "gpff_opt/problems/exercises/ex1_feedforward/text.md", "gpff_opt/py.typed"):
        assert f in names, f
    assert "gpff_opt/_source_catalogue.py" in names  # present, inactive when installed (a real sub-package)
    ep = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(whl).read(ep).decode()
    assert "mass-damper = gpff_opt.problems.mass_damper:diagnosis_model" in text and " problems." not in text

    target = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target",
                          str(target), str(whl)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    script = r"""
import importlib, importlib.metadata as md, importlib.util, json, sys
import gpff_opt, gpff_opt.problems as p
from gpff_opt import _source_catalogue
dist = [d for d in md.distributions(path=[sys.argv[1]]) if d.metadata["Name"] == "gpff_opt"][0]
ep = [e for e in dist.entry_points if e.group == "gpff_opt.diagnosis_models" and e.name == "mass-damper"][0]
fn = ep.load()
spec = importlib.util.find_spec("problems")  # another installation on sys.path may have one
short = None if spec is None else spec.origin
print(json.dumps({"file": gpff_opt.__file__, "catalogue": p.__file__, "names": [e.name for e in p.CATALOGUE],
                  "ep_module": sys.modules[fn.__module__].__file__, "short_name_origin": short,
                  "finder": any(type(f).__name__ == "SourceCatalogueFinder" for f in sys.meta_path),
                  "source_folder": _source_catalogue.source_folder()}))
"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", script, str(target)], cwd=target, capture_output=True, text=True,
                         timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("file", "catalogue", "ep_module"):
        assert Path(out[key]).resolve().is_relative_to(target.resolve()), (key, out[key])
    import problems

    assert out["names"] == [e.name for e in problems.CATALOGUE]
    assert out["finder"] is False and out["source_folder"] is None
    short = out["short_name_origin"]
    assert short is None or not Path(short).resolve().is_relative_to(target.resolve()), short
    assert sorted(p.name for p in target.iterdir() if p.name not in ("bin",) and not p.name.endswith(".dist-info")) == ["gpff_opt"]
