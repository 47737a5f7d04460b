"""Unit tests of the diagnosis building blocks, each against an independent reference.

References: plain per-sample Python loops of the recursions, scipy.signal.lfilter on expanded
polynomials, the exact factored ClosedLoop of gpff_opt.plant, TrialSimulator, dense matrices.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from gpff_opt.diagnosis import effects as ef
from gpff_opt.diagnosis import plant_effects as de
from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.diagnosis.data import PHASES, TrialData
from gpff_opt.diagnosis.model import MachineModel
from gpff_opt.diagnosis.residual import (AxisSignals, estimate_noise, gap_test, inverse_sensitivity, residuals,
                                         run_model, sos_of, sos_dc_gain)
from gpff_opt.diagnosis.selection import Component, ModelState, hac_gram
from gpff_opt.errors import InputError, NonFiniteError, ShapeError
from gpff_opt.plant import effects as pe
from gpff_opt.plant.closed_loop import ClosedLoop
from gpff_opt.plant.lti import DiscreteTF, mass_damper
from gpff_opt.plant.simulator import AxisPlant, TrialSimulator
from gpff_opt.plant.trial import TrialRecord

TS = sy.TS


@pytest.fixture(scope="module")
def nominal():
    return sy.test_machine(1)


@pytest.fixture(scope="module")
def small_data(nominal):
    """3 positions × 2 speeds × 1 repeat, noise-free nominal machine (1200 samples)."""
    P = np.array([[0.03], [0.1], [0.16]])
    conds = sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1200)
    recs = sy.measure(nominal, conds, noise_std=0.0, repeats=1, seed=0)
    return TrialData(recs, nominal)


# ------------------------------------------------------------------------------ filters
def test_sos_of_matches_lfilter_of_expanded_polynomials(nominal):
    cl = nominal.closed_loop()
    x = np.random.default_rng(0).standard_normal((600, 2))
    for H in (cl.process_sensitivity(0), cl.sensitivity(0), cl.controller(0), cl.plant(0)):
        ref = signal.lfilter(H.num, H.den, x, axis=0)        # expanded: accurate to ~1e-7 here
        got = signal.sosfilt(sos_of(H), x, axis=0)
        assert np.max(np.abs(got - ref)) <= 1e-6 * np.max(np.abs(ref))


def test_inverse_sensitivity_flattens_the_noise(nominal):
    S = nominal.closed_loop().sensitivity(0)
    rho = 0.999
    W = inverse_sensitivity(S, rho)
    f = np.geomspace(1.0, 2000.0, 50)
    z1 = np.exp(-2j * np.pi * f * TS)
    k = sum(1 for fac in S.factors()[1] if np.size(fac) == 2 and fac[0] == 1 and fac[1] == -1)
    expected = ((1 - z1) / (1 - rho * z1)) ** k                    # W·S = Π (1 − q⁻¹)/(1 − ρ q⁻¹)
    np.testing.assert_allclose(W.freqresp(f) * S.freqresp(f), expected, rtol=1e-8)
    assert W.is_stable()


def test_flexible_mode_filter_matches_the_effect_recursion():
    """flexible_mode_filter is the force FlexibleMode applies in each step on a "delta" plant (its
    held force term plus its damping term on δy(k); the plant's velocity is δy), run sample by
    sample through the effect's own terms/next_state (m2 = 1 kg, body at rest at k = 0)."""
    from gpff_opt.plant.effects import NUMPY_OPS, StepContext

    f_hz, zeta = 300.0, 0.05
    b, a = de.flexible_mode_filter(f_hz, zeta, TS)
    y = np.cumsum(np.random.default_rng(1).standard_normal(400)) * 1e-6
    eff = de.FlexibleMode(1.0, f_hz, zeta)
    x0 = [0.0]

    def ctx(yk, vk, state):
        return StepContext(axis=0, x=[yk], v=[vk], a=[0.0], u=[0.0], x0=x0, state=state, Ts=TS, ops=NUMPY_OPS)

    state, y_prev, v_prev = list(eff.rest_state(0, x0, [0.0], [0.0])), 0.0, 0.0
    F = np.zeros_like(y)
    for k in range(y.size):
        t = eff.terms(ctx(y_prev, v_prev, state))             # terms of step k: the state after k − 1
        v = (y[k] - y_prev) / TS
        F[k] = t.force + t.damping * v
        state = list(eff.next_state(ctx(y_prev, v_prev, state), ctx(y[k], v, state)))
        y_prev, v_prev = y[k], v
    np.testing.assert_allclose(signal.lfilter(b, a, y), F, rtol=1e-9, atol=1e-9 * np.max(np.abs(F)))


def test_fast_loop_matches_exact_closed_loop():
    model = sy.test_machine(2)
    rng = np.random.default_rng(2)
    r = np.cumsum(rng.standard_normal((800, 3, 2)), axis=0) * 1e-5
    f = rng.standard_normal((800, 3, 2))
    pos = np.zeros((3, 2))
    e1, u1 = model.simulate(r, f, pos)
    cl = ClosedLoop([mass_damper(ax.mass, ax.damping, TS) for ax in model.axes], list(model.controllers))
    for b in range(3):
        e_ref = cl.error(r[:, b, :], f[:, b, :])
        u_ref = cl.control_input(r[:, b, :], f[:, b, :])
        assert np.max(np.abs(e1[:, b] - e_ref)) <= 1e-9 * np.max(np.abs(e_ref))
        assert np.max(np.abs(u1[:, b] - u_ref)) <= 1e-9 * np.max(np.abs(u_ref))


def test_input_delay_equals_delayed_linear_plant(nominal):
    """InputDelay(2 samples) ≡ the linear loop with the plant G·q⁻²."""
    ax = nominal.axes[0]
    C = nominal.controllers[0]
    r = sy._move(0.012, 0.2, 15.0, TS, 1200)
    f = np.zeros(1200)
    sim = TrialSimulator([AxisPlant(ax.mass, ax.damping, effects=[de.InputDelay(2.0, ax.gain)])], C, r, TS)
    e_sim = sim(f).e[:, 0]
    G = mass_damper(ax.mass, ax.damping, TS) * DiscreteTF([0.0, 0.0, 1.0], [1.0], TS)
    e_ref = ClosedLoop(G, C).error(r, f)[:, 0]
    assert np.max(np.abs(e_sim - e_ref)) <= 1e-9 * np.max(np.abs(e_ref))


def test_from_rest_forces_vanish_at_the_start_position():
    cog = de.CoggingFromRest(0.3, -0.2, 0.02)
    slab = de.CableSlab(120.0, 500.0, 0.1)
    x0 = np.array([0.037, 0.12])
    for eff in (cog, slab):
        t = eff.evaluate(x0, x0=x0)
        np.testing.assert_allclose(t.force, 0.0, atol=1e-15)
    x = x0 + 0.004
    t = cog.evaluate(x, x0=x0)
    th, th0 = 2 * np.pi * x / 0.02, 2 * np.pi * x0 / 0.02
    np.testing.assert_allclose(t.force, 0.3 * (np.sin(th) - np.sin(th0)) - 0.2 * (np.cos(th) - np.cos(th0)))
    t = slab.evaluate(x, x0=x0)
    # ∫ k(ξ) dξ from x0 to x with k = 120 + 500 (ξ − 0.1)
    exact = 120 * (x - x0) + 250 * ((x - 0.1) ** 2 - (x0 - 0.1) ** 2)
    np.testing.assert_allclose(t.force, exact, rtol=1e-12)


# ------------------------------------------------------------------------------ compiled model
def _all_components(data):
    ctx = ef.library_context(data)
    return [
        Component(ef.Recalibration(0), np.array([0.05, 1.0]), "recalibration"),
        Component(ef.Recalibration(1), np.array([-0.02, -0.5]), "recalibration"),
        # ripple (b_s, b_c, held force f_h in N, log pitch): the held part simulated as well
        Component(ef.ForceConstantRippleCandidate(0, ctx), np.array([0.02, -0.01, 0.7, math.log(0.03)])),
        Component(ef.CoggingCandidate(0, ctx), np.array([0.2, 0.1, math.log(0.015)])),
        Component(ef.StribeckCandidate(0, ctx), np.array([0.3, 0.2, math.log(0.004), math.log(0.03)])),
        Component(ef.TimeDelayCandidate(0, ctx), np.array([math.log(1.7)])),
        Component(ef.CableSlabCandidate(1, ctx), np.array([100.0, 300.0])),
        Component(ef.PositionDependentMassCandidate(1, ctx, of_axis=0), np.array([0.1, 0.05])),
        Component(ef.FlexibleModeCandidate(1, ctx), np.array([0.1, math.log(350.0), math.log(0.05)])),
        Component(ef.CrossAxisCouplingCandidate(0, 1), np.array([0.05])),
        Component(ef.AmplifierGainCandidate(1), np.array([0.03])),
        Component(ef.CoulombCandidate(1, ctx), np.array([0.3, math.log(0.005)])),
    ]


def test_compiled_simulator_matches_trial_simulator():
    model = sy.test_machine(2)
    P = np.array([[0.03, 0.15], [0.12, 0.05]])
    conds = sy.design(model, P, speeds=(0.3,), a_max=15.0, distance=0.012, n_samples=1000)
    data = TrialData(sy.measure(model, conds, noise_std=0.0, repeats=1), model)
    comps = _all_components(data)
    # every candidate in one structure: the delay next to static forces (cogging, cable:
    # absolute forces, so the machine rests with u0 ≠ 0 and the delay buffer holds u0)
    assert {"time_delay", "cogging", "cable_slab"} <= {c.cand.name for c in comps}
    st = ModelState(model, comps)
    fast = st.simulate(data)
    ref = run_model(st.build(), data)          # TrialSimulator with the plant effect classes
    for a, b in zip(fast.e, ref.e):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))
    for a, b in zip(fast.u, ref.u):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))


