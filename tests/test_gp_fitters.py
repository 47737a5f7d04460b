"""Fitters: LML derivatives against finite differences, the CasADi SX likelihood against
numpy, fitted LML against scikit-learn with 10 restarts, period recovery, statuses and
failures, the callable seam and the registry."""

from __future__ import annotations

import numpy as np
import pytest

from gpff_opt.errors import FitError, InputError, InputTypeError
from gpff_opt.gp import (
    ConstantKernel,
    ConstantMean,
    Fitter,
    GaussianProcess,
    LocallyPeriodic,
    Matern32,
    Periodic,
    SquaredExponential,
    available_fitters,
    get_fitter,
    register_fitter,
)
from gpff_opt.gp.fitters.base import StartOutcome, make_starts, spectral_period

casadi = pytest.importorskip("casadi")


# many small fits: one BLAS thread for the whole module (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_blas_thread")


def data_1d(seed, n=15, reps=1):
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(0.0, 1.0, n))
    X = np.repeat(x, reps)
    y = np.sin(6 * X) + 0.3 * X + 0.1 * rng.standard_normal(X.size)
    return X[:, None], (y - y.mean()) / y.std()


def data_2d(seed, n=20):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0.0, 1.0, (n, 2))
    y = np.sin(3 * X[:, 0]) * np.cos(2 * X[:, 1]) + 0.05 * rng.standard_normal(n)
    return X, (y - y.mean()) / y.std()


PROBLEMS = {
    "se-repeated": (lambda: data_1d(0, 8, reps=3), lambda: ConstantKernel(1.0) * SquaredExponential(0.3), None),
    "ard-2d": (lambda: data_2d(1), lambda: ConstantKernel(0.7) * SquaredExponential([0.3, 0.6]), None),
    "matern+per": (lambda: data_1d(2, 12),
                   lambda: Matern32(0.4) + ConstantKernel(0.2) * Periodic(0.9, 0.31), None),
    "lp-constmean": (lambda: data_1d(3, 12, reps=2),
                     lambda: ConstantKernel(1.0) * LocallyPeriodic(1.2, 0.25, 0.8), ConstantMean(0.2)),
}


def problem_of(name, **gp_kw):
    make_data, make_kernel, mean = PROBLEMS[name]
    X, y = make_data()
    gp = GaussianProcess(make_kernel(), mean=mean, noise_variance=0.05, fitter=None, normalize_y=False,
                         **gp_kw).fit(X, y)
    return gp, gp._problem


# ------------------------------------------------------------------------ derivatives of the LML
@pytest.mark.parametrize("name", list(PROBLEMS))
def test_lml_gradient_and_hessian_match_finite_differences(name):
    gp, pr = problem_of(name)
    rng = np.random.default_rng(0)
    x0 = pr.x0 + 0.1 * rng.standard_normal(pr.n_params)
    f, g, H = gp.log_marginal_likelihood(x0, eval_gradient=True, eval_hessian=True)
    h = 1e-5
    g_fd = np.zeros_like(g)
    H_fd = np.zeros_like(H)
    for i in range(pr.n_params):
        e = np.zeros(pr.n_params)
        e[i] = h
        fp, gp_ = gp.log_marginal_likelihood(x0 + e, eval_gradient=True)
        fm, gm = gp.log_marginal_likelihood(x0 - e, eval_gradient=True)
        g_fd[i] = (fp - fm) / (2 * h)
        H_fd[:, i] = (gp_ - gm) / (2 * h)
    np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-5)


