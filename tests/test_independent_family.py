"""The independent machine family of the diagnosis benchmark (benchmarks/independent_family.py).

Its physics is checked against references that share no code with it: scipy.signal's ZOH and
bilinear discretisations, scipy.integrate.solve_ivp, closed-form static errors and the
characteristic polynomial of the sampled loop.  The benchmark itself is not run here.
"""

from __future__ import annotations

import ast
import copy
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import independent_family as fam  # noqa: E402


def _machine(kind="pd", Ts=1.25e-4, delay=0.0, m=2.0, d=12.0, fc=120.0, effects=None, offset=0.0):
    ctrl = fam.design_controller(kind, m, d, fc, Ts)
    return fam.Machine(Ts=Ts, mass=m, damping=d, gain=1.0, delay=delay, controller=ctrl, m_nom=m, d_nom=d,
                       delay_nom=delay, plant_file="zoh", x_lo=0.0, x_hi=0.2, resolution=1e-9, noise_std=0.0,
                       offset_force=offset, effects=dict(effects or {}))


def _move(mach, N=2000, D=0.01, T=0.06, n_tr=2):
    r, rd, rdd = fam.reference("poly7", D, T, mach.Ts, N)
    R = np.column_stack([r * (1 if i % 2 == 0 else -1) for i in range(n_tr)])
    F = np.column_stack([(mach.m_nom * rdd + mach.d_nom * rd) * (1 if i % 2 == 0 else -1) for i in range(n_tr)])
    return R, F


def _discrete_loop(mach, rho, R, F):
    """Sampled loop from scipy.signal.cont2discrete (ZOH) and the controller's state space
    (scipy.signal.tf2ss), integer delay n: the force of u(k) acts on [t_{k+n}, t_{k+n+1})."""
    A = np.array([[0.0, 1.0], [0.0, -mach.damping / mach.mass]])
    B = np.array([[0.0], [mach.gain / mach.mass]])
    Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), mach.Ts, "zoh")
    num, den = mach.controller["num"], mach.controller["den"]
    n = max(len(num), len(den))
    Ac, Bc, Cc, Dc = scipy.signal.tf2ss(np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den))))
    nd = int(round(mach.delay))
    N, n_tr = R.shape
    E = np.empty((N, n_tr))
    for j in range(n_tr):
        x = np.array([rho[j], 0.0])
        xc = np.zeros(Ac.shape[0])
        U = []
        for k in range(N):
            e = R[k, j] - (x[0] - rho[j])
            E[k, j] = e
            U.append(F[k, j] + float((Cc @ xc)[0] + Dc[0, 0] * e))
            xc = Ac @ xc + Bc[:, 0] * e
            uk = U[k - nd] if k - nd >= 0 else 0.0
            x = Ad @ x + Bd[:, 0] * uk
    return E


@pytest.mark.parametrize("kind,delay", [("pd", 0.0), ("pid", 1.0), ("pi-lead", 2.0)])
def test_linear_loop_equals_cont2discrete_zoh(kind, delay):
    mach = _machine(kind, delay=delay)
    rho = np.array([0.0, 0.013])
    R, F = _move(mach)
    F = F * 1.1                                 # leave a tracking error
    sim = fam.simulate(mach, rho, R, F, None, settle=0.0, noise=False, quantise=False)
    ref = _discrete_loop(mach, rho, R, F)
    scale = np.max(np.abs(ref))
    assert scale > 1e-7
    assert np.max(np.abs(sim["e"] - ref)) <= 1e-9 * scale


