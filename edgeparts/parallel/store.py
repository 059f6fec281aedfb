"""Checkpoints of finished tasks: :class:`ResultStore` and :func:`adopt_checkpoint`.

A :class:`ResultStore` directory holds ``manifest.json`` (:mod:`edgeparts.parallel.manifest`)
and one ``task-000042.npz`` per finished task, every file written atomically, so that a long
job resumes from what it finished and a rerun on changed inputs is refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.errors import FileFormatError, InputError
from edgeparts.geometry import is_integer
from edgeparts.parallel.manifest import (
    _MANIFEST,
    _RESTART,
    STORE_SCHEMA,
    _check_adoptable,
    _check_key,
    _differences,
    _plain_json,
    _read_manifest,
    _write_manifest,
)

__all__ = ["RESULT_SCHEMA", "RESULT_VERSION", "ResultStore", "adopt_checkpoint"]

#: Schema and version of each task file (``task-000042.npz``) of a :class:`ResultStore`.
RESULT_SCHEMA = "edgeparts.task_result"
RESULT_VERSION = 1

_TASK_FILE = re.compile(r"task-(\d+)\.npz\Z")


class ResultStore:
    """A checkpoint directory of finished task results, one ``.npz`` file per task.

    The directory holds ``manifest.json`` (schema :data:`STORE_SCHEMA`, version
    :data:`STORE_VERSION`, and the run's ``key``) and ``task-000042.npz`` per finished task:
    edgeparts' pickle-free ``.npz`` (schema :data:`RESULT_SCHEMA`) with the task's arrays
    and a JSON ``meta``. Every file is written atomically, so a run killed at any moment
    leaves only whole files; a file that does not read back is treated as not done.

    The key names everything the results depend on, so that a rerun resumes only results
    of the same inputs, code and settings. Two entries are read by name, so that a refusal
    says in plain words what changed:

    - ``"inputs"``: ``{name: digest}``, the :func:`content_digest` of each input's contents
      (e.g. ``{"model 'mug'": model_digest(mug)}``, :func:`edgeparts.models.model_digest`).
      A changed digest is refused as "the contents of input model 'mug' changed since
      these results were written".
    - ``"results_version"``: an int >= 1 (default 1) per job, bumped when the code's
      results change meaning, so that results of older code are not taken for new ones.

    Every other entry is a setting (seed, counts, parameters), named by its path
    (``'transfer.c'``) when it differs.

    Parameters
    ----------
    directory : str or os.PathLike
        Created if missing (with its parents).
    key : mapping of str to JSON values
        The inputs' digests, the results version and the settings that determine the
        results. A directory written with another key is refused, so that results of two
        runs never mix.
    restart : bool, default False
        Discard the results the directory holds (its task files and manifest; other files
        are left alone) and start over with ``key``; :attr:`discarded` says how many.

    Raises
    ------
    InputError
        A key that is not plain JSON (or whose ``inputs`` or ``results_version`` is
        malformed), a directory that cannot be written, one that holds another run's
        results (the message says what changed and how to restart), one written by an
        edgeparts older than input digests (manifest version 1: see
        :func:`adopt_checkpoint`), or ``restart`` on a directory whose ``manifest.json`` is
        not an edgeparts one.
    FileFormatError
        A manifest that is not readable or is of a newer version.
    """

    def __init__(
        self, directory: str | os.PathLike[str], key: Mapping[str, Any], *, restart: bool = False
    ) -> None:
        self._directory = Path(os.fspath(directory))
        self._key = _check_key(key)
        self._discarded = 0
        if not isinstance(restart, bool | np.bool_):
            msg = f"Expected restart as a bool, got {restart!r}."
            raise InputError(msg)
        manifest = self._directory / _MANIFEST
        if restart:
            self._discarded = self._clear(manifest)
        elif manifest.exists():
            self._open(manifest)
            return
        elif self._directory.is_dir() and any(self._task_files()):
            msg = (
                f"{self._directory} holds task results but no {_MANIFEST}, so their settings "
                f"are unknown; {_RESTART}, or pass a new directory."
            )
            raise InputError(msg)
        try:
            self._directory.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            msg = f"Cannot create the result directory {self._directory}: {err.strerror or err}."
            raise InputError(msg) from err
        _write_manifest(manifest, self._key)

    @classmethod
    def open(cls, directory: str | os.PathLike[str]) -> ResultStore:
        """The store in ``directory`` with the key it was written with, to read its results.

        Nothing is checked against any inputs, so a store of any manifest version opens,
        also one written by an older edgeparts.

        Raises
        ------
        InputError
            A directory without ``manifest.json``.
        FileFormatError
            A manifest that is not readable or is of a newer version.
        """
        path = Path(os.fspath(directory))
        manifest = path / _MANIFEST
        if not manifest.is_file():
            msg = f"{path} holds no result store (no {_MANIFEST}); give the folder of a run."
            raise InputError(msg)
        store = cls.__new__(cls)
        store._directory = path
        store._key = _read_manifest(manifest, path)["key"]
        store._discarded = 0
        return store

    @property
    def directory(self) -> Path:
        """The checkpoint directory."""
        return self._directory

    @property
    def key(self) -> dict[str, Any]:
        """The run's settings, as stored in the manifest (a copy)."""
        return json.loads(json.dumps(self._key))  # type: ignore[no-any-return]

    @property
    def discarded(self) -> int:
        """The number of task results that ``restart=True`` deleted (0 without it)."""
        return self._discarded

    def _open(self, manifest: Path) -> None:
        header = _read_manifest(manifest, self._directory)
        stored = header["key"]
        if header["version"] == 1:
            if header.get("adopt") is not True:
                msg = (
                    f"{self._directory} was written by an older edgeparts without input "
                    f"digests, so its results may be of other inputs; {_RESTART}, pass a new "
                    "directory, or, if you are sure its inputs are unchanged, keep them with "
                    "edgeparts.parallel.adopt_checkpoint (docs/parallel.md)."
                )
                raise InputError(msg)
            _check_adoptable(self._directory, stored, self._key)
            _write_manifest(manifest, self._key, adopted_from=stored)
            return
        differences = _differences(stored, self._key)
        if differences:
            msg = (
                f"{self._directory} holds results of another run: {'; '.join(differences)}; "
                f"{_RESTART}, or pass a new directory."
            )
            raise InputError(msg)

    def _clear(self, manifest: Path) -> int:
        """Delete the manifest, the task files and leftover temporary files; count tasks."""
        header: object = None
        with contextlib.suppress(OSError, ValueError):  # unreadable: ours, cut short
            header = json.loads(manifest.read_text(encoding="utf-8"))
        if header is not None and (
            not isinstance(header, dict) or header.get("schema") != STORE_SCHEMA
        ):
            msg = (
                f"{manifest} is not an edgeparts result store manifest; not deleting it: pass "
                "another directory."
            )
            raise InputError(msg)
        tasks = [path for _, path in self._task_files()]
        try:
            for path in [*tasks, *self._directory.glob(".task-*.tmp")]:
                path.unlink(missing_ok=True)
            manifest.unlink(missing_ok=True)
        except OSError as err:
            msg = f"Cannot restart {self._directory}: {err.strerror or err}."
            raise InputError(msg) from err
        return len(tasks)

    def path(self, index: int) -> Path:
        """The file of task ``index``: ``DIRECTORY/task-000042.npz``."""
        if not is_integer(index) or index < 0:
            msg = f"Expected a task index as an int >= 0, got {index!r}."
            raise InputError(msg)
        return self._directory / f"task-{int(index):06d}.npz"

    def _task_files(self) -> Iterator[tuple[int, Path]]:
        with contextlib.suppress(FileNotFoundError):
            for entry in sorted(self._directory.iterdir()):
                match = _TASK_FILE.match(entry.name)
                if match is not None:
                    yield int(match[1]), entry

    def write(
        self, index: int, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None = None
    ) -> Path:
        """Write the result of task ``index`` atomically, replacing any earlier one.

        Parameters
        ----------
        index : int
            The task index, >= 0.
        arrays : mapping of str to ndarray
            The result's arrays, by name (see :func:`edgeparts.io.files.write_npz_atomic`).
        meta : mapping of str to JSON values, optional
            Small values (scores, counts, timings) stored in the file's JSON header.

        Returns
        -------
        Path
            The file written.
        """
        from edgeparts.io.files import write_npz_atomic

        path = self.path(index)
        header = {
            "schema": RESULT_SCHEMA,
            "version": RESULT_VERSION,
            "index": int(index),
            "meta": _plain_json(meta or {}, f"the meta of task {index}"),
        }
        return write_npz_atomic(path, arrays, header)

    def read(self, index: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Read the result of task ``index``: ``(meta, arrays)``.

        Raises
        ------
        FileFormatError
            No such file, or one that is truncated, corrupt or of another task.
        """
        return self._read(index, self.path(index))

    def _read(self, index: int, path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        from edgeparts.io.files import read_npz

        header, arrays = read_npz(path, RESULT_SCHEMA, RESULT_VERSION)
        meta = header.get("meta")
        if header.get("index") != index or not isinstance(meta, dict):
            msg = f"{path}: its header is not that of task {index} (index {header.get('index')!r})."
            raise FileFormatError(msg)
        return meta, arrays

    def _scan(self) -> Iterator[tuple[int, tuple[dict[str, Any], dict[str, np.ndarray]]]]:
        """Yield every readable task result; warn about and remove the unreadable ones."""
        for leftover in self._directory.glob(".task-*.tmp"):  # of writes killed midway
            with contextlib.suppress(OSError):
                leftover.unlink()
        for index, path in self._task_files():
            try:
                yield index, self._read(index, path)
            except FileFormatError as err:
                warnings.warn(
                    f"Removed the unreadable result file {path} ({err}); task {index} will "
                    "run again.",
                    stacklevel=3,
                )
                with contextlib.suppress(OSError):
                    path.unlink()

    def completed(self) -> set[int]:
        """The indices of the tasks whose results are stored and read back.

        A truncated or corrupt task file (a disk that filled up, a copy cut short) counts
        as not done: it is removed with a warning, so that the task runs again. Leftover
        temporary files of interrupted writes are removed too.
        """
        return {index for index, _ in self._scan()}

    def read_all(self) -> dict[int, tuple[dict[str, Any], dict[str, np.ndarray]]]:
        """Every stored result, ``{index: (meta, arrays)}`` in index order.

        Unreadable files are handled as by :meth:`completed`.
        """
        return dict(self._scan())

    def __repr__(self) -> str:
        return f"ResultStore({str(self._directory)!r}, key={self._key!r})"


def adopt_checkpoint(
    directory: str | os.PathLike[str], key: Mapping[str, Any] | None = None
) -> Path:
    """Let a checkpoint of an older edgeparts (no input digests) resume under a new key.

    For long runs checkpointed before keys recorded the inputs' contents (manifest version
    1), when the caller *knows* that the inputs are the same as when they were written:
    nothing here can check that, which is why such directories are refused otherwise. No
    edgeparts command or library function calls this; it is for a person to call, once.

    - With ``key``: the manifest is rewritten to ``key`` now.
    - Without: the manifest is marked for adoption, and the next run that opens the
      directory (rerun the command that wrote it, on the same inputs) takes its own key,
      input digests included. This suits jobs whose key is built inside a library call
      (``edgeparts learn``, ``edgeparts experiment paper-sim``: adopt every folder of
      ``OUTPUT/checkpoints/``).

    Either way the settings that the old key and the new one both have must agree (a
    different seed or bandwidth is still refused); settings only the old key had (counts
    now covered by the digests) and the entries the new key adds (``inputs``,
    ``results_version``, new settings) are accepted. The old key is kept in the manifest as
    ``adopted_from``.

    Parameters
    ----------
    directory : str or os.PathLike
        A :class:`ResultStore` directory with a version-1 manifest.
    key : mapping of str to JSON values, optional
        The key the job now uses (see :class:`ResultStore`).

    Returns
    -------
    Path
        The manifest, rewritten or marked.

    Raises
    ------
    InputError
        No manifest, a manifest that is already current (it needs no adoption), a malformed
        key, or settings that differ from the old key's.
    FileFormatError
        A manifest that is not readable or is of a newer version.
    """
    path = Path(os.fspath(directory))
    manifest = path / _MANIFEST
    if not manifest.is_file():
        msg = f"{path} holds no result store (no {_MANIFEST}); nothing to adopt."
        raise InputError(msg)
    header = _read_manifest(manifest, path)
    if header["version"] != 1:
        msg = (
            f"{manifest} is version {header['version']}: its key records the inputs' digests "
            "already, so it needs no adoption."
        )
        raise InputError(msg)
    if key is None:
        from edgeparts.io.files import write_text_atomic

        marked = {**header, "adopt": True}
        write_text_atomic(manifest, json.dumps(marked, indent=2, sort_keys=True) + "\n")
        return manifest
    new = _check_key(key)
    _check_adoptable(path, header["key"], new)
    _write_manifest(manifest, new, adopted_from=header["key"])
    return manifest
