"""Textured scenes whose edges are known: procedural patterns, UV maps, 3D ground truth.

The scenes rendered by :mod:`edgeparts.sim.render` are a flat board (:func:`board_scene`)
or a generated object (:func:`object_scene`) textured with convex polygons (rectangles,
rotated rectangles, triangles, bands) painted on a plain base colour. Every polygon side is
a known segment in *pattern coordinates* (a, b), metres on the texture: a to the right, b
down the image. Mapped through a mesh's UV coordinates, each side becomes a set of exact 3D
segments, one per triangle it crosses: the renderer interpolates UV affinely
(perspective-correct) inside a triangle, so the preimage of a UV segment inside a triangle
is the straight 3D segment between the barycentric images of its ends. Creases (mesh edges
bending by more than a threshold, and open borders) are the other ground-truth edges.

Texture conventions (checked against PyBullet's TinyRenderer)
-------------------------------------------------------------
- TinyRenderer samples the nearest texel with no filtering: u in [i/w, (i+1)/w) reads
  column i, and v = 0 is the *bottom* row of the image file. So texel (column i, row j of
  the array) has its centre at u = (i + 0.5)/w, v = 1 - (j + 0.5)/h, and pattern point
  (a, b) is at pixel (a / tx - 0.5, b / ty - 0.5) for texel size (tx, ty).
- Polygons are painted with an anti-aliased coverage (0.5 + signed distance in texels,
  clipped to [0, 1]), which keeps an edge unbiased to a fraction of a texel although the
  renderer samples without filtering.
- Images are BGR (``cv2.imwrite`` order); PyBullet loads them as RGB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import (
    check_count,
    check_positions,
    check_rng,
    check_scalar,
    check_transforms,
)
from edgeparts.sim.objects import OBJECTS, Mesh

# fmt: off
__all__ = [
    "EdgeKind", "Scene", "Texture", "TexturedMesh", "board_scene", "board_scene_from_polygons",
    "crease_edges", "map_texture_edges", "object_scene", "paint_polygons", "random_colours",
    "random_polygons", "revolution_coordinates", "smooth_normals",
]
# fmt: on

_PLAIN_ROWS = 4  # rows of plain base colour under the pattern, for untextured faces


def _transform(a2b: object, name: str) -> np.ndarray:
    """Validate one rigid transform of shape (4, 4) and return it as float64."""
    arr = np.asarray(a2b, dtype=np.float64)
    if arr.shape != (4, 4):
        msg = f"Expected {name} with shape (4, 4), got {arr.shape}."
        raise InputError(msg)
    return check_transforms(arr[None], name)[0]


def _vector(x: object, name: str) -> np.ndarray:
    """Validate one finite 3-vector and return it as float64 of shape (3,)."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (3,):
        msg = f"Expected {name} with shape (3,), got {arr.shape}."
        raise InputError(msg)
    return check_positions(arr[None], name)[0]


@dataclass(frozen=True, eq=False)
class Texture:
    """A texture image with the pattern edges painted on it.

    Parameters
    ----------
    image : ndarray of shape (h, w, 3), uint8, BGR
    texel : (float, float)
        Texel size (tx, ty) in pattern coordinates, metres.
    edges : ndarray of shape (k, 2, 2), metres
        The painted polygon sides as segments in pattern coordinates (a, b).
    plain_ab : (float, float)
        A pattern point inside a plain strip of the base colour (for untextured faces).
    """

    image: np.ndarray
    texel: tuple[float, float]
    edges: np.ndarray
    plain_ab: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("image", "edges"):
            arr = np.array(getattr(self, name))
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def uv(self, ab: np.ndarray) -> np.ndarray:
        """Texture coordinates (..., 2) of pattern points ``ab`` (..., 2), metres."""
        h, w = self.image.shape[:2]
        ab = np.asarray(ab, dtype=np.float64)
        return np.stack(
            [ab[..., 0] / (w * self.texel[0]), 1.0 - ab[..., 1] / (h * self.texel[1])], axis=-1
        )

    @property
    def plain_uv(self) -> np.ndarray:
        """Texture coordinates (2,) of the plain strip."""
        return self.uv(np.array(self.plain_ab))

    @property
    def edges_uv(self) -> np.ndarray:
        """The pattern edges in texture coordinates, ndarray of shape (k, 2, 2)."""
        return self.uv(self.edges)


# --- painting ---------------------------------------------------------------------------


