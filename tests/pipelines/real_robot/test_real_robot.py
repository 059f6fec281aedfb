"""``edgeparts.pipelines.real_robot``: the paper's Sec. V-B on two objects, and its CLI."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PathCollection

from edgeparts import io
from edgeparts.datasets import testbed
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel, bounding_sphere
from edgeparts.parts import Rejection, TransferSettings, cut_part, part_generality
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.real_robot import (
    CSV_COLUMNS,
    RECORDING_SCHEMA,
    interior_optimum,
    load_object,
    plot_fig11,
    record_explorations,
    run_real_robot,
    score_parts,
    with_grasp_bandwidth,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N = 5  # parts per object: small enough to score both objects in a few seconds
FAST = {"n_samples": 200, "n_boot": 200, "progress": None}


@pytest.fixture(scope="module")
def models() -> tuple[ObjectModel, ObjectModel]:
    library = testbed.handle_library(
        ("cylinder", "box"), rng=np.random.default_rng(0), n_points=300, n_grasps=60
    )
    return library[0], library[1]


@pytest.fixture(scope="module")
def run(models, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("rr") / "out"
    result = run_real_robot(*models, out, n_parts=N, seed=0, workers=1, **FAST)
    return out, result


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def test_outputs_are_written_with_one_row_per_part(run, models):
    out, result = run
    for name in ("fig11a", "fig11b"):
        assert (out / f"{name}.png").read_bytes().startswith(PNG_MAGIC)
        assert b"<svg" in (out / f"{name}.svg").read_bytes()[:500]
    for name in ("fig12", "fig13"):
        assert (out / f"{name}.png").read_bytes().startswith(PNG_MAGIC)
    for role, source, target in (("pan", *models), ("knife", *models[::-1])):
        rows = _rows(out / f"{role}_parts.csv")
        assert len(rows) == N
        assert tuple(rows[0]) == CSV_COLUMNS
        assert [int(r["part"]) for r in rows] == list(range(N))
        for r in rows:
            assert (r["source"], r["target"]) == (source.name, target.name)
            centre = 1e-3 * np.array([float(r[f"centre_{a}_mm"]) for a in "xyz"])
            radius = 1e-3 * float(r["radius_mm"])
            # The part is what the sphere cuts from its source (Sec. IV-A) ...
            part = cut_part(source, centre + 0.0, radius + 1e-9)
            assert not isinstance(part, Rejection)
            assert int(r["points"]) == part.n_points >= 20
            assert int(r["grasps"]) == part.n_grasps >= 1
            # ... the abscissa is the diameter of its points' bounding sphere, <= 2 r ...
            d = 2e3 * bounding_sphere(part.visual.positions_).radius
            assert float(r["diameter_mm"]) == pytest.approx(d, abs=2e-3)
            assert float(r["diameter_mm"]) <= 2e3 * radius + 1e-2
            # ... and r is drawn in [0, d_source].
            assert 0.0 < radius <= source.diameter
            assert 0.0 <= float(r["generality"]) <= 1.2
            assert float(r["stderr"]) >= 0.0
    assert result["parameters"]["n_parts"] == N
    assert result["parameters"]["seed"] == 0
    assert result["parameters"]["n_samples"] == 200
    assert json.loads((out / "real_robot.json").read_text(encoding="utf-8")) == result


def test_report_names_the_best_parts_and_the_optimum_test(run):
    out, result = run
    text = (out / "real_robot.md").read_text(encoding="utf-8")
    for role in ("pan", "knife"):
        best = result["best"][role]
        rows = _rows(out / f"{role}_parts.csv")
        assert best["generality"] == max(float(r["generality"]) for r in rows)
        assert f"{best['generality']:.3f} +/- {best['stderr']:.3f}" in text
        test = result["optimum"][role]
        assert len(test["medians"]) == result["parameters"]["bins"] == 5
        assert sum(test["counts"]) == N
        assert test["interior"] == (0 < test["peak_bin"] < 4)
        assert 0.0 <= test["support"] <= 1.0
    assert text.count("| rank | part |") == 2
    assert "Beside the paper" in text
    assert result["fig13"][0]["label"] == "best"


def test_fig11_has_one_point_per_part_and_the_binned_medians(run, tmp_path):
    out, _ = run
    rows = _rows(out / "pan_parts.csv")
    d = 1e-3 * np.array([float(r["diameter_mm"]) for r in rows])
    g = np.array([float(r["generality"]) for r in rows])
    test = interior_optimum(d, g, bins=3, n_boot=0, rng=np.random.default_rng(0))
    fig = plot_fig11(d, g, tmp_path / "f.png", stderr=np.zeros(N), optimum=test)
    (ax,) = fig.axes
    scatter = [c for c in ax.collections if isinstance(c, PathCollection)]
    points = np.concatenate([c.get_offsets() for c in scatter if c.get_label() != "best"])
    assert len(points) == N
    np.testing.assert_allclose(np.sort(points[:, 0]), np.sort(1e3 * d))
    (line,) = [ln for ln in ax.get_lines() if "binned medians" in str(ln.get_label())]
    np.testing.assert_allclose(line.get_ydata(), test.medians)
    assert (tmp_path / "f.png").read_bytes().startswith(PNG_MAGIC)


def test_two_workers_give_the_same_tables(run, models, tmp_path):
    out, _ = run
    result = run_real_robot(*models, tmp_path / "w2", n_parts=N, seed=0, workers=2, **FAST)
    for role in ("pan", "knife"):
        assert (tmp_path / "w2" / f"{role}_parts.csv").read_bytes() == (
            out / f"{role}_parts.csv"
        ).read_bytes()
    assert result["best"] == json.loads((out / "real_robot.json").read_text())["best"]


def test_cli_on_model_files_reproduces_the_first_parts(run, models, tmp_path, capsys, monkeypatch):
    """Same seed, fewer parts: the same first parts with the same scores (per-part seeds)."""
    from rerun.chunk import RrdReader

    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
        monkeypatch.setenv(var, str(tmp_path / "xdg" / var.lower()))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    out, _ = run
    paths = [io.save_model(tmp_path / f"{m.name}.npz", m) for m in models]
    target = tmp_path / "cli"
    argv = ["experiment", "real-robot", "--pan", str(paths[0]), "--knife", str(paths[1])]
    argv += ["-o", str(target), "--parts", "3", "--samples", "200"]
    rrd = tmp_path / "rr.rrd"
    assert main([*argv, "--rrd", str(rrd), "--seed", "0"]) == 0
    captured = capsys.readouterr()
    assert "interior optimum" in captured.out
    assert "wall time" in captured.err
    for role in ("pan", "knife"):
        assert _rows(target / f"{role}_parts.csv") == _rows(out / f"{role}_parts.csv")[:3]
    inputs = json.loads((target / "real_robot.json").read_text())["objects"]
    assert inputs["cylinder"]["input"] == {"path": str(paths[0]), "kind": "model file"}
    # The recording holds both objects, the parts of each on its source, every score.
    entities = {str(c.entity_path) for c in RrdReader(rrd).stream().to_chunks()}
    assert {"/world/objects/cylinder/visual", "/world/objects/box/visual"} <= entities
    assert "/plots/generality" in entities
    for name in ("cylinder", "box"):
        assert (
            sum(
                e.startswith(f"/world/objects/{name}/parts/") and e.endswith("sphere")
                for e in entities
            )
            == 3
        )
    # Another seed draws other parts (into the same folder: --force).
    assert main([*argv, "--seed", "1", "--force"]) == 0
    assert _rows(target / "pan_parts.csv") != _rows(out / "pan_parts.csv")[:3]


def test_interior_optimum_on_known_curves():
    rng = np.random.default_rng(1)
    d = np.linspace(0.01, 0.2, 100)
    peaked = 0.5 - 40.0 * (d - 0.1) ** 2 + rng.normal(scale=0.01, size=d.size)
    test = interior_optimum(d, peaked, bins=5, n_boot=300, rng=np.random.default_rng(2))
    assert test.interior
    assert test.appears
    assert test.peak == 2
    assert test.margin > 0.1
    assert test.support > 0.95
    assert list(test.counts) == [20] * 5
    np.testing.assert_allclose(test.edges[[0, -1]], [0.01, 0.2])
    rising = d + rng.normal(scale=0.001, size=d.size)
    test = interior_optimum(rising, d, bins=5, n_boot=300, rng=np.random.default_rng(2))
    assert not test.interior
    assert not test.appears
    assert test.peak == 4
    assert test.margin <= 0
    assert test.support < 0.05
    # A stable interior peak too small to matter is not an optimum.
    tiny = interior_optimum(d, 0.01 * peaked, bins=5, n_boot=300, rng=np.random.default_rng(2))
    assert tiny.interior
    assert tiny.support > 0.9
    assert not tiny.appears
    # The order of the parts does not matter.
    perm = rng.permutation(d.size)
    again = interior_optimum(d[perm], peaked[perm], bins=5, n_boot=0, rng=rng)
    np.testing.assert_allclose(
        again.medians, interior_optimum(d, peaked, n_boot=0, rng=rng).medians
    )


def test_interior_optimum_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match=r"bins to be an integer in \[3, 4\]"):
        interior_optimum(np.ones(4), np.ones(4), bins=5, rng=rng)
    with pytest.raises(InputError, match="as many finite diameters"):
        interior_optimum(np.ones(4), np.ones(3), rng=rng)
    with pytest.raises(InputError, match="min_margin"):
        interior_optimum(np.ones(4), np.ones(4), bins=3, min_margin=-1.0, rng=rng)
    with pytest.raises(InputError, match="n_boot"):
        interior_optimum(np.ones(4), np.ones(4), bins=3, n_boot=-1, rng=rng)


def test_bad_inputs_raise_and_write_nothing(models, tmp_path):
    pan, knife = models
    no_grasps = ObjectModel(name="bare", visual=knife.visual)
    out = tmp_path / "none"
    with pytest.raises(InputError, match="'bare' has no successful grasps"):
        run_real_robot(pan, no_grasps, out, n_parts=2, **FAST)
    with pytest.raises(InputError, match="parts per object to be an integer >= 1, got 0"):
        run_real_robot(pan, knife, out, n_parts=0, **FAST)
    with pytest.raises(InputError, match=r"min_points .* positive integer, got 0"):
        run_real_robot(pan, knife, out, n_parts=2, min_points=0, **FAST)
    with pytest.raises(InputError, match="n_samples to be an integer >= 2, got 1"):
        run_real_robot(pan, knife, out, n_parts=2, **{**FAST, "n_samples": 1})
    with pytest.raises(InputError, match="must be unique"):
        run_real_robot(pan, pan, out, n_parts=2, **FAST)
    with pytest.raises(InputError, match="ObjectModel, got str"):
        run_real_robot(pan, "knife.npz", out, n_parts=2, **FAST)  # type: ignore[arg-type]
    assert not out.exists()
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    with pytest.raises(InputError, match="is a file"):
        run_real_robot(pan, knife, afile, n_parts=2, **FAST)
    with pytest.raises(InputError, match=r"Cannot create the output folder .*file\.txt is not a"):
        run_real_robot(pan, knife, afile / "sub" / "out", n_parts=2, **FAST)
    with pytest.raises(InputError, match="does not exist"):
        load_object(tmp_path / "missing.bag")
    with pytest.raises(InputError, match=r"Expected an object model \(.npz\) or a recording"):
        load_object(afile)
    assert main(["experiment", "real-robot", "--pan", str(afile), "-o", str(out)]) == 2
    assert not out.exists()


def test_with_grasp_bandwidth_keeps_the_kernels(models):
    pan, _ = models
    wide = with_grasp_bandwidth(pan, (0.01, 0.4))
    assert wide.grasps is not None
    assert pan.grasps is not None
    params = wide.grasps.get_params()
    assert (params["position_bandwidth"], params["orientation_bandwidth"]) == (0.01, 0.4)
    assert params["kernel"] == pan.grasps.get_params()["kernel"]
    np.testing.assert_array_equal(wide.grasps.positions_, pan.grasps.positions_)
    np.testing.assert_array_equal(wide.grasps.quaternions_, pan.grasps.quaternions_)
    assert wide.visual is pan.visual
    # A broader kernel makes g_o smoother: its peak density falls.
    p, q = pan.grasps.positions_[:5], pan.grasps.quaternions_[:5]
    assert np.all(wide.grasps.score_samples(p, q) < pan.grasps.score_samples(p, q))
    with pytest.raises(InputError, match="grasp position bandwidth"):
        with_grasp_bandwidth(pan, (0.0, 0.4))
    with pytest.raises(InputError, match=r"as \(metres, radians\)"):
        with_grasp_bandwidth(pan, (0.01,))  # type: ignore[arg-type]


@pytest.mark.slow
def test_load_object_ingests_a_recording_like_the_ingest_command(tmp_path):
    from edgeparts.pipelines.ingest import ingest
    from edgeparts.sim.recorder import ExplorationSettings, record_exploration

    path = tmp_path / "knife.mcap"
    settings = ExplorationSettings(n_survey=6, n_trials=4)
    record_exploration(path, "knife", np.random.default_rng(2), settings=settings)
    model, info = load_object(path, seed=3)
    assert info["kind"] == "ingested recording"
    assert info["ingest_seed"] == [3, 6]
    assert model.name == "knife"
    assert info["ingest_report"]
    same = ingest(path, rng=np.random.default_rng(np.random.SeedSequence([3, 6]))).model
    np.testing.assert_array_equal(model.visual.positions_, same.visual.positions_)
    assert model.n_grasps == same.n_grasps


def _scores(parts) -> list[float]:
    return [rp.generality for rp in parts[0].ranked + parts[1].ranked]


def test_transfer_settings_reach_every_part(models):
    """score_parts scores each part with part_generality, the given TransferSettings and the
    part's own seed; c overrides the settings' exponent."""
    pan, knife = models
    kw = {"n_parts": 2, "seed": 0, "n_samples": 200, "progress": None}
    paper = score_parts(pan, knife, **kw)
    assert _scores(score_parts(pan, knife, settings=TransferSettings(), **kw)) == _scores(paper)
    assert _scores(score_parts(pan, knife, c=7.0, **kw)) == _scores(
        score_parts(pan, knife, settings=TransferSettings(c=7.0), **kw)
    )
    modes = TransferSettings(poses="modes", bandwidth=(0.01, 0.4))
    got = score_parts(pan, knife, settings=modes, **kw)
    assert _scores(got) != _scores(paper)
    # The reference: the core's m(p, L) with the documented seed of the knife's first part.
    knife_seq = np.random.SeedSequence(0).spawn(2)[1]
    first = knife_seq.spawn(2)[1].spawn(2)[0]
    rp = got[1].ranked[0]
    value, err, per = part_generality(
        rp.part,
        ObjectLibrary([pan, knife]),
        settings=modes,
        n_samples=200,
        rng=np.random.default_rng(first),
    )
    assert (rp.generality, rp.stderr) == (value, err)
    assert set(per) == {pan.name}
    with pytest.raises(InputError, match="exponent c to be a number > 0, got 0"):
        score_parts(pan, knife, c=0, **kw)
    with pytest.raises(InputError, match="TransferSettings, got dict"):
        score_parts(pan, knife, settings={"c": 5.0}, **kw)  # type: ignore[arg-type]


def test_cli_settings_by_name(models, tmp_path, capsys):
    from edgeparts.pose import AlignmentOptions
    from edgeparts.sim.experiment import CONFIGS

    paths = [io.save_model(tmp_path / f"{m.name}.npz", m) for m in models]
    argv = ["experiment", "real-robot", "--pan", str(paths[0]), "--knife", str(paths[1])]
    argv += ["--parts", "3", "--samples", "200", "--seed", "0"]
    assert main([*argv, "-o", str(tmp_path / "a"), "--settings", "modes-upright-sharp"]) == 0
    assert "assumes z-up object frames" in capsys.readouterr().err
    kept = json.loads((tmp_path / "a" / "real_robot.json").read_text())["parameters"]
    assert kept["settings_name"] == "modes-upright-sharp"
    assert kept["transfer_settings"] == CONFIGS["modes-upright-sharp"].settings.as_dict()
    argv += ["-o", str(tmp_path / "b"), "--settings", "modes-upright-sharp"]
    assert main([*argv, "--default-alignment", "--c", "3"]) == 0
    out = tmp_path / "b"
    params = json.loads((out / "real_robot.json").read_text())["parameters"]
    assert params["settings_name"] == "modes-upright-sharp (alignment: AlignmentOptions())"
    assert params["c"] == 3.0
    assert params["transfer_settings"]["poses"] == "modes"
    assert params["transfer_settings"]["alignment"] == TransferSettings().as_dict()["alignment"]
    assert params["transfer_settings"]["alignment"]["n_modes"] == AlignmentOptions().n_modes
    report = (out / "real_robot.md").read_text()
    assert "h_o from the modes of q" in report
    assert "no upright prior" in report


# Small and fast explorations: quarter-size images, two survey views.
def _tiny():
    from edgeparts.sim.recorder import ExplorationSettings
    from edgeparts.sim.render import StereoRender

    rig = StereoRender(width=320, height=240, fx=325.0, supersample=1)
    return ExplorationSettings(n_survey=2, rig=rig, segments=32)


def test_record_explorations_reuses_only_what_matches(tmp_path):
    from edgeparts.sim.recorder import (
        code_fingerprint,
        exploration_rng,
        read_truth,
        record_exploration,
        storage_formats,
        truth_path,
    )

    tiny, lines = _tiny(), []
    found = record_explorations(tmp_path, 2, seed=3, settings=tiny, log=lines.append)
    assert list(found) == ["pan", "knife"]
    assert [p.name for p, _ in found.values()] == ["pan-t2-s3.bag", "knife-t2-s3.mcap"]
    assert [line.split(" ")[:2] for line in lines] == [
        ["pan:", "recording"],
        ["pan:", "recorded"],
        ["knife:", "recording"],
        ["knife:", "recorded"],
    ]
    assert lines[0].endswith("(no recording yet)")
    for role, (path, meta) in found.items():
        truth = read_truth(truth_path(path))
        assert truth.header["object"] == role
        assert truth.n_trials == 2
        assert meta == json.loads(path.with_suffix(".json").read_text())
        assert meta["schema"] == RECORDING_SCHEMA
        assert (meta["object"], meta["trials"], meta["seed"]) == (role, 2, 3)
        assert meta["successes"] == int(truth.trial_success.sum())
        assert meta["code"] == code_fingerprint()
        assert meta["bytes"] == path.stat().st_size
        assert truth.header["settings"] == meta["settings"]
    # The knife is the exploration `record_exploration` makes with exploration_rng.
    settings = replace(tiny, n_trials=2, **storage_formats("knife.mcap"))
    again = record_exploration(
        tmp_path / "direct.mcap", "knife", exploration_rng("knife", 3), settings=settings
    )
    knife_truth = read_truth(truth_path(found["knife"][0]))
    for key, value in again.arrays().items():
        np.testing.assert_array_equal(getattr(knife_truth, key), value, err_msg=key)
    # Same trials, seed and settings: both reused, untouched.
    stamps = {role: p.stat().st_mtime_ns for role, (p, _) in found.items()}
    lines.clear()
    assert record_explorations(tmp_path, 2, seed=3, settings=tiny, log=lines.append) == found
    assert len(lines) == 2
    assert all("reusing" in line for line in lines)
    assert {role: p.stat().st_mtime_ns for role, (p, _) in found.items()} == stamps
    # A provenance from other code, or a recording changed since: recorded again.
    pan_meta = found["pan"][0].with_suffix(".json")
    pan_meta.write_text(json.dumps({**found["pan"][1], "code": "0" * 64}))
    knife = found["knife"][0]
    knife.write_bytes(knife.read_bytes() + b"x")
    lines.clear()
    redone = record_explorations(tmp_path, 2, seed=3, settings=tiny, log=lines.append)
    assert "the recorder's code changed" in lines[0]
    assert "the file changed after it was recorded" in lines[2]
    # The simulation is deterministic: the same files again.
    assert redone["knife"][1]["sha256"] == found["knife"][1]["sha256"]
    assert redone["knife"][1]["truth_sha256"] == found["knife"][1]["truth_sha256"]
    assert redone["pan"][1]["code"] == code_fingerprint()
    truth = truth_path(found["pan"][0])
    truth.write_bytes(truth.read_bytes()[:-1])
    lines.clear()
    record_explorations(tmp_path, 2, seed=3, settings=tiny, log=lines.append)
    assert lines[0].endswith("(its ground truth pan-t2-s3.truth.npz changed after it was recorded)")
    assert "reusing" in lines[2]
    # Other exploration settings are never taken for these: both recorded again.
    lines.clear()
    other = record_explorations(
        tmp_path, 2, seed=3, settings=replace(tiny, tracker_dropout=0.5), log=lines.append
    )
    assert lines[0].endswith("(its provenance records other exploration settings)")
    assert lines[2].endswith("(its provenance records other exploration settings)")
    assert other["pan"][1]["settings"]["tracker_dropout"] == 0.5


def test_record_explorations_bad_input(tmp_path):
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    with pytest.raises(InputError, match="trials per object to be an integer >= 1, got 0"):
        record_explorations(tmp_path, 0)
    with pytest.raises(InputError, match="seed to be an integer >= 0, got -1"):
        record_explorations(tmp_path, 2, seed=-1)
    with pytest.raises(InputError, match="Cannot create the recordings folder"):
        record_explorations(afile / "rec", 2)
    with pytest.raises(InputError, match="ExplorationSettings, got str"):
        record_explorations(tmp_path, 2, settings="tiny")  # type: ignore[arg-type]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--trials", "0"], "Expected --trials >= 1, got 0"),
        (["--trials", "2", "--pan", "x.bag"], "give either --trials N or --pan/--knife"),
        (["--settings", "best"], "Unknown --settings best; valid ones are default, paper, modes"),
    ],
)
def test_cli_bad_trials_and_settings(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    assert main(["experiment", "real-robot", "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_cli_records_explorations_then_reuses_them(tmp_path, capsys):
    out = tmp_path / "rr"
    argv = ["experiment", "real-robot", "-o", str(out), "--trials", "4", "--parts", "3"]
    argv += ["--samples", "200", "--seed", "0"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "pan: recording 4 trials" in err
    assert "knife: recording 4 trials" in err
    result = json.loads((out / "real_robot.json").read_text())
    for role, name in (("pan", "pan-t4-s0.bag"), ("knife", "knife-t4-s0.mcap")):
        path = out / "recordings" / name
        info = next(v["input"] for v in result["objects"].values() if v["role"] == role)
        assert info["path"] == str(path)
        assert info["kind"] == "ingested recording"
        assert info["recording"] == json.loads(path.with_suffix(".json").read_text())
        assert info["recording"]["trials"] == 4
    report = (out / "real_robot.md").read_text()
    assert report.count("(simulated by edgeparts.sim.recorder: 4 trials, ") == 2
    assert main([*argv, "--force"]) == 0
    err = capsys.readouterr().err
    assert "pan: reusing" in err
    assert "knife: reusing" in err
    assert json.loads((out / "real_robot.json").read_text())["best"] == result["best"]
