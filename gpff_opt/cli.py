"""The ``gpff`` command: ``gpff list``, ``gpff run [NAME]``, ``gpff sweep NAME``, ``gpff diagnose``, ``gpff exercise``.

``gpff run`` without a name runs the catalogue's default problem and prints where its report is.

Errors: every error of the user's making (a bad option value, a missing or corrupted file, an
output folder that cannot be created) is one line ``gpff: error: <option or file>: <what>`` on
stderr with exit status 2; options are checked before any work starts.  ``--debug`` (anywhere
on the command line) shows the traceback instead.  An unexpected internal error is also one
line (exit status 1) unless ``--debug``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import time
from pathlib import Path

from .errors import GpffError

__all__ = ["main", "build_parser"]

#: The built-in tuning solvers and GP fitters by name, for ``--help`` without importing the
#: registries (they import cvxpy, OSQP and CasADi: seconds). tests/test_cli.py keeps these lists
#: equal to ``gpff_opt.tuning.registered_solvers()`` and ``gpff_opt.gp.available_fitters()``.
SOLVER_NAMES = ("cvxpy-osqp", "osqp", "cvxpy-clarabel", "closed-form", "daqp", "quadprog", "proxqp", "piqp")
FITTER_NAMES = ("casadi-ipopt", "scipy-lbfgsb")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``gpff: error: argument --seed: …``) and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _seed(text: str) -> int:
    """``--seed``: a non-negative integer (numpy's seeds are 0 … 2**128 − 1)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {v}")
    return v


def _check_out_dir(path: Path, option: str) -> None:
    """An output folder must be creatable: not an existing file, not below one, and writable
    (checked before any work; :func:`_prepare_out_dir` then creates it and tries a write)."""
    if path.exists() and not path.is_dir():
        raise GpffError(f"{option}: {str(path)!r} is an existing file, expected a folder (or a new name)")
    parent = path
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise GpffError(f"{option}: {str(path)!r} lies below {str(parent)!r}, which is a file, not a folder")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise GpffError(f"{option}: cannot create or write {str(path)!r}: {str(parent)!r} is not writable")


def _prepare_out_dir(path: Path, option: str) -> None:
    """Create the output folder and write a probe file into it, before any work starts.

    ``os.access`` says yes to root on any folder and knows nothing of read-only file systems or
    full disks; a real write does. Any failure is an :class:`~gpff_opt.errors.OutputError`
    naming the option (one line, exit status 2)."""
    import tempfile

    from .errors import OutputError

    _check_out_dir(path, option)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise OutputError(f"{option}: cannot create or write {str(path)!r}: {exc.strerror or exc}") from exc


def _names_epilog(problems) -> str:
    default = problems.DEFAULT_PROBLEM
    names = ", ".join(e.name + (" (default)" if e.name == default else "") for e in problems.CATALOGUE)
    return (f"problems: {names}. solvers (--solver): {', '.join(SOLVER_NAMES)}. "
            f"fitters (--fitter): {', '.join(FITTER_NAMES)}.")


def build_parser() -> argparse.ArgumentParser:
    from . import problems

    epilog = _names_epilog(problems)
    p = _Parser(
        prog="gpff",
        description="Gaussian-process position-dependent feedforward: ILCBF at training positions, "
                    "GPs over position, feedforward anywhere (van Haren et al.).",
        epilog=epilog,
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors (may be given anywhere)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.add_parser("list", help="list the problem catalogue, one line each")
    run = sub.add_parser("run", help="run a problem of the catalogue end to end and write its report",
                         epilog=epilog)
    run.add_argument("problem", nargs="?", default=problems.DEFAULT_PROBLEM, metavar="PROBLEM",
                     help=f"catalogue name: {', '.join(e.name for e in problems.CATALOGUE)} "
                          f"(default: {problems.DEFAULT_PROBLEM}; `gpff list` describes them)")
    run.add_argument("--out", type=Path, default=None, help="output folder (default ./gpff_runs/<problem>)")
    run.add_argument("--seed", type=_seed, default=0, help="random seed, a non-negative integer (default 0)")
    run.add_argument("--solver", default=None, metavar="NAME",
                     help=f"tuning solver: {', '.join(SOLVER_NAMES)} (daqp, quadprog, proxqp, piqp need the "
                          "'solvers' extra; default: closed-form (12) for unconstrained problems, cvxpy-osqp "
                          "with force limits or bounds)")
    run.add_argument("--fitter", default=None, metavar="NAME",
                     help=f"GP hyperparameter fitter: {', '.join(FITTER_NAMES)} (default casadi-ipopt)")
    run.add_argument("--quick", action="store_true", help="a reduced run (fewer trials/positions)")
    run.add_argument("--quiet", action="store_true",
                     help="no progress output (else progress lines on stderr, with tqdm bars when stderr is a "
                          "terminal and tqdm is installed)")
    run.add_argument("--design", default=None, choices=("grid", "variance", "mi", "feedforward"),
                     help="training positions: the problem's fixed grid, or chosen sequentially by posterior "
                          "variance, mutual information or feedforward variance (problems that support it)")
    run.add_argument("--budget", type=int, default=None,
                     help="training positions of a sequential design, start positions included")
    run.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                     help="set a field of the problem's configuration (repeatable); an unknown key lists them")
    from . import exercise_cli

    exercise_cli.add_parser(sub)
    from .sweep import cli as sweep_cli

    sweep_cli.add_parser(sub, problems)
    try:
        from .diagnosis import cli as diagnosis_cli
    except ImportError:  # pragma: no cover - the diagnosis package is optional at build time
        diagnosis_cli = None  # type: ignore[assignment]
    if diagnosis_cli is not None and hasattr(diagnosis_cli, "add_parser"):
        diagnosis_cli.add_parser(sub)
    return p


def _cmd_list() -> int:
    from . import problems

    width = max(len(e.name) for e in problems.CATALOGUE)
    for e in problems.CATALOGUE:
        default = " (default)" if e.name == problems.DEFAULT_PROBLEM else ""
        print(f"{e.name:<{width}}  [{e.kind}] {e.summary}{default}")
    return 0


def _check_names(args) -> None:
    """``--solver`` and ``--fitter`` name registered (and installed) methods."""
    from .errors import InputError

    if args.solver is not None:
        from .tuning.registry import available_solvers, registered_solvers

        if args.solver not in registered_solvers():
            raise InputError(f"--solver: unknown solver {args.solver!r}; registered: {', '.join(registered_solvers())}")
        if args.solver not in available_solvers():
            raise InputError(f"--solver: {args.solver!r} is registered but its Python package is not installed "
                             f"(installed: {', '.join(available_solvers())}; pip install \".[solvers]\")")
    if args.fitter is not None:
        from .gp.fitters import available_fitters

        if args.fitter not in available_fitters():
            raise InputError(f"--fitter: unknown fitter {args.fitter!r}; available: {', '.join(available_fitters())}")


def _cmd_run(args) -> int:
    from . import problems

    from .report import default_output_dir

    from .progress import progress_bars

    module = problems.load(args.problem)
    extra = problems.run_options(module, design=args.design, budget=args.budget, params=args.param)
    _check_names(args)  # before any trial runs: a wrong --fitter must not wait for the ILCBF phase
    out = Path(args.out if args.out is not None else default_output_dir(args.problem))
    _prepare_out_dir(out, "--out")  # an unwritable folder fails now, not after the study
    t0 = time.perf_counter()
    if not args.quiet:
        logging.getLogger("gpff_opt.cli").info(
            "running '%s' (seed %d%s) → %s", args.problem, args.seed, ", quick" if args.quick else "", out)
    with progress_bars(not args.quiet and sys.stderr.isatty()):
        report = module.run(out, seed=args.seed, quick=args.quick, solver=args.solver, fitter=args.fitter,
                            progress=not args.quiet, **extra)
    total = _total_seconds(report, time.perf_counter() - t0)
    print(f"gpff: '{args.problem}' finished in {total:.1f} s; report: {out / 'report.json'}")
    summary = report.get("summary") if isinstance(report, dict) else None
    if summary:
        for line in summary if isinstance(summary, list) else [summary]:
            print(f"  {line}")
    return 0


def _total_seconds(report, measured: float) -> float:
    """The run's one total time: the problem's own (``timings``/``seconds`` → ``total``, which its
    summary quotes) when it reports one, else the time measured around ``run``."""
    if isinstance(report, dict):
        for key in ("timings", "seconds"):
            part = report.get(key)
            if isinstance(part, dict) and isinstance(part.get("total"), (int, float)):
                return float(part["total"])
    return measured


def _dispatch(args, parser) -> int:
    if args.command == "list":
        return _cmd_list()
    if args.command == "run":
        return _cmd_run(args)
    if args.command == "exercise":
        from . import exercise_cli

        return exercise_cli.run(args)
    if args.command == "sweep":
        import problems

        from .sweep import cli as sweep_cli

        _check_names(args)
        return sweep_cli.run(args, problems)
    if args.command == "diagnose":
        from .diagnosis import cli as diagnosis_cli

        return diagnosis_cli.run(args)
    parser.print_help()
    return 0


class _StderrHandler(logging.Handler):
    """Log records to the current ``sys.stderr``, written around an active progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from .progress import write_line

            write_line(self.format(record), sys.stderr)
        except Exception:  # pragma: no cover - logging's own convention
            self.handleError(record)


class _ProgressFormatter(logging.Formatter):
    """``gpff: <message>`` for the command's own lines, ``  <message>`` (indented) for the library's."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        return f"gpff: {text}" if record.name == "gpff_opt.cli" else f"  {text}"


@contextlib.contextmanager
def _progress_to_stderr(enabled: bool):
    """The library logs progress (logger hierarchy ``gpff_opt``, level INFO); the command line
    shows it on stderr for the duration of the command, and removes its handler afterwards."""
    if not enabled:
        yield
        return
    lib = logging.getLogger("gpff_opt")
    handler = _StderrHandler()
    handler.setFormatter(_ProgressFormatter())
    level = lib.level
    lib.addHandler(handler)
    lib.setLevel(logging.INFO)
    try:
        yield
    finally:
        lib.removeHandler(handler)
        lib.setLevel(level)


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    0 on success, 2 for an error of the user's making (one line on stderr naming the option or
    file), 1 for an unexpected internal error (one line, or the traceback with ``--debug``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 with one line on a bad option
    args.debug = debug
    try:
        if getattr(args, "out", None) is not None:
            _check_out_dir(Path(args.out), "--out")
        # Many small GP fits and nθ-sized solves: one BLAS thread is faster than two here (and
        # leaves the other core to the simulator). Scoped to this run, restored afterwards — the
        # library does the same around its GP fits, so Python callers get the same speed.
        import numpy  # noqa: F401  (load BLAS so that the limit reaches it)

        from .gp.threads import blas_threads

        with blas_threads(1), _progress_to_stderr(not getattr(args, "quiet", False)):
            return _dispatch(args, parser)
    except KeyboardInterrupt:
        print("gpff: interrupted", file=sys.stderr)
        return 130
    except (GpffError, ValueError, TypeError, OSError) as exc:
        if debug:
            raise
        print(f"gpff: error: {_describe(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: one line, the traceback with --debug
        if debug:
            raise
        print(f"gpff: internal error: {type(exc).__name__}: {_one_line(exc)} (run again with --debug for the "
              "traceback)", file=sys.stderr)
        return 1


def _describe(exc: BaseException) -> str:
    """One line for an error: gpff_opt's own messages as they are, others with their file name."""
    if isinstance(exc, OSError) and not isinstance(exc, GpffError) and exc.filename is not None:
        return _one_line(f"{exc.filename}: {exc.strerror or exc}")
    if isinstance(exc, (GpffError, ValueError)):
        return _one_line(exc)
    return _one_line(f"{type(exc).__name__}: {exc}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
