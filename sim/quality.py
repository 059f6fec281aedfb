"""Ferrari-Canny grasp quality (epsilon and volume) exactly as GraspIt computes it.

Model
-----
Every contact is a point contact with Coulomb friction coefficient ``mu``. Its friction cone
is linearised by ``n_edges`` edges; edge ``j`` of a contact with inward unit normal ``n`` and
orthonormal tangents ``u``, ``v`` is the force

    f_j = n + mu (cos t_j u + sin t_j v),    t_j = 2 pi j / n_edges,

so every edge has a unit *normal* component and a tangential component of length ``mu``
(the edges are not normalised; this is GraspIt's ``frictionEdges``: ``(mu cos, mu sin, 1)``
in the contact frame). The torque of an edge is ``(p - centre) x f_j / torque_scale``, where
``torque_scale`` is GraspIt's ``maxRadius``: the largest distance from the object's centre of
mass to a vertex (:func:`max_radius`). Dividing by it makes torques and forces commensurate
and the quality independent of the object's size; without it the usual success threshold
0.05 means nothing (in metres nearly every grasp fails).

The L1 grasp wrench space is the convex hull of the union of all contacts' edge wrenches
(6-D, force first). Its epsilon is the radius of the largest origin-centred ball inside it:
the smallest distance from the origin to a hull facet, and 0 if the origin is not strictly
inside or the hull is degenerate (fewer than 7 wrenches, or wrenches in a lower-dimensional
subspace, for example two antipodal point contacts that cannot resist a torque about the
line joining them). Its volume is GraspIt's second measure. Contact normals point *into*
the object: the direction in which the finger pushes.

Units: positions, centre and torque scale in metres (any unit, as long as it is the same);
forces are in units of the normal force per contact (1), torques in units of
normal force x torque scale, so epsilon and volume are dimensionless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from edgeparts.errors import InputError
from edgeparts.geometry import check_positions, check_scalar

__all__ = [
    "GraspQuality",
    "QualitySettings",
    "ferrari_canny",
    "grasp_wrenches",
    "max_radius",
]

# "Qt" triangulates the output (scipy enables it anyway), "Qx" does exact pre-merges (the
# qhull default from 5-D up). Same facets and volume as scipy's default for 6-D input.
QHULL_OPTIONS = "Qt Qx"
# "QJ" joggles the input by ~1e-11 (relative) instead of merging facets: about 2x faster in
# 6-D and free of the "wide merge" topology errors that "Qt Qx" raises on about 1 in 500
# real mug grasps whose wrenches do span 6 dimensions; qhull seeds the joggle, so it is
# deterministic. On 480 mug grasps it agrees with QHULL_OPTIONS to 5e-10 in epsilon and 2e-8
# (relative) in volume, not to the 1e-12 of the exact options: it is the fallback of the exact
# hull, and the first choice of ``ferrari_canny(..., volume=False)``, where speed matters and
# 5e-10 in epsilon is far below the 0.05 threshold.
JOGGLE_OPTIONS = "QJ"
_WRENCH_DIM = 6
_ZERO_NORM = 1e-12
# When qhull fails: wrenches whose smallest singular value (about their mean) is below this
# fraction of the largest span fewer than 6 dimensions ("initial simplex is flat").
_FLAT = 1e-12


@dataclass(frozen=True)
class QualitySettings:
    """Parameters of the Ferrari-Canny quality.

    Parameters
    ----------
    mu : float
        Coulomb friction coefficient between finger and object, > 0 (dimensionless). The
        default 0.3 is GraspIt's own value for wood (the Barrett links) on glass, the lower
        end of its table (wood on plastic is 0.4). It is chosen because it reproduces the
        paper's base rate: on the PyBullet mug, random surface-normal grasps succeed
        12.8 / 23.7 / 36.2 / 71.5 % of the time at mu = 0.3 / 0.4 / 0.5 / 1.0, against
        12.6 % for the paper's mug.
    n_edges : int
        Number of edges of each linearised friction cone, >= 3 (GraspIt uses 8). Use an even
        number so that every edge has an opposite one; then epsilon grows with ``mu``.
    threshold : float
        A grasp succeeds when its epsilon is strictly greater than this, >= 0. The paper
        (after GraspIt) uses 0.05.
    """

    mu: float = 0.3
    n_edges: int = 8
    threshold: float = 0.05

    def __post_init__(self) -> None:
        mu = check_scalar("mu", self.mu, "friction coefficient")
        threshold = check_scalar("threshold", self.threshold, "epsilon", allow_zero=True)
        n_edges = self.n_edges
        if isinstance(n_edges, bool) or not isinstance(n_edges, int | np.integer):
            msg = f"Expected n_edges to be an integer >= 3, got {n_edges!r}."
            raise InputError(msg)
        if n_edges < 3:
            msg = (
                f"Expected n_edges to be an integer >= 3 (edges per friction cone), got {n_edges}."
            )
            raise InputError(msg)
        object.__setattr__(self, "mu", mu)
        object.__setattr__(self, "threshold", threshold)
        object.__setattr__(self, "n_edges", int(n_edges))


@dataclass(frozen=True)
class GraspQuality:
    """Ferrari-Canny quality of one grasp and the parameters it was computed with.

    Attributes
    ----------
    epsilon : float
        Smallest distance from the origin to a facet of the L1 grasp wrench space, >= 0
        (dimensionless: unit normal force, torques divided by ``torque_scale``).
    volume : float
        6-D volume of the grasp wrench space, 0 if the hull is degenerate, NaN if it was not
        computed (``ferrari_canny(..., volume=False)``).
    success : bool
        ``epsilon > settings.threshold``.
    settings : QualitySettings
        Friction coefficient, cone edges and threshold.
    torque_scale : float
        The length that divided the torques, metres.
    n_contacts : int
        Number of contacts.
    """

    epsilon: float
    volume: float
    success: bool
    settings: QualitySettings = field(default_factory=QualitySettings)
    torque_scale: float = 1.0
    n_contacts: int = 0

    def as_dict(self) -> dict[str, Any]:
        """Return the quality and its parameters as JSON-ready builtins."""
        return {
            "epsilon": float(self.epsilon),
            "volume": None if math.isnan(self.volume) else float(self.volume),
            "success": bool(self.success),
            "mu": float(self.settings.mu),
            "n_edges": int(self.settings.n_edges),
            "threshold": float(self.settings.threshold),
            "torque_scale": float(self.torque_scale),
            "n_contacts": int(self.n_contacts),
        }


def max_radius(vertices, centre) -> float:
    """Return GraspIt's ``maxRadius``: the largest distance from ``centre`` to a vertex.

    Parameters
    ----------
    vertices : array_like of shape (m, 3), metres
        Vertices of the object mesh, m >= 1.
    centre : array_like of shape (3,), metres
        Centre of mass (or whichever centre the torques are taken about).

    Returns
    -------
    float, metres
        The torque scale for :func:`ferrari_canny`, > 0.
    """
    pts = check_positions(vertices, "vertices")
    c = _check_centre(centre)
    if len(pts) == 0:
        msg = "Expected vertices with at least one row, got shape (0, 3)."
        raise InputError(msg)
    radius = float(np.linalg.norm(pts - c, axis=1).max())
    if radius <= 0.0:
        msg = "Expected vertices that are not all at the centre, got a maximum radius of 0."
        raise InputError(msg)
    return radius


def grasp_wrenches(
    positions,
    normals,
    centre,
    torque_scale: float,
    settings: QualitySettings | None = None,
    tangents=None,
    *,
    friction=None,
) -> np.ndarray:
    """Return the friction-cone edge wrenches of a set of point contacts.

    Parameters
    ----------
    positions : array_like of shape (k, 3), metres
        Contact points.
    normals : array_like of shape (k, 3)
        Contact normals pointing into the object (the direction the finger pushes); any
        non-zero length, normalised here.
    centre : array_like of shape (3,), metres
        Centre of mass the torques are taken about.
    torque_scale : float, metres
        Length that divides the torques, > 0 (GraspIt: the object's :func:`max_radius`).
    settings : QualitySettings, optional
        Friction coefficient and number of cone edges; default ``QualitySettings()``.
    tangents : array_like of shape (k, 3), optional
        First tangent ``u`` of every contact frame (edge ``t = 0``); projected onto the
        plane normal to the contact normal and normalised, must not be parallel to it.
        By default ``u`` is built from the world axis least aligned with the normal, which
        does not rotate with the contacts: rotating a 12-contact grasp changes its epsilon
        by about 2 % (up to 5 %) with 8 edges, as the polygonal cones turn about their
        normals. Pass tangents that move with the hand to make the result exactly
        invariant.
    friction : array_like of shape (k,), optional
        Each contact's own friction coefficient (> 0), for contacts between different
        materials (GraspIt: its ``cofTable``, e.g. the Barrett's wood links 0.3 and plastic
        palm 0.2 on glass); by default every contact has ``settings.mu``.

    Returns
    -------
    ndarray of shape (k * n_edges, 6)
        Rows ``i * n_edges + j`` are edge ``j`` of contact ``i``: force (3, units of the
        normal force) then torque (3, units of normal force x torque scale).
    """
    settings = _check_settings(settings)
    p, n, c, scale = _check_contacts(positions, normals, centre, torque_scale)
    u = _default_tangents(n) if tangents is None else _check_tangents(tangents, n)
    v = np.cross(n, u)
    angles = 2.0 * np.pi * np.arange(settings.n_edges) / settings.n_edges
    cos, sin = np.cos(angles)[None, :, None], np.sin(angles)[None, :, None]
    mu = _check_friction(friction, len(p), settings.mu)[:, None, None]
    forces = n[:, None, :] + mu * (cos * u[:, None, :] + sin * v[:, None, :])
    torques = np.cross((p - c)[:, None, :], forces) / scale
    return np.concatenate([forces, torques], axis=-1).reshape(-1, _WRENCH_DIM)


def ferrari_canny(
    positions,
    normals,
    centre,
    torque_scale: float,
    settings: QualitySettings | None = None,
    tangents=None,
    *,
    friction=None,
    volume: bool = True,
) -> GraspQuality:
    """Return the Ferrari-Canny epsilon and volume of the L1 grasp wrench space.

    Parameters
    ----------
    positions : array_like of shape (k, 3), metres
        Contact points.
    normals : array_like of shape (k, 3)
        Contact normals pointing into the object; normalised here, must be non-zero.
    centre : array_like of shape (3,), metres
        Centre of mass.
    torque_scale : float, metres
        Length that divides the torques, > 0 (GraspIt: the object's :func:`max_radius`).
    settings : QualitySettings, optional
        Friction, cone edges and success threshold; default ``QualitySettings()``.
    tangents : array_like of shape (k, 3), optional
        First tangent of every contact frame, see :func:`grasp_wrenches`.
    friction : array_like of shape (k,), optional
        Per-contact friction coefficients, see :func:`grasp_wrenches`.
    volume : bool
        Compute the volume (default). If False, the volume is reported as NaN and the 6-D
        hull is skipped when a cheap test proves epsilon = 0: the contact forces (or the
        torques) lie in a closed half-space through the origin, checked on the 3-D hull of
        the forces (torques) and verified on the wrenches themselves; the 6-D hull is then
        the joggled one (:data:`JOGGLE_OPTIONS`, about 2x faster in 6-D). Epsilon agrees
        with the exact path to about 1e-9; on the PyBullet mug about half of the grasps are
        skipped.

    Returns
    -------
    GraspQuality
        Epsilon (0 if the origin is not strictly inside the hull or the hull is degenerate),
        volume (0 if degenerate, NaN if not computed), success and the parameters used.
    """
    settings = _check_settings(settings)
    wrenches = grasp_wrenches(
        positions, normals, centre, torque_scale, settings, tangents, friction=friction
    )
    scale = float(torque_scale)
    epsilon, vol = _hull_quality(wrenches, volume=volume)
    return GraspQuality(
        epsilon=epsilon,
        volume=vol,
        success=epsilon > settings.threshold,
        settings=settings,
        torque_scale=scale,
        n_contacts=len(wrenches) // settings.n_edges,
    )


def _hull_quality(wrenches: np.ndarray, *, volume: bool = True) -> tuple[float, float]:
    """Return (epsilon, volume) of the convex hull of (m, 6) wrenches; (0, 0) if degenerate.

    The hull uses :data:`QHULL_OPTIONS`; if qhull fails on wrenches that do span 6
    dimensions (a "wide merge" topology error, about 1 in 500 mug grasps), it is retried
    with :data:`JOGGLE_OPTIONS`. With ``volume=False`` the volume is NaN, the hull is
    skipped when :func:`_outside_a_projection` proves that the origin is not strictly inside,
    and the options are tried the other way round (joggled first: faster).
    """
    if len(wrenches) <= _WRENCH_DIM:
        return 0.0, 0.0
    if not volume and _outside_a_projection(wrenches):
        return 0.0, math.nan
    first, second = (QHULL_OPTIONS, JOGGLE_OPTIONS) if volume else (JOGGLE_OPTIONS, QHULL_OPTIONS)
    try:
        hull = ConvexHull(wrenches, qhull_options=first)
    except QhullError:
        spread = np.linalg.svd(wrenches - wrenches.mean(axis=0), compute_uv=False)
        if spread[-1] <= _FLAT * spread[0]:  # the wrenches span fewer than 6 dimensions
            return 0.0, 0.0
        try:
            hull = ConvexHull(wrenches, qhull_options=second)
        except QhullError:
            return 0.0, 0.0
    # equations: unit outward normal a and offset b with a.x + b <= 0 inside.
    offsets = hull.equations[:, -1]
    vol = float(hull.volume) if volume else math.nan
    if (offsets >= 0.0).any():
        return 0.0, vol
    return float(-offsets.max()), vol


def _outside_a_projection(wrenches: np.ndarray) -> bool:
    """True if the forces or the torques of (m, 6) ``wrenches`` lie in a closed half-space
    ``w . x >= 0``: then the origin is not strictly inside their 6-D hull (the projection
    of the hull would not contain it strictly either), and epsilon is 0.

    The candidate ``w`` is the outward normal, negated, of the 3-D hull facet nearest to
    the origin, taken only if the origin is on or beyond that facet; it is then verified on
    the wrenches. False means "not proven" (the 6-D hull decides).
    """
    for part in (wrenches[:, :3], wrenches[:, 3:]):
        try:
            hull = ConvexHull(part)
        except QhullError:  # flat projection: leave it to the 6-D test
            continue
        row = int(np.argmax(hull.equations[:, -1]))
        if hull.equations[row, -1] < 0.0:
            continue  # the origin is strictly inside this projection
        w = -hull.equations[row, :3]
        if float((part @ w).min()) >= 0.0:
            return True
    return False


def _check_friction(friction: object, k: int, default: float) -> np.ndarray:
    """Per-contact friction coefficients (k,): ``friction`` checked, or ``default`` for all."""
    if friction is None:
        return np.full(k, float(default))
    try:
        mu = np.asarray(friction, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"Expected friction as numbers of shape ({k},), got {type(friction).__name__}."
        raise InputError(msg) from err
    if mu.shape != (k,):
        msg = f"Expected friction coefficients of shape ({k},) (one per contact), got {mu.shape}."
        raise InputError(msg)
    if not (np.isfinite(mu).all() and (mu > 0).all()):
        msg = f"Expected friction coefficients > 0 and finite, got {np.array2string(mu)}."
        raise InputError(msg)
    return mu


def _check_settings(settings: object) -> QualitySettings:
    if settings is None:
        return QualitySettings()
    if not isinstance(settings, QualitySettings):
        msg = f"Expected settings to be a QualitySettings, got {type(settings).__name__}."
        raise InputError(msg)
    return settings


def _check_centre(centre: object) -> np.ndarray:
    try:
        arr = np.asarray(centre)
    except (TypeError, ValueError) as err:
        msg = f"Expected centre to be a numeric array of shape (3,), got {type(centre).__name__}."
        raise InputError(msg) from err
    if arr.shape != (3,):
        msg = f"Expected centre with shape (3,), got {arr.shape}."
        raise InputError(msg)
    return check_positions(arr[None, :], "centre")[0]


def _check_contacts(
    positions: object, normals: object, centre: object, torque_scale: object
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    p = check_positions(positions, "positions")
    n = check_positions(normals, "normals")
    if n.shape != p.shape:
        msg = f"Expected normals with the shape of positions {p.shape}, got {n.shape}."
        raise InputError(msg)
    c = _check_centre(centre)
    scale = check_scalar("torque_scale", torque_scale, "metres")
    return p, _normalise(n, "normals"), c, scale


def _normalise(vectors: np.ndarray, name: str) -> np.ndarray:
    norms = np.linalg.norm(vectors, axis=1)
    bad = norms <= _ZERO_NORM
    if bad.any():
        msg = f"Expected {name} to be non-zero, got a zero vector at row {int(np.argmax(bad))}."
        raise InputError(msg)
    return vectors / norms[:, None]


def _default_tangents(normals: np.ndarray) -> np.ndarray:
    """Unit vectors orthogonal to (k, 3) unit ``normals``, from the least aligned world axis."""
    axes = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
    u = axes - np.sum(axes * normals, axis=1, keepdims=True) * normals
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _check_tangents(tangents: object, normals: np.ndarray) -> np.ndarray:
    t = check_positions(tangents, "tangents")
    if t.shape != normals.shape:
        msg = f"Expected tangents with the shape of normals {normals.shape}, got {t.shape}."
        raise InputError(msg)
    u = t - np.sum(t * normals, axis=1, keepdims=True) * normals
    norms = np.linalg.norm(u, axis=1)
    lengths = np.linalg.norm(t, axis=1)
    bad = (norms <= 1e-9 * lengths) | (lengths <= _ZERO_NORM)
    if bad.any():
        row = int(np.argmax(bad))
        msg = f"Expected tangents not parallel to the normals, got a parallel one at row {row}."
        raise InputError(msg)
    return u / norms[:, None]
