"""python-control and scipy.signal systems in and out (issue #12).

References: systems written independently in the test (the δ-convention difference equation,
the ZOH state space from python-control's own ``c2d``), python-control's own evaluation of
its transfer functions, and the library's native models.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy import signal

from gpff_opt.errors import InputError, InputTypeError, OptionalDependencyError
from gpff_opt.plant.axis import AxisPlant
from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import DiscreteTF, as_discrete_tf, mass_damper, ss_to_tf, to_control, to_scipy
from gpff_opt.reference import acceleration, aligned_basis, back_and_forth, velocity
from gpff_opt.tuning.ilcbf import ILCBFProblem
from gpff_opt.tuning.learning import ILCBF, learn

control = pytest.importorskip("control")

M, D, TS = 2.0, 10.0, 1e-4


@pytest.fixture(scope="module")
def ref():
    return back_and_forth(5e-3, v_max=0.5, a_max=50, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)


@pytest.fixture(scope="module")
def ctrl():
    return pid_lowpass(100.0, mass=M, Ts=TS)


def delta_plant_ss(m=M, d=D, Ts=TS):
    """m δ²y + d δy = u written out in z by hand: ((m/T² + d/T) z² − (2m/T² + d/T) z + m/T²) y = z² u,
    realised as a python-control StateSpace."""
    den = [m / Ts**2 + d / Ts, -(2 * m / Ts**2 + d / Ts), m / Ts**2]
    return control.ss(control.tf([1.0, 0.0, 0.0], den, Ts))


def zoh_plant_ss(m=M, d=D, Ts=TS):
    """1/(m s² + d s) as a continuous state space, sampled by python-control's c2d (ZOH)."""
    sysc = control.ss([[0.0, 1.0], [0.0, -d / m]], [[0.0], [1.0 / m]], [[1.0, 0.0]], [[0.0]])
    return control.c2d(sysc, Ts, "zoh")


def thetas(plant, nominal, basis, r, ctrl, n_trials=6):
    machine = LinearTrial(ClosedLoop(plant, ctrl), r, noise_std=0.0, seed=0)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(nominal, ctrl), basis, r, Ts=TS)
    return np.array(learn(machine, ILCBF(problem), n_trials=n_trials).theta)


# ------------------------------------------------------------------ the must-show
def test_state_space_plant_gives_the_same_theta_as_the_native_model(ref, ctrl):
    """δ convention: the machine and a (wrong) nominal model as python-control StateSpaces give
    the θ of every trial of the native mass_damper models to 1e-10."""
    basis = velocity(0) + acceleration(0)
    th_ss = thetas(delta_plant_ss(), delta_plant_ss(2.4, 7.0), basis, ref.r, ctrl, n_trials=15)
    th_native = thetas(mass_damper(M, D, TS), mass_damper(2.4, 7.0, TS), basis, ref.r, ctrl, n_trials=15)
    np.testing.assert_allclose(th_ss, th_native, rtol=1e-10, atol=0)
    np.testing.assert_allclose(th_native[-1], [D, M], rtol=1e-9)       # and both learn the machine


def test_zoh_state_space_plant_gives_the_same_theta_as_the_native_zoh_model(ref, ctrl):
    """ZOH: python-control's c2d state space against the library's exact ZOH mass–damper, each with
    the basis aligned to it; both learn the true m, d."""
    native = AxisPlant(M, D, 1.0, discretisation="zoh").linear_model(TS)
    native_nom = AxisPlant(2.4, 7.0, 1.0, discretisation="zoh").linear_model(TS)
    ss, ss_nom = zoh_plant_ss(), zoh_plant_ss(2.4, 7.0)
    basis = velocity(0) + acceleration(0)
    th_ss = thetas(ss, ss_nom, aligned_basis(basis, ss_nom), ref.r, ctrl, n_trials=15)
    th_native = thetas(native, native_nom, aligned_basis(basis, native_nom), ref.r, ctrl, n_trials=15)
    np.testing.assert_allclose(th_ss, th_native, rtol=1e-10, atol=0)
    th_eq = thetas(ss, ss, aligned_basis(basis, ss), ref.r, ctrl, n_trials=2)
    np.testing.assert_allclose(th_eq[-1], [D, M], rtol=1e-9)


# ------------------------------------------------------------------ round trips
def systems(ctrl):
    loop = ClosedLoop(mass_damper(M, D, TS), ctrl)
    return {"mass_damper": mass_damper(M, D, TS),
            "zoh": AxisPlant(M, D, 1.0, discretisation="zoh", delay=1.0).linear_model(TS),
            "controller": ctrl, "S": loop.sensitivity(), "SG0": loop.process_sensitivity(),
            "gain": DiscreteTF([3.0], [1.0], TS)}


