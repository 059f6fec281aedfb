"""The ``edgeparts`` command line, run in-process through ``main(argv)``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edgeparts import io
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.pipelines.cli import COMMANDS, main


def test_help_lists_every_command_with_an_example(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        assert "Example" in capsys.readouterr().out


def test_demo_runs_and_writes_its_files(tmp_path, capsys):
    assert main(["demo", "--output", str(tmp_path / "out"), "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "BC(grasps, itself)" in out
    assert "identical densities" in out
    surface = io.load_density(tmp_path / "out" / "mug_surface.npz")
    assert isinstance(surface, OrientedPointDensity)
    assert len(surface) == 2000
    ply = io.read_ply(tmp_path / "out" / "mug_surface.ply")
    assert ply["x"].shape == (2000,)
    assert (tmp_path / "out" / "mug_grasps_nuklei.xml").stat().st_size > 0
    # The reduced simulated experiment: one planner -> transfer row per object, its files.
    assert out.count("planner -> transfer") == 3
    sim = tmp_path / "out" / "paper_sim"
    assert (sim / "table3.png").read_bytes()[:4] == b"\x89PNG"
    assert "Table III" in (sim / "table3.md").read_text()
    # Stereo: a calibrated rig, then a mug's edge density from one rendered stereo pair.
    stereo = tmp_path / "out" / "stereo"
    assert "stereo rig calibrated" in out
    report = json.loads((stereo / "rig" / "report.json").read_text())
    assert abs(report["baseline_m"] - 0.09) < 1e-4
    edges = io.load_density(stereo / "mug_edges.npz")
    assert isinstance(edges, OrientedPointDensity)
    assert edges.symmetry == "axial"
    ply = io.read_ply(stereo / "mug_edges.ply")
    assert ply["x"].shape == (len(edges),)
    assert len(edges) >= 20


class _StopError(Exception):
    pass


@pytest.mark.parametrize("force", [False, True])
def test_demo_passes_force_on_to_the_library_calls(tmp_path, monkeypatch, force):
    # No context variable: `edgeparts demo --force` gives run_demo force=True, and the
    # demo gives it to the calibration workflow, which would refuse existing outputs.
    import edgeparts.calibration
    from edgeparts.pipelines import demo
    from edgeparts.pipelines.commands import demo as command

    given = {}

    def fake_run_demo(output, *, seed, sample_data, force):
        given["run_demo"] = force
        report = demo.DemoReport()
        report.add("step", "result")
        return report

    def fake_calibrate(*args, force, **kwargs):
        given["calibrate"] = force
        raise _StopError

    monkeypatch.setattr(command, "run_demo", fake_run_demo)
    argv = ["demo", "--output", str(tmp_path / "out")] + (["--force"] if force else [])
    assert main(argv) == 0
    monkeypatch.setattr(edgeparts.calibration, "calibrate_stereo_folder", fake_calibrate)
    with pytest.raises(_StopError):
        demo._demo_stereo(tmp_path / "stereo", 0, demo.DemoReport(), force=force)
    assert given == {"run_demo": force, "calibrate": force}


@pytest.fixture
def density_file(tmp_path):
    rng = np.random.default_rng(0)
    p = rng.normal(scale=0.02, size=(20, 3))
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    path = tmp_path / "grasps.npz"
    io.save_density(path, PoseDensity(0.01, 0.2).fit(p, q), metadata={"object": "cup"})
    return path


def test_info_prints_the_header(density_file, capsys):
    assert main(["info", str(density_file)]) == 0
    out = capsys.readouterr().out
    assert "PoseDensity" in out
    assert "20" in out
    assert "cup" in out


@pytest.mark.parametrize(("fmt", "suffix"), [("nuklei-txt", "txt"), ("nuklei-xml", "xml")])
def test_export_round_trips_through_nuklei_formats(density_file, tmp_path, fmt, suffix):
    out = tmp_path / f"grasps.{suffix}"
    assert (
        main(["export", str(density_file), "--to", fmt, "--length-unit", "mm", "-o", str(out)]) == 0
    )
    if fmt == "nuklei-txt":
        back = io.import_nuklei_txt(
            out,
            position_bandwidth=0.01,
            orientation_bandwidth=0.2,
            kernel="paper",
            length_unit="mm",
        )
    else:
        back = io.import_nuklei_xml(out, length_unit="mm")
    orig = io.load_density(density_file)
    np.testing.assert_allclose(back.positions_, orig.positions_, atol=1e-9)


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip file at all")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edgeparts info: error:")
    assert "broken.npz" in err
    assert "\n" not in err
    assert (
        main(
            ["export", str(tmp_path / "missing.npz"), "--to", "ply", "-o", str(tmp_path / "x.ply")]
        )
        == 2
    )
    assert not (tmp_path / "x.ply").exists()


# ---------------------------------------------------------------------------------------
# edgeparts info on object models, libraries and part dictionaries


def _info_model(name: str, seed: int, *, grasps: bool = True):
    from edgeparts.datasets.solids import sample_mug, surface_grasps
    from edgeparts.models import ObjectModel

    rng = np.random.default_rng(seed)
    p, n = sample_mug(200, rng)
    visual = OrientedPointDensity(0.004, 0.25, symmetry="directed").fit(p, n)
    if not grasps:
        return ObjectModel(name, visual, metadata={"bag": f"{name}.bag"})
    gp, gq = surface_grasps(p[:30], n[:30], rng)
    return ObjectModel(
        name,
        visual,
        PoseDensity(0.01, 0.3).fit(gp, gq),
        failed_grasps=PoseDensity(0.01, 0.3).fit(gp[:5], gq[:5]),
        frame="mug_link",
        metadata={"bag": f"{name}.bag"},
    )


def test_info_summarises_a_model(tmp_path, capsys):
    model = _info_model("mug", 0)
    path = io.save_model(tmp_path / "mug.npz", model)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "edgeparts.model v1" in out
    for line in (
        "name        mug",
        "frame       mug_link",
        "points      200",
        "grasps      30",
        "failed      5",
        f"diameter    {model.diameter * 1000:.1f} mm",
        "visual      paper h=4.0 mm sigma=0.25 rad directed",
        "grasp kde   paper h=10.0 mm sigma=0.3 rad",
        "bag         mug.bag",
    ):
        assert line in out


def test_info_summarises_a_library_one_line_per_object(tmp_path, capsys):
    from edgeparts.models import ObjectLibrary

    library = ObjectLibrary([_info_model("mug", 0), _info_model("cup", 1, grasps=False)])
    path = io.save_library(tmp_path / "library.npz", library)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "edgeparts.library v1" in out
    assert "objects     2" in out
    lines = out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:2] == ["name", "frame"])
    mug, cup = lines[header + 1].split(), lines[header + 2].split()
    assert mug[:5] == ["mug", "mug_link", "200", "30", "5"]
    assert cup[:5] == ["cup", "object", "200", "0", "0"]
    assert float(mug[5]) == pytest.approx(library["mug"].diameter * 1000, abs=0.05)


def test_info_summarises_a_dictionary_as_a_table(tmp_path, capsys):
    from edgeparts.models import Part, PartDictionary, RankedPart

    mug = _info_model("mug", 0)
    assert mug.grasps is not None
    ranked = []
    for rank, (k, radius, generality) in enumerate([(0, 0.04, 0.8), (3, 0.05, 0.55)]):
        centre = mug.grasps.positions_[k]
        v = np.linalg.norm(mug.visual.positions_ - centre, axis=1) <= radius
        g = np.linalg.norm(mug.grasps.positions_ - centre, axis=1) <= radius
        part = Part("mug", centre, radius, mug.visual.subset(v), mug.grasps.subset(g))
        ranked.append(RankedPart(part, generality, 0.01, {"cup": (generality, 0.01)}, 10 + rank))
    dictionary = PartDictionary(ranked, 5.0, {"seed": 11, "n_candidates": 20})
    path = io.save_dictionary(tmp_path / "parts.npz", dictionary)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "edgeparts.dictionary v1" in out
    assert "c           5.0" in out
    assert "seed        11" in out
    assert "n_candidates 20" in out
    rows = [
        line.split()
        for line in out.splitlines()
        if line.split()[:2] in (["1", "mug"], ["2", "mug"])
    ]
    assert len(rows) == 2
    for row, ranked_part in zip(rows, dictionary, strict=True):
        assert row[2] == f"{ranked_part.part.radius * 1000:.1f}"
        assert row[3:6] == [f"{ranked_part.generality:.3f}", "+/-", "0.010"]
        assert row[6:] == [str(ranked_part.part.n_points), str(ranked_part.part.n_grasps)]


def test_info_reads_only_headers_and_flags_newer_versions(tmp_path, capsys):
    path = io.save_model(tmp_path / "mug.npz", _info_model("mug", 0))
    header = io.read_header(path)
    header["version"] = 2
    _, arrays = io.read_npz(path, io.MODEL_SCHEMA, 1)
    io.write_npz_atomic(path, arrays, header)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "edgeparts.model v2 (newer than v1" in out
    assert "points      200" in out


def test_info_refuses_an_unknown_schema_in_one_line(tmp_path, capsys):
    path = io.write_npz_atomic(
        tmp_path / "odd.npz", {"a": np.zeros(3)}, {"schema": "someone.else", "version": 1}
    )
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edgeparts info: error:")
    assert "odd.npz holds schema 'someone.else'" in err
    assert "\n" not in err
    assert main(["info", "--json", str(path)]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["files"]
    assert entry["header"]["schema"] == "someone.else"
