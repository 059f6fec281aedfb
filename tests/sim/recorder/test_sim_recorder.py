"""Tests of edgeparts.sim.recorder: simulated explorations recorded in the recording contract."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from repo_paths import SAMPLE_DATA

from edgeparts.bags import open_recording
from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import invert_transforms, matrix_from_rotvec
from edgeparts.sim import recorder
from edgeparts.sim.objects import OBJECTS
from edgeparts.sim.recorder import ExplorationSettings, read_truth, record_exploration, truth_path
from edgeparts.sim.recorder.robot import JOINT_NAMES, perturbation
from edgeparts.sim.render import StereoRender

# Small and fast: quarter-size images without supersampling, a coarse mesh, few views.
TINY = ExplorationSettings(
    n_survey=2,
    n_trials=3,
    rig=StereoRender(width=320, height=240, fx=325.0, supersample=1),
    segments=32,
)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, tuple[Path, recorder.GroundTruth]]:
    """A ROS 1 bag (raw images, bz2) of the mug and an MCAP (png, JSON outcomes) of the pan."""
    folder = tmp_path_factory.mktemp("rec")
    out = {}
    for name, obj, over in (
        ("mug.bag", "mug", {"image_format": "raw", "compression": "bz2"}),
        ("pan.mcap", "pan", {"image_format": "png", "outcome_format": "json"}),
    ):
        settings = dataclasses.replace(TINY, **over)
        path = folder / name
        out[name] = (
            path,
            record_exploration(path, obj, np.random.default_rng(7), settings=settings),
        )
    return out


@pytest.mark.parametrize("name", ["mug.bag", "pan.mcap"])
def test_reads_back_with_the_right_counts(recordings, name):
    path, truth = recordings[name]
    assert truth_path(path).is_file()
    with open_recording(path) as rec:
        stamps = rec.pair_stamps()
        assert len(stamps) == TINY.n_survey + TINY.n_trials
        assert rec.unpaired_counts == (0, 0)
        np.testing.assert_array_equal(stamps, truth.view_stamps_ns)
        np.testing.assert_array_equal(rec.survey_stamps(), truth.view_stamps_ns[: TINY.n_survey])
        trials = rec.trials()
        assert [t.trial_id for t in trials] == [0, 1, 2]
        assert [t.success for t in trials] == truth.trial_success.tolist()
        np.testing.assert_allclose([t.quality for t in trials], truth.trial_quality)
        for t, k in zip(trials, range(3), strict=True):
            assert t.object_id == truth.object_name
            assert t.start_ns == truth.trial_start_ns[k]
            assert t.close_ns == truth.trial_close_ns[k]
            assert rec.trial_view(t) == truth.view_stamps_ns[TINY.n_survey + k]
        left, right = rec.cameras()
        rig = TINY.rig
        assert (left.width, left.height) == (rig.width, rig.height)
        np.testing.assert_allclose(left.K, rig.K)
        assert right.P[0, 3] == pytest.approx(-rig.fx * rig.baseline)
        assert rec.rig().baseline == pytest.approx(rig.baseline)
        joints = rec.joint_states()
        assert len(joints) == TINY.n_trials * TINY.n_approach
        np.testing.assert_allclose(joints.position("f1_proximal")[-1], truth_joint(rec, "f1"))
        pairs = list(rec.stereo_pairs(stamps[:1]))
        assert pairs[0].left.shape == (rig.height, rig.width, 3)
        assert pairs[0].left.std() > 5.0  # the object is in view
        buf = rec.tf_buffer()
        for frame in ("base_link", "head", "stereo_left_optical", "stereo_right_optical"):
            assert buf.has_frame(frame)
        assert buf.has_frame("object")
        assert buf.has_frame("gripper")
        assert buf.has_frame("gripper_marker")


def truth_joint(rec, finger: str) -> float:
    """The last published proximal angle of ``finger`` (the last trial's closed hand)."""
    return float(rec.joint_states().position(f"{finger}_proximal")[-1])


@pytest.mark.parametrize("name", ["mug.bag", "pan.mcap"])
def test_truth_is_consistent_with_the_recording(recordings, name):
    path, truth = recordings[name]
    np.testing.assert_allclose(
        truth.gripper2object,
        invert_transforms(truth.trial_object2base) @ truth.gripper2base,
        atol=1e-12,
    )
    # E: true cam2base = published cam2base @ E, and the mounts agree with it
    np.testing.assert_allclose(
        truth.mount_published @ truth.extrinsic_error, truth.mount_true, atol=1e-12
    )
    angle = np.arccos(np.clip((np.trace(truth.extrinsic_error[:3, :3]) - 1) / 2, -1, 1))
    assert angle == pytest.approx(TINY.extrinsic_rotation, rel=1e-9)
    assert np.linalg.norm(truth.extrinsic_error[:3, 3]) == pytest.approx(0.010)
    with open_recording(path) as rec:
        buf = rec.tf_buffer()
        for stamp, cam2base in zip(truth.view_stamps_ns, truth.view_cam2base, strict=True):
            published = buf.lookup("base_link", "stereo_left_optical", int(stamp))
            np.testing.assert_allclose(published @ truth.extrinsic_error, cam2base, atol=1e-9)
        for k, stamp in enumerate(truth.tracker_stamps_ns):
            meas = buf.lookup("stereo_left_optical", "object", int(stamp))
            np.testing.assert_allclose(meas, truth.tracker_object2cam[k], atol=1e-9)
            v = truth.tracker_view[k]
            obj = (
                truth.survey_object2base
                if truth.view_trial[v] < 0
                else truth.trial_object2base[truth.view_trial[v]]
            )
            true = invert_transforms(truth.view_cam2base[v]) @ obj
            np.testing.assert_allclose(true, truth.tracker_object2cam_true[k], atol=1e-12)
            expected = true.copy()
            expected[:3, :3] = true[:3, :3] @ matrix_from_rotvec(truth.tracker_noise_rotvec[k])
            expected[:3, 3] += truth.tracker_noise_position[k]
            np.testing.assert_allclose(meas, expected, atol=1e-9)
        for k in range(truth.n_trials):
            close = int(truth.trial_close_ns[k])
            g = buf.lookup("base_link", "gripper", close)
            err = g[:3, 3] - truth.gripper2base[k][:3, 3]
            np.testing.assert_allclose(err, truth.gripper_noise_position[k, -1], atol=1e-9)
            marker = buf.lookup("stereo_left_optical", "gripper_marker", close)
            np.testing.assert_allclose(marker, truth.marker_gripper2cam[k], atol=1e-9)
            cam = truth.view_cam2base[TINY.n_survey + k]  # the head stays still until the outcome
            np.testing.assert_allclose(
                invert_transforms(cam) @ truth.gripper2base[k], truth.marker_gripper2cam_true[k]
            )
    # the edge samples lie on the object, in its frame
    assert truth.edge_points.shape[1] == 3
    assert len(truth.edge_points) > 100
    np.testing.assert_allclose(np.linalg.norm(truth.edge_tangents, axis=1), 1.0)


def test_truth_file_round_trip_and_header(recordings):
    path, truth = recordings["pan.mcap"]
    back = read_truth(truth_path(path))
    assert back.header == truth.header
    assert back.header["object"] == "pan"
    assert back.header["storage"] == "ros2-mcap"
    assert back.header["settings"]["n_trials"] == 3
    assert back.header["joint_names"] == list(JOINT_NAMES)
    for key, value in truth.arrays().items():
        np.testing.assert_array_equal(getattr(back, key), value, err_msg=key)
    assert not back.gripper2base.flags.writeable
    with pytest.raises(FileFormatError, match="no such file"):
        read_truth(path.with_name("missing.truth.npz"))


def test_same_seed_same_truth(recordings, tmp_path):
    _, truth = recordings["mug.bag"]
    settings = dataclasses.replace(TINY, image_format="raw", compression="bz2")
    again = record_exploration(
        tmp_path / "again.bag", "mug", np.random.default_rng(7), settings=settings
    )
    for key, value in truth.arrays().items():
        np.testing.assert_array_equal(getattr(again, key), value, err_msg=key)
    other = record_exploration(
        tmp_path / "other.bag", "mug", np.random.default_rng(8), settings=settings
    )
    assert not np.allclose(other.survey_object2base, truth.survey_object2base)


def test_noise_follows_the_settings():
    # 20 000 draws: the standard error of a standard deviation estimate is 0.5 %, of the
    # outlier fraction 0.3 % absolute, so 3 % and 1.5 % tolerances are > 5 standard errors.
    rng = np.random.default_rng(0)
    n = 20_000
    sp, sr, frac = 0.003, math.radians(1.5), 0.2
    pert = perturbation(rng, n, sp, sr, frac, (0.03, 0.08), (math.radians(10), math.radians(30)))
    inl = ~pert.outlier
    assert pert.outlier.mean() == pytest.approx(frac, abs=0.015)
    assert pert.position[inl].std() == pytest.approx(sp, rel=0.03)
    assert pert.rotvec[inl].std() == pytest.approx(sr, rel=0.03)
    assert abs(pert.position[inl].mean()) < 1e-4  # unbiased
    length = np.linalg.norm(pert.position[pert.outlier], axis=1)
    angle = np.linalg.norm(pert.rotvec[pert.outlier], axis=1)
    assert length.min() >= 0.03
    assert length.max() <= 0.08
    assert angle.min() >= math.radians(10)
    assert angle.max() <= math.radians(30)


def test_recorded_noise_matches_the_settings(recordings):
    # 2 recordings x 3 trials x 15 samples x 3 axes = 270 values: the standard deviation is
    # within 20 % (about 4.6 standard errors of 4.3 %).
    gp = np.concatenate([t.gripper_noise_position.ravel() for _, t in recordings.values()])
    gr = np.concatenate([t.gripper_noise_rotvec.ravel() for _, t in recordings.values()])
    assert gp.std() == pytest.approx(TINY.kinematic_position_sigma, rel=0.2)
    assert gr.std() == pytest.approx(TINY.kinematic_rotation_sigma, rel=0.2)
    for _, truth in recordings.values():
        inl = ~truth.tracker_outlier
        # no inlier beyond 5 sigma; outliers are several centimetres off
        assert np.abs(truth.tracker_noise_position[inl]).max() < 5 * TINY.tracker_position_sigma
        out = np.linalg.norm(truth.tracker_noise_position[truth.tracker_outlier], axis=1)
        assert (out >= 0.03).all()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"n_survey": 0}, r"n_survey to be an integer >= 1, got 0"),
        ({"n_trials": 2.0}, r"n_trials to be an integer >= 1"),
        ({"n_approach": 1}, r"n_approach to be an integer >= 2"),
        ({"outlier_fraction": 1.5}, r"outlier_fraction to be a probability in \[0, 1\]"),
        ({"tracker_position_sigma": -0.001}, r"tracker_position_sigma to be a number >= 0"),
        ({"distance": (0.7, 0.4)}, r"distance as \(low, high\)"),
        ({"distance": (0.0, 0.4)}, r"distance to be a range of distances above 0"),
        ({"elevation": (0.1, 2.0)}, r"elevation as \(low, high\)"),
        ({"image_format": "bmp"}, r"image_format to be one of raw, png, jpeg"),
        ({"outcome_format": "xml"}, r"outcome_format to be one of msg, json"),
        ({"oracle": "guess"}, r"Unknown grasp oracle 'guess'"),
        ({"rig": "rig"}, r"rig to be a StereoRender"),
        ({"rig": StereoRender(verge=0.1)}, r"verge 0"),
        ({"approach": 0.0}, r"approach to be a number > 0"),
        ({"start_ns": -1}, r"start_ns to be an integer >= 0"),
    ],
)
def test_bad_settings(change, match):
    with pytest.raises(InputError, match=match):
        ExplorationSettings(**change)


