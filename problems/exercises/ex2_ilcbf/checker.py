"""Checker of exercise 2. Targets: a per-sample simulation of the feedback loop (for Φ = S·G0·Ψ),
eq. (12) written literally with lifted N×N matrices on small problems, and the library's learning
loop (for the trial-to-trial iteration and its limit)."""

from __future__ import annotations

import numpy as np

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import acceleration, back_and_forth, velocity
from gpff_opt.tuning import ILCBF, ILCBFProblem, ILCBFWeights, filter_basis, learn

from ..framework import Outcome, Step, as_array, call, fmt, random_mass_damper, rel_diff



def _sg0_by_simulation(G, C, f):
    """y = S·G0·f by simulating the loop sample by sample (r = 0, e = −y, u = f + C e)."""
    bG, aG, bC, aC = (np.asarray(x, float) for x in (G.num, G.den, C.num, C.den))
    N = f.size
    y, u, e, c = (np.zeros(N) for _ in range(4))
    for k in range(N):
        c_rest = sum(bC[i] * e[k - i] for i in range(1, bC.size) if k - i >= 0) \
            - sum(aC[i] * c[k - i] for i in range(1, aC.size) if k - i >= 0)
        y_rest = sum(bG[i] * u[k - i] for i in range(1, bG.size) if k - i >= 0) \
            - sum(aG[i] * y[k - i] for i in range(1, aG.size) if k - i >= 0)
        # y(k) aG0 = bG0 (f + c_rest − bC0 y(k)) + y_rest: the algebraic loop solved exactly
        y[k] = (bG[0] * (f[k] + c_rest) + y_rest) / (aG[0] + bG[0] * bC[0])
        e[k] = -y[k]
        c[k] = bC[0] * e[k] + c_rest
        u[k] = f[k] + c[k]
    return y


def _small_loop(rng):
    Ts = 1e-3
    m, d = float(rng.uniform(0.8, 3.0)), float(rng.uniform(1.0, 10.0))
    G, C = mass_damper(m, d, Ts), pid_lowpass(10.0, m * float(rng.uniform(0.8, 1.25)), Ts)
    ref = back_and_forth(float(rng.uniform(0.01, 0.03)), v_max=0.5, a_max=10.0, j_max=1e3, s_max=1e5, Ts=Ts,
                         dwell=0.05)
    return ClosedLoop(G, C), G, C, ref, Ts


def _lifted(rng, N):
    """A random stable causal filter as a lifted lower-triangular Toeplitz matrix."""
    h = np.zeros(N)
    h[0] = 1.0
    pole = float(rng.uniform(0.6, 0.95))
    for k in range(1, N):
        h[k] = pole * h[k - 1] + 0.1 * (rng.standard_normal() if k < 5 else 0.0)
    J = np.zeros((N, N))
    for k in range(N):
        J[k:, k] = h[: N - k]
    return J * float(rng.uniform(1e-3, 1e-1))


def _eq12_lifted(J, Psi, e, th, We, Wf, Wdf):
    """Eq. (12) literally: R, L, Q with N×N weights W = w·I and the lifted S·G0 = J."""
    N = J.shape[0]
    We_, Wf_, Wdf_ = We * np.eye(N), Wf * np.eye(N), Wdf * np.eye(N)
    R = Psi.T @ (J.T @ We_ @ J + Wf_ + Wdf_) @ Psi
    L = np.linalg.solve(R, Psi.T @ J.T @ We_)
    Q = np.linalg.solve(R, Psi.T @ (J.T @ We_ @ J + Wdf_) @ Psi)
    return L, Q


def step_filtered_basis(student, ctx):
    loop, G, C, ref, Ts = _small_loop(ctx.rng(1))
    Psi = (velocity(0) + acceleration(0)).evaluate(ref).values
    Phi = as_array(call(student, "filtered_basis", loop, Psi.copy()), "filtered_basis(loop, Psi)", (Psi.shape[0], 2))
    Phi_ref = np.column_stack([_sg0_by_simulation(G, C, Psi[:, c]) for c in range(2)])
    err = max(rel_diff(Phi[:, c], Phi_ref[:, c]) for c in range(2))
    tol = 1e-6
    return Outcome(err <= tol, f"largest column-wise ‖Φ − Φ_ref‖/‖Φ_ref‖ = {err:.2e} (N = {Psi.shape[0]})",
                   f"≤ {tol:g}; Φ_ref from a sample-by-sample simulation of the loop with f = each column of Ψ")


