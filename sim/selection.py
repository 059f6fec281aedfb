"""Choosing the ranking and transfer settings honestly: nested leave-one-out.

A setting chosen by looking at executed success must not see the object it is scored on.
:func:`select_settings` picks, for every fold of the simulated experiment (held-out object
o), one of a fixed list of candidate configurations (:data:`CANDIDATES`) from the three
training objects alone: for each candidate and each training object t, parts are ranked on
the two remaining objects (L minus o and t), the best part transfers grasps to t, and those
grasps are executed on t. A candidate's inner score is the mean over t of
log(transfer rate / planner rate) on t (the log of a geometric-mean ratio; rates get half a
success so that zero counts stay finite); the fold takes the best-scoring candidate, the
earlier one on a tie. Nothing of o is used: its planner grasps, its model and its executed
grasps stay out.

The two-object libraries are shared: L minus {o, t} is the inner library of fold o for
target t and of fold t for target o, so each is ranked once per ranking setting. Every
ranking and every batch of executed grasps is checkpointed under
``OUTPUT/checkpoints/selection/``, so an interrupted selection resumes.

The result (``selection.json`` and ``selection.md`` in the run's folder) lists, per fold,
every candidate's inner rates and score and the chosen one; :func:`selected_config` turns
it into the configuration the experiment runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry
from edgeparts.errors import InputError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import ObjectLibrary, ObjectModel
from edgeparts.parts import rank_parts, transfer
from edgeparts.sim.experiment import CANDIDATES as EXPERIMENT_CANDIDATES
from edgeparts.sim.experiment import (
    ExperimentConfig,
    TransferConfig,
    experiment_meshes,
    training_model,
)
from edgeparts.sim.run_layout import RunLayout
from edgeparts.sim.simulate import execute_poses

__all__ = ["CANDIDATES", "InnerScale", "select_settings", "selected_config"]

#: The candidates (:data:`edgeparts.sim.experiment.CANDIDATES`).
CANDIDATES: dict[str, TransferConfig] = dict(EXPERIMENT_CANDIDATES)


@dataclass(frozen=True)
class InnerScale:
    """The size of the inner experiments.

    Attributes
    ----------
    n_parts : int
        Candidate parts per inner library.
    n_eval : int
        Grasps executed per inner transfer.
    bc_samples : int
        Monte Carlo samples per Bhattacharyya coefficient.
    """

    n_parts: int = 30
    n_eval: int = 300
    bc_samples: int = 2000

    def __post_init__(self) -> None:
        for name in ("n_parts", "n_eval", "bc_samples"):
            geometry.check_count(getattr(self, name), name)


def _ranking_key(tc: TransferConfig) -> str:
    """Candidates that rank alike share their rankings (the execution kernel is not part of
    ranking)."""
    return json.dumps(tc.settings.as_dict(), sort_keys=True)


def _digest(text: str) -> str:
    """A short name for checkpoint folders: the same settings, the same folder."""
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _planner_rate(model: ObjectModel) -> tuple[int, int]:
    meta = model.metadata
    return int(meta["grasps_succeeded"]), int(meta["grasps_tried"])


def _seed(config: ExperimentConfig, *parts: int) -> int:
    ss = np.random.SeedSequence([config.seed, 77, *parts])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def select_settings(
    config: ExperimentConfig,
    output: str | Path,
    *,
    candidates: dict[str, TransferConfig] | None = None,
    scale: InnerScale | None = None,
    workers: int = 1,
    scheduler: Any = None,
    log: Any = print,
    restart: bool = False,
) -> dict[str, Any]:
    """Choose a candidate configuration per fold by nested leave-one-out (module docstring).

    Parameters
    ----------
    config : ExperimentConfig
        The experiment whose training models (simulated here, or resumed from
        ``output/checkpoints``) the selection runs on; its ``configs`` are not used.
    output : path
        The experiment's folder; writes ``selection.json`` and ``selection.md`` there.
    candidates : dict of str to TransferConfig, optional
        Default :data:`CANDIDATES`.
    scale : InnerScale, optional
    workers, scheduler
        See :func:`edgeparts.parallel.run_tasks`; results do not depend on them.
    log : callable, optional
        One line per step; ``None`` for silence.
    restart : bool
        Discard the results in every checkpoint the selection uses (the training grasps
        too) and compute them again. Without it, a checkpoint of other inputs or settings
        is refused, naming what changed (the keys hold the inputs' content digests).

    Returns
    -------
    dict
        The contents of ``selection.json``: per fold the chosen candidate, and per
        candidate its inner counts, rates and score.
    """
    candidates = dict(candidates or CANDIDATES)
    scale = scale or InnerScale()
    if not candidates:
        msg = "Expected at least one candidate configuration to choose from."
        raise InputError(msg)
    if len(config.objects) < 4:
        msg = (
            "Nested leave-one-out needs at least four objects (three training objects per "
            f"fold, two per inner library); got {len(config.objects)}."
        )
        raise InputError(msg)
    out = Path(output)
    work = RunLayout(out).selection
    meshes = experiment_meshes(config)
    models = {
        name: training_model(
            config, meshes[name], i, out, workers=workers, scheduler=scheduler, restart=restart
        )[0]
        for i, name in enumerate(config.objects)
    }
    names = list(config.objects)
    keys = sorted({_ranking_key(tc) for tc in candidates.values()})
    # One ranking per library of all objects but two, and per ranking setting.
    dictionaries = {}
    for excluded in itertools.combinations(range(len(names)), 2):
        library_names = tuple(n for i, n in enumerate(names) if i not in excluded)
        library = ObjectLibrary([models[n] for n in library_names])
        for k, key in enumerate(keys):
            tc = next(c for c in candidates.values() if _ranking_key(c) == key)
            tag = "-".join(library_names)
            dictionary, _ = rank_parts(
                library,
                n_parts=scale.n_parts,
                keep=1,
                settings=tc.settings,
                seed=_seed(config, *excluded, k),
                n_samples=scale.bc_samples,
                workers=workers,
                scheduler=scheduler,
                checkpoint=work / f"ranking-{_digest(key)}" / tag,
                progress=f"inner parts on {tag} ({k + 1}/{len(keys)})",
                restart=restart,
            )
            dictionaries[(frozenset(library_names), key)] = dictionary
    folds: dict[str, Any] = {}
    for o_i, held in enumerate(names):
        training = [n for n in names if n != held]
        rows: dict[str, Any] = {}
        for c_i, (cname, tc) in enumerate(candidates.items()):
            inner: dict[str, dict[str, Any]] = {}
            for t in training:
                dictionary = dictionaries[
                    (frozenset(n for n in training if n != t), _ranking_key(tc))
                ]
                got = transfer(
                    dictionary,
                    models[t].visual,
                    n_grasps=scale.n_eval,
                    rng=np.random.default_rng(_seed(config, o_i, names.index(t), c_i, 1)),
                    settings=tc.settings,
                    sample_bandwidth=tc.sample_bandwidth,
                )
                poses = geometry.transform_from_pq(got.positions, got.quaternions)
                batch = execute_poses(
                    meshes[t],
                    poses,
                    settings=config.sim,
                    workers=workers,
                    scheduler=scheduler,
                    checkpoint=work
                    / "executed"
                    / f"{held}-{t}-{cname}-{_digest(json.dumps(tc.as_dict(), sort_keys=True))}",
                    progress=None,
                    restart=restart,
                )
                k_t, n_t = int(batch.success.sum()), len(batch)
                kp, np_ = _planner_rate(models[t])
                score = math.log(((k_t + 0.5) / n_t) / ((kp + 0.5) / np_))
                inner[t] = {
                    "successes": k_t,
                    "total": n_t,
                    "planner": [kp, np_],
                    "log_ratio": score,
                    "part": {
                        "source": dictionary.parts[0].part.source,
                        "radius_m": dictionary.parts[0].part.radius,
                    },
                }
            mean = sum(float(v["log_ratio"]) for v in inner.values()) / len(inner)
            rows[cname] = {"inner": inner, "score": mean}
            if log is not None:
                ratios = ", ".join(f"{t} {math.exp(v['log_ratio']):.2f}x" for t, v in inner.items())
                log(f"without {held}, {cname}: {ratios}; geometric mean {math.exp(mean):.2f}x")
        best = max(rows, key=lambda n: (rows[n]["score"], -list(candidates).index(n)))
        folds[held] = {"chosen": best, "candidates": rows}
        if log is not None:
            log(f"fold {held}: chose {best}")
    result = {
        "schema": "edgeparts.experiment.selection",
        "version": 1,
        "seed": config.seed,
        "scale": {
            "n_parts": scale.n_parts,
            "n_eval": scale.n_eval,
            "bc_samples": scale.bc_samples,
        },
        "candidates": {n: tc.as_dict() for n, tc in candidates.items()},
        "folds": folds,
    }
    write_text_atomic(out / "selection.json", json.dumps(result, indent=2) + "\n")
    write_text_atomic(out / "selection.md", _markdown(result))
    return result


def _markdown(result: dict[str, Any]) -> str:
    names = list(result["candidates"])
    lines = [
        "# Settings chosen by nested leave-one-out",
        "",
        "Per fold (held-out object), each candidate's geometric-mean ratio of transfer to "
        "planner on the three training objects, each transferred to from parts ranked on the "
        f"other two ({result['scale']['n_parts']} parts, {result['scale']['n_eval']} executed "
        "grasps per inner transfer). The held-out object is never used. The chosen one is in "
        "bold.",
        "",
        "| candidate | " + " | ".join(result["folds"]) + " |",
        "|---|" + "---|" * len(result["folds"]),
    ]
    for n in names:
        cells = []
        for fold in result["folds"].values():
            ratio = math.exp(fold["candidates"][n]["score"])
            cells.append(f"**{ratio:.2f}x**" if fold["chosen"] == n else f"{ratio:.2f}x")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def selected_config(
    selection: str | Path | dict[str, Any], name: str = "default"
) -> TransferConfig:
    """The configuration a selection chose: per fold, the candidate that fold chose.

    Folds not in the selection (other objects) fall back on the candidate most folds chose
    (the earlier in the candidate list on a tie).

    Parameters
    ----------
    selection : path or dict
        ``selection.json`` (or its contents).
    name : str
        Name of the returned configuration.
    """
    data = selection
    if not isinstance(data, dict):
        data = json.loads(Path(selection).read_text(encoding="utf-8"))  # type: ignore[arg-type]
    if data.get("schema") != "edgeparts.experiment.selection":
        msg = f"Expected a selection written by select_settings, got schema {data.get('schema')!r}."
        raise InputError(msg)
    candidates = {n: TransferConfig.from_dict(c) for n, c in data["candidates"].items()}
    chosen = {fold: entry["chosen"] for fold, entry in data["folds"].items()}
    order = list(candidates)
    fallback = max(order, key=lambda n: (list(chosen.values()).count(n), -order.index(n)))
    return TransferConfig(
        name,
        candidates[fallback].settings,
        candidates[fallback].sample_bandwidth,
        per_fold=tuple((fold, candidates[c]) for fold, c in chosen.items()),
    )
