"""Bad inputs to tuning (issue #11, tuning items): each raises a named gpff_opt error whose message
names the argument (or the solver) and what was expected — or, for a user solver's non-finite
answer, ends in a failure status with θ = None (never a NaN θ)."""

from __future__ import annotations

import numpy as np
import pytest

from gpff_opt.errors import GpffError, InputError, InputTypeError, ShapeError, SolverError
from gpff_opt.reference.basis import acceleration, velocity
from gpff_opt.tuning import ILCBF, ILCBFProblem, SolverOutput, Status, filter_basis, get_solver, learn

from test_tuning import Loop, make_trial, smooth_reference

TS = 1e-3


@pytest.fixture(scope="module")
def base():
    N = 300
    r = smooth_reference(N)
    psi = (velocity(0) + acceleration(0)).evaluate(r[:, None], TS)
    loop = Loop()
    phi = filter_basis(loop, psi)
    e0 = loop.error(r, np.zeros(N))[:, None]
    return psi, phi, e0, r, loop


CTOR_CASES = [
    ("max_rounds='abc'", dict(max_rounds="abc"), InputTypeError, "max_rounds"),
    ("max_rounds=2.5", dict(max_rounds=2.5), InputTypeError, "max_rounds"),
    ("max_rounds=0", dict(max_rounds=0), InputError, "max_rounds"),
    ("rows_per_round=None", dict(rows_per_round=None), InputTypeError, "rows_per_round"),
    ("rows_per_round=-1", dict(rows_per_round=-1), InputError, "rows_per_round"),
    ("margin=1", dict(margin=1.0), InputError, "margin"),
    ("margin=-0.1", dict(margin=-0.1), InputError, "margin"),
    ("margin='x'", dict(margin="x"), InputTypeError, "margin"),
    ("screening='yes'", dict(screening="yes"), InputTypeError, "screening"),
    ("lower bound +inf on both", dict(theta_bounds=([np.inf, np.inf], [np.inf, np.inf])), InputError,
     "theta_bounds.*lower.*no finite"),
    ("upper bound -inf on both", dict(theta_bounds=([-np.inf, -np.inf], [-np.inf, -np.inf])), InputError,
     "theta_bounds.*upper.*no finite"),
    ("lower +inf, upper +inf one param", dict(theta_bounds=([0.0, np.inf], [1.0, np.inf])), InputError,
     "acceleration"),
    ("theta_bounds NaN", dict(theta_bounds=([np.nan, 0.0], [1.0, 1.0])), InputError, "theta_bounds"),
    ("theta_bounds not a pair", dict(theta_bounds=[0.0]), InputTypeError, "theta_bounds"),
]


@pytest.mark.parametrize("label,kwargs,exc,pattern", CTOR_CASES, ids=[c[0] for c in CTOR_CASES])
def test_problem_constructor_rejects(base, label, kwargs, exc, pattern):
    psi, phi, *_ = base
    with pytest.raises(exc, match=pattern) as info:
        ILCBFProblem(psi, phi, force_limit=1e3, **kwargs)
    assert isinstance(info.value, GpffError)


def test_infinite_bounds_on_the_meaningful_sides_are_no_bounds(base):
    """−inf ≤ θ ≤ +inf is simply unbounded: same θ as without bounds (closed form (12))."""
    psi, phi, e0, *_ = base
    prob = ILCBFProblem(psi, phi, theta_bounds=([-np.inf, -np.inf], [np.inf, np.inf]))
    res = prob.solve(e0, np.zeros(2), solver="cvxpy-osqp")
    assert res.status is Status.OPTIMAL
    np.testing.assert_allclose(res.theta, ILCBFProblem(psi, phi).closed_form(e0, np.zeros(2)), rtol=1e-9)


@pytest.mark.parametrize("name", ["osqp", "cvxpy-osqp", "cvxpy-clarabel", "closed-form", "daqp", "piqp",
                                  "proxqp", "quadprog"])
