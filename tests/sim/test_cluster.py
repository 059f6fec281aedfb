"""Identical results in one process, on a process pool and on a Dask worker with 2 threads.

A plain ``dask worker`` on a 2-core machine runs two tasks at once in one process, on two
threads: anything a task keeps in module state (the PyBullet worlds of
:mod:`edgeparts.sim.simulate`, the V-HACD cache of :mod:`edgeparts.sim.dynamics`) is then
shared by concurrent tasks. Every test here compares bit for bit with a serial run.
Also: the forms of ``--scheduler`` (tcp://, HOST:PORT, tls://, a scheduler file), checked
before any work.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import distributed  # a required dependency (dask[distributed])
import numpy as np
import pytest

from edgeparts import io
from edgeparts.datasets import testbed
from edgeparts.errors import InputError
from edgeparts.parallel import check_scheduler
from edgeparts.parts import rank_parts
from edgeparts.pipelines.cli import main
from edgeparts.sim import dynamics, objects
from edgeparts.sim.experiment import PAPER, ExperimentConfig, run_paper_sim
from edgeparts.sim.simulate import GraspBatch, simulate_grasps

FIELDS = ("requested", "reached", "status", "epsilon", "volume", "n_contacts", "n_fingers")
# Small: 40 grasps in 4 tasks of 10 on a 16-segment mug (~1 s of simulation).
N_GRASPS, BATCH = 40, 10


def assert_same_batch(got: GraspBatch, expected: GraspBatch) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name), err_msg=name)


@pytest.fixture(scope="module")
def serial(mug, cloud):
    return simulate_grasps(mug, *cloud, N_GRASPS, seed=7, batch=BATCH, progress=None)


@pytest.fixture(scope="module")
def cluster():
    """One worker process with two threads: what `dask worker` starts on 2 cores."""
    with (
        distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):
        (worker,) = client.scheduler_info()["workers"].values()
        assert worker["nthreads"] == 2
        # Switch threads every 10 us instead of 5 ms, so that concurrent tasks interleave
        # inside their PyBullet calls sequences, as on a busy worker.
        client.run(sys.setswitchinterval, 1e-5)
        yield cluster


@pytest.fixture(scope="module")
def scheduler_file(cluster, tmp_path_factory) -> Path:
    """The cluster's scheduler file, written by Dask itself (`dask scheduler --scheduler-file`
    writes the same identity)."""
    path = tmp_path_factory.mktemp("dask") / "scheduler.json"
    with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        client.write_scheduler_file(str(path))
    return path


# --- simulate ------------------------------------------------------------------------------


def test_simulate_is_identical_on_one_process_a_pool_and_a_two_thread_worker(
    mug, cloud, serial, cluster, scheduler_file
):
    assert len(serial) == N_GRASPS
    assert serial.success.any()  # a real mix of outcomes
    assert not serial.success.all()
    pool = simulate_grasps(mug, *cloud, N_GRASPS, seed=7, batch=BATCH, workers=2, progress=None)
    assert_same_batch(pool, serial)
    for scheduler in (cluster.scheduler_address, str(scheduler_file)):
        remote = simulate_grasps(
            mug, *cloud, N_GRASPS, seed=7, batch=BATCH, scheduler=scheduler, progress=None
        )
        assert_same_batch(remote, serial)


def test_simulate_command_on_a_scheduler_file_matches_one_process(scheduler_file, tmp_path):
    def model(*extra: str):
        out = tmp_path / f"mug{len(extra)}.npz"
        argv = ["simulate", "grasps", "mug", "-o", str(out), "--grasps", "40", "--points", "300"]
        assert main([*argv, *extra]) == 0
        return io.load_model(out)

    here, there = model(), model("--scheduler", str(scheduler_file))
    assert here.grasps is not None
    assert there.grasps is not None
    np.testing.assert_array_equal(there.grasps.positions_, here.grasps.positions_)
    np.testing.assert_array_equal(there.grasps.quaternions_, here.grasps.quaternions_)
    np.testing.assert_array_equal(there.visual.positions_, here.visual.positions_)


def test_two_threads_on_one_mesh_give_the_serial_results(mug, cloud):
    """Two threads executing grasps on the same mesh at the same time, each as alone.

    With one PyBullet world per process and mesh (the old code), the threads moved the same
    hand in turn and the results differed from the serial run's."""
    seeds = (21, 22)
    alone = {s: simulate_grasps(mug, *cloud, 20, seed=s, batch=20, progress=None) for s in seeds}
    start = threading.Barrier(len(seeds))

    def run(seed: int) -> GraspBatch:
        start.wait()
        return simulate_grasps(mug, *cloud, 20, seed=seed, batch=20, progress=None)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # interleave the threads as often as possible
    try:
        with ThreadPoolExecutor(len(seeds)) as pool:
            together = dict(zip(seeds, pool.map(run, seeds), strict=True))
    finally:
        sys.setswitchinterval(interval)
    for seed in seeds:
        assert_same_batch(together[seed], alone[seed])


