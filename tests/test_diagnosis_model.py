"""The nominal model as users have it (issue #10): plant kinds, computational delay, controllers,
the equilibrium start and the sample-timing convention — every number against an independent
plain-numpy/scipy computation (matrix exponentials, scipy.signal.cont2discrete, python-control
c2d, per-sample loops written here), never against the library's own simulator."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import linalg, signal

from gpff_opt.diagnosis import load_model
from gpff_opt.diagnosis.model import MachineModel
from gpff_opt.plant.axis import AxisPlant
from gpff_opt.plant.lti import DiscreteTF
from gpff_opt.plant.machine_effects import CableForce, CoggingForce
from gpff_opt.plant.simulator import TrialSimulator

TS = 1.25e-4          # 8 kHz
M, D = 2.0, 10.0
KP, KD, KI = 4.0e4, 300.0, 8.0e5


def pd_num_den(kp=KP, kd=KD, Ts=TS):
    """C = kp + kd (1 − q⁻¹)/Ts, ascending q⁻¹."""
    return [kp + kd / Ts, -kd / Ts], [1.0]


def pid_num_den(kp=KP, kd=KD, ki=KI, Ts=TS):
    """C = kp + kd (1 − q⁻¹)/Ts + ki Ts/(1 − q⁻¹) over the common denominator (1 − q⁻¹)."""
    num = (kp * np.array([1.0, -1.0, 0.0]) + kd / Ts * np.array([1.0, -2.0, 1.0]) + ki * Ts * np.array([1.0, 0, 0]))
    return num.tolist(), [1.0, -1.0]


def smooth_move(N, dist=0.01, k0=200, k1=1600):
    """A 7th-order polynomial point-to-point move (m), zero before k0."""
    s = np.clip((np.arange(N) - k0) / (k1 - k0), 0.0, 1.0)
    return dist * (35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7)


# ------------------------------------------------------------------------------ independent references
def van_loan(m, d, h):
    """Φ(h) = e^{Ah} and Γ(h) = ∫₀ʰ e^{Aσ}B dσ of m ẍ + d ẋ = F from one 3×3 matrix exponential."""
    Ma = np.zeros((3, 3))
    Ma[0, 1] = 1.0
    Ma[1, 1] = -d / m
    Ma[1, 2] = 1.0 / m
    E = linalg.expm(Ma * h)
    return E[:2, :2], E[:2, 2]


def reference_loop(r, f, *, m=M, d=D, gain=1.0, delay=0.0, Ts=TS, num, den, x0=0.0, force=None, preroll=0,
                   ripple=None):
    """Plain per-sample loop of the contract's timing (written here, independent of the library).

    y(k) = x(t_k) − ρ;  e = r − y;  u = f + C e (direct-form difference equation of num/den);
    amplifier gain·u(j) on [t_j + τ, t_{j+1} + τ);  ``force(x)`` (subtracted) held from t_k;
    ``preroll`` samples at rest first (from zero state), dropped from the output;
    ``ripple(x)`` multiplies the amplifier force (the delayed one) over [t_k, t_{k+1}).
    """
    r = np.concatenate([np.zeros(preroll), r])
    f = np.concatenate([np.zeros(preroll), f])
    N = r.size
    n, al = int(math.floor(delay)), delay - math.floor(delay)
    Phi, Gam = van_loan(m, d, Ts)
    Phi2, Gam2 = van_loan(m, d, (1 - al) * Ts)
    _, Gam1 = van_loan(m, d, al * Ts)
    G1 = Phi2 @ Gam1
    b = np.asarray(num, float) / den[0]
    a = np.asarray(den, float) / den[0]
    x = np.zeros(2)
    u_hist = np.zeros(N + n + 2)      # u_hist[j + n + 2] = u(j); zeros before k = 0
    e_hist, uc_hist = np.zeros(b.size), np.zeros(a.size)
    Y, U = np.zeros(N), np.zeros(N)
    for k in range(N):
        y = x[0]
        e = r[k] - y
        e_hist = np.concatenate([[e], e_hist[:-1]])
        uc = b @ e_hist - a[1:] @ uc_hist[:a.size - 1]
        uc_hist = np.concatenate([[uc], uc_hist[:-1]])
        u = f[k] + uc
        u_hist[k + n + 2] = u
        ua, ub = u_hist[k + 2], u_hist[k + 1]            # u(k − n), u(k − n − 1)
        w = 0.0 if force is None else -force(x0 + y)
        g = gain * (1.0 if ripple is None else 1.0 + ripple(x0 + y))
        x = Phi @ x + Gam * w + g * (Gam2 * ua + G1 * ub)
        Y[k], U[k] = y, u
    return Y[preroll:], U[preroll:]


def model_doc(delay=1.0, disc="zoh", num_den=None, effects=()):
    num, den = pd_num_den() if num_den is None else num_den
    return {"format": "gpff-model", "version": 2, "name": "stage", "Ts": TS,
            "axes": [{"plant": {"type": "mass-damper", "mass": M, "damping": D, "gain": 1.0, "discretisation": disc},
                      "delay_samples": delay, "controller": {"num": num, "den": den},
                      "effects": list(effects)}],
            "meta": {}}


def write(tmp_path, doc, name="model.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc), encoding="utf-8")
    return p


def simulate(model, r, f, rho=0.0):
    e, u = model.simulate(r[:, None, None], f[:, None, None], np.array([[rho]]))
    return e[:, 0, 0], u[:, 0, 0]


# ------------------------------------------------------------------------------ plant kinds
@pytest.mark.parametrize("m,d", [(2.0, 10.0), (0.7, 0.0), (5.0, 400.0)])
def test_zoh_mass_damper_matches_cont2discrete(m, d):
    ax = AxisPlant(m, d, 1.0, discretisation="zoh")
    G0 = ax.linear_model(TS)
    A = np.array([[0.0, 1.0], [0.0, -d / m]])
    B = np.array([[0.0], [1.0 / m]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), TS, method="zoh")
    u = np.random.default_rng(3).standard_normal(400)
    _, y_ref, _ = signal.dlsim((Ad, Bd, Cd, Dd, TS), u)
    y = G0.lsim(u)
    assert not G0.has_feedthrough                       # y(k+1) is the first sample that sees u(k)
    np.testing.assert_allclose(y, y_ref[:, 0], rtol=0, atol=1e-12 * np.abs(y_ref).max())


def test_tf_plant_from_python_control_c2d_equals_zoh_mass_damper():
    control = pytest.importorskip("control")
    Gc = control.tf([1.0], [M, D, 0.0])
    Gd = control.c2d(Gc, TS, "zoh")
    num, den = pd_num_den()
    r, f = smooth_move(3000), np.zeros(3000)
    tf_ax = AxisPlant.from_tf(Gd, TS, delay=1.0)
    md_ax = AxisPlant(M, D, 1.0, discretisation="zoh", delay=1.0)
    C = DiscreteTF(num, den, TS)
    e_tf, _ = simulate(MachineModel((tf_ax,), (C,), TS), r, f)
    e_md, _ = simulate(MachineModel((md_ax,), (C,), TS), r, f)
    # python-control's coefficients carry its rounding, amplified near the double pole at z = 1
    np.testing.assert_allclose(e_tf, e_md, rtol=0, atol=1e-8 * np.abs(e_md).max())
    # the same through the nonlinear simulator (the tf plant's state space)
    rec = TrialSimulator([tf_ax], C, r, TS)(f)
    np.testing.assert_allclose(rec.e[:, 0], e_md, rtol=0, atol=1e-8 * np.abs(e_md).max())
    # scipy's dlti gives the same plant as python-control's c2d (both carry scipy.signal.ss2tf's
    # rounding of the small numerator, 1.2e-8 relative); a python-control StateSpace is read
    # through its Markov parameters (gpff_opt.plant.lti.ss_to_tf) and equals the exact ZOH
    ss = control.c2d(control.ss(np.array([[0, 1], [0, -D / M]]), np.array([[0], [1 / M]]), np.array([[1, 0]]), 0), TS)
    fr = np.array([1.0, 50.0, 900.0])
    exact = AxisPlant(M, D, 1.0, discretisation="zoh").linear_model(TS).freqresp(fr)
    for sys, ref, rtol in ((signal.dlti(*signal.cont2discrete(([1.0], [M, D, 0.0]), TS, "zoh")[:2], dt=TS),
                            tf_ax.linear_model(TS).freqresp(fr) / np.exp(-2j * np.pi * fr * TS), 1e-9),
                           (ss, exact, 1e-12)):
        G = AxisPlant.from_tf(sys, TS).linear_model(TS)
        np.testing.assert_allclose(G.freqresp(fr), ref, rtol=rtol)


# ------------------------------------------------------------------------------ the delay in the model file
def test_one_sample_delay_in_the_model_file_reproduces_a_delayed_plant(tmp_path):
    """Issue #10 must-show: a 1-sample computational delay in the model file reproduces a delayed
    plant to 1e-12, with the trials' signals used as recorded (no shifting)."""
    model = load_model(write(tmp_path, model_doc(delay=1.0)))
    N = 3000
    r = smooth_move(N)
    f = 0.9 * (M * np.gradient(np.gradient(r, TS), TS) + D * np.gradient(r, TS))
    # reference 1: scipy ZOH of the plant, input delayed explicitly by one sample
    Ad, Bd, Cd, _, _ = signal.cont2discrete((np.array([[0, 1], [0, -D / M]]), np.array([[0], [1 / M]]),
                                             np.array([[1.0, 0.0]]), np.zeros((1, 1))), TS, "zoh")
    num, den = pd_num_den()
    x = np.zeros(2)
    u_prev = 0.0
    e_ref = np.zeros(N)
    e_hist = 0.0
    for k in range(N):
        y = float((Cd @ x)[0])
        e = r[k] - y
        u = f[k] + num[0] * e + num[1] * e_hist
        e_hist = e
        x = Ad @ x + Bd[:, 0] * u_prev          # the plant sees u(k − 1)
        u_prev = u
        e_ref[k] = e
    scale = np.abs(e_ref).max()
    y_scale = np.abs(r - e_ref).max()
    rec = model.trial(r, [0.0])(f)                               # nonlinear (CasADi) path
    np.testing.assert_allclose(rec.e[:, 0], e_ref, rtol=0, atol=1e-12 * scale)
    # the linear paths: the plant's output y = r − e to 1e-12 (its error e to 1e-11 / 1e-9, the
    # cancellation of S r − S G0 f with 90 % feedforward costs about three digits)
    e_exact, _ = model.simulate(r[:, None, None], f[:, None, None], np.zeros((1, 1)), exact=True)
    e_fast, _ = simulate(model, r, f)                              # second-order sections
    for e_lin, tol in ((e_exact[:, 0, 0], 1e-11), (e_fast, 1e-9)):
        np.testing.assert_allclose(r - e_lin, r - e_ref, rtol=0, atol=1e-12 * y_scale)
        np.testing.assert_allclose(e_lin, e_ref, rtol=0, atol=tol * scale)
    # and the delay matters: without it the error differs by far more than that
    e0, _ = simulate(load_model(write(tmp_path, model_doc(delay=0.0), "d0.json")), r, f)
    assert np.abs(e0 - e_ref).max() > 1e-3 * scale


