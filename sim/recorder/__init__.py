"""A simulated robot that explores an object and records it in the edgeparts recording contract.

:func:`record_exploration` simulates, end to end, what a real robot of the paper's
real-robot experiment would record (docs/recording.md): a stereo camera on a moving head
surveys the object on a table, then the robot grasps it again and again, putting it back at
a new random pose after every trial. The bag (ROS 1 ``.bag``, ROS 2 ``.mcap`` or ``.db3``,
written by :class:`edgeparts.bags.RecordingWriter`) holds

- ``/stereo/{left,right}/image_raw`` (or ``.../compressed``) and ``camera_info``: ideal
  rectified pinhole images rendered by :mod:`edgeparts.sim.render` (right camera
  ``P[0, 3] = -fx * baseline``), one pair per view, paired by stamp;
- ``/tf``: ``base_link -> head`` (the head moves between views and is still around each
  view and each grasp), ``base_link -> gripper`` along each approach (with kinematic noise),
  ``stereo_left_optical -> object`` (a tracker's estimate at each view: noise, outliers,
  sometimes missing on trials) and ``stereo_left_optical -> gripper_marker`` (a tracker's
  observation of the hand at closing);
- ``/tf_static``: ``head -> stereo_left_optical`` (the PUBLISHED mount, which differs from
  the true one by a constant extrinsic error E: true cam2base = published cam2base @ E) and
  ``stereo_left_optical -> stereo_right_optical``;
- ``/joint_states``: the hand's eight joints along each approach and closing;
- ``/grasp_outcome``: one outcome per trial (message or JSON).

Grasps are planned with the surface-normal planner (on the pan and the knife: on the handle,
with the fingers closing across it, as the paper's robot grasped them) and executed by the
kinematic Barrett-like hand in PyBullet on the object at its true pose, with a table and the
stand the object rests on (10 cm high, narrower than the object, so fingers can reach under
it). The planner re-draws a pose whose start is in collision or whose closed hand would
touch the table or the stand, as a planner with a hand model does. Success is decided by an
oracle: ``"lift"`` (default) replays the grasp with dynamics and lifts and shakes the object
(:func:`edgeparts.sim.dynamics.lift_test`), what a real robot records; ``"epsilon"`` is
Ferrari-Canny epsilon > threshold, the paper's simulated criterion, which fails nearly every
grasp on the thin handles of the pan and the knife (epsilon is normalised by the object's
largest radius). The outcome's quality is epsilon either way. Beside the bag,
``<stem>.truth.npz`` holds the ground truth (:class:`GroundTruth`).

Timeline (seconds after ``start_ns``): survey view i at ``1 + i``; trial k starts at
``s_k``, is viewed at ``s_k + 0.5``, its approach runs over ``[c_k - approach, c_k]`` with
``c_k = s_k + 1 + approach`` (the hand reaches the pose at 70 % of it and the fingers close
in the rest), the outcome is stamped ``c_k + 1`` and the next trial starts at ``c_k + 2``.
A trial's view is thus the last stereo pair with start <= stamp < close, survey views are
all before the first start.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import importlib
import math
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts.bags import RecordingWriter
from edgeparts.camera import write_camera_info
from edgeparts.errors import InputError
from edgeparts.geometry import check_rng
from edgeparts.io.files import write_text_atomic
from edgeparts.sim.objects import OBJECTS
from edgeparts.sim.recorder.robot import JOINT_NAMES
from edgeparts.sim.recorder.run import HEAD, LEFT, RIGHT, cameras, simulate
from edgeparts.sim.recorder.settings import ExplorationSettings, Oracle
from edgeparts.sim.recorder.truth import (
    TRUTH_SCHEMA,
    TRUTH_VERSION,
    GroundTruth,
    read_truth,
    truth_path,
    write_truth,
)

__all__ = [
    "RECORDING_SOURCES",
    "SAMPLE_DATA_FILES",
    "ExplorationSettings",
    "GroundTruth",
    "Oracle",
    "code_fingerprint",
    "exploration_rng",
    "read_truth",
    "record_exploration",
    "storage_formats",
    "truth_path",
    "write_sample_data",
]


def record_exploration(
    path: str | os.PathLike[str],
    object_name: str,
    rng: np.random.Generator,
    *,
    settings: ExplorationSettings | None = None,
    progress: bool | str | None = None,
    overwrite: bool = False,
) -> GroundTruth:
    """Simulate a robot exploring ``object_name`` and record it at ``path`` (module docstring).

    Parameters
    ----------
    path : path-like
        ``*.bag`` (ROS 1), ``*.mcap`` or ``*.db3`` (ROS 2). The ground truth is written to
        :func:`truth_path` (``<stem>.truth.npz``) beside it.
    object_name : str
        One of :data:`edgeparts.sim.objects.OBJECTS`.
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same recording.
    settings : ExplorationSettings, optional
    progress : bool or str, optional
        A progress bar on stderr (views and trials), described by the string, or by the
        object's name if True.
    overwrite : bool
        Replace an existing recording and truth file.

    Returns
    -------
    GroundTruth
        What really happened (also in the truth file).

    Raises
    ------
    InputError
        An unknown object, bad settings, or a path that exists without ``overwrite``; nothing
        is written then. A failure while writing leaves neither file.
    """
    if object_name not in OBJECTS:
        valid = ", ".join(repr(k) for k in OBJECTS)
        msg = f"Unknown object {object_name!r}; valid objects are {valid}."
        raise InputError(msg)
    rng = check_rng(rng)
    settings = ExplorationSettings() if settings is None else settings
    if not isinstance(settings, ExplorationSettings):
        msg = f"Expected settings to be an ExplorationSettings, got {type(settings).__name__}."
        raise InputError(msg)
    path = Path(path)
    tpath = truth_path(path)
    if tpath.exists() and not overwrite:
        msg = f"Refusing to overwrite the existing {tpath}; pass overwrite=True."
        raise InputError(msg)
    writer = RecordingWriter(
        path,
        image_format=settings.image_format,
        jpeg_quality=settings.jpeg_quality,
        outcome_format=settings.outcome_format,
        compression=settings.compression,
        overwrite=overwrite,
    )
    seeds = np.random.SeedSequence(int(rng.integers(2**63))).spawn(4)
    scene_rng, place_rng, noise_rng, grasp_rng = (np.random.default_rng(s) for s in seeds)
    desc = object_name if progress is True else (progress or None)
    with writer as w:
        truth = simulate(w, object_name, settings, scene_rng, place_rng, noise_rng, grasp_rng, desc)
    header = {
        "schema": TRUTH_SCHEMA,
        "version": TRUTH_VERSION,
        "object": object_name,
        "recording": path.name,
        "storage": writer.storage.value,
        "seed_entropy": str(seeds[0].entropy),
        "n_survey": settings.n_survey,
        "n_trials": settings.n_trials,
        "frames": {
            "base": writer.config.base_frame,
            "head": HEAD,
            "left": LEFT,
            "right": RIGHT,
            "gripper": writer.config.gripper_frame,
            "object": writer.config.object_frame,
            "gripper_marker": writer.config.gripper_marker_frame,
        },
        "joint_names": list(JOINT_NAMES),
        "settings": settings.as_dict(),
    }
    truth = dataclasses.replace(truth, header=header)
    try:
        write_truth(tpath, truth)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return truth


#: Per object, the second word of its recordings' seed ``[seed, stream]``: the sample
#: data's order first (pan 0, knife 1, mug 2), so that :func:`exploration_rng` gives a
#: recording of the sample data for the sample data's seed.
#: An object added later gets the CRC-32 of its name.
_STREAMS: dict[str, int] = {
    "pan": 0,
    "knife": 1,
    "mug": 2,
    "goblet": 3,
    "teapot": 4,
    "wine_glass": 5,
}


def exploration_rng(object_name: str, seed: int) -> np.random.Generator:
    """The generator of a recording of ``object_name`` made with ``seed``.

    ``numpy.random.default_rng([seed, stream])``, the stream fixed per object (pan 0,
    knife 1, mug 2, goblet 3, teapot 4, wine_glass 5): the rule of
    :func:`write_sample_data`, so ``edgeparts generate recording pan -o pan.bag --seed 0``
    (default settings) repeats ``sample_data/pan.bag``, and two objects recorded with one
    seed get independent streams.

    Parameters
    ----------
    object_name : str
        One of :data:`edgeparts.sim.objects.OBJECTS`.
    seed : int
        >= 0.

    Returns
    -------
    numpy.random.Generator
    """
    if object_name not in OBJECTS:
        valid = ", ".join(repr(k) for k in OBJECTS)
        msg = f"Unknown object {object_name!r}; valid objects are {valid}."
        raise InputError(msg)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        msg = f"Expected the seed to be an integer >= 0, got {seed!r}."
        raise InputError(msg)
    stream = _STREAMS.get(object_name, zlib.crc32(object_name.encode()))
    return np.random.default_rng([int(seed), stream])


def storage_formats(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The image, outcome and compression settings of the sample recording of ``path``'s kind.

    ``.bag``: raw images, bz2 chunks, outcome messages (as ``sample_data/pan.bag``);
    ``.mcap``: PNG images, JSON outcomes (``knife.mcap``); ``.db3``: JPEG images (quality
    95), outcome messages (``mug.db3``).

    Parameters
    ----------
    path : path-like
        A recording path; only its suffix matters.

    Returns
    -------
    dict
        :class:`ExplorationSettings` field overrides.

    Raises
    ------
    InputError
        Any other suffix.
    """
    suffix = Path(path).suffix.lower()
    for name, _obj, over in _SAMPLES:
        if Path(name).suffix == suffix:
            return dict(over)
    msg = (
        f"Cannot infer the storage of {Path(path)} from its suffix; expected .bag (ROS 1), "
        ".mcap or .db3 (ROS 2)."
    )
    raise InputError(msg)