@pytest.mark.parametrize("make", [
    lambda ctx: (ef.ForceConstantRippleCandidate(0, ctx), np.array([0.004, 0.002, 0.0, math.log(0.025)])),
    lambda ctx: (ef.ForceConstantRippleCandidate(0, ctx), np.array([0.004, 0.002, 0.8, math.log(0.025)])),
    lambda ctx: (ef.CoggingCandidate(0, ctx), np.array([0.02, -0.01, math.log(0.018)])),
    lambda ctx: (ef.CoulombCandidate(0, ctx), np.array([0.03, math.log(0.005)])),
    lambda ctx: (ef.TimeDelayCandidate(0, ctx), np.array([math.log(0.3)])),
    lambda ctx: (ef.CableSlabCandidate(0, ctx), np.array([10.0, 40.0])),
    lambda ctx: (ef.PositionDependentMassCandidate(0, ctx), np.array([0.01, 0.005])),
    lambda ctx: (ef.FlexibleModeCandidate(0, ctx), np.array([0.01, math.log(300.0), math.log(0.05)])),
    lambda ctx: (ef.AmplifierGainCandidate(0), np.array([0.005])),
])
def test_regressors_predict_the_simulated_residual_to_first_order(small_data, nominal, make):
    """ε = e(model + small effect) − e(model) ≈ S·G0·w(p) from the candidate's regressors."""
    ctx = ef.library_context(small_data)
    cand, p = make(ctx)
    base = ModelState(nominal, [Component(ef.Recalibration(0), np.zeros(2), "recalibration")])
    run0 = base.simulate(small_data)
    st = ModelState(nominal, base.comps + [Component(cand, p)])
    run1 = st.simulate(small_data)
    cl = nominal.closed_loop()
    for bi, b in enumerate(small_data.batches):
        sig = [AxisSignals(b.r[:, :, 0] - run0.e[bi][:, :, 0], run0.u[bi][:, :, 0], b.positions[:, 0], TS, 1.0, 2.0)]
        w = cand.force(sig, p)
        # the machine rests at its equilibrium before k = 0: the filter starts in its steady state
        H = cl.process_sensitivity(0)
        pred = H.lsim(w - w[:1]) + sos_dc_gain(sos_of(H)) * w[:1]
        eps = run1.e[bi][:, :, 0] - run0.e[bi][:, :, 0]
        # second-order terms only (the effects are small)
        assert np.linalg.norm(eps - pred) <= 0.05 * np.linalg.norm(eps)


