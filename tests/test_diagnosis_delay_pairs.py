"""A computational time delay next to a second effect, on a loop without integral action.

Two causes made such pairs end "unexplained" with nothing named (issue #10):

* the compiled time-delay candidate started its input buffer empty, so at rest the amplifier
  held no force: next to a static force (cogging, a cable) a PD loop had no equilibrium, the
  simulated trials started with a large transient and the delay's nonlinear fit "did not
  improve on the current model";
* the candidate replaced the axis' own computational delay instead of adding to it, so on a
  model file with a delay the fitted τ was the total delay, not the extra one.

References: the axis' own (exact, buffer-in-the-plant-step) delay of the simulator for integer
delays, the TrialSimulator with the plant effect classes, and machines of the independent
family (``benchmarks/independent_family.py``: continuous-time plant, delay applied exactly in
continuous time, its own PD design; no library code).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import independent_family as fam  # noqa: E402

from gpff_opt.diagnosis import diagnose  # noqa: E402
from gpff_opt.diagnosis import effects as ef  # noqa: E402
from gpff_opt.diagnosis import synthetic as sy  # noqa: E402
from gpff_opt.diagnosis.data import TrialData  # noqa: E402
from gpff_opt.diagnosis.model import load_model  # noqa: E402
from gpff_opt.diagnosis.residual import run_model  # noqa: E402
from gpff_opt.diagnosis.selection import Component, ModelState  # noqa: E402

TS = 1e-4


def _pd_model(tmp_path: Path, delay: float):
    """A ZOH mass–damper (2 kg, 5 N·s/m) with the family's PD design (no integral action) and a
    computational delay of ``delay`` samples, written as a model file."""
    ctrl = fam.design_controller("pd", 2.0, 5.0, 80.0, TS)
    assert not ctrl["integral"]
    doc = {"format": "gpff-model", "version": 2, "name": f"pd-delay-{delay}", "Ts": TS,
           "axes": [{"plant": {"type": "mass-damper", "mass": 2.0, "damping": 5.0, "gain": 1.0,
                               "discretisation": "zoh"},
                     "delay_samples": float(delay),
                     "controller": {"num": [float(v) for v in ctrl["num"]], "den": [float(v) for v in ctrl["den"]]},
                     "effects": []}]}
    path = tmp_path / f"model-{delay}.json"
    path.write_text(json.dumps(doc))
    return load_model(path)


def _trials(model):
    P = np.array([[0.02], [0.05], [0.09]])
    conds = sy.design(model, P, speeds=(0.2,), a_max=8.0, distance=0.012, n_samples=2600)
    return TrialData(sy.measure(model, conds, noise_std=0.0, repeats=1), model)


def _static_forces(ctx):
    """Cogging and a cable force: the machine rests with a static error and u0 ≠ 0."""
    return [Component(ef.CoggingCandidate(0, ctx), np.array([0.6, -0.4, math.log(0.017)])),
            Component(ef.CableSlabCandidate(0, ctx), np.array([60.0, 200.0, 0.3]))]


@pytest.mark.parametrize("own, extra", [(0.0, 1.0), (1.0, 1.0), (1.0, 2.0)])
def test_delay_candidate_adds_to_the_axis_delay_next_to_static_forces(tmp_path, own, extra):
    """Model with delay ``own`` + the candidate τ = ``extra`` ≡ the model with delay own + extra
    (integer delays: both exact), both with static forces, started at their rest."""
    base = _pd_model(tmp_path, own)
    ref_model = _pd_model(tmp_path, own + extra)
    data = _trials(base)
    ctx = ef.library_context(data)
    comps = _static_forces(ctx)
    st = ModelState(base, comps + [Component(ef.TimeDelayCandidate(0, ctx), np.array([math.log(extra)]))])
    got = st.simulate(data)
    ref = ModelState(ref_model, _static_forces(ef.library_context(_trials(ref_model)))).simulate(data)
    for b in ref.e:
        assert np.max(np.abs(b)) > 1e-6                      # the trials move and rest off zero
    _assert_same_trials(st, got, ref, data)


def _assert_same_trials(st, got, ref, data):
    """``got`` (the compiled model of ``st``) equals ``ref`` to 1e-9 in error and input, and so does
    the same model built from the plant effect classes (TrialSimulator with InputDelay)."""
    for a, b in zip(got.e + got.u, ref.e + ref.u):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))
    slow = run_model(st.build(), data)
    for a, b in zip(got.e, slow.e):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))


def _ripple(ctx):
    """A 4 % force-constant ripple: a gain term, which scales the force the amplifier produces."""
    return [Component(ef.ForceConstantRippleCandidate(0, ctx), np.array([0.03, -0.025, 0.0, math.log(0.021)]))]


@pytest.mark.parametrize("own, extra", [(0.0, 1.0), (1.0, 2.0)])
def test_ripple_acts_on_the_force_after_the_candidate_delay(tmp_path, own, extra):
    """The ripple scales the amplifier's delayed force: model delay ``own`` + candidate τ + ripple
    ≡ the model with delay own + τ and the same ripple (the axis' own delay applies gain terms to
    the delayed input).  Before, the ripple scaled the input before the candidate's extra delay."""
    base = _pd_model(tmp_path, own)
    ref_model = _pd_model(tmp_path, own + extra)
    data = _trials(base)
    ctx = ef.library_context(data)
    comps = _static_forces(ctx) + _ripple(ctx)
    st = ModelState(base, comps + [Component(ef.TimeDelayCandidate(0, ctx), np.array([math.log(extra)]))])
    got = st.simulate(data)
    ctx_ref = ef.library_context(_trials(ref_model))
    ref = ModelState(ref_model, _static_forces(ctx_ref) + _ripple(ctx_ref)).simulate(data)
    # the ripple matters: without it the trials differ by far more than the tolerance
    plain = ModelState(ref_model, _static_forces(ctx_ref)).simulate(data)
    for b, c in zip(ref.e, plain.e):
        assert np.max(np.abs(b - c)) > 1e-3 * np.max(np.abs(b))
    _assert_same_trials(st, got, ref, data)


