"""Progress bars for long loops — off unless a caller turns them on, tqdm only if installed.

Library loops that can take long (ILCBF at many training positions, the wire-bonder test
positions) wrap their iterable in :func:`progress_iter`. By default that returns the iterable
unchanged: the library draws nothing and writes nothing. A caller switches bars on for a scope
with :func:`progress_bars` — the ``gpff`` command does so when its standard error is a terminal
and ``--quiet`` is not given::

    from gpff_opt.progress import progress_bars
    with progress_bars():                 # bars on sys.stderr while the block runs
        learn_at_positions(...)

Bars need ``tqdm`` (``pip install "gpff_opt[progress]"``); without it :func:`progress_bars` is
a no-op and the progress log lines (logger ``gpff_opt``) remain the only progress output.
While bars are shown, log records of the ``gpff_opt`` hierarchy that go to the same stream
should be written through :func:`write_line` so that they do not tear a bar
(the command line's handler does this).
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
from typing import IO, Any, Iterable, Iterator, TypeVar

__all__ = ["progress_bars", "progress_iter", "bars_enabled", "tqdm_available", "write_line"]

T = TypeVar("T")

# None: bars off; otherwise the stream the bars are drawn on (a context variable: threads and
# asyncio tasks started outside the scope see their own setting, nothing global is changed)
_STREAM: contextvars.ContextVar[IO[str] | None] = contextvars.ContextVar("gpff_opt_progress_stream", default=None)


def tqdm_available() -> bool:
    """True if :mod:`tqdm` can be imported."""
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def progress_bars(enabled: bool = True, file: IO[str] | None = None) -> Iterator[bool]:
    """Show progress bars of :func:`progress_iter` loops inside the ``with`` block.

    Parameters
    ----------
    enabled : bool
        False leaves bars off (convenient for ``progress_bars(sys.stderr.isatty())``).
    file : text stream, optional
        Where bars are drawn (default ``sys.stderr`` at the time of each loop).

    Yields
    ------
    bool
        Whether bars are on: ``enabled`` and tqdm installed.
    """
    on = bool(enabled) and tqdm_available()
    token = _STREAM.set((file if file is not None else _StderrProxy()) if on else None)  # type: ignore[arg-type]  # a proxy of sys.stderr
    try:
        yield on
    finally:
        _STREAM.reset(token)


def bars_enabled() -> bool:
    """Whether :func:`progress_iter` draws bars here (inside :func:`progress_bars`, tqdm installed)."""
    return _STREAM.get() is not None


def progress_iter(iterable: Iterable[T], total: int | None = None, desc: str | None = None,
                  unit: str = "it") -> Iterable[T]:
    """``iterable`` itself, or wrapped in a tqdm bar when bars are on (:func:`progress_bars`).

    Parameters
    ----------
    iterable : iterable
        The loop's items.
    total : int, optional
        Number of items (default ``len(iterable)`` when it has one).
    desc : str, optional
        Bar label, e.g. ``"ILCBF positions"``.
    unit : str
        Name of one item (``"position"``, ``"trial"``).

    Returns
    -------
    iterable
        The same items in the same order.
    """
    stream = _STREAM.get()
    if stream is None:
        return iterable
    from tqdm import tqdm

    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=stream, leave=False, dynamic_ncols=True)


def write_line(text: str, file: IO[str] | None = None) -> None:
    """Write one line to ``file`` (default ``sys.stderr``) without tearing an active bar."""
    bars = _STREAM.get()
    if bars is not None and (file is None or file is bars or file is sys.stderr):
        from tqdm import tqdm

        tqdm.write(text, file=bars)  # the bars' own stream object: tqdm clears and redraws them around it
        return
    stream = file if file is not None else sys.stderr
    stream.write(text + "\n")
    stream.flush()


class _StderrProxy:
    """``sys.stderr`` looked up at each write (pytest and notebooks swap it)."""

    def write(self, s: str) -> Any:
        return sys.stderr.write(s)

    def flush(self) -> None:
        sys.stderr.flush()

    def isatty(self) -> bool:
        return sys.stderr.isatty()
