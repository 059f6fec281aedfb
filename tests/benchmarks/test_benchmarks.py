"""The benchmarks in benchmarks/ run: a quick pass of each (slow), and the argument handling
of the ones that need a finished experiment run (fast).

Every benchmark exits 0 when its targets are met, 1 when one is missed and 2 on a usage
error (benchmarks/_common.py). A quick pass uses sizes too small for the targets to mean
much, so either 0 or 1 is accepted; what is checked is that it runs to the end and prints
its Markdown table.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest
from repo_paths import ROOT

BENCHMARKS = ROOT / "benchmarks"
# Benchmarks that read the folder of a finished `edgeparts experiment paper-sim` run: no quick
# pass (a run takes far longer than a test); their --help and argument errors are tested.
NEED_A_RUN = {
    "part_oracle": ["--held-out", "goblet"],
    "transfer_decomposition": [],
    "executed_generality": ["--held-out", "goblet"],
    "success_estimator": ["--held-out", "goblet", "--rows", "1"],
}
QUICK = ("calibration", "grasp_sim", "ingest", "ingest_accuracy", "kde", "pose", "ranking")
QUICK += ("refine", "stereo")


def _run(name: str, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(BENCHMARKS / f"{name}.py"), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        check=False,
    )


def test_every_benchmark_is_listed_here():
    scripts = {p.stem for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_")}
    assert scripts == set(QUICK) | set(NEED_A_RUN)


def test_every_benchmark_takes_the_thread_preamble_from_common():
    # The run-folder benchmarks set no thread counts (tests load them by path, where
    # benchmarks/ is not on sys.path); every other one calls _common.single_thread().
    for path in BENCHMARKS.glob("[!_]*.py"):
        text = path.read_text(encoding="utf-8")
        assert "os.environ[_var]" not in text, f"{path.name} copies the thread preamble"
        if path.stem in QUICK:
            assert "_common.single_thread()" in text, path.name


def test_anchor_file_parses_and_states_provenance():
    with (BENCHMARKS / "anchors.toml").open("rb") as f:
        anchors = tomllib.load(f)
    for name, table in anchors.items():
        for key in ("what", "source"):
            assert key in table, f"anchor {name} has no {key}"
    rows = anchors["nuklei_kde"]["rows"]
    assert len(rows) == 13
    assert all(len(r) == len(anchors["nuklei_kde"]["columns"]) for r in rows)


def test_no_file_cites_the_notes_outside_the_repository():
    for folder in ("benchmarks", "docs"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".md"):
                assert "NOTES.md" not in path.read_text(encoding="utf-8"), path


@pytest.mark.parametrize("name", sorted(NEED_A_RUN))
def test_run_folder_benchmark_help_and_argument_errors(name, tmp_path):
    shown = _run(name, "--help", timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert "usage:" in shown.stdout
    missing = _run(name, timeout=120)
    assert missing.returncode == 2
    assert "required" in missing.stderr
    not_a_run = _run(name, str(tmp_path), *NEED_A_RUN[name], timeout=120)
    assert not_a_run.returncode == 2
    assert "no experiment.json" in not_a_run.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", QUICK)
def test_quick_benchmark_runs_and_prints_a_table(name):
    result = _run(name, "--quick")
    assert result.returncode in (0, 1), result.stderr[-2000:]
    assert "|---" in result.stdout, result.stdout[-2000:]
