"""Tests of edgeparts.sim.render and edgeparts.sim.textures: rendered stereo ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pybullet
import pytest

from edgeparts.errors import InputError
from edgeparts.geometry import matrix_from_rotvec
from edgeparts.sim import render, textures
from edgeparts.sim.render import SceneRenderer, StereoRender

BOARD = (0.2, 0.15)
BASE = 200
# squares (pattern coordinates, metres) at sub-texel offsets, dark except a pure blue one
SQUARES = [
    np.array([a, b]) + 0.006 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) + [0.00123, 0.00071]
    for a in (0.04, 0.08, 0.12, 0.16)
    for b in (0.04, 0.075, 0.11)
]
COLOURS = np.array([[20, 20, 20]] * (len(SQUARES) - 1) + [[255, 0, 0]])  # BGR
TRIANGLE = np.array([[0.02, 0.135], [0.06, 0.125], [0.03, 0.145]])


def board2world() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec([0.35, -0.25, 0.1])
    T[:3, 3] = [0.01, 0.02, 0.0]
    return T


def pattern_to_world(ab: np.ndarray) -> np.ndarray:
    """Reference: the board frame of board_scene_from_polygons, then board2world."""
    local = np.c_[ab[:, 0] - BOARD[0] / 2, BOARD[1] / 2 - ab[:, 1], np.zeros(len(ab))]
    T = board2world()
    return local @ T[:3, :3].T + T[:3, 3]


def project(view: render.View, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.linalg.inv(view.cam2world)
    cam = world @ T[:3, :3].T + T[:3, 3]
    uvw = cam @ view.K.T
    return uvw[:, :2] / uvw[:, 2:], cam


def ray_hit(tri: np.ndarray, origin: np.ndarray, d: np.ndarray) -> tuple[float, int]:
    """Reference: nearest ray-triangle hit (Moller-Trumbore over all triangles)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    t = np.where(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0), t, np.inf)
    k = int(np.argmin(t))
    return float(t[k]), k


@pytest.fixture(scope="module")
def square_board():
    return render.board_scene_from_polygons(
        [*SQUARES, TRIANGLE], np.r_[COLOURS, [[90, 160, 30]]], size=BOARD,
        board2world=board2world(), base=BASE,
    )  # fmt: skip


@pytest.fixture(scope="module")
def board_frame(square_board):
    rig = StereoRender(fx=640.0, cx=322.3, cy=236.8, supersample=3)
    return rig, render.render_stereo(square_board, rig, rig.look_at([0, 0, 0], [0.1, -0.2, 0.4]))


@pytest.fixture(scope="module")
def mug():
    scene = render.object_scene("mug", np.random.default_rng(3))
    rig = StereoRender()
    with SceneRenderer(scene) as renderer:
        left = rig.look_at([0, 0, 0.06], [0.38, -0.15, 0.25])
        frame = renderer.render_stereo(rig, left)
        # the right camera rendered on its own by a rig whose left camera is that camera
        alone = renderer.render_view(StereoRender(baseline=0.5), frame.right2world)
    return scene, rig, frame, alone


# --- rig geometry -----------------------------------------------------------------------


@pytest.mark.parametrize("s", [1, 2, 3, 4])
def test_render_intrinsics_follow_the_downsampling_map(s):
    rig = StereoRender(width=320, height=240, fx=300.0, fy=310.0, cx=150.2, cy=130.7, supersample=s)
    rng = np.random.default_rng(s)
    cam = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(0.3, 1.0, 50)]
    big = cam @ rig.K_render.T
    small = cam @ rig.K.T
    big, small = big[:, :2] / big[:, 2:], small[:, :2] / small[:, 2:]
    np.testing.assert_allclose(small, (big + 0.5) / s - 0.5, atol=1e-12)
    default = StereoRender(width=640, height=480, supersample=s)
    assert default.K[0, 2] == 319.5
    assert default.K[1, 2] == 239.5
    assert default.K[0, 0] == default.K[1, 1] == 650.0


