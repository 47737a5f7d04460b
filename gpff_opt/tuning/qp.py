"""The small dense QP every tuning solver receives, its KKT check, and an active-set polish.

The ILCBF update (11) has only nθ unknowns; :class:`~gpff_opt.tuning.ilcbf.ILCBFProblem` turns
criterion (9) into

    minimise ½ xᵀ P x + qᵀ x   subject to   l ≤ A x ≤ u,

with x the *scaled* parameters (P has unit diagonal) and the rows of A the θ bounds and the
force-limit rows of the current constraint-generation round (a few dozen at most). Solvers
see only this object (OSQP's problem form), never an N-length variable.

Solvers are not trusted blindly: :func:`kkt_residuals` measures stationarity, primal
feasibility and complementarity at the returned point, and :func:`polish_active_set` turns a
solver's approximate answer into the exact solution of its active set (the equality-
constrained KKT system, solved with a Cholesky factor of P), verifying the multipliers' signs
— the same idea as OSQP's own polishing, but independent of the solver and checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, ShapeError

__all__ = ["QuadraticProgram", "KKTResiduals", "kkt_residuals", "polish_active_set", "is_feasible"]


@dataclass(frozen=True)
class QuadraticProgram:
    """minimise ½xᵀPx + qᵀx subject to l ≤ Ax ≤ u (dense, small).

    Attributes
    ----------
    P : ndarray, shape (n, n)
        Symmetric positive (semi-)definite Hessian.
    q : ndarray, shape (n,)
    A : ndarray, shape (m, n)
        Constraint rows (m may be 0).
    l, u : ndarray, shape (m,)
        Lower and upper bounds; ±inf for a missing side.
    capacity : int
        Row budget of the sequence of QPs this one belongs to (0: none): an adapter that
        compiles or allocates per number of rows pads to ``max(capacity, m)`` rows so that the
        rows of later constraint-generation rounds fit without a rebuild.
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    capacity: int = 0

    def __post_init__(self) -> None:
        n = self.q.shape[0]
        if self.P.shape != (n, n):
            raise ShapeError(f"P: expected shape ({n}, {n}), got {self.P.shape}")
        if self.A.ndim != 2 or self.A.shape[1] != n:
            raise ShapeError(f"A: expected shape (m, {n}), got {self.A.shape}")
        m = self.A.shape[0]
        if self.l.shape != (m,) or self.u.shape != (m,):
            raise ShapeError(f"l, u: expected shape ({m},), got {self.l.shape} and {self.u.shape}")
        if np.any(self.l > self.u):
            i = int(np.argmax(self.l > self.u))
            raise InputError(f"l, u: row {i} has lower bound {self.l[i]} above upper bound {self.u[i]}")

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def m(self) -> int:
        return self.A.shape[0]

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.P @ x + self.q @ x)


@dataclass(frozen=True)
class KKTResiduals:
    """Scaled KKT residuals; ``worst`` is the largest of the four.

    stationarity ‖Px + q + Aᵀy‖∞/(1 + ‖q‖∞); primal max(Ax − u, l − Ax, 0); dual: the largest
    multiplier pushing on a missing (infinite) side; complementarity max |y_i|·gap_i over the
    finite sides.
    """

    stationarity: float
    primal: float
    complementarity: float
    dual: float = 0.0

    @property
    def worst(self) -> float:
        return max(self.stationarity, self.primal, self.complementarity, self.dual)


