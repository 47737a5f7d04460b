"""Checker of exercise 3. Targets: the exact minimiser of the 2-parameter force-limited criterion
over its feasible polygon (vertices by scipy's half-space intersection, every edge tried), a
brute-force enumeration of active sets for small random QPs, the closed form (12) where the limit
is inactive, and gpff_opt's statuses for the solvers."""

from __future__ import annotations

import itertools
import math

import numpy as np

from gpff_opt.plant import LinearTrial
from gpff_opt.tuning import ILCBFProblem, QuadraticProgram, Status, available_solvers, filter_basis

from ...oracles import qp2d_over_polygon
from ..framework import Outcome, Step, as_array, call, fmt, random_mass_damper, rel_diff



def _force_limited_oracle(Phi, Psi, e, th, f_max):
    """argmin ‖e − Φ(θ − θ_j)‖² s.t. |Ψθ| ≤ f_max, exactly (scaled coordinates x = s·θ)."""
    s = np.linalg.norm(Phi, axis=0)
    Ph, Ps = Phi / s, Psi / s
    t = e + Phi @ th
    x = qp2d_over_polygon(Ph.T @ Ph, -(Ph.T @ t), np.vstack([Ps, -Ps]), np.full(2 * Psi.shape[0], f_max))
    return x / s


def _setup(rng):
    ref, true, nominal, basis, psi, _, _ = random_mass_damper(rng)
    Phi = filter_basis(nominal, psi)[:, 0, :]
    e0 = LinearTrial(true, ref.r)(np.zeros((psi.n_samples, 1))).e[:, 0]
    return ref, true, nominal, basis, psi, Phi, e0


def _cost(Phi, e, th_j, th):
    return float(np.sum((e - Phi @ (th - th_j)) ** 2))


def step_force_limited(student, ctx):
    rng = ctx.rng(1)
    ref, true, nominal, basis, psi, Phi, e0 = _setup(rng)
    Psi = psi.values
    th_j = np.array([float(rng.uniform(0, 3)), float(rng.uniform(0.2, 1.0))])
    # the closed form (12): R θ = Φᵀ(e + Φ θ_j)
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ (e0 + Phi @ th_j))
    peak = float(np.max(np.abs(Psi @ th_cf)))
    parts, ok = [], True
    # (a) an inactive limit: the QP must give the closed form
    got = as_array(call(student, "force_limited_update", Phi.copy(), Psi.copy(), e0.copy(), th_j.copy(), 3 * peak),
                   "force_limited_update(...) with an inactive limit", (2,))
    d_cf = rel_diff(got, th_cf)
    ok &= d_cf <= 1e-5
    parts.append(f"inactive limit: ‖θ − θ_(12)‖/‖θ_(12)‖ = {d_cf:.1e}")
    # (b) an active limit: the exact optimum on the polygon
    f_max = float(rng.uniform(0.6, 0.85)) * peak
    got = as_array(call(student, "force_limited_update", Phi.copy(), Psi.copy(), e0.copy(), th_j.copy(), f_max),
                   "force_limited_update(...) with an active limit", (2,))
    want = _force_limited_oracle(Phi, Psi, e0, th_j, f_max)
    viol = float(np.max(np.abs(Psi @ got)) / f_max - 1)
    excess = (_cost(Phi, e0, th_j, got) - _cost(Phi, e0, th_j, want)) / _cost(Phi, e0, th_j, want)
    d_opt = rel_diff(got, want)
    ok &= viol <= 1e-6 and excess <= 1e-6 and d_opt <= 1e-4
    parts.append(f"active limit ({f_max:.1f} N, closed form needs {peak:.1f} N): θ = {fmt(got, 7)}, "
                 f"peak |Ψθ|/f_max − 1 = {viol:.1e}, cost excess {excess:.1e}")
    hint = ""
    if d_cf > 1e-5:
        hint = "with an inactive limit the QP's answer is the closed form (12): check the objective ‖e_j − Φ(θ − θ_j)‖²"
    elif viol > 1e-6:
        hint = "the limit is violated: constrain |Ψθ| on every sample (cp.abs(Psi_scaled @ x) <= f_max)"
    elif excess > 1e-6 or d_opt > 1e-4:
        hint = ("feasible but not optimal: scale the variables (x = s·θ, s = column norms of Φ) and the objective, "
                "and use cp.CLARABEL; unscaled, solvers stop far from the optimum")
    return Outcome(ok, "; ".join(parts),
                   f"inactive: equal to (12) within 1e-5; active: the exact optimum {fmt(want, 7)} "
                   "(polygon vertices by half-space intersection) within 1e-4, cost excess ≤ 1e-6, limit held to 1e-6",
                   hint=hint)


