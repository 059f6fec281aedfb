"""The paper's Sec. V-B: generality of pan parts on the knife and of knife parts on the pan.

:mod:`~edgeparts.pipelines.real_robot.run` (the experiment end to end and its inputs; its
docstring describes the method and the seeding), :mod:`~edgeparts.pipelines.real_robot.scoring`
(cutting and scoring the parts, the interior-optimum test) and
:mod:`~edgeparts.pipelines.real_robot.report` (CSV tables, Fig. 11-13, the Markdown report).
"""

from edgeparts.pipelines.real_robot.report import plot_fig11
from edgeparts.pipelines.real_robot.run import (
    OUTPUT_FILES,
    RECORDING_SCHEMA,
    load_object,
    record_explorations,
    run_real_robot,
)
from edgeparts.pipelines.real_robot.scoring import (
    CSV_COLUMNS,
    PAPER,
    OptimumTest,
    ScoredParts,
    interior_optimum,
    score_parts,
    with_grasp_bandwidth,
)

__all__ = [
    "CSV_COLUMNS",
    "OUTPUT_FILES",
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
