"""Checker of exercise 6. The checker regenerates the student's hidden machine from the student id
(and the lecturer's secret) and knows its truth; it never prints the hidden effect or its
parameters. Targets: the residual of the nominal model computed through the linear closed loop
(eq. (10), gpff_opt.plant.ClosedLoop, a different code path from the simulator), the noise floor
from the known pairs of repeats, the gap per position from those, the hidden effect and its key
parameter, and the shrink recomputed by the checker."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from gpff_opt.diagnosis.synthetic import POSITION_RANGE
from gpff_opt.plant import ClosedLoop, mass_damper

from ..framework import Outcome, Step, as_array, call, fmt, rel_diff
from . import machine as mc



def _ids(student, ctx):
    sid = ctx.extra.get("student_id") or getattr(student, "STUDENT_ID", None) or "anonymous"
    secret = ctx.extra.get("secret") or os.environ.get("GPFF_EXERCISE_SECRET", "")
    return str(sid), str(secret)


def _data(student, ctx):
    """The machine of this instance: the seed of the check (from the student id and the secret; the
    shown instance with a secret is the machine of the student's data files)."""
    key = ctx.seed
    if ctx.cache.get("key") != key:
        nominal, trials, truth = mc.hidden_machine(key)
        ctx.cache.clear()
        ctx.cache.update(key=key, nominal=nominal, trials=trials, truth=truth)
    c = ctx.cache
    return c["nominal"], c["trials"], c["truth"]


def _linear_residuals(model, trials):
    """ε = e_measured − (S r − S G0 f) with the linear closed loop of the effect-free model."""
    ax = model.axes[0]
    loop = ClosedLoop(ax.gain * mass_damper(ax.mass, ax.damping, model.Ts), model.controllers[0])
    return [rec.e[:, 0] - loop.error(rec.r, rec.f)[:, 0] for rec in trials]


def _sim_residuals(model, trials):
    sim = model.trial(trials[0].r, trials[0].position)
    return [rec.e[:, 0] - sim.at(rec.position, rec.r)(rec.f).e[:, 0] for rec in trials]


def _sigma(trials, eps):
    """Repeats come in consecutive pairs (the measurement plan): σ² = mean((ε_a − ε_b)²)/2."""
    acc, n = 0.0, 0
    for i in range(0, len(trials), 2):
        a, b = trials[i], trials[i + 1]
        if not (np.array_equal(a.position, b.position) and np.array_equal(a.f, b.f)):  # pragma: no cover
            raise RuntimeError("checker: trials are not in repeat pairs")
        acc += float(np.sum((eps[i] - eps[i + 1]) ** 2))
        n += eps[i].size
    return float(np.sqrt(acc / (2 * n)))


def _gap(eps, sigma):
    n = sum(e.size for e in eps)
    return float(sum(np.sum(e ** 2) for e in eps) - n * sigma ** 2)


def _mass_profile(params, x, center=None, half=None):
    """m(x)/m − 1 = c₁ξ + c₂ξ², ξ = (x − center)/half (the parameters' own normalisation)."""
    c = float(params.get("center", center))
    h = float(params.get("half_range", half))
    xi = (x - c) / h
    return float(params["slope"]) * xi + float(params.get("curvature", 0.0)) * xi * xi


def _param_error(name, truth_params, params, trials):
    """Relative error of the key parameter (for a position-dependent mass: of the profile's
    variation over the measured start positions, its mean removed)."""
    if name == "position_dependent_mass":
        pos = np.array([r.position[0] for r in trials])
        x = np.linspace(pos.min(), pos.max(), 101)
        lo, hi = POSITION_RANGE                       # the truth's normalisation (synthetic.draw_truth)
        pt = _mass_profile(truth_params, x, half=0.5 * (hi - lo))
        try:
            ps = _mass_profile(params, x)
        except (KeyError, TypeError, ValueError):
            return None
        pt, ps = pt - pt.mean(), ps - ps.mean()
        return float(np.sqrt(np.mean((ps - pt) ** 2)) / np.sqrt(np.mean(pt ** 2)))
    v, t = mc.key_value(name, params), mc.key_value(name, truth_params)
    if v is None:
        return None
    return abs(v / t - 1.0)


def _base(ctx, student):
    nominal, trials, truth = _data(student, ctx)
    if "eps0" not in ctx.cache:
        ctx.cache["eps0"] = _linear_residuals(nominal, trials)
        ctx.cache["sigma"] = _sigma(trials, ctx.cache["eps0"])
    return nominal, trials, truth, ctx.cache["eps0"], ctx.cache["sigma"]


def step_residuals(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx, student)
    out = call(student, "residuals", nominal, trials)
    if not isinstance(out, (list, tuple)) or len(out) != len(trials):
        return Outcome(False, f"returned {type(out).__name__} of length {len(out) if hasattr(out, '__len__') else '?'}",
                       f"a list of {len(trials)} arrays (one per trial)", "return one residual array per trial")
    worst = max(rel_diff(as_array(e, f"residuals[{i}]", (trials[i].n_samples,)), eps0[i]) for i, e in enumerate(out))
    tol = 1e-7
    return Outcome(worst <= tol, f"largest ‖ε − ε_ref‖/‖ε_ref‖ over {len(trials)} trials = {worst:.1e} "
                                 f"(machine of student id '{ctx.student_id}')",
                   f"≤ {tol:g}; ε_ref = e_measured − (S r − S G0 f) with the linear closed loop of the nominal model",
                   hint="the residual is measured minus simulated: rec.e[:, 0] − sim.at(rec.position, rec.r)(rec.f).e[:, 0]")


def step_noise(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx, student)
    got = float(call(student, "noise_floor", trials, [e.copy() for e in eps0]))
    d = abs(got - sigma) / sigma
    tol = 1e-9
    return Outcome(d <= tol, f"σ relative difference to the checker's {d:.1e}",
                   f"≤ {tol:g}: σ from the pairs of repeated trials, σ² = mean((ε_a − ε_b)²)/2",
                   hint="deviations from the group mean must be scaled by √(k/(k−1)) (k = 2 repeats: by √2)")


def step_where(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx, student)
    out = call(student, "gap_by_position", trials, [e.copy() for e in eps0], sigma)
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"returned {type(out).__name__}", "a pair (positions, gap_rms)", "return P, gaps")
    pos = np.array([r.position[0] for r in trials])
    P_ref = np.unique(pos)
    P = as_array(out[0], "positions", (P_ref.size,))
    G = as_array(out[1], "gap_rms", (P_ref.size,))
    G_ref = np.array([np.sqrt(max(np.mean(np.concatenate([eps0[i] ** 2 for i in np.flatnonzero(pos == p)]))
                                  - sigma ** 2, 0.0)) for p in P_ref])
    dp, dg = float(np.max(np.abs(P - P_ref))), rel_diff(G, G_ref)
    tol = 1e-9
    return Outcome(dp <= 1e-12 and dg <= tol, f"gap RMS at {P.size} positions, relative difference {dg:.1e}",
                   f"≤ {tol:g}: √(max(mean ε² − σ², 0)) per start position, ascending",
                   hint="positions ascending (np.unique); the mean over all samples of all trials at that position")


