"""Exercise 2 — ILCBF on one axis: the weights W_e, W_f, W_Δf, convergence, robustness to a wrong
nominal model.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise2.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 2 exercise2.py        # checks every step: pass/fail, numbers, hints

The full text of the exercise is in exercise2.md (and in the notebook's first cell).
"""

# %%
import numpy as np

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import acceleration, back_and_forth, velocity
from gpff_opt.tuning import ILCBFProblem, ILCBFWeights
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"       # your student id (`gpff exercise start 2 DIR --student-id ID` writes it)
TS = 1e-4
M_TRUE, D_TRUE = 2.0, 10.0      # the machine (kg, N·s/m)
M_NOM, D_NOM = 2.4, 7.0         # the nominal model G0 used by ILCBF: deliberately wrong
BANDWIDTH_HZ = 15.0             # a soft machine: its feedback bandwidth is low
BASIS = velocity(0) + acceleration(0)   # θ = [d̂, m̂], f = Ψθ = d̂·δr + m̂·δ²r


def setup(noise_std=1e-8, seed=0, m_nominal=M_NOM, d_nominal=D_NOM):
    """Reference, machine (a trial), nominal loop and Ψ of the exercise."""
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)
    C = pid_lowpass(BANDWIDTH_HZ, M_TRUE, TS)
    machine = LinearTrial(ClosedLoop(mass_damper(M_TRUE, D_TRUE, TS), C), ref.r, noise_std=noise_std, seed=seed)
    nominal = ClosedLoop(mass_damper(m_nominal, d_nominal, TS), C)
    Psi = BASIS.evaluate(ref).values            # (N, 2): columns δr, δ²r
    return ref, machine, nominal, Psi


# %% [markdown]
# ## Step 1 — Φ = S·G0·Ψ: what one unit of each parameter does to the error
#
# Eq. (10): e_{j+1} = e_j − S G0 (f_{j+1} − f_j) and f = Ψθ, so a change Δθ changes the error by
# −Φ Δθ with Φ = S G0 Ψ, one column per parameter, filtered once (never an N×N matrix).

# %%
def filtered_basis(loop, Psi):
    """Φ = S·G0·Ψ, column by column.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal loop; ``loop.filter_process_sensitivity(x)`` filters a signal x (N,) through S·G0.
    Psi : ndarray, shape (N, n_theta)

    Returns
    -------
    ndarray, shape (N, n_theta)
        Φ (m per unit of each parameter).
    """
    # TODO(student): goal — Φ = S·G0·Ψ of eq. (10): what a unit change of each parameter does to
    # the error (with a minus sign, e_{j+1} = e_j − Φ Δθ). Every column of Ψ is filtered through the
    # process sensitivity S·G0 of this loop, once; never an N×N matrix. Out: shape (N, n_theta).
    ### BEGIN SOLUTION
    Psi = np.asarray(Psi, dtype=float)
    return np.column_stack([loop.filter_process_sensitivity(Psi[:, c]) for c in range(Psi.shape[1])])
    ### END SOLUTION


# %% [markdown]
# ## Step 2 — the update (12)
#
# θ_{j+1} = L e_j + Q θ_j with R = Ψᵀ(G0ᵀSᵀW_e S G0 + W_f + W_Δf)Ψ, L = R⁻¹ΨᵀG0ᵀSᵀW_e and
# Q = R⁻¹Ψᵀ(G0ᵀSᵀW_e S G0 + W_Δf)Ψ. With scalar weights and Φ = S G0 Ψ these are small
# n_θ × n_θ matrices: ΦᵀΦ, ΨᵀΨ.

# %%
def ilcbf_update(e_j, theta_j, Phi, Psi, We=1.0, Wf=0.0, Wdf=0.0):
    """One ILCBF update, eq. (12), with scalar weights.

    Parameters
    ----------
    e_j : ndarray, shape (N,)
        Measured error of trial j (m).
    theta_j : ndarray, shape (n_theta,)
        Parameters of trial j.
    Phi, Psi : ndarray, shape (N, n_theta)
        Φ = S G0 Ψ of the nominal model, and Ψ.
    We, Wf, Wdf : float
        W_e > 0 (1/m²), W_f ≥ 0 and W_Δf ≥ 0 (1/N²).

    Returns
    -------
    ndarray, shape (n_theta,)
        θ_{j+1}.
    """
    # TODO(student): goal — θ_{j+1} = L e_j + Q θ_j of eq. (12), the minimiser of criterion (9)
    # with scalar weights. Write R, L, Q of (12) in terms of the n_theta × n_theta Gram matrices of
    # Φ and Ψ (Φ = S G0 Ψ); solve with R rather than inverting it. Out: shape (n_theta,).
    ### BEGIN SOLUTION
    e_j = np.asarray(e_j, dtype=float).reshape(-1)
    theta_j = np.asarray(theta_j, dtype=float).reshape(-1)
    H_e = We * Phi.T @ Phi
    G = Psi.T @ Psi
    R = H_e + (Wf + Wdf) * G
    return np.linalg.solve(R, We * Phi.T @ e_j + (H_e + Wdf * G) @ theta_j)
    ### END SOLUTION


