"""Replay saved files as a rerun recording (.rrd): models, dictionaries, transferred grasps.

Each FILE is an edgeparts model or library (its objects, side by side, with their grasps),
a part dictionary (needs --object: every part aligned onto that object, its search on the
search_step timeline, the grasps it transfers against the object's own and f(p, o) on the
part timeline; with the models it was learned from, also the ranking), a grasps file from
`edgeparts transfer` (the grasps by part, on --object if given) or a density file. The
recording is written to -o (default) and opened in the rerun viewer with --spawn. The
entity paths are listed in docs/replay.md.

Examples:
  edgeparts replay models/mug.npz -o mug.rrd
  edgeparts replay parts.npz models/*.npz --object cone.npz -o parts_on_cone.rrd --spawn
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from edgeparts import io, viz
from edgeparts.density import OrientedPointDensity
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel
from edgeparts.pipelines.commands.common import (
    Console,
    add_common,
    check_input_file,
    check_int,
    check_output_file,
)

NAME = "replay"
HELP = "replay models, dictionaries or grasps as a rerun recording (.rrd)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``edgeparts replay``."""
    parser.add_argument(
        "files", nargs="+", type=Path, metavar="FILE", help="model, library, dictionary or grasps"
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="recording (.rrd)")
    parser.add_argument(
        "--object", type=Path, metavar="MODEL", help="object model to align dictionary parts onto"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0")
    parser.add_argument(
        "--samples", type=int, default=1000, help="Bhattacharyya samples per f(p, o), >= 2"
    )
    parser.add_argument("--spawn", action="store_true", help="open the recording in a viewer")
    add_common(parser)


def _viewer() -> str:
    """The rerun viewer executable, or InputError saying why none can be opened."""
    exe = shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))
    if exe is None:
        msg = "--spawn needs the rerun viewer, but no 'rerun' executable is on PATH; drop --spawn."
        raise InputError(msg)
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        msg = (
            "--spawn needs a display (DISPLAY or WAYLAND_DISPLAY is not set); drop --spawn and "
            "open the .rrd file where a display is available."
        )
        raise InputError(msg)
    return exe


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
    paths: list[Path], output: Path, *, object_path: Path | None, seed: int, samples: int
) -> dict[str, int]:
    """Write the recording of ``paths`` to ``output``; return what was logged, by kind."""
    kinds = _classify(paths)
    target: ObjectModel | None = None
    if object_path is not None:
        loaded = _classify([object_path])["models"]
        if len(loaded) != 1:
            msg = f"Expected --object {object_path} to be one object model file."
            raise InputError(msg)
        target = loaded[0][1]
    if kinds["dictionaries"] and target is None:
        names = ", ".join(str(p) for p, _ in kinds["dictionaries"])
        msg = (
            f"{names} is a part dictionary; give --object MODEL, the object to align its parts "
            "onto."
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
    blueprint = viz.default_blueprint(logs=None)
    with viz.open_rrd(output, key=key, name="replay", blueprint=blueprint) as stream:
        for k, (_, dictionary) in enumerate(kinds["dictionaries"]):
            if target is None:  # refused above
                break
            if models and all(rp.part.source in library for rp in dictionary):
                viz.log_ranking(stream, library, dictionary)
            viz.log_part_alignments(
                stream,
                dictionary,
                target,
                seed=seed,
                n_samples=samples,
                path=f"world/alignment/dictionary_{k}",
            )
        if models and not kinds["dictionaries"]:
            viz.log_library(stream, library)
        for path, grasps in kinds["grasps"]:
            viz.log_transfer(
                stream,
                None if target is None else target.visual,
                grasps,
                path=f"world/grasps/{viz.entity_name(path.stem)}",
            )
        for path, density in kinds["densities"]:
            entity = f"world/densities/{viz.entity_name(path.stem)}"
            if isinstance(density, OrientedPointDensity):
                viz.log_oriented_points(
                    stream, entity, density.positions_, density.directions_, density.weights_
                )
            else:
                viz.log_grasps(stream, entity, density)
    return {kind: len(items) for kind, items in kinds.items()}


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work."""
    check_int("--seed", args.seed, low=0)
    check_int("--samples", args.samples, low=2)
    for path in args.files:
        check_input_file(path, "FILE", "edgeparts file")
    if args.object is not None:
        check_input_file(args.object, "--object", "object model file")
    check_output_file(args.output, force=args.force, suffixes=(".rrd",))
    if args.spawn:
        _viewer()


def run(args: argparse.Namespace) -> int:
    """Replay the files into the recording and print what it holds."""
    check(args)
    console = Console(args)
    exe = _viewer() if args.spawn else None
    counts = replay_files(
        list(args.files), args.output, object_path=args.object, seed=args.seed, samples=args.samples
    )
    summary = ", ".join(f"{n} {kind}" for kind, n in counts.items() if n)
    console.result(f"wrote {args.output} ({summary}); open it with: rerun {args.output}")
    if exe is not None:
        subprocess.Popen([exe, str(args.output)], start_new_session=True)
        console.status(f"opened {args.output} in {exe}")
    console.summary({"output": args.output, "logged": counts, "viewer": exe})
    return 0