@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0, 1.75])
def test_fractional_delay_matches_exact_split_hold(delay):
    """ZOH with a fractional delay against the exact split of the hold (matrix exponentials)."""
    num, den = pid_num_den()
    N = 3000
    r, f = smooth_move(N), 0.5 * np.sin(np.arange(N) * 0.01)
    y_ref, u_ref = reference_loop(r, f, delay=delay, num=num, den=den)
    e_ref = r - y_ref
    ax = AxisPlant(M, D, 1.0, discretisation="zoh", delay=delay)
    model = MachineModel((ax,), (DiscreteTF(num, den, TS),), TS)
    rec = model.trial(r, [0.0])(f)
    scale = np.abs(e_ref).max()
    np.testing.assert_allclose(rec.e[:, 0], e_ref, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(rec.u[:, 0], u_ref, rtol=0, atol=1e-11 * np.abs(u_ref).max())
    e_fast, _ = simulate(model, r, f)
    np.testing.assert_allclose(e_fast, e_ref, rtol=0, atol=1e-9 * scale)


def test_fractional_delay_against_solve_ivp():
    """The split hold against a continuous-time integration (scipy solve_ivp) of the open loop."""
    from scipy.integrate import solve_ivp

    delay = 0.6
    ax = AxisPlant(M, D, 1.3, discretisation="zoh", delay=delay)
    G0 = ax.linear_model(TS)
    rng = np.random.default_rng(7)
    u = rng.standard_normal(40)
    y = G0.lsim(u)
    tau = delay * TS

    def force(t):
        j = int(math.floor((t - tau) / TS + 1e-12))
        return 1.3 * u[j] if 0 <= j < u.size else 0.0

    t_grid = np.arange(u.size) * TS
    x = np.zeros(2)
    y_ref = np.zeros(u.size)
    breaks = sorted(set(np.concatenate([t_grid, t_grid + tau]).tolist()))
    for a, b in zip(breaks[:-1], breaks[1:]):
        F = force(0.5 * (a + b))
        sol = solve_ivp(lambda t, s: [s[1], (F - D * s[1]) / M], (a, b), x, rtol=1e-12, atol=1e-20, method="DOP853")
        x = sol.y[:, -1]
        k = int(round(b / TS))
        if abs(b - k * TS) < 1e-15 and k < u.size:
            y_ref[k] = x[0]
    np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-9 * np.abs(y_ref).max())


