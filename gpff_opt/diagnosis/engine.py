"""The diagnosis: where the sim-to-real gap lies, which effect causes it, how far it shrinks.

:func:`diagnose` runs the whole chain on a nominal model and measured trials:

1. validate the trials against the model (:class:`~gpff_opt.diagnosis.data.TrialData`);
2. the repeat-noise floor and the gap map of the nominal residual ("where");
3. recalibrate the nominal mass and damping of every axis (reported apart);
4. forward selection of effect groups per axis from the library ("which"), with withheld
   scores, a significance test against the noise floor corrected for the number of
   candidates and scan points, and aliasing checks;
5. checks of every accepted effect: left out of the final model, the gap on withheld
   positions must grow (else it is rejected); where a real part of the gap stays unexplained,
   its parameters must be the same at every speed (:func:`~gpff_opt.diagnosis.selection.stability_test`).
   An unstable effect first sends the selection of its axis on past the "trace" it stopped at,
   for one more effect (a small effect the trace hid biases what was named: a 0.5-sample delay
   beside a ripple); effects named before that are then only a trace are dropped, and the
   checks run again.  Rejected effects are reported under ``rejected``, never as effects;
6. the test of the remainder against the noise floor ("unexplained", with its share and where
   it sits; a significant remainder below ``min_unexplained_share`` of the gap is a "trace");
7. the ladder of the withheld gap and the shares each effect explains ("how far");
8. the model with the effects added (a :class:`~gpff_opt.diagnosis.model.MachineModel`,
   saved by the report).

Everything is returned in one :class:`Diagnosis`; :mod:`gpff_opt.diagnosis.report` writes it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np
from scipy import stats

from ..errors import InputError, InputTypeError, UnstableClosedLoopError
from .data import TrialData, as_trial_data
from .effects import Candidate, Recalibration, _experiment, default_library, library_context
from .ladder import Ladder, withheld_ladder, withheld_residuals
from .model import MachineModel, load_model
from .repeatability import repeatability_test
from .residual import estimate_noise, gap_energy, gap_map, gap_test, residuals, run_model
from .selection import (Component, ModelState, SelectionStep, _whitened_axis, component_covariances,
                        forward_select, gauss_newton, held_force_replaces, held_force_test,
                        stability_test,
                        TRACE_SHARE)

logger = logging.getLogger(__name__)

__all__ = ["Diagnosis", "diagnose", "VERDICTS"]

#: Verdict vocabulary of a diagnosis.
VERDICTS = ("no_effect_found", "explained", "unexplained")


def _blas_one_thread():
    try:
        from threadpoolctl import threadpool_limits

        return threadpool_limits(1)
    except Exception:  # pragma: no cover - threadpoolctl missing
        import contextlib

        return contextlib.nullcontext()


@dataclass
class Diagnosis:
    """Everything a diagnosis found (see :meth:`to_dict` for the report keys).

    Built by :func:`diagnose`; the report keys are documented in :mod:`gpff_opt.diagnosis.report`.

    Attributes
    ----------
    verdict : str
        ``"no_effect_found"``, ``"explained"`` or ``"unexplained"``.
    verdict_text : str
        One sentence for the engineer.
    effects : list of dict
        Named effects found: ``{"name", "axis", "parameters", "ci", "units",
        "explained_fraction", ...}`` with physical parameters and 95 % half-widths.
    aliased : list of dict
        Effects the data cannot tell apart, with the experiment that would.
    recalibration : list of dict
        Per axis: nominal and fitted mass (kg) and damping (N·s/m) with CI.
    unexplained_fraction : float or None
        Withheld gap left at the top of the ladder over the nominal withheld gap.
    unexplained : list of dict
        Per axis with a remainder above the noise floor: its share and where it lies.
    ladder : Ladder
        Withheld gap per rung (:mod:`gpff_opt.diagnosis.ladder`).
    gap_map_nominal, gap_map_final : dict
        Where the gap of the nominal / final model lies: by axis, position, phase, speed and
        frequency.
    noise : list of AxisNoise
        Noise floor per axis (σ in m, degrees of freedom, source).
    steps : list of SelectionStep
        Every forward-selection step with the candidates' scores.
    model : MachineModel
        The nominal model with the accepted effects (and recalibration) added.
    nominal : MachineModel
        The nominal model the diagnosis started from.
    state : ModelState
        The fitted components the final model was built from.
    data : TrialData
        The measured trials, as analysed.
    alpha : float
        Family-wise significance level of the tests.
    seconds : float
        Wall-clock time of the diagnosis (s).
    theta : dict or None
        Learned θ(ρ) against the model's θ, when the trials carry θ.
    experiments : list of dict
        Experiments that would sharpen the diagnosis.
    nominal_test, final_test : list of GapTest
        Per axis, the test of the nominal / final model's residual against the noise floor.
    rejected : list of dict
        Effects the selection accepted but the withheld ladder (or the stability check) did
        not confirm; not attributed.
    long_pitch : list of dict
        Periodic effects whose pitch these start positions cannot resolve ("pitch ≥ X").
    repeatability : list of dict
        Per axis, the test of the repeated trials for a machine that changed during the
        experiment.
    cpu_seconds : float or None
        CPU time of the diagnosis' own process (s).
    data_c : TrialData or None
        The data the selection fitted: ``data``'s condition means (repeats averaged, each
        weighted by its number of repeats; ``data`` itself when no condition is repeated).
    """

    verdict: str
    verdict_text: str
    effects: list
    aliased: list
    recalibration: list
    unexplained_fraction: float | None
    unexplained: list
    ladder: Ladder
    gap_map_nominal: dict
    gap_map_final: dict
    noise: list
    steps: list
    model: MachineModel
    nominal: MachineModel
    state: ModelState
    data: TrialData
    alpha: float
    #: wall-clock time of the diagnosis (s)
    seconds: float
    theta: dict | None = None
    experiments: list = field(default_factory=list)
    nominal_test: list = field(default_factory=list)
    final_test: list = field(default_factory=list)
    rejected: list = field(default_factory=list)
    #: periodic effects whose pitch these start positions cannot resolve ("pitch ≥ X")
    long_pitch: list = field(default_factory=list)
    #: per axis, the test of the repeated trials for a machine that changed during the experiment
    repeatability: list = field(default_factory=list)
    #: CPU time of the diagnosis' own process (s; the wall clock on a loaded machine is longer)
    cpu_seconds: float | None = None
    #: the condition means of ``data`` the selection fitted (not part of repr or ==)
    data_c: TrialData | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        """The ``report.json`` content (documented in :mod:`gpff_opt.diagnosis.report`).

        Returns
        -------
        dict
            JSON-ready report (format ``"gpff-diagnosis-1"``) without the ``figures``,
            ``model_file`` and ``paths`` keys that :func:`~gpff_opt.diagnosis.report.write_diagnosis`
            adds.
        """
        from .report import diagnosis_to_dict

        return diagnosis_to_dict(self)


def _physical(c: Component) -> dict:
    """Physical parameters with 95 % half-widths: ``ci`` each parameter alone (delta method with
    the full covariance of the fit, so correlated parameters widen it), ``ci_joint`` simultaneous
    for all k parameters of the effect (× √χ²_k(0.95)/1.96), and the correlation matrix of the
    fitted parameters (β, log η) with the strongest correlation to another component."""
    from scipy import stats

    params, ci, units = c.cand.physical(c.p, c.cov)
    # the joint interval is over the fitted parameters (a pinned one has none)
    k = max(1, len(c.corr_params) if c.corr_params is not None else c.p.size)
    f = float(np.sqrt(stats.chi2.ppf(0.95, k)) / 1.959963984540054)
    out = {"parameters": params, "ci": ci, "ci_joint": {key: (None if v is None else v * f) for key, v in ci.items()},
           "units": units}
    corr = getattr(c, "corr", None)
    if corr is not None:
        out["correlation"] = {"parameters": list(c.corr_params if c.corr_params is not None else c.cand.param_names),
                              "matrix": np.round(corr, 4).tolist(),
                              "strongest_with_other_components": getattr(c, "corr_other", [])}
    return out


def diagnose(model: Any, trials: Any, *, library: Sequence[Candidate] | None = None, alpha: float = 0.01,
             n_folds: int = 3, max_effects: int = 4, ladder: bool = True, theta_names: Sequence[str] | None = None,
             min_share: float = 0.02, min_withheld_share: float = 0.02, min_unexplained_share: float = 0.01,
             progress: Callable[[str], None] | bool | None = None) -> Diagnosis:
    """Diagnose the gap between a nominal model and measured trials.

    Parameters
    ----------
    model : MachineModel, model file, catalogue name or TrialSimulator
        The nominal model ("sim").
    trials : trial file (``.npz``/``.mat``), TrialSet, sequence of TrialRecord or TrialData
        Measured trials ("real"), format of :mod:`gpff_opt.io`.
    library : sequence of Candidate, optional
        Candidate effects (default :func:`~gpff_opt.diagnosis.effects.default_library`).
    alpha : float
        Family-wise significance level of the tests (default 0.01).
    n_folds : int
        Folds of withheld positions for scores and the ladder.
    max_effects : int
        Most effects accepted per axis.
    ladder : bool
        Compute the withheld ladder (the most expensive part after the selection); without it,
        accepted effects are not checked on withheld positions with the nonlinear model.
    min_share : float
        Smallest share of the remaining (whitened) gap an effect must explain to be accepted.
    min_withheld_share : float
        Smallest share of the remaining withheld gap of its axis an accepted effect must remove
        when it is left out of the final model; below it the effect is rejected (reported under
        ``rejected``).
    min_unexplained_share : float
        A remainder significantly above the noise floor makes the verdict "unexplained" when it
        holds at least this share of the withheld nominal gap of its axis; a smaller one is
        reported as a significant trace (``unexplained`` entries with ``relevant: false``).
    theta_names : sequence of str, optional
        Names of the θ stored with the trials (basis names such as ``"acceleration[0]"``);
        default the rigid-body names when θ has two entries per axis.
    progress : callable or bool, optional
        Called with one-line progress messages; ``True`` prints them to stderr.

    Returns
    -------
    Diagnosis
    """
    if not (0.0 < float(alpha) < 0.5):
        raise InputError(f"alpha: expected a significance level in (0, 0.5), got {alpha!r}")
    t0, c0 = time.perf_counter(), time.process_time()
    if progress is True:
        def say(msg: str) -> None:
            logger.info(msg)
    elif progress is None or progress is False:
        def say(msg: str) -> None:
            return None
    elif callable(progress):
        user_say: Callable[[str], None] = progress

        def say(msg: str) -> None:
            user_say(msg)
    else:
        raise InputTypeError(f"progress: expected a callable, True/False or None, got {type(progress).__name__}")
    nominal = load_model(model)
    for i, ax in enumerate(nominal.axes):
        # the diagnosis recalibrates each axis' rigid body (mass, damping) and adds forces to it:
        # a transfer-function plant must be a sampled rigid body (then it loads as a ZOH
        # mass–damper) or come with its nominal mass
        if ax.mass is None or not np.isfinite(ax.mass):
            raise InputError(f"model: axes[{i}].plant: a transfer-function plant without a rigid-body mass "
                             "cannot be diagnosed (the diagnosis recalibrates mass and damping); give the "
                             "plant as a mass-damper, or a 'tf' plant with its nominal 'mass' (and 'damping')")
    data = as_trial_data(trials, nominal, n_folds=n_folds)
    import warnings

    from scipy.linalg import LinAlgWarning

    with _blas_one_thread(), warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        out = _diagnose(nominal, data, library, float(alpha), max_effects, ladder, theta_names, say,
                        float(min_share), float(min_withheld_share), float(min_unexplained_share))
    out.seconds = time.perf_counter() - t0
    out.cpu_seconds = time.process_time() - c0
    return out


def _diagnose(nominal, data_full, library, alpha, max_effects, do_ladder, theta_names, say, min_share,
              min_withheld_share, min_unexplained_share) -> Diagnosis:
    n = data_full.n_axes
    have_repeats = bool(data_full.repeated_conditions)
    if have_repeats:
        noise = estimate_noise(data_full, nominal)
    # -- were the repeats repeats?  A machine that changes during the experiment (a drifting gain)
    #    puts its change into the repeat-noise floor; a systematic change is said (repeatability.py)
    repeatability = repeatability_test(data_full, nominal, noise) if have_repeats else []
    for rt in repeatability:
        if rt.significant:
            say(rt.text)
    # from here on: one pseudo-trial per condition (mean of its repeats, weight = repeats)
    data = data_full.condition_means()
    run0 = run_model(nominal, data)
    res0 = residuals(data, run0)
    if not have_repeats:
        noise = estimate_noise(data, nominal, fallback_residual=res0)
    base = ModelState(nominal)

    # -- recalibration of mass and damping, every axis
    st = ModelState(nominal, [Component(Recalibration(i, nominal.axes[i].damping), np.zeros(2), "recalibration")
                              for i in range(n)])
    st, run, _ = gauss_newton(st, data, noise)
    if not have_repeats:
        noise = estimate_noise(data, nominal, fallback_residual=residuals(data, run))
    nominal_map = gap_map(data, res0, noise, alpha)
    nominal_test = [gap_test(data, res0, nz) for nz in noise]
    say("nominal gap: " + ", ".join(f"axis {i}: {m['gap_rms']:.3g} m RMS above a {m['noise_rms']:.3g} m noise floor"
                                    for i, m in enumerate(nominal_map["axes"])))

    # the whitened excess over the noise floor each axis' selection starts from (its trace rule)
    res_recal = residuals(data, run)
    excess_start = [max(0.0, gt.T / nz.sigma_w2 - gt.n1) for gt, nz in
                    ((gap_test(data, res_recal, nz), nz) for nz in noise)]

    # -- forward selection per axis
    if library is None:
        library = default_library(data, library_context(data, noise=noise))
    steps: list[SelectionStep] = []
    span_aliases: list[dict] = []
    rejected: list[dict] = []
    for i in range(n):
        st, run, s_i, sp_i = forward_select(st, run, data, noise, library, i, alpha=alpha,
                                            max_effects=max_effects, min_share=min_share, progress=say,
                                            rejected=rejected)
        steps += s_i
        span_aliases += sp_i
    if any(c.status != "recalibration" for c in st.comps):
        st, run, _ = gauss_newton(st, data, noise)
    component_covariances(st, data, noise, run)
    res = residuals(data, run)
    final_test = [gap_test(data, res, nz, n_params=sum(c.p.size for c in st.on_axis(nz.axis))) for nz in noise]

    # -- check every effect on withheld positions, leaving it out of the full model: an effect
    #    that does not shrink the withheld gap of its axis is rejected (order-independent)
    # withheld residuals by component set: every fold refits the set on its training positions, so
    # they depend on the set, not on the full-data estimates it starts from; kept across the
    # rounds below (a removal refits the others, but their withheld fits are the same)
    cache: dict = {}

    def withheld_gap(comps):
        key = tuple(sorted(c.cand.key for c in comps))
        if key not in cache:
            cache[key] = withheld_residuals(base, comps, data, noise)
        blocks = cache[key]
        return [gap_energy(data, blocks, nz)["excess"] for nz in noise]

    def withheld_white(comps, axis):
        """Whitened withheld SSE of ``axis`` (units of σ_w²) of the model ``comps``."""
        withheld_gap(comps)
        return _whitened_axis(data, cache[tuple(sorted(c.cand.key for c in comps))], noise[axis])[1]

    loo_share: dict = {}
    loo_energy: dict = {}
    ctx = library_context(data, noise=noise)
    x_range = list(zip(map(float, ctx.x_lo), map(float, ctx.x_hi)))     # positions visited (m)
    # No "trace" rule on the final model (a size rule, < TRACE_SHARE of the nominal withheld gap
    # and < 1 σ RMS, was tried in session 5): the selection's own trace stop already ends the
    # forward steps, and once the fit simulator integrated frictions along the sample the small
    # terms it had been written for (a cable slab taking up a held sharp friction, 600203) were
    # gone; on the library's own machines it rejected true flexible modes of pairs (0.003–0.03 %
    # of the gap, 0.3–1.0 σ RMS: 4 of the first 12 own-family pairs of the full run).
    def withheld_rounds() -> None:
        """Reject, one at a time, every effect that does not shrink the withheld gap of its axis."""
        nonlocal st, run, res, final_test
        while do_ladder:
            effects_now = [c for c in st.comps if c.status != "recalibration"]
            if not effects_now:
                break
            g_full = withheld_gap(st.comps)
            worst: Component | None = None
            worst_share = math.inf      # read only with worst (set together)
            for e in effects_now:
                g_wo = withheld_gap([c for c in st.comps if c is not e])[e.axis]
                share = (g_wo - g_full[e.axis]) / g_wo if g_wo > 0 else 0.0
                if not g_wo > 0 and e.targeted:
                    # an effect only the targeted test saw (selection.forward_select): without it
                    # the withheld gap is at the noise floor in energy, so a share of it says
                    # nothing; it must lower the whitened withheld SSE significantly (χ²₁ at alpha)
                    d_w = withheld_white([c for c in st.comps if c is not e], e.axis) - withheld_white(st.comps, e.axis)
                    share = 1.0 if d_w > stats.chi2.ppf(1.0 - alpha, 1) else 0.0
                loo_share[e.cand.key] = share
                loo_energy[e.cand.key] = g_wo - g_full[e.axis]
                if share < min_withheld_share and (worst is None or share < worst_share):
                    worst, worst_share = e, share
            if worst is None:
                break
            say(f"axis {worst.axis}: {worst.cand.key} rejected: leaving it out of the model changes the gap on "
                f"withheld positions by {100 * worst_share:.1f} % only")
            rejected.append({"name": worst.cand.name, "key": worst.cand.key, "axis": worst.axis,
                             "withheld_share": worst_share, **_physical(worst),
                             "reason": "does not shrink the gap on withheld positions"})
            st = ModelState(nominal, [c for c in st.comps if c is not worst])
            st, run, _ = gauss_newton(st, data, noise)
            component_covariances(st, data, noise, run)
            res = residuals(data, run)
            final_test = [gap_test(data, res, nz, n_params=sum(c.p.size for c in st.on_axis(nz.axis))) for nz in noise]

    withheld_rounds()
    # -- where the remainder stays above the noise floor, a named effect must at least be a stable
    #    physical effect: the same parameters at every speed (a Chow test); else not attributed
    g_nominal = withheld_gap([]) if do_ladder else None
    resumed: set = set()
    for _ in range(5):
        unstable = None
        g_now = withheld_gap(st.comps) if do_ladder else None
        for e in [c for c in st.comps if c.status != "recalibration"]:
            t = final_test[e.axis]
            if not t.significant(alpha / n):
                continue
            # only where a real part of the gap is left (a trace of structure at 1e-3 of the gap
            # does not make an effect that explains the rest unstable)
            if g_now is not None and g_nominal is not None and g_nominal[e.axis] > 0 and g_now[e.axis] < min_unexplained_share * g_nominal[e.axis]:
                continue
            n_named = sum(1 for c in st.on_axis(e.axis) if c.status != "recalibration")
            p_st, what = stability_test(st, run, data, noise, e, inflate=t.ratio)
            if p_st * n_named < alpha and (unstable is None or p_st < unstable[1]):
                unstable = (e, p_st, what)
        if unstable is None:
            break
        e, p_st, what = unstable
        if e.axis not in resumed:
            # an effect whose parameters change with speed while the gap is not explained: the
            # model lacks something.  If the selection stopped at a "trace" (a remainder too
            # small to be worth naming on its own), that trace is evidently not ignorable — it
            # biases what was named (a small delay beside a ripple, 600231).  Go on once with
            # the trace stop off for one more effect; it faces the withheld check and this test again
            resumed.add(e.axis)
            n_named = sum(1 for c in st.on_axis(e.axis) if c.status != "recalibration")
            before = {c.cand.key for c in st.on_axis(e.axis)}
            if n_named < max_effects:
                # one effect more (what the trace hid), not a new selection without a trace stop
                st2, run2, s2, sp2 = forward_select(st, run, data, noise, library, e.axis, alpha=alpha,
                                                    max_effects=1, min_share=min_share,
                                                    progress=say, rejected=rejected, trace_share=0.0)
                if {c.cand.key for c in st2.on_axis(e.axis)} - before:
                    say(f"axis {e.axis}: {e.cand.key} is unstable across {what} groups (p = {p_st:.2g}); "
                        "the selection went on past the trace it had stopped at")
                    last = max((x.step for x in steps if x.axis == e.axis), default=0)
                    steps += [replace(x, step=x.step + last) for x in s2]
                    known = {a["key"] for a in span_aliases}
                    span_aliases += [a for a in sp2 if a["key"] not in known]
                    st, run, _ = gauss_newton(st2, data, noise)
                    # what was named before as a compromise for the missing effect: an effect
                    # whose removal now leaves only a trace (the rule that stopped the selection:
                    # < TRACE_SHARE of the starting excess, F < 2) would not have been selected
                    # with the new one in the model, and is dropped
                    new_keys = {c.cand.key for c in st.on_axis(e.axis)} - before
                    nz_e = noise[e.axis]
                    for c in [c for c in st.on_axis(e.axis) if c.status != "recalibration"
                              and c.cand.key not in new_keys]:
                        try:
                            st_wo, run_wo, _ = gauss_newton(ModelState(nominal, [k for k in st.comps if k is not c]),
                                                            data, noise)
                        except (InputError, UnstableClosedLoopError, OverflowError, FloatingPointError):
                            continue
                        gt_wo = gap_test(data, residuals(data, run_wo), nz_e)
                        ex_wo = max(0.0, gt_wo.T / nz_e.sigma_w2 - gt_wo.n1)
                        if gt_wo.p_value is not None and (gt_wo.p_value >= alpha or (
                                ex_wo < TRACE_SHARE * excess_start[e.axis] and gt_wo.ratio < 2.0)):
                            say(f"axis {e.axis}: {c.cand.key} dropped: with {sorted(new_keys)} in the model, "
                                "leaving it out leaves only a trace")
                            rejected.append({"name": c.cand.name, "key": c.cand.key, "axis": e.axis, **_physical(c),
                                             "reason": f"a trace once {', '.join(sorted(new_keys))} is in the model "
                                                       "(named before as a compromise for it)"})
                            st, run = st_wo, run_wo
                    component_covariances(st, data, noise, run)
                    res = residuals(data, run)
                    final_test = [gap_test(data, res, nz, n_params=sum(c.p.size for c in st.on_axis(nz.axis)))
                                  for nz in noise]
                    withheld_rounds()
                    continue
        say(f"axis {e.axis}: {e.cand.key} not attributed: its parameters differ between {what} groups "
            f"(p = {p_st:.2g}) while the remainder is unexplained")
        rejected.append({"name": e.cand.name, "key": e.cand.key, "axis": e.axis, **_physical(e),
                         "reason": f"parameters differ between {what} groups (p = {p_st:.3g}) and the remainder "
                                   "is unexplained: not a stable physical effect"})
        st = ModelState(nominal, [c for c in st.comps if c is not e])
        st, run, _ = gauss_newton(st, data, noise)
        component_covariances(st, data, noise, run)
        res = residuals(data, run)
        final_test = [gap_test(data, res, nz, n_params=sum(c.p.size for c in st.on_axis(nz.axis))) for nz in noise]
    # -- the held force f_h of a ripple is a nested parameter: selected with f_h = 0, it is freed
    #    only where that lowers the whitened SSE of the final model significantly.  Free during the
    #    selection, it is one more direction for what is still missing (600231, ripple and a
    #    0.49-sample delay: f_h free from the first step made the ripple unstable across speeds
    #    and the delay was never selected; pinned, the stability check finds the delay)
    #    The test is of the final model: if a freed f_h makes the withheld check drop an effect,
    #    it is tested again (pinned, refitted, then freed) on the model without it.
    for _ in range(2):
        freed = changed = False
        for cand in [c.cand for c in st.comps if c.status != "recalibration" and hasattr(c.cand, "fit_held_force")]:
            if cand.fit_held_force:
                # freed in the round before: the pinned fit of the model as it is now
                cand.fit_held_force = False
                st = st.copy()
                e = next(c for c in st.comps if c.cand is cand)
                e.p = cand.clip(e.p)
                st, run, _ = gauss_newton(st, data, noise, axes=[e.axis])
                changed = True
            e = next(c for c in st.comps if c.cand is cand)
            # a cogging term beside the pinned ripple may be its held part (held_force_replaces)
            for cog in [c for c in st.comps if c.axis == e.axis and c.cand.name == "cogging"]:
                rep, rec = held_force_replaces(st, data, noise, e, cog, alpha)
                if rep is not None and cand.plausible(next(c for c in rep[0].comps if c.cand is cand).p)[0]:
                    say(f"axis {e.axis}: {cog.cand.key} is the held force of {cand.key}: {rec['holding_force']:.3g} N "
                        f"in its place (whitened SSE {rec['dsse']:+.4g} σ², statistic {rec['statistic']:.3g} ≤ "
                        f"{rec['threshold']:.3g})")
                    rejected.append({"name": cog.cand.name, "key": cog.cand.key, "axis": cog.axis, **_physical(cog),
                                     "reason": f"it is the held force of the {cand.label} ({rec['holding_force']:.3g} N "
                                               "explains it as well)"})
                    st, run, _ = rep
                    freed = changed = True
                    break
                cand.fit_held_force = False
            if cand.fit_held_force:
                continue
            held, rec = held_force_test(st, data, noise, e, alpha)
            if held is not None and cand.plausible(next(c for c in held[0].comps if c.cand is cand).p)[0]:
                st, run, _ = held
                freed = changed = True
                say(f"axis {e.axis}: {cand.key}: held force {rec['holding_force']:.3g} N (whitened SSE "
                    f"−{rec['dsse']:.4g} σ², statistic {rec['statistic']:.3g} > {rec['threshold']:.3g})")
            else:
                cand.fit_held_force = False
                say(f"axis {e.axis}: {cand.key}: held force pinned at 0 (free: {rec['holding_force']:.3g} N, "
                    f"whitened SSE −{rec['dsse']:.4g} σ², statistic {rec['statistic']:.3g} ≤ {rec['threshold']:.3g})")
        # the withheld fits with f_h as now; an effect named beside the pinned ripple as a
        # compromise for its held force (a cogging term bent off the ripple's pitch, 600110)
        # must shrink the withheld gap of the model with it, like every effect
        if changed:
            cache.clear()
            component_covariances(st, data, noise, run)
            res = residuals(data, run)
            final_test = [gap_test(data, res, nz, n_params=sum(c.p.size for c in st.on_axis(nz.axis))) for nz in noise]
        if not freed:
            break
        n_before = len(st.comps)
        withheld_rounds()
        if len(st.comps) == n_before:
            break
    # -- the ladder: nominal → recalibrated → + each effect, the most important first
    recal = [c for c in st.comps if c.status == "recalibration"]
    effects_order = sorted([c for c in st.comps if c.status != "recalibration"],
                           key=lambda c: (-loo_energy.get(c.cand.key, 0.0), c.step, c.axis))
    rung_comps = [[], list(recal)]
    names: list[tuple[str, str, int | None]] = [("nominal", "nominal model", None),
                                                ("recalibrated", "recalibrated mass and damping", None)]
    for c in effects_order:
        rung_comps.append(rung_comps[-1] + [c])
        names.append((c.cand.key, c.cand.label, c.axis))
    if do_ladder:
        lad = withheld_ladder(base, rung_comps, names, data, noise, alpha, cache=cache)
    else:
        lad = Ladder([], data.n_folds)
    rung_by_key = {r.name: r for r in lad.rungs}

    # -- recalibration report
    recal_out = []
    for c in recal:
        params, ci, units = c.cand.physical(c.p, c.cov)
        ax = nominal.axes[c.axis]
        sig = {}
        z_crit = _bonf_z(alpha, 2 * n)          # two-sided, Bonferroni over mass and damping of every axis
        for key in ("delta_mass", "delta_damping"):
            v, h = params[key], ci[key]
            sd = None if h is None else h / 1.959963984540054
            sig[key] = bool(sd is not None and sd > 0 and abs(v) / sd > z_crit)
        m0 = ax.mass + sum(getattr(e, "m2", 0.0) for e in ax.effects if type(e).__name__ == "FlexibleMode")
        recal_out.append({
            "axis": c.axis,
            "mass": {"nominal": m0, "fitted": m0 + params["delta_mass"], "delta": params["delta_mass"],
                     "relative": params["delta_mass"] / m0, "ci": ci["delta_mass"], "significant": sig["delta_mass"],
                     "unit": "kg"},
            "damping": {"nominal": ax.damping, "fitted": ax.damping + params["delta_damping"],
                        "delta": params["delta_damping"],
                        "relative": params["delta_damping"] / ax.damping if ax.damping > 0 else None,
                        "ci": ci["delta_damping"], "significant": sig["delta_damping"], "unit": "N·s/m"},
            "significant": sig["delta_mass"] or sig["delta_damping"],
            "explained_fraction": rung_by_key["recalibrated"].explained_fraction if "recalibrated" in rung_by_key else None,
        })

    # -- effects and aliased groups
    effects_out, aliased_out = [], []
    for c in effects_order:
        r = rung_by_key.get(c.cand.key)
        phys = _physical(c)
        g_nom = lad.rungs[0].gap_energy if lad.rungs else None
        loo = loo_energy.get(c.cand.key)
        ef = None
        if loo is not None and g_nom is not None and sum(g_nom) > 0:
            ef = float(min(1.0, max(0.0, loo / sum(g_nom))))
        # one explained_fraction: the withheld gap that returns when the effect is left out of the
        # final model, over the nominal withheld gap of all axes; the rest are details
        entry = {"name": c.cand.name, "key": c.cand.key, "label": c.cand.label, "axis": c.axis, **phys,
                 "explained_fraction": ef,
                 "details": {
                     "explained_fraction_of_axis": (None if loo is None or g_nom is None or g_nom[c.axis] <= 0
                                                    else float(min(1.0, max(0.0, loo / g_nom[c.axis])))),
                     "ladder_drop_fraction": None if r is None else r.explained_fraction,
                     "withheld_gap_share_when_left_out": loo_share.get(c.cand.key)},
                 "step": c.step}
        st_step = next((s for s in steps if s.axis == c.axis and s.chosen == c.cand.key), None)
        if st_step is not None:
            row = next((x for x in st_step.candidates if x["key"] == c.cand.key), None)
            if row is not None:
                entry["details"]["p_adjusted"] = row["p_adjusted"]
                entry["details"]["wald_statistic"] = row["wald"]
        if c.status == "aliased":
            members = [c.cand] + list(c.aliases)
            aliased_out.append({
                "effects": [m.name for m in members], "keys": [m.key for m in members], "axis": c.axis,
                "representative": c.cand.name, "kind": "effects",
                "reason": "the candidates explain the same part of the residual equally well on these data",
                "experiment": "; ".join(sorted({_experiment(c.cand, m) for m in c.aliases})),
                "explained_fraction": entry["explained_fraction"], "representative_fit": phys})
        else:
            effects_out.append(entry)
    recal_sig = {r["axis"]: r["significant"] for r in recal_out}
    for sa in span_aliases:
        spanned = sa["spanned_by"]
        rec_only = all(s.startswith("mass_damping") for s in spanned)
        if rec_only and not recal_sig.get(sa["axis"], False):
            continue
        extra = {}
        if sa["name"] == "amplifier_gain" and rec_only:
            extra = _gain_equivalent(next((r for r in recal_out if r["axis"] == sa["axis"]), None))
        aliased_out.append({
            **extra, "r2_with_model": sa.get("r2"),
            "effects": [sa["name"]] + sorted({s.split("[")[0] for s in spanned}), "keys": [sa["key"]] + spanned,
            "axis": sa["axis"], "representative": None, "kind": "recalibration" if rec_only else "effects",
            "reason": f"its regressors lie in the span of {', '.join(spanned)}: indistinguishable on these data"
                      + (" (a force-constant error scales the whole plant, as a common change of mass and damping "
                         "does)" if sa["name"] == "amplifier_gain" else ""),
            "experiment": "; ".join(sorted({_experiment(sa["name"], s.split("[")[0]) for s in spanned})),
            "explained_fraction": None})

    # -- a ripple modulates the force the amplifier holds at rest: with a static force the loop
    #    holds (invisible with integral action) that part is a position-periodic static force of
    #    the ripple's pitch and phase (or opposite phase), which the cogging candidate takes up
    effects_out = _merge_ripple_holding_force(effects_out, x_range)

    # -- remainder
    unexplained = []
    final_map = gap_map(data, res, noise, alpha)
    top = lad.rungs[-1] if lad.rungs else None
    g0 = sum(lad.rungs[0].gap_energy) if lad.rungs else 0.0
    unexplained_fraction = None
    if top is not None and g0 > 0:
        unexplained_fraction = float(min(1.0, max(0.0, sum(top.gap_energy)) / g0))
    for i, t in enumerate(final_test):
        if t.significant(alpha / n):
            m = final_map["axes"][i]
            phases = sorted(m["by_phase"].items(), key=lambda kv: -kv[1]["share"])
            pos = sorted(m["by_position"], key=lambda d: -d["share"])
            frac_axis = None
            if top is not None and lad.rungs[0].gap_energy[i] > 0:
                frac_axis = float(min(1.0, max(0.0, top.gap_energy[i]) / lad.rungs[0].gap_energy[i]))
            unexplained.append({
                "axis": i, "fraction_of_axis": frac_axis, "F_statistic": t.ratio, "p_value": t.p_value,
                "gap_rms": m["gap_rms"],
                "relevant": frac_axis is None or frac_axis >= min_unexplained_share,
                "where": {"phases": [{"phase": k, "share": v["share"]} for k, v in phases[:3]],
                          "positions": [{"position": d["position"], "share": d["share"]} for d in pos[:3]],
                          "frequency_bands": [{k: b[k] for k in ("f_low", "f_high", "share")}
                                              for b in m["by_frequency"]["bands_above_noise"][:3]],
                          "speeds": m["by_speed"]},
            })
    any_gap = any(t.significant(alpha / n) for t in nominal_test if t.p_value is not None)
    relevant = [u for u in unexplained if u["relevant"]]
    traces = [u for u in unexplained if not u["relevant"]]
    drift = [rt for rt in repeatability if rt.significant]
    if relevant or drift:
        verdict = "unexplained"
    elif effects_out or any(a["kind"] == "effects" for a in aliased_out):
        verdict = "explained"
    else:
        verdict = "no_effect_found"
    if not have_repeats and all(nz.source == "dwell" for nz in noise):
        note = " (no repeated trials: the noise floor was estimated from the initial dwell of every trial, at " \
               "rest, and misses any noise that only comes with motion; repeat every condition at least twice)"
    elif not have_repeats:
        note = " (no repeated trials and initial dwells too short: the noise floor was estimated from the model " \
               "residual, so no remainder can be called significant; repeat every condition at least twice)"
    else:
        note = ""
    if verdict == "no_effect_found":
        text = ("no unmodelled effect was found: " + ("the gap is explained by the recalibrated mass and damping"
                                                       if any(r["significant"] for r in recal_out) and any_gap
                                                       else "the measured trials agree with the model within the "
                                                       + ("repeat-noise floor" if have_repeats else "noise floor"))
                + note)
    elif verdict == "explained":
        names_ = [f"{e['label']} on axis {e['axis']}" for e in effects_out] + \
                 [" or ".join(a["effects"]) + f" (aliased) on axis {a['axis']}" for a in aliased_out if a["kind"] == "effects"]
        text = "the gap is explained by " + ", ".join(names_) + (" (remainder at the noise floor)" if not traces else "") \
            + note
    else:
        parts = [f"axis {u['axis']}: {_pct(u['fraction_of_axis'])} of the gap unexplained, mostly in "
                 f"{u['where']['phases'][0]['phase'] if u['where']['phases'] else 'all phases'}" for u in relevant]
        text = "unexplained: " + "; ".join([rt.text for rt in drift] + parts)
        if effects_out:
            text += "; found: " + ", ".join(f"{e['label']} on axis {e['axis']}" for e in effects_out)
    for u in traces:
        text += (f"; a significant trace remains on axis {u['axis']} ({_pct(u['fraction_of_axis'])} of the gap, "
                 f"mostly in {u['where']['phases'][0]['phase'] if u['where']['phases'] else 'all phases'})")
    experiments: list = []
    # long pitches: an accepted periodic effect whose pitch the start positions cannot resolve, or a
    # remainder whose best periodic explanation sits at the longest pitch scanned
    lib_by_key = {c.key: c for c in library}
    long_pitch = []
    for e_out in effects_out:
        lib_c = lib_by_key.get(e_out["key"])
        if getattr(lib_c, "family", "") != "periodic":
            continue
        p, h = e_out["parameters"]["pitch"], e_out["ci"].get("pitch")
        if p >= 0.9 * _pitch_max_of(lib_c) or (h is not None and h > 0.25 * p):
            long_pitch.append({"axis": e_out["axis"], "name": e_out["name"],
                               "pitch_min": float(min(p, _pitch_max_of(lib_c))), "resolved": False, "found": True})
    for u in relevant:
        last_steps = [st_ for st_ in steps if st_.axis == u["axis"] and st_.candidates]
        rows = last_steps[-1].candidates if last_steps else []
        for row in rows:
            lib_c = lib_by_key.get(row["key"])
            if getattr(lib_c, "family", "") == "periodic" and row["p_adjusted"] < alpha and row.get("eta") \
                    and row["eta"]["pitch"] >= 0.9 * _pitch_max_of(lib_c) \
                    and not any(x["axis"] == u["axis"] for x in long_pitch):
                long_pitch.append({"axis": u["axis"], "name": row["name"], "pitch_min": float(_pitch_max_of(lib_c)),
                                   "resolved": False, "found": False})
    for lp in long_pitch:
        ax_span = float(np.ptp(data_full.positions[:, lp["axis"]]))
        lp["start_span"] = ax_span
        lp["text"] = (f"periodic in position on axis {lp['axis']} with a pitch ≥ {1e3 * lp['pitch_min']:.3g} mm, "
                      f"longer than these start positions resolve (span {1e3 * ax_span:.3g} mm) — widen the start "
                      "positions")
        text += "; " + lp["text"]
        experiments.append(f"axis {lp['axis']}: start positions over at least twice the suspected pitch "
                           f"(≥ {2e3 * lp['pitch_min']:.3g} mm) to resolve a long-pitch periodic effect")
    # a recalibration that makes the withheld gap larger is said so
    worse = []
    if len(lad.rungs) >= 2:
        for i in range(n):
            g_n, g_r = lad.rungs[0].gap_energy[i], lad.rungs[1].gap_energy[i]
            if g_r > g_n * 1.01 and g_r > 0:
                worse.append(i)
                sentence = (f"on axis {i} recalibrating mass and damping makes the gap on withheld positions larger "
                            f"(RMS {lad.rungs[0].gap_rms[i]:.3g} → {lad.rungs[1].gap_rms[i]:.3g} m): the change fitted "
                            "on the other positions does not carry over, a sign of a position-dependent effect")
                lad.notes.append(sentence)
                text += "; " + sentence
    # aliasing said plainly: a recalibration that explains the gap is also an amplifier-gain error
    for a in aliased_out:
        if verdict != "unexplained" and a["kind"] == "recalibration" and a.get("equivalent_gain_error") is not None:
            g = a["equivalent_gain_error"]
            text += (f"; on axis {a['axis']} an amplifier-gain error of {100 * g:+.2g} % is indistinguishable from "
                     "the recalibrated mass and damping"
                     + ("" if a.get("consistent") is None else
                        (" (their relative changes agree with a pure gain error)" if a["consistent"] else
                         " (their relative changes differ, so not all of it can be a gain error)"))
                     + f" — to separate them: {a['experiment']}")
    if not have_repeats:
        experiments.append("repeat every condition at least twice (the noise floor)")
    if data_full.n_speeds < 2:
        experiments.append("measure at a second speed (separates friction from damping)")
    if int(data_full.position_group.max()) + 1 < 3:
        experiments.append("measure at more start positions (at least 3, jittered) for position-dependent effects")
    for a in aliased_out:
        experiments.append(f"to separate {' / '.join(a['effects'])} on axis {a['axis']}: {a['experiment']}")
    for rt in drift:
        experiments.append(f"axis {rt.axis}: warm the machine up before measuring, interleave the repeats in time "
                           "(ABAB rather than AABB) and log the amplifier/motor temperature; a drift then shows "
                           "as a trend over the trial order")
    theta = None
    if data_full.has_theta:
        from .theta import theta_analysis

        theta = theta_analysis(data_full, nominal, st.build(), theta_names)
    out = Diagnosis(verdict, text, effects_out, aliased_out, recal_out, unexplained_fraction, unexplained, lad,
                    nominal_map, final_map, noise, steps, st.build(), nominal, st, data_full, alpha, 0.0, theta,
                    experiments, nominal_test, final_test)
    out.data_c = data
    out.rejected = rejected
    out.long_pitch = long_pitch
    out.repeatability = [rt.to_dict() for rt in repeatability]
    return out


def _pitch_max_of(cand: object) -> float:
    """The longest pitch (m) that a periodic candidate (``family == "periodic"``) scans, its ``p_max``."""
    return getattr(cand, "p_max")


def _holds_ripple(r: dict, c: dict, x_range: Sequence[tuple[float, float]] | None = None) -> tuple[bool, float]:
    """Whether cogging ``c`` is ripple ``r`` acting on a static holding force (the tests of
    :func:`_merge_ripple_holding_force`; both dicts with ``parameters``, ``ci``, ``axis``), and
    that force F_hold (N)."""
    pr, pc = r["parameters"]["pitch"], c["parameters"]["pitch"]
    tol_p = max(3.0 * max(r["ci"].get("pitch") or 0.0, c["ci"].get("pitch") or 0.0), 0.015 * pr)
    d_phi = (c["parameters"]["phase"] - r["parameters"]["phase"]) % (2 * np.pi)
    sign = 1.0 if min(d_phi, 2 * np.pi - d_phi) < 0.5 * np.pi else -1.0
    off = min(d_phi, 2 * np.pi - d_phi) if sign > 0 else abs(d_phi - np.pi)
    tol_f = max(3.0 * float(np.hypot(r["ci"].get("phase") or 0.0, c["ci"].get("phase") or 0.0)), 0.15)
    same = abs(pr - pc) <= tol_p and off <= tol_f
    f_hold = -sign * c["parameters"]["amplitude"] / max(r["parameters"]["amplitude"], 1e-300)
    if not same and x_range is not None and r["axis"] < len(x_range):
        # the same test on the positions the machine visited: pitch and phase at x = 0
        # extrapolate far outside the data, where a small pitch difference has turned into a
        # large phase difference.  Over the visited positions the cogging force is the ripple's
        # held-force term when ≥ 90 % of its energy there is a multiple of the ripple's profile
        # sin(2πx/p_r + φ_r) (that multiple is −A_r·F_hold)
        x_lo, x_hi = x_range[r["axis"]]
        xs = np.linspace(float(x_lo), float(x_hi), 2001)
        fc = c["parameters"]["amplitude"] * np.sin(2 * np.pi * xs / pc + c["parameters"]["phase"])
        fr = np.sin(2 * np.pi * xs / pr + r["parameters"]["phase"])
        cr, cc, rr = float(fc @ fr), float(fc @ fc), float(fr @ fr)
        if cc > 0 and rr > 0 and cr * cr >= 0.9 * cc * rr:
            same = True
            f_hold = -(cr / rr) / max(r["parameters"]["amplitude"], 1e-300)
    return same, float(f_hold)


def _merge_ripple_holding_force(effects: list, x_range: Sequence[tuple[float, float]] | None = None) -> list:
    """A cogging force with the pitch and the phase (or opposite phase) of an accepted
    force-constant ripple on the same axis is the ripple acting on a static holding force
    F_hold = ±A_cogging/A_ripple: reported as that, on the ripple, not as a second effect
    (``holding_force`` in its parameters: the force the amplifier produces at rest, N, equal to
    the static force it holds — e.g. an offset force that integral action hides; the fitted
    model keeps both terms, which together are exactly that).  Same pitch within 3 × the larger CI
    (at least 1.5 % relative), phase difference within 3 × the CIs (at least 0.15 rad) of 0 or π.
    The floors: fitted freely, the small cogging term's pitch and phase absorb a little of what
    else is left and land 0.2–1 % / 0.03–0.12 rad away from the ripple's, outside their own CIs
    (independent machines with integral action and a 1–3 % offset force: the cogging's amplitude
    over the ripple's gave the offset force to 3 %).  ``x_range`` ((n_axes,) pairs (x_lo, x_hi),
    m): the positions visited; with it, a pair outside these tolerances is also merged when the
    two forces agree where the machine moved (independent machine 600225: 47.2 mm against a
    50.3 mm ripple, 0.1 rad apart at the middle of the positions, the amplitude ratio gave the
    0.102 N offset force to 1.4 %).

    The ripple's own fit has a held force f_h (its ``holding_force``,
    :class:`~gpff_opt.diagnosis.effects.ForceConstantRippleCandidate`); a merged cogging term adds
    to it.  A ripple whose held force is significant (|f_h| above its 95 % half-width), or that
    took up a cogging term, is labelled "force-constant ripple on a held force of X N"."""
    out = list(effects)
    for r in [e for e in effects if e["name"] == "force_constant_ripple"]:
        # the ripple's own held-force part (its fit has one, see ForceConstantRippleCandidate)
        fh, ci_fh = r["parameters"].get("holding_force"), r["ci"].get("holding_force")
        held = fh is not None and ci_fh is not None and abs(fh) > ci_fh
        for c in [e for e in out if e["name"] == "cogging" and e["axis"] == r["axis"]]:
            same, f_hold = _holds_ripple(r, c, x_range)
            if same and r["parameters"]["amplitude"] > 0:
                # the cogging term b·sin(θ + φ) = −A_r·F_hold·sin(θ + φ_r) (ripple w = −A sin·F_amp),
                # on top of the held force the ripple's own fit has
                r["parameters"]["holding_force"] = float(f_hold) + float(fh or 0.0)
                r["units"]["holding_force"] = "N"
                r["ci"]["holding_force"] = None
                r.setdefault("ci_joint", {})["holding_force"] = None
                r["merged"] = {"cogging": c["parameters"], "explained_fraction": c["explained_fraction"]}
                if r["explained_fraction"] is not None and c["explained_fraction"] is not None:
                    r["explained_fraction"] = float(min(1.0, r["explained_fraction"] + c["explained_fraction"]))
                out.remove(c)
                held = True
        if held:
            r["label"] = f"force-constant ripple on a held force of {r['parameters']['holding_force']:.3g} N"
    return out


def _gain_equivalent(rec: dict | None) -> dict:
    """The amplifier-gain error g (k = k0·(1 + g)) that a recalibration of mass and damping
    equals: the loop sees m/k and d/k, so 1 + g = m0/m_fit (and d0/d_fit); ``consistent`` when
    the two agree within their 95 % intervals."""
    if rec is None:
        return {}
    m, d = rec["mass"], rec["damping"]
    g_m = m["nominal"] / m["fitted"] - 1.0 if m["fitted"] > 0 else None
    g_d = (d["nominal"] / d["fitted"] - 1.0) if d["nominal"] and d["fitted"] and d["fitted"] > 0 else None
    ci_m = None if m["ci"] is None or g_m is None else abs(m["nominal"] / m["fitted"] ** 2) * m["ci"]
    ci_d = None if d["ci"] is None or g_d is None else abs(d["nominal"] / d["fitted"] ** 2) * d["ci"]
    consistent = None
    if g_m is not None and g_d is not None and ci_m is not None and ci_d is not None:
        consistent = bool(abs(g_m - g_d) <= float(np.hypot(ci_m, ci_d)))
    return {"equivalent_gain_error": g_m, "equivalent_gain_error_ci": ci_m,
            "equivalent_gain_error_from_damping": g_d, "consistent": consistent}


def _pct(x: float | None) -> str:
    if x is None:
        return "an unknown share"
    if x < 0.01:
        return f"{100 * x:.2g} %"
    return f"{100 * x:.0f} %"


def _bonf_z(alpha: float, m: int) -> float:
    from scipy import stats

    return float(stats.norm.isf(alpha / (2.0 * max(m, 1))))
