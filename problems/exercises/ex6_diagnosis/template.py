"""Exercise 6 — Sim-to-real diagnosis: given measured data from a machine with an effect you are
not told, find where the gap lies, which effect causes it, and how far it shrinks.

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

from gpff_opt.diagnosis import diagnose, load_model
from gpff_opt.io import load_trials
from gpff_opt.problems.exercises.ex6_diagnosis import machine as _machine
from gpff_opt.problems.exercises.ex6_diagnosis.machine import DATA_FILE, MODEL_FILE, write_data
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"   # `gpff exercise start 6 DIR --student-id ID` writes your id here


def load_data(directory=None):
    """The nominal model (MachineModel) and the measured trials (list of TrialRecord) of your machine.

    The files are read from ``directory`` (default: the folder of this file, or the notebook's
    folder); if they are missing they are generated for ``STUDENT_ID``."""
    if directory is None:
        directory = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
        if Path(directory) == Path(_machine.__file__).resolve().parent:  # run from inside the package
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
    # TODO(student): sim = model.trial(trials[0].r, trials[0].position); for each record:
    # e_model = sim.at(rec.position, rec.r)(rec.f).e[:, 0]; append rec.e[:, 0] − e_model.
    raise NotImplementedError('sim = model.trial(trials[0].r, trials[0].position); for each record: e_model = sim.at(rec.position, rec.r)(rec.f).e[:, 0]; append rec.e[:, 0] − e_model.')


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
    # TODO(student): group residuals by (rec.position.tobytes(), rec.r.tobytes(), rec.f.tobytes());
    # for each group with k ≥ 2 stack them (k, N), subtract the mean over k, multiply by
    # sqrt(k/(k−1)); return the RMS of all deviations.
    raise NotImplementedError('group residuals by (rec.position.tobytes(), rec.r.tobytes(), rec.f.tobytes()); for each group with k ≥ 2 stack them (k, N), subtract the mean over k, multiply by sqrt(k/(k−1)); return the RMS of all deviations.')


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
    # TODO(student): positions = sorted unique rec.position[0]; for each, the mean of ε² over the
    # samples of its trials, minus σ², clipped at 0, square root.
    raise NotImplementedError('positions = sorted unique rec.position[0]; for each, the mean of ε² over the samples of its trials, minus σ², clipped at 0, square root.')


# %% [markdown]
# ## Step 4 — which effect: the diagnosis
#
# `gpff_opt.diagnosis.diagnose(model, trials)` recalibrates mass and damping, then selects effects
# from a library of candidates (ripple, cogging, friction, delay, resonance, …), each scored on
# withheld start positions and tested against the noise floor.

# %%
def identify(model, trials):
    """Diagnose the gap.

    Returns
    -------
    dict
        ``"effect"``: name of the first effect the diagnosis accepted (None if none),
        ``"parameters"``: its physical parameters (dict), ``"model"``: the model with the effects
        added (MachineModel), ``"verdict"``: the diagnosis verdict, ``"diagnosis"``: the Diagnosis.
    """
    # TODO(student): d = diagnose(model, trials); take d.effects[0] (a dict with "name" and
    # "parameters") if there is one; return the dict described above with model=d.model.
    raise NotImplementedError('d = diagnose(model, trials); take d.effects[0] (a dict with "name" and "parameters") if there is one; return the dict described above with model=d.model.')


# %% [markdown]
# ## Step 5 — how far the gap shrinks
#
# With G = Σ ε² − n σ² (the residual energy above the noise floor, over all n samples), the
# shrink of a model against the nominal one is 1 − √(G_model / G_nominal): 0 for no improvement,
# 1 when the remainder is at the noise floor.

# %%
def shrink(nominal, model, trials, sigma):
    """1 − √(max(G_model, 0)/G_nominal) on these trials (in-sample).

    Returns
    -------
    float
    """
    # TODO(student): residuals() of both models; G = Σ_trials Σ_k ε² − n·σ² with n the total number
    # of samples; return 1 − sqrt(max(G_model, 0) / G_nominal).
    raise NotImplementedError('residuals() of both models; G = Σ_trials Σ_k ε² − n·σ² with n the total number of samples; return 1 − sqrt(max(G_model, 0) / G_nominal).')


# %% [markdown]
# ## Run it: the gap, where it is, what it is, the ladder

# %%
def main():
    import matplotlib.pyplot as plt

    model, trials = load_data()
    eps = residuals(model, trials)
    sigma = noise_floor(trials, eps)
    P, gaps = gap_by_position(trials, eps, sigma)
    print(f"{len(trials)} trials; noise floor σ = {sigma:.3g} m; gap RMS per start position [m]: "
          + ", ".join(f"{p * 1e3:.0f} mm: {g:.2e}" for p, g in zip(P, gaps)))
    res = identify(model, trials)
    print(f"diagnosis: {res['diagnosis'].verdict_text}")
    print(f"effect: {res['effect']}, parameters: "
          + ", ".join(f"{k} = {v:.4g}" for k, v in res["parameters"].items() if isinstance(v, float)))
    s = shrink(model, res["model"], trials, sigma)
    print(f"the gap shrinks by {100 * s:.1f} % (in-sample) with the effect added; on withheld positions "
          f"{100 * (res['diagnosis'].ladder.shrink or 0):.1f} %")

    # where in the motion: two trials' residuals against the reference velocity
    fig, ax = plt.subplots(figsize=(8, 3.4))
    t = np.arange(trials[0].n_samples) * trials[0].Ts * 1e3
    for i in (0, len(trials) // 2):
        ax.plot(t, eps[i] * 1e9, lw=1, label=f"ε, start {trials[i].position[0] * 1e3:.0f} mm")
    ax.axhspan(-2e9 * sigma, 2e9 * sigma, color="k", alpha=0.1, label="±2σ noise floor")
    ax2 = ax.twinx()
    ax2.plot(t, np.diff(trials[0].r[:, 0], prepend=trials[0].r[0, 0]) / trials[0].Ts, "k:", lw=0.8)
    ax2.set_ylabel("reference velocity [m/s] (dotted)")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("residual ε [nm]")
    ax.legend(fontsize=7, loc="upper right")
    finish_figure(fig, "ex6_residual_in_time")

    eps1 = residuals(res["model"], trials)
    _, gaps1 = gap_by_position(trials, eps1, sigma)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    w = 0.35 * float(np.min(np.diff(P))) * 1e3 if P.size > 1 else 1.0
    ax.bar(P * 1e3 - w / 2, gaps, w, label="nominal model")
    ax.bar(P * 1e3 + w / 2, gaps1, w, label=f"with {res['effect']}")
    ax.axhline(sigma, color="k", ls=":", lw=1, label="noise floor σ")
    ax.set_xlabel("start position [mm]")
    ax.set_ylabel("gap RMS [m]")
    ax.legend(fontsize=8)
    ax.set_title("where the gap lies")
    finish_figure(fig, "ex6_gap_by_position")

    rungs = res["diagnosis"].ladder.rungs
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.bar(range(len(rungs)), [max(r.gap_rms[0], 1e-3 * sigma) for r in rungs], color="C2")
    ax.axhline(sigma, color="k", ls=":", lw=1, label="noise floor σ")
    ax.set_xticks(range(len(rungs)), [r.label.replace(" ", "\n", 1) for r in rungs], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("gap RMS above the noise floor,\nwithheld positions [m]")
    ax.set_title("the gap ladder: nominal → recalibrated → + effect")
    ax.legend(fontsize=8)
    finish_figure(fig, "ex6_gap_ladder")
    show_figures()


# %%
if __name__ == "__main__":
    main()
