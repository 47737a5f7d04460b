"""Benchmark: the sim-to-real gap diagnosis on machines whose effects are withheld from it.

    python benchmarks/diagnosis.py [--family own|independent|all] [--quick] [--json FILE] [--jobs J]
                                   [--seed S] [--cases-dir DIR [--reuse-cases]] [--scheduler local:N|ADDRESS]

``--scheduler`` runs the cases on Dask (the ``[dask]`` extra): ``local:N`` worker processes on
this machine or the address of a running scheduler; without it (and without ``--jobs``) they run
serially as before.

Two families of machines, scored by one scorer (:func:`score`) and summarised per family with
the same keys (:func:`summarise`):

* ``own`` (default): the library's own higher-fidelity simulator, below;
* ``independent``: machines written with numpy/scipy only (``benchmarks/independent_family.py``,
  no code shared with the library's simulator or effect classes), handed to the diagnosis the way
  a user does: a ``gpff-model`` version-2 file and a ``gpff-trials-1`` file (``--cases-dir`` keeps
  them, with the truth record, one folder per case; ``--reuse-cases`` diagnoses the stored ones
  again instead of re-simulating them: the family shares no code with the library, so its data
  do not change with it).

Own family: "measured" trials come from a higher-fidelity simulator (:mod:`gpff_opt.diagnosis.synthetic`):
the nominal mass–damper machine (PID + low-pass, 5 kHz) with its mass and damping off by up to
±5 % and ±20 %, sensor noise of 10–40 nm, and hidden effects whose kind and parameters are
drawn at random.  The diagnosis sees only the nominal model and the trials.  Cases:

* ``null``: noise and parameter mismatch only;
* ``single``: one in-library effect (force-constant ripple, cogging, Coulomb and Stribeck
  friction, amplifier gain, time delay, cable slab, position-dependent mass, flexible mode,
  cross-axis coupling on a two-axis machine);
* ``pair``: ripple + Coulomb, ripple + cable slab, gain + position-dependent mass, and random
  pairs;
* ``out_of_library``: v·|v| drag, position-dependent damping, actuator hysteresis.

Plus the paper's Section IV-C made automatic (``wire_bonder`` in the JSON): the wire bonder of
``problems/wire_bonder.py`` stripped of its force-constant ripple is the "sim", the full simulator
the "real" machine; 10 jittered start positions over ±27 mm on both axes × 2 speeds (0.4 and
0.2 m/s, the problem's own 4 mm / 3 mm back-and-forth moves) × 2 repeats; checked: ripple found
on axis 0 (y1), pitch within 2 % of the magnet pitch, withheld gap of that axis shrinks ≥ 90 %.

Experiment (one axis): 5 jittered start positions over 0.2 m × 2 speeds (0.15 and 0.3 m/s,
back-and-forth moves of 20 mm) × 2 repeats = 20 trials × 2000 samples; two axes: 3 positions ×
3 moves (each axis alone, both) × 2 speeds × 2 repeats.

Scoring (the JSON documents it per case):

* a case's *found set* is the names in ``effects``; an amplifier gain, which closed-loop
  position data cannot tell from a common change of mass and damping, counts as found when it
  is reported in ``aliased`` (and never as a false attribution there);
* ``null_false_positive_rate``: null cases with any named effect or the verdict "unexplained";
* ``single_top1_rate`` / ``single_exact_rate``: the effect with the largest explained share is
  the hidden one / the found set equals the hidden set; ``pair_exact_rate`` likewise;
* ``pitch_rel_error_max``: over found ripple and cogging; amplitude, Coulomb level and delay
  errors likewise (``*_rel_error_max``);
* ``shrink_median``: median withheld shrink 1 − √(G_final/G_nominal) over in-library cases;
* ``out_of_library_flag_rate``: out-of-library cases with the verdict "unexplained" and no
  named effect (``out_of_library_unexplained_rate`` counts the verdict alone,
  ``out_of_library_wrong_named_rate`` those where an in-library effect is also named);
* ``single_top1_by_kind``: per hidden kind, cases, top-1 hits and what was named instead;
* ``seconds_per_diagnosis``: median, 95th percentile and maximum of the diagnosis time (wall clock;
  ``cpu_seconds_per_diagnosis`` the same for the CPU time of the diagnosing process, the number a
  loaded machine inflates least);
* ``*_visible`` (independent family, full run): the single/pair rates over the cases whose every
  hidden effect leaves a trace in the noise-free error with a peak of at least 5 σ of the sensor
  noise (its *signature*, recorded in the truth); ``n_single_invisible`` / ``n_pair_invisible``
  count the others.  Both numbers are reported: the plain rate is the headline, the visible one
  says how much of a miss is an effect no data of that experiment could show.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from gpff_opt.diagnosis import diagnose  # noqa: E402
from gpff_opt.diagnosis import synthetic as sy  # noqa: E402

SINGLE_1AX = ["force_constant_ripple", "cogging", "coulomb_friction", "stribeck_friction", "amplifier_gain",
              "time_delay", "cable_slab", "position_dependent_mass", "flexible_mode"]
PAIRS_FIXED = [("force_constant_ripple", "coulomb_friction"), ("force_constant_ripple", "cable_slab"),
               ("amplifier_gain", "position_dependent_mass")]
PAIR_POOL = ["force_constant_ripple", "cogging", "coulomb_friction", "time_delay", "cable_slab",
             "position_dependent_mass", "flexible_mode", "amplifier_gain"]


def plan(quick: bool, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    cases = []
    if quick:
        n_null, singles, pairs, ool = 3, ["force_constant_ripple", "coulomb_friction", "cogging", "time_delay",
                                          "cable_slab", "amplifier_gain"], list(PAIRS_FIXED[:2]), 2
        per_single = 1
    else:
        n_null, singles, pairs, ool = 100, SINGLE_1AX + ["cross_axis_coupling"], None, 30
        per_single = 10
    k = 0
    for _ in range(n_null):
        cases.append({"kind": "null", "effects": [], "n_axes": 1, "seed": seed * 100000 + k}); k += 1
    for name in singles:
        for _ in range(per_single):
            cases.append({"kind": "single", "effects": [name], "n_axes": 2 if name == "cross_axis_coupling" else 1,
                          "seed": seed * 100000 + k}); k += 1
    if pairs is None:
        pairs = []
        for p in PAIRS_FIXED:
            pairs += [p] * 10
        while len(pairs) < 60:
            a, b = rng.choice(PAIR_POOL, 2, replace=False)
            if {a, b} != {"coulomb_friction", "stribeck_friction"}:
                pairs.append((str(a), str(b)))
    for a, b in pairs:
        cases.append({"kind": "pair", "effects": [a, b], "n_axes": 1, "seed": seed * 100000 + k}); k += 1
    for j in range(ool):
        cases.append({"kind": "out_of_library", "effects": [sy.OUT_OF_LIBRARY_KINDS[j % 3]], "n_axes": 1,
                      "seed": seed * 100000 + k}); k += 1
    return [{"family": "own", **c} for c in cases]


def _measure(case: dict):
    rng = np.random.default_rng(case["seed"])
    nom = sy.test_machine(case["n_axes"])
    for attempt in range(10):
        if case["n_axes"] == 1:
            P = sy.jittered_positions(5, 1, rng)
        else:
            P = sy.jittered_positions(3, 2, rng)
        conds = sy.design(nom, P)
        truth = sy.draw_truth(nom, case["kind"], rng, effects=case["effects"], axis=0)
        noise = float(rng.uniform(1e-8, 4e-8))
        try:
            recs = sy.measure(truth.model, conds, noise_std=noise, seed=rng)
        except Exception:
            continue
        if max(float(np.max(np.abs(r.e))) for r in recs) < 1e-4:   # a stable, sane machine
            return nom, truth, recs, noise
    raise RuntimeError("could not draw a stable hidden-truth machine")


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def _param_errors(true_e: dict, found: dict) -> dict:
    """Relative errors of a found effect's parameters against the hidden one's (a truth-record
    entry ``{"name", "axis", "parameters"}``)."""
    t, f = true_e["parameters"], found["parameters"]
    n = true_e["name"]
    out = {}
    if n in ("force_constant_ripple", "cogging"):
        out["pitch"] = _rel(f["pitch"], t["pitch"])
        out["amplitude"] = _rel(f["amplitude"], t["amplitude"])
    elif n == "coulomb_friction":
        out["level"] = _rel(f["level"], t["level"])
    elif n == "stribeck_friction":
        out["level"] = _rel(f["coulomb"], t["coulomb"])
        out["static"] = _rel(f["static"], t["static"])
        out["v_stribeck"] = _rel(f["v_stribeck"], t["v_stribeck"])
    elif n == "time_delay":
        out["delay"] = _rel(f["delay_samples"], t["delay_samples"])
    elif n == "cable_slab":
        k_t = t["k_mid"] + t["k_slope"] * (f["x_mid"] - t["x_mid"])
        out["k_mid"] = _rel(f["k_mid"], k_t)
        out["k_slope"] = _rel(f["k_slope"], t["k_slope"])
    elif n == "position_dependent_mass":
        x = np.linspace(f["center"] - f["half_range"], f["center"] + f["half_range"], 21)
        xt = (x - t["center"]) / t.get("half_range", 0.1)    # the own family's half range is 0.1 m
        xf = (x - f["center"]) / f["half_range"]
        pt = t["slope"] * xt + t["curvature"] * xt**2
        pf = f["slope"] * xf + f["curvature"] * xf**2
        out["mass_profile"] = float(np.max(np.abs((pf - pf.mean()) - (pt - pt.mean()))) / max(np.ptp(pt), 1e-12))
    elif n == "flexible_mode":
        out["m2"] = _rel(f["m2"], t["m2"])
        out["freq_hz"] = _rel(f["freq_hz"], t["freq_hz"])
    elif n == "cross_axis_coupling":
        out["coefficient"] = _rel(f["coefficient"], t["coefficient"])
    return out


def run_case(case: dict) -> dict:
    """Generate, diagnose and score one case (of either family)."""
    t0 = time.perf_counter()
    try:
        if case.get("family", "own") == "independent":
            d, truth, n_trials, n_samples, noise, t1, t2 = _run_independent(case)
        else:
            nom, truth_obj, recs, noise = _measure(case)
            truth = truth_obj.to_dict()
            n_trials, n_samples = len(recs), int(recs[0].n_samples)
            t1 = time.perf_counter()
            d = diagnose(nom, recs)
            t2 = time.perf_counter()
    except Exception as exc:  # a failed case is reported, never scored as a success
        return {**case, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    return score(case, d, truth, n_trials=n_trials, n_samples=n_samples, noise=noise,
                 seconds={"measure": t1 - t0, "diagnose": t2 - t1,
                          "diagnose_cpu": getattr(d, "cpu_seconds", None)})


def _run_independent(case: dict):
    """An independent-family case through files, as a user runs it: model.json + trials.npz."""
    import tempfile

    import independent_family as fam

    if case.get("reuse_cases") and case.get("cases_dir"):
        folder = Path(case["cases_dir"]) / _independent_name(case)
        if _stored_case_valid(case, folder):
            truth = json.loads((folder / "truth.json").read_text(encoding="utf-8"))
            with np.load(folder / "trials.npz") as z:
                n_trials, n_samples = int(z["r"].shape[0]), int(z["r"].shape[1])
            t1 = time.perf_counter()
            d = diagnose(str(folder / "model.json"), str(folder / "trials.npz"))
            return d, truth, n_trials, n_samples, float(truth["noise_std"]), t1, time.perf_counter()
    c = fam.make_case(case)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(case["cases_dir"]) / c["model"]["name"] if case.get("cases_dir") else Path(tmp)
        paths = fam.write_case(c, folder)
        if case.get("cases_dir"):
            (folder / "case.json").write_text(json.dumps(_case_key(case), indent=1), encoding="utf-8")
        t1 = time.perf_counter()
        d = diagnose(paths["model"], paths["trials"])
        t2 = time.perf_counter()
    tr = c["trials"]
    return d, c["truth"], int(tr["r"].shape[0]), int(tr["r"].shape[1]), float(c["noise_std"]), t1, t2


def _independent_name(case: dict) -> str:
    """Folder name of an independent case (as :func:`independent_family.make_case` names its model)."""
    return f"indep-{case['kind']}-{'+'.join(case['effects']) or 'none'}-{case['seed']}"


def _case_key(case: dict) -> dict:
    """What a stored independent case was generated from: its spec and the generator's source hash.

    The independent family imports nothing from the library, so a stored case stays valid across
    library changes; it is regenerated when the spec or ``independent_family.py`` changes."""
    import hashlib

    src = (Path(__file__).resolve().parent / "independent_family.py").read_bytes()
    return {"spec": {k: case.get(k) for k in ("kind", "effects", "seed", "quick", "signatures")},
            "generator_sha256": hashlib.sha256(src).hexdigest()}


def _stored_case_valid(case: dict, folder: Path) -> bool:
    files = [folder / n for n in ("model.json", "trials.npz", "truth.json", "case.json")]
    if not all(f.is_file() for f in files):
        return False
    try:
        return json.loads(files[3].read_text(encoding="utf-8")) == json.loads(json.dumps(_case_key(case)))
    except ValueError:
        return False


def score(case: dict, d, truth: dict, *, n_trials: int, n_samples: int, noise: float, seconds: dict) -> dict:
    """Score one diagnosis against its truth record (rules in the module docstring); one scorer
    for both families.  ``truth``: ``{"kind", "effects": [{"name", "axis", "parameters"}], …}``."""
    t_eff = truth["effects"]
    true_names = sorted(e["name"] for e in t_eff)
    named = sorted(e["name"] for e in d.effects)
    gain_aliased = any("amplifier_gain" in a["effects"] for a in d.aliased)
    eff_aliased = [sorted(a["effects"]) for a in d.aliased if a["kind"] == "effects"]
    found = set(named)
    if "amplifier_gain" in true_names and gain_aliased:
        found.add("amplifier_gain")
    for grp in eff_aliased:      # an aliased group counts as the member that is hidden (if any)
        hit = [g for g in grp if g in true_names]
        if hit:
            found.add(hit[0])
    ranked = sorted(d.effects, key=lambda e: -(e["explained_fraction"] or 0.0))
    top = ranked[0]["name"] if ranked else ("amplifier_gain" if gain_aliased and "amplifier_gain" in true_names
                                           else None)
    errors = {}
    for te in t_eff:
        fe = next((e for e in d.effects if e["name"] == te["name"] and e["axis"] == te["axis"]), None)
        if fe is not None:
            errors[te["name"]] = _param_errors(te, fe)
    return {
        **case, "noise_std": noise, "n_trials": n_trials, "n_samples": n_samples,
        "truth": truth, "true_names": true_names, "named": named, "found": sorted(found),
        "aliased": d.aliased, "top": top, "exact": sorted(found) == true_names,
        "top1": (top in true_names) if true_names else None,
        "verdict": d.verdict, "verdict_text": d.verdict_text, "unexplained_fraction": d.unexplained_fraction,
        "shrink": d.ladder.shrink, "shrink_after_recalibration": d.ladder.shrink_after_recalibration,
        "found_effects": [{k: e[k] for k in ("name", "axis", "parameters", "ci", "explained_fraction")}
                          for e in d.effects],
        "rejected": [{k: r.get(k) for k in ("name", "axis", "reason")} for r in d.rejected],
        "recalibration": [{"axis": r["axis"], "mass_relative": r["mass"]["relative"],
                           "damping_relative": r["damping"]["relative"]} for r in d.recalibration],
        "parameter_errors": errors, "seconds": seconds,
    }


def wire_bonder_case(n_pos: int = 10, seed: int = 0) -> dict:
    """Section IV-C of the paper, automatic (module docstring)."""
    from dataclasses import replace

    import problems.wire_bonder as wb
    from gpff_opt.diagnosis import MachineModel
    from gpff_opt.reference.differences import finite_difference

    t0 = time.perf_counter()
    cfg = wb.WireBonderConfig()
    sim = MachineModel.from_simulator(wb.build_machine(cfg, ripple=False), "wire-bonder (no ripple)")
    real = wb.build_machine(cfg, ripple=True, seed=seed + 1)
    rng = np.random.default_rng(seed)
    base = np.linspace(-27e-3, 23e-3, n_pos)
    P = np.column_stack([base + rng.uniform(-1.5e-3, 1.5e-3, n_pos),
                         rng.permutation(np.linspace(-25e-3, 22e-3, n_pos))])
    recs = []
    for speed in (cfg.v_max, 0.5 * cfg.v_max):
        ref = wb.reference(replace(cfg, v_max=speed))
        r = ref.r - ref.r[0]
        f = np.zeros_like(r)
        for i, ax in enumerate(sim.axes):      # the sim model's own feedforward
            f[:, i] = (ax.mass * finite_difference(r[:, i], 2, cfg.Ts)
                       + ax.damping * finite_difference(r[:, i], 1, cfg.Ts)) / ax.gain
        for p in P:
            s = real.at(p, r)
            recs += [s(f).with_(repeat=k, meta={}) for k in range(2)]
    t1 = time.perf_counter()
    d = diagnose(sim, recs)
    t2 = time.perf_counter()
    rip = [e for e in d.effects if e["name"] == "force_constant_ripple"]
    pitch_err = abs(rip[0]["parameters"]["pitch"] - cfg.magnet_pitch) / cfg.magnet_pitch if rip else None
    shrink0 = d.ladder.rungs[-1].shrink_per_axis[0] if d.ladder.rungs else None
    return {"n_trials": len(recs), "n_samples": [int(recs[0].n_samples), int(recs[-1].n_samples)],
            "verdict": d.verdict, "verdict_text": d.verdict_text,
            "effects": [{k: e[k] for k in ("name", "axis", "parameters", "ci", "explained_fraction")} for e in d.effects],
            "true_pitch": cfg.magnet_pitch, "true_amplitude": cfg.ripple_amplitude,
            "pitch_rel_error": pitch_err, "withheld_shrink_axis0": shrink0, "withheld_shrink": d.ladder.shrink,
            "ok": bool(rip and rip[0]["axis"] == 0 and pitch_err <= 0.02 and shrink0 is not None and shrink0 >= 0.9),
            "seconds": {"measure": t1 - t0, "diagnose": t2 - t1}}


def summarise(results: list[dict]) -> dict:
    ok = [r for r in results if "error" not in r]
    by = lambda k: [r for r in ok if r["kind"] == k]  # noqa: E731
    null, single, pair, ool = by("null"), by("single"), by("pair"), by("out_of_library")

    def rate(xs, f):
        return float(np.mean([bool(f(x)) for x in xs])) if xs else None

    def err_max(key_names, keys):
        vals = [r["parameter_errors"][n][k] for r in single + pair for n in key_names
                if n in r["parameter_errors"] for k in keys if k in r["parameter_errors"][n]]
        return float(max(vals)) if vals else None

    def visible(r) -> bool:
        """Every hidden effect's signature peak ≥ 5 σ of the noise (True without signatures)."""
        return all(te.get("signature_max", math.inf) >= 5.0 * r["noise_std"] for te in r["truth"]["effects"])

    shrinks = [r["shrink"] for r in single + pair if r["shrink"] is not None]
    one_axis_times = [r["seconds"]["diagnose"] for r in ok if r["n_axes"] == 1]
    times = [r["seconds"]["diagnose"] for r in ok]
    cpu = [r["seconds"]["diagnose_cpu"] for r in ok if r["seconds"].get("diagnose_cpu") is not None]
    by_kind: dict = {}
    for r in single:
        k = by_kind.setdefault(r["true_names"][0], {"n": 0, "top1": 0, "exact": 0, "named_instead": {}})
        k["n"] += 1
        k["top1"] += bool(r["top1"])
        k["exact"] += bool(r["exact"])
        if not r["top1"]:
            key = "+".join(r["named"]) or f"nothing ({r['verdict']})"
            k["named_instead"][key] = k["named_instead"].get(key, 0) + 1
    return {
        "n_cases": len(results), "n_errors": len(results) - len(ok),
        "n_null": len(null), "n_single": len(single), "n_pair": len(pair), "n_out_of_library": len(ool),
        "null_false_positive_rate": rate(null, lambda r: r["named"] or r["verdict"] == "unexplained"),
        "single_top1_rate": rate(single, lambda r: r["top1"]),
        "single_exact_rate": rate(single, lambda r: r["exact"]),
        "pair_exact_rate": rate(pair, lambda r: r["exact"]),
        "single_top1_rate_visible": rate([r for r in single if visible(r)], lambda r: r["top1"]),
        "pair_exact_rate_visible": rate([r for r in pair if visible(r)], lambda r: r["exact"]),
        "n_single_invisible": sum(not visible(r) for r in single),
        "n_pair_invisible": sum(not visible(r) for r in pair),
        "pitch_rel_error_max": err_max(["force_constant_ripple", "cogging"], ["pitch"]),
        "ripple_amplitude_rel_error_max": err_max(["force_constant_ripple"], ["amplitude"]),
        "cogging_amplitude_rel_error_max": err_max(["cogging"], ["amplitude"]),
        "coulomb_level_rel_error_max": err_max(["coulomb_friction", "stribeck_friction"], ["level"]),
        "delay_rel_error_max": err_max(["time_delay"], ["delay"]),
        "shrink_median": float(np.median(shrinks)) if shrinks else None,
        "shrink_min": float(np.min(shrinks)) if shrinks else None,
        "out_of_library_flag_rate": rate(ool, lambda r: r["verdict"] == "unexplained" and not r["named"]),
        "out_of_library_unexplained_rate": rate(ool, lambda r: r["verdict"] == "unexplained"),
        "out_of_library_wrong_named_rate": rate(ool, lambda r: bool(r["named"])),
        "single_top1_by_kind": dict(sorted(by_kind.items())),
        "seconds_per_diagnosis": {
            "median": float(np.median(times)) if times else None,
            "p95": float(np.percentile(times, 95)) if times else None,
            "max": float(np.max(times)) if times else None},
        "cpu_seconds_per_diagnosis": {
            "median": float(np.median(cpu)) if cpu else None,
            "p95": float(np.percentile(cpu, 95)) if cpu else None,
            "max": float(np.max(cpu)) if cpu else None},
        "seconds_per_diagnosis_1axis_20x2000": {
            "median": float(np.median(one_axis_times)) if one_axis_times else None,
            "max": float(np.max(one_axis_times)) if one_axis_times else None},
        "errors": [{"kind": r["kind"], "effects": r["effects"], "seed": r["seed"], "error": r["error"]}
                   for r in results if "error" in r],
        "failures": [{"kind": r["kind"], "seed": r["seed"], "true": r["true_names"], "found": r["found"],
                      "verdict": r["verdict"]} for r in ok
                     if (r["kind"] in ("single", "pair") and not r["exact"])
                     or (r["kind"] == "null" and (r["named"] or r["verdict"] == "unexplained"))
                     or (r["kind"] == "out_of_library" and not (r["verdict"] == "unexplained" and not r["named"]))],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", choices=("own", "independent", "all"), default="own",
                    help="which machines: the library's own simulator, the independent family, or both")
    ap.add_argument("--quick", action="store_true", help="a reduced run (about a minute per family)")
    ap.add_argument("--json", type=Path, default=None, help="write the results to this file")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    ap.add_argument("--scheduler", default=None, metavar="local:N|ADDRESS",
                    help="run the cases on Dask ([dask] extra): local:N worker processes or a scheduler address")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None, help="run only the first LIMIT cases of each family")
    ap.add_argument("--cases-dir", type=Path, default=None,
                    help="keep the independent family's model, trial and truth files here")
    ap.add_argument("--reuse-cases", action="store_true",
                    help="with --cases-dir: diagnose the independent cases stored there (generated from the same "
                         "spec by the same independent_family.py) instead of simulating them again")
    ap.add_argument("--wire-bonder-only", action="store_true", help="run only the wire-bonder case")
    ap.add_argument("--jsonl", type=Path, default=None,
                    help="also append every case's result to this file as it finishes (one JSON line each)")
    ap.add_argument("--interleave", action="store_true",
                    help="run the cases round-robin over (family, kind), so that a partial run is a sample of all")
    ap.add_argument("--reverse", action="store_true",
                    help="run the (interleaved) case list from its end: a second process can share a long run")
    ap.add_argument("--from-jsonl", type=Path, default=None,
                    help="do not run: summarise the results in this --jsonl file (e.g. of a partial run)")
    args = ap.parse_args(argv)
    if args.scheduler is not None:  # a bad spec or a missing [dask] extra: one line before any case runs
        from gpff_opt.sweep.executor import import_distributed, parse_scheduler

        parse_scheduler(args.scheduler)
        import_distributed()
    families = ["own", "independent"] if args.family == "all" else [args.family]
    if args.from_jsonl:
        lines = args.from_jsonl.read_text(encoding="utf-8").splitlines()
        results = list({(r.get("family", "own"), r["seed"]): r for r in map(json.loads, filter(str.strip, lines))}.values())
        summaries = {f: summarise([r for r in results if r.get("family", "own") == f]) for f in families}
        for fam_name, sm in summaries.items():
            print(f"== family: {fam_name} ({len([r for r in results if r.get('family', 'own') == fam_name])} cases)")
            print(json.dumps({k: v for k, v in sm.items() if k not in ("failures", "errors")}, indent=2))
        if args.json:
            args.json.write_text(json.dumps({"summaries": summaries, "from_jsonl": str(args.from_jsonl)}, indent=1))
        return 0
    cases = []
    if not args.wire_bonder_only:
        for fam_name in families:
            fc = plan(args.quick, args.seed) if fam_name == "own" else _independent_plan(args.quick, args.seed)
            cases += fc[:args.limit] if args.limit else fc
    if args.cases_dir:
        cases = [{**c, "cases_dir": str(args.cases_dir), "reuse_cases": bool(args.reuse_cases)}
                 if c["family"] == "independent" else c for c in cases]
    elif args.reuse_cases:
        ap.error("--reuse-cases needs --cases-dir")
    if args.interleave:
        cases = _round_robin([_round_robin(_groups(g, lambda c: tuple(c["effects"])))
                              for g in _groups(cases, lambda c: (c["family"], c["kind"]))])
    if args.reverse:
        cases = cases[::-1]
    t0 = time.perf_counter()
    from gpff_opt.sweep.executor import open_scheduler

    with open_scheduler(args.scheduler) as client:     # None: serial (or --jobs processes)
        wb_future = client.submit(_wire_bonder_safe, pure=False, priority=100) \
            if client is not None and "own" in families else None
        wb = _wire_bonder_safe() if "own" in families and wb_future is None else None
        if wb is not None:
            _print_wire_bonder(wb)
        results = run_cases(cases, jobs=args.jobs, scheduler=client, jsonl=args.jsonl)
        if wb_future is not None:
            wb = wb_future.result()
            _print_wire_bonder(wb)
    summaries = {}
    for fam_name in families:
        rs = [r for r in results if r.get("family", "own") == fam_name]
        sm = summarise(rs) if rs else {}
        if fam_name == "own" and wb is not None:
            sm["wire_bonder_ok"] = wb.get("ok")
            sm["wire_bonder_pitch_rel_error"] = wb.get("pitch_rel_error")
            sm["wire_bonder_withheld_shrink_axis0"] = wb.get("withheld_shrink_axis0")
        summaries[fam_name] = sm
    seconds_total = time.perf_counter() - t0
    summary = summaries[families[0]] if len(families) == 1 else summaries
    if len(families) == 1:
        summary["seconds_total"] = seconds_total
    out = {"summary": summary, "summaries": summaries, "family": args.family, "cases": results, "wire_bonder": wb,
           "quick": args.quick, "seed": args.seed, "seconds_total": seconds_total,
           "machine": {"python": platform.python_version(), "platform": platform.platform(),
                       "cpus": os.cpu_count()}}
    for fam_name, sm in summaries.items():
        print(f"== family: {fam_name}")
        print(json.dumps({k: v for k, v in sm.items() if k not in ("failures", "errors")}, indent=2))
        if sm.get("failures"):
            print(f"{len(sm['failures'])} case(s) not right:")
            for f in sm["failures"]:
                print("  ", f)
        if sm.get("errors"):
            print(f"{len(sm['errors'])} case(s) failed to run:")
            for f in sm["errors"]:
                print("  ", f)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        from gpff_opt.report import to_jsonable

        args.json.write_text(json.dumps(to_jsonable(out), indent=1, allow_nan=False))
    return 0


