"""Where a paper-sim run keeps its files: the one place that knows the folder's layout.

:func:`edgeparts.sim.experiment.run_paper_sim` writes, and everything that reads a finished
run back (:mod:`edgeparts.sim.finished_run`, the dynamic oracle, the nested selection, the
diagnostic benchmarks) finds, in the output folder OUT:

- ``models/NAME.npz``: the training models;
- ``dictionaries/CONFIG/NAME.npz``: the parts configuration CONFIG learned without NAME;
- ``checkpoints/grasps-NAME/``: the surface-normal grasps of Table II;
- ``checkpoints/CONFIG/parts-without-NAME/``: the ranking of the fold that holds NAME out;
- ``checkpoints/CONFIG/transfer-kK-NAME/``: the executed transferred grasps (K parts);
- ``checkpoints/CONFIG/own-NAME/``: grasps drawn from NAME's own g_o (Table III's reference);
- ``checkpoints/selection/``: the nested leave-one-out selection;
- ``experiment.json`` and the tables beside it (see :mod:`edgeparts.sim.experiment`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunLayout"]


@dataclass(frozen=True)
class RunLayout:
    """The paths of a paper-sim output folder (module docstring).

    Attributes
    ----------
    root : Path
        The output folder.
    """

    root: Path

    def __init__(self, root: str | os.PathLike[str]) -> None:
        object.__setattr__(self, "root", Path(root))

    @property
    def models(self) -> Path:
        """``OUT/models``, the training models."""
        return self.root / "models"

    @property
    def dictionaries(self) -> Path:
        """``OUT/dictionaries``, one folder per configuration."""
        return self.root / "dictionaries"

    @property
    def checkpoints(self) -> Path:
        """``OUT/checkpoints``: its existence marks a run that a rerun resumes."""
        return self.root / "checkpoints"

    @property
    def selection(self) -> Path:
        """``OUT/checkpoints/selection``, the nested selection's checkpoints."""
        return self.checkpoints / "selection"

    @property
    def experiment_json(self) -> Path:
        """``OUT/experiment.json``, written last: a finished run has it."""
        return self.root / "experiment.json"

    def model(self, name: str) -> Path:
        """The training model of object ``name``."""
        return self.models / f"{name}.npz"

    def dictionary(self, config: str, held_out: str) -> Path:
        """The dictionary configuration ``config`` learned without ``held_out``."""
        return self.dictionaries / config / f"{held_out}.npz"

    def grasps_checkpoint(self, name: str) -> Path:
        """The surface-normal grasps simulated on ``name`` (Table II)."""
        return self.checkpoints / f"grasps-{name}"

    def parts_checkpoint(self, config: str, held_out: str) -> Path:
        """The ranked candidate parts of the fold that holds ``held_out`` out."""
        return self.checkpoints / config / f"parts-without-{held_out}"

    def transfer_checkpoint(self, config: str, k: int, held_out: str) -> Path:
        """The transferred grasps executed on ``held_out`` with the ``k`` best parts."""
        return self.checkpoints / config / f"transfer-k{k}-{held_out}"

    def own_checkpoint(self, config: str, name: str) -> Path:
        """The grasps drawn from ``name``'s own g_o with ``config``'s kernel."""
        return self.checkpoints / config / f"own-{name}"
