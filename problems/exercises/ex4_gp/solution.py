"""Exercise 4 — GPs over position: kernels, hyperparameters, the marginal-likelihood landscape,
and the paper's Example 1.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise4.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 4 exercise4.py        # checks every step: pass/fail, numbers, hints

The full text of the exercise is in exercise4.md (and in the notebook's first cell).
"""

# %%
import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from gpff_opt.framework import learn_at_positions
from gpff_opt.plant import ClosedLoop, LinearTrial, mass, pid_lowpass
from gpff_opt.reference import Basis, acceleration, back_and_forth
from gpff_opt.tuning import ILCBFProblem
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"       # your student id (`gpff exercise start 4 DIR --student-id ID` writes it)
M_BAR = 1.0                                   # kg, the nominal mass of Example 1
TRAINING_POSITIONS = np.array([0.05, 0.35, 0.65, 0.95])


def true_mass(rho):
    """Example 1: m(ρ) = m̄·(1 − 2(½ − ρ)²) (kg), ρ ∈ [0, 1]."""
    return M_BAR * (1.0 - 2.0 * (0.5 - np.asarray(rho, dtype=float)) ** 2)


def example1_data(positions=TRAINING_POSITIONS, seed=0, noise_std=2e-3, n_trials=20, window=(13, 20)):
    """ILCBF with acceleration feedforward at each position (Example 1); returns the GP training
    data: X (n_obs,) positions and y (n_obs,) the learned θ = m̂ of trials 13–20."""
    Ts = 1e-3
    ref = back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=Ts, dwell=0.1)
    C = pid_lowpass(10.0, M_BAR, Ts)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass(M_BAR, Ts), C), Basis([acceleration(0)]), ref)
    rng = np.random.default_rng(seed)

    def trial_at(pos):
        return LinearTrial(ClosedLoop(mass(float(true_mass(pos[0])), Ts), C), ref.r, position=pos,
                           noise_std=noise_std, seed=rng)

    training = learn_at_positions(trial_at, problem, np.asarray(positions, float), n_trials=n_trials)
    X, Y = training.observations(window)
    return X[:, 0], Y[:, 0]


# %% [markdown]
# ## Step 1 — the squared-exponential kernel
#
# k(ρ, ρ') = σ_f²·exp(−(ρ − ρ')²/(2ℓ²)): σ_f² sets how far θ may wander from the mean, ℓ over
# which distance in position two parameters stay alike.

# %%
def se_kernel(A, B, sf2, ell):
    """Squared-exponential covariance matrix K[i, j] = σ_f²·exp(−(A_i − B_j)²/(2ℓ²)).

    Parameters
    ----------
    A : array_like, shape (n,)
    B : array_like, shape (m,)
        Positions (any unit; ℓ in the same unit).
    sf2 : float
        Signal variance σ_f² (units of θ squared).
    ell : float
        Length scale ℓ.

    Returns
    -------
    ndarray, shape (n, m)
    """
    # TODO(student): goal — the covariance matrix of the paper's squared-exponential kernel between
    # two sets of positions, k(ρ, ρ') = σ_f² exp(−(ρ − ρ')²/(2ℓ²)). Out: shape (len(A), len(B)).
    ### BEGIN SOLUTION
    d = np.asarray(A, float).reshape(-1)[:, None] - np.asarray(B, float).reshape(-1)[None, :]
    return sf2 * np.exp(-0.5 * (d / ell) ** 2)
    ### END SOLUTION


# %% [markdown]
# ## Step 2 — the posterior, eq. (8)
#
# θ̄(P*) = K_*ᵀ K_y⁻¹ θ(P),  cov = K_** − K_*ᵀ K_y⁻¹ K_*,  K_y = K(P, P) + σ_n² I (zero prior mean,
# as in the paper). Solve with a Cholesky factor of K_y, never an explicit inverse.

# %%
def gp_posterior(X, y, Xs, sf2, ell, sn2):
    """Posterior mean and standard deviation of the latent θ at test positions, eq. (8).

    Parameters
    ----------
    X : array_like, shape (n,)
        Training positions (repeats allowed: several trials at one position).
    y : array_like, shape (n,)
        Observed θ(P).
    Xs : array_like, shape (m,)
        Test positions P*.
    sf2, ell, sn2 : float
        σ_f², ℓ, σ_n².

    Returns
    -------
    mean : ndarray, shape (m,)
    std : ndarray, shape (m,)
        Square root of the diagonal of the posterior covariance (without σ_n²).
    """
    # TODO(student): goal — eq. (8): the posterior mean K_*ᵀ K_y⁻¹ θ(P) and the posterior standard
    # deviation of the latent θ (diagonal of K_** − K_*ᵀ K_y⁻¹ K_*), K_y = K(P, P) + σ_n² I, zero
    # prior mean. Factorise K_y once (it is symmetric positive definite); no explicit inverse.
    # Out: mean and std, each of shape (len(Xs),).
    ### BEGIN SOLUTION
    X, y, Xs = (np.asarray(a, float).reshape(-1) for a in (X, y, Xs))
    Ky = se_kernel(X, X, sf2, ell) + sn2 * np.eye(X.size)
    L = np.linalg.cholesky(Ky)
    alpha = sla.cho_solve((L, True), y)
    Ks = se_kernel(X, Xs, sf2, ell)
    mean = Ks.T @ alpha
    v = sla.solve_triangular(L, Ks, lower=True)
    var = sf2 - np.sum(v * v, axis=0)
    return mean, np.sqrt(np.maximum(var, 0.0))
    ### END SOLUTION


