"""A stage with a position-dependent flexible mode: snap feedforward θ_snap(ρ) over a 2-D range.

The journal version of the paper (Poot, van Haren, Kostić, Portegies, Oomen, IEEE TCST 32(6),
2024) learns snap feedforward of a stage whose flexible behaviour depends on position, and
chooses the training positions by mutual information (the authors' code: a flexible plate, one
start position plus 7 chosen on a 21 × 21 grid). This problem does the same in simulation.

The machine
-----------
One axis, sampled at 5 kHz, rigid body plus one flexible mode seen at the point of interest:

    G_ρ(δ) = 1/(m δ²) + γ(ρ) / (m (δ² + 2ζω δ + ω²)),     δ = (1 − q⁻¹)/Ts

with m = 5 kg, f = 120 Hz, ζ = 0.03, and the mode's participation at the point of interest
(the product of the mode shape at the actuator and at ρ, the position on a 0.3 m × 0.3 m range):
a plate's first bending shape plus its first torsion shape,

    γ(ρ) = γ̄ + γ_b · cos(πρ1/L) · cos(πρ2/L) + γ_t · 4ρ1ρ2/L²,
    γ̄ = 0.3, γ_b = 0.2, γ_t = 0.15, L = 0.3 m, ρ ∈ [−L/2, L/2]²

(0.5 at the centre, 0.3 at the edge midpoints, 0.45 and 0.15 at opposite corners).
Below the mode, G_ρ⁻¹ ≈ m δ² − (m γ(ρ)/ω²) δ⁴: an acceleration + snap basis with
θ_snap(ρ) ≈ −m γ(ρ)/ω², which varies by a factor 3.4 over the range (θ_acc = m does not vary).
PID with low-pass at 20 Hz; ILCBF's nominal model is the rigid body with m̂ = 1.1 m. The
reference is a 10 mm back-and-forth move (a ≤ 20 m/s², s ≤ 2·10⁶ m/s⁴); encoder noise 10 nm.

The study
---------
ILCBF (8 trials, the GP on trials 4–8) at the training positions; one GP per parameter over ρ
(:func:`gp_template`: a multilinear trend 1, ρ1, ρ2, ρ1ρ2 — the plate's tilts and first torsion
shape — plus a squared exponential with one length scale for the rest, the bending bump; one
length scale because the range is square and a fit of two ARD length scales on the five
positions of the first refit ran both to their lower bound); designs of the same size compared: MI, maximum variance and feedforward variance
(:class:`gpff_opt.design.SequentialDesign`, one start at the centre, candidates the 21 × 21
grid; a kernel hyperparameter that a refit puts on its bound — the length scale, from the first
refit on — is replaced by the template's prior value in the criterion, see
:class:`~gpff_opt.design.SequentialDesign` ``at_bound``), random designs (median over seeds); and
at 9 positions a regular 3 × 3 grid beside MI with the same number of positions.

Scoring is on the 21 × 21 test grid, against local ILCBF at every test position. Every design is
judged on the **same** 441 test positions (``all_max_gp_over_local``: extrapolation outside a
design's training hull counts); ``max_gp_over_local`` (the benchmark's field) is over the test
positions inside the design's hull, which flatters designs with small hulls. To keep it
cheap, local ILCBF there is its **closed-form limit** rather than a trial loop: ILCBF with
W_e = 1, W_f = W_Δf = 0 converges to the θ where Φ̂ᵀe(θ) = 0, i.e.
θ∞ = (Φ̂ᵀΦ)⁻¹Φ̂ᵀ S r with Φ = S G_ρ Ψ of the true loop and Φ̂ of the nominal model (the tests check
that the trial loop reaches it at the training positions). Error 2-norms are expected values
over the measurement noise, E‖e‖² = ‖S r − Φθ‖² + σ² Σ_k Σ_{i≤k} s_i² (s the impulse response of
S), so a GP whose θ equals local ILCBF's scores 1.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpff_opt.design import SequentialDesign, inside_hull, random_subset, regular_grid
from gpff_opt.errors import InputError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, MultilinearMean, SquaredExponential
from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.plant.controllers import pid_lowpass
from gpff_opt.plant.lti import DiscreteTF, mass
from gpff_opt.reference.basis import Basis, acceleration, snap
from gpff_opt.reference.differences import difference_polynomial
from gpff_opt.reference.trajectory import back_and_forth
from gpff_opt.report import save_figure, write_report
from gpff_opt.tuning import ILCBFProblem, ILCBFWeights, filter_basis

logger = logging.getLogger("gpff_opt.catalogue.flexible_stage")


@dataclass(frozen=True)
class Config:
    """Settings of the flexible stage (SI units; ``gpff run flexible-stage --param KEY=VALUE``)."""

    Ts: float = 2e-4
    mass: float = 5.0
    mode_hz: float = 120.0
    mode_damping: float = 0.03
    gamma_mean: float = 0.3
    gamma_bending: float = 0.2       # first bending of the plate: cos(πρ1/L)·cos(πρ2/L)
    gamma_torsion: float = 0.15      # first torsion: 4ρ1ρ2/L²
    size: float = 0.3                # L: the range is [−L/2, L/2]²
    bandwidth_hz: float = 20.0
    nominal_mass_ratio: float = 1.1
    noise_std: float = 1e-8
    move: float = 0.01
    v_max: float = 0.5
    a_max: float = 20.0
    j_max: float = 4e3
    s_max: float = 2e6
    dwell: float = 0.02
    n_trials: int = 8
    gp_trials: tuple = (4, 8)
    grid: int = 21                   # candidates and test positions: grid × grid
    budget: int = 8                  # positions of the sequential and random designs (start included)
    prior_length_scale: float = 1.0  # initial ℓ of the SE kernel, in units of L/2 (the first picks use it)
    design_parameters: tuple = (1,)  # GPs the MI / variance criteria count: θ_snap (θ_acc varies by 0.03 %)
    n_random: int = 10               # random designs (seeds) for the median


def gamma(position: Any, cfg: Config = Config()) -> np.ndarray:
    """γ(ρ): the flexible mode's participation at the point of interest, shape (m,)."""
    P = np.atleast_2d(np.asarray(position, float))
    L = cfg.size
    bend = np.cos(np.pi * P[:, 0] / L) * np.cos(np.pi * P[:, 1] / L)
    return cfg.gamma_mean + cfg.gamma_bending * bend + cfg.gamma_torsion * 4 * P[:, 0] * P[:, 1] / L**2


