"""gpff_opt.design: criteria against brute-force numpy, design invariants, bad input.

References: mutual information MI(A) = H(V∖A) − H(V∖A | A) from explicit log-determinants of
Gaussian covariances (Krause, Singh & Guestrin 2008, eq. (5)); posterior variances from a plain
numpy solve and from GaussianProcess.predict; convex-hull membership from the hull's half-spaces
(scipy.spatial.ConvexHull, a different algorithm than Delaunay.find_simplex).
"""

from __future__ import annotations

import numpy as np
import pytest

from gpff_opt.design import GreedyState, SequentialDesign, inside_hull, observation_covariance, random_subset
from gpff_opt.errors import InputError, ShapeError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, GaussianProcess, SquaredExponential
from gpff_opt.reference.basis import Basis, BasisMatrix, acceleration, velocity


# ---------------------------------------------------------------------------- brute force
def _gauss_entropy(S):
    """H = ½ log det(2πe S) of a Gaussian vector with covariance S."""
    if S.shape[0] == 0:
        return 0.0
    sign, ld = np.linalg.slogdet(2 * np.pi * np.e * S)
    assert sign > 0
    return 0.5 * ld


def _mi_brute(S, A):
    """MI(A) = H(Ā) − H(Ā | A), Ā = V ∖ A, by explicit log-determinants."""
    n = S.shape[0]
    A = list(A)
    Ab = [i for i in range(n) if i not in A]
    if not A or not Ab:
        return 0.0
    Sbb, Sba, Saa = S[np.ix_(Ab, Ab)], S[np.ix_(Ab, A)], S[np.ix_(A, A)]
    cond = Sbb - Sba @ np.linalg.inv(Saa) @ Sba.T
    return _gauss_entropy(Sbb) - _gauss_entropy(cond)


def _pool(seed, n=12, dim=2):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(n, dim))


def _kernel(ls, amp=1.0):
    return ConstantKernel(amp) * SquaredExponential(ls)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dim", [1, 2])
def test_mi_gain_equals_brute_force_log_determinants(seed, dim):
    X = _pool(seed, 11, dim)
    kernels = [_kernel(0.6, 1.0), _kernel(0.3, 2.0)]
    noises = [0.05, 0.01]
    n_rep = 4
    Sig = [observation_covariance(k, X, nz, n_rep) for k, nz in zip(kernels, noises)]
    A = [3, 7]
    st = GreedyState(Sig, [nz / n_rep for nz in noises], A, "mi")
    for _ in range(4):  # after each rank-one update, the gains stay exact
        rem, val = st.scores()
        for y, v in zip(rem, val):
            ref = sum(_mi_brute(S, A + [int(y)]) - _mi_brute(S, A) for S in Sig)
            assert v == pytest.approx(ref, rel=1e-9, abs=1e-10)
        best = int(rem[np.argmax(val)])
        # the greedy choice maximises the brute-force MI of the enlarged set
        brute = [sum(_mi_brute(S, A + [int(y)]) for S in Sig) for y in rem]
        assert best == int(rem[int(np.argmax(brute))])
        st.add(best)
        A = A + [best]


def test_mi_of_last_candidate_is_its_entropy_gain():
    """With one candidate left, Ā is empty: δ_y = σ²_{y|A}/σ²_y."""
    X = _pool(4, 5, 1)
    S = observation_covariance(_kernel(0.5), X, 0.02, 1)
    st = GreedyState([S], [0.02], [0, 1, 2, 3], "mi")
    rem, val = st.scores()
    assert rem.tolist() == [4]
    assert val[0] == pytest.approx(_mi_brute(S, [0, 1, 2, 3, 4]) - _mi_brute(S, [0, 1, 2, 3]), abs=1e-12)
    A = [0, 1, 2, 3]
    cond = S[4, 4] - S[4, A] @ np.linalg.solve(S[np.ix_(A, A)], S[A, 4])
    assert val[0] == pytest.approx(0.5 * np.log(cond / S[4, 4]), rel=1e-10)


