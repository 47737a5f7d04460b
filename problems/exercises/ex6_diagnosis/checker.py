"""Checker of exercise 6: the student's own diagnosis. The checker regenerates the student's machine
from the student id (and the lecturer's secret) and knows its truth; it never prints the hidden
effect, its candidate or its parameters outside lecturer mode. Targets, each computed independently
of the student's code path:

* the residual of the nominal model through the linear closed loop (eq. (10),
  ``ClosedLoop.error``, a different code path from the simulator);
* the noise floor from the known pairs of repeats; the gap per position from those;
* force regressors written by the checker (its own differences and trigonometry), compared by the
  space they span (a fit does not care about scale or sign);
* residual regressors by convolution with the closed loop's impulse response (superposition, not
  the student's filter call);
* least squares by a QR factorisation; the withheld-position shrink recomputed from those;
* the decision against the machine's truth (the class of its effect and, for a periodic one, the
  pitch within 5 %); a decision that calls the library's ``diagnose`` (or reads the hidden
  machine) fails. In lecturer mode the library's diagnosis is run as the lecturer's reference.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

import gpff_opt.diagnosis as _diag_pkg
from gpff_opt.plant import ClosedLoop, mass_damper

from ..framework import Outcome, Question, Step, StudentOutputError, as_array, call, closest, questions_step, \
    rel_diff, watch_calls
from . import machine as mc

_DIAG = Path(_diag_pkg.__file__).resolve().parent
#: the library's diagnosis (the lecturer's oracle): a student's decide() must not call into these
_ORACLE_FILES = [str(_DIAG / f) for f in ("engine.py", "selection.py", "ladder.py", "effects.py")]
PERIODIC = ("cogging", "ripple")


def _data(ctx):
    """The machine of this instance (cached per check): nominal model, trials, truth."""
    key = ctx.seed
    if ctx.cache.get("key") != key:
        nominal, trials, truth = mc._hidden_machine(key)
        ctx.cache.clear()
        ctx.cache.update(key=key, nominal=nominal, trials=trials, truth=truth)
    c = ctx.cache
    return c["nominal"], c["trials"], c["truth"]


def _loop(model):
    ax = model.axes[0]
    return ClosedLoop(ax.gain * mass_damper(ax.mass, ax.damping, model.Ts), model.controllers[0])


def _linear_residuals(model, trials):
    """ε = e_measured − (S r − S G0 f) with the linear closed loop of the effect-free model."""
    loop = _loop(model)
    return [rec.e[:, 0] - loop.error(rec.r, rec.f)[:, 0] for rec in trials]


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


def _base(ctx):
    nominal, trials, truth = _data(ctx)
    if "eps0" not in ctx.cache:
        ctx.cache["eps0"] = _linear_residuals(nominal, trials)
        ctx.cache["sigma"] = _sigma(trials, ctx.cache["eps0"])
    return nominal, trials, truth, ctx.cache["eps0"], ctx.cache["sigma"]


def _truth(ctx):
    """(candidate, pitch or None) of this instance's hidden effect."""
    te = _data(ctx)[2].effects[0]
    return mc.TRUTH_TO_CANDIDATE[te.name], te.parameters.get("pitch")


# ---------------------------------------------------------------------------------- the checker's regressors
def _delta(x, Ts, order):
    """δ^order with the signal at rest before k = 0 (x(−1) = x(0), zero history after)."""
    out = np.asarray(x, float)
    for j in range(order):
        prev = np.r_[out[0] if j == 0 else 0.0, out[:-1]]
        out = (out - prev) / Ts
    return out


