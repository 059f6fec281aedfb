"""The paper's Sec. V-B: generality of pan parts on the knife and of knife parts on the pan.

Two object models built from robot explorations (edge densities v_o from stereo, grasp
densities g_o of the refined successful grasps, :func:`edgeparts.pipelines.ingest.ingest`).
From each object, ``n_parts`` candidate parts are cut by the rules of Sec. IV-A
(:func:`edgeparts.parts.generate_candidates`: r ~ U[0, d], the centre a grasp drawn from
g_o, at least ``min_points`` visual points and one grasp inside). Each part's generality is
measured on the other object: m(p, {knife, pan}) = f(p, knife) for a pan part and f(p, pan)
for a knife part (Eq. 8-11, :func:`edgeparts.parts.part_generality`), and plotted against
the diameter of the part's bounding sphere (Fig. 11).

- :func:`record_explorations` records (or reuses) simulated explorations of the pan and
  the knife of any length (:mod:`edgeparts.sim.recorder`), for :func:`load_object`.
- :func:`load_object` reads a model file (``.npz``) or ingests a recording.
- :func:`score_parts` cuts and scores the parts of both objects, in parallel, with any
  :class:`edgeparts.parts.TransferSettings` (default: the paper's); each part has its own
  seed, so the scores do not depend on the number of workers.
- :func:`interior_optimum` tests whether generality peaks at an intermediate part size.
- :func:`plot_fig11` draws Fig. 11 with the binned medians of the test.
- :func:`run_real_robot` does all of it and writes CSV tables, Fig. 11-13, a Markdown
  report and ``real_robot.json`` (every parameter and seed) to a folder.

Seeds: ``SeedSequence(seed).spawn(2)`` gives one sequence per object (pan first); each
spawns two more, the first for drawing that object's candidates, the second spawning one
seed per part. The candidates and scores of n parts are thus the first n of any larger run.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edgeparts import geometry
from edgeparts.density import PoseDensity
from edgeparts.errors import InputError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import ObjectLibrary, ObjectModel, RankedPart, bounding_sphere
from edgeparts.parallel import run_tasks
from edgeparts.parts import (
    CandidateSpec,
    Rejection,
    TransferSettings,
    cut_part,
    generate_candidates,
    part_generality,
)

if TYPE_CHECKING:
    from edgeparts.sim.recorder import ExplorationSettings

__all__ = [
    "PAPER",
    "RECORDING_SCHEMA",
    "OptimumTest",
    "ScoredParts",
    "interior_optimum",
    "load_object",
    "plot_fig11",
    "record_explorations",
    "run_real_robot",
    "score_parts",
    "with_grasp_bandwidth",
]

#: The paper's reported numbers (Sec. V-B, Fig. 11-13), for the report.
PAPER: dict[str, Any] = {
    "knife_best": "a segment of about 1 cm of the knife's handle (Fig. 12)",
    "pan_parts_mm_generality": [[71.2, 0.519], [16.0, 0.508], [186.0, 0.177]],
    "finding": "an optimal part size exists; generality falls for smaller and larger parts",
}

CSV_COLUMNS = (
    "part",
    "source",
    "target",
    "centre_x_mm",
    "centre_y_mm",
    "centre_z_mm",
    "radius_mm",
    "diameter_mm",
    "points",
    "grasps",
    "generality",
    "stderr",
)

_RECORDING_SUFFIXES = (".bag", ".mcap", ".db3")

#: Schema of the provenance file written beside each recording by :func:`record_explorations`.
RECORDING_SCHEMA = "edgeparts.real_robot.recording"

# The two explorations and their storage: the suffixes of the sample recordings.
_EXPLORATIONS = (("pan", ".bag"), ("knife", ".mcap"))


# -- inputs -------------------------------------------------------------------------------


def load_object(
    path: str | Path,
    *,
    seed: int = 0,
    progress: Callable[[str, int], Callable[[], None]] | None = None,
) -> tuple[ObjectModel, dict[str, Any]]:
    """An object model from a model file (``.npz``) or a recording (ingested).

    A recording (``.bag``, ``.mcap``, ``.db3`` or a ROS 2 bag folder) is ingested with
    :func:`edgeparts.pipelines.ingest.ingest` and the rng of ``edgeparts ingest --seed
    SEED`` (``SeedSequence([seed, 6])``), so the model is the one that command would save.

    Parameters
    ----------
    path : str or Path
    seed : int
    progress : callable, optional
        Passed to :func:`~edgeparts.pipelines.ingest.ingest`.

    Returns
    -------
    model : ObjectModel
    provenance : dict
        ``path``, ``kind`` ("model file" or "ingested recording") and, for a recording, the
        ingest report.
    """
    from edgeparts import io

    p = Path(path)
    if not p.exists():
        msg = f"Expected an object model (.npz) or a recording, but {p} does not exist."
        raise InputError(msg)
    if p.suffix.lower() == ".npz":
        return io.load_model(p), {"path": str(p), "kind": "model file"}
    if p.is_dir() or p.suffix.lower() in _RECORDING_SUFFIXES:
        from edgeparts.pipelines.ingest import ingest

        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 6]))
        result = ingest([p], rng=rng, progress=progress)
        info = {
            "path": str(p),
            "kind": "ingested recording",
            "ingest_seed": [int(seed), 6],
            "ingest_report": result.report.to_json(),
        }
        return result.model, info
    msg = (
        f"Expected an object model (.npz) or a recording (.bag, .mcap, .db3 or a ROS 2 bag "
        f"folder), got {p}."
    )
    raise InputError(msg)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _stale_reason(path: Path, meta_path: Path, expected: dict[str, Any]) -> str | None:
    """Why the recording at ``path`` cannot be reused (None: it can)."""
    from edgeparts.sim.recorder import truth_path

    if not path.is_file():
        return "no recording yet"
    if not truth_path(path).is_file():
        return f"its ground truth {truth_path(path).name} is missing"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return f"it has no provenance file {meta_path.name}"
    except (OSError, ValueError) as err:
        return f"its provenance file {meta_path.name} is unreadable ({err})"
    if not isinstance(meta, dict):
        return f"its provenance file {meta_path.name} is not a JSON object"
    for key, value in expected.items():
        if meta.get(key) != value:
            if key == "code":
                return "the recorder's code changed since it was made (another code_fingerprint)"
            if key == "settings":
                return "its provenance records other exploration settings"
            return f"its provenance has another {key!r}: {meta.get(key)!r}, not {value!r}"
    if meta.get("bytes") != path.stat().st_size or meta.get("sha256") != _sha256(path):
        return "the file changed after it was recorded"
    if meta.get("truth_sha256") != _sha256(truth_path(path)):
        return f"its ground truth {truth_path(path).name} changed after it was recorded"
    return None


def record_explorations(
    folder: str | Path,
    n_trials: int,
    *,
    seed: int = 0,
    settings: ExplorationSettings | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict[str, tuple[Path, dict[str, Any]]]:
    """Simulated explorations of the pan and the knife with ``n_trials`` trials each.

    Each is recorded by :func:`edgeparts.sim.recorder.record_exploration` with ``settings``
    (default: :class:`~edgeparts.sim.recorder.ExplorationSettings`) but ``n_trials``, the
    formats of the sample recordings (``pan-t{N}-s{SEED}.bag``: ROS 1, raw images;
    ``knife-t{N}-s{SEED}.mcap``: ROS 2 MCAP, PNG images) and the generator
    :func:`~edgeparts.sim.recorder.exploration_rng` (``[seed, 0]`` for the pan, ``[seed, 1]``
    for the knife: with 20 trials and seed 0 they are ``sample_data/pan.bag`` and
    ``sample_data/knife.mcap``). A provenance file ``<stem>.json`` beside each recording
    holds the object, trials, seed, settings, the recorder's code fingerprint
    (:func:`~edgeparts.sim.recorder.code_fingerprint`), the recording's size and SHA-256,
    its ground truth's SHA-256, the successes and the wall time. A recording already in
    ``folder`` is reused only when its provenance agrees on every one of these; otherwise
    it is recorded again (and ``log`` says why).

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    n_trials : int
        Grasp trials per object, >= 1 (the sample recordings: 20).
    seed : int
        >= 0.
    settings : ExplorationSettings, optional
        The exploration; its ``n_trials`` and storage formats are replaced.
    progress : bool
        A progress bar per recording on stderr (views and trials).
    log : callable, optional
        Called with one line per recording: reused, or recorded and how long it took.

    Returns
    -------
    dict of str to (Path, dict)
        By role ("pan", "knife"): the recording and its provenance.

    Raises
    ------
    InputError
        ``n_trials`` < 1, a negative seed, settings that are not ExplorationSettings, or a
        folder that cannot be written.
    """
    from edgeparts.sim.recorder import (
        ExplorationSettings,
        code_fingerprint,
        exploration_rng,
        record_exploration,
        storage_formats,
        truth_path,
    )

    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        msg = f"Expected the number of trials per object to be an integer >= 1, got {n_trials!r}."
        raise InputError(msg)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        msg = f"Expected the seed to be an integer >= 0, got {seed!r}."
        raise InputError(msg)
    if settings is None:
        settings = ExplorationSettings()
    if not isinstance(settings, ExplorationSettings):
        msg = f"Expected settings to be an ExplorationSettings, got {type(settings).__name__}."
        raise InputError(msg)
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"Cannot create the recordings folder {out}: {err.strerror or err}."
        raise InputError(msg) from err
    fingerprint = code_fingerprint()
    found: dict[str, tuple[Path, dict[str, Any]]] = {}
    for role, suffix in _EXPLORATIONS:
        path = out / f"{role}-t{n_trials}-s{seed}{suffix}"
        meta_path = path.with_suffix(".json")
        chosen = replace(settings, n_trials=n_trials, **storage_formats(path))
        expected = {
            "schema": RECORDING_SCHEMA,
            "object": role,
            "trials": n_trials,
            "seed": seed,
            "settings": json.loads(json.dumps(chosen.as_dict())),
            "code": fingerprint,
        }
        reason = _stale_reason(path, meta_path, expected)
        if reason is None:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            if log is not None:
                log(f"{role}: reusing {path} ({n_trials} trials, {meta['successes']} successful)")
            found[role] = (path, meta)
            continue
        if log is not None:
            log(f"{role}: recording {n_trials} trials into {path} ({reason})")
        started = time.perf_counter()
        meta_path.unlink(missing_ok=True)
        rng = exploration_rng(role, seed)
        entropy = rng.bit_generator.seed_seq.entropy  # type: ignore[attr-defined]
        try:
            truth = record_exploration(
                path,
                role,
                rng,
                settings=chosen,
                progress=f"recording {role}" if progress else None,
                overwrite=True,
            )
        except OSError as err:
            msg = f"Cannot write the recording {path}: {err.strerror or err}."
            raise InputError(msg) from err
        seconds = time.perf_counter() - started
        meta = {
            **expected,
            "rng": f"numpy.random.default_rng({list(entropy)})",
            "recording": path.name,
            "truth": truth_path(path).name,
            "bytes": path.stat().st_size,
            "sha256": _sha256(path),
            "truth_sha256": _sha256(truth_path(path)),
            "successes": int(truth.trial_success.sum()),
            "wall_time_s": round(seconds, 1),
        }
        write_text_atomic(meta_path, json.dumps(meta, indent=2) + "\n")
        if log is not None:
            log(
                f"{role}: recorded {path} in {seconds:.0f} s ({meta['successes']} of "
                f"{n_trials} trials successful)"
            )
        found[role] = (path, meta)
    return found


def with_grasp_bandwidth(model: ObjectModel, bandwidth: tuple[float, float]) -> ObjectModel:
    """The model with g_o (and the failed grasps) refitted with another kernel bandwidth.

    The same kernels (positions, orientations, weights) and kernel family; only the
    bandwidth changes. Parts cut from the result inherit it, so this sets the grasp kernel
    of both sides of Eq. 8.

    Parameters
    ----------
    model : ObjectModel
    bandwidth : (float, float)
        Position bandwidth (metres) and orientation bandwidth (radians), both > 0.

    Returns
    -------
    ObjectModel
    """
    if not isinstance(bandwidth, Sequence) or len(bandwidth) != 2:
        msg = f"Expected the grasp bandwidth as (metres, radians), got {bandwidth!r}."
        raise InputError(msg)
    h = geometry.check_scalar("the grasp position bandwidth", bandwidth[0], "metres")
    sigma = geometry.check_scalar("the grasp orientation bandwidth", bandwidth[1], "radians")

    def refit(g: PoseDensity | None) -> PoseDensity | None:
        if g is None:
            return None
        params = g.get_params()
        return PoseDensity(h, sigma, kernel=params["kernel"], cutoff=params["cutoff"]).fit(
            g.positions_, g.quaternions_, g.weights_
        )

    return replace(model, grasps=refit(model.grasps), failed_grasps=refit(model.failed_grasps))


def _check_inputs(pan: object, knife: object, n_parts: object) -> int:
    for what, model in (("pan", pan), ("knife", knife)):
        if not isinstance(model, ObjectModel):
            msg = f"Expected the {what} to be an ObjectModel, got {type(model).__name__}."
            raise InputError(msg)
        if model.grasps is None or model.n_grasps == 0:
            msg = (
                f"The {what} model {model.name!r} has no successful grasps; Sec. V-B cuts "
                "parts around grasps and scores them on g_o, so both objects need grasps."
            )
            raise InputError(msg)
    if isinstance(n_parts, bool) or not isinstance(n_parts, int) or n_parts < 1:
        msg = f"Expected the number of parts per object to be an integer >= 1, got {n_parts!r}."
        raise InputError(msg)
    return n_parts


# -- scoring ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ScoredParts:
    """The candidate parts of one object, scored on the other object (Sec. V-B).

    Attributes
    ----------
    source, target : str
        The object the parts were cut from and the one they are scored on.
    ranked : tuple of RankedPart
        In candidate order (``ranked[i].index == i``); ``generality`` is f(p, target).
    diameters : ndarray of shape (n,), metres
        The diameter of each part's bounding sphere (of its visual points): Fig. 11's
        abscissa.
    rejections : dict of str to int
        Draws rejected while cutting the candidates, by reason.
    """

    source: str
    target: str
    ranked: tuple[RankedPart, ...]
    diameters: np.ndarray
    rejections: dict[str, int]

    def __post_init__(self) -> None:
        d = np.array(self.diameters, dtype=np.float64)
        d.flags.writeable = False
        object.__setattr__(self, "diameters", d)

    @property
    def generality(self) -> np.ndarray:
        """f(p, target) of each part, shape (n,)."""
        return np.array([rp.generality for rp in self.ranked])

    @property
    def stderr(self) -> np.ndarray:
        """The Monte Carlo standard error of each generality, shape (n,)."""
        return np.array([rp.stderr for rp in self.ranked])

    def best_first(self) -> list[RankedPart]:
        """The parts by decreasing generality (ties: lower candidate index first)."""
        return sorted(self.ranked, key=lambda rp: (-rp.generality, rp.index))

    def rows(self) -> list[dict[str, Any]]:
        """One CSV row per part (:data:`CSV_COLUMNS`), lengths in millimetres."""
        out = []
        for rp, d in zip(self.ranked, self.diameters, strict=True):
            c = 1e3 * rp.part.centre
            out.append(
                {
                    "part": rp.index,
                    "source": self.source,
                    "target": self.target,
                    "centre_x_mm": round(float(c[0]), 3),
                    "centre_y_mm": round(float(c[1]), 3),
                    "centre_z_mm": round(float(c[2]), 3),
                    "radius_mm": round(1e3 * rp.part.radius, 3),
                    "diameter_mm": round(1e3 * float(d), 3),
                    "points": rp.part.n_points,
                    "grasps": rp.part.n_grasps,
                    "generality": round(rp.generality, 6),
                    "stderr": round(rp.stderr, 6),
                }
            )
        return out


@dataclass(frozen=True)
class _Settings:
    transfer: TransferSettings
    n_samples: int
    min_points: int


def _score_task(
    shared: tuple[ObjectLibrary, _Settings], spec: CandidateSpec, seed: np.random.SeedSequence
) -> tuple[float, float]:
    """f(p, other object) of one candidate (runs in a worker)."""
    library, settings = shared
    part = cut_part(library[spec.source], spec.centre, spec.radius, min_points=settings.min_points)
    if isinstance(part, Rejection):  # pragma: no cover - specs come from generate_candidates
        msg = f"Candidate {spec} no longer cuts a valid part ({part.value})."
        raise InputError(msg)
    value, err, _ = part_generality(
        part,
        library,
        settings=settings.transfer,
        n_samples=settings.n_samples,
        rng=np.random.default_rng(seed),
    )
    return value, err


def _object_seeds(seed: int, n_parts: int) -> list[tuple[np.random.SeedSequence, list[Any]]]:
    """Per object (pan, knife): the candidates' seed and one seed per part."""
    out = []
    for obj in np.random.SeedSequence(int(seed)).spawn(2):
        candidates, scoring = obj.spawn(2)
        out.append((candidates, scoring.spawn(n_parts)))
    return out


