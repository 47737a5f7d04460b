"""Weights W_e, W_f, W_Δf of the ILCBF criterion (9).

Only diagonal weights are supported — a scalar, one value per axis, or one value per sample
and axis — so that every Gram matrix costs O(N·nθ²) once and every trial O(N·nθ); a full
N×N weighting matrix would be a lifted matrix, which this package never forms.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import as_float_array, check_finite
from ..errors import InputError, ShapeError

__all__ = ["ILCBFWeights"]


def _resolve(w: Any, name: str, N: int, n: int, strictly_positive: bool) -> np.ndarray:
    arr = as_float_array(w, name)
    check_finite(arr, name)
    if arr.ndim == 0:
        arr = np.full((1, n), float(arr))
    elif arr.ndim == 1:
        if arr.shape[0] != n:
            raise ShapeError(f"{name}: a 1-D weight must have one value per axis ({n}), got length {arr.shape[0]}")
        arr = arr[None, :]
    elif arr.ndim == 2:
        if arr.shape == (N, n):
            pass
        elif arr.shape == (N, N) and N > 1:
            raise ShapeError(
                f"{name}: full N×N weighting matrices are not supported (they would be lifted matrices); "
                f"pass the diagonal as an array of shape ({N}, {n})"
            )
        else:
            raise ShapeError(f"{name}: expected a scalar, shape ({n},) or ({N}, {n}), got {arr.shape}")
    else:
        raise ShapeError(f"{name}: expected a scalar, shape ({n},) or ({N}, {n}), got {arr.shape}")
    if strictly_positive and np.any(arr <= 0):
        raise InputError(f"{name}: must be positive definite (every diagonal entry > 0), min is {arr.min()}")
    if np.any(arr < 0):
        raise InputError(f"{name}: must be positive semi-definite (every diagonal entry >= 0), min is {arr.min()}")
    return arr


@dataclass(frozen=True)
class ILCBFWeights:
    """Diagonal weights of criterion (9): V = ‖e‖²_{W_e} + ‖f‖²_{W_f} + ‖f − f_j‖²_{W_Δf}.

    Parameters
    ----------
    We : float or array_like, shape (n_outputs,) or (N, n_outputs)
        Error weight (1/m²); must be ≻ 0.
    Wf : float or array_like, shape (n_inputs,) or (N, n_inputs)
        Feedforward-size weight (1/N²), ⪰ 0; increasing it adds robustness to model mismatch.
    Wdf : float or array_like, shape (n_inputs,) or (N, n_inputs)
        Trial-to-trial change weight (1/N²), ⪰ 0; slows learning and averages noise.
    """

    We: Any = 1.0
    Wf: Any = 0.0
    Wdf: Any = 0.0

    def resolve(self, N: int, n_outputs: int, n_inputs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the three weights as arrays of shape (1 or N, n_channels), validated.

        Parameters
        ----------
        N : int
            Number of samples of the trial.
        n_outputs : int
            Number of error channels (shape of ``We``).
        n_inputs : int
            Number of force inputs (shape of ``Wf`` and ``Wdf``).

        Returns
        -------
        We : ndarray, shape (1, n_outputs) or (N, n_outputs)
            Error weight (1/m²), every entry > 0.
        Wf : ndarray, shape (1, n_inputs) or (N, n_inputs)
            Feedforward-size weight (1/N²), every entry ≥ 0.
        Wdf : ndarray, shape (1, n_inputs) or (N, n_inputs)
            Trial-to-trial change weight (1/N²), every entry ≥ 0.

        Raises
        ------
        ShapeError
            If a weight has another shape (a full N×N matrix is refused).
        InputError
            If ``We`` has an entry ≤ 0 or ``Wf``/``Wdf`` one < 0.
        NonFiniteError
            If a weight holds NaN or inf.
        """
        return (
            _resolve(self.We, "We", N, n_outputs, strictly_positive=True),
            _resolve(self.Wf, "Wf", N, n_inputs, strictly_positive=False),
            _resolve(self.Wdf, "Wdf", N, n_inputs, strictly_positive=False),
        )

    def to_dict(self) -> dict:
        """A JSON-ready dictionary.

        Returns
        -------
        dict
            ``{"We": ..., "Wf": ..., "Wdf": ...}``, each a float (scalar weight) or a nested
            list (per axis or per sample and axis), as accepted by :class:`ILCBFWeights`.
        """
        def enc(w):
            a = np.asarray(w, dtype=float)
            return float(a) if a.ndim == 0 else a.tolist()

        return {"We": enc(self.We), "Wf": enc(self.Wf), "Wdf": enc(self.Wdf)}
