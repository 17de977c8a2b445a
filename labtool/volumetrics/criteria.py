"""Criteria sets as versioned data: loading them and checking volumetric values.

A criteria set is a TOML file (format in docs/volumetrics.md; the default is
``labtool/criteria/aashto-m323.toml``). Sets are found by name in, in this order: folders
passed as ``search_dirs`` (the CLI's ``--criteria`` folder), the folders listed in the
environment variable ``LABTOOL_CRITERIA_DIR`` (separated by ``os.pathsep``), and the sets
shipped with labtool. A set found earlier hides a later set of the same name.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_CRITERIA = "aashto-m323"
CRITERIA_DIR_ENV = "LABTOOL_CRITERIA_DIR"
PACKAGE_CRITERIA_DIR = Path(__file__).resolve().parent.parent / "criteria"

_IDENTITY_KEYS = ("name", "title", "version", "edition", "source", "notes", "check")


class CriteriaError(ValueError):
    """A criteria set that cannot be found or read; the message says which and why."""


@dataclass(frozen=True)
class GyrationRow:
    """One traffic level: gyrations and the %Gmm limit at Nini."""

    traffic_min_mesal: float
    traffic_max_mesal: float
    nini: int
    ndes: int
    nmax: int
    pct_gmm_nini_max: float | None

    def covers(self, traffic_mesal: float) -> bool:
        return self.traffic_min_mesal <= traffic_mesal < self.traffic_max_mesal

    def traffic_label(self) -> str:
        if math.isinf(self.traffic_max_mesal):
            return f">= {self.traffic_min_mesal:g} M ESALs"
        return f"{self.traffic_min_mesal:g} to < {self.traffic_max_mesal:g} M ESALs"


@dataclass(frozen=True)
class Levels:
    """Gyration levels for one mix, and where each came from."""

    nini: int
    ndes: int
    nmax: int
    source: str
    pct_gmm_nini_max: float | None
    traffic_mesal: float | None
    """Traffic used for the traffic-dependent limits (VFA): the mix's, or its Ndes row's."""
    traffic_source: str | None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class CriteriaSet:
    """A parsed criteria file. ``data`` is the merged TOML (after ``extends``)."""

    name: str
    version: str
    source: str
    path: str
    data: dict = field(repr=False)

    @property
    def title(self) -> str:
        return str(self.data.get("title", self.name))

    @property
    def edition(self) -> str | None:
        return self.data.get("edition")

    def describe(self) -> dict:
        """Identity of the set, for results and reports."""
        return {"name": self.name, "title": self.title, "version": self.version,
                "edition": self.edition, "source": self.source, "path": self.path,
                "notes": list(self.data.get("notes", []))}

    def limit_source(self, check: str) -> str | None:
        """Where the limit of a check comes from, as the file's ``[limit_sources]`` states it
        ("AASHTO M 323"; a limit marked ``choice = true`` reads "lab or agency choice: ...");
        None when the file does not say."""
        entry = self.data.get("limit_sources", {}).get(check)
        if not isinstance(entry, dict) or not entry.get("document"):
            return None
        document = " ".join(str(entry["document"]).split())
        return f"lab or agency choice: {document}" if entry.get("choice") else document

    def gradation_class(self, nmas_mm: float | None, gradation) -> str | None:
        """'coarse' when the gradation passes below the primary control sieve's control
        point of its NMAS (``[[primary_control_sieve]]``), else 'fine'; None when the set,
        the NMAS or the gradation cannot say."""
        if nmas_mm is None or gradation is None:
            return None
        row = next((r for r in self.data.get("primary_control_sieve", [])
                    if abs(float(r["nmas_mm"]) - nmas_mm) < 1e-6), None)
        if row is None:
            return None
        passing = dict(zip(gradation.sieve_mm, gradation.pct_passing))
        at = next((p for s, p in passing.items() if abs(s - float(row["sieve_mm"])) < 1e-6), None)
        if at is None:
            return None
        return "coarse" if at < float(row["pct_passing"]) else "fine"

    # gyration levels -------------------------------------------------------------------

    @property
    def gyration_rows(self) -> tuple[GyrationRow, ...]:
        return tuple(GyrationRow(float(r["traffic_min_mesal"]), float(r["traffic_max_mesal"]),
                                 int(r["nini"]), int(r["ndes"]), int(r["nmax"]),
                                 r.get("pct_gmm_nini_max"))
                     for r in self.data.get("gyration", []))

    def _row_for_traffic(self, traffic_mesal: float) -> GyrationRow | None:
        return next((r for r in self.gyration_rows if r.covers(traffic_mesal)), None)

    def _row_for_ndes(self, ndes: int) -> GyrationRow | None:
        return next((r for r in self.gyration_rows if r.ndes == ndes), None)

    def levels(self, traffic_mesal: float | None = None, ndes: int | None = None,
               ndes_override: int | None = None) -> Levels | None:
        """Nini, Ndes, Nmax for a mix; ``None`` when neither traffic nor Ndes is known.

        ``ndes_override`` (the CLI's ``--ndes``) wins; otherwise the mix's traffic picks
        the row; otherwise the mix's Ndes does. Nini and Nmax come from the row whose Ndes
        it is; for an Ndes not in the table they follow log Nini = a·log Ndes and
        log Nmax = b·log Ndes (``[gyration_formula]``), rounded, and the source says so.
        """
        notes: list[str] = []
        traffic_row = self._row_for_traffic(traffic_mesal) if traffic_mesal is not None else None
        if traffic_mesal is not None and traffic_row is None:
            notes.append(f"traffic {traffic_mesal:g} M ESALs is in no row of {self.name}")
        if ndes_override is not None:
            chosen, how = int(ndes_override), f"Ndes {int(ndes_override)} given as override"
        elif traffic_row is not None:
            chosen, how = traffic_row.ndes, f"traffic {traffic_mesal:g} M ESALs"
            if ndes is not None and int(ndes) != traffic_row.ndes:
                notes.append(f"mix states Ndes {ndes}, its traffic row gives "
                             f"{traffic_row.ndes}; the traffic row is used")
        elif ndes is not None:
            chosen, how = int(ndes), f"mix Ndes {int(ndes)}"
        else:
            return None
        row = self._row_for_ndes(chosen)
        if row is not None:
            nini, nmax = row.nini, row.nmax
            source = f"{how}; Nini/Nmax from the {self.name} row {row.traffic_label()}"
        else:
            formula = self.data.get("gyration_formula", {})
            a = float(formula.get("nini_exponent", 0.45))
            b = float(formula.get("nmax_exponent", 1.10))
            nini, nmax = round(chosen**a), round(chosen**b)
            source = (f"{how}; Ndes {chosen} is not in the {self.name} table, so "
                      f"Nini = Ndes^{a:g} and Nmax = Ndes^{b:g}, rounded")
        if traffic_mesal is not None:
            traffic = float(traffic_mesal)
            traffic_source = f"mix traffic {traffic_mesal:g} M ESALs"
        elif row is not None:
            traffic = row.traffic_min_mesal
            traffic_source = f"traffic row of Ndes {chosen}: {row.traffic_label()}"
        else:
            traffic, traffic_source = None, None
        limit_row = row or traffic_row
        return Levels(nini, chosen, nmax, source,
                      limit_row.pct_gmm_nini_max if limit_row else None,
                      traffic, traffic_source, tuple(notes))

    # limits ----------------------------------------------------------------------------

    def vma_min_pct(self, nmas_mm: float) -> float | None:
        """Minimum VMA for an NMAS listed in the set, else ``None``."""
        for row in self.data.get("vma_min", []):
            if abs(float(row["nmas_mm"]) - nmas_mm) < 1e-6:
                return float(row["min_pct"])
        return None

    def vfa_range(self, traffic_mesal: float, nmas_mm: float | None = None,
                  basis: str | None = None) -> tuple[float, float, str] | None:
        """(min, max, basis) of VFA for a traffic level, footnote exceptions applied.

        ``basis`` names where the traffic came from (default: the traffic itself).
        """
        base = next((r for r in self.data.get("vfa", [])
                     if float(r["traffic_min_mesal"]) <= traffic_mesal
                     < float(r["traffic_max_mesal"])), None)
        if base is None:
            return None
        lo, hi = float(base["min_pct"]), float(base["max_pct"])
        basis = basis or f"traffic {traffic_mesal:g} M ESALs"
        for exc in self.data.get("vfa_exception", []):
            if (nmas_mm is not None and abs(float(exc["nmas_mm"]) - nmas_mm) < 1e-6
                    and float(exc["traffic_min_mesal"]) <= traffic_mesal
                    < float(exc["traffic_max_mesal"])):
                lo = float(exc.get("min_pct", lo))
                hi = float(exc.get("max_pct", hi))
                basis += f"; exception: {exc.get('note', 'NMAS ' + format(nmas_mm, 'g'))}"
                break
        return lo, hi, basis


# checks ----------------------------------------------------------------------------------


def _check(name: str, value, limit: str, passed, lo=None, hi=None, reason=None) -> dict:
    out = {"name": name, "value": value, "limit": limit, "pass": passed, "min": lo, "max": hi}
    if reason is not None:
        out["reason"] = reason
    return out


def _range_check(name, value, lo, hi, limit, missing):
    """A check against [lo, hi] (either may be None); ``missing`` explains value None."""
    if value is None:
        return _check(name, None, limit, None, lo, hi, reason=missing)
    ok = (lo is None or value >= lo) and (hi is None or value <= hi)
    return _check(name, value, limit, bool(ok), lo, hi)


def check_values(values: dict, criteria: CriteriaSet, levels: Levels | None,
                 nmas_mm: float | None, not_available: dict | None = None) -> list[dict]:
    """Check volumetric values against a criteria set.

    ``values`` holds ``pct_gmm_nini, pct_gmm_ndes, pct_gmm_nmax, vma, vfa, dp`` (None when
    not available; ``not_available`` gives the reason). Returns one dict per check:
    ``{name, value, limit, pass, min, max}`` and ``reason`` when it could not be made
    (``pass`` is then None). Values are compared unrounded.
    """
    why = not_available or {}
    checks = []

    def missing(key):
        return why.get(key, f"{key} not available")

    if levels is None:
        for key in ("pct_gmm_nini", "pct_gmm_ndes", "pct_gmm_nmax"):
            checks.append(_check(key, values.get(key), "", None,
                                 reason="no gyration levels: mix has no Ndes or traffic"))
    else:
        lim = levels.pct_gmm_nini_max
        if lim is None:
            checks.append(_check("pct_gmm_nini", values.get("pct_gmm_nini"), "", None,
                                 reason=f"{criteria.name} gives no %Gmm limit at Nini "
                                        f"{levels.nini} for this Ndes"))
        else:
            checks.append(_range_check("pct_gmm_nini", values.get("pct_gmm_nini"), None, lim,
                                       f"<= {lim:g} at Nini {levels.nini}",
                                       missing("pct_gmm_nini")))
        pg = criteria.data.get("pct_gmm", {})
        target, tol = pg.get("ndes_target"), float(pg.get("ndes_tolerance", 0.0))
        if target is not None:
            checks.append(_range_check("pct_gmm_ndes", values.get("pct_gmm_ndes"),
                                       target - tol, target + tol,
                                       f"{target:g} +/- {tol:g} at Ndes {levels.ndes}",
                                       missing("pct_gmm_ndes")))
        nmax_max = pg.get("nmax_max")
        if nmax_max is not None:
            checks.append(_range_check("pct_gmm_nmax", values.get("pct_gmm_nmax"), None,
                                       nmax_max, f"<= {nmax_max:g} at Nmax {levels.nmax}",
                                       missing("pct_gmm_nmax")))

    vma_min = criteria.vma_min_pct(nmas_mm) if nmas_mm is not None else None
    if vma_min is None:
        reason = ("NMAS not known" if nmas_mm is None
                  else f"{criteria.name} has no minimum VMA for NMAS {nmas_mm:g} mm")
        checks.append(_check("vma", values.get("vma"), "", None, reason=reason))
    else:
        checks.append(_range_check("vma", values.get("vma"), vma_min, None,
                                   f">= {vma_min:g} (NMAS {nmas_mm:g} mm)", missing("vma")))

    traffic = levels.traffic_mesal if levels is not None else None
    vfa = (criteria.vfa_range(traffic, nmas_mm, levels.traffic_source)
           if levels is not None and traffic is not None else None)
    if vfa is None:
        checks.append(_check("vfa", values.get("vfa"), "", None,
                             reason="traffic level not known" if traffic is None
                             else f"{criteria.name} has no VFA range for {traffic:g} M ESALs"))
    else:
        lo, hi, basis = vfa
        checks.append(_range_check("vfa", values.get("vfa"), lo, hi,
                                   f"{lo:g} to {hi:g} ({basis})", missing("vfa")))

    dp = criteria.data.get("dust_proportion", {})
    grading = values.get("gradation_class")
    if grading == "coarse" and isinstance(dp.get("coarse_graded"), dict):
        dp, which = dp["coarse_graded"], " (coarse-graded)"
    else:
        which = " (fine-graded)" if grading == "fine" else ""
    if "min" in dp or "max" in dp:
        lo, hi = dp.get("min"), dp.get("max")
        checks.append(_range_check("dp", values.get("dp"), lo, hi,
                                   f"{lo:g} to {hi:g}{which}", missing("dp")))
    return checks


# finding and loading ---------------------------------------------------------------------


def criteria_dirs(search_dirs=None) -> list[Path]:
    """Folders searched for criteria sets, first match wins."""
    dirs = [Path(d) for d in (search_dirs or [])]
    env = os.environ.get(CRITERIA_DIR_ENV, "")
    dirs += [Path(d) for d in env.split(os.pathsep) if d]
    dirs.append(PACKAGE_CRITERIA_DIR)
    return dirs


MAX_CRITERIA_BYTES = 1_000_000
"""A criteria file is a few kB; a larger one is refused before it is parsed."""


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CRITERIA_BYTES + 1)
        if len(raw) > MAX_CRITERIA_BYTES:
            raise CriteriaError(f"{path}: larger than {MAX_CRITERIA_BYTES // 1000} kB; expected a criteria "
                                "TOML file of a few kB (docs/volumetrics.md)")
        return tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise CriteriaError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise CriteriaError(f"{path}: not UTF-8 text (byte {exc.start}); expected a criteria TOML file") from None
    except RecursionError:
        raise CriteriaError(f"{path}: nested too deeply to read; expected a criteria TOML file "
                            "(tables and arrays of tables one level deep, docs/volumetrics.md)") from None
    except OSError as exc:
        raise CriteriaError(f"{path}: cannot read: {exc.strerror}") from None


# The one validation point for the numbers of a criteria set: (key, lo, hi, unit, required).
# Ranges are wide (any agency's values fit) but exclude what no check can use: NaN, inf where a
# limit must be finite, negative tolerances, percentages past 100.
_PCT_GMM = (50.0, 100.0, "%Gmm")
_PCT = (0.0, 100.0, "%")
_TRAFFIC = [("traffic_min_mesal", 0.0, 1000.0, "million ESALs", True),
            ("traffic_max_mesal", 0.0, math.inf, "million ESALs", True)]
_ROWS = {
    "gyration": _TRAFFIC + [("nini", 1, 1000, "gyrations", True), ("ndes", 1, 1000, "gyrations", True),
                            ("nmax", 1, 1000, "gyrations", True),
                            ("pct_gmm_nini_max", *_PCT_GMM, False)],
    "vma_min": [("nmas_mm", 1.0, 100.0, "mm", True), ("min_pct", *_PCT, True)],
    "vfa": _TRAFFIC + [("min_pct", *_PCT, True), ("max_pct", *_PCT, True)],
    "vfa_exception": [("nmas_mm", 1.0, 100.0, "mm", True)] + _TRAFFIC
                     + [("min_pct", *_PCT, False), ("max_pct", *_PCT, False)],
}
_TABLES = {
    "gyration_formula": [("nini_exponent", 0.01, 2.0, "-", False), ("nmax_exponent", 0.01, 2.0, "-", False)],
    "pct_gmm": [("ndes_target", *_PCT_GMM, False), ("ndes_tolerance", 0.0, 10.0, "%Gmm", False),
                ("nmax_max", *_PCT_GMM, False)],
    "dust_proportion": [("min", 0.0, 10.0, "-", False), ("max", 0.0, 10.0, "-", False)],
}
_INTEGER_KEYS = ("nini", "ndes", "nmax")
_TEXT_KEYS = ("name", "source", "title", "edition", "extends")


def _number(path, where: str, table: dict, key: str, lo, hi, unit: str, required: bool):
    if key not in table:
        if required:
            raise CriteriaError(f"{path}: {where} lacks {key!r}")
        return None
    value = table[key]
    whole = key in _INTEGER_KEYS
    kind = "a whole number" if whole else "a finite number"
    ok_type = isinstance(value, int) if whole else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or math.isnan(value) or not lo <= value <= hi \
            or (math.isinf(value) and key != "traffic_max_mesal"):
        shown = "inf" if math.isinf(hi) else f"{hi:g}"
        unit_text = "" if unit == "-" else f" {unit}"
        raise CriteriaError(f"{path}: {where} {key} = {value!r}: expected {kind} from {lo:g} to "
                            f"{shown}{unit_text} (docs/volumetrics.md, criteria sets)")
    return value


def _ordered(path, where: str, row: dict, low: str, high: str, strict: bool = False) -> None:
    a, b = row.get(low), row.get(high)
    if a is not None and b is not None and (a >= b if strict else a > b):
        raise CriteriaError(f"{path}: {where} {low} = {a!r} is {'not below' if strict else 'above'} "
                            f"{high} = {b!r}")


def validate_criteria(path, data: dict) -> None:
    """Check every value a criteria set's checks use (types, finite numbers in range, ordered
    pairs); raise :class:`CriteriaError` naming the file, table, row and key."""
    for key in _TEXT_KEYS:
        if key in data and not isinstance(data[key], str):
            raise CriteriaError(f"{path}: {key} = {data[key]!r}: expected a quoted string")
    if "version" in data and (isinstance(data["version"], bool) or not isinstance(data["version"], (str, int))):
        raise CriteriaError(f"{path}: version = {data['version']!r}: expected a quoted string such as \"1\"")
    for key in ("notes", "check"):
        if key in data and not (isinstance(data[key], list) and all(isinstance(x, str) for x in data[key])):
            raise CriteriaError(f"{path}: {key}: expected a list of quoted strings")
    for name, keys in _TABLES.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise CriteriaError(f"{path}: {name} is not a table; expected a [{name}] section")
        for key, lo, hi, unit, required in keys:
            _number(path, f"[{name}]", table, key, lo, hi, unit, required)
        _ordered(path, f"[{name}]", table, "min", "max")
        if name == "dust_proportion" and "coarse_graded" in table:
            sub = table["coarse_graded"]
            if not isinstance(sub, dict):
                raise CriteriaError(f"{path}: dust_proportion.coarse_graded is not a table")
            for key, lo, hi, unit, required in keys:
                _number(path, "[dust_proportion.coarse_graded]", sub, key, lo, hi, unit, required)
            _ordered(path, "[dust_proportion.coarse_graded]", sub, "min", "max")
    for name, keys in _ROWS.items():
        rows = data.get(name, [])
        if not (isinstance(rows, list) and all(isinstance(r, dict) for r in rows)):
            raise CriteriaError(f"{path}: {name} is not a list of tables; expected [[{name}]] rows")
        for i, row in enumerate(rows):
            where = f"[[{name}]] row {i + 1}"
            for key, lo, hi, unit, required in keys:
                _number(path, where, row, key, lo, hi, unit, required)
            if "traffic_min_mesal" in row:
                _ordered(path, where, row, "traffic_min_mesal", "traffic_max_mesal", strict=True)
            _ordered(path, where, row, "min_pct", "max_pct")
            if name == "gyration":
                _ordered(path, where, row, "nini", "ndes", strict=True)
                _ordered(path, where, row, "ndes", "nmax")
            if "note" in row and not isinstance(row["note"], str):
                raise CriteriaError(f"{path}: {where} note: expected a quoted string")
    _validate_production(path, data)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _validate_production(path, data: dict) -> None:
    """The numbers of [[tolerance]] rows and [jmf."MIX"] tables (docs/qc.md): finite, the
    tolerances not negative; the words they may hold instead ("jmf", "criteria") as they are."""
    rows = data.get("tolerance", [])
    if not (isinstance(rows, list) and all(isinstance(r, dict) for r in rows)):
        raise CriteriaError(f"{path}: tolerance is not a list of tables; expected [[tolerance]] rows")
    for i, row in enumerate(rows):
        where = f"[[tolerance]] row {i + 1}"
        for key, word in (("target", "jmf"), ("min", "criteria"), ("max", "criteria")):
            if key in row and row[key] != word and not _finite(row[key]):
                raise CriteriaError(f"{path}: {where} {key} = {row[key]!r}: expected a finite number or \"{word}\"")
        for key in ("minus", "plus"):
            if key in row and not (_finite(row[key]) and 0 <= row[key] <= 100):
                raise CriteriaError(f"{path}: {where} {key} = {row[key]!r}: expected a number from 0 to 100")
    jmf = data.get("jmf", {})
    if not (isinstance(jmf, dict) and all(isinstance(t, dict) for t in jmf.values())):
        raise CriteriaError(f"{path}: jmf: expected one [jmf.\"MIX\"] table per mix")
    for mix_id, table in jmf.items():
        for key, value in table.items():
            if not _finite(value):
                raise CriteriaError(f"{path}: [jmf.{mix_id!r}] {key} = {value!r}: expected a finite number")


def _index(search_dirs=None) -> dict[str, tuple[Path, dict]]:
    """name -> (path, raw data) for every set found; earlier folders hide later ones."""
    found: dict[str, tuple[Path, dict]] = {}
    for folder in criteria_dirs(search_dirs):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.toml")):
            data = _read_toml(path)
            name = str(data.get("name", path.stem))
            found.setdefault(name, (path, data))
    return found


def list_criteria(search_dirs=None) -> list[dict]:
    """Every criteria set that can be loaded by name: name, title, version, source, path."""
    return [{"name": name, "title": data.get("title", name), "version": data.get("version"),
             "edition": data.get("edition"), "source": data.get("source"), "path": str(path)}
            for name, (path, data) in sorted(_index(search_dirs).items())]


def _find(name: str, search_dirs, context: str = "") -> tuple[Path, dict]:
    """(path, raw data) of the set called ``name``; the error lists what is available."""
    index = _index(search_dirs)
    if name not in index:
        raise CriteriaError(f"{context}unknown criteria set {name!r}; available: "
                            f"{', '.join(sorted(index)) or 'none'}")
    return index[name]


def _merge(base: dict, child: dict) -> dict:
    """Child keys replace base keys; tables ([pct_gmm]) merge one level deep."""
    merged = dict(base)
    for key, value in child.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _resolve(path: Path, data: dict, search_dirs, seen: tuple[str, ...]) -> dict:
    parent = data.get("extends")
    if parent is None:
        return data
    if parent in seen:
        raise CriteriaError(f"{path}: 'extends' loops back to {parent!r}")
    ppath, pdata = _find(parent, search_dirs, f"{path}: extends ")
    base = _resolve(ppath, pdata, search_dirs, seen + (parent,))
    base = {k: v for k, v in base.items() if k not in _IDENTITY_KEYS + ("extends",)}
    return _merge(base, {k: v for k, v in data.items() if k != "extends"})


def _build(path: Path, data: dict, search_dirs) -> CriteriaSet:
    for key in ("name", "version", "source"):
        if key not in data:
            raise CriteriaError(f"{path}: missing required key {key!r}")
    validate_criteria(path, data)
    merged = _resolve(path, data, search_dirs, (str(data["name"]),))
    validate_criteria(path, merged)
    return CriteriaSet(str(merged["name"]), str(merged["version"]), str(merged["source"]),
                       str(path), merged)


def load_criteria(name_or_path: str | os.PathLike | None = None,
                  search_dirs=None) -> CriteriaSet:
    """Load a criteria set by name (see the module docstring) or from a TOML file path.

    ``None`` loads the default set (``aashto-m323``). An unknown name raises
    ``CriteriaError`` listing the sets that are available.
    """
    if name_or_path is None:
        name_or_path = DEFAULT_CRITERIA
    text = os.fspath(name_or_path)
    candidate = Path(text)
    if candidate.is_dir():
        raise CriteriaError(f"{text}: is a folder; name a criteria TOML file, or a set in it "
                            f"and the folder with {CRITERIA_DIR_ENV}")
    if candidate.is_file():
        return _build(candidate, _read_toml(candidate), search_dirs)
    if text.endswith(".toml") or os.sep in text:
        raise CriteriaError(f"{text}: no such criteria file")
    path, data = _find(text, search_dirs)
    return _build(path, data, search_dirs)
