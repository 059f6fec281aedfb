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
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edgeparts.errors import InputError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import ObjectModel
from edgeparts.parts import TransferSettings
from edgeparts.pipelines.real_robot.report import (
    _csv_text,
    _pick_fig13,
    _record,
    _report,
    plot_fig11,
)
from edgeparts.pipelines.real_robot.scoring import (
    PAPER,
    _check_inputs,
    _transfer_settings,
    interior_optimum,
    score_parts,
    with_grasp_bandwidth,
)

if TYPE_CHECKING:
    from edgeparts.sim.recorder import ExplorationSettings

__all__ = [
    "RECORDING_SCHEMA",
    "load_object",
    "record_explorations",
    "run_real_robot",
]

_RECORDING_SUFFIXES = (".bag", ".mcap", ".db3")

#: Schema of the provenance file written beside each recording by :func:`record_explorations`.
RECORDING_SCHEMA = "edgeparts.real_robot.recording"

# The two explorations and their storage: the suffixes of the sample recordings.
_EXPLORATIONS = (("pan", ".bag"), ("knife", ".mcap"))


# -- inputs -------------------------------------------------------------------------------


#: What :func:`run_real_robot` writes into its output folder (glob patterns; the recordings/
#: of :func:`record_explorations` are reused, not outputs).
OUTPUT_FILES = (
    "pan_parts.csv",
    "knife_parts.csv",
    "fig11a.*",
    "fig11b.*",
    "fig12.*",
    "fig13.*",
    "real_robot.md",
    "real_robot.json",
)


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


# -- the experiment -----------------------------------------------------------------------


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
