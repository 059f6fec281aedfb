"""Checkpoints keyed by the inputs' contents (issue 16): never resume a stale result.

Every resumable job (``rank_parts``, ``simulate_grasps``, ``execute_poses`` and the
experiment built on them) keys its :class:`~edgeparts.parallel.ResultStore` by the content
digests of its inputs, the version of its results and every setting. These tests edit one
input at a time and check that a rerun on the same checkpoint is refused with a message
naming what changed, that ``restart`` recomputes what a fresh run computes, that unchanged
inputs still resume, and that checkpoints of an older edgeparts are refused unless adopted.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from edgeparts import geometry, io
from edgeparts.datasets import testbed
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel, model_digest
from edgeparts.parallel import ResultStore, adopt_checkpoint, content_digest
from edgeparts.parts import PartWeights, PoseSource, TransferSettings, rank_parts
from edgeparts.pipelines.cli import build_parser, main
from edgeparts.pose import AlignmentOptions

# Small enough to rank in a few seconds: 3 objects, 3 candidates, 300 Monte Carlo samples.
RANK = {"n_parts": 3, "keep": 2, "n_samples": 300, "seed": 4, "progress": None}


def _library() -> ObjectLibrary:
    return testbed.handle_library(
        ("cylinder", "box", "sphere"), rng=np.random.default_rng(0), n_points=400, n_grasps=60
    )


def _refit(density, positions, orientations, weights=None):
    """A density of the same kind and kernel on other kernels."""
    fresh = type(density)(**density.get_params())
    return fresh.fit(positions, orientations, density.weights_ if weights is None else weights)


def _rotated_grasps(model: ObjectModel, degrees: float = 30.0) -> ObjectModel:
    """``model`` with its grasps (positions and orientations) rotated about the object's z."""
    a2b = np.eye(4)
    a2b[:3, :3] = geometry.matrix_from_rotvec([0.0, 0.0, np.radians(degrees)])
    g = model.grasps
    assert g is not None
    p, q = geometry.transform_poses(a2b, g.positions_, g.quaternions_)
    return dataclasses.replace(model, grasps=_refit(g, p, q))


def _moved_point(model: ObjectModel, index: int = 0, by: float = 1e-3) -> ObjectModel:
    """``model`` with one visual point moved by ``by`` metres along x."""
    v = model.visual
    p = v.positions_.copy()
    p[index, 0] += by
    return dataclasses.replace(model, visual=_refit(v, p, v.directions_))


def _replaced(library: ObjectLibrary, model: ObjectModel) -> ObjectLibrary:
    return ObjectLibrary([model if m.name == model.name else m for m in library])


def _ranking(dictionary) -> list[tuple]:
    return [(rp.index, rp.generality, rp.stderr, dict(rp.per_object)) for rp in dictionary]


def _ranked(report) -> list[tuple]:
    return [(rp.index, rp.generality, rp.stderr, dict(rp.per_object)) for rp in report.ranked]


def _files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return _library()


@pytest.fixture(scope="module")
def fresh(library):
    """The ranking without a checkpoint: what every resumed or restarted run must equal."""
    return rank_parts(library, **RANK)


@pytest.fixture(scope="module")
def template(library, tmp_path_factory) -> Path:
    """A finished checkpoint of the ranking, copied by each test that edits it."""
    directory = tmp_path_factory.mktemp("template") / "parts"
    rank_parts(library, **RANK, checkpoint=directory)
    return directory


@pytest.fixture
def checkpoint(template, tmp_path) -> Path:
    directory = tmp_path / "parts"
    shutil.copytree(template, directory)
    return directory


# -- digests ---------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=1, max_dims=3, max_side=5),
        elements=st.floats(-1e3, 1e3, allow_nan=False),
    ),
    st.data(),
)
def test_a_digest_ignores_memory_layout_and_sees_every_element(array, data):
    digest = content_digest({"a": array})
    assert content_digest({"a": np.asfortranarray(array)}) == digest
    assert content_digest({"a": array.astype(">f8")}) == digest  # big-endian
    padded = np.zeros((*array.shape[:-1], 2 * array.shape[-1]))
    padded[..., ::2] = array
    assert content_digest({"a": padded[..., ::2]}) == digest  # a strided view
    assert content_digest({"a": array.reshape(-1)}) != digest or array.ndim == 1
    index = data.draw(st.tuples(*(st.integers(0, n - 1) for n in array.shape)))
    new = data.draw(st.floats(-1e3, 1e3, allow_nan=False).filter(lambda x: x != array[index]))
    changed = array.copy()
    changed[index] = new
    assert content_digest({"a": changed}) != digest


