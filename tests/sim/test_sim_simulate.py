"""Tests of edgeparts.sim.simulate, edgeparts.sim.experiment (its folder's layout,
edgeparts.sim.run_layout, and a finished run read back, edgeparts.sim.finished_run) and
their commands."""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest
from repo_paths import ROOT
from rrd_reading import cells, read_rrd

from edgeparts import io
from edgeparts.errors import EdgepartsError, InputError
from edgeparts.pipelines.cli import main
from edgeparts.sim import objects
from edgeparts.sim.experiment import PAPER, ExperimentConfig, dynamic_check, run_paper_sim
from edgeparts.sim.finished_run import fold_candidates, record_paper_sim
from edgeparts.sim.grasping import GraspStatus
from edgeparts.sim.run_layout import RunLayout
from edgeparts.sim.simulate import (
    SimSettings,
    build_model,
    execute_poses,
    mass_centre,
    simulate_grasps,
)

pytestmark = pytest.mark.usefixtures("rerun_home")


@pytest.fixture(scope="module")
def batch(mug, cloud):
    return simulate_grasps(mug, *cloud, 120, seed=3, batch=30, progress=None)


def test_settings_are_validated_and_recorded():
    assert SimSettings().as_dict()["mu"] == 0.3
    with pytest.raises(InputError, match="mu"):
        SimSettings(mu=-1.0)
    with pytest.raises(InputError, match="backoff"):
        SimSettings(backoff=float("nan"))
    with pytest.raises(InputError, match="spread"):
        SimSettings(spread=4.0)


def test_simulated_grasps_have_shapes_and_plausible_outcomes(batch):
    assert len(batch) == 120
    assert batch.requested.shape == batch.reached.shape == (120, 4, 4)
    assert set(batch.statuses) <= set(GraspStatus)
    ok = batch.status == list(GraspStatus).index(GraspStatus.OK)
    assert ok.mean() > 0.8  # the planner's starts are rarely in collision
    assert np.all(batch.epsilon[~ok] == 0)
    assert np.all(batch.epsilon >= 0)
    # NOTES.md: ~12.8% of random surface-normal grasps on a mug succeed at mu = 0.3.
    assert 0.03 < batch.success.mean() < 0.4
    # The hand closed on the approach line of the requested pose: same axis, moved along z.
    z = batch.requested[ok][:, :3, 2]
    np.testing.assert_allclose(batch.reached[ok][:, :3, :3], batch.requested[ok][:, :3, :3])
    moved = batch.reached[ok][:, :3, 3] - batch.requested[ok][:, :3, 3]
    np.testing.assert_allclose(np.cross(moved, z), 0.0, atol=1e-9)


def test_results_do_not_depend_on_workers_and_resume(mug, cloud, batch, tmp_path):
    other = simulate_grasps(mug, *cloud, 120, seed=3, batch=30, workers=2, progress=None)
    np.testing.assert_array_equal(other.epsilon, batch.epsilon)
    np.testing.assert_array_equal(other.reached, batch.reached)
    ck = tmp_path / "ck"
    first = simulate_grasps(mug, *cloud, 120, seed=3, batch=30, checkpoint=ck, progress=None)
    (ck / "task-000002.npz").unlink()  # as if the run had stopped before this batch
    resumed = simulate_grasps(mug, *cloud, 120, seed=3, batch=30, checkpoint=ck, progress=None)
    np.testing.assert_array_equal(resumed.epsilon, first.epsilon)
    np.testing.assert_array_equal(first.epsilon, batch.epsilon)
    with pytest.raises(InputError, match="another run"):
        simulate_grasps(mug, *cloud, 120, seed=4, batch=30, checkpoint=ck, progress=None)
    with pytest.raises(InputError, match="number of grasps"):
        simulate_grasps(mug, *cloud, 0, seed=3, progress=None)


def test_successful_grasps_replay_and_make_the_model(mug, cloud, batch):
    # Executing the reached poses of the successes again (backed off, approached) succeeds.
    again = execute_poses(mug, batch.reached[batch.success], progress=None)
    assert again.success.mean() > 0.85
    model = build_model(mug, *cloud, batch, np.random.default_rng(1), n_points=500)
    assert model.n_points == 500
    assert model.n_grasps == batch.success.sum()
    executed = batch.status == list(GraspStatus).index(GraspStatus.OK)
    assert model.n_failed_grasps == (executed & ~batch.success).sum()
    assert model.metadata["grasps_tried"] == 120
    np.testing.assert_allclose(model.grasps.positions_, batch.reached[batch.success][:, :3, 3])
    strict = type(batch)(**batch.arrays(), threshold=10.0)
    with pytest.raises(InputError, match="None of the 120"):
        build_model(mug, *cloud, strict, np.random.default_rng(1))
    with pytest.raises(InputError, match="shape"):
        execute_poses(mug, np.eye(4))


