"""Gaussian processes over position for feedforward parameters (paper Section III-B).

Kernels (:mod:`.kernels`), mean functions (:mod:`.mean`), the marginal likelihood with
repeated observations (:mod:`.likelihood`), the estimator (:class:`GaussianProcess`) and
swappable hyperparameter fitters (:mod:`.fitters`: CasADi+IPOPT, scipy L-BFGS-B, callables),
BLAS thread control (:mod:`.threads`: one thread by default, :func:`blas_threads` to change
it) and scikit-learn interoperability (:mod:`.sklearn_interop`: kernel conversion).
"""

from .fitters import available_fitters, get_fitter, register_fitter
from .fitters.base import CallableFitter, Fitter, GPFitResult, StartOutcome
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
    kernel_from_dict,
)
from .likelihood import LMLProblem, ReducedData, reduce_observations
from .mean import ConstantMean, FixedMean, MeanFunction, MultilinearMean, ZeroMean
from .regressor import GaussianProcess
from .sklearn_interop import NotFittedError, from_sklearn, to_sklearn
from .threads import DEFAULT_N_THREADS, blas_threads

__all__ = [
    "Kernel",
    "ConstantKernel",
    "SquaredExponential",
    "Matern32",
    "Matern52",
    "Periodic",
    "LocallyPeriodic",
    "Matern12",
    "Sum",
    "Product",
    "kernel_from_dict",
    "MeanFunction",
    "ZeroMean",
    "ConstantMean",
    "MultilinearMean",
    "FixedMean",
    "GaussianProcess",
    "NotFittedError",
    "from_sklearn",
    "to_sklearn",
    "blas_threads",
    "DEFAULT_N_THREADS",
    "GPFitResult",
    "StartOutcome",
    "Fitter",
    "CallableFitter",
    "get_fitter",
    "register_fitter",
    "available_fitters",
    "LMLProblem",
    "ReducedData",
    "reduce_observations",
]
