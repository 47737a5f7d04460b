"""The ripple's held force f_h is a nested parameter, tested on the final model.

The force-constant ripple acts on the amplifier force plus a static force f_h the amplifier holds
(:class:`~gpff_opt.diagnosis.effects.ForceConstantRippleCandidate`).  The selection fits the
ripple with f_h pinned at 0 (three parameters); f_h is freed only where that lowers the whitened
SSE of the final model significantly (:func:`~gpff_opt.diagnosis.selection.held_force_test`).
Free from the first step, f_h was one more direction for what the model still lacked:
independent machine 600231 (ripple and a 0.49-sample delay, PI-lead holding a 0.10 N offset
force) lost its delay and then its ripple (unstable across speeds).

References: a plain-numpy evaluation of the ripple w = −A sin(2πx/p + φ)·f_a and its finite
differences; the independent family's machines (their own integrator, controllers and effect
laws, no library code) with their true pitch, delay and offset force.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpff_opt.diagnosis.effects import ForceConstantRippleCandidate, LibraryContext
from gpff_opt.diagnosis.residual import AxisSignals


def _signals(seed: int = 5) -> AxisSignals:
    rng = np.random.default_rng(seed)
    N, nb = 300, 2
    t = np.arange(N) * 1e-4
    y = 0.03 * np.sin(2 * np.pi * 4.0 * t)[:, None] * rng.uniform(0.5, 1.5, nb)[None, :]
    u = rng.normal(size=(N, nb))
    fa = 5.0 * u + rng.normal(scale=0.1, size=(N, nb))
    return AxisSignals(y, u, np.array([0.02, 0.07]), 1e-4, 5.0, 1.5, fa)


def _w_ref(s: AxisSignals, A: float, pitch: float, phi: float) -> np.ndarray:
    """The ripple on the amplifier force alone (N): w = −A sin(2πx(k−1)/p + φ)·f_a."""
    xl = np.concatenate([s.x[:1], s.x[:-1]], axis=0)
    return -A * np.sin(2 * np.pi * xl / pitch + phi) * s.fa


def test_pinned_held_force_is_the_three_parameter_ripple():
    ctx = LibraryContext(Ts=1e-4, n_axes=1, x_lo=np.array([0.0]), x_hi=np.array([0.12]), v_max=np.array([0.4]),
                         start_span=np.array([0.1]))
    cand = ForceConstantRippleCandidate(0, ctx)
    cand.fit_held_force = False
    s = _signals()
    A, pitch, phi = 0.025, 0.027, -0.8
    # a held force in p is no part of the pinned model: clip sets it to 0, force and Jacobian ignore it
    p = np.array([A * math.cos(phi), A * math.sin(phi), 0.7, math.log(pitch)])
    assert cand.clip(p)[2] == 0.0
    np.testing.assert_array_equal(cand.clip(p)[[0, 1, 3]], p[[0, 1, 3]])
    w = cand.force([s], p)
    np.testing.assert_allclose(w, _w_ref(s, A, pitch, phi), rtol=1e-12, atol=1e-12)
    J = cand.jacobian([s], p)
    assert J.shape == s.shape + (4,)
    assert np.all(J[:, :, 2] == 0.0)
    h = 1e-6
    fd = lambda f, x: (f(x + h) - f(x - h)) / (2 * h)  # noqa: E731
    bs, bc = p[0], p[1]
    w_of_b = lambda v, u: _w_ref(s, math.hypot(v, u), pitch, math.atan2(u, v))  # noqa: E731
    scale = float(np.max(np.abs(w)))
    refs = [fd(lambda v: w_of_b(v, bc), bs), fd(lambda v: w_of_b(bs, v), bc), None,
            fd(lambda lp: _w_ref(s, A, math.exp(lp), phi), math.log(pitch))]
    for j in (0, 1, 3):
        np.testing.assert_allclose(J[:, :, j], refs[j], rtol=1e-6, atol=1e-7 * scale / A)
    # freed, the same p has the held force (the four-parameter model)
    cand.fit_held_force = True
    assert cand.clip(p)[2] == 0.7
    assert not np.allclose(cand.force([s], p), w)


def test_ripple_beside_a_delay_on_a_held_offset(diagnosed_independent_case):
    # 600231: ripple 2.70 %, pitch 23.51 mm, a 0.49-sample delay, PI-lead holding a 0.10 N offset
    # force.  With f_h free from the first step the delay was never selected and the ripple was
    # rejected as unstable across speeds (main 474b203: nothing found)
    mach, d = diagnosed_independent_case(600231)
    assert sorted(e["name"] for e in d.effects) == ["force_constant_ripple", "time_delay"]
    rip = next(e for e in d.effects if e["name"] == "force_constant_ripple")
    true = mach.effects["force_constant_ripple"]
    assert rip["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=0.01)
    # the held force is significant on the final model: the amplifier holds −F_offset
    assert mach.offset_force > 0.05
    assert rip["parameters"]["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)


def test_held_force_pinned_at_zero_without_an_offset(diagnosed_independent_case):
    # 600102: ripple 3.1 %, pitch 11.4 mm, PD loop (no integral action), no offset force: freeing
    # f_h does not lower the whitened SSE significantly, so it stays exactly 0
    mach, d = diagnosed_independent_case(600102)
    assert mach.offset_force == 0.0
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    (rip,) = d.effects
    true = mach.effects["force_constant_ripple"]
    assert rip["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=0.01)
    assert rip["parameters"]["holding_force"] == 0.0
    assert "held force" not in rip["label"]
