"""Exercise 3 — Constraints and solvers: an active actuator-force limit, the QP against the
closed form (12), swapping solvers through the common interface and comparing their times.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise3.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 3 exercise3.py        # checks every step: pass/fail, numbers, hints

The full text of the exercise is in exercise3.md (and in the notebook's first cell).
"""

# %%
import time

import numpy as np
import cvxpy as cp
from scipy.optimize import minimize

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import acceleration, back_and_forth, velocity
from gpff_opt.tuning import ILCBF, ILCBFProblem, available_solvers, filter_basis, get_solver, learn
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"       # your student id (`gpff exercise start 3 DIR --student-id ID` writes it)
TS = 1e-4
M_TRUE, D_TRUE = 2.0, 10.0
M_NOM, D_NOM = 2.4, 7.0
BASIS = velocity(0) + acceleration(0)          # θ = [d̂, m̂]


def setup(noise_std=1e-8, seed=0):
    """Reference, machine, and Ψ, Φ = S·G0·Ψ of the (wrong) nominal model, as plain arrays."""
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)
    C = pid_lowpass(100.0, 2.0, TS)
    machine = LinearTrial(ClosedLoop(mass_damper(M_TRUE, D_TRUE, TS), C), ref.r, noise_std=noise_std, seed=seed)
    nominal = ClosedLoop(mass_damper(M_NOM, D_NOM, TS), C)
    psi = BASIS.evaluate(ref)
    Phi = filter_basis(nominal, psi)[:, 0, :]
    return ref, machine, nominal, psi.values, Phi


def make_problem(ref, nominal, force_limit=None):
    """gpff_opt's criterion (9) with W_e = 1 and an optional force limit |f(k)| ≤ force_limit (N)."""
    return ILCBFProblem.from_closed_loop(nominal, BASIS, ref, force_limit=force_limit)


# %% [markdown]
# ## Step 1 — the force-limited update as a QP of your own
#
# With W_e = 1 and W_f = W_Δf = 0, criterion (9) predicted by (10) is
# V(θ) = ‖e_j − Φ(θ − θ_j)‖², and the actuator limit is |Ψθ| ≤ f_max on every sample.
# The closed form (12) ignores the limit; the QP respects it.

# %%
def force_limited_update(Phi, Psi, e_j, theta_j, f_max):
    """argmin_θ ‖e_j − Φ(θ − θ_j)‖²  subject to  −f_max ≤ (Ψθ)(k) ≤ f_max for all k.

    Parameters
    ----------
    Phi, Psi : ndarray, shape (N, n_theta)
    e_j : ndarray, shape (N,)
        Measured error of trial j (m).
    theta_j : ndarray, shape (n_theta,)
    f_max : float
        Force limit (N).

    Returns
    -------
    ndarray, shape (n_theta,)
        θ_{j+1}.
    """
    # TODO(student): goal — criterion (9) (W_e = 1, W_f = W_Δf = 0) predicted by (10) as a QP of
    # your own: minimise ‖e_j − Φ(θ − θ_j)‖² subject to |Ψ(k)θ| ≤ f_max on every sample k, with a
    # QP/convex package (not gpff_opt's solvers). The columns of Φ differ by orders of magnitude:
    # solve in scaled variables and a normalised objective. Out: θ_{j+1}, shape (n_theta,).
    raise NotImplementedError("goal — criterion (9) (W_e = 1, W_f = W_Δf = 0) predicted by (10) as a QP of your own: minimise ‖e_j − Φ(θ − θ_j)‖² subject to |Ψ(k)θ| ≤ f_max on every sample k, with a QP/convex package (not gpff_opt's solvers). The columns of Φ differ by orders of magnitude: solve in scaled variables and a normalised objective. Out: θ_{j+1}, shape (n_theta,).")


# %% [markdown]
# ## Step 2 — your own solver behind the common interface
#
# Every solver of gpff_opt receives the same small QP, `minimise ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u`
# (x the scaled parameters, rows of A the force limits at the samples that matter), and returns x.
# A plain function `fn(qp) -> x` is a solver too: `problem.solve(e_j, theta_j, solver=fn)`.
# gpff_opt then checks your answer (KKT conditions) and polishes it.

