"""Quaternions, rotations, rigid transforms and oriented points, in batches.

Conventions
-----------
- Quaternions are (w, x, y, z), float64, unit; q and -q are the same rotation. ROS, scipy,
  rerun and PyBullet order them (x, y, z, w): convert at the boundary with
  :func:`xyzw_from_wxyz` and :func:`wxyz_from_xyzw`, never by hand.
- Batches are row-major: positions (n, 3) in metres, quaternions (n, 4), rotation matrices
  (n, 3, 3), rigid transforms (n, 4, 4), rotation vectors (n, 3) in radians.
- A transform named ``a2b`` maps points from frame a to frame b, so
  ``a2c = concatenate_transforms(a2b, b2c) = b2c @ a2b``.

The ``check_*`` functions validate one batch at a public boundary and return it coerced to
float64 with exactly one batch dimension. The other functions accept any leading batch shape
``...`` (usually ``(n,)`` or none) and broadcast the batch shapes of their arguments with
numpy rules, so a single (4,) quaternion or (4, 4) transform applies to a whole batch. They
validate their inputs too: bad shapes, NaN or infinite values, quaternions or directions that
are not unit and transforms that are not rigid raise :class:`~edgeparts.errors.InputError`.
Unit inputs are accepted within ``atol = 1e-6`` and renormalised.
"""

from __future__ import annotations

import math
import numbers
import operator
from typing import TypeGuard

import numpy as np

from edgeparts.errors import InputError

# fmt: off
__all__ = [
    "canonical_quaternions",
    "check_count",
    "check_directions",
    "check_positions",
    "check_quaternions",
    "check_rng",
    "check_scalar",
    "check_transform",
    "check_transforms",
    "check_weights",
    "compose_pq",
    "concatenate_transforms",
    "invert_pq",
    "invert_transforms",
    "is_integer",
    "matrix_from_quaternion",
    "matrix_from_rotvec",
    "pq_from_transform",
    "quaternion_angle",
    "quaternion_conjugate",
    "quaternion_from_matrix",
    "quaternion_from_rotvec",
    "quaternion_multiply",
    "random_directions",
    "random_quaternions",
    "rotate_vectors",
    "rotvec_from_matrix",
    "rotvec_from_quaternion",
    "se3_adjoint",
    "se3_exp",
    "se3_log",
    "transform_from_pq",
    "transform_oriented_points",
    "transform_points",
    "transform_poses",
    "wxyz_from_xyzw",
    "xyzw_from_wxyz",
]
# fmt: on

_ATOL = 1e-6


def _where(mask: np.ndarray) -> str:
    """Locate the first True of ``mask`` for an error message ("" for a 0-d mask)."""
    idx = tuple(int(i) for i in np.unravel_index(np.argmax(mask), mask.shape))
    if not idx:
        return ""
    return f" at row {idx[0]}" if len(idx) == 1 else f" at index {idx}"