def _candidates(
    model: ObjectModel, n_parts: int, rng: np.random.Generator, min_points: int
) -> tuple[list[CandidateSpec], Counter[Rejection]]:
    """Sec. IV-A candidates cut from ``model`` alone.

    :func:`generate_candidates` draws from a library of at least two objects, picking the
    object uniformly; given the model twice, every draw comes from this model with the
    library's own rules for the radius, the centre and the rejections.
    """
    twins = ObjectLibrary([model, model.with_name(f"{model.name}__twin")])
    specs, rejected = generate_candidates(twins, n_parts, rng=rng, min_points=min_points)
    return [CandidateSpec(0, s.centre, s.radius) for s in specs], rejected


def _transfer_settings(settings: object, c: object) -> TransferSettings:
    """``settings`` (default: the paper's) with the exponent ``c`` if one is given."""
    if settings is None:
        settings = TransferSettings()
    if not isinstance(settings, TransferSettings):
        msg = (
            "Expected settings to be an edgeparts.parts.TransferSettings, "
            f"got {type(settings).__name__}."
        )
        raise InputError(msg)
    if c is None:
        return settings
    if isinstance(c, bool) or not (isinstance(c, int | float) and c > 0 and math.isfinite(c)):
        msg = f"Expected the exponent c to be a number > 0, got {c!r}."
        raise InputError(msg)
    return replace(settings, c=float(c))


