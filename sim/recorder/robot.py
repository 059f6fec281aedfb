"""The simulated robot behind :mod:`edgeparts.sim.recorder`: placements, views, noise, grasps.

Private helpers: where an object rests on the table, where the camera head looks from, how
a tracker's and the arm's measurements are perturbed, and one grasp attempt of the
Barrett-like hand in PyBullet (the planner draws surface-normal poses and re-draws those
in collision at the start, as a planner's collision check does; the outcome is what the
simulator says).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from edgeparts.geometry import matrix_from_rotvec, quaternion_from_matrix, xyzw_from_wxyz
from edgeparts.sim.dynamics import lift_test
from edgeparts.sim.grasping import GraspStatus, execute_grasp, surface_normal_poses
from edgeparts.sim.hand import FINGERS, Hand, HandSpec
from edgeparts.sim.objects import Mesh, add_to_world
from edgeparts.sim.quality import ferrari_canny
from edgeparts.sim.render import look_at
from edgeparts.sim.simulate import SimSettings, mass_centre
from edgeparts.sim.surface import sample_surface

__all__: list[str] = []

# Joint names of the hand as the recorder publishes them in /joint_states.
JOINT_NAMES = (
    *(f"{f}_spread" for f in FINGERS[:2]),
    *(f"{f}_proximal" for f in FINGERS),
    *(f"{f}_distal" for f in FINGERS),
)

# Where the planner aims, per object (object frame, metres): a box, and the axis of the
# handle inside it. The robot of the paper's real-robot experiment grasped the pan and the
# knife by their handles (Fig. 10); a handle planner turns the palm so that the fingers close
# across the handle (palm x along the axis, within the roll jitter).
_REGIONS: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
    "pan": (
        np.array([0.11, -0.05, -0.01]),
        np.array([0.30, 0.05, 0.10]),
        np.array([math.cos(math.radians(8.0)), 0.0, math.sin(math.radians(8.0))]),
    ),
    "knife": (np.array([-0.05, -0.05, 0.0]), np.array([0.05, 0.05, 0.115]), np.eye(3)[2]),
}


# The stand an object rests on, per object: (x, y) of its centre in the rest frame and its
# half width, metres (the knife lies on a knife rest under its blade; its handle overhangs).
_STANDS: dict[str, tuple[float, float, float]] = {
    "pan": (0.0, 0.0, 0.06),
    "knife": (0.20, 0.008, 0.01),
}


def rest_pose(name: str, mesh: Mesh, height: float) -> np.ndarray:
    """The object's resting pose on a stand ``height`` above the table (z = 0) before a yaw
    and a shift, (4, 4).

    Objects stand on their base (z up), except the knife, which lies on its side (its
    z axis along the table's x axis, its blade flat).
    """
    T = np.eye(4)
    if name == "knife":
        T[:3, :3] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    lowest = (mesh.vertices @ T[:3, :3].T)[:, 2].min()
    T[2, 3] = height - lowest
    return T


def stand(name: str, mesh: Mesh) -> tuple[float, float, float]:
    """(x, y, half width) of the stand under the object in its rest frame, metres: a post
    narrower than the object's base, so fingers can reach under the body."""
    if name in _STANDS:
        return _STANDS[name]
    r = float(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])[mesh.vertices[:, 2] < 1e-3].max())
    return (0.0, 0.0, 0.7 * r if r > 0 else 0.01)


def table_pose(
    rest: np.ndarray, rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float]
) -> np.ndarray:
    """A random object2base on the table: ``rest`` turned by a uniform yaw, shifted in x, y."""
    yaw = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:2, 3] = rng.uniform(x[0], x[1]), rng.uniform(y[0], y[1])
    return T @ rest


def camera_pose(
    centre: np.ndarray,
    rng: np.random.Generator,
    distance: tuple[float, float],
    elevation: tuple[float, float],
    azimuth: float,
    aim_jitter: float,
) -> np.ndarray:
    """The left camera's cam2base looking at ``centre`` (3,) from ``azimuth`` (radians),
    a uniform elevation and distance within the given ranges, aimed within ``aim_jitter``
    metres of the centre."""
    d = rng.uniform(*distance)
    e = rng.uniform(*elevation)
    direction = np.array([math.cos(e) * math.cos(azimuth), math.cos(e) * math.sin(azimuth)])
    eye = centre + d * np.array([*direction, math.sin(e)])
    target = centre + rng.uniform(-aim_jitter, aim_jitter, size=3)
    return look_at(target, eye)


