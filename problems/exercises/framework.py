"""The machinery behind the teaching exercises: steps and their results, loading a student's file,
templates generated from reference solutions, and notebooks written as plain nbformat-4 JSON.

Checking
--------
A checker is a list of :class:`Step`. Each step calls functions of the student's module with the
checker's *own* seeded inputs and compares what comes back with a target computed independently
(a closed form evaluated by the checker, a brute-force oracle, another library, or the gpff_opt
library itself where the student's code is meant to reproduce it). A step returns an
:class:`Outcome` — passed or not, the number measured, the target, a hint — and
:func:`run_steps` turns exceptions into failed outcomes: ``NotImplementedError`` (an untouched
``# TODO(student)``) reports the TODO's own instruction; any other exception reports its type,
message and the line of the student's file it came from.

Templates
---------
A reference solution marks every gap as::

    # TODO(student): what to do (one or more comment lines)
    ### BEGIN SOLUTION
    ...the reference code...
    ### END SOLUTION

and :func:`make_template` replaces each marked block by ``raise NotImplementedError("<the TODO
text>")`` at the same indentation. The template files in the exercise folders are generated this
way (``python -m problems.exercises.build``), and a test keeps them identical to the generated text.

Notebooks
---------
Templates are written in the "percent" cell format (``# %%`` starts a code cell,
``# %% [markdown]`` a markdown cell whose lines are ``# ``-commented), which editors run cell by
cell and which converts one-to-one into a notebook (:func:`make_notebook`). The notebook's last
cell is ``if __name__ == "__main__": main()``, true in a Jupyter kernel and false when the
checker loads the concatenated code cells as a module, so checking never runs ``main()``.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import re
import sys
import time
import traceback
import types
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = [
    "Outcome", "Step", "StepResult", "CheckReport", "Context", "StudentOutputError", "run_steps",
    "student_source", "load_student", "make_template", "percent_cells", "make_notebook",
    "notebook_code", "execute_notebook", "call", "as_array", "rel_diff", "fmt", "random_mass_damper",
    "derive_seed", "seeds_for", "Question", "questions_step", "closest", "UNSEEN_HINT",
]

BEGIN = "### BEGIN SOLUTION"
END = "### END SOLUTION"
TODO = "# TODO(student):"


# ---------------------------------------------------------------------------------- results
@dataclass
class Outcome:
    """What one step found.

    Attributes
    ----------
    passed : bool
    measured : str
        The numbers the step measured, in words (``"‖Φ − Φ_ref‖/‖Φ_ref‖ = 3.1e-15"``).
    target : str
        What they were compared against (``"≤ 1e-8 (lifted S·G0 computed by the checker)"``).
    hint : str
        Replaces the step's default hint when given (only shown on failure). Names the concept
        that is wrong ("Φ has the wrong sign"), never code and never a hidden value.
    lecturer : str
        What only a lecturer sees (``--lecturer``): hidden values, targets of the machine, which
        answer was wrong. Never part of ``measured``/``target``/``hint``.
    """

    passed: bool
    measured: str
    target: str
    hint: str = ""
    lecturer: str = ""


@dataclass(frozen=True)
class Step:
    """One checked step of an exercise.

    ``run(student, ctx)`` returns an :class:`Outcome`; ``target`` describes the target for
    reports of a step that raised before it could measure anything; ``hint`` is shown on failure
    (the concept, no code). ``hints`` are the tiered hints of ``gpff exercise hint N STEP
    --level L`` (level 1 the idea, 2 the equation and shapes, 3 the closest to code). With
    ``second`` the step is also run on a second, unseen instance (:func:`run_steps`).
    """

    name: str
    run: Callable[[types.ModuleType, "Context"], Outcome]
    target: str
    hint: str
    hints: tuple = ()
    second: bool = True


@dataclass
class StepResult:
    """The result of one step, as reported and written to the grading JSON."""

    number: int
    name: str
    passed: bool
    measured: str
    target: str
    hint: str
    seconds: float
    lecturer: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class CheckReport:
    """All step results of one check."""

    exercise: int
    title: str
    file: str
    seed: int
    steps: list = field(default_factory=list)
    note: str = ""
    student_id: str = ""
    lecturer: bool = False

    @property
    def n_passed(self) -> int:
        return sum(1 for s in self.steps if s.passed)

    @property
    def passed(self) -> bool:
        return bool(self.steps) and all(s.passed for s in self.steps)

    def to_dict(self) -> dict:
        return {"exercise": self.exercise, "title": self.title, "file": self.file, "seed": self.seed,
                "student_id": self.student_id, "lecturer": self.lecturer,
                "passed": self.passed, "n_passed": self.n_passed, "n_steps": len(self.steps),
                "note": self.note, "steps": [s.to_dict() for s in self.steps]}

    @classmethod
    def from_dict(cls, d: dict) -> "CheckReport":
        rep = cls(d["exercise"], d["title"], d["file"], d["seed"], note=d.get("note", ""),
                  student_id=d.get("student_id", ""), lecturer=bool(d.get("lecturer", False)))
        rep.steps = [StepResult(**s) for s in d["steps"]]
        return rep

    def format(self) -> str:
        """Human-readable report: one block per step, failures with target and hint."""
        who = f"student id {self.student_id!r}, " if self.student_id else ""
        lines = [f"Exercise {self.exercise} — {self.title}: checking {self.file} ({who}seed {self.seed}"
                 + (", LECTURER MODE" if self.lecturer else "") + ")"]
        for s in self.steps:
            tag = "PASS" if s.passed else "FAIL"
            lines.append(f" {s.number}. [{tag}] {s.name}  ({s.seconds:.2f} s)")
            lines.append(f"      measured: {s.measured}")
            lines.append(f"      target:   {s.target}")
            if not s.passed and s.hint:
                lines.append(f"      hint:     {s.hint}")
            if self.lecturer and s.lecturer:
                lines.append(f"      lecturer: {s.lecturer}")
        if self.note:
            lines.append(f" note: {self.note}")
        lines.append(f"{self.n_passed} of {len(self.steps)} steps passed"
                     + ("" if self.passed else " — not yet complete"))
        return "\n".join(lines)


@dataclass
class Context:
    """Inputs shared by the steps of one check: a seed (and a generator drawn from it), the student
    file's path, free-form ``extra`` (e.g. a student id), and a cache for data several steps use."""

    seed: int
    path: str = ""
    extra: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    student_id: str = "anonymous"
    secret: str = ""
    unseen: bool = False
    lecturer: bool = False

    def other(self, seed: int) -> "Context":
        """The context of the second, unseen instance: another seed, its own cache."""
        return Context(seed=seed, path=self.path, extra=self.extra, student_id=self.student_id,
                       secret=self.secret, unseen=True, lecturer=self.lecturer)

    def rng(self, stream: int) -> np.random.Generator:
        """An independent generator per step (``stream``), so steps do not depend on their order."""
        return np.random.default_rng([self.seed, stream])