def test_lml_gradient_with_fixed_noise_and_fixed_kernel_parts():
    X, y = data_1d(4, 10, reps=2)
    gp = GaussianProcess(ConstantKernel(1.5, "fixed") * SquaredExponential(0.3), noise_variance=0.02,
                         noise_variance_bounds="fixed", fitter=None, normalize_y=False).fit(X, y)
    assert gp.hyperparameter_names_ == ["length_scale"]
    x0 = np.array([np.log(0.25)])
    f, g = gp.log_marginal_likelihood(x0, eval_gradient=True)
    h = 1e-6
    fd = (gp.log_marginal_likelihood(x0 + h) - gp.log_marginal_likelihood(x0 - h)) / (2 * h)
    assert g[0] == pytest.approx(fd, rel=1e-6)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_casadi_sx_likelihood_equals_numpy(name):
    gp, pr = problem_of(name)
    x, p, f = pr.casadi_objective()
    F = casadi.Function("f", [x, p], [f, casadi.gradient(f, x)])
    pv = pr.casadi_parameter_values()
    rng = np.random.default_rng(1)
    for _ in range(3):
        xx = pr.x0 + 0.2 * rng.standard_normal(pr.n_params)
        fv, gv = F(xx, pv)
        lml, g = gp.log_marginal_likelihood(xx, eval_gradient=True)
        assert float(fv) == pytest.approx(-lml, abs=1e-10 * max(1.0, abs(lml)))
        np.testing.assert_allclose(np.array(gv).ravel(), -g, rtol=1e-8, atol=1e-9)


# ------------------------------------------------------------- fitted LML vs scikit-learn
def sklearn_best_lml(X, y, kernel_sk):
    from sklearn.gaussian_process import GaussianProcessRegressor

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = GaussianProcessRegressor(kernel_sk, alpha=0.0, n_restarts_optimizer=10, random_state=0).fit(X, y)
    return g.log_marginal_likelihood_value_, g.kernel_.theta


@pytest.mark.parametrize("fitter,opts", [
    ("casadi-ipopt", {"path": "sx"}),
    ("casadi-ipopt", {"path": "callback"}),
    ("scipy-lbfgsb", {}),
])
@pytest.mark.parametrize("case", ["1d-0", "1d-1", "2d-2", "2d-3", "1d-rep-4"])
def test_fitted_lml_at_least_sklearn_with_10_restarts(case, fitter, opts):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, WhiteKernel

    kind, seed = case.rsplit("-", 1)
    seed = int(seed)
    if kind == "1d":
        X, y = data_1d(seed, 18)
    elif kind == "1d-rep":
        X, y = data_1d(seed, 10, reps=3)
    else:
        X, y = data_2d(seed, 16)
    ls0 = 0.3 if X.shape[1] == 1 else [0.3, 0.3]
    ks = C(1.0, (1e-3, 1e3)) * RBF(ls0, (1e-3, 1e2)) + WhiteKernel(1e-2, (1e-8, 1e1))
    lml_sk, th_sk = sklearn_best_lml(X, y, ks)
    gp = GaussianProcess(ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(ls0, (1e-3, 1e2)),
                         noise_variance=1e-2, noise_variance_bounds=(1e-8, 1e1), fitter=fitter,
                         fitter_options=opts, n_restarts=8, normalize_y=False, seed=0).fit(X, y)
    # same model: our LML at sklearn's optimum is sklearn's value
    assert gp.log_marginal_likelihood(th_sk) == pytest.approx(lml_sk, abs=1e-8)
    res = gp.fit_result_
    assert res.status in ("optimal", "optimal_inaccurate")
    assert res.lml >= lml_sk - 1e-8 * max(1.0, abs(lml_sk))
    assert res.lml == pytest.approx(gp.log_marginal_likelihood(), abs=1e-12)


def test_sx_and_callback_paths_agree_and_the_sx_solver_is_cached():
    from gpff_opt.gp.fitters import casadi_ipopt as ci

    X, y = data_1d(7, 12)
    k = ConstantKernel(1.0) * SquaredExponential(0.3, (1e-3, 1e2))
    lmls = {}
    for path in ("sx", "callback"):
        gp = GaussianProcess(k, fitter="casadi-ipopt", fitter_options={"path": path}, n_restarts=3,
                             normalize_y=False).fit(X, y)
        lmls[path] = gp.fit_result_.lml
        assert gp.fit_result_.solver_status == "Solve_Succeeded"
    assert lmls["sx"] == pytest.approx(lmls["callback"], abs=1e-8)
    n_cached = len(ci._CACHE)
    # new data, same structure and size: no new solver
    gp = GaussianProcess(k, fitter="casadi-ipopt", fitter_options={"path": "sx"}, n_restarts=1,
                         normalize_y=False).fit(X, y[::-1])
    assert len(ci._CACHE) == n_cached
    assert gp.fit_result_.status == "optimal"


