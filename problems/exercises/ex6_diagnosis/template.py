"""Exercise 6 — Sim-to-real diagnosis: given measured data from a machine with an effect you are
not told, find where the gap lies, which effect causes it (your own regressors, least squares and a
test against the noise floor), and whether it holds on start positions the fit has not seen.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise6.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 6 exercise6.py        # checks every step: pass/fail, numbers, hints

Your measured data are measured6.npz and nominal6.json next to this file (written by
``gpff exercise start 6 DIR --student-id YOUR_ID``). The full text is in exercise6.md.
"""

# %%
import os
from pathlib import Path

import numpy as np

from gpff_opt.diagnosis import load_model
from gpff_opt.io import load_trials
from gpff_opt.reference import finite_difference
from gpff_opt.problems.exercises.ex6_diagnosis.machine import (BASE, CANDIDATES, DATA_FILE, MODEL_FILE, PITCH_RANGE, V_EPS,
                                                      X_REF, nominal_loop, puzzle, write_data)
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"   # `gpff exercise start 6 DIR --student-id ID` writes your id here


def load_data(directory=None):
    """The nominal model (MachineModel) and the measured trials (list of TrialRecord) of your machine.

    The files are read from ``directory`` (default: the folder of this file, or the notebook's
    folder); if they are missing they are generated for ``STUDENT_ID``."""
    if directory is None:
        directory = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
        if (Path(directory) / "machine.py").exists():  # run from inside the package
            directory = Path.cwd()
    d = Path(directory)
    if not (d / DATA_FILE).exists() or not (d / MODEL_FILE).exists():
        write_data(d, STUDENT_ID, os.environ.get("GPFF_EXERCISE_SECRET", ""))
    return load_model(d / MODEL_FILE), list(load_trials(d / DATA_FILE).records)


# %% [markdown]
# ## Step 1 — the residual: measured minus simulated
#
# Run the nominal model ("sim") with each trial's reference, feedforward and start position, and
# subtract its error from the measured one ("real"). An unmodelled force F at the plant input
# shows up as ε ≈ S·G0·F/k — eq. (10) with the force added to the input.

# %%
def residuals(model, trials):
    """ε = e_measured − e_model of every trial (one axis).

    Parameters
    ----------
    model : MachineModel
        ``model.trial(r, position)`` is a noise-free simulator; ``sim.at(position, r)(f)`` runs one
        trial (build the simulator once and move it with ``.at``: it compiles once).
    trials : list of TrialRecord
        ``rec.r``, ``rec.f``, ``rec.e`` of shape (N, 1), ``rec.position`` of shape (1,).

    Returns
    -------
    list of ndarray, shape (N,) each (m)
    """
    # TODO(student): goal — the residual ε = e_measured − e_model of every trial: the nominal model
    # run with the trial's own reference, feedforward and start position ("sim" against "real").
    # In: the model, the trials. Out: one array of shape (N,) per trial (m).
    raise NotImplementedError('goal — the residual ε = e_measured − e_model of every trial: the nominal model run with the trial\'s own reference, feedforward and start position ("sim" against "real"). In: the model, the trials. Out: one array of shape (N,) per trial (m).')


# %% [markdown]
# ## Step 2 — the noise floor, from repeats
#
# Every experiment (start position, reference, feedforward) was run twice. Repeats differ by noise
# only, so their deviations from their mean measure the noise — no model needed.

# %%
def noise_floor(trials, eps):
    """Standard deviation σ (m) of the measurement noise in the residual, from repeated trials.

    Group the trials with the same start position, reference and feedforward; within a group of k
    trials take the deviations from the group mean times √(k/(k−1)); σ is their RMS.

    Returns
    -------
    float
    """
    # TODO(student): goal — σ from the repeats alone: trials of the same experiment (start position,
    # reference, feedforward) differ only by noise; the deviations from their mean, corrected for
    # the mean's own share of the noise, have the noise's standard deviation. Out: σ (m), a float.
    raise NotImplementedError("goal — σ from the repeats alone: trials of the same experiment (start position, reference, feedforward) differ only by noise; the deviations from their mean, corrected for the mean's own share of the noise, have the noise's standard deviation. Out: σ (m), a float.")


# %% [markdown]
# ## Step 3 — where the gap lies: over the start positions
#
# The gap is the residual *above* the noise floor: gap RMS = √(max(mean ε² − σ², 0)). A gap that
# changes with the start position points at a position-dependent effect (ripple, cogging, a cable
# slab, a position-dependent mass); one that does not, at friction, a delay or a resonance.

