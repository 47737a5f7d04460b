"""Executors for independent tasks: the builtin ``map``, any ``concurrent.futures``-style
executor, or a Dask cluster (``dask.distributed``, the optional ``[dask]`` extra).

Two seams use this module:

* :func:`as_mapper` turns what a caller passes as ``map_fn`` (a function, an executor with
  ``map``/``submit``, a Dask ``Client``) into one ``mapper(function, items) -> list`` that keeps
  the order of ``items`` — :func:`gpff_opt.framework.learn_at_positions` and the batches of
  :class:`gpff_opt.design.SequentialDesign` distribute their per-position loop through it;
* :func:`open_scheduler` turns the ``--scheduler`` text of ``gpff sweep`` and of the benchmark
  scripts into a connected ``Client``: ``local:N`` starts a ``LocalCluster`` of N worker
  processes (one thread each) for the ``with`` block, any other text is the address of a
  running scheduler (``tcp://host:8786``; SSH, Kubernetes or SLURM clusters started with
  ``dask-ssh``, ``dask-kubernetes``, ``dask-jobqueue`` print it).

Dask itself is imported only when a scheduler is asked for; without it the error is one line
naming the extra (:class:`~gpff_opt.errors.ExtraNotInstalledError`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from typing import Any, Callable, Iterator, Sequence

from ..errors import ExtraNotInstalledError, InputError, InputTypeError, SchedulerError

logger = logging.getLogger(__name__)

__all__ = ["SCHEDULER_HELP", "DASK_EXTRA", "as_mapper", "is_dask_client", "parse_scheduler", "open_scheduler",
           "cluster_info", "import_distributed"]

#: What ``--scheduler`` accepts (help texts and error messages).
SCHEDULER_HELP = ("local:N (a LocalCluster of N worker processes on this machine) or the address of a running "
                  "Dask scheduler (tcp://host:8786)")
#: The install command named by the error when dask.distributed is missing.
DASK_EXTRA = 'pip install "gpff_opt[dask]"'

_ADDRESS = re.compile(r"^[a-z]+://\S+$|^[A-Za-z0-9._\-\[\]]+:\d+$")  # tcp://host:port, host:port


def is_dask_client(obj: Any) -> bool:
    """True for a ``distributed.Client`` (duck-typed: ``map``, ``submit``, ``gather``, ``scheduler_info``)."""
    return all(callable(getattr(obj, name, None)) for name in ("map", "submit", "gather", "scheduler_info"))


def as_mapper(map_fn: Any = None) -> Callable[[Callable, Sequence], list]:
    """One ``mapper(function, items) -> list`` (results in the order of ``items``) from what a
    caller passes as ``map_fn``.

    Parameters
    ----------
    map_fn : None, callable, executor or Dask client
        None: the builtin :func:`map`, serial. A Dask ``Client``: ``client.map(function, items,
        pure=False)`` then ``client.gather`` (one task per item on the cluster's workers). Any
        other object with ``map`` and ``submit`` (``concurrent.futures.ProcessPoolExecutor``,
        ``ThreadPoolExecutor``, ``loky``, ``mpi4py.futures``): its ``map``. A callable with the
        signature of the builtin ``map``: itself.

    Returns
    -------
    callable
        ``mapper(function, items) -> list``.

    Notes
    -----
    Each item is computed independently, so a distributed run equals the serial one only if
    ``function(item)`` depends on ``item`` alone: a simulator whose noise generator is shared
    across positions (consumed in order when serial) gives every worker a copy of the same
    generator state instead — reproducible, but not the serial noise sequence. Give every
    position its own generator (e.g. seeded from the position) where serial and distributed
    runs must agree bit for bit.
    """
    if map_fn is None:
        return lambda f, items: list(map(f, items))
    if is_dask_client(map_fn):
        client = map_fn

        def dask_map(f, items):
            items = list(items)
            if not items:
                return []
            return list(client.gather(client.map(f, items, pure=False)))

        return dask_map
    if callable(getattr(map_fn, "map", None)) and callable(getattr(map_fn, "submit", None)):
        executor = map_fn
        return lambda f, items: list(executor.map(f, list(items)))
    if callable(map_fn):
        return lambda f, items: list(map_fn(f, items))
    raise InputTypeError(f"map_fn: expected None, a map-like callable, an executor with map/submit or a Dask "
                         f"Client, got {type(map_fn).__name__}")


def parse_scheduler(text: Any, option: str = "--scheduler") -> tuple[str, Any]:
    """Check a scheduler spec without importing dask: ``("local", N)`` or ``("address", text)``.

    Raises
    ------
    InputError
        ``local`` without a worker count ≥ 1, or text that is no scheduler address.
    InputTypeError
        ``text`` is not a string.
    """
    if not isinstance(text, str):
        raise InputTypeError(f"{option}: expected a string, {SCHEDULER_HELP}; got {type(text).__name__}")
    s = text.strip()
    if s == "local" or s.startswith("local:"):
        n = s[len("local:"):] if s.startswith("local:") else ""
        if not n.isdigit() or int(n) < 1:
            raise InputError(f"{option} {text!r}: expected local:N with N ≥ 1 worker processes, e.g. local:2")
        return "local", int(n)
    if not s or not _ADDRESS.match(s):
        raise InputError(f"{option} {text!r}: expected {SCHEDULER_HELP}")
    return "address", s


def import_distributed(option: str = "--scheduler"):
    """``import distributed``, or a one-line :class:`ExtraNotInstalledError` naming the extra."""
    try:
        import distributed
    except ImportError as exc:
        raise ExtraNotInstalledError(f"{option}: running on Dask needs the optional dask extra: {DASK_EXTRA} "
                                     f"({exc})") from None
    return distributed


#: Dask configuration (scoped, :func:`dask.config.set`) under which ``local:N`` starts its
#: workers.  Dask's nanny spawns workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (its
#: ``distributed.nanny.pre-spawn-environ`` default, meant to let the worker's memory monitor see
#: freed memory): glibc then hands every freed block above 64 kB back to the kernel and maps it
#: again on the next allocation.  The diagnosis and the ILCBF/GP loops allocate and free arrays of
#: that size all the time: six quick diagnosis cases took 9.6–9.8 s of CPU time with it against
#: 4.9–5.1 s without (system time 4.3 s against 0.2 s; ``benchmarks/README.md``, issue #16).
#: ``None`` removes the variable (Dask's documented way to unset a pre-spawn variable); the BLAS
#: thread variables (1) are kept.
LOCAL_WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}


@contextlib.contextmanager
def _environ_restored() -> Iterator[None]:
    """Restore ``os.environ`` on leaving the block.

    Dask's nanny writes its pre-spawn variables (``OMP_NUM_THREADS=1`` and the like) into the
    environment of the process that starts the workers — the caller's — before spawning each
    worker.  A library must not leave that behind, so ``local:N`` starts its cluster inside this
    block and the caller's environment is as it was once the workers are up (and again at the end).
    """
    before = dict(os.environ)
    try:
        yield
    finally:
        for key in [k for k in os.environ if k not in before]:
            del os.environ[key]
        for key, val in before.items():
            if os.environ.get(key) != val:
                os.environ[key] = val


@contextlib.contextmanager
def open_scheduler(scheduler: Any, *, timeout: float = 5.0, option: str = "--scheduler") -> Iterator[Any]:
    """A connected Dask ``Client`` for the ``with`` block (None when ``scheduler`` is None).

    Parameters
    ----------
    scheduler : None, str or Client
        None: no cluster (the caller runs serially). ``"local:N"``: a ``LocalCluster`` of N
        worker processes with one thread each, started here and shut down at the end of the
        block. Another string: the address of a running scheduler; the block connects to it
        and disconnects at its end, leaving the cluster running. A ``Client``: used as it is
        (not closed).
    timeout : float
        Seconds to wait for a scheduler to answer and for its first worker (s).
    option : str
        The option or argument named in error messages.

    Yields
    ------
    Client or None

    Raises
    ------
    ExtraNotInstalledError
        dask.distributed is not installed (the message names the ``[dask]`` extra).
    SchedulerError
        No scheduler answered at the address within ``timeout`` s, or it has no worker.
    InputError
        ``scheduler`` is no scheduler spec (:func:`parse_scheduler`).

    Notes
    -----
    Dask's nanny starts worker processes with ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
    ``OPENBLAS_NUM_THREADS`` set to 1 (its ``distributed.nanny.pre-spawn-environ`` default);
    the tasks of :mod:`gpff_opt.sweep` also run inside :func:`gpff_opt.gp.blas_threads` ``(1)``,
    which holds on workers started any other way.  ``local:N`` starts its workers without Dask's
    ``MALLOC_TRIM_THRESHOLD_`` (:data:`LOCAL_WORKER_CONFIG`: it doubled the CPU time of a
    diagnosis) and leaves the caller's ``os.environ`` as it found it.  Workers started by hand
    for a remote scheduler take the same setting from their Dask configuration
    (``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_: null`` in a YAML file of
    ``~/.config/dask/``) or by running ``dask worker --no-nanny``.
    """
    if scheduler is None:
        yield None
        return
    if is_dask_client(scheduler):
        yield scheduler
        return
    kind, value = parse_scheduler(scheduler, option)
    distributed = import_distributed(option)
    if kind == "local":
        import dask

        with contextlib.ExitStack() as stack:
            stack.enter_context(_environ_restored())
            with dask.config.set(LOCAL_WORKER_CONFIG), _environ_restored():
                cluster = stack.enter_context(distributed.LocalCluster(
                    n_workers=value, threads_per_worker=1, processes=True, dashboard_address=None,
                    silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster))
            logger.info("dask: LocalCluster of %d worker processes at %s", value, cluster.scheduler_address)
            yield client
        return
    try:
        client = distributed.Client(value, timeout=f"{float(timeout)}s")
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"{option} {value!r}: no Dask scheduler answered within {float(timeout):g} s "
                             f"({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    except Exception as exc:  # something answered, but not in Dask's protocol (a proxy, another service)
        raise SchedulerError(f"{option} {value!r}: what answered there is not a Dask scheduler "
                             f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=float(timeout))
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"{option} {value!r}: the scheduler answered but has no worker after "
                                 f"{float(timeout):g} s (start some with `dask worker {value}`)") from exc
        logger.info("dask: connected to %s (%d workers)", value, cluster_info(client)["n_workers"])
        yield client
    finally:
        client.close()


def cluster_info(client: Any) -> dict:
    """Workers of a Dask client's cluster: ``{"n_workers", "n_threads", "workers": [address, …]}``."""
    if client is None:
        return {"n_workers": 1, "n_threads": 1, "workers": ["serial (this process)"]}
    info = client.scheduler_info(n_workers=-1) if _takes_n_workers(client) else client.scheduler_info()
    workers = info.get("workers", {})
    return {"n_workers": len(workers), "n_threads": int(sum(w.get("nthreads", 1) for w in workers.values())),
            "workers": sorted(workers)}


def _takes_n_workers(client: Any) -> bool:
    import inspect

    try:
        return "n_workers" in inspect.signature(client.scheduler_info).parameters
    except (TypeError, ValueError):  # pragma: no cover - a client without a signature
        return False
