"""Tests of edgeparts.parallel: backends agree bitwise, errors, checkpoints, kill and resume."""

from __future__ import annotations

import io
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from repo_paths import ROOT

from edgeparts.errors import FileFormatError, InputError
from edgeparts.parallel import ResultStore, run_tasks, task_seeds
from edgeparts.progress import use_progress

HERE = Path(__file__).resolve().parent
KEY = {"seed": 7, "bandwidth": 0.01, "objects": ["mug", "pan"]}


# Task functions live at the top level so that worker processes can import them.


def draw(shared, task, seed):
    """Float draws that depend on the shared data, the task and its seed only."""
    rng = np.random.default_rng(seed)
    return shared["offset"] + rng.normal(size=task) * rng.uniform(0.5, 2.0)


def where_and_what(shared, task, seed):
    """The worker's pid, the identity of its shared object, and its thread settings."""
    env = {name: os.environ.get(name) for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return os.getpid(), id(shared), env, draw(shared, task, seed)


def fail_on_three(shared, task, seed):
    """Fails on the task whose value is 3; the others sleep for shared["sleep"] seconds."""
    if task == 3:
        msg = "bad part"
        raise ValueError(msg)
    time.sleep(shared["sleep"])
    return task


def sleep_for(shared, task, seed):
    time.sleep(task)
    return task


def checkpointed_draw(shared, task, seed):
    time.sleep(shared["sleep"])
    return os.getpid(), draw(shared, task, seed)


def checkpointed_run(directory, n, workers, sleep):
    """The job the kill-and-resume test interrupts: tasks checkpointed to a store."""
    store = ResultStore(directory, KEY)

    def save(index, result):
        pid, values = result
        store.write(index, {"values": values}, {"pid": pid})

    return run_tasks(
        checkpointed_draw,
        [3 + i % 4 for i in range(n)],
        shared={"offset": 1.5, "sleep": sleep},
        seeds=task_seeds(KEY["seed"], n),
        workers=workers,
        skip=store.completed(),
        on_result=save,
    )


SHARED = {"offset": 1.5}
TASKS = [3, 1, 4, 1, 5, 9, 2, 6]


def assert_same_draws(got, expected):
    assert sorted(got) == sorted(expected)
    for index, values in expected.items():
        assert np.array_equal(got[index], values), index


@pytest.fixture(scope="module")
def serial_draws():
    return run_tasks(draw, TASKS, shared=SHARED, seeds=task_seeds(11, len(TASKS)))


@pytest.fixture(scope="module")
def dask_cluster():
    import distributed  # a required dependency (dask[distributed])

    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    )
    client = distributed.Client(cluster, set_as_default=False)
    yield cluster, client
    client.close()
    cluster.close()


# --- task_seeds ------------------------------------------------------------------------


def test_task_seeds_spawn_from_the_run_seed():
    seeds = task_seeds(42, 5)
    expected = np.random.SeedSequence(42).spawn(5)
    assert [s.spawn_key for s in seeds] == [s.spawn_key for s in expected]
    assert [s.entropy for s in seeds] == [42] * 5
    assert np.array_equal(seeds[3].generate_state(4), expected[3].generate_state(4))
    assert task_seeds(0, 0) == []


@pytest.mark.parametrize(
    ("seed", "n", "match"),
    [
        (-1, 3, "seed as an int >= 0, got -1"),
        (1.5, 3, r"seed as an int >= 0, got 1\.5"),
        (True, 3, "seed as an int >= 0, got True"),
        (1, -2, "number of tasks as an int >= 0, got -2"),
        (1, "3", "number of tasks as an int >= 0, got '3'"),
    ],
)
def test_task_seeds_rejects_bad_input(seed, n, match):
    with pytest.raises(InputError, match=match):
        task_seeds(seed, n)


# --- run_tasks: one result whatever runs it ---------------------------------------------


