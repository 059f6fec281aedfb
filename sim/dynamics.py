"""A second, stricter grasp oracle: lift and shake the grasped object with dynamics.

:func:`lift_test` takes a grasp executed kinematically (:func:`edgeparts.sim.grasping.
execute_grasp`) and replays it in a fresh DIRECT PyBullet client with dynamics: the object
becomes a dynamic body under gravity, the fingers squeeze with a finite torque, the hand is
lifted and shaken, and the object is HELD if it is still in the hand at the end. It checks
that conclusions drawn from the Ferrari-Canny epsilon do not hinge on that measure.

Model
-----
- Object: PyBullet can only simulate convex pieces dynamically (a concave triangle mesh
  must be static), and one convex hull would fill cups and handle loops. The mesh is split
  by PyBullet's built-in V-HACD (:func:`convex_pieces`, cached per mesh in memory) and
  loaded as one compound body, its centre of mass at :meth:`Mesh.centre_of_mass`, its mass
  ``density * volume`` clipped to [0.2, 0.5] kg (a mug of 0.3 kg, not a solid block).
- Hand: the Barrett-like URDF of :mod:`edgeparts.sim.hand` with a free base held by a fixed
  constraint (max force 500 N) at ``palm2object``; joints start at the kinematic result. Every
  proximal and distal joint is position-controlled towards its upper limit with torque
  limit ``grip_force * link length`` (``grip_force`` = 7 N at the link's tip, the
  BarrettHand's 15-20 N scaled down), the spread held at its value. With ``closing`` the
  targets are instead the kinematic angles plus ``closing``: the fingers press on the
  contacts that were scored but cannot wrap further.
- Friction: Bullet multiplies the two bodies' coefficients, so the object gets ``mu`` and
  the hand links 1: the contact coefficient is ``mu``.
- Schedule (fixed time step 1/240 s, no wall clock, deterministic): squeeze 0.25 s with the
  hand still; lift by ``lift`` along world +z in 1 s (smooth cosine profile, peak
  acceleration ``pi^2 lift / 2`` ~ 0.6 m/s^2 for 12 cm); if ``shake``, 0.25 s sinusoidal
  shakes of amplitude 5 mm (peak acceleration ~3.2 m/s^2) along world x, y, z (a random
  order and random signs if ``rng`` is given); rest 0.25 s.

Outcome: START_FAILED if the kinematic grasp is not OK or the hand penetrates the convex
pieces by more than ``max_penetration`` at the start (the decomposition is a few mm larger
than the mesh in places); DROPPED if at the end the object has moved more than
``hold_tolerance`` in the palm frame since the end of the squeeze (the grip may seat
itself first: ``DynamicResult.seated``), or no hand link touches it; HELD otherwise.

The oracle only loads the grasp with gravity and shakes, and fingers closing under torque
wrap the object, so it is more lenient than epsilon's worst-case wrench, not stricter. Its
measured agreement with epsilon (dated, with the hand it was measured on) is in
docs/simulation.md, "Dynamic oracle".
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import (
    check_rng,
    check_scalar,
    matrix_from_quaternion,
    quaternion_from_matrix,
    wxyz_from_xyzw,
    xyzw_from_wxyz,
)

from .grasping import GraspResult, GraspStatus
from .hand import FINGERS, HandSpec, urdf_text
from .objects import Mesh, write_obj

__all__ = ["DynamicOutcome", "DynamicResult", "convex_pieces", "lift_test"]

TIME_STEP = 1.0 / 240.0  # seconds
_MASS_RANGE = (0.2, 0.5)  # kg
_HOLD_FORCE = 500.0  # N, the constraint that carries the hand base
_SPREAD_TORQUE = 50.0  # N m, holds the spread joints
_SQUEEZE_S, _LIFT_S, _SHAKE_S, _REST_S = 0.25, 1.0, 0.25, 0.25
_SHAKE_AMPLITUDE = 0.005  # metres
_VHACD_RESOLUTION = 100_000  # voxels; V-HACD's default, about 1-3 s for the mug
_CACHE: dict[tuple[str, int], str] = {}  # (mesh digest, resolution) -> V-HACD OBJ text
# Guards _CACHE: one decomposition at a time per process, each mesh decomposed once.
_CACHE_LOCK = threading.Lock()
# File descriptor 1 belongs to the whole process: one redirection at a time, so that two
# threads cannot save each other's redirected descriptor and leave stdout silenced.
_STDOUT_LOCK = threading.Lock()


class DynamicOutcome(Choice):
    """Outcome of :func:`lift_test`."""

    HELD = "held"
    DROPPED = "dropped"
    START_FAILED = "start_failed"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("dynamic outcome", "outcomes")


@dataclass(frozen=True, eq=False)
class DynamicResult:
    """Result of :func:`lift_test`; arrays are read-only.

    Attributes
    ----------
    outcome : DynamicOutcome
    displacement : float, metres
        Distance the object's centre of mass moved in the palm frame from the end of the
        squeeze (the settled grip) to the end of the test (inf if the test did not start).
    rotation : float, radians
        Angle the object turned in the palm frame over the same span (inf if not started).
    object2palm : ndarray of shape (4, 4), metres
        The object's final pose in the palm frame (the start pose if not started).
    penetration : float, metres
        Deepest hand-object penetration at the start, >= 0.
    n_contacts : int
        Hand-object contact points at the end.
    mass : float, kg
        Mass given to the object.
    seated : float, metres
        Distance the centre of mass moved in the palm frame while the fingers squeezed,
        before the lift (the grip settling; not part of the held test). inf if not started.
    """

    outcome: DynamicOutcome
    displacement: float
    rotation: float
    object2palm: np.ndarray
    penetration: float
    n_contacts: int
    mass: float
    seated: float

    def __post_init__(self) -> None:
        arr = np.array(self.object2palm, dtype=np.float64)
        arr.setflags(write=False)
        object.__setattr__(self, "object2palm", arr)

    @property
    def held(self) -> bool:
        """Whether the outcome is HELD."""
        return self.outcome is DynamicOutcome.HELD


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence the C-level stdout (V-HACD prints its usage text and progress there).

    The redirection is process-wide (file descriptor 1), so it is serialised by a lock; what
    other threads write to the file descriptor meanwhile is lost too (text still in Python's
    buffer is not). V-HACD runs once per mesh and process (:func:`convex_pieces`).
    """
    with _STDOUT_LOCK:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as devnull:
                os.dup2(devnull.fileno(), 1)
                yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def _digest(mesh: Mesh) -> str:
    h = hashlib.sha1(usedforsecurity=False)
    h.update(np.ascontiguousarray(mesh.vertices).tobytes())
    h.update(np.ascontiguousarray(mesh.faces).tobytes())
    return h.hexdigest()


