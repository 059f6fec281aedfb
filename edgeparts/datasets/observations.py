"""Synthetic observation scenes for pose-estimation tests and benchmarks.

A *scene* is what a sensor would return when it looks at one of the analytic objects of
:mod:`edgeparts.datasets.solids` (the mug or the bracket) under a random, known pose:

- ``"full"``: the whole object surface (as if fused from many views);
- ``"partial"``: the part of the surface one camera sees (:func:`random_camera`,
  :func:`edgeparts.visibility.visible_points`), under a random full rotation;
- ``"partial+table"``: the object standing upright on a 300 x 300 mm table top, seen by one
  camera; the visible part of the table is kept as clutter.

Every scene is subsampled to a fixed number of points and receives Gaussian position and
normal noise (:func:`edgeparts.datasets.solids.perturb`). The true pose ``object2world`` maps the
object frame of :func:`sample_object` onto the scene, so :func:`add_distance` and
:func:`rotation_error` measure how far an estimate is from the truth.

Visibility is a point z-buffer, which is only as good as the sampling is dense: sample the
surface densely (50-100k points on the mug, or more precisely several points per pixel
footprint, see :func:`edgeparts.visibility.visible_points`), compute visibility, then subsample.
:func:`make_scene` does exactly this.

Frames follow docs/frames.md: a transform ``a2b`` maps points from frame a to frame b; the
world has z up; cameras use the OpenCV optical frame (z forward, x right, y down). All
lengths are metres and all angles radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from edgeparts import geometry
from edgeparts.datasets.solids import perturb, sample_bracket, sample_mug
from edgeparts.errors import Choice, InputError
from edgeparts.visibility import PIXEL_SIZE, visible_points

__all__ = [
    "Scene",
    "SceneObject",
    "SceneSetting",
    "add_distance",
    "make_scene",
    "random_camera",
    "rotation_error",
    "sample_object",
    "sample_table",
]

FloatArray = NDArray[np.float64]

# The mug of sample_mug (its default geometry, passed explicitly), metres.
_RO, _RI, _H, _B, _R_HANDLE, _R_TUBE = 0.040, 0.037, 0.100, 0.003, 0.025, 0.006
_MUG = {
    "outer_radius": _RO,
    "inner_radius": _RI,
    "height": _H,
    "bottom": _B,
    "handle_major_radius": _R_HANDLE,
    "handle_minor_radius": _R_TUBE,
}
_MUG_AREA = (
    2 * math.pi * _RO * _H  # outer wall
    + 2 * math.pi * _RI * (_H - _B)  # inner wall
    + math.pi * (_RO**2 - _RI**2)  # rim
    + math.pi * _RO**2  # outer bottom
    + math.pi * _RI**2  # inner bottom
    + 2 * math.pi**2 * _R_HANDLE * _R_TUBE  # half-torus handle
)  # m^2, about 0.0631
# The bracket of sample_bracket: box faces (the disks under the cylinders and the
# cylinders' free caps cancel) plus the lateral surfaces of the boss and the pin.
_BRACKET_AREA = (
    2 * (0.100 * 0.060 + 0.100 * 0.030 + 0.060 * 0.030)
    + 2 * math.pi * 0.010 * 0.040
    + 2 * math.pi * 0.006 * 0.025
)  # m^2, about 0.0251

_TABLE_SIZE = 0.300  # metres
_TRANSLATION_RANGE = 0.300  # metres, per axis, uniform in [-r, r]
_CAMERA_DISTANCE = 0.600  # metres
_DEFAULT_ELEVATION = (math.radians(20.0), math.radians(70.0))
_POINTS_PER_PIXEL = 6.0  # dense sampling: expected samples per pixel footprint (fronto-parallel)
_MIN_HANDLE_FRACTION = 0.03  # of the visible mug points
_MAX_CAMERA_DRAWS = 1000


class SceneObject(Choice):
    """The analytic objects a scene can show (see :mod:`edgeparts.datasets.solids`)."""

    MUG = "mug"
    BRACKET = "bracket"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("object_name", "objects")


class SceneSetting(Choice):
    """How much of the object a scene shows, and what else (see the module docstring)."""

    FULL = "full"
    PARTIAL = "partial"
    PARTIAL_TABLE = "partial+table"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("setting", "settings")


# --------------------------------------------------------------------------- validation


def _translation(t: ArrayLike) -> FloatArray:
    out = np.eye(4)
    out[:3, 3] = t
    return out


def _yaw(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


# --------------------------------------------------------------------------- cameras


def random_camera(
    rng: np.random.Generator,
    *,
    target: ArrayLike,
    distance: float = _CAMERA_DISTANCE,
    elevation: tuple[float, float] = _DEFAULT_ELEVATION,
) -> FloatArray:
    """A camera at ``distance`` from ``target``, at a random azimuth and elevation, looking at it.

    The azimuth is uniform in [0, 2 pi) and the elevation (the angle of the camera above the
    horizontal plane through ``target``, world z up) uniform in ``elevation``. The camera
    frame is OpenCV's optical frame: z (forward) points from the camera centre to ``target``,
    x (right) is horizontal and y (down) has a negative world z component.

    Parameters
    ----------
    rng : numpy.random.Generator
    target : array_like of shape (3,), metres
        The point looked at, world frame.
    distance : float, metres
        Distance from the camera centre to ``target``, > 0.
    elevation : (float, float), radians
        ``(low, high)`` with -pi/2 < low <= high < pi/2; default 20 to 70 degrees.

    Returns
    -------
    cam2world : ndarray of shape (4, 4)

    Raises
    ------
    InputError
        On a bad ``target``, ``distance``, ``elevation`` or ``rng``.
    """
    rng = geometry.check_rng(rng)
    try:
        goal = np.asarray(target, dtype=np.float64)
    except (TypeError, ValueError):
        goal = np.full(1, np.nan)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        msg = f"Expected target to be a finite point of shape (3,), metres, got {target!r}."
        raise InputError(msg)
    dist = geometry.check_scalar("distance", distance, "metres")
    try:
        low, high = (float(e) for e in elevation)
    except (TypeError, ValueError):
        msg = f"Expected elevation to be a pair (low, high) of radians, got {elevation!r}."
        raise InputError(msg) from None
    if not (-math.pi / 2 < low <= high < math.pi / 2):
        msg = (
            "Expected elevation (low, high) with -pi/2 < low <= high < pi/2 radians "
            f"(the camera cannot look straight down or up), got {elevation!r}."
        )
        raise InputError(msg)
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    el = rng.uniform(low, high)
    offset = np.array(
        [math.cos(el) * math.cos(azimuth), math.cos(el) * math.sin(azimuth), math.sin(el)]
    )
    z = -offset
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    cam2world = np.eye(4)
    cam2world[:3, :3] = np.stack([x, y, z], axis=1)
    cam2world[:3, 3] = goal + dist * offset
    return cam2world


# --------------------------------------------------------------------------- sampling


def sample_table(
    n: int, rng: np.random.Generator, *, size: float = _TABLE_SIZE, height: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Points uniform on a square table top, normal +z.

    Parameters
    ----------
    n : int
        Number of points, >= 1.
    rng : numpy.random.Generator
    size : float, metres
        Side of the square, > 0; centred at the origin in x and y (default 0.3).
    height : float, metres
        z of the table top.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    normals : ndarray of shape (n, 3)
        All (0, 0, 1).

    Raises
    ------
    InputError
        On a bad ``n``, ``rng``, ``size`` or ``height``.
    """
    n = geometry.check_count(n, "n")
    rng = geometry.check_rng(rng)
    side = geometry.check_scalar("size", size, "metres")
    try:
        z = float(height)
    except (TypeError, ValueError):
        z = float("nan")
    if not math.isfinite(z):
        msg = f"Expected height to be a finite number (metres), got {height!r}."
        raise InputError(msg)
    positions = np.empty((n, 3))
    positions[:, :2] = rng.uniform(-side / 2, side / 2, (n, 2))
    positions[:, 2] = z
    normals = np.zeros((n, 3))
    normals[:, 2] = 1.0
    return positions, normals


