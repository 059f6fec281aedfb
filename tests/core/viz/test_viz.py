"""Tests of edgeparts.viz rerun logging, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

import numpy as np
import pytest
from rrd_reading import blueprint_views, cells, read_rrd

from edgeparts import geometry, viz
from edgeparts.datasets import testbed
from edgeparts.density import PoseDensity
from edgeparts.errors import InputError
from edgeparts.parts import cut_part, rank_parts, transfer, transferred_grasp_density
from edgeparts.pose import SearchChain, align

pytestmark = [
    pytest.mark.filterwarnings("error::rerun.error_utils.RerunWarning"),
    pytest.mark.usefixtures("rerun_home"),
]


@pytest.fixture(scope="module")
def learned():
    library = testbed.handle_library(rng=np.random.default_rng(0), n_points=400, n_grasps=60)
    dictionary, report = rank_parts(
        library, n_parts=6, keep=2, n_samples=500, workers=1, progress=None
    )
    return library, dictionary, report


def entities(rows):
    return {e for e, _, _, _ in rows}


def timelines(rows):
    return {name for _, times, _, _ in rows for name, _ in times}


def canonical(rows):
    return sorted(repr(r) for r in rows)


# -- recordings ------------------------------------------------------------------------------


def test_recording_root_id_and_no_wall_clock(tmp_path):
    from rerun.chunk import RrdReader

    path = tmp_path / "a.rrd"
    with viz.open_rrd(path, key={"seed": 3}, name="test") as stream:
        stream.set_time("part", sequence=2)
        viz.log_scalar(stream, "plots/x", 1.5)
    rows = read_rrd(path)
    assert cells(rows, "/world", "ViewCoordinates:xyz") == [[[3, 5, 1]]]  # Right, Forward, Up
    assert cells(rows, "/plots/x", "Scalars:scalars") == [[1.5]]
    assert timelines(rows) == {"part"}  # no log_time, no log_tick
    props = [c for e, _, c, _ in rows if e == "/__properties"]
    assert props == ["RecordingInfo:name"]  # no wall-clock start time
    (entry,) = RrdReader(path).recordings()
    assert entry.recording_id == viz.recording_id({"seed": 3})
    assert entry.application_id == viz.APPLICATION_ID
    assert [p.name for p in tmp_path.iterdir() if p.name != "xdg"] == ["a.rrd"]  # no temp file


def test_recording_id_is_deterministic():
    assert viz.recording_id({"a": 1, "b": [2]}) == viz.recording_id({"b": [2], "a": 1})
    assert viz.recording_id({"a": 1}) != viz.recording_id({"a": 2})
    with pytest.raises(InputError, match="plain JSON"):
        viz.recording_id({"a": object()})


def test_failed_recording_leaves_nothing(tmp_path):
    path = tmp_path / "out" / "b.rrd"
    path.parent.mkdir()

    def fail() -> None:
        with viz.open_rrd(path) as stream:
            viz.log_scalar(stream, "plots/x", 1.0)
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail()
    assert list(path.parent.iterdir()) == []
    with (
        pytest.raises(InputError, match="does not exist"),
        viz.open_rrd(tmp_path / "missing" / "c.rrd"),
    ):
        pass


# -- primitives ------------------------------------------------------------------------------


def test_oriented_points_round_trip_and_directions(tmp_path):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(7, 3))
    d = geometry.random_directions(7, rng)
    w = np.arange(1.0, 8.0)
    path = tmp_path / "p.rrd"
    with viz.open_rrd(path) as stream:
        viz.log_oriented_points(stream, "world/normals", p, d, w, length=0.01)
        viz.log_oriented_points(stream, "world/edges", p, d, axial=True, length=0.02)
    rows = read_rrd(path)
    (got,) = cells(rows, "/world/normals", "Points3D:positions")
    np.testing.assert_allclose(got, p, rtol=1e-6, atol=1e-6)
    (vectors,) = cells(rows, "/world/normals/directions", "Arrows3D:vectors")
    np.testing.assert_allclose(vectors, 0.01 * d, atol=1e-7)
    (colours,) = cells(rows, "/world/normals", "Points3D:colors")
    top = viz.colours_from_values([1.0])[0]
    rgba = (int(top[0]) << 24) | (int(top[1]) << 16) | (int(top[2]) << 8) | 255
    assert colours[-1] == rgba  # the heaviest point gets the top colour
    (strips,) = cells(rows, "/world/edges/directions", "LineStrips3D:strips")
    assert len(strips) == 7
    assert all(len(s) == 2 for s in strips)
    mid = 0.5 * (np.array([s[0] for s in strips]) + np.array([s[1] for s in strips]))
    np.testing.assert_allclose(mid, p, atol=1e-6)
    with (
        pytest.raises(InputError, match="as many directions"),
        viz.open_rrd(tmp_path / "x.rrd") as stream,
    ):
        viz.log_oriented_points(stream, "world/x", p, d[:3])


def test_colours_from_values_ends_and_constant():
    c = viz.colours_from_values([0.0, 0.5, 1.0])
    assert c.dtype == np.uint8
    assert c.shape == (3, 3)
    assert tuple(c[0]) == (68, 1, 84)
    assert tuple(c[2]) == (253, 231, 37)
    assert tuple(viz.colours_from_values([2.0, 2.0])[0]) == (253, 231, 37)


def _slow_glyph(pose, size):
    """The glyph of one pose, point by point (reference for gripper_glyph)."""
    local = [
        [(0.5, 1, 0), (-0.5, 1, 0), (0, -1, 0), (0.5, 1, 0)],
        [(0.5, 1, 0), (0.5, 1, 1.2)],
        [(-0.5, 1, 0), (-0.5, 1, 1.2)],
        [(0, -1, 0), (0, -1, 1.2)],
        [(0, 0, -1.5), (0, 0, 0)],
    ]
    return [[pose[:3, :3] @ (size * np.array(q)) + pose[:3, 3] for q in s] for s in local]


def test_gripper_glyph_frame_convention():
    rng = np.random.default_rng(2)
    poses = geometry.transform_from_pq(rng.normal(size=(3, 3)), geometry.random_quaternions(3, rng))
    strips = viz.gripper_glyph(poses, size=0.03)
    assert len(strips) == 3 * viz.STRIPS_PER_GRASP
    for g in range(3):
        ref = _slow_glyph(poses[g], 0.03)
        for s in range(viz.STRIPS_PER_GRASP):
            np.testing.assert_allclose(strips[g * viz.STRIPS_PER_GRASP + s], ref[s], atol=1e-12)
    # Identity: the stick ends at the palm centre, the fingers point along +z (approach).
    eye = viz.gripper_glyph(np.eye(4)[None], size=1.0)
    np.testing.assert_allclose(eye[4][-1], [0, 0, 0])
    assert all(eye[k][1][2] > eye[k][0][2] for k in (1, 2, 3))


def test_log_grasps_counts_colours_and_selection(tmp_path):
    rng = np.random.default_rng(3)
    n = 12
    pos = rng.normal(scale=0.05, size=(n, 3))
    quat = geometry.random_quaternions(n, rng)
    poses = geometry.transform_from_pq(pos, quat)
    success = np.arange(n) % 3 == 0
    weights = np.arange(n, dtype=float)
    density = PoseDensity(0.005, 0.3).fit(pos, quat, weights + 1.0)
    path = tmp_path / "g.rrd"
    with viz.open_rrd(path) as stream:
        assert viz.log_grasps(stream, "world/ok", poses, success=success) == n
        assert viz.log_grasps(stream, "world/top", poses, weights=weights, max_grasps=4) == 4
        assert viz.log_grasps(stream, "world/density", density) == n
    rows = read_rrd(path)
    (strips,) = cells(rows, "/world/ok", "LineStrips3D:strips")
    assert len(strips) == n * viz.STRIPS_PER_GRASP
    (colours,) = cells(rows, "/world/ok/palms", "Points3D:colors")
    green = (40 << 24) | (180 << 16) | (70 << 8) | 255
    assert [c == green for c in colours] == list(success)
    (palms,) = cells(rows, "/world/top/palms", "Points3D:positions")
    np.testing.assert_allclose(palms, pos[8:], atol=1e-6)  # the 4 heaviest, in order
    (palms,) = cells(rows, "/world/density/palms", "Points3D:positions")
    np.testing.assert_allclose(palms, pos, atol=1e-6)
    with (
        pytest.raises(InputError, match="success of shape"),
        viz.open_rrd(tmp_path / "y.rrd") as stream,
    ):
        viz.log_grasps(stream, "world/bad", poses, success=success[:3])


def test_log_object_model_and_part(tmp_path, learned):
    library, dictionary, _ = learned
    model = library[0]
    part = dictionary[0].part
    path = tmp_path / "m.rrd"
    with viz.open_rrd(path) as stream:
        viz.log_object_model(stream, "world/model", model)
        viz.log_part(stream, "world/part", part)
    rows = read_rrd(path)
    (pts,) = cells(rows, "/world/model/visual", "Points3D:positions")
    np.testing.assert_allclose(pts, model.visual.positions_, atol=1e-6)
    (strips,) = cells(rows, "/world/model/grasps", "LineStrips3D:strips")
    assert len(strips) == model.n_grasps * viz.STRIPS_PER_GRASP
    assert "/world/model/failed_grasps" not in entities(rows)  # the testbed has none
    (pts,) = cells(rows, "/world/part/visual", "Points3D:positions")
    assert len(pts) == part.n_points
    (centre,) = cells(rows, "/world/part/sphere", "Ellipsoids3D:centers")
    (half,) = cells(rows, "/world/part/sphere", "Ellipsoids3D:half_sizes")
    np.testing.assert_allclose(centre[0], part.centre, atol=1e-6)
    np.testing.assert_allclose(half[0], [part.radius] * 3, rtol=1e-6)
    with (
        pytest.raises(InputError, match="Expected a Part"),
        viz.open_rrd(tmp_path / "z.rrd") as stream,
    ):
        viz.log_part(stream, "world/bad", model)  # type: ignore[arg-type]


# -- the alignment trace ---------------------------------------------------------------------


def test_align_trace_leaves_the_result_unchanged(learned):
    library, _, _ = learned
    part = cut_part(library[0], library[0].grasps.positions_[0], 0.04, min_points=10)
    plain = align(part.visual, library[1].visual, rng=np.random.default_rng(3))
    trace: list[SearchChain] = []
    traced = align(part.visual, library[1].visual, rng=np.random.default_rng(3), trace=trace)
    np.testing.assert_array_equal(plain.poses, traced.poses)
    np.testing.assert_array_equal(plain.log_q, traced.log_q)
    assert 0 < len(trace) <= 14  # AlignmentOptions.n_refine
    modes = sorted(c.mode for c in trace if c.mode >= 0)
    assert modes == list(range(len(traced.poses)))
    for chain in trace:
        assert chain.poses.shape == (len(chain.log_q), 4, 4)
        assert len(chain.log_q) >= 2
        geometry.check_transforms(chain.poses)
        if chain.mode >= 0:
            np.testing.assert_allclose(chain.poses[-1], traced.poses[chain.mode], atol=1e-12)
            assert chain.log_q[-1] == pytest.approx(traced.log_q[chain.mode], rel=1e-12)


def test_log_alignment_replays_the_search(tmp_path, learned):
    library, dictionary, _ = learned
    part, obj = dictionary[0].part, library[2]
    trace: list[SearchChain] = []
    result = align(part.visual, obj.visual, rng=np.random.default_rng(5), trace=trace)
    h = transferred_grasp_density(part, obj.visual, rng=np.random.default_rng(5))
    path = tmp_path / "al.rrd"
    with viz.open_rrd(path) as stream:
        viz.log_alignment(stream, "world/al", part, obj.visual, trace, result, h, obj, f=0.25)
    rows = read_rrd(path)
    assert "search_step" in timelines(rows)
    for j, chain in enumerate(trace):
        entity = f"/world/al/search/chain_{j:02d}"
        moves = cells(rows, entity, "Transform3D:translation")
        assert len(moves) == len(chain.poses)
        np.testing.assert_allclose(np.array(moves)[:, 0], chain.poses[:, :3, 3], atol=1e-6)
        scores = cells(rows, f"/world/al/log_q/chain_{j:02d}", "Scalars:scalars")
        np.testing.assert_allclose(np.ravel(scores), chain.log_q[np.isfinite(chain.log_q)])
        move = "Transform3D:translation"
        steps = [dict(t)["search_step"] for e, t, c, _ in rows if (e, c) == (entity, move)]
        assert sorted(steps) == list(range(len(chain.poses)))
    (best,) = cells(rows, "/world/al/best", "Transform3D:translation")
    np.testing.assert_allclose(best[0], result.poses[0][:3, 3], atol=1e-6)
    (grasps,) = cells(rows, "/world/al/best/grasps", "LineStrips3D:strips")
    assert len(grasps) == part.n_grasps * viz.STRIPS_PER_GRASP
    (palms,) = cells(rows, "/world/al/transferred/palms", "Points3D:positions")
    assert len(palms) == min(300, h.density.n_kernels_)
    assert cells(rows, "/world/al/object/grasps/palms", "Points3D:positions")
    assert cells(rows, "/world/al/f", "Scalars:scalars") == [[0.25]]


# -- replays ---------------------------------------------------------------------------------


def test_replay_ranking_entities_scalars_and_reproducibility(tmp_path, learned):
    library, dictionary, report = learned
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    viz.replay_ranking(a, library, dictionary, report)
    viz.replay_ranking(b, library, dictionary, report)
    rows = read_rrd(a)
    assert canonical(rows) == canonical(read_rrd(b))
    names = set(library.names)
    for name in names:
        assert f"/world/objects/{name}/visual" in entities(rows)
    for k, rp in enumerate(dictionary):
        entity = f"/world/objects/{rp.part.source}/parts/rank_{k}/visual"
        (pts,) = cells(rows, entity, "Points3D:positions")
        assert len(pts) == rp.part.n_points
    generality = cells(rows, "/plots/generality", "Scalars:scalars")
    np.testing.assert_allclose(np.ravel(generality), [rp.generality for rp in report.ranked])
    parts = cells(rows, "/world/part/visual", "Points3D:positions")
    assert [len(p) for p in parts] == [rp.part.n_points for rp in dictionary]
    assert timelines(rows) == {"part"}
    assert sorted(blueprint_views(a)) == [("3D", "world"), ("TimeSeries", "plots")]
    for name in names:
        f = cells(rows, f"/plots/f/{name}", "Scalars:scalars")
        want = [rp.per_object[name][0] for rp in report.ranked if name in rp.per_object]
        np.testing.assert_allclose(np.ravel(f), want)


def test_part_alignments_and_transfer(tmp_path, learned):
    library, dictionary, _ = learned
    obj = library[2]
    path = tmp_path / "t.rrd"
    got = transfer(dictionary, obj.visual, n_grasps=40, rng=np.random.default_rng(0))
    with viz.open_rrd(path) as stream:
        f = viz.log_part_alignments(stream, dictionary, obj, seed=1, n_samples=300)
        viz.log_transfer(stream, obj.visual, got, dictionary=dictionary)
    rows = read_rrd(path)
    assert len(f) == dictionary.k
    assert all(0.0 <= v <= 1.0 for v in f)
    np.testing.assert_allclose(np.ravel(cells(rows, f"/plots/f/{obj.name}", "Scalars:scalars")), f)
    for k in range(dictionary.k):
        assert f"/world/alignment/rank_{k}/search/chain_00" in entities(rows)
    total = 0
    for k in range(dictionary.k):
        strips = cells(rows, f"/world/transfer/grasps/part_{k}", "LineStrips3D:strips")
        total += sum(len(s) for s in strips)
    assert total == 40 * viz.STRIPS_PER_GRASP
    weights = cells(rows, "/plots/part_weights", "Scalars:scalars")
    np.testing.assert_allclose(np.ravel(weights), got.part_weights)


def test_experiment_fold_success_colours(tmp_path, learned):
    library, dictionary, _ = learned
    rng = np.random.default_rng(4)
    poses = geometry.transform_from_pq(
        rng.normal(scale=0.05, size=(10, 3)), geometry.random_quaternions(10, rng)
    )
    success = rng.random(10) < 0.4
    path = tmp_path / "e.rrd"
    with viz.open_rrd(path) as stream:
        viz.log_experiment_fold(stream, 0, library[1], dictionary[0], poses, success)
        viz.log_experiment_fold(stream, 1, library[2], None, poses[:4], success[:4])
    rows = read_rrd(path)
    (palms,) = cells(rows, f"/world/folds/{library[1].name}/executed/palms", "Points3D:colors")
    red = (220 << 24) | (50 << 16) | (40 << 8) | 255
    assert sum(c == red for c in palms) == int((~success).sum())
    rates = cells(rows, "/plots/success_rate", "Scalars:scalars")
    np.testing.assert_allclose(np.ravel(rates), [success.mean(), success[:4].mean()])
    assert f"/world/folds/{library[1].name}/part/visual" in entities(rows)
    with (
        pytest.raises(InputError, match="one success flag"),
        viz.open_rrd(tmp_path / "f.rrd") as stream,
    ):
        viz.log_experiment_fold(stream, 0, library[1], None, poses, success[:3])


def test_experiment_fold_draws_the_part_at_each_alignment(tmp_path, learned):
    library, dictionary, _ = learned
    part = dictionary[0].part
    rng = np.random.default_rng(5)
    modes = geometry.transform_from_pq(
        rng.normal(scale=0.05, size=(2, 3)), geometry.random_quaternions(2, rng)
    )
    path = tmp_path / "a.rrd"
    with viz.open_rrd(path) as stream:
        viz.log_experiment_fold(
            stream, 0, library[1], dictionary[0], modes[:0], [], alignments=modes
        )
    rows = read_rrd(path)
    base = f"/world/folds/{library[1].name}/aligned"
    for j, pose in enumerate(modes):
        (points,) = cells(rows, f"{base}/mode_{j}", "Points3D:positions")
        moved = part.visual.positions_ @ pose[:3, :3].T + pose[:3, 3]
        np.testing.assert_allclose(np.array(points), moved, atol=1e-6)  # float32 in rerun
    with viz.open_rrd(tmp_path / "b.rrd") as stream:
        with pytest.raises(InputError, match="without a part"):
            viz.log_experiment_fold(stream, 0, library[1], None, modes[:0], [], alignments=modes)
        with pytest.raises(InputError, match=r"shape \(m, 4, 4\)"):
            viz.log_experiment_fold(
                stream, 0, library[1], dictionary[0], modes[:0], [], alignments=modes[:, :3]
            )


# -- images and layout -----------------------------------------------------------------------


def _decode(archetype):
    import cv2

    batch = archetype.as_component_batches()
    blob = next(b for b in batch if "blob" in str(b.component_descriptor()))
    data = np.asarray(blob.as_arrow_array().to_pylist()[0], dtype=np.uint8)
    return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)


def test_encoded_image_formats_round_trip():
    rng = np.random.default_rng(0)
    smooth = np.clip(
        np.add.outer(np.arange(48), np.arange(64))[..., None] * [2, 3, 1] + 10, 0, 255
    ).astype(np.uint8)  # (48, 64, 3) BGR ramps
    np.testing.assert_array_equal(_decode(viz.encoded_image(smooth, "png")), smooth)
    jpeg = _decode(viz.encoded_image(smooth, "jpeg", quality=95))
    assert jpeg.shape == smooth.shape
    assert np.abs(jpeg.astype(int) - smooth).mean() < 2.0
    mono = rng.integers(0, 256, (30, 40), dtype=np.uint8)
    np.testing.assert_array_equal(_decode(viz.encoded_image(mono[..., None], "png")), mono)
    # 16-bit images are kept lossless (PNG) even when JPEG is asked for
    deep = rng.integers(0, 65536, (20, 30), dtype=np.uint16)
    np.testing.assert_array_equal(_decode(viz.encoded_image(deep, "jpeg")), deep)
    assert type(viz.encoded_image(smooth, "raw")).__name__ == "Image"


@pytest.mark.parametrize(
    ("image", "kwargs", "match"),
    [
        (np.zeros((4, 4, 3), np.uint8), {"image_format": "bmp"}, r"Unknown image format 'bmp'"),
        (np.zeros((4, 4, 3), np.uint8), {"quality": 101}, r"integer in 1..100, got 101"),
        (np.zeros((4, 4, 4), np.uint8), {}, r"shape \(h, w\) or \(h, w, 3\)"),
        (np.zeros((4, 4), np.float32), {}, r"uint8 or uint16, got \(4, 4\) float32"),
    ],
)
def test_encoded_image_errors(image, kwargs, match):
    with pytest.raises(InputError, match=match):
        viz.encoded_image(image, **kwargs)


def test_default_blueprint_layouts(tmp_path):
    with viz.open_rrd(
        tmp_path / "a.rrd", blueprint=viz.default_blueprint(images=["world/cam/image"])
    ) as stream:
        viz.log_scalar(stream, "plots/x", 1.0)
    assert sorted(blueprint_views(tmp_path / "a.rrd")) == [
        ("2D", "world/cam/image"), ("3D", "world"), ("TextLog", "log"), ("TimeSeries", "plots"),
    ]  # fmt: skip
    with viz.open_rrd(tmp_path / "b.rrd", blueprint=viz.default_blueprint(plots=None, logs=None)):
        pass
    assert blueprint_views(tmp_path / "b.rrd") == [("3D", "world")]
    with viz.open_rrd(tmp_path / "c.rrd"):
        pass
    assert blueprint_views(tmp_path / "c.rrd") == []  # no blueprint: the viewer guesses


def test_the_old_name_open_recording_still_opens_an_rrd_with_a_deprecation_warning(tmp_path):
    with pytest.warns(DeprecationWarning, match="open_rrd"):
        opener = viz.open_recording
    assert opener is viz.open_rrd
    assert "open_recording" not in viz.__all__
    with pytest.raises(AttributeError, match="no attribute 'open_nothing'"):
        _ = viz.open_nothing
