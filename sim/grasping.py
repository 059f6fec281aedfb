"""Kinematic grasp execution with the Barrett-like hand, as GraspIt's "auto grasp".

:func:`execute_grasp` reproduces the paper's simulated grasps (Sec. V-A): no dynamics; the
hand approaches along its z axis until it touches the object, then every finger closes
until it touches and stops. :func:`surface_normal_poses` is the paper's surface-normal
planner (Sec. V-A-1).

Motion without penetration
--------------------------
Every motion (the approach, a finger's closing) is one scalar parameter ``t`` (metres of
travel, radians of a joint) and a bound ``rate`` on how far any point of the moving links
travels per unit of ``t`` (1 for a translation, the largest distance from the joint axis to
a link point for a rotation). With ``d`` the distance from the moving links to the object
(:meth:`Hand.min_distance`, queried within ``step`` only, since PyBullet returns one point
per triangle of a concave mesh inside the query radius), advancing ``t`` by
``(d - tolerance / 2) / rate`` -- or ``r / rate`` when nothing is within the query radius
``r`` -- cannot make the links penetrate: this is conservative advancement. The radius
starts at ``step`` and doubles after each query that finds nothing (up to
``_MAX_RADIUS_STEPS`` steps), so motions through free space take a few queries; it falls
back to ``step`` as soon as something is within it. A link touches when
``0 <= d <= tolerance`` (half GraspIt's contact threshold, see :func:`execute_grasp`). If
PyBullet's distances ever disagree with the bound (a negative
distance after a step), the step is refined by bisection.

Finger closing (BarrettHand breakaway)
--------------------------------------
The proximal and distal joints close together (distal rate ``coupling`` = 1/3 of the
proximal rate). If the distal link touches first, the finger stops. If the proximal link
touches (or reaches its limit), it stops and the distal joint alone closes on until it
touches or reaches its limit. Fingers do not collide with each other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import (
    check_count,
    check_positions,
    check_rng,
    check_scalar,
    quaternion_from_matrix,
    xyzw_from_wxyz,
)

from .hand import Hand, check_pose

__all__ = ["GraspResult", "GraspStatus", "execute_grasp", "surface_normal_poses"]

_BISECTIONS = 40
_MAX_RADIUS_STEPS = 4  # the query radius grows up to this many steps in free space
_ALL_LINKS = -2  # for _min_distance: every link of the hand (-1 is the palm)


class GraspStatus(Choice):
    """Outcome of :func:`execute_grasp`."""

    OK = "ok"
    START_IN_COLLISION = "start_in_collision"
    NO_CONTACT = "no_contact"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("grasp status", "statuses")


@dataclass(frozen=True, eq=False)
class GraspResult:
    """A kinematically executed grasp; arrays are read-only.

    Attributes
    ----------
    status : GraspStatus
    palm2object : ndarray of shape (4, 4), metres
        Palm pose reached (after the approach), palm frame to object frame.
    spread : float, radians
    proximal, distal : ndarray of shape (3,), radians
        Final joint angles of F1, F2, F3 (distal beyond the fixed offset).
    positions : ndarray of shape (k, 3), metres
        Contact points on the object surface, object frame.
    normals : ndarray of shape (k, 3)
        Unit contact normals pointing into the object (the direction the hand pushes),
        object frame.
    links : ndarray of shape (k,), int
        Hand link index of each contact (-1 is the palm).
    fingers : ndarray of shape (k,), int
        Finger of each contact: 0, 1, 2 for F1, F2, F3, -1 for the palm.
    n_fingers_in_contact : int
        Number of distinct fingers with at least one contact (0 to 3).
    """

    status: GraspStatus
    palm2object: np.ndarray
    spread: float
    proximal: np.ndarray
    distal: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    links: np.ndarray
    fingers: np.ndarray
    n_fingers_in_contact: int

    def __post_init__(self) -> None:
        for name in ("palm2object", "proximal", "distal", "positions", "normals"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for name in ("links", "fingers"):
            ids = np.array(getattr(self, name), dtype=np.int64).reshape(-1)
            ids.setflags(write=False)
            object.__setattr__(self, name, ids)

    @property
    def n_contacts(self) -> int:
        """Number of contacts k."""
        return int(self.positions.shape[0])


def _advance(
    set_param: Callable[[float], None],
    probe: Callable[[float], list[float]],
    rates: Sequence[float],
    start: float,
    stop: float,
    step: float,
    tolerance: float,
    initial: list[float] | None = None,
) -> tuple[float, list[float]]:
    """Conservative advancement of one parameter from ``start`` to ``stop`` (see module doc).

    ``probe(radius)`` returns the distance of each moving link (inf if farther than
    ``radius``); ``rates`` bounds each link's point displacement per unit of the parameter.
    Returns the final parameter and the final distances; some distance is <= ``tolerance``
    unless the parameter reached ``stop``; the links are left at the returned parameter.
    ``initial``: the distances ``probe(step)`` returns at ``start`` when the links are
    already there (saves a set and a probe).
    """
    t = start
    radius, max_radius = step, _MAX_RADIUS_STEPS * step
    if initial is None:
        set_param(t)
        d = probe(radius)
    else:
        d = initial
    while min(d) > tolerance and t < stop:
        if len(d) == 1:
            d0 = d[0]
            delta = (radius if math.isinf(d0) else d0 - 0.5 * tolerance) / rates[0]
        else:
            delta = min(
                (radius if math.isinf(dk) else dk - 0.5 * tolerance) / rate
                for dk, rate in zip(d, rates, strict=True)
            )
        # Nothing within the radius: query farther next time; something: back to step.
        radius = min(2.0 * radius, max_radius) if all(map(math.isinf, d)) else step
        t_new = min(t + delta, stop)
        set_param(t_new)
        d_new = probe(radius)
        if min(d_new) < 0.0:  # PyBullet disagrees with the bound: bisect [t, t_new]
            lo, hi, d_lo = t, t_new, d
            for _ in range(_BISECTIONS):
                mid = 0.5 * (lo + hi)
                set_param(mid)
                d_mid = probe(radius)
                if min(d_mid) < 0.0:
                    hi = mid
                elif min(d_mid) > tolerance:
                    lo, d_lo = mid, d_mid
                else:
                    return mid, d_mid
            set_param(lo)
            return lo, d_lo
        t, d = t_new, d_new
    return t, d


def _min_distance(client: int, hand_body: int, body: int, radius: float, link: int) -> float:
    """Smallest signed distance (metres) from hand link ``link`` (all links if -2) to ``body``
    within ``radius``, inf if nothing is that close; :meth:`Hand.min_distance` without the
    wrapper calls, for the inner loops."""
    if link == _ALL_LINKS:
        rows = p.getClosestPoints(hand_body, body, radius, physicsClientId=client)
    else:
        rows = p.getClosestPoints(hand_body, body, radius, linkIndexA=link, physicsClientId=client)
    return min((row[8] for row in rows), default=math.inf)


class _Approach:
    """Places the hand at ``start`` translated by ``t`` along its own z axis.

    The orientation is converted to a quaternion once; the positions are computed exactly
    as :func:`_translated` does, so the poses are bit-identical to
    ``hand.set_pose(_translated(start, t))``.
    """

    def __init__(self, hand: Hand, start: np.ndarray) -> None:
        self.client, self.body = hand.client, hand.body
        self.origin, self.axis = start[:3, 3].copy(), start[:3, 2].copy()
        self.quaternion = xyzw_from_wxyz(quaternion_from_matrix(start[:3, :3])).tolist()

    def __call__(self, t: float) -> None:
        p.resetBasePositionAndOrientation(
            self.body,
            (self.origin + t * self.axis).tolist(),
            self.quaternion,
            physicsClientId=self.client,
        )


def _translated(pose: np.ndarray, distance: float) -> np.ndarray:
    """``pose`` moved by ``distance`` (metres) along its own z axis."""
    out = pose.copy()
    out[:3, 3] += distance * pose[:3, 2]
    return out


def _distinct_contacts(on_body: np.ndarray, on_hand: np.ndarray, merge: float) -> list[int]:
    """GraspIt's ``removeContactDuplicates``: rows sorted by distance, each kept unless a kept
    row has both its points (on the object and on the link) within ``merge`` of its own."""
    kept: list[int] = []
    for i in range(len(on_body)):
        if not any(
            np.linalg.norm(on_body[i] - on_body[j]) < merge
            and np.linalg.norm(on_hand[i] - on_hand[j]) < merge
            for j in kept
        ):
            kept.append(i)
    return kept


def _close_finger(hand: Hand, body: int, finger: int, step: float, tolerance: float) -> None:
    """Close one finger with the coupled, breakaway law; leaves it at its final angles."""
    spec, c = hand.spec, hand.client
    prox, dist = hand.proximal[finger], hand.distal[finger]
    reach_p, reach_d = spec.reach("proximal"), spec.reach("distal")
    # A distal point is at most proximal_length + reach_d from the proximal axis.
    rate_coupled = spec.proximal_length + reach_d * (1.0 + spec.coupling)

    def set_coupled(q: float) -> None:
        p.resetJointState(hand.body, prox, q, physicsClientId=c)
        p.resetJointState(
            hand.body, dist, min(spec.coupling * q, spec.distal_limit), physicsClientId=c
        )

    hb = hand.body

    def probe_both(radius: float) -> list[float]:
        return [
            _min_distance(c, hb, body, radius, prox),
            _min_distance(c, hb, body, radius, dist),
        ]

    q_p, (d_p, d_d) = _advance(
        set_coupled,
        probe_both,
        (reach_p, rate_coupled),
        0.0,
        spec.proximal_limit,
        step,
        tolerance,
    )
    if d_d <= tolerance and d_p > tolerance:
        return  # the distal link stopped the whole finger
    # Breakaway: the proximal link touched or reached its limit; the distal closes on.
    q_d0 = min(spec.coupling * q_p, spec.distal_limit)

    def set_distal(q: float) -> None:
        p.resetJointState(hand.body, dist, q, physicsClientId=c)

    def probe_distal(radius: float) -> list[float]:
        return [_min_distance(c, hb, body, radius, dist)]

    # The links are at (q_p, q_d0) already and d_d is the distal distance there.
    _advance(
        set_distal,
        probe_distal,
        (reach_d,),
        q_d0,
        spec.distal_limit,
        step,
        tolerance,
        initial=[d_d],
    )


def _contacts(
    hand: Hand, body: int, world2object: np.ndarray, threshold: float, merge: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contacts of every hand link within ``threshold`` of ``body``, in the object frame.

    As GraspIt's collision code finds them: every closest-point pair within the threshold
    (PyBullet returns one per triangle of a concave mesh), then duplicates merged
    (:func:`_distinct_contacts`). The normal is the direction between the two closest
    points, PyBullet's ``contactNormalOnB`` negated so that it points into the object.
    """
    positions, normals, links = [], [], []
    for link in hand.links:
        rows = hand.closest_points(body, threshold, link)
        rows = [row for row in rows if row[8] >= 0.0]  # touching, not penetrating
        if not rows:
            continue
        rows = sorted(rows, key=lambda row: row[8])
        on_hand = np.array([row[5] for row in rows], dtype=np.float64)
        on_body = np.array([row[6] for row in rows], dtype=np.float64)
        # contactNormalOnB points from B (the object) to A (the hand): negate for "into".
        into = -np.array([row[7] for row in rows], dtype=np.float64)
        keep = _distinct_contacts(on_body, on_hand, merge)
        positions.append(on_body[keep])
        normals.append(into[keep])
        links.extend([link] * len(keep))
    if not positions:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    pos_w, nrm_w = np.concatenate(positions), np.concatenate(normals)
    nrm_w /= np.maximum(np.linalg.norm(nrm_w, axis=1, keepdims=True), 1e-300)
    R, t = world2object[:3, :3], world2object[:3, 3]
    fingers = [-1 if hand.finger_of(k) is None else hand.finger_of(k) for k in links]
    return pos_w @ R.T + t, nrm_w @ R.T, np.array(links), np.array(fingers, dtype=np.int64)


