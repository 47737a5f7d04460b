"""Position-dependent feedforward: θ(ρ) from one GP per parameter, f = Ψ(r)·θ(ρ).

The paper (Section III-B, IV-B) models each feedforward parameter of eq. (14) as a separate
GP over the start position ρ and conditions it on the parameters ILCBF learned at the training
positions (eq. (8)). :class:`PositionDependentFeedforward` does exactly that, gives θ(ρ*) with
its standard deviation at any position, forms the feedforward signal for a reference starting
at ρ, saves and loads itself without loss, and exports a lookup table a real-time controller
can interpolate.

Mean functions and extrapolation
--------------------------------
``mean="zero"`` (the paper's choice) makes the posterior fall back to 0 away from the data — a
mass tends to 0 kg outside the training range, within a few length scales. ``mean="constant"``
fits one level per parameter and falls back to it; ``mean="nominal"`` (with
``nominal_theta``) falls back to the nominal model's value. Inside the training range the
choice matters little; outside it decides the answer.
"""

from __future__ import annotations

import logging
import copy
import json
import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from collections.abc import Set
from typing import Any, Sequence

import numpy as np

from ._validation import as_float_array, as_vector, check_finite, check_int
from .errors import ChecksumError, FileFormatError, GpffError, InputError, InputTypeError, ShapeError
from .fileformat import DIGEST_KEY, FileKind, atomic_write, json_digest, parse_json, read_bytes, read_npz, verify_digest
from .gp import ConstantKernel, ConstantMean, FixedMean, GaussianProcess, Kernel, SquaredExponential, ZeroMean
from .gp.kernels import as_positions
from .reference.basis import Basis, as_basis, basis_from_dict, basis_to_dict

logger = logging.getLogger(__name__)

__all__ = ["PositionDependentFeedforward", "LookupTable", "default_kernel"]

_FORMAT = "gpff_opt.PositionDependentFeedforward"


def default_kernel(n_pos: int = 1, length_scale: float | Sequence[float] | np.ndarray = 1.0,
                   length_scale_bounds: tuple[float, float] = (1e-3, 1e3)) -> Kernel:
    """σ_f²·SE(ℓ): the paper's squared-exponential covariance (ARD when ``n_pos`` > 1).

    Parameters
    ----------
    n_pos : int
        Number of position dimensions.
    length_scale : float or array_like, shape (n_pos,)
        Initial length scale(s) ℓ (m).
    length_scale_bounds : (float, float)
        Search box of ℓ (m).

    Returns
    -------
    Kernel
        ``ConstantKernel(1) * SquaredExponential(ℓ)`` (σ_f² in normalised units, bounds 1e-4 … 1e4).
    """
    ls = np.broadcast_to(np.asarray(length_scale, dtype=float), (n_pos,)).copy()
    return ConstantKernel(1.0, (1e-4, 1e4)) * SquaredExponential(ls if n_pos > 1 else float(ls[0]),
                                                                  length_scale_bounds)


