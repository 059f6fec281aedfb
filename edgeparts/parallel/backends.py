"""Where the tasks of :func:`edgeparts.parallel.run_tasks` run.

- :func:`_run_serial`: in this process, one after the other, nothing pickled.
- :func:`_run_pool`: a :class:`~concurrent.futures.ProcessPoolExecutor` of "spawn"
  processes (safe next to threads and numba), each with ``shared`` sent once through the
  pool initializer and its numeric libraries on one thread.
- :func:`_run_dask`: the workers of a Dask cluster, ``shared`` scattered to each once.

Each delivers every result to ``deliver(index, result)`` in this process, as it finishes,
and re-raises the first task error with a note naming the task.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.context
import os
import pickle
import re
import signal
import threading
import uuid
import warnings
from collections.abc import Callable, Collection
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import TYPE_CHECKING, Any, TypeVar, cast

import numpy as np

from edgeparts.errors import InputError
from edgeparts.parallel.scheduler import _START_SCHEDULER

if TYPE_CHECKING:
    from distributed import Client

__all__: list[str] = []

T = TypeVar("T")
R = TypeVar("R")


# Every worker process runs its numeric libraries on one thread: N workers x M threads
# would oversubscribe the cores. These are set in the environment the worker starts with,
# so they hold before it imports numpy (OpenBLAS/MKL read them once, at load).
_WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
_ENV_LOCK = threading.Lock()

# The worker's copy of ``shared``, set once by the pool initializer.
_worker_shared: Any = None


def _note(err: BaseException, index: int, n: int) -> None:
    err.add_note(f"(raised by task {index} of {n} in edgeparts.parallel.run_tasks)")


def _run_serial(
    fn: Callable[[Any, T, np.random.SeedSequence], R],
    tasks: list[T],
    todo: list[int],
    shared: Any,
    seeds: list[np.random.SeedSequence],
    deliver: Callable[[int, R], None],
) -> None:
    for i in todo:
        try:
            result = fn(shared, tasks[i], seeds[i])
        except Exception as err:
            _note(err, i, len(tasks))
            raise
        deliver(i, result)


# --- local processes ---------------------------------------------------------------------


class _WorkerProcess(multiprocessing.context.SpawnProcess):
    """A spawn process that starts with the one-thread environment of ``_WORKER_ENV``."""

    def start(self) -> None:
        # The child copies this process's environment when it is executed, so set the
        # variables for the moment of the start only (under a lock, restored after).
        with _ENV_LOCK:
            saved = {name: os.environ.get(name) for name in _WORKER_ENV}
            os.environ.update(_WORKER_ENV)
            try:
                super().start()
            finally:
                for name, value in saved.items():
                    if value is None:
                        os.environ.pop(name, None)
                    else:
                        os.environ[name] = value


class _WorkerContext(multiprocessing.context.SpawnContext):
    Process = _WorkerProcess


def _init_worker(shared: Any) -> None:
    """Pool initializer: runs once in each worker, before its first task."""
    global _worker_shared
    # Ctrl-C reaches the whole process group; the main process handles it and stops us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(_WORKER_ENV)
    with contextlib.suppress(ImportError):
        import threadpoolctl

        threadpoolctl.threadpool_limits(limits=1)
    parent = multiprocessing.parent_process()
    if parent is not None:
        # Exit if the main process dies (SIGKILL, OOM): the pool cannot tell us any more,
        # and a worker blocked on its task queue would otherwise live on forever.
        def exit_with_parent() -> None:
            parent.join()
            os._exit(1)

        threading.Thread(
            target=exit_with_parent, name="edgeparts-parent-watch", daemon=True
        ).start()
    _worker_shared = shared


def _call_in_worker(fn: Callable[[Any, T, np.random.SeedSequence], R], task: T, seed: Any) -> R:
    return fn(_worker_shared, task, seed)


def _check_picklable(fn: object) -> None:
    try:
        pickle.dumps(fn)
    except Exception as err:
        name = getattr(fn, "__qualname__", type(fn).__name__)
        msg = (
            f"With workers > 1, fn must be picklable: a function defined at the top level of "
            f"a module, not a lambda or a nested function; {name} is not ({err})."
        )
        raise InputError(msg) from err


def _run_pool(
    fn: Callable[[Any, T, np.random.SeedSequence], R],
    tasks: list[T],
    todo: list[int],
    shared: Any,
    seeds: list[np.random.SeedSequence],
    workers: int,
    deliver: Callable[[int, R], None],
) -> None:
    _check_picklable(fn)
    executor = ProcessPoolExecutor(
        max_workers=min(workers, len(todo)),
        mp_context=_WorkerContext(),
        initializer=_init_worker,
        initargs=(shared,),
    )
    futures: dict[Future[R], int] = {}
    try:
        for i in todo:
            futures[executor.submit(_call_in_worker, fn, tasks[i], seeds[i])] = i
        for future in as_completed(futures):
            i = futures[future]
            try:
                result = future.result()
            except Exception as err:
                _note(err, i, len(tasks))
                raise
            deliver(i, result)
    except BaseException:
        _stop_pool(executor, futures)
        raise
    executor.shutdown(wait=True)


def _stop_pool(executor: ProcessPoolExecutor, futures: Collection[Future[Any]]) -> None:
    """Cancel what has not started and stop the workers now, without waiting for tasks."""
    for future in futures:
        future.cancel()
    # The running tasks cannot be cancelled; terminate their processes so that shutdown
    # does not wait for them (finished work has been delivered; the rest is lost).
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(timeout=5)
    executor.shutdown(wait=True)


# --- Dask --------------------------------------------------------------------------------


def _connect(address: str, timeout: float) -> Client:
    from distributed import Client

    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as err:
        msg = (
            f"Cannot reach the Dask scheduler at {address} within {timeout:g} s ({err}); "
            f"{_START_SCHEDULER}, then pass its address."
        )
        raise InputError(msg) from err


def _run_dask(
    fn: Callable[[Any, T, np.random.SeedSequence], R],
    tasks: list[T],
    todo: list[int],
    shared: Any,
    seeds: list[np.random.SeedSequence],
    scheduler: str | os.PathLike[str] | Client,
    address: str | None,
    deliver: Callable[[int, R], None],
    timeout: float,
) -> None:
    from distributed import as_completed as dask_as_completed

    client = _connect(address, timeout) if address is not None else cast("Client", scheduler)
    futures: list[Any] = []
    try:
        if not todo:
            return
        if not client.scheduler_info().get("workers"):
            warnings.warn(
                f"The Dask scheduler at {client.scheduler.address} has no workers yet; the "
                "tasks wait until one joins (`dask worker ADDRESS`).",
                stacklevel=3,
            )
        # A list, so that a shared list or dict is one object, not scattered item by item.
        [shared_future] = client.scatter([shared], broadcast=True, hash=False)
        run = uuid.uuid4().hex[:12]
        name = re.sub(r"[^A-Za-z0-9_]", "_", getattr(fn, "__name__", "task"))
        index_of: dict[str, int] = {}
        for i in todo:
            key = f"edgeparts-{name}-{run}-{i}"
            futures.append(
                client.submit(fn, shared_future, tasks[i], seeds[i], key=key, pure=False)
            )
            index_of[key] = i
        for future in dask_as_completed(futures, loop=client.loop):
            i = index_of[future.key]
            try:
                result = future.result()
            except Exception as err:
                _note(err, i, len(tasks))
                raise
            deliver(i, result)
            future.release()
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(futures)
        raise
    finally:
        futures.clear()
        if address is not None:
            with contextlib.suppress(Exception):
                client.close()
