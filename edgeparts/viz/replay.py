"""Rerun replays of the method: alignment searches, rankings, transfers and experiment folds.

Private; the public names are re-exported by :mod:`edgeparts.viz`, and every entity path is
listed in ``docs/replay.md``. Built on the primitives of :mod:`edgeparts.viz.recording`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.density import OrientedPointDensity, PoseDensity, bhattacharyya
from edgeparts.errors import InputError
from edgeparts.kernels import Symmetry
from edgeparts.models import ObjectLibrary, ObjectModel, Part, PartDictionary, RankedPart
from edgeparts.parts import RankingReport, TransferredGrasps, TransferResult
from edgeparts.pose import AlignmentResult, SearchChain
from edgeparts.viz.recording import (
    colours_from_values,
    default_blueprint,
    entity_name,
    layout_offsets,
    log_grasps,
    log_object_model,
    log_oriented_points,
    log_part,
    log_scalar,
    log_transform,
    open_rrd,
    set_step,
)

__all__ = [
    "log_alignment",
    "log_experiment_fold",
    "log_library",
    "log_part_alignments",
    "log_ranking",
    "log_transfer",
    "replay_ranking",
]

_OBJECT_GRASP_COLOUR = (70, 110, 230)
_CHAIN_POINTS = 300  # part points drawn per search chain


def _part_of(item: Any) -> Part:
    if isinstance(item, RankedPart):
        return item.part
    if isinstance(item, Part):
        return item
    msg = f"Expected a Part or RankedPart, got {type(item).__name__}."
    raise InputError(msg)


def _subsample(n: int, k: int) -> np.ndarray:
    return np.arange(n) if n <= k else np.unique(np.linspace(0, n - 1, k).round().astype(int))


def _axial(visual: OrientedPointDensity) -> bool:
    return Symmetry.parse(visual.symmetry) is Symmetry.AXIAL


def log_library(
    stream: Any, library: ObjectLibrary | Sequence[ObjectModel], *, path: str = "world/objects"
) -> dict[str, np.ndarray]:
    """Log every object side by side along x: ``path/NAME`` (a translation) with the model's
    ``visual``, ``grasps`` and ``failed_grasps`` below it. Returns each object's offset."""
    models = list(library)
    offsets = layout_offsets([m.diameter for m in models])
    where: dict[str, np.ndarray] = {}
    for model, offset in zip(models, offsets, strict=True):
        # Each object's bounding-sphere centre sits at its slot.
        shift = offset - np.asarray(model.bounding_sphere.centre)
        t = np.eye(4)
        t[:3, 3] = shift
        entity = f"{path}/{entity_name(model.name)}"
        log_transform(stream, entity, t)
        log_object_model(stream, entity, model)
        where[model.name] = t
    return where


