"""Reading a finished paper-sim run back (:func:`edgeparts.sim.experiment.run_paper_sim`).

- :func:`fold_candidates`: one fold of the run, in the configuration it ran with (per-fold
  settings applied), its models and every ranked candidate part, read back from the fold's
  checkpoint (nothing is re-ranked when the checkpoint is complete): what the diagnostic
  benchmarks start from;
- :func:`record_paper_sim`: a rerun recording of the run (``edgeparts experiment paper-sim
  --rrd``).

Paths come from :class:`~edgeparts.sim.run_layout.RunLayout`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import io
from edgeparts.errors import EdgepartsError, InputError
from edgeparts.models import ObjectLibrary, ObjectModel, PartDictionary, RankedPart
from edgeparts.parts import RankingReport, rank_parts
from edgeparts.sim.experiment import ExperimentConfig, TransferConfig, load_run
from edgeparts.sim.run_layout import RunLayout
from edgeparts.sim.simulate import load_batches

__all__ = ["FoldCandidates", "fold_candidates", "record_paper_sim"]


@dataclass(frozen=True, eq=False)
class FoldCandidates:
    """One fold of a finished run (:func:`fold_candidates`).

    Attributes
    ----------
    layout : RunLayout
        The run's folder.
    config : ExperimentConfig
        The run's configuration.
    stored : dict
        The run's ``experiment.json``.
    held_out : str
        The fold's held-out object.
    transfer : TransferConfig
        The fold's configuration: the one asked for, with its per-fold settings for this
        fold applied (:meth:`TransferConfig.for_fold`).
    models : dict of str to ObjectModel
        Every object's training model, by name (the held-out one too: its visual model is
        what grasps are transferred to).
    ranking : RankingReport or None
        Every candidate part of the fold, best first (``ranking.ranked``), read back from
        the fold's checkpoint; None when not asked for.
    """

    layout: RunLayout
    config: ExperimentConfig
    stored: dict[str, Any]
    held_out: str
    transfer: TransferConfig
    models: dict[str, ObjectModel]
    ranking: RankingReport | None

    @property
    def training(self) -> tuple[str, ...]:
        """The fold's training objects: the run's objects but the held-out one, in order."""
        return tuple(name for name in self.config.objects if name != self.held_out)

    @property
    def candidates(self) -> list[RankedPart]:
        """Every candidate part of the fold, best first (``ranking.ranked``).

        Raises
        ------
        EdgepartsError
            If the fold was read with ``rank=False``.
        """
        if self.ranking is None:
            msg = f"The fold without {self.held_out} was read without its ranking (rank=False)."
            raise EdgepartsError(msg)
        return self.ranking.ranked

    @property
    def computed(self) -> int:
        """Candidates the ranking had to compute because the checkpoint lacked them."""
        return 0 if self.ranking is None else self.config.n_parts - self.ranking.resumed

    def dictionary(self) -> PartDictionary:
        """The dictionary the run learned for this fold (``dictionaries/CONFIG/NAME.npz``)."""
        return io.load_dictionary(self.layout.dictionary(self.transfer.name, self.held_out))


def fold_candidates(
    run: str | os.PathLike[str],
    held_out: str,
    config: str | None = None,
    *,
    rank: bool = True,
) -> FoldCandidates:
    """The fold of a finished run that holds ``held_out`` out, and its ranked candidates.

    Parameters
    ----------
    run : path
        The folder of a finished ``edgeparts experiment paper-sim`` run.
    held_out : str
        The fold: one of the run's objects.
    config : str, optional
        One of the run's configurations, by name (default: its main one, the first).
    rank : bool
        Read the fold's candidate parts back from its checkpoint (``rank_parts`` with the
        fold's own settings and seed; candidates missing from the checkpoint are computed,
        see :attr:`FoldCandidates.computed`). False: only the models and configurations.

    Returns
    -------
    FoldCandidates

    Raises
    ------
    InputError
        A folder without a finished run of this version, an unknown configuration or an
        object that is not one of the run's (each naming what the run holds).
    """
    layout = RunLayout(run)
    run_config, stored = load_run(layout.root)
    configs = {tc.name: tc for tc in run_config.configs}
    name = run_config.main.name if config is None else config
    if name not in configs:
        msg = (
            f"Expected config to be one of the run's configurations in {layout.root} "
            f"({', '.join(configs)}), got {config!r}."
        )
        raise InputError(msg)
    if held_out not in run_config.objects:
        msg = (
            f"Expected held_out to be one of the run's objects in {layout.root} "
            f"({', '.join(run_config.objects)}), got {held_out!r}."
        )
        raise InputError(msg)
    tc = configs[name].for_fold(held_out)
    models = {o: io.load_model(layout.model(o)) for o in run_config.objects}
    ranking = None
    if rank:
        _, ranking = rank_parts(
            ObjectLibrary([models[o] for o in run_config.objects if o != held_out]),
            n_parts=run_config.n_parts,
            keep=1,
            settings=tc.settings,
            seed=stored["seeds"][held_out]["parts"],
            n_samples=run_config.bc_samples,
            checkpoint=layout.parts_checkpoint(tc.name, held_out),
            progress=None,
        )
    return FoldCandidates(layout, run_config, stored, held_out, tc, models, ranking)


def record_paper_sim(
    config: ExperimentConfig, output: str | os.PathLike[str], rrd: str | os.PathLike[str]
) -> Path:
    """Write a rerun recording of a finished paper-sim run in ``output`` to ``rrd``.

    Training models (``world/objects``) and, per fold (``fold`` timeline), the held-out
    object, the best part of its dictionary, that part moved onto the object by each mode of
    its alignment (from ``experiment.json``, when the run recorded them) and the executed
    K = 1 transferred grasps, green where they succeeded (read back from the fold's
    transfer checkpoint), for the main configuration.
    """
    from edgeparts import viz

    layout = RunLayout(output)
    names = list(config.objects)
    models = [io.load_model(layout.model(name)) for name in names]
    k = 1 if 1 in config.ks else min(config.ks)
    key = {"command": "experiment paper-sim", "config": config.as_dict()}
    stored = json.loads(layout.experiment_json.read_text(encoding="utf-8"))
    main = config.main.name
    folds = {f["held_out"]: f for f in stored.get("folds", {}).get(main, [])}
    blueprint = viz.default_blueprint(logs=None)
    with viz.open_rrd(rrd, key=key, name="paper-sim", blueprint=blueprint) as stream:
        viz.log_library(stream, ObjectLibrary(models))
        x = 0.0
        for i, (name, model) in enumerate(zip(names, models, strict=True)):
            dictionary = io.load_dictionary(layout.dictionary(main, name))
            batch = load_batches(layout.transfer_checkpoint(main, k, name), config.sim.threshold)
            offset = np.array([x, 0.0, -0.5])  # below the training models
            modes = folds.get(name, {}).get(f"k{k}", {}).get("alignments")
            viz.log_experiment_fold(
                stream,
                i,
                model,
                dictionary[0],
                batch.requested,
                batch.success,
                offset=offset,
                alignments=None if not modes else modes[0],
            )
            x += 2.0 * model.diameter + 0.15
    return Path(rrd)
