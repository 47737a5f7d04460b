"""ILC with basis functions at one fixed position, posed as a QP (Section III-C).

:class:`ILCBFProblem` holds criterion (9) at one position and never names a solver:
``problem.solve(e_j, theta_j, solver=...)`` returns a :class:`~gpff_opt.tuning.result.TuningResult`
for any registered solver.

Cost model (item 7 of the foundation issue)
-------------------------------------------
Once per position: each basis column is filtered through SG0 (O(N) each) giving
Φ = S G0 Ψ, stored by output block (:class:`~gpff_opt.tuning.filtered.FilteredBasis`: output o
keeps only the parameters acting on it, the block structure of eq. (13), so memory is
N·Σ per-axis terms), and the Gram matrices ΦᵀW_eΦ, ΨᵀW_fΨ, ΨᵀW_ΔfΨ (O(N·nθ²)). Per trial:
one product ΦᵀW_e e_j (O(N·nθ)), an nθ-dimensional QP, and — with force limits — a check of
|Ψθ| on all N samples (O(N·nθ)) per constraint-generation round, plus one for the solver's raw
answer (``TuningResult.raw``). No N×N matrix exists.

The QP
------
With d = θ − θ_j and the error model (10), e_{j+1} = e_j − Φ d, criterion (9) is

    V(θ) = e_jᵀW_e e_j − 2 dᵀb + dᵀH_e d + θᵀH_f θ + dᵀH_Δ d,      b = ΦᵀW_e e_j,

so ∇V = 0 gives (H_e + H_f + H_Δ) θ = b + (H_e + H_Δ) θ_j — exactly eq. (12),
θ_{j+1} = L e_j + Q θ_j with R = H_e + H_f + H_Δ. Before a solver sees it the problem is
scaled: θ = diag(scale)·x with scale_c = κ/√R_cc, so the Hessian has unit diagonal and the
unconstrained solution has unit ∞-norm (unscaled, cond(R) reaches 1e14 and OSQP stalls).

Force limits |f_i(k)| ≤ f_max,i on all N samples are solved exactly by constraint generation:
solve with the rows at the violated extrema of |Ψθ|, check all N samples, add the violated
extrema, repeat. The answer is optimal for the full problem because it is optimal for a
relaxation and feasible for all rows. The rows of the first QP are, on a cold start, the extrema
of |f| at the unconstrained optimum (12) that violate or come within ``margin`` of the limit, and
on a warm start the rows active in the previous trial. A clipped peak becomes a plateau whose
active samples move by a few samples from round to round (and from trial to trial), so the cold
first update needed three rounds where later ones needed one; each round is a solver call, a
polish and an O(N·nθ) check. Therefore the rounds are first run on gpff_opt's own exact QP
(:func:`~gpff_opt.tuning.qp.solve_ldp`, one compiled NNLS call: *screening*) until its optimum
meets all N samples, and the selected solver then solves the QP of the last round — one solver
call per update whenever the screened rows contain the rows active at the full optimum
(``TuningResult.constraint_rounds`` counts the solver's rounds, ``info["screening_rounds"]``
the screening's). The solver's answer is polished and checked on all N samples as always, and
further solver rounds follow if it is not feasible for them, so screening changes the cost, never
the result. Every QP of a problem has at most :attr:`ILCBFProblem.row_budget` rows (bounds + nθ +
two rounds of new rows per input; rows with zero multiplier are dropped when new ones would not
fit), so a solver that compiles per shape (cvxpy) is set up once, not once per round.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.linalg as sla

from .._validation import as_signal, as_vector, check_finite, check_int, check_nonnegative, check_positive
from ..errors import InputError, InputTypeError, ShapeError
from ..reference.alignment import warn_if_misaligned
from ..reference.basis import Basis, BasisMatrix, as_basis
from .filtered import FilteredBasis, filter_basis, filter_basis_blocks
from .qp import QuadraticProgram, is_feasible, kkt_residuals, polish_active_set, solve_ldp
from .registry import DEFAULT_SOLVER, get_solver
from .result import POLISH_CHANGE_FLOOR, ActiveConstraint, RawAccuracy, SolverOutput, TuningResult
from .solvers.base import QPSolver
from .status import Status
from .weights import ILCBFWeights

__all__ = ["ILCBFProblem", "filter_basis"]


def _local_maxima_above(a: np.ndarray, threshold: float) -> np.ndarray:
    """Indices k with a[k] > threshold where ``a`` has a (weak) local maximum (a[k] ≥ both
    neighbours): a few vectorised O(N) passes, whatever the number of samples above the threshold
    (a clipped plateau can hold most of them)."""
    m = a > threshold
    m[1:] &= a[1:] >= a[:-1]
    m[:-1] &= a[:-1] >= a[1:]
    return np.flatnonzero(m)


class _RowSet:
    """The force rows (input i, sample k) of the current constraint-generation round, each with its
    key (:meth:`ILCBFProblem._row_keys`: equal keys are the same constraint), computed once."""

    __slots__ = ("rows", "keys", "seen")

    def __init__(self) -> None:
        self.rows: list[tuple[int, int]] = []
        self.keys: list[tuple] = []
        self.seen: set[tuple] = set()

    def __len__(self) -> int:
        return len(self.rows)

    def add(self, row: tuple[int, int], key: tuple) -> bool:
        if key in self.seen:
            return False
        self.seen.add(key)
        self.rows.append(row)
        self.keys.append(key)
        return True

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the rows where ``mask`` is true."""
        self.rows = [r for r, m in zip(self.rows, mask) if m]
        self.keys = [k for k, m in zip(self.keys, mask) if m]
        self.seen = set(self.keys)


