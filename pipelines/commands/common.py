"""Conventions every ``edgeparts`` subcommand follows, implemented once.

- **Outputs are never replaced silently.** An existing output file, or an output folder
  that already holds what the command writes, is refused before any work unless
  ``--force`` is given (:func:`check_output_file`, :func:`check_output_folder`). Resuming
  a checkpointed job into its own checkpoint or output folder is not an overwrite.
- **Arguments are checked before any work**, each command in one ``check(args)``, with
  one-line :class:`~edgeparts.errors.InputError` messages that name the flag and what is
  valid (:func:`check_int`, :func:`check_float`, :func:`check_input_file`).
- **stdout holds results, stderr status and progress** (:class:`Console`): ``--json``
  replaces the readable results by one JSON object, ``--quiet`` silences status and
  progress (warnings and errors stay).
- **Progress**: tqdm bars on a terminal; when stderr is not a terminal (a log file, a CI
  job) a bar that runs longer than :data:`PROGRESS_INTERVAL` seconds prints one plain line
  every that many seconds, and a last one when done (:func:`log_progress`); nothing with
  ``--quiet``. While a command runs, :func:`progress_output` makes every bar the library
  makes (:func:`edgeparts.progress.progress_bar`) one of these, with
  :func:`edgeparts.progress.use_progress`; :meth:`Console.progress` makes them for the
  commands themselves. The environment variable ``EDGEPARTS_PROGRESS_INTERVAL`` (seconds)
  overrides the interval.
- **Help**: :class:`HelpFormatter` keeps descriptions as written and shows each option's
  default; :class:`Parser` reports usage errors in one line.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import glob
import json
import math
import numbers
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.errors import InputError
from edgeparts.progress import (
    ProgressBar,
    ProgressFactory,
    SilentProgress,
    tqdm_progress,
    use_progress,
)

__all__ = [
    "EXIT_STATUS",
    "PROGRESS_INTERVAL",
    "Console",
    "HelpFormatter",
    "Parser",
    "StdoutClosedError",
    "add_common",
    "add_parallel",
    "check_float",
    "check_input_file",
    "check_int",
    "check_output_file",
    "check_output_folder",
    "check_parallel",
    "log_progress",
    "progress_output",
]

#: Seconds between two progress lines when stderr is not a terminal (and before the first).
PROGRESS_INTERVAL = 10.0
PROGRESS_INTERVAL_VARIABLE = "EDGEPARTS_PROGRESS_INTERVAL"

FORCE_HELP = (
    "replace existing outputs; without it an existing output is an error, reported before any work"
)
QUIET_HELP = "no status lines and no progress on stderr (warnings and errors stay)"
JSON_HELP = "print the results as one JSON object on stdout, and nothing else there"
WORKERS_HELP = "local processes, >= 1"
SCHEDULER_HELP = (
    "Dask scheduler: HOST:PORT, tcp:// or tls://HOST:PORT, or a scheduler file PATH.json "
    "(overrides --workers)"
)

#: The exit codes of ``edgeparts``, for the top-level --help.
EXIT_STATUS = """\
Exit status: 0 done; 1 a runtime failure (e.g. an output that cannot be written);
2 bad usage or input (a wrong argument, an existing output without --force, a missing or
unreadable file); 130 interrupted (Ctrl-C; checkpointed commands resume when rerun);
141 stdout closed early (e.g. piped into head), quietly, as git does.
Results go to stdout (--json: one JSON object), status and progress to stderr (--quiet
silences them). No command overwrites an existing output unless given --force."""


# ------------------------------------------------------------------------------ parsing


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs as written; every option's default shown in its help.

    The default is appended as ``(default X)`` unless the help already says "default", the
    option has none (None, False, a flag) or it is positional.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            not action.option_strings
            or "default" in text.lower()
            or default is None
            or default is False
            or default is True
            or default == argparse.SUPPRESS
            or action.nargs == 0
        ):
            return action.help
        shown = (
            " ".join(str(v) for v in default) if isinstance(default, list | tuple) else str(default)
        )
        return f"{text} (default {shown.replace('%', '%%')})"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit code 2)."""

    def error(self, message: str) -> Any:  # argparse's signature returns NoReturn
        """Print ``PROG: error: MESSAGE (see PROG --help)`` and exit with code 2."""
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def add_common(
    parser: argparse.ArgumentParser,
    *,
    force: bool = True,
    quiet: bool = True,
    json_output: bool = True,
) -> None:
    """Add the shared options: ``--force``, ``--quiet`` and ``--json``, as requested."""
    if force:
        parser.add_argument("--force", action="store_true", help=FORCE_HELP)
    if quiet:
        parser.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
    if json_output:
        parser.add_argument("--json", action="store_true", help=JSON_HELP)


