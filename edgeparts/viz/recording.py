"""Rerun logging primitives: recordings, oriented points, gripper glyphs, models and parts.

Private; the public names are re-exported by :mod:`edgeparts.viz`. rerun is imported inside
functions only, so importing edgeparts stays cheap and works without it.

Recordings are reproducible: the recording id is derived from a caller's key (inputs and
seed), no wall-clock ``log_time`` or ``log_tick`` timeline is written, no recording
properties (they hold the wall-clock start time) are sent, and the only timelines are our
own sequences (``search_step``, ``part``, ``fold``). The root entity ``world`` is
right-handed, z up (REP 103); camera entities use RDF (x right, y down, z forward). Every
entity path is listed in ``docs/replay.md``.
"""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.density import OrientedPointDensity, PoseDensity
from edgeparts.errors import InputError
from edgeparts.kernels import Symmetry
from edgeparts.models import ObjectModel, Part

__all__ = [
    "APPLICATION_ID",
    "STRIPS_PER_GRASP",
    "SUCCESS_COLOURS",
    "colours_from_values",
    "entity_name",
    "gripper_glyph",
    "layout_offsets",
    "log_grasps",
    "log_object_model",
    "log_oriented_points",
    "log_part",
    "log_scalar",
    "log_transform",
    "open_rrd",
    "recording_id",
    "set_step",
]

APPLICATION_ID = "edgeparts"
_NAMESPACE = uuid.UUID("3f1f7c2e-8d3b-5b7e-9a55-6e6f6d5b1c01")

# A fixed colormap (viridis at 6 stops, linearly interpolated), so colours do not depend on
# the matplotlib version or on matplotlib being present at all.
_STOPS = np.array(
    [
        [68, 1, 84],
        [65, 68, 135],
        [42, 120, 142],
        [34, 168, 132],
        [122, 209, 81],
        [253, 231, 37],
    ],
    dtype=np.float64,
)
SUCCESS_COLOURS = {True: (40, 180, 70), False: (220, 50, 40)}
_FAILED_COLOUR = (230, 120, 30)

# Gripper glyph in the palm frame of edgeparts.sim.hand, in units of the knuckle radius
# (50 mm on the Barrett hand): origin at the palm surface, +z the approach direction out of
# the palm, F3 at (0, -1), F1 and F2 at (+-0.5, 1) (spread 0), fingers closing towards +z.
_GLYPH = (
    ((0.5, 1.0, 0.0), (-0.5, 1.0, 0.0), (0.0, -1.0, 0.0), (0.5, 1.0, 0.0)),  # palm outline
    ((0.5, 1.0, 0.0), (0.5, 1.0, 1.2)),  # F1
    ((-0.5, 1.0, 0.0), (-0.5, 1.0, 1.2)),  # F2
    ((0.0, -1.0, 0.0), (0.0, -1.0, 1.2)),  # F3
    ((0.0, 0.0, -1.5), (0.0, 0.0, 0.0)),  # the lollipop's stick: the approach axis
)
STRIPS_PER_GRASP = len(_GLYPH)