# %%
def gap_by_position(trials, eps, sigma):
    """Gap RMS at every distinct start position.

    Returns
    -------
    positions : ndarray, shape (n_pos,)
        The distinct start positions (m), ascending.
    gap_rms : ndarray, shape (n_pos,)
        √(max(mean ε² − σ², 0)) over all samples of the trials at that position (m).
    """
    # TODO(student): goal — the gap RMS above the noise floor, √(max(mean ε² − σ², 0)), at every
    # distinct start position (ascending), the mean over all samples of its trials.
    raise NotImplementedError('goal — the gap RMS above the noise floor, √(max(mean ε² − σ², 0)), at every distinct start position (ascending), the mean over all samples of its trials.')


# %% [markdown]
# ## Step 4 — candidate effects as forces
#
# An unmodelled effect is a force F(t) at the plant input. Each candidate writes it as a few known
# signals (the *force regressors*) times unknown coefficients: F = φ(t)·β. The candidates of this
# exercise are in `CANDIDATES` (print it); `BASE` ("mass_damping": δ²r and δr) is a mass and a
# damping error, which every real machine has and every fit includes. x = ρ + r is the position,
# ρ the start position, δ the backward difference at rest before k = 0, u the control input.

# %%
def force_regressors(rec, candidate, Ts, pitch=None):
    """The force regressors φ of one candidate on one trial.

    Parameters
    ----------
    rec : TrialRecord
        ``rec.r``, ``rec.u`` of shape (N, 1), ``rec.position`` of shape (1,).
    candidate : str
        ``BASE`` or a key of ``CANDIDATES``.
    Ts : float
        Sampling time (s).
    pitch : float, optional
        Period in position (m) of "cogging" and "ripple".

    Returns
    -------
    ndarray, shape (N, q)
        q = 2 for BASE, cogging, ripple, position_mass, spring; 1 for friction, snap, delay.
    """
    # TODO(student): goal — the columns of CANDIDATES[candidate] (and of BASE) evaluated on this
    # trial, with x = ρ + r, δ the backward difference at rest before the trial, x̄ = X_REF and the
    # friction's velocity scale V_EPS. Out: shape (N, q), one column per regressor.
    raise NotImplementedError("goal — the columns of CANDIDATES[candidate] (and of BASE) evaluated on this trial, with x = ρ + r, δ the backward difference at rest before the trial, x̄ = X_REF and the friction's velocity scale V_EPS. Out: shape (N, q), one column per regressor.")


# %% [markdown]
# ## Step 5 — what a force does to the residual (eq. (10))
#
# A small force F at the plant input changes the tracking error by −S·G0·F (eq. (10) with F added
# to the feedforward's force). So the residual of a machine with the effect is, to first order, a
# linear combination of the *residual regressors* −S G0 φ — one filtered column per force column.
# `nominal_loop(model)` is the nominal model's linear closed loop.

# %%
def residual_regressors(loop, trials, candidate, pitch=None):
    """The residual regressors of BASE and one candidate on every trial.

    Parameters
    ----------
    loop : ClosedLoop
        The nominal model's linear closed loop, ``nominal_loop(model)`` (build it once: it costs
        ~10 ms; ``loop.filter_process_sensitivity(x)`` filters every column of x through S G0).
    trials : list of TrialRecord
        ``rec.Ts`` is the sampling time (s).
    candidate : str or None
        A key of ``CANDIDATES``; None for BASE alone.
    pitch : float, optional

    Returns
    -------
    list of ndarray, shape (N, 2 + q) each
        BASE's two columns first, then the candidate's (m per unit coefficient).
    """
    # TODO(student): goal — for every trial, the change of the tracking error each force regressor
    # would cause on the nominal closed loop (eq. (10): a force at the plant input acts through the
    # process sensitivity, with the sign of an error), BASE's columns first.
    raise NotImplementedError("goal — for every trial, the change of the tracking error each force regressor would cause on the nominal closed loop (eq. (10): a force at the plant input acts through the process sensitivity, with the sign of an error), BASE's columns first.")


# %% [markdown]
# ## Step 6 — least squares over all trials
#
# One machine, one set of coefficients: the residuals of all trials are fitted together,
# ε ≈ R β, by least squares.

# %%
def fit(eps, regs):
    """Least-squares coefficients and residual sum of squares over all trials together.

    Parameters
    ----------
    eps : list of ndarray, shape (N,) each
    regs : list of ndarray, shape (N, p) each

    Returns
    -------
    beta : ndarray, shape (p,)
    rss : float
        Σ over all trials and samples of (ε − R β)² (m²).
    """
    # TODO(student): goal — one β for all trials: minimise the sum over trials of ‖ε_i − R_i β‖²
    # (stack them); return β and the remaining sum of squares.
    raise NotImplementedError('goal — one β for all trials: minimise the sum over trials of ‖ε_i − R_i β‖² (stack them); return β and the remaining sum of squares.')