@dataclass(frozen=True)
class LookupTable:
    """θ(ρ) tabulated on a rectilinear grid, for linear interpolation in a real-time controller.

    Attributes
    ----------
    axes : tuple of ndarray
        Grid coordinates per position dimension (m), each strictly increasing.
    theta : ndarray, shape (n_1, …, n_d, n_theta)
        Posterior mean on the grid.
    std : ndarray, shape (n_1, …, n_d, n_theta)
        Posterior standard deviation on the grid.
    names : tuple of str
    max_interpolation_error : ndarray, shape (n_theta,)
        Largest |linear interpolation − GP mean| found at the cell midpoints: the price of the
        grid spacing.
    """

    axes: tuple
    theta: np.ndarray
    std: np.ndarray
    names: tuple
    max_interpolation_error: np.ndarray

    def interpolate(self, positions: Any) -> np.ndarray:
        """Linear interpolation of θ at ``positions`` (m, n_pos) → (m, n_theta); outside the grid
        an error is raised (a controller must not extrapolate silently).

        Parameters
        ----------
        positions : array_like, shape (m, n_pos) or (m,) for one position dimension
            Start positions ρ (m), inside the grid.

        Returns
        -------
        ndarray, shape (m, n_theta)
            θ at each position, in the parameters' physical units.
        """
        from scipy.interpolate import RegularGridInterpolator

        P = as_positions(positions, "positions", n_pos=len(self.axes))
        for d, ax in enumerate(self.axes):
            if np.any(P[:, d] < ax[0]) or np.any(P[:, d] > ax[-1]):
                raise InputError(f"positions: dimension {d} outside the table range [{ax[0]}, {ax[-1]}]")
        interp = RegularGridInterpolator(self.axes, self.theta, method="linear")
        return interp(P)

    def save(self, path: str | Path) -> None:
        """Write the table as ``.npz`` (axes, theta, std, names) or ``.csv`` (one row per grid
        point: positions then parameters).

        Parameters
        ----------
        path : str or Path
            File name ending in ``.npz`` or ``.csv``.
        """
        path = Path(path)
        if path.suffix == ".npz":
            atomic_write(path, lambda fh: np.savez(fh, theta=self.theta, std=self.std, names=np.array(self.names),
                                                   max_interpolation_error=self.max_interpolation_error,
                                                   **{f"axis{d}": a for d, a in enumerate(self.axes)}))
        elif path.suffix == ".csv":
            grids = np.meshgrid(*self.axes, indexing="ij")
            cols = [g.reshape(-1) for g in grids] + [self.theta.reshape(-1, self.theta.shape[-1])[:, i]
                                                     for i in range(self.theta.shape[-1])]
            header = ",".join([f"rho{d}" for d in range(len(self.axes))] + list(self.names))
            atomic_write(path, lambda fh: np.savetxt(fh, np.column_stack(cols), delimiter=",", header=header,
                                                     comments="", fmt="%.17g"))
        else:
            raise InputError(f"path: expected a .npz or .csv file name, got {path.name!r}")