def test_a_digest_is_of_values_names_and_shapes():
    a = np.arange(6.0).reshape(2, 3)
    digest = content_digest({"a": a, "n": 3})
    assert digest == content_digest({"n": 3, "a": a.copy()})  # the mapping's order is not
    assert len(digest) == 64
    assert int(digest, 16) >= 0
    assert content_digest({"a": a.astype(np.float32), "n": 3}) == digest  # same values
    assert content_digest({"b": a, "n": 3}) != digest
    assert content_digest({"a": a.reshape(3, 2), "n": 3}) != digest
    assert content_digest({"a": a, "n": 4}) != digest
    assert content_digest({"z": np.zeros(2)}) == content_digest({"z": -np.zeros(2)})
    ints = np.arange(6).reshape(2, 3)
    assert content_digest({"f": ints}) == content_digest({"f": np.asfortranarray(ints, np.int32)})
    with pytest.raises(InputError, match="expected an array of floats, ints or bools"):
        content_digest({"s": np.array(["a"])})
    with pytest.raises(InputError, match="expected an array or a JSON value"):
        content_digest({"o": object()})


def test_a_model_digest_sees_every_field_that_results_depend_on(library, tmp_path):
    mug = library["box"]
    digest = model_digest(mug)
    assert model_digest(_library()["box"]) == digest  # built again: the same contents
    # The same arrays, stored in Fortran order, and a model read back from its file: fitting
    # renormalises the unit vectors (their last bit or two change), which the digest
    # tolerates by rounding them to float32.
    v, g = mug.visual, mug.grasps
    assert g is not None
    fortran = dataclasses.replace(
        mug,
        visual=_refit(v, np.asfortranarray(v.positions_), np.asfortranarray(v.directions_)),
        grasps=_refit(g, np.asfortranarray(g.positions_), np.asfortranarray(g.quaternions_)),
    )
    assert fortran.visual.positions_.flags.f_contiguous
    assert model_digest(fortran) == digest
    loaded = io.load_model(io.save_model(tmp_path / "box.npz", mug))
    assert not np.array_equal(loaded.visual.directions_, v.directions_)  # the last bits
    assert model_digest(loaded) == digest
    assert model_digest(dataclasses.replace(mug, metadata={"note": "provenance only"})) == digest
    weights = g.weights_.copy()
    weights[3] *= 1.5
    q = g.quaternions_.copy()
    q[5] = geometry.quaternion_multiply(q[5], geometry.quaternion_from_rotvec([0, 0, 1e-3]))
    changed = {
        "a visual point moved by 1 mm": _moved_point(mug),
        "rotated grasps": _rotated_grasps(mug),
        "one grasp turned by 1 mrad": dataclasses.replace(mug, grasps=_refit(g, g.positions_, q)),
        "one grasp weight": dataclasses.replace(
            mug, grasps=_refit(g, g.positions_, g.quaternions_, weights)
        ),
        "the grasp kernel": dataclasses.replace(
            mug, grasps=PoseDensity(0.006, 0.3).fit(g.positions_, g.quaternions_, g.weights_)
        ),
        "the visual symmetry": dataclasses.replace(
            mug,
            visual=OrientedPointDensity(**{**v.get_params(), "symmetry": "axial"}).fit(
                v.positions_, v.directions_, v.weights_
            ),
        ),
        "failed grasps": dataclasses.replace(mug, failed_grasps=g),
        "no grasps": dataclasses.replace(mug, grasps=None),
        "the name": mug.with_name("box2"),
        "the frame": dataclasses.replace(mug, frame="box_link"),
    }
    digests = {what: model_digest(model) for what, model in changed.items()}
    assert digest not in digests.values()
    assert len(set(digests.values())) == len(digests)
    with pytest.raises(InputError, match="Expected an ObjectModel"):
        model_digest(v)  # type: ignore[arg-type]


