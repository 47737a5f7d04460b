"""The diagnosis model file: schema ``gpff-model`` version 2 (JSON), validated field by field.

Version 2 (written by :func:`gpff_opt.diagnosis.save_model`)::

    {"format": "gpff-model", "version": 2, "name": "stage", "Ts": 1.25e-4,
     "axes": [{"plant": {"type": "mass-damper", "mass": 2.0, "damping": 10.0, "gain": 1.0,
                         "discretisation": "zoh"},
               "delay_samples": 1.0,
               "controller": {"num": [kp + kd/Ts, -kd/Ts], "den": [1.0]},
               "effects": []}],
     "meta": {},
     "sha256": "<hex SHA-256 of the document without this key>"}

Sample-timing convention (see :mod:`gpff_opt.plant.axis`): sample k at t_k = k·Ts; the encoder
reads y(k) at t_k, e(k) = r(k) − y(k) (r, y displacements from the start position ρ),
u(k) = f(k) + (C e)(k); the amplifier holds gain·u(k) on [t_k + τ, t_{k+1} + τ) with
τ = ``delay_samples``·Ts ≥ 0 (integer or fractional).  Static, position and velocity forces act
on the machine as they are; force-constant ripple multiplies the delayed amplifier force.
Every trial starts from the model's static equilibrium at ρ.

Fields per axis:

* ``plant``: ``{"type": "mass-damper", "mass" kg > 0, "damping" N·s/m ≥ 0, "gain" > 0,
  "discretisation": "zoh" | "delta"}`` — "zoh" the exact ZOH of gain/(m s² + d s) (y(k+1) is the
  first sample that sees u(k)), "delta" the legacy δ = (1 − q⁻¹)/Ts plant (y(k) responds within
  sample k; what version-1 files mean); or ``{"type": "tf", "num": [...], "den": [...],
  "gain": 1.0}``, any discrete force→position transfer function in ascending powers of q⁻¹
  (den[0] ≠ 0) applied to the delayed force as written (a ZOH plant from c2d has num[0] = 0;
  one that is exactly the ZOH of 1/(m s² + d s) is read as the "zoh" mass-damper with that mass and
  damping, so that a diagnosis can recalibrate them);
  the factored form ``"tf_gain", "num_factors", "den_factors"`` is written on save (lossless).
* ``delay_samples``: τ/Ts ≥ 0 (default 0).
* ``controller``: ``{"num": [...], "den": [...]}`` in ascending powers of q⁻¹ (PD, PI, PID,
  lead-lag, notches: anything proper and causal), or the factored form ``{"gain",
  "num_factors", "den_factors"}`` (written on save: it keeps the loop's accuracy and loads
  bit-identically).
* ``effects``: list of ``{"type": <class name>, <parameters>}`` (the effects of
  :mod:`gpff_opt.plant.effects` and :mod:`gpff_opt.plant.machine_effects`).

``sha256`` is optional (hand-written files have none); when present it must equal the SHA-256 of
``json.dumps(doc_without_sha256, sort_keys=True, separators=(',', ':'), allow_nan=False)``
encoded as UTF-8, else the file is refused (:class:`ModelChecksumError`).

Version 1 (``"format": "gpff-model-1"``: axes with mass/damping/gain/effects, a separate
``controllers`` list in factored form) still loads, as δ plants without delay.

Every field is checked before use; a problem raises :class:`ModelFileError` (an
:class:`~gpff_opt.errors.InputError`) whose message names the field, e.g.
``model.json: axes[0].plant.mass: expected a number > 0, got 'two'``.
"""

from __future__ import annotations

import inspect
import json
import math
import numbers
import os
from pathlib import Path
from typing import Any, NoReturn


from ..errors import FileFormatError, GpffError, InputError
from ..fileformat import json_digest, parse_json
from ..plant import effects as pe
from ..plant import machine_effects as me
from ..plant.axis import MAX_DELAY_SAMPLES, AxisPlant, rigid_body_of
from ..plant.lti import DiscreteTF