# -------------------------------------------------------------------------------- periodic
def test_locally_periodic_kernel_recovers_the_period_within_2_percent():
    rng = np.random.default_rng(0)
    pitch = 0.06  # magnet pitch [m]
    x = np.sort(rng.uniform(0.0, 0.6, 30))  # 10 periods, ≈ 3 samples per period
    X = np.repeat(x, 4)  # four trials per position
    force_ripple = 0.8 * np.sin(2 * np.pi * X / pitch + 0.4) * (1.0 + 0.5 * X)
    y = 3.0 + force_ripple + 0.1 * rng.standard_normal(X.size)
    k = ConstantKernel(1.0) * LocallyPeriodic(1.0, 0.2, 1.0, period_bounds=(0.02, 0.5),
                                              decay_length_scale_bounds=(1e-2, 1e2))
    gp = GaussianProcess(k, mean=ConstantMean(), fitter="casadi-ipopt", n_restarts=6, n_agree=None).fit(X, y)
    res = gp.fit_result_
    assert res.n_starts == 1 + 1 + 6  # initial, spectral period start, Latin hypercube
    assert res.hyperparameters["period"] == pytest.approx(pitch, rel=0.02)
    assert spectral_period(x, np.sin(2 * np.pi * x / pitch), (0.02, 0.5)) == pytest.approx(pitch, rel=0.01)


# --------------------------------------------------------------------- statuses and failures
def test_result_reports_status_bounds_and_hyperparameters():
    x = np.linspace(0.0, 1.0, 12)
    y = np.sin(3 * x)  # noise-free: σ_n² goes to its lower bound
    gp = GaussianProcess(ConstantKernel(1.0) * SquaredExponential(0.3, (1e-2, 1e2)), noise_variance=1e-3,
                         noise_variance_bounds=(1e-6, 1.0), fitter="casadi-ipopt", n_restarts=3,
                         n_agree=None, normalize_y=False).fit(x, y)
    res = gp.fit_result_
    assert res.status == "optimal" and res.solver_status == "Solve_Succeeded"
    assert res.n_starts == 4 and res.n_failed_starts == 0 and len(res.starts) == 4
    assert "noise_variance" in res.at_bound and res.bound_sides["noise_variance"] == "lower"
    assert res.hyperparameters["noise_variance"] == pytest.approx(1e-6, rel=1e-3)
    assert set(res.hyperparameters) == {"constant_value", "length_scale", "noise_variance"}
    assert res.lml == max(s.lml for s in res.starts if s.success)
    assert res.seconds > 0 and res.fitter == "casadi-ipopt"


@pytest.mark.parametrize("opts,solver_status", [
    ({"ipopt_options": {"linear_solver": "ma57"}}, "Invalid_Option"),  # HSL absent: no exception
    ({"max_iter": 1}, "Maximum_Iterations_Exceeded"),
])
def test_ipopt_failure_on_every_start_is_an_error_or_a_failed_status(opts, solver_status):
    X, y = data_1d(5, 10)
    kw = dict(fitter="casadi-ipopt", fitter_options=dict(opts, path="sx"), n_restarts=2)
    with pytest.raises(FitError, match=solver_status):
        GaussianProcess(**kw).fit(X, y)
    gp = GaussianProcess(raise_on_failure=False, **kw).fit(X, y)
    res = gp.fit_result_
    assert res.status == "failed" and solver_status in res.solver_status
    assert res.n_failed_starts == res.n_starts == 3
    with pytest.raises(FitError, match="failed"):
        gp.predict([0.5])


def test_scipy_fitter_statuses():
    X, y = data_1d(6, 10)
    gp = GaussianProcess(fitter="scipy-lbfgsb", n_restarts=2, normalize_y=False).fit(X, y)
    assert gp.fit_result_.status in ("optimal", "optimal_inaccurate")
    with pytest.raises(FitError, match="all 3"):
        GaussianProcess(fitter="scipy-lbfgsb", fitter_options={"maxiter": 1}, n_restarts=2).fit(X, y)