def test_rig_extrinsics_parallel_and_verged():
    rig = StereoRender(baseline=0.09)
    np.testing.assert_allclose(rig.left2right, np.c_[np.eye(4)[:, :3], [-0.09, 0, 0, 1]])
    verge = 0.05
    verged = StereoRender(baseline=0.09, verge=verge)
    left = verged.look_at([0, 0, 0.5], [0, 0, 0], up=(0, -1, 0))  # rig at the origin
    right = verged.right2world(left)
    assert np.linalg.norm(right[:3, 3] - left[:3, 3]) == pytest.approx(0.09, abs=1e-12)
    np.testing.assert_allclose(0.5 * (left[:3, 3] + right[:3, 3]), 0.0, atol=1e-12)
    # the optical axes cross on the rig axis at baseline / (2 tan verge)
    cross = 0.045 / math.tan(verge)
    for T in (left, right):
        t = (cross - T[2, 3]) / T[2, 2]
        np.testing.assert_allclose(T[:3, 3] + t * T[:3, 2], [0, 0, cross], atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(left) @ right, np.linalg.inv(verged.left2right))


def test_look_at_convention():
    eye, target = np.array([0.3, -0.2, 0.4]), np.array([0.01, 0.02, 0.05])
    T = render.look_at(target, eye)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(T[:3, 2], (target - eye) / np.linalg.norm(target - eye))
    assert T[:3, 0] @ [0, 0, 1] == pytest.approx(0.0, abs=1e-12)  # x is horizontal
    assert T[:3, 1] @ [0, 0, 1] < 0.0  # y points down
    np.testing.assert_allclose(T[:3, 3], eye)


# --- images and per-pixel ground truth --------------------------------------------------


