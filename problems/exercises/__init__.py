"""Teaching exercises: a graded path from hand-tuned feedforward to position-dependent GP
feedforward (and, when the diagnosis package is available, gap diagnosis).

Each exercise is a sub-package ``problems.exercises.exN_<slug>`` holding

* ``text.md`` — what to do, why it matters, which equations of the paper it exercises;
* ``solution.py`` — the reference solution, gaps marked ``### BEGIN/END SOLUTION``;
* ``template.py`` — the student template generated from it (``raise NotImplementedError`` in
  every gap, see :func:`problems.exercises.framework.make_template`);
* ``checker.py`` — ``STEPS``, a list of :class:`~problems.exercises.framework.Step` (each with
  tiered hints), and ``QUESTIONS``, the graded interpretation questions.

Every check draws its inputs from a seed derived from the student id (the file's ``STUDENT_ID``
or ``--student-id``) and the lecturer's secret, and runs every step a second time on an unseen
instance; hidden values appear only in lecturer mode (:func:`check` with ``lecturer=True``, which
needs the secret).

``gpff exercise list | show N | start N DIR | check N FILE | hint N STEP | rubric N | solution N
--reveal`` is the command line (:mod:`gpff_opt.exercise_cli`); the functions here are its library
form.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tempfile
import traceback
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from .framework import CheckReport, Context, StepResult, blas_one_thread, load_student, make_notebook, run_steps, \
    seeds_for

__all__ = ["Exercise", "EXERCISES", "get", "text", "template_source", "solution_source", "solution_path",
           "template_path", "checker", "notebook", "check", "check_in_subprocess", "start", "hints", "rubric",
           "secret_of", "STUDENT_ID_LINE"]

#: the line of every template that names the student (``gpff exercise start --student-id`` rewrites it)
STUDENT_ID_LINE = 'STUDENT_ID = "anonymous"'


def secret_of(extra: dict | None) -> str:
    """The lecturer's secret: ``extra["secret"]`` or ``$GPFF_EXERCISE_SECRET`` (empty if neither)."""
    return str((extra or {}).get("secret") or os.environ.get("GPFF_EXERCISE_SECRET", ""))


@dataclass(frozen=True)
class Exercise:
    """One exercise of the course."""

    number: int
    slug: str
    title: str
    package: str
    paper: str
    summary: str


EXERCISES: tuple[Exercise, ...] = (
    Exercise(1, "feedforward-by-hand", "Feedforward by hand", "gpff_opt.problems.exercises.ex1_feedforward",
             "Section II-A, eq. (10)",
             "acceleration and velocity feedforward for a mass–damper; the error shrinks as m̂, d̂ approach the truth"),
    Exercise(2, "ilcbf-one-axis", "ILCBF on one axis", "gpff_opt.problems.exercises.ex2_ilcbf",
             "Section III-C, eqs. (9)–(12)",
             "the weights W_e, W_f, W_Δf; convergence; robustness to a wrong nominal model"),
    Exercise(3, "constraints-and-solvers", "Constraints and solvers", "gpff_opt.problems.exercises.ex3_constraints",
             "Section III-C, eq. (9) as a QP",
             "an active actuator-force limit, the QP against the closed form (12), swapping solvers and timing them"),
    Exercise(4, "gps-over-position", "GPs over position", "gpff_opt.problems.exercises.ex4_gp",
             "Section III-A/B, eqs. (5)–(8), Example 1",
             "kernels, hyperparameters, the marginal-likelihood landscape, Example 1 (Fig. 4)"),
    Exercise(5, "wire-bonder", "Position-dependent feedforward on the wire bonder", "gpff_opt.problems.exercises.ex5_wire_bonder",
             "Section IV, eqs. (13)–(14), Figs. 6–9",
             "centre vs GP vs local ILCBF; where to put training positions given the magnet pitch"),
    Exercise(6, "sim-to-real-diagnosis", "Sim-to-real diagnosis", "gpff_opt.problems.exercises.ex6_diagnosis",
             "eq. (10) with an unmodelled force; Section IV-C",
             "measured data with a hidden effect drawn from your student id: where the gap lies, your own "
             "regressor test of which effect, and whether it holds on withheld start positions"),
)


def get(number: Any) -> Exercise:
    """The exercise with this number (1-based)."""
    try:
        n = int(number)
    except (TypeError, ValueError):
        n = None
    for e in EXERCISES:
        if e.number == n:
            return e
    have = ", ".join(str(e.number) for e in EXERCISES)
    raise ValueError(f"N: no exercise {number!r}; the course has exercises {have} (see `gpff exercise list`)")


def _file(number: Any, name: str) -> Path:
    ex = get(number)
    return Path(str(resources.files(ex.package).joinpath(name)))


def text(number: Any) -> str:
    """The exercise text (markdown)."""
    return _file(number, "text.md").read_text(encoding="utf-8")


def template_path(number: Any) -> Path:
    return _file(number, "template.py")


def solution_path(number: Any) -> Path:
    return _file(number, "solution.py")


def template_source(number: Any) -> str:
    return template_path(number).read_text(encoding="utf-8")


