"""``report.json``, ``report.md``, figures and the found model of a diagnosis.

Written through :func:`gpff_opt.report.write_report` (the one report writer).

``report.json`` (format ``"gpff-diagnosis-1"``)
-----------------------------------------------
=========================== ====================================================================
key                         meaning
=========================== ====================================================================
``verdict``                 ``"no_effect_found"``, ``"explained"`` or ``"unexplained"``
``verdict_text``            one sentence for the engineer
``effects``                 list of ``{"name", "axis", "parameters", "ci", "units",
                            "explained_fraction", ...}``: named effects, physical parameters,
                            95 % confidence half-widths; ``explained_fraction`` = the withheld
                            gap that returns when the effect is left out of the final model,
                            over the nominal withheld gap (``ladder_fraction``: its rung's
                            drop in the ladder, which depends on the order)
``aliased``                 list of ``{"effects", "axis", "reason", "experiment", "kind", ...}``:
                            effects the data cannot tell apart, and the experiment that would
``rejected``                effects the selection accepted but the withheld ladder (or the
                            stability check) did not confirm: not attributed
``recalibration``           per axis: nominal/fitted mass and damping with CI (reported apart)
``ladder``                  ``{"rungs": [...], "shrink", "shrink_after_recalibration"}``:
                            withheld gap per rung (see :mod:`gpff_opt.diagnosis.ladder`)
``unexplained_fraction``    withheld gap left at the top of the ladder / nominal gap
``unexplained``             per axis with a remainder above the noise floor: share, where
``gap_map``                 ``{"nominal", "final"}``: by axis, position, phase, speed, frequency
``noise_floor``             per axis: σ (m), degrees of freedom, source (repeats, dwell or residual)
``selection``               every forward-selection step with the candidates' scores
``theta``                   learned θ(ρ) vs the model's θ (when the trials carry θ)
``experiments``             experiments that would sharpen the diagnosis
``model_file``              the model with the effects added (``model.json``, gpff-model-1)
``figures``, ``data``,      figure files, data summary, alpha, run time
``alpha``, ``seconds``
=========================== ====================================================================
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..report import save_figure, write_report

__all__ = ["diagnosis_to_dict", "diagnosis_markdown", "write_diagnosis", "REPORT_FORMAT"]

REPORT_FORMAT = "gpff-diagnosis-1"

#: unit of every SSE in the selection tables (``dsse``, ``cv``, ``cv_base``, ``withheld_sse_before``)
SSE_UNIT = ("σ_w² — the variance of the prewhitened noise floor (an SSE over n samples near n is noise-level; "
            "dimensionless)")


def _strip_map(m: dict) -> dict:
    out: dict[str, Any] = {"axes": []}
    for a in m["axes"]:
        b = dict(a)
        bf = dict(b["by_frequency"])
        for k in ("freq", "residual_psd", "noise_psd"):
            bf.pop(k, None)
        b["by_frequency"] = bf
        out["axes"].append(b)
    return out


def diagnosis_to_dict(d: Any) -> dict:
    """The JSON content of a :class:`~gpff_opt.diagnosis.engine.Diagnosis` (module docstring)."""
    data = d.data
    steps = [{"axis": s.axis, "step": s.step, "chosen": s.chosen, "accepted": s.accepted, "reason": s.reason,
              "aliased_with": s.aliased_with, "withheld_sse_before": s.cv_base, "sse_unit": SSE_UNIT,
              "candidates": sorted(s.candidates, key=lambda c: c["cv"])} for s in d.steps]
    return {
        "format": REPORT_FORMAT,
        "verdict": d.verdict,
        "verdict_text": d.verdict_text,
        "effects": d.effects,
        "aliased": d.aliased,
        "rejected": d.rejected,
        "recalibration": d.recalibration,
        "ladder": d.ladder.to_dict(),
        "unexplained_fraction": d.unexplained_fraction,
        "unexplained": d.unexplained,
        "gap_map": {"nominal": _strip_map(d.gap_map_nominal), "final": _strip_map(d.gap_map_final)},
        "noise_floor": [nz.to_dict() for nz in d.noise],
        "tests": {"nominal": [t.to_dict() for t in d.nominal_test], "final": [t.to_dict() for t in d.final_test]},
        "selection": steps,
        "theta": d.theta,
        "experiments": d.experiments,
        "long_pitch": getattr(d, "long_pitch", []),
        "repeatability": getattr(d, "repeatability", []),
        "data": {"n_trials": data.n_trials, "n_positions": int(data.position_group.max()) + 1,
                 "n_speeds": data.n_speeds, "n_repeated_conditions": len(data.repeated_conditions),
                 "n_samples": [int(b.N) for b in data.batches], "Ts": data.Ts, "n_axes": data.n_axes,
                 "n_folds": data.n_folds},
        "alpha": d.alpha,
        "seconds": d.seconds,
    }


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}{(' ' + unit) if unit else ''}"
    return str(v)


def diagnosis_markdown(d: Any, figures: list | None = None, model_file: str | None = None) -> str:
    """A readable ``report.md``."""
    L = ["# Sim-to-real gap diagnosis", "", f"**Verdict: {d.verdict}** — {d.verdict_text}", ""]
    src = {"repeats": "deviations of repeated trials", "dwell": "the initial dwell (at rest) of every trial",
           "residual": "a model residual (no repeats, dwells too short: no test against it)"}
    L += ["Noise floor from " + "; ".join(f"axis {nz.axis}: {src.get(nz.source, nz.source)}" for nz in d.noise)
          + ".", ""]
    L += ["## Where the gap lies (nominal model)", "",
          "| axis | residual RMS | noise floor | gap RMS | F statistic (1 = noise floor) | largest share (phase) |",
          "|---|---|---|---|---|---|"]
    for a in d.gap_map_nominal["axes"]:
        ph = max(a["by_phase"].items(), key=lambda kv: kv[1]["share"]) if a["by_phase"] else ("—", {"share": 0})
        where = f"{ph[0]} ({100 * ph[1]['share']:.0f} %)" if a["significant"] and ph[1]["share"] > 0 else "— (no gap)"
        L.append(f"| {a['axis']} | {a['rms']:.3g} m | {a['noise_rms']:.3g} m | {a['gap_rms']:.3g} m | "
                 f"{a['test']['F_statistic']:.3g} | {where} |")
    L += ["", "## Recalibration (reported apart)", "", "| axis | mass [kg] | damping [N·s/m] |", "|---|---|---|"]
    for r in d.recalibration:
        m, c = r["mass"], r["damping"]
        L.append(f"| {r['axis']} | {m['nominal']:.5g} → {m['fitted']:.5g} ± {_fmt(m['ci'])} | "
                 f"{c['nominal']:.5g} → {c['fitted']:.5g} ± {_fmt(c['ci'])} |")
    L += ["", "## Effects found", ""]
    if d.effects:
        L += ["| effect | axis | parameters (± 95 %, each alone / all jointly) | explained fraction |",
              "|---|---|---|---|"]
        for e in d.effects:
            ps = ", ".join(f"{k} = {_fmt(v)}" + (f" ± {_fmt(e['ci'].get(k))} / {_fmt(e['ci_joint'].get(k))}"
                                                  if e["ci"].get(k) is not None else "")
                           + (f" {e['units'].get(k, '')}" if e["units"].get(k) else "")
                           for k, v in e["parameters"].items())
            fr = e["explained_fraction"]
            L.append(f"| {e['label']} | {e['axis']} | {ps} | {'—' if fr is None else f'{100 * fr:.1f} %'} |")
        L += ["", "Explained fraction: the gap on withheld positions that returns when the effect is left out of "
              "the final model, over the nominal withheld gap.  Intervals use the full covariance of the fit "
              "(correlated parameters widen them); strongest correlations of the fitted parameters:", ""]
        for e in d.effects:
            for c in e.get("correlation", {}).get("strongest_with_other_components", []):
                if abs(c["correlation"]) >= 0.5:
                    L.append(f"- {e['key']} {c['parameter']} ↔ {c['with']} {c['with_parameter']}: "
                             f"r = {c['correlation']:+.2f}")
            m = np.array(e.get("correlation", {}).get("matrix", [[1.0]]))
            names = e.get("correlation", {}).get("parameters", [])
            for a_ in range(m.shape[0]):
                for b_ in range(a_ + 1, m.shape[0]):
                    if abs(m[a_, b_]) >= 0.5:
                        L.append(f"- {e['key']} {names[a_]} ↔ {names[b_]}: r = {m[a_, b_]:+.2f}")
    else:
        L.append("No named effect.")
    if d.rejected:
        L += ["", "## Candidates not attributed", ""]
        for r in d.rejected:
            L.append(f"- axis {r['axis']}: {r['name']} — {r['reason']}")
    if d.aliased:
        L += ["", "## Aliased (not told apart by these data)", ""]
        for a in d.aliased:
            L.append(f"- axis {a['axis']}: {' / '.join(a['effects'])} — {a['reason']}. Separate with: {a['experiment']}.")
    L += ["", "## Ladder of the withheld gap", "",
          "Gap on positions left out of the fit, G = Σε² − nσ² (m², RMS shown in m); shrink = 1 − √(G/G_nominal).", "",
          "| rung | gap RMS per axis [m] | shrink |", "|---|---|---|"]
    for r in d.ladder.rungs:
        L.append(f"| {r.label} | {', '.join(f'{g:.3g}' for g in r.gap_rms)} | {_fmt(r.shrink)} |")
    for note in getattr(d.ladder, "notes", []):
        L += ["", f"Note: {note}."]
    L += ["", f"Unexplained fraction of the withheld gap: {_fmt(d.unexplained_fraction)}", ""]
    for lp in getattr(d, "long_pitch", []):
        L.append(f"- {lp['text']}")
    for u in d.unexplained:
        w = u["where"]
        L.append(f"- axis {u['axis']}: remainder F statistic {u['F_statistic']:.3g} (mean square of the prewhitened "
                 "residual over the noise floor's); phases "
                 + ", ".join(f"{p['phase']} {100 * p['share']:.0f} %" for p in w["phases"])
                 + "; frequency bands " + ", ".join(f"{b['f_low']:.0f}–{b['f_high']:.0f} Hz" for b in w["frequency_bands"]))
    if d.theta:
        L += ["", "## Learned θ(ρ) vs the model", "", "| parameter | model | departs | max departure | period [m] |",
              "|---|---|---|---|---|"]
        for p in d.theta["parameters"]:
            L.append(f"| {p['name']} | {_fmt(p.get('model'))} | {p.get('departs', '—')} | "
                     f"{_fmt(p.get('max_relative_departure'))} | {_fmt(p.get('dominant_period'))} |")
    if d.experiments:
        L += ["", "## Experiments that would sharpen the diagnosis", ""] + [f"- {e}" for e in d.experiments]
    if model_file:
        L += ["", f"Model with the effects added: `{model_file}` (load with `gpff_opt.diagnosis.MachineModel.load`)."]
    if figures:
        L += [""] + [f"![{f}]({f})" for f in figures]
    L.append("")
    return "\n".join(L)


def _figures(d: Any, out: Path) -> list[str]:
    from ..report import new_figure

    from .data import PHASES

    names = []
    n = d.data.n_axes
    # gap map: by phase and by position, nominal vs final
    fig = new_figure(figsize=(11, 3.2 * n))
    ax = fig.subplots(n, 2, squeeze=False)
    for i in range(n):
        a0, a1 = d.gap_map_nominal["axes"][i], d.gap_map_final["axes"][i]
        ph = [p for p in PHASES if p in a0["by_phase"]]
        x = np.arange(len(ph))
        ax[i, 0].bar(x - 0.2, [a0["by_phase"][p]["gap_rms"] for p in ph], 0.4, label="nominal")
        ax[i, 0].bar(x + 0.2, [a1["by_phase"].get(p, {"gap_rms": 0})["gap_rms"] for p in ph], 0.4, label="with effects")
        ax[i, 0].axhline(a0["noise_rms"], color="k", ls=":", lw=1, label="noise floor")
        ax[i, 0].set_xticks(x)
        ax[i, 0].set_xticklabels([p.replace("_", "\n") for p in ph], fontsize=8)
        ax[i, 0].set_ylabel(f"axis {i}: gap RMS [m]")
        ax[i, 0].legend(fontsize=7)
        pos0 = np.array([p["position"][i] for p in a0["by_position"]])
        o = np.argsort(pos0)
        ax[i, 1].plot(pos0[o], np.array([p["gap_rms"] for p in a0["by_position"]])[o], "o-", label="nominal")
        ax[i, 1].plot(pos0[o], np.array([p["gap_rms"] for p in a1["by_position"]])[o], "s-", label="with effects")
        ax[i, 1].axhline(a0["noise_rms"], color="k", ls=":", lw=1)
        ax[i, 1].set_xlabel(f"start position axis {i} [m]")
        ax[i, 1].set_ylabel("gap RMS [m]")
        ax[i, 1].legend(fontsize=7)
        ax[i, 1].grid(alpha=0.3)
    fig.tight_layout()
    names.append(save_figure(fig, out, "gap_map"))
    # residual spectrum
    fig = new_figure(figsize=(5.5 * n, 3.5))
    ax = fig.subplots(1, n, squeeze=False)
    for i in range(n):
        f0 = d.gap_map_nominal["axes"][i]["by_frequency"]
        f1 = d.gap_map_final["axes"][i]["by_frequency"]
        ax[0, i].loglog(f0["freq"][1:], f0["residual_psd"][1:], label="nominal residual")
        ax[0, i].loglog(f1["freq"][1:], f1["residual_psd"][1:], label="remainder (with effects)")
        ax[0, i].loglog(f0["freq"][1:], f0["noise_psd"][1:], "k:",
                        label={"repeats": "repeat-noise floor", "dwell": "noise floor (initial dwells)"}.get(
                            d.noise[i].source, "noise floor (model residual)"))
        ax[0, i].set_xlabel("frequency [Hz]")
        ax[0, i].set_ylabel(f"axis {i}: PSD [m²/Hz]")
        ax[0, i].legend(fontsize=7)
        ax[0, i].grid(alpha=0.3, which="both")
    fig.tight_layout()
    names.append(save_figure(fig, out, "residual_spectrum"))
    # ladder
    if d.ladder.rungs:
        fig = new_figure(figsize=(max(5, 1.4 * len(d.ladder.rungs)), 3.5))
        ax = fig.subplots()
        labels = [r.label for r in d.ladder.rungs]
        x = np.arange(len(labels))
        w = 0.8 / n
        for i in range(n):
            ax.bar(x + (i - (n - 1) / 2) * w, [r.gap_rms[i] for r in d.ladder.rungs], w, label=f"axis {i}")
            ax.axhline(d.noise[i].sigma, color=f"C{i}", ls=":", lw=1)
        ax.set_xticks(x)
        ax.set_xticklabels([lab.replace(" ", "\n", 1) for lab in labels], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel("withheld gap RMS [m]")
        ax.legend(fontsize=7)
        ax.set_title("gap on withheld positions (dotted: noise floor)", fontsize=9)
        fig.tight_layout()
        names.append(save_figure(fig, out, "ladder"))
    if d.theta:
        ps = [p for p in d.theta["parameters"] if p.get("status") == "ok"]
        if ps:
            fig = new_figure(figsize=(6, 2.6 * len(ps)))
            ax = fig.subplots(len(ps), 1, squeeze=False)
            for k, p in enumerate(ps):
                g, m, s = np.array(p["grid"]), np.array(p["gp_mean"]), np.array(p["gp_std"])
                ax[k, 0].fill_between(g, m - 2 * s, m + 2 * s, alpha=0.3, label="GP ±2σ")
                ax[k, 0].plot(g, m, label="GP mean")
                ax[k, 0].plot(p["positions"], p["values"], "k^", ms=4, label="learned θ")
                if p.get("model") is not None and np.isfinite(p["model"]):
                    ax[k, 0].axhline(p["model"], color="r", ls="--", label="nominal model")
                ax[k, 0].set_ylabel(p["name"])
                ax[k, 0].legend(fontsize=7)
            ax[-1, 0].set_xlabel("start position [m]")
            fig.tight_layout()
            names.append(save_figure(fig, out, "theta"))
    return names


def write_diagnosis(d: Any, out_dir: str | os.PathLike, figures: bool = True, save_model: bool = True) -> dict:
    """Write ``report.json``, ``report.md``, figures and ``model.json`` into ``out_dir``.

    Parameters
    ----------
    d : Diagnosis
        The result of :func:`~gpff_opt.diagnosis.engine.diagnose`.
    out_dir : str or os.PathLike
        Output directory; created if missing.
    figures : bool
        Also write the figures (default True).
    save_model : bool
        Also write the found model as ``model.json`` (default True); a model without a file
        form is reported under ``model_file_error`` instead of raising.

    Returns
    -------
    dict
        The report content (as written to ``report.json``), with ``"paths"``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = diagnosis_to_dict(d)
    model_file = None
    if save_model:
        try:
            model_file = d.model.save(out / "model.json")
            rep["model_file"] = Path(model_file).name
        except Exception as exc:  # a user effect that has no file form: say so, keep the report
            rep["model_file"] = None
            rep["model_file_error"] = str(exc)
    figs = _figures(d, out) if figures else []
    rep["figures"] = figs
    md = diagnosis_markdown(d, figs, rep.get("model_file"))
    paths = write_report(out, rep, md)
    rep["paths"] = paths
    return rep
