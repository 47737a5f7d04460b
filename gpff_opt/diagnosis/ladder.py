"""How far the gap shrinks: the ladder nominal → recalibrated → + each accepted effect, on withheld data.

Every rung is a model: the nominal model, then the recalibrated one, then one more accepted
effect per rung (in the order the selection accepted them).  For every fold of withheld
positions the rung's parameters are fitted (nonlinear, :func:`~gpff_opt.diagnosis.selection.gauss_newton`)
on the other folds only and the model is simulated on the withheld trials; so every trial's
residual on a rung comes from a model that never saw it.  The gap of a rung is the withheld
residual energy above the repeat-noise floor,

    G = Σ ε² − n·σ²   (m², summed over the withheld samples; per axis and in total),

its RMS √(G/n), and the shrink of a rung 1 − √(G_rung/G_nominal).  The share of the gap an
effect explains is the drop of G at its rung over G_nominal; what is left at the top is the
unexplained share.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .data import TrialData
from .residual import AxisNoise, gap_energy, gap_test, residuals
from .selection import Component, ModelState, gauss_newton

__all__ = ["Rung", "Ladder", "withheld_ladder", "withheld_residuals"]


@dataclass
class Rung:
    """One rung: its name, the components it adds, its withheld gap per axis."""

    name: str
    label: str
    axis: int | None
    gap_energy: list          # per axis (m²)
    gap_rms: list             # per axis (m)
    rms: list                 # per axis (m), total withheld residual RMS
    significant: list         # per axis: withheld residual above the noise floor (or None)
    p_value: list
    shrink: float | None = None
    shrink_per_axis: list = field(default_factory=list)
    explained_fraction: float | None = None
    explained_fraction_axis: float | None = None

    def to_dict(self) -> dict:
        return {"name": self.name, "label": self.label, "axis": self.axis, "gap_energy": self.gap_energy,
                "gap_rms": self.gap_rms, "rms": self.rms, "significant": self.significant, "p_value": self.p_value,
                "shrink": self.shrink, "shrink_per_axis": self.shrink_per_axis,
                "gap_energy_unit": "m²", "gap_rms_unit": "m",
                "drop_fraction": self.explained_fraction,
                "drop_fraction_of_axis": self.explained_fraction_axis}


@dataclass
class Ladder:
    rungs: list
    n_folds: int
    residuals: list = field(repr=False, default_factory=list)   # withheld residual blocks per rung
    notes: list = field(default_factory=list)                    # sentences for the reader (e.g. a rung got worse)

    @property
    def shrink(self) -> float | None:
        """1 − √(G_top/G_nominal): how far the withheld gap shrinks from the nominal model to the top rung."""
        return self.rungs[-1].shrink if self.rungs else None

    @property
    def shrink_after_recalibration(self) -> float | None:
        """1 − √(G_top/G_recalibrated): the shrink due to the effects alone."""
        if len(self.rungs) < 2:
            return None
        g1 = sum(self.rungs[1].gap_energy)
        g2 = sum(self.rungs[-1].gap_energy)
        return None if g1 <= 0 else float(1.0 - np.sqrt(max(g2, 0.0) / g1))

    def to_dict(self) -> dict:
        return {"rungs": [r.to_dict() for r in self.rungs], "n_folds": self.n_folds, "shrink": self.shrink,
                "shrink_after_recalibration": self.shrink_after_recalibration, "notes": list(self.notes),
                "definition": "withheld gap G = Σε² − nσ² over trials whose positions were left out of the fit; "
                              "shrink = 1 − √(G_rung/G_nominal)"}


def withheld_residuals(base: ModelState, comps: Sequence[Component], data: TrialData, noise: Sequence[AxisNoise],
                       max_iter: int = 3) -> list[np.ndarray]:
    """Residual blocks where every trial comes from the model ``comps`` fitted without its fold."""
    blocks = [np.zeros_like(b.e) for b in data.batches]
    if not comps:       # nothing is fitted: the nominal model is the same for every fold
        return [r.copy() for r in residuals(data, ModelState(base.base).simulate(data))]
    for k in range(data.n_folds):
        test = data.fold == k
        train = ~test
        if not np.any(test) or not np.any(train):
            continue
        st = ModelState(base.base, comps)
        # from the full-data estimates; a refit to ~1e-6 of the SSE is plenty for a gap energy
        st, _, _ = gauss_newton(st, data, noise, trial_mask=train, max_iter=max_iter, tol=1e-6)
        res = residuals(data, st.simulate(data, test))         # only the withheld trials are needed
        for bi, b in enumerate(data.batches):
            sel = test[b.idx]
            blocks[bi][:, sel, :] = res[bi][:, sel, :]
    return blocks


def withheld_ladder(base: ModelState, rung_components: Sequence[Sequence[Component]], names: Sequence[tuple],
                    data: TrialData, noise: Sequence[AxisNoise], alpha: float = 0.01,
                    max_iter: int = 3, cache: dict | None = None) -> Ladder:
    """Evaluate the rungs on withheld folds (module docstring).

    Parameters
    ----------
    base : ModelState
        The nominal model (no components).
    rung_components : list of list of Component
        The components of every rung (cumulative), with the full-data estimates as start values.
    names : list of (name, label, axis)
    cache : dict, optional
        Withheld residuals by component set (``tuple(sorted(keys))``), shared with other calls.
    """
    n = data.n_axes
    rungs = []
    all_res = []
    cache = {} if cache is None else cache
    for comps, (name, label, axis) in zip(rung_components, names):
        key = tuple(sorted(c.cand.key for c in comps))
        if key not in cache:
            cache[key] = withheld_residuals(base, comps, data, noise, max_iter)
        blocks = cache[key]
        all_res.append(blocks)
        ge, gr, rm, sig, pv = [], [], [], [], []
        for i in range(n):
            g = gap_energy(data, blocks, noise[i])
            t = gap_test(data, blocks, noise[i])
            ge.append(g["excess"])
            gr.append(g["gap_rms"])
            rm.append(g["rms"])
            sig.append(t.significant(alpha))
            pv.append(t.p_value)
        rungs.append(Rung(name, label, axis, ge, gr, rm, sig, pv))
    if rungs:
        g0 = sum(rungs[0].gap_energy)
        g0a = rungs[0].gap_energy
        prev = None
        for r in rungs:
            gt = sum(r.gap_energy)
            r.shrink = None if g0 <= 0 else float(1.0 - np.sqrt(max(gt, 0.0) / g0))
            r.shrink_per_axis = [None if g0a[i] <= 0 else float(1.0 - np.sqrt(max(r.gap_energy[i], 0.0) / g0a[i]))
                                 for i in range(n)]
            if prev is not None and g0 > 0:
                r.explained_fraction = float((sum(prev.gap_energy) - gt) / g0)
                if r.axis is not None and g0a[r.axis] > 0:
                    r.explained_fraction_axis = float((prev.gap_energy[r.axis] - r.gap_energy[r.axis]) / g0a[r.axis])
            prev = r
    return Ladder(rungs, data.n_folds, all_res)
