"""Conventions every ``edgeparts`` command follows (edgeparts.pipelines.commands.common).

Bad arguments are refused before any work with one line on stderr and exit code 2, leaving
nothing behind; existing outputs need --force; runtime failures exit with 1; --json prints
one JSON object; a closed stdout ends the command quietly; progress reaches logs.
"""

from __future__ import annotations

import contextlib
import hashlib
import io as stdio
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from repo_paths import ROOT

from edgeparts import io
from edgeparts.datasets import testbed
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.pipelines.cli import COMMANDS, main
from edgeparts.pipelines.commands import common

PAN_BAG = ROOT / "sample_data" / "pan.bag"
LEARN = ["--parts", "3", "--keep", "2", "--samples", "200", "--seed", "1"]


def _run(argv: list[str]) -> int:
    """``main(argv)``'s exit code, argparse's SystemExit included."""
    try:
        return main(argv)
    except SystemExit as exit_info:
        return int(exit_info.code or 0)


def _quietly(argv: list[str]) -> tuple[int, str]:
    """Run ``main`` with stdout and stderr captured; (exit code, stdout)."""
    out, err = stdio.StringIO(), stdio.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = _run(argv)
    assert code == 0, err.getvalue()
    return code, out.getvalue()


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """Small real inputs of every kind, and files of the wrong kind, in one folder."""
    folder = tmp_path_factory.mktemp("inputs")
    library = testbed.handle_library(
        ("cylinder", "box", "sphere"), rng=np.random.default_rng(0), n_points=300, n_grasps=40
    )
    for model in library:
        io.save_model(folder / f"{model.name}.npz", model)
    models = [str(folder / f"{m.name}.npz") for m in library]
    _quietly(["learn", *models, "-o", str(folder / "parts.npz"), *LEARN])
    _quietly(
        [
            "transfer",
            "--dictionary",
            str(folder / "parts.npz"),
            "--object",
            models[2],
            "-o",
            str(folder / "grasps.npz"),
            "--samples",
            "10",
        ]
    )
    visual = library["box"].visual
    assert isinstance(visual, OrientedPointDensity)
    io.save_density(folder / "density.npz", visual)
    (folder / "text.npz").write_text("this is not a zip archive\n")
    (folder / "empty.npz").write_bytes(b"")
    whole = (folder / "box.npz").read_bytes()
    (folder / "truncated.npz").write_bytes(whole[: len(whole) // 2])
    (folder / "text.bag").write_text("not a bag\n")
    (folder / "empty.bag").write_bytes(b"")
    (folder / "plain").mkdir()
    (folder / "notes.txt").write_text("x\n")
    return folder


def _snapshot(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` with a digest of its contents ("dir" for folders)."""
    return {
        str(p.relative_to(folder)): "dir"
        if p.is_dir()
        else hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
    }


# (case id, argv with {b} = the inputs folder and {t} = this case's empty folder, files to
#  create in {t} first (name, "file" or "dir"), exit code, text the one stderr line holds)
M = "{b}/cylinder.npz {b}/box.npz {b}/sphere.npz"
SIM = "simulate grasps mug --grasps 5 --points 50 -o {t}/m.npz"
LRN = f"learn {M} -o {{t}}/d.npz --parts 3 --keep 2"
TRF = "transfer --dictionary {b}/parts.npz --object {b}/box.npz -o {t}/g.npz"
ING = "ingest " + str(PAN_BAG) + " -o {t}/m.npz"
EDG = "edges {t}/l.png {t}/r.png --left-info {t}/l.yaml --right-info {t}/r.yaml -o {t}/e.ply"
EDG_IN = (("l.png", "file"), ("r.png", "file"), ("l.yaml", "file"), ("r.yaml", "file"))
STE = "calibrate stereo --left {t}/left_*.png --right {t}/right_*.png --board 9x6 --square 0.03"
STE_IN = (("left_0.png", "file"), ("right_0.png", "file"))
PS = "experiment paper-sim -o {t}/ps"
RR = "experiment real-robot --pan {b}/box.npz --knife {b}/sphere.npz -o {t}/rr"
CASES = [
    # simulate
    ("simulate seed", SIM + " --seed -1", (), 2, "Expected --seed >= 0, got -1"),
    ("simulate workers", SIM + " --workers 0", (), 2, "Expected --workers >= 1, got 0"),
    ("simulate grasps", SIM + " --grasps 0", (), 2, "Expected --grasps >= 1, got 0"),
    ("simulate points", SIM + " --points -3", (), 2, "Expected --points >= 1"),
    ("simulate mu nan", SIM + " --mu nan", (), 2, "--mu to be a finite number > 0"),
    ("simulate mu negative", SIM + " --mu -2", (), 2, "--mu to be a finite number > 0"),
    ("simulate threshold", SIM + " --threshold -0.1", (), 2, "--threshold to be a finite"),
    ("simulate bandwidth 0", SIM + " --grasp-bandwidth 0 0.05", (), 2, "--grasp-bandwidth METRES"),
    ("simulate bandwidth inf", SIM + " --grasp-bandwidth 0.004 inf", (), 2, "RADIANS"),
    ("simulate seed text", SIM + " --seed abc", (), 2, "invalid int value: 'abc'"),
    ("simulate scheduler", SIM + " --scheduler host", (), 2, "got 'host'"),
    ("simulate object", "simulate grasps spoon -o {t}/m.npz", (), 2, "Unknown object 'spoon'"),
    ("simulate mesh", "simulate grasps {t}/x.obj -o {t}/m.npz", (), 2, "no such mesh file"),
    ("simulate exists", SIM, (("m.npz", "file"),), 2, "Refusing to overwrite the existing"),
    ("simulate -o folder", SIM, (("m.npz", "dir"),), 2, "it is an existing folder"),
    ("simulate parent", "simulate grasps mug -o {t}/no/m.npz", (), 2, "does not exist"),
    ("simulate suffix", "simulate grasps mug -o {t}/m.txt", (), 2, "Expected -o to end in .npz"),
    # learn
    ("learn parts", LRN.replace("--parts 3", "--parts -5"), (), 2, "Expected --parts >= 1, got -5"),
    ("learn keep 0", LRN.replace("--keep 2", "--keep 0"), (), 2, "Expected --keep >= 1"),
    ("learn keep > parts", LRN.replace("--keep 2", "--keep 4"), (), 2, "--keep <= --parts (3)"),
    ("learn seed", LRN + " --seed -1", (), 2, "Expected --seed >= 0"),
    ("learn workers", LRN + " --workers 0", (), 2, "Expected --workers >= 1"),
    ("learn samples", LRN + " --samples 1", (), 2, "Expected --samples >= 2"),
    ("learn min points", LRN + " --min-points -1", (), 2, "Expected --min-points >= 1"),
    ("learn c zero", LRN + " --c 0", (), 2, "--c to be a finite number > 0"),
    ("learn c nan", LRN + " --c nan", (), 2, "--c to be a finite number > 0"),
    ("learn dedupe", LRN + " --dedupe 1.5", (), 2, "--dedupe to be a finite number >= 0"),
    ("learn missing", f"learn {M} {{t}}/nope.npz -o {{t}}/d.npz", (), 2, "no such file"),
    ("learn text npz", "learn {b}/text.npz {b}/box.npz -o {t}/d.npz", (), 2, "not a readable"),
    ("learn empty npz", "learn {b}/empty.npz {b}/box.npz -o {t}/d.npz", (), 2, "empty.npz"),
    ("learn truncated", "learn {b}/truncated.npz {b}/box.npz -o {t}/d.npz", (), 2, "truncated"),
    ("learn density", "learn {b}/density.npz {b}/box.npz -o {t}/d.npz", (), 2, "density.npz"),
    ("learn exists", LRN, (("d.npz", "file"),), 2, "Refusing to overwrite the existing"),
    ("learn -o folder", LRN, (("d.npz", "dir"),), 2, "it is an existing folder"),
    ("learn rrd suffix", LRN + " --rrd {t}/x.txt", (), 2, "--rrd to end in .rrd"),
    # transfer
    ("transfer samples", TRF + " --samples 0", (), 2, "Expected --samples >= 1"),
    ("transfer seed", TRF + " --seed -2", (), 2, "Expected --seed >= 0"),
    ("transfer dictionary", TRF.replace("{b}/parts", "{t}/none"), (), 2, "no such file"),
    ("transfer model as dict", TRF.replace("parts.npz", "box.npz"), (), 2, "edgeparts.model"),
    ("transfer text object", TRF.replace("box.npz", "text.npz"), (), 2, "not a readable"),
    ("transfer exists", TRF, (("g.npz", "file"),), 2, "Refusing to overwrite"),
    # ingest
    ("ingest seed", ING + " --seed -1", (), 2, "Expected --seed >= 0"),
    ("ingest model as bag", "ingest {b}/box.npz -o {t}/m.npz", (), 2, "is not a recording"),
    ("ingest text bag", "ingest {b}/text.bag -o {t}/m.npz", (), 2, "Cannot read the recording"),
    ("ingest empty bag", "ingest {b}/empty.bag -o {t}/m.npz", (), 2, "empty.bag"),
    ("ingest missing bag", "ingest {t}/none.bag -o {t}/m.npz", (), 2, "no such file"),
    ("ingest plain folder", "ingest {b}/plain -o {t}/m.npz", (), 2, "not a ROS 2 bag"),
    ("ingest exists", ING, (("m.npz", "file"),), 2, "Refusing to overwrite"),
    ("ingest -o folder", ING, (("m.npz", "dir"),), 2, "it is an existing folder"),
    ("ingest parent", ING.replace("{t}/m.npz", "{t}/no/m.npz"), (), 2, "does not exist"),
    ("ingest rrd suffix", ING + " --rrd {t}/x.txt", (), 2, "--rrd to end in .rrd"),
    ("ingest typestore", ING + " --typestore ros9", (), 2, "ros9"),
    # replay
    ("replay seed", "replay {b}/box.npz -o {t}/x.rrd --seed -1", (), 2, "--seed >= 0"),
    ("replay samples", "replay {b}/box.npz -o {t}/x.rrd --samples 1", (), 2, "--samples >= 2"),
    ("replay suffix", "replay {b}/box.npz -o {t}/x.txt", (), 2, "-o to end in .rrd"),
    ("replay exists", "replay {b}/box.npz -o {t}/x.rrd", (("x.rrd", "file"),), 2, "Refusing"),
    ("replay missing", "replay {t}/none.npz -o {t}/x.rrd", (), 2, "no such file"),
    # export
    ("export exists", "export {b}/grasps.npz -o {t}/g.csv", (("g.csv", "file"),), 2, "Refusing"),
    ("export stamp", "export {b}/grasps.npz -o {t}/g.bag --stamp -1", (), 2, "--stamp >= 0"),
    ("export missing", "export {t}/none.npz -o {t}/g.csv", (), 2, "no such file"),
    ("export truncated", "export {b}/truncated.npz -o {t}/g.csv", (), 2, "truncated"),
    # info
    ("info missing", "info {t}/none.npz", (), 2, "no such file or folder"),
    ("info text npz", "info {b}/text.npz", (), 2, "not a readable .npz"),
    ("info empty", "info {b}/empty.npz", (), 2, "empty.npz"),
    ("info folder", "info {b}/plain", (), 2, "not a ROS 2 bag"),
    ("info text bag", "info {b}/text.bag", (), 2, "Cannot read the recording"),
    # demo
    ("demo seed", "demo --output {t}/d --seed -1", (), 2, "Expected --seed >= 0"),
    ("demo data", "demo --output {t}/d --data {t}/none", (), 2, "no such folder"),
    ("demo not empty", "demo --output {t}/d", (("d", "dir"), ("d/x", "file")), 2, "Refusing"),
    ("demo output file", "demo --output {t}/d", (("d", "file"),), 2, "is a file; give a folder"),
    # generate
    ("generate points", "generate handles -o {t}/m --points 5", (), 2, "--points >= 10"),
    ("generate seed", "generate handles -o {t}/m --seed -1", (), 2, "--seed >= 0"),
    ("generate exists", "generate handles -o {t} --bodies box", (("box.npz", "file"),), 2, "box"),
    ("generate trials", "generate recording pan -o {t}/p.bag --trials 0", (), 2, "--trials >= 1"),
    ("generate rec exists", "generate recording pan -o {t}/p.bag", (("p.bag", "file"),), 2, "Refu"),
    # calibrate
    ("stereo square", STE + " --square 0 -o {t}/c", STE_IN, 2, "--square to be a finite"),
    ("stereo min pairs", STE + " -o {t}/c --min-pairs 2", STE_IN, 2, "--min-pairs >= 3"),
    ("stereo rms nan", STE + " -o {t}/c --max-pair-rms nan", STE_IN, 2, "--max-pair-rms"),
    ("stereo alpha", STE + " -o {t}/c --alpha 2", STE_IN, 2, "--alpha to be a finite number"),
    ("stereo no images", STE + " -o {t}/c", (), 2, "No image files match --left"),
    (
        "stereo exists",
        STE + " -o {t}/c",
        (*STE_IN, ("c", "dir"), ("c/left.yaml", "file")),
        2,
        "Refusing to overwrite the outputs",
    ),
    (
        "hand-eye poses",
        "calibrate hand-eye --poses {t}/p.csv --images {t}/*.png --camera-info {t}/c.yaml "
        "--board 9x6 --square 0.03 -o {t}/he",
        (("a.png", "file"), ("c.yaml", "file")),
        2,
        "--poses",
    ),
    # edges
    ("edges min depth", EDG + " --min-depth -1", EDG_IN, 2, "--min-depth to be a finite"),
    ("edges max depth", EDG + " --min-depth 1 --max-depth 0.5", EDG_IN, 2, "--max-depth"),
    ("edges exists", EDG, (*EDG_IN, ("e.ply", "file")), 2, "Refusing to overwrite"),
    ("edges suffix", EDG.replace("e.ply", "e.txt"), EDG_IN, 2, "-o to end in .ply"),
    ("edges preview", EDG + " --preview {t}/p.jpg", EDG_IN, 2, "--preview to end in .png"),
    ("edges missing", EDG, EDG_IN[1:], 2, "LEFT_IMAGE"),
    # experiment
    ("paper-sim dynamic", PS + " --dynamic -1", (), 2, "Expected --dynamic >= 0, got -1"),
    ("paper-sim seed", PS + " --seed -1", (), 2, "Expected --seed >= 0"),
    ("paper-sim workers", PS + " --workers 0", (), 2, "Expected --workers >= 1"),
    ("paper-sim mu", PS + " --mu nan", (), 2, "--mu to be a finite number > 0"),
    ("paper-sim k", PS + " --k 1 0", (), 2, "Expected --k >= 1, got 0"),
    ("paper-sim objects", PS + " --objects mug spoon", (), 2, "three distinct objects"),
    ("paper-sim configs", PS + " --configs best", (), 2, "Unknown --configs best"),
    ("paper-sim folder", PS, (("ps", "dir"), ("ps/x.txt", "file")), 2, "Refusing"),
    ("paper-sim rrd", PS + " --rrd {t}/r.rrd", (("r.rrd", "file"),), 2, "Refusing"),
    ("select parts", "experiment select -o {t}/s --inner-parts 0", (), 2, "--inner-parts >= 1"),
    ("pool missing run", "experiment pool {t}/none -o {t}/p", (), 2, "no such folder"),
    ("pool unfinished", "experiment pool {t} -o {t}/p", (), 2, "table3.csv"),
    ("real-robot seed", RR + " --seed -1", (), 2, "Expected --seed >= 0"),
    ("real-robot bandwidth", RR + " --grasp-bandwidth 0 0.3", (), 2, "--grasp-bandwidth METRES"),
    ("real-robot samples", RR + " --samples 1", (), 2, "Expected --samples >= 2"),
    ("real-robot c", RR + " --c -1", (), 2, "--c to be a finite number > 0"),
    ("real-robot text pan", RR.replace("box.npz", "text.npz"), (), 2, "not a readable"),
    ("real-robot txt pan", RR.replace("box.npz", "notes.txt"), (), 2, "is not a recording"),
    ("real-robot trials", "experiment real-robot -o {t}/rr --trials 0", (), 2, "--trials >= 1"),
    (
        "real-robot exists",
        RR,
        (("rr", "dir"), ("rr/real_robot.json", "file")),
        2,
        "Refusing to overwrite the outputs",
    ),
]


def test_the_table_covers_every_command():
    assert len(CASES) >= 60
    assert len({case[0] for case in CASES}) == len(CASES)
    assert {case[1].split()[0] for case in CASES} == set(COMMANDS)


@pytest.mark.parametrize(
    ("argv", "setup", "code", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_arguments_are_one_line_errors_that_leave_nothing(
    base, tmp_path, capsys, argv, setup, code, needle
):
    for name, kind in setup:
        if kind == "dir":
            (tmp_path / name).mkdir()
        else:
            (tmp_path / name).write_bytes(b"old contents\n")
    before, inputs = _snapshot(tmp_path), _snapshot(base)
    args = [a.format(b=base, t=tmp_path) for a in argv.split()]
    assert _run(args) == code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert lines[0].startswith("edgeparts ")
    assert needle in lines[0]
    assert captured.out == ""
    assert _snapshot(tmp_path) == before  # no output, and existing outputs untouched
    assert _snapshot(base) == inputs


# ------------------------------------------------------------------------ --force and resuming


def test_force_replaces_what_would_otherwise_be_refused(tmp_path, capsys):
    def generate(body: str, *extra: str) -> int:
        argv = ["generate", "handles", "-o", str(tmp_path), "--bodies", body]
        return main([*argv, "--points", "50", "--grasps", "5", *extra])

    assert generate("cone", "--seed", "1") == 0
    first = (tmp_path / "cone.npz").read_bytes()
    assert generate("cone", "--seed", "2") == 2
    assert "pass --force" in capsys.readouterr().err
    assert (tmp_path / "cone.npz").read_bytes() == first
    assert generate("cone", "--seed", "2", "--force") == 0
    assert (tmp_path / "cone.npz").read_bytes() != first
    # Other files in the folder are not outputs of this run: no --force needed.
    assert generate("box") == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.npz", "cone.npz"]


def test_resuming_a_checkpointed_job_is_not_an_overwrite(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "table3.md").write_text("old\n")
    with pytest.raises(InputError, match="Refusing to overwrite the outputs"):
        common.check_output_folder(folder, force=False, resume="checkpoints")
    (folder / "checkpoints").mkdir()
    assert common.check_output_folder(folder, force=False, resume="checkpoints") == folder
    # Only what the command writes counts as an output.
    assert common.check_output_folder(folder, force=False, outputs=("*.csv",)) == folder
    with pytest.raises(InputError, match=r"holds table3\.md"):
        common.check_output_folder(folder, force=False, outputs=("*.md",))
    assert common.check_output_folder(folder, force=True, outputs=("*.md",)) == folder


def test_an_interrupted_learn_resumes_without_force(base, tmp_path, capsys):
    out = tmp_path / "d.npz"
    checkpoint = tmp_path / "d.npz.parts"
    models = [str(base / f"{n}.npz") for n in ("cylinder", "box", "sphere")]
    argv = ["learn", *models, "-o", str(out), *LEARN]
    assert main(argv) == 0
    out.unlink()  # as if interrupted before the dictionary was written
    assert checkpoint.is_dir()
    assert main(argv) == 0
    assert "resumed 3 finished parts" in capsys.readouterr().err
    assert io.load_dictionary(out).k == 2


# ------------------------------------------------------------------------ exit codes


def test_a_runtime_failure_exits_with_1_in_one_line(tmp_path, capsys):
    too_long = tmp_path / ("m" * 300)  # passes every check; the file system refuses the name
    assert (
        main(["generate", "handles", "-o", str(too_long), "--points", "50", "--grasps", "5"]) == 1
    )
    err = capsys.readouterr().err.strip()
    assert err.startswith("edgeparts generate: error:")
    assert "File name too long" in err
    assert "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_usage_errors_exit_with_2_and_help_documents_the_codes(capsys):
    assert _run(["simulate", "grasps"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "the following arguments are required" in err[0]
    assert _run(["--help"]) == 0
    out = capsys.readouterr().out
    for text in ("Exit status", "1 a runtime failure", "2 bad usage", "130 interrupted", "141"):
        assert text in out


def test_a_closed_stdout_ends_the_command_quietly_with_141(tmp_path):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader has gone before the command writes a byte
    try:
        done = subprocess.run(
            [sys.executable, "-m", "edgeparts", "info", str(PAN_BAG)],
            stdout=write_end,
            stderr=subprocess.PIPE,
            cwd=tmp_path,
            timeout=120,
        )
    finally:
        os.close(write_end)
    assert done.returncode == 141
    assert done.stderr == b""


def test_a_pipe_into_head_is_quiet(base, tmp_path):
    files = " ".join([str(base / "parts.npz")] * 300)  # about 400 kB: more than a pipe holds
    done = subprocess.run(
        f"set -o pipefail; {sys.executable} -m edgeparts info {files} | head -c 10",
        shell=True,
        executable="/bin/bash",
        capture_output=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert done.stdout == str(base / "parts.npz").encode()[:10]
    assert done.stderr == b""
    assert done.returncode == 141


# ------------------------------------------------------------------------ stdout, --json


def test_json_is_one_object_on_stdout_and_status_goes_to_stderr(base, tmp_path, capsys):
    models = [str(base / f"{n}.npz") for n in ("cylinder", "box", "sphere")]
    runs = {
        "learn": ["learn", *models, "-o", str(tmp_path / "d.npz"), *LEARN],
        "transfer": [
            *("transfer", "--dictionary", str(base / "parts.npz")),
            *("--object", models[0], "-o", str(tmp_path / "g.npz"), "--samples", "5"),
        ],
        "simulate": [
            *("simulate", "grasps", "mug", "--grasps", "10", "--points", "50"),
            *("-o", str(tmp_path / "mug.npz")),
        ],
        "ingest": ["ingest", str(PAN_BAG), "-o", str(tmp_path / "pan.npz")],
        "info": ["info", str(PAN_BAG), str(base / "parts.npz")],
        "export": ["export", str(base / "grasps.npz"), "-o", str(tmp_path / "g.csv")],
        "experiment": [
            *("experiment", "pool", str(tmp_path / "s0"), str(tmp_path / "s1")),
            *("-o", str(tmp_path / "pooled")),
        ],
    }
    head = "config,seed,object,planner_successes,planner_n,transfer_successes,transfer_n,ratio\n"
    for seed, planner, transferred in ((0, 10, 30), (1, 20, 50)):
        (tmp_path / f"s{seed}").mkdir()
        row = f"paper,{seed},mug,{planner},100,{transferred},100,0\n"
        (tmp_path / f"s{seed}" / "table3.csv").write_text(head + row)
    summaries = {}
    for name, argv in runs.items():
        assert main([*argv, "--json"]) == 0, name
        captured = capsys.readouterr()
        summaries[name] = json.loads(captured.out)  # one object, nothing else
        assert isinstance(summaries[name], dict)
        if name in ("learn", "transfer", "simulate", "ingest"):
            assert f"edgeparts {name}" in captured.err  # the status line
            assert f"edgeparts {name}" not in captured.out
    assert len(summaries["learn"]["kept"]) == 2
    assert summaries["learn"]["seed"] == 1
    assert summaries["transfer"]["n_grasps"] == 5
    assert sum(p["grasps"] for p in summaries["transfer"]["parts"]) == 5
    assert summaries["simulate"]["grasps"] == 10
    assert summaries["ingest"]["model"]["name"] == "pan"
    bag, parts = summaries["info"]["files"]
    assert bag["recording"]["n_pairs"] > 0
    assert parts["header"]["schema"] == io.DICTIONARY_SCHEMA
    assert summaries["export"]["n_grasps"] == 10
    (pooled,) = summaries["experiment"]["pooled"]
    assert (pooled["config"], pooled["object"]) == ("paper", "mug")
    # Without --json the same commands print readable results; status stays on stderr.
    assert main(["info", str(base / "parts.npz")]) == 0
    assert "edgeparts.dictionary v1" in capsys.readouterr().out


# ------------------------------------------------------------------------ progress in logs


def test_progress_lines_reach_stderr_when_it_is_not_a_terminal(tmp_path, capsys, monkeypatch):
    # capsys's stderr is not a terminal, as a log file is not; a 0 s interval makes the
    # line-per-interval output appear without waiting.
    monkeypatch.setenv(common.PROGRESS_INTERVAL_VARIABLE, "0")
    argv = ["simulate", "grasps", "mug", "--grasps", "10", "--points", "50"]
    assert main([*argv, "-o", str(tmp_path / "a.npz")]) == 0
    err = capsys.readouterr().err
    assert "grasps on mug: 1/1 (100%)" in err
    assert "\r" not in err
    assert main([*argv, "-o", str(tmp_path / "b.npz"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_log_progress_prints_plain_lines_and_a_last_one(monkeypatch):
    monkeypatch.setenv(common.PROGRESS_INTERVAL_VARIABLE, "0")
    stream = stdio.StringIO()  # not a terminal
    monkeypatch.setattr(sys, "stderr", stream)
    bar = common.log_progress(total=3, desc="things", unit="thing")
    for _ in range(3):
        bar.update(1)
    bar.close()
    lines = stream.getvalue().split("\n")
    assert lines[-1] == ""  # every line ends with a newline, none with a carriage return
    assert [line.split(" (")[0] for line in lines[:-1]] == [f"things: {n}/3" for n in range(4)]
    monkeypatch.setenv(common.PROGRESS_INTERVAL_VARIABLE, "3600")
    stream = stdio.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    with common.log_progress(total=3, desc="things", unit="it") as bar:
        bar.update(3)
    assert stream.getvalue() == ""  # shorter than the interval: no line at all


def test_commands_set_the_progress_factory_of_the_library_and_restore_it():
    # While a command runs, the library's bars (edgeparts.progress) follow the CLI's
    # convention; tqdm itself is left alone, and the default comes back after.
    import tqdm

    from edgeparts import progress

    original = tqdm.tqdm
    for quiet, expected in ((False, common._log_progress_class()), (True, progress.SilentProgress)):
        with common.progress_output(quiet=quiet):
            with progress.progress_bar(2, "inside", "thing") as bar:
                assert type(bar) is expected
            assert tqdm.tqdm is original
    with progress.progress_bar(1, "after", "thing") as bar:
        assert type(bar) is original


# ------------------------------------------------------------------------ help


def _helps() -> dict[str, str]:
    """The --help text of every command and every action."""
    paths = [[name] for name in COMMANDS]
    paths += [["calibrate", "stereo"], ["calibrate", "hand-eye"], ["simulate", "grasps"]]
    paths += [["experiment", e] for e in ("paper-sim", "select", "pool", "real-robot")]
    texts = {}
    for path in paths:
        out = stdio.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
            main([*path, "--help"])
        texts[" ".join(path)] = " ".join(out.getvalue().split())
    return texts


def test_every_help_states_the_overwrite_policy_an_example_and_defaults():
    helps = _helps()
    for name, text in helps.items():
        assert "Example" in text, name
        if name not in ("calibrate", "experiment", "simulate", "info"):
            assert "--force replace existing outputs" in text, name
        if "--seed SEED" in text:
            assert "random seed, >= 0 (default 0)" in text, name
    # Each action has its own description, not its siblings'.
    assert "hand-eye" not in helps["calibrate stereo"].split("options:")[0]
    assert "--poses is a CSV" not in helps["calibrate stereo"]
    assert "Sec. V-B" not in helps["experiment paper-sim"]
    assert "leave-one-out" not in helps["experiment real-robot"].split("options:")[0]
    assert "--objects NAME [NAME ...] the simulated objects" in helps["experiment paper-sim"]
    assert "--grasp-bandwidth METRES RADIANS" in helps["experiment real-robot"]
    assert "(default 0.004 0.05)" in helps["simulate grasps"]
