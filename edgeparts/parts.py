"""Candidate parts, their generality, the part dictionary, and grasp transfer (Sec. IV).

- :func:`generate_candidates` cuts random parts from a library (Sec. IV-A).
- :func:`transferred_grasp_density` is h_o of Eq. 7: the part's grasps moved by every way of
  aligning the part with an object, weighted by q(z)^c.
- :func:`generality` is f(p, o) (Eq. 8-10), the Bhattacharyya coefficient of h_o and g_o
  by Monte Carlo, and :func:`part_generality` m(p, L) (Eq. 11).
- :func:`rank_parts` ranks P candidates over a library, on a process pool or a Dask cluster,
  checkpointing each finished part, and keeps the k best as a :class:`PartDictionary`.
- :func:`transfer` builds h_delta of Eq. 12 for a novel object from its visual model alone
  and samples grasps from it.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.density import (
    BhattacharyyaEstimate,
    OrientedPointDensity,
    PoseDensity,
    bhattacharyya,
)
from edgeparts.errors import InputError
from edgeparts.models import ObjectLibrary, ObjectModel, Part, PartDictionary, RankedPart
from edgeparts.parallel import ResultStore, run_tasks, task_seeds
from edgeparts.pose import AlignmentOptions, align, powered_pose_samples

__all__ = [
    "CandidateSpec",
    "RankingReport",
    "Rejection",
    "TransferResult",
    "TransferredGrasps",
    "cut_part",
    "generality",
    "generate_candidates",
    "part_generality",
    "rank_parts",
    "transfer",
    "transferred_grasp_density",
]


class Rejection(enum.StrEnum):
    """Why a candidate part was not kept."""

    NO_GRASPS = "no grasps within the sphere"
    TOO_FEW_POINTS = "too few visual points within the sphere"
    DUPLICATE = "near-duplicate of an earlier candidate"


@dataclass(frozen=True)
class CandidateSpec:
    """A candidate part, as the sphere that cuts it: what ranking tasks carry.

    Attributes
    ----------
    source : int
        Index of the source object in the library.
    centre : tuple of 3 floats, metres
    radius : float, metres
    """

    source: int
    centre: tuple[float, float, float]
    radius: float


def cut_part(
    model: ObjectModel, centre: Any, radius: float, *, min_points: int = 20
) -> Part | Rejection:
    """The part of ``model`` inside the sphere (``centre``, ``radius``), or why there is none.

    The part's visual density holds the kernels of ``model.visual`` within the sphere and its
    grasp density the kernels of ``model.grasps`` within it (Sec. IV-A, step 4), with the
    source's bandwidths and weights.
    """
    c = np.asarray(centre, dtype=np.float64)
    if model.grasps is None:
        return Rejection.NO_GRASPS
    inside_g = np.linalg.norm(model.grasps.positions_ - c, axis=1) <= radius
    if not inside_g.any():
        return Rejection.NO_GRASPS
    inside_v = np.linalg.norm(model.visual.positions_ - c, axis=1) <= radius
    if inside_v.sum() < min_points:
        return Rejection.TOO_FEW_POINTS
    return Part(
        source=model.name,
        centre=c,
        radius=float(radius),
        visual=model.visual.subset(inside_v),
        grasps=model.grasps.subset(inside_g),
    )


def generate_candidates(
    library: ObjectLibrary,
    n_parts: int,
    *,
    rng: np.random.Generator,
    min_points: int = 20,
    dedupe: float | None = None,
    max_draws: int | None = None,
) -> tuple[list[CandidateSpec], Counter[Rejection]]:
    """Draw ``n_parts`` candidate parts as in Sec. IV-A.

    Each draw picks an object o uniformly, a radius r ~ U[0, d] (d the diameter of o's
    bounding sphere) and a centre a = the position of a grasp sampled from g_o; the
    candidate is kept unless it holds no grasp or fewer than ``min_points`` visual points.

    Parameters
    ----------
    library : ObjectLibrary
        Every object must have grasps.
    n_parts : int
        Candidates to keep (P).
    rng : numpy.random.Generator
    min_points : int
    dedupe : float, optional
        Drop a candidate whose centre and radius are both within ``dedupe * r`` of an
        earlier candidate from the same object (the paper's Sec. VI: generating parts is
        cheap, ranking them is not). ``None`` keeps near-duplicates.
    max_draws : int, optional
        Give up after this many draws (default 50 per wanted part).

    Returns
    -------
    candidates : list of CandidateSpec
    rejections : collections.Counter of Rejection
    """
    if isinstance(n_parts, bool) or not isinstance(n_parts, int) or n_parts < 1:
        msg = f"Expected the number of candidate parts to be an integer >= 1, got {n_parts!r}."
        raise InputError(msg)
    library.check_learnable()
    limit = max_draws or 50 * n_parts
    diameters = [m.diameter for m in library]
    out: list[CandidateSpec] = []
    rejected: Counter[Rejection] = Counter()
    draws = 0
    while len(out) < n_parts and draws < limit:
        draws += 1
        oi = int(rng.integers(len(library)))
        model = library[oi]
        radius = float(rng.uniform(0.0, diameters[oi]))
        grasps = model.grasps
        if grasps is None:  # pragma: no cover - check_learnable refuses such libraries
            msg = f"Object {model.name!r} has no successful grasps."
            raise InputError(msg)
        centre = grasps.sample(1, rng=rng)[0][0]
        part = cut_part(model, centre, radius, min_points=min_points)
        if isinstance(part, Rejection):
            rejected[part] += 1
            continue
        if dedupe is not None and any(
            c.source == oi
            and np.linalg.norm(np.subtract(c.centre, centre)) < dedupe * radius
            and abs(c.radius - radius) < dedupe * radius
            for c in out
        ):
            rejected[Rejection.DUPLICATE] += 1
            continue
        out.append(
            CandidateSpec(oi, (float(centre[0]), float(centre[1]), float(centre[2])), radius)
        )
    if len(out) < n_parts:
        reasons = ", ".join(f"{n} {r.value}" for r, n in rejected.most_common()) or "none"
        msg = (
            f"Only {len(out)} of {n_parts} candidate parts could be cut in {draws} draws "
            f"(rejected: {reasons}); lower min_points or give objects with more grasps."
        )
        raise InputError(msg)
    return out, rejected


def _spec_part(library: ObjectLibrary, spec: CandidateSpec, min_points: int) -> Part:
    part = cut_part(library[spec.source], spec.centre, spec.radius, min_points=min_points)
    if isinstance(part, Rejection):  # pragma: no cover - specs come from generate_candidates
        msg = f"Candidate {spec} no longer cuts a valid part ({part.value})."
        raise InputError(msg)
    return part


@dataclass(frozen=True, eq=False)
class TransferResult:
    """h_o of Eq. 7 for one part and one object, with how it was built.

    Attributes
    ----------
    density : PoseDensity or None
        h_o, normalised; None if the part overlaps nothing of the object.
    poses : ndarray of shape (J, 4, 4)
        Sampled alignments z (part frame -> object frame).
    log_weights : ndarray of shape (J,)
        log of q(z)^c / proposal(z), absolute (comparable across parts, Eq. 12).
    modes : ndarray of shape (k, 4, 4)
        The modes of q found by the alignment search.
    """

    density: PoseDensity | None
    poses: np.ndarray
    log_weights: np.ndarray
    modes: np.ndarray


def _moved_grasps(grasps: PoseDensity, poses: np.ndarray, log_w: np.ndarray):
    """Grasp kernels of ``grasps`` moved by each pose, with weights exp(log_w) (normalised)."""
    finite = np.isfinite(log_w)
    poses, log_w = poses[finite], log_w[finite]
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    keep = w > 1e-6
    poses, w = poses[keep], w[keep] / w[keep].sum()
    gp, gq, gw = grasps.positions_, grasps.quaternions_, grasps.weights_ / grasps.total_weight_
    positions = np.einsum("jab,nb->jna", poses[:, :3, :3], gp) + poses[:, None, :3, 3]
    rot = geometry.quaternion_from_matrix(poses[:, :3, :3])
    quats = geometry.quaternion_multiply(rot[:, None, :], gq[None, :, :])
    weights = w[:, None] * gw[None, :]
    return positions.reshape(-1, 3), quats.reshape(-1, 4), weights.reshape(-1)


def transferred_grasp_density(
    part: Part,
    visual: OrientedPointDensity,
    *,
    c: float = 5.0,
    rng: np.random.Generator,
    n_poses: int = 64,
    options: AlignmentOptions | None = None,
) -> TransferResult:
    """h_o of Eq. 7: the part's grasps under every alignment z, weighted by q(z)^c.

    ``h_o(x) = (1/C) integral g_p(x - z) q(z)^c dz`` is estimated by importance sampling
    ``n_poses`` alignments z around the modes of q (:func:`edgeparts.pose.align`,
    :func:`edgeparts.pose.powered_pose_samples`); h_o is the mixture of g_p moved by each z,
    weighted by q(z)^c over the proposal, normalised (C).

    Parameters
    ----------
    part : Part
    visual : OrientedPointDensity
        v_o of the object the grasps are transferred to, in its frame.
    c : float
        Exponent (the paper's default 5).
    rng : numpy.random.Generator
    n_poses : int
        Sampled alignments J.
    options : AlignmentOptions, optional

    Returns
    -------
    TransferResult
    """
    result = align(part.visual, visual, rng=rng, options=options)
    poses, log_w = powered_pose_samples(
        result.scorer, result.poses, c=c, n_samples=n_poses, rng=rng
    )
    if not np.isfinite(log_w).any():
        return TransferResult(None, poses, log_w, result.poses)
    p, q, w = _moved_grasps(part.grasps, poses, log_w)
    params = part.grasps.get_params()
    density = PoseDensity(
        params["position_bandwidth"],
        params["orientation_bandwidth"],
        kernel=params["kernel"],
        cutoff=params["cutoff"],
    ).fit(p, q, w)
    return TransferResult(density, poses, log_w, result.poses)


def generality(
    part: Part,
    model: ObjectModel,
    *,
    c: float = 5.0,
    n_samples: int = 4000,
    rng: np.random.Generator,
    options: AlignmentOptions | None = None,
) -> BhattacharyyaEstimate:
    """f(p, o) of Eq. 8-10: how well the part predicts the object's grasps.

    The Bhattacharyya coefficient of h_o (Eq. 7) and g_o, by Monte Carlo with ``n_samples``
    draws from g_o (Eq. 10); 0 with zero error if the part overlaps nothing of the object.

    Returns
    -------
    BhattacharyyaEstimate
    """
    if model.grasps is None:
        msg = f"Object {model.name!r} has no successful grasps; f(p, o) needs g_o."
        raise InputError(msg)
    h = transferred_grasp_density(part, model.visual, c=c, rng=rng, options=options).density
    if h is None:
        return BhattacharyyaEstimate(0.0, 0.0, n_samples)
    return bhattacharyya(h, model.grasps, n_samples=n_samples, rng=rng)


def part_generality(
    part: Part,
    library: ObjectLibrary,
    *,
    c: float = 5.0,
    n_samples: int = 4000,
    rng: np.random.Generator,
    options: AlignmentOptions | None = None,
) -> tuple[float, float, dict[str, tuple[float, float]]]:
    """m(p, L) of Eq. 11: the mean of f(p, o) over L minus the part's source object.

    Returns
    -------
    generality : float
    stderr : float
        sqrt(sum of squared standard errors) / (N - 1).
    per_object : dict of str to (float, float)
        f(p, o) and its standard error by object name.
    """
    others = [m for m in library if m.name != part.source]
    if not others:
        msg = "m(p, L) needs at least one object other than the part's source in the library."
        raise InputError(msg)
    per: dict[str, tuple[float, float]] = {}
    for m in others:
        est = generality(part, m, c=c, n_samples=n_samples, rng=rng, options=options)
        per[m.name] = (est.coefficient, est.stderr)
    values = np.array([v for v, _ in per.values()])
    errors = np.array([e for _, e in per.values()])
    return float(values.mean()), float(np.sqrt(np.sum(errors**2)) / len(values)), per


# -- ranking ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _RankSettings:
    c: float
    n_samples: int
    min_points: int


def _rank_task(shared: tuple[ObjectLibrary, _RankSettings], spec: CandidateSpec, seed) -> dict:
    """One ranking task: m(p, L) of one candidate (runs in a worker)."""
    library, settings = shared
    rng = np.random.default_rng(seed)
    part = _spec_part(library, spec, settings.min_points)
    value, err, per = part_generality(
        part, library, c=settings.c, n_samples=settings.n_samples, rng=rng
    )
    return {"generality": value, "stderr": err, "per_object": per}


@dataclass
class RankingReport:
    """What a ranking run did.

    Attributes
    ----------
    ranked : list of RankedPart
        Every candidate, best first.
    rejections : Counter of Rejection
        Draws rejected while generating candidates.
    resumed : int
        Candidates whose results were read back from the checkpoint.
    """

    ranked: list[RankedPart]
    rejections: Counter[Rejection] = field(default_factory=Counter)
    resumed: int = 0

    def table(self, top: int = 10) -> str:
        """The ``top`` parts as a Markdown table."""
        lines = [
            "| rank | part | source | radius mm | points | grasps | generality |",
            "|---|---|---|---|---|---|---|",
        ]
        for rank, rp in enumerate(self.ranked[:top], start=1):
            lines.append(
                f"| {rank} | {rp.index} | {rp.part.source} | {rp.part.radius * 1e3:.1f} | "
                f"{rp.part.n_points} | {rp.part.n_grasps} | "
                f"{rp.generality:.3f} +/- {rp.stderr:.3f} |"
            )
        return "\n".join(lines)


def rank_parts(
    library: ObjectLibrary,
    *,
    n_parts: int = 100,
    keep: int = 10,
    c: float = 5.0,
    seed: int = 0,
    n_samples: int = 4000,
    min_points: int = 20,
    dedupe: float | None = None,
    workers: int = 1,
    scheduler: Any = None,
    checkpoint: str | Path | None = None,
    progress: str | None = "ranking parts",
    on_part: Callable[[int, dict], None] | None = None,
) -> tuple[PartDictionary, RankingReport]:
    """Rank ``n_parts`` candidate parts over ``library`` and keep the ``keep`` best.

    Candidates are drawn in the calling process from ``seed``; each candidate's m(p, L) is a
    task with its own seed (``SeedSequence(seed).spawn``), so the ranking is identical
    whatever ``workers`` or ``scheduler``. With ``checkpoint``, each finished part is written
    to that directory as it completes and a rerun with the same settings resumes there.

    Parameters
    ----------
    library : ObjectLibrary
        At least two objects, all with grasps and matching kernels.
    n_parts : int
        P candidates (default 100, as in the paper).
    keep : int
        k parts in the dictionary.
    c : float
        Exponent of Eq. 7 (default 5).
    seed : int
    n_samples : int
        Monte Carlo samples of each Bhattacharyya coefficient (Eq. 10).
    min_points : int
        Fewest visual points of a candidate.
    dedupe : float, optional
        See :func:`generate_candidates`.
    workers : int
        Local worker processes.
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:port``); overrides ``workers``.
    checkpoint : path, optional
        Directory of finished parts.
    progress : str, optional
        Progress bar label (None: no bar).
    on_part : callable, optional
        Called as ``on_part(index, result)`` in this process as each part finishes.

    Returns
    -------
    PartDictionary
    RankingReport
    """
    library = library.check_learnable()
    if isinstance(keep, bool) or not isinstance(keep, int) or not 1 <= keep <= n_parts:
        msg = f"Expected keep to be an integer in [1, {n_parts}], got {keep!r}."
        raise InputError(msg)
    if not (isinstance(c, int | float) and c > 0 and math.isfinite(c)):
        msg = f"Expected the exponent c to be a number > 0, got {c!r}."
        raise InputError(msg)
    seeds = task_seeds(seed, n_parts + 1)
    specs, rejected = generate_candidates(
        library, n_parts, rng=np.random.default_rng(seeds[-1]), min_points=min_points, dedupe=dedupe
    )
    settings = _RankSettings(c=float(c), n_samples=int(n_samples), min_points=int(min_points))
    key = {
        "library": [m.name for m in library],
        "library_points": [m.n_points for m in library],
        "library_grasps": [m.n_grasps for m in library],
        "n_parts": n_parts,
        "c": float(c),
        "seed": int(seed),
        "n_samples": int(n_samples),
        "min_points": int(min_points),
        "dedupe": dedupe,
    }
    store = ResultStore(checkpoint, key) if checkpoint is not None else None
    done: dict[int, dict] = {}
    if store is not None:
        for i, (meta, arrays) in store.read_all().items():
            names = meta["objects"]
            done[i] = {
                "generality": float(meta["generality"]),
                "stderr": float(meta["stderr"]),
                "per_object": {
                    n: (float(v), float(e))
                    for n, v, e in zip(names, arrays["f"], arrays["stderr"], strict=True)
                },
            }

    def finished(index: int, result: dict) -> None:
        if store is not None:
            names = list(result["per_object"])
            store.write(
                index,
                {
                    "f": np.array([result["per_object"][n][0] for n in names]),
                    "stderr": np.array([result["per_object"][n][1] for n in names]),
                },
                {"generality": result["generality"], "stderr": result["stderr"], "objects": names},
            )
        if on_part is not None:
            on_part(index, result)

    results = run_tasks(
        _rank_task,
        specs,
        shared=(library, settings),
        seeds=seeds[:n_parts],
        workers=workers,
        scheduler=scheduler,
        on_result=finished,
        progress=progress,
        skip=set(done),
    )
    results.update(done)
    ranked = [
        RankedPart(
            part=_spec_part(library, specs[i], min_points),
            generality=results[i]["generality"],
            stderr=results[i]["stderr"],
            per_object=results[i]["per_object"],
            index=i,
        )
        for i in range(n_parts)
    ]
    ranked.sort(key=lambda rp: (-rp.generality, rp.index))
    dictionary = PartDictionary(
        parts=ranked[:keep],
        c=float(c),
        params={**key, "keep": keep, "rejections": {r.value: n for r, n in rejected.items()}},
    )
    return dictionary, RankingReport(ranked=ranked, rejections=rejected, resumed=len(done))


# -- transfer (Eq. 12) -------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TransferredGrasps:
    """Grasps for a novel object sampled from h_delta (Eq. 12).

    Attributes
    ----------
    positions : ndarray of shape (n, 3), metres
    quaternions : ndarray of shape (n, 4), (w, x, y, z)
        Gripper poses in the novel object's frame.
    log_density : ndarray of shape (n,)
        log h_delta at each grasp (normalised).
    part : ndarray of shape (n,), int
        Index in the dictionary of the part each grasp came from.
    density : PoseDensity
        h_delta itself.
    part_weights : ndarray of shape (k,)
        Share of h_delta's mass contributed by each part.
    alignments : tuple of k ndarrays of shape (m_k, 4, 4)
        For each part, the modes of q_p found by the alignment search (part frame ->
        novel object's frame, best first; :attr:`edgeparts.pose.AlignmentResult.poses`),
        around which its alignments z were sampled.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    log_density: np.ndarray
    part: np.ndarray
    density: PoseDensity
    part_weights: np.ndarray
    alignments: tuple[np.ndarray, ...] = ()


def transfer(
    dictionary: PartDictionary,
    visual: OrientedPointDensity,
    *,
    n_grasps: int = 100,
    rng: np.random.Generator,
    n_poses: int = 64,
    options: AlignmentOptions | None = None,
    sample_bandwidth: tuple[float, float] | None = None,
) -> TransferredGrasps:
    """Grasps for a novel object from its visual model alone (Eq. 12).

    ``h_delta(x) = (1/C) integral sum_{p in K} g_p(x - z) q_p(z)^c dz``: each part's
    alignments are weighted by their absolute q_p(z)^c, so parts that resemble the object
    contribute more, each where it fits.

    Parameters
    ----------
    dictionary : PartDictionary
    visual : OrientedPointDensity
        v_delta, in the novel object's frame; same symmetry as the parts' visual densities.
    n_grasps : int
    rng : numpy.random.Generator
    n_poses : int
        Sampled alignments per part.
    options : AlignmentOptions, optional
    sample_bandwidth : (metres, radians), optional
        Draw the grasps from h_delta's kernels with this bandwidth instead of the parts'
        (h_delta itself, its ``log_density`` and ``density``, keep the parts' kernels). A
        broad kernel makes the Bhattacharyya comparisons of ranking smooth, but its noise
        spoils grasps that need precision (Ferrari-Canny successes break under a few
        degrees); executing a narrower draw tests the transferred grasps themselves.

    Returns
    -------
    TransferredGrasps
    """
    if isinstance(n_grasps, bool) or not isinstance(n_grasps, int) or n_grasps < 1:
        msg = f"Expected the number of grasps to be an integer >= 1, got {n_grasps!r}."
        raise InputError(msg)
    positions, quats, weights, owner, log_mass = [], [], [], [], []
    modes: list[np.ndarray] = []
    for k, rp in enumerate(dictionary.parts):
        res = align(rp.part.visual, visual, rng=rng, options=options)
        modes.append(res.poses)
        poses, log_w = powered_pose_samples(
            res.scorer, res.poses, c=dictionary.c, n_samples=n_poses, rng=rng
        )
        finite = np.isfinite(log_w)
        if not finite.any():
            log_mass.append(-np.inf)
            continue
        top = log_w[finite].max()
        log_mass.append(top + math.log(np.exp(log_w[finite] - top).sum() / n_poses))
        p, q, w = _moved_grasps(rp.part.grasps, poses, log_w)
        positions.append(p)
        quats.append(q)
        weights.append(w)
        owner.append(np.full(len(p), k))
    masses = np.array(log_mass)
    if not np.isfinite(masses).any():
        msg = "No part of the dictionary overlaps the object's visual model; no grasps to transfer."
        raise InputError(msg)
    share = np.exp(masses - masses[np.isfinite(masses)].max())
    share /= share.sum()
    live = [k for k in range(len(masses)) if np.isfinite(masses[k])]
    w_all = np.concatenate([weights[i] * share[k] for i, k in enumerate(live)])
    params = dictionary.parts[0].part.grasps.get_params()
    density = PoseDensity(
        params["position_bandwidth"], params["orientation_bandwidth"], kernel=params["kernel"]
    ).fit(np.concatenate(positions), np.concatenate(quats), w_all)
    owners = np.concatenate(owner)
    sampler = density
    if sample_bandwidth is not None:
        sampler = PoseDensity(*sample_bandwidth, kernel=params["kernel"]).fit(
            density.positions_, density.quaternions_, density.weights_
        )
    sp, sq, kernel = sampler.sample_with_kernels(n_grasps, rng=rng)
    part_of = owners[kernel]
    return TransferredGrasps(
        positions=sp,
        quaternions=sq,
        log_density=density.score_samples(sp, sq),
        part=part_of,
        density=density,
        part_weights=share,
        alignments=tuple(modes),
    )
