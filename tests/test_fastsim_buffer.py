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
        Component(ef.ForceConstantRippleCandidate(0, ctx), np.array([0.02 * scale, -0.01, 0.2, math.log(0.03)])),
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


def test_one_pass_whitening_equals_w_then_the_ar_filter():
    """The prewhitening as one cascade (W's sections, then A factored into sections) against the
    two filters applied one after the other with scipy (sosfilt, then lfilter of the FIR A)."""
    from scipy import signal

    from gpff_opt.diagnosis.residual import estimate_noise, whiten, whitening_sos

    model = sy.test_machine(1)
    P = np.array([[0.03], [0.12], [0.08]])
    conds = sy.design(model, P, speeds=(0.3, 0.15), a_max=15.0, distance=0.012, n_samples=2000)
    data = TrialData(sy.measure(model, conds, noise_std=2e-8, repeats=2, seed=3), model)
    nz = estimate_noise(data, model)[0]
    assert nz.whitener.size > 2                   # a real AR filter, not the identity
    x = np.random.default_rng(0).standard_normal((2000, 5))
    ref = signal.lfilter(nz.whitener, [1.0], signal.sosfilt(nz.w_sos, x, axis=0), axis=0)
    np.testing.assert_allclose(whiten(x, nz), ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    np.testing.assert_allclose(whiten(x.T, nz, axis=-1), ref.T, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    # A = 1: W alone
    np.testing.assert_array_equal(whitening_sos(nz.w_sos, np.ones(1)), nz.w_sos)


def test_filters_apply_equals_the_filters_one_after_the_other():
    """Filters.apply (one cascade, the steady-state start added as a whitened step) against
    S·G_F started in its steady state, then W, then the FIR A, each applied with scipy."""
    from scipy import signal

    from gpff_opt.diagnosis.residual import estimate_noise

    model = sy.test_machine(1)
    P = np.array([[0.03], [0.12], [0.08]])
    conds = sy.design(model, P, speeds=(0.3, 0.15), a_max=15.0, distance=0.012, n_samples=2000)
    data = TrialData(sy.measure(model, conds, noise_std=2e-8, repeats=2, seed=3), model)
    nz = estimate_noise(data, model)
    state = ModelState(model, [Component(ef.Recalibration(0), np.zeros(2), "recalibration")])
    filt = state.filters(nz)
    rng = np.random.default_rng(1)
    N, nb, k = 2000, 3, 2
    cols = rng.standard_normal((N, nb, k)).cumsum(axis=0) + 5.0      # a large value at k = 0
    w = rng.uniform(0.5, 2.0, nb)
    # this loop has integral action (H(1) = 0); a loop without it holds a static error H(1)·w(0):
    # exercised with a nonzero H(1) (apply's algebra does not depend on where it comes from)
    filt.dc[0] = 0.37
    got = filt.apply(cols, 0, w)
    ref = np.empty((nb, N, k))
    for b in range(nb):
        for j in range(k):
            c = cols[:, b, j]
            y = signal.sosfilt(filt.sos[0], c - c[0]) + filt.dc[0] * c[0]
            y = signal.lfilter(nz[0].whitener, [1.0], signal.sosfilt(nz[0].w_sos, y))
            ref[b, :, j] = np.sqrt(w[b]) * y
    ref = ref.reshape(nb * N, k)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))
