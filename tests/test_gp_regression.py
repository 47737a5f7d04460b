"""GP regression: posterior of eq. (8) and the LML against plain numpy on the full data
(repeated observations included), against scikit-learn, mean functions and extrapolation,
normalisation, exact save/load, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.errors import FitError, InputError, NonFiniteError, ShapeError
from gpff_opt.gp import (
    ConstantKernel,
    ConstantMean,
    FixedMean,
    GaussianProcess,
    Matern52,
    SquaredExponential,
    ZeroMean,
    reduce_observations,
)


# many small fits: one BLAS thread for the whole module (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_blas_thread")


# ---------------------------------------------------------------------------------- references
def se_full(X, Y, c, ls):
    """Plain numpy c·exp(−½ Σ (x−y)²/ℓ²)."""
    X, Y = np.atleast_2d(X), np.atleast_2d(Y)
    d = (X[:, None, :] - Y[None, :, :]) / np.asarray(ls)
    return c * np.exp(-0.5 * np.sum(d * d, axis=-1))


def naive_posterior(X, y, Xs, c, ls, s2, m_train, m_test):
    """Eq. (8) with the full N×N matrix K(P, P) + σ² I (every observation a row)."""
    Ky = se_full(X, X, c, ls) + s2 * np.eye(len(y))
    Ks = se_full(X, Xs, c, ls)
    mean = m_test + Ks.T @ np.linalg.solve(Ky, y - m_train)
    cov = se_full(Xs, Xs, c, ls) - Ks.T @ np.linalg.solve(Ky, Ks)
    return mean, cov


def naive_lml(X, y, c, ls, s2, m=0.0):
    Ky = se_full(X, X, c, ls) + s2 * np.eye(len(y))
    r = y - m
    sign, logdet = np.linalg.slogdet(Ky)
    assert sign > 0
    return -0.5 * r @ np.linalg.solve(Ky, r) - 0.5 * logdet - 0.5 * len(y) * np.log(2 * np.pi)


def repeated_data(rng, n_pos=7, n_rep=(1, 4, 8), d=1):
    P = rng.uniform(0.0, 1.0, (n_pos, d))
    reps = rng.choice(n_rep, n_pos)
    X = np.repeat(P, reps, axis=0)
    perm = rng.permutation(len(X))  # repeated rows need not be adjacent
    X = X[perm]
    y = np.sin(4 * X[:, 0]) + (X[:, 1] if d > 1 else 0.0) + 0.1 * rng.standard_normal(len(X))
    return X, y


def fixed_gp(c, ls, s2, **kw):
    return GaussianProcess(ConstantKernel(c) * SquaredExponential(ls), noise_variance=s2, fitter=None, **kw)


# ------------------------------------------------------------------------------- posterior (8)
@pytest.mark.parametrize("d", [1, 2])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_posterior_equals_plain_numpy_with_repeated_observations(d, seed):
    rng = np.random.default_rng(seed)
    X, y = repeated_data(rng, d=d)
    Xs = rng.uniform(-0.2, 1.2, (6, d))
    c, ls, s2 = 0.8, (0.3 if d == 1 else np.array([0.3, 0.5])), 0.02
    gp = GaussianProcess(ConstantKernel(c) * SquaredExponential(ls), noise_variance=s2, fitter=None,
                         normalize_y=False).fit(X, y)
    m_ref, cov_ref = naive_posterior(X, y, Xs, c, ls, s2, 0.0, 0.0)
    m, cov = gp.predict(Xs, return_cov=True)
    m2, std = gp.predict(Xs, return_std=True)
    np.testing.assert_allclose(m, m_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cov, cov_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(std, np.sqrt(np.diag(cov_ref)), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(m, m2)
    # the reduced data: fewer distinct positions than observations
    assert gp.X_train_.shape[0] < len(y) and gp.counts_.sum() == len(y)


@pytest.mark.parametrize("normalize_y", [False, True])
@pytest.mark.parametrize("mean_kind", ["zero", "const", "fixed"])
def test_posterior_with_mean_functions_equals_plain_numpy(mean_kind, normalize_y):
    rng = np.random.default_rng(3)
    X, y = repeated_data(rng)
    y = y + 5.0
    Xs = np.linspace(-0.5, 1.5, 7)[:, None]
    nominal = lambda P: 5.0 + 0.5 * P[:, 0]  # noqa: E731  (a nominal-model value)
    mean = {"zero": ZeroMean(), "const": ConstantMean(4.2, "fixed"), "fixed": FixedMean(nominal)}[mean_kind]
    mfun = {"zero": lambda P: np.zeros(len(P)), "const": lambda P: np.full(len(P), 4.2), "fixed": nominal}[mean_kind]
    c, ls, s2 = 0.7, 0.25, 0.03
    gp = fixed_gp(c, ls, s2, mean=mean, normalize_y=normalize_y).fit(X, y)
    s = gp.y_scale_
    if normalize_y:  # RMS of the data about the mean function, no shift
        assert s == pytest.approx(np.sqrt(np.mean((y - mfun(X)) ** 2)), rel=1e-12)
    else:
        assert s == 1.0
    # with normalisation the kernel amplitude and noise act on y/s
    m_ref, cov_ref = naive_posterior(X, y / s, Xs, c, ls, s2, mfun(X) / s, mfun(Xs) / s)
    m, cov = gp.predict(Xs, return_cov=True)
    np.testing.assert_allclose(m, s * m_ref, rtol=0, atol=1e-10 * max(1.0, s))
    np.testing.assert_allclose(cov, s**2 * cov_ref, rtol=0, atol=1e-10 * max(1.0, s**2))


def test_include_noise_adds_the_observation_variance():
    rng = np.random.default_rng(4)
    X, y = repeated_data(rng)
    gp = fixed_gp(0.8, 0.3, 0.02, normalize_y=False).fit(X, y)
    _, s_lat = gp.predict([0.3, 0.9], return_std=True)
    _, s_obs = gp.predict([0.3, 0.9], return_std=True, include_noise=True)
    np.testing.assert_allclose(s_obs**2 - s_lat**2, 0.02, rtol=1e-10)


# ----------------------------------------------------------------------------------- the LML
@pytest.mark.parametrize("d", [1, 2])
@pytest.mark.parametrize("seed", [0, 5])
def test_repeated_observation_lml_equals_full_kernel_matrix(d, seed):
    rng = np.random.default_rng(seed)
    X, y = repeated_data(rng, n_pos=9, d=d)
    ls = 0.3 if d == 1 else np.array([0.3, 0.6])
    for c, s2 in [(0.8, 0.02), (2.0, 0.3), (0.1, 1e-3)]:
        gp = fixed_gp(c, ls, s2, normalize_y=False).fit(X, y)
        assert gp.log_marginal_likelihood() == pytest.approx(naive_lml(X, y, c, ls, s2), abs=1e-10)
    data = reduce_observations(X, y)
    assert data.n_obs == len(y) and data.n_positions == 9
    np.testing.assert_allclose(np.sort(data.counts), np.sort(np.unique(X, axis=0, return_counts=True)[1]))


def test_lml_with_constant_mean_equals_full_kernel_matrix():
    rng = np.random.default_rng(8)
    X, y = repeated_data(rng)
    y = y + 3.0
    gp = GaussianProcess(ConstantKernel(0.8) * SquaredExponential(0.3), mean=ConstantMean(2.5),
                         noise_variance=0.05, fitter=None, normalize_y=False).fit(X, y)
    names = gp.hyperparameter_names_
    assert names == ["constant_value", "length_scale", "noise_variance", "mean_constant"]
    for c in (2.5, 3.1, -1.0):
        x = np.array([np.log(0.8), np.log(0.3), np.log(0.05), c])
        assert gp.log_marginal_likelihood(x) == pytest.approx(naive_lml(X, y, 0.8, 0.3, 0.05, m=c), abs=1e-10)


def test_lml_equals_sklearn_at_the_same_hyperparameters():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, WhiteKernel

    rng = np.random.default_rng(11)
    X, y = repeated_data(rng, d=2)
    kern = C(1.3) * RBF([0.4, 0.2]) + WhiteKernel(0.05)
    sk = GaussianProcessRegressor(kern, alpha=0.0, optimizer=None).fit(X, y)
    gp = GaussianProcess(ConstantKernel(1.3) * SquaredExponential([0.4, 0.2]), noise_variance=0.05,
                         fitter=None, normalize_y=False).fit(X, y)
    th = np.log([1.3, 0.4, 0.2, 0.05])
    lml_sk, g_sk = sk.log_marginal_likelihood(th, eval_gradient=True)
    lml, g = gp.log_marginal_likelihood(th, eval_gradient=True)
    assert lml == pytest.approx(lml_sk, abs=1e-10)
    np.testing.assert_allclose(g, g_sk, rtol=1e-8, atol=1e-10)


# ---------------------------------------------------------------- mean functions, extrapolation
def test_far_from_data_the_estimate_returns_to_the_prior_mean():
    rng = np.random.default_rng(2)
    x = np.repeat(np.linspace(0.0, 0.3, 6), 4)
    mass = 2.0 + 0.1 * np.sin(10 * x) + 1e-3 * rng.standard_normal(x.size)  # kg
    far = np.array([5.0, 10.0])
    k = ConstantKernel(1.0) * SquaredExponential(0.1, (1e-3, 1.0))
    gz = GaussianProcess(k, mean=ZeroMean(), fitter="scipy-lbfgsb", n_restarts=2).fit(x, mass)
    gc = GaussianProcess(k, mean=ConstantMean(), fitter="scipy-lbfgsb", n_restarts=2).fit(x, mass)
    gf = GaussianProcess(k, mean=FixedMean(lambda P: 1.9 + 0 * P[:, 0], name="nominal"),
                         fitter="scipy-lbfgsb", n_restarts=2).fit(x, mass)
    mz, sz = gz.predict(far, return_std=True)
    np.testing.assert_allclose(mz, 0.0, atol=1e-8)  # a zero mean pulls the mass to 0 kg
    np.testing.assert_allclose(sz, gz.y_scale_ * np.sqrt(gz.kernel_.diag(far)), rtol=1e-8)
    mc = gc.predict(far)
    np.testing.assert_allclose(mc, gc.mean_.constant, atol=1e-8)  # to the fitted constant …
    # … which at the optimum is the generalised-least-squares level 1ᵀK_y⁻¹y / 1ᵀK_y⁻¹1 (full data)
    hp = gc.fit_result_.hyperparameters
    s = gc.y_scale_
    Ky = s**2 * (se_full(x[:, None], x[:, None], hp["constant_value"], hp["length_scale"])
                 + hp["noise_variance"] * np.eye(x.size))
    one = np.ones(x.size)
    c_gls = one @ np.linalg.solve(Ky, mass) / (one @ np.linalg.solve(Ky, one))
    assert gc.mean_.constant == pytest.approx(c_gls, rel=1e-6)
    np.testing.assert_allclose(gf.predict(far), 1.9, atol=1e-8)  # to the nominal value
    # inside the data all three agree with the data
    for g in (gz, gc, gf):
        np.testing.assert_allclose(g.predict([0.12]), 2.0 + 0.1 * np.sin(1.2), atol=5e-3)


def test_normalize_y_is_scale_equivariant():
    rng = np.random.default_rng(6)
    X, y = repeated_data(rng)
    Xs = np.linspace(0, 1, 5)
    out = []
    for scale in (1.0, 1e-9, 1e4):
        gp = GaussianProcess(ConstantKernel(1.0) * SquaredExponential(0.3, (1e-2, 10.0)),
                             fitter="scipy-lbfgsb", n_restarts=2, normalize_y=True).fit(X, scale * y)
        m, s = gp.predict(Xs, return_std=True)
        out.append((m / scale, s / scale, gp.fit_result_.lml, gp.fit_result_.lml_physical + len(y) * np.log(scale)))
    for m, s, lml, lml_phys in out[1:]:
        np.testing.assert_allclose(m, out[0][0], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(s, out[0][1], rtol=1e-6, atol=1e-8)
        assert lml == pytest.approx(out[0][2], abs=1e-7)
        assert lml_phys == pytest.approx(out[0][3], abs=1e-6)


# ---------------------------------------------------------------------------------- save/load
@pytest.mark.parametrize("mean", [ZeroMean(), ConstantMean(), FixedMean(0.5)], ids=["zero", "const", "fixedval"])
def test_to_dict_round_trip_gives_identical_predictions(mean):
    rng = np.random.default_rng(9)
    X, y = repeated_data(rng, d=2)
    gp = GaussianProcess(ConstantKernel(1.0) * Matern52([0.3, 0.3], (1e-2, 10.0)), mean=mean,
                         fitter="scipy-lbfgsb", n_restarts=1).fit(X, y + 1.0)
    d = json.loads(json.dumps(gp.to_dict()))
    gp2 = GaussianProcess.from_dict(d)
    Xs = rng.uniform(-0.5, 1.5, (20, 2))
    for a, b in zip(gp.predict(Xs, return_cov=True), gp2.predict(Xs, return_cov=True)):
        np.testing.assert_array_equal(a, b)
    assert gp2.fit_result_.hyperparameters == gp.fit_result_.hyperparameters
    assert gp2.log_marginal_likelihood() == gp.log_marginal_likelihood()
    np.testing.assert_array_equal(gp2.theta_, gp.theta_)


def test_from_dict_needs_the_callable_of_a_fixed_mean():
    x = np.linspace(0, 1, 6)
    nominal = FixedMean(lambda P: 2.0 * P[:, 0], name="nominal mass")
    gp = GaussianProcess(mean=nominal, fitter=None).fit(x, 2 * x + 0.1 * np.sin(9 * x))
    d = gp.to_dict()
    with pytest.raises(InputError, match="FixedMean"):
        GaussianProcess.from_dict(d)
    gp2 = GaussianProcess.from_dict(d, mean=nominal)
    np.testing.assert_array_equal(gp2.predict([0.3, 2.0]), gp.predict([0.3, 2.0]))


# ---------------------------------------------------------------------------------- bad input
def test_bad_training_data_raise_clear_errors():
    gp = GaussianProcess(fitter=None)
    with pytest.raises(ShapeError, match="X and y"):
        gp.fit(np.arange(5.0), np.arange(4.0))
    with pytest.raises(ShapeError, match="y"):
        gp.fit(np.arange(5.0), np.ones((5, 2)))
    with pytest.raises(ShapeError, match="X"):
        gp.fit(np.ones((5, 2, 1)), np.ones(5))
    with pytest.raises(NonFiniteError, match="y"):
        gp.fit(np.arange(5.0), [1.0, np.nan, 2.0, 3.0, 4.0])
    with pytest.raises(NonFiniteError, match="X"):
        gp.fit([0.0, np.inf, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="two distinct positions"):
        gp.fit([0.3, 0.3, 0.3], [1.0, 1.1, 0.9])
    with pytest.raises(ShapeError, match="ARD"):
        GaussianProcess(SquaredExponential([0.1, 0.2, 0.3]), fitter=None).fit(np.ones((4, 2)) * np.arange(4)[:, None],
                                                                            np.arange(4.0))


def test_bad_settings_and_predict_misuse_raise():
    # scikit-learn convention: the constructor stores, fit() validates before any work
    X, y = np.linspace(0, 1, 5), np.arange(5.0)
    with pytest.raises(InputError, match="noise_variance"):
        GaussianProcess(noise_variance=1.0, noise_variance_bounds=(1e-6, 1e-2)).fit(X, y)
    with pytest.raises(InputError, match="noise_variance"):
        GaussianProcess(noise_variance=-1.0).fit(X, y)
    with pytest.raises(InputError, match="constant"):
        ConstantMean(5.0, (0.0, 1.0))
    with pytest.raises(TypeError):
        GaussianProcess(kernal=SquaredExponential())  # unknown keyword
    with pytest.raises(InputError, match="fitter"):
        GaussianProcess(fitter="gradient-descent").fit(X, y)
    gp = GaussianProcess(fitter=None)
    with pytest.raises(FitError, match="fit"):
        gp.predict([0.1])
    gp.fit(np.linspace(0, 1, 5), np.arange(5.0))
    with pytest.raises(ShapeError, match="dimension"):
        gp.predict(np.ones((3, 2)))
    with pytest.raises(InputError, match="at most one"):
        gp.predict([0.1], return_std=True, return_cov=True)
    with pytest.raises(NonFiniteError):
        gp.predict([np.nan])


def test_warm_start_refit_after_an_added_position_reaches_the_cold_optimum():
    rng = np.random.default_rng(11)
    x = np.sort(rng.uniform(0.0, 1.0, 25))
    y = np.sin(4.0 * x) + 0.02 * rng.standard_normal(x.size)
    kern = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(0.3, (1e-3, 1e2))
    gp = GaussianProcess(kern, warm_start=True, n_restarts=8, n_agree=None).fit(x[:-1], y[:-1])
    assert gp.fit_result_.n_starts == 9  # first fit: the full multi-start
    gp.fit(x, y)
    assert gp.fit_result_.n_starts == 1 and "warm start" in gp.fit_result_.message
    cold = GaussianProcess(kern, n_restarts=8, n_agree=None).fit(x, y)  # reference: every start, same data
    assert gp.log_marginal_likelihood_value_ == pytest.approx(cold.log_marginal_likelihood_value_, abs=1e-6)
    np.testing.assert_allclose(gp.predict(x), cold.predict(x), rtol=1e-5, atol=1e-6)
    # another hyperparameter layout: no warm start, the multi-start runs again
    gp.set_params(kernel=ConstantKernel(1.0) * SquaredExponential([0.3]) + ConstantKernel(0.1))
    gp.fit(x, y)
    assert gp.fit_result_.n_starts == 9
