"""One spelling per frame (docs/frames.md): no ``obj``, ``camera`` or ``hand`` in an a2b name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from repo_paths import ROOT

SOURCE_FOLDERS = ("edgeparts", "calibration", "sim", "pipelines", "benchmarks", "tests")
PAGES = ("README.md", "sample_data/README.md")
PAGE_FOLDERS = ("docs",)
# A frame of an a2b name spelled the forbidden way -> the one spelling of docs/frames.md.
FORBIDDEN = {
    "obj": "object",
    "objs": "objects",
    "camera": "cam",
    "cameras": "cams",
    "hand": "gripper (palm for the Barrett hand)",
    "hands": "grippers",
}

# The letters right before and right after a "2" that joins two words: survey_object2base
# gives ("object", "base"); a2b2c gives ("a", "b") and ("b", "c"); edges2d gives ("edges", "d").
_SOURCE = re.compile(r"[A-Za-z]+(?=2[A-Za-z])")
_TARGET = re.compile(r"(?<=[A-Za-z]2)[A-Za-z]+")
_TOKEN = re.compile(r"[A-Za-z0-9_]*[A-Za-z]2[A-Za-z][A-Za-z0-9_]*")


def a2b(a: str, b: str) -> str:
    """The name a2b (so that this file spells no forbidden name itself)."""
    return f"{a}2{b}"


# Old names a file format held, listed in docs/frames.md (Legacy spellings) and only there:
# the values of transform.name in hand_eye.json version 1.
LEGACY_PAGE = "docs/frames.md"
LEGACY = {a2b("camera", "gripper"), a2b("camera", "base")}


def spelling_errors(path: Path, text: str, *, root: Path = ROOT) -> list[str]:
    """``file:line: message`` for every a2b name in ``text`` with a forbidden frame."""
    rel = path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)
    errors = []
    for number, line in enumerate(text.splitlines(), start=1):
        for token in _TOKEN.findall(line):
            if rel == LEGACY_PAGE and token in LEGACY:
                continue
            words = [m.group() for m in _SOURCE.finditer(token)]
            words += [m.group() for m in _TARGET.finditer(token)]
            for word in dict.fromkeys(words):  # each word once per name, in order
                right = FORBIDDEN.get(word.lower())
                if right is not None:
                    errors.append(
                        f"{rel}:{number}: {token} spells a frame {word!r}; "
                        f"docs/frames.md spells it {right}"
                    )
    return errors


def scanned_files(root: Path = ROOT) -> list[Path]:
    """Every .py file of the source folders and every page (README.md, docs/, sample_data)."""
    files = [p for folder in SOURCE_FOLDERS for p in sorted((root / folder).rglob("*.py"))]
    files += [p for folder in PAGE_FOLDERS for p in sorted((root / folder).rglob("*.md"))]
    files += [root / page for page in PAGES if (root / page).is_file()]
    return files


def test_sources_and_docs_spell_every_frame_one_way():
    files = scanned_files()
    names = {p.relative_to(ROOT).as_posix() for p in files}
    assert {"README.md", "docs/frames.md", "sim/grasping.py", "tests/test_frames.py"} <= names
    errors = [e for p in files for e in spelling_errors(p, p.read_text(encoding="utf-8"))]
    assert errors == []


def test_a_planted_name_is_caught_with_its_file_and_line(tmp_path):
    path = tmp_path / "planted.py"
    text = "\n".join(
        [
            "import numpy as np",
            f"{a2b('palm', 'obj')} = np.eye(4)  # caught",
            "object2base = cam2base @ object2cam  # fine",
            f"def f(survey_{a2b('board', 'camera')}_i, ref2cams): ...  # caught",
            f"T = {a2b('hand', 'cam')} @ {a2b('world', 'obj')}  # caught twice",
            f"x = {a2b('a', 'b')}2{a2b('CAMERA', 'c')}  # caught inside a chain",
            "camera_info, hand_eye, eye-in-hand, deg2rad, edges2d, view2object  # fine",
        ]
    )
    errors = spelling_errors(path, text, root=tmp_path)
    assert [e.split(": ")[0] for e in errors] == [
        "planted.py:2",
        "planted.py:4",
        "planted.py:5",
        "planted.py:5",
        "planted.py:6",
    ]
    assert errors[0] == (
        f"planted.py:2: {a2b('palm', 'obj')} spells a frame 'obj'; docs/frames.md spells it object"
    )
    assert "spells it cam" in errors[1]
    assert "spells it gripper (palm for the Barrett hand)" in errors[2]


@pytest.mark.parametrize("name", sorted(LEGACY))
def test_legacy_names_pass_only_on_the_frames_page(name, tmp_path):
    page = tmp_path / "docs" / "frames.md"
    other = tmp_path / "docs" / "calibration.md"
    assert spelling_errors(page, f"| `{name}` |", root=tmp_path) == []
    assert len(spelling_errors(other, f"| `{name}` |", root=tmp_path)) == 1
