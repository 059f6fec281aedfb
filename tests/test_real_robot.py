"""``edgeparts.pipelines.real_robot``: the paper's Sec. V-B on two objects, and its CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PathCollection

from edgeparts import io, testbed
from edgeparts.errors import InputError
from edgeparts.models import ObjectModel, bounding_sphere
from edgeparts.parts import Rejection, cut_part
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.real_robot import (
    CSV_COLUMNS,
    interior_optimum,
    load_object,
    plot_fig11,
    run_real_robot,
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
    printed = capsys.readouterr().out
    assert "interior optimum" in printed
    assert "wall time" in printed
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
    # Another seed draws other parts.
    assert main([*argv, "--seed", "1"]) == 0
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