# %%
def my_qp_solver(qp):
    """Solve minimise ½xᵀPx + qᵀx subject to l ≤ Ax ≤ u.

    Parameters
    ----------
    qp : gpff_opt.tuning.QuadraticProgram
        ``qp.P`` (n, n), ``qp.q`` (n,), ``qp.A`` (m, n), ``qp.l``, ``qp.u`` (m,), with ±inf for a
        missing side.

    Returns
    -------
    ndarray, shape (n,)
    """
    # TODO(student): goal — your own solver of min ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u (an infinite side
    # is no constraint), accurate to ~1e-8: the checker scores the x you return as it is (an
    # independent KKT check and an exact oracle), and it must not call gpff_opt's solvers.
    # Out: x, shape (n,).
    raise NotImplementedError("goal — your own solver of min ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u (an infinite side is no constraint), accurate to ~1e-8: the checker scores the x you return as it is (an independent KKT check and an exact oracle), and it must not call gpff_opt's solvers. Out: x, shape (n,).")


# %% [markdown]
# ## Step 3 — swap solvers through one interface and time them
#
# `problem.solve(e_j, theta_j, solver=name)` accepts every registered name
# (`available_solvers()`: cvxpy + OSQP, OSQP directly, cvxpy + Clarabel, the closed form) and your
# function. Failures are a *status*, never a crash: the closed form reports `solver_error` when the
# force limit is active.

# %%
def compare_solvers(problem, e_j, theta_j, solvers, repeats=5):
    """Solve the same update with every solver and time it.

    Parameters
    ----------
    problem : ILCBFProblem
    e_j : ndarray, shape (N, 1)
    theta_j : ndarray, shape (n_theta,)
    solvers : dict
        Label → solver (a registered name or a callable such as ``my_qp_solver``).
    repeats : int
        Solves per solver; report the median wall time.

    Returns
    -------
    dict
        Label → ``{"theta": ndarray or None, "status": str, "seconds": float}`` (status is
        ``result.status.value``; θ is None when the solver failed).
    """
    # TODO(student): goal — one table of the same force-limited update by every solver: for each
    # label its θ (None when it failed), its status text and the median wall time of `repeats`
    # solves (set each solver up once, outside the timing). A failure is a status, not a zero.
    raise NotImplementedError('goal — one table of the same force-limited update by every solver: for each label its θ (None when it failed), its status text and the median wall time of `repeats` solves (set each solver up once, outside the timing). A failure is a status, not a zero.')


# %% [markdown]
# ## Step 4 — learning with the force limit
#
# `learn(trial, ILCBF(problem, solver=...), n_trials)` runs the loop of exercise 2 with the QP;
# every trial's feedforward respects the limit.

# %%
def learn_with_limit(trial, problem, n_trials, solver="cvxpy-clarabel"):
    """ILCBF with the force-limited ``problem``; returns gpff_opt's LearningHistory with records.

    Returns
    -------
    LearningHistory
        ``.theta`` (n_trials + 1, n_theta), ``.error_2norm`` (n_trials, 1), ``.records`` (the
        trials, with the applied ``f``).
    """
    # TODO(student): goal — the learning loop of exercise 2 on this force-limited problem with the
    # given solver, as gpff_opt's learning history that keeps every trial's record (the applied f).
    raise NotImplementedError("goal — the learning loop of exercise 2 on this force-limited problem with the given solver, as gpff_opt's learning history that keeps every trial's record (the applied f).")


# %% [markdown]
# ## Step 5 — predict, then run (graded)
#
# Answer before you run `main()` (its θ-plane figure and solver table show whether you were right).
#
# * `"active_rows"` — at the force-limited optimum of `main()` (f_max = 0.8 × the closed form's
#   peak force), which samples' limits are active? (a) one sample, at the peak force; (b) two
#   samples, a vertex of the polygon with θ_d ≠ 0; (c) every sample of the constant-acceleration
#   phases, because θ_d = 0 there.
# * `"large_n"` — would the ranking of the solvers hold for N = 10⁶ samples? (a) yes: the QP has n_θ
#   unknowns whatever N, and only the rows at the extremes of |Ψθ| are passed on; (b) no: the QP
#   grows with N, so the fastest solver changes; (c) only the closed form scales to 10⁶ samples.
# * `"closed_form_fails"` — why is "the closed form reports solver_error" better than returning
#   its unconstrained θ? (a) that θ would silently ask for more force than the amplifier gives: the
#   trial saturates and the next update learns from an error the model does not predict; (b) the
#   closed form is slower than a QP; (c) the closed form is inaccurate.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your predictions (a letter per key).
    raise NotImplementedError('replace with your predictions (a letter per key).')


