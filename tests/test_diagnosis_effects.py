"""The candidate library and selection on machines simulated *independently* of the library.

The "measured" trials here come from a small numpy simulation written in this file (the loop of
the contract's sample-timing convention for the legacy δ mass–damper: m δ²y(k) + d δy(k) =
k·u(k) − F(x(k−1), v(k−1)), the controller's difference equation with its direct feed-through
solved exactly), not from :mod:`gpff_opt.plant` or the library's effect classes.  Every trial
starts at rest at the machine's own static equilibrium at ρ.  References and the nominal
feedforward come from :func:`gpff_opt.diagnosis.synthetic.design` (inputs only).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, signal

from gpff_opt.diagnosis import diagnose
from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.diagnosis.residual import AxisNoise
from gpff_opt.diagnosis.selection import Filters, _grouped_fit, _project_out
from gpff_opt.plant.trial import TrialRecord

TS = sy.TS
M_TRUE, D_TRUE, K = 2.0, 10.0, 1.0


def _poly_coeffs(tf_obj):
    """(num, den) in ascending powers of q⁻¹ of a DiscreteTF."""
    g, num, den = tf_obj.factors()
    b = g * np.ones(1)
    for f in num:
        b = np.convolve(b, f)
    a = np.ones(1)
    for f in den:
        a = np.convolve(a, f)
    return b, a


def simulate_stage(r, f, rho, force, ctrl, m=M_TRUE, d=D_TRUE, k=K, noise=None):
    """One trial of a one-axis stage (module docstring); ``force(x, v)`` is the force opposing
    the machine (N); the trial starts at its static equilibrium at ρ.  Returns e = r − y_meas."""
    b, a = ctrl
    b, a = b / a[0], a / a[0]
    N = r.size
    c_dc = np.sum(b) / np.sum(a) if abs(np.sum(a)) > 1e-12 else math.inf
    if math.isinf(c_dc):               # integral action: no static error, the integrator holds F(ρ)
        y0, u0 = 0.0, force(rho, 0.0) / k
    else:                              # k·C(1)·(−y0) = F(ρ + y0)
        y0 = optimize.brentq(lambda y: k * c_dc * (-y) - force(rho + y, 0.0), -1e-2, 1e-2, xtol=1e-15)
        u0 = c_dc * (-y0)
    n = noise if noise is not None else np.zeros(N)
    eh = [-y0] * len(b)                # e(k), e(k−1), … (newest first)
    uh = [u0] * len(a)                 # feedback u_fb history
    y_prev, v_prev = y0, 0.0
    e_out = np.empty(N)
    for t in range(N):
        F = force(rho + y_prev, v_prev)
        # y(k) = y(k−1) + Ts·v(k), (m/Ts + d)·v(k) = m v(k−1)/Ts + k·u(k) − F
        den = m / TS + d
        al, be = TS * k / den, y_prev + TS * (m * v_prev / TS - F) / den
        free = sum(b[i] * eh[i - 1] for i in range(1, len(b))) - sum(a[j] * uh[j - 1] for j in range(1, len(a)))
        # u = f + free + b0·(r − n − y), y = be + al·u
        u_fb_num = free + b[0] * (r[t] - n[t] - be)
        u = (f[t] + u_fb_num) / (1.0 + b[0] * al)
        u_fb = u - f[t]
        y = be + al * u
        v_prev = (y - y_prev) / TS
        y_prev = y
        e_meas = r[t] - n[t] - y
        eh = [e_meas] + eh[:-1]
        uh = [u_fb] + uh[:-1]
        e_out[t] = e_meas
    return e_out


def measure(conditions, force, ctrl, sigma, seed, repeats=2, **kw):
    rng = np.random.default_rng(seed)
    recs = []
    for c in conditions:
        for rep in range(repeats):
            e = simulate_stage(c.r[:, 0], c.f[:, 0], float(c.position[0]), force, ctrl,
                               noise=sigma * rng.standard_normal(c.r.shape[0]), **kw)
            recs.append(TrialRecord(c.position, TS, c.r, c.f, e[:, None], repeat=rep))
    return recs


@pytest.fixture(scope="module")
def pid_model():
    return sy.test_machine(1)


def test_independent_simulation_agrees_with_the_nominal_model(pid_model):
    """Sanity of the test's own simulator: without a force it is the model's linear loop."""
    conds = sy.design(pid_model, np.array([[0.05]]), speeds=(0.2,))
    c = conds[0]
    f = 0.7 * c.f            # the nominal feedforward would leave (almost) no error to compare
    e = simulate_stage(c.r[:, 0], f[:, 0], 0.05, lambda x, v: 0.0, _poly_coeffs(pid_model.controllers[0]))
    e_model, _ = pid_model.simulate(c.r[:, None, :], f[:, None, :], c.position[None, :], exact=True)
    e_model = e_model[:, 0, 0]
    assert np.max(np.abs(e - e_model)) <= 1e-9 * np.max(np.abs(e_model))


def test_grouped_fit_equals_the_dense_per_position_regression():
    """The periodic scan's per-position fit without the dense matrix = numpy lstsq on it."""
    rng = np.random.default_rng(3)
    lengths = [50, 50, 70, 40, 40, 60]
    groups = np.array([0, 1, 0, 2, 1, 2])
    n = sum(lengths)
    ft = np.repeat(np.arange(6), lengths)
    Z = rng.standard_normal((n, 2))
    Q, _ = np.linalg.qr(rng.standard_normal((n, 3)))
    eps = rng.standard_normal(n)
    eps_p = _project_out(Q, eps)
    starts = np.flatnonzero(np.r_[True, ft[1:] != ft[:-1]])
    onehot = np.zeros((3, 6))
    onehot[groups[ft[starts]], np.arange(6)] = 1.0
    b, nrm = _grouped_fit(Z, Q, eps_p, starts, onehot)
    Zg = np.zeros((n, 6))
    for g in range(3):
        m = groups[ft] == g
        Zg[m, 2 * g:2 * g + 2] = Z[m]
    Zp = _project_out(Q, Zg)
    ref = np.linalg.lstsq(Zp, eps_p, rcond=None)[0]
    np.testing.assert_allclose(b, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(nrm, np.sum(Zp * Zp, axis=0), rtol=1e-10)


def test_force_filter_starts_in_its_steady_state(pid_model):
    """Filters.apply of a column that held w(0) before k = 0 = lfilter after a long pre-roll."""
    from gpff_opt.diagnosis.selection import ModelState

    pd = sy.test_machine(1)
    noise = [AxisNoise(0, "repeats", 1.0, 1, np.array([[1.0, 0, 0, 1.0, 0, 0]]), np.array([1.0]), 1.0,
                       np.ones(1), 1.0, np.zeros(0), np.zeros(0))]
    filt = ModelState(pd).filters(noise)
    rng = np.random.default_rng(0)
    w = 0.3 + 0.01 * np.cumsum(rng.standard_normal((400, 2, 1)), axis=0)
    got = filt.apply(w, 0).reshape(2, 400).T
    b, a = _poly_coeffs(pd.closed_loop().process_sensitivity(0))
    for j in range(2):
        pre = np.concatenate([np.full(40000, w[0, j, 0]), w[:, j, 0]])
        ref = signal.lfilter(b, a, pre)[-400:]
        np.testing.assert_allclose(got[:, j], ref, rtol=1e-6, atol=1e-9 * np.max(np.abs(ref)))


def test_pitch_of_1_2_times_the_span_is_found_within_one_percent(pid_model):
    """Cogging with a pitch 1.2 × the span of the start positions (less than one period seen)."""
    P = np.array([[0.02], [0.055], [0.09], [0.13], [0.17]])
    span = float(np.ptp(P))
    pitch, amp, phase = 1.2 * span, 0.4, 0.7
    conds = sy.design(pid_model, P)
    force = lambda x, v: amp * math.sin(2 * math.pi * x / pitch + phase)        # noqa: E731
    recs = measure(conds, force, _poly_coeffs(pid_model.controllers[0]), 2e-8, seed=1, m=2.0, d=10.0)
    d = diagnose(pid_model, recs)
    names = [e["name"] for e in d.effects]
    assert names == ["cogging"], (d.verdict_text, d.rejected)
    got = d.effects[0]["parameters"]
    assert abs(got["pitch"] - pitch) <= 0.01 * pitch
    assert abs(got["amplitude"] - amp) <= 0.05 * amp


def test_sharp_coulomb_friction_is_named_coulomb_not_stribeck(pid_model):
    """Coulomb friction F_c·tanh(v/2e-4) (sharp at the data's resolution): named Coulomb."""
    P = sy.jittered_positions(5, 1, np.random.default_rng(4))
    conds = sy.design(pid_model, P)
    fc = 0.6
    force = lambda x, v: fc * math.tanh(v / 2e-4)        # noqa: E731
    recs = measure(conds, force, _poly_coeffs(pid_model.controllers[0]), 2e-8, seed=2, m=2.0, d=10.0)
    d = diagnose(pid_model, recs)
    names = [e["name"] for e in d.effects]
    assert names == ["coulomb_friction"], (d.verdict_text, d.rejected)
    assert abs(d.effects[0]["parameters"]["level"] - fc) <= 0.05 * fc


def _pd_model(Ts=TS, m=2.0, d=10.0):
    """Nominal one-axis stage with a PD loop (no integral action): f_n = 60 Hz, ζ = 0.7."""
    from gpff_opt.diagnosis.model import MachineModel
    from gpff_opt.plant.lti import DiscreteTF
    from gpff_opt.plant.simulator import AxisPlant

    wn = 2 * math.pi * 60.0
    kp, kd = m * wn * wn, 2 * 0.7 * m * wn
    C = DiscreteTF([kp + kd / Ts, -kd / Ts], [1.0], Ts)
    return MachineModel((AxisPlant(m, d),), (C,), Ts, name="pd-stage"), (np.array([kp + kd / Ts, -kd / Ts]),
                                                                          np.array([1.0]))


def test_pd_stage_with_cogging_and_cable_started_at_rest_away_from_zero():
    """PD loop (static error F(ρ)/k_p, settling transient), cogging + cable force as they act,
    trials starting at rest at 0.03–0.19 m: both found, parameters within 5 %."""
    model, ctrl = _pd_model()
    P = np.array([[0.03], [0.07], [0.105], [0.15], [0.19]])
    A, pitch, phase = 0.35, 0.021, 0.4
    k_mid, k_slope, x_mid_c, pre = 120.0, 600.0, 0.11, 0.8

    def force(x, v):
        dx = x - x_mid_c
        return A * math.sin(2 * math.pi * x / pitch + phase) + pre + k_mid * dx + 0.5 * k_slope * dx * dx

    conds = sy.design(model, P)
    recs = measure(conds, force, ctrl, 2e-8, seed=5, m=2.0, d=10.0)
    assert abs(recs[0].e[0, 0]) > 1e-6          # the trials start with a static error
    d = diagnose(model, recs)
    names = sorted(e["name"] for e in d.effects)
    assert names == ["cable_slab", "cogging"], (d.verdict_text, d.rejected)
    cg = next(e for e in d.effects if e["name"] == "cogging")["parameters"]
    assert abs(cg["pitch"] - pitch) <= 0.05 * pitch and abs(cg["amplitude"] - A) <= 0.05 * A
    cb = next(e for e in d.effects if e["name"] == "cable_slab")["parameters"]
    xm = cb["x_mid"]
    # the same force written about the library's x_mid: k(x_mid) and F(x_mid)
    k_at = k_mid + k_slope * (xm - x_mid_c)
    f_at = pre + k_mid * (xm - x_mid_c) + 0.5 * k_slope * (xm - x_mid_c) ** 2
    assert abs(cb["k_mid"] - k_at) <= 0.05 * abs(k_at)
    assert abs(cb["k_slope"] - k_slope) <= 0.05 * abs(k_slope)
    assert abs(cb["preload"] - f_at) <= 0.05 * abs(f_at)


def test_pitch_scan_reaches_one_and_a_half_times_the_span_of_start_positions(pid_model):
    from gpff_opt.diagnosis import effects as ef
    from gpff_opt.diagnosis.data import TrialData

    P = np.array([[0.02], [0.06], [0.1], [0.14]])
    conds = sy.design(pid_model, P, speeds=(0.2,))
    recs = [TrialRecord(c.position, TS, c.r, c.f, np.zeros_like(c.r)) for c in conds]
    ctx = ef.library_context(TrialData(recs, pid_model))
    cog = ef.CoggingCandidate(0, ctx)
    assert cog.p_max == pytest.approx(1.5 * 0.12)
    assert max(g["pitch"] for g in cog.grid()) == pytest.approx(1.5 * 0.12)


def test_stribeck_friction_is_named_stribeck_by_the_nested_test(pid_model):
    """(F_c + (F_s − F_c) e^{−(v/v_s)²}) tanh(v/2e-4) with F_s = 2 F_c, v_s = 8 mm/s: Stribeck."""
    P = sy.jittered_positions(5, 1, np.random.default_rng(7))
    conds = sy.design(pid_model, P, speeds=(0.08, 0.3), distance=0.012)
    fc, fs, vs = 0.5, 1.0, 8e-3
    force = lambda x, v: (fc + (fs - fc) * math.exp(-(v / vs) ** 2)) * math.tanh(v / 2e-4)   # noqa: E731
    recs = measure(conds, force, _poly_coeffs(pid_model.controllers[0]), 2e-8, seed=3, m=2.0, d=10.0)
    d = diagnose(pid_model, recs)
    assert [e["name"] for e in d.effects] == ["stribeck_friction"], (d.verdict_text, d.rejected)
    got = d.effects[0]["parameters"]
    assert abs(got["coulomb"] - fc) <= 0.05 * fc and abs(got["static"] - fs) <= 0.05 * fs
    assert abs(got["v_stribeck"] - vs) <= 0.1 * vs
