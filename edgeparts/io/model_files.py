"""Object models, libraries and part dictionaries in edgeparts' own ``.npz`` format.

Three versioned, pickle-free file kinds, written atomically by
:func:`~edgeparts.io.files.write_npz_atomic` and validated in full when read:

- ``edgeparts.model`` v1: one :class:`~edgeparts.models.ObjectModel`
  (:func:`save_model`, :func:`load_model`);
- ``edgeparts.library`` v1: an :class:`~edgeparts.models.ObjectLibrary` in one file
  (:func:`save_library`, :func:`load_library`);
- ``edgeparts.dictionary`` v1: a :class:`~edgeparts.models.PartDictionary`
  (:func:`save_dictionary`, :func:`load_dictionary`).

:func:`load_models` gathers model and library files into one library. A file of another
schema, or of a newer version than this edgeparts reads, raises
:class:`~edgeparts.errors.FileFormatError` naming the file and both versions.

Every header holds ``schema``, ``version``, ``units`` (``{"position": "m", "orientation":
"rad"}``) and ``quaternion_order`` (``"wxyz"``). Densities are stored as in
:mod:`edgeparts.io.densities`: a header entry ``{"class", "params", "n_kernels"}`` and three
float64 arrays ``<prefix>positions`` (n, 3) m, ``<prefix>directions`` (n, 3) unit or
``<prefix>quaternions`` (n, 4) unit (w, x, y, z), and ``<prefix>weights`` (n,).

An *object entry* (the model header itself, or one item of a library's ``objects``) holds
``name``, ``frame``, ``n_points``, ``n_grasps``, ``n_failed_grasps``, ``bounding_sphere``
(``{"centre": [x, y, z], "radius": r}``, metres), ``visual``, ``grasps`` and
``failed_grasps`` (density entries, ``null`` when absent) and ``metadata``. Array prefixes:

- model: ``visual_``, ``grasps_``, ``failed_grasps_``;
- library: ``o<i>_visual_``, ``o<i>_grasps_``, ``o<i>_failed_grasps_`` for object i, with
  ``n_objects`` and ``objects`` (a list of object entries) in the header;
- dictionary: ``p<i>_visual_``, ``p<i>_grasps_`` for part i (rank i, best first), with
  ``c``, ``params``, ``n_parts`` and ``parts`` in the header; a part entry holds ``index``,
  ``source``, ``centre`` ([x, y, z] m), ``radius`` (m), ``generality``, ``stderr``,
  ``per_object`` (``{name: [f, stderr]}``), ``n_points``, ``n_grasps``, ``visual`` and
  ``grasps``.

The counts in the headers let ``edgeparts info`` summarise a file from its header alone.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import is_integer
from edgeparts.io.densities import (
    UNITS,
    arrays_from_density,
    check_conventions,
    density_array_names,
    density_from_arrays,
)
from edgeparts.io.files import read_header, read_npz, write_npz_atomic
from edgeparts.models import ObjectLibrary, ObjectModel, Part, PartDictionary, RankedPart

__all__ = [
    "DICTIONARY_SCHEMA",
    "DICTIONARY_VERSION",
    "LIBRARY_SCHEMA",
    "LIBRARY_VERSION",
    "MODEL_SCHEMA",
    "MODEL_VERSION",
    "load_dictionary",
    "load_library",
    "load_model",
    "load_models",
    "save_dictionary",
    "save_library",
    "save_model",
]

MODEL_SCHEMA = "edgeparts.model"
"""The ``schema`` of an object model file written by :func:`save_model`."""
MODEL_VERSION = 1
"""The newest object model file version this edgeparts writes and reads."""
LIBRARY_SCHEMA = "edgeparts.library"
"""The ``schema`` of a library file written by :func:`save_library`."""
LIBRARY_VERSION = 1
"""The newest library file version this edgeparts writes and reads."""
DICTIONARY_SCHEMA = "edgeparts.dictionary"
"""The ``schema`` of a part dictionary file written by :func:`save_dictionary`."""
DICTIONARY_VERSION = 1
"""The newest part dictionary file version this edgeparts writes and reads."""

_MODEL_DENSITIES = ("visual", "grasps", "failed_grasps")
_PART_DENSITIES = ("visual", "grasps")
_SPHERE_RTOL = 1e-9  # the stored bounding sphere must hold the points within this


def _conventions() -> dict[str, Any]:
    return {"units": dict(UNITS), "quaternion_order": "wxyz"}


def _check_type(value: object, cls: type, what: str) -> None:
    if not isinstance(value, cls):
        msg = f"Expected {what} to be a {cls.__name__}, got {type(value).__name__}."
        raise InputError(msg)


# --------------------------------------------------------------------------- writing


def _density_entries(
    owner: Any, names: tuple[str, ...], prefix: str
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    entries: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for name in names:
        density = getattr(owner, name)
        if density is None:
            entries[name] = None
            continue
        entry, stored = arrays_from_density(density, f"{prefix}{name}_")
        entries[name] = entry
        arrays.update(stored)
    return entries, arrays


def _model_entry(model: ObjectModel, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    densities, arrays = _density_entries(model, _MODEL_DENSITIES, prefix)
    centre, radius = model.bounding_sphere
    entry = {
        "name": model.name,
        "frame": model.frame,
        "n_points": model.n_points,
        "n_grasps": model.n_grasps,
        "n_failed_grasps": model.n_failed_grasps,
        "bounding_sphere": {"centre": [float(x) for x in centre], "radius": float(radius)},
        **densities,
        "metadata": dict(model.metadata),
    }
    return entry, arrays


def save_model(path: str | os.PathLike[str], model: ObjectModel) -> Path:
    """Save an object model to an ``edgeparts.model`` v1 file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (conventionally ``*.npz``; used as given).
    model : ObjectModel

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        Not an ObjectModel, or a directory that cannot be written; nothing is written.
    """
    _check_type(model, ObjectModel, "model")
    entry, arrays = _model_entry(model, "")
    header = {"schema": MODEL_SCHEMA, "version": MODEL_VERSION, **_conventions(), **entry}
    return write_npz_atomic(path, arrays, header)


def save_library(path: str | os.PathLike[str], library: ObjectLibrary) -> Path:
    """Save a library to one ``edgeparts.library`` v1 file, atomically.

    Object i's arrays are prefixed ``o<i>_`` (``o0_visual_positions``, ...).

    Parameters
    ----------
    path : str or os.PathLike
    library : ObjectLibrary
        Any library, even an empty one.

    Returns
    -------
    Path
        The path written.
    """
    _check_type(library, ObjectLibrary, "library")
    objects: list[dict[str, Any]] = []
    arrays: dict[str, np.ndarray] = {}
    for i, model in enumerate(library):
        entry, stored = _model_entry(model, f"o{i}_")
        objects.append(entry)
        arrays.update(stored)
    header = {
        "schema": LIBRARY_SCHEMA,
        "version": LIBRARY_VERSION,
        **_conventions(),
        "n_objects": len(objects),
        "objects": objects,
    }
    return write_npz_atomic(path, arrays, header)


def save_dictionary(path: str | os.PathLike[str], dictionary: PartDictionary) -> Path:
    """Save a part dictionary to an ``edgeparts.dictionary`` v1 file, atomically.

    Part i (rank i, best first) has its arrays prefixed ``p<i>_`` (``p0_visual_positions``,
    ``p0_grasps_quaternions``, ...).

    Parameters
    ----------
    path : str or os.PathLike
    dictionary : PartDictionary

    Returns
    -------
    Path
        The path written.
    """
    _check_type(dictionary, PartDictionary, "dictionary")
    parts: list[dict[str, Any]] = []
    arrays: dict[str, np.ndarray] = {}
    for i, ranked in enumerate(dictionary):
        part = ranked.part
        densities, stored = _density_entries(part, _PART_DENSITIES, f"p{i}_")
        parts.append(
            {
                "index": ranked.index,
                "source": part.source,
                "centre": [float(x) for x in part.centre],
                "radius": part.radius,
                "generality": ranked.generality,
                "stderr": ranked.stderr,
                "per_object": {name: list(score) for name, score in ranked.per_object.items()},
                "n_points": part.n_points,
                "n_grasps": part.n_grasps,
                **densities,
            }
        )
        arrays.update(stored)
    header = {
        "schema": DICTIONARY_SCHEMA,
        "version": DICTIONARY_VERSION,
        **_conventions(),
        "c": dictionary.c,
        "params": dict(dictionary.params),
        "n_parts": len(parts),
        "parts": parts,
    }
    return write_npz_atomic(path, arrays, header)


# --------------------------------------------------------------------------- reading


def _get(path: Path, entry: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in entry:
        msg = f"{path}: {where} has no {key!r}."
        raise FileFormatError(msg)
    return entry[key]


def _get_mapping(path: Path, entry: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    value = _get(path, entry, key, where)
    if not isinstance(value, dict):
        msg = f"{path}: {key!r} in {where} is a {type(value).__name__}, expected a JSON object."
        raise FileFormatError(msg)
    return value


def _get_list(path: Path, entry: Mapping[str, Any], key: str, where: str) -> list[Any]:
    value = _get(path, entry, key, where)
    if not isinstance(value, list):
        msg = f"{path}: {key!r} in {where} is a {type(value).__name__}, expected a JSON list."
        raise FileFormatError(msg)
    return value


def _get_count(path: Path, entry: Mapping[str, Any], key: str, where: str) -> int:
    value = _get(path, entry, key, where)
    if not is_integer(value) or value < 0:
        msg = f"{path}: {key!r} in {where} is {value!r}, expected an int >= 0."
        raise FileFormatError(msg)
    return value


def _number(path: Path, value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        msg = f"{path}: {what} is {value!r}, expected a finite number."
        raise FileFormatError(msg)
    return float(value)


def _get_number(path: Path, entry: Mapping[str, Any], key: str, where: str) -> float:
    return _number(path, _get(path, entry, key, where), f"{key!r} in {where}")


def _get_vector(path: Path, entry: Mapping[str, Any], key: str, where: str) -> np.ndarray:
    value = _get(path, entry, key, where)
    if not isinstance(value, list) or len(value) != 3:
        msg = f"{path}: {key!r} in {where} is {value!r}, expected a list of 3 numbers (metres)."
        raise FileFormatError(msg)
    return np.array([_number(path, x, f"{key!r} in {where}") for x in value])


def _as_entry(path: Path, value: object, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        msg = f"{path}: {where} is a JSON {type(value).__name__}, expected an object."
        raise FileFormatError(msg)
    return value


def _load_densities(
    path: Path,
    entry: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    names: tuple[str, ...],
    prefix: str,
    where: str,
    expected: set[str],
) -> dict[str, OrientedPointDensity | PoseDensity | None]:
    """The densities ``names`` of ``entry``, adding their array names to ``expected``."""
    loaded: dict[str, OrientedPointDensity | PoseDensity | None] = {}
    for name in names:
        value = _get(path, entry, name, where)
        if value is None:
            loaded[name] = None
            continue
        density = density_from_arrays(
            path, value, arrays, f"{prefix}{name}_", where=f"the {name!r} entry of {where}"
        )
        wanted = OrientedPointDensity if name == "visual" else PoseDensity
        if not isinstance(density, wanted):
            msg = (
                f"{path}: the {name!r} density of {where} is a {type(density).__name__}, "
                f"expected a {wanted.__name__}."
            )
            raise FileFormatError(msg)
        expected.update(density_array_names(density, f"{prefix}{name}_"))
        loaded[name] = density
    return loaded


def _check_count(path: Path, where: str, key: str, stored: int, actual: int) -> None:
    if stored != actual:
        msg = f"{path}: {where} says {key} = {stored}, but its density holds {actual} kernels."
        raise FileFormatError(msg)


def _n_kernels(density: OrientedPointDensity | PoseDensity | None) -> int:
    return 0 if density is None else int(density.n_kernels_)


def _build(path: Path, where: str, cls: type, **fields: Any) -> Any:
    try:
        return cls(**fields)
    except InputError as err:
        msg = f"{path}: {where} is not a valid {cls.__name__}: {err}"
        raise FileFormatError(msg) from err


def _load_model_entry(
    path: Path,
    entry: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    prefix: str,
    where: str,
    expected: set[str],
) -> ObjectModel:
    name = _get(path, entry, "name", where)
    frame = _get(path, entry, "frame", where)
    metadata = _get_mapping(path, entry, "metadata", where)
    densities = _load_densities(path, entry, arrays, _MODEL_DENSITIES, prefix, where, expected)
    if densities["visual"] is None:
        msg = f"{path}: {where} has no visual density ('visual' is null)."
        raise FileFormatError(msg)
    for key, density_name in (
        ("n_points", "visual"),
        ("n_grasps", "grasps"),
        ("n_failed_grasps", "failed_grasps"),
    ):
        stored = _get_count(path, entry, key, where)
        _check_count(path, where, key, stored, _n_kernels(densities[density_name]))
    model: ObjectModel = _build(
        path,
        where,
        ObjectModel,
        name=name,
        frame=frame,
        metadata=metadata,
        **densities,
    )
    sphere = _get_mapping(path, entry, "bounding_sphere", where)
    centre = _get_vector(path, sphere, "centre", f"the bounding sphere of {where}")
    radius = _get_number(path, sphere, "radius", f"the bounding sphere of {where}")
    distances = np.linalg.norm(model.visual.positions_ - centre, axis=1)
    if radius < 0 or distances.max() > radius * (1 + _SPHERE_RTOL) + 1e-12:
        msg = (
            f"{path}: the bounding sphere of {where} (radius {radius!r} m) does not enclose its "
            f"visual points (the farthest lies {distances.max():.6g} m from its centre)."
        )
        raise FileFormatError(msg)
    return model


def _check_arrays(path: Path, arrays: Mapping[str, np.ndarray], expected: set[str]) -> None:
    unexpected = sorted(set(arrays) - expected)
    if unexpected:
        msg = f"{path}: unexpected arrays {unexpected}."
        raise FileFormatError(msg)


def load_model(path: str | os.PathLike[str]) -> ObjectModel:
    """Load an object model saved by :func:`save_model`, validating everything.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ObjectModel

    Raises
    ------
    FileFormatError
        A missing, truncated or corrupt file; another schema or a newer version; a header
        entry missing or wrong; counts that disagree with the arrays; arrays missing,
        unexpected, of the wrong dtype or shape, non-finite or not unit; values the model
        refuses.
    """
    target = Path(os.fspath(path))
    header, arrays = read_npz(target, MODEL_SCHEMA, MODEL_VERSION)
    check_conventions(target, header)
    expected: set[str] = set()
    model = _load_model_entry(target, header, arrays, "", "its header", expected)
    _check_arrays(target, arrays, expected)
    return model


def load_library(path: str | os.PathLike[str]) -> ObjectLibrary:
    """Load a library saved by :func:`save_library`, validating everything.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    ObjectLibrary

    Raises
    ------
    FileFormatError
        As :func:`load_model`, and ``n_objects`` that disagrees with ``objects`` or names
        that repeat.
    """
    target = Path(os.fspath(path))
    header, arrays = read_npz(target, LIBRARY_SCHEMA, LIBRARY_VERSION)
    check_conventions(target, header)
    n = _get_count(target, header, "n_objects", "its header")
    objects = _get_list(target, header, "objects", "its header")
    if len(objects) != n:
        msg = f"{target}: n_objects is {n}, but the header lists {len(objects)} objects."
        raise FileFormatError(msg)
    expected: set[str] = set()
    models = [
        _load_model_entry(
            target,
            _as_entry(target, entry, f"object {i}"),
            arrays,
            f"o{i}_",
            f"object {i}",
            expected,
        )
        for i, entry in enumerate(objects)
    ]
    _check_arrays(target, arrays, expected)
    library: ObjectLibrary = _build(target, "its library", ObjectLibrary, models=models)
    return library


def load_dictionary(path: str | os.PathLike[str]) -> PartDictionary:
    """Load a part dictionary saved by :func:`save_dictionary`, validating everything.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    PartDictionary

    Raises
    ------
    FileFormatError
        As :func:`load_model`, and ``n_parts`` that disagrees with ``parts``, or parts that
        are not sorted by generality or lie outside their sphere.
    """
    target = Path(os.fspath(path))
    header, arrays = read_npz(target, DICTIONARY_SCHEMA, DICTIONARY_VERSION)
    check_conventions(target, header)
    c = _get_number(target, header, "c", "its header")
    params = _get_mapping(target, header, "params", "its header")
    n = _get_count(target, header, "n_parts", "its header")
    entries = _get_list(target, header, "parts", "its header")
    if len(entries) != n:
        msg = f"{target}: n_parts is {n}, but the header lists {len(entries)} parts."
        raise FileFormatError(msg)
    expected: set[str] = set()
    ranked: list[RankedPart] = []
    for i, value in enumerate(entries):
        where = f"part {i}"
        entry = _as_entry(target, value, where)
        densities = _load_densities(
            target, entry, arrays, _PART_DENSITIES, f"p{i}_", where, expected
        )
        for key, density_name in (("n_points", "visual"), ("n_grasps", "grasps")):
            stored = _get_count(target, entry, key, where)
            _check_count(target, where, key, stored, _n_kernels(densities[density_name]))
        part = _build(
            target,
            where,
            Part,
            source=_get(target, entry, "source", where),
            centre=_get_vector(target, entry, "centre", where),
            radius=_get_number(target, entry, "radius", where),
            **densities,
        )
        per_object = _get_mapping(target, entry, "per_object", where)
        scores = {}
        for name, score in per_object.items():
            what = f"per_object[{name!r}] of {where}"
            if not isinstance(score, list) or len(score) != 2:
                msg = f"{target}: {what} is {score!r}, expected [f, stderr]."
                raise FileFormatError(msg)
            scores[name] = (_number(target, score[0], what), _number(target, score[1], what))
        ranked.append(
            _build(
                target,
                where,
                RankedPart,
                part=part,
                generality=_get_number(target, entry, "generality", where),
                stderr=_get_number(target, entry, "stderr", where),
                per_object=scores,
                index=_get(target, entry, "index", where),
            )
        )
    _check_arrays(target, arrays, expected)
    dictionary: PartDictionary = _build(
        target, "its dictionary", PartDictionary, parts=ranked, c=c, params=params
    )
    return dictionary


def load_models(paths: Iterable[str | os.PathLike[str]]) -> ObjectLibrary:
    """One library of the models in model files and/or library files, in the order given.

    A library file contributes all its objects, in their order. This backs
    ``edgeparts learn MODEL...``.

    Parameters
    ----------
    paths : iterable of str or os.PathLike
        ``edgeparts.model`` and ``edgeparts.library`` files (a single path is accepted too).

    Returns
    -------
    ObjectLibrary

    Raises
    ------
    FileFormatError
        A file that is neither a model nor a library, or that does not load.
    InputError
        Two objects with one name, naming both files.
    """
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    models: list[ObjectModel] = []
    origin: dict[str, Path] = {}
    for path in paths:
        target = Path(os.fspath(path))
        schema = read_header(target)["schema"]
        if schema == MODEL_SCHEMA:
            loaded: list[ObjectModel] = [load_model(target)]
        elif schema == LIBRARY_SCHEMA:
            loaded = list(load_library(target))
        else:
            msg = (
                f"{target} holds schema {schema!r}; expected an object model "
                f"({MODEL_SCHEMA!r}) or a library ({LIBRARY_SCHEMA!r})."
            )
            raise FileFormatError(msg)
        for model in loaded:
            if model.name in origin:
                msg = (
                    f"Object {model.name!r} is in both {origin[model.name]} and {target}; "
                    "object names must be unique in a library (rename one with "
                    "ObjectModel.with_name())."
                )
                raise InputError(msg)
            origin[model.name] = target
        models.extend(loaded)
    return ObjectLibrary(models)
