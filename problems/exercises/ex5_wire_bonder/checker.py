"""Checker of exercise 5. Every step runs on a wire bonder whose magnet pitch and ripple phase are
drawn from the seed (so positions or crossings cannot be copied from the exercise's machine).
Targets: the design rules and the GP error they lead to, gpff_opt's framework functions run by the
checker, the best θ of the true machine (``problems.wire_bonder.effective_theta``: a least-squares
fit of the true forces, independent of ILCBF and of any GP), and the checker's own run of the
centre / GP / local comparison."""

from __future__ import annotations

import dataclasses

from functools import lru_cache

import numpy as np

from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, SquaredExponential
from gpff_opt.tuning import ILCBF, ILCBFProblem, filter_basis, learn
from gpff_opt.problems import wire_bonder as wb

from ..framework import Outcome, Question, Step, as_array, call, questions_step, rel_diff

MM = 1e-3


def _cfg(ctx, noise=True):
    """The checker's machine: pitch and ripple phase from the seed, redrawn until the centre is not
    near an extremum of θ2 (there the crossings of θ2(ρ) = θ2(0) degenerate into touching points)."""
    if "cfg" not in ctx.cache:
        rng = ctx.rng(100)
        grid = np.linspace(-30 * MM, 30 * MM, 61)
        while True:
            cfg = wb.WireBonderConfig(magnet_pitch=float(rng.uniform(18.0, 28.0)) * MM,
                                      ripple_phase=float(rng.uniform(0.0, 2 * np.pi)))
            th2 = _theta_eff(grid, cfg)[:, 1]
            frac = (th2[30] - th2.min()) / np.ptp(th2)
            if 0.2 <= frac <= 0.8:
                break
        ctx.cache["cfg"] = cfg
    cfg = ctx.cache["cfg"]
    return cfg if noise else dataclasses.replace(cfg, noise_std=0.0, noise_std2=0.0)


def _setup(cfg, seed=0):
    machine = wb.build_machine(cfg, seed=seed)
    psi = wb.basis().evaluate(wb.reference(cfg))
    problem = ILCBFProblem(psi, filter_basis(wb.nominal_loop(cfg), psi))
    m1, d1, m2, d2 = cfg.nominal
    return machine, problem, np.array([d1, m1, d2, m2, 0.0])


def _fit(X, Y, pitch):
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(pitch / 3, (pitch / 8, 1.0))
    return PositionDependentFeedforward(wb.basis(), kernel=kernel, mean="constant", n_restarts=3).fit(X, Y)


_REF: dict = {}


def _theta_eff(grid, cfg):
    """The true machine's best θ at (g, 0) for every g of ``grid``: :func:`problems.wire_bonder.effective_theta`
    for many positions at once (its least-squares fit of the true forces onto the basis columns, one
    right-hand side per position, the reference and basis built once per machine instead of once per
    position: 2 ms → 20 µs a position; a test keeps the two equal)."""
    grid = np.asarray(grid, float).reshape(-1)
    key = repr(cfg)
    if key not in _REF:
        if len(_REF) > 16:
            _REF.clear()
        ref = wb.reference(cfg)
        psi = wb.basis().evaluate(ref).values
        th2 = wb.effective_theta([0.0, 0.0], cfg)[2:]          # ρ2 = 0 throughout: axis 2's θ is one vector
        _REF[key] = (np.asarray(ref.r[:, 0], float), psi, th2)
    r1, psi, th2 = _REF[key]
    k = 1 + cfg.ripple_amplitude * np.sin(2 * np.pi * (grid[None, :] + r1[:, None]) / cfg.magnet_pitch
                                          + cfg.ripple_phase)
    f1 = (cfg.m1 * psi[:, 1] + cfg.d1 * psi[:, 0])[:, None] / k
    th1 = np.linalg.lstsq(psi[:, :2], f1, rcond=None)[0].T
    return np.hstack([th1, np.broadcast_to(th2, (grid.size, th2.size))])


def _gp_error(model, cfg, lo, hi):
    """Largest |θ̄2 − θ2_eff| inside [lo, hi] relative to the peak-to-peak of θ2_eff."""
    grid = np.linspace(lo, hi, 121)
    eff = _theta_eff(grid, cfg)[:, 1]
    pred = np.asarray(model.predict(grid[:, None], return_std=False))[:, 1]
    return float(np.max(np.abs(pred - eff)) / np.ptp(eff))


