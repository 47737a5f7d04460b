"""scikit-learn compatibility of GaussianProcess (issue #12).

References: scikit-learn itself — its estimator checks, ``clone``, ``KFold`` + ``r2_score``
computed by hand against ``cross_val_score``/``GridSearchCV``, its kernels' ``K`` matrices and
``GaussianProcessRegressor.log_marginal_likelihood`` at fixed hyperparameters, and its fitted
hyperparameters (a stationary point of our likelihood).
"""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

sklearn = pytest.importorskip("sklearn")
from sklearn.base import clone  # noqa: E402
from sklearn.exceptions import NotFittedError as SkNotFittedError  # noqa: E402
from sklearn.gaussian_process import GaussianProcessRegressor  # noqa: E402
from sklearn.gaussian_process import kernels as sk  # noqa: E402
from sklearn.metrics import r2_score  # noqa: E402
from sklearn.model_selection import GridSearchCV, KFold, cross_val_score  # noqa: E402
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402

from gpff_opt.errors import FitError, InputError, InputTypeError  # noqa: E402
from gpff_opt.gp import (  # noqa: E402
    ConstantKernel,
    GaussianProcess,
    LocallyPeriodic,
    Matern12,
    Periodic,
    SquaredExponential,
    from_sklearn,
    to_sklearn,
)


# many small fits: one BLAS thread for the whole module (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_blas_thread")


# ------------------------------------------------------------------------------ estimator checks
#: Checks GaussianProcess does not pass, each with its reason (also in the class docstring).
EXPECTED_FAILED = {
    "check_fit1d": "a 1-D X of length n is n positions on a one-dimensional operating range (by design), "
                   "not refused",
}


def _expected_failed(estimator):
    return EXPECTED_FAILED


with warnings.catch_warnings():  # "does not inherit from BaseEstimator" (scikit-learn is optional here)
    warnings.simplefilter("ignore", UserWarning)
    _CHECKS = parametrize_with_checks([GaussianProcess(n_restarts=2)], expected_failed_checks=_expected_failed)


@_CHECKS
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


# ------------------------------------------------------------------------------ model selection
RNG = np.random.default_rng(3)
XD = np.sort(RNG.uniform(0.0, 1.0, 30))[:, None]
YD = np.sin(5.0 * XD[:, 0]) + 0.05 * RNG.standard_normal(30)


def test_clone_copies_the_parameters_and_not_the_fit():
    k = ConstantKernel(2.0) * SquaredExponential(0.3, (1e-2, 1e1))
    gp = GaussianProcess(k, noise_variance=1e-3, n_restarts=3, seed=5, n_threads=1).fit(XD, YD)
    c = clone(gp)
    assert not hasattr(c, "kernel_") and not hasattr(c, "n_features_in_")
    p, q = gp.get_params(deep=False), c.get_params(deep=False)
    assert p.keys() == q.keys()
    assert q["kernel"] is not k and repr(q["kernel"]) == repr(k)
    assert {n: v for n, v in q.items() if n != "kernel"} == {n: v for n, v in p.items() if n != "kernel"}
    np.testing.assert_array_equal(c.fit(XD, YD).predict(XD), gp.predict(XD))  # same seed, same fit


def test_score_is_sklearns_r2():
    gp = GaussianProcess(n_restarts=2).fit(XD[::2], YD[::2])
    yp = gp.predict(XD)
    w = RNG.uniform(0.1, 2.0, YD.size)
    assert gp.score(XD, YD) == pytest.approx(r2_score(YD, yp), rel=1e-12)
    assert gp.score(XD, YD, sample_weight=w) == pytest.approx(r2_score(YD, yp, sample_weight=w), rel=1e-12)


def test_cross_val_score_equals_a_hand_written_kfold_loop():
    gp = GaussianProcess(n_restarts=2)
    scores = cross_val_score(gp, XD, YD, cv=KFold(4, shuffle=True, random_state=0))
    ref = []
    for tr, te in KFold(4, shuffle=True, random_state=0).split(XD):
        g = GaussianProcess(n_restarts=2).fit(XD[tr], YD[tr])
        ref.append(r2_score(YD[te], g.predict(XD[te])))
    np.testing.assert_allclose(scores, ref, rtol=1e-12)
    assert np.all(scores > 0.9)