def plant(position: Any, cfg: Config = Config()) -> DiscreteTF:
    """G_ρ = 1/(m δ²) + γ(ρ)/(m (δ² + 2ζω δ + ω²))."""
    w = 2 * np.pi * cfg.mode_hz
    d = [difference_polynomial(k, cfg.Ts) for k in (2, 1, 0)]
    den = np.zeros(3)
    for c, k in zip((1.0, 2 * cfg.mode_damping * w, w**2), d):
        den[: k.size] += c * k
    g = float(gamma(position, cfg)[0])
    return mass(cfg.mass, cfg.Ts) + DiscreteTF([g / cfg.mass], den, cfg.Ts)


def reference(cfg: Config = Config()):
    return back_and_forth(cfg.move, cfg.v_max, cfg.a_max, cfg.j_max, cfg.s_max, cfg.Ts, dwell=cfg.dwell)


def basis() -> Basis:
    """Acceleration + snap: f = θ_acc δ²r + θ_snap δ⁴r."""
    return Basis([acceleration(0), snap(0)])


def controller(cfg: Config = Config()):
    return pid_lowpass(cfg.bandwidth_hz, cfg.mass, cfg.Ts)


def nominal_loop(cfg: Config = Config()) -> ClosedLoop:
    return ClosedLoop(mass(cfg.nominal_mass_ratio * cfg.mass, cfg.Ts), controller(cfg))


def diagnosis_model(cfg: Config = Config()):
    """The nominal machine model a diagnosis of this problem starts from (``gpff diagnose --model
    flexible-stage``): the rigid body of :func:`nominal_loop` (legacy δ plant, no delay, no
    flexible mode) with the problem's PID — what the flexible mode is the gap to."""
    from gpff_opt.diagnosis.model import MachineModel
    from gpff_opt.plant.axis import AxisPlant

    return MachineModel((AxisPlant(cfg.nominal_mass_ratio * cfg.mass, 0.0),), (controller(cfg),), cfg.Ts,
                        "flexible-stage")


def grid_positions(cfg: Config = Config()) -> np.ndarray:
    """The grid × grid candidate and test positions over [−L/2, L/2]², shape (grid², 2)."""
    h = 0.5 * cfg.size
    return regular_grid([-h, -h], [h, h], [cfg.grid, cfg.grid])