def _learn(machine, problem, theta0, P, n_trials=14, window=(8, 14)):
    tr = learn_at_positions(lambda p: machine.at([p[0], 0.0]), problem, np.asarray(P, float), n_trials=n_trials,
                            theta0=theta0)
    return tr.observations(window)


def step_positions(student, ctx):
    cfg = _cfg(ctx)
    rng = ctx.rng(1)
    p = cfg.magnet_pitch
    lo, hi = -float(rng.uniform(22.0, 32.0)) * MM, float(rng.uniform(22.0, 32.0)) * MM
    P = as_array(call(student, "training_positions", p, lo, hi), "training_positions(pitch, lo, hi)", (None,))
    problems = []
    if P.size < 2:
        problems.append("fewer than two positions")
    else:
        if np.any(np.diff(P) <= 0):
            problems.append("not strictly ascending")
        if P.min() < lo - 1e-12 or P.max() > hi + 1e-12:
            problems.append("outside [lo, hi]")
        gap = float(np.max(np.diff(np.sort(P))))
        if gap > p / 4 * (1 + 1e-9):
            problems.append(f"largest spacing {gap / p:.3f}·pitch > pitch/4")
        if P.min() - lo > p / 8 or hi - P.max() > p / 8:
            problems.append("the ends of the range are not covered (first/last position more than pitch/8 inside)")
    budget = int(np.floor((hi - lo) / (p / 6) + 1e-9)) + 1
    if P.size > budget:
        problems.append(f"{P.size} positions > {budget} (more than 6 per pitch: each costs a full ILCBF run)")
    shown = f"{P.size} positions, spacing {np.min(np.diff(P)) / p if P.size > 1 else 0:.3f}…" \
            f"{np.max(np.diff(P)) / p if P.size > 1 else 0:.3f} pitch (pitch {p / MM:.2f} mm, range " \
            f"[{lo / MM:.1f}, {hi / MM:.1f}] mm)"
    if problems:
        return Outcome(False, shown + " — " + "; ".join(problems),
                       "spacing ≤ pitch/4, ends covered within pitch/8, at most 6 per pitch",
                       hint="np.linspace(lo, hi, n) with n = ceil((hi − lo)/(pitch/4)) + 1")
    if ctx.unseen:
        # the unseen instance (another pitch and range) checks the rules, which a position list copied from
        # the shown instance breaks; the consequence below (ILCBF at every position and a GP, 60 % of this
        # step's cost) is measured on the shown instance
        return Outcome(True, shown, "spacing ≤ pitch/4, ends covered within pitch/8, at most 6 per pitch")
    # the consequence: the checker learns at these positions and fits its GP
    machine, problem, theta0 = _setup(cfg, seed=ctx.seed)
    X, Y = _learn(machine, problem, theta0, P)
    err = _gp_error(_fit(X, Y, p), cfg, P.min(), P.max())
    return Outcome(err <= 0.1, shown + f"; the checker's GP on ILCBF data at these positions: largest θ2 error "
                                       f"{100 * err:.1f} % of its ripple",
                   "design rules met, and a GP error ≤ 10 % of the θ2 ripple inside the range")


def step_learn(student, ctx):
    cfg = _cfg(ctx, noise=False)
    rng = ctx.rng(2)
    P = np.sort(rng.uniform(-25.0, 25.0, 3)) * MM
    machine, problem, theta0 = _setup(cfg)
    out = call(student, "learn_training_data", machine, problem, theta0.copy(), P.copy(), 6, (3, 6))
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"returned {type(out).__name__}", "a pair (X, Y)", "return training.observations(window)")
    X = as_array(out[0], "X", (12, 1), squeeze=False)
    Y = as_array(out[1], "Y", (12, 5))
    machine2, problem2, _ = _setup(cfg)
    Xr, Yr = _learn(machine2, problem2, theta0, P, n_trials=6, window=(3, 6))
    d = max(rel_diff(X, Xr), rel_diff(Y, Yr))
    tol = 1e-9
    return Outcome(d <= tol, f"largest relative difference of X, Y to gpff_opt.framework.learn_at_positions = {d:.1e}",
                   f"≤ {tol:g} (noise-free machine, 3 positions, 6 trials, window 3–6: 12 observations)",
                   hint="start every position's ILCBF from theta0, at [ρ1, 0.0], and return observations(window)")


def _data(ctx):
    if "data" not in ctx.cache:
        cfg = _cfg(ctx)
        p = cfg.magnet_pitch
        lo, hi = -30 * MM, 30 * MM
        P = np.linspace(lo, hi, int(np.ceil((hi - lo) / (p / 4))) + 1)
        machine, problem, theta0 = _setup(cfg, seed=ctx.seed + 1)
        X, Y = _learn(machine, problem, theta0, P)
        ctx.cache["data"] = (X, Y, lo, hi)
    return ctx.cache["data"]


