"""Does the basis match the nominal model's discretisation?  Detection, warning, aligned basis.

Discretisation conventions
--------------------------
The derivative terms of :mod:`gpff_opt.reference.basis` use δ = (1 − q⁻¹)/Ts (Section II-A),
so f = Σ θₙ δⁿ r.  ILCBF learns θ without bias only when the nominal model's exact inverse
G0⁻¹ lies in that span.  Write G0 = q⁻ᵈ b̃(q⁻¹)/a(q⁻¹) with b̃(0) ≠ 0.  Every polynomial
a(q⁻¹) is a polynomial in δ (q⁻¹ = 1 − Ts δ), so what decides is the numerator:

* δ convention (``mass_damper``: G0 = 1/(m δ² + d δ)): b = constant — matched;
* an extra computational delay of n samples: b = q⁻ⁿ — the basis leads by n samples;
* ZOH (``control.c2d(1/(m s² + d s), Ts, "zoh")``, ``AxisPlant(discretisation="zoh")``):
  b = q⁻¹(b₁ + b₂ q⁻¹), about 1.5 samples of lag at low frequency (one sample of delay, half a
  sample of hold); a velocity + acceleration basis then learns a damping of ≈ 1 instead of 10;
* Tustin: b ∝ (1 + q⁻¹)², one sample of lag.

:func:`check_alignment` reports this per axis (the lag is the numerator's group delay at
z = 1, Σ k b_k / Σ b_k, in samples); :func:`warn_if_misaligned` (called by
:meth:`~gpff_opt.tuning.ilcbf.ILCBFProblem.from_closed_loop`) raises a
:class:`DiscretisationMismatchWarning` naming the fix.

The aligned basis
-----------------
:func:`aligned_basis` passes each derivative column through a non-causal filter A(q) built
from the nominal model (the reference is known in advance, so f may lead r):

* with nominal parameters θ₀ (found automatically for a ZOH or Tustin rigid body — the
  continuous m and d — or given): the *model-consistent* basis A = G0⁻¹ / F(θ₀),
  F(θ) = Σ θₙ δⁿ.  Then Ψ̃(r)θ₀ = G0⁻¹ r exactly: for a ZOH double integrator this is the
  exact relation between the position samples and the held force,
  b₁ f(k) + b₂ f(k−1) = (1 − q⁻¹)(1 − p q⁻¹) r(k+1), and ILCBF with nominal = plant recovers
  m and d.  A depends on the nominal model only through d₀/m₀ (the shape of b̃ and the pole
  p = e^{−d₀Ts/m₀}), so a machine with other m, d is still learned closely;
* without θ₀: the *numerator* alignment A = qᵈ b̃(1)/b̃(q⁻¹) — for a pure delay the
  time-shifted basis δⁿ r(k + d), exact for every θ.

Roots of b̃ outside the unit circle are inverted anti-causally (stable, run backwards in
time); roots on it (the ZOH zero at z = −1 of an undamped mass) give a bounded Nyquist-rate
component that the plant does not pass to the position samples.  Non-derivative terms
(Coulomb, user callables) are kept as they are.  Cost O(N) per column and filter factor.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..errors import DiscretisationMismatchWarning, InputError, InputTypeError
from .basis import AlignedTerm, Basis, BasisTerm, DerivativeTerm, as_basis
from .differences import difference_polynomial

__all__ = ["DiscretisationMismatchWarning", "AxisAlignment", "check_alignment", "warn_if_misaligned",
           "aligned_basis", "alignment_filter"]

logger = logging.getLogger(__name__)

#: a normalised numerator within this of [1, 0, …] is a constant (δ-convention) numerator
_CONSTANT_TOL = 1e-9
#: two normalised numerators within this (relative) are the same model for the alignment check
_SAME_TOL = 1e-6
#: roots with |z| above this are inverted anti-causally
_OUTSIDE = 1.0 + 1e-9
_UNIT = np.array([1.0, -1.0])


@dataclass(frozen=True)
class AxisAlignment:
    """How the basis terms of one input relate to the nominal model of that axis.

    Attributes
    ----------
    axis : int
        Input (= axis) index.
    aligned : bool
        True when the model's exact inverse is in the span of the axis' derivative terms as far
        as the discretisation goes (constant numerator, or terms aligned to this model).
    kind : str
        ``"delta"`` (constant numerator), ``"delay"``, ``"zoh"``, ``"tustin"``, ``"zeros"``
        (another numerator), with ``"aligned"`` when the terms were aligned to this model.
    lag : float
        Low-frequency lag (samples) of the model's numerator: Σ k b_k / Σ b_k.
    terms : tuple of str
        Parameter names of the axis' derivative terms.
    message : str
        Empty when aligned; otherwise the explanation and the fix.
    """

    axis: int
    aligned: bool
    kind: str
    lag: float
    terms: tuple[str, ...]
    message: str = ""


# ------------------------------------------------------------------ plant side
def _plants(plant: Any, n_inputs: int, strict: bool) -> list | None:
    """Per-axis DiscreteTF plants from a ClosedLoop, one system, or a list; None if unknown."""
    from ..plant.closed_loop import per_axis

    if all(callable(getattr(plant, a, None)) for a in ("plant", "controller")) and hasattr(plant, "n_axes"):
        out = [plant.plant(i) for i in range(plant.n_axes)]
    else:
        try:
            out = per_axis(plant, "plant")
        except (InputError, InputTypeError):
            if strict:
                raise
            return None
        one_system = not isinstance(plant, list) and not (isinstance(plant, tuple) and len(out) == len(plant))
        if one_system:
            out = out * n_inputs
    if len(out) < n_inputs:
        if strict:
            raise InputError(f"plant: the basis drives {n_inputs} inputs but {len(out)} plant(s) were given "
                             "(one per axis; axes are decoupled: input i acts on output i)")
        return None
    return out


def _numerator(G: Any) -> tuple[int, np.ndarray, np.ndarray]:
    """(d, b̃, b̂): delay, numerator without the delay (with the gain), and the whole numerator
    normalised to sum 1 (ascending q⁻¹); b̂ is empty when b(1) = 0."""
    num = np.asarray(G.num, dtype=float)
    d = int(G.delay)
    bt = num[d:]
    s = float(np.sum(num))
    bhat = num / s if s != 0.0 else np.zeros(0)
    return d, bt, bhat


def _rigid_body_zoh(G: Any) -> tuple[float, float, int] | None:
    """(m, d, extra delay) when G is q⁻ⁿ times the ZOH sampling of 1/(m s² + d s)."""
    from ..plant.axis import rigid_body_of
    from ..plant.lti import DiscreteTF

    dly = int(G.delay)
    num = np.asarray(G.num, dtype=float)
    if dly < 1 or num.size - dly != 2 or np.asarray(G.den).size != 3:
        return None
    rb = rigid_body_of(DiscreteTF(num[dly - 1:], G.den, G.Ts), G.Ts)
    return None if rb is None else (rb[0], rb[1], dly - 1)


def _rigid_body_tustin(G: Any) -> tuple[float, float, int] | None:
    """(m, d, extra delay) when G is q⁻ⁿ times the Tustin sampling of 1/(m s² + d s)."""
    dly, bt, _ = _numerator(G)
    a = np.asarray(G.den, dtype=float)
    if bt.size != 3 or a.size != 3 or not np.allclose(bt / bt[0], [1.0, 2.0, 1.0], rtol=0, atol=1e-9):
        return None
    T = G.Ts
    # a/b̃₀ = m (2/T)² (1 − q⁻¹)² + d (2/T)(1 − q⁻²): two unknowns, three coefficients
    X = np.column_stack([(2.0 / T) ** 2 * np.array([1.0, -2.0, 1.0]), (2.0 / T) * np.array([1.0, 0.0, -1.0])])
    y = a / bt[0]
    sol, *_ = np.linalg.lstsq(X, y, rcond=None)
    if np.max(np.abs(X @ sol - y)) > 1e-9 * np.max(np.abs(y)) or not sol[0] > 0 or sol[1] < 0:
        return None
    return float(sol[0]), float(sol[1]), dly


def _describe(G: Any) -> tuple[str, str]:
    """(kind, text) describing the nominal model's discretisation."""
    dly, bt, bhat = _numerator(G)
    if bhat.size == 0:
        return "zeros", "its numerator vanishes at z = 1 (a zero at DC)"
    if bt.size == 1:
        if dly == 0:
            return "delta", "a constant numerator (the δ convention)"
        return "delay", f"a δ-convention model behind an extra delay of {dly} sample(s) (numerator q^-{dly})"
    zoh = _rigid_body_zoh(G)
    if zoh is not None:
        extra = f" behind an extra delay of {zoh[2]} sample(s)" if zoh[2] else ""
        return "zoh", (f"the zero-order-hold sampling of 1/(m s² + d s) with m = {zoh[0]:.6g}, d = {zoh[1]:.6g}"
                       f"{extra} (as control.c2d(sys, Ts, 'zoh') gives)")
    zd = _rigid_body_zoh_delayed(G)
    if zd is not None:
        return "zoh", (f"the zero-order-hold sampling of 1/(m s² + d s) with m = {zd[0]:.6g}, d = {zd[1]:.6g} "
                       f"behind a computational delay of {zd[2]:.4g} sample(s)")
    tus = _rigid_body_tustin(G)
    if tus is not None:
        extra = f" behind an extra delay of {tus[2]} sample(s)" if tus[2] else ""
        return "tustin", f"the Tustin sampling of 1/(m s² + d s) with m = {tus[0]:.6g}, d = {tus[1]:.6g}{extra}"
    z = np.roots(bt)
    zs = ", ".join(f"{complex(v):.4g}".strip("()") for v in z[:4]) + (" …" if z.size > 4 else "")
    extra = f" and a delay of {dly} sample(s)" if dly else ""
    return "zeros", f"numerator zeros at z = {zs}{extra}"