def log_alignment(
    stream: Any,
    path: str,
    part: Part | RankedPart,
    object_visual: OrientedPointDensity,
    trace: Sequence[SearchChain] | None = None,
    result: AlignmentResult | TransferResult | None = None,
    transfer_result: TransferResult | None = None,
    object_grasps: PoseDensity | ObjectModel | None = None,
    *,
    f: float | None = None,
    max_grasps: int = 300,
) -> None:
    """Replay the alignment of a part with an object and the grasps it transfers.

    Entities (below ``path``, in the object's frame):

    - ``object/visual`` the object's v_o; ``object/grasps`` its own g_o (blue), if given;
    - ``search/chain_NN`` one per refined hypothesis of ``trace``: a ``Transform3D`` per ICP
      iterate on the ``search_step`` timeline, moving ``search/chain_NN/visual`` (up to 300
      of the part's points, static, in the part's frame); ``log_q/chain_NN`` its log q per
      step (``Scalars``);
    - ``best`` the best pose (``result.poses[0]``, or the first mode of a TransferResult),
      moving ``best/visual`` (v_p) and ``best/grasps`` (g_p) onto the object;
    - ``transferred`` the kernels of h_o (Eq. 7), coloured by weight, against g_o;
    - ``f`` the value ``f`` of f(p, o) (Eq. 8-10) at the stream's current time.

    Parameters
    ----------
    stream : rerun.RecordingStream
    path : str
    part : Part or RankedPart
    object_visual : OrientedPointDensity
        v_o, object frame.
    trace : sequence of SearchChain, optional
        From ``edgeparts.pose.align(..., trace=[])``.
    result : AlignmentResult or TransferResult, optional
        The modes; the best one is drawn.
    transfer_result : TransferResult, optional
        h_o to draw (default ``result`` if it is a TransferResult).
    object_grasps : PoseDensity or ObjectModel, optional
        g_o (an ObjectModel's ``grasps``).
    f : float, optional
    max_grasps : int
        Glyphs drawn per grasp set.
    """
    p = _part_of(part)
    if not isinstance(object_visual, OrientedPointDensity):
        msg = f"Expected the object's visual density, got {type(object_visual).__name__}."
        raise InputError(msg)
    axial = _axial(p.visual)
    log_oriented_points(
        stream,
        f"{path}/object/visual",
        object_visual.positions_,
        object_visual.directions_,
        object_visual.weights_,
        axial=_axial(object_visual),
        colour=(150, 150, 150),
    )
    g_o = object_grasps.grasps if isinstance(object_grasps, ObjectModel) else object_grasps
    if g_o is not None:
        log_grasps(
            stream, f"{path}/object/grasps", g_o, colour=_OBJECT_GRASP_COLOUR, max_grasps=max_grasps
        )
    if trace:
        sub = _subsample(p.n_points, _CHAIN_POINTS)
        colours = colours_from_values(np.arange(len(trace)), vmin=0.0)
        for j, chain in enumerate(trace):
            if not isinstance(chain, SearchChain):
                msg = f"Expected trace[{j}] to be a SearchChain, got {type(chain).__name__}."
                raise InputError(msg)
            entity = f"{path}/search/chain_{j:02d}"
            log_oriented_points(
                stream,
                f"{entity}/visual",
                p.visual.positions_[sub],
                p.visual.directions_[sub],
                axial=axial,
                colour=colours[j],
            )
            for step, (pose, log_q) in enumerate(zip(chain.poses, chain.log_q, strict=True)):
                set_step(stream, "search_step", step)
                log_transform(stream, entity, pose, static=False)
                if np.isfinite(log_q):
                    log_scalar(stream, f"{path}/log_q/chain_{j:02d}", float(log_q))
        stream.reset_time()
    best = None
    if isinstance(result, AlignmentResult):
        best = result.poses[0]
    elif isinstance(result, TransferResult):
        best = result.modes[0] if len(result.modes) else None
        transfer_result = transfer_result or result
    elif result is not None:
        msg = f"Expected an AlignmentResult or TransferResult, got {type(result).__name__}."
        raise InputError(msg)
    if best is None and transfer_result is not None and len(transfer_result.modes):
        best = transfer_result.modes[0]
    if best is not None:
        log_transform(stream, f"{path}/best", best)
        log_oriented_points(
            stream,
            f"{path}/best/visual",
            p.visual.positions_,
            p.visual.directions_,
            axial=axial,
            colour=(250, 160, 20),
        )
        log_grasps(stream, f"{path}/best/grasps", p.grasps, max_grasps=max_grasps)
    if transfer_result is not None and transfer_result.density is not None:
        log_grasps(stream, f"{path}/transferred", transfer_result.density, max_grasps=max_grasps)
    if f is not None:
        log_scalar(stream, f"{path}/f", f)


def log_ranking(
    stream: Any,
    library: ObjectLibrary,
    dictionary: PartDictionary,
    report: RankingReport | None = None,
) -> None:
    """Log a learned dictionary over its library.

    - ``world/objects/NAME/...`` every object (:func:`log_library`);
    - ``world/objects/SOURCE/parts/rank_K`` each kept part on its source (:func:`log_part`);
    - ``world/part`` on the ``part`` timeline (K = rank): the part of rank K at its source;
    - ``plots/generality`` m(p, L) (Eq. 11) and ``plots/f/NAME`` f(p, o) per object, on the
      ``part`` timeline: every ranked candidate of ``report`` (best first), or the kept
      parts if no report is given.
    """
    if not isinstance(dictionary, PartDictionary):
        msg = f"Expected a PartDictionary, got {type(dictionary).__name__}."
        raise InputError(msg)
    where = log_library(stream, library)
    for k, rp in enumerate(dictionary):
        source = rp.part.source
        if source not in where:
            known = ", ".join(where) or "none"
            msg = f"Part {k} was cut from {source!r}, which is not in the library ({known})."
            raise InputError(msg)
        log_part(stream, f"world/objects/{entity_name(source)}/parts/rank_{k}", rp.part)
    for k, rp in enumerate(dictionary):
        set_step(stream, "part", k)
        log_transform(stream, "world/part", where[rp.part.source], static=False)
        log_part(stream, "world/part", rp.part, static=False)
    ranked = list(report.ranked) if report is not None else list(dictionary)
    for k, rp in enumerate(ranked):
        set_step(stream, "part", k)
        log_scalar(stream, "plots/generality", rp.generality)
        for name, (value, _) in rp.per_object.items():
            log_scalar(stream, f"plots/f/{entity_name(name)}", value)
    stream.reset_time()


