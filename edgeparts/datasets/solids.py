"""Analytic test objects sampled uniformly by area, grasps on them, and noise.

Two solids with exactly known surfaces are used across edgeparts by tests, the demo and the
benchmarks:

- a **mug** (:func:`sample_mug`): an open cylinder with a 3 mm wall and bottom and a
  half-torus handle, the object of the measured Nuklei figures in benchmarks/anchors.toml;
- a **bracket** (:func:`sample_bracket`): a box with two off-centre cylinders, which no
  rotation maps onto itself, for pose estimation that must have a unique answer.

Both return points drawn uniformly by area, with the *outward* unit normal of the surface
(pointing out of the solid material). Each surface patch receives a multinomial share of
the points in proportion to its exact area, and the points are returned in random order,
so any prefix of the arrays is itself a uniform sample.

:func:`surface_grasps` turns surface points into gripper poses (position + unit quaternion
(w, x, y, z)), and :func:`perturb` and :func:`perturb_poses` add Gaussian noise to oriented
points and to poses. All lengths are metres, all angles radians. Every function that draws
random numbers takes an explicit ``rng: numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from edgeparts import geometry
from edgeparts.errors import InputError

__all__ = ["perturb", "perturb_poses", "sample_bracket", "sample_mug", "surface_grasps"]

FloatArray = NDArray[np.float64]
PatchSampler = Callable[[int, np.random.Generator], tuple[FloatArray, FloatArray]]

_TWO_PI = 2.0 * np.pi
_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])

# The bracket (see sample_bracket). Box half sizes, metres.
_BOX_HALF = np.array([0.050, 0.030, 0.015])
# Boss on the top face: base centre, frame rows (e1, e2, axis), radius, length.
_BOSS_BASE = np.array([0.030, 0.012, 0.015])
_BOSS_FRAME = np.stack([_EX, _EY, _EZ])
_BOSS_RADIUS = 0.010
_BOSS_LENGTH = 0.040
# Pin on the +y side face.
_PIN_BASE = np.array([-0.028, 0.030, 0.004])
_PIN_FRAME = np.stack([_EZ, _EX, _EY])
_PIN_RADIUS = 0.006
_PIN_LENGTH = 0.025


# --------------------------------------------------------------------------- validation


def _check_batch(name: str, array: ArrayLike, width: int) -> FloatArray:
    values = np.asarray(array, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != width or values.shape[0] == 0:
        msg = f"Expected {name} with shape (n, {width}) and n >= 1, got {values.shape}."
        raise InputError(msg)
    if not np.all(np.isfinite(values)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(values), axis=1)))
        msg = f"Expected finite {name}, got {bad} rows with NaN or infinity."
        raise InputError(msg)
    return values


def _check_unit_rows(name: str, array: ArrayLike, width: int, count: int) -> FloatArray:
    values = _check_batch(name, array, width)
    if values.shape[0] != count:
        msg = f"Expected {name} with {count} rows to match the positions, got {values.shape[0]}."
        raise InputError(msg)
    norms = np.linalg.norm(values, axis=1)
    if np.any(norms < 1e-12):
        msg = (
            f"Expected {name} to be non-zero vectors (they are normalised), "
            f"got {int(np.count_nonzero(norms < 1e-12))} rows of length < 1e-12."
        )
        raise InputError(msg)
    return values / norms[:, None]


# --------------------------------------------------------------------------- patch samplers


def _fill(count: int, acceptance: float, draw: Callable[[int], FloatArray]) -> FloatArray:
    """Rejection sampling: call ``draw(m)`` (returns the accepted rows) until ``count``."""
    chunks: list[FloatArray] = []
    have = 0
    while have < count:
        batch = draw(int(1.1 * (count - have) / acceptance) + 16)
        chunks.append(batch)
        have += batch.shape[0]
    if not chunks:
        return np.empty((0,))
    return np.concatenate(chunks)[:count]


def _cylinder_side(
    count: int,
    rng: np.random.Generator,
    base: FloatArray,
    frame: FloatArray,
    radius: float,
    length: float,
    sign: float,
) -> tuple[FloatArray, FloatArray]:
    """Lateral surface of a cylinder from ``base`` along ``frame[2]``; normal ``sign`` * radial."""
    theta = rng.uniform(0.0, _TWO_PI, count)
    t = rng.uniform(0.0, length, count)
    radial = np.cos(theta)[:, None] * frame[0] + np.sin(theta)[:, None] * frame[1]
    positions = base + radius * radial + t[:, None] * frame[2]
    return positions, sign * radial


def _annulus(
    count: int,
    rng: np.random.Generator,
    centre: FloatArray,
    frame: FloatArray,
    inner: float,
    outer: float,
    sign: float,
) -> tuple[FloatArray, FloatArray]:
    """Flat annulus (a disk if ``inner`` is 0) in the plane of ``frame[:2]``, normal ``sign`` *
    ``frame[2]``."""
    theta = rng.uniform(0.0, _TWO_PI, count)
    r = np.sqrt(rng.uniform(inner**2, outer**2, count))
    radial = np.cos(theta)[:, None] * frame[0] + np.sin(theta)[:, None] * frame[1]
    positions = centre + r[:, None] * radial
    normals = np.broadcast_to(sign * frame[2], (count, 3)).copy()
    return positions, normals


def _half_torus(
    count: int,
    rng: np.random.Generator,
    centre: FloatArray,
    major: float,
    minor: float,
) -> tuple[FloatArray, FloatArray]:
    """The x >= centre_x half of a torus in the x-z plane (its axis along y)."""
    u = rng.uniform(-0.5 * np.pi, 0.5 * np.pi, count)

    def draw(m: int) -> FloatArray:
        # Area element (R + r cos v) r du dv: accept v with probability (R + r cos v)/(R + r).
        v = rng.uniform(-np.pi, np.pi, m)
        return v[rng.uniform(0.0, major + minor, m) < major + minor * np.cos(v)]

    v = _fill(count, major / (major + minor), draw)
    ring = np.cos(u)[:, None] * _EX + np.sin(u)[:, None] * _EZ
    normals = np.cos(v)[:, None] * ring + np.sin(v)[:, None] * _EY
    positions = centre + major * ring + minor * normals
    return positions, normals


def _box_face(
    count: int,
    rng: np.random.Generator,
    axis: int,
    sign: float,
    hole: tuple[FloatArray, float] | None,
) -> tuple[FloatArray, FloatArray]:
    """Face ``sign`` * e_axis of the bracket's box, minus a disk ``hole`` (centre, radius)."""
    others = [k for k in range(3) if k != axis]

    def draw(m: int) -> FloatArray:
        points = np.empty((m, 3))
        points[:, axis] = sign * _BOX_HALF[axis]
        for k in others:
            points[:, k] = rng.uniform(-_BOX_HALF[k], _BOX_HALF[k], m)
        if hole is None:
            return points
        centre, radius = hole
        return points[np.linalg.norm(points - centre, axis=1) > radius]

    face_area = 4.0 * _BOX_HALF[others[0]] * _BOX_HALF[others[1]]
    acceptance = 1.0 if hole is None else 1.0 - np.pi * hole[1] ** 2 / face_area
    positions = _fill(count, acceptance, draw).reshape(count, 3)
    normal = np.zeros(3)
    normal[axis] = sign
    return positions, np.broadcast_to(normal, (count, 3)).copy()


