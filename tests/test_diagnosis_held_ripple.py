"""Force-constant ripple on the force the amplifier produces, including a force it holds.

A machine holds static forces the model does not know (an offset force, held by integral action
or by a static error; the constant a cable fit cannot see).  The ripple k0·(1 + A sin(θ + φ))
multiplies the whole amplifier force f_a + f_h, so beside the ripple on the model's amplifier
force there is a term −A sin(θ + φ)·f_h with the cogging form at the ripple's pitch, present
through every trial.  Left out, it bends the ripple's pitch: independent machine 600110
(PI-lead, 0.54 N offset force) gave the pitch 2.4 % long with a ±0.14 % interval.

References: a plain-numpy evaluation of w = −A sin(2πx/p + φ)·(f_a + f_h) and its finite
differences; the independent family's machines (their own integrator, controllers and effect
laws, no library code) with their true pitch, amplitude and offset force.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpff_opt.diagnosis.effects import ForceConstantRippleCandidate, LibraryContext
from gpff_opt.diagnosis.residual import AxisSignals


def _signals(seed: int = 3) -> AxisSignals:
    rng = np.random.default_rng(seed)
    N, nb = 400, 3
    t = np.arange(N) * 1e-4
    y = 0.04 * np.sin(2 * np.pi * 3.0 * t)[:, None] * rng.uniform(0.5, 1.5, nb)[None, :]
    u = rng.normal(size=(N, nb))
    fa = 7.0 * u + rng.normal(scale=0.1, size=(N, nb))
    return AxisSignals(y, u, np.array([0.01, 0.05, 0.09]), 1e-4, 7.0, 2.0, fa)


def _ripple() -> ForceConstantRippleCandidate:
    ctx = LibraryContext(Ts=1e-4, n_axes=1, x_lo=np.array([0.0]), x_hi=np.array([0.15]), v_max=np.array([0.5]),
                         start_span=np.array([0.1]))
    return ForceConstantRippleCandidate(0, ctx)


def _w_ref(s: AxisSignals, A: float, pitch: float, phi: float, f_h: float) -> np.ndarray:
    """The ripple's force on the machine (N), resistive sign: w = −A sin(2πx(k−1)/p + φ)·(f_a + f_h)."""
    xl = np.concatenate([s.x[:1], s.x[:-1]], axis=0)
    return -A * np.sin(2 * np.pi * xl / pitch + phi) * (s.fa + f_h)


def _p_of(A: float, pitch: float, phi: float, f_h: float) -> np.ndarray:
    return np.array([A * math.cos(phi), A * math.sin(phi), f_h, math.log(pitch)])


@pytest.mark.parametrize("A,pitch,phi,f_h", [(0.02, 0.0198, 1.36, -0.54), (0.04, 0.031, -2.5, 3.0), (0.01, 0.08, 0.3, 0.0)])
def test_force_is_the_ripple_on_the_amplifier_and_the_held_force(A, pitch, phi, f_h):
    s = _signals()
    cand = _ripple()
    w = cand.force([s], _p_of(A, pitch, phi, f_h))
    np.testing.assert_allclose(w, _w_ref(s, A, pitch, phi, f_h), rtol=1e-12, atol=1e-12)
    par, _, units = cand.physical(_p_of(A, pitch, phi, f_h), None)
    assert par["amplitude"] == pytest.approx(A, rel=1e-12)
    assert par["pitch"] == pytest.approx(pitch, rel=1e-12)
    assert par["phase"] == pytest.approx(phi, abs=1e-12)
    assert par["holding_force"] == pytest.approx(f_h, abs=1e-12)
    assert units["holding_force"] == "N"


def test_columns_and_jacobian_are_finite_differences_of_the_model():
    # the fit's Jacobian is ∂w/∂(b_s, b_c, f_h, log p) of the plain-numpy model; the screen's
    # columns are ∂w/∂(b_s, b_c) at f_h = 0, where the fit starts
    s = _signals()
    cand = _ripple()
    A, pitch, phi, f_h = 0.03, 0.0231, 0.7, 1.3
    p = _p_of(A, pitch, phi, f_h)
    J = cand.jacobian([s], p)
    assert J.shape == s.shape + (4,)
    h = 1e-6
    fd = lambda f, x: (f(x + h) - f(x - h)) / (2 * h)  # noqa: E731
    bs, bc = p[0], p[1]
    w_of_b = lambda v, u, f: _w_ref(s, math.hypot(v, u), pitch, math.atan2(u, v), f)  # noqa: E731
    dbs = fd(lambda v: w_of_b(v, bc, f_h), bs)
    dbc = fd(lambda v: w_of_b(bs, v, f_h), bc)
    dfh = fd(lambda f: _w_ref(s, A, pitch, phi, f), f_h)
    dlogp = fd(lambda lp: _w_ref(s, A, math.exp(lp), phi, f_h), math.log(pitch))
    scale = float(np.max(np.abs(_w_ref(s, A, pitch, phi, f_h))))
    for j, ref in enumerate([dbs, dbc, dfh, dlogp]):
        np.testing.assert_allclose(J[:, :, j], ref, rtol=1e-6, atol=1e-7 * scale / A)
    cols = cand.screen([s], {"pitch": pitch})
    assert cols.shape == s.shape + (2,)
    np.testing.assert_allclose(cols[:, :, 0], fd(lambda v: w_of_b(v, bc, 0.0), bs), rtol=1e-6, atol=1e-7 * scale / A)
    np.testing.assert_allclose(cols[:, :, 1], fd(lambda v: w_of_b(bs, v, 0.0), bc), rtol=1e-6, atol=1e-7 * scale / A)
    np.testing.assert_allclose(cand.init_params(p[:2], {"pitch": pitch}), [bs, bc, 0.0, math.log(pitch)], rtol=1e-12)


