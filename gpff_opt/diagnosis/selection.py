"""Fitting and selecting effects: the nonlinear fit, linearised screening, forward selection.

The fit (:func:`gauss_newton`) is nonlinear least squares on the *simulated* model: the
residual ε(p) = e_measured − e_model(p) comes from simulating the whole model (nominal axes,
recalibration, every accepted effect) on every trial, and each step solves the linearised
problem ε ≈ J Δp with J = A·S·G0·∂w/∂p (A the prewhitening filter, S·G0 of the current
model's linear loop, ∂w/∂p from the candidates' regressors of the model's own motion).  So the
estimates converge to those of the exact model, and the regressors never use the measured,
noise-correlated closed-loop signals (no closed-loop bias of least squares on the input).
Where that rigid-body Jacobian misleads (a resonance near the bandwidth: the step promised a
decrease no damping delivers) the step is retried with the forward-difference Jacobian of the
simulation.  The fit stops when the undamped step predicts a decrease below 10⁻³ σ² (plus 10⁻⁵
of the misfit above the noise floor, for a misspecified model) — without simulating it.

Screening (:func:`screen`) scores a candidate on the current residual with the linearised
model: its nonlinear parameters are scanned on a grid and refined (a pitch in two stages,
:func:`_periodic_scan`), its columns regressed jointly with the current model's Jacobian; the
score is the sum of squared errors on withheld positions (folds of
:class:`~gpff_opt.diagnosis.data.TrialData`), the significance a Wald test with the covariance
of the estimate under the repeat-noise floor (the whitened noise's autocovariance),
Bonferroni-corrected for the number of candidates and scan points.

Forward selection (:func:`forward_select`) adds one candidate group per step while the
remaining gap is above the noise floor: significant, at least ``min_share`` of the remaining
gap, best withheld score — with a look-ahead over pairs when no single candidate explains
nearly all of the gap (two mixed effects can make the best single candidate a wrong
compromise).  Candidates whose regressors lie in the span of the model, or that explain the
same part equally well, are reported as aliased.  Each accepted candidate is fitted by
Gauss–Newton from several starts and must be physically plausible (:meth:`Candidate.plausible`).
:func:`stability_test` is the Chow test of the engine's last check.

A candidate that refines another (Stribeck friction over Coulomb friction) is screened as a
nested model: its increment column is tested with the refined component kept in the design.

A candidate that changes the motion it is a function of (``changes_own_motion``: a sharp
friction, near v = 0 a damping F_c/v_ε far above the controller's, so the machine sticks) is the
exception to "regressors of the model's motion": it is screened with the *measured* motion
(:func:`measured_signals`; lagged one sample and passed through the strictly proper S·G_F, the
column is uncorrelated with the whitened residual's innovation), its fit starts from the screen's
joint step of every component of the axis (the recalibrated damping has taken up part of the
friction), and a fit with it uses the forward-difference Jacobian of the simulation throughout (the
rigid-body one misses the friction's own feedback: it stops short, or crawls along the valley of a
Stribeck peak's level and smoothing velocity).
A parameter the fit holds at a bound of its component (a sharp friction's smoothing velocity at
the data's resolution) is no direction the model can move in: its Jacobian column is left out of
the screen's design (:func:`_held_at_bound`), so a nested increment is tested against what the
model can still fit.
The selection also stops at a *trace*: a remainder below 0.5 % of the gap it started from and
below the noise energy (F < 2) is not attributed to further effects — unless one candidate passes
its targeted test and explains the whole trace, and no candidate of another kind removes half as
much of it (:func:`_trace_rivals`: a trace that a ripple, a cogging force and a cable slab take up
alike is the model's own approximation, such as a sharp friction's discretisation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np
from scipy import linalg, optimize, signal, stats

from ..errors import InputError, InputTypeError, UnstableClosedLoopError
from ..plant.simulator import AxisPlant
from .data import TrialData
from .effects import AxisSpec, Candidate, ForceConstantRippleCandidate
from .fastsim import CompiledSim
from .model import FastLoop, MachineModel
from .residual import (AxisNoise, AxisSignals, ModelRun, axis_signals, force_filter, gap_test, residuals,
                       run_model, sos_dc_gain, whiten)
from .targeted import flip_basis, targeted_test

__all__ = ["Component", "ModelState", "Filters", "gauss_newton", "component_covariances", "ScreenResult", "screen",
           "hac_gram", "forward_select", "SelectionStep", "TRACE_SHARE"]

#: A remainder (or an effect's part of the withheld gap) below this share of the gap the
#: selection started from, and below the noise energy, is a trace: not attributed to an effect.
TRACE_SHARE = 0.005


# ------------------------------------------------------------------------------ model state
@dataclass
class Component:
    """A fitted part of the model: a candidate and its parameter vector."""

    cand: Candidate
    p: np.ndarray
    status: str = "accepted"        # "recalibration", "accepted", "aliased"
    cov: np.ndarray | None = None
    aliases: list = field(default_factory=list)
    step: int = 0
    # accepted on the targeted test (targeted.py) with the remainder at the noise floor
    targeted: bool = False
    # set by component_covariances (not carried by copy()): the correlation matrix of the fitted
    # parameters, shape (n_fitted, n_fitted), and the strongest correlation of each with another component
    corr: np.ndarray | None = field(default=None, repr=False)
    corr_other: list[dict] | None = field(default=None, repr=False)
    #: names of the parameters ``corr`` is over (those with a direction in the fit)
    corr_params: list[str] | None = field(default=None, repr=False)

    @property
    def axis(self) -> int:
        return self.cand.axis

    def copy(self) -> "Component":
        return Component(self.cand, self.p.copy(), self.status, None if self.cov is None else self.cov.copy(),
                         list(self.aliases), self.step, self.targeted)


@dataclass
class _RunAxis:
    mass: float          # total rigid-body mass (kg), a flexible mode's second body included
    gain: float
    effects: tuple = ()


class _RunModel:
    """What :func:`~gpff_opt.diagnosis.residual.axis_signals` reads of the model behind a run
    (axes' mass and gain, the computational delay) — without building and validating a
    :class:`MachineModel` for every simulation of a fit."""

    def __init__(self, state: "ModelState") -> None:
        self.base = state.base
        self.axes = [_RunAxis(s.mass, s.gain) for s in state.specs()]

    def delayed_input(self, u: np.ndarray, axis: int, u_rest=None) -> np.ndarray:
        return self.base.delayed_input(u, axis, u_rest=u_rest)


class ModelState:
    """The nominal model plus an ordered list of fitted components."""

    def __init__(self, base: MachineModel, comps: Sequence[Component] = ()) -> None:
        self.base = base
        self.comps = [c.copy() for c in comps]

    def copy(self) -> "ModelState":
        return ModelState(self.base, self.comps)

    def specs(self) -> list[AxisSpec]:
        out = []
        for ax in self.base.axes:
            m2 = sum(getattr(e, "m2", 0.0) for e in ax.effects if type(e).__name__ == "FlexibleMode")
            out.append(AxisSpec(ax.mass + m2, ax.damping, ax.gain, list(ax.effects), m2))
        for c in self.comps:
            c.cand.apply(out[c.axis], c.p)
        return out

    def valid(self) -> bool:
        if not all(c.cand.valid(c.p) for c in self.comps):
            return False
        try:
            specs = self.specs()
        except (InputError, ValueError, OverflowError):
            return False
        for s, ax in zip(specs, self.base.axes):
            if not (s.mass - s.m2 > 0 and s.gain > 0 and math.isfinite(s.damping)):
                return False
            # a recalibration is a correction, not a new machine
            if not (0.3 * ax.mass < s.mass < 3.0 * ax.mass and 0.3 * ax.gain < s.gain < 3.0 * ax.gain):
                return False
        try:
            self.linear_loop()
        except UnstableClosedLoopError:
            return False
        return True

    def build(self) -> MachineModel:
        axes = []
        for s, ax in zip(self.specs(), self.base.axes):
            # replace() keeps the axis' discretisation, computational delay and plant kind
            axes.append(replace(ax, mass=s.mass - s.m2, damping=max(s.damping, 0.0), gain=s.gain,
                                effects=tuple(s.effects)))
        return MachineModel(tuple(axes), self.base.controllers, self.base.Ts, self.base.name, self.base.meta)

    def simulate(self, data: TrialData, trial_mask: np.ndarray | None = None) -> ModelRun:
        """Noise-free trials of the model on ``data`` (compiled per structure, see :mod:`.fastsim`).

        With ``trial_mask`` only those trials are simulated (the others are zeros).

        Raises
        ------
        InputError
            If the simulation diverges.
        """
        if not self.base.has_effects and all(c.status == "recalibration" for c in self.comps):
            return run_model(self.build(), data)
        key = tuple((id(c.cand), c.p.size) for c in self.comps)
        cache = self.base._cache.setdefault("compiled", {})
        sim = cache.get(key)
        if sim is None:
            sim = CompiledSim(self.base, [c.cand for c in self.comps], [c.p.size for c in self.comps])
            cache[key] = sim
        theta = np.concatenate([c.p for c in self.comps]) if self.comps else np.zeros(0)
        es, us = [], []
        for b in data.batches:
            sel = np.ones(b.n_b, bool) if trial_mask is None else np.asarray(trial_mask, bool)[b.idx]
            e = np.zeros_like(b.r)
            u = np.zeros_like(b.r)
            if np.any(sel):
                e_s, u_s = sim.run(theta, b.r[:, sel], b.f[:, sel], b.positions[sel])
                if not (np.all(np.isfinite(e_s)) and np.all(np.isfinite(u_s))):
                    raise InputError("model simulation diverged (non-finite error)")
                e[:, sel], u[:, sel] = e_s, u_s
            es.append(e)
            us.append(u)
        return ModelRun(_RunModel(self), es, us)

    def linear_loop(self) -> FastLoop:
        """The rigid-body linear loop (total mass, damping, gain) used for Jacobians.

        Cached with the parameters rounded to 4 significant digits: a Jacobian needs no more.
        """
        axes = tuple((float(f"{s.mass:.4g}"), float(f"{max(s.damping, 0.0):.4g}"), float(f"{s.gain:.4g}"))
                     for s in self.specs())
        cache = self.base._cache.setdefault("loops", {})
        loop = cache.get(axes)
        if loop is None:
            try:        # the model's own loop kind (discretisation, delay) with these parameters
                loop = self.base.fast_loop(list(axes))
            except TypeError:
                loop = FastLoop(list(axes), self.base.controllers, self.base.Ts)
            if len(cache) > 200:
                cache.clear()
            cache[axes] = loop
        return loop

    def filters(self, noise: Sequence[AxisNoise]) -> "Filters":
        """:class:`Filters` of the rigid-body linear loop and the noise floor ``noise``."""
        # the gains rounded as in :meth:`linear_loop` (its S·G0 carries them)
        return Filters(self.linear_loop(), noise, [float(f"{s.gain:.4g}") for s in self.specs()])

    def on_axis(self, axis: int) -> list[Component]:
        return [c for c in self.comps if c.axis == axis]


# ------------------------------------------------------------------------------ fast filters
class Filters:
    """Per axis: S·G_F of a linear loop (a force on the machine → error, :func:`force_filter`),
    then the prewhitening of the noise floor (W, then A), applied to many columns at once
    (second-order sections, O(N) per column).

    Regressors are forces acting on a machine that rests at its static equilibrium before
    k = 0: the force filter starts in its steady state for the column's value at k = 0
    (y = H(1)·w(0) + H·(w − w(0))), so a static force at the start position gives the static
    error of a loop without integral action (H(1) ≠ 0) and nothing with it (H(1) = 0) — no
    "relative to the start" assumption.  The prewhitening is applied with zero initial state,
    as to the residual.
    """

    def __init__(self, loop: FastLoop, noise: Sequence[AxisNoise], gains: Sequence[float] | None = None) -> None:
        gains = [1.0] * len(loop.SG0) if gains is None else list(gains)
        self.sos = [force_filter(loop, i, gains[i]) for i in range(len(loop.SG0))]
        dc = getattr(loop, "dc_SGF", None)
        self.dc = [float(dc[i]) for i in range(len(self.sos))] if dc is not None else [sos_dc_gain(s) for s in self.sos]
        self.noise = list(noise)
        self._cascades: dict = {}
        self._steps: dict = {}

    def _cascade(self, axis: int) -> np.ndarray:
        """S·G_F's sections followed by the prewhitening's (W, then A)."""
        c = self._cascades.get(axis)
        if c is None:
            c = self._cascades[axis] = np.concatenate([self.sos[axis], self.noise[axis].white_sos], axis=0)
        return c

    def _white_step(self, axis: int, N: int) -> np.ndarray:
        """The prewhitening's response to a unit step at k = 0, shape (N,)."""
        st = self._steps.get((axis, N))
        if st is None:
            st = self._steps[(axis, N)] = signal.sosfilt(self.noise[axis].white_sos, np.ones(N))
        return st

    def apply(self, cols: np.ndarray, axis: int, w: np.ndarray | None = None, sg0: bool = True) -> np.ndarray:
        """Filter (N, n_b, k) force columns (N; weights ``w`` (n_b,) → rows scaled by √w); returns
        flat (n_b·N, k) in trial-major order."""
        N, nb, k = cols.shape
        Y = np.ascontiguousarray(cols.transpose(1, 2, 0).reshape(nb * k, N))
        nz = self.noise[axis]
        if sg0:
            # S·G_F then the prewhitening in one pass of the filter cascade; the steady-state
            # start H(1)·w(0) is a constant, so its whitened image is w(0)·H(1)·(step response)
            y0 = Y[:, :1].copy()
            Y = signal.sosfilt(self._cascade(axis), Y - y0, axis=-1)
            if self.dc[axis] != 0.0:
                Y += (self.dc[axis] * y0) * self._white_step(axis, N)[None, :]
        else:
            Y = signal.sosfilt(nz.white_sos, Y, axis=-1)
        if w is not None:
            Y = Y * np.repeat(np.sqrt(w), k)[:, None]
        return Y.reshape(nb, k, N).transpose(0, 2, 1).reshape(nb * N, k)


def _flat_columns(data: TrialData, sigs, filt: Filters, axis: int, fn) -> np.ndarray:
    """Concatenate filtered, weighted columns fn(sig_batch) -> (N, n_b, k) over batches."""
    parts = [filt.apply(fn(sb), axis, b.w) for b, sb in zip(data.batches, sigs)]
    return np.concatenate(parts, axis=0)


def _whiten_flat(resid, noise: AxisNoise, axis: int, data: TrialData | None = None) -> np.ndarray:
    """Whitened (and √w-weighted) residual of one axis, flat (trial-major)."""
    parts = []
    for bi, r in enumerate(resid):
        x = whiten(np.ascontiguousarray(r[:, :, axis].T), noise, axis=-1)
        if data is not None:
            x = x * np.sqrt(data.batches[bi].weights())[:, None]
        parts.append(x.reshape(-1))
    return np.concatenate(parts)


def _whitened_axis(data: TrialData, resid, noise: AxisNoise, fm: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Whitened, weighted residual of one axis (flat, rows ``fm``) and its SSE in units of σ_w²
    (inf when it overflows)."""
    r = _whiten_flat(resid, noise, noise.axis, data)
    if fm is not None:
        r = r[fm]
    with np.errstate(over="ignore", invalid="ignore"):
        v = float(r @ r) / noise.sigma_w2
    return r, (v if math.isfinite(v) else math.inf)


def _whitened_sse(data: TrialData, run: ModelRun, noise: AxisNoise) -> float:
    """Whitened, weighted SSE of one axis' residual on all trials (as in :func:`gauss_newton`)."""
    return _whitened_axis(data, residuals(data, run), noise)[1]


def _flat_resid(data: TrialData, resid, filt: Filters, axis: int) -> np.ndarray:
    return _whiten_flat(resid, filt.noise[axis], axis, data)


# ------------------------------------------------------------------------------ covariances
def hac_gram(X: np.ndarray, flat_trial: np.ndarray, acov: np.ndarray) -> np.ndarray:
    """Xᵀ C X for the block-Toeplitz noise covariance C (autocovariance ``acov`` within each trial).

    With Z = the causal FIR filter Σ_{l≥1} c_l·X[i−l] run within every trial (contiguous runs of
    ``flat_trial``; trials of one length are filtered together), Xᵀ C X = c₀XᵀX + XᵀZ + ZᵀX:
    O(n·k·L) for the filter plus one Gram product, instead of one product per lag.
    """
    X = np.asarray(X, float)
    n, k = X.shape
    G = acov[0] * (X.T @ X)
    L = min(acov.size - 1, n - 1)
    if L < 1 or not np.any(acov[1:L + 1]):
        return G
    b = np.concatenate([[0.0], acov[1:L + 1]])
    ft = np.asarray(flat_trial)
    starts = np.flatnonzero(np.r_[True, ft[1:] != ft[:-1]])
    lengths = np.diff(np.r_[starts, n])
    Z = np.empty_like(X)
    for length in np.unique(lengths):
        st = starts[lengths == length]
        rows = (st[:, None] + np.arange(length)[None, :]).reshape(-1)
        Xs = np.ascontiguousarray(X[rows].reshape(st.size, length, k).transpose(0, 2, 1))
        Z[rows] = signal.lfilter(b, [1.0], Xs, axis=-1).transpose(0, 2, 1).reshape(-1, k)
    M = X.T @ Z
    return G + M + M.T


def _lstsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares with column scaling (normal equations when well conditioned); returns (beta, scale)."""
    s = np.sqrt(np.einsum("ij,ij->j", X, X))
    s = np.where(s > 0, s, 1.0)
    G = (X.T @ X) / np.outer(s, s)
    g = (X.T @ y) / (s[:, None] if np.ndim(y) == 2 else s)
    try:
        if np.linalg.cond(G) < 1e7:
            b = linalg.solve(G, g, assume_a="pos", check_finite=False)
            return (b / s[:, None] if np.ndim(b) == 2 else b / s), s
    except (linalg.LinAlgError, ValueError):
        pass
    b, *_ = linalg.lstsq(X / s, y, lapack_driver="gelsy", check_finite=False)
    return (b / s[:, None] if np.ndim(b) == 2 else b / s), s


def covariance(X: np.ndarray, flat_trial: np.ndarray, acov: np.ndarray) -> np.ndarray:
    """cov(β̂) = (XᵀX)⁻¹ XᵀCX (XᵀX)⁻¹ of least squares on whitened data X (sandwich form)."""
    s = np.sqrt(np.sum(X * X, axis=0))
    s = np.where(s > 0, s, 1.0)
    Xs = X / s
    Ginv = linalg.pinv(Xs.T @ Xs)
    M = hac_gram(Xs, flat_trial, acov)
    C = Ginv @ M @ Ginv
    return C / np.outer(s, s)


# ------------------------------------------------------------------------------ Gauss–Newton
def _jacobian_axis(state: ModelState, data: TrialData, sigs, filt: Filters, axis: int,
                   comps: Sequence[Component]) -> np.ndarray:
    parts = []
    for c in comps:
        parts.append(_flat_columns(data, sigs, filt, axis, lambda sb, c=c: c.cand.jacobian(sb, c.p)))
    return np.concatenate(parts, axis=1) if parts else np.zeros((data.n_flat, 0))


@dataclass
class FitInfo:
    iterations: int
    sse: dict
    converged: bool
    message: str = ""


def gauss_newton(state: ModelState, data: TrialData, noise: Sequence[AxisNoise], axes: Sequence[int] | None = None,
                 trial_mask: np.ndarray | None = None, max_iter: int = 20, tol: float = 1e-9,
                 fixed: Sequence[Component] = ()) -> tuple[ModelState, ModelRun, FitInfo]:
    """Fit the parameters of the components on ``axes`` to the trials in ``trial_mask``.

    Levenberg–Marquardt-damped Gauss–Newton on the simulated residual (module docstring).
    Components in ``fixed`` are not changed.

    Returns
    -------
    state, run, info
        The fitted state, its model run on all trials, and iteration information.
    """
    axes = list(range(data.n_axes)) if axes is None else list(axes)
    tm = np.ones(data.n_trials, bool) if trial_mask is None else np.asarray(trial_mask, bool)
    fm = data.flat_mask(tm)
    fixed_ids = {id(c) for c in fixed}
    state = state.copy()
    free = {i: [k for k, c in enumerate(state.comps) if c.axis == i and id(c) not in fixed_ids] for i in axes}

    def evaluate(st: ModelState):
        run = st.simulate(data, None if trial_mask is None else tm)
        res = residuals(data, run)
        sse = {}
        rw = {}
        for i in axes:
            rw[i], sse[i] = _whitened_axis(data, res, noise[i], fm)
        return run, rw, sse

    run, rw, sse = evaluate(state)
    n_res = max(1, int(np.count_nonzero(fm)) * len(axes))     # residual samples in the SSE
    lam = {i: 1e-3 for i in axes}
    crawl = 0           # accepted steps in a row whose decrease is below the misfit threshold
    it = 0
    converged = False
    # a component that changes its own motion (sharp friction: near v = 0 a damping F_c/v_eps far
    # above the controller's) makes the rigid-body Jacobian miss its feedback: it predicts no
    # decrease where the simulation has one (a Stribeck peak stopped 10 % off its velocity, 130 σ²
    # above the machine's misfit), and its undamped steps overshoot — the steps that deliver are
    # damped ones along the valley of the Stribeck peak's level and smoothing velocity, 5–10 % of
    # the misfit each (600142: after 30 of them 48 % above the misfit at the machine's own
    # parameters).  Such a fit uses the forward-difference Jacobian of the simulation throughout
    exact_end = any(getattr(state.comps[k].cand, "changes_own_motion", False) for i in axes for k in free[i])
    exact = exact_end
    for it in range(1, max_iter + 1):
        filt = state.filters(noise)
        sigs = axis_signals(data, run)
        steps: dict[int, tuple[list[int], np.ndarray]] = {}     # axis: (free components, Jacobian)
        for i in axes:
            ks = free[i]
            if not ks:
                continue
            J = _jacobian_axis(state, data, sigs, filt, i, [state.comps[k] for k in ks])[fm]
            steps[i] = (ks, J)
        if not steps:
            converged = True
            break
        if exact:
            fd = _fd_jacobians(state, steps, rw, evaluate)
            if fd is None:
                break
            steps = fd
        improved_any = False
        pred0 = 0.0
        for jacobian in (("finite-difference",) if exact else ("linearised", "finite-difference")):
            if jacobian == "finite-difference" and not exact:
                # the linearised Jacobian (rigid-body loop) can point the wrong way where the
                # model's own dynamics matter (a resonance near the bandwidth): when its step
                # promised more than 10 σ² + 1 % of the misfit above the noise floor and no
                # damping made it deliver, the exact Jacobian
                # by forward differences of the simulation (n_params simulations)
                if not pred0 > 10.0 + 1e-2 * max(0.0, sum(sse.values()) - n_res):
                    break
                fd = _fd_jacobians(state, steps, rw, evaluate)
                if fd is None:
                    break
                steps = fd
                lam = {i: 1e-3 for i in axes}
            for attempt in range(8):
                trial = state.copy()
                pred = 0.0          # decrease of the SSE the linearised model predicts for the step
                for i, (ks, J) in steps.items():
                    s = np.sqrt(np.sum(J * J, axis=0))
                    s = np.where(s > 0, s, 1.0)
                    Js = J / s
                    # Levenberg–Marquardt step: least squares of [J; √λ·I] Δ = [r; 0] (columns scaled)
                    A_aug = np.vstack([Js, math.sqrt(lam[i]) * np.eye(Js.shape[1])])
                    b_aug = np.concatenate([rw[i], np.zeros(Js.shape[1])])
                    dp = np.linalg.lstsq(A_aug, b_aug, rcond=None)[0] / s
                    off = 0
                    for k in ks:
                        n = trial.comps[k].p.size
                        new_p = trial.comps[k].cand.clip(trial.comps[k].p + dp[off:off + n])
                        dp[off:off + n] = new_p - trial.comps[k].p          # the step actually taken
                        trial.comps[k].p = new_p
                        off += n
                    Jd = J @ dp
                    pred += float(2.0 * rw[i] @ Jd - Jd @ Jd) / noise[i].sigma_w2
                tot_old = sum(sse.values())
                if attempt == 0 and jacobian == "linearised":
                    pred0 = pred
                if attempt == 0 and all(v <= 1e-1 for v in lam.values()) and it > 1 \
                        and 0.0 <= pred < 1e-3 + 1e-5 * max(0.0, tot_old - n_res):
                    # the (nearly undamped) step predicts no decrease worth a simulation: converged
                    # (a negative prediction is a step cut by the parameter bounds: tried as usual)
                    converged = True
                    break
                if not trial.valid():
                    for i in lam:
                        lam[i] *= 10.0
                    continue
                try:
                    run_t, rw_t, sse_t = evaluate(trial)
                except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
                    for i in lam:
                        lam[i] *= 10.0
                    continue
                tot_new = sum(sse_t.values())
                if tot_new <= tot_old:
                    rel = (tot_old - tot_new) / max(tot_old, 1e-300)
                    small_lam = all(v <= 1e-1 for v in lam.values())
                    state, run, rw, sse = trial, run_t, rw_t, sse_t
                    for i in lam:
                        lam[i] = max(lam[i] / 10.0, 1e-9)
                    improved_any = True
                    # SSE is in units of the noise variance: a decrease far below one is no information;
                    # nor is one below 1e-5 of the misfit above the noise floor (a misspecified model,
                    # SSE ≫ n) once the steps are undamped, or in three damped steps in a row (a crawl
                    # along a valley of weakly determined parameters at 1e-6 of an SSE of 1e12)
                    dec, thr_mis = tot_old - tot_new, 1e-5 * max(0.0, tot_old - n_res)
                    crawl = crawl + 1 if dec < thr_mis else 0
                    if (small_lam and (rel < tol or dec < 1e-3 or dec < thr_mis)) or crawl >= 3:
                        converged = True
                    break
                for i in lam:
                    lam[i] *= 10.0
            if improved_any or converged:
                break
        if converged or not improved_any:
            if exact_end and not exact:
                exact, converged, crawl = True, False, 0
                lam = {i: 1e-3 for i in axes}
                continue
            converged = converged or not improved_any
            break
    return state, run, FitInfo(it, sse, converged)



def _fd_jacobians(state: ModelState, steps: dict[int, tuple[list[int], np.ndarray]], rw: dict,
                  evaluate) -> dict[int, tuple[list[int], np.ndarray]] | None:
    """Forward-difference Jacobians J = −∂ε_w/∂p of the free parameters per axis (None if a
    perturbed model does not simulate)."""
    out = {}
    for i, (ks, J) in steps.items():
        cols = []
        for k in ks:
            p0 = state.comps[k].p
            for j in range(p0.size):
                h = 1e-6 * max(abs(float(p0[j])), 1e-3)
                pert = state.copy()
                pp = p0.copy()
                pp[j] += h
                pert.comps[k].p = pp
                if not pert.valid():
                    pp[j] -= 2.0 * h
                    h = -h
                    if not pert.valid():
                        return None
                try:
                    _, rw_p, _ = evaluate(pert)
                except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
                    return None
                cols.append((rw[i] - rw_p[i]) / h)
        out[i] = (ks, np.column_stack(cols))
    return out


def component_covariances(state: ModelState, data: TrialData, noise: Sequence[AxisNoise], run: ModelRun,
                          trial_mask: np.ndarray | None = None) -> None:
    """Set ``cov`` of every component from the Jacobian at the fit (sandwich with the noise autocovariance)."""
    tm = np.ones(data.n_trials, bool) if trial_mask is None else np.asarray(trial_mask, bool)
    fm = data.flat_mask(tm)
    filt = state.filters(noise)
    sigs = axis_signals(data, run)
    for i in range(data.n_axes):
        comps = state.on_axis(i)
        if not comps:
            continue
        J = _jacobian_axis(state, data, sigs, filt, i, comps)[fm]
        C = covariance(J, data.flat_trial[fm], noise[i].acov)
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            R = C / np.outer(sd, sd)
        names = [(c, j) for c in comps for j in range(c.p.size)]
        off = 0
        for c in comps:
            n = c.p.size
            c.cov = C[off:off + n, off:off + n]
            # correlations of the fitted parameters: within the component, and the strongest one
            # with a parameter of another component on this axis (e.g. the recalibration).  A
            # parameter with no direction in the fit (zero variance: a ripple's held force pinned
            # at 0) has no correlation and is left out, its name with it
            fitted = np.diag(C)[off:off + n] > 0.0
            c.corr_params = [nm for nm, f in zip(c.cand.param_names, fitted) if f]
            c.corr = np.nan_to_num(R[off:off + n, off:off + n][np.ix_(fitted, fitted)])
            others = [k for k in range(len(names)) if names[k][0] is not c]
            corr_other: list[dict] = []
            c.corr_other = corr_other
            for j in range(n):
                if others and fitted[j]:
                    k = max(others, key=lambda k: abs(np.nan_to_num(R[off + j, k])))
                    oc, oj = names[k]
                    corr_other.append({"parameter": c.cand.param_names[j], "with": oc.cand.key,
                                         "with_parameter": oc.cand.param_names[oj],
                                         "correlation": float(np.nan_to_num(R[off + j, k]))})
            off += n


# ------------------------------------------------------------------------------ screening
@dataclass
class ScreenResult:
    """Score of one candidate on the current residual."""

    cand: Candidate
    eta: dict
    beta: np.ndarray
    dsse: float              # reduction of the whitened SSE (units of σ_w²)
    wald: float
    dof: int
    p_value: float
    cv: float                # withheld SSE (units of σ_w²)
    spanned: bool            # columns lie in the span of the current model
    contribution: np.ndarray | None = field(repr=False, default=None)
    spanned_by: list = field(default_factory=list)
    # starts of the nonlinear fit [(η, β)] and the joint step of the current components for each
    # (set by screen() for a candidate not spanned), then the selection's withheld baseline and
    # the multiplicity-adjusted p-value (NaN until forward_select sets them)
    starts: list[tuple[dict, np.ndarray]] | None = field(repr=False, default=None)
    start_shifts: list[np.ndarray] | None = field(repr=False, default=None)
    base_cv: float = math.nan
    p_adj: float = math.nan


def _project_out(Q: np.ndarray, Z: np.ndarray) -> np.ndarray:
    return Z - Q @ (Q.T @ Z) if Q.shape[1] else Z


def measured_signals(data: TrialData, sigs) -> list[list[AxisSignals]]:
    """:class:`~gpff_opt.diagnosis.residual.AxisSignals` of the *measured* motion, y = r − e_measured
    (the model run's controller output, amplifier force, mass and gain kept), per batch and axis.

    Used to screen the candidates that change the motion they are a function of
    (``changes_own_motion``: sharp frictions, which make the machine stick).  The regressor at
    sample k reads v(k − 1) and passes the strictly proper S·G_F: it depends on the noise up to
    k − 2 only, so it is uncorrelated with the whitened residual's innovation at k and least
    squares on it stays consistent; only the screen uses it, the fit is the simulated model's."""
    out = []
    for b, row in zip(data.batches, sigs):
        out.append([AxisSignals(b.r[:, :, i] - b.e[:, :, i], s.u, s.x0, s.Ts, s.k, s.m, s.fa)
                    for i, s in enumerate(row)])
    return out


def screen_signals(cand: Candidate, data: TrialData, sigs):
    """The signals ``cand`` is screened with: the model's motion, or the measured motion for a
    candidate that ``changes_own_motion`` (see :func:`measured_signals`)."""
    if getattr(cand, "changes_own_motion", False):
        return measured_signals(data, sigs)
    return sigs


def screen(cand: Candidate, data: TrialData, sigs, filt: Filters, eps: np.ndarray, X: np.ndarray,
           Q: np.ndarray, noise: AxisNoise, comps_names: Sequence[str], refine: bool = True,
           fm: np.ndarray | None = None) -> ScreenResult:
    """Scan, refine and score ``cand`` against residual ``eps`` (whitened, flat) given the
    current model's whitened Jacobian ``X`` (with orthonormal basis ``Q``)."""
    axis = cand.axis
    fm = np.ones(data.n_flat, bool) if fm is None else fm
    s2 = noise.sigma_w2
    eps_p = _project_out(Q, eps)
    sigs = screen_signals(cand, data, sigs)

    def columns(eta):
        Z = _flat_columns(data, sigs, filt, axis, lambda sb: cand.screen(sb, eta))[fm]
        return Z

    def dsse_of(Z):
        Zp = _project_out(Q, Z)
        nz = np.sqrt(np.einsum("ij,ij->j", Zp, Zp))
        n0 = np.sqrt(np.einsum("ij,ij->j", Z, Z))
        if np.any(nz <= 1e-6 * np.maximum(n0, 1e-300)):
            return 0.0, Zp, True
        b, _ = _lstsq(Zp, eps_p)
        fit = Zp @ b
        return float(2 * eps_p @ fit - fit @ fit), Zp, False

    scan = []
    if getattr(cand, "family", "") == "periodic" and int(data.position_group.max()) + 1 >= 3:
        scan = _periodic_scan(cand, data, columns, dsse_of, Q, eps_p, fm)
    else:
        for eta in cand.grid():
            Z = columns(eta)
            d, Zp, sp = dsse_of(Z)
            scan.append((d, dict(eta), sp))
    best = max(scan, key=lambda t: t[0])
    d0, eta, spanned = best
    # other local maxima of the scan: starts for the nonlinear fit
    order = sorted(range(len(scan)), key=lambda j: -scan[j][0])
    starts: list[dict] = []
    for j in order:
        if len(starts) >= 3:
            break
        if all(any(abs(math.log(scan[j][1][k] / e2[k])) > 0.15 for k in scan[j][1]) for e2 in starts) or not starts:
            starts.append(scan[j][1])
    if refine and not spanned:
        admissible = cand.bounds()
        for key, (lo, hi) in cand.refine_bounds(eta).items():
            if key in admissible:
                lo, hi = max(lo, admissible[key][0]), min(hi, admissible[key][1])
            if not (lo > 0 and hi > lo):
                continue

            def neg(logv, key=key):
                e2 = dict(eta)
                e2[key] = math.exp(logv)
                return -dsse_of(columns(e2))[0]

            res = optimize.minimize_scalar(neg, bounds=(math.log(lo), math.log(hi)), method="bounded",
                                           options={"xatol": 1e-4, "maxiter": 25})
            if res.success and -res.fun > d0:
                eta[key] = math.exp(res.x)
                d0 = -res.fun
    Z = columns(eta)
    k = Z.shape[1]
    d, Zp, spanned = dsse_of(Z)
    if spanned:
        # which current components span it
        names = []
        if X.shape[1]:
            coef, _ = _lstsq(X, Z)
            contrib = np.abs(coef) * np.sqrt(np.sum(X * X, axis=0))[:, None]
            share = contrib.sum(axis=1)
            if share.sum() > 0:
                share = share / share.sum()
            names = [comps_names[j] for j in range(len(comps_names)) if share[j] > 0.05]
        return ScreenResult(cand, eta, np.zeros(k), 0.0, 0.0, k, 1.0, math.inf, True, None, sorted(set(names)))
    XZ = np.concatenate([X, Z], axis=1)
    beta_all, _ = _lstsq(XZ, eps)
    beta = beta_all[X.shape[1]:]
    # the joint fit's step of the current components (their parameters in X's column order)
    shift = beta_all[:X.shape[1]]
    C = covariance(XZ, data.flat_trial[fm], noise.acov)
    Cz = C[X.shape[1]:, X.shape[1]:]
    try:
        wald = float(beta @ linalg.solve(Cz, beta, assume_a="pos"))
    except (linalg.LinAlgError, ValueError):
        wald = float(beta @ linalg.pinv(Cz) @ beta)
    pval = float(stats.chi2.sf(wald, k + getattr(cand, "n_screen_nl", len(cand.nl_keys))))
    # withheld score: fit on the other folds, squared error on the withheld fold
    cv = cv_baseline(data, eps, XZ, s2, fm)
    contribution = Zp @ _lstsq(Zp, eps_p)[0]
    out = ScreenResult(cand, eta, beta, d / s2, wald, k, pval, cv, False, contribution)
    extra, shifts = [], [shift]
    for e2 in starts[1:]:
        Z2 = columns(e2)
        b2, _ = _lstsq(np.concatenate([X, Z2], axis=1), eps)
        extra.append((e2, b2[X.shape[1]:]))
        shifts.append(b2[:X.shape[1]])
    out.starts = [(eta, beta)] + extra
    out.start_shifts = shifts
    return out


def _periodic_scan(cand, data: TrialData, columns, dsse_of, Q, eps_p, fm) -> list:
    """Pitch scan of a position-periodic candidate in two stages.

    1. *Local*: on a coarse grid of spatial frequencies κ (step 1/(4·stroke)), fit the two
       columns with separate coefficients at every start position (no phase coherence
       across positions needed, so the score is smooth in κ).  The fit is formed from sums
       over the rows of every trial (:func:`_grouped_fit`), never as the dense
       (samples × 2·positions) matrix: O(n·(q + 2)) per κ, linear in the data.
    2. *Coherent*: at the best local κ_c, the local complex amplitudes a_g rotate with the
       start position as a_g ∝ exp(i 2π δκ x̄_g) when the true frequency is κ_c + δκ; the
       periodogram |Σ_g w_g a_g exp(−i 2π δκ x̄_g)|² over δκ ∈ [−step, step] gives δκ, which
       is then scored with the shared-coefficient (global) model.
    """
    k_lo, k_hi, dk_c = cand.kappa_range()
    grid = np.arange(k_lo, k_hi + 0.5 * dk_c, dk_c)
    ft = data.flat_trial[fm]
    n_g = int(data.position_group.max()) + 1
    xbar = np.array([data.group_positions[g][cand.axis] for g in range(n_g)]) + 0.5 * cand.stroke
    # rows of one trial are contiguous: per-trial sums by np.add.reduceat, then summed per group
    starts = np.flatnonzero(np.r_[True, ft[1:] != ft[:-1]])
    run_group = data.position_group[ft[starts]]
    onehot = np.zeros((n_g, starts.size))
    onehot[run_group, np.arange(starts.size)] = 1.0
    local = []
    for kap in grid:
        Z = columns({"pitch": 1.0 / kap})
        b, nrm = _grouped_fit(Z, Q, eps_p, starts, onehot)
        local.append((float(b @ _grouped_rhs(Z, eps_p, starts, onehot)), b, nrm))
    vals = np.array([t[0] for t in local])
    peaks = [j for j in range(vals.size) if (j == 0 or vals[j] >= vals[j - 1]) and (j == vals.size - 1 or vals[j] >= vals[j + 1])]
    peaks = sorted(peaks, key=lambda j: -vals[j])[:3]
    out = []
    dks = np.linspace(-dk_c, dk_c, 241)
    for j in peaks:
        kap = grid[j]
        b, nrm = local[j][1], local[j][2]
        a = b[1::2] - 1j * b[0::2]
        w = nrm[0::2] + nrm[1::2]
        P = np.abs(np.exp(-2j * np.pi * np.outer(dks, xbar)) @ (w * a)) ** 2
        pk = [m for m in range(1, dks.size - 1) if P[m] >= P[m - 1] and P[m] >= P[m + 1]]
        pk = sorted(pk, key=lambda m: -P[m])[:2] or [int(np.argmax(P))]
        for m in pk:
            kk = kap + dks[m]
            if not (k_lo <= kk <= k_hi):
                continue
            eta = {"pitch": 1.0 / kk}
            d, _, sp = dsse_of(columns(eta))
            out.append((d, eta, sp))
    # 3. *Uninformative local stage*: when the local score hardly varies with κ (spread below
    #    25 % of its largest value), the per-position coefficients are fitting something that is
    #    not periodic within a stroke (a residual gain- or delay-like error scales the input at
    #    every κ alike), so its peaks say nothing about a pitch longer than the stroke — the
    #    range where the local fit sees less than a period: score the coherent model there on a
    #    global grid, with the resolution the phase across all positions gives (step
    #    1/(3·span), at most 120 points).  Shorter pitches keep the local stage's candidates (a
    #    global grid over them, many more pitches, let a short-pitch term fit part of a large
    #    cable force in the first step).
    flat = vals.size > 2 and float(vals.max() - vals.min()) <= 0.25 * max(float(vals.max()), 1e-300)
    k_long = min(k_hi, 1.0 / max(float(cand.stroke), 1e-9))
    if not out:
        for kap in grid:
            eta = {"pitch": 1.0 / kap}
            d, _, sp = dsse_of(columns(eta))
            out.append((d, eta, sp))
    if flat and k_long > k_lo:
        span = max(float(getattr(cand, "span", 0.0)), 1e-9)
        n = int(min(120, max(2, math.ceil((k_long - k_lo) * 3.0 * span) + 1)))
        for kap in np.linspace(k_lo, k_long, n):
            eta = {"pitch": 1.0 / kap}
            d, _, sp = dsse_of(columns(eta))
            out.append((d, eta, sp))
    return out


def _grouped_rhs(Z: np.ndarray, eps: np.ndarray, starts: np.ndarray, onehot: np.ndarray) -> np.ndarray:
    """[Z_gᵀ ε]_g stacked (2·n_g,): Z's two columns with a separate copy per position group."""
    h = onehot @ np.add.reduceat(Z * eps[:, None], starts, axis=0)        # (n_g, 2)
    return h.reshape(-1)


def _grouped_fit(Z: np.ndarray, Q: np.ndarray, eps_p: np.ndarray, starts: np.ndarray,
                 onehot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ε_p on (I − QQᵀ)·[Z restricted to each position group], without forming
    the (n × 2·n_g) matrix: its Gram matrix is blockdiag(Z_gᵀZ_g) − MᵀM with M = [Q_gᵀZ_g]_g,
    and its right-hand side [Z_gᵀε_p]_g (ε_p ⊥ Q), all sums over the rows of a trial —
    O(n·(q + 2)) per pitch, linear in the data.  Returns (coefficients (2·n_g,), column norms²)."""
    n_g = onehot.shape[0]
    k = Z.shape[1]
    zz = np.add.reduceat(Z[:, :, None] * Z[:, None, :], starts, axis=0)          # per trial (k, k)
    Gd = np.einsum("gt,tij->gij", onehot, zz)
    G = np.zeros((n_g * k, n_g * k))
    for g in range(n_g):
        G[g * k:(g + 1) * k, g * k:(g + 1) * k] = Gd[g]
    if Q.shape[1]:
        qz = np.add.reduceat(Q[:, :, None] * Z[:, None, :], starts, axis=0)     # per trial (q, k)
        M = np.einsum("gt,tqi->qgi", onehot, qz).reshape(Q.shape[1], n_g * k)
        G -= M.T @ M
    h = _grouped_rhs(Z, eps_p, starts, onehot)
    nrm = np.diag(G).copy()
    keep = nrm > 1e-12 * max(float(nrm.max()), 1e-300)
    b = np.zeros(n_g * k)
    if np.any(keep):
        Gk = G[np.ix_(keep, keep)]
        sc = np.sqrt(np.diag(Gk))
        try:
            bk = linalg.solve(Gk / np.outer(sc, sc), h[keep] / sc, assume_a="pos") / sc
        except (linalg.LinAlgError, ValueError):
            bk = linalg.lstsq(Gk / np.outer(sc, sc), h[keep] / sc)[0] / sc
        b[keep] = bk
    return b, nrm


def cv_baseline(data: TrialData, eps: np.ndarray, X: np.ndarray, s2: float, fm: np.ndarray | None = None) -> float:
    """Withheld SSE (units of ``s2``) of regressing ``eps`` on ``X``: fit on the other folds,
    squared error on each withheld fold (no columns: the residual itself)."""
    fm = np.ones(data.n_flat, bool) if fm is None else fm
    fold = data.fold[data.flat_trial[fm]]
    cv = 0.0
    for f in range(data.n_folds):
        tr, te = fold != f, fold == f
        if not np.any(te) or not np.any(tr):
            continue
        if X.shape[1]:
            b, _ = _lstsq(X[tr], eps[tr])
            rr = eps[te] - X[te] @ b
        else:
            rr = eps[te]
        cv += float(rr @ rr)
    return cv / s2


# ------------------------------------------------------------------------------ forward selection
@dataclass
class SelectionStep:
    """One step of the forward selection on an axis (for the report)."""

    axis: int
    step: int
    chosen: str | None
    candidates: list            # [{"name", "key", "dsse", "wald", "p_value", "p_adjusted", "cv", "eta"}]
    cv_base: float
    accepted: bool
    reason: str
    aliased_with: list = field(default_factory=list)


def _held_at_bound(comps: Sequence[Component], X: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Which columns of the current model's Jacobian ``X`` (components ``comps`` in order) belong
    to a parameter held at a bound of its component (:meth:`Candidate.clip`) that the residual
    ``eps`` pushes against: bool, shape (n_params,).

    At a fit whose parameter sits at its bound, the residual's gradient along that parameter is
    not zero — it is the bound's multiplier.  Its column is no direction the model can move in, so
    it is no part of the model's span for a screen: kept in the design it takes the share of the
    remainder it is correlated with (600138: a Coulomb friction's smoothing velocity at its lower
    bound claimed 92 % of a Stribeck peak's remainder, and the nested increment was not seen)."""
    held = np.zeros(X.shape[1], bool)
    if not X.shape[1]:
        return held
    g = X.T @ eps          # the direction each parameter alone would move in: sign(g)
    off = 0
    for c in comps:
        for j in range(c.p.size):
            if g[off + j] != 0.0:
                q = np.array(c.p, float)
                q[j] += math.copysign(1e-9 * max(1.0, abs(q[j])), g[off + j])
                held[off + j] = bool(c.cand.clip(q)[j] == c.p[j])
        off += c.p.size
    return held


def _axis_design_free(state: ModelState, data: TrialData, run: ModelRun, noise: Sequence[AxisNoise], axis: int,
                      exclude: Sequence[Component] = ()):
    """:func:`_axis_design` and the mask (n_params,) of the Jacobian columns kept in ``X`` (the
    columns of parameters held at a bound, :func:`_held_at_bound`, are left out)."""
    filt = state.filters(noise)
    sigs = axis_signals(data, run)
    res = residuals(data, run)
    eps = _flat_resid(data, res, filt, axis)
    comps = [c for c in state.on_axis(axis) if c not in exclude]
    X = _jacobian_axis(state, data, sigs, filt, axis, comps)
    names = []
    for c in comps:
        names += [c.cand.key] * c.p.size
    free = ~_held_at_bound(comps, X, eps)
    X = X[:, free]
    names = [nm for nm, f in zip(names, free) if f]
    if X.shape[1]:
        s = np.sqrt(np.sum(X * X, axis=0))
        Q, _ = linalg.qr(X / np.where(s > 0, s, 1.0), mode="economic")
    else:
        Q = np.zeros((X.shape[0], 0))
    return filt, sigs, eps, X, Q, names, free


def _axis_design(state: ModelState, data: TrialData, run: ModelRun, noise: Sequence[AxisNoise], axis: int,
                 exclude: Sequence[Component] = ()):
    """The screen's design of ``axis``: (filters, signals, whitened residual ε (n_flat,), the
    current components' Jacobian X (n_flat, n_free) without the columns of parameters held at a
    bound, its orthonormal basis Q, the component key of every column of X)."""
    return _axis_design_free(state, data, run, noise, axis, exclude)[:6]


def _look_ahead(ok: list, eligible: list, state: ModelState, data: TrialData, run: ModelRun,
                noise: Sequence[AxisNoise], axis: int, s2: float, n_seeds: int = 3):
    """The seed (among the leading candidates) whose best pair has the lowest withheld score.

    Returns (seed, its score, {id(seed): score} of every seed tried), or None.
    """
    filt, sigs, eps, X, Q, names = _axis_design(state, data, run, noise, axis)
    seeds = []
    for r in sorted(ok, key=lambda r: r.cv)[:n_seeds] + sorted(ok, key=lambda r: -r.dsse)[:n_seeds]:
        if r not in seeds and not r.cand.replaces:
            seeds.append(r)
    seeds = seeds[:n_seeds + 1]
    best, best_score = None, math.inf
    scores = {}
    for sd in seeds:
        Zs = _flat_columns(data, screen_signals(sd.cand, data, sigs), filt, axis,
                           lambda sb, sd=sd: sd.cand.screen(sb, sd.eta))
        X2 = np.concatenate([X, Zs], axis=1)
        sc = np.sqrt(np.einsum("ij,ij->j", X2, X2))
        Q2, _ = linalg.qr(X2 / np.where(sc > 0, sc, 1.0), mode="economic")
        score = sd.cv
        for c in eligible:
            if c is sd.cand or c.replaces or c.requires:
                continue
            r2 = screen(c, data, sigs, filt, eps, X2, Q2, noise[axis], names + [sd.cand.key] * Zs.shape[1],
                        refine=False)
            if not r2.spanned and r2.p_value * 10 < 1.0:
                score = min(score, r2.cv)
        scores[id(sd)] = score
        if score < best_score:
            best, best_score = sd, score
    return None if best is None else (best, best_score, scores)


def _floor_p(gt, dsse: float, noise: AxisNoise) -> float:
    """p value of the gap test (:func:`~gpff_opt.diagnosis.residual.gap_test` ``gt``) of the
    remainder once a candidate's linearised fit removes ``dsse`` (units of σ_w²)."""
    ratio = max(0.0, gt.T / noise.sigma_w2 - dsse) / max(1, gt.n1)
    return float(stats.f.sf(ratio, max(1.0, gt.n1 * noise.rho), max(1.0, gt.n2 * noise.rho)))


def _linear_dsse(cand: Candidate, eta: dict, data: TrialData, design, s2: float) -> float:
    """Linearised reduction of the whitened SSE (units of ``s2``) by ``cand``'s columns at ``eta``,
    projected off the model's Jacobian (``design`` from :func:`_axis_design`)."""
    filt, sigs, eps, X, Q, names = design
    Z = _flat_columns(data, screen_signals(cand, data, sigs), filt, cand.axis, lambda sb: cand.screen(sb, eta))
    Zp, ep = _project_out(Q, Z), _project_out(Q, eps)
    b, _ = _lstsq(Zp, ep)
    fit = Zp @ b
    return float(2 * ep @ fit - fit @ fit) / s2


#: in a trace (see :func:`forward_select`), a second kind of candidate that removes at least this
#: share of what the best removes makes the trace unattributable
TRACE_RIVAL_SHARE = 0.5


def _trace_rivals(sig: list) -> list:
    """Screen results (each a different candidate) that explain a trace about equally: the best
    by δSSE and every candidate of another kind within :data:`TRACE_RIVAL_SHARE` of it, or an
    empty list when the best stands alone."""
    if len(sig) < 2:
        return []
    ranked = sorted(sig, key=lambda r: -r.dsse)
    top = ranked[0]
    rivals = [r for r in ranked[1:] if r.cand.name != top.cand.name and r.dsse >= TRACE_RIVAL_SHARE * top.dsse]
    return [top] + rivals if rivals else []


def _targeted_pass(eligible: list, state: ModelState, data: TrialData, run: ModelRun, noise: Sequence[AxisNoise],
                   axis: int, alpha: float, n_resamples: int, seed: int) -> tuple[dict, float, int]:
    """Targeted randomization test (:mod:`~gpff_opt.diagnosis.targeted`) of every eligible
    candidate that is neither nested nor spanned by the model.

    Returns ({key: Bonferroni-adjusted p} of those that reject at ``alpha``, the smallest
    unadjusted p, the number of candidates tested)."""
    filt, sigs, eps, X, Q, names = _axis_design(state, data, run, noise, axis)
    basis = flip_basis(data, eps, noise[axis], axis, n_resamples=n_resamples, seed=seed)
    s2 = noise[axis].sigma_w2
    out = []
    for c in eligible:
        if c.requires or c.replaces:
            continue
        sg = screen_signals(c, data, sigs)
        r = targeted_test(c, lambda eta, c=c, sg=sg: _flat_columns(data, sg, filt, axis,
                                                                 lambda sb: c.screen(sb, eta)), Q, eps, s2, basis)
        if r is not None:
            out.append(r)
    m = len(out)
    passed = {r.cand.key: min(1.0, r.p_value * m) for r in out if r.p_value * m < alpha}
    return passed, min((r.p_value for r in out), default=1.0), m


def forward_select(state: ModelState, run: ModelRun, data: TrialData, noise: Sequence[AxisNoise],
                   library: Sequence[Candidate], axis: int, alpha: float = 0.01, max_effects: int = 4,
                   min_share: float = 0.02, progress=None, rejected: list | None = None,
                   lookahead: bool = True, start_iter: int = 3, trace_share: float | None = None,
                   n_resamples: int = 4000, seed: int = 0, targeted_after_effects: bool = False
                   ) -> tuple[ModelState, ModelRun, list[SelectionStep], list[dict]]:
    """Forward selection of effect groups on one axis (module docstring).

    The selection stops when the remaining gap is at the noise floor, or when it is a trace:
    below ``trace_share`` of the (whitened, above-noise) gap it started from and less than the
    noise energy itself (F statistic < 2).

    An accepted candidate with several starts (other local maxima of its scan) is fitted
    ``start_iter`` Gauss–Newton iterations from each; only the best is iterated to convergence.

    Where the omnibus gap test sees the remainder at the noise floor, the step goes on with the
    candidates whose *targeted* test rejects (:mod:`~gpff_opt.diagnosis.targeted`: the largest
    SSE reduction over the candidate's scan grid against ``n_resamples`` sign flips of the
    trials' residuals, signs drawn with ``seed``; Bonferroni over the candidates tested at
    ``alpha``): the omnibus test spreads a small structured remainder over every sample, the
    candidate's matched filter does not.  The chosen one still has to improve the withheld
    score and survive the nonlinear fit.  At the noise floor this targeted pass runs only while
    no effect has been accepted on the axis, unless ``targeted_after_effects``: after a first
    effect it costs one more full scan of the library in every explained diagnosis (40 trials ×
    2000 samples: ≈ 2.1 s → 4.6 s median, side by side), while a trace stop (below) keeps its own
    targeted check.

    Returns the new state and run, the steps taken and the list of candidates found to lie in
    the span of the model (aliased with it, e.g. amplifier gain with the recalibration).
    """
    trace_share = TRACE_SHARE if trace_share is None else float(trace_share)
    steps: list[SelectionStep] = []
    span_aliases: list[dict] = []
    rejected = [] if rejected is None else rejected
    done: set = set()
    lib = [c for c in library if c.axis == axis]
    s2 = noise[axis].sigma_w2
    n_acc = 0
    # candidates whose regressors lie in the span of the current (recalibrated) model
    filt, sigs, eps, X, Q, names = _axis_design(state, data, run, noise, axis)
    for c in lib:
        if c.requires:
            continue
        Z = _flat_columns(data, screen_signals(c, data, sigs), filt, axis, lambda sb, c=c: c.screen(sb, c.grid()[0]))
        Zp = _project_out(Q, Z)
        nz, n0 = np.sqrt(np.einsum("ij,ij->j", Zp, Zp)), np.sqrt(np.einsum("ij,ij->j", Z, Z))
        if np.all(nz <= 1e-6 * n0):
            r = screen(c, data, sigs, filt, eps, X, Q, noise[axis], names, refine=False)
            done.add(c.key)
            span_aliases.append({"name": c.name, "key": c.key, "axis": axis, "spanned_by": r.spanned_by,
                                 "r2": 1.0})
        elif getattr(c, "aliases_model", False) and np.all(nz <= 0.1 * n0):
            # (nearly) in the span: a model with a delay or an exact ZOH plant makes the amplifier
            # force differ slightly from m·a + d·v, but ≥ 99 % of the gain column is the
            # recalibration's — the data cannot tell them apart
            done.add(c.key)
            span_aliases.append({"name": c.name, "key": c.key, "axis": axis,
                                 "spanned_by": sorted({nm for nm in names if nm.startswith("mass_damping")}) or names,
                                 "r2": float(1.0 - np.max((nz / np.maximum(n0, 1e-300)) ** 2))})
    for step in range(1, max_effects + 4):
        accepted_names = {c.cand.name for c in state.on_axis(axis) if c.status in ("accepted", "aliased")}
        eligible = [c for c in lib if c.key not in done
                    and all(r in accepted_names for r in c.requires)
                    and c.name not in accepted_names]
        if not eligible or n_acc >= max_effects:
            break
        gt = gap_test(data, residuals(data, run), noise[axis])
        targeted: dict = {}
        in_trace = False
        at_floor = gt.p_value is not None and gt.p_value >= alpha
        found_on_axis = any(c.status == "accepted" for c in state.on_axis(axis))
        if at_floor and found_on_axis and not targeted_after_effects:
            steps.append(SelectionStep(axis, step, None, [], 0.0, False,
                                       f"the remaining gap is at the repeat-noise floor (F statistic {gt.ratio:.4g}, "
                                       f"p = {gt.p_value:.3g})"))
            break
        if at_floor:
            # the omnibus test sees no gap; a candidate's own matched filter may still see it
            # (targeted.py): the step goes on with the candidates whose targeted test rejects
            targeted, t_min, m_t = _targeted_pass(eligible, state, data, run, noise, axis, alpha,
                                                  n_resamples, seed)
            if not targeted:
                steps.append(SelectionStep(axis, step, None, [], 0.0, False,
                                           f"the remaining gap is at the repeat-noise floor (F statistic {gt.ratio:.4g}, "
                                           f"p = {gt.p_value:.3g}) and no candidate's targeted test rejects "
                                           f"(smallest p = {t_min:.3g} before the correction for {m_t} candidates)"))
                break
            eligible = [c for c in eligible if c.key in targeted]
        excess_w = max(0.0, gt.T / s2 - gt.n1)
        if step == 1:
            excess_first = excess_w
        elif excess_w < trace_share * excess_first and gt.ratio < 2.0:
            # what is left is a trace of the gap the selection started from (e.g. the small
            # mismatch of a sharp friction's discretisation): naming effects for it would
            # attribute the model's own approximations to the machine — unless one candidate
            # passes its targeted test and explains the whole trace (the remainder after it at
            # the repeat-noise floor, checked after the screen below)
            targeted, t_min, m_t = _targeted_pass(eligible, state, data, run, noise, axis, alpha,
                                                  n_resamples, seed)
            trace_msg = (f"the remaining gap is a trace ({100 * excess_w / excess_first:.2g} % of the "
                         f"gap the selection started from, below {100 * trace_share:.2g} %, and its F "
                         f"statistic {gt.ratio:.3g} < 2)")
            if not targeted:
                steps.append(SelectionStep(axis, step, None, [], 0.0, False, trace_msg))
                break
            eligible = [c for c in eligible if c.key in targeted]
            in_trace = True
        results = []
        base_cache = {}
        for c in eligible:
            repl = tuple(k for k in state.on_axis(axis) if k.cand.name in c.replaces)
            # a nested candidate (Stribeck over Coulomb) is screened as an increment over the
            # component it replaces, which stays in the design: a test of nested models
            excl = () if getattr(c, "nested", False) else repl
            key = tuple(id(k) for k in excl)
            if key not in base_cache:
                base_cache[key] = _axis_design_free(state, data, run, noise, axis, exclude=excl)
            filt, sigs, eps, X, Q, names, free = base_cache[key]
            if repl and hasattr(c, "set_from"):
                c.set_from(repl[0].p)
            r = screen(c, data, sigs, filt, eps, X, Q, noise[axis], names)
            if r.start_shifts is not None:
                # the joint step in the order of every parameter (none for one held at its bound)
                r.start_shifts = [_expand(sh, free) for sh in r.start_shifts]
            r.base_cv = cv_baseline(data, eps, X, s2)
            results.append(r)
        m_total = sum(c.multiplicity() for c in eligible)
        for r in results:
            r.p_adj = min(1.0, r.p_value * m_total)
            if r.spanned:
                done.add(r.cand.key)
                span_aliases.append({"name": r.cand.name, "key": r.cand.key, "axis": axis,
                                     "spanned_by": r.spanned_by})
        if targeted:
            # significance is the targeted test's (its randomization p value, Bonferroni over the
            # candidates tested); the share rule has no gap to be a share of
            for r in results:
                r.p_adj = targeted[r.cand.key]
            sig = [r for r in results if not r.spanned]
            if in_trace:
                sig = [r for r in sig if _floor_p(gt, r.dsse, noise[axis]) >= alpha]
                if not sig:
                    steps.append(SelectionStep(axis, step, None, [], 0.0, False, trace_msg + "; no candidate whose "
                                               "targeted test rejects explains the whole trace"))
                    break
                rivals = _trace_rivals(sig)
                if rivals:
                    # the trace is structure of no one effect's form: several kinds take up about
                    # as much of it (independent machine 600125, Coulomb friction alone: after it
                    # a ripple, a cogging force and a cable slab each remove 2,054–2,081 σ_w² of
                    # a trace of about 2,900 — the discretisation of sharp friction, not a ripple)
                    steps.append(SelectionStep(axis, step, None, [], 0.0, False, trace_msg + "; it is explained "
                                               "about equally by " + ", ".join(f"{r.cand.key} (δSSE {r.dsse:.4g} σ²)"
                                                                             for r in rivals)
                                               + ": not the signature of one effect"))
                    break
        else:
            sig = [r for r in results if not r.spanned and r.p_adj < alpha and r.dsse >= min_share * excess_w]
        ok = [r for r in sig if r.cv < r.base_cv]
        table = [{"name": r.cand.name, "key": r.cand.key, "dsse": r.dsse, "wald": r.wald, "p_value": r.p_value,
                  "p_adjusted": r.p_adj, "cv": r.cv, "cv_base": r.base_cv, "eta": r.eta, "spanned": r.spanned}
                 for r in results]
        cv0 = results[0].base_cv if results else 0.0
        best = min(ok, key=lambda r: r.cv) if ok else None
        # look-ahead: when no single candidate explains (nearly) all of the remaining gap, two
        # effects may be mixed and the best single one can be a wrong compromise (or none
        # generalises alone); score the leading candidates by the best withheld score each
        # reaches together with a partner
        # (only while there is room for the partner: n_acc + 2 ≤ max_effects)
        if lookahead and n_acc + 2 <= max_effects and len(sig) >= 2 \
                and (best is None or best.dsse < 0.95 * excess_w):
            la = _look_ahead(sig, eligible, state, data, run, noise, axis, s2)
            if la is not None:
                # the best single candidate keeps its place unless another seed's pair is clearly
                # better than its own best pair (not a tie between the two orders of one pair)
                own = la[2].get(id(best), best.cv) if best is not None else cv0
                thr_la = stats.chi2.ppf(1.0 - alpha, 1) + 1e-3 * abs(own)
                if la[0] is not best and la[1] < own - thr_la:
                    best = la[0]
        if best is None:
            steps.append(SelectionStep(axis, step, None, table, cv0, False,
                                       "no candidate is significant against the repeat-noise floor, improves the "
                                       f"withheld score and explains at least {100 * min_share:.0f} % of the remaining gap"))
            break
        # aliasing: another significant candidate explaining the same part as well
        thr = stats.chi2.ppf(1.0 - alpha, 1)
        aliases = []
        for r in sig:
            if r is best or r.contribution is None or best.contribution is None:
                continue
            cb, cr = best.contribution, r.contribution
            corr = float(cb @ cr / math.sqrt(max((cb @ cb) * (cr @ cr), 1e-300)))
            if corr > 0.98 and (best.dsse - r.dsse) < thr and (r.cv - best.cv) < thr:
                aliases.append(r)
        new = state.copy()
        new_comps = [c for c in new.comps if not (c.axis == axis and c.cand.name in best.cand.replaces)]
        status = "aliased" if aliases else "accepted"
        fits = []
        if best.starts is None:
            best.starts = [(best.eta, best.beta)]
        # a candidate screened with the measured motion (friction) starts from the joint fit of
        # the screen: its level *and* the step of the current components (the recalibrated
        # damping has taken up part of the friction; adding the friction on top of it starts
        # the fit across a ridge of the misfit from the machine's parameters)
        shifts = best.start_shifts if getattr(best.cand, "changes_own_motion", False) else None
        if hasattr(best.cand, "fit_held_force"):
            # the held force is a nested parameter: selected with f_h pinned at 0, tested on the
            # final model (held_force_test, from the engine)
            best.cand.fit_held_force = False
        for si, (eta_s, beta_s) in enumerate(best.starts):
            comp = Component(best.cand, best.cand.clip(best.cand.init_params(beta_s, eta_s)), status,
                             aliases=[a.cand for a in aliases], step=step, targeted=bool(targeted))
            trial_state = new.copy()
            trial_state.comps = [c.copy() for c in new_comps] + [comp]
            if shifts is not None and si < len(shifts):
                shifted = _shifted_start(trial_state, state, axis, best.cand, shifts[si])
                if shifted.valid():
                    trial_state = shifted
            if not trial_state.valid():
                continue
            try:
                # several starts: a few iterations each, then only the best one is carried on
                fits.append(gauss_newton(trial_state, data, noise, axes=[axis],
                                         max_iter=start_iter if len(best.starts) > 1 else 20))
            except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
                continue        # this start does not simulate: try the next one
        def reject(reason: str, step_reason: str, said: str, **extra) -> None:
            """The chosen candidate is not accepted: recorded (rejected, steps, progress) and done."""
            done.add(best.cand.key)
            rejected.append({"name": best.cand.name, "key": best.cand.key, "axis": axis, "reason": reason, **extra})
            steps.append(SelectionStep(axis, step, best.cand.key, table, cv0, False, step_reason))
            if progress:
                progress(f"axis {axis}: step {step}: {best.cand.key} not accepted: {said}")

        if not fits:
            reject("no start of the nonlinear fit is a valid model that simulates (invalid, unstable or divergent)",
                   "no start of the nonlinear fit is a valid model that simulates",
                   "no start of the fit is a valid model that simulates")
            continue
        cand_state, cand_run, info = min(fits, key=lambda t: sum(t[2].sse.values()))
        sse_now = _whitened_sse(data, run, noise[axis])
        if len(best.starts) > 1 and (not info.converged or not sum(info.sse.values()) < sse_now):
            try:
                # 10 iterations: every component is refitted jointly once the selection ends
                cand_state, cand_run, info = gauss_newton(cand_state, data, noise, axes=[axis], max_iter=10)
            except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
                pass
        if not sum(info.sse.values()) < sse_now:
            # the linearised screen promised a decrease the exact model does not deliver
            why = "the nonlinear fit does not improve on the current model"
            reject(why, why, why)
            continue
        fitted_comp = next(c for c in cand_state.comps if c.cand is best.cand)
        ok_phys, why = best.cand.plausible(fitted_comp.p)
        unresolved = ""
        if not ok_phys and hasattr(best.cand, "bound_reference"):
            # a parameter at the bound of its range is a sign of a different effect only if the
            # data prefer the bound: where the linearised SSE reduction is the same with the
            # parameter inside its range (a mode above the band the trials excite shows only
            # its compliance; its damping is not resolved), the effect stands
            ref = best.cand.bound_reference(fitted_comp.p)
            if ref is not None:
                repl_b = tuple(k for k in state.on_axis(axis) if k.cand.name in best.cand.replaces)
                excl_b = () if getattr(best.cand, "nested", False) else repl_b
                cached = base_cache.get(tuple(id(k) for k in excl_b))
                # (filters, signals, ε, X, Q, names) of the screen's design, without the free mask
                design = None if cached is None else cached[:6]
                if design is not None:
                    d_fit = _linear_dsse(best.cand, best.cand.eta(fitted_comp.p), data, design, s2)
                    d_ref = _linear_dsse(best.cand, ref, data, design, s2)
                    if d_fit - d_ref < stats.chi2.ppf(1.0 - alpha, 1):
                        ok_phys, unresolved = True, why.split(":")[0] + f": not resolved by the data " \
                            f"(the SSE reduction at {ref} is within {d_fit - d_ref:.2g} σ² of the fit's)"
        if not ok_phys:
            reject(why, f"not physical after the nonlinear fit: {why}", why,
                   parameters=best.cand.physical(fitted_comp.p, None)[0])
            continue
        state, run = cand_state, cand_run
        done.add(best.cand.key)
        for a in aliases:
            done.add(a.cand.key)
        n_acc += 1
        steps.append(SelectionStep(axis, step, best.cand.key, table, cv0, True,
                                   "significant, improves the withheld score" + (" (aliased)" if aliases else "")
                                   + (f"; {unresolved}" if unresolved else ""),
                                   [a.cand.key for a in aliases]))
        if progress:
            progress(f"axis {axis}: step {step}: {best.cand.key} (p_adj = {best.p_adj:.2g}, "
                     f"withheld SSE {best.base_cv:.4g} → {best.cv:.4g})" + (f", aliased with {[a.cand.key for a in aliases]}" if aliases else ""))
    return state, run, steps, span_aliases


def _free_held_force(reference: ModelState, start: ModelState, data: TrialData, noise: Sequence[AxisNoise],
                     comp: Component) -> tuple[tuple[ModelState, ModelRun, FitInfo] | None, float, float, float, int]:
    """Refit the axis of the ripple ``comp`` from ``start`` with its held force f_h free.

    Returns (the free fit, or None where it fails; the whitened SSE of ``reference`` and of the
    free fit, σ_w²; the free fit's f_h, N; the number of residual samples).  The candidate is
    left with f_h free (``fit_held_force`` True) only if the fit succeeded: the caller decides."""
    cand = comp.cand
    if not isinstance(cand, ForceConstantRippleCandidate):
        raise InputTypeError(f"comp: expected a force-constant ripple component, got {cand.key}")
    axis = comp.axis
    n_res = max(1, int(np.count_nonzero(data.flat_mask(np.ones(data.n_trials, bool)))))
    sse_ref = _whitened_sse(data, reference.simulate(data), noise[axis])
    cand.fit_held_force = True
    try:
        fit = gauss_newton(start, data, noise, axes=[axis])
    except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
        cand.fit_held_force = False
        return None, sse_ref, math.nan, math.nan, n_res
    fh = float(next(c for c in fit[0].comps if c.cand is cand).p[2])
    return fit, sse_ref, _whitened_sse(data, fit[1], noise[axis]), fh, n_res


def held_force_test(state: ModelState, data: TrialData, noise: Sequence[AxisNoise], comp: Component,
                    alpha: float) -> tuple[tuple[ModelState, ModelRun, FitInfo] | None, dict]:
    """Nested test of the held force f_h of a ripple ``comp`` fitted with f_h pinned at 0.

    Refits the axis of ``comp`` with f_h free (from the pinned fit) and keeps it free only if the
    whitened SSE drops significantly: a likelihood-ratio (F) test of one parameter,
    ΔSSE·ρ / max(1, SSE_free/n) > χ²₁(1 − ``alpha``), with ΔSSE in units of the repeat-noise
    floor σ_w², ρ the effective-sample factor of the whitened noise (its leftover correlation,
    as in the gap test), and the remaining misfit per sample, where above the floor, as the
    variance of what is left (as the stability test inflates by the gap ratio).

    Returns ((state, run, info) of the free fit when f_h is significant, else None: the
    candidate is left with f_h pinned, ``comp.cand.fit_held_force`` False; record), ``record``
    with the SSE reduction, the statistic, its threshold and the free fit's f_h (N).
    """
    fit, sse_pin, sse_free, fh, n_res = _free_held_force(state, state, data, noise, comp)
    dsse = sse_pin - sse_free
    infl = max(1.0, sse_free / n_res)
    stat = dsse * noise[comp.axis].rho / infl
    thr = float(stats.chi2.ppf(1.0 - alpha, 1))
    rec = {"dsse": float(dsse), "statistic": float(stat), "threshold": thr, "inflate": float(infl),
           "holding_force": fh}
    if fit is None or not stat > thr:
        comp.cand.fit_held_force = False       # type: ignore[attr-defined]
        return None, rec
    return fit, rec


def held_force_replaces(state: ModelState, data: TrialData, noise: Sequence[AxisNoise], comp: Component,
                        cog: Component, alpha: float) -> tuple[tuple[ModelState, ModelRun, FitInfo] | None, dict]:
    """Whether the ripple ``comp`` (f_h pinned at 0) with its held force f_h free explains what a
    cogging term ``cog`` on its axis explains.

    The held part of the ripple, −(b_s sin θ + b_c cos θ)·f_h, is a cogging force of the ripple's
    pitch and phase: the model with f_h free and without ``cog`` is nested in the model with the
    pinned ripple and ``cog`` (the cogging's pitch and phase at the ripple's).  Selected with f_h
    pinned, a cogging term takes the held part up, bent off the ripple's pitch by what else it
    absorbs (independent machine 600221, PI-lead holding a 0.91 N offset force: a cogging term at
    28 mm beside a 25.3 mm ripple); freeing f_h with that term still in leaves it to wander.  The
    test: ``cog`` is the held force when dropping it for f_h raises the whitened SSE by no more
    than χ²(1 − ``alpha``) of the n_cog − 1 parameters saved, ΔSSE·ρ / max(1, SSE/n) as in
    :func:`held_force_test`.

    Returns ((state, run, info) of the model without ``cog`` and f_h free, when it is, else None:
    f_h is left pinned; record), ``record`` with the SSE change, the statistic, its threshold and
    the free fit's f_h (N).
    """
    reduced = ModelState(state.base, [c for c in state.comps if c.cand is not cog.cand])
    fit, sse_with, sse_free, fh, n_res = _free_held_force(state, reduced, data, noise, comp)
    dsse = sse_free - sse_with
    stat = dsse * noise[comp.axis].rho / max(1.0, sse_with / n_res)
    thr = float(stats.chi2.ppf(1.0 - alpha, max(1, cog.p.size - 1)))
    rec = {"dsse": float(dsse), "statistic": float(stat), "threshold": thr, "holding_force": fh}
    if fit is None or not stat <= thr:
        comp.cand.fit_held_force = False       # type: ignore[attr-defined]
        return None, rec
    return fit, rec


def _expand(shift: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``shift`` of the kept columns (``free``) as a vector over every column (0 where not kept)."""
    out = np.zeros(free.size)
    out[free] = shift
    return out


def _shifted_start(trial: ModelState, state: ModelState, axis: int, cand: Candidate, shift: np.ndarray) -> ModelState:
    """``trial`` (the current components without those ``cand`` replaces, then ``cand``) with the
    screen's joint step ``shift`` added to the current components of ``axis``.

    ``shift`` is in the column order of the screen's design: the components of ``axis`` in
    ``state`` except those ``cand`` replaces (kept for a nested candidate; their entries are
    then skipped, the candidate starts from their fitted values)."""
    out = trial.copy()
    nested = getattr(cand, "nested", False)
    kept = [j for j, c in enumerate(state.comps) if not (c.axis == axis and c.cand.name in cand.replaces)]
    off = 0
    for j, c in enumerate(state.comps):
        if c.axis != axis or (c.cand.name in cand.replaces and not nested):
            continue
        d = np.asarray(shift[off:off + c.p.size], float)
        off += c.p.size
        if j in kept and d.size == c.p.size and np.all(np.isfinite(d)):
            k = kept.index(j)
            out.comps[k].p = c.cand.clip(out.comps[k].p + d)
    return out


# ------------------------------------------------------------------------------ stability check
def stability_test(state: ModelState, run: ModelRun, data: TrialData, noise: Sequence[AxisNoise],
                   comp: Component, inflate: float = 1.0) -> tuple[float, str]:
    """Test whether the parameters of ``comp`` are the same in every speed group (or, with one
    speed, in both halves of the start positions): a Chow test on the linearised model.

    The effect's Jacobian columns are repeated with the indicator of each group but the first
    (so they can differ there); the Wald statistic of those interaction coefficients uses the
    covariance of the estimate under the noise autocovariance, inflated by ``inflate`` (the
    ratio of the remaining gap to the noise floor, so that an unexplained remainder counts as
    noise).  Returns (p value, grouping used).
    """
    axis = comp.axis
    if data.n_speeds >= 2:
        groups, what = data.speed_group, "speed"
    else:
        pos = data.positions[:, axis]
        groups, what = (pos > np.median(pos)).astype(int), "position half"
    if len(set(groups.tolist())) < 2:
        return 1.0, what
    filt = state.filters(noise)
    sigs = axis_signals(data, run)
    eps = _flat_resid(data, residuals(data, run), filt, axis)
    comps = state.on_axis(axis)
    X = _jacobian_axis(state, data, sigs, filt, axis, comps)
    off = 0
    cols = None
    for c in comps:
        if c is comp:
            cols = slice(off, off + c.p.size)
        off += c.p.size
    Je = X[:, cols]
    # a parameter pinned by its candidate (a ripple's held force f_h = 0) has a zero column: no
    # direction of the fit, so none that can differ between groups (not counted in the dof)
    Je = Je[:, np.any(Je != 0.0, axis=0)]
    fg = groups[data.flat_trial]
    extra = [Je * (fg == g)[:, None] for g in sorted(set(groups.tolist()))[1:]]
    XA = np.concatenate([X] + extra, axis=1)
    b, _ = _lstsq(XA, eps)
    C = covariance(XA, data.flat_trial, noise[axis].acov) * max(1.0, inflate)
    k = XA.shape[1] - X.shape[1]
    bi = b[X.shape[1]:]
    Ci = C[X.shape[1]:, X.shape[1]:]
    try:
        w = float(bi @ linalg.solve(Ci, bi, assume_a="pos"))
    except (linalg.LinAlgError, ValueError):
        w = float(bi @ linalg.pinv(Ci) @ bi)
    return float(stats.chi2.sf(w, k)), what