# %% [markdown]
# ## Step 3 — the same update with gpff_opt
#
# `ILCBFProblem` holds criterion (9) at one position; `problem.solve(e_j, theta_j)` returns a
# result whose `.theta` is θ_{j+1} (the closed form (12) when there are no constraints).

# %%
def library_update(loop, basis, ref, e_j, theta_j, We=1.0, Wf=0.0, Wdf=0.0):
    """θ_{j+1} from gpff_opt: ``ILCBFProblem.from_closed_loop(loop, basis, ref, weights=...)``.

    Returns
    -------
    ndarray, shape (n_theta,)
    """
    # TODO(student): goal — the same θ_{j+1} as step 2, from the library: criterion (9) of this
    # loop, basis and reference as a gpff_opt ILCBFProblem with these weights, solved for the
    # measured error (a column, shape (N, 1)) and θ_j. Out: shape (n_theta,).
    ### BEGIN SOLUTION
    problem = ILCBFProblem.from_closed_loop(loop, basis, ref, weights=ILCBFWeights(We=We, Wf=Wf, Wdf=Wdf))
    return problem.solve(np.asarray(e_j, dtype=float).reshape(-1, 1), theta_j).theta
    ### END SOLUTION


# %% [markdown]
# ## Step 4 — learning, trial after trial
#
# Trial j applies f_j = Ψθ_j, measures e_j, and your update gives θ_{j+1}. Start from θ_0 = 0
# (no feedforward).

# %%
def run_ilcbf(trial, Phi, Psi, n_trials, We=1.0, Wf=0.0, Wdf=0.0):
    """Run ``n_trials`` trials of ILCBF with :func:`ilcbf_update`.

    Parameters
    ----------
    trial : gpff_opt Trial
        ``trial(f)`` with f of shape (N, 1) returns a record with ``.e`` (N, 1).
    Phi, Psi : ndarray, shape (N, n_theta)
    n_trials : int
    We, Wf, Wdf : float

    Returns
    -------
    thetas : ndarray, shape (n_trials + 1, n_theta)
        θ_0 = 0, θ_1, …, θ_n (trial j used ``thetas[j]``).
    norms : ndarray, shape (n_trials,)
        ‖e_j‖₂ of every trial (m).
    """
    # TODO(student): goal — the learning loop of Section III-C: trial j applies f_j = Ψθ_j, measures
    # e_j, and the update of step 2 gives θ_{j+1}; θ_0 = 0 (no feedforward). Out: thetas of shape
    # (n_trials + 1, n_theta), norms ‖e_j‖₂ of shape (n_trials,).
    ### BEGIN SOLUTION
    theta = np.zeros(Psi.shape[1])
    thetas, norms = [theta], []
    for _ in range(n_trials):
        rec = trial((Psi @ theta)[:, None])
        e = rec.e[:, 0]
        norms.append(float(np.linalg.norm(e)))
        theta = ilcbf_update(e, theta, Phi, Psi, We, Wf, Wdf)
        thetas.append(theta)
    return np.array(thetas), np.array(norms)
    ### END SOLUTION


# %% [markdown]
# ## Step 5 — why it converges: the iteration matrix
#
# On a noise-free machine e_j = e_0 − Φ_true θ_j (Φ_true = S G Ψ of the *true* plant), so (12) gives
# θ_{j+1} = L e_0 + (Q − L Φ_true) θ_j. The iteration matrix A = Q − L Φ_true decides everything:
# ILCBF converges iff its spectral radius ρ(A) < 1, and it converges to θ_∞ = (I − A)⁻¹ L e_0.

# %%
def iteration_matrix(Phi0, Phi_true, Psi, We=1.0, Wf=0.0, Wdf=0.0):
    """A = Q − L·Φ_true of the update (12) on a noise-free machine.

    Parameters
    ----------
    Phi0 : ndarray, shape (N, n_theta)
        Φ of the nominal model (used by the update).
    Phi_true : ndarray, shape (N, n_theta)
        Φ of the true machine.
    Psi : ndarray, shape (N, n_theta)
    We, Wf, Wdf : float

    Returns
    -------
    ndarray, shape (n_theta, n_theta)
    """
    # TODO(student): goal — the iteration matrix A = Q − L·Φ_true: L and Q of eq. (12) come from the
    # nominal model (Φ0), the error the machine returns from the true one. Out: (n_theta, n_theta).
    ### BEGIN SOLUTION
    G = Psi.T @ Psi
    H0 = We * Phi0.T @ Phi0
    R = H0 + (Wf + Wdf) * G
    return np.linalg.solve(R, H0 + Wdf * G) - np.linalg.solve(R, We * Phi0.T @ Phi_true)
    ### END SOLUTION


