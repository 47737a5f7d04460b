"""Benchmark: the quick wire-bonder study through the Python API and through ``gpff``, same run.

    python benchmarks/library_overhead.py [--repeat R] [--json FILE] [--problem NAME]

A user calling the library from Python (a script, Jupyter) must not wait longer than one who
types ``gpff run``: the CLI may not carry settings (thread pinning, environment variables) that
the library lacks.  Each way is run as a fresh interpreter (imports and CasADi compilation
included, as a user sees it), alternately, ``--repeat`` times; the median wall-clock times and
their ratio (Python API / CLI, target ≤ 1.2) are reported.  The caller's environment is passed
unchanged to both (no BLAS variables are set here).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

API_SNIPPET = """
import sys
sys.path.insert(0, {root!r})
import problems
problems.load({problem!r}).run({out!r}, seed=0, quick=True, progress=False)
"""


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each way (default 3)")
    ap.add_argument("--problem", default="wire-bonder", help="catalogue problem (default wire-bonder)")
    ap.add_argument("--json", type=Path, default=None, help="write the numbers here")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat: expected a whole number ≥ 1")
    api, cli = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            out_api, out_cli = str(Path(tmp) / f"api{k}"), str(Path(tmp) / f"cli{k}")
            code = API_SNIPPET.format(root=str(ROOT), problem=args.problem, out=out_api)
            api.append(_timed([sys.executable, "-c", code]))
            cli.append(_timed([sys.executable, "-m", "gpff_opt.cli", "run", args.problem, "--quick",
                               "--quiet", "--out", out_cli]))
            print(f"run {k + 1}/{args.repeat}: python API {api[-1]:.2f} s, gpff {cli[-1]:.2f} s", flush=True)
    res = {"problem": args.problem, "repeat": args.repeat, "python_api_s": api, "cli_s": cli,
           "python_api_median_s": statistics.median(api), "cli_median_s": statistics.median(cli),
           "ratio_api_over_cli": statistics.median(api) / statistics.median(cli),
           "blas_env": {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
    print(f"median: python API {res['python_api_median_s']:.2f} s, gpff {res['cli_median_s']:.2f} s, "
          f"ratio {res['ratio_api_over_cli']:.2f} (target ≤ 1.2)")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