def test_bad_calls_write_nothing(tmp_path, recordings):
    with pytest.raises(InputError, match="Unknown object 'vase'"):
        record_exploration(tmp_path / "x.bag", "vase", np.random.default_rng(0), settings=TINY)
    with pytest.raises(InputError, match="Cannot infer the storage"):
        record_exploration(tmp_path / "x.txt", "mug", np.random.default_rng(0), settings=TINY)
    bad = dataclasses.replace(TINY, compression="bz2")
    with pytest.raises(InputError, match="Unsupported compression 'bz2'"):
        record_exploration(tmp_path / "x.mcap", "mug", np.random.default_rng(0), settings=bad)
    assert list(tmp_path.iterdir()) == []
    path, _ = recordings["mug.bag"]
    size = path.stat().st_size
    with pytest.raises(InputError, match="Refusing to overwrite"):
        record_exploration(path, "mug", np.random.default_rng(0), settings=TINY)
    assert path.stat().st_size == size


def test_settings_as_dict_is_json():
    import json

    d = ExplorationSettings().as_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["rig"]["fx"] == 650.0
    assert d["oracle"] == "lift"
    assert d["n_survey"] == 12
    assert d["n_trials"] == 20
    assert d["tracker_samples"] == 5
    assert d["distance"] is None