def test_serial_results_follow_the_task_seeds(serial_draws):
    seeds = task_seeds(11, len(TASKS))
    assert list(serial_draws) == list(range(len(TASKS)))
    for i, task in enumerate(TASKS):
        assert np.array_equal(serial_draws[i], draw(SHARED, task, seeds[i]))
    # Distinct seeds per task: equal sizes, different draws.
    assert not np.array_equal(serial_draws[1], serial_draws[3])


def test_worker_processes_give_the_serial_results(serial_draws):
    parent_env = {
        name: os.environ.get(name) for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    }
    calls = []
    results = run_tasks(
        where_and_what,
        TASKS,
        shared=SHARED,
        seeds=task_seeds(11, len(TASKS)),
        workers=2,
        on_result=lambda i, r: calls.append((i, os.getpid(), threading.get_ident())),
    )
    assert_same_draws({i: r[3] for i, r in results.items()}, serial_draws)
    # on_result: once per task, here in the main thread of the main process.
    assert sorted(i for i, _, _ in calls) == list(range(len(TASKS)))
    assert {(pid, ident) for _, pid, ident in calls} == {(os.getpid(), threading.get_ident())}
    # Tasks ran in other processes, each holding one copy of shared for all its tasks.
    ids_by_pid: dict[int, set[int]] = {}
    for pid, ident, env, _ in results.values():
        ids_by_pid.setdefault(pid, set()).add(ident)
        assert env == {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    assert os.getpid() not in ids_by_pid
    assert 1 <= len(ids_by_pid) <= 2
    assert all(len(ids) == 1 for ids in ids_by_pid.values())
    assert {name: os.environ.get(name) for name in env} == parent_env  # restored here


def test_dask_cluster_gives_the_serial_results(dask_cluster, serial_draws):
    cluster, client = dask_cluster
    seeds = task_seeds(11, len(TASKS))
    by_address = run_tasks(
        where_and_what, TASKS, shared=SHARED, seeds=seeds, scheduler=cluster.scheduler_address
    )
    assert_same_draws({i: r[3] for i, r in by_address.items()}, serial_draws)
    ids_by_pid: dict[int, set[int]] = {}
    for pid, ident, _, _ in by_address.values():
        ids_by_pid.setdefault(pid, set()).add(ident)
    assert os.getpid() not in ids_by_pid
    assert all(len(ids) == 1 for ids in ids_by_pid.values())  # scattered once per worker

    calls = []
    by_client = run_tasks(
        draw,
        TASKS,
        shared=SHARED,
        seeds=seeds,
        scheduler=client,
        skip={0, 5},
        on_result=lambda i, r: calls.append((i, os.getpid())),
    )
    assert_same_draws(by_client, {i: v for i, v in serial_draws.items() if i not in {0, 5}})
    assert sorted(calls) == [(i, os.getpid()) for i in (1, 2, 3, 4, 6, 7)]
    assert client.status == "running"  # a client passed in stays open


def test_dask_task_error_reaches_the_caller_with_its_index(dask_cluster):
    _, client = dask_cluster
    with pytest.raises(ValueError, match="bad part") as info:
        run_tasks(
            fail_on_three,
            list(range(6)),
            shared={"sleep": 0.0},
            seeds=task_seeds(0, 6),
            scheduler=client,
        )
    assert any("task 3 of 6" in note for note in info.value.__notes__)
    assert run_tasks(draw, [2], shared=SHARED, seeds=task_seeds(0, 1), scheduler=client)


def test_dask_keyboard_interrupt_cancels_the_rest(dask_cluster):
    _, client = dask_cluster
    delivered = []

    def interrupt(index, result):
        delivered.append(index)
        raise KeyboardInterrupt

    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_tasks(
            sleep_for,
            [0.05, 1.0, 1.0, 1.0, 1.0],
            seeds=task_seeds(0, 5),
            scheduler=client,
            on_result=interrupt,
        )
    assert delivered == [0]
    assert time.monotonic() - start < 0.9
    deadline = time.monotonic() + 5
    while any(keys for keys in client.processing().values()):
        assert time.monotonic() < deadline, client.processing()
        time.sleep(0.05)


def test_skip_runs_only_the_rest(serial_draws):
    seeds = task_seeds(11, len(TASKS))
    calls = []
    results = run_tasks(
        draw,
        TASKS,
        shared=SHARED,
        seeds=seeds,
        skip={0, 2, 7},
        on_result=lambda i, r: calls.append(i),
    )
    assert list(results) == [1, 3, 4, 5, 6]
    assert calls == [1, 3, 4, 5, 6]
    assert_same_draws(results, {i: serial_draws[i] for i in results})
    every = set(range(len(TASKS)))
    assert run_tasks(draw, TASKS, shared=SHARED, seeds=seeds, skip=every, workers=2) == {}


def test_progress_bar_counts_skipped_tasks_as_done(monkeypatch, capsys):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    run_tasks(draw, TASKS, shared=SHARED, seeds=task_seeds(1, 8), skip={0, 1, 2}, progress="parts")
    text = terminal.getvalue()
    assert "parts" in text
    assert "3/8" in text
    assert "8/8" in text
    assert "\n" not in text.rstrip("\n")  # one line, redrawn with carriage returns
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("workers", [1, 2])
def test_the_bar_comes_from_the_progress_factory_and_lives_in_the_caller(workers):
    # Made once, here, by edgeparts.progress's current factory, and advanced here as each
    # result is delivered: the workers make no bar.
    made = []

    class Bar:
        def __init__(self, **kwargs):
            self.kwargs, self.updates, self.closed = kwargs, 0, False
            self.thread = threading.get_ident()
            made.append(self)

        def update(self, n=1):
            assert threading.get_ident() == self.thread
            self.updates += n

        def close(self):
            self.closed = True

        def __enter__(self):
            return self

        def __exit__(self, *exc_info):
            self.close()

    seeds = task_seeds(1, 8)
    with use_progress(Bar):
        run_tasks(draw, TASKS, shared=SHARED, seeds=seeds, skip={0, 1, 2}, workers=workers)
        assert made == []  # no description, no bar
        run_tasks(
            draw, TASKS, shared=SHARED, seeds=seeds, skip={0, 1, 2}, workers=workers, progress="p"
        )
    [bar] = made
    assert bar.kwargs == {"total": 8, "desc": "p", "unit": "task", "initial": 3}
    assert (bar.updates, bar.closed) == (5, True)


# --- run_tasks: errors and interruptions ------------------------------------------------


@pytest.mark.parametrize("workers", [1, 2])
def test_task_error_reaches_the_caller_with_its_index(workers):
    delivered = []
    start = time.monotonic()
    with pytest.raises(ValueError, match="bad part") as info:
        run_tasks(
            fail_on_three,
            [0, 3, 1, 2, 4, 5, 6, 7],
            shared={"sleep": 0.0 if workers == 1 else 5.0},
            seeds=task_seeds(0, 8),
            workers=workers,
            on_result=lambda i, r: delivered.append(i),
        )
    assert any("task 1 of 8" in note for note in info.value.__notes__)
    if workers == 1:
        assert delivered == [0]
    else:
        # Task 0, still sleeping, was stopped rather than waited for.
        assert delivered == []
        assert time.monotonic() - start < 4.0


# CPython 3.11's pool manager thread may raise InvalidStateError when it marks an already
# cancelled future broken after its workers are terminated; the interrupt still works.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_keyboard_interrupt_stops_the_workers_without_waiting():
    delivered = []

    def interrupt_after_two(index, result):
        delivered.append(index)
        if len(delivered) == 2:
            raise KeyboardInterrupt

    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_tasks(
            sleep_for,
            [0.1, 0.1, 30.0, 30.0, 0.1, 0.1],
            seeds=task_seeds(0, 6),
            workers=2,
            on_result=interrupt_after_two,
        )
    assert sorted(delivered) == [0, 1]
    assert time.monotonic() - start < 10.0  # not the 30 s of the running tasks


def test_serial_keyboard_interrupt_keeps_delivered_results():
    delivered = []

    def interrupt_after_one(index, result):
        delivered.append(index)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tasks(draw, TASKS, shared=SHARED, seeds=task_seeds(0, 8), on_result=interrupt_after_one)
    assert delivered == [0]


def _free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"workers": 0}, "workers as an int >= 1, got 0"),
        ({"workers": 2.0}, r"workers as an int >= 1, got 2\.0"),
        ({"workers": True}, "workers as an int >= 1, got True"),
        (
            {"scheduler": "localhost"},
            "tcp://HOST:PORT or HOST:PORT, got 'localhost'.*dask scheduler",
        ),
        ({"scheduler": "http://host:8786"}, "tcp://HOST:PORT or HOST:PORT, got 'http://host:8786'"),
        ({"scheduler": "tcp://host:99999"}, "got 'tcp://host:99999'"),
        ({"scheduler": 8786}, "address string .* or a distributed.Client, got int"),
        ({"seeds": task_seeds(0, 2)}, r"one seed per task \(3\), got 2"),
        ({"seeds": [1, 2, 3]}, "SeedSequences from task_seeds\\(\\), got int at index 0"),
        ({"skip": {3}}, r"skip to hold task indices in \[0, 3\), got 3"),
        ({"connect_timeout": 0}, "connect_timeout as a number of seconds > 0"),
    ],
)
def test_bad_options_raise_input_error(options, match):
    kwargs = {"seeds": task_seeds(0, 3), **options}
    with pytest.raises(InputError, match=match):
        run_tasks(draw, [1, 2, 3], shared=SHARED, **kwargs)


