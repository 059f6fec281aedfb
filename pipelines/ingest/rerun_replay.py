"""Rerun replays of ``edgeparts ingest``: what the robot saw and did, on the recording's clock.

:func:`replay_ingest` writes an ``.rrd`` file (through :func:`edgeparts.viz.open_rrd`:
reproducible, atomic, no wall-clock timeline) of one :class:`IngestResult` over the
recording it came from:

- the ingested model in the object frame (``world/object/...``, static);
- per processed view (survey and trial views): the camera's pose in the object frame with
  its pinhole, the left image (decoded again from the recording), the view's matched edge
  primitives as 2D points on the image and as 3D edges in the object frame;
- the robot's tf frames (the base, the camera, the gripper at each trial's closing) under
  ``world/base``, placed in the object frame of the moment;
- per trial, at its closing time: the refined grasp (green / red by outcome) and the naive
  one (grey), a text line and the refined - naive difference as a scalar.

Timelines: ``stamp`` (a timestamp: the recording's header stamps, ns) and ``view`` (the
view's index in stamp order). Every entity is listed in ``docs/replay.md``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry, viz
from edgeparts.bags import Recording, RecordingConfig, StereoPair, TfBuffer, open_recording
from edgeparts.camera import StereoRig
from edgeparts.edges import StereoEdges
from edgeparts.errors import InputError
from edgeparts.pipelines.ingest.pipeline import IngestResult
from edgeparts.pipelines.ingest.poses import lookup_or_none

__all__ = [
    "EDGE_COLOUR",
    "NAIVE_COLOUR",
    "OCCLUDING_COLOUR",
    "image_stamps",
    "replay_ingest",
    "replay_key",
]

EDGE_COLOUR = (40, 200, 230)  # matched edge primitives
OCCLUDING_COLOUR = (250, 160, 20)  # primitives flagged as lying on an occluding contour
NAIVE_COLOUR = (150, 150, 150)  # a trial's naive grasp (no graph)
_BASE_AXES = 0.1  # metres
_FRAME_AXES = 0.05  # metres
_IMAGE_PLANE = 0.1  # metres, distance of the image plane drawn in 3D


def replay_key(recording_paths: Sequence[str | os.PathLike[str]], model_name: str) -> dict:
    """The recording key of an ingest replay: the bags' file names and the model's name."""
    return {
        "replay": "ingest",
        "recordings": [Path(os.fspath(p)).name for p in recording_paths],
        "model": str(model_name),
    }


def image_stamps(stamps: Sequence[int] | np.ndarray, max_images: int | None) -> np.ndarray:
    """The stamps whose images a replay logs: all, or ``max_images`` evenly spaced ones.

    Parameters
    ----------
    stamps : array_like of shape (v,), int nanoseconds
        Sorted view stamps.
    max_images : int or None
        At most this many (>= 0); None keeps all.

    Returns
    -------
    ndarray of shape (k,), int64
    """
    s = np.asarray(stamps, dtype=np.int64).reshape(-1)
    if max_images is None:
        return s
    if isinstance(max_images, bool) or not isinstance(max_images, int | np.integer):
        msg = f"Expected max_images to be None or an integer >= 0, got {max_images!r}."
        raise InputError(msg)
    if max_images < 0:
        msg = f"Expected max_images to be None or an integer >= 0, got {max_images}."
        raise InputError(msg)
    if max_images == 0 or s.size == 0:
        return s[:0]
    if max_images >= s.size:
        return s
    return s[np.unique(np.linspace(0, s.size - 1, int(max_images)).round().astype(int))]


def replay_ingest(
    path_rrd: str | os.PathLike[str],
    recording_paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    result: IngestResult,
    *,
    config: RecordingConfig | None = None,
    max_images: int | None = None,
    image_format: str = "jpeg",
    jpeg_quality: int = 90,
) -> Path:
    """Write a rerun recording of an ingest: the model, every view, the robot and the trials.

    Entities (all listed in ``docs/replay.md``): ``world/object/{visual,grasps,
    failed_grasps}`` (the model, static, object frame); per view, on the ``stamp`` and
    ``view`` timelines, ``world/object/camera`` (``Transform3D`` camera-to-object),
    ``world/object/camera/image`` (``Pinhole`` of the raw left camera, RDF, and the left
    ``Image`` in RGB), ``world/object/camera/image/primitives`` (``Points2D``: the matched
    primitives' raw left pixels, occluding ones orange), ``world/object/view_edges`` (the
    view's primitives in the object frame) and ``log/views``; the robot's tf under
    ``world/base`` (base_link, placed by base-to-object at each view and trial),
    ``world/base/camera`` and ``world/base/gripper``; per trial at its closing,
    ``world/object/trials/grasp`` (refined, green / red), ``world/object/trials/naive``
    (grey), ``log/trials`` (``TextLog``) and ``plots/trial_error_vs_naive`` (mm).

    Parameters
    ----------
    path_rrd : path
        The ``.rrd`` file to write (atomically); its folder must exist.
    recording_paths : path or sequence of path
        The recording ``result`` was ingested from (its images are decoded again).
    result : IngestResult
        From :func:`edgeparts.pipelines.ingest.ingest` over ``recording_paths``.
    config : RecordingConfig, optional
        The topic and frame names used for the ingest.
    max_images : int, optional
        Log the images of at most this many views (evenly spaced); the other view entities
        are logged for every view. None logs every image.
    image_format : {"jpeg", "png", "raw"}
        How images are stored (:func:`edgeparts.viz.encoded_image`): JPEG (default, a
        fraction of the raw size), lossless PNG, or raw pixels.
    jpeg_quality : int
        1..100 (default 90).

    The file opens with :func:`edgeparts.viz.default_blueprint`: the 3D view of ``world``,
    the camera image with its primitives, the ``plots`` time series and the ``log`` texts.

    Returns
    -------
    Path
        ``path_rrd``.

    Raises
    ------
    InputError
        A path that does not end in ``.rrd`` or whose folder is missing, a result that is
        not an :class:`IngestResult`, views that are not stereo pairs of the recording, and
        the errors of :func:`edgeparts.bags.open_recording`.
    """
    target = Path(os.fspath(path_rrd))
    if target.suffix.lower() != ".rrd":
        msg = f"Expected the replay path to end in .rrd, got {target}."
        raise InputError(msg)
    if not isinstance(result, IngestResult):
        msg = f"Expected an IngestResult from ingest(), got {type(result).__name__}."
        raise InputError(msg)
    if isinstance(recording_paths, str | os.PathLike):
        paths = [Path(os.fspath(recording_paths))]
    else:
        paths = [Path(os.fspath(p)) for p in recording_paths]
    if image_format not in viz.IMAGE_FORMATS:
        valid = ", ".join(viz.IMAGE_FORMATS)
        msg = f"Unknown image format {image_format!r} for the replay; valid are {valid}."
        raise InputError(msg)
    if (
        isinstance(jpeg_quality, bool)
        or not isinstance(jpeg_quality, int)
        or not 1 <= jpeg_quality <= 100
    ):
        msg = (
            f"Expected the replay's JPEG quality to be an integer in 1..100, got {jpeg_quality!r}."
        )
        raise InputError(msg)
    stamps = np.array(sorted(int(s) for s in result.views), dtype=np.int64)
    with_image = image_stamps(stamps, max_images)
    key = replay_key(paths, result.model.name)
    blueprint = viz.default_blueprint(images=["world/object/camera/image"])
    name = f"ingest {result.model.name}"
    with (
        open_recording(paths, config) as rec,
        viz.open_rrd(target, key=key, name=name, blueprint=blueprint) as stream,
    ):
        replay = _Replay(stream, rec, result, stamps)
        replay.image = lambda image: viz.encoded_image(image, image_format, quality=jpeg_quality)
        replay.run(rec.stereo_pairs(with_image))
    return target


class _Replay:
    """The logging of one replay (private: one object so the helpers share their state)."""

    def __init__(
        self, stream: Any, rec: Recording, result: IngestResult, stamps: np.ndarray
    ) -> None:
        self.stream = stream
        self.result = result
        self.stamps = stamps
        self.tf: TfBuffer = rec.tf_buffer()
        self.base = rec.config.base_frame
        self.default_gripper = rec.config.gripper_frame
        self.camera = rec.camera_frame()
        first = next(iter(result.views.values()), None)
        self.rig: StereoRig = first.rig if first is not None else rec.rig()
        self.extrinsic = np.asarray(result.extrinsic, dtype=np.float64)
        self.survey = {int(s) for s in result.survey_stamps}
        self.length = max(float(result.model.visual.position_bandwidth), 1e-3)
        self.image: Callable[[np.ndarray], Any] = viz.encoded_image

    # ------------------------------------------------------------------ helpers

    def at(self, stamp: int, view: int) -> None:
        self.stream.set_time("stamp", timestamp=np.datetime64(int(stamp), "ns"))
        self.stream.set_time("view", sequence=int(view))

    def lookup(self, target: str, source: str, stamp: int) -> np.ndarray | None:
        return lookup_or_none(self.tf, target, source, stamp)

    def transform(self, path: str, a2b: np.ndarray | None) -> bool:
        if a2b is None or not np.isfinite(a2b).all():
            return False
        viz.log_transform(self.stream, path, a2b, static=False)
        return True

    # ------------------------------------------------------------------ the parts

    def run(self, pairs: Iterator[StereoPair]) -> None:
        self.static()
        pair = next(pairs, None)
        for k, stamp in enumerate(self.stamps):
            image = None
            if pair is not None and pair.stamp_ns == stamp:
                image, pair = pair.left, next(pairs, None)
            self.at(int(stamp), k)
            self.view(k, int(stamp), self.result.views[int(stamp)], image)
        for i in range(len(self.result.trials)):
            self.trial(i)

    def static(self) -> None:
        import rerun as rr

        s = self.stream
        viz.log_object_model(s, "world/object", self.result.model)
        s.log("world/object", rr.TransformAxes3D(_FRAME_AXES), static=True)
        left = self.rig.left
        s.log(
            "world/object/camera/image",
            rr.Pinhole(
                image_from_camera=np.asarray(left.K, dtype=np.float64),
                resolution=[int(left.width), int(left.height)],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=_IMAGE_PLANE,
            ),
            static=True,
        )
        s.log("world/base", rr.TransformAxes3D(_BASE_AXES), static=True)
        s.log("world/base/camera", rr.TransformAxes3D(_FRAME_AXES), static=True)
        s.log("world/base/gripper", rr.TransformAxes3D(_FRAME_AXES), static=True)

    def kind(self, stamp: int) -> str:
        if stamp in self.survey:
            return "survey"
        for t in self.result.trials:
            if t.start_ns <= stamp < t.close_ns:
                return f"trial {t.trial_id}"
        return "unused"

    def view(self, k: int, stamp: int, edges: StereoEdges, image: np.ndarray | None) -> None:
        import rerun as rr

        s = self.stream
        colours = np.where(
            np.asarray(edges.occluding, dtype=bool)[:, None],
            np.array(OCCLUDING_COLOUR, dtype=np.uint8),
            np.array(EDGE_COLOUR, dtype=np.uint8),
        ).astype(np.uint8)
        view2object = self.result.view2object.get(stamp)
        if view2object is not None and np.isfinite(view2object).all():
            viz.log_transform(s, "world/object/camera", view2object, static=False)
            positions, directions = geometry.transform_oriented_points(
                view2object, edges.positions, edges.directions
            )
            viz.log_oriented_points(
                s,
                "world/object/view_edges",
                positions,
                directions,
                axial=True,
                length=self.length,
                colour=colours,
                static=False,
            )
            cam2base = self.lookup(self.base, self.camera, stamp)
            if cam2base is not None:
                base2object = view2object @ geometry.invert_transforms(cam2base @ self.extrinsic)
                self.transform("world/base", base2object)
                self.transform("world/base/camera", cam2base)
        else:  # no pose for this view: the camera at the object's origin, no 3D edges
            viz.clear_entities(
                s,
                [
                    "world/object/camera",
                    "world/object/view_edges",
                    "world/object/view_edges/directions",
                ],
            )
        if image is not None:
            s.log("world/object/camera/image", self.image(image))
        s.log(
            "world/object/camera/image/primitives",
            rr.Points2D(np.asarray(edges.raw_pixels, dtype=np.float64), colors=colours, radii=1.5),
        )
        n_occ = int(np.count_nonzero(edges.occluding))
        s.log(
            "log/views",
            rr.TextLog(
                f"view {k} ({self.kind(stamp)}): {len(edges.positions)} primitives "
                f"({n_occ} occluding)" + ("" if view2object is not None else ", no pose"),
                level="INFO" if view2object is not None else "WARN",
            ),
        )

    def trial(self, i: int) -> None:
        import rerun as rr

        s, r = self.stream, self.result
        trial = r.trials[i]
        view = max(int(np.searchsorted(self.stamps, trial.close_ns, side="right")) - 1, 0)
        self.at(trial.close_ns, view)
        rows = np.flatnonzero(np.asarray(r.trial_rows) == i)
        k = int(rows[0]) if rows.size and r.refined is not None else None
        refined = naive = None
        if k is not None and r.refined is not None:
            refined = np.asarray(r.refined.gripper2object[k])
            naive = np.asarray(r.naive[k]) if k < len(r.naive) else None
            self.transform("world/base", _inverse_or_none(r.refined.object2base[k]))
        gripper = trial.gripper_frame or self.default_gripper
        self.transform("world/base/gripper", self.lookup(self.base, gripper, trial.close_ns))
        if refined is not None and not np.isfinite(refined).all():
            refined = None
        if naive is not None and not np.isfinite(naive).all():
            naive = None
        has_refined = refined is not None
        if refined is not None:
            viz.log_grasps(
                s, "world/object/trials/grasp", refined, success=[trial.success], static=False
            )
        else:
            viz.clear_entities(s, ["world/object/trials/grasp", "world/object/trials/grasp/palms"])
        if naive is not None:
            viz.log_grasps(s, "world/object/trials/naive", naive, colour=NAIVE_COLOUR, static=False)
        else:
            viz.clear_entities(s, ["world/object/trials/naive", "world/object/trials/naive/palms"])
        parts = [
            f"trial {trial.trial_id}: {'success' if trial.success else 'failure'}",
            "quality n/a" if not math.isfinite(trial.quality) else f"quality {trial.quality:.3f}",
        ]
        outlier = False
        if refined is not None and naive is not None:
            mm, deg = _difference(refined, naive)
            parts.append(f"refined - naive {mm:.1f} mm, {deg:.1f} deg")
            viz.log_scalar(s, "plots/trial_error_vs_naive", mm)
        elif not has_refined:
            parts.append("no refined pose (not observable or rejected)")
        else:
            parts.append("no naive pose")
        if k is not None and r.refined is not None:
            outlier = bool(r.refined.vision_outlier[k])
            parts.append(f"vision outlier: {'yes' if outlier else 'no'}")
            used = bool(np.asarray(r.used)[k]) if k < len(r.used) else False
            parts.append(f"in the model: {'yes' if used else 'no'}")
        else:
            parts.append("rejected before the graph")
        level = "INFO" if has_refined and not outlier else "WARN"
        s.log("log/trials", rr.TextLog(", ".join(parts), level=level))


def _inverse_or_none(a2b: np.ndarray) -> np.ndarray | None:
    t = np.asarray(a2b, dtype=np.float64)
    return geometry.invert_transforms(t) if np.isfinite(t).all() else None


def _difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (mm) and rotation (degrees) between two poses."""
    mm = float(np.linalg.norm(a[:3, 3] - b[:3, 3])) * 1e3
    rotvec = geometry.rotvec_from_matrix(a[:3, :3].T @ b[:3, :3])
    return mm, math.degrees(float(np.linalg.norm(rotvec)))