def paint_polygons(
    size: tuple[float, float],
    texel: float,
    polygons: list[np.ndarray],
    colours: np.ndarray,
    base: tuple[int, int, int],
) -> Texture:
    """Paint convex polygons on a plain texture and collect their sides as edges.

    Parameters
    ----------
    size : (float, float)
        Extent (A, B) of the pattern in metres; the image gets ``round(A / texel)`` columns
        and ``round(B / texel)`` rows plus a few plain rows below.
    texel : float
        Nominal texel size, metres (the exact sizes are A / columns and B / rows).
    polygons : list of ndarray of shape (k, 2), metres
        Convex polygons (k >= 3) in pattern coordinates, vertices in order. They must not overlap.
        Parts outside [0, A] x [0, B] are clipped: a band wider than the pattern has only
        its long sides as edges.
    colours : ndarray of shape (len(polygons), 3), uint8, BGR
    base : (int, int, int)
        Background colour, BGR.

    Returns
    -------
    Texture
    """
    A, B = (float(s) for s in size)
    cols, rows = max(1, round(A / texel)), max(1, round(B / texel))
    tx, ty = A / cols, B / rows
    image = np.empty((rows + _PLAIN_ROWS, cols, 3), dtype=np.float32)
    image[:] = np.asarray(base, dtype=np.float32)
    edges = []
    for poly, colour in zip(polygons, np.asarray(colours, dtype=np.float32), strict=True):
        pts = np.asarray(poly, dtype=np.float64)
        if _signed_area(pts) < 0.0:
            pts = pts[::-1]
        pix = pts / (tx, ty) - 0.5
        lo = np.maximum(np.floor(pix.min(axis=0)).astype(int) - 1, 0)
        hi = np.minimum(np.ceil(pix.max(axis=0)).astype(int) + 2, (cols, rows))
        if np.any(hi <= lo):
            continue
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
        inside = np.full(gx.shape, np.inf)
        for p, q in zip(pix, np.roll(pix, -1, axis=0), strict=True):
            d = q - p
            # inward signed distance for a polygon that is counter-clockwise in (a, b)
            sd = (d[0] * (gy - p[1]) - d[1] * (gx - p[0])) / math.hypot(*d)
            inside = np.minimum(inside, sd)
        alpha = np.clip(0.5 + inside, 0.0, 1.0)[..., None].astype(np.float32)
        window = image[lo[1] : hi[1], lo[0] : hi[0]]
        window[:] = window * (1.0 - alpha) + colour * alpha
        for p, q in zip(pts, np.roll(pts, -1, axis=0), strict=True):
            clipped = _clip_to_box(p, q, (A, B))
            if clipped is not None:
                edges.append(clipped)
    edge_array = np.array(edges, dtype=np.float64).reshape(-1, 2, 2)
    plain = (0.5 * A, (rows + 0.5 * _PLAIN_ROWS) * ty)
    return Texture(np.rint(image).astype(np.uint8), (tx, ty), edge_array, plain)


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _clip_to_box(p: np.ndarray, q: np.ndarray, size: tuple[float, float]) -> np.ndarray | None:
    """Liang-Barsky: the part of segment p-q inside [0, A] x [0, B], or None."""
    d = q - p
    t0, t1 = 0.0, 1.0
    for k in range(2):
        for c, r in ((p[k], d[k]), (size[k] - p[k], -d[k])):  # need c + t r >= 0
            if r == 0.0:
                if c < 0.0:
                    return None
            elif r > 0.0:
                t0 = max(t0, -c / r)
            else:
                t1 = min(t1, -c / r)
    if t1 - t0 <= 1e-12:
        return None
    return np.stack([p + t0 * d, p + t1 * d])


def random_colours(rng: np.random.Generator, n: int, base: int, contrast: int = 60) -> np.ndarray:
    """Random BGR colours whose grey level differs from ``base`` by at least ``contrast``.

    Returns
    -------
    ndarray of shape (n, 3), uint8
    """
    low = np.arange(15, max(16, base - contrast + 1))
    high = np.arange(min(240, base + contrast), 241)
    levels = np.concatenate([low[low <= base - contrast], high[high >= base + contrast]])
    grey = rng.choice(levels, size=n)
    tint = rng.integers(-20, 21, size=(n, 3))
    tint -= np.rint(tint @ [0.114, 0.587, 0.299]).astype(np.int64)[:, None]  # keep grey level
    return np.clip(grey[:, None] + tint, 0, 255).astype(np.uint8)


def random_polygons(
    rng: np.random.Generator,
    region: tuple[float, float, float, float],
    n: int,
    size_range: tuple[float, float],
    margin: float,
    occupied: list[np.ndarray] | None = None,
    tries: int = 50,
) -> list[np.ndarray]:
    """Place up to ``n`` non-overlapping random convex polygons in a rectangle.

    Kinds are drawn evenly among axis-aligned rectangles, rotated rectangles and triangles,
    with sides in ``size_range`` (metres); a candidate is kept if it stays ``margin`` away
    from the region's border and from every polygon placed before (and from ``occupied``).

    Parameters
    ----------
    rng : numpy.random.Generator
    region : (a0, b0, a1, b1), metres
    n : int
    size_range : (float, float), metres
    margin : float, metres
    occupied : list of ndarray of shape (k, 2), optional
    tries : int
        Candidates drawn per polygon before giving up on it.

    Returns
    -------
    list of ndarray of shape (k, 2), metres
    """
    a0, b0, a1, b1 = region
    cell = margin / 4.0
    shape = (math.ceil((b1 - b0) / cell) + 1, math.ceil((a1 - a0) / cell) + 1)
    grid = np.zeros(shape, dtype=np.uint8)
    thick = max(1, math.ceil(2.0 * margin / cell))

    def to_grid(poly: np.ndarray) -> np.ndarray:
        return np.rint((poly - (a0, b0)) / cell * 16.0).astype(np.int32)

    def mark(poly: np.ndarray) -> None:
        pts = to_grid(poly)
        cv2.fillPoly(grid, [pts], 1, lineType=cv2.LINE_8, shift=4)
        cv2.polylines(grid, [pts], True, 1, thickness=thick, lineType=cv2.LINE_8, shift=4)

    for poly in occupied or []:
        mark(poly)
    out: list[np.ndarray] = []
    lo, hi = size_range
    for i in range(n):
        kind = i % 3
        for _ in range(tries):
            w, h = rng.uniform(lo, hi, size=2)
            t = rng.uniform(0.15, math.pi / 2 - 0.15)
            rot = np.array([[math.cos(t), math.sin(t)], [-math.sin(t), math.cos(t)]])
            if kind == 2:  # interior angles of at least 30 degrees, base w
                alpha, beta = rng.uniform(math.radians(30), math.radians(100), 2)
                if alpha + beta > math.radians(150):
                    continue
                d0 = w * math.sin(beta) / math.sin(alpha + beta)  # law of sines
                apex = [d0 * math.cos(alpha), d0 * math.sin(alpha)]
                local = np.array([[0.0, 0.0], [w, 0.0], apex])
                local = (local - local.mean(axis=0)) @ rot
            else:
                local = 0.5 * np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
                if kind == 1:
                    local = local @ rot
            centre = rng.uniform((a0, b0), (a1, b1))
            poly = local + centre
            if (poly.min(axis=0) < (a0 + margin, b0 + margin)).any() or (
                poly.max(axis=0) > (a1 - margin, b1 - margin)
            ).any():
                continue
            test = np.zeros_like(grid)
            cv2.fillPoly(test, [to_grid(poly)], 1, lineType=cv2.LINE_8, shift=4)
            if (test & grid).any():
                continue
            mark(poly)
            out.append(poly)
            break
    return out