@pytest.mark.parametrize("dim", [1, 2])
def test_variance_criterion_equals_numpy_and_gp_predict(dim):
    X = _pool(5, 10, dim)
    k = _kernel(0.4, 1.5)
    nz, n_rep = 0.03, 5
    A = [0, 4, 8]
    st = GreedyState([observation_covariance(k, X, nz, n_rep)], [nz / n_rep], A, "variance")
    rem, val = st.scores()
    K = k(X)
    KAA = K[np.ix_(A, A)] + nz / n_rep * np.eye(len(A))
    ref = np.array([K[y, y] - K[y, A] @ np.linalg.solve(KAA, K[A, y]) for y in rem])
    np.testing.assert_allclose(val, ref, rtol=1e-10, atol=1e-14)
    # the same as the GP's posterior variance (eq. (8)) with these hyperparameters, n_rep trials each
    Xtr = np.repeat(X[A], n_rep, axis=0)
    y = np.sin(3 * Xtr[:, 0]) + 0.01 * np.arange(Xtr.shape[0])
    gp = GaussianProcess(k, noise_variance=nz, fitter=None, normalize_y=False).fit(Xtr, y)
    _, sd = gp.predict(X[rem], return_std=True)
    np.testing.assert_allclose(val, sd**2, rtol=1e-8, atol=1e-14)
    # after adding a position by the rank-one update: the refactorised result
    st.add(int(rem[0]))
    A2 = A + [int(rem[0])]
    rem2, val2 = st.scores()
    KAA2 = K[np.ix_(A2, A2)] + nz / n_rep * np.eye(len(A2))
    ref2 = np.array([K[y, y] - K[y, A2] @ np.linalg.solve(KAA2, K[A2, y]) for y in rem2])
    np.testing.assert_allclose(val2, ref2, rtol=1e-9, atol=1e-14)


def test_feedforward_criterion_is_the_variance_of_psi_theta():
    """Σ_j ‖Ψ_j‖² s_j² σ_j² = tr(ΨᵀΨ Cov θ) for independent GPs (full matrix trace)."""
    X = _pool(6, 9, 2)
    ks = [_kernel(0.5), _kernel(0.8)]
    nz, n_rep = [0.02, 0.05], 3
    scales = np.array([0.3, 2.0])
    Psi = np.random.default_rng(1).standard_normal((50, 2))
    w = np.sum(Psi**2, axis=0) * scales**2
    A = [1, 5]
    st = GreedyState([observation_covariance(k, X, n, n_rep) for k, n in zip(ks, nz)], [n / n_rep for n in nz],
                     A, "feedforward", w)
    rem, val = st.scores()
    for y, v in zip(rem, val):
        var = []
        for k, n, s in zip(ks, nz, scales):
            K = k(X)
            KAA = K[np.ix_(A, A)] + n / n_rep * np.eye(2)
            var.append(s**2 * (K[y, y] - K[y, A] @ np.linalg.solve(KAA, K[A, y])))
        assert v == pytest.approx(np.trace(Psi.T @ Psi @ np.diag(var)), rel=1e-10)


# ---------------------------------------------------------------------------- the sequential design
class _History:
    """What a design needs of a LearningHistory: θ of a trial window."""

    def __init__(self, theta):
        self.theta = theta
        self.names = ("a", "b")

    def theta_of_trials(self, first, last):
        return self.theta[first - 1:last]


def _learner(fun, seed=0, n=6):
    rng = np.random.default_rng(seed)

    def learn_one(p):
        th = np.asarray(fun(p), float)
        return _History(th + 1e-3 * rng.standard_normal((n, th.size)))
    return learn_one


def _basis2():
    return Basis([velocity(0), acceleration(0)])


def _model(fitter="casadi-ipopt", dim=2):
    k = ConstantKernel(1.0, (1e-2, 1e2)) * SquaredExponential([0.4] * dim if dim > 1 else 0.4, (0.05, 5.0))
    return PositionDependentFeedforward(_basis2(), kernel=k, mean="constant", fitter=fitter, n_restarts=1,
                                        noise_variance=1e-2, noise_variance_bounds=(1e-6, 1.0))


def _grid(n=7):
    g = np.linspace(-1, 1, n)
    return np.array([[a, b] for b in g for a in g])