def test_delta_kind_with_delay_is_the_interpolated_input():
    """Legacy δ plant: a delay τ = n + α acts as (1 − α) u(k − n) + α u(k − n − 1) (closed form)."""
    ax = AxisPlant(M, D, 2.0, discretisation="delta", delay=1.4)
    u = np.random.default_rng(1).standard_normal(300)
    ud = 0.6 * np.r_[0.0, u[:-1]] + 0.4 * np.r_[0.0, 0.0, u[:-2]]
    # m δ²y + d δy = 2 u_τ  solved by its own recursion
    y = np.zeros(u.size + 2)
    for k in range(u.size):
        y[k + 2] = (2.0 * ud[k] + M * (2 * y[k + 1] - y[k]) / TS**2 + D * y[k + 1] / TS) / (M / TS**2 + D / TS)
    np.testing.assert_allclose(ax.linear_model(TS).lsim(u), y[2:], rtol=0, atol=1e-12 * np.abs(y).max())


# ------------------------------------------------------------------------------ equilibrium start
STATIC = dict(b_sin=0.6, b_cos=-0.25, pitch=0.017, k_mid=150.0, k_slope=800.0, x_mid=0.1, preload=0.4)


def static_force(x):
    s = STATIC
    dx = x - s["x_mid"]
    return (s["b_sin"] * np.sin(2 * np.pi * x / s["pitch"]) + s["b_cos"] * np.cos(2 * np.pi * x / s["pitch"])
            + s["preload"] + s["k_mid"] * dx + 0.5 * s["k_slope"] * dx * dx)


