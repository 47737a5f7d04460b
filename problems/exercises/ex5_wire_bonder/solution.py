"""Exercise 5 — Position-dependent feedforward on the wire bonder: centre vs GP vs local ILCBF, and
where to put the training positions given the magnet pitch.

Complete every ``# TODO(student)`` below (each one raises NotImplementedError until you do), then

    python exercise5.py                       # runs main(): prints numbers, figures in ./figures
    gpff exercise check 5 exercise5.py        # checks every step: pass/fail, numbers, hints

The full text of the exercise is in exercise5.md (and in the notebook's first cell).
"""

# %%
import numpy as np

from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.framework import learn_at_positions
from gpff_opt.gp import ConstantKernel, SquaredExponential
from gpff_opt.tuning import ILCBF, ILCBFProblem, filter_basis, learn
from gpff_opt.problems import wire_bonder as wb
from gpff_opt.problems.exercises.helpers import finish_figure, show_figures

STUDENT_ID = "anonymous"       # your student id (`gpff exercise start 5 DIR --student-id ID` writes it)
MM = 1e-3
PITCH = 24 * MM                  # magnet pitch of y1's linear motor (from the datasheet)
LO, HI = -30 * MM, 30 * MM       # operating range of ρ1 (ρ2 = 0 throughout this exercise)
N_TRIALS, WINDOW = 14, (8, 14)   # ILCBF trials per position; θ of trials 8–14 are the GP data


def setup(cfg=None, seed=0):
    """The simulated wire bonder (two axes, y1 with force-constant ripple of period PITCH), the ILCBF
    problem of eq. (13)–(14) with the position-independent nominal model, and θ0 = nominal θ.

    Returns (machine, problem, theta0, cfg); ``machine.at([ρ1, ρ2])`` runs trials from that start."""
    cfg = cfg or wb.WireBonderConfig()
    machine = wb.build_machine(cfg, seed=seed)
    psi = wb.basis().evaluate(wb.reference(cfg))
    problem = ILCBFProblem(psi, filter_basis(wb.nominal_loop(cfg), psi))
    m1, d1, m2, d2 = cfg.nominal
    theta0 = np.array([d1, m1, d2, m2, 0.0])   # θ = [θ1 … θ5] of eq. (14): [d̂1, m̂1, d̂2, m̂2, F̂c2]
    return machine, problem, theta0, cfg


# %% [markdown]
# ## Step 1 — where to put the training positions
#
# θ2 (the mass of y1, divided by the force constant) varies with the magnet pitch τ. Positions one
# pitch apart see the same ripple: sampled at the pitch, the GP sees a constant. Choose positions
# over [lo, hi] that resolve the ripple — each position costs a full ILCBF run on the machine.

# %%
def training_positions(pitch, lo, hi):
    """Training positions along ρ1 for a ripple of period ``pitch``.

    Parameters
    ----------
    pitch : float
        Magnet pitch τ (m).
    lo, hi : float
        Operating range of ρ1 (m).

    Returns
    -------
    ndarray, shape (l,)
        Positions (m) in [lo, hi], ascending.
    """
    # TODO(student): goal — training positions that let a GP see the force-constant ripple of one
    # magnet pitch (Section IV-B): evenly spaced, both ends of [lo, hi] included, at least four per
    # pitch and at most six (each costs a full ILCBF run). Out: positions (m), shape (n,).
    ### BEGIN SOLUTION
    n = int(np.ceil((hi - lo) / (pitch / 4) - 1e-9)) + 1
    return np.linspace(lo, hi, n)
    ### END SOLUTION


# %% [markdown]
# ## Step 2 — ILCBF at the training positions (Fig. 3, first block)
#
# `gpff_opt.framework.learn_at_positions(trial_at, problem, positions, n_trials, theta0=…)` runs
# ILCBF at each position; `.observations(window)` returns the GP training data, one row per trial.

