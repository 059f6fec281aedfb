"""The import arrows of DESIGN.md: core <- calibration, sim <- pipelines, never backwards."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from repo_paths import ROOT

OUTER = ("edgeparts.calibration", "edgeparts.sim", "edgeparts.pipelines")
# folder -> packages it must not import
FORBIDDEN = {
    "edgeparts": OUTER,
    "calibration": ("edgeparts.sim", "edgeparts.pipelines"),
    "sim": ("edgeparts.calibration", "edgeparts.pipelines"),
}
# `python -m edgeparts` runs the CLI: the one core module allowed to import it, and only when
# run as a script (importing it loads no outer package: the subprocess test below checks).
ENTRY_POINTS = {"edgeparts/__main__.py"}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_folders_import_only_downwards(folder):
    offenders = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if path.relative_to(ROOT).as_posix() in ENTRY_POINTS:
            continue
        for name in imported_modules(path):
            if any(name == bad or name.startswith(bad + ".") for bad in FORBIDDEN[folder]):
                offenders.append(f"{path.relative_to(ROOT)} imports {name}")
    assert offenders == []


def test_importing_the_whole_core_loads_no_outer_package():
    modules = sorted(
        ".".join(
            ("edgeparts", *p.relative_to(ROOT / "edgeparts").with_suffix("").parts)
        ).removesuffix(".__init__")
        for p in (ROOT / "edgeparts").rglob("*.py")
    )
    assert "edgeparts.io.nuklei" in modules
    assert "edgeparts.__main__" in modules
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        f"bad = [m for m in sys.modules if m.startswith({OUTER!r})]\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_pyproject_lists_every_package():
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(config["setuptools"]["packages"])
    mapping = config["setuptools"]["package-dir"]
    found = set()
    for package, folder in mapping.items():
        for init in sorted((ROOT / folder).rglob("__init__.py")):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package, *rel)))
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"


def test_package_dirs_map_to_the_namespace():
    import edgeparts.calibration
    import edgeparts.pipelines
    import edgeparts.sim

    assert Path(edgeparts.calibration.__file__).parent.name == "calibration"
    assert Path(edgeparts.sim.__file__).parent.name == "sim"
    assert Path(edgeparts.pipelines.__file__).parent.name == "pipelines"


# The core's module families are packages whose __init__ is the API (STYLE.md, "Packages").
CORE_PACKAGES = ("bags", "camera", "datasets", "edges", "io", "parallel", "pose", "viz")


def test_core_families_are_packages():
    core = ROOT / "edgeparts"
    for name in CORE_PACKAGES:
        assert (core / name / "__init__.py").is_file(), f"edgeparts/{name}/ is not a package"
        assert not (core / f"{name}.py").exists(), f"edgeparts/{name}.py shadows the package"


# Every package of the four folders (the folders themselves and their subpackages).
PACKAGE_DIRS = sorted(
    {
        init.parent.relative_to(ROOT).as_posix()
        for folder in ("edgeparts", "calibration", "sim", "pipelines")
        for init in (ROOT / folder).rglob("__init__.py")
    }
)


@pytest.mark.parametrize("package", PACKAGE_DIRS)
def test_no_private_family_siblings(package):
    # A flat private module named after a public module or package (``_bags_read.py`` beside
    # ``bags``, ``_recorder_run.py`` beside ``recorder``, ``_cli_common.py`` beside ``cli``) is
    # a facade's hidden part: it belongs inside that package instead.
    folder = ROOT / package
    public = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")}
    public |= {p.parent.name for p in folder.glob("*/__init__.py")}
    offenders = []
    for path in sorted(folder.glob("_*.py")):
        if path.stem in ("__init__", "__main__"):
            continue
        stem = path.stem.lstrip("_")
        family = stem.split("_", 1)[0]
        if family in public or any(stem.startswith(f"{name}_") for name in public):
            offenders.append(path.name)
    assert offenders == []


# Module names say what they hold, once: outside the role names that every package of a
# family may have (its settings, report, run, pipeline) and the command modules (named after
# their sub-command, ``pipelines/commands/ingest.py`` is ``edgeparts ingest``), no two
# modules of the toolkit share a file name, so ``refine``, ``scenes`` or ``synthetic`` name
# one thing. Benchmarks are named after what they measure and are not part of the package.
ROLE_NAMES = {"__init__", "__main__", "settings", "report", "run", "pipeline"}


def _module_stems() -> dict[str, list[str]]:
    stems: dict[str, list[str]] = {}
    for folder in ("edgeparts", "calibration", "sim", "pipelines"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel.startswith("pipelines/commands/") or path.stem in ROLE_NAMES:
                continue
            stems.setdefault(path.stem, []).append(rel)
    return stems


def test_module_names_are_unique():
    repeated = {stem: paths for stem, paths in _module_stems().items() if len(paths) > 1}
    assert repeated == {}


def test_test_data_generators_live_in_datasets():
    core = ROOT / "edgeparts"
    for name in ("solids", "observations", "testbed"):
        assert (core / "datasets" / f"{name}.py").is_file()
    for old in ("synthetic", "scenes", "testbed"):
        assert not (core / f"{old}.py").exists(), f"edgeparts/{old}.py is back"


def test_packages_are_found():
    assert {"edgeparts", "sim/recorder", "pipelines/ingest", "pipelines/commands"} <= set(
        PACKAGE_DIRS
    )


# The outer packages' families, packages whose __init__ is the API, as the core's.
OUTER_PACKAGES = ("sim/recorder", "pipelines/ingest", "pipelines/refine", "pipelines/real_robot")


@pytest.mark.parametrize("package", OUTER_PACKAGES)
def test_outer_families_are_packages(package):
    assert (ROOT / package / "__init__.py").is_file(), f"{package}/ is not a package"
    assert not (ROOT / f"{package}.py").exists(), f"{package}.py shadows the package"


def test_ingest_replay_is_an_alias_of_ingest_replay_module():
    import edgeparts.pipelines.ingest.rerun_replay
    import edgeparts.pipelines.ingest_replay

    alias, module = edgeparts.pipelines.ingest_replay, edgeparts.pipelines.ingest.rerun_replay
    assert alias.__all__ == module.__all__
    for name in alias.__all__:
        assert getattr(alias, name) is getattr(module, name)


# Commands are thin (STYLE.md, "Commands"): nothing but the CLI uses them, so a workflow or a
# file format a command defines cannot become a library dependency. In pipelines/, only
# cli.py and commands/ import them (the demo calls library functions); elsewhere only
# ``python -m edgeparts`` imports the CLI, which it runs.
COMMAND_USERS = {"edgeparts/__main__.py": {"edgeparts.pipelines.cli"}}
COMMAND_MODULES = ("edgeparts.pipelines.commands", "edgeparts.pipelines.cli")


def _command_imports(path: Path, rel: str) -> list[str]:
    """The modules of COMMAND_MODULES that ``path`` imports, relative imports resolved,
    and those it names in a literal ``importlib.import_module("...")``."""
    folders = Path(rel).parent.parts  # calibration/, sim/, pipelines/ are edgeparts.<folder>
    package = ".".join(folders if folders[0] == "edgeparts" else ("edgeparts", *folders))
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names = set(imported_modules(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = package.split(".")
            base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
            module = ".".join([*base, *([node.module] if node.module else [])])
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (getattr(node.func, "attr", None) or getattr(node.func, "id", None))
            in ("import_module", "__import__")
        ):
            names.add(node.args[0].value)
    return sorted(
        name
        for name in names
        if any(name == m or name.startswith(m + ".") for m in COMMAND_MODULES)
    )


def test_the_command_import_check_sees_relative_and_dynamic_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text(
        "import importlib\n"
        "from .commands import calibrate\n"
        "from . import cli\n"
        "importlib.import_module('edgeparts.pipelines.commands.demo')\n"
    )
    assert _command_imports(module, "pipelines/demo.py") == [
        "edgeparts.pipelines.cli",
        "edgeparts.pipelines.commands",
        "edgeparts.pipelines.commands.calibrate",
        "edgeparts.pipelines.commands.demo",
    ]
    module.write_text("from ..pipelines.cli import main\nfrom edgeparts.pipelines import cli\n")
    assert _command_imports(module, "sim/x.py") == [
        "edgeparts.pipelines.cli",
        "edgeparts.pipelines.cli.main",
    ]


def test_only_the_cli_imports_the_commands():
    offenders = []
    for folder in ("edgeparts", "calibration", "sim", "pipelines"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel == "pipelines/cli.py" or rel.startswith("pipelines/commands/"):
                continue
            allowed = COMMAND_USERS.get(rel, set())
            offenders += [
                f"{rel} imports {name}"
                for name in _command_imports(path, rel)
                if not any(name == a or name.startswith(a + ".") for a in allowed)
            ]
    assert offenders == []


def _late_imports(source: str) -> list[int]:
    """Lines of module-level imports below the module's first def or class."""
    tree = ast.parse(source)
    lines: list[int] = []
    seen_definition = False
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            seen_definition = True
        elif seen_definition and isinstance(node, ast.Import | ast.ImportFrom):
            lines.append(node.lineno)
    return lines


