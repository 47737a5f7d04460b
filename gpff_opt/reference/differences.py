"""The paper's finite-difference convention δ = (1 − q⁻¹)/Ts (Section II-A).

The discrete models of :mod:`gpff_opt.plant` are built from the same operator, e.g. the
mass–damper G = 1/(m·δ² + d·δ); so the default basis functions of
:mod:`gpff_opt.reference.basis` (δ r, δ² r, …) put the nominal model's exact inverse
F = m·δ² + d·δ inside the span of the basis.
"""

from __future__ import annotations

import numpy as np
from scipy.special import comb

__all__ = ["finite_difference", "difference_polynomial"]


def difference_polynomial(order: int, Ts: float) -> np.ndarray:
    """Coefficients of δ^order = ((1 − q⁻¹)/Ts)^order in ascending powers of q⁻¹.

    Parameters
    ----------
    order : int
        ≥ 0.
    Ts : float
        Sampling time (s).

    Returns
    -------
    ndarray, shape (order + 1,)
        ``c`` such that δ^order x(k) = Σ_i c[i] x(k − i), units 1/s^order.
    """
    if order < 0:
        raise ValueError(f"order: expected an integer >= 0, got {order}")
    i = np.arange(order + 1)
    return ((-1.0) ** i) * comb(order, i) / Ts**order


def finite_difference(x: np.ndarray, order: int, Ts: float) -> np.ndarray:
    """Apply δ^order along axis 0, taking the signal at rest before k = 0.

    ``x(k)`` for ``k < 0`` is taken equal to ``x(0)`` (the machine stands still at its start
    position before the trial), so a signal that starts at rest has zero differences there.
    Cost O(N·order) per column.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, n)
    order : int
        0 returns a copy; 1 is a velocity, 2 an acceleration, 3 a jerk, 4 a snap.
    Ts : float
        Sampling time (s).

    Returns
    -------
    ndarray, same shape as ``x``
        δ^order x, in units of ``x`` per s^order.
    """
    x = np.asarray(x, dtype=float)
    out = x.copy()
    for _ in range(order):
        prev = np.concatenate([out[:1], out[:-1]], axis=0)
        if _ > 0:
            # after the first difference the "at rest" history is zero, not x(0)
            prev[0] = 0.0
        out = (out - prev) / Ts
    return out
