"""The ``manifest.json`` of a :class:`~edgeparts.parallel.ResultStore` directory.

Its header (:data:`STORE_SCHEMA`, :data:`STORE_VERSION`) and the run's key; reading and
writing it, checking a key, and saying in plain words what differs between a stored key
and this run's.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import is_integer

__all__ = ["STORE_SCHEMA", "STORE_VERSION"]

#: Schema and version of ``manifest.json`` in a :class:`ResultStore` directory. Version 2
#: keys record the inputs' content digests; version 1 (without) is refused, see
#: :func:`adopt_checkpoint`.
STORE_SCHEMA = "edgeparts.result_store"
STORE_VERSION = 2

_MANIFEST = "manifest.json"
_RESTART = "rerun with --restart (restart=True in Python) to discard them and start over"
# Key entries that a refusal explains in words of their own (ResultStore's docstring).
_INPUTS, _RESULTS_VERSION = "inputs", "results_version"
_MISSING = object()


def _plain_json(value: Mapping[str, Any], what: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        msg = f"Expected {what} as a dict of JSON values, got {type(value).__name__}."
        raise InputError(msg)
    try:
        text = json.dumps(dict(value), allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as err:
        msg = f"Expected {what} as plain JSON (str, int, float, bool, None, lists, dicts): {err}."
        raise InputError(msg) from err
    plain: dict[str, Any] = json.loads(text)
    return plain


def _check_key(key: Mapping[str, Any]) -> dict[str, Any]:
    plain = _plain_json(key, "the result store key")
    inputs = plain.get(_INPUTS, {})
    if not isinstance(inputs, dict) or not all(isinstance(d, str) for d in inputs.values()):
        msg = (
            f"Expected the key's {_INPUTS!r} as a dict of input names to content digests "
            f"(str), got {inputs!r}."
        )
        raise InputError(msg)
    version = plain.get(_RESULTS_VERSION, 1)
    if not is_integer(version) or version < 1:
        msg = f"Expected the key's {_RESULTS_VERSION!r} as an int >= 1, got {version!r}."
        raise InputError(msg)
    return plain


def _show(value: object) -> str:
    if value is _MISSING:
        return "<missing>"
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 80 else text[:77] + "..."


def _setting_differences(
    there: Mapping[str, Any], here: Mapping[str, Any], *, common_only: bool, prefix: str = ""
) -> list[str]:
    """Each setting that differs, by its path (``'transfer.c'``), in sorted order."""
    found = []
    for name in sorted(set(there) | set(here)):
        a, b = there.get(name, _MISSING), here.get(name, _MISSING)
        if common_only and (a is _MISSING or b is _MISSING):
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            found += _setting_differences(a, b, common_only=common_only, prefix=f"{prefix}{name}.")
        elif a != b:
            found.append(f"setting {prefix + name!r} is {_show(a)} there but {_show(b)} now")
    return found


def _settings(key: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in key.items() if k not in (_INPUTS, _RESULTS_VERSION)}


def _differences(there: Mapping[str, Any], here: Mapping[str, Any]) -> list[str]:
    """What differs between a stored key and this run's, in plain words, inputs first."""
    found = []
    stored_inputs, inputs = there.get(_INPUTS, {}), here.get(_INPUTS, {})
    if not isinstance(stored_inputs, dict):
        stored_inputs = {}
    for name in sorted(set(stored_inputs) | set(inputs)):
        if name not in inputs:
            found.append(f"input {name} is no longer among the inputs")
        elif name not in stored_inputs:
            found.append(f"input {name} is new")
        elif stored_inputs[name] != inputs[name]:
            found.append(f"the contents of input {name} changed since these results were written")
    stored_version, version = there.get(_RESULTS_VERSION, 1), here.get(_RESULTS_VERSION, 1)
    if stored_version != version:
        found.append(
            f"they are results of version {_show(stored_version)} and this edgeparts computes "
            f"version {version} of them (what they mean has changed)"
        )
    found += _setting_differences(_settings(there), _settings(here), common_only=False)
    if len(found) > 4:
        found = [*found[:3], f"and {len(found) - 3} more differences"]
    return found


def _read_manifest(manifest: Path, directory: Path) -> dict[str, Any]:
    """A manifest's header, checked: schema, version (1 or :data:`STORE_VERSION`), key."""
    fix = f"{_RESTART.replace('them', 'it')}, or pass a new directory"
    try:
        header = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        msg = f"{manifest} is not readable JSON ({err}); {fix}."
        raise FileFormatError(msg) from err
    if not isinstance(header, dict) or header.get("schema") != STORE_SCHEMA:
        msg = f"{manifest} is not an edgeparts result store manifest; pass another directory."
        raise FileFormatError(msg)
    version = header.get("version")
    if not is_integer(version) or version < 1:
        msg = f"{manifest}: its version is {version!r}, expected an int >= 1; {fix}."
        raise FileFormatError(msg)
    if version > STORE_VERSION:
        msg = f"{manifest} is version {version}, newer than this edgeparts reads: upgrade."
        raise FileFormatError(msg)
    if not isinstance(header.get("key"), dict):
        msg = f"{manifest} has no 'key' object; {fix}."
        raise FileFormatError(msg)
    return header


def _write_manifest(manifest: Path, key: dict[str, Any], **extra: Any) -> None:
    from edgeparts.io.files import write_text_atomic  # lazy: keeps this module light

    header = {"schema": STORE_SCHEMA, "version": STORE_VERSION, "key": key, **extra}
    write_text_atomic(manifest, json.dumps(header, indent=2, sort_keys=True) + "\n")


def _check_adoptable(directory: Path, old: Mapping[str, Any], new: Mapping[str, Any]) -> None:
    differ = _setting_differences(_settings(old), _settings(new), common_only=True)
    if differ:
        msg = (
            f"Cannot adopt {directory}: its results are of other settings ({'; '.join(differ)}); "
            f"{_RESTART}, or pass a new directory."
        )
        raise InputError(msg)
