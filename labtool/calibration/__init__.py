"""Batch calibration of the hybrid model as specimens accumulate (docs/calibration.md).

Public API (stable; ``labtool predict`` and the report build on it):

- :func:`predict_mix` -> :class:`MixPrediction` (the model's ``Prediction``, a 95 % band,
  the calibration version and phi0 source it used)
- :func:`active_calibration`, :func:`load_calibration`, :func:`list_calibrations`,
  :func:`activate` -> :class:`Calibration` (``.version``, ``.to_json_dict()``, ``.report()``)
- :func:`fit_calibration` and :func:`cross_validate`; the store-level run is
  ``labtool.calibration.calibrate.calibrate`` (not exported here: the package attribute
  ``calibrate`` is the submodule of that name once anything has imported it)

docs/calibration.md describes what is fitted, the versions and the diagnostics.
"""

import importlib

# Exported names and the submodule that defines each. Loaded on first use (PEP 562), so that
# predicting or reporting does not import scipy.optimize, which only fitting needs.
_EXPORTS = {
    "CalibrationRun": "calibrate", "Settings": "calibrate",
    "fit_calibration": "calibrate", "cross_validate": "crossval",
    "DEFAULT_GYRATIONS": "predict", "MixPrediction": "predict", "predict_mix": "predict",
    "resolve_calibration": "predict",
    "Calibration": "result", "Diagnostic": "result", "Parameter": "result", "Relation": "result",
    "SpecimenFit": "result",
    "activate": "store", "active_calibration": "store", "list_calibrations": "store",
    "load_calibration": "store",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'labtool.calibration' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value
