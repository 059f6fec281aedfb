"""Stereo and hand-eye calibration (``edgeparts.calibration``); built in the perception issue."""