def step_update(student, ctx):
    rng = ctx.rng(2)
    worst, cases = 0.0, []
    for case in ("We only", "We, Wf", "We, Wf, Wdf"):
        N, n = 120, int(rng.integers(2, 4))
        J = _lifted(rng, N)
        Psi = rng.standard_normal((N, n)) * np.logspace(0, 2, n)
        Phi = J @ Psi
        e = rng.standard_normal(N) * 1e-4
        th = rng.standard_normal(n)
        We = float(rng.uniform(0.5, 2.0))
        w0 = np.trace(Phi.T @ Phi) / np.trace(Psi.T @ Psi)
        Wf = float(rng.uniform(0.1, 1.0)) * w0 if case != "We only" else 0.0
        Wdf = float(rng.uniform(0.1, 1.0)) * w0 if case == "We, Wf, Wdf" else 0.0
        L, Q = _eq12_lifted(J, Psi, e, th, We, Wf, Wdf)
        want = L @ e + Q @ th
        got = as_array(call(student, "ilcbf_update", e.copy(), th.copy(), Phi.copy(), Psi.copy(), We, Wf, Wdf),
                       "ilcbf_update(...)", (n,))
        d = rel_diff(got, want)
        worst = max(worst, d)
        cases.append(f"{case}: {d:.1e}")
    tol = 1e-8
    return Outcome(worst <= tol, "‖θ − θ_ref‖/‖θ_ref‖ — " + "; ".join(cases),
                   f"≤ {tol:g}; θ_ref = L e_j + Q θ_j of eq. (12) with lifted N×N matrices (N = 120)")


def step_library(student, ctx):
    rng = ctx.rng(3)
    loop, G, C, ref, Ts = _small_loop(rng)
    basis = velocity(0) + acceleration(0)
    Psi = basis.evaluate(ref).values
    Phi = np.column_stack([_sg0_by_simulation(G, C, Psi[:, c]) for c in range(2)])
    e = loop.error(ref.r)[:, 0] + 1e-6 * rng.standard_normal(Psi.shape[0])
    th = np.array([float(rng.uniform(0, 5)), float(rng.uniform(0.5, 3))])
    w0 = np.trace(Phi.T @ Phi) / np.trace(Psi.T @ Psi)
    We, Wf, Wdf = 1.0, 0.05 * w0, 0.2 * w0
    R = We * Phi.T @ Phi + (Wf + Wdf) * Psi.T @ Psi
    want = np.linalg.solve(R, We * Phi.T @ e + (We * Phi.T @ Phi + Wdf * Psi.T @ Psi) @ th)
    got = as_array(call(student, "library_update", loop, basis, ref, e.copy(), th.copy(), We, Wf, Wdf),
                   "library_update(...)", (2,))
    d = rel_diff(got, want)
    tol = 1e-6
    return Outcome(d <= tol, f"θ_(j+1) = {fmt(got, 7)}, relative difference {d:.1e}",
                   f"{fmt(want, 7)} within {tol:g} (eq. (12) with Φ from a sample-by-sample loop simulation)")


def _machine(rng, noise_std=0.0):
    ref, true, nominal, basis, psi, m, d = random_mass_damper(rng)
    trial = LinearTrial(true, ref.r, noise_std=noise_std, seed=0)
    return trial, true, nominal, basis, psi, ref, np.array([d, m])


def step_run(student, ctx):
    trial, true, nominal, basis, psi, ref, theta_true = _machine(ctx.rng(4))
    Psi = psi.values
    Phi0 = filter_basis(nominal, psi)[:, 0, :]
    n = 8
    out = call(student, "run_ilcbf", trial, Phi0.copy(), Psi.copy(), n, 1.0, 0.0, 0.0)
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"returned {type(out).__name__}", "a pair (thetas, norms)",
                       "return thetas, norms (two arrays)")
    thetas = as_array(out[0], "thetas", (n + 1, 2))
    norms = as_array(out[1], "norms", (n,))
    hist = learn(LinearTrial(true, ref.r, noise_std=0.0), ILCBF(ILCBFProblem(psi, Phi0[:, None, :])), n)
    d_theta = max(rel_diff(thetas[j], hist.theta[j]) if j else float(np.linalg.norm(thetas[0])) for j in range(n + 1))
    d_norm = rel_diff(norms, hist.error_2norm[:, 0])
    d_true = rel_diff(thetas[-1], theta_true)
    tol, tol_true = 1e-6, 1e-6
    ok = d_theta <= tol and d_norm <= tol and d_true <= tol_true
    hint = ""
    if d_theta > tol and float(np.linalg.norm(thetas[0])) > 0:
        hint = "thetas[0] must be θ_0 = 0 (the first trial runs without feedforward)"
    return Outcome(ok, f"largest trial-by-trial difference to gpff_opt.tuning.learn: θ {d_theta:.1e}, ‖e‖₂ {d_norm:.1e}; "
                       f"θ_{n} = {fmt(thetas[-1], 7)}",
                   f"≤ {tol:g}, and θ_{n} within {tol_true:g} of the hidden machine's θ = {fmt(theta_true, 7)} "
                   "(noise-free, nominal model 20–40 % off)", hint=hint)


