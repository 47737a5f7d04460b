"""Fixed designs to compare against: a regular grid over a box, a random subset of candidates."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .._validation import check_int
from ..errors import InputError, ShapeError
from ..gp.kernels import as_positions

__all__ = ["regular_grid", "random_subset", "nearest_candidates"]


def regular_grid(lower: Sequence[float], upper: Sequence[float], shape: Sequence[int]) -> np.ndarray:
    """Positions of a regular grid over the box [lower, upper], ``shape[d]`` points along axis d.

    Returns
    -------
    ndarray, shape (prod(shape), n_pos)
        Axis 0 varies fastest.
    """
    lo, hi = np.asarray(lower, float).reshape(-1), np.asarray(upper, float).reshape(-1)
    sh = [check_int(n, "shape[i]", minimum=1) for n in np.asarray(shape).reshape(-1)]
    if not (lo.size == hi.size == len(sh)):
        raise ShapeError(f"lower, upper, shape: expected equal lengths, got {lo.size}, {hi.size}, {len(sh)}")
    if np.any(hi < lo):
        raise InputError("lower, upper: expected lower <= upper in every dimension")
    axes = [np.linspace(a, b, n) if n > 1 else np.array([0.5 * (a + b)]) for a, b, n in zip(lo, hi, sh)]
    grids = np.meshgrid(*axes[::-1], indexing="ij")  # last meshgrid axis (= axis 0) fastest
    return np.column_stack([g.reshape(-1) for g in grids[::-1]])


def random_subset(candidates: Any, n: int, seed: int | None = 0, start: Any = None) -> np.ndarray:
    """``n`` distinct candidates drawn uniformly (``start`` positions first, counted in ``n``).

    Returns
    -------
    ndarray, shape (n, n_pos)
    """
    C = as_positions(candidates, "candidates")
    n = check_int(n, "n", minimum=1)
    S = np.zeros((0, C.shape[1])) if start is None else as_positions(start, "start", n_pos=C.shape[1])
    if n < len(S):
        raise InputError(f"n: {n} positions is below the {len(S)} start positions")
    taken = np.zeros(len(C), dtype=bool)
    for s in S:
        taken |= np.all(np.isclose(C, s, rtol=0, atol=1e-12), axis=1)
    free = np.flatnonzero(~taken)
    if n - len(S) > free.size:
        raise InputError(f"n: {n} positions but only {free.size + len(S)} candidates")
    pick = np.random.default_rng(seed).choice(free, size=n - len(S), replace=False)
    return np.vstack([S, C[pick]])


def nearest_candidates(candidates: Any, positions: Any) -> np.ndarray:
    """Index of the candidate nearest each position (to put a grid on a candidate set)."""
    C = as_positions(candidates, "candidates")
    P = as_positions(positions, "positions", n_pos=C.shape[1])
    return np.argmin(((P[:, None, :] - C[None]) ** 2).sum(axis=2), axis=1)