__all__ = ["MODEL_FORMAT", "MODEL_VERSION", "MODEL_FORMAT_V1", "ModelFileError", "ModelChecksumError",
           "model_to_dict", "model_parts_from_dict", "write_model_file", "read_model_file", "checksum",
           "effect_to_dict", "effect_from_dict", "controller_to_dict", "controller_from_dict"]

MODEL_FORMAT = "gpff-model"
MODEL_VERSION = 2
MODEL_FORMAT_V1 = "gpff-model-1"
#: largest model file read (bytes)
MAX_FILE_BYTES = 50_000_000


class ModelFileError(InputError):
    """A diagnosis model file (or dict) that does not follow the schema; names the field."""


class ModelChecksumError(ModelFileError):
    """The file's ``sha256`` does not match its content (changed after it was written)."""


# ------------------------------------------------------------------------------ field checks
def _fail(where: str, msg: str) -> NoReturn:
    raise ModelFileError(f"{where}: {msg}")


def _obj(v: Any, where: str) -> dict:
    if not isinstance(v, dict):
        _fail(where, f"expected an object, got {_show(v)}")
    return v


def _show(v: Any) -> str:
    s = repr(v)
    return (s[:60] + "…") if len(s) > 60 else s + f" ({type(v).__name__})"


def _number(v: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        _fail(where, f"expected a number, got {_show(v)}")
    x = float(v)
    if not math.isfinite(x):
        _fail(where, f"expected a finite number, got {v!r}")
    if positive and not x > 0:
        _fail(where, f"expected a number > 0, got {v!r}")
    if nonneg and not x >= 0:
        _fail(where, f"expected a number >= 0, got {v!r}")
    return x


def _int_or_none(v: Any, where: str) -> int | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        _fail(where, f"expected an integer or null, got {_show(v)}")
    return int(v)


def _numlist(v: Any, where: str, *, min_len: int = 1) -> list[float]:
    if not isinstance(v, list):
        _fail(where, f"expected a list of numbers, got {_show(v)}")
    if len(v) < min_len:
        _fail(where, f"expected at least {min_len} number(s), got {len(v)}")
    return [_number(x, f"{where}[{j}]") for j, x in enumerate(v)]


def _get(d: dict, key: str, where: str, default: Any = ...) -> Any:
    if key in d:
        return d[key]
    if default is ...:
        _fail(where, f"missing field {key!r}")
    return default


def _no_extra(d: dict, allowed: set, where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        _fail(where, f"unknown field(s) {extra}; expected only {sorted(allowed)}")


# ------------------------------------------------------------------------------ effects
def _profile_to_dict(p: Any) -> dict | None:
    if p is None:
        return None
    if isinstance(p, pe.Polynomial):
        return {"type": "Polynomial", "coeffs": p.coeffs.tolist(), "center": p.center}
    if isinstance(p, pe.Sinusoid):
        return {"type": "Sinusoid", "amplitude": p.amplitude, "pitch": p.pitch, "phase": p.phase}
    if isinstance(p, pe.Tabulated):
        return {"type": "Tabulated", "grid": p.grid.tolist(), "values": p.values.tolist()}
    raise InputError(f"profile: a {type(p).__name__} cannot be saved (Polynomial, Sinusoid, Tabulated only)")


def _profile_from_dict(d: Any, where: str) -> Any:
    if d is None:
        return None
    d = _obj(d, where)
    kind = _get(d, "type", where)
    if kind == "Polynomial":
        return pe.Polynomial(_numlist(_get(d, "coeffs", where), f"{where}.coeffs"),
                             _number(d.get("center", 0.0), f"{where}.center"))
    if kind == "Sinusoid":
        return pe.Sinusoid(_number(_get(d, "amplitude", where), f"{where}.amplitude"),
                           _number(_get(d, "pitch", where), f"{where}.pitch", positive=True),
                           _number(d.get("phase", 0.0), f"{where}.phase"))
    if kind == "Tabulated":
        return pe.Tabulated(_numlist(_get(d, "grid", where), f"{where}.grid", min_len=2),
                            _numlist(_get(d, "values", where), f"{where}.values", min_len=2))
    _fail(f"{where}.type", f"unknown profile type {kind!r} (Polynomial, Sinusoid, Tabulated)")


#: effects of plant.machine_effects saved by their constructor arguments (all numbers)
_PLAIN_EFFECTS = {c.__name__: c for c in (me.CoggingForce, me.CableForce, me.CoggingFromRest, me.SignedCoulomb,
                                          me.StribeckFriction, me.InputDelay, me.CableSlab, me.FlexibleMode,
                                          me.QuadraticDrag, me.ActuatorHysteresis)}
_PERIODIC = ("ForceConstantRipple", "Cogging")
EFFECT_TYPES = sorted([*_PERIODIC, "CoulombFriction", "DampingChange", "PositionDependentMass", "CrossAxisCoupling",
                       *_PLAIN_EFFECTS])


def effect_to_dict(eff: pe.Effect) -> dict:
    """A JSON-able description of a plant effect (see the module docstring)."""
    name = type(eff).__name__
    if type(eff) is pe.ForceConstantRipple or type(eff) is pe.Cogging:  # _PERIODIC
        return {"type": name, "amplitude": eff.profile.amplitude, "pitch": eff.profile.pitch,
                "phase": eff.profile.phase, "of_axis": eff.of_axis, "schedule": eff.schedule}
    if type(eff) is pe.CoulombFriction:
        return {"type": name, "force": eff.force, "v_eps": eff.v_eps}
    if type(eff) is pe.DampingChange:
        return {"type": name, "delta": eff.delta, "profile": _profile_to_dict(eff.profile),
                "of_axis": eff.of_axis, "schedule": eff.schedule}
    if type(eff) is pe.PositionDependentMass:
        return {"type": name, "profile": _profile_to_dict(eff.profile), "of_axis": eff.of_axis,
                "schedule": eff.schedule}
    if type(eff) is pe.CrossAxisCoupling:
        return {"type": name, "source_axis": eff.source_axis, "coefficient": eff.coefficient}
    if name in _PLAIN_EFFECTS and type(eff) is _PLAIN_EFFECTS[name]:
        params = inspect.signature(type(eff).__init__).parameters
        return {"type": name, **{k: float(getattr(eff, k)) for k in params if k != "self"}}
    raise InputError(f"effect: a {name} cannot be saved to a model file; supported: {EFFECT_TYPES}")


def _schedule(v: Any, where: str) -> str:
    if v not in ("position", "start"):
        _fail(where, f"expected 'position' or 'start', got {_show(v)}")
    return v


def effect_from_dict(d: Any, where: str = "effect") -> pe.Effect:
    """Inverse of :func:`effect_to_dict`; every field checked (:class:`ModelFileError` naming it)."""
    d = _obj(d, where)
    kind = _get(d, "type", where)
    if not isinstance(kind, str) or kind not in EFFECT_TYPES:
        _fail(f"{where}.type", f"unknown effect type {_show(kind)}; expected one of {EFFECT_TYPES}")
    w = f"{where} ({kind})"

    def num(key: str, default: Any = ..., **kw: Any) -> float:
        return _number(_get(d, key, w, default), f"{where}.{key}", **kw)

    try:
        if kind in _PERIODIC:
            _no_extra(d, {"type", "amplitude", "pitch", "phase", "of_axis", "schedule"}, w)
            return getattr(pe, kind)(num("amplitude"), num("pitch", positive=True), num("phase", 0.0),
                                     of_axis=_int_or_none(d.get("of_axis"), f"{where}.of_axis"),
                                     schedule=_schedule(d.get("schedule", "position"), f"{where}.schedule"))
        if kind == "CoulombFriction":
            _no_extra(d, {"type", "force", "v_eps"}, w)
            return pe.CoulombFriction(num("force", nonneg=True), num("v_eps", positive=True))
        if kind == "DampingChange":
            _no_extra(d, {"type", "delta", "profile", "of_axis", "schedule"}, w)
            return pe.DampingChange(num("delta"), _profile_from_dict(d.get("profile"), f"{where}.profile"),
                                    of_axis=_int_or_none(d.get("of_axis"), f"{where}.of_axis"),
                                    schedule=_schedule(d.get("schedule", "position"), f"{where}.schedule"))
        if kind == "PositionDependentMass":
            _no_extra(d, {"type", "profile", "of_axis", "schedule"}, w)
            return pe.PositionDependentMass(_profile_from_dict(_get(d, "profile", w), f"{where}.profile"),
                                            of_axis=_int_or_none(d.get("of_axis"), f"{where}.of_axis"),
                                            schedule=_schedule(d.get("schedule", "position"), f"{where}.schedule"))
        if kind == "CrossAxisCoupling":
            _no_extra(d, {"type", "source_axis", "coefficient"}, w)
            src = _int_or_none(_get(d, "source_axis", w), f"{where}.source_axis")
            if src is None:
                _fail(f"{where}.source_axis", "expected an integer axis index, got null")
            return pe.CrossAxisCoupling(src, num("coefficient"))
        cls = _PLAIN_EFFECTS[kind]
        params = {k: p for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}
        _no_extra(d, {"type", *params}, w)
        kw = {}
        for k, p in params.items():
            kw[k] = num(k) if p.default is inspect.Parameter.empty else num(k, p.default)
        return cls(**kw)
    except ModelFileError:
        raise
    except GpffError as exc:
        raise ModelFileError(f"{where} ({kind}): {exc}") from exc


# ------------------------------------------------------------------------------ controllers and plants
def controller_to_dict(C: DiscreteTF) -> dict:
    """The factored form (ascending q⁻¹; loads bit-identically)."""
    g, num, den = C.factors()
    return {"gain": g, "num_factors": [f.tolist() for f in num], "den_factors": [f.tolist() for f in den]}


def _factor_list(v: Any, where: str) -> list[list[float]]:
    if not isinstance(v, list):
        _fail(where, f"expected a list of polynomials (lists of numbers), got {_show(v)}")
    return [_numlist(f, f"{where}[{j}]") for j, f in enumerate(v)]


def controller_from_dict(d: Any, Ts: float, where: str = "controller") -> DiscreteTF:
    """A controller from ``{"num", "den"}`` (ascending q⁻¹) or ``{"gain", "num_factors", "den_factors"}``."""
    if isinstance(d, list):
        _fail(where, "expected an object {'num': [...], 'den': [...]} (ascending powers of q^-1) or the factored "
                     f"form {{'gain', 'num_factors', 'den_factors'}}, got a list {_show(d)}")
    d = _obj(d, where)
    try:
        if "num" in d or "den" in d:
            _no_extra(d, {"num", "den"}, where)
            num = _numlist(_get(d, "num", where), f"{where}.num")
            den = _numlist(_get(d, "den", where), f"{where}.den")
            if not any(den):
                _fail(f"{where}.den", "expected a non-zero denominator")
            if den[0] == 0.0 and not (num[0] == 0.0):
                _fail(f"{where}.den", "den[0] = 0: the controller is not causal in q^-1 (ascending powers of q^-1 "
                                      "are expected, den[0] the coefficient of q^0)")
            return DiscreteTF(num, den, Ts)
        if "num_factors" in d or "den_factors" in d or "gain" in d:
            _no_extra(d, {"gain", "num_factors", "den_factors"}, where)
            return DiscreteTF.from_factors(_factor_list(_get(d, "num_factors", where), f"{where}.num_factors"),
                                           _factor_list(_get(d, "den_factors", where), f"{where}.den_factors"),
                                           Ts, gain=_number(_get(d, "gain", where), f"{where}.gain"))
    except ModelFileError:
        raise
    except GpffError as exc:
        raise ModelFileError(f"{where}: {exc}") from exc
    _fail(where, f"expected 'num'/'den' or 'gain'/'num_factors'/'den_factors', got fields {sorted(d)}")


def _plant_to_dict(ax: AxisPlant) -> dict:
    if ax.tf is not None:  # the plant of kind "tf" (AxisPlant: tf given ⇔ kind "tf")
        g, num, den = ax.tf.factors()
        out = {"type": "tf", "tf_gain": g, "num_factors": [f.tolist() for f in num],
               "den_factors": [f.tolist() for f in den], "gain": ax.gain}
        if ax.mass is not None:
            out["mass"] = ax.mass
            out["damping"] = ax.damping
        return out
    return {"type": "mass-damper", "mass": ax.mass, "damping": ax.damping, "gain": ax.gain,
            "discretisation": ax.discretisation}


def _plant_parts(d: Any, Ts: float, where: str) -> dict:
    d = _obj(d, where)
    kind = _get(d, "type", where)
    if kind == "mass-damper":
        _no_extra(d, {"type", "mass", "damping", "gain", "discretisation"}, where)
        disc = _get(d, "discretisation", where, "zoh")
        if disc not in ("zoh", "delta"):
            _fail(f"{where}.discretisation", f"expected 'zoh' or 'delta', got {_show(disc)}")
        return {"mass": _number(_get(d, "mass", where), f"{where}.mass", positive=True),
                "damping": _number(d.get("damping", 0.0), f"{where}.damping", nonneg=True),
                "gain": _number(d.get("gain", 1.0), f"{where}.gain", positive=True),
                "discretisation": disc, "tf": None}
    if kind == "tf":
        _no_extra(d, {"type", "num", "den", "gain", "tf_gain", "num_factors", "den_factors", "mass", "damping"}, where)
        try:
            if "num" in d or "den" in d:
                num = _numlist(_get(d, "num", where), f"{where}.num")
                den = _numlist(_get(d, "den", where), f"{where}.den")
                if not any(den) or (den[0] == 0.0 and num[0] != 0.0):
                    _fail(f"{where}.den", "expected den[0] != 0 (ascending powers of q^-1; a causal plant)")
                tf = DiscreteTF(num, den, Ts)
            else:
                tf = DiscreteTF.from_factors(_factor_list(_get(d, "num_factors", where), f"{where}.num_factors"),
                                             _factor_list(_get(d, "den_factors", where), f"{where}.den_factors"),
                                             Ts, gain=_number(_get(d, "tf_gain", where), f"{where}.tf_gain"))
        except ModelFileError:
            raise
        except GpffError as exc:
            raise ModelFileError(f"{where}: {exc}") from exc
        mass = d.get("mass")
        gain = _number(d.get("gain", 1.0), f"{where}.gain", positive=True)
        rigid = rigid_body_of(tf, Ts) if mass is None else None
        if rigid is not None:
            # the sampled rigid body gain/(m s² + d s) of c2d: the "zoh" mass-damper (mass and
            # damping then known, so the diagnosis can recalibrate them)
            return {"mass": rigid[0] / gain, "damping": rigid[1] / gain, "gain": gain, "discretisation": "zoh",
                    "tf": None}
        return {"mass": None if mass is None else _number(mass, f"{where}.mass", positive=True),
                "damping": _number(d.get("damping", 0.0), f"{where}.damping", nonneg=True),
                "gain": _number(d.get("gain", 1.0), f"{where}.gain", positive=True), "discretisation": "tf", "tf": tf}
    _fail(f"{where}.type", f"expected 'mass-damper' or 'tf', got {_show(kind)}")


# ------------------------------------------------------------------------------ documents
def checksum(doc: dict) -> str:
    """Hex SHA-256 of ``doc`` without its ``sha256`` key (canonical JSON, see the module docstring;
    the one digest of :func:`gpff_opt.fileformat.json_digest`)."""
    return json_digest(doc, "sha256")


def model_to_dict(axes: Any, controllers: Any, Ts: float, name: str, meta: dict, with_checksum: bool = True) -> dict:
    """The version-2 document of a model's parts."""
    doc = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "name": name, "Ts": Ts,
           "axes": [{"plant": _plant_to_dict(ax), "delay_samples": ax.delay, "controller": controller_to_dict(C),
                     "effects": [effect_to_dict(e) for e in ax.effects]} for ax, C in zip(axes, controllers)],
           "meta": meta}
    try:
        json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(f"meta: expected JSON-able annotations without NaN/inf ({exc})") from exc
    if with_checksum:
        doc["sha256"] = checksum(doc)
    return doc


def _effects(v: Any, where: str) -> tuple:
    if v is None:
        return ()
    if not isinstance(v, list):
        _fail(where, f"expected a list of effect objects, got {_show(v)}")
    return tuple(effect_from_dict(e, f"{where}[{j}]") for j, e in enumerate(v))


def model_parts_from_dict(d: Any, where: str = "model") -> dict:
    """Validate a version-2 (or version-1) document; returns the parts of a MachineModel:
    ``axes`` (tuple of AxisPlant), ``controllers`` (tuple of DiscreteTF), ``Ts``, ``name``, ``meta``.

    Raises
    ------
    ModelFileError
        Naming the first field that is missing, of the wrong type or out of range.
    ModelChecksumError
        If ``sha256`` is present and does not match.
    """
    d = _obj(d, where)
    fmt = d.get("format")
    if fmt == MODEL_FORMAT_V1:
        return _parts_v1(d, where)
    if fmt != MODEL_FORMAT:
        _fail(f"{where}: format", f"expected {MODEL_FORMAT!r} (or {MODEL_FORMAT_V1!r}), got {_show(fmt)}")
    version = d.get("version")
    if isinstance(version, bool) or version != MODEL_VERSION:
        _fail(f"{where}: version", f"expected {MODEL_VERSION} (this library reads versions 1 and 2), got {_show(version)}")
    if "sha256" in d:
        sha = d["sha256"]
        if not isinstance(sha, str):
            _fail(f"{where}: sha256", f"expected a hex string, got {_show(sha)}")
        try:
            actual = checksum(d)
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{where}: cannot compute the checksum ({exc})") from exc
        if sha.lower() != actual:
            raise ModelChecksumError(f"{where}: sha256: the file's checksum {sha[:16]}… does not match its content "
                                     f"({actual[:16]}…); it was changed after it was written")
    _no_extra(d, {"format", "version", "name", "Ts", "axes", "meta", "sha256"}, where)
    Ts = _number(_get(d, "Ts", where), f"{where}: Ts", positive=True)
    name = d.get("name", "")
    if not isinstance(name, str):
        _fail(f"{where}: name", f"expected a string, got {_show(name)}")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        _fail(f"{where}: meta", f"expected an object, got {_show(meta)}")
    axs = _get(d, "axes", where)
    if not isinstance(axs, list) or not axs:
        _fail(f"{where}: axes", f"expected a non-empty list of axis objects, got {_show(axs)}")
    axes, ctrls = [], []
    for i, a in enumerate(axs):
        wa = f"{where}: axes[{i}]"
        a = _obj(a, wa)
        _no_extra(a, {"plant", "delay_samples", "controller", "effects"}, wa)
        parts = _plant_parts(_get(a, "plant", wa), Ts, f"{wa}.plant")
        delay = _number(a.get("delay_samples", 0.0), f"{wa}.delay_samples", nonneg=True)
        if delay > MAX_DELAY_SAMPLES:
            _fail(f"{wa}.delay_samples", f"expected at most {MAX_DELAY_SAMPLES:g} samples, got {delay!r}")
        effects = _effects(a.get("effects", []), f"{wa}.effects")
        try:
            axes.append(AxisPlant(parts["mass"], parts["damping"], parts["gain"], effects, parts["discretisation"],
                                  delay, parts["tf"]))
        except GpffError as exc:
            raise ModelFileError(f"{wa}: {exc}") from exc
        ctrls.append(controller_from_dict(_get(a, "controller", wa), Ts, f"{wa}.controller"))
    return {"axes": tuple(axes), "controllers": tuple(ctrls), "Ts": Ts, "name": name, "meta": meta}


def _parts_v1(d: dict, where: str) -> dict:
    """Version 1: {"format": "gpff-model-1", "Ts", "axes": [{mass, damping, gain, effects}], "controllers": [...]}."""
    Ts = _number(_get(d, "Ts", where), f"{where}: Ts", positive=True)
    axs = _get(d, "axes", where)
    if not isinstance(axs, list) or not axs:
        _fail(f"{where}: axes", f"expected a non-empty list of axis objects, got {_show(axs)}")
    cs = _get(d, "controllers", where)
    if not isinstance(cs, list):
        _fail(f"{where}: controllers", f"expected a list with one controller object per axis, got {_show(cs)}")
    if len(cs) != len(axs):
        _fail(f"{where}: controllers", f"expected {len(axs)} controllers (one per axis), got {len(cs)}")
    axes = []
    for i, a in enumerate(axs):
        wa = f"{where}: axes[{i}]"
        a = _obj(a, wa)
        _no_extra(a, {"mass", "damping", "gain", "effects"}, wa)
        axes.append(AxisPlant(_number(_get(a, "mass", wa), f"{wa}.mass", positive=True),
                              _number(a.get("damping", 0.0), f"{wa}.damping", nonneg=True),
                              _number(a.get("gain", 1.0), f"{wa}.gain", positive=True),
                              _effects(a.get("effects", []), f"{wa}.effects")))
    ctrls = tuple(controller_from_dict(c, Ts, f"{where}: controllers[{i}]") for i, c in enumerate(cs))
    name = d.get("name", "")
    meta = d.get("meta", {})
    if not isinstance(name, str):
        _fail(f"{where}: name", f"expected a string, got {_show(name)}")
    if not isinstance(meta, dict):
        _fail(f"{where}: meta", f"expected an object, got {_show(meta)}")
    return {"axes": tuple(axes), "controllers": ctrls, "Ts": Ts, "name": name, "meta": meta}


def write_model_file(doc: dict, path: str | os.PathLike) -> str:
    """Write a model document as JSON (indented; floats as their shortest exact repr)."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"path: {p} is a directory, expected a model file name (.json)")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, indent=2, allow_nan=False), encoding="utf-8")
    return str(p)


def read_model_file(path: str | os.PathLike) -> dict:
    """Read and validate a model file; returns :func:`model_parts_from_dict`'s parts.

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ModelFileError
        If it is not UTF-8 JSON of the schema (naming the field).
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"model file {p} does not exist")
    if p.is_dir():
        raise ModelFileError(f"{p}: is a directory, expected a model file (.json)")
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ModelFileError(f"{p}: {size} bytes, more than a model file may have ({MAX_FILE_BYTES})")
    try:  # the shared hardened parser: UTF-8, depth and size limits, duplicate keys, no NaN tokens
        d = parse_json(p.read_bytes(), str(p), allow_nan=False, max_bytes=MAX_FILE_BYTES)
    except FileFormatError as exc:
        raise ModelFileError(str(exc)) from exc
    return model_parts_from_dict(d, str(p))