def _force_cols(rec, cand, Ts, pitch=None, variant=""):
    """The checker's force regressors (``variant`` names a typical mistake)."""
    r = np.asarray(rec.r, float)[:, 0]
    rho = float(rec.position[0])
    x = rho + r
    v, a = _delta(r, Ts, 1), _delta(r, Ts, 2)
    u = np.asarray(rec.u, float)[:, 0]
    if cand == mc.BASE:
        return np.column_stack([a, v])
    if cand == "friction":
        return (np.sign(v) if variant == "sharp" else np.tanh(v / mc.V_EPS))[:, None]
    if cand in PERIODIC:
        z = np.exp(2j * np.pi * x / pitch)
        z0 = 0.0 if (variant == "absolute" or cand == "ripple") else np.exp(2j * np.pi * rho / pitch)
        w = z - z0
        if cand == "ripple":
            w = w * (np.asarray(rec.f, float)[:, 0] if variant == "feedforward" else u)
        return np.column_stack([w.imag, w.real])
    if cand == "position_mass":
        dx = x - mc.X_REF
        return np.column_stack([dx * a, dx * dx * a])
    if cand == "spring":
        dx, d0 = x - mc.X_REF, rho - mc.X_REF
        if variant == "absolute":
            return np.column_stack([dx, dx * dx])
        return np.column_stack([dx - d0, dx * dx - d0 * d0])
    if cand == "snap":
        return _delta(r, Ts, 4)[:, None]
    if cand == "delay":
        return _delta(u, Ts, 1)[:, None]
    raise KeyError(cand)  # pragma: no cover


def _span_gap(A, B):
    """How far the columns of A leave the span of B and back: the larger relative residual (0 when
    both span the same space)."""
    def one(X, Y):
        Q, _ = np.linalg.qr(Y)
        res = X - Q @ (Q.T @ X)
        return float(np.linalg.norm(res) / max(np.linalg.norm(X), 1e-300))
    if A.shape != B.shape:
        return np.inf
    return max(one(A, B), one(B, A))


def _impulse(loop, N):
    """Impulse response of −S G0 (the error change of a unit force at k = 0), N samples."""
    d = np.zeros(N)
    d[0] = 1.0
    return loop.error(np.zeros(N), d)[:, 0]


def _conv_regs(h, trials, cand, pitch=None, Ts=None):
    """Residual regressors by superposition: each force column convolved with the impulse response."""
    out = []
    for rec in trials:
        F = _force_cols(rec, mc.BASE, rec.Ts)
        if cand is not None:
            F = np.hstack([F, _force_cols(rec, cand, rec.Ts, pitch)])
        N = F.shape[0]
        out.append(np.column_stack([np.convolve(h, F[:, j])[:N] for j in range(F.shape[1])]))
    return out


def _lsq(eps, regs):
    """β, RSS of the stacked least squares by QR (independent of lstsq's SVD)."""
    E = np.concatenate(eps)
    R = np.vstack(regs)
    Q, T = np.linalg.qr(R)
    beta = np.linalg.solve(T, Q.T @ E)
    res = E - R @ beta
    return beta, float(res @ res)


def _shrink(h, trials, eps, sigma, cand, pitch):
    pos = np.array([rec.position[0] for rec in trials])
    P = np.unique(pos)
    train = np.flatnonzero(np.isin(pos, P[0::2]))
    test = np.flatnonzero(~np.isin(pos, P[0::2]))
    n_w = sum(eps[i].size for i in test)

    def gap(c):
        regs = _conv_regs(h, trials, c, pitch)
        beta, _ = _lsq([eps[i] for i in train], [regs[i] for i in train])
        return sum(float(np.sum((eps[i] - regs[i] @ beta) ** 2)) for i in test) - n_w * sigma ** 2

    return float(1.0 - np.sqrt(max(gap(cand), 0.0) / gap(None)))


# ---------------------------------------------------------------------------------- steps 1–3
def step_residuals(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx)
    out = call(student, "residuals", nominal, trials)
    if not isinstance(out, (list, tuple)) or len(out) != len(trials):
        return Outcome(False, f"returned {type(out).__name__} of length {len(out) if hasattr(out, '__len__') else '?'}",
                       f"a list of {len(trials)} arrays (one per trial)", "return one residual array per trial")
    got = [as_array(e, f"residuals[{i}]", (trials[i].n_samples,)) for i, e in enumerate(out)]
    worst = max(rel_diff(g, e) for g, e in zip(got, eps0))
    tol = 1e-7
    hint = ""
    if worst > tol:
        if max(rel_diff(-g, e) for g, e in zip(got, eps0)) <= tol:
            hint = "the residual has the wrong sign: it is measured minus model"
        elif all(rel_diff(g, rec.e[:, 0]) <= tol for g, rec in zip(got, trials)):
            hint = "that is the measured error itself: subtract what the nominal model predicts for the same trial"
    return Outcome(worst <= tol, f"largest ‖ε − ε_ref‖/‖ε_ref‖ over {len(trials)} trials = {worst:.1e} "
                                 f"(machine of student id '{ctx.student_id}')",
                   f"≤ {tol:g}; ε_ref = e_measured − (S r − S G0 f) with the linear closed loop of the nominal model",
                   hint=hint)