def _solve_ivp_reference(mach, rho, r, f, N):
    """One trial integrated interval by interval with solve_ivp (DOP853, rtol 1e-12); the
    amplifier force of u(j) on [t_j + τ, t_{j+1} + τ), ripple, cogging, Coulomb/Stribeck forces."""
    e_ = mach.effects
    Ts = mach.Ts
    nd, al = int(math.floor(mach.delay)), mach.delay - math.floor(mach.delay)

    def rhs(t, s, u):
        x, v = s
        F = mach.gain * u
        if "force_constant_ripple" in e_:
            p = e_["force_constant_ripple"]
            F *= 1 + p["amplitude"] * math.sin(2 * math.pi * x / p["pitch"] + p["phase"])
        if "cogging" in e_:
            p = e_["cogging"]
            F -= p["amplitude"] * math.sin(2 * math.pi * x / p["pitch"] + p["phase"])
        if "coulomb_friction" in e_:
            p = e_["coulomb_friction"]
            F -= p["level"] * math.tanh(v / p["v_eps"])
        if "stribeck_friction" in e_:
            p = e_["stribeck_friction"]
            F -= (p["coulomb"] + (p["static"] - p["coulomb"]) * math.exp(-(v / p["v_stribeck"]) ** 2)) \
                * math.tanh(v / p["v_eps"])
        return [v, (F - mach.damping * v) / mach.mass]

    b, a = mach.controller["num"], mach.controller["den"]
    x0, u0, e0 = fam.equilibrium(mach, np.array([rho]), np.array([mach.gain]))
    s = np.array([x0[0], 0.0])
    eh, ch, U, E = [e0[0]] * len(b), [u0[0]] * (len(a) - 1), [], []
    for k in range(N):
        e = r[k] - (s[0] - rho)
        eh = [e] + eh[:-1]
        uc = (np.dot(b, eh) - np.dot(a[1:], ch)) / a[0]
        ch = ([uc] + ch)[:len(a) - 1]
        U.append(f[k] + uc)
        E.append(e)
        seg = [(al * Ts, k - nd - 1), ((1 - al) * Ts, k - nd)] if al > 0 else [(Ts, k - nd)]
        for h, j in seg:
            uh = U[j] if j >= 0 else u0[0]
            sol = scipy.integrate.solve_ivp(rhs, (0.0, h), s, method="DOP853", rtol=1e-12, atol=1e-16, args=(uh,))
            s = sol.y[:, -1]
    return np.array(E)


@pytest.mark.parametrize("case", ["ripple+cogging+coulomb, pd, delay 0.6", "stribeck, pid, delay 1.3"])
def test_nonlinear_machine_with_fractional_delay_matches_solve_ivp(case):
    if case.startswith("ripple"):
        eff = {"force_constant_ripple": {"amplitude": 0.04, "pitch": 0.02, "phase": 0.3},
               "cogging": {"amplitude": 0.8, "pitch": 0.015, "phase": -1.0},
               "coulomb_friction": {"level": 0.6, "v_eps": 1e-4}}
        mach = _machine("pd", Ts=2e-4, delay=0.6, fc=80.0, effects=eff)
        N, D, T = 800, 0.005, 0.03
    else:
        eff = {"stribeck_friction": {"coulomb": 0.5, "static": 1.2, "v_stribeck": 2e-3, "v_eps": 1e-4}}
        mach = _machine("pid", Ts=2.5e-4, delay=1.3, fc=60.0, effects=eff)
        N, D, T = 480, 0.003, 0.012
    R, F = _move(mach, N=N, D=D, T=T, n_tr=1)
    rho = 0.031
    sim = fam.simulate(mach, np.array([rho]), R, F, None, settle=0.0, noise=False, quantise=False)
    ref = _solve_ivp_reference(mach, rho, R[:, 0], F[:, 0], N)
    assert np.max(np.abs(ref)) > 1e-6
    assert np.max(np.abs(sim["e"][:, 0] - ref)) <= 1e-6 * np.max(np.abs(ref))


def test_static_error_of_pd_is_force_over_kp():
    F0 = 3.0
    mach = _machine("pd", offset=F0)
    kp = float(np.sum(mach.controller["num"]) / np.sum(mach.controller["den"]))
    # the continuous design's static gain is the Tustin C(1): K of the lead
    assert kp == pytest.approx(mach.controller["num_s"][-1] / mach.controller["den_s"][-1], rel=1e-12)
    N = 400
    sim = fam.simulate(mach, np.array([0.1]), np.zeros((N, 1)), np.zeros((N, 1)), None, settle=0.05,
                       noise=False, quantise=False)
    assert sim["e"][:, 0] == pytest.approx(np.full(N, -F0 / kp), rel=1e-9)
    assert sim["x"][:, 0] == pytest.approx(np.full(N, 0.1 + F0 / kp), rel=1e-12)


