"""Benchmark: GP hyperparameter fitters on the same data, kernel and bounds.

Compares CasADi+IPOPT (one start and multi-start), scipy L-BFGS-B (multi-start, analytic
gradient), scikit-learn's GaussianProcessRegressor (0 and 10 restarts) and, where installed,
GPy, on one- and two-dimensional data from 4 to 400 training positions, a periodic ripple
(magnet pitch) dataset and a dataset with repeated observations per position (the paper
uses trials 13–20 of every training position).

Every fitter's final hyperparameters are scored with one log marginal likelihood
(``gpff_opt``'s, which equals scikit-learn's on the same data — checked for every sklearn
case); ``worse_than_best`` is the gap to the best LML found by any fitter on that dataset.
``seconds`` is the wall time of one fit with BLAS limited to one thread, CasADi solvers
built from scratch (the build is included); ``seconds_warm`` is a re-fit with new data of
the same size (the NLP is cached: the case of one GP per feedforward parameter). Each time
is the fastest of ``--repeat`` runs (the machine may be shared).

CasADi+IPOPT runs twice with the same 9 starts: every start (``n_agree=None``), and the
library default ``n_agree=3`` (the multi-start stops once 3 starts reached the best LML);
the summary (≤ ½ of scikit-learn-10's time, LML ≥ scikit-learn-10's) is for the default.

Usage::

    python benchmarks/gp_fitters.py --quick --json gp.json     # ≲ 1 minute
    python benchmarks/gp_fitters.py --json gp_full.json        # sizes up to 400
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpff_opt.gp import (  # noqa: E402
    ConstantKernel,
    GaussianProcess,
    LocallyPeriodic,
    SquaredExponential,
)
from gpff_opt.gp.fitters import casadi_ipopt  # noqa: E402

NOISE_BOUNDS = (1e-8, 1e1)
AMP_BOUNDS = (1e-3, 1e3)
LS_BOUNDS = (1e-3, 1e2)
N_RESTARTS_MULTI = 8
SKLEARN_RESTARTS = 10
N_AGREE = 3  # the library default (GaussianProcess(n_agree=3)): stop once 3 starts reached the best LML
DEFAULT_ROW = f"casadi-ipopt (≤ {N_RESTARTS_MULTI + 1} starts, n_agree={N_AGREE})"


@dataclass
class Dataset:
    name: str
    X: np.ndarray  # (N, n_pos)
    y: np.ndarray  # (N,), standardised
    kind: str  # "se1", "se2", "lp"
    n_train: int  # distinct positions


def _standardise(y):
    return (y - y.mean()) / y.std()


def make_datasets(quick: bool, seed: int = 0) -> list[Dataset]:
    rng = np.random.default_rng(seed)
    out = []
    sizes_1d = [4, 10, 25, 60] if quick else [4, 10, 25, 50, 100, 200, 400]
    for n in sizes_1d:
        x = np.sort(rng.uniform(0.0, 1.0, n))
        f = 1.0 + 0.3 * np.sin(3.0 * x) + 0.2 * x
        y = f + 0.03 * rng.standard_normal(n)
        out.append(Dataset(f"1d-smooth-{n}", x[:, None], _standardise(y), "se1", n))
    sizes_2d = [9, 25, 64] if quick else [9, 25, 64, 144, 400]
    for n in sizes_2d:
        X = rng.uniform(0.0, 1.0, (n, 2))
        f = np.sin(3.0 * X[:, 0]) * np.cos(2.0 * X[:, 1]) + 0.5 * X[:, 0]
        y = f + 0.03 * rng.standard_normal(n)
        out.append(Dataset(f"2d-smooth-{n}", X, _standardise(y), "se2", n))
    sizes_lp = [40] if quick else [40, 100, 200]
    pitch = 0.1  # magnet pitch; ≥ 3 samples per period in every size
    for n in sizes_lp:
        x = np.sort(rng.uniform(0.0, 1.0, n))
        f = 2.0 + 0.05 * np.sin(2 * np.pi * x / pitch) * (1.0 + 0.5 * x)
        y = f + 0.01 * rng.standard_normal(n)
        out.append(Dataset(f"1d-ripple-{n}", x[:, None], _standardise(y), "lp", n))
    n_pos, n_rep = (12, 8) if quick else (25, 8)
    x = np.sort(rng.uniform(0.0, 1.0, n_pos))
    f = 1.0 + 0.3 * np.sin(3.0 * x)
    Xr = np.repeat(x, n_rep)
    y = np.repeat(f, n_rep) + 0.05 * rng.standard_normal(n_pos * n_rep)
    out.append(Dataset(f"1d-repeated-{n_pos}x{n_rep}", Xr[:, None], _standardise(y), "se1", n_pos))
    return out


def our_kernel(kind):
    if kind == "se1":
        return ConstantKernel(1.0, AMP_BOUNDS) * SquaredExponential(0.3, LS_BOUNDS)
    if kind == "se2":
        return ConstantKernel(1.0, AMP_BOUNDS) * SquaredExponential([0.3, 0.3], LS_BOUNDS)
    if kind == "lp":
        return ConstantKernel(1.0, AMP_BOUNDS) * LocallyPeriodic(
            1.0, 0.3, 1.0, length_scale_bounds=(1e-2, 1e2), period_bounds=(0.03, 1.0),
            decay_length_scale_bounds=(1e-2, 1e2))
    raise ValueError(kind)


def sklearn_kernel(kind):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, ExpSineSquared, WhiteKernel

    white = WhiteKernel(1e-2, NOISE_BOUNDS)
    if kind == "se1":
        return C(1.0, AMP_BOUNDS) * RBF(0.3, LS_BOUNDS) + white
    if kind == "se2":
        return C(1.0, AMP_BOUNDS) * RBF([0.3, 0.3], LS_BOUNDS) + white
    if kind == "lp":
        return C(1.0, AMP_BOUNDS) * (ExpSineSquared(1.0, 0.3, (1e-2, 1e2), (0.03, 1.0)) * RBF(1.0, (1e-2, 1e2))) + white
    raise ValueError(kind)


def _gp(kind, fitter, n_restarts, **kw):
    return GaussianProcess(our_kernel(kind), noise_variance=1e-2, noise_variance_bounds=NOISE_BOUNDS,
                           fitter=fitter, n_restarts=n_restarts, normalize_y=False, seed=0, **kw)


def run_ours(ds, fitter, n_restarts, warm_y, repeat, n_agree=None):
    secs, warm = [], []
    for _ in range(repeat):
        casadi_ipopt.clear_cache()
        t0 = time.perf_counter()
        gp = _gp(ds.kind, fitter, n_restarts, n_agree=n_agree).fit(ds.X, ds.y)
        secs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _gp(ds.kind, fitter, n_restarts, n_agree=n_agree).fit(ds.X, warm_y)
        warm.append(time.perf_counter() - t0)
    return gp.theta_, min(secs), min(warm), gp.fit_result_.status, gp.fit_result_.n_starts


def run_warm_refit(ds, fitter, n_restarts, repeat, n_agree=None):
    """Refit with ``warm_start=True`` after one position is added (the design loop's case).

    The GP is first fitted (cold, multi-start) without the last distinct position; the timed
    refit on all positions starts once from those hyperparameters. Returns the fastest time
    and the LML the refit reaches (to compare with the cold fit on all positions)."""
    last = np.unique(ds.X, axis=0)[-1]
    keep = ~np.all(ds.X == last, axis=1)
    secs = []
    for _ in range(repeat):
        gp = _gp(ds.kind, fitter, n_restarts, warm_start=True, n_agree=n_agree).fit(ds.X[keep], ds.y[keep])
        t0 = time.perf_counter()
        gp.fit(ds.X, ds.y)
        secs.append(time.perf_counter() - t0)
    return min(secs), gp.theta_


def run_sklearn(ds, n_restarts, repeat):
    from sklearn.gaussian_process import GaussianProcessRegressor

    secs = []
    for _ in range(repeat):
        g = GaussianProcessRegressor(sklearn_kernel(ds.kind), alpha=0.0, n_restarts_optimizer=n_restarts,
                                     normalize_y=False, random_state=0)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ConvergenceWarning at bounds
            g.fit(ds.X, ds.y)
        secs.append(time.perf_counter() - t0)
    return g.kernel_.theta, min(secs), g.log_marginal_likelihood_value_


def run_gpy(ds, n_restarts):  # pragma: no cover - optional
    import GPy

    d = ds.X.shape[1]
    if ds.kind == "lp":
        return None
    k = GPy.kern.RBF(d, ARD=d > 1)
    m = GPy.models.GPRegression(ds.X, ds.y[:, None], k)
    t0 = time.perf_counter()
    m.optimize_restarts(num_restarts=n_restarts + 1, verbose=False)
    secs = time.perf_counter() - t0
    return float(m.log_likelihood()), secs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (≲ 1 minute)")
    ap.add_argument("--json", type=Path, help="write the cases to this JSON file")
    ap.add_argument("--repeat", type=int, default=None,
                    help="time every fit this many times and keep the fastest (default 3 with --quick, else 2)")
    args = ap.parse_args(argv)
    repeat = args.repeat or (3 if args.quick else 2)

    limiter = contextlib.nullcontext()
    if importlib.util.find_spec("threadpoolctl") is not None:
        from threadpoolctl import threadpool_limits

        limiter = threadpool_limits(1)  # many small fits: one BLAS thread is faster and fair
    have_sklearn = importlib.util.find_spec("sklearn") is not None
    have_gpy = importlib.util.find_spec("GPy") is not None
    cases = []
    t_all = time.perf_counter()
    with limiter:
        # one untimed fit to load IPOPT and the imports
        _gp("se1", "casadi-ipopt", 0).fit(np.linspace(0, 1, 5), np.sin(np.linspace(0, 1, 5)))
        for ds in make_datasets(args.quick):
            rng = np.random.default_rng(1)
            warm_y = ds.y + 0.1 * rng.standard_normal(ds.y.size)
            ref = _gp(ds.kind, None, 0).fit(ds.X, ds.y)  # LML evaluator on these data

            def score(theta):
                return float(ref.log_marginal_likelihood(np.asarray(theta, float)))

            rows = []
            for label, fitter, nr, agree in [
                ("casadi-ipopt (1 start)", "casadi-ipopt", 0, None),
                (f"casadi-ipopt ({N_RESTARTS_MULTI + 1} starts)", "casadi-ipopt", N_RESTARTS_MULTI, None),
                (DEFAULT_ROW, "casadi-ipopt", N_RESTARTS_MULTI, N_AGREE),
                (f"scipy-lbfgsb ({N_RESTARTS_MULTI + 1} starts)", "scipy-lbfgsb", N_RESTARTS_MULTI, None),
            ]:
                try:
                    th, secs, warm, status, n_run = run_ours(ds, fitter, nr, warm_y, repeat, agree)
                    row = dict(fitter=label, lml=score(th), seconds=secs, seconds_warm=warm, status=status,
                               n_starts_run=n_run)
                    if label == DEFAULT_ROW:
                        row["seconds_refit"], th_r = run_warm_refit(ds, fitter, nr, repeat, agree)
                        row["refit_lml_gap"] = float(row["lml"] - score(th_r))
                    rows.append(row)
                except Exception as exc:  # a failed fit is a result, not a crash
                    rows.append(dict(fitter=label, lml=float("-inf"), seconds=float("nan"), status=f"error: {exc}"))
            if have_sklearn:
                for nr in (0, SKLEARN_RESTARTS):
                    th, secs, own = run_sklearn(ds, nr, repeat)
                    lml = score(th)
                    if abs(lml - own) > 1e-6 * max(1.0, abs(own)):
                        print(f"warning: {ds.name}: sklearn LML {own} differs from ours {lml}", file=sys.stderr)
                    rows.append(dict(fitter=f"sklearn ({nr} restarts)", lml=lml, seconds=secs, status="n/a"))
            if have_gpy:  # pragma: no cover
                out = run_gpy(ds, N_RESTARTS_MULTI)
                if out is not None:
                    rows.append(dict(fitter="GPy", lml=out[0], seconds=out[1], status="n/a (own LML)"))
            best = max(r["lml"] for r in rows)
            for r in rows:
                r.update(dataset=ds.name, n_train=int(ds.n_train), n_obs=int(ds.y.size),
                         worse_than_best=float(best - r["lml"]))
                cases.append(r)
            print(f"  {ds.name}: done", file=sys.stderr)
    total = time.perf_counter() - t_all

    # ---------------------------------------------------------------- report
    datasets = list(dict.fromkeys(c["dataset"] for c in cases))
    multi = DEFAULT_ROW  # the library default: what a user gets
    sk10 = f"sklearn ({SKLEARN_RESTARTS} restarts)"
    print("\n| dataset | l | fitter | starts run | LML | worse than best | seconds | seconds (warm) | "
          "refit +1 position (warm_start) | refit LML gap |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for c in cases:
        warm = f"{c['seconds_warm']:.3f}" if "seconds_warm" in c else ""
        refit = f"{c['seconds_refit']:.3f}" if "seconds_refit" in c else ""
        gap = f"{c['refit_lml_gap']:.1e}" if "refit_lml_gap" in c else ""
        print(f"| {c['dataset']} | {c['n_train']} | {c['fitter']} | {c.get('n_starts_run', '')} | {c['lml']:.6f} | "
              f"{c['worse_than_best']:.1e} | {c['seconds']:.3f} | {warm} | {refit} | {gap} |")
    print("\n| dataset | l | default cold (s) | sklearn-10 (s) | default / sklearn-10 | LML default − sklearn-10 |")
    print("|---|---:|---:|---:|---:|---:|")
    for d in datasets:
        cs = {c["fitter"]: c for c in cases if c["dataset"] == d}
        if sk10 in cs:
            m, k = cs[multi], cs[sk10]
            print(f"| {d} | {m['n_train']} | {m['seconds']:.3f} | {k['seconds']:.3f} | {m['seconds'] / k['seconds']:.2f} "
                  f"| {m['lml'] - k['lml']:+.1e} |")
    n_best = n_faster = n_half = n_refit = n_geq = 0
    for d in datasets:
        cs = {c["fitter"]: c for c in cases if c["dataset"] == d}
        m = cs[multi]
        tol = 1e-6 * max(1.0, abs(m["lml"]))
        n_best += m["worse_than_best"] <= tol
        if sk10 in cs:
            n_faster += m["seconds"] < cs[sk10]["seconds"]
            n_half += m["seconds"] <= 0.5 * cs[sk10]["seconds"]
            n_geq += m["lml"] >= cs[sk10]["lml"] - 1e-8 * max(1.0, abs(cs[sk10]["lml"]))
        n_refit += m.get("seconds_refit", np.inf) <= 0.2 * m["seconds"]
    print(f"\n{multi}: best LML (within 1e-6 relative) on {n_best}/{len(datasets)} datasets; "
          f"LML ≥ {sk10}'s on {n_geq}/{len(datasets)}; "
          f"faster than {sk10} on {n_faster}/{len(datasets)}, at most half its time on {n_half}/{len(datasets)} "
          f"(cold, build included); warm refit after one added position ≤ 20 % of the cold fit on "
          f"{n_refit}/{len(datasets)}; total {total:.1f} s")
    if not have_gpy:
        print("GPy: not installed, skipped")
    if args.json:
        args.json.write_text(json.dumps({"cases": cases, "quick": bool(args.quick), "repeat": repeat,
                                         "total_seconds": total}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