def blas_one_thread():
    """A context in which BLAS runs on one thread (threadpoolctl, if installed): a check multiplies
    small matrices, which threads only slow down on a loaded machine (6.8 s → 1.3 s measured for
    exercise 2's check on 2 busy cores)."""
    try:
        from threadpoolctl import threadpool_limits

        return threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl missing
        import contextlib

        return contextlib.nullcontext()


def derive_seed(*parts: Any) -> int:
    """A 31-bit seed from text parts (exercise number, student id, the lecturer's secret, …):
    the first 8 hex digits of their SHA-256, so every student gets their own instances and only
    someone who knows the secret can recompute the instances a lecturer grades with."""
    h = hashlib.sha256("\x00".join(str(p) for p in ("gpff-exercise",) + parts).encode()).hexdigest()
    return int(h[:8], 16) & 0x7FFFFFFF


def seeds_for(number: int, student_id: str, secret: str = "", seed: int | None = None) -> tuple[int, int]:
    """The seed of the instance a check shows (``seed`` if given, else from the student id and
    the secret) and the seed of the second, unseen instance (never printed)."""
    shown = derive_seed(number, student_id, secret) if seed is None else int(seed)
    return shown, derive_seed("unseen", number, student_id, secret, shown)


class StudentOutputError(Exception):
    """A student's function returned something of the wrong type or shape."""


