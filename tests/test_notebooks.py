"""The project's notebooks executed in a Jupyter kernel (nbclient), as a student opens them.

The notebooks are the exercises' (``gpff exercise start N DIR`` writes ``exerciseN.ipynb``, and
``gpff exercise solution N --reveal --out DIR`` the solution's). Each exercise folder is prepared
by :func:`gpff_opt.problems.exercises.start`, then in a fresh ``python3`` kernel

* the reference solution's notebook runs top to bottom without an error and shows its figures
  inline (Jupyter's own backend: the library chose none), and
* the template's notebook runs up to the student's first TODO, which is the template's own
  ``NotImplementedError`` — everything before it (imports, data, helpers) works.

Needs the ``notebooks`` extra (nbclient, nbformat, ipykernel; part of ``.[test]``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

import gpff_opt  # noqa: E402
from gpff_opt.problems import exercises as ex  # noqa: E402

#: the folder holding the gpff_opt this test imported (the source tree or site-packages): the
#: kernel imports the same copy
IMPORT_ROOT = str(Path(gpff_opt.__file__).resolve().parents[1])
TIMEOUT = 600  # per cell (s); the slowest solution cell takes seconds on a quiet machine


def _kernel_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}  # Jupyter's inline backend, as a user gets
    env["PYTHONPATH"] = os.pathsep.join([IMPORT_ROOT, *filter(None, [os.environ.get("PYTHONPATH")])])
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _execute(path: Path):
    nb = nbformat.read(str(path), as_version=4)
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute(env=_kernel_env())
    except nbclient.exceptions.CellExecutionError as exc:
        return nb, exc
    return nb, None


def _outputs(nb, kind):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == kind]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    """One folder per exercise, as ``gpff exercise start`` leaves it, plus the solution notebook."""
    out = {}
    for e in ex.EXERCISES:
        d = tmp_path_factory.mktemp(f"nb{e.number}")
        ex.start(e.number, d)
        sol = d / f"exercise{e.number}_solution.ipynb"
        nbformat.write(nbformat.from_dict(ex.notebook(e.number, "solution")), str(sol))
        out[e.number] = d
    return out


@pytest.mark.slow
@pytest.mark.parametrize("number", [e.number for e in ex.EXERCISES])
def test_solution_notebook_runs_and_shows_its_figures(number, prepared):
    nb, err = _execute(prepared[number] / f"exercise{number}_solution.ipynb")
    assert err is None, f"exercise {number}: {err}"
    assert _outputs(nb, "error") == []
    images = [o for o in _outputs(nb, "display_data") if "image/png" in o.get("data", {})]
    saved = list((prepared[number] / "figures").glob("*.png")) if (prepared[number] / "figures").exists() else []
    assert len(images) >= 1 and len(images) >= len(saved) > 0, (len(images), saved)


@pytest.mark.slow
@pytest.mark.parametrize("number", [e.number for e in ex.EXERCISES])
def test_template_notebook_runs_up_to_the_first_todo(number, prepared):
    path = prepared[number] / f"exercise{number}.ipynb"
    nb, err = _execute(path)
    assert err is not None and err.ename == "NotImplementedError", f"exercise {number}: {err}"
    # the error is one of the template's own TODOs, word for word
    src = ex.template_source(number)
    assert str(err.evalue) and str(err.evalue)[:60] in src
