"""The compiled model simulator's buffer path (numpy memory bound to a CasADi FunctionBuffer)
against its reference path (the ordinary call with DM conversion): the same numbers, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpff_opt.diagnosis import effects as ef
from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.diagnosis.data import TrialData
from gpff_opt.diagnosis.fastsim import CompiledSim
from gpff_opt.diagnosis.selection import Component, ModelState


@pytest.fixture(scope="module")
def data_and_model():
    model = sy.test_machine(2)
    P = np.array([[0.03, 0.15], [0.12, 0.05], [0.08, 0.10]])
    # 1000 samples: not a multiple of the 16-sample unrolled block (the padded tail is cut)
    conds = sy.design(model, P, speeds=(0.3,), a_max=15.0, distance=0.012, n_samples=1000)
    return TrialData(sy.measure(model, conds, noise_std=0.0, repeats=1), model), model


def _components(data, scale):
    ctx = ef.library_context(data)
    return [
        Component(ef.Recalibration(0), np.array([0.05, 1.0]), "recalibration"),
        Component(ef.Recalibration(1), np.array([-0.02, -0.5]), "recalibration"),
        Component(ef.ForceConstantRippleCandidate(0, ctx), np.array([0.02 * scale, -0.01, math.log(0.03)])),
        Component(ef.StribeckCandidate(0, ctx), np.array([0.3, 0.2 * scale, math.log(0.004), math.log(0.03)])),
        Component(ef.FlexibleModeCandidate(1, ctx), np.array([0.1 * scale, math.log(350.0), math.log(0.05)])),
        Component(ef.CrossAxisCouplingCandidate(0, 1), np.array([0.05])),
    ]


def _simulate(model, comps, data, use_buffer, monkeypatch):
    monkeypatch.setattr(CompiledSim, "use_buffer", use_buffer)
    run = ModelState(model, comps).simulate(data)
    return [e.copy() for e in run.e], [u.copy() for u in run.u]


def test_buffer_path_equals_the_ordinary_call(data_and_model, monkeypatch):
    data, model = data_and_model
    comps = _components(data, 1.0)
    e_ref, u_ref = _simulate(model, comps, data, False, monkeypatch)
    e_buf, u_buf = _simulate(model, comps, data, True, monkeypatch)
    assert any(np.max(np.abs(e)) > 0 for e in e_ref)
    for a, b in zip(e_buf + u_buf, e_ref + u_ref):
        np.testing.assert_array_equal(a, b)


def test_buffer_is_rebound_on_every_call(data_and_model, monkeypatch):
    """The compiled map and its buffer are cached per structure: a second call with other
    parameters must not return the first call's numbers, nor overwrite the arrays it returned."""
    data, model = data_and_model
    monkeypatch.setattr(CompiledSim, "use_buffer", True)
    comps1 = _components(data, 1.0)
    state1 = ModelState(model, comps1)
    run1 = state1.simulate(data)
    e1 = [e.copy() for e in run1.e]
    # the same structure (same candidate objects) with other parameters: the cached map is reused
    comps2 = [Component(c.cand, c.p * np.r_[1.2, np.ones(c.p.size - 1)], c.status)
              if c.cand.name == "force_constant_ripple" else c for c in comps1]
    run2 = ModelState(model, comps2).simulate(data)
    for a, b in zip(run1.e, e1):
        np.testing.assert_array_equal(a, b)
    monkeypatch.setattr(CompiledSim, "use_buffer", False)
    ref2 = ModelState(model, comps2).simulate(data)
    for a, b, c in zip(run2.e, ref2.e, e1):
        np.testing.assert_array_equal(a, b)
        assert np.max(np.abs(a - c)) > 0
