"""Progress bars of long library calls, made by one factory that the application chooses.

Library code makes every bar with :func:`progress_bar` and never imports tqdm itself::

    with progress_bar(len(views), "views", "view") as bar:
        for view in views:
            ...
            bar.update(1)

What a bar looks like is up to whoever runs the library. By default (:func:`tqdm_progress`)
it is a tqdm bar on stderr, which tqdm shows on a terminal only (``disable=None``). The
``edgeparts`` command sets its own factory while a command runs (a plain line every few
seconds when stderr is a log file, nothing with ``--quiet``), and so can any caller::

    with use_progress(SilentProgress):
        rank_parts(...)  # no bars

A factory is a callable ``factory(*, total, desc, unit, initial) -> bar`` (a
:class:`ProgressFactory`), and a bar anything with tqdm's ``update(n)``, ``close()`` and
context manager (a :class:`ProgressBar`); tqdm's class itself is one.

The factory is held in a :class:`contextvars.ContextVar`: :func:`use_progress` sets it for
its block in the current thread (or asyncio task) only, and restores the previous one when
the block ends, also on an exception. A thread started inside the block starts with the
default factory (run it in ``contextvars.copy_context()`` to hand the factory on). Bars are
made in the process that calls the library: :func:`edgeparts.parallel.run_tasks` makes its
bar in the caller and advances it as results arrive, never in a worker.
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
from collections.abc import Iterator
from typing import Any, Protocol

from edgeparts.errors import InputError

__all__ = [
    "ProgressBar",
    "ProgressFactory",
    "SilentProgress",
    "progress_bar",
    "tqdm_progress",
    "use_progress",
]


class ProgressBar(Protocol):
    """A progress bar: tqdm's ``update`` and ``close``, and a context manager that closes it."""

    def update(self, n: int = 1) -> object:
        """Count ``n`` more items done."""

    def close(self) -> None:
        """Finish the bar."""

    def __enter__(self) -> Any:
        """The bar itself."""

    def __exit__(self, *exc_info: object) -> object:
        """Close the bar."""


class ProgressFactory(Protocol):
    """Makes the bars of :func:`progress_bar`: ``factory(*, total, desc, unit, initial)``."""

    def __call__(self, *, total: int | None, desc: str, unit: str, initial: int) -> ProgressBar:
        """A new bar counting ``unit`` up to ``total`` (None: unknown), ``initial`` done."""


class SilentProgress:
    """A bar that shows nothing (the factory of ``edgeparts --quiet``); it only counts.

    Parameters
    ----------
    total : int or None
    desc : str
    unit : str
    initial : int

    Attributes
    ----------
    n : int
        Items counted, from ``initial``.
    closed : bool
        Whether :meth:`close` was called.
    """

    def __init__(
        self, *, total: int | None = None, desc: str = "", unit: str = "it", initial: int = 0
    ) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.n = initial
        self.closed = False

    def update(self, n: int = 1) -> None:
        """Count ``n`` more items done."""
        self.n += n

    def close(self) -> None:
        """Mark the bar closed."""
        self.closed = True

    def __enter__(self) -> SilentProgress:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def tqdm_progress(
    *,
    total: int | None,
    desc: str,
    unit: str,
    initial: int = 0,
    bar_class: type[Any] | None = None,
) -> ProgressBar:
    """The default factory: a one-line tqdm bar on stderr, shown only if it is a terminal.

    ``disable=None`` lets tqdm hide the bar where stderr is not a terminal (a log file, a
    pipe), so library calls print nothing there unless the application chose another
    factory. The stream is ``sys.stderr`` at the time the bar is made. ``bar_class``: a
    ``tqdm.tqdm`` subclass to make instead (the CLI's log-line bar), same arguments.
    """
    if bar_class is None:
        from tqdm import tqdm  # tqdm imports in tens of ms: only for a bar

        bar_class = tqdm
    bar: ProgressBar = bar_class(
        total=total,
        initial=initial,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=None,
        dynamic_ncols=True,
    )
    return bar


_FACTORY: contextvars.ContextVar[ProgressFactory] = contextvars.ContextVar(
    "edgeparts_progress_factory", default=tqdm_progress
)


def progress_bar(
    total: int | None, desc: str | None, unit: str = "it", *, initial: int = 0
) -> ProgressBar:
    """A progress bar made by the current factory (:func:`use_progress`; tqdm by default).

    Parameters
    ----------
    total : int or None
        The count at which the work is done; None if it is not known.
    desc : str or None
        The bar's description. None makes no bar: a :class:`SilentProgress`, without
        asking the factory, for library functions whose ``progress=None`` means "no bar".
    unit : str, default "it"
        What is counted ("task", "view").
    initial : int, default 0
        Items done already (e.g. tasks resumed from a checkpoint).

    Returns
    -------
    ProgressBar
        ``update(n)`` counts, ``close()`` finishes; as a context manager it closes on exit.
    """
    if desc is None:
        return SilentProgress(total=total, desc="", unit=unit, initial=initial)
    return _FACTORY.get()(total=total, desc=desc, unit=unit, initial=initial)


@contextlib.contextmanager
def use_progress(factory: ProgressFactory) -> Iterator[None]:
    """Make :func:`progress_bar` use ``factory`` for the duration of the block.

    Only in the current thread (or asyncio task): the factory is a context variable. The
    previous factory is restored when the block ends, also on an exception; blocks nest.

    Parameters
    ----------
    factory : ProgressFactory
        ``factory(*, total, desc, unit, initial) -> bar``, e.g. :class:`SilentProgress`,
        :func:`tqdm_progress` or ``tqdm.tqdm`` itself.

    Raises
    ------
    InputError
        A ``factory`` that is not callable.
    """
    if not callable(factory):
        msg = (
            "Expected a progress factory, a callable factory(*, total, desc, unit, initial) "
            f"that returns a bar, got {type(factory).__name__}."
        )
        raise InputError(msg)
    token = _FACTORY.set(factory)
    try:
        yield
    finally:
        _FACTORY.reset(token)
