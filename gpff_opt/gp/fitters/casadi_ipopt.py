"""CasADi + IPOPT fitter: maximise the log marginal likelihood with an interior-point method.

Two ways to give IPOPT exact derivatives, chosen by the number of distinct positions l:

``"sx"`` (l ≤ ``sx_max_positions``, default 16)
    The negative LML is an SX expression (kernel matrix, CasADi's ``chol`` on SX, forward
    substitution); CasADi derives the exact gradient and Hessian by algorithmic
    differentiation. The data (positions, per-position means and counts, scatter, fixed mean
    values, fixed noise) are NLP *parameters*, so the solver is built once per (kernel
    structure, l, n_pos) and re-solved when only the data change (module-level LRU cache).
    The graph grows as l³: the Hessian function has 15 k nodes at l = 10, 86 k at l = 20 and
    570 k at l = 40 (build ≈ 0.05 s, 0.1 s, 0.4 s; ≈ 14 s / 1 GB at l = 100), hence the limit.
``"callback"`` (larger l)
    ``nlpsol`` on ``casadi.Callback`` objects that evaluate, in numpy, the negative LML, its
    analytic gradient and its analytic exact Hessian
    (:meth:`~gpff_opt.gp.likelihood.LMLProblem.evaluate`, from ∂K/∂θ and ∂²K/∂θ∂θ; one
    Cholesky factorisation per point shared by the three). Gradient and Hessian are handed
    to ``nlpsol`` directly (options ``grad_f`` and ``hess_lag``), so IPOPT makes about three
    Python calls per iteration. The solver is built once per number of hyperparameters and
    the problem (data) is swapped in before each solve. Above
    ``exact_hessian_max_positions`` (default 250) IPOPT's L-BFGS approximation
    (``hessian_approximation="limited-memory"``) replaces the exact Hessian, whose p extra
    l³ products then cost more than the iterations they save.

IPOPT is silent (``print_level 0``, ``sb yes``, ``print_time False``, CasADi evaluation
warnings off). ``accept_after_max_steps = 4`` stops the backtracking line search from
spending ~30 evaluations per iteration where the LML changes below its round-off (near the
optimum, after a barrier update). Its ``return_status`` is mapped into the shared vocabulary
(:data:`STATUS_MAP`); unknown codes are failures. A missing linear solver (e.g.
``linear_solver="ma57"`` without HSL) returns ``Invalid_Option`` without raising — reported
as ``failed``. After a successful start, hyperparameters that the interior-point method left
just inside an active bound are moved onto it if that does not lower the LML
(:func:`_snap_to_bounds`), so that ``at_bound`` reports them.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import Any

import numpy as np

from ...errors import InputError
from ..likelihood import LMLProblem, _NotPositiveDefinite
from .base import (
    FAILED,
    INFEASIBLE,
    MAX_ITER,
    OPTIMAL,
    OPTIMAL_INACCURATE,
    TIME_LIMIT,
    Fitter,
    StartOutcome,
)

__all__ = ["CasadiIpoptFitter", "STATUS_MAP", "clear_cache"]

#: IPOPT return_status → shared status vocabulary
STATUS_MAP = {
    "Solve_Succeeded": OPTIMAL,
    "Solved_To_Acceptable_Level": OPTIMAL_INACCURATE,
    "Feasible_Point_Found": OPTIMAL_INACCURATE,
    # tiny steps at a flat optimum (common for LMLs): accepted as inaccurate; the multi-start
    # compares the re-evaluated LML of all starts anyway
    "Search_Direction_Becomes_Too_Small": OPTIMAL_INACCURATE,
    "Maximum_Iterations_Exceeded": MAX_ITER,
    "Maximum_CpuTime_Exceeded": TIME_LIMIT,
    "Maximum_WallTime_Exceeded": TIME_LIMIT,
    "Infeasible_Problem_Detected": INFEASIBLE,
    "Diverging_Iterates": FAILED,
    "User_Requested_Stop": FAILED,
    "Restoration_Failed": FAILED,
    "Error_In_Step_Computation": FAILED,
    "Not_Enough_Degrees_Of_Freedom": FAILED,
    "Invalid_Problem_Definition": FAILED,
    "Invalid_Option": FAILED,
    "Invalid_Number_Detected": FAILED,
    "Unrecoverable_Exception": FAILED,
    "NonIpopt_Exception_Thrown": FAILED,
    "Insufficient_Memory": FAILED,
    "Internal_Error": FAILED,
}

_CACHE: "OrderedDict[tuple, Any]" = OrderedDict()
_CACHE_SIZE = 32


def clear_cache() -> None:
    """Drop all cached CasADi solvers."""
    _CACHE.clear()


def _cache_get(key, build):
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    val = build()
    _CACHE[key] = val
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return val


class _Holder:
    """Mutable reference to the problem the callbacks evaluate (data swapped per solve)."""

    def __init__(self) -> None:
        self.problem: LMLProblem | None = None
        self.errors = 0

    def eval(self, x, order):
        try:
            return self.problem.evaluate(np.asarray(x, float).reshape(-1), order)  # type: ignore[union-attr]  # set per solve
        except _NotPositiveDefinite:
            self.errors += 1
            return None


class _Callback:
    """Factory of small casadi.Callback classes x ↦ outputs evaluated by the holder."""

    @staticmethod
    def make(name, n, out_sparsities, fun, jacobian=None):
        import casadi as ca

        class _CB(ca.Callback):
            def __init__(self):
                ca.Callback.__init__(self)
                self.construct(name, {})

            def get_n_in(self):
                return 1

            def get_n_out(self):
                return len(out_sparsities)

            def get_sparsity_in(self, i):
                return ca.Sparsity.dense(n, 1)

            def get_sparsity_out(self, i):
                return out_sparsities[i]

            def eval(self, arg):
                return fun(np.asarray(arg[0], dtype=float).reshape(-1))

            # zero-copy evaluation (CasADi ≥ 3.6): about half the Python overhead of eval()
            def has_eval_buffer(self):
                return True

            def eval_buffer(self, arg, res):
                outs = fun(np.frombuffer(arg[0], dtype=np.float64).copy())
                for buf, val in zip(res, outs):
                    o = np.frombuffer(buf, dtype=np.float64)
                    o[:] = np.asarray(val, dtype=np.float64).reshape(-1, order="F")
                return 0

            def has_jacobian(self):
                return jacobian is not None

            def get_jacobian(self, jname, inames, onames, opts):
                x = ca.MX.sym("x", n)
                nominal = ca.MX.sym("out", *out_sparsities[0].shape)
                return ca.Function(jname, [x, nominal], [jacobian(x)], inames, onames)

        return _CB()


def _build_callback_solver(n: int, holder: _Holder, opts: dict, exact_hessian: bool):
    """IPOPT on callbacks: f, (f, ∇f) and ∇²f each one Python call, evaluated by the holder.

    The gradient and the Hessian of the Lagrangian are passed to ``nlpsol`` directly
    (options ``grad_f`` and ``hess_lag``), which halves the number of Python calls per
    iteration compared with a chain of ``get_jacobian`` callbacks. ``f`` still declares a
    Jacobian (the row ∇fᵀ) because CasADi builds a first-order function for the multipliers.
    """
    import casadi as ca

    nan = float("nan")

    def f_fun(x):
        out = holder.eval(x, 0)
        return [nan if out is None else out[0]]

    def gf_fun(x):
        out = holder.eval(x, 1)
        return [nan, np.full(n, nan)] if out is None else [out[0], out[1]]

    def h_fun(x):
        out = holder.eval(x, 2)
        return [np.full((n, n), nan) if out is None else out[2]]

    dense = ca.Sparsity.dense
    GF = _Callback.make("gp_nlml_grad", n, [dense(1, 1), dense(n, 1)], gf_fun)
    F = _Callback.make("gp_nlml", n, [dense(1, 1)], f_fun, jacobian=lambda x: GF(x)[1].T)
    H = _Callback.make("gp_nlml_hess", n, [dense(n, n)], h_fun)
    x = ca.MX.sym("x", n)
    p = ca.MX.sym("p", 0)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", 0)
    fo = GF(x)
    o = dict(opts)
    o["grad_f"] = ca.Function("nlp_grad_f", [x, p], [fo[0], fo[1]], ["x", "p"], ["f", "grad_f_x"])
    if exact_hessian:
        o["hess_lag"] = ca.Function(
            "nlp_hess_l", [x, p, lam_f, lam_g], [lam_f * ca.triu(H(x))],
            ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"],
        )
    solver = ca.nlpsol("gp_lml_cb", "ipopt", {"x": x, "f": F(x)}, o)
    return solver, (F, GF, H)  # keep the callbacks alive with the solver


def _snap_to_bounds(problem: LMLProblem, x: np.ndarray, distance: float = 1.0):
    """Move coordinates that IPOPT left just inside an active bound onto the bound.

    IPOPT is an interior-point method: a hyperparameter whose optimum is at a bound (a noise
    variance at its lower bound, typically) stops where ``z·(x − bound)`` meets the
    complementarity tolerance, which for a flat LML can be 10 % inside the bound. A coordinate
    within ``distance`` (log units for log-parameters, that fraction of the range for mean
    parameters) of a bound, whose gradient points out of the box, is put on the bound; the
    move is kept only if the LML does not decrease.
    """
    try:
        f, g, _ = problem.evaluate(x, 1)
    except _NotPositiveDefinite:
        return x, []
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    xs = x.copy()
    names = []
    for i in range(x.size):
        dist = distance if problem.log_mask[i] else distance * 1e-2 * (hi[i] - lo[i])
        if x[i] - lo[i] <= dist and g[i] > 0 and x[i] > lo[i]:
            xs[i] = lo[i]
        elif hi[i] - x[i] <= dist and g[i] < 0 and x[i] < hi[i]:
            xs[i] = hi[i]
        else:
            continue
        names.append(problem.names[i])
    if names and problem.negative_lml(xs) <= f:
        return xs, names
    return x, []


class CasadiIpoptFitter(Fitter):
    """Hyperparameters by IPOPT through CasADi (exact gradient and Hessian).

    Parameters
    ----------
    path : {"auto", "sx", "callback"}
        ``"auto"`` uses the SX likelihood for ``l ≤ sx_max_positions`` distinct positions and
        the callback NLP above.
    sx_max_positions : int
        Largest l for the SX path (default 16). Measured (one BLAS thread, 9 starts, SE
        kernel): at l = 10 the SX fit takes 0.05 s cold (build included) and 0.03 s warm
        against 0.09 s for the callback path; at l = 20 0.13 s cold, 0.07 s warm against
        0.10 s; at l = 30 0.5 s cold, 0.14 s warm against 0.13 s. Raise it when many GPs are
        fitted at the same positions (one per feedforward parameter): the solver is cached.
    hessian : {"auto", "exact", "limited-memory"}
        For the callback path: the analytic exact Hessian or IPOPT's L-BFGS approximation
        (the SX path always uses the exact AD Hessian). ``"auto"`` (default) uses the exact
        Hessian up to ``exact_hessian_max_positions`` distinct positions and L-BFGS above:
        the exact Hessian costs p matrix products B_i = K_y⁻¹ ∂K/∂θ_i (≈ 3× a gradient); at
        l = 200 exact is faster (0.9 s vs 1.4 s for 9 starts), at l = 400 L-BFGS is
        (2.7 s vs 6.3 s) although it needs more iterations.
    exact_hessian_max_positions : int
    max_iter : int
        IPOPT iteration limit per start.
    tol : float
        IPOPT convergence tolerance.
    ipopt_options : dict, optional
        Further IPOPT options (without the ``ipopt.`` prefix), e.g. ``{"linear_solver": "mumps"}``.
    verbose : bool
        Let IPOPT print (off by default).
    """

    name = "casadi-ipopt"
    REQUIRED_MODULES = ("casadi",)

    def __init__(
        self,
        path: str = "auto",
        sx_max_positions: int = 16,
        hessian: str = "auto",
        exact_hessian_max_positions: int = 250,
        max_iter: int = 200,
        tol: float = 1e-7,
        ipopt_options: dict | None = None,
        verbose: bool = False,
    ):
        if path not in ("auto", "sx", "callback"):
            raise InputError(f"path: expected 'auto', 'sx' or 'callback', got {path!r}")
        if hessian not in ("auto", "exact", "limited-memory"):
            raise InputError(f"hessian: expected 'auto', 'exact' or 'limited-memory', got {hessian!r}")
        self.exact_hessian_max_positions = int(exact_hessian_max_positions)
        self.path = path
        self.sx_max_positions = int(sx_max_positions)
        self.hessian = hessian
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.ipopt_options = dict(ipopt_options or {})
        self.verbose = bool(verbose)
        self._solver: Any = None  # a CasADi nlpsol Function once prepared
        self._mode: str | None = None
        self._hess: str | None = None
        self._p: np.ndarray | None = None
        self._holder: Any = None  # the _Holder of the cached callback solver
        # IPOPT's MUMPS uses casadi's own OpenBLAS: load it before any thread limit is applied
        from ..threads import preload_casadi_blas

        preload_casadi_blas()

    def __getstate__(self):
        # the built solver is a cache (also kept module-wide): not pickled or deep-copied
        state = dict(self.__dict__)
        state.update(_solver=None, _mode=None, _hess=None, _p=None, _holder=None)
        return state

    def _opts(self, hessian: str) -> dict:
        o = {
            "ipopt.print_level": 5 if self.verbose else 0,
            "ipopt.sb": "yes",
            "print_time": bool(self.verbose),
            "ipopt.max_iter": self.max_iter,
            "ipopt.tol": self.tol,
            "ipopt.hessian_approximation": hessian,
            # near the optimum the LML changes below its round-off; cap the backtracking
            # line search there (otherwise 30 evaluations per iteration, see module notes)
            "ipopt.accept_after_max_steps": 4,
            # K_y not positive definite at a trial point gives NaN, which IPOPT handles by
            # cutting the step; don't let CasADi print a warning for each
            "show_eval_warnings": False,
            # no parametric sensitivities needed (and none computable after a failed start)
            "calc_lam_p": False,
        }
        for k, v in self.ipopt_options.items():
            o[k if k.startswith("ipopt.") else "ipopt." + k] = v
        return o

    def _opts_key(self, hessian: str) -> tuple:
        return tuple(sorted((k, repr(v)) for k, v in self._opts(hessian).items()))

    def hessian_for(self, problem: LMLProblem) -> str:
        """``"exact"`` or ``"limited-memory"`` for the callback path on this problem."""
        if self.hessian != "auto":
            return self.hessian
        return "exact" if problem.data.n_positions <= self.exact_hessian_max_positions else "limited-memory"

    def mode_for(self, problem: LMLProblem) -> str:
        """``"sx"`` or ``"callback"`` for this problem (by l; :meth:`prepare` also takes the
        callback path for a single start whose SX solver is not cached yet)."""
        if self.path != "auto":
            return self.path
        return "sx" if problem.data.n_positions <= self.sx_max_positions else "callback"

    def prepare(self, problem: LMLProblem) -> None:
        import casadi as ca

        mode = self.mode_for(problem)
        key: tuple = ("sx", problem.casadi_key(), self._opts_key("exact"))
        if mode == "sx" and self.path == "auto" and getattr(problem, "n_starts_planned", 2) == 1 and key not in _CACHE:
            mode = "callback"  # one start (e.g. a warm refit): building the SX NLP would cost more than it saves
        self._mode = mode
        if mode == "sx":

            def build():
                x, p, f = problem.casadi_objective()
                return ca.nlpsol("gp_lml", "ipopt", {"x": x, "p": p, "f": f}, self._opts("exact"))

            self._solver = _cache_get(key, build)
            self._p = problem.casadi_parameter_values()
        else:
            n = problem.n_params
            hess = self.hessian_for(problem)
            self._hess = hess
            key = ("callback", n, self._opts_key(hess))

            def build():
                holder = _Holder()
                solver, cbs = _build_callback_solver(n, holder, self._opts(hess), hess == "exact")
                return (solver, holder, cbs)

            solver, holder, _ = _cache_get(key, build)
            self._solver, self._holder = solver, holder
            self._p = None

    def solve(self, problem: LMLProblem, x0: np.ndarray) -> StartOutcome:
        if self._solver is None:
            self.prepare(problem)
        lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
        t0 = time.perf_counter()
        args: dict[str, Any] = {"x0": np.asarray(x0, float), "lbx": lo, "ubx": hi}
        if self._mode == "sx":
            args["p"] = self._p
        else:
            self._holder.problem = problem
            problem.eager_hessian = self._hess == "exact"
        try:
            sol = self._solver(**args)
            stats = self._solver.stats()
        except RuntimeError as exc:  # CasADi raises on evaluation errors in some versions
            return StartOutcome(np.asarray(x0, float), np.asarray(x0, float), -np.inf, FAILED, "casadi_error",
                                str(exc).splitlines()[0] if str(exc) else "RuntimeError", None,
                                time.perf_counter() - t0)
        raw = str(stats.get("return_status", "unknown"))
        status = STATUS_MAP.get(raw, FAILED)  # unknown codes are failures, never successes
        x = np.asarray(sol["x"], float).reshape(-1)
        snapped = []
        if status in (OPTIMAL, OPTIMAL_INACCURATE):
            x, snapped = _snap_to_bounds(problem, x)
        path = self._mode if self._mode == "sx" else f"callback path, {self._hess} Hessian"
        msg = f"IPOPT {raw} after {stats.get('iter_count')} iterations ({path})"
        if snapped:
            msg += "; moved onto its bound: " + ", ".join(snapped)
        return StartOutcome(np.asarray(x0, float), x, np.nan, status, raw, msg, stats.get("iter_count"),
                            time.perf_counter() - t0)