def recording_id(key: Any, application_id: str = APPLICATION_ID) -> str:
    """A recording id determined by ``key`` (JSON values: inputs, seed, settings).

    Returns
    -------
    str
        A UUID (version 5) string; the same key always gives the same id.
    """
    try:
        text = json.dumps([application_id, key], sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        msg = f"Expected the recording key to be plain JSON values, got {key!r} ({err})."
        raise InputError(msg) from err
    return str(uuid.uuid5(_NAMESPACE, text))


@contextlib.contextmanager
def open_rrd(
    path: str | os.PathLike[str],
    *,
    key: Any = None,
    application_id: str = APPLICATION_ID,
    name: str | None = None,
    blueprint: Any = None,
) -> Iterator[Any]:
    """A reproducible rerun recording written to ``path`` (an ``.rrd`` file), atomically.

    Use as ``with open_rrd("run.rrd", key={"seed": 0}) as stream: log_...(stream, ...)``.
    The stream saves to a temporary file next to ``path`` (no viewer), with log time and
    log tick disabled and no recording properties; on a clean exit it is flushed, closed
    and renamed to ``path``; on an exception the temporary file is removed and ``path`` is
    left as it was. The root entity ``world`` is logged as RIGHT_HAND_Z_UP.

    Parameters
    ----------
    path : path
        The ``.rrd`` file; its folder must exist.
    key : JSON values, optional
        What determines the recording (inputs, seed): see :func:`recording_id`.
    application_id : str
    name : str, optional
        Recording name shown by the viewer.
    blueprint : rerun.blueprint.Blueprint, optional
        The layout the viewer opens the file with (saved in the file as its default
        blueprint), e.g. from :func:`default_blueprint`; without it the viewer guesses one.

    Yields
    ------
    rerun.RecordingStream
    """
    import rerun as rr

    target = Path(os.fspath(path))
    if not target.parent.is_dir():
        msg = f"Cannot write {target}: folder {target.parent} does not exist."
        raise InputError(msg)
    temporary = target.with_name(f".{target.name}.{uuid.uuid4().hex[:12]}.tmp")
    stream = rr.RecordingStream(
        application_id, recording_id=recording_id(key, application_id), send_properties=False
    )
    try:
        stream.save(temporary, default_blueprint=blueprint)
        stream.set_log_time_enabled(False)
        stream.set_log_tick_enabled(False)
        if name is not None:
            stream.send_recording_name(name)
        stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        yield stream
        stream.flush()
        stream.disconnect()
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(Exception):
            stream.disconnect()
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise


def default_blueprint(
    *,
    world: str = "world",
    images: Sequence[str] = (),
    plots: str | None = "plots",
    logs: str | None = "log",
) -> Any:
    """The layout a replay opens with: a 3D view, its image views, time series and logs.

    The 3D view of ``world`` takes the left two thirds; the right column stacks one 2D view
    per entry of ``images`` (an image entity, e.g. a camera's ``.../image`` under a
    pinhole), a time-series view of ``plots`` and a text-log view of ``logs`` (either left
    out when None).

    Parameters
    ----------
    world : str
        Origin of the 3D view.
    images : sequence of str
        Origins of the 2D views.
    plots, logs : str or None
        Origins of the time-series and the text-log views.

    Returns
    -------
    rerun.blueprint.Blueprint
        With the blueprint and selection panels collapsed and the time panel open.
    """
    import rerun.blueprint as rrb

    side: list[Any] = [rrb.Spatial2DView(origin=o, name=o.rsplit("/", 2)[-2]) for o in images]
    if plots is not None:
        side.append(rrb.TimeSeriesView(origin=plots, name="plots"))
    if logs is not None:
        side.append(rrb.TextLogView(origin=logs, name="log"))
    main = rrb.Spatial3DView(origin=world, name="3D")
    layout = rrb.Horizontal(main, rrb.Vertical(*side), column_shares=[2, 1]) if side else main
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
    )


IMAGE_FORMATS = ("jpeg", "png", "raw")


def encoded_image(image: Any, image_format: str = "jpeg", *, quality: int = 90) -> Any:
    """A decoded image (mono, or BGR as OpenCV has it) as a rerun image archetype.

    ``jpeg`` and ``png`` give an ``rr.EncodedImage`` (the viewer decodes it; a 640 x 480
    colour render is about 30-60 kB as JPEG at quality 90 against 900 kB raw), ``raw`` an
    ``rr.Image`` of the pixels (L or RGB). 16-bit images are always PNG (JPEG is 8-bit).

    Parameters
    ----------
    image : ndarray of shape (h, w), (h, w, 1) or (h, w, 3), uint8 or uint16 (BGR)
    image_format : {"jpeg", "png", "raw"}
    quality : int
        JPEG quality, 1..100.

    Returns
    -------
    rerun.EncodedImage or rerun.Image
    """
    import cv2
    import rerun as rr

    if image_format not in IMAGE_FORMATS:
        msg = f"Unknown image format {image_format!r}; valid are {', '.join(IMAGE_FORMATS)}."
        raise InputError(msg)
    if isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100:
        msg = f"Expected the JPEG quality to be an integer in 1..100, got {quality!r}."
        raise InputError(msg)
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)) or a.dtype not in (
        np.uint8,
        np.uint16,
    ):
        msg = (
            "Expected a mono or BGR image of shape (h, w) or (h, w, 3), uint8 or uint16, got "
            f"{a.shape} {a.dtype}."
        )
        raise InputError(msg)
    if image_format == "raw":
        if a.ndim == 2:
            return rr.Image(np.ascontiguousarray(a), color_model="L")
        return rr.Image(np.ascontiguousarray(a[:, :, ::-1]), color_model="RGB")
    if image_format == "jpeg" and a.dtype == np.uint8:
        ok, data = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, quality])
        media_type = "image/jpeg"
    else:
        ok, data = cv2.imencode(".png", a)
        media_type = "image/png"
    if not ok:  # pragma: no cover - encoding a checked uint8/uint16 array does not fail
        msg = f"Cannot encode a {a.shape} {a.dtype} image as {media_type}."
        raise InputError(msg)
    return rr.EncodedImage(contents=data.tobytes(), media_type=media_type)


