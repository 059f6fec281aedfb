"""Simulated grasping in batches: the surface-normal planner, executing given grasps, models.

The paper's training data (Sec. V-A-1): grasps planned by the surface-normal planner on an
object's point cloud, executed by the kinematic hand, scored by Ferrari-Canny epsilon; the
successful ones form the object's grasp density. The same machinery executes grasps
transferred from parts (Tables I and III).

Work is cut into tasks of ``batch`` grasps, each with its own seed
(:func:`edgeparts.parallel.task_seeds`), run here, on local processes or on a Dask cluster
(:func:`edgeparts.parallel.run_tasks`), and optionally checkpointed one file per task
(:class:`edgeparts.parallel.ResultStore`), so results do not depend on the number of
workers and an interrupted run resumes without losing finished batches. Every thread keeps
its own PyBullet DIRECT world (hand + object) per mesh, so tasks that run at the same time in
one process (a Dask worker with several threads) never drive the same hand: the results are
those of a serial run. PyBullet holds the GIL in every call and each DIRECT client has its
own state, so one client per thread is safe; a thread's worlds are disconnected when the
thread ends.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import math
import threading
import warnings
import weakref
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import InputError
from edgeparts.models import ObjectModel
from edgeparts.parallel import ResultStore, content_digest, run_tasks, task_seeds
from edgeparts.sim.grasping import GraspStatus, execute_grasp, surface_normal_poses
from edgeparts.sim.hand import Hand, HandSpec
from edgeparts.sim.objects import Mesh, add_to_world
from edgeparts.sim.quality import QualitySettings, ferrari_canny
from edgeparts.sim.surface import sample_surface

__all__ = [
    "SIM_RESULTS_VERSION",
    "GraspBatch",
    "SimSettings",
    "build_model",
    "execute_poses",
    "load_batches",
    "mass_centre",
    "planner_points",
    "simulate_grasps",
]

_STATUS = tuple(GraspStatus)  # status code i <-> _STATUS[i]


@dataclass(frozen=True)
class SimSettings:
    """How grasps are simulated and scored; recorded next to every result.

    Attributes
    ----------
    mu : float
        Coulomb friction coefficient of the finger links' contacts (default 0.3: GraspIt's
        wood, the Barrett's links, on glass; see
        :class:`edgeparts.sim.quality.QualitySettings`).
    palm_mu : float
        Friction coefficient of the palm's contacts (default 0.2: GraspIt's plastic, the
        Barrett's palm, on glass).
    n_edges : int
        Edges of each linearised friction cone (GraspIt: 8).
    threshold : float
        Success is epsilon > threshold (the paper: 0.05).
    standoff : float, metres
        The planner places the palm this far out along the surface normal.
    backoff : float, metres
        Executions start this far back along the approach axis.
    spread : float, radians
        Spread of the two coupled fingers (0: both opposite the fixed finger).
    """

    mu: float = 0.3
    palm_mu: float = 0.2
    n_edges: int = 8
    threshold: float = 0.05
    standoff: float = 0.02
    backoff: float = 0.10
    spread: float = 0.0

    def __post_init__(self) -> None:
        self.quality()  # validates mu, n_edges, threshold
        QualitySettings(mu=self.palm_mu)  # validates palm_mu
        for name in ("standoff", "backoff"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                msg = f"Expected SimSettings.{name} to be a distance >= 0 in metres, got {value!r}."
                raise InputError(msg)
        if not (isinstance(self.spread, int | float) and 0 <= self.spread <= math.pi):
            msg = f"Expected SimSettings.spread in [0, pi] radians, got {self.spread!r}."
            raise InputError(msg)

    def quality(self) -> QualitySettings:
        """The Ferrari-Canny settings."""
        return QualitySettings(mu=self.mu, n_edges=self.n_edges, threshold=self.threshold)

    def friction(self, fingers: np.ndarray) -> np.ndarray:
        """Friction coefficient of each contact (k,) from its finger index (-1: the palm)."""
        return np.where(np.asarray(fingers) < 0, self.palm_mu, self.mu)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        return {k: float(v) if isinstance(v, float) else v for k, v in asdict(self).items()}


@dataclass(frozen=True, eq=False)
class GraspBatch:
    """Executed and scored grasps, in the object frame.

    Attributes
    ----------
    requested : ndarray of shape (n, 4, 4)
        Palm-to-object poses asked for (planned or transferred).
    reached : ndarray of shape (n, 4, 4)
        Palm-to-object poses where the hand closed (after the approach).
    status : ndarray of shape (n,), int8
        Index into ``tuple(GraspStatus)``; see :attr:`statuses`.
    epsilon : ndarray of shape (n,)
        Ferrari-Canny epsilon (0 where the execution failed).
    volume : ndarray of shape (n,)
        Volume of the grasp wrench space hull; NaN where epsilon is provably 0 (the hull
        is then not built, see :func:`edgeparts.sim.quality.ferrari_canny`).
    n_contacts : ndarray of shape (n,), int
    n_fingers : ndarray of shape (n,), int
        Fingers touching the object.
    threshold : float
        Success is ``epsilon > threshold``.
    """

    requested: np.ndarray
    reached: np.ndarray
    status: np.ndarray
    epsilon: np.ndarray
    volume: np.ndarray
    n_contacts: np.ndarray
    n_fingers: np.ndarray
    threshold: float

    @property
    def success(self) -> np.ndarray:
        """Boolean mask (n,): executed and epsilon > threshold."""
        return (self.status == _STATUS.index(GraspStatus.OK)) & (self.epsilon > self.threshold)

    @property
    def statuses(self) -> list[GraspStatus]:
        """The status of each grasp as a :class:`GraspStatus`."""
        return [_STATUS[int(s)] for s in self.status]

    def __len__(self) -> int:
        return len(self.epsilon)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by field name (for a checkpoint file)."""
        return {k: getattr(self, k) for k in _ARRAYS}

    @classmethod
    def concatenate(cls, batches: list[GraspBatch], threshold: float) -> GraspBatch:
        """One batch of all of ``batches``, in order."""
        if not batches:
            empty = {
                k: np.zeros((0, 4, 4)) if k in ("requested", "reached") else np.zeros(0)
                for k in _ARRAYS
            }
            return cls(**empty, threshold=threshold)
        return cls(
            **{k: np.concatenate([getattr(b, k) for b in batches]) for k in _ARRAYS},
            threshold=threshold,
        )