# %% [markdown]
# ## Step 7 — which effect: your own test against the noise floor
#
# For each candidate, fit BASE + candidate and compare with BASE alone. With the noise floor σ
# known, a candidate that explains nothing lowers the RSS by about q·σ² (χ² with q degrees of
# freedom); a real effect lowers it by far more. The periodic candidates need their pitch: scan the
# spatial frequency 1/p over `PITCH_RANGE` finely enough that the phase stays coherent over all
# start positions, then refine around the best.

# %%
def decide(model, trials, eps, sigma):
    """Your diagnosis: which candidate explains the gap.

    Returns
    -------
    dict
        ``"effect"``: the key of CANDIDATES you decide on (None if no candidate is significant),
        ``"pitch"``: its pitch (m) for cogging/ripple, else None,
        ``"chi2"``: dict candidate → (RSS_BASE − RSS_candidate)/σ² (each at its best pitch),
        ``"remaining"``: RSS of your choice / (n σ²), n the number of samples (1 at the floor).
    """
    # TODO(student): goal — for every candidate the drop of the RSS against BASE alone in units of
    # σ² (periodic ones at the pitch that fits best); the candidate with the largest drop per
    # regressor is the effect if that drop is far above what noise alone gives (q·σ² on average).
    raise NotImplementedError('goal — for every candidate the drop of the RSS against BASE alone in units of σ² (periodic ones at the pitch that fits best); the candidate with the largest drop per regressor is the effect if that drop is far above what noise alone gives (q·σ² on average).')


# %% [markdown]
# ## Step 8 — does it hold where the fit has not looked?
#
# A candidate with more columns always lowers the in-sample RSS a little. The test that counts is on
# withheld data: fit on the trials of every other start position, predict the residual of the rest.

# %%
def withheld_shrink(model, trials, eps, sigma, candidate, pitch=None):
    """How far the candidate shrinks the gap on withheld start positions.

    Fit BASE, and BASE + candidate, on the trials of the 1st, 3rd, 5th … distinct start position
    (ascending); on the trials of the others, G = Σ (ε − R β)² − n_w σ² for both fits (n_w their
    number of samples). Returns 1 − √(max(G_candidate, 0)/G_BASE): 0 for no help, 1 when the
    candidate's prediction reaches the noise floor.
    """
    # TODO(student): goal — split the start positions alternately into fitted and withheld; fit
    # BASE and BASE + candidate on the fitted trials; compare their remaining gaps above the noise
    # floor on the withheld trials as defined in the docstring.
    raise NotImplementedError('goal — split the start positions alternately into fitted and withheld; fit BASE and BASE + candidate on the fitted trials; compare their remaining gaps above the noise floor on the withheld trials as defined in the docstring.')


# %% [markdown]
# ## Predictions — before you fit anything
#
# `main()` first draws the residuals of three puzzle machines A, B, C (the same for everyone, each
# with one effect), with their mass and damping recalibrated (BASE fitted, so what is left is the
# effect), against time and the reference velocity, at two start positions and both speeds.
# Decide from the figures alone which candidate each one shows. Then answer the other questions.
#
# * `"puzzle_A"`, `"puzzle_B"`, `"puzzle_C"`: a key of `CANDIDATES` each;
# * `"aliased_gain"`: why can these data not tell a force-constant (amplifier gain) error from a
#   mass and damping error? (a) the feedforward makes u almost exactly m̂·δ²r + d̂·δr, so a gain
#   error k·u has BASE's regressors; (b) gain errors are too small to see; (c) the noise hides them;
# * `"chi2_useless"`: the expected (RSS_BASE − RSS_candidate)/σ² of a candidate with q = 2 columns
#   that explains nothing (a number);
# * `"why_withheld"`: why judge on withheld start positions? (a) an in-sample RSS never rises when
#   columns are added, so only unseen data tell a real effect from fitted noise; (b) the withheld
#   trials have less noise; (c) the fit is faster.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your answers (a candidate, letter or number per key).
    raise NotImplementedError('replace with your answers (a candidate, letter or number per key).')


# %% [markdown]
# ## Run it: the puzzles, then your machine