def replay_ranking(
    path: str | os.PathLike[str],
    library: ObjectLibrary,
    dictionary: PartDictionary,
    report: RankingReport | None = None,
    *,
    key: Any = None,
) -> Path:
    """Write a recording of a learned dictionary to ``path`` (see :func:`log_ranking`).

    ``key`` (JSON values) determines the recording id; default: the library's names and the
    dictionary's parameters.
    """
    if key is None:
        key = {"library": list(library.names), "params": dict(dictionary.params)}
    with open_rrd(path, key=key, name="ranking", blueprint=default_blueprint(logs=None)) as stream:
        log_ranking(stream, library, dictionary, report)
    return Path(os.fspath(path))


def log_part_alignments(
    stream: Any,
    dictionary: PartDictionary,
    model: ObjectModel,
    *,
    seed: int = 0,
    n_samples: int = 1000,
    path: str = "world/alignment",
) -> list[float]:
    """Align every part of ``dictionary`` with ``model`` and replay each search.

    Part K gets :func:`log_alignment` at ``path/rank_K`` (its search on ``search_step``, its
    best pose, h_o) and, when ``model`` has grasps, f(p, o) on ``plots/f`` at ``part`` = K.
    Each part's search uses ``numpy.random.default_rng([seed, K])``.

    Returns
    -------
    list of float
        f(p, o) per part (NaN when ``model`` has no grasps).
    """
    from edgeparts.parts import dictionary_settings, transferred_grasp_density
    from edgeparts.pose import align

    if not isinstance(model, ObjectModel):
        msg = f"Expected the object as an ObjectModel, got {type(model).__name__}."
        raise InputError(msg)
    geometry.check_count(n_samples, "n_samples")
    out = []
    settings = dictionary_settings(dictionary)
    for k, rp in enumerate(dictionary):
        trace: list[SearchChain] = []
        result = align(
            rp.part.visual,
            model.visual,
            rng=np.random.default_rng([seed, k]),
            options=settings.alignment,
            trace=trace,
        )
        h = transferred_grasp_density(
            rp.part, model.visual, settings=settings, rng=np.random.default_rng([seed, k])
        )
        value = float("nan")
        if model.grasps is not None:
            value = 0.0
            if h.density is not None:
                est = bhattacharyya(
                    h.density,
                    model.grasps,
                    n_samples=n_samples,
                    rng=np.random.default_rng([seed, k, 1]),
                )
                value = est.coefficient
        out.append(value)
        set_step(stream, "part", k)
        log_alignment(
            stream,
            f"{path}/rank_{k}",
            rp,
            model.visual,
            trace,
            result,
            h,
            model.grasps,
            f=None,
        )
        if np.isfinite(value):
            set_step(stream, "part", k)
            log_scalar(stream, f"plots/f/{entity_name(model.name)}", value)
        stream.reset_time()
    return out


def log_transfer(
    stream: Any,
    visual: OrientedPointDensity | None,
    grasps: TransferredGrasps | dict[str, np.ndarray],
    *,
    path: str = "world/transfer",
    dictionary: PartDictionary | None = None,
    max_grasps: int = 500,
) -> None:
    """Log grasps transferred to a novel object (Eq. 12).

    ``path/visual`` the object's v (if given); ``path/grasps/part_K`` the grasps that came
    from dictionary part K, one colour per part; ``plots/part_weights`` the share of
    h_delta's mass per part on the ``part`` timeline; with ``dictionary``, each part at
    ``path/parts/rank_K`` in its source's frame, beside the object.

    Parameters
    ----------
    visual : OrientedPointDensity or None
    grasps : TransferredGrasps, or a dict with ``positions``, ``quaternions``, ``part``
        (and optionally ``part_weights``), as in a grasps file.
    """
    if isinstance(grasps, TransferredGrasps):
        pos, quat, part = grasps.positions, grasps.quaternions, grasps.part
        weights = np.asarray(grasps.part_weights)
    else:
        pos, quat = np.asarray(grasps["positions"]), np.asarray(grasps["quaternions"])
        part = np.asarray(grasps.get("part", np.zeros(len(pos), dtype=np.int64)))
        weights = np.asarray(grasps.get("part_weights", []), dtype=np.float64)
    t = geometry.transform_from_pq(pos, quat)
    if visual is not None:
        log_oriented_points(
            stream,
            f"{path}/visual",
            visual.positions_,
            visual.directions_,
            visual.weights_,
            axial=_axial(visual),
            colour=(150, 150, 150),
        )
    k_max = int(part.max()) + 1 if len(part) else 0
    colours = colours_from_values(np.arange(max(k_max, 1)), vmin=0.0)
    for k in range(k_max):
        mine = part == k
        if mine.any():
            log_grasps(
                stream, f"{path}/grasps/part_{k}", t[mine], colour=colours[k], max_grasps=max_grasps
            )
    for k, w in enumerate(weights):
        set_step(stream, "part", k)
        log_scalar(stream, "plots/part_weights", float(w))
    stream.reset_time()
    if dictionary is not None:
        x0 = 0.0 if visual is None else float(np.ptp(visual.positions_[:, 0]))
        for k, rp in enumerate(dictionary):
            shift = np.eye(4)
            shift[:3, 3] = [x0 + 0.05 + 0.1 * k - rp.part.centre[0], -rp.part.centre[1], 0.0]
            log_transform(stream, f"{path}/parts/rank_{k}", shift)
            log_part(stream, f"{path}/parts/rank_{k}", rp.part)