class ILCBFProblem:
    """Criterion (9) at one fixed position, with optional force limits and parameter bounds.

    Parameters
    ----------
    basis_matrix : BasisMatrix
        Ψ(r) evaluated on the reference of this position (N × nθ, column c drives input
        ``basis_matrix.column_input[c]``).
    filtered_basis : FilteredBasis or ndarray, shape (N, n_outputs, n_theta)
        Φ = S G0 Ψ: the effect of each unit parameter on the error (m per unit θ), from the
        nominal closed-loop model (eq. (10)). Built by :meth:`from_closed_loop` as output blocks
        (:func:`~gpff_opt.tuning.filtered.filter_basis_blocks`); a dense array is reduced to its
        non-zero blocks, so the stored set-up is N·Σ_o (parameters acting on output o) floats.
    weights : ILCBFWeights, optional
        W_e ≻ 0, W_f, W_Δf ⪰ 0 (diagonal; default W_e = 1, others 0).
    force_limit : float or array_like, shape (n_inputs,), optional
        |f_i(k)| ≤ f_max,i for every sample k (N). ``None`` or ``inf`` for no limit.
    theta_bounds : tuple (lower, upper) of array_like, shape (n_theta,), optional
        Bounds on θ in physical units; ±inf for a missing side.
    force_tol : float
        Relative tolerance of the force check on all N samples (default 1e-9).
    max_rounds : int
        Maximum number of constraint-generation rounds.
    rows_per_round : int
        At most this many new force-limit extrema (per input) are added in one round.
    margin : float
        Rows of the first round (cold start): the extrema of |f| at the unconstrained optimum (12)
        with |f| ≥ (1 − margin)·f_max — violated or nearly reaching the limit (default 0.05).
    screening : bool
        Find the force rows of the solver's QP first by constraint generation on gpff_opt's own
        exact QP (:func:`~gpff_opt.tuning.qp.solve_ldp`, NNLS; see :meth:`_screen`), so that the
        selected solver solves one QP per update instead of one per round (default True). The
        result is the same either way (the solver's answer is polished and checked on all N
        samples, and solver rounds follow if needed); ``False`` runs every round on the solver.
    """

    def __init__(
        self,
        basis_matrix: BasisMatrix,
        filtered_basis: FilteredBasis | np.ndarray,
        weights: ILCBFWeights | None = None,
        force_limit: Any = None,
        theta_bounds: tuple[Any, Any] | None = None,
        force_tol: float = 1e-9,
        max_rounds: int = 30,
        rows_per_round: int = 16,
        margin: float = 0.05,
        screening: bool = True,
    ) -> None:
        if not isinstance(basis_matrix, BasisMatrix):
            raise InputTypeError(f"basis_matrix: expected a BasisMatrix, got {type(basis_matrix).__name__}")
        psi = basis_matrix
        N, nth = psi.n_samples, psi.n_theta
        if isinstance(filtered_basis, FilteredBasis):
            fb = filtered_basis
        else:
            phi = np.asarray(filtered_basis, dtype=float)
            if phi.ndim == 2:
                phi = phi[:, None, :]
            if phi.ndim != 3 or phi.shape[0] != N or phi.shape[2] != nth:
                raise ShapeError(
                    f"filtered_basis: expected shape ({N}, n_outputs, {nth}) or a FilteredBasis, got "
                    f"{np.shape(filtered_basis)}")
            if not np.all(np.isfinite(phi)):
                raise InputError("filtered_basis: contains NaN/inf (is the closed-loop model stable?)")
            fb = FilteredBasis.from_dense(phi)  # keep only the non-zero blocks (eq. (13))
            del phi
        if fb.n_samples != N or fb.n_theta != nth:
            raise ShapeError(f"filtered_basis: expected N = {N} samples and {nth} parameters, got "
                             f"{fb.n_samples} and {fb.n_theta}")
        self.psi = psi
        self._input_cols = [psi.columns_of_input(i) for i in range(psi.n_inputs)]
        # (n_inputs, nθ): 1 where column c drives input i; max_k |Ψ_kc| per column (one O(N·nθ) pass)
        self._input_mask = (np.asarray(psi.column_input)[None, :] == np.arange(psi.n_inputs)[:, None]).astype(float)
        self._col_absmax = np.maximum(psi.values.max(axis=0), -psi.values.min(axis=0)) if N else np.zeros(nth)
        self.n_samples, self.n_outputs, self.n_theta = N, fb.n_outputs, nth
        self.n_inputs = psi.n_inputs
        self.weights = weights if weights is not None else ILCBFWeights()
        if not isinstance(self.weights, ILCBFWeights):
            raise InputTypeError(f"weights: expected ILCBFWeights, got {type(self.weights).__name__}")
        We, Wf, Wdf = self.weights.resolve(N, self.n_outputs, self.n_inputs)

        # --- Gram matrices, once per position: O(N·Σ_o n_o²) by output block ---------------
        # per output o the (n_o, N) block Φ_oᵀ (W_e-weighted when W_e varies over samples) is one
        # C-contiguous array: the per-trial product Φ_oᵀ W_e e_o is a row-major matrix–vector
        # product, the fastest layout for this tall, skinny case, and no zero block is stored
        self._we_uniform = bool(np.all(We == We.flat[0]))
        self._blk_cols = fb.columns
        self.H_e = np.zeros((nth, nth))
        if self._we_uniform:
            self._we_scalar = float(We.flat[0])
            self._w_e = None
            self._blk_t = fb.values_t
            for c, vt in zip(fb.columns, fb.values_t):
                self.H_e[np.ix_(c, c)] += self._we_scalar * (vt @ vt.T)
        else:
            self._we_scalar = None  # type: ignore[assignment]  # read only when _we_uniform
            w_e = np.broadcast_to(We, (N, self.n_outputs))
            self._w_e = np.ascontiguousarray(w_e.reshape(-1))
            blk = []
            for o, (c, vt) in enumerate(zip(fb.columns, fb.values_t)):
                vw = vt * w_e[:, o]
                self.H_e[np.ix_(c, c)] += vw @ vt.T
                blk.append(vw)
            self._blk_t = tuple(blk)
        self.H_f = self._input_gram(Wf)
        self.H_df = self._input_gram(Wdf)
        R = self.H_e + self.H_f + self.H_df  # R of eq. (12)
        R = 0.5 * (R + R.T)
        self.R = R
        diag = np.diag(R).copy()
        dead = [psi.names[c] for c in range(nth) if not diag[c] > 0]
        if dead:
            raise InputError(
                f"basis: column(s) {dead} have no effect on the criterion for this reference (all-zero "
                "after filtering by SG0 and zero-weighted); remove them or change the reference"
            )
        self._s = np.sqrt(diag)
        self._P = R / np.outer(self._s, self._s)  # unit diagonal
        self._P = 0.5 * (self._P + self._P.T)
        try:
            self._P_cho = sla.cho_factor(self._P, lower=True)
            # L⁻¹ with P = LLᵀ (cho_factor leaves the upper triangle undefined), for solve_ldp
            self._P_L_inv = sla.solve_triangular(np.tril(self._P_cho[0]), np.eye(nth), lower=True)
        except np.linalg.LinAlgError as exc:
            raise InputError(
                "basis: the columns of Ψ filtered by SG0 are linearly dependent (R of eq. (12) is "
                f"singular) for parameters {list(psi.names)}; remove a redundant term or add W_f > 0"
            ) from exc
        cond = np.linalg.cond(self._P)
        if cond > 1e12:
            raise InputError(
                f"basis: R of eq. (12) is nearly singular after scaling (condition number {cond:.2e}); "
                f"parameters {list(psi.names)} are (nearly) not identifiable from this reference"
            )

        # --- constraints -----------------------------------------------------------------
        self.force_limit = self._check_force_limit(force_limit)
        self.lower, self.upper = self._check_bounds(theta_bounds)
        self.force_tol = check_positive(force_tol, "force_tol")
        self.max_rounds = check_int(max_rounds, "max_rounds", minimum=1)
        self.rows_per_round = check_int(rows_per_round, "rows_per_round", minimum=1)
        if not isinstance(screening, (bool, np.bool_)):
            raise InputTypeError(f"screening: expected True or False, got {type(screening).__name__} {screening!r}")
        self.screening = bool(screening)
        self.margin = check_nonnegative(margin, "margin")
        if self.margin >= 1.0:
            raise InputError(f"margin: expected a number in [0, 1), got {self.margin!r}")
        # fixed row budget of every QP of this problem (bound rows + force rows): the rows active at
        # an optimum (≤ nθ independent ones) plus two rounds of new rows per limited input (most
        # updates need ≤ 2 rounds; later rounds first drop inactive rows); solvers that compile per
        # shape (cvxpy) are set up once for it, whatever the number of rounds
        n_lim = 0 if self.force_limit is None else int(np.sum(np.isfinite(self.force_limit)))
        self.row_budget = int(np.sum(np.isfinite(self.lower) | np.isfinite(self.upper))) + (
            nth + 2 * n_lim * self.rows_per_round if n_lim else 0)
        # warm start per learner: (answer, active force rows with keys, κ, their multipliers by key,
        # the bound rows' multipliers)
        self._warm: dict[int, tuple[SolverOutput, list[tuple[tuple[int, int], tuple]], float, dict, np.ndarray]] = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_closed_loop(
        cls,
        closed_loop: Any,
        basis: Basis | BasisMatrix,
        reference: Any,
        Ts: float | None = None,
        **kwargs: Any,
    ) -> "ILCBFProblem":
        """Build the problem from a nominal closed loop, a basis and a reference.

        Parameters
        ----------
        closed_loop : ClosedLoop or callable
            Nominal model. Either an object with ``filter_process_sensitivity(x, axis)`` (decoupled
            axes: input i acts on output i through SG0_i), or a callable ``sg0(x, input) -> (N,
            n_outputs)`` for a coupled model.
        basis : Basis or BasisMatrix
            Feedforward basis Ψ; a :class:`~gpff_opt.reference.basis.Basis` is evaluated on
            ``reference`` (and first checked against the model's discretisation), a
            :class:`~gpff_opt.reference.basis.BasisMatrix` is used as it is.
        reference : Trajectory or array_like, shape (N, n_axes)
            Reference positions of this position's trial (m); ignored when ``basis`` is already
            a BasisMatrix.
        Ts : float, optional
            Sample time (s) used to evaluate ``basis`` on a plain array ``reference``; a
            Trajectory supplies its own.
        **kwargs
            Passed to :class:`ILCBFProblem` (weights, force_limit, theta_bounds, …).

        Returns
        -------
        ILCBFProblem
            The problem with Φ = S G0 Ψ filtered by output block.
        """
        if not isinstance(basis, BasisMatrix):
            # a nominal model whose discretisation the basis does not match (ZOH, delays) biases θ
            warn_if_misaligned(closed_loop, basis, stacklevel=3)
        psi = basis if isinstance(basis, BasisMatrix) else as_basis(basis).evaluate(reference, Ts)
        return cls(psi, filter_basis_blocks(closed_loop, psi), **kwargs)

    def _input_gram(self, W: np.ndarray) -> np.ndarray:
        """Σ_k W[k, i] ψ_c(k) ψ_c'(k) for columns c, c' that drive the same input i."""
        nth = self.n_theta
        G = np.zeros((nth, nth))
        if not np.any(W):
            return G
        vals = self.psi.values
        for i in range(self.n_inputs):
            cols = self.psi.columns_of_input(i)
            if not cols.size:
                continue
            w = W[:, i]
            X = vals[:, cols]
            Xw = X * w[:, None] if w.shape[0] > 1 else X * float(w[0])
            G[np.ix_(cols, cols)] = X.T @ Xw
        return G

    def _check_force_limit(self, force_limit: Any) -> np.ndarray | None:
        if force_limit is None:
            return None
        fl = as_vector(force_limit, "force_limit", finite=False)
        if fl.shape[0] == 1:
            fl = np.full(self.n_inputs, fl[0])
        if fl.shape[0] != self.n_inputs:
            raise ShapeError(f"force_limit: expected a scalar or {self.n_inputs} values (one per input), got {fl.shape[0]}")
        if np.any(np.isnan(fl)) or np.any(fl <= 0):
            raise InputError(f"force_limit: expected values > 0 (N) or inf, got {fl.tolist()}")
        return None if np.all(np.isinf(fl)) else fl

    def _check_bounds(self, theta_bounds: Any) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_theta
        if theta_bounds is None:
            return np.full(n, -np.inf), np.full(n, np.inf)
        if not isinstance(theta_bounds, (tuple, list)) or len(theta_bounds) != 2:
            raise InputTypeError("theta_bounds: expected a pair (lower, upper) of arrays of length n_theta")
        lo = as_vector(theta_bounds[0], "theta_bounds[0] (lower)", finite=False)
        hi = as_vector(theta_bounds[1], "theta_bounds[1] (upper)", finite=False)
        lo = np.full(n, lo[0]) if lo.shape[0] == 1 else lo
        hi = np.full(n, hi[0]) if hi.shape[0] == 1 else hi
        if lo.shape[0] != n or hi.shape[0] != n:
            raise ShapeError(f"theta_bounds: expected length {n} (one bound per parameter {list(self.psi.names)})")
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise InputError("theta_bounds: NaN bound")
        # ±inf on the wrong side leaves no finite θ (lower = +inf, upper = −inf): meaningless, refused;
        # −inf ≤ θ ≤ +inf is the meaningful "unbounded" and is simply no bound
        for side, arr, bad_val, want in (("lower", lo, np.inf, "-inf"), ("upper", hi, -np.inf, "+inf")):
            bad = np.flatnonzero(arr == bad_val)
            if bad.size:
                c = int(bad[0])
                raise InputError(
                    f"theta_bounds: {side} bound {arr[c]} for parameter '{self.psi.names[c]}' admits no finite θ; "
                    f"use {want} for no {side} bound")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            c = int(bad[0])
            raise InputError(f"theta_bounds: lower bound {lo[c]} > upper bound {hi[c]} for parameter '{self.psi.names[c]}'")
        return lo, hi

    # ------------------------------------------------------------------ criterion
    def default_solver(self) -> str:
        """The closed form (12) for an unconstrained problem, else :data:`DEFAULT_SOLVER` (cvxpy+OSQP).

        Returns
        -------
        str
            ``"closed-form"`` without force limits and finite bounds, else the registry name
            :data:`~gpff_opt.tuning.registry.DEFAULT_SOLVER`.
        """
        return DEFAULT_SOLVER if self.has_constraints else "closed-form"

    @property
    def has_constraints(self) -> bool:
        return self.force_limit is not None or bool(np.any(np.isfinite(self.lower) | np.isfinite(self.upper)))

    def gradient_term(self, e: np.ndarray) -> np.ndarray:
        """b = ΦᵀW_e e_j (shape (n_theta,)): the one O(N·nθ) pass of an update.

        Parameters
        ----------
        e : ndarray, shape (N, n_outputs)
            Error of trial j (m), already validated (no shape check here).

        Returns
        -------
        ndarray, shape (n_theta,)
            b = ΦᵀW_e e_j.
        """
        b = np.zeros(self.n_theta)
        scalar = self._we_scalar if self._we_uniform else 1.0
        for o, (c, vt) in enumerate(zip(self._blk_cols, self._blk_t)):
            if c.size:
                b[c] += vt @ e[:, o]
        return b * scalar if scalar != 1.0 else b

    def _e_norm2(self, e: np.ndarray) -> float:
        ef = e.reshape(-1)
        if self._we_uniform:  # einsum: one pass, faster here than BLAS ddot
            return self._we_scalar * float(np.einsum("i,i->", ef, ef))
        return float(np.einsum("i,i,i->", ef, self._w_e, ef))  # type: ignore[arg-type]  # _w_e is set when W_e varies

    def cost(self, theta: Any, e_j: Any, theta_j: Any) -> float:
        """Criterion (9) at θ predicted from trial j through the error model (10).

        Parameters
        ----------
        theta : array_like, shape (n_theta,)
            Parameters at which the criterion is evaluated (physical units).
        e_j : array_like, shape (N, n_outputs)
            Measured error of trial j (m).
        theta_j : array_like, shape (n_theta,)
            Parameters used in trial j.

        Returns
        -------
        float
            V(θ) = e_jᵀW_e e_j − 2 dᵀb + dᵀH_e d + θᵀH_f θ + dᵀH_Δ d with d = θ − θ_j.

        Raises
        ------
        ShapeError, InputError
            If ``e_j``, ``theta`` or ``theta_j`` has the wrong shape or non-finite values.
        """
        e = as_signal(e_j, "e_j", n_samples=self.n_samples, n_channels=self.n_outputs)
        th = as_vector(theta, "theta", length=self.n_theta)
        thj = as_vector(theta_j, "theta_j", length=self.n_theta)
        return self._cost(th, thj, self._e_norm2(e), self.gradient_term(e))

    def _cost(self, th, thj, ee, b) -> float:
        d = th - thj
        return float(ee - 2 * d @ b + d @ self.H_e @ d + th @ self.H_f @ th + d @ self.H_df @ d)

    def closed_form(self, e_j: Any, theta_j: Any) -> np.ndarray:
        """Eq. (12): θ_{j+1} = L e_j + Q θ_j, unconstrained, by a Cholesky solve (reference path).

        Force limits and parameter bounds are ignored.

        Parameters
        ----------
        e_j : array_like, shape (N, n_outputs)
            Measured error of trial j (m).
        theta_j : array_like, shape (n_theta,)
            Parameters used in trial j.

        Returns
        -------
        ndarray, shape (n_theta,)
            The unconstrained minimiser θ_{j+1} of criterion (9).

        Raises
        ------
        ShapeError, InputError
            If ``e_j`` or ``theta_j`` has the wrong shape or non-finite values.
        """
        e = as_signal(e_j, "e_j", n_samples=self.n_samples, n_channels=self.n_outputs)
        thj = as_vector(theta_j, "theta_j", length=self.n_theta)
        rhs = self.gradient_term(e) + (self.H_e + self.H_df) @ thj
        z = sla.cho_solve(self._P_cho, rhs / self._s)
        return z / self._s

    # ------------------------------------------------------------------ solve
    def solve(self, e_j: Any, theta_j: Any, solver: Any = None, warm_key: int = 0) -> TuningResult:
        """One ILCBF update (11): θ_{j+1} = argmin V(θ) subject to the constraints.

        Parameters
        ----------
        e_j : array_like, shape (N, n_outputs)
            Measured error of trial j (m).
        theta_j : array_like, shape (n_theta,)
            Parameters used in trial j.
        solver : str, QPSolver or callable, optional
            Any solver accepted by :func:`~gpff_opt.tuning.registry.get_solver`; pass an
            instance to keep its set-up between trials (the learner does). Default: the
            closed form (12) when the problem has no constraints, cvxpy+OSQP otherwise.
        warm_key : int
            Identifies a sequence of updates sharing warm starts.

        Returns
        -------
        TuningResult
            ``status`` is ``optimal`` only when the KKT conditions were verified and every
            force row holds on all N samples; failures are reported in ``status`` and
            ``message`` with ``theta=None`` (never a zero or NaN θ).
        """
        t_start = time.perf_counter()
        # the finiteness check rides on the one pass that forms ‖e_j‖²_We (NaN/inf make it
        # non-finite); only then is the signal searched for the offending sample
        e = as_signal(e_j, "e_j", n_samples=self.n_samples, n_channels=self.n_outputs, finite=False)
        ee = self._e_norm2(e)
        if not np.isfinite(ee):
            check_finite(e, "e_j")
        thj = as_vector(theta_j, "theta_j", length=self.n_theta)
        slv: QPSolver = get_solver(self.default_solver() if solver is None else solver)
        b = self.gradient_term(e)
        q_theta = -(b + (self.H_e + self.H_df) @ thj)  # ½θᵀRθ + q_θᵀθ

        # scaling: θ = scale ⊙ x, Hessian unit-diagonal, unconstrained x of unit ∞-norm
        z_unc = -sla.cho_solve(self._P_cho, q_theta / self._s)
        kappa = float(np.max(np.abs(z_unc)))
        if not np.isfinite(kappa) or kappa <= 0:
            kappa = 1.0
        scale = kappa / self._s
        P = self._P
        q = q_theta / (self._s * kappa)
        theta_unc = z_unc / self._s

        bound_rows = np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))
        prev = self._warm.get(warm_key)
        limited = self.force_limit is not None
        warm_rows = limited and prev is not None and bool(prev[1])
        # |f| at the unconstrained optimum (one O(N·nθ) pass): for the cold start's rows, and for a
        # solver without constraints (refused if that optimum violates a limit)
        a_unc = (self._abs_force_rows(theta_unc) if limited and (not warm_rows or not slv.SUPPORTS_CONSTRAINTS)
                 else None)
        unc_feasible = not self._bounds_violated(theta_unc) and (
            a_unc is not None and self._violation(a_unc) <= self.force_tol if limited else True)
        rows = _RowSet()
        if warm_rows:
            # warm start: last trial's active rows; the check after solving adds any others
            for row, key in prev[1]:  # type: ignore[index]  # warm_rows implies prev is not None
                rows.add(row, key)
        elif limited:
            # cold start: the extrema of |f| at the unconstrained optimum that violate or nearly
            # reach the limit (``margin``)
            self._add_selected(a_unc, rows, level=1.0 - self.margin)  # type: ignore[arg-type]  # limited and cold: a_unc was computed

        if not slv.SUPPORTS_CONSTRAINTS and self.has_constraints and not unc_feasible:
            msg = (f"solver '{slv.name}' solves only the unconstrained case, but constraints are active at "
                   f"the unconstrained optimum ({self._violation_text(theta_unc)}); use e.g. 'cvxpy-osqp'")
            return self._failed(Status.SOLVER_ERROR, slv.name, msg, t_start)

        n_screen, screened = 0, None
        if self.screening and limited and slv.SUPPORTS_CONSTRAINTS and (warm_rows or not unc_feasible):
            # the rows of the solver's QP: constraint generation with gpff_opt's own exact QP (NNLS)
            n_screen, screened = self._screen(q, scale, bound_rows, rows)
        warm = None
        if prev is not None and prev[0].x is not None:
            # last trial's answer in this trial's scaling (x ∝ 1/κ; row multipliers ∝ 1/κ², bound
            # multipliers ∝ 1/κ), the force rows' multipliers matched by key
            c = prev[2] / kappa
            y_prev = prev[3]
            y0 = np.zeros(len(bound_rows) + len(rows))
            y0[:len(bound_rows)] = prev[4] * c
            for r, key in enumerate(rows.keys):
                if key in y_prev:
                    y0[len(bound_rows) + r] = y_prev[key] * c * c
            warm = SolverOutput(prev[0].x * c, y0, Status.OPTIMAL)
        total_it, solve_time, n_rounds = 0, 0.0, 0
        out: SolverOutput | None = None
        x = y = None
        polished = False
        qp = None
        for n_rounds in range(1, self.max_rounds + 1):
            qp = self._assemble(P, q, scale, bound_rows, rows)
            out = slv.solve(qp, warm)
            total_it += out.iterations
            solve_time += out.seconds
            if out.x is not None and (out.x.shape != (qp.n,) or not np.all(np.isfinite(out.x))):
                return self._failed(Status.SOLVER_ERROR, slv.name,
                                    f"solver '{slv.name}' returned a non-finite or wrongly shaped x "
                                    f"(shape {out.x.shape}, claimed {out.status.value!r}); expected {qp.n} finite values",
                                    t_start, iterations=total_it, solve_time=solve_time, rounds=n_rounds)
            # an answer from max_iter / time_limit is still polished: if the KKT conditions then
            # hold to tight tolerance it *is* the optimum — reported as optimal_polished
            if out.status in (Status.INFEASIBLE, Status.UNBOUNDED, Status.SOLVER_ERROR) or out.x is None:
                status = out.status if out.x is None or out.status is not Status.OPTIMAL else Status.SOLVER_ERROR
                msg = f"solver '{slv.name}' returned {out.raw_status!r}"
                if out.status is Status.INFEASIBLE:
                    msg = self._infeasibility_text()
                return self._failed(status, slv.name, msg, t_start, iterations=total_it,
                                    solve_time=solve_time, rounds=n_rounds)
            y0 = out.y if out.y is not None and out.y.shape == (qp.m,) and np.all(np.isfinite(out.y)) else None  # type: ignore[assignment]  # None: no usable multipliers
            x, y, polished, _ = polish_active_set(qp, out.x, np.zeros(qp.m) if y0 is None else y0)
            if not polished:
                if out.status in (Status.MAX_ITER, Status.TIME_LIMIT) and not is_feasible(qp):
                    # the solver ran out of iterations without detecting it, but no θ meets the rows
                    return self._failed(Status.INFEASIBLE, slv.name, self._infeasibility_text() +
                                        f" (found by gpff_opt's phase-1 check after solver '{slv.name}' stopped "
                                        f"with {out.raw_status!r})", t_start, iterations=total_it,
                                        solve_time=solve_time, rounds=n_rounds)
                if out.status in (Status.MAX_ITER, Status.TIME_LIMIT):
                    return self._failed(out.status, slv.name, f"solver '{slv.name}' stopped with "
                                        f"{out.raw_status!r} and its answer does not satisfy the KKT conditions",
                                        t_start, iterations=total_it, solve_time=solve_time, rounds=n_rounds)
                x, y = out.x, (np.zeros(qp.m) if y0 is None else y0)
            theta = scale * x
            if self.force_limit is None:
                break
            if n_rounds == 1 and screened is not None:
                # the rows are the screening's last ones and its optimum θ_s met all N samples: the
                # solver's θ differs from θ_s by round-off, and |f_k(θ)| ≤ |f_k(θ_s)| + Σ_c max_k|Ψ_kc|·|θ_c − θ_s,c|
                # bounds the violation on all samples without another O(N·nθ) pass
                viol = screened[1] + self._force_change_bound(theta - scale * screened[0])
                if viol <= self.force_tol:
                    break
            a_rows = self._abs_force_rows(theta)  # check all N samples: O(N·nθ), one |f| pass
            viol = self._violation(a_rows)
            if viol <= self.force_tol:
                break
            new = self._violated_rows(a_rows, rows.seen)
            if not new:
                break
            if len(bound_rows) + len(rows) + len(new) > self.row_budget:
                self._drop_inactive(rows, y, len(bound_rows))
            for row, key in new:
                rows.add(row, key)
            warm = SolverOutput(x, None, Status.OPTIMAL)
        else:
            msg = f"constraint generation did not converge in {self.max_rounds} rounds"
            return self._failed(Status.MAX_ITER, slv.name, msg, t_start, iterations=total_it,
                                solve_time=solve_time, rounds=self.max_rounds)

        theta = scale * x
        if self.force_limit is None:
            viol = 0.0
        kkt = kkt_residuals(qp, x, y).worst
        raw = self._raw_accuracy(slv, out, qp, x, polished, scale)
        if raw.certified:
            status = Status.OPTIMAL if raw.within_tolerance else Status.OPTIMAL_POLISHED
        else:
            status = Status.OPTIMAL_INACCURATE
        bviol = self._bound_violation(theta)
        if viol > self.force_tol or bviol > 1e-9:
            status = Status.OPTIMAL_INACCURATE
        if status is Status.OPTIMAL:
            message = ""
        elif status is Status.OPTIMAL_POLISHED:
            message = (f"the optimum was reached by gpff_opt's polish, not by solver '{slv.name}' itself: its own "
                       f"answer (claimed {raw.solver_status.value!r}, raw status {raw.raw_status!r}) was "
                       f"{raw.x_deviation:.2e} from the certified optimum (θ deviation {raw.theta_deviation:.2e}, "
                       f"row violation {raw.primal:.2e}; promised {raw.tolerance:.0e})")
        else:
            message = (f"KKT residual {kkt:.2e} after solver '{slv.name}' (raw status {out.raw_status!r}); "
                       f"force violation {viol:.2e}")
        active = self._active(qp, y, bound_rows, rows)
        # keep the active force rows and the solution to warm-start the next trial
        act_rows = [(r, k) for r, k, yi in zip(rows.rows, rows.keys, y[len(bound_rows):]) if abs(yi) > 0]
        nb = len(bound_rows)
        y_force = {k: float(yi) for k, yi in zip(rows.keys, y[nb:]) if yi != 0}
        self._warm[warm_key] = (SolverOutput(x, None, Status.OPTIMAL), act_rows, kappa, y_force, y[:nb].copy())
        return TuningResult(
            theta=theta, cost=self._cost(theta, thj, ee, b), status=status, solver=slv.name,
            iterations=total_it, solve_time=solve_time, total_time=time.perf_counter() - t_start,
            active_constraints=active, constraint_rounds=n_rounds, max_force_violation=float(viol),
            kkt_residual=float(kkt), raw=raw,
            polish_changed=bool(not raw.certified or raw.x_deviation > POLISH_CHANGE_FLOOR), message=message,
            info={"polished": polished, "raw_status": out.raw_status, "screening_rounds": n_screen, **out.info},
        )

    def _raw_accuracy(self, slv: QPSolver, out: SolverOutput, qp: QuadraticProgram, x: np.ndarray,
                      polished: bool, scale: np.ndarray) -> RawAccuracy:
        """Accuracy of the solver's own answer ``out`` against the certified optimum ``x`` (scaled)."""
        x_raw: np.ndarray = out.x  # type: ignore[assignment]  # called only for an answer (out.x is not None)
        has_y = out.y is not None and out.y.shape == (qp.m,) and bool(np.all(np.isfinite(out.y)))
        y_raw: np.ndarray = out.y if has_y else np.zeros(qp.m)  # type: ignore[assignment]  # has_y: out.y is not None
        r = kkt_residuals(qp, x_raw, y_raw)
        # certified: the polish verified the KKT conditions, or the solver's own (x, y) satisfy them
        # to the polish's tolerance (then x* = x_raw)
        certified = bool(polished) or (has_y and r.worst <= 1e-9)
        x_star = x if polished else x_raw
        theta_raw = scale * x_raw
        fviol = max(self.max_force_violation(theta_raw), 0.0) if self.force_limit is not None else 0.0
        if certified:
            dev = float(np.max(np.abs(x_raw - x_star), initial=0.0) / max(1.0, float(np.max(np.abs(x_star), initial=0.0))))
            j_star = qp.objective(x_star)
            gap = (qp.objective(x_raw) - j_star) / max(1.0, abs(j_star))
            th_star = scale * x_star
            nrm = float(np.linalg.norm(th_star))
            d = float(np.linalg.norm(theta_raw - th_star))
            th_dev = d / nrm if nrm > 0 else (0.0 if d == 0 else float("inf"))
        else:
            dev = gap = th_dev = float("nan")
        tol = float(slv.TOLERANCE)
        # the solver claimed a solution (optimal, or optimal_inaccurate — e.g. OSQP whose own polish
        # failed) and its point is within its promised tolerance; max_iter / time_limit never are
        claimed = out.status in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE)
        within = bool(certified and claimed and dev <= tol and r.primal <= tol)
        return RawAccuracy(theta=theta_raw, solver_status=out.status, raw_status=str(out.raw_status), tolerance=tol,
                           stationarity=r.stationarity, primal=r.primal, dual=r.dual,
                           complementarity=r.complementarity, has_multipliers=has_y, objective_gap=float(gap),
                           x_deviation=dev, theta_deviation=th_dev, max_force_violation=float(fviol),
                           within_tolerance=within, certified=certified)

    def _screen(self, q: np.ndarray, scale: np.ndarray, bound_rows: np.ndarray,
                rows: _RowSet) -> tuple[int, tuple[np.ndarray, float] | None]:
        """Find the force rows of the solver's QP before the solver runs.

        Constraint generation as in :meth:`solve`, but each round's QP is solved by
        :func:`~gpff_opt.tuning.qp.solve_ldp` (exact: the QP as a least-distance problem, one
        compiled NNLS call on the nθ-dimensional scaled QP) instead of the selected solver, so a
        round costs one O(N·nθ) force check and one NNLS, not a solver call and a polish. Stops
        when the round's optimum meets every force row on all N samples — ``rows`` then holds the
        rows active at the optimum of the full problem and the solver's one QP is the last round —
        or when NNLS reports failure, leaving the rows found so far. Either way the solver's own
        rounds in :meth:`solve` follow and decide the result (its answer is polished and checked
        on all N samples as without this step), so the result never depends on it.

        Returns
        -------
        rounds : int
        screened : (x_s, violation) or None
            The last round's optimum (scaled) and its force violation on all N samples when it met
            them (≤ force_tol), else None.
        """
        off = len(bound_rows)
        for n in range(1, self.max_rounds + 1):
            qp = self._assemble(self._P, q, scale, bound_rows, rows)
            x, y, ok = solve_ldp(qp, self._P_L_inv)
            if not ok:
                return n, None
            a_rows = self._abs_force_rows(scale * x)
            viol = self._violation(a_rows)
            if viol <= self.force_tol:
                return n, (x, viol)
            new = self._violated_rows(a_rows, rows.seen)
            if not new:
                return n, None
            if off + len(rows) + len(new) > self.row_budget:
                self._drop_inactive(rows, y, off)
            for row, key in new:
                rows.add(row, key)
        return self.max_rounds, None

    def _force_change_bound(self, d_theta: np.ndarray) -> float:
        """max over inputs i of Σ_{c of input i} max_k |Ψ_kc|·|Δθ_c| / f_max,i: no sample's |f_i|
        changes by more (relative to its limit) when θ changes by ``d_theta``."""
        per_input = self._input_mask @ (self._col_absmax * np.abs(d_theta))
        return float(np.max(per_input / self.force_limit))

    def _drop_inactive(self, rows: _RowSet, y: np.ndarray, off: int) -> None:
        """Keep the QP within :attr:`row_budget`: when the new rows would not fit, drop the force
        rows with a zero multiplier at the current optimum. That optimum is also the optimum of the
        rows kept, and adding a violated row raises the objective strictly, so no set of rows
        repeats and constraint generation still ends."""
        rows.keep(np.abs(y[off:off + len(rows)]) > 0)

    # ------------------------------------------------------------------ helpers
    def force(self, theta: Any) -> np.ndarray:
        """f = Ψθ on all N samples, shape (N, n_inputs) (N).

        Parameters
        ----------
        theta : array_like, shape (n_theta,)
            Feedforward parameters in physical units.

        Returns
        -------
        ndarray, shape (N, n_inputs)
            Feedforward force (N).
        """
        return self.psi.force(theta)

    def max_force_violation(self, theta: np.ndarray) -> float:
        """max over inputs and samples of (|f| − f_max)/f_max; 0 without a force limit.

        Parameters
        ----------
        theta : ndarray, shape (n_theta,)
            Feedforward parameters in physical units.

        Returns
        -------
        float
            Largest relative excess of |Ψθ| over the force limit (negative when every sample is
            inside the limit); 0.0 when the problem has no force limit.
        """
        if self.force_limit is None:
            return 0.0
        return self._violation(self._abs_force_rows(np.asarray(theta, dtype=float)))

    def _abs_force_rows(self, theta: np.ndarray) -> np.ndarray:
        """|Ψθ| on all N samples as (n_inputs, N), each input's row contiguous (O(N·nθ))."""
        return np.abs(self.psi.force_unchecked(theta).T)

    def _violation(self, a_rows: np.ndarray) -> float:
        """max over inputs of (max_k |f_i(k)| − f_max,i)/f_max,i from :meth:`_abs_force_rows`."""
        return float(np.max((a_rows.max(axis=1) - self.force_limit) / self.force_limit))

    def _bound_violation(self, theta: np.ndarray) -> float:
        span = np.maximum(1.0, np.abs(theta))
        v = np.maximum(self.lower - theta, theta - self.upper) / span
        return float(np.max(v, initial=0.0))

    def _bounds_violated(self, theta: np.ndarray) -> bool:
        return self._bound_violation(theta) > 1e-12

    def _row_keys(self, i: int, ks: np.ndarray) -> list[tuple | None]:
        """Keys of force rows (i, k) for samples ``ks``: Ψ_k of input i's columns divided by its
        signed largest entry and rounded to 12 digits — equal keys are the same constraint. The
        rows are two-sided (|Ψ_k θ| ≤ f_max), so Ψ_k and −Ψ_k (the forward and the backward move
        of a back-and-forth reference) share a key. An all-zero row (no constraint) has key None."""
        ks = np.asarray(ks, dtype=np.intp)
        V = self.psi.values[ks[:, None], self._input_cols[i][None, :]]
        piv = V[np.arange(V.shape[0]), np.argmax(np.abs(V), axis=1)] if V.shape[1] else np.zeros(V.shape[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            K = np.round(V / piv[:, None], 12) + 0.0  # + 0.0: −0.0 and 0.0 are one key
        return [None if p == 0 else (i, r.tobytes()) for p, r in zip(piv, K)]

    def _violated_rows(self, a_rows: np.ndarray, seen: set,
                       level: float | None = None) -> list[tuple[tuple[int, int], tuple]]:
        """New force rows (with their keys) at the local extrema of |f_i| above ``level``·f_max,i
        (default 1 + force_tol: the violated extrema), largest first, at most ``rows_per_round``
        extrema per input; rows whose key is in ``seen`` are skipped. ``a_rows`` = |Ψθ| as (n_inputs, N)
        (:meth:`_abs_force_rows`). Cost O(M log M) for M extrema above the level; a distinct row
        that ties another's |f| exactly is picked up in the next round (while it is still
        violated), or the update ends ``optimal_inaccurate`` naming the violation."""
        level = 1.0 + self.force_tol if level is None else level
        seen = set(seen)
        out: list[tuple[tuple[int, int], tuple]] = []
        for i in range(self.n_inputs):
            lim = self.force_limit[i]  # type: ignore[index]  # called only with a force limit
            if not np.isfinite(lim):
                continue
            a = a_rows[i]
            cand = _local_maxima_above(a, lim * level)
            if not cand.size:
                continue
            # a periodic reference repeats every row once per period, with the same |f|: one
            # representative per distinct |f| value (a 1-D sort), then keys for the largest ones in
            # growing chunks until rows_per_round new rows are found (no pass over all candidates)
            _, first = np.unique(a[cand], return_index=True)
            reps = cand[first][::-1]  # largest |f| first
            n_here, pos, chunk = 0, 0, 4 * self.rows_per_round
            while n_here < self.rows_per_round and pos < reps.size:
                blk = reps[pos:pos + chunk]
                pos += chunk
                chunk *= 2
                for k, key in zip(blk, self._row_keys(i, blk)):
                    if key is None or key in seen:
                        continue
                    seen.add(key)
                    out.append(((i, int(k)), key))
                    n_here += 1
                    if n_here >= self.rows_per_round:
                        break
        return out

    def _add_selected(self, a_rows: np.ndarray, rows: _RowSet, level: float | None = None) -> int:
        """Add the rows of :meth:`_violated_rows`; returns how many."""
        new = self._violated_rows(a_rows, rows.seen, level)
        for row, key in new:
            rows.add(row, key)
        return len(new)

    def _assemble(self, P, q, scale, bound_rows, rows) -> QuadraticProgram:
        """The scaled QP of this round: bound rows, then force rows (within :attr:`row_budget`)."""
        nth = self.n_theta
        m = len(bound_rows) + len(rows)
        A = np.zeros((m, nth))
        lo = np.empty(m)
        hi = np.empty(m)
        for r, c in enumerate(bound_rows):
            A[r, c] = 1.0
            lo[r] = self.lower[c] / scale[c]
            hi[r] = self.upper[c] / scale[c]
        off = len(bound_rows)
        if len(rows):
            R = np.asarray(rows.rows, dtype=np.intp)  # (input, sample) per force row
            # row (i, k): Ψ_k on input i's columns, scaled: Ψ_k,c·scale_c/f_max,i (0 off input i)
            M = self._input_mask * (scale[None, :] / self.force_limit[:, None])  # type: ignore[index]  # force rows exist only with a force limit
            A[off:] = self.psi.values[R[:, 1]] * M[R[:, 0]]
            lo[off:] = -1.0
            hi[off:] = 1.0
        return QuadraticProgram(P=P, q=q, A=A, l=lo, u=hi, capacity=self.row_budget)

    def _active(self, qp, y, bound_rows, rows) -> tuple[ActiveConstraint, ...]:
        if qp.m == 0:
            return ()
        thr = 1e-9 * max(1.0, float(np.max(np.abs(y))))
        out = []
        for r, c in enumerate(bound_rows):
            if abs(y[r]) > thr:
                out.append(ActiveConstraint("bound", "upper" if y[r] > 0 else "lower", parameter=int(c),
                                            multiplier=float(y[r])))
        off = len(bound_rows)
        for r in np.flatnonzero(np.abs(y[off:]) > thr):  # type: ignore[assignment]  # r: a numpy index here, an int above
            i, k = rows.rows[r]
            out.append(ActiveConstraint("force", "upper" if y[off + r] > 0 else "lower", input=int(i),
                                        sample=int(k), multiplier=float(y[off + r])))
        return tuple(out)

    def _violation_text(self, theta: np.ndarray) -> str:
        parts = []
        if self.force_limit is not None:
            f = np.max(np.abs(self.psi.force(theta)), axis=0)
            for i in range(self.n_inputs):
                if f[i] > self.force_limit[i]:
                    parts.append(f"max |f_{i}| = {f[i]:.4g} N > force_limit {self.force_limit[i]:.4g} N")
        for c in np.flatnonzero(theta < self.lower):
            parts.append(f"{self.psi.names[c]} = {theta[c]:.4g} < lower bound {self.lower[c]:.4g}")
        for c in np.flatnonzero(theta > self.upper):
            parts.append(f"{self.psi.names[c]} = {theta[c]:.4g} > upper bound {self.upper[c]:.4g}")
        return "; ".join(parts)

    def _infeasibility_text(self) -> str:
        parts = []
        if self.force_limit is not None:
            parts.append(f"force_limit = {self.force_limit.tolist()} N")
        bnd = [f"{self.psi.names[c]} in [{self.lower[c]:.4g}, {self.upper[c]:.4g}]"
               for c in range(self.n_theta) if np.isfinite(self.lower[c]) or np.isfinite(self.upper[c])]
        if bnd:
            parts.append("theta_bounds: " + ", ".join(bnd))
        return ("infeasible constraints: no θ meets " + " together with ".join(parts) +
                " (the force limit is below what the reference needs with these bounds)")

    def _failed(self, status, solver, message, t_start, iterations=0, solve_time=0.0, rounds=1) -> TuningResult:
        return TuningResult(theta=None, cost=float("nan"), status=status, solver=solver, iterations=iterations,
                            solve_time=solve_time, total_time=time.perf_counter() - t_start,
                            constraint_rounds=rounds, max_force_violation=float("nan"),
                            kkt_residual=float("nan"), message=message)

