"""Tests of edgeparts.pose (pose density and alignment) and edgeparts.ppf."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgeparts import geometry, ppf
from edgeparts.datasets.solids import perturb, sample_bracket, sample_mug
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.pose import AlignmentOptions, PoseScorer, align, powered_pose_samples


def random_pose(rng):
    return geometry.transform_from_pq(
        rng.uniform(-0.3, 0.3, (1, 3)), geometry.random_quaternions(1, rng)
    )[0]


def errors(est, true, points):
    add = np.mean(
        np.linalg.norm(
            (points @ est[:3, :3].T + est[:3, 3]) - (points @ true[:3, :3].T + true[:3, 3]), axis=1
        )
    )
    rel = est[:3, :3].T @ true[:3, :3]
    return add, math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))


def scene_of(sampler, rng, symmetry="directed", n_model=1500, n_scene=2500):
    mp, mn = sampler(n_model, rng)
    true = random_pose(rng)
    sp, sn = geometry.transform_oriented_points(true, *sampler(n_scene, rng))
    sp, sn = perturb(sp, sn, rng, position_noise=0.001, angle_noise=0.09)
    model = OrientedPointDensity(0.004, 0.3, symmetry=symmetry).fit(mp, mn)
    scene = OrientedPointDensity(0.004, 0.3, symmetry=symmetry).fit(sp, sn)
    return model, scene, true


@pytest.mark.parametrize("seed", [0, 1])
def test_alignment_recovers_a_known_pose_of_an_asymmetric_object(seed):
    rng = np.random.default_rng(seed)
    model, scene, true = scene_of(sample_bracket, rng)
    result = align(model, scene, rng=rng)
    add, rot = errors(result.best_pose, true, model.positions_)
    assert add < 0.002
    assert rot < 2.0
    assert result.poses.shape[1:] == (4, 4)
    assert result.log_q.shape == (len(result.poses),)
    assert np.all(np.diff(result.log_q) <= 0)  # no viewpoint: ranked by q
    assert np.all(result.support <= 2.0)
    assert result.weights.sum() == pytest.approx(1.0)


def test_the_handle_decides_the_roll_of_a_mug():
    rng = np.random.default_rng(2)
    model, scene, true = scene_of(sample_mug, rng)
    add, rot = errors(align(model, scene, rng=rng).best_pose, true, model.positions_)
    assert add < 0.002
    assert rot < 2.0


def test_edges_with_axial_directions_align_too():
    rng = np.random.default_rng(3)
    model, scene, true = scene_of(sample_bracket, rng, symmetry="axial")
    add, rot = errors(align(model, scene, rng=rng).best_pose, true, model.positions_)
    assert add < 0.003
    assert rot < 3.0


def test_a_small_part_finds_its_place_in_a_large_object():
    rng = np.random.default_rng(4)
    p, n = sample_bracket(3000, rng)
    obj = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(p, n)
    # The boss (the cylinder on the top face) and a little of the face around it.
    mask = np.linalg.norm(p - [0.03, 0.012, 0.03], axis=1) < 0.03
    part = obj.subset(mask)
    true = random_pose(rng)
    moved = obj.transformed(true)
    add, _ = errors(align(part, moved, rng=rng).best_pose, true, part.positions_)
    assert add < 0.003


def test_alignment_is_deterministic_for_a_seed():
    model, scene, _ = scene_of(sample_bracket, np.random.default_rng(5), n_model=800, n_scene=1000)
    a = align(model, scene, rng=np.random.default_rng(9))
    b = align(model, scene, rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.log_q, b.log_q)


def test_centres_and_samples_estimate_the_same_pose_density():
    # Both estimate Eq. 6; the Rao-Blackwellised one has no kernel noise. With 40000 samples
    # the literal Monte Carlo has a relative standard error near 1%.
    rng = np.random.default_rng(6)
    p, n = sample_bracket(1500, rng)
    dens = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(p, n)
    shift = np.eye(4)
    shift[0, 3] = 0.003
    poses = np.stack([np.eye(4), shift])
    centres = PoseScorer(dens, dens, n_samples=1500, rng=rng).log_q(poses)
    samples = PoseScorer(dens, dens, n_samples=40_000, rng=rng, method="samples").log_q(poses)
    np.testing.assert_allclose(samples, centres, atol=0.05)
    assert centres[0] > centres[1]


def test_pose_density_is_invariant_to_moving_the_scene():
    rng = np.random.default_rng(7)
    p, n = sample_bracket(800, rng)
    dens = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(p, n)
    T = random_pose(rng)
    poses = np.stack([np.eye(4), random_pose(rng)])
    base = PoseScorer(dens, dens, rng=np.random.default_rng(1)).log_q(poses)
    moved = PoseScorer(dens, dens.transformed(T), rng=np.random.default_rng(1)).log_q(T @ poses)
    np.testing.assert_allclose(moved, base, rtol=1e-9)


def test_powered_samples_concentrate_as_c_grows():
    rng = np.random.default_rng(8)
    model, scene, _ = scene_of(sample_bracket, rng, n_model=800, n_scene=1200)
    result = align(model, scene, rng=rng)
    spreads = []
    for c in (1.0, 50.0):
        poses, log_w = powered_pose_samples(
            result.scorer, result.poses[:1], c=c, n_samples=256, rng=rng
        )
        w = np.exp(log_w - log_w.max())
        w /= w.sum()
        spreads.append(w @ np.linalg.norm(poses[:, :3, 3] - result.best_pose[:3, 3], axis=1))
    assert spreads[1] < spreads[0]
    with pytest.raises(InputError, match="exponent c"):
        powered_pose_samples(result.scorer, result.poses, c=0.0, n_samples=4, rng=rng)


def test_powered_sample_weights_integrate_q_c_over_the_window():
    # Reference: plain Monte Carlo, uniform over the window (a 6-D ellipsoid of radius 4
    # nominal widths in the mode's local coordinates). The mean importance weight must
    # estimate the same integral of q^c: Eq. 12 compares these masses across parts.
    rng = np.random.default_rng(8)
    model, scene, _ = scene_of(sample_bracket, rng, n_model=800, n_scene=1200)
    result = align(model, scene, rng=rng)
    scorer, mode, c, window = result.scorer, result.poses[:1], 5.0, 4.0
    h2 = scorer.scene.position_bandwidth**2 + scorer.model.position_bandwidth**2
    ps = np.sqrt(3 * h2 / c)
    pts = scorer.model.positions_
    rs = min(np.pi / 4, ps / np.sqrt(np.mean(np.sum((pts - pts.mean(0)) ** 2, axis=1))))
    nominal = np.array([rs, rs, rs, ps, ps, ps])
    g = np.random.default_rng(1)
    d = g.normal(size=(4000, 6))
    d /= np.linalg.norm(d, axis=1)[:, None]
    x = d * (g.random(4000) ** (1 / 6))[:, None] * window * nominal
    R = geometry.matrix_from_rotvec(x[:, :3])
    local = np.tile(np.eye(4), (4000, 1, 1))
    local[:, :3, :3] = R
    local[:, :3, 3] = pts.mean(0) - R @ pts.mean(0) + x[:, 3:]
    q_c = np.exp(c * scorer.log_q(mode[0] @ local))
    volume = np.pi**3 / 6 * window**6 * np.prod(nominal)
    reference = np.log(q_c.mean() * volume)  # relative standard error ~2.5%
    for seed in range(2):
        _, log_w = powered_pose_samples(
            scorer, mode, c=c, n_samples=256, rng=np.random.default_rng(seed), window=window
        )
        estimate = np.log(np.mean(np.exp(log_w)))
        assert abs(estimate - reference) < 0.25  # measured within 0.1 at 512 draws
    with pytest.raises(InputError, match="window radius"):
        powered_pose_samples(scorer, mode, c=c, n_samples=4, rng=rng, window=0.0)


def test_rotations_to_x_and_voxel_sampling():
    rng = np.random.default_rng(9)
    n = geometry.random_directions(500, rng)
    n[0] = [-1.0, 0.0, 0.0]
    R = ppf.rotations_to_x(n)
    np.testing.assert_allclose(
        np.einsum("kij,kj->ki", R, n), np.tile([1.0, 0, 0], (500, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    p = rng.uniform(0, 0.1, (2000, 3))
    idx = ppf.voxel_sample(p, n.repeat(4, axis=0), 0.02, axial=False, rng=rng)
    assert len(np.unique(idx)) == len(idx) <= 2000


def test_bad_input():
    rng = np.random.default_rng(10)
    p, n = sample_bracket(200, rng)
    a = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(p, n)
    b = OrientedPointDensity(0.004, 0.3, symmetry="axial").fit(p, n)
    with pytest.raises(InputError, match="surface normals and edges do not mix"):
        align(a, b, rng=rng)
    with pytest.raises(InputError, match="fitted OrientedPointDensity"):
        align(OrientedPointDensity(0.004, 0.3), a, rng=rng)
    with pytest.raises(InputError, match="n_samples"):
        PoseScorer(a, a, n_samples=0, rng=rng)
    with pytest.raises(InputError, match="Unknown scoring method"):
        PoseScorer(a, a, rng=rng, method="max")


def test_a_partial_view_with_its_viewpoint_recovers_the_mug():
    # A mug seen from one camera (handle visible): q alone prefers upside-down fits of the
    # visible half; with the camera position the search judges what the camera would see.
    from edgeparts.datasets.observations import make_scene, sample_object

    seeds = np.random.SeedSequence([0, 0, 1, 0]).spawn(3)
    model_rng, scene_rng, align_rng = (np.random.default_rng(s) for s in seeds)
    mp, mn = sample_object("mug", 2000, model_rng)
    scene = make_scene("mug", "partial", scene_rng, n_points=3000)
    model = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(mp, mn)
    observed = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(
        scene.positions, scene.normals
    )
    result = align(model, observed, rng=align_rng, viewpoint=scene.cam2world[:3, 3])
    add, rot = errors(result.best_pose, scene.object2world, mp)
    assert add < 0.003
    assert rot < 3.0
    assert np.all(np.diff(result.support) <= 0)  # with a viewpoint: ranked by support
    with pytest.raises(InputError, match="viewpoint"):
        align(model, observed, rng=align_rng, viewpoint=[np.nan, 0.0, 0.0])


def sphere_points(n: int, rng, radius: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return radius * d, d


def test_the_upright_prior_keeps_a_cap_of_a_sphere_upright():
    # The bottom cap of a sphere fits the sphere anywhere: q alone cannot tell upright from
    # upside down. With max_tilt, every returned mode keeps the cap's z axis within it.
    rng = np.random.default_rng(0)
    p, n = sphere_points(3000, rng)
    cap = p[:, 2] < -0.03
    model = OrientedPointDensity(0.003, 0.2).fit(p[cap], n[cap])
    scene = OrientedPointDensity(0.003, 0.2).fit(*sphere_points(3000, rng))
    options = AlignmentOptions(n_modes=12, n_refine=24)
    free = align(model, scene, rng=np.random.default_rng(1), options=options)
    tilt = np.degrees(np.arccos(np.clip(free.poses[:, 2, 2], -1, 1)))
    assert tilt.max() > 60  # without the prior the cap also lands far from upright
    upright = AlignmentOptions(n_modes=12, n_refine=24, max_tilt=math.radians(30))
    kept = align(model, scene, rng=np.random.default_rng(1), options=upright)
    tilt = np.degrees(np.arccos(np.clip(kept.poses[:, 2, 2], -1, 1)))
    assert len(kept.poses) >= 1
    assert tilt.max() <= 30.0 + 1e-9
    # and the best one still fits: on the sphere within its kernel
    best = kept.best_pose
    moved = p[cap] @ best[:3, :3].T + best[:3, 3]
    assert np.median(np.abs(np.linalg.norm(moved, axis=1) - 0.05)) < 0.002


def test_the_upright_prior_yields_to_evidence():
    # A bottom cap in a scene that holds only a top cap: its one good fit is upside down,
    # and the prior does not hide it (its q beats every upright pose by far).
    rng = np.random.default_rng(2)
    p, n = sphere_points(3000, rng)
    cap = p[:, 2] < -0.03
    model = OrientedPointDensity(0.003, 0.2).fit(p[cap], n[cap])
    q, m = sphere_points(3000, rng)
    scene = OrientedPointDensity(0.003, 0.2).fit(q[q[:, 2] > 0.03], m[q[:, 2] > 0.03])
    options = AlignmentOptions(max_tilt=math.radians(30))
    result = align(model, scene, rng=np.random.default_rng(3), options=options)
    assert result.best_pose[2, 2] < -0.95  # upside down
    moved = p[cap] @ result.best_pose[:3, :3].T + result.best_pose[:3, 3]
    assert np.median(np.abs(np.linalg.norm(moved, axis=1) - 0.05)) < 0.002
    with pytest.raises(InputError, match="max_tilt"):
        AlignmentOptions(max_tilt=4.0)
    with pytest.raises(InputError, match="n_modes"):
        AlignmentOptions(n_modes=0)
