"""ILCBF as a QP: closed form (12), constraint generation, solver catalogue, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from gpff_opt.errors import InfeasibleError, InputError, InputTypeError, ShapeError, SolverError
from gpff_opt.plant.trial import CallableTrial
from gpff_opt.reference.basis import acceleration, jerk, velocity
from gpff_opt.tuning import (
    ILCBF,
    ILCBFProblem,
    ILCBFWeights,
    QuadraticProgram,
    Status,
    available_solvers,
    filter_basis,
    get_solver,
    kkt_residuals,
    learn,
    polish_active_set,
    register_solver,
)
from gpff_opt.tuning.registry import _REGISTRY

from oracles import closed_loop_polys, eq12_update, lifted, qp_by_enumeration

from problems.oracles import qp2d_over_polygon

TS = 1e-3
M_TRUE, D_TRUE = 2.0, 5.0
KP, KD = 2000.0, 100.0


def smooth_reference(N, Ts=TS, stroke=0.1):
    t = np.arange(N) * Ts
    T = N * Ts
    x = np.clip(t / (0.8 * T), 0, 1)
    return stroke * (10 * x**3 - 15 * x**4 + 6 * x**5)  # quintic point-to-point, at rest at both ends


class Loop:
    """Mass–damper + PD, with the library's filter hook implemented by plain lfilter."""

    def __init__(self, m=M_TRUE, d=D_TRUE):
        self.aG, self.bG, self.den = closed_loop_polys(m, d, KP, KD, TS)
        self.n_axes = 1

    def filter_process_sensitivity(self, x, axis=0):
        return ss.lfilter(self.bG, self.den, x, axis=0)

    def error(self, r, f):
        return ss.lfilter(self.aG, self.den, r) - ss.lfilter(self.bG, self.den, f)


def make_trial(r, loop=None, noise=0.0, seed=0):
    loop = loop or Loop()
    rng = np.random.default_rng(seed)

    def run(f):
        n = noise * rng.standard_normal(r.shape[0])
        return loop.error(r - n, f[:, 0])[:, None]  # e_meas = S(r − n) − SG0 f

    return CallableTrial(run, r[:, None], TS, [0.0])


@pytest.fixture(scope="module")
def setup():
    N = 600
    r = smooth_reference(N)
    basis = velocity(0) + acceleration(0)
    psi = basis.evaluate(r[:, None], TS)
    loop = Loop()
    return N, r, basis, psi, loop


def test_recovers_mass_and_damping_within_three_trials(setup):
    """Noise-free, nominal model = plant, W_f = W_Δf = 0: exact m, d (1e-6 relative) in 3 trials."""
    N, r, basis, psi, loop = setup
    prob = ILCBFProblem(psi, filter_basis(loop, psi))
    for solver in available_solvers():
        hist = learn(make_trial(r, loop), ILCBF(prob, solver=solver), n_trials=3)
        rel = np.abs(hist.theta[-1] - [D_TRUE, M_TRUE]) / [D_TRUE, M_TRUE]
        assert np.all(rel < 1e-6), (solver, hist.theta[-1])
        assert hist.error_2norm[-1, 0] < 1e-8 * hist.error_2norm[0, 0]