def convex_pieces(mesh: Mesh, *, resolution: int = _VHACD_RESOLUTION) -> str:
    """Return the V-HACD convex decomposition of ``mesh`` as OBJ text (one object a piece).

    Computed with PyBullet's built-in ``vhacd`` in a scratch DIRECT client and cached in
    memory per mesh content and resolution, so every later call is free.

    Parameters
    ----------
    mesh : Mesh
        A closed mesh, object frame (metres).
    resolution : int
        V-HACD voxel budget, in [10_000, 16_000_000].

    Returns
    -------
    str
        Wavefront OBJ with one ``o`` group per convex piece, in the mesh's frame.
    """
    if not isinstance(mesh, Mesh) or len(mesh.faces) == 0:
        msg = "Expected mesh to be a Mesh with at least one face."
        raise InputError(msg)
    if isinstance(resolution, bool) or not 10_000 <= int(resolution) <= 16_000_000:
        msg = f"Expected resolution in [10000, 16000000] voxels, got {resolution!r}."
        raise InputError(msg)
    key = (_digest(mesh), int(resolution))
    with _CACHE_LOCK:
        if key not in _CACHE:
            _CACHE[key] = _decompose(mesh, int(resolution))
        return _CACHE[key]


def _decompose(mesh: Mesh, resolution: int) -> str:
    client = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory(prefix="edgeparts_vhacd_") as tmp:
            src, out, log = (str(Path(tmp) / name) for name in ("in.obj", "out.obj", "log"))
            write_obj(mesh, src)
            with _quiet_stdout():
                p.vhacd(src, out, log, resolution=resolution, physicsClientId=client)
            text = Path(out).read_text() if Path(out).exists() else ""
    finally:
        p.disconnect(physicsClientId=client)
    if "\nv " not in "\n" + text:
        msg = f"V-HACD produced no convex pieces for mesh {mesh.name!r}."
        raise InputError(msg)
    return text


