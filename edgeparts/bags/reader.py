"""Read recordings in the edgeparts recording contract through ``rosbags.highlevel.AnyReader``.

:func:`open_recording` opens one or more bags of one storage as a :class:`Recording`.
Stereo frames are paired by header stamp (never bag time) within
``RecordingConfig.stereo_tolerance_ns``. :meth:`Recording.pair_stamps` reads only the
headers, in one pass over both image topics; :meth:`Recording.stereo_pairs` decodes only the
requested pairs, and without a request it is one pass that pairs the frames as they come
(:class:`_PairWindow`) and decodes each pair as it completes. Image messages of the standard
definition are decoded from their bytes (no rosbags deserialisation; raw images as views of
the message where possible); other messages are deserialised from a memoryview (no copy of
the message).

Damage: every error rosbags raises on a corrupt or truncated file (also its internal
assertions) becomes a one-line :class:`~edgeparts.errors.FileFormatError` naming the path,
the last message read before it (topic, bag time) and, for a ROS 1 bag, the damaged chunk's
byte offset. A message that comes out but does not deserialise, whose image is damaged
(:func:`~edgeparts.bags.decode.image_checker`, :func:`~edgeparts.bags.decode.decode_image`),
or that the bag's index lists but a full pass over its topic never yields (an MCAP whose chunk
lost its records, a ROS 1 index pointing at the wrong records) is counted per topic and
skipped: :attr:`Recording.damaged`, :meth:`Recording.damage_report`,
:meth:`Recording.check_damage`.

Message types a bag does not define (ROS 2 bags recorded before Iron define none; a bag may
also lack the definition of one topic's type) are read with a typestore: the one named by
``typestore=`` or ``RecordingConfig.typestore``, else ROS 1 Noetic or ROS 2 Humble, each with
the contract's own ``edgeparts_msgs`` types (:func:`~edgeparts.bags.contract.make_typestore`).
"""

from __future__ import annotations

import contextlib
import math
import os
import sqlite3
import struct
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import rosbags
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as ReaderError1
from rosbags.rosbag2 import ReaderError as ReaderError2
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from edgeparts.bags.contract import (
    GRASP_OUTCOME_TYPE,
    JSON_OUTCOME_TYPE,
    RecordingConfig,
    Storage,
    Trial,
    complete_typestore,
    default_typestore_name,
    make_typestore,
    ns_from_ros_time,
    outcome_from_json,
    parse_typestore,
    wxyz_from_ros_quaternion,
)
from edgeparts.bags.decode import (
    camera_info_from_msg,
    decode_image,
    image_checker,
    image_decoder,
)
from edgeparts.bags.pairing import _PairWindow
from edgeparts.bags.summary import summarize
from edgeparts.bags.tf import TfBuffer
from edgeparts.bags.values import (
    JointStates,
    RecordingSummary,
    StereoPair,
    TopicSummary,
    pair_by_stamp,
)
from edgeparts.camera import CameraInfo, StereoRig
from edgeparts.errors import EdgepartsError, FileFormatError, InputError
from edgeparts.geometry import transform_from_pq

__all__ = ["Recording", "open_recording"]

_DB_ERRORS: tuple[type[BaseException], ...]
try:  # rosbags reads .db3 through apsw (a dependency of rosbags 0.11)
    import apsw

    _DB_ERRORS = (sqlite3.Error, apsw.Error)
except ImportError:  # pragma: no cover - an older rosbags on the stdlib's sqlite3
    _DB_ERRORS = (sqlite3.Error,)
_ROSBAGS_ERRORS = (
    AnyReaderError,
    ReaderError1,
    ReaderError2,
    SerdeError,
    TypesysError,
    *_DB_ERRORS,
    struct.error,
    EOFError,
    OSError,
    KeyError,
    IndexError,
    ValueError,
    RuntimeError,
)

# Raised by rosbags' own code on damaged data (its assertions, ord() of a missing byte, ...):
# file errors only when raised inside rosbags, bugs anywhere else.
_ROSBAGS_INTERNAL = (AssertionError, TypeError, AttributeError, OverflowError, MemoryError)
_ROSBAGS_DIRS = tuple(os.path.join(d, "") for d in rosbags.__path__)  # a namespace package


def _inside_rosbags(err: BaseException) -> bool:
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and tb.tb_frame.f_code.co_filename.startswith(_ROSBAGS_DIRS)


def _is_read_error(err: BaseException) -> bool:
    """True for an exception that reading a damaged bag raises (not a bug of ours)."""
    if isinstance(err, EdgepartsError):
        return False
    if isinstance(err, _ROSBAGS_ERRORS):
        return True
    return isinstance(err, _ROSBAGS_INTERNAL) and _inside_rosbags(err)


def _error_text(err: BaseException, limit: int = 240) -> str:
    """One line describing a read error (rosbags' assertions have no message), cut to about
    ``limit`` characters (rosbags quotes whole message definitions)."""
    text = " ".join(str(err).split()).rstrip(".")
    if len(text) > limit:
        text = text[: limit - 3].rstrip() + "..."
    if isinstance(err, _ROSBAGS_INTERNAL) and _inside_rosbags(err):
        tb = err.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        at = ""
        if tb is not None:
            path = tb.tb_frame.f_code.co_filename
            name = "rosbags/" + next(path[len(d) :] for d in _ROSBAGS_DIRS if path.startswith(d))
            at = f" at {name}:{tb.tb_lineno}"
        detail = f": {text}" if text else ""
        return f"damaged data (rosbags' {type(err).__name__}{at}{detail})"
    return text or type(err).__name__