def test_qp_equals_lifted_closed_form_eq12(setup):
    """The QP update equals eq. (12) built from lifted N×N matrices (independent oracle)."""
    N, r, basis, psi, loop = setup
    rng = np.random.default_rng(1)
    J = lifted(loop.bG, loop.den, N)
    Psi = psi.values
    we = rng.uniform(0.5, 2.0, N)
    wf = 1e-7 * rng.uniform(0.0, 1.0, N)
    wdf = 1e-6 * rng.uniform(0.0, 1.0, N)
    weights = ILCBFWeights(We=we[:, None], Wf=wf[:, None], Wdf=wdf[:, None])
    prob = ILCBFProblem(psi, filter_basis(loop, psi), weights=weights)
    e_j = loop.error(r, psi.force([1.0, 1.5])[:, 0])[:, None] + 1e-5 * rng.standard_normal((N, 1))
    theta_j = np.array([1.0, 1.5])
    ref = eq12_update(J, Psi, e_j[:, 0], theta_j, np.diag(we), np.diag(wf), np.diag(wdf))
    np.testing.assert_allclose(prob.closed_form(e_j, theta_j), ref, rtol=1e-9)
    for solver in available_solvers():
        res = prob.solve(e_j, theta_j, solver=solver)
        assert res.status is Status.OPTIMAL, (solver, res.message)
        np.testing.assert_allclose(res.theta, ref, rtol=1e-6, err_msg=solver)
        # the reported cost equals criterion (9) evaluated with the lifted model
        e_next = e_j[:, 0] - J @ Psi @ (res.theta - theta_j)
        f, df = Psi @ res.theta, Psi @ (res.theta - theta_j)
        V = e_next @ (we * e_next) + f @ (wf * f) + df @ (wdf * df)
        assert res.cost == pytest.approx(V, rel=1e-8)


def test_force_limit_active_is_exact_against_full_qp(setup):
    """An active force limit: all N samples within f_max(1+1e-6), θ equal to the full N-row QP."""
    N, r, basis, psi, loop = setup
    f_nom = psi.force([D_TRUE, M_TRUE])[:, 0]
    fmax = 0.7 * np.max(np.abs(f_nom))
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=fmax)
    e0 = loop.error(r, np.zeros(N))[:, None]
    # independent exact reference: the 2-D feasible polygon of all 2N rows (qhull), the
    # quadratic minimised over it (lifted model for Φ)
    J = lifted(loop.bG, loop.den, N)
    Phi = J @ psi.values
    G = np.vstack([psi.values, -psi.values])
    ref = qp2d_over_polygon(2 * Phi.T @ Phi, -2 * Phi.T @ e0[:, 0], G, np.full(2 * N, fmax))
    for solver in [s for s in available_solvers() if get_solver(s).SUPPORTS_CONSTRAINTS]:
        res = prob.solve(e0, np.zeros(2), solver=solver)
        assert res.status is Status.OPTIMAL, (solver, res.message)
        f = psi.force(res.theta)[:, 0]
        assert np.max(np.abs(f)) <= fmax * (1 + 1e-6), solver
        assert res.max_force_violation <= 1e-6
        assert any(a.kind == "force" for a in res.active_constraints)
        np.testing.assert_allclose(res.theta, ref, rtol=1e-6, err_msg=solver)
        # KKT of the full problem in physical units: ∇V + Σ μ_k ∂|f_k|/∂θ = 0 with μ ≥ 0
        grad = -2 * Phi.T @ (e0[:, 0] - Phi @ res.theta)
        act = [a for a in res.active_constraints if a.kind == "force"]
        G = np.array([np.sign(f[a.sample]) * psi.values[a.sample] for a in act])
        mu, *_ = np.linalg.lstsq(G.T, -grad, rcond=None)
        assert np.all(mu >= -1e-9 * np.abs(mu).max())
        assert np.linalg.norm(grad + G.T @ mu) <= 1e-6 * np.linalg.norm(grad)


def test_closed_form_refuses_active_constraints(setup):
    N, r, basis, psi, loop = setup
    fmax = 0.5 * np.max(np.abs(psi.force([D_TRUE, M_TRUE])))
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=fmax)
    res = prob.solve(loop.error(r, np.zeros(N))[:, None], np.zeros(2), solver="closed-form")
    assert res.status is Status.SOLVER_ERROR and res.theta is None
    assert "unconstrained" in res.message and "force_limit" in res.message
    # but an inactive limit is fine for the closed form
    prob2 = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=10 * fmax)
    assert prob2.solve(loop.error(r, np.zeros(N))[:, None], np.zeros(2), solver="closed-form").success


