"""Tests of gpff_opt.plant.simulator / effects against plain per-sample reference loops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpff_opt.errors import InputError, InputTypeError, NonFiniteError, ShapeError
from gpff_opt.plant import effects as fx
from gpff_opt.plant.closed_loop import ClosedLoop
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import mass_damper
from gpff_opt.plant.simulator import AxisPlant, TrialSimulator
from gpff_opt.plant.trial import Trial, TrialRecord

Ts = 1e-4
M, D = 2.0, 10.0
C0 = pid_lowpass(200.0, M, Ts)
C1 = pid_lowpass(150.0, 1.2, Ts)


def _move(N, amp, T):
    """Smooth point-to-point move of ``amp`` metres in T seconds, at rest at k = 0."""
    t = np.arange(N) * Ts
    return amp * (1 - np.cos(np.pi * np.minimum(t / T, 1.0))) / 2


def _inverse_ff(r, m, d):
    """m δ²r + d δr with δ = (1 − q⁻¹)/Ts, written out with np.diff (rest before k = 0)."""
    v = np.diff(r, prepend=0.0) / Ts
    a = np.diff(v, prepend=0.0) / Ts
    return m * a + d * v


# ---------------------------------------------------------------------------- reference loop
class _CascadeController:
    """The controller as a series of its low-order factors (gain, FIR factors, IIR factors),
    each a plain difference equation.  Expanded into one high-order difference equation
    the PID's clustered poles near z = 1 cost ~1e-10 relative (measured), more than the
    simulator's own error; section by section the reference stays at ~1e-12."""

    def __init__(self, C):
        self.g, num, den = C.factors()
        self.sections = [(np.asarray(b, float), np.ones(1)) for b in num] + \
                        [(np.ones(1), np.asarray(a, float)) for a in den]
        self.hist_in = [[] for _ in self.sections]
        self.hist_out = [[] for _ in self.sections]

    def affine(self):
        """u_fb(k) = c·e(k) + o given the past: propagate (c, o) through the sections."""
        c, o = self.g, 0.0
        for (b, a), xin, yout in zip(self.sections, self.hist_in, self.hist_out):
            past = sum(b[q] * xin[-q] for q in range(1, len(b)) if q <= len(xin))
            past -= sum(a[q] * yout[-q] for q in range(1, len(a)) if q <= len(yout))
            c, o = b[0] * c / a[0], (b[0] * o + past) / a[0]
        return c, o

    def commit(self, e):
        x = self.g * e
        for (b, a), xin, yout in zip(self.sections, self.hist_in, self.hist_out):
            past = sum(b[q] * xin[-q] for q in range(1, len(b)) if q <= len(xin))
            past -= sum(a[q] * yout[-q] for q in range(1, len(a)) if q <= len(yout))
            out = (b[0] * x + past) / a[0]
            xin.append(x)
            yout.append(out)
            x = out
        return x


