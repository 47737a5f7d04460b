"""FlexibleMode against the continuous two-mass plant it stands for (issue #10).

Reference, written here with numpy/scipy only: the axis m1 and a second body m2 on a spring k and
damper c, m1 ẍ = F − d ẋ − k (x − q) − c (ẋ − q̇), m2 q̈ = k (x − q) + c (ẋ − q̇), sampled exactly
under the amplifier's zero-order hold (``scipy.signal.cont2discrete``), in a plain-numpy PD loop.
The library's model of it: a "zoh" AxisPlant of mass m1 with the effect FlexibleMode(m2, f, ζ),
run by TrialSimulator.  Compared at ωTs = 0.1, 0.4 and 0.75 (the independent benchmark family
draws its modes at 0.19–0.75):

* the frequency response G = y/u of the plant, measured from a periodic multisine in the closed
  loop, against C (zI − Φ)⁻¹ Γ of the reference;
* the error of a smooth (minimum-jerk) move under the PD loop, against the reference loop's: far
  below the mode, where its signature is tiny (its compliance) and a one-sample lag of the
  reaction's large inertial part m2·ẍ swamps it.

Each error is relative to the mode's own contribution (reference minus the rigid body of mass
m1 + m2).  The tolerance 0.25·(ωTs)² is that of a second-order-accurate sampling (the axis' path
inside a sample taken as a parabola, the reaction applied as its mean): the discretisation reaches
0.1 %, 1.7 %, 5.9 % (frequency response, rms over 0.3–3 ω) and 0.08 %, 1.0 %, 3.3 % (slow move),
while the semi-implicit Euler with its reaction one sample late that FlexibleMode used before
missed by 5 %, 24 %, 58 % and 23 %, 410 %, 1450 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from gpff_opt.plant.axis import AxisPlant
from gpff_opt.plant.lti import DiscreteTF
from gpff_opt.plant.machine_effects import FlexibleMode
from gpff_opt.plant.simulator import TrialSimulator

FS = 10_000.0
TS = 1.0 / FS
M1, M2, D, ZETA = 2.0, 0.2, 8.0, 0.05
# PD designed for the rigid body m1 + m2: crossover 100 Hz, C = kp + kd·(1 − q⁻¹)/Ts
WC = 2 * math.pi * 100.0
KP, KD = (M1 + M2) * WC**2 / 3.0, (M1 + M2) * WC
PD_NUM, PD_DEN = [KP + KD / TS, -KD / TS], [1.0]


def _two_mass(w: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (Φ, Γ) of the continuous two-mass plant, state [x, ẋ, q, q̇], force on m1."""
    k, c = M2 * w * w, 2 * ZETA * w * M2
    A = np.array([[0, 1, 0, 0], [-k / M1, -(D + c) / M1, k / M1, c / M1], [0, 0, 0, 1], [k / M2, c / M2, -k / M2, -c / M2]])
    B = np.array([[0.0], [1 / M1], [0], [0]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), TS, method="zoh")
    return Ad, Bd[:, 0]


def _rigid() -> tuple[np.ndarray, np.ndarray]:
    A = np.array([[0.0, 1.0], [0.0, -D / (M1 + M2)]])
    B = np.array([[0.0], [1.0 / (M1 + M2)]])
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), TS, method="zoh")
    return Ad, Bd[:, 0]