def _student_frame(tb, path: str) -> str:
    """``line L in fn`` of the innermost frame in the student's file, or ''."""
    where = ""
    for fr in traceback.extract_tb(tb):
        if path and Path(fr.filename).name == Path(path).name:
            where = f"line {fr.lineno} in {fr.name}()"
    return where


def _run_one(step: Step, student: types.ModuleType, ctx: Context) -> Outcome:
    """One step on one instance; exceptions become failed outcomes."""
    try:
        oc = step.run(student, ctx)
        if not isinstance(oc, Outcome):  # a checker bug, not the student's
            raise TypeError(f"checker step returned {type(oc).__name__}, expected Outcome")
    except NotImplementedError as exc:
        msg = str(exc) or "a function still raises NotImplementedError"
        oc = Outcome(False, f"not implemented yet — {msg}", step.target)
    except StudentOutputError as exc:
        oc = Outcome(False, f"wrong output: {exc}", step.target)
    except SystemExit as exc:  # the student's code called sys.exit(): a failed step, not the end of the check
        oc = Outcome(False, f"called sys.exit({exc.code!r})", step.target,
                     hint="remove sys.exit()/exit() from your functions")
    except Exception as exc:  # the student's code raised: report it, go on with the next step
        where = _student_frame(exc.__traceback__, ctx.path)
        text = f"{type(exc).__name__}: {exc}".strip()
        if len(text) > 400:
            text = text[:400] + " …"
        oc = Outcome(False, f"raised {text}" + (f" ({where})" if where else ""), step.target)
    return oc


UNSEEN_HINT = ("your result fits the instance shown but not a second, unseen one (another seed, another "
               "machine): compute it from the function's inputs, do not paste numbers printed for one instance")


def run_steps(steps: Sequence[Step], student: types.ModuleType, ctx: Context,
              on_result: Callable[[StepResult], None] | None = None,
              unseen: Context | None = None) -> list[StepResult]:
    """Run every step; exceptions become failed results (the next step still runs).

    With ``unseen`` (the context of a second instance) every step with ``second`` that passes on
    ``ctx`` is run again on it; it passes only if both pass. What the unseen instance measured
    goes to the lecturer's field only.
    """
    out = []
    for i, step in enumerate(steps, start=1):
        t0 = time.perf_counter()
        oc = _run_one(step, student, ctx)
        lecturer = oc.lecturer
        if oc.passed and unseen is not None and step.second:
            oc2 = _run_one(step, student, unseen)
            lecturer = "; ".join(x for x in (lecturer, f"unseen instance (seed {unseen.seed}): "
                                             f"{'passed' if oc2.passed else 'FAILED'} — {oc2.measured}"
                                             + (f" [{oc2.lecturer}]" if oc2.lecturer else "")) if x)
            if not oc2.passed:
                oc = Outcome(False, oc.measured + " — but the same step FAILS on a second, unseen instance",
                             oc.target + "; and the same on an unseen instance", hint=UNSEEN_HINT)
        res = StepResult(i, step.name, bool(oc.passed), oc.measured, oc.target,
                         "" if oc.passed else (oc.hint or step.hint), time.perf_counter() - t0, lecturer)
        out.append(res)
        if on_result is not None:
            on_result(res)
    return out


