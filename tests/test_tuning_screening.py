"""Screening of the force-limit rows (issue #15, latency): the constraint-generation rounds run on
gpff_opt's own exact QP (``solve_ldp``, NNLS) before the selected solver, which then solves one
QP per update. References: an exhaustive active-set enumeration (small QPs) and the brute-force
QP with *all* 2N force rows solved by quadprog directly (not through gpff_opt) and certified by
its KKT conditions in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import acceleration, back_and_forth, jerk, snap, velocity
from gpff_opt.tuning import ILCBF, ILCBFProblem, QuadraticProgram, Status, available_solvers, get_solver
from gpff_opt.tuning.qp import kkt_residuals, solve_ldp
from gpff_opt.tuning.filtered import filter_basis

from oracles import qp_by_enumeration

TS = 1e-4
N = 1000


def test_solve_ldp_equals_enumeration_on_random_qps():
    """solve_ldp (the screening's QP) against every-active-set enumeration: x to 1e-9, KKT ≤ 1e-9,
    multipliers in OSQP's convention; an infeasible pair of rows is reported (ok = False)."""
    rng = np.random.default_rng(3)
    n_active = 0
    for _ in range(150):
        n, m = int(rng.integers(2, 5)), int(rng.integers(1, 7))
        M = rng.standard_normal((n, n))
        P = M @ M.T + 0.1 * np.eye(n)
        q = 3 * rng.standard_normal(n)
        A = rng.standard_normal((m, n))
        lo, hi = -rng.uniform(0.1, 1.0, m), rng.uniform(0.1, 1.0, m)
        lo[rng.random(m) < 0.3] = -np.inf
        qp = QuadraticProgram(P, q, A, lo, hi)
        x, y, ok = solve_ldp(qp, np.linalg.inv(np.linalg.cholesky(P)))
        x_ref, y_ref = qp_by_enumeration(P, q, A, lo, hi)
        assert ok
        np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(y, y_ref, rtol=1e-7, atol=1e-9)
        assert kkt_residuals(qp, x, y).worst <= 1e-9
        n_active += bool(np.any(y_ref != 0))
    assert n_active >= 100  # most draws have active rows: the test exercises the constrained case
    bad = QuadraticProgram(np.eye(2), np.zeros(2), np.array([[1.0, 0.0], [1.0, 0.0]]),
                           np.array([2.0, -np.inf]), np.array([np.inf, 1.0]))  # x₀ ≥ 2 and x₀ ≤ 1
    assert solve_ldp(bad, np.eye(2))[2] is False


@pytest.fixture(scope="module")
def standard():
    """The standard force-limited problem of benchmarks/ilcbf_solvers.py: one mass–damper axis,
    PID + low-pass, periodic back-and-forth reference, basis {v, a, jerk, snap}, nominal model
    20–30 % off, force limit 70 % of the unconstrained peak."""
    period = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.005)
    r = np.tile(period.r[:, 0], N // period.n_samples + 1)[:N, None]
    C = pid_lowpass(100.0, 2.4, TS)
    machine = LinearTrial(ClosedLoop([mass_damper(2.0, 10.0, TS)], C), r)
    nominal = ClosedLoop([mass_damper(2.4, 7.0, TS)], C)
    psi = (velocity(0) + acceleration(0) + jerk(0) + snap(0)).evaluate(r, TS)
    phi = filter_basis(nominal, psi)[:, 0, :]  # dense (N, nθ): the brute-force reference's Φ
    e0 = machine(psi.force(np.zeros(4))).e
    free = ILCBFProblem(psi, phi[:, None, :])
    fmax = 0.7 * float(np.max(np.abs(psi.force(free.closed_form(e0, np.zeros(4))))))
    return machine, psi, phi, e0, fmax


def brute_force(phi, psi_vals, e, fmax):
    """min ‖e − Φθ‖² s.t. |Ψ_k θ| ≤ f_max for all N samples (2N rows), by quadprog on columns
    scaled to a unit-diagonal Hessian; returns θ and the KKT certificate (numpy) of the answer."""
    quadprog = pytest.importorskip("quadprog")
    H = phi.T @ phi
    g = phi.T @ e
    s = np.sqrt(np.diag(H))
    Hs, gs = H / np.outer(s, s), g / s
    G = np.vstack([psi_vals, -psi_vals]) / s / fmax  # G x ≤ 1
    x, _, _, _, lam, _ = quadprog.solve_qp(Hs, gs, -G.T, -np.ones(G.shape[0]), 0)
    stat = np.max(np.abs(Hs @ x - gs + G.T @ lam)) / (1 + np.max(np.abs(gs)))
    viol = max(float(np.max(G @ x - 1.0)), 0.0)
    comp = float(np.max(lam * np.abs(1.0 - G @ x)))
    assert min(lam) >= 0.0 and max(stat, viol, comp) <= 1e-9, (stat, viol, comp)
    return x / s


def _rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b))


