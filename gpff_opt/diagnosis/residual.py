"""Residuals, the repeat-noise floor and the gap map ("where" the sim-to-real gap lies).

The residual of a trial is ε = e_measured − e_model for the same reference, feedforward and
start position.  An unmodelled force F at the plant input appears, to first order, as
ε ≈ S·G0·(F/k) (paper eq. (10) with the force added to the input), which is what the effect
library regresses on (:mod:`gpff_opt.diagnosis.effects`).

Noise floor
-----------
Repeats of one experiment differ by noise only: their deviations from the condition mean,
scaled by √(k/(k−1)) for k repeats, are samples of the measurement noise as it appears in
the error (−S·n for sensor noise n, plus any non-reproducible disturbance).  From them come

* the noise standard deviation σ (m) and spectrum, for the gap map;
* a prewhitening filter A(q⁻¹)·W(q⁻¹), so that regression on A·W·ε is generalised least
  squares and the noise in it is close to white.  Sensor noise appears in the error as −S·n,
  whose spectrum vanishes at low frequency (S has zeros at z = 1), so W is the inverse of the
  nominal loop's sensitivity with those zeros moved to z = ρ < 1 (:func:`inverse_sensitivity`,
  stable; W·S is flat above a corner of 1/(4 T_trial) Hz), and A is an AR model (Yule–Walker)
  of the W-filtered deviations that whitens what W leaves (other noise sources, model error);
* the autocovariance of the whitened noise (lags 0 … L, Bartlett weights so the estimate is
  positive semi-definite), used for the covariance of least-squares estimates and the
  effective number of samples of a quadratic form.

Without repeats the floor comes from the *initial dwell* of every trial (every axis at rest
before the first motion): there the model and the machine are both at rest, so the residual
is the noise as it appears in the error, and W, filtered from the trial start, sees the same
start-up as everywhere else (``source = "dwell"``; the floor then misses any noise that
only comes with motion, so repeats remain the better experiment).  Only when the initial
dwells are too short does a model residual stand in (``source = "residual"``), and then no
test against the floor is made.

Gap test (model-free)
---------------------
For condition c with k repeats and mean whitened residual m_c, T = Σ_c k·‖m_c‖² has
expectation ‖AWδ‖² + n₁σ_w² (δ the reproducible gap, n₁ the number of condition samples),
independent of the deviations behind σ_w² (n₂ = Σ_c (k_c − 1)·N_c samples).  The ratio
(T/n₁)/σ_w² is F-distributed under "no gap" with degrees of freedom n·ρ, where
ρ = c₀²/Σ_l c_l² corrects for the remaining autocorrelation (Var Σw² = 2nΣ_l c_l²).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol, Sequence

import numpy as np
from scipy import linalg, signal, stats

from ..errors import InputError
from ..plant.fast_loop import sos_dc_gain, sos_of
from ..plant.lti import DiscreteTF
from .data import PHASES, TrialData
from .model import MachineModel

__all__ = ["ModelRun", "run_model", "residuals", "AxisSignals", "axis_signals", "AxisNoise",
           "estimate_noise", "whiten", "whitening_sos", "sos_of", "sos_dc_gain", "force_filter", "inverse_sensitivity", "GapTest", "gap_test", "gap_energy", "gap_map", "welch_psd"]


# ------------------------------------------------------------------------------ model runs
class RunModel(Protocol):
    """What :func:`axis_signals` reads of the model behind a :class:`ModelRun`: a
    :class:`MachineModel`, or the light stand-in of a fit
    (:meth:`gpff_opt.diagnosis.selection.ModelState.simulate`)."""

    @property
    def axes(self) -> Sequence[Any]:
        """Per axis an object with ``mass`` (kg), ``gain`` and ``effects``."""
        ...

    def delayed_input(self, u: np.ndarray, axis: int, u_rest: Any = None) -> np.ndarray:
        """The amplifier input after the computational delay of ``axis``, shape of ``u``."""
        ...


@dataclass
class ModelRun:
    """Noise-free trials of a model for every trial of a :class:`TrialData`.

    Attributes
    ----------
    model : MachineModel or RunModel
        The model simulated (what :func:`axis_signals` reads of it).
    e, u : list of ndarray, shape (N, n_b, n_axes) per batch
        Simulated error (m) and plant input (N).
    """

    model: RunModel
    e: list
    u: list


def run_model(model: MachineModel, data: TrialData, trial_mask: np.ndarray | None = None) -> ModelRun:
    """Simulate ``model`` on the trials of ``data`` (same r, f, ρ; no noise).

    With ``trial_mask`` only those trials are simulated (a nonlinear model); the others are
    left as zeros and must not be used.
    """
    es, us = [], []
    for b in data.batches:
        sel = None if trial_mask is None else np.asarray(trial_mask, bool)[b.idx]
        e, u = model.simulate(b.r, b.f, b.positions, sel)
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(u))):
            raise InputError("model simulation diverged (non-finite error); the model's loop is not usable "
                             "for these trials")
        es.append(e)
        us.append(u)
    return ModelRun(model, es, us)


def residuals(data: TrialData, run: ModelRun) -> list[np.ndarray]:
    """ε = e_measured − e_model per batch, shape (N, n_b, n_axes)."""
    return [b.e - e for b, e in zip(data.batches, run.e)]


def _lag(x: np.ndarray) -> np.ndarray:
    """x one sample late; before k = 0 the signal holds its value at k = 0 (the machine rests
    at its equilibrium there, see :class:`AxisSignals`)."""
    out = np.empty_like(x)
    out[0] = x[0]
    out[1:] = x[:-1]
    return out


class AxisSignals:
    """Motion signals of one axis in one batch, from a model run (not from the measurement).

    Attributes (shape (N, n_b) unless noted): ``y`` displacement from ρ (at k = 0 the model's
    static equilibrium offset, zero with integral action), ``x`` = ρ + y, ``v`` = δy,
    ``a`` = δ²y (δ = (1 − q⁻¹)/Ts), ``u`` controller output and ``fa`` the force the amplifier
    produces (N; the model run's delayed amplifier force when it provides one, else k·u); the
    same one sample earlier with suffix ``l`` (``xl``, ``vl``, ``al``, ``ul``, ``fal``: the
    values plant effects are evaluated at); ``x0`` (n_b,) start positions; ``k`` force
    constant, ``m`` mass of the axis in the model; ``Ts``.

    Every trial starts at rest at the model's static equilibrium: before k = 0 every signal
    holds its value at k = 0 (velocity and acceleration zero), so a static force present at
    the start position is part of the regressors (not subtracted) and the linear filters start
    in their steady state (:meth:`gpff_opt.diagnosis.selection.Filters.apply`).
    """

    def __init__(self, y: np.ndarray, u: np.ndarray, x0: np.ndarray, Ts: float, k: float, m: float,
                 fa: np.ndarray | None = None) -> None:
        self.y, self.u, self.x0, self.Ts, self.k, self.m = y, u, x0, Ts, k, m
        self.fa = k * u if fa is None else fa
        self.x = x0[None, :] + y
        self.v = np.diff(y, axis=0, prepend=y[:1]) / Ts
        self.a = np.diff(self.v, axis=0, prepend=self.v[:1]) / Ts
        self.yl = _lag(y)
        self.xl = x0[None, :] + self.yl
        self.vl = _lag(self.v)
        self.al = _lag(self.a)
        self.ul = _lag(u)
        self.fal = _lag(self.fa)

    @property
    def shape(self) -> tuple[int, int]:
        return self.y.shape


def axis_signals(data: TrialData, run: ModelRun) -> list[list[AxisSignals]]:
    """``sig[b][i]``: :class:`AxisSignals` of axis i in batch b of a model run."""
    out = []
    fas = getattr(run, "fa", None) or [None] * len(run.e)
    for b, e, u, fa in zip(data.batches, run.e, run.u, fas):
        row = []
        for i, ax in enumerate(run.model.axes):
            m = ax.mass + sum(getattr(eff, "m2", 0.0) for eff in ax.effects if type(eff).__name__ == "FlexibleMode")
            if fa is not None:
                fa_i = fa[:, :, i]
            elif hasattr(run.model, "delayed_input"):
                # the amplifier's force; before k = 0 the input held its rest value u(0)
                fa_i = ax.gain * run.model.delayed_input(u[:, :, i], i, u_rest=u[0, :, i])
            else:
                fa_i = None
            row.append(AxisSignals(b.r[:, :, i] - e[:, :, i], u[:, :, i], b.positions[:, i], data.Ts, ax.gain, m,
                                   fa_i))
        out.append(row)
    return out


def force_filter(loop: Any, axis: int, gain: float) -> np.ndarray:
    """Second-order sections of S·G_F of one axis: a force (N) acting directly on the machine →
    error e (m), without the computational delay and the amplifier gain.

    The model's loop provides it as ``SGF`` when it has one; otherwise S·G0/k (S·G0: the
    feedforward → error path through the amplifier of force constant k, equal to S·G_F·k
    when the model has no delay)."""
    sgf = getattr(loop, "SGF", None)
    if sgf is not None:
        return np.asarray(sgf[axis], float)
    sos = np.array(loop.SG0[axis], float)
    sos[0, :3] /= gain
    return sos


# ------------------------------------------------------------------------------ noise floor
def inverse_sensitivity(S: DiscreteTF, rho: float) -> DiscreteTF:
    """W = S⁻¹ with the zeros of S at z = 1 moved to z = ρ (a stable, leaky inverse):
    W·S = Π (1 − q⁻¹)/(1 − ρ q⁻¹), flat above (1 − ρ)/(2π Ts) Hz."""
    g, num, den = S.factors()
    new_den = []
    for f in num:
        f = np.asarray(f, float)
        if f.size == 2 and f[0] == 1.0 and f[1] == -1.0:
            new_den.append(np.array([1.0, -rho]))
        else:
            new_den.append(f)
    return DiscreteTF.from_factors(den, new_den, S.Ts, gain=1.0 / g)


def whitening_sos(w_sos: np.ndarray, whitener: np.ndarray) -> np.ndarray:
    """The prewhitening W then A as one cascade of second-order sections.

    Parameters
    ----------
    w_sos : ndarray, shape (n_sections, 6)
        Second-order sections of the leaky inverse sensitivity W.
    whitener : ndarray, shape (p + 1,)
        FIR AR filter A(q⁻¹), ascending powers, A[0] = 1.

    Returns
    -------
    ndarray, shape (n_sections + ⌈p/2⌉, 6)
        W's sections followed by A factored into sections with their poles at the origin (one
        filter pass instead of two, and no per-row FIR loop: :func:`scipy.signal.lfilter` runs an
        FIR filter row by row in Python).
    """
    w_sos = np.asarray(w_sos, float)
    a = np.asarray(whitener, float).ravel()
    if a.size <= 1:          # A = 1: W alone (the callers never applied a one-tap A)
        return w_sos
    return np.concatenate([w_sos, signal.tf2sos(a, [1.0])], axis=0)


def whiten(x: np.ndarray, noise: "AxisNoise", axis: int = 0) -> np.ndarray:
    """Prewhiten along ``axis`` (default 0): the leaky inverse sensitivity W, then the AR filter A
    (one pass of :attr:`AxisNoise.white_sos`)."""
    return signal.sosfilt(noise.white_sos, x, axis=axis)


def _acov(series: Sequence[np.ndarray], max_lag: int) -> tuple[np.ndarray, int]:
    """Pooled biased autocovariance (lags 0..max_lag) of zero-mean series."""
    c = np.zeros(max_lag + 1)
    n = 0
    for s in series:
        N = s.shape[0]
        L = min(max_lag, N - 1)
        nfft = 1 << int(np.ceil(np.log2(2 * N)))
        S = np.fft.rfft(s, nfft)
        r = np.fft.irfft(S * np.conj(S), nfft)[:L + 1]
        c[:L + 1] += r
        n += N
    return c / max(n, 1), n


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of every run of consecutive True values in a 1-D boolean ``mask``."""
    d = np.diff(np.concatenate([[0], np.asarray(mask, bool).astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()))


def welch_psd(series: Sequence[np.ndarray], Ts: float, nperseg: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Average one-sided PSD (units²/Hz) of several series (Welch, Hann window; one segment length,
    at most ``nperseg`` and at most the shortest series, so every series counts on one grid)."""
    series = [np.asarray(s, float) for s in series if np.asarray(s).shape[0] > 0]
    if not series:
        return np.zeros(0), np.zeros(0)
    nps = min(nperseg, min(s.shape[0] for s in series))
    acc, w, f = np.zeros(0), 0, np.zeros(0)
    for j, s in enumerate(series):
        f_s, p = signal.welch(s, fs=1.0 / Ts, nperseg=nps, detrend=False)
        if j == 0:
            acc, f = np.zeros_like(p), f_s
        acc += p * s.shape[0]
        w += s.shape[0]
    return f, acc / max(w, 1)


@dataclass
class AxisNoise:
    """Noise floor of one axis (see the module docstring).

    Attributes
    ----------
    axis : int
    source : str
        ``"repeats"`` (deviations of repeated trials), ``"dwell"`` (no repeats: the residual
        in the initial dwell of every trial) or ``"residual"`` (no repeats, dwells too short:
        the residual of a model stands in, and no test against the noise floor is possible).
    sigma : float
        Standard deviation of the noise in the error (m).
    dof : int
        Number of noise samples behind the estimate.
    w_sos : ndarray
        Second-order sections of the leaky inverse sensitivity W of the nominal loop.
    whitener : ndarray, shape (p + 1,)
        FIR AR filter A(q⁻¹) applied after W, ascending powers, A[0] = 1.
    sigma_w2 : float
        Variance of the whitened noise A·W·ν.
    acov : ndarray, shape (L + 1,)
        Autocovariance of the whitened noise at lags 0 … L, with Bartlett weights
        (a positive semi-definite estimate).
    rho : float
        c₀²/Σ_{|l| ≤ L} c_l² ∈ (0, 1]: effective-sample factor of quadratic forms.
    freq, psd : ndarray
        One-sided noise PSD of the error (m²/Hz) at ``freq`` (Hz).
    n_repeated_conditions : int
    """

    axis: int
    source: str
    sigma: float
    dof: int
    w_sos: np.ndarray = field(repr=False)
    whitener: np.ndarray
    sigma_w2: float
    acov: np.ndarray = field(repr=False)
    rho: float
    freq: np.ndarray = field(repr=False)
    psd: np.ndarray = field(repr=False)
    n_repeated_conditions: int = 0
    w_corner_hz: float = 0.0

    @cached_property
    def white_sos(self) -> np.ndarray:
        """The prewhitening W then A as one cascade of second-order sections
        (:func:`whitening_sos`), shape (n_sections, 6)."""
        return whitening_sos(self.w_sos, self.whitener)

    def to_dict(self) -> dict:
        return {"axis": self.axis, "source": self.source, "sigma": self.sigma, "dof": self.dof,
                "ar_order": int(self.whitener.size - 1), "effective_sample_factor": self.rho,
                "n_repeated_conditions": self.n_repeated_conditions,
                "whitening_corner_hz": self.w_corner_hz}


def _deviations(data: TrialData, blocks: Sequence[np.ndarray], axis: int) -> list[np.ndarray]:
    """Scaled deviations from the condition mean of every repeated condition (one series per trial)."""
    out: list[np.ndarray] = []
    for idx in data.repeated_conditions:
        k = idx.size
        series = []
        for t in idx:
            b, j = data.trial_batch[t]
            series.append(blocks[b][:, j, axis])
        S = np.stack(series, axis=1)
        dev = (S - S.mean(axis=1, keepdims=True)) * np.sqrt(k / (k - 1.0))
        # k repeats give k − 1 independent deviations; keep k − 1 of them
        out.extend(dev[:, j] for j in range(k - 1))
    return out


def _initial_dwell(data: TrialData, blocks: Sequence[np.ndarray], axis: int, min_len: int) -> list[np.ndarray]:
    """The residual of every trial from its start up to its first motion on any axis (module docstring)."""
    out = []
    for b, blk in zip(data.batches, blocks):
        if b.phases is None:
            continue
        # every axis at rest: reference in its dwell phase and the feedforward not yet changing
        # (a feedforward that leads the reference moves the machine before r does)
        f_tol = 1e-9 * max(float(np.max(np.abs(b.f))), 1e-300)
        rest = np.all(b.phases == 0, axis=2) & np.all(np.abs(b.f - b.f[:1]) <= f_tol, axis=2)
        for j in range(b.n_b):
            k = int(np.argmin(rest[:, j])) if not np.all(rest[:, j]) else b.N
            if k >= min_len:
                out.append(blk[:k, j, axis])
    return out


def estimate_noise(data: TrialData, model: MachineModel | None = None,
                   fallback_residual: Sequence[np.ndarray] | None = None, ar_order: int = 8,
                   max_lag: int = 32, min_dwell_samples: int | None = None) -> list[AxisNoise]:
    """Noise floor per axis from repeated trials (or, without repeats, from the initial dwell of
    ``fallback_residual``, or the whole of it when the dwells are too short; module docstring).

    Parameters
    ----------
    data : TrialData
    model : MachineModel, optional
        The loop whose sensitivity defines the prewhitening W (default ``data.model``).
    fallback_residual : list of ndarray (N, n_b, n_axes), optional
        A model residual to use when no condition was repeated.
    ar_order : int
        Order p of the AR filter after W.
    max_lag : int
        L, lags of the whitened-noise autocovariance kept.
    min_dwell_samples : int, optional
        Initial-dwell samples needed (in total, per axis) for a floor without repeats; default
        20·(p + L).  Dwells shorter than 2·L samples are not used.
    """
    model = data.model if model is None else model
    cl = model.closed_loop()
    T_max = max(b.N for b in data.batches) * data.Ts
    f_corner = 1.0 / (4.0 * T_max)
    rho_leak = float(np.exp(-2.0 * np.pi * f_corner * data.Ts))
    reps = data.repeated_conditions
    out = []
    for i in range(data.n_axes):
        if reps:
            series = _deviations(data, [b.e for b in data.batches], i)
            source = "repeats"
            dof = int(sum((idx.size - 1) * data.records[idx[0]].n_samples for idx in reps))
        else:
            if fallback_residual is None:
                raise InputError("noise floor: no repeated trials and no residual to estimate the noise from; "
                                 "measure every condition at least twice")
            need = 20 * (ar_order + max_lag) if min_dwell_samples is None else int(min_dwell_samples)
            series = _initial_dwell(data, fallback_residual, i, 2 * max_lag)
            source = "dwell"
            if sum(s.shape[0] for s in series) < need:
                series = [blk[:, j, i] for blk in fallback_residual for j in range(blk.shape[1])]
                source = "residual"
            dof = int(sum(s.shape[0] for s in series))
        c_raw, _ = _acov(series, 0)
        sigma2 = float(c_raw[0])
        w_sos = sos_of(inverse_sensitivity(cl.sensitivity(i), rho_leak))
        ws = [signal.sosfilt(w_sos, s) for s in series]
        if not sigma2 > 0.0:
            scale = max(float(np.max(np.abs(b.e[:, :, i]))) for b in data.batches)
            sigma2 = (1e-12 * max(scale, 1e-300)) ** 2
            A = np.array([1.0])
            cw = np.zeros(max_lag + 1)
            cw[0] = sigma2
        else:
            c, _ = _acov(ws, ar_order)
            try:
                a = linalg.solve_toeplitz(c[:ar_order], c[1:ar_order + 1])
                A = np.concatenate([[1.0], -a])
                if not np.all(np.isfinite(A)):
                    raise linalg.LinAlgError
            except (linalg.LinAlgError, ValueError):
                A = np.array([1.0])
            wser = [signal.lfilter(A, [1.0], s) for s in ws]
            cw, _ = _acov(wser, max_lag)
            cw = cw * (1.0 - np.arange(max_lag + 1) / (max_lag + 1.0))   # Bartlett weights: PSD
        rho = float(cw[0] ** 2 / (cw[0] ** 2 + 2.0 * np.sum(cw[1:] ** 2)))
        f, p = welch_psd(series, data.Ts)
        out.append(AxisNoise(i, source, float(np.sqrt(sigma2)), dof, w_sos, A, float(cw[0]), cw, rho, f, p,
                             len(reps), f_corner))
    return out


# ------------------------------------------------------------------------------ gap tests
@dataclass
class GapTest:
    """Result of the model-free test of a residual against the repeat-noise floor.

    ``ratio`` = (T/n₁)/(D/n₂) (1 under no gap), ``p_value`` of the F test with effective
    degrees of freedom, ``excess_fraction`` = (T − n₁σ̂²)/T: the share of the whitened residual
    energy above the noise.  ``p_value`` is None when there are no repeats.
    """

    axis: int
    T: float
    D: float
    n1: int
    n2: int
    ratio: float
    p_value: float | None
    excess_fraction: float

    def significant(self, alpha: float) -> bool | None:
        return None if self.p_value is None else bool(self.p_value < alpha)

    def to_dict(self) -> dict:
        return {"F_statistic": self.ratio,
                "F_statistic_meaning": "mean square of the prewhitened residual over that of the noise floor "
                                       "(1 = at the noise floor)",
                "p_value": self.p_value, "excess_fraction": self.excess_fraction, "n_samples": self.n1,
                "noise_samples": self.n2}


def gap_test(data: TrialData, resid: Sequence[np.ndarray], noise: AxisNoise, trial_mask: np.ndarray | None = None,
             n_params: int = 0) -> GapTest:
    """Test the residual of one axis against the repeat-noise floor (module docstring).

    ``data`` should hold condition means (:meth:`TrialData.condition_means`, weights = number
    of repeats): then T = Σ_c k_c‖A W ε̄_c‖² is independent of the deviations behind σ_w².
    """
    i = noise.axis
    mask = np.ones(data.n_trials, bool) if trial_mask is None else np.asarray(trial_mask, bool)
    T = 0.0
    n1 = 0
    for b, blk in zip(data.batches, resid):
        sel = mask[b.idx]
        if not np.any(sel):
            continue
        W = whiten(blk[:, sel, i], noise)
        T += float(np.sum(b.weights()[sel] * np.sum(W * W, axis=0)))
        n1 += int(b.N * np.count_nonzero(sel))
    n2 = noise.dof
    s2 = noise.sigma_w2
    n1e = max(1, n1 - n_params)
    ratio = (T / n1e) / s2 if s2 > 0 else float("inf")
    if noise.source in ("repeats", "dwell") and n2 > 0:
        p = float(stats.f.sf(ratio, max(1.0, n1e * noise.rho), max(1.0, n2 * noise.rho)))
    else:
        p = None
    excess = max(0.0, T - n1e * s2)
    return GapTest(i, T, s2 * n2, n1, n2, float(ratio), p, float(excess / T) if T > 0 else 0.0)


def gap_energy(data: TrialData, resid: Sequence[np.ndarray], noise: AxisNoise,
               trial_mask: np.ndarray | None = None, sample_mask: np.ndarray | None = None) -> dict:
    """Raw (unwhitened) residual energy of one axis and its part above the noise floor.

    With weights w (repeats behind a condition mean): E = Σ w ε², noise part n·σ² with n
    the number of (condition) samples.  Returns ``{"energy", "noise_energy", "excess", "n",
    "rms", "gap_rms"}`` in m² (sums over samples) and m (RMS values).
    """
    i = noise.axis
    x = data.flatten([blk[:, :, i] for blk in resid])
    m = np.ones(x.shape[0], bool)
    if trial_mask is not None:
        m &= data.flat_mask(trial_mask)
    if sample_mask is not None:
        m &= sample_mask
    n = int(np.count_nonzero(m))
    w = data.flat_weight[m]
    E = float(np.sum(w * x[m] ** 2))
    Nn = n * noise.sigma ** 2
    ex = max(0.0, E - Nn)
    W = float(np.sum(w)) if n else 1.0
    return {"energy": E, "noise_energy": Nn, "excess": ex, "n": n,
            "rms": float(np.sqrt(E / W)) if n else 0.0, "gap_rms": float(np.sqrt(ex / W)) if n else 0.0}


def gap_map(data: TrialData, resid: Sequence[np.ndarray], noise: Sequence[AxisNoise], alpha: float = 0.01) -> dict:
    """Where the gap lies: per axis, by position, motion phase, speed and frequency.

    Returns
    -------
    dict
        ``{"axes": [{"axis", "rms", "noise_rms", "gap_rms", "snr", "test", "by_position",
        "by_phase", "by_speed", "by_frequency"}, ...]}`` — RMS in m, shares of the excess
        energy above the noise floor in [0, 1].
    """
    axes = []
    for nz in noise:
        i = nz.axis
        tot = gap_energy(data, resid, nz)
        test = gap_test(data, resid, nz)
        by_pos = []
        for g, pos in enumerate(data.group_positions):
            tm = data.position_group == g
            ge = gap_energy(data, resid, nz, trial_mask=tm)
            tg = gap_test(data, resid, nz, trial_mask=tm)
            by_pos.append({"position": pos.tolist(), "rms": ge["rms"], "gap_rms": ge["gap_rms"],
                           "share": ge["excess"] / tot["excess"] if tot["excess"] > 0 else 0.0,
                           "F_statistic": tg.ratio, "significant": tg.significant(alpha)})
        ph = data.phase_flat(i)
        by_phase = {}
        for k, name in enumerate(PHASES):
            sm = ph == k
            if not np.any(sm):
                continue
            ge = gap_energy(data, resid, nz, sample_mask=sm)
            by_phase[name] = {"fraction_of_samples": float(np.mean(sm)), "rms": ge["rms"], "gap_rms": ge["gap_rms"],
                              "share": ge["excess"] / tot["excess"] if tot["excess"] > 0 else 0.0}
        by_speed = []
        for s in range(data.n_speeds):
            tm = data.speed_group == s
            ge = gap_energy(data, resid, nz, trial_mask=tm)
            by_speed.append({"peak_velocity": data.peak_velocity[tm][0].tolist(), "rms": ge["rms"],
                             "gap_rms": ge["gap_rms"],
                             "share": ge["excess"] / tot["excess"] if tot["excess"] > 0 else 0.0})
        # √w·ε̄ has the noise level of one trial (w repeats averaged), comparable with the floor
        series = [np.sqrt(b.weights()[j]) * blk[:, j, i] for b, blk in zip(data.batches, resid) for j in range(blk.shape[1])]
        f, p = welch_psd(series, data.Ts)
        pn = np.interp(f, nz.freq, nz.psd) if nz.freq.size else np.zeros_like(f)
        ratio = p / np.maximum(pn, 1e-300)
        above = ratio > 2.0
        bands = [{"f_low": float(f[k]), "f_high": float(f[j]),
                  "excess_psd_sum": float(np.sum(np.maximum(p[k:j + 1] - pn[k:j + 1], 0.0)))}
                 for k, j in true_runs(above)]
        tot_exc = sum(b["excess_psd_sum"] for b in bands)
        for b in bands:
            b["share"] = b["excess_psd_sum"] / tot_exc if tot_exc > 0 else 0.0
        bands.sort(key=lambda b: -b["share"])
        axes.append({
            "axis": i, "rms": tot["rms"], "noise_rms": nz.sigma, "gap_rms": tot["gap_rms"],
            "snr": tot["gap_rms"] / nz.sigma if nz.sigma > 0 else None,
            "test": test.to_dict(), "significant": test.significant(alpha),
            "by_position": by_pos, "by_phase": by_phase, "by_speed": by_speed,
            "by_frequency": {"bands_above_noise": bands[:6], "freq": f, "residual_psd": p, "noise_psd": pn},
        })
    return {"axes": axes}
