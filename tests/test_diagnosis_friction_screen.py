"""Sharp friction on independent machines at 2–3 kHz: named by the forward selection, parameters right.

A sharp friction (tanh(v/v_ε), v_ε = 0.1–0.2 mm/s) changes the motion it is a function of:
near v = 0 it acts as a damping F_c/v_ε (17 000 N·s/m on 600130) far above the controller's,
and the machine sticks.  Screened on the nominal model's friction-free velocity, the Coulomb
column explained 28 % of the gap on 600130 at a v_ε 130 × too smooth; the fit started from it
(and from the recalibrated damping, which had taken up the friction: +16 N·s/m against the
machine's +0.6) ended in a local minimum at 10⁵ × the noise, and the case was "unexplained".
The selection now screens frictions with the measured motion, starts their fit from the
screen's joint step, and ends a fit of a friction with the simulation's own Jacobian.

The machines are the independent family's (``benchmarks/independent_family.py``: its own
integrator, controllers and friction law, no library code); every reference is the machine's
own parameters.
"""

from __future__ import annotations


import pytest


def test_sharp_coulomb_at_2_7_khz_with_a_pid_loop_is_named_coulomb(diagnosed_independent_case):
    # 600130: 2.7 kHz, PID, one-sample delay, F_c = 2.52 N with tanh(v/1.46e-4) (before: "unexplained",
    # Coulomb rejected as "the nonlinear fit does not improve on the current model")
    mach, d = diagnosed_independent_case(600130)
    true = mach.effects["coulomb_friction"]
    assert 1.0 / mach.Ts < 3000 and true["v_eps"] < 2e-4
    assert d.verdict == "explained", d.verdict_text
    assert [e["name"] for e in d.effects] == ["coulomb_friction"], (d.verdict_text, d.rejected)
    got = d.effects[0]["parameters"]
    assert got["level"] == pytest.approx(true["level"], rel=0.01)
    assert got["v_eps"] == pytest.approx(true["v_eps"], rel=0.05)


def test_sharp_coulomb_beside_a_ripple_is_named_with_it(diagnosed_independent_case):
    # 600201: force-constant ripple 3.2 % (pitch 79 mm) + Coulomb 1.69 N, tanh(v/1.21e-4)
    # (before: "unexplained", nothing named)
    mach, d = diagnosed_independent_case(600201)
    assert sorted(e["name"] for e in d.effects) == ["coulomb_friction", "force_constant_ripple"], \
        (d.verdict_text, d.rejected)
    by = {e["name"]: e["parameters"] for e in d.effects}
    cf, rip = mach.effects["coulomb_friction"], mach.effects["force_constant_ripple"]
    assert by["coulomb_friction"]["level"] == pytest.approx(cf["level"], rel=0.01)
    assert by["force_constant_ripple"]["pitch"] == pytest.approx(rip["pitch"], rel=0.01)
    assert by["force_constant_ripple"]["amplitude"] == pytest.approx(rip["amplitude"], rel=0.02)


def test_stribeck_single_is_named_stribeck_with_its_peak(diagnosed_independent_case):
    # 600139: Stribeck F_c = 0.94 N, F_s = 2.75 N, v_s = 2.5 mm/s (before: "unexplained")
    mach, d = diagnosed_independent_case(600139)
    assert [e["name"] for e in d.effects] == ["stribeck_friction"], (d.verdict_text, d.rejected)
    got, true = d.effects[0]["parameters"], mach.effects["stribeck_friction"]
    assert got["coulomb"] == pytest.approx(true["coulomb"], rel=0.02)
    assert got["static"] == pytest.approx(true["static"], rel=0.02)
    assert got["v_stribeck"] == pytest.approx(true["v_stribeck"], rel=0.05)


def test_the_cause_a_sticking_machine_is_described_by_its_measured_motion(recalibrated_independent_case):
    """600130, the first step of the selection: the Coulomb column of the recalibrated model's
    friction-free velocity explains under half of the gap; the same column of the measured
    velocity (y = r − e_measured, checked against numpy) explains ≥ 99.9 % of it, at a v_ε within
    15 % of the machine's."""
    import numpy as np

    from gpff_opt.diagnosis import selection as sel
    from gpff_opt.diagnosis.effects import CoulombCandidate, library_context
    from gpff_opt.diagnosis.residual import gap_test, residuals

    case = recalibrated_independent_case(600130)
    c, data, noise, st, run = case.case, case.data, case.noise, case.state, case.run
    filt, sigs, eps, X, Q, names = sel._axis_design(st, data, run, noise, 0)
    ms = sel.measured_signals(data, sigs)
    b = data.batches[0]
    np.testing.assert_array_equal(ms[0][0].y, b.r[:, :, 0] - b.e[:, :, 0])
    np.testing.assert_allclose(ms[0][0].vl[2:], np.diff(ms[0][0].y, axis=0)[:-1] / data.Ts, rtol=1e-12, atol=1e-15)
    gt = gap_test(data, residuals(data, run), noise[0])
    excess = gt.T / noise[0].sigma_w2 - gt.n1
    coul = CoulombCandidate(0, library_context(data, noise=noise))
    coul.changes_own_motion = False          # the screen of the model's motion (before)
    before = sel.screen(coul, data, sigs, filt, eps, X, Q, noise[0], names)
    coul.changes_own_motion = True
    after = sel.screen(coul, data, sigs, filt, eps, X, Q, noise[0], names)
    assert before.dsse < 0.5 * excess
    assert after.dsse > 0.999 * excess
    assert after.eta["v_eps"] == pytest.approx(c["machine"].effects["coulomb_friction"]["v_eps"], rel=0.15)