@pytest.mark.parametrize("criterion", ["mi", "variance"])
def test_mi_and_variance_choices_do_not_depend_on_measured_theta(criterion):
    """With the hyperparameters fixed, the chosen set depends on positions and hyperparameters only."""
    C = _grid(6)
    runs = []
    for fun in (lambda p: [1 + p[0], 2 * np.sin(3 * p[1])], lambda p: [-5 * p[0] ** 2, np.cos(p[0] + p[1])]):
        d = SequentialDesign(C, _model(fitter=None), start=C[[0, 35]], criterion=criterion, budget=9, batch=2,
                             trials=(2, 6))
        P, _ = d.sequence(_learner(fun))
        runs.append((P, [c.value for c in d.choices]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    # and propose() agrees with a model fitted (fitter=None) on different θ at the same positions
    meas = runs[0][0][:5]
    X = np.repeat(meas, 3, axis=0)
    m1 = _model(fitter=None).fit(X, np.column_stack([X[:, 0], X[:, 1] ** 2]))
    m2 = _model(fitter=None).fit(X, np.column_stack([np.exp(X[:, 1]), -X[:, 0]]) * 7.0)
    d = SequentialDesign(C, _model(fitter=None), start=meas[:1], criterion=criterion, budget=20, trials=(1, 3))
    a, b = d.propose(m1, meas, 4), d.propose(m2, meas, 4)
    assert [c.index for c in a] == [c.index for c in b]
    np.testing.assert_allclose([c.value for c in a], [c.value for c in b], rtol=1e-12)


@pytest.mark.parametrize("criterion", ["mi", "variance"])
def test_ties_of_a_symmetric_candidate_set_go_to_the_lowest_candidate_index(criterion):
    """A square grid with the start at its centre: the four corners (or edge midpoints) tie exactly
    in exact arithmetic; round-off of order 1e-15 (BLAS build, thread count) must not pick the
    design. The choice equals a brute-force argmax that treats values within 1e-9 as equal."""
    from gpff_opt.design.criteria import GreedyState, observation_covariance

    C = _grid(7)
    centre = [24]
    d = SequentialDesign(C, _model(fitter=None), start=C[centre], criterion=criterion, budget=9, trials=(1, 3))
    picks = d.propose(None, C[centre], 4)
    # reference: the same state, ties resolved by hand (lowest index among values within 1e-9)
    k = d.model._kernel_for(0, d.pool)
    nz = float(d.model.noise_variance)
    st = GreedyState([observation_covariance(k, d.pool, nz, 3)] * 2, [nz / 3] * 2, centre, criterion)
    ref = []
    for r in range(4):
        rem, val = st.scores()
        tied = rem[val >= val.max() - 1e-9 * max(1.0, abs(val.max()))]
        if r == 0:
            assert tied.size >= 4  # symmetric: the first choice is a real (eight-fold) tie
        ref.append(int(tied.min()))
        st.add(ref[-1])
    assert [c.index for c in picks] == ref


@pytest.mark.parametrize("criterion", ["mi", "variance", "feedforward"])
@pytest.mark.parametrize("seed", [0, 1])
def test_design_proposes_candidates_only_and_never_twice(criterion, seed):
    rng = np.random.default_rng(seed)
    C = rng.uniform(-1, 1, size=(15, 2))
    start = np.vstack([C[3], [0.05, -0.02]])  # one start position is a candidate, one is not
    psi = BasisMatrix(rng.standard_normal((40, 2)), np.zeros(2, int), 1, ("a", "b"), ("", ""), 1e-3)
    d = SequentialDesign(C, _model(), start=start, criterion=criterion, budget=17, batch=3, trials=(2, 6),
                         basis_matrix=psi)
    P, hist = d.sequence(_learner(lambda p: [np.sin(2 * p[0]), p[1] ** 2], seed))
    assert len(P) == len(hist) == 16  # every candidate used once, then stop
    assert d.stop_reason.startswith("every candidate measured")
    chosen = P[2:]
    for p in chosen:
        assert np.any(np.all(C == p, axis=1))
    assert len(np.unique(P, axis=0)) == len(P)
    assert not np.any(np.all(chosen == C[3], axis=1))  # a start candidate is not proposed again
    # the record: ranks 1..batch per round, values non-increasing within a greedy batch for variances
    for c in d.choices[2:]:
        assert c.index is not None and c.reason
        assert 1 <= c.rank <= 3


def test_design_through_learn_at_positions_and_stopping_rule():
    """learn_at_positions accepts a design; a tolerance stops it and the record says why."""
    from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
    from gpff_opt.plant.controllers import pid_lowpass
    from gpff_opt.plant.lti import mass
    from gpff_opt.reference.trajectory import back_and_forth
    from gpff_opt.tuning import ILCBFProblem

    Ts = 1e-3
    ref = back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=Ts, dwell=0.05)
    C_ = pid_lowpass(10.0, 1.0, Ts)
    basis = Basis([acceleration(0)])
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass(1.0, Ts), C_), basis, ref)
    rng = np.random.default_rng(0)

    def trial_at(pos):
        m = 1.0 - 2.0 * (0.5 - pos[0]) ** 2
        return LinearTrial(ClosedLoop(mass(float(m), Ts), C_), ref.r, position=pos, noise_std=1e-5, seed=rng)

    psi = basis.evaluate(ref)
    model = PositionDependentFeedforward(basis, kernel=ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(
        0.3, (0.05, 3.0)), mean="constant", n_restarts=2)
    cand = np.linspace(0, 1, 21)
    d = SequentialDesign(cand, model, start=[0.0, 0.5, 1.0], criterion="feedforward", budget=12, tol=1e9,
                         basis_matrix=psi, trials=(4, 6), min_fit_positions=3)
    training = learn_at_positions(trial_at, problem, d, n_trials=6)
    # an enormous tolerance: met at the first fitted round, nothing chosen
    assert training.n_positions == 3 and d.stop_reason.startswith("predicted 2σ")
    d2 = SequentialDesign(cand, model, start=[0.0, 0.5, 1.0], criterion="feedforward", budget=6,
                          basis_matrix=psi, trials=(4, 6), min_fit_positions=3)
    training = learn_at_positions(trial_at, problem, d2, n_trials=6)
    assert training.n_positions == 6 and d2.stop_reason == "budget reached: 6 positions"
    # the recorded 2σ is that of the GPs fitted in that round: 2·sqrt(Σ_j ‖Ψ_j‖² Var θ_j) at the worst candidate
    last = d2.steps[-1]
    _, sd = d2.model_.predict(cand, return_std=True)
    f_sd = np.sqrt(np.sum(psi.values**2) * sd[:, 0] ** 2)
    assert last.feedforward_2sigma == pytest.approx(2 * f_sd.max(), rel=1e-12)
    assert last.worst_position == [cand[int(np.argmax(f_sd))]]
    # the mass learned at the chosen positions is the machine's (ILCBF converged; independent closed form)
    th = training.theta((4, 6)).mean(axis=1)[:, 0]
    np.testing.assert_allclose(th, 1.0 - 2.0 * (0.5 - training.positions[:, 0]) ** 2, rtol=2e-3)
    assert [c.order for c in d2.choices] == list(range(1, 7))