def _sample_patches(
    n: int, rng: np.random.Generator, patches: list[tuple[float, PatchSampler]]
) -> tuple[FloatArray, FloatArray]:
    """Multinomial counts by area, uniform within each patch, then a random order."""
    areas = np.array([area for area, _ in patches])
    counts = rng.multinomial(n, areas / areas.sum())
    parts = [sampler(int(c), rng) for (_, sampler), c in zip(patches, counts, strict=True)]
    order = rng.permutation(n)
    positions = np.concatenate([p for p, _ in parts])[order]
    normals = np.concatenate([d for _, d in parts])[order]
    return positions, normals


# --------------------------------------------------------------------------- objects


def sample_mug(
    n: int,
    rng: np.random.Generator,
    *,
    outer_radius: float = 0.040,
    inner_radius: float = 0.037,
    height: float = 0.100,
    bottom: float = 0.003,
    handle_major_radius: float = 0.025,
    handle_minor_radius: float = 0.006,
) -> tuple[FloatArray, FloatArray]:
    """Sample points uniformly by area on the surface of a mug, with outward normals.

    The mug stands on z = 0 with its axis along z. Its surface has six patches:

    1. outer wall, radius ``outer_radius``, 0 <= z <= ``height``, normal radial outwards;
    2. inner wall, radius ``inner_radius``, ``bottom`` <= z <= ``height``, normal towards
       the axis (out of the wall material, into the cavity);
    3. top rim, the annulus ``inner_radius`` <= r <= ``outer_radius`` at z = ``height``,
       normal +z;
    4. outer bottom, the disk r <= ``outer_radius`` at z = 0, normal -z;
    5. inner bottom, the disk r <= ``inner_radius`` at z = ``bottom``, normal +z;
    6. handle, half a torus of major radius ``handle_major_radius`` and tube radius
       ``handle_minor_radius``, centred at (``outer_radius``, 0, ``height`` / 2) in the x-z
       plane (torus axis along y): the half with x >= ``outer_radius``, normal out of the
       tube.

    Every handle point has x >= ``outer_radius``, hence a distance from the axis of at least
    ``outer_radius``: no handle point lies inside the wall, so none is dropped. The handle's
    two open ends (tube cross-sections in the plane x = ``outer_radius``) touch the wall but
    are not sampled, and the wall behind them is kept.

    Parameters
    ----------
    n : int
        Number of points, >= 1.
    rng : numpy.random.Generator
        Source of randomness (patch counts, positions within patches, order).
    outer_radius, inner_radius, height, bottom : float, metres
        Cylinder geometry; 0 < ``inner_radius`` < ``outer_radius`` and
        0 < ``bottom`` < ``height``.
    handle_major_radius, handle_minor_radius : float, metres
        Handle geometry; 0 < ``handle_minor_radius`` < ``handle_major_radius``.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
        Surface points in random order (any prefix is a uniform sample).
    normals : ndarray of shape (n, 3)
        Outward unit normals.

    Raises
    ------
    InputError
        If ``n`` is not a positive integer, ``rng`` is not a Generator or the geometry is
        impossible.
    """
    n = geometry.check_count(n, "the number of points n")
    rng = geometry.check_rng(rng)
    ro = geometry.check_scalar("outer_radius", outer_radius, allow_zero=False)
    ri = geometry.check_scalar("inner_radius", inner_radius, allow_zero=False)
    h = geometry.check_scalar("height", height, allow_zero=False)
    b = geometry.check_scalar("bottom", bottom, allow_zero=False)
    big = geometry.check_scalar("handle_major_radius", handle_major_radius, allow_zero=False)
    small = geometry.check_scalar("handle_minor_radius", handle_minor_radius, allow_zero=False)
    if ri >= ro:
        msg = f"Expected inner_radius < outer_radius, got {ri} >= {ro} (metres)."
        raise InputError(msg)
    if b >= h:
        msg = f"Expected bottom < height, got {b} >= {h} (metres)."
        raise InputError(msg)
    if small >= big:
        msg = f"Expected handle_minor_radius < handle_major_radius, got {small} >= {big} (metres)."
        raise InputError(msg)

    axes = np.stack([_EX, _EY, _EZ])
    origin = np.zeros(3)
    patches: list[tuple[float, PatchSampler]] = [
        (
            _TWO_PI * ro * h,
            lambda c, g: _cylinder_side(c, g, origin, axes, ro, h, 1.0),
        ),
        (
            _TWO_PI * ri * (h - b),
            lambda c, g: _cylinder_side(c, g, b * _EZ, axes, ri, h - b, -1.0),
        ),
        (
            np.pi * (ro**2 - ri**2),
            lambda c, g: _annulus(c, g, h * _EZ, axes, ri, ro, 1.0),
        ),
        (np.pi * ro**2, lambda c, g: _annulus(c, g, origin, axes, 0.0, ro, -1.0)),
        (np.pi * ri**2, lambda c, g: _annulus(c, g, b * _EZ, axes, 0.0, ri, 1.0)),
        (
            2.0 * np.pi**2 * big * small,
            lambda c, g: _half_torus(c, g, np.array([ro, 0.0, 0.5 * h]), big, small),
        ),
    ]
    return _sample_patches(n, rng, patches)


