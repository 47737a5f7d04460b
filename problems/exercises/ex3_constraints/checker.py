"""Checker of exercise 3. Targets: the exact minimiser of the 2-parameter force-limited criterion
over its feasible polygon (vertices by scipy's half-space intersection, every edge tried), a
brute-force enumeration of active sets for small random QPs and an independent KKT check (NNLS
multipliers) of the student's *raw* solver output, the closed form (12) where the limit is
inactive, and — for the solver table — the library's own answer for each solver. A student's
update and solver must not delegate: every call into ``gpff_opt.tuning`` or the checker's oracle
during them is recorded (:class:`~problems.exercises.framework.watch_calls`) and fails the step."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import nnls

import gpff_opt.tuning as tuning
from gpff_opt.plant import LinearTrial
from gpff_opt.tuning import ILCBFProblem, available_solvers, filter_basis

from ... import oracles
from ...oracles import qp2d_over_polygon
from ..framework import Outcome, Question, Step, as_array, call, fmt, questions_step, random_mass_damper, rel_diff, \
    watch_calls


@dataclass(frozen=True)
class _QP:
    """The common QP form handed to a student's solver (the checker's own object, not the library's)."""

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray


def _watch():
    return watch_calls(tuning.__path__[0], oracles.__file__)


def _delegation(seen) -> str:
    return ("your code called gpff_opt's own solvers or the checker's oracle (" + ", ".join(seen[:4]) +
            "): this step asks for your own computation") if seen else ""


def _kkt(qp, x):
    """Independent KKT residuals of x: (primal violation, stationarity) relative to the data scale;
    multipliers of the (nearly) active rows by non-negative least squares."""
    P, q, A, l, u = qp.P, qp.q, qp.A, qp.l, qp.u
    ax = A @ x
    scale = 1.0 + np.abs(np.where(np.isfinite(u), u, 0.0)) + np.abs(np.where(np.isfinite(l), l, 0.0))
    viol = float(np.max(np.concatenate([[0.0], (ax - u) / scale, (l - ax) / scale])))
    tol = 1e-6 * scale
    up, lo = np.isfinite(u) & (np.abs(ax - u) <= tol), np.isfinite(l) & (np.abs(ax - l) <= tol)
    g = P @ x + q
    M = np.column_stack([A[up].T, -A[lo].T]) if (up.any() or lo.any()) else np.zeros((x.size, 0))
    if M.shape[1]:
        lam, _ = nnls(M, -g)
        g = g + M @ lam
    stat = float(np.linalg.norm(g) / (np.linalg.norm(q) + np.linalg.norm(P) * np.linalg.norm(x) + 1e-300))
    return viol, stat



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
    with _watch() as seen:
        got = as_array(call(student, "force_limited_update", Phi.copy(), Psi.copy(), e0.copy(), th_j.copy(),
                            3 * peak), "force_limited_update(...) with an inactive limit", (2,))
    d_cf = rel_diff(got, th_cf)
    ok &= d_cf <= 1e-5
    parts.append(f"inactive limit: ‖θ − θ_(12)‖/‖θ_(12)‖ = {d_cf:.1e}")
    # (b) an active limit: the exact optimum on the polygon
    f_max = float(rng.uniform(0.6, 0.85)) * peak
    with _watch() as seen2:
        got = as_array(call(student, "force_limited_update", Phi.copy(), Psi.copy(), e0.copy(), th_j.copy(), f_max),
                       "force_limited_update(...) with an active limit", (2,))
    seen += [c for c in seen2 if c not in seen]
    want = _force_limited_oracle(Phi, Psi, e0, th_j, f_max)
    viol = float(np.max(np.abs(Psi @ got)) / f_max - 1)
    excess = (_cost(Phi, e0, th_j, got) - _cost(Phi, e0, th_j, want)) / _cost(Phi, e0, th_j, want)
    d_opt = rel_diff(got, want)
    ok &= viol <= 1e-6 and excess <= 1e-6 and d_opt <= 1e-4 and not seen
    parts.append(f"active limit ({f_max:.1f} N, closed form needs {peak:.1f} N): distance to the optimum {d_opt:.1e}, "
                 f"peak |Ψθ|/f_max − 1 = {viol:.1e}, cost excess {excess:.1e}")
    if seen:
        parts.append("called gpff_opt.tuning / the oracle")
    hint = _delegation(seen)
    if hint:
        pass
    elif d_cf > 1e-5:
        hint = "with an inactive limit the QP's answer is the closed form (12): check the objective ‖e_j − Φ(θ − θ_j)‖²"
    elif viol > 1e-6:
        hint = "the force limit is violated: it holds on every sample of Ψθ, in both directions"
    elif excess > 1e-6 or d_opt > 1e-4:
        hint = ("feasible but not optimal: the columns of Φ differ by orders of magnitude — solve in scaled variables "
                "with a normalised objective; unscaled, solvers stop far from the optimum")
    return Outcome(ok, "; ".join(parts),
                   "inactive: equal to (12) within 1e-5; active: the exact optimum (polygon vertices by half-space "
                   "intersection) within 1e-4, cost excess ≤ 1e-6, limit held to 1e-6; no call of gpff_opt's solvers",
                   hint=hint, lecturer=f"optimum {fmt(want, 7)}, student {fmt(got, 7)}")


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