def test_late_import_check_sees_an_end_of_file_import():
    assert _late_imports("import os\n\n\ndef f():\n    pass\n\n\nimport sys\n") == [8]
    assert (
        _late_imports("import os\n\nif TYPE_CHECKING:\n    import sys\n\n\nclass A:\n    pass\n")
        == []
    )


def test_module_level_imports_come_before_the_first_definition():
    # An import below a def or class (an E402-silenced ``from x import y`` at the end of a file)
    # is how a circle between two modules gets patched; the circle should go instead.
    offenders = []
    for folder in ("edgeparts", "calibration", "sim", "pipelines"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for line in _late_imports(path.read_text(encoding="utf-8")):
                offenders.append(f"{path.relative_to(ROOT)}:{line}")
    assert offenders == []


def test_edges2d_is_an_alias_of_edges_image():
    import edgeparts.edges.image
    import edgeparts.edges2d

    assert edgeparts.edges2d.__all__ == edgeparts.edges.image.__all__
    for name in edgeparts.edges2d.__all__:
        assert getattr(edgeparts.edges2d, name) is getattr(edgeparts.edges.image, name)


def test_no_private_name_is_imported_across_packages():
    # Inside one package (edgeparts.bags, edgeparts.io, ...) modules share private helpers;
    # a private name imported from another package is a missing public API.
    offenders = []
    for folder, package in (
        ("edgeparts", "edgeparts"),
        ("calibration", "edgeparts.calibration"),
        ("sim", "edgeparts.sim"),
        ("pipelines", "edgeparts.pipelines"),
    ):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("").parts
            own = ".".join((package, *rel[:-1]))
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if not (isinstance(node, ast.ImportFrom) and node.module and node.level == 0):
                    continue
                if not node.module.startswith("edgeparts"):
                    continue
                source = node.module.rsplit(".", 1)[0] if _is_module(node.module) else node.module
                private = [a.name for a in node.names if a.name.startswith("_")]
                if private and source != own:
                    offenders.append(f"{path.relative_to(ROOT)}: {private} from {node.module}")
    assert offenders == []


def _is_module(name: str) -> bool:
    """Whether ``edgeparts.x.y`` names a module file (not a package)."""
    parts = name.split(".")[1:]
    folders = {"calibration": "calibration", "sim": "sim", "pipelines": "pipelines"}
    if parts and parts[0] in folders:
        base, parts = ROOT / folders[parts[0]], parts[1:]
    else:
        base = ROOT / "edgeparts"
    return base.joinpath(*parts).with_suffix(".py").is_file()


# tests/ mirrors the packages (tests/conftest.py says how); the tests of the repository as
# a whole stay at its top.
TEST_ROOTS = {"core": "edgeparts", "calibration": "calibration", "sim": "sim"}
TEST_ROOTS |= {"pipelines": "pipelines", "benchmarks": "benchmarks"}
WHOLE_REPOSITORY_TESTS = {"test_frames.py", "test_layering.py", "test_readme.py", "test_wheel.py"}


def test_tests_mirror_the_packages():
    tests = ROOT / "tests"
    offenders = []
    for folder in sorted(p for p in tests.rglob("*") if p.is_dir()):
        rel = folder.relative_to(tests).parts
        if rel[0] in ("data", "__pycache__") or "__pycache__" in rel:
            continue
        source = ROOT / TEST_ROOTS.get(rel[0], f"<no package for tests/{rel[0]}>") / Path(*rel[1:])
        if not source.is_dir():
            offenders.append(
                f"tests/{'/'.join(rel)} mirrors no package ({source.relative_to(ROOT)})"
            )
    top = {p.name for p in tests.glob("test_*.py")}
    offenders += [
        f"tests/{name} belongs in a package's folder"
        for name in sorted(top - WHOLE_REPOSITORY_TESTS)
    ]
    assert offenders == []
