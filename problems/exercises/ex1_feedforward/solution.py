"""Exercise 1 — Feedforward by hand: acceleration and velocity feedforward for a mass–damper.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise1.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 1 exercise1.py        # checks every step: pass/fail, numbers, hints

The full text of the exercise is in exercise1.md (and in the notebook's first cell).
"""

# %%
import numpy as np
from scipy.optimize import minimize_scalar

from gpff_opt.plant import ClosedLoop, LinearTrial, mass_damper, pid_lowpass
from gpff_opt.reference import back_and_forth
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"       # your student id (`gpff exercise start 1 DIR --student-id ID` writes it)
TS = 1e-4                      # s: 10 kHz servo rate
M_TRUE, D_TRUE = 2.0, 10.0     # kg, N·s/m: the machine of main() — pretend you do not know them
BANDWIDTH_HZ = 100.0           # feedback bandwidth


def make_machine(m=M_TRUE, d=D_TRUE, noise_std=1e-8, seed=0):
    """A simulated machine: the mass–damper G = 1/(m δ² + d δ) under PID feedback, running a
    5 mm back-and-forth move. Returns (trial, loop): ``trial(f)`` runs one experiment with the
    feedforward force f (N,) or (N, 1) and returns a record with the measured error ``rec.e`` (N, 1)."""
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50.0, j_max=5e4, s_max=5e7, Ts=TS, dwell=0.02)
    loop = ClosedLoop(mass_damper(m, d, TS), pid_lowpass(BANDWIDTH_HZ, 2.0, TS))
    return LinearTrial(loop, ref.r, noise_std=noise_std, seed=seed), loop


# %% [markdown]
# ## Step 1 — the feedforward F(q⁻¹) = m̂·δ² + d̂·δ
#
# δ = (1 − q⁻¹)/Ts is the finite difference the plant model is built from (Section II-A). The
# machine stands still before k = 0, so r(k) = r(0) for k < 0.

# %%
def feedforward(r, Ts, m_hat, d_hat):
    """Feedforward force f = m̂·δ²r + d̂·δr of a mass–damper.

    Parameters
    ----------
    r : array_like, shape (N,)
        Reference position (m), at rest before k = 0 (r(k) = r(0) for k < 0).
    Ts : float
        Sampling time (s).
    m_hat : float
        Estimated mass m̂ (kg).
    d_hat : float
        Estimated damping d̂ (N·s/m).

    Returns
    -------
    ndarray, shape (N,)
        f (N).
    """
    # TODO(student): goal — the force the motion needs, f = F(q⁻¹) r with F = m̂·δ² + d̂·δ and
    # the backward difference δ = (1 − q⁻¹)/Ts of Section II-A (the one the plant is built from).
    # Before k = 0 the machine rests at r(0). In: r of shape (N,); out: f of shape (N,), in N.
    ### BEGIN SOLUTION
    r = np.asarray(r, dtype=float).reshape(-1)
    v = np.diff(r, prepend=r[0]) / Ts      # δr, zero at k = 0 (at rest before)
    a = np.diff(v, prepend=0.0) / Ts       # δ²r
    return m_hat * a + d_hat * v
    ### END SOLUTION


# %% [markdown]
# ## Step 2 — one trial on the machine
#
# A *trial* runs the reference once with a feedforward signal and measures the error e = r − y.

# %%
def error_2norm(trial, Ts, m_hat, d_hat):
    """Run one trial with the feedforward of :func:`feedforward` and return ‖e‖₂ (m).

    Parameters
    ----------
    trial : gpff_opt Trial
        ``trial.r`` is the reference, shape (N, 1); ``trial(f)`` with f of shape (N, 1) returns a
        record whose ``.e`` is the measured error, shape (N, 1).
    Ts, m_hat, d_hat : float

    Returns
    -------
    float
        ‖e‖₂ (m).
    """
    # TODO(student): goal — the size of the error of one experiment: apply the feedforward of
    # step 1 for this trial's reference, measure e (N, 1) and return ‖e‖₂ (a float, in m).
    ### BEGIN SOLUTION
    f = feedforward(trial.r[:, 0], Ts, m_hat, d_hat)
    rec = trial(f[:, None])
    return float(np.linalg.norm(rec.e))
    ### END SOLUTION


# %% [markdown]
# ## Step 3 — eq. (10): the error comes from the parameter mismatch only
#
# e = S r − S G0 f, and for the true plant r = G0·F r with F = m δ² + d δ. So
# e = S G0 (F − F̂) r: the error is the feedforward of the *mismatch* (m − m̂, d − d̂), filtered by
# the process sensitivity S G0.

# %%
def error_from_mismatch(loop, r, Ts, dm, dd):
    """Predict the error of a trial from the parameter mismatch, e = S·G0·(Δm·δ²r + Δd·δr).

    Parameters
    ----------
    loop : ClosedLoop
        The machine's feedback loop (its ``filter_process_sensitivity(x)`` filters x through S·G0).
    r : array_like, shape (N,)
        Reference (m), starting at 0.
    Ts : float
    dm, dd : float
        Mismatch Δm = m − m̂ (kg) and Δd = d − d̂ (N·s/m).

    Returns
    -------
    ndarray, shape (N,)
        Predicted error (m).
    """
    # TODO(student): goal — the error predicted from eq. (10) alone, without running a trial:
    # e = S·G0·(F − F̂) r, the feedforward of the mismatch (Δm, Δd) filtered by the process
    # sensitivity S·G0 of the loop. Out: shape (N,), in m.
    ### BEGIN SOLUTION
    return np.asarray(loop.filter_process_sensitivity(feedforward(r, Ts, dm, dd)), dtype=float).reshape(-1)
    ### END SOLUTION


