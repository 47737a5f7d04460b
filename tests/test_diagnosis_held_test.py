"""The ripple's held force f_h is a nested parameter, tested on the final model.

The force-constant ripple acts on the amplifier force plus a static force f_h the amplifier holds
(:class:`~gpff_opt.diagnosis.effects.ForceConstantRippleCandidate`).  The selection fits the
ripple with f_h pinned at 0 (three parameters); f_h is freed only where that lowers the whitened
SSE of the final model significantly (:func:`~gpff_opt.diagnosis.selection.held_force_test`).
Free from the first step, f_h was one more direction for what the model still lacked:
independent machine 600231 (ripple and a 0.49-sample delay, PI-lead holding a 0.10 N offset
force) lost its delay and then its ripple (unstable across speeds).

References: the independent family's machines (their own integrator, controllers and effect
laws, no library code) with their true pitch, delay and offset force.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats



def test_ripple_beside_a_delay_on_a_held_offset(diagnosed_independent_case):
    # 600231: ripple 2.70 %, pitch 23.51 mm, a 0.49-sample delay, PI-lead holding a 0.10 N offset
    # force, whose trace is 0.09 % of the gap the selection starts from.  With f_h free from the
    # first step the delay was never selected and the ripple was rejected as unstable across
    # speeds (main 474b203: nothing found).  Measured on d46d4cb: amplitude 2.60 %, delay 0.473
    # samples, f_h −0.093 N; held to the 10 % for parameters, the pitch to 1 %
    mach, d = diagnosed_independent_case(600231)
    assert d.verdict == "explained"
    assert sorted(e["name"] for e in d.effects) == ["force_constant_ripple", "time_delay"]
    found = {e["name"]: e["parameters"] for e in d.effects}
    rip, true = found["force_constant_ripple"], mach.effects["force_constant_ripple"]
    assert rip["pitch"] == pytest.approx(true["pitch"], rel=0.01)
    assert rip["amplitude"] == pytest.approx(true["amplitude"], rel=0.1)
    assert found["time_delay"]["delay_samples"] == pytest.approx(mach.delay - mach.delay_nom, rel=0.1)
    # the held force is significant on the final model: the amplifier holds −F_offset
    assert mach.offset_force > 0.05
    assert rip["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)


def _pinned_ripple_and_cogging(case, cog_pitch_factor: float):
    """The state of a selection that named the pinned ripple and then a cogging term (started at
    ``cog_pitch_factor`` × the ripple's pitch) on the machine of ``case``, and a Coulomb friction
    where it has one, all started at the machine's values and fitted by Gauss–Newton."""
    from gpff_opt.diagnosis import selection as sel
    from gpff_opt.diagnosis.effects import default_library, library_context

    data, noise = case.data, case.noise
    effects = case.case["machine"].effects
    lib = {c.key: c for c in default_library(data, library_context(data, noise=noise))}
    rip, cog = lib["force_constant_ripple[0]"], lib["cogging[0]"]
    rip.fit_held_force = False
    true = effects["force_constant_ripple"]
    A, phi, pitch = true["amplitude"], true["phase"], true["pitch"]
    comps = list(case.state.comps)
    if "coulomb_friction" in effects:
        tc = effects["coulomb_friction"]
        comps.append(sel.Component(lib["coulomb_friction[0]"], np.array([tc["level"], math.log(tc["v_eps"])]),
                                   "accepted"))
    comps += [sel.Component(rip, np.array([A * math.cos(phi), A * math.sin(phi), 0.0, math.log(pitch)]), "accepted"),
              sel.Component(cog, np.array([1e-3, 1e-3, math.log(cog_pitch_factor * pitch)]), "accepted")]
    st, _, _ = sel.gauss_newton(sel.ModelState(case.state.base, comps), data, noise)
    return st, next(c for c in st.comps if c.cand is rip), next(c for c in st.comps if c.cand is cog)


def test_a_cogging_term_beside_the_pinned_ripple_is_its_held_force(recalibrated_independent_case):
    # 600221: Coulomb friction and a 3.2 % ripple (25.3 mm), PI-lead holding a 0.91 N offset force.
    # With f_h pinned, a cogging term started near the ripple's pitch (the selection's was at
    # 28 mm) takes up the held part −A sin(θ + φ)·f_h and is bent off to 33 mm by what else it
    # absorbs.  The model with f_h free and without it fits far better: the cogging term is the
    # held force (the diagnosis named it as a second effect before), f_h is −F_offset (measured
    # −0.82 N), and the ripple has the machine's pitch
    from gpff_opt.diagnosis import selection as sel

    case = recalibrated_independent_case(600221)
    mach = case.case["machine"]
    true = mach.effects["force_constant_ripple"]
    st, e_rip, e_cog = _pinned_ripple_and_cogging(case, 1.1)
    # the size of what the cogging term took up is the held part's, A·F_offset
    assert math.hypot(*e_cog.p[:2]) / math.hypot(*e_rip.p[:2]) == pytest.approx(mach.offset_force, rel=0.1)
    rep, rec = sel.held_force_replaces(st, case.data, case.noise, e_rip, e_cog, alpha=0.01)
    assert rec["threshold"] == pytest.approx(float(stats.chi2.ppf(0.99, 2)), rel=1e-12)
    assert rec["statistic"] < 0.0          # without the cogging term and with f_h, a smaller SSE
    assert rep is not None and e_rip.cand.fit_held_force
    new_state = rep[0]
    assert sorted(c.cand.key for c in new_state.comps if c.status != "recalibration") == \
        ["coulomb_friction[0]", "force_constant_ripple[0]"]
    p_rip = next(c for c in new_state.comps if c.cand is e_rip.cand).p
    assert p_rip[2] == pytest.approx(rec["holding_force"], rel=1e-12)
    assert p_rip[2] == pytest.approx(-mach.offset_force, rel=0.1)
    assert math.exp(p_rip[3]) == pytest.approx(true["pitch"], rel=0.01)


def test_a_cogging_term_that_fits_better_than_the_held_force_stays(recalibrated_independent_case):
    # 600110: ripple 1.8 %, PI-lead holding a 0.54 N offset force, a cogging term at the ripple's
    # pitch beside the pinned ripple.  Dropping it for f_h raises the whitened SSE by 139 σ_w²
    # (statistic 62 against χ²₂ 9.2): it stays, f_h stays pinned, and the withheld check decides
    # (the diagnosis rejects it there: it does not shrink the gap on withheld positions)
    from gpff_opt.diagnosis import selection as sel

    case = recalibrated_independent_case(600110)
    st, e_rip, e_cog = _pinned_ripple_and_cogging(case, 1.0)
    rep, rec = sel.held_force_replaces(st, case.data, case.noise, e_rip, e_cog, alpha=0.01)
    assert rep is None and not e_rip.cand.fit_held_force
    assert rec["statistic"] > rec["threshold"]
    assert rec["dsse"] > 0.0


def test_a_genuine_cogging_force_beside_a_ripple_is_kept(diagnosed_own_case):
    # own-family pair 100243: a cogging force (0.28 N, 20.5 mm) beside a 4.1 % ripple of nearly
    # the same pitch (21.0 mm) on a machine that holds no force: the held force cannot take the
    # cogging's place (its pitch differs and its size is not the ripple's times any force), so
    # both are named, with the cogging's amplitude and pitch within 5 % and 1 %
    truth, d = diagnosed_own_case(100243)
    assert sorted(e["name"] for e in d.effects) == ["cogging", "force_constant_ripple"]
    assert not any("held force" in (r["reason"] or "") for r in d.rejected)
    true = {e["name"]: e["parameters"] for e in truth.to_dict()["effects"]}
    found = {e["name"]: e["parameters"] for e in d.effects}
    assert found["cogging"]["amplitude"] == pytest.approx(true["cogging"]["amplitude"], rel=0.05)
    assert found["cogging"]["pitch"] == pytest.approx(true["cogging"]["pitch"], rel=0.01)
    assert found["force_constant_ripple"]["pitch"] == pytest.approx(true["force_constant_ripple"]["pitch"], rel=0.01)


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
    # not fitted: no interval, and no row in the correlation matrix (which has a unit diagonal)
    assert rip["ci"]["holding_force"] is None and rip["ci_joint"]["holding_force"] is None
    assert rip["correlation"]["parameters"] == ["b_sin", "b_cos", "log_pitch"]
    corr = np.array(rip["correlation"]["matrix"])
    assert corr.shape == (3, 3)
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    # the joint interval over the 3 fitted parameters: × √χ²₃(0.95)/1.96
    f3 = math.sqrt(stats.chi2.ppf(0.95, 3)) / stats.norm.ppf(0.975)
    assert rip["ci_joint"]["pitch"] == pytest.approx(rip["ci"]["pitch"] * f3, rel=1e-9)
