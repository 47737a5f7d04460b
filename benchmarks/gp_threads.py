"""Benchmark: GP fits inside the library with its default BLAS threads vs the old env-pinned CLI way.

Until issue #12 the library left BLAS alone and the ``gpff`` CLI pinned it to one thread by
setting ``OPENBLAS_NUM_THREADS`` (and OMP/MKL) before numpy was imported, so GP fits from
Python or Jupyter ran with the default thread pool and were many times slower on a small,
shared machine. Now ``GaussianProcess`` limits BLAS itself (``gpff_opt.gp.threads``: one
thread by default, scoped, the caller's setting restored).

Three variants, each in a fresh Python process (the same workload, the same run):

``env-pinned``  the old CLI way: the three environment variables set to 1 before numpy is
                imported; the library told to leave BLAS alone (``blas_threads(None)``).
``library``     no environment variables; the library's default (1 thread via threadpoolctl).
``unlimited``   no environment variables; the library told to leave BLAS alone — what a
                Python user got before (the BLAS default: one thread per core).

Workload: the datasets of ``benchmarks/gp_fitters.py`` (1-D, 2-D ARD, ripple, repeated
observations), each fitted three times (as the parameters of one feedforward model; once
with ``--quick``) by CasADi+IPOPT with 9 starts. Each run is one child process per variant, the variants
interleaved round by round (the load of a shared machine changes within minutes); the time
of the whole workload (imports and one warm-up fit excluded) is reported as the fastest and the
median of ``--repeat`` rounds (wall time), together with the process CPU time (all threads),
which a loaded machine disturbs far less; every round's numbers are in the JSON.

Usage::

    python benchmarks/gp_threads.py --quick --json gp_threads.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _worker(variant: str, quick: bool, repeat: int) -> dict:
    """Run the workload in this process (called in a child process)."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import contextlib

    import numpy as np
    from threadpoolctl import threadpool_info

    import gp_fitters as bench
    from gpff_opt.gp import blas_threads

    scope = blas_threads(None) if variant in ("env-pinned", "unlimited") else contextlib.nullcontext()
    datasets = bench.make_datasets(quick)
    rng = np.random.default_rng(2)
    times, cpu = [], []
    with scope:
        bench._gp("se1", "casadi-ipopt", 0).fit(np.linspace(0, 1, 5), np.sin(np.linspace(0, 1, 5)))  # warm-up
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            for ds in datasets:
                for j in range(1 if quick else 3):  # (three) parameters of one feedforward model
                    y = ds.y + (0.05 * j) * rng.standard_normal(ds.y.size)
                    bench._gp(ds.kind, "casadi-ipopt", bench.N_RESTARTS_MULTI).fit(ds.X, y)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    blas = sorted({d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"})
    return {"variant": variant, "seconds": min(times), "cpu_seconds": min(cpu), "blas_threads_outside_fits": blas,
            "n_fits": (1 if quick else 3) * len(datasets)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the quick datasets of gp_fitters.py (≈ 1 minute)")
    ap.add_argument("--repeat", type=int, default=None, help="interleaved rounds (default 3 quick, else 5)")
    ap.add_argument("--json", type=Path, help="write the results to this JSON file")
    ap.add_argument("--worker", choices=("env-pinned", "library", "unlimited"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    repeat = args.repeat or (3 if args.quick else 5)
    if args.worker:
        print(json.dumps(_worker(args.worker, args.quick, repeat)))
        return 0
    variants = ("env-pinned", "library", "unlimited")
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    # interleaved rounds (A B C A B C …): the load of a shared machine changes within minutes
    for rnd in range(repeat):
        for variant in variants:
            env = {k: v for k, v in os.environ.items() if k not in ENV_VARS}
            if variant == "env-pinned":
                env.update({k: "1" for k in ENV_VARS})
            cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", variant, "--repeat", "1"]
            if args.quick:
                cmd.append("--quick")
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=ROOT)
            runs[variant].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"  round {rnd + 1}: {variant}: {runs[variant][-1]['seconds']:.2f} s", file=sys.stderr)
    rows = []
    for variant in variants:
        r = dict(runs[variant][0])
        r["all_seconds"] = [x["seconds"] for x in runs[variant]]
        r["all_cpu_seconds"] = [x["cpu_seconds"] for x in runs[variant]]
        r["seconds"] = min(r["all_seconds"])
        r["median_seconds"] = float(statistics.median(r["all_seconds"]))
        r["cpu_seconds"] = float(statistics.median(r["all_cpu_seconds"]))
        rows.append(r)
    base = rows[0]
    print("\n| variant | BLAS threads outside the fits | wall s (fastest) | wall s (median) | median ratio to env-pinned "
          "| CPU s (median, all threads) | CPU ratio |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['variant']} | {r['blas_threads_outside_fits']} | {r['seconds']:.2f} | {r['median_seconds']:.2f} | "
              f"{r['median_seconds'] / base['median_seconds']:.2f} | {r['cpu_seconds']:.2f} | "
              f"{r['cpu_seconds'] / base['cpu_seconds']:.2f} |")
    print(f"\n{rows[0]['n_fits']} GP fits (CasADi+IPOPT, 9 starts each) per run; {repeat} interleaved rounds; "
          f"{os.cpu_count()} CPUs. CPU time counts every thread of the process (idle-spinning BLAS threads too) and "
          "is much less sensitive than wall time to the load of a shared machine.")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "quick": bool(args.quick), "repeat": repeat,
                                         "cpu_count": os.cpu_count()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
