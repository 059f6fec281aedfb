"""Read recordings in the edgeparts recording contract through ``rosbags.highlevel.AnyReader``.

:func:`open_recording` opens one or more bags of one storage as a :class:`Recording`.
Stereo frames are paired by header stamp (never bag time) within
``RecordingConfig.stereo_tolerance_ns``; the pairing reads only the headers, and
:meth:`Recording.stereo_pairs` decodes only the requested pairs. Every error rosbags raises
on a corrupt or truncated file becomes a one-line :class:`~edgeparts.errors.FileFormatError`
naming the path.
"""

from __future__ import annotations

import contextlib
import math
import os
import sqlite3
import struct
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as ReaderError1
from rosbags.rosbag2 import ReaderError as ReaderError2
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from edgeparts._bags_contract import (
    GRASP_OUTCOME_TYPE,
    JSON_OUTCOME_TYPE,
    RecordingConfig,
    Storage,
    Trial,
    ns_from_ros_time,
    outcome_from_json,
    wxyz_from_ros_quaternion,
)
from edgeparts._bags_decode import camera_info_from_msg, decode_image
from edgeparts._bags_summary import summarize
from edgeparts._bags_tf import TfBuffer
from edgeparts._bags_values import (
    JointStates,
    RecordingSummary,
    StereoPair,
    TopicSummary,
    header_stamp,
    pair_by_stamp,
)
from edgeparts.camera import CameraInfo, StereoRig
from edgeparts.errors import EdgepartsError, FileFormatError, InputError
from edgeparts.geometry import transform_from_pq

__all__ = ["Recording", "open_recording"]
_ROSBAGS_ERRORS = (
    AnyReaderError,
    ReaderError1,
    ReaderError2,
    SerdeError,
    TypesysError,
    sqlite3.Error,
    struct.error,
    EOFError,
    OSError,
    KeyError,
    IndexError,
    ValueError,
    RuntimeError,
)


