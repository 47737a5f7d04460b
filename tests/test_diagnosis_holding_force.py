"""A ripple on a machine whose integrator holds an offset force is one effect, not two.

The force-constant ripple modulates the whole amplifier force, including the static force the
integral action holds against an offset (invisible at rest).  That part is a position-periodic
static force with the ripple's pitch and phase; the diagnosis reports it on the ripple as its
``holding_force`` instead of naming a second effect (cogging).  Machines from the independent
family (its own integrator and PI-lead / PID controllers, no library code); the reference is
the machine's offset force: the amplifier holds −F_offset.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import independent_family as fam  # noqa: E402

from gpff_opt.diagnosis import diagnose  # noqa: E402


@pytest.mark.parametrize("seed", [8104, 8109])
def test_ripple_on_the_held_offset_force_is_one_effect(tmp_path, seed):
    c = fam.make_case({"family": "independent", "kind": "single", "effects": ["force_constant_ripple"],
                       "n_axes": 1, "seed": seed, "quick": True, "signatures": False})
    mach = c["machine"]
    assert mach.controller["integral"] and abs(mach.offset_force) > 0.1
    paths = fam.write_case(c, tmp_path)
    d = diagnose(paths["model"], paths["trials"])
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    (rip,) = d.effects
    true = mach.effects["force_constant_ripple"]
    assert rip["parameters"]["pitch"] == pytest.approx(true["pitch"], rel=1e-3)
    assert rip["parameters"]["amplitude"] == pytest.approx(true["amplitude"], rel=0.01)
    assert rip["parameters"]["holding_force"] == pytest.approx(-mach.offset_force, rel=0.1)
