"""Batch calibration of the hybrid model as specimens accumulate (MODEL.md §5, issue 4).

Public API (stable; ``labtool predict`` and the report build on it):

- :func:`predict_mix` -> :class:`MixPrediction` (the model's ``Prediction``, a 95 % band,
  the calibration version and phi0 source it used)
- :func:`active_calibration`, :func:`load_calibration`, :func:`list_calibrations`,
  :func:`activate` -> :class:`Calibration` (``.version``, ``.to_json_dict()``, ``.report()``)
- :func:`calibrate` (fit, optionally store) and :func:`cross_validate`

docs/calibration.md describes what is fitted, the versions and the diagnostics.
"""

from .calibrate import CalibrationRun, Settings, calibrate, fit_calibration
from .crossval import cross_validate
from .predict import DEFAULT_GYRATIONS, MixPrediction, predict_mix, resolve_calibration
from .result import Calibration, Diagnostic, Parameter, Relation, SpecimenFit
from .store import activate, active_calibration, list_calibrations, load_calibration

__all__ = [
    "DEFAULT_GYRATIONS", "Calibration", "CalibrationRun", "Settings", "calibrate",
    "cross_validate", "fit_calibration", "Diagnostic", "MixPrediction", "Parameter", "Relation",
    "SpecimenFit", "activate", "active_calibration", "list_calibrations", "load_calibration",
    "predict_mix", "resolve_calibration",
]