def test_a_vanishing_ripple_on_a_huge_held_force_is_not_a_ripple():
    # a cogging force alone is the held part with A → 0, f_h → ∞: not plausible as a ripple
    s = _signals()
    cand = _ripple()
    cand.screen([s], {"pitch": 0.02})
    peak = float(np.max(np.abs(s.fa)))
    assert cand.plausible(_p_of(0.02, 0.02, 0.3, 0.5 * peak))[0]
    assert not cand.plausible(_p_of(1e-5, 0.02, 0.3, 2.0 * peak))[0]


def test_pitch_of_a_ripple_on_the_integrator_held_offset(diagnosed_independent_case):
    # 600110: ripple 1.78 %, pitch 19.80 mm, PI-lead, the integrator holds a 0.54 N offset force;
    # the ripple's pitch was 2.4 % long (±0.14 %) without the held part
    mach, d = diagnosed_independent_case(600110)
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    (rip,) = d.effects
    true = mach.effects["force_constant_ripple"]
    assert rip["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=0.01)
    assert rip["parameters"]["amplitude"] == pytest.approx(true["amplitude"], rel=0.01)
    # the amplifier holds −F_offset
    assert rip["parameters"]["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)
    assert "held force" in rip["label"]


def test_ripple_without_an_offset_has_no_held_force(diagnosed_independent_case):
    # 600100: ripple 4.2 %, pitch 18.68 mm, PD loop, no offset force
    mach, d = diagnosed_independent_case(600100)
    assert mach.offset_force == 0.0
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    (rip,) = d.effects
    true = mach.effects["force_constant_ripple"]
    assert rip["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=2e-3)
    assert rip["parameters"]["amplitude"] == pytest.approx(true["amplitude"], rel=0.01)
    # no held force of a size that matters: the family's offset forces are 0.04–2.7 N (600110:
    # 0.54 N); what the fit gives here (a few mN, at ~1000 σ of visibility) is the model's own
    # approximation
    assert abs(rip["parameters"]["holding_force"]) < 0.01


def test_cogging_with_a_held_offset_is_still_cogging(diagnosed_independent_case):
    # 600113: cogging 1.21 N, pitch 11.3 mm, PI-lead holding a −1.37 N offset force: the ripple
    # candidate's held part is exactly the cogging form, but its f_a part is not significant
    mach, d = diagnosed_independent_case(600113)
    assert abs(mach.offset_force) > 1.0
    assert [e["name"] for e in d.effects] == ["cogging"]
    (cg,) = d.effects
    true = mach.effects["cogging"]
    assert cg["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=0.01)
    assert cg["parameters"]["amplitude"] == pytest.approx(true["amplitude"], rel=0.05)


def test_pinned_held_force_is_the_three_parameter_ripple():
    cand = _ripple()
    cand.fit_held_force = False
    s = _signals()
    A, pitch, phi = 0.025, 0.027, -0.8
    # f_h pinned (the selection's ripple before held_force_test): a held force in p is no part of
    # the model: clip sets it to 0, force and Jacobian ignore it
    p = np.array([A * math.cos(phi), A * math.sin(phi), 0.7, math.log(pitch)])
    assert cand.clip(p)[2] == 0.0
    np.testing.assert_array_equal(cand.clip(p)[[0, 1, 3]], p[[0, 1, 3]])
    w = cand.force([s], p)
    np.testing.assert_allclose(w, _w_ref(s, A, pitch, phi, 0.0), rtol=1e-12, atol=1e-12)
    J = cand.jacobian([s], p)
    assert J.shape == s.shape + (4,)
    assert np.all(J[:, :, 2] == 0.0)
    h = 1e-6
    fd = lambda f, x: (f(x + h) - f(x - h)) / (2 * h)  # noqa: E731
    bs, bc = p[0], p[1]
    w_of_b = lambda v, u: _w_ref(s, math.hypot(v, u), pitch, math.atan2(u, v), 0.0)  # noqa: E731
    scale = float(np.max(np.abs(w)))
    refs = [fd(lambda v: w_of_b(v, bc), bs), fd(lambda v: w_of_b(bs, v), bc), None,
            fd(lambda lp: _w_ref(s, A, math.exp(lp), phi, 0.0), math.log(pitch))]
    for j in (0, 1, 3):
        np.testing.assert_allclose(J[:, :, j], refs[j], rtol=1e-6, atol=1e-7 * scale / A)
    # freed, the same p has the held force (the four-parameter model)
    cand.fit_held_force = True
    assert cand.clip(p)[2] == 0.7
    assert not np.allclose(cand.force([s], p), w)