def sample_object(
    object_name: SceneObject | str, n: int, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Points uniform by area on ``"mug"`` or ``"bracket"``, object frame, outward normals.

    The mug is :func:`edgeparts.datasets.solids.sample_mug` with its default geometry (standing on
    z = 0); the bracket is :func:`edgeparts.datasets.solids.sample_bracket` (box bottom at
    z = -0.015 m). Use it for the model that is aligned to a :class:`Scene`.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    normals : ndarray of shape (n, 3)
    """
    name = SceneObject.parse(object_name)
    if name is SceneObject.MUG:
        return sample_mug(n, rng, **_MUG)
    return sample_bracket(n, rng)


def _object_area(name: SceneObject) -> float:
    return _MUG_AREA if name is SceneObject.MUG else _BRACKET_AREA


def _handle_mask(positions: FloatArray) -> NDArray[np.bool_]:
    """Mug points (object frame) on the handle: farther from the axis than the outer wall."""
    return np.hypot(positions[:, 0], positions[:, 1]) > _RO + 1e-7


# --------------------------------------------------------------------------- scenes


def _readonly(a: ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Scene:
    """A synthetic observation of one object under a known pose.

    The first ``n_object_points`` rows of ``positions`` / ``normals`` are object points, the
    remaining ``n_clutter_points`` rows are clutter (the table top).

    Attributes
    ----------
    positions : ndarray of shape (n, 3), metres, world frame
    normals : ndarray of shape (n, 3), unit vectors, world frame
        Outward surface normals (noisy).
    object2world : ndarray of shape (4, 4)
        The true pose: maps the object frame of :func:`sample_object` to the world.
    cam2world : ndarray of shape (4, 4) or None
        The camera of a partial view (OpenCV optical frame); None for ``"full"``.
    n_object_points, n_clutter_points : int
    object_name : SceneObject
    setting : SceneSetting
    """

    positions: FloatArray
    normals: FloatArray
    object2world: FloatArray
    cam2world: FloatArray | None
    n_object_points: int
    n_clutter_points: int
    object_name: SceneObject
    setting: SceneSetting

    def __post_init__(self) -> None:
        for name in ("positions", "normals", "object2world"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        if self.cam2world is not None:
            object.__setattr__(self, "cam2world", _readonly(self.cam2world))
        if len(self.positions) != self.n_object_points + self.n_clutter_points:
            msg = (
                f"Expected {self.n_object_points} + {self.n_clutter_points} points, "
                f"got {len(self.positions)}."
            )
            raise InputError(msg)

    @property
    def object_mask(self) -> NDArray[np.bool_]:
        """ndarray of shape (n,), bool: True for the object's points."""
        mask = np.zeros(len(self.positions), dtype=bool)
        mask[: self.n_object_points] = True
        return mask


def make_scene(
    object_name: SceneObject | str,
    setting: SceneSetting | str,
    rng: np.random.Generator,
    *,
    n_points: int = 3000,
    position_noise: float = 0.001,
    angle_noise: float = 0.09,
) -> Scene:
    """A random observation of the mug or the bracket, with its true pose.

    1. Sample the object surface (object frame, :func:`sample_object`): ``n_points`` points
       for ``"full"``; for the partial settings a dense sample with about 6 points per
       pixel footprint at 0.6 m (about 115k on the mug, 45k on the bracket; more if
       ``n_points`` needs it) for :func:`edgeparts.visibility.visible_points`.
    2. Draw the true pose ``object2world``: a uniform random rotation for ``"full"`` and
       ``"partial"``; for ``"partial+table"`` the object stands upright on the table top
       (its lowest point at the table's z), rotated by a uniform yaw about z. Then a
       translation uniform in [-0.3, 0.3] m per axis (the table moves with the object).
    3. ``"partial"``: keep the points visible from :func:`random_camera` at 0.6 m aimed at
       the object's centroid, elevation 20-70 degrees above the world's horizontal plane. For
       the mug the camera is redrawn until at least 3% of the visible points are on the
       handle, so that the roll about the mug's axis is observable.
       ``"partial+table"``: the same with a 300 x 300 mm table top under the object, sampled
       at the object's areal density; the object occludes the table.
    4. Subsample to ``n_points`` without replacement; with a table, object and table points
       in proportion to their visible areas (their visible dense counts).
    5. Add noise with :func:`edgeparts.datasets.solids.perturb`: Gaussian ``position_noise`` per
       axis and ``angle_noise`` normal rotation.

    Parameters
    ----------
    object_name : {"mug", "bracket"}
    setting : {"full", "partial", "partial+table"}
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same scene.
    n_points : int
        Points in the scene, >= 1 (default 3000).
    position_noise : float, metres
        Standard deviation per axis, >= 0 (default 1 mm).
    angle_noise : float, radians
        Standard deviation of the normal noise, >= 0 (default 0.09).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        On an unknown object or setting, or bad counts, noise or ``rng``.
    """
    name = SceneObject.parse(object_name)
    mode = SceneSetting.parse(setting)
    rng = geometry.check_rng(rng)
    n_points = geometry.check_count(n_points, "n_points")
    sigma_p = geometry.check_scalar("position_noise", position_noise, "metres", allow_zero=True)
    sigma_a = geometry.check_scalar("angle_noise", angle_noise, "radians", allow_zero=True)

    translation = _translation(rng.uniform(-_TRANSLATION_RANGE, _TRANSLATION_RANGE, 3))
    if mode is SceneSetting.FULL:
        rotation = np.eye(4)
        rotation[:3, :3] = geometry.matrix_from_quaternion(geometry.random_quaternions(1, rng)[0])
        object2world = translation @ rotation
        p, n = sample_object(name, n_points, rng)
        p, n = geometry.transform_oriented_points(object2world, p, n)
        p, n = perturb(p, n, rng, position_noise=sigma_p, angle_noise=sigma_a)
        return Scene(p, n, object2world, None, n_points, 0, name, mode)

    # Dense enough for the z-buffer, and for the requested number of visible points.
    footprint = _CAMERA_DISTANCE * PIXEL_SIZE
    density = max(_POINTS_PER_PIXEL / footprint**2, 10.0 * n_points / _object_area(name))
    with_table = mode is SceneSetting.PARTIAL_TABLE
    while True:
        p_obj, n_obj = sample_object(name, math.ceil(density * _object_area(name)), rng)
        on_handle = _handle_mask(p_obj) if name is SceneObject.MUG else None
        if with_table:
            # Upright on the table (z = 0 in the scene frame), yaw only.
            rest = _translation([0.0, 0.0, -float(p_obj[:, 2].min())])
            object2world = translation @ rest @ _yaw(rng.uniform(0.0, 2.0 * math.pi))
            p_tab, n_tab = sample_table(math.ceil(density * _TABLE_SIZE**2), rng)
            p_tab, n_tab = geometry.transform_oriented_points(translation, p_tab, n_tab)
        else:
            rotation = np.eye(4)
            rotation[:3, :3] = geometry.matrix_from_quaternion(
                geometry.random_quaternions(1, rng)[0]
            )
            object2world = translation @ rotation
            p_tab, n_tab = np.empty((0, 3)), np.empty((0, 3))
        p_obj, n_obj = geometry.transform_oriented_points(object2world, p_obj, n_obj)
        p_all, n_all = np.concatenate([p_obj, p_tab]), np.concatenate([n_obj, n_tab])
        m = len(p_obj)
        target = p_obj.mean(axis=0)
        for _ in range(_MAX_CAMERA_DRAWS):
            cam2world = random_camera(rng, target=target)
            seen = visible_points(p_all, n_all, cam2world)
            seen_obj, seen_tab = seen[:m], seen[m:]
            if on_handle is None:
                break
            count = int(seen_obj.sum())
            if count and np.count_nonzero(seen_obj & on_handle) >= _MIN_HANDLE_FRACTION * count:
                break
        else:  # pragma: no cover - the handle is visible from about half of all azimuths
            msg = f"No camera out of {_MAX_CAMERA_DRAWS} saw the mug's handle."
            raise RuntimeError(msg)
        n_seen_obj, n_seen_tab = int(seen_obj.sum()), int(seen_tab.sum())
        if n_seen_obj + n_seen_tab >= n_points:
            break
        density *= 2.0  # too few visible points for n_points: sample more densely
    n_keep_obj = round(n_points * n_seen_obj / (n_seen_obj + n_seen_tab))
    n_keep_obj = min(max(n_keep_obj, 1), n_seen_obj)
    n_keep_tab = n_points - n_keep_obj
    keep_obj = rng.choice(np.flatnonzero(seen_obj), n_keep_obj, replace=False)
    keep_tab = rng.choice(np.flatnonzero(seen_tab), n_keep_tab, replace=False) + m
    keep = np.concatenate([keep_obj, keep_tab])
    p, n = perturb(p_all[keep], n_all[keep], rng, position_noise=sigma_p, angle_noise=sigma_a)
    return Scene(p, n, object2world, cam2world, n_keep_obj, n_keep_tab, name, mode)


# --------------------------------------------------------------------------- metrics


def add_distance(
    model_points: ArrayLike, estimated_object2world: ArrayLike, true_object2world: ArrayLike
) -> float:
    """The ADD metric: mean distance between the model points under two poses.

    ``mean_i || T_est p_i - T_true p_i ||`` (Hinterstoisser et al. 2012), in metres. It is
    not symmetric-aware: a pose that maps a symmetric object onto itself counts as an error.

    Parameters
    ----------
    model_points : array_like of shape (n, 3), metres, object frame
    estimated_object2world, true_object2world : array_like of shape (4, 4)

    Returns
    -------
    float, metres

    Raises
    ------
    InputError
        On bad shapes, non-finite values or non-rigid transforms.
    """
    p = geometry.check_positions(model_points, name="model_points")
    if len(p) == 0:
        msg = "Expected at least one model point, got 0."
        raise InputError(msg)
    est = geometry.check_transform(estimated_object2world, "estimated_object2world")
    true = geometry.check_transform(true_object2world, "true_object2world")
    delta = p @ (est[:3, :3] - true[:3, :3]).T + (est[:3, 3] - true[:3, 3])
    return float(np.linalg.norm(delta, axis=1).mean())


def rotation_error(estimated: ArrayLike, true: ArrayLike) -> float:
    """Geodesic angle between the rotations of two poses, in radians, in [0, pi].

    Parameters
    ----------
    estimated, true : array_like of shape (4, 4)
        Rigid transforms (only the rotation blocks are compared).

    Returns
    -------
    float, radians

    Raises
    ------
    InputError
        On bad shapes, non-finite values or non-rigid transforms.
    """
    est = geometry.check_transform(estimated, "estimated")
    ref = geometry.check_transform(true, "true")
    delta = est[:3, :3].T @ ref[:3, :3]
    cosine = (np.trace(delta) - 1.0) / 2.0
    sine = np.linalg.norm(delta - delta.T) / (2.0 * math.sqrt(2.0))  # |axis| sin(angle)
    return float(np.arctan2(sine, cosine))