@dataclass
class _Damage:
    """What could not be read of one topic."""

    unreadable: set[int] = field(default_factory=set)  # bag times (ns) that failed to parse
    missing: int = 0  # listed by the index, never yielded by a full pass (the most of any)
    first: str = ""  # the first failure, for the messages


@dataclass
class _Side:
    """Header stamps of one image topic: unique sorted stamps with their bag times."""

    topic: str
    msgtype: str
    stamps: np.ndarray
    bag_ns: np.ndarray
    n_duplicates: int


# An image message on its way to a pair: (connection, raw bytes, header stamp, bag time).
_Frame = tuple[Connection, bytes, int, int]


@dataclass
class _Pairing:
    left: np.ndarray  # (n,) paired left stamps, sorted
    right: np.ndarray  # (n,) their right stamps
    left_bag: np.ndarray
    right_bag: np.ndarray
    unpaired_left: int
    unpaired_right: int


class Recording:
    """An open recording (one or more bags of one storage); use :func:`open_recording`.

    A context manager: ``with open_recording(path) as rec: ...`` closes the bags at the end.

    Attributes
    ----------
    config : RecordingConfig
    paths : tuple of Path
    storage : Storage
    start_ns, end_ns : int
        Bag times of the first and the last message, nanoseconds (0, 0 when empty).
    typestore : str
        The typestore read with for the types the bag does not define (a
        :data:`~edgeparts.bags.contract.TYPESTORES` name).
    types_from_typestore : tuple of str
        The topic types the bag does not define, read with ``typestore`` (sorted; empty when
        the bag defines every type).
    damaged : dict of str to int
        Damaged messages found so far, per topic (skipped by every reader method); see
        :meth:`damage_report` and :meth:`check_damage`.
    """

    def __init__(
        self,
        paths: Sequence[Path],
        storage: Storage,
        config: RecordingConfig,
        typestore: str | None = None,
    ) -> None:
        self.config = config
        self.paths = tuple(paths)
        self.storage = storage
        self._ros1 = storage.is_ros1
        self._where = ", ".join(str(p) for p in self.paths)
        self._damage: dict[str, _Damage] = {}
        name = typestore or config.typestore or default_typestore_name(storage)
        try:
            fallback = make_typestore(storage, name)
        except InputError as err:
            msg = f"{str(err).rstrip('.')} (reading {self._where})."
            raise InputError(msg) from None
        self.typestore = parse_typestore(name).value
        with self._reading("while opening it: its header, index and message definitions"):
            self._reader = AnyReader(list(self.paths), default_typestore=fallback)
            self._reader.open()
        self._open = True
        try:
            with self._reading():
                self._store, self.types_from_typestore = complete_typestore(
                    self._reader.typestore, self._reader.connections, fallback, ros1=self._ros1
                )
                count = self._reader.message_count
                self.start_ns = int(self._reader.start_time) if count else 0
                self.end_ns = int(self._reader.end_time) - 1 if count else 0
        except BaseException:
            self.close()
            raise
        self._cache: dict[str, Any] = {}

    # ------------------------------------------------------------------------- plumbing

    @contextlib.contextmanager
    def _reading(self, where: str = "") -> Iterator[None]:
        try:
            yield
        except Exception as err:
            if not _is_read_error(err):
                raise
            raise self._file_error(err, where) from err

    def _file_error(self, err: BaseException, where: str = "") -> FileFormatError:
        text = _error_text(err) + (f" ({where})" if where else "")
        return FileFormatError(f"Cannot read the recording {self._where}: {text}.")

    def close(self) -> None:
        """Close the bags (idempotent)."""
        if getattr(self, "_open", False):
            self._open = False
            with contextlib.suppress(Exception):
                self._reader.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]:
        self.close()
        return False

    def __repr__(self) -> str:
        return f"Recording({self._where}, {self.storage.value})"

    def _check_open(self) -> None:
        if not self._open:
            msg = f"The recording {self._where} is closed."
            raise InputError(msg)

    def topic_types(self) -> dict[str, str]:
        """Topic name -> message type (``pkg/msg/Name``) of every topic, without reading
        any message."""
        self._check_open()
        return {c.topic: c.msgtype for c in self._reader.connections}

    def _connections(self, topic: str) -> list[Connection]:
        self._check_open()
        return [c for c in self._reader.connections if c.topic == topic]

    def _messages(
        self, conns: list[Connection], start: int | None = None, stop: int | None = None
    ) -> Generator[tuple[Connection, int, bytes], None, None]:
        """rosbags' messages of ``conns``, with its errors as one-line FileFormatErrors that
        say where they happened. A message of another connection (a damaged ROS 1 index
        points at it) is dropped; a full pass (no start, no stop) that ends records, per
        topic, the messages the index lists but the pass did not yield."""
        if not conns:
            return
        counts = {id(c): 0 for c in conns}
        last: tuple[str, int] | None = None
        stream = self._reader.messages(connections=conns, start=start, stop=stop)
        try:
            while True:
                try:
                    item = next(stream, None)
                except Exception as err:
                    if not _is_read_error(err):
                        raise
                    raise self._stream_error(err, conns, last) from err
                if item is None:
                    break
                key = id(item[0])
                if key not in counts:
                    continue
                counts[key] += 1
                last = (item[0].topic, item[1])
                yield item
        finally:
            stream.close()
        if start is None and stop is None:
            got: dict[str, list[int]] = {}
            for c in conns:
                pair = got.setdefault(c.topic, [0, 0])
                pair[0] += int(c.msgcount)
                pair[1] += counts[id(c)]
            for topic, (listed, read) in got.items():
                if listed > read:
                    d = self._damage.setdefault(topic, _Damage())
                    d.missing = max(d.missing, listed - read)
                    d.first = d.first or f"its index lists {listed}, {read} could be read"

    def _stream_error(
        self, err: BaseException, conns: list[Connection], last: tuple[str, int] | None
    ) -> FileFormatError:
        if last is None:
            topics = ", ".join(sorted({c.topic for c in conns}))
            where = f"before the first message of {topics}"
        else:
            where = f"after the message at bag time {last[1]} ns on {last[0]}"
        chunk = self._damaged_chunk(None if last is None else last[1])
        return self._file_error(err, where + (f"; {chunk}" if chunk else ""))

    def _damaged_chunk(self, after_ns: int | None) -> str:
        """For ROS 1 bags, the first chunk (from bag time ``after_ns`` on) that does not
        decompress: "the chunk at byte N of PATH does not decompress", or ''. A best-effort
        diagnosis on the error path, through rosbags.rosbag1.Reader's chunk table."""
        if not self._ros1:
            return ""
        readers: list[Any] = list(self._reader.readers)
        try:
            for reader in readers:
                tried = 0
                for info in sorted(reader.chunk_infos, key=lambda c: c.pos):
                    if after_ns is not None and info.end_time <= after_ns:
                        continue
                    chunk = reader.chunks[info.pos]
                    reader.bio.seek(chunk.datapos)
                    try:
                        chunk.decompressor(reader.bio.read(chunk.datasize))
                    except Exception:  # any failure to decompress is the damage looked for
                        return f"the chunk at byte {info.pos} of {reader.path} does not decompress"
                    tried += 1
                    if tried == 16:  # bounded work: it is only a diagnosis
                        break
        except Exception:  # rosbags internals of another version: no diagnosis
            return ""
        return ""

    # ------------------------------------------------------------------------- damage

    def _note_unreadable(self, topic: str, bag_ns: int, err: BaseException) -> None:
        d = self._damage.setdefault(topic, _Damage())
        d.unreadable.add(int(bag_ns))
        if not d.first:
            text = " ".join(str(err).split()).rstrip(".")
            text = text.replace(f"Cannot read the recording {self._where}: ", "")
            d.first = f"the message at bag time {bag_ns} ns: {text}"

    def message_counts(self) -> dict[str, int]:
        """Topic name -> the number of messages the bag's index lists (ROS 1 connection
        index, MCAP summary or chunk index, SQLite rows), without reading any message."""
        self._check_open()
        counts: dict[str, int] = {}
        for c in self._reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
        return counts

    @property
    def damaged(self) -> dict[str, int]:
        """Topic name -> number of damaged messages found so far, for the topics with any.

        A message is damaged when it came out of the bag but did not deserialise or its image
        is damaged, or when the bag's index lists it but a full pass over its topic did not
        yield it. Only what has been read counts: :meth:`summary` reads every topic's
        messages (decoding no image), :meth:`stereo_pairs` decodes the images.
        """
        out = {}
        for topic, d in sorted(self._damage.items()):
            n = len(d.unreadable) + d.missing
            if n:
                out[topic] = n
        return out

    def _damage_rows(self) -> list[tuple[str, int, int, str]]:
        """(topic, damaged, listed, first failure) of the damaged topics, worst share first."""
        listed = self.message_counts()
        rows = []
        for topic, n in self.damaged.items():
            total = max(listed.get(topic, 0), n)
            rows.append((topic, n, total, self._damage[topic].first))
        return sorted(rows, key=lambda r: (-r[1] / r[2], r[0]))

    def damage_report(self) -> list[str]:
        """One sentence per damaged topic ("/tf: 3 of 579 messages damaged (the message at
        bag time ... ns: ...)"), the worst share first; empty when nothing is damaged."""
        return [f"{t}: {n} of {total} messages damaged ({first})" for t, n, total, first in
                self._damage_rows()]  # fmt: skip

    def check_damage(self, max_damaged: float) -> None:
        """Raise if more than ``max_damaged`` of any topic's messages are damaged (of what
        has been read so far: see :attr:`damaged`).

        Parameters
        ----------
        max_damaged : float in [0, 1]
            The share of a topic's messages (of those its index lists) that may be damaged.

        Raises
        ------
        InputError
            If ``max_damaged`` is not in [0, 1].
        FileFormatError
            Naming the recording, the worst topic, the counts and its first failure.
        """
        f = float(max_damaged)
        if not 0.0 <= f <= 1.0:
            msg = f"Expected max_damaged in [0, 1] (a fraction of a topic's messages), got {f}."
            raise InputError(msg)
        for topic, n, total, first in self._damage_rows():
            if n > f * total:
                msg = (
                    f"The recording {self._where} is damaged: {n} of {total} messages on "
                    f"{topic} cannot be read ({n / total:.1%}, more than the {f:.1%} allowed; "
                    f"max_damaged= or --max-damaged FRACTION goes on without them): {first}."
                )
                raise FileFormatError(" ".join(msg.split()))

    def _check_type(self, msgtype: str) -> None:
        if msgtype not in self._store.fielddefs:
            msg = (
                f"Cannot read the {msgtype} messages of {self._where}: the bag does not define "
                f"that type and the typestore {self.typestore} has no such type either; name "
                "a typestore that has it (typestore=, the config key typestore, --typestore)."
            )
            raise FileFormatError(msg)

    def _readable(self, topic: str) -> Iterator[tuple[Connection, int, Any]]:
        """The deserialised messages of ``topic`` in one full pass; a message that does not
        deserialise is counted as damaged and skipped. When none deserialises and the type
        came from the typestore (likely the wrong distro's definition), the first failure
        raises instead."""
        conns = self._connections(topic)
        first: FileFormatError | None = None
        ok = 0
        for conn, t, raw in self._messages(conns):
            self._check_type(conn.msgtype)  # a type nobody defines is not damage: raise
            try:
                msg = self._deserialize(raw, conn.msgtype)
            except FileFormatError as err:
                first = first or err
                self._note_unreadable(topic, t, err)
                continue
            ok += 1
            yield conn, t, msg
        if (
            first is not None
            and not ok
            and any(c.msgtype in self.types_from_typestore for c in conns)
        ):
            raise first

    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        # rosbags' CDR deserialiser slices off the 4-byte encapsulation header: on bytes
        # that copies the message, on a memoryview it does not (array fields then view it).
        store = self._store
        self._check_type(msgtype)
        try:
            if self._ros1:
                return store.deserialize_ros1(raw, msgtype)
            return store.deserialize_cdr(memoryview(raw), msgtype)
        except Exception as err:
            # Generated deserialisers fail on damaged bytes in many ways (not inside rosbags'
            # files: their code is generated): all of them are the message's damage.
            if isinstance(err, EdgepartsError) or not isinstance(
                err, _ROSBAGS_ERRORS + _ROSBAGS_INTERNAL
            ):
                raise
            error = self._file_error(err)
            if msgtype in self.types_from_typestore:  # perhaps the wrong distro's definition
                hint = (
                    f" ({msgtype} is not defined in the bag and was read as typestore "
                    f"{self.typestore} defines it; name the recording's distro with "
                    "typestore=, the config key typestore or --typestore)."
                )
                error = FileFormatError(str(error).rstrip(".") + hint)
            raise error from err

    def _missing_topic(self, topic: str, what: str) -> InputError:
        present = ", ".join(sorted(self.topic_types())) or "none"
        msg = f"No {what} topic {topic} in {self._where}; the topics are {present}."
        return InputError(msg)

    # ------------------------------------------------------------------------- topics

    def topics(self) -> list[TopicSummary]:
        """Every topic with its type, message count and bag-time span, sorted by name."""
        if "topics" not in self._cache:
            spans: dict[str, list[int]] = {}
            conns = list(self._reader.connections)
            for conn, t, _ in self._messages(conns):
                s = spans.setdefault(conn.topic, [t, t, 0])
                s[0], s[1], s[2] = min(s[0], t), max(s[1], t), s[2] + 1
            types = self.topic_types()
            self._cache["topics"] = [
                TopicSummary(name, types[name], s[2], s[0], s[1])
                for name, s in sorted(spans.items())
            ]
        return list(self._cache["topics"])

    def image_topic(self, side: str) -> str | None:
        """The image topic of ``"left"`` or ``"right"`` present in the recording: the
        configured one, else ``<configured>/compressed``; None if neither is present."""
        configured = self.config.image_topics()[("left", "right").index(side)]
        types = self.topic_types()
        for topic in (configured, configured + "/compressed"):
            if topic in types:
                return topic
        return None

    # ------------------------------------------------------------------------- cameras

    def _camera_msgs(self) -> tuple[Any, Any]:
        if "cameras" not in self._cache:
            msgs = []
            for topic in self.config.camera_info_topics():
                conns = self._connections(topic)
                if not conns:
                    raise self._missing_topic(topic, "camera_info")
                found: tuple[int, Any] | None = None
                gen = self._messages(conns)
                try:  # the first message that deserialises
                    for conn, t, raw in gen:
                        try:
                            found = (t, self._deserialize(raw, conn.msgtype))
                            break
                        except FileFormatError as err:
                            self._note_unreadable(topic, t, err)
                finally:
                    gen.close()
                if found is None:
                    if topic in self.damaged:
                        msg_ = (
                            f"No readable camera_info message on {topic} in {self._where}: "
                            f"{self._damage[topic].first}."
                        )
                        raise FileFormatError(msg_)
                    raise self._missing_topic(topic, "non-empty camera_info")
                t, msg = found
                info = camera_info_from_msg(msg, source=f"{topic} at {t} ns in {self._where}")
                msgs.append((info, str(msg.header.frame_id).lstrip("/")))
            self._cache["cameras"] = tuple(msgs)
        return self._cache["cameras"]

    def cameras(self) -> tuple[CameraInfo, CameraInfo]:
        """The (left, right) cameras: the first message of each camera_info topic.

        Raises
        ------
        InputError
            If a camera_info topic is missing (naming it and the topics present).
        FileFormatError
            If a camera_info message is invalid.
        """
        (left, _), (right, _) = self._camera_msgs()
        return left, right

    def rig(self) -> StereoRig:
        """The :class:`~edgeparts.camera.StereoRig` of the two cameras."""
        left, right = self.cameras()
        try:
            return StereoRig(left, right)
        except InputError as err:
            msg = f"The camera_info topics of {self._where} are not a stereo rig: {err}"
            raise InputError(msg) from None

    def camera_frame(self) -> str:
        """The camera frame: the left camera_info's ``header.frame_id``."""
        return self._camera_msgs()[0][1]

    # ------------------------------------------------------------------------- stereo

    def _image_topics(self) -> tuple[str, str]:
        """The (left, right) image topics, raising if one is missing."""
        topics = []
        for k, side in enumerate(("left", "right")):
            topic = self.image_topic(side)
            if topic is None:
                raise self._missing_topic(self.config.image_topics()[k], f"{side} image")
            topics.append(topic)
        return topics[0], topics[1]

    def _checker(self, msgtype: str) -> Callable[[bytes, str], int]:
        """``check(raw, source) -> header stamp`` of image messages (no pixels decoded);
        raises FileFormatError for a damaged one (:func:`image_checker`)."""
        checkers = self._cache.setdefault("checkers", {})
        if msgtype not in checkers:
            checkers[msgtype] = image_checker(self._store, msgtype, ros1=self._ros1)
        return checkers[msgtype]

    def _sides(self) -> tuple[_Side, _Side]:
        """The header stamps of both image topics, read in one pass over the two; damaged
        image messages (:meth:`_checker`) are counted and left out."""
        if "sides" not in self._cache:
            topics = self._image_topics()
            conns = [self._connections(t) for t in topics]
            stamps: tuple[list[int], list[int]] = ([], [])
            bags: tuple[list[int], list[int]] = ([], [])
            left_ids = {id(c) for c in conns[0]}
            checks = {id(c): self._checker(c.msgtype) for c in conns[0] + conns[1]}
            for conn, t, raw in self._messages(conns[0] + conns[1]):
                k = 0 if id(conn) in left_ids else 1
                try:
                    stamp = checks[id(conn)](raw, conn.topic)
                except FileFormatError as err:
                    self._note_unreadable(conn.topic, t, err)
                    continue
                stamps[k].append(stamp)
                bags[k].append(t)
            sides = []
            for k in (0, 1):
                s = np.asarray(stamps[k], dtype=np.int64)
                b = np.asarray(bags[k], dtype=np.int64)
                order = np.argsort(s, kind="stable")
                s, b = s[order], b[order]
                unique = np.append(True, s[1:] != s[:-1]) if s.size else np.zeros(0, bool)
                msgtype = conns[k][0].msgtype
                sides.append(_Side(topics[k], msgtype, s[unique], b[unique], int((~unique).sum())))
            self._cache["sides"] = (sides[0], sides[1])
        return self._cache["sides"]

    def _pairing(self) -> _Pairing:
        if "pairing" not in self._cache:
            left, right = self._sides()
            i, j = pair_by_stamp(left.stamps, right.stamps, self.config.stereo_tolerance_ns)
            self._cache["pairing"] = _Pairing(
                left.stamps[i],
                right.stamps[j],
                left.bag_ns[i],
                right.bag_ns[j],
                left.stamps.size - i.size + left.n_duplicates,
                right.stamps.size - j.size + right.n_duplicates,
            )
        return self._cache["pairing"]

    def pair_stamps(self) -> np.ndarray:
        """(n,) int64 sorted header stamps (the left image's) of the stereo pairs, ns.

        Read from the message headers only (no image is decoded), in one pass over both
        image topics. A left and a right frame pair when their stamps are mutual nearest
        within ``config.stereo_tolerance_ns``. Image messages that are damaged as far as
        their structure tells (:func:`~edgeparts.bags.decode.image_checker`) are left out
        and counted in :attr:`damaged`.

        Raises
        ------
        InputError
            If an image topic is missing (naming it and the topics present).
        """
        return self._pairing().left.copy()

    @property
    def unpaired_counts(self) -> tuple[int, int]:
        """(left, right) numbers of image frames left out of any stereo pair."""
        p = self._pairing()
        return p.unpaired_left, p.unpaired_right

    def stereo_pairs(
        self,
        stamps_ns: Sequence[int] | np.ndarray | None = None,
        *,
        progress: Callable[[int, int], object] | None = None,
        select: Callable[[int], bool] | None = None,
    ) -> Iterator[StereoPair]:
        """Decode stereo pairs, in stamp order.

        Without ``stamps_ns``, and unless :meth:`pair_stamps` was called before, this is one
        pass over the two image topics that pairs the frames as they come (a small window
        of not-yet-paired frames, their raw bytes only) and decodes each pair as it
        completes; for a recording whose image messages are in header-stamp order up to a
        few frames it yields the pairs of :meth:`pair_stamps`, and then :meth:`pair_stamps`
        needs no second pass. A frame arriving more than a few frames out of order is
        counted as unpaired. With ``stamps_ns`` (or after :meth:`pair_stamps`), the pairing
        of :meth:`pair_stamps` is used and only the span of the requested pairs is read.

        Parameters
        ----------
        stamps_ns : array_like of shape (m,), int nanoseconds, optional
            Stamps from :meth:`pair_stamps` (default: all of them). Only these are decoded.
        progress : callable, optional
            Called as ``progress(done, total)`` after each yielded pair. In the single
            pass, ``total`` is an upper bound (the smaller image topic's message count, or
            the number of selected pairs known so far) until a last ``progress(done, done)``.
        select : callable, optional
            ``select(stamp_ns) -> bool`` on each pair's stamp: only the pairs it accepts are
            decoded and yielded (default: all).

        Yields
        ------
        StereoPair
            A pair with a damaged image is skipped, and counted in :attr:`damaged`.

        Raises
        ------
        InputError
            If a requested stamp is not a pair stamp or an image topic is missing.
        FileFormatError
            If the bag cannot be read on (naming where).
        """
        if stamps_ns is None and "pairing" not in self._cache:
            return self._stream_pairs(self._image_topics(), progress, select)
        p = self._pairing()
        if stamps_ns is None:
            index = np.arange(p.left.size)
        else:
            want = np.unique(np.asarray(stamps_ns, dtype=np.int64).ravel())
            index = np.searchsorted(p.left, want)
            index = np.clip(index, 0, max(p.left.size - 1, 0))
            bad = (p.left.size == 0) | (p.left[index] != want) if want.size else np.zeros(0, bool)
            if np.any(bad):
                stamp = int(want[np.argmax(bad)])
                msg = f"No stereo pair at {stamp} ns in {self._where}; use pair_stamps()."
                raise InputError(msg)
        if select is not None:
            index = index[[bool(select(int(s))) for s in p.left[index]]]
        return self._decode_pairs(index, progress)

    def _decoder(self, msgtype: str) -> Callable[[bytes, str], tuple[np.ndarray, str]]:
        """``decode(raw, source) -> (image, frame id)`` for image messages of ``msgtype``:
        from the bytes when its definition is the standard one, else deserialised first."""
        decoders = self._cache.setdefault("decoders", {})
        if msgtype not in decoders:
            fast = image_decoder(self._store, msgtype, ros1=self._ros1)

            def slow(raw: bytes, source: str) -> tuple[np.ndarray, str]:
                msg = self._deserialize(raw, msgtype)
                return decode_image(msg, msgtype, source=source), msg.header.frame_id

            decoders[msgtype] = slow if fast is None else fast
        return decoders[msgtype]

    def _stereo_pair(self, left: _Frame, right: _Frame) -> StereoPair | None:
        """The decoded pair, or None when an image is damaged (counted, not raised)."""
        images, frame = [], ""
        for conn, raw, stamp, bag_ns in (left, right):
            source = f"{conn.topic} at {stamp} ns in {self._where}"
            try:
                image, frame_id = self._decoder(conn.msgtype)(raw, source)
            except FileFormatError as err:
                self._note_unreadable(conn.topic, bag_ns, err)
                return None
            images.append(image)
            frame = frame or str(frame_id).lstrip("/")
        return StereoPair(left[2], images[0], images[1], frame, right[2])

    def _stream_pairs(
        self,
        topics: tuple[str, str],
        progress: Callable[[int, int], object] | None,
        select: Callable[[int], bool] | None,
    ) -> Iterator[StereoPair]:
        """The single pass: pair on the fly (a :class:`_PairWindow`), decode each pair."""
        conns = [self._connections(t) for t in topics]
        left_ids = {id(c) for c in conns[0]}
        remaining = [sum(c.msgcount for c in cs) for cs in conns]
        bound = min(remaining)
        window = _PairWindow(self.config.stereo_tolerance_ns)
        checks = {id(c): self._checker(c.msgtype) for c in conns[0] + conns[1]}
        done = skipped = total = 0
        pairs: list[tuple[int, int, int, int]] = []  # (left, right stamps, bag times)
        stream = self._messages(conns[0] + conns[1])
        try:
            while True:
                item = next(stream, None)
                if item is None:
                    decided = window.flush()
                else:
                    conn, t, raw = item
                    side = 0 if id(conn) in left_ids else 1
                    remaining[side] -= 1
                    try:
                        stamp = checks[id(conn)](raw, conn.topic)
                    except FileFormatError as err:
                        self._note_unreadable(conn.topic, t, err)
                        decided = []
                    else:
                        decided = window.add(side, stamp, (conn, raw, stamp, t))
                    if remaining[side] == 0:  # that topic is over: decide what waits
                        decided += window.end(side)
                for ls, lframe, rs, rframe in decided:
                    pairs.append((ls, rs, lframe[3], rframe[3]))
                    if select is not None and not select(ls):
                        skipped += 1
                        continue
                    pair = self._stereo_pair(lframe, rframe)
                    if pair is None:
                        skipped += 1
                        continue
                    yield pair
                    done += 1
                    if progress is not None:
                        total = max(done, bound - skipped)
                        progress(done, total)
                if item is None:
                    break
        finally:
            stream.close()
        if progress is not None and done and total != done:
            progress(done, done)
        if window.exact and "pairing" not in self._cache:
            arr = np.asarray(pairs, dtype=np.int64).reshape(-1, 4)
            self._cache["pairing"] = _Pairing(
                arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], window.unpaired[0],
                window.unpaired[1],
            )  # fmt: skip

    def _decode_pairs(
        self, index: np.ndarray, progress: Callable[[int, int], object] | None
    ) -> Iterator[StereoPair]:
        total = int(index.size)
        if total == 0:
            return
        p = self._pairing()
        topics = self._image_topics()
        want = (
            {int(p.left[k]): n for n, k in enumerate(index)},
            {int(p.right[k]): n for n, k in enumerate(index)},
        )
        start = int(min(p.left_bag[index].min(), p.right_bag[index].min()))
        stop = int(max(p.left_bag[index].max(), p.right_bag[index].max())) + 1
        conns = self._connections(topics[0]) + self._connections(topics[1])
        left_ids = {id(c) for c in self._connections(topics[0])}
        checks = {id(c): self._checker(c.msgtype) for c in conns}
        got: dict[int, list[Any]] = {}  # pair number -> [left, right] _Frame
        nxt = 0
        for conn, t, raw in self._messages(conns, start, stop):
            side = 0 if id(conn) in left_ids else 1
            try:
                stamp = checks[id(conn)](raw, conn.topic)
            except FileFormatError as err:  # was left out of the pairing already
                self._note_unreadable(conn.topic, t, err)
                continue
            n = want[side].get(stamp)
            if n is None or n < nxt:
                continue
            slot = got.setdefault(n, [None, None])
            if slot[side] is None:  # a repeated stamp: the first one counts
                slot[side] = (conn, raw, stamp, t)
            while nxt in got and None not in got[nxt]:
                left, right = got.pop(nxt)
                pair = self._stereo_pair(left, right)
                nxt += 1
                if pair is not None:
                    yield pair
                if progress is not None:
                    progress(nxt, total)

    def survey_stamps(self) -> np.ndarray:
        """(n,) int64 stamps of the survey pairs: those before the first trial's start (all
        pairs when there is no trial), ns."""
        stamps = self.pair_stamps()
        trials = self.trials()
        if not trials:
            return stamps
        return stamps[stamps < min(t.start_ns for t in trials)]

    def trial_view(self, trial: Trial) -> int | None:
        """The stamp (ns) of a trial's view: the last stereo pair with
        ``start_ns <= stamp < close_ns``, or None."""
        stamps = self.pair_stamps()
        inside = stamps[(stamps >= trial.start_ns) & (stamps < trial.close_ns)]
        return int(inside[-1]) if inside.size else None

    # ------------------------------------------------------------------------- tf

    def _tf_edges(self) -> dict[tuple[str, str, bool], tuple[list[int], list[np.ndarray]]]:
        if "tf" not in self._cache:
            edges: dict[tuple[str, str, bool], tuple[list[int], list[np.ndarray]]] = {}
            for static, topic in (
                (False, self.config.tf_topic),
                (True, self.config.tf_static_topic),
            ):
                for _, _, msg in self._readable(topic):
                    for ts in getattr(msg, "transforms", ()):
                        key = (
                            str(ts.header.frame_id).lstrip("/"),
                            str(ts.child_frame_id).lstrip("/"),
                            static,
                        )
                        tr, rot = ts.transform.translation, ts.transform.rotation
                        pq = (tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w)
                        lists = edges.setdefault(key, ([], []))
                        lists[0].append(ns_from_ros_time(ts.header.stamp))
                        lists[1].append(np.asarray(pq, dtype=np.float64))
            self._cache["tf"] = edges
        return self._cache["tf"]

    def tf_buffer(self, max_extrapolation_ns: int = 0) -> TfBuffer:
        """A new :class:`TfBuffer` of the tf and tf_static topics (empty when absent).

        Raises
        ------
        InputError
            If the tf messages do not form a tree (a frame with two parents, a cycle).
        """
        buffer = TfBuffer(max_extrapolation_ns)
        for (parent, child, static), (stamps, pqs) in self._tf_edges().items():
            arr = np.stack(pqs)
            q = wxyz_from_ros_quaternion(arr[:, 3:])
            norm = np.linalg.norm(q, axis=1, keepdims=True)
            if not np.all(np.isfinite(arr)) or np.any(norm < 1e-6):
                msg = f"Expected finite transforms with unit quaternions on tf {parent} -> {child}."
                raise FileFormatError(msg)
            T = transform_from_pq(arr[:, :3], q / norm)
            try:
                buffer.add(parent, child, np.asarray(stamps, np.int64), T, static=static)
            except InputError as err:
                msg = f"{str(err).rstrip('.')} (tf of {self._where})."
                raise InputError(msg) from None
        return buffer

    # ------------------------------------------------------------------------- trials

    def trials(self) -> list[Trial]:
        """The grasp trials from the outcome topic (message or JSON), sorted by close time;
        empty when the topic is absent.

        Raises
        ------
        InputError
            An outcome with close before start, a duplicated trial id, or bad JSON (naming
            the trial or message).
        """
        if "trials" not in self._cache:
            topic = self.config.grasp_outcome_topic
            trials: list[Trial] = []
            for conn, t, msg in self._readable(topic):
                kind = conn.msgtype
                where = f"on {topic} at bag time {t} ns in {self._where}"
                if kind == JSON_OUTCOME_TYPE:
                    trial = outcome_from_json(
                        str(msg.data),
                        stamp_ns=t,
                        default_gripper=self.config.gripper_frame,
                        where=where,
                    )
                elif kind == GRASP_OUTCOME_TYPE:
                    trial = self._trial_from_msg(msg, where)
                else:
                    msg_ = (
                        f"Expected {topic} to hold {GRASP_OUTCOME_TYPE} or {JSON_OUTCOME_TYPE} "
                        f"(JSON), got {kind}."
                    )
                    raise InputError(msg_)
                trials.append(trial)
            ids: dict[int, Trial] = {}
            for trial in trials:
                if trial.trial_id in ids:
                    msg_ = (
                        f"Duplicated trial id {trial.trial_id} on {topic} in {self._where} "
                        f"(objects {ids[trial.trial_id].object_id!r} and {trial.object_id!r})."
                    )
                    raise InputError(msg_)
                ids[trial.trial_id] = trial
            self._cache["trials"] = sorted(trials, key=lambda tr: (tr.close_ns, tr.trial_id))
        return list(self._cache["trials"])

    def _trial_from_msg(self, msg: Any, where: str) -> Trial:
        try:
            return Trial(
                trial_id=int(msg.trial_id),
                object_id=str(msg.object_id),
                success=bool(msg.success),
                quality=float(msg.quality),
                gripper_frame=str(msg.gripper_frame).strip() or self.config.gripper_frame,
                start_ns=ns_from_ros_time(msg.start_time),
                close_ns=ns_from_ros_time(msg.close_time),
                stamp_ns=ns_from_ros_time(msg.header.stamp),
            )
        except InputError as err:
            msg_ = f"{str(err).rstrip('.')} (grasp outcome {where})."
            raise InputError(msg_) from None

    # ------------------------------------------------------------------------- joints

    def joint_states(self) -> JointStates:
        """All joint states (empty when the topic is absent), sorted by header stamp."""
        if "joints" not in self._cache:
            names: list[str] = []
            rows: list[tuple[int, list[str], np.ndarray]] = []
            topic = self.config.joint_states_topic
            for _, _, msg in self._readable(topic):
                these = [str(n) for n in msg.name]
                names += [n for n in these if n not in names]
                rows.append((ns_from_ros_time(msg.header.stamp), these, np.asarray(msg.position)))
            index = {n: k for k, n in enumerate(names)}
            positions = np.full((len(rows), len(names)), math.nan)
            stamps = np.zeros(len(rows), np.int64)
            for r, (stamp, these, pos) in enumerate(rows):
                stamps[r] = stamp
                for n, value in zip(these, pos, strict=False):
                    positions[r, index[n]] = value
            order = np.argsort(stamps, kind="stable")
            self._cache["joints"] = JointStates(stamps[order], tuple(names), positions[order])
        return self._cache["joints"]

    # ------------------------------------------------------------------------- summary
    def summary(self) -> RecordingSummary:
        """A :class:`RecordingSummary`: topics, pairs, trials, frames and, as sentences, what
        is missing for ingestion. Never raises for content problems; it reports them."""
        return summarize(self)