_ARRAYS = ("requested", "reached", "status", "epsilon", "volume", "n_contacts", "n_fingers")

#: Version of what a checkpointed batch of :func:`simulate_grasps` and :func:`execute_poses`
#: means (the hand, the contacts, the quality measure); part of the checkpoints' key, bumped
#: when the code simulates or scores grasps differently.
SIM_RESULTS_VERSION = 1

# -- one world per thread and mesh -----------------------------------------------------------

# (client, hand, body, centre of mass, torque scale)
_World = tuple[int, Hand, int, np.ndarray, float]

# Each thread's worlds, by mesh key. Tasks running concurrently in one process (the threads
# of a Dask worker) must not share a world: they would move the same hand in turn.
_THREAD_WORLDS = threading.local()


def _mesh_key(mesh: Mesh) -> str:
    h = hashlib.sha256(mesh.name.encode())
    h.update(np.ascontiguousarray(mesh.vertices).tobytes())
    h.update(np.ascontiguousarray(mesh.faces).tobytes())
    return h.hexdigest()


def _mesh_digest(mesh: Mesh) -> str:
    """The content digest of a mesh's geometry (vertices and faces), for checkpoint keys."""
    return content_digest({"vertices": mesh.vertices, "faces": mesh.faces})


def _disconnect(worlds: dict[str, _World]) -> None:
    """Disconnect the PyBullet clients of a thread that has ended."""
    import pybullet as p

    for client, *_ in worlds.values():
        with contextlib.suppress(Exception):  # already disconnected
            p.disconnect(physicsClientId=client)
    worlds.clear()


def _thread_worlds() -> dict[str, _World]:
    worlds: dict[str, _World] | None = getattr(_THREAD_WORLDS, "worlds", None)
    if worlds is None:
        worlds = _THREAD_WORLDS.worlds = {}
        # When the thread object goes away; not at interpreter exit (atexit=False).
        weakref.finalize(threading.current_thread(), _disconnect, worlds).atexit = False
    return worlds