def small_transform(position: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """(4, 4) transform with rotation ``exp(rotvec)`` and translation ``position``."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(np.asarray(rotvec, dtype=np.float64))
    T[:3, 3] = position
    return T


def random_rotvec(rng: np.random.Generator, angle: float) -> np.ndarray:
    """A rotation vector of ``angle`` radians about a uniform random axis, (3,)."""
    axis = rng.normal(size=3)
    return angle * axis / np.linalg.norm(axis)


@dataclass(frozen=True, eq=False)
class Perturbation:
    """Measurement errors of a batch of poses: measured = (t + dp, R exp(dr)).

    ``position`` (n, 3) metres in the parent frame, ``rotvec`` (n, 3) radians in the child
    frame, ``outlier`` (n,) bool.
    """

    position: np.ndarray
    rotvec: np.ndarray
    outlier: np.ndarray

    def apply(self, child2parent: np.ndarray) -> np.ndarray:
        """The measured transforms (n, 4, 4) of true ``child2parent`` (n, 4, 4)."""
        out = np.array(child2parent, dtype=np.float64, copy=True)
        out[:, :3, :3] = out[:, :3, :3] @ matrix_from_rotvec(self.rotvec)
        out[:, :3, 3] += self.position
        return out


def perturbation(
    rng: np.random.Generator,
    n: int,
    sigma_position: float,
    sigma_rotation: float,
    outlier_fraction: float,
    outlier_position: tuple[float, float],
    outlier_rotation: tuple[float, float],
) -> Perturbation:
    """Gaussian errors (per-axis sigmas, metres and radians) and, with probability
    ``outlier_fraction`` each, outliers: a uniform-direction offset with a length uniform in
    ``outlier_position`` and a rotation by an angle uniform in ``outlier_rotation``."""
    position = rng.normal(scale=sigma_position, size=(n, 3)) if n else np.zeros((0, 3))
    rotvec = rng.normal(scale=sigma_rotation, size=(n, 3)) if n else np.zeros((0, 3))
    outlier = rng.random(n) < outlier_fraction
    for i in np.flatnonzero(outlier):
        u = rng.normal(size=3)
        position[i] = rng.uniform(*outlier_position) * u / np.linalg.norm(u)
        rotvec[i] = random_rotvec(rng, rng.uniform(*outlier_rotation))
    return Perturbation(position, rotvec, outlier)


@dataclass(frozen=True, eq=False)
class Attempt:
    """One executed grasp, object frame: requested and reached palm poses (4, 4), the
    status, epsilon, whether the lift test held the object, the success by the chosen
    oracle, final joints (8,) in :data:`JOINT_NAMES` order, how many planned poses were
    re-drawn, and whether the closed hand touches the table or the stand."""

    requested: np.ndarray
    reached: np.ndarray
    status: GraspStatus
    epsilon: float
    held: bool
    success: bool
    joints: np.ndarray
    redraws: int
    table_contact: bool


class GraspWorld:
    """A PyBullet DIRECT world with the object at its origin, the hand, a table slab (top at
    base z = 0) and the stand the object rests on.

    Table and stand move (in the object frame) with every placement of the object. Poses
    are drawn by the surface-normal planner (:func:`surface_normal_poses`) on surface points
    of the object's grasp region (all of it, or a handle), with the roll turned across the
    handle within ``roll_jitter``; poses whose start is in collision are re-drawn.
    """

    def __init__(
        self,
        name: str,
        mesh: Mesh,
        sim: SimSettings,
        rng: np.random.Generator,
        *,
        height: float,
        rest: np.ndarray,
        roll_jitter: float,
        oracle: str,
    ):
        self.client = p.connect(p.DIRECT)
        self.hand = Hand(self.client, HandSpec())
        self.body = add_to_world(self.client, mesh)
        cid = self.client
        sx, sy, half = stand(name, mesh)
        self._table_half = 0.05
        table = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=[1.0, 1.0, 0.05], physicsClientId=cid
        )
        post = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=[half, half, 0.5 * height], physicsClientId=cid
        )
        self.table = p.createMultiBody(
            0.0,
            table,
            linkMasses=[0.0],
            linkCollisionShapeIndices=[post],
            linkVisualShapeIndices=[-1],
            linkPositions=[[sx, sy, 0.05 + 0.5 * height]],
            linkOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]],
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
            linkParentIndices=[0],
            linkJointTypes=[p.JOINT_FIXED],
            linkJointAxis=[[0.0, 0.0, 1.0]],
            physicsClientId=cid,
        )
        self.sim, self.rest, self.roll_jitter, self.oracle = sim, rest, roll_jitter, oracle
        self.centre = mass_centre(mesh)
        self.scale = mesh.max_radius(self.centre)
        turn = np.eye(4)
        turn[:3, :3] = rest[:3, :3]
        self._turn = turn  # the lift test lifts along +z of the object turned to rest
        self.lift_mesh = mesh.transformed(turn)
        points, normals = sample_surface(mesh, 20_000, rng)
        region = _REGIONS.get(name)
        self.axis = None
        if region is not None:
            keep = ((points >= region[0]) & (points <= region[1])).all(axis=1)
            points, normals = points[keep], normals[keep]
            self.axis = region[2]
        self.points, self.normals = points, normals

    def close(self) -> None:
        """Disconnect the client."""
        if p.isConnected(physicsClientId=self.client):
            p.disconnect(physicsClientId=self.client)

    def _place_table(self, object2base: np.ndarray) -> None:
        """Put the table under the object; its stand is at the rest frame's (x, y), turned
        and shifted with the object (``object2base @ inv(rest)``)."""
        table2base = object2base @ np.linalg.inv(self.rest)
        table2base[2, 3] = -self._table_half
        T = np.linalg.inv(object2base) @ table2base
        q = xyzw_from_wxyz(quaternion_from_matrix(T[:3, :3]))
        p.resetBasePositionAndOrientation(
            self.table, T[:3, 3].tolist(), q.tolist(), physicsClientId=self.client
        )

    def _plan(self, rng: np.random.Generator) -> np.ndarray:
        pose = surface_normal_poses(self.points, self.normals, 1, rng, standoff=self.sim.standoff)[
            0
        ]
        if self.axis is not None:
            z = pose[:3, 2]
            x = self.axis - (self.axis @ z) * z
            if np.linalg.norm(x) > 1e-6:
                x /= np.linalg.norm(x)
                turn = rng.uniform(-self.roll_jitter, self.roll_jitter) + math.pi * rng.integers(2)
                x = matrix_from_rotvec(z * turn) @ x
                pose[:3, 0], pose[:3, 1] = x, np.cross(z, x)
        return pose

    def attempt(self, object2base: np.ndarray, rng: np.random.Generator, max_draws: int) -> Attempt:
        """Plan, execute and judge one grasp on the object at ``object2base`` (a placement of
        ``rest`` on the table).

        The planner checks each drawn pose against the environment as a grasp planner with
        a hand model does: it re-draws a pose whose start is in collision with the object,
        the table or the stand, or whose closed hand (kinematic execution) would touch the
        table or the stand, up to ``max_draws`` draws (the last one is executed anyway).
        The outcome is then the oracle's alone.
        """
        self._place_table(object2base)
        sim, hand = self.sim, self.hand
        redraws = 0
        res = None
        pose = np.eye(4)
        for redraws in range(max_draws):  # noqa: B007 - reported
            pose = self._plan(rng)
            start = pose.copy()
            start[:3, 3] -= sim.backoff * pose[:3, 2]
            hand.set_joints(sim.spread, np.zeros(3), np.zeros(3))
            hand.set_pose(start)
            if hand.in_collision(self.table) or hand.in_collision(self.body):
                continue
            res = execute_grasp(
                self.client, hand, self.body, pose, spread=sim.spread, backoff=sim.backoff
            )
            if not hand.in_collision(self.table, margin=1e-4):
                break
        if res is None:  # every start was in collision: execute the last draw (it fails)
            res = execute_grasp(
                self.client, hand, self.body, pose, spread=sim.spread, backoff=sim.backoff
            )
        table_contact = hand.in_collision(self.table, margin=1e-4)
        ok = res.status is GraspStatus.OK and res.n_contacts > 0 and not table_contact
        eps, held = 0.0, False
        if ok:
            eps = ferrari_canny(
                res.positions, res.normals, self.centre, self.scale, sim.quality(), volume=False
            ).epsilon
            if self.oracle == "lift":
                turned = dataclasses.replace(res, palm2object=self._turn @ res.palm2object)
                held = lift_test(self.lift_mesh, turned, mu=sim.mu, rng=rng).held
        spec = hand.spec
        if res.status is GraspStatus.NO_CONTACT:  # the fingers close on nothing
            qp, qd = np.full(3, spec.proximal_limit), np.full(3, spec.distal_limit)
        else:
            qp, qd = res.proximal, res.distal
        success = held if self.oracle == "lift" else bool(ok and eps > sim.threshold)
        return Attempt(
            requested=pose,
            reached=res.palm2object,
            status=res.status,
            epsilon=float(eps),
            held=bool(held),
            success=bool(success),
            joints=np.concatenate([[res.spread, res.spread], qp, qd]),
            redraws=redraws,
            table_contact=bool(table_contact),
        )