def _force_limited_qp(Phi, Psi, e, f_max):
    """The force-limited update θ_j = 0 as the common QP form in scaled variables x = s·θ (all N
    rows), and its exact solution by the polygon oracle."""
    s = np.linalg.norm(Phi, axis=0)
    Ph, Ps = Phi / s, Psi / s
    w = 1.0 / float(e @ e)
    qp = _QP(P=w * Ph.T @ Ph, q=-w * (Ph.T @ e), A=Ps, l=np.full(Psi.shape[0], -f_max), u=np.full(Psi.shape[0], f_max))
    return qp, qp2d_over_polygon(qp.P, qp.q, np.vstack([Ps, -Ps]), np.full(2 * Psi.shape[0], f_max))


def step_my_solver(student, ctx):
    rng = ctx.rng(2)
    worst, worst_kkt, n_active, seen = 0.0, (0.0, 0.0), 0, []
    for _ in range(5):
        n, m = int(rng.integers(2, 4)), 5
        B = rng.standard_normal((n, n))
        P = B @ B.T + 0.5 * np.eye(n)
        q = rng.standard_normal(n) * 3
        A = rng.standard_normal((m, n))
        l = -rng.uniform(0.2, 1.0, m)
        u = rng.uniform(0.2, 1.0, m)
        l[0], u[1] = -np.inf, np.inf                  # one-sided rows, as for bounds on θ
        qp = _QP(P=P, q=q, A=A, l=l, u=u)
        x_ref = _enumerate(P, q, A, l, u)
        with _watch() as calls:
            x = as_array(call(student, "my_qp_solver", qp), "my_qp_solver(qp)", (n,))
        seen += [c for c in calls if c not in seen]
        worst = max(worst, float(np.max(np.abs(x - x_ref)) / max(1.0, float(np.max(np.abs(x_ref))))))
        k = _kkt(qp, x)
        worst_kkt = (max(worst_kkt[0], k[0]), max(worst_kkt[1], k[1]))
        n_active += int(np.any(np.isclose(A @ x_ref, u) | np.isclose(A @ x_ref, l)))
    # the QP of a force-limited ILCBF update (all N rows), scored on the raw x against the polygon oracle
    ref, true, nominal, basis, psi, Phi, e0 = _setup(ctx.rng(20))
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.75 * float(np.max(np.abs(psi.values @ th_cf)))
    qp, x_ref = _force_limited_qp(Phi, psi.values, e0, f_max)
    with _watch() as calls:
        x = as_array(call(student, "my_qp_solver", qp), "my_qp_solver(qp) on a force-limited update", (2,))
    seen += [c for c in calls if c not in seen]
    d = rel_diff(x, x_ref)
    k2 = _kkt(qp, x)
    tol, tol_kkt = 1e-5, 1e-6
    ok = (worst <= tol and max(worst_kkt) <= tol_kkt and d <= tol and max(k2) <= tol_kkt and not seen)
    hint = _delegation(seen)
    if not hint and max(worst_kkt[0], k2[0]) > tol_kkt:
        hint = "your x violates l ≤ Ax ≤ u: every finite side of every row is a constraint"
    elif not hint and not ok:
        hint = ("your x is feasible but not optimal (the gradient Px + q is not balanced by the active rows): "
                "tighten your solver's tolerance, give it the gradient")
    return Outcome(ok, f"raw x of your solver: largest |x − x_ref|/max(1, |x_ref|) over 5 random QPs ({n_active} with "
                       f"active rows) = {worst:.1e}, KKT (violation, stationarity) ≤ ({worst_kkt[0]:.1e}, "
                       f"{worst_kkt[1]:.1e}); on a force-limited update (N = {psi.n_samples} rows): "
                       f"‖x − x_opt‖/‖x_opt‖ = {d:.1e}, KKT ({k2[0]:.1e}, {k2[1]:.1e})"
                       + ("; called gpff_opt's solvers" if seen else ""),
                   f"≤ {tol:g} against enumeration of all active sets and the exact polygon optimum; KKT residuals "
                   f"≤ {tol_kkt:g} (independent NNLS multipliers); scored before any polish, no call of gpff_opt's "
                   "solvers", hint=hint)


