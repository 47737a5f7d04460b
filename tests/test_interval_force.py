"""Sharp friction integrated along the sample on "zoh" and "tf" plants (issue #10).

Reference: the continuous machine m ẍ + d ẋ = u(t − τ) − g(ẋ) under a ZOH amplifier, closed
through a discrete PD controller, integrated interval by interval with scipy ``solve_ivp``
(Radau, rtol 1e-11) — written here in plain numpy/scipy, sharing no code with the simulator.
The friction's interval means are checked against ``scipy.integrate.quad``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.signal import cont2discrete

from gpff_opt.plant import AxisPlant, CoulombFriction
from gpff_opt.plant.effects import CASADI_OPS, stribeck_path_mean, tanh_path_mean
from gpff_opt.plant.lti import DiscreteTF
from gpff_opt.plant.machine_effects import StribeckFriction
from gpff_opt.plant.simulator import TrialSimulator


# ------------------------------------------------------------------ the means along a path
def _quad_mean(g, v0, v1):
    pts = [0.0] if min(v0, v1) < 0.0 < max(v0, v1) else None
    val = quad(g, v0, v1, points=pts, epsabs=1e-15, epsrel=1e-13, limit=400)[0]
    return val / (v1 - v0)


PATHS = [(1e-3, -2e-3), (2.0, -1.0), (-5e-4, 4e-4), (1e-5, 3e-5), (0.3, 0.30001), (-2e-4, -1e-4), (0.0, 1e-3)]


@pytest.mark.parametrize("v0,v1", PATHS)
def test_tanh_path_mean_matches_quadrature(v0, v1):
    ve = 1.5e-4
    ref = _quad_mean(lambda v: np.tanh(v / ve), v0, v1)
    assert tanh_path_mean(v0, v1, ve) == pytest.approx(ref, abs=1e-12)


def test_tanh_path_mean_limit_is_tanh():
    ve = 1.5e-4
    for v in (0.0, 1e-4, -3e-4, 0.7):
        for dv in (0.0, 1e-13, -1e-11):
            assert tanh_path_mean(v, v + dv, ve) == pytest.approx(np.tanh((v + 0.5 * dv) / ve), abs=1e-9)


@pytest.mark.parametrize("v0,v1", PATHS)
def test_stribeck_path_mean_matches_quadrature(v0, v1):
    fc, ex, vs, ve = 0.25, 0.24, 1.1e-3, 1.6e-4
    ref = _quad_mean(lambda v: (fc + ex * np.exp(-(v / vs) ** 2)) * np.tanh(v / ve), v0, v1)
    # exact but for the sign's smoothing (tanh − sign) weighted with the level at v = 0: the
    # integrand is off by at most |tanh z − sign z|·ΔF·(z v_eps/v_s)² ≤ 0.2415·ΔF·(v_eps/v_s)²
    bound = 0.2415 * ex * (ve / vs) ** 2
    assert abs(stribeck_path_mean(v0, v1, fc, ex, vs, ve) - ref) <= bound + 1e-12


def test_path_means_casadi_equal_numpy():
    import casadi as ca

    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    ft = ca.Function("t", [a, b], [tanh_path_mean(a, b, 1.5e-4, CASADI_OPS)])
    fs = ca.Function("s", [a, b], [stribeck_path_mean(a, b, 0.3, 0.2, 2e-3, 1.5e-4, CASADI_OPS)])
    for v0, v1 in PATHS + [(1e-4, 1e-4)]:
        assert float(ft(v0, v1)) == pytest.approx(tanh_path_mean(v0, v1, 1.5e-4), abs=1e-14)
        assert float(fs(v0, v1)) == pytest.approx(stribeck_path_mean(v0, v1, 0.3, 0.2, 2e-3, 1.5e-4), abs=1e-14)


# ------------------------------------------------------------------ the closed loop, continuous reference
def _pd(m: float, Ts: float, fc: float) -> tuple[np.ndarray, np.ndarray]:
    """A discrete PD with a first-order roll-off, num/den ascending in q⁻¹ (backward Euler)."""
    w = 2 * np.pi * fc
    kp, kd, tf = m * w * w / 3.0, m * w * 3 ** 0.5, 1.0 / (6 * w)
    # C(s) = kp + kd s/(tf s + 1), s → (1 − q⁻¹)/Ts
    a = tf / Ts
    num = np.array([kp * (a + 1) + kd / Ts, -kp * a - kd / Ts])
    den = np.array([a + 1, -a])
    return num / den[0], den / den[0]


def _reference(m, d, g, Ts, num, den, r, delay):
    """Closed loop with the continuous plant; y(k) = x(t_k), u(k) held on [t_k + τ, t_{k+1} + τ)."""
    N = len(r)
    X = np.zeros(2)
    e_hist, u_hist = np.zeros(len(num)), np.zeros(len(den))
    y, u = np.zeros(N), np.zeros(N)
    for k in range(N):
        y[k] = X[0]
        e_hist = np.roll(e_hist, 1)
        e_hist[0] = r[k] - y[k]
        uk = (num @ e_hist - den[1:] @ u_hist[:-1]) / den[0] if len(den) > 1 else num @ e_hist
        u_hist = np.roll(u_hist, 1)
        u_hist[0] = uk
        u[k] = uk
        F = u[k - delay] if k - delay >= 0 else 0.0      # integer delay: one force per interval

        def rhs(t, s):
            return [s[1], (F - d * s[1] - g(s[1])) / m]

        sol = solve_ivp(rhs, (0.0, Ts), X, method="Radau", rtol=1e-11, atol=1e-15,
                        jac=lambda t, s: [[0.0, 1.0], [0.0, -(d + _dg(g, s[1])) / m]])
        X = sol.y[:, -1]
    return y, u


def _dg(g, v, h=1e-9):
    return (g(v + h) - g(v - h)) / (2 * h)


def _move(N, Ts, D=2e-3, T=0.012):
    t = np.arange(N) * Ts
    s = np.clip(t / T, 0.0, 1.0)
    return D * (35 * s ** 4 - 84 * s ** 5 + 70 * s ** 6 - 20 * s ** 7)   # 7th-order rest-to-rest move


def _case(Ts, delay, effect, g, N=80, plant="zoh"):
    """(y of the simulator, y of the continuous reference, y without the friction)."""
    m, d = 2.4, 9.5
    num, den = _pd(m, Ts, fc=Ts ** -1 / 50)
    r = _move(N, Ts)
    if plant == "zoh":
        def axis(effects):
            return AxisPlant(m, d, effects=effects, discretisation="zoh", delay=float(delay))
    else:   # the plant as a user's discrete transfer function (scipy's ZOH sampling)
        numd, dend, _ = cont2discrete(([1.0], [m, d, 0.0]), Ts, method="zoh")
        G = DiscreteTF(np.ravel(numd), np.ravel(dend), Ts)

        def axis(effects):
            return AxisPlant(None, tf=G, effects=effects, delay=float(delay))
    y = TrialSimulator([axis([effect])], DiscreteTF(num, den, Ts), r, Ts)(np.zeros(N)).y[:, 0]
    y_ref, _ = _reference(m, d, g, Ts, num, den, r, delay)
    y_lin = TrialSimulator([axis([])], DiscreteTF(num, den, Ts), r, Ts)(np.zeros(N)).y[:, 0]
    return y, y_ref, y_lin


# the held force g(v(k − 1)) missed by 4–16 % ("zoh") and 5–28 % ("tf") of the friction's effect
# on these cases (measured before this scheme); integrated along the interval it stays within
# 0.4 % ("zoh", 2.3e-3 at 2.7 kHz with a delay) and 1.3 % ("tf", 9.6e-3 there)
CASES = [(1 / 2000, 1), (1 / 2700, 1), (1 / 2700, 0), (1 / 10800, 1)]
TOL = {"zoh": 5e-3, "tf": 2e-2}


@pytest.mark.parametrize("plant", ["zoh", "tf"])
@pytest.mark.parametrize("Ts,delay", CASES)
def test_sharp_coulomb_follows_the_continuous_machine(Ts, delay, plant):
    Fc, ve = 2.5, 1.5e-4
    y, y_ref, y_lin = _case(Ts, delay, CoulombFriction(Fc, ve), lambda v: Fc * np.tanh(v / ve),
                            N=int(0.03 / Ts), plant=plant)
    effect = np.max(np.abs(y_ref - y_lin))            # what the friction does to the trial
    assert effect > 1e-6
    assert np.max(np.abs(y - y_ref)) < TOL[plant] * effect


@pytest.mark.parametrize("plant", ["zoh", "tf"])
@pytest.mark.parametrize("Ts,delay", CASES)
def test_low_speed_stribeck_follows_the_continuous_machine(Ts, delay, plant):
    fc, ex, vs, ve = 0.25, 0.24, 1.1e-3, 1.6e-4
    y, y_ref, y_lin = _case(Ts, delay, StribeckFriction(fc, ex, vs, ve),
                            lambda v: (fc + ex * np.exp(-(v / vs) ** 2)) * np.tanh(v / ve),
                            N=int(0.03 / Ts), plant=plant)
    effect = np.max(np.abs(y_ref - y_lin))
    assert effect > 1e-7
    assert np.max(np.abs(y - y_ref)) < TOL[plant] * effect


def test_smooth_friction_is_second_order():
    """A friction smooth on the scale of one sample's velocity change: the error falls ~4× per halved Ts."""
    Fc, ve = 2.5, 1e-2
    errs = []
    for Ts in (1 / 2000, 1 / 4000):
        y, y_ref, _ = _case(Ts, 0, CoulombFriction(Fc, ve), lambda v: Fc * np.tanh(v / ve), N=int(0.02 / Ts))
        errs.append(np.max(np.abs(y - y_ref)))
    assert errs[1] < errs[0] / 3.0