def static_model(num, den, delay=1.0):
    s = STATIC
    effects = (CoggingForce(s["b_sin"], s["b_cos"], s["pitch"]), CableForce(s["k_mid"], s["k_slope"], s["x_mid"],
                                                                            s["preload"]))
    return MachineModel((AxisPlant(M, D, 1.0, effects, "zoh", delay),), (DiscreteTF(num, den, TS),), TS)


@pytest.mark.parametrize("ctrl", ["PD", "PID"])
def test_equilibrium_start_equals_a_long_settled_simulation(ctrl):
    """Every trial starts where a long simulation at rest settles: a static error with PD, the
    integrator holding the force with PID; the move's settling transient then follows."""
    num, den = pd_num_den() if ctrl == "PD" else pid_num_den()
    rho = 0.143
    model = static_model(num, den)
    N = 2500
    r, f = smooth_move(N, 0.008, 100, 1300), np.zeros(N)
    y_ref, u_ref = reference_loop(r, f, num=num, den=den, delay=1.0, x0=rho, force=static_force, preroll=40000)
    eq = model.equilibrium([[rho]])
    # the reference's state after the pre-roll (its first recorded sample) is the rest
    assert abs(eq.y0[0, 0] - y_ref[0]) <= 1e-12 * abs(u_ref[0]) / KP + 1e-18
    np.testing.assert_allclose(eq.u0[0, 0], static_force(rho + eq.y0[0, 0]), rtol=1e-12)
    if ctrl == "PD":   # static error: −(kp) y0 = F(ρ + y0) for a PD (C(1) = kp)
        assert abs(eq.y0[0, 0]) > 1e-6
        np.testing.assert_allclose(-KP * eq.y0[0, 0], static_force(rho + eq.y0[0, 0]), rtol=1e-12)
    else:
        assert abs(eq.y0[0, 0]) < 1e-15
    rec = model.trial(r, [rho])(f)
    e_ref = r - y_ref
    scale = np.abs(e_ref).max()
    np.testing.assert_allclose(rec.e[:, 0], e_ref, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(rec.u[:, 0], u_ref, rtol=0, atol=1e-10 * np.abs(u_ref).max())
    if ctrl == "PD":
        assert abs(rec.e[0, 0] + eq.y0[0, 0]) < 1e-15      # e(0) = −y0 ≠ 0: the static error is predicted


def test_ripple_multiplies_the_delayed_amplifier_force():
    """Force-constant ripple on the force the amplifier produces (after the delay), against the plain loop."""
    from gpff_opt.plant.effects import ForceConstantRipple

    num, den = pd_num_den()
    N, rho, A, pitch, phi = 3000, 0.05, 0.04, 0.006, 0.7
    r = smooth_move(N, 0.012, 100, 1500)
    f = M * np.gradient(np.gradient(r, TS), TS) + D * np.gradient(r, TS)
    y_ref, _ = reference_loop(r, f, delay=1.5, num=num, den=den, x0=rho,
                              ripple=lambda x: A * math.sin(2 * math.pi * x / pitch + phi))
    ax = AxisPlant(M, D, 1.0, (ForceConstantRipple(A, pitch, phi),), "zoh", 1.5)
    rec = MachineModel((ax,), (DiscreteTF(num, den, TS),), TS).trial(r, [rho])(f)
    e_ref = r - y_ref
    np.testing.assert_allclose(rec.e[:, 0], e_ref, rtol=0, atol=1e-11 * np.abs(e_ref).max())
    y_flat, _ = reference_loop(r, f, delay=1.5, num=num, den=den, x0=rho)
    assert np.abs(y_flat - y_ref).max() > 0.05 * np.abs(e_ref).max()       # the ripple is seen in e


# ------------------------------------------------------------------------------ model files
def test_model_file_round_trip_is_bit_identical(tmp_path):
    num, den = pid_num_den()
    m1 = static_model(num, den, delay=0.37)
    p1 = m1.save(tmp_path / "a.json")
    m2 = load_model(p1)
    p2 = m2.save(tmp_path / "b.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    r = smooth_move(1500)
    rec1 = m1.trial(r, [0.12])(None)
    rec2 = m2.trial(r, [0.12])(None)
    np.testing.assert_array_equal(rec1.e, rec2.e)
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["format"] == "gpff-model" and doc["version"] == 2 and len(doc["sha256"]) == 64
    assert doc["axes"][0]["delay_samples"] == 0.37 and doc["axes"][0]["plant"]["discretisation"] == "zoh"


def test_hand_written_file_without_checksum_loads_and_changed_digit_is_refused(tmp_path):
    from gpff_opt.diagnosis.modelfile import ModelChecksumError

    model = load_model(write(tmp_path, model_doc(delay=1.0)))           # no sha256
    p = model.save(tmp_path / "saved.json")
    text = (tmp_path / "saved.json").read_text()
    bad = text.replace('"mass": 2.0', '"mass": 2.5')
    assert bad != text
    (tmp_path / "bad.json").write_text(bad)
    with pytest.raises(ModelChecksumError, match="sha256"):
        load_model(tmp_path / "bad.json")
    assert load_model(p).axes[0].mass == 2.0


def test_version1_file_still_loads_as_delta_plant(tmp_path):
    num, den = pd_num_den()
    C = DiscreteTF(num, den, TS)
    g, nf, df = C.factors()
    v1 = {"format": "gpff-model-1", "name": "old", "Ts": TS,
          "axes": [{"mass": M, "damping": D, "gain": 1.0, "effects": []}],
          "controllers": [{"gain": g, "num_factors": [x.tolist() for x in nf], "den_factors": [x.tolist() for x in df]}],
          "meta": {}}
    model = load_model(write(tmp_path, v1))
    ax = model.axes[0]
    assert ax.discretisation == "delta" and ax.delay == 0.0 and ax.linear_model(TS).has_feedthrough


# ------------------------------------------------------------------------------ bad input: named errors
def _bad(tmp_path, mutate, name="bad.json"):
    doc = model_doc()
    mutate(doc)
    return write(tmp_path, doc, name)


@pytest.mark.parametrize("mutate,exc,field", [
    (lambda d: d.__setitem__("axes", 3), "ModelFileError", "axes"),
    (lambda d: d.__setitem__("axes", [2.0]), "ModelFileError", "axes[0]"),
    (lambda d: d["axes"][0]["plant"].__setitem__("mass", "two"), "ModelFileError", "axes[0].plant.mass"),
    (lambda d: d["axes"][0]["plant"].__setitem__("mass", -1.0), "ModelFileError", "axes[0].plant.mass"),
    (lambda d: d["axes"][0]["plant"].__setitem__("discretisation", "euler"), "ModelFileError", "discretisation"),
    (lambda d: d["axes"][0].__setitem__("delay_samples", -1.0), "ModelFileError", "axes[0].delay_samples"),
    (lambda d: d["axes"][0].__setitem__("delay_samples", "one"), "ModelFileError", "axes[0].delay_samples"),
    (lambda d: d["axes"][0].__setitem__("controller", [1.0, 2.0]), "ModelFileError", "axes[0].controller"),
    (lambda d: d["axes"][0].__setitem__("controller", {"num": [1.0], "den": [0.0, 1.0]}), "ModelFileError",
     "axes[0].controller.den"),
    (lambda d: d["axes"][0].__setitem__("controller", {"num": "abc", "den": [1.0]}), "ModelFileError",
     "axes[0].controller.num"),
    (lambda d: d["axes"][0].__setitem__("controller", {"kp": 1.0}), "ModelFileError", "axes[0].controller"),
    (lambda d: d["axes"][0].__setitem__("effects", [{"type": "Cogging", "amplitude": "big", "pitch": 0.01}]),
     "ModelFileError", "axes[0].effects[0].amplitude"),
    (lambda d: d["axes"][0].__setitem__("effects", [{"type": "Nonsense"}]), "ModelFileError",
     "axes[0].effects[0].type"),
    (lambda d: d.__setitem__("version", 99), "ModelFileError", "version"),
    (lambda d: d.__setitem__("Ts", 0.0), "ModelFileError", "Ts"),
    (lambda d: d["axes"][0].__setitem__("controller", {"num": [-4e4], "den": [1.0]}), "UnstableClosedLoopError",
     "axis 0"),
])
def test_bad_model_files_give_named_errors(tmp_path, mutate, exc, field):
    import gpff_opt.diagnosis.modelfile as mf
    import gpff_opt.errors as errors

    cls = getattr(mf, exc, None) or getattr(errors, exc)
    with pytest.raises(cls) as info:
        load_model(_bad(tmp_path, mutate))
    assert field in str(info.value)


def test_version1_controllers_as_a_dict_is_a_named_error(tmp_path):
    from gpff_opt.diagnosis.modelfile import ModelFileError

    v1 = {"format": "gpff-model-1", "Ts": TS, "axes": [{"mass": M}], "controllers": {"gain": 1.0}}
    with pytest.raises(ModelFileError, match="controllers"):
        load_model(write(tmp_path, v1))


def test_unstable_loop_and_wrong_controller_form_through_the_api():
    from gpff_opt.errors import InputError, InputTypeError, UnstableClosedLoopError

    num, den = pd_num_den()
    # a 60-sample delay (7.5 ms) destabilises this PD loop (40 samples do not)
    MachineModel((AxisPlant(M, D, 1.0, discretisation="zoh", delay=40.0),), (DiscreteTF(num, den, TS),), TS)
    with pytest.raises(UnstableClosedLoopError, match="delay = 60"):
        MachineModel((AxisPlant(M, D, 1.0, discretisation="zoh", delay=60.0),), (DiscreteTF(num, den, TS),), TS)
    with pytest.raises(InputTypeError, match="controllers"):
        MachineModel((AxisPlant(M, D),), {"num": num, "den": den}, TS)
    with pytest.raises(InputError, match="delay"):
        AxisPlant(M, D, delay=-0.5)
    with pytest.raises(InputError, match="discretisation"):
        AxisPlant(M, D, discretisation="euler")
    control = pytest.importorskip("control")
    with pytest.raises(InputError, match="continuous"):
        AxisPlant.from_tf(control.tf([1.0], [M, D, 0.0]), TS)
    with pytest.raises(InputError, match="SISO"):
        AxisPlant.from_tf(control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)), TS), TS)
    with pytest.raises(InputError, match="Ts"):
        AxisPlant.from_tf(control.c2d(control.tf([1.0], [M, D, 0.0]), 2 * TS), TS)


