"""scikit-learn interoperability: kernel conversion and the few scikit-learn types the estimator uses.

scikit-learn is *not* a dependency of gpff_opt: nothing here imports it at module level.

Kernels
-------
:func:`from_sklearn` converts ``sklearn.gaussian_process.kernels`` objects (values, bounds and
fixed hyperparameters):

=====================================  =========================================================
scikit-learn                           gpff_opt
=====================================  =========================================================
``RBF(ℓ)`` (ℓ scalar or array → ARD)   :class:`~.kernels.SquaredExponential`
``Matern(ℓ, nu=0.5 / 1.5 / 2.5)``      :class:`~.kernels.Matern12` / ``Matern32`` / ``Matern52``
``Matern(ℓ, nu=inf)``                  :class:`~.kernels.SquaredExponential`
``ExpSineSquared(ℓ, p)``               :class:`~.kernels.Periodic`
``ConstantKernel(c)``                  :class:`~.kernels.ConstantKernel`
``k1 + k2``, ``k1 * k2``               :class:`~.kernels.Sum`, :class:`~.kernels.Product`
``WhiteKernel(σ²)`` as a summand       the observation noise ``noise_variance`` (see below)
=====================================  =========================================================

In gpff_opt the observation noise is not part of the kernel: ``K_y = K + σ_n² diag(1/n_p)``
(eq. (6) with repeated observations). A ``WhiteKernel`` that is a summand of the kernel (at
any depth of nested sums) therefore becomes σ_n² and its bounds; anywhere else (e.g. inside a
product) it is refused. Other kernels (``RationalQuadratic``, ``DotProduct``,
``Exponentiation``, ``PairwiseKernel``, Matérn with another ν) are refused with the list of
supported ones.

:func:`to_sklearn` is the inverse for the kernels above (``LocallyPeriodic`` becomes
``ExpSineSquared * RBF``); kernels with ``active_dims`` have no scikit-learn equivalent.

Estimator plumbing
------------------
:func:`sklearn_tags` (the estimator's ``__sklearn_tags__``), :func:`not_fitted_error` and
:func:`warn_column_y`: when scikit-learn has been imported by the caller, the error is also an
instance of ``sklearn.exceptions.NotFittedError`` and the warning a
``sklearn.exceptions.DataConversionWarning`` (code that can name those classes has imported
scikit-learn); otherwise they are plain gpff_opt types.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from ..errors import InputError, InputTypeError
from ._sklearn_compat import ColumnVectorWarning, NotFittedError, not_fitted_error, warn_column_y
from .kernels import (
    ConstantKernel,
    Kernel,
    LocallyPeriodic,
    Matern12,
    Matern32,
    Matern52,
    Periodic,
    Product,
    SquaredExponential,
    Sum,
)

__all__ = [
    "from_sklearn",
    "to_sklearn",
    "is_sklearn_kernel",
    "NotFittedError",
    "ColumnVectorWarning",
    "not_fitted_error",
    "warn_column_y",
    "sklearn_tags",
]

_SUPPORTED = "RBF, Matern (nu = 0.5, 1.5, 2.5, inf), ExpSineSquared, ConstantKernel, WhiteKernel (as a summand), Sum, Product"


def is_sklearn_kernel(obj: Any) -> bool:
    """True if ``obj`` is a ``sklearn.gaussian_process.kernels.Kernel`` (without importing sklearn)."""
    mod = sys.modules.get("sklearn.gaussian_process.kernels")
    return mod is not None and isinstance(obj, mod.Kernel)


def _bounds(hp, value) -> Any:
    """Natural-unit bounds of one sklearn hyperparameter in gpff_opt's form."""
    if hp.fixed:
        return "fixed"
    b = np.asarray(hp.bounds, dtype=float)
    return b.reshape(2) if b.size == 2 else b.reshape(-1, 2)