@pytest.mark.parametrize("kind", ["pd", "pid", "pi-lead"])
def test_equilibrium_start_has_no_drift_at_rest(kind):
    eff = {"cogging": {"amplitude": 1.5, "pitch": 0.03, "phase": 0.4},
           "cable_slab": {"k_mid": 150.0, "k_slope": -600.0, "x_mid": 0.07},
           "force_constant_ripple": {"amplitude": 0.03, "pitch": 0.05, "phase": 1.0},
           "encoder_error": {"amplitude": 5e-7, "pitch": 0.004, "phase": 0.2}}
    mach = _machine(kind, delay=1.0, effects=eff, offset=0.0 if kind == "pd" else 1.0)
    rho = np.array([0.0123, 0.101, 0.18])
    N = 500
    sim = fam.simulate(mach, rho, np.zeros((N, 3)), np.zeros((N, 3)), None, settle=0.0, noise=False, quantise=False)
    drift = np.max(np.abs(sim["x"] - sim["x"][0]))
    assert drift <= 1e-13
    if kind == "pd":   # a static error, as large as the static force at ρ over k_p
        kp = float(np.sum(mach.controller["num"]) / np.sum(mach.controller["den"]))
        F = -eff["cogging"]["amplitude"] * np.sin(2 * np.pi * sim["x"][0] / 0.03 + 0.4) \
            - (150.0 * (sim["x"][0] - 0.07) - 300.0 * (sim["x"][0] - 0.07) ** 2)
        rip = 1 + 0.03 * np.sin(2 * np.pi * sim["x"][0] / 0.05 + 1.0)
        assert np.all(np.abs(sim["e"][0]) > 1e-6)
        np.testing.assert_allclose(sim["e"][0], -F / (kp * rip), rtol=1e-9)
    else:              # the integrator holds the force; the encoder reads ρ
        np.testing.assert_allclose(sim["e"][0], 0.0, atol=1e-15)


def test_delay_shifts_the_open_loop_response_exactly():
    base = _machine("pd", Ts=1e-4)
    zero = {"kind": "none", "num": np.array([0.0]), "den": np.array([1.0]), "integral": False, "fc": 0.0}
    N = 300
    f = np.zeros((N, 1))
    f[20:60, 0] = 1.0
    f[60:100, 0] = -1.0
    out = {}
    for tau in (0.0, 1.0, 3.0, 0.5):
        mach = copy.deepcopy(base)
        mach.controller, mach.delay = zero, tau
        out[tau] = fam.simulate(mach, np.zeros(1), np.zeros((N, 1)), f, None, settle=0.0, noise=False,
                                quantise=False)["x"][:, 0]
    np.testing.assert_allclose(out[1.0][1:], out[0.0][:-1], rtol=0, atol=1e-18)
    np.testing.assert_allclose(out[3.0][3:], out[0.0][:-3], rtol=0, atol=1e-18)
    # half a sample: the ZOH response of x to a pulse, shifted in continuous time (closed form)
    m, d = base.mass, base.damping

    def step_resp(t):     # x(t) for a unit force step at t = 0 on m ẍ + d ẋ = F
        t = np.maximum(t, 0.0)
        return (t / d - m / d**2 * (1 - np.exp(-d * t / m)))

    t = np.arange(N) * base.Ts
    x = np.zeros(N)
    for k in range(N):
        df = f[k, 0] - (f[k - 1, 0] if k else 0.0)
        if df:
            x += df * step_resp(t - k * base.Ts - 0.5 * base.Ts)
    np.testing.assert_allclose(out[0.5], x, rtol=0, atol=1e-12 * np.max(np.abs(x)))


def test_closed_loop_poles_match_characteristic_polynomial():
    mach = _machine("pid", delay=2.0)
    A = np.array([[0.0, 1.0], [0.0, -mach.damping / mach.mass]])
    B = np.array([[0.0], [mach.gain / mach.mass]])
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), mach.Ts, "zoh")
    nP, dP = scipy.signal.ss2tf(Ad, Bd, Cd, Dd)          # descending z
    nC, dC = mach.controller["num"], mach.controller["den"]  # ascending q⁻¹ = descending z, same length
    char = np.polyadd(np.polymul(np.polymul(dP, dC), [1.0, 0.0, 0.0]), np.polymul(nP[0], nC))
    ref = np.sort_complex(np.roots(char))
    got = fam.closed_loop_poles(mach)
    got = np.sort_complex(got[np.abs(got) > 1e-9])
    np.testing.assert_allclose(np.sort(np.abs(got)), np.sort(np.abs(ref[np.abs(ref) > 1e-9])), rtol=1e-7)
    assert np.max(np.abs(got)) < 1.0


@pytest.mark.parametrize("kind", ["pd", "pid", "pi-lead"])
def test_tustin_equals_scipy_bilinear_and_crossover(kind):
    m, d, fc, Ts = 1.5, 9.0, 90.0, 1e-4
    c = fam.design_controller(kind, m, d, fc, Ts)
    bz, az, _ = scipy.signal.cont2discrete((c["num_s"], c["den_s"]), Ts, method="bilinear")
    bz = np.ravel(bz)
    bz, az = np.pad(bz, (len(az) - len(bz), 0)), np.asarray(az)
    np.testing.assert_allclose(c["num"], bz / az[0], rtol=1e-9, atol=1e-9 * np.max(np.abs(bz / az[0])))
    np.testing.assert_allclose(c["den"], az / az[0], rtol=1e-9, atol=1e-12)
    w = 2 * np.pi * fc
    G = 1.0 / (m * (1j * w) ** 2 + d * 1j * w)
    assert abs(np.polyval(c["num_s"], 1j * w) / np.polyval(c["den_s"], 1j * w) * G) == pytest.approx(1.0, rel=1e-12)
    assert c["integral"] == (kind != "pd")