def solution_source(number: Any) -> str:
    return solution_path(number).read_text(encoding="utf-8")


def checker(number: Any) -> ModuleType:
    """The checker module of an exercise (``STEPS``, ``QUESTIONS``)."""
    return importlib.import_module(get(number).package + ".checker")


def notebook(number: Any, which: str = "template") -> dict:
    """The exercise as an nbformat-4 notebook: ``which`` is ``"template"`` or ``"solution"``."""
    if which not in ("template", "solution"):
        raise ValueError(f"which: expected 'template' or 'solution', got {which!r}")
    src = template_source(number) if which == "template" else solution_source(number)
    return make_notebook(src, text(number))


def start(number: Any, directory: str | os.PathLike, force: bool = False, extra: dict | None = None) -> list[Path]:
    """Write ``exerciseN.py``, ``exerciseN.ipynb`` (the template) and ``exerciseN.md`` (the text)
    into ``directory``; existing files are kept unless ``force``.

    An exercise whose checker has ``prepare(directory, source, extra)`` (exercise 6: the student's
    measured data) also gets its data files, and its template adapted (the student id)."""
    ex = get(number)
    d = Path(directory)
    src = template_source(ex.number)
    names = [d / f"exercise{ex.number}.py", d / f"exercise{ex.number}.ipynb", d / f"exercise{ex.number}.md"]
    existing = [p for p in names if p.exists()]
    if existing and not force:
        raise FileExistsError(
            "DIR: would overwrite " + ", ".join(str(p) for p in existing) + " (pass --force to overwrite your work)")
    d.mkdir(parents=True, exist_ok=True)
    sid = (extra or {}).get("student_id")
    if sid:
        if STUDENT_ID_LINE not in src:  # pragma: no cover - a template without the line is a build error
            raise RuntimeError(f"template of exercise {ex.number} has no line {STUDENT_ID_LINE!r}")
        src = src.replace(STUDENT_ID_LINE, f"STUDENT_ID = {str(sid)!r}", 1)
    prepare = getattr(checker(ex.number), "prepare", None)
    data_files: list[Path] = []
    if prepare is not None:
        src, data_files = prepare(d, src, dict(extra or {}))
    contents = [src, json.dumps(make_notebook(src, text(ex.number)), indent=1, ensure_ascii=False) + "\n",
                text(ex.number)]
    for p, content in zip(names, contents):
        p.write_text(content, encoding="utf-8")
    return names + [Path(p) for p in data_files]


def check(number: Any, path: str | os.PathLike, seed: int | None = None, extra: dict | None = None,
          on_result: Callable[[StepResult], None] | None = None, lecturer: bool = False,
          report: CheckReport | None = None) -> CheckReport:
    """Check a student's file in this process (the CLI runs this in a subprocess with a timeout).

    Parameters
    ----------
    number : int
    path : str or Path
        The student's ``.py`` or ``.ipynb``.
    seed : int, optional
        Seed of the instance shown; default derived from the student id and the secret.
    extra : dict, optional
        ``student_id`` (default: the file's ``STUDENT_ID``), ``secret`` (default
        ``$GPFF_EXERCISE_SECRET``), exercise-specific inputs.
    on_result : callable, optional
        Called with each :class:`StepResult` as soon as it is known.
    lecturer : bool
        Lecturer mode: the report also shows hidden values (the targets of the hidden machine, the
        unseen instance's numbers, which answer is right). Needs the secret, and reveals only the
        instances drawn with that secret.
    report : CheckReport, optional
        Filled in place (the runner writes it after every step).
    """
    ex = get(number)
    chk = checker(ex.number)
    extra = dict(extra or {})
    secret = secret_of(extra)
    if lecturer and not secret:
        raise ValueError("--lecturer: lecturer mode needs the lecturer's secret (--secret S or $GPFF_EXERCISE_SECRET)")
    rep = report if report is not None else CheckReport(ex.number, ex.title, str(path), -1)
    rep.lecturer = bool(lecturer)

    def emit(res: StepResult) -> None:
        if not lecturer:
            res.lecturer = ""
        rep.steps.append(res)
        if on_result is not None:
            on_result(res)

    try:
        student = load_student(path)
    except (Exception, SystemExit) as exc:  # the file does not even run: one failed step that says why
        tb = traceback.extract_tb(exc.__traceback__)
        line = next((f"line {f.lineno}" for f in reversed(tb) if Path(f.filename).name == Path(path).name), "")
        rep.student_id = str(extra.get("student_id") or "anonymous")
        rep.seed = seeds_for(ex.number, rep.student_id, secret, seed)[0]
        emit(StepResult(1, "load the file", False, f"{type(exc).__name__}: {exc}" + (f" ({line})" if line else ""),
                        "the file runs top to bottom without errors (functions defined, main() not called)",
                        "fix the error shown; run `python FILE` to see the full traceback", 0.0))
        return rep
    sid = str(extra.get("student_id") or getattr(student, "STUDENT_ID", None) or "anonymous")
    shown, unseen = seeds_for(ex.number, sid, secret, seed)
    rep.student_id, rep.seed = sid, shown
    ctx = Context(seed=shown, path=str(path), extra=extra, student_id=sid, secret=secret, lecturer=bool(lecturer))
    with blas_one_thread():
        run_steps(chk.STEPS, student, ctx, emit, unseen=ctx.other(unseen))
    return rep


