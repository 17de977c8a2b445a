"""The Gmm a production specimen is judged against (docs/qc.md, "The Gmm of a production
specimen"): a rule of the store, as the specimen listing, volumetrics, an import's replicate
check, production QC and the sheets all apply it.

A plant lab runs a Rice test (AASHTO T 209) on the day's production and judges the day's
specimens against it, not against a season's mean. For each specimen, in order:

1. ``own``: the Rice that came with its log (stored as sample ``log <specimen id>``), or the
   Rice of the sample its log names (a ``Production sample`` metadata row matching a Rice result's
   sample of the same mix);
2. ``day``: the mean of the mix's Rice tests of the specimen's compaction date;
3. ``earlier``: the mean of the Rice tests of the nearest earlier date, at most
   ``window_days`` before;
4. ``design``: the mean of the mix's Rice results that belong to no specimen (the design's);
5. none: no Gmm, %Gmm not available (said in ``source``).

A Rice test's date is its specimen's date (a log's Rice), or the earliest date of the
specimens naming its sample. Nothing is stored: the Gmm is computed from the stored records
each time, and a specimen's Gmm depends only on Rice tests of its own date or earlier (or
the design's), so a later day's results never move an earlier one.
"""

from __future__ import annotations

import datetime as dt
import json
import sqlite3
import statistics
from dataclasses import dataclass

from labtool.records import natural_sorted
from labtool.store.queries import compaction_date

LOG_SAMPLE_PREFIX = "log "
"""Sample name the importer gives a Gmm found in a specimen's log (``log <specimen id>``)."""
SAMPLE_LABELS = ("production sample", "plant sample")
"""Log metadata labels (any case) naming the production sample a specimen was made from."""
RICE_WINDOW_DAYS = 7
"""Default: how many days back a specimen without a Rice of its own day looks for one."""
SOURCE_NAMES = {"own": "with their own Rice", "day": "with the mean of their day's Rice tests",
                "earlier": "with the nearest earlier day's Rice", "design": "with the mix design's Gmm",
                "none": "without a Gmm (no Rice on or before their date within the window, no design Rice)"}
"""How the sheet names each source of a specimen's production Gmm."""
GMM_POINTS = ("test", "day")
"""What one point of the Gmm chart is: one Rice test, or one day's mean."""


@dataclass(frozen=True)
class RiceTest:
    sample: str
    """The stored sample name (``log <specimen id>`` for a log's Rice)."""
    gmm: float
    date: str | None
    """YYYY-MM-DD of the specimens it belongs to; None for a design Rice."""
    specimens: tuple[str, ...]
    """The specimens it belongs to (the log's, or those naming the sample)."""


@dataclass(frozen=True)
class SpecimenGmm:
    gmm: float | None
    kind: str | None
    """``own``, ``day``, ``earlier``, ``design``, or None (no Gmm)."""
    source: str
    """A sentence naming the Rice tests used."""

    def to_dict(self) -> dict:
        return {"gmm": self.gmm, "kind": self.kind, "source": self.source}


def production_settings(crit) -> tuple[int, str]:
    """(window in days, what one Gmm chart point is) from a criteria set's ``[production]``
    table (``rice_window_days``, ``gmm_points``), else the defaults.

    Raises
    ------
    ValueError
        A value of the wrong kind (the message names the set and the key).
    """
    table = crit.data.get("production", {}) if crit is not None else {}
    window = table.get("rice_window_days", RICE_WINDOW_DAYS)
    if isinstance(window, bool) or not isinstance(window, int) or window < 0:
        raise ValueError(f"{crit.path}: [production] rice_window_days {window!r}; expected a whole number of days ≥ 0")
    points = table.get("gmm_points", "test")
    if points not in GMM_POINTS:
        raise ValueError(f"{crit.path}: [production] gmm_points {points!r}; expected one of {', '.join(GMM_POINTS)}")
    return window, points


def _sample_of(metadata: str) -> str | None:
    for label, value in json.loads(metadata or "{}").items():
        if label.strip().casefold() in SAMPLE_LABELS and str(value).strip():
            return str(value).strip()
    return None


def mix_specimen_dates(conn: sqlite3.Connection, mix_id: str) -> dict[str, tuple[str | None, str | None]]:
    """specimen id -> (compaction date YYYY-MM-DD or None, sample its log names or None)."""
    return {r[0]: (compaction_date(r[1]), _sample_of(r[2])) for r in conn.execute(
        "SELECT id, compacted_on, metadata FROM specimens WHERE mix_id = ?", (mix_id,))}


