"""The package's top-level namespace."""

from __future__ import annotations

import pytest

import edgeparts


def test_every_exported_name_resolves():
    for name in edgeparts.__all__:
        assert getattr(edgeparts, name) is not None


def test_unknown_attribute_raises_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = edgeparts.nope