def hints(number: Any, step: Any, level: int = 1) -> list[str]:
    """The hints of step ``step`` (1-based) of exercise ``number`` up to ``level`` (1–3)."""
    steps = checker(get(number).number).STEPS
    try:
        k = int(step)
    except (TypeError, ValueError):
        k = 0
    if not 1 <= k <= len(steps):
        raise ValueError(f"STEP: exercise {number} has steps 1–{len(steps)}, got {step!r}")
    if int(level) not in (1, 2, 3):
        raise ValueError(f"--level: expected 1, 2 or 3, got {level!r}")
    hs = list(steps[k - 1].hints) or [steps[k - 1].hint]
    return hs[: int(level)]


def rubric(number: Any, reveal: bool = False, student_id: str = "anonymous", secret: str = "") -> str:
    """The graded questions of an exercise with their scoring; with ``reveal`` (lecturers) also
    the answer sheet for this student (numeric answers depend on the student's machine) and the
    rubric of every question."""
    ex = get(number)
    qs = getattr(checker(ex.number), "QUESTIONS", ())
    lines = [f"Exercise {ex.number} — {ex.title}: graded questions (answered in predictions())"]
    ctx = Context(seed=seeds_for(ex.number, student_id, secret)[0], student_id=student_id, secret=secret)
    for i, q in enumerate(qs, start=1):
        lines.append(f" Q{i}. {q.describe()}")
        if reveal:
            want = q.answer(ctx)
            shown = f"({want}) {q.choices[want]}" if q.choices else f"{float(want):.4g}"
            lines.append(f"     answer (student id {student_id!r}): {shown}")
            if q.rubric:
                lines.append(f"     rubric: {q.rubric}")
    if not reveal:
        lines.append("(the answer sheet and rubric are shown to lecturers with --reveal)")
    return "\n".join(lines)


def check_in_subprocess(number: Any, path: str | os.PathLike, seed: int | None = None, timeout: float = 180.0,
                        extra: dict | None = None, lecturer: bool = False) -> CheckReport:
    """:func:`check` in a child Python process with a wall-clock ``timeout`` (s).

    Steps finished before a timeout are kept; the timeout is reported as a failed step.
    """
    ex = get(number)
    path = Path(path)
    if lecturer and not secret_of(extra):
        raise ValueError("--lecturer: lecturer mode needs the lecturer's secret (--secret S or $GPFF_EXERCISE_SECRET)")
    with tempfile.TemporaryDirectory(prefix="gpff_check_") as tmp:
        out = Path(tmp) / "result.json"
        cmd = [sys.executable, "-m", "gpff_opt.problems.exercises.runner", str(ex.number), str(path.resolve()),
               "--out", str(out)]
        if seed is not None:
            cmd += ["--seed", str(int(seed))]
        if lecturer:
            cmd += ["--lecturer"]
        env = dict(os.environ)
        if extra:  # through the environment, not argv: a lecturer's secret stays out of the process list
            env["GPFF_EXERCISE_EXTRA"] = json.dumps(extra)
        env.setdefault("MPLBACKEND", "Agg")
        env["GPFF_EXERCISE_FIGURES"] = str(Path(tmp) / "figures")
        # the child must find this very package (an editable or an installed one alike)
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        failure = None
        try:
            proc = subprocess.run(cmd, cwd=str(path.resolve().parent), env=env, capture_output=True, text=True,
                                  timeout=timeout)
            if proc.returncode not in (0, 1):
                last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
                failure = ("the check ran to the end", f"the checking process stopped with exit code "
                           f"{proc.returncode}: {last}", "every step run",
                           "something in your file ends the Python process (sys.exit, os._exit, a crash)")
        except subprocess.TimeoutExpired:
            failure = ("finish within the time limit", f"time limit of {timeout:.0f} s reached",
                       f"all steps done within {timeout:.0f} s",
                       "look for slow loops or experiments at the top level of your file; keep them inside main()")
        if out.exists():
            rep = CheckReport.from_dict(json.loads(out.read_text(encoding="utf-8")))
        else:
            rep = CheckReport(ex.number, ex.title, str(path), int(seed if seed is not None else -1))
            if failure is None:
                failure = ("the check ran to the end", "the checking process ended before any step was reported",
                           "every step run", "run `python FILE` to see whether it ends the process early")
        n_expected = len(checker(ex.number).STEPS)
        loaded = not (rep.steps and rep.steps[0].name == "load the file")
        if failure is None and loaded and len(rep.steps) < n_expected:
            failure = ("the check ran to the end", f"the checking process ended after {len(rep.steps)} of "
                       f"{n_expected} steps", "every step run",
                       "something in your file ends the Python process (os._exit, a crash)")
        if failure is not None:
            name, measured, target, hint = failure
            rep.steps.append(StepResult(len(rep.steps) + 1, name, False, measured, target, hint, 0.0))
    rep.file = str(path)
    return rep