# %%
def learn_training_data(machine, problem, theta0, positions, n_trials=N_TRIALS, window=WINDOW):
    """θ learned by ILCBF at each training position ρ1 (with ρ2 = 0).

    Parameters
    ----------
    machine : TrialSimulator
        ``machine.at([ρ1, ρ2])`` is the machine started at that position.
    problem : ILCBFProblem
    theta0 : ndarray, shape (5,)
        θ of the first trial at every position.
    positions : ndarray, shape (l,)
        ρ1 of the training positions (m).
    n_trials : int
    window : (int, int)
        Trials (1-based, inclusive) whose θ become observations.

    Returns
    -------
    X : ndarray, shape (l·n_window, 1)
        ρ1 of every observation.
    Y : ndarray, shape (l·n_window, 5)
        θ of every observation.
    """
    # TODO(student): goal — the GP training data of Section IV: ILCBF at every training position
    # (ρ1 = p, ρ2 = 0) with gpff_opt's framework, from theta0, for n_trials; the observations of the
    # trial window. Out: X of shape (n_obs, 1) and Y of shape (n_obs, n_theta).
    ### BEGIN SOLUTION
    training = learn_at_positions(lambda p: machine.at([p[0], 0.0]), problem, np.asarray(positions, float),
                                  n_trials=n_trials, theta0=theta0)
    return training.observations(window)
    ### END SOLUTION


# %% [markdown]
# ## Step 3 — one GP per parameter over ρ1 (Fig. 3, second block)
#
# `PositionDependentFeedforward(basis, kernel=…, mean="constant")` fits one GP per parameter of
# eq. (14). The length scale must be able to follow the ripple: bound it below by a fraction of the
# pitch, not by the whole range.

# %%
def fit_feedforward(X, Y, pitch):
    """Fit θ(ρ1) with one squared-exponential GP per parameter.

    Parameters
    ----------
    X : ndarray, shape (n_obs, 1)
    Y : ndarray, shape (n_obs, 5)
    pitch : float
        Magnet pitch (m), to set the length-scale initial value and bounds.

    Returns
    -------
    PositionDependentFeedforward
        Fitted; ``model.theta([ρ1])`` is θ̄ at ρ1, ``model.predict(P)`` mean and σ at positions P (m, 1).
    """
    # TODO(student): goal — eqs. (13)–(14): one GP per feedforward parameter over ρ1 (the library's
    # position-dependent feedforward of the wire bonder's basis), with a squared-exponential kernel
    # whose length scale can follow the ripple of this pitch, and a constant prior mean. Out: the
    # fitted model.
    ### BEGIN SOLUTION
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * SquaredExponential(pitch / 3, (pitch / 8, 1.0))
    return PositionDependentFeedforward(wb.basis(), kernel=kernel, mean="constant", n_restarts=3).fit(X, Y)
    ### END SOLUTION


# %% [markdown]
# ## Step 4 — centre vs GP vs local ILCBF at test positions (Fig. 9)
#
# M1: θ learned at the centre, used everywhere. M2: θ̄(ρ) of the GP. M3: ILCBF run at the test
# position itself — the reference the other two are measured against.

