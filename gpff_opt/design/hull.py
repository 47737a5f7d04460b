"""Interpolation or extrapolation: is a position inside the convex hull of the training positions?

A GP interpolates inside the convex hull of its training positions and extrapolates outside it;
a bounding box overstates the inside (a test position 0.5 mm beyond the last training column is
outside, not "interpolation").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..gp.kernels import as_positions

__all__ = ["inside_hull"]


def inside_hull(training: Any, points: Any, tol: float = 1e-9) -> np.ndarray:
    """True where a point lies in the convex hull of the training positions.

    Parameters
    ----------
    training : array_like, shape (l,) or (l, n_pos)
        Training positions (m).
    points : array_like, shape (m,) or (m, n_pos)
        Positions to classify (m).
    tol : float
        Distance (m) by which a point may lie outside and still count as inside (round-off), in
        1-D and off a degenerate training set's span; in a full-dimensional hull the test is
        Delaunay's (barycentric tolerance 100·eps).

    Returns
    -------
    ndarray of bool, shape (m,)

    Notes
    -----
    1-D: ``min ≤ x ≤ max``. n-D: ``scipy.spatial.Delaunay(training).find_simplex(x) ≥ 0``; training
    positions on a lower-dimensional set (all on one line in 2-D) are handled in their own
    affine span (a point off that span is outside).
    """
    T = as_positions(training, "training")
    X = as_positions(points, "points", n_pos=T.shape[1])
    if T.shape[1] == 1:
        return (X[:, 0] >= T[:, 0].min() - tol) & (X[:, 0] <= T[:, 0].max() + tol)
    c = T.mean(axis=0)
    # affine span of the training positions
    U, s, Vt = np.linalg.svd(T - c, full_matrices=False)
    scale = max(float(s[0]) if s.size else 0.0, 1e-300)
    rank = int(np.sum(s > 1e-10 * scale))
    if rank == 0:
        return np.linalg.norm(X - c, axis=1) <= tol
    B = Vt[:rank]
    Xr, Tr = (X - c) @ B.T, (T - c) @ B.T
    off = np.linalg.norm((X - c) - Xr @ B, axis=1) > tol
    if rank == 1:
        inside = (Xr[:, 0] >= Tr[:, 0].min() - tol) & (Xr[:, 0] <= Tr[:, 0].max() + tol)
    else:
        from scipy.spatial import Delaunay

        tri = Delaunay(Tr)
        inside = tri.find_simplex(Xr) >= 0  # barycentric tolerance 100·eps (scipy's default)
    return inside & ~off
