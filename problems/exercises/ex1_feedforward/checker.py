"""Checker of exercise 1. Targets are computed here, independently of the student's code: the
finite differences by padding and ``numpy.diff``, the trial error by the library's closed loop
(eq. (10)) with the checker's own feedforward, the tuned parameters against a hidden machine whose
values appear only in lecturer mode. Typical mistakes (the rest condition, a forward difference,
Ts forgotten, m̂ and d̂ swapped, the mismatch's sign, S instead of S·G0, ‖e‖² instead of ‖e‖) are
recognised numerically and named in the hint."""

from __future__ import annotations

import numpy as np

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import back_and_forth

from ..framework import Outcome, Question, Step, as_array, call, closest, questions_step, rel_diff


def _ff(r, Ts, m, d):
    """m δ²r + d δr with r(−2) = r(−1) = r(0): two copies of r(0) in front, two plain differences."""
    rp = np.concatenate([[r[0], r[0]], r])
    v = np.diff(rp) / Ts          # δr at k = −1 … N−1
    a = np.diff(v) / Ts           # δ²r at k = 0 … N−1
    return m * a + d * v[1:]


def _ff_mistakes(r, Ts, m, d):
    """What the typical mistakes of step 1 return (name → f)."""
    rz = np.concatenate([[0.0, 0.0], r])                 # at rest at 0, not at r(0)
    vz, fwd = np.diff(rz) / Ts, np.diff(np.concatenate([r, [r[-1], r[-1]]])) / Ts
    return {
        "the machine rests at r(0) before k = 0, not at 0 (your first samples jump)":
            m * np.diff(vz) / Ts + d * vz[1:],
        "δ is the backward difference (1 − q⁻¹)/Ts; yours looks forward in time":
            m * np.diff(fwd)[: r.size] / Ts + d * fwd[: r.size],
        "δ divides by Ts (a difference per second, not per sample)": _ff(r, 1.0, m, d),
        "m̂ multiplies the acceleration δ²r and d̂ the velocity δr (yours are swapped)": _ff(r, Ts, d, m),
    }


def _machine(rng, noise_std=0.0):
    Ts = 1e-4
    m = float(rng.uniform(1.2, 3.5))
    d = float(rng.uniform(4.0, 20.0))
    dist = float(rng.uniform(3e-3, 8e-3))
    ref = back_and_forth(dist, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.01)
    loop = ClosedLoop(mass_damper(m, d, Ts), pid_lowpass(100.0, 2.0, Ts))
    return LinearTrial(loop, ref.r, noise_std=noise_std, seed=0), loop, m, d, Ts


def step_feedforward(student, ctx):
    rng = ctx.rng(1)
    worst, mistake = 0.0, None
    for _ in range(3):
        N = int(rng.integers(50, 300))
        Ts = float(rng.uniform(1e-4, 1e-3))
        r = 1e-3 * np.cumsum(rng.standard_normal(N)) + float(rng.uniform(-0.01, 0.01))  # not at 0 at k = 0
        m, d = float(rng.uniform(0.5, 5.0)), float(rng.uniform(0.5, 20.0))
        f = as_array(call(student, "feedforward", r.copy(), Ts, m, d), "feedforward(r, Ts, m_hat, d_hat)", (N,))
        dev = rel_diff(f, _ff(r, Ts, m, d))
        if dev > worst:
            worst, mistake = dev, closest(f, _ff_mistakes(r, Ts, m, d), 1e-6)
    tol = 1e-9
    return Outcome(worst <= tol, f"largest ‖f − f_ref‖/‖f_ref‖ over 3 random references = {worst:.2e}",
                   f"≤ {tol:g} (f_ref = m̂·δ²r + d̂·δr, δ = (1 − q⁻¹)/Ts, r(k) = r(0) for k < 0)",
                   hint=mistake or "")


def step_trial(student, ctx):
    trial, loop, m, d, Ts = _machine(ctx.rng(2))
    rng = ctx.rng(20)
    worst, hint = 0.0, ""
    for _ in range(3):
        mh, dh = float(rng.uniform(0.5, 4.0)), float(rng.uniform(0.0, 20.0))
        got = float(call(student, "error_2norm", trial, Ts, mh, dh))
        want = float(np.linalg.norm(loop.error(trial.r, _ff(trial.r[:, 0], Ts, mh, dh))))
        worst = max(worst, abs(got - want) / want)
        if abs(got - want ** 2) <= 1e-6 * want ** 2:
            hint = "you return ‖e‖₂², the squared norm; the step asks for ‖e‖₂"
        elif abs(got - float(np.linalg.norm(loop.error(trial.r)))) <= 1e-9 * want:
            hint = "that is the error without feedforward: the trial must run with your feedforward force"
    tol = 1e-9
    return Outcome(worst <= tol, f"largest relative difference to the checker's ‖e‖₂ over 3 settings: {worst:.2e}",
                   f"≤ {tol:g} relative to ‖S r − S G0 f‖₂ of eq. (10)", hint=hint)


