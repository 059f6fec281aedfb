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

from edgeparts import io, viz
from edgeparts.errors import InputError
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


def check(args: argparse.Namespace) -> None:
    """Validate every argument and path before any work."""
    check_int("--seed", args.seed, low=0)
    check_int("--samples", args.samples, low=2)
    for path in args.files:
        check_input_file(path, "FILE", "edgeparts file")
    if args.object is not None:
        check_input_file(args.object, "--object", "object model file")
        if io.read_header(args.object)["schema"] not in (io.MODEL_SCHEMA, io.LIBRARY_SCHEMA):
            msg = f"Expected --object {args.object} to be one object model file."
            raise InputError(msg)
    else:
        dictionaries = [
            str(path)
            for path in args.files
            if path.suffix.lower() == ".npz"
            and io.read_header(path)["schema"] == io.DICTIONARY_SCHEMA
        ]
        if dictionaries:
            msg = (
                f"{', '.join(dictionaries)} is a part dictionary; give --object MODEL, the "
                "object to align its parts onto."
            )
            raise InputError(msg)
    check_output_file(args.output, force=args.force, suffixes=(".rrd",))
    if args.spawn:
        _viewer()


def run(args: argparse.Namespace) -> int:
    """Replay the files into the recording and print what it holds."""
    check(args)
    console = Console(args)
    exe = _viewer() if args.spawn else None
    counts = viz.replay_files(
        list(args.files), args.output, object_path=args.object, seed=args.seed, samples=args.samples
    )
    summary = ", ".join(f"{n} {kind}" for kind, n in counts.items() if n)
    console.result(f"wrote {args.output} ({summary}); open it with: rerun {args.output}")
    if exe is not None:
        subprocess.Popen([exe, str(args.output)], start_new_session=True)
        console.status(f"opened {args.output} in {exe}")
    console.summary({"output": args.output, "logged": counts, "viewer": exe})
    return 0