def centroid_errors(view: render.View) -> np.ndarray:
    """Intensity centroid of each dark square minus the area centroid of its projection."""
    img = view.image[..., 1].astype(float)
    out = []
    for poly in SQUARES[:-1]:
        uv, _ = project(view, pattern_to_world(poly))
        x, y = uv[:, 0], uv[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cross = x * y1 - x1 * y
        area = cross.sum() / 2
        expected = [((x + x1) * cross).sum() / (6 * area), ((y + y1) * cross).sum() / (6 * area)]
        c0, c1 = int(x.min()) - 3, int(x.max()) + 4
        r0, r1 = int(y.min()) - 3, int(y.max()) + 4
        w = (BASE - img[r0:r1, c0:c1]) / (BASE - 20)  # coverage of the dark square
        gy, gx = np.mgrid[r0:r1, c0:c1]
        out.append([(w * gx).sum() / w.sum() - expected[0], (w * gy).sum() / w.sum() - expected[1]])
    return np.array(out)


def test_rendered_squares_sit_where_K_projects_them(board_frame, square_board):
    _, frame = board_frame
    for view in (frame.left_view, frame.right_view):
        err = centroid_errors(view)
        assert np.abs(err).max() < 0.05  # pixels; a half-pixel convention slip gives 0.33
    # an even factor and another size take the other code path (a 1x geometry render)
    small = StereoRender(width=320, height=240, fx=330.0, cx=161.0, cy=118.4, supersample=4)
    frame4 = render.render_stereo(square_board, small, small.look_at([0, 0, 0], [0.1, -0.2, 0.45]))
    assert np.abs(centroid_errors(frame4.left_view)).max() < 0.05


def test_verged_rig_renders_both_views_consistently(square_board):
    rig = StereoRender(width=320, height=240, fx=330.0, baseline=0.12, verge=0.1, supersample=3)
    eye = np.array([0.1, -0.2, 0.4])
    target = np.zeros(3)
    left = rig.look_at(target, eye)
    frame = render.render_stereo(square_board, rig, left)
    for view in (frame.left_view, frame.right_view):
        assert np.abs(centroid_errors(view)).max() < 0.05
    # the point where the optical axes cross projects onto both principal points
    rig_axis = (target - eye) / np.linalg.norm(target - eye)
    cross = eye + 0.06 / math.tan(0.1) * rig_axis
    for view in (frame.left_view, frame.right_view):
        uv, _ = project(view, cross[None])
        np.testing.assert_allclose(uv[0], rig.K[:2, 2], atol=1e-9)


def test_depth_and_points_match_the_board_plane(board_frame):
    _, frame = board_frame
    for view in (frame.left_view, frame.right_view):
        T = np.linalg.inv(view.cam2world) @ board2world()  # board -> camera
        n, p0 = T[:3, 2], T[:3, 3]
        h, w = view.depth.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(view.K).T
        z = (n @ p0) / (rays @ n)  # ray-plane intersection; rays have z = 1
        hit = (rays * z[..., None]) @ T[:3, :3] - T[:3, :3].T @ p0  # in the board frame
        inside = (np.abs(hit[..., 0]) < BOARD[0] / 2 - 2e-3) & (
            np.abs(hit[..., 1]) < BOARD[1] / 2 - 2e-3
        )
        assert inside.sum() > 20_000
        assert view.mask[inside].all()
        assert np.abs(view.depth[inside] - z[inside]).max() < 2e-5  # metres, at ~0.45 m
        np.testing.assert_allclose(
            view.points[inside], rays[inside] * z[inside][:, None], atol=2e-5
        )
        towards_camera = n if n @ p0 < 0 else -n
        np.testing.assert_allclose(
            view.normals[inside], np.broadcast_to(towards_camera, (inside.sum(), 3)), atol=1e-9
        )


def test_frame_shapes_dtypes_background_and_colour_order(board_frame, square_board):
    rig, frame = board_frame
    assert frame.encoding == "bgr8"
    assert frame.left.shape == frame.right.shape == (480, 640, 3)
    assert frame.left.dtype == np.uint8
    for name in ("depth_left", "depth_right"):
        assert getattr(frame, name).shape == (480, 640)
    for name in ("points_left", "points_right", "normals_left", "normals_right"):
        assert getattr(frame, name).shape == (480, 640, 3)
    assert frame.baseline == 0.09
    np.testing.assert_allclose(frame.K, rig.K)
    np.testing.assert_allclose(frame.left2right, rig.left2right)
    np.testing.assert_allclose(
        np.linalg.inv(frame.right2world) @ frame.left2world, rig.left2right, atol=1e-12
    )
    bg = ~frame.mask_left
    assert bg.sum() > 10_000
    assert np.isinf(frame.depth_left[bg]).all()
    assert np.isnan(frame.points_left[bg]).all()
    assert np.isnan(frame.normals_left[bg]).all()
    assert (frame.segmentation_left[bg] == -1).all()
    assert (frame.segmentation_left[~bg] == 0).all()
    # far from the board, the background is exactly the scene's colour
    ys, xs = np.nonzero(frame.mask_left)
    corner = frame.left[: max(1, ys.min() - 5), : max(1, xs.min() - 5)]
    assert (corner == square_board.background).all()
    # inside the blue square (BGR 255, 0, 0) the image is blue in BGR order
    uv, _ = project(frame.left_view, pattern_to_world(SQUARES[-1].mean(axis=0, keepdims=True)))
    c, r = np.rint(uv[0]).astype(int)
    np.testing.assert_array_equal(
        frame.left[r - 1 : r + 2, c - 1 : c + 2], np.broadcast_to([255, 0, 0], (3, 3, 3))
    )
    assert not frame.left.flags.writeable
    assert not frame.depth_left.flags.writeable


def test_points_and_normals_lie_on_the_mesh(mug):
    scene, _, frame, _ = mug
    tri = scene.meshes[0].triangles
    face_n = scene.meshes[0].face_normals()
    rng = np.random.default_rng(0)
    view = frame.left_view
    rows, cols = np.nonzero(view.mask)
    pick = rng.choice(len(rows), 200, replace=False)
    T = view.cam2world
    errors, angles = [], []
    for r, c in zip(rows[pick], cols[pick], strict=True):
        d_cam = np.linalg.inv(view.K) @ [c, r, 1.0]
        d = T[:3, :3] @ d_cam
        t, k = ray_hit(tri, T[:3, 3], d / np.linalg.norm(d))
        z_ref = t / np.linalg.norm(d)  # d_cam has z = 1
        errors.append(view.depth[r, c] - z_ref)
        world = T[:3, :3] @ view.points[r, c] + T[:3, 3]
        np.testing.assert_allclose(world, T[:3, 3] + t * d / np.linalg.norm(d), atol=5e-4)
        n_ref = face_n[k] if face_n[k] @ d < 0 else -face_n[k]
        angles.append(math.acos(min(1.0, float(n_ref @ (T[:3, :3] @ view.normals[r, c])))))
    errors = np.abs(errors)
    assert errors.max() < 5e-4  # metres
    assert np.median(errors) < 1e-5
    assert np.median(angles) < 1e-6  # the very face the ray hits
    assert np.quantile(angles, 0.95) < 0.1  # near shared edges the neighbour may be taken


def test_right_view_is_the_scene_seen_from_the_right_pose(mug):
    _, _, frame, alone = mug
    np.testing.assert_array_equal(alone.image, frame.right)
    np.testing.assert_array_equal(alone.depth, frame.depth_right)
    np.testing.assert_allclose(alone.cam2world, frame.right2world)
    # left points moved by left2right land where the right view sees them
    pts = frame.points_left[frame.mask_left]
    right = pts @ frame.left2right[:3, :3].T + frame.left2right[:3, 3]
    uv = right @ frame.K.T
    uv = uv[:, :2] / uv[:, 2:]
    c, r = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    ok = (c >= 0) & (c < 640) & (r >= 0) & (r < 480)
    seen = frame.depth_right[r[ok], c[ok]]
    close = np.abs(seen - right[ok, 2]) < 2e-3  # unoccluded and not on a depth step
    assert close.mean() > 0.8


def test_texture_edges_lie_on_the_surface_and_on_image_edges(mug):
    scene, _, frame, _ = mug
    mesh = scene.meshes[0]
    tri = mesh.triangles
    n = mesh.face_normals()
    rng = np.random.default_rng(1)
    ends = scene.texture_edges.reshape(-1, 3)[rng.choice(2 * len(scene.texture_edges), 300)]
    # reference: distance to the plane of the faces whose 2D footprint contains the point
    for p in ends:
        h = np.einsum("ij,ij->i", p - tri[:, 0], n)
        q = p - h[:, None] * n
        inside = np.ones(len(tri), bool)
        for i in range(3):
            a, b = tri[:, i], tri[:, (i + 1) % 3]
            inside &= np.einsum("ij,ij->i", np.cross(b - a, q - a), n) >= -1e-9
        assert np.abs(h[inside]).min() < 1e-9
    # the image is sharp across the visible ground-truth edges, not elsewhere
    pts, _ = render.visible_edge_samples(scene, frame)
    assert len(pts) > 1000
    gray = frame.left.astype(float).mean(axis=-1)
    grad = np.hypot(*np.gradient(gray))
    uv, _ = project(frame.left_view, pts)
    on_edges = grad[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    rows, cols = np.nonzero(frame.mask_left)
    anywhere = grad[rows, cols]
    assert np.median(on_edges) > 5 * np.median(anywhere)


def test_object_uvs_creases_and_seam(mug):
    scene, *_ = mug
    mesh = scene.meshes[0]
    assert np.ptp(mesh.uvs[..., 0], axis=1).max() < 0.05  # no triangle wraps over the seam
    assert mesh.uvs.min() >= 0.0
    assert mesh.uvs.max() <= 1.0 + 1e-12
    mid = scene.crease_edges.mean(axis=1)
    r = np.hypot(mid[:, 0], mid[:, 1])
    wall = (mid[:, 2] > 0.01) & (mid[:, 2] < 0.095) & (mid[:, 0] < 0.03)
    assert not wall.any()  # the smooth belly and upper wall have no creases
    floor = (mid[:, 2] < 0.05) & (r < 0.041)
    assert not floor.any()  # the round inner floor meets the inner wall tangentially
    rim = mid[:, 2] > 0.1
    assert rim.sum() >= 96  # the rounded lip meets the inner and outer walls: crease circles
    buried = (mid[:, 0] > 0.040) & (mid[:, 0] < 0.046) & (np.abs(mid[:, 1]) < 0.008)
    buried &= (mid[:, 2] > 0.01) & (mid[:, 2] < 0.09)
    assert not buried.any()  # the handle's end caps inside the wall are dropped


# --- edge ground truth ------------------------------------------------------------------


def test_edge_ground_truth_is_zero_on_edges_and_exact_off_them(square_board):
    pts, tan = square_board.edge_samples(1e-3, "texture")
    dist, ang = render.edge_ground_truth(square_board, pts, tan)
    assert dist.max() < 1e-12
    assert ang.max() < 1e-6
    normal = board2world()[:3, 2]
    delta = 0.0015
    theta = np.random.default_rng(0).uniform(0, math.pi / 2, len(pts))
    turned = np.cos(theta)[:, None] * tan + np.sin(theta)[:, None] * np.cross(normal, tan)
    dist, ang = render.edge_ground_truth(square_board, pts + delta * normal, turned)
    np.testing.assert_allclose(dist, delta, atol=1e-12)
    np.testing.assert_allclose(ang, theta, atol=1e-6)
    # an axial direction: d and -d score the same
    _, flipped = render.edge_ground_truth(square_board, pts + delta * normal, -turned)
    np.testing.assert_allclose(flipped, ang, atol=1e-9)


def test_edge_ground_truth_matches_brute_force(mug):
    scene, *_ = mug
    rng = np.random.default_rng(2)
    seg = scene.edges()
    base = seg[rng.choice(len(seg), 150), 0]
    pts = base + rng.normal(scale=0.004, size=base.shape)
    dirs = rng.normal(size=pts.shape)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist, ang = render.edge_ground_truth(scene, pts, dirs)
    for p, d, got_d, got_a in zip(pts, dirs, dist, ang, strict=True):
        a, b = seg[:, 0], seg[:, 1]
        t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
        all_d = np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)
        k = np.argmin(all_d)
        assert got_d == pytest.approx(all_d[k], abs=1e-12)
        tangent = (b[k] - a[k]) / np.linalg.norm(b[k] - a[k])
        assert got_a == pytest.approx(math.acos(min(1.0, abs(d @ tangent))), abs=1e-6)
    tex, _ = render.edge_ground_truth(scene, pts, dirs, kind="texture")
    assert (tex >= dist - 1e-15).all()


def test_visible_edge_samples_of_a_frontal_board(board_frame, square_board):
    _, frame = board_frame
    pts, tan = render.visible_edge_samples(square_board, frame, spacing=1e-3)
    all_pts, _ = square_board.edge_samples(1e-3, "texture")
    dist, _ = render.edge_ground_truth(square_board, pts, tan, kind="texture")
    texture_seen = (dist < 1e-12).sum()
    assert texture_seen == len(all_pts)  # every painted edge faces both cameras
    for view in (frame.left_view, frame.right_view):
        uv, _ = project(view, pts)
        assert (uv >= -0.5).all()
        assert (uv[:, 0] < 639.5).all()
        assert (uv[:, 1] < 479.5).all()


# --- scenes -----------------------------------------------------------------------------


def test_board_scene_is_deterministic_and_renders_identically():
    a = render.board_scene(np.random.default_rng(5))
    b = render.board_scene(np.random.default_rng(5))
    c = render.board_scene(np.random.default_rng(6))
    np.testing.assert_array_equal(a.texture_edges, b.texture_edges)
    np.testing.assert_array_equal(a.meshes[0].texture, b.meshes[0].texture)
    assert a.texture_edges.shape != c.texture_edges.shape or not np.array_equal(
        a.texture_edges, c.texture_edges
    )
    assert len(a.texture_edges) >= 3 * 10  # at least 10 shapes of 3 or 4 sides
    assert a.crease_edges.shape == (12, 2, 3)
    rig = StereoRender(width=160, height=120, fx=160.0)
    left = rig.look_at([0, 0, 0], [0.0, -0.05, 0.45], up=(0, 1, 0))
    fa, fb = render.render_stereo(a, rig, left), render.render_stereo(b, rig, left)
    np.testing.assert_array_equal(fa.left, fb.left)
    np.testing.assert_array_equal(fa.right, fb.right)
    np.testing.assert_array_equal(fa.depth_left, fb.depth_left)


def test_object_scene_is_deterministic():
    a = render.object_scene("goblet", np.random.default_rng(2), segments=48)
    b = render.object_scene("goblet", np.random.default_rng(2), segments=48)
    np.testing.assert_array_equal(a.texture_edges, b.texture_edges)
    np.testing.assert_array_equal(a.crease_edges, b.crease_edges)
    np.testing.assert_array_equal(a.meshes[0].texture, b.meshes[0].texture)
    assert len(a.texture_edges) > 500


def test_object_scene_pose_moves_everything():
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec([0.2, 0.4, -1.0])
    T[:3, 3] = [0.1, -0.2, 0.3]
    a = render.object_scene("mug", np.random.default_rng(4), segments=32, n_patches=8)
    b = render.object_scene(
        "mug", np.random.default_rng(4), segments=32, n_patches=8, object2world=T
    )
    moved = a.texture_edges @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(b.texture_edges, moved, atol=1e-12)
    np.testing.assert_allclose(
        b.meshes[0].triangles, a.meshes[0].triangles @ T[:3, :3].T + T[:3, 3], atol=1e-12
    )


def test_painted_polygon_edges_and_coverage():
    square = np.array([[0.0102, 0.0101], [0.0302, 0.0101], [0.0302, 0.0251], [0.0102, 0.0251]])
    tex = textures.paint_polygons(
        (0.05, 0.04), 1e-4, [square], np.array([[0, 0, 0]]), (255, 255, 255)
    )
    assert tex.image.shape == (400 + 4, 500, 3)
    dark = (255 - tex.image[:400, :, 0].astype(float)) / 255
    assert dark.sum() * 1e-8 == pytest.approx(0.02 * 0.015, rel=2e-3)  # area by coverage
    np.testing.assert_allclose(
        np.sort(tex.edges.reshape(-1, 2), axis=0)[[0, -1]], [[0.0102, 0.0101], [0.0302, 0.0251]]
    )
    # a band wider than the pattern keeps only its two long sides
    band = np.array([[-1.0, 0.02], [2.0, 0.02], [2.0, 0.03], [-1.0, 0.03]])
    tex = textures.paint_polygons(
        (0.05, 0.04), 1e-4, [band], np.array([[0, 0, 0]]), (255, 255, 255)
    )
    assert len(tex.edges) == 2
    np.testing.assert_allclose(np.abs(tex.edges[:, 1, 0] - tex.edges[:, 0, 0]), 0.05)


def test_renderer_closes_its_client(square_board):
    renderer = SceneRenderer(square_board)
    cid = renderer._client
    assert pybullet.isConnected(physicsClientId=cid)
    renderer.close()
    assert not pybullet.isConnected(physicsClientId=cid)
    renderer.close()  # idempotent
    with pytest.raises(InputError, match="closed"):
        renderer.render_view(StereoRender(width=32, height=24, fx=30.0), np.eye(4))


def test_set_light_renders_what_a_new_renderer_of_that_light_renders():
    scene = dataclasses.replace(
        render.object_scene("mug", np.random.default_rng(3), segments=32, n_patches=8),
        ambient=0.4,
        diffuse=0.6,
    )
    rig = StereoRender(width=160, height=120, fx=160.0)
    left = rig.look_at([0, 0, 0.06], [0.38, -0.15, 0.25])
    light = (0.3, -0.8, 0.5)
    with SceneRenderer(scene) as renderer:
        before = renderer.render_view(rig, left)
        renderer.set_light(light)
        after = renderer.render_view(rig, left)
        assert renderer.scene.meshes is scene.meshes  # nothing reloaded
        with pytest.raises(InputError, match="non-zero light_direction"):
            renderer.set_light((0.0, 0.0, 0.0))
    with SceneRenderer(dataclasses.replace(scene, light_direction=light)) as fresh:
        want = fresh.render_view(rig, left)
    np.testing.assert_array_equal(after.image, want.image)
    np.testing.assert_array_equal(after.depth, want.depth)
    assert not np.array_equal(before.image, after.image)  # the light matters here


# --- bad input --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"baseline": 0.0}, "baseline"),
        ({"baseline": -0.09}, "baseline"),
        ({"supersample": 0}, "supersample"),
        ({"supersample": 2.5}, "supersample"),
        ({"fx": -1.0}, "fx"),
        ({"verge": 1.0}, "verge"),
        ({"cx": float("nan")}, "cx"),
        ({"near": 1.0, "far": 0.5}, "far"),
        ({"width": 0}, "width"),
    ],
)
def test_bad_rigs(kwargs, match):
    with pytest.raises(InputError, match=match):
        StereoRender(**kwargs)


