"""Triangle meshes of the simulated objects: generators, OBJ/URDF files and PyBullet bodies.

The paper's simulated experiment (Sec. V-A, Fig. 3) uses four objects: a goblet, a mug with
a handle, a teapot with a spout and a handle, and a wine glass. They are generated here as
surfaces of revolution of a closed 2-D profile (the inner wall of a vessel is part of the
profile, so cavities are real) plus swept tubes along a centreline (handles, spout). The
objects of its real-robot experiment (Sec. V-B, Fig. 9), a frying pan and a kitchen knife,
are built the same way (the knife's blade is an extruded plate).

Conventions
-----------
- Object frame: the base centre at the origin, z up, the axis of revolution is z; metres.
- Faces are counter-clockwise seen from outside, so face normals point outward and the
  signed volume of a closed mesh is positive.
- A mesh may be a *union of closed shells* that interpenetrate (a handle whose ends are
  buried in the wall of the mug). Each shell is watertight and outward; the parts of a shell
  inside another shell are internal surfaces. :func:`edgeparts.sim.surface.sample_surface`
  drops samples on them, :meth:`Mesh.area` and :meth:`Mesh.volume` count them (the overlap is
  about 1 % of the mug's area and volume).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from edgeparts.errors import InputError
from edgeparts.geometry import (
    check_count,
    check_positions,
    check_transforms,
    quaternion_from_matrix,
    xyzw_from_wxyz,
)
from edgeparts.io import meshes
from edgeparts.io.files import write_text_atomic

# fmt: off
__all__ = [
    "BOWLS", "OBJECTS", "Bowl", "Mesh", "add_to_world", "bowl_placement", "check_object_spec",
    "goblet", "knife", "load_mesh", "make_object", "mug", "object_from_spec", "pan",
    "pybullet_mug", "read_obj", "teapot", "wine_glass", "write_obj",
]
# fmt: on

_MM = 1e-3


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in its object frame.

    Parameters
    ----------
    name : str
    vertices : array_like of shape (n, 3), metres
    faces : array_like of shape (m, 3), int
        Vertex indices, counter-clockwise seen from outside (normals point outward).

    Both arrays are stored read-only (float64 and int64).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        vertices = np.array(check_positions(self.vertices, "mesh vertices"), dtype=np.float64)
        faces = meshes.check_faces(self.faces, len(vertices))
        vertices.flags.writeable = False
        faces.flags.writeable = False
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)

    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, {len(self.vertices)} vertices, {len(self.faces)} faces)"

    def _corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = self.vertices[self.faces]
        return v[:, 0], v[:, 1], v[:, 2]

    def face_areas(self) -> np.ndarray:
        """Return the area of every face, ndarray of shape (m,), square metres."""
        a, b, c = self._corners()
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    @property
    def area(self) -> float:
        """Total surface area, square metres (internal surfaces of a union included)."""
        return float(self.face_areas().sum())

    @property
    def volume(self) -> float:
        """Signed volume, cubic metres: > 0 for a closed outward mesh (overlaps count twice)."""
        a, b, c = self._corners()
        o = self.vertices.mean(axis=0) if len(self.vertices) else np.zeros(3)
        return float(np.einsum("ij,ij->i", a - o, np.cross(b - o, c - o)).sum() / 6.0)

    def centre_of_mass(self) -> np.ndarray:
        """Centre of mass of the enclosed solid with uniform density.

        Returns
        -------
        ndarray of shape (3,), metres
            The volume-weighted mean of the centroids of the signed tetrahedra spanned by
            each face and a reference point.

        Raises
        ------
        InputError
            If the mesh encloses no volume (open or empty).
        """
        a, b, c = self._corners()
        o = self.vertices.mean(axis=0) if len(self.vertices) else np.zeros(3)
        vols = np.einsum("ij,ij->i", a - o, np.cross(b - o, c - o)) / 6.0
        total = vols.sum()
        size = float(np.ptp(self.vertices, axis=0).max()) if len(self.vertices) else 0.0
        if not abs(total) > 1e-9 * size**3:
            msg = f"Mesh {self.name!r} encloses no volume; it has no centre of mass."
            raise InputError(msg)
        return o + (vols[:, None] * (a + b + c - 3.0 * o)).sum(axis=0) / (4.0 * total)

    def max_radius(self, centre: np.ndarray | None = None) -> float:
        """Largest distance from ``centre`` to a vertex (GraspIt's torque scale), metres.

        Parameters
        ----------
        centre : array_like of shape (3,), metres, optional
            Defaults to :meth:`centre_of_mass`.
        """
        if centre is None:
            centre = self.centre_of_mass()
        c = check_positions(np.reshape(centre, (1, -1)), "centre")[0]
        return float(np.linalg.norm(self.vertices - c, axis=1).max(initial=0.0))

    def face_normals(self) -> np.ndarray:
        """Unit outward normal of every face, ndarray of shape (m, 3); zero for degenerate faces."""
        a, b, c = self._corners()
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0.0)

    def vertex_normals(self) -> np.ndarray:
        """Area-weighted mean of the adjacent face normals, ndarray of shape (n, 3), unit."""
        a, b, c = self._corners()
        n = np.cross(b - a, c - a)
        out = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(out, self.faces[:, k], n)
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0.0)

    def is_watertight(self) -> bool:
        """True if every edge is shared by exactly two faces with opposite orientation."""
        if len(self.faces) == 0:
            return False
        edges = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        n = len(self.vertices)
        directed = edges[:, 0] * n + edges[:, 1]
        reverse = edges[:, 1] * n + edges[:, 0]
        if len(np.unique(directed)) != len(directed):
            return False
        return bool(np.isin(reverse, directed).all())

    def shell_labels(self) -> np.ndarray:
        """Connected component of every face (faces sharing a vertex), ndarray (m,) int64."""
        m = len(self.faces)
        rows = np.repeat(np.arange(m), 3)
        graph = coo_matrix((np.ones(3 * m), (rows, self.faces.ravel())), (m, len(self.vertices)))
        bipartite = (graph @ graph.T).tocsr()
        return connected_components(bipartite, directed=False)[1].astype(np.int64)

    def winding_numbers(self, points: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Generalised winding number of the surface around each point.

        Parameters
        ----------
        points : array_like of shape (k, 3), metres
        faces : ndarray of int, optional
            Indices of the faces to use (e.g. one shell); all faces by default.

        Returns
        -------
        ndarray of shape (k,)
            About 1 inside a closed outward shell, 0 outside (the sum of the solid angles of
            the faces over 4 pi).
        """
        p = check_positions(points, "points")
        tri = self.vertices[self.faces if faces is None else self.faces[faces]]
        out = np.zeros(len(p))
        step = max(1, 1_000_000 // max(1, len(tri)))
        for s in range(0, len(p), step):
            q = p[s : s + step, None, :]
            (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
                np.moveaxis(tri[None, :, k, :] - q, -1, 0) for k in range(3)
            )
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
            dots = (
                la * lb * lc
                + (ax * bx + ay * by + az * bz) * lc
                + (bx * cx + by * cy + bz * cz) * la
                + (cx * ax + cy * ay + cz * az) * lb
            )
            out[s : s + step] = np.arctan2(det, dots).sum(axis=1) / (2.0 * math.pi)
        return out

    def transformed(self, a2b: np.ndarray) -> Mesh:
        """Return the mesh moved by the rigid transform ``a2b`` (array of shape (4, 4))."""
        T = check_transforms(np.reshape(a2b, (1, 4, 4)), "transform a2b")[0]
        return Mesh(self.name, self.vertices @ T[:3, :3].T + T[:3, 3], self.faces)


# --- generators -------------------------------------------------------------------------


def _oriented(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip the faces of a closed genus-0 shell if its signed volume is negative."""
    a, b, c = (vertices[faces[:, k]] - vertices.mean(axis=0) for k in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum()
    return faces if vol > 0.0 else faces[:, ::-1].copy()


def _revolve(profile: np.ndarray, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Revolve an (r, z) polyline from an axis point to an axis point around z.

    ``profile`` (k, 2), metres: the first and last points have r = 0, the others r > 0.
    Returns a closed outward shell (vertices (n, 3), faces (m, 3)).
    """
    rings = profile[1:-1]
    t = 2.0 * math.pi * np.arange(segments) / segments
    ring_xyz = np.stack(
        [rings[:, :1] * np.cos(t), rings[:, :1] * np.sin(t), np.repeat(rings[:, 1:], segments, 1)],
        axis=-1,
    ).reshape(-1, 3)
    poles = np.array([[0.0, 0.0, profile[0, 1]], [0.0, 0.0, profile[-1, 1]]])
    vertices = np.concatenate([ring_xyz, poles])
    k, s = len(rings), segments
    j = np.arange(s)
    jn = (j + 1) % s
    faces = [np.stack([np.full(s, k * s), jn, j], axis=1)]  # bottom pole fan
    for i in range(k - 1):
        a, b = i * s + j, i * s + jn
        c, d = (i + 1) * s + j, (i + 1) * s + jn
        faces += [np.stack([a, b, d], axis=1), np.stack([a, d, c], axis=1)]
    faces.append(np.stack([np.full(s, k * s + 1), (k - 1) * s + j, (k - 1) * s + jn], axis=1))
    f = np.concatenate(faces).astype(np.int64)
    return vertices, _oriented(vertices, f)


def _tube(
    centreline: np.ndarray, radii: np.ndarray, segments: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sweep circles of ``radii`` (k,) along ``centreline`` (k, 3), capped at both ends."""
    tangents = np.gradient(centreline, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    helper = np.eye(3)[np.argmin(np.abs(tangents[0]))]
    u = np.cross(tangents[0], helper)
    u /= np.linalg.norm(u)
    us = []
    for tan in tangents:  # parallel transport: no twist along the tube
        u = u - np.dot(u, tan) * tan
        u /= np.linalg.norm(u)
        us.append(u)
    U = np.array(us)
    V = np.cross(tangents, U)
    t = 2.0 * math.pi * np.arange(segments) / segments
    ring = np.cos(t)[None, :, None] * U[:, None] + np.sin(t)[None, :, None] * V[:, None]
    vertices = (centreline[:, None] + radii[:, None, None] * ring).reshape(-1, 3)
    vertices = np.concatenate([vertices, centreline[[0, -1]]])
    k, s = len(centreline), segments
    j = np.arange(s)
    jn = (j + 1) % s
    faces = [np.stack([np.full(s, k * s), jn, j], axis=1)]
    for i in range(k - 1):
        a, b, c, d = i * s + j, i * s + jn, (i + 1) * s + j, (i + 1) * s + jn
        faces += [np.stack([a, b, d], axis=1), np.stack([a, d, c], axis=1)]
    faces.append(np.stack([np.full(s, k * s + 1), (k - 1) * s + j, (k - 1) * s + jn], axis=1))
    f = np.concatenate(faces).astype(np.int64)
    return vertices, _oriented(vertices, f)


def _union(name: str, *shells: tuple[np.ndarray, np.ndarray]) -> Mesh:
    vertices, faces, offset = [], [], 0
    for v, f in shells:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return Mesh(name, np.concatenate(vertices), np.concatenate(faces))


def _profile(*pieces: ArrayLike, step: float = 10.0) -> np.ndarray:
    """Join (r, z) pieces in millimetres, densify segments to ``step`` mm, return metres."""
    pts = np.concatenate([np.atleast_2d(p) for p in pieces]).astype(np.float64)
    keep = np.ones(len(pts), bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9
    pts = pts[keep]
    out = [pts[:1]]
    for p, q in itertools.pairwise(pts):
        n = max(1, math.ceil(np.linalg.norm(q - p) / step))
        out.append(p + (q - p) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out) * _MM


def _arc(centre: tuple[float, float], radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """Points (r, z) of a circular arc from angle a0 to a1 (radians, from the +r axis)."""
    a = np.linspace(a0, a1, n)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def _ellipse(rc: float, zc: float, ar: float, az: float, p0: float, p1: float, n: int):
    """Points (r, z) = (rc + ar sin p, zc - az cos p) for p from p0 to p1 (a bowl wall)."""
    p = np.linspace(p0, p1, n)
    return np.stack([rc + ar * np.sin(p), zc - az * np.cos(p)], axis=1)


def goblet(*, segments: int = 48) -> Mesh:
    """A goblet: a round bowl 100 mm wide with a 4 mm wall, a 16 mm stem and an 80 mm foot;
    150 mm tall.

    The bowl's outside is a sphere of radius 50 mm centred on the axis at z = 100 mm from the
    stem up to its equator, then a vertical wall to the rounded rim at z = 150 mm (the round
    bowl it shares with the other objects of Sec. V-A, :data:`BOWLS`).

    Parameters
    ----------
    segments : int
        Angular divisions of the surface of revolution.
    """
    segments = check_count(segments, "segments")
    p0 = math.asin(8.0 / 50.0)
    q1 = math.asin(8.0 / 46.0)
    profile = _profile(
        [[0, 0], [38, 0]],
        _arc((38, 2), 2, -math.pi / 2, math.pi / 2, 5),
        [[12, 8], [8, 14]],
        _ellipse(0, 100, 50, 50, p0, math.pi / 2, 10),
        [[50, 148]],
        _arc((48, 148), 2, 0.0, math.pi, 6),
        [[46, 100]],
        _ellipse(0, 100, 46, 46, math.pi / 2, q1, 10),
        [[0, 100 - 46]],
    )
    return Mesh("goblet", *_revolve(profile, segments))


def wine_glass(*, segments: int = 48) -> Mesh:
    """A wine glass: a bowl 100 mm wide with 3 mm walls narrowing to a 76 mm rim, a 9.6 mm
    stem, an 80 mm foot; 184 mm tall (the proportions of GraspIt's ``glass.iv``).

    The bowl's lower half is a sphere of radius 50 mm centred on the axis at z = 110 mm
    (:data:`BOWLS`); above its equator a half ellipse (50 x 114 mm) narrows it to a rim of
    radius 38 mm at z = 184 mm.

    Parameters
    ----------
    segments : int
        Angular divisions of the surface of revolution.
    """
    segments = check_count(segments, "segments")
    cz, az = 110.0, 114.0
    p0 = math.asin(4.8 / 50.0)
    pr = math.pi - math.asin(38.0 / 50.0)  # the outer rim, on the upper ellipse
    z_rim = cz - az * math.cos(pr)
    qi = math.pi - math.asin(35.0 / 47.0)  # the inner rim, at the same height
    az_in = (z_rim - cz) / -math.cos(qi)
    q0 = math.asin(2.0 / 47.0)
    profile = _profile(
        [[0, 0], [38, 0]],
        _arc((38, 1.5), 1.5, -math.pi / 2, math.pi / 2, 5),
        np.array([[8.0, 8.0], [4.8, 14.0]]),
        _ellipse(0, cz, 50, 50, p0, math.pi / 2, 10),
        _ellipse(0, cz, 50, az, math.pi / 2, pr, 8)[1:],
        _arc((36.5, z_rim), 1.5, 0.0, math.pi, 6),
        _ellipse(0, cz, 47, az_in, qi, math.pi / 2, 8),
        _ellipse(0, cz, 47, 47, math.pi / 2, q0, 10)[1:],
        [[0, cz - 47]],
    )
    return Mesh("wine_glass", *_revolve(profile, segments))


def mug(*, segments: int = 48, tube_segments: int = 12) -> Mesh:
    """A round-bellied mug: 104 mm wide, 100 mm tall, a foot ring and a D handle on +x (the
    proportions of GraspIt's ``mug.iv``).

    The belly's outside is a sphere of radius 52 mm centred on the axis at z = 42 mm, from
    the base (radius 30.7 mm at z = 0) up to its equator (:data:`BOWLS`); above it a half
    ellipse (52 x 106 mm) tapers the wall to a rim of radius 43.5 mm at z = 100 mm. The
    inside is a cylinder of radius 41 mm above a round floor (radius 41 mm about z = 45 mm,
    4 mm above the base).

    The handle is a tube of radius 7 mm along a half ellipse in the xz-plane (31 mm out,
    from z = 20 to 80 mm), whose end caps are buried in the wall, a second closed shell that
    interpenetrates the body; it reaches 81 mm from the axis.

    Parameters
    ----------
    segments : int
        Angular divisions of the body.
    tube_segments : int
        Divisions around the handle tube (3 times as many along it).
    """
    segments = check_count(segments, "segments")
    tube_segments = check_count(tube_segments, "tube_segments")
    cz, az = 42.0, 106.0
    p0 = math.acos(40.5 / 52.0)  # the belly meets the base's rounded edge at z = 1.5
    pr = math.pi - math.asin(43.5 / 52.0)
    z_rim = cz - az * math.cos(pr)
    profile = _profile(
        np.array([[0.0, 0.0], [29.5, 0.0]]),
        _ellipse(0, cz, 52, 52, p0, math.pi / 2, 12),
        _ellipse(0, cz, 52, az, math.pi / 2, pr, 8)[1:],
        _arc((42.25, z_rim), 1.25, 0.0, math.pi, 6),
        [[41, 45]],
        _ellipse(0, 45, 41, 41, math.pi / 2, 0.0, 10)[1:],
    )
    t = np.linspace(0.0, math.pi, 3 * tube_segments + 1)
    base = 44.0 + (42.0 - 44.0) * t / math.pi  # the caps sit in the wall at the top and bottom
    line = np.stack([base + 31.0 * np.sin(t), np.zeros_like(t), 50.0 + 30.0 * np.cos(t)], 1)
    handle = _tube(line * _MM, np.full(len(t), 7.0 * _MM), tube_segments)
    return _union("mug", _revolve(profile, segments), handle)


def teapot(*, segments: int = 48, tube_segments: int = 12) -> Mesh:
    """A teapot: a round body 110 mm wide on a foot, a lid with a knob, a handle on -x and a
    tapering spout on +x (swept tubes buried in the body, extra closed shells); 122 mm tall.

    The body is a sphere of radius 55 mm centred on the axis at z = 46 mm (:data:`BOWLS`),
    cut flat at the bottom (a base of radius 30 mm on z = 0) and by the lid opening (radius
    35 mm) at the top. Overall about 195 mm along x (handle to spout tip).

    Parameters
    ----------
    segments : int
        Angular divisions of the body.
    tube_segments : int
        Divisions around the handle and the spout (3 times as many along them).
    """
    segments = check_count(segments, "segments")
    tube_segments = check_count(tube_segments, "tube_segments")
    R, cz = 55.0, 46.0
    foot = math.sqrt(R * R - cz * cz)  # the sphere cut flat at z = 0: radius 30.1 mm
    p0 = math.asin(foot / R)
    p1 = math.pi - math.asin(35.0 / R)
    z1 = cz - R * math.cos(p1)
    dome_c = z1 - 22.0  # the lid: a spherical cap through (34, z1 + 2)
    dome = math.hypot(34.0, z1 + 2 - dome_c)
    profile = _profile(
        np.array([[0.0, 0.0], [foot, 0.0]]),
        _ellipse(0, cz, R, R, p0, p1, 16)[1:],
        [[37, z1 + 1.5], [34, z1 + 2]],
        _arc((0, dome_c), dome, math.atan2(z1 + 2 - dome_c, 34), math.acos(5 / dome), 8),
        _arc((0, dome_c + dome + 4), 6, -math.acos(4.0 / 6), math.pi / 2, 6),
    )
    n = 3 * tube_segments + 1
    t = np.linspace(0.0, math.pi, n)
    handle_line = np.stack([-(44.0 + 36.0 * np.sin(t)), np.zeros(n), 50.0 + 28.0 * np.cos(t)], 1)
    handle = _tube(handle_line * _MM, np.full(n, 7.0 * _MM), tube_segments)
    s = np.linspace(0.0, 1.0, n)[:, None]
    a, b, c = np.array([42.0, 0, 28]), np.array([85.0, 0, 42]), np.array([105.0, 0, 92])
    spout_line = (1 - s) ** 2 * a + 2 * (1 - s) * s * b + s**2 * c
    spout = _tube(spout_line * _MM, (12.0 - 6.5 * s[:, 0]) * _MM, tube_segments)
    return _union("teapot", _revolve(profile, segments), handle, spout)


def pan(*, segments: int = 48, tube_segments: int = 12) -> Mesh:
    """A frying pan: a 170 mm flat bottom, a 45 mm flared wall 3 mm thick with a rolled rim
    (204 mm across the rim), and a straight handle on +x, raised by 8 deg.

    The body is a surface of revolution (bottom 3 mm thick, the wall flared by 0.25 rad
    from the vertical, rounded corners, a half-round rim). The handle is a tube of radius
    11 mm whose centreline leaves the middle of the wall at z = 25 mm along the wall's
    outward normal and bends into a straight line rising 8 deg above the horizontal; its
    start cap lies in the wall (a second closed shell that interpenetrates the body) and
    its far end, at x = 272 mm, is flat. Overall about 375 mm along x.

    Parameters
    ----------
    segments : int
        Angular divisions of the body.
    tube_segments : int
        Divisions around the handle tube (3 times as many along it).
    """
    segments = check_count(segments, "segments")
    tube_segments = check_count(tube_segments, "tube_segments")
    flare, corner, wall, rim_z = 0.25, (85.0, 8.0), 3.0, 43.5
    out = np.array([math.cos(flare), -math.sin(flare)])  # outward normal of the wall
    up = np.array([math.sin(flare), math.cos(flare)])  # along the wall, upwards
    c = np.asarray(corner)
    mid0 = c + (8.0 - 0.5 * wall) * out  # mid-wall at the top of the corner arc
    rim = mid0 + (rim_z - mid0[1]) / up[1] * up  # centre of the rolled rim
    outer_top, inner_top = rim + 0.5 * wall * out, rim - 0.5 * wall * out
    profile = _profile(
        [[0, 0]],
        _arc(corner, 8.0, -math.pi / 2, -flare, 6),
        [outer_top],
        _arc(tuple(rim), 0.5 * wall, -flare, math.pi - flare, 7),
        [inner_top],
        _arc(corner, 8.0 - wall, -flare, -math.pi / 2, 5),
        [[0, wall]],
    )
    z0 = 25.0
    start = np.array([*(mid0 + (z0 - mid0[1]) / up[1] * up), 0.0])[[0, 2, 1]]  # (x, 0, z)
    d0 = np.array([out[0], 0.0, out[1]])
    rise = math.radians(8.0)
    p1 = start + 22.0 * d0
    p2 = p1 + 155.0 * np.array([math.cos(rise), 0.0, math.sin(rise)])
    s = np.linspace(0.0, 1.0, 3 * tube_segments + 1)[:, None]
    line = (1 - s) ** 2 * start + 2 * (1 - s) * s * p1 + s**2 * p2
    handle = _tube(line * _MM, np.full(len(s), 11.0 * _MM), tube_segments)
    return _union("pan", _revolve(profile, segments), handle)


def _extrude_ladder(left: np.ndarray, right: np.ndarray, apex: np.ndarray, thickness: float):
    """Close a z-monotone plate of ``thickness`` along y: levels (m, 2) of (x, z) on its
    left and right sides (bottom to top, left x < right x) and a top ``apex`` (x, z)."""
    m = len(left)
    loop = np.concatenate([right, apex[None], left[::-1]])  # counter-clockwise in (x, z)
    k = len(loop)
    R = np.arange(m)
    A = m
    L = k - 1 - np.arange(m)  # L[i] is left level i
    tris = [np.stack([L[:-1], R[:-1], R[1:]], 1), np.stack([L[:-1], R[1:], L[1:]], 1)]
    tris.append(np.array([[L[-1], R[-1], A]]))
    T = np.concatenate(tris)
    h = 0.5 * thickness
    back = np.stack([loop[:, 0], np.full(k, -h), loop[:, 1]], 1)
    front = np.stack([loop[:, 0], np.full(k, h), loop[:, 1]], 1)
    i = np.arange(k)
    j = (i + 1) % k
    sides = [np.stack([j, i, i + k], 1), np.stack([j, i + k, j + k], 1)]
    faces = np.concatenate([T, T[:, ::-1] + k, *sides]).astype(np.int64)
    vertices = np.concatenate([back, front])
    return vertices, _oriented(vertices, faces)


def knife(*, segments: int = 48, tube_segments: int = 12) -> Mesh:
    """A kitchen knife standing on its handle along +z: 292 mm long.

    The handle is a surface of revolution 110 mm long, 11 mm in radius with a slight waist
    (10 mm at mid-length) and rounded ends (quarter ellipses 6 mm high). The blade is a
    second closed shell, a plate 2.2 mm thick (along y) in the xz-plane: a 12 mm wide tang
    from z = 88 mm (buried in the handle) that widens at z = 106-108 mm into the 28 mm
    blade, with a straight spine at x = -6 mm and an edge at x = 22 mm that curves from
    z = 200 mm (a quarter ellipse) into the tip on the spine at z = 292 mm.

    Parameters
    ----------
    segments : int
        Angular divisions of the handle.
    tube_segments : int
        Divisions of the blade's curved edge (and twice as many along the straight part).
    """
    segments = check_count(segments, "segments")
    tube_segments = check_count(tube_segments, "tube_segments")
    R, waist, cap, length = 11.0, 10.0, 6.0, 110.0
    zs = np.linspace(cap, length - cap, 21)
    radii = R - (R - waist) * np.sin(math.pi * (zs - cap) / (length - 2 * cap))
    profile = _profile(
        [[0, 0]],
        _ellipse(0, cap, R, cap, 0.15, math.pi / 2, 6),
        np.stack([radii, zs], 1),
        _ellipse(0, length - cap, R, cap, math.pi / 2, math.pi - 0.15, 6),
        [[0, length]],
        step=5.0,
    )
    spine, edge, tip, curve_from = -6.0, 22.0, 292.0, 200.0
    straight = np.linspace(108.0, curve_from, 2 * tube_segments + 1)
    t = np.linspace(0.0, 1.0, tube_segments + 1)[1:-1]
    curved = curve_from + (tip - curve_from) * np.sin(0.5 * math.pi * t)
    z = np.concatenate([[88.0, 106.0], straight, curved])
    tip_edge = spine + (edge - spine) * np.cos(0.5 * math.pi * t)
    x_edge = np.concatenate([[6.0, 6.0], np.full(len(straight), edge), tip_edge])
    x_spine = np.full(len(z), spine)
    blade = _extrude_ladder(
        np.stack([x_spine, z], 1) * _MM,
        np.stack([x_edge, z], 1) * _MM,
        np.array([spine, tip]) * _MM,
        2.2 * _MM,
    )
    return _union("knife", _revolve(profile, segments), blade)


@dataclass(frozen=True)
class Bowl:
    """The round bowl a generated object is built around: a sphere centred on its z axis.

    The four objects of the simulated experiment "share one obvious common part - a
    round-shaped bowl" (Sec. V-A); this records where each generator put it, so that the
    ground-truth placement of one object's bowl on another's is known
    (:func:`bowl_placement`).

    Attributes
    ----------
    centre_z : float, metres
        Height of the sphere's centre on the axis, object frame.
    radius : float, metres
    """

    centre_z: float
    radius: float


BOWLS: dict[str, Bowl] = {
    "goblet": Bowl(0.100, 0.050),
    "mug": Bowl(0.042, 0.052),
    "teapot": Bowl(0.046, 0.055),
    "wine_glass": Bowl(0.110, 0.050),
}


def bowl_placement(source: str, target: str, roll: float = 0.0) -> np.ndarray:
    """The rigid motion that puts ``source``'s bowl on ``target``'s (:data:`BOWLS`).

    The bowls are spheres on the objects' z axes, so the motion is a turn by ``roll``
    about the axis followed by the shift along it that brings the centres together; every
    roll is equally right for the bowl itself (it only decides where handles and spouts go).

    Parameters
    ----------
    source, target : str
        Names in :data:`BOWLS`.
    roll : float, radians

    Returns
    -------
    ndarray of shape (4, 4)
        source2target: maps points in the source object's frame to the target's.
    """
    for name in (source, target):
        if name not in BOWLS:
            valid = ", ".join(repr(k) for k in BOWLS)
            msg = f"Object {name!r} has no known bowl; objects with one are {valid}."
            raise InputError(msg)
    c, s = math.cos(roll), math.sin(roll)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[2, 3] = BOWLS[target].centre_z - BOWLS[source].centre_z
    return out


OBJECTS: dict[str, Callable[[], Mesh]] = {
    "goblet": goblet,
    "mug": mug,
    "teapot": teapot,
    "wine_glass": wine_glass,
    # the objects of the paper's real-robot experiment (Sec. V-B, Fig. 9)
    "pan": pan,
    "knife": knife,
}


def make_object(name: str) -> Mesh:
    """Return the generated object ``name`` (one of :data:`OBJECTS`) at default resolution."""
    if name not in OBJECTS:
        valid = ", ".join(repr(k) for k in OBJECTS)
        msg = f"Unknown object {name!r}; valid objects are {valid}."
        raise InputError(msg)
    return OBJECTS[name]()


def pybullet_mug() -> Mesh:
    """Return pybullet_data's ``objects/mug.obj`` (864 triangles, radius 41 mm, 100 mm tall)."""
    import pybullet_data

    return read_obj(Path(pybullet_data.getDataPath()) / "objects" / "mug.obj", name="pybullet_mug")


def check_object_spec(spec: str) -> None:
    """Check what :func:`object_from_spec` takes without loading anything: a name of
    :data:`OBJECTS`, ``pybullet_mug``, or an existing mesh file (by suffix); else InputError."""
    if spec in OBJECTS or spec == "pybullet_mug":
        return
    path = Path(spec)
    if path.suffix.lower() in meshes.MESH_SUFFIXES:
        if not path.is_file():
            msg = f"{path}: no such mesh file."
            raise InputError(msg)
        return
    names = ", ".join([*OBJECTS, "pybullet_mug"])
    suffixes = "/".join(meshes.MESH_SUFFIXES)
    msg = f"Unknown object {spec!r}: give one of {names}, or a {suffixes} file."
    raise InputError(msg)


def object_from_spec(
    spec: str,
    *,
    package_path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
) -> Mesh:
    """The mesh ``spec`` names: a generated object of :data:`OBJECTS` (default resolution),
    ``pybullet_mug`` (:func:`pybullet_mug`) or a mesh file (:func:`load_mesh`, with
    ``package_path`` for a URDF's ``package://`` meshes).

    Raises
    ------
    InputError
        An unknown name, or a mesh file that does not exist (:func:`check_object_spec`);
        :class:`FileFormatError` for a file that cannot be read.
    """
    check_object_spec(spec)
    if spec in OBJECTS:
        return make_object(spec)
    if spec == "pybullet_mug":
        return pybullet_mug()
    return load_mesh(spec, package_path=package_path)


# --- files ------------------------------------------------------------------------------


def read_obj(path: str | os.PathLike[str], *, name: str | None = None) -> Mesh:
    """Read the vertices and faces of a Wavefront OBJ file (:func:`edgeparts.io.meshes.read_obj`).

    Only ``v`` and ``f`` lines matter; polygons are fan-triangulated; indices are 1-based or
    negative (relative to the vertices read so far); ``f 1/2/3`` forms are accepted.

    Parameters
    ----------
    path : path-like
    name : str, optional
        Name of the mesh; the file's stem by default.

    Raises
    ------
    FileFormatError
        If the file cannot be read or parsed, naming the file and the line.
    """
    path = Path(path)
    mesh = meshes.read_obj(path)
    return Mesh(path.stem if name is None else name, mesh.vertices, mesh.faces)


def write_obj(mesh: Mesh, path: str | os.PathLike[str]) -> Path:
    """Write ``mesh`` as a Wavefront OBJ file atomically (temporary file + rename).

    Coordinates are written with 17 significant digits, so :func:`read_obj` returns the same
    arrays.
    """
    lines = [f"# edgeparts mesh {mesh.name}: metres, object frame, z up", f"o {mesh.name}"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces.tolist()]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def load_mesh(
    path: str | os.PathLike[str],
    *,
    package_path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
) -> Mesh:
    """Load a mesh from a ``.obj``, ``.stl``, ``.ply`` or ``.dae`` file or a ``.urdf``.

    The readers are :func:`edgeparts.io.meshes.read_mesh`'s: STL binary or ASCII (identical
    corners merged), PLY in any encoding with a ``face`` element (polygons fan-triangulated),
    COLLADA through the optional trimesh and pycollada (scaled by its unit). For a URDF,
    the first link's collision mesh (else its visual mesh) is read, its filename resolved
    relative to the URDF, as ``file://`` or as ``package://PKG/...`` through
    ``package_path``, ``ROS_PACKAGE_PATH`` and ``AMENT_PREFIX_PATH``
    (:func:`edgeparts.io.meshes.resolve_package_uri`), then its ``scale`` and its
    ``origin`` (xyz, rpy) applied. Coordinates are metres.

    Parameters
    ----------
    path : path-like
    package_path : path, str joined by ``os.pathsep``, or sequence of paths, optional
        Folders searched first for ``package://`` packages (e.g. ``--package-path``).

    Returns
    -------
    Mesh
        Named after the file's stem.

    Raises
    ------
    InputError
        For another file type, a URDF without a mesh, or a ``.dae`` without trimesh;
        :class:`FileFormatError` for a file that cannot be found or parsed, or a
        ``package://`` URI that cannot be resolved.
    """
    p = Path(path)
    mesh = meshes.read_mesh(p, package_path=package_path)
    return Mesh(p.stem, mesh.vertices, mesh.faces)


# --- PyBullet ---------------------------------------------------------------------------


def add_to_world(client: int, mesh: Mesh, object2world: np.ndarray | None = None) -> int:
    """Add ``mesh`` as a static concave body to the PyBullet physics client ``client``.

    The collision shape is a ``GEOM_FORCE_CONCAVE_TRIMESH`` of the mesh's own triangles (a
    convex hull would fill cavities and handle loops), the visual shape the same triangles.

    Parameters
    ----------
    client : int
        Id returned by ``pybullet.connect``.
    mesh : Mesh
    object2world : ndarray of shape (4, 4), optional
        Pose of the body; the identity by default.

    Returns
    -------
    int
        The body id.
    """
    if not isinstance(mesh, Mesh) or len(mesh.faces) == 0:
        msg = "Expected mesh to be a Mesh with at least one face."
        raise InputError(msg)
    if not pybullet.isConnected(physicsClientId=client):
        msg = f"PyBullet client {client} is not connected; use pybullet.connect(pybullet.DIRECT)."
        raise InputError(msg)
    T = (
        np.eye(4)
        if object2world is None
        else check_transforms(np.reshape(object2world, (1, 4, 4)))[0]
    )
    vertices = mesh.vertices.tolist()
    indices = mesh.faces.ravel().tolist()
    collision = pybullet.createCollisionShape(
        pybullet.GEOM_MESH,
        vertices=vertices,
        indices=indices,
        flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH,
        physicsClientId=client,
    )
    visual = pybullet.createVisualShape(
        pybullet.GEOM_MESH,
        vertices=vertices,
        indices=indices,
        normals=mesh.vertex_normals().tolist(),
        uvs=[[0.0, 0.0]] * len(vertices),
        rgbaColor=[0.8, 0.8, 0.8, 1.0],
        physicsClientId=client,
    )
    return int(
        pybullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=T[:3, 3].tolist(),
            baseOrientation=xyzw_from_wxyz(quaternion_from_matrix(T[:3, :3])).tolist(),
            physicsClientId=client,
        )
    )
