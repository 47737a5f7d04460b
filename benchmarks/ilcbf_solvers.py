"""Benchmark: cost and accuracy of one ILCBF update per solver, N = 10³ … 10⁶.

    python benchmarks/ilcbf_solvers.py [--quick] [--json FILE] [--repeats R]

For every trial length N, the one-axis mass–damper of ``problems/mass_damper`` runs a periodic
back-and-forth reference tiled to N samples (periodic references give exactly duplicated force
rows: the hard case for constraint generation). For each solver the same sequence of ILCBF
updates (e_j, θ_j) is solved, unconstrained and with an active force limit (80 % of the peak
force the unconstrained optimum needs); the median wall time of an update is reported.

Accuracy is measured against an independent high-accuracy reference:
- unconstrained: a QR least-squares solve (numpy ``lstsq``) of the stacked weighted system;
- force-limited (nθ = 2): the exact minimiser over the feasible polygon, whose non-redundant
  rows are the vertices of the convex hull of ±Ψ_k/f_max (qhull), minimised edge by edge.

The baseline "one pass that forms Φᵀe" is timed side by side in the same run (the best
layout: a C-contiguous (nθ, N) array times e). For scale, handing all N force rows to
cvxpy+OSQP (``cvxpy-osqp-all-rows``) is run for N ≤ 10⁴.

Writes ``{"cases": [{"N", "constrained", "solver", "seconds_per_update", "theta_rel_dev",
"max_force_violation", ...}], "baseline": [...], "machine": ...}`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial  # noqa: E402
from gpff_opt.plant.controllers import pid_lowpass  # noqa: E402
from gpff_opt.plant.lti import mass_damper  # noqa: E402
from gpff_opt.reference.basis import acceleration, velocity  # noqa: E402
from gpff_opt.reference.trajectory import back_and_forth  # noqa: E402
from gpff_opt.tuning import ILCBFProblem, Status, available_solvers, get_solver  # noqa: E402
from gpff_opt.tuning.ilcbf import filter_basis  # noqa: E402
from problems.oracles import qp2d_over_polygon  # noqa: E402

TS = 1e-4
M_TRUE, D_TRUE, M_NOM, D_NOM = 2.0, 10.0, 2.4, 7.0


def build(N: int, seed: int = 0):
    period = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.005)
    reps = max(1, N // period.n_samples)
    r = np.tile(period.r[:, 0], reps)[:N]
    r = np.concatenate([r, np.zeros(N - r.shape[0])])  # whole moves, then rest at the start
    C = pid_lowpass(100.0, M_NOM, TS)
    machine = LinearTrial(ClosedLoop(mass_damper(M_TRUE, D_TRUE, TS), C), r, noise_std=1e-8, seed=seed)
    nominal = ClosedLoop(mass_damper(M_NOM, D_NOM, TS), C)
    basis = velocity(0) + acceleration(0)
    psi = basis.evaluate(r[:, None], TS)
    phi = filter_basis(nominal, psi)
    return machine, psi, phi


def update_sequence(machine, psi, phi, n: int):
    """(e_j, θ_j) of n successive trials of unconstrained ILCBF (closed form)."""
    prob = ILCBFProblem(psi, phi)
    theta = np.zeros(psi.n_theta)
    seq = []
    for _ in range(n):
        e = machine(psi.force(theta)).e
        seq.append((e, theta.copy()))
        theta = prob.closed_form(e, theta)
    return seq


def reference_unconstrained(phi, e, theta_j):
    A = phi.reshape(-1, phi.shape[2])
    c = e.reshape(-1) + A @ theta_j  # W_e = 1, W_f = W_Δf = 0: min ‖c − Aθ‖
    return np.linalg.lstsq(A, c, rcond=None)[0]


def reference_force_limited(phi, psi, e, theta_j, fmax):
    """The exact force-limited update: ½θᵀPθ + qᵀθ over the polygon |Ψθ| ≤ f_max (qhull)."""
    A = phi.reshape(-1, phi.shape[2])
    c = e.reshape(-1) + A @ theta_j
    pts = np.vstack([psi.values, -psi.values])
    return qp2d_over_polygon(2 * A.T @ A, -2 * A.T @ c, pts, np.full(pts.shape[0], float(fmax)))


def rel_dev(theta, ref) -> float:
    """‖θ − θ_ref‖₂ / ‖θ_ref‖₂."""
    return float(np.linalg.norm(np.asarray(theta) - ref) / np.linalg.norm(ref))


def time_solver(prob, seq, solver_name):
    slv = get_solver(solver_name)
    times, res = [], None
    for e, th in seq:
        t0 = time.perf_counter()
        res = prob.solve(e, th, solver=slv)
        times.append(time.perf_counter() - t0)
        if res.status is not Status.OPTIMAL:
            return None, res
    return float(np.median(times[1:] if len(times) > 1 else times)), res


def all_rows_cvxpy(psi, phi, e, theta_j, fmax):
    import cvxpy as cp

    A = phi.reshape(-1, phi.shape[2])
    c = e.reshape(-1) + A @ theta_j
    th = cp.Variable(psi.n_theta)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(c - A @ th)), [cp.abs(psi.values @ th) <= fmax])
    t0 = time.perf_counter()
    prob.solve(solver="OSQP")
    return time.perf_counter() - t0, np.asarray(th.value), prob.status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N up to 1e5 only")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--repeats", type=int, default=5, help="updates timed per solver and N (median)")
    args = ap.parse_args(argv)
    sizes = [1_000, 10_000, 100_000] + ([] if args.quick else [1_000_000])
    solvers = available_solvers()
    cases, baseline = [], []
    for N in sizes:
        machine, psi, phi = build(N)
        seq = update_sequence(machine, psi, phi, args.repeats)
        e_last, th_last = seq[-1]
        # baseline: one pass forming Φᵀe (best layout), timed in this run
        phi_t = np.ascontiguousarray(phi.reshape(-1, phi.shape[2]).T)
        tb = []
        for _ in range(max(5, args.repeats)):
            t0 = time.perf_counter()
            phi_t @ e_last.reshape(-1)
            tb.append(time.perf_counter() - t0)
        t_pass = float(np.median(tb))
        baseline.append({"N": N, "seconds_phiT_e": t_pass})
        ref_u = reference_unconstrained(phi, e_last, th_last)
        prob_u = ILCBFProblem(psi, phi)
        theta_u = prob_u.closed_form(e_last, th_last)
        fmax = 0.8 * float(np.max(np.abs(psi.force(theta_u))))
        prob_c = ILCBFProblem(psi, phi, force_limit=fmax)
        ref_c = reference_force_limited(phi, psi, e_last, th_last, fmax)
        for constrained, prob, ref in ((False, prob_u, ref_u), (True, prob_c, ref_c)):
            for name in solvers:
                if constrained and not get_solver(name).SUPPORTS_CONSTRAINTS:
                    continue
                prob._warm.clear()
                sec, res = time_solver(prob, seq, name)
                case = {"N": N, "constrained": constrained, "solver": name,
                        "seconds_per_update": sec, "status": res.status.value,
                        "theta_rel_dev": None if res.theta is None else rel_dev(res.theta, ref),
                        "max_force_violation": None if res.theta is None else float(max(res.max_force_violation, 0.0)),
                        "constraint_rounds": res.constraint_rounds,
                        "ratio_to_phiT_e": None if sec is None else sec / t_pass}
                cases.append(case)
                nan = float("nan")
                print(f"N={N:>8d} {'limit' if constrained else 'free ':5s} {name:15s} "
                      f"{(sec or nan) * 1e3:9.3f} ms  dev {case['theta_rel_dev'] or nan:.1e}  "
                      f"viol {case['max_force_violation'] or 0.0:.1e}  ({case['ratio_to_phiT_e'] or nan:.1f}× Φᵀe)"
                      f"  {res.status.value}", flush=True)
            if constrained and N <= 10_000:
                sec, th, st = all_rows_cvxpy(psi, phi, e_last, th_last, fmax)
                viol = float(max(np.max((np.abs(psi.force(th)) - fmax) / fmax), 0.0)) if th is not None else None
                cases.append({"N": N, "constrained": True, "solver": "cvxpy-osqp-all-rows",
                              "seconds_per_update": sec, "status": st,
                              "theta_rel_dev": rel_dev(th, ref),
                              "max_force_violation": viol, "constraint_rounds": 1,
                              "ratio_to_phiT_e": sec / t_pass})
                print(f"N={N:>8d} limit cvxpy-osqp-all-rows {sec * 1e3:9.3f} ms  dev {cases[-1]['theta_rel_dev']:.1e}",
                      flush=True)
    out = {"cases": cases, "baseline": baseline,
           "machine": {"python": platform.python_version(), "processor": platform.processor(),
                       "cpus": os.cpu_count()}, "quick": args.quick}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    print()
    print("| N | constrained | solver | ms / update | × Φᵀe pass | θ rel. dev. | max force viol. |")
    print("|---|---|---|---|---|---|---|")
    def fmt(v, spec):
        return "—" if v is None else format(v, spec)

    for c in cases:
        sec = c["seconds_per_update"]
        print(f"| {c['N']:.0e} | {'yes' if c['constrained'] else 'no'} | {c['solver']} | "
              f"{fmt(None if sec is None else sec * 1e3, '.3f')} | {fmt(c['ratio_to_phiT_e'], '.1f')} | "
              f"{fmt(c['theta_rel_dev'], '.1e')} | {fmt(c['max_force_violation'], '.1e')} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