def add_parallel(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers N`` (local processes, default 1) and ``--scheduler ADDRESS`` (a Dask
    cluster), what every command that runs tasks in parallel takes (docs/parallel.md);
    :func:`check_parallel` validates them."""
    parser.add_argument("--workers", type=int, default=1, help=WORKERS_HELP)
    parser.add_argument("--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP)


# ------------------------------------------------------------------------------ checks


def check_int(flag: str, value: object, *, low: int, high: int | None = None) -> int:
    """Return ``value`` if it is an int in [low, high]; else InputError naming ``flag``."""
    ok = (
        isinstance(value, numbers.Integral)
        and not isinstance(value, bool)
        and low <= int(value)
        and (high is None or int(value) <= high)
    )
    if not ok:
        valid = f">= {low}" if high is None else f"in {low}..{high}"
        msg = f"Expected {flag} {valid}, got {value}."
        raise InputError(msg)
    return int(value)  # type: ignore[call-overload]


def check_float(
    flag: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    inclusive: bool = False,
    unit: str = "",
) -> float:
    """Return ``value`` as a float if it is finite and above ``low`` (at least, with
    ``inclusive``) and at most ``high``; else InputError naming ``flag`` and the range."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = math.nan
    ok = math.isfinite(number)
    if low is not None:
        ok = ok and (number >= low if inclusive else number > low)
    if high is not None:
        ok = ok and number <= high
    if not ok:
        parts = []
        if low is not None:
            parts.append(f"{'>=' if inclusive else '>'} {low:g}")
        if high is not None:
            parts.append(f"<= {high:g}")
        valid = "a finite number" + (" " + " and ".join(parts) if parts else "")
        msg = f"Expected {flag} to be {valid}{f' ({unit})' if unit else ''}, got {value}."
        raise InputError(msg)
    return number


def check_parallel(args: argparse.Namespace) -> None:
    """Validate the options of :func:`add_parallel`: ``--workers`` >= 1 and the form of
    ``--scheduler`` (a scheduler file must exist; nothing is contacted)."""
    from edgeparts.parallel import check_scheduler

    check_int("--workers", args.workers, low=1)
    check_scheduler(args.scheduler)


def check_input_file(path: Path, flag: str, what: str = "file") -> Path:
    """Return ``path`` if it is an existing file; else InputError naming ``flag``."""
    if path.is_dir():
        msg = f"{flag} {path} is a folder; give a {what}."
        raise InputError(msg)
    if not path.is_file():
        msg = f"{flag} {path}: no such file; give a {what}."
        raise InputError(msg)
    return path


def _check_parent(path: Path, flag: str) -> None:
    parent = path.parent
    if not parent.exists():
        msg = f"Cannot write {flag} {path}: folder {parent} does not exist."
        raise InputError(msg)
    if not parent.is_dir():
        msg = f"Cannot write {flag} {path}: {parent} is not a folder."
        raise InputError(msg)


def check_output_file(
    path: Path,
    *,
    force: bool,
    flag: str = "-o",
    suffixes: Iterable[str] | None = None,
    folder_ok: Callable[[Path], bool] | None = None,
) -> Path:
    """Check an output file before any work: the overwrite policy for files.

    Parameters
    ----------
    path : Path
        The file the command will write.
    force : bool
        ``--force``: an existing file may be replaced.
    flag : str
        The option that named it, for messages.
    suffixes : iterable of str, optional
        The suffixes it may have (lower case, with the dot), e.g. ``(".npz",)``.
    folder_ok : callable, optional
        For outputs that may be folders (a ROS 2 bag): ``folder_ok(path)`` says whether an
        existing folder is one this command writes (then it counts as an existing output).

    Raises
    ------
    InputError
        A wrong suffix, a parent folder that does not exist, an existing folder where a
        file is expected, or an existing output without ``force``.
    """
    allowed = tuple(suffixes or ())
    if allowed and path.suffix.lower() not in allowed:
        msg = f"Expected {flag} to end in {' or '.join(allowed)}, got {path}."
        raise InputError(msg)
    _check_parent(path, flag)
    if path.is_dir() and not (folder_ok is not None and folder_ok(path)):
        msg = f"Cannot write {flag} {path}: it is an existing folder; give a file path."
        raise InputError(msg)
    if (path.exists() or path.is_symlink()) and not force:
        msg = f"Refusing to overwrite the existing {path} ({flag}); pass --force to replace it."
        raise InputError(msg)
    return path


def check_output_folder(
    path: Path,
    *,
    force: bool,
    flag: str = "-o",
    outputs: Iterable[str] | None = None,
    resume: str | None = None,
) -> Path:
    """Check an output folder before any work: the overwrite policy for folders.

    Parameters
    ----------
    path : Path
        The folder the command writes into (created by the command if missing).
    force : bool
        ``--force``: outputs already in the folder may be replaced.
    flag : str
        The option that named it, for messages.
    outputs : iterable of str, optional
        Glob patterns, relative to the folder, of what the command writes; an existing
        match is an existing output. Default: anything in the folder is.
    resume : str, optional
        A name in the folder that marks a checkpointed run of this command (e.g.
        ``"checkpoints"``): when it exists the run resumes, which is not an overwrite.

    Raises
    ------
    InputError
        A file where the folder should be, a parent folder that does not exist, or a folder
        already holding outputs, without ``force`` (and without ``resume``'s marker).
    """
    if path.exists() and not path.is_dir():
        msg = f"{flag} {path} is a file; give a folder."
        raise InputError(msg)
    if not path.exists():
        _check_parent(path, flag)
        return path
    if force or (resume is not None and (path / resume).exists()):
        return path
    if outputs is None:
        found = sorted(p.name for p in path.iterdir())
    else:
        found = sorted(
            {
                Path(p).name
                for pattern in outputs
                for p in glob.glob(glob.escape(str(path)) + "/" + pattern)
            }
        )
    if found:
        more = f" and {len(found) - 1} more" if len(found) > 1 else ""
        msg = (
            f"Refusing to overwrite the outputs in {path} ({flag}): it holds {found[0]}{more}; "
            "pass --force to replace them, or give another folder."
        )
        raise InputError(msg)
    return path


# ------------------------------------------------------------------------------ printing


def _plain(value: Any) -> Any:
    """``value`` as plain JSON: numpy scalars and arrays, paths, tuples, sets; NaN -> null."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        items = sorted(value) if isinstance(value, set | frozenset) else value
        return [_plain(v) for v in items]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


class StdoutClosedError(Exception):
    """stdout is a pipe whose reader has gone (``edgeparts info x | head -1``)."""


def _write_stdout(text: str) -> None:
    try:
        print(text, flush=True)
    except BrokenPipeError:
        raise StdoutClosedError from None


class Console:
    """Where a command's lines go.

    Results (tables, "wrote PATH" lines) go to stdout, unless ``--json`` was given: then
    :meth:`summary` prints one JSON object there and nothing else does. Status lines go to
    stderr unless ``--quiet``; warnings always do.
    """

    def __init__(self, args: argparse.Namespace) -> None:
        self.json = bool(getattr(args, "json", False))
        self.quiet = bool(getattr(args, "quiet", False))

    def result(self, text: str) -> None:
        """A line (or lines) of results, on stdout; nothing with --json."""
        if not self.json:
            _write_stdout(text)

    def status(self, text: str) -> None:
        """A status line on stderr; nothing with --quiet."""
        if not self.quiet:
            print(text, file=sys.stderr, flush=True)

    def warn(self, text: str) -> None:
        """A warning on stderr, even with --quiet."""
        print(text, file=sys.stderr, flush=True)

    @property
    def log(self) -> Callable[[str], None] | None:
        """:meth:`status` as a ``log(line)`` callback for library calls, None if quiet."""
        return None if self.quiet else self.status

    def progress(self, total: int | None, desc: str, unit: str = "it") -> ProgressBar:
        """A bar on stderr: on a terminal a tqdm bar, elsewhere a line every
        :data:`PROGRESS_INTERVAL` seconds (:func:`log_progress`), nothing with --quiet.
        Close it when done."""
        factory: ProgressFactory = SilentProgress if self.quiet else log_progress
        return factory(total=total, desc=desc, unit=unit, initial=0)

    def progress_factory(self, unit: str = "it") -> Callable[[str, int], Callable[[], None]] | None:
        """A ``progress(description, total) -> tick`` factory of :meth:`progress` bars (each
        closes itself at its total), or None with --quiet: what library calls that report
        progress through a callback take."""
        if self.quiet:
            return None

        def make(description: str, total: int) -> Callable[[], None]:
            bar = self.progress(total, description, unit)
            done = 0

            def tick() -> None:
                nonlocal done
                bar.update(1)
                done += 1
                if done >= total:
                    bar.close()

            return tick

        return make

    def summary(self, obj: Mapping[str, Any]) -> None:
        """With --json, print ``obj`` as one JSON object on stdout."""
        if self.json:
            _write_stdout(json.dumps(_plain(obj), indent=2, allow_nan=False))


# ------------------------------------------------------------------------------ progress


def progress_interval() -> float:
    """:data:`PROGRESS_INTERVAL`, or the seconds in ``$EDGEPARTS_PROGRESS_INTERVAL`` (>= 0)."""
    text = os.environ.get(PROGRESS_INTERVAL_VARIABLE)
    try:
        value = float(text) if text is not None else PROGRESS_INTERVAL
    except ValueError:
        return PROGRESS_INTERVAL
    return value if math.isfinite(value) and value >= 0 else PROGRESS_INTERVAL


def _is_terminal(stream: object) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if callable(isatty) else False
    except (OSError, ValueError):
        return False


@functools.cache
def _log_progress_class() -> type:
    """The log-line tqdm class of :func:`log_progress`, made on first use (tqdm imports
    slowly)."""
    from tqdm import std

    class LogProgress(std.tqdm):  # type: ignore[misc]
        """tqdm that, where a bar would hide (``disable=None`` and the output is not a
        terminal), prints a plain line every :func:`progress_interval` seconds once it has
        run that long, and a last line when it closes if it printed any."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            stream = kwargs.get("file") or sys.stderr
            self._lines = kwargs.get("disable", False) is None and not _is_terminal(stream)
            self._shown: float | None = None
            if self._lines:
                total = kwargs.get("total")
                interval = progress_interval()
                kwargs.update(
                    disable=False,
                    mininterval=interval,
                    delay=interval,
                    miniters=1,
                    leave=False,
                    dynamic_ncols=False,
                    file=stream,
                )
                kwargs.setdefault(
                    "bar_format",
                    "{desc}: {n_fmt}/{total_fmt} ({percentage:.0f}%), {elapsed} elapsed, "
                    "{remaining} left"
                    if total
                    else "{desc}: {n_fmt} done, {elapsed} elapsed",
                )
            super().__init__(*args, **kwargs)

        def display(self, msg: str | None = None, pos: int | None = None) -> bool:
            if not self._lines:
                return bool(super().display(msg, pos))
            if msg == "":
                return False
            self.fp.write((str(self) if msg is None else msg) + "\n")
            self.fp.flush()
            self._shown = self.n
            return True

        def close(self) -> None:
            shown = self._shown
            if self._lines and not self.disable and shown is not None and shown != self.n:
                with contextlib.suppress(OSError, ValueError):
                    self.display()
            super().close()

    return LogProgress


def log_progress(*, total: int | None, desc: str, unit: str, initial: int = 0) -> ProgressBar:
    """The CLI's progress factory (:class:`edgeparts.progress.ProgressFactory`): a bar on
    stderr that is a tqdm bar on a terminal and, where stderr is not one, a plain line every
    :func:`progress_interval` seconds once it has run that long and a last line when done."""
    return tqdm_progress(
        total=total, desc=desc, unit=unit, initial=initial, bar_class=_log_progress_class()
    )


@contextlib.contextmanager
def progress_output(*, quiet: bool) -> Iterator[None]:
    """While a command runs, make every bar of the library follow the CLI's convention.

    The library makes its bars with :func:`edgeparts.progress.progress_bar`; for the
    duration of the block (in this thread) they are :func:`log_progress` bars, or with
    ``quiet`` :class:`~edgeparts.progress.SilentProgress` ones, and the previous factory is
    restored after (:func:`edgeparts.progress.use_progress`).
    """
    with use_progress(SilentProgress if quiet else log_progress):
        yield
