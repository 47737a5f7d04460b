"""Kernels: values against scikit-learn, derivatives against finite differences, CasADi
expressions against numpy, log-space hyperparameter bookkeeping, serialisation, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.errors import InputError, InputTypeError, ShapeError
from gpff_opt.gp import (
    ConstantKernel,
    LocallyPeriodic,
    Matern12,
    Matern32,
    Matern52,
    Periodic,
    Product,
    SquaredExponential,
    Sum,
    kernel_from_dict,
)

sk_kernels = pytest.importorskip("sklearn.gaussian_process.kernels")


# many small fits: one BLAS thread for the whole module (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_blas_thread")

RNG = np.random.default_rng(7)
X1 = RNG.uniform(0.0, 1.0, (9, 1))
Y1 = RNG.uniform(-0.2, 1.2, (5, 1))
X2 = RNG.uniform(0.0, 1.0, (8, 2))
Y2 = RNG.uniform(0.0, 1.0, (4, 2))


def pairs():
    """(our kernel, equivalent sklearn kernel, X, Y)."""
    sk = sk_kernels
    return [
        ("se", SquaredExponential(0.3), sk.RBF(0.3), X1, Y1),
        ("se-ard", SquaredExponential([0.3, 0.7]), sk.RBF([0.3, 0.7]), X2, Y2),
        ("m12", Matern12(0.4), sk.Matern(0.4, nu=0.5), X1, Y1),
        ("m12-ard", Matern12([0.4, 0.2]), sk.Matern([0.4, 0.2], nu=0.5), X2, Y2),
        ("m32", Matern32(0.4), sk.Matern(0.4, nu=1.5), X1, Y1),
        ("m32-ard", Matern32([0.4, 0.2]), sk.Matern([0.4, 0.2], nu=1.5), X2, Y2),
        ("m52", Matern52(0.25), sk.Matern(0.25, nu=2.5), X1, Y1),
        ("m52-ard", Matern52([0.25, 0.5]), sk.Matern([0.25, 0.5], nu=2.5), X2, Y2),
        ("per", Periodic(0.8, 0.23), sk.ExpSineSquared(0.8, 0.23), X1, Y1),
        ("per-2d", Periodic(0.8, 0.23), sk.ExpSineSquared(0.8, 0.23), X2, Y2),
        ("lp", LocallyPeriodic(0.9, 0.17, 0.6), sk.ExpSineSquared(0.9, 0.17) * sk.RBF(0.6), X1, Y1),
        ("c*se", ConstantKernel(2.5) * SquaredExponential(0.3), sk.ConstantKernel(2.5) * sk.RBF(0.3), X1, Y1),
        (
            "se+c*per",
            SquaredExponential(0.5) + ConstantKernel(0.3) * Periodic(1.1, 0.31),
            sk.RBF(0.5) + sk.ConstantKernel(0.3) * sk.ExpSineSquared(1.1, 0.31),
            X1,
            Y1,
        ),
        (
            "c*(se*m52)",
            ConstantKernel(1.7) * (SquaredExponential(0.5) * Matern52(0.9)),
            sk.ConstantKernel(1.7) * (sk.RBF(0.5) * sk.Matern(0.9, nu=2.5)),
            X2,
            Y2,
        ),
    ]


PAIRS = pairs()
IDS = [p[0] for p in PAIRS]


@pytest.mark.parametrize("name,k,ks,X,Y", PAIRS, ids=IDS)
def test_values_match_sklearn(name, k, ks, X, Y):
    np.testing.assert_allclose(k(X), ks(X), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k(X, Y), ks(X, Y), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k.diag(X), np.diag(ks(X)), rtol=1e-12)
    np.testing.assert_allclose(k.theta, ks.theta, rtol=1e-14)  # same log-parameter order


@pytest.mark.parametrize("name,k,ks,X,Y", PAIRS, ids=IDS)
def test_gradient_matches_sklearn(name, k, ks, X, Y):
    _, dK = k(X, eval_gradient=True)
    _, dKs = ks(X, eval_gradient=True)
    np.testing.assert_allclose(dK, dKs, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name,k,ks,X,Y", PAIRS, ids=IDS)
def test_first_and_second_derivatives_match_finite_differences(name, k, ks, X, Y):
    th0 = k.theta.copy()
    K, dK, d2K = k.evaluate(X, Y, order=2)
    h = 1e-5
    for i in range(th0.size):
        e = np.zeros_like(th0)
        e[i] = h
        Kp, dKp, _ = k.clone_with_theta(th0 + e).evaluate(X, Y, order=1)
        Km, dKm, _ = k.clone_with_theta(th0 - e).evaluate(X, Y, order=1)
        np.testing.assert_allclose(dK[..., i], (Kp - Km) / (2 * h), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(d2K[..., :, i], (dKp - dKm) / (2 * h), rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(d2K, np.swapaxes(d2K, -1, -2), atol=1e-14)  # symmetric in (i, j)


@pytest.mark.parametrize("name,k,ks,X,Y", PAIRS, ids=IDS)
def test_casadi_expression_equals_numpy(name, k, ks, X, Y):
    ca = pytest.importorskip("casadi")
    th = ca.SX.sym("th", k.n_theta)
    Xs = ca.SX.sym("X", *X.shape)
    Ksym = k.casadi(Xs, None, th)
    Kxy = k.casadi(Xs, Y, th)
    f = ca.Function("k", [Xs, th], [Ksym, Kxy])
    Kc, Kxyc = f(X, k.theta)
    np.testing.assert_allclose(np.array(Kc), k(X), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.array(Kxyc), k(X, Y), rtol=1e-13, atol=1e-15)
    # AD gradient of a scalar of the SX kernel equals the analytic dK
    w = RNG.standard_normal((X.shape[0], X.shape[0]))
    g = ca.Function("g", [Xs, th], [ca.gradient(ca.sum2(ca.sum1(Ksym * w)), th)])
    _, dK = k(X, eval_gradient=True)
    np.testing.assert_allclose(np.array(g(X, k.theta)).ravel(), np.einsum("ab,abi->i", w, dK), rtol=1e-10)


def test_theta_is_log_of_free_hyperparameters_and_fixed_ones_are_excluded():
    k = ConstantKernel(2.0, "fixed") * SquaredExponential([0.1, 0.4], [(1e-2, 1.0), (1e-3, 10.0)])
    assert k.hyperparameter_names == ["length_scale[0]", "length_scale[1]"]
    assert k.all_hyperparameter_names == ["constant_value", "length_scale[0]", "length_scale[1]"]
    np.testing.assert_allclose(k.theta, np.log([0.1, 0.4]))
    np.testing.assert_allclose(k.bounds, np.log([[1e-2, 1.0], [1e-3, 10.0]]))
    k.theta = np.log([0.2, 0.3])
    assert k.hyperparameters() == pytest.approx({"constant_value": 2.0, "length_scale[0]": 0.2,
                                                  "length_scale[1]": 0.3})
    # derivative only w.r.t. the free ones, and the fixed amplitude still scales K
    K, dK = k(X2, eval_gradient=True)
    assert dK.shape == (8, 8, 2)
    np.testing.assert_allclose(K, 2.0 * SquaredExponential([0.2, 0.3])(X2), rtol=1e-14)


def test_duplicate_names_get_path_prefixes():
    k = SquaredExponential(0.3) + SquaredExponential(2.0)
    assert k.hyperparameter_names == ["k1.length_scale", "k2.length_scale"]
    k = ConstantKernel(1.0) * SquaredExponential(0.3)
    assert k.hyperparameter_names == ["constant_value", "length_scale"]


def test_composition_copies_children_and_accepts_numbers():
    se = SquaredExponential(0.3)
    k = se + se  # one leaf object used twice must not alias in theta
    k.theta = np.log([0.1, 0.2])
    assert se.theta == pytest.approx(np.log(0.3))
    assert k.hyperparameters() == pytest.approx({"k1.length_scale": 0.1, "k2.length_scale": 0.2})
    k2 = 2.0 * SquaredExponential(0.3)
    assert isinstance(k2, Product) and isinstance(k2.k1, ConstantKernel)
    np.testing.assert_allclose(k2(X1), 2.0 * np.exp(-0.5 * (X1 - X1.T) ** 2 / 0.09), rtol=1e-14)
    assert isinstance(SquaredExponential() + 1.0, Sum)
    with pytest.raises(InputTypeError):
        SquaredExponential() + "a"


def test_locally_periodic_equals_periodic_times_squared_exponential():
    lp = LocallyPeriodic(0.7, 0.13, 0.45)
    prod = Periodic(0.7, 0.13) * SquaredExponential(0.45)
    K1, d1, h1 = lp.evaluate(X1, Y1, order=2)
    K2, d2, h2 = prod.evaluate(X1, Y1, order=2)
    np.testing.assert_allclose(K1, K2, rtol=1e-13)
    np.testing.assert_allclose(d1, d2, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(h1, h2, rtol=1e-10, atol=1e-12)


def test_active_dims_select_position_dimensions():
    k = Periodic(1.0, 0.2, active_dims=[1]) * SquaredExponential(0.5, active_dims=[0])
    ref = (sk_kernels.ExpSineSquared(1.0, 0.2)(X2[:, [1]], Y2[:, [1]])
           * sk_kernels.RBF(0.5)(X2[:, [0]], Y2[:, [0]]))
    np.testing.assert_allclose(k(X2, Y2), ref, rtol=1e-13)
    with pytest.raises(ShapeError, match="active_dims"):
        k(X1)  # only one position dimension


def test_round_trip_to_dict_is_exact():
    k = ConstantKernel(1.0 / 3.0) * LocallyPeriodic(np.pi, 0.1 + 0.2, 7.0 / 3.0) + Matern32(
        [0.1, np.e], length_scale_bounds="fixed")
    d = json.loads(json.dumps(k.to_dict()))
    k2 = kernel_from_dict(d)
    assert k2.hyperparameters() == k.hyperparameters()  # exact floats
    assert k2.structure_key() == k.structure_key()
    np.testing.assert_array_equal(k2(X2), k(X2))
    np.testing.assert_array_equal(k2.bounds, k.bounds)


@pytest.mark.parametrize(
    "make,err,match",
    [
        (lambda: SquaredExponential(5.0, (1e-3, 1.0)), InputError, "outside its bounds"),
        (lambda: SquaredExponential(-1.0), InputError, "> 0"),
        (lambda: SquaredExponential(np.nan), InputError, "> 0"),
        (lambda: SquaredExponential(1.0, (1.0, 1.0)), InputError, "low < high"),
        (lambda: SquaredExponential(1.0, (0.0, 2.0)), InputError, "positive"),
        (lambda: SquaredExponential(1.0, "free"), InputError, "fixed"),
        (lambda: SquaredExponential([1.0, 2.0], [(1e-3, 1.0), (1e-3, 1.0)]), InputError, "outside"),
        (lambda: SquaredExponential([0.1, 0.2], active_dims=[0]), ShapeError, "ARD"),
        (lambda: Periodic(1.0, [0.1, 0.2]), ShapeError, "scalar"),
        (lambda: ConstantKernel(1.0, (2.0, 3.0)), InputError, "outside"),
    ],
)
def test_bad_hyperparameters_raise(make, err, match):
    with pytest.raises(err, match=match):
        make()


def test_ard_length_must_match_position_dimensions():
    k = SquaredExponential([0.1, 0.2, 0.3])
    with pytest.raises(ShapeError, match="3 ARD length scales"):
        k(X2)
    with pytest.raises(ShapeError):
        SquaredExponential(0.1)(np.zeros((2, 2, 2)))
    with pytest.raises(ShapeError, match="Y"):
        SquaredExponential(0.1)(X1, Y2)
