"""Greedy selection criteria over a finite pool of positions, from GP covariance matrices.

Every criterion works on the *observation* covariance of each GP over the pool V of positions
(candidates and positions already measured),

    Σ = K(V, V) + σ_n² · diag(1 / n_rep),

the covariance of the mean of ``n_rep`` trials' θ at each position (the GP's noise model,
eq. (5)–(6) with repeated observations). With one GP per feedforward parameter the GPs are
independent, so their entropies and variances add.

Criteria (A = positions selected so far, y a remaining candidate, Ā = V \\ (A ∪ {y}))

``"variance"``
    Σ_j σ²_j(y | A): latent posterior variance of every parameter's GP, in each GP's
    normalised units (so parameters of different magnitudes count alike).
``"feedforward"``
    Σ_j ‖Ψ_j‖² · s_j² σ²_j(y | A): the predicted variance of the feedforward 2-norm
    ‖Ψ(r)(θ(y) − θ̄(y))‖₂² for the user's reference (Ψ_j the j-th basis column over the
    reference, s_j the GP's data scale). For independent GPs this *is* the full variance
    E‖Ψ(θ − θ̄)‖² = tr(ΨᵀΨ Cov θ): the cross terms vanish. Units N².
``"mi"``
    Σ_j ½ log δ_{y,j} with Krause, Singh & Guestrin (JMLR 2008, Algorithm 1, line 4)

        δ_y = (σ²_y − Σ_yA Σ_AA⁻¹ Σ_Ay) / (σ²_y − Σ_yĀ Σ_ĀĀ⁻¹ Σ_Āy),

    the gain MI(A ∪ {y}) − MI(A) of the mutual information MI(A) = H(V \\ A) − H(V \\ A | A)
    between the selected and the unselected positions (Krause et al., eq. (5)). Independent
    GPs: the MI of the joint process is the sum over parameters. Units nat.

Cost (n = pool size, a = |A|): the numerators are kept as an incremental Cholesky factor
(``W = L⁻¹ Σ_AV``, one row appended per selection, O(a·n)); the denominators
1/[(Σ_UU)⁻¹]_yy (U = unselected, σ²_{y|U\\y} = 1/[(Σ_UU)⁻¹]_yy) come from the precision of Σ_UU,
downdated by one rank-one step per selection (O(n²)) instead of refactorised (O(n³)).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg as sla

from ..errors import InputError, SolverError

__all__ = ["CRITERIA", "GreedyState", "observation_covariance"]

CRITERIA = ("mi", "variance", "feedforward")


def observation_covariance(kernel, pool: np.ndarray, noise_variance: float, n_rep: int = 1) -> np.ndarray:
    """Σ = K(V, V) + σ_n²/n_rep · I over the pool (normalised units of the GP).

    Parameters
    ----------
    kernel : gpff_opt.gp.Kernel
        With the (fitted) hyperparameters.
    pool : ndarray, shape (n, n_pos)
    noise_variance : float
        σ_n² of one trial's θ.
    n_rep : int
        Trials averaged per position.

    Returns
    -------
    ndarray, shape (n, n)
    """
    K = np.asarray(kernel(pool), dtype=float)
    return K + (float(noise_variance) / n_rep) * np.eye(pool.shape[0])


class _OneGP:
    """Incremental conditional variances of one GP over the pool."""

    def __init__(self, Sigma: np.ndarray, noise: float, selected: Sequence[int], need_precision: bool):
        self.S = Sigma
        self.noise = float(noise)
        n = Sigma.shape[0]
        self.d = np.diag(Sigma).copy()
        self.W = np.zeros((0, n))  # rows: L⁻¹ Σ_AV, so Σ_VA Σ_AA⁻¹ Σ_AV = WᵀW
        self.var_A = self.d.copy()  # σ²_{y|A} (observation variance) for every y
        self.unselected = np.ones(n, dtype=bool)
        self.need_precision = need_precision
        self.P = None
        for i in selected:
            self._append(int(i))
            self.unselected[int(i)] = False
        if need_precision:
            U = np.flatnonzero(self.unselected)
            self.U = U
            if U.size:
                try:
                    c = sla.cho_factor(Sigma[np.ix_(U, U)], lower=True, check_finite=False)
                except np.linalg.LinAlgError as exc:
                    raise SolverError("design: the candidates' covariance is not positive definite; raise the "
                                      "GP's noise variance bound or remove near-duplicate candidates") from exc
                self.P = sla.cho_solve(c, np.eye(U.size), check_finite=False)
            else:
                self.P = np.zeros((0, 0))

    def _append(self, i: int) -> None:
        # incremental Cholesky (pivoted-Cholesky row): w = (Σ_iV − W_iᵀ W) / sqrt(σ²_{i|A})
        v = self.var_A[i]
        if not v > 0:
            raise SolverError(f"design: conditional variance {v:.3g} ≤ 0 at pool index {i} (covariance not "
                              "positive definite)")
        w = (self.S[i] - self.W[:, i] @ self.W) / np.sqrt(v)
        self.W = np.vstack([self.W, w])
        self.var_A = self.var_A - w**2

    def add(self, i: int) -> None:
        self._append(i)
        self.unselected[i] = False
        if self.need_precision and self.P is not None:
            k = int(np.flatnonzero(self.U == i)[0])
            p = self.P[:, k]
            # inverse of Σ_UU with row/column k removed: P' = P_{-k,-k} − p_{-k} p_{-k}ᵀ / P_kk
            keep = np.arange(self.U.size) != k
            self.P = self.P[np.ix_(keep, keep)] - np.outer(p[keep], p[keep]) / p[k]
            self.U = self.U[keep]

    def latent_variance(self) -> np.ndarray:
        """σ²_j(y | A) of the latent θ_j (noise removed) for every pool index."""
        # unselected y: Σ_yA = K_yA (no noise off the diagonal), so σ²_{y|A} − σ_n²/n_rep is the
        # GP's latent posterior variance K_yy − K_yA Σ_AA⁻¹ K_Ay (eq. (8)); selected y: 0
        lat = np.where(self.unselected, self.var_A - self.noise, 0.0)
        return np.maximum(lat, 0.0)  # round-off only

    def log_delta(self) -> np.ndarray:
        """log δ_y (Krause et al. Alg. 1) for the unselected pool indices, in the order of ``self.U``."""
        if self.U.size == 0:
            return np.zeros(0)
        var_rest = 1.0 / np.diag(self.P)  # type: ignore[arg-type]  # σ²_{y | U \ y}; P is built when need_precision
        if self.U.size == 1:
            var_rest = self.d[self.U]  # nothing else unselected: σ²_{y|∅}
        return np.log(self.var_A[self.U]) - np.log(var_rest)


class GreedyState:
    """Scores of every remaining pool position under one criterion, updated as positions are added.

    Parameters
    ----------
    Sigmas : sequence of ndarray, each shape (n, n)
        Observation covariance of each GP over the pool (:func:`observation_covariance`).
    noises : sequence of float
        σ_n²/n_rep of each GP (the diagonal noise in ``Sigmas``).
    selected : sequence of int
        Pool indices already measured (A).
    criterion : {"mi", "variance", "feedforward"}
    weights : ndarray, shape (n_gp,), optional
        Per-GP weights of the variance criteria: for ``"feedforward"`` ‖Ψ_j‖²·s_j²; default 1.
    """

    def __init__(self, Sigmas: Sequence[np.ndarray], noises: Sequence[float], selected: Sequence[int],
                 criterion: str, weights: np.ndarray | None = None):
        if criterion not in CRITERIA:
            raise InputError(f"criterion: expected one of {CRITERIA}, got {criterion!r}")
        self.criterion = criterion
        n = Sigmas[0].shape[0]
        self.n = n
        self.weights = np.ones(len(Sigmas)) if weights is None else np.asarray(weights, float)
        self.gps = [_OneGP(S, nz, selected, need_precision=(criterion == "mi")) for S, nz in zip(Sigmas, noises)]
        self.selected = [int(i) for i in selected]

    @property
    def remaining(self) -> np.ndarray:
        """Unselected pool indices (increasing)."""
        return np.flatnonzero(self.gps[0].unselected)

    def scores(self) -> tuple[np.ndarray, np.ndarray]:
        """(remaining pool indices, criterion value of each); larger is better."""
        rem = self.remaining
        if self.criterion == "mi":
            # ½ log δ_y summed over independent GPs: MI(A ∪ {y}) − MI(A) in nat
            val = sum(0.5 * g.log_delta() for g in self.gps)
            return rem, np.asarray(val, float).reshape(-1) if rem.size else np.zeros(0)
        val = sum(w * g.latent_variance()[rem] for w, g in zip(self.weights, self.gps))
        return rem, np.asarray(val, float).reshape(-1) if rem.size else np.zeros(0)

    def latent_variances(self) -> np.ndarray:
        """σ²_j(y | A) of every GP at every pool index, shape (n_gp, n) (normalised units)."""
        return np.vstack([g.latent_variance() for g in self.gps])

    def add(self, i: int) -> None:
        i = int(i)
        if not self.gps[0].unselected[i]:
            raise InputError(f"design: pool index {i} is already selected")
        for g in self.gps:
            g.add(i)
        self.selected.append(i)