def step_iteration(student, ctx):
    rng = ctx.rng(5)
    N, n = 100, 2
    J0 = _lifted(rng, N)
    Jt = J0 @ (np.eye(N) + 0.3 * _lifted(rng, N) / np.max(np.abs(_lifted(rng, N))))  # a different "true" loop
    Psi = rng.standard_normal((N, n)) * np.array([1.0, 30.0])
    Phi0, Phit = J0 @ Psi, Jt @ Psi
    w0 = np.trace(Phi0.T @ Phi0) / np.trace(Psi.T @ Psi)
    We, Wf, Wdf = 1.0, 0.1 * w0, 0.3 * w0
    L, Q = _eq12_lifted(J0, Psi, None, None, We, Wf, Wdf)
    want = Q - L @ Jt @ Psi
    got = as_array(call(student, "iteration_matrix", Phi0.copy(), Phit.copy(), Psi.copy(), We, Wf, Wdf),
                   "iteration_matrix(...)", (n, n))
    d = rel_diff(got, want)
    tol = 1e-8
    rho = float(np.max(np.abs(np.linalg.eigvals(want))))
    return Outcome(d <= tol, f"‖A − A_ref‖/‖A_ref‖ = {d:.1e} (ρ(A_ref) = {rho:.3f})",
                   f"≤ {tol:g}; A_ref = Q − L·S·G·Ψ with L, Q of eq. (12) in lifted form")


def step_fixed_point(student, ctx):
    trial, true, nominal, basis, psi, ref, theta_true = _machine(ctx.rng(6))
    Psi = psi.values
    Phi0 = filter_basis(nominal, psi)[:, 0, :]
    Phit = filter_basis(true, psi)[:, 0, :]
    e0 = trial(np.zeros((Psi.shape[0], 1))).e[:, 0]
    w0 = np.trace(Phi0.T @ Phi0) / np.trace(Psi.T @ Psi)
    We, Wf, Wdf = 1.0, 0.02 * w0, 0.2 * w0
    got = as_array(call(student, "converged_theta", Phi0.copy(), Phit.copy(), Psi.copy(), e0.copy(), We, Wf, Wdf),
                   "converged_theta(...)", (2,))
    prob = ILCBFProblem(psi, Phi0[:, None, :], weights=ILCBFWeights(We=We, Wf=Wf, Wdf=Wdf))
    hist = learn(LinearTrial(true, ref.r, noise_std=0.0), ILCBF(prob), 80)
    want = hist.theta[-1]
    d = rel_diff(got, want)
    tol = 1e-6
    bias = want / theta_true - 1
    return Outcome(d <= tol, f"θ_∞ = {fmt(got, 7)}, relative difference {d:.1e}",
                   f"{fmt(want, 7)} within {tol:g}: θ after 80 trials of gpff_opt's ILCBF with W_f = 0.02·w0, "
                   f"W_Δf = 0.2·w0 (bias from W_f: {100 * bias[0]:.2f} %, {100 * bias[1]:.2f} %)")


STEPS = [
    Step("Φ = S·G0·Ψ, column by column", step_filtered_basis,
         "Φ equal to a sample-by-sample loop simulation within 1e-6",
         "np.column_stack([loop.filter_process_sensitivity(Psi[:, c]) for c in range(Psi.shape[1])])"),
    Step("the ILCBF update, eq. (12)", step_update,
         "θ_(j+1) equal to L e_j + Q θ_j of eq. (12) (lifted) within 1e-8",
         "R = We·ΦᵀΦ + (Wf + Wdf)·ΨᵀΨ; θ = solve(R, We·Φᵀe_j + (We·ΦᵀΦ + Wdf·ΨᵀΨ) θ_j) — W_f enters R only, "
         "W_Δf both R and Q"),
    Step("the same update with gpff_opt's ILCBFProblem", step_library,
         "θ_(j+1) equal to eq. (12) within 1e-6",
         "ILCBFProblem.from_closed_loop(loop, basis, ref, weights=ILCBFWeights(We=We, Wf=Wf, Wdf=Wdf))"
         ".solve(e_j.reshape(-1, 1), theta_j).theta"),
    Step("learning trial after trial", step_run,
         "θ_j and ‖e_j‖₂ equal to gpff_opt's learning loop; θ converged to the hidden machine",
         "start from θ_0 = 0; in trial j apply f = Ψθ_j, measure e_j, then θ_(j+1) = ilcbf_update(e_j, θ_j, …); "
         "thetas has n_trials + 1 rows"),
    Step("the iteration matrix A = Q − L·Φ_true", step_iteration,
         "A equal to the lifted Q − L·S·G·Ψ within 1e-8",
         "with R as in eq. (12) built from Φ0: L = R⁻¹·We·Φ0ᵀ, Q = R⁻¹(We·Φ0ᵀΦ0 + Wdf·ΨᵀΨ); A = Q − L·Φ_true"),
    Step("the limit θ_∞ = (I − A)⁻¹ L e_0", step_fixed_point,
         "θ_∞ equal to θ after 80 trials of the library's ILCBF within 1e-6",
         "θ_∞ solves θ = L e_0 + A θ: np.linalg.solve(np.eye(n) − A, L @ e0)"),
]
