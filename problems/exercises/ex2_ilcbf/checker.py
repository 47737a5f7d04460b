"""Checker of exercise 2. Targets: a per-sample simulation of the feedback loop (for Φ = S·G0·Ψ),
eq. (12) written literally with lifted N×N matrices on small problems, and the library's learning
loop (for the trial-to-trial iteration and its limit). Hidden machines' θ appear only in lecturer
mode; typical mistakes (Φ's sign, S instead of S·G0, W_Δf missing in Q, W_f in Q, the error's
sign, θ_0 ≠ 0, A from the nominal model only) are named in the hint."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import acceleration, back_and_forth, velocity
from gpff_opt.tuning import ILCBF, ILCBFProblem, ILCBFWeights, filter_basis, learn

from ..framework import Outcome, Question, Step, as_array, call, closest, fmt, questions_step, random_mass_damper, \
    rel_diff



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
    mistake = closest(Phi, {
        "Φ has the wrong sign: Φ = +S·G0·Ψ (the minus sign is in e_{j+1} = e_j − Φ Δθ)": -Phi_ref,
        "Φ is filtered by the sensitivity S only; the force acts through the process sensitivity S·G0":
            np.column_stack([loop.filter_sensitivity(Psi[:, c]) for c in range(2)]),
        "the columns of Φ are swapped: column c belongs to column c of Ψ": Phi_ref[:, ::-1],
    }, 1e-6)
    return Outcome(err <= tol, f"largest column-wise ‖Φ − Φ_ref‖/‖Φ_ref‖ = {err:.2e} (N = {Psi.shape[0]})",
                   f"≤ {tol:g}; Φ_ref from a sample-by-sample simulation of the loop with f = each column of Ψ",
                   hint=mistake or "")


def step_update(student, ctx):
    rng = ctx.rng(2)
    worst, cases, mistake = 0.0, [], None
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
        if d > 1e-8 and mistake is None:
            H, Gm = We * Phi.T @ Phi, Psi.T @ Psi
            R = H + (Wf + Wdf) * Gm
            mistake = closest(got, {
                "W_Δf is missing in Q: the change penalty keeps θ_{j+1} close to θ_j": np.linalg.solve(
                    R, We * Phi.T @ e + H @ th),
                "W_f belongs to R only: it pulls f towards zero, not towards f_j": np.linalg.solve(
                    R, We * Phi.T @ e + (H + (Wf + Wdf) * Gm) @ th),
                "W_f is missing in R": np.linalg.solve(H + Wdf * Gm, We * Phi.T @ e + (H + Wdf * Gm) @ th),
                "the measured error enters with the wrong sign: a positive error asks for more force":
                    np.linalg.solve(R, -We * Phi.T @ e + (H + Wdf * Gm) @ th),
            }, 1e-6)
    tol = 1e-8
    return Outcome(worst <= tol, "‖θ − θ_ref‖/‖θ_ref‖ — " + "; ".join(cases),
                   f"≤ {tol:g}; θ_ref = L e_j + Q θ_j of eq. (12) with lifted N×N matrices (N = 120)",
                   hint=mistake or "")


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
    return Outcome(d <= tol, f"relative difference to the checker's θ_(j+1): {d:.1e}",
                   f"≤ {tol:g} (eq. (12) with Φ from a sample-by-sample loop simulation)",
                   lecturer=f"student θ = {fmt(got, 7)}, reference {fmt(want, 7)}")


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
    elif d_norm > tol and rel_diff(norms[1:], hist.error_2norm[:-1, 0]) <= tol:
        hint = "norms are shifted by one trial: ‖e_j‖₂ belongs to the trial that ran with θ_j"
    return Outcome(ok, f"largest trial-by-trial difference to gpff_opt.tuning.learn: θ {d_theta:.1e}, ‖e‖₂ {d_norm:.1e}; "
                       f"θ_{n} off the hidden machine's θ by {d_true:.1e} (relative)",
                   f"≤ {tol:g}, and θ_{n} within {tol_true:g} of the hidden machine's θ "
                   "(noise-free, nominal model 20–40 % off)", hint=hint,
                   lecturer=f"hidden θ = {fmt(theta_true, 7)}, student θ_{n} = {fmt(thetas[-1], 7)}")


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
    mistake = closest(got, {
        "A uses the nominal Φ0 twice: L and Q come from the model, but the error comes from the true machine "
        "(Φ_true)": Q - L @ J0 @ Psi,
        "A has the wrong sign of its L·Φ_true part": Q + L @ Jt @ Psi,
    }, 1e-6)
    return Outcome(d <= tol, f"‖A − A_ref‖/‖A_ref‖ = {d:.1e}",
                   f"≤ {tol:g}; A_ref = Q − L·S·G·Ψ with L, Q of eq. (12) in lifted form", hint=mistake or "",
                   lecturer=f"ρ(A_ref) = {rho:.3f}")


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
    hint = ""
    if rel_diff(got, theta_true) <= 1e-6:
        hint = "that is the machine's θ: with W_f > 0 the limit is biased towards 0 — compute the fixed point"
    return Outcome(d <= tol, f"relative difference to θ after 80 trials: {d:.1e}",
                   f"≤ {tol:g}: θ after 80 trials of gpff_opt's ILCBF with W_f = 0.02·w0, W_Δf = 0.2·w0", hint=hint,
                   lecturer=f"θ_∞ = {fmt(want, 7)}, student {fmt(got, 7)}; bias from W_f: {100 * bias[0]:.2f} %, "
                            f"{100 * bias[1]:.2f} %")


@lru_cache(maxsize=1)
def _three_times_heavy():
    """The machine of the exercise's main() (15 Hz PID on 2 kg, 10 N·s/m, a 5 mm move) with a
    nominal model 3× too heavy: ρ(A) and θ_∞ for (W_f, W_Δf) = (0, 0), (w0, 0), (0, w0)."""
    Ts = 1e-4
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.02)
    C = pid_lowpass(15.0, 2.0, Ts)
    true, nom = ClosedLoop(mass_damper(2.0, 10.0, Ts), C), ClosedLoop(mass_damper(6.0, 10.0, Ts), C)
    psi = (velocity(0) + acceleration(0)).evaluate(ref)
    Psi = psi.values
    P0, Pt = filter_basis(nom, psi)[:, 0, :], filter_basis(true, psi)[:, 0, :]
    e0 = true.error(ref.r)[:, 0]
    G, H0 = Psi.T @ Psi, P0.T @ P0
    w0 = np.trace(H0) / np.trace(G)
    out = {}
    for key, (wf, wdf) in {"none": (0.0, 0.0), "wf": (w0, 0.0), "wdf": (0.0, w0)}.items():
        R = H0 + (wf + wdf) * G
        A = np.linalg.solve(R, H0 + wdf * G - P0.T @ Pt)
        th = np.linalg.solve(np.eye(2) - A, np.linalg.solve(R, P0.T @ e0))
        out[key] = (float(np.max(np.abs(np.linalg.eigvals(A)))), float(rel_diff(th, [10.0, 2.0])))
    return out


def _behaviour(key):
    rho, bias = _three_times_heavy()[key]
    if rho >= 1:
        return "diverges"
    return "unbiased" if bias < 1e-6 else "biased"


QUESTIONS = [
    Question("rho_3x", "ρ(A) with W_f = W_Δf = 0 when the nominal mass is 3× the true mass",
             lambda ctx: _three_times_heavy()["none"][0], rtol=0.1,
             rubric="A = I − (Φ0ᵀΦ0)⁻¹Φ0ᵀΦ_true; above the 15 Hz bandwidth Φ ∝ 1/m, so the step is ~1/3 of the "
                    "needed one at low and the ratio m0/m = 3 at high frequencies: an eigenvalue near 1 − 3·(share), "
                    "≈ −1.27. Accept answers from the formula or from ex2_robustness.png (within 10 %)."),
    Question("converges_3x", "ILCBF with that model and W_f = W_Δf = 0",
             lambda ctx: {"unbiased": "a", "biased": "b", "diverges": "c"}[_behaviour("none")],
             choices={"a": "converges to the true θ", "b": "converges, but to a biased θ", "c": "diverges"},
             rubric="ρ(A) > 1: the error grows trial after trial (ex2_divergence.png), the model's overestimated "
                    "mass makes every update overshoot."),
    Question("with_wf", "the same with W_f = w0",
             lambda ctx: {"diverges": "a", "biased": "b", "unbiased": "c"}[_behaviour("wf")],
             choices={"a": "still diverges", "b": "converges, θ_∞ biased towards 0", "c": "converges to the true θ"},
             rubric="W_f enlarges R only, shortening every step: ρ(A) < 1, but the fixed point solves "
                    "(Φ0ᵀΦ + W_f ΨᵀΨ)θ = Φ0ᵀe0, pulled towards 0 — robustness costs bias (paper, Section III-C)."),
    Question("with_wdf", "the same with W_Δf = w0 (W_f = 0)",
             lambda ctx: {"diverges": "a", "unbiased": "b", "biased": "c"}[_behaviour("wdf")],
             choices={"a": "still diverges", "b": "converges to the true θ", "c": "converges, θ_∞ biased towards 0"},
             rubric="W_Δf appears in R and in Q: it damps the steps (here enough for ρ < 1) but leaves the fixed "
                    "point unchanged, (I − A) = R⁻¹Φ0ᵀΦ_true ⇒ θ_∞ = θ_true. Slower, unbiased, averages noise."),
]

STEPS = [
    Step("Φ = S·G0·Ψ, column by column", step_filtered_basis,
         "Φ equal to a sample-by-sample loop simulation within 1e-6",
         "each column of Φ is the response of the error-free loop to one column of Ψ through S·G0",
         hints=("Φ says how much one unit of each parameter changes the error",
                "Φ[:, c] = S·G0 Ψ[:, c] for every column c; shape (N, n_theta), filtered signal by signal, "
                "never a lifted N×N matrix",
                "the loop object filters one signal of shape (N,) through S·G0 (see the 'loop' docstring); "
                "do it per column and stack the results as columns")),
    Step("the ILCBF update, eq. (12)", step_update,
         "θ_(j+1) equal to L e_j + Q θ_j of eq. (12) (lifted) within 1e-8",
         "with scalar weights every matrix of (12) reduces to Gram matrices of Φ and Ψ; W_f enters R only, "
         "W_Δf both R and Q",
         hints=("(12) is the minimiser of the quadratic (9): set its gradient in θ_{j+1} to zero",
                "R = W_e ΦᵀΦ + (W_f + W_Δf) ΨᵀΨ, L e_j = R⁻¹ W_e Φᵀ e_j, Q θ_j = R⁻¹ (W_e ΦᵀΦ + W_Δf ΨᵀΨ) θ_j; "
                "all n_theta × n_theta",
                "one call of numpy.linalg.solve with R and the sum W_e Φᵀe_j + (W_e ΦᵀΦ + W_Δf ΨᵀΨ) θ_j")),
    Step("the same update with gpff_opt's ILCBFProblem", step_library,
         "θ_(j+1) equal to eq. (12) within 1e-6",
         "the library holds criterion (9) of one position; build it from the loop, the basis and the reference",
         hints=("the library's criterion object for one position is ILCBFProblem; its weights are ILCBFWeights",
                "build it from the closed loop, the basis and the reference (a class method does it), then solve "
                "it for e_j of shape (N, 1) and θ_j",
                "ILCBFProblem.from_closed_loop(...) with weights=ILCBFWeights(We=…, Wf=…, Wdf=…); the result of "
                ".solve(e, θ) has .theta")),
    Step("learning trial after trial", step_run,
         "θ_j and ‖e_j‖₂ equal to gpff_opt's learning loop; θ converged to the hidden machine",
         "θ_0 = 0; trial j runs with f_j = Ψθ_j, its error gives θ_(j+1) by your update of step 2",
         hints=("measure, update, repeat: the learning of Section III-C",
                "for j = 0 … n−1: f_j = Ψ θ_j (N,), e_j = the trial's error (N,), store ‖e_j‖₂ and θ_{j+1}; "
                "thetas has n + 1 rows",
                "the trial takes f as a column f[:, None] and its record's .e is (N, 1); call your ilcbf_update "
                "with the error's only column")),
    Step("the iteration matrix A = Q − L·Φ_true", step_iteration,
         "A equal to the lifted Q − L·S·G·Ψ within 1e-8",
         "on a noise-free machine e_j = e_0 − Φ_true θ_j; insert it into (12)",
         hints=("the update uses the model, the error comes from the machine",
                "θ_{j+1} = L(e_0 − Φ_true θ_j) + Q θ_j ⇒ A = Q − L Φ_true, with L = R⁻¹W_e Φ0ᵀ (n_theta × N) and "
                "Q = R⁻¹(W_e Φ0ᵀΦ0 + W_Δf ΨᵀΨ)",
                "never form L explicitly: R⁻¹(W_e Φ0ᵀ Φ_true) is one solve with R")),
    Step("the limit θ_∞ = (I − A)⁻¹ L e_0", step_fixed_point,
         "θ_∞ equal to θ after 80 trials of the library's ILCBF within 1e-6",
         "the limit is the fixed point of θ = L e_0 + A θ",
         hints=("a converging linear iteration ends where it stops moving",
                "(I − A) θ_∞ = L e_0 with L e_0 = R⁻¹ W_e Φ0ᵀ e_0 and A from step 5; shape (n_theta,)",
                "two solves: one with R for L e_0, one with I − A")),
    questions_step(QUESTIONS, "predictions: a model 3× too heavy"),
]
