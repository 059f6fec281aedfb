"""From a recorded grasp exploration to an object model (v_o of edges, g_o of grasps).

The package's modules: :mod:`~edgeparts.pipelines.ingest.pipeline` (:func:`ingest` and its
result), :mod:`~edgeparts.pipelines.ingest.settings` (:class:`IngestSettings`),
:mod:`~edgeparts.pipelines.ingest.report` (:class:`IngestReport`),
:mod:`~edgeparts.pipelines.ingest.poses` (tf look-ups and robust pose averages) and
:mod:`~edgeparts.pipelines.ingest.rerun_replay` (the rerun replay of an ingest,
:func:`~edgeparts.pipelines.ingest.rerun_replay.replay_ingest`). See
:mod:`edgeparts.pipelines.ingest.pipeline` for what :func:`ingest` does, step by step.
"""

from edgeparts.pipelines.ingest.pipeline import IngestResult, ingest
from edgeparts.pipelines.ingest.report import IngestReport
from edgeparts.pipelines.ingest.settings import IngestSettings, ObjectPoseSource

__all__ = ["IngestReport", "IngestResult", "IngestSettings", "ObjectPoseSource", "ingest"]
