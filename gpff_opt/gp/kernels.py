"""Covariance functions k(ρ, ρ') for the GP over positions (paper Section III-B, eq. (6)).

Every kernel exposes its *free* hyperparameters as one vector ``theta`` in log space with
log-space ``bounds`` (shape ``(n_theta, 2)``), in the spirit of scikit-learn's kernels, and
composes with ``+`` and ``*``.  A hyperparameter is fixed with ``<name>_bounds="fixed"``; it
then keeps its value and does not appear in ``theta``.

Each kernel is evaluated in three ways, all from the same formulas:

* ``k(X, Y)`` / ``k.evaluate(X, Y, order)`` — numpy, with the analytic first and second
  derivatives ``∂K/∂θ_i`` and ``∂²K/∂θ_i∂θ_j`` with respect to the *log* hyperparameters
  (used by the callback-driven IPOPT path, the scipy fitter and the tests);
* ``k.casadi(X, Y, theta)`` — a CasADi SX expression, used to build the symbolic log marginal
  likelihood whose exact gradient and Hessian CasADi obtains by algorithmic differentiation;
* ``k.diag(X)`` — the prior variance ``k(ρ, ρ)``.

Positions are arrays ``X`` of shape ``(n,)`` (one position dimension) or ``(n, n_pos)``.
Stationary kernels can act on a subset of the position dimensions (``active_dims``), e.g. a
magnet-pitch ripple along one axis of a two-dimensional operating range.

Hyperparameter names
--------------------
A leaf's names are its parameter names (``"length_scale"``; ``"length_scale[0]"``,
``"length_scale[1]"`` for ARD length scales).  In a composite kernel the bare names are used
when they are unique in the whole tree; otherwise every name is prefixed with its path
(``"k1.k2.length_scale"``) as in scikit-learn.
"""

from __future__ import annotations

import copy
from typing import Any, Callable, Sequence

import numpy as np

from ..errors import InputError, InputTypeError, ShapeError
from .._validation import as_float_array, check_finite

__all__ = [
    "Kernel",
    "ConstantKernel",
    "SquaredExponential",
    "Matern12",
    "Matern32",
    "Matern52",
    "Periodic",
    "LocallyPeriodic",
    "Sum",
    "Product",
    "kernel_from_dict",
    "as_positions",
]

_DEFAULT_BOUNDS = (1e-5, 1e5)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
#: log-parametrised hyperparameters must lie in [LOG_RANGE[0], LOG_RANGE[1]] (natural units):
#: then ℓ², 1/ℓ², c, 1/σ² stay far from float64 overflow (1e±200) in the likelihood and its
#: derivatives, and the bounds cover any physically meaningful value.
LOG_RANGE = (1e-100, 1e100)
#: data values beyond this magnitude are refused: their squares (sums of squares) must stay finite
VALUE_LIMIT = 1e100
#: largest admissible ratio of the positions' span to the smallest length scale / period
SPAN_RATIO_LIMIT = 1e25


def _as_real_array(x: Any, name: str) -> np.ndarray:
    """``x`` as a float64 array; sparse, complex and non-numeric input refused with a reason."""
    if x is None:
        raise InputError(f"{name}: requires {name} to be passed, but the target {name} is None")
    if type(x).__module__.startswith("scipy.sparse"):
        raise InputTypeError(f"{name}: sparse input is not supported; pass a dense array (e.g. {name}.toarray())")
    try:
        arr = np.asarray(x)
        if arr.dtype.kind == "c":
            raise InputError(f"{name}: Complex data not supported (got dtype {arr.dtype}); pass real numbers")
        arr = np.asarray(arr, dtype=float)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputTypeError(f"{name}: expected an array of real numbers ({exc})") from exc
    return arr


