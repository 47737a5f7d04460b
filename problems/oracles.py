"""Exact references the checkers, the benchmarks and the tests share (independent of the solvers).

:func:`qp2d_over_polygon` is the exact minimiser of a two-parameter QP over its feasible polygon —
the oracle of a force-limited ILCBF update with nθ = 2 (exercise 3's checker,
``benchmarks/ilcbf_solvers.py``, ``tests/test_tuning.py``): the polygon's vertices come from
scipy's half-space intersection (qhull), not from any QP solver.
"""

from __future__ import annotations

import numpy as np

__all__ = ["qp2d_over_polygon"]


def qp2d_over_polygon(P: np.ndarray, q: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Exact minimiser of ½xᵀPx + qᵀx over the 2-D polygon {x : G x ≤ h} with 0 strictly inside.

    The unconstrained minimiser if it is feasible, else the best point on an edge of the polygon
    (a clipped 1-D quadratic per edge).  Only the rows on the convex hull of the scaled rows
    G/h bound the polygon (G x ≤ h ⇔ (G/h) x ≤ 1), so the others are dropped before qhull's
    half-space intersection (all rows are kept when they do not span the plane).

    Parameters
    ----------
    P : ndarray, shape (2, 2)
        Positive definite.
    q : ndarray, shape (2,)
    G : ndarray, shape (m, 2)
    h : ndarray, shape (m,)
        Positive.

    Returns
    -------
    ndarray, shape (2,)
    """
    from scipy.spatial import ConvexHull, HalfspaceIntersection
    from scipy.spatial import QhullError

    P, q = np.asarray(P, float), np.asarray(q, float)
    G, h = np.asarray(G, float), np.asarray(h, float)
    x_unc = np.linalg.solve(P, -q)
    if np.all(G @ x_unc <= h):
        return x_unc
    rows = G / h[:, None]
    try:
        rows = rows[ConvexHull(rows).vertices]
    except QhullError:
        pass
    V = HalfspaceIntersection(np.column_stack([rows, -np.ones(rows.shape[0])]), np.zeros(2)).intersections
    best, best_val = None, np.inf
    for i, j in ConvexHull(V).simplices:
        a, b = V[i], V[j]
        d = b - a
        den = d @ P @ d
        t = 0.0 if den <= 0 else float(np.clip(-(d @ (P @ a + q)) / den, 0.0, 1.0))
        x = a + t * d
        val = 0.5 * x @ P @ x + q @ x
        if val < best_val:
            best, best_val = x, val
    return best