def step_mismatch(student, ctx):
    trial, loop, m, d, Ts = _machine(ctx.rng(3))
    rng = ctx.rng(30)
    dm, dd = float(rng.uniform(0.1, 0.5)) * rng.choice([-1, 1]), float(rng.uniform(1.0, 5.0)) * rng.choice([-1, 1])
    r = trial.r[:, 0]
    e = as_array(call(student, "error_from_mismatch", loop, r.copy(), Ts, dm, dd),
                 "error_from_mismatch(loop, r, Ts, dm, dd)", (r.size,))
    e_trial = trial(_ff(r, Ts, m - dm, d - dd)[:, None]).e[:, 0]  # a real trial with m̂ = m − Δm, d̂ = d − Δd
    err = rel_diff(e, e_trial)
    tol = 1e-7
    mistake = closest(e, {
        "the error has the wrong sign: with Δm = m − m̂ the error is +S·G0 times the mismatch's feedforward":
            -e_trial,
        "filtered by the sensitivity S; the force acts through the process sensitivity S·G0":
            np.asarray(loop.filter_sensitivity(_ff(r, Ts, dm, dd))).reshape(-1),
        "that is the error of the whole feedforward, not of the mismatch alone":
            np.asarray(loop.filter_process_sensitivity(_ff(r, Ts, m - dm, d - dd))).reshape(-1),
    }, 1e-6)
    return Outcome(err <= tol, f"‖e_pred − e_trial‖/‖e_trial‖ = {err:.2e} (Δm = {dm:.3f} kg, Δd = {dd:.3f} N·s/m)",
                   f"≤ {tol:g} against a noise-free trial with m̂ = m − Δm, d̂ = d − Δd", hint=mistake or "")


def _counting(trial):
    """A trial that counts how often it runs (the machine itself is not an attribute)."""
    count = [0]

    def run(f=None, theta=None):
        count[0] += 1
        return trial(f, theta)

    class Machine:
        r, Ts, position = trial.r, trial.Ts, trial.position

        def __call__(self, f=None, theta=None):
            return run(f, theta)

    return Machine(), count


def step_tune(student, ctx):
    trial, loop, m, d, Ts = _machine(ctx.rng(4))
    machine, count = _counting(trial)
    out = call(student, "tune_by_hand", machine, Ts)
    mh, dh = as_array(out, "tune_by_hand(trial, Ts)", (2,))
    em, ed = abs(mh - m) / m, abs(dh - d) / d
    budget, least = 200, 5
    ok = em <= 5e-3 and ed <= 5e-2 and least <= count[0] <= budget
    hint = ""
    if count[0] < least:
        hint = (f"{count[0]} trials: a tuning that sees the machine only through trials must run some "
                "(returning fixed numbers is not tuning)")
    elif count[0] > budget:
        hint = f"{count[0]} trials is more than a machine day allows: stop each search earlier"
    elif em > 5e-3:
        hint = "m̂ is not accurate enough: search it with a finer stopping tolerance, and repeat after d̂ changed"
    elif ed > 5e-2:
        hint = "d̂ is not accurate enough: the error is flat in d̂, so its search needs a finer tolerance"
    return Outcome(ok, f"{count[0]} trials; m̂ {'within' if em <= 5e-3 else 'NOT within'} 0.5 %, "
                       f"d̂ {'within' if ed <= 5e-2 else 'NOT within'} 5 % of the hidden machine",
                   f"m̂ within 0.5 %, d̂ within 5 % of the hidden machine, {least}–{budget} trials", hint=hint,
                   lecturer=f"hidden m = {m:.5f} kg, d = {d:.4f} N·s/m; student m̂ = {mh:.5f} "
                            f"({100 * em:.3f} %), d̂ = {dh:.4f} ({100 * ed:.2f} %)")


