"""Surface points with normals of object meshes: sampled from the triangles or rendered.

Two sources of the surface data v_o of an object model:

- :func:`sample_surface` draws points uniformly by area on the exposed surface, with the face
  normals or with the paper's PCA normals (from the 16 nearest neighbours).
- :func:`rendered_points` renders depth images from virtual cameras with PyBullet's
  TinyRenderer and back-projects them: what a depth sensor around the object would see.

Normals
-------
PCA normals from k nearest neighbours fail on thin walls: when the neighbourhood radius
approaches the wall thickness, the neighbours come from both faces of the wall and the
plane fit tilts. On the goblet (4 mm wall) the median error is about 23 deg at 10k points
and 1.2 deg at 50k (anchors.toml). Orienting them "away from the centroid" flips 40-48 % of the
normals of a vessel (the inner wall faces the axis), so sampled normals are oriented by the
face they came from and rendered normals towards the camera.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet
from scipy.spatial import cKDTree

from edgeparts.errors import Choice, InputError
from edgeparts.geometry import check_count, check_rng, check_scalar
from edgeparts.sim.objects import Mesh, add_to_world

__all__ = ["NormalSource", "pca_normals", "rendered_points", "sample_surface"]


class NormalSource(Choice):
    """Where the normals of :func:`sample_surface` come from."""

    MESH = "mesh"
    PCA = "pca"

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("normal source", "sources")


def _check_mesh(mesh: object) -> Mesh:
    if not isinstance(mesh, Mesh):
        msg = f"Expected mesh to be an edgeparts.sim.objects.Mesh, got {type(mesh).__name__}."
        raise InputError(msg)
    if len(mesh.faces) == 0 or not mesh.area > 0.0:
        msg = f"Expected mesh {mesh.name!r} to have faces with a positive area."
        raise InputError(msg)
    return mesh


def pca_normals(points: np.ndarray, k: int = 16) -> np.ndarray:
    """Unoriented unit normals from the covariance of the ``k`` nearest neighbours.

    Parameters
    ----------
    points : ndarray of shape (n, 3), metres
    k : int
        Neighbourhood size including the point itself, 3 <= k <= n.

    Returns
    -------
    ndarray of shape (n, 3)
        The eigenvector of the smallest eigenvalue of each neighbourhood's covariance;
        the sign is arbitrary.
    """
    k = check_count(k, "k")
    if not 3 <= k <= len(points):
        msg = f"Expected k in [3, {len(points)}] (the number of points), got {k}."
        raise InputError(msg)
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx]
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    return np.linalg.eigh(cov)[1][:, :, 0]


def _face_status(mesh: Mesh, labels: np.ndarray) -> np.ndarray:
    """Per face: 1 outside every other shell, 0 inside one, -1 possibly crossed by one.

    Every point of a triangle lies within its reach (largest centroid-to-corner distance) of
    its centroid, so a face whose bounding sphere meets the bounding sphere of no triangle of
    shell s is not crossed by s: it is wholly inside or outside s, decided by the winding
    number at its centroid.
    """
    tri = mesh.vertices[mesh.faces]
    centroid = tri.mean(axis=1)
    reach = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    status = np.ones(len(tri), dtype=np.int64)
    for s in range(int(labels.max()) + 1):
        faces = np.flatnonzero(labels == s)
        lo = (centroid[faces] - reach[faces, None]).min(axis=0)
        hi = (centroid[faces] + reach[faces, None]).max(axis=0)
        near = (labels != s) & (status != 0)
        near &= (centroid + reach[:, None] >= lo).all(axis=1)
        near &= (centroid - reach[:, None] <= hi).all(axis=1)
        cand = np.flatnonzero(near)
        if not len(cand):
            continue
        pairs = cKDTree(centroid[cand]).sparse_distance_matrix(
            cKDTree(centroid[faces]),
            float(reach[cand].max() + reach[faces].max()),
            output_type="ndarray",
        )
        hit = pairs["v"] <= reach[cand[pairs["i"]]] + reach[faces[pairs["j"]]]
        crossed = np.zeros(len(cand), bool)
        crossed[pairs["i"][hit]] = True
        status[cand[crossed]] = -1
        whole = cand[~crossed]
        inside = mesh.winding_numbers(centroid[whole], faces) > 0.5
        status[whole[inside]] = 0
    return status


def _exposed(mesh: Mesh, points: np.ndarray, shell: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Mask of the points (on shell ``shell`` (n,)) that lie inside no other shell."""
    keep = np.ones(len(points), bool)
    for s in range(int(labels.max()) + 1):
        faces = np.flatnonzero(labels == s)
        corners = mesh.vertices[mesh.faces[faces]].reshape(-1, 3)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        test = np.flatnonzero(
            (shell != s) & keep & (points >= lo).all(axis=1) & (points <= hi).all(axis=1)
        )
        if len(test):
            keep[test] = mesh.winding_numbers(points[test], faces) < 0.5
    return keep


