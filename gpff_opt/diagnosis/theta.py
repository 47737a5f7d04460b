"""The learned θ(ρ) against the model's θ, with GP bands (which parameter departs, and where).

When the trials carry the feedforward parameters they were run with (``TrialRecord.theta``,
e.g. the θ that ILCBF learned at each training position), each parameter is modelled over the
start position by a GP (:class:`gpff_opt.gp.GaussianProcess`, squared exponential kernel,
prior mean = the model's θ, so that any departure from the model is carried by the kernel
with a band) and compared with the nominal model's value (``velocity[i]`` → d/k, ``acceleration[i]``
→ m/k) and with the value of the model the diagnosis found.  A parameter *departs* where the
model value lies outside the ±2σ band of the GP; its spatial period (Lomb–Scargle of the GP
mean) is reported, which is how Section IV-C of the paper recognised the magnet pitch.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy import signal

from ..errors import InputError
from .data import TrialData
from .model import MachineModel
from .residual import true_runs

__all__ = ["theta_analysis"]


def _default_names(n_theta: int, n_axes: int) -> list[str]:
    if n_theta == 2 * n_axes:
        out = []
        for i in range(n_axes):
            out += [f"velocity[{i}]", f"acceleration[{i}]"]
        return out
    return [f"theta{j}" for j in range(n_theta)]


def theta_analysis(data: TrialData, nominal: MachineModel, fitted: MachineModel,
                   names: Sequence[str] | None = None, n_grid: int = 101) -> dict:
    """GP of every θ component over position vs the model's θ (module docstring)."""
    from ..gp import ConstantKernel, FixedMean, GaussianProcess, SquaredExponential

    thetas = [r.theta for r in data.records]
    missing = [t for t, th in enumerate(thetas) if th is None]
    if missing:
        raise InputError(f"data: expected every trial to carry the θ it was run with (TrialRecord.theta), "
                         f"trial(s) {missing} have none")
    TH = np.vstack([th for th in thetas if th is not None])
    P = data.positions
    n_theta = TH.shape[1]
    names = list(names) if names is not None else list(data.metadata.get("theta_names", [])) or \
        _default_names(n_theta, data.n_axes)
    if len(names) != n_theta:
        names = _default_names(n_theta, data.n_axes)
    th_nom = nominal.nominal_theta(names)
    th_fit = fitted.nominal_theta(names)
    out = []
    for j, nm in enumerate(names):
        axis = 0
        if "[" in nm and nm.endswith("]"):
            try:
                axis = int(nm[nm.index("[") + 1:-1])
            except ValueError:
                axis = 0
        axis = min(axis, data.n_axes - 1)
        x = P[:, axis]
        y = TH[:, j]
        entry: dict[str, Any] = {"name": nm, "axis": axis, "model": th_nom[j], "found_model": th_fit[j],
                                 "positions": x.tolist(), "values": y.tolist()}
        if np.unique(np.round(x, 9)).size < 3 or not np.all(np.isfinite(y)):
            entry["status"] = "too few positions for a GP"
            out.append(entry)
            continue
        span = float(np.ptp(x))
        # prior mean = the model's θ: where the data agree with the model the posterior returns
        # to it, and a departure (offset or variation) must be carried by the kernel, with a band
        ref = float(th_nom[j]) if np.isfinite(th_nom[j]) else float(np.mean(y))
        try:
            kern = ConstantKernel(1.0) * SquaredExponential(0.1 * span, (0.01 * span, 4.0 * span))
            gp = GaussianProcess(kern, mean=FixedMean(ref), fitter="scipy-lbfgsb", n_restarts=10, seed=0)
            gp.fit(x[:, None], y)
        except Exception as exc:  # the GP is descriptive; report its failure, never zeros
            entry["status"] = f"GP fit failed: {exc}"
            out.append(entry)
            continue
        grid = np.linspace(x.min(), x.max(), n_grid)
        mean, std = gp.predict(grid[:, None], return_std=True)
        entry.update({"grid": grid.tolist(), "gp_mean": mean.tolist(), "gp_std": std.tolist(), "status": "ok"})
        if np.isfinite(th_nom[j]):
            dep = np.abs(mean - th_nom[j]) > 2.0 * np.maximum(std, 1e-300)
            entry["departs"] = bool(np.any(dep))
            entry["max_relative_departure"] = float(np.max(np.abs(mean - th_nom[j])) / max(abs(th_nom[j]), 1e-300))
            ranges = [[float(grid[k]), float(grid[m])] for k, m in true_runs(dep)]
            entry["departure_ranges"] = ranges
        # spatial period of the variation (the paper's magnet-pitch reading of Fig. 7)
        yy = mean - np.mean(mean)
        if np.std(yy) > 0:
            periods = np.geomspace(2.0 * (grid[1] - grid[0]) * 2, span, 200)
            pg = signal.lombscargle(grid, yy, 2.0 * np.pi / periods)
            entry["dominant_period"] = float(periods[int(np.argmax(pg))])
        out.append(entry)
    return {"parameters": out, "names": names}