# --- UV maps ----------------------------------------------------------------------------


def revolution_coordinates(
    vertices: np.ndarray, faces: np.ndarray, *, seam: float = math.pi / 2
) -> tuple[np.ndarray, float, float] | None:
    """Pattern coordinates of the corners of a surface of revolution about the z axis.

    The shell must be made of rings of equal size (points with the same radius and height)
    joined in a chain from one pole (or ring) to the other, as the generators of
    :mod:`edgeparts.sim.objects` make them. Then a = (angle from ``seam``) times the
    largest radius (metres along the widest circle) and b = arc length along the profile
    from the first pole. Faces across the seam get a + A on the corners that wrapped, and
    pole corners the mean a of the other two, so no triangle spans the texture.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), metres, object frame
    faces : ndarray of shape (m, 3), int
    seam : float
        Angle of the seam about z, radians from +x.

    Returns
    -------
    (ab, A, B) or None
        ``ab`` of shape (m, 3, 2) metres per face corner, the circumference A = 2 pi r_max
        and the profile length B; None if the faces are not a chained surface of revolution.
    """
    used = np.unique(faces)
    xyz = vertices[used]
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    scale = max(float(np.abs(xyz).max()), 1e-9)
    key = np.rint(np.stack([r, xyz[:, 2]], axis=1) / (1e-9 * scale)).astype(np.int64)
    pole = r < 1e-9 * scale
    key[pole, 0] = -1 - np.arange(int(pole.sum()))  # every pole is its own ring
    _, ring_of_used, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    ring_of_used = ring_of_used.ravel()
    ring_sizes = counts[ring_of_used[~pole]]
    if pole.sum() > 2 or len(ring_sizes) == 0 or ring_sizes.min() < 8:
        return None
    if ring_sizes.min() != ring_sizes.max():
        return None
    ring = np.full(len(vertices), -1, dtype=np.int64)
    ring[used] = ring_of_used
    fr = ring[faces]
    pairs = np.sort(np.concatenate([fr[:, [0, 1]], fr[:, [1, 2]], fr[:, [2, 0]]]), axis=1)
    pairs = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
    n_rings = len(counts)
    degree = np.bincount(pairs.ravel(), minlength=n_rings)
    if len(pairs) != n_rings - 1 or degree.max() > 2:
        return None  # not a simple chain of rings
    order = [int(np.flatnonzero(degree == 1)[0])]
    neighbours: list[list[int]] = [[] for _ in range(n_rings)]
    for p, q in pairs.tolist():
        neighbours[p].append(q)
        neighbours[q].append(p)
    while len(order) < n_rings:
        nxt = [q for q in neighbours[order[-1]] if len(order) < 2 or q != order[-2]]
        order.append(nxt[0])
    ring_r = np.zeros(n_rings)
    ring_z = np.zeros(n_rings)
    ring_r[ring_of_used] = r
    ring_z[ring_of_used] = xyz[:, 2]
    prof = np.stack([ring_r[order], ring_z[order]], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(prof, axis=0), axis=1))])
    ring_s = np.empty(n_rings)
    ring_s[order] = s
    A = 2.0 * math.pi * float(r.max())
    theta = np.arctan2(vertices[:, 1], vertices[:, 0])
    u = np.mod((theta - seam) / (2.0 * math.pi), 1.0)
    fu = u[faces]
    is_pole = np.zeros(len(vertices), bool)
    is_pole[used[pole]] = True
    fpole = is_pole[faces]
    fu = np.where(fpole, np.nan, fu)
    span = np.nanmax(fu, axis=1) - np.nanmin(fu, axis=1)
    wrap = (span > 0.5)[:, None] & (fu < 0.5)
    fu = np.where(wrap, fu + 1.0, fu)
    mean_u = np.nanmean(fu, axis=1, keepdims=True)
    fu = np.where(fpole, mean_u, fu)
    ab = np.stack([fu * A, ring_s[ring[faces]]], axis=-1)
    return ab, A, float(s[-1])


