"""``edgeparts generate``, ``learn`` and ``transfer``, run in-process through ``main(argv)``."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from edgeparts import io
from edgeparts.datasets import testbed
from edgeparts.io import GRASPS_SCHEMA, GRASPS_VERSION
from edgeparts.models import ObjectModel
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.commands import learn

# Small enough to rank in a few seconds: 3 objects, 5 candidates, 500 Monte Carlo samples.
LEARN = ["--parts", "5", "--keep", "3", "--samples", "500", "--seed", "4"]


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("models")
    library = testbed.handle_library(
        ("cylinder", "box", "sphere"), rng=np.random.default_rng(0), n_points=500, n_grasps=80
    )
    return [io.save_model(folder / f"{model.name}.npz", model) for model in library]


@pytest.fixture(scope="module")
def learned(models, tmp_path_factory) -> Path:
    """A dictionary learned without interruption, checkpointed in the default folder."""
    out = tmp_path_factory.mktemp("learned") / "parts.npz"
    assert main(["learn", *map(str, models), "-o", str(out), *LEARN]) == 0
    return out


def _scores(path: Path) -> list[tuple[int, str, float, float]]:
    return [(rp.index, rp.part.source, rp.generality, rp.stderr) for rp in io.load_dictionary(path)]


def test_learn_writes_a_dictionary_that_loads_and_info_prints(learned, capsys):
    dictionary = io.load_dictionary(learned)
    assert dictionary.k == 3
    assert dictionary.c == 5.0
    assert dictionary.params["seed"] == 4
    assert dictionary.params["n_parts"] == 5
    assert [rp.generality for rp in dictionary] == sorted(
        (rp.generality for rp in dictionary), reverse=True
    )
    assert (learned.parent / "parts.npz.parts" / "manifest.json").is_file()
    assert main(["info", str(learned)]) == 0
    out = capsys.readouterr().out
    assert "edgeparts.dictionary v1" in out
    for rank, rp in enumerate(dictionary, start=1):
        assert f"{rp.generality:.3f} +/- {rp.stderr:.3f}" in out
        assert f"{rank}     {rp.part.source}" in out


def test_learn_prints_seed_rejections_and_the_top_parts(models, tmp_path, capsys):
    out = tmp_path / "parts.npz"
    assert main(["learn", *map(str, models), "-o", str(out), *LEARN]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "seed 4" in captured.err
    assert "rejected draws:" in text
    assert "| rank | part | source | radius mm | points | grasps | generality |" in text
    assert "resumed" not in text
    for rp in io.load_dictionary(out):
        assert f"{rp.generality:.3f} +/- {rp.stderr:.3f} |" in text


def test_an_interrupted_learn_resumes_to_the_same_dictionary(
    models, learned, tmp_path, capsys, monkeypatch
):
    out, checkpoint = tmp_path / "parts.npz", tmp_path / "ckpt"
    argv = ["learn", *map(str, models), "-o", str(out), "--checkpoint", str(checkpoint), *LEARN]

    finished: list[int] = []

    def interrupt_after_two(index: int, result: dict) -> None:
        finished.append(index)
        if len(finished) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(
        learn, "rank_parts", functools.partial(learn.rank_parts, on_part=interrupt_after_two)
    )
    assert main(argv) == 130
    assert "rerun to resume" in capsys.readouterr().err
    assert not out.exists()
    assert len(list(checkpoint.glob("task-*.npz"))) == 2
    monkeypatch.undo()

    assert main(argv) == 0
    assert "resumed 2 finished parts" in capsys.readouterr().err
    assert _scores(out) == _scores(learned)

    out.unlink()
    assert main(argv) == 0
    assert "resumed 5 finished parts" in capsys.readouterr().err
    assert _scores(out) == _scores(learned)


def _without_grasps(path: Path, folder: Path) -> Path:
    model = io.load_model(path)
    return io.save_model(folder / "bare.npz", ObjectModel("bare", model.visual))


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("missing", "no such file"),
        ("one object", "at least 2 objects"),
        ("no grasps", "has no successful grasps"),
        ("keep > parts", "keep"),
        ("bad scheduler", "tcp://HOST:PORT"),
        ("bad dedupe", "--dedupe"),
    ],
)
def test_learn_rejects_bad_input_in_one_line(models, tmp_path, capsys, case, needle):
    out = tmp_path / "parts.npz"
    files = [str(m) for m in models]
    extra = ["--parts", "3", "--keep", "2"]
    if case == "missing":
        files.append(str(tmp_path / "nope.npz"))
    elif case == "one object":
        files = files[:1]
    elif case == "no grasps":
        files.append(str(_without_grasps(models[0], tmp_path)))
    elif case == "keep > parts":
        extra = ["--parts", "3", "--keep", "4"]
    elif case == "bad scheduler":
        extra += ["--scheduler", "not an address"]
    else:
        extra += ["--dedupe", "-0.5"]
    assert main(["learn", *files, "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edgeparts learn: error:")
    assert needle in err
    assert "\n" not in err
    assert not out.exists()
    assert not (tmp_path / "parts.npz.parts").exists()


@pytest.fixture(scope="module")
def cone(tmp_path_factory) -> ObjectModel:
    points, normals = testbed.handled_object("cone", 500, np.random.default_rng(1))
    from edgeparts.density import OrientedPointDensity

    visual = OrientedPointDensity(0.004, 0.3, symmetry="directed").fit(points, normals)
    return ObjectModel("cone", visual, frame="cone_link")


@pytest.mark.parametrize("kind", ["model", "density", "ply"])
def test_transfer_writes_grasps_with_their_header(learned, cone, tmp_path, capsys, kind):
    if kind == "model":
        obj = io.save_model(tmp_path / "cone.npz", cone)
    elif kind == "density":
        obj = io.save_density(tmp_path / "cone_visual.npz", cone.visual)
    else:
        obj = io.export_density_ply(tmp_path / "cone.ply", cone.visual)
    out = tmp_path / "grasps.npz"
    argv = ["transfer", "--dictionary", str(learned), "--object", str(obj), "-o", str(out)]
    assert main([*argv, "--samples", "40", "--seed", "2"]) == 0
    printed = capsys.readouterr().out
    assert "| part | source | radius mm | grasps | share of mass |" in printed

    header, arrays = io.read_npz(out, GRASPS_SCHEMA, GRASPS_VERSION)
    positions = io.check_npz_array(out, arrays, "positions", (40, 3))
    quaternions = io.check_npz_array(out, arrays, "quaternions", (40, 4))
    io.check_npz_array(out, arrays, "log_density", (40,))
    part = io.check_npz_array(out, arrays, "part", (40,), dtype=np.int64)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-9)
    assert set(part) <= {0, 1, 2}
    assert np.all(np.linalg.norm(positions, axis=1) < 0.5)  # metres, near the object
    assert header["units"] == {"position": "m", "orientation": "rad"}
    assert header["quaternion_order"] == "wxyz"
    assert header["frame"] == ("cone_link" if kind == "model" else "object")
    assert header["dictionary"] == str(learned)
    assert header["seed"] == 2
    assert header["n_grasps"] == 40
    assert len(header["part_weights"]) == 3
    assert sum(header["part_weights"]) == pytest.approx(1.0)
    assert header["grasps_per_part"] == np.bincount(part, minlength=3).tolist()

    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "edgeparts.grasps v1" in info
    assert "n_grasps    40" in info


def test_transfer_rejects_a_pose_density_as_the_object(learned, tmp_path, capsys):
    model = io.load_dictionary(learned)[0].part
    grasps = io.save_density(tmp_path / "g.npz", model.grasps)
    out = tmp_path / "grasps.npz"
    argv = ["transfer", "--dictionary", str(learned), "--object", str(grasps), "-o", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("edgeparts transfer: error:")
    assert "pose density" in err
    assert "\n" not in err
    assert not out.exists()


def test_generate_writes_models_that_learn_reads(tmp_path, capsys):
    folder = tmp_path / "novel"
    argv = ["generate", "handles", "-o", str(folder), "--bodies", "cone,box"]
    assert main([*argv, "--points", "200", "--grasps", "20", "--seed", "3"]) == 0
    assert "seed 3" in capsys.readouterr().err
    library = io.load_models(sorted(folder.glob("*.npz")))
    assert library.names == ("box", "cone")
    assert [m.n_points for m in library] == [200, 200]
    assert [m.n_grasps for m in library] == [20, 20]
    assert main(["generate", "handles", "-o", str(folder), "--bodies", "cube"]) == 2
    assert "cube" in capsys.readouterr().err
