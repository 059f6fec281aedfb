"""Tests of edgeparts.datasets.solids: analytic objects, surface grasps and noise.

The surfaces are checked against an independent description of each patch written here
(plane / cylinder / torus equations plus bounds), not against the sampler's own code.
Statistical checks use fixed seeds, so they are deterministic; each also states a tolerance
(in binomial or sampling standard deviations) that a correct sampler would exceed with
probability well below 1e-5, so a change of seed would not make them flaky either.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from edgeparts.datasets.solids import (
    perturb,
    perturb_poses,
    sample_bracket,
    sample_mug,
    surface_grasps,
)
from edgeparts.errors import InputError

TOL = 1e-9  # metres: points must lie on their patch to rounding error

RO, RI, H, B, RMAJ, RMIN = 0.040, 0.037, 0.100, 0.003, 0.025, 0.006
MUG_AREAS = np.array(
    [
        2 * np.pi * RO * H,  # outer wall
        2 * np.pi * RI * (H - B),  # inner wall
        np.pi * (RO**2 - RI**2),  # rim
        np.pi * RO**2,  # outer bottom
        np.pi * RI**2,  # inner bottom
        2 * np.pi**2 * RMAJ * RMIN,  # half-torus handle
    ]
)


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _close(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    return np.linalg.norm(a - b, axis=1) < tol


# ----------------------------------------------------------------------------- mug reference


def _mug_patch_masks(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(6, m) booleans: point on patch k *and* normal equal to patch k's outward normal."""
    x, y, z = p.T
    r = np.hypot(x, y)
    radial = np.stack([x, y, np.zeros_like(x)], axis=1) / np.maximum(r, 1e-300)[:, None]
    ez = np.array([0.0, 0.0, 1.0])
    in_z = (z > -TOL) & (z < H + TOL)
    outer = (np.abs(r - RO) < TOL) & in_z & _close(n, radial)
    inner = (np.abs(r - RI) < TOL) & (z > B - TOL) & (z < H + TOL) & _close(n, -radial)
    rim = (np.abs(z - H) < TOL) & (r > RI - TOL) & (r < RO + TOL) & _close(n, ez)
    base = (np.abs(z) < TOL) & (r < RO + TOL) & _close(n, -ez)
    floor = (np.abs(z - B) < TOL) & (r < RI + TOL) & _close(n, ez)
    # Torus in the x-z plane around c = (RO, 0, H/2), the half with x >= RO.
    dx, dz = x - RO, z - H / 2
    rho = np.hypot(dx, dz)
    ring = np.stack([dx, np.zeros_like(x), dz], axis=1) / np.maximum(rho, 1e-300)[:, None]
    tube_centre = np.array([RO, 0.0, H / 2]) + RMAJ * ring
    tube_offset = p - tube_centre
    handle = (
        (np.abs(np.linalg.norm(tube_offset, axis=1) - RMIN) < TOL)
        & (dx > -TOL)
        & _close(n, tube_offset / RMIN, 1e-6)
    )
    return np.stack([outer, inner, rim, base, floor, handle])


def _inside_mug(p: np.ndarray) -> np.ndarray:
    """Whether points are inside the mug's solid material."""
    x, y, z = p.T
    r = np.hypot(x, y)
    shell = (r >= RI) & (r <= RO) & (z >= 0) & (z <= H)
    base = (r <= RI) & (z >= 0) & (z <= B)
    rho = np.hypot(x - RO, z - H / 2)
    tube = (np.hypot(rho - RMAJ, y) <= RMIN) & (x >= RO)
    return shell | base | tube


def test_sample_mug_shapes_and_unit_normals():
    p, n = sample_mug(1000, _rng())
    assert p.shape == (1000, 3)
    assert n.shape == (1000, 3)
    assert p.dtype == np.float64
    assert n.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


def test_sample_mug_points_on_exactly_one_patch_with_its_outward_normal():
    p, n = sample_mug(20_000, _rng(1))
    masks = _mug_patch_masks(p, n)
    assert np.all(masks.sum(axis=0) == 1)


def test_sample_mug_normals_point_out_of_the_material():
    p, n = sample_mug(20_000, _rng(2))
    # The wall behind the handle's open ends is a sliver where +eps may enter the handle.
    ends = np.array([[RO, 0.0, H / 2 - RMAJ], [RO, 0.0, H / 2 + RMAJ]])
    away = np.min(np.linalg.norm(p[:, None, :] - ends[None], axis=2), axis=1) > 0.008
    eps = 0.0005  # metres, less than the 3 mm wall
    assert np.all(_inside_mug(p[away] - eps * n[away]))
    assert not np.any(_inside_mug(p[away] + eps * n[away]))
    assert np.count_nonzero(~away) < 0.02 * len(p)