def _world(mesh: Mesh) -> _World:
    """(client, hand, body, centre of mass, torque scale) of this thread's world for mesh."""
    worlds = _thread_worlds()
    key = _mesh_key(mesh)
    if key not in worlds:
        import pybullet as p

        client = p.connect(p.DIRECT)
        hand = Hand(client, HandSpec())
        body = add_to_world(client, mesh)
        centre = mass_centre(mesh)
        worlds[key] = (client, hand, body, centre, mesh.max_radius(centre))
    return worlds[key]


def mass_centre(mesh: Mesh) -> np.ndarray:
    """The centre torques are taken about: the solid's centre of mass, (3,) metres.

    A mesh that is not watertight has no inside; then the area-weighted centroid of its
    surface stands in, with a warning (pybullet_data's mug has 24 open edges).
    """
    if mesh.is_watertight():
        return mesh.centre_of_mass()
    warnings.warn(
        f"Mesh {mesh.name!r} is not watertight; torques are taken about its surface centroid "
        "instead of its centre of mass.",
        stacklevel=2,
    )
    a, b, c = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    w = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return np.asarray((w[:, None] * (a + b + c) / 3).sum(0) / w.sum())


def _execute(mesh: Mesh, poses: np.ndarray, settings: SimSettings) -> GraspBatch:
    client, hand, body, centre, scale = _world(mesh)
    quality = settings.quality()
    n = len(poses)
    reached = np.tile(np.eye(4), (n, 1, 1))
    status = np.zeros(n, dtype=np.int8)
    eps, vol = np.zeros(n), np.zeros(n)
    n_contacts, n_fingers = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    for i, pose in enumerate(poses):
        res = execute_grasp(
            client, hand, body, pose, spread=settings.spread, backoff=settings.backoff
        )
        status[i] = _STATUS.index(res.status)
        reached[i] = res.palm2object
        n_contacts[i], n_fingers[i] = res.n_contacts, res.n_fingers_in_contact
        if res.status is GraspStatus.OK and res.n_contacts > 0:
            q = ferrari_canny(
                res.positions,
                res.normals,
                centre,
                scale,
                quality,
                friction=settings.friction(res.fingers),
                volume=False,
            )
            eps[i], vol[i] = q.epsilon, q.volume
    return GraspBatch(poses, reached, status, eps, vol, n_contacts, n_fingers, settings.threshold)


def _planner_task(shared: tuple, count: int, seed: np.random.SeedSequence) -> GraspBatch:
    mesh, points, normals, settings = shared
    rng = np.random.default_rng(seed)
    poses = surface_normal_poses(points, normals, count, rng, standoff=settings.standoff)
    return _execute(mesh, poses, settings)


def _poses_task(shared: tuple, poses: np.ndarray, seed: np.random.SeedSequence) -> GraspBatch:
    mesh, settings = shared
    return _execute(mesh, poses, settings)


# -- public API ------------------------------------------------------------------------------


def planner_points(
    mesh: Mesh, rng: np.random.Generator, *, n: int = 50_000, normals: str = "pca"
) -> tuple[np.ndarray, np.ndarray]:
    """The point cloud V the planner picks from, with the paper's 16-neighbour normals.

    Dense by default: PCA normals from 16 neighbours are wrong on thin walls below ~50k
    points (benchmarks/anchors.toml, pca_normals; :func:`edgeparts.sim.surface.sample_surface`).

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    normals : ndarray of shape (n, 3), outward unit vectors
    """
    return sample_surface(mesh, n, rng, normals=normals)


def _run(
    fn: Any,
    tasks: list,
    shared: tuple,
    *,
    seed: int,
    workers: int,
    scheduler: Any,
    checkpoint: str | Path | None,
    key: dict[str, Any],
    progress: str | None,
    threshold: float,
    restart: bool,
) -> GraspBatch:
    seeds = task_seeds(seed, len(tasks))
    store = ResultStore(checkpoint, key, restart=restart) if checkpoint is not None else None
    done: dict[int, GraspBatch] = {}
    if store is not None:
        for index, (_, arrays) in store.read_all().items():
            done[index] = GraspBatch(**arrays, threshold=threshold)

    def keep(index: int, batch: GraspBatch) -> None:
        if store is not None:
            store.write(index, batch.arrays(), {"grasps": len(batch)})

    new = run_tasks(
        fn,
        tasks,
        shared=shared,
        seeds=seeds,
        workers=workers,
        scheduler=scheduler,
        on_result=keep,
        progress=progress,
        skip=set(done),
    )
    done.update(new)
    return GraspBatch.concatenate([done[i] for i in range(len(tasks))], threshold)