def test_parameter_bounds_active(setup):
    N, r, basis, psi, loop = setup
    prob = ILCBFProblem(psi, filter_basis(loop, psi), theta_bounds=([-np.inf, 0.0], [np.inf, 1.5]))
    res = prob.solve(loop.error(r, np.zeros(N))[:, None], np.zeros(2), solver="cvxpy-osqp")
    assert res.success
    assert res.theta[1] == pytest.approx(1.5, abs=1e-9)
    assert [a.parameter for a in res.active_constraints if a.kind == "bound"] == [1]
    # reference: with m fixed at the bound, d is a 1-D least-squares problem
    Phi = filter_basis(loop, psi)[:, 0, :]
    e0 = loop.error(r, np.zeros(N))
    d_ref = Phi[:, 0] @ (e0 - 1.5 * Phi[:, 1]) / (Phi[:, 0] @ Phi[:, 0])
    assert res.theta[0] == pytest.approx(d_ref, rel=1e-8)


def test_error_norm_decreases_monotonically_with_model_mismatch(setup):
    """Nominal model 30 % off in mass, W_f > 0 small: ‖e_j‖₂ decreases every trial."""
    N, r, basis, psi, loop_true = setup
    nominal = Loop(m=1.3 * M_TRUE, d=0.7 * D_TRUE)
    prob = ILCBFProblem(psi, filter_basis(nominal, psi), weights=ILCBFWeights(We=1.0, Wf=1e-12))
    hist = learn(make_trial(r, loop_true), ILCBF(prob), n_trials=8)
    en = hist.error_2norm[:, 0]
    assert np.all(np.diff(en) < 0), en
    assert en[-1] < 1e-3 * en[0]


def test_noise_reproducible_with_seed(setup):
    N, r, basis, psi, loop = setup
    prob = ILCBFProblem(psi, filter_basis(loop, psi))
    h1 = learn(make_trial(r, loop, noise=1e-6, seed=3), ILCBF(prob), 4)
    h2 = learn(make_trial(r, loop, noise=1e-6, seed=3), ILCBF(prob), 4)
    h3 = learn(make_trial(r, loop, noise=1e-6, seed=4), ILCBF(prob), 4)
    np.testing.assert_array_equal(h1.theta, h2.theta)
    assert not np.array_equal(h1.theta, h3.theta)


# ---------------------------------------------------------------- QP catalogue
def _catalogue():
    """Small reference QPs (P ≻ 0) with solutions from brute-force active-set enumeration."""
    rng = np.random.default_rng(7)
    out = []
    for case in range(8):
        n = 2 + case % 3
        m = 3 + case % 4
        M = rng.standard_normal((n, n))
        P = M @ M.T + 0.1 * np.eye(n)
        q = rng.standard_normal(n) * 3
        A = rng.standard_normal((m, n))
        l = -rng.uniform(0.2, 1.0, m)
        u = rng.uniform(0.2, 1.0, m)
        if case % 2:
            l[0] = -np.inf  # one-sided row
        out.append(QuadraticProgram(P, q, A, l, u))
    # an unconstrained case and a degenerate case with duplicate rows
    out.append(QuadraticProgram(np.eye(2), np.array([0.3, -0.2]), np.zeros((0, 2)), np.zeros(0), np.zeros(0)))
    A = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0 + 1e-9]])
    out.append(QuadraticProgram(np.eye(2), np.array([-2.0, -2.0]), A, -np.ones(3), np.ones(3)))
    return out


@pytest.mark.parametrize("solver_name", [s for s in available_solvers() if s != "closed-form"])
@pytest.mark.parametrize("k", range(10))
def test_qp_catalogue_against_every_solver(solver_name, k):
    qp = _catalogue()[k]
    x_ref, _ = qp_by_enumeration(qp.P, qp.q, qp.A, qp.l, qp.u)
    solver = get_solver(solver_name)
    out = solver.solve(qp)
    assert out.x is not None, out.raw_status
    # the raw solver answer within the solver's own tolerance…
    assert np.max(np.abs(out.x - x_ref)) <= solver.TOLERANCE * max(1, np.max(np.abs(x_ref)))
    # …and exact after the verified polish
    y0 = out.y if out.y is not None and out.y.shape == (qp.m,) else np.zeros(qp.m)
    x, y, ok, _ = polish_active_set(qp, out.x, y0)
    assert ok
    np.testing.assert_allclose(x, x_ref, atol=1e-9, rtol=1e-9)
    assert kkt_residuals(qp, x, y).worst < 1e-9