def _enumerate(P, q, A, l, u):
    """Exact min ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u by trying every active set (tiny problems)."""
    n, m = q.size, A.shape[0]
    best = None
    for k in range(min(n, m) + 1):
        for rows in itertools.combinations(range(m), k):
            for sides in itertools.product((1, -1), repeat=k):
                b = np.array([u[r] if s > 0 else l[r] for r, s in zip(rows, sides)])
                if np.any(~np.isfinite(b)):
                    continue
                Aw = A[list(rows)] if k else np.zeros((0, n))
                K = np.block([[P, Aw.T], [Aw, np.zeros((k, k))]])
                try:
                    sol = np.linalg.solve(K, np.concatenate([-q, b]))
                except np.linalg.LinAlgError:
                    continue
                x = sol[:n]
                ax = A @ x
                if np.any(ax > u + 1e-10) or np.any(ax < l - 1e-10):
                    continue
                val = 0.5 * x @ P @ x + q @ x
                if best is None or val < best[1] - 1e-14:
                    best = (x, val)
    return best[0]


def step_my_solver(student, ctx):
    rng = ctx.rng(2)
    worst, n_active = 0.0, 0
    for _ in range(5):
        n, m = int(rng.integers(2, 4)), 5
        B = rng.standard_normal((n, n))
        P = B @ B.T + 0.5 * np.eye(n)
        q = rng.standard_normal(n) * 3
        A = rng.standard_normal((m, n))
        l = -rng.uniform(0.2, 1.0, m)
        u = rng.uniform(0.2, 1.0, m)
        l[0], u[1] = -np.inf, np.inf                  # one-sided rows, as for bounds on θ
        qp = QuadraticProgram(P=P, q=q, A=A, l=l, u=u)
        x_ref = _enumerate(P, q, A, l, u)
        x = as_array(call(student, "my_qp_solver", qp), "my_qp_solver(qp)", (n,))
        worst = max(worst, float(np.max(np.abs(x - x_ref)) / max(1.0, float(np.max(np.abs(x_ref))))))
        n_active += int(np.any(np.isclose(A @ x_ref, u) | np.isclose(A @ x_ref, l)))
    # behind gpff_opt's interface, on a force-limited ILCBF update
    ref, true, nominal, basis, psi, Phi, e0 = _setup(ctx.rng(20))
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.75 * float(np.max(np.abs(psi.values @ th_cf)))
    prob = ILCBFProblem.from_closed_loop(nominal, basis, ref, force_limit=f_max)
    res = prob.solve(e0[:, None], np.zeros(2), solver=getattr(student, "my_qp_solver"))
    want = _force_limited_oracle(Phi, psi.values, e0, np.zeros(2), f_max)
    d = rel_diff(res.theta, want) if res.theta is not None else math.inf
    tol = 1e-5
    ok = worst <= tol and res.status is Status.OPTIMAL and d <= 1e-8
    return Outcome(ok, f"largest |x − x_ref|/max(1, |x_ref|) over 5 random QPs ({n_active} with active rows) = "
                       f"{worst:.1e}; inside problem.solve(solver=my_qp_solver): status '{res.status.value}', "
                       f"θ error {d:.1e}",
                   f"≤ {tol:g} against enumeration of all active sets; status 'optimal' and θ within 1e-8 of the exact "
                   "force-limited optimum")


