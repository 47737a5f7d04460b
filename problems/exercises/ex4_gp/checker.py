"""Checker of exercise 4. Targets: the kernel formula evaluated by the checker, the posterior by a
plain linear solve of the joint Gaussian (6) and by gpff_opt's GaussianProcess with the same fixed
hyperparameters, the log marginal likelihood by scipy.stats.multivariate_normal, the best LML by a
multi-start search of the checker's own, and Example 1 against the true mass m(ρ) of a mass profile
drawn per instance (another curvature, centre and nominal mass than the exercise's own, so its
``true_mass`` is no answer). Typical mistakes (the factor 2 of the kernel, a std that includes σ_n²,
the mean without σ_n² in K_y, a missing ½ or 2π term, logarithms returned) are named."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import stats
from scipy.optimize import minimize

from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, GaussianProcess, SquaredExponential
from gpff_opt.plant import ClosedLoop, LinearTrial, mass, pid_lowpass
from gpff_opt.reference import Basis, acceleration, back_and_forth
from gpff_opt.tuning import ILCBFProblem

from ..framework import Outcome, Question, Step, as_array, call, closest, fmt, questions_step, rel_diff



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
    worst, mistake = 0.0, None
    for sf2, ell in ((1.0, 0.5), (float(rng.uniform(0.1, 3)), float(rng.uniform(0.05, 2)))):
        K = as_array(call(student, "se_kernel", A.copy(), B.copy(), sf2, ell), "se_kernel(A, B, sf2, ell)", (7, 5))
        d = rel_diff(K, _k(A, B, sf2, ell))
        if d > worst:
            worst = d
            mistake = closest(K, {
                "the exponent is −d²/(2ℓ²): the factor 2 is missing": _k(A, B, sf2, ell / np.sqrt(2)),
                "ℓ enters squared, as ℓ², in the exponent": sf2 * np.exp(-np.subtract.outer(A, B) ** 2 / (2 * ell)),
                "σ_f² is a variance: it multiplies the kernel as it is, not squared or square-rooted":
                    _k(A, B, np.sqrt(sf2), ell) if sf2 != 1 else _k(A, B, 2.0, ell),
            }, 1e-9) if sf2 != 1.0 else closest(K, {
                "the exponent is −d²/(2ℓ²): the factor 2 is missing": _k(A, B, sf2, ell / np.sqrt(2)),
                "ℓ enters squared, as ℓ², in the exponent": sf2 * np.exp(-np.subtract.outer(A, B) ** 2 / (2 * ell)),
            }, 1e-9)
    tol = 1e-12
    return Outcome(worst <= tol, f"‖K − K_ref‖/‖K_ref‖ = {worst:.1e} (7 × 5, two hyperparameter sets)",
                   f"≤ {tol:g}; K_ref = σ_f²·exp(−(a − b)²/(2ℓ²))", hint=mistake or "")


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
        if rel_diff(std, np.sqrt(s_ref ** 2 + sn2)) <= 1e-6:
            hint = "your std includes σ_n²: eq. (8) asks for the latent θ, not for a new noisy observation"
        elif rel_diff(std, s_ref ** 2) <= 1e-6:
            hint = "that is the variance: the step asks for the standard deviation"
        else:
            hint = "the mean is right; the std is not the square root of the diagonal of eq. (8)'s covariance"
    elif dm > tol:
        no_noise = Ks.T @ np.linalg.lstsq(_k(X, X, sf2, ell), y, rcond=None)[0]
        if rel_diff(mean, no_noise) <= 1e-4:
            hint = "your mean ignores the noise: K_y = K(P, P) + σ_n² I in eq. (8)"
        elif rel_diff(mean, -m_ref) <= 1e-6:
            hint = "the mean has the wrong sign"
    return Outcome(dm <= tol and ds <= tol,
                   f"mean {dm:.1e}, std {ds:.1e} relative to eq. (8) (gpff_opt's GaussianProcess agrees to {dlib:.1e})",
                   f"≤ {tol:g}; eq. (8) by plain solves of K_y, 15 test positions incl. extrapolation", hint=hint)


def step_lml(student, ctx):
    rng = ctx.rng(3)
    worst, shown, hint = 0.0, "", ""
    for _ in range(3):
        X, y = _data(rng)
        sf2, ell, sn2 = float(rng.uniform(0.1, 2.0)), float(rng.uniform(0.05, 1.0)), float(rng.uniform(1e-5, 1e-2))
        got = float(call(student, "log_marginal_likelihood", X.copy(), y.copy(), sf2, ell, sn2))
        want = _lml(X, y, sf2, ell, sn2)
        if abs(got - want) > worst:
            worst = abs(got - want)
            logdet = float(np.linalg.slogdet(_k(X, X, sf2, ell) + sn2 * np.eye(X.size))[1])
            if abs(got - (want - 0.5 * logdet)) <= 1e-6 * (1 + abs(want)):
                hint = "the complexity term is −½ log|K_y| (= −Σ log L_ii for a Cholesky factor L); yours is twice that"
            elif abs(got - (want + 0.5 * X.size * np.log(2 * np.pi))) <= 1e-6 * (1 + abs(want)):
                hint = "the normalisation −(n/2) log 2π is missing"
            elif abs(got + want) <= 1e-6 * (1 + abs(want)):
                hint = "that is the negative log-likelihood: the step asks for log p(y | P)"
        shown = f"{got:.6f} vs {want:.6f}"
    tol = 1e-8
    return Outcome(worst <= tol, f"largest |LML − LML_ref| over 3 data sets = {worst:.1e}",
                   f"≤ {tol:g}; LML_ref = scipy.stats.multivariate_normal(0, K + σ_n² I).logpdf(y)", hint=hint,
                   lecturer=f"last: student {shown} reference")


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
        return Outcome(False, "not three positive numbers", "three positive numbers (σ_f², ℓ, σ_n²)",
                       "return the hyperparameters themselves, not their logarithms")
    bounds = ((1e-4, 1e2), (1e-2, 1e1), (1e-10, 1e0))
    got = _lml_chol(X, y, *hp)
    best = _best_lml(X, y, bounds, rng)
    tol = 0.05
    return Outcome(got >= best - tol, f"LML at your hyperparameters is {best - got:.3g} below the checker's best",
                   f"≤ {tol} below the checker's best (7³ grid + L-BFGS-B from the 6 best points, same bounds)",
                   hint="optimise over the logarithms of the hyperparameters with bounds, from several starts, "
                        "and keep the best; a single start can end in a local optimum",
                   lecturer=f"student (σ_f², ℓ, σ_n²) = {fmt(hp)}, LML {got:.4f}; best {best:.4f}")


def _profile(rng):
    """A mass profile m(ρ) = m̄·(1 − a(ρ0 − ρ)²) drawn per instance (the exercise's own: m̄ = 1,
    a = 2, ρ0 = ½)."""
    mb, a, r0 = float(rng.uniform(0.7, 1.6)), float(rng.uniform(1.2, 2.4)), float(rng.uniform(0.35, 0.65))
    return lambda r: mb * (1.0 - a * (r0 - np.asarray(r, float)) ** 2), mb


def _example1(rng, m_of):
    Ts = 1e-3
    ref = back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=Ts, dwell=0.1)
    C = pid_lowpass(10.0, 1.0, Ts)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass(1.0, Ts), C), Basis([acceleration(0)]), ref)
    P = np.array([0.05, 0.35, 0.65, 0.95])

    def trial_at(pos):
        m = m_of(pos[0])
        return LinearTrial(ClosedLoop(mass(float(m), Ts), C), ref.r, position=pos, noise_std=2e-3, seed=rng)

    X, Y = learn_at_positions(trial_at, problem, P, n_trials=20).observations((13, 20))
    return X[:, 0], Y[:, 0]


def step_example1(student, ctx):
    m_of, mb = _profile(ctx.rng(50))
    X, y = _example1(ctx.rng(5), m_of)
    predict = call(student, "example1_model", X.copy(), y.copy())
    if not callable(predict):
        return Outcome(False, f"returned {type(predict).__name__}", "a function predict(rho) -> (mean, std)",
                       "return the inner function, not its value")
    rho = np.linspace(0.0, 1.0, 101)
    out = predict(rho.copy())
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"predict returned {type(out).__name__}", "a pair (mean, std)", "return mean, std")
    mean, std = as_array(out[0], "mean", (101,)), as_array(out[1], "std", (101,))
    truth = m_of(rho)
    inside = (rho >= 0.05) & (rho <= 0.95)
    rms = float(np.sqrt(np.mean((mean[inside] - truth[inside]) ** 2))) / mb
    ratio = float(std[0] / std[50])
    ok = rms <= 0.03 and ratio > 1.2
    hint = ""
    if rms > 0.03:
        between = (np.abs(rho[:, None] - np.unique(X)[None, :]).min(axis=1) > 0.1) & inside
        if np.any(between) and float(np.max(np.abs(mean[between]))) < 0.5 * mb:
            hint = ("between the training positions your mean falls back to the prior mean 0: the length scale is "
                    "shorter than four positions can resolve (the LML plateau at short ℓ)")
        else:
            hint = "the mean misses the data's mass profile: fit the GP to the data you are given"
    return Outcome(ok, f"RMS error of the mean on [0.05, 0.95] = {100 * rms:.2f} % of m̄; σ(0)/σ(0.5) = {ratio:.2f}",
                   "RMS ≤ 3 % of m̄ (a mass profile drawn by the checker), and a band that widens outside the "
                   "training range (σ(0)/σ(0.5) > 1.2)", hint=hint, lecturer=f"m̄ = {mb:.4f} kg")


@lru_cache(maxsize=1)
def _main_landscape():
    """main()'s Example-1 data (seed 0 of the exercise's data generator, re-done here): the best LML
    at ℓ = 0.02 (over σ_f², σ_n²), the best overall, and the mean at ρ = 3 / ρ = 0.5 at the best."""
    X, y = _example1(np.random.default_rng(0), lambda r: 1.0 - 2.0 * (0.5 - r) ** 2)
    lb = np.log(np.asarray(((1e-4, 1e2), (1e-2, 1e1), (1e-10, 1e0)), float))

    def best(fix_ell=None):
        """Grid (7 per free log-parameter), then L-BFGS-B from the 3 best grid points."""
        b = lb if fix_ell is None else np.array([lb[0], [np.log(fix_ell)] * 2, lb[2]])
        axes = [np.linspace(lo, hi, 7) if hi > lo else np.array([lo]) for lo, hi in b]
        starts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        vals = np.array([_lml_chol(X, y, *np.exp(z)) for z in starts])

        def obj(z):
            v = _lml_chol(X, y, *np.exp(z))
            return -v if np.isfinite(v) else 1e10

        out, arg = -np.inf, None
        for z0 in starts[np.argsort(vals)[-3:]]:
            r = minimize(obj, z0, method="L-BFGS-B", bounds=b)
            if -r.fun > out:
                out, arg = -float(r.fun), np.exp(r.x)
        return out, arg

    lml_s, _ = best(0.02)
    lml_b, (sf2, ell, sn2) = best()
    Ky = _k(X, X, sf2, ell) + sn2 * np.eye(X.size)
    m3, m05 = (_k(X, np.array([x]), sf2, ell).T @ np.linalg.solve(Ky, y) for x in (3.0, 0.5))
    return lml_s, lml_b, float(m3[0]), float(m05[0])


def _short_ell_answer(ctx):
    lml_s, lml_b, _, _ = _main_landscape()
    return "c" if lml_s > lml_b else ("b" if lml_b - lml_s < 20 else "a")


QUESTIONS = [
    Question("lml_short_ell", "the LML at ℓ = 0.02 in main()'s landscape (σ_f², σ_n² at their best there)",
             _short_ell_answer,
             choices={"a": "far below the maximum (> 20 nats): the data rule out so short a length scale",
                      "b": "a flat plateau a few nats below the maximum: four clusters cannot rule out a short ℓ, and "
                           "an optimiser started there stays there",
                      "c": "higher than at the maximum"},
             rubric="With ℓ far below the spacing the four clusters are independent; each is explained as well as "
                    "by the smooth fit, only the cross-cluster prediction is lost (≈ 5 nats here). The gradient in ℓ "
                    "vanishes there, so a start at short ℓ ends there and the mean falls to 0 between the positions "
                    "(main()'s green curve) — the reason to bound ℓ below by about half the spacing."),
    Question("far_outside", "far outside the training range (ρ = 3) the posterior mean goes to",
             lambda ctx: "b" if abs(_main_landscape()[2]) < 0.1 * abs(_main_landscape()[3]) else "a",
             choices={"a": "the value at the nearest training position", "b": "0, the zero prior mean",
                      "c": "the true mass"},
             rubric="k(3, P) ≈ 0 for ℓ ≈ 0.66, so K_*ᵀK_y⁻¹y → 0: a zero prior mean is a bad default for a mass "
                    "(the library's mean='constant' fixes it)."),
    Question("common_bias", "can the GP remove a noise-induced bias common to all trials at one position?",
             lambda ctx: "b", choices={"a": "yes, with enough repeats",
                                       "b": "no: a bias common to all trials at one position looks like signal; σ_n² "
                                            "only averages what differs from trial to trial",
                                       "c": "yes, σ_n² absorbs it"},
             rubric="Ref. [21]: the bias is a property of the ILCBF estimate at that position; repeats at one position "
                    "share it, so the likelihood attributes it to θ(ρ). Only more positions (or a bias-free "
                    "estimator) help."),
]

STEPS = [
    Step("the squared-exponential kernel", step_kernel, "K equal to σ_f²·exp(−d²/(2ℓ²)) within 1e-12",
         "every pair of positions (A_i, B_j) gives one entry; ℓ and σ_f² as in the paper's kernel",
         hints=("a covariance matrix: how alike the parameters at two positions are",
                "K[i, j] = σ_f² exp(−(A_i − B_j)²/(2ℓ²)), shape (len(A), len(B))",
                "numpy broadcasting of a column of A against a row of B gives all differences at once")),
    Step("the posterior mean and band, eq. (8)", step_posterior, "mean and std equal to eq. (8) within 1e-8",
         "eq. (8) with K_y = K(P, P) + σ_n² I; the std of the latent θ is the root of the posterior covariance's diagonal",
         hints=("condition the joint Gaussian (6) of training and test values on the training values",
                "α = K_y⁻¹ y, mean = K_*ᵀ α; with K_y = L Lᵀ and v = L⁻¹ K_*, var = σ_f² − Σ_rows v² (≥ 0)",
                "numpy.linalg.cholesky, scipy.linalg.cho_solve((L, True), y), scipy.linalg.solve_triangular(L, K_*, "
                "lower=True)")),
    Step("the log marginal likelihood", step_lml, "equal to the Gaussian log-density of y within 1e-8",
         "data fit −½ yᵀK_y⁻¹y, complexity −½ log|K_y|, normalisation −(n/2) log 2π",
         hints=("the log of a zero-mean Gaussian density with covariance K_y, at y",
                "with K_y = L Lᵀ: ½ log|K_y| = Σ log L_ii, and yᵀK_y⁻¹y = ‖L⁻¹y‖²",
                "reuse step 2's factorisation; numpy.log(numpy.diag(L)).sum()")),
    Step("the hyperparameters that maximise it", step_fit, "an LML within 0.05 of the best the checker finds",
         "maximise the LML over the logarithms of σ_f², ℓ, σ_n² within the bounds, from several starts",
         hints=("a bounded, smooth but multi-modal optimisation in three variables",
                "z = log(σ_f², ℓ, σ_n²), minimise −LML(exp z) within log(bounds) from n_starts random starts, keep the "
                "best; a failed factorisation is a very large cost",
                "scipy.optimize.minimize(…, method='L-BFGS-B', bounds=…) in a loop over numpy.random.default_rng(seed)"
                ".uniform(low, high) starts")),
    Step("Example 1: the mass over position (Fig. 4)", step_example1,
         "RMS error ≤ 3 % of m̄ on [0.05, 0.95], band wider outside the training range",
         "fit the GP to the data you are given and predict with it; check what the fit does between the positions",
         hints=("the landscape of main() has a plateau at short ℓ: look at its posterior",
                "four positions cannot resolve length scales below their spacing: restrict ℓ to at least about half "
                "the spacing of the distinct positions",
                "bounds=((1e-4, 1e2), (0.5 * min(diff(unique(X))), 1e1), (1e-10, 1e0)) for fit_hyperparameters, then "
                "return a closure over gp_posterior")),
    questions_step(QUESTIONS, "predictions: the landscape and the prior"),
]