@pytest.mark.parametrize("criterion", ["mi", "variance"])
def test_a_hyperparameter_on_its_bound_is_replaced_by_the_prior_in_the_criterion(criterion):
    """A refit on a few positions with jagged θ puts the length scale on its lower bound; the
    criterion then uses the template's initial length scale with the fitted signal and noise
    variances (brute-force numpy MI / variance with that kernel written out), and with
    at_bound="fitted" the fitted one."""
    C = _grid(7)
    meas = C[[24, 0, 6, 42, 48, 10]]
    X = np.repeat(meas, 3, axis=0)
    jag = np.array([0.0, 2.0, -1.5, 1.8, -2.2, 0.9])  # no smooth surface through these
    Y = np.column_stack([np.repeat(jag, 3), np.repeat(jag[::-1], 3)])
    Y = Y + 1e-3 * np.random.default_rng(0).standard_normal(Y.shape)

    def template():
        k = ConstantKernel(1.0, (1e-2, 1e2)) * SquaredExponential(2.5, (1.5, 10.0))
        # noise floor 1e-3: keeps the brute-force log-determinants of the 49-point pool well conditioned
        return PositionDependentFeedforward(_basis2(), kernel=k, mean="constant", n_restarts=2,
                                            noise_variance=1e-2, noise_variance_bounds=(1e-3, 1.0))

    model = template().fit(X, Y)
    gp = model.gps[0]
    assert "length_scale" in gp.fit_result_.at_bound  # the set-up: ℓ on its lower bound 1.5
    amp = gp.kernel_.hyperparameters()["constant_value"]
    nz = gp.noise_variance_
    A = [24, 0, 6, 42, 48, 10]

    def brute(ls):
        d2 = ((C[:, None, :] - C[None]) ** 2).sum(-1)
        S = amp * np.exp(-0.5 * d2 / ls**2) + nz / 3 * np.eye(len(C))
        rem = [i for i in range(len(C)) if i not in A]
        if criterion == "mi":
            return rem, np.array([_mi_brute(S, A + [y]) - _mi_brute(S, A) for y in rem])
        SAA = S[np.ix_(A, A)]
        return rem, np.array([S[y, y] - nz / 3 - S[y, A] @ np.linalg.solve(SAA, S[A, y]) for y in rem])

    for mode, ls in (("prior", 2.5), ("fitted", 1.5)):
        d = SequentialDesign(C, template(), start=C[[24]], criterion=criterion, budget=20, trials=(1, 3),
                             parameters=[0], at_bound=mode)
        rem, ref = brute(ls)
        st = d.state(model, A)
        r2, val = st.scores()
        assert r2.tolist() == rem
        # rtol 1e-6: the brute-force log-determinants of the 43 unselected positions with ℓ ≥ 1.5 on
        # a span of 2 (condition number ~1e6) carry ~1e-8 round-off; ℓ = 2.5 vs 1.5 differ by ~10 %
        np.testing.assert_allclose(val, ref, rtol=1e-6, atol=1e-12)
        other = brute(4.0 - ls)[1]  # the other mode's length scale: clearly not what was used
        assert np.max(np.abs(val - other) / np.abs(other)) > 1e-2
        ch = d.propose(model, meas, 1)
        assert ch[0].index == rem[int(np.argmax(ref))]
        assert ("prior value for velocity[0]: length_scale" in ch[0].reason) == (mode == "prior")


