"""Textured scenes whose edges are known: a painted board or object, with 3D ground truth.

A :class:`Scene` is what :mod:`edgeparts.sim.render` renders: textured triangle meshes
(:class:`TexturedMesh`) in the world frame with their ground-truth edges, the painted
texture edges mapped onto the surfaces and the mesh creases. :func:`board_scene` and
:func:`board_scene_from_polygons` build a flat board, :func:`object_scene` a generated
object (:data:`edgeparts.sim.objects.OBJECTS`); the patterns and UV maps come from
:mod:`edgeparts.sim.textures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import (
    check_count,
    check_positions,
    check_rng,
    check_scalar,
    check_transform,
)
from edgeparts.sim.objects import OBJECTS, Mesh
from edgeparts.sim.textures import (
    crease_edges,
    map_texture_edges,
    paint_polygons,
    random_colours,
    random_polygons,
    revolution_coordinates,
    smooth_normals,
)

# fmt: off
__all__ = [
    "EdgeKind", "Scene", "TexturedMesh", "board_scene", "board_scene_from_polygons",
    "object_scene",
]
# fmt: on


def _vector(x: object, name: str) -> np.ndarray:
    """Validate one finite 3-vector and return it as float64 of shape (3,)."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (3,):
        msg = f"Expected {name} with shape (3,), got {arr.shape}."
        raise InputError(msg)
    return check_positions(arr[None], name)[0]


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
    T = np.eye(4) if board2world is None else check_transform(board2world, "board2world")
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
    object2world=None,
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
    none crossing the seam. Handles, spouts and the knife's blade are plain.

    Parameters
    ----------
    name : str
        One of ``OBJECTS`` ("goblet", "mug", "teapot", "wine_glass", "pan", "knife").
    rng : numpy.random.Generator
    segments : int
        Angular divisions of the body (handles and spouts: segments // 4, at least 12).
    object2world : ndarray of shape (4, 4), optional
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
    T = np.eye(4) if object2world is None else check_transform(object2world, "object2world")
    base_colour = _check_colour(base, "base")
    generator = OBJECTS[name]
    if name in ("knife", "mug", "pan", "teapot"):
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