@pytest.mark.parametrize("plant", ["zoh", "tf"])
def test_without_friction_the_loop_is_exact(plant):
    """The reference's own check: with a zero friction level both plants are the continuous machine."""
    y, y_ref, y_lin = _case(1 / 2700, 1, CoulombFriction(0.0, 1.5e-4), lambda v: 0.0 * v, N=60, plant=plant)
    # "tf": scipy's cont2discrete coefficients (ill-conditioned: a double pole near z = 1) carry
    # ~5e-13 m over this trial, four decades below the friction effects compared above
    np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-15 if plant == "zoh" else 2e-12)


@pytest.mark.parametrize("alpha", [0.0, 0.4])
@pytest.mark.parametrize("d", [0.0, 9.5, 3e2, 4e4])
def test_symbolic_zoh_weights_match_the_matrix_exponential(d, alpha):
    """The friction step's ZOH weights for a symbolic damping (d + J, J up to ~F_c/v_eps) against
    scipy's expm of the augmented matrix [[A, B], [0, 0]]."""
    import casadi as ca
    from scipy.linalg import expm

    from gpff_opt.plant.simulator import _zoh_step_weights

    m, Ts = 2.4, 1 / 2700
    ds = ca.SX.sym("d")
    w = ca.Function("w", [ds], [ca.vertcat(*_zoh_step_weights(m, 1.0 * ds, Ts, alpha))])
    got = np.asarray(w(d)).ravel()

    def blocks(h):
        M = np.zeros((3, 3))
        M[0, 1], M[1, 1], M[1, 2] = 1.0, -d / m, 1.0 / m
        E = expm(M * h)
        return E[:2, :2], E[:2, 2]

    Phi, Gam = blocks(Ts)
    Phi2, G2 = blocks((1 - alpha) * Ts)          # u(k − n) acts over the last (1 − α)·Ts
    _, G1 = blocks(alpha * Ts)                    # u(k − n − 1) over the first α·Ts, then Φ(h2)
    g1 = Phi2 @ G1
    ref = [Phi[0, 1], Phi[1, 1], Gam[0], Gam[1], G2[0], G2[1], g1[0], g1[1]]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)