def test_a_thread_that_ends_disconnects_its_worlds(mug, cloud):
    import gc

    import pybullet as p

    from edgeparts.sim import simulate

    clients: list[int] = []

    def run() -> None:
        simulate_grasps(mug, *cloud, 2, seed=1, batch=2, progress=None)
        (world,) = simulate._THREAD_WORLDS.worlds.values()
        clients.append(world[0])

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert p.isConnected(physicsClientId=clients[0])  # the Thread object still exists
    del thread
    gc.collect()
    assert not p.isConnected(physicsClientId=clients[0])


def test_vhacd_cache_and_stdout_redirection_are_thread_safe(capfd):
    """Two threads decomposing one mesh: computed once, the same text, stdout restored."""
    mesh = objects.mug(segments=12, tube_segments=5)
    dynamics._CACHE.clear()
    start = threading.Barrier(2)

    def pieces(_: int) -> str:
        start.wait()
        return dynamics.convex_pieces(mesh, resolution=10_000)

    with ThreadPoolExecutor(2) as pool:
        first, second = pool.map(pieces, range(2))
    assert first == second
    assert first.count("\no ") >= 2
    assert len(dynamics._CACHE) == 1
    capfd.readouterr()
    print("stdout works", flush=True)
    out = capfd.readouterr().out
    assert out == "stdout works\n"  # not left redirected to /dev/null
    assert "V-HACD" not in out


# --- learn ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model_files(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("models")
    library = testbed.handle_library(
        ("cylinder", "box", "sphere"), rng=np.random.default_rng(0), n_points=500, n_grasps=80
    )
    return [io.save_model(folder / f"{model.name}.npz", model) for model in library]


def _ranking(path: Path) -> list[tuple[int, str, float, float]]:
    return [(rp.index, rp.part.source, rp.generality, rp.stderr) for rp in io.load_dictionary(path)]


@pytest.mark.slow
def test_learn_is_identical_on_one_process_a_pool_and_a_two_thread_worker(
    model_files, cluster, scheduler_file, tmp_path
):
    argv = ["learn", *map(str, model_files), "--parts", "6", "--keep", "6", "--samples", "400"]
    runs = {
        "serial": [],
        "pool": ["--workers", "2"],
        "dask": ["--scheduler", cluster.scheduler_address],
        "file": ["--scheduler", str(scheduler_file)],
    }
    rankings = {}
    for name, extra in runs.items():
        out = tmp_path / f"{name}.npz"
        assert main([*argv, "-o", str(out), *extra]) == 0
        rankings[name] = _ranking(out)
    assert len(rankings["serial"]) == 6
    for name in runs:
        assert rankings[name] == rankings["serial"], name
    # The library call the command makes, on the cluster directly.
    library = io.load_models(model_files)
    kwargs = {"n_parts": 6, "keep": 6, "n_samples": 400, "seed": 0, "progress": None}
    here, _ = rank_parts(library, **kwargs)
    there, _ = rank_parts(library, scheduler=cluster.scheduler_address, **kwargs)
    assert [rp.generality for rp in there] == [rp.generality for rp in here]
    assert [(rp.index, rp.generality) for rp in here] == [
        (i, g) for i, _, g, _ in rankings["serial"]
    ]


# --- experiment paper-sim ------------------------------------------------------------------

TINY = ExperimentConfig(
    objects=("goblet", "mug", "wine_glass"),
    configs=(PAPER,),
    n_grasps=200,
    n_parts=3,
    n_eval=40,
    n_reference=20,
    ks=(1,),
    bc_samples=300,
    n_points=300,
    segments=12,
)
SAME = ("seeds", "table1", "table2", "table3", "own", "folds", "quality")


@pytest.mark.slow
def test_paper_sim_is_identical_on_one_process_a_pool_and_a_two_thread_worker(cluster, tmp_path):
    serial = run_paper_sim(TINY, tmp_path / "serial", log=None)
    pool = run_paper_sim(TINY, tmp_path / "pool", workers=2, log=None)
    remote = run_paper_sim(TINY, tmp_path / "dask", scheduler=cluster.scheduler_address, log=None)
    assert [row["object"] for row in serial["table3"]] == list(TINY.objects)
    for key in SAME:
        assert pool[key] == serial[key], key
        assert remote[key] == serial[key], key
    for table in ("table2.csv", "table3.csv", "table1_paper.csv", "parts_paper.csv"):
        text = (tmp_path / "serial" / table).read_text()
        assert (tmp_path / "pool" / table).read_text() == text, table
        assert (tmp_path / "dask" / table).read_text() == text, table


# --- the forms of --scheduler --------------------------------------------------------------


