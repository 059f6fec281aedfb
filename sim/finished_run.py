"""Reading a finished paper-sim run back (:func:`edgeparts.sim.experiment.run_paper_sim`).

- :func:`record_paper_sim`: a rerun recording of the run (``edgeparts experiment paper-sim
  --rrd``).

Paths come from :class:`~edgeparts.sim.run_layout.RunLayout`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from edgeparts import io
from edgeparts.models import ObjectLibrary
from edgeparts.sim.experiment import ExperimentConfig
from edgeparts.sim.run_layout import RunLayout
from edgeparts.sim.simulate import load_batches

__all__ = ["record_paper_sim"]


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
    with viz.open_recording(rrd, key=key, name="paper-sim", blueprint=blueprint) as stream:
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