def test_unreachable_scheduler_says_how_to_start_one():
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(
        InputError,
        match=rf"Cannot reach the Dask scheduler at {address} within 1 s.*`dask scheduler`",
    ):
        run_tasks(
            draw,
            [1],
            shared=SHARED,
            seeds=task_seeds(0, 1),
            scheduler=address[6:],
            connect_timeout=1,
        )


def test_workers_need_a_picklable_function():
    with pytest.raises(InputError, match=r"fn must be picklable.*not a lambda"):
        run_tasks(lambda s, t, r: t, [1, 2], seeds=task_seeds(0, 2), workers=2)


# --- ResultStore ------------------------------------------------------------------------


def test_store_round_trip(tmp_path):
    store = ResultStore(tmp_path / "run", KEY)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text(encoding="utf-8"))
    assert manifest == {"schema": "edgeparts.result_store", "version": 2, "key": KEY}
    assert store.completed() == set()
    rng = np.random.default_rng(3)
    written = {i: {"values": rng.normal(size=(i + 1, 3)), "ids": np.arange(i)} for i in (0, 4, 12)}
    for i, arrays in written.items():
        path = store.write(i, arrays, {"score": 0.25 * i, "name": f"part {i}"})
        assert path.name == f"task-{i:06d}.npz"
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "manifest.json",
        "task-000000.npz",
        "task-000004.npz",
        "task-000012.npz",
    ]
    reopened = ResultStore(tmp_path / "run", dict(KEY))
    assert reopened.completed() == {0, 4, 12}
    meta, arrays = reopened.read(4)
    assert meta == {"score": 1.0, "name": "part 4"}
    assert np.array_equal(arrays["values"], written[4]["values"])
    everything = reopened.read_all()
    assert list(everything) == [0, 4, 12]
    for i, (meta, arrays) in everything.items():
        assert meta["score"] == 0.25 * i
        assert set(arrays) == {"values", "ids"}
        assert np.array_equal(arrays["ids"], written[i]["ids"])
    with pytest.raises(FileFormatError, match="no such file"):
        reopened.read(5)