# -- rank_parts ------------------------------------------------------------------------------


def test_unchanged_models_resume_to_a_fresh_run(library, fresh, checkpoint):
    (checkpoint / "task-000001.npz").unlink()  # as if the run had stopped before this part
    # The same models, built again: their digests, hence the key, are the same; keep is
    # not in the key (it does not change any part's result).
    again = _library()
    dictionary, report = rank_parts(again, **{**RANK, "keep": 3}, checkpoint=checkpoint)
    assert report.resumed == 2
    assert _ranked(report) == _ranked(fresh[1])
    assert _ranking(dictionary)[:2] == _ranking(fresh[0])
    assert dictionary.params["inputs"] == {f"model {m.name!r}": model_digest(m) for m in library}


@pytest.mark.parametrize(
    ("edit", "name"),
    [(_rotated_grasps, "box"), (_moved_point, "sphere")],
    ids=["grasps rotated by 30 deg", "one visual point moved by 1 mm"],
)
def test_an_edited_model_is_refused_naming_it(library, checkpoint, edit, name):
    before = _files(checkpoint)
    edited = _replaced(library, edit(library[name]))
    with pytest.raises(InputError) as info:
        rank_parts(edited, **RANK, checkpoint=checkpoint)
    message = str(info.value)
    assert "\n" not in message
    assert (
        f"holds results of another run: the contents of input model '{name}' changed since "
        "these results were written; rerun with --restart" in message
    )
    for other in set(library.names) - {name}:
        assert repr(other) not in message
    assert _files(checkpoint) == before  # nothing touched


def test_restart_recomputes_what_a_fresh_run_of_the_new_inputs_computes(library, fresh, checkpoint):
    edited = _replaced(library, _rotated_grasps(library["box"]))
    expected = rank_parts(edited, **RANK)
    assert _ranked(expected[1]) != _ranked(fresh[1])  # the edit changes the results
    dictionary, report = rank_parts(edited, **RANK, checkpoint=checkpoint, restart=True)
    assert report.resumed == 0
    assert _ranked(report) == _ranked(expected[1])
    assert _ranking(dictionary) == _ranking(expected[0])
    again, report = rank_parts(edited, **RANK, checkpoint=checkpoint)
    assert report.resumed == RANK["n_parts"]
    assert _ranking(again) == _ranking(expected[0])


_SETTINGS_CHANGES = {
    "c": ({"c": 3.0}, "setting 'transfer.c' is 5.0 there but 3.0 now"),
    "poses": (
        {"poses": PoseSource.MODES},
        """setting 'transfer.poses' is "sampled" there but "modes" now""",
    ),
    "n_poses": ({"n_poses": 32}, "setting 'transfer.n_poses' is 64 there but 32 now"),
    "bandwidth": (
        {"bandwidth": (0.002, 0.03)},
        "setting 'transfer.bandwidth' is null there but [0.002, 0.03] now",
    ),
    "part_weights": (
        {"part_weights": PartWeights.EQUAL},
        """setting 'transfer.part_weights' is "absolute" there but "equal" now""",
    ),
    "alignment": (
        {"alignment": AlignmentOptions(n_modes=24)},
        "setting 'transfer.alignment.n_modes' is 6 there but 24 now",
    ),
}
_CHANGES = {
    "n_parts": ({"n_parts": 4}, "setting 'n_parts' is 3 there but 4 now"),
    "seed": ({"seed": 5}, "setting 'seed' is 4 there but 5 now"),
    "n_samples": ({"n_samples": 301}, "setting 'n_samples' is 300 there but 301 now"),
    "min_points": ({"min_points": 21}, "setting 'min_points' is 20 there but 21 now"),
    "dedupe": ({"dedupe": 0.5}, "setting 'dedupe' is null there but 0.5 now"),
    **{
        f"settings.{field}": ({"settings": TransferSettings(**change)}, expected)
        for field, (change, expected) in _SETTINGS_CHANGES.items()
    },
}


