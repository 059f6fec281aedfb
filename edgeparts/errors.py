"""The exceptions of edgeparts: one root, input errors are also ``ValueError``."""

from __future__ import annotations

__all__ = ["EdgepartsError", "FileFormatError", "InputError"]


class EdgepartsError(Exception):
    """Root of every error edgeparts raises on purpose."""


class InputError(EdgepartsError, ValueError):
    """Bad input: a wrong shape, a NaN, an impossible parameter, an unknown name."""


class FileFormatError(InputError):
    """A file that cannot be read: corrupt, truncated, wrong schema or version."""