def _reference_loop(axes, ctrls, r, f, noise, x0):
    """Plain per-sample loop of  m(x)·δ²y + d(x)·δy = k(x)·u − F(x, v)  for every axis.

    ``axes`` are dicts of plain parameters; position-dependent quantities at y(k−1),
    v(k−1) = δy(k−1), a(k−1) = δ²y(k−1); controller as a cascade of difference equations
    of its factors; the algebraic loop solved per sample.  Written with the velocity v = δy:
    m (v_k − v_{k−1})/Ts + d v_k = k u_k − F, y_k = y_{k−1} + Ts v_k.  (The y-only recursion
    m (y_k − 2y_{k−1} + y_{k−2})/Ts² + …, or recovering v_k = (y_k − y_{k−1})/Ts, cancels
    ~3 more digits: 1e-10 … 2e-10 off an extended-precision run of this loop when the error
    is ~1e-4 of the reference, against ~1e-11 for the simulator.)
    """
    N, n = r.shape
    y = np.zeros(n)
    v = np.zeros(n)
    a_prev = np.zeros(n)
    Y = np.zeros((N, n))
    u = np.zeros((N, n))
    lp_state = np.zeros(n)
    ctrl = [_CascadeController(C) for C in ctrls]
    for k in range(N):
        y_new, v_new = np.zeros(n), np.zeros(n)
        for i, ax in enumerate(axes):
            x = x0[i] + y[i]
            mass = ax["m"] * (1 + ax.get("mass_poly", lambda x: 0.0)(x))
            damp = ax["d"] + ax.get("delta_d", 0.0)
            gain = 1.0 + ax.get("ripple_A", 0.0) * math.sin(2 * math.pi * x / ax.get("ripple_p", 1.0)
                                                           + ax.get("ripple_phi", 0.0))
            F = ax.get("cog_A", 0.0) * math.sin(2 * math.pi * x / ax.get("cog_p", 1.0) + ax.get("cog_phi", 0.0))
            F += ax.get("Fc", 0.0) * math.tanh(v[i] / ax.get("v_eps", 1.0))
            if "couple_from" in ax:
                F += ax["couple_c"] * a_prev[ax["couple_from"]]
            F += ax.get("lp_c", 0.0) * lp_state[i]
            # v_k = (gain·u_k − F + mass·v_{k−1}/Ts)/(mass/Ts + damp);  y_k = y_{k−1} + Ts·v_k
            den = mass / Ts + damp
            beta = y[i] + Ts * (mass * v[i] / Ts - F) / den
            alpha = Ts * gain / den
            # u_k = f_k + c·(r_k − n_k − y_k) + o with y_k = alpha·u_k + beta
            c, o = ctrl[i].affine()
            uk = (f[k, i] + c * (r[k, i] - noise[k, i] - beta) + o) / (1 + c * alpha)
            v_new[i] = (gain * uk - F + mass * v[i] / Ts) / den
            y_new[i] = y[i] + Ts * v_new[i]
            ctrl[i].commit(r[k, i] - noise[k, i] - y_new[i])
            u[k, i] = uk
        for i, ax in enumerate(axes):
            lam = ax.get("lp_lambda", 0.0)
            lp_state[i] = lam * lp_state[i] + (1 - lam) * v_new[i]
        a_prev = (v_new - v) / Ts
        y, v = y_new, v_new
        Y[k] = y
    return Y, u


def _settled_reference_loop(axes, ctrls, r, f, noise, x0, preroll=30000):
    """:func:`_reference_loop` after ``preroll`` samples at rest (r = f = n = 0) at x0: the loop
    settles into its static equilibrium there (cogging held by the integrator), which is
    where every simulated trial starts (the trial is the last N samples)."""
    N, n = r.shape
    pad = np.zeros((preroll, n))
    Y, u = _reference_loop(axes, ctrls, np.vstack([pad, r]), np.vstack([pad, f]), np.vstack([pad, noise]), x0)
    return Y[preroll:], u[preroll:]


class _LowPassVelocityForce(fx.Effect):
    """Test-only effect with memory: F = c·s, s(k) = λ s(k−1) + (1 − λ) v(k)."""

    n_states = 1

    def __init__(self, c, lam):
        self.c, self.lam = c, lam

    def terms(self, ctx):
        return fx.EffectTerms(force=self.c * ctx.state[0])

    def next_state(self, prev, new):
        return [self.lam * prev.state[0] + (1 - self.lam) * new.v[new.axis]]


