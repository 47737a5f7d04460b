"""Checker of exercise 4. Targets: the kernel formula evaluated by the checker, the posterior by a
plain linear solve of the joint Gaussian (6) and by gpff_opt's GaussianProcess with the same fixed
hyperparameters, the log marginal likelihood by scipy.stats.multivariate_normal, the best LML by a
multi-start search of the checker's own, and Example 1 against the true mass m(ρ)."""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.optimize import minimize

from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, GaussianProcess, SquaredExponential
from gpff_opt.plant import ClosedLoop, LinearTrial, mass, pid_lowpass
from gpff_opt.reference import Basis, acceleration, back_and_forth
from gpff_opt.tuning import ILCBFProblem

from ..framework import Outcome, Step, as_array, call, fmt, rel_diff



def _k(a, b, sf2, ell):
    return sf2 * np.exp(-np.subtract.outer(a, b) ** 2 / (2 * ell ** 2))


def _data(rng, n_pos=6, n_rep=4, noise=0.01):
    P = np.sort(rng.uniform(0.0, 1.0, n_pos))
    X = np.repeat(P, n_rep)
    y = 1.0 - 2.0 * (0.5 - X) ** 2 + 0.1 * np.sin(7 * X + float(rng.uniform(0, 6))) + noise * rng.standard_normal(X.size)
    return X, y


def _lml(X, y, sf2, ell, sn2):
    return float(stats.multivariate_normal(mean=np.zeros(X.size), cov=_k(X, X, sf2, ell) + sn2 * np.eye(X.size),
                                           allow_singular=False).logpdf(y))


def step_kernel(student, ctx):
    rng = ctx.rng(1)
    A, B = rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 5)
    worst = 0.0
    for sf2, ell in ((1.0, 0.5), (float(rng.uniform(0.1, 3)), float(rng.uniform(0.05, 2)))):
        K = as_array(call(student, "se_kernel", A.copy(), B.copy(), sf2, ell), "se_kernel(A, B, sf2, ell)", (7, 5))
        worst = max(worst, rel_diff(K, _k(A, B, sf2, ell)))
    tol = 1e-12
    return Outcome(worst <= tol, f"‖K − K_ref‖/‖K_ref‖ = {worst:.1e} (7 × 5, two hyperparameter sets)",
                   f"≤ {tol:g}; K_ref = σ_f²·exp(−(a − b)²/(2ℓ²))",
                   hint="check the shape (len(A), len(B)) and the factor 2 in exp(−d²/(2ℓ²))")


def step_posterior(student, ctx):
    rng = ctx.rng(2)
    X, y = _data(rng)
    Xs = np.linspace(-0.2, 1.2, 15)
    sf2, ell, sn2 = float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.1, 0.5)), float(rng.uniform(1e-4, 1e-2))
    out = call(student, "gp_posterior", X.copy(), y.copy(), Xs.copy(), sf2, ell, sn2)
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"returned {type(out).__name__}", "a pair (mean, std)", "return mean, std")
    mean = as_array(out[0], "mean", (15,))
    std = as_array(out[1], "std", (15,))
    # eq. (8) by plain solves of the joint Gaussian (6)
    Ky = _k(X, X, sf2, ell) + sn2 * np.eye(X.size)
    Ks = _k(X, Xs, sf2, ell)
    m_ref = Ks.T @ np.linalg.solve(Ky, y)
    cov_ref = _k(Xs, Xs, sf2, ell) - Ks.T @ np.linalg.solve(Ky, Ks)
    s_ref = np.sqrt(np.maximum(np.diag(cov_ref), 0.0))
    # and the library's GP with the same fixed hyperparameters
    gp = GaussianProcess(ConstantKernel(sf2, "fixed") * SquaredExponential(ell, "fixed"), noise_variance=sn2,
                         noise_variance_bounds="fixed", fitter=None, normalize_y=False).fit(X, y)
    m_lib, s_lib = gp.predict(Xs, return_std=True)
    dm, ds = rel_diff(mean, m_ref), rel_diff(std, s_ref)
    dlib = max(rel_diff(m_lib, m_ref), rel_diff(s_lib, s_ref))
    tol = 1e-8
    hint = ""
    if dm <= tol and ds > tol:
        hint = ("the mean is right; the std is the latent one: sqrt(σ_f² − diag(K_*ᵀ K_y⁻¹ K_*)), "
                "without adding σ_n²")
    return Outcome(dm <= tol and ds <= tol,
                   f"mean {dm:.1e}, std {ds:.1e} relative to eq. (8) (gpff_opt's GaussianProcess agrees to {dlib:.1e})",
                   f"≤ {tol:g}; eq. (8) by plain solves of K_y, 15 test positions incl. extrapolation", hint=hint)