def _as_float(x: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as err:
        msg = f"Expected {name} to be a numeric array, got {type(x).__name__}."
        raise InputError(msg) from err
    if arr.dtype.kind not in "biuf":
        msg = f"Expected {name} to be a numeric array, got dtype {arr.dtype}."
        raise InputError(msg)
    return arr.astype(np.float64, copy=False)


def _check(x: object, name: str, tail: tuple[int, ...], *, batch: bool = False) -> np.ndarray:
    """Coerce to float64 with trailing shape ``tail``, finite; ``batch``: exactly (n, *tail)."""
    arr = _as_float(x, name)
    k = len(tail)
    ndim_ok = arr.ndim == k + 1 if batch else arr.ndim >= k
    if not ndim_ok or arr.shape[arr.ndim - k :] != tail:
        dims = ", ".join(str(d) for d in tail)
        msg = f"Expected {name} with shape ({'n' if batch else '...'}, {dims}), got {arr.shape}."
        raise InputError(msg)
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = bad.reshape((*arr.shape[: arr.ndim - k], -1)).any(axis=-1)
        msg = f"Expected {name} to be finite, got NaN or infinity{_where(rows)}."
        raise InputError(msg)
    return arr


def _unit(arr: np.ndarray, name: str, what: str, atol: float) -> np.ndarray:
    """Check that the last axis has norm 1 within ``atol`` and return it renormalised."""
    norms = np.linalg.norm(arr, axis=-1)
    bad = np.abs(norms - 1.0) > atol
    if bad.any():
        worst = norms[np.unravel_index(np.argmax(bad), bad.shape)]
        msg = (
            f"All {name} must be {what} (norm within {atol:g} of 1), "
            f"got norm {worst:.6g}{_where(bad)}."
        )
        raise InputError(msg)
    return arr / norms[..., None]


def _rotation(R: np.ndarray, name: str, atol: float) -> None:
    """Check that the (..., 3, 3) blocks are orthonormal within ``atol`` with det +1."""
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    bad = err > atol
    if bad.any():
        worst = err[np.unravel_index(np.argmax(bad), bad.shape)]
        msg = (
            f"Expected {name} to be rigid, but the rotation block{_where(bad)} is not "
            f"orthonormal (max |R^T R - I| = {worst:.3g}, tolerance {atol:g})."
        )
        raise InputError(msg)
    bad = np.linalg.det(R) < 0
    if bad.any():
        msg = f"Expected {name} to be rigid, got a reflection (determinant -1){_where(bad)}."
        raise InputError(msg)


def _quats(q: object, name: str, *, unit=True, batch=False, atol=_ATOL) -> np.ndarray:
    arr = _check(q, name, (4,), batch=batch)
    return _unit(arr, name, "unit quaternions", atol) if unit else arr


def _transforms(T: object, name: str, *, batch=False, atol=_ATOL) -> np.ndarray:
    arr = _check(T, name, (4, 4), batch=batch)
    bad = (np.abs(arr[..., 3, :] - [0.0, 0.0, 0.0, 1.0]) > atol).any(axis=-1)
    if bad.any():
        row = tuple(float(x) for x in arr[..., 3, :][np.unravel_index(np.argmax(bad), bad.shape)])
        msg = f"Expected {name} to have the bottom row (0, 0, 0, 1), got {row}{_where(bad)}."
        raise InputError(msg)
    _rotation(arr[..., :3, :3], name, atol)
    return arr


def _broadcast(*args: tuple[str, np.ndarray, int]) -> list[np.ndarray]:
    """Broadcast the batch shapes of (name, array, number of core axes) triples (views)."""
    try:
        shape = np.broadcast_shapes(*(a.shape[: a.ndim - k] for _, a, k in args))
    except ValueError as err:
        got = " and ".join(f"{name} {a.shape}" for name, a, _ in args)
        msg = f"Expected batch shapes that broadcast, got {got}."
        raise InputError(msg) from err
    return [np.broadcast_to(a, shape + a.shape[a.ndim - k :]) for _, a, k in args]


def _count(n: object, name: str = "n") -> int:
    try:
        count = operator.index(n)  # type: ignore[arg-type]
    except TypeError as err:
        msg = f"Expected {name} to be a non-negative integer, got {type(n).__name__}."
        raise InputError(msg) from err
    if count < 0:
        msg = f"Expected {name} to be a non-negative integer, got {count}."
        raise InputError(msg)
    return count


def check_rng(rng: object) -> np.random.Generator:
    """Return ``rng`` if it is a ``numpy.random.Generator``, else raise ``InputError``."""
    if not isinstance(rng, np.random.Generator):
        msg = (
            f"Expected rng to be a numpy.random.Generator, got {type(rng).__name__}; "
            "create one with np.random.default_rng(seed)."
        )
        raise InputError(msg)
    return rng


def is_integer(value: object) -> TypeGuard[int]:
    """Whether ``value`` is an integer: a Python ``int`` or a NumPy integer, never a bool.

    Parameters
    ----------
    value : object

    Returns
    -------
    bool
        True for ``3`` and ``np.int64(3)``; False for ``True``, ``np.bool_(True)``, ``3.0``
        and strings.
    """
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def check_count(n: object, name: str = "n") -> int:
    """Return ``n`` as an int if it is an integer >= 1 (not a bool), else raise."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or int(n) < 1:
        msg = f"Expected {name} to be a positive integer, got {n!r}."
        raise InputError(msg)
    return int(n)


def check_scalar(
    name: str, value: object, unit: str = "metres or radians", *, allow_zero: bool = False
) -> float:
    """Return ``value`` as a float if it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = float("nan")
    ok = number >= 0.0 if allow_zero else number > 0.0
    if not (math.isfinite(number) and ok):
        valid = "a finite number >= 0" if allow_zero else "a finite number > 0"
        msg = f"Expected {name} to be {valid} ({unit}), got {value!r}."
        raise InputError(msg)
    return number


def check_positions(positions, name: str = "positions") -> np.ndarray:
    """Validate a batch of positions.

    Parameters
    ----------
    positions : array_like of shape (n, 3), metres
    name : str
        Name of the input, used in error messages.

    Returns
    -------
    ndarray of shape (n, 3), float64, metres
        The positions (a view when they already are float64).
    """
    return _check(positions, name, (3,), batch=True)


def check_directions(directions, name: str = "directions", atol: float = 1e-6) -> np.ndarray:
    """Validate a batch of unit vectors and return them renormalised.

    Parameters
    ----------
    directions : array_like of shape (n, 3)
        Unit vectors; norms must be within ``atol`` of 1.
    name : str
    atol : float

    Returns
    -------
    ndarray of shape (n, 3), float64
    """
    return _unit(_check(directions, name, (3,), batch=True), name, "unit vectors", atol)


def check_quaternions(quaternions, name: str = "quaternions", atol: float = 1e-6) -> np.ndarray:
    """Validate a batch of unit quaternions (w, x, y, z) and return them renormalised.

    Parameters
    ----------
    quaternions : array_like of shape (n, 4)
        Norms must be within ``atol`` of 1.
    name : str
    atol : float

    Returns
    -------
    ndarray of shape (n, 4), float64
    """
    return _quats(quaternions, name, batch=True, atol=atol)


def check_transform(a2b, name: str = "transform", atol: float = 1e-6) -> np.ndarray:
    """Validate one rigid transform.

    Parameters
    ----------
    a2b : array_like of shape (4, 4), translation in metres
        Bottom row (0, 0, 0, 1) and rotation block orthonormal with determinant +1, within
        ``atol``.
    name : str
        Name of the input, used in error messages.
    atol : float

    Returns
    -------
    ndarray of shape (4, 4), float64

    Raises
    ------
    InputError
        On another shape, non-finite or non-numeric values, or a non-rigid matrix.
    """
    arr = _as_float(a2b, name)
    if arr.shape != (4, 4):
        msg = f"Expected {name} with shape (4, 4), got {arr.shape}."
        raise InputError(msg)
    return _transforms(arr, name, atol=atol)


def check_transforms(transforms, name: str = "transforms", atol: float = 1e-6) -> np.ndarray:
    """Validate a batch of rigid transforms.

    Parameters
    ----------
    transforms : array_like of shape (n, 4, 4), translations in metres
        Bottom row (0, 0, 0, 1) and rotation block orthonormal with determinant +1, within
        ``atol``.
    name : str
    atol : float

    Returns
    -------
    ndarray of shape (n, 4, 4), float64
    """
    return _transforms(transforms, name, batch=True, atol=atol)


def check_weights(weights, n: int, name: str = "weights") -> np.ndarray:
    """Validate sample weights, or make uniform ones.

    Parameters
    ----------
    weights : array_like of shape (n,) or None
        Finite, non-negative, with a positive sum. None means ``ones(n)``.
    n : int
        Number of samples the weights belong to.
    name : str

    Returns
    -------
    ndarray of shape (n,), float64
    """
    n = _count(n)
    if weights is None:
        return np.ones(n)
    w = _as_float(weights, name)
    if w.shape != (n,):
        msg = f"Expected {name} with shape ({n},), one per sample, got {w.shape}."
        raise InputError(msg)
    if not np.isfinite(w).all():
        msg = f"Expected {name} to be finite, got NaN or infinity{_where(~np.isfinite(w))}."
        raise InputError(msg)
    if (w < 0).any():
        msg = f"Expected {name} to be non-negative, got {w[w < 0][0]:g}{_where(w < 0)}."
        raise InputError(msg)
    if not w.sum() > 0:
        msg = f"Expected {name} to have a positive sum, got {w.sum():g}."
        raise InputError(msg)
    return w


def quaternion_multiply(q1, q2) -> np.ndarray:
    """Hamilton product, so that ``R(q1 q2) = R(q1) @ R(q2)``.

    Parameters
    ----------
    q1, q2 : array_like of shape (..., 4)
        Quaternions (w, x, y, z), not necessarily unit; batch shapes broadcast.

    Returns
    -------
    ndarray of shape (..., 4)
    """
    a, b = _quats(q1, "quaternions q1", unit=False), _quats(q2, "quaternions q2", unit=False)
    _broadcast(("quaternions q1", a, 1), ("quaternions q2", b, 1))
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return np.stack([w, x, y, z], axis=-1)


def quaternion_conjugate(q) -> np.ndarray:
    """Conjugate (w, -x, -y, -z): the inverse rotation of a unit quaternion.

    Parameters
    ----------
    q : array_like of shape (..., 4)

    Returns
    -------
    ndarray of shape (..., 4)
    """
    return _quats(q, "quaternions q", unit=False) * np.array([1.0, -1.0, -1.0, -1.0])


def canonical_quaternions(q) -> np.ndarray:
    """Pick the sign of each quaternion so that w >= 0.

    When w == 0 the first nonzero of x, y, z is made positive, so a rotation has exactly one
    canonical quaternion.

    Parameters
    ----------
    q : array_like of shape (..., 4)

    Returns
    -------
    ndarray of shape (..., 4)
    """
    arr = _quats(q, "quaternions q", unit=False)
    first = np.take_along_axis(arr, np.argmax(arr != 0, axis=-1)[..., None], axis=-1)
    return np.where(first < 0, -arr, arr)


def quaternion_angle(q1, q2) -> np.ndarray:
    """Geodesic angle between the rotations of two unit quaternions (q and -q are equal).

    Computed as ``2 atan2(|v|, |w|)`` of the relative quaternion, accurate for tiny angles.

    Parameters
    ----------
    q1, q2 : array_like of shape (..., 4)
        Unit quaternions; batch shapes broadcast.

    Returns
    -------
    ndarray of shape (...,), radians in [0, pi]
    """
    a, b = _quats(q1, "quaternions q1"), _quats(q2, "quaternions q2")
    rel = quaternion_multiply(quaternion_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def rotate_vectors(q, v) -> np.ndarray:
    """Rotate vectors by unit quaternions, ``R(q) @ v``.

    Parameters
    ----------
    q : array_like of shape (..., 4)
        Unit quaternions; a single (4,) applies to every vector.
    v : array_like of shape (..., 3)
        Vectors, any unit (the result has the same).

    Returns
    -------
    ndarray of shape (..., 3)
    """
    qa, va = _quats(q, "quaternions q"), _check(v, "vectors v", (3,))
    _broadcast(("quaternions q", qa, 1), ("vectors v", va, 1))
    w, u = qa[..., :1], qa[..., 1:]
    t = 2.0 * np.cross(u, va)
    return va + w * t + np.cross(u, t)


def matrix_from_quaternion(q) -> np.ndarray:
    """Rotation matrices from unit quaternions (w, x, y, z).

    Parameters
    ----------
    q : array_like of shape (..., 4)

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    w, x, y, z = np.moveaxis(_quats(q, "quaternions q"), -1, 0)
    R = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in R], axis=-2)


def quaternion_from_matrix(R) -> np.ndarray:
    """Canonical unit quaternions from rotation matrices (Shepperd's method).

    Of the four ways to extract a quaternion, the one dividing by the largest component is
    used, so the result is accurate at every angle, including 180 degrees.

    Parameters
    ----------
    R : array_like of shape (..., 3, 3)
        Rotation matrices, orthonormal with determinant +1 within 1e-6.

    Returns
    -------
    ndarray of shape (..., 4)
        Canonical quaternions (w >= 0, see :func:`canonical_quaternions`).
    """
    Ra = _check(R, "rotation matrices R", (3, 3))
    _rotation(Ra, "rotation matrices R", _ATOL)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = np.moveaxis(
        Ra.reshape((*Ra.shape[:-2], 9)), -1, 0
    )
    tr = r00 + r11 + r22
    # Row k is 4 q_k (w, x, y, z); its k-th entry is 4 q_k^2.
    rows = [
        [1 + tr, r21 - r12, r02 - r20, r10 - r01],
        [r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20],
        [r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21],
        [r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22],
    ]
    cands = np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)
    best = np.argmax(np.diagonal(cands, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return canonical_quaternions(q / np.linalg.norm(q, axis=-1, keepdims=True))


def quaternion_from_rotvec(v) -> np.ndarray:
    """Exponential map: unit quaternions from rotation vectors (axis times angle).

    Parameters
    ----------
    v : array_like of shape (..., 3), radians
        Any norm; no sign canonicalisation, so angles above pi give w < 0.

    Returns
    -------
    ndarray of shape (..., 4)
    """
    va = _check(v, "rotation vectors v", (3,))
    theta = np.linalg.norm(va, axis=-1, keepdims=True)
    # sin(theta/2) / theta = sinc(theta / 2 pi) / 2 with numpy's sinc, exact at theta = 0.
    return np.concatenate([np.cos(theta / 2), va * (0.5 * np.sinc(theta / (2 * np.pi)))], -1)


def rotvec_from_quaternion(q) -> np.ndarray:
    """Logarithmic map: rotation vectors from unit quaternions.

    Parameters
    ----------
    q : array_like of shape (..., 4)
        Unit quaternions; q and -q give the same result.

    Returns
    -------
    ndarray of shape (..., 3), radians
        Axis times angle, with the angle in [0, pi].
    """
    qa = _quats(q, "quaternions q")
    qa = np.where(qa[..., :1] < 0, -qa, qa)
    theta = 2.0 * np.arctan2(np.linalg.norm(qa[..., 1:], axis=-1), qa[..., 0])
    # theta / sin(theta/2) = 2 / sinc(theta / 2 pi), stable at 0 and finite up to pi.
    return qa[..., 1:] * (2.0 / np.sinc(theta / (2 * np.pi)))[..., None]


def matrix_from_rotvec(v) -> np.ndarray:
    """Rotation matrices from rotation vectors.

    Parameters
    ----------
    v : array_like of shape (..., 3), radians

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    return matrix_from_quaternion(quaternion_from_rotvec(v))


def rotvec_from_matrix(R) -> np.ndarray:
    """Rotation vectors from rotation matrices.

    Parameters
    ----------
    R : array_like of shape (..., 3, 3)

    Returns
    -------
    ndarray of shape (..., 3), radians
        Axis times angle, with the angle in [0, pi].
    """
    return rotvec_from_quaternion(quaternion_from_matrix(R))


def xyzw_from_wxyz(q) -> np.ndarray:
    """Reorder quaternions from edgeparts' (w, x, y, z) to (x, y, z, w) (ROS, scipy, rerun).

    Parameters
    ----------
    q : array_like of shape (..., 4)

    Returns
    -------
    ndarray of shape (..., 4)
    """
    return _quats(q, "quaternions q", unit=False)[..., [1, 2, 3, 0]]


def wxyz_from_xyzw(q) -> np.ndarray:
    """Reorder quaternions from (x, y, z, w) (ROS, scipy, rerun) to edgeparts' (w, x, y, z).

    Parameters
    ----------
    q : array_like of shape (..., 4)

    Returns
    -------
    ndarray of shape (..., 4)
    """
    return _quats(q, "quaternions q", unit=False)[..., [3, 0, 1, 2]]


def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit quaternions uniform on SO(3) (Shoemake's method); signs are not canonical.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (n, 4)
    """
    n = _count(n)
    check_rng(rng)
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    t2, t3 = 2 * np.pi * u2, 2 * np.pi * u3
    return np.stack([b * np.cos(t3), a * np.sin(t2), a * np.cos(t2), b * np.sin(t3)], -1)


def random_directions(n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors uniform on the sphere S^2 (uniform z and azimuth, after Archimedes).

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (n, 3)
    """
    n = _count(n)
    check_rng(rng)
    z, phi = rng.uniform(-1.0, 1.0, n), rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def transform_from_pq(positions, quaternions) -> np.ndarray:
    """Rigid transforms from positions and unit quaternions.

    Parameters
    ----------
    positions : array_like of shape (..., 3), metres
    quaternions : array_like of shape (..., 4)
        Batch shapes broadcast with those of ``positions``.

    Returns
    -------
    ndarray of shape (..., 4, 4)
    """
    p, q = _check(positions, "positions", (3,)), _quats(quaternions, "quaternions")
    p, q = _broadcast(("positions", p, 1), ("quaternions", q, 1))
    T = np.zeros((*p.shape[:-1], 4, 4))
    T[..., :3, :3] = matrix_from_quaternion(q)
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def pq_from_transform(a2b) -> tuple[np.ndarray, np.ndarray]:
    """Positions and canonical quaternions of rigid transforms.

    Parameters
    ----------
    a2b : array_like of shape (..., 4, 4), translations in metres

    Returns
    -------
    positions : ndarray of shape (..., 3), metres
    quaternions : ndarray of shape (..., 4)
        Canonical (w >= 0).
    """
    T = _transforms(a2b, "transforms a2b")
    return T[..., :3, 3].copy(), quaternion_from_matrix(T[..., :3, :3])


def invert_transforms(a2b) -> np.ndarray:
    """Invert rigid transforms in closed form: ``b2a = [R^T, -R^T t]``.

    Parameters
    ----------
    a2b : array_like of shape (..., 4, 4), translations in metres

    Returns
    -------
    b2a : ndarray of shape (..., 4, 4)
    """
    T = _transforms(a2b, "transforms a2b")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def concatenate_transforms(a2b, b2c) -> np.ndarray:
    """Chain rigid transforms: ``a2c = b2c @ a2b``.

    Parameters
    ----------
    a2b, b2c : array_like of shape (..., 4, 4), translations in metres
        Batch shapes broadcast, e.g. a single (4, 4) against (n, 4, 4).

    Returns
    -------
    a2c : ndarray of shape (..., 4, 4)
    """
    A, B = _transforms(a2b, "transforms a2b"), _transforms(b2c, "transforms b2c")
    _broadcast(("transforms a2b", A, 2), ("transforms b2c", B, 2))
    return B @ A


def transform_points(a2b, points) -> np.ndarray:
    """Map points from frame a to frame b.

    Parameters
    ----------
    a2b : array_like of shape (4, 4) or (..., 4, 4), translations in metres
        One transform for all points, or one per point (batch shapes broadcast).
    points : array_like of shape (..., 3), metres, in frame a

    Returns
    -------
    ndarray of shape (..., 3), metres, in frame b
    """
    T, p = _transforms(a2b, "transforms a2b"), _check(points, "points", (3,))
    _broadcast(("transforms a2b", T, 2), ("points", p, 1))
    return (T[..., :3, :3] @ p[..., None])[..., 0] + T[..., :3, 3]


def transform_oriented_points(a2b, positions, directions) -> tuple[np.ndarray, np.ndarray]:
    """Map oriented points from frame a to frame b: positions move, directions only rotate.

    Parameters
    ----------
    a2b : array_like of shape (4, 4) or (..., 4, 4), translations in metres
    positions : array_like of shape (..., 3), metres, in frame a
    directions : array_like of shape (..., 3)
        Unit vectors in frame a.

    Returns
    -------
    positions : ndarray of shape (..., 3), metres, in frame b
    directions : ndarray of shape (..., 3), unit vectors in frame b
        Both have the broadcast batch shape of the three inputs.
    """
    T, p = _transforms(a2b, "transforms a2b"), _check(positions, "positions", (3,))
    d = _unit(_check(directions, "directions", (3,)), "directions", "unit vectors", _ATOL)
    T, p, d = _broadcast(("transforms a2b", T, 2), ("positions", p, 1), ("directions", d, 1))
    return transform_points(T, p), (T[..., :3, :3] @ d[..., None])[..., 0]


def transform_poses(a2b, positions, quaternions) -> tuple[np.ndarray, np.ndarray]:
    """Left-compose poses with a transform, ``new_pose = a2b @ pose``.

    A pose that maps frame p to frame a (the pose of p in a) becomes the pose of p in b.

    Parameters
    ----------
    a2b : array_like of shape (4, 4) or (..., 4, 4), translations in metres
    positions : array_like of shape (..., 3), metres, in frame a
    quaternions : array_like of shape (..., 4)
        Unit quaternions, orientations in frame a.

    Returns
    -------
    positions : ndarray of shape (..., 3), metres, in frame b
    quaternions : ndarray of shape (..., 4)
        Canonical (w >= 0), orientations in frame b.
    """
    T, p = _transforms(a2b, "transforms a2b"), _check(positions, "positions", (3,))
    q = _quats(quaternions, "quaternions")
    _broadcast(("transforms a2b", T, 2), ("positions", p, 1), ("quaternions", q, 1))
    return compose_pq(*pq_from_transform(T), p, q)


def compose_pq(p1, q1, p2, q2) -> tuple[np.ndarray, np.ndarray]:
    """Compose poses given as (position, quaternion): ``pose1 @ pose2``.

    Parameters
    ----------
    p1, p2 : array_like of shape (..., 3), metres
    q1, q2 : array_like of shape (..., 4)
        Unit quaternions; all four batch shapes broadcast.

    Returns
    -------
    p : ndarray of shape (..., 3), metres
        ``p1 + R(q1) p2``.
    q : ndarray of shape (..., 4)
        ``q1 q2``, renormalised and canonical (w >= 0).
    """
    a, b = _check(p1, "positions p1", (3,)), _check(p2, "positions p2", (3,))
    qa, qb = _quats(q1, "quaternions q1"), _quats(q2, "quaternions q2")
    a, qa, b, qb = _broadcast(
        ("positions p1", a, 1),
        ("quaternions q1", qa, 1),
        ("positions p2", b, 1),
        ("quaternions q2", qb, 1),
    )
    q = quaternion_multiply(qa, qb)
    return a + rotate_vectors(qa, b), canonical_quaternions(
        q / np.linalg.norm(q, axis=-1)[..., None]
    )


def invert_pq(p, q) -> tuple[np.ndarray, np.ndarray]:
    """Invert poses given as (position, quaternion).

    Parameters
    ----------
    p : array_like of shape (..., 3), metres
    q : array_like of shape (..., 4)
        Unit quaternions.

    Returns
    -------
    p : ndarray of shape (..., 3), metres
        ``-R(q)^T p``.
    q : ndarray of shape (..., 4)
        The conjugate of ``q``, canonical (w >= 0).
    """
    pa, qa = _check(p, "positions p", (3,)), _quats(q, "quaternions q")
    pa, qa = _broadcast(("positions p", pa, 1), ("quaternions q", qa, 1))
    qi = quaternion_conjugate(qa)
    return -rotate_vectors(qi, pa), canonical_quaternions(qi)


# --- SE(3) tangent space --------------------------------------------------------------------


def _cross_matrix(w: np.ndarray) -> np.ndarray:
    """Skew matrices ``[w]x`` of (..., 3) vectors: ``[w]x @ v = w x v``."""
    W = np.zeros((*w.shape[:-1], 3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return W


def se3_exp(xi) -> np.ndarray:
    """SE(3) exponential of tangent vectors ordered [rotation, translation].

    The convention of gtsam's ``Pose3.Expmap`` (and of pytransform3d's exponential
    coordinates): ``xi = [w, v]`` maps to ``[[exp([w]x), V v], [0, 1]]`` with
    ``V = I + (1 - cos t) / t^2 [w]x + (t - sin t) / t^3 [w]x^2``, ``t = |w|``; a pose
    perturbed on the right is ``T @ se3_exp(xi)``, with xi in T's own (child) frame.

    Parameters
    ----------
    xi : array_like of shape (..., 6), [radians, metres]
        Rotation vector (axis times angle), then the translational part.

    Returns
    -------
    ndarray of shape (..., 4, 4)
        Rigid transforms, translations in metres.

    Raises
    ------
    InputError
        ``xi`` of another shape, or not finite.
    """
    xi = _check(xi, "tangent vectors xi", (6,))
    w, v = xi[..., :3], xi[..., 3:]
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _cross_matrix(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    b = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    c = np.where(small, 1 / 6 - th**2 / 120, (ths - np.sin(ths)) / ths**3)
    V = np.eye(3) + b * W + c * (W @ W)
    T = np.zeros((*xi.shape[:-1], 4, 4))
    T[..., :3, :3] = matrix_from_rotvec(w)
    T[..., :3, 3] = (V @ v[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def se3_log(a2b) -> np.ndarray:
    """SE(3) logarithm, the inverse of :func:`se3_exp` (gtsam's ``Pose3.Logmap``).

    Parameters
    ----------
    a2b : array_like of shape (..., 4, 4), rigid, translations in metres

    Returns
    -------
    ndarray of shape (..., 6), [radians, metres]
        Rotation vector (angle in [0, pi]), then the translational part.

    Raises
    ------
    InputError
        Not rigid transforms, or not finite.
    """
    T = _transforms(a2b, "transforms a2b")
    w = rotvec_from_matrix(T[..., :3, :3])
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _cross_matrix(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    # V^-1 = I - W/2 + (1/th^2 - (1 + cos th) / (2 th sin th)) W^2; 1/12 at th -> 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        d = 1 / ths**2 - (1 + np.cos(ths)) / (2 * ths * np.sin(ths))
    d = np.where(small, 1 / 12 + th**2 / 720, np.nan_to_num(d, nan=1 / np.pi**2))
    Vinv = np.eye(3) - 0.5 * W + d * (W @ W)
    return np.concatenate([w, (Vinv @ T[..., :3, 3, None])[..., 0]], axis=-1)


def se3_adjoint(a2b) -> np.ndarray:
    """Adjoint maps of rigid transforms, for tangent vectors ordered [rotation, translation].

    ``a2b @ se3_exp(xi) @ inv(a2b) = se3_exp(se3_adjoint(a2b) @ xi)``: ``[[R, 0], [[t]x R, R]]``.

    Parameters
    ----------
    a2b : array_like of shape (..., 4, 4), rigid, translations in metres

    Returns
    -------
    ndarray of shape (..., 6, 6)

    Raises
    ------
    InputError
        Not rigid transforms, or not finite.
    """
    T = _transforms(a2b, "transforms a2b")
    R, t = T[..., :3, :3], T[..., :3, 3]
    A = np.zeros((*T.shape[:-2], 6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., 3:, :3] = _cross_matrix(t) @ R
    return A