def score_parts(
    pan: ObjectModel,
    knife: ObjectModel,
    *,
    n_parts: int = 100,
    seed: int = 0,
    n_samples: int = 4000,
    c: float | None = None,
    settings: TransferSettings | None = None,
    min_points: int = 20,
    workers: int = 1,
    scheduler: Any = None,
    progress: str | None = "scoring parts",
) -> tuple[ScoredParts, ScoredParts]:
    """Cut ``n_parts`` parts from each object and score each on the other one (Sec. V-B).

    Parameters
    ----------
    pan, knife : ObjectModel
        Both with grasps, distinct names and matching kernel families.
    n_parts : int
        Parts per object (the paper: 100).
    seed : int
    n_samples : int
        Monte Carlo samples of each Bhattacharyya coefficient (Eq. 10).
    c : float, optional
        Exponent of Eq. 7, > 0; default: that of ``settings`` (the paper: 5).
    settings : TransferSettings, optional
        How alignments become h_o and with which kernel f compares it with g_o
        (:class:`edgeparts.parts.TransferSettings`); default: the paper's.
    min_points : int
        Fewest visual points of a part.
    workers : int
        Local processes; the results do not depend on it.
    scheduler : str, optional
        A Dask scheduler address (see :func:`edgeparts.parallel.run_tasks`).
    progress : str, optional
        Progress bar label on stderr (None: no bar).

    Returns
    -------
    pan_parts, knife_parts : ScoredParts
    """
    n = _check_inputs(pan, knife, n_parts)
    min_points = geometry.check_count(min_points, "min_points (the fewest visual points of a part)")
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 2:
        msg = f"Expected n_samples to be an integer >= 2, got {n_samples!r}."
        raise InputError(msg)
    transfer = _transfer_settings(settings, c)
    library = ObjectLibrary([pan, knife]).check_learnable()
    seeds = _object_seeds(seed, n)
    specs: list[CandidateSpec] = []
    rejections: list[Counter[Rejection]] = []
    for oi, (model, (cand_seed, _)) in enumerate(zip(library, seeds, strict=True)):
        got, rejected = _candidates(model, n, np.random.default_rng(cand_seed), min_points)
        specs += [CandidateSpec(oi, s.centre, s.radius) for s in got]
        rejections.append(rejected)
    shared = _Settings(transfer=transfer, n_samples=int(n_samples), min_points=int(min_points))
    results = run_tasks(
        _score_task,
        specs,
        shared=(library, shared),
        seeds=seeds[0][1] + seeds[1][1],
        workers=workers,
        scheduler=scheduler,
        progress=progress,
    )
    out = []
    for oi in range(2):
        source, target = library[oi], library[1 - oi]
        ranked, diameters = [], []
        for i in range(n):
            spec = specs[oi * n + i]
            part = cut_part(source, spec.centre, spec.radius, min_points=min_points)
            if isinstance(part, Rejection):  # pragma: no cover - as in _score_task
                msg = f"Candidate {spec} no longer cuts a valid part ({part.value})."
                raise InputError(msg)
            value, err = results[oi * n + i]
            ranked.append(RankedPart(part, value, err, {target.name: (value, err)}, i))
            diameters.append(2.0 * bounding_sphere(part.visual.positions_).radius)
        out.append(
            ScoredParts(
                source=source.name,
                target=target.name,
                ranked=tuple(ranked),
                diameters=np.array(diameters),
                rejections={r.value: k for r, k in rejections[oi].most_common()},
            )
        )
    return out[0], out[1]


