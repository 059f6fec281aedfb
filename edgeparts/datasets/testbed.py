"""Generated object libraries with a known answer, for tests, the demo and benchmarks.

:func:`handled_object` builds objects whose bodies differ (a cylinder, a box, a sphere, a
cone) but which share one identical handle, a half torus. :func:`handle_library` gives each
a grasp density in which most successful grasps hold the handle and the rest are scattered
over the body, so the part that predicts grasps across objects is the handle: the setting
of the paper's Sec. IV, with the answer known.
"""

from __future__ import annotations

import math

import numpy as np

from edgeparts import geometry
from edgeparts.datasets.solids import surface_grasps
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel

__all__ = [
    "BODIES",
    "HANDLE_MAJOR",
    "HANDLE_MINOR",
    "asymmetric_blob",
    "handle_centre",
    "handle_grasps",
    "handle_library",
    "handled_object",
]

BODIES = ("cylinder", "box", "sphere", "cone")
HANDLE_MAJOR = 0.025  # metres, radius of the handle's centre line
HANDLE_MINOR = 0.006  # metres, radius of its tube
_HEIGHT = 0.09  # bodies span z in [0, 0.09]; the handle sits at mid-height on +x


def _body_surface(
    body: str, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float]:
    """Points and outward normals of a body, and its x extent at mid-height."""
    if body == "cylinder":
        r, h = 0.035, _HEIGHT
        side, disk = 2 * math.pi * r * h, math.pi * r * r
        counts = rng.multinomial(n, np.array([side, disk, disk]) / (side + 2 * disk))
        th = rng.uniform(0, 2 * math.pi, counts[0])
        z = rng.uniform(0, h, counts[0])
        radial = np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
        p_side = radial * r + np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
        caps = []
        for count, zc, nz in ((counts[1], 0.0, -1.0), (counts[2], h, 1.0)):
            th = rng.uniform(0, 2 * math.pi, count)
            rr = r * np.sqrt(rng.random(count))
            caps.append(
                (
                    np.column_stack([rr * np.cos(th), rr * np.sin(th), np.full(count, zc)]),
                    np.tile([0.0, 0.0, nz], (count, 1)),
                )
            )
        p = np.concatenate([p_side, caps[0][0], caps[1][0]])
        d = np.concatenate([radial, caps[0][1], caps[1][1]])
        return p, d, r
    if body == "box":
        half = np.array([0.03, 0.04, _HEIGHT / 2])
        areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
        counts = rng.multinomial(n, areas / areas.sum())
        ps, ds = [], []
        for face, count in enumerate(counts):
            axis, sign = face // 2, 1.0 if face % 2 == 0 else -1.0
            pts = rng.uniform(-half, half, (count, 3))
            pts[:, axis] = sign * half[axis]
            nrm = np.zeros((count, 3))
            nrm[:, axis] = sign
            ps.append(pts + np.array([0.0, 0.0, half[2]]))
            ds.append(nrm)
        return np.concatenate(ps), np.concatenate(ds), float(half[0])
    if body == "sphere":
        r = 0.04
        d = geometry.random_directions(n, rng)
        return d * r + [0.0, 0.0, r + 0.005], d, r
    if body == "cone":
        # A truncated cone: radius 0.04 at z = 0 to 0.02 at z = h, with both caps.
        r0, r1, h = 0.04, 0.02, _HEIGHT
        slant = math.hypot(r0 - r1, h)
        side = math.pi * (r0 + r1) * slant
        areas = np.array([side, math.pi * r0 * r0, math.pi * r1 * r1])
        counts = rng.multinomial(n, areas / areas.sum())
        # Radius linear in z; area element proportional to the radius.
        u = rng.random(counts[0])
        rz = np.sqrt(r0 * r0 - u * (r0 * r0 - r1 * r1))
        z = (r0 - rz) / (r0 - r1) * h
        th = rng.uniform(0, 2 * math.pi, counts[0])
        radial = np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
        p_side = radial * rz[:, None] + np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
        nz = (r0 - r1) / slant
        d_side = radial * (h / slant) + np.array([0.0, 0.0, nz])
        caps = []
        for count, zc, rr_max, sgn in ((counts[1], 0.0, r0, -1.0), (counts[2], h, r1, 1.0)):
            th = rng.uniform(0, 2 * math.pi, count)
            rr = rr_max * np.sqrt(rng.random(count))
            caps.append(
                (
                    np.column_stack([rr * np.cos(th), rr * np.sin(th), np.full(count, zc)]),
                    np.tile([0.0, 0.0, sgn], (count, 1)),
                )
            )
        p = np.concatenate([p_side, caps[0][0], caps[1][0]])
        d = np.concatenate([d_side, caps[0][1], caps[1][1]])
        return p, d, (r0 + r1) / 2
    msg = f"Unknown body {body!r}; valid bodies are {', '.join(BODIES)}."
    raise InputError(msg)