def _batches(total: int, batch: int) -> list[int]:
    total = geometry.check_count(total, "the number of grasps")
    batch = geometry.check_count(batch, "the batch size")
    full, rest = divmod(total, batch)
    return [batch] * full + ([rest] if rest else [])


def load_batches(checkpoint: str | Path, threshold: float) -> GraspBatch:
    """Every finished batch in a checkpoint folder of a finished run, in task order.

    The folder is read as it is, whatever inputs it was written from (also by an older
    edgeparts): this reads a finished run, it does not resume one.

    Parameters
    ----------
    checkpoint : path
        A folder written by :func:`simulate_grasps` or :func:`execute_poses`.
    threshold : float
        Success is ``epsilon > threshold``.

    Raises
    ------
    InputError
        If the folder holds no run.
    """
    path = Path(checkpoint)
    manifest = path / "manifest.json"
    if not manifest.is_file():
        msg = f"{path} holds no run of simulated grasps (no manifest.json); run it first."
        raise InputError(msg)
    store = ResultStore.open(path)
    batches = [GraspBatch(**arrays, threshold=threshold) for _, arrays in store.read_all().values()]
    return GraspBatch.concatenate(batches, threshold)


def simulate_grasps(
    mesh: Mesh,
    points: np.ndarray,
    normals: np.ndarray,
    n_grasps: int,
    *,
    seed: int,
    settings: SimSettings | None = None,
    batch: int = 250,
    workers: int = 1,
    scheduler: Any = None,
    checkpoint: str | Path | None = None,
    progress: str | None = "simulating grasps",
    restart: bool = False,
) -> GraspBatch:
    """Plan ``n_grasps`` surface-normal grasps on ``points`` and execute and score them.

    Parameters
    ----------
    mesh : Mesh
        The object, in its frame.
    points, normals : ndarray of shape (m, 3)
        The planner's point cloud and outward normals (:func:`planner_points`).
    n_grasps : int
    seed : int
        The run's seed; batch i uses ``SeedSequence(seed).spawn(...)[i]``.
    settings : SimSettings, optional
    batch : int
        Grasps per task (and per checkpoint file).
    workers, scheduler
        See :func:`edgeparts.parallel.run_tasks`.
    checkpoint : path, optional
        A folder keeping finished batches; a rerun with the same arguments resumes. Its key
        holds the content digests of the mesh (vertices and faces) and of the planner's
        points, :data:`SIM_RESULTS_VERSION` and every setting, so that a rerun on another
        mesh, cloud or settings is refused (naming what changed) instead of resumed.
    progress : str, optional
        Progress bar label; ``None`` for none.
    restart : bool
        Discard the batches in ``checkpoint`` and simulate them all again.

    Returns
    -------
    GraspBatch
        In batch order, identical for a given seed whatever ``workers``.
    """
    settings = settings or SimSettings()
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or nrm.shape != pts.shape or len(pts) == 0:
        msg = (
            f"Expected planner points and normals of shape (m, 3), got {pts.shape} and {nrm.shape}."
        )
        raise InputError(msg)
    tasks = _batches(n_grasps, batch)
    key = {
        "kind": "surface-normal grasps",
        "results_version": SIM_RESULTS_VERSION,
        "inputs": {
            f"mesh {mesh.name!r}": _mesh_digest(mesh),
            "planner points": content_digest({"positions": pts, "normals": nrm}),
        },
        "n_grasps": int(n_grasps),
        "batch": int(batch),
        "seed": int(seed),
        "settings": settings.as_dict(),
    }
    return _run(
        _planner_task,
        tasks,
        (mesh, pts, nrm, settings),
        seed=seed,
        workers=workers,
        scheduler=scheduler,
        checkpoint=checkpoint,
        key=key,
        progress=progress,
        threshold=settings.threshold,
        restart=restart,
    )