# %%
def _residual_figure(model, trials, title, name):
    """What is left of ε once mass and damping are recalibrated (BASE fitted), against time, for
    the first trial of two start positions at both speeds, with their reference velocities."""
    import matplotlib.pyplot as plt

    eps = residuals(model, trials)
    regs = residual_regressors(nominal_loop(model), trials, None)
    beta, _ = fit(eps, regs)
    left = [e - R @ beta for e, R in zip(eps, regs)]
    pos = np.array([rec.position[0] for rec in trials])
    P = np.unique(pos)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    t = np.arange(trials[0].n_samples) * model.Ts * 1e3
    for ax, p in zip(axes, (P[0], P[-1])):
        ax2 = ax.twinx()
        for k, i in enumerate(i for i in np.flatnonzero(pos == p) if trials[i].repeat == 0):
            v = finite_difference(trials[i].r[:, 0], 1, model.Ts)
            ax.plot(t, left[i] * 1e9, lw=0.9, color=f"C{k}", label=f"ε − BASE fit, peak speed {np.max(np.abs(v)):.2f} m/s")
            ax2.plot(t, v, ":", lw=0.8, color=f"C{k}")
        ax2.set_ylabel("reference velocity [m/s] (dotted)", fontsize=7)
        ax.set_title(f"start position ρ = {p * 1e3:.0f} mm", fontsize=9)
        ax.set_xlabel("time [ms]")
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("residual after recalibrating\nmass and damping [nm]")
    fig.suptitle(title, fontsize=10)
    finish_figure(fig, name)
    return eps


def main():
    import matplotlib.pyplot as plt

    for letter in ("A", "B", "C"):
        m, tr = puzzle(letter)
        _residual_figure(m, tr, f"puzzle machine {letter}: which candidate?", f"ex6_puzzle_{letter}")
    print("predictions:", predictions())

    model, trials = load_data()
    eps = _residual_figure(model, trials, "your machine: the residual of the nominal model", "ex6_residual_in_time")
    sigma = noise_floor(trials, eps)
    P, gaps = gap_by_position(trials, eps, sigma)
    print(f"{len(trials)} trials; noise floor σ = {sigma:.3g} m; gap RMS per start position [m]: "
          + ", ".join(f"{p * 1e3:.0f} mm: {g:.2e}" for p, g in zip(P, gaps)))
    d = decide(model, trials, eps, sigma)
    print("drop of the RSS against BASE, in σ²: " + ", ".join(f"{c} {v:.3g}" for c, v in d["chi2"].items()))
    print(f"your diagnosis: {d['effect']}" + (f" with pitch {d['pitch'] * 1e3:.2f} mm" if d["pitch"] else "")
          + f"; remaining RSS {d['remaining']:.3f} × the noise floor")
    if d["effect"] is not None:
        s = withheld_shrink(model, trials, eps, sigma, d["effect"], d["pitch"])
        print(f"on withheld start positions the gap shrinks by {100 * s:.1f} % (BASE alone → BASE + {d['effect']})")

    fig, ax = plt.subplots(figsize=(7, 3.4))
    names = list(d["chi2"])
    ax.bar(range(len(names)), [max(d["chi2"][c], 1e-1) for c in names], color="C0")
    ax.axhline(25.0, color="k", ls=":", lw=1, label="25 σ²: far above noise (q·σ² on average)")
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("RSS_BASE − RSS_candidate [σ²]")
    ax.set_title("which candidate explains the residual")
    ax.legend(fontsize=8)
    finish_figure(fig, "ex6_candidates")

    loop = nominal_loop(model)
    regs0 = residual_regressors(loop, trials, None)
    regs1 = residual_regressors(loop, trials, d["effect"], d["pitch"]) if d["effect"] else regs0
    b0, _ = fit(eps, regs0)
    b1, _ = fit(eps, regs1)
    _, g0 = gap_by_position(trials, [e - R @ b0 for e, R in zip(eps, regs0)], sigma)
    _, g1 = gap_by_position(trials, [e - R @ b1 for e, R in zip(eps, regs1)], sigma)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    w = 0.25 * float(np.min(np.diff(P))) * 1e3 if P.size > 1 else 1.0
    ax.bar(P * 1e3 - w, gaps, w, label="nominal model")
    ax.bar(P * 1e3, g0, w, label="BASE fitted (mass, damping)")
    ax.bar(P * 1e3 + w, g1, w, label=f"BASE + {d['effect']}")
    ax.axhline(sigma, color="k", ls=":", lw=1, label="noise floor σ")
    ax.set_yscale("log")
    ax.set_xlabel("start position ρ [mm]")
    ax.set_ylabel("gap RMS above the noise floor [m]")
    ax.set_title("where the gap lies, and what is left of it")
    ax.legend(fontsize=7)
    finish_figure(fig, "ex6_gap_by_position")
    show_figures()


# %%
if __name__ == "__main__":
    main()
