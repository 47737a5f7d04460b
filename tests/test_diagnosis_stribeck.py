"""Stribeck friction on independent machines: the nested screen and the fit of a sharp friction.

Two causes, each from a case of the independent family (``benchmarks/independent_family.py``: its
own integrator, controllers and friction law, no library code) that the session-6 tree missed:

* **A parameter held at its bound is no direction of the model.**  On 600138 (10.8 kHz, PD,
  Stribeck F_c = 0.246 N, F_s = 0.490 N, v_s = 1.11 mm/s) the Coulomb friction fitted first sits
  with its smoothing velocity at the lower bound of the scan (half the data's velocity
  resolution): a sharper friction is the Coulomb model's best stand-in for the Stribeck peak.
  Its Jacobian column stayed in the screen's design and took 92 % of the remainder, so the
  Stribeck increment over the Coulomb friction explained 1 % of it and the case was
  "unexplained".  The screen now leaves out the columns of parameters held at a bound that the
  residual pushes against (the gradient there is the bound's multiplier, not a step the model
  can take).
* **The rigid-body Jacobian misses a sharp friction's own feedback.**  On 600142 (8.2 kHz, PID,
  F_c = 3.54 N, F_s = 7.83 N, v_s = 2.08 mm/s) its undamped steps overshot and the damped ones
  crawled along the valley of the peak's level and smoothing velocity: after 30 iterations the
  fit was 48 % above the misfit at the machine's own parameters (F_s = 17.4 N, v_s = 0.87 mm/s),
  the speed-group test rejected it and a spurious cogging was named.  A fit with a friction now
  uses the forward-difference Jacobian of the compiled simulation throughout.

References: the machines' own parameters (truth of the independent family) and, for the cause,
the definition of a held parameter (:meth:`Candidate.clip`) and the simulator's own misfit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest


def _assert_stribeck(d, true: dict) -> None:
    assert d.verdict == "explained", d.verdict_text
    assert [e["name"] for e in d.effects] == ["stribeck_friction"], (d.verdict_text, d.rejected)
    got = d.effects[0]["parameters"]
    for key in ("coulomb", "static", "v_stribeck", "v_eps"):
        assert got[key] == pytest.approx(true[key], rel=0.05), (key, got, true)


def test_stribeck_at_10_8_khz_whose_coulomb_sits_at_its_bound_is_named(diagnosed_independent_case):
    # 600138 (before: "unexplained", the Coulomb friction rejected by the speed-group test)
    mach, d = diagnosed_independent_case(600138)
    _assert_stribeck(d, mach.effects["stribeck_friction"])


def test_stribeck_fit_reaches_the_machine_and_nothing_else_is_named(diagnosed_independent_case):
    # 600142 (before: Stribeck + a spurious cogging of 0.005 N, named after the speed-group test
    # had rejected a fit 48 % above the machine's misfit)
    mach, d = diagnosed_independent_case(600142)
    _assert_stribeck(d, mach.effects["stribeck_friction"])


def test_held_at_bound_marks_only_a_parameter_the_residual_pushes_out_of_its_bounds():
    """:func:`_held_at_bound` against the definition: a parameter is held when the direction the
    residual's gradient moves it in is cut by :meth:`Candidate.clip`."""
    from gpff_opt.diagnosis import selection as sel
    from gpff_opt.diagnosis.effects import CoulombCandidate, LibraryContext, Recalibration

    ctx = LibraryContext(Ts=1e-4, n_axes=1, x_lo=np.zeros(1), x_hi=np.ones(1) * 0.1, v_max=np.array([0.2]),
                         v_resolution=np.array([3e-4]))
    coul = CoulombCandidate(0, ctx)
    lo = math.log(coul.bounds()["v_eps"][0])
    rec = sel.Component(Recalibration(0, 5.0), np.array([0.01, 0.2]), "recalibration")
    at = sel.Component(coul, np.array([0.3, lo]))
    inside = sel.Component(coul, np.array([0.3, lo + 0.5]))
    rng = np.random.default_rng(3)
    X = rng.standard_normal((200, 4))
    for sign, expect in ((-1.0, True), (1.0, False)):
        # a residual whose gradient along log v_eps (column 3) has the sign `sign`
        eps = X @ np.array([0.0, 0.0, 0.0, sign]) + 0.01 * rng.standard_normal(200)
        assert np.sign(X[:, 3] @ eps) == sign
        held = sel._held_at_bound([rec, at], X, eps)
        assert held.tolist() == [False, False, False, expect]
        # the same parameter inside its bounds is never held
        assert not sel._held_at_bound([rec, inside], X, eps).any()


def test_the_cause_on_600138_the_held_smoothing_velocity_hid_the_stribeck_increment(recalibrated_independent_case):
    """600138 after the first step (the Coulomb friction, as the selection fits it): its smoothing
    velocity is at its lower bound; with that column in the design the nested Stribeck increment at
    the machine's v_s explains under 2 % of the remainder, without it over 75 %."""
    from gpff_opt.diagnosis import selection as sel
    from gpff_opt.diagnosis.effects import default_library, library_context
    from gpff_opt.diagnosis.residual import gap_test, residuals

    case = recalibrated_independent_case(600138)
    c, data, noise, st, run = case.case, case.data, case.noise, case.state, case.run
    true = c["machine"].effects["stribeck_friction"]
    lib = default_library(data, library_context(data, noise=noise))
    st, run, steps, _ = sel.forward_select(st, run, data, noise, lib, 0, max_effects=1)
    coul = next(k for k in st.comps if k.cand.name == "coulomb_friction")
    assert coul.p[1] == pytest.approx(math.log(coul.cand.bounds()["v_eps"][0]), abs=1e-12)

    gt = gap_test(data, residuals(data, run), noise[0])
    remainder = gt.T / noise[0].sigma_w2 - gt.n1
    filt, sigs, eps, X, Q, names = sel._axis_design(st, data, run, noise, 0)
    comps = st.on_axis(0)
    X_all = sel._jacobian_axis(st, data, sigs, filt, 0, comps)
    held = sel._held_at_bound(comps, X_all, eps)
    assert held.tolist() == [False, False, False, True]         # log v_eps of the Coulomb friction
    np.testing.assert_array_equal(X, X_all[:, ~held])

    strib = next(k for k in lib if k.name == "stribeck_friction")
    strib.set_from(coul.p)
    eta = {"v_eps": strib.v_eps0, "v_stribeck": true["v_stribeck"]}
    Z = sel._flat_columns(data, sel.measured_signals(data, sigs), filt, 0, lambda sb: strib.screen(sb, eta))

    def dsse(A):
        b = np.linalg.lstsq(A, eps, rcond=None)[0]
        f = A @ b
        return float(2 * eps @ f - f @ f) / noise[0].sigma_w2

    old = dsse(np.column_stack([X_all, Z])) - dsse(X_all)
    new = dsse(np.column_stack([X, Z])) - dsse(X)
    assert old < 0.02 * remainder
    assert new > 0.75 * remainder