def test_non_positive_definite_at_the_start_is_a_failed_start_not_a_crash():
    x = np.array([0.0, 1e-9, 1.0, 2.0])
    y = np.array([1.0, -1.0, 0.5, 0.2])
    # σ_n² fixed tiny, huge length scale: K_y numerically singular at the start
    gp = GaussianProcess(ConstantKernel(1.0, "fixed") * SquaredExponential(1e3, (1e2, 1e4)),
                         noise_variance=1e-300, noise_variance_bounds="fixed", fitter="scipy-lbfgsb",
                         n_restarts=0, raise_on_failure=False).fit(x, y)
    assert gp.fit_result_.status == "failed"
    with pytest.raises(FitError):
        gp.predict([0.5])


# ------------------------------------------------------------------ the seam and the registry
def test_callable_optimizer_seam_matches_builtin():
    from scipy.optimize import fmin_l_bfgs_b

    calls = []

    def my_optimizer(obj_func, initial_theta, bounds):  # scikit-learn's signature
        calls.append(initial_theta.copy())
        theta, fmin, _ = fmin_l_bfgs_b(obj_func, initial_theta, bounds=bounds, pgtol=1e-10, factr=10)
        return theta, fmin

    X, y = data_2d(2, 14)
    k = ConstantKernel(1.0) * SquaredExponential([0.3, 0.3], (1e-3, 1e2))
    gp = GaussianProcess(k, fitter=my_optimizer, n_restarts=3, normalize_y=False).fit(X, y)
    ref = GaussianProcess(k, fitter="casadi-ipopt", n_restarts=3, normalize_y=False).fit(X, y)
    assert len(calls) == 4 and gp.fit_result_.fitter == "my_optimizer"
    assert gp.fit_result_.lml == pytest.approx(ref.fit_result_.lml, abs=1e-7)
    assert gp.fit_result_.status in ("optimal", "optimal_inaccurate")

    def bad(obj_func, initial_theta, bounds):
        return bounds[:, 1] + 1.0, 0.0  # outside the bounds

    gp = GaussianProcess(k, fitter=bad, n_restarts=1, raise_on_failure=False).fit(X, y)
    assert gp.fit_result_.status == "failed" and "out_of_bounds" in gp.fit_result_.solver_status


def test_registry():
    assert available_fitters()[:2] == ["casadi-ipopt", "scipy-lbfgsb"]
    with pytest.raises(InputError, match="unknown fitter"):
        get_fitter("nope")
    with pytest.raises(InputTypeError):
        get_fitter(42)
    with pytest.raises(InputTypeError, match="fitter_options"):
        get_fitter("scipy-lbfgsb", no_such_option=1)

    class KeepStart(Fitter):  # a custom fitter through the same seam
        name = "keep-start"

        def solve(self, problem, x0):
            return StartOutcome(x0, x0.copy(), np.nan, "optimal", "kept")

    from gpff_opt.gp.fitters import _REGISTRY

    register_fitter("keep-start", KeepStart)
    try:
        X, y = data_1d(8, 8)
        gp = GaussianProcess(fitter="keep-start", n_restarts=0, normalize_y=False).fit(X, y)
        np.testing.assert_array_equal(gp.theta_, gp._problem.x0)
        assert gp.fit_result_.lml == pytest.approx(gp.log_marginal_likelihood(gp._problem.x0))
    finally:        # the registry is process-wide: leave it as it was for the other test files
        _REGISTRY.pop("keep-start", None)


def test_starts_are_seeded_inside_the_bounds_and_begin_with_the_initial_value():
    gp, pr = problem_of("lp-constmean")
    s1 = make_starts(pr, 8, seed=3)
    s2 = make_starts(pr, 8, seed=3)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(s1[0], pr.x0)
    assert s1.shape == (1 + 1 + 8, pr.n_params)  # + spectral period start
    assert np.all(s1 >= pr.bounds[:, 0]) and np.all(s1 <= pr.bounds[:, 1])
    assert not np.array_equal(make_starts(pr, 8, seed=4), s1)


# --------------------------------------------------------------------- early stop of the multi-start
class _ScriptedFitter(Fitter):
    """Returns scripted end points, one per start, in order (to test the multi-start's bookkeeping)."""

    name = "scripted"

    def __init__(self, points):
        self.points = [np.asarray(p, float) for p in points]
        self.calls = 0

    def solve(self, problem, x0):
        x = self.points[self.calls]
        self.calls += 1
        return StartOutcome(x0, x, np.nan, "optimal", "ok", "", 1, 0.0)