def _key(v):
    """A force row up to sign and scale (|Ψ_k θ| ≤ f_max is two-sided; periodic references repeat rows)."""
    v = v / v[np.argmax(np.abs(v))]
    return tuple(np.round(v, 9))


def test_one_solver_round_on_the_standard_problem_against_all_rows(standard):
    """The promise: screening runs the rounds, so every solver solves one QP (constraint_rounds
    == 1) and its θ is the brute-force all-rows optimum; the solver's active rows bind at that
    optimum. Without screening the same cold update needs more than one solver round (the
    rounds screening takes away), with the same θ.

    The clipped peaks are plateaus: hundreds of the 2N rows bind at the optimum to 1e-9, so θ is
    compared in norm (‖θ − θ_ref‖ ≤ 1e-8 ‖θ_ref‖; the velocity term is ~1e-9 against 1.45 for the
    acceleration term) and by the criterion, to the accuracy constraint generation promises
    (every row within force_tol = 1e-9: no row violated by more, the criterion no more than 1e-9
    below the all-rows optimum's)."""
    machine, psi, phi, e0, fmax = standard
    theta_ref = brute_force(phi, psi.values, e0[:, 0], fmax)
    f_ref = psi.values @ theta_ref
    binding = {_key(psi.values[k]) for k in np.flatnonzero(np.abs(f_ref) >= fmax * (1 - 1e-7))}

    def J(th):  # criterion (9) with W_e = 1 through the dense Φ of the reference
        return float(np.sum((e0[:, 0] - phi @ th) ** 2))

    prob = ILCBFProblem(psi, phi[:, None, :], force_limit=fmax)
    plain = ILCBFProblem(psi, phi[:, None, :], force_limit=fmax, screening=False)
    for name in [s for s in available_solvers() if get_solver(s).SUPPORTS_CONSTRAINTS]:
        prob._warm.clear()
        plain._warm.clear()
        res = prob.solve(e0, np.zeros(4), solver=name)
        assert res.status is Status.OPTIMAL, (name, res.message)
        assert res.constraint_rounds == 1, (name, res.constraint_rounds)
        assert res.info["screening_rounds"] >= 2, name  # the cold update does need rounds
        assert _rel(res.theta, theta_ref) <= 1e-8, (name, res.theta - theta_ref)
        assert np.max(np.abs(psi.values @ res.theta)) <= fmax * (1 + 1e-9)
        assert J(res.theta) >= J(theta_ref) * (1 - 1e-9), name
        assert res.max_force_violation <= 1e-9
        act = {_key(psi.values[a.sample]) for a in res.active_constraints if a.kind == "force"}
        assert act and act <= binding, name
        old = plain.solve(e0, np.zeros(4), solver=name)
        assert old.constraint_rounds >= 2 and old.info["screening_rounds"] == 0, (name, old.constraint_rounds)
        assert _rel(old.theta, res.theta) <= 1e-8, name


@pytest.mark.parametrize("name", ["cvxpy-osqp", "osqp", "daqp", "quadprog"])
def test_every_update_of_a_learning_run_is_one_solver_round(standard, name):
    """Six trials of learning (cold first update, then warm starts): each update is one solver
    round, and θ_j equals the run without screening (each trial's update solved exactly by
    solver rounds alone) at every trial."""
    if name not in available_solvers():
        pytest.skip(f"{name} not installed")
    machine, psi, phi, e0, fmax = standard
    runs = []
    for screening in (True, False):
        prob = ILCBFProblem(psi, phi[:, None, :], force_limit=fmax, screening=screening)
        tuner = ILCBF(prob, solver=name)
        thetas, rounds = [], []
        for _ in range(6):
            rec = machine(psi.force(tuner.theta), theta=tuner.theta)
            res = tuner.update(rec)
            thetas.append(res.theta)
            rounds.append(res.constraint_rounds)
        runs.append((np.array(thetas), rounds))
    (th_s, rounds_s), (th_p, rounds_p) = runs
    assert rounds_s == [1] * 6, rounds_s
    assert max(rounds_p) >= 2, rounds_p
    for j in range(6):  # in norm: see the plateaus in the test above
        assert _rel(th_s[j], th_p[j]) <= 1e-8, (j, th_s[j] - th_p[j])