def rice_tests(conn: sqlite3.Connection, mix_id: str, specimens: dict | None = None) -> list[RiceTest]:
    """Every Rice result of the mix with the specimens it belongs to and its date, in
    (date, sample) order, design results (no date) first."""
    specimens = mix_specimen_dates(conn, mix_id) if specimens is None else specimens
    by_sample: dict[str, list[str]] = {}
    for sid, (_, sample) in specimens.items():
        if sample is not None:
            by_sample.setdefault(sample, []).append(sid)
    out = []
    n = len(LOG_SAMPLE_PREFIX)
    for sample, gmm in conn.execute("SELECT sample, gmm FROM gmm_results WHERE mix_id = ?", (mix_id,)):
        if sample.startswith(LOG_SAMPLE_PREFIX) and sample[n:] in specimens:
            owners = [sample[n:]]
        else:
            owners = by_sample.get(sample, [])
        dates = [d for d in (specimens[s][0] for s in owners) if d is not None]
        out.append(RiceTest(sample, float(gmm), min(dates) if dates else None, tuple(natural_sorted(owners))))
    return natural_sorted(out, key=lambda t: (t.date or "", t.sample))


def _mean(tests: list[RiceTest]) -> float:
    return statistics.fmean(t.gmm for t in tests)


def _of_day(tests: list[RiceTest], date: str, after: str = "") -> str:
    """'the Rice test X of DATE' or 'the mean of the N Rice tests of DATE (X, Y)'."""
    if len(tests) == 1:
        return f"the Rice test {tests[0].sample} of {date}{after}"
    return f"the mean of the {len(tests)} Rice tests of {date}{after} ({', '.join(t.sample for t in tests)})"


def specimen_gmms(conn: sqlite3.Connection, mix_id: str, window_days: int = RICE_WINDOW_DAYS) -> dict[str, SpecimenGmm]:
    """specimen id -> the Gmm it is judged against in production QC, with its source (the
    rule of the module docstring)."""
    specimens = mix_specimen_dates(conn, mix_id)
    tests = rice_tests(conn, mix_id, specimens)
    own: dict[str, RiceTest] = {}
    for t in tests:
        for sid in t.specimens:
            # a log's own Rice wins over its sample's
            if sid not in own or t.sample.startswith(LOG_SAMPLE_PREFIX):
                own[sid] = t
    by_day: dict[str, list[RiceTest]] = {}
    for t in tests:
        if t.date is not None:
            by_day.setdefault(t.date, []).append(t)
    days = sorted(by_day)
    design = [t for t in tests if not t.specimens]
    out = {}
    for sid, (date, _) in specimens.items():
        if sid in own:
            t = own[sid]
            how = "its log's Rice" if t.sample.startswith(LOG_SAMPLE_PREFIX) else f"the Rice of its sample {t.sample}"
            out[sid] = SpecimenGmm(t.gmm, "own", how)
            continue
        if date is not None and date in by_day:
            day = by_day[date]
            out[sid] = SpecimenGmm(_mean(day), "day", _of_day(day, date))
            continue
        if date is not None:
            first = (dt.date.fromisoformat(date) - dt.timedelta(days=window_days)).isoformat()
            earlier = [d for d in days if first <= d < date]
            if earlier:
                day = by_day[earlier[-1]]
                out[sid] = SpecimenGmm(_mean(day), "earlier", _of_day(
                    day, earlier[-1], f", the nearest earlier date within {window_days} days"))
                continue
        if design:
            out[sid] = SpecimenGmm(_mean(design), "design",
                                   f"the mix design's: the mean of the {len(design)} Rice results of no specimen "
                                   f"({', '.join(t.sample for t in design)})")
            continue
        where = f"on or within {window_days} days before {date}" if date else "of its own (no compaction date)"
        out[sid] = SpecimenGmm(None, None, f"no Rice result {where} and no design Rice")
    return out


def rice_points(tests: list[RiceTest], per: str = "test", date_from: str | None = None,
                date_to: str | None = None) -> list[dict]:
    """The Gmm chart's points: one per dated Rice test (``per="test"``) or per day's mean
    (``per="day"``), in date order, within ``date_from``..``date_to`` (inclusive).
    ``{"specimen": the test's sample (or the date), "date", "gmm", "tests": samples}``."""
    dated = [t for t in tests if t.date is not None and (date_from is None or t.date >= date_from)
             and (date_to is None or t.date <= date_to)]
    if per == "test":
        return [{"specimen": t.sample, "date": t.date, "gmm": t.gmm, "tests": [t.sample]} for t in dated]
    by_day: dict[str, list[RiceTest]] = {}
    for t in dated:
        if t.date is not None:  # always: undated tests were left out above
            by_day.setdefault(t.date, []).append(t)
    return [{"specimen": day, "date": day, "gmm": _mean(ts), "tests": [t.sample for t in ts]}
            for day, ts in sorted(by_day.items())]


def replicate_groups(conn: sqlite3.Connection, mix_id: str) -> list[tuple[str, list[float]]]:
    """(what the group is, Rice values) of the replicates that a d2s check compares: the
    Rice tests of one production day (a sample's tests fall on its date), and the mix
    design's Rice results (those of no specimen) as one group."""
    groups: dict[str, list[float]] = {}
    for t in rice_tests(conn, mix_id):
        groups.setdefault("results" if t.date is None and not t.specimens
                          else f"Rice tests of {t.date}" if t.date else f"Rice of {t.sample}", []).append(t.gmm)
    return list(groups.items())
