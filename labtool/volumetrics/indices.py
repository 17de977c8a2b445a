"""Compaction indices from one densification curve G(N) = %Gmm at gyration N.

All functions take the recorded gyration numbers ``n`` (strictly increasing; an N = 0 row
is allowed, a log may also start at N = 1 or later) and the corrected %Gmm ``g`` at each.
Between recorded gyrations the curve is read as a straight line in N; nothing is read
beyond the first or last record except where a function says it extrapolates.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

CDI_START_N = 8
CDI_END_PCT = 92.0
TDI_START_PCT = 92.0
TDI_END_PCT = 98.0
LOCKING_RULE = "2-2-3"
LOCKING_RESOLUTION_MM = 0.1


def _as_arrays(n, g) -> tuple[np.ndarray, np.ndarray]:
    n = np.asarray(n, dtype=float)
    g = np.asarray(g, dtype=float)
    if n.shape != g.shape or n.ndim != 1 or n.size == 0:
        raise ValueError("gyration and %Gmm must be 1-d arrays of the same, non-zero length")
    if np.any(np.diff(n) <= 0):
        raise ValueError("gyration numbers must be strictly increasing")
    return n, g


def pct_gmm_at(n, g, at_n: float) -> float | None:
    """%Gmm at gyration ``at_n``; linear between records, ``None`` outside the log."""
    n, g = _as_arrays(n, g)
    if at_n < n[0] or at_n > n[-1]:
        return None
    return float(np.interp(at_n, n, g))


def n_at_pct_gmm(n, g, level_pct: float) -> float | None:
    """First gyration at which G reaches ``level_pct`` (N89, N92, ...), or ``None``.

    Linear between the last record below the level and the first at or above it. When
    the first record is already at or above the level, that record's N is returned (the
    level was reached at or before it).
    """
    n, g = _as_arrays(n, g)
    reached = np.nonzero(g >= level_pct)[0]
    if reached.size == 0:
        return None
    i = int(reached[0])
    if i == 0:
        return float(n[0])
    n0, n1, g0, g1 = n[i - 1], n[i], g[i - 1], g[i]
    return float(n0 + (level_pct - g0) * (n1 - n0) / (g1 - g0))


@dataclass(frozen=True)
class LogLinearFit:
    """G = c1 + k·log10(N) fitted by least squares over ``n_from..n_to`` (recorded N)."""

    k: float
    c1: float
    n_from: float
    n_to: float
    points: int
    r2: float

    def to_dict(self) -> dict:
        return asdict(self)


def log_linear_fit(n, g, n_from: float = 1, n_to: float | None = None) -> LogLinearFit | None:
    """Slope k [%Gmm per decade] and intercept C1 [%Gmm at N = 1] of G = C1 + k·log10(N).

    Uses the recorded points with ``n_from <= N <= n_to`` and N >= 1 (log10 0 is
    undefined; N = 0 rows are left out). ``n_to=None`` means the last record. The range
    actually used is stored with the result. ``None`` with fewer than two points.
    """
    n, g = _as_arrays(n, g)
    upper = n[-1] if n_to is None else n_to
    keep = (n >= max(n_from, 1)) & (n <= upper)
    if np.count_nonzero(keep) < 2:
        return None
    x = np.log10(n[keep])
    y = g[keep]
    k, c1 = np.polyfit(x, y, 1)
    resid = y - (c1 + k * x)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 1.0
    return LogLinearFit(float(k), float(c1), float(n[keep][0]), float(n[keep][-1]),
                        int(np.count_nonzero(keep)), r2)


def _area_above(n: np.ndarray, g: np.ndarray, n_a: float, n_b: float, baseline: float) -> float:
    """Trapezoid area of (G - baseline) over N in [n_a, n_b], inside the recorded range."""
    if n_b <= n_a:
        return 0.0
    inner = (n > n_a) & (n < n_b)
    xs = np.concatenate(([n_a], n[inner], [n_b]))
    ys = np.interp(xs, n, g) - baseline
    return float(np.sum((ys[1:] + ys[:-1]) * np.diff(xs)) / 2.0)


@dataclass(frozen=True)
class DensificationIndex:
    """CDI or TDI with how it was obtained.

    ``value`` in %Gmm·gyrations. ``baseline`` says which horizontal line the area stands
    on; ``extrapolated`` is True when part of the area lies beyond the last record.
    """

    value: float | None
    baseline: str
    n_from: float | None
    n_to: float | None
    extrapolated: bool = False
    note: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def cdi(n, g, start_n: float = CDI_START_N, end_pct: float = CDI_END_PCT,
        baseline: str | float = "start") -> DensificationIndex:
    """Construction densification index: area under G from ``start_n`` to N(end_pct).

    ``baseline="start"`` (default) measures the area above the horizontal line at
    G(start_n); a number measures it above that %Gmm instead (``0`` gives the whole area
    under the curve, as some implementations do). Lower CDI: easier to compact.
    When the curve reaches ``end_pct`` before ``start_n`` the area is 0 (noted);
    when it never reaches it, or the log does not cover ``start_n``, the value is None.
    """
    n, g = _as_arrays(n, g)
    g_start = pct_gmm_at(n, g, start_n)
    base_name = f"G(N={start_n:g})" if baseline == "start" else f"{float(baseline):g} %Gmm"
    if g_start is None:
        return DensificationIndex(None, base_name, None, None,
                                  note=f"log does not cover N = {start_n:g}")
    base = g_start if baseline == "start" else float(baseline)
    n_end = n_at_pct_gmm(n, g, end_pct)
    if n_end is None:
        return DensificationIndex(None, base_name, start_n, None,
                                  note=f"curve never reaches {end_pct:g} %Gmm")
    if n_end <= start_n:
        return DensificationIndex(0.0, base_name, start_n, n_end,
                                  note=f"{end_pct:g} %Gmm reached at N = {n_end:.3g}, "
                                       f"before N = {start_n:g}")
    return DensificationIndex(_area_above(n, g, start_n, n_end, base), base_name,
                              start_n, n_end)


def _log_area(g_last: float, n_last: float, k: float, n_b: float, base: float) -> float:
    """Area of (G - base) over [n_last, n_b] for G = g_last + k·log10(N/n_last)."""
    # integral of log10(N/a) dN from a to b = (b·ln(b/a) - (b - a)) / ln 10
    integral_log = (n_b * math.log(n_b / n_last) - (n_b - n_last)) / math.log(10.0)
    return (g_last - base) * (n_b - n_last) + k * integral_log


def tdi(n, g, start_pct: float = TDI_START_PCT, end_pct: float = TDI_END_PCT,
        baseline: str | float = "start", extrapolate: bool = True) -> DensificationIndex:
    """Traffic densification index: area under G from N(start_pct) to N(end_pct).

    ``baseline="start"`` (default) measures the area above the horizontal line at
    ``start_pct`` (92 %Gmm); a number uses that %Gmm instead. Higher TDI: more resistance
    to densification under traffic.

    An Ndes specimen often stops before 98 %Gmm. With ``extrapolate=True`` the curve is
    then continued from its last record with the log-linear slope k fitted to the records
    from N(start_pct) on, G = G_last + k·log10(N/N_last), until it reaches ``end_pct``;
    the result is flagged ``extrapolated`` and the note gives the extrapolated N.
    """
    n, g = _as_arrays(n, g)
    base = start_pct if baseline == "start" else float(baseline)
    base_name = f"{base:g} %Gmm"
    n_start = n_at_pct_gmm(n, g, start_pct)
    if n_start is None:
        return DensificationIndex(None, base_name, None, None,
                                  note=f"curve never reaches {start_pct:g} %Gmm")
    n_end = n_at_pct_gmm(n, g, end_pct)
    if n_end is not None:
        return DensificationIndex(_area_above(n, g, n_start, n_end, base), base_name,
                                  n_start, n_end)
    if not extrapolate:
        return DensificationIndex(None, base_name, n_start, None,
                                  note=f"curve never reaches {end_pct:g} %Gmm")
    fit = log_linear_fit(n, g, n_from=n_start)
    if fit is None or fit.k <= 0:
        return DensificationIndex(None, base_name, n_start, None,
                                  note=f"curve never reaches {end_pct:g} %Gmm and too few "
                                       "rising records after it reaches "
                                       f"{start_pct:g} to extrapolate")
    n_last, g_last = float(n[-1]), float(g[-1])
    n_end = n_last * 10.0 ** ((end_pct - g_last) / fit.k)
    value = _area_above(n, g, n_start, n_last, base) + _log_area(g_last, n_last, fit.k,
                                                                 n_end, base)
    return DensificationIndex(value, base_name, n_start, n_end, extrapolated=True,
                              note=f"extrapolated beyond the last record N = {n_last:g} to "
                                   f"N({end_pct:g}) = {n_end:.1f} with k = {fit.k:.3f} "
                                   f"fitted over N = {fit.n_from:g}..{fit.n_to:g}")


def parse_locking_rule(rule: str) -> tuple[int, ...]:
    """'2-2-3' -> (2, 2, 3). Each number is a run of equal heights, in order."""
    try:
        runs = tuple(int(part) for part in rule.split("-"))
    except ValueError:
        runs = ()
    if not runs or any(r < 1 for r in runs):
        raise ValueError(f"locking-point rule {rule!r}: expected run lengths like '2-2-3'")
    return runs


@dataclass(frozen=True)
class LockingPoint:
    """First gyration of the last run of the matched pattern; ``None`` when not found."""

    n: float | None
    rule: str
    resolution_mm: float
    reading: str

    def to_dict(self) -> dict:
        return asdict(self)


def locking_point(n, height_mm, rule: str = LOCKING_RULE,
                  resolution_mm: float = LOCKING_RESOLUTION_MM) -> LockingPoint:
    """Locking point from the height log.

    Heights are rounded to ``resolution_mm`` and grouped into runs of consecutive equal
    heights. The rule "a-b-c" asks for consecutive runs, the first at least ``a`` long,
    the next at least ``b``, the last at least ``c``; the locking point is the first
    gyration of that last run, for the first place the pattern occurs. The default
    "2-2-3" is the Illinois rule (three equal heights after two pairs of equal heights);
    "3-3" asks for two consecutive runs of three.
    """
    wanted = parse_locking_rule(rule)
    n, h = _as_arrays(n, height_mm)
    steps = np.rint(h / resolution_mm).astype(np.int64)
    starts = [0] + [i for i in range(1, steps.size) if steps[i] != steps[i - 1]]
    lengths = [b - a for a, b in zip(starts, starts[1:] + [steps.size])]
    reading = (f"runs of equal heights at {resolution_mm:g} mm, lengths at least {rule}; "
               "first gyration of the last run")
    m = len(wanted)
    for j in range(len(lengths) - m + 1):
        if all(lengths[j + i] >= wanted[i] for i in range(m)):
            return LockingPoint(float(n[starts[j + m - 1]]), rule, resolution_mm, reading)
    return LockingPoint(None, rule, resolution_mm, reading)
