"""The nominal model's discretisation against the finite-difference basis (issue #12).

References are independent of the code under test: the continuous plant 1/(m s² + d s)
discretised by scipy's ``cont2discrete`` (and python-control's ``c2d`` where installed), the
true m and d, exact shifts of numpy differences, and scipy's ``dlsim`` of the sampled plant.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import signal

from gpff_opt.errors import InputError
from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import DiscreteTF, as_discrete_tf, mass_damper
from gpff_opt.reference import (AlignedTerm, DiscretisationMismatchWarning, aligned_basis, check_alignment,
                                acceleration, back_and_forth, coulomb, velocity)
from gpff_opt.reference.basis import basis_from_dict, basis_to_dict
from gpff_opt.tuning.ilcbf import ILCBFProblem
from gpff_opt.tuning.learning import ILCBF, learn

M, D, TS = 2.0, 10.0, 1e-4
TRUE = np.array([D, M])                       # θ = [velocity (N·s/m), acceleration (kg)]


@pytest.fixture(scope="module")
def ref():
    return back_and_forth(5e-3, v_max=0.5, a_max=50, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)


@pytest.fixture(scope="module")
def ctrl():
    return pid_lowpass(100.0, mass=M, Ts=TS)


def scipy_zoh(m=M, d=D, Ts=TS):
    """1/(m s² + d s) sampled with a zero-order hold by scipy, as a state space (A, B, C, D)."""
    A = np.array([[0.0, 1.0], [0.0, -d / m]])
    B = np.array([[0.0], [1.0 / m]])
    return signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), Ts, "zoh")[:4]


def zoh_plants():
    """The ZOH plant from independent discretisations (scipy state space and transfer function,
    python-control when installed)."""
    Ad, Bd, Cd, Dd = scipy_zoh()
    out = {"scipy-ss": signal.dlti(Ad, Bd, Cd, Dd, dt=TS)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                   # scipy's BadCoefficients on the small numerator
        b, a, _ = signal.cont2discrete(([1.0], [M, D, 0.0]), TS, "zoh")
        out["scipy-tf"] = signal.dlti(np.ravel(b), a, dt=TS)
    try:
        import control
    except ImportError:
        pass
    else:
        out["control-tf"] = control.c2d(control.tf([1.0], [M, D, 0.0]), TS, "zoh")
    return out


def learned(plant, nominal, basis, r, ctrl, n_trials=6):
    """θ after ILCBF (closed form, noise-free) and the final error (m)."""
    machine = LinearTrial(ClosedLoop(plant, ctrl), r, noise_std=0.0, seed=0)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(nominal, ctrl), basis, r, Ts=TS)
    hist = learn(machine, ILCBF(problem), n_trials=n_trials)
    e = machine(problem.psi.force(hist.theta_final)).e
    return np.asarray(hist.theta_final), float(np.linalg.norm(e))


# ------------------------------------------------------------------ the must-show
@pytest.mark.parametrize("source", list(zoh_plants()))
def test_zoh_plant_with_nominal_equal_to_plant_recovers_m_and_d(source, ref, ctrl):
    G = as_discrete_tf(zoh_plants()[source])
    basis = aligned_basis(velocity(0) + acceleration(0), G)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DiscretisationMismatchWarning)     # the aligned basis does not warn
        theta, e = learned(G, G, basis, ref.r, ctrl)
    np.testing.assert_allclose(theta, TRUE, rtol=1e-6)
    assert e < 1e-12 * np.linalg.norm(ref.r)
    # the plain δ basis on the same plant is biased (the issue: damping ≈ 1 instead of 10) and warns
    with pytest.warns(DiscretisationMismatchWarning, match="aligned_basis"):
        theta_plain, e_plain = learned(G, G, velocity(0) + acceleration(0), ref.r, ctrl)
    assert abs(theta_plain[0] / D - 1) > 0.5 and e_plain > 1e6 * e


def test_zoh_plant_with_another_nominal_is_still_learned_closely(ref, ctrl):
    """A nominal ZOH model with other m, d (2.4 kg, 7 N·s/m): the aligned filter depends on
    d₀/m₀ only weakly; measured 1.0e-4 relative and ‖e‖ 2e-9 m (plain basis: 0.9, 1.7e-4 m)."""
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    Ad, Bd, Cd, Dd = scipy_zoh(2.4, 7.0)
    nominal = as_discrete_tf(signal.dlti(Ad, Bd, Cd, Dd, dt=TS))
    theta, e = learned(G, nominal, aligned_basis(velocity(0) + acceleration(0), nominal), ref.r, ctrl)
    np.testing.assert_allclose(theta, TRUE, rtol=1e-3)
    with pytest.warns(DiscretisationMismatchWarning):
        _, e_plain = learned(G, nominal, velocity(0) + acceleration(0), ref.r, ctrl)
    assert e < 1e-4 * e_plain


@pytest.mark.parametrize("m, d, Ts", [(M, D, TS), (0.5, 0.0, 1e-4), (10.0, 400.0, 5e-4), (1.0, 1e-3, 1.25e-4),
                                     (3.0, 50.0, 1e-3)])
def test_aligned_force_at_the_nominal_parameters_makes_the_sampled_plant_hit_every_reference_sample(m, d, Ts):
    """Ψ̃(r)θ₀ is the exact inverse of the ZOH plant: simulated by scipy.signal.dlsim (state
    space from cont2discrete), the position samples equal r — also undamped (the ZOH zero on the
    unit circle, z = −1) and heavily damped."""
    r = back_and_forth(5e-3, v_max=0.5, a_max=50, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.02)
    Ad, Bd, Cd, Dd = scipy_zoh(m, d, Ts)
    G = as_discrete_tf(signal.dlti(Ad, Bd, Cd, Dd, dt=Ts))
    f = aligned_basis(velocity(0) + acceleration(0), G).evaluate(r).force([d, m])[:, 0]
    _, y, _ = signal.dlsim((Ad, Bd, Cd, Dd, Ts), f)
    np.testing.assert_allclose(y[:, 0], r.r[:, 0], rtol=0, atol=1e-12 * np.abs(r.r).max())


def test_tustin_plant_is_detected_and_recovered(ref, ctrl):
    control = pytest.importorskip("control")
    G = as_discrete_tf(control.c2d(control.tf([1.0], [M, D, 0.0]), TS, "tustin"))
    (rep,) = check_alignment(G, velocity(0) + acceleration(0))
    assert rep.kind == "tustin" and not rep.aligned
    assert rep.lag == pytest.approx(1.0, abs=1e-12)              # (1 + q⁻¹)²/4: one sample at DC
    theta, e = learned(G, G, aligned_basis(velocity(0) + acceleration(0), G), ref.r, ctrl)
    np.testing.assert_allclose(theta, TRUE, rtol=1e-6)


# ------------------------------------------------------------------ delays and zeros
def test_extra_delay_gives_the_time_shifted_basis_exact_for_any_parameters(ref):
    G = mass_damper(M, D, TS) * DiscreteTF([0.0, 0.0, 1.0], [1.0], TS)    # two samples of delay
    (rep,) = check_alignment(G, velocity(0) + acceleration(0))
    assert rep.kind == "delay" and rep.lag == 2.0 and not rep.aligned
    basis = aligned_basis(velocity(0) + acceleration(0), G)
    assert all(isinstance(t, AlignedTerm) and t.advance == 2 and not t.den for t in basis.terms)
    # reference: numpy differences of r held at rest before and after, shifted by two samples
    r = np.concatenate([np.zeros(50), ref.r[:, 0]])
    rr = np.concatenate([r, [r[-1]] * 2])
    v = np.diff(rr, prepend=rr[0]) / TS
    a = np.diff(v, prepend=0.0) / TS
    psi = basis.evaluate(r[:, None], TS)
    np.testing.assert_allclose(psi.values[:, 0], v[2:], rtol=0, atol=1e-12 * np.abs(v).max())
    np.testing.assert_allclose(psi.values[:, 1], a[2:], rtol=0, atol=1e-12 * np.abs(a).max())


def test_delay_and_nonminimum_phase_zero_are_recovered_with_a_reference_that_starts_at_rest(ref, ctrl):
    md = mass_damper(M, D, TS)
    r = np.concatenate([np.zeros((100, 1)), ref.r])
    plants = {"delay": md * DiscreteTF([0.0, 0.0, 1.0], [1.0], TS),
              # numerator −2 b₀ (1 − 1.5 q⁻¹): a zero at z = 1.5, inverted anti-causally
              "zero-outside": DiscreteTF.from_factors([[1.0, -1.5]], [md.den], TS, gain=-2.0 * md.num[0])}
    for name, G in plants.items():
        basis = aligned_basis(velocity(0) + acceleration(0), G)
        with warnings.catch_warnings():
            warnings.simplefilter("error", DiscretisationMismatchWarning)
            theta, e = learned(G, G, basis, r, ctrl)
        np.testing.assert_allclose(theta, TRUE, rtol=1e-9, err_msg=name)
        # the force reproduces r through the plant (scipy lfilter of the expanded model)
        f = basis.evaluate(r, TS).force(TRUE)[:, 0]
        np.testing.assert_allclose(signal.lfilter(G.num, G.den, f), r[:, 0], rtol=0, atol=1e-11 * np.abs(r).max())


@pytest.mark.parametrize("delay", [0.37, 1.0, 1.5])
def test_zoh_plant_behind_a_computational_delay_recovers_m_and_d(delay, ref, ctrl):
    """The exact ZOH with a (fractional) computational delay: m, d are read from the poles and the
    DC gain, the aligned basis recovers them.  A fractional delay puts a numerator zero outside the
    unit circle (z ≈ −3.6 at 0.37 samples), inverted anti-causally: the reference starts at rest
    for 100 samples, room for that pre-actuation."""
    from gpff_opt.plant.axis import AxisPlant

    G = AxisPlant(M, D, 1.0, discretisation="zoh", delay=delay).linear_model(TS)
    r = np.concatenate([np.zeros((100, 1)), ref.r])
    (rep,) = check_alignment(G, velocity(0) + acceleration(0))
    assert not rep.aligned and rep.lag == pytest.approx(1.5 + delay, abs=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DiscretisationMismatchWarning)
        theta, e = learned(G, G, aligned_basis(velocity(0) + acceleration(0), G), r, ctrl, n_trials=3)
    np.testing.assert_allclose(theta, TRUE, rtol=1e-9)


def test_reference_moving_before_the_delay_allows_is_warned(ref):
    G = mass_damper(M, D, TS) * DiscreteTF([0.0, 0.0, 1.0], [1.0], TS)
    basis = aligned_basis(velocity(0) + acceleration(0), G)
    with pytest.warns(DiscretisationMismatchWarning, match="at rest for at least 1 sample"):
        basis.evaluate(ref)                           # back_and_forth moves from sample 1 on


# ------------------------------------------------------------------ detection and warnings
def test_matched_models_do_not_warn(ref, ctrl):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DiscretisationMismatchWarning)
        G = mass_damper(M, D, TS)
        ILCBFProblem.from_closed_loop(ClosedLoop(G, ctrl), velocity(0) + acceleration(0), ref)
        (rep,) = check_alignment(ClosedLoop(G, ctrl), velocity(0) + acceleration(0) + coulomb(0))
        assert rep.aligned and rep.kind == "delta" and rep.lag == 0.0 and rep.message == ""
        # a δ-convention model through python-control's state space (read exactly) is still matched
        control = pytest.importorskip("control")
        (rep,) = check_alignment(control.ss(G.to_control()), velocity(0) + acceleration(0))
        assert rep.aligned
        # aligning a matched model changes nothing
        assert aligned_basis(velocity(0) + acceleration(0), G) == velocity(0) + acceleration(0)


def test_mismatch_message_names_the_discretisation_the_lag_and_the_fix(ref, ctrl):
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    with pytest.warns(DiscretisationMismatchWarning) as rec:
        ILCBFProblem.from_closed_loop(ClosedLoop(G, ctrl), velocity(0) + acceleration(0), ref)
    msg = str(rec[0].message)
    assert "zero-order-hold" in msg and "m = 2," in msg and "d = 10" in msg and "1.5 samples" in msg
    assert "aligned_basis(basis, nominal)" in msg and "mass_damper" in msg
    assert rec[0].filename == __file__                # points at the caller of from_closed_loop
    (rep,) = check_alignment(G, velocity(0) + acceleration(0))
    # the numerator's group delay at z = 1, Σ k b_k / Σ b_k, from scipy's ss2tf (which carries
    # ~1e-8 relative rounding in this small numerator)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b, _ = signal.ss2tf(*scipy_zoh())
    b = np.ravel(b)
    assert rep.lag == pytest.approx(np.dot(np.arange(b.size), b) / b.sum(), rel=1e-7)


def test_basis_aligned_to_another_model_is_detected():
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    other = mass_damper(M, D, TS) * DiscreteTF([0.0, 1.0], [1.0], TS)
    basis = aligned_basis(velocity(0) + acceleration(0), other)
    (rep,) = check_alignment(G, basis)
    assert not rep.aligned and "aligned to a model" in rep.message
    (rep,) = check_alignment(G, aligned_basis(basis, G))         # re-aligned from the base terms
    assert rep.aligned and rep.kind == "aligned"


def test_two_axes_only_the_mismatched_axis_is_aligned(ref):
    md = mass_damper(M, D, TS)
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    basis = velocity(0) + acceleration(0) + velocity(1) + acceleration(1) + coulomb(1)
    reps = check_alignment([md, G], basis)
    assert [r.aligned for r in reps] == [True, False]
    out = aligned_basis(basis, [md, G])
    assert out.names == basis.names and out.units == basis.units
    assert [type(t).__name__ for t in out.terms] == ["DerivativeTerm", "DerivativeTerm", "AlignedTerm",
                                                     "AlignedTerm", "CoulombTerm"]
    assert all(r.aligned for r in check_alignment([md, G], out))


# ------------------------------------------------------------------ storage and errors
def test_aligned_basis_saves_and_loads_bit_identically(ref):
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    basis = aligned_basis(velocity(0) + acceleration(0) + coulomb(0), G)
    import json

    back = basis_from_dict(json.loads(json.dumps(basis_to_dict(basis))))
    assert back == basis
    np.testing.assert_array_equal(back.evaluate(ref).values, basis.evaluate(ref).values)


def test_explicit_theta0_and_errors():
    G = as_discrete_tf(zoh_plants()["scipy-ss"])
    vb = velocity(0) + acceleration(0)
    a = aligned_basis(vb, G, theta0={"velocity[0]": D, "acceleration[0]": M})
    b = aligned_basis(vb, G)                                      # "auto": the same m, d
    for ta, tb in zip(a.terms, b.terms):
        np.testing.assert_allclose(ta.den[1], tb.den[1], rtol=1e-12)
    n = aligned_basis(vb, G, theta0=None)                          # numerator only: A = q b̃(1)/b̃
    assert n.terms[0].num == () and len(n.terms[0].den) == 1
    with pytest.raises(InputError, match="theta0: unknown parameter"):
        aligned_basis(vb, G, theta0={"mass": 2.0})
    with pytest.raises(InputError, match="theta0: expected 2 values"):
        aligned_basis(vb, G, theta0=[1.0])
    with pytest.raises(InputError, match="finite-difference"):
        aligned_basis(vb.with_derivatives("analytic"), G)
    with pytest.raises(InputError, match="2 inputs but 1 plant"):
        aligned_basis(vb + velocity(1), [G])


def test_aligned_term_refuses_bad_arguments_by_name():
    with pytest.raises(TypeError, match="base: expected a DerivativeTerm"):
        AlignedTerm(coulomb(0))
    with pytest.raises(InputError, match="gain: expected a finite non-zero"):
        AlignedTerm(velocity(0), gain=0.0)
    with pytest.raises(InputError, match="den"):
        AlignedTerm(velocity(0), den=((0.0, 1.0),))
    with pytest.raises(InputError, match="advance"):
        AlignedTerm(velocity(0), advance=-1)
    t = AlignedTerm(acceleration(1), advance=1)
    assert (t.name, t.unit, t.axis, t.order) == ("acceleration[1]", "kg", 1, 2)