@dataclass
class _Side:
    """Header stamps of one image topic: unique sorted stamps with their bag times."""

    topic: str
    msgtype: str
    stamps: np.ndarray
    bag_ns: np.ndarray
    n_duplicates: int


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
    """

    def __init__(self, paths: Sequence[Path], storage: Storage, config: RecordingConfig) -> None:
        self.config = config
        self.paths = tuple(paths)
        self.storage = storage
        self._ros1 = storage.is_ros1
        self._where = ", ".join(str(p) for p in self.paths)
        with self._reading():
            self._reader = AnyReader(list(self.paths))
            self._reader.open()
        self._open = True
        with self._reading():
            count = self._reader.message_count
            self.start_ns = int(self._reader.start_time) if count else 0
            self.end_ns = int(self._reader.end_time) - 1 if count else 0
        self._cache: dict[str, Any] = {}

    # ------------------------------------------------------------------------- plumbing

    @contextlib.contextmanager
    def _reading(self) -> Iterator[None]:
        try:
            yield
        except EdgepartsError:
            raise
        except _ROSBAGS_ERRORS as err:
            text = " ".join(str(err).split()) or type(err).__name__
            msg = f"Cannot read the recording {self._where}: {text.rstrip('.')}."
            raise FileFormatError(msg) from err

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
        if not conns:
            return
        with self._reading():
            yield from self._reader.messages(connections=conns, start=start, stop=stop)

    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        with self._reading():
            return self._reader.deserialize(raw, msgtype)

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
                gen = self._messages(conns)
                try:
                    conn, t, raw = next(gen)
                except StopIteration:
                    raise self._missing_topic(topic, "non-empty camera_info") from None
                finally:
                    gen.close()
                msg = self._deserialize(raw, conn.msgtype)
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

    def _side(self, side: str) -> _Side:
        key = f"side-{side}"
        if key not in self._cache:
            topic = self.image_topic(side)
            if topic is None:
                configured = self.config.image_topics()[("left", "right").index(side)]
                raise self._missing_topic(configured, f"{side} image")
            conns = self._connections(topic)
            stamps, bags = [], []
            for _, t, raw in self._messages(conns):
                with self._reading():
                    stamps.append(header_stamp(raw, self._ros1))
                bags.append(t)
            s = np.asarray(stamps, dtype=np.int64)
            b = np.asarray(bags, dtype=np.int64)
            order = np.argsort(s, kind="stable")
            s, b = s[order], b[order]
            unique = np.append(True, s[1:] != s[:-1]) if s.size else np.zeros(0, bool)
            self._cache[key] = _Side(
                topic, conns[0].msgtype, s[unique], b[unique], int((~unique).sum())
            )
        return self._cache[key]

    def _pairing(self) -> _Pairing:
        if "pairing" not in self._cache:
            left, right = self._side("left"), self._side("right")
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

        Read from the message headers only (no image is decoded). A left and a right frame
        pair when their stamps are mutual nearest within ``config.stereo_tolerance_ns``.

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
    ) -> Iterator[StereoPair]:
        """Decode stereo pairs, in stamp order.

        Parameters
        ----------
        stamps_ns : array_like of shape (m,), int nanoseconds, optional
            Stamps from :meth:`pair_stamps` (default: all of them). Only these are decoded.
        progress : callable, optional
            Called as ``progress(done, total)`` after each yielded pair.

        Yields
        ------
        StereoPair

        Raises
        ------
        InputError
            If a requested stamp is not a pair stamp.
        """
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
        return self._decode_pairs(index, progress)

    def _decode_pairs(
        self, index: np.ndarray, progress: Callable[[int, int], object] | None
    ) -> Iterator[StereoPair]:
        total = int(index.size)
        if total == 0:
            return
        p = self._pairing()
        left, right = self._side("left"), self._side("right")
        want_left = {int(p.left[k]): n for n, k in enumerate(index)}
        want_right = {int(p.right[k]): n for n, k in enumerate(index)}
        start = int(min(p.left_bag[index].min(), p.right_bag[index].min()))
        stop = int(max(p.left_bag[index].max(), p.right_bag[index].max())) + 1
        conns = self._connections(left.topic) + self._connections(right.topic)
        got: dict[int, dict[str, Any]] = {}
        ready: dict[int, StereoPair] = {}
        nxt = 0
        for conn, _, raw in self._messages(conns, start, stop):
            is_left = conn.topic == left.topic
            with self._reading():
                stamp = header_stamp(raw, self._ros1)
            n = (want_left if is_left else want_right).get(stamp)
            if n is None:
                continue
            slot = got.setdefault(n, {})
            side = "left" if is_left else "right"
            if side in slot:
                continue  # a duplicate stamp: the first one counts
            msg = self._deserialize(raw, conn.msgtype)
            source = f"{conn.topic} at {stamp} ns in {self._where}"
            slot[side] = (decode_image(msg, conn.msgtype, source=source), msg.header.frame_id)
            slot[f"{side}_stamp"] = stamp
            if "left" in slot and "right" in slot:
                ready[n] = StereoPair(
                    slot["left_stamp"],
                    slot["left"][0],
                    slot["right"][0],
                    str(slot["left"][1]).lstrip("/"),
                    slot["right_stamp"],
                )
                del got[n]
            while nxt in ready:
                yield ready.pop(nxt)
                nxt += 1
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
                for conn, _, raw in self._messages(self._connections(topic)):
                    msg = self._deserialize(raw, conn.msgtype)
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
            for conn, t, raw in self._messages(self._connections(topic)):
                kind = conn.msgtype
                where = f"on {topic} at bag time {t} ns in {self._where}"
                msg = self._deserialize(raw, kind)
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
            for conn, _, raw in self._messages(self._connections(topic)):
                msg = self._deserialize(raw, conn.msgtype)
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
) -> Recording:
    """Open one or more bags of one storage as a :class:`Recording`.

    Parameters
    ----------
    paths : path-like or sequence of path-likes
        ``.bag`` files (ROS 1), ``.mcap`` / ``.db3`` files or ROS 2 bag directories.
    config : RecordingConfig, optional
        Topic and frame names (default :class:`RecordingConfig`).

    Raises
    ------
    InputError
        For a missing path, no path, or bags of different storages.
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
    return Recording(resolved, storages[0], cfg)