# ---------------------------------------------------------------------------------- helpers for checkers
def call(student: types.ModuleType, name: str, *args: Any, **kwargs: Any) -> Any:
    """Call ``student.name(*args, **kwargs)``; a missing function is a clear failure."""
    fn = getattr(student, name, None)
    if fn is None or not callable(fn):
        raise StudentOutputError(f"the file defines no function '{name}' (keep the template's function names)")
    return fn(*args, **kwargs)


def as_array(x: Any, name: str, shape: tuple | None = None, squeeze: bool = True) -> np.ndarray:
    """A student's return value as a finite float array of the expected shape.

    ``shape`` entries of ``None`` match any length; a (N, 1) column is accepted for (N,).
    """
    if x is None:
        raise StudentOutputError(f"{name} is None (did the function return its result?)")
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise StudentOutputError(f"{name}: expected numbers, got {type(x).__name__} ({exc})") from None
    if squeeze and shape is not None and len(shape) == 1 and a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == t for s, t in zip(shape, a.shape))
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise StudentOutputError(f"{name}: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StudentOutputError(f"{name}: contains NaN or inf")
    return a


def rel_diff(a: Any, b: Any) -> float:
    """‖a − b‖ / ‖b‖ (‖a − b‖ when b = 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    nb = float(np.linalg.norm(b))
    d = float(np.linalg.norm(a - b))
    return d / nb if nb > 0 else d


def fmt(x: Any, digits: int = 4) -> str:
    """Short text of a number or a small array."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return f"{float(a):.{digits}g}"
    return "[" + ", ".join(f"{v:.{digits}g}" for v in a.reshape(-1)) + "]"


# ---------------------------------------------------------------------------------- checker inputs
def random_mass_damper(rng: np.random.Generator) -> tuple:
    """A mass–damper a checker draws from ``rng`` (exercises 2 and 3): true and nominal loops.

    Mass 1.5–3 kg and damping 5–15 N·s/m; the nominal model is off by a factor 0.8–1.25 in mass
    and 0.6–1.4 in damping; PID + low-pass at 100 Hz, Ts = 0.1 ms; a back-and-forth move of
    3–6 mm; basis velocity + acceleration.

    Returns
    -------
    ref, true, nominal, basis, psi, m, d
        The reference, the true and nominal :class:`~gpff_opt.plant.ClosedLoop`, the basis, its
        values on ``ref`` and the true mass (kg) and damping (N·s/m).
    """
    from gpff_opt.plant import ClosedLoop, mass_damper, pid_lowpass
    from gpff_opt.reference import acceleration, back_and_forth, velocity

    Ts = 1e-4
    m, d = float(rng.uniform(1.5, 3.0)), float(rng.uniform(5.0, 15.0))
    ref = back_and_forth(float(rng.uniform(3e-3, 6e-3)), v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=Ts,
                         dwell=0.01)
    C = pid_lowpass(100.0, 2.0, Ts)
    true = ClosedLoop(mass_damper(m, d, Ts), C)
    nominal = ClosedLoop(mass_damper(m * float(rng.uniform(0.8, 1.25)), d * float(rng.uniform(0.6, 1.4)), Ts), C)
    basis = velocity(0) + acceleration(0)
    return ref, true, nominal, basis, basis.evaluate(ref), m, d


# ---------------------------------------------------------------------------------- loading
_MAGIC = re.compile(r"^\s*[%!]")


def student_source(path: str | os.PathLike[str]) -> str:
    """Python source of a student's file: a ``.py`` as is, a ``.ipynb``'s code cells concatenated
    (IPython magics and shell lines, ``%…`` and ``!…``, commented out)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"FILE: no such file: {p}")
    if p.suffix == ".ipynb":
        try:
            nb = json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"FILE: {p} is not a readable notebook (JSON error: {exc})") from None
        return notebook_code(nb)
    if p.suffix == ".py":
        return p.read_text(encoding="utf-8")
    raise ValueError(f"FILE: expected a .py script or a .ipynb notebook, got '{p.name}'")


_counter = [0]


def load_student(path: str | os.PathLike[str]) -> types.ModuleType:
    """Execute a student's file as a fresh module (its own namespace, ``__name__`` is not
    ``"__main__"`` so ``main()`` does not run) and return it."""
    src = student_source(path)
    _counter[0] += 1
    name = f"gpff_student_{_counter[0]}"
    mod = types.ModuleType(name)
    mod.__file__ = str(Path(path).resolve())
    code = compile(src, str(path), "exec")
    sys.modules[name] = mod  # dataclasses and pickling look the module up by name
    exec(code, mod.__dict__)
    return mod


# ---------------------------------------------------------------------------------- templates
def make_template(solution: str) -> str:
    """The student template of a reference solution: every ``### BEGIN SOLUTION`` … ``### END
    SOLUTION`` block becomes ``raise NotImplementedError("<TODO text>")``.

    Raises
    ------
    ValueError
        Unbalanced markers, or a block without a ``# TODO(student):`` comment right above it.
    """
    lines = solution.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped == END:
            raise ValueError(f"line {i + 1}: '{END}' without '{BEGIN}'")
        if stripped != BEGIN:
            out.append(line)
            i += 1
            continue
        indent = line[: len(line) - len(line.lstrip())]
        # the TODO comment block right above (already copied to out)
        j = len(out) - 1
        todo: list[str] = []
        while j >= 0 and out[j].strip().startswith("#"):
            todo.insert(0, out[j].strip())
            if out[j].strip().startswith(TODO):
                break
            j -= 1
        if not todo or not todo[0].startswith(TODO):
            raise ValueError(f"line {i + 1}: a solution block needs a '{TODO} …' comment right above it")
        text = " ".join(t.lstrip("#").strip() for t in todo)
        text = text[len(TODO.lstrip("#").strip()):].strip()
        k = i + 1
        while k < len(lines) and lines[k].strip() != END:
            if lines[k].strip() == BEGIN:
                raise ValueError(f"line {k + 1}: nested '{BEGIN}'")
            k += 1
        if k == len(lines):
            raise ValueError(f"line {i + 1}: '{BEGIN}' without '{END}'")
        out.append(f"{indent}raise NotImplementedError({text!r})")
        i = k + 1
    return "\n".join(out) + ("\n" if solution.endswith("\n") else "")


# ---------------------------------------------------------------------------------- notebooks
def _strip_docstring(source: str) -> str:
    """Source without its module docstring (the notebook shows the exercise text instead)."""
    tree = ast.parse(source)
    first = tree.body[0] if tree.body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        end = first.end_lineno
        return "\n".join(source.splitlines()[end:])
    return source


def percent_cells(source: str) -> list[tuple[str, str]]:
    """Split percent-format source into ``(kind, text)`` cells, kind ``"code"`` or ``"markdown"``.

    Text before the first ``# %%`` (after the module docstring) is a code cell of its own if it
    holds anything but blank lines.
    """
    cells: list[tuple[str, list[str]]] = []
    kind = "code"
    buf: list[str] = []
    for line in _strip_docstring(source).splitlines():
        s = line.strip()
        if s.startswith("# %%"):
            cells.append((kind, buf))
            kind = "markdown" if "[markdown]" in s else "code"
            buf = []
            continue
        if kind == "markdown":
            if s == "#":
                line = ""
            elif line.startswith("# "):
                line = line[2:]
        buf.append(line)
    cells.append((kind, buf))
    out = []
    for kind, buf in cells:
        text = "\n".join(buf).strip("\n")
        if text.strip():
            out.append((kind, text))
    return out


def _cell_id(kind: str, text: str, i: int) -> str:
    return hashlib.sha1(f"{i}:{kind}:{text}".encode()).hexdigest()[:12]


def _lines(text: str) -> list[str]:
    ls = text.split("\n")
    return [l + "\n" for l in ls[:-1]] + [ls[-1]]


def make_notebook(source: str, text_md: str | None = None) -> dict:
    """An nbformat-4.5 notebook (a JSON-ready dict) from percent-format source.

    The first cell is ``text_md`` (the exercise text) as markdown, then one cell per ``# %%``
    cell of the source.
    """
    cells = ([("markdown", text_md.strip())] if text_md else []) + percent_cells(source)
    nb_cells = []
    for i, (kind, text) in enumerate(cells):
        c: dict[str, Any] = {"cell_type": kind, "id": _cell_id(kind, text, i), "metadata": {}, "source": _lines(text)}
        if kind == "code":
            c["execution_count"] = None
            c["outputs"] = []
        nb_cells.append(c)
    return {
        "cells": nb_cells,
        "metadata": {
            "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
            "language_info": {"name": "python", "pygments_lexer": "ipython3"},
        },
        "nbformat": 4,
        "nbformat_minor": 5,
    }


def notebook_code(nb: dict) -> str:
    """The code cells of a notebook joined into one script (magics commented out)."""
    if not isinstance(nb, dict) or "cells" not in nb:
        raise ValueError("notebook: expected an nbformat-4 JSON object with 'cells'")
    chunks = []
    for c in nb["cells"]:
        if c.get("cell_type") != "code":
            continue
        src = c.get("source", "")
        src = "".join(src) if isinstance(src, list) else str(src)
        src = "\n".join(("# " + l) if _MAGIC.match(l) else l for l in src.splitlines())
        chunks.append(src)
    return "\n\n".join(chunks) + "\n"


def execute_notebook(nb: dict, name: str = "__main__") -> dict:
    """Run a notebook's code cells top to bottom in one namespace, as a kernel would (no Jupyter
    needed). Returns the namespace; an exception names the failing cell."""
    ns: dict = {"__name__": name}
    n = 0
    for c in nb["cells"]:
        if c.get("cell_type") != "code":
            continue
        n += 1
        src = c.get("source", "")
        src = "".join(src) if isinstance(src, list) else str(src)
        src = "\n".join(("# " + l) if _MAGIC.match(l) else l for l in src.splitlines())
        try:
            exec(compile(src, f"<notebook cell {n}>", "exec"), ns)
        except Exception as exc:
            raise RuntimeError(f"notebook cell {n} failed: {type(exc).__name__}: {exc}") from exc
    return ns


# ---------------------------------------------------------------------------------- typical mistakes
def closest(got: Any, variants: dict, tol: float = 1e-6) -> str | None:
    """The name of the typical mistake ``got`` reproduces (relative difference ≤ ``tol`` to one of
    ``variants``, name → what that mistake returns), or None. Checkers use it to name the wrong
    concept in their hint ("Φ has the wrong sign") instead of showing code."""
    best, best_d = None, tol
    for name, v in variants.items():
        try:
            d = rel_diff(np.asarray(got, float).reshape(np.shape(v)), v)
        except (ValueError, TypeError):
            continue
        if d <= best_d:
            best, best_d = name, d
    return best


# ---------------------------------------------------------------------------------- graded questions
@dataclass(frozen=True)
class Question:
    """One interpretation question, answered in the student's ``predictions()`` as a number or
    a choice and scored by the checker.

    Attributes
    ----------
    key : str
        The key of the answer in the dict ``predictions()`` returns.
    text : str
        The question (also in the exercise text).
    answer : callable
        ``answer(ctx)`` → the right answer for this student (a float, or a choice letter).
    choices : dict, optional
        Letter → text for a multiple-choice question; empty for a number.
    rtol : float
        Relative tolerance of a numeric answer.
    rubric : str
        Why the answer is what it is, and what to accept in discussion (lecturers only).
    """

    key: str
    text: str
    answer: Callable[["Context"], Any]
    choices: dict = field(default_factory=dict)
    rtol: float = 0.1
    rubric: str = ""

    def grade(self, given: Any, ctx: "Context") -> tuple[bool | None, Any]:
        """(right?, the right answer); right is None when ``given`` is not an answer at all."""
        want = self.answer(ctx)
        if self.choices:
            g = str(given).strip().lower() if isinstance(given, str) else None
            if g not in {c.lower() for c in self.choices}:
                return None, want
            return g == str(want).lower(), want
        try:
            x = float(given)
        except (TypeError, ValueError):
            return None, want
        if not np.isfinite(x):
            return None, want
        return bool(abs(x - float(want)) <= self.rtol * abs(float(want))), want

    def describe(self) -> str:
        if self.choices:
            opts = "; ".join(f"({k}) {v}" for k, v in self.choices.items())
            return f"{self.key!r}: {self.text} — answer one of {', '.join(repr(k) for k in self.choices)}: {opts}"
        return f"{self.key!r}: {self.text} — a number (scored within {100 * self.rtol:g} %)"


def questions_step(questions: Sequence[Question], name: str = "interpretation questions") -> Step:
    """A step that scores the answers ``student.predictions()`` returns (a dict key → answer).

    The student sees how many answers are right and which are missing or malformed, never which
    answer is wrong nor the right one; the lecturer's field has both."""

    def run(student: types.ModuleType, ctx: Context) -> Outcome:
        got = call(student, "predictions")
        if not isinstance(got, dict):
            raise StudentOutputError(f"predictions() must return a dict of answers, got {type(got).__name__}")
        right, bad, notes = 0, [], []
        for q in questions:
            ok, want = q.grade(got.get(q.key), ctx)
            if ok is None:
                bad.append(q.key)
            right += bool(ok)
            notes.append(f"{q.key}: given {got.get(q.key)!r}, answer {want if q.choices else fmt(want)} "
                         f"→ {'right' if ok else 'wrong'}")
        n = len(questions)
        measured = f"{right} of {n} answers right"
        if bad:
            measured += " (missing or not an answer: " + ", ".join(bad) + ")"
        return Outcome(right == n, measured, f"all {n} answers right (numbers within their tolerance)",
                       hint="" if right == n else
                       ("answer every key: " + ", ".join(bad) if bad else
                        "reconsider your predictions: run the experiment main() makes and compare with what you "
                        "expected; the checker does not say which answer is wrong"),
                       lecturer="; ".join(notes))

    return Step(name, run, "all answers right", "answer every question in predictions()",
                hints=("each question is answered by one experiment of main(): predict first, then run it",),
                second=False)