def test_open_meshes_take_torques_about_their_surface_centroid():
    mesh = objects.pybullet_mug()
    with pytest.warns(UserWarning, match="not watertight"):
        centre = mass_centre(mesh)
    assert np.all(np.isfinite(centre))
    closed = objects.mug(segments=24)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(mass_centre(closed), closed.centre_of_mass())


def test_simulate_command_writes_a_model(tmp_path, capsys):
    out = tmp_path / "mug.npz"
    argv = ["simulate", "grasps", "mug", "--grasps", "60", "--points", "300", "-o", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "successes:" in printed
    assert "mu=0.3" in printed
    model = io.load_model(out)
    assert model.name == "mug"
    assert model.n_points == 300
    assert main(["simulate", "grasps", "spoon", "-o", str(out)]) == 2
    assert "Unknown object 'spoon'" in capsys.readouterr().err
    assert main(["simulate", "grasps", str(tmp_path / "x.obj"), "-o", str(out)]) == 2
    assert "no such mesh file" in capsys.readouterr().err
    assert main(["simulate", "grasps", "mug", "--mu", "-2", "-o", str(out)]) == 2
    assert "mu" in capsys.readouterr().err


def test_experiment_config_is_validated():
    with pytest.raises(InputError, match="three distinct objects"):
        ExperimentConfig(objects=("mug", "goblet"))
    with pytest.raises(InputError, match="three distinct objects"):
        ExperimentConfig(objects=("mug", "goblet", "spoon"))
    with pytest.raises(InputError, match="n_eval"):
        ExperimentConfig(n_eval=0)
    with pytest.raises(InputError, match="dictionary sizes"):
        ExperimentConfig(ks=(0,))
    with pytest.raises(InputError, match="n_reference"):
        ExperimentConfig(n_reference=0)


def test_the_reference_column_defaults_to_at_most_1000_grasps():
    assert ExperimentConfig().n_reference == 1000
    assert ExperimentConfig(n_eval=300).n_reference == 300
    assert ExperimentConfig(n_eval=300, n_reference=50).as_dict()["n_reference"] == 50


def test_a_small_leave_one_out_run_writes_every_output_and_reproduces(tmp_path):
    config = ExperimentConfig(
        objects=("goblet", "mug", "wine_glass"),
        configs=(PAPER,),
        n_grasps=400,
        n_parts=3,
        n_eval=60,
        n_reference=40,
        ks=(1, 2),
        bc_samples=300,
        n_points=400,
        segments=16,
    )
    out = tmp_path / "run"
    result = run_paper_sim(config, out, workers=1, log=None)
    for name in ("table1_paper", "table1_paper_k2", "table2", "table3"):
        assert (out / f"{name}.md").is_file()
        assert (out / f"{name}.csv").is_file()
    assert (out / "table3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(out / "table2.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["label"] for r in rows] == list(config.objects)
    for r in rows:
        assert int(r["total"]) == 400
    with open(out / "table3.csv", newline="") as f:
        table3 = list(csv.DictReader(f))
    assert [r["object"] for r in table3] == list(config.objects)
    for r in table3:
        assert r["config"] == "paper"
        assert int(r["seed"]) == config.seed
        assert int(r["planner_n"]) == 400
        assert int(r["transfer_n"]) == 60
        ratio = (int(r["transfer_successes"]) / 60) / (int(r["planner_successes"]) / 400)
        assert float(r["ratio"]) == pytest.approx(ratio, rel=1e-4)  # 6 decimals in the CSV
        assert float(r["ratio_low"]) <= float(r["ratio"]) <= float(r["ratio_high"])
    with open(out / "parts_paper.csv", newline="") as f:
        parts = list(csv.DictReader(f))
    assert [(r["held_out"], r["rank"]) for r in parts] == [
        (name, str(rank)) for name in config.objects for rank in (1, 2)
    ]
    assert all(r["source"] != r["held_out"] for r in parts)
    stored = json.loads((out / "experiment.json").read_text())
    assert list(stored["folds"]) == ["paper"]
    for fold in stored["folds"]["paper"]:
        mine = [r for r in parts if r["held_out"] == fold["held_out"]]
        assert [int(r["grasps"]) for r in mine] == fold["k2"]["grasps_by_part"]
        assert [int(r["successes"]) for r in mine] == fold["k2"]["successes_by_part"]
    assert "| held out | rank |" in (out / "parts_paper.md").read_text()
    assert stored["config"]["n_grasps"] == 400
    assert {n: r["total"] for n, r in stored["own"].items()} == dict.fromkeys(config.objects, 40)
    assert stored["quality"]["mu"] == 0.3
    assert len(stored["folds"]["paper"]) == 3
    for fold in stored["folds"]["paper"]:
        assert fold["held_out"] not in {p["source"] for p in fold["parts"]}
        assert fold["k1"]["total"] == 60
        assert sum(fold["k2"]["grasps_by_part"]) == 60
    for name in config.objects:
        assert io.load_model(out / "models" / f"{name}.npz").n_grasps > 0
        assert io.load_dictionary(out / "dictionaries" / "paper" / f"{name}.npz").k == 2
    # Its recording: every fold's best part at the modes of its alignment (experiment.json).
    rrd = record_paper_sim(config, out, tmp_path / "run.rrd")
    rows = read_rrd(rrd)
    for fold in stored["folds"]["paper"]:
        modes = np.array(fold["k1"]["alignments"][0])
        assert modes.shape[1:] == (4, 4)
        part = io.load_dictionary(out / "dictionaries" / "paper" / f"{fold['held_out']}.npz")[
            0
        ].part
        base = f"/world/folds/{fold['held_out']}/aligned"
        (points,) = cells(rows, f"{base}/mode_0", "Points3D:positions")
        moved = part.visual.positions_ @ modes[0, :3, :3].T + modes[0, :3, 3]
        np.testing.assert_allclose(np.array(points), moved, atol=1e-6)
        assert f"{base}/mode_{len(modes) - 1}" in {e for e, _, _, _ in rows}
    # The dynamic oracle on the finished run: held counts within the replayed totals.
    dynamic = dynamic_check(config, out, n=6)
    assert set(dynamic) == set(config.objects)
    for entry in dynamic.values():
        assert 0 <= entry["held"]["transfer"] <= entry["total"]["transfer"] <= 6
        assert 0 <= entry["agreement"] <= 1
    assert "transfer held" in (out / "table_dynamic.md").read_text()
    # Rerunning resumes from the checkpoints and reproduces every number.
    again = run_paper_sim(config, out, workers=1, log=None)
    for key in ("table1", "table2", "table3", "folds", "seeds"):
        assert again[key] == result[key]


def test_commands_reject_bad_input_with_one_line(tmp_path, capsys):
    corrupt = tmp_path / "broken.obj"
    corrupt.write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    assert main(["simulate", "grasps", str(corrupt), "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "broken.obj" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.npz").exists()
    argv = ["experiment", "paper-sim", "-o", str(tmp_path / "x"), "--objects", "mug", "spoon"]
    assert main(argv) == 2
    assert "three distinct objects" in capsys.readouterr().err
    assert main(["experiment", "paper-sim", "-o", str(tmp_path / "y"), "--parts", "0"]) == 2
    assert "--parts >= 1" in capsys.readouterr().err
    argv = ["experiment", "paper-sim", "-o", str(tmp_path / "z"), "--reference-grasps", "-1"]
    assert main(argv) == 2
    assert "--reference-grasps >= 1" in capsys.readouterr().err
    assert not (tmp_path / "z").exists()
    assert not (tmp_path / "x").exists()
    assert not (tmp_path / "y").exists()


def test_nested_selection_never_touches_the_held_out_object(tmp_path, monkeypatch):
    from edgeparts.sim import selection
    from edgeparts.sim.experiment import CONFIGS

    config = ExperimentConfig(
        objects=("goblet", "mug", "teapot", "wine_glass"),
        n_grasps=200,
        n_points=300,
        segments=12,
    )
    candidates = {n: CONFIGS[n] for n in ("paper", "modes-upright-sharp")}
    scale = selection.InnerScale(n_parts=2, n_eval=12, bc_samples=200)
    executed: list[tuple[str, str]] = []
    real = selection.execute_poses

    def spy(mesh, poses, **kwargs):
        executed.append((mesh.name, str(kwargs["checkpoint"].name)))
        return real(mesh, poses, **kwargs)

    monkeypatch.setattr(selection, "execute_poses", spy)
    out = tmp_path / "run"
    result = selection.select_settings(config, out, candidates=candidates, scale=scale, log=None)
    assert set(result["folds"]) == set(config.objects)
    for held, fold in result["folds"].items():
        assert fold["chosen"] in candidates
        for row in fold["candidates"].values():
            assert set(row["inner"]) == set(config.objects) - {held}
            for t, inner in row["inner"].items():
                assert inner["total"] == 12
                assert inner["part"]["source"] not in (held, t)  # ranked on the other two
            mean = np.mean([v["log_ratio"] for v in row["inner"].values()])
            assert row["score"] == pytest.approx(mean)
        best = max(fold["candidates"].values(), key=lambda r: r["score"])["score"]
        assert fold["candidates"][fold["chosen"]]["score"] == best
    # every executed batch ran on a training object of its fold
    for mesh, folder in executed:
        held, target = folder.split("-")[:2]
        assert mesh == target != held
    assert len(executed) == 4 * 3 * 2
    assert "| candidate |" in (out / "selection.md").read_text()
    # resumable: a rerun executes nothing new and reproduces the choice
    again = selection.select_settings(config, out, candidates=candidates, scale=scale, log=None)
    assert again == result
    chosen = selection.selected_config(out / "selection.json")
    assert chosen.name == "default"
    for held, fold in result["folds"].items():
        tc = chosen.for_fold(held)
        assert tc.name == "default"
        assert tc.settings == candidates[fold["chosen"]].settings
        assert tc.sample_bandwidth == candidates[fold["chosen"]].sample_bandwidth
    back = type(chosen).from_dict(json.loads(json.dumps(chosen.as_dict())))
    assert back == chosen


def test_the_default_configuration_is_the_selection_per_fold():
    from edgeparts.sim.experiment import CANDIDATES, DEFAULT, SELECTED, TransferConfig

    for fold, name in SELECTED.items():
        tc = DEFAULT.for_fold(fold)
        assert tc.name == "default"
        assert tc.settings == CANDIDATES[name].settings
        assert tc.sample_bandwidth == CANDIDATES[name].sample_bandwidth
    other = DEFAULT.for_fold("pan")  # not a fold of the selection: the fallback
    assert (other.settings, other.sample_bandwidth) == (DEFAULT.settings, DEFAULT.sample_bandwidth)
    assert TransferConfig.from_dict(json.loads(json.dumps(DEFAULT.as_dict()))) == DEFAULT
    with pytest.raises(InputError, match="per_fold"):
        TransferConfig("x", per_fold=(("mug", "modes"),))


def _benchmark(name):
    import importlib.util

    path = ROOT / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def mixed_run(tmp_path_factory):
    """A finished run whose main configuration differs per fold (the mug's is its own)."""
    from edgeparts.sim.experiment import CANDIDATES, TransferConfig

    fallback = CANDIDATES["paper"]
    per_fold = TransferConfig(
        "mixed",
        fallback.settings,
        fallback.sample_bandwidth,
        per_fold=(("mug", CANDIDATES["modes-level-sharp"]),),
    )
    config = ExperimentConfig(
        objects=("goblet", "mug", "wine_glass"),
        configs=(per_fold,),
        n_grasps=300,
        n_parts=2,
        n_eval=10,
        n_reference=5,
        ks=(1,),
        bc_samples=200,
        n_points=300,
        segments=12,
    )
    out = tmp_path_factory.mktemp("mixed") / "run"
    run_paper_sim(config, out, workers=1, log=None)
    return config, out


def test_the_run_layout_names_what_the_experiment_writes(mixed_run):
    config, out = mixed_run
    layout = RunLayout(str(out))
    assert layout.root == out
    assert layout.experiment_json == out / "experiment.json"
    assert layout.experiment_json.is_file()
    for name in config.objects:
        assert layout.model(name) == out / "models" / f"{name}.npz"
        assert layout.model(name).is_file()
        assert layout.dictionary("mixed", name).is_file()
        assert layout.grasps_checkpoint(name).is_dir()
        assert layout.parts_checkpoint("mixed", name).is_dir()
        assert layout.transfer_checkpoint("mixed", 1, name).is_dir()
        assert layout.own_checkpoint("mixed", name).is_dir()
    assert layout.transfer_checkpoint("x", 3, "mug") == out / "checkpoints/x/transfer-k3-mug"
    assert layout.selection == out / "checkpoints" / "selection"
    written = {p.relative_to(out).parts[:2] for p in out.rglob("*") if p.is_dir()}
    assert {p[0] for p in written} == {"models", "dictionaries", "checkpoints"}


def test_fold_candidates_reads_each_folds_ranking_back_in_its_own_configuration(mixed_run):
    from edgeparts.sim.experiment import CANDIDATES

    config, out = mixed_run
    stored = json.loads((out / "experiment.json").read_text())
    for held_out, settings in (
        ("mug", CANDIDATES["modes-level-sharp"].settings),
        ("goblet", CANDIDATES["paper"].settings),
    ):
        fold = fold_candidates(out, held_out)
        assert fold.held_out == held_out
        assert fold.transfer.name == "mixed"
        assert fold.transfer.settings == settings
        assert fold.transfer.per_fold == ()
        assert fold.training == tuple(o for o in config.objects if o != held_out)
        assert set(fold.models) == set(config.objects)
        assert fold.config.as_dict() == config.as_dict()
        assert fold.computed == 0  # every candidate read back from the checkpoint
        assert len(fold.candidates) == config.n_parts
        assert all(rp.part.source in fold.training for rp in fold.candidates)
        generalities = [rp.generality for rp in fold.candidates]
        assert generalities == sorted(generalities, reverse=True)
        # The run's own record of the fold: the same best part, and its dictionary file.
        (entry,) = [f for f in stored["folds"]["mixed"] if f["held_out"] == held_out]
        assert fold.candidates[0].generality == pytest.approx(entry["parts"][0]["generality"])
        assert fold.candidates[0].part.source == entry["parts"][0]["source"]
        best = fold.dictionary()[0]
        assert best.generality == pytest.approx(fold.candidates[0].generality)
        np.testing.assert_allclose(best.part.centre, fold.candidates[0].part.centre)
    light = fold_candidates(out, "mug", "mixed", rank=False)
    assert light.ranking is None
    assert light.computed == 0
    with pytest.raises(EdgepartsError, match="rank=False"):
        light.candidates  # noqa: B018


@pytest.mark.parametrize(
    ("held_out", "config", "match"),
    [
        ("mug", "paper", r"one of the run's configurations in .* \(mixed\), got 'paper'"),
        ("teapot", None, r"held_out to be one of the run's objects in .* got 'teapot'"),
    ],
)  # fmt: skip
def test_fold_candidates_errors_name_the_input_and_what_the_run_holds(
    mixed_run, held_out, config, match
):
    with pytest.raises(InputError, match=match) as info:
        fold_candidates(mixed_run[1], held_out, config)
    assert "\n" not in str(info.value)


def test_fold_candidates_of_a_folder_without_a_run_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"no experiment\.json"):
        fold_candidates(tmp_path, "mug")


# Two candidates and two grasps each: correlations of constant columns are undefined (nan).
@pytest.mark.filterwarnings("ignore:An input array is constant")
@pytest.mark.filterwarnings("ignore:Mean of empty slice")
@pytest.mark.filterwarnings("ignore:invalid value encountered in scalar divide")
def test_the_diagnostic_benchmarks_use_each_folds_own_configuration(mixed_run, tmp_path, capsys):
    """part_oracle and transfer_decomposition on a run whose main configuration differs
    per fold: each fold's candidates are read back from the fold's own checkpoint (a
    ranking with other settings would be refused by the checkpoint's key)."""
    _, out = mixed_run
    oracle = _benchmark("part_oracle")
    table = tmp_path / "oracle.csv"
    argv = [str(out), "--held-out", "mug", "--grasps", "4", "--csv", str(table)]
    assert oracle.main(argv) == 0
    printed = capsys.readouterr().out
    assert "missing from the checkpoint" not in printed
    with open(table, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["rank"]) for r in rows] == [1, 2]
    assert all(r["source"] != "mug" and 0 <= int(r["success"]) <= 4 for r in rows)
    decomposition = _benchmark("transfer_decomposition")
    stages = tmp_path / "stages.csv"
    argv = [str(out), "--held-out", "mug", "--grasps", "3", "--radii", "30", "--csv", str(stages)]
    assert decomposition.main(argv) == 0
    with open(stages, newline="") as f:
        rows = list(csv.DictReader(f))
    # the chosen part and one 30 mm bowl of each training object, four stages each
    assert len(rows) == 3 * 4
    assert {r["held_out"] for r in rows} == {"mug"}
    assert all(0 <= int(r["successes"]) <= int(r["n"]) == 3 for r in rows)
    # executed_generality (with part_oracle's CSV), then success_estimator on its rows.
    generality = _benchmark("executed_generality")
    executed = tmp_path / "executed.csv"
    argv = [str(out), "--held-out", "mug", "--grasps", "2", "--csv", str(executed)]
    assert generality.main([*argv, "--oracle", str(table)]) in (0, 1)
    with open(executed, newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows
    assert all(r["target"] in ("goblet", "wine_glass") and r["source"] != "mug" for r in rows)
    estimator = _benchmark("success_estimator")
    scores = tmp_path / "scores.csv"
    argv = [str(out), "--held-out", "mug", "--rows", str(executed), "--grasps", "2"]
    assert estimator.main([*argv, "--csv", str(scores)]) in (0, 1)
    assert scores.is_file()