def test_the_parameter_changes_cover_every_parameter_of_rank_parts():
    not_results = {"library", "keep", "workers", "scheduler", "checkpoint", "progress"}
    not_results |= {"on_part", "restart"}
    parameters = set(inspect.signature(rank_parts).parameters) - not_results
    assert parameters == {name.split(".")[0] for name in _CHANGES}
    assert {f.name for f in dataclasses.fields(TransferSettings)} == set(_SETTINGS_CHANGES)


@pytest.mark.parametrize(("change", "expected"), list(_CHANGES.values()), ids=list(_CHANGES))
def test_every_parameter_change_is_refused_naming_it(library, checkpoint, change, expected):
    with pytest.raises(InputError, match="holds results of another run") as info:
        rank_parts(library, **{**RANK, **change}, checkpoint=checkpoint)
    assert expected in str(info.value)
    assert "--restart" in str(info.value)


def test_other_libraries_are_refused_naming_the_models(library, checkpoint):
    models = list(library)
    with pytest.raises(InputError, match="setting 'library' is") as info:
        rank_parts(ObjectLibrary(models[::-1]), **RANK, checkpoint=checkpoint)
    assert "input model" not in str(info.value)  # the same models, in another order
    with pytest.raises(InputError, match="input model 'sphere' is no longer among the inputs"):
        rank_parts(ObjectLibrary(models[:2]), **RANK, checkpoint=checkpoint)
    renamed = ObjectLibrary([*models[:2], models[2].with_name("ball")])
    with pytest.raises(InputError, match="input model 'ball' is new") as info:
        rank_parts(renamed, **RANK, checkpoint=checkpoint)
    assert "input model 'sphere' is no longer among the inputs" in str(info.value)


def _old_manifest(directory: Path, library: ObjectLibrary, **change) -> None:
    """Rewrite the manifest as the edgeparts before input digests wrote it (version 1)."""
    key = {
        "library": [m.name for m in library],
        "library_points": [m.n_points for m in library],
        "library_grasps": [m.n_grasps for m in library],
        "n_parts": RANK["n_parts"],
        "c": 5.0,
        "transfer": TransferSettings().as_dict(),
        "seed": RANK["seed"],
        "n_samples": RANK["n_samples"],
        "min_points": 20,
        "dedupe": None,
        **change,
    }
    header = {"schema": "edgeparts.result_store", "version": 1, "key": key}
    (directory / "manifest.json").write_text(json.dumps(header), encoding="utf-8")


