"""Stereo and hand-eye calibration from checkerboard images (``edgeparts.calibration``).

- :mod:`~edgeparts.calibration.boards`: the board model, detection, one canonical corner order;
- :mod:`~edgeparts.calibration.stereo`: OpenCV stereo calibration, report, rectified preview;
- :mod:`~edgeparts.calibration.plots`: the report's figures (reprojection errors, coverage);
- :mod:`~edgeparts.calibration.bundle_adjustment`: pycolmap rig bundle adjustment;
- :mod:`~edgeparts.calibration.handeye`: hand-eye calibration (AX = XB) and its residuals;
- :mod:`~edgeparts.calibration.workflow`: board images (files or a recording) in, a folder of
  calibration files out (what ``edgeparts calibrate`` runs);
- :mod:`~edgeparts.calibration.board_render`: exact rendered boards for tests and benchmarks.

See ``docs/calibration.md``. Submodules load on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Checkerboard": "boards",
    "Detector": "boards",
    "canonical_corner_order": "boards",
    "detect_corners": "boards",
    "refine_corners": "boards",
    "StageResult": "stereo",
    "StereoCalibration": "stereo",
    "calibrate_stereo": "stereo",
    "detect_pair": "stereo",
    "match_pair_orders": "stereo",
    "rectified_preview": "stereo",
    "stereo_report": "stereo",
    "corner_coverage": "plots",
    "coverage_figure": "plots",
    "reprojection_figure": "plots",
    "RigRefinement": "bundle_adjustment",
    "refine_stereo_rig": "bundle_adjustment",
    "HandEyeCalibration": "handeye",
    "HandEyeMethod": "handeye",
    "HandEyeSetup": "handeye",
    "RobotPoses": "handeye",
    "board_poses": "handeye",
    "calibrate_hand_eye": "handeye",
    "hand_eye_report": "handeye",
    "read_robot_poses": "handeye",
    "HandEyeResult": "workflow",
    "StereoResult": "workflow",
    "calibrate_hand_eye_folder": "workflow",
    "calibrate_stereo_bag": "workflow",
    "calibrate_stereo_folder": "workflow",
    "random_board_poses": "board_render",
    "render_board": "board_render",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        msg = f"module {__name__!r} has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
