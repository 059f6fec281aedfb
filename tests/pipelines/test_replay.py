"""Tests of `edgeparts replay` and of the --rrd options of learn and transfer, in-process."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from rrd_reading import cells, read_rrd

from edgeparts import io, viz
from edgeparts.datasets import testbed
from edgeparts.errors import InputError
from edgeparts.parts import rank_parts
from edgeparts.pipelines.cli import main
from edgeparts.pipelines.commands import replay

pytestmark = [
    pytest.mark.filterwarnings("error::rerun.error_utils.RerunWarning"),
    pytest.mark.usefixtures("rerun_home"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    library = testbed.handle_library(rng=np.random.default_rng(0), n_points=400, n_grasps=60)
    models = []
    for model in library:
        models.append(io.save_model(folder / f"{model.name}.npz", model))
    dictionary, _ = rank_parts(
        library.without(library.names[2]), n_parts=4, keep=2, n_samples=300, progress=None
    )
    parts = io.save_dictionary(folder / "parts.npz", dictionary)
    return {"models": models, "dictionary": parts, "library": library, "folder": folder}


def run_replay(argv):
    parser = argparse.ArgumentParser()
    replay.add_arguments(parser)
    return replay.run(parser.parse_args([str(a) for a in argv]))


def test_replay_models(tmp_path, files, capsys):
    out = tmp_path / "models.rrd"
    assert run_replay([*files["models"], "-o", out]) == 0
    assert "3 models" in capsys.readouterr().out
    rows = read_rrd(out)
    for model in files["library"]:
        (pts,) = cells(rows, f"/world/objects/{model.name}/visual", "Points3D:positions")
        np.testing.assert_allclose(pts, model.visual.positions_, atol=1e-6)
        assert cells(rows, f"/world/objects/{model.name}", "Transform3D:translation")


def test_replay_dictionary_on_object_is_reproducible(tmp_path, files):
    obj = files["models"][2]
    argv = [files["dictionary"], *files["models"][:2], "--object", obj, "--samples", "200"]
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    assert run_replay([*argv, "-o", a]) == 0
    assert run_replay([*argv, "-o", b]) == 0
    rows = read_rrd(a)
    assert sorted(map(repr, rows)) == sorted(map(repr, read_rrd(b)))
    ents = {e for e, _, _, _ in rows}
    base = "/world/alignment/dictionary_0"
    for k in range(2):
        assert f"{base}/rank_{k}/search/chain_00" in ents
        assert f"{base}/rank_{k}/best/visual" in ents
    name = files["library"][2].name
    f = np.ravel(cells(rows, f"/plots/f/{name}", "Scalars:scalars"))
    assert len(f) == 2
    assert np.all((f >= 0) & (f <= 1))
    assert "/plots/generality" in ents  # the models it was learned from: the ranking too
    names = {n for _, t, _, _ in rows for n, _ in t}
    assert names == {"part", "search_step"}


def test_replay_bad_inputs(tmp_path, files):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(InputError, match=r"unknown file type '\.txt'"):
        run_replay([text, "-o", tmp_path / "x.rrd"])
    with pytest.raises(InputError, match="give --object MODEL"):
        run_replay([files["dictionary"], "-o", tmp_path / "x.rrd"])
    with pytest.raises(InputError, match="one object model"):
        run_replay([files["models"][0], "--object", files["dictionary"], "-o", tmp_path / "x.rrd"])
    with pytest.raises(InputError, match="no such file"):
        run_replay([tmp_path / "nope.npz", "-o", tmp_path / "x.rrd"])
    with pytest.raises(InputError, match=r"end in \.rrd"):
        run_replay([files["models"][0], "-o", tmp_path / "x.bin"])
    assert not (tmp_path / "x.rrd").exists()


def test_replay_files_is_the_library_call_behind_the_command(tmp_path, files, capsys):
    by_command, by_library = tmp_path / "command.rrd", tmp_path / "library.rrd"
    assert run_replay([*files["models"], "-o", by_command]) == 0
    counts = viz.replay_files(files["models"], by_library)
    assert counts == {"models": 3, "dictionaries": 0, "grasps": 0, "densities": 0}
    assert sorted(map(repr, read_rrd(by_library))) == sorted(map(repr, read_rrd(by_command)))
    obj = files["models"][2]
    counts = viz.replay_files(
        [str(files["dictionary"])], tmp_path / "d.rrd", object_path=str(obj), samples=100
    )
    assert counts == {"models": 0, "dictionaries": 1, "grasps": 0, "densities": 0}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({}, r"parts\.npz is a part dictionary; give object_path"),
        (
            {"object_path": "dictionary"},
            r"Expected object_path .*parts\.npz to be one object model",
        ),
    ],
)
def test_replay_files_errors_name_the_input(tmp_path, files, kwargs, match):
    kwargs = {k: files[v] for k, v in kwargs.items()}
    with pytest.raises(InputError, match=match) as info:
        viz.replay_files([files["dictionary"]], tmp_path / "x.rrd", **kwargs)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "x.rrd").exists()


def test_replay_spawn_without_display(tmp_path, files, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(InputError, match=r"display|viewer"):
        run_replay([files["models"][0], "-o", tmp_path / "s.rrd", "--spawn"])
    assert not (tmp_path / "s.rrd").exists()


def test_learn_and_transfer_rrd_then_replay_grasps(tmp_path, files):
    models = [str(p) for p in files["models"][:2]]
    parts, learned = tmp_path / "parts.npz", tmp_path / "learn.rrd"
    argv = ["learn", *models, "-o", str(parts), "--parts", "3", "--keep", "2"]
    assert main([*argv, "--samples", "200", "--rrd", str(learned)]) == 0
    rows = read_rrd(learned)
    assert len(cells(rows, "/plots/generality", "Scalars:scalars")) == 3
    dictionary = io.load_dictionary(parts)
    for k, rp in enumerate(dictionary):
        assert cells(
            rows, f"/world/objects/{rp.part.source}/parts/rank_{k}/visual", "Points3D:positions"
        )
    grasps, moved = tmp_path / "grasps.npz", tmp_path / "transfer.rrd"
    obj = str(files["models"][2])
    argv = ["transfer", "--dictionary", str(parts), "--object", obj, "-o", str(grasps)]
    assert main([*argv, "--samples", "30", "--rrd", str(moved)]) == 0
    rows = read_rrd(moved)
    strips = [
        s for e, _, c, s in rows if e.startswith("/world/transfer/grasps/") and c.endswith("strips")
    ]
    assert sum(len(s) for s in strips) == 30 * 5
    assert cells(rows, "/world/transfer/visual", "Points3D:positions")
    replayed = tmp_path / "grasps.rrd"
    assert run_replay([grasps, "--object", obj, "-o", replayed]) == 0
    rows = read_rrd(replayed)
    strips = [s for e, _, c, s in rows if e.startswith("/world/grasps/grasps/") and "strips" in c]
    assert sum(len(s) for s in strips) == 30 * 5
    assert main(["learn", *models, "-o", str(parts), "--rrd", str(tmp_path / "no" / "x.rrd")]) == 2