SAMPLE_DATA = SAMPLE_DATA
SAMPLES = ("pan.bag", "knife.mcap", "mug.db3")


def test_exploration_rng_and_storage_formats():
    for obj, stream in (("pan", 0), ("knife", 1), ("mug", 2)):  # the sample data's order
        expected = np.random.default_rng([4, stream]).integers(2**63, size=3)
        np.testing.assert_array_equal(
            recorder.exploration_rng(obj, 4).integers(2**63, size=3), expected
        )
    draws = {obj: recorder.exploration_rng(obj, 0).integers(2**63) for obj in OBJECTS}
    assert len(set(draws.values())) == len(OBJECTS)
    with pytest.raises(InputError, match="Unknown object 'vase'"):
        recorder.exploration_rng("vase", 0)
    with pytest.raises(InputError, match="seed to be an integer >= 0, got -1"):
        recorder.exploration_rng("pan", -1)
    assert recorder.storage_formats("a/b.bag") == {
        "image_format": "raw",
        "compression": "bz2",
        "outcome_format": "msg",
    }
    assert recorder.storage_formats("x.MCAP") == {"image_format": "png", "outcome_format": "json"}
    assert recorder.storage_formats(Path("x.db3"))["image_format"] == "jpeg"
    with pytest.raises(InputError, match=r"Cannot infer the storage of x\.txt"):
        recorder.storage_formats("x.txt")