def open_recording(
    paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    config: RecordingConfig | None = None,
    *,
    typestore: str | None = None,
) -> Recording:
    """Open one or more bags of one storage as a :class:`Recording`.

    Parameters
    ----------
    paths : path-like or sequence of path-likes
        ``.bag`` files (ROS 1), ``.mcap`` / ``.db3`` files or ROS 2 bag directories.
    config : RecordingConfig, optional
        Topic and frame names (default :class:`RecordingConfig`).
    typestore : str, optional
        The typestore for the message types the bags do not define (ROS 2 bags recorded
        before Iron define none): a :data:`~edgeparts.bags.contract.TYPESTORES` name such
        as ``"ros2_foxy"``. Default ``config.typestore``, else ``ros1_noetic`` for ROS 1 and
        ``ros2_humble`` for ROS 2. The bag's own definitions always win.

    Raises
    ------
    InputError
        For a missing path, no path, bags of different storages, or an unknown typestore
        (listing the valid ones) or one of the other ROS generation.
    FileFormatError
        For an unreadable or truncated bag, naming the path.
    """
    items = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    if not items:
        msg = "Expected at least one recording path, got none."
        raise InputError(msg)
    resolved = [Path(os.fspath(p)) for p in items]
    storages = [Storage.infer(p) for p in resolved]
    if len(set(storages)) > 1:
        kinds = ", ".join(f"{p} ({s.value})" for p, s in zip(resolved, storages, strict=True))
        msg = f"Expected recordings of one storage, got {kinds}."
        raise InputError(msg)
    cfg = RecordingConfig() if config is None else config
    if not isinstance(cfg, RecordingConfig):
        msg = f"Expected config to be a RecordingConfig, got {type(config).__name__}."
        raise InputError(msg)
    return Recording(resolved, storages[0], cfg, typestore)


