"""Estimator plumbing shared with scikit-learn's conventions (no kernel imports, so that
:mod:`.kernels` can use it without an import cycle; :mod:`.sklearn_interop` re-exports it)."""

from __future__ import annotations

import sys
import warnings

from ..errors import FitError

__all__ = ["NotFittedError", "ColumnVectorWarning", "not_fitted_error", "warn_column_y"]


class NotFittedError(FitError):
    """A method that needs a fitted GP was called before :meth:`GaussianProcess.fit` succeeded.

    If scikit-learn was imported, the instance raised is also a
    ``sklearn.exceptions.NotFittedError`` (a ``ValueError`` and ``AttributeError``).
    """


class ColumnVectorWarning(UserWarning):
    """``y`` of shape (n, 1) was passed where a 1-D array was expected (it is raveled)."""


_dual_classes: dict[str, type] = {}


def _dual(base: type, sk_name: str) -> type:
    """``base``, or a subclass of ``base`` and scikit-learn's ``sk_name`` if sklearn is imported."""
    if "sklearn" not in sys.modules:
        return base
    import importlib

    exc_mod = importlib.import_module("sklearn.exceptions")  # sklearn is imported: this is cheap
    key = base.__name__
    if key not in _dual_classes:
        # named as scikit-learn's class: its messages and reprs show that name
        _dual_classes[key] = type(sk_name, (base, getattr(exc_mod, sk_name)), {"__module__": base.__module__,
                                                                            "__doc__": base.__doc__})
    return _dual_classes[key]


def not_fitted_error(message: str) -> NotFittedError:
    """A :class:`NotFittedError` (also scikit-learn's when scikit-learn is imported)."""
    return _dual(NotFittedError, "NotFittedError")(message)


def warn_column_y(n: int) -> None:
    """Warn (scikit-learn's wording) that a column vector y of length ``n`` is raveled."""
    cat = _dual(ColumnVectorWarning, "DataConversionWarning")
    warnings.warn(
        "A column-vector y was passed when a 1d array was expected. Please change the shape of y "
        f"to ({n},), for example using ravel(). (y: one feedforward parameter per GP)",
        cat,
        stacklevel=3,
    )
