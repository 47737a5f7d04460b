"""Benchmark: where to train — fixed grids against sequential designs (issue 13).

    python benchmarks/training_design.py [--quick] [--json FILE] [--markdown] [--scheduler local:N|ADDRESS]

Cases
-----
* wire bonder (``problems/wire_bonder.py``) at magnet pitch 16, 20, 24, 30 and 36 mm: the
  paper's fixed 6 mm grid (27 positions) beside sequential designs with at most 27 positions
  (mutual information, feedforward variance, posterior variance). Each case is a full run of the
  study: ILCBF at the training positions, SE GPs, local ILCBF at the test positions.
* flexible stage (``problems/flexible_stage.py``): θ_snap(ρ) over a 2-D range; MI, max variance,
  random designs (median over seeds) of the same size, and MI beside a regular 3 × 3 grid at 9
  positions, scored on the 21 × 21 test grid (``all_max_gp_over_local``: every design on the same
  441 test positions, extrapolation outside its hull included).

For every case: ``max_gp_over_local`` is the worst ratio of the GP feedforward's error 2-norm to
local ILCBF's over the problem's test positions inside the convex hull of the training positions
(both axes for the wire bonder), ``median_gp_over_local`` the median, ``seconds`` the wall time of
the case. ``--quick``: the quick wire-bonder study (14 trials, 5 test positions) at 16 and 24 mm,
and the flexible stage with fewer random seeds. ``--designs`` picks the wire-bonder designs
(default the grid and MI).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import problems  # noqa: E402
from problems import wire_bonder  # noqa: E402

PITCHES_MM = (16, 20, 24, 30, 36)


def wire_bonder_case(quick: bool, pitch, design: str, seed: int = 0) -> dict:
    """One wire-bonder case: the full study at one magnet pitch with one design."""
    # the design study needs the SE GPs only: the locally periodic fit (Section IV-C) is skipped
    cfg = problems.parse_params(wire_bonder.Config, [f"magnet_pitch={pitch * 1e-3}", "locally_periodic=false"])
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rep = wire_bonder.run(tmp, seed=seed, quick=quick, progress=False, cfg=cfg, design=design,
                              budget=None if design == "grid" else 27)
    dt = time.perf_counter() - t0
    c = rep["checks"]
    return {"problem": "wire-bonder", "variant": f"magnet pitch {pitch} mm", "design": design,
            "n_positions": len(rep["training_positions"]), "max_gp_over_local": c["max_gp_over_local"],
            "median_gp_over_local": c["median_gp_over_local"], "seconds": dt,
            "n_test_inside_hull": sum(t["interpolation"] for t in rep["test_positions"]),
            "pitch_start_mm": rep["pitch_start"] * 1e3}


def wire_bonder_cases(quick: bool, designs, pitches, seed: int = 0, on_case=None, scheduler=None) -> list[dict]:
    """Every (pitch, design) case, in order; on Dask (``local:N`` or an address) with ``scheduler``."""
    from gpff_opt.sweep.executor import open_scheduler

    jobs = [(quick, pitch, design, seed) for pitch in pitches for design in designs]
    out = []
    with open_scheduler(scheduler) as client:
        if client is None:
            results = (wire_bonder_case(*j) for j in jobs)
        else:
            results = (f.result() for f in [client.submit(wire_bonder_case, *j, pure=False) for j in jobs])
        for case in results:
            out.append(case)
            if on_case is not None:
                on_case(case)
            print(f"wire-bonder {case['variant']}, {case['design']:11s}: {case['n_positions']} positions, GP/local "
                  f"max {case['max_gp_over_local']:.3f} median {case['median_gp_over_local']:.3f} "
                  f"({case['seconds']:.1f} s)", flush=True)
    return out


def flexible_stage_cases(quick: bool, seed: int = 0, out_dir: Path | None = None) -> list[dict]:
    try:
        from problems import flexible_stage
    except ImportError:  # pragma: no cover - the problem is optional in older trees
        return []
    t0 = time.perf_counter()
    if out_dir is not None:
        rep = flexible_stage.run(out_dir, seed=seed, quick=quick, progress=False)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            rep = flexible_stage.run(tmp, seed=seed, quick=quick, progress=False)
    out = []
    for c in rep["cases"]:
        out.append({"problem": "flexible-stage", "variant": c["variant"], "design": c["design"],
                    "n_positions": c["n_positions"], "max_gp_over_local": c["max_gp_over_local"],
                    "median_gp_over_local": c["median_gp_over_local"], "seconds": c["seconds"],
                    **{k: v for k, v in c.items() if k.startswith("all_") or k == "n_seeds"}})
        print(f"flexible-stage {c['variant']}, {c['design']:9s}: {c['n_positions']} positions, GP/local max "
              f"{c['max_gp_over_local']:.3f} median {c['median_gp_over_local']:.3f} ({c['seconds']:.1f} s)", flush=True)
    print(f"flexible stage total {time.perf_counter() - t0:.1f} s", flush=True)
    return out


def markdown(cases: list[dict]) -> str:
    """Table of the cases; "all test positions" (flexible stage) scores every design on the same
    test grid, extrapolation included, beside the hull-only ``max_gp_over_local``."""
    rows = ["| problem | variant | design | positions | max GP/local (hull) | median GP/local (hull) | "
            "max GP/local (all test positions) | s |",
            "|---|---|---|---|---|---|---|---|"]
    for c in cases:
        allmax = f"{c['all_max_gp_over_local']:.3f}" if "all_max_gp_over_local" in c else ""
        rows.append(f"| {c['problem']} | {c['variant']} | {c['design']} | {c['n_positions']} | "
                    f"{c['max_gp_over_local']:.3f} | {c['median_gp_over_local']:.3f} | {allmax} | {c['seconds']:.1f} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases, the quick wire-bonder study")
    ap.add_argument("--json", type=Path, default=None, help="write {'cases': [...]} here")
    ap.add_argument("--markdown", action="store_true", help="print the Markdown table at the end")
    ap.add_argument("--only", choices=("wire-bonder", "flexible-stage"), default=None)
    ap.add_argument("--designs", default="grid,mi",
                    help="wire-bonder designs, comma-separated (default grid,mi; also feedforward, variance)")
    ap.add_argument("--out", type=Path, default=None, help="keep the flexible stage's report and figures here")
    ap.add_argument("--pitches", default=",".join(str(p) for p in PITCHES_MM), help="magnet pitches in mm")
    ap.add_argument("--scheduler", default=None, metavar="local:N|ADDRESS",
                    help="run the wire-bonder cases on Dask ([dask] extra): local:N worker processes or a "
                         "scheduler address (default: serially)")
    args = ap.parse_args(argv)
    cases: list[dict] = []

    partial: list[dict] = []

    def save(case):  # after every case: a long run that is cut off keeps what it measured
        partial.append(case)
        if args.json:
            args.json.write_text(json.dumps({"quick": args.quick, "cases": partial}, indent=2))

    if args.only in (None, "wire-bonder"):
        designs = tuple(d.strip() for d in args.designs.split(",") if d.strip())
        pitches = tuple(float(p) for p in args.pitches.split(","))
        pitches = tuple(int(p) if p.is_integer() else p for p in pitches)
        if args.quick:
            cases += wire_bonder_cases(True, designs, (16, 24), on_case=save, scheduler=args.scheduler)
        else:
            cases += wire_bonder_cases(False, designs, pitches, on_case=save, scheduler=args.scheduler)
    if args.only in (None, "flexible-stage"):
        cases += flexible_stage_cases(args.quick, out_dir=args.out)
    if args.json:
        args.json.write_text(json.dumps({"quick": args.quick, "cases": cases}, indent=2))
    if args.markdown:
        print(markdown(cases))
    return 0


if __name__ == "__main__":
    sys.exit(main())
