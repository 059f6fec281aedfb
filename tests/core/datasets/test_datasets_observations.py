"""Tests of edgeparts.datasets.observations: cameras, visibility, tables, scenes and pose metrics.

Visibility is checked against references written here independently of the z-buffer: a
slow per-point loop of the same z-buffer rule, analytic visibility of a sphere and of two
parallel squares, and ray marching through the solid mug and bracket. The z-buffer is an
approximation near silhouettes and edges (see ``visible_points``), so the analytic
comparisons exclude a stated band around the exact shadow boundaries or bound the
disagreement by a stated fraction. Every test is seeded and deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from edgeparts.datasets.observations import (
    Scene,
    SceneObject,
    SceneSetting,
    add_distance,
    make_scene,
    random_camera,
    rotation_error,
    sample_object,
    sample_table,
)
from edgeparts.errors import InputError
from edgeparts.visibility import visible_points

RO, RI, H, B, RMAJ, RMIN = 0.040, 0.037, 0.100, 0.003, 0.025, 0.006
PIXEL, TOLERANCE = 0.003, 0.002  # the defaults of visible_points


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def look_at(target, *, elevation: float, azimuth: float, distance: float = 0.6) -> np.ndarray:
    """cam2world looking at ``target`` (OpenCV frame), built from the look-at formula."""
    target = np.asarray(target, dtype=float)
    ce, se, ca, sa = math.cos(elevation), math.sin(elevation), math.cos(azimuth), math.sin(azimuth)
    centre = target + distance * np.array([ce * ca, ce * sa, se])
    forward = np.array([-ce * ca, -ce * sa, -se])
    right = np.array([-sa, ca, 0.0])  # horizontal, forward x up normalised
    down = np.cross(forward, right)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([right, down, forward])
    out[:3, 3] = centre
    return out


def straight_down(centre) -> np.ndarray:
    """cam2world at ``centre`` looking along world -z."""
    out = np.eye(4)
    out[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    out[:3, 3] = centre
    return out


def inside_mug(q: np.ndarray, margin: float) -> np.ndarray:
    """Points strictly inside the mug's material (wall, bottom or handle tube) by ``margin``."""
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    r = np.hypot(x, y)
    wall = (r > RI + margin) & (r < RO - margin) & (z > margin) & (z < H - margin)
    bottom = (r < RO - margin) & (z > margin) & (z < B - margin)
    ring = np.hypot(x - RO, z - H / 2)
    tube = (np.hypot(ring - RMAJ, y) < RMIN - margin) & (x > RO)
    return wall | bottom | tube


def inside_bracket(q: np.ndarray, margin: float) -> np.ndarray:
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    box = (np.abs(x) < 0.05 - margin) & (np.abs(y) < 0.03 - margin) & (np.abs(z) < 0.015 - margin)
    boss = (np.hypot(x - 0.03, y - 0.012) < 0.01 - margin) & (z > 0.0) & (z < 0.055 - margin)
    pin = (np.hypot(x + 0.028, z - 0.004) < 0.006 - margin) & (y > 0.0) & (y < 0.055 - margin)
    return box | boss | pin