class LocalLimit:
    """Per test position: S r, Φ = S G_ρ Ψ and the noise term, for local ILCBF's closed-form limit
    and for the expected error 2-norm of any θ (O(N) filters per position, no lifted matrices)."""

    def __init__(self, positions: np.ndarray, cfg: Config):
        ref = reference(cfg)
        psi = basis().evaluate(ref)
        phi_hat = filter_basis(nominal_loop(cfg), psi)[:, 0, :]
        C = controller(cfg)
        self.positions = positions
        self.e0, self.phi, self.noise2, self.theta = [], [], [], []
        imp = np.zeros(ref.n_samples)
        imp[0] = 1.0
        for p in positions:
            cl = ClosedLoop(plant(p, cfg), C)
            phi = filter_basis(cl, psi)[:, 0, :]
            e0 = cl.filter_sensitivity(ref.r[:, 0])
            s = cl.filter_sensitivity(imp)
            # ILCBF fixed point (eq. (12) with W_e = 1, W_f = W_Δf = 0): Φ̂ᵀ(e0 − Φθ) = 0
            self.theta.append(np.linalg.solve(phi_hat.T @ phi, phi_hat.T @ e0))
            self.e0.append(e0)
            self.phi.append(phi)
            # E‖S n‖² for white n of variance σ²: σ² Σ_k Σ_{i≤k} s_i²
            self.noise2.append(cfg.noise_std**2 * float(np.sum(np.cumsum(s**2))))
        self.theta = np.array(self.theta)

    def error_2norm(self, theta: np.ndarray) -> np.ndarray:
        """Expected error 2-norm (m) at every position for θ per position, shape (m,)."""
        th = np.atleast_2d(theta)
        if th.shape[0] == 1:
            th = np.repeat(th, len(self.e0), axis=0)
        return np.array([np.sqrt(np.sum((e0 - phi @ t) ** 2) + n2)
                         for e0, phi, t, n2 in zip(self.e0, self.phi, th, self.noise2)])


def gp_template(cfg: Config, fitter=None, seed: int = 0) -> PositionDependentFeedforward:
    """The GP of each parameter over ρ: a multilinear trend (1, ρ1, ρ2, ρ1ρ2) plus a squared
    exponential with one length scale for the deviation from it.

    The trend: over a rectangular range the tensor product of linear functions of ρ1 and ρ2
    (the bilinear interpolant of the range's four corners) is the lowest-order trend that can
    tilt and twist; a plate's rigid tilts and its first torsion shape (≈ ρ1ρ2) lie in it, its
    first bending bump does not and is left to the SE. With a constant mean instead, the
    saddle of the torsion had to come from the SE alone and was pulled back to the constant
    wherever the design left a gap (MI 8 positions 1.38× local at the edge ρ = (0, 150) mm, a
    3 × 3 grid 1.36× between its positions; with a linear trend without ρ1ρ2 the corners are
    1.7–1.8×; benchmarks/README.md).
    """
    h = 0.5 * cfg.size
    # ℓ ≥ 0.3·L/2: the first modes of a plate of size L do not vary on shorter scales, and a fit on
    # a few positions otherwise runs to the lower bound (a 3 × 3 grid: ℓ = 15 mm, θ_snap 67 % off).
    # One length scale for both axes (the range is square): with ARD, the first refit of the
    # sequential designs (5 positions: centre and corners) put both length scales on the lower
    # bound 45 mm, and MI then chose interior positions (see benchmarks/README.md)
    ls = cfg.prior_length_scale * h
    k = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(ls, (0.3 * h, 20 * h))
    return PositionDependentFeedforward(basis(), kernel=k, mean=MultilinearMean([0.0, 0.0], [h, h]),
                                        fitter=fitter or "casadi-ipopt", n_restarts=4, seed=seed,
                                        noise_variance=1e-2, noise_variance_bounds=(1e-8, 1e1))


def _score(model, local: LocalLimit, training: np.ndarray) -> dict:
    th_gp = model.predict(local.positions, return_std=False)
    e_gp = local.error_2norm(th_gp)
    e_loc = local.error_2norm(local.theta)
    ratio = e_gp / e_loc
    inside = inside_hull(training, local.positions)
    return {"ratio": ratio, "inside": inside,
            "max_gp_over_local": float(np.max(ratio[inside])), "median_gp_over_local": float(np.median(ratio[inside])),
            "all_max_gp_over_local": float(np.max(ratio)), "all_median_gp_over_local": float(np.median(ratio)),
            "n_inside": int(inside.sum())}