def sample_surface(
    mesh: Mesh,
    n: int,
    rng: np.random.Generator,
    *,
    normals: str | NormalSource = "mesh",
    k: int = 16,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw points uniformly by area on the exposed surface of ``mesh``, with outward normals.

    Triangles are drawn with probability proportional to their area and a point uniformly in
    each (barycentric square-root trick). On a union of interpenetrating shells, points inside
    another shell (the buried ends of a handle, the wall inside it) are rejected and drawn
    again, so the points are uniform on the visible surface.

    Parameters
    ----------
    mesh : Mesh
    n : int
        Number of points, >= 1.
    rng : numpy.random.Generator
    normals : {"mesh", "pca"}
        "mesh": the normal of the face each point lies on. "pca": the paper's estimate,
        the smallest principal axis of the ``k`` nearest sampled points, flipped to agree
        with the face normal. PCA normals are wrong on thin walls unless the sampling is
        dense (goblet, 4 mm wall: median error about 23 deg at 10k points, 1.2 deg at 50k).
    k : int
        Neighbourhood size of the PCA normals, 3 <= k <= n.

    Returns
    -------
    positions : ndarray of shape (n, 3), metres, object frame
    normals : ndarray of shape (n, 3), unit, outward
    """
    mesh = _check_mesh(mesh)
    n = check_count(n, "n")
    rng = check_rng(rng)
    source = NormalSource.parse(normals)
    if source is NormalSource.PCA and not 3 <= check_count(k, "k") <= n:
        msg = f"Expected k in [3, n = {n}] for PCA normals, got {k}."
        raise InputError(msg)
    areas = mesh.face_areas()
    labels = mesh.shell_labels()
    status = _face_status(mesh, labels) if labels.max() > 0 else np.ones(len(areas), np.int64)
    areas = np.where(status == 0, 0.0, areas)
    cdf = np.cumsum(areas / areas.sum())
    face_normals = mesh.face_normals()
    chunks_p, chunks_f, count = [], [], 0
    while count < n:
        m = n - count if count == 0 else max(64, 2 * (n - count))
        face = np.minimum(np.searchsorted(cdf, rng.random(m), side="right"), len(cdf) - 1)
        r1, r2 = np.sqrt(rng.random(m)), rng.random(m)
        tri = mesh.vertices[mesh.faces[face]]
        w = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
        pts = np.einsum("nk,nki->ni", w, tri)
        test = np.flatnonzero(status[face] < 0)
        if len(test):
            keep = np.ones(m, bool)
            keep[test] = _exposed(mesh, pts[test], labels[face[test]], labels)
            pts, face = pts[keep], face[keep]
        pts, face = pts[: n - count], face[: n - count]
        chunks_p.append(pts)
        chunks_f.append(face)
        count += len(pts)
    positions = np.concatenate(chunks_p)
    face_n = face_normals[np.concatenate(chunks_f)]
    if source is NormalSource.MESH:
        return positions, face_n
    est = pca_normals(positions, k)
    est *= np.where(np.einsum("ij,ij->i", est, face_n) < 0.0, -1.0, 1.0)[:, None]
    return positions, est


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-object transform of a camera at ``eye`` looking at ``target`` (OpenCV axes:
    x right, y down, z forward), z up in the image as far as possible."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    cam2object = np.eye(4)
    cam2object[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    cam2object[:3, 3] = eye
    return cam2object


def rendered_points(
    mesh: Mesh,
    rng: np.random.Generator,
    *,
    n_views: int = 4,
    width: int = 320,
    height: int = 240,
    fov_deg: float = 50.0,
    distance: float = 0.6,
    elevation_deg: tuple[float, float] = (20.0, 70.0),
    k: int = 16,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points and normals a depth camera would see, from views around the object.

    The cameras look at the centre of the bounding box from ``distance``, at azimuths evenly
    spaced after a random offset and elevations drawn uniformly in ``elevation_deg``. Each
    depth image is rendered with TinyRenderer in a private DIRECT client, the OpenGL depth
    buffer d is linearised (z = far near / (far - (far - near) d)) and pixel (c, r) is
    back-projected with the intrinsics that match TinyRenderer's sampling: focal length
    (H/2) / tan(fov/2) px, principal point (W/2, H/2 - 1). Normals come from the PCA of the
    ``k`` nearest points of the same view, flipped towards the camera.

    Parameters
    ----------
    mesh : Mesh
    rng : numpy.random.Generator
    n_views : int
    width, height : int
        Image size, pixels.
    fov_deg : float
        Vertical field of view, degrees.
    distance : float
        Camera to target, metres.
    elevation_deg : (float, float)
        Range of camera elevations above the xy-plane, degrees.
    k : int
        Neighbourhood size of the normals.

    Returns
    -------
    positions : ndarray of shape (p, 3), metres, object frame
    normals : ndarray of shape (p, 3), unit, facing the camera that saw the point
    view_ids : ndarray of shape (p,), int64
        Index of the view of each point, 0 <= id < n_views.
    """
    mesh = _check_mesh(mesh)
    rng = check_rng(rng)
    n_views = check_count(n_views, "n_views")
    width, height = check_count(width, "width"), check_count(height, "height")
    fov = math.radians(check_scalar("fov_deg", fov_deg, "degrees"))
    if not fov < math.pi:
        msg = f"Expected fov_deg below 180 degrees, got {fov_deg!r}."
        raise InputError(msg)
    distance = check_scalar("distance", distance, "metres")
    try:
        lo, hi = (float(e) for e in elevation_deg)
    except (TypeError, ValueError):
        lo, hi = math.nan, math.nan
    if not -90.0 <= lo <= hi <= 90.0:
        msg = f"Expected elevation_deg as (low, high) within [-90, 90], got {elevation_deg!r}."
        raise InputError(msg)
    target = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    radius = float(np.linalg.norm(mesh.vertices - target, axis=1).max())
    if not distance > radius:
        msg = f"Expected distance > {radius:.3f} m (the object's radius), got {distance}."
        raise InputError(msg)
    near, far = max(1e-3, 0.5 * (distance - radius)), distance + radius + 0.1
    azimuths = rng.uniform(0.0, 2.0 * math.pi) + 2.0 * math.pi * np.arange(n_views) / n_views
    elevations = np.radians(rng.uniform(lo, hi, n_views))
    f = 0.5 * height / math.tan(0.5 * fov)
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(cols - 0.5 * width) / f, (rows - (0.5 * height - 1.0)) / f], axis=-1)
    projection = pybullet.computeProjectionMatrixFOV(math.degrees(fov), width / height, near, far)
    out_p, out_n, out_v = [], [], []
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = add_to_world(client, mesh)
        for view, (az, el) in enumerate(zip(azimuths, elevations, strict=True)):
            direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az)])
            eye = target + distance * np.array([*direction, math.sin(el)])
            cam2object = _look_at(eye, target)
            view_matrix = pybullet.computeViewMatrix(
                eye.tolist(), target.tolist(), (-cam2object[:3, 1]).tolist(), physicsClientId=client
            )
            _, _, _, depth, seg = pybullet.getCameraImage(
                width,
                height,
                viewMatrix=view_matrix,
                projectionMatrix=projection,
                renderer=pybullet.ER_TINY_RENDERER,
                physicsClientId=client,
            )
            depth = np.reshape(depth, (height, width))
            mask = (np.reshape(seg, (height, width)) == body) & (depth < 1.0)
            d = depth[mask]
            z = far * near / (far - (far - near) * d)
            cam = np.concatenate([rays[mask] * z[:, None], z[:, None]], axis=1)
            pts = cam @ cam2object[:3, :3].T + cam2object[:3, 3]
            if len(pts) < max(k, 3):
                continue
            nrm = pca_normals(pts, k)
            nrm *= np.where(np.einsum("ij,ij->i", nrm, eye - pts) < 0.0, -1.0, 1.0)[:, None]
            out_p.append(pts)
            out_n.append(nrm)
            out_v.append(np.full(len(pts), view, dtype=np.int64))
    finally:
        pybullet.disconnect(physicsClientId=client)
    if not out_p:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(out_p), np.concatenate(out_n), np.concatenate(out_v)
