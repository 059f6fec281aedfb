"""The exceptions of edgeparts: one root, input errors are also ``ValueError``."""

from __future__ import annotations

import enum
from typing import Self

__all__ = ["Choice", "EdgepartsError", "FileFormatError", "InputError"]


class EdgepartsError(Exception):
    """Root of every error edgeparts raises on purpose."""


class InputError(EdgepartsError, ValueError):
    """Bad input: a wrong shape, a NaN, an impossible parameter, an unknown name."""


class FileFormatError(InputError):
    """A file that cannot be read: corrupt, truncated, wrong schema or version."""


class Choice(enum.StrEnum):
    """Base of the enums for closed choices: ``parse`` turns a name into a member or an
    :class:`InputError` that lists the valid names. Subclasses say what they name with
    ``_names()``: (singular label, plural noun), e.g. ("kernel family", "families")."""

    @classmethod
    def _names(cls) -> tuple[str, str]:
        return ("value", "values")

    @classmethod
    def parse(cls, value: object) -> Self:
        """Return the member named by ``value`` (a member or its string value)."""
        try:
            return cls(str(value))
        except ValueError:
            label, plural = cls._names()
            valid = ", ".join(repr(m.value) for m in cls)
            msg = f"Unknown {label} {value!r}; valid {plural} are {valid}."
            raise InputError(msg) from None