# %% [markdown]
# ## Step 3 — the log marginal likelihood
#
# log p(y | P, σ_f², ℓ, σ_n²) = −½ yᵀK_y⁻¹y − ½ log|K_y| − (n/2) log 2π: data fit against
# complexity. The hyperparameters of the paper's GPs are its maximisers.

# %%
def log_marginal_likelihood(X, y, sf2, ell, sn2):
    """log p(y | X) of the zero-mean GP with the SE kernel and noise variance σ_n².

    Returns
    -------
    float
    """
    # TODO(student): goal — log p(y | P) = −½ yᵀK_y⁻¹y − ½ log|K_y| − (n/2) log 2π, evaluated
    # stably through a factorisation of K_y (never the determinant itself). Out: a float.
    ### BEGIN SOLUTION
    X, y = np.asarray(X, float).reshape(-1), np.asarray(y, float).reshape(-1)
    Ky = se_kernel(X, X, sf2, ell) + sn2 * np.eye(X.size)
    L = np.linalg.cholesky(Ky)
    alpha = sla.cho_solve((L, True), y)
    return float(-0.5 * y @ alpha - np.sum(np.log(np.diag(L))) - 0.5 * X.size * np.log(2 * np.pi))
    ### END SOLUTION


# %% [markdown]
# ## Step 4 — the hyperparameters: maximise the marginal likelihood
#
# Optimise over log σ_f², log ℓ, log σ_n² (positive by construction, and the landscape is better
# scaled); the landscape can have several optima, so start from several points.

# %%
def fit_hyperparameters(X, y, bounds=((1e-4, 1e2), (1e-2, 1e1), (1e-10, 1e0)), n_starts=6, seed=0):
    """(σ_f², ℓ, σ_n²) maximising :func:`log_marginal_likelihood`.

    Parameters
    ----------
    X, y : array_like, shape (n,)
    bounds : three (low, high) pairs for σ_f², ℓ, σ_n²
    n_starts : int
    seed : int

    Returns
    -------
    (float, float, float)
    """
    # TODO(student): goal — the (σ_f², ℓ, σ_n²) within the bounds that maximise step 3's LML. The
    # landscape is badly scaled and has several optima: search over the logarithms, from n_starts
    # starts (drawn with this seed), keep the best. Out: three positive floats.
    ### BEGIN SOLUTION
    lb = np.log(np.asarray(bounds, float))
    rng = np.random.default_rng(seed)

    def nlml(z):
        try:
            return -log_marginal_likelihood(X, y, *np.exp(z))
        except np.linalg.LinAlgError:
            return 1e10

    best = None
    for _ in range(n_starts):
        z0 = rng.uniform(lb[:, 0], lb[:, 1])
        res = minimize(nlml, z0, method="L-BFGS-B", bounds=lb)
        if best is None or res.fun < best.fun:
            best = res
    return tuple(float(v) for v in np.exp(best.x))
    ### END SOLUTION


# %% [markdown]
# ## Step 5 — Example 1: θ(ρ) anywhere from four training positions
#
# Fit the GP to θ learned by ILCBF at P = [0.05 0.35 0.65 0.95] (trials 13–20) and predict the mass
# at any ρ ∈ [0, 1] with its ±2σ band (Fig. 4).

# %%
def example1_model(X, y):
    """Fit your GP to Example 1's training data and return a predictor.

    Parameters
    ----------
    X, y : ndarray, shape (n_obs,)
        Positions and learned masses (kg).

    Returns
    -------
    callable
        ``predict(rho) -> (mean, std)`` for positions ``rho`` of shape (m,) (kg, kg).
    """
    # TODO(student): goal — a predictor of the mass anywhere in [0, 1] from these data: your GP
    # with hyperparameters fitted to them, as a function rho (m,) → (mean, std) (m,) each. It must
    # be right between the training positions for any data of this kind (RMS ≤ 3 % of m̄) —
    # look at main()'s landscape and at the posterior it shows for ℓ = 0.02 before you trust it.
    ### BEGIN SOLUTION
    P = np.unique(X)
    ell_min = 0.5 * float(np.min(np.diff(P)))
    hp = fit_hyperparameters(X, y, bounds=((1e-4, 1e2), (ell_min, 1e1), (1e-10, 1e0)))

    def predict(rho):
        return gp_posterior(X, y, rho, *hp)

    return predict
    ### END SOLUTION