@pytest.mark.parametrize("spec_effects, seed", [(["cogging", "time_delay"], 9102)])
def test_delay_pair_on_a_pd_stage_with_its_own_delay_is_diagnosed(tmp_path, spec_effects, seed):
    """Independent machine: PD loop (no integral action), a model file with a 1.18-sample delay,
    the machine 1.2 samples later still, and a cogging force — both named, parameters close."""
    c = fam.make_case({"family": "independent", "kind": "pair", "effects": spec_effects, "n_axes": 1,
                       "seed": seed, "quick": True, "signatures": False})
    mach = c["machine"]
    assert not mach.controller["integral"] and mach.delay_nom > 0.5
    paths = fam.write_case(c, tmp_path)
    d = diagnose(paths["model"], paths["trials"])
    assert d.verdict == "explained"
    found = {e["name"]: e for e in d.effects}
    assert set(found) == set(spec_effects)
    true_cog = mach.effects["cogging"]
    assert found["cogging"]["parameters"]["pitch"] == pytest.approx(true_cog["pitch"], rel=1e-2)
    assert found["cogging"]["parameters"]["amplitude"] == pytest.approx(true_cog["amplitude"], rel=5e-2)
    # the extra delay over the model file's own (the machine's delay − the believed one)
    extra = mach.delay - mach.delay_nom
    assert found["time_delay"]["parameters"]["delay_samples"] == pytest.approx(extra, rel=5e-2)


# 600231 (a 0.49-sample delay beside a large ripple on a held offset force, whose trace the
# delay explains): tests/test_diagnosis_held_test.py::test_ripple_beside_a_delay_on_a_held_offset


def test_two_input_delays_on_one_axis_are_a_named_error():
    from gpff_opt.errors import InputError
    from gpff_opt.plant.effects import EffectTerms

    one = EffectTerms(gain=0.1, input_weight=0.25, input_past=2.0)
    k_u, F = (one + EffectTerms(force=0.5)).actuator(3.0)
    # amplifier 3·(1 + 0.1) on 0.25·u + 2: k_u = 0.825, F = 0.5 − 3.3·2
    assert k_u == pytest.approx(3.0 * 1.1 * 0.25) and F == pytest.approx(0.5 - 3.0 * 1.1 * 2.0)
    with pytest.raises(InputError, match="at most one input delay"):
        one + EffectTerms(input_weight=0.0, input_past=1.0)