def test_sample_mug_outer_wall_normal_moves_away_from_axis():
    p, n = sample_mug(5000, _rng(3))
    outer = _mug_patch_masks(p, n)[0]
    moved = p[outer] + 0.001 * n[outer]
    assert np.all(np.hypot(moved[:, 0], moved[:, 1]) > RO)


def test_sample_mug_area_proportions_within_five_binomial_sigmas():
    m = 100_000
    p, n = sample_mug(m, _rng(4))
    counts = _mug_patch_masks(p, n).sum(axis=1)
    share = MUG_AREAS / MUG_AREAS.sum()
    sigma = np.sqrt(m * share * (1 - share))
    assert np.all(np.abs(counts - m * share) < 5 * sigma), (counts, m * share)


def test_sample_mug_uniform_within_patches():
    p, n = sample_mug(100_000, _rng(5))
    outer, _, _, base, _, handle = _mug_patch_masks(p, n)
    # Outer wall: z and azimuth uniform. Outer bottom: r^2 uniform.
    assert stats.kstest(p[outer, 2] / H, "uniform").pvalue > 1e-4
    azimuth = (np.arctan2(p[outer, 1], p[outer, 0]) + np.pi) / (2 * np.pi)
    assert stats.kstest(azimuth, "uniform").pvalue > 1e-4
    r2 = (p[base, 0] ** 2 + p[base, 1] ** 2) / RO**2
    assert stats.kstest(r2, "uniform").pvalue > 1e-4
    # Handle: area element R + r cos v puts (pi R + 2 r) / (2 pi R) of it on the outer half of
    # the tube (0.576 here, against 0.5 if v were uniform); about 4800 points: sd 0.007.
    q = p[handle]
    rho = np.hypot(q[:, 0] - RO, q[:, 2] - H / 2)
    outer_half = np.mean(rho > RMAJ)
    expected = (np.pi * RMAJ + 2 * RMIN) / (2 * np.pi * RMAJ)
    assert abs(outer_half - expected) < 5 * np.sqrt(expected * (1 - expected) / len(q))


def test_sample_mug_custom_geometry():
    p, _ = sample_mug(2000, _rng(), outer_radius=0.05, inner_radius=0.04, height=0.2, bottom=0.01)
    assert p[:, 2].max() == pytest.approx(0.2)
    assert np.hypot(p[:, 0], p[:, 1]).max() <= 0.05 + 0.025 + 0.006 + 1e-9


def test_sample_mug_is_deterministic_for_a_seed():
    a = sample_mug(500, _rng(7))
    b = sample_mug(500, _rng(7))
    c = sample_mug(500, _rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_sample_mug_prefix_is_mixed_across_patches():
    p, n = sample_mug(20_000, _rng(9))
    counts = _mug_patch_masks(p[:2000], n[:2000]).sum(axis=1)
    assert np.all(counts[[0, 1, 3, 4]] > 0)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
@pytest.mark.parametrize("sampler", [sample_mug, sample_bracket])
def test_samplers_reject_bad_n(sampler, bad):
    with pytest.raises(InputError, match="positive integer"):
        sampler(bad, _rng())


@pytest.mark.parametrize("sampler", [sample_mug, sample_bracket])
def test_samplers_require_a_generator(sampler):
    with pytest.raises(InputError, match="Generator"):
        sampler(10, 0)


def test_samplers_accept_numpy_integers():
    p, _ = sample_mug(np.int64(5), _rng())
    assert p.shape == (5, 3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"inner_radius": 0.05}, "inner_radius < outer_radius"),
        ({"bottom": 0.2}, "bottom < height"),
        ({"handle_minor_radius": 0.03}, "handle_minor_radius < handle_major_radius"),
        ({"height": -1.0}, "height"),
        ({"outer_radius": float("nan")}, "outer_radius"),
    ],
)
def test_sample_mug_rejects_impossible_geometry(kwargs, match):
    with pytest.raises(InputError, match=match):
        sample_mug(10, _rng(), **kwargs)


# ----------------------------------------------------------------------------- bracket

HALF = np.array([0.050, 0.030, 0.015])
# (base, unit axis, radius, length) of the boss and the pin, as documented.
CYLINDERS = [
    (np.array([0.030, 0.012, 0.015]), np.array([0.0, 0.0, 1.0]), 0.010, 0.040),
    (np.array([-0.028, 0.030, 0.004]), np.array([0.0, 1.0, 0.0]), 0.006, 0.025),
]


