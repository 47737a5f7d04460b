"""Bad inputs to the GP (issue #11, GP items; issue #12's new arguments): each case asserts the
exception class and that the message names the argument. Also: a user fitter's malformed
output never ends as a stored NaN hyperparameter."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse

from gpff_opt.errors import FitError, InputError, InputTypeError, NonFiniteError, ShapeError
from gpff_opt.gp import (
    ConstantKernel,
    FixedMean,
    GaussianProcess,
    LocallyPeriodic,
    Periodic,
    SquaredExponential,
    blas_threads,
)
from gpff_opt.gp.fitters.base import OPTIMAL, Fitter, StartOutcome


# many small fits: one BLAS thread for the whole module (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_blas_thread")


X = np.linspace(0.0, 1.0, 10)
Y = np.sin(3.0 * X)


def fit(**kw):
    return lambda: GaussianProcess(**kw).fit(X, Y)


class BadFitter(Fitter):
    """A user fitter whose solve() returns a malformed answer."""

    def __init__(self, kind):
        self.kind = kind
        self.name = f"bad-{kind}"

    def solve(self, problem, x0):
        n = problem.n_params
        if self.kind == "nan":
            return StartOutcome(x0, np.full(n, np.nan), np.nan, OPTIMAL, "claims optimal")
        if self.kind == "shape":
            return StartOutcome(x0, np.zeros(n + 2), np.nan, OPTIMAL, "claims optimal")
        if self.kind == "dict":
            return {"x": x0, "status": "optimal"}
        if self.kind == "status":
            return StartOutcome(x0, x0, np.nan, "great", "?")
        if self.kind == "raises":
            raise ZeroDivisionError("inside the user's solver")
        if self.kind == "text":
            return StartOutcome(x0, "abc", np.nan, OPTIMAL, "claims optimal")
        raise AssertionError(self.kind)


def sk_style_nan(obj_func, initial_theta, bounds):
    return np.full_like(initial_theta, np.nan), 0.0


CASES = [
    # --- issue #11: ranges that make the numerics meaningless, rejected up front
    ("y-near-1e200", lambda: GaussianProcess().fit(X, 1e200 * Y), InputError, "y"),
    ("y-near-1e200-scipy", lambda: GaussianProcess(fitter="scipy-lbfgsb").fit(X, 1e200 * (1 + Y)), InputError, "y"),
    ("positions-near-1e200", lambda: GaussianProcess().fit(1e200 * X, Y), InputError, "X"),
    ("positions-span-vs-length-scale",
     lambda: GaussianProcess(SquaredExponential(1.0, (1e-30, 1e2))).fit(X, Y), InputError, "length_scale_bounds"),
    ("positions-span-vs-period",
     lambda: GaussianProcess(Periodic(1.0, 0.3, period_bounds=(1e-40, 1.0))).fit(X, Y), InputError, "period_bounds"),
    ("length-scale-bounds-1e-300-1e300", lambda: SquaredExponential(1.0, (1e-300, 1e300)), InputError,
     "length_scale_bounds"),
    ("constant-bounds-1e300", lambda: ConstantKernel(1.0, (1e-5, 1e300)), InputError, "constant_value_bounds"),
    ("period-bounds-1e-200", lambda: Periodic(1.0, 0.3, period_bounds=(1e-200, 1.0)), InputError, "period_bounds"),
    ("decay-bounds-1e-120", lambda: LocallyPeriodic(1.0, 0.3, 1.0, decay_length_scale_bounds=(1e-120, 1.0)),
     InputError, "decay_length_scale_bounds"),
    ("length-scale-1e-150", lambda: SquaredExponential(1e-150, "fixed"), InputError, "length_scale"),
    ("noise-bounds-1e-300", fit(noise_variance_bounds=(1e-300, 1.0)), InputError, "noise_variance_bounds"),
    ("mean-near-1e200", fit(mean=FixedMean(1e200)), InputError, "mean"),
    # --- user fitters: output checked before use
    ("fitter-nan", fit(fitter=BadFitter("nan"), n_restarts=2), FitError, "fitter"),
    ("fitter-wrong-shape", fit(fitter=BadFitter("shape"), n_restarts=1), FitError, "fitter"),
    ("fitter-returns-dict", fit(fitter=BadFitter("dict"), n_restarts=1), FitError, "fitter"),
    ("fitter-unknown-status", fit(fitter=BadFitter("status"), n_restarts=1), FitError, "fitter"),
    ("fitter-raises", fit(fitter=BadFitter("raises"), n_restarts=1), FitError, "fitter"),
    ("fitter-x-text", fit(fitter=BadFitter("text"), n_restarts=1), FitError, "fitter"),
    ("sklearn-style-optimizer-nan", fit(fitter=sk_style_nan, n_restarts=1), FitError, "fitter"),
    # --- constructor arguments (validated when fit starts)
    ("n_threads-0", fit(n_threads=0), InputError, "n_threads"),
    ("n_threads-str", fit(n_threads="2"), InputTypeError, "n_threads"),
    ("n_threads-bool", fit(n_threads=True), InputTypeError, "n_threads"),
    ("n_threads-float", fit(n_threads=1.5), InputTypeError, "n_threads"),
    ("n_restarts-negative", fit(n_restarts=-1), InputError, "n_restarts"),
    ("n_restarts-float", fit(n_restarts=2.5), InputTypeError, "n_restarts"),
    ("seed-negative", fit(seed=-1), InputError, "seed"),
    ("normalize_y-str", fit(normalize_y="yes"), InputTypeError, "normalize_y"),
    ("warm_start-int", fit(warm_start=1), InputTypeError, "warm_start"),
    ("raise_on_failure-none", fit(raise_on_failure=None), InputTypeError, "raise_on_failure"),
    ("fitter_options-list", fit(fitter_options=[1]), InputTypeError, "fitter_options"),
    ("fitter_options-unknown", fit(fitter="scipy-lbfgsb", fitter_options={"bogus": 1}), InputTypeError,
     "fitter_options"),
    ("fitter-unknown-name", fit(fitter="newton"), InputError, "fitter"),
    ("fitter-number", fit(fitter=3), InputTypeError, "fitter"),
    ("kernel-str", fit(kernel="rbf"), InputTypeError, "kernel"),
    ("mean-str", fit(mean="zero"), InputTypeError, "mean"),
    ("noise_variance-negative", fit(noise_variance=-1.0), InputError, "noise_variance"),
    ("noise_variance-nan", fit(noise_variance=np.nan), InputError, "noise_variance"),
    ("noise_variance-outside-bounds", fit(noise_variance=5.0, noise_variance_bounds=(1e-6, 1.0)), InputError,
     "noise_variance"),
    ("noise_variance_bounds-word", fit(noise_variance_bounds="free"), InputError, "noise_variance_bounds"),
    ("noise_variance_bounds-three", fit(noise_variance_bounds=(1e-6, 1e-3, 1.0)), InputError,
     "noise_variance_bounds"),
    ("noise_variance_bounds-reversed", fit(noise_variance_bounds=(1.0, 1e-6)), InputError, "noise_variance_bounds"),
    ("noise_variance_bounds-text", fit(noise_variance_bounds=("a", "b")), InputTypeError, "noise_variance_bounds"),
    ("set_params-unknown", lambda: GaussianProcess().set_params(kernal=None), InputError, "kernal"),
    ("blas_threads-0", lambda: blas_threads(0).__enter__(), InputError, "n"),
    ("blas_threads-bool", lambda: blas_threads(True).__enter__(), InputTypeError, "n"),
    # --- data
    ("X-sparse", lambda: GaussianProcess().fit(scipy.sparse.csr_matrix(X[:, None]), Y), InputTypeError, "X"),
    ("X-complex", lambda: GaussianProcess().fit(X + 1j, Y), InputError, "X"),
    ("X-dicts", lambda: GaussianProcess().fit([{"a": 1}] * 10, Y), InputTypeError, "X"),
    ("X-zero-features", lambda: GaussianProcess().fit(np.empty((10, 0)), Y), ShapeError, "X"),
    ("X-3d", lambda: GaussianProcess().fit(np.zeros((10, 1, 1)), Y), ShapeError, "X"),
    ("X-nan", lambda: GaussianProcess().fit(np.where(X > 0.5, np.nan, X), Y), NonFiniteError, "X"),
    ("y-none", lambda: GaussianProcess().fit(X, None), InputError, "y"),
    ("y-two-columns", lambda: GaussianProcess().fit(X, np.c_[Y, Y]), ShapeError, "y"),
    ("y-inf", lambda: GaussianProcess().fit(X, np.where(X > 0.5, np.inf, Y)), NonFiniteError, "y"),
    ("y-length", lambda: GaussianProcess().fit(X, Y[:-1]), ShapeError, "y"),
    ("one-position", lambda: GaussianProcess().fit(np.zeros(5), np.arange(5.0)), InputError, "X"),
]


@pytest.mark.parametrize("name,call,exc,arg", CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_a_named_error(name, call, exc, arg):
    with pytest.raises(exc) as info:
        call()
    assert arg in str(info.value), str(info.value)




@pytest.fixture(scope="module")
def fitted():
    return GaussianProcess(fitter="scipy-lbfgsb", n_restarts=0).fit(X, Y)


PREDICT_CASES = [
    ("predict-2d-wrong-dims", lambda g: g.predict(np.ones((3, 2))), ShapeError, "X"),
    ("predict-nan", lambda g: g.predict([np.nan]), NonFiniteError, "X"),
    ("predict-std-and-cov", lambda g: g.predict([0.1], return_std=True, return_cov=True), InputError, "return_std"),
    ("score-y-length", lambda g: g.score(X, Y[:-1]), ShapeError, "y"),
    ("score-negative-weight", lambda g: g.score(X, Y, sample_weight=-np.ones_like(Y)), InputError, "sample_weight"),
    ("score-weight-length", lambda g: g.score(X, Y, sample_weight=np.ones(3)), InputError, "sample_weight"),
]


@pytest.mark.parametrize("name,call,exc,arg", PREDICT_CASES, ids=[c[0] for c in PREDICT_CASES])
def test_bad_input_to_a_fitted_gp_raises_a_named_error(fitted, name, call, exc, arg):
    with pytest.raises(exc) as info:
        call(fitted)
    assert arg in str(info.value), str(info.value)


@pytest.mark.parametrize("kind", ["nan", "shape", "dict", "status", "raises", "text"])
def test_malformed_fitter_output_never_stores_nan(kind):
    gp = GaussianProcess(fitter=BadFitter(kind), n_restarts=2, raise_on_failure=False).fit(X, Y)
    res = gp.fit_result_
    assert res.status == "failed" and res.n_failed_starts == 3
    assert np.all(np.isfinite(res.theta))  # the start point is reported, never the NaN
    assert not hasattr(gp, "theta_") and not hasattr(gp, "kernel_")
    assert "fitter" in res.message and f"bad-{kind}" in res.message
    with pytest.raises(FitError, match="fit failed"):
        gp.predict([0.5])


def test_one_bad_start_among_good_ones_is_skipped():
    """A fitter that fails on some starts: the good starts are used, the bad one counted."""
    from gpff_opt.gp.fitters.scipy_lbfgsb import ScipyLbfgsbFitter

    class SometimesNaN(ScipyLbfgsbFitter):
        calls = 0

        def solve(self, problem, x0):
            SometimesNaN.calls += 1
            out = super().solve(problem, x0)
            if SometimesNaN.calls == 2:
                out.x = np.full_like(out.x, np.nan)
            return out

    gp = GaussianProcess(fitter=SometimesNaN(), n_restarts=3).fit(X, Y)
    assert gp.fit_result_.n_failed_starts == 1
    ref = GaussianProcess(fitter="scipy-lbfgsb", n_restarts=3).fit(X, Y)
    assert gp.log_marginal_likelihood_value_ >= ref.log_marginal_likelihood_value_ - 1e-6
    assert np.all(np.isfinite(gp.theta_))


def test_wide_but_admissible_bounds_give_a_finite_fit():
    """Bounds at the edge of the admissible range still fit (finite θ, sensible predictions)."""
    k = ConstantKernel(1.0, (1e-100, 1e100)) * SquaredExponential(0.3, (1e-20, 1e20))
    gp = GaussianProcess(k, fitter="scipy-lbfgsb", noise_variance_bounds=(1e-100, 1e10), n_restarts=8).fit(X, Y)
    assert np.all(np.isfinite(gp.theta_))
    xt = np.linspace(0.05, 0.95, 7)
    np.testing.assert_allclose(gp.predict(xt), np.sin(3.0 * xt), atol=1e-2)
