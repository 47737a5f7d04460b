"""BLAS thread control for the GP's small dense linear algebra (scoped, caller's settings restored).

A GP over a few hundred training positions does thousands of small Cholesky factorisations
and matrix products. On a small or shared machine a multi-threaded BLAS makes them *slower*
(measured in ``benchmarks/gp_threads.py``: the fits of a feedforward model run several times
faster with one BLAS thread than with the default thread pool of an oversubscribed 2-core
machine). The library therefore runs its GP fits, predictions and likelihood evaluations
inside ``threadpoolctl.threadpool_limits(limits=n, user_api="blas")`` and restores the
caller's thread counts on exit — no environment variables, no lasting change. The limit
also reaches the OpenBLAS bundled with the casadi wheel (IPOPT's linear solver MUMPS calls
it; threadpoolctl does not know its file name, so this module registers it — see
:func:`preload_casadi_blas`).

The number of threads is, in order of precedence,

1. the ``n_threads`` argument of :class:`~gpff_opt.gp.GaussianProcess` (an int ≥ 1);
2. the innermost ``with blas_threads(n):`` block around the call (``n=None`` inside such a
   block leaves BLAS alone — the caller's settings apply);
3. :data:`DEFAULT_N_THREADS` = 1.

:func:`blas_threads` also limits BLAS for any other code inside its block, so a program that
wants the whole run pinned (the ``gpff`` CLI) wraps its main work in ``with blas_threads(1):``
instead of setting ``OPENBLAS_NUM_THREADS`` before numpy is imported.

Example
-------
>>> from gpff_opt.gp import blas_threads
>>> with blas_threads(2):                     # GP fits inside use two BLAS threads
...     pass
>>> with blas_threads(None):                  # the library leaves BLAS as the caller set it
...     pass
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
from typing import Any, Iterator

from ..errors import InputError, InputTypeError

__all__ = ["DEFAULT_N_THREADS", "blas_threads", "limit_blas", "current_n_threads", "check_n_threads",
           "preload_casadi_blas"]

#: BLAS threads used by the GP when neither ``n_threads`` nor :func:`blas_threads` says otherwise.
DEFAULT_N_THREADS = 1

_UNSET = object()
_context_n: contextvars.ContextVar[Any] = contextvars.ContextVar("gpff_opt_blas_threads", default=_UNSET)

# threadpoolctl scans the loaded shared libraries when a controller is built (~1 ms); that is
# done once and redone only when new modules have been imported (a new BLAS can only arrive
# with an import), so a limit costs ~20 µs — negligible even around one small prediction.
_controller: Any = None
_controller_key: int = -1


def check_n_threads(n: Any, name: str = "n_threads") -> int | None:
    """Validate a thread count: None or an int ≥ 1 (bools refused)."""
    if n is None:
        return None
    if isinstance(n, bool) or not hasattr(n, "__index__"):
        raise InputTypeError(f"{name}: expected None or an integer ≥ 1, got {n!r}")
    n = int(n)
    if n < 1:
        raise InputError(f"{name}: expected None or an integer ≥ 1, got {n}")
    return n


def current_n_threads(n_threads: int | None = None) -> int | None:
    """The thread count the GP uses now: ``n_threads`` if given, else the innermost
    :func:`blas_threads` block, else :data:`DEFAULT_N_THREADS` (None = leave BLAS alone)."""
    if n_threads is not None:
        return n_threads
    n = _context_n.get()
    return DEFAULT_N_THREADS if n is _UNSET else n


_extra_registered = False


def _register_casadi_openblas() -> None:
    """Teach threadpoolctl the OpenBLAS bundled with the casadi wheel (once per process).

    IPOPT's MUMPS calls ``libcasadi-tp-openblas``, an OpenBLAS whose file name threadpoolctl
    does not recognise, so it would keep its default thread pool (one thread per core) under
    any limit — while ``OPENBLAS_NUM_THREADS=1`` reached it. Registering a controller for it
    is the one global effect of this module: afterwards the caller's own ``threadpool_limits``
    reach that library too.
    """
    global _extra_registered
    if _extra_registered:
        return
    _extra_registered = True
    try:
        from threadpoolctl import OpenBLASController, register
    except ImportError:  # pragma: no cover - threadpoolctl < 3.1: casadi's BLAS stays unmanaged
        return

    class CasadiOpenBLASController(OpenBLASController):
        filename_prefixes = ("libcasadi-tp-openblas",)

    register(CasadiOpenBLASController)


def preload_casadi_blas() -> None:
    """Load the casadi wheel's OpenBLAS now rather than at IPOPT's first solve (inside a limit,
    where a library loaded mid-block would escape it); the CasADi fitter calls this."""
    global _controller
    import ctypes
    import glob
    import importlib.util
    import os

    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return
    folder = list(spec.submodule_search_locations)[0]
    paths = sorted(glob.glob(os.path.join(folder, "libcasadi-tp-openblas.so*")), key=len)
    if not paths:
        return
    path = next((p for p in paths if p.endswith(".so.0")), paths[0])  # the SONAME IPOPT asks for
    if path in _preloaded:
        return
    try:
        _preloaded[path] = ctypes.CDLL(path)
    except OSError:  # pragma: no cover - an unusual casadi build: nothing to manage
        _preloaded[path] = None
    _controller = None  # rescan the loaded libraries at the next limit


_preloaded: dict[str, Any] = {}


def _get_controller():
    global _controller, _controller_key
    key = len(sys.modules)
    if _controller is None or key != _controller_key:
        from threadpoolctl import ThreadpoolController

        _register_casadi_openblas()
        _controller, _controller_key = ThreadpoolController(), key
    return _controller


@contextlib.contextmanager
def limit_blas(n_threads: int | None = None) -> Iterator[None]:
    """Apply the GP's BLAS thread limit (:func:`current_n_threads`) for the ``with`` block.

    Parameters
    ----------
    n_threads : int or None
        An explicit count (≥ 1); None uses the :func:`blas_threads` context or the default.

    Notes
    -----
    ``threadpoolctl`` limits are process-wide while the block runs and are restored on
    exit, also when the block raises.
    """
    n = current_n_threads(n_threads)
    if n is None:
        yield
        return
    with _get_controller().limit(limits=n, user_api="blas"):
        yield


@contextlib.contextmanager
def blas_threads(n: int | None = 1) -> Iterator[None]:
    """Run the ``with`` block with ``n`` BLAS threads and make ``n`` the GP default inside it.

    Parameters
    ----------
    n : int ≥ 1 or None
        Number of BLAS threads (OpenBLAS, MKL, BLIS, … as seen by ``threadpoolctl``) for all
        code in the block, including GP fits and predictions that do not pass ``n_threads``.
        None: the block leaves BLAS alone and so do the GP calls inside it.

    Raises
    ------
    InputError, InputTypeError
        ``n`` not None or a positive integer.

    Notes
    -----
    The caller's thread counts are restored when the block ends (also on an exception). The
    GP default is held in a :mod:`contextvars` variable, so threads and asyncio tasks started
    outside the block are unaffected by it.
    """
    n = check_n_threads(n, "n")
    token = _context_n.set(n)
    try:
        if n is None:
            yield
        else:
            with _get_controller().limit(limits=n, user_api="blas"):
                yield
    finally:
        _context_n.reset(token)
