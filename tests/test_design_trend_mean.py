"""MultilinearMean (the flexible stage's GP trend) against plain numpy.

References: the basis written out by hand; the fitted β against the generalised least-squares
estimate β̂ = (HᵀK_y⁻¹H)⁻¹HᵀK_y⁻¹ȳ at the fitted kernel and noise (the marginal likelihood is
quadratic in β, so its maximiser over β is that estimate — computed here with numpy, not with
the library's likelihood); the posterior mean against m(x*) = h*ᵀβ + k*ᵀK_y⁻¹(ȳ − Hβ) in numpy;
an exactly multilinear function reproduced far outside the data; save/load bit-identical.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.errors import InputError, ShapeError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.gp import ConstantKernel, GaussianProcess, MultilinearMean, SquaredExponential
from gpff_opt.reference.basis import Basis, acceleration, snap


def test_basis_is_the_tensor_product_of_linear_functions():
    X = np.array([[0.1, -0.3], [0.5, 0.2], [-0.2, 0.0]])
    m = MultilinearMean([0.1, -0.1], [0.4, 0.2])
    u1, u2 = (X[:, 0] - 0.1) / 0.4, (X[:, 1] + 0.1) / 0.2
    np.testing.assert_array_equal(m.basis(X), np.column_stack([np.ones(3), u1, u2, u1 * u2]))
    assert m.param_names == ("mean_constant", "mean_u1", "mean_u2", "mean_u1_u2")
    m1 = MultilinearMean([1.0], [2.0])
    x = np.array([[0.0], [3.0]])
    np.testing.assert_array_equal(m1.basis(x), np.array([[1.0, -0.5], [1.0, 1.0]]))
    m3 = MultilinearMean([0, 0, 0], [1, 1, 1])
    assert m3.n_params == 8
    p = np.array([[2.0, 3.0, 5.0]])
    assert sorted(m3.basis(p)[0].tolist()) == sorted([1, 2, 3, 5, 6, 10, 15, 30])


def _data(seed=0):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.15, 0.15, size=(9, 2))
    X = np.repeat(P, 3, axis=0)
    f = 1.0 + 0.4 * X[:, 0] / 0.15 - 0.2 * X[:, 1] / 0.15 + 0.3 * X[:, 0] * X[:, 1] / 0.15**2 \
        + 0.25 * np.cos(np.pi * X[:, 0] / 0.3) * np.cos(np.pi * X[:, 1] / 0.3)
    return P, X, f + 1e-3 * rng.standard_normal(X.shape[0])


def test_fitted_beta_is_the_gls_estimate_and_the_mean_is_numpys():
    P, X, y = _data()
    k = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(0.1, (0.02, 3.0))
    gp = GaussianProcess(k, mean=MultilinearMean([0, 0], [0.15, 0.15]), noise_variance=1e-2,
                         noise_variance_bounds=(1e-8, 1.0), n_restarts=2, seed=0).fit(X, y)
    # numpy: per-position means, K_y = s²(K + σ² diag(1/n)) in physical units
    s = gp.y_scale_
    ybar = np.array([y[3 * i:3 * i + 3].mean() for i in range(len(P))])
    K = s**2 * (gp.kernel_(P) + gp.noise_variance_ / 3 * np.eye(len(P)))
    H = np.column_stack([np.ones(len(P)), P[:, 0] / 0.15, P[:, 1] / 0.15, P[:, 0] * P[:, 1] / 0.15**2])
    Ki = np.linalg.inv(K)
    beta = np.linalg.solve(H.T @ Ki @ H, H.T @ Ki @ ybar)
    np.testing.assert_allclose(gp.mean_.current_params(), beta, rtol=1e-5, atol=1e-6 * np.ptp(ybar))
    Xs = np.random.default_rng(1).uniform(-0.2, 0.2, size=(30, 2))
    Hs = np.column_stack([np.ones(30), Xs[:, 0] / 0.15, Xs[:, 1] / 0.15, Xs[:, 0] * Xs[:, 1] / 0.15**2])
    b = gp.mean_.current_params()  # the GP's own β (compared above), to check the posterior formula
    ref = Hs @ b + s**2 * gp.kernel_(Xs, P) @ Ki @ (ybar - H @ b)
    np.testing.assert_allclose(gp.predict(Xs), ref, rtol=1e-9, atol=1e-12)


def test_an_exactly_multilinear_function_is_followed_outside_the_data():
    """Data on a multilinear surface: far from the data (10 length scales) the estimate is the
    surface, not a constant."""
    rng = np.random.default_rng(3)
    P = rng.uniform(-1, 1, size=(12, 2))
    f = lambda Z: 2.0 - 1.5 * Z[:, 0] + 0.5 * Z[:, 1] + 0.8 * Z[:, 0] * Z[:, 1]  # noqa: E731
    k = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(0.3, (0.05, 0.5))
    gp = GaussianProcess(k, mean=MultilinearMean([0, 0], [1, 1]), noise_variance=1e-6,
                         noise_variance_bounds=(1e-10, 1e-2), n_restarts=2, seed=0).fit(P, f(P))
    far = np.array([[4.0, -4.0], [-5.0, 3.0], [6.0, 6.0]])
    np.testing.assert_allclose(gp.predict(far), f(far), rtol=1e-4)
    # a constant mean returns to its constant there instead
    gc = GaussianProcess(k, mean=None, noise_variance=1e-6, noise_variance_bounds=(1e-10, 1e-2),
                         n_restarts=2, seed=0).fit(P, f(P))
    assert np.max(np.abs(gc.predict(far) - f(far))) > 1.0


def test_save_load_is_bit_identical():
    P, X, y = _data(2)
    B = Basis([acceleration(0), snap(0)])
    Y = np.column_stack([5.0 + 1e-3 * y, -3e-6 * y])
    k = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(0.1, (0.02, 3.0))
    ff = PositionDependentFeedforward(B, kernel=k, mean=MultilinearMean([0, 0], [0.15, 0.15]), n_restarts=1,
                                      noise_variance_bounds=(1e-8, 1.0)).fit(X, Y)
    d = json.loads(json.dumps(ff.to_dict()))
    back = PositionDependentFeedforward.from_dict(d, B)
    Xs = np.random.default_rng(5).uniform(-0.15, 0.15, size=(20, 2))
    m0, s0 = ff.predict(Xs)
    m1, s1 = back.predict(Xs)
    np.testing.assert_array_equal(m0, m1)
    np.testing.assert_array_equal(s0, s1)
    for g0, g1 in zip(ff.gps, back.gps):
        np.testing.assert_array_equal(g0.mean_.current_params(), g1.mean_.current_params())


def test_bad_input_named_errors():
    with pytest.raises(ShapeError, match="scale"):
        MultilinearMean([0, 0], [1.0])
    with pytest.raises(InputError, match="scale"):
        MultilinearMean([0, 0], [1.0, 0.0])
    with pytest.raises(InputError, match="center"):
        MultilinearMean([0, np.nan], [1.0, 1.0])
    with pytest.raises(ShapeError, match="beta"):
        MultilinearMean([0, 0], [1, 1], beta=[1.0, 2.0])
    with pytest.raises(ShapeError, match="coordinates"):
        MultilinearMean([0, 0], [1, 1]).basis(np.zeros((3, 1)))
    with pytest.raises(InputError, match="no coefficients"):
        MultilinearMean([0, 0], [1, 1]).current_params()
    # a GP with the mean on positions of the wrong dimension: a named error, not a numpy broadcast
    k = ConstantKernel(1.0) * SquaredExponential(0.3)
    with pytest.raises(ShapeError, match="coordinates"):
        GaussianProcess(k, mean=MultilinearMean([0, 0], [1, 1])).fit(np.linspace(0, 1, 5), np.arange(5.0))