def test_grid_search_cv_picks_the_best_kernel_by_hand_computed_cv_score():
    grid = {
        "kernel": [ConstantKernel(1.0) * SquaredExponential(0.2), ConstantKernel(1.0) * Matern12(0.2),
                   sk.ConstantKernel(1.0) * sk.RBF(0.2)],  # an sklearn kernel in the grid too
        "noise_variance": [1e-3, 1e-1],
    }
    cv = KFold(3, shuffle=True, random_state=1)
    search = GridSearchCV(GaussianProcess(n_restarts=1), grid, cv=cv).fit(XD, YD)
    means = []
    for params in search.cv_results_["params"]:
        s = [r2_score(YD[te], GaussianProcess(n_restarts=1, **params).fit(XD[tr], YD[tr]).predict(XD[te]))
             for tr, te in cv.split(XD)]
        means.append(np.mean(s))
    np.testing.assert_allclose(search.cv_results_["mean_test_score"], means, rtol=1e-10)
    assert search.best_index_ == int(np.argmax(means))
    assert search.best_estimator_.score(XD, YD) > 0.95


def test_set_params_nested_sklearn_kernel_and_invalid_name():
    gp = GaussianProcess(kernel=sk.ConstantKernel(1.0) * sk.RBF(0.5))
    gp.set_params(kernel__k2__length_scale=0.25)
    assert gp.kernel.k2.length_scale == 0.25
    assert gp.get_params()["kernel__k2__length_scale"] == 0.25
    with pytest.raises(InputError, match="kernal"):
        gp.set_params(kernal=None)


def test_not_fitted_error_is_sklearns_and_a_fit_error():
    with pytest.raises(SkNotFittedError) as e:
        GaussianProcess().predict([[0.1]])
    assert isinstance(e.value, FitError)


def test_pickle_round_trip_of_a_fitted_gp_predicts_identically():
    gp = GaussianProcess(n_restarts=1).fit(XD, YD)
    g2 = pickle.loads(pickle.dumps(gp))
    m1, s1 = gp.predict(XD, return_std=True)
    m2, s2 = g2.predict(XD, return_std=True)
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(s1, s2)


# ------------------------------------------------------------------------------ kernel conversion
X1 = RNG.uniform(0.0, 1.0, (11, 1))
Y1 = RNG.uniform(-0.2, 1.2, (6, 1))
X2 = RNG.uniform(0.0, 1.0, (10, 2))
Y2 = RNG.uniform(0.0, 1.0, (5, 2))

SK_KERNELS = [
    ("rbf", sk.RBF(0.3, (1e-2, 1e2)), X1, Y1),
    ("rbf-ard", sk.RBF([0.3, 0.7], [(1e-2, 1e1), (1e-3, 1e2)]), X2, Y2),
    ("matern-0.5", sk.Matern(0.4, nu=0.5), X1, Y1),
    ("matern-1.5-ard", sk.Matern([0.4, 0.2], nu=1.5), X2, Y2),
    ("matern-2.5", sk.Matern(0.25, nu=2.5), X2, Y2),
    ("matern-inf", sk.Matern(0.25, nu=np.inf), X1, Y1),
    ("expsine", sk.ExpSineSquared(0.8, 0.23, periodicity_bounds=(0.05, 2.0)), X1, Y1),
    ("c*rbf", sk.ConstantKernel(2.5, (1e-2, 1e2)) * sk.RBF(0.3), X1, Y1),
    ("c-fixed*rbf", sk.ConstantKernel(2.5, "fixed") * sk.RBF(0.3), X2, Y2),
    ("rbf+c*expsine", sk.RBF(0.5) + sk.ConstantKernel(0.3) * sk.ExpSineSquared(1.1, 0.31), X1, Y1),
    ("c*(rbf*matern)", sk.ConstantKernel(1.7) * (sk.RBF(0.5) * sk.Matern(0.9, nu=2.5)), X2, Y2),
    ("c*expsine*rbf", sk.ConstantKernel(0.5) * (sk.ExpSineSquared(0.9, 0.17) * sk.RBF(0.6)), X1, Y1),
]
IDS = [k[0] for k in SK_KERNELS]