def test_polish_from_poor_start_is_exact():
    for qp in _catalogue():
        x_ref, _ = qp_by_enumeration(qp.P, qp.q, qp.A, qp.l, qp.u)
        x, y, ok, _ = polish_active_set(qp, np.zeros(qp.n) + 5.0)
        assert ok
        np.testing.assert_allclose(x, x_ref, atol=1e-9)


def test_kkt_residuals_detect_a_wrong_point():
    qp = _catalogue()[0]
    x_ref, y_ref = qp_by_enumeration(qp.P, qp.q, qp.A, qp.l, qp.u)
    assert kkt_residuals(qp, x_ref, y_ref).worst < 1e-9
    assert kkt_residuals(qp, x_ref + 1e-3, y_ref).worst > 1e-5


# ---------------------------------------------------------------- registry and user solvers
def test_user_callable_solver_and_registration(setup):
    N, r, basis, psi, loop = setup
    prob = ILCBFProblem(psi, filter_basis(loop, psi))
    e0 = loop.error(r, np.zeros(N))[:, None]

    def my_solver(qp):
        return np.linalg.solve(qp.P, -qp.q)

    res = prob.solve(e0, np.zeros(2), solver=my_solver)
    assert res.success and res.solver == "my_solver"
    np.testing.assert_allclose(res.theta, prob.closed_form(e0, np.zeros(2)), rtol=1e-10)

    def broken(qp):
        raise RuntimeError("boom")

    res = prob.solve(e0, np.zeros(2), solver=broken)
    assert res.status is Status.SOLVER_ERROR and res.theta is None and "boom" in res.message
    with pytest.raises(SolverError, match="solver_error"):
        learn(make_trial(r, loop), ILCBF(prob, solver=broken), 1)

    register_solver("test-closed", type(get_solver("closed-form")))
    try:
        assert prob.solve(e0, np.zeros(2), solver="test-closed").success
        with pytest.raises(InputError, match="already registered"):
            register_solver("test-closed", type(get_solver("closed-form")))
    finally:
        _REGISTRY.pop("test-closed")


# ---------------------------------------------------------------- bad input
def test_bad_input_errors(setup):
    N, r, basis, psi, loop = setup
    phi = filter_basis(loop, psi)
    with pytest.raises(ShapeError, match="filtered_basis"):
        ILCBFProblem(psi, phi[:-1])
    with pytest.raises(InputError, match="We"):
        ILCBFProblem(psi, phi, weights=ILCBFWeights(We=0.0))
    with pytest.raises(InputError, match="Wf"):
        ILCBFProblem(psi, phi, weights=ILCBFWeights(Wf=-1.0))
    with pytest.raises(ShapeError, match="Wdf"):
        ILCBFProblem(psi, phi, weights=ILCBFWeights(Wdf=np.ones(3)))
    with pytest.raises(ShapeError, match="lifted"):
        ILCBFProblem(psi, phi, weights=ILCBFWeights(We=np.eye(N)))
    with pytest.raises(InputError, match="force_limit"):
        ILCBFProblem(psi, phi, force_limit=-1.0)
    with pytest.raises(InputError, match="theta_bounds"):
        ILCBFProblem(psi, phi, theta_bounds=([1.0, 1.0], [0.0, 2.0]))
    with pytest.raises(InputTypeError, match="basis_matrix"):
        ILCBFProblem(psi.values, phi)
    prob = ILCBFProblem(psi, phi)
    e = loop.error(r, np.zeros(N))[:, None]
    with pytest.raises(ShapeError, match="e_j"):
        prob.solve(e[:-3], np.zeros(2))
    bad = e.copy()
    bad[5] = np.nan
    with pytest.raises(InputError, match="e_j"):
        prob.solve(bad, np.zeros(2))
    with pytest.raises(ShapeError, match="theta_j"):
        prob.solve(e, np.zeros(3))
    with pytest.raises(InputError, match="unknown solver"):
        prob.solve(e, np.zeros(2), solver="no-such-solver")