def ray_marched_visibility(p, n, cam2world, inside, *, step=0.0002, reach=0.2):
    """Exact-ish visibility: facing the camera and no solid material on the way to it.

    March from each point towards the camera in ``step`` metres over ``reach`` metres (the
    objects are smaller), testing for material 0.2 mm inside the surface.
    """
    c = cam2world[:3, 3]
    facing = np.einsum("ij,ij->i", n, c - p) > 0
    out = np.zeros(len(p), dtype=bool)
    ts = np.arange(0.0004, reach, step)
    for chunk in np.array_split(np.flatnonzero(facing), max(1, int(facing.sum()) // 400)):
        d = c - p[chunk]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        q = p[chunk, None, :] + ts[None, :, None] * d[:, None, :]
        out[chunk] = ~inside(q, 0.0002).any(axis=1)
    return out


# --------------------------------------------------------------------------- random_camera


def test_random_camera_looks_at_the_target_from_the_right_distance_and_elevation():
    target = np.array([0.1, -0.2, 0.05])
    low, high = math.radians(20.0), math.radians(70.0)
    elevations = []
    for seed in range(200):
        cam = random_camera(_rng(seed), target=target)
        R, c = cam[:3, :3], cam[:3, 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(cam[3], [0, 0, 0, 1])
        assert np.linalg.norm(c - target) == pytest.approx(0.6)
        np.testing.assert_allclose(R[:, 2], (target - c) / np.linalg.norm(target - c), atol=1e-12)
        assert abs(R[2, 0]) < 1e-12  # x (right) is horizontal
        assert R[2, 1] < 0.0  # y points down
        elevation = math.asin((c - target)[2] / 0.6)
        assert low - 1e-12 <= elevation <= high + 1e-12
        elevations.append(elevation)
        # The target projects onto the optical centre.
        np.testing.assert_allclose(R.T @ (target - c), [0, 0, 0.6], atol=1e-12)
    # Uniform over the range: 200 draws reach within 5% of each end (P(miss) = 2 * 0.95^200).
    assert min(elevations) < low + 0.05 * (high - low)
    assert max(elevations) > high - 0.05 * (high - low)


def test_random_camera_matches_look_at_and_honours_distance_and_elevation():
    cam = random_camera(_rng(3), target=np.zeros(3), distance=2.0, elevation=(0.5, 0.5))
    c = cam[:3, 3]
    assert np.linalg.norm(c) == pytest.approx(2.0)
    azimuth = math.atan2(c[1], c[0])
    np.testing.assert_allclose(
        cam, look_at(np.zeros(3), elevation=0.5, azimuth=azimuth, distance=2.0), atol=1e-12
    )


def test_random_camera_is_deterministic_for_a_seed():
    np.testing.assert_array_equal(
        random_camera(_rng(7), target=np.zeros(3)), random_camera(_rng(7), target=np.zeros(3))
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": [0.0, 0.0]}, "target"),
        ({"target": "origin"}, "target"),
        ({"target": [0.0, np.nan, 0.0]}, "target"),
        ({"target": np.zeros(3), "distance": 0.0}, "distance"),
        ({"target": np.zeros(3), "elevation": (0.2, 1.6)}, "elevation"),
        ({"target": np.zeros(3), "elevation": (0.8, 0.2)}, "elevation"),
        ({"target": np.zeros(3), "elevation": 0.3}, "elevation"),
    ],
)
def test_random_camera_rejects_bad_inputs(kwargs, match):
    with pytest.raises(InputError, match=match):
        random_camera(_rng(), **kwargs)


def test_random_camera_rejects_a_missing_generator():
    with pytest.raises(InputError, match=r"numpy\.random\.Generator"):
        random_camera(0, target=np.zeros(3))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- visible_points


def slow_visible(p, n, cam, pixel, tolerance):
    """The documented z-buffer rule, one point at a time."""
    R, c = cam[:3, :3], cam[:3, 3]
    cells: dict[tuple[int, int], int] = {}
    local = []
    for i in range(len(p)):
        q = R.T @ (p[i] - c)
        d = R.T @ n[i]
        local.append((q, d))
        if q[2] <= 1e-9 or abs(q[0] / q[2]) >= math.tan(math.radians(80)):
            continue
        if abs(q[1] / q[2]) >= math.tan(math.radians(80)):
            continue
        key = (math.floor(q[0] / q[2] / pixel), math.floor(q[1] / q[2] / pixel))
        if key not in cells or q[2] < local[cells[key]][0][2]:
            cells[key] = i
    cap = math.tan(math.radians(85))

    def slope(q, d):
        cos = min(max(-float(d @ q) / float(np.linalg.norm(q)), 1e-12), 1.0)
        return min(math.sqrt(1 - cos * cos) / cos, cap)

    out = np.zeros(len(p), dtype=bool)
    for key, front in cells.items():
        qf, df = local[front]
        for i in range(len(p)):
            q, d = local[i]
            if q[2] <= 1e-9:
                continue
            if (math.floor(q[0] / q[2] / pixel), math.floor(q[1] / q[2] / pixel)) != key:
                continue
            bias = tolerance + math.sqrt(2) * pixel * q[2] * min(slope(q, d), slope(qf, df))
            out[i] = float(d @ q) < 0 and q[2] <= qf[2] + bias
    return out


def test_visible_points_matches_a_slow_loop_of_the_same_rule():
    p, n = sample_object("mug", 1500, _rng(1))
    cam = look_at([0.0, 0.0, 0.05], elevation=0.4, azimuth=0.3, distance=0.3)
    fast = visible_points(p, n, cam, pixel_size=0.01, depth_tolerance=0.002)
    assert 0 < fast.sum() < len(p)
    np.testing.assert_array_equal(fast, slow_visible(p, n, cam, 0.01, 0.002))


def test_visible_points_on_a_sphere_is_back_face_culling():
    # A convex surface never occludes itself: visible iff the normal faces the camera.
    rng = _rng(2)
    n = Rotation.random(1, random_state=3).apply(rng.normal(size=(60_000, 3)))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    centre = np.array([0.2, -0.1, 0.3])
    p = centre + 0.1 * n
    cam = look_at(centre, elevation=0.7, azimuth=2.0, distance=5.0)
    # 1 mm pixels at 5 m; 60k points on 0.126 m^2 give about 0.5 points per pixel.
    vis = visible_points(p, n, cam, pixel_size=0.0002)
    facing = np.einsum("ij,ij->i", n, cam[:3, 3] - p) > 0
    assert not np.any(vis & ~facing)
    # Far away, facing the camera is facing its direction, up to the terminator.
    towards = (cam[:3, 3] - centre) / 5.0
    cosine = n @ towards
    assert np.all(vis[cosine > 0.1])
    assert not np.any(vis[cosine < -0.03])


def test_visible_points_far_square_is_hidden_where_the_near_square_covers_it():
    rng = _rng(4)
    # Near square: side 0.1 m at z = 0.1; far square: side 0.3 m at z = 0; both normals +z.
    near = np.column_stack([rng.uniform(-0.05, 0.05, (40_000, 2)), np.full(40_000, 0.1)])
    far = np.column_stack([rng.uniform(-0.15, 0.15, (120_000, 2)), np.zeros(120_000)])
    p = np.concatenate([near, far])
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    for cam in (
        straight_down([0.0, 0.0, 0.7]),
        look_at([0.0, 0.0, 0.0], elevation=1.0, azimuth=0.4, distance=0.7),
    ):
        vis = visible_points(p, n, cam)
        assert np.all(vis[: len(near)])  # nothing occludes the near square
        # Reference: the ray from the camera to a far point crosses z = 0.1 at s.
        c = cam[:3, 3]
        t = (c[2] - 0.1) / c[2]
        s = c[:2] + t * (far[:, :2] - c[:2])
        margin = np.max(np.abs(s), axis=1) - 0.05  # < 0: behind the near square
        # Exclude a band of two pixel footprints (at most 0.7 m * 0.003 * 2) around the edge.
        band = 2 * 0.7 * PIXEL
        shadowed, lit = margin < -band, margin > band
        assert shadowed.sum() > 5000
        assert lit.sum() > 50_000
        assert not np.any(vis[len(near) :][shadowed])
        assert np.all(vis[len(near) :][lit])


def test_visible_points_hides_the_mugs_inner_wall_from_a_low_camera():
    p, n = sample_object("mug", 80_000, _rng(5))
    elevation = math.radians(20.0)
    cam = look_at([0.0, 0.0, 0.05], elevation=elevation, azimuth=math.pi, distance=0.6)
    vis = visible_points(p, n, cam)
    r = np.hypot(p[:, 0], p[:, 1])
    inner = np.abs(r - RI) < 1e-9
    inner_bottom = np.abs(p[:, 2] - B) < 1e-9
    # The far side of the inner wall shows above the line of sight over the near rim, at most
    # 2 RI tan(elevation) (27 mm) deep; 1 mm of slack for the perspective.
    depth = 2 * RI * math.tan(elevation) + 0.001
    assert vis[inner].sum() > 300
    assert not np.any(vis[inner & (p[:, 2] < H - depth)])
    # The inner bottom is hidden, but for a sliver (about 0.1%) in the corner with the near
    # wall, where the wall is thinner along the line of sight than the depth bias.
    assert not np.any(vis[inner_bottom & (np.hypot(p[:, 0], p[:, 1]) < RI - 0.001)])
    assert vis[inner_bottom].sum() <= 0.002 * inner_bottom.sum()
    # Against ray marching on a subset: few wrongly visible, a few wrongly hidden.
    subset = _rng(6).choice(len(p), 4000, replace=False)
    ref = ray_marched_visibility(p[subset], n[subset], cam, inside_mug)
    got = vis[subset]
    assert np.sum(got & ~ref) <= 0.01 * ref.sum()
    assert np.sum(~got & ref) <= 0.04 * ref.sum()


def test_visible_points_lets_the_handle_occlude_the_body():
    p, n = sample_object("mug", 80_000, _rng(7))
    cam = look_at([0.0, 0.0, 0.05], elevation=math.radians(25.0), azimuth=0.0, distance=0.6)
    vis = visible_points(p, n, cam)
    outer = np.abs(np.hypot(p[:, 0], p[:, 1]) - RO) < 1e-9
    facing = np.einsum("ij,ij->i", n, cam[:3, 3] - p) > 0
    candidates = np.flatnonzero(outer & facing)
    ref = ray_marched_visibility(p[candidates], n[candidates], cam, inside_mug)
    behind_handle = candidates[~ref]
    assert len(behind_handle) > 300
    assert np.mean(~vis[behind_handle]) > 0.9
    assert np.mean(vis[candidates[ref]]) > 0.95


def test_visible_points_agrees_with_ray_marching_on_the_bracket():
    p, n = sample_object("bracket", 30_000, _rng(8))
    cam = look_at(p.mean(0), elevation=0.5, azimuth=2.2, distance=0.6)
    vis = visible_points(p, n, cam)
    subset = _rng(9).choice(len(p), 3000, replace=False)
    ref = ray_marched_visibility(p[subset], n[subset], cam, inside_bracket)
    assert np.sum(vis[subset] & ~ref) <= 0.005 * ref.sum()
    assert np.sum(~vis[subset] & ref) <= 0.03 * ref.sum()


def test_visible_points_hides_the_table_under_the_object_from_above():
    rng = _rng(10)
    # 60k points on 0.025 m^2: 7 per 1.7 mm pixel footprint, so the top face has no holes.
    p_obj, n_obj = sample_object("bracket", 60_000, rng)
    p_obj[:, 2] += 0.015  # box bottom on z = 0
    p_tab, n_tab = sample_table(100_000, rng)
    vis = visible_points(
        np.concatenate([p_obj, p_tab]),
        np.concatenate([n_obj, n_tab]),
        straight_down([0.0, 0.0, 0.6]),
    )[len(p_obj) :]
    x, y = p_tab[:, 0], p_tab[:, 1]
    under = (np.abs(x) < 0.048) & (np.abs(y) < 0.028)
    assert under.sum() > 5000
    assert not np.any(vis[under])
    # Outside the object's footprint (x in +-50 mm, y in -30..55 mm with the pin) grown by the
    # perspective shadow of its 70 mm height (under 20 mm here), the table is seen.
    away = (np.abs(x) > 0.07) | (y < -0.05) | (y > 0.075)
    assert np.all(vis[away])


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((np.zeros((4, 2)), np.zeros((4, 3)), np.eye(4)), {}, "positions"),
        ((np.zeros((4, 3)), np.ones((4, 3)), np.eye(4)), {}, "normals"),
        ((np.zeros((4, 3)), np.tile([0, 0, 1.0], (3, 1)), np.eye(4)), {}, "as many normals"),
        ((np.zeros((4, 3)), np.tile([0, 0, 1.0], (4, 1)), np.eye(3)), {}, "cam2world"),
        ((np.zeros((4, 3)), np.tile([0, 0, 1.0], (4, 1)), 2 * np.eye(4)), {}, "cam2world"),
        ((np.zeros((4, 3)), np.tile([0, 0, 1.0], (4, 1)), np.eye(4)), {"pixel_size": 0}, "pixel"),
        (
            (np.zeros((4, 3)), np.tile([0, 0, 1.0], (4, 1)), np.eye(4)),
            {"depth_tolerance": -1.0},
            "depth_tolerance",
        ),
    ],
)
def test_visible_points_rejects_bad_inputs(args, kwargs, match):
    with pytest.raises(InputError, match=match):
        visible_points(*args, **kwargs)