def execute_grasp(
    client: int,
    hand: Hand,
    body: int,
    palm2object: object,
    object2world: object | None = None,
    *,
    spread: float = 0.0,
    backoff: float = 0.10,
    overshoot: float = 0.05,
    step: float = 0.002,
    threshold: float = 1e-4,
    merge_distance: float = 3e-3,
) -> GraspResult:
    """Execute a grasp kinematically: approach along +z until contact, close the fingers.

    The hand starts fully open (spread ``spread``) at ``palm2object`` moved by ``backoff``
    along its -z axis, and is rejected if it penetrates the object there. It then moves
    along +z until any link (palm or finger) touches the object, or until it has passed the
    requested pose by ``overshoot``. Each finger then closes with the BarrettHand breakaway
    law until it touches the object or reaches its joint limits (module docstring). No link
    penetrates the object at any time.

    Contact follows GraspIt (``Contact::THRESHOLD``, ``World::findContacts``): a motion
    stops when a link's gap to the object is below ``threshold / 2``; the contacts are
    then every closest-point pair within ``threshold`` of each link, with duplicates merged
    (two contacts whose points on the object and on the link are both within
    ``merge_distance`` are one, the closer kept: ``removeContactDuplicates``).

    Parameters
    ----------
    client : int
        PyBullet client id holding ``hand`` and ``body``.
    hand : Hand
        The hand; its pose and joints are changed.
    body : int
        PyBullet body id of the (static) object.
    palm2object : array_like of shape (4, 4), metres
        Requested palm pose in the object frame; its z axis is the approach direction.
    object2world : array_like of shape (4, 4), metres, optional
        Where ``body``'s frame is in the world (identity if None). It must match the body's
        pose in ``client``; it is used to place the hand and to express the contacts.
    spread : float, radians
        Spread of F1 and F2, in [0, hand.spec.spread_limit].
    backoff : float, metres
        Start distance behind the requested pose, >= 0.
    overshoot : float, metres
        How far past the requested pose the approach may go, >= 0.
    step : float, metres
        Distance query radius near the object, and the largest displacement of any hand
        point per motion step when nothing is within it; > 0. In free space the radius
        doubles per empty query, up to 4 ``step`` (larger radii return one point per
        triangle within them and cost more than they save). Smaller steps are not more accurate
        (conservative advancement never tunnels through thin walls), only slower.
    threshold : float, metres
        GraspIt's contact threshold, > 0: 0.1 mm (its value from 2010 until December 2016,
        so the paper's; 0.2 mm since).
    merge_distance : float, metres
        Contacts closer than this are one (GraspIt's ``CONTACT_DUPLICATE_THRESHOLD``,
        3 mm), > 0.

    Returns
    -------
    GraspResult
        Status ``OK`` (contacts collected), ``START_IN_COLLISION`` (hand left at the start
        pose, no contacts) or ``NO_CONTACT`` (hand open at the end of its travel).

    Raises
    ------
    InputError
        If a pose is not a rigid (4, 4) transform, a parameter is out of range, or the ids
        do not name bodies of ``client``.
    """
    if not isinstance(hand, Hand):
        msg = f"Expected hand to be an edgeparts.sim.hand.Hand, got {type(hand).__name__}."
        raise InputError(msg)
    if client != hand.client:
        msg = f"Expected client {hand.client} (the hand's client), got {client!r}."
        raise InputError(msg)
    if isinstance(body, bool) or not isinstance(body, int) or body == hand.body:
        msg = f"Expected body to be the integer id of an object other than the hand, got {body!r}."
        raise InputError(msg)
    try:
        p.getBodyInfo(body, physicsClientId=client)
    except p.error as err:
        msg = f"Expected body to be a body id of client {client}, got {body}."
        raise InputError(msg) from err
    palm2object = check_pose("palm2object", palm2object)
    object2world = np.eye(4) if object2world is None else check_pose("object2world", object2world)
    backoff = check_scalar("backoff", backoff, "metres", allow_zero=True)
    overshoot = check_scalar("overshoot", overshoot, "metres", allow_zero=True)
    step = check_scalar("step", step, "metres")
    threshold = check_scalar("threshold", threshold, "metres")
    merge = check_scalar("merge_distance", merge_distance, "metres")
    tolerance = 0.5 * threshold  # motions stop below half the threshold (GraspIt)
    spread = float(spread)
    if not 0.0 <= spread <= hand.spec.spread_limit:
        msg = f"Expected spread in [0, {hand.spec.spread_limit:.6g}] radians, got {spread!r}."
        raise InputError(msg)

    world2object = np.linalg.inv(object2world)
    start = _translated(object2world @ palm2object, -backoff)
    hand.set_joints(spread, np.zeros(3), np.zeros(3))
    hand.set_pose(start)

    def result(status: GraspStatus, palm2world: np.ndarray, contacts: tuple) -> GraspResult:
        spread_now, qp, qd = hand.joints()
        positions, normals, links, fingers = contacts
        return GraspResult(
            status=status,
            palm2object=world2object @ palm2world,
            spread=spread_now,
            proximal=qp,
            distal=qd,
            positions=positions,
            normals=normals,
            links=links,
            fingers=fingers,
            n_fingers_in_contact=len({int(f) for f in fingers if f >= 0}),
        )

    empty = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64))
    d_start = _min_distance(client, hand.body, body, step, _ALL_LINKS)
    if d_start < 0.0:
        return result(GraspStatus.START_IN_COLLISION, start, empty)

    travel, d = _advance(
        _Approach(hand, start),
        lambda radius: [_min_distance(client, hand.body, body, radius, _ALL_LINKS)],
        (1.0,),
        0.0,
        backoff + overshoot,
        step,
        tolerance,
        initial=[d_start],
    )
    reached = _translated(start, travel)
    if d[0] > tolerance:
        return result(GraspStatus.NO_CONTACT, reached, empty)
    for finger in range(3):
        _close_finger(hand, body, finger, step, tolerance)
    contacts = _contacts(hand, body, world2object, threshold, merge)
    return result(GraspStatus.OK, reached, contacts)