# %%
def compare_methods(machine, problem, theta0, model, theta_centre, test_positions, n_trials=N_TRIALS,
                    window=WINDOW, n_eval=2):
    """Error 2-norm per axis at each test position for the three methods.

    Parameters
    ----------
    machine, problem, theta0 : as in :func:`learn_training_data`
    model : PositionDependentFeedforward
    theta_centre : ndarray, shape (5,)
        θ learned at ρ1 = 0 (M1).
    test_positions : ndarray, shape (n_test,)
        ρ1 (m), with ρ2 = 0.
    n_trials, window : local ILCBF (M3): θ = mean of θ over the trials of ``window``.
    n_eval : int
        Evaluation trials per method and position; report the mean ‖e‖₂.

    Returns
    -------
    dict
        ``{"center": …, "gp": …, "local": …}``, each an array (n_test, 2) of ‖e‖₂ (m) for y1, y2.
    """
    # TODO(student): goal — Fig. 9: at each test position (ρ1, 0), the error 2-norm per axis of
    # M1 (the centre's θ), M2 (the GP's θ̄(ρ1)) and M3 (local ILCBF from theta0 for n_trials, θ the
    # mean over the trial window), each averaged over n_eval trials. Out: a dict of three arrays
    # of shape (n_test, 2) (m).
    ### BEGIN SOLUTION
    psi = problem.psi
    out = {"center": [], "gp": [], "local": []}
    for rho1 in np.asarray(test_positions, float):
        pos = [float(rho1), 0.0]
        hist = learn(machine.at(pos), ILCBF(problem, theta0=theta0), n_trials)
        thetas = {"center": theta_centre, "gp": model.theta([rho1]),
                  "local": hist.theta_of_trials(*window).mean(axis=0)}
        for name, th in thetas.items():
            sim = machine.at(pos)
            f = psi.force(th)
            out[name].append(np.mean([sim(f).error_2norm() for _ in range(n_eval)], axis=0))
    return {k: np.array(v) for k, v in out.items()}
    ### END SOLUTION


# %% [markdown]
# ## Step 5 — where is the centre feedforward good enough? (Section IV-C)
#
# The paper: test positions one magnet pitch from the centre perform alike with centre and GP
# feedforward. More precisely, the centre θ is optimal wherever θ̄2(ρ1) = θ̄2(0).

# %%
def centre_like_positions(model, lo, hi):
    """Positions ρ1 ≠ 0 in [lo, hi] where the GP's θ̄2 equals its value at the centre.

    Parameters
    ----------
    model : PositionDependentFeedforward (fitted over ρ1)
    lo, hi : float
        Range (m).

    Returns
    -------
    ndarray
        The zero crossings of θ̄2(ρ1) − θ̄2(0) (m), the centre itself excluded.
    """
    # TODO(student): goal — every ρ1 in [lo, hi] where the GP's θ̄2(ρ1) equals θ̄2(0) (θ2 is the
    # second parameter), to ~0.1 mm, the centre itself excluded. Out: positions (m), shape (k,).
    ### BEGIN SOLUTION
    grid = np.linspace(lo, hi, 1201)
    th2 = model.predict(grid[:, None], return_std=False)[:, 1]
    d = th2 - model.theta([0.0])[1]
    i = np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)
    cross = grid[i] - d[i] * (grid[i + 1] - grid[i]) / (d[i + 1] - d[i])
    return cross[np.abs(cross) > 1 * MM]
    ### END SOLUTION


# %% [markdown]
# ## Step 6 — predict, then run (graded)
#
# For the machine of `setup()` (magnet pitch 24 mm, ripple phase 0), before you run `main()`:
#
# * `"centre_like_tests"` — which of main()'s test positions −24, −5, 3, 15, 24, 29 mm behave like
#   the centre (its θ as good as the GP's there)? (a) −24 and 24 mm, one magnet pitch from the centre;
#   (b) −5 and 3 mm, the ones close to the centre; (c) all inside the training range; (d) none.
# * `"n_centre_like"` — how many centre-like positions (θ2(ρ1) = θ2(0)) lie in (−30, 30) mm, the centre
#   itself not counted? (a number)
# * `"one_per_pitch"` — with one training position per pitch, θ̄2 is (a) flat with a narrow ±2σ band:
#   every position sees the same phase, the GP is confidently wrong; (b) flat with a wide band;
#   (c) the ripple.
# * `"y2_alike"` — why do the y2 errors hardly differ between the three methods? (a) y2's error is
#   dominated by its 1 mm cogging, which no smooth θ(ρ1) can follow; (b) y2 has no feedforward;
#   (c) the GP of y2 is wrong.