@pytest.mark.parametrize("name,ks,X,Y", SK_KERNELS, ids=IDS)
def test_converted_kernel_gives_sklearns_K_theta_and_bounds(name, ks, X, Y):
    k = from_sklearn(ks)
    np.testing.assert_allclose(k(X), ks(X), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k(X, Y), ks(X, Y), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k.theta, ks.theta, rtol=1e-14)
    np.testing.assert_allclose(k.bounds, ks.bounds, rtol=1e-14)
    _, dK = k(X, eval_gradient=True)
    _, dKs = ks(X, eval_gradient=True)
    np.testing.assert_allclose(dK, dKs, rtol=1e-10, atol=1e-12)
    back = to_sklearn(k)  # and back: same K again
    np.testing.assert_allclose(back(X, Y), ks(X, Y), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(back.theta, ks.theta, rtol=1e-14)


def test_white_kernel_summand_becomes_the_noise_variance():
    ks = sk.ConstantKernel(1.3) * sk.RBF(0.2) + sk.WhiteKernel(0.04, (1e-6, 1.0))
    k, noise, bounds = from_sklearn(ks, return_noise=True)
    assert noise == 0.04 and bounds == (1e-6, 1.0)
    np.testing.assert_allclose(k(X1) + noise * np.eye(len(X1)), ks(X1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k(X1, Y1), ks(X1, Y1), rtol=1e-12, atol=1e-14)  # white: 0 between X and Y
    with pytest.raises(InputError, match="WhiteKernel"):
        from_sklearn(ks)  # without return_noise the noise cannot go anywhere
    gp = GaussianProcess(kernel=ks, fitter=None, normalize_y=False).fit(XD, YD)
    assert gp.noise_variance_ == pytest.approx(0.04, rel=1e-14)  # exp(log 0.04)
    with pytest.raises(InputError, match="noise_variance"):
        GaussianProcess(kernel=ks, noise_variance=0.5).fit(XD, YD)


@pytest.mark.parametrize(
    "bad,match",
    [
        (sk.RationalQuadratic(), "RationalQuadratic"),
        (sk.Matern(0.3, nu=1.0), "nu"),
        (sk.ConstantKernel() * sk.WhiteKernel(), "WhiteKernel"),
        (sk.WhiteKernel(), "WhiteKernel"),
        (sk.RBF() ** 2, "Exponentiation"),
        (sk.DotProduct(), "DotProduct"),
    ],
    ids=["rq", "matern-nu1", "white-in-product", "white-alone", "exponentiation", "dot-product"],
)
def test_unsupported_sklearn_kernels_are_refused_naming_the_kernel(bad, match):
    with pytest.raises(InputError, match=match) as e:
        from_sklearn(bad)
    assert "kernel" in str(e.value)
    with pytest.raises(InputError, match="kernel"):
        GaussianProcess(kernel=bad).fit(XD, YD)


def test_to_sklearn_refuses_active_dims_and_non_kernels():
    with pytest.raises(InputError, match="active_dims"):
        to_sklearn(SquaredExponential(0.3, active_dims=[1]))
    with pytest.raises(InputTypeError, match="kernel"):
        to_sklearn("RBF")
    with pytest.raises(InputTypeError, match="kernel"):
        from_sklearn(SquaredExponential(0.3))


# ------------------------------------------------------------------------------ likelihood
LML_CASES = [
    ("c*rbf+white", sk.ConstantKernel(1.5) * sk.RBF(0.2) + sk.WhiteKernel(0.01), XD, YD),
    ("matern12+white", sk.ConstantKernel(0.7) * sk.Matern(0.3, nu=0.5) + sk.WhiteKernel(0.02), XD, YD),
    ("rbf-ard+white", sk.ConstantKernel(1.0) * sk.RBF([0.3, 0.6]) + sk.WhiteKernel(0.05), X2,
     np.sin(3 * X2[:, 0]) * np.cos(2 * X2[:, 1])),
    ("periodic+white", sk.ConstantKernel(1.0) * sk.ExpSineSquared(1.0, 0.4) + sk.WhiteKernel(0.03), XD, YD),
]


@pytest.mark.parametrize("name,ks,X,y", LML_CASES, ids=[c[0] for c in LML_CASES])
def test_lml_equals_sklearns_at_fixed_hyperparameters(name, ks, X, y):
    ref = GaussianProcessRegressor(ks, alpha=0.0, optimizer=None).fit(X, y)
    gp = GaussianProcess(kernel=ks, fitter=None, normalize_y=False).fit(X, y)
    assert gp.hyperparameter_names_[-1] == "noise_variance"
    theta = ks.theta  # sklearn's order: kernel, then the WhiteKernel = our [kernel, log σ_n²]
    for shift in (0.0, 0.3):
        th = theta + shift
        lml_ref, g_ref = ref.log_marginal_likelihood(th, eval_gradient=True)
        lml, g = gp.log_marginal_likelihood(th, eval_gradient=True)
        assert lml == pytest.approx(lml_ref, rel=1e-11, abs=1e-11)
        np.testing.assert_allclose(g, g_ref, rtol=1e-8, atol=1e-9)


def test_sklearns_fitted_hyperparameters_are_a_stationary_point_and_our_optimum_agrees():
    ks = sk.ConstantKernel(1.0, (1e-3, 1e3)) * sk.RBF(0.3, (1e-3, 1e2)) + sk.WhiteKernel(1e-2, (1e-8, 1e1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = GaussianProcessRegressor(ks, alpha=0.0, n_restarts_optimizer=5, random_state=0).fit(XD, YD)
    th_sk = ref.kernel_.theta
    gp = GaussianProcess(kernel=ks, normalize_y=False, n_restarts=8).fit(XD, YD)
    lml_at_sk, g = gp.log_marginal_likelihood(th_sk, eval_gradient=True)
    assert lml_at_sk == pytest.approx(ref.log_marginal_likelihood_value_, rel=1e-10)
    assert np.max(np.abs(g)) < 1e-3 * max(1.0, abs(lml_at_sk))  # interior optimum: gradient ≈ 0
    # our fit reaches the same optimum (or a better one)
    assert gp.log_marginal_likelihood_value_ >= ref.log_marginal_likelihood_value_ - 1e-6
    np.testing.assert_allclose(gp.theta_, th_sk, atol=1e-3)
    np.testing.assert_allclose(gp.predict(XD), ref.predict(XD), rtol=1e-4, atol=1e-5)


def test_gaussian_process_accepts_sklearn_kernels_directly_and_stores_them_as_given():
    ks = sk.ConstantKernel(1.0) * sk.Matern(0.3, nu=1.5)
    gp = GaussianProcess(kernel=ks, n_restarts=1)
    assert gp.kernel is ks
    gp.fit(XD, YD)
    assert gp.kernel is ks and ks.k2.length_scale == 0.3  # the caller's kernel is not modified
    d = gp.to_dict()  # stored as its gpff_opt conversion: save/load still exact
    g2 = GaussianProcess.from_dict(d)
    np.testing.assert_array_equal(g2.predict(XD), gp.predict(XD))


def test_locally_periodic_and_periodic_convert_to_sklearn():
    for k in (Periodic(0.7, 0.2), ConstantKernel(2.0) * LocallyPeriodic(0.9, 0.3, 0.5)):
        np.testing.assert_allclose(to_sklearn(k)(X1, Y1), k(X1, Y1), rtol=1e-12, atol=1e-14)