class PositionDependentFeedforward:
    """One GP per feedforward parameter over the start position ρ (Section III-B).

    Parameters
    ----------
    basis : Basis
        Ψ(r) whose parameters are modelled; θ is ordered as ``basis.names``.
    kernel : Kernel or sequence of Kernel, optional
        Covariance (initial hyperparameters); one for all parameters or one each. Default: the
        paper's squared exponential with a length scale of ¼ of the training range.
    mean : {"zero", "constant", "nominal"} or MeanFunction or sequence
        Prior mean (see the module docstring for what it does to extrapolation).
    nominal_theta : array_like, shape (n_theta,), optional
        Nominal model's parameters, needed for ``mean="nominal"``.
    noise_variance : float
        Initial σ_n² of eq. (5) in normalised units.
    noise_variance_bounds : (float, float) or "fixed"
        Search box of σ_n² (normalised units), or ``"fixed"`` to keep ``noise_variance``.
    fitter : str, Fitter or callable
        Hyperparameter fitter (default ``"casadi-ipopt"``).
    n_restarts : int
        Multi-start points per GP.
    shared_kernel : bool
        If True, all parameters share one set of kernel hyperparameters and noise variance
        (each on its own normalised data), fitted by maximising the sum of their log marginal
        likelihoods; needs a mean function without fitted parameters.
    seed : int
    fitter_options : dict, optional
    """

    def __init__(self, basis: Basis, kernel: Kernel | Sequence[Kernel] | None = None,
                 mean: Any = "zero", nominal_theta: Any = None, noise_variance: float = 1e-2,
                 noise_variance_bounds: Any = (1e-8, 1e1),
                 fitter: Any = "casadi-ipopt", n_restarts: int = 8, shared_kernel: bool = False,
                 seed: int = 0, fitter_options: dict | None = None) -> None:
        basis = as_basis(basis)
        self.basis = basis
        self.n_theta = len(basis)
        self.kernel = kernel
        self.mean = mean
        self.nominal_theta = None if nominal_theta is None else as_vector(nominal_theta, "nominal_theta",
                                                                          length=self.n_theta)
        self.noise_variance = noise_variance
        self.noise_variance_bounds = noise_variance_bounds
        self.fitter = fitter
        self.fitter_options = fitter_options
        self.n_restarts = check_int(n_restarts, "n_restarts", minimum=0)
        self.shared_kernel = bool(shared_kernel)
        self.seed = seed
        self.gps: list[GaussianProcess] = []
        self.shared_fit_: dict | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return self.basis.names

    # ------------------------------------------------------------------ fit
    def _kernel_for(self, p: int, X: np.ndarray) -> Kernel:
        k = self.kernel
        if k is None:
            span = np.ptp(X, axis=0)
            span = np.where(span > 0, span, 1.0)
            return default_kernel(X.shape[1], 0.25 * span if X.shape[1] > 1 else 0.25 * float(span[0]),
                                  (1e-3 * float(np.min(span)), 1e2 * float(np.max(span))))
        if isinstance(k, Kernel):
            return copy.deepcopy(k)
        ks = list(k)
        if len(ks) != self.n_theta:
            raise ShapeError(f"kernel: expected one kernel or {self.n_theta} (one per parameter), got {len(ks)}")
        if not isinstance(ks[p], Kernel):
            raise InputTypeError(f"kernel[{p}]: expected a Kernel, got {type(ks[p]).__name__}")
        return copy.deepcopy(ks[p])

    def _mean_for(self, p: int):
        m = self.mean
        if isinstance(m, (list, tuple)):
            if len(m) != self.n_theta:
                raise ShapeError(f"mean: expected one mean or {self.n_theta}, got {len(m)}")
            m = m[p]
        if m is None or m == "zero":
            return ZeroMean()
        if m == "constant":
            return ConstantMean()
        if m == "nominal":
            if self.nominal_theta is None:
                raise InputError("mean='nominal' needs nominal_theta (the nominal model's parameters)")
            return FixedMean(float(self.nominal_theta[p]))
        if isinstance(m, str):
            raise InputError(f"mean: expected 'zero', 'constant', 'nominal' or a MeanFunction, got {m!r}")
        return m

    def fit(self, positions: Any, theta: Any, progress: bool = False) -> "PositionDependentFeedforward":
        """Fit one GP per parameter to observations θ at positions.

        Parameters
        ----------
        positions : array_like, shape (n_obs,) or (n_obs, n_pos)
            Start position of each observation (m); repeated rows are repeated trials at one
            training position (the paper uses trials 13–20).
        theta : array_like, shape (n_obs, n_theta)
            Learned parameters, ordered as ``basis.names``.
        progress : bool
            Log one INFO line per fitted GP (logger ``gpff_opt.feedforward``).

        Returns
        -------
        PositionDependentFeedforward
            ``self``, fitted.
        """
        X = as_positions(positions, "positions")
        Y = as_float_array(theta, "theta")
        if Y.ndim == 1 and self.n_theta == 1:
            Y = Y[:, None]
        if Y.ndim != 2 or Y.shape[1] != self.n_theta:
            raise ShapeError(f"theta: expected shape (n_obs, {self.n_theta}) ordered as {list(self.names)}, "
                             f"got {Y.shape}")
        if Y.shape[0] != X.shape[0]:
            raise ShapeError(f"positions and theta: {X.shape[0]} positions but {Y.shape[0]} parameter rows")
        check_finite(Y, "theta")
        self.n_pos = X.shape[1]
        gps = []
        for p in range(self.n_theta):
            gp = GaussianProcess(self._kernel_for(p, X), mean=self._mean_for(p),
                                 noise_variance=self.noise_variance,
                                 noise_variance_bounds=self.noise_variance_bounds,
                                 fitter=None if self.shared_kernel else self.fitter,
                                 fitter_options=None if self.shared_kernel else self.fitter_options,
                                 n_restarts=self.n_restarts, seed=self.seed)
            gp.fit(X, Y[:, p])
            if progress:
                fr = gp.fit_result_
                logger.info("GP %s: LML %.3f, %s, %.2f s", self.names[p], fr.lml, fr.status, fr.seconds)
            gps.append(gp)
        if self.shared_kernel:
            gps = self._fit_shared(gps, X, Y)
        self.gps = gps
        self._X, self._Y = X, Y
        return self

    def _fit_shared(self, gps, X, Y):
        """Maximise Σ_p LML_p over one shared hyperparameter vector (scipy L-BFGS-B, multi-start)."""
        from scipy.optimize import minimize

        if any(gp.lml_problem_.n_params != gps[0].lml_problem_.n_params for gp in gps) or any(
                len(gp.mean.param_names) for gp in gps):
            raise InputError("shared_kernel: needs one kernel structure and a mean without fitted parameters "
                             "(mean='zero' or 'nominal')")
        bounds = gps[0].lml_problem_.bounds
        rng = np.random.default_rng(self.seed)
        starts = [gps[0].lml_problem_.x0] + [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(self.n_restarts)]

        def obj(x):
            tot, grad = 0.0, np.zeros_like(x)
            for gp in gps:
                f, g = gp.log_marginal_likelihood(x, eval_gradient=True)
                if not np.isfinite(f):
                    return 1e300, np.zeros_like(x)
                tot += f
                grad += g
            return -tot, -grad

        best = None
        for x0 in starts:
            res = minimize(obj, x0, jac=True, method="L-BFGS-B", bounds=bounds)
            if np.isfinite(res.fun) and (best is None or res.fun < best.fun):
                best = res
        if best is None:
            from .errors import FitError

            raise FitError("shared_kernel: every start of the joint fit failed")
        th, s2, _ = gps[0].lml_problem_.unpack(best.x)
        out = []
        for p, gp in enumerate(gps):
            k = gp.kernel.clone_with_theta(th)
            g2 = GaussianProcess(k, mean=gp.mean, noise_variance=float(s2), noise_variance_bounds="fixed",
                                 fitter=None, n_restarts=0, seed=self.seed).fit(X, Y[:, p])
            out.append(g2)
        self.shared_fit_ = {"theta": best.x.tolist(), "sum_lml": float(-best.fun),
                            "names": list(gps[0].lml_problem_.names), "success": bool(best.success)}
        return out

    def _check_fitted(self) -> None:
        if not self.gps:
            raise InputError("PositionDependentFeedforward: call fit(positions, theta) first")

    # ------------------------------------------------------------------ predict
    def predict(self, positions: Any, return_std: bool = True):
        """θ(ρ*) at test positions, eq. (8).

        Parameters
        ----------
        positions : array_like, shape (m, n_pos) or (m,) for one position dimension
            Test positions ρ* (m).
        return_std : bool
            Also return the posterior standard deviation (default True).

        Returns
        -------
        mean : ndarray, shape (m, n_theta)
        std : ndarray, shape (m, n_theta)
            Posterior standard deviation (returned when ``return_std``).
        """
        self._check_fitted()
        P = as_positions(positions, "positions", n_pos=self.n_pos)
        means, stds = [], []
        for gp in self.gps:
            m, s = gp.predict(P, return_std=True)
            means.append(m)
            stds.append(s)
        mean, std = np.column_stack(means), np.column_stack(stds)
        return (mean, std) if return_std else mean

    def theta(self, position: Any) -> np.ndarray:
        """θ at one position, shape (n_theta,).

        Parameters
        ----------
        position : array_like, shape (n_pos,)
            Start position ρ (m).

        Returns
        -------
        ndarray, shape (n_theta,)
            Posterior mean θ(ρ), ordered as ``names``.
        """
        return self.predict(np.atleast_2d(as_vector(position, "position", length=self.n_pos)),
                            return_std=False)[0]

    def feedforward(self, reference: Any, position: Any, Ts: float | None = None) -> np.ndarray:
        """f = Ψ(r) θ(ρ) for a reference (relative to its start) starting at ``position``.

        Parameters
        ----------
        reference : Trajectory or array_like, shape (N, n_axes)
            The reference (m), relative to its start position.
        position : array_like, shape (n_pos,)
            Start position ρ (m).
        Ts : float, optional
            Sampling time (s); needed when ``reference`` is a plain array.

        Returns
        -------
        ndarray, shape (N, n_inputs)
            Feedforward force (N).
        """
        return self.basis.evaluate(reference, Ts).force(self.theta(position))

    def hyperparameters(self) -> list[dict]:
        """Fitted hyperparameters per parameter, with the LML and fit status.

        Length scales and periods are in position units (m). The GP works on data divided by
        ``y_scale``, so ``constant_value`` (signal variance), ``noise_variance`` and ``mean_*``
        are normalised; their physical counterparts are added as ``signal_std_physical``,
        ``noise_std_physical`` and ``mean_*_physical`` (units of the parameter).

        Returns
        -------
        list of dict
            One dict per parameter (ordered as ``names``): ``"parameter"``, the kernel's and the
            noise's hyperparameters, their physical counterparts, ``"y_scale"``,
            ``"log_marginal_likelihood"``, ``"status"``, ``"solver_status"`` and ``"at_bound"`` (the
            hyperparameters at a bound of their search box).
        """
        self._check_fitted()
        out = []
        for name, gp in zip(self.names, self.gps):
            fr = gp.fit_result_
            s = float(gp.y_scale_)
            h: dict[str, Any] = {"parameter": name, **{k: float(v) for k, v in fr.hyperparameters.items()}}
            for k, v in list(h.items()):
                if k == "noise_variance":
                    h["noise_std_physical"] = float(np.sqrt(v)) * s
                elif k.endswith("constant_value"):
                    h[k.replace("constant_value", "signal_std_physical")] = float(np.sqrt(v)) * s
                elif k.startswith("mean"):
                    h[f"{k}_physical"] = v * s
            h.update({"y_scale": s, "log_marginal_likelihood": float(fr.lml), "status": fr.status,
                      "solver_status": fr.solver_status, "at_bound": list(fr.at_bound)})
            out.append(h)
        return out

    # ------------------------------------------------------------------ save / load
    def to_dict(self) -> dict:
        """JSON-compatible state (format ``gpff_opt.PositionDependentFeedforward``, version 2),
        with the SHA-256 digest of its canonical form under ``"sha256"``.

        Returns
        -------
        dict
            Basis, number of position dimensions, every GP's state, the shared fit (or None), the
            nominal θ (or None) and ``"sha256"``.
        """
        self._check_fitted()
        d = {"format": _FORMAT, "version": _KIND.current, "basis": basis_to_dict(self.basis),
             "n_pos": int(self.n_pos), "gps": [gp.to_dict() for gp in self.gps], "shared_fit": self.shared_fit_,
             "nominal_theta": None if self.nominal_theta is None else self.nominal_theta.tolist()}
        d[DIGEST_KEY] = json_digest(d)
        return d

    @classmethod
    def from_dict(cls, d: dict, basis: Basis | None = None, *, where: str = "from_dict") -> "PositionDependentFeedforward":
        """Rebuild a fitted model from :meth:`to_dict` output (or a loaded file), validating it.

        Every field is checked (types, lengths, finiteness, ranges, the digest) before use, so
        that a malformed or changed model is refused here, never at predict time.

        Parameters
        ----------
        d : dict
        basis : Basis, optional
            Replaces the stored basis (needed when it holds user callables).
        where : str
            Prefix of error messages (the file name when called by :meth:`load`).

        Returns
        -------
        PositionDependentFeedforward
            Fitted; predictions equal those of the model that wrote ``d``.

        Raises
        ------
        FileFormatError
            Wrong format name, unknown version, a missing/extra field, a field of the wrong type
            or range (messages name the field, e.g. ``gps[1].y_scale``).
        ChecksumError
            The stored ``sha256`` does not match the content, or a version-2 dict lacks it.
        """
        if not isinstance(d, dict):
            raise FileFormatError(f"{where}: expected a JSON object (dict), got {type(d).__name__}")
        if d.get("format") != _FORMAT:
            raise FileFormatError(f"{where}: field 'format': expected {_FORMAT!r} (a model written by "
                                  f"PositionDependentFeedforward.save), got {_short(d.get('format'))}")
        if "version" not in d:
            raise FileFormatError(f"{where}: missing field 'version'")
        return _KIND.reader(d["version"], where)(cls, d, basis, where)

    def save(self, path: str | Path) -> None:
        """Save to ``.json`` or ``.npz`` (the JSON text stored in the archive); floats round-trip
        exactly, so predictions after :meth:`load` are bit-identical.

        Parameters
        ----------
        path : str or Path
            File name ending in ``.json`` or ``.npz``.

        Raises
        ------
        InputError
            For a suffix other than .json/.npz.
        OutputError
            When the file cannot be written (message names ``path``).
        """
        path = Path(path)
        if path.suffix not in (".json", ".npz"):
            raise InputError(f"path: expected a .json or .npz file name, got {path.name!r}")
        text = json.dumps(self.to_dict())
        if path.suffix == ".json":
            atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
        else:
            atomic_write(path, lambda fh: np.savez(fh, model_json=np.array(text)))

    @classmethod
    def load(cls, path: str | Path, basis: Basis | None = None) -> "PositionDependentFeedforward":
        """Load a model saved by :meth:`save` (pass ``basis`` if it holds user callables).

        Files of version 1 (written before checksums) still load; every file is validated as in
        :meth:`from_dict`.  Every failure of the container (truncated zip, bad CRC, not UTF-8,
        invalid or too deeply nested JSON) is a :class:`~gpff_opt.errors.FileFormatError`
        naming the file; a missing file raises ``FileNotFoundError``.

        Parameters
        ----------
        path : str or Path
            A ``.json`` or ``.npz`` file written by :meth:`save`.
        basis : Basis, optional
            Replaces the stored basis (needed when it holds user callables).

        Returns
        -------
        PositionDependentFeedforward
            Fitted; its predictions are bit-identical to those of the saved model.
        """
        if not isinstance(path, (str, PathLike)):
            raise InputTypeError(f"path: expected a file name (str or os.PathLike), got {type(path).__name__}")
        path = Path(path)
        where = f"path: {str(path)!r}"
        if path.suffix == ".json":
            d = parse_json(read_bytes(path), where)
        elif path.suffix == ".npz":
            members = read_npz(path, where)
            if set(members) != {"model_json"}:
                raise FileFormatError(f"{where}: expected exactly one member 'model_json' (the model's JSON "
                                      f"text), found {sorted(members)}")
            text = members["model_json"]
            if text.dtype.kind != "U" or text.shape != ():
                raise FileFormatError(f"{where}: member 'model_json': expected one string, got an array of "
                                      f"dtype {text.dtype} and shape {text.shape}")
            d = parse_json(str(text), f"{where}: member 'model_json'")
        else:
            raise InputError(f"path: expected a .json or .npz file name, got {path.name!r}")
        return cls.from_dict(d, basis=basis, where=where)

    # ------------------------------------------------------------------ lookup table
    def export_lookup_table(self, axes: Sequence[Any]) -> LookupTable:
        """Tabulate θ(ρ) on the grid ``axes`` (one increasing 1-D array per position dimension).

        Parameters
        ----------
        axes : sequence of array_like
            One strictly increasing 1-D grid (m), at least 2 points, per position dimension.

        Returns
        -------
        LookupTable
            Posterior mean and standard deviation on the grid and the largest linear-interpolation
            error found at the cell midpoints.
        """
        self._check_fitted()
        if len(axes) != self.n_pos:
            raise ShapeError(f"axes: expected {self.n_pos} grid axes (one per position dimension), got {len(axes)}")
        ax = []
        for d, a in enumerate(axes):
            a = as_vector(a, f"axes[{d}]")
            if a.size < 2 or np.any(np.diff(a) <= 0):
                raise InputError(f"axes[{d}]: expected at least 2 strictly increasing grid points")
            ax.append(a)
        grids = np.meshgrid(*ax, indexing="ij")
        P = np.column_stack([g.reshape(-1) for g in grids])
        mean, std = self.predict(P)
        shape = tuple(a.size for a in ax) + (self.n_theta,)
        table = LookupTable(tuple(ax), mean.reshape(shape), std.reshape(shape), self.names,
                            np.zeros(self.n_theta))
        mids = [0.5 * (a[1:] + a[:-1]) for a in ax]
        gm = np.meshgrid(*mids, indexing="ij")
        Pm = np.column_stack([g.reshape(-1) for g in gm])
        err = np.max(np.abs(table.interpolate(Pm) - self.predict(Pm, return_std=False)), axis=0)
        return LookupTable(table.axes, table.theta, table.std, table.names, err)