def test_delay_longer_than_a_trial_is_a_named_error(tmp_path):
    from gpff_opt.diagnosis.data import TrialData
    from gpff_opt.errors import InputError
    from gpff_opt.plant.trial import TrialRecord

    model = load_model(write(tmp_path, model_doc(delay=40.0, num_den=([100.0], [1.0]))))
    recs = [TrialRecord(position=np.zeros(1), Ts=TS, r=np.zeros((36, 1)), f=np.zeros((36, 1)), e=np.zeros((36, 1)))
            for _ in range(2)]
    with pytest.raises(InputError, match="delay_samples"):
        TrialData(recs, model)


def test_tf_plant_file_that_is_a_sampled_rigid_body_is_read_as_the_zoh_mass_damper(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b, a, _ = signal.cont2discrete(([1.0], [M, D, 0.0]), TS, "zoh")
        b3, a3, _ = signal.cont2discrete(([1.0], [M, D, 4.0e4, 0.0]), TS, "zoh")
    num, den = pd_num_den()

    def doc(bb, aa):
        d = model_doc()
        # scipy's descending powers of z with num degree < den degree are ascending q^-1 after padding
        bb = np.concatenate([np.zeros(aa.size - bb.ravel().size), bb.ravel()])
        d["axes"][0]["plant"] = {"type": "tf", "num": bb.tolist(), "den": aa.tolist()}
        return d

    ax = load_model(write(tmp_path, doc(b, a), "rigid.json")).axes[0]
    assert ax.discretisation == "zoh"
    np.testing.assert_allclose([ax.mass, ax.damping], [M, D], rtol=1e-6)     # c2d's coefficient rounding
    other = load_model(write(tmp_path, doc(b3, a3), "third.json")).axes[0]
    assert other.discretisation == "tf" and other.mass is None


@pytest.mark.parametrize("make,field", [
    (lambda: __import__("gpff_opt.plant.effects", fromlist=["x"]).Cogging("big", 0.01), "amplitude"),
    (lambda: __import__("gpff_opt.plant.effects", fromlist=["x"]).ForceConstantRipple(None, 0.01), "amplitude"),
    (lambda: CoggingForce("a", 0.0, 0.01), "b_sin"),
    (lambda: CableForce(1.0, 2.0, 0.0, float("nan")), "preload"),
])
def test_non_numeric_effect_parameters_are_named_errors(make, field):
    from gpff_opt.errors import GpffError

    with pytest.raises(GpffError, match=field):
        make()


@pytest.mark.parametrize("delay", [0.0, 1.0, 0.6])
def test_fast_loop_filters_against_cont2discrete_frequency_responses(delay):
    """S, S·G0 and S·G_F of the fast loop against G0, G_F built here from scipy's ZOH (the delay
    as e^{-jωτ} split exactly, see van_loan) and C evaluated with numpy.polyval."""
    num, den = pd_num_den()
    ax = AxisPlant(M, D, 1.7, discretisation="zoh", delay=delay)
    fl = MachineModel((ax,), (DiscreteTF(num, den, TS),), TS).fast_loop()
    f = np.array([0.5, 20.0, 300.0, 2000.0])
    z = np.exp(2j * np.pi * f * TS)
    n, al = int(math.floor(delay)), delay - math.floor(delay)
    Phi, Gam = van_loan(M, D, TS)
    Phi2, Gam2 = van_loan(M, D, (1 - al) * TS)
    _, Gam1 = van_loan(M, D, al * TS)
    c = np.array([1.0, 0.0])
    res = np.array([np.linalg.solve(zk * np.eye(2) - Phi, np.eye(2)) for zk in z])      # (zI − Φ)^-1
    GF = np.einsum("i,kij,j->k", c, res, Gam)
    G0 = 1.7 * np.einsum("i,kij,kj->k", c, res, np.outer(z ** -n, Gam2) + np.outer(z ** (-n - 1), Phi2 @ Gam1))
    Cz = np.polyval(np.array(num)[::-1], 1 / z) / np.polyval(np.array(den)[::-1], 1 / z)
    S = 1.0 / (1.0 + G0 * Cz)
    for sos, ref in ((fl.S[0], S), (fl.SG0[0], S * G0), (fl.SGF[0], S * GF)):
        _, h = signal.sosfreqz(sos, worN=2 * np.pi * f * TS)
        np.testing.assert_allclose(h, ref, rtol=1e-8)
    # DC: a constant force F pushing the PD axis rests with k·u0 = −F, u0 = k_p e0, so −e0 = F/(k k_p);
    # with a PID the integrator takes it all
    assert fl.dc_SGF[0] == pytest.approx(1.0 / (1.7 * KP), rel=1e-9)
    pid = MachineModel((ax,), (DiscreteTF(*pid_num_den(), TS),), TS).fast_loop()
    assert abs(pid.dc_SGF[0]) < 1e-15 and abs(pid.dc_S[0]) < 1e-15


def test_sharp_friction_on_a_zoh_plant_against_continuous_integration():
    """Coulomb friction tanh(v/1e-4) (F_c Ts/(m v_ε) ≈ 1.25: stiff for an explicit step) on the ZOH
    plant with a 1-sample delay, against scipy's solve_ivp of the continuous machine between samples."""
    from scipy.integrate import solve_ivp

    from gpff_opt.plant.machine_effects import SignedCoulomb

    Fc, ve, N = 2.0, 1e-4, 2600
    num, den = pd_num_den()
    k = np.arange(N)
    r = smooth_move(N, 0.01, 100, 1100) - smooth_move(N, 0.01, 1300, 2300)     # there and back
    f = M * np.gradient(np.gradient(r, TS), TS) + D * np.gradient(r, TS)
    ax = AxisPlant(M, D, 1.0, (SignedCoulomb(Fc, ve),), "zoh", 1.0)
    rec = MachineModel((ax,), (DiscreteTF(num, den, TS),), TS).trial(r, [0.0])(f)
    x, u_prev, e_prev = np.zeros(2), 0.0, 0.0
    e_ref = np.zeros(N)
    for j in k:
        e = r[j] - x[0]
        u = f[j] + num[0] * e + num[1] * e_prev
        e_prev, e_ref[j] = e, e
        F = u_prev                                    # [t_j, t_{j+1}) holds u(j − 1)
        sol = solve_ivp(lambda t, z: [z[1], (F - D * z[1] - Fc * math.tanh(z[1] / ve)) / M], (0.0, TS), x,
                        rtol=1e-10, atol=1e-14, method="LSODA")
        x, u_prev = sol.y[:, -1], u
    # the force is evaluated at v(k−1) and held over the interval (explicit): 4.5e-8 m off against
    # 6.4e-5 m of error (7e-4); a linearly implicit step (the slope as damping) gave 5e-9 m at 2.6x the cost
    assert np.abs(rec.e[:, 0] - e_ref).max() < 1e-3 * np.abs(e_ref).max()


def test_round_trip_of_a_tf_plant_and_a_factored_controller_is_bit_identical(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b3, a3, _ = signal.cont2discrete(([1.0], [M, D, 4.0e4, 0.0]), TS, "zoh")
    G = DiscreteTF(np.concatenate([np.zeros(a3.size - b3.ravel().size), b3.ravel()]), a3, TS)
    num, den = pid_num_den()
    tf_ax = AxisPlant.from_tf(G, TS, gain=1.3, delay=0.25)
    md_ax = AxisPlant(M, D, 1.0, (CoggingForce(0.2, 0.1, 0.01),), "delta", 2.0)
    m1 = MachineModel((tf_ax, md_ax), (DiscreteTF(*pd_num_den(), TS), DiscreteTF(num, den, TS)), TS, "two",
                      {"who": "test"})
    m1.save(tmp_path / "a.json")
    m2 = load_model(tmp_path / "a.json")
    m2.save(tmp_path / "b.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert m2.axes[0].discretisation == "tf" and m2.axes[0].delay == 0.25 and m2.axes[1].delay == 2.0
    r = np.column_stack([smooth_move(1200), smooth_move(1200, -0.005)])
    np.testing.assert_array_equal(m1.trial(r, [0.0, 0.05])(None).e, m2.trial(r, [0.0, 0.05])(None).e)


def test_a_tf_plant_without_a_rigid_body_mass_is_refused_by_diagnose_naming_the_axis():
    """A plant with a flexible mode given as a bare transfer function: the diagnosis (which
    recalibrates mass and damping) refuses it with a named error instead of failing inside."""
    from scipy import signal

    from gpff_opt.diagnosis import MachineModel, diagnose
    from gpff_opt.errors import InputError
    from gpff_opt.plant.axis import AxisPlant
    from gpff_opt.plant.controllers import pid_lowpass
    from gpff_opt.plant.trial import TrialRecord

    Ts, m, w, z = 2e-4, 2.0, 2 * np.pi * 300.0, 0.02
    # rigid body + a flexible mode, continuous → ZOH (scipy: descending powers of z)
    # G = 1/(m s²) + γ/(m (s² + 2ζω s + ω²)), γ = 0.3
    num_c = np.polyadd([1.0, 2 * z * w, w**2], [0.3, 0.0, 0.0])
    den_c = np.polymul([m, 0.0, 0.0], [1.0, 2 * z * w, w**2])
    numd, dend, _ = signal.cont2discrete((num_c, den_c), Ts, method="zoh")
    numd = np.trim_zeros(np.ravel(numd), "f")
    ax = AxisPlant.from_tf((np.r_[np.zeros(len(dend) - len(numd)), numd], dend), Ts)
    assert ax.mass is None                                           # not read as a rigid body
    model = MachineModel((ax,), (pid_lowpass(50.0, m, Ts),), Ts, "flexible")
    N = 400
    r = np.zeros((N, 1))
    recs = [TrialRecord(r=r, f=np.zeros((N, 1)), e=np.zeros((N, 1)), Ts=Ts, position=np.array([p]))
            for p in (0.0, 0.05, 0.1)]
    with pytest.raises(InputError, match=r"axes\[0\]\.plant.*rigid-body mass"):
        diagnose(model, recs)


@pytest.mark.parametrize("m,d,Ts", [(2.0765782315511063, 0.0010580277899509475, 1.279987799614778e-4),
                                    (14.57244110276038, 0.0027468783967561734, 1.0974959723421524e-4),
                                    (6.855117798804076, 0.005641535618734661, 9.895005482436187e-05)])
def test_a_lightly_damped_c2d_rigid_body_is_read_with_its_mass_and_damping(m, d, Ts):
    """scipy's ZOH of 1/(m s² + d s) with little damping: the poles 1 and e^{−d Ts/m} are a near
    double root, which np.roots resolves only to ~1e-8 — the pole is read from the coefficients
    (the damping was 0.1–1 % off, or the plant not recognised)."""
    from scipy import signal

    from gpff_opt.plant.axis import rigid_body_of
    from gpff_opt.plant.lti import DiscreteTF

    nd, dd, _ = signal.cont2discrete(([1.0], [m, d, 0.0]), Ts, method="zoh")
    nd = np.trim_zeros(np.ravel(nd), "f")
    got = rigid_body_of(DiscreteTF(np.r_[np.zeros(3 - nd.size), nd], dd, Ts), Ts)
    assert got is not None
    assert abs(got[0] / m - 1) < 1e-6 and abs(got[1] / d - 1) < 1e-6


@pytest.mark.parametrize("m,d,Ts", [(5.644165347324515, 11.427101783352647, 8.290900335555713e-05),
                                    (0.8, 6.0, 5e-5), (3.0, 3.0, 4.9e-4)])
def test_a_rigid_body_through_scipy_ss2tf_is_recognised(m, d, Ts):
    """The ZOH state space of 1/(m s² + d s) turned into a transfer function by scipy's ss2tf
    (as a user writing a model file does) keeps its numerator only to ~1e-7 per coefficient;
    near Nyquist, where the two coefficients nearly cancel, that is a 1e-3 error of the frequency
    response — the plant is still the rigid body, read with its mass and damping."""
    from scipy import signal

    from gpff_opt.plant.axis import rigid_body_of
    from gpff_opt.plant.lti import DiscreteTF

    A = np.array([[0.0, 1.0], [0.0, -d / m]])
    B = np.array([[0.0], [1.0 / m]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), Ts, "zoh")
    num, den = (np.ravel(x) for x in signal.ss2tf(Ad, Bd, Cd, Dd))
    num[np.abs(num) < 1e-12 * np.max(np.abs(num))] = 0.0
    got = rigid_body_of(DiscreteTF(num, den, Ts), Ts)
    assert got is not None
    assert abs(got[0] / m - 1) < 1e-5 and abs(got[1] / d - 1) < 1e-5
