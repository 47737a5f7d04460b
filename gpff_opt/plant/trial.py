"""The trial protocol: one record type for one executed trial, and the trial interface.

A *trial* is anything that maps a feedforward signal ``f`` (shape ``(N, n_inputs)``, newtons)
to a measured error ``e`` (shape ``(N, n_outputs)``, metres): a simulator of this package, or
a user's callable that runs the real machine.  :func:`as_trial` turns a user callable into a
:class:`Trial`; every learner in :mod:`gpff_opt.tuning` only ever talks to this interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from .._validation import as_signal, as_vector, check_positive
from ..errors import InputTypeError, ShapeError

__all__ = ["TrialRecord", "Trial", "CallableTrial", "as_trial"]


@dataclass(frozen=True)
class TrialRecord:
    """Everything measured in one trial.

    Attributes
    ----------
    position : ndarray, shape (n_pos,)
        Start position ρ of the trial (m), the operating point the trial belongs to.
    Ts : float
        Sampling time (s).
    r : ndarray, shape (N, n_outputs)
        Reference (m).
    f : ndarray, shape (N, n_inputs)
        Feedforward force applied (N).
    e : ndarray, shape (N, n_outputs)
        Measured error e = r − y_measured (m).
    u : ndarray, shape (N, n_inputs), optional
        Total plant input (feedback + feedforward, N), where available.
    y : ndarray, shape (N, n_outputs), optional
        Measured output (m), where available.
    repeat : int
        Repeat index of this trial among identical experiments (0 if unknown).
    theta : ndarray, shape (n_theta,), optional
        Feedforward parameters that produced ``f``, when ``f = Ψ θ``.
    meta : dict
        Free-form annotations (simulator settings, machine id, …).
    """

    position: np.ndarray
    Ts: float
    r: np.ndarray
    f: np.ndarray
    e: np.ndarray
    u: np.ndarray | None = None
    y: np.ndarray | None = None
    repeat: int = 0
    theta: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        pos = as_vector(self.position, "position")
        Ts = check_positive(self.Ts, "Ts")
        r = as_signal(self.r, "r")
        N = r.shape[0]
        f = as_signal(self.f, "f", n_samples=N)
        e = as_signal(self.e, "e", n_samples=N, n_channels=r.shape[1])
        u = None if self.u is None else as_signal(self.u, "u", n_samples=N, n_channels=f.shape[1])
        y = None if self.y is None else as_signal(self.y, "y", n_samples=N, n_channels=r.shape[1])
        theta = None if self.theta is None else as_vector(self.theta, "theta")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "Ts", Ts)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "f", f)
        object.__setattr__(self, "e", e)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "repeat", int(self.repeat))

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return self.r.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.r.shape[1]

    @property
    def n_inputs(self) -> int:
        return self.f.shape[1]

    def error_2norm(self) -> np.ndarray:
        """Error 2-norm ‖e‖₂ per output axis, shape (n_outputs,), metres.

        Returns
        -------
        ndarray, shape (n_outputs,)
            ‖e‖₂ of each output axis (m).
        """
        return np.linalg.norm(self.e, axis=0)

    def with_(self, **changes: Any) -> "TrialRecord":
        """A copy with some fields replaced (validated again).

        Parameters
        ----------
        **changes
            Field names and their new values (e.g. ``theta=...``).

        Returns
        -------
        TrialRecord
        """
        return replace(self, **changes)


@runtime_checkable
class Trial(Protocol):
    """Protocol of a trial: feedforward in, measured record out.

    Attributes ``position``, ``Ts``, ``r`` describe the experiment (fixed for the trial
    object); calling it with ``f`` (shape ``(N, n_inputs)``) runs one trial.
    """

    position: np.ndarray
    Ts: float
    r: np.ndarray

    def __call__(self, f: np.ndarray, theta: np.ndarray | None = None) -> TrialRecord:  # pragma: no cover
        """Run one trial with feedforward ``f``.

        Parameters
        ----------
        f : array_like, shape (N, n_inputs) or (N,)
            Feedforward force (N).
        theta : array_like, shape (n_theta,), optional
            The parameters that produced ``f``, stored in the record.

        Returns
        -------
        TrialRecord
            The measured trial: error e (m) and whatever else the machine records.
        """
        ...


class CallableTrial:
    """Wrap a user's callable ``fn(f) -> e`` (or ``-> TrialRecord``) as a :class:`Trial`.

    Parameters
    ----------
    fn : callable
        Runs one experiment. Takes the feedforward signal ``f`` of shape ``(N, n_inputs)`` (N)
        and returns either the measured error of shape ``(N, n_outputs)`` (m) or a full
        :class:`TrialRecord`.
    r : array_like, shape (N, n_outputs)
        Reference of the experiment (m).
    Ts : float
        Sampling time (s).
    position : array_like, shape (n_pos,)
        Start position ρ of the experiment (m).
    """

    def __init__(self, fn: Callable[[np.ndarray], Any], r: Any, Ts: float, position: Any) -> None:
        if not callable(fn):
            raise InputTypeError(f"fn: expected a callable f -> e, got {type(fn).__name__}")
        self._fn = fn
        self.r = as_signal(r, "r")
        self.Ts = check_positive(Ts, "Ts")
        self.position = as_vector(position, "position")
        self._count = 0

    def __call__(self, f: np.ndarray, theta: np.ndarray | None = None) -> TrialRecord:
        """Run the wrapped experiment with feedforward ``f``.

        Parameters
        ----------
        f : array_like, shape (N, n_inputs) or (N,)
            Feedforward force (N).
        theta : array_like, shape (n_theta,), optional
            The parameters that produced ``f``, stored in the record.

        Returns
        -------
        TrialRecord
            The callable's record, or one built from the error e (m) it returned.
        """
        f = as_signal(f, "f", n_samples=self.r.shape[0])
        out = self._fn(f)
        repeat = self._count
        self._count += 1
        if isinstance(out, TrialRecord):
            if out.n_samples != self.r.shape[0]:
                raise ShapeError(
                    f"trial callable returned a record with {out.n_samples} samples, expected {self.r.shape[0]}"
                )
            return out if theta is None or out.theta is not None else out.with_(theta=theta)
        e = as_signal(out, "error returned by the trial callable", n_samples=self.r.shape[0],
                      n_channels=self.r.shape[1])
        return TrialRecord(position=self.position, Ts=self.Ts, r=self.r, f=f, e=e,
                           repeat=repeat, theta=theta)


def as_trial(obj: Any, r: Any = None, Ts: float | None = None, position: Any = None) -> Trial:
    """Return ``obj`` as a :class:`Trial`.

    Objects that already satisfy the protocol are returned unchanged; a plain callable is
    wrapped in :class:`CallableTrial`, which then needs ``r``, ``Ts`` and ``position``.

    Parameters
    ----------
    obj : Trial or callable
        A trial object, or ``fn(f) -> e`` (see :class:`CallableTrial`).
    r : array_like, shape (N, n_outputs), optional
        Reference (m); needed for a plain callable.
    Ts : float, optional
        Sampling time (s); needed for a plain callable.
    position : array_like, shape (n_pos,), optional
        Start position ρ (m); needed for a plain callable.

    Returns
    -------
    Trial
    """
    if isinstance(obj, Trial):
        return obj
    if callable(obj):
        if r is None or Ts is None or position is None:
            raise InputTypeError(
                "as_trial: a plain callable needs r, Ts and position to describe the experiment"
            )
        return CallableTrial(obj, r=r, Ts=Ts, position=position)
    raise InputTypeError(f"trial: expected a Trial or a callable f -> e, got {type(obj).__name__}")
