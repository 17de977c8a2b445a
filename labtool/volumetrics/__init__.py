"""Superpave volumetrics, compaction indices and criteria checks (docs/volumetrics.md).

Public API (kept stable for the CLI and the report):

- ``specimen_volumetrics(curve, mix, criteria=None, ndes=None, **options) -> dict``
- ``mix_volumetrics(mix, curves, criteria=None, ndes=None, **options) -> dict``
- ``load_criteria(name_or_path=None, search_dirs=None) -> CriteriaSet``
- ``list_criteria(search_dirs=None) -> list[dict]``

The formulas (``labtool.volumetrics.formulas``) and the curve indices
(``labtool.volumetrics.indices``) are plain functions usable on their own.
"""

from labtool.volumetrics.analysis import mix_properties, mix_volumetrics, specimen_volumetrics
from labtool.volumetrics.criteria import (
    CRITERIA_DIR_ENV,
    DEFAULT_CRITERIA,
    CriteriaError,
    CriteriaSet,
    Levels,
    check_values,
    list_criteria,
    load_criteria,
)

__all__ = [
    "CRITERIA_DIR_ENV",
    "DEFAULT_CRITERIA",
    "CriteriaError",
    "CriteriaSet",
    "Levels",
    "check_values",
    "list_criteria",
    "load_criteria",
    "mix_properties",
    "mix_volumetrics",
    "specimen_volumetrics",
]