def step_noise(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx)
    got = float(call(student, "noise_floor", trials, [e.copy() for e in eps0]))
    d = abs(got - sigma) / sigma
    tol = 1e-9
    return Outcome(d <= tol, f"σ relative difference to the checker's {d:.1e}",
                   f"≤ {tol:g}: σ from the pairs of repeated trials, σ² = mean((ε_a − ε_b)²)/2",
                   hint="deviations from the group mean must be scaled by √(k/(k−1)) (k = 2 repeats: by √2)")


def step_where(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx)
    out = call(student, "gap_by_position", trials, [e.copy() for e in eps0], sigma)
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        return Outcome(False, f"returned {type(out).__name__}", "a pair (positions, gap_rms)",
                       "return the positions and the gaps as a pair")
    pos = np.array([r.position[0] for r in trials])
    P_ref = np.unique(pos)
    P = as_array(out[0], "positions", (P_ref.size,))
    G = as_array(out[1], "gap_rms", (P_ref.size,))
    G_ref = np.array([np.sqrt(max(np.mean(np.concatenate([eps0[i] ** 2 for i in np.flatnonzero(pos == p)]))
                                  - sigma ** 2, 0.0)) for p in P_ref])
    dp, dg = float(np.max(np.abs(P - P_ref))), rel_diff(G, G_ref)
    tol = 1e-9
    hint = ""
    if dg > tol:
        raw = np.array([np.sqrt(np.mean(np.concatenate([eps0[i] ** 2 for i in np.flatnonzero(pos == p)])))
                        for p in P_ref])
        hint = ("that is the RMS of ε itself: the gap is what lies above the noise floor" if rel_diff(G, raw) <= 1e-9
                else "the mean of ε² over all samples of all trials at one start position, minus σ², clipped, root")
    return Outcome(dp <= 1e-12 and dg <= tol, f"gap RMS at {P.size} positions, relative difference {dg:.1e}",
                   f"≤ {tol:g}: √(max(mean ε² − σ², 0)) per start position, ascending", hint=hint)


# ---------------------------------------------------------------------------------- step 4: force regressors
def step_force(student, ctx):
    nominal, trials, truth = _data(ctx)
    rng = ctx.rng(40)
    recs = [trials[int(i)] for i in rng.choice(len(trials), 2, replace=False)]
    pitch = float(rng.uniform(*mc.PITCH_RANGE))
    worst, where, hint = 0.0, "", ""
    variants = {"friction": {"sharp": "friction: the regressor is smooth, tanh(v/V_EPS), not a sharp sign"},
                "cogging": {"absolute": "cogging: the force at the start position is held by the integrator before "
                                        "the trial; the regressor is its change from the start"},
                "spring": {"absolute": "spring: the force at the start position is held by the integrator before the "
                                       "trial; the regressor is its change from the start"},
                "ripple": {"feedforward": "ripple: the force constant multiplies the whole control input u, not only "
                                          "the feedforward"}}
    for cand in (mc.BASE,) + tuple(mc.CANDIDATES):
        for rec in recs:
            got = call(student, "force_regressors", rec, cand, nominal.Ts, pitch)
            want = _force_cols(rec, cand, nominal.Ts, pitch)
            if np.ndim(got) == 1:
                got = np.asarray(got, float)[:, None]
            G = as_array(got, f"force_regressors(rec, {cand!r}, …)", (rec.n_samples, None), squeeze=False)
            g = _span_gap(G, want)
            if g > worst:
                worst, where = g, cand
            if g > 1e-9 and not hint:
                for name, text in variants.get(cand, {}).items():
                    if _span_gap(G, _force_cols(rec, cand, nominal.Ts, pitch, variant=name)) <= 1e-9:
                        hint = text
                if not hint and G.shape != want.shape:
                    hint = f"{cand}: {want.shape[1]} column(s) expected, got shape {G.shape}"
                elif not hint and cand in (mc.BASE, "snap", "delay"):
                    hint = (f"{cand}: the differences are backward differences with the signal at rest before the "
                            "trial (the first sample's difference is zero)")
    tol = 1e-9
    return Outcome(worst <= tol, f"largest distance between your regressors' span and the checker's: {worst:.1e}"
                                 + (f" (worst: {where})" if worst > tol else "") + f"; {len(mc.CANDIDATES) + 1} "
                                 "candidates on 2 trials",
                   f"≤ {tol:g}: the same span as the columns of CANDIDATES (scale and sign are free)", hint=hint)