def test_visible_points_of_points_behind_the_camera_is_false():
    p = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    n = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(visible_points(p, n, np.eye(4)), [False, True])


# --------------------------------------------------------------------------- sample_table


def test_sample_table_is_a_uniform_square_facing_up():
    p, n = sample_table(20_000, _rng(11), size=0.2, height=0.7)
    assert p.shape == n.shape == (20_000, 3)
    np.testing.assert_array_equal(p[:, 2], 0.7)
    np.testing.assert_array_equal(n, np.tile([0.0, 0.0, 1.0], (20_000, 1)))
    assert np.all(np.abs(p[:, :2]) <= 0.1)
    # Uniform: mean 0 and variance size^2 / 12 per axis, within 5 standard errors.
    np.testing.assert_allclose(p[:, :2].mean(0), 0.0, atol=5 * 0.2 / math.sqrt(12 * 20_000))
    np.testing.assert_allclose(p[:, :2].var(0), 0.2**2 / 12, rtol=0.03)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"n": 0}, "n"), ({"size": -0.1}, "size"), ({"height": np.inf}, "height")],
)
def test_sample_table_rejects_bad_inputs(kwargs, match):
    args = {"n": 10, **kwargs}
    n = args.pop("n")
    with pytest.raises(InputError, match=match):
        sample_table(n, _rng(), **args)