def _leaf(k, name: str):
    """Convert one sklearn kernel that is not a Sum (may be a Product)."""
    sk = sys.modules["sklearn.gaussian_process.kernels"]
    if isinstance(k, sk.Product):
        return Product(_leaf(k.k1, f"{name}.k1"), _leaf(k.k2, f"{name}.k2"))
    if isinstance(k, sk.Sum):
        return _sum(k, name, noise=None)
    if isinstance(k, sk.WhiteKernel):
        raise InputError(
            f"{name}: a WhiteKernel is observation noise in gpff_opt and is only supported as a "
            "summand of the kernel (k + WhiteKernel(σ²)), not inside a product"
        )
    if isinstance(k, sk.ConstantKernel):
        return ConstantKernel(float(k.constant_value), _bounds(k.hyperparameter_constant_value, k.constant_value))
    if isinstance(k, sk.Matern):  # before RBF: Matern subclasses RBF
        ls = np.asarray(k.length_scale, float)
        b = _bounds(k.hyperparameter_length_scale, ls)
        ls_arg: Any = float(ls) if ls.ndim == 0 else ls
        nu = float(k.nu)
        cls = {0.5: Matern12, 1.5: Matern32, 2.5: Matern52, np.inf: SquaredExponential}.get(nu)
        if cls is None:
            raise InputError(f"{name}: Matern nu = {nu} is not supported (nu = 0.5, 1.5, 2.5 or inf)")
        return cls(ls_arg, b)
    if isinstance(k, sk.RBF):
        ls = np.asarray(k.length_scale, float)
        ls_val: Any = float(ls) if ls.ndim == 0 else ls
        return SquaredExponential(ls_val, _bounds(k.hyperparameter_length_scale, ls))
    if isinstance(k, sk.ExpSineSquared):
        return Periodic(
            float(k.length_scale), float(k.periodicity),
            _bounds(k.hyperparameter_length_scale, k.length_scale),
            _bounds(k.hyperparameter_periodicity, k.periodicity),
        )
    raise InputError(f"{name}: scikit-learn kernel {type(k).__name__} is not supported; supported: {_SUPPORTED}")


def _sum(k, name: str, noise: list | None):
    """Convert a sum, collecting WhiteKernel summands into ``noise`` (None: refuse them)."""
    sk = sys.modules["sklearn.gaussian_process.kernels"]
    terms: list[Kernel] = []

    def walk(t, path):
        if isinstance(t, sk.Sum):
            walk(t.k1, path + ".k1")
            walk(t.k2, path + ".k2")
        elif isinstance(t, sk.WhiteKernel):
            if noise is None:
                raise InputError(
                    f"{path}: a WhiteKernel is observation noise in gpff_opt; convert with "
                    "from_sklearn(kernel, return_noise=True) or pass the kernel to GaussianProcess"
                )
            noise.append((float(t.noise_level), _bounds(t.hyperparameter_noise_level, t.noise_level), path))
        else:
            terms.append(_leaf(t, path))

    walk(k, name)
    if not terms:
        raise InputError(f"{name}: the kernel has only WhiteKernel terms; a covariance of f is needed (e.g. RBF)")
    out = terms[0]
    for t in terms[1:]:
        out = Sum(out, t)
    return out


def from_sklearn(kernel: Any, return_noise: bool = False, name: str = "kernel"):
    """Convert a scikit-learn kernel to a gpff_opt kernel (values, bounds, fixed flags).

    Parameters
    ----------
    kernel : sklearn.gaussian_process.kernels.Kernel
        See the module table for what converts.
    return_noise : bool
        Also return the noise of a ``WhiteKernel`` summand. Without it a ``WhiteKernel`` is
        refused (gpff_opt keeps the noise out of the kernel).
    name : str
        Argument name used in error messages.

    Returns
    -------
    kernel : Kernel
        Same ``K(X, Y)``, same ``theta`` order (log hyperparameters, scikit-learn's order with
        the ``WhiteKernel`` removed) and bounds.
    noise_variance : float or None
        Only with ``return_noise``: the ``WhiteKernel``'s ``noise_level`` (None if absent).
    noise_variance_bounds : (float, float), "fixed" or None
        Only with ``return_noise``.

    Raises
    ------
    InputTypeError
        ``kernel`` is not a scikit-learn kernel.
    InputError
        Unsupported kernel, Matérn ν, or WhiteKernel placement; two WhiteKernel summands.
    """
    if not is_sklearn_kernel(kernel):
        raise InputTypeError(f"{name}: expected a scikit-learn kernel, got {type(kernel).__name__}")
    sk = sys.modules["sklearn.gaussian_process.kernels"]
    noise: list = []
    if isinstance(kernel, sk.Sum):
        k = _sum(kernel, name, noise if return_noise else None)
    else:
        if isinstance(kernel, sk.WhiteKernel):
            raise InputError(f"{name}: a WhiteKernel alone has no covariance of f; add e.g. RBF()")
        k = _leaf(kernel, name)
    if not return_noise:
        return k
    if len(noise) > 1:
        raise InputError(f"{name}: {len(noise)} WhiteKernel summands ({[n[2] for n in noise]}); use one")
    if not noise:
        return k, None, None
    level, bounds, _ = noise[0]
    return k, level, bounds if isinstance(bounds, str) else (float(bounds[0]), float(bounds[1]))