# ---------------------------------------------------------------------------------- delegation
class watch_calls:
    """Record calls of Python functions defined in the given folders or files while the block runs
    (``sys.setprofile``; the previous profiler keeps running). A checker wraps a student's call in
    it to see whether the student delegated to the library's own solvers or to the checker's
    oracle, whatever those functions are called::

        with watch_calls(gpff_opt.tuning.__path__[0]) as seen:
            x = student.my_qp_solver(qp)
        if seen: ...   # e.g. ['osqp_direct.solve', ...]
    """

    def __init__(self, *paths: Any, limit: int = 20) -> None:
        import os

        self._roots = tuple(str(Path(p).resolve()) + ("" if str(p).endswith(".py") else os.sep) for p in paths)
        self._limit = limit
        self.seen: list[str] = []

    def _profile(self, frame, event, arg):
        if event == "call" and len(self.seen) < self._limit:
            fn = frame.f_code.co_filename
            if fn.startswith(self._roots):
                name = f"{Path(fn).stem}.{frame.f_code.co_name}"
                if name not in self.seen:
                    self.seen.append(name)
        if self._prev is not None:
            self._prev(frame, event, arg)

    def __enter__(self) -> list[str]:
        self._prev = sys.getprofile()
        sys.setprofile(self._profile)
        return self.seen

    def __exit__(self, *exc) -> None:
        sys.setprofile(self._prev)