# ---------------------------------------------------------------------------- linear limit
def test_no_effects_equals_closed_loop_error():
    N = 3000
    r = np.column_stack([_move(N, 0.02, 0.15), _move(N, -0.01, 0.1)])
    f = np.column_stack([0.8 * _inverse_ff(r[:, 0], M, D), 0.5 * np.sin(np.arange(N) * 0.01)])
    sim = TrialSimulator([AxisPlant(M, D), AxisPlant(1.2, 3.0)], [C0, C1], r, Ts, position=[0.1, 0.2])
    rec = sim(f)
    cl = ClosedLoop([mass_damper(M, D, Ts), mass_damper(1.2, 3.0, Ts)], [C0, C1])
    e = cl.error(r, f)
    for i in range(2):
        np.testing.assert_allclose(rec.e[:, i], e[:, i], rtol=0, atol=1e-10 * np.abs(e[:, i]).max())
    np.testing.assert_allclose(sim.closed_loop.error(r, f), e, rtol=0, atol=1e-14)


def test_exact_inverse_feedforward_gives_zero_error():
    N = 2500
    r = _move(N, 0.02, 0.2)
    sim = TrialSimulator([AxisPlant(M, D)], C0, r, Ts, position=[0.05])
    rec = sim(_inverse_ff(r, M, D))
    assert np.max(np.abs(rec.e)) <= 1e-13 * np.max(np.abs(r))
    assert np.max(np.abs(sim.at([0.4])(_inverse_ff(r, M, D)).e)) <= 1e-13 * np.max(np.abs(r))
    # and without feedforward the error is far from zero
    assert np.max(np.abs(sim(None).e)) > 1e-7


def test_paper_example1_spatially_distributed_mass():
    """Example 1: m(ρ) = m̄(1 − 2(1/2 − ρ)²) frozen at the start position — an LTI plant per ρ,
    so acceleration feedforward with θ = m(ρ) is exact there."""
    N = 2000
    r = _move(N, 0.01, 0.15)
    mass_fx = fx.PositionDependentMass(fx.Polynomial([-0.5, 2.0, -2.0]), schedule="start")
    C = pid_lowpass(100.0, 0.75, Ts)
    sim = TrialSimulator([AxisPlant(1.0, 0.0, effects=[mass_fx])], C, r, Ts, position=[0.05])
    acc = np.diff(np.diff(r, prepend=0.0) / Ts, prepend=0.0) / Ts
    for rho in (0.05, 0.35, 0.65, 0.95):
        m_rho = 1.0 * (1 - 2 * (0.5 - rho) ** 2)
        e_ok = sim.at([rho])(m_rho * acc).e
        e_off = sim.at([rho])(1.0 * acc).e
        assert np.max(np.abs(e_ok)) <= 1e-13 * np.max(np.abs(r))
        assert np.max(np.abs(e_off)) > 1e-8
    # evaluated at the moving position instead, θ = m(ρ) is no longer exact
    moving = TrialSimulator([AxisPlant(1.0, 0.0, effects=[fx.PositionDependentMass([-0.5, 2.0, -2.0])])],
                            C, r, Ts, position=[0.05])
    assert np.max(np.abs(moving((1 - 2 * 0.45**2) * acc).e)) > 1e-9