def _pose(client: int, body: int) -> np.ndarray:
    pos, q_xyzw = p.getBasePositionAndOrientation(body, physicsClientId=client)
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(wxyz_from_xyzw(np.asarray(q_xyzw)))
    T[:3, 3] = pos
    return T


def _quaternion(T: np.ndarray) -> list[float]:
    return [float(x) for x in xyzw_from_wxyz(quaternion_from_matrix(T[:3, :3]))]


def _object_mass(mesh: Mesh, density: float) -> float:
    lo, hi = _MASS_RANGE
    return float(np.clip(density * abs(mesh.volume), lo, hi))


def _hand_path(spec: HandSpec, tmp: str) -> str:
    path = Path(tmp) / "barrett.urdf"
    path.write_text(urdf_text(spec))
    return str(path)


def _trajectory(lift: float, shake: bool, rng: np.random.Generator | None) -> np.ndarray:
    """Hand base offsets (n, 3) from its start, one per step after the squeeze (metres)."""
    n_lift, n_shake, n_rest = (round(s / TIME_STEP) for s in (_LIFT_S, _SHAKE_S, _REST_S))
    s = (np.arange(1, n_lift + 1)) / n_lift
    up = np.zeros((n_lift, 3))
    up[:, 2] = lift * 0.5 * (1.0 - np.cos(np.pi * s))
    parts = [up]
    top = np.array([0.0, 0.0, lift])
    if shake:
        axes, signs = np.arange(3), np.ones(3)
        if rng is not None:
            axes = rng.permutation(3)
            signs = rng.choice([-1.0, 1.0], size=3)
        phase = 2.0 * np.pi * np.arange(1, n_shake + 1) / n_shake
        for axis, sign in zip(axes, signs, strict=True):
            wobble = np.tile(top, (n_shake, 1))
            wobble[:, axis] += sign * _SHAKE_AMPLITUDE * np.sin(phase)
            parts.append(wobble)
    parts.append(np.tile(top, (n_rest, 1)))
    return np.concatenate(parts)


def _not_started(result: GraspResult, mass: float, penetration: float) -> DynamicResult:
    return DynamicResult(
        outcome=DynamicOutcome.START_FAILED,
        displacement=math.inf,
        rotation=math.inf,
        object2palm=np.linalg.inv(result.palm2object),
        penetration=penetration,
        n_contacts=0,
        mass=mass,
        seated=math.inf,
    )