def test_a_longer_exploration_continues_a_shorter_one(tmp_path):
    """Same object and seed, more trials: the same survey and mount, the same first trials."""
    settings = dataclasses.replace(TINY, image_format="png")
    short, long = (
        record_exploration(
            tmp_path / f"pan{n}.mcap",
            "pan",
            recorder.exploration_rng("pan", 5),
            settings=dataclasses.replace(settings, n_trials=n),
        )
        for n in (2, 4)
    )
    assert long.n_trials == 4
    for key in ("survey_object2base", "extrinsic_error", "edge_points"):
        np.testing.assert_array_equal(getattr(short, key), getattr(long, key), err_msg=key)
    for key in ("trial_object2base", "gripper2base", "trial_success", "trial_quality"):
        np.testing.assert_array_equal(getattr(short, key), getattr(long, key)[:2], err_msg=key)


def test_code_fingerprint_counts_code_not_comments():
    fp = recorder.code_fingerprint()
    assert len(fp) == 64
    assert int(fp, 16) >= 0
    assert recorder.code_fingerprint() == fp
    assert "edgeparts.sim.hand" in recorder.RECORDING_SOURCES
    code = 'def f(x):\n    """Doc."""\n    return x + 1  # one\n'
    same = '"""Module."""\n\n\ndef f(x):\n    # a comment\n    return (x +\n            1)\n'
    assert recorder._code_text(code) == recorder._code_text(same)
    assert recorder._code_text(code) != recorder._code_text(code.replace("+ 1", "+ 2"))


def test_code_fingerprint_covers_every_module_of_the_recorder_package():
    folder = Path(recorder.__file__).parent
    modules = {
        "edgeparts.sim.recorder" + ("" if p.stem == "__init__" else f".{p.stem}")
        for p in folder.glob("*.py")
    }
    assert modules <= set(recorder.RECORDING_SOURCES)


@pytest.mark.parametrize("name", SAMPLES)
def test_bundled_sample_data_is_described_and_seeded_as_the_recorder_says(name):
    """The bundled files' settings, seeds and README rows are those of write_sample_data
    (that they are its output, bit for bit, is test_write_sample_data's job)."""
    import json

    path = SAMPLE_DATA / name
    truth = read_truth(truth_path(path))
    obj = truth.header["object"]
    settings = dataclasses.replace(ExplorationSettings(), **recorder.storage_formats(name))
    assert truth.header["settings"] == json.loads(json.dumps(settings.as_dict()))
    # record_exploration seeds itself with the first draw of its generator.
    first = int(recorder.exploration_rng(obj, 0).integers(2**63))
    assert truth.header["seed_entropy"] == str(first)
    with open_recording(path) as rec:
        assert [t.success for t in rec.trials()] == truth.trial_success.tolist()
        assert len(rec.survey_stamps()) == settings.n_survey
    readme = (SAMPLE_DATA / "README.md").read_text(encoding="utf-8")
    size = path.stat().st_size
    row = f"| {size / 1e6:.2f} MB | {truth.n_trials} ({int(truth.trial_success.sum())}) |"
    (line,) = [ln for ln in readme.splitlines() if ln.startswith(f"| `{name}` | {obj} |")]
    assert line.endswith(row)