def _bracket_patch_masks(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(10, m): six holed box faces, then side and cap of the boss, side and cap of the pin."""
    masks = []
    for k in range(3):
        others = [j for j in range(3) if j != k]
        inside = np.all(np.abs(p[:, others]) < HALF[others] + TOL, axis=1)
        for sign in (1.0, -1.0):
            normal = np.zeros(3)
            normal[k] = sign
            on = (np.abs(p[:, k] - sign * HALF[k]) < TOL) & inside & _close(n, normal)
            for base, axis, radius, _ in CYLINDERS:
                if np.allclose(axis, normal):  # the covered disk is not exposed
                    on &= np.linalg.norm(p - base, axis=1) > radius - TOL
            masks.append(on)
    for base, axis, radius, length in CYLINDERS:
        t = (p - base) @ axis
        radial = p - base - t[:, None] * axis
        dist = np.linalg.norm(radial, axis=1)
        unit = radial / np.maximum(dist, 1e-300)[:, None]
        side = (np.abs(dist - radius) < TOL) & (t > -TOL) & (t < length + TOL) & _close(n, unit)
        cap = (np.abs(t - length) < TOL) & (dist < radius + TOL) & _close(n, axis)
        masks += [side, cap]
    return np.stack(masks)


def _bracket_areas() -> np.ndarray:
    hx, hy, hz = HALF
    (_, _, ra, la), (_, _, rb, lb) = CYLINDERS
    faces = [4 * hy * hz, 4 * hy * hz, 4 * hx * hz - np.pi * rb**2, 4 * hx * hz]
    faces += [4 * hx * hy - np.pi * ra**2, 4 * hx * hy]
    cylinders = [2 * np.pi * ra * la, np.pi * ra**2, 2 * np.pi * rb * lb, np.pi * rb**2]
    return np.array(faces + cylinders)


def test_sample_bracket_shapes_and_unit_normals():
    p, n = sample_bracket(1000, _rng())
    assert p.shape == (1000, 3)
    assert n.shape == (1000, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


def test_sample_bracket_points_on_exactly_one_patch_with_its_outward_normal():
    p, n = sample_bracket(20_000, _rng(1))
    assert np.all(_bracket_patch_masks(p, n).sum(axis=0) == 1)


def test_sample_bracket_area_proportions_within_five_binomial_sigmas():
    m = 100_000
    p, n = sample_bracket(m, _rng(2))
    counts = _bracket_patch_masks(p, n).sum(axis=1)
    areas = _bracket_areas()
    share = areas / areas.sum()
    sigma = np.sqrt(m * share * (1 - share))
    assert np.all(np.abs(counts - m * share) < 5 * sigma), (counts, m * share)
    assert areas.sum() == pytest.approx(0.0251, abs=5e-5)


def test_sample_bracket_normals_point_out_of_the_material():
    p, n = sample_bracket(20_000, _rng(3))

    def inside(q: np.ndarray) -> np.ndarray:
        box = np.all(np.abs(q) <= HALF, axis=1)
        for base, axis, radius, length in CYLINDERS:
            t = (q - base) @ axis
            dist = np.linalg.norm(q - base - t[:, None] * axis, axis=1)
            box |= (t >= 0) & (t <= length) & (dist <= radius)
        return box

    eps = 0.0005
    assert np.all(inside(p - eps * n))
    assert not np.any(inside(p + eps * n))


def test_sample_bracket_has_no_rotational_symmetry():
    # The 180-degree turns about the box axes are the only rotations that could map the box
    # onto itself; each moves the sampled surface far from itself.
    p, _ = sample_bracket(3000, _rng(4))
    tree = cKDTree(p)
    for axis in np.eye(3):
        turned = Rotation.from_rotvec(np.pi * axis).apply(p)
        distance, _ = tree.query(turned)
        assert np.quantile(distance, 0.9) > 0.005


def test_sample_bracket_is_deterministic_for_a_seed():
    a = sample_bracket(500, _rng(7))
    b = sample_bracket(500, _rng(7))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# ----------------------------------------------------------------------------- grasps


def test_surface_grasps_pose_offset_and_approach_axis():
    p, n = sample_mug(2000, _rng(1))
    g, q = surface_grasps(p, n, _rng(2), offset=0.02)
    assert g.shape == (2000, 3)
    assert q.shape == (2000, 4)
    np.testing.assert_allclose(g, p + 0.02 * n, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0)
    rotations = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # scipy is (x, y, z, w)
    np.testing.assert_allclose(rotations[:, :, 2], -n, atol=1e-12)


def test_surface_grasps_default_offset_and_unnormalised_normals():
    p = np.zeros((3, 3))
    n = np.array([[0.0, 0.0, 2.0], [3.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    g, _ = surface_grasps(p, n, _rng())
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 0.020)


def test_surface_grasps_roll_is_uniform():
    m = 5000
    p = np.zeros((m, 3))
    n = np.tile([0.0, 0.0, 1.0], (m, 1))
    _, q = surface_grasps(p, n, _rng(3))
    x_axis = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()[:, :, 0]
    roll = (np.arctan2(x_axis[:, 1], x_axis[:, 0]) + np.pi) / (2 * np.pi)
    assert stats.kstest(roll, "uniform").pvalue > 1e-4


def test_surface_grasps_is_deterministic_for_a_seed():
    p, n = sample_bracket(100, _rng())
    np.testing.assert_array_equal(
        surface_grasps(p, n, _rng(5))[1], surface_grasps(p, n, _rng(5))[1]
    )


@pytest.mark.parametrize(
    ("positions", "normals", "match"),
    [
        (np.zeros((4, 2)), np.ones((4, 3)), r"positions with shape \(n, 3\)"),
        (np.zeros((4, 3)), np.ones((5, 3)), "normals with 4 rows"),
        (np.zeros((4, 3)), np.zeros((4, 3)), "non-zero"),
        (np.full((4, 3), np.nan), np.ones((4, 3)), "finite positions"),
    ],
)
def test_surface_grasps_rejects_bad_input(positions, normals, match):
    with pytest.raises(InputError, match=match):
        surface_grasps(positions, normals, _rng())


def test_surface_grasps_rejects_negative_offset():
    with pytest.raises(InputError, match="offset"):
        surface_grasps(np.zeros((1, 3)), np.ones((1, 3)), _rng(), offset=-0.01)


# ----------------------------------------------------------------------------- noise


def test_perturb_noise_levels():
    m = 20_000
    p, n = sample_mug(m, _rng(1))
    p2, n2 = perturb(p, n, _rng(2), position_noise=0.003, angle_noise=0.2)
    assert p2.shape == (m, 3)
    assert n2.shape == (m, 3)
    np.testing.assert_allclose(np.linalg.norm(n2, axis=1), 1.0, atol=1e-12)
    # Per-axis std within 5 sampling sds (relative sd of a std estimate is 1/sqrt(2m)).
    std = np.std(p2 - p, axis=0)
    assert np.all(np.abs(std / 0.003 - 1) < 5 / np.sqrt(2 * m))
    # Angle alpha ~ N(0, 0.2^2): mean alpha^2 = 0.04 with relative sd sqrt(2/m) = 1 %.
    angle = np.arccos(np.clip(np.sum(n * n2, axis=1), -1, 1))
    assert abs(np.mean(angle**2) / 0.04 - 1) < 5 * np.sqrt(2 / m)
    # The tangent direction is isotropic: the mean displacement is near zero.
    assert np.linalg.norm(np.mean(n2 - n, axis=0)) < 0.01


def test_perturb_zero_noise_is_identity_and_normalises():
    p, n = sample_bracket(50, _rng())
    p2, n2 = perturb(p, 3 * n, _rng(), position_noise=0.0, angle_noise=0.0)
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_allclose(n2, n, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"position_noise": -1.0, "angle_noise": 0.1}, "position_noise"),
        ({"position_noise": 0.001, "angle_noise": float("inf")}, "angle_noise"),
    ],
)
def test_perturb_rejects_bad_noise(kwargs, match):
    with pytest.raises(InputError, match=match):
        perturb(np.zeros((2, 3)), np.ones((2, 3)), _rng(), **kwargs)


def test_perturb_poses_noise_levels():
    m = 20_000
    p, n = sample_mug(m, _rng(1))
    g, q = surface_grasps(p, n, _rng(2))
    g2, q2 = perturb_poses(g, q, _rng(3), position_noise=0.003, angle_noise=0.2)
    assert g2.shape == (m, 3)
    assert q2.shape == (m, 4)
    np.testing.assert_allclose(np.linalg.norm(q2, axis=1), 1.0, atol=1e-12)
    assert np.all(q2[:, 0] >= 0)
    angle = (
        Rotation.from_quat(q[:, [1, 2, 3, 0]]).inv() * Rotation.from_quat(q2[:, [1, 2, 3, 0]])
    ).magnitude()
    assert abs(np.mean(angle**2) / 0.04 - 1) < 5 * np.sqrt(2 / m)
    std = np.std(g2 - g, axis=0)
    assert np.all(np.abs(std / 0.003 - 1) < 5 / np.sqrt(2 * m))


def test_perturb_poses_zero_noise_is_identity():
    q = Rotation.random(20, random_state=1).as_quat()[:, [3, 0, 1, 2]]
    _, q2 = perturb_poses(np.zeros((20, 3)), q, _rng(), position_noise=0.0, angle_noise=0.0)
    np.testing.assert_allclose(np.abs(np.sum(q * q2, axis=1)), 1.0, atol=1e-12)


def test_perturb_poses_rejects_bad_quaternions():
    with pytest.raises(InputError, match=r"quaternions with shape \(n, 4\)"):
        perturb_poses(np.zeros((2, 3)), np.ones((2, 3)), _rng(), position_noise=0, angle_noise=0)