def step_identify(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx, student)
    res = call(student, "identify", nominal, trials)
    if not isinstance(res, dict) or not {"effect", "parameters", "model"} <= set(res):
        return Outcome(False, f"returned {type(res).__name__}", "a dict with 'effect', 'parameters', 'model'",
                       "return the dict described in the docstring")
    te = truth.effects[0]
    key, tol, unit, what = mc.EFFECTS[te.name]
    model = res["model"]
    s = None
    if hasattr(model, "trial"):
        s = 1.0 - np.sqrt(max(_gap(_sim_residuals(model, trials), sigma), 0.0) / _gap(eps0, sigma))
    shrink_ok = s is not None and s >= 0.8
    graded = bool(ctx.secret)           # the effect's class is graded only with the lecturer's secret
    name_ok = res["effect"] == te.name
    err = _param_error(te.name, te.parameters, dict(res["parameters"] or {}), trials) if name_ok else None
    par_ok = err is not None and err <= tol
    ok = shrink_ok and (not graded or (name_ok and par_ok))
    measured = ("your model: the gap shrinks by " + ("—" if s is None else f"{100 * s:.1f} %")
                + " (checker's re-simulation)")
    if graded:
        measured += "; the effect and its key parameter " + ("match the machine" if name_ok and par_ok
                                                            else "do not match the machine")
    else:
        measured += "; the effect itself is graded with the lecturer's secret"
    hint = ""
    if res.get("verdict") == "unexplained":
        hint = ("your diagnosis itself reports an unexplained remainder: do not trust its top effect; look at the "
                "gap map and at which candidates came close")
    elif not shrink_ok:
        hint = "the model you return must be the diagnosis's model with the effect added"
    elif graded and not ok:
        hint = "take the first effect the diagnosis accepted (not an aliased group) and its physical parameters"
    return Outcome(ok, measured, "your model explaining ≥ 80 % of the gap; with the lecturer's secret also the "
                                 "hidden effect and its key parameter (not shown)", hint=hint,
                   lecturer=f"hidden {te.name} {te.parameters}; student {res['effect']!r} {res['parameters']}; "
                            f"key-parameter error {err}")


