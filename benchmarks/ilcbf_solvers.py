"""ILCBF update per solver: the solver's own (raw) accuracy before gpff_opt's polish, the polished
accuracy, success rates, time per update and a shifted-geometric-mean ranking.

Two problem sets
----------------
1. *Project problems* (``gpff_opt.plant``): mass–damper axes with PID + low-pass, a periodic
   back-and-forth reference tiled to N samples (exactly repeated force rows), nominal model
   20–30 % off. Bases of 1, 2 or 4 axes × {velocity, acceleration} (nθ = 2, 4, 8) and
   × {velocity, acceleration, jerk, snap} (nθ = 4, 8, 16); force limit 70 % of the peak the
   unconstrained optimum needs (active). A learning run of ``--trials`` updates per solver and N,
   with and without screening of the force rows (``ILCBFProblem(screening=...)``, ``--screening``),
   repeated ``--repeat`` times from scratch (new learner, new solver set-up; the trials are
   deterministic): per trial the fastest repetition, then the median and worst time per update
   over the trials (the worst/median ratio is the latency target, ≤ 3; trial 1 is the cold one),
   BLAS on one thread while timed; with the set-up (filtering Φ by block) timed and its memory
   measured (tracemalloc peak, and the blocks' bytes against the dense (N, n_outputs, nθ) array).
2. *Random ILCBF QPs*, generated here independently of the library's plant code: 1–4 decoupled
   axes, each a random mass–damper (m ∈ [0.5, 5] kg, d ∈ [1, 20] N·s/m) with a random PD loop
   (bandwidth 20–80 Hz), filtered by ``scipy.signal.lfilter``; a random reference per axis (a sum of
   2–4 smooth point-to-point moves, random strokes, durations and dwells); a random basis per axis
   (2–4 of velocity, acceleration, jerk, snap, sign(v)·tanh) so nθ = 2 … 16; a random error e_j
   from a random "true" machine 5–30 % off; force limit U(0.5, 0.9) × the unconstrained peak on
   every axis (active) and one θ bound per case at U(0.3, 0.8) × its unconstrained value (active).

Reference (KKT-certified, independent of gpff_opt)
---------------------------------------------------
The full QP min ‖W^½(e + Φθ_j − Φθ)‖² s.t. |Ψθ| ≤ f_max on every sample and the θ bounds, formed
here in numpy (Φ by lfilter / by the plant's own filter for set 1) with *all* rows (identical rows
of periodic references merged — they are the same constraint), columns scaled to a unit-diagonal
Hessian, solved by Clarabel (interior point, tolerances 1e-12) via cvxpy, then refined on
Clarabel's active set (the equality-constrained KKT system, least squares — an interior point
stays ~1e-9 inside its active rows) and *certified*: the KKT residuals of the refined point on the
full problem (stationarity, feasibility on all N samples and bounds, complementarity, multiplier
signs) are computed in numpy and reported (``ref_kkt``, ≤ 1e-11); a case whose refinement does
not pass (degenerate active sets) is dropped from the statistics and counted. For nθ = 2
(set 1) the exact polygon minimiser (``problems.oracles.qp2d_over_polygon``, qhull) is used.

Measures (per solver)
---------------------
- raw θ error: ‖θ_raw − θ_ref‖/‖θ_ref‖ of the solver's own answer (``TuningResult.raw.theta``,
  last constraint-generation round) and its raw force violation on all N samples;
- polished θ error: the same for the θ gpff_opt returns;
- success at 1e-6 / 1e-9 raw (qpbenchmark-style, on the solver's own answer): the solver claimed
  a solution, the update succeeded, and the raw KKT residuals (stationarity with the solver's
  multipliers, row violation, dual feasibility, complementarity — scaled QP of the last round),
  the raw force violation on all N samples and the raw bound violation are all ≤ tol;
- objective gap (J(θ) − J(θ_ref))/|J(θ_ref)| of the raw and the polished θ (well conditioned where
  θ errors are not: a flat direction of criterion (9) makes ‖θ − θ_ref‖ large at equal cost);
- time per update: wall time of ``ILCBFProblem.solve`` (whole update: Φᵀe pass, rounds, polish,
  checks), median; for the learning runs also the worst update and worst/median, in wall time
  and in CPU time (``time.process_time``: on a shared machine the wall-clock worst is set by
  preemption);
- ranking: shifted geometric mean of the per-case update time in ms with shift 10 ms (the shift
  qpbenchmark uses; its times are in seconds — here ms, since updates take ms), a case the solver
  fails at the accuracy level counting as the time limit ``--time-limit`` (1 s); normalised by the
  best solver (1.0 = fastest).

``--quick``: N ≤ 10⁴ on set 1 and 12 random cases at N = 10³. Writes ``--json`` and prints
Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy.signal as ss
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial  # noqa: E402
from gpff_opt.plant.controllers import pid_lowpass  # noqa: E402
from gpff_opt.plant.lti import mass_damper  # noqa: E402
from gpff_opt.reference.basis import BasisMatrix, acceleration, jerk, snap, velocity  # noqa: E402
from gpff_opt.reference.trajectory import back_and_forth  # noqa: E402
from gpff_opt.tuning import (  # noqa: E402
    ILCBF, ILCBFProblem, FilteredBasis, available_solvers, filter_basis_blocks, get_solver)
from problems.oracles import qp2d_over_polygon  # noqa: E402

TS = 1e-4
TERMS = {"va": (velocity, acceleration), "vajs": (velocity, acceleration, jerk, snap)}


# ============================================================== independent reference
def reference_qp(phi_blocks, psi_vals, col_input, e, theta_j, fmax, lower, upper, we=None):
    """KKT-certified optimum of the full ILCBF QP (all N force rows), independent of gpff_opt.

    Columns scaled to a unit-diagonal Hessian; every constraint written Cx ≤ d (force rows ±Ψ_k/f_max
    with identical rows merged, θ bounds); solved by Clarabel (interior point, tolerances 1e-12) via
    cvxpy, then refined on Clarabel's active set (multiplier > 1e-9·max): the equality-constrained
    KKT system solved by least squares, accepted only if feasible on all rows and every multiplier
    ≥ 0 (an interior-point answer stays ~1e-9 inside the active rows). The certificate is the
    largest KKT residual of the returned point: stationarity ‖Hx − g + Cᵀλ‖∞/(1 + ‖g‖∞), violation
    of all N force rows and the bounds, complementarity max λ_i·|d_i − C_i x|, negative multipliers.

    phi_blocks: dense Φ (N, n_out, nθ); psi_vals (N, nθ); col_input (nθ,); e (N, n_out).
    Returns (θ_ref, certificate, J) with J(θ) = ½θᵀHθ − gᵀθ (criterion (9) up to a constant); the
    certificate is inf when no refinement passed (the case is then left out of the statistics).
    """
    import cvxpy as cp

    N, n_out, nth = phi_blocks.shape
    A = phi_blocks.reshape(N * n_out, nth)
    w = np.ones(N * n_out) if we is None else np.broadcast_to(we, (N, n_out)).reshape(-1)
    c = e.reshape(-1) + A @ theta_j
    H = A.T @ (w[:, None] * A)
    g = A.T @ (w * c)
    s = np.sqrt(np.diag(H))
    Hs = 0.5 * (H + H.T) / np.outer(s, s)
    gs = g / s
    rows = []
    for i in range(len(fmax)):
        cols = np.flatnonzero(col_input == i)
        if not np.isfinite(fmax[i]) or not cols.size:
            continue
        R = np.zeros((N, nth))
        R[:, cols] = psi_vals[:, cols] / s[cols] / fmax[i]
        Ru = np.unique(R, axis=0)
        Ru = Ru[np.any(Ru != 0, axis=1)]
        rows += [Ru, -Ru]
    d_parts = [np.ones(r.shape[0]) for r in rows]
    for k in range(nth):
        if np.isfinite(upper[k]):
            rows.append(np.eye(nth)[k:k + 1])
            d_parts.append(np.array([upper[k] * s[k]]))
        if np.isfinite(lower[k]):
            rows.append(-np.eye(nth)[k:k + 1])
            d_parts.append(np.array([-lower[k] * s[k]]))
    Cm = np.vstack(rows) if rows else np.zeros((0, nth))
    dv = np.concatenate(d_parts) if d_parts else np.zeros(0)
    x = cp.Variable(nth)
    L = np.linalg.cholesky(Hs)
    cons = [Cm @ x <= dv] if Cm.shape[0] else []
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(L.T @ x) - gs @ x), cons)
    try:
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, max_iter=400)
    except cp.error.SolverError:
        return None, np.inf, None
    if x.value is None:
        return None, np.inf, None
    xv = np.asarray(x.value, float)
    lam = np.asarray(cons[0].dual_value, float) if cons else np.zeros(0)

    def certificate(xx, ll):
        stat = np.max(np.abs(Hs @ xx - gs + Cm.T @ ll)) / (1 + np.max(np.abs(gs)))
        viol = max(float(np.max(Cm @ xx - dv, initial=0.0)), 0.0)
        comp = float(np.max(np.abs(ll * (dv - Cm @ xx)), initial=0.0))
        neg = float(-min(np.min(ll, initial=0.0), 0.0))
        return float(max(stat, viol, comp, neg))

    def obj(xx):
        return float(0.5 * xx @ Hs @ xx - gs @ xx)

    # Clarabel's point, or the refined point of lowest objective among those whose certificate
    # (now including exact complementarity on the active rows) is ≤ 1e-11
    best_x, best_c, refined = xv, certificate(xv, lam), False
    if lam.size:
        slack = dv - Cm @ xv
        cands = []
        for thr in (1e-9, 1e-7, 1e-5, 1e-3):
            for stol in (1e-6, 1e-8):
                act = np.flatnonzero((lam > thr * max(lam.max(), 1e-300)) & (slack <= stol))
                K = np.block([[Hs, Cm[act].T], [Cm[act], np.zeros((act.size, act.size))]])
                sol = np.linalg.lstsq(K, np.concatenate([gs, dv[act]]), rcond=None)[0]
                lr = np.zeros_like(lam)
                lr[act] = sol[nth:]
                cr = certificate(sol[:nth], lr)
                if cr <= 1e-11:
                    cands.append((obj(sol[:nth]), sol[:nth], cr))
        if cands:
            _, best_x, best_c = min(cands, key=lambda t: t[0])
            refined = True
    if not refined:  # Clarabel's interior point only: ~1e-9 inside the active rows, not certified
        best_c = np.inf
    theta = best_x / s
    return theta, best_c, (lambda th: float(0.5 * th @ H @ th - g @ th))


def gap(J, theta, ref) -> float:
    """(J(θ) − J(θ_ref)) / |J(θ_ref)|: ≥ 0 for a feasible θ (up to the reference's accuracy)."""
    return (J(np.asarray(theta)) - J(ref)) / abs(J(ref))


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b))


