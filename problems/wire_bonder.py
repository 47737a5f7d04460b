"""A simulated two-axis wire bonder and the paper's case study (Section IV): centre vs GP vs local ILCBF.

The machine
-----------
An XY stage of a wire bonder: two linear-motor axes, y1 carried by y2, sampled at 10 kHz, each
under PID-with-low-pass feedback. Values (and why they are plausible):

================  ===========================================================================
Ts = 0.1 ms       10 kHz servo rate, typical of back-end equipment (the paper's machine: 8–10 kHz)
m1 = 1.2 kg       y1: bond-head carriage with coil unit — a light, fast axis
d1 = 8 N·s/m      viscous damping of a linear guide / eddy currents
m2 = 3.6 kg       y2 carries y1 (its own carriage plus the whole y1 axis)
d2 = 14 N·s/m
F_c2 = 1.5 N      Coulomb friction of y2's guides (cables and bearings), smooth sign with
                  v_eps = 2 mm/s; covered by the nonlinear basis ψ2 of eq. (13)
τ = 24 mm         magnet pitch of y1's linear motor (pole-pair pitch of 20–30 mm is common)
A = 4 %           force-constant ripple of y1 over the pitch (flux-density variation, ref. [15])
y2 mass           +0.2 % at ±30 mm, quadratic in ρ2: a weaker, smooth position dependence
                  (cable slab dragged along); the paper's θ4 varies much less than θ2
y2 cogging        2 N detent force with a 1 mm period (iron-core motor of the heavier axis):
                  it varies within every move, so no constant θ removes it — the error floor
                  of y2 that centre, GP and local ILCBF share (the paper's Fig. 9, bottom)
bandwidths        250 Hz (y1), 180 Hz (y2); modulus margins ≈ 0.7
noise             2 nm white encoder noise per axis
moves             4 mm (y1) and 3 mm (y2), synchronised, back and forth: each way ≈ 17 ms
                  (v ≤ 0.4 m/s, a ≤ 60 m/s², j ≤ 4·10⁴ m/s³, s ≤ 4·10⁷ m/s⁴), 10 ms dwells
range             ±30 mm per axis
================  ===========================================================================

The nominal model G0 of ILCBF is position independent and 10 % off (m̂1 = 1.32, d̂1 = 7,
m̂2 = 3.3, d̂2 = 12): the feedforward parameters are learned from measured errors, not
taken from the model.

The study
---------
ILCBF (20 trials) at the training positions of Fig. 6 — a grid that samples ρ1 every 6 mm, four
times per magnet pitch (sparser, every GP explains the ripple as noise); one GP per parameter
of eq. (14) from trials 13–20; at each test position M1 centre, M2 GP and M3 local ILCBF (20
trials there); error 2-norms per axis, averaged over evaluation trials with fresh noise.
Section IV-C is checked: a locally periodic kernel recovers the magnet pitch from θ2(ρ) and
extrapolates beyond the training range; it is reported beside the squared exponential.

How the y2 relation depends on the machine: centre, GP and local ILCBF agree on y2 because y2's
position dependence is weak against its error floor (the cogging). With a 0.5 % mass variation
instead of 0.2 %, the GP extrapolating to ρ2 = 28 mm is 50 % and the centre 146 % above local
ILCBF on y2 (measured) — a machine whose y2 varies more needs training positions there.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpff_opt.design import SequentialDesign, inside_hull, nearest_candidates, regular_grid
from gpff_opt.errors import InputError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, LocallyPeriodic, SquaredExponential
from gpff_opt.gp.fitters import spectral_period
from gpff_opt.plant import (
    AxisPlant,
    ClosedLoop,
    Cogging,
    CoulombFriction,
    ForceConstantRipple,
    PositionDependentMass,
    TrialSimulator,
    mass_damper,
    pid_lowpass,
)
from gpff_opt.reference import back_and_forth, rigid_body_basis
from gpff_opt.progress import progress_iter
from gpff_opt.report import save_figure, write_report
from gpff_opt.tuning import ILCBF, ILCBFProblem, filter_basis, learn

MM = 1e-3

logger = logging.getLogger("gpff_opt.catalogue.wire_bonder")


def format_position(p) -> str:
    """A position for messages, in m like every length the package logs: ``(-0.0235, 0.01) m``."""
    return "(" + ", ".join(f"{float(v):.6g}" for v in np.ravel(p)) + ") m"


def format_mm(v: float) -> str:
    """A length in mm for tables and figures, exact to 1 µm and without trailing zeros:
    −0.0245 m → ``-24.5``, 0.01 m → ``10``."""
    return np.format_float_positional(round(float(v) / MM, 3) + 0.0, trim="-")


@dataclass(frozen=True)
class WireBonderConfig:
    """Parameters of the simulated wire bonder (SI units; see the module docstring)."""

    Ts: float = 1e-4
    m1: float = 1.2
    d1: float = 8.0
    m2: float = 3.6
    d2: float = 14.0
    coulomb2: float = 1.5
    v_eps: float = 2e-3
    v_eps_true: float = 2e-3
    noise_std2: float = 2e-9
    cogging2: float = 2.0
    cogging_pitch2: float = 1 * MM
    magnet_pitch: float = 24 * MM
    ripple_amplitude: float = 0.04
    ripple_phase: float = 0.0
    mass2_variation: float = 0.002  # relative, at |ρ2| = 30 mm
    bandwidth1_hz: float = 250.0
    bandwidth2_hz: float = 180.0
    noise_std: float = 2e-9
    move: tuple = (4 * MM, 3 * MM)
    v_max: float = 0.4
    a_max: float = 60.0
    j_max: float = 4e4
    s_max: float = 4e7
    dwell: float = 0.01
    nominal: tuple = (1.32, 7.0, 3.3, 12.0)  # m̂1, d̂1, m̂2, d̂2
    range_mm: float = 30.0
    # --- the study (positions in m) -------------------------------------------------------
    # Fig. 6-style training grid: ρ1 every 6 mm (four per 24 mm magnet pitch) on three rows of ρ2
    training_rho1: tuple = (-0.024, -0.018, -0.012, -0.006, 0.0, 0.006, 0.012, 0.018, 0.024)
    training_rho2: tuple = (-0.02, 0.0, 0.02)
    test_positions: tuple = (
        (-0.0235, 0.01),   # about one pitch from the centre: centre ≈ GP (Section IV-C)
        (-0.005, 0.01),    # ripple near its extreme vs the centre
        (0.015, -0.01),    # ripple differs from the centre
        (0.003, -0.005),   # near the centre, ripple rising
        (0.0235, -0.01),   # about one pitch from the centre
        (0.029, 0.0),      # extrapolation in ρ1 (training ends at 24 mm)
        (0.0, 0.028),      # extrapolation in ρ2 (training ends at 20 mm)
    )
    quick_tests: tuple = (0, 1, 2, 3, 5)  # test positions of the --quick study
    n_trials: int = 20
    # sequential design (--design variance|mi|feedforward): candidates on a grid with this spacing
    # (ρ1, ρ2) over the training grid's box, start at its corners and centre, choose in batches
    candidate_step: tuple = (0.001, 0.005)
    design_batch: int = 2
    # Section IV-C beside the SE GPs: a locally periodic kernel on θ2 (off: faster design studies)
    locally_periodic: bool = True


Config = WireBonderConfig  # the catalogue's name for a problem's configuration (gpff run --param)


@dataclass(frozen=True)
class Study:
    """Training and test positions of the study (m)."""

    training: np.ndarray
    test: np.ndarray
    interpolation: np.ndarray
    n_trials: int = 20
    gp_trials: tuple = (13, 20)
    n_eval: int = 3


def default_study(quick: bool = False, cfg: WireBonderConfig | None = None) -> Study:
    """The study's positions from the configuration: the training grid ``training_rho1`` ×
    ``training_rho2`` and the test positions, labelled interpolation when inside the convex hull
    of the training positions (a position 0.5 mm beyond the last column extrapolates)."""
    cfg = cfg or WireBonderConfig()
    training = np.array([[a, b] for b in cfg.training_rho2 for a in cfg.training_rho1], dtype=float)
    test = np.asarray(cfg.test_positions, dtype=float).reshape(-1, 2)
    n_trials, gp_trials, n_eval = cfg.n_trials, (13, 20), 3
    if quick:
        bad = [i for i in cfg.quick_tests if not 0 <= i < len(test)]
        if bad:
            raise InputError(f"quick_tests: indices {bad} outside the {len(test)} test positions")
        test = test[list(cfg.quick_tests)]
        n_trials, gp_trials, n_eval = 14, (8, 14), 2
    if n_trials < gp_trials[1]:
        raise InputError(f"n_trials: {n_trials} is below the last GP trial {gp_trials[1]}")
    return Study(training, test, inside_hull(training, test), n_trials=n_trials, gp_trials=gp_trials, n_eval=n_eval)


def design_candidates(cfg: WireBonderConfig | None = None) -> np.ndarray:
    """Candidate positions of a sequential design: a ``candidate_step`` grid over the box of the
    training grid, shape (n, 2) (m)."""
    cfg = cfg or WireBonderConfig()
    lo = np.array([min(cfg.training_rho1), min(cfg.training_rho2)])
    hi = np.array([max(cfg.training_rho1), max(cfg.training_rho2)])
    step = np.asarray(cfg.candidate_step, float)
    if step.shape != (2,) or np.any(step <= 0):
        raise InputError(f"candidate_step: expected two positive spacings (ρ1, ρ2) in m, got {cfg.candidate_step}")
    shape = np.maximum(1, np.round((hi - lo) / step).astype(int) + 1)
    return regular_grid(lo, hi, shape)


def design_start(candidates: np.ndarray) -> np.ndarray:
    """Start of a sequential design: the candidates nearest the box's corners and centre (the
    corners make the training hull the whole box)."""
    lo, hi = candidates.min(axis=0), candidates.max(axis=0)
    pts = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]], 0.5 * (lo + hi)])
    idx = list(dict.fromkeys(nearest_candidates(candidates, pts).tolist()))
    return candidates[idx]


def basis():
    """Eq. (13): [ṙ1 r̈1 0 0 0; 0 0 ṙ2 r̈2 ψ2], θ = [θ1 … θ5] of eq. (14)."""
    return rigid_body_basis(2, coulomb_axes=(1,), v_eps=WireBonderConfig.v_eps)


def reference(cfg: WireBonderConfig = WireBonderConfig()):
    return back_and_forth(np.array(cfg.move), cfg.v_max, cfg.a_max, cfg.j_max, cfg.s_max, cfg.Ts, dwell=cfg.dwell)


def controllers(cfg: WireBonderConfig = WireBonderConfig()):
    return [pid_lowpass(cfg.bandwidth1_hz, cfg.nominal[0], cfg.Ts),
            pid_lowpass(cfg.bandwidth2_hz, cfg.nominal[2], cfg.Ts)]


def plant_axes(cfg: WireBonderConfig = WireBonderConfig(), ripple: bool = True) -> list[AxisPlant]:
    """The true machine's axes; ``ripple=False`` strips the force-constant ripple (the "sim" of
    the gap diagnosis)."""
    fx = [ForceConstantRipple(cfg.ripple_amplitude, cfg.magnet_pitch, cfg.ripple_phase)] if ripple else []
    c2 = cfg.mass2_variation / (cfg.range_mm * MM) ** 2
    ax1 = AxisPlant(cfg.m1, cfg.d1, effects=fx)
    fx2 = [CoulombFriction(cfg.coulomb2, cfg.v_eps_true), PositionDependentMass([0.0, 0.0, c2])]
    if cfg.cogging2:
        fx2.append(Cogging(cfg.cogging2, cfg.cogging_pitch2))
    ax2 = AxisPlant(cfg.m2, cfg.d2, effects=fx2)
    return [ax1, ax2]


def build_machine(cfg: WireBonderConfig = WireBonderConfig(), ripple: bool = True, seed: Any = 0) -> TrialSimulator:
    """The simulated machine at the centre position; ``.at(ρ)`` moves it."""
    ref = reference(cfg)
    return TrialSimulator(plant_axes(cfg, ripple), controllers(cfg), ref.r, cfg.Ts, position=[0.0, 0.0],
                          noise_std=[cfg.noise_std, cfg.noise_std2], seed=seed)


def nominal_loop(cfg: WireBonderConfig = WireBonderConfig()) -> ClosedLoop:
    m1, d1, m2, d2 = cfg.nominal
    return ClosedLoop([mass_damper(m1, d1, cfg.Ts), mass_damper(m2, d2, cfg.Ts)], controllers(cfg))


def true_theta(position, cfg: WireBonderConfig = WireBonderConfig()) -> np.ndarray:
    """θ of the spatially frozen machine at ρ: [d1/k, m1/k, d2, m2(ρ2), F_c2] with
    k = 1 + A sin(2πρ1/τ + φ) (the force constant at the start position)."""
    rho = np.atleast_2d(np.asarray(position, dtype=float))
    k = 1 + cfg.ripple_amplitude * np.sin(2 * np.pi * rho[:, 0] / cfg.magnet_pitch + cfg.ripple_phase)
    m2 = cfg.m2 * (1 + cfg.mass2_variation * (rho[:, 1] / (cfg.range_mm * MM)) ** 2)
    return np.column_stack([cfg.d1 / k, cfg.m1 / k, np.full(len(k), cfg.d2), m2, np.full(len(k), cfg.coulomb2)])


def effective_theta(position, cfg: WireBonderConfig = WireBonderConfig()) -> np.ndarray:
    """The best θ of eq. (13) for the machine at ρ *during* the move: the least-squares fit of the
    ideal force [ (m1 r̈1 + d1 ṙ1)/k(ρ1 + r1), m2(ρ2 + r2) r̈2 + d2 ṙ2 + F_c2 tanh(ṙ2/v_eps) ] onto
    the basis columns (ripple varies over a 4 mm move: 1/6 of the pitch). Independent of ILCBF
    and of the controller; differs from θ at the start position by the ripple's variation.

    ``position`` of shape (2,) gives θ of shape (5,); shape (n, 2) gives (n, 5) (one basis
    evaluation and one least-squares factorisation for all positions)."""
    P = np.asarray(position, dtype=float)
    single = P.ndim == 1
    rho = P.reshape(-1, 2)
    ref = reference(cfg)
    psi = basis().evaluate(ref).values
    x1 = rho[:, 0][None, :] + ref.r[:, [0]]          # (N, n)
    x2 = rho[:, 1][None, :] + ref.r[:, [1]]
    k = 1 + cfg.ripple_amplitude * np.sin(2 * np.pi * x1 / cfg.magnet_pitch + cfg.ripple_phase)
    m2 = cfg.m2 * (1 + cfg.mass2_variation * (x2 / (cfg.range_mm * MM)) ** 2)
    f1 = (cfg.m1 * psi[:, [1]] + cfg.d1 * psi[:, [0]]) / k
    f2 = m2 * psi[:, [3]] + cfg.d2 * psi[:, [2]] + cfg.coulomb2 * psi[:, [4]]
    th1 = np.linalg.lstsq(psi[:, :2], f1, rcond=None)[0]
    th2 = np.linalg.lstsq(psi[:, 2:], f2, rcond=None)[0]
    out = np.concatenate([th1, th2]).T
    return out[0] if single else out


def se_kernel(spacing=(6 * MM, 20 * MM)):
    """The paper's squared exponential with ARD over (ρ1, ρ2).

    Length scales are bounded below by half the training spacing in each direction: shorter ones
    cannot be identified from the data (with three rows in ρ2 the likelihood is flat for every
    ℓ2 below the row spacing, and a fit there predicts the mean between rows)."""
    lo = [0.5 * spacing[0], 0.5 * spacing[1]]
    return ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(
        [8 * MM, 30 * MM], [[lo[0], 1.0], [lo[1], 1.0]])


def pitch_start(X: np.ndarray, theta2: np.ndarray, range_m: float = 0.06) -> tuple[float, str]:
    """Starting magnet pitch of the locally periodic kernel from the data: the Lomb–Scargle peak
    of θ2 over ρ1 (:func:`gpff_opt.gp.fitters.spectral_period`, the GP's own period start),
    between twice the finest ρ1 spacing and the span; half the span if the data resolve none.

    Returns (pitch in m, how it was found)."""
    x = np.asarray(X, float)[:, 0]
    p = spectral_period(x, np.asarray(theta2, float), (1e-4, 10 * range_m))
    if p is None:
        return 0.5 * float(np.ptp(x)), "half the training span in ρ1 (too few positions for a periodogram)"
    return float(p), "Lomb–Scargle peak of θ2 over ρ1"


def locally_periodic_kernel(pitch_guess: float):
    """Locally periodic in ρ1 (period a hyperparameter: the magnet pitch, bounds ½–2× the start)
    × SE in ρ2."""
    return (ConstantKernel(1.0, (1e-3, 1e3))
            * LocallyPeriodic(1.0, pitch_guess, 60 * MM, (1e-2, 1e2), (0.5 * pitch_guess, 2 * pitch_guess),
                              (5 * MM, 1.0), active_dims=[0])
            * SquaredExponential(20 * MM, (1 * MM, 1.0), active_dims=[1]))


# ---------------------------------------------------------------------------------- the study
def _evaluate(machine: TrialSimulator, psi, theta, position, n_eval: int) -> tuple[np.ndarray, Any]:
    """Mean error 2-norm per axis of ``n_eval`` trials with fixed θ at ``position``."""
    sim = machine.at(position)
    f = psi.force(theta)
    recs = [sim(f, theta=theta) for _ in range(n_eval)]
    return np.mean([r.error_2norm() for r in recs], axis=0), recs[0]


def run(out_dir, *, seed: int = 0, quick: bool = False, solver=None, fitter=None, progress: bool = True,
        cfg: WireBonderConfig | None = None, design: str = "grid", budget: int | None = None) -> dict:
    """Run the case study and write ``report.json``, ``report.md`` and figures to ``out_dir``.

    ``design="grid"`` trains at the configuration's grid (the paper's Fig. 6); ``"variance"``,
    ``"mi"`` or ``"feedforward"`` choose ``budget`` positions (default: as many as the grid has)
    sequentially among :func:`design_candidates` (:class:`gpff_opt.design.SequentialDesign`,
    hyperparameters of the SE GPs refitted every batch of ``cfg.design_batch``)."""
    cfg = cfg or WireBonderConfig()
    if design not in ("grid", "variance", "mi", "feedforward"):
        raise InputError(f"design: expected 'grid', 'variance', 'mi' or 'feedforward', got {design!r}")
    study = default_study(quick, cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    say = logger.info if progress else (lambda *a, **k: None)
    machine = build_machine(cfg, ripple=True, seed=seed)
    B = basis()
    ref = reference(cfg)
    psi = B.evaluate(ref)
    problem = ILCBFProblem(psi, filter_basis(nominal_loop(cfg), psi))
    theta0 = np.array(cfg.nominal[1::-1] + cfg.nominal[3:1:-1] + (0.0,))  # [d̂1, m̂1, d̂2, m̂2, 0]

    # 1. ILCBF at the training positions (Section III-C)
    spacing = _grid_spacing(cfg) if design == "grid" else tuple(float(v) for v in cfg.candidate_step)
    se_template = PositionDependentFeedforward(B, kernel=se_kernel(spacing), mean="constant",
                                               fitter=fitter or "casadi-ipopt", n_restarts=4, seed=seed)
    plan = None
    t0 = time.perf_counter()
    if design == "grid":
        say(f"[wire-bonder] ILCBF: {study.n_trials} trials at {len(study.training)} training positions")
        positions: Any = study.training
    else:
        cand = design_candidates(cfg)
        n_budget = budget if budget is not None else len(study.training)
        plan = SequentialDesign(cand, se_template, start=design_start(cand), criterion=design, budget=n_budget,
                                batch=cfg.design_batch, basis_matrix=psi, trials=study.gp_trials, progress=progress)
        say(f"[wire-bonder] ILCBF: {study.n_trials} trials at up to {n_budget} positions chosen by '{design}' "
            f"among {len(cand)} candidates")
        positions = plan
    training = learn_at_positions(machine.at, problem, positions, n_trials=study.n_trials, solver=solver,
                                  theta0=theta0, progress=progress)
    t_train = time.perf_counter() - t0
    study = Study(training.positions, study.test, inside_hull(training.positions, study.test), study.n_trials,
                  study.gp_trials, study.n_eval)

    # 2. one GP per parameter on trials 13–20 (Section IV-B), SE kernel; locally periodic beside it
    X, Y = training.observations(study.gp_trials)
    say(f"[wire-bonder] fitting {len(B)} GPs (squared exponential, ARD) on trials "
        f"{study.gp_trials[0]}–{study.gp_trials[1]}")
    t0 = time.perf_counter()
    if plan is not None and plan.model_ is not None:
        gp_se = plan.model_  # the design's last round: SE GPs fitted on every chosen position
    else:
        gp_se = se_template.fit(X, Y, progress=progress)
    t_gp_se = time.perf_counter() - t0
    pitch0, pitch_how = pitch_start(training.positions, training.theta(study.gp_trials)[:, :, 1].mean(axis=1),
                                    2 * cfg.range_mm * MM)
    say(f"[wire-bonder] fitting the locally periodic kernel on θ2 (period = magnet pitch, a hyperparameter; "
        f"start {pitch0:.5g} m: {pitch_how})")
    t0 = time.perf_counter()
    gp_lp, pitch_found = None, float("nan")
    if cfg.locally_periodic:
        kernels = [se_kernel(spacing) for _ in range(len(B))]
        kernels[1] = locally_periodic_kernel(pitch_guess=pitch0)
        gp_lp = PositionDependentFeedforward(B, kernel=kernels, mean="constant", fitter=fitter or "casadi-ipopt",
                                             n_restarts=6, seed=seed).fit(X, Y, progress=progress)
        lp_h = gp_lp.hyperparameters()[1]
        pitch_found = float(next(v for k, v in lp_h.items() if k.endswith("period")))
    t_gp_lp = time.perf_counter() - t0

    # 3. at every test position: M1 centre, M2 GP, M3 local ILCBF (Section IV-B)
    centre = int(np.argmin(np.linalg.norm(study.training, axis=1)))
    theta_centre = training.theta(study.gp_trials)[centre].mean(axis=0)
    tests = []
    t_test_sim = t_local = 0.0
    local_hist = {}
    records_pos2 = {}
    test_items = progress_iter(list(enumerate(zip(study.test, study.interpolation))), desc="test positions",
                               unit="position")
    for i, (pos, interp) in test_items:
        t0 = time.perf_counter()
        say(f"[wire-bonder] test position {i + 1}/{len(study.test)} ρ = {format_position(pos)} "
            f"({'interpolation' if interp else 'extrapolation'}): local ILCBF, centre, GP")
        hist = learn(machine.at(pos), ILCBF(problem, theta0=theta0, solver=solver), study.n_trials)
        local_hist[i] = hist
        theta_local = hist.theta_of_trials(*study.gp_trials).mean(axis=0)
        t_local += time.perf_counter() - t0
        t0 = time.perf_counter()
        thetas = {"center": theta_centre, "gp": gp_se.theta(pos), "local": theta_local}
        if gp_lp is not None:
            thetas["gp_locally_periodic"] = gp_lp.theta(pos)
        norms = {}
        for name, th in thetas.items():
            norms[name], rec = _evaluate(machine, psi, th, pos, study.n_eval)
            if i == 1:
                records_pos2[name] = rec
        t_test_sim += time.perf_counter() - t0
        tests.append({"position": pos.tolist(), "position_mm": (pos / MM).tolist(), "interpolation": bool(interp),
                      "error_2norm": {k: v.tolist() for k, v in norms.items()},
                      "theta": {k: np.asarray(v).tolist() for k, v in thetas.items()},
                      "theta_true": true_theta(pos, cfg)[0].tolist()})
    # Section IV-C: θ2 beyond the training range in ρ1 (24 … 30 mm on both sides), SE vs locally periodic
    g_ext = np.concatenate([-np.linspace(24.0, cfg.range_mm, 25), np.linspace(24.0, cfg.range_mm, 25)]) * MM
    P_ext = np.column_stack([g_ext, np.zeros_like(g_ext)])
    th2_true = effective_theta(P_ext, cfg)[:, 1]
    extrap = {name: float(np.sqrt(np.mean((model.predict(P_ext, return_std=False)[:, 1] - th2_true) ** 2)))
              for name, model in (("squared_exponential", gp_se), ("locally_periodic", gp_lp)) if model is not None}
    sim_seconds = training.seconds["trials"] + sum(h.seconds["trials"] for h in local_hist.values()) + t_test_sim
    upd_seconds = training.seconds["updates"] + sum(h.seconds["updates"] for h in local_hist.values())

    t0 = time.perf_counter()
    figs = _figures(out, cfg, study, training, gp_se, gp_lp, tests, records_pos2, centre, X, Y)
    t_figures = time.perf_counter() - t0
    checks = _checks(tests, cfg)
    checks["theta2_extrapolation_rms"] = extrap
    hyper = {"squared_exponential": gp_se.hyperparameters(),
             "locally_periodic": gp_lp.hyperparameters() if gp_lp is not None else None}
    bounds = at_bound_lines({"squared exponential": gp_se, "locally periodic": gp_lp})
    for line in bounds:
        say(f"[wire-bonder] {line}")
    t_total = time.perf_counter() - t_start  # the run's one total: everything up to writing the report
    report = {
        "problem": "wire-bonder",
        "seed": seed,
        "quick": quick,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "magnet_pitch": cfg.magnet_pitch,
        "training_positions": study.training.tolist(),
        "test_positions": tests,
        "n_trials": study.n_trials,
        "gp_trials": list(study.gp_trials),
        "parameter_names": list(B.names),
        "theta_center": theta_centre.tolist(),
        "hyperparameters": hyper,
        "hyperparameters_at_bound": bounds,
        "pitch_start": pitch0,
        "pitch_start_from": pitch_how,
        "pitch_recovered": pitch_found if gp_lp is not None else None,
        "design": plan.to_dict() if plan is not None else {"criterion": "grid", "stop_reason": "fixed grid"},
        "pitch_rel_error": abs(pitch_found - cfg.magnet_pitch) / cfg.magnet_pitch if gp_lp is not None else None,
        "checks": checks,
        "timings": {"total": t_total, "simulation": sim_seconds, "ilcbf_updates": upd_seconds,
                    "training_ilcbf": t_train, "gp_fit_squared_exponential": t_gp_se,
                    "gp_fit_locally_periodic": t_gp_lp, "local_ilcbf_at_test_positions": t_local,
                    "figures": t_figures},
        "figures": [f"{name}.png" for name in figs],
    }
    report["summary"] = _summary(report)
    write_report(out, report, _markdown(report))
    # returned beside the report (not written to JSON): the figures themselves, e.g. to display in Jupyter
    return {**report, "figure_objects": figs}


def at_bound_lines(models: dict) -> list[str]:
    """One line per fitted GP with hyperparameters at a bound of their search range (from the
    fit's ``at_bound``/``bound_sides``), e.g. ``GP of θ2 (acceleration[0], squared exponential):
    length_scale[1] = 1 m at its upper bound (no variation along ρ2 resolved)``.

    Parameters
    ----------
    models : dict
        Kernel label → fitted :class:`~gpff_opt.feedforward.PositionDependentFeedforward` (or None).

    Returns
    -------
    list of str
        Empty when no hyperparameter is at a bound.
    """
    lines = []
    for label, model in models.items():
        if model is None:
            continue
        for k, (name, gp) in enumerate(zip(model.names, model.gps)):
            fr = gp.fit_result_
            parts = []
            for h in fr.at_bound:
                side = fr.bound_sides.get(h, "")
                v = fr.hyperparameters.get(h, float("nan"))
                if "length_scale" in h or h.endswith("period"):
                    text = f"{h} = {v:.4g} m at its {side} bound"
                    dim = h[h.find("[") + 1:h.find("]")] if "[" in h else ""
                    if side == "upper" and dim.isdigit():
                        text += f" (no variation along ρ{int(dim) + 1} resolved)"
                else:
                    text = f"{h} = {v:.4g} (normalised) at its {side} bound"
                parts.append(text)
            if parts:
                lines.append(f"GP of θ{k + 1} ({name}, {label}): " + "; ".join(parts))
    return lines


def _grid_spacing(cfg: WireBonderConfig) -> tuple[float, float]:
    """Smallest spacing of the training grid per axis (m); the span if one value only."""
    out = []
    for vals, default in ((cfg.training_rho1, 6 * MM), (cfg.training_rho2, 20 * MM)):
        d = np.diff(np.unique(np.asarray(vals, float)))
        out.append(float(d.min()) if d.size else default)
    return out[0], out[1]


def ripple_offset(position, cfg: WireBonderConfig = WireBonderConfig()) -> float:
    """|k(ρ1) − k(0)|/k0: how much the force constant at ρ differs from the centre's."""
    k = lambda x: cfg.ripple_amplitude * np.sin(2 * np.pi * x / cfg.magnet_pitch + cfg.ripple_phase)
    return float(abs(k(position[0]) - k(0.0)))


def _checks(tests: list, cfg: WireBonderConfig) -> dict:
    """The relations the paper reports (Fig. 9, Section IV-C), evaluated on this run."""
    interp = [t for t in tests if t["interpolation"]]
    gp_vs_local_y1 = [t["error_2norm"]["gp"][0] / t["error_2norm"]["local"][0] for t in interp]
    centre_vs_gp_y1 = [t["error_2norm"]["center"][0] / t["error_2norm"]["gp"][0] for t in interp]
    offsets = [ripple_offset(t["position"], cfg) for t in interp]
    # the interpolation positions whose ripple differs most from the centre's (≥ half the max)
    far = [i for i, o in enumerate(offsets) if o >= 0.5 * max(offsets)] if offsets else []
    # GP / local ILCBF error 2-norm, both axes, at the test positions inside the training hull
    ratio = [max(t["error_2norm"]["gp"][a] / t["error_2norm"]["local"][a] for a in range(2)) for t in interp]
    near = [i for i, o in enumerate(offsets) if o <= 0.15 * cfg.ripple_amplitude]
    spread_y2 = []
    for t in tests:
        v = [t["error_2norm"][k][1] for k in ("center", "gp", "local")]
        spread_y2.append(max(v) / min(v) - 1)
    return {"max_gp_over_local": float(max(ratio)) if ratio else None,
            "median_gp_over_local": float(np.median(ratio)) if ratio else None,
            "gp_over_local_interpolation": ratio,
            "gp_over_local_y1_interpolation": gp_vs_local_y1,
            "center_over_gp_y1_interpolation": centre_vs_gp_y1,
            "y2_spread": spread_y2,
            "ripple_offset_interpolation": offsets,
            "ripple_far_from_center": far,
            "ripple_like_center": near,
            "gp_within_10pct_of_local_y1": bool(all(r <= 1.10 for r in gp_vs_local_y1)),
            "center_ge_2x_gp_y1_where_ripple_differs": bool(all(centre_vs_gp_y1[i] >= 2.0 for i in far)),
            "center_over_gp_y1_one_pitch_away": [centre_vs_gp_y1[i] for i in near],
            "y2_within_15pct": bool(all(s <= 0.15 for s in spread_y2))}


def _summary(rep: dict) -> list[str]:
    c = rep["checks"]
    d = rep["design"]
    lines = [f"training positions: {len(rep['training_positions'])} by design '{d['criterion']}' ({d['stop_reason']}); "
             f"GP / local error 2-norm inside the training hull: max {c['max_gp_over_local']:.3f}, "
             f"median {c['median_gp_over_local']:.3f}" if c["max_gp_over_local"] is not None else
             f"training positions: {len(rep['training_positions'])}; no test position inside the training hull",
             "y1: GP error 2-norm / local ILCBF at interpolation positions: "
             + ", ".join(f"{v:.3f}" for v in c["gp_over_local_y1_interpolation"]),
             "y1: centre / GP at interpolation positions: "
             + ", ".join(f"{v:.2f}" for v in c["center_over_gp_y1_interpolation"]),
             "y2: spread of centre/GP/local per test position: "
             + ", ".join(f"{100 * v:.1f} %" for v in c["y2_spread"]),
             (f"locally periodic kernel: start pitch {rep['pitch_start']:.5g} m ({rep['pitch_start_from']}), "
             f"fitted {rep['pitch_recovered']:.5g} m "
             f"(true {rep['magnet_pitch']:.5g} m, error {100 * rep['pitch_rel_error']:.2f} %); "
             f"θ2 RMS error beyond the training range: SE {c['theta2_extrapolation_rms']['squared_exponential']:.2e}, "
             f"locally periodic {c['theta2_extrapolation_rms']['locally_periodic']:.2e} kg") if rep["config"]["locally_periodic"]
             else f"locally periodic kernel: not fitted (locally_periodic=false); start pitch from the data "
                  f"{rep['pitch_start']:.5g} m",
             *[f"hyperparameter at a bound: {line}" for line in rep.get("hyperparameters_at_bound", [])],
             f"time: {rep['timings']['total']:.1f} s in total (simulation {rep['timings']['simulation']:.1f} s, ILCBF updates "
             f"{rep['timings']['ilcbf_updates']:.1f} s, GP fits "
             f"{rep['timings']['gp_fit_squared_exponential'] + rep['timings']['gp_fit_locally_periodic']:.1f} s, figures "
             f"{rep['timings'].get('figures', 0.0):.1f} s)"]
    return lines


def _markdown(rep: dict) -> str:
    md = ["# Wire-bonder case study (Section IV)", "",
          f"Seed {rep['seed']}{' (quick)' if rep['quick'] else ''}; {len(rep['training_positions'])} training "
          f"positions × {rep['n_trials']} trials; GPs on trials {rep['gp_trials'][0]}–{rep['gp_trials'][1]}.", "",
          "## Error 2-norm per test position (m)", "",
          "| # | ρ [mm] | kind | y1 centre | y1 GP | y1 GP (loc. periodic) | y1 local | y2 centre | y2 GP | y2 local |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for i, t in enumerate(rep["test_positions"]):
        e = t["error_2norm"]
        md.append(f"| {i + 1} | ({format_mm(t['position'][0])}, {format_mm(t['position'][1])}) | "
                  f"{'interp.' if t['interpolation'] else 'extrap.'} | {e['center'][0]:.3e} | {e['gp'][0]:.3e} | "
                  f"{e.get('gp_locally_periodic', [float('nan')])[0]:.3e} | {e['local'][0]:.3e} | {e['center'][1]:.3e} | "
                  f"{e['gp'][1]:.3e} | {e['local'][1]:.3e} |")
    md += ["", "## Findings", "", *[f"- {s}" for s in rep["summary"]], "",
           "## Timings (s)", "", "| part | seconds |", "|---|---|",
           *[f"| {k} | {v:.2f} |" for k, v in rep["timings"].items()], "",
           *[f"![{f}]({f})" for f in rep["figures"]], ""]
    return "\n".join(md)


#: How the three feedforward methods are named in figures and tables (British spelling, as in the text).
METHOD_LABELS = {"center": "centre", "gp": "GP", "local": "local ILCBF"}


def figure_convergence(error_2norm, theta, names, position, params=(1, 3)):
    """Fig. 5: ILCBF at one position — error 2-norm per trial and the convergence of θ.

    Parameters
    ----------
    error_2norm : array_like, shape (n_trials, 2)
        ‖e_j‖₂ per axis of trial j = 1 … n_trials (m).
    theta : array_like, shape (n_trials + 1, n_theta)
        θ before trial 1 (row 0) and after the update of each trial.
    names : sequence of str
        Parameter names (for the legend: ``θk (name)``).
    position : array_like, shape (2,)
        The position (m), for the title.
    params : tuple of int
        Indices of the parameters shown, each divided by its own final value (so each converges to 1).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from gpff_opt.report import new_figure

    en = np.asarray(error_2norm, float)
    th = np.asarray(theta, float)
    n = en.shape[0]
    trials = np.arange(1, n + 1)
    fig = new_figure(figsize=(9, 3.4))
    ax = fig.subplots(1, 2)
    for a, marker in ((0, "^-"), (1, "s-")):
        ax[0].semilogy(trials, en[:, a] / en[0, a], marker, ms=4, label=f"y{a + 1}")
    ax[0].set_xlabel("trial j")
    ax[0].set_ylabel("‖e_j‖₂ / ‖e_1‖₂")
    ax[0].legend()
    ax[0].grid(True, which="both", alpha=0.3)
    for k, marker in zip(params, ("^-", "s-", "o-", "v-", "d-")):
        ax[1].plot(trials, th[1:, k] / th[-1, k], marker, ms=4, label=f"θ{k + 1} / θ{k + 1}(trial {n}) ({names[k]})")
    ax[1].set_xlabel("trial j (θ after its update)")
    ax[1].set_ylabel("θ_k(j) / θ_k(final)")
    ax[1].legend(fontsize=7)
    ax[1].grid(True, alpha=0.3)
    rho = ", ".join(format_mm(v) for v in np.ravel(position))
    fig.suptitle(f"ILCBF at ρ = ({rho}) mm, all {n} trials (cf. Fig. 5)")
    fig.tight_layout()
    return fig


def _coincide(a: np.ndarray, b: np.ndarray, std: np.ndarray) -> bool:
    """Two GP mean curves are indistinguishable in a figure: closer than 5 % of the ±2σ band."""
    return bool(np.max(np.abs(a - b)) <= 0.05 * 2 * max(float(np.mean(std)), 1e-300))


def figure_theta_over_position(model, cfg, X, Y, gp_trials, lp_model=None, n_grid: int = 241):
    """Figs. 7, 8: θ2 over ρ1 (the ripple) and θ4 over ρ2 (the weak dependence), GP mean ± 2σ,
    the ILCBF observations and the true θ.

    A second row of the other coordinate (ρ2 = 20 mm for θ2, ρ1 = 12 mm for θ4) is drawn only
    when its GP curve differs visibly from the first; otherwise the legend says that it is the
    same curve (a length scale at its upper bound: the GP sees no dependence on that coordinate).

    Parameters
    ----------
    model : PositionDependentFeedforward
        The fitted SE GPs (θ1 … θ5 over (ρ1, ρ2) in m).
    cfg : WireBonderConfig
    X : ndarray, shape (n_obs, 2)
        Positions of the ILCBF observations (m).
    Y : ndarray, shape (n_obs, 5)
        The observations (θ of trials ``gp_trials`` at each training position).
    gp_trials : tuple of int
        (first, last) trial of the observations, for the legend.
    lp_model : PositionDependentFeedforward, optional
        GPs with the locally periodic kernel on θ2, drawn dashed at ρ2 = 0.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from gpff_opt.report import new_figure

    g = np.linspace(-cfg.range_mm, cfg.range_mm, n_grid) * MM
    fig = new_figure(figsize=(12, 5.6))
    axs = fig.subplots(1, 2)
    panels = ((axs[0], 1, "θ2 = m1/k [kg]", 0, (0.0, 20 * MM)), (axs[1], 3, "θ4 = m2 [kg]", 1, (0.0, 12 * MM)))
    hyper = model.hyperparameters()
    markers = ("^", "o", "s", "v", "D")
    for ax_, p, label, along, rows in panels:
        other = 1 - along
        line = lambda row: (np.column_stack([g, np.full_like(g, row)]) if along == 0
                            else np.column_stack([np.full_like(g, row), g]))
        m0, s0 = model.predict(line(rows[0]))
        ax_.plot(g / MM, m0[:, p], color="C0", label=f"GP mean, ρ{other + 1} = {format_mm(rows[0])} mm")
        ax_.fill_between(g / MM, m0[:, p] - 2 * s0[:, p], m0[:, p] + 2 * s0[:, p], color="C0", alpha=0.2,
                         label="GP ±2σ")
        for j, row in enumerate(rows[1:], start=1):
            m1, s1 = model.predict(line(row))
            if _coincide(m1[:, p], m0[:, p], s0[:, p]):
                ls = hyper[p].get(f"length_scale[{other}]")
                why = (f": ℓ{other + 1} = {ls:.3g} m at its upper bound" if f"length_scale[{other}]" in
                       hyper[p]["at_bound"] and ls is not None else "")
                ax_.plot([], [], " ", label=f"ρ{other + 1} = {format_mm(row)} mm: the same curve{why}")
            else:
                ax_.plot(g / MM, m1[:, p], color=f"C{j}", label=f"GP mean, ρ{other + 1} = {format_mm(row)} mm")
                ax_.fill_between(g / MM, m1[:, p] - 2 * s1[:, p], m1[:, p] + 2 * s1[:, p], color=f"C{j}", alpha=0.15)
        truth = effective_theta(line(rows[0]), cfg)[:, p]
        ax_.plot(g / MM, truth, "k--", lw=1.2, label=f"true θ{p + 1} (best fit over the move), "
                                                   f"ρ{other + 1} = {format_mm(rows[0])} mm")
        values = np.unique(X[:, other])
        if len(values) <= len(markers):  # one marker per row of the other coordinate
            for j, v in enumerate(values):
                sel = np.isclose(X[:, other], v)
                ax_.plot(X[sel, along] / MM, Y[sel, p], markers[j], color="C3", ms=5, mfc="none",
                         label=f"ILCBF θ, trials {gp_trials[0]}–{gp_trials[1]}, ρ{other + 1} = {format_mm(v)} mm")
        else:
            ax_.plot(X[:, along] / MM, Y[:, p], "o", color="C3", ms=5, mfc="none",
                     label=f"ILCBF θ, trials {gp_trials[0]}–{gp_trials[1]}, all {len(values)} values of ρ{other + 1}")
        if p == 1 and lp_model is not None:
            m, _ = lp_model.predict(line(0.0))
            ax_.plot(g / MM, m[:, p], color="C2", ls="-.", lw=1.2, label="GP (locally periodic), ρ2 = 0 mm")
        ax_.set_xlabel(f"ρ{along + 1} [mm]")
        ax_.set_ylabel(label)
        ax_.grid(True, alpha=0.3)
        ax_.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    fig.suptitle("GP regression of the mass parameters over position (cf. Figs. 7, 8)")
    fig.tight_layout()
    return fig


def figure_error_norms(tests):
    """Fig. 9: error 2-norm per axis at each test position, centre vs GP vs local ILCBF.

    Parameters
    ----------
    tests : list of dict
        The report's ``test_positions`` (``position`` in m, ``interpolation``, ``error_2norm``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from gpff_opt.report import new_figure

    fig = new_figure(figsize=(9, 5.2))
    axs = fig.subplots(2, 1, sharex=True)
    idx = np.arange(len(tests))
    for a, ax_ in enumerate(axs):
        for k, (name, col) in enumerate((("center", "C3"), ("gp", "C0"), ("local", "C2"))):
            ax_.bar(idx + (k - 1) * 0.27, [t["error_2norm"][name][a] for t in tests], 0.27, color=col,
                    label=METHOD_LABELS[name])
        ax_.set_ylabel(f"‖e{a + 1}‖₂ [m]")
        ax_.grid(True, axis="y", alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[1].set_xticks(idx, [f"({format_mm(t['position'][0])}, {format_mm(t['position'][1])})"
                            f"{'' if t['interpolation'] else '*'}" for t in tests], fontsize=8)
    axs[1].set_xlabel("test position ρ = (ρ1, ρ2) [mm]  (* extrapolation)")
    fig.suptitle("Error 2-norm per test position (cf. Fig. 9)")
    fig.tight_layout()
    return fig


def figure_time_domain(records, Ts: float, position):
    """Fig. 10: the y1 error over time at one test position for centre, GP and local ILCBF.

    Parameters
    ----------
    records : dict
        Method name (``"center"``, ``"gp"``, ``"local"``) → TrialRecord of an evaluation trial.
    Ts : float
        Sample time (s).
    position : array_like, shape (2,)
        The test position (m), for the title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from gpff_opt.report import new_figure

    fig = new_figure(figsize=(7.5, 3.2))
    ax_ = fig.subplots()
    for name, style in (("center", "--"), ("gp", "-"), ("local", ":")):
        if name in records:
            rec = records[name]
            t = np.arange(rec.n_samples) * Ts * 1e3
            ax_.plot(t, rec.e[:, 0] * 1e9, style, lw=1.2, label=METHOD_LABELS[name])
    ax_.set_xlabel("time [ms]")
    ax_.set_ylabel("e1 [nm]")
    ax_.grid(True, alpha=0.3)
    ax_.legend()
    rho = ", ".join(format_mm(v) for v in np.ravel(position))
    ax_.set_title(f"Time-domain error at ρ = ({rho}) mm (cf. Fig. 10)")
    fig.tight_layout()
    return fig


def _figures(out, cfg, study, training, gp_se, gp_lp, tests, recs2, centre, X, Y) -> dict:
    """All figures of the study, saved to ``out``; returns name → Figure (in the order written)."""
    from gpff_opt.report import new_figure

    figs = {}
    # Fig. 6: training positions in the order measured, test positions
    fig = new_figure(figsize=(6.4, 4.2))
    ax = fig.subplots()
    P = training.positions / MM
    ax.plot(P[:, 0], P[:, 1], "o", color="C0", ms=5, label="training")
    for k, p in enumerate(P):
        ax.annotate(str(k + 1), p, textcoords="offset points", xytext=(3, 3), fontsize=7)
    T = study.test / MM
    ax.plot(T[study.interpolation, 0], T[study.interpolation, 1], "s", color="C2", label="test (inside hull)")
    ax.plot(T[~study.interpolation, 0], T[~study.interpolation, 1], "x", color="C3", label="test (extrapolation)")
    ax.set_xlabel("ρ1 [mm]")
    ax.set_ylabel("ρ2 [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"Training positions (numbered in order), magnet pitch {format_mm(cfg.magnet_pitch)} mm")
    fig.tight_layout()
    figs["fig6_positions"] = fig
    h = training.histories[centre]
    figs["fig5_convergence"] = figure_convergence(h.error_2norm, h.theta, h.names, training.positions[centre])
    figs["fig7_8_theta_over_position"] = figure_theta_over_position(gp_se, cfg, X, Y, study.gp_trials, gp_lp)
    figs["fig9_error_norms"] = figure_error_norms(tests)
    if recs2:
        figs["fig10_time_domain"] = figure_time_domain(recs2, cfg.Ts, study.test[1])
    for name, fig in figs.items():
        save_figure(fig, out, name)
    return figs


def diagnosis_model():
    """The nominal machine model a diagnosis of this problem starts from (``gpff diagnose --model
    wire-bonder``): the simulated wire bonder without its force ripple."""
    from gpff_opt.diagnosis.model import MachineModel

    return MachineModel.from_simulator(build_machine(ripple=False), "wire-bonder")