def test_old_checkpoints_are_refused_until_adopted(library, fresh, checkpoint):
    _old_manifest(checkpoint, library)
    with pytest.raises(InputError) as info:
        rank_parts(library, **RANK, checkpoint=checkpoint)
    message = str(info.value)
    assert "\n" not in message
    assert "was written by an older edgeparts without input digests" in message
    assert "rerun with --restart" in message
    assert "adopt_checkpoint" in message
    # Read-only access still works: a finished run of an older edgeparts can be read.
    assert sorted(ResultStore.open(checkpoint).read_all()) == [0, 1, 2]
    # The caller vouches that the models are unchanged: the next run takes its own key.
    adopt_checkpoint(checkpoint)
    dictionary, report = rank_parts(library, **RANK, checkpoint=checkpoint)
    assert report.resumed == RANK["n_parts"]
    assert _ranking(dictionary) == _ranking(fresh[0])
    manifest = json.loads((checkpoint / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["version"] == 2
    assert manifest["key"]["inputs"] == dictionary.params["inputs"]
    assert manifest["adopted_from"]["library_points"] == [400, 400, 400]
    # Adopted, it is an ordinary checkpoint: edited models are refused again.
    with pytest.raises(InputError, match="contents of input model 'box' changed"):
        rank_parts(
            _replaced(library, _rotated_grasps(library["box"])), **RANK, checkpoint=checkpoint
        )
    with pytest.raises(InputError, match="needs no adoption"):
        adopt_checkpoint(checkpoint)


def test_adoption_still_refuses_other_settings(library, checkpoint, template):
    key = json.loads((template / "manifest.json").read_text(encoding="utf-8"))["key"]
    _old_manifest(checkpoint, library, seed=9)
    with pytest.raises(InputError, match=r"Cannot adopt .*setting 'seed' is 9 there but 4 now"):
        adopt_checkpoint(checkpoint, key)
    adopt_checkpoint(checkpoint)  # marked: the refusal comes with the next run
    with pytest.raises(InputError, match=r"Cannot adopt .*setting 'seed' is 9 there but 4 now"):
        rank_parts(library, **RANK, checkpoint=checkpoint)
    _old_manifest(checkpoint, library)
    adopt_checkpoint(checkpoint, key)  # with the new key: rewritten now
    _, report = rank_parts(library, **RANK, checkpoint=checkpoint)
    assert report.resumed == RANK["n_parts"]
    with pytest.raises(InputError, match=r"no manifest\.json"):
        adopt_checkpoint(checkpoint / "nothing")


# -- ResultStore -----------------------------------------------------------------------------

KEY = {"inputs": {"model 'mug'": "ab" * 32}, "results_version": 1, "seed": 0, "p": {"h": 0.01}}


def test_restart_discards_the_task_files_and_manifest_only(tmp_path):
    store = ResultStore(tmp_path / "run", KEY)
    for i in range(3):
        store.write(i, {"values": np.full(4, float(i))})
    (tmp_path / "run" / "notes.txt").write_text("mine", encoding="utf-8")
    (tmp_path / "run" / ".task-000003.npz.0123456789ab.tmp").write_bytes(b"half a write")
    other = {**KEY, "seed": 1}
    restarted = ResultStore(tmp_path / "run", other, restart=True)
    assert restarted.discarded == 3
    assert restarted.completed() == set()
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["manifest.json", "notes.txt"]
    assert ResultStore(tmp_path / "run", other).key == other
    assert ResultStore(tmp_path / "new", KEY, restart=True).discarded == 0
    # Results without a manifest, and an unreadable manifest, are ours to discard too.
    store = ResultStore(tmp_path / "bare", KEY)
    store.write(0, {"values": np.zeros(1)})
    (tmp_path / "bare" / "manifest.json").write_text("{", encoding="utf-8")
    assert ResultStore(tmp_path / "bare", KEY, restart=True).discarded == 1
    # A manifest.json that is not an edgeparts one is never deleted.
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "manifest.json").write_text('{"name": "a web app"}', encoding="utf-8")
    with pytest.raises(InputError, match="not an edgeparts result store manifest; not deleting"):
        ResultStore(foreign, KEY, restart=True)
    assert (foreign / "manifest.json").read_text(encoding="utf-8") == '{"name": "a web app"}'


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (
            {"inputs": {"model 'mug'": "cd" * 32}},
            "the contents of input model 'mug' changed since these results were written",
        ),
        ({"inputs": {}}, "input model 'mug' is no longer among the inputs"),
        (
            {"inputs": {**KEY["inputs"], "mesh 'cup'": "ef" * 32}},
            "input mesh 'cup' is new",
        ),
        (
            {"results_version": 2},
            "they are results of version 1 and this edgeparts computes version 2 of them",
        ),
        ({"p": {"h": 0.02}}, "setting 'p.h' is 0.01 there but 0.02 now"),
        ({"p": {"h": 0.01, "k": 3}}, "setting 'p.k' is <missing> there but 3 now"),
        (
            {"a": 1, "b": 2, "c": 3, "d": 4, "e": 5},
            "setting 'a' is <missing> there but 1 now; setting 'b' is <missing> there but 2 "
            "now; setting 'c' is <missing> there but 3 now; and 2 more differences",
        ),
    ],
)
def test_a_refusal_says_what_changed_in_plain_words(tmp_path, change, expected):
    ResultStore(tmp_path / "run", KEY)
    with pytest.raises(InputError) as info:
        ResultStore(tmp_path / "run", {**KEY, **change})
    message = str(info.value)
    assert "\n" not in message
    assert f"run holds results of another run: {expected}" in message
    assert message.endswith(
        "; rerun with --restart (restart=True in Python) to discard them and start over, or "
        "pass a new directory."
    )


def test_malformed_keys_are_refused(tmp_path):
    with pytest.raises(InputError, match="'inputs' as a dict of input names to content digests"):
        ResultStore(tmp_path / "a", {"inputs": ["ab"]})
    with pytest.raises(InputError, match="'results_version' as an int >= 1"):
        ResultStore(tmp_path / "b", {"results_version": 0})
    with pytest.raises(InputError, match="restart as a bool"):
        ResultStore(tmp_path / "c", KEY, restart="yes")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"no manifest\.json"):
        ResultStore.open(tmp_path / "d")


