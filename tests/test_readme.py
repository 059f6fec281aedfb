"""The README's Python examples run as written."""

from __future__ import annotations

import re

from repo_paths import ROOT

README = ROOT / "README.md"


def test_readme_python_blocks_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
    assert blocks, "the README has no Python example"
    for block in blocks:
        exec(compile(block, str(README), "exec"), {})
    assert "coefficient=1.0" in capsys.readouterr().out