def kkt_residuals(qp: QuadraticProgram, x: np.ndarray, y: np.ndarray) -> KKTResiduals:
    """KKT residuals of (x, y) in OSQP's sign convention.

    stationarity ‖Px + q + Aᵀy‖∞ relative to 1 + ‖q‖∞; primal infeasibility
    max(Ax − u, l − Ax, 0); complementarity: a positive multiplier on a row whose upper bound is
    not attained (or a negative one on a row whose lower bound is not attained), measured as
    |y_i|·gap_i; dual infeasibility: a multiplier on a missing side (y_i > 0 with u_i = +inf or
    y_i < 0 with l_i = −inf).
    """
    ax = qp.A @ x if qp.m else np.zeros(0)
    stat = np.max(np.abs(qp.P @ x + qp.q + (qp.A.T @ y if qp.m else 0.0)), initial=0.0)
    stat /= 1.0 + np.max(np.abs(qp.q), initial=0.0)
    if not qp.m:
        return KKTResiduals(float(stat), 0.0, 0.0)
    primal = float(np.max(np.maximum(ax - qp.u, qp.l - ax), initial=0.0))
    primal = max(primal, 0.0)
    pos, neg = y > 0, y < 0
    fu, fl = np.isfinite(qp.u), np.isfinite(qp.l)
    gap_u = np.where(fu, qp.u - ax, 0.0)
    gap_l = np.where(fl, ax - qp.l, 0.0)
    cu = np.where(pos & fu, y * np.abs(gap_u), 0.0)
    cl = np.where(neg & fl, -y * np.abs(gap_l), 0.0)
    comp = float(max(np.max(cu, initial=0.0), np.max(cl, initial=0.0)))
    dual = float(max(np.max(np.where(pos & ~fu, y, 0.0), initial=0.0),
                     np.max(np.where(neg & ~fl, -y, 0.0), initial=0.0)))
    return KKTResiduals(float(stat), primal, comp, dual)


def _feasible_start(qp: QuadraticProgram, x: np.ndarray) -> np.ndarray | None:
    """A feasible point close to ``x``: ``x`` itself, or the furthest point towards it from a
    feasible anchor (the box projection of 0, else a phase-1 LP solution)."""
    ax = qp.A @ x
    if np.all(ax <= qp.u) and np.all(ax >= qp.l):
        return x.copy()
    anchor = np.zeros(qp.n)
    a0 = qp.A @ anchor
    if not (np.all(a0 <= qp.u) and np.all(a0 >= qp.l)):
        from scipy.optimize import linprog

        fu, fl = np.isfinite(qp.u), np.isfinite(qp.l)
        A_ub = np.vstack([qp.A[fu], -qp.A[fl]])
        b_ub = np.concatenate([qp.u[fu], -qp.l[fl]])
        res = linprog(np.zeros(qp.n), A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * qp.n, method="highs")
        if res.status != 0:
            return None
        anchor = np.asarray(res.x, dtype=float)
        a0 = qp.A @ anchor
        a0 = np.clip(a0, qp.l, qp.u)
    d = ax - a0
    with np.errstate(divide="ignore", invalid="ignore"):
        tu = np.where(d > 0, (qp.u - a0) / d, np.inf)
        tl = np.where(d < 0, (qp.l - a0) / d, np.inf)
    t = float(min(1.0, np.min(tu, initial=np.inf), np.min(tl, initial=np.inf)))
    t = max(t, 0.0)
    return anchor + t * (x - anchor)


def is_feasible(qp: QuadraticProgram) -> bool:
    """True when some x satisfies l ≤ Ax ≤ u (a phase-1 LP, scipy's HiGHS) — the solver-independent
    check behind an ``infeasible`` report when a solver stops without detecting it itself."""
    return qp.m == 0 or _feasible_start(qp, np.zeros(qp.n)) is not None


def _independent(Aw: np.ndarray, a: np.ndarray, tol: float = 1e-9) -> bool:
    """True when row ``a`` is not (numerically) in the span of the rows of ``Aw``."""
    coef, *_ = np.linalg.lstsq(Aw.T, a, rcond=None)
    return float(np.linalg.norm(Aw.T @ coef - a)) > tol * max(1.0, float(np.linalg.norm(a)))


def _near_twins_removed(qp: QuadraticProgram, x: np.ndarray, cos_tol: float = 1e-8) -> np.ndarray:
    """Indices of rows to keep: of rows whose directions agree to ``cos_tol`` (and have the same
    bounds), only the one most binding at ``x`` is kept."""
    A = qp.A
    nrm = np.linalg.norm(A, axis=1)
    U = A / np.where(nrm > 0, nrm, 1.0)[:, None]
    slack = np.minimum(qp.u - A @ x, A @ x - qp.l)
    order = np.argsort(slack)  # most binding first
    keep: list[int] = []
    for i in order:
        twin = False
        for j in keep:
            if (abs(U[i] @ U[j]) >= 1.0 - cos_tol and np.isclose(qp.u[i], qp.u[j]) and np.isclose(qp.l[i], qp.l[j])):
                twin = True
                break
        if not twin:
            keep.append(int(i))
    return np.array(sorted(keep), dtype=int)