@pytest.mark.parametrize("name", ["mass_damper", "zoh", "controller", "S", "SG0", "gain"])
def test_to_control_and_back_round_trips(name, ctrl):
    G = systems(ctrl)[name]
    C = to_control(G)
    assert isinstance(C, control.TransferFunction) and C.dt == TS and control.isdtime(C, strict=True)
    back = as_discrete_tf(C)
    np.testing.assert_allclose(back.num, G.num, rtol=1e-12, atol=0)
    np.testing.assert_allclose(back.den, G.den, rtol=1e-12, atol=1e-12)
    assert back.Ts == G.Ts
    # python-control's own evaluation of the exported coefficients equals numpy's of the same
    # expanded polynomials (in q⁻¹), to the conditioning of a double root at z = 1 evaluated at
    # 1 Hz: eps/(ω Ts)² ≈ 6e-10
    f = np.array([1.0, 30.0, 700.0, 4000.0])
    z = np.exp(2j * np.pi * f * TS)
    if name not in ("S", "SG0"):    # the expanded S, SG0 (four roots near z = 1) have no accurate evaluation
        np.testing.assert_allclose(C(z), np.polyval(G.num[::-1], 1 / z) / np.polyval(G.den[::-1], 1 / z), rtol=1e-9)
    # the state-space form keeps the factors: python-control's evaluation equals the library's
    # factored frequency response (the expanded S is only ~1e-5 accurate at 1 Hz)
    S = to_control(G, form="ss")
    assert isinstance(S, control.StateSpace) and S.dt == TS
    np.testing.assert_allclose(S(z), G.freqresp(f), rtol=1e-9)
    # scipy likewise
    np.testing.assert_allclose(as_discrete_tf(to_scipy(G)).num, G.num, rtol=1e-12, atol=0)


def test_loop_exports_its_five_transfer_functions(ctrl):
    loop = ClosedLoop(mass_damper(M, D, TS), ctrl)
    parts = to_control(loop)
    assert set(parts) == {"plant", "controller", "sensitivity", "process_sensitivity", "complementary_sensitivity"}
    f = np.array([2.0, 90.0, 1500.0])
    z = np.exp(2j * np.pi * f * TS)
    assert all(isinstance(v, control.TransferFunction) for v in parts.values())
    # python-control's own algebra on the exported parts gives the library's S and SG0 (state
    # spaces: python-control's transfer-function algebra expands S, accurate to only ~1e-4 at 2 Hz)
    parts = to_control(loop, form="ss")
    P, Cc = parts["plant"], parts["controller"]
    np.testing.assert_allclose(control.feedback(1, P * Cc)(z), loop.sensitivity().freqresp(f), rtol=1e-8)
    np.testing.assert_allclose(control.feedback(P, Cc)(z), loop.process_sensitivity().freqresp(f), rtol=1e-8)
    np.testing.assert_allclose(parts["sensitivity"](z) + parts["complementary_sensitivity"](z), 1.0, rtol=1e-9)
    sp = to_scipy(loop)
    assert all(isinstance(v, signal.TransferFunction) and v.dt == TS for v in sp.values())
    # the method on the loop is the same export
    meth = loop.to_control(form="ss")
    np.testing.assert_allclose(meth["sensitivity"](z), parts["sensitivity"](z), rtol=0, atol=0)


def test_state_space_numerator_keeps_its_digits():
    """The ZOH mass–damper's numerator (~1e-9) from python-control's state space matches the
    closed-form ZOH to rounding; scipy's ss2tf loses about eight digits here."""
    exact = AxisPlant(M, D, 1.0, discretisation="zoh").linear_model(TS)
    ss = zoh_plant_ss()
    num, den = ss_to_tf(ss.A, ss.B, ss.C, ss.D)
    np.testing.assert_allclose(num, exact.num, rtol=1e-12, atol=0)
    np.testing.assert_allclose(den, exact.den, rtol=1e-14, atol=0)
    with np.errstate(all="ignore"):
        b_scipy, _ = signal.ss2tf(ss.A, ss.B, ss.C, ss.D)
    assert np.max(np.abs(np.ravel(b_scipy)[1:] / exact.num[1:] - 1)) > 1e-10     # why ss_to_tf exists
    # the scipy dlti state space goes through the same path
    G = as_discrete_tf(signal.dlti(ss.A, ss.B, ss.C, ss.D, dt=TS))
    np.testing.assert_allclose(G.num, exact.num, rtol=1e-12, atol=0)


# ------------------------------------------------------------------ refusals
def test_continuous_mimo_and_unknown_systems_are_refused_by_name():
    with pytest.raises(InputError, match="plant.*continuous"):
        as_discrete_tf(control.tf([1.0], [M, D, 0.0]), name="plant")
    with pytest.raises(InputError, match="discretise it first"):
        as_discrete_tf(control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]]))
    with pytest.raises(InputError, match="SISO"):
        as_discrete_tf(control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), TS))
    with pytest.raises(InputError, match="Ts"):
        as_discrete_tf(zoh_plant_ss(), Ts=2 * TS)
    with pytest.raises(InputTypeError, match="DiscreteTF or a ClosedLoop"):
        to_control("G")
    # dt=True (unspecified sampling time) takes Ts from the caller
    G = as_discrete_tf(control.ss(zoh_plant_ss().A, zoh_plant_ss().B, zoh_plant_ss().C, zoh_plant_ss().D, True), Ts=TS)
    assert G.Ts == TS


def test_missing_python_control_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)          # import control → ImportError
    G = mass_damper(M, D, TS)
    with pytest.raises(OptionalDependencyError, match="pip install control") as exc:
        G.to_control()
    assert isinstance(exc.value, ImportError)
    with pytest.raises(OptionalDependencyError):
        to_control(ClosedLoop(G, pid_lowpass(100.0, mass=M, Ts=TS)))
