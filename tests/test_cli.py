"""The ``edgeparts`` command line, run in-process through ``main(argv)``."""

from __future__ import annotations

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