#: Expected cost rank of a case by kind (the heaviest first on a cluster: longest-processing-time
#: order shortens the tail of the last, longest cases; results keep the plan's order).
_COST_RANK = {"out_of_library": 3, "pair": 2, "single": 1, "null": 0}


def _wire_bonder_safe() -> dict:
    try:
        return wire_bonder_case()
    except Exception as exc:  # reported, not hidden
        return {"error": f"{type(exc).__name__}: {exc}", "ok": False}


def _print_wire_bonder(wb: dict) -> None:
    print(f"[wire bonder] {wb.get('verdict')}: pitch error {wb.get('pitch_rel_error')}, withheld shrink of axis 0 "
          f"{wb.get('withheld_shrink_axis0')} → {'ok' if wb.get('ok') else 'NOT OK'}", file=sys.stderr)


def run_cases(cases: list, jobs: int = 1, scheduler=None, jsonl: Path | None = None) -> list:
    """Run the cases: on Dask with ``scheduler`` (``local:N``, an address or a Client; the
    heaviest kinds are started first), in ``jobs`` processes, or serially; results in the order
    of ``cases``."""
    results = []
    if scheduler is not None:
        from gpff_opt.sweep.executor import open_scheduler

        from distributed import as_completed

        with open_scheduler(scheduler) as client:
            futures = [client.submit(run_case, c, pure=False, priority=_COST_RANK.get(c.get("kind"), 0))
                       for c in cases]
            index = {f.key: i for i, f in enumerate(futures)}
            done: dict = {}
            for fut in as_completed(futures):            # progress (and --jsonl) as cases finish
                done[index[fut.key]] = fut.result()
                _progress(done[index[fut.key]], len(done), len(cases), jsonl)
            results = [done[i] for i in range(len(cases))]  # the plan's order
    elif jobs > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(jobs) as pool:
            for r in pool.imap(run_case, cases):
                results.append(r)
                _progress(r, len(results), len(cases), jsonl)
    else:
        for c in cases:
            r = run_case(c)
            results.append(r)
            _progress(r, len(results), len(cases), jsonl)
    return results