def _perpendicular_basis(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (u, v) per row with (u, v, z) right-handed orthonormal."""
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(helper, z)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(z, u)


def surface_normal_poses(
    points: object,
    normals: object,
    count: int,
    rng: np.random.Generator,
    *,
    standoff: float = 0.02,
) -> np.ndarray:
    """The paper's surface-normal planner (Sec. V-A-1): palms facing random surface points.

    For each pose a surface point ``a`` with outward normal ``n`` is drawn uniformly (with
    replacement); the palm's z axis (approach) is ``-n``, so the palm is perpendicular to
    the normal and faces the surface; the roll about z is uniform in [0, 2 pi); the palm
    origin is at ``a + standoff n``. :func:`execute_grasp` then approaches from there.

    Parameters
    ----------
    points : array_like of shape (n, 3), metres
        Surface points, object frame.
    normals : array_like of shape (n, 3)
        Outward surface normals (normalised here; must be non-zero).
    count : int
        Number of poses, >= 1.
    rng : numpy.random.Generator
        Draws the points (first) and the rolls.
    standoff : float, metres
        Distance of the palm origin from the surface point along the normal, >= 0.

    Returns
    -------
    ndarray of shape (count, 4, 4), metres
        Palm-to-object poses.

    Raises
    ------
    InputError
        If the arrays have the wrong shape, are empty or not finite, a normal is zero,
        ``count`` < 1 or ``standoff`` < 0.
    """
    pts = check_positions(points, "points")
    nrm = check_positions(normals, "normals")
    if pts.shape[0] == 0 or nrm.shape != pts.shape:
        msg = (
            f"Expected points and normals with the same shape (n, 3), n >= 1, got "
            f"{pts.shape} and {nrm.shape}."
        )
        raise InputError(msg)
    norms = np.linalg.norm(nrm, axis=1)
    if (norms < 1e-12).any():
        msg = f"Expected non-zero normals, got a zero normal at row {int(np.argmin(norms))}."
        raise InputError(msg)
    count = check_count(count, "count")
    rng = check_rng(rng)
    standoff = check_scalar("standoff", standoff, "metres", allow_zero=True)
    idx = rng.integers(pts.shape[0], size=count)
    roll = rng.uniform(0.0, 2.0 * math.pi, size=count)[:, None]
    n = nrm[idx] / norms[idx, None]
    z = -n
    u, v = _perpendicular_basis(z)
    x = np.cos(roll) * u + np.sin(roll) * v
    poses = np.zeros((count, 4, 4))
    poses[:, :3, 0] = x
    poses[:, :3, 1] = np.cross(z, x)
    poses[:, :3, 2] = z
    poses[:, :3, 3] = pts[idx] + standoff * n
    poses[:, 3, 3] = 1.0
    return poses