def polish_active_set(
    qp: QuadraticProgram,
    x: np.ndarray,
    y: np.ndarray | None = None,
    tol: float = 1e-9,
    max_iter: int | None = None,
) -> tuple[np.ndarray, np.ndarray, bool, int]:
    """Refine a solver's answer to the exact, verified optimum of the QP.

    Runs :func:`_polish_core`; when that fails on a degenerate vertex (many near-twin force
    rows active at once — adjacent extrema of a periodic reference), it is repeated with only
    the most binding row of every group of near-twins, and the result is verified against
    *all* rows.
    """
    xs, ys, ok, it = _polish_core(qp, x, y, tol, max_iter)
    if ok or qp.m < 2:
        return xs, ys, ok, it
    keep = _near_twins_removed(qp, np.asarray(x, dtype=float))
    if keep.size == qp.m:
        return xs, ys, ok, it
    sub = QuadraticProgram(qp.P, qp.q, qp.A[keep], qp.l[keep], qp.u[keep])
    xr, yr, ok_r, it_r = _polish_core(sub, x, None if y is None else np.asarray(y)[keep], tol, max_iter)
    if not ok_r:
        return xs, ys, False, it + it_r
    y_full = np.zeros(qp.m)
    y_full[keep] = yr
    ok_full = kkt_residuals(qp, xr, y_full).worst <= 10 * tol
    return (xr, y_full, True, it + it_r) if ok_full else (xs, ys, False, it + it_r)


