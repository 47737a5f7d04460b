"""Did the machine stay the same during the experiment?  A test of the repeated trials.

The noise floor of a diagnosis comes from the deviations of repeated trials from their condition
mean (:mod:`.residual`).  That assumes the repeats are repeats: the same machine, the same
trajectory, only the sensor noise different.  A machine that changes while it is measured (an
amplifier gain that drifts as the coils warm up, a load that shifts, a temperature-dependent
friction) breaks that assumption silently: the change between repeats is counted as noise, the
floor rises, and the gap it causes looks "at the noise floor" (``no_effect_found``).

The change shows because it is *systematic*.  A machine whose rigid-body force constant, mass or
damping differs between two repeats of condition c gives deviations

    d_t = ε_t − ε̄_c ≈ X_c (β_t − β̄_c) + noise,        X_c = S·G_F·[δ²y, δy]   (per trial)

— the recalibration columns of the condition (a gain change is a common change of mass and
damping).  Sensor noise is not correlated with them.  Per repeated condition with k trials the
k − 1 independent deviations are regressed on X_c (whitened like every residual of the
diagnosis); the Wald statistic Σ_t β̂_tᵀ cov(β̂_t)⁻¹ β̂_t, with the sandwich covariance of the
whitened noise autocovariance (:func:`~.selection.covariance`), is χ²(2·Σ_c(k_c − 1)) when the
repeats are repeats.  A change is called one when it is significant (p below ``alpha``, default
1e-6) *and* material: the systematic part carries at least ``min_share`` (5 %) of the deviations'
energy (on the independent machines the null cases give 0.01–0.1 % with Wald values up to
≈ 3× the dof — quantised encoders — while a 4–8 % gain drift gives 95–99.7 %).  It says "the
machine changed during the experiment", with the largest deviation of a repeat from its
condition mean in the mass/damping combination, and makes the verdict "unexplained": no static
model, with or without the library's effects, describes a machine that drifts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats

from .data import TrialData
from .residual import AxisNoise, axis_signals, residuals, run_model

__all__ = ["RepeatabilityTest", "repeatability_test"]


@dataclass
class RepeatabilityTest:
    """Result of :func:`repeatability_test` for one axis.

    Attributes
    ----------
    axis : int
    wald : float
        Σ over independent deviations of β̂ᵀ cov⁻¹ β̂ (dimensionless).
    dof : int
        2 · Σ_c (k_c − 1).
    p_value : float
    significant : bool
        ``p_value < alpha`` and ``energy_share >= min_share``.
    relative_change : float
        Largest deviation of a repeat from its condition mean in the mass/damping combination,
        relative to the nominal mass (a gain change of x shows as ≈ −x).
    energy_share : float
        Share of the deviations' whitened energy that the systematic part explains (0–1).
    """

    axis: int
    wald: float
    dof: int
    p_value: float
    significant: bool
    relative_change: float
    energy_share: float

    def to_dict(self) -> dict:
        return {"axis": self.axis, "wald": self.wald, "dof": self.dof, "p_value": self.p_value,
                "significant": self.significant, "relative_change": self.relative_change,
                "energy_share": self.energy_share}

    @property
    def text(self) -> str:
        return (f"axis {self.axis}: the repeated trials differ systematically (Wald χ² = {self.wald:.3g} on "
                f"{self.dof} dof, p = {self.p_value:.2g}; {100 * self.energy_share:.0f} % of the repeat deviations, "
                f"a repeat deviates from its condition mean by up to {100 * abs(self.relative_change):.2g} % in the "
                "mass/damping/gain combination): the machine changed during the experiment (a drifting amplifier gain, "
                "temperature, a shifting load), which no static model describes")


def repeatability_test(data: TrialData, nominal, noise: Sequence[AxisNoise],
                       alpha: float = 1e-6, min_share: float = 0.05) -> list[RepeatabilityTest]:
    """Test the repeated trials of ``data`` for a systematic change between repeats (module docstring).

    Parameters
    ----------
    data : TrialData
        All trials (not condition means), with repeated conditions.
    nominal : MachineModel
        The nominal model (its linear loop gives the regressors).
    noise : sequence of AxisNoise
        The noise floor per axis (its whitening and autocovariance).
    alpha : float
        Significance level per axis.
    min_share : float
        Smallest share of the deviations' whitened energy in the systematic part that counts.

    Returns
    -------
    list of RepeatabilityTest
        One per axis; empty without repeated conditions.
    """
    from .effects import Recalibration
    from .selection import ModelState, _flat_columns, _lstsq, _whiten_flat, covariance

    reps = data.repeated_conditions
    if not reps:
        return []
    run = run_model(nominal, data)
    res = residuals(data, run)
    sigs = axis_signals(data, run)
    filt = ModelState(nominal).filters(noise)
    ft = data.flat_trial
    order = np.argsort(ft, kind="stable")
    bounds = np.searchsorted(ft[order], np.arange(data.n_trials + 1))
    out = []
    for nz in noise:
        i = nz.axis
        cand = Recalibration(i)
        X = _flat_columns(data, sigs, filt, i, lambda sb: cand.columns(sb, {}))
        eps = _whiten_flat(res, nz, i, data)
        rows = [order[bounds[t]:bounds[t + 1]] for t in range(data.n_trials)]
        wald, dof, e_dev, e_sys, change = 0.0, 0, 0.0, 0.0, 0.0
        m_nom = max(float(nominal.axes[i].mass), 1e-300)
        for idx in reps:
            lens = {rows[t].size for t in idx}
            if len(lens) != 1:
                continue
            E = np.stack([eps[rows[t]] for t in idx], axis=1)              # (N, k)
            Xc = np.mean([X[rows[t]] for t in idx], axis=0)                # (N, 2)
            k = idx.size
            scale = math.sqrt(k / (k - 1.0))
            D = (E - E.mean(axis=1, keepdims=True)) * scale
            C = covariance(Xc, np.zeros(Xc.shape[0], int), nz.acov)
            try:
                Ci = np.linalg.pinv(C)
            except np.linalg.LinAlgError:
                continue
            B, _ = _lstsq(Xc, D)                # (2, k): every repeat's deviation at once
            # the change: every repeat; the test: k − 1 independent deviations per condition
            change = max(change, float(np.max(np.abs(B[0]))) / scale / m_nom)
            Bt, Dt = B[:, :k - 1], D[:, :k - 1]
            wald += float(np.einsum("ij,ik,kj->", Bt, Ci, Bt))
            dof += Xc.shape[1] * (k - 1)
            fit = Xc @ Bt
            e_sys += float(np.sum(fit * fit))
            e_dev += float(np.sum(Dt * Dt))
        if dof == 0:
            continue
        p = float(stats.chi2.sf(wald, dof))
        share = float(e_sys / e_dev) if e_dev > 0 else 0.0
        out.append(RepeatabilityTest(i, wald, dof, p, bool(p < alpha and share >= min_share), change, share))
    return out