def shifted_gmean(times_ms, shift=10.0) -> float:
    t = np.asarray(times_ms, float)
    return float(np.exp(np.mean(np.log(t + shift))) - shift)


# ============================================================== set 1: project problems
def build_project(N: int, n_axes: int, terms: str):
    period = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.005)
    reps = max(1, N // period.n_samples)
    r1 = np.tile(period.r[:, 0], reps)[:N]
    r1 = np.concatenate([r1, np.zeros(N - r1.shape[0])])
    r = np.column_stack([np.roll(r1, 37 * a) * (1 + 0.1 * a) for a in range(n_axes)])
    C = pid_lowpass(100.0, 2.4, TS)
    machine = LinearTrial(ClosedLoop([mass_damper(2.0 + 0.3 * a, 10.0, TS) for a in range(n_axes)], C), r,
                          noise_std=1e-8, seed=0)
    nominal = ClosedLoop([mass_damper(2.4 + 0.3 * a, 7.0, TS) for a in range(n_axes)], C)
    fns = TERMS[terms]
    basis = None
    for a in range(n_axes):
        for fn in fns:
            basis = fn(a) if basis is None else basis + fn(a)
    return machine, nominal, basis.evaluate(r, TS)


def project_cases(sizes, configs, solvers, n_trials, do_ref, repeat=3, screenings=(True, False)):
    rows, latency = [], []
    for N in sizes:
        for n_axes, terms in configs:
            machine, nominal, psi = build_project(N, n_axes, terms)
            nth = psi.n_theta
            tracemalloc.start()
            t0 = time.perf_counter()
            fb = filter_basis_blocks(nominal, psi)
            prob0 = ILCBFProblem(psi, fb)
            t_setup = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            dense_bytes = N * fb.n_outputs * nth * 8
            theta0 = np.zeros(nth)
            e0 = machine(psi.force(theta0)).e
            th_u = prob0.closed_form(e0, theta0)
            fmax = 0.7 * np.max(np.abs(psi.force(th_u)), axis=0)
            probs = {sc: ILCBFProblem(psi, fb, force_limit=fmax, screening=sc) for sc in screenings}
            # reference for the first update (θ_j = 0, e_0)
            ref, cert, J = None, np.nan, None
            if do_ref and (nth == 2 or N <= 100_000):
                if nth == 2:
                    A = fb.dense().reshape(-1, 2)
                    G = np.vstack([psi.values, -psi.values])
                    ref = qp2d_over_polygon(2 * A.T @ A, -2 * A.T @ e0.reshape(-1), G, np.full(G.shape[0], fmax[0]))
                    cert = 0.0
                    J = (lambda th, A=A, e=e0.reshape(-1): float(0.5 * th @ (A.T @ A) @ th - (A.T @ e) @ th))
                else:
                    ref, cert, J = reference_qp(fb.dense(), psi.values, psi.column_input, e0, theta0, fmax,
                                             np.full(nth, -np.inf), np.full(nth, np.inf))
            base = {"set": "project", "N": N, "axes": n_axes, "terms": terms, "n_theta": nth,
                    "setup_s": t_setup, "setup_peak_bytes": peak, "blocks_bytes": fb.nbytes,
                    "dense_bytes": dense_bytes, "ref_kkt": cert}
            for name, sc in [(n, sc) for n in solvers for sc in screenings]:
                if not get_solver(name).SUPPORTS_CONSTRAINTS:
                    continue
                prob = probs[sc]
                # the learning run `repeat` times from scratch (new learner, new solver set-up; the
                # trials are deterministic, so every repetition sees the same θ_j, e_j); per trial
                # the fastest repetition: on a shared machine single runs are dominated by preemption
                wall = np.full((repeat, n_trials), np.nan)
                cpu = np.full((repeat, n_trials), np.nan)
                statuses, rounds, screened, first, ok = [], [], [], None, True
                for rp in range(repeat):
                    tuner = ILCBF(prob, solver=get_solver(name))
                    for j in range(n_trials):
                        rec = machine(psi.force(tuner.theta), theta=tuner.theta)
                        with threadpool_limits(1):  # BLAS threads only spin on this nθ-sized work
                            t0, c0 = time.perf_counter(), time.process_time()
                            try:
                                res = tuner.update(rec)
                            except Exception as exc:  # a failed update ends this solver's run (reported)
                                statuses.append(f"error: {type(exc).__name__}")
                                ok = False
                                break
                            wall[rp, j] = time.perf_counter() - t0
                            cpu[rp, j] = time.process_time() - c0
                        if rp == 0:
                            statuses.append(res.status.value)
                            rounds.append(res.constraint_rounds)
                            screened.append(res.info.get("screening_rounds", 0))
                            if j == 0:
                                first = res
                    if not ok:
                        break
                times = np.min(wall, axis=0) if ok else np.zeros(0)
                cpu_t = np.min(cpu, axis=0) if ok else np.zeros(0)
                row = dict(base, solver=name, screening=sc, repeat=repeat, statuses=statuses, rounds=rounds,
                           screening_rounds=screened, ok=ok,
                           median_ms=float(np.median(times) * 1e3) if times.size else None,
                           worst_ms=float(np.max(times) * 1e3) if times.size else None,
                           first_ms=float(times[0] * 1e3) if times.size else None)
                row["worst_over_median"] = (row["worst_ms"] / row["median_ms"]) if times.size else None
                # CPU time of the update (process_time): on a shared machine the wall-clock worst case
                # is set by preemption, the CPU-time worst case by the update itself
                row["cpu_median_ms"] = float(np.median(cpu_t) * 1e3) if cpu_t.size else None
                row["cpu_worst_ms"] = float(np.max(cpu_t) * 1e3) if cpu_t.size else None
                row["cpu_first_ms"] = float(cpu_t[0] * 1e3) if cpu_t.size else None
                row["cpu_worst_over_median"] = (row["cpu_worst_ms"] / row["cpu_median_ms"]) if cpu_t.size else None
                if first is not None:
                    row.update(raw_x_dev=first.raw.x_deviation, raw_status=first.raw.raw_status,
                               status_first=first.status.value,
                               raw_force_viol=first.raw.max_force_violation)
                    row["raw_kkt"] = raw_kkt(first)
                    if ref is not None:
                        row.update(raw_gap=gap(J, first.raw.theta, ref), polished_gap=gap(J, first.theta, ref))
                        if np.isfinite(cert):  # θ errors only against a certified reference
                            row.update(raw_theta_err=rel(first.raw.theta, ref), polished_theta_err=rel(first.theta, ref))
                rows.append(row)
                print(f"[project] N={N:>8d} {n_axes}x{terms:4s} nθ={nth:2d} {name:14s} {'screen' if sc else 'plain '} "
                      f"median {row['median_ms'] or np.nan:8.2f} ms  worst/med {row['worst_over_median'] or np.nan:5.2f} "
                      f"CPU {row['cpu_median_ms'] or np.nan:8.2f} ms  worst/med {row['cpu_worst_over_median'] or np.nan:5.2f} "
                      f"raw {row.get('raw_theta_err', np.nan):.1e} pol {row.get('polished_theta_err', np.nan):.1e} "
                      f"{row.get('status_first', statuses[:1])} rounds {rounds} screening {screened}", flush=True)
            latency.append(base)
            print(f"[setup]   N={N:>8d} {n_axes}x{terms:4s} {t_setup:.2f} s, peak {peak / 1e6:.1f} MB, blocks "
                  f"{fb.nbytes / 1e6:.1f} MB vs dense {dense_bytes / 1e6:.1f} MB", flush=True)
    return rows, latency


# ============================================================== set 2: random ILCBF QPs
class RandomAxes:
    """Decoupled axes: G = 1/(m δ² + d δ), PD controller, δ-convention, filtered by lfilter."""

    def __init__(self, params, Ts):
        self.n_axes = len(params)
        self.polys = []
        for m, d, kp, kd in params:
            aG = np.array([m / Ts**2 + d / Ts, -2 * m / Ts**2 - d / Ts, m / Ts**2])
            bC = np.array([kp + kd / Ts, -kd / Ts])
            den = aG.copy()
            den[:2] += bC
            self.polys.append((aG, den))

    def filter_process_sensitivity(self, x, axis=0):
        aG, den = self.polys[axis]
        return ss.lfilter([1.0], den, x, axis=0)

    def error(self, r, f):
        return np.column_stack([ss.lfilter(aG, den, r[:, i]) - ss.lfilter([1.0], den, f[:, i])
                                for i, (aG, den) in enumerate(self.polys)])


def random_reference(rng, N, Ts):
    t = np.arange(N) * Ts
    r = np.zeros(N)
    n_moves = int(rng.integers(2, 5))
    starts = np.sort(rng.uniform(0, 0.7, n_moves)) * N * Ts
    for s0 in starts:
        dur = rng.uniform(0.05, 0.25) * N * Ts
        x = np.clip((t - s0) / dur, 0, 1)
        r += rng.uniform(-0.05, 0.05) * (10 * x**3 - 15 * x**4 + 6 * x**5)
    return r


def random_case(rng, N, Ts=1e-3):
    n_axes = int(rng.integers(1, 5))
    params, truth = [], []
    for _ in range(n_axes):
        m, d = rng.uniform(0.5, 5.0), rng.uniform(1.0, 20.0)
        wb = 2 * np.pi * rng.uniform(20, 80)
        params.append((m, d, m * wb**2, 2 * 0.7 * m * wb))
        truth.append((m * rng.uniform(0.7, 1.3), d * rng.uniform(0.7, 1.3)))
    nominal = RandomAxes(params, Ts)
    true = RandomAxes([(mt, dt, p[2], p[3]) for (mt, dt), p in zip(truth, params)], Ts)
    for loop in (nominal, true):
        for _, den in loop.polys:
            if np.max(np.abs(np.roots(den))) >= 1.0:
                raise ValueError("unstable random loop")
    r = np.column_stack([random_reference(rng, N, Ts) for _ in range(n_axes)])
    cols, col_input, names = [], [], []
    for a in range(n_axes):
        v = np.gradient(r[:, a], Ts)
        acc = np.gradient(v, Ts)
        jk = np.gradient(acc, Ts)
        sn = np.gradient(jk, Ts)
        cands = {"v": v, "a": acc, "j": jk, "s": sn, "c": np.tanh(v / 1e-3)}
        k = int(rng.integers(2, 5))
        pick = ["v", "a"] + list(rng.choice(["j", "s", "c"], size=k - 2, replace=False))
        for p in pick:
            cols.append(cands[p])
            col_input.append(a)
            names.append(f"{p}[{a}]")
    psi_vals = np.column_stack(cols)
    col_input = np.array(col_input)
    psi = BasisMatrix(psi_vals, col_input, n_axes, tuple(names), tuple("-" for _ in names), Ts)
    fb = filter_basis_blocks(nominal, psi)
    # error of trial 0 on the "true" machine (no feedforward) plus 1 % noise
    e = true.error(r, np.zeros((N, n_axes)))
    e += 0.01 * np.std(e) * rng.standard_normal(e.shape)
    return psi, fb, e, nominal


def random_cases(n_cases, sizes, solvers, seed):
    rng = np.random.default_rng(seed)
    rows, dropped = [], 0
    for case in range(n_cases):
        N = sizes[case % len(sizes)]
        try:
            psi, fb, e, _ = random_case(rng, N)
            prob_u = ILCBFProblem(psi, fb)
        except ValueError as exc:  # unstable draw or a basis not identifiable on this reference
            dropped += 1
            print(f"[random] case {case}: not drawn ({exc})", flush=True)
            continue
        nth = psi.n_theta
        theta0 = np.zeros(nth)
        th_u = prob_u.closed_form(e, theta0)
        fmax = rng.uniform(0.5, 0.9) * np.max(np.abs(psi.force(th_u)), axis=0)
        lower, upper = np.full(nth, -np.inf), np.full(nth, np.inf)
        c = int(rng.integers(nth))
        frac = rng.uniform(0.3, 0.8)
        if th_u[c] > 0:
            upper[c] = frac * th_u[c]
        else:
            lower[c] = frac * th_u[c]
        prob = ILCBFProblem(psi, fb, force_limit=fmax, theta_bounds=(lower, upper))
        ref, cert, J = reference_qp(fb.dense(), psi.values, psi.column_input, e, theta0, fmax, lower, upper)
        if ref is None or not cert <= 1e-11:
            dropped += 1
            print(f"[random] case {case}: reference not certified ({cert:.1e}), dropped", flush=True)
            continue
        for name in solvers:
            slv = get_solver(name)
            if not slv.SUPPORTS_CONSTRAINTS:
                continue
            slv.prepare(nth, prob.row_budget)
            with threadpool_limits(1):
                t0 = time.perf_counter()
                try:
                    res = prob.solve(e, theta0, solver=slv)
                    err = None
                except Exception as exc:
                    res, err = None, f"{type(exc).__name__}: {exc}"
                sec = time.perf_counter() - t0
            row = {"set": "random", "case": case, "N": N, "n_theta": nth, "axes": psi.n_inputs, "solver": name,
                   "seconds": sec, "ref_kkt": cert, "status": None if res is None else res.status.value,
                   "error": err}
            if res is not None and res.raw is not None and res.raw.theta is not None:
                row.update(raw_theta_err=rel(res.raw.theta, ref), raw_force_viol=res.raw.max_force_violation,
                           raw_x_dev=res.raw.x_deviation, raw_claimed=res.raw.solver_status.value,
                           raw_bound_viol=float(max(np.max(np.maximum(lower - res.raw.theta, res.raw.theta - upper)
                                                           / np.maximum(1, np.abs(res.raw.theta))), 0.0)),
                           raw_kkt=raw_kkt(res), raw_gap=gap(J, res.raw.theta, ref))
            if res is not None and res.theta is not None:
                row["polished_theta_err"] = rel(res.theta, ref)
                row["polished_gap"] = gap(J, res.theta, ref)
                row["cond"] = float(np.linalg.cond(prob._P))
            rows.append(row)
        print(f"[random] case {case}: N={N} nθ={nth} axes={psi.n_inputs} ref KKT {cert:.1e}: " + ", ".join(
            f"{r['solver']} {r.get('raw_theta_err', np.nan):.0e}/{r.get('polished_theta_err', np.nan):.0e}"
            for r in rows if r["case"] == case), flush=True)
    return rows, dropped


def raw_kkt(res) -> float:
    """Largest raw residual of the solver's own answer: stationarity, row violation, dual
    feasibility, complementarity (scaled QP of the last round) and the force violation on all N."""
    r = res.raw
    return float(max(r.stationarity, r.primal, r.dual, r.complementarity, max(r.max_force_violation, 0.0)))


def raw_ok(r, tol) -> bool:
    """Success at ``tol`` (qpbenchmark-style, on the solver's own answer): the update succeeded,
    the solver claimed a solution, and its KKT residuals and its force / bound violations on all N
    samples are ≤ tol."""
    return (r.get("status") in ("optimal", "optimal_polished") and r.get("raw_claimed") in ("optimal", "optimal_inaccurate")
            and r.get("raw_kkt", np.inf) <= tol and r.get("raw_bound_viol", np.inf) <= tol)


def summarise_random(rows, solvers, time_limit):
    out = []
    names = [s for s in solvers if any(r["solver"] == s for r in rows)]
    cases = sorted({r["case"] for r in rows})
    for tol in (1e-6, 1e-9):
        sgm = {}
        for s in names:
            t = []
            for c in cases:
                r = next((x for x in rows if x["solver"] == s and x["case"] == c), None)
                t.append(r["seconds"] * 1e3 if r is not None and raw_ok(r, tol) else time_limit * 1e3)
            sgm[s] = shifted_gmean(t)
        best = min(sgm.values())
        for s in names:
            mine = [r for r in rows if r["solver"] == s]
            out.append({"tol": tol, "solver": s, "success_raw": float(np.mean([raw_ok(r, tol) for r in mine])),
                        "success_polished": float(np.mean([r.get("polished_theta_err", np.inf) <= tol for r in mine])),
                        "raw_kkt_median": float(np.median([r.get("raw_kkt", np.inf) for r in mine])),
                        "raw_kkt_max": float(np.max([r.get("raw_kkt", np.inf) for r in mine])),
                        "raw_gap_max": float(np.max([r.get("raw_gap", np.inf) for r in mine])),
                        "polished_gap_max": float(np.max([r.get("polished_gap", np.inf) for r in mine])),
                        "raw_err_median": float(np.median([r.get("raw_theta_err", np.inf) for r in mine])),
                        "raw_err_max": float(np.max([r.get("raw_theta_err", np.inf) for r in mine])),
                        "polished_err_max": float(np.max([r.get("polished_theta_err", np.inf) for r in mine])),
                        "median_ms": float(np.median([r["seconds"] for r in mine]) * 1e3),
                        "sgm_ms": sgm[s], "sgm_rel": sgm[s] / best})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N ≤ 1e4 (project), 12 random cases at N = 1e3")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--trials", type=int, default=8, help="learning trials timed per solver (project set)")
    ap.add_argument("--cases", type=int, default=None, help="random cases (default 12 quick / 60 full)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=1.0, help="seconds charged for a failed case in the ranking")
    ap.add_argument("--solvers", default=None, help="comma-separated subset")
    ap.add_argument("--large-configs", default="1va,4vajs",
                    help="project configs (axes + terms) run at N = 1e5, 1e6 in the full run (all run below)")
    ap.add_argument("--sizes", default=None, help="project N values, comma-separated (overrides the defaults)")
    ap.add_argument("--configs", default=None, help="project configs, e.g. 1va,4vajs (with --sizes)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="learning runs per solver (project set); per trial the fastest run is reported")
    ap.add_argument("--screening", choices=("both", "on", "off"), default="both",
                    help="project set: updates with screening (the default of ILCBFProblem), without, or both side by side")
    ap.add_argument("--skip-project", action="store_true")
    ap.add_argument("--skip-random", action="store_true")
    args = ap.parse_args(argv)
    solvers = available_solvers() if args.solvers is None else args.solvers.split(",")
    if args.quick:
        sizes = [1_000, 10_000]
        configs = [(1, "va"), (1, "vajs"), (4, "vajs")]
        n_cases, rsizes = args.cases or 12, [1_000]
    else:
        sizes = [1_000, 10_000]
        configs = [(1, "va"), (1, "vajs"), (2, "vajs"), (4, "vajs")]
        n_cases, rsizes = args.cases or 48, [1_000, 1_000, 1_000, 10_000]
    if args.sizes:
        sizes = [int(float(v)) for v in args.sizes.split(",")]
        configs = [(int(c[0]), c[1:]) for c in (args.configs or "1va,4vajs").split(",")]
    screenings = {"both": (True, False), "on": (True,), "off": (False,)}[args.screening]
    kw = dict(repeat=args.repeat, screenings=screenings)
    proj, setup = ([], []) if args.skip_project else project_cases(sizes, configs, solvers, args.trials, do_ref=True, **kw)
    if not args.quick and not args.skip_project and not args.sizes:
        large = [(int(c[0]), c[1:]) for c in args.large_configs.split(",") if c]
        p2, s2 = project_cases([100_000, 1_000_000], large, solvers, args.trials, do_ref=True, **kw)
        proj, setup = proj + p2, setup + s2
    rnd, dropped = ([], 0) if args.skip_random else random_cases(n_cases, rsizes, solvers, args.seed)
    summary = summarise_random(rnd, solvers, args.time_limit) if rnd else []
    out = {"project": proj, "setup": setup, "random": rnd, "random_dropped": dropped, "summary": summary,
           "machine": {"python": platform.python_version(), "processor": platform.processor(),
                       "cpus": os.cpu_count()}, "quick": args.quick, "seed": args.seed}
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))

    def f(v, spec):
        return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)

    print("\n### Random ILCBF QPs (raw = solver's own answer, polished = gpff_opt's)\n")
    if rnd:
        print(f"{len({r['case'] for r in rnd})} certified cases ({dropped} dropped), nθ "
              f"{min(r['n_theta'] for r in rnd)}–{max(r['n_theta'] for r in rnd)}, N ∈ {sorted(set(rsizes))}\n")
        print("| solver | success raw 1e-6 | success raw 1e-9 | raw KKT median / max | raw obj. gap max | "
              "polished obj. gap max | raw θ err median / max | polished θ err max | median ms / update | "
              "SGM rank 1e-6 | SGM rank 1e-9 |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for s in dict.fromkeys(x["solver"] for x in summary):
            a = next(x for x in summary if x["solver"] == s and x["tol"] == 1e-6)
            b = next(x for x in summary if x["solver"] == s and x["tol"] == 1e-9)
            print(f"| {s} | {a['success_raw']:.0%} | {b['success_raw']:.0%} | {a['raw_kkt_median']:.0e} / "
                  f"{a['raw_kkt_max']:.0e} | {a['raw_gap_max']:.0e} | {a['polished_gap_max']:.0e} | {a['raw_err_median']:.1e} / "
                  f"{a['raw_err_max']:.1e} | {a['polished_err_max']:.1e} | {a['median_ms']:.2f} | {a['sgm_rel']:.1f} | "
                  f"{b['sgm_rel']:.1f} |")
    print("\n### Project problems (force limit active; first update vs reference, then a learning run)\n")
    print("| N | axes × terms | nθ | solver | screening | raw KKT | raw θ err | polished θ err | raw obj. gap | "
          "median ms | worst ms | worst/median | CPU worst/median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in proj:
        print(f"| {r['N']:.0e} | {r['axes']}×{len(TERMS[r['terms']])} | {r['n_theta']} | {r['solver']} | "
              f"{'on' if r.get('screening', True) else 'off'} | "
              f"{f(r.get('raw_kkt'), '.0e')} | {f(r.get('raw_theta_err'), '.1e')} | {f(r.get('polished_theta_err'), '.1e')} | "
              f"{f(r.get('raw_gap'), '.0e')} | "
              f"{f(r['median_ms'], '.2f')} | {f(r['worst_ms'], '.2f')} | {f(r['worst_over_median'], '.2f')} | "
              f"{f(r.get('cpu_worst_over_median'), '.2f')} |")
    print(f"\n### Latency: one learning run of {args.trials} trials per solver (trial 1 cold), per trial the "
          f"fastest of {args.repeat} runs; CPU ms (process_time, BLAS on one thread)\n")
    print("| N | axes × terms | nθ | solver | screening: rounds (solver / screening) | median | first | worst | "
          "worst/median | without screening: rounds | median | first | worst | worst/median |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in [x for x in proj if x.get("screening", True)]:
        o = next((x for x in proj if x["N"] == r["N"] and x["axes"] == r["axes"] and x["terms"] == r["terms"]
                  and x["solver"] == r["solver"] and x.get("screening") is False), {})

        def cells(x):
            if not x:
                return "— | — | — | — | —"
            return (f"{','.join(map(str, x['rounds']))} | {f(x['cpu_median_ms'], '.2f')} | {f(x['cpu_first_ms'], '.2f')} | "
                    f"{f(x['cpu_worst_ms'], '.2f')} | {f(x['cpu_worst_over_median'], '.2f')}")
        scr = f"{','.join(map(str, r['rounds']))} / {','.join(map(str, r['screening_rounds']))}"
        print(f"| {r['N']:.0e} | {r['axes']}×{len(TERMS[r['terms']])} | {r['n_theta']} | {r['solver']} | "
              + scr + " | " + cells(r).split(" | ", 1)[1] + " | " + cells(o) + " |")
    print("\n| N | axes × terms | set-up s | set-up peak MB | blocks MB | dense Φ MB |")
    print("|---|---|---|---|---|---|")
    for r in setup:
        print(f"| {r['N']:.0e} | {r['axes']}×{len(TERMS[r['terms']])} | {r['setup_s']:.2f} | "
              f"{r['setup_peak_bytes'] / 1e6:.1f} | {r['blocks_bytes'] / 1e6:.1f} | {r['dense_bytes'] / 1e6:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