# ---------------------------------------------------------------------------- bad input
def test_bad_input_named_errors():
    C = _grid(4)
    m = _model()
    with pytest.raises(ShapeError, match="candidates"):
        SequentialDesign(np.zeros((0, 2)), m, budget=3)
    with pytest.raises(ShapeError, match="candidates"):
        SequentialDesign([], m, budget=3)
    with pytest.raises(InputError, match="budget"):
        SequentialDesign(C, m, start=C[:4], budget=3)
    with pytest.raises(ShapeError, match="dimension"):
        SequentialDesign(C, m, start=[[0.0, 0.0, 0.0]], budget=3)
    with pytest.raises(ShapeError, match="dimension"):
        SequentialDesign(np.linspace(0, 1, 5), m, start=[[0.0, 0.0]], budget=3)
    with pytest.raises(InputError, match="criterion"):
        SequentialDesign(C, m, criterion="entropy", budget=3)
    with pytest.raises(InputError, match="basis_matrix"):
        SequentialDesign(C, m, criterion="feedforward", budget=3)
    with pytest.raises(InputError, match="basis_matrix"):
        SequentialDesign(C, m, tol=0.1)
    with pytest.raises(InputError, match="budget and tol"):
        SequentialDesign(C, m)
    with pytest.raises(InputError, match="distinct"):
        SequentialDesign(np.vstack([C, C[:1]]), m, budget=3)
    with pytest.raises(InputError, match="parameters"):
        SequentialDesign(C, m, budget=3, parameters=["mass"])
    with pytest.raises(ShapeError, match="measured"):
        SequentialDesign(C, m, budget=3).propose(None, [[0.0, 0.0, 1.0]])
    with pytest.raises(InputError, match="n"):
        random_subset(C, 2, start=C[:3])
    with pytest.raises(InputError, match="at_bound"):
        SequentialDesign(C, m, budget=3, at_bound="ignore")


# ---------------------------------------------------------------------------- convex hull
def test_inside_hull_matches_half_spaces_and_labels_half_a_millimetre_outside():
    from scipy.spatial import ConvexHull

    mm = 1e-3
    r1 = np.arange(-24.0, 24.0 + 1e-9, 6.0)
    T = np.array([[a, b] for b in (-20.0, 0.0, 20.0) for a in r1]) * mm
    assert not inside_hull(T, [[-24.5 * mm, 10 * mm]])[0]
    assert inside_hull(T, [[-23.5 * mm, 10 * mm], [24 * mm, 20 * mm]]).all()
    rng = np.random.default_rng(0)
    for trial in range(3):
        Tr = rng.uniform(-1, 1, size=(8, 2))
        Q = rng.uniform(-1.3, 1.3, size=(400, 2))
        h = ConvexHull(Tr)
        dist = Q @ h.equations[:, :2].T + h.equations[:, 2]  # ≤ 0 inside every half-space
        ref = np.all(dist <= 0, axis=1)
        far = np.min(np.abs(dist), axis=1) > 1e-9
        np.testing.assert_array_equal(inside_hull(Tr, Q)[far], ref[far])
    # 1-D, and a degenerate 2-D set (one row): inside only on the segment
    assert inside_hull([0.0, 1.0], [0.5, 1.0, 1.0005]).tolist() == [True, True, False]
    line = np.column_stack([np.linspace(0, 1, 5), np.zeros(5)])
    assert inside_hull(line, [[0.5, 0.0], [0.5, 1e-3], [1.2, 0.0]]).tolist() == [True, False, False]
