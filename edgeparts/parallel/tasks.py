"""Reproducible runs of independent tasks: :func:`task_seeds` and :func:`run_tasks`.

:func:`run_tasks` calls ``fn(shared, task, seed)`` once per task and returns the results by
task index. Each task gets its own :class:`numpy.random.SeedSequence` from
:func:`task_seeds` (``SeedSequence(seed).spawn(n)``), so a task's result depends only on its
index, never on the backend (:mod:`edgeparts.parallel.backends`) or the number of workers.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from edgeparts.errors import InputError
from edgeparts.geometry import is_integer
from edgeparts.parallel.backends import _run_dask, _run_pool, _run_serial
from edgeparts.parallel.scheduler import check_scheduler
from edgeparts.progress import progress_bar

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["run_tasks", "task_seeds"]

T = TypeVar("T")
R = TypeVar("R")


def task_seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    """Independent seeds for ``n`` tasks of a run seeded with ``seed``.

    Parameters
    ----------
    seed : int
        The run's seed (``--seed``), >= 0.
    n : int
        The number of tasks, >= 0.

    Returns
    -------
    list of numpy.random.SeedSequence
        ``SeedSequence(seed).spawn(n)``: task ``i`` gets element ``i`` whatever runs it, so
        its draws (``np.random.default_rng(seeds[i])``) do not depend on the backend or the
        number of workers.

    Raises
    ------
    InputError
        A seed or ``n`` that is not an int >= 0.
    """
    if not is_integer(seed) or seed < 0:
        msg = f"Expected the seed as an int >= 0, got {seed!r}."
        raise InputError(msg)
    if not is_integer(n) or n < 0:
        msg = f"Expected the number of tasks as an int >= 0, got {n!r}."
        raise InputError(msg)
    return np.random.SeedSequence(int(seed)).spawn(int(n))


def run_tasks(
    fn: Callable[[Any, T, np.random.SeedSequence], R],
    tasks: Sequence[T],
    *,
    shared: Any = None,
    seeds: Sequence[np.random.SeedSequence],
    workers: int = 1,
    scheduler: str | os.PathLike[str] | Client | None = None,
    on_result: Callable[[int, R], object] | None = None,
    progress: str | None = None,
    skip: Collection[int] = (),
    connect_timeout: float = 10.0,
) -> dict[int, R]:
    """Call ``fn(shared, tasks[i], seeds[i])`` for every task index ``i`` not in ``skip``.

    Parameters
    ----------
    fn : callable
        ``fn(shared, task, seed) -> result``, where ``seed`` is the task's
        :class:`~numpy.random.SeedSequence`; ``fn`` makes its own generator with
        ``np.random.default_rng(seed)``. With ``workers > 1`` or a scheduler it must be
        picklable: a top-level function of an importable module.
    tasks : sequence
        One item per task (picklable, and small: it is sent with each task).
    shared : object, optional
        Read-only data every task needs (models, a dictionary). Sent once per worker, not
        once per task; tasks must not modify it.
    seeds : sequence of numpy.random.SeedSequence
        One per task, from :func:`task_seeds`.
    workers : int, default 1
        1 runs the tasks here, one after the other; N > 1 runs them on up to N local
        "spawn" processes (a single task to run runs here). Ignored when ``scheduler`` is
        given.
    scheduler : str, os.PathLike or distributed.Client, optional
        A Dask scheduler: ``"tcp://HOST:PORT"``, ``"HOST:PORT"``, ``"tls://HOST:PORT"``
        (security from Dask's configuration), a scheduler file ``PATH.json``, or a connected
        client (see :func:`check_scheduler`). A client made here is closed at the end; a
        client passed in stays open.
    on_result : callable, optional
        ``on_result(index, result)``, called in this process as each task finishes, in the
        order they finish; e.g. :meth:`ResultStore.write` to checkpoint it.
    progress : str, optional
        If given, a progress bar with this description, made here (not in the workers) by
        :func:`edgeparts.progress.progress_bar`: by default a one-line tqdm bar on stderr,
        which tqdm turns off when stderr is not a terminal. Skipped tasks count as done.
    skip : collection of int, default ()
        Indices not to run, e.g. :meth:`ResultStore.completed` of an interrupted run.
    connect_timeout : float, default 10.0
        Seconds to wait for the scheduler to answer.

    Returns
    -------
    dict of int to result
        The result of every task that ran, by index, in index order (skipped tasks are not
        in it).

    Raises
    ------
    InputError
        Bad ``workers``, ``scheduler``, ``seeds`` or ``skip``, or a scheduler that does not
        answer within ``connect_timeout``.
    Exception
        The first error raised by a task, re-raised here with a note naming its index; the
        tasks not yet started are cancelled and the workers stopped. KeyboardInterrupt is
        handled the same way; results delivered before it have been through ``on_result``.
    """
    task_list = list(tasks)
    n = len(task_list)
    seed_list = _check_seeds(seeds, n)
    done = _check_skip(skip, n)
    address = check_scheduler(scheduler)
    if scheduler is None and (not is_integer(workers) or workers < 1):
        msg = f"Expected workers as an int >= 1, got {workers!r}."
        raise InputError(msg)
    if not isinstance(connect_timeout, int | float) or not connect_timeout > 0:
        msg = f"Expected connect_timeout as a number of seconds > 0, got {connect_timeout!r}."
        raise InputError(msg)
    todo = [i for i in range(n) if i not in done]
    results: dict[int, R] = {}
    with progress_bar(n, progress, "task", initial=n - len(todo)) as bar:

        def deliver(index: int, result: R) -> None:
            results[index] = result
            if on_result is not None:
                on_result(index, result)
            bar.update(1)

        if scheduler is not None:
            _run_dask(
                fn,
                task_list,
                todo,
                shared,
                seed_list,
                scheduler,
                address,
                deliver,
                float(connect_timeout),
            )
        elif workers == 1 or len(todo) <= 1:
            _run_serial(fn, task_list, todo, shared, seed_list, deliver)
        else:
            _run_pool(fn, task_list, todo, shared, seed_list, int(workers), deliver)
    return {i: results[i] for i in sorted(results)}


def _check_seeds(seeds: Sequence[np.random.SeedSequence], n: int) -> list[Any]:
    seed_list = list(seeds)
    if len(seed_list) != n:
        msg = (
            f"Expected one seed per task ({n}), got {len(seed_list)}; "
            "make them with task_seeds(seed, len(tasks))."
        )
        raise InputError(msg)
    for i, seed in enumerate(seed_list):
        if not isinstance(seed, np.random.SeedSequence):
            msg = (
                f"Expected seeds as numpy SeedSequences from task_seeds(), got "
                f"{type(seed).__name__} at index {i}."
            )
            raise InputError(msg)
    return seed_list


def _check_skip(skip: Collection[int], n: int) -> set[int]:
    done: set[int] = set()
    for index in skip:
        if not is_integer(index) or not 0 <= index < n:
            msg = f"Expected skip to hold task indices in [0, {n}), got {index!r}."
            raise InputError(msg)
        done.add(int(index))
    return done