def step_fit(student, ctx):
    cfg = _cfg(ctx)
    X, Y, lo, hi = _data(ctx)
    model = call(student, "fit_feedforward", X.copy(), Y.copy(), cfg.magnet_pitch)
    if not hasattr(model, "predict"):
        return Outcome(False, f"returned {type(model).__name__}", "a fitted PositionDependentFeedforward",
                       "return the fitted model (…).fit(X, Y)")
    err = _gp_error(model, cfg, lo, hi)
    grid = np.linspace(lo, hi, 121)          # the grid of _gp_error (memoised)
    eff = _theta_eff(grid, cfg)
    pred = np.asarray(model.predict(grid[:, None], return_std=False))
    err1 = float(np.max(np.abs(pred[:, 0] - eff[:, 0])) / np.ptp(eff[:, 0]))
    ok = err <= 0.1 and err1 <= 0.25
    return Outcome(ok, f"largest error of θ̄2 over ρ1: {100 * err:.1f} % of the θ2 ripple; of θ̄1: {100 * err1:.1f} % "
                       f"(pitch {cfg.magnet_pitch / MM:.2f} mm)",
                   "θ̄2 within 10 % and θ̄1 within 25 % of the ripple of the best θ of the true machine",
                   hint="the GP smooths the ripple away: its length scale must be able to follow one magnet pitch "
                        "(initial value and lower bound tied to the pitch), and the prior mean is not zero")


def step_compare(student, ctx):
    cfg = _cfg(ctx)
    X, Y, lo, hi = _data(ctx)
    model = ctx.cache.get("model")
    if model is None:
        model = ctx.cache["model"] = _fit(X, Y, cfg.magnet_pitch)
    c = int(np.argmin(np.abs(X[:, 0])))
    theta_c = Y[np.isclose(X[:, 0], X[c, 0])].mean(axis=0)
    grid = np.linspace(-25 * MM, 25 * MM, 101)
    eff2 = _theta_eff(grid, cfg)[:, 1]
    far = float(grid[np.argmax(np.abs(eff2 - _theta_eff([X[c, 0]], cfg)[0, 1]))])
    tests = np.array([far, float(ctx.rng(4).uniform(-25, 25)) * MM])
    cfg0 = _cfg(ctx, noise=False)
    m1, p1, t1 = _setup(cfg0)
    got = call(student, "compare_methods", m1, p1, t1.copy(), model, theta_c.copy(), tests.copy(), 8, (4, 8), 1)
    if not isinstance(got, dict):
        return Outcome(False, f"returned {type(got).__name__}", "a dict with 'center', 'gp', 'local'",
                       "return {'center': array, 'gp': array, 'local': array}")
    m2, p2, t2 = _setup(cfg0)
    ref = {"center": [], "gp": [], "local": []}
    for r1 in tests:
        pos = [float(r1), 0.0]
        th_l = learn(m2.at(pos), ILCBF(p2, theta0=t2), 8).theta_of_trials(4, 8).mean(axis=0)
        for name, th in (("center", theta_c), ("gp", model.theta([r1])), ("local", th_l)):
            ref[name].append(m2.at(pos)(p2.psi.force(th)).error_2norm())
    worst = 0.0
    for name in ref:
        arr = as_array(got.get(name), f"result['{name}']", (tests.size, 2))
        worst = max(worst, rel_diff(arr, np.array(ref[name])))
    c_over_gp = ref["center"][0][0] / ref["gp"][0][0]
    gp_over_local = max(ref["gp"][i][0] / ref["local"][i][0] for i in range(tests.size))
    tol = 1e-6
    return Outcome(worst <= tol, f"largest relative difference to the checker's run {worst:.1e}; ‖e1‖₂ centre/GP = "
                                 f"{c_over_gp:.2f} where the ripple differs most from the centre, GP/local ≤ "
                                 f"{gp_over_local:.3f}",
                   f"≤ {tol:g} (noise-free machine, 2 test positions, local ILCBF 8 trials, mean of θ over trials 4–8)",
                   hint="each method's θ is evaluated on the machine at (ρ1, 0) with the problem's basis, averaged over "
                        "n_eval trials; the local θ is the mean over the trial window of ILCBF at that position")


