"""Sequential design of the training positions P: learn where the GPs are least certain.

The paper trains at a fixed grid (Fig. 6); the journal version (Poot et al., IEEE TCST 32(6),
2024) chooses the training positions from the GPs' uncertainty. :class:`SequentialDesign`
does this over a finite set of candidate positions (1-D or 2-D, any n_pos):

1. learn θ by ILCBF at the start positions;
2. fit one GP per parameter (hyperparameters refitted every round); a kernel hyperparameter
   that the refit puts on a bound of its search box is not determined by the data, and the
   criteria use the template's initial (prior) value for it instead (``at_bound``);
3. choose a batch of ``batch`` candidates greedily by a criterion of
   :mod:`gpff_opt.design.criteria` (mutual information, posterior variance, or the variance of
   the feedforward Ψ(r)θ(ρ) for the user's reference), with the hyperparameters fixed within
   the batch;
4. learn there, and repeat until the budget is spent or the predicted ±2σ of the feedforward
   2-norm is below ``tol`` at every candidate.

Every chosen position is recorded with the criterion value that chose it, its rank in the batch
and the next-best value (:attr:`SequentialDesign.choices`); every round with its hyperparameters
and predicted feedforward uncertainty (:attr:`SequentialDesign.steps`).

>>> design = SequentialDesign(candidates, model=PositionDependentFeedforward(B, kernel=k),
...                           criterion="mi", budget=12, basis_matrix=B.evaluate(ref))  # doctest: +SKIP
>>> training = learn_at_positions(machine.at, problem, design, n_trials=20)            # doctest: +SKIP
>>> design.model_.theta([0.01, 0.02]); design.choices[3].reason                         # doctest: +SKIP
"""

from __future__ import annotations

import copy
import logging
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .._validation import check_int, check_positive
from ..errors import InputError, InputTypeError, ShapeError
from ..gp.kernels import as_positions
from .criteria import CRITERIA, GreedyState, observation_covariance

__all__ = ["SequentialDesign", "Choice", "DesignStep"]

log = logging.getLogger(__name__)

#: criterion values within this relative distance of the best are ties (broken by candidate order)
_TIE_RTOL = 1e-9


@dataclass
class Choice:
    """Why one training position was chosen.

    Attributes
    ----------
    order : int
        1-based position in the training sequence (start positions first).
    step : int
        Design round (0: the start set).
    rank : int
        1-based rank within its batch (greedy order; the hyperparameters are fixed in a batch).
    index : int or None
        Row of ``candidates`` (None for a start position that is not a candidate).
    position : list of float
    criterion : str
        "start" for the start set.
    value : float or None
        The criterion's value at the choice (nat for MI, normalised variance, N² for the
        feedforward variance).
    runner_up : float or None
        The best value among the candidates not chosen at that moment.
    n_remaining : int
        Candidates left to choose from at that moment (including this one).
    reason : str
    """

    order: int
    step: int
    rank: int
    index: int | None
    position: list
    criterion: str
    value: float | None
    runner_up: float | None
    n_remaining: int
    reason: str

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DesignStep:
    """One design round: the model it used and the uncertainty it predicted.

    Attributes
    ----------
    step : int
    n_positions : int
        Training positions measured when the round started.
    fitted : bool
        False while the GPs use the prior hyperparameters (fewer than ``min_fit_positions``).
    hyperparameters : list of dict
        Per parameter (empty while not fitted).
    feedforward_2sigma : float or None
        max over candidates of 2·σ of ‖Ψ(r)θ(ρ)‖₂ (N); None without a basis matrix or fit.
    worst_position : list of float or None
        Where that maximum is.
    prior_hyperparameters : list of str
        Fitted kernel hyperparameters on a bound of their search box, for which the criteria of
        this round used the template's initial value (``at_bound="prior"``), e.g.
        ``"snap[0]: length_scale (fitted 0.045 on its bound; prior 0.15)"``.
    """

    step: int
    n_positions: int
    fitted: bool
    hyperparameters: list = field(default_factory=list)
    feedforward_2sigma: float | None = None
    worst_position: list | None = None
    prior_hyperparameters: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