def step_compare(student, ctx):
    ref, true, nominal, basis, psi, Phi, e0 = _setup(ctx.rng(3))
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.8 * float(np.max(np.abs(psi.values @ th_cf)))
    prob = ILCBFProblem.from_closed_loop(nominal, basis, ref, force_limit=f_max)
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
        res = prob.solve(e0[:, None], np.zeros(2), solver=n)        # the library's own answer for this solver
        status = res.status.value
        if row["status"] != status:
            problems.append(f"'{n}': status {row['status']!r}, but this solver reports {status!r}")
        if res.theta is None or row["theta"] is None:
            if (res.theta is None) != (row["theta"] is None):
                problems.append(f"'{n}': theta {'None' if row['theta'] is None else 'given'}, but the solver "
                                f"{'failed' if res.theta is None else 'returned one'}")
        elif rel_diff(np.asarray(row["theta"], float), res.theta) > 1e-6:
            problems.append(f"'{n}': θ differs from this solver's own answer")
        shown.append(f"{n}: {row['status']}, {1e3 * sec:.2f} ms" if isinstance(sec, (int, float, np.floating))
                     else f"{n}: {row['status']}")
    hint = ""
    if problems:
        hint = ("each row is what that solver returned for this problem: its θ (None when it failed) and its status "
                "text, and a measured time — a failure stays a failure, never zeros")
    return Outcome(not problems, "; ".join(shown) + ("" if not problems else " — problems: " + "; ".join(problems)),
                   f"every solver of {names}: θ and status as the solver returns them for this problem (None on "
                   "failure), and a measured time", hint=hint)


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
    hint = ""
    if peak > f_max * (1 + 1e-9):
        hint = "a trial's feedforward exceeded the limit: learn with the force-limited problem you were given"
    elif d > 1e-6:
        hint = "θ after the trials differs from the exactly force-limited iteration: one update per trial, from θ_0 = 0"
    return Outcome(ok, f"peak |f| over {n} trials / limit = {peak / f_max:.9f}; θ_{n} off the exactly force-limited "
                       f"iteration by {d:.1e}",
                   f"every trial within the limit (1e-9); θ_{n} within 1e-6 of the exact force-limited "
                   "update iterated by the checker", hint=hint,
                   lecturer=f"θ_{n} = {fmt(theta[-1], 7)}, reference {fmt(th, 7)}")


@lru_cache(maxsize=1)
def _main_optimum():
    """The force-limited optimum of the exercise's main() (2 kg, 10 N·s/m, model 2.4 kg, 7 N·s/m,
    100 Hz PID, a 5 mm move, f_max = 0.8 × the closed form's peak): the number of active rows and θ_d."""
    from gpff_opt.plant import ClosedLoop, mass_damper, pid_lowpass
    from gpff_opt.reference import acceleration, back_and_forth, velocity

    Ts = 1e-4
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.02)
    C = pid_lowpass(100.0, 2.0, Ts)
    psi = (velocity(0) + acceleration(0)).evaluate(ref)
    Psi = psi.values
    Phi = filter_basis(ClosedLoop(mass_damper(2.4, 7.0, Ts), C), psi)[:, 0, :]
    e0 = ClosedLoop(mass_damper(2.0, 10.0, Ts), C).error(ref.r)[:, 0]
    th_cf = np.linalg.solve(Phi.T @ Phi, Phi.T @ e0)
    f_max = 0.8 * float(np.max(np.abs(Psi @ th_cf)))
    th = _force_limited_oracle(Phi, Psi, e0, np.zeros(2), f_max)
    n_act = int(np.sum(np.abs(np.abs(Psi @ th) - f_max) <= 1e-6 * f_max))
    return n_act, float(th[0])