def step_compare(student, ctx):
    ref, true, nominal, basis, psi, Phi, e0 = _setup(ctx.rng(3))
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.8 * float(np.max(np.abs(psi.values @ th_cf)))
    prob = ILCBFProblem.from_closed_loop(nominal, basis, ref, force_limit=f_max)
    want = _force_limited_oracle(Phi, psi.values, e0, np.zeros(2), f_max)
    names = available_solvers()
    table = call(student, "compare_solvers", prob, e0[:, None].copy(), np.zeros(2), {n: n for n in names}, 2)
    if not isinstance(table, dict):
        return Outcome(False, f"returned {type(table).__name__}", "a dict label → {theta, status, seconds}",
                       "return a dict with one entry per solver label")
    problems, shown = [], []
    for n in names:
        row = table.get(n)
        if not isinstance(row, dict) or not {"theta", "status", "seconds"} <= set(row):
            problems.append(f"'{n}' missing or without theta/status/seconds")
            continue
        sec = row["seconds"]
        if not (isinstance(sec, (int, float, np.floating)) and math.isfinite(sec) and 0 < sec < 30):
            problems.append(f"'{n}': seconds = {sec!r} is not a measured time")
        if n == "closed-form":
            if row["status"] != "solver_error" or row["theta"] is not None:
                problems.append(f"closed-form with an active limit: status {row['status']!r}, theta "
                                f"{'None' if row['theta'] is None else 'given'} (expected 'solver_error', None)")
            shown.append(f"closed-form: {row['status']}")
            continue
        if row["status"] != "optimal" or row["theta"] is None:
            problems.append(f"'{n}': status {row['status']!r}")
            continue
        d = rel_diff(np.asarray(row["theta"], float), want)
        if d > 1e-6:
            problems.append(f"'{n}': θ off by {d:.1e}")
        shown.append(f"{n}: {row['status']}, {1e3 * sec:.2f} ms")
    return Outcome(not problems, "; ".join(shown) + ("" if not problems else " — problems: " + "; ".join(problems)),
                   f"every solver of {names}: θ within 1e-6 of {fmt(want, 7)} and a measured time; 'closed-form' "
                   "reported as 'solver_error' with theta None (it cannot hold the limit)",
                   hint="store theta=res.theta (None on failure), status=res.status.value and the median of the "
                        "measured times; do not catch failures into zeros")


def step_learn(student, ctx):
    rng = ctx.rng(4)
    ref, true, nominal, basis, psi, Phi, e0 = _setup(rng)
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.85 * float(np.max(np.abs(psi.values @ th_cf)))
    prob = ILCBFProblem.from_closed_loop(nominal, basis, ref, force_limit=f_max)
    n = 5
    hist = call(student, "learn_with_limit", LinearTrial(true, ref.r), prob, n)
    theta = as_array(getattr(hist, "theta", None), "history.theta", (n + 1, 2))
    recs = getattr(hist, "records", [])
    if len(recs) != n:
        return Outcome(False, f"{len(recs)} records", f"{n} records (keep_records=True)",
                       "pass keep_records=True to learn()")
    peak = max(float(np.max(np.abs(r.f))) for r in recs)
    # the checker's own iteration: the exact force-limited update after each noise-free trial
    th = np.zeros(2)
    trial = LinearTrial(true, ref.r)
    for _ in range(n):
        e = trial((psi.values @ th)[:, None]).e[:, 0]
        th = _force_limited_oracle(Phi, psi.values, e, th, f_max)
    d = rel_diff(theta[-1], th)
    ok = peak <= f_max * (1 + 1e-9) and d <= 1e-6
    return Outcome(ok, f"peak |f| over {n} trials = {peak:.6f} N (limit {f_max:.6f} N); θ_{n} = {fmt(theta[-1], 7)} "
                       f"(difference {d:.1e})",
                   f"every trial within the limit (1e-9); θ_{n} within 1e-6 of {fmt(th, 7)} (the exact force-limited "
                   "update iterated by the checker)")


STEPS = [
    Step("the force-limited update as your own QP", step_force_limited,
         "the closed form (12) when the limit is inactive; the exact polygon optimum when it is active",
         "minimise ‖e_j − Φ(θ − θ_j)‖² subject to |Ψθ| ≤ f_max on all samples, in scaled variables"),
    Step("your QP solver behind gpff_opt's solver interface", step_my_solver,
         "x equal to the enumeration of active sets within 1e-5; status 'optimal' inside problem.solve",
         "minimise ½xᵀPx + qᵀx subject to l ≤ Ax ≤ u: constraints only for the finite sides of l and u; "
         "scipy.optimize.minimize(method='SLSQP') with jac=P@x+q"),
    Step("swap solvers through one interface and time them", step_compare,
         "every solver agrees with the exact optimum; the closed form reports 'solver_error'",
         "problem.solve(e_j, theta_j, solver=slv) for every solver; record res.theta, res.status.value and the time"),
    Step("learning with the force limit", step_learn,
         "every trial's feedforward within the limit; θ equal to the exactly force-limited iteration",
         "learn(trial, ILCBF(problem, solver=solver), n_trials, keep_records=True)"),
]