# --------------------------------------------------------------------------- make_scene


@pytest.fixture(scope="module")
def scenes() -> dict[tuple[str, str], Scene]:
    out = {}
    for name in ("mug", "bracket"):
        for setting in ("full", "partial", "partial+table"):
            out[name, setting] = make_scene(name, setting, _rng(12), n_points=2000)
    return out


@pytest.mark.parametrize("name", ["mug", "bracket"])
@pytest.mark.parametrize("setting", ["full", "partial", "partial+table"])
def test_make_scene_shapes_and_counts(scenes, name, setting):
    scene = scenes[name, setting]
    assert scene.positions.shape == scene.normals.shape == (2000, 3)
    np.testing.assert_allclose(np.linalg.norm(scene.normals, axis=1), 1.0)
    assert scene.n_object_points + scene.n_clutter_points == 2000
    assert scene.object_name is SceneObject(name)
    assert scene.setting is SceneSetting(setting)
    assert scene.object_mask.sum() == scene.n_object_points
    assert scene.object2world.shape == (4, 4)
    if setting == "full":
        assert scene.cam2world is None
    else:
        assert scene.cam2world is not None
        assert scene.cam2world.shape == (4, 4)
    if setting == "partial+table":
        assert 100 < scene.n_object_points < 1500
        assert scene.n_clutter_points > 500
    else:
        assert scene.n_clutter_points == 0
    assert np.all(np.abs(scene.object2world[:3, 3]) <= 0.3 + 0.015)
    with pytest.raises(ValueError, match="read-only"):
        scene.positions[0, 0] = 1.0