def test_delta_method_ci_of_the_ripple_amplitude():
    ctx = ef.LibraryContext(TS, 1, np.array([0.0]), np.array([0.2]), np.array([0.3]), np.array([0.02]))
    c = ef.ForceConstantRippleCandidate(0, ctx)
    p = np.array([0.03, -0.04, 0.0, math.log(0.025)])      # (b_s, b_c, held force, log pitch)
    cov = np.diag([1e-6, 4e-6, 1e-2, 1e-4])
    params, ci, _ = c.physical(p, cov)
    # gradient by central differences of the amplitude
    h = 1e-7
    g = np.array([(math.hypot(p[0] + h, p[1]) - math.hypot(p[0] - h, p[1])) / (2 * h),
                  (math.hypot(p[0], p[1] + h) - math.hypot(p[0], p[1] - h)) / (2 * h), 0.0, 0.0])
    assert params["amplitude"] == pytest.approx(0.05)
    assert ci["amplitude"] == pytest.approx(1.959963984540054 * math.sqrt(g @ cov @ g), rel=1e-6)
    assert ci["pitch"] == pytest.approx(1.959963984540054 * 0.025 * 1e-2, rel=1e-9)


# ------------------------------------------------------------------------------ statistics
@pytest.mark.parametrize("lengths", [(40, 40, 40), (40, 25, 3, 52, 25)])
def test_hac_gram_matches_dense_toeplitz(lengths):
    rng = np.random.default_rng(3)
    trials = np.repeat(np.arange(len(lengths)), lengths)       # unequal trials, one shorter than L
    n = trials.size
    X = rng.standard_normal((n, 3))
    acov = np.array([1.0, 0.3, -0.1, 0.05, 0.02])
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            lag = abs(i - j)
            if trials[i] == trials[j] and lag < acov.size:
                C[i, j] = acov[lag]
    np.testing.assert_allclose(hac_gram(X, trials, acov), X.T @ C @ X, rtol=1e-12, atol=1e-12)