def step_lml(student, ctx):
    rng = ctx.rng(3)
    worst, shown = 0.0, ""
    for _ in range(3):
        X, y = _data(rng)
        sf2, ell, sn2 = float(rng.uniform(0.1, 2.0)), float(rng.uniform(0.05, 1.0)), float(rng.uniform(1e-5, 1e-2))
        got = float(call(student, "log_marginal_likelihood", X.copy(), y.copy(), sf2, ell, sn2))
        want = _lml(X, y, sf2, ell, sn2)
        worst = max(worst, abs(got - want))
        shown = f"{got:.6f} vs {want:.6f}"
    tol = 1e-8
    return Outcome(worst <= tol, f"largest |LML − LML_ref| over 3 data sets = {worst:.1e} (last: {shown})",
                   f"≤ {tol:g}; LML_ref = scipy.stats.multivariate_normal(0, K + σ_n² I).logpdf(y)",
                   hint="−½ yᵀK_y⁻¹y − ½ log|K_y| − (n/2) log 2π; with a Cholesky factor L, ½ log|K_y| = Σ log L_ii")


def _lml_chol(X, y, sf2, ell, sn2):
    """The LML through a Cholesky factor (−inf where K_y is not numerically positive definite);
    for the search only — step 3's reference is scipy's Gaussian density."""
    try:
        L = np.linalg.cholesky(_k(X, X, sf2, ell) + sn2 * np.eye(X.size))
    except np.linalg.LinAlgError:
        return -np.inf
    a = np.linalg.solve(L, y)
    return float(-0.5 * a @ a - np.sum(np.log(np.diag(L))) - 0.5 * X.size * np.log(2 * np.pi))


def _best_lml(X, y, bounds, rng):
    lb = np.log(np.asarray(bounds, float))
    best = -np.inf
    grid = np.meshgrid(*[np.linspace(a, b, 7) for a, b in lb], indexing="ij")
    starts = np.stack([g.ravel() for g in grid], axis=1)
    vals = [_lml_chol(X, y, *np.exp(z)) for z in starts]

    def obj(z):
        v = _lml_chol(X, y, *np.exp(z))
        return -v if np.isfinite(v) else 1e10

    for z0 in starts[np.argsort(vals)[-6:]]:
        res = minimize(obj, z0, method="L-BFGS-B", bounds=lb)
        best = max(best, -float(res.fun))
    return best


def step_fit(student, ctx):
    rng = ctx.rng(4)
    X, y = _data(rng, n_pos=7, n_rep=4, noise=0.005)
    out = call(student, "fit_hyperparameters", X.copy(), y.copy())
    hp = as_array(out, "fit_hyperparameters(X, y)", (3,))
    if np.any(hp <= 0):
        return Outcome(False, f"(σ_f², ℓ, σ_n²) = {fmt(hp)}", "three positive numbers",
                       "return the exponentials of the optimal log-parameters")
    bounds = ((1e-4, 1e2), (1e-2, 1e1), (1e-10, 1e0))
    got = _lml_chol(X, y, *hp)
    best = _best_lml(X, y, bounds, rng)
    tol = 0.05
    return Outcome(got >= best - tol, f"LML at your (σ_f², ℓ, σ_n²) = {fmt(hp)}: {got:.4f}",
                   f"≥ {best:.4f} − {tol} (the checker's best: 7³ grid + L-BFGS-B from the 6 best points, same bounds)",
                   hint="optimise over the logarithms of the hyperparameters with bounds, from several starts, "
                        "and keep the best; a single start can end in a local optimum")