# %%
def predictions():
    """Your answers: a dict with the keys above."""
    # TODO(student): replace with your predictions (a number or a letter per key).
    ### BEGIN SOLUTION
    return {"centre_like_tests": "a", "n_centre_like": 4, "one_per_pitch": "a", "y2_alike": "a"}
    ### END SOLUTION


# %% [markdown]
# ## Run it

# %%
def main():
    import matplotlib.pyplot as plt

    machine, problem, theta0, cfg = setup()
    P = training_positions(PITCH, LO, HI)
    P_bad = np.arange(LO + 6 * MM, HI, PITCH)          # one position per pitch
    print(f"training positions ({P.size}): {np.round(P / MM, 1).tolist()} mm")
    models = {}
    for label, pos in (("your design", P), ("one per pitch", P_bad)):
        X, Y = learn_training_data(machine, problem, theta0, pos)
        models[label] = (fit_feedforward(X, Y, PITCH), X, Y)
    model, X, Y = models["your design"]

    grid = np.linspace(LO, HI, 241)
    th_eff = np.array([wb.effective_theta([g, 0.0], cfg) for g in grid])
    cl = centre_like_positions(model, LO, HI)
    print(f"centre-like positions: {np.round(cl / MM, 2).tolist()} mm (magnet pitch {PITCH / MM:.0f} mm)")
    fig, ax = plt.subplots(figsize=(8, 4))
    for (label, (mod, Xs, Ys)), col in zip(models.items(), ("C0", "C3")):
        m, s = mod.predict(grid[:, None])
        ax.fill_between(grid / MM, m[:, 1] - 2 * s[:, 1], m[:, 1] + 2 * s[:, 1], color=col, alpha=0.2)
        ax.plot(grid / MM, m[:, 1], color=col, label=f"GP θ̄2 ± 2σ, {label}")
        ax.plot(Xs[:, 0] / MM, Ys[:, 1], "^", color=col, ms=3)
    ax.plot(grid / MM, th_eff[:, 1], "k--", lw=1, label="best θ2 of the true machine")
    for c in cl:
        ax.axvline(c / MM, color="C2", lw=0.8, ls=":")
    ax.set_xlabel("ρ1 [mm]")
    ax.set_ylabel("θ2 [kg]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title("θ2 over position (cf. Fig. 7); dotted: centre-like positions")
    finish_figure(fig, "ex5_theta2_over_position")

    centre = int(np.argmin(np.abs(X[:, 0])))
    theta_centre = Y[np.isclose(X[:, 0], X[centre, 0])].mean(axis=0)
    tests = np.array([-24.0, -5.0, 3.0, 15.0, 24.0, 29.0]) * MM
    res = compare_methods(machine, problem, theta0, model, theta_centre, tests)
    print("ρ1 [mm]   ‖e1‖₂ centre / GP / local [nm]")
    for i, t in enumerate(tests):
        print(f"{t / MM:6.1f}   {res['center'][i, 0] * 1e9:9.0f} {res['gp'][i, 0] * 1e9:9.0f} "
              f"{res['local'][i, 0] * 1e9:9.0f}")
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    idx = np.arange(tests.size)
    for a, ax in enumerate(axs):
        for k, (name, col) in enumerate((("center", "C3"), ("gp", "C0"), ("local", "C2"))):
            ax.bar(idx + (k - 1) * 0.27, res[name][:, a] * 1e9, 0.27, color=col, label=name)
        ax.set_ylabel(f"‖e{a + 1}‖₂ [nm]")
        ax.grid(alpha=0.3, axis="y")
    axs[0].legend(fontsize=8)
    axs[1].set_xticks(idx, [f"{t / MM:g} mm" for t in tests])
    axs[1].set_xlabel("test position ρ1 (29 mm: extrapolation)")
    fig.suptitle("Error 2-norm per test position (cf. Fig. 9)")
    finish_figure(fig, "ex5_error_per_position")
    show_figures()


# %%
if __name__ == "__main__":
    main()