def _groups(items: list, key) -> list[list]:
    out: dict = {}
    for it in items:
        out.setdefault(key(it), []).append(it)
    return list(out.values())


def _round_robin(groups: list[list]) -> list:
    return [g[i] for i in range(max(map(len, groups), default=0)) for g in groups if i < len(g)]


def _independent_plan(quick: bool, seed: int) -> list[dict]:
    import independent_family as fam

    return fam.plan(quick, seed)


def _progress(r: dict, k: int, n: int, jsonl: Path | None = None) -> None:
    if jsonl is not None:
        from gpff_opt.report import to_jsonable

        with open(jsonl, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(to_jsonable({k_: v for k_, v in r.items() if k_ != "traceback"}), allow_nan=False) + "\n")
    fam_tag = r.get("family", "own")[:5]
    if "error" in r:
        print(f"[{k}/{n}] {fam_tag} {r['kind']} {r['effects']} seed {r['seed']}: ERROR {r['error']}", file=sys.stderr)
    else:
        print(f"[{k}/{n}] {fam_tag} {r['kind']:15s} {'+'.join(r['true_names']) or '-':45s} → {'+'.join(r['found']) or '-':45s} "
              f"{r['verdict']:16s} shrink {r['shrink'] if r['shrink'] is None else round(r['shrink'], 3)} "
              f"({r['seconds']['diagnose']:.1f} s)", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
