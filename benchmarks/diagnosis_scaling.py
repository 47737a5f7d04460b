"""Benchmark: time and memory of a diagnosis against the size of the data.

    python benchmarks/diagnosis_scaling.py [--quick] [--json FILE] [--seeds S]

One axis of the diagnosis' test machine (2 kg, 10 N·s/m, PID + low-pass at 100 Hz) with a
force-constant ripple of 3 % at a 25 mm pitch (mass +3 %, damping −10 %, 20 nm sensor noise),
measured by :mod:`gpff_opt.diagnosis.synthetic` (the benchmark measures cost, not accuracy; the
accuracy on independent machines is ``benchmarks/diagnosis.py --family independent``).  The
experiment is varied one factor at a time around 5 positions × 2 speeds × 2 repeats × 2000
samples at 5 kHz:

* start positions (trials = 4 × positions),
* samples per trial (the moves stretched in time),
* sampling rate (1–50 kHz; the same moves, so the samples per trial grow with the rate; the
  controller re-discretised at every rate, its crossover 100 Hz, 50 Hz at 1 kHz),
* and the target case, 40 trials × 2000 samples, over several seeds (median and 95th
  percentile of the wall-clock time).

Reported per run: wall-clock and CPU seconds of :func:`gpff_opt.diagnosis.diagnose` (timed
alone), the peak of the Python heap in a second, traced run (``tracemalloc``: numpy arrays
included, CasADi's own buffers not; the target case skips it), the process's peak resident set
(``resource``), and the verdict (ripple found, its pitch error).
Timings on a shared machine are noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpff_opt.diagnosis import diagnose  # noqa: E402
from gpff_opt.diagnosis import synthetic as sy  # noqa: E402

PITCH, AMP = 0.025, 0.03
DURATION = 0.4          # seconds per trial at the base design (2000 samples at 5 kHz)


def case(n_pos: int, n_samples: int, Ts: float, seed: int):
    """(nominal, trials) of one configuration."""
    rng = np.random.default_rng(seed)
    # crossover 100 Hz, lower at 1 kHz (the controller's low-pass must stay below Nyquist)
    nom = sy.test_machine(1, Ts=Ts, bandwidths_hz=(min(100.0, 0.05 / Ts),))
    P = sy.jittered_positions(n_pos, 1, rng)
    # the same moves at every rate and length: a_max and distance fixed, the trial stretched
    conds = sy.design(nom, P, n_samples=n_samples)
    truth = sy.build_truth(nom, [sy.TruthEffect("force_constant_ripple", 0,
                                                {"amplitude": AMP, "pitch": PITCH, "phase": 0.3})], [0.03], [-0.1])
    recs = sy.measure(truth.model, conds, noise_std=2e-8, repeats=2, seed=seed)
    return nom, recs


def run_one(label: str, n_pos: int, n_samples: int, Ts: float, seed: int, memory: bool = True) -> dict:
    """Diagnose one configuration: timed on its own (wall clock and CPU time of this process),
    then, with ``memory``, once more under ``tracemalloc`` for the heap peak (tracing every
    allocation slows the diagnosis, so it never runs during the timed pass)."""
    nom, recs = case(n_pos, n_samples, Ts, seed)
    t0, c0 = time.perf_counter(), time.process_time()
    d = diagnose(nom, recs)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    peak = float("nan")
    if memory:
        tracemalloc.start()
        diagnose(nom, recs)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    rip = next((e for e in d.effects if e["name"] == "force_constant_ripple"), None)
    return {"label": label, "positions": n_pos, "trials": len(recs), "samples_per_trial": n_samples,
            "rate_khz": 1e-3 / Ts, "seed": seed, "seconds": dt, "cpu_seconds": dc, "peak_heap_mb": peak / 2**20,
            "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "verdict": d.verdict, "found": sorted(e["name"] for e in d.effects),
            "ripple_found": rip is not None,
            "pitch_rel_error": None if rip is None else abs(rip["parameters"]["pitch"] - PITCH) / PITCH}


def plan(quick: bool) -> list[tuple]:
    base_Ts = sy.TS
    rows = []
    for n_pos in ((5, 16, 32) if quick else (3, 5, 10, 16, 32)):
        rows.append(("positions", n_pos, 2000, base_Ts))
    for n in ((4000,) if quick else (4000, 8000)):       # the base move takes 1875 samples at 5 kHz
        rows.append(("samples", 5, n, base_Ts))
    for khz in ((1.0, 20.0, 50.0) if quick else (1.0, 2.0, 10.0, 20.0, 50.0)):
        Ts = 1e-3 / khz
        rows.append(("rate", 5, int(round(DURATION / Ts)), Ts))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer configurations and seeds")
    ap.add_argument("--json", type=Path, default=None, help="write the rows to this file")
    ap.add_argument("--seeds", type=int, default=None, help="seeds of the 40 × 2000 target case (default 3 / 10)")
    ap.add_argument("--parts", default="positions,samples,rate,target",
                    help="comma-separated subset of positions, samples, rate, target")
    args = ap.parse_args(argv)
    parts = set(args.parts.split(","))
    rows = []
    for label, n_pos, n, Ts in plan(args.quick):
        if label not in parts:
            continue
        r = run_one(label, n_pos, n, Ts, seed=1)
        rows.append(r)
        print(f"{label:10s} positions {r['positions']:3d} trials {r['trials']:4d} samples {r['samples_per_trial']:6d} "
              f"{r['rate_khz']:5.1f} kHz: {r['seconds']:7.2f} s, heap {r['peak_heap_mb']:7.1f} MB, "
              f"rss {r['max_rss_mb']:7.0f} MB, {r['verdict']} {r['found']} "
              f"pitch err {r['pitch_rel_error']}", flush=True)
    n_seeds = (args.seeds or (3 if args.quick else 10)) if "target" in parts else 0
    target = []
    for s in range(n_seeds):
        r = run_one("target", 10, 2000, sy.TS, seed=100 + s, memory=False)
        target.append(r)
        rows.append(r)
        print(f"target 40 x 2000 seed {r['seed']}: {r['seconds']:.2f} s (CPU {r['cpu_seconds']:.2f} s), "
              f"{r['verdict']} {r['found']}", flush=True)
    ts = np.array([r["seconds"] for r in target]) if target else np.full(1, np.nan)
    cs = np.array([r["cpu_seconds"] for r in target]) if target else np.full(1, np.nan)
    summary = {"target_40x2000": {"median_s": float(np.median(ts)), "p95_s": float(np.percentile(ts, 95)),
                                  "max_s": float(np.max(ts)), "n": len(target),
                                  "cpu_median_s": float(np.median(cs)), "cpu_p95_s": float(np.percentile(cs, 95))},
               "same_verdict_all_rates": (len({(r["verdict"], tuple(r["found"])) for r in rows if r["label"] == "rate"}) == 1
                                          if any(r["label"] == "rate" for r in rows) else None)}
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "summary": summary, "quick": args.quick}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