#: The modules that decide what a recording holds: the recorder, the objects and their
#: scenes, the hand, grasp execution, epsilon, the lift test and the renderer.
RECORDING_SOURCES: tuple[str, ...] = tuple(
    f"edgeparts.sim.{name}"
    for name in (
        "recorder",
        "recorder.run",
        "recorder.settings",
        "recorder.robot",
        "recorder.truth",
        "objects",
        "scenes",
        "textures",
        "surface",
        "hand",
        "grasping",
        "quality",
        "dynamics",
        "render",
        "simulate",
    )
)


def _code_text(source: str) -> str:
    """``source`` as its syntax tree without docstrings: comments, docstrings and layout do
    not count, every statement and constant does."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            first = body[0] if body else None
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def code_fingerprint() -> str:
    """A SHA-256 (hex) of the code of :data:`RECORDING_SOURCES` and PyBullet's version.

    Two recordings with the same object, settings and seed are the same when this agrees;
    when it differs, the code that simulates them changed. Each module counts as its syntax
    tree without docstrings (Python's ``ast.dump``), so comments, docstrings and formatting
    do not change it; any other edit does, whether or not it changes a recording, and so
    may another Python version (its ``ast`` can differ).

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    from importlib import metadata

    digest = hashlib.sha256()
    for name in RECORDING_SOURCES:
        module = importlib.import_module(name)
        file = getattr(module, "__file__", None)
        if file is None:  # pragma: no cover - every listed module is a source file
            msg = f"Cannot fingerprint {name}: it has no source file."
            raise InputError(msg)
        digest.update(name.encode())
        digest.update(_code_text(Path(file).read_text(encoding="utf-8")).encode())
    digest.update(f"pybullet {metadata.version('pybullet')}".encode())
    return digest.hexdigest()


#: What :func:`write_sample_data` writes into its folder (glob patterns).
SAMPLE_DATA_FILES = (
    "pan.bag",
    "knife.mcap",
    "mug.db3",
    "*.truth.npz",
    "stereo_left.yaml",
    "stereo_right.yaml",
    "README.md",
)

# The sample recordings: (file name, object, settings overrides). One per storage, raw and
# compressed images, the message and the JSON outcome.
_SAMPLES: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("pan.bag", "pan", {"image_format": "raw", "compression": "bz2", "outcome_format": "msg"}),
    ("knife.mcap", "knife", {"image_format": "png", "outcome_format": "json"}),
    ("mug.db3", "mug", {"image_format": "jpeg", "jpeg_quality": 95, "outcome_format": "msg"}),
)