def test_make_scene_is_deterministic_for_a_seed():
    a = make_scene("mug", "partial+table", _rng(13), n_points=500)
    b = make_scene("mug", "partial+table", _rng(13), n_points=500)
    c = make_scene("mug", "partial+table", _rng(14), n_points=500)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.normals, b.normals)
    np.testing.assert_array_equal(a.object2world, b.object2world)
    np.testing.assert_array_equal(a.cam2world, b.cam2world)
    assert not np.array_equal(a.object2world, c.object2world)


@pytest.mark.parametrize("name", ["mug", "bracket"])
@pytest.mark.parametrize("setting", ["full", "partial", "partial+table"])
def test_make_scene_true_pose_maps_the_model_onto_the_noiseless_scene(name, setting):
    scene = make_scene(name, setting, _rng(15), n_points=1000, position_noise=0.0, angle_noise=0.0)
    T = scene.object2world
    obj = scene.object_mask
    # World -> object frame; the points must lie on the model surface, normals matching.
    p = (scene.positions[obj] - T[:3, 3]) @ T[:3, :3]
    d = scene.normals[obj] @ T[:3, :3]
    model_p, model_d = sample_object(name, 300_000, _rng(16))
    dist, idx = cKDTree(model_p).query(p)
    # 300k points on <= 0.063 m^2: nearest neighbours closer than 2 mm (P(miss) < 1e-100).
    assert dist.max() < 0.002
    assert np.mean(np.einsum("ij,ij->i", d, model_d[idx]) > 0.99) > 0.95
    if setting == "partial+table":
        # Upright on the table, which is at the height of the object's lowest point.
        np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
        table = scene.positions[~obj]
        np.testing.assert_allclose(table[:, 2], table[0, 2])
        np.testing.assert_array_equal(
            scene.normals[~obj], np.tile([0.0, 0.0, 1.0], (len(table), 1))
        )
        lowest = H * 0 if name == "mug" else -0.015
        assert T[2, 3] + lowest == pytest.approx(table[0, 2])
        centre = T[:2, 3]
        assert np.all(np.abs(table[:, :2] - centre) <= 0.15 + 1e-12)
    if name == "mug" and setting != "full":
        on_handle = np.hypot(p[:, 0], p[:, 1]) > RO + 1e-7
        assert on_handle.mean() >= 0.03


