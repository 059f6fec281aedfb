"""Textured stereo scenes rendered with PyBullet's TinyRenderer, with exact ground truth.

For testing and benchmarking stereo edge perception (the paper's real-robot object models
are 3D edge densities from stereo): a planar board or a generated object (mug, goblet, ...)
textured with polygons whose sides are known, rendered by an ideal pinhole stereo rig, with
per-pixel depth, 3D points, normals and segmentation, and the 3D edges as segments.

Cameras
-------
:class:`StereoRender` describes the rig: the final image size, the intrinsics K of the
*final* images, the baseline, a toe-in angle per camera (``verge``) and the supersampling
factor s. Each view is rendered at s times the size with ``K_render`` and averaged over
s x s blocks (anti-aliasing). Pixel centres are at integer coordinates in both images, so a
final pixel u covers the rendered pixels s u ... s u + s - 1 and

    u_small = (u_big + 0.5) / s - 0.5,  fx_small = fx_big / s,  cx_small = (cx_big + 0.5) / s - 0.5

TinyRenderer samples rendered pixel (column c, row r) at window position (c, H - 1 - r)
(anchor tinyrenderer), so the OpenGL projection matrix is built with P[0, 2] = 1 - 2 cx / W and
P[1, 2] = 2 (cy + 1) / H - 1 (rows measured downward). Optical frames are x right, y down,
z forward; ``left2world`` is the pose of the left camera, the right camera is ``baseline``
away along the x axis of the rig (the left camera's x axis when ``verge`` is 0), and with
``verge`` each camera is turned inward by that angle about its y axis.

Ground truth
------------
Depth, points and segmentation are read at the final pixel centres: for odd s at the
centre sample of each s x s block of the rendered buffers, for even s from an extra render
at the final size. The OpenGL depth d is linearised as z = far near / (far - (far - near) d)
(exact to about a micrometre at 0.5 m; TinyRenderer works in float32). Normals are the
normals of the mesh faces the points lie on (searched among the faces near each point),
turned towards the camera. Edges are :attr:`Scene.texture_edges` (the painted polygon sides mapped
through the UV coordinates, see :mod:`edgeparts.sim.textures`) and :attr:`Scene.crease_edges`
(mesh edges bending by more than the crease angle, and open borders). The scenes and their
builders live in :mod:`edgeparts.sim.scenes`; this module re-exports them.

Rendering choices
-----------------
Specular light and shadows are off, so colours do not depend on the viewpoint: boards are
lit by ambient light only (the texture's own colours), objects by ambient plus a Lambertian
term from a light fixed in the world (view-independent), with normals smoothed only across
edges below the crease angle, so creases show as shading steps. TinyRenderer culls faces
seen from behind and does not filter textures (nearest texel); the background is replaced
by a uniform colour. Images are uint8 BGR (OpenCV order, ``encoding = "bgr8"``).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pybullet
from scipy.spatial import cKDTree

from edgeparts.errors import InputError
from edgeparts.geometry import (
    check_count,
    check_directions,
    check_positions,
    check_scalar,
    check_transform,
    invert_transforms,
)
from edgeparts.sim.scenes import (
    EdgeKind,
    Scene,
    TexturedMesh,
    _subdivide,
    _vector,
    board_scene,
    board_scene_from_polygons,
    object_scene,
)

# fmt: off
__all__ = [
    "EdgeKind", "Scene", "SceneRenderer", "StereoFrame", "StereoRender", "TexturedMesh", "View",
    "board_scene", "board_scene_from_polygons", "edge_ground_truth", "look_at", "object_scene",
    "render_stereo", "visible_edge_samples",
]
# fmt: on

_GL_FROM_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])


def look_at(target, eye, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose of a camera at ``eye`` looking at ``target`` (optical frame: x right, y down).

    Parameters
    ----------
    target, eye : array_like of shape (3,), metres, world frame
    up : array_like of shape (3,)
        World direction that appears up in the image (-y of the camera) as far as possible.

    Returns
    -------
    ndarray of shape (4, 4)
        ``cam2world``.
    """
    target, eye, up = _vector(target, "target"), _vector(eye, "eye"), _vector(up, "up")
    z = target - eye
    if not np.linalg.norm(z) > 0.0:
        msg = f"Expected eye and target to differ, got both {eye.tolist()}."
        raise InputError(msg)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if not np.linalg.norm(x) > 1e-9 * max(1.0, float(np.linalg.norm(up))):
        msg = f"Expected up {up.tolist()} not parallel to the viewing direction {z.tolist()}."
        raise InputError(msg)
    x /= np.linalg.norm(x)
    cam2world = np.eye(4)
    cam2world[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    cam2world[:3, 3] = eye
    return cam2world


def _finite(value: object, name: str, unit: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        msg = f"Expected {name} to be a finite number ({unit}), got {value!r}."
        raise InputError(msg)
    return x


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return T


@dataclass(frozen=True)
class StereoRender:
    """An ideal (distortion-free) pinhole stereo rig rendered with supersampling.

    Parameters
    ----------
    width, height : int
        Final image size, pixels.
    fx : float
        Focal length of the final images, pixels.
    fy : float, optional
        Defaults to ``fx``.
    cx, cy : float, optional
        Principal point of the final images, pixels (pixel centres at integers); defaults
        to the image centre ((width - 1) / 2, (height - 1) / 2).
    baseline : float
        Distance between the camera centres, metres, > 0.
    supersample : int
        Rendering factor s >= 1; each final pixel averages s x s rendered pixels.
    verge : float
        Toe-in of each camera about its y axis, radians, |verge| < pi/4 (0: parallel).
    near, far : float
        Clipping distances, metres, 0 < near < far; nothing beyond ``far`` is rendered.
    """

    width: int = 640
    height: int = 480
    fx: float = 650.0
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    baseline: float = 0.09
    supersample: int = 3
    verge: float = 0.0
    near: float = 0.05
    far: float = 5.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "width", check_count(self.width, "width"))
        set_(self, "height", check_count(self.height, "height"))
        set_(self, "supersample", check_count(self.supersample, "supersample"))
        set_(self, "fx", check_scalar("fx", self.fx, "pixels"))
        set_(self, "fy", check_scalar("fy", self.fx if self.fy is None else self.fy, "pixels"))
        for name, default in (("cx", 0.5 * (self.width - 1)), ("cy", 0.5 * (self.height - 1))):
            value = getattr(self, name)
            set_(self, name, default if value is None else _finite(value, name, "pixels"))
        set_(self, "baseline", check_scalar("baseline", self.baseline, "metres"))
        verge = _finite(self.verge, "verge", "radians")
        if not abs(verge) < math.pi / 4:
            msg = f"Expected verge in (-pi/4, pi/4) radians, got {self.verge!r}."
            raise InputError(msg)
        set_(self, "verge", verge)
        set_(self, "near", check_scalar("near", self.near, "metres"))
        set_(self, "far", check_scalar("far", self.far, "metres"))
        if not self.far > self.near:
            msg = f"Expected far > near, got near {self.near} and far {self.far}."
            raise InputError(msg)

    def _k(self, scale: int) -> np.ndarray:
        fy = self.fx if self.fy is None else self.fy
        cx = 0.5 * (self.width - 1) if self.cx is None else self.cx
        cy = 0.5 * (self.height - 1) if self.cy is None else self.cy
        s = float(scale)
        return np.array(
            [
                [self.fx * s, 0.0, s * (cx + 0.5) - 0.5],
                [0.0, fy * s, s * (cy + 0.5) - 0.5],
                [0, 0, 1],
            ]
        )

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name
        """Intrinsics of the final images, ndarray of shape (3, 3), pixels."""
        return self._k(1)

    @property
    def K_render(self) -> np.ndarray:  # noqa: N802
        """Intrinsics of the supersampled renders, ndarray of shape (3, 3), pixels."""
        return self._k(self.supersample)

    @property
    def left2rig(self) -> np.ndarray:
        """Left camera -> rig frame (origin midway between the cameras), (4, 4)."""
        T = _rot_y(self.verge)
        T[0, 3] = -0.5 * self.baseline
        return T

    @property
    def right2rig(self) -> np.ndarray:
        """Right camera -> rig frame, (4, 4)."""
        T = _rot_y(-self.verge)
        T[0, 3] = 0.5 * self.baseline
        return T

    @property
    def left2right(self) -> np.ndarray:
        """Left optical frame -> right optical frame, (4, 4); (-baseline, 0, 0) for verge 0."""
        return invert_transforms(self.right2rig) @ self.left2rig

    def right2world(self, left2world) -> np.ndarray:
        """Pose (4, 4) of the right camera for the left camera pose ``left2world`` (4, 4)."""
        return check_transform(left2world, "left2world") @ invert_transforms(self.left2right)

    def look_at(self, target, eye, up=(0.0, 0.0, 1.0)) -> np.ndarray:
        """``left2world`` of the rig centred at ``eye`` with its axis towards ``target``.

        The rig frame is :func:`look_at` (target, eye, up); the left camera sits half a
        baseline to its left, turned inward by ``verge`` (the optical axes of a verged rig
        cross at baseline / (2 tan verge) in front of ``eye``).
        """
        return look_at(target, eye, up) @ self.left2rig


# --- ground truth queries ---------------------------------------------------------------


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.einsum("...i,...i->...", p - a, ab) / np.maximum(
        np.einsum("...i,...i->...", ab, ab), 1e-300
    )
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def edge_ground_truth(
    scene: Scene, positions, directions, kind: str | EdgeKind = "all"
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and angle from candidate 3D edge primitives to the nearest true edge.

    Parameters
    ----------
    scene : Scene
    positions : array_like of shape (n, 3), metres, world frame
    directions : array_like of shape (n, 3), unit (axial)
    kind : {"all", "texture", "crease"}
        Which ground-truth edges to compare with.

    Returns
    -------
    distance : ndarray of shape (n,), metres
        Euclidean distance to the nearest ground-truth segment (exact).
    angle : ndarray of shape (n,), radians in [0, pi/2]
        Axial angle between each direction and the tangent of that nearest segment.
    """
    if not isinstance(scene, Scene):
        msg = f"Expected scene to be an edgeparts.sim.render.Scene, got {type(scene).__name__}."
        raise InputError(msg)
    p = check_positions(positions, "positions")
    d = check_directions(directions, "directions")
    if len(d) != len(p):
        msg = f"Expected as many directions as positions ({len(p)}), got {len(d)}."
        raise InputError(msg)
    segments = scene.edges(kind)
    if len(segments) == 0:
        msg = f"Scene {scene.name!r} has no {EdgeKind.parse(kind).value} edges to compare with."
        raise InputError(msg)
    if len(p) == 0:
        return np.zeros(0), np.zeros(0)
    step = 2e-3
    pieces, tangents = _subdivide(segments, step, centres=False)
    half = 0.5 * float(np.linalg.norm(pieces[:, 1] - pieces[:, 0], axis=1).max())
    mid = pieces.mean(axis=1)
    tree = cKDTree(mid)
    d0, _ = tree.query(p)
    # every piece that can be nearer than the nearest centre has its centre within d0 + half
    lists = tree.query_ball_point(p, d0 + half + 1e-12)
    counts = np.array([len(x) for x in lists])
    rows = np.repeat(np.arange(len(p)), counts)
    cols = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    dist = _point_segment_distance(p[rows], pieces[cols, 0], pieces[cols, 1])
    order = np.lexsort((dist, rows))
    first = np.r_[0, np.cumsum(counts)[:-1]]
    best = cols[order[first]]
    distance = dist[order[first]]
    cosine = np.abs(np.einsum("ij,ij->i", d, tangents[best]))
    return distance, np.arccos(np.clip(cosine, 0.0, 1.0))


# --- rendering --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class View:
    """One rendered camera image with per-pixel ground truth.

    Attributes
    ----------
    image : ndarray of shape (h, w, 3), uint8, BGR
    depth : ndarray of shape (h, w), metres
        z in the camera's optical frame at each pixel centre; inf on the background.
    points : ndarray of shape (h, w, 3), metres, camera optical frame; NaN on the background
    normals : ndarray of shape (h, w, 3), unit, camera optical frame, facing the camera;
        NaN on the background
    segmentation : ndarray of shape (h, w), int64
        Index of the scene mesh seen at each pixel centre, -1 for the background.
    K : ndarray of shape (3, 3)
    cam2world : ndarray of shape (4, 4)
    """

    image: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    cam2world: np.ndarray

    def __post_init__(self) -> None:
        for name in ("K", "cam2world"):
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=np.float64))
        for name in ("image", "depth", "points", "normals", "segmentation", "K", "cam2world"):
            getattr(self, name).flags.writeable = False

    @property
    def mask(self) -> np.ndarray:
        """Pixels whose centre sees the scene (not the background), ndarray (h, w) bool."""
        return self.segmentation >= 0


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """A rendered stereo pair: :class:`View` per camera plus the rig geometry.

    The flat attributes (``left``, ``depth_left``, ``points_right`` ...) are those of the two
    views; points and normals are in each camera's own optical frame.
    """

    left_view: View
    right_view: View
    baseline: float
    left2right: np.ndarray
    encoding: ClassVar[str] = "bgr8"

    left = property(lambda self: self.left_view.image, doc="Left image (h, w, 3), uint8 BGR.")
    right = property(lambda self: self.right_view.image, doc="Right image (h, w, 3), uint8 BGR.")
    depth_left = property(lambda self: self.left_view.depth, doc="Left depth (h, w), metres.")
    depth_right = property(lambda self: self.right_view.depth, doc="Right depth (h, w), metres.")
    points_left = property(lambda self: self.left_view.points, doc="(h, w, 3), left frame.")
    points_right = property(lambda self: self.right_view.points, doc="(h, w, 3), right frame.")
    normals_left = property(lambda self: self.left_view.normals, doc="(h, w, 3), left frame.")
    normals_right = property(lambda self: self.right_view.normals, doc="(h, w, 3), right frame.")
    segmentation_left = property(lambda self: self.left_view.segmentation, doc="(h, w) int64.")
    segmentation_right = property(lambda self: self.right_view.segmentation, doc="(h, w).")
    mask_left = property(lambda self: self.left_view.mask, doc="Scene pixels (h, w), left.")
    mask_right = property(lambda self: self.right_view.mask, doc="Scene pixels (h, w), right.")
    K = property(lambda self: self.left_view.K, doc="Intrinsics (3, 3) of both cameras.")
    left2world = property(lambda self: self.left_view.cam2world, doc="Left pose (4, 4).")
    right2world = property(lambda self: self.right_view.cam2world, doc="Right pose (4, 4).")


def _projection(K: np.ndarray, width: int, height: int, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix (row-major 4x4) matching K under TinyRenderer's sampling."""
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * K[0, 0] / width
    P[0, 2] = 1.0 - 2.0 * K[0, 2] / width
    P[1, 1] = 2.0 * K[1, 1] / height
    P[1, 2] = 2.0 * (K[1, 2] + 1.0) / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def _face_index(mesh: TexturedMesh) -> tuple[cKDTree, np.ndarray, np.ndarray]:
    """A k-d tree of the face centroids, the planes (m, 4, 4) of each face (its own plane,
    then its three sides as in-plane inward planes, unit normals) and the face normals."""
    tri = mesh.triangles
    n = mesh.face_normals()
    planes = np.zeros((len(tri), 4, 4))
    planes[:, 0, :3] = n
    planes[:, 0, 3] = -np.einsum("ij,ij->i", n, tri[:, 0])
    for i in range(3):
        a, b = tri[:, i], tri[:, (i + 1) % 3]
        m = np.cross(n, b - a)
        m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
        planes[:, i + 1, :3] = m
        planes[:, i + 1, 3] = -np.einsum("ij,ij->i", m, a)
    return cKDTree(tri.mean(axis=1)), planes, n


def _disconnect(client: int) -> None:
    if pybullet.isConnected(physicsClientId=client):
        pybullet.disconnect(physicsClientId=client)


class SceneRenderer:
    """A private PyBullet DIRECT client holding one scene, for rendering many views.

    Loading a scene (meshes and textures) takes about 0.1-0.3 s, so rendering many views
    of one scene through one renderer saves that per view. Use it as a context manager
    (or call :meth:`close`; the client is also disconnected when the renderer is garbage
    collected)::

        with SceneRenderer(scene) as renderer:
            frame = renderer.render_stereo(rig, left2world)

    Parameters
    ----------
    scene : Scene
    """

    def __init__(self, scene: Scene) -> None:
        if not isinstance(scene, Scene):
            msg = f"Expected scene to be an edgeparts.sim.render.Scene, got {type(scene).__name__}."
            raise InputError(msg)
        self.scene = scene
        cid = pybullet.connect(pybullet.DIRECT)
        if cid < 0:  # pragma: no cover - DIRECT never fails to connect
            msg = "PyBullet could not open a DIRECT client."
            raise InputError(msg)
        self._client: int | None = cid
        self._finalizer = weakref.finalize(self, _disconnect, cid)
        try:
            self._body_to_mesh = self._load()
        except BaseException:
            self.close()
            raise
        self._trees = [_face_index(mesh) for mesh in scene.meshes]

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        self._client = None
        self._finalizer()

    def set_light(self, direction: tuple[float, float, float] | np.ndarray) -> None:
        """Point the scene's light elsewhere, keeping its meshes and textures loaded.

        The light only enters each capture, so the views rendered after this are those of
        a new renderer of ``dataclasses.replace(scene, light_direction=direction)``,
        without loading the scene again (and without the memory that opening and closing
        PyBullet clients leaves behind: about 20 MB per client on the recorder's scenes).

        Parameters
        ----------
        direction : array_like of shape (3,)
            Towards the light, world frame; non-zero (normalised as :class:`Scene` does).
        """
        self.scene = dataclasses.replace(
            self.scene, light_direction=tuple(np.asarray(direction, dtype=np.float64).tolist())
        )

    def _load(self) -> np.ndarray:
        cid = self._client
        body_to_mesh = []
        with tempfile.TemporaryDirectory(prefix="edgeparts-render-") as tmp:
            for k, mesh in enumerate(self.scene.meshes):
                m = len(mesh.triangles)
                visual = pybullet.createVisualShape(
                    pybullet.GEOM_MESH,
                    vertices=mesh.triangles.reshape(-1, 3).tolist(),
                    indices=list(range(3 * m)),
                    normals=mesh.normals.reshape(-1, 3).tolist(),
                    uvs=mesh.uvs.reshape(-1, 2).tolist(),
                    rgbaColor=[1.0, 1.0, 1.0, 1.0],
                    physicsClientId=cid,
                )
                body = pybullet.createMultiBody(
                    baseMass=0.0, baseVisualShapeIndex=visual, physicsClientId=cid
                )
                path = Path(tmp) / f"texture{k}.bmp"
                if not cv2.imwrite(str(path), np.ascontiguousarray(mesh.texture)):
                    msg = f"Cannot write the texture of mesh {mesh.name!r} to {path}."
                    raise InputError(msg)
                texture = pybullet.loadTexture(str(path), physicsClientId=cid)
                if texture < 0:
                    msg = f"PyBullet cannot load the texture of mesh {mesh.name!r}."
                    raise InputError(msg)
                pybullet.changeVisualShape(
                    body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=cid
                )
                body_to_mesh.append((body, k))
        table = np.full(max(b for b, _ in body_to_mesh) + 2, -1, dtype=np.int64)
        for body, k in body_to_mesh:
            table[body] = k
        return table

    def _capture(
        self, rig: StereoRender, cam2world: np.ndarray, scale: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render at ``scale`` times the final size: RGB uint8, OpenGL depth, mesh index."""
        if self._client is None:
            msg = "This SceneRenderer is closed; create a new one."
            raise InputError(msg)
        w, h = rig.width * scale, rig.height * scale
        view = _GL_FROM_OPTICAL @ invert_transforms(cam2world)
        proj = _projection(rig._k(scale), w, h, rig.near, rig.far)
        scene = self.scene
        _, _, rgba, depth, seg = pybullet.getCameraImage(
            w,
            h,
            viewMatrix=view.T.ravel().tolist(),
            projectionMatrix=proj.T.ravel().tolist(),
            renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=list(scene.light_direction),
            lightColor=[1.0, 1.0, 1.0],
            lightAmbientCoeff=scene.ambient,
            lightDiffuseCoeff=scene.diffuse,
            lightSpecularCoeff=0.0,
            shadow=0,
            physicsClientId=self._client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[..., :3]
        table = self._body_to_mesh
        body = np.clip(np.asarray(seg).reshape(h, w), -1, len(table) - 1)
        return rgb, np.asarray(depth).reshape(h, w), table[body]

    def _normals(self, world: np.ndarray, mesh: np.ndarray) -> np.ndarray:
        """Unit normals (n, 3) of the faces that the world points (n, 3) lie on.

        Among the faces with the 16 nearest centroids, the one minimising |distance to its
        plane| + (distance outside its border, in the plane) is taken; points for which that
        exceeds 20 um (their face was not a candidate: long thin triangles) are searched
        again among 256 candidates, then among all faces.
        """
        out = np.full(world.shape, np.nan)
        for k, (tree, planes, face_n) in enumerate(self._trees):
            sel = np.flatnonzero(mesh == k)
            if not len(sel):
                continue
            p1 = np.c_[world[sel], np.ones(len(sel))]
            best = np.zeros(len(sel), dtype=np.int64)
            score = np.full(len(sel), np.inf)
            todo = np.arange(len(sel))
            for kk in (16, 256, len(planes)):
                kk = min(kk, len(planes))
                step = max(1, 4_000_000 // (16 * kk))
                for s in range(0, len(todo), step):
                    rows = todo[s : s + step]
                    if kk < len(planes):
                        idx = tree.query(p1[rows, :3], k=kk)[1].reshape(len(rows), kk)
                        vals = np.einsum("nkij,nj->nki", planes[idx], p1[rows])
                    else:
                        idx = np.broadcast_to(np.arange(kk), (len(rows), kk))
                        vals = np.einsum("kij,nj->nki", planes, p1[rows])
                    sc = np.abs(vals[..., 0]) + np.maximum(0.0, -vals[..., 1:].min(axis=-1))
                    j = np.argmin(sc, axis=1)
                    best[rows] = idx[np.arange(len(rows)), j]
                    score[rows] = sc[np.arange(len(rows)), j]
                todo = todo[score[todo] > 2e-5]
                if not len(todo) or kk == len(planes):
                    break
            out[sel] = face_n[best]
        return out

    def render_view(self, rig: StereoRender, cam2world) -> View:
        """Render the scene from one camera of ``rig`` with pose ``cam2world`` (4, 4)."""
        if not isinstance(rig, StereoRender):
            msg = f"Expected rig to be a StereoRender, got {type(rig).__name__}."
            raise InputError(msg)
        T = check_transform(cam2world, "cam2world")
        s = rig.supersample
        rgb, d_big, mesh_big = self._capture(rig, T, s)
        rgb = rgb.copy()
        rgb[mesh_big < 0] = self.scene.background[::-1]
        h, w = rig.height, rig.width
        if s > 1:  # integer-factor INTER_AREA is the exact block mean, rounded
            rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
        image = np.ascontiguousarray(rgb[..., ::-1])
        if s % 2:
            c = s // 2
            d, mesh = d_big[c::s, c::s].astype(np.float64), mesh_big[c::s, c::s].copy()
        else:
            _, d32, mesh = self._capture(rig, T, 1)
            d = d32.astype(np.float64)
        near, far = rig.near, rig.far
        z = np.full((h, w), np.inf)
        fg = mesh >= 0
        z[fg] = far * near / (far - (far - near) * d[fg])
        K = rig.K
        v, u = np.nonzero(fg)
        y = (v - K[1, 2]) / K[1, 1]
        x = (u - K[0, 2]) / K[0, 0]
        cam = np.stack([x, y, np.ones_like(x)], axis=1) * z[fg][:, None]
        points = np.full((h, w, 3), np.nan)
        normals = np.full((h, w, 3), np.nan)
        points[fg] = cam
        if len(cam):
            world = cam @ T[:3, :3].T + T[:3, 3]
            n_cam = self._normals(world, mesh[fg]) @ T[:3, :3]
            flip = np.einsum("ij,ij->i", n_cam, cam) > 0.0
            n_cam[flip] *= -1.0
            normals[fg] = n_cam
        return View(image, z, points, normals, mesh, K, T)

    def render_stereo(self, rig: StereoRender, left2world) -> StereoFrame:
        """Render both cameras of ``rig`` with the left camera at ``left2world`` (4, 4)."""
        if not isinstance(rig, StereoRender):
            msg = f"Expected rig to be a StereoRender, got {type(rig).__name__}."
            raise InputError(msg)
        left = check_transform(left2world, "left2world")
        right = rig.right2world(left)
        return StereoFrame(
            self.render_view(rig, left), self.render_view(rig, right), rig.baseline, rig.left2right
        )


def render_stereo(scene: Scene, rig: StereoRender, left2world) -> StereoFrame:
    """Render a stereo pair of ``scene`` in a private PyBullet client (opened and closed).

    Parameters
    ----------
    scene : Scene
    rig : StereoRender
    left2world : ndarray of shape (4, 4)
        Pose of the left camera's optical frame.

    Returns
    -------
    StereoFrame
    """
    with SceneRenderer(scene) as renderer:
        return renderer.render_stereo(rig, left2world)


def visible_edge_samples(
    scene: Scene, frame: StereoFrame, spacing: float = 5e-4, tolerance: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth edge samples that both cameras of ``frame`` see.

    A sample is visible in a view if it projects inside the image in front of the camera
    and lies within ``tolerance`` of the surface seen at the nearest pixel centre: the
    plane through that pixel's point with its normal, intersected with the sample's ray
    (so grazing surfaces are judged as fairly as frontal ones).

    Parameters
    ----------
    scene : Scene
    frame : StereoFrame
        A frame rendered from ``scene``.
    spacing : float
        Sample spacing along the edges, metres.
    tolerance : float
        Depth tolerance, metres.

    Returns
    -------
    points : ndarray of shape (n, 3), metres, world frame
    tangents : ndarray of shape (n, 3), unit
    """
    spacing = check_scalar("spacing", spacing, "metres")
    tolerance = check_scalar("tolerance", tolerance, "metres")
    points, tangents = scene.edge_samples(spacing)
    keep = np.ones(len(points), bool)
    for view in (frame.left_view, frame.right_view):
        T = invert_transforms(view.cam2world)
        cam = points @ T[:3, :3].T + T[:3, 3]
        front = cam[:, 2] > 0
        ray = cam / np.where(front, cam[:, 2], 1.0)[:, None]
        uv = ray @ view.K.T
        h, w = view.depth.shape
        col, row = np.rint(uv[:, 0]), np.rint(uv[:, 1])
        inside = front & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        ci = np.where(inside, col, 0).astype(np.int64)
        ri = np.where(inside, row, 0).astype(np.int64)
        seen = view.points[ri, ci]
        n = view.normals[ri, ci]
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.einsum("ij,ij->i", n, seen) / np.einsum("ij,ij->i", n, ray)
            keep &= inside & (np.abs(z - cam[:, 2]) < tolerance)
    return points[keep], tangents[keep]