def test_unknown_solver_setting_lists_the_valid_ones(name):
    from gpff_opt.tuning import available_solvers

    if name not in available_solvers():
        pytest.skip(f"{name} not installed")
    with pytest.raises(InputTypeError, match=r"bogus_setting.*valid settings") as info:
        get_solver(name, bogus_setting=1)
    assert name in str(info.value)
    valid = get_solver(name).valid_options()
    for opt in list(valid)[:3]:
        assert opt in str(info.value)


def _user(ret):
    return lambda qp: ret(qp) if callable(ret) else ret


BAD_RETURNS = [
    ("string", _user("optimal"), InputTypeError, "my_solver.*str.*expected an array of 2"),
    ("dict", _user({"x": [1.0, 2.0]}), InputTypeError, "my_solver.*dict"),
    ("None", _user(None), InputTypeError, "my_solver.*NoneType"),
    ("wrong length", _user(lambda qp: np.zeros(qp.n + 1)), ShapeError, r"my_solver.*shape \(3,\).*\(2,\)"),
    ("matrix", _user(lambda qp: np.zeros((qp.n, qp.n))), ShapeError, "my_solver.*shape"),
    ("y wrong length", _user(lambda qp: (np.zeros(qp.n), np.zeros(qp.m + 2))), ShapeError, "my_solver.*y"),
    ("SolverOutput x wrong length", _user(lambda qp: SolverOutput(np.zeros(5), None, Status.OPTIMAL)), ShapeError,
     "my_solver.*SolverOutput.x"),
    ("SolverOutput status a string", _user(lambda qp: SolverOutput(np.zeros(qp.n), None, "optimal")),
     InputTypeError, "my_solver.*status"),
    ("non-numeric", _user(lambda qp: ["a", "b"]), InputTypeError, "my_solver.*not numeric"),
]


@pytest.mark.parametrize("label,fn,exc,pattern", BAD_RETURNS, ids=[c[0] for c in BAD_RETURNS])
def test_user_solver_returning_garbage_is_a_named_error(base, label, fn, exc, pattern):
    from gpff_opt.tuning.solvers.callable import CallableSolver

    psi, phi, e0, *_ = base
    prob = ILCBFProblem(psi, phi, force_limit=1e3)
    with pytest.raises(exc, match=pattern):
        prob.solve(e0, np.zeros(2), solver=CallableSolver(fn, name="my_solver"))


NON_FINITE = [
    ("SolverOutput NaN optimal", lambda qp: SolverOutput(np.full(qp.n, np.nan), None, Status.OPTIMAL)),
    ("SolverOutput inf optimal_inaccurate", lambda qp: SolverOutput(np.array([np.inf, 0.0]), None,
                                                                    Status.OPTIMAL_INACCURATE)),
    ("plain NaN array", lambda qp: np.array([np.nan, 1.0])),
    ("pair with NaN x", lambda qp: (np.array([1.0, np.nan]), None)),
]


@pytest.mark.parametrize("label,fn", NON_FINITE, ids=[c[0] for c in NON_FINITE])
@pytest.mark.parametrize("limited", [False, True])
def test_non_finite_user_answer_is_a_failure_never_a_nan_theta(base, label, fn, limited):
    psi, phi, e0, r, loop = base
    prob = ILCBFProblem(psi, phi, force_limit=1e3 if limited else None)
    res = prob.solve(e0, np.zeros(2), solver=fn)
    assert res.status is Status.SOLVER_ERROR and res.theta is None
    assert "non-finite" in res.message
    tuner = ILCBF(prob, theta0=[0.5, 0.5], solver=fn, accept_inaccurate=True)
    with pytest.raises(SolverError, match="solver_error"):
        learn(make_trial(r, loop), tuner, 1)
    np.testing.assert_array_equal(tuner.theta, [0.5, 0.5])


def test_get_solver_rejects_bad_types():
    with pytest.raises(InputTypeError, match="solver"):
        get_solver(3.5)
    with pytest.raises(InputError, match="unknown solver"):
        get_solver("no-such-solver")