def step_centre_like(student, ctx):
    cfg = _cfg(ctx)
    X, Y, lo, hi = _data(ctx)
    model = ctx.cache.get("model")
    if model is None:
        model = ctx.cache["model"] = _fit(X, Y, cfg.magnet_pitch)
    got = as_array(call(student, "centre_like_positions", model, lo, hi), "centre_like_positions(model, lo, hi)",
                   (None,))
    grid = np.linspace(lo, hi, 241)       # 0.25 mm: the crossings, linearly interpolated, to ≪ the 1 mm tolerance
    d = _theta_eff(grid, cfg)[:, 1] - wb.effective_theta([0.0, 0.0], cfg)[1]
    i = np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)
    truth = grid[i] - d[i] * (grid[i + 1] - grid[i]) / (d[i + 1] - d[i])
    truth = truth[np.abs(truth) > 1 * MM]
    inner = truth[(truth > lo + 1.5 * MM) & (truth < hi - 1.5 * MM)]
    tol = 1.0 * MM
    missed = [t for t in inner if got.size == 0 or np.min(np.abs(got - t)) > tol]
    # a position counts as centre-like if it is within 1 mm of a true crossing, or if the true θ2 there is
    # within 3 % of the ripple of θ2(0) (a crossing just beyond the range's end, seen by the GP at the end)
    d_got = (_theta_eff(got, cfg)[:, 1] - wb.effective_theta([0.0, 0.0], cfg)[1]) if got.size else np.zeros(0)
    wrong = [g for g, dg in zip(got, d_got)
             if (truth.size == 0 or np.min(np.abs(truth - g)) > tol) and abs(dg) > 0.03 * np.ptp(d)]
    ok = not missed and not wrong
    hint = ""
    if missed:
        hint = "some crossings are missing: use a fine grid over the whole range and every sign change"
    elif wrong:
        hint = "some positions are not crossings of θ̄2(ρ) − θ̄2(0): did you drop the centre itself?"
    return Outcome(ok, f"{got.size} positions; {len(missed)} crossing(s) of the true machine missed, {len(wrong)} "
                       "position(s) that are none",
                   "the crossings of θ2_eff(ρ1) − θ2_eff(0) of the true machine, each within 1 mm", hint=hint,
                   lecturer=f"student {np.round(np.sort(got) / MM, 2).tolist()} mm; truth "
                            f"{np.round(truth / MM, 2).tolist()} mm (pitch {cfg.magnet_pitch / MM:.2f} mm)")


@lru_cache(maxsize=1)
def _default_crossings():
    """Centre-like positions of the exercise's own machine (the default configuration): the sign
    changes of θ2_eff(ρ1) − θ2_eff(0) on a grid offset from the round millimetres, |ρ1| > 1 mm."""
    cfg = wb.WireBonderConfig()
    grid = np.linspace(-29.987 * MM, 29.987 * MM, 241)
    d = _theta_eff(grid, cfg)[:, 1] - wb.effective_theta([0.0, 0.0], cfg)[1]
    i = np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)
    cr = grid[i] - d[i] * (grid[i + 1] - grid[i]) / (d[i + 1] - d[i])
    return cr[np.abs(cr) > 1 * MM], np.ptp(d)


def _centre_like_tests(ctx):
    cfg = wb.WireBonderConfig()
    _, ptp = _default_crossings()
    t0 = wb.effective_theta([0.0, 0.0], cfg)[1]
    tests = np.array([-24.0, -5.0, 3.0, 15.0, 24.0, 29.0])
    alike = {float(t) for t in tests if abs(wb.effective_theta([t * MM, 0.0], cfg)[1] - t0) <= 0.05 * ptp}
    return {frozenset({-24.0, 24.0}): "a", frozenset({-5.0, 3.0}): "b",
            frozenset(tests[tests < 29].tolist()): "c", frozenset(): "d"}.get(frozenset(alike), "none of these")


