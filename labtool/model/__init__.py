"""The hybrid compaction model (T. Man, paper Eqs. 3-10) as pure functions of arrays.

Public API (stable; the CLI, calibration and reports build on it):

- :class:`ModelOptions`, :func:`parse_option_assignments`, :data:`DEFAULT_PHI0`
- :func:`mix_inputs` -> :class:`MixInputs`; errors are :class:`ModelInputError`
- :func:`model_terms` -> :class:`ModelTerms` (g_vp and dphi_rp, independent of tau_rp, phi0)
- :func:`xi` (Eq. 9), :func:`combine` (Eq. 10 on terms), :func:`voids_bound` (its air-voids bound)
- :func:`predict_curve` -> :class:`Prediction`

The equations live one per function in ``gradation``, ``rheology``, ``viscoplastic``,
``rearrangement`` and ``redistribution``; docs/model.md is the model card.
"""

from .gradation import ModelInputError, SizeGroups
from .params import (CHOICES, DEFAULT_PHI0, RHEOLOGY, ModelOptions, option_names,
                     parse_option_assignments)
from .predict import (CSV_COLUMNS, MixInputs, ModelTerms, Prediction, Quantity, combine,
                      mix_inputs, model_terms, predict_curve, voids_bound,
                      voids_bound_slope)
from .redistribution import balancing_point, tau_rp_curve, xi

__all__ = [
    "CHOICES", "CSV_COLUMNS", "DEFAULT_PHI0", "RHEOLOGY", "MixInputs", "ModelInputError",
    "ModelOptions", "ModelTerms", "Prediction", "Quantity", "SizeGroups", "balancing_point",
    "combine", "mix_inputs", "model_terms", "option_names", "parse_option_assignments",
    "predict_curve", "tau_rp_curve", "voids_bound", "voids_bound_slope", "xi",
]
