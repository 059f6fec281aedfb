"""Procedural textures whose edges are known: painted polygons, UV maps, mesh features.

The scenes of :mod:`edgeparts.sim.scenes` (rendered by :mod:`edgeparts.sim.render`) are
textured with convex polygons (rectangles, rotated rectangles, triangles, bands) painted on
a plain base colour (:func:`paint_polygons`). Every polygon side is a known segment in
*pattern coordinates* (a, b), metres on the texture: a to the right, b down the image.
Mapped through a mesh's UV coordinates (:func:`revolution_coordinates`), each side becomes
a set of exact 3D segments, one per triangle it crosses (:func:`map_texture_edges`): the
renderer interpolates UV affinely (perspective-correct) inside a triangle, so the preimage
of a UV segment inside a triangle is the straight 3D segment between the barycentric images
of its ends. Creases (mesh edges bending by more than a threshold, and open borders;
:func:`crease_edges`) are the other ground-truth edges.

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

# fmt: off
__all__ = [
    "Texture", "crease_edges", "map_texture_edges", "paint_polygons", "random_colours",
    "random_polygons", "revolution_coordinates", "smooth_normals",
]
# fmt: on

_PLAIN_ROWS = 4  # rows of plain base colour under the pattern, for untextured faces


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