# ---------------------------------------------------------------------------- nonlinear effects
def test_effects_match_plain_reference_loop():
    N = 2000
    r = np.column_stack([_move(N, 0.03, 0.15), _move(N, -0.02, 0.12)])
    f = np.column_stack([_inverse_ff(r[:, 0], M, D), _inverse_ff(r[:, 1], 1.2, 3.0)])
    x0 = np.array([0.11, -0.05])
    axis0 = AxisPlant(M, D, effects=[
        fx.ForceConstantRipple(0.05, 0.032, 0.3),
        fx.Cogging(0.4, 0.016, 1.0),
        fx.CoulombFriction(1.0, 5e-3),
        fx.DampingChange(3.0),
        fx.PositionDependentMass(fx.Polynomial([0.0, 0.4, 2.0])),
        _LowPassVelocityForce(2.0, 0.9),
    ])
    axis1 = AxisPlant(1.2, 3.0, effects=[
        fx.Cogging(0.2, 0.02),
        fx.CoulombFriction(0.5, 2e-3),
        fx.CrossAxisCoupling(0, 0.05),
    ])
    noise = np.zeros((N, 2))
    sim = TrialSimulator([axis0, axis1], [C0, C1], r, Ts, position=x0)
    rec = sim(f)
    ref_axes = [
        dict(m=M, d=D, ripple_A=0.05, ripple_p=0.032, ripple_phi=0.3, cog_A=0.4, cog_p=0.016, cog_phi=1.0,
             Fc=1.0, v_eps=5e-3, delta_d=3.0, mass_poly=lambda x: 0.4 * x + 2.0 * x**2, lp_c=2.0, lp_lambda=0.9),
        dict(m=1.2, d=3.0, cog_A=0.2, cog_p=0.02, Fc=0.5, v_eps=2e-3, couple_from=0, couple_c=0.05),
    ]
    y_ref, u_ref = _settled_reference_loop(ref_axes, [C0, C1], r, f, noise, x0)
    e_ref = r - y_ref
    for i in range(2):
        scale = np.abs(e_ref[:, i]).max()
        np.testing.assert_allclose(rec.e[:, i], e_ref[:, i], rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(rec.u[:, i], u_ref[:, i], rtol=0, atol=1e-10 * np.abs(u_ref[:, i]).max())
    # the effects matter: the nominal inverse no longer gives (near) zero error
    assert np.abs(rec.e).max() > 1e-7


def test_ripple_makes_error_depend_on_start_position():
    N = 2000
    pitch = 0.03
    r = _move(N, 0.01, 0.12)
    sim = TrialSimulator([AxisPlant(M, D, effects=[fx.ForceConstantRipple(0.1, pitch)])], C0, r, Ts,
                         position=[0.1])
    f = _inverse_ff(r, M, D)
    e1 = sim(f).e
    e_half = sim.at([0.1 + pitch / 2])(f).e
    e_full = sim.at([0.1 + pitch])(f).e
    assert np.linalg.norm(e1 - e_half) > 0.5 * np.linalg.norm(e1)
    np.testing.assert_allclose(e_full, e1, rtol=0, atol=1e-8 * np.abs(e1).max())  # periodic in position


# ---------------------------------------------------------------------------- noise
def test_noise_reproducible_and_follows_documented_convention():
    N = 1500
    r = np.column_stack([_move(N, 0.01, 0.1), _move(N, 0.005, 0.1)])
    std = np.array([1e-7, 3e-7])
    sim = TrialSimulator([AxisPlant(M, D), AxisPlant(1.2, 3.0)], [C0, C1], r, Ts, noise_std=std, seed=11)
    rec1, rec2 = sim(None), sim(None)
    assert rec1.repeat == 0 and rec2.repeat == 1
    assert not np.allclose(rec1.e, rec2.e)
    again = TrialSimulator([AxisPlant(M, D), AxisPlant(1.2, 3.0)], [C0, C1], r, Ts, noise_std=std, seed=11)
    np.testing.assert_array_equal(again(None).e, rec1.e)
    other = TrialSimulator([AxisPlant(M, D), AxisPlant(1.2, 3.0)], [C0, C1], r, Ts, noise_std=std, seed=12)
    assert not np.allclose(other(None).e, rec1.e)
    # n = std · default_rng(seed).standard_normal((N, n_axes)) per call; e = S(r − n) − SG0 f
    rng = np.random.default_rng(11)
    cl = sim.closed_loop
    for rec in (rec1, rec2):
        n = std * rng.standard_normal((N, 2))
        e_ref = cl.error(r - n, np.zeros((N, 2)))
        np.testing.assert_allclose(rec.e, e_ref, rtol=0, atol=1e-10 * np.abs(e_ref).max())
        np.testing.assert_allclose(rec.meta["e_true"], rec.e + n, rtol=0, atol=1e-14 * np.abs(r).max())


def test_noise_with_effects_matches_reference_loop():
    N = 1200
    r = _move(N, 0.01, 0.1)[:, None]
    ax = AxisPlant(M, D, effects=[fx.CoulombFriction(1.0, 5e-3), fx.Cogging(0.3, 0.01)])
    sim = TrialSimulator([ax], C0, r, Ts, position=[0.02], noise_std=2e-7, seed=5)
    rec = sim(None)
    n = 2e-7 * np.random.default_rng(5).standard_normal((N, 1))
    y_ref, _ = _settled_reference_loop([dict(m=M, d=D, Fc=1.0, v_eps=5e-3, cog_A=0.3, cog_p=0.01)], [C0], r,
                               np.zeros((N, 1)), n, [0.02])
    e_ref = r - (y_ref + n)  # e = r − y_measured
    np.testing.assert_allclose(rec.e, e_ref, rtol=0, atol=1e-10 * np.abs(e_ref).max())
    np.testing.assert_allclose(rec.y, rec.r - rec.e)


# ---------------------------------------------------------------------------- protocol, API, errors
def test_trial_protocol_and_record():
    N = 500
    r = _move(N, 0.01, 0.04)
    sim = TrialSimulator(AxisPlant(M, D), C0, r, Ts)
    assert isinstance(sim, Trial)
    assert sim.r.shape == (N, 1) and sim.Ts == Ts and sim.position.tolist() == [0.0]
    theta = np.array([D, M])
    rec = sim(_inverse_ff(r, M, D), theta=theta)
    assert isinstance(rec, TrialRecord)
    assert rec.u.shape == (N, 1) and rec.y.shape == (N, 1)
    np.testing.assert_array_equal(rec.theta, theta)
    moved = sim.at([0.3], r=2 * r)
    assert moved.position.tolist() == [0.3] and moved.r.shape == (N, 1)
    assert moved(None).position.tolist() == [0.3]
    assert "TrialSimulator" in repr(sim)


def test_bad_input():
    N = 200
    r = _move(N, 0.01, 0.01)
    sim = TrialSimulator([AxisPlant(M, D)], C0, r, Ts)
    with pytest.raises(ShapeError, match="f"):
        sim(np.zeros(N + 1))
    with pytest.raises(ShapeError, match="f"):
        sim(np.zeros((N, 2)))
    with pytest.raises(NonFiniteError, match="f"):
        sim(np.r_[np.zeros(N - 1), np.nan])
    with pytest.raises(NonFiniteError, match="r"):
        TrialSimulator([AxisPlant(M, D)], C0, np.full(N, np.nan), Ts)
    with pytest.raises(InputError, match="Ts"):
        TrialSimulator([AxisPlant(M, D)], pid_lowpass(200.0, M, 2 * Ts), r, Ts)
    with pytest.raises(ShapeError, match="position"):
        TrialSimulator([AxisPlant(M, D)], C0, r, Ts, position=[0.0, 1.0])
    with pytest.raises(ShapeError, match="controllers"):
        TrialSimulator([AxisPlant(M, D)] * 2, [C0, C0, C0], np.zeros((N, 2)), Ts)
    with pytest.raises(InputError, match="source_axis"):
        TrialSimulator([AxisPlant(M, D, effects=[fx.CrossAxisCoupling(1, 0.1)])], C0, r, Ts)
    with pytest.raises(InputError, match="of_axis"):
        TrialSimulator([AxisPlant(M, D, effects=[fx.Cogging(1.0, 0.01, of_axis=3)])], C0, r, Ts)
    with pytest.raises(InputTypeError, match="effects"):
        AxisPlant(M, D, effects=["friction"])
    with pytest.raises(InputError, match="mass"):
        AxisPlant(0.0, D)
    with pytest.raises(InputTypeError, match="plant_axes"):
        TrialSimulator([mass_damper(M, D, Ts)], C0, r, Ts)
    with pytest.raises(InputError, match="noise_std"):
        TrialSimulator([AxisPlant(M, D)], C0, r, Ts, noise_std=-1.0)
    with pytest.raises(InputError, match="amplitude"):
        fx.ForceConstantRipple(1.5, 0.03)
    with pytest.raises(InputError, match="pitch"):
        fx.Cogging(1.0, 0.0)
    with pytest.raises(InputError, match="v_eps"):
        fx.CoulombFriction(1.0, 0.0)
    with pytest.raises(InputError, match="schedule"):
        fx.PositionDependentMass([0.1], schedule="sometimes")


# ---------------------------------------------------------------------------- numpy evaluation
def test_effect_numpy_evaluation_against_formulas():
    x = np.linspace(-0.05, 0.15, 41)
    rip = fx.ForceConstantRipple(0.07, 0.032, 0.4).evaluate(x)
    np.testing.assert_allclose(rip.gain, 0.07 * np.sin(2 * np.pi * x / 0.032 + 0.4), rtol=1e-14, atol=1e-16)
    cog = fx.Cogging(0.5, 0.016).evaluate(x)
    np.testing.assert_allclose(cog.force, 0.5 * np.sin(2 * np.pi * x / 0.016), rtol=1e-14, atol=1e-16)
    v = np.linspace(-0.1, 0.1, 41)
    fr = fx.CoulombFriction(2.0, 1e-2).evaluate(x, v)
    np.testing.assert_allclose(fr.force, 2.0 * np.tanh(v / 1e-2), rtol=1e-14)
    poly = fx.Polynomial([0.1, -0.3, 2.0], center=0.05)
    np.testing.assert_allclose(poly(x), np.polyval([2.0, -0.3, 0.1], x - 0.05), rtol=1e-13, atol=1e-16)
    grid, vals = np.array([0.0, 0.05, 0.1]), np.array([0.0, 0.2, -0.1])
    tab = fx.Tabulated(grid, vals)
    np.testing.assert_allclose(tab(x), np.interp(x, grid, vals), rtol=1e-13, atol=1e-15)
    dmp = fx.DampingChange(4.0, profile=tab).evaluate(x)
    np.testing.assert_allclose(dmp.damping, 4.0 * np.interp(x, grid, vals), rtol=1e-13, atol=1e-14)
    X = np.column_stack([x, 2 * x])
    A = np.column_stack([np.ones_like(x), 3.0 * np.ones_like(x)])
    cpl = fx.CrossAxisCoupling(1, 0.2).evaluate(X, a=A, axis=0)
    np.testing.assert_allclose(cpl.force, 0.6)
    m_other = fx.PositionDependentMass(lambda x, ops: 0.1 * ops.cos(x), of_axis=1).evaluate(X, axis=0)
    np.testing.assert_allclose(m_other.mass, 0.1 * np.cos(2 * x), rtol=1e-14)


def test_tabulated_profile_in_simulation_matches_reference():
    """A tabulated mass profile (user data) runs through CasADi exactly as np.interp."""
    N = 1000
    r = _move(N, 0.02, 0.08)
    grid, vals = np.array([0.0, 0.01, 0.02, 0.04]), np.array([0.0, 0.15, -0.1, 0.05])
    ax = AxisPlant(M, D, effects=[fx.PositionDependentMass(fx.Tabulated(grid, vals))])
    f = _inverse_ff(r, M, D)
    rec = TrialSimulator([ax], C0, r, Ts, position=[0.005])(f)
    y_ref, _ = _reference_loop([dict(m=M, d=D, mass_poly=lambda x: float(np.interp(x, grid, vals)))], [C0],
                               r[:, None], f[:, None], np.zeros((N, 1)), [0.005])
    e_ref = r[:, None] - y_ref
    np.testing.assert_allclose(rec.e, e_ref, rtol=0, atol=1e-10 * np.abs(e_ref).max())