def sample_bracket(n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Sample points uniformly by area on an asymmetric bracket, with outward normals.

    The bracket is the union of three solids (metres):

    - a box of 0.100 x 0.060 x 0.030 centred at the origin (x in [-0.05, 0.05],
      y in [-0.03, 0.03], z in [-0.015, 0.015]);
    - a *boss*: a cylinder of radius 0.010 and length 0.040 standing on the top face
      (z = 0.015) with its axis along +z through (0.030, 0.012), so it reaches z = 0.055;
    - a *pin*: a cylinder of radius 0.006 and length 0.025 sticking out of the +y face
      (y = 0.030) with its axis along +y through (x, z) = (-0.028, 0.004), so it reaches
      y = 0.055.

    No rotation (or reflection) maps it onto itself: the only symmetries of the box that
    keep the top face fix its centre line, and the boss is off that line in both x and y.

    Sampled patches: the six box faces minus the disks covered by the two cylinders (the
    covered disks and the cylinders' attached bases are inside the solid and are skipped),
    the two lateral cylinder surfaces and the two free end caps. Total area about
    0.0251 m^2.

    Parameters
    ----------
    n : int
        Number of points, >= 1.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
        Surface points in random order (any prefix is a uniform sample).
    normals : ndarray of shape (n, 3)
        Outward unit normals.

    Raises
    ------
    InputError
        If ``n`` is not a positive integer or ``rng`` is not a Generator.
    """
    n = geometry.check_count(n, "the number of points n")
    rng = geometry.check_rng(rng)
    hx, hy, hz = _BOX_HALF
    boss_hole = (_BOSS_BASE, _BOSS_RADIUS)
    pin_hole = (_PIN_BASE, _PIN_RADIUS)
    patches: list[tuple[float, PatchSampler]] = [
        (4 * hy * hz, lambda c, g: _box_face(c, g, 0, 1.0, None)),
        (4 * hy * hz, lambda c, g: _box_face(c, g, 0, -1.0, None)),
        (4 * hx * hz - np.pi * _PIN_RADIUS**2, lambda c, g: _box_face(c, g, 1, 1.0, pin_hole)),
        (4 * hx * hz, lambda c, g: _box_face(c, g, 1, -1.0, None)),
        (4 * hx * hy - np.pi * _BOSS_RADIUS**2, lambda c, g: _box_face(c, g, 2, 1.0, boss_hole)),
        (4 * hx * hy, lambda c, g: _box_face(c, g, 2, -1.0, None)),
        (
            _TWO_PI * _BOSS_RADIUS * _BOSS_LENGTH,
            lambda c, g: _cylinder_side(
                c, g, _BOSS_BASE, _BOSS_FRAME, _BOSS_RADIUS, _BOSS_LENGTH, 1.0
            ),
        ),
        (
            np.pi * _BOSS_RADIUS**2,
            lambda c, g: _annulus(
                c,
                g,
                _BOSS_BASE + _BOSS_LENGTH * _BOSS_FRAME[2],
                _BOSS_FRAME,
                0.0,
                _BOSS_RADIUS,
                1.0,
            ),
        ),
        (
            _TWO_PI * _PIN_RADIUS * _PIN_LENGTH,
            lambda c, g: _cylinder_side(c, g, _PIN_BASE, _PIN_FRAME, _PIN_RADIUS, _PIN_LENGTH, 1.0),
        ),
        (
            np.pi * _PIN_RADIUS**2,
            lambda c, g: _annulus(
                c, g, _PIN_BASE + _PIN_LENGTH * _PIN_FRAME[2], _PIN_FRAME, 0.0, _PIN_RADIUS, 1.0
            ),
        ),
    ]
    return _sample_patches(n, rng, patches)


# --------------------------------------------------------------------------- grasps, noise


def _perpendicular_basis(directions: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors (u, v) with (u, v, d) a right-handed orthonormal frame per row."""
    helper = np.where(np.abs(directions[:, :1]) < 0.9, _EX, _EY)
    u = np.cross(directions, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(directions, u)
    return u, v


def surface_grasps(
    positions: ArrayLike,
    normals: ArrayLike,
    rng: np.random.Generator,
    *,
    offset: float = 0.020,
) -> tuple[FloatArray, FloatArray]:
    """Gripper poses facing surface points: ``offset`` out along the normal, z along -normal.

    For each surface point p with outward normal n, the pose has position p + offset n and
    a rotation whose z axis (the approach direction) is -n, with a uniformly random roll in
    [0, 2 pi) about that axis. These are the SE(3) points of the nuklei_kde anchor.

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres
        Surface points.
    normals : array_like of shape (n, 3)
        Outward normals; normalised here (must be non-zero).
    rng : numpy.random.Generator
        Source of the random rolls.
    offset : float, metres
        Distance from the surface along the normal, >= 0.

    Returns
    -------
    grasp_positions : ndarray of shape (n, 3), metres
        Gripper positions p + offset n.
    quaternions : ndarray of shape (n, 4)
        Unit quaternions (w, x, y, z) with w >= 0, gripper frame to object frame.

    Raises
    ------
    InputError
        If the arrays have the wrong shape, are not finite, or have zero normals, or
        ``offset`` is negative.
    """
    p = _check_batch("positions", positions, 3)
    nrm = _check_unit_rows("normals", normals, 3, p.shape[0])
    rng = geometry.check_rng(rng)
    distance = geometry.check_scalar("offset", offset, allow_zero=True)
    z = -nrm
    u, v = _perpendicular_basis(z)
    roll = rng.uniform(0.0, _TWO_PI, int(p.shape[0]))[:, None]
    x = np.cos(roll) * u + np.sin(roll) * v
    y = np.cross(z, x)
    rotations = np.stack([x, y, z], axis=-1)  # columns are the gripper axes
    return p + distance * nrm, geometry.quaternion_from_matrix(rotations)


def perturb(
    positions: ArrayLike,
    directions: ArrayLike,
    rng: np.random.Generator,
    *,
    position_noise: float,
    angle_noise: float,
) -> tuple[FloatArray, FloatArray]:
    """Add Gaussian noise to oriented points.

    Each position moves by an isotropic Gaussian of standard deviation ``position_noise``
    per axis. Each direction d is rotated by an angle alpha ~ N(0, ``angle_noise``^2)
    towards a uniformly random tangent direction t: d' = cos(alpha) d + sin(alpha) t, so
    the RMS angle between d and d' is ``angle_noise`` (for small noise).

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres
    directions : array_like of shape (n, 3)
        Unit directions (normalised here; must be non-zero).
    rng : numpy.random.Generator
    position_noise : float, metres
        Standard deviation per axis, >= 0.
    angle_noise : float, radians
        Standard deviation of the rotation angle, >= 0.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    directions : ndarray of shape (n, 3)
        Unit directions.

    Raises
    ------
    InputError
        On wrong shapes, non-finite values, zero directions or negative noise.
    """
    p = _check_batch("positions", positions, 3)
    d = _check_unit_rows("directions", directions, 3, p.shape[0])
    rng = geometry.check_rng(rng)
    sigma_p = geometry.check_scalar("position_noise", position_noise, allow_zero=True)
    sigma_a = geometry.check_scalar("angle_noise", angle_noise, allow_zero=True)
    count = int(p.shape[0])
    noisy_p = p + rng.normal(0.0, sigma_p, (count, 3))
    u, v = _perpendicular_basis(d)
    psi = rng.uniform(0.0, _TWO_PI, count)[:, None]
    tangent = np.cos(psi) * u + np.sin(psi) * v
    alpha = rng.normal(0.0, sigma_a, count)[:, None]
    noisy_d = np.cos(alpha) * d + np.sin(alpha) * tangent
    noisy_d /= np.linalg.norm(noisy_d, axis=1, keepdims=True)
    return noisy_p, noisy_d


def perturb_poses(
    positions: ArrayLike,
    quaternions: ArrayLike,
    rng: np.random.Generator,
    *,
    position_noise: float,
    angle_noise: float,
) -> tuple[FloatArray, FloatArray]:
    """Add Gaussian noise to poses (position + quaternion (w, x, y, z)).

    Each position moves by an isotropic Gaussian of standard deviation ``position_noise``
    per axis. Each rotation is composed (in its own frame, q' = q * dq) with a rotation of
    angle alpha ~ N(0, ``angle_noise``^2) about a uniformly random axis, so the RMS
    rotation angle between q and q' is ``angle_noise``.

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres
    quaternions : array_like of shape (n, 4)
        Quaternions (w, x, y, z); normalised here (must be non-zero).
    rng : numpy.random.Generator
    position_noise : float, metres
        Standard deviation per axis, >= 0.
    angle_noise : float, radians
        Standard deviation of the rotation angle, >= 0.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    quaternions : ndarray of shape (n, 4)
        Unit quaternions (w, x, y, z) with w >= 0.

    Raises
    ------
    InputError
        On wrong shapes, non-finite values, zero quaternions or negative noise.
    """
    p = _check_batch("positions", positions, 3)
    q = _check_unit_rows("quaternions", quaternions, 4, p.shape[0])
    rng = geometry.check_rng(rng)
    sigma_p = geometry.check_scalar("position_noise", position_noise, allow_zero=True)
    sigma_a = geometry.check_scalar("angle_noise", angle_noise, allow_zero=True)
    count = int(p.shape[0])
    noisy_p = p + rng.normal(0.0, sigma_p, (count, 3))
    axis = rng.normal(size=(count, 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
    dq = geometry.quaternion_from_rotvec(axis * rng.normal(0.0, sigma_a, count)[:, None])
    out = geometry.quaternion_multiply(q, dq)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return noisy_p, geometry.canonical_quaternions(out)
