"""``gpff exercise``: the teaching exercises from the command line.

::

    gpff exercise list                         the course, one line per exercise
    gpff exercise show N                       print the text of exercise N
    gpff exercise start N DIR [--force]        DIR/exerciseN.py, DIR/exerciseN.ipynb, DIR/exerciseN.md
                 [--student-id ID] [--secret S]   (exercise 6: also your measured data)
    gpff exercise check N FILE [--seed S] [--timeout T] [--json OUT] [--student-id ID] [--secret S]
                 [--lecturer]                  run FILE (.py or .ipynb) against the checker: pass/fail
                                               per step, measured vs target, a hint on failure; every
                                               step also on a second, unseen instance; --lecturer
                                               (needs the secret) adds the hidden values
    gpff exercise hint N STEP [--level 1|2|3]  tiered hints for one step (3 is the closest to code)
    gpff exercise rubric N [--reveal] [--student-id ID] [--secret S]
                                               the graded questions; --reveal: answer sheet and rubric
    gpff exercise solution N --reveal [--out DIR]
                                               the reference solution (only with --reveal)

The inputs of a check are drawn from a seed derived from the student id (the file's ``STUDENT_ID``
or ``--student-id``) and the lecturer's secret: a student practising without the secret gets other
instances than the ones the lecturer grades with.

``check`` exits with 0 when every step passed and 1 otherwise (2 for usage errors), so a lecturer can
grade a folder of submissions with a shell loop; ``--json`` writes the per-step results for a
grading script. The check runs in a separate Python process with a time limit (``--timeout``).

The lead wires this into :mod:`gpff_opt.cli` with ``add_parser(subparsers)`` and ``run(args)``;
``python -m gpff_opt.exercise_cli …`` runs it on its own.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_parser", "run", "main"]

_EPILOG = """examples:
  gpff exercise list
  gpff exercise start 1 my_course/
  gpff exercise check 1 my_course/exercise1.py
  gpff exercise check 1 my_course/exercise1.ipynb --json grade.json
  for f in submissions/*/exercise2.py; do gpff exercise check 2 "$f" --seed 7 --json "${f%.py}.json"; done
  gpff exercise start 6 my_course/ --student-id s1234567       (your own hidden machine)
  gpff exercise hint 2 1 --level 2
  gpff exercise check 2 sub/exercise2.py --secret "$S" --lecturer   (lecturers: hidden values shown)
  gpff exercise rubric 2 --reveal --student-id s1234567
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``exercise`` command to a ``subparsers`` object of :mod:`argparse`."""
    p = subparsers.add_parser(
        "exercise", help="teaching exercises: list, show, start, check, solution",
        description="Teaching exercises: a graded path from hand-tuned feedforward to position-dependent "
                    "GP feedforward. Start an exercise, complete the TODOs, check it.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="exercise_command", metavar="SUBCOMMAND")
    sub.add_parser("list", help="list the exercises")
    show = sub.add_parser("show", help="print the text of an exercise")
    show.add_argument("number", metavar="N", help="exercise number")
    start = sub.add_parser("start", help="copy the template (script, notebook, text) into DIR")
    start.add_argument("number", metavar="N", help="exercise number")
    start.add_argument("directory", metavar="DIR", type=Path, help="folder to write into (created if needed)")
    start.add_argument("--force", action="store_true", help="overwrite existing files")
    _id_options(start)
    check = sub.add_parser("check", help="check a completed exercise (a .py script or a .ipynb notebook)")
    check.add_argument("number", metavar="N", help="exercise number")
    check.add_argument("file", metavar="FILE", type=Path, help="your exerciseN.py or exerciseN.ipynb")
    check.add_argument("--seed", type=int, default=None,
                       help="seed of the checker's inputs (default: the exercise's own); lecturers vary it")
    check.add_argument("--timeout", type=float, default=180.0, help="time limit of the check in seconds (default 180)")
    check.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the results as JSON")
    check.add_argument("--in-process", action="store_true",
                       help="run the check in this process (no time limit; for debugging)")
    check.add_argument("--lecturer", action="store_true",
                       help="lecturer mode: also show the hidden values and which answers are right (needs --secret)")
    _id_options(check)
    hint = sub.add_parser("hint", help="tiered hints for one step of an exercise")
    hint.add_argument("number", metavar="N", help="exercise number")
    hint.add_argument("step", metavar="STEP", help="step number (as in the check's report)")
    hint.add_argument("--level", type=int, default=1, choices=(1, 2, 3),
                      help="1: the idea, 2: the equation and shapes, 3: the closest to code (default 1)")
    rub = sub.add_parser("rubric", help="the graded questions; --reveal: answer sheet and rubric for lecturers")
    rub.add_argument("number", metavar="N", help="exercise number")
    rub.add_argument("--reveal", action="store_true", help="show the answers and the rubric (lecturers)")
    _id_options(rub)
    sol = sub.add_parser("solution", help="the reference solution (needs --reveal)")
    sol.add_argument("number", metavar="N", help="exercise number")
    sol.add_argument("--reveal", action="store_true", help="really show the solution")
    sol.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="write exerciseN_solution.py and .ipynb into DIR instead of printing")
    p.set_defaults(_exercise_parser=p)
    return p


def _id_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--student-id", default=None, metavar="ID",
                   help="exercise 6: your student id (your hidden machine is drawn from it)")
    p.add_argument("--secret", default=None, metavar="S",
                   help="exercise 6: the lecturer's secret (default $GPFF_EXERCISE_SECRET); same for start and check")


def _extra(args) -> dict:
    out = {}
    if getattr(args, "student_id", None):
        out["student_id"] = args.student_id
    if getattr(args, "secret", None):
        out["secret"] = args.secret
    return out


def _err(msg: str) -> int:
    print(f"gpff exercise: error: {msg}", file=sys.stderr)
    return 2


def _list() -> int:
    from .problems import exercises as ex

    for e in ex.EXERCISES:
        print(f"{e.number}  {e.title:52s} {e.paper}")
        print(f"   {e.summary}")
    print("\nstart one with `gpff exercise start N DIR`, check it with `gpff exercise check N FILE`")
    return 0


def _check(args) -> int:
    from .problems import exercises as ex

    e = ex.get(args.number)
    if not args.file.is_file():
        return _err(f"FILE: no such file: {args.file}")
    if args.file.suffix not in (".py", ".ipynb"):
        return _err(f"FILE: expected a .py script or a .ipynb notebook, got '{args.file.name}'")
    if args.in_process:
        rep = ex.check(e.number, args.file, seed=args.seed, extra=_extra(args), lecturer=args.lecturer)
    else:
        rep = ex.check_in_subprocess(e.number, args.file, seed=args.seed, timeout=args.timeout, extra=_extra(args),
                                     lecturer=args.lecturer)
    print(rep.format())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rep.to_dict(), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return 0 if rep.passed else 1


def _solution(args) -> int:
    from .problems import exercises as ex

    e = ex.get(args.number)
    if not args.reveal:
        print(f"gpff exercise solution: the reference solution of exercise {e.number} is shown only with --reveal.\n"
              f"Try first: `gpff exercise check {e.number} FILE` tells you which step fails, what it measured and a "
              f"hint.", file=sys.stderr)
        return 2
    src = ex.solution_source(e.number)
    if args.out is None:
        sys.stdout.write(src)
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    py = args.out / f"exercise{e.number}_solution.py"
    nb = args.out / f"exercise{e.number}_solution.ipynb"
    py.write_text(src, encoding="utf-8")
    nb.write_text(json.dumps(ex.notebook(e.number, "solution"), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {py} and {nb}")
    return 0


def run(args) -> int:
    """Run the ``exercise`` command parsed by :func:`add_parser`; returns the exit code."""
    from .problems import exercises as ex

    cmd = getattr(args, "exercise_command", None)
    try:
        if cmd == "list":
            return _list()
        if cmd == "show":
            print(ex.text(ex.get(args.number).number))
            return 0
        if cmd == "start":
            e = ex.get(args.number)
            files = ex.start(e.number, args.directory, force=args.force, extra=_extra(args))
            print(f"Exercise {e.number} — {e.title}: wrote")
            for f in files:
                print(f"  {f}")
            print(f"Complete the TODOs, then: gpff exercise check {e.number} {files[0]}")
            return 0
        if cmd == "check":
            return _check(args)
        if cmd == "solution":
            return _solution(args)
        if cmd == "hint":
            e = ex.get(args.number)
            name = ex.checker(e.number).STEPS[int(args.step) - 1].name if str(args.step).isdigit() and \
                1 <= int(args.step) <= len(ex.checker(e.number).STEPS) else ""
            hs = ex.hints(e.number, args.step, args.level)
            print(f"Exercise {e.number}, step {args.step} — {name}")
            for i, h in enumerate(hs, start=1):
                print(f"  level {i}: {h}")
            if len(hs) == args.level and args.level < 3:
                print(f"  (more: --level {args.level + 1})")
            return 0
        if cmd == "rubric":
            e = ex.get(args.number)
            print(ex.rubric(e.number, reveal=args.reveal, student_id=args.student_id or "anonymous",
                            secret=ex.secret_of(_extra(args))))
            return 0
    except (ValueError, FileExistsError, FileNotFoundError) as exc:
        return _err(str(exc))
    parser = getattr(args, "_exercise_parser", None)
    if parser is not None:
        parser.print_help()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m gpff_opt.exercise_cli …``: the ``exercise`` command on its own."""
    p = argparse.ArgumentParser(prog="gpff")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    add_parser(sub)
    args = p.parse_args(["exercise"] + list(sys.argv[1:] if argv is None else argv))
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