def step_shrink(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx, student)
    # a model with some effect, but not this machine's (handing the student the truth's model would
    # hand them the answer): an effect drawn independently
    from gpff_opt.diagnosis import synthetic as syn

    rng = ctx.rng(60)
    other = syn.draw_truth(nominal, "single", rng, effects=[str(rng.choice(sorted(mc.EFFECTS)))], axis=0).model
    got_true = float(call(student, "shrink", nominal, other, trials, sigma))
    got_none = float(call(student, "shrink", nominal, nominal, trials, sigma))
    want = 1.0 - np.sqrt(max(_gap(_sim_residuals(other, trials), sigma), 0.0) / _gap(eps0, sigma))
    d = abs(got_true - want)
    tol = 1e-6
    ok = d <= tol and abs(got_none) <= 1e-9
    return Outcome(ok, f"shrink of a model with another effect: difference to the checker's {d:.1e}; of the nominal "
                       f"model itself: {got_none:.1e}",
                   f"within {tol:g} of the checker's (1 − √(G_model/G_nominal), G = Σε² − nσ²), and 0 for the "
                   "nominal model",
                   hint="n is the total number of samples over all trials; G of both models with the same σ")


def prepare(directory, source: str, extra: dict) -> tuple[str, list]:
    """For ``gpff exercise start 6``: write the student's data (``start`` has put the id into the
    template already)."""
    sid = str(extra.get("student_id") or "anonymous")
    secret = str(extra.get("secret") or os.environ.get("GPFF_EXERCISE_SECRET", ""))
    return source, mc.write_data(Path(directory), sid, secret)


STEPS = [
    Step("the residual: measured minus simulated", step_residuals,
         "ε equal to e_measured − (S r − S G0 f) within 1e-7",
         "build the simulator once (model.trial) and move it with .at(position, r) for each trial"),
    Step("the noise floor from repeats", step_noise, "σ equal to the checker's within 1e-9",
         "repeats of one experiment differ by noise only; scale the deviations from their mean by √(k/(k−1))"),
    Step("where the gap lies: per start position", step_where, "gap RMS per position equal to the checker's",
         "√(max(mean ε² − σ², 0)) over the samples of all trials at one start position"),
    Step("which effect: the diagnosis", step_identify,
         "the hidden effect, its key parameter within tolerance, ≥ 80 % of the gap explained",
         "gpff_opt.diagnosis.diagnose(model, trials); the first accepted effect is d.effects[0]"),
    Step("how far the gap shrinks", step_shrink, "1 − √(G_model/G_nominal) equal to the checker's",
         "G = Σ ε² − n·σ² over all samples of all trials, for both models"),
]