# %% [markdown]
# ## Step 6 — where it converges to: the fixed point θ_∞
#
# With W_f = 0 and an error that Ψ can explain completely, θ_∞ is the true θ whatever the nominal
# model; W_f > 0 pulls θ_∞ towards zero (robustness costs bias).

# %%
def converged_theta(Phi0, Phi_true, Psi, e0, We=1.0, Wf=0.0, Wdf=0.0):
    """θ_∞ = (I − A)⁻¹ L e_0, the limit of ILCBF on a noise-free machine.

    Parameters
    ----------
    Phi0, Phi_true, Psi : ndarray, shape (N, n_theta)
    e0 : ndarray, shape (N,)
        Error of the trial without feedforward (m).
    We, Wf, Wdf : float

    Returns
    -------
    ndarray, shape (n_theta,)
    """
    # TODO(student): goal — the fixed point θ_∞ of θ_{j+1} = L e_0 + A θ_j (steps 2 and 5).
    # Out: shape (n_theta,).
    ### BEGIN SOLUTION
    A = iteration_matrix(Phi0, Phi_true, Psi, We, Wf, Wdf)
    R = We * Phi0.T @ Phi0 + (Wf + Wdf) * Psi.T @ Psi
    Le0 = np.linalg.solve(R, We * Phi0.T @ np.asarray(e0, dtype=float).reshape(-1))
    return np.linalg.solve(np.eye(A.shape[0]) - A, Le0)
    ### END SOLUTION


# %% [markdown]
# ## Step 7 — predict, then run (graded)
#
# Answer before you run `main()`; its figures `ex2_divergence.png` and `ex2_robustness.png`
# then show whether you were right. The machine is the one of `setup()` (15 Hz feedback).
#
# * `"rho_3x"` — ρ(A) with W_f = W_Δf = 0 when the nominal mass is 3× the true mass (nominal
#   damping exact). A number, scored within 10 %.
# * `"converges_3x"` — ILCBF with that model and W_f = W_Δf = 0: (a) converges to the true θ,
#   (b) converges, but to a biased θ, (c) diverges.
# * `"with_wf"` — the same with W_f = w0: (a) still diverges, (b) converges, θ_∞ biased towards 0,
#   (c) converges to the true θ.
# * `"with_wdf"` — the same with W_Δf = w0 (and W_f = 0): (a) still diverges, (b) converges to the
#   true θ, (c) converges, θ_∞ biased towards 0.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your predictions (a number or a letter per key).
    ### BEGIN SOLUTION
    return {"rho_3x": 1.27, "converges_3x": "c", "with_wf": "b", "with_wdf": "b"}
    ### END SOLUTION


# %% [markdown]
# ## Run it: convergence, the weights, robustness to the nominal model

# %%
def _loop(m, d):
    return ClosedLoop(mass_damper(m, d, TS), pid_lowpass(BANDWIDTH_HZ, M_TRUE, TS))


