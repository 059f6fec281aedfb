"""The built wheel, installed into a fresh virtual environment, works from any folder.

The wheel is built from a copy of the sources (setuptools writes ``build/`` and
``*.egg-info`` beside them) and installed with ``--no-deps`` into a new venv. Its
dependencies are this environment's: a ``.pth`` file in the new venv adds this venv's
site-packages folder to ``sys.path``. Python runs the ``.pth`` files of site directories
only, not of folders a ``.pth`` line adds, so this checkout's editable install (its
``__editable__...pth`` and finder) stays inactive there; the test checks that every
``edgeparts`` module comes from the new venv. The demo runs in temporary folders outside
the checkout, once from the wheel and once from the checkout (``python -m edgeparts``), and
the two reports must agree on everything but wall times.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest
from repo_paths import ROOT

SOURCES = ("pyproject.toml", "README.md", "edgeparts", "calibration", "sim", "pipelines")
# Wall times in the demo's report ("in 534 ms", "; 5.6 s"): the only run-dependent numbers.
TIMES = re.compile(r"\b\d+(?:\.\d+)? m?s\b")

WHERE = """
import importlib.metadata, json, sys
import edgeparts, edgeparts.calibration, edgeparts.pipelines.cli, edgeparts.sim
from edgeparts.pipelines.demo import sample_data_dir
print(json.dumps({
    "modules": [m.__file__ for m in (edgeparts, edgeparts.calibration, edgeparts.sim,
                                     edgeparts.pipelines.cli)],
    "data": str(sample_data_dir()),
    "dist": str(importlib.metadata.distribution("edgeparts")._path),
    "editable": sorted(m for m in sys.modules if "editable" in m),
}))
"""


def _run(argv: list[str], cwd: Path, env: dict[str, str]) -> str:
    result = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    assert result.returncode == 0, f"{argv}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


def _environment(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
        env[var] = str(tmp_path / "xdg" / var.lower())
    env["RERUN_ANALYTICS"] = "0"
    env["MPLBACKEND"] = "Agg"
    return env


def _build_wheel(tmp_path: Path, env: dict[str, str]) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "*.nbi", "*.nbc")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    shutil.copytree(ROOT / "sample_data", src / "sample_data", ignore=ignore)
    dist = tmp_path / "dist"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(dist), "./src"], tmp_path, env
    )
    (wheel,) = dist.glob("edgeparts-*.whl")
    return wheel


def _venv(tmp_path: Path, wheel: Path, env: dict[str, str]) -> Path:
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    python = venv / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python)]
    _run([*pip, "install", "--no-deps", "--no-index", str(wheel)], tmp_path, env)
    purelib = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            tmp_path,
            env,
        ).strip()
    )
    ours = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (purelib / "zz_edgeparts_test_dependencies.pth").write_text("\n".join(ours) + "\n")
    return venv


def _report(folder: Path) -> str:
    text = (folder / "out" / "report.md").read_text(encoding="utf-8")
    return TIMES.sub("<time>", text)


@pytest.mark.slow
def test_the_wheel_runs_the_demo_and_the_real_robot_experiment_from_any_folder(tmp_path):
    assert not tmp_path.is_relative_to(ROOT)
    env = _environment(tmp_path)
    wheel = _build_wheel(tmp_path, env)
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    for path in sorted((ROOT / "sample_data").iterdir()):
        assert f"edgeparts/sample_data/{path.name}" in names
    assert "edgeparts/__main__.py" in names

    venv = _venv(tmp_path, wheel, env)
    python, command = str(venv / "bin" / "python"), str(venv / "bin" / "edgeparts")
    here = tmp_path / "wheel_run"
    here.mkdir()
    where = json.loads(_run([python, "-c", WHERE], here, env))
    for path in [*where["modules"], where["data"], where["dist"]]:
        assert Path(path).is_relative_to(venv), path
    assert where["editable"] == []
    assert sorted(p.name for p in Path(where["data"]).iterdir()) == sorted(
        p.name for p in (ROOT / "sample_data").iterdir()
    )

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert _run([command, "--version"], here, env).strip() == f"edgeparts {version}"
    assert _run([python, "-m", "edgeparts", "--version"], here, env).strip() == (
        f"edgeparts {version}"
    )

    # The demo from the wheel and from the checkout, each in a folder of its own.
    out = _run([command, "demo", "--output", "out"], here, env)
    assert "parts learned from the pan and the knife" in out
    there = tmp_path / "checkout_run"
    there.mkdir()
    checkout = json.loads(_run([sys.executable, "-c", WHERE], there, env))
    assert Path(checkout["modules"][0]).is_relative_to(ROOT)
    _run([sys.executable, "-m", "edgeparts", "demo", "--output", "out"], there, env)
    wheel_report, checkout_report = _report(here), _report(there)
    assert "ingest pan.bag" in wheel_report
    assert wheel_report == checkout_report

    # Sec. V-B on the bundled pan and knife, small.
    argv = [command, "experiment", "real-robot", "-o", "rr", "--parts", "6", "--samples", "300"]
    _run(argv, here, env)
    result = json.loads((here / "rr" / "real_robot.json").read_text())
    inputs = {entry["role"]: entry["input"]["path"] for entry in result["objects"].values()}
    data = Path(where["data"])
    assert inputs == {"pan": str(data / "pan.bag"), "knife": str(data / "knife.mcap")}
    assert (here / "rr" / "real_robot.md").is_file()


# --- the data and version options, in this environment ----------------------------------


def test_the_bundled_sample_data_is_found_and_holds_the_recordings():
    from edgeparts.pipelines.demo import check_sample_data, sample_data_dir

    folder = sample_data_dir()
    assert (folder / "README.md").is_file()
    assert check_sample_data(folder) == folder
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        p.name for p in (ROOT / "sample_data").iterdir()
    )


def test_data_options_are_checked_before_any_work(tmp_path, capsys):
    from edgeparts.pipelines.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "pan.bag").write_bytes((ROOT / "sample_data" / "pan.bag").read_bytes())
    out = tmp_path / "out"
    cases = [
        (["demo", "--output", str(out), "--data", str(tmp_path / "nope")], "nope: no such folder"),
        (["demo", "--output", str(out), "--data", str(empty)], "recordings knife.mcap, mug.db3"),
        (["experiment", "real-robot", "-o", str(out), "--data", str(empty)], "knife.mcap"),
        (
            ["experiment", "real-robot", "-o", str(out), "--pan", str(tmp_path / "x.bag")],
            "--pan " + str(tmp_path / "x.bag") + ": no such recording",
        ),
        (
            ["experiment", "real-robot", "-o", str(out), "--trials", "3", "--data", str(empty)],
            "either --trials N or --pan/--knife/--data",
        ),
    ]
    for argv, needle in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"edgeparts {argv[0]}: error:")
        assert needle in err
        assert "\n" not in err
    assert not out.exists()


def test_version_comes_from_the_installed_distribution(capsys):
    import importlib.metadata

    from edgeparts.pipelines.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"edgeparts {importlib.metadata.version('edgeparts')}"


def test_python_dash_m_edgeparts_runs_the_command_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "edgeparts", "info", str(tmp_path / "missing.npz")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.startswith("edgeparts info: error:")
    assert "missing.npz" in result.stderr