def map_texture_edges(
    tri_xyz: np.ndarray, tri_uv: np.ndarray, edges_uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact 3D images of texture segments through a UV-mapped triangle mesh.

    Each segment is clipped to every triangle's UV footprint (Liang-Barsky against the
    three sides); the clipped ends are mapped with the triangle's barycentric coordinates.
    Triangles with a (nearly) zero UV area are skipped.

    Parameters
    ----------
    tri_xyz : ndarray of shape (m, 3, 3), metres
    tri_uv : ndarray of shape (m, 3, 2)
    edges_uv : ndarray of shape (k, 2, 2)

    Returns
    -------
    segments : ndarray of shape (j, 2, 3), metres
    faces : ndarray of shape (j,), int64
        The triangle each segment lies on.
    """
    if len(edges_uv) == 0 or len(tri_uv) == 0:
        return np.zeros((0, 2, 3)), np.zeros(0, dtype=np.int64)
    t0, t1, t2 = tri_uv[:, 0], tri_uv[:, 1], tri_uv[:, 2]
    area2 = (t1[:, 0] - t0[:, 0]) * (t2[:, 1] - t0[:, 1]) - (t1[:, 1] - t0[:, 1]) * (
        t2[:, 0] - t0[:, 0]
    )
    ok = np.abs(area2) > 1e-14
    tlo, thi = tri_uv.min(axis=1), tri_uv.max(axis=1)
    elo, ehi = edges_uv.min(axis=1), edges_uv.max(axis=1)
    tri_idx, edge_idx = [], []
    for s in range(0, len(edges_uv), 64):
        hit = (elo[s : s + 64, None] <= thi[None]).all(-1) & (
            ehi[s : s + 64, None] >= tlo[None]
        ).all(-1)
        hit &= ok[None]
        e, f = np.nonzero(hit)
        tri_idx.append(f)
        edge_idx.append(e + s)
    f = np.concatenate(tri_idx)
    e = np.concatenate(edge_idx)
    p0, p1 = edges_uv[e, 0], edges_uv[e, 1]
    sign = np.sign(area2[f])
    lo = np.zeros(len(f))
    hi = np.ones(len(f))
    valid = np.ones(len(f), bool)
    g0s = []
    g1s = []
    for i in range(3):
        a, b = tri_uv[f, i], tri_uv[f, (i + 1) % 3]
        side = b - a
        g0 = sign * (side[:, 0] * (p0[:, 1] - a[:, 1]) - side[:, 1] * (p0[:, 0] - a[:, 0]))
        g1 = sign * (side[:, 0] * (p1[:, 1] - a[:, 1]) - side[:, 1] * (p1[:, 0] - a[:, 0]))
        g0s.append(g0)
        g1s.append(g1)
        dg = g1 - g0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -g0 / dg
        entering = dg > 0
        leaving = dg < 0
        lo = np.where(entering, np.maximum(lo, t), lo)
        hi = np.where(leaving, np.minimum(hi, t), hi)
        valid &= ~((dg == 0) & (g0 < 0))
    keep = valid & (hi - lo > 1e-9)
    f, lo, hi = f[keep], lo[keep], hi[keep]
    g0 = np.stack(g0s, axis=1)[keep]
    g1 = np.stack(g1s, axis=1)[keep]
    norm = np.abs(area2[f])[:, None]
    ends = []
    for t in (lo, hi):
        g = g0 + t[:, None] * (g1 - g0)
        # g_i is twice the area of the sub-triangle opposite vertex (i + 2) % 3
        lam = np.maximum(np.roll(g, -1, axis=1), 0.0) / norm
        lam /= lam.sum(axis=1, keepdims=True)
        ends.append(np.einsum("nk,nki->ni", lam, tri_xyz[f]))
    segments = np.stack(ends, axis=1)
    long_enough = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1) > 1e-9
    return segments[long_enough], f[long_enough].astype(np.int64)


# --- mesh features ----------------------------------------------------------------------


def _face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    unit = np.divide(n, area2[:, None], out=np.zeros_like(n), where=area2[:, None] > 0)
    return unit, area2


def crease_edges(vertices: np.ndarray, faces: np.ndarray, angle: float) -> np.ndarray:
    """Feature edges: mesh edges whose two faces bend by more than ``angle``, and open edges.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), metres
    faces : ndarray of shape (m, 3), int
    angle : float
        Dihedral threshold, radians (angle between the face normals).

    Returns
    -------
    ndarray of shape (j, 2), int64
        Vertex index pairs; edges with one face (open borders) or more than two are included.
    """
    normals, _ = _face_normals(vertices, faces)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    e = np.sort(e, axis=1)
    key = e[:, 0] * (int(faces.max()) + 1) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, e, owner = key[order], e[order], owner[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    crease = counts != 2
    two = np.flatnonzero(counts == 2)
    cosine = np.einsum("ij,ij->i", normals[owner[starts[two]]], normals[owner[starts[two] + 1]])
    crease[two] = cosine < math.cos(angle)
    return e[starts[crease]].astype(np.int64)


def smooth_normals(vertices: np.ndarray, faces: np.ndarray, angle: float) -> np.ndarray:
    """Shading normals per face corner, smoothed across edges that bend less than ``angle``.

    A corner's normal is the area-weighted mean of the normals of the faces around its
    vertex that are within ``angle`` of its own face ("auto-smooth"), so creases stay sharp
    and smooth surfaces are shaded smoothly.

    Returns
    -------
    ndarray of shape (m, 3, 3)
        Unit normals of the three corners of every face.
    """
    normals, area2 = _face_normals(vertices, faces)
    corner_vertex = faces.ravel()
    corner_face = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(corner_vertex, kind="stable")
    v_sorted = corner_vertex[order]
    starts = np.flatnonzero(np.r_[True, v_sorted[1:] != v_sorted[:-1]])
    sizes = np.diff(np.r_[starts, len(v_sorted)])
    group = np.repeat(np.arange(len(starts)), sizes)
    # all ordered pairs (i, j) of corners at the same vertex
    i = np.repeat(np.arange(len(order)), sizes[group])
    offsets = np.arange(len(i)) - np.repeat(np.cumsum(sizes[group]) - sizes[group], sizes[group])
    j = starts[group[i]] + offsets
    ci, cj = order[i], order[j]
    fi, fj = corner_face[ci], corner_face[cj]
    near = np.einsum("ij,ij->i", normals[fi], normals[fj]) >= math.cos(angle)
    out = np.zeros((len(corner_vertex), 3))
    np.add.at(out, ci[near], normals[fj[near]] * area2[fj[near], None])
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.where(norm > 0, out / np.where(norm > 0, norm, 1.0), normals[corner_face])
    return out.reshape(-1, 3, 3)


# --- scenes -----------------------------------------------------------------------------


def _frozen(x: object, dtype: type, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    arr: np.ndarray = np.array(x, dtype=dtype)
    if arr.shape[1:] != shape_tail:
        dims = ", ".join(str(d) for d in shape_tail)
        msg = f"Expected {name} with shape (n, {dims}), got {arr.shape}."
        raise InputError(msg)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class TexturedMesh:
    """A renderable textured triangle mesh in the world frame (one vertex per face corner).

    Parameters
    ----------
    name : str
    triangles : ndarray of shape (m, 3, 3), metres, world frame
        Counter-clockwise seen from the visible side (TinyRenderer culls back faces).
    normals : ndarray of shape (m, 3, 3)
        Unit shading normals of the corners, world frame.
    uvs : ndarray of shape (m, 3, 2)
        Texture coordinates of the corners (v = 0 at the bottom row of the image).
    texture : ndarray of shape (h, w, 3), uint8, BGR
    """

    name: str
    triangles: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    texture: np.ndarray

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "triangles", _frozen(self.triangles, np.float64, (3, 3), "triangles"))
        set_(self, "normals", _frozen(self.normals, np.float64, (3, 3), "normals"))
        set_(self, "uvs", _frozen(self.uvs, np.float64, (3, 2), "uvs"))
        set_(
            self,
            "texture",
            _frozen(self.texture, np.uint8, (*np.shape(self.texture)[1:2], 3), "texture"),
        )
        if not len(self.triangles) == len(self.normals) == len(self.uvs):
            msg = (
                f"Expected as many corner normals and uvs as triangles ({len(self.triangles)}), "
                f"got {len(self.normals)} and {len(self.uvs)}."
            )
            raise InputError(msg)

    def face_normals(self) -> np.ndarray:
        """Unit geometric normals of the faces (right-hand rule), ndarray (m, 3)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


