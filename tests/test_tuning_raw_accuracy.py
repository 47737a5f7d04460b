"""The solver's own answer before the polish: reported with its error, never as a plain 'optimal'.

References are independent of the library: the exact force-limited optimum over the feasible
polygon (qhull, problems/oracles.py) with the lifted model (tests/oracles.py), and brute-force
active-set enumeration of the scaled QP (tests/oracles.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from gpff_opt.errors import SolverError
from gpff_opt.tuning import ILCBF, ILCBFProblem, SolverOutput, Status, filter_basis, learn

from oracles import lifted, qp_by_enumeration
from problems.oracles import qp2d_over_polygon
from test_tuning import D_TRUE, M_TRUE, Loop, make_trial, smooth_reference

TS = 1e-3


@pytest.fixture(scope="module")
def limited():
    from gpff_opt.reference.basis import acceleration, velocity

    N = 600
    r = smooth_reference(N)
    psi = (velocity(0) + acceleration(0)).evaluate(r[:, None], TS)
    loop = Loop()
    fmax = 0.7 * np.max(np.abs(psi.force([D_TRUE, M_TRUE])))
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=fmax)
    e0 = loop.error(r, np.zeros(N))[:, None]
    Phi = lifted(loop.bG, loop.den, N) @ psi.values
    G = np.vstack([psi.values, -psi.values])
    ref = qp2d_over_polygon(2 * Phi.T @ Phi, -2 * Phi.T @ e0[:, 0], G, np.full(2 * N, fmax))
    return prob, e0, ref, r, loop, fmax


def _exact(qp):
    """The scaled QP's exact optimum by enumeration (independent of gpff_opt's polish)."""
    return qp_by_enumeration(qp.P, qp.q, qp.A, qp.l, qp.u)[0]


def test_exact_user_solver_is_optimal_with_tiny_raw_error(limited):
    prob, e0, ref, *_ = limited
    res = prob.solve(e0, np.zeros(2), solver=_exact)
    assert res.status is Status.OPTIMAL
    assert res.raw.within_tolerance and res.raw.x_deviation <= 1e-9
    np.testing.assert_allclose(res.theta, ref, rtol=1e-8)
    np.testing.assert_allclose(res.raw.theta, ref, rtol=1e-8)


def test_zeros_are_reported_with_their_raw_error(limited):
    prob, e0, ref, *_ = limited
    res = prob.solve(e0, np.zeros(2), solver=lambda qp: np.zeros(qp.n))
    assert res.status is Status.OPTIMAL_POLISHED and res.status is not Status.OPTIMAL
    assert res.polish_changed and not res.raw.within_tolerance
    np.testing.assert_array_equal(res.raw.theta, [0.0, 0.0])
    assert res.raw.theta_deviation == pytest.approx(1.0, rel=1e-12)  # ‖0 − θ*‖/‖θ*‖
    assert res.raw.objective_gap > 0 and res.raw.stationarity > 0.1
    assert "polish" in res.message
    np.testing.assert_allclose(res.theta, ref, rtol=1e-8)


@pytest.mark.parametrize("delta", [1e-4, 1e-3])
def test_a_perturbed_optimum_is_reported_with_its_raw_error(limited, delta):
    prob, e0, ref, *_ = limited
    seen = {}

    def perturbed(qp):
        x = _exact(qp)
        seen["x"] = x
        return x + np.array([delta, -delta])

    res = prob.solve(e0, np.zeros(2), solver=perturbed)
    assert res.status is Status.OPTIMAL_POLISHED
    x_star = seen["x"]
    assert res.raw.x_deviation == pytest.approx(delta / max(1.0, np.max(np.abs(x_star))), rel=1e-6)
    np.testing.assert_allclose(res.theta, ref, rtol=1e-8)


def test_an_infeasible_point_is_reported_with_its_violation(limited):
    """1.05 × the optimum: the active force limit is exceeded by 5 % on all N samples' maximum."""
    prob, e0, ref, *_ = limited
    res = prob.solve(e0, np.zeros(2), solver=lambda qp: 1.05 * _exact(qp))
    assert res.status is Status.OPTIMAL_POLISHED
    assert res.raw.max_force_violation == pytest.approx(0.05, rel=1e-6)
    assert res.raw.primal == pytest.approx(0.05, rel=1e-6)  # force rows are scaled by f_max
    assert res.raw.objective_gap < 0  # outside the feasible set: below the optimum
    assert res.max_force_violation <= 1e-9
    np.testing.assert_allclose(res.theta, ref, rtol=1e-8)