def _describe(name: str, obj: str, over: dict[str, Any]) -> str:
    storage = {".bag": "ROS 1 bag", ".mcap": "ROS 2 MCAP", ".db3": "ROS 2 SQLite 3"}[
        Path(name).suffix
    ]
    fmt = over["image_format"]
    images = (
        "raw `sensor_msgs/Image` (bgr8)"
        if fmt == "raw"
        else f"`sensor_msgs/CompressedImage` ({fmt.upper()}) on `.../image_raw/compressed`"
    )
    comp = f", {over['compression']} chunk compression" if over.get("compression") else ""
    outcome = (
        "`edgeparts_msgs/msg/GraspOutcome`"
        if over["outcome_format"] == "msg"
        else "JSON in `std_msgs/msg/String`"
    )
    return f"{storage}{comp}; {images}; outcomes as {outcome}"


def write_sample_data(
    folder: str | os.PathLike[str], *, seed: int = 0, progress: bool | str | None = None
) -> list[Path]:
    """Write the project's ``sample_data/``: three simulated explorations and the rig.

    ``pan.bag`` (ROS 1, raw images, bz2), ``knife.mcap`` (ROS 2 MCAP, PNG images, JSON
    outcomes) and ``mug.db3`` (ROS 2 SQLite, JPEG images), each recorded by
    :func:`record_exploration` with the default :class:`ExplorationSettings` (12 survey
    views, 20 trials), the formats of :func:`storage_formats` and
    :func:`exploration_rng`, and its ``.truth.npz``; ``stereo_left.yaml`` / ``stereo_right.yaml``
    (the rig's camera_info); ``README.md`` (what each file is, how it was made, sizes).
    Existing files of these names are replaced.

    Parameters
    ----------
    folder : path-like
        Created if missing.
    seed : int
        Recording i uses ``numpy.random.default_rng([seed, i])`` (pan 0, knife 1, mug 2:
        :func:`exploration_rng`).
    progress : bool or str, optional
        Per-recording progress bars on stderr (True), their descriptions prefixed by the
        string if one is given.

    Returns
    -------
    list of Path
        The files written.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        msg = f"Expected seed to be an integer >= 0, got {seed!r}."
        raise InputError(msg)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    rows = []
    base = ExplorationSettings()
    for name, obj, over in _SAMPLES:
        settings = dataclasses.replace(base, **over)
        desc = name if progress is True else (f"{progress} {name}" if progress else None)
        truth = record_exploration(
            out / name,
            obj,
            exploration_rng(obj, seed),
            settings=settings,
            progress=desc,
            overwrite=True,
        )
        written += [out / name, truth_path(out / name)]
        rows.append((name, obj, over, truth))
    left, right = cameras(base.rig)
    written.append(write_camera_info(out / "stereo_left.yaml", left))
    written.append(write_camera_info(out / "stereo_right.yaml", right))
    readme = out / "README.md"
    written.append(write_text_atomic(readme, _readme(out, rows, seed, base)))
    return written


def _distance(s: ExplorationSettings) -> str:
    if s.distance is None:
        return "4.2-5.6 times the object's bounding radius"
    return f"{s.distance[0]:.2f}-{s.distance[1]:.2f} m"


def _size(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1e6:.2f} MB" if size >= 100_000 else f"{size / 1e3:.1f} kB"


def _readme(out: Path, rows: list, seed: int, base: ExplorationSettings) -> str:
    rig = base.rig
    lines = [
        "# sample_data: simulated robot explorations in the edgeparts recording contract",
        "",
        "Every file here is generated; regenerate them all (about 2 minutes on 2 cores) with",
        "",
        "```",
        f"edgeparts generate sample-data -o sample_data --seed {seed} --force",
        "```",
        "",
        "which calls `edgeparts.sim.recorder.write_sample_data`. One recording of any length,",
        "in the formats of the sample recording with the same suffix, is",
        "`edgeparts generate recording pan -o pan.bag --trials 200 --seed 0` (with "
        f"`--trials {base.n_trials}",
        f"--seed {seed}` it repeats `pan.bag` here). Each recording is a",
        "simulated robot exploring one object (`edgeparts.sim.recorder.record_exploration`,",
        "default `ExplorationSettings`): a stereo head surveys the object on a stand on a",
        f"table ({base.n_survey} views from around and above it, "
        f"{_distance(base)} away; the tracker publishes {base.tracker_samples} noisy poses "
        "per view), then the robot grasps it",
        f"{base.n_trials} times, putting it back at a new random pose after every trial; each",
        "trial has one stereo view and one grasp: drawn by the surface-normal planner (on the",
        "pan and the knife: on the handle, the fingers closing across it; poses whose start",
        "or closed hand collides with the object, the table or the stand are re-drawn),",
        "executed by the simulated Barrett hand (`edgeparts.sim.hand`, GraspIt's geometry) in",
        "PyBullet and judged by a dynamic lift-and-shake",
        "test (`edgeparts.sim.dynamics.lift_test`). The outcome's quality is Ferrari-Canny",
        "epsilon, which is about 0 for grasps on the thin handles (it is normalised by the",
        "object's largest radius), so it does not decide success here.",
        "Images are rendered by PyBullet's TinyRenderer with an ideal rectified pinhole rig",
        f"({rig.width}x{rig.height}, fx {rig.fx:g} px, baseline {rig.baseline * 1e3:g} mm).",
        "",
        "| file | object | what | size | trials (successful) |",
        "|---|---|---|---|---|",
    ]
    for name, obj, over, truth in rows:
        n_ok = int(truth.trial_success.sum())
        lines.append(
            f"| `{name}` | {obj} | {_describe(name, obj, over)} | {_size(out / name)} | "
            f"{truth.n_trials} ({n_ok}) |"
        )
        t = truth_path(out / name)
        lines.append(f"| `{t.name}` | {obj} | ground truth of `{name}` (below) | {_size(t)} | |")
    for yaml in ("stereo_left.yaml", "stereo_right.yaml"):
        lines.append(
            f"| `{yaml}` | | the rig's ROS camera_info (rectified; the right camera's "
            f"P[0, 3] = -fx * baseline) | {_size(out / yaml)} | |"
        )
    total = sum(p.stat().st_size for p in out.iterdir() if p.is_file() and p.name != "README.md")
    lines += [
        "",
        f"Total {total / 1e6:.1f} MB. The seed of recording i is `[seed, i]`.",
        "",
        "## Topics and frames",
        "",
        "`/stereo/{left,right}/image_raw` (or `/compressed`), `/stereo/{left,right}/camera_info`,",
        "`/tf`, `/tf_static`, `/joint_states`, `/grasp_outcome` (docs/recording.md). Frames:",
        "`base_link -> head` (moving between views), `head -> stereo_left_optical` (static;",
        "the PUBLISHED mount carries a constant extrinsic error E of "
        f"{math.degrees(base.extrinsic_rotation):g} deg and "
        f"{base.extrinsic_translation * 1e3:g} mm: true cam2base = published cam2base @ E),",
        "`stereo_left_optical -> stereo_right_optical` (static), `base_link -> gripper`",
        "(the palm along each approach, kinematic noise "
        f"{base.kinematic_position_sigma * 1e3:g} mm / "
        f"{math.degrees(base.kinematic_rotation_sigma):g} deg per sample),",
        "`stereo_left_optical -> object` (a tracker's object pose at each view: "
        f"{base.tracker_position_sigma * 1e3:g} mm / "
        f"{math.degrees(base.tracker_rotation_sigma):g} deg noise, "
        f"{base.outlier_fraction:.0%} outliers of",
        f"{base.outlier_position[0] * 1e2:g}-{base.outlier_position[1] * 1e2:g} cm and "
        f"{math.degrees(base.outlier_rotation[0]):g}-{math.degrees(base.outlier_rotation[1]):g}"
        f" deg, missing on {base.tracker_dropout:.0%} of the trial views) and",
        "`stereo_left_optical -> gripper_marker` (a tracker's observation of the hand at",
        f"closing: {base.marker_position_sigma * 1e3:g} mm / "
        f"{math.degrees(base.marker_rotation_sigma):g} deg, "
        f"{base.marker_outlier_fraction:.0%} outliers).",
        "",
        "## Ground truth (`<stem>.truth.npz`)",
        "",
        "Pickle-free `.npz` with a JSON header (schema `edgeparts.sim.recording_truth`,",
        "the object, the settings, the seed); read it with",
        "`edgeparts.sim.recorder.read_truth`. It holds the true object2base of the survey and",
        "of every trial, the true camera and head poses of every view, E and both mounts,",
        "every tracker pose (true, published, its noise and outlier flag), the true gripper",
        "pose at closing in the base and the object frame, the approach samples and their",
        "noise, the marker observations and their noise, the outcomes (success, epsilon,",
        "status) and the scene's ground-truth edge samples in the object frame (2 mm apart,",
        "with tangents) for checking an ingested edge density.",
        "",
    ]
    return "\n".join(lines)