# -- simulation and the experiment -----------------------------------------------------------


@pytest.fixture(scope="module")
def small_mug():
    from edgeparts.sim import objects

    mesh = objects.mug(segments=12, tube_segments=6)
    from edgeparts.sim.simulate import planner_points

    return mesh, planner_points(mesh, np.random.default_rng(0), n=2000)


def test_simulate_grasps_refuses_a_changed_mesh_and_restarts(small_mug, tmp_path):
    from edgeparts.sim.objects import Mesh
    from edgeparts.sim.simulate import SimSettings, execute_poses, simulate_grasps

    mesh, cloud = small_mug
    run = {"seed": 3, "batch": 10, "progress": None}
    ck = tmp_path / "grasps"
    first = simulate_grasps(mesh, *cloud, 20, **run, checkpoint=ck)
    scaled = Mesh(mesh.name, mesh.vertices * 1.01, mesh.faces)
    with pytest.raises(InputError) as info:
        simulate_grasps(scaled, *cloud, 20, **run, checkpoint=ck)
    message = str(info.value)
    assert "the contents of input mesh 'mug' changed since these results were written" in message
    assert "planner points" not in message
    assert "--restart" in message
    moved = cloud[0].copy()
    moved[7, 2] += 1e-3
    with pytest.raises(InputError, match="the contents of input planner points changed"):
        simulate_grasps(mesh, moved, cloud[1], 20, **run, checkpoint=ck)
    with pytest.raises(InputError, match=r"setting 'settings\.mu' is 0\.3 there but 0\.5 now"):
        simulate_grasps(mesh, *cloud, 20, **run, checkpoint=ck, settings=SimSettings(mu=0.5))
    resumed = simulate_grasps(mesh, *cloud, 20, **run, checkpoint=ck)
    np.testing.assert_array_equal(resumed.reached, first.reached)
    restarted = simulate_grasps(scaled, *cloud, 20, **run, checkpoint=ck, restart=True)
    expected = simulate_grasps(scaled, *cloud, 20, **run)
    for name, array in expected.arrays().items():
        np.testing.assert_array_equal(restarted.arrays()[name], array)
    assert not np.array_equal(expected.reached, first.reached)
    # Executing given poses: the poses are an input too.
    poses = first.requested[:6]
    ex = tmp_path / "executed"
    execute_poses(mesh, poses, batch=3, checkpoint=ex, progress=None)
    turned = poses.copy()
    turned[0, :3, 3] += 1e-3
    with pytest.raises(InputError, match="the contents of input poses changed"):
        execute_poses(mesh, turned, batch=3, checkpoint=ex, progress=None)
    with pytest.raises(InputError, match="the contents of input mesh 'mug' changed"):
        execute_poses(scaled, poses, batch=3, checkpoint=ex, progress=None)


class _StopError(Exception):
    """Raised by the experiment's log after its first training model: a cut-short run."""


def _stop_after_first_model(line: str) -> None:
    raise _StopError(line)


def test_the_experiment_refuses_checkpoints_of_other_meshes_and_restarts(tmp_path):
    from edgeparts.sim.experiment import PAPER, ExperimentConfig, run_paper_sim
    from edgeparts.sim.simulate import SimSettings, load_batches

    def config(**change):
        small = {
            "objects": ("goblet", "mug", "wine_glass"),
            "configs": (PAPER,),
            "n_grasps": 40,
            "n_parts": 2,
            "n_eval": 20,
            "ks": (1,),
            "bc_samples": 200,
            "n_points": 200,
            "segments": 12,
        }
        return ExperimentConfig(**{**small, **change})

    def cut_short(cfg, out, **kwargs):
        with pytest.raises(_StopError, match="goblet"):
            run_paper_sim(cfg, out, log=_stop_after_first_model, **kwargs)

    out = tmp_path / "run"
    cut_short(config(), out)
    folder = out / "checkpoints" / "grasps-goblet"
    with pytest.raises(InputError) as info:
        run_paper_sim(config(segments=14), out, log=None)
    assert "grasps-goblet holds results of another run" in str(info.value)
    assert "the contents of input mesh 'goblet' changed" in str(info.value)
    with pytest.raises(InputError, match=r"setting 'settings\.mu' is 0\.3 there but 0\.4 now"):
        run_paper_sim(config(sim=SimSettings(mu=0.4)), out, log=None)
    with pytest.raises(InputError, match="setting 'n_grasps' is 40 there but 50 now"):
        run_paper_sim(config(n_grasps=50), out, log=None)
    cut_short(config(segments=14), out, restart=True)
    cut_short(config(segments=14), out)  # resumes: the checkpoint is of the new meshes now
    reference = tmp_path / "reference"
    cut_short(config(segments=14), reference)
    got, expected = (
        load_batches(folder, 0.05),
        load_batches(reference / folder.relative_to(out), 0.05),
    )
    for name, array in expected.arrays().items():
        np.testing.assert_array_equal(got.arrays()[name], array)