def is_recording(path: str | os.PathLike[str]) -> bool:
    """True for a path that names a recording: a ``.bag``, ``.mcap`` or ``.db3`` file (by
    suffix; it need not exist) or a ROS 2 bag directory (one holding ``metadata.yaml``)."""
    path = Path(path)
    return Storage.from_suffix(path) is not None or (path / "metadata.yaml").is_file()


def check_recording(
    path: str | os.PathLike[str],
    name: str = "recording",
    config: RecordingConfig | None = None,
    *,
    read: bool = True,
) -> Path:
    """Return ``path`` if it is a recording that opens; else a one-line error naming it.

    Parameters
    ----------
    path : path-like
        A ``.bag``, ``.mcap`` or ``.db3`` file, or a ROS 2 bag directory.
    name : str
        Names the input in messages (e.g. the flag ``"BAG"`` or ``"--pan"``).
    config : RecordingConfig, optional
        As for :func:`open_recording`.
    read : bool
        Also open it (its header and index are read, in milliseconds).

    Raises
    ------
    InputError
        A folder that is not a ROS 2 bag, another suffix, or a file that does not exist.
    FileFormatError
        A recording that cannot be opened.
    """
    path = Path(path)
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            msg = f"{name} {path} is a folder but not a ROS 2 bag (no metadata.yaml)."
            raise InputError(msg)
    elif Storage.from_suffix(path) is None:
        msg = (
            f"{name} {path} is not a recording: give a ROS 1 .bag, a ROS 2 .mcap or .db3 file, "
            "or a ROS 2 bag folder."
        )
        raise InputError(msg)
    elif not path.is_file():
        msg = f"{name} {path}: no such file; give a recording."
        raise InputError(msg)
    if read:
        with open_recording([path], config):
            pass
    return path