def test_noise_floor_from_repeats_matches_the_sensitivity(nominal):
    sigma_n = 3e-8
    P = np.array([[0.03], [0.1], [0.16]])
    conds = sy.design(nominal, P, speeds=(0.2,), a_max=15.0, distance=0.012, n_samples=1200)
    data = TrialData(sy.measure(nominal, conds, noise_std=sigma_n, repeats=3, seed=4), nominal)
    nz = estimate_noise(data)[0]
    # the noise in e is −S·n: its std is σ_n·‖h_S‖₂ (impulse response of S, plain lfilter)
    S = nominal.closed_loop().sensitivity(0)
    imp = np.zeros(1200)
    imp[0] = 1.0
    h = signal.lfilter(S.num, S.den, imp)
    assert nz.source == "repeats" and nz.dof == 3 * 2 * 1200
    assert nz.sigma == pytest.approx(sigma_n * np.linalg.norm(h), rel=0.05)


def test_gap_test_is_calibrated_and_detects_a_gap(nominal):
    P = np.array([[0.03], [0.08], [0.13], [0.17]])
    conds = sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1200)
    ratios, pvals = [], []
    for seed in range(4):
        data = TrialData(sy.measure(nominal, conds, noise_std=2e-8, repeats=2, seed=seed), nominal)
        nz = estimate_noise(data)
        dc = data.condition_means()
        t = gap_test(dc, residuals(dc, run_model(nominal, dc)), nz[0])
        ratios.append(t.ratio)
        pvals.append(t.p_value)
    assert all(abs(r - 1.0) < 0.08 for r in ratios)
    assert min(pvals) > 1e-3
    # a gap of ~2 noise-σ RMS (a 2 % mass error) is detected
    truth = sy.build_truth(nominal, [], [0.02], [0.0]).model
    data = TrialData(sy.measure(truth, conds, noise_std=2e-8, repeats=2, seed=9), nominal)
    nz = estimate_noise(data)
    dc = data.condition_means()
    t = gap_test(dc, residuals(dc, run_model(nominal, dc)), nz[0])
    assert t.p_value < 1e-6 and t.ratio > 2


# ------------------------------------------------------------------------------ data and files
def _rec(N=200, Ts=TS, n=1, r0=0.0, pos=0.0):
    r = np.zeros((N, n))
    r[:, 0] = np.linspace(0, 1e-3, N) + r0
    return TrialRecord(position=np.full(n, pos), Ts=Ts, r=r, f=np.zeros((N, n)), e=np.zeros((N, n)))


