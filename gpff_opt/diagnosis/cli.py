"""``gpff diagnose``: the command-line front of :func:`gpff_opt.diagnosis.diagnose`.

The lead's ``gpff_opt/cli.py`` wires it in with::

    from .diagnosis import cli as diagnosis_cli
    diagnosis_cli.add_parser(sub)            # sub = parser.add_subparsers(...)
    ...
    if args.command == "diagnose":
        return diagnosis_cli.run(args)

Usage::

    gpff diagnose --model mass-damper --trials trials.npz --out runs/diagnosis
    gpff diagnose --model model.json --trials trials.mat --alpha 0.01 --folds 3
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import GpffError

__all__ = ["add_parser", "run", "main", "resolve_model"]


def resolve_model(spec: str):
    """``--model``: a model file (.json), a registered model name (entry points / register_model)
    or a catalogue problem of this project (its ``diagnosis_model()``); the catalogue is known
    here, in the command-line layer, not in the library."""
    from ..errors import InputError
    from .model import _as_model, load_model, registered_models

    s = str(spec)
    if s.endswith(".json") or Path(s).exists() or s in registered_models():
        return load_model(s)
    try:
        from .. import problems     # the catalogue: gpff_opt.problems (installed) or problems/ (checkout)
    except ImportError as exc:
        raise InputError(f"--model: {s!r} is neither a model file nor a registered model name") from exc
    try:
        module = problems.load(s)
    except (ValueError, ImportError) as exc:
        raise InputError(f"--model: {s!r} is neither a model file nor a catalogue problem ({exc})") from exc
    if not hasattr(module, "diagnosis_model"):
        raise InputError(f"--model: the catalogue problem {s!r} provides no diagnosis_model()")
    return _as_model(module.diagnosis_model(), s)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``diagnose`` sub-command to an ``argparse`` sub-parser collection."""
    p = subparsers.add_parser(
        "diagnose", help="diagnose the gap between a nominal model and measured trials",
        description="Where the sim-to-real gap lies, which unmodelled effect causes it, and how far it shrinks "
                    "once that effect is added (checked on withheld positions). Writes report.json, report.md, "
                    "figures and model.json (the model with the effects added).")
    p.add_argument("--model", default=None,
                   help="nominal model: a catalogue problem name (see `gpff list`) or a model file (.json, gpff-model "
                        "version 2 or 1)")
    p.add_argument("--trials", default=None, type=Path, help="measured trials (.npz or .mat, format gpff-trials-1)")
    p.add_argument("--demo", action="store_true",
                   help="diagnose the shipped demo data set (a stage with cogging and Coulomb friction; "
                        "gpff_opt/diagnosis/demo) instead of --model/--trials")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./gpff_runs/diagnose)")
    p.add_argument("--alpha", type=float, default=0.01, help="family-wise significance level (default 0.01)")
    p.add_argument("--folds", type=int, default=3, help="folds of withheld positions (default 3)")
    p.add_argument("--max-effects", type=int, default=4, help="most effects accepted per axis (default 4)")
    p.add_argument("--theta-names", nargs="*", default=None,
                   help="names of the θ stored with the trials (e.g. velocity[0] acceleration[0])")
    p.add_argument("--no-ladder", action="store_true", help="skip the withheld ladder (faster)")
    p.add_argument("--no-figures", action="store_true", help="do not draw figures")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def run(args) -> int:
    """Run ``gpff diagnose`` with parsed arguments; returns the exit code (0 ok, 2 input error)."""
    from ..report import default_output_dir
    from .engine import diagnose
    from .report import write_diagnosis

    if getattr(args, "demo", False):
        if args.model is not None or args.trials is not None:
            print("gpff diagnose: error: --demo: give either --demo or --model and --trials, not both", file=sys.stderr)
            return 2
        from .demo import demo_files

        model_file, trials_file = demo_files()
        args.model, args.trials = str(model_file), trials_file
        print(f"gpff diagnose: demo data set: model {model_file}, trials {trials_file}")
    elif args.model is None or args.trials is None:
        missing = " and ".join(f"--{k}" for k in ("model", "trials") if getattr(args, k) is None)
        print(f"gpff diagnose: error: {missing}: required (a nominal model and measured trials), or --demo",
              file=sys.stderr)
        return 2
    out = args.out if args.out is not None else default_output_dir("diagnose-demo" if args.demo else "diagnose")
    say = None if args.quiet else (lambda s: print(f"[diagnose] {s}", file=sys.stderr))
    t0 = time.perf_counter()
    try:
        d = diagnose(resolve_model(args.model), args.trials, alpha=args.alpha, n_folds=args.folds, max_effects=args.max_effects,
                     ladder=not args.no_ladder, theta_names=args.theta_names, progress=say)
        rep = write_diagnosis(d, out, figures=not args.no_figures)
    except (GpffError, ValueError, FileNotFoundError) as exc:
        if getattr(args, "debug", False):  # gpff --debug: the traceback
            raise
        print(f"gpff diagnose: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"gpff diagnose: {rep['verdict']} — {rep['verdict_text']}")
    for e in rep["effects"]:
        fr = e.get("explained_fraction")
        print(f"  {e['label']} (axis {e['axis']}): " + ", ".join(f"{k} = {v:.4g}" for k, v in e["parameters"].items()
                                                               if isinstance(v, float))
              + (f"; explains {100 * fr:.1f} % of the gap" if fr is not None else ""))
    for a in rep["aliased"]:
        print(f"  aliased (axis {a['axis']}): {' / '.join(a['effects'])}")
    if rep["ladder"]["shrink"] is not None:
        print(f"  withheld gap shrink: {rep['ladder']['shrink']:.3f}")
    print(f"gpff diagnose: finished in {time.perf_counter() - t0:.1f} s; report: {Path(out) / 'report.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m gpff_opt.diagnosis.cli``)."""
    parser = argparse.ArgumentParser(prog="gpff")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["diagnose", *(sys.argv[1:] if argv is None else argv)])
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