def test_make_scene_partial_points_face_the_camera():
    scene = make_scene("bracket", "partial", _rng(17), n_points=1000, angle_noise=0.0)
    assert scene.cam2world is not None
    to_camera = scene.cam2world[:3, 3] - scene.positions
    assert np.all(np.einsum("ij,ij->i", scene.normals, to_camera) > 0)


def test_make_scene_noise_has_the_requested_size():
    # perturb is the last random step, so the same seed gives the same points before noise.
    clean = make_scene(
        "bracket", "full", _rng(18), n_points=4000, position_noise=0.0, angle_noise=0.0
    )
    noisy = make_scene("bracket", "full", _rng(18), n_points=4000)
    delta = noisy.positions - clean.positions
    # 12000 Gaussian components of sd 1 mm: the sample sd is within 3% (about 4.6 sd).
    assert np.std(delta) == pytest.approx(0.001, rel=0.03)
    angles = np.arccos(np.clip(np.einsum("ij,ij->i", noisy.normals, clean.normals), -1, 1))
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(0.09, rel=0.05)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("cup", "full"), {}, "Unknown object_name 'cup'"),
        (("mug", "half"), {}, "Unknown setting 'half'"),
        (("mug", "full"), {"n_points": 0}, "n_points"),
        (("mug", "full"), {"n_points": 2.5}, "n_points"),
        (("mug", "full"), {"position_noise": -0.001}, "position_noise"),
        (("mug", "full"), {"angle_noise": np.nan}, "angle_noise"),
    ],
)
def test_make_scene_rejects_bad_inputs(args, kwargs, match):
    with pytest.raises(InputError, match=match):
        make_scene(*args, _rng(), **kwargs)


def test_make_scene_rejects_a_missing_generator():
    with pytest.raises(InputError, match=r"numpy\.random\.Generator"):
        make_scene("mug", "full", 42)  # type: ignore[arg-type]


def test_scene_rejects_inconsistent_counts():
    with pytest.raises(InputError, match="points"):
        Scene(
            np.zeros((3, 3)),
            np.zeros((3, 3)),
            np.eye(4),
            None,
            2,
            2,
            SceneObject.MUG,
            SceneSetting.FULL,
        )


# --------------------------------------------------------------------------- metrics


def _pose(rotvec, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = translation
    return out


def test_add_of_the_true_pose_is_zero_and_of_a_shift_its_length():
    model, _ = sample_object("bracket", 2000, _rng(19))
    true = _pose([0.3, -1.0, 2.0], [0.1, 0.2, -0.3])
    assert add_distance(model, true, true) == 0.0
    shifted = true.copy()
    shifted[:3, 3] += [0.003, -0.004, 0.0]
    assert add_distance(model, shifted, true) == pytest.approx(0.005)


def test_add_matches_a_loop():
    model, _ = sample_object("mug", 500, _rng(20))
    est, true = _pose([0.1, 0.2, 0.3], [0.0, 0.01, 0.0]), _pose([0.0, 0.2, 0.3], [0.0, 0.0, 0.02])
    expected = np.mean(
        [
            np.linalg.norm(est[:3, :3] @ x + est[:3, 3] - true[:3, :3] @ x - true[:3, 3])
            for x in model
        ]
    )
    assert add_distance(model, est, true) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.01, 1.0, 3.0, math.pi])
def test_rotation_error_is_the_relative_angle(angle):
    base = _pose([0.4, -0.2, 1.1], [1.0, 2.0, 3.0])
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    other = base @ _pose(angle * axis, [0.5, 0.0, 0.0])
    assert rotation_error(other, base) == pytest.approx(angle, abs=1e-12)
    assert rotation_error(base, other) == pytest.approx(angle, abs=1e-12)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros((5, 2)), np.eye(4), np.eye(4)), "model_points"),
        ((np.zeros((0, 3)), np.eye(4), np.eye(4)), "model point"),
        ((np.zeros((5, 3)), np.eye(3), np.eye(4)), "estimated_object2world"),
        ((np.zeros((5, 3)), np.eye(4), np.diag([1.0, 1.0, -1.0, 1.0])), "true_object2world"),
    ],
)
def test_add_distance_rejects_bad_inputs(args, match):
    with pytest.raises(InputError, match=match):
        add_distance(*args)


def test_rotation_error_rejects_bad_inputs():
    with pytest.raises(InputError, match="estimated"):
        rotation_error(np.zeros((4, 4)), np.eye(4))
    with pytest.raises(InputError, match="true"):
        rotation_error(np.eye(4), "eye")