def test_trial_data_validation_names_the_problem(nominal):
    with pytest.raises(InputError, match="Ts"):
        TrialData([_rec(), _rec(Ts=1e-4)], nominal)
    with pytest.raises(ShapeError, match="axis"):
        TrialData([_rec(n=2), _rec(n=2)], nominal)
    with pytest.raises(InputError, match="displacement"):
        TrialData([_rec(), _rec(r0=0.01)], nominal)
    with pytest.raises(InputError, match="samples"):
        TrialData([_rec(N=10), _rec()], nominal)
    with pytest.raises(InputError, match="two trials"):
        TrialData([_rec()], nominal)
    bad = np.zeros((200, 1))
    bad[5, 0] = np.nan
    with pytest.raises(NonFiniteError):
        TrialRecord(position=[0.0], Ts=TS, r=np.zeros((200, 1)), f=np.zeros((200, 1)), e=bad)


def test_conditions_folds_and_condition_means(nominal):
    P = np.array([[0.03], [0.1], [0.16]])
    conds = sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1200)
    recs = sy.measure(nominal, conds, noise_std=1e-8, repeats=2, seed=5)
    data = TrialData(recs, nominal, n_folds=3)
    assert data.n_conditions == 6 and len(data.repeated_conditions) == 6 and data.n_speeds == 2
    assert sorted(set(data.fold.tolist())) == [0, 1, 2]
    for g in range(3):      # a fold holds whole positions
        assert len(set(data.fold[data.position_group == g].tolist())) == 1
    dc = data.condition_means()
    assert dc.n_trials == 6 and np.all(dc.weight == 2)
    np.testing.assert_allclose(dc.records[0].e, 0.5 * (recs[0].e + recs[1].e))


def test_phase_labels_of_a_back_and_forth_move(nominal):
    conds = sy.design(nominal, np.array([[0.05]]), speeds=(0.2,), a_max=15.0, distance=0.012, n_samples=1200)
    data = TrialData(sy.measure(nominal, conds, noise_std=0.0, repeats=2), nominal)
    ph = data.batches[0].phases[:, 0, 0]
    r = conds[0].r[:, 0]
    v = np.diff(r, prepend=0.0) / TS
    names = [PHASES[k] for k in ph]
    assert names[0] == "dwell" and names[-1] == "dwell"
    k_vmax = int(np.argmax(v))
    assert names[k_vmax] == "constant_velocity"
    a = np.diff(v, prepend=0.0) / TS
    stop = k_vmax + int(np.flatnonzero(v[k_vmax:] <= 0)[0])     # end of the first move
    assert names[int(np.argmax(a[:k_vmax]))] == "acceleration"
    assert names[int(np.argmin(a[:stop]))] == "deceleration"
    assert names[stop + 5] == "settling"
    end = int(np.flatnonzero(np.abs(v) > 1e-3 * v.max())[-1])
    assert names[end + 5] == "settling"


def test_model_file_round_trip_keeps_every_effect(tmp_path):
    base = sy.test_machine(2)
    effects0 = [pe.ForceConstantRipple(0.03, 0.024, 0.3), de.CoggingFromRest(0.2, 0.1, 0.015),
                de.StribeckFriction(0.3, 0.2, 0.03, 0.004), de.InputDelay(1.5, 1.0), de.QuadraticDrag(5.0),
                pe.CrossAxisCoupling(1, 0.05), de.ActuatorHysteresis(0.4, 3.0)]
    effects1 = [de.CableSlab(100.0, 300.0, 0.1), pe.PositionDependentMass(pe.Polynomial([0, 0.5, 2.0], center=0.1)),
                de.FlexibleMode(0.1, 350.0, 0.05), de.SignedCoulomb(0.3, 0.005), pe.Cogging(1.0, 0.01),
                pe.DampingChange(2.0, pe.Sinusoid(1.0, 0.05)), pe.CoulombFriction(0.5, 0.002)]
    m = MachineModel((AxisPlant(2.0, 10.0, 1.02, effects0), AxisPlant(1.2, 6.0, 1.0, effects1)), base.controllers,
                     base.Ts, name="all")
    path = m.save(tmp_path / "m.json")
    m2 = MachineModel.load(path)
    P = np.array([[0.05, 0.1]])
    conds = sy.design(base, P, speeds=(0.4,), a_max=15.0, distance=0.012, n_samples=1000)
    data = TrialData(sy.measure(base, conds, noise_std=0.0, repeats=2), base)
    e1 = run_model(m, data).e[0]
    e2 = run_model(m2, data).e[0]
    np.testing.assert_array_equal(e1, e2)
    with pytest.raises(InputError, match="format"):
        MachineModel.from_dict({"format": "nope"})