def log_experiment_fold(
    stream: Any,
    fold: int,
    held_out: ObjectModel,
    part: Part | RankedPart | None,
    executed: Any,
    success: Any,
    *,
    offset: Any = None,
    max_grasps: int = 500,
    alignments: Any = None,
) -> None:
    """Log one fold of a leave-one-out experiment at ``fold`` = ``fold``.

    ``world/folds/NAME`` (a translation, ``offset``) holds ``visual`` (the held-out object),
    ``executed`` (the executed transferred grasps, green if they succeeded, red if not),
    ``part`` (the best part, in its source's frame, beside the object) and, with
    ``alignments``, ``aligned/mode_J`` (the part's visual model moved onto the object by
    each mode of q, mode_0 the best, in orange); ``plots/success_rate`` is the fold's
    success rate on the ``fold`` timeline.

    Parameters
    ----------
    executed : array_like of shape (n, 4, 4)
        Gripper-to-object poses of the executed grasps.
    success : array_like of shape (n,), bool
    offset : array_like of shape (3,), metres, optional
    alignments : array_like of shape (m, 4, 4), optional
        Part-to-object poses of the part on the held-out object (the modes of q its grasps
        were transferred around, :attr:`edgeparts.parts.TransferredGrasps.alignments`);
        needs ``part``.
    """
    ok = np.asarray(success, dtype=bool).reshape(-1)
    base = f"world/folds/{entity_name(held_out.name)}"
    t = np.eye(4)
    if offset is not None:
        t[:3, 3] = np.asarray(offset, dtype=np.float64).reshape(3)
    log_transform(stream, base, t)
    visual = held_out.visual
    log_oriented_points(
        stream,
        f"{base}/visual",
        visual.positions_,
        visual.directions_,
        visual.weights_,
        axial=_axial(visual),
        colour=(150, 150, 150),
    )
    poses = np.asarray(executed, dtype=np.float64).reshape(-1, 4, 4)
    if len(poses) != len(ok):
        msg = f"Expected one success flag per executed grasp, got {len(ok)} for {len(poses)}."
        raise InputError(msg)
    if len(poses):
        log_grasps(stream, f"{base}/executed", poses, success=ok, max_grasps=max_grasps)
    if part is not None:
        p = _part_of(part)
        shift = np.eye(4)
        shift[:3, 3] = [held_out.diameter + 0.05 - p.centre[0], -p.centre[1], -p.centre[2]]
        log_transform(stream, f"{base}/part", shift)
        log_part(stream, f"{base}/part", p)
    if alignments is not None:
        if part is None:
            msg = "Expected the part with its alignments, got alignments without a part."
            raise InputError(msg)
        _log_aligned(stream, f"{base}/aligned", _part_of(part), alignments)
    if len(ok):
        set_step(stream, "fold", fold)
        log_scalar(stream, "plots/success_rate", float(ok.mean()))
        stream.reset_time()


def _log_aligned(stream: Any, path: str, part: Part, alignments: Any) -> None:
    """The part's visual model moved by each of ``alignments`` (m, 4, 4), at ``path/mode_J``."""
    poses = np.asarray(alignments, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or not np.isfinite(poses).all():
        msg = f"Expected alignments as finite poses of shape (m, 4, 4), got {poses.shape}."
        raise InputError(msg)
    v = part.visual
    for j, pose in enumerate(poses):
        r, t = pose[:3, :3], pose[:3, 3]
        log_oriented_points(
            stream,
            f"{path}/mode_{j}",
            v.positions_ @ r.T + t,
            v.directions_ @ r.T,
            v.weights_,
            axial=_axial(v),
            colour=(255, 140, 0) if j == 0 else (255, 200, 120),
        )