# %% [markdown]
# ## Run it

# %%
def main():
    import matplotlib.pyplot as plt
    from scipy.spatial import ConvexHull

    ref, machine, nominal, Psi, Phi = setup()
    e0 = machine(np.zeros((Psi.shape[0], 1))).e[:, 0]
    th0 = np.zeros(2)
    free = make_problem(ref, nominal)
    th_cf = free.closed_form(e0[:, None], th0)
    peak = float(np.max(np.abs(Psi @ th_cf)))
    f_max = 0.8 * peak
    th_qp = force_limited_update(Phi, Psi, e0, th0, f_max)
    print(f"closed form (12): θ = [{th_cf[0]:.4f}, {th_cf[1]:.5f}], peak |f| = {peak:.2f} N")
    print(f"force limit {f_max:.2f} N: your QP θ = [{th_qp[0]:.4f}, {th_qp[1]:.5f}], "
          f"peak |f| = {np.max(np.abs(Psi @ th_qp)):.2f} N")

    # the θ-plane: cost contours and the feasible polygon (only the hull of the rows of ±Ψ matters)
    rows = np.vstack([Psi, -Psi])
    hull = rows[ConvexHull(rows).vertices]
    d = np.linspace(-20, 40, 241)
    m = np.linspace(0.0, 3.0, 241)
    D, M = np.meshgrid(d, m)
    TH = np.stack([D.ravel(), M.ravel()])
    target = e0 + Phi @ th0
    V = np.sum((target[:, None] - Phi @ TH) ** 2, axis=0).reshape(D.shape)
    F = np.max(np.abs(hull @ TH), axis=0).reshape(D.shape)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.contour(D, M, np.log10(V), levels=25, cmap="viridis", linewidths=0.8)
    ax.contourf(D, M, F <= f_max, levels=[0.5, 1.5], colors=["C1"], alpha=0.2)
    ax.contour(D, M, F, levels=[f_max], colors="C1")
    ax.plot(*th_cf, "k*", ms=12, label="closed form (12)")
    ax.plot(*th_qp, "r^", ms=9, label="QP with |f| ≤ f_max")
    ax.set_xlabel("θ_d [N·s/m]")
    ax.set_ylabel("θ_m [kg]")
    ax.legend(fontsize=8)
    ax.set_title("criterion (9) and the feasible set (shaded)")
    finish_figure(fig, "ex3_theta_plane")

    # solvers through one interface
    limited = make_problem(ref, nominal, force_limit=f_max)
    solvers = {name: name for name in available_solvers()}
    solvers["mine (SLSQP)"] = my_qp_solver
    table = compare_solvers(limited, e0[:, None], th0, solvers)
    for label, row in table.items():
        th = "—" if row["theta"] is None else f"[{row['theta'][0]:.6f}, {row['theta'][1]:.7f}]"
        print(f"{label:15s} {row['status']:19s} θ = {th:28s} {row['seconds'] * 1e3:8.2f} ms")
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    labels = list(table)
    ax.barh(labels, [table[k]["seconds"] * 1e3 for k in labels],
            color=["C0" if table[k]["status"] == "optimal" else "C3" for k in labels])
    ax.set_xlabel("wall time per force-limited update [ms] (red: failed)")
    ax.grid(alpha=0.3, axis="x")
    finish_figure(fig, "ex3_solver_times")

    # learning with and without the limit
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.4))
    for label, prob in (("no limit", free), (f"|f| ≤ {f_max:.0f} N", limited)):
        _, machine, _, _, _ = setup(seed=1)
        hist = learn_with_limit(machine, prob, 10)
        ax[0].semilogy(np.arange(1, 11), hist.error_2norm[:, 0], "o-", ms=3, label=label)
        ax[1].plot(np.arange(1, 11), [np.max(np.abs(r.f)) for r in hist.records], "o-", ms=3, label=label)
    ax[1].axhline(f_max, color="k", ls="--", lw=1)
    ax[0].set_xlabel("trial")
    ax[0].set_ylabel("‖e‖₂ [m]")
    ax[1].set_xlabel("trial")
    ax[1].set_ylabel("peak |f| [N]")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    finish_figure(fig, "ex3_learning_with_limit")
    show_figures()


# %%
if __name__ == "__main__":
    main()