def handle_centre(body: str) -> np.ndarray:
    """Where :func:`handled_object` puts the handle on ``body``: the centre of the half torus.

    On +x at the body's x extent, at mid-height of the 90 mm tall body.

    Parameters
    ----------
    body : {"cylinder", "box", "sphere", "cone"}

    Returns
    -------
    ndarray of shape (3,), metres
        In the object's frame.

    Raises
    ------
    InputError
        An unknown body.
    """
    if body not in BODIES:
        msg = f"Unknown body {body!r}; valid bodies are {', '.join(BODIES)}."
        raise InputError(msg)
    extent = {"cylinder": 0.035, "box": 0.03, "sphere": 0.04, "cone": 0.03}[body]
    z = {"sphere": 0.045}.get(body, _HEIGHT / 2)
    return np.array([extent, 0.0, z])


def handled_object(body: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Surface points of ``body`` with the shared half-torus handle on its +x side.

    Parameters
    ----------
    body : {"cylinder", "box", "sphere", "cone"}
    n : int
        Points, split between body and handle by area.
    rng : numpy.random.Generator

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    normals : ndarray of shape (n, 3), outward unit normals
    """
    centre = handle_centre(body)
    handle_area = math.pi * HANDLE_MAJOR * 2 * math.pi * HANDLE_MINOR
    body_area = {"cylinder": 0.0275, "box": 0.0348, "sphere": 0.0201, "cone": 0.0237}[body]
    n_handle = rng.binomial(n, handle_area / (handle_area + body_area))
    bp, bd, _ = _body_surface(body, n - n_handle, rng)
    u = rng.uniform(-math.pi / 2, math.pi / 2, n_handle)
    v = rng.uniform(-math.pi, math.pi, n_handle)
    ring = np.column_stack([np.cos(u), np.zeros_like(u), np.sin(u)])
    normal = np.cos(v)[:, None] * ring + np.sin(v)[:, None] * np.array([0.0, 1.0, 0.0])
    hp = centre + HANDLE_MAJOR * ring + HANDLE_MINOR * normal
    # Drop body points swallowed by the handle's attachment (none for these shapes) and
    # handle points inside the body (where the torus meets it).
    order = rng.permutation(n)
    p = np.concatenate([bp, hp])[order]
    d = np.concatenate([bd, normal])[order]
    return p, d / np.linalg.norm(d, axis=1, keepdims=True)


def handle_grasps(
    body: str, n: int, rng: np.random.Generator, *, offset: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """Gripper poses holding the handle of ``body``: approaching the tube from outside.

    The fingers close across the tube, with either of the two rolls that do so (the
    handle is symmetric under a half turn, and so are its grasps).

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    quaternions : ndarray of shape (n, 4), (w, x, y, z)
    """
    centre = handle_centre(body)
    u = rng.uniform(-math.pi / 3, math.pi / 3, n)
    ring = np.column_stack([np.cos(u), np.zeros_like(u), np.sin(u)])
    tangent = np.column_stack([-np.sin(u), np.zeros_like(u), np.cos(u)])
    positions = centre + (HANDLE_MAJOR + HANDLE_MINOR + offset) * ring
    z = -ring
    x = tangent * np.where(rng.random(n) < 0.5, 1.0, -1.0)[:, None]
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    q = geometry.quaternion_from_matrix(R)
    noise = geometry.quaternion_from_rotvec(rng.normal(scale=0.05, size=(n, 3)))
    return positions + rng.normal(scale=0.002, size=(n, 3)), geometry.quaternion_multiply(q, noise)


def handle_library(
    bodies: tuple[str, ...] = ("cylinder", "box", "sphere"),
    *,
    rng: np.random.Generator,
    n_points: int = 1500,
    n_grasps: int = 200,
    handle_share: float = 0.7,
    visual_bandwidth: tuple[float, float] = (0.004, 0.3),
    grasp_bandwidth: tuple[float, float] = (0.005, 0.3),
) -> ObjectLibrary:
    """A library of handled objects whose successful grasps mostly hold the handle.

    Parameters
    ----------
    bodies : tuple of str
        One object per body (see :data:`BODIES`).
    rng : numpy.random.Generator
    n_points : int
        Surface points per object.
    n_grasps : int
        Successful grasps per object.
    handle_share : float
        Fraction of the grasps on the handle; the rest face random body points with a
        random roll.
    visual_bandwidth, grasp_bandwidth : (metres, radians)

    Returns
    -------
    ObjectLibrary
    """
    models = []
    for body in bodies:
        p, d = handled_object(body, n_points, rng)
        n_handle = round(handle_share * n_grasps)
        hp, hq = handle_grasps(body, n_handle, rng)
        bp, bd, _ = _body_surface(body, n_grasps - n_handle, rng)
        sp, sq = surface_grasps(bp, bd, rng)
        visual = OrientedPointDensity(*visual_bandwidth, symmetry="directed").fit(p, d)
        grasps = PoseDensity(*grasp_bandwidth).fit(
            np.concatenate([hp, sp]), np.concatenate([hq, sq])
        )
        models.append(
            ObjectModel(
                name=body,
                visual=visual,
                grasps=grasps,
                metadata={
                    "generator": "edgeparts.datasets.testbed.handle_library",
                    "handle_share": handle_share,
                },
            )
        )
    return ObjectLibrary(models)


def asymmetric_blob(
    n: int,
    rng: np.random.Generator,
    *,
    radius: float = 0.05,
    shape_seed: int = 7,
    stretch: tuple[float, float, float] = (1.8, 1.0, 0.6),
) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals of a smooth, strongly asymmetric star-shaped solid.

    The surface is ``|p| = radius * exp(s(u))`` for directions u, with s a fixed random sum
    of low-order bumps (from ``shape_seed``), then stretched along x, y, z by ``stretch``,
    so no rotation maps it closely onto itself. Directions are uniform on the sphere (the
    areal density varies with the radius and the stretch).

    Returns
    -------
    positions : ndarray of shape (n, 3), metres
    normals : ndarray of shape (n, 3)
    """
    shape = np.random.default_rng(shape_seed)
    centres = geometry.random_directions(6, shape)
    heights = shape.uniform(0.15, 0.45, 6)
    widths = shape.uniform(0.35, 0.8, 6)

    def log_radius(u: np.ndarray) -> np.ndarray:
        cos = u @ centres.T
        return np.sum(heights * np.exp((cos - 1.0) / widths**2), axis=1)

    u = geometry.random_directions(n, rng)
    r = radius * np.exp(log_radius(u))
    p = u * r[:, None]
    # Normal: gradient of F(p) = |p| - radius exp(s(p / |p|)), by central differences.
    eps = 1e-6
    grad = np.empty_like(p)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = eps
        plus, minus = p + dp, p - dp
        f_plus = np.linalg.norm(plus, axis=1) - radius * np.exp(
            log_radius(plus / np.linalg.norm(plus, axis=1, keepdims=True))
        )
        f_minus = np.linalg.norm(minus, axis=1) - radius * np.exp(
            log_radius(minus / np.linalg.norm(minus, axis=1, keepdims=True))
        )
        grad[:, k] = (f_plus - f_minus) / (2 * eps)
    # Stretching p by S maps the normal n to S^-1 n (then renormalised).
    scale = np.asarray(stretch, dtype=np.float64)
    normals = grad / scale
    return p * scale, normals / np.linalg.norm(normals, axis=1, keepdims=True)
