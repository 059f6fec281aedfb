"""Tests of edgeparts.pipelines.ingest.rerun_replay and `edgeparts ingest --rrd`, read back with
rerun.chunk.RrdReader, on a small simulated exploration."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rrd_reading import blueprint_views, cells, read_rrd

from edgeparts import geometry
from edgeparts.bags import open_recording
from edgeparts.errors import InputError
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.ingest import ingest
from edgeparts.pipelines.ingest.rerun_replay import (
    EDGE_COLOUR,
    NAIVE_COLOUR,
    OCCLUDING_COLOUR,
    image_stamps,
    replay_ingest,
    replay_key,
)
from edgeparts.sim.recorder import ExplorationSettings, record_exploration
from edgeparts.viz import STRIPS_PER_GRASP, SUCCESS_COLOURS, recording_id

pytestmark = [
    pytest.mark.filterwarnings("error::rerun.error_utils.RerunWarning"),
    pytest.mark.usefixtures("rerun_home"),
]


@pytest.fixture(scope="module")
def explored(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ingest_replay")
    bag = folder / "mug.mcap"
    settings = ExplorationSettings(n_survey=4, n_trials=3)
    record_exploration(bag, "mug", np.random.default_rng(5), settings=settings)  # 3 of 3 held
    result = ingest(bag, rng=np.random.default_rng(0))
    rrd = replay_ingest(folder / "mug.rrd", [bag], result)
    return {"bag": bag, "result": result, "rrd": rrd, "rows": read_rrd(rrd), "folder": folder}


def timed(rows, entity, component):
    """{view index: value} of a temporal component."""
    out = {}
    for e, t, c, v in rows:
        if e == entity and c == component:
            times = dict(t)
            out[times["view"]] = (times["stamp"], v)
    return out


def transform(cell_t, cell_r):
    t = np.eye(4)
    t[:3, 3] = cell_t[0]
    # rerun stores mat3x3 column-major
    t[:3, :3] = np.asarray(cell_r[0], dtype=np.float64).reshape(3, 3).T
    return t


def test_entities_timelines_and_no_wall_clock(explored):
    rows, result = explored["rows"], explored["result"]
    entities = {e for e, *_ in rows}
    expected = {
        "/world",
        "/world/object",
        "/world/object/visual",
        "/world/object/visual/directions",
        "/world/object/grasps",
        "/world/object/grasps/palms",
        "/world/object/camera",
        "/world/object/camera/image",
        "/world/object/camera/image/primitives",
        "/world/object/view_edges",
        "/world/object/view_edges/directions",
        "/world/object/trials/grasp",
        "/world/object/trials/grasp/palms",
        "/world/object/trials/naive",
        "/world/object/trials/naive/palms",
        "/world/base",
        "/world/base/camera",
        "/world/base/gripper",
        "/log/views",
        "/log/trials",
        "/plots/trial_error_vs_naive",
    }
    assert expected <= entities
    timelines = {name for _, t, _, _ in rows for name, _ in t}
    assert timelines == {"stamp", "view"}
    assert "log_time" not in timelines
    assert "log_tick" not in timelines
    # every temporal row carries both timelines; the stamps are the recording's own
    stamps = sorted(result.views)
    for e, t, c, _ in rows:
        if t:
            assert {n for n, _ in t} == {"stamp", "view"}, (e, c)
    images = timed(rows, "/world/object/camera/image", "EncodedImage:blob")
    assert sorted(images) == list(range(len(stamps)))
    got = [images[k][0] for k in range(len(stamps))]
    assert [np.datetime64(g, "ns").astype(np.int64) for g in got] == stamps


def test_images_pinhole_and_primitives_per_view(explored):
    rows, result = explored["rows"], explored["result"]
    stamps = sorted(result.views)
    rig = next(iter(result.views.values())).rig
    (k,) = cells(rows, "/world/object/camera/image", "Pinhole:image_from_camera")
    np.testing.assert_allclose(np.asarray(k[0]).reshape(3, 3).T, rig.left.K)
    (resolution,) = cells(rows, "/world/object/camera/image", "Pinhole:resolution")
    assert list(resolution[0]) == [rig.left.width, rig.left.height]
    assert cells(rows, "/world/object/camera/image", "Pinhole:camera_xyz")
    media = cells(rows, "/world/object/camera/image", "EncodedImage:media_type")
    blobs = cells(rows, "/world/object/camera/image", "EncodedImage:blob")
    assert len(blobs) == len(stamps)
    assert {m[0] for m in media} == {"image/jpeg"}
    # the image is the recording's left image, as a JPEG (the default)
    with open_recording(explored["bag"]) as rec:
        (pair,) = rec.stereo_pairs([stamps[0]])
    first = timed(rows, "/world/object/camera/image", "EncodedImage:blob")[0][1]
    bgr = cv2.imdecode(np.frombuffer(bytes(first[0]), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    assert bgr.shape == pair.left.shape
    error = np.abs(bgr.astype(np.int16) - pair.left.astype(np.int16))
    assert error.mean() < 2.0  # JPEG at quality 90 on a render
    points = timed(rows, "/world/object/camera/image/primitives", "Points2D:positions")
    colours = timed(rows, "/world/object/camera/image/primitives", "Points2D:colors")
    edges3d = timed(rows, "/world/object/view_edges", "Points3D:positions")
    poses_t = timed(rows, "/world/object/camera", "Transform3D:translation")
    poses_r = timed(rows, "/world/object/camera", "Transform3D:mat3x3")
    for v, stamp in enumerate(stamps):
        edges = result.views[stamp]
        uv = np.asarray(points[v][1], dtype=np.float64)
        assert uv.shape == (len(edges), 2)
        np.testing.assert_allclose(uv, edges.raw_pixels, atol=1e-3)
        packed = np.asarray(colours[v][1], dtype=np.uint32)
        want = np.where(edges.occluding, _pack(OCCLUDING_COLOUR), _pack(EDGE_COLOUR))
        np.testing.assert_array_equal(packed, want)
        # the 3D edges are the view's primitives in the object frame
        view2object = transform(poses_t[v][1], poses_r[v][1])
        np.testing.assert_allclose(view2object, result.view2object[stamp], atol=1e-5)
        xyz = np.asarray(edges3d[v][1], dtype=np.float64)
        assert xyz.shape == (len(edges), 3)
        np.testing.assert_allclose(
            xyz, geometry.transform_points(result.view2object[stamp], edges.positions), atol=1e-5
        )
        # and they project, through the camera pose and K, onto the 2D points
        cam = geometry.transform_points(geometry.invert_transforms(view2object), xyz)
        proj = cam @ rig.left.K.T
        np.testing.assert_allclose(proj[:, :2] / proj[:, 2:], edges.raw_pixels, atol=0.05)


def _pack(rgb):
    r, g, b = rgb
    return np.uint32((r << 24) | (g << 16) | (b << 8) | 0xFF)


def test_trials_glyph_colours_text_and_robot_frames(explored):
    rows, result = explored["rows"], explored["result"]
    trials = result.trials
    glyph = cells(rows, "/world/object/trials/grasp", "LineStrips3D:colors")
    palms = cells(rows, "/world/object/trials/grasp/palms", "Points3D:positions")
    naive = cells(rows, "/world/object/trials/naive", "LineStrips3D:colors")
    assert len(glyph) == len(palms) == len(trials)
    for trial, colours, palm, k in zip(trials, glyph, palms, range(len(trials)), strict=True):
        assert len(colours) == STRIPS_PER_GRASP
        assert set(colours) == {int(_pack(SUCCESS_COLOURS[trial.success]))}
        np.testing.assert_allclose(palm[0], result.refined.gripper2object[k][:3, 3], atol=1e-6)
    assert all(set(c) == {int(_pack(NAIVE_COLOUR))} for c in naive)
    texts = cells(rows, "/log/trials", "TextLog:text")
    assert len(texts) == len(trials)
    for trial, (text,), k in zip(trials, texts, range(len(trials)), strict=True):
        assert text.startswith(f"trial {trial.trial_id}: {'success' if trial.success else 'fail'}")
        assert f"vision outlier: {'yes' if result.refined.vision_outlier[k] else 'no'}" in text
    errors = cells(rows, "/plots/trial_error_vs_naive", "Scalars:scalars")
    difference = result.refined.gripper2object[:, :3, 3] - result.naive[:, :3, 3]
    want = np.linalg.norm(difference, axis=1) * 1e3
    np.testing.assert_allclose(np.concatenate(errors), want, rtol=1e-5)
    # at closing, the tf gripper in the refined object frame is the refined grasp (the graph
    # moves the gripper by ~1 mm) and the trial's glyph is on the `stamp` timeline there
    grip_t = cells(rows, "/world/base/gripper", "Transform3D:translation")
    assert len(grip_t) == len(trials)
    times = sorted(
        dict(t)["stamp"]
        for e, t, c, _ in rows
        if e == "/world/object/trials/grasp" and c == "LineStrips3D:strips"
    )
    assert [np.datetime64(s, "ns").astype(np.int64) for s in times] == [t.close_ns for t in trials]
    with open_recording(explored["bag"]) as rec:
        tf = rec.tf_buffer()
        for k, trial in enumerate(trials):
            g2b = tf.lookup("base_link", trial.gripper_frame, trial.close_ns)
            g2o = geometry.invert_transforms(result.refined.object2base[k]) @ g2b
            np.testing.assert_allclose(g2o[:3, 3], palms[k][0], atol=3e-3)


def test_reproducible_and_recording_id(explored, tmp_path):
    again = replay_ingest(tmp_path / "again.rrd", [explored["bag"]], explored["result"])
    assert sorted(read_rrd(again), key=repr) == sorted(explored["rows"], key=repr)
    from rerun.chunk import RrdReader

    (entry,) = RrdReader(again).recordings()
    want = recording_id(replay_key([explored["bag"]], explored["result"].model.name))
    assert str(entry.recording_id) == want
    assert replay_key(["/a/x.bag"], "m") == replay_key(["/b/x.bag"], "m")
    assert replay_key(["x.bag"], "m") != replay_key(["y.bag"], "m")


def test_max_images_and_image_stamps(explored, tmp_path):
    s = np.array([10, 20, 30, 40, 50], dtype=np.int64)
    np.testing.assert_array_equal(image_stamps(s, None), s)
    np.testing.assert_array_equal(image_stamps(s, 2), [10, 50])
    np.testing.assert_array_equal(image_stamps(s, 3), [10, 30, 50])
    assert image_stamps(s, 0).size == 0
    assert image_stamps(s, 9).size == 5
    with pytest.raises(InputError, match="max_images"):
        image_stamps(s, -1)
    with pytest.raises(InputError, match="max_images"):
        image_stamps(s, True)
    out = replay_ingest(tmp_path / "two.rrd", explored["bag"], explored["result"], max_images=2)
    rows = read_rrd(out)
    images = timed(rows, "/world/object/camera/image", "EncodedImage:blob")
    assert sorted(images) == [0, len(explored["result"].views) - 1]
    points = timed(rows, "/world/object/camera/image/primitives", "Points2D:positions")
    assert len(points) == len(explored["result"].views)


def test_errors_leave_nothing(explored, tmp_path):
    with pytest.raises(InputError, match=r"end in \.rrd"):
        replay_ingest(tmp_path / "x.txt", [explored["bag"]], explored["result"])
    with pytest.raises(InputError, match="IngestResult"):
        replay_ingest(tmp_path / "x.rrd", [explored["bag"]], explored["result"].model)
    with pytest.raises(InputError, match="does not exist"):
        replay_ingest(tmp_path / "no" / "x.rrd", [explored["bag"]], explored["result"])
    # a result that is not of this recording: its view stamps are not stereo pairs here
    shifted = _shifted(explored["result"], 1)
    with pytest.raises(InputError, match="No stereo pair"):
        replay_ingest(tmp_path / "bad.rrd", [explored["bag"]], shifted)
    assert list(tmp_path.glob("*.rrd")) == []
    assert list(tmp_path.glob(".*.tmp")) == []


def test_png_and_raw_images_are_exact_and_jpeg_is_a_fraction(explored, tmp_path):
    stamps = sorted(explored["result"].views)
    with open_recording(explored["bag"]) as rec:
        (pair,) = rec.stereo_pairs([stamps[0]])
    png = read_rrd(
        replay_ingest(tmp_path / "png.rrd", explored["bag"], explored["result"], image_format="png")
    )
    assert {m[0] for m in cells(png, "/world/object/camera/image", "EncodedImage:media_type")} == {
        "image/png"
    }
    blob = timed(png, "/world/object/camera/image", "EncodedImage:blob")[0][1]
    decoded = cv2.imdecode(np.frombuffer(bytes(blob[0]), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decoded, pair.left)
    raw = read_rrd(
        replay_ingest(tmp_path / "raw.rrd", explored["bag"], explored["result"], image_format="raw")
    )
    buffer = timed(raw, "/world/object/camera/image", "Image:buffer")[0][1]
    rgb = np.frombuffer(bytes(buffer[0]), dtype=np.uint8).reshape(pair.left.shape)
    np.testing.assert_array_equal(rgb, pair.left[:, :, ::-1])  # BGR turned into RGB

    # Everything but the images is the same whatever the image format.
    def rest(rows):
        return sorted(
            (r for r in rows if r[0] != "/world/object/camera/image" or r[2].startswith("Pinhole")),
            key=repr,
        )

    assert rest(png) == rest(raw) == rest(explored["rows"])
    jpeg_bytes = sum(
        len(b[0])
        for b in cells(explored["rows"], "/world/object/camera/image", "EncodedImage:blob")
    )
    raw_bytes = sum(len(b[0]) for b in cells(raw, "/world/object/camera/image", "Image:buffer"))
    assert jpeg_bytes < 0.25 * raw_bytes


def test_the_replay_opens_with_a_blueprint_of_3d_image_plots_and_log(explored):
    views = blueprint_views(explored["rrd"])
    assert sorted(views) == [
        ("2D", "world/object/camera/image"), ("3D", "world"), ("TextLog", "log"),
        ("TimeSeries", "plots"),
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"image_format": "tiff"}, r"Unknown image format 'tiff'.*jpeg, png, raw"),
        ({"jpeg_quality": 0}, r"JPEG quality to be an integer in 1..100, got 0"),
        ({"jpeg_quality": 95.0}, r"JPEG quality to be an integer in 1..100"),
    ],
)
def test_bad_image_options_are_refused_before_writing(explored, tmp_path, kwargs, match):
    with pytest.raises(InputError, match=match):
        replay_ingest(tmp_path / "x.rrd", explored["bag"], explored["result"], **kwargs)
    assert list(tmp_path.iterdir()) == []


def _shifted(result, dt):
    import dataclasses

    views = {s + dt: e for s, e in result.views.items()}
    poses = {s + dt: p for s, p in result.view2object.items()}
    return dataclasses.replace(result, views=views, view2object=poses)


def test_cli_ingest_rrd(explored, tmp_path, capsys):
    model, rrd = tmp_path / "mug.npz", tmp_path / "mug.rrd"
    code = main(["ingest", str(explored["bag"]), "-o", str(model), "--rrd", str(rrd), "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    assert f"wrote {rrd}" in out
    assert model.is_file()
    rows = read_rrd(rrd)
    n_views = len(explored["result"].views)
    assert len(cells(rows, "/world/object/camera/image", "EncodedImage:blob")) == n_views
    png = tmp_path / "png.rrd"
    argv = ["ingest", str(explored["bag"]), "-o", str(tmp_path / "m2.npz"), "--rrd", str(png)]
    assert main([*argv, "--rrd-images", "png", "--quiet"]) == 0
    media = cells(read_rrd(png), "/world/object/camera/image", "EncodedImage:media_type")
    assert {m[0] for m in media} == {"image/png"}
    capsys.readouterr()
    assert len(cells(rows, "/log/trials", "TextLog:text")) == len(explored["result"].trials)
    # a bad suffix fails up front: no model, no recording
    bad_model = tmp_path / "b.npz"
    code = main(["ingest", str(explored["bag"]), "-o", str(bad_model), "--rrd", "b.txt"])
    assert code == 2
    assert "end in .rrd" in capsys.readouterr().err
    assert not bad_model.exists()


def test_failed_and_rejected_trials(explored, tmp_path):
    import dataclasses

    result = explored["result"]
    trials = list(result.trials)
    trials[0] = dataclasses.replace(trials[0], success=False, quality=float("nan"))
    # the last trial left out of the graph: no refined pose, its glyphs are cleared
    changed = dataclasses.replace(result, trials=trials, trial_rows=result.trial_rows[:-1])
    rows = read_rrd(replay_ingest(tmp_path / "f.rrd", explored["bag"], changed))
    glyph = cells(rows, "/world/object/trials/grasp", "LineStrips3D:colors")
    assert len(glyph) == len(trials) - 1
    assert set(glyph[0]) == {int(_pack(SUCCESS_COLOURS[False]))}
    assert set(glyph[1]) == {int(_pack(SUCCESS_COLOURS[trials[1].success]))}
    cleared = [
        dict(t)["stamp"]
        for e, t, c, _ in rows
        if e == "/world/object/trials/grasp" and c == "Clear:is_recursive"
    ]
    assert [np.datetime64(s, "ns").astype(np.int64) for s in cleared] == [trials[-1].close_ns]
    texts = [t for (t,) in cells(rows, "/log/trials", "TextLog:text")]
    assert texts[0].startswith(f"trial {trials[0].trial_id}: failure, quality n/a")
    assert "rejected before the graph" in texts[-1]
    levels = [lv for (lv,) in cells(rows, "/log/trials", "TextLog:level")]
    assert levels[-1] == "WARN"