QUESTIONS = [
    Question("active_rows", "which samples' limits are active at the force-limited optimum of main()?",
             lambda ctx: "a" if _main_optimum()[0] == 1 else ("b" if _main_optimum()[0] == 2 else "c"),
             choices={"a": "one sample, at the peak force", "b": "two samples, a vertex with θ_d ≠ 0",
                      "c": "every sample of the constant-acceleration phases, because θ_d = 0 there"},
             rubric="With θ_d = 0, f = θ_m·a is constant on the constant-acceleration plateaus, so hundreds of rows "
                    "bind at once: the polygon's vertex at θ_d = 0 (two samples with equal acceleration and opposite "
                    "velocities) — see ex3_theta_plane.png."),
    Question("large_n", "would the ranking of the solvers hold for N = 10⁶ samples?",
             lambda ctx: "a", choices={"a": "yes: n_θ unknowns whatever N, only the rows at the extremes of |Ψθ| "
                                            "are passed on",
                                       "b": "no: the QP grows with N, so the fastest solver changes",
                                       "c": "only the closed form scales to 10⁶ samples"},
             rubric="The QP has n_θ = 2 unknowns and a handful of rows (the active-set loop adds violated rows); "
                    "N only enters the O(N·n_θ) products that build P, q and check the limit. Set-up overhead "
                    "(cvxpy's canonicalisation) dominates the ranking, and it does not grow with N."),
    Question("closed_form_fails", "why is 'the closed form reports solver_error' better than its unconstrained θ?",
             lambda ctx: "a", choices={"a": "that θ would silently ask for more force than the amplifier gives: the "
                                            "trial saturates and the next update learns from an error the model does "
                                            "not predict",
                                       "b": "the closed form is slower than a QP",
                                       "c": "the closed form is inaccurate"},
             rubric="Failure as a status (paper's constraint handling, library standard): a silent unconstrained "
                    "answer saturates the actuator, violating the model (10) the next update relies on."),
]

STEPS = [
    Step("the force-limited update as your own QP", step_force_limited,
         "the closed form (12) when the limit is inactive; the exact polygon optimum when it is active",
         "criterion (9) predicted by (10), a force limit on every sample of Ψθ, solved in scaled variables",
         hints=("a least-squares objective with linear inequality constraints is a QP",
                "minimise ‖e_j + Φθ_j − Φθ‖² s.t. −f_max ≤ Ψθ ≤ f_max (2N rows, n_theta unknowns); with x = s·θ "
                "(s the column norms of Φ) and the objective divided by ‖e_j + Φθ_j‖² every number is O(1)",
                "cvxpy: a Variable of size n_theta, Minimize(sum_squares(...)), the constraint abs(Ψ/s @ x) <= f_max, "
                "solved with the CLARABEL solver; θ = x / s")),
    Step("your QP solver, scored on its raw output", step_my_solver,
         "x equal to the enumeration of active sets and the polygon optimum within 1e-5; KKT residuals ≤ 1e-6",
         "min ½xᵀPx + qᵀx with a constraint for every finite side of every row of l ≤ Ax ≤ u",
         hints=("a general-purpose constrained optimiser with the objective's gradient is enough for n ≤ 3",
                "constraints A x − l ≥ 0 (rows with finite l) and u − A x ≥ 0 (finite u), Jacobians A and −A; "
                "gradient P x + q; start from 0; stop at ~1e-14 in the objective",
                "scipy.optimize.minimize(method='SLSQP', jac=…, constraints=[{'type': 'ineq', 'fun': …, 'jac': …}], "
                "options={'ftol': 1e-14, 'maxiter': 500})")),
    Step("swap solvers through one interface and time them", step_compare,
         "every solver's θ and status as it returns them, and a measured time",
         "one solve per solver and repeat, timing only the solve; keep the result's θ and status as they come",
         hints=("one interface: the problem never names its solver, the call does",
                "for each label: set the solver up once, then `repeats` timed solves of the same (e_j, θ_j); "
                "the row is {theta, status (its text value), seconds (the median)}",
                "gpff_opt.tuning.get_solver(name_or_callable) once, problem.solve(e_j, theta_j, solver=…) timed with "
                "time.perf_counter(); res.theta, res.status.value")),
    Step("learning with the force limit", step_learn,
         "every trial's feedforward within the limit; θ equal to the exactly force-limited iteration",
         "the learning loop of exercise 2 on the force-limited problem, keeping the trials' records",
         hints=("the library runs the loop of exercise 2 for you once it knows the problem and the solver",
                "a tuner (ILCBF) built from the problem and the solver, run for n_trials on the trial, keeping records",
                "gpff_opt.tuning.learn(trial, ILCBF(problem, solver=solver), n_trials, keep_records=True)")),
    questions_step(QUESTIONS, "predictions: the active limit and the solvers"),
]