def _lag(bhat: np.ndarray) -> float:
    return float(np.dot(np.arange(bhat.size), bhat)) if bhat.size else float("nan")


def _is_constant(bhat: np.ndarray) -> bool:
    return bhat.size >= 1 and abs(bhat[0] - 1.0) <= _CONSTANT_TOL and bool(np.all(np.abs(bhat[1:]) <= _CONSTANT_TOL))


def _same(a: Sequence[float], b: np.ndarray) -> bool:
    x = np.asarray(a, dtype=float)
    return x.shape == b.shape and bool(np.max(np.abs(x - b)) <= _SAME_TOL * max(1.0, float(np.max(np.abs(b)))))


# ------------------------------------------------------------------ detection
def check_alignment(plant: Any, basis: Any) -> tuple[AxisAlignment, ...]:
    """Compare the basis' derivative terms with the nominal model's discretisation, per axis.

    Parameters
    ----------
    plant : ClosedLoop, system or list of systems
        The nominal model: a :class:`~gpff_opt.plant.closed_loop.ClosedLoop` (its plants), one
        discrete SISO system for every axis, or one per axis (anything
        :func:`~gpff_opt.plant.lti.as_discrete_tf` reads).
    basis : Basis or BasisTerm

    Returns
    -------
    tuple of AxisAlignment
        One per input that has derivative terms; empty for ``derivatives="analytic"`` or when
        ``plant`` is not a model this function can read (e.g. a coupled ``sg0`` callable).
    """
    basis = as_basis(basis)
    if basis.derivatives != "finite-difference":
        return ()
    plants = _plants(plant, basis.n_inputs, strict=False)
    if plants is None:
        return ()
    out = []
    for i in range(basis.n_inputs):
        plain = [t for t in basis.terms if isinstance(t, DerivativeTerm) and t.axis == i]
        aligned = [t for t in basis.terms if isinstance(t, AlignedTerm) and t.axis == i]
        if not plain and not aligned:
            continue
        G = plants[i]
        _, _, bhat = _numerator(G)
        lag = _lag(bhat)
        kind, what = _describe(G)
        names = tuple(t.name for t in plain + aligned)
        problems = []
        if plain and not _is_constant(bhat):
            problems.append(
                f"axis {i}: the nominal model has {what}; its numerator lags the finite-difference basis "
                f"(δ = (1 − q⁻¹)/Ts) by {lag:.3g} samples at low frequency, so ILCBF with "
                f"{[t.name for t in plain]} converges to biased parameters and a residual error (a ZOH "
                "double integrator with velocity + acceleration learns a damping of ≈ 1 instead of 10). "
                "Fix: basis = gpff_opt.reference.aligned_basis(basis, nominal) — its columns are filtered so "
                "that the nominal model's exact inverse lies in their span — or model the axis in the δ "
                "convention (gpff_opt.plant.mass_damper)")
        bad = [t for t in aligned if not _same(t.plant_numerator, bhat)]
        if bad:
            problems.append(
                f"axis {i}: the terms {[t.name for t in bad]} were aligned to a model with numerator "
                f"{list(np.round(bad[0].plant_numerator, 6))} (normalised), but the nominal model has "
                f"{what} (normalised numerator {list(np.round(bhat, 6))}). Fix: "
                "gpff_opt.reference.aligned_basis(basis, nominal) with this nominal model")
        ok = not problems
        out.append(AxisAlignment(axis=i, aligned=ok, kind=("aligned" if aligned and ok and kind != "delta" else kind),
                                 lag=lag, terms=names, message="; ".join(problems)))
    return tuple(out)


