"""Mix design from a trial series: the trial mixes of one Design ID, the optimum binder
content at the target air voids, the properties and criteria checks there, and the model's
predicted series (docs/design.md).

Library functions (the CLI's ``labtool design`` and ``report --design`` call these):

- ``design_series(conn, design_id, target_va=4.0, criteria=None, extrapolate=False,
  include_flagged=False, predicted=True) -> dict``
- ``design_ids(conn) -> list[str]``, ``json_ready(result) -> dict``
"""

from labtool.design.series import DEFAULT_TARGET_VA_PCT, design_series, json_ready
from labtool.store.trials import design_ids

__all__ = ["DEFAULT_TARGET_VA_PCT", "design_ids", "design_series", "json_ready"]