def test_a_user_claiming_optimal_with_nan_is_a_failure(limited):
    prob, e0, ref, r, loop, _ = limited
    nan_solver = lambda qp: SolverOutput(np.full(qp.n, np.nan), None, Status.OPTIMAL)
    res = prob.solve(e0, np.zeros(2), solver=nan_solver)
    assert res.status is Status.SOLVER_ERROR and res.theta is None and "non-finite" in res.message
    tuner = ILCBF(prob, theta0=[1.0, 1.0], solver=nan_solver, accept_inaccurate=True)
    with pytest.raises(SolverError, match="non-finite"):
        learn(make_trial(r, loop), tuner, 1)
    np.testing.assert_array_equal(tuner.theta, [1.0, 1.0])  # nothing stored


def test_registered_solvers_raw_within_their_tolerance_on_the_limited_update(limited):
    """Every constrained registered solver: raw answer within its promised TOLERANCE of the
    independent polygon optimum (scaled coordinates), hence status 'optimal'."""
    from gpff_opt.tuning import available_solvers, get_solver

    prob, e0, ref, *_ = limited
    for name in available_solvers():
        slv = get_solver(name)
        if not slv.SUPPORTS_CONSTRAINTS:
            continue
        prob._warm.clear()
        res = prob.solve(e0, np.zeros(2), solver=slv)
        assert res.status is Status.OPTIMAL, (name, res.message)
        dev = np.linalg.norm(res.raw.theta - ref) / np.linalg.norm(ref)
        assert dev <= slv.TOLERANCE, (name, dev)
        np.testing.assert_allclose(res.theta, ref, rtol=1e-8, err_msg=name)


def test_force_limit_and_one_sided_bound_every_solver(limited):
    """Force limit and a one-sided θ bound both active (the bound's other side is infinite): every
    constrained solver's raw answer within its tolerance, θ equal to the exact polygon optimum."""
    from gpff_opt.tuning import available_solvers, get_solver
    from gpff_opt.reference.basis import acceleration, velocity

    prob0, e0, ref_free, r, loop, fmax = limited
    psi = prob0.psi
    m_cap = 0.9 * ref_free[1]  # mass capped below its force-limited optimum: active
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=fmax, theta_bounds=([-np.inf, -np.inf],
                                                                                       [np.inf, m_cap]))
    N = psi.n_samples
    Phi = lifted(loop.bG, loop.den, N) @ psi.values
    G = np.vstack([psi.values, -psi.values, [[0.0, 1.0]]])
    h = np.concatenate([np.full(2 * N, fmax), [m_cap]])
    ref = qp2d_over_polygon(2 * Phi.T @ Phi, -2 * Phi.T @ e0[:, 0], G, h)
    assert ref[1] == pytest.approx(m_cap, rel=1e-12)
    for name in available_solvers():
        slv = get_solver(name)
        if not slv.SUPPORTS_CONSTRAINTS:
            continue
        prob._warm.clear()
        res = prob.solve(e0, np.zeros(2), solver=slv)
        assert res.status is Status.OPTIMAL, (name, res.status, res.message)
        assert {a.kind for a in res.active_constraints} == {"force", "bound"}, name
        np.testing.assert_allclose(res.theta, ref, rtol=1e-8, err_msg=name)
        assert np.linalg.norm(res.raw.theta - ref) / np.linalg.norm(ref) <= slv.TOLERANCE, name