def _polish_core(
    qp: QuadraticProgram,
    x: np.ndarray,
    y: np.ndarray | None = None,
    tol: float = 1e-9,
    max_iter: int | None = None,
) -> tuple[np.ndarray, np.ndarray, bool, int]:
    """Refine a solver's answer to the exact, verified optimum of the QP.

    A primal active-set method (Nocedal & Wright, *Numerical Optimization*, Alg. 16.3) started
    from the solver's point (moved to the feasible set if it is slightly outside): each step
    solves the equality-constrained QP on the working set; a blocking row is added, a row with a
    wrong-signed multiplier is dropped. The working set stays linearly independent by
    construction (a blocking row has aᵀp ≠ 0 while working rows have aᵀp = 0), so the
    near-duplicate force rows of periodic references do no harm. From a solver's near-optimal
    point it typically takes one or two steps.

    Parameters
    ----------
    qp : QuadraticProgram
        Needs P ≻ 0 (the ILCBF Hessian is, when W_e ≻ 0 and Φ has full column rank).
    x : ndarray, shape (n,)
        The solver's answer.
    y : ndarray, optional
        The solver's multipliers: the rows they name start the working set (a hint — the result
        is verified either way; from an exact solver's answer the method then takes one step).
    tol : float
        Tolerance on the step, the multipliers' signs and feasibility (scaled problem).

    Returns
    -------
    x, y : ndarray
        Polished point and multipliers (y in OSQP's sign convention).
    ok : bool
        True when the KKT conditions were verified at the returned point.
    n_iter : int
    """
    n, m = qp.n, qp.m
    if max_iter is None:
        max_iter = 10 * (n + m) + 20
    x0 = _feasible_start(qp, np.asarray(x, dtype=float))
    if x0 is None:
        return x, (np.zeros(m) if y is None else y), False, 0
    xk = x0
    ax = qp.A @ xk
    # working set: (row, side) with side +1 upper, −1 lower; start from the rows the solver's
    # multipliers name (largest first, on the side of their sign, if within 1e-6 of that bound —
    # the step below closes the gap), then the rows active at xk (within 1e-12)
    work: list[tuple[int, int]] = []
    span = 1.0 + np.abs(ax)
    cand: list[tuple[int, int]] = []
    yv = None if y is None else np.asarray(y, dtype=float)
    if yv is not None and yv.shape == (m,) and np.all(np.isfinite(yv)) and np.any(yv != 0):
        thr = 1e-9 * float(np.max(np.abs(yv)))
        for i in np.argsort(-np.abs(yv)):
            if abs(yv[i]) <= thr:
                break
            side = 1 if yv[i] > 0 else -1
            bound = qp.u[i] if side > 0 else qp.l[i]
            if np.isfinite(bound) and abs(bound - ax[i]) <= 1e-6 * span[i]:
                cand.append((int(i), side))
    for i in np.argsort(np.minimum(np.abs(qp.u - ax), np.abs(ax - qp.l))):
        side = 1 if abs(qp.u[i] - ax[i]) <= abs(ax[i] - qp.l[i]) else -1
        gap = abs((qp.u[i] if side > 0 else qp.l[i]) - ax[i])
        if gap > 1e-12 * span[i]:
            break
        cand.append((int(i), side))
    # independence by incremental Gram–Schmidt on the working rows (Q orthonormal, O(n²) per row)
    Q = np.zeros((0, n))
    amax = 0.0
    in_work: set[int] = set()
    for i, side in cand:
        if len(work) >= n:
            break
        if i in in_work:
            continue
        a = qp.A[i]
        amax = max(amax, float(np.max(np.abs(a), initial=0.0)))
        r = a - Q.T @ (Q @ a)
        r = r - Q.T @ (Q @ r)  # re-orthogonalise once
        nr = float(np.linalg.norm(r))
        if nr > 1e-10 * max(1.0, amax):
            work.append((i, side))
            in_work.add(i)
            Q = np.vstack([Q, r / nr])
    for it in range(1, max_iter + 1):
        g = qp.P @ xk + qp.q
        k = len(work)
        Aw = qp.A[[i for i, _ in work]] if k else np.zeros((0, n))
        K = np.zeros((n + k, n + k))
        K[:n, :n] = qp.P
        K[:n, n:] = Aw.T
        K[n:, :n] = Aw
        # the step also closes the working rows' gaps (rows taken as active within 1e-12 of their
        # bound): the polished point lies on its active rows exactly, not 1e-12 beside them
        bw = np.array([qp.u[i] if side > 0 else qp.l[i] for i, side in work])
        rhs = np.concatenate([-g, bw - Aw @ xk if k else np.zeros(0)])
        try:
            sol = np.linalg.solve(K, rhs)
            if not np.all(np.isfinite(sol)) or np.linalg.norm(K @ sol - rhs) > 1e-10 * (1 + np.linalg.norm(rhs)):
                raise np.linalg.LinAlgError("ill-conditioned working set")
        except np.linalg.LinAlgError:
            # nearly dependent working rows (near-twin force rows): the minimum-norm solution
            sol = np.linalg.lstsq(K, rhs, rcond=1e-12)[0]
        p, lam = sol[:n], sol[n:]
        if np.max(np.abs(p), initial=0.0) <= tol * max(1.0, np.max(np.abs(xk))):
            # multipliers: Px + q + Σ y_i a_i = 0 with y_i = lam_i (the system above uses +Aᵀλ)
            signed = np.array([lam[j] * side for j, (_, side) in enumerate(work)])
            if k == 0 or np.min(signed) >= -tol:
                yk = np.zeros(m)
                for j, (i, _) in enumerate(work):
                    yk[i] = lam[j]
                xk = xk + p
                ok = kkt_residuals(qp, xk, yk).worst <= 10 * tol
                return xk, yk, ok, it
            work.pop(int(np.argmin(signed)))
            continue
        ap = qp.A @ p
        ax = qp.A @ xk
        work_rows = np.zeros(m, bool)
        work_rows[[i for i, _ in work]] = True
        with np.errstate(divide="ignore", invalid="ignore"):
            tu = np.where((ap > 0) & ~work_rows, (qp.u - ax) / ap, np.inf)
            tl = np.where((ap < 0) & ~work_rows, (qp.l - ax) / ap, np.inf)
        tu = np.maximum(tu, 0.0)
        tl = np.maximum(tl, 0.0)
        iu, il = int(np.argmin(tu)) if m else 0, int(np.argmin(tl)) if m else 0
        t_block = min(tu[iu] if m else np.inf, tl[il] if m else np.inf)
        if t_block >= 1.0:
            xk = xk + p
        else:
            xk = xk + t_block * p
            new = (iu, 1) if (m and tu[iu] <= tl[il]) else (il, -1)
            if k and not _independent(Aw, qp.A[new[0]]):
                # the blocking row is (numerically) a combination of working rows — a near-twin of
                # one of them: swap it in for the working row it is most aligned with
                a = qp.A[new[0]]
                cos = np.abs(Aw @ a) / (np.linalg.norm(Aw, axis=1) * np.linalg.norm(a) + 1e-300)
                work.pop(int(np.argmax(cos)))
            work.append(new)
    return x, (np.zeros(m) if y is None else y), False, max_iter


