"""Where the repository's folders are, for tests at any depth of tests/ (not a test module)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the checkout: pyproject.toml, docs/, benchmarks/
TEST_DATA = ROOT / "tests" / "data"  # files written by other tools (see its README.md)
SAMPLE_DATA = ROOT / "sample_data"  # the bundled recordings
