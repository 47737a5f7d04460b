"""Measured trials checked against the model and arranged for the diagnosis.

:class:`TrialData` validates every trial against the nominal model (sampling time, number of
axes, lengths, the reference convention) and precomputes what the diagnosis needs:

* *batches*: trials of equal length N stacked as arrays of shape (N, n_batch, n_axes), so
  every filter runs once per batch (O(N) per column, never an N×N matrix);
* *conditions*: trials with the same start position, reference and feedforward — repeats of
  one experiment (their differences give the noise floor);
* *position groups* and *folds*: withheld data for scoring are whole positions;
* *speed levels* and *motion phases* (dwell, acceleration, constant velocity, deceleration,
  settling) of each trial from its reference.

A *flat* vector of one axis concatenates the trials batch by batch, trial by trial
(``X.T.ravel()`` of each (N, n_batch) block); :meth:`TrialData.flatten` builds it and
:attr:`TrialData.flat_trial` tells which trial each entry belongs to.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .._validation import check_int
from ..errors import InputError, InputTypeError, ShapeError
from ..io import TrialSet, load_trials
from ..plant.lti import same_Ts
from ..plant.trial import TrialRecord
from .model import MachineModel

__all__ = ["Batch", "TrialData", "PHASES", "as_trial_data"]

#: Motion-phase labels (index = the integer label used in phase arrays).
PHASES = ("dwell", "acceleration", "constant_velocity", "deceleration", "settling")


@dataclass
class Batch:
    """Trials of one length N, stacked.

    Attributes
    ----------
    idx : ndarray of int, shape (n_b,)
        Trial indices (into :attr:`TrialData.records`).
    r, f, e : ndarray, shape (N, n_b, n_axes)
    positions : ndarray, shape (n_b, n_axes)
    phases : ndarray of int8, shape (N, n_b, n_axes)
        Motion phase of every sample (index into :data:`PHASES`).
    w : ndarray, shape (n_b,)
        Weight of every trial in sums of squares (:class:`TrialData` ``weights``).
    """

    idx: np.ndarray
    r: np.ndarray
    f: np.ndarray
    e: np.ndarray
    positions: np.ndarray
    phases: np.ndarray | None = None
    w: np.ndarray | None = None

    @property
    def N(self) -> int:
        return self.r.shape[0]

    @property
    def n_b(self) -> int:
        return self.r.shape[1]

    def weights(self) -> np.ndarray:
        """``w``, the weight of every trial in sums of squares.

        Returns
        -------
        ndarray, shape (n_b,)
            Positive weights (the number of repeats a condition mean stands for; 1 for a trial).

        Raises
        ------
        InputError
            The batch was built without weights (:class:`TrialData` always gives them).
        """
        if self.w is None:
            raise InputError("Batch.w: expected the trial weights, shape (n_b,), got None")
        return self.w

    def phase_labels(self) -> np.ndarray:
        """``phases``, the motion phase of every sample.

        Returns
        -------
        ndarray of int8, shape (N, n_b, n_axes)
            Index into :data:`PHASES`.

        Raises
        ------
        InputError
            The batch was built without phases (:class:`TrialData` always gives them).
        """
        if self.phases is None:
            raise InputError("Batch.phases: expected the motion phases, shape (N, n_b, n_axes), got None")
        return self.phases


def _records(trials: Any, model: MachineModel) -> tuple[list[TrialRecord], dict]:
    if isinstance(trials, (str, os.PathLike)):
        ts = load_trials(trials, expected_Ts=model.Ts, n_outputs=model.n_axes, n_inputs=model.n_axes)
        return list(ts.records), ts.metadata
    if isinstance(trials, TrialSet):
        return list(trials.records), trials.metadata
    if isinstance(trials, TrialRecord):
        return [trials], {}
    try:
        recs = list(trials)
    except TypeError as exc:
        raise InputTypeError(f"trials: expected a trial file, a TrialSet or TrialRecords, got {type(trials).__name__}") from exc
    for i, r in enumerate(recs):
        if not isinstance(r, TrialRecord):
            raise InputTypeError(f"trials[{i}]: expected a TrialRecord, got {type(r).__name__}")
    return recs, {}


def _phase_labels(r: np.ndarray, Ts: float, settle: int) -> np.ndarray:
    """Motion phase per sample of one axis' reference r (N,)."""
    N = r.shape[0]
    v = np.diff(r, prepend=r[:1]) / Ts
    a = np.diff(v, prepend=0.0) / Ts
    vmax, amax = float(np.max(np.abs(v))), float(np.max(np.abs(a)))
    lab = np.zeros(N, dtype=np.int8)
    if vmax == 0.0:
        return lab
    vt, at = 1e-3 * vmax, 2e-2 * amax
    moving = (np.abs(v) > vt) | (np.abs(a) > at)
    acc = np.abs(a) > at
    lab[moving & ~acc] = 2
    lab[acc & (a * v >= 0)] = 1
    lab[acc & (a * v < 0)] = 3
    # settling: at rest, within `settle` samples after the end of a motion
    idx = np.flatnonzero(moving)
    if idx.size:
        ends = idx[np.flatnonzero(np.diff(np.append(idx, N + 10)) > 1)]
        for k in ends:
            seg = slice(k + 1, min(N, k + 1 + settle))
            sub = lab[seg]
            sub[~moving[seg]] = 4
    return lab