def test_bad_inputs(square_board):
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="Unknown object 'cup'"):
        render.object_scene("cup", rng)
    with pytest.raises(InputError, match="crease_angle"):
        render.object_scene("mug", rng, crease_angle=4.0)
    with pytest.raises(InputError, match="rng"):
        render.board_scene(42)
    with pytest.raises(InputError, match="size"):
        render.board_scene(rng, size=(0.2,))
    with pytest.raises(InputError, match="colours"):
        render.board_scene_from_polygons([SQUARES[0]], [[1, 2, 3], [4, 5, 6]])
    with pytest.raises(InputError, match="differ"):
        render.look_at([0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="parallel"):
        render.look_at([0, 0, 0], [0, 0, 1])
    with pytest.raises(InputError, match="directions"):
        render.edge_ground_truth(square_board, np.zeros((3, 3)), np.eye(3)[:2])
    with pytest.raises(InputError, match="directions"):
        render.edge_ground_truth(square_board, np.zeros((1, 3)), [[1.0, 1.0, 0.0]])
    with pytest.raises(InputError, match="edge kind"):
        render.edge_ground_truth(
            square_board, np.zeros((1, 3)), [[1.0, 0.0, 0.0]], kind="silhouette"
        )
    with pytest.raises(InputError, match="left2world"):
        render.render_stereo(square_board, StereoRender(width=32, height=24, fx=30.0), np.eye(3))
    with pytest.raises(InputError, match="Scene"):
        render.render_stereo("board", StereoRender(), np.eye(4))
