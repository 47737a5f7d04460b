"""Φ = S G0 Ψ, the filtered basis of the error model (10), stored by output block.

With decoupled axes input i acts on output i only, so Φ has the block structure of the basis
matrix Ψ of eq. (13): output o depends only on the parameters of its own input. Stored dense as
(N, n_outputs, nθ) it would be mostly zeros (4 axes × 4 terms: 75 % zeros, 512 MB at N = 10⁶).
:class:`FilteredBasis` keeps, per output, only the columns that act on it, as one C-contiguous
(n_cols, N) array — memory N·Σ_o n_cols(o), i.e. ∝ Σ per-axis terms — and is what
:class:`~gpff_opt.tuning.ilcbf.ILCBFProblem` works with (Gram matrices and the per-trial Φᵀ W_e e
pass by block). A coupled model (a callable ``sg0(x, input)``) gives full blocks where it couples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import as_signal
from ..errors import InputError, InputTypeError, ShapeError
from ..reference.basis import BasisMatrix

__all__ = ["FilteredBasis", "filter_basis", "filter_basis_blocks"]


@dataclass(frozen=True)
class FilteredBasis:
    """Φ = S G0 Ψ by output block.

    Attributes
    ----------
    n_samples : int
        N.
    n_theta : int
    columns : tuple of ndarray of int, length n_outputs
        ``columns[o]``: the parameters with an effect on output o.
    values_t : tuple of ndarray, length n_outputs
        ``values_t[o]``: shape (len(columns[o]), N), C-contiguous; row r is the effect on output o
        of a unit change of parameter ``columns[o][r]`` (m per unit θ).
    """

    n_samples: int
    n_theta: int
    columns: tuple
    values_t: tuple

    def __post_init__(self) -> None:
        if len(self.columns) != len(self.values_t):
            raise ShapeError("filtered_basis: one column list per output block expected")
        for o, (c, v) in enumerate(zip(self.columns, self.values_t)):
            if v.shape != (len(c), self.n_samples):
                raise ShapeError(f"filtered_basis: block {o} has shape {v.shape}, expected ({len(c)}, {self.n_samples})")
            if len(c) and (np.min(c) < 0 or np.max(c) >= self.n_theta):
                raise ShapeError(f"filtered_basis: block {o} names parameters outside 0..{self.n_theta - 1}")
            if not np.all(np.isfinite(v)):
                raise InputError("filtered_basis: contains NaN/inf (is the closed-loop model stable?)")

    @property
    def n_outputs(self) -> int:
        return len(self.columns)

    @property
    def nbytes(self) -> int:
        """Bytes held by the blocks."""
        return int(sum(v.nbytes for v in self.values_t))

    def dense(self) -> np.ndarray:
        """The full array, shape (N, n_outputs, n_theta) (zeros included)."""
        out = np.zeros((self.n_samples, self.n_outputs, self.n_theta))
        for o, (c, v) in enumerate(zip(self.columns, self.values_t)):
            out[:, o, c] = v.T
        return out

    @classmethod
    def from_dense(cls, phi: Any) -> "FilteredBasis":
        """Blocks of a dense Φ of shape (N, n_outputs, n_theta) (or (N, n_theta) for one output):
        per output, the columns that are not identically zero."""
        phi = np.asarray(phi, dtype=float)
        if phi.ndim == 2:
            phi = phi[:, None, :]
        if phi.ndim != 3:
            raise ShapeError(f"filtered_basis: expected shape (N, n_outputs, n_theta), got {phi.shape}")
        cols, vals = [], []
        for o in range(phi.shape[1]):
            c = np.flatnonzero(np.any(phi[:, o, :] != 0, axis=0))
            cols.append(c)
            vals.append(np.ascontiguousarray(phi[:, o, c].T))
        return cls(phi.shape[0], phi.shape[2], tuple(cols), tuple(vals))


def filter_basis_blocks(closed_loop: Any, psi: BasisMatrix) -> FilteredBasis:
    """Φ = S G0 Ψ by output block: each basis column filtered through the process sensitivity of the
    axis it drives, O(N) per column; memory N·nθ for decoupled axes (no zero blocks).

    Parameters
    ----------
    closed_loop : ClosedLoop or callable
        An object with ``filter_process_sensitivity(x, axis)`` (decoupled axes: input i acts on
        output i), or a callable ``sg0(x, input) -> (N, n_outputs)`` for a coupled model.
    psi : BasisMatrix
    """
    N, nth = psi.n_samples, psi.n_theta
    if hasattr(closed_loop, "filter_process_sensitivity"):
        n_out = int(getattr(closed_loop, "n_axes", psi.n_inputs))
        if n_out < psi.n_inputs:
            raise ShapeError(f"closed_loop: has {n_out} axes but the basis drives {psi.n_inputs} inputs")
        cols, vals = [], []
        for o in range(n_out):
            c = psi.columns_of_input(o) if o < psi.n_inputs else np.zeros(0, dtype=int)
            if c.size:
                out = np.asarray(closed_loop.filter_process_sensitivity(psi.values[:, c], axis=o), float)
                vals.append(np.ascontiguousarray(out.reshape(N, c.size).T))
            else:
                vals.append(np.zeros((0, N)))
            cols.append(c)
        return FilteredBasis(N, nth, tuple(cols), tuple(vals))
    if callable(closed_loop):
        per_col = []
        for c in range(nth):  # type: ignore[assignment]  # c: a column index here, an index array above
            out = as_signal(closed_loop(psi.values[:, c], int(psi.column_input[c])), "sg0(x, input)", n_samples=N)
            per_col.append(out)
        n_out = per_col[0].shape[1] if per_col else 0
        if any(p.shape[1] != n_out for p in per_col):
            raise ShapeError("sg0(x, input): every column must give the same number of outputs")
        cols, vals = [], []
        for o in range(n_out):
            c = np.array([k for k in range(nth) if np.any(per_col[k][:, o] != 0)], dtype=int)
            cols.append(c)
            vals.append(np.ascontiguousarray(np.stack([per_col[k][:, o] for k in c])) if c.size else np.zeros((0, N)))
        return FilteredBasis(N, nth, tuple(cols), tuple(vals))
    raise InputTypeError(
        "closed_loop: expected a ClosedLoop (with filter_process_sensitivity) or a callable sg0(x, input)"
    )


def filter_basis(closed_loop: Any, psi: BasisMatrix) -> np.ndarray:
    """Φ = S G0 Ψ as one dense array, shape (N, n_outputs, n_theta) (zeros included).

    The dense form, for inspection and for independent checks; :class:`ILCBFProblem` accepts it
    (and keeps only its non-zero blocks) but :meth:`ILCBFProblem.from_closed_loop` builds the
    blocks directly (:func:`filter_basis_blocks`) without this array.
    """
    return filter_basis_blocks(closed_loop, psi).dense()