# ---------------------------------------------------------------------------------- step 5: residual regressors
def step_residual_regs(student, ctx):
    nominal, trials, truth = _data(ctx)
    rng = ctx.rng(50)
    recs = [trials[int(i)] for i in rng.choice(len(trials), 3, replace=False)]
    loop = mc.nominal_loop(nominal)
    h = _impulse(_loop(nominal), recs[0].n_samples)
    worst, hint = 0.0, ""
    for cand, pitch in ((None, None), ("friction", None), ("cogging", float(rng.uniform(*mc.PITCH_RANGE)))):
        got = call(student, "residual_regressors", loop, list(recs), cand, pitch)
        if not isinstance(got, (list, tuple)) or len(got) != len(recs):
            raise StudentOutputError(f"residual_regressors must return a list of {len(recs)} arrays, got "
                                     f"{type(got).__name__}")
        want = _conv_regs(h, recs, cand, pitch)
        for rec, G, W in zip(recs, got, want):
            G = as_array(G, "residual_regressors(…)[i]", W.shape, squeeze=False)
            d = rel_diff(G, W)
            if d > worst:
                worst = d
                S = _loop(nominal).filter_sensitivity(_force_cols(rec, mc.BASE, rec.Ts))
                if closest(G, {"sign": -W}, tol=1e-6) == "sign":
                    hint = "wrong sign: a force at the plant input reduces the error (eq. (10): e = S r − S G0 f)"
                elif min(rel_diff(G[:, :2], S), rel_diff(G[:, :2], -S)) <= 1e-6:
                    hint = "a force acts through the process sensitivity S·G0, not the sensitivity S"
    tol = 1e-7
    return Outcome(worst <= tol, f"largest relative difference to the checker's superposition {worst:.1e} "
                                 "(BASE alone, + friction, + cogging; 3 trials)",
                   f"≤ {tol:g}: each force column convolved with the impulse response of −S G0 (BASE first)",
                   hint=hint or "filter every force column (BASE's first) through the nominal loop as eq. (10) says")


# ---------------------------------------------------------------------------------- step 6: least squares
def step_fit(student, ctx):
    rng = ctx.rng(60)
    k, N, p = 4, 300, 3
    regs = [rng.standard_normal((N, p)) * [1.0, 1e-3, 1e3] for _ in range(k)]
    beta_true = rng.standard_normal(p) * [1.0, 1e3, 1e-3]
    eps = [R @ beta_true + 0.1 * rng.standard_normal(N) + 0.3 * i for i, R in enumerate(regs)]
    out = call(student, "fit", [e.copy() for e in eps], [R.copy() for R in regs])
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        raise StudentOutputError(f"fit must return a pair (beta, rss), got {type(out).__name__}")
    beta = as_array(out[0], "beta", (p,))
    rss = float(out[1])
    b_ref, rss_ref = _lsq(eps, regs)
    d = max(rel_diff(beta, b_ref), abs(rss - rss_ref) / rss_ref)
    tol = 1e-8
    hint = ""
    if d > tol:
        per_trial = sum(_lsq([e], [R])[1] for e, R in zip(eps, regs))
        if abs(rss - per_trial) <= 1e-6 * per_trial or abs(rss - np.sqrt(rss_ref)) <= 1e-6 * np.sqrt(rss_ref):
            hint = ("that RSS comes from one fit per trial: one machine has one β for all trials"
                    if abs(rss - per_trial) <= 1e-6 * per_trial else "the RSS is the sum of squares, not its root")
    return Outcome(d <= tol, f"relative difference of β and RSS to the checker's QR solution {d:.1e} "
                             f"({k} trials, columns scaled over six decades)",
                   f"≤ {tol:g}", hint=hint)


