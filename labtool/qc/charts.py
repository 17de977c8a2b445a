"""Individuals and moving-range control charts and the run rules, on plain lists of numbers.

A production mix gives one value per specimen and quantity, in compaction order. The charts
are the Shewhart individuals (X) and moving-range (mR) charts:

- moving range mR_i = |x_i − x_(i−1)|, its mean mR̄ over the series;
- process sigma estimated from it, σ̂ = mR̄ / d2 with d2 = 1.128 (two-point ranges);
- X chart: centre line x̄ (the mean of the points), control limits x̄ ± 3·σ̂ (= x̄ ± 2.66·mR̄);
- mR chart: centre line mR̄, upper limit D4·mR̄ with D4 = 3.267, no lower limit.

Control limits describe what the process does; the tolerance limits (the agency's, from the
criteria set) say what it must do. Both are drawn and both are checked.

Run rules, each reported once per episode with every specimen involved:

- ``beyond tolerance``: a point outside the tolerance limits;
- ``beyond control limits``: a point outside x̄ ± 3σ̂;
- ``moving range``: a moving range above D4·mR̄ (a jump between two specimens);
- ``run``: RUN_LENGTH or more points in a row on one side of the centre line (a point on
  the line ends a run);
- ``trend``: TREND_LENGTH or more points in a row, each higher (or each lower) than the one
  before (an equal value ends a trend).
"""

from __future__ import annotations

import math
import statistics

D2 = 1.128
"""Mean range of two normal observations in units of sigma (moving ranges of span 2)."""
D4 = 3.267
"""Upper limit factor of a range chart of span 2."""
SIGMA_LIMITS = 3.0
RUN_LENGTH = 8
"""Points in a row on one side of the centre line that signal a shift."""
TREND_LENGTH = 6
"""Points in a row steadily rising or falling that signal a trend."""


def control_limits(values: list[float]) -> dict:
    """Centre line, sigma estimate and control limits of the X and mR charts of ``values``
    (None where fewer than two points make them unknown)."""
    out: dict[str, float | None] = {"n": len(values), "centre": None, "sd": None, "mr_centre": None, "sigma": None,
           "lcl": None, "ucl": None, "mr_ucl": None, "min": None, "max": None}
    if not values:
        return out
    centre = statistics.fmean(values)
    out.update(centre=centre, min=min(values), max=max(values))
    if len(values) < 2:
        return out
    mr = [r for r in moving_ranges(values)[1:] if r is not None]  # only the first range is None
    mr_bar = statistics.fmean(mr)
    sigma = mr_bar / D2
    out.update(sd=statistics.stdev(values), mr_centre=mr_bar, sigma=sigma,
               lcl=centre - SIGMA_LIMITS * sigma, ucl=centre + SIGMA_LIMITS * sigma,
               mr_ucl=D4 * mr_bar)
    return out


def moving_ranges(values: list[float]) -> list[float | None]:
    """|x_i − x_(i−1)|; None for the first point."""
    return [None] + [abs(b - a) for a, b in zip(values, values[1:])]


def _runs(sides: list[int], length: int) -> list[tuple[int, int, int]]:
    """(first, last, side) of each stretch of at least ``length`` equal non-zero sides."""
    out, start = [], 0
    for i in range(1, len(sides) + 1):
        if i == len(sides) or sides[i] != sides[start]:
            if sides[start] != 0 and i - start >= length:
                out.append((start, i - 1, sides[start]))
            start = i
    return out


def run_rules(ids: list[str], values: list[float], limits: dict, low: float | None = None,
              high: float | None = None) -> list[dict]:
    """Every signal of the series: points beyond the tolerance limits ``low``/``high``
    (either may be None), beyond the control limits of ``limits`` (``control_limits``), jumps
    in the moving range, runs and trends. Each flag names its rule, the specimens involved
    (indexes ``first``..``last`` into the series) and says what was seen."""
    flags: list[dict] = []

    def flag(rule: str, first: int, last: int, text: str) -> None:
        flags.append({"rule": rule, "first": first, "last": last, "specimens": ids[first:last + 1], "text": text})

    for i, x in enumerate(values):
        if low is not None and x < low:
            flag("beyond tolerance", i, i, f"{x:.4g} below the lower tolerance limit {low:.4g}")
        elif high is not None and x > high:
            flag("beyond tolerance", i, i, f"{x:.4g} above the upper tolerance limit {high:.4g}")
    centre, lcl, ucl = limits["centre"], limits["lcl"], limits["ucl"]
    if lcl is not None and limits["sigma"] > 0:
        for i, x in enumerate(values):
            if x < lcl or x > ucl:
                which = "below the lower" if x < lcl else "above the upper"
                flag("beyond control limits", i, i, f"{x:.4g} {which} control limit {lcl if x < lcl else ucl:.4g}")
        mr = moving_ranges(values)
        for i in range(1, len(values)):
            if mr[i] > limits["mr_ucl"]:
                flag("moving range", i - 1, i, f"moving range {mr[i]:.4g} above its limit {limits['mr_ucl']:.4g}")
    if centre is not None:
        sides = [0 if x == centre else (1 if x > centre else -1) for x in values]
        for first, last, side in _runs(sides, RUN_LENGTH):
            flag("run", first, last, f"{last - first + 1} points in a row {'above' if side > 0 else 'below'} "
                                     f"the centre line {centre:.4g}")
    steps = [0] + [0 if b == a else (1 if b > a else -1) for a, b in zip(values, values[1:])]
    # a trend of k points is k - 1 steps the same way
    for first, last, side in _runs(steps[1:], TREND_LENGTH - 1):
        flag("trend", first, last + 1, f"{last - first + 2} points in a row each "
                                       f"{'higher' if side > 0 else 'lower'} than the one before")
    flags.sort(key=lambda f: (f["first"], f["rule"]))
    return flags


def is_number(x) -> bool:
    """Whether ``x`` is a finite int or float (a value a control chart can plot).

    Parameters
    ----------
    x : object

    Returns
    -------
    bool
    """
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)