def run(out_dir, *, seed: int = 0, quick: bool = False, solver=None, fitter=None, progress: bool = True,
        cfg: Config | None = None) -> dict:
    """Compare MI, max-variance, 3 × 3 grid and random designs; write report and figures."""
    cfg = cfg or Config()
    if cfg.n_trials < cfg.gp_trials[1]:
        raise InputError(f"n_trials: {cfg.n_trials} is below the last GP trial {cfg.gp_trials[1]}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = logger.info if progress else (lambda *a, **k: None)
    t_start = time.perf_counter()
    n_random = max(3, cfg.n_random // 2) if quick else cfg.n_random
    ref = reference(cfg)
    B = basis()
    psi = B.evaluate(ref)
    problem = ILCBFProblem.from_closed_loop(nominal_loop(cfg), B, ref, weights=ILCBFWeights(We=1.0, Wf=0.0, Wdf=0.0))
    C = controller(cfg)
    rng = np.random.default_rng(seed)
    theta0 = np.array([cfg.nominal_mass_ratio * cfg.mass, 0.0])

    def trial_at(p):
        return LinearTrial(ClosedLoop(plant(p, cfg), C), ref.r, position=p, noise_std=cfg.noise_std, seed=rng)

    grid = grid_positions(cfg)
    say(f"[flexible-stage] local ILCBF limit at the {len(grid)} test positions")
    t0 = time.perf_counter()
    local = LocalLimit(grid, cfg)
    t_local = time.perf_counter() - t0
    centre = grid[[int(np.argmin(np.linalg.norm(grid, axis=1)))]]

    def learn(positions):
        return learn_at_positions(trial_at, problem, positions, n_trials=cfg.n_trials, solver=solver, theta0=theta0)

    def fit(training):
        X, Y = training.observations(tuple(cfg.gp_trials))
        return gp_template(cfg, fitter, seed).fit(X, Y)

    cases, designs = [], {}
    for crit in ("mi", "variance", "feedforward"):
        t0 = time.perf_counter()
        d = SequentialDesign(grid, gp_template(cfg, fitter, seed), start=centre, criterion=crit, budget=cfg.budget,
                             batch=1, trials=tuple(cfg.gp_trials), basis_matrix=psi,
                             parameters=None if crit == "feedforward" else list(cfg.design_parameters))
        training = learn(d)
        model = d.model_ if d.model_ is not None else fit(training)
        sc = _score(model, local, training.positions)
        designs[crit] = {"training": training, "model": model, "score": sc, "design": d}
        cases.append(_case(crit, training.positions, sc, time.perf_counter() - t0))
        say(f"[flexible-stage] {crit}: {_line(cases[-1])}")
    # MI with as many positions as the 3 × 3 grid (like for like)
    t0 = time.perf_counter()
    n9 = 9
    d = SequentialDesign(grid, gp_template(cfg, fitter, seed), start=centre, criterion="mi", budget=n9, batch=1,
                         trials=tuple(cfg.gp_trials), basis_matrix=psi, parameters=list(cfg.design_parameters))
    training = learn(d)
    model = d.model_ if d.model_ is not None else fit(training)
    sc = _score(model, local, training.positions)
    designs["mi9"] = {"training": training, "model": model, "score": sc, "design": d}
    cases.append(_case(f"mi ({n9})", training.positions, sc, time.perf_counter() - t0))
    say(f"[flexible-stage] mi ({n9}): {_line(cases[-1])}")
    # a regular 3 × 3 grid over the range (9 positions)
    t0 = time.perf_counter()
    h = 0.5 * cfg.size
    training = learn(regular_grid([-h, -h], [h, h], [3, 3]))
    model = fit(training)
    sc = _score(model, local, training.positions)
    designs["grid"] = {"training": training, "model": model, "score": sc}
    cases.append(_case("grid 3x3", training.positions, sc, time.perf_counter() - t0))
    say(f"[flexible-stage] grid 3x3: {_line(cases[-1])}")
    # random designs of the budget's size: the centre plus random candidates, median over seeds
    rand = []
    for s in range(n_random):
        t0 = time.perf_counter()
        training = learn(random_subset(grid, cfg.budget, seed=1000 + s, start=centre))
        model = fit(training)
        sc = _score(model, local, training.positions)
        rand.append((sc, training, model, time.perf_counter() - t0))
    maxes = np.array([r[0]["max_gp_over_local"] for r in rand])
    med_i = int(np.argsort(maxes)[len(maxes) // 2])
    cases.append({"variant": f"{cfg.grid}x{cfg.grid} test grid", "design": "random", "n_positions": cfg.budget,
                  "max_gp_over_local": float(np.median(maxes)),
                  "median_gp_over_local": float(np.median([r[0]["median_gp_over_local"] for r in rand])),
                  "all_max_gp_over_local": float(np.median([r[0]["all_max_gp_over_local"] for r in rand])),
                  "all_median_gp_over_local": float(np.median([r[0]["all_median_gp_over_local"] for r in rand])),
                  "n_seeds": n_random, "max_gp_over_local_per_seed": maxes.tolist(),
                  "seconds": float(sum(r[3] for r in rand) / n_random)})
    designs["random"] = {"training": rand[med_i][1], "model": rand[med_i][2], "score": rand[med_i][0]}
    say(f"[flexible-stage] random (median of {n_random}): {_line(cases[-1])}")

    # judged on the same 441 test positions for every design (extrapolation counted): the hull
    # metric leaves out where a design with a small hull fails
    mi = next(c for c in cases if c["design"] == "mi")
    mi9 = next(c for c in cases if c["design"] == f"mi ({n9})")
    rnd = cases[-1]
    g3 = next(c for c in cases if c["design"] == "grid 3x3")
    checks = {"mi_within_1_2": mi["all_max_gp_over_local"] <= 1.2,
              "mi_beats_median_random": mi["all_max_gp_over_local"] < rnd["all_max_gp_over_local"],
              "mi9_within_1_2": mi9["all_max_gp_over_local"] <= 1.2,
              "grid3x3_as_good_as_mi": g3["all_max_gp_over_local"] <= mi["all_max_gp_over_local"],
              "grid3x3_as_good_as_mi9": g3["all_max_gp_over_local"] <= mi9["all_max_gp_over_local"]}
    figs = _figures(out, cfg, grid, local, designs)
    theta_snap_true = local.theta[:, 1]
    report = {
        "problem": "flexible-stage", "seed": seed, "quick": quick, "config": asdict(cfg),
        "cases": cases, "checks": checks,
        "design_mi": designs["mi"]["design"].to_dict(), "design_variance": designs["variance"]["design"].to_dict(),
        "theta_snap_range": [float(theta_snap_true.min()), float(theta_snap_true.max())],
        "hyperparameters_mi": designs["mi"]["model"].hyperparameters(),
        "timings": {"total": time.perf_counter() - t_start, "local_limit_on_test_grid": t_local},
        "figures": figs,
    }
    report["summary"] = [f"{c['design']:>9s}: {_line(c)}" for c in cases] + [
        f"θ_snap over the range: {theta_snap_true.min():.3e} … {theta_snap_true.max():.3e} kg·s² (local ILCBF limit)",
        f"on all {len(grid)} test positions: MI ({cfg.budget}) ≤ 1.2: {checks['mi_within_1_2']}; MI beats the median "
        f"random design: {checks['mi_beats_median_random']}; MI ({n9}) ≤ 1.2: {checks['mi9_within_1_2']}; 3×3 grid "
        f"as good as MI ({cfg.budget}): {checks['grid3x3_as_good_as_mi']}, as MI ({n9}): {checks['grid3x3_as_good_as_mi9']}",
        f"time: {report['timings']['total']:.1f} s"]
    md = ["# Flexible stage: snap feedforward θ_snap(ρ) and training-position designs", "",
          f"Seed {seed}{' (quick)' if quick else ''}. Error 2-norm ratio GP / local ILCBF (closed-form limit) on the "
          f"{cfg.grid} × {cfg.grid} test grid; 'inside' = inside the convex hull of the training positions.", "",
          "| design | positions | max inside | median inside | max all | median all | s |", "|---|---|---|---|---|---|---|"]
    for c in cases:
        md.append(f"| {c['design']} | {c['n_positions']} | {c['max_gp_over_local']:.3f} | {c['median_gp_over_local']:.3f}"
                  f" | {c['all_max_gp_over_local']:.3f} | {c['all_median_gp_over_local']:.3f} | {c['seconds']:.1f} |")
    md += ["", "## Findings", "", *[f"- {s}" for s in report["summary"]], "",
           "## Why each MI position was chosen", "", "| # | ρ [mm] | reason |", "|---|---|---|"]
    for ch in report["design_mi"]["choices"]:
        md.append(f"| {ch['order']} | ({ch['position'][0] * 1e3:.0f}, {ch['position'][1] * 1e3:.0f}) | {ch['reason']} |")
    md += ["", *[f"![{f}]({f})" for f in figs], ""]
    write_report(out, report, "\n".join(md))
    return report


def _case(design: str, P: np.ndarray, sc: dict, seconds: float) -> dict:
    return {"variant": f"{int(round(np.sqrt(sc['ratio'].size)))}x{int(round(np.sqrt(sc['ratio'].size)))} test grid",
            "design": design, "n_positions": int(len(P)),
            **{k: sc[k] for k in ("max_gp_over_local", "median_gp_over_local", "all_max_gp_over_local",
                                  "all_median_gp_over_local", "n_inside")},
            "positions": P.tolist(), "seconds": float(seconds)}


def _line(c: dict) -> str:
    return (f"{c['n_positions']} positions, GP/local inside the hull max {c['max_gp_over_local']:.3f} median "
            f"{c['median_gp_over_local']:.3f} (whole grid max {c['all_max_gp_over_local']:.3f})")


def _figures(out: Path, cfg: Config, grid: np.ndarray, local: LocalLimit, designs: dict) -> list[str]:
    from gpff_opt.report import new_figure

    n = cfg.grid
    G1, G2 = grid[:, 0].reshape(n, n) * 1e3, grid[:, 1].reshape(n, n) * 1e3
    names = []
    # θ_snap(ρ) ± 2σ of the MI design, chosen positions numbered in order
    d = designs["mi"]
    mean, std = d["model"].predict(grid)
    scale = 1e6
    fig = new_figure(figsize=(8.5, 6))
    ax = fig.add_subplot(projection="3d")
    M = mean[:, 1].reshape(n, n) * scale
    S = std[:, 1].reshape(n, n) * scale
    ax.plot_surface(G1, G2, M, cmap="viridis", alpha=0.85, linewidth=0)
    ax.plot_wireframe(G1, G2, M + 2 * S, color="0.4", linewidth=0.4, rstride=2, cstride=2)
    ax.plot_wireframe(G1, G2, M - 2 * S, color="0.4", linewidth=0.4, rstride=2, cstride=2)
    ax.scatter(grid[:, 0] * 1e3, grid[:, 1] * 1e3, local.theta[:, 1] * scale, s=2, c="k", alpha=0.3,
               label="local ILCBF limit")
    P = d["training"].positions
    th_tr = d["training"].theta(tuple(cfg.gp_trials)).mean(axis=1)[:, 1] * scale
    ax.scatter(P[:, 0] * 1e3, P[:, 1] * 1e3, th_tr, c="r", s=30, depthshade=False, label="training (MI order)")
    for k, (p, t) in enumerate(zip(P, th_tr)):
        ax.text(p[0] * 1e3, p[1] * 1e3, t, f" {k + 1}", color="r", fontsize=9)
    ax.set_xlabel("ρ1 [mm]")
    ax.set_ylabel("ρ2 [mm]")
    ax.set_zlabel("θ_snap [10⁻⁶ kg·s²]")
    ax.set_title("θ_snap(ρ): GP mean ± 2σ (wireframes), MI design")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    names.append(save_figure(fig, out, "theta_snap_surface_mi"))
    # error maps: GP / local per design
    keys = [k for k in ("mi", "variance", "feedforward", "random", "mi9", "grid") if k in designs]
    fig = new_figure(figsize=(4.2 * len(keys), 3.8))
    axs = fig.subplots(1, len(keys), squeeze=False)
    vmax = max(float(np.max(designs[k]["score"]["ratio"])) for k in keys)
    for ax_, k in zip(axs[0], keys):
        sc = designs[k]["score"]
        R = sc["ratio"].reshape(n, n)
        im = ax_.pcolormesh(G1, G2, R, vmin=1.0, vmax=min(vmax, 3.0), cmap="magma_r", shading="nearest")
        out_h = ~sc["inside"].reshape(n, n)
        ax_.contourf(G1, G2, out_h.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
        P = designs[k]["training"].positions
        ax_.plot(P[:, 0] * 1e3, P[:, 1] * 1e3, "co", ms=5)
        for j, p in enumerate(P):
            ax_.annotate(str(j + 1), p * 1e3, textcoords="offset points", xytext=(3, 3), fontsize=7, color="c")
        ax_.set_title(f"{k}: max inside {sc['max_gp_over_local']:.2f}", fontsize=9)
        ax_.set_xlabel("ρ1 [mm]")
        ax_.set_aspect("equal")
    axs[0][0].set_ylabel("ρ2 [mm]")
    fig.colorbar(im, ax=axs[0].tolist(), label="‖e‖₂ GP / local ILCBF (hatched: outside the training hull)")
    names.append(save_figure(fig, out, "error_maps"))
    return names