# ---------------------------------------------------------------------------------- step 7: the decision
def step_decide(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx)
    want, pitch = _truth(ctx)
    with watch_calls(*_ORACLE_FILES, mc.__file__) as seen:
        res = call(student, "decide", nominal, list(trials), [e.copy() for e in eps0], sigma)
    seen = [s for s in seen if s not in ("machine.nominal_loop",)]
    if seen:
        return Outcome(False, "your decide() called the library's diagnosis or the hidden machine ("
                       + ", ".join(seen[:4]) + ")", "your own regressors, fit and test",
                       hint="this step asks for your own diagnosis: the library's diagnose() is the lecturer's "
                            "cross-check, not your answer", lecturer=f"hidden {want} (pitch {pitch})")
    if not isinstance(res, dict) or "effect" not in res:
        raise StudentOutputError(f"decide must return a dict with 'effect', 'pitch', 'chi2', 'remaining', got "
                                 f"{type(res).__name__}")
    eff = res.get("effect")
    ok = eff == want
    perr = None
    if ok and want in PERIODIC:
        try:
            perr = abs(float(res.get("pitch")) / pitch - 1.0)
        except (TypeError, ValueError):
            perr = np.inf
        ok = perr <= 0.05
    chi_ref = chi_got = None
    if ok:      # the size of the test, too: a decision copied from another machine has another χ²
        h = ctx.cache.get("h")
        if h is None:
            h = ctx.cache["h"] = _impulse(_loop(nominal), trials[0].n_samples)
        rss0 = _lsq(eps0, _conv_regs(h, trials, None))[1]
        chi_ref = (rss0 - _lsq(eps0, _conv_regs(h, trials, want, pitch))[1]) / sigma ** 2
        try:
            chi_got = float(dict(res.get("chi2") or {})[want])
        except (KeyError, TypeError, ValueError):
            chi_got = np.nan
        ok = bool(abs(chi_got / chi_ref - 1.0) <= 0.1)
    lect = (f"hidden {truth.effects[0].name} {truth.effects[0].parameters} → candidate {want!r}; student "
            f"{eff!r}, pitch {res.get('pitch')!r}" + ("" if perr is None else f" (error {100 * perr:.1f} %)")
            + ("" if chi_ref is None else f"; χ² student {chi_got:.4g}, checker {chi_ref:.4g}"))
    if ctx.lecturer:
        from gpff_opt.diagnosis import diagnose

        d = diagnose(nominal, trials)
        lect += (f"; library diagnose (lecturer's reference): {d.effects[0]['name'] if d.effects else None}, "
                 f"verdict {d.verdict}")
    practice = "" if ctx.secret else " (practice machine: without the lecturer's secret anyone can regenerate it)"
    if eff is not None and eff not in mc.CANDIDATES:
        return Outcome(False, f"'effect' is {eff!r}, not a key of CANDIDATES", "a key of CANDIDATES or None",
                       hint="answer with a key of CANDIDATES", lecturer=lect)
    measured = "your decision " + ("matches" if ok else "does not match") + " the machine's effect"
    if chi_ref is not None and not ok:
        measured = (f"your decision names the machine's effect, but your χ² of it differs from the checker's by "
                    f"{100 * abs(chi_got / chi_ref - 1):.0f} %")
    return Outcome(ok, measured + practice,
                   "the candidate of the machine's hidden effect (not shown), for a periodic one also its pitch, and "
                   "its χ² = (RSS_BASE − RSS)/σ² within 10 % of the checker's",
                   hint="" if ok else ("compare every candidate with BASE alone in units of σ², each periodic one at "
                                       "its best pitch (scan 1/p finely: the phase must hold over all start "
                                       "positions); the largest drop per regressor wins if it is far above q·σ²"),
                   lecturer=lect)