def as_targets(y: Any, name: str = "y") -> np.ndarray:
    """Observations as a finite 1-D float array (a column vector (n, 1) is raveled with a
    scikit-learn-style ``DataConversionWarning``)."""
    arr = _as_real_array(y, name)
    if arr.ndim == 2 and arr.shape[1] == 1:
        from ._sklearn_compat import warn_column_y

        warn_column_y(arr.shape[0])
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ShapeError(f"{name}: expected a 1-D array of observations (one parameter), got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def as_positions(X: Any, name: str = "X", n_pos: int | None = None) -> np.ndarray:
    """Return positions as a finite float array of shape ``(n, n_pos)``.

    A 1-D input of length n is read as n positions in a one-dimensional operating range.
    """
    arr = _as_real_array(X, name)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ShapeError(f"{name}: expected positions of shape (n,) or (n, n_pos), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ShapeError(f"{name}: expected at least one position, got none (shape {arr.shape})")
    if arr.shape[1] == 0:
        raise ShapeError(
            f"{name}: 0 feature(s) (shape={arr.shape}) while a minimum of 1 is required "
            "(a position needs at least one dimension)"
        )
    if n_pos is not None and arr.shape[1] != n_pos:
        raise ShapeError(
            f"{name}: expected positions with {n_pos} dimension(s) (as in the training data), "
            f"got {arr.shape[1]}"
        )
    check_finite(arr, name)
    return arr


def check_value_range(values: np.ndarray, name: str, what: str = "value") -> None:
    """Refuse data whose magnitude exceeds :data:`VALUE_LIMIT` (sums of squares would overflow)."""
    m = float(np.max(np.abs(values))) if np.size(values) else 0.0
    if not m <= VALUE_LIMIT:
        raise InputError(
            f"{name}: |{what}| up to {m:.3g} is beyond the range the GP works in (≤ {VALUE_LIMIT:.0e}: the "
            "likelihood squares the data and would overflow float64); express it in other units"
        )


def check_log_range(b: np.ndarray, name: str) -> None:
    """Refuse natural-unit bounds outside :data:`LOG_RANGE` (see there for the reason)."""
    b = np.asarray(b, float)
    lo, hi = LOG_RANGE
    if np.any(b < lo) or np.any(b > hi):
        raise InputError(
            f"{name}: bounds {b.tolist()} reach outside [{lo:.0e}, {hi:.0e}]; beyond that range squares and "
            "inverses of the hyperparameter overflow float64 and the likelihood is flat (an optimizer stops "
            "'optimal' at a meaningless value); use bounds within the physically meaningful range"
        )


def check_position_range(kernel: "Kernel", X: np.ndarray) -> None:
    """Refuse positions whose span exceeds :data:`SPAN_RATIO_LIMIT` × the smallest admissible
    length scale or period of a leaf (the scaled distances would overflow in the derivatives)."""
    for leaf in kernel._leaves():
        dims = list(range(X.shape[1])) if leaf.active_dims is None else list(leaf.active_dims)
        if not leaf._position_params or max(dims) >= X.shape[1]:
            continue
        Xa = X[:, dims]
        with np.errstate(over="ignore", invalid="ignore"):
            d = Xa.max(0) - Xa.min(0)  # inf if the range itself overflows
            m = float(np.max(d))
            span = m * float(np.sqrt(np.sum((d / m) ** 2))) if 0 < m < np.inf else m  # no overflow in d²
        for p in leaf._position_params:
            b = leaf._bounds[p]
            low = float(np.min(leaf._values[p] if b is None else b[:, 0]))
            if span > SPAN_RATIO_LIMIT * low:
                raise InputError(
                    f"X: the positions span {span:.3g} (dims {dims}), {span / low:.2e} times the smallest admissible "
                    f"{p} {low:.3g} of {type(leaf).__name__}; beyond {SPAN_RATIO_LIMIT:.0e} the scaled distances "
                    f"overflow float64 in the likelihood's derivatives: rescale the positions or raise the lower "
                    f"bound of {p}_bounds"
                )


class _Backend:
    """Elementary functions for numpy arrays or CasADi SX expressions."""

    exp: Callable[..., Any]
    sin: Callable[..., Any]
    cos: Callable[..., Any]
    sqrt: Callable[..., Any]

    def __init__(self, casadi: bool):
        if casadi:
            import casadi as ca

            self.exp, self.sin, self.cos, self.sqrt = ca.exp, ca.sin, ca.cos, ca.sqrt
        else:
            self.exp, self.sin, self.cos, self.sqrt = np.exp, np.sin, np.cos, np.sqrt


_NP = _Backend(False)


def _check_bounds(name: str, value: np.ndarray, bounds: Any) -> np.ndarray | None:
    """Validate natural-unit bounds; return shape (n, 2) array or None for "fixed"."""
    if isinstance(bounds, str):
        if bounds != "fixed":
            raise InputError(f"{name}_bounds: expected a pair (low, high) or 'fixed', got {bounds!r}")
        return None
    b = as_float_array(bounds, f"{name}_bounds")
    n = value.shape[0]
    if b.shape == (2,):
        b = np.tile(b, (n, 1))
    if b.shape != (n, 2):
        raise ShapeError(f"{name}_bounds: expected shape (2,) or ({n}, 2), got {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise InputError(f"{name}_bounds: expected finite positive bounds (log-parametrised), got {b.tolist()}")
    check_log_range(b, f"{name}_bounds")
    if np.any(b[:, 0] >= b[:, 1]):
        raise InputError(
            f"{name}_bounds: expected low < high, got {b.tolist()} (use bounds='fixed' to fix a value)"
        )
    out_of = (value < b[:, 0]) | (value > b[:, 1])
    if np.any(out_of):
        raise InputError(
            f"{name}: initial value {value.tolist()} lies outside its bounds {b.tolist()}; "
            "the bounds must contain the initial value"
        )
    return b


def _check_value(name: str, value: Any, allow_vector: bool) -> np.ndarray:
    v = as_float_array(value, name)
    if v.ndim == 0:
        v = v.reshape(1)
    if v.ndim != 1 or v.size == 0 or (v.size > 1 and not allow_vector):
        raise ShapeError(
            f"{name}: expected a positive scalar{' or 1-D array' if allow_vector else ''}, got shape {v.shape}"
        )
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise InputError(f"{name}: expected finite values > 0, got {v.tolist()}")
    if np.any(v < LOG_RANGE[0]) or np.any(v > LOG_RANGE[1]):
        raise InputError(f"{name}: {v.tolist()} outside [{LOG_RANGE[0]:.0e}, {LOG_RANGE[1]:.0e}] (see LOG_RANGE)")
    return v.copy()


def _block_second(d2a, da, db, d2b, Ka, Kb):
    """Second derivatives of a product K = Ka * Kb (elementwise) from its factors."""
    pa, pb = da.shape[0], db.shape[0]
    out = np.empty((pa + pb, pa + pb) + Ka.shape)
    out[:pa, :pa] = d2a * Kb
    out[pa:, pa:] = d2b * Ka
    cross = da[:, None] * db[None, :]
    out[:pa, pa:] = cross
    out[pa:, :pa] = np.swapaxes(cross, 0, 1)
    return out


# ----------------------------------------------------------------------------------------------
# base class
# ----------------------------------------------------------------------------------------------
class Kernel:
    """Base class of covariance functions (leaves and sums/products of kernels).

    Notes
    -----
    Derivatives are taken with respect to the log of the free hyperparameters, the vector
    ``theta``; the public methods return ``dK[..., i] = ∂K/∂θ_i`` and
    ``d2K[..., i, j] = ∂²K/∂θ_i∂θ_j`` (scikit-learn's layout). Internally (``_eval``) the
    parameter axes come first — ``(p, n, m)`` and ``(p, p, n, m)`` — so that every ∂K/∂θ_i is
    a contiguous matrix for BLAS.
    """

    # -- structure (overridden) --------------------------------------------------------------
    def _leaves(self) -> list["_Leaf"]:
        raise NotImplementedError

    def _named_leaves(self, prefix: str) -> list[tuple[str, "_Leaf"]]:
        raise NotImplementedError

    # -- hyperparameter table ----------------------------------------------------------------
    def _table(self) -> list[tuple["_Leaf", str, int, bool, str]]:
        """(leaf, parameter, element, fixed, display name) for every hyperparameter element.

        The structure of a kernel never changes after construction, so the table is cached
        (``copy.deepcopy`` remaps the leaf references of the cache consistently)."""
        tab = self.__dict__.get("_tab")
        if tab is None:
            tab = self._build_table()
            self.__dict__["_tab"] = tab
            self.__dict__["_free_rows"] = [(leaf._values[p], e) for leaf, p, e, fixed, _ in tab if not fixed]
        return tab

    def _set_theta_unchecked(self, th: np.ndarray) -> None:
        """Fast internal theta setter (no validation; used in the likelihood's inner loop)."""
        if self.__dict__.get("_tab") is None:
            self._table()
        for (vals, e), t in zip(self.__dict__["_free_rows"], np.exp(th)):
            vals[e] = t

    def _build_table(self):
        named = self._named_leaves("")
        rows = []
        for path, leaf in named:
            for pname in leaf._order:
                n_el = leaf._values[pname].size
                for e in range(n_el):
                    bare = pname if n_el == 1 else f"{pname}[{e}]"
                    rows.append((leaf, pname, e, leaf._bounds[pname] is None, path, bare))
        bare_names = [r[5] for r in rows]
        unique = len(set(bare_names)) == len(bare_names)
        return [
            (leaf, pname, e, fixed, bare if unique else f"{path}{bare}")
            for (leaf, pname, e, fixed, path, bare) in rows
        ]

    @property
    def hyperparameter_names(self) -> list[str]:
        """Names of the free hyperparameters, in the order of ``theta``."""
        return [r[4] for r in self._table() if not r[3]]

    @property
    def all_hyperparameter_names(self) -> list[str]:
        """Names of all hyperparameters (free and fixed)."""
        return [r[4] for r in self._table()]

    @property
    def n_theta(self) -> int:
        """Number of free hyperparameters."""
        return sum(1 for r in self._table() if not r[3])

    @property
    def theta(self) -> np.ndarray:
        """Log of the free hyperparameters, shape ``(n_theta,)``."""
        return np.array(
            [np.log(leaf._values[p][e]) for leaf, p, e, fixed, _ in self._table() if not fixed],
            dtype=float,
        )

    @theta.setter
    def theta(self, theta: Any) -> None:
        th = as_float_array(theta, "theta").reshape(-1)
        rows = [r for r in self._table() if not r[3]]
        if th.size != len(rows):
            raise ShapeError(f"theta: expected {len(rows)} log hyperparameters, got {th.size}")
        check_finite(th, "theta")
        for (leaf, p, e, _, _), t in zip(rows, th):
            leaf._values[p][e] = float(np.exp(t))

    @property
    def bounds(self) -> np.ndarray:
        """Log-space bounds of the free hyperparameters, shape ``(n_theta, 2)``."""
        rows = [np.log(leaf._bounds[p][e])  # type: ignore[index]  # a free entry has bounds (None = fixed)
                for leaf, p, e, fixed, _ in self._table() if not fixed]
        return np.array(rows, dtype=float).reshape(-1, 2)

    def hyperparameters(self) -> dict[str, float]:
        """All hyperparameters (free and fixed) by name, in natural units.

        Returns
        -------
        dict of str to float
            Name (e.g. ``"k1__constant_value"``) → value.
        """
        return {name: float(leaf._values[p][e]) for leaf, p, e, _, name in self._table()}

    def clone_with_theta(self, theta: Any) -> "Kernel":
        """A deep copy of the kernel with the free log hyperparameters set to ``theta``.

        Parameters
        ----------
        theta : array_like, shape (n_theta,)
            Log-space values of the free hyperparameters, ordered as ``theta``.

        Returns
        -------
        Kernel
        """
        k = copy.deepcopy(self)
        k.theta = theta
        return k

    def period_indices(self) -> list[tuple[int, tuple[int, ...] | None]]:
        """Positions in ``theta`` of free *period* hyperparameters, with their active dims.

        Returns
        -------
        list of (int, tuple of int or None)
            Index into ``theta`` and the kernel's active dimensions (None: all).
        """
        out = []
        i = 0
        for leaf, p, e, fixed, _ in self._table():
            if fixed:
                continue
            if p == "period":
                out.append((i, leaf.active_dims))
            i += 1
        return out

    # -- evaluation --------------------------------------------------------------------------
    def evaluate(self, X: Any, Y: Any = None, order: int = 0):
        """Kernel matrix and its derivatives with respect to ``theta``.

        Parameters
        ----------
        X : array_like, shape (n,) or (n, n_pos)
        Y : array_like, shape (m,) or (m, n_pos), optional
            Defaults to ``X``.
        order : {0, 1, 2}
            Highest derivative to return.

        Returns
        -------
        K : ndarray, shape (n, m)
        dK : ndarray, shape (n, m, n_theta), or None if ``order < 1``
        d2K : ndarray, shape (n, m, n_theta, n_theta), or None if ``order < 2``
        """
        Xa = as_positions(X, "X")
        Ya = Xa if Y is None else as_positions(Y, "Y", n_pos=Xa.shape[1])
        D = Xa.T[:, :, None] - Ya.T[:, None, :]  # pairwise differences ρ_i − ρ'_j, (n_pos, n, m)
        K, dK, d2K = self._eval(D, order)
        dK = np.moveaxis(dK, 0, -1) if order >= 1 else None
        d2K = np.moveaxis(d2K, (0, 1), (2, 3)) if order >= 2 else None
        return K, dK, d2K

    def __call__(self, X: Any, Y: Any = None, eval_gradient: bool = False):
        """``K(X, Y)`` of shape ``(n, m)``; with ``eval_gradient`` also ``∂K/∂θ`` (n, m, n_theta).

        Parameters
        ----------
        X : array_like, shape (n,) or (n, n_pos)
            Positions (m).
        Y : array_like, shape (m,) or (m, n_pos), optional
            Defaults to ``X``.
        eval_gradient : bool
            Also return the derivatives with respect to the log hyperparameters.

        Returns
        -------
        K : ndarray, shape (n, m)
        dK : ndarray, shape (n, m, n_theta)
            Only with ``eval_gradient``.
        """
        K, dK, _ = self.evaluate(X, Y, order=1 if eval_gradient else 0)
        return (K, dK) if eval_gradient else K

    def diag(self, X: Any) -> np.ndarray:
        """Prior variances ``k(ρ_i, ρ_i)``, shape ``(n,)`` (all kernels here are stationary).

        Parameters
        ----------
        X : array_like, shape (n,) or (n, n_pos)
            Positions (m).

        Returns
        -------
        ndarray, shape (n,)
        """
        Xa = as_positions(X, "X")
        self._check_dims(Xa.shape[1])
        return np.full(Xa.shape[0], self._diag_value())

    def _eval(self, D: np.ndarray, order: int):
        raise NotImplementedError

    def _diag_value(self) -> float:
        raise NotImplementedError

    def _check_dims(self, n_pos: int) -> None:
        for leaf in self._leaves():
            leaf._check_dims(n_pos)

    # -- CasADi ------------------------------------------------------------------------------
    def casadi(self, X: Any, Y: Any = None, theta: Any = None):
        """CasADi SX expression of ``K(X, Y)`` as a function of the free log hyperparameters.

        Parameters
        ----------
        X : casadi.SX or array_like, shape (n, n_pos)
            Positions; may be symbolic (the likelihood passes them as NLP parameters).
        Y : casadi.SX or array_like, shape (m, n_pos), optional
            If omitted, the symmetric matrix ``K(X, X)`` is built from its strictly lower
            triangle and the (constant) prior variance on the diagonal, which halves the graph
            and keeps ``sqrt`` of a zero distance out of the derivatives.
        theta : casadi.SX or array_like, shape (n_theta,), optional
            Free log hyperparameters (defaults to the current ``theta``). Fixed hyperparameters
            enter as constants.

        Returns
        -------
        casadi.SX, shape (n, m)
        """
        import casadi as ca

        def to_sx(A, name):
            if isinstance(A, (ca.SX, ca.MX)):
                if isinstance(A, ca.MX):
                    raise InputTypeError(f"{name}: MX is not supported, pass SX or numbers")
                return A
            A = np.asarray(A, dtype=float)
            if A.ndim == 1:
                A = A[:, None]
            return ca.SX(ca.DM(A))

        Xs = to_sx(X, "X")
        n, d = Xs.shape
        self._check_dims(d)
        if theta is None:
            theta = self.theta
        th = theta if isinstance(theta, ca.SX) else ca.SX(ca.DM(np.asarray(theta, float).reshape(-1, 1)))
        if th.numel() != self.n_theta:
            raise ShapeError(f"theta: expected {self.n_theta} log hyperparameters, got {th.numel()}")
        bound = self._bind(th)
        cb = _Backend(True)
        if Y is None:
            # strictly lower triangle, column-major order (matches Sparsity.triplet ordering)
            I, J = [], []
            for j in range(n):
                for i in range(j + 1, n):
                    I.append(i)
                    J.append(j)
            diagv = self._cas_diag(bound, cb)
            if not I:
                return diagv * ca.SX.eye(n)
            D = [Xs[I, k] - Xs[J, k] for k in range(d)]
            v = self._cas_values(D, bound, cb)
            Ks = ca.SX(ca.Sparsity.triplet(n, n, I, J), v)
            return ca.densify(Ks + Ks.T + diagv * ca.SX.eye(n))
        Ys = to_sx(Y, "Y")
        m = Ys.shape[0]
        if Ys.shape[1] != d:
            raise ShapeError(f"Y: expected {d} position dimension(s), got {Ys.shape[1]}")
        I = [i for j in range(m) for i in range(n)]
        J = [j for j in range(m) for i in range(n)]
        D = [Xs[I, k] - Ys[J, k] for k in range(d)]
        v = self._cas_values(D, bound, cb)
        return ca.reshape(v, n, m)

    def _bind(self, th) -> dict[int, dict[str, list]]:
        """Map each leaf's parameters to log-value expressions (free → θ symbol, fixed → float)."""
        bound: dict[int, dict[str, list]] = {}
        i = 0
        for leaf, p, e, fixed, _ in self._table():
            entry = bound.setdefault(id(leaf), {}).setdefault(p, [])
            if fixed:
                entry.append(float(np.log(leaf._values[p][e])))
            else:
                entry.append(th[i])
                i += 1
        return bound

    def _cas_values(self, D, bound, cb):
        raise NotImplementedError

    def _cas_diag(self, bound, cb):
        raise NotImplementedError

    # -- structure and serialisation ---------------------------------------------------------
    def structure_key(self) -> tuple:
        """Hashable description of the kernel's structure (classes, dims, which are fixed and
        the values of fixed hyperparameters) — free values excluded. Used to cache CasADi NLPs.

        Returns
        -------
        tuple
        """
        raise NotImplementedError

    def to_dict(self) -> dict:
        """JSON-compatible description; ``kernel_from_dict`` restores it exactly.

        Returns
        -------
        dict
        """
        raise NotImplementedError

    # -- algebra -----------------------------------------------------------------------------
    def __add__(self, other):
        return Sum(self, _as_kernel(other))

    def __radd__(self, other):
        return Sum(_as_kernel(other), self)

    def __mul__(self, other):
        return Product(self, _as_kernel(other))

    def __rmul__(self, other):
        return Product(_as_kernel(other), self)


def _as_kernel(k) -> Kernel:
    if isinstance(k, Kernel):
        return k
    if isinstance(k, (int, float, np.floating, np.integer)) and not isinstance(k, bool):
        return ConstantKernel(float(k))
    raise InputTypeError(f"kernel arithmetic: expected a Kernel or a number, got {type(k).__name__}")


# ----------------------------------------------------------------------------------------------
# leaves
# ----------------------------------------------------------------------------------------------
class _Leaf(Kernel):
    _order: tuple[str, ...] = ()
    _vector_params: tuple[str, ...] = ()  # parameters that may be ARD vectors
    _position_params: tuple[str, ...] = ()  # parameters in position units (checked against the span)

    def __init__(self, active_dims: Sequence[int] | None = None, **params):
        self._values: dict[str, np.ndarray] = {}
        self._bounds: dict[str, np.ndarray | None] = {}
        for p in self._order:
            value, bnds = params[p], params[p + "_bounds"]
            v = _check_value(p, value, allow_vector=p in self._vector_params)
            self._values[p] = v
            self._bounds[p] = _check_bounds(p, v, bnds)
        if active_dims is not None:
            try:
                ad = tuple(int(a) for a in np.atleast_1d(active_dims))
            except (TypeError, ValueError) as exc:
                raise InputTypeError(f"active_dims: expected a sequence of ints, got {active_dims!r}") from exc
            if not ad or min(ad) < 0 or len(set(ad)) != len(ad):
                raise InputError(f"active_dims: expected distinct non-negative dimension indices, got {ad}")
            for p in self._vector_params:
                if self._values[p].size > 1 and self._values[p].size != len(ad):
                    raise ShapeError(
                        f"{p}: {self._values[p].size} ARD length scales given for {len(ad)} active dims"
                    )
            self.active_dims: tuple[int, ...] | None = ad
        else:
            self.active_dims = None

    def _leaves(self):
        return [self]

    def _named_leaves(self, prefix):
        return [(prefix, self)]

    def _check_dims(self, n_pos: int) -> None:
        if self.active_dims is not None and max(self.active_dims) >= n_pos:
            raise ShapeError(
                f"{type(self).__name__}: active_dims {self.active_dims} exceed the {n_pos} position dimension(s)"
            )
        n_act = n_pos if self.active_dims is None else len(self.active_dims)
        for p in self._vector_params:
            size = self._values[p].size
            if size > 1 and size != n_act:
                raise ShapeError(
                    f"{type(self).__name__}.{p}: {size} ARD length scales but the positions have "
                    f"{n_act} (active) dimension(s)"
                )

    def _active(self, D):
        """Select the active dims of numpy differences (d, n, m) or a CasADi list."""
        if self.active_dims is None:
            return D
        if isinstance(D, list):
            return [D[k] for k in self.active_dims]
        return D[list(self.active_dims)]

    def _fixed_mask(self) -> np.ndarray:
        """True for fixed elements, in the order of ``_eval_all``'s derivative axes (cached)."""
        m = self.__dict__.get("_fixed_mask_cache")
        if m is None:
            m = np.concatenate(
                [np.full(self._values[p].size, self._bounds[p] is None) for p in self._order]
            ) if self._order else np.zeros(0, bool)
            self.__dict__["_fixed_mask_cache"] = m
        return m

    def _eval(self, D, order):
        self._check_dims(D.shape[0])
        K, dK, d2K = self._eval_all(self._active(D), order)
        fixed = self._fixed_mask()
        if fixed.any():
            free = ~fixed
            if order >= 1:
                dK = dK[free]
            if order >= 2:
                d2K = d2K[free][:, free]
        return K, dK, d2K

    def _eval_all(self, D, order):
        """K and derivatives w.r.t. the logs of *all* this leaf's hyperparameter elements."""
        raise NotImplementedError

    def structure_key(self):
        """Hashable description of the kernel's structure: type, parameter sizes, which are fixed
        (with their values) and the active dimensions.

        Returns
        -------
        tuple
            Equal for kernels whose symbolic likelihood is the same function of ``theta`` (used to
            reuse a compiled CasADi solver).
        """
        params = tuple(
            (
                p,
                self._values[p].size,
                self._bounds[p] is None,
                tuple(self._values[p].tolist()) if self._bounds[p] is None else None,
            )
            for p in self._order
        )
        return (type(self).__name__, params, self.active_dims)

    def to_dict(self):
        """JSON-compatible description (type, values, bounds, active dimensions).

        Returns
        -------
        dict
            Read back by :func:`kernel_from_dict`.
        """
        return {
            "type": type(self).__name__,
            "params": {
                p: {
                    "value": self._values[p].tolist(),
                    "bounds": "fixed" if self._bounds[p] is None else self._bounds[p].tolist(),  # type: ignore[union-attr]
                }
                for p in self._order
            },
            "active_dims": None if self.active_dims is None else list(self.active_dims),
        }

    @classmethod
    def _from_dict(cls, d):
        kwargs = {}
        for p in cls._order:
            entry = d["params"][p]
            val = entry["value"]
            kwargs[p] = val[0] if (len(val) == 1 and p not in cls._vector_params) else np.asarray(val)
            b = entry["bounds"]
            kwargs[p + "_bounds"] = b if isinstance(b, str) else np.asarray(b)
        return cls(active_dims=d.get("active_dims"), **kwargs)

    def __repr__(self):
        parts = []
        for p in self._order:
            v = self._values[p]
            vs = f"{v[0]:.4g}" if v.size == 1 else "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
            parts.append(f"{p}={vs}{' (fixed)' if self._bounds[p] is None else ''}")
        if self.active_dims is not None:
            parts.append(f"active_dims={list(self.active_dims)}")
        return f"{type(self).__name__}({', '.join(parts)})"


class ConstantKernel(_Leaf):
    """Constant covariance ``k(ρ, ρ') = c`` — the signal variance when multiplied with a
    correlation kernel (``ConstantKernel(c) * SquaredExponential(ℓ)``).

    Parameters
    ----------
    constant_value : float
        ``c > 0`` (units of the GP output squared, i.e. of the normalised data if
        ``normalize_y``).
    constant_value_bounds : (float, float) or "fixed"
    """

    _order = ("constant_value",)

    def __init__(self, constant_value: float = 1.0, constant_value_bounds: Any = _DEFAULT_BOUNDS):
        super().__init__(None, constant_value=constant_value, constant_value_bounds=constant_value_bounds)

    def _check_dims(self, n_pos):
        pass

    def _eval_all(self, D, order):
        c = self._values["constant_value"][0]
        n, m = D.shape[1:]
        K = np.full((n, m), c)
        # ∂c/∂log c = c, ∂²c/∂(log c)² = c
        dK = K[None] if order >= 1 else None
        d2K = K[None, None] if order >= 2 else None
        return K, dK, d2K

    def _diag_value(self):
        return float(self._values["constant_value"][0])

    def _cas_values(self, D, bound, cb):
        import casadi as ca

        return cb.exp(bound[id(self)]["constant_value"][0]) * ca.SX.ones(D[0].shape[0], 1)

    def _cas_diag(self, bound, cb):
        return cb.exp(bound[id(self)]["constant_value"][0])

    @classmethod
    def _from_dict(cls, d):
        e = d["params"]["constant_value"]
        b = e["bounds"]
        return cls(e["value"][0], b if isinstance(b, str) else np.asarray(b))


class _LengthScaleKernel(_Leaf):
    """Stationary kernels of the scaled distance r² = Σ_k (ρ_k − ρ'_k)² / ℓ_k² (ARD if ℓ is a vector)."""

    _order = ("length_scale",)
    _vector_params = ("length_scale",)
    _position_params: tuple[str, ...] = ("length_scale",)

    def __init__(
        self,
        length_scale: float | Sequence[float] | np.ndarray = 1.0,
        length_scale_bounds: Any = _DEFAULT_BOUNDS,
        active_dims: Sequence[int] | None = None,
    ):
        super().__init__(active_dims, length_scale=length_scale, length_scale_bounds=length_scale_bounds)

    def _R(self, D):
        """Per-length-scale scaled squared distances R_q, shape (q, n, m); r² = Σ_q R_q."""
        ls = self._values["length_scale"]
        if ls.size == 1:
            return (np.sum(D * D, axis=0) / ls[0] ** 2)[None]
        return D * D / (ls**2)[:, None, None]

    def _cas_r2(self, D, bound, cb):
        lg = bound[id(self)]["length_scale"]
        D = self._active(D)
        if len(lg) == 1:
            s = 0
            for Dk in D:
                s = s + Dk**2
            return s * cb.exp(-2 * lg[0])
        s = 0
        for Dk, lk in zip(D, lg):
            s = s + Dk**2 * cb.exp(-2 * lk)
        return s

    def _diag_value(self):
        return 1.0

    def _cas_diag(self, bound, cb):
        return 1.0


class SquaredExponential(_LengthScaleKernel):
    """Squared exponential (RBF) kernel, the paper's choice (Section IV):
    ``k(ρ, ρ') = exp(−½ Σ_k (ρ_k − ρ'_k)² / ℓ_k²)``.

    Parameters
    ----------
    length_scale : float or array_like, shape (n_active,)
        ℓ > 0 in position units; a vector gives one length scale per (active) position
        dimension (ARD).
    length_scale_bounds : (float, float), array_like (n_active, 2) or "fixed"
    active_dims : sequence of int, optional
        Position dimensions the kernel acts on (default: all).
    """

    def _eval_all(self, D, order):
        R = self._R(D)
        K = np.exp(-0.5 * R.sum(0))
        dK = d2K = None
        if order >= 1:
            dK = K * R  # ∂K/∂log ℓ_q = K R_q
        if order >= 2:
            q = R.shape[0]
            d2K = K * R[:, None] * R[None, :]
            idx = np.arange(q)
            d2K[idx, idx] -= 2.0 * K * R  # − 2 K R_q δ_qs
        return K, dK, d2K

    def _cas_values(self, D, bound, cb):
        return cb.exp(-0.5 * self._cas_r2(D, bound, cb))


class Matern12(_LengthScaleKernel):
    """Matérn kernel with ν = 1/2 (exponential kernel): ``k = exp(−r)``, ``r² = Σ_k (ρ_k − ρ'_k)²/ℓ_k²``.

    Continuous but not mean-square differentiable (an Ornstein–Uhlenbeck process in 1-D):
    the roughest of the Matérn family. Parameters as for :class:`SquaredExponential`.
    """

    def _eval_all(self, D, order):
        R = self._R(D)
        r = np.sqrt(R.sum(0))
        K = np.exp(-r)
        dK = d2K = None
        rinv = np.divide(1.0, r, out=np.zeros_like(r), where=r > 0)  # R_q / r → 0 as r → 0
        if order >= 1:
            dK = K * rinv * R  # ∂r/∂log ℓ_q = −R_q / r  →  ∂K/∂log ℓ_q = K R_q / r
        if order >= 2:
            q = R.shape[0]
            # ∂/∂log ℓ_s (K R_q / r) = K R_q R_s (1/r² + 1/r³) − 2 K R_q δ_qs / r
            d2K = (K * (rinv**2 + rinv**3)) * R[:, None] * R[None, :]
            idx = np.arange(q)
            d2K[idx, idx] -= 2.0 * K * rinv * R
        return K, dK, d2K

    def _cas_values(self, D, bound, cb):
        return cb.exp(-cb.sqrt(self._cas_r2(D, bound, cb)))


class Matern32(_LengthScaleKernel):
    """Matérn kernel with ν = 3/2: ``k = (1 + √3 r) exp(−√3 r)``, ``r² = Σ_k (ρ_k − ρ'_k)²/ℓ_k²``.

    Once mean-square differentiable: rougher than the squared exponential. Parameters as for
    :class:`SquaredExponential`.
    """

    def _eval_all(self, D, order):
        R = self._R(D)
        r = np.sqrt(R.sum(0))
        e = np.exp(-np.sqrt(3.0) * r)
        K = (1.0 + np.sqrt(3.0) * r) * e
        dK = d2K = None
        if order >= 1:
            dK = 3.0 * e * R  # ∂K/∂log ℓ_q = 3 e R_q
        if order >= 2:
            q = R.shape[0]
            rinv = np.divide(1.0, r, out=np.zeros_like(r), where=r > 0)  # R_q R_s / r → 0 as r → 0
            d2K = (3.0 * np.sqrt(3.0)) * (e * rinv) * R[:, None] * R[None, :]
            idx = np.arange(q)
            d2K[idx, idx] -= 6.0 * e * R
        return K, dK, d2K

    def _cas_values(self, D, bound, cb):
        r = cb.sqrt(self._cas_r2(D, bound, cb))
        return (1.0 + np.sqrt(3.0) * r) * cb.exp(-np.sqrt(3.0) * r)


class Matern52(_LengthScaleKernel):
    """Matérn kernel with ν = 5/2: ``k = (1 + √5 r + 5r²/3) exp(−√5 r)``.

    Twice mean-square differentiable. Parameters as for :class:`SquaredExponential`.
    """

    def _eval_all(self, D, order):
        R = self._R(D)
        r2 = R.sum(0)
        r = np.sqrt(r2)
        e = np.exp(-np.sqrt(5.0) * r)
        K = (1.0 + np.sqrt(5.0) * r + (5.0 / 3.0) * r2) * e
        dK = d2K = None
        g = (5.0 / 3.0) * (1.0 + np.sqrt(5.0) * r) * e
        if order >= 1:
            dK = g * R  # ∂K/∂log ℓ_q = (5/3)(1 + √5 r) e R_q
        if order >= 2:
            q = R.shape[0]
            d2K = (25.0 / 3.0) * e * R[:, None] * R[None, :]
            idx = np.arange(q)
            d2K[idx, idx] -= 2.0 * g * R
        return K, dK, d2K

    def _cas_values(self, D, bound, cb):
        r2 = self._cas_r2(D, bound, cb)
        r = cb.sqrt(r2)
        return (1.0 + np.sqrt(5.0) * r + (5.0 / 3.0) * r2) * cb.exp(-np.sqrt(5.0) * r)


def _exp_minus_t(t, ti, tij, order):
    """K = exp(−t) and its derivatives from those of t: K_i = −K t_i, K_ij = K (t_i t_j − t_ij)."""
    K = np.exp(-t)
    dK = -K * ti if order >= 1 else None
    d2K = K * (ti[:, None] * ti[None, :] - tij) if order >= 2 else None
    return K, dK, d2K


class Periodic(_Leaf):
    """Periodic (exp-sine-squared) kernel ``k = exp(−2 sin²(π d / p) / ℓ²)``, d = ‖ρ − ρ'‖.

    Models a position-dependent effect that repeats with period ``p`` (e.g. the magnet pitch
    of a linear motor). The period has many local optima in the likelihood; the fitters start
    one or more starts from the spectrum of the data.

    Parameters
    ----------
    length_scale : float
        ℓ > 0 (dimensionless smoothness within one period).
    period : float
        p > 0 in position units.
    length_scale_bounds, period_bounds : (float, float) or "fixed"
    active_dims : sequence of int, optional
        d is the Euclidean distance over these dims (default: all).
    """

    _order: tuple[str, ...] = ("length_scale", "period")
    _position_params: tuple[str, ...] = ("period",)

    def __init__(
        self,
        length_scale: float = 1.0,
        period: float = 1.0,
        length_scale_bounds: Any = _DEFAULT_BOUNDS,
        period_bounds: Any = _DEFAULT_BOUNDS,
        active_dims: Sequence[int] | None = None,
    ):
        super().__init__(
            active_dims,
            length_scale=length_scale,
            length_scale_bounds=length_scale_bounds,
            period=period,
            period_bounds=period_bounds,
        )

    @staticmethod
    def _dist(D):
        return np.abs(D[0]) if D.shape[0] == 1 else np.sqrt(np.sum(D * D, axis=0))

    def _periodic_t(self, d, order):
        """t = 2 sin²(a)/ℓ², a = π d / p, and its log-derivatives w.r.t. (log ℓ, log p)."""
        ell = self._values["length_scale"][0]
        p = self._values["period"][0]
        a = np.pi * d / p
        s2 = np.sin(a) ** 2
        t = 2.0 * s2 / ell**2
        ti = tij = None
        if order >= 1:
            sin2a = np.sin(2 * a)
            t_u = -2.0 * t  # ∂t/∂log ℓ
            t_v = -(2.0 / ell**2) * a * sin2a  # ∂t/∂log p   (∂a/∂log p = −a)
            ti = np.stack([t_u, t_v], axis=0)
            if order >= 2:
                t_uu = 4.0 * t
                t_uv = -2.0 * t_v
                t_vv = (2.0 / ell**2) * (a * sin2a + 2.0 * a * a * np.cos(2 * a))
                tij = np.stack([np.stack([t_uu, t_uv], 0), np.stack([t_uv, t_vv], 0)], 0)
        return t, ti, tij

    def _eval_all(self, D, order):
        t, ti, tij = self._periodic_t(self._dist(D), order)
        return _exp_minus_t(t, ti, tij, order)

    def _cas_dist(self, D, cb):
        D = self._active(D)
        if len(D) == 1:
            return D[0]  # sin² is even: |d| not needed
        s = 0
        for Dk in D:
            s = s + Dk**2
        return cb.sqrt(s)

    def _cas_values(self, D, bound, cb):
        b = bound[id(self)]
        d = self._cas_dist(D, cb)
        return cb.exp(-2.0 * cb.sin(np.pi * d * cb.exp(-b["period"][0])) ** 2 * cb.exp(-2 * b["length_scale"][0]))

    def _diag_value(self):
        return 1.0

    def _cas_diag(self, bound, cb):
        return 1.0


class LocallyPeriodic(Periodic):
    """Locally periodic kernel: periodic × squared exponential,
    ``k = exp(−2 sin²(π d / p)/ℓ² − d²/(2 λ²))``.

    A ripple of period ``p`` (magnet pitch) whose shape changes slowly over the decay length
    ``λ`` (position units). Equal to ``Periodic(ℓ, p) * SquaredExponential(λ)`` with one
    fewer object; the period is a hyperparameter.

    Parameters
    ----------
    length_scale, period : float
        As for :class:`Periodic`.
    decay_length_scale : float
        λ > 0 in position units.
    length_scale_bounds, period_bounds, decay_length_scale_bounds : (float, float) or "fixed"
    active_dims : sequence of int, optional
    """

    _order = ("length_scale", "period", "decay_length_scale")
    _position_params = ("period", "decay_length_scale")

    def __init__(
        self,
        length_scale: float = 1.0,
        period: float = 1.0,
        decay_length_scale: float = 1.0,
        length_scale_bounds: Any = _DEFAULT_BOUNDS,
        period_bounds: Any = _DEFAULT_BOUNDS,
        decay_length_scale_bounds: Any = _DEFAULT_BOUNDS,
        active_dims: Sequence[int] | None = None,
    ):
        _Leaf.__init__(
            self,
            active_dims,
            length_scale=length_scale,
            length_scale_bounds=length_scale_bounds,
            period=period,
            period_bounds=period_bounds,
            decay_length_scale=decay_length_scale,
            decay_length_scale_bounds=decay_length_scale_bounds,
        )

    def _eval_all(self, D, order):
        d = self._dist(D)
        tp, tpi, tpij = self._periodic_t(d, order)
        lam = self._values["decay_length_scale"][0]
        ts = 0.5 * d * d / lam**2
        t = tp + ts
        ti = tij = None
        if order >= 1:
            ti = np.concatenate([tpi, (-2.0 * ts)[None]], axis=0)  # ∂t_s/∂log λ = −2 t_s
        if order >= 2:
            tij = np.zeros((3, 3) + d.shape)
            tij[:2, :2] = tpij
            tij[2, 2] = 4.0 * ts
        return _exp_minus_t(t, ti, tij, order)

    def _cas_values(self, D, bound, cb):
        b = bound[id(self)]
        d = self._cas_dist(D, cb)
        tp = 2.0 * cb.sin(np.pi * d * cb.exp(-b["period"][0])) ** 2 * cb.exp(-2 * b["length_scale"][0])
        ts = 0.5 * d**2 * cb.exp(-2 * b["decay_length_scale"][0])
        return cb.exp(-(tp + ts))


# ----------------------------------------------------------------------------------------------
# composites
# ----------------------------------------------------------------------------------------------
class _Binary(Kernel):
    _symbol = "?"

    def __init__(self, k1: Kernel, k2: Kernel):
        if not isinstance(k1, Kernel) or not isinstance(k2, Kernel):
            raise InputTypeError(f"{type(self).__name__}: expected two Kernel objects")
        # deep copies: a leaf object appears at most once in a tree (theta bookkeeping)
        self.k1 = copy.deepcopy(k1)
        self.k2 = copy.deepcopy(k2)

    def _leaves(self):
        return self.k1._leaves() + self.k2._leaves()

    def _named_leaves(self, prefix):
        return self.k1._named_leaves(prefix + "k1.") + self.k2._named_leaves(prefix + "k2.")

    def structure_key(self):
        return (type(self).__name__, self.k1.structure_key(), self.k2.structure_key())

    def to_dict(self):
        return {"type": type(self).__name__, "k1": self.k1.to_dict(), "k2": self.k2.to_dict()}

    def __repr__(self):
        def wrap(k):
            return f"({k!r})" if isinstance(k, _Binary) and type(k) is not type(self) else repr(k)

        return f"{wrap(self.k1)} {self._symbol} {wrap(self.k2)}"


class Sum(_Binary):
    """``k(ρ, ρ') = k1(ρ, ρ') + k2(ρ, ρ')`` (``k1 + k2``)."""

    _symbol = "+"

    def _eval(self, D, order):
        K1, d1, h1 = self.k1._eval(D, order)
        K2, d2, h2 = self.k2._eval(D, order)
        K = K1 + K2
        dK = d2K = None
        if order >= 1:
            dK = np.concatenate([d1, d2], axis=0)
        if order >= 2:
            p1, p2 = d1.shape[0], d2.shape[0]
            d2K = np.zeros((p1 + p2, p1 + p2) + K.shape)
            d2K[:p1, :p1] = h1
            d2K[p1:, p1:] = h2
        return K, dK, d2K

    def _diag_value(self):
        return self.k1._diag_value() + self.k2._diag_value()

    def _cas_values(self, D, bound, cb):
        return self.k1._cas_values(D, bound, cb) + self.k2._cas_values(D, bound, cb)

    def _cas_diag(self, bound, cb):
        return self.k1._cas_diag(bound, cb) + self.k2._cas_diag(bound, cb)


class Product(_Binary):
    """``k(ρ, ρ') = k1(ρ, ρ') · k2(ρ, ρ')`` (``k1 * k2``)."""

    _symbol = "*"

    def _eval(self, D, order):
        K1, d1, h1 = self.k1._eval(D, order)
        K2, d2, h2 = self.k2._eval(D, order)
        K = K1 * K2
        dK = d2K = None
        if order >= 1:
            dK = np.concatenate([d1 * K2, K1 * d2], axis=0)
        if order >= 2:
            d2K = _block_second(h1, d1, d2, h2, K1, K2)
        return K, dK, d2K

    def _diag_value(self):
        return self.k1._diag_value() * self.k2._diag_value()

    def _cas_values(self, D, bound, cb):
        return self.k1._cas_values(D, bound, cb) * self.k2._cas_values(D, bound, cb)

    def _cas_diag(self, bound, cb):
        return self.k1._cas_diag(bound, cb) * self.k2._cas_diag(bound, cb)


_LEAF_TYPES: dict[str, type[_Leaf]] = {
    c.__name__: c for c in (ConstantKernel, SquaredExponential, Matern12, Matern32, Matern52, Periodic, LocallyPeriodic)
}


def kernel_from_dict(d: dict) -> Kernel:
    """Rebuild a kernel from :meth:`Kernel.to_dict` output (values restored bit-for-bit).

    Parameters
    ----------
    d : dict
        As written by :meth:`Kernel.to_dict`.

    Returns
    -------
    Kernel
        With the stored hyperparameters bit for bit.
    """
    if not isinstance(d, dict) or "type" not in d:
        raise InputTypeError("kernel_from_dict: expected a dict with a 'type' entry")
    t = d["type"]
    if t in ("Sum", "Product"):
        cls = Sum if t == "Sum" else Product
        k = cls.__new__(cls)
        k.k1 = kernel_from_dict(d["k1"])
        k.k2 = kernel_from_dict(d["k2"])
        return k
    if t not in _LEAF_TYPES:
        raise InputError(f"kernel_from_dict: unknown kernel type {t!r}; known: {sorted(_LEAF_TYPES)}")
    k = _LEAF_TYPES[t]._from_dict(d)
    # restore the exact stored floats (constructor already does, this guards list→array copies)
    for p in k._order:
        k._values[p] = np.asarray(d["params"][p]["value"], dtype=float).copy()
    return k