def lift_test(
    mesh: Mesh,
    result: GraspResult,
    *,
    mu: float = 0.3,
    rng: np.random.Generator | None = None,
    lift: float = 0.12,
    shake: bool = True,
    density: float = 700.0,
    grip_force: float = 7.0,
    closing: float | None = None,
    hold_tolerance: float = 0.02,
    max_penetration: float = 0.005,
    spec: HandSpec | None = None,
    resolution: int = _VHACD_RESOLUTION,
) -> DynamicResult:
    """Replay a kinematic grasp with dynamics: squeeze, lift, shake; report HELD or DROPPED.

    Parameters
    ----------
    mesh : Mesh
        The grasped object, in the frame of ``result`` (metres).
    result : GraspResult
        A grasp from :func:`edgeparts.sim.grasping.execute_grasp` on ``mesh``: its palm pose
        ``palm2object`` and joint angles are the start of the test.
    mu : float
        Coulomb friction coefficient between hand and object, > 0.
    rng : numpy.random.Generator, optional
        Draws the order and signs of the shakes; fixed x, y, z, all positive if None.
    lift : float, metres
        Height the hand is lifted in 1 s, >= 0.
    shake : bool
        Shake along the three world axes after the lift.
    density : float, kg / m^3
        Density of the object; the mass is ``density * volume`` clipped to [0.2, 0.5] kg.
    grip_force : float, newtons
        Finger force at the link tips: the joint torque limit is this times the link length.
    closing : float, radians, optional
        How far beyond its kinematic angle each finger joint may close (its position
        target), >= 0: a small value keeps the contacts that epsilon scored, so the fingers
        cannot wrap further around a slipping object. None (default): the targets are the
        joint limits, as a BarrettHand closing under torque.
    hold_tolerance : float, metres
        Largest displacement of the object in the palm frame that still counts as held.
    max_penetration : float, metres
        Deepest start penetration of the hand into the convex pieces that is accepted.
    spec : HandSpec, optional
        The hand the grasp was executed with (default ``HandSpec()``).
    resolution : int
        V-HACD voxel budget, see :func:`convex_pieces`.

    Returns
    -------
    DynamicResult
        Outcome, final object displacement and rotation in the palm frame, and more.

    Raises
    ------
    InputError
        If ``result`` is not a GraspResult or a parameter is out of range.
    """
    if not isinstance(result, GraspResult):
        msg = f"Expected result to be a GraspResult, got {type(result).__name__}."
        raise InputError(msg)
    mu = check_scalar("mu", mu, "friction coefficient")
    lift = check_scalar("lift", lift, "metres", allow_zero=True)
    density = check_scalar("density", density, "kg / m^3")
    grip_force = check_scalar("grip_force", grip_force, "newtons")
    hold_tolerance = check_scalar("hold_tolerance", hold_tolerance, "metres")
    max_penetration = check_scalar("max_penetration", max_penetration, "metres", allow_zero=True)
    rng = None if rng is None else check_rng(rng)
    if closing is not None:
        closing = check_scalar("closing", closing, "radians", allow_zero=True)
    spec = HandSpec() if spec is None else spec
    pieces = convex_pieces(mesh, resolution=resolution)
    mass = _object_mass(mesh, density)
    if result.status is not GraspStatus.OK:
        return _not_started(result, mass, 0.0)

    client = p.connect(p.DIRECT)
    try:
        p.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, physicsClientId=client)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        with tempfile.TemporaryDirectory(prefix="edgeparts_lift_") as tmp:
            obj_path = Path(tmp) / "pieces.obj"
            obj_path.write_text(pieces)
            shape = p.createCollisionShape(
                p.GEOM_MESH, fileName=str(obj_path), physicsClientId=client
            )
            hand = p.loadURDF(
                _hand_path(spec, tmp),
                useFixedBase=False,
                flags=p.URDF_USE_IMPLICIT_CYLINDER,
                physicsClientId=client,
            )
        obj = p.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=shape,
            baseInertialFramePosition=mesh.centre_of_mass().tolist(),
            physicsClientId=client,
        )
        return _run(
            client,
            hand,
            obj,
            result,
            mu,
            lift,
            shake,
            rng,
            grip_force,
            closing,
            spec,
            mass,
            hold_tolerance,
            max_penetration,
        )
    finally:
        p.disconnect(physicsClientId=client)