def test_unidentifiable_basis_is_reported(setup):
    N, r, basis, psi, loop = setup
    # a zero column: jerk of a reference that is a straight line
    lin = np.linspace(0, 1, N)[:, None]
    psi_lin = (velocity(0) + jerk(0)).evaluate(np.where(np.arange(N)[:, None] < 2, 0.0, lin), TS)
    vals = psi_lin.values.copy()
    vals[:, 1] = 0.0
    psi0 = type(psi_lin)(vals, psi_lin.column_input, 1, psi_lin.names, psi_lin.units, TS)
    with pytest.raises(InputError, match="jerk"):
        ILCBFProblem(psi0, filter_basis(loop, psi0))
    # two identical columns: R of eq. (12) singular
    dup = type(psi)(np.column_stack([psi.values[:, 1], psi.values[:, 1]]), np.array([0, 0]), 1,
                    ("a", "b"), ("kg", "kg"), TS)
    with pytest.raises(InputError, match="singular|identifiable"):
        ILCBFProblem(dup, filter_basis(loop, dup))


def test_infeasible_constraints_name_the_limit(setup):
    """Mass bounded below while the force limit is below what that mass needs."""
    N, r, basis, psi, loop = setup
    a_max = np.max(np.abs(psi.values[:, 1]))
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=0.5 * M_TRUE * a_max,
                        theta_bounds=([0.0, M_TRUE], [0.0, np.inf]))
    e0 = loop.error(r, np.zeros(N))[:, None]
    for solver in [s for s in available_solvers() if get_solver(s).SUPPORTS_CONSTRAINTS]:
        res = prob.solve(e0, np.zeros(2), solver=solver)
        assert res.status is Status.INFEASIBLE and res.theta is None, (solver, res.status)
        assert "force_limit" in res.message and "acceleration[0]" in res.message
    with pytest.raises(InfeasibleError, match="force_limit"):
        learn(make_trial(r, loop), ILCBF(prob), 1)


def test_recovery_with_the_library_closed_loop():
    """The same 1e-6 / 3-trial recovery with the package's own plant, PID and LinearTrial."""
    from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
    from gpff_opt.reference import back_and_forth

    Ts = 1e-4
    ref = back_and_forth(5e-3, 0.5, 50.0, 5e4, 5e7, Ts, dwell=0.01)
    loop = ClosedLoop(mass_damper(M_TRUE, D_TRUE, Ts), pid_lowpass(150.0, M_TRUE, Ts))
    prob = ILCBFProblem.from_closed_loop(loop, velocity(0) + acceleration(0), ref)
    for solver in available_solvers():
        hist = learn(LinearTrial(loop, ref.r), ILCBF(prob, solver=solver), n_trials=3)
        rel = np.abs(hist.theta[-1] - [D_TRUE, M_TRUE]) / [D_TRUE, M_TRUE]
        assert np.all(rel < 1e-6), (solver, rel)


def test_a_stopped_solver_is_polished_to_the_independent_optimum(setup):
    """OSQP stopped after 2 iterations without its polish: gpff's verified active-set refinement
    still reaches the exact optimum (checked against the independent qhull polygon reference)."""
    N, r, basis, psi, loop = setup
    fmax = 0.7 * np.max(np.abs(psi.force([D_TRUE, M_TRUE])))
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=fmax)
    e0 = loop.error(r, np.zeros(N))[:, None]
    J = lifted(loop.bG, loop.den, N)
    Phi = J @ psi.values
    G = np.vstack([psi.values, -psi.values])
    ref = qp2d_over_polygon(2 * Phi.T @ Phi, -2 * Phi.T @ e0[:, 0], G, np.full(2 * N, fmax))
    res = prob.solve(e0, np.zeros(2), solver=get_solver("osqp", max_iter=2, polishing=False))
    # the rescue is reported as such: not 'optimal', with OSQP's own status and raw error
    assert res.status is Status.OPTIMAL_POLISHED and res.success
    assert res.info["raw_status"] != "solved"  # OSQP itself did not converge
    assert res.raw.solver_status is Status.MAX_ITER and not res.raw.within_tolerance
    assert res.polish_changed and res.raw.x_deviation > get_solver("osqp").TOLERANCE
    assert "polish" in res.message
    np.testing.assert_allclose(res.theta, ref, rtol=1e-8)