def _example1(rng):
    Ts = 1e-3
    ref = back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=Ts, dwell=0.1)
    C = pid_lowpass(10.0, 1.0, Ts)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass(1.0, Ts), C), Basis([acceleration(0)]), ref)
    P = np.array([0.05, 0.35, 0.65, 0.95])

    def trial_at(pos):
        m = 1.0 - 2.0 * (0.5 - pos[0]) ** 2
        return LinearTrial(ClosedLoop(mass(float(m), Ts), C), ref.r, position=pos, noise_std=2e-3, seed=rng)

    X, Y = learn_at_positions(trial_at, problem, P, n_trials=20).observations((13, 20))
    return X[:, 0], Y[:, 0]


def step_example1(student, ctx):
    X, y = _example1(ctx.rng(5))
    predict = call(student, "example1_model", X.copy(), y.copy())
    if not callable(predict):
        return Outcome(False, f"returned {type(predict).__name__}", "a function predict(rho) -> (mean, std)",
                       "return the inner function, not its value")
    rho = np.linspace(0.0, 1.0, 101)
    out = predict(rho.copy())
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"predict returned {type(out).__name__}", "a pair (mean, std)", "return mean, std")
    mean, std = as_array(out[0], "mean", (101,)), as_array(out[1], "std", (101,))
    truth = 1.0 - 2.0 * (0.5 - rho) ** 2
    inside = (rho >= 0.05) & (rho <= 0.95)
    rms = float(np.sqrt(np.mean((mean[inside] - truth[inside]) ** 2)))
    ratio = float(std[0] / std[50])
    ok = rms <= 0.03 and ratio > 1.2
    return Outcome(ok, f"RMS error of the mean on [0.05, 0.95] = {100 * rms:.2f} % of m̄; σ(0)/σ(0.5) = {ratio:.2f}",
                   "RMS ≤ 3 % of m̄ = 1 kg, and a band that widens outside the training range (σ(0)/σ(0.5) > 1.2)",
                   hint="fit the hyperparameters to these data (step 4) with the length scale bounded below by about "
                        "half the spacing of the training positions, and return lambda rho: gp_posterior(X, y, rho, *hp)")


STEPS = [
    Step("the squared-exponential kernel", step_kernel, "K equal to σ_f²·exp(−d²/(2ℓ²)) within 1e-12",
         "K[i, j] = sf2 * exp(−(A[i] − B[j])² / (2 ell²)); use broadcasting A[:, None] − B[None, :]"),
    Step("the posterior mean and band, eq. (8)", step_posterior, "mean and std equal to eq. (8) within 1e-8",
         "mean = K_*ᵀ K_y⁻¹ y, cov = K_** − K_*ᵀ K_y⁻¹ K_*, K_y = K + σ_n² I; std = sqrt(diag(cov))"),
    Step("the log marginal likelihood", step_lml, "equal to the Gaussian log-density of y within 1e-8",
         "−½ yᵀK_y⁻¹y − Σ log L_ii − (n/2) log 2π"),
    Step("the hyperparameters that maximise it", step_fit, "an LML within 0.05 of the best the checker finds",
         "maximise the LML over log σ_f², log ℓ, log σ_n² from several starts"),
    Step("Example 1: the mass over position (Fig. 4)", step_example1,
         "RMS error ≤ 3 % of m̄ on [0.05, 0.95], band wider outside the training range",
         "fit_hyperparameters on the data, then gp_posterior at the test positions"),
]
