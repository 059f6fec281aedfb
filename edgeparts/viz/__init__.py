"""Replays and figures: rerun recordings of what the method did, and the paper's plots.

Rerun (``.rrd`` files, opened with the ``rerun`` viewer):

- :func:`open_rrd` a reproducible recording written atomically to a file (recording
  id from a key, no wall-clock timeline, ``world`` RIGHT_HAND_Z_UP, an optional default
  blueprint from :func:`default_blueprint`); :func:`recording_id`; :func:`encoded_image`
  (JPEG / PNG images for replays), :func:`clear_entities`.
- :func:`log_oriented_points`, :func:`log_grasps` (gripper glyphs in the palm frame of
  :mod:`edgeparts.sim.hand`), :func:`log_object_model`, :func:`log_part`,
  :func:`log_transform`: the primitives.
- :func:`log_alignment` a part's alignment search (``search_step`` timeline, one chain per
  hypothesis, from ``edgeparts.pose.align(..., trace=[])``), its best pose, the grasps it
  transfers (h_o) against the object's own g_o, and f(p, o);
  :func:`log_part_alignments` does it for every part of a dictionary.
- :func:`log_ranking` / :func:`replay_ranking` a learned dictionary over its library
  (``part`` timeline), :func:`log_library`, :func:`log_transfer` (Eq. 12 grasps by part),
  :func:`log_experiment_fold` (executed grasps by success, ``fold`` timeline).
- :func:`replay_files` saved files (models, libraries, dictionaries, grasps, densities) into
  one recording, each kind with the replays above (``edgeparts replay``).

Figures (matplotlib, Agg, PNG or SVG by suffix, written atomically; each returns its
``Figure``): :func:`plot_generality_vs_size` (Fig. 11), :func:`plot_table3` (Table III
bars with 95% intervals; :func:`table3_rows` reads them from ``experiment.json``),
:func:`plot_part_panels` (Fig. 6/12/13 style), :func:`save_figure`.

Every entity path and timeline is listed in ``docs/replay.md``. rerun and matplotlib are
imported only when a function needs them.
"""

from __future__ import annotations

import warnings
from typing import Any

# The modules: recording (rerun primitives) <- replay <- file_replay; figures (matplotlib);
# this package's __init__ is the API.
from edgeparts.viz.figures import (
    plot_generality_vs_size,
    plot_part_panels,
    plot_table3,
    save_figure,
    table3_rows,
    wilson_interval,
)
from edgeparts.viz.file_replay import replay_files
from edgeparts.viz.recording import (
    APPLICATION_ID,
    IMAGE_FORMATS,
    STRIPS_PER_GRASP,
    SUCCESS_COLOURS,
    clear_entities,
    colours_from_values,
    default_blueprint,
    encoded_image,
    entity_name,
    gripper_glyph,
    log_grasps,
    log_object_model,
    log_oriented_points,
    log_part,
    log_scalar,
    log_transform,
    open_rrd,
    recording_id,
)
from edgeparts.viz.replay import (
    log_alignment,
    log_experiment_fold,
    log_library,
    log_part_alignments,
    log_ranking,
    log_transfer,
    replay_ranking,
)

__all__ = [
    "APPLICATION_ID",
    "IMAGE_FORMATS",
    "STRIPS_PER_GRASP",
    "SUCCESS_COLOURS",
    "clear_entities",
    "colours_from_values",
    "default_blueprint",
    "encoded_image",
    "entity_name",
    "gripper_glyph",
    "log_alignment",
    "log_experiment_fold",
    "log_grasps",
    "log_library",
    "log_object_model",
    "log_oriented_points",
    "log_part",
    "log_part_alignments",
    "log_ranking",
    "log_scalar",
    "log_transfer",
    "log_transform",
    "open_rrd",
    "plot_generality_vs_size",
    "plot_part_panels",
    "plot_table3",
    "recording_id",
    "replay_files",
    "replay_ranking",
    "save_figure",
    "table3_rows",
    "wilson_interval",
]


def __getattr__(name: str) -> Any:
    # ``open_recording`` was this function's name until 0.1: it also named
    # :func:`edgeparts.bags.open_recording` (a bag), so the .rrd one is now ``open_rrd``.
    if name == "open_recording":
        warnings.warn(
            "edgeparts.viz.open_recording is now edgeparts.viz.open_rrd "
            "(edgeparts.bags.open_recording opens a bag)",
            DeprecationWarning,
            stacklevel=2,
        )
        return open_rrd
    msg = f"module {__name__!r} has no attribute {name!r}"
    raise AttributeError(msg)