def _pd_loop(Ad: np.ndarray, Bd: np.ndarray, r: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plain loop: y(k) = x(t_k), u(k) = f(k) + PD(e)(k), the amplifier holds u(k) on [t_k, t_{k+1})."""
    X = np.zeros(Ad.shape[0])
    e, u = np.zeros_like(r), np.zeros_like(r)
    e_prev = 0.0
    for k in range(r.size):
        e[k] = r[k] - X[0]
        u[k] = f[k] + PD_NUM[0] * e[k] + PD_NUM[1] * e_prev
        e_prev = e[k]
        X = Ad @ X + Bd * u[k]
    return e, u


def _model(w: float, mode: bool = True) -> TrialSimulator:
    eff = [FlexibleMode(M2, w / (2 * math.pi), ZETA)] if mode else []
    ax = AxisPlant(M1 if mode else M1 + M2, D, effects=eff, discretisation="zoh")
    return TrialSimulator([ax], DiscreteTF(PD_NUM, PD_DEN, TS), np.zeros(1), TS)


def _freqresp(Ad: np.ndarray, Bd: np.ndarray, th: np.ndarray) -> np.ndarray:
    n = Ad.shape[0]
    return np.array([np.linalg.solve(np.exp(1j * t) * np.eye(n) - Ad, Bd)[0] for t in th])


@pytest.mark.parametrize("wTs", [0.1, 0.4, 0.75])
def test_frequency_response_of_the_mode_matches_the_continuous_two_mass_plant(wTs):
    w = wTs / TS
    P, periods = 2048, 6
    bins = np.arange(1, P // 2)
    th = 2 * np.pi * bins / P
    sel = bins[(th > 0.3 * wTs) & (th < min(3.0 * wTs, 0.9 * np.pi))]
    rng = np.random.default_rng(7)
    # a periodic multisine on the band (feedforward force, N), zero reference
    spec = np.zeros(P // 2 + 1, complex)
    spec[sel] = np.exp(2j * np.pi * rng.random(sel.size))
    f1 = np.fft.irfft(spec, P)
    f = np.tile(f1 / np.max(np.abs(f1)), periods)
    sim = _model(w).at([0.0], np.zeros((f.size, 1)))
    rec = sim(f)
    y, u = rec.y[-P:, 0], rec.u[-P:, 0]
    G_model = np.fft.rfft(y)[sel] / np.fft.rfft(u)[sel]
    th_sel = 2 * np.pi * sel / P
    G_true = _freqresp(*_two_mass(w), th_sel)
    G_rigid = _freqresp(*_rigid(), th_sel)
    err = np.sqrt(np.sum(np.abs(G_model - G_true) ** 2) / np.sum(np.abs(G_true - G_rigid) ** 2))
    assert err < 0.25 * wTs**2, f"mode response error {err:.4f} at ωTs = {wTs}"


def _move(N: int) -> np.ndarray:
    """A 5 mm minimum-jerk move over 40 ms (m), then rest."""
    t = np.arange(N) * TS
    s = np.clip((t - 0.005) / 0.04, 0.0, 1.0)
    return 5e-3 * (10 * s**3 - 15 * s**4 + 6 * s**5)


@pytest.mark.parametrize("wTs", [0.1, 0.4, 0.75])
def test_pd_loop_error_with_the_mode_matches_the_continuous_two_mass_plant(wTs):
    w = wTs / TS
    N = 1000
    r = _move(N)
    f = np.zeros(N)
    e_true, _ = _pd_loop(*_two_mass(w), r, f)
    e_rigid, _ = _pd_loop(*_rigid(), r, f)
    e_model = _model(w).at([0.0], r[:, None])(f[:, None]).e[:, 0]
    # the reference loop is the library's own rigid loop where it should be (same controller numbers)
    e_lib_rigid = _model(w, mode=False).at([0.0], r[:, None])(f[:, None]).e[:, 0]
    assert np.max(np.abs(e_lib_rigid - e_rigid)) <= 1e-9 * np.max(np.abs(e_rigid))
    err = np.linalg.norm(e_model - e_true) / np.linalg.norm(e_true - e_rigid)
    # a slow move excites the mode far below its resonance, where its signature (5e-5 to 3e-3 of the
    # rigid-body error) is the second body's compliance: 0.08 %, 1.0 %, 3.3 % of it here (the old
    # discretisation: 23 %, 410 %, 1450 %)
    assert err < 0.25 * wTs**2, f"mode response error {err:.4f} at ωTs = {wTs}"


def test_flexible_mode_rests_with_the_axis_and_its_reaction_is_the_second_body_inertia_at_low_frequency():
    """At rest no force; under a constant acceleration the mean reaction is m2·a (the body follows
    rigidly once its transient has died out: q̈ → ẍ)."""
    from gpff_opt.plant.effects import NUMPY_OPS, StepContext

    eff = FlexibleMode(M2, 300.0, 0.2)
    acc = 3.0
    t = np.arange(4000) * TS
    y = 0.5 * acc * t**2
    ctx = lambda yk, st, vk=0.0: StepContext(axis=0, x=[yk], v=[vk], a=[0.0], u=[0.0], x0=[0.0], state=st,  # noqa: E731
                                             Ts=TS, ops=NUMPY_OPS)
    st = list(eff.rest_state(0, [0.0], [0.0], [0.0]))
    assert eff.terms(ctx(0.0, st)).force == 0.0
    F, y_prev = [], 0.0
    v_prev = 0.0
    for yk in y:                          # a "delta" plant: its velocity is δy
        tm = eff.terms(ctx(y_prev, st, v_prev))
        v = (yk - y_prev) / TS
        F.append(tm.force + tm.damping * v)
        st = list(eff.next_state(ctx(y_prev, st, v_prev), ctx(yk, st, v)))
        y_prev, v_prev = yk, v
    np.testing.assert_allclose(F[-1], M2 * acc, rtol=1e-9)
