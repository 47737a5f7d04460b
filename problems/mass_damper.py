"""One-axis ILCBF demo: learn θ = [d, m] of a mass–damper in a few trials.

The machine is a mass–damper G = 1/(m·δ² + d·δ) with m = 2 kg, d = 10 N·s/m, sampled at
10 kHz, under PID-with-low-pass feedback at 100 Hz bandwidth, with encoder-level measurement
noise (10 nm). The nominal model used by ILCBF is deliberately wrong (m̂ = 2.4 kg,
d̂ = 7 N·s/m): ILCBF still converges because it learns from the measured error, with the
model only shaping the update (Section III-C). A second run adds an actuator force limit at
80 % of the force the unconstrained feedforward needs, solved exactly on all samples.

Every registered solver is run on the same seeded trials, so their θ agree and their time per
update can be compared.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import mass_damper
from gpff_opt.reference.basis import acceleration, velocity
from gpff_opt.reference.trajectory import back_and_forth
from gpff_opt.report import save_figure, write_report
from gpff_opt.tuning import ILCBF, ILCBFProblem, ILCBFWeights, available_solvers, get_solver, learn

logger = logging.getLogger("gpff_opt.catalogue.mass_damper")

TS = 1e-4
M_TRUE, D_TRUE = 2.0, 10.0
M_NOM, D_NOM = 2.4, 7.0
BANDWIDTH_HZ = 100.0
NOISE_STD = 1e-8  # m, encoder-level


@dataclass(frozen=True)
class Config:
    """Settings of the demo (``gpff run mass-damper --param KEY=VALUE``); SI units."""

    m_true: float = M_TRUE
    d_true: float = D_TRUE
    m_nominal: float = M_NOM
    d_nominal: float = D_NOM
    bandwidth_hz: float = BANDWIDTH_HZ
    noise_std: float = NOISE_STD
    force_limit_fraction: float = 0.8  # of the peak force the true θ needs


def build(seed: int = 0, cfg: Config | None = None):
    """Return (trial, problem factory, reference) of the demo."""
    cfg = cfg or Config()
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)
    C = pid_lowpass(cfg.bandwidth_hz, cfg.m_nominal, TS)
    true_loop = ClosedLoop(mass_damper(cfg.m_true, cfg.d_true, TS), C)
    nominal = ClosedLoop(mass_damper(cfg.m_nominal, cfg.d_nominal, TS), C)
    trial = LinearTrial(true_loop, ref.r, position=[0.0], noise_std=cfg.noise_std, seed=seed)
    basis = velocity(0) + acceleration(0)

    def problem(force_limit=None):
        return ILCBFProblem.from_closed_loop(nominal, basis, ref, weights=ILCBFWeights(We=1.0, Wf=0.0, Wdf=0.0),
                                             force_limit=force_limit)

    return trial, problem, ref


def run(out_dir, *, seed: int = 0, quick: bool = False, solver=None, fitter=None, progress: bool = True,
        cfg: Config | None = None) -> dict:
    """Run the demo and write ``report.json``, ``report.md`` and figures to ``out_dir``."""
    cfg = cfg or Config()
    true = [cfg.d_true, cfg.m_true]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_trials = 6 if quick else 10
    solvers = [solver] if solver else available_solvers()
    f_peak_nominal = None
    runs = []
    for constrained in (False, True):
        for name in solvers:
            trial, problem, ref = build(seed, cfg)
            if f_peak_nominal is None:
                psi = problem().psi
                f_peak_nominal = float(np.max(np.abs(psi.force(true))))
            fl = cfg.force_limit_fraction * f_peak_nominal if constrained else None
            slv = get_solver(name)
            if constrained and not slv.SUPPORTS_CONSTRAINTS:
                continue
            if progress:
                logger.info("%s ILCBF with '%s'", 'force-limited' if constrained else 'unconstrained', name)
            t0 = time.perf_counter()
            hist = learn(trial, ILCBF(problem(fl), solver=slv), n_trials, progress=progress, keep_records=True)
            runs.append({
                "solver": name, "constrained": constrained, "force_limit": fl,
                "theta": hist.theta, "error_2norm": hist.error_2norm[:, 0],
                "seconds_per_update": hist.seconds["updates"] / n_trials,
                "seconds": time.perf_counter() - t0,
                "max_force_violation": max(r.max_force_violation for r in hist.results),
                "_hist": hist,
            })
    base = runs[0]
    theta_final = base["theta"][-1]
    rel = np.abs(theta_final - true) / true
    figs = _figures(out, runs)
    report = {
        "problem": "mass-damper",
        "seed": seed,
        "Ts": TS,
        "true_theta": {"damping": cfg.d_true, "mass": cfg.m_true},
        "nominal_model": {"damping": cfg.d_nominal, "mass": cfg.m_nominal},
        "noise_std": cfg.noise_std,
        "n_trials": n_trials,
        "n_samples": int(build(seed, cfg)[2].n_samples),
        "runs": [{k: v for k, v in r.items() if not k.startswith("_")} for r in runs],
        "theta_final": theta_final,
        "theta_rel_error": rel,
        "figures": figs,
        "summary": [
            f"θ after {n_trials} trials: d = {theta_final[0]:.4f} N·s/m, m = {theta_final[1]:.5f} kg "
            f"(true {cfg.d_true}, {cfg.m_true}; rel. error {rel[0]:.1e}, {rel[1]:.1e})",
            f"error 2-norm: {base['error_2norm'][0]:.3e} m in trial 1 → {base['error_2norm'][-1]:.3e} m in trial "
            f"{n_trials}",
        ] + [f"{r['solver']:>15s} {'(force limit)' if r['constrained'] else '':13s} "
             f"{r['seconds_per_update'] * 1e3:7.2f} ms/update" for r in runs],
    }
    md = ["# Mass–damper ILCBF demo", "", f"Seed {seed}, {n_trials} trials, Ts = {TS} s.", "",
          "| solver | force limit | θ_d [N·s/m] | θ_m [kg] | ‖e‖₂ first → last [m] | ms/update |",
          "|---|---|---|---|---|---|"]
    for r in runs:
        md.append(f"| {r['solver']} | {'%.3g N' % r['force_limit'] if r['constrained'] else '—'} | "
                  f"{r['theta'][-1][0]:.4f} | {r['theta'][-1][1]:.5f} | {r['error_2norm'][0]:.2e} → "
                  f"{r['error_2norm'][-1]:.2e} | {r['seconds_per_update'] * 1e3:.2f} |")
    md += ["", *[f"![{f}]({f})" for f in figs], ""]
    write_report(out, report, "\n".join(md))
    return report


def _figures(out: Path, runs: list) -> list[str]:
    from gpff_opt.report import new_figure

    names = []
    fig = new_figure(figsize=(10, 3.5))
    ax = fig.subplots(1, 2)
    for r in runs:
        ls = "--" if r["constrained"] else "-"
        ax[0].semilogy(np.arange(1, len(r["error_2norm"]) + 1), r["error_2norm"], ls, marker="o",
                       label=f"{r['solver']}{' (f_max)' if r['constrained'] else ''}")
    ax[0].set_xlabel("trial")
    ax[0].set_ylabel("‖e‖₂ [m]")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend(fontsize=7)
    hist = runs[0]["_hist"]
    t = np.arange(hist.records[0].n_samples) * TS
    ax[1].plot(t * 1e3, hist.records[0].e[:, 0] * 1e6, label="trial 1 (no feedforward)")
    ax[1].plot(t * 1e3, hist.records[-1].e[:, 0] * 1e6, label=f"trial {len(hist.records)}")
    ax[1].set_xlabel("time [ms]")
    ax[1].set_ylabel("error [µm]")
    ax[1].grid(True, alpha=0.3)
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    names.append(save_figure(fig, out, "convergence"))
    return names


def diagnosis_model():
    """The nominal machine model a diagnosis of this problem starts from (``gpff diagnose --model
    mass-damper``): the nominal mass–damper (legacy δ plant, no delay) with the problem's PID."""
    from gpff_opt.diagnosis.model import MachineModel
    from gpff_opt.plant.axis import AxisPlant
    from gpff_opt.plant.controllers import pid_lowpass

    return MachineModel((AxisPlant(M_NOM, D_NOM),), (pid_lowpass(BANDWIDTH_HZ, M_NOM, TS),), TS, "mass-damper")
