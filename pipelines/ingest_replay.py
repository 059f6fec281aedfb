"""Compatibility alias of :mod:`edgeparts.pipelines.ingest.rerun_replay` (an ingest's replay).

Kept so that ``from edgeparts.pipelines.ingest_replay import replay_ingest`` keeps working;
new code imports :mod:`edgeparts.pipelines.ingest.rerun_replay`. Same names, same objects.
"""

from edgeparts.pipelines.ingest.rerun_replay import (
    EDGE_COLOUR,
    NAIVE_COLOUR,
    OCCLUDING_COLOUR,
    image_stamps,
    replay_ingest,
    replay_key,
)

__all__ = [
    "EDGE_COLOUR",
    "NAIVE_COLOUR",
    "OCCLUDING_COLOUR",
    "image_stamps",
    "replay_ingest",
    "replay_key",
]
