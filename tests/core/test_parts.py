"""Tests of edgeparts.parts: candidates, h_o, f(p, o), m(p, L), ranking and transfer."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edgeparts import geometry
from edgeparts.datasets import testbed
from edgeparts.datasets.solids import surface_grasps
from edgeparts.density import OrientedPointDensity, PoseDensity, bhattacharyya
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel
from edgeparts.parts import (
    Rejection,
    TransferSettings,
    cut_part,
    dictionary_settings,
    generality,
    generate_candidates,
    part_generality,
    rank_parts,
    transfer,
    transferred_grasp_density,
)
from edgeparts.pose import align

VISUAL = (0.003, 0.25)


def handle_point(body: str) -> np.ndarray:
    """Where grasps on the handle of ``body`` are centred (see edgeparts.datasets.testbed)."""
    reach = testbed.HANDLE_MAJOR + testbed.HANDLE_MINOR + 0.02
    return testbed.handle_centre(body) + np.array([reach, 0.0, 0.0])


@pytest.fixture(scope="module")
def library():
    return testbed.handle_library(
        rng=np.random.default_rng(0), n_points=1200, n_grasps=160, visual_bandwidth=VISUAL
    )


def test_cut_part_keeps_what_is_inside_the_sphere(library):
    cyl = library["cylinder"]
    centre = handle_point("cylinder")
    part = cut_part(cyl, centre, 0.05)
    assert np.all(np.linalg.norm(part.visual.positions_ - centre, axis=1) <= 0.05)
    assert np.all(np.linalg.norm(part.grasps.positions_ - centre, axis=1) <= 0.05)
    inside = np.linalg.norm(cyl.visual.positions_ - centre, axis=1) <= 0.05
    assert part.n_points == inside.sum()
    assert part.visual.get_params() == cyl.visual.get_params()
    assert cut_part(cyl, centre, 0.001) in (Rejection.NO_GRASPS, Rejection.TOO_FEW_POINTS)
    assert cut_part(cyl, [1.0, 1.0, 1.0], 0.05) is Rejection.NO_GRASPS
    assert cut_part(cyl, centre, 0.03, min_points=10_000) is Rejection.TOO_FEW_POINTS


def test_candidates_follow_sec_iv_a_and_count_rejections(library):
    specs, rejected = generate_candidates(library, 40, rng=np.random.default_rng(1))
    assert len(specs) == 40
    for spec in specs:
        model = library[spec.source]
        assert 0 < spec.radius <= model.diameter
        part = cut_part(model, spec.centre, spec.radius)
        assert not isinstance(part, Rejection)
    again, _ = generate_candidates(library, 40, rng=np.random.default_rng(1))
    assert again == specs
    assert sum(rejected.values()) >= 0
    deduped, rej2 = generate_candidates(library, 40, rng=np.random.default_rng(1), dedupe=0.5)
    assert len(deduped) == 40
    assert rej2[Rejection.DUPLICATE] > 0
    with pytest.raises(InputError, match="too few visual points"):
        generate_candidates(
            library, 5, rng=np.random.default_rng(2), min_points=100_000, max_draws=30
        )


def test_generality_of_a_handle_part_peaks_at_an_interior_radius(library):
    # Paper Fig. 11: a part cut around a handle grasp of the cylinder, scored on the box,
    # which shares only the handle. Too small misses the handle, too large drags in the
    # body (which the box does not have): the best radius lies inside the range.
    cyl, box = library["cylinder"], library["box"]
    radii = [0.035, 0.05, 0.08, 0.15]
    values = []
    for r in radii:
        part = cut_part(cyl, handle_point("cylinder"), r, min_points=5)
        assert not isinstance(part, Rejection)
        values.append(
            generality(part, box, rng=np.random.default_rng(3), n_samples=2000).coefficient
        )
    best = int(np.argmax(values))
    assert 0 < best < len(radii) - 1, values
    assert values[best] > values[0] + 0.1
    assert values[best] > values[-1] + 0.1


def test_whole_asymmetric_object_predicts_itself():
    # Self-consistency at the paper's c = 5: a part equal to the whole object, on that
    # object. Measured 0.95-0.98 over seeds and pose counts (64 to 1024); 0.9 leaves room.
    rng = np.random.default_rng(4)
    p, n = testbed.asymmetric_blob(1500, rng)
    gp, gq = surface_grasps(*testbed.asymmetric_blob(300, rng), rng)
    model = ObjectModel(
        "blob",
        OrientedPointDensity(0.002, 0.2, symmetry="directed").fit(p, n),
        PoseDensity(0.005, 0.3).fit(gp, gq),
    )
    part = cut_part(model, np.zeros(3), 1.0)
    est = generality(part, model, rng=np.random.default_rng(5), n_samples=4000)
    assert est.coefficient >= 0.9
    assert est.stderr < 0.02
    # h_o converges: four times the alignments give the same f within Monte Carlo noise
    # (the windowed target of powered_pose_samples; without it f drifted down with J).
    many = transferred_grasp_density(
        part, model.visual, rng=np.random.default_rng(6), settings=TransferSettings(n_poses=256)
    )
    f_many = bhattacharyya(many.density, model.grasps, n_samples=4000, rng=np.random.default_rng(7))
    assert abs(f_many.coefficient - est.coefficient) < 0.05
    # A smaller c weights worse alignments more: h_o blurs and f drops.
    low = generality(
        part, model, settings=TransferSettings(c=1.0), rng=np.random.default_rng(5), n_samples=4000
    )
    assert low.coefficient < est.coefficient - 0.2


def test_transferred_density_is_normalised_and_on_the_target(library):
    part = cut_part(library["cylinder"], handle_point("cylinder"), 0.05)
    result = transferred_grasp_density(part, library["box"].visual, rng=np.random.default_rng(6))
    h = result.density
    assert isinstance(h, PoseDensity)
    assert h.total_weight_ == pytest.approx(1.0)
    assert result.poses.shape == (64, 4, 4)
    # The mass of h_o sits at the box's handle.
    w = h.weights_ / h.total_weight_
    d = np.linalg.norm(h.positions_ - handle_point("box"), axis=1)
    # Not all of it: the part also fits the box elsewhere, and q^c weighs those fits too.
    assert w @ (d < 0.06) > 0.4


def test_part_generality_averages_other_objects(library):
    part = cut_part(library["cylinder"], handle_point("cylinder"), 0.05)
    value, err, per = part_generality(part, library, rng=np.random.default_rng(7), n_samples=1000)
    assert set(per) == {"box", "sphere"}
    assert value == pytest.approx(np.mean([v for v, _ in per.values()]))
    assert err == pytest.approx(np.sqrt(sum(e**2 for _, e in per.values())) / 2)
    with pytest.raises(InputError, match="other than the part's source"):
        part_generality(part, ObjectLibrary([library["cylinder"]]), rng=np.random.default_rng(7))


@pytest.fixture(scope="module")
def ranking(library):
    return rank_parts(library, n_parts=30, keep=3, seed=11, n_samples=1500, progress=None)


def test_top_ranked_part_is_the_shared_handle(ranking):
    dictionary, report = ranking
    assert len(report.ranked) == 30
    assert [rp.generality for rp in report.ranked] == sorted(
        (rp.generality for rp in report.ranked), reverse=True
    )
    top = dictionary.parts[0].part
    # Its sphere is centred on a handle grasp, and what it carries are handle grasps (a
    # part may reach into the body; its few body grasps then only cost it a little).
    assert np.linalg.norm(top.centre - handle_point(top.source)) < 0.03
    on_handle = np.linalg.norm(top.grasps.positions_ - handle_point(top.source), axis=1) < 0.05
    assert on_handle.mean() > 0.8
    assert dictionary.parts[0].generality > report.ranked[-1].generality + 0.2


def test_transfer_to_a_new_object_lands_on_its_handle(ranking):
    from edgeparts.models import PartDictionary

    dictionary, _ = ranking
    p, n = testbed.handled_object("cone", 1200, np.random.default_rng(12))
    visual = OrientedPointDensity(*VISUAL, symmetry="directed").fit(p, n)
    # K = 1, the best part alone (Eq. 12 reduces to Eq. 7).
    best = PartDictionary(dictionary.parts[:1], c=dictionary.c)
    grasps = transfer(best, visual, n_grasps=200, rng=np.random.default_rng(13))
    near = np.linalg.norm(grasps.positions - handle_point("cone"), axis=1) < 0.04
    # Baseline: grasps facing random surface points of the cone, 20 mm out.
    random_grasps, _ = surface_grasps(p, n, np.random.default_rng(14))
    chance = np.mean(np.linalg.norm(random_grasps - handle_point("cone"), axis=1) < 0.04)
    # The best part may reach into the body, and a cone's body resembles a cylinder's about
    # as well as the handles resemble each other, so q^c also weighs body-on-body fits:
    # measured 0.32-0.79 near the handle over seeds and top parts, against ~0.07 by chance.
    assert near.mean() > 0.3
    assert near.mean() > 4 * chance
    # The alignments are the modes of q_p, as the search finds them from the same stream.
    (modes,) = grasps.alignments
    found = align(best.parts[0].part.visual, visual, rng=np.random.default_rng(13))
    np.testing.assert_array_equal(modes, found.poses)
    # K = 3: every part contributes where it fits, weighted by its resemblance (Eq. 12).
    grasps = transfer(dictionary, visual, n_grasps=200, rng=np.random.default_rng(13))
    assert grasps.positions.shape == (200, 3)
    assert grasps.quaternions.shape == (200, 4)
    assert grasps.part.shape == (200,)
    assert set(np.unique(grasps.part)) <= set(range(len(dictionary.parts)))
    assert np.all(np.isfinite(grasps.log_density))
    assert grasps.part_weights.shape == (3,)
    assert grasps.part_weights.sum() == pytest.approx(1.0)
    assert len(grasps.alignments) == 3
    for modes in grasps.alignments:
        assert modes.shape[1:] == (4, 4)
        assert len(modes) >= 1
        np.testing.assert_allclose(modes[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (len(modes), 1)))
    near = np.linalg.norm(grasps.positions - handle_point("cone"), axis=1) < 0.04
    assert near.mean() > 0.4  # measured 0.54-0.77 over seeds


def test_transfer_draws_grasps_with_a_narrower_kernel_on_request(ranking):
    dictionary, _ = ranking
    p, n = testbed.handled_object("cone", 1200, np.random.default_rng(12))
    visual = OrientedPointDensity(*VISUAL, symmetry="directed").fit(p, n)
    offsets = []
    for bandwidth in (None, (0.001, 0.02)):
        got = transfer(
            dictionary,
            visual,
            n_grasps=300,
            rng=np.random.default_rng(3),
            sample_bandwidth=bandwidth,
        )
        centres = got.density.positions_
        d = np.linalg.norm(got.positions[:, None] - centres[None], axis=2).min(axis=1)
        offsets.append(np.median(d))
        assert np.all(np.isfinite(got.log_density))  # still h_delta's own density
    # Per-axis std 1 mm instead of the parts' 5 mm: the draws hug the kernel centres. The
    # distance to the nearest centre is at most that to the draw's own centre, whose median
    # is 1.54 mm for a 1 mm Gaussian; the parts' kernels leave the draws farther out.
    assert offsets[1] < 0.0016
    assert offsets[0] > 1.3 * offsets[1]


def test_ranking_resumes_after_an_interruption(library, tmp_path):
    small = ObjectLibrary([library["cylinder"], library["box"]])
    kwargs = {"n_parts": 4, "keep": 2, "seed": 3, "n_samples": 500, "progress": None}
    reference, _ = rank_parts(small, **kwargs)
    seen = []

    def stop_after_two(index, result):
        seen.append(index)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rank_parts(small, checkpoint=tmp_path / "ck", on_part=stop_after_two, **kwargs)
    resumed, report = rank_parts(small, checkpoint=tmp_path / "ck", **kwargs)
    assert report.resumed == 2
    assert [rp.index for rp in resumed.parts] == [rp.index for rp in reference.parts]
    assert [rp.generality for rp in resumed.parts] == [rp.generality for rp in reference.parts]


def test_ranking_on_a_dask_cluster_matches_one_process(library):
    import distributed  # a required dependency (dask[distributed])

    small = ObjectLibrary([library["cylinder"], library["box"]])
    kwargs = {"n_parts": 3, "keep": 3, "seed": 5, "n_samples": 400, "progress": None}
    serial, _ = rank_parts(small, **kwargs)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote, _ = rank_parts(small, scheduler=cluster.scheduler_address, **kwargs)
    assert [rp.index for rp in remote.parts] == [rp.index for rp in serial.parts]
    assert [rp.generality for rp in remote.parts] == [rp.generality for rp in serial.parts]
    assert [rp.stderr for rp in remote.parts] == [rp.stderr for rp in serial.parts]


def test_bad_libraries_and_parameters_raise(library):
    with pytest.raises(InputError, match="empty"):
        rank_parts(ObjectLibrary([]), n_parts=2, keep=1, progress=None)
    no_grasps = ObjectModel("bare", library["box"].visual)
    with pytest.raises(InputError, match="no successful grasps"):
        rank_parts(
            ObjectLibrary([library["cylinder"], no_grasps]), n_parts=2, keep=1, progress=None
        )
    axial = ObjectModel(
        "edges",
        OrientedPointDensity(*VISUAL, symmetry="axial").fit(
            library["box"].visual.positions_, library["box"].visual.directions_
        ),
        library["box"].grasps,
    )
    with pytest.raises(InputError, match=r"kernel|symmetry"):
        rank_parts(ObjectLibrary([library["cylinder"], axial]), n_parts=2, keep=1, progress=None)
    with pytest.raises(InputError, match="keep"):
        rank_parts(library, n_parts=2, keep=5, progress=None)
    with pytest.raises(InputError, match="exponent c"):
        TransferSettings(c=0.0)
    with pytest.raises(InputError, match="number of grasps"):
        transfer(
            ranking_stub(library), library["box"].visual, n_grasps=0, rng=np.random.default_rng(0)
        )


def ranking_stub(library):
    from edgeparts.models import PartDictionary, RankedPart

    part = cut_part(library["cylinder"], handle_point("cylinder"), 0.05)
    return PartDictionary([RankedPart(part, 0.5, 0.01, {"box": (0.5, 0.01)}, 0)], c=5.0)


def test_ranking_on_a_local_process_pool_matches_one_process(library):
    small = ObjectLibrary([library["cylinder"], library["box"]])
    kwargs = {"n_parts": 3, "keep": 3, "seed": 8, "n_samples": 400, "progress": None}
    serial, _ = rank_parts(small, **kwargs)
    pooled, _ = rank_parts(small, workers=2, **kwargs)
    assert [rp.index for rp in pooled.parts] == [rp.index for rp in serial.parts]
    assert [rp.generality for rp in pooled.parts] == [rp.generality for rp in serial.parts]


def test_transfer_settings_validate_and_round_trip():
    from edgeparts.parts import PartWeights, PoseSource
    from edgeparts.pose import AlignmentOptions

    default = TransferSettings()
    assert default.c == 5.0
    assert default.poses is PoseSource.SAMPLED
    assert default.part_weights is PartWeights.ABSOLUTE
    custom = TransferSettings(
        c=20,
        poses="modes",
        n_poses=32,
        bandwidth=(0.002, 0.05),
        part_weights="equal",
        alignment=AlignmentOptions(n_modes=24, n_refine=32, max_tilt=0.5),
    )
    assert custom.poses is PoseSource.MODES
    back = TransferSettings.from_dict(json.loads(json.dumps(custom.as_dict())))
    assert back == custom
    assert TransferSettings.from_dict({}) == default
    for bad, match in [
        ({"c": 0}, "exponent c"),
        ({"c": float("nan")}, "exponent c"),
        ({"poses": "median"}, "pose source"),
        ({"part_weights": "big"}, "part weighting"),
        ({"n_poses": 0}, "n_poses"),
        ({"bandwidth": (0.0, 0.1)}, "ranking bandwidth"),
    ]:
        with pytest.raises(InputError, match=match):
            TransferSettings(**bad)
    with pytest.raises(InputError, match="Unknown transfer settings"):
        TransferSettings.from_dict({"sigma": 1})


def test_modes_take_the_alignments_at_the_modes_without_blur(library):
    part = cut_part(library["cylinder"], handle_point("cylinder"), 0.05)
    visual = library["box"].visual
    settings = TransferSettings(poses="modes")
    result = transferred_grasp_density(
        part, visual, rng=np.random.default_rng(6), settings=settings
    )
    found = align(part.visual, visual, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(result.poses, found.poses)
    np.testing.assert_allclose(result.log_weights, 5.0 * found.log_q)
    # h_o is g_p moved by the modes: its kernels are the part's, moved, weighted by q^c.
    assert result.density.n_kernels_ <= len(found.poses) * part.n_grasps
    w = np.exp(5.0 * (found.log_q - found.log_q.max()))
    best = int(np.argmax(w))
    moved = part.grasps.positions_ @ found.poses[best, :3, :3].T + found.poses[best, :3, 3]
    d = np.linalg.norm(result.density.positions_[:, None] - moved[None], axis=2).min(axis=0)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    # f with the paper's sampled alignments and with the modes agree on a good part
    f_modes = generality(part, library["box"], rng=np.random.default_rng(3), settings=settings)
    f_paper = generality(part, library["box"], rng=np.random.default_rng(3))
    assert abs(f_modes.coefficient - f_paper.coefficient) < 0.25


def test_a_narrow_ranking_kernel_sees_what_the_broad_one_forgives(library):
    # f of the object's own grasps against themselves rotated by 5 deg: the broad (5 mm,
    # 0.3 rad) kernel barely notices, a (2 mm, 0.03 rad) kernel does (NOTES: 0.99 vs 0.34).
    model = library["box"]
    g = model.grasps
    turn = geometry.matrix_from_rotvec(np.array([0.0, 0.0, np.radians(5.0)]))
    rot = geometry.quaternion_multiply(geometry.quaternion_from_matrix(turn[None]), g.quaternions_)
    values = []
    for bw in (None, (0.002, 0.03)):
        h = PoseDensity(*(bw or (g.position_bandwidth, g.orientation_bandwidth))).fit(
            g.positions_, rot
        )
        ref = g if bw is None else PoseDensity(*bw).fit(g.positions_, g.quaternions_)
        values.append(bhattacharyya(h, ref, n_samples=3000, rng=np.random.default_rng(1))[0])
    assert values[0] > 0.9
    assert values[1] < 0.6


def test_equal_part_weights_give_every_part_its_share(ranking):
    dictionary, _ = ranking
    p, n = testbed.handled_object("cone", 1200, np.random.default_rng(12))
    visual = OrientedPointDensity(*VISUAL, symmetry="directed").fit(p, n)
    settings = TransferSettings(part_weights="equal")
    got = transfer(
        dictionary, visual, n_grasps=600, rng=np.random.default_rng(5), settings=settings
    )
    np.testing.assert_allclose(got.part_weights, 1.0 / 3.0)
    counts = np.bincount(got.part, minlength=3) / 600
    assert np.all(np.abs(counts - 1.0 / 3.0) < 0.08)  # three binomials of 600 at p = 1/3
    # the dictionary remembers the settings it was ranked with
    assert dictionary_settings(dictionary) == TransferSettings()