# %% [markdown]
# ## Step 6 — predict, then run (graded)
#
# * `"lml_short_ell"` — in main()'s landscape, the LML at ℓ = 0.02 (σ_f², σ_n² at their best
#   for that ℓ) is (a) far below the maximum (> 20 nats): the data rule out so short a length scale;
#   (b) a flat plateau a few nats below the maximum: four clusters of repeats cannot rule out a
#   short ℓ, and an optimiser started there stays there; (c) higher than at the maximum.
# * `"far_outside"` — far outside the training range (ρ = 3) the posterior mean of your Example-1
#   model goes to (a) the value at the nearest training position, (b) 0, the zero prior mean,
#   (c) the true mass.
# * `"common_bias"` — the learned θ at a position is biased by the noise (ref. [21] of the paper),
#   the same in all its trials. Can the GP remove it? (a) yes, with enough repeats; (b) no: a bias
#   common to all trials at one position looks like signal, σ_n² only averages what differs from
#   trial to trial; (c) yes, σ_n² absorbs it.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your predictions (a letter per key).
    ### BEGIN SOLUTION
    return {"lml_short_ell": "b", "far_outside": "b", "common_bias": "b"}
    ### END SOLUTION


# %% [markdown]
# ## Run it: kernels, the landscape, Fig. 4

# %%
def main():
    import matplotlib.pyplot as plt

    # prior samples: what σ_f² and ℓ mean
    rho = np.linspace(0.0, 1.0, 200)
    rng = np.random.default_rng(1)
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2), sharey=True)
    for a, ell in zip(ax, (0.05, 0.2, 1.0)):
        K = se_kernel(rho, rho, 0.01, ell) + 1e-10 * np.eye(rho.size)
        a.plot(rho, 1.0 + np.linalg.cholesky(K) @ rng.standard_normal((rho.size, 4)), lw=1)
        a.set_title(f"prior samples, σ_f = 0.1 kg, ℓ = {ell}")
        a.set_xlabel("ρ [-]")
        a.grid(alpha=0.3)
    ax[0].set_ylabel("1 kg + f(ρ)")
    finish_figure(fig, "ex4_prior_samples")

    X, y = example1_data()
    sf2, ell, sn2 = fit_hyperparameters(X, y)
    print(f"hyperparameters: σ_f² = {sf2:.4g} kg², ℓ = {ell:.4g}, σ_n² = {sn2:.3g} kg² "
          f"(LML {log_marginal_likelihood(X, y, sf2, ell, sn2):.2f})")
    # the landscape over (ℓ, σ_n²) with σ_f² at its optimum
    ells = np.geomspace(0.02, 5.0, 60)
    sn2s = np.geomspace(1e-9, 1e-1, 60)
    Z = np.array([[log_marginal_likelihood(X, y, sf2, l, s) for l in ells] for s in sn2s])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    top = Z.max()
    cs = ax.contourf(ells, sn2s, np.maximum(Z, top - 60), levels=30, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="log marginal likelihood (clipped at max − 60)")
    ax.plot(ell, sn2, "r*", ms=12, label="maximum")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("length scale ℓ")
    ax.set_ylabel("noise variance σ_n² [kg²]")
    ax.legend(fontsize=8)
    ax.set_title(f"LML landscape, σ_f² = {sf2:.3g} kg²")
    finish_figure(fig, "ex4_lml_landscape")

    # what the plateau at short ℓ means: the posterior at ℓ = 0.02 with σ_f², σ_n² at their best there
    sf2_s, ell_s, sn2_s = fit_hyperparameters(X, y, bounds=((1e-4, 1e2), (0.02, 0.0201), (1e-10, 1e0)))
    mean_s, std_s = gp_posterior(X, y, rho, sf2_s, ell_s, sn2_s)
    print(f"at ℓ = 0.02: LML {log_marginal_likelihood(X, y, sf2_s, ell_s, sn2_s):.2f} (the maximum: "
          f"{log_marginal_likelihood(X, y, sf2, ell, sn2):.2f})")
    predict = example1_model(X, y)
    mean, std = predict(rho)
    inside = (rho >= 0.05) & (rho <= 0.95)
    rms = np.sqrt(np.mean((mean[inside] - true_mass(rho[inside])) ** 2))
    print(f"Example 1: RMS error of the posterior mean on [0.05, 0.95] = {100 * rms / M_BAR:.2f} % of m̄; "
          f"σ at ρ = 0.5: {std[100]:.2e} kg, at ρ = 0: {std[0]:.2e} kg")
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.fill_between(rho, mean - 2 * std, mean + 2 * std, color="C0", alpha=0.25, label="θ̄ ± 2σ")
    ax.plot(rho, mean, "C0", label="posterior mean (8)")
    ax.plot(rho, mean_s, "C2", lw=1, label="posterior mean at ℓ = 0.02 (the plateau)")
    ax.plot(rho, true_mass(rho), "k--", label="true mass m(ρ)")
    ax.plot(X, y, "^", color="C3", ms=4, label="ILCBF, trials 13–20")
    ax.set_xlabel("position ρ [-]")
    ax.set_ylabel("θ (mass) [kg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    finish_figure(fig, "ex4_example1")
    show_figures()


# %%
if __name__ == "__main__":
    main()
