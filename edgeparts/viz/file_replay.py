"""Replays of saved edgeparts files: models, libraries, dictionaries, grasps and densities.

:func:`replay_files` sorts files by their schema, loads them and logs each kind with the
replays of :mod:`edgeparts.viz.replay` into one recording (what ``edgeparts replay`` writes).
Private; the public names are re-exported by :mod:`edgeparts.viz`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from edgeparts import io
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel
from edgeparts.viz.recording import (
    default_blueprint,
    entity_name,
    log_grasps,
    log_oriented_points,
    open_rrd,
)
from edgeparts.viz.replay import log_library, log_part_alignments, log_ranking, log_transfer

__all__ = ["replay_files"]


def _classify(paths: list[Path]) -> dict[str, list[tuple[Path, Any]]]:
    kinds: dict[str, list[tuple[Path, Any]]] = {
        "models": [],
        "dictionaries": [],
        "grasps": [],
        "densities": [],
    }
    for path in paths:
        if not path.is_file():
            msg = f"{path}: no such file; give edgeparts model, dictionary or grasps files."
            raise InputError(msg)
        if path.suffix.lower() != ".npz":
            msg = (
                f"{path}: unknown file type {path.suffix or '(no suffix)'!r}; replay reads "
                "edgeparts .npz files (models, libraries, dictionaries, grasps, densities)."
            )
            raise InputError(msg)
        schema = io.read_header(path)["schema"]
        if schema == io.MODEL_SCHEMA:
            kinds["models"].append((path, io.load_model(path)))
        elif schema == io.LIBRARY_SCHEMA:
            kinds["models"].extend((path, m) for m in io.load_library(path))
        elif schema == io.DICTIONARY_SCHEMA:
            kinds["dictionaries"].append((path, io.load_dictionary(path)))
        elif schema == io.GRASPS_SCHEMA:
            header, arrays = io.read_npz(path, io.GRASPS_SCHEMA, io.GRASPS_VERSION)
            kinds["grasps"].append((path, {**arrays, "part_weights": header["part_weights"]}))
        elif schema == io.DENSITY_SCHEMA:
            kinds["densities"].append((path, io.load_density(path)))
        else:
            msg = (
                f"{path} holds {schema!r}; replay reads models, libraries, dictionaries, grasps "
                "and densities."
            )
            raise InputError(msg)
    return kinds


def replay_files(
    paths: list[Path] | list[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    *,
    object_path: str | os.PathLike[str] | None = None,
    seed: int = 0,
    samples: int = 1000,
) -> dict[str, int]:
    """Write a rerun recording of saved edgeparts files to ``output``.

    Parameters
    ----------
    paths : sequence of path
        ``.npz`` files: models and libraries (their objects, side by side, with their
        grasps), part dictionaries (each part aligned onto ``object_path``, its search on
        the ``search_step`` timeline and f(p, o) on the ``part`` timeline; with the models
        it was learned from among ``paths``, also the ranking), grasps files of ``edgeparts
        transfer`` (the grasps by part, on ``object_path`` if given) and densities.
    output : path
        The recording (``.rrd``), written atomically.
    object_path : path, optional
        An object model file: what dictionaries are aligned onto (needed with one).
    seed : int
        Seed of the alignments' random generator.
    samples : int
        Monte Carlo samples per f(p, o).

    Returns
    -------
    dict of str to int
        How many items of each kind (models, dictionaries, grasps, densities) were logged.

    Raises
    ------
    InputError
        A missing or unknown file, a dictionary without ``object_path``, an
        ``object_path`` that is not one model, or two models of one name.
    """
    paths = [Path(p) for p in paths]
    object_path = None if object_path is None else Path(object_path)
    kinds = _classify(paths)
    target: ObjectModel | None = None
    if object_path is not None:
        loaded = _classify([object_path])["models"]
        if len(loaded) != 1:
            msg = f"Expected object_path {object_path} to be one object model file."
            raise InputError(msg)
        target = loaded[0][1]
    if kinds["dictionaries"] and target is None:
        names = ", ".join(str(p) for p, _ in kinds["dictionaries"])
        msg = (
            f"{names} is a part dictionary; give object_path, the object model to align its "
            "parts onto."
        )
        raise InputError(msg)
    models = [m for _, m in kinds["models"]]
    library = ObjectLibrary(models)  # checks that names are unique
    key = {
        "command": "replay",
        "files": [p.name for p in paths],
        "object": None if object_path is None else object_path.name,
        "seed": seed,
        "samples": samples,
    }
    blueprint = default_blueprint(logs=None)
    with open_rrd(output, key=key, name="replay", blueprint=blueprint) as stream:
        for k, (_, dictionary) in enumerate(kinds["dictionaries"]):
            if target is None:  # refused above
                break
            if models and all(rp.part.source in library for rp in dictionary):
                log_ranking(stream, library, dictionary)
            log_part_alignments(
                stream,
                dictionary,
                target,
                seed=seed,
                n_samples=samples,
                path=f"world/alignment/dictionary_{k}",
            )
        if models and not kinds["dictionaries"]:
            log_library(stream, library)
        for path, grasps in kinds["grasps"]:
            log_transfer(
                stream,
                None if target is None else target.visual,
                grasps,
                path=f"world/grasps/{entity_name(path.stem)}",
            )
        for path, density in kinds["densities"]:
            entity = f"world/densities/{entity_name(path.stem)}"
            if isinstance(density, OrientedPointDensity):
                log_oriented_points(
                    stream, entity, density.positions_, density.directions_, density.weights_
                )
            else:
                log_grasps(stream, entity, density)
    return {kind: len(items) for kind, items in kinds.items()}