class TrialData:
    """Validated measured trials, arranged in batches, conditions, positions and folds.

    Parameters
    ----------
    trials : path, TrialSet or sequence of TrialRecord
        A trial file (``.npz``/``.mat``, read with :func:`gpff_opt.io.load_trials`) or records.
    model : MachineModel
        The nominal model; every trial must match its Ts and number of axes.
    n_folds : int
        Number of folds of withheld positions (default 3; fewer if there are fewer positions).
    settle_samples : int or sequence of int, optional
        Length of the "settling" phase after a move, per axis (default 0.02 s).
    min_samples : int
        Shortest trial accepted.
    weights : array_like, shape (n_trials,), optional
        Weight of every trial in sums of squares (the number of repeats a condition mean
        stands for, see :meth:`condition_means`); default 1.

    Raises
    ------
    InputError
        Ts differs from the model's, the reference does not start at 0 (it must be the
        displacement from the start position ρ), a trial is shorter than ``min_samples``,
        fewer than two trials.
    ShapeError
        Wrong number of output, input or position channels.
    """

    # set on the data :meth:`condition_means` returns: the data it averages and, per
    # condition, the indices of its trials there (declarations only, no class attributes)
    parent: TrialData
    members: list[np.ndarray]

    def __init__(self, trials: Any, model: MachineModel, n_folds: int = 3,
                 settle_samples: Any = None, min_samples: int = 32, weights: Any = None) -> None:
        if not isinstance(model, MachineModel):
            raise InputTypeError(f"model: expected a MachineModel, got {type(model).__name__}")
        recs, meta = _records(trials, model)
        self.metadata = meta
        n = model.n_axes
        min_samples = check_int(min_samples, "min_samples", minimum=3)
        if len(recs) < 2:
            raise InputError(f"trials: expected at least two trials (one to fit, one to withhold), got {len(recs)}")
        for i, rec in enumerate(recs):
            if not same_Ts(rec.Ts, model.Ts):
                raise InputError(f"trial {i}: Ts = {rec.Ts!r} s does not match the model's Ts = {model.Ts!r} s")
            if rec.n_outputs != n or rec.n_inputs != n:
                raise ShapeError(f"trial {i}: has {rec.n_outputs} output and {rec.n_inputs} input channel(s); "
                                 f"the model has {n} axis/axes (r, e, y: (N, {n}); f, u: (N, {n}))")
            if rec.position.shape[0] != n:
                raise ShapeError(f"trial {i}: position has {rec.position.shape[0]} coordinate(s), expected {n} "
                                 "(one start position per axis)")
            if rec.n_samples < min_samples:
                raise InputError(f"trial {i}: has {rec.n_samples} samples, expected at least {min_samples}")
            scale = float(np.max(np.abs(rec.r))) if rec.r.size else 0.0
            if np.any(np.abs(rec.r[0]) > 1e-9 * scale + 1e-15):
                raise InputError(
                    f"trial {i}: r[0] = {rec.r[0].tolist()}; expected the reference as the displacement from the "
                    "start position ρ (zero at k = 0, the machine at rest there before the trial)")
        n_min = min(rec.n_samples for rec in recs)
        for i, ax in enumerate(model.axes):
            if ax.delay >= n_min:
                raise InputError(f"model axes[{i}].delay_samples = {ax.delay:g}: the computational delay is not shorter "
                                 f"than the shortest trial ({n_min} samples); expected a delay of a few samples")
        self.records = tuple(recs)
        self.weight = np.ones(len(recs)) if weights is None else np.asarray(weights, float).reshape(-1)
        if self.weight.shape != (len(recs),) or np.any(self.weight <= 0):
            raise ShapeError(f"weights: expected {len(recs)} positive weights")
        self.model = model
        self.Ts = model.Ts
        self.n_axes = n
        self.n_trials = len(recs)
        if settle_samples is None:
            settle = [int(round(0.02 / model.Ts))] * n
        else:
            s = np.atleast_1d(np.asarray(settle_samples, dtype=int))
            settle = [int(s[0])] * n if s.size == 1 else [int(v) for v in s]
            if len(settle) != n:
                raise ShapeError(f"settle_samples: expected one value or {n}, got {len(settle)}")
        self.settle_samples = settle

        # -- batches of equal length
        lengths = np.array([r.n_samples for r in recs])
        self.batches: list[Batch] = []
        self.trial_batch = np.zeros((self.n_trials, 2), dtype=int)
        for bi, N in enumerate(sorted(set(lengths.tolist()))):
            idx = np.flatnonzero(lengths == N)
            r = np.stack([recs[t].r for t in idx], axis=1)
            f = np.stack([recs[t].f for t in idx], axis=1)
            e = np.stack([recs[t].e for t in idx], axis=1)
            pos = np.vstack([recs[t].position for t in idx])
            ph = np.empty(r.shape, dtype=np.int8)
            for j in range(idx.size):
                for i in range(n):
                    ph[:, j, i] = _phase_labels(r[:, j, i], model.Ts, settle[i])
            self.batches.append(Batch(idx, r, f, e, pos, ph, self.weight[idx]))
            for j, t in enumerate(idx):
                self.trial_batch[t] = (bi, j)
        self.flat_trial = self.flatten([np.broadcast_to(b.idx[None, :], (b.N, b.n_b)) for b in self.batches]).astype(int)
        self.flat_weight = self.flatten([np.broadcast_to(b.weights()[None, :], (b.N, b.n_b)) for b in self.batches])
        self.flat_sample = self.flatten([np.broadcast_to(np.arange(b.N)[:, None], (b.N, b.n_b)) for b in self.batches]).astype(int)

        # -- conditions (repeats), positions, speeds
        self.positions = np.vstack([r.position for r in recs])
        self.condition = self._conditions(recs)
        self.n_conditions = int(self.condition.max()) + 1
        pos_key = [tuple(np.round(p, 6).tolist()) for p in self.positions]
        uniq = sorted(set(pos_key))
        self.position_group = np.array([uniq.index(k) for k in pos_key], dtype=int)
        self.group_positions = np.array([list(k) for k in uniq])
        vpk = np.vstack([np.max(np.abs(np.diff(r.r, axis=0, prepend=r.r[:1])), axis=0) / model.Ts for r in recs])
        self.peak_velocity = vpk
        levels = np.array([[float(f"{v:.2g}") for v in row] for row in vpk])
        _, self.speed_group = np.unique(levels, axis=0, return_inverse=True)
        self.speed_group = np.asarray(self.speed_group).reshape(-1)
        self.n_speeds = int(self.speed_group.max()) + 1
        self.fold = self._folds(check_int(n_folds, "n_folds", minimum=2))
        self.n_folds = int(self.fold.max()) + 1
        self.has_theta = all(r.theta is not None for r in recs)

    # ------------------------------------------------------------------ structure
    @staticmethod
    def _conditions(recs: Sequence[TrialRecord]) -> np.ndarray:
        keys: list[tuple] = []
        out = np.zeros(len(recs), dtype=int)
        for t, rec in enumerate(recs):
            rs = max(float(np.max(np.abs(rec.r))), 1e-300)
            fs = max(float(np.max(np.abs(rec.f))), 1e-300)
            key = (rec.n_samples, tuple(np.round(rec.position, 9).tolist()),
                   np.round(rec.r / rs, 10).tobytes(), np.round(rec.f / fs, 10).tobytes(), round(fs, 9))
            if key in keys:
                out[t] = keys.index(key)
            else:
                keys.append(key)
                out[t] = len(keys) - 1
        return out

    def _folds(self, k: int) -> np.ndarray:
        """Withheld folds: whole positions, interleaved in position order."""
        groups = self.position_group
        n_g = int(groups.max()) + 1
        if n_g >= 2:
            k = min(k, n_g)
            return groups % k
        n_c = self.n_conditions
        if n_c >= 2:
            k = min(k, n_c)
            return self.condition % k
        k = min(k, self.n_trials)
        return np.arange(self.n_trials) % k

    @property
    def repeated_conditions(self) -> list[np.ndarray]:
        """Trial indices of every condition measured at least twice."""
        out = []
        for c in range(self.n_conditions):
            idx = np.flatnonzero(self.condition == c)
            if idx.size >= 2:
                out.append(idx)
        return out

    # ------------------------------------------------------------------ flat vectors
    @property
    def n_flat(self) -> int:
        return int(sum(b.N * b.n_b for b in self.batches))

    def flatten(self, blocks: Sequence[np.ndarray]) -> np.ndarray:
        """Concatenate per-batch arrays (N, n_b) or (N, n_b, k) into (n_flat,) or (n_flat, k)."""
        parts = []
        for blk in blocks:
            blk = np.asarray(blk)
            if blk.ndim == 2:
                parts.append(blk.T.reshape(-1))
            else:
                parts.append(np.transpose(blk, (1, 0, 2)).reshape(-1, blk.shape[2]))
        return np.concatenate(parts, axis=0)

    def unflatten(self, x: np.ndarray) -> list[np.ndarray]:
        """Inverse of :meth:`flatten` for (n_flat,) vectors: per-batch (N, n_b) arrays."""
        out, k = [], 0
        for b in self.batches:
            m = b.N * b.n_b
            out.append(x[k:k + m].reshape(b.n_b, b.N).T)
            k += m
        return out

    def flat_mask(self, trial_mask: np.ndarray) -> np.ndarray:
        """Flat boolean mask of the samples of the trials where ``trial_mask`` is True."""
        return np.asarray(trial_mask, bool)[self.flat_trial]

    def axis_blocks(self, arrays: Sequence[np.ndarray], axis: int) -> list[np.ndarray]:
        """The (N, n_b) slices of one axis from per-batch (N, n_b, n_axes) arrays."""
        return [a[:, :, axis] for a in arrays]

    def phase_flat(self, axis: int) -> np.ndarray:
        return self.flatten([b.phase_labels()[:, :, axis] for b in self.batches]).astype(int)

    def condition_means(self) -> "TrialData":
        """One pseudo-trial per condition: the mean error of its repeats, weighted by their number.

        Repeats share r, f and ρ, so the model's trial is the same for all of them; sums of
        squares over the means, weighted by k, equal those over the trials up to the
        model-independent deviations (whose energy is the noise floor).  Returns ``self`` when
        there are fewer than two conditions.
        """
        if self.n_conditions < 2 or self.n_conditions == self.n_trials:
            return self
        recs, w, members = [], [], []
        for c in range(self.n_conditions):
            idx = np.flatnonzero(self.condition == c)
            r0 = self.records[idx[0]]
            e = np.mean([self.records[t].e for t in idx], axis=0)
            recs.append(TrialRecord(position=r0.position, Ts=r0.Ts, r=r0.r, f=r0.f, e=e, repeat=0,
                                    theta=r0.theta, meta={"condition": c, "trials": idx.tolist()}))
            w.append(float(idx.size))
            members.append(idx)
        out = TrialData(recs, self.model, n_folds=self.n_folds, settle_samples=self.settle_samples,
                        min_samples=3, weights=w)
        out.parent = self
        out.members = members
        out.metadata = self.metadata
        # keep the folds of the parent (whole positions)
        out.fold = np.array([self.fold[m[0]] for m in members])
        out.n_folds = int(out.fold.max()) + 1
        return out

    def subset(self, trial_mask: np.ndarray) -> "TrialData":
        """The trials where ``trial_mask`` is True, as a new :class:`TrialData`."""
        recs = [r for r, m in zip(self.records, trial_mask) if m]
        return TrialData(recs, self.model, n_folds=max(2, self.n_folds), settle_samples=self.settle_samples)


def as_trial_data(trials: Any, model: MachineModel, **kw: Any) -> TrialData:
    """``trials`` as :class:`TrialData` (returned as is when it already is one for ``model``)."""
    if isinstance(trials, TrialData):
        return trials
    return TrialData(trials, model, **kw)
