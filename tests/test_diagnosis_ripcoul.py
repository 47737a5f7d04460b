"""Ripple + Coulomb friction pairs on independent machines: exactly the two effects, nothing more.

At a few hundred σ of visibility the two effects leave a remainder of ~1e-5 of the gap (the
model's own approximations: a sharp friction held over a sample, before the fit simulator
integrated it along the sample).  A third term that took up part of it (a cable slab in 600203, the
ripple's own term on the held offset force in 600225) must not be named.  A small true effect of a pair (ripple at 19 σ beside Coulomb friction at 48 σ)
stays.  Machines from the independent family (its own integrator, controllers and effect laws, no
library code); the references are the machine's own parameters (and its offset force, which the
integral action holds: the ripple acts on it, reported as the ripple's ``holding_force``).
"""

from __future__ import annotations

import pytest


def _check_params(mach, d):
    by = {e["name"]: e for e in d.effects}
    cf, rip = mach.effects["coulomb_friction"], mach.effects["force_constant_ripple"]
    assert by["coulomb_friction"]["parameters"]["level"] == pytest.approx(cf["level"], rel=0.01)
    assert by["force_constant_ripple"]["parameters"]["pitch"] == pytest.approx(rip["pitch"], rel=0.01)
    assert by["force_constant_ripple"]["parameters"]["amplitude"] == pytest.approx(rip["amplitude"], rel=0.02)


def test_no_third_effect_for_the_remainder_of_a_strong_pair(diagnosed_independent_case):
    # 600203: ripple 2.2 % and Coulomb 3.2 N at 330 / 400 σ, PI-lead, 0.55-sample delay, a 2.65 N
    # offset force held by the integrator; a cable slab took up 5e-6 of the gap (0.5 σ RMS)
    mach, d = diagnosed_independent_case(600203)
    assert sorted(e["name"] for e in d.effects) == ["coulomb_friction", "force_constant_ripple"]
    _check_params(mach, d)
    (rip,) = [e for e in d.effects if e["name"] == "force_constant_ripple"]
    assert rip["parameters"]["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)
    # a cable slab tried on the way is rejected with its reason (a trace, or no shrink of the gap
    # on withheld positions), never named
    assert all(r["reason"] for r in d.rejected if r["name"] == "cable_slab")


def test_small_true_effect_of_a_pair_stays(diagnosed_independent_case):
    # 600221: Coulomb friction at 48 σ and a ripple at 19 σ
    mach, d = diagnosed_independent_case(600221)
    assert sorted(e["name"] for e in d.effects) == ["coulomb_friction", "force_constant_ripple"]
    _check_params(mach, d)


def test_ripple_on_the_held_offset_is_merged_where_the_machine_moved(diagnosed_independent_case):
    # 600225: Coulomb 0.33 N + ripple 2.6 % (pitch 50.2 mm), PI-lead, a −0.102 N offset force held
    # by the integrator.  The ripple on that held force was fitted as a cogging term at 47.2 mm
    # (phase 0.9 rad away at x = 0, 0.1 rad at the middle of the positions) and named as a third
    # effect; the same machine without the offset force gives the pair alone
    mach, d = diagnosed_independent_case(600225)
    assert sorted(e["name"] for e in d.effects) == ["coulomb_friction", "force_constant_ripple"]
    _check_params(mach, d)
    (rip,) = [e for e in d.effects if e["name"] == "force_constant_ripple"]
    assert rip["parameters"]["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)
