"""Targeted test of the library's candidates against the repeat noise: a sign-flip randomization test.

The omnibus gap test (:func:`~gpff_opt.diagnosis.residual.gap_test`) compares the energy of the
whole whitened residual with the noise floor.  A structured remainder of λ (units of σ_w²) spread
over n samples moves that statistic by λ against a spread of about √(2n): over 40 trials ×
2,000 samples a small flexible mode with λ ≈ 100 is invisible to it (F ≈ 1.005 ± 0.007), while
the matched filter of the mode's own column sees it at ≈ 10 σ.

The targeted statistic of a candidate is the largest reduction of the whitened SSE its columns
give over its scan grid η (the columns projected off the current model's Jacobian, as in
:func:`~gpff_opt.diagnosis.selection.screen`), in units of σ_w²:

    T = max_η  gᵀ(ZpᵀZp)⁻¹g / σ_w²,   g = Zpᵀε.

Its null distribution comes from the data, not from a formula: the residual of each trial is
noise under H0 (zero mean, symmetric, independent between trials), so flipping the signs of the
trials' residuals leaves its distribution unchanged.  With the condition means the selection
works on (ε̄_c = mean of the k_c repeats), a resample is ε*_c = Σ_j s_j (ε̄_c + d_cj)/k_c, d_cj the
whitened deviation of trial j from its condition's mean, s_j = ±1.  The maximum over the grid is
taken in every resample, so the p value

    p = (1 + #{T*_b ≥ T}) / (1 + B)

accounts for the scan's multiplicity and for any correlation of the noise within a trial (the
truncated autocovariance behind the Wald tests does not resolve the narrow low-frequency notch of
the leaky prewhitening, and makes slow columns look up to five times more significant than they
are).  Over several candidates the p values are Bonferroni-corrected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
from scipy import linalg

from .data import TrialData
from .residual import AxisNoise, whiten

if TYPE_CHECKING:                      # for the annotations only (effects imports the plant)
    from .effects import Candidate

__all__ = ["TargetedResult", "FlipBasis", "flip_basis", "targeted_test"]


@dataclass
class TargetedResult:
    """Targeted test of one candidate.

    Attributes
    ----------
    cand : Candidate
    statistic : float
        T, the largest whitened SSE reduction over the grid (units of σ_w²).
    eta : dict
        The grid point where it is reached.
    p_value : float
        Randomization p value (not corrected for the number of candidates).
    n_resamples : int
    """

    cand: Candidate
    statistic: float
    eta: dict
    p_value: float
    n_resamples: int


@dataclass
class FlipBasis:
    """The residual and its sign-flip resamples as linear combinations of a few flat vectors.

    ``Y`` (n_flat, n_basis): per pseudo-trial, its whitened weighted residual ε (rows of that
    pseudo-trial, zero elsewhere) and its trials' deviations d_cj/√k_c; ``C`` (n_basis, B): the
    coefficients of every resample (mean of the signs for ε, the signs for the deviations)."""

    Y: np.ndarray
    C: np.ndarray


def flip_basis(data: TrialData, eps: np.ndarray, noise: AxisNoise, axis: int, n_resamples: int = 4000,
               seed: int = 0) -> FlipBasis:
    """Basis of the sign-flip resamples of the whitened residual ``eps`` of ``axis``.

    Parameters
    ----------
    data : TrialData
        The data the selection works on: condition means (with ``parent`` and ``members``) or
        single trials (then every trial's residual is flipped as a whole).
    eps : ndarray, shape (n_flat,)
        Whitened, √w-weighted residual of ``axis`` (flat, trial-major).
    noise : AxisNoise
    n_resamples : int
        B, number of resamples.
    seed : int
        Seed of the signs (the test is reproducible).
    """
    ft = data.flat_trial
    n_t = data.n_trials
    members = getattr(data, "members", None)
    parent = getattr(data, "parent", None)
    cols, owner = [], []          # owner: (pseudo-trial, -1 for ε / j for deviation j)
    rows_of = [np.flatnonzero(ft == c) for c in range(n_t)]
    for c in range(n_t):
        rows = rows_of[c]
        y = np.zeros(ft.size)
        y[rows] = eps[rows]
        cols.append(y)
        owner.append((c, -1))
        if members is None or parent is None or len(members[c]) < 2:
            continue
        idx = members[c]
        k = idx.size
        E = np.stack([parent.records[t].e[:, axis] for t in idx], axis=1)       # (N, k)
        W = whiten(E - E.mean(axis=1, keepdims=True), noise)                     # whitened deviations
        for j in range(k):
            y = np.zeros(ft.size)
            y[rows] = W[:, j] / math.sqrt(k)
            cols.append(y)
            owner.append((c, j))
    Y = np.stack(cols, axis=1)
    rng = np.random.default_rng(seed)
    C = np.zeros((len(owner), int(n_resamples)))
    c_of = np.array([o[0] for o in owner])
    j_of = np.array([o[1] for o in owner])
    for c in range(n_t):
        devs = np.flatnonzero((c_of == c) & (j_of >= 0))
        mean_col = np.flatnonzero((c_of == c) & (j_of < 0))[0]
        k = max(devs.size, 1)
        s = rng.choice([-1.0, 1.0], size=(k, C.shape[1]))
        C[mean_col] = s.mean(axis=0)
        if devs.size:
            C[devs] = s
    return FlipBasis(Y, C)


def targeted_test(cand, columns, Q: np.ndarray, eps: np.ndarray, s2: float, basis: FlipBasis,
                  grid: Sequence[dict] | None = None) -> TargetedResult | None:
    """Randomization test of one candidate (module docstring).

    Parameters
    ----------
    cand : Candidate
    columns : callable
        η ↦ the candidate's whitened weighted columns, shape (n_flat, k).
    Q : ndarray, shape (n_flat, q)
        Orthonormal basis of the current model's whitened Jacobian.
    eps : ndarray, shape (n_flat,)
        Whitened weighted residual.
    s2 : float
        σ_w², variance of the whitened noise.
    basis : FlipBasis
        From :func:`flip_basis` on the same residual.
    grid : sequence of dict, optional
        Scan grid (default ``cand.grid()``).

    Returns
    -------
    TargetedResult, or None when every grid point lies in the span of the model.
    """
    grid = cand.grid() if grid is None else grid
    B = basis.C.shape[1]
    t_star = np.full(B, -np.inf)
    t_obs, eta_obs = -np.inf, None
    for eta in grid:
        Z = columns(eta)
        Zp = Z - Q @ (Q.T @ Z) if Q.shape[1] else Z
        nz = np.sqrt(np.einsum("ij,ij->j", Zp, Zp))
        n0 = np.sqrt(np.einsum("ij,ij->j", Z, Z))
        if np.any(nz <= 1e-6 * np.maximum(n0, 1e-300)):
            continue
        Zs = Zp / nz
        G = Zs.T @ Zs
        try:
            L = linalg.cholesky(G, lower=True)
        except linalg.LinAlgError:
            continue
        g = linalg.solve_triangular(L, Zs.T @ eps, lower=True)
        t = float(g @ g) / s2
        A = linalg.solve_triangular(L, Zs.T @ basis.Y, lower=True)               # (k, n_basis)
        Gb = A @ basis.C                                                          # (k, B)
        tb = np.einsum("ij,ij->j", Gb, Gb) / s2
        np.maximum(t_star, tb, out=t_star)
        if t > t_obs:
            t_obs, eta_obs = t, dict(eta)
    if eta_obs is None:
        return None
    p = (1.0 + float(np.count_nonzero(t_star >= t_obs))) / (1.0 + B)
    return TargetedResult(cand, t_obs, eta_obs, p, B)