def test_store_refuses_another_runs_directory(tmp_path):
    ResultStore(tmp_path / "run", KEY)
    with pytest.raises(
        InputError,
        match=(
            r"run holds results of another run: setting 'bandwidth' is 0\.01 there but 0\.02 "
            r"now; rerun with --restart \(restart=True in Python\) to discard them and start "
            r"over, or pass a new directory\."
        ),
    ):
        ResultStore(tmp_path / "run", {**KEY, "bandwidth": 0.02})
    with pytest.raises(InputError, match="setting 'extra' is <missing> there but 1 now"):
        ResultStore(tmp_path / "run", {**KEY, "extra": 1})
    with pytest.raises(InputError, match="key as plain JSON"):
        ResultStore(tmp_path / "other", {"seed": object()})
    (tmp_path / "run" / "manifest.json").write_text("{", encoding="utf-8")
    with pytest.raises(FileFormatError, match=r"manifest\.json is not readable JSON"):
        ResultStore(tmp_path / "run", KEY)


def test_store_refuses_results_without_a_manifest(tmp_path):
    store = ResultStore(tmp_path / "run", KEY)
    store.write(0, {"values": np.zeros(2)})
    (tmp_path / "run" / "manifest.json").unlink()
    with pytest.raises(InputError, match=r"holds task results but no manifest\.json"):
        ResultStore(tmp_path / "run", KEY)


