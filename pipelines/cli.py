"""The ``edgeparts`` command: one thin subcommand per module in ``edgeparts.pipelines.commands``.

Each command module defines ``NAME``, ``HELP``, ``add_arguments(parser)``, ``check(args)``
(every argument validated before any work; ``run`` calls it first) and
``run(args) -> int``. ``main(argv)`` returns the exit code, so it is testable in-process.
The conventions they share (overwrite policy, stdout/stderr, ``--json``, ``--quiet``,
progress, exit codes) are in :mod:`edgeparts.pipelines.commands.common`.
It runs as the console script ``edgeparts``, as ``python -m edgeparts`` and as
``python -m edgeparts.pipelines.cli``; ``edgeparts --version`` prints the installed version.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys
from collections.abc import Sequence

from edgeparts.errors import EdgepartsError, InputError
from edgeparts.pipelines.commands.common import (
    EXIT_STATUS,
    HelpFormatter,
    Parser,
    StdoutClosedError,
    progress_output,
)

__all__ = ["main"]

# Subcommands, in the order --help lists them.
COMMANDS = (
    "demo",
    "generate",
    "calibrate",
    "edges",
    "ingest",
    "simulate",
    "learn",
    "transfer",
    "experiment",
    "info",
    "export",
    "replay",
)


def version() -> str:
    """The installed distribution's version (``importlib.metadata``), or a note if none is."""
    try:
        return importlib.metadata.version("edgeparts")
    except importlib.metadata.PackageNotFoundError:
        return "(version unknown: edgeparts is not installed, only importable)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``edgeparts`` with every subcommand registered."""
    parser = Parser(
        prog="edgeparts",
        description="Learn predictive object parts from grasp exploration and transfer grasps.",
        epilog=f"Example: edgeparts demo --output demo_output\n\n{EXIT_STATUS}",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"edgeparts {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"edgeparts.pipelines.commands.{name}")
        cmd = sub.add_parser(
            name,
            help=module.HELP,
            description=module.__doc__,
            formatter_class=HelpFormatter,
        )
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split("\n")).strip() or type(err).__name__


def _quiet_closed_pipe() -> int:
    """Point stdout at devnull (as the Python docs recommend for SIGPIPE) and return 141,
    the status git's death by SIGPIPE gives in a shell."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # e.g. stdout is not a real file
        pass
    return 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``edgeparts`` with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    0 done, 1 a runtime failure, 2 bad usage or input (argparse's errors exit with 2 via
    SystemExit; ``--help`` and ``--version`` with 0), 130 interrupted, 141 stdout closed.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"edgeparts {args.command}: error:"
    try:
        with progress_output(quiet=bool(getattr(args, "quiet", False))):
            code = int(args._run(args))
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            raise StdoutClosedError from None
        return code
    except StdoutClosedError:  # the reader of our stdout has gone: stop quietly
        return _quiet_closed_pipe()
    except InputError as err:  # FileFormatError too: the user's input
        print(f"{prefix} {_one_line(err)}", file=sys.stderr)
        return 2
    except EdgepartsError as err:
        print(f"{prefix} {_one_line(err)}", file=sys.stderr)
        return 1
    except OSError as err:  # e.g. a full disk or a lost permission while writing
        where = f"{err.filename}: " if err.filename else ""
        print(f"{prefix} {where}{err.strerror or _one_line(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"edgeparts {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