@pytest.mark.parametrize(
    ("given", "address"),
    [
        ("tcp://127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        (" node-3.cluster:0999 ", "tcp://node-3.cluster:999"),
        ("tcp://[::1]:8786", "tcp://[::1]:8786"),
    ],
)
def test_tcp_addresses_are_normalised(given, address):
    assert check_scheduler(given) == address
    assert check_scheduler(None) is None


def test_a_scheduler_file_written_by_dask_gives_its_address(cluster, scheduler_file):
    assert check_scheduler(str(scheduler_file)) == cluster.scheduler_address
    assert check_scheduler(scheduler_file) == cluster.scheduler_address  # os.PathLike
    identity = json.loads(scheduler_file.read_text())
    assert identity["type"] == "Scheduler"


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, r"scheduler file .*missing\.json: no such file.*--scheduler-file"),
        ("{not json", "is not JSON"),
        ('{"type": "Scheduler"}', 'has no "address" string'),
        ('{"address": "inproc://10.0.0.1/1234/1"}', "got 'inproc://.*' in the scheduler file"),
    ],
)
def test_bad_scheduler_files_raise_input_error(tmp_path, content, match):
    path = tmp_path / "missing.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=match):
        check_scheduler(str(path))


@pytest.mark.parametrize(
    ("given", "match"),
    [
        ("ucx://host:8786", r"scheduler file \(PATH\.json\), tls://HOST:PORT, tcp://HOST:PORT"),
        ("tcp://host", "got 'tcp://host'"),
        ("tls://host:70000", "got 'tls://host:70000'"),
    ],
)
def test_bad_addresses_raise_input_error(given, match):
    with pytest.raises(InputError, match=match):
        check_scheduler(given)


def test_tls_without_dask_tls_settings_says_which_are_missing():
    import dask.config

    with (
        dask.config.set({"distributed.comm.tls.ca-file": None}),
        pytest.raises(InputError, match=r"uses TLS.*distributed\.comm\.tls\.ca-file"),
    ):
        check_scheduler("tls://127.0.0.1:8786")


def _self_signed(folder: Path) -> tuple[str, str]:
    """A self-signed certificate and its key for 127.0.0.1, made by the openssl tool."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(
        [
            *("openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1"),
            *("-keyout", str(key), "-out", str(cert), "-subj", "/CN=127.0.0.1"),
            *("-addext", "subjectAltName=IP:127.0.0.1"),
        ],
        check=True,
        capture_output=True,
    )
    return str(cert), str(key)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl tool")
# An in-process scheduler serves HTTP on 8787 even without a dashboard; Dask moves it to a
# free port, with this warning, when another cluster on the machine holds 8787.
@pytest.mark.filterwarnings("ignore:Port 8787 is already in use:UserWarning")
def test_a_tls_scheduler_uses_the_security_of_dasks_config(mug, cloud, serial, tmp_path):
    import dask.config
    from distributed.security import Security

    cert, key = _self_signed(tmp_path)
    security = Security(
        tls_ca_file=cert,
        tls_scheduler_cert=cert,
        tls_scheduler_key=key,
        tls_worker_cert=cert,
        tls_worker_key=key,
        tls_client_cert=cert,
        tls_client_key=key,
        require_encryption=True,
    )
    client_config = {
        "distributed.comm.tls.ca-file": cert,
        "distributed.comm.tls.client.cert": cert,
        "distributed.comm.tls.client.key": key,
    }
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tls://",
        host="127.0.0.1",
        security=security,
        dashboard_address=None,
        worker_dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        with dask.config.set(client_config):
            got = simulate_grasps(
                mug, *cloud, N_GRASPS, seed=7, batch=BATCH, scheduler=address, progress=None
            )
        assert_same_batch(got, serial)


# --- commands check --scheduler before any work ---------------------------------------------


def _one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"edgeparts {command}: error:")
    assert "\n" not in err
    return err


def test_commands_check_the_scheduler_before_any_work(tmp_path, capsys):
    missing = str(tmp_path / "scheduler.json")
    not_a_model = tmp_path / "garbage.npz"
    not_a_model.write_bytes(b"not a model")
    out = tmp_path / "out"
    cases = [
        ("simulate", ["grasps", "mug", "-o", str(tmp_path / "m.npz")]),
        ("learn", [str(not_a_model), str(not_a_model), "-o", str(tmp_path / "d.npz")]),
        ("experiment", ["paper-sim", "-o", str(out)]),
        ("experiment", ["select", "-o", str(out)]),
        ("experiment", ["real-robot", "-o", str(out), "--pan", str(not_a_model)]),
    ]
    for command, argv in cases:
        for bad, needle in ((missing, "no such file"), ("host", "got 'host'")):
            assert main([command, *argv, "--scheduler", bad]) == 2
            assert needle in _one_line_error(capsys, command), (command, argv)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["garbage.npz"]


# --- --help ---------------------------------------------------------------------------------


@pytest.mark.parametrize("argv", [["simulate", "grasps"], ["learn"], ["experiment", "paper-sim"]])
def test_help_names_every_scheduler_form(argv, capsys):
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "tls://HOST:PORT" in text
    assert "scheduler file PATH.json" in text
