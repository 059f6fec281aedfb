"""Run independent tasks serially, on local processes or on a Dask cluster, reproducibly.

:func:`run_tasks` calls ``fn(shared, task, seed)`` once per task and returns the results by
task index. Each task gets its own :class:`numpy.random.SeedSequence` from
:func:`task_seeds` (``SeedSequence(seed).spawn(n)``), and ``fn`` builds its generator with
``np.random.default_rng(seed)``, so a task's result depends only on its index, never on the
backend or the number of workers:

- ``workers=1`` (the default): in this process, one task after the other, nothing pickled.
- ``workers=N``: a :class:`~concurrent.futures.ProcessPoolExecutor` of N "spawn" processes
  (safe next to threads and numba). ``shared`` goes to each worker once, through the pool
  initializer, and each worker limits its numeric libraries to one thread.
- ``scheduler="tcp://HOST:PORT"`` (or a :class:`distributed.Client`): a Dask cluster, started
  elsewhere with ``dask scheduler`` and ``dask worker tcp://HOST:8786``. ``shared`` is
  scattered to every worker once. See :func:`check_scheduler` for the forms accepted
  (``HOST:PORT``, ``tls://HOST:PORT``, a scheduler file ``PATH.json``). A worker may run
  several tasks at once on its threads (``dask worker`` starts one per core), so ``fn`` must
  be thread-safe: no module-level mutable state shared between its calls.

:class:`ResultStore` makes long jobs resumable: ``on_result`` writes each finished task to a
checkpoint directory as it arrives, and a rerun skips what is already there. Its key holds
the content digests of the inputs (:func:`content_digest`), the version of the job's
results and every setting, so that a rerun on changed inputs is refused instead of resumed
(``restart=True`` discards the results and starts over)::

    store = ResultStore(
        out / "generality",
        key={"inputs": {"model 'mug'": model_digest(mug)}, "seed": seed, "n_parts": n},
    )
    seeds = task_seeds(seed, len(tasks))
    run_tasks(fn, tasks, seeds=seeds, skip=store.completed(),
              on_result=lambda i, r: store.write(i, {"scores": r}, {}))
    results = store.read_all()

With ``workers > 1`` the workers import ``fn`` by its module and name, so ``fn`` (and every
task) must be picklable: a function defined at the top level of a module, not a lambda. A
script that calls :func:`run_tasks` with ``workers > 1`` needs the usual
``if __name__ == "__main__":`` guard, since "spawn" workers import the main module.

- :mod:`edgeparts.parallel.tasks`: :func:`task_seeds` and :func:`run_tasks`.
- :mod:`edgeparts.parallel.backends`: where tasks run (here, local processes, Dask).
- :mod:`edgeparts.parallel.scheduler`: :func:`check_scheduler`, the forms of ``scheduler``.
- :mod:`edgeparts.parallel.store`: :class:`ResultStore`, :func:`adopt_checkpoint`.
- :mod:`edgeparts.parallel.manifest`: a store's ``manifest.json`` and the key checks.
- :mod:`edgeparts.parallel.digest`: :func:`content_digest`.
"""

from edgeparts.parallel.digest import content_digest
from edgeparts.parallel.manifest import STORE_SCHEMA, STORE_VERSION
from edgeparts.parallel.scheduler import check_scheduler
from edgeparts.parallel.store import RESULT_SCHEMA, RESULT_VERSION, ResultStore, adopt_checkpoint
from edgeparts.parallel.tasks import run_tasks, task_seeds

__all__ = [
    "RESULT_SCHEMA",
    "RESULT_VERSION",
    "STORE_SCHEMA",
    "STORE_VERSION",
    "ResultStore",
    "adopt_checkpoint",
    "check_scheduler",
    "content_digest",
    "run_tasks",
    "task_seeds",
]