def test_corrupt_task_file_counts_as_not_done(tmp_path):
    store = ResultStore(tmp_path, KEY)
    for i in range(3):
        store.write(i, {"values": np.full(1000, float(i))}, {"i": i})
    path = store.path(1)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # truncated
    store.path(2).write_bytes(b"not a zip file")
    (tmp_path / ".task-000003.npz.0123456789ab.tmp").write_bytes(b"half a write")
    with pytest.warns(UserWarning, match=r"unreadable result file .*task-00000[12]\.npz") as record:
        assert store.completed() == {0}
    assert len(record) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "task-000000.npz"]
    assert list(store.read_all()) == [0]


# --- kill and resume --------------------------------------------------------------------


def _pid_is_gone(pid):
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="utf-8")
    except FileNotFoundError:
        return True
    except OSError:
        return False
    return "\nState:\tZ" in status  # exited; not yet reaped by a non-reaping PID 1


@pytest.mark.skipif(sys.platform != "linux", reason="uses SIGKILL and /proc")
def test_killed_run_resumes_to_the_uninterrupted_results(tmp_path):
    n = 14
    directory = tmp_path / "checkpoints"
    expected = {
        i: values for i, (_, values) in checkpointed_run(tmp_path / "ref", n, 1, 0.0).items()
    }

    code = textwrap.dedent(
        f"""
        import sys
        sys.path[:0] = [{str(HERE)!r}, {str(ROOT / "tests")!r}]
        from test_parallel import checkpointed_run
        if __name__ == "__main__":
            checkpointed_run({str(directory)!r}, {n}, workers=2, sleep=0.2)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while len(list(directory.glob("task-*.npz"))) < 4:
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
            assert time.monotonic() < deadline, "the job wrote no results"
            time.sleep(0.02)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        if child.stderr:
            child.stderr.close()

    store = ResultStore(directory, KEY)
    done = store.completed()
    assert 4 <= len(done) < n
    # The orphaned workers notice that their parent died, and exit.
    worker_pids = {meta["pid"] for meta, _ in store.read_all().values()}
    assert child.pid not in worker_pids
    deadline = time.monotonic() + 10
    while not all(_pid_is_gone(pid) for pid in worker_pids):
        assert time.monotonic() < deadline, f"worker processes {worker_pids} outlived the run"
        time.sleep(0.05)

    resumed = checkpointed_run(directory, n, workers=1, sleep=0.0)
    assert sorted(resumed) == sorted(set(range(n)) - done)
    final = store.read_all()
    assert sorted(final) == list(range(n))
    assert_same_draws({i: arrays["values"] for i, (_, arrays) in final.items()}, expected)