def main():
    import matplotlib.pyplot as plt

    ref, machine, nominal, Psi = setup(noise_std=1e-7)
    Phi0 = filtered_basis(nominal, Psi)
    # natural scale of W_f, W_Δf relative to W_e = 1: the ratio of the Gram matrices' traces
    w0 = np.trace(Phi0.T @ Phi0) / np.trace(Psi.T @ Psi)
    print(f"natural weight scale w0 = tr(ΦᵀΦ)/tr(ΨᵀΨ) = {w0:.3e} (1/N² per 1/m²)")
    n = 30
    runs = {"W_f = W_Δf = 0": (0.0, 0.0), "W_f = 0.01·w0": (0.01 * w0, 0.0), "W_Δf = w0": (0.0, w0)}
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, (wf, wdf) in runs.items():
        _, machine, _, _ = setup(noise_std=1e-7, seed=1)
        thetas, norms = run_ilcbf(machine, Phi0, Psi, n, 1.0, wf, wdf)
        print(f"{label:16s}: θ_{n} = [{thetas[-1][0]:.4f} N·s/m, {thetas[-1][1]:.5f} kg], "
              f"‖e‖₂ {norms[0]:.2e} → {norms[-1]:.2e} m; scatter (std) of d̂, m̂ over trials 21–30: "
              f"{np.std(thetas[20:30, 0]):.1e} N·s/m, {np.std(thetas[20:30, 1]):.1e} kg")
        ax[0].semilogy(np.arange(1, n + 1), norms, "o-", ms=3, label=label)
        ax[1].plot(np.arange(n + 1), thetas[:, 1] / M_TRUE, "o-", ms=3, label=label)
    ax[0].set_xlabel("trial j")
    ax[0].set_ylabel("‖e_j‖₂ [m]")
    ax[0].grid(alpha=0.3, which="both")
    ax[0].legend(fontsize=8)
    ax[1].set_xlabel("trial j")
    ax[1].set_ylabel("m̂_j / m")
    ax[1].grid(alpha=0.3)
    finish_figure(fig, "ex2_convergence")

    # a model 3× too heavy: see what happens without and with W_f, W_Δf
    _, _, nom3, _ = setup(m_nominal=3 * M_TRUE, d_nominal=D_TRUE)
    Phi3 = filtered_basis(nom3, Psi)
    w3 = np.trace(Phi3.T @ Phi3) / np.trace(Psi.T @ Psi)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, (wf, wdf) in {"W_f = W_Δf = 0": (0.0, 0.0), "W_f = w0": (w3, 0.0), "W_Δf = w0": (0.0, w3)}.items():
        _, machine, _, _ = setup(noise_std=1e-7, seed=2)
        thetas, norms = run_ilcbf(machine, Phi3, Psi, 15, 1.0, wf, wdf)
        print(f"nominal mass 3×, {label:14s}: ‖e‖₂ {norms[0]:.2e} → {norms[-1]:.2e} m, m̂_15 / m = "
              f"{thetas[-1][1] / M_TRUE:.3f}")
        ax[0].semilogy(np.arange(1, 16), norms, "o-", ms=3, label=label)
        ax[1].plot(np.arange(16), thetas[:, 1] / M_TRUE, "o-", ms=3, label=label)
    ax[0].set_xlabel("trial j")
    ax[0].set_ylabel("‖e_j‖₂ [m]")
    ax[0].set_title("nominal mass = 3 × true mass", fontsize=9)
    ax[0].grid(alpha=0.3, which="both")
    ax[0].legend(fontsize=8)
    ax[1].set_xlabel("trial j")
    ax[1].set_ylabel("m̂_j / m")
    ax[1].grid(alpha=0.3)
    finish_figure(fig, "ex2_divergence")

    # robustness: the true machine fixed, the nominal mass wrong by a factor
    _, machine0, _, _ = setup(noise_std=0.0)
    Phi_true = filtered_basis(machine0.closed_loop, Psi)
    e0 = machine0(np.zeros((Psi.shape[0], 1))).e[:, 0]
    ratios = np.geomspace(0.5, 8.0, 40)
    Phis = [filtered_basis(_loop(q * M_TRUE, D_TRUE), Psi) for q in ratios]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for wf, wdf, ls in ((0.0, 0.0, "-"), (0.1 * w0, 0.0, "-"), (w0, 0.0, "-"), (0.0, w0, "--"), (0.0, 10 * w0, "--")):
        rho, bias = [], []
        for Phi_q in Phis:
            rho.append(np.max(np.abs(np.linalg.eigvals(iteration_matrix(Phi_q, Phi_true, Psi, 1.0, wf, wdf)))))
            bias.append(converged_theta(Phi_q, Phi_true, Psi, e0, 1.0, wf, wdf)[1] / M_TRUE - 1)
        lab = "W_f = W_Δf = 0" if wf == wdf == 0 else (f"W_f = {wf / w0:g}·w0" if wf else f"W_Δf = {wdf / w0:g}·w0")
        ax[0].semilogx(ratios, rho, ls, label=lab)
        ax[1].semilogx(ratios, np.abs(bias) * 100, ls, label=lab)
    for a in ax:
        a.set_xticks([0.5, 1, 2, 3, 5, 8], ["0.5", "1", "2", "3", "5", "8"])
        a.xaxis.set_minor_formatter(plt.NullFormatter())
    ax[0].axhline(1.0, color="k", ls=":", lw=1)
    ax[0].text(0.55, 1.03, "diverges above", fontsize=8)
    ax[0].set_xlabel("nominal mass / true mass")
    ax[0].set_ylabel("ρ(A), convergence factor per trial")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3, which="both")
    ax[1].set_xlabel("nominal mass / true mass")
    ax[1].set_ylabel("|m̂_∞ / m − 1| [%]")
    ax[1].set_yscale("symlog", linthresh=1e-3)
    ax[1].set_ylim(0.0, None)
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3, which="both")
    finish_figure(fig, "ex2_robustness")
    show_figures()


# %%
if __name__ == "__main__":
    main()