def test_theta_analysis_finds_the_departing_parameter_and_its_period(nominal):
    """θ learned at many positions with a magnet-pitch ripple in the mass parameter (Section IV-C)."""
    from gpff_opt.diagnosis.theta import theta_analysis

    pitch = 0.04
    rho = np.linspace(0.0, 0.2, 33)      # ≈ 6 positions per pitch
    recs = []
    rng = np.random.default_rng(6)
    for p in rho:
        th = np.array([10.0, 2.0 / (1.0 + 0.05 * np.sin(2 * np.pi * p / pitch))]) + rng.normal(0, [1e-3, 1e-4])
        recs.append(_rec(N=200, pos=p).with_(theta=th))
    data = TrialData(recs, nominal)
    out = theta_analysis(data, nominal, nominal)
    vel, acc = out["parameters"]
    assert (vel["name"], acc["name"]) == ("velocity[0]", "acceleration[0]")
    assert acc["model"] == pytest.approx(2.0) and vel["model"] == pytest.approx(10.0)
    assert acc["departs"] and not vel["departs"]
    assert abs(acc["dominant_period"] - pitch) / pitch < 0.1


def test_welch_psd_uses_every_series_on_one_grid():
    from scipy import signal

    from gpff_opt.diagnosis.residual import welch_psd

    rng = np.random.default_rng(5)
    Ts = 1e-3
    a, b = 2.0 * rng.standard_normal(200), 2.0 * rng.standard_normal(1000)   # a shorter than 256
    f, p = welch_psd([a, b], Ts)
    fa, pa = signal.welch(a, fs=1 / Ts, nperseg=200, detrend=False)
    fb, pb = signal.welch(b, fs=1 / Ts, nperseg=200, detrend=False)
    np.testing.assert_allclose(f, fa)
    np.testing.assert_allclose(p, (200 * pa + 1000 * pb) / 1200, rtol=1e-12)
    # white noise of variance 4: one-sided PSD 2·4·Ts
    assert np.median(p[1:-1]) == pytest.approx(8 * Ts, rel=0.2)


def test_initial_dwell_ends_where_the_reference_or_the_feedforward_starts():
    from gpff_opt.diagnosis.residual import _initial_dwell
    from gpff_opt.plant.trial import TrialRecord

    nominal = sy.test_machine(1)
    cond = sy.design(nominal, np.array([[0.05]]), speeds=(0.2,), a_max=15.0, distance=0.012, n_samples=1400,
                     lead_in=0.04)[0]
    k_move = int(np.flatnonzero(np.abs(np.diff(cond.r[:, 0])) > 0)[0])
    f_lead = np.roll(cond.f, -50, axis=0)             # a feedforward that leads the reference by 50 samples
    f_lead[-50:] = 0.0
    recs = [TrialRecord(r=cond.r, f=f, e=np.zeros_like(cond.r), position=cond.position, Ts=nominal.Ts)
            for f in (cond.f, f_lead)]
    data = TrialData(recs, nominal)
    blocks = [np.arange(b.N, dtype=float)[:, None, None] * np.ones((1, b.n_b, 1)) for b in data.batches]
    seg = _initial_dwell(data, blocks, 0, 16)
    lengths = sorted(s.shape[0] for s in seg)
    k_f = int(np.flatnonzero(np.abs(f_lead[:, 0]) > 0)[0])
    assert lengths[1] <= k_move + 1 and lengths[1] >= 0.9 * 0.04 / nominal.Ts
    assert lengths[0] == k_f <= lengths[1] - 40


@pytest.mark.parametrize("mask", [[], [0], [1], [1, 1, 0, 1], [0, 1, 1, 1, 0, 0, 1, 0, 1, 1]])
def test_true_runs_matches_a_plain_scan(mask):
    from gpff_opt.diagnosis.residual import true_runs

    m = np.array(mask, bool)
    want, k = [], 0
    while k < m.size:                      # the plain scan the helper replaces
        if m[k]:
            j = k
            while j + 1 < m.size and m[j + 1]:
                j += 1
            want.append((k, j))
            k = j + 1
        else:
            k += 1
    assert true_runs(m) == want