def _run(
    client: int,
    hand: int,
    obj: int,
    result: GraspResult,
    mu: float,
    lift: float,
    shake: bool,
    rng: np.random.Generator | None,
    grip_force: float,
    closing: float | None,
    spec: HandSpec,
    mass: float,
    hold_tolerance: float,
    max_penetration: float,
) -> DynamicResult:
    """The simulation of :func:`lift_test` in a prepared client (object at the origin)."""
    c = client
    com = np.array(p.getDynamicsInfo(obj, -1, physicsClientId=c)[3], dtype=np.float64)
    index = {}
    for j in range(p.getNumJoints(hand, physicsClientId=c)):
        index[p.getJointInfo(hand, j, physicsClientId=c)[1].decode()] = j
    palm2world = np.array(result.palm2object)
    start = palm2world[:3, 3].copy()
    quat = _quaternion(palm2world)
    p.resetBasePositionAndOrientation(hand, start.tolist(), quat, physicsClientId=c)
    joints = {f"{f}_spread": result.spread for f in FINGERS[:2]}
    for k, f in enumerate(FINGERS):
        joints[f"{f}_proximal"] = float(result.proximal[k])
        joints[f"{f}_distal"] = float(result.distal[k])
    for name, value in joints.items():
        p.resetJointState(hand, index[name], value, physicsClientId=c)
    # Friction: Bullet multiplies the two coefficients.
    p.changeDynamics(obj, -1, lateralFriction=mu, physicsClientId=c)
    for link in range(-1, p.getNumJoints(hand, physicsClientId=c)):
        p.changeDynamics(hand, link, lateralFriction=1.0, physicsClientId=c)

    rows = p.getClosestPoints(hand, obj, 0.0, physicsClientId=c)
    penetration = max(0.0, -min((row[8] for row in rows), default=0.0))
    if penetration > max_penetration:
        return _not_started(result, mass, penetration)

    base = p.createConstraint(
        hand,
        -1,
        -1,
        -1,
        p.JOINT_FIXED,
        [0, 0, 0],
        [0, 0, 0],
        start.tolist(),
        [0, 0, 0, 1],
        quat,
        physicsClientId=c,
    )
    p.changeConstraint(base, start.tolist(), quat, maxForce=_HOLD_FORCE, physicsClientId=c)
    for name, value in joints.items():
        j = index[name]
        if name.endswith("_spread"):
            target, torque = value, _SPREAD_TORQUE
        elif name.endswith("_proximal"):
            target = spec.proximal_limit if closing is None else value + closing
            target, torque = min(target, spec.proximal_limit), grip_force * spec.proximal_length
        else:
            target = spec.distal_limit if closing is None else value + closing
            target, torque = min(target, spec.distal_limit), grip_force * spec.distal_length
        p.setJointMotorControl2(
            hand, j, p.POSITION_CONTROL, targetPosition=target, force=torque, physicsClientId=c
        )

    for _ in range(round(_SQUEEZE_S / TIME_STEP)):
        p.stepSimulation(physicsClientId=c)
    # The grip as it settled under the squeeze and gravity: the reference of "held".
    object2palm0 = np.linalg.inv(_pose(c, hand)) @ _pose(c, obj)
    seated = _displacement(np.linalg.inv(palm2world), object2palm0, com)
    for offset in _trajectory(lift, shake, rng):
        p.changeConstraint(
            base, (start + offset).tolist(), quat, maxForce=_HOLD_FORCE, physicsClientId=c
        )
        p.stepSimulation(physicsClientId=c)

    object2palm = np.linalg.inv(_pose(c, hand)) @ _pose(c, obj)
    displacement, angle = _displacement(object2palm0, object2palm, com)
    n_contacts = len(p.getContactPoints(hand, obj, physicsClientId=c))
    held = displacement <= hold_tolerance and n_contacts > 0
    return DynamicResult(
        outcome=DynamicOutcome.HELD if held else DynamicOutcome.DROPPED,
        displacement=displacement,
        rotation=angle,
        object2palm=object2palm,
        penetration=penetration,
        n_contacts=n_contacts,
        mass=mass,
        seated=seated[0],
    )


def _displacement(a: np.ndarray, b: np.ndarray, com: np.ndarray) -> tuple[float, float]:
    """Distance (metres) the point ``com`` (object frame) moves and the angle (radians) the
    object turns between the object-to-palm poses ``a`` and ``b``."""
    moved = b[:3, :3] @ com + b[:3, 3] - (a[:3, :3] @ com + a[:3, 3])
    turn = b[:3, :3] @ a[:3, :3].T
    angle = math.acos(float(np.clip(0.5 * (np.trace(turn) - 1.0), -1.0, 1.0)))
    return float(np.linalg.norm(moved)), angle