def test_a_failed_solver_is_reported_and_stops_the_learner(setup):
    from gpff_opt.tuning import SolverOutput

    N, r, basis, psi, loop = setup
    prob = ILCBFProblem(psi, filter_basis(loop, psi), force_limit=1.0)
    e0 = loop.error(r, np.zeros(N))[:, None]
    gave_up = lambda qp: SolverOutput(None, None, Status.MAX_ITER, iterations=10, raw_status="maximum iterations")
    res = prob.solve(e0, np.zeros(2), solver=gave_up)
    assert res.status is Status.MAX_ITER and res.theta is None and "maximum iterations" in res.message
    with pytest.raises(SolverError, match="max_iter"):
        learn(make_trial(r, loop), ILCBF(prob, solver=gave_up), 1)
    diverged = lambda qp: (_ for _ in ()).throw(RuntimeError("diverged"))
    with pytest.raises(SolverError, match="diverged"):
        learn(make_trial(r, loop), ILCBF(prob, solver=diverged), 1)


def test_degenerate_vertex_with_many_near_twin_rows():
    """A tiny force limit on a back-and-forth reference: ~20 nearly parallel rows active at one
    vertex. Every constrained solver returns the exact optimum (independent polygon reference)."""
    from gpff_opt.plant import ClosedLoop, mass_damper, pid_lowpass
    from gpff_opt.reference import back_and_forth

    Ts = 1e-4
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.02)
    nom = ClosedLoop(mass_damper(2.4, 7.0, Ts), pid_lowpass(100.0, mass=2.0, Ts=Ts))
    prob = ILCBFProblem.from_closed_loop(nom, velocity(0) + acceleration(0), ref, force_limit=0.01)
    e = np.random.default_rng(0).normal(size=(ref.n_samples, 1)) * 1e-5
    Phi = filter_basis(nom, prob.psi)[:, 0, :]
    G = np.vstack([prob.psi.values, -prob.psi.values])
    x_ref = qp2d_over_polygon(2 * Phi.T @ Phi, -2 * Phi.T @ e[:, 0], G, np.full(G.shape[0], 0.01))
    for solver in [s for s in available_solvers() if get_solver(s).SUPPORTS_CONSTRAINTS]:
        prob._warm.clear()
        res = prob.solve(e, np.zeros(2), solver=solver)
        assert res.status is Status.OPTIMAL, (solver, res.message)
        assert res.max_force_violation <= 1e-9
        np.testing.assert_allclose(res.theta, x_ref, rtol=1e-6, atol=1e-9 * np.abs(x_ref).max(), err_msg=solver)


def test_a_single_term_is_a_basis_and_a_string_is_not():
    from gpff_opt.plant import ClosedLoop, mass, pid_lowpass
    from gpff_opt.reference import fourth_order_setpoint

    Ts = 1e-3
    ref = fourth_order_setpoint(0.1, 1.0, 10.0, 1e3, 1e5, Ts, dwell_after=0.1)
    loop = ClosedLoop(mass(1.0, Ts), pid_lowpass(10.0, 1.0, Ts))
    prob = ILCBFProblem.from_closed_loop(loop, acceleration(0), ref)
    assert prob.n_theta == 1 and prob.psi.names == ("acceleration[0]",)
    with pytest.raises(InputTypeError, match="basis"):
        ILCBFProblem.from_closed_loop(loop, "velocity", ref)