# ------------------------------------------------------------------------------------------
# the model file's schema (versions 1 and 2; version 2 adds the digest)
# ------------------------------------------------------------------------------------------

_TOP_KEYS = {"format", "version", "basis", "n_pos", "gps", "shared_fit", "nominal_theta"}
_GP_KEYS = {"format", "version", "kernel", "kernel_fitted", "mean", "noise_variance", "noise_variance_bounds",
            "fitter", "fitter_options", "n_restarts", "normalize_y", "seed", "raise_on_failure", "train",
            "y_scale", "theta", "fit_result"}
_TRAIN_KEYS = {"X", "y_mean", "counts", "scatter", "n_obs"}
#: Errors that malformed (but schema-passing) content can raise inside the GP/basis/kernel readers.
_READ_ERRORS = (KeyError, TypeError, ValueError, IndexError, AttributeError, ZeroDivisionError, OverflowError,
                ArithmeticError, RuntimeError, np.linalg.LinAlgError)


def _short(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _keys(d: Any, want: set[str], where: str, optional: Set[str] = frozenset()) -> dict:
    if not isinstance(d, dict):
        raise FileFormatError(f"{where}: expected an object, got {type(d).__name__}")
    missing = sorted(want - set(d))
    if missing:
        raise FileFormatError(f"{where}: missing field(s) {missing}")
    extra = sorted(set(d) - want - optional)
    if extra:
        raise FileFormatError(f"{where}: unexpected field(s) {extra}")
    return d


def _int(v: Any, where: str, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise FileFormatError(f"{where}: expected an integer, got {_short(v)}")
    if minimum is not None and v < minimum:
        raise FileFormatError(f"{where}: expected an integer >= {minimum}, got {v}")
    return v


def _float(v: Any, where: str, low: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FileFormatError(f"{where}: expected a number, got {_short(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise FileFormatError(f"{where}: expected a finite number, got {x!r}")
    if low is not None and (x <= low if strict else x < low):
        raise FileFormatError(f"{where}: expected a number {'>' if strict else '>='} {low:g}, got {x!r}")
    return x


def _floats(v: Any, where: str, length: int | None = None) -> list[float]:
    if not isinstance(v, list):
        raise FileFormatError(f"{where}: expected a list of numbers, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise FileFormatError(f"{where}: expected {length} value(s), got {len(v)}")
    return [_float(x, f"{where}[{j}]") for j, x in enumerate(v)]


def _check_gp(g: Any, where: str, n_pos: int) -> None:
    """Schema of one stored GaussianProcess (fields of GaussianProcess.to_dict)."""
    # the fields gpff_opt reads here; format, version and any further field are
    # GaussianProcess.from_dict's to check (its own schema)
    if not isinstance(g, dict):
        raise FileFormatError(f"{where}: expected an object, got {type(g).__name__}")
    missing = sorted(_GP_KEYS - set(g))
    if missing:
        raise FileFormatError(f"{where}: missing field(s) {missing}")
    for k in ("kernel", "kernel_fitted", "mean", "fit_result"):
        if not isinstance(g[k], dict):
            raise FileFormatError(f"{where}.{k}: expected an object, got {type(g[k]).__name__}")
    _float(g["noise_variance"], f"{where}.noise_variance", 0.0, strict=True)
    nb = g["noise_variance_bounds"]
    if not (nb == "fixed" or (isinstance(nb, list) and len(nb) == 2)):
        raise FileFormatError(f"{where}.noise_variance_bounds: expected 'fixed' or [low, high], got {_short(nb)}")
    if g["fitter"] is not None and not isinstance(g["fitter"], str):
        raise FileFormatError(f"{where}.fitter: expected a fitter name or null, got {_short(g['fitter'])}")
    if not isinstance(g["fitter_options"], dict):
        raise FileFormatError(f"{where}.fitter_options: expected an object, got {_short(g['fitter_options'])}")
    _int(g["n_restarts"], f"{where}.n_restarts", 0)
    for k in ("normalize_y", "raise_on_failure"):
        if not isinstance(g[k], bool):
            raise FileFormatError(f"{where}.{k}: expected true or false, got {_short(g[k])}")
    if g["seed"] is not None:
        _int(g["seed"], f"{where}.seed")
    t = _keys(g["train"], _TRAIN_KEYS, f"{where}.train")
    counts = t["counts"]
    if not isinstance(counts, list) or not counts:
        raise FileFormatError(f"{where}.train.counts: expected a non-empty list of counts, got {_short(counts)}")
    n = len(counts)
    for j, c in enumerate(counts):
        _int(c, f"{where}.train.counts[{j}]", 1)
    X = t["X"]
    if not isinstance(X, list) or len(X) != n:
        raise FileFormatError(f"{where}.train.X: expected {n} positions (one per count), got {_short(X)}")
    for j, row in enumerate(X):
        _floats(row, f"{where}.train.X[{j}]")
        if len(row) != n_pos:
            raise FileFormatError(f"{where}.train.X[{j}]: holds {len(row)} coordinate(s), but field 'n_pos' "
                                  f"says {n_pos}")
    _floats(t["y_mean"], f"{where}.train.y_mean", n)
    _float(t["scatter"], f"{where}.train.scatter", 0.0)
    if _int(t["n_obs"], f"{where}.train.n_obs", 1) != sum(counts):
        raise FileFormatError(f"{where}.train.n_obs: is {t['n_obs']}, the counts sum to {sum(counts)}")
    _float(g["y_scale"], f"{where}.y_scale", 0.0, strict=True)
    _floats(g["theta"], f"{where}.theta")
    if not isinstance(g["fit_result"].get("seconds"), (int, float)):
        raise FileFormatError(f"{where}.fit_result.seconds: expected a number")


def _read_v1(cls, d: dict, basis: Basis | None, where: str, optional: Set[str] = frozenset()):
    _keys(d, _TOP_KEYS, where, optional)
    n_pos = _int(d["n_pos"], f"{where}: field 'n_pos'", 1)
    try:
        b = as_basis(basis) if basis is not None else basis_from_dict(d["basis"])
    except GpffError:
        if basis is not None:
            raise
        b = None
    except _READ_ERRORS:
        b = None
    if b is None:
        raise FileFormatError(f"{where}: field 'basis': not a stored basis (expected {{'terms': [...], "
                              f"'derivatives': ..., 'n_inputs': ...}}), got {_short(d['basis'])}")
    gps = d["gps"]
    if not isinstance(gps, list) or len(gps) != len(b):
        raise FileFormatError(f"{where}: field 'gps': expected a list of {len(b)} GPs (one per parameter "
                              f"{list(b.names)}), got {_short(gps) if not isinstance(gps, list) else len(gps)}")
    nominal = d["nominal_theta"]
    if nominal is not None:
        nominal = _floats(nominal, f"{where}: field 'nominal_theta'", len(b))
    if d["shared_fit"] is not None and not isinstance(d["shared_fit"], dict):
        raise FileFormatError(f"{where}: field 'shared_fit': expected an object or null, got {_short(d['shared_fit'])}")
    for i, g in enumerate(gps):
        _check_gp(g, f"{where}: field gps[{i}]", n_pos)
    ff = cls(b, nominal_theta=nominal)
    ff.n_pos = n_pos
    ff.shared_fit_ = d["shared_fit"]
    out = []
    for i, g in enumerate(gps):
        gw = f"{where}: field gps[{i}]"
        try:
            with np.errstate(all="ignore"):
                gp = GaussianProcess.from_dict(g)
                # the stored state must predict finite values with a non-negative std at its data
                m, sd = gp.predict(np.asarray(g["train"]["X"], float), return_std=True)
        except (GpffError,) + _READ_ERRORS as exc:
            raise FileFormatError(f"{gw}: not a valid stored GaussianProcess ({type(exc).__name__}: {exc})") from exc
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(sd)) and np.all(sd >= 0)):
            raise FileFormatError(f"{gw}: the stored state predicts non-finite values or a negative std")
        out.append(gp)
    ff.gps = out
    return ff


def _read_v2(cls, d: dict, basis: Basis | None, where: str):
    if DIGEST_KEY not in d:
        raise ChecksumError(f"{where}: missing field {DIGEST_KEY!r} (a version-2 model carries the SHA-256 digest "
                            "of its content)")
    verify_digest(d[DIGEST_KEY], json_digest(d), where)
    return _read_v1(cls, d, basis, where, optional={DIGEST_KEY})


_KIND = FileKind(_FORMAT, current=2, readers={1: _read_v1, 2: _read_v2})