def solve_ldp(qp: QuadraticProgram, L_inv: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Solve ``qp`` exactly as a least-distance problem by non-negative least squares.

    With P = LLᵀ and z = Lᵀx + L⁻¹q the QP becomes min ½‖z‖² s.t. Gz ≥ h (one row per finite side
    of l ≤ Ax ≤ u), which Lawson & Hanson (*Solving Least Squares Problems*, 1974, ch. 23) solve
    by one NNLS problem min ‖Eμ − f‖, μ ≥ 0, with E = [Gᵀ; hᵀ] and f = (0, …, 0, 1): with the
    residual ρ = Eμ − f, z = −ρ_{1:n}/ρ_{n+1} and the multipliers are μ/(−ρ_{n+1}); ρ = 0
    means the rows are infeasible. scipy's NNLS is a compiled active-set method, so this is the
    library's fast exact QP for the small ILCBF problem (a few rows active among dozens).

    Parameters
    ----------
    qp : QuadraticProgram
        P ≻ 0.
    L_inv : ndarray, shape (n, n)
        Inverse of the lower Cholesky factor L of ``qp.P`` (formed once per problem: the products
        with it are plain matrix products, no LAPACK call per QP).

    Returns
    -------
    x : ndarray, shape (n,)
    y : ndarray, shape (m,)
        Multipliers in OSQP's sign convention (y > 0: upper side active).
    ok : bool
        False when the rows are infeasible or NNLS failed (then x is the unconstrained minimiser).
    """
    from scipy.optimize import nnls

    n, m = qp.n, qp.m
    w = L_inv @ qp.q  # L⁻¹q
    x_unc = -(L_inv.T @ w)
    if m == 0:
        return x_unc, np.zeros(0), True
    iu = np.flatnonzero(np.isfinite(qp.u))
    il = np.flatnonzero(np.isfinite(qp.l))
    C = np.vstack([qp.A[iu], -qp.A[il]])  # Cx ≤ d
    d = np.concatenate([qp.u[iu], -qp.l[il]])
    if C.shape[0] == 0:
        return x_unc, np.zeros(m), True
    B = C @ L_inv.T  # C L⁻ᵀ: Cx ≤ d ⟺ Bz ≤ d + Bw
    E = -np.vstack([B.T, (d + B @ w)[None, :]])  # [Gᵀ; hᵀ] with G = −B, h = −(d + Bw)
    f = np.zeros(n + 1)
    f[n] = 1.0
    try:
        mu, _ = nnls(E, f, maxiter=50 * (n + 1 + C.shape[0]))
    except RuntimeError:
        return x_unc, np.zeros(m), False
    rho = E @ mu - f
    denom = -rho[n]  # 1 − hᵀμ: > 0 when the rows are feasible
    if not denom > 1e-12:
        return x_unc, np.zeros(m), False
    z = rho[:n] / denom  # = −ρ_{1:n}/ρ_{n+1}
    x = L_inv.T @ (z - w)
    lam = mu / denom
    y = np.zeros(m)
    y[iu] += lam[:iu.size]
    y[il] -= lam[iu.size:]
    return x, y, True
