"""The framework of the paper's Fig. 3: learn θ by ILCBF at training positions P, fit one GP
per parameter on the learned θ(P), use θ(P*) anywhere.

>>> training = learn_at_positions(trial_at, problem_at, P, n_trials=20)       # doctest: +SKIP
>>> model = fit_position_dependent(training, basis, trials=(13, 20))           # doctest: +SKIP
>>> f = model.feedforward(reference, position=[0.01, -0.02])                   # doctest: +SKIP

Seams left for later work: ``positions`` may come from a sequential design (training positions
chosen by GP uncertainty); ``tuner_at`` may return any :class:`~gpff_opt.tuning.learning.Tuner`
(instrumental-variable tuning); the per-position loop is independent across positions, so an
executor (``map_fn``) can distribute it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ._validation import check_int
from .errors import InputError, InputTypeError
from .feedforward import PositionDependentFeedforward
from .gp.kernels import as_positions
from .plant.trial import Trial
from .progress import progress_iter
from .reference.basis import Basis, as_basis
from .tuning.ilcbf import ILCBFProblem
from .tuning.learning import ILCBF, Tuner, learn

logger = logging.getLogger(__name__)

__all__ = ["TrainingData", "learn_at_positions", "fit_position_dependent"]


@dataclass
class TrainingData:
    """ILCBF results at the training positions P (eq. (4)).

    Attributes
    ----------
    positions : ndarray, shape (l, n_pos)
    histories : list of LearningHistory, length l
    names : tuple of str
        Parameter names.
    seconds : dict
        Wall time of the trials and of the tuning updates, summed over positions.
    """

    positions: np.ndarray
    histories: list
    names: tuple
    seconds: dict = field(default_factory=dict)

    @property
    def n_positions(self) -> int:
        return self.positions.shape[0]

    def theta(self, trials: tuple[int, int]) -> np.ndarray:
        """θ used in trials ``first…last`` (1-based) at every position.

        Parameters
        ----------
        trials : (int, int)
            First and last trial number (1-based, inclusive).

        Returns
        -------
        ndarray, shape (l, n_rep, n_theta)
            n_rep = last − first + 1 parameter vectors per position, physical units.
        """
        return np.stack([h.theta_of_trials(*trials) for h in self.histories])

    def observations(self, trials: tuple[int, int] = (13, 20)) -> tuple[np.ndarray, np.ndarray]:
        """GP training data: every trial of the window is one observation at its position.

        Parameters
        ----------
        trials : (int, int)
            First and last trial number (1-based, inclusive; default the paper's 13–20).

        Returns
        -------
        X : ndarray, shape (l·n_rep, n_pos)
        Y : ndarray, shape (l·n_rep, n_theta)
        """
        th = self.theta(trials)
        n_rep = th.shape[1]
        X = np.repeat(self.positions, n_rep, axis=0)
        return X, th.reshape(-1, th.shape[2])

    def to_dict(self) -> dict:
        """JSON-compatible summary.

        Returns
        -------
        dict
            ``positions`` (m), parameter ``names``, every position's θ per trial and error
            2-norm per trial (m), and the ``seconds`` spent.
        """
        return {"positions": self.positions.tolist(), "names": list(self.names),
                "theta": [h.theta.tolist() for h in self.histories],
                "error_2norm": [h.error_2norm.tolist() for h in self.histories], "seconds": self.seconds}


def learn_at_positions(
    trial_at: Callable[[np.ndarray], Trial],
    tuner_at: Callable[[np.ndarray], Tuner] | ILCBFProblem,
    positions: Any,
    n_trials: int = 20,
    solver: Any = None,
    theta0: Any = None,
    progress: bool = False,
    map_fn: Callable | None = None,
    stream=None,
) -> TrainingData:
    """Run ILCBF (or another tuner) at every training position.

    Parameters
    ----------
    trial_at : callable
        ``trial_at(position) -> Trial`` running the machine from that start position.
    tuner_at : callable or ILCBFProblem
        ``tuner_at(position) -> Tuner``; an :class:`ILCBFProblem` is used at every position
        (the nominal model is position-independent, as in the paper).
    positions : array_like, shape (l,) or (l, n_pos), or a design
        The training positions P, or a sequential design (an object with
        ``sequence(learn_one, map_fn) -> (P, histories)``, e.g.
        :class:`gpff_opt.design.SequentialDesign`) that chooses them as it learns.
    n_trials : int
        Trials per position (the paper uses 20).
    solver, theta0 :
        Passed to :class:`ILCBF` when ``tuner_at`` is a problem.
    progress : bool
        One line per position.
    map_fn : callable, executor or Dask client, optional
        How the positions are distributed (default: the builtin ``map``, serial): a callable
        like ``map``, any executor with ``map``/``submit`` (``concurrent.futures``), or a
        ``distributed.Client`` (one task per position on its workers); see
        :func:`gpff_opt.sweep.as_mapper`. A sequential design distributes each batch the same
        way. The result equals the serial one bit for bit when ``trial_at(position)`` depends on
        the position alone (its own noise generator per position, not one shared generator
        that a serial loop consumes in order).
    stream : file-like, optional
        Where the progress lines go; by default they are logged at INFO on the
        ``gpff_opt.framework`` logger.

    Returns
    -------
    TrainingData
        The training positions P, shape (l, n_pos), and the learning history of each.
    """
    design = positions if callable(getattr(positions, "sequence", None)) else None
    P: Any = None if design is not None else as_positions(positions, "positions")  # (l, n_pos), or from the design
    n_trials = check_int(n_trials, "n_trials", minimum=1)
    if isinstance(tuner_at, ILCBFProblem):
        problem = tuner_at

        def tuner_at(_pos, _p=problem):
            return ILCBF(_p, theta0=theta0, solver=solver)
    elif not callable(tuner_at):
        raise InputTypeError("tuner_at: expected an ILCBFProblem or a callable position -> Tuner")

    def one(pos):
        t0 = time.perf_counter()
        hist = learn(trial_at(pos), tuner_at(pos), n_trials)
        if progress:
            en = hist.error_2norm
            line = (f"ρ = {np.array2string(pos, precision=4)} m: ‖e‖₂ {en[0].max():.2e} → {en[-1].max():.2e} m "
                    f"in {n_trials} trials ({time.perf_counter() - t0:.2f} s)")
            if stream is None:
                logger.info(line)
            else:
                print("  " + line, file=stream, flush=True)
        return hist

    from .sweep.executor import as_mapper

    mapper = as_mapper(map_fn)  # checks map_fn before any trial runs
    if design is not None:
        P, histories = design.sequence(one, map_fn=mapper)
    else:
        items: Any = list(P) if map_fn is not None else progress_iter(list(P), desc="ILCBF", unit="position")
        histories = mapper(one, items)
    names = histories[0].names
    secs = {"trials": float(sum(h.seconds.get("trials", 0.0) for h in histories)),
            "updates": float(sum(h.seconds.get("updates", 0.0) for h in histories))}
    return TrainingData(positions=P, histories=histories, names=names, seconds=secs)


def fit_position_dependent(training: TrainingData, basis: Basis, trials: tuple[int, int] = (13, 20),
                           progress: bool = False, **kwargs: Any) -> PositionDependentFeedforward:
    """Fit one GP per parameter on trials ``trials`` of every training position (Section IV-B).

    Parameters
    ----------
    training : TrainingData
        The output of :func:`learn_at_positions`.
    basis : Basis
        Ψ(r) whose parameters were learned (the same names, in the same order).
    trials : (int, int)
        First and last trial (1-based, inclusive) whose θ are the GP's observations; the paper
        uses 13–20 of 20.
    progress : bool
        Log one INFO line per fitted GP.
    **kwargs
        Passed to :class:`~gpff_opt.feedforward.PositionDependentFeedforward` (kernel, mean,
        fitter, n_restarts, shared_kernel, …).

    Returns
    -------
    PositionDependentFeedforward
        Fitted: θ(ρ) ± 2σ anywhere and f = Ψ(r) θ(ρ).
    """
    if not isinstance(training, TrainingData):
        raise InputTypeError(f"training: expected the TrainingData of learn_at_positions, got {type(training).__name__}")
    trials = _check_trials(trials, min(h.theta.shape[0] for h in training.histories))  # θ of trials 1 … n
    basis = as_basis(basis)
    if tuple(basis.names) != tuple(training.names):
        raise InputError(f"basis: parameters {basis.names} differ from the training data's {training.names}")
    X, Y = training.observations(trials)
    return PositionDependentFeedforward(basis, **kwargs).fit(X, Y, progress=progress)


def _check_trials(trials: Any, n_trials: int) -> tuple[int, int]:
    """``trials``: a pair (first, last) of 1-based trial numbers with 1 <= first <= last <= n_trials."""
    if (not isinstance(trials, (tuple, list)) or len(trials) != 2
            or any(isinstance(t, bool) or not isinstance(t, (int, np.integer)) for t in trials)):
        raise InputTypeError(f"trials: expected a pair (first, last) of trial numbers, got {trials!r}")
    first, last = int(trials[0]), int(trials[1])
    if not 1 <= first <= last <= n_trials:
        raise InputError(f"trials: expected 1 <= first <= last <= {n_trials} (trials run per position), "
                         f"got ({first}, {last})")
    return first, last