class SequentialDesign:
    """Greedy sequential choice of training positions among candidates.

    Parameters
    ----------
    candidates : array_like, shape (n_cand,) or (n_cand, n_pos)
        Positions the machine may be trained at (m), without duplicates.
    model : PositionDependentFeedforward
        Unfitted template: basis, kernels (initial hyperparameters and bounds), mean, fitter;
        deep-copied and fitted on the data of every round.
    start : array_like, shape (n_start,) or (n_start, n_pos), optional
        First positions (need not be candidates). Default: the candidate nearest the centroid.
    criterion : {"mi", "variance", "feedforward"}
        See :mod:`gpff_opt.design.criteria`.
    budget : int, optional
        Total number of training positions, start included (≥ ``len(start)``).
    batch : int
        Positions chosen per round (greedily, hyperparameters fixed).
    tol : float, optional
        Stop when the predicted 2σ of the feedforward 2-norm ‖Ψ(r)θ(ρ)‖₂ (N) is ≤ ``tol`` at
        every candidate. Needs ``basis_matrix``. At least one of ``budget`` and ``tol``.
    basis_matrix : BasisMatrix, optional
        Ψ(r) over the user's reference (``basis.evaluate(reference)``); needed for
        ``criterion="feedforward"`` and ``tol``.
    trials : (int, int)
        Trials (1-based, inclusive) whose θ are the GP observations (the paper: 13–20).
    parameters : sequence of str or int, optional
        Parameters whose GPs count in the criterion (default all).
    min_fit_positions : int, optional
        Below this many positions the prior hyperparameters of ``model`` are used (a GP fit
        needs data); default 2·n_pos + 1.
    progress : bool
        One line per choice on stderr (also logged at INFO).
    at_bound : {"prior", "fitted"}
        What the criteria use for a kernel hyperparameter that a refit put on a bound of its
        search box. Such a value is not determined by the data (the likelihood still rises
        beyond the bound — with a few positions a length scale typically runs to its lower
        bound because nothing in the data fixes it), and a criterion computed with it places
        positions by the bound, not by the machine. ``"prior"`` (default): the template's
        initial value for that hyperparameter, the fitted values for the rest (the fitted
        model still predicts with its own); ``"fitted"``: the fitted values as they are. The
        noise variance is always the fitted one (its lower bound is a numerical floor: data
        there are nearly noise-free, which the criteria can use).

    Attributes
    ----------
    choices : list of Choice
    steps : list of DesignStep
    stop_reason : str
    model_ : PositionDependentFeedforward
        The model fitted on all positions (after :meth:`sequence`).
    """

    def __init__(self, candidates: Any, model: Any, start: Any = None, criterion: str = "mi",
                 budget: int | None = None, batch: int = 1, tol: float | None = None, basis_matrix: Any = None,
                 trials: tuple[int, int] = (13, 20), parameters: Sequence | None = None,
                 min_fit_positions: int | None = None, progress: bool = False, at_bound: str = "prior") -> None:
        from ..feedforward import PositionDependentFeedforward

        if candidates is not None and np.size(candidates) == 0:
            raise ShapeError("candidates: expected at least one candidate position, got an empty set")
        C = as_positions(candidates, "candidates")
        self.candidates = C
        self.n_pos = C.shape[1]
        _check_distinct(C, "candidates")
        if start is None:
            start = C[[int(np.argmin(np.linalg.norm(C - C.mean(axis=0), axis=1)))]]
        elif np.size(start) == 0:
            raise ShapeError("start: expected at least one start position, got an empty set")
        S = as_positions(start, "start")
        if S.shape[1] != self.n_pos:
            raise ShapeError(f"start: positions have {S.shape[1]} dimension(s), the candidates {self.n_pos}")
        if C.shape[1] != S.shape[1]:  # pragma: no cover - same check, other order
            raise ShapeError("candidates: dimension differs from start")
        _check_distinct(S, "start")
        self.start = S
        if not isinstance(model, PositionDependentFeedforward):
            raise InputTypeError(f"model: expected an unfitted PositionDependentFeedforward, got {type(model).__name__}")
        self.model = model
        if criterion not in CRITERIA:
            raise InputError(f"criterion: expected one of {CRITERIA}, got {criterion!r}")
        self.criterion = criterion
        if budget is None and tol is None:
            raise InputError("budget and tol: give a budget (number of positions), a tolerance, or both")
        if budget is not None:
            budget = check_int(budget, "budget", minimum=1)
            if budget < len(S):
                raise InputError(f"budget: {budget} positions is below the {len(S)} start positions")
        self.budget = budget
        self.batch = check_int(batch, "batch", minimum=1)
        self.tol = None if tol is None else check_positive(tol, "tol")
        if basis_matrix is not None and not hasattr(basis_matrix, "values"):
            raise InputTypeError("basis_matrix: expected a BasisMatrix (basis.evaluate(reference))")
        if basis_matrix is not None and basis_matrix.values.shape[1] != model.n_theta:
            raise ShapeError(f"basis_matrix: {basis_matrix.values.shape[1]} columns, the model has "
                             f"{model.n_theta} parameters")
        if (criterion == "feedforward" or tol is not None) and basis_matrix is None:
            raise InputError("basis_matrix: the feedforward criterion and the tolerance tol need Ψ(r) over the "
                             "reference (basis.evaluate(reference))")
        self.basis_matrix = basis_matrix
        # ‖Ψ_j‖²: squared 2-norm of basis column j over the reference (N² per unit θ_j²)
        self._psi_norm2 = None if basis_matrix is None else np.sum(np.asarray(basis_matrix.values) ** 2, axis=0)
        t = tuple(int(v) for v in trials)
        if len(t) != 2 or not 1 <= t[0] <= t[1]:
            raise InputError(f"trials: expected (first, last) with 1 <= first <= last, got {trials}")
        self.trials = t
        self.n_rep = t[1] - t[0] + 1
        self.parameters = self._parameter_indices(parameters)
        self.min_fit_positions = (2 * self.n_pos + 1 if min_fit_positions is None
                                  else check_int(min_fit_positions, "min_fit_positions", minimum=2))
        self.progress = bool(progress)
        if at_bound not in ("prior", "fitted"):
            raise InputError(f"at_bound: expected 'prior' or 'fitted', got {at_bound!r}")
        self.at_bound = at_bound
        self._prior_notes: list[str] = []
        # the pool: candidates, then start positions that are not candidates
        idx, extra = [], []
        for s in S:
            j = _find_row(C, s)
            if j is None:
                extra.append(s)
                idx.append(C.shape[0] + len(extra) - 1)
            else:
                idx.append(j)
        self.pool = np.vstack([C] + ([np.array(extra)] if extra else []))
        self._start_index = idx
        self.choices: list[Choice] = []
        self.steps: list[DesignStep] = []
        self.stop_reason = ""
        self.model_ = None

    def _parameter_indices(self, parameters) -> list[int]:
        names = list(self.model.names)
        if parameters is None:
            return list(range(len(names)))
        out = []
        for p in parameters:
            if isinstance(p, str):
                if p not in names:
                    raise InputError(f"parameters: unknown parameter {p!r}; the basis has {names}")
                out.append(names.index(p))
            else:
                i = check_int(p, "parameters[i]", minimum=0)
                if i >= len(names):
                    raise InputError(f"parameters: index {i} ≥ {len(names)} parameters")
                out.append(i)
        if not out:
            raise InputError("parameters: expected at least one parameter")
        return out

    # ------------------------------------------------------------------ the GPs' covariances
    def _criterion_kernel(self, model, p: int) -> tuple[Any, list[str]]:
        """The fitted kernel of parameter ``p`` with every hyperparameter on a bound of its search
        box replaced by the template's initial value (``at_bound="prior"``), and a note per
        replacement."""
        gp = model.gps[p]
        k = gp.kernel_
        fr = getattr(gp, "fit_result_", None)
        at = set(fr.at_bound) if (fr is not None and self.at_bound == "prior") else set()
        names = list(k.hyperparameter_names)
        hit = [j for j, nm in enumerate(names) if nm in at]
        if not hit:
            return k, []
        prior = self.model._kernel_for(p, self.pool)
        th, th0 = np.array(k.theta, float), np.array(prior.theta, float)
        if th0.shape != th.shape:  # pragma: no cover - the template and the fit share one kernel structure
            return k, []
        notes = []
        for j in hit:
            notes.append(f"{self.model.names[p]}: {names[j]} (fitted {np.exp(th[j]):.3g} on its bound; "
                         f"prior {np.exp(th0[j]):.3g})")
            th[j] = th0[j]
        return k.clone_with_theta(th), notes

    def _gp_terms(self, model) -> tuple[list, list, np.ndarray]:
        """Kernel, σ_n² and data scale s of each counted GP (fitted, or the template's prior)."""
        kernels, noises, scales = [], [], []
        self._prior_notes = []
        for p in self.parameters:
            if model is None:
                # before a fit: the template's initial hyperparameters, normalised units (s = 1)
                kernels.append(self.model._kernel_for(p, self.pool))
                noises.append(float(self.model.noise_variance))
                scales.append(1.0)
            else:
                gp = model.gps[p]
                k, notes = self._criterion_kernel(model, p)
                kernels.append(k)
                self._prior_notes += notes
                noises.append(float(gp.noise_variance_))
                scales.append(float(gp.y_scale_))
        return kernels, noises, np.asarray(scales)

    def state(self, model, selected: Sequence[int]) -> GreedyState:
        """The greedy state over the pool given the measured pool indices ``selected``."""
        kernels, noises, scales = self._gp_terms(model)
        Sig = [observation_covariance(k, self.pool, nz, self.n_rep) for k, nz in zip(kernels, noises)]
        w = None
        if self.criterion == "feedforward":
            w = self._psi_norm2[self.parameters] * scales**2  # type: ignore[index]  # __init__ requires basis_matrix for this criterion
        return GreedyState(Sig, [nz / self.n_rep for nz in noises], selected, self.criterion, w)

    def feedforward_std(self, model) -> np.ndarray:
        """Predicted σ of ‖Ψ(r)(θ(ρ) − θ̄(ρ))‖₂ at every candidate (N), over all parameters.

        The GPs are independent, so E‖Ψ(θ − θ̄)‖² = Σ_j ‖Ψ_j‖² Var θ_j(ρ) exactly (no cross terms).
        """
        if self._psi_norm2 is None:
            raise InputError("basis_matrix: needed for the feedforward uncertainty")
        _, sd = model.predict(self.candidates, return_std=True)
        return np.sqrt(sd**2 @ self._psi_norm2)

    # ------------------------------------------------------------------ one batch
    def propose(self, model, measured: Any, n: int | None = None, step: int = 0) -> list[Choice]:
        """Choose the next ``n`` (default ``batch``) candidates given the measured positions.

        Parameters
        ----------
        model : PositionDependentFeedforward or None
            Fitted on the measured positions (None: the template's prior hyperparameters).
        measured : array_like, shape (m, n_pos)
            Positions measured so far (candidates or not).
        n : int, optional
        step : int
            Round number written into the returned choices.

        Returns
        -------
        list of Choice
            In greedy order; never a measured position, never one twice.
        """
        M = as_positions(measured, "measured", n_pos=self.n_pos)
        selected = []
        for m in M:
            j = _find_row(self.pool, m)
            if j is None:  # a measured position outside the pool joins it
                self.pool = np.vstack([self.pool, m])
                j = self.pool.shape[0] - 1
            selected.append(j)
        n = self.batch if n is None else check_int(n, "n", minimum=1)
        st = self.state(model, selected)
        n_cand = self.candidates.shape[0]
        out = []
        for r in range(n):
            rem, val = st.scores()
            is_cand = rem < n_cand
            rem, val = rem[is_cand], val[is_cand]
            if rem.size == 0:
                break
            # ties (symmetric candidate sets give exactly equal values, up to round-off that
            # depends on the BLAS build and thread count) go to the lowest candidate index, so
            # the same seed gives the same design on every machine
            top = float(np.max(val))
            k = int(np.flatnonzero(val >= top - _TIE_RTOL * max(1.0, abs(top)))[0])  # rem is increasing
            best = int(rem[k])
            others = np.delete(val, k)
            runner = float(np.max(others)) if others.size else None
            v = float(val[k])
            unit = {"mi": "nat", "variance": "(normalised)", "feedforward": "N²"}[self.criterion]
            reason = (f"{self.criterion}: {v:.4g} {unit}, best of {rem.size} remaining candidates"
                      + (f" (next {runner:.4g})" if runner is not None else "")
                      + ("" if model is not None else "; prior hyperparameters (too few positions to fit)")
                      + ("; prior value for " + "; ".join(self._prior_notes) if self._prior_notes else ""))
            out.append(Choice(order=0, step=step, rank=r + 1, index=best, position=self.candidates[best].tolist(),
                              criterion=self.criterion, value=v, runner_up=runner, n_remaining=int(rem.size),
                              reason=reason))
            st.add(best)
        return out

    # ------------------------------------------------------------------ the loop
    def _fit(self, P: np.ndarray, histories: list):
        """Hyperparameters refitted on every position measured so far (a fresh copy of the template)."""
        X = np.repeat(P, self.n_rep, axis=0)
        Y = np.vstack([h.theta_of_trials(*self.trials) for h in histories])
        return copy.deepcopy(self.model).fit(X, Y)

    def sequence(self, learn_one: Callable[[np.ndarray], Any], map_fn: Any = None
                 ) -> tuple[np.ndarray, list]:
        """Run the design: ``learn_one(position) -> LearningHistory`` at every chosen position.

        ``map_fn`` distributes the start positions and each batch (None: serial; a map-like
        callable, an executor with ``map``/``submit`` or a Dask client, see
        :func:`gpff_opt.sweep.as_mapper`).

        Called by :func:`gpff_opt.framework.learn_at_positions` when its ``positions`` is a
        design. Returns the positions in the order measured and their histories.
        """
        from ..sweep.executor import as_mapper

        mapper = as_mapper(map_fn)  # a map-like callable, an executor with map/submit or a Dask client
        self.choices, self.steps, self.stop_reason = [], [], ""
        P = self.start.copy()
        for k, s in enumerate(P):
            j = self._start_index[k]
            self.choices.append(Choice(order=k + 1, step=0, rank=k + 1, index=j if j < len(self.candidates) else None,
                                       position=s.tolist(), criterion="start", value=None, runner_up=None,
                                       n_remaining=len(self.candidates), reason="start position (given)"))
        histories = list(mapper(learn_one, list(P)))
        model, step = None, 0
        while True:
            step += 1
            fitted = P.shape[0] >= self.min_fit_positions
            if fitted:
                model = self._fit(P, histories)
            rec = DesignStep(step=step, n_positions=int(P.shape[0]), fitted=fitted,
                             hyperparameters=model.hyperparameters() if fitted else [])  # type: ignore[union-attr]  # fitted: model was just set
            if fitted:
                rec.prior_hyperparameters = [n for p in self.parameters for n in self._criterion_kernel(model, p)[1]]
            if fitted and self.basis_matrix is not None:
                sd = self.feedforward_std(model)
                i = int(np.argmax(sd))
                rec.feedforward_2sigma, rec.worst_position = float(2 * sd[i]), self.candidates[i].tolist()
            self.steps.append(rec)
            if self.budget is not None and P.shape[0] >= self.budget:
                self.stop_reason = f"budget reached: {P.shape[0]} positions"
                break
            if self.tol is not None and rec.feedforward_2sigma is not None and rec.feedforward_2sigma <= self.tol:
                self.stop_reason = (f"predicted 2σ of the feedforward 2-norm {rec.feedforward_2sigma:.3g} N ≤ tol "
                                    f"{self.tol:.3g} N at every candidate ({P.shape[0]} positions)")
                break
            n = self.batch if self.budget is None else min(self.batch, self.budget - P.shape[0])
            new = self.propose(model if fitted else None, P, n, step=step)
            if not new:
                self.stop_reason = f"every candidate measured ({P.shape[0]} positions)"
                break
            for c in new:
                c.order = P.shape[0] + 1
                P = np.vstack([P, self.candidates[c.index]])
                self.choices.append(c)
                msg = f"design: position {c.order} at {np.array2string(np.asarray(c.position), precision=4)} — {c.reason}"
                (log.info if self.progress else log.debug)(msg)
            histories += list(mapper(learn_one, [self.candidates[c.index] for c in new]))
        self.model_ = model if model is not None and P.shape[0] >= self.min_fit_positions else None
        return P, histories

    def to_dict(self) -> dict:
        """The record of a run: choices, rounds and the stop reason (JSON-compatible)."""
        return {"criterion": self.criterion, "budget": self.budget, "batch": self.batch, "tol": self.tol,
                "at_bound": self.at_bound,
                "n_candidates": int(self.candidates.shape[0]), "stop_reason": self.stop_reason,
                "choices": [c.to_dict() for c in self.choices], "steps": [s.to_dict() for s in self.steps]}


def _find_row(A: np.ndarray, x: np.ndarray) -> int | None:
    """Index of the row of ``A`` equal to ``x`` (to 1e-9 of the pool's span), or None."""
    span = float(np.max(np.ptp(A, axis=0))) if A.shape[0] > 1 else 1.0
    tol = 1e-9 * (span if span > 0 else 1.0)
    hit = np.flatnonzero(np.all(np.abs(A - x) <= tol, axis=1))
    return int(hit[0]) if hit.size else None


def _check_distinct(A: np.ndarray, name: str) -> None:
    _, first, counts = np.unique(A, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = A[first[counts > 1][0]].tolist()
        raise InputError(f"{name}: expected distinct positions, {dup} appears {int(counts.max())} times")