# %% [markdown]
# ## Step 4 — tune by hand, one trial per try
#
# At the machine you see only ‖e‖₂ after each trial. Tune the mass first (acceleration
# feedforward, d̂ = 0), then the damping with m̂ fixed, and repeat once. Each evaluation costs one
# trial: the checker allows at most 200.

# %%
def tune_by_hand(trial, Ts, m_range=(0.5, 5.0), d_range=(0.0, 30.0)):
    """Estimate (m̂, d̂) from trials only, by two rounds of one-dimensional searches.

    Parameters
    ----------
    trial : gpff_opt Trial
    Ts : float
    m_range, d_range : (float, float)
        Search intervals (kg, N·s/m).

    Returns
    -------
    (float, float)
        m̂ (kg), d̂ (N·s/m).
    """
    # TODO(student): goal — (m̂, d̂) that minimise ‖e‖₂, seen only through trials (step 2), as an
    # engineer tunes at the machine: one parameter at a time within its range, mass first, then
    # repeat. Accuracy asked: m̂ within 0.5 %, d̂ within 5 %; at most 200 trials. Out: two floats.
    ### BEGIN SOLUTION
    m_hat, d_hat = 0.5 * sum(m_range), 0.0
    for _ in range(2):
        m_hat = minimize_scalar(lambda m: error_2norm(trial, Ts, m, d_hat), bounds=m_range,
                                method="bounded", options={"xatol": 1e-5}).x
        d_hat = minimize_scalar(lambda d: error_2norm(trial, Ts, m_hat, d), bounds=d_range,
                                method="bounded", options={"xatol": 1e-4}).x
    return float(m_hat), float(d_hat)
    ### END SOLUTION


# %% [markdown]
# ## Step 5 — predict, then run (graded)
#
# Answer before you run `main()`, then check your answers against its figures. Numbers are scored
# within 5 %, choices are a letter.
#
# * `"linearity"` — with d̂ = d, how many times larger is ‖e‖₂ for m̂ = m − 0.2 kg than for
#   m̂ = m − 0.1 kg? (a number)
# * `"mass_error_when"` — where in time does a wrong m̂ show up in the error?
#   (a) while the machine accelerates or decelerates, (b) mostly at constant velocity, (c) only at
#   rest after the move.
# * `"damping_error_when"` — and a wrong d̂? (a) only while it accelerates, (b) wherever it moves,
#   largest at constant velocity, (c) only at rest after the move.
# * `"why_damping_is_harder"` — why is d̂ found less accurately than m̂? (a) the damping force
#   d·v is a few N while m·a is ~100 N for this move, so ‖e‖₂ is flat in d̂; (b) the damping is
#   nonlinear; (c) the trial budget is too small for two parameters.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your predictions (a number or a letter per key).
    ### BEGIN SOLUTION
    return {"linearity": 2.0, "mass_error_when": "a", "damping_error_when": "b", "why_damping_is_harder": "a"}
    ### END SOLUTION


# %% [markdown]
# ## Run it: watch the error shrink as m̂ and d̂ approach the truth

# %%
def main():
    import matplotlib.pyplot as plt

    trial, loop = make_machine()
    r = trial.r[:, 0]
    t = np.arange(r.size) * TS * 1e3
    settings = [("no feedforward", 0.0, 0.0), ("mass only, m̂ = 2.4 kg", 2.4, 0.0),
                ("m̂ = 2.4 kg, d̂ = 7 N·s/m", 2.4, 7.0)]
    m_hat, d_hat = tune_by_hand(trial, TS)
    settings.append((f"tuned: m̂ = {m_hat:.4f} kg, d̂ = {d_hat:.3f} N·s/m", m_hat, d_hat))

    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, m, d in settings:
        e = trial(feedforward(r, TS, m, d)[:, None]).e[:, 0]
        print(f"{label:45s} ‖e‖₂ = {np.linalg.norm(e):.3e} m")
        ax.plot(t, e * 1e6, label=label)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("error e [µm]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    finish_figure(fig, "ex1_error_time")

    ms = np.linspace(1.0, 3.0, 41)
    ds = np.linspace(0.0, 20.0, 41)
    E = np.array([[error_2norm(trial, TS, m, d) for m in ms] for d in ds])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for d in (0.0, 5.0, 10.0):
        ax[0].semilogy(ms, [error_2norm(trial, TS, m, d) for m in ms], label=f"d̂ = {d:g} N·s/m")
    ax[0].axvline(M_TRUE, color="k", ls="--", lw=1)
    ax[0].set_xlabel("m̂ [kg]")
    ax[0].set_ylabel("‖e‖₂ [m]")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3, which="both")
    cs = ax[1].contourf(ms, ds, np.log10(E), levels=20)
    fig.colorbar(cs, ax=ax[1], label="log10 ‖e‖₂ [m]")
    ax[1].plot(M_TRUE, D_TRUE, "w*", ms=12, label="truth")
    ax[1].plot(m_hat, d_hat, "r+", ms=12, label="tuned by hand")
    ax[1].set_xlabel("m̂ [kg]")
    ax[1].set_ylabel("d̂ [N·s/m]")
    ax[1].legend(fontsize=8)
    finish_figure(fig, "ex1_error_landscape")
    show_figures()


# %%
if __name__ == "__main__":
    main()