def execute_poses(
    mesh: Mesh,
    poses: np.ndarray,
    *,
    settings: SimSettings | None = None,
    batch: int = 250,
    workers: int = 1,
    scheduler: Any = None,
    checkpoint: str | Path | None = None,
    progress: str | None = "executing grasps",
    restart: bool = False,
) -> GraspBatch:
    """Execute and score given palm-to-object poses (e.g. transferred grasps).

    Each starts ``settings.backoff`` back along its approach axis (rejected if in collision
    there), approaches until contact, closes the fingers and is scored.

    Parameters
    ----------
    mesh : Mesh
    poses : ndarray of shape (n, 4, 4)
        Palm-to-object rigid transforms, z = approach.
    settings, batch, workers, scheduler, checkpoint, progress, restart
        As for :func:`simulate_grasps` (the key holds the poses' digest instead of the
        planner's points).

    Returns
    -------
    GraspBatch
    """
    settings = settings or SimSettings()
    t = np.asarray(poses, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (4, 4) or len(t) == 0 or not np.isfinite(t).all():
        msg = f"Expected finite poses of shape (n, 4, 4) with n >= 1, got {t.shape}."
        raise InputError(msg)
    sizes = _batches(len(t), batch)
    starts = np.cumsum([0, *sizes])
    tasks = [t[a:b] for a, b in itertools.pairwise(starts)]
    key = {
        "kind": "executed grasps",
        "results_version": SIM_RESULTS_VERSION,
        "inputs": {
            f"mesh {mesh.name!r}": _mesh_digest(mesh),
            "poses": content_digest({"poses": t}),
        },
        "batch": int(batch),
        "settings": settings.as_dict(),
    }
    return _run(
        _poses_task,
        tasks,
        (mesh, settings),
        seed=0,
        workers=workers,
        scheduler=scheduler,
        checkpoint=checkpoint,
        key=key,
        progress=progress,
        threshold=settings.threshold,
        restart=restart,
    )


def build_model(
    mesh: Mesh,
    points: np.ndarray,
    normals: np.ndarray,
    grasps: GraspBatch,
    rng: np.random.Generator,
    *,
    n_points: int = 2000,
    visual_bandwidth: tuple[float, float] = (0.004, 0.3),
    grasp_bandwidth: tuple[float, float] = (0.005, 0.3),
    metadata: dict[str, Any] | None = None,
) -> ObjectModel:
    """An object model from simulated grasps: v_o from surface points, g_o from successes.

    Parameters
    ----------
    mesh : Mesh
        Names the model.
    points, normals : ndarray of shape (m, 3)
        Surface points and outward normals; ``n_points`` of them (drawn without replacement)
        make the directed surface density v_o.
    grasps : GraspBatch
        The reached palm poses of the successful grasps make g_o, the failed executed ones
        the model's ``failed_grasps``.
    rng : numpy.random.Generator
    n_points : int
    visual_bandwidth, grasp_bandwidth : (metres, radians)
    metadata : dict, optional
        Added to the model's provenance.

    Returns
    -------
    ObjectModel

    Raises
    ------
    InputError
        If no grasp succeeded (g_o would be empty).
    """
    pts = np.asarray(points, dtype=np.float64)
    take = rng.choice(len(pts), size=min(int(n_points), len(pts)), replace=False)
    visual = OrientedPointDensity(*visual_bandwidth, symmetry="directed").fit(
        pts[take], np.asarray(normals, dtype=np.float64)[take]
    )
    ok = grasps.success
    if not ok.any():
        msg = (
            f"None of the {len(grasps)} simulated grasps on {mesh.name!r} succeeded "
            f"(epsilon > {grasps.threshold}); simulate more grasps or raise the friction mu."
        )
        raise InputError(msg)
    executed = grasps.status == _STATUS.index(GraspStatus.OK)

    def density(mask: np.ndarray) -> PoseDensity | None:
        if not mask.any():
            return None
        t = grasps.reached[mask]
        quats = geometry.quaternion_from_matrix(t[:, :3, :3])
        return PoseDensity(*grasp_bandwidth).fit(t[:, :3, 3], quats)

    meta = {
        "source": "edgeparts.sim",
        "mesh": mesh.name,
        "grasps_tried": len(grasps),
        "grasps_succeeded": int(ok.sum()),
        **(metadata or {}),
    }
    return ObjectModel(
        mesh.name,
        visual,
        density(ok),
        density(executed & ~ok),
        metadata=meta,
    )
