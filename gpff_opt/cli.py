"""The ``gpff`` command: ``gpff list``, ``gpff run [NAME]``, ``gpff diagnose``, ``gpff exercise``.

``gpff run`` without a name runs the catalogue's default problem and prints where its report is.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .errors import GpffError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    import problems

    p = argparse.ArgumentParser(
        prog="gpff",
        description="Gaussian-process position-dependent feedforward: ILCBF at training positions, "
                    "GPs over position, feedforward anywhere (van Haren et al.).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("list", help="list the problem catalogue, one line each")
    run = sub.add_parser("run", help="run a problem of the catalogue end to end and write its report")
    run.add_argument("problem", nargs="?", default=problems.DEFAULT_PROBLEM,
                     help=f"catalogue name (default: {problems.DEFAULT_PROBLEM}; see `gpff list`)")
    run.add_argument("--out", type=Path, default=None, help="output folder (default ./gpff_runs/<problem>)")
    run.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    run.add_argument("--solver", default=None, help="tuning solver name (default: the closed form (12) for unconstrained problems, "
                          "cvxpy-osqp with force limits or bounds)")
    run.add_argument("--fitter", default=None, help="GP hyperparameter fitter (default casadi-ipopt)")
    run.add_argument("--quick", action="store_true", help="a reduced run (fewer trials/positions)")
    run.add_argument("--quiet", action="store_true", help="no progress output")
    run.add_argument("--design", default=None, choices=("grid", "variance", "mi", "feedforward"),
                     help="training positions: the problem's fixed grid, or chosen sequentially by posterior "
                          "variance, mutual information or feedforward variance (problems that support it)")
    run.add_argument("--budget", type=int, default=None,
                     help="training positions of a sequential design, start positions included")
    run.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                     help="set a field of the problem's configuration (repeatable); an unknown key lists them")
    from . import exercise_cli

    exercise_cli.add_parser(sub)
    try:
        from .diagnosis import cli as diagnosis_cli
    except ImportError:  # pragma: no cover - the diagnosis package is optional at build time
        diagnosis_cli = None
    if diagnosis_cli is not None and hasattr(diagnosis_cli, "add_parser"):
        diagnosis_cli.add_parser(sub)
    return p


def _cmd_list() -> int:
    import problems

    width = max(len(e.name) for e in problems.CATALOGUE)
    for e in problems.CATALOGUE:
        default = " (default)" if e.name == problems.DEFAULT_PROBLEM else ""
        print(f"{e.name:<{width}}  [{e.kind}] {e.summary}{default}")
    return 0


def _cmd_run(args) -> int:
    import problems

    from .report import default_output_dir

    module = problems.load(args.problem)
    extra = problems.run_options(module, design=args.design, budget=args.budget, params=args.param)
    out = args.out if args.out is not None else default_output_dir(args.problem)
    t0 = time.perf_counter()
    if not args.quiet:
        print(f"gpff: running '{args.problem}' (seed {args.seed}{', quick' if args.quick else ''}) → {out}",
              file=sys.stderr)
    report = module.run(out, seed=args.seed, quick=args.quick, solver=args.solver, fitter=args.fitter,
                        progress=not args.quiet, **extra)
    dt = time.perf_counter() - t0
    print(f"gpff: '{args.problem}' finished in {dt:.1f} s; report: {Path(out) / 'report.json'}")
    summary = report.get("summary") if isinstance(report, dict) else None
    if summary:
        for line in summary if isinstance(summary, list) else [summary]:
            print(f"  {line}")
    return 0


def _one_blas_thread() -> None:
    """Many small GP fits and nθ-sized solves: one BLAS thread is faster than two here (and
    leaves the other core to the simulator). Only set when the user has not chosen."""
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def main(argv: list[str] | None = None) -> int:
    _one_blas_thread()  # before numpy is imported by the problems
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            return _cmd_list()
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "exercise":
            from . import exercise_cli

            return exercise_cli.run(args)
        if args.command == "diagnose":
            from .diagnosis import cli as diagnosis_cli

            return diagnosis_cli.run(args)
        parser.print_help()
        return 0
    except (GpffError, ValueError) as exc:
        print(f"gpff: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