def test_n_agree_stops_once_the_best_lml_is_confirmed_and_a_better_start_restarts_the_count():
    from gpff_opt.gp.fitters.base import run_multistart

    gp, problem = problem_of("ard-2d")
    good = GaussianProcess(ConstantKernel(0.7) * SquaredExponential([0.3, 0.6]), noise_variance=0.05,
                           normalize_y=False, n_agree=None).fit(*data_2d(1)).theta_
    bad = problem.x0.copy()
    assert problem.lml(good) > problem.lml(bad) + 1.0  # two points, the second clearly better
    starts = np.tile(problem.x0, (6, 1))
    # bad, good, bad, good: the second "good" confirms the best → stop after 4 of 6 starts
    f = _ScriptedFitter([bad, good, bad, good, good, good])
    res, x = run_multistart(f, problem, starts, n_agree=2)
    assert f.calls == 4 and res.n_starts == 4 and len(res.starts) == 4
    np.testing.assert_array_equal(x, good)
    assert "stopped after 4 of 6 planned" in res.message
    # bad, bad: agreement on a worse point also stops (the rule counts, it does not know the optimum)
    f = _ScriptedFitter([bad, bad, good])
    res, x = run_multistart(f, problem, starts[:3], n_agree=2)
    assert f.calls == 2 and res.n_starts == 2
    # None: every start runs
    f = _ScriptedFitter([good] * 6)
    res, _ = run_multistart(f, problem, starts, n_agree=None)
    assert f.calls == 6 and res.n_starts == 6 and "stopped" not in res.message


@pytest.mark.parametrize("case", ["1d-0", "2d-2", "ripple"])
def test_early_stopped_multistart_reaches_the_lml_of_every_start_and_of_sklearn(case):
    """The default n_agree=3 runs fewer starts but reaches the optimum of all 9 starts, which is
    at least scikit-learn's with 10 restarts (the independent reference)."""
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, ExpSineSquared, WhiteKernel

    if case == "ripple":
        rng = np.random.default_rng(5)
        x = np.sort(rng.uniform(0.0, 1.0, 40))
        y = 0.05 * np.sin(2 * np.pi * x / 0.1) * (1.0 + 0.5 * x) + 0.01 * rng.standard_normal(x.size)
        X, y = x[:, None], (y - y.mean()) / y.std()
        ours = ConstantKernel(1.0, (1e-3, 1e3)) * LocallyPeriodic(
            1.0, 0.3, 1.0, length_scale_bounds=(1e-2, 1e2), period_bounds=(0.03, 1.0),
            decay_length_scale_bounds=(1e-2, 1e2))
        ks = C(1.0, (1e-3, 1e3)) * (ExpSineSquared(1.0, 0.3, (1e-2, 1e2), (0.03, 1.0)) * RBF(1.0, (1e-2, 1e2)))
    else:
        X, y = data_1d(0, 18) if case == "1d-0" else data_2d(2, 16)
        ls0 = 0.3 if X.shape[1] == 1 else [0.3, 0.3]
        ours = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(ls0, (1e-3, 1e2))
        ks = C(1.0, (1e-3, 1e3)) * RBF(ls0, (1e-3, 1e2))
    lml_sk, _ = sklearn_best_lml(X, y, ks + WhiteKernel(1e-2, (1e-8, 1e1)))
    kw = dict(noise_variance=1e-2, noise_variance_bounds=(1e-8, 1e1), n_restarts=8, normalize_y=False, seed=0)
    every = GaussianProcess(ours, n_agree=None, **kw).fit(X, y)
    early = GaussianProcess(ours, **kw).fit(X, y)
    assert early.fit_result_.n_starts < every.fit_result_.n_starts == (10 if case == "ripple" else 9)  # + spectral start
    assert early.fit_result_.lml == pytest.approx(every.fit_result_.lml, abs=1e-6 * max(1.0, abs(every.fit_result_.lml)))
    assert early.fit_result_.lml >= lml_sk - 1e-8 * max(1.0, abs(lml_sk))