def test_generate_recording_bad_input_writes_nothing(tmp_path, capsys):
    from edgeparts.pipelines.cli import main

    afile = tmp_path / "taken.bag"
    afile.write_bytes(b"x")
    cases = [
        (["vase", "-o", "v.bag"], "Expected OBJECT, one of goblet, mug"),
        (["-o", "v.bag"], "Expected OBJECT, one of goblet, mug"),
        (["pan", "-o", "v.bag", "--trials", "0"], "Expected --trials >= 1, got 0"),
        (["pan", "-o", "v.txt"], "Cannot infer the storage of"),
        (["pan", "-o", "missing/v.bag"], f"folder {tmp_path / 'missing'} does not exist"),
        (["pan", "-o", "taken.bag/v.bag"], f"{afile} is not a folder"),
        (["pan", "-o", "taken.bag"], "Refusing to overwrite the existing"),
        (["pan", "-o", "v.bag", "--seed", "-1"], "Expected --seed >= 0, got -1"),
    ]
    for args, message in cases:
        args = [str(tmp_path / a) if a.endswith((".bag", ".txt")) else a for a in args]
        assert main(["generate", "recording", *args]) == 2, args
        err = capsys.readouterr().err
        assert message in err, (args, err)
        assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.bag"]
    assert afile.read_bytes() == b"x"
    assert main(["generate", "handles", "knife", "-o", str(tmp_path / "m")]) == 2
    assert "OBJECT is for `edgeparts generate recording`" in capsys.readouterr().err
    assert main(["generate", "sample-data", "-o", str(tmp_path / "s"), "--trials", "3"]) == 2
    assert "--trials is for `edgeparts generate recording`" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.bag"]


@pytest.mark.slow
def test_generate_recording_continues_the_sample_recording(tmp_path, capsys):
    """Seed 0 and fewer trials: the first trials of sample_data/knife.mcap, same settings."""
    from edgeparts.pipelines.cli import main

    path = tmp_path / "knife2.mcap"
    argv = ["generate", "recording", "knife", "-o", str(path), "--trials", "2", "--seed", "0"]
    assert main(argv) == 0
    assert "2 trials" in capsys.readouterr().out
    got, sample = read_truth(truth_path(path)), read_truth(SAMPLE_DATA / "knife.truth.npz")
    assert got.n_trials == 2
    assert got.header["settings"] == {**sample.header["settings"], "n_trials": 2}
    for key in ("trial_object2base", "gripper2base", "gripper2object", "trial_success"):
        np.testing.assert_array_equal(getattr(got, key), getattr(sample, key)[:2], err_msg=key)
    np.testing.assert_array_equal(got.survey_object2base, sample.survey_object2base)
    with open_recording(path) as rec:
        assert len(rec.trials()) == 2
    assert main(argv) == 2  # the recording exists now
    assert main([*argv, "--overwrite"]) == 0


@pytest.mark.slow
def test_write_sample_data(tmp_path):
    """write_sample_data writes what sample_data/ holds: the bundled files are its output."""
    files = recorder.write_sample_data(tmp_path, seed=0)
    names = sorted(p.name for p in files)
    assert names == sorted(
        [
            "pan.bag", "pan.truth.npz", "knife.mcap", "knife.truth.npz", "mug.db3",
            "mug.truth.npz", "stereo_left.yaml", "stereo_right.yaml", "README.md",
        ]
    )  # fmt: skip
    assert sum(p.stat().st_size for p in files) <= 20e6
    text = (tmp_path / "README.md").read_text()
    assert "edgeparts generate sample-data -o sample_data --seed 0" in text
    base = ExplorationSettings()
    for name in SAMPLES:
        with open_recording(tmp_path / name) as rec:
            assert len(rec.trials()) == base.n_trials
            assert len(rec.survey_stamps()) == base.n_survey
        new, bundled = (read_truth(truth_path(d / name)) for d in (tmp_path, SAMPLE_DATA))
        for key, value in new.arrays().items():
            np.testing.assert_array_equal(getattr(bundled, key), value, err_msg=f"{name} {key}")
        assert (tmp_path / name).read_bytes() == (SAMPLE_DATA / name).read_bytes(), name
    assert text == (SAMPLE_DATA / "README.md").read_text()
