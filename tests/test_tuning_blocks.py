"""Block structure of Φ = S G0 Ψ (eq. (13)): set-up memory ∝ Σ per-axis terms, same update as the
dense lifted eq. (12) (independent oracle: N×N lifted matrices, tests/oracles.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as ss

from gpff_opt.reference.basis import acceleration, jerk, velocity
from gpff_opt.tuning import FilteredBasis, ILCBFProblem, Status, filter_basis, filter_basis_blocks

from oracles import closed_loop_polys, eq12_update, lifted

TS = 1e-3
AXES = [(2.0, 5.0), (1.2, 9.0)]  # (m, d) per axis
KP, KD = 2000.0, 100.0


class TwoAxes:
    """Two decoupled mass–damper + PD axes, filtered by plain lfilter."""

    n_axes = 2

    def __init__(self):
        self.polys = [closed_loop_polys(m, d, KP, KD, TS) for m, d in AXES]

    def filter_process_sensitivity(self, x, axis=0):
        _, bG, den = self.polys[axis]
        return ss.lfilter(bG, den, x, axis=0)

    def error(self, r, f):
        return np.column_stack([ss.lfilter(a, den, r[:, i]) - ss.lfilter(b, den, f[:, i])
                                for i, (a, b, den) in enumerate(self.polys)])


@pytest.fixture(scope="module")
def two_axes():
    N = 250
    t = np.arange(N) / N
    x = np.clip(t / 0.8, 0, 1)
    r1 = 0.1 * (10 * x**3 - 15 * x**4 + 6 * x**5)
    r = np.column_stack([r1, -0.5 * r1])
    basis = velocity(0) + acceleration(0) + velocity(1) + acceleration(1) + jerk(1)
    psi = basis.evaluate(r, TS)
    return N, r, psi, TwoAxes()


def test_blocks_hold_only_the_per_axis_terms(two_axes):
    N, r, psi, loop = two_axes
    fb = filter_basis_blocks(loop, psi)
    assert [list(c) for c in fb.columns] == [[0, 1], [2, 3, 4]]
    assert fb.nbytes == N * psi.n_theta * 8  # ∝ Σ per-axis terms, no zero blocks
    dense = filter_basis(loop, psi)
    assert dense.shape == (N, 2, 5) and dense.nbytes == 2 * N * 5 * 8
    # dense equals column-by-column lfilter, zeros off the blocks
    np.testing.assert_array_equal(dense[:, 0, 2:], 0.0)
    np.testing.assert_array_equal(dense[:, 1, :2], 0.0)
    np.testing.assert_allclose(dense[:, 1, 4], loop.filter_process_sensitivity(psi.values[:, 4], 1), rtol=1e-14)
    back = FilteredBasis.from_dense(dense)
    for c1, c2, v1, v2 in zip(back.columns, fb.columns, back.values_t, fb.values_t):
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(v1, v2)


@pytest.mark.parametrize("weighted", [False, True])
def test_block_update_equals_lifted_eq12(two_axes, weighted):
    N, r, psi, loop = two_axes
    from gpff_opt.tuning import ILCBFWeights

    rng = np.random.default_rng(3)
    we = rng.uniform(0.5, 2.0, (N, 2)) if weighted else np.ones((N, 2))
    wdf = 1e-7 * rng.uniform(0, 1, (N, 2)) if weighted else np.zeros((N, 2))
    weights = ILCBFWeights(We=we, Wdf=wdf) if weighted else None
    prob = ILCBFProblem.from_closed_loop(loop, psi, None, weights=weights)
    prob_dense = ILCBFProblem(psi, filter_basis(loop, psi), weights=weights)
    theta_j = np.array([4.0, 1.5, 8.0, 1.0, 0.0])
    e_j = loop.error(r, psi.force(theta_j)) + 1e-6 * rng.standard_normal((N, 2))
    # lifted oracle: outputs stacked axis after axis, J = blkdiag(J_0, J_1), Ψ stacked per input
    J = sla.block_diag(*[lifted(b, den, N) for _, b, den in loop.polys])
    Psi = np.zeros((2 * N, 5))
    for c in range(5):
        i = psi.column_input[c]
        Psi[i * N:(i + 1) * N, c] = psi.values[:, c]
    e_st = e_j.T.reshape(-1)
    ref = eq12_update(J, Psi, e_st, theta_j, np.diag(we.T.reshape(-1)), np.zeros((2 * N, 2 * N)),
                      np.diag(wdf.T.reshape(-1)))
    np.testing.assert_allclose(prob.closed_form(e_j, theta_j), ref, rtol=1e-9)
    np.testing.assert_allclose(prob_dense.closed_form(e_j, theta_j), ref, rtol=1e-9)
    res = prob.solve(e_j, theta_j, solver="closed-form")
    assert res.status is Status.OPTIMAL
    np.testing.assert_allclose(res.theta, ref, rtol=1e-9)
    # criterion (9) with the lifted model equals the reported cost
    e_next = e_st - J @ Psi @ (res.theta - theta_j)
    df = Psi @ (res.theta - theta_j)
    V = e_next @ (we.T.reshape(-1) * e_next) + df @ (wdf.T.reshape(-1) * df)
    assert res.cost == pytest.approx(V, rel=1e-8)


def test_multi_round_updates_reuse_one_compiled_problem():
    """The row budget is fixed per problem: a learning run whose updates need 1–3 constraint-
    generation rounds of the solver (``screening=False``: every round is a cvxpy solve) compiles
    the cvxpy problem once (in ILCBF's set-up), never per round, and the memory of the set-up is
    N·Σ per-axis terms (4 axes × 4 terms)."""
    from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
    from gpff_opt.reference import back_and_forth, snap
    from gpff_opt.tuning import ILCBF, get_solver, learn

    Ts = 1e-4
    period = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.005)
    N = 1000
    r1 = np.tile(period.r[:, 0], N // period.n_samples + 1)[:N]
    r = np.column_stack([np.roll(r1, 37 * a) * (1 + 0.1 * a) for a in range(4)])
    C = pid_lowpass(100.0, 2.4, Ts)
    machine = LinearTrial(ClosedLoop([mass_damper(2.0 + 0.3 * a, 10.0, Ts) for a in range(4)], C), r)
    nominal = ClosedLoop([mass_damper(2.4 + 0.3 * a, 7.0, Ts) for a in range(4)], C)
    basis = None
    for a in range(4):
        for fn in (velocity, acceleration, jerk, snap):
            basis = fn(a) if basis is None else basis + fn(a)
    psi = basis.evaluate(r, Ts)
    fb = filter_basis_blocks(nominal, psi)
    assert fb.nbytes == N * 16 * 8 and filter_basis(nominal, psi).nbytes == 4 * fb.nbytes
    free = ILCBFProblem(psi, fb)
    e0 = machine(psi.force(np.zeros(16))).e
    fmax = 0.7 * np.max(np.abs(psi.force(free.closed_form(e0, np.zeros(16)))), axis=0)
    prob = ILCBFProblem(psi, fb, force_limit=fmax, screening=False)
    slv = get_solver("cvxpy-osqp")
    hist = learn(machine, ILCBF(prob, solver=slv), n_trials=4)
    rounds = [res.constraint_rounds for res in hist.results]
    assert max(rounds) >= 2, rounds
    assert all(res.success and res.max_force_violation <= 1e-9 for res in hist.results)
    assert list(slv._cache) == [(16, prob.row_budget)]
