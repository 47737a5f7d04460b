"""Log marginal likelihood of the GP over positions, with repeated observations per position.

Model (paper eq. (5)–(6)): ``θ_pi = f(ρ_p) + ε_pi``, ``ε_pi ~ N(0, σ_n²)`` i.i.d., for
``i = 1..n_p`` repeated observations at each of ``l`` distinct positions ``ρ_p`` (the paper uses
trials 13–20, i.e. ``n_p = 8``), ``f ~ GP(m, k)``.

Repeated observations without an (l·n_rep)² kernel matrix
---------------------------------------------------------
For each position, with ``ȳ_p`` the mean and ``S_p = Σ_i (y_pi − ȳ_p)²`` the scatter,

    Π_i N(y_pi; f_p, σ²) = N(ȳ_p; f_p, σ²/n_p) · (2πσ²)^{−(n_p−1)/2} · n_p^{−1/2} · exp(−S_p / 2σ²),

so the exact log marginal likelihood of all ``N = Σ n_p`` observations is

    log p(y) = log N(ȳ; m, K + σ² diag(1/n_p))                                    (likelihood of means)
               − (N − l)/2 · log(2πσ²) − S/(2σ²) − ½ Σ_p log n_p,                   (scatter bookkeeping)

with ``S = Σ_p S_p``, and the posterior given all observations equals the posterior given the
means with noise variances ``σ²/n_p`` (eq. (8) with ``K_y = K + σ² diag(1/n_p)``).

The first term is evaluated through a Cholesky factorisation ``K_y = L Lᵀ`` (Rasmussen &
Williams, Alg. 2.1): ``α = Lᵀ \\ (L \\ r)``, ``log|K_y| = 2 Σ log L_ii``, ``r = ȳ − m``.

Optimisation vector ``x`` = [kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean
parameters β (natural units)]. Gradient and Hessian are analytic (from ``∂K/∂θ`` and
``∂²K/∂θ∂θ`` of the kernels); the CasADi version is the same formula in SX.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..errors import InputError, ShapeError
from .._validation import as_float_array, check_finite
from .kernels import Kernel, as_positions, as_targets, check_value_range

__all__ = ["ReducedData", "LMLProblem", "reduce_observations"]

_LOG_2PI = float(np.log(2.0 * np.pi))
_potrf, _potrs, _potri = sla.lapack.dpotrf, sla.lapack.dpotrs, sla.lapack.dpotri


@dataclass(frozen=True)
class ReducedData:
    """Observations reduced to per-position statistics.

    Attributes
    ----------
    X : ndarray, shape (l, n_pos)
        Distinct positions (lexicographically sorted).
    y_mean : ndarray, shape (l,)
        Mean observation ȳ_p at each position.
    counts : ndarray of int, shape (l,)
        Number of observations n_p at each position.
    scatter : float
        Within-position scatter S = Σ_p Σ_i (y_pi − ȳ_p)².
    n_obs : int
        Total number of observations N = Σ_p n_p.
    """

    X: np.ndarray
    y_mean: np.ndarray
    counts: np.ndarray
    scatter: float
    n_obs: int

    @property
    def n_positions(self) -> int:
        return int(self.X.shape[0])

    def scaled(self, s: float) -> "ReducedData":
        """The data divided by ``s`` (normalisation without a shift).

        Parameters
        ----------
        s : float
            Scale, > 0.

        Returns
        -------
        ReducedData
            Means divided by s, scatter by s².
        """
        return ReducedData(self.X, self.y_mean / s, self.counts, self.scatter / s**2, self.n_obs)


def reduce_observations(X: Any, y: Any) -> ReducedData:
    """Group repeated observations (identical rows of ``X``) into per-position statistics.

    Parameters
    ----------
    X : array_like, shape (N,) or (N, n_pos)
        Positions of the N observations; identical rows are repeated observations.
    y : array_like, shape (N,)
        Observations (one feedforward parameter).

    Returns
    -------
    ReducedData
        Distinct positions (l, n_pos), the mean and count of the observations at each, the
        within-position scatter and N.

    Raises
    ------
    ShapeError, NonFiniteError, InputError
        Mismatched lengths, NaN/inf, or fewer than two distinct positions.
    """
    Xa = as_positions(X, "X")
    ya = as_targets(y, "y")
    check_value_range(ya, "y", "observation")
    if ya.shape[0] != Xa.shape[0]:
        raise ShapeError(
            f"X and y: expected one observation per position row, got {Xa.shape[0]} positions and {ya.shape[0]} observations"
        )
    Xa = Xa + 0.0  # −0.0 → 0.0 so that equal positions compare equal
    Xu, inv, counts = np.unique(Xa, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    if Xu.shape[0] < 2:
        raise InputError(
            f"X: expected at least two distinct positions to fit a GP over position, got {Xu.shape[0]} "
            f"distinct position(s) in {Xa.shape[0]} sample(s)"
        )
    sums = np.bincount(inv, weights=ya, minlength=Xu.shape[0])
    y_mean = sums / counts
    scatter = float(np.sum((ya - y_mean[inv]) ** 2))
    return ReducedData(Xu, y_mean, counts.astype(int), scatter, int(ya.shape[0]))


class _NotPositiveDefinite(Exception):
    pass


class LMLProblem:
    """The negative log marginal likelihood ``f(x) = −log p(y | x)`` as an optimisation problem.

    Parameters
    ----------
    kernel : Kernel
        Its current values supply fixed hyperparameters and the kernel part of ``x0``.
    data : ReducedData
        Normalised data (units the GP works in).
    noise_variance : float
        Initial (or fixed) σ_n², normalised units.
    noise_bounds : ndarray (2,) or None
        Natural-unit bounds of σ_n², or None if fixed.
    mean_fixed : ndarray (l,)
        Fixed part of the mean at the training positions (normalised units).
    mean_basis : ndarray (l, n_beta)
        Basis of the fitted linear part of the mean.
    mean_x0, mean_bounds : ndarray (n_beta,), (n_beta, 2)
        Initial values and bounds of β (normalised units).
    mean_names : sequence of str
    """

    def __init__(
        self,
        kernel: Kernel,
        data: ReducedData,
        noise_variance: float,
        noise_bounds: np.ndarray | None,
        mean_fixed: np.ndarray,
        mean_basis: np.ndarray,
        mean_x0: np.ndarray,
        mean_bounds: np.ndarray,
        mean_names: tuple[str, ...] = (),
    ):
        self.kernel = kernel
        self.data = data
        self.noise_fixed = noise_bounds is None
        self.noise_variance0 = float(noise_variance)
        self.mean_fixed = np.asarray(mean_fixed, float)
        self.mean_basis = np.asarray(mean_basis, float).reshape(data.n_positions, -1)
        n_k = kernel.n_theta
        n_b = self.mean_basis.shape[1]
        self.kernel_slice = slice(0, n_k)
        self.noise_index = None if self.noise_fixed else n_k
        off = n_k + (0 if self.noise_fixed else 1)
        self.mean_slice = slice(off, off + n_b)
        self.n_params = off + n_b
        bnds = [kernel.bounds]
        x0 = [kernel.theta]
        names = list(kernel.hyperparameter_names)
        if not self.noise_fixed:
            bnds.append(np.log(np.asarray(noise_bounds, float)).reshape(1, 2))
            x0.append(np.array([np.log(self.noise_variance0)]))
            names.append("noise_variance")
        bnds.append(np.asarray(mean_bounds, float).reshape(n_b, 2))
        x0.append(np.asarray(mean_x0, float).reshape(n_b))
        names.extend(mean_names)
        self.bounds = np.vstack(bnds).reshape(-1, 2)
        self.x0 = np.concatenate(x0)
        self.names = names
        # log_mask: entries stored as log of a natural value
        self.log_mask = np.zeros(self.n_params, bool)
        self.log_mask[: off] = True
        self._D = data.X.T[:, :, None] - data.X.T[:, None, :]  # pairwise differences (n_pos, l, l), reused
        self._w = 1.0 / data.counts  # σ²/n_p on the diagonal (repeated observations)
        self._cache_key: bytes | None = None
        self._cache: dict[str, Any] = {}
        self.n_evaluations = 0
        #: number of starts the multi-start will run (set by ``run_multistart``; a fitter hint)
        self.n_starts_planned: int | None = None
        #: compute ∂²K together with the gradient (set by fitters that always ask for Hessians)
        self.eager_hessian = False

    # -- parameter handling ------------------------------------------------------------------
    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """(kernel theta, σ_n², β) from the optimisation vector.

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        theta : ndarray
            Kernel log hyperparameters.
        noise_variance : float
            σ_n² (normalised units).
        beta : ndarray
            Mean parameters.
        """
        x = np.asarray(x, float).reshape(-1)
        if x.size != self.n_params:
            raise ShapeError(f"theta: expected {self.n_params} hyperparameters ({self.names}), got {x.size}")
        th = x[self.kernel_slice]
        s2 = self.noise_variance0 if self.noise_fixed else float(np.exp(x[self.noise_index]))
        return th, s2, x[self.mean_slice]

    def natural(self, x: np.ndarray) -> dict[str, float]:
        """Free parameters by name in natural units (exp of the log entries).

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        dict of str to float
        """
        x = np.asarray(x, float)
        return {n: float(np.exp(v) if lg else v) for n, v, lg in zip(self.names, x, self.log_mask)}

    def _kernel_at(self, th: np.ndarray) -> Kernel:
        k = self.kernel
        k._set_theta_unchecked(th)  # the problem owns its kernel copy
        return k

    # -- evaluation --------------------------------------------------------------------------
    def _factor(self, x):
        th, s2, beta = self.unpack(x)
        K, dK, d2K = self._kernel_at(th)._eval(self._D, 0)
        Ky = K
        Ky.flat[:: Ky.shape[0] + 1] += s2 * self._w  # K_y = K(P, P) + σ_n² diag(1/n_p), eq. (6)
        if not np.all(np.isfinite(Ky)):
            raise _NotPositiveDefinite("non-finite kernel matrix")
        # Alg. 2.1 line 2: L = chol(K_y)  (LAPACK potrf directly: no wrapper overhead in the inner loop)
        L, info = _potrf(Ky, lower=1, clean=1, overwrite_a=1)
        if info != 0:
            raise _NotPositiveDefinite(f"Cholesky factorisation failed (potrf info {info})")
        r = self.data.y_mean - self.mean_fixed - self.mean_basis @ beta  # r = ȳ − m(P)
        alpha, info = _potrs(L, r, lower=1)  # α = K_y⁻¹ r = Lᵀ \ (L \ r)  (Alg. 2.1 line 3)
        return th, s2, beta, L, r, alpha

    def evaluate(self, x: Any, order: int = 0):
        """Negative LML and (for ``order`` ≥ 1, 2) its gradient and Hessian w.r.t. ``x``.

        Raises ``_NotPositiveDefinite`` if ``K_y`` is not positive definite.

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.
        order : {0, 1, 2}
            Highest derivative to compute.

        Returns
        -------
        f : float
            −LML.
        g : ndarray, shape (n_params,), or None
            Its gradient (``order`` ≥ 1).
        H : ndarray, shape (n_params, n_params), or None
            Its Hessian (``order`` = 2).
        """
        x = np.array(x, dtype=float).reshape(-1)  # a copy: callers may reuse their buffer
        key = x.tobytes()
        if key != self._cache_key:
            self._cache_key, self._cache = key, {}
        c = self._cache
        if "f" not in c:
            self.n_evaluations += 1
            th, s2, beta, L, r, alpha = self._factor(x)
            d = self.data
            l, N = d.n_positions, d.n_obs
            # −log N(ȳ; m, K_y) = ½ rᵀα + Σ log L_ii + (l/2) log 2π   (Alg. 2.1 line 7)
            f = 0.5 * float(r @ alpha) + float(np.sum(np.log(np.diag(L)))) + 0.5 * l * _LOG_2PI
            # scatter bookkeeping of the repeated observations
            f += 0.5 * (N - l) * (_LOG_2PI + np.log(s2)) + 0.5 * d.scatter / s2 + 0.5 * float(np.sum(np.log(d.counts)))
            c.update(f=f, L=L, r=r, alpha=alpha, th=th, s2=s2)
        if order >= 1 and "g" not in c:
            self._gradient(c, 2 if (order >= 2 or self.eager_hessian) else 1)
        if order >= 2 and "H" not in c:
            self._hessian(c)
        return c["f"], c.get("g") if order >= 1 else None, c.get("H") if order >= 2 else None

    def _inverse(self, L):
        """A = K_y⁻¹ from the Cholesky factor (LAPACK potri, ⅔ l³ flops)."""
        Ainv, info = _potri(L, lower=1)
        if info != 0:
            raise _NotPositiveDefinite(f"potri info {info}")
        # potri fills the lower triangle; the upper one holds the zeros potrf(clean=1) left there
        A = Ainv + Ainv.T
        A.flat[:: A.shape[0] + 1] *= 0.5
        return A

    def _gradient(self, c, kernel_order):
        """Analytic gradient of f = −LML (R&W eq. 5.9 with the mean and scatter terms).

        With A = K_y⁻¹, α = A r, K_i = ∂K_y/∂x_i, r_i = ∂r/∂x_i (= −h_i for mean parameters):
            g_i = αᵀ r_i − ½ αᵀ K_i α + ½ tr(A K_i) = αᵀ r_i + ½ Σ (A − ααᵀ) ∘ K_i
        plus ∂/∂log σ² of the scatter term, (N − l)/2 − S/(2σ²).
        """
        d = self.data
        l, N = d.n_positions, d.n_obs
        L, alpha, s2 = c["L"], c["alpha"], c["s2"]
        _, dK, d2K = self._kernel_at(c["th"])._eval(self._D, kernel_order)
        nk = dK.shape[0]
        A = self._inverse(L)
        W = A - np.outer(alpha, alpha)
        g = np.zeros(self.n_params)
        g[:nk] = 0.5 * (dK.reshape(nk, -1) @ W.reshape(-1))
        noise_diag = s2 * self._w  # ∂K_y/∂log σ² = σ² diag(1/n_p)
        if not self.noise_fixed:
            j = self.noise_index
            g[j] = 0.5 * float(np.diag(W) @ noise_diag) + 0.5 * (N - l) - 0.5 * d.scatter / s2
        if self.mean_basis.shape[1]:
            g[self.mean_slice] = -(self.mean_basis.T @ alpha)  # αᵀ r_i with r_i = −h_i
        c.update(g=g, A=A, W=W, dK=dK, d2K=d2K, noise_diag=noise_diag)

    def _hessian(self, c):
        """Analytic exact Hessian of f = −LML.

            H_ij = q_jᵀ A q_i − ½ tr(A K_j A K_i) + ½ tr(A K_ij) − ½ αᵀ K_ij α,   q_i = r_i − K_i α,
        plus ∂²/∂(log σ²)² of the scatter term, S/(2σ²).
        """
        if c.get("d2K") is None:
            _, dK, d2K = self._kernel_at(c["th"])._eval(self._D, 2)
            c.update(dK=dK, d2K=d2K)
        d = self.data
        l = d.n_positions
        A, alpha, dK, d2K, noise_diag = c["A"], c["alpha"], c["dK"], c["d2K"], c["noise_diag"]
        nk = dK.shape[0]
        n = self.n_params
        n_cov = nk + (0 if self.noise_fixed else 1)
        Kst = np.empty((n_cov, l, l))  # ∂K_y/∂x_i stacked, (n_cov, l, l)
        Kst[:nk] = dK
        if not self.noise_fixed:
            Kst[nk] = np.diag(noise_diag)
        Q = np.zeros((l, n))
        Q[:, :n_cov] = -np.einsum("iab,b->ai", Kst, alpha)  # q_i = −K_i α
        if self.mean_basis.shape[1]:
            Q[:, self.mean_slice] = -self.mean_basis  # q_i = r_i = −h_i
        H = Q.T @ (A @ Q)  # q_jᵀ A q_i
        B = np.empty_like(Kst)
        B[:nk] = A @ dK  # B_i = A K_i
        if not self.noise_fixed:
            B[nk] = A * noise_diag[None, :]  # A σ² diag(1/n_p): no matrix product needed
        # tr(A K_j A K_i) = Σ_ab B_j[a,b] B_i[b,a]
        T = B.reshape(n_cov, -1) @ np.swapaxes(B, 1, 2).reshape(n_cov, -1).T
        H[:n_cov, :n_cov] -= 0.5 * T
        H[:nk, :nk] += 0.5 * (d2K.reshape(nk * nk, -1) @ c["W"].reshape(-1)).reshape(nk, nk)
        if not self.noise_fixed:
            j = self.noise_index
            # ∂²K_y/∂(log σ²)² = σ² diag(1/n_p); scatter term S/(2σ²)
            H[j, j] += 0.5 * float((np.diag(A) - alpha**2) @ noise_diag) + 0.5 * d.scatter / c["s2"]
        c["H"] = 0.5 * (H + H.T)

    def negative_lml(self, x: Any) -> float:
        """``−log p(y | x)``; ``+inf`` where ``K_y`` is not positive definite.

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        float
        """
        try:
            return self.evaluate(x, 0)[0]
        except _NotPositiveDefinite:
            return np.inf

    def lml(self, x: Any) -> float:
        """``log p(y | x)`` (normalised units); ``−inf`` where ``K_y`` is not positive definite.

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        float
        """
        return -self.negative_lml(x)

    def negative_lml_and_grad(self, x: Any) -> tuple[float, np.ndarray]:
        """(−LML, −∂LML/∂x); (inf, 0) where ``K_y`` is not positive definite (scikit-learn convention).

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        f : float
        g : ndarray, shape (n_params,)
        """
        try:
            f, g, _ = self.evaluate(x, 1)
            return f, g.copy()
        except _NotPositiveDefinite:
            return np.inf, np.zeros(self.n_params)

    def posterior_factor(self, x: Any):
        """(L, α) at ``x`` for eq. (8); raises ``_NotPositiveDefinite``.

        Parameters
        ----------
        x : array_like, shape (n_params,)
            Optimisation vector: kernel ``theta`` (log), ``log σ_n²`` (unless fixed), mean β.

        Returns
        -------
        L : ndarray, shape (l, l)
            Lower Cholesky factor of K_y.
        alpha : ndarray, shape (l,)
            K_y⁻¹ (ȳ − m(P)).
        """
        _, _, _, L, _, alpha = self._factor(x)
        return L, alpha

    # -- CasADi ------------------------------------------------------------------------------
    def casadi_key(self) -> tuple:
        """Structure of the SX likelihood; the data are NLP parameters and not part of it.

        Returns
        -------
        tuple
        """
        return (
            self.kernel.structure_key(),
            self.noise_fixed,
            self.mean_basis.shape[1],
            self.data.n_positions,
            self.data.X.shape[1],
        )

    def casadi_parameter_values(self) -> np.ndarray:
        """Numeric NLP parameter vector p (layout of :meth:`casadi_objective`).

        Returns
        -------
        ndarray
        """
        d = self.data
        return np.concatenate(
            [
                d.X.reshape(-1, order="F"),
                d.y_mean,
                self._w,
                self.mean_fixed,
                self.mean_basis.reshape(-1, order="F"),
                [d.scatter, d.n_obs - d.n_positions, float(np.sum(np.log(d.counts))), np.log(self.noise_variance0)],
            ]
        )

    def casadi_objective(self):
        """SX negative LML ``f(x, p)`` with the data as parameters.

        Returns
        -------
        x : casadi.SX, shape (n_params, 1)
        p : casadi.SX, shape (n_p, 1)
        f : casadi.SX, scalar
        """
        import casadi as ca

        d = self.data
        l, npos = d.X.shape
        nb = self.mean_basis.shape[1]
        x = ca.SX.sym("x", self.n_params)
        n_p = l * npos + 3 * l + l * nb + 4
        p = ca.SX.sym("p", n_p)
        o = 0
        X = ca.reshape(p[o : o + l * npos], l, npos); o += l * npos
        ybar = p[o : o + l]; o += l
        w = p[o : o + l]; o += l
        mfix = p[o : o + l]; o += l
        Hb = ca.reshape(p[o : o + l * nb], l, nb) if nb else None; o += l * nb
        scatter, n_minus_l, sumlog, log_s2_fixed = p[o], p[o + 1], p[o + 2], p[o + 3]
        th = x[self.kernel_slice.start : self.kernel_slice.stop]
        log_s2 = log_s2_fixed if self.noise_fixed else x[self.noise_index]  # type: ignore[index]  # set when free
        s2 = ca.exp(log_s2)
        Ky = self.kernel.casadi(X, None, th) + ca.diag(s2 * w)  # K_y = K + σ² diag(1/n_p), eq. (6)
        r = ybar - mfix
        if nb:
            r = r - ca.mtimes(Hb, x[self.mean_slice.start : self.mean_slice.stop])  # type: ignore[arg-type]  # nb > 0
        R = ca.chol(Ky)  # K_y = Rᵀ R, R upper triangular (CasADi's chol on SX)
        # forward substitution Rᵀ z = r, so rᵀ K_y⁻¹ r = zᵀ z
        z: list = []
        for i in range(l):
            acc = r[i]
            for j in range(i):
                acc = acc - R[j, i] * z[j]
            z.append(acc / R[i, i])
        z = ca.vertcat(*z)
        f = 0.5 * ca.dot(z, z) + ca.sum1(ca.log(ca.diag(R))) + 0.5 * l * _LOG_2PI
        f = f + 0.5 * n_minus_l * (_LOG_2PI + log_s2) + 0.5 * scatter / s2 + 0.5 * sumlog
        return x, p, f