# ---------------------------------------------------------------------------------- step 8: withheld positions
def step_withheld(student, ctx):
    nominal, trials, truth, eps0, sigma = _base(ctx)
    want, pitch = _truth(ctx)
    rng = ctx.rng(80)
    # candidates drawn independently of the machine (calling the student's code with the hidden effect
    # would hand it the answer): one periodic at a random pitch, one other
    periodic = (str(rng.choice(PERIODIC)), float(rng.uniform(*mc.PITCH_RANGE)))
    other = (str(rng.choice([c for c in mc.CANDIDATES if c not in PERIODIC])), None)
    h = _impulse(_loop(nominal), trials[0].n_samples)
    worst, vals = 0.0, []
    for cand, p in (periodic, other):
        got = float(call(student, "withheld_shrink", nominal, list(trials), [e.copy() for e in eps0], sigma, cand, p))
        ref = _shrink(h, trials, eps0, sigma, cand, p)
        worst = max(worst, abs(got - ref))
        vals.append(ref)
    tol = 1e-6
    return Outcome(worst <= tol, f"difference to the checker's withheld shrink {worst:.1e} (two candidates)",
                   f"≤ {tol:g}: fit on the 1st, 3rd, … start position, 1 − √(G_candidate/G_BASE) on the others",
                   hint="the withheld trials are those of the 2nd, 4th, … distinct start position; G subtracts n_w·σ² "
                        "with n_w the withheld samples; both fits on the same fitted trials",
                   lecturer=f"checker: {periodic[0]} at {periodic[1]:.4g} m {vals[0]:.3f}, {other[0]} {vals[1]:.3f}; "
                            f"hidden {want}: {_shrink(h, trials, eps0, sigma, want, pitch):.3f}")


def prepare(directory, source: str, extra: dict) -> tuple[str, list]:
    """For ``gpff exercise start 6``: write the student's data (``start`` has put the id into the
    template already)."""
    sid = str(extra.get("student_id") or "anonymous")
    secret = str(extra.get("secret") or os.environ.get("GPFF_EXERCISE_SECRET", ""))
    return source, mc.write_data(Path(directory), sid, secret)


_CHOICES = {c: mc.CANDIDATES[c].split(":")[1].strip() if ":" in mc.CANDIDATES[c] else c for c in mc.CANDIDATES}


@lru_cache(maxsize=None)
def _puzzle_effect(letter):
    return mc._hidden_machine(mc.PUZZLES[letter])[2].effects[0].name


def _puzzle_answer(letter):
    return lambda ctx: mc.TRUTH_TO_CANDIDATE[_puzzle_effect(letter)]


QUESTIONS = [
    Question("puzzle_A", "puzzle machine A: which candidate do its residual figures show (before any fit)?",
             _puzzle_answer("A"), choices=_CHOICES,
             rubric="ε appears where the motion starts, reverses and stops and is flat at constant speed; the same "
                    "pattern (mirrored with the direction of the move) at every start position: a force that "
                    "depends on the direction of motion only — friction."),
    Question("puzzle_B", "puzzle machine B: which candidate?", _puzzle_answer("B"), choices=_CHOICES,
             rubric="ε oscillates while the axis moves at constant speed, twice as fast in time at twice the speed "
                    "(a fixed period in position), and looks different at each start position: a force periodic in "
                    "position that does not need the motor's force — cogging."),
    Question("puzzle_C", "puzzle machine C: which candidate?", _puzzle_answer("C"), choices=_CHOICES,
             rubric="ε appears while accelerating and braking and almost vanishes at constant speed, with a size "
                    "that changes between start positions: the force constant varies with position and multiplies "
                    "the control input — ripple (compare cogging, which acts at constant speed too)."),
    Question("aliased_gain", "why can these data not tell a force-constant error from a mass and damping error?",
             lambda ctx: "a", choices={"a": "u ≈ m̂·δ²r + d̂·δr, so a gain error k·u has BASE's regressors",
                                       "b": "gain errors are too small to see", "c": "the noise hides them"},
             rubric="The feedforward dominates u: k·u ≈ k(m̂ a + d̂ v) lies in BASE's span. An experiment with a known "
                    "added mass or an external force sensor would separate them."),
    Question("chi2_useless", "expected (RSS_BASE − RSS_candidate)/σ² of a candidate with q = 2 columns that "
             "explains nothing", lambda ctx: 2.0, rtol=0.01,
             rubric="Least squares on pure noise removes q·σ² on average: the drop is σ²·χ²(q), mean q = 2. This is "
                    "why the decision compares the drop with a threshold far above q (25 here)."),
    Question("why_withheld", "why judge a candidate on withheld start positions?", lambda ctx: "a",
             choices={"a": "an in-sample RSS never rises when columns are added, so only unseen data tell a real "
                           "effect from fitted noise",
                      "b": "the withheld trials have less noise", "c": "the fit is faster"},
             rubric="Nested least squares: adding columns can only lower the in-sample RSS. On withheld positions "
                    "a wrong candidate does not help (shrink ≈ 0 or negative) while the right one does."),
]