def test_scurve_and_poly7_references():
    Ts, N = 1e-4, 4000
    for kind in ("poly7", "scurve"):
        r, rd, rdd = fam.reference(kind, 0.02, 0.12, Ts, N)
        t = np.arange(N) * Ts
        assert np.all(r[t < 0.035] == 0.0)                       # dwell before the move
        assert np.max(r) == pytest.approx(0.02, rel=1e-12)
        assert abs(r[-1]) < 1e-15 and np.all(rd[-int(0.03 / Ts):] == 0.0)
        # derivatives agree with the samples (central differences)
        np.testing.assert_allclose(np.gradient(r, Ts)[1:-1], rd[1:-1], atol=2e-3 * np.max(np.abs(rd)))
        np.testing.assert_allclose(np.gradient(rd, Ts)[1:-1], rdd[1:-1], atol=2e-2 * np.max(np.abs(rdd)))


def test_cases_are_deterministic_and_readable_by_the_library(tmp_path):
    from gpff_opt.io import load_trials

    spec = {"family": "independent", "kind": "pair", "effects": ["cogging", "cable_slab"], "seed": 12, "quick": True,
            "signatures": False}
    a, b = fam.make_case(spec), fam.make_case(spec)
    for k in ("e", "u", "r", "f", "position"):
        assert np.array_equal(a["trials"][k], b["trials"][k])
    c = fam.make_case({**spec, "seed": 13})
    assert not np.array_equal(a["trials"]["e"], c["trials"]["e"]) or a["trials"]["e"].shape != c["trials"]["e"].shape
    paths = fam.write_case(a, tmp_path / "case")
    ts = load_trials(paths["trials"])
    assert ts.n_trials == 20
    np.testing.assert_array_equal(ts[3].e[:, 0], a["trials"]["e"][3, :, 0])
    assert np.all(ts[0].r[0] == 0.0)
    doc = json.loads(Path(paths["model"]).read_text())
    sha = doc.pop("sha256")
    assert sha == hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    assert doc["format"] == "gpff-model" and doc["version"] == 2
    truth = json.loads(Path(paths["truth"]).read_text())
    assert [e["name"] for e in truth["effects"]] == ["cogging", "cable_slab"]
    # the trials start at rest at the machine's equilibrium: a PD loop holds a static error there
    e0 = a["trials"]["e"][:, 0, 0]
    if not a["machine"].integral:
        assert np.max(np.abs(e0)) > 5 * a["machine"].noise_std


def test_generator_imports_no_library_code():
    src = (ROOT / "benchmarks" / "independent_family.py").read_text()
    mods = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            mods.add(node.module or "")
    assert not any(m.startswith("gpff_opt") or m.startswith("problems") for m in mods), mods
    assert {m.split(".")[0] for m in mods} <= {"__future__", "argparse", "copy", "hashlib", "json", "math", "dataclasses",
                                               "pathlib", "typing", "numpy", "scipy"}


@pytest.mark.parametrize("kind,delay,plant", [("pd", 0.0, "zoh"), ("pi-lead", 0.5, "zoh"), ("pid", 1.0, "tf"),
                                              ("pd", 1.5, "tf")])
def test_library_model_file_reproduces_the_independent_linear_machine(tmp_path, kind, delay, plant):
    """The contract's timing convention, checked from both sides: the model file the generator
    writes, loaded by the library, predicts the generator's linear machine (no effects, no noise)."""
    from gpff_opt.diagnosis import load_model

    mach = _machine(kind, delay=delay)
    mach.plant_file = plant
    R, F = _move(mach, n_tr=1)
    F = F * 1.1
    sim = fam.simulate(mach, np.array([0.05]), R, F, None, settle=0.0, noise=False, quantise=False)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(fam.model_document(mach, "check")))
    e, _ = load_model(path).fast_loop().simulate(R[:, None, :], F[:, None, :])
    # a "tf" plant carries its polynomial coefficients' rounding (poles near z = 1: ~1e-7 of e)
    tol = 1e-8 if plant == "zoh" else 1e-6
    assert np.max(np.abs(e[:, 0, 0] - sim["e"][:, 0])) <= tol * np.max(np.abs(sim["e"]))