def clear_entities(stream: Any, paths: Sequence[str]) -> None:
    """Clear each entity of ``paths`` (flat clears, at the stream's current time).

    What a recursive clear of a subtree did: list the subtree's entities (e.g. ``path``
    and ``path/directions`` for :func:`log_oriented_points`, ``path`` and ``path/palms``
    for :func:`log_grasps`).
    """
    import rerun as rr

    for path in paths:
        stream.log(path, rr.Clear(recursive=False))


def colours_from_values(values: Any, *, vmin: float | None = None, vmax: float | None = None):
    """RGB colours (n, 3) uint8 of ``values`` under the fixed viridis-like colormap.

    ``vmin``/``vmax`` default to the values' range (min 0 for non-negative values); a
    constant batch gets the colormap's top colour.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    finite = v[np.isfinite(v)]
    lo = float(vmin) if vmin is not None else (min(0.0, finite.min()) if finite.size else 0.0)
    hi = float(vmax) if vmax is not None else (finite.max() if finite.size else 1.0)
    u = np.ones_like(v) if hi <= lo else (np.nan_to_num(v, nan=lo) - lo) / (hi - lo)
    u = np.clip(u, 0.0, 1.0) * (len(_STOPS) - 1)
    i = np.minimum(u.astype(int), len(_STOPS) - 2)
    f = (u - i)[:, None]
    rgb = _STOPS[i] * (1.0 - f) + _STOPS[i + 1] * f
    return np.round(rgb).astype(np.uint8)


def _colours(n: int, colour: Any, name: str) -> np.ndarray:
    c = np.asarray(colour)
    if c.shape == (3,) or c.shape == (4,):
        c = np.tile(c, (n, 1))
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        msg = f"Expected {name} as one RGB colour or shape ({n}, 3), got shape {c.shape}."
        raise InputError(msg)
    return c.astype(np.uint8)


def log_oriented_points(
    stream: Any,
    path: str,
    positions: Any,
    directions: Any,
    weights: Any = None,
    *,
    length: float = 0.005,
    axial: bool = False,
    radius: float = 0.0008,
    colour: Any = None,
    static: bool = True,
) -> None:
    """Log oriented points: ``Points3D`` at ``path``, their directions at ``path/directions``.

    Directed points (surface normals) get ``Arrows3D`` of ``length`` from each point; axial
    points (edges) get ``LineStrips3D`` segments of ``length`` centred on each point.

    Parameters
    ----------
    stream : rerun.RecordingStream
    path : str
        Entity path.
    positions : array_like of shape (n, 3), metres
    directions : array_like of shape (n, 3), unit vectors
    weights : array_like of shape (n,), optional
        Colour by weight (the fixed colormap, from 0 to the largest weight); default uniform.
    length : float, metres
    axial : bool
        Draw directions as centred segments (edges) rather than arrows (normals).
    radius : float, metres
        Point radius.
    colour : RGB, optional
        One colour for all points, overriding ``weights``.
    static : bool
        Log as static data (default) or at the stream's current time.
    """
    import rerun as rr

    p = geometry.check_positions(positions, name="positions")
    d = geometry.check_directions(directions, name="directions")
    if len(p) != len(d):
        msg = f"Expected as many directions as positions, got {len(d)} and {len(p)}."
        raise InputError(msg)
    geometry.check_scalar("length", length, "metres")
    if colour is not None:
        rgb = _colours(len(p), colour, "colour")
    else:
        w = np.ones(len(p)) if weights is None else geometry.check_weights(weights, len(p))
        rgb = colours_from_values(w, vmin=0.0)
    stream.log(path, rr.Points3D(p, colors=rgb, radii=radius), static=static)
    if axial:
        strips = list(np.stack([p - 0.5 * length * d, p + 0.5 * length * d], axis=1))
        stream.log(
            f"{path}/directions",
            rr.LineStrips3D(strips, colors=rgb, radii=0.25 * radius),
            static=static,
        )
    else:
        stream.log(
            f"{path}/directions",
            rr.Arrows3D(origins=p, vectors=length * d, colors=rgb, radii=0.25 * radius),
            static=static,
        )


def gripper_glyph(transforms: Any, *, size: float = 0.02) -> list[np.ndarray]:
    """The line strips of one gripper glyph per pose, in the frame the poses map to.

    The glyph is drawn in the palm frame of :mod:`edgeparts.sim.hand` scaled so that the
    knuckles lie ``size`` from the palm centre: the palm outline (a triangle through the
    three knuckles), the three fingers pointing along +z (the approach direction, towards
    the object) and the approach axis behind the palm (the "lollipop" stick of the paper's
    Fig. 5), ending at the palm centre.

    Parameters
    ----------
    transforms : array_like of shape (n, 4, 4)
        Gripper-to-frame poses.
    size : float, metres

    Returns
    -------
    list of ndarray
        ``STRIPS_PER_GRASP`` strips per pose, grasp-major, each (k, 3) metres.
    """
    t = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    out = []
    for strip in _GLYPH:
        local = size * np.asarray(strip)  # (k, 3)
        out.append(np.einsum("nij,kj->nki", t[:, :3, :3], local) + t[:, None, :3, 3])
    # grasp-major: strips of grasp 0, then grasp 1, ...
    return [out[s][g] for g in range(len(t)) for s in range(len(_GLYPH))]


def _grasp_transforms(grasps: Any) -> tuple[np.ndarray, np.ndarray | None]:
    if isinstance(grasps, PoseDensity):
        if not hasattr(grasps, "positions_"):
            msg = "Expected a fitted PoseDensity of grasps; fit it first."
            raise InputError(msg)
        t = geometry.transform_from_pq(grasps.positions_, grasps.quaternions_)
        return t, np.asarray(grasps.weights_)
    t = geometry.check_transforms(np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4))
    return t, None


def log_grasps(
    stream: Any,
    path: str,
    grasps: Any,
    *,
    weights: Any = None,
    success: Any = None,
    colour: Any = None,
    size: float = 0.02,
    max_grasps: int | None = 500,
    static: bool = True,
) -> int:
    """Log gripper glyphs (``LineStrips3D``) at ``path`` and palm centres at ``path/palms``.

    Colours: by ``success`` (green / red) if given, else by ``colour``, else by weight (a
    PoseDensity's own weights by default) under the fixed colormap.

    Parameters
    ----------
    stream : rerun.RecordingStream
    path : str
    grasps : PoseDensity or array_like of shape (n, 4, 4)
        Gripper-to-frame poses (a density's kernels).
    weights : array_like of shape (n,), optional
    success : array_like of shape (n,), bool, optional
    colour : RGB, optional
    size : float, metres
        Glyph size (knuckle distance from the palm centre).
    max_grasps : int, optional
        Draw at most this many: the heaviest (by weight; evenly spaced if unweighted), in
        their original order. None draws all.
    static : bool
        Log as static data (default) or at the stream's current time.

    Returns
    -------
    int
        The number of glyphs drawn.
    """
    import rerun as rr

    t, own = _grasp_transforms(grasps)
    n = len(t)
    w = own if weights is None else geometry.check_weights(weights, n)
    ok = None
    if success is not None:
        ok = np.asarray(success, dtype=bool).reshape(-1)
        if ok.shape != (n,):
            msg = f"Expected success of shape ({n},), got {np.shape(success)}."
            raise InputError(msg)
    keep = np.arange(n)
    if max_grasps is not None and n > max_grasps:
        if w is not None and np.ptp(w) > 0:
            keep = np.sort(np.argsort(-w, kind="stable")[:max_grasps])
        else:
            keep = np.unique(np.linspace(0, n - 1, max_grasps).round().astype(int))
    t = t[keep]
    if ok is not None:
        rgb = np.array([SUCCESS_COLOURS[bool(s)] for s in ok[keep]], dtype=np.uint8).reshape(-1, 3)
    elif colour is not None:
        rgb = _colours(len(t), colour, "colour")
    else:
        rgb = colours_from_values(np.ones(n) if w is None else w, vmin=0.0)[keep]
    strips = gripper_glyph(t, size=size)
    stream.log(
        path,
        rr.LineStrips3D(strips, colors=np.repeat(rgb, STRIPS_PER_GRASP, axis=0), radii=size / 40),
        static=static,
    )
    stream.log(
        f"{path}/palms", rr.Points3D(t[:, :3, 3], colors=rgb, radii=size / 10), static=static
    )
    return len(t)


def _visual(stream: Any, path: str, visual: OrientedPointDensity, **kwargs: Any) -> None:
    axial = Symmetry.parse(visual.symmetry) is Symmetry.AXIAL
    log_oriented_points(
        stream,
        path,
        visual.positions_,
        visual.directions_,
        visual.weights_,
        axial=axial,
        length=max(visual.position_bandwidth, 1e-3),
        **kwargs,
    )


def log_object_model(
    stream: Any,
    path: str,
    model: ObjectModel,
    *,
    size: float = 0.02,
    max_grasps: int | None = 500,
    static: bool = True,
) -> None:
    """Log an object model: ``path/visual`` (v_o), ``path/grasps`` (g_o, coloured by weight)
    and ``path/failed_grasps`` (orange), each in the object's frame."""
    if not isinstance(model, ObjectModel):
        msg = f"Expected an ObjectModel, got {type(model).__name__}."
        raise InputError(msg)
    _visual(stream, f"{path}/visual", model.visual, static=static)
    if model.grasps is not None:
        log_grasps(
            stream, f"{path}/grasps", model.grasps, size=size, max_grasps=max_grasps, static=static
        )
    if model.failed_grasps is not None:
        log_grasps(
            stream,
            f"{path}/failed_grasps",
            model.failed_grasps,
            colour=_FAILED_COLOUR,
            size=size,
            max_grasps=max_grasps,
            static=static,
        )


def log_part(
    stream: Any,
    path: str,
    part: Part,
    *,
    size: float = 0.02,
    colour: Any = (250, 160, 20),
    max_grasps: int | None = 500,
    static: bool = True,
) -> None:
    """Log a part in its source object's frame: ``path/visual`` (v_p, in ``colour``),
    ``path/grasps`` (g_p by weight) and ``path/sphere``, its bounding sphere (a wireframe
    ``Ellipsoids3D``)."""
    import rerun as rr

    if not isinstance(part, Part):
        msg = f"Expected a Part, got {type(part).__name__}."
        raise InputError(msg)
    _visual(stream, f"{path}/visual", part.visual, colour=colour, static=static)
    log_grasps(
        stream, f"{path}/grasps", part.grasps, size=size, max_grasps=max_grasps, static=static
    )
    stream.log(
        f"{path}/sphere",
        rr.Ellipsoids3D(
            centers=[part.centre],
            half_sizes=[[part.radius] * 3],
            colors=[colour],
            line_radii=size / 60,
            fill_mode=rr.components.FillMode.MajorWireframe,
        ),
        static=static,
    )


def log_transform(stream: Any, path: str, a2b: Any, *, static: bool = True) -> None:
    """Log the rigid transform of entity ``path`` (its frame a) into its parent (frame b)."""
    import rerun as rr

    t = geometry.check_transforms(np.asarray(a2b, dtype=np.float64).reshape(-1, 4, 4))
    if len(t) != 1:
        msg = f"Expected one transform of shape (4, 4), got {len(t)}."
        raise InputError(msg)
    stream.log(path, rr.Transform3D(translation=t[0, :3, 3], mat3x3=t[0, :3, :3]), static=static)


def log_scalar(stream: Any, path: str, value: float) -> None:
    """Log one value of a scalar series at the stream's current time."""
    import rerun as rr

    stream.log(path, rr.Scalars([float(value)]))


def set_step(stream: Any, timeline: str, step: int) -> None:
    """Set a sequence timeline (``search_step``, ``part``, ``fold``) of the stream."""
    stream.set_time(timeline, sequence=int(step))


def entity_name(text: str) -> str:
    """``text`` as one entity path component (characters other than [A-Za-z0-9_-] -> _)."""
    out = "".join(c if c.isalnum() or c in "_-" else "_" for c in str(text))
    return out or "_"


def layout_offsets(diameters: Sequence[float], *, gap: float = 0.05) -> np.ndarray:
    """Translations (n, 3) that place objects of ``diameters`` side by side along x."""
    d = np.asarray(diameters, dtype=np.float64)
    centres = np.cumsum(d + gap) - 0.5 * (d + gap)
    out = np.zeros((len(d), 3))
    out[:, 0] = centres - centres[0] if len(d) else centres
    return out
