"""The machine model a diagnosis starts from and ends with.

A :class:`MachineModel` is what :class:`~gpff_opt.plant.simulator.TrialSimulator` simulates:
per axis an :class:`~gpff_opt.plant.axis.AxisPlant` (a mass–damper sampled with "zoh" or the
legacy "delta" convention, or any discrete transfer function; amplifier gain; computational
delay in samples; effects) and a discrete feedback controller, at one sampling time.  Without
effects its trials are exactly the linear loop (e = S r − S G0 f, paper eq. (10)), which the
diagnosis then uses directly (:class:`~gpff_opt.plant.fast_loop.FastLoop`).

Sample-timing convention
------------------------
Sample k at t_k = k·Ts.  The encoder reads y(k) at t_k; e(k) = r(k) − y(k) (r, y
displacements from the start position ρ; x = ρ + y); the controller outputs
u(k) = f(k) + (C e)(k).  With the computational delay τ = ``delay_samples``·Ts ≥ 0 the
amplifier holds gain·u(k) on [t_k + τ, t_{k+1} + τ).  Static, position and velocity forces
act on the machine as they are; force-constant ripple multiplies the delayed amplifier force.
The library applies the delay: measured f, u, e are used as recorded, never shifted.  Every
simulated trial starts from the model's own static equilibrium at ρ (:meth:`MachineModel.equilibrium`).
Details in :mod:`gpff_opt.plant.axis`; the file format in :mod:`gpff_opt.diagnosis.modelfile`.

Models by name
--------------
:func:`load_model` also accepts a registered name: :func:`register_model` (at run time) or the
entry-point group ``gpff_opt.diagnosis_models`` (declared by installed packages, e.g. this
project's catalogue in ``pyproject.toml``).  The library itself names no problem.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from .._validation import check_positive
from ..errors import InputError, InputTypeError, ShapeError
from ..plant.axis import AxisPlant, delay_polynomial
from ..plant.closed_loop import ClosedLoop, per_axis
from ..plant.fast_loop import FastLoop, filter_from_rest
from ..plant.lti import DiscreteTF
from ..plant.simulator import TrialSimulator
from . import modelfile as mf
from .modelfile import MODEL_FORMAT, ModelChecksumError, ModelFileError, effect_from_dict, effect_to_dict

__all__ = ["MODEL_FORMAT", "MachineModel", "Equilibrium", "FastLoop", "filter_from_rest", "load_model", "save_model", "register_model",
           "registered_models", "model_from_problem", "effect_to_dict", "effect_from_dict", "ModelFileError",
           "ModelChecksumError", "ENTRY_POINT_GROUP"]

#: entry-point group of named diagnosis models (``name = "module:function"``, the function returns a model)
ENTRY_POINT_GROUP = "gpff_opt.diagnosis_models"


@dataclass(frozen=True)
class Equilibrium:
    """Static rest of the model's loop at the start positions (what every trial starts from).

    Attributes
    ----------
    positions : ndarray, shape (n_trials, n_axes)
        Start positions ρ (m).
    y0 : ndarray, shape (n_trials, n_axes)
        Rest displacement from ρ (m): the static error is e0 = −y0 (zero with integral action).
    u0 : ndarray, shape (n_trials, n_axes)
        Rest controller output (amplifier input) holding the static force.
    """

    positions: np.ndarray
    y0: np.ndarray
    u0: np.ndarray

    @property
    def e0(self) -> np.ndarray:
        return -self.y0


# ------------------------------------------------------------------------------ the model
@dataclass(frozen=True, eq=False)
class MachineModel:
    """Axes, controllers and sampling time of a (simulated) machine.

    Parameters
    ----------
    axes : sequence of AxisPlant
        One per axis (plant, gain, delay, effects).
    controllers : sequence of DiscreteTF (or anything DiscreteTF.from_any reads)
        One feedback controller per axis (one is repeated for every axis).
    Ts : float
        Sampling time (s).
    name : str
    meta : dict
        Free annotations (kept in the model file).

    Raises
    ------
    UnstableClosedLoopError
        If the linear loop of an axis (without effects) is unstable.
    InputTypeError, InputError
        Axes or controllers of the wrong form.
    """

    axes: tuple
    controllers: tuple
    Ts: float
    name: str = ""
    meta: dict = field(default_factory=dict)
    #: loops and compiled simulators built on first use (not a parameter; reset by ``__post_init__``)
    _cache: dict[str, Any] = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self) -> None:
        axes = (self.axes,) if isinstance(self.axes, AxisPlant) else self.axes
        if not isinstance(axes, (list, tuple)) or not axes or not all(isinstance(a, AxisPlant) for a in axes):
            raise InputTypeError(f"axes: expected a non-empty sequence of AxisPlant, got {type(self.axes).__name__}")
        axes = tuple(axes)
        Ts = check_positive(self.Ts, "Ts")
        ctrls = self.controllers
        if isinstance(ctrls, dict):
            raise InputTypeError("controllers: expected one controller (DiscreteTF, python-control/scipy discrete "
                                 "system or (num, den) tuple) or a list of them, got a dict")
        ctrls = tuple(per_axis(list(ctrls) if isinstance(ctrls, (list, tuple)) and not _is_num_den(ctrls) else ctrls,
                               "controllers", n_axes=len(axes), Ts=Ts))
        for i, ax in enumerate(axes):
            if ax.tf is not None and abs(ax.tf.Ts - Ts) > 1e-9 * Ts:
                raise InputError(f"axes[{i}].tf: Ts = {ax.tf.Ts!r} differs from the model's Ts = {Ts!r}")
            for eff in ax.effects:
                eff.check(i, len(axes))
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "controllers", ctrls)
        object.__setattr__(self, "Ts", Ts)
        object.__setattr__(self, "name", str(self.name or ""))
        object.__setattr__(self, "meta", dict(self.meta or {}))
        object.__setattr__(self, "_cache", {})
        self.fast_loop()            # checks the stability of every loop

    # -- description ---------------------------------------------------------------------
    @property
    def n_axes(self) -> int:
        return len(self.axes)

    @property
    def has_effects(self) -> bool:
        return any(ax.effects for ax in self.axes)

    @property
    def delays(self) -> np.ndarray:
        """Computational delay of every axis (samples)."""
        return np.array([ax.delay for ax in self.axes])

    def closed_loop(self) -> ClosedLoop:
        """The linear loop of the axes without their effects (exact factored arithmetic; G = G0
        of :meth:`AxisPlant.linear_model`, through gain and delay).

        Returns
        -------
        ClosedLoop
            One decoupled loop per axis (S, SG0 per axis), built once and cached.
        """
        cl = self._cache.get("cl")
        if cl is None:
            cl = ClosedLoop([ax.linear_model(self.Ts) for ax in self.axes], list(self.controllers))
            self._cache["cl"] = cl
        return cl

    def fast_loop(self, params: Sequence[tuple] | None = None) -> FastLoop:
        """The linear loop as :class:`~gpff_opt.plant.fast_loop.FastLoop` (S, SG0, SGF, C per axis).

        Parameters
        ----------
        params : sequence of (mass, damping, gain), optional
            Recalibrated rigid-body values per axis (the plant kinds and delays are kept);
            default the model's own (cached).

        Returns
        -------
        FastLoop
            The linear loop without effects; the model's own one is built once and cached, one
            with ``params`` is built anew.

        Raises
        ------
        UnstableClosedLoopError
            If the loop of an axis is unstable.
        """
        if params is None:
            fl = self._cache.get("fast")
            if fl is None:
                fl = FastLoop(self.axes, self.controllers, self.Ts)
                self._cache["fast"] = fl
            return fl
        return FastLoop(self.axes, self.controllers, self.Ts, params=params)

    def with_axis(self, axis: int, **changes: Any) -> "MachineModel":
        """A copy with fields of one AxisPlant replaced (``mass``, ``damping``, ``gain``,
        ``effects``, ``delay``, …); the other fields (plant kind, delay) are kept.

        Parameters
        ----------
        axis : int
            Index of the axis to change (0-based).
        **changes
            AxisPlant fields and their new values (``mass`` in kg, ``damping`` in N·s/m,
            ``gain`` in N per unit input, ``delay`` in samples, ``effects`` a sequence).

        Returns
        -------
        MachineModel
            A new, validated model (same controllers, Ts, name and meta).

        Raises
        ------
        UnstableClosedLoopError
            If the changed axis's loop is unstable.
        """
        axes = list(self.axes)
        axes[axis] = replace(axes[axis], **changes)
        return MachineModel(tuple(axes), self.controllers, self.Ts, self.name, self.meta)

    def with_axes(self, axes: Sequence[AxisPlant]) -> "MachineModel":
        """A copy with other axes (same controllers, Ts, name, meta).

        Parameters
        ----------
        axes : sequence of AxisPlant
            The new axes, one per controller.

        Returns
        -------
        MachineModel
            A new, validated model.
        """
        return MachineModel(tuple(axes), self.controllers, self.Ts, self.name, self.meta)

    def nominal_theta(self, names: Sequence[str]) -> np.ndarray:
        """The model's feedforward parameters for basis-term names ``velocity[i]`` (d/k),
        ``acceleration[i]`` (m/k), ``jerk[i]``/``snap[i]`` (0); NaN for anything else
        (and for a "tf" plant without a nominal mass).

        Parameters
        ----------
        names : sequence of str
            Basis-term names, e.g. ``basis.names``; ``i`` is the 0-based axis index.

        Returns
        -------
        ndarray, shape (len(names),)
            Nominal θ: damping/gain for velocity terms, (mass + flexible-mode mass)/gain for
            acceleration terms, 0 for jerk and snap, NaN where the model has no value.
        """
        out = np.full(len(names), np.nan)
        for j, nm in enumerate(names):
            for kind in ("velocity", "acceleration", "jerk", "snap"):
                if nm.startswith(kind + "[") and nm.endswith("]"):
                    try:
                        i = int(nm[len(kind) + 1:-1])
                    except ValueError:
                        continue
                    if 0 <= i < self.n_axes:
                        ax = self.axes[i]
                        if ax.mass is None:
                            continue
                        m = ax.mass + sum(getattr(e, "m2", 0.0) for e in ax.effects
                                          if type(e).__name__ == "FlexibleMode")
                        out[j] = {"velocity": ax.damping / ax.gain, "acceleration": m / ax.gain}.get(kind, 0.0)
        return out

    # -- timing and rest -------------------------------------------------------------------
    def delayed_input(self, u: np.ndarray, axis: int, u_rest: Any = None) -> np.ndarray:
        """u_τ(k): the amplifier input as it acts after the computational delay of ``axis``.

        Linear interpolation between samples for a fractional delay,
        u_τ(k) = (1 − α) u(k − n) + α u(k − n − 1) (exact for the "delta" and "tf" kinds; for
        "zoh" the force-equivalent sequence — the simulator splits the hold exactly).  Before
        k = 0 the input is ``u_rest`` (the equilibrium's u0; default 0).

        Parameters
        ----------
        u : ndarray, shape (N,) or (N, n_b)
        axis : int
        u_rest : float or ndarray, shape (n_b,), optional

        Returns
        -------
        ndarray, same shape as ``u``
        """
        u = np.asarray(u, float)
        p = delay_polynomial(self.axes[axis].delay)
        if p.size == 1 and p[0] == 1.0:
            return u.copy()
        ur = 0.0 if u_rest is None else np.asarray(u_rest, float)
        out = p[0] * u
        for j in range(1, p.size):
            if p[j] == 0.0:
                continue
            sh = np.empty_like(u)
            sh[:j] = ur
            sh[j:] = u[:-j] if j < u.shape[0] else sh[j:]
            out = out + p[j] * sh
        return out

    def _machine(self) -> Any:
        sim = self._cache.get("machine")
        if sim is None:
            from ..plant.simulator import _Machine

            sim = _Machine(list(self.axes), list(self.controllers), self.Ts)
            self._cache["machine"] = sim
        return sim

    def equilibrium(self, positions: Any) -> Equilibrium:
        """The static rest of the loop (with the effects) at start positions ρ.

        Parameters
        ----------
        positions : array_like, shape (n_trials, n_axes) or (n_axes,)

        Returns
        -------
        Equilibrium
            y0 = 0 and u0 = F(ρ)/k with integral action; otherwise the static error.

        Raises
        ------
        InputError
            If the loop has no static equilibrium there.
        """
        P = np.atleast_2d(np.asarray(positions, float))
        if P.shape[1] != self.n_axes:
            raise ShapeError(f"positions: expected shape (n_trials, {self.n_axes}), got {P.shape}")
        y0, u0 = np.zeros_like(P), np.zeros_like(P)
        if self.has_effects:
            rs = self._machine().rest_solver()
            for b, p in enumerate(P):
                y0[b], u0[b] = rs.solve(p)
        return Equilibrium(P, y0, u0)

    # -- simulation ------------------------------------------------------------------------
    def simulate(self, r: np.ndarray, f: np.ndarray, positions: np.ndarray,
                 select: np.ndarray | None = None, exact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free trials of this model, each from the equilibrium at its ρ.

        Parameters
        ----------
        r, f : ndarray, shape (N, n_trials, n_axes)
            References (m, displacement from the start) and feedforward (controller-output
            units, as recorded: the model applies the delay).
        positions : ndarray, shape (n_trials, n_axes)
            Start positions ρ (m).
        select : ndarray of bool, shape (n_trials,), optional
            Simulate only these trials (the others are returned as zeros) when the model
            has effects; a linear model always simulates all (it costs no more).
        exact : bool
            Linear model only: use :class:`~gpff_opt.plant.closed_loop.ClosedLoop` (exact
            factored arithmetic) instead of :class:`FastLoop`.

        Returns
        -------
        e, u : ndarray, shape (N, n_trials, n_axes)
            Error r − y (m) and controller output u.
        """
        N, nb, n = r.shape
        if n != self.n_axes or f.shape != r.shape or positions.shape != (nb, n):
            raise ShapeError(f"simulate: expected r, f of shape (N, n_trials, {self.n_axes}) and positions "
                             f"(n_trials, {self.n_axes}); got {r.shape}, {f.shape}, {positions.shape}")
        e = np.zeros_like(r)
        u = np.zeros_like(r)
        if not self.has_effects and not exact:
            return self.fast_loop().simulate(r, f)
        if not self.has_effects:
            cl = self.closed_loop()
            for i in range(n):
                e[:, :, i] = cl.filter_sensitivity(r[:, :, i], i) - cl.filter_process_sensitivity(f[:, :, i], i)
                u[:, :, i] = f[:, :, i] + cl.controller(i).lsim(e[:, :, i])
            return e, u
        sim = self._cache.get("sim")
        if sim is None:
            sim = TrialSimulator(list(self.axes), list(self.controllers), r[:, 0, :], self.Ts,
                                 position=positions[0])
            self._cache["sim"] = sim
        for b in range(nb):
            if select is not None and not select[b]:
                continue
            rec = sim.at(positions[b], r[:, b, :])(f[:, b, :])
            e[:, b, :] = rec.e
            u[:, b, :] = rec.u
        return e, u

    def trial(self, r: Any, position: Any, noise_std: Any = 0.0, seed: Any = None) -> TrialSimulator:
        """A :class:`~gpff_opt.plant.trial.Trial` of this model (with its effects), e.g. to
        re-run ILCBF (:func:`gpff_opt.tuning.learn`) on the model a diagnosis found.

        Parameters
        ----------
        r : array_like, shape (N, n_axes) or (N,)
            Reference displacement from the start position (m).
        position : array_like, shape (n_axes,)
            Start position ρ (m).
        noise_std : float or array_like, shape (n_axes,)
            Std of white measurement noise on each measured output (m); default 0.
        seed : int, numpy Generator or None
            Seed of the noise generator.

        Returns
        -------
        TrialSimulator
            Trials ``sim(f, theta=None)`` of this model's axes (with effects) and controllers.
        """
        return TrialSimulator(list(self.axes), list(self.controllers), r, self.Ts, position=position,
                              noise_std=noise_std, seed=seed)

    # -- files -------------------------------------------------------------------------------
    def to_dict(self, checksum: bool = True) -> dict:
        """The version-2 model document (:mod:`gpff_opt.diagnosis.modelfile`).

        Parameters
        ----------
        checksum : bool
            Include the document's SHA-256 (``sha256`` field; default True).

        Returns
        -------
        dict
            JSON-ready model document (``gpff-model`` version 2).
        """
        return mf.model_to_dict(self.axes, self.controllers, self.Ts, self.name, self.meta, with_checksum=checksum)

    @classmethod
    def from_dict(cls, d: Any, where: str = "model") -> "MachineModel":
        """A model from a version-2 (or version-1) document, every field validated.

        Parameters
        ----------
        d : dict
            The model document, e.g. from :meth:`to_dict` or a parsed model file.
        where : str
            Name of the document in error messages (default ``"model"``).

        Returns
        -------
        MachineModel

        Raises
        ------
        ModelFileError
            Naming the first field that is missing, of the wrong type or out of range.
        ModelChecksumError
            If ``sha256`` is present and does not match.
        UnstableClosedLoopError
            If the loop of an axis is unstable.
        """
        parts = mf.model_parts_from_dict(d, where)
        return cls._from_parts(parts, where)

    @classmethod
    def _from_parts(cls, parts: dict, where: str) -> "MachineModel":
        from ..errors import UnstableClosedLoopError

        try:
            return cls(parts["axes"], parts["controllers"], parts["Ts"], parts["name"], parts["meta"])
        except UnstableClosedLoopError as exc:
            raise UnstableClosedLoopError(f"{where}: {exc}") from exc

    def save(self, path: str | os.PathLike, checksum: bool = True) -> str:
        """Write the model as JSON (``gpff-model`` version 2, with its SHA-256); returns the path.

        Parameters
        ----------
        path : str or os.PathLike
            File to write (``.json``); missing parent directories are created.
        checksum : bool
            Include the document's SHA-256 (default True).

        Returns
        -------
        str
            The path written.

        Raises
        ------
        InputError
            If ``path`` is a directory.
        """
        return mf.write_model_file(self.to_dict(checksum), path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MachineModel":
        """Read a model file (version 2 or 1), validated field by field and checksum-verified.

        Parameters
        ----------
        path : str or os.PathLike
            A model file written by :meth:`save` (or by hand, see :mod:`gpff_opt.diagnosis.modelfile`).

        Returns
        -------
        MachineModel

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        ModelFileError
            If it is not UTF-8 JSON of the schema (naming the field); :class:`ModelChecksumError`
            if its checksum does not match.
        """
        return cls._from_parts(mf.read_model_file(path), str(path))

    @classmethod
    def from_simulator(cls, sim: TrialSimulator, name: str = "") -> "MachineModel":
        """The model of a :class:`TrialSimulator` (its axes, controllers and Ts).

        Parameters
        ----------
        sim : TrialSimulator
            The simulator; its reference, start position and noise are not part of the model.
        name : str
            Name of the model (default empty).

        Returns
        -------
        MachineModel
        """
        return cls(tuple(sim.plant_axes), tuple(sim.controllers), sim.Ts, name)

    def __repr__(self) -> str:
        eff = [[type(e).__name__ for e in ax.effects] for ax in self.axes]
        kinds = [ax.discretisation for ax in self.axes]
        return (f"MachineModel(name={self.name!r}, n_axes={self.n_axes}, Ts={self.Ts!r}, plants={kinds}, "
                f"delays={self.delays.tolist()}, effects={eff})")


def _is_num_den(obj: Any) -> bool:
    """A (num, den) tuple of coefficient lists (one controller), not a per-axis sequence."""
    return (isinstance(obj, tuple) and len(obj) == 2
            and all(isinstance(c, (list, np.ndarray)) and not isinstance(c, DiscreteTF) for c in obj))


def save_model(model: MachineModel, path: str | os.PathLike, checksum: bool = True) -> str:
    """Write ``model`` to a JSON model file (:meth:`MachineModel.save`).

    Parameters
    ----------
    model : MachineModel
        The model to write.
    path : str or os.PathLike
        File to write (``.json``); missing parent directories are created.
    checksum : bool
        Include the document's SHA-256 (default True).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    InputTypeError
        If ``model`` is not a MachineModel.
    """
    if not isinstance(model, MachineModel):
        raise InputTypeError(f"model: expected a MachineModel, got {type(model).__name__}")
    return model.save(path, checksum)


# ------------------------------------------------------------------------------ names
_REGISTRY: dict[str, Callable[[], Any]] = {}


def register_model(name: str, factory: Callable[[], Any]) -> None:
    """Make ``load_model(name)`` call ``factory()`` (returning a MachineModel, a TrialSimulator
    or ``(axes, controllers, Ts)``)."""
    if not isinstance(name, str) or not name:
        raise InputTypeError(f"name: expected a non-empty string, got {name!r}")
    if not callable(factory):
        raise InputTypeError(f"factory: expected a callable, got {type(factory).__name__}")
    _REGISTRY[name] = factory


def _entry_points() -> dict:
    from importlib.metadata import entry_points

    try:
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # a broken installed distribution must not break model loading by file
        return {}


def registered_models() -> list[str]:
    """Names :func:`load_model` resolves (registered at run time or by entry points)."""
    return sorted(set(_REGISTRY) | set(_entry_points()))


def _as_model(obj: Any, name: str) -> MachineModel:
    if isinstance(obj, MachineModel):
        return obj
    if isinstance(obj, TrialSimulator):
        return MachineModel.from_simulator(obj, name)
    if isinstance(obj, tuple) and len(obj) == 3:
        return MachineModel(tuple(obj[0]), tuple(obj[1]) if isinstance(obj[1], (list, tuple)) else obj[1],
                            obj[2], name)
    raise InputTypeError(f"model {name!r}: its factory returned a {type(obj).__name__}; expected a MachineModel, "
                         "a TrialSimulator or (axes, controllers, Ts)")


def model_from_problem(name: str) -> MachineModel:
    """The model registered under ``name`` (:func:`register_model` or the entry-point group
    ``gpff_opt.diagnosis_models``; the project's catalogue problems declare theirs)."""
    if name in _REGISTRY:
        return _as_model(_REGISTRY[name](), name)
    eps = _entry_points()
    if name in eps:
        return _as_model(eps[name].load()(), name)
    known = registered_models()
    raise InputError(f"model: {name!r} is neither a model file nor a registered model name"
                     + (f" (registered: {', '.join(known)})" if known else
                        " (no names registered; pass a MachineModel or a .json model file, or install the package "
                        "so that its catalogue's entry points are visible)"))


def load_model(spec: Any) -> MachineModel:
    """A model from a :class:`MachineModel`, a model file (``.json``, see
    :mod:`gpff_opt.diagnosis.modelfile`), a registered name or a :class:`TrialSimulator`.

    Parameters
    ----------
    spec : MachineModel, str, os.PathLike or TrialSimulator
        A model (returned as is), a path (read by :meth:`MachineModel.load` when it ends in
        ``.json`` or exists), a name of :func:`registered_models`, or a simulator.

    Returns
    -------
    MachineModel

    Raises
    ------
    InputError
        If a string is neither an existing model file nor a registered name.
    InputTypeError
        If ``spec`` is of another type.
    """
    if isinstance(spec, MachineModel):
        return spec
    if isinstance(spec, TrialSimulator):
        return MachineModel.from_simulator(spec)
    if isinstance(spec, (str, os.PathLike)):
        s = str(spec)
        if s.endswith(".json") or os.path.exists(s):
            return MachineModel.load(s)
        return model_from_problem(s)
    raise InputTypeError(f"model: expected a MachineModel, a model file or a registered name, got {type(spec).__name__}")