# -- the interior-optimum test -----------------------------------------------------------


@dataclass(frozen=True, eq=False)
class OptimumTest:
    """Does generality peak at an intermediate part size?

    The parts are sorted by diameter and split into ``bins`` bins of (nearly) equal counts;
    the median generality of each bin is taken. The highest median is *interior* when it is
    in neither the first (smallest parts) nor the last bin (largest parts). ``support`` is
    the share of bootstrap resamples of the parts, binned by the same rule, whose highest
    median is interior too. An interior optimum *appears* when the data's peak is interior,
    at least ``min_support`` of the resamples agree (a peak that part-to-part scatter,
    Monte Carlo and alignment noise included, could move to an end does not count) and it
    stands at least ``min_margin`` above both end bins (a peak of 0.003 over 0.001 is no
    optimum worth the name, however stable).

    Attributes
    ----------
    edges : ndarray of shape (bins + 1,), metres
        Diameter range of each bin (the smallest and largest diameter in it, shared ends).
    medians : ndarray of shape (bins,)
    counts : ndarray of shape (bins,), int
    peak : int
        Index of the bin with the highest median (the first, on ties).
    interior : bool
        ``0 < peak < bins - 1``.
    margin : float
        Highest median minus the larger of the two end medians (> 0 when interior).
    support : float
        Bootstrap share in [0, 1] (NaN without resamples).
    appears : bool
        ``interior``, ``support >= min_support`` and ``margin >= min_margin``.
    n_boot : int
    min_support, min_margin : float
    """

    edges: np.ndarray
    medians: np.ndarray
    counts: np.ndarray
    peak: int
    interior: bool
    margin: float
    support: float
    appears: bool
    n_boot: int
    min_support: float
    min_margin: float

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values (diameters in millimetres)."""
        return {
            "rule": (
                "parts sorted by bounding-sphere diameter into equal-count bins; the peak "
                "(bin of highest median generality) is interior if it is neither the first nor "
                "the last bin; support = share of bootstrap resamples of the parts (binned the "
                "same way) with an interior peak; an interior optimum appears if the peak is "
                "interior, support >= min_support and margin >= min_margin"
            ),
            "bin_edges_mm": [round(1e3 * float(e), 3) for e in self.edges],
            "medians": [round(float(m), 6) for m in self.medians],
            "counts": [int(k) for k in self.counts],
            "peak_bin": self.peak,
            "interior": self.interior,
            "margin": round(self.margin, 6),
            "support": None if math.isnan(self.support) else round(self.support, 4),
            "appears": self.appears,
            "n_boot": self.n_boot,
            "min_support": self.min_support,
            "min_margin": self.min_margin,
        }


def _binned_medians(d: np.ndarray, g: np.ndarray, bins: int) -> tuple[list[np.ndarray], np.ndarray]:
    chunks = np.array_split(np.argsort(d, kind="stable"), bins)
    return chunks, np.array([np.median(g[chunk]) for chunk in chunks])


def interior_optimum(
    diameters: Any,
    generality: Any,
    *,
    bins: int = 5,
    n_boot: int = 1000,
    min_support: float = 0.9,
    min_margin: float = 0.01,
    rng: np.random.Generator,
) -> OptimumTest:
    """Test for an interior optimum of generality against part size (see :class:`OptimumTest`).

    Parameters
    ----------
    diameters : array_like of shape (n,), metres
    generality : array_like of shape (n,)
    bins : int
        At least 3 and at most n.
    n_boot : int
        Bootstrap resamples (0: ``support`` is NaN and nothing ``appears``).
    min_support : float
        In (0, 1].
    min_margin : float
        >= 0, in units of generality (a Bhattacharyya coefficient).
    rng : numpy.random.Generator
        For the bootstrap.

    Returns
    -------
    OptimumTest
    """
    d = np.asarray(diameters, dtype=np.float64).reshape(-1)
    g = np.asarray(generality, dtype=np.float64).reshape(-1)
    if d.shape != g.shape or not (np.all(np.isfinite(d)) and np.all(np.isfinite(g))):
        msg = (
            f"Expected as many finite diameters as generalities, got {d.size} and {g.size} "
            "(or NaN/infinity)."
        )
        raise InputError(msg)
    if isinstance(bins, bool) or not isinstance(bins, int) or not 3 <= bins <= d.size:
        msg = (
            f"Expected bins to be an integer in [3, {d.size}] (the number of parts), got {bins!r}."
        )
        raise InputError(msg)
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or n_boot < 0:
        msg = f"Expected n_boot to be an integer >= 0, got {n_boot!r}."
        raise InputError(msg)
    if not (isinstance(min_support, int | float) and 0.0 < min_support <= 1.0):
        msg = f"Expected min_support to be a number in (0, 1], got {min_support!r}."
        raise InputError(msg)
    if not (isinstance(min_margin, int | float) and min_margin >= 0 and math.isfinite(min_margin)):
        msg = f"Expected min_margin to be a number >= 0, got {min_margin!r}."
        raise InputError(msg)
    geometry.check_rng(rng)
    chunks, medians = _binned_medians(d, g, bins)
    peak = int(np.argmax(medians))
    interior = 0 < peak < bins - 1
    edges = np.concatenate([[d[chunks[0]].min()], [d[chunk].max() for chunk in chunks]])
    hits = 0
    for _ in range(n_boot):
        pick = rng.integers(d.size, size=d.size)
        hits += int(0 < int(np.argmax(_binned_medians(d[pick], g[pick], bins)[1])) < bins - 1)
    support = hits / n_boot if n_boot else math.nan
    margin = float(medians[peak] - max(medians[0], medians[-1]))
    return OptimumTest(
        edges=edges,
        medians=medians,
        counts=np.array([len(chunk) for chunk in chunks]),
        peak=peak,
        interior=bool(interior),
        margin=margin,
        support=float(support),
        appears=bool(interior and n_boot and support >= min_support and margin >= min_margin),
        n_boot=int(n_boot),
        min_support=float(min_support),
        min_margin=float(min_margin),
    )


# -- figures ------------------------------------------------------------------------------


def _check_creatable(folder: Path) -> None:
    """Raise now, before any work, if ``folder`` can neither be found nor created."""
    ancestor = folder.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK | os.X_OK):
        msg = f"Cannot create the output folder {folder}: {ancestor} is not a writable folder."
        raise InputError(msg)


def run_real_robot(
    pan: ObjectModel,
    knife: ObjectModel,
    output_dir: str | Path,
    *,
    n_parts: int = 100,
    seed: int = 0,
    n_samples: int = 4000,
    c: float | None = None,
    settings: TransferSettings | None = None,
    settings_name: str | None = None,
    min_points: int = 20,
    bins: int = 5,
    n_boot: int = 1000,
    top: int = 5,
    workers: int = 1,
    scheduler: Any = None,
    progress: str | None = "scoring parts",
    grasp_bandwidth: tuple[float, float] | None = None,
    inputs: dict[str, dict[str, Any]] | None = None,
    rrd: str | Path | None = None,
) -> dict[str, Any]:
    """Run Sec. V-B on two models and write its tables, figures and report.

    Writes to ``output_dir`` (created): ``pan_parts.csv`` and ``knife_parts.csv``
    (:data:`CSV_COLUMNS`, one row per part in candidate order, millimetres),
    ``fig11a.png/.svg`` (pan parts on the knife) and ``fig11b.png/.svg`` (knife parts on the
    pan), ``fig12.png`` (the best knife part), ``fig13.png`` (three pan parts: the best, a
    good one at most half its size, the least general of the largest quarter),
    ``real_robot.md`` (the report) and ``real_robot.json`` (parameters, seeds, results).
    Nothing is written until every part is scored.

    Parameters
    ----------
    pan, knife : ObjectModel
        The first and the second object (named as they are; the files keep the roles).
    output_dir : str or Path
    n_parts, seed, n_samples, c, settings, min_points, workers, scheduler, progress
        See :func:`score_parts`.
    settings_name : str, optional
        What to call ``settings`` in the report (e.g. a name of
        :data:`edgeparts.sim.experiment.CONFIGS`).
    bins, n_boot : int
        See :func:`interior_optimum` (its bootstrap is seeded from ``seed``).
    top : int
        Rows of the report's best-parts tables.
    grasp_bandwidth : (metres, radians), optional
        Refit both grasp densities with this bandwidth first (:func:`with_grasp_bandwidth`);
        default: the models' own.
    inputs : dict, optional
        Provenance of each model (from :func:`load_object`), by role ("pan", "knife").
    rrd : path, optional
        Also write a rerun recording (both objects, the five best parts of each, every
        part's generality on the ``part`` timeline).

    Returns
    -------
    dict
        The contents of ``real_robot.json``.
    """
    from edgeparts import viz

    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        msg = f"Expected output_dir to be a folder, but {out} is a file."
        raise InputError(msg)
    _check_creatable(out)
    if rrd is not None and not Path(rrd).parent.is_dir():
        msg = f"Cannot write the rerun recording {rrd}: folder {Path(rrd).parent} does not exist."
        raise InputError(msg)
    n = _check_inputs(pan, knife, n_parts)
    transfer = _transfer_settings(settings, c)
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        msg = f"Expected top to be an integer >= 1, got {top!r}."
        raise InputError(msg)
    own_bandwidths = {
        m.name: [m.grasps.get_params()[k] for k in ("position_bandwidth", "orientation_bandwidth")]
        for m in (pan, knife)
        if m.grasps is not None
    }
    if grasp_bandwidth is not None:
        pan, knife = (with_grasp_bandwidth(m, grasp_bandwidth) for m in (pan, knife))
    started = time.perf_counter()
    scored = score_parts(
        pan,
        knife,
        n_parts=n,
        seed=seed,
        n_samples=n_samples,
        settings=transfer,
        min_points=min_points,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
    )
    boot = np.random.SeedSequence([int(seed), 11]).spawn(2)
    tests = [
        interior_optimum(
            parts.diameters,
            parts.generality,
            bins=min(bins, n),
            n_boot=n_boot,
            rng=np.random.default_rng(s),
        )
        if n >= 3
        else None
        for parts, s in zip(scored, boot, strict=True)
    ]
    wall = time.perf_counter() - started
    fig13 = _pick_fig13(scored[0])
    roles = ("pan", "knife")
    result: dict[str, Any] = {
        "experiment": "real-robot (paper Sec. V-B, Fig. 11-13)",
        "parameters": {
            "n_parts": n,
            "seed": int(seed),
            "n_samples": int(n_samples),
            "c": transfer.c,
            "settings_name": settings_name,
            "transfer_settings": transfer.as_dict(),
            "min_points": int(min_points),
            "bins": min(bins, n),
            "n_boot": int(n_boot),
            "workers": int(workers),
            "grasp_bandwidth": None
            if grasp_bandwidth is None
            else list(map(float, grasp_bandwidth)),
            "candidate_rules": "Sec. IV-A via edgeparts.parts.generate_candidates",
        },
        "seeds": {
            "scheme": (
                "SeedSequence(seed).spawn(2) -> [pan, knife]; each .spawn(2) -> [candidates, "
                "scoring]; scoring.spawn(n_parts) -> one per part; bootstrap: "
                "SeedSequence([seed, 11]).spawn(2); ingest: SeedSequence([seed, 6])"
            ),
            "entropy": int(seed),
        },
        "objects": {},
        "parts": {},
        "best": {},
        "optimum": {},
        "fig13": [
            {"label": label, "part": rp.index, "diameter_mm": 1e3 * scored[0].diameters[rp.index]}
            for label, rp in fig13
        ],
        "paper": PAPER,
        "wall_time_s": round(wall, 3),
    }
    for role, model, parts, test in zip(roles, (pan, knife), scored, tests, strict=True):
        result["objects"][model.name] = {
            "role": role,
            "points": model.n_points,
            "grasps": model.n_grasps,
            "failed_grasps": model.n_failed_grasps,
            "diameter_mm": round(1e3 * model.diameter, 3),
            "own_grasp_bandwidth": own_bandwidths[model.name],
            "input": (inputs or {}).get(role, {"path": "(in memory)", "kind": "model"}),
        }
        result["parts"][role] = {"rejections": parts.rejections, "rows": parts.rows()}
        best = parts.best_first()[0]
        result["best"][role] = {
            **parts.rows()[best.index],
            "top": [rp.index for rp in parts.best_first()[:top]],
        }
        result["optimum"][role] = test.to_json() if test is not None else None
    out.mkdir(parents=True, exist_ok=True)
    for role, parts in zip(roles, scored, strict=True):
        write_text_atomic(out / f"{role}_parts.csv", _csv_text(parts.rows()))
    for parts, test, fig in zip(scored, tests, ("fig11a", "fig11b"), strict=True):
        plot_fig11(
            parts.diameters,
            parts.generality,
            [out / f"{fig}.png", out / f"{fig}.svg"],
            stderr=parts.stderr,
            optimum=test,
            title=f"Fig. 11{fig[-1]}: {parts.source} parts, generality on the {parts.target}",
        )
    models = {pan.name: pan, knife.name: knife}
    viz.plot_part_panels([scored[1].best_first()[0]], models, out / "fig12.png")
    viz.plot_part_panels([rp for _, rp in fig13], models, out / "fig13.png")
    write_text_atomic(
        out / "real_robot.md", _report(result, (pan, knife), scored, tests, fig13, top)
    )
    write_text_atomic(out / "real_robot.json", json.dumps(result, indent=2) + "\n")
    if rrd is not None:
        key = {"experiment": "real-robot", **result["parameters"]}
        _record(Path(rrd), pan, knife, scored, key)
    return result


# The report and figures live in their own module (they use the classes above).
from edgeparts.pipelines._real_robot_report import (  # noqa: E402
    _csv_text,
    _pick_fig13,
    _record,
    _report,
    plot_fig11,
)
