"""``gpff sweep PROBLEM --param KEY=V1,V2,... --seeds A:B [--scheduler local:N|ADDRESS] --out DIR``.

The Cartesian product of the parameter values × seeds, each a run of the catalogue problem; the
runs execute one after the other, or on a Dask cluster with ``--scheduler``. Errors of the
user's making (unknown key, a value of the wrong type, an empty seed range, a scheduler that
does not answer, dask not installed) are one line before any run starts.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .executor import SCHEDULER_HELP

__all__ = ["add_parser", "run"]


def add_parser(sub, catalogue) -> None:
    """Add the ``sweep`` sub-command to the ``gpff`` sub-parsers ``sub`` (``catalogue``: the problem
    catalogue module, see :func:`gpff_opt.sweep.build_spec`)."""
    p = sub.add_parser("sweep", help="run a problem over parameter values × seeds (serially or on Dask) and "
                                     "tabulate the headline figures",
                       description="Run a catalogue problem for every combination of --param values and every "
                                   "seed; write sweep.csv, sweep.json, report.md and box/strip figures to --out.")
    p.add_argument("problem", help=f"catalogue name (see `gpff list`; e.g. {catalogue.DEFAULT_PROBLEM})")
    p.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a field of the problem's configuration and its values (repeatable; commas inside "
                        "brackets belong to a value: move=(0.004,0.003),(0.002,0.003)); an unknown key lists them")
    p.add_argument("--seeds", required=True, metavar="A:B", help="the seeds A … B−1 (e.g. 0:20)")
    p.add_argument("--scheduler", default=None, metavar="local:N|ADDRESS",
                   help=f"run on Dask: {SCHEDULER_HELP}; default: serially in this process "
                        "(needs the [dask] extra)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds to wait for a scheduler at an address and its first worker (default 5)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./gpff_runs/sweep-<problem>)")
    p.add_argument("--quick", action="store_true", help="reduced runs (as gpff run --quick)")
    p.add_argument("--design", default=None, choices=("grid", "variance", "mi", "feedforward"),
                   help="training positions of every run (problems that support it; as gpff run --design)")
    p.add_argument("--budget", type=int, default=None, help="training positions of a sequential design")
    p.add_argument("--solver", default=None, help="tuning solver of every run (as gpff run --solver)")
    p.add_argument("--fitter", default=None, help="GP hyperparameter fitter of every run (as gpff run --fitter)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def run(args, catalogue) -> int:
    """Run ``gpff sweep``; returns the exit status (0 when the sweep finished, failed runs included).
    ``--solver``/``--fitter`` are checked by the caller (``gpff_opt.cli``)."""
    from ..errors import InputError
    from ..report import default_output_dir
    from .executor import import_distributed, parse_scheduler
    from .runner import run_sweep
    from .spec import build_spec

    if args.timeout is None or not args.timeout > 0:
        raise InputError(f"--timeout: expected a positive number of seconds, got {args.timeout}")
    if args.scheduler is not None:
        parse_scheduler(args.scheduler)
        import_distributed()
    spec = build_spec(args.problem, args.param, args.seeds, catalogue=catalogue, quick=args.quick,
                      design=args.design, budget=args.budget, solver=args.solver, fitter=args.fitter)
    out = args.out if args.out is not None else default_output_dir(f"sweep-{args.problem}")
    n = len(spec.tasks())
    if not args.quiet:
        print(f"gpff: sweep of '{args.problem}': {n} runs on {args.scheduler or 'this process (serial)'} → {out}",
              file=sys.stderr)
    t0 = time.perf_counter()
    try:
        doc = run_sweep(spec, out, scheduler=args.scheduler, timeout=args.timeout)
    except KeyboardInterrupt:
        print(f"gpff: sweep interrupted; the finished runs are in {Path(out) / 'sweep.csv'} "
              f"(the others: status 'not run')", file=sys.stderr)
        raise
    c = doc["counts"]
    print(f"gpff: sweep of '{args.problem}' finished in {time.perf_counter() - t0:.1f} s on {doc['n_workers']} "
          f"worker(s) ({doc['scheduler']}): {c['ok']} of {n} runs ok, {c['error']} failed; "
          f"table: {Path(out) / 'sweep.csv'}, summary: {Path(out) / 'report.md'}")
    return 0
