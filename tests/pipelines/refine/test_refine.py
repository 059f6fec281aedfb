"""Tests of edgeparts.pipelines.refine: the gtsam grasp refinement on simulated explorations.

Every statistical assertion runs on fixed seeds, so it is deterministic and cannot flake;
the tolerances say how far the seeded figures may drift (e.g. after a gtsam upgrade) before
the behaviour is considered broken.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from edgeparts.errors import InputError
from edgeparts.pipelines.refine import (
    GraspObservations,
    RefinedGrasps,
    RefineSettings,
    RobustLoss,
    grasp_errors,
    mount_from_markers,
    naive_grasps,
    nees,
    refine_grasps,
    se3_exp,
    se3_log,
    simulate_observations,
)

ZERO = (0.0, 0.0)
# The noise the simulator draws by default, as refine settings: a correctly specified model.
MATCHED = {
    "kinematic_sigma": (math.radians(0.2), 0.001),
    "vision_sigma": (math.radians(1.5), 0.003),
    "marker_sigma": (math.radians(1.0), 0.002),
}


def _noise_free(n: int, seed: int, **kwargs):
    return simulate_observations(
        n,
        np.random.default_rng(seed),
        outlier_fraction=0.0,
        extrinsic=kwargs.pop("extrinsic", ZERO),
        kinematic_noise=ZERO,
        vision_noise=ZERO,
        marker_noise=ZERO,
        **kwargs,
    )


def _pooled(seeds, settings: RefineSettings, **kwargs):
    """Refined and naive translation errors, rotation errors and NEES pooled over seeds."""
    out: dict[str, list] = {"err": [], "rot": [], "naive": [], "naive_inlier": [], "nees": []}
    for seed in seeds:
        obs, truth = simulate_observations(16, np.random.default_rng(seed), **kwargs)
        res = refine_grasps(obs, settings)
        err, rot = grasp_errors(res.gripper2object, truth["gripper2object"])
        naive, _ = grasp_errors(naive_grasps(obs), truth["gripper2object"])
        out["err"] += list(err)
        out["rot"] += list(rot)
        out["naive"] += list(naive)
        out["naive_inlier"] += list(naive[~truth["vision_outlier"]])
        out["nees"] += list(nees(res.gripper2object, res.covariance, truth["gripper2object"]))
    return {k: np.asarray(v) for k, v in out.items()}


def test_se3_exp_log_match_gtsam():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(20, 6)) * 0.8
    xi[0] = 0.0
    xi[1, :3] = 1e-9
    T = se3_exp(xi)
    for i in range(20):
        np.testing.assert_allclose(T[i], gtsam.Pose3.Expmap(xi[i]).matrix(), atol=1e-12)
        np.testing.assert_allclose(se3_log(T[i]), gtsam.Pose3.Logmap(gtsam.Pose3(T[i])), atol=1e-9)
    np.testing.assert_allclose(se3_log(T), xi, atol=1e-9)


def test_noise_free_refine_returns_truth_and_naive_is_exact_without_extrinsic_error():
    obs, truth = _noise_free(8, 1, trials_per_placement=2)
    np.testing.assert_allclose(naive_grasps(obs), truth["gripper2object"], atol=1e-12)
    res = refine_grasps(obs)
    np.testing.assert_allclose(res.gripper2object, truth["gripper2object"], atol=1e-6)
    np.testing.assert_allclose(res.extrinsic, np.eye(4), atol=1e-6)
    assert res.observable.all()
    assert not res.vision_outlier.any()
    assert not res.marker_outlier.any()
    assert res.final_error < 1e-9


def test_mount_from_markers_is_exact_without_noise_and_ignores_missing_rows():
    obs, truth = _noise_free(6, 4, extrinsic=(math.radians(1.0), 0.01))
    E = mount_from_markers(obs.gripper2base, obs.gripper2cam, obs.cam2base_close)
    np.testing.assert_allclose(E, truth["extrinsic"], atol=1e-9)
    markers = np.array(obs.gripper2cam)
    markers[:3] = np.nan
    E = mount_from_markers(obs.gripper2base, markers, obs.cam2base_close)
    np.testing.assert_allclose(E, truth["extrinsic"], atol=1e-9)
    markers[:] = np.nan
    np.testing.assert_array_equal(
        mount_from_markers(obs.gripper2base, markers, obs.cam2base_close), np.eye(4)
    )


def test_noise_free_with_extrinsic_error_is_recovered_from_markers():
    # Only the prior at the identity pulls E, by about (prior information / marker
    # information) of E: 0.5% with the default prior, 1e-6 with a 10 rad / 10 m one.
    obs, truth = _noise_free(8, 2, extrinsic=(math.radians(1.0), 0.01))
    res = refine_grasps(obs, RefineSettings(extrinsic_sigma=(10.0, 10.0)))
    err, rot = grasp_errors(res.gripper2object, truth["gripper2object"])
    assert err.max() < 1e-6
    assert rot.max() < 1e-6
    np.testing.assert_allclose(res.extrinsic, truth["extrinsic"], atol=1e-6)
    pulled = refine_grasps(obs)
    err, rot = grasp_errors(pulled.gripper2object, truth["gripper2object"])
    assert 1e-6 < rot.max() < 0.01 * math.radians(1.0)
    naive, _ = grasp_errors(naive_grasps(obs), truth["gripper2object"])
    assert naive.min() > 1e-3


def test_shapes_types_and_readonly():
    obs, _ = simulate_observations(6, np.random.default_rng(3), trials_per_placement=3)
    res = refine_grasps(obs)
    assert isinstance(res, RefinedGrasps)
    for name in ("gripper2object", "object2base", "gripper2base"):
        assert getattr(res, name).shape == (6, 4, 4)
    assert res.covariance.shape == (6, 6, 6)
    assert res.extrinsic.shape == (4, 4)
    assert res.extrinsic_covariance.shape == (6, 6)
    for name in ("vision_outlier", "marker_outlier", "observable"):
        assert getattr(res, name).dtype == bool
        assert getattr(res, name).shape == (6,)
    assert res.vision_residual.shape == res.marker_residual.shape == (6,)
    assert res.iterations >= 1
    assert res.final_error <= res.initial_error
    np.testing.assert_allclose(res.covariance, np.swapaxes(res.covariance, 1, 2), atol=1e-15)
    assert (np.linalg.eigvalsh(res.covariance) > 0).all()
    with pytest.raises(ValueError, match="read-only"):
        res.gripper2object[0, 0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        obs.object2cam[0, 0, 0] = 1.0
    # The refined object pose is shared within a placement.
    np.testing.assert_allclose(res.object2base[0], res.object2base[2], atol=0)


def test_synthetic_exploration_beats_naive_with_consistent_covariance():
    # 16 trials in 2 placements of 8, 20% vision outliers, 10% marker outliers, a 1 deg /
    # 1 cm mounting error, correctly specified noise. Seeded: measured median 2.8 mm vs
    # naive 14.4 mm, rotation 0.73 deg, mean NEES 4.3 over 48 grasps. Huber's down-weighting
    # of inliers (6-D residual norms above k = 1.345) inflates the covariance, so the
    # NEES sits below 6; [3, 9] is the band of a usable covariance (a broken one is off by
    # factors of 10), wide enough for seed-to-seed variation of the mean of 48 correlated
    # chi^2_6 draws.
    r = _pooled(range(3), RefineSettings(**MATCHED), trials_per_placement=8)
    med, naive = np.median(r["err"]), np.median(r["naive"])
    assert med <= 0.005
    assert med <= naive / 5
    assert np.median(r["rot"]) < math.radians(1.5)
    assert 3.0 <= np.mean(r["nees"]) <= 9.0


def test_without_markers_the_mounting_bias_remains():
    # Documented behaviour: without the gripper tracker, E is seen only through the small
    # head motions between the views of a placement, which is too weak: the refined grasps
    # keep an error of the size of the naive (inlier) bias, and E's marginal stays broad.
    # Seeded: 22.6 mm refined vs 13.3 mm naive inliers; E std >= 2.7 cm of a 5 cm prior.
    settings = RefineSettings()
    r = _pooled(range(3), settings, trials_per_placement=8, with_markers=False)
    assert np.median(r["err"]) >= 0.7 * np.median(r["naive_inlier"])
    obs, _ = simulate_observations(
        16, np.random.default_rng(0), trials_per_placement=8, with_markers=False
    )
    res = refine_grasps(obs, settings)
    assert np.sqrt(np.diag(res.extrinsic_covariance)[3:]).min() > 0.4 * 0.05
    assert not res.marker_outlier.any()
    assert np.isnan(res.marker_residual).all()
    # With markers E is determined far better than the prior.
    obs_m, _ = simulate_observations(16, np.random.default_rng(0), trials_per_placement=8)
    res_m = refine_grasps(obs_m, settings)
    assert np.sqrt(np.diag(res_m.extrinsic_covariance)[3:]).max() < 0.1 * 0.05


def test_plain_least_squares_is_worse_than_huber_under_outliers():
    # Seeded: Huber 3.0 mm median / 4.9 mm p95, plain L2 5.4 mm / 23.8 mm.
    huber = _pooled(range(3), RefineSettings(), trials_per_placement=8)
    plain = _pooled(range(3), RefineSettings(robust="none"), trials_per_placement=8)
    assert np.median(plain["err"]) > 1.5 * np.median(huber["err"])
    assert np.percentile(plain["err"], 95) > 2 * np.percentile(huber["err"], 95)


def test_injected_outliers_are_flagged():
    flagged_out, flagged_in, marker_out, marker_in = [], [], [], []
    for seed in range(3):
        obs, truth = simulate_observations(
            16, np.random.default_rng(seed), trials_per_placement=8, marker_outlier_fraction=0.2
        )
        res = refine_grasps(obs)
        vo, mo = truth["vision_outlier"], truth["marker_outlier"]
        flagged_out += list(res.vision_outlier[vo])
        flagged_in += list(res.vision_outlier[~vo])
        marker_out += list(res.marker_outlier[mo])
        marker_in += list(res.marker_outlier[~mo])
        # Flags are the residual threshold.
        np.testing.assert_array_equal(res.vision_outlier, res.vision_residual > 3.0)
    assert len(flagged_out) >= 5
    assert len(marker_out) >= 5
    assert np.mean(flagged_out) >= 0.8
    assert np.mean(marker_out) >= 0.8
    assert np.mean(flagged_in) <= 0.1
    assert np.mean(marker_in) <= 0.1


def _random_rigid(rng: np.random.Generator) -> np.ndarray:
    return se3_exp(np.concatenate([rng.normal(size=3), rng.normal(size=3) * 2.0]))


def test_moving_the_world_does_not_change_gripper2object():
    obs, _ = simulate_observations(10, np.random.default_rng(4), trials_per_placement=5)
    W = _random_rigid(np.random.default_rng(5))
    assert obs.gripper2cam is not None
    assert obs.cam2base_close is not None
    moved = GraspObservations(
        gripper2base=W @ obs.gripper2base,
        object2cam=obs.object2cam,
        cam2base_view=W @ obs.cam2base_view,
        gripper2cam=obs.gripper2cam,
        cam2base_close=W @ obs.cam2base_close,
        placement=obs.placement,
    )
    a, b = refine_grasps(obs), refine_grasps(moved)
    np.testing.assert_allclose(b.gripper2object, a.gripper2object, atol=1e-6)
    np.testing.assert_allclose(b.object2base, W @ a.object2base, atol=1e-6)
    np.testing.assert_allclose(b.extrinsic, a.extrinsic, atol=1e-6)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(naive_grasps(moved), naive_grasps(obs), atol=1e-9)


def test_missing_vision_marks_trials_unobservable():
    obs, _truth = simulate_observations(8, np.random.default_rng(6), trials_per_placement=1)
    Z = np.array(obs.object2cam)
    Z[[2, 5]] = np.nan
    C = np.array(obs.cam2base_view)
    C[5] = np.nan  # the camera pose may be missing where the vision estimate is
    missing = GraspObservations(
        obs.gripper2base, Z, C, obs.gripper2cam, obs.cam2base_close, obs.placement
    )
    res = refine_grasps(missing)
    expected = np.ones(8, dtype=bool)
    expected[[2, 5]] = False
    np.testing.assert_array_equal(res.observable, expected)
    assert np.isnan(res.gripper2object[[2, 5]]).all()
    assert np.isnan(res.covariance[[2, 5]]).all()
    assert np.isnan(res.vision_residual[[2, 5]]).all()
    assert np.isfinite(res.gripper2object[expected]).all()
    assert np.isfinite(res.gripper2base).all()
    assert np.isnan(naive_grasps(missing)[[2, 5]]).all()
    # A trial without its own estimate is still observable when its placement was seen.
    shared = GraspObservations(
        obs.gripper2base, Z, C, obs.gripper2cam, obs.cam2base_close, np.arange(8) // 4
    )
    assert refine_grasps(shared).observable.all()
    none = GraspObservations(
        obs.gripper2base, np.full_like(Z, np.nan), C, obs.gripper2cam, obs.cam2base_close
    )
    with pytest.raises(InputError, match="at least one trial with a vision measurement"):
        refine_grasps(none)


def test_covariance_matches_monte_carlo_without_robust_noise():
    # Reference: the spread of gripper2object over re-sampled measurement noise (same truth,
    # plain least squares, correctly specified noise, no outliers). 200 draws: a variance
    # estimate has a relative std of 10%, so diagonal ratios in [0.7, 1.4] and a mean NEES
    # in [5, 7] (its std is sqrt(12 / 200) = 0.25) are ~3-sigma bands; the seeds are fixed.
    clean, truth = _noise_free(6, 7, extrinsic=(math.radians(1.0), 0.01), trials_per_placement=3)
    settings = RefineSettings(robust=RobustLoss.NONE, **MATCHED)
    rng = np.random.default_rng(8)

    def perturb(T: np.ndarray, sigma: tuple[float, float]) -> np.ndarray:
        return T @ se3_exp(rng.normal(size=(T.shape[0], 6)) * np.repeat(sigma, 3))

    xis, scores, covs = [], [], []
    assert clean.gripper2cam is not None
    for _ in range(200):
        obs = GraspObservations(
            gripper2base=perturb(clean.gripper2base, MATCHED["kinematic_sigma"]),
            object2cam=perturb(clean.object2cam, MATCHED["vision_sigma"]),
            cam2base_view=clean.cam2base_view,
            gripper2cam=perturb(clean.gripper2cam, MATCHED["marker_sigma"]),
            cam2base_close=clean.cam2base_close,
            placement=clean.placement,
        )
        res = refine_grasps(obs, settings)
        g = res.gripper2object
        # covariance convention: truth = estimate exp(xi)
        xis.append(se3_log(np.linalg.inv(g) @ truth["gripper2object"]))
        scores.append(nees(g, res.covariance, truth["gripper2object"]))
        covs.append(res.covariance)
    xi = np.stack(xis)  # (200, 6 trials, 6)
    empirical = np.einsum("kni,knj->nij", xi, xi) / xi.shape[0]
    reported = np.mean(covs, axis=0)
    ratio = np.diagonal(empirical, axis1=1, axis2=2) / np.diagonal(reported, axis1=1, axis2=2)
    assert ratio.min() > 0.7
    assert ratio.max() < 1.4
    assert 5.0 <= np.mean(scores) <= 7.0
    # Off-diagonal structure too: whitened empirical covariance close to the identity.
    L = np.linalg.cholesky(reported)
    white = np.linalg.solve(L, np.linalg.solve(L, empirical).swapaxes(1, 2))
    assert np.abs(white - np.eye(6)).max() < 0.4


def test_grasp_errors_and_nees_against_loops():
    rng = np.random.default_rng(9)
    truth = se3_exp(rng.normal(size=(5, 6)))
    est = truth @ se3_exp(rng.normal(size=(5, 6)) * 0.1)
    est[3] = np.nan
    trans, rot = grasp_errors(est, truth)
    A = rng.normal(size=(5, 6, 6))
    cov = A @ np.swapaxes(A, 1, 2) + np.eye(6)
    score = nees(est, cov, truth)
    for i in range(5):
        if i == 3:
            assert np.isnan(trans[i])
            assert np.isnan(rot[i])
            assert np.isnan(score[i])
            continue
        assert trans[i] == pytest.approx(np.linalg.norm(est[i, :3, 3] - truth[i, :3, 3]))
        R = truth[i, :3, :3].T @ est[i, :3, :3]
        assert rot[i] == pytest.approx(gtsam.Rot3(R).axisAngle()[1], abs=1e-9)
        xi = gtsam.Pose3.Logmap(gtsam.Pose3(est[i]).between(gtsam.Pose3(truth[i])))
        assert score[i] == pytest.approx(xi @ np.linalg.solve(cov[i], xi))


def test_simulation_is_seeded_and_honest():
    a, ta = simulate_observations(8, np.random.default_rng(10))
    b, tb = simulate_observations(8, np.random.default_rng(10))
    np.testing.assert_array_equal(a.object2cam, b.object2cam)
    np.testing.assert_array_equal(ta["gripper2object"], tb["gripper2object"])
    # The measurement model: true camera = tf camera @ E.
    np.testing.assert_allclose(a.cam2base_view @ ta["extrinsic"], ta["cam2base_view"], atol=1e-12)
    g2o = np.linalg.inv(ta["object2base"]) @ ta["gripper2base"]
    np.testing.assert_allclose(g2o, ta["gripper2object"], atol=1e-12)
    # Objects about 0.85 m from the camera, grasps 6-12 cm from the object centre.
    dist = np.linalg.norm(ta["object2base"][:, :3, 3] - ta["cam2base_view"][:, :3, 3], axis=1)
    assert ((dist > 0.6) & (dist < 1.1)).all()
    reach = np.linalg.norm(ta["gripper2object"][:, :3, 3], axis=1)
    assert ((reach >= 0.06) & (reach <= 0.12)).all()
    none, _ = simulate_observations(4, np.random.default_rng(0), with_markers=False)
    assert none.gripper2cam is None
    assert none.cam2base_close is None
    with pytest.raises(InputError, match="outlier_fraction"):
        simulate_observations(4, np.random.default_rng(0), outlier_fraction=1.5)
    with pytest.raises(InputError, match="rng"):
        simulate_observations(4, 0)  # type: ignore[arg-type]


def _valid(n: int = 4):
    obs, _ = simulate_observations(n, np.random.default_rng(11))
    return obs


def test_observation_errors():
    obs = _valid()
    G, Z, C = np.array(obs.gripper2base), np.array(obs.object2cam), np.array(obs.cam2base_view)
    M, Cc = obs.gripper2cam, obs.cam2base_close
    with pytest.raises(InputError, match=r"gripper2base with shape \(n, 4, 4\)"):
        GraspObservations(G[:, :3], Z, C)
    with pytest.raises(InputError, match=r"object2cam with shape \(4, 4, 4\)"):
        GraspObservations(G, Z[:3], C)
    bad = G.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(InputError, match="gripper2base to be finite"):
        GraspObservations(bad, Z, C)
    bad = G.copy()
    bad[2, :3, :3] *= 1.1
    with pytest.raises(InputError, match="not orthonormal"):
        GraspObservations(bad, Z, C)
    bad = Z.copy()
    bad[0, :3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(InputError, match="reflection"):
        GraspObservations(G, bad, C)
    bad = Z.copy()
    bad[0, 0, 3] = np.nan
    with pytest.raises(InputError, match="entirely NaN"):
        GraspObservations(G, bad, C)
    bad = C.copy()
    bad[1] = np.nan
    with pytest.raises(InputError, match="cam2base_view to be finite where object2cam"):
        GraspObservations(G, Z, bad)
    with pytest.raises(InputError, match="both given or both None"):
        GraspObservations(G, Z, C, gripper2cam=M)
    with pytest.raises(InputError, match="placement"):
        GraspObservations(G, Z, C, placement=np.zeros(3, dtype=int))
    with pytest.raises(InputError, match="placement"):
        GraspObservations(G, Z, C, placement=np.zeros(4))
    with pytest.raises(InputError, match="at least one trial"):
        GraspObservations(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), np.zeros((0, 4, 4)))
    assert GraspObservations(G, Z, C, M, Cc).n == 4


def test_settings_and_function_errors():
    with pytest.raises(InputError, match=r"vision_sigma\[1\]"):
        RefineSettings(vision_sigma=(0.01, -0.002))
    with pytest.raises(InputError, match=r"kinematic_sigma\[0\]"):
        RefineSettings(kinematic_sigma=(float("nan"), 0.001))
    with pytest.raises(InputError, match="extrinsic_sigma to be a pair"):
        RefineSettings(extrinsic_sigma=0.1)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="Unknown robust loss 'cauchy'"):
        RefineSettings(robust="cauchy")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="huber_k"):
        RefineSettings(huber_k=0.0)
    with pytest.raises(InputError, match="outlier_threshold"):
        RefineSettings(outlier_threshold=float("inf"))
    with pytest.raises(InputError, match="max_iterations"):
        RefineSettings(max_iterations=0)
    assert RefineSettings(robust="none").robust is RobustLoss.NONE
    with pytest.raises(InputError, match="settings to be a RefineSettings"):
        refine_grasps(_valid(), settings={"robust": "none"})  # type: ignore[arg-type]
    T = se3_exp(np.zeros((3, 6)))
    with pytest.raises(InputError, match="estimate with the shape of truth"):
        grasp_errors(T[:2], T)
    with pytest.raises(InputError, match=r"covariance with shape \(3, 6, 6\)"):
        nees(T, np.zeros((3, 3, 3)), T)