QUESTIONS = [
    Question("linearity", "with d̂ = d, how many times larger is ‖e‖₂ for m̂ = m − 0.2 kg than for m̂ = m − 0.1 kg?",
             lambda ctx: 2.0, rtol=0.05,
             rubric="e = S·G0·(Δm·δ²r) is linear in the mismatch (step 3): twice Δm, twice ‖e‖₂ (up to 1e-8 m "
                    "sensor noise). Students who answer 4 think of ‖e‖₂²."),
    Question("mass_error_when", "where in time does a wrong m̂ show up in the error?",
             lambda ctx: "a", choices={"a": "while the machine accelerates or decelerates",
                                       "b": "mostly at constant velocity", "c": "only at rest after the move"},
             rubric="Δm·δ²r is non-zero only while r̈ ≠ 0; S·G0 smears it by a few ms (ex1_error_time.png)."),
    Question("damping_error_when", "and a wrong d̂?",
             lambda ctx: "b", choices={"a": "only while it accelerates",
                                       "b": "wherever it moves, largest at constant velocity",
                                       "c": "only at rest after the move"},
             rubric="Δd·δr follows the velocity; at constant velocity the integrator of the PID removes it "
                    "slowly, so the error stays where the velocity plateau is."),
    Question("why_damping_is_harder", "why is d̂ found less accurately than m̂?",
             lambda ctx: "a", choices={"a": "the damping force d·v is a few N while m·a is ~100 N for this move, "
                                            "so ‖e‖₂ is flat in d̂",
                                       "b": "the damping is nonlinear",
                                       "c": "the trial budget is too small for two parameters"},
             rubric="m·a_max = 2·50 = 100 N against d·v_max = 10·0.5 = 5 N; the landscape (ex1_error_landscape.png) "
                    "is a narrow valley along d̂. The plant is linear, and 200 trials are plenty."),
]

STEPS = [
    Step("feedforward f = m̂·δ²r + d̂·δr", step_feedforward,
         "f equal to m̂·δ²r + d̂·δr within 1e-9 (relative)",
         "f = F(q⁻¹) r with the backward difference δ = (1 − q⁻¹)/Ts; the machine rests at r(0) before k = 0",
         hints=("the force a mass–damper needs is mass × acceleration + damping × velocity; both come from "
                "finite differences of the reference",
                "δr(k) = (r(k) − r(k−1))/Ts with r(−1) = r(0), and δ²r = δ(δr) with δr(−1) = 0; "
                "f = m̂·δ²r + d̂·δr, all of shape (N,)",
                "numpy's diff with its 'prepend' argument gives a difference of the same length as its input")),
    Step("one trial: ‖e‖₂ with your feedforward", step_trial,
         "‖e‖₂ equal to the checker's within 1e-9 (relative)",
         "the trial must run with the feedforward of step 1 for this trial's reference; return the 2-norm",
         hints=("one experiment: feedforward in, measured error out",
                "the reference is trial.r (N, 1); a trial takes f as a column (N, 1) and its record's .e is (N, 1)",
                "call your feedforward on the reference's only column, run the trial with that force as a "
                "column and take numpy.linalg.norm of the record's error")),
    Step("eq. (10): the error of a mismatch Δm, Δd", step_mismatch,
         "the predicted error equal to a trial's within 1e-7 (relative)",
         "e = S r − S G0 F̂ r and S r = S G0 F r: the error is S·G0 applied to the mismatch's feedforward",
         hints=("the reference-induced error is what the feedforward fails to supply",
                "eq. (10): e = S r − S G0 f with r = G0·F r for the true plant ⇒ e = S G0 (F − F̂) r; "
                "Δm = m − m̂, Δd = d − d̂",
                "the loop object filters a signal through S·G0 (see the docstring of the 'loop' argument); "
                "apply it to your step-1 feedforward with (Δm, Δd) in place of (m̂, d̂)")),
    Step("tune m̂, d̂ by hand on a hidden machine", step_tune,
         "m̂ within 0.5 %, d̂ within 5 % of the hidden machine, 5–200 trials",
         "one-dimensional searches of ‖e‖₂ from step 2, one parameter at a time, then repeat",
         hints=("coordinate descent: the error is a smooth bowl in (m̂, d̂)",
                "minimise ‖e‖₂(m̂, d̂ fixed) over the mass range, then ‖e‖₂(m̂ fixed, d̂) over the damping range, "
                "twice; stop each search at ~1e-5 kg and ~1e-4 N·s/m",
                "scipy.optimize.minimize_scalar with method='bounded', bounds = the range and options={'xatol': …}")),
    questions_step(QUESTIONS, "predictions: linearity and where each error shows"),
]