# -- the commands ----------------------------------------------------------------------------

LEARN = ["--parts", "3", "--keep", "2", "--samples", "300", "--seed", "4"]


def test_learn_refuses_an_edited_model_in_one_line_and_restarts(library, tmp_path, capsys):
    paths = [io.save_model(tmp_path / f"{m.name}.npz", m) for m in library]
    out = tmp_path / "parts.npz"
    argv = ["learn", *map(str, paths), "-o", str(out), *LEARN, "--quiet"]
    assert main(argv) == 0
    written = out.read_bytes()
    io.save_model(paths[1], _rotated_grasps(library["box"]))  # edit one model file
    capsys.readouterr()
    again = [*argv, "--force"]  # replacing the dictionary is allowed; stale parts are not
    assert main(again) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("edgeparts learn: error: ")
    assert "the contents of input model 'box' changed since these results were written" in lines[0]
    assert "--restart" in lines[0]
    assert out.read_bytes() == written  # no output from a refused run
    assert main([*again, "--restart"]) == 0
    assert "--restart: discarding 3 finished parts in" in capsys.readouterr().err
    fresh_out = tmp_path / "fresh.npz"
    assert main(["learn", *map(str, paths), "-o", str(fresh_out), *LEARN, "--quiet"]) == 0
    assert _ranking(io.load_dictionary(out)) == _ranking(io.load_dictionary(fresh_out))
    assert main([a for a in again if a != "--quiet"]) == 0  # a rerun resumes the restart
    captured = capsys.readouterr()
    assert "resumed 3 finished parts" in captured.out + captured.err


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_simulate_refuses_a_changed_mesh_file_in_one_line_and_restarts(small_mug, tmp_path, capsys):
    mesh, _ = small_mug
    obj = _write_obj(tmp_path / "cup.obj", mesh.vertices, mesh.faces)
    out = tmp_path / "cup.npz"
    argv = ["simulate", "grasps", str(obj), "--grasps", "30", "--mu", "1.0", "--points", "100"]
    argv += ["--quiet", "-o", str(out)]
    assert main(argv) == 0
    _write_obj(obj, mesh.vertices * 1.01, mesh.faces)
    capsys.readouterr()
    assert main([*argv, "--force"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert "the contents of input mesh 'cup' changed" in lines[0]
    assert "--restart" in lines[0]
    assert main([*argv, "--force", "--restart"]) == 0
    assert "--restart: discarding 1 finished batches" in capsys.readouterr().err
    fresh_out = tmp_path / "fresh.npz"
    assert main([*argv[:-1], str(fresh_out)]) == 0
    got, expected = io.load_model(out), io.load_model(fresh_out)
    assert got.grasps is not None
    assert expected.grasps is not None
    np.testing.assert_array_equal(got.grasps.positions_, expected.grasps.positions_)


def test_the_experiment_commands_take_restart():
    parser = build_parser()
    for sub in ("paper-sim", "select"):
        assert parser.parse_args(["experiment", sub, "--restart"]).restart is True
        assert parser.parse_args(["experiment", sub]).restart is False
    assert parser.parse_args(["learn", "m.npz", "-o", "p.npz", "--restart"]).restart is True
    assert parser.parse_args(["simulate", "grasps", "mug", "-o", "m.npz"]).restart is False