QUESTIONS = [
    Question("centre_like_tests", "which of main()'s test positions behave like the centre?", _centre_like_tests,
             choices={"a": "−24 and 24 mm, one magnet pitch from the centre", "b": "−5 and 3 mm, close to the centre",
                      "c": "all inside the training range", "d": "none"},
             rubric="θ2(ρ1) is periodic in the magnet pitch (24 mm): at ±24 mm the centre's θ is the right one "
                    "(Fig. 9 of the paper); near the centre the ripple already differs by 20–60 % of its range."),
    Question("n_centre_like", "how many centre-like positions in (−30, 30) mm, the centre not counted?",
             lambda ctx: float(_default_crossings()[0].size), rtol=0.01,
             rubric="One pitch away on both sides, plus the crossings of the ripple on its way down (θ2 = θ2(0) twice "
                    "per period): −24, −16, 8, 24 mm. Students who answer 2 found only the pitch-periodic ones."),
    Question("one_per_pitch", "with one training position per pitch, θ̄2 is",
             lambda ctx: "a", choices={"a": "flat with a narrow ±2σ band: every position sees the same phase, the GP "
                                            "is confidently wrong",
                                       "b": "flat with a wide band", "c": "the ripple"},
             rubric="Aliasing: the data are consistent with a constant, so the LML picks a long length scale and a "
                    "small noise — a narrow band. A GP's uncertainty cannot warn about what the design cannot see."),
    Question("y2_alike", "why do the y2 errors hardly differ between the methods?",
             lambda ctx: "a", choices={"a": "y2's error is dominated by its 1 mm cogging, which no smooth θ(ρ1) can "
                                            "follow",
                                       "b": "y2 has no feedforward", "c": "the GP of y2 is wrong"},
             rubric="problems/wire_bonder.py: y2 has a 2 N detent force with a 1 mm period; ρ2 = 0 throughout, so "
                    "its θ hardly varies with ρ1 and its error floor is the cogging."),
]

STEPS = [
    Step("training positions for the magnet pitch", step_positions,
         "spacing ≤ pitch/4, ends covered, ≤ 6 per pitch, and a GP error ≤ 10 % of the ripple",
         "positions one pitch apart see the same ripple; sample at least four times per pitch over the whole range",
         hints=("sampling theorem in position: a ripple of one pitch needs several samples per pitch",
                "n evenly spaced positions from lo to hi with (hi − lo)/(n − 1) ≤ pitch/4, n as small as that allows",
                "numpy.linspace(lo, hi, n) with n = ceil((hi − lo)/(pitch/4)) + 1")),
    Step("ILCBF at the training positions", step_learn,
         "X, Y equal to gpff_opt.framework.learn_at_positions(…).observations(window)",
         "the framework runs ILCBF at every training position and collects the θ of the trial window",
         hints=("one ILCBF run per training position, the θ of the last trials are the GP's data",
                "the machine at position p is machine.at([p, 0]); the framework takes a function position → trial",
                "gpff_opt.framework.learn_at_positions(trial_at, problem, positions, n_trials=…, theta0=…)"
                ".observations(window)")),
    Step("one GP per parameter over ρ1", step_fit,
         "θ̄2 within 10 % of the ripple of the true machine's best θ2",
         "a squared-exponential GP per parameter whose length scale can follow one magnet pitch; constant prior mean",
         hints=("the kernel's length scale decides whether the GP can follow the ripple",
                "initial ℓ ≈ pitch/3, lower bound ≈ pitch/8, upper bound ~1 m; σ_f² free over a few decades; a "
                "constant prior mean",
                "PositionDependentFeedforward(wb.basis(), kernel=ConstantKernel(1.0, (1e-3, 1e3)) * "
                "SquaredExponential(pitch / 3, (pitch / 8, 1.0)), mean='constant', n_restarts=3).fit(X, Y)")),
    Step("centre vs GP vs local ILCBF (Fig. 9)", step_compare,
         "the three error norms equal to the checker's run within 1e-6",
         "three feedforward parameter vectors per test position, each evaluated by trials on the machine there",
         hints=("M1 ignores position, M2 predicts it, M3 learns it on the spot",
                "per test position: θ_local = mean of ILCBF's θ over the window (learn from theta0); for each of "
                "θ_centre, θ̄(ρ1), θ_local run n_eval trials with f = Ψθ and average the per-axis ‖e‖₂",
                "learn(machine.at(pos), ILCBF(problem, theta0=theta0), n_trials).theta_of_trials(*window); "
                "machine.at(pos)(problem.psi.force(θ)).error_2norm(); model.theta([ρ1])")),
    Step("where the centre feedforward is as good as the GP", step_centre_like,
         "every crossing of θ2(ρ1) = θ2(0) found within 1 mm, none invented",
         "the roots of θ̄2(ρ) − θ̄2(0) over the whole range, found on a fine grid; ρ ≈ 0 excluded",
         hints=("a root-finding problem over position",
                "evaluate d(ρ) = θ̄2(ρ) − θ̄2(0) on ~1000 grid points, find its sign changes, interpolate linearly",
                "model.predict(grid[:, None], return_std=False)[:, 1]; numpy.sign, numpy.flatnonzero")),
    questions_step(QUESTIONS, "predictions: where the centre is enough"),
]