def to_sklearn(kernel: Kernel, name: str = "kernel"):
    """Convert a gpff_opt kernel to the equivalent scikit-learn kernel (imports scikit-learn).

    Parameters
    ----------
    kernel : Kernel
        Built from ConstantKernel, SquaredExponential, Matern12/32/52, Periodic,
        LocallyPeriodic, sums and products, without ``active_dims``.
    name : str
        Argument name used in error messages (nested kernels append ``.k1``/``.k2``).

    Returns
    -------
    sklearn.gaussian_process.kernels.Kernel
        Same ``K(X, Y)`` and ``theta``.

    Raises
    ------
    InputError
        A kernel with ``active_dims`` or of a type scikit-learn has no equivalent for.
    """
    import sklearn.gaussian_process.kernels as sk

    if not isinstance(kernel, Kernel):
        raise InputTypeError(f"{name}: expected a gpff_opt kernel, got {type(kernel).__name__}")
    if isinstance(kernel, Sum):
        return sk.Sum(to_sklearn(kernel.k1, name + ".k1"), to_sklearn(kernel.k2, name + ".k2"))
    if isinstance(kernel, Product):
        return sk.Product(to_sklearn(kernel.k1, name + ".k1"), to_sklearn(kernel.k2, name + ".k2"))
    active = getattr(kernel, "active_dims", None)
    if active is not None:
        raise InputError(f"{name}: active_dims {active} have no scikit-learn equivalent")

    def val(p):
        v = kernel._values[p]  # type: ignore[attr-defined]  # a leaf kernel (sums/products handled above)
        return float(v[0]) if v.size == 1 else v.copy()

    def bnd(p):
        b = kernel._bounds[p]  # type: ignore[attr-defined]
        if b is None:
            return "fixed"
        return tuple(float(x) for x in b[0]) if b.shape[0] == 1 else b.copy()

    if isinstance(kernel, ConstantKernel):
        return sk.ConstantKernel(val("constant_value"), bnd("constant_value"))
    if type(kernel) is SquaredExponential:
        return sk.RBF(val("length_scale"), bnd("length_scale"))
    for cls, nu in ((Matern12, 0.5), (Matern32, 1.5), (Matern52, 2.5)):
        if type(kernel) is cls:
            return sk.Matern(val("length_scale"), bnd("length_scale"), nu=nu)
    if type(kernel) is Periodic:
        return sk.ExpSineSquared(val("length_scale"), val("period"), bnd("length_scale"), bnd("period"))
    if type(kernel) is LocallyPeriodic:
        return sk.ExpSineSquared(val("length_scale"), val("period"), bnd("length_scale"), bnd("period")) * sk.RBF(
            val("decay_length_scale"), bnd("decay_length_scale"))
    raise InputError(f"{name}: {type(kernel).__name__} has no scikit-learn equivalent")


# ----------------------------------------------------------------------------------------------
# estimator plumbing
# ----------------------------------------------------------------------------------------------
def sklearn_tags(estimator) -> Any:
    """scikit-learn ``Tags`` of :class:`~gpff_opt.gp.GaussianProcess` (a single-output regressor
    on dense 2-D float input without NaN; no sample weights)."""
    from sklearn.utils import InputTags, RegressorTags, Tags, TargetTags

    return Tags(
        estimator_type="regressor",
        target_tags=TargetTags(required=True, one_d_labels=False, two_d_labels=False, positive_only=False,
                               multi_output=False, single_output=True),
        transformer_tags=None,
        classifier_tags=None,
        regressor_tags=RegressorTags(poor_score=False),
        input_tags=InputTags(two_d_array=True, sparse=False, allow_nan=False),
        requires_fit=True,
        non_deterministic=False,
    )
