"""Fixtures shared by the whole suite.

tests/ mirrors the packages: tests/core/<package>/ for the core (edgeparts/), then
tests/calibration/, tests/sim/ (recorder/), tests/pipelines/ (ingest/, refine/,
real_robot/), tests/benchmarks/; the tests of the repository as a whole (layering, frame
names, README, wheel) sit in tests/ itself. Helpers that are not fixtures live in plain
modules on the test path (``repo_paths``, ``rrd_reading``; pyproject's ``pythonpath``).
Fixtures used in one folder only live in that folder's conftest.py.
"""

from __future__ import annotations

import pytest


@pytest.fixture
def rerun_home(tmp_path, monkeypatch):
    """Keep the rerun SDK's analytics and config out of $HOME for one test.

    Use it in a module that writes or reads ``.rrd`` files with
    ``pytestmark = pytest.mark.usefixtures("rerun_home")``.
    """
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
        monkeypatch.setenv(var, str(tmp_path / "xdg" / var.lower()))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