class EdgeKind(Choice):
    """Which ground-truth edges of a :class:`Scene` are meant."""

    ALL = "all"
    TEXTURE = "texture"
    CREASE = "crease"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("edge kind", "kinds")


@dataclass(frozen=True, eq=False)
class Scene:
    """Textured meshes with their ground-truth edges, all in the world frame.

    Parameters
    ----------
    name : str
    meshes : tuple of TexturedMesh
    texture_edges : ndarray of shape (k, 2, 3), metres
        Segments of the painted texture edges on the surfaces.
    crease_edges : ndarray of shape (j, 2, 3), metres
        Mesh edges that bend by more than the crease angle, and open borders.
    background : (int, int, int)
        Uniform background colour, BGR.
    ambient, diffuse : float
        Light coefficients: colour = texture x (ambient + diffuse max(0, n . l)).
    light_direction : (float, float, float)
        Direction towards the light, world frame (normalised on construction).
    """

    name: str
    meshes: tuple[TexturedMesh, ...]
    texture_edges: np.ndarray
    crease_edges: np.ndarray
    background: tuple[int, int, int] = (60, 60, 60)
    ambient: float = 1.0
    diffuse: float = 0.0
    light_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("texture_edges", "crease_edges"):
            set_(self, name, _frozen(getattr(self, name), np.float64, (2, 3), name))
        light = _vector(self.light_direction, "light_direction")
        if not np.linalg.norm(light) > 0.0:
            msg = "Expected a non-zero light_direction, got (0, 0, 0)."
            raise InputError(msg)
        set_(self, "light_direction", tuple((light / np.linalg.norm(light)).tolist()))
        set_(self, "background", _check_colour(self.background, "background"))
        set_(self, "ambient", check_scalar("ambient", self.ambient, "coefficient", allow_zero=True))
        set_(self, "diffuse", check_scalar("diffuse", self.diffuse, "coefficient", allow_zero=True))
        set_(self, "meshes", tuple(self.meshes))

    def edges(self, kind: str | EdgeKind = "all") -> np.ndarray:
        """Ground-truth segments of one kind (or all), ndarray of shape (n, 2, 3), metres."""
        kind = EdgeKind.parse(kind)
        parts = [np.zeros((0, 2, 3))]
        if kind in (EdgeKind.ALL, EdgeKind.TEXTURE):
            parts.append(self.texture_edges)
        if kind in (EdgeKind.ALL, EdgeKind.CREASE):
            parts.append(self.crease_edges)
        return np.concatenate(parts)

    def edge_samples(
        self, spacing: float = 1e-3, kind: str | EdgeKind = "all"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points along the ground-truth edges, at most ``spacing`` apart, with tangents.

        Returns
        -------
        points : ndarray of shape (n, 3), metres, world frame
            The centres of equal pieces of every segment.
        tangents : ndarray of shape (n, 3), unit (axial: the sign is arbitrary)
        """
        spacing = check_scalar("spacing", spacing, "metres")
        return _subdivide(self.edges(kind), spacing, centres=True)


def _subdivide(
    segments: np.ndarray, step: float, *, centres: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Cut segments (n, 2, 3) into equal pieces no longer than ``step``. Return the piece
    centres (``centres``) or the pieces (p, 2, 3), and their unit tangents (p, 3)."""
    d = segments[:, 1] - segments[:, 0]
    length = np.linalg.norm(d, axis=1)
    ok = length > 0
    segments, d, length = segments[ok], d[ok], length[ok]
    n = np.maximum(1, np.ceil(length / step).astype(np.int64))
    seg = np.repeat(np.arange(len(segments)), n)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
    t0 = (k / n[seg])[:, None]
    t1 = ((k + 1) / n[seg])[:, None]
    tangents = d[seg] / length[seg, None]
    a = segments[seg, 0] + t0 * d[seg]
    b = segments[seg, 0] + t1 * d[seg]
    if centres:
        return 0.5 * (a + b), tangents
    return np.stack([a, b], axis=1), tangents


def _check_colour(value: object, name: str) -> tuple[int, int, int]:
    arr = np.asarray(value)
    if arr.shape == ():
        arr = np.repeat(arr, 3)
    ok = arr.shape == (3,) and arr.dtype.kind in "iuf"
    if not ok or not bool(((arr >= 0) & (arr <= 255)).all()):
        msg = f"Expected {name} as a grey level or (b, g, r) in [0, 255], got {value!r}."
        raise InputError(msg)
    b, g, r = (round(float(x)) for x in arr)
    return (b, g, r)


def _apply(T: np.ndarray, x: np.ndarray, w: float = 1.0) -> np.ndarray:
    """Apply a (4, 4) transform to points (w = 1) or vectors (w = 0) of shape (..., 3)."""
    return x @ T[:3, :3].T + w * T[:3, 3]


def _size(size: object) -> tuple[float, float]:
    values = list(size) if isinstance(size, (tuple, list, np.ndarray)) else []
    if len(values) != 2:
        msg = f"Expected size as (width, height) in metres, got {size!r}."
        raise InputError(msg)
    return check_scalar("size[0]", values[0], "metres"), check_scalar(
        "size[1]", values[1], "metres"
    )


def _box(size: tuple[float, float], thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """A box with its front face on z = 0 (normal +z) and its back on z = -thickness."""
    A, B = size
    x, y, z = (-0.5 * A, 0.5 * A), (-0.5 * B, 0.5 * B), (-thickness, 0.0)
    vertices = np.array([[x[i], y[j], z[k]] for k in (0, 1) for j in (0, 1) for i in (0, 1)])
    # vertex index = i + 2 j + 4 k; faces counter-clockwise seen from outside, front first
    faces = np.array(
        [
            [4, 5, 7], [4, 7, 6], [0, 2, 3], [0, 3, 1], [0, 1, 5], [0, 5, 4],
            [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5],
        ]
    )  # fmt: skip
    return vertices, faces


def board_scene_from_polygons(
    polygons,
    colours,
    *,
    size: tuple[float, float] = (0.2, 0.15),
    board2world=None,
    texel: float = 1e-4,
    thickness: float = 0.003,
    base=128,
    background=(60, 60, 60),
) -> Scene:
    """A flat board (thin box) whose front face is painted with the given convex polygons.

    Board frame: the front face is the rectangle |x| <= A/2, |y| <= B/2 on z = 0 with the
    normal +z (visible from z > 0); pattern point (a, b) is at (a - A/2, B/2 - b, 0), so a
    camera above the board with its y axis along -y sees the pattern upright.

    Parameters
    ----------
    polygons : list of array_like of shape (k, 2), metres
        Convex, non-overlapping polygons in pattern coordinates [0, A] x [0, B].
    colours : array_like of shape (len(polygons), 3)
        BGR in [0, 255].
    size : (float, float)
        Board extent (A, B), metres.
    board2world : ndarray of shape (4, 4), optional
    texel : float
        Texture resolution, metres per texel.
    thickness : float
        Board thickness, metres.
    base, background : int or (int, int, int)
        Board and background colours (grey level or BGR).

    Returns
    -------
    Scene
        Lit by ambient light only; ``texture_edges`` are the polygon sides, ``crease_edges``
        the 12 edges of the box.
    """
    A, B = _size(size)
    texel = check_scalar("texel", texel, "metres")
    thickness = check_scalar("thickness", thickness, "metres")
    T = np.eye(4) if board2world is None else _transform(board2world, "board2world")
    polys = []
    for k, poly in enumerate(polygons):
        arr = np.asarray(poly, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3 or not np.isfinite(arr).all():
            msg = f"Expected polygon {k} as finite points of shape (k >= 3, 2), got {arr.shape}."
            raise InputError(msg)
        polys.append(arr)
    cols = np.asarray(colours)
    if cols.shape != (len(polys), 3):
        msg = f"Expected colours with shape ({len(polys)}, 3), one per polygon, got {cols.shape}."
        raise InputError(msg)
    cols = np.array([_check_colour(c, "colours") for c in cols], dtype=np.uint8).reshape(-1, 3)
    texture = paint_polygons((A, B), texel, polys, cols, _check_colour(base, "base"))
    vertices, faces = _box((A, B), thickness)
    tri = vertices[faces]
    uvs = np.broadcast_to(texture.plain_uv, (*tri.shape[:2], 2)).copy()
    uvs[:2] = texture.uv(np.stack([tri[:2, :, 0] + 0.5 * A, 0.5 * B - tri[:2, :, 1]], axis=-1))
    normals = np.repeat(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, None], 3, 1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    e = texture.edges
    tex_edges = np.stack([e[..., 0] - 0.5 * A, 0.5 * B - e[..., 1], np.zeros(e.shape[:2])], -1)
    creases = vertices[crease_edges(vertices, faces, math.radians(30.0))]
    mesh = TexturedMesh("board", _apply(T, tri), _apply(T, normals, 0.0), uvs, texture.image)
    return Scene(
        "board",
        (mesh,),
        _apply(T, tex_edges),
        _apply(T, creases),
        _check_colour(background, "background"),
        ambient=1.0,
        diffuse=0.0,
        light_direction=tuple(T[:3, 2].tolist()),
    )


def board_scene(
    rng: np.random.Generator,
    *,
    size: tuple[float, float] = (0.2, 0.15),
    n_shapes: int = 16,
    shape_size: tuple[float, float] = (0.012, 0.045),
    margin: float = 0.004,
    board2world=None,
    texel: float = 1e-4,
    base=128,
    background=(60, 60, 60),
) -> Scene:
    """A board painted with random rectangles, rotated rectangles and triangles.

    Shapes have sides in ``shape_size`` (metres), keep ``margin`` from each other and from
    the border (so every side is a visible edge) and have grey levels at least 60 away from
    ``base`` with a slight random tint. Fewer than ``n_shapes`` are placed if they do not
    fit. See :func:`board_scene_from_polygons` for the frame and the other parameters.
    """
    rng = check_rng(rng)
    n_shapes = check_count(n_shapes, "n_shapes")
    margin = check_scalar("margin", margin, "metres")
    lo, hi = (check_scalar("shape_size", s, "metres") for s in shape_size)
    base_colour = _check_colour(base, "base")
    A, B = _size(size)
    polygons = random_polygons(rng, (0.0, 0.0, A, B), n_shapes, (lo, max(lo, hi)), margin)
    colours = random_colours(rng, len(polygons), round(float(np.mean(base_colour))))
    return board_scene_from_polygons(
        polygons, colours, size=(A, B), board2world=board2world, texel=texel,
        base=base_colour, background=background,
    )  # fmt: skip


def _outside_other_shells(mesh: Mesh, labels: np.ndarray, points, shell) -> np.ndarray:
    """Mask of the points (lying on shells ``shell`` (n,)) inside no other closed shell."""
    keep = np.ones(len(points), bool)
    for s in range(int(labels.max()) + 1):
        own = np.flatnonzero(labels == s)
        corners = mesh.vertices[mesh.faces[own]].reshape(-1, 3)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        box = (points >= lo).all(axis=1) & (points <= hi).all(axis=1)
        test = np.flatnonzero((shell != s) & box)
        if len(test):
            keep[test] &= mesh.winding_numbers(points[test], own) < 0.5
    return keep


def _stripes(rng: np.random.Generator, n: int, A: float, B: float, margin: float) -> list:
    """Up to ``n`` bands of constant b, 4-10 mm wide, wider than the pattern (so only their
    long sides are edges), ``margin`` apart and away from b = 0 and b = B."""
    out: list[np.ndarray] = []
    pad = 2.0 * A
    for _ in range(n):
        for _ in range(50):
            width = rng.uniform(0.004, 0.010)
            b0 = rng.uniform(margin, B - margin - width)
            if all(b0 > q[2, 1] + margin or b0 + width < q[0, 1] - margin for q in out):
                out.append(
                    np.array([[-pad, b0], [A + pad, b0], [A + pad, b0 + width], [-pad, b0 + width]])
                )
                break
    return out


def object_scene(
    name: str,
    rng: np.random.Generator,
    *,
    segments: int = 96,
    obj2world=None,
    n_stripes: int = 4,
    n_patches: int = 48,
    patch_size: tuple[float, float] = (0.008, 0.025),
    margin: float = 0.003,
    crease_angle: float = math.radians(30.0),
    texel: float = 1e-4,
    base=185,
    background=(60, 60, 60),
    ambient: float = 0.7,
    diffuse: float = 0.3,
    light_direction=(0.3, -0.4, 1.0),
) -> Scene:
    """A generated object (:data:`edgeparts.sim.objects.OBJECTS`) with a patterned texture.

    The body (the surface of revolution) is mapped cylindrically: a = angle from the +y
    direction times the largest radius, b = arc length along the profile (bottom, outer
    wall, rim, inner wall), so the texture covers the bottom and the inside too without
    degenerate triangles; vertices on the seam (+y) are duplicated. The pattern:
    ``n_stripes`` bands of constant b (4-10 mm wide: circles on the body) and up to
    ``n_patches`` rectangles, rotated rectangles and triangles with sides in ``patch_size``,
    none crossing the seam. Handles and spouts are plain.

    Parameters
    ----------
    name : str
        One of ``OBJECTS`` ("goblet", "mug", "teapot", "wine_glass").
    rng : numpy.random.Generator
    segments : int
        Angular divisions of the body (handles and spouts: segments // 4, at least 12).
    obj2world : ndarray of shape (4, 4), optional
    n_stripes, n_patches : int
    patch_size : (float, float), metres
    margin : float
        Gap between painted shapes, and from the seam and the poles, metres.
    crease_angle : float
        Dihedral angle above which a mesh edge is a crease (ground truth, and a shading
        discontinuity), radians in (0, pi).
    texel : float
        Texture resolution, metres per texel.
    base, background : int or (int, int, int)
        Plain texture colour and background colour (grey level or BGR).
    ambient, diffuse : float
        Light coefficients, >= 0.
    light_direction : array_like of shape (3,)
        Direction towards the light, world frame.

    Returns
    -------
    Scene
        ``texture_edges``: the pattern's sides on the body; ``crease_edges``: feature
        edges above ``crease_angle``. Parts inside another shell (the buried ends of a
        handle) are dropped; the curve where a handle meets the body is not included (it
        is not a mesh edge).
    """
    if name not in OBJECTS:
        valid = ", ".join(repr(k) for k in OBJECTS)
        msg = f"Unknown object {name!r}; valid objects are {valid}."
        raise InputError(msg)
    rng = check_rng(rng)
    segments = check_count(segments, "segments")
    n_patches = check_count(n_patches, "n_patches")
    if isinstance(n_stripes, bool) or not isinstance(n_stripes, int) or n_stripes < 0:
        msg = f"Expected n_stripes to be a non-negative integer, got {n_stripes!r}."
        raise InputError(msg)
    margin = check_scalar("margin", margin, "metres")
    lo, hi = (check_scalar("patch_size", s, "metres") for s in patch_size)
    crease = check_scalar("crease_angle", crease_angle, "radians")
    if not crease < math.pi:
        msg = f"Expected crease_angle in (0, pi) radians, got {crease_angle!r}."
        raise InputError(msg)
    texel = check_scalar("texel", texel, "metres")
    T = np.eye(4) if obj2world is None else _transform(obj2world, "obj2world")
    base_colour = _check_colour(base, "base")
    generator = OBJECTS[name]
    if name in ("mug", "teapot"):
        mesh = generator(segments=segments, tube_segments=max(12, segments // 4))  # type: ignore[call-arg]
    else:
        mesh = generator(segments=segments)  # type: ignore[call-arg]
    labels = mesh.shell_labels()
    body, found = -1, None
    for s in range(int(labels.max()) + 1):
        found = revolution_coordinates(mesh.vertices, mesh.faces[labels == s])
        if found is not None:
            body = s
            break
    if found is None:  # pragma: no cover - every generator has a body of revolution
        msg = f"Object {name!r} has no surface of revolution to texture."
        raise InputError(msg)
    ab_body, A, B = found
    polygons = _stripes(rng, n_stripes, A, B, margin)
    polygons += random_polygons(
        rng, (0.0, 0.0, A, B), n_patches, (lo, max(lo, hi)), margin, polygons
    )
    colours = random_colours(rng, len(polygons), round(float(np.mean(base_colour))))
    texture = paint_polygons((A, B), texel, polygons, colours, base_colour)

    tri = mesh.vertices[mesh.faces]
    in_body = labels == body
    uvs = np.broadcast_to(texture.plain_uv, (*tri.shape[:2], 2)).copy()
    uvs[in_body] = texture.uv(ab_body)
    normals = smooth_normals(mesh.vertices, mesh.faces, crease)
    tex_edges, _ = map_texture_edges(tri[in_body], uvs[in_body], texture.edges_uv)
    shell = np.full(len(tex_edges), body)
    tex_edges = tex_edges[_outside_other_shells(mesh, labels, tex_edges.mean(axis=1), shell)]
    pairs = crease_edges(mesh.vertices, mesh.faces, crease)
    vertex_shell = np.zeros(len(mesh.vertices), dtype=np.int64)
    vertex_shell[mesh.faces.ravel()] = np.repeat(labels, 3)
    creases = mesh.vertices[pairs]
    creases = creases[
        _outside_other_shells(mesh, labels, creases.mean(axis=1), vertex_shell[pairs[:, 0]])
    ]
    textured = TexturedMesh(name, _apply(T, tri), _apply(T, normals, 0.0), uvs, texture.image)
    return Scene(
        name,
        (textured,),
        _apply(T, tex_edges),
        _apply(T, creases),
        _check_colour(background, "background"),
        ambient=check_scalar("ambient", ambient, "coefficient", allow_zero=True),
        diffuse=check_scalar("diffuse", diffuse, "coefficient", allow_zero=True),
        light_direction=tuple(_vector(light_direction, "light_direction").tolist()),
    )