def warn_if_misaligned(plant: Any, basis: Any, stacklevel: int = 2) -> tuple[AxisAlignment, ...]:
    """:func:`check_alignment`, with a :class:`DiscretisationMismatchWarning` per mismatched axis.

    Parameters
    ----------
    plant : ClosedLoop, system or list of systems
        The nominal model (as for :func:`check_alignment`).
    basis : Basis or BasisTerm
    stacklevel : int
        Passed to :func:`warnings.warn` (2: the caller of this function).

    Returns
    -------
    tuple of AxisAlignment
        The report of :func:`check_alignment`.
    """
    report = check_alignment(plant, basis)
    for a in report:
        if not a.aligned:
            warnings.warn(a.message, DiscretisationMismatchWarning, stacklevel=stacklevel)
    return report


# ------------------------------------------------------------------ the aligned basis
def _split(c: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """A monic polynomial in q⁻¹ as ([factor with roots |z| ≤ 1], [factor with roots outside])."""
    if c.size <= 1:
        return [], []
    z = np.roots(c)
    out = np.abs(z) > _OUTSIDE
    if not np.any(out):
        return [c], []
    inside = [np.real(np.poly(z[~out]))] if np.any(~out) else []
    return inside, [np.real(np.poly(z[out]))]


def _delta_poly(theta0: dict[int, float], Ts: float) -> np.ndarray:
    F = np.zeros(1 + max(theta0))
    for n, v in theta0.items():
        F[:n + 1] += v * difference_polynomial(n, Ts)
    return F


def alignment_filter(G: Any, theta0: dict[int, float] | None = None) -> dict:
    """The alignment filter A(q) for a nominal model G0 (see the module docstring).

    Parameters
    ----------
    G : DiscreteTF
        Nominal force→position model of one axis.
    theta0 : dict {derivative order: value}, optional
        Nominal parameters of the derivative terms (order 1: N·s/m, 2: kg, …).  With them
        A = G0⁻¹ / Σ θ₀ₙ δⁿ (model-consistent); without, A = qᵈ b̃(1)/b̃(q⁻¹).

    Returns
    -------
    dict
        Keyword arguments of :class:`~gpff_opt.reference.basis.AlignedTerm` (``advance``,
        ``gain``, ``num``, ``den``, ``den_anticausal``, ``plant_numerator``, ``kind``).

    Raises
    ------
    InputError
        The numerator vanishes at z = 1, or the model has fewer integrators (poles at z = 1)
        than the lowest derivative order with a non-zero θ₀ (A would need an integrator).
    """
    from ..plant.lti import split_unit_roots

    dly, bt, bhat = _numerator(G)
    if bhat.size == 0 or np.sum(bt) == 0.0:
        raise InputError("plant: the nominal model's numerator vanishes at z = 1 (a zero at DC); "
                         "no derivative basis can be aligned to it")
    kind, _ = _describe(G)
    b0 = float(bt[0])
    bin_, bout = _split(bt / b0)
    if theta0 is None:
        gain = float(np.sum(bt)) / b0
        num: list[np.ndarray] = []
        den_in, den_out = bin_, bout
    else:
        F = _delta_poly(theta0, G.Ts)
        if not np.any(F):
            raise InputError("theta0: all nominal parameters of the derivative terms are zero")
        F0 = float(F[0])
        kF, Ft = split_unit_roots(F / F0)
        _, _, dfac = G.factors()
        du = sum(1 for f in dfac if f.size == 2 and np.array_equal(f, _UNIT))
        rest = [f for f in dfac if not (f.size == 2 and np.array_equal(f, _UNIT))]
        if du < kF:
            raise InputError(
                f"theta0: the nominal model has {du} pole(s) at z = 1 but the lowest derivative order with a "
                f"non-zero nominal parameter is {kF}; the aligned filter would need an integrator. Give θ₀ "
                "for the lower orders too, or align the numerator only (theta0=None)")
        num = [_UNIT.copy() for _ in range(du - kF)] + [np.asarray(f, float) for f in rest]
        fin, fout = _split(Ft)
        den_in, den_out = bin_ + fin, bout + fout
        gain = 1.0 / (b0 * F0)
    return {"advance": dly, "gain": gain, "num": tuple(tuple(c) for c in num),
            "den": tuple(tuple(c) for c in den_in), "den_anticausal": tuple(tuple(c) for c in den_out),
            "plant_numerator": tuple(float(v) for v in bhat), "kind": kind}


def _rigid_body_zoh_delayed(G: Any) -> tuple[float, float, float] | None:
    """(m, d, τ) when G is the exact ZOH sampling of 1/(m s² + d s) behind a computational delay of
    τ samples, fractional included (``AxisPlant(discretisation="zoh", delay=τ)``).

    The poles give d/m (den = (1 − q⁻¹)(1 − p q⁻¹), p = e^{−d Ts/m}), the slope of the ramp at
    DC gives d = Ts(1 − p)/b(1) (m = Ts²/b(1) when p = 1), the numerator's lag at DC gives τ
    (secant steps), and the numerator must then equal the ZOH one to 1e-6."""
    from ..plant.axis import zoh_mass_damper

    a = np.asarray(G.den, dtype=float)
    num = np.asarray(G.num, dtype=float)
    b1 = float(np.sum(num))
    if a.size != 3 or b1 <= 0.0 or abs(1.0 + a[1] + a[2]) > 1e-12 * (1.0 + abs(a[1]) + abs(a[2])):
        return None
    p, T = float(a[2]), G.Ts
    if not 0.0 < p <= 1.0:
        return None
    if p == 1.0:
        m, d = T * T / b1, 0.0
    else:
        d = T * (1.0 - p) / b1
        m = d * T / -float(np.log(p))

    def lag(tau: float) -> float:
        b = zoh_mass_damper(m, d, T, tau)["b0"]
        return float(np.dot(np.arange(b.size), b) / np.sum(b))

    target = float(np.dot(np.arange(num.size), num) / b1)
    tau = max(0.0, target - lag(0.0))
    for _ in range(3):
        t2 = tau + 1e-3
        slope = (lag(t2) - lag(tau)) / 1e-3
        if slope <= 0.0:
            return None
        tau = max(0.0, tau - (lag(tau) - target) / slope)
    b = zoh_mass_damper(m, d, T, tau)["b0"]
    b = b[:np.flatnonzero(b)[-1] + 1] if np.any(b) else b
    if b.size != num.size or np.max(np.abs(b - num)) > 1e-6 * np.max(np.abs(num)):
        return None
    return float(m), float(d), float(tau)


def _auto_theta0(G: Any, orders: Sequence[int]) -> dict[int, float] | None:
    """Continuous m, d of a ZOH (also behind a fractional delay) or Tustin rigid body, mapped to
    the basis' orders (1: d, 2: m)."""
    if _numerator(G)[1].size == 1:
        return None          # a δ-convention model behind a delay: the time shift is exact for every θ
    rb = _rigid_body_zoh(G) or _rigid_body_tustin(G) or _rigid_body_zoh_delayed(G)
    if rb is None:
        return None
    m, d, _ = rb
    th = {n: 0.0 for n in orders}
    if 1 in th:
        th[1] = d
    if 2 in th:
        th[2] = m
    return th if any(th.values()) else None


def _theta0_per_axis(theta0: Any, basis: Basis) -> dict[int, dict[int, float]] | None:
    """User θ₀ (dict by parameter name, or a vector over the basis) as {axis: {order: value}}."""
    names = basis.names
    if isinstance(theta0, dict):
        unknown = [k for k in theta0 if k not in names]
        if unknown:
            raise InputError(f"theta0: unknown parameter name(s) {unknown}; the basis has {list(names)}")
        vals = {k: float(v) for k, v in theta0.items()}
    else:
        arr = np.asarray(theta0, dtype=float).ravel()
        if arr.size != len(names):
            raise InputError(f"theta0: expected {len(names)} values (one per parameter {list(names)}), got {arr.size}")
        vals = dict(zip(names, arr.tolist()))
    if not all(np.isfinite(v) for v in vals.values()):
        raise InputError("theta0: expected finite nominal parameters")
    out: dict[int, dict[int, float]] = {}
    for t in basis.terms:
        base = t.base if isinstance(t, AlignedTerm) else t
        if isinstance(base, DerivativeTerm) and base.name in vals:
            out.setdefault(base.axis, {})[base.order] = vals[base.name]
    return out


def aligned_basis(basis: Any, plant: Any, theta0: Any = "auto") -> Basis:
    """The basis with its derivative terms aligned to the nominal model's discretisation.

    Parameters
    ----------
    basis : Basis or BasisTerm
        With ``derivatives="finite-difference"``; terms aligned before are re-aligned from
        their base term.
    plant : ClosedLoop, system or list of systems
        The nominal model (as for :func:`check_alignment`); input i of the basis acts on axis i.
    theta0 : "auto", None, dict or array_like
        Nominal parameters for the model-consistent filter A = G0⁻¹/Σ θ₀ₙ δⁿ: ``"auto"`` takes
        the continuous m, d of a ZOH or Tustin rigid body (other models: ``None``); ``None``
        aligns the numerator only (A = qᵈ b̃(1)/b̃, the time shift of a pure delay); a dict by
        parameter name (``{"velocity[0]": 10.0, "acceleration[0]": 2.0}``) or a vector of
        length n_theta in the basis' order (non-derivative entries ignored).

    Returns
    -------
    Basis
        Same names, units and order of θ; an axis whose model already has a constant numerator
        (the δ convention) keeps its terms unchanged.

    Examples
    --------
    >>> import control as ct                                                  # doctest: +SKIP
    >>> G = as_discrete_tf(ct.c2d(ct.tf([1], [2, 10, 0]), 1e-4, "zoh"))       # doctest: +SKIP
    >>> basis = aligned_basis(velocity(0) + acceleration(0), G)               # doctest: +SKIP
    """
    basis = as_basis(basis)
    if basis.derivatives != "finite-difference":
        raise InputError("basis: an aligned basis is built for the finite-difference operator δ = (1 − q⁻¹)/Ts; "
                         f"got derivatives={basis.derivatives!r}")
    plants = _plants(plant, basis.n_inputs, strict=True)
    if plants is None:          # strict: _plants raises for anything it cannot read
        raise InputTypeError(f"plant: expected a plant or a model, got {type(plant).__name__}")
    user = None
    if not (isinstance(theta0, str) and theta0 == "auto") and theta0 is not None:
        user = _theta0_per_axis(theta0, basis)
    elif isinstance(theta0, str) and theta0 != "auto":
        raise InputError(f"theta0: expected 'auto', None, a dict or an array, got {theta0!r}")
    new_terms: list[BasisTerm] = []
    filters: dict[int, dict | None] = {}
    for t in basis.terms:
        base = t.base if isinstance(t, AlignedTerm) else t
        if not isinstance(base, DerivativeTerm):
            new_terms.append(t)
            continue
        i = base.axis
        if i not in filters:
            G = plants[i]
            _, _, bhat = _numerator(G)
            orders = [b.order for b in (s.base if isinstance(s, AlignedTerm) else s for s in basis.terms)
                      if isinstance(b, DerivativeTerm) and b.axis == i]
            if user is not None:
                th = user.get(i)
                filters[i] = alignment_filter(G, th) if th else alignment_filter(G, None)
            elif _is_constant(bhat):
                filters[i] = None      # δ convention: nothing to align
            else:
                th = _auto_theta0(G, orders) if theta0 == "auto" else None
                try:
                    filters[i] = alignment_filter(G, th)
                except InputError:
                    if th is None:
                        raise
                    logger.info("axis %d: nominal parameters %s do not suit the model-consistent filter; "
                                "aligning the numerator only", i, th)
                    filters[i] = alignment_filter(G, None)
            done = filters[i]
            if done is not None:
                logger.info("axis %d: basis aligned to the nominal model (%s, advance %d samples)", i,
                            done["kind"], done["advance"])
        flt = filters[i]
        new_terms.append(base if flt is None else AlignedTerm(base, **flt))
    return Basis(new_terms, derivatives=basis.derivatives, n_inputs=basis.n_inputs)
