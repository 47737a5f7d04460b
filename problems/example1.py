"""Example 1 of the paper: a spatially distributed mass, learned at four positions, modelled by a GP.

    G_m(ρ, q⁻¹) = 1 / (m(ρ)·δ²),   m(ρ) = m̄·(1 − 2(½ − ρ)²),   ρ ∈ [0, 1],   m̄ = 1 kg

with acceleration feedforward f_j = δ²r·θ_j. ILCBF runs 20 trials at P = [0.05 0.35 0.65 0.95]
against the position-independent nominal model G0 = 1/(m̄·δ²), with measurement noise large
enough that θ scatters visibly over trials 13–20 (the bias/scatter the paper attributes to
noise, ref. [21]). One squared-exponential GP is fitted to the 4 × 8 observations by
CasADi + IPOPT and evaluated over [0, 1] (Fig. 4).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpff_opt.framework import fit_position_dependent, learn_at_positions
from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import mass
from gpff_opt.reference.basis import Basis, acceleration
from gpff_opt.reference.trajectory import back_and_forth
from gpff_opt.report import save_figure, write_report
from gpff_opt.tuning import ILCBFProblem

logger = logging.getLogger("gpff_opt.catalogue.example1")

M_BAR = 1.0
TS = 1e-3
TRAINING_POSITIONS = np.array([0.05, 0.35, 0.65, 0.95])
NOISE_STD = 2e-3  # m: large, so that the trial-to-trial scatter of θ is visible, as in Fig. 4
BANDWIDTH_HZ = 10.0


@dataclass(frozen=True)
class Config:
    """Settings of Example 1 (``gpff run example1 --param KEY=VALUE``)."""

    training_positions: tuple = tuple(TRAINING_POSITIONS.tolist())
    noise_std: float = NOISE_STD      # m
    bandwidth_hz: float = BANDWIDTH_HZ
    n_trials: int = 20                # the GP uses trials 13–20


def true_mass(rho):
    """m(ρ) = m̄·(1 − 2(½ − ρ)²) (kg)."""
    rho = np.asarray(rho, dtype=float)
    return M_BAR * (1.0 - 2.0 * (0.5 - rho) ** 2)


def reference():
    return back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=TS, dwell=0.1)


def run(out_dir, *, seed: int = 0, quick: bool = False, solver=None, fitter=None, progress: bool = True,
        cfg: Config | None = None) -> dict:
    cfg = cfg or Config()
    positions = np.asarray(cfg.training_positions, dtype=float).reshape(-1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ref = reference()
    C = pid_lowpass(cfg.bandwidth_hz, M_BAR, TS)
    nominal = ClosedLoop(mass(M_BAR, TS), C)
    basis = Basis([acceleration(0)])
    problem = ILCBFProblem.from_closed_loop(nominal, basis, ref)
    rng = np.random.default_rng(seed)

    def trial_at(pos):
        loop = ClosedLoop(mass(float(true_mass(pos[0])), TS), C)
        return LinearTrial(loop, ref.r, position=pos, noise_std=cfg.noise_std, seed=rng)

    n_trials = cfg.n_trials
    if n_trials < 20:
        from gpff_opt.errors import InputError

        raise InputError(f"n_trials: {n_trials} is below 20 (the GP uses trials 13–20)")
    lo, hi = float(positions.min()), float(positions.max())
    if progress:
        logger.info("ILCBF, %d trials at P = %s m", n_trials, positions.tolist())
    training = learn_at_positions(trial_at, problem, positions, n_trials=n_trials, solver=solver,
                                  progress=progress)
    t_learn = time.perf_counter() - t0
    if progress:
        logger.info("fitting the GP (squared exponential, zero mean, CasADi + IPOPT)")
    t1 = time.perf_counter()
    model = fit_position_dependent(training, basis, trials=(13, 20), fitter=fitter or "casadi-ipopt",
                                   n_restarts=8, seed=seed, progress=progress)
    t_gp = time.perf_counter() - t1
    grid = np.linspace(0.0, 1.0, 201)
    mean, std = model.predict(grid)
    mean, std = mean[:, 0], std[:, 0]
    truth = true_mass(grid)
    inside = (grid >= positions.min() - 1e-12) & (grid <= positions.max() + 1e-12)
    rms = float(np.sqrt(np.mean((mean[inside] - truth[inside]) ** 2)))
    covered = np.abs(mean - truth) <= 2 * std
    X, Y = training.observations((13, 20))
    hp = model.hyperparameters()[0]
    fig = _figure(grid, mean, std, truth, X[:, 0], Y[:, 0])
    fig_name = save_figure(fig, out, "example1_gp")
    report = {
        "problem": "example1",
        "seed": seed,
        "grid": grid,
        "theta_mean": mean,
        "theta_std": std,
        "theta_true": truth,
        "training_positions": positions,
        "training_theta": training.theta((13, 20))[:, :, 0],
        "training_scatter_std": training.theta((13, 20))[:, :, 0].std(axis=1),
        "hyperparameters": hp,
        "log_marginal_likelihood": hp["log_marginal_likelihood"],
        "rms_error_inside": rms,
        "rms_error_inside_relative": rms / M_BAR,
        "band_coverage": float(np.mean(covered)),
        "band_coverage_inside": float(np.mean(covered[inside])),
        "noise_std": cfg.noise_std,
        "seconds": {"ilcbf": t_learn, "gp_fit": t_gp, "total": time.perf_counter() - t0},
        "figures": [fig_name],
        "summary": [
            f"GP posterior mean vs true mass over [{lo:g}, {hi:g}]: RMS error {rms / M_BAR * 100:.2f} % of m̄",
            f"±2σ band covers the true mass at {np.mean(covered[inside]) * 100:.0f} % of the grid inside "
            f"[{lo:g}, {hi:g}] ({np.mean(covered) * 100:.0f} % over [0, 1])",
            "hyperparameters: " + ", ".join(f"{k} = {v:.4g}" for k, v in hp.items()
                                             if isinstance(v, float) and k != "log_marginal_likelihood"),
        ],
    }
    md = ["# Example 1 — spatially distributed mass", "",
          f"m(ρ) = m̄(1 − 2(½ − ρ)²), m̄ = {M_BAR} kg; ILCBF at P = {positions.tolist()}, {n_trials} trials, "
          f"GP on trials 13–20; measurement noise {cfg.noise_std:g} m.", "",
          f"- RMS error of the posterior mean over [{lo:g}, {hi:g}]: **{rms / M_BAR * 100:.2f} % of m̄**",
          f"- ±2σ coverage of the true mass: {np.mean(covered[inside]) * 100:.0f} % inside the training range, "
          f"{np.mean(covered) * 100:.0f} % over [0, 1]",
          f"- log marginal likelihood {hp['log_marginal_likelihood']:.3f} (IPOPT: {hp['solver_status']})", "",
          f"![Fig. 4]({fig_name})", ""]
    write_report(out, report, "\n".join(md))
    return report


def _figure(grid, mean, std, truth, X, Y):
    from gpff_opt.report import new_figure

    fig = new_figure(figsize=(6, 3.6))

    ax = fig.subplots()
    ax.fill_between(grid, mean - 2 * std, mean + 2 * std, color="C0", alpha=0.25, label="θ̄ ± 2σ")
    ax.plot(grid, mean, "C0-", label="posterior mean (8)")
    ax.plot(grid, truth, "k--", label="true mass m(ρ)")
    ax.plot(X, Y, "^", color="C3", ms=4, label="training data (trials 13–20)")
    ax.set_xlabel("position ρ [-]")
    ax.set_ylabel("θ (mass) [kg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def diagnosis_model():
    """The nominal machine model a diagnosis of this problem starts from (``gpff diagnose --model
    example1``): the rigid mass m̄ (legacy δ plant, no delay) with the problem's PID."""
    from gpff_opt.diagnosis.model import MachineModel
    from gpff_opt.plant.axis import AxisPlant
    from gpff_opt.plant.controllers import pid_lowpass

    return MachineModel((AxisPlant(M_BAR, 0.0),), (pid_lowpass(BANDWIDTH_HZ, M_BAR, TS),), TS, "example1")