STEPS = [
    Step("the residual: measured minus simulated", step_residuals,
         "ε equal to e_measured − (S r − S G0 f) within 1e-7",
         "the residual compares the machine with the nominal model on the same trial",
         hints=("sim against real: the same reference, feedforward and start position on both",
                "ε = e_measured − e_model per trial; the model's trial simulator compiles once and moves to each "
                "start position",
                "model.trial(r, position) builds a simulator; its .at(position, r) gives the trial at another start; "
                "calling that with f gives a record with .e")),
    Step("the noise floor from repeats", step_noise, "σ equal to the checker's within 1e-9",
         "repeats of one experiment differ by noise only",
         hints=("no model is needed for the noise: only repeats of the same experiment",
                "group trials by (start, reference, feedforward); the deviation of each from its group's mean times "
                "√(k/(k−1)) has the noise's variance",
                "a dict keyed by rec.position.tobytes(), rec.r.tobytes(), rec.f.tobytes(); numpy.stack, .mean(axis=0)")),
    Step("where the gap lies: per start position", step_where, "gap RMS per position equal to the checker's",
         "the gap is the residual energy above the noise floor, per start position",
         hints=("a gap that changes with the start position points at a position-dependent effect",
                "√(max(mean ε² − σ², 0)) with the mean over all samples of all trials at one start position",
                "numpy.unique of the start positions; numpy.concatenate the ε of each position's trials")),
    Step("candidate effects as force regressors", step_force,
         "the span of your columns equal to the checker's for every candidate",
         "each candidate is a force written as known signals times unknown coefficients",
         hints=("read CANDIDATES: each entry lists the signals a force of that kind is made of",
                "x = ρ + r; v, a, δ⁴r and δu are backward differences at rest before the trial; a periodic force "
                "uses the angle 2πx/p; static forces count from their value at the start position",
                "gpff_opt.reference.finite_difference(signal, order, Ts); numpy.column_stack of the columns")),
    Step("what a force does to the residual (eq. (10))", step_residual_regs,
         "your residual regressors equal to the checker's superposition within 1e-7",
         "each force regressor acts on the error through the nominal closed loop",
         hints=("eq. (10) with a force added at the plant input: the error changes by −S G0 F",
                "for every trial: BASE's force columns, then the candidate's, each filtered through S G0, with a minus",
                "loop.filter_process_sensitivity(F) filters every column of an (N, p) array")),
    Step("least squares over all trials", step_fit, "β and RSS equal to the checker's QR solution",
         "one machine has one set of coefficients for all its trials",
         hints=("stack the trials: one linear system for all of them",
                "min over β of Σ_i ‖ε_i − R_i β‖²; the RSS is that minimum",
                "numpy.concatenate of the residuals, numpy.vstack of the regressors, numpy.linalg.lstsq")),
    Step("which effect: your own test", step_decide,
         "the machine's hidden effect (and pitch within 5 %), found by your own fits",
         "compare each candidate with BASE alone in units of the noise floor",
         hints=("a candidate that explains nothing lowers the RSS by about q·σ²; a real effect by orders more",
                "for each candidate: (RSS_BASE − RSS_candidate)/σ²; for cogging and ripple scan the spatial frequency "
                "1/p over PITCH_RANGE in steps of about 1/(2·span of positions) and refine around the best; pick the "
                "largest drop per regressor, if far above q",
                "scipy.optimize.minimize_scalar(…, bounds=…, method='bounded') refines a scan; repeats share their "
                "regressors, so fitting each pair's mean (weighted by 2) is the same fit at half the cost")),
    Step("does it hold on withheld positions", step_withheld, "your withheld shrink equal to the checker's",
         "fit on half the start positions, judge on the others",
         hints=("in-sample fits flatter: judge on data the fit has not seen",
                "train on the 1st, 3rd, 5th distinct start position; G on the others for BASE and BASE + candidate; "
                "1 − √(max(G_cand, 0)/G_BASE)",
                "numpy.isin(positions, P[0::2]) selects the fitted trials; reuse residual_regressors and fit")),
    questions_step(QUESTIONS, "predictions: which effect the residuals show"),
]
