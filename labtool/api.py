"""labtool as a library: one store object over the whole data flow.

``labtool.open(path)`` gives a :class:`Store`; its methods import files, read the store as
pandas DataFrames, compute volumetrics, predict, calibrate and write sheets. The command
line is a thin layer over these methods (docs/api.md has a walk-through)::

    import labtool
    store = labtool.open("labtool.db", create=True)
    store.import_files(["sample_data/paper-3N"])
    store.curves(specimen="3N50-1")          # DataFrame, one row per gyration

Units are in the column names (``height_mm``, ``pct_gmm`` in percent of Gmm, ``phi_mix``
dimensionless). Nothing here writes outside labtool's own transactions.

Imports are deferred here, at the library's entry point: a Store method imports the
subsystem it drives (calibration, DEM, sheets, QC) when it is first called, and pandas loads
with the first table (``labtool.frames.pandas``), so that ``labtool import`` does not pay
for scipy, WeasyPrint and pandas (bench/import_cost.py; docs/data-flow.md
"Layers").
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Literal, Mapping, overload

from labtool.dates import iso_date, today
from labtool.errors import InvalidInput, NotFound
from labtool.frames import frame, pandas, records
from labtool.report.write import WrittenSheet  # what Store.report returns

__all__ = ["CURVE_COLUMNS", "CalibrationResult", "CrossValidationResult", "Curve", "DesignResult", "ImportResult",
           "PredictionResult", "QCResult", "Store", "Volumetrics", "WrittenSheet", "calibration_frame", "frame",
           "open_store", "records", "restore_backup", "summary_text"]

if TYPE_CHECKING:  # names for the annotations only (importing them at run time costs start-up)
    import sqlite3

    import pandas as pd

    from labtool.calibration.calibrate import CalibrationRun
    from labtool.calibration.predict import MixPrediction
    from labtool.calibration.result import Calibration
    from labtool.dem.engine import Engine
    from labtool.records import Mix, SpecimenCurve
    from labtool.store.imports import FileOutcome
    from labtool.store.maintenance import CheckReport

PathLike = str | os.PathLike
"""A file or folder name, as text or a path object."""

CURVE_COLUMNS = ("specimen", "mix", "gyration", "height_mm", "gmb_est", "pct_gmm", "phi_mix")
"""Columns of :meth:`Store.curves` (long form: one row per specimen and gyration)."""


def summary_text(mix: Mix) -> str | None:
    """A mix's design summary as "N: %Gmm; ..." (``N 7: 86.5 %Gmm; ...``), or None."""
    points = ((mix.extra or {}).get("design_summary") or {}).get("points") or []
    return "; ".join(f"N {int(n)}: {p:g} %Gmm" for n, p in points) or None


# ------------------------------------------------------------------------------ results

def _eq7_label(source: dict | None) -> str:
    from labtool.dem.eq7 import eq7_label

    return eq7_label(source)


@dataclass(frozen=True)
class ImportResult:
    """What :meth:`Store.import_files` did: one outcome per file, and replicate warnings
    (Gmm or Gmb ranges beyond their d2s limits) of the mixes it touched."""

    files: list[FileOutcome]
    warnings: list[str] = field(default_factory=list)
    """Replicate ranges beyond their d2s limit that this import caused."""

    def to_frame(self) -> pd.DataFrame:
        """One row per file: file, kind, status, added and replaced record counts, mixes."""
        rows = [{"file": o.file, "kind": o.kind, "status": o.status, "added": sum(o.added.values()),
                 "replaced": sum(o.replaced.values()), "mixes": ", ".join(o.mixes)} for o in self.files]
        return frame(rows, ("file", "kind", "status", "added", "replaced", "mixes"), ("added", "replaced"))

    def to_json_dict(self) -> dict:
        return {"ok": True, "files": [o.to_json() for o in self.files], "warnings": list(self.warnings)}


@dataclass(frozen=True)
class Curve:
    """One specimen's densification curve (``record``: a :class:`labtool.records.SpecimenCurve`
    recomputed from the stored heights and gravities)."""

    record: SpecimenCurve

    def to_frame(self) -> pd.DataFrame:
        """Long form, columns :data:`CURVE_COLUMNS`: height_mm [mm], gmb_est [-] (Gmb from
        mass, mould diameter and height), pct_gmm [% of Gmm] corrected with the specimen's
        C, phi_mix = pct_gmm/100 [-]. Curve-only specimens have no height or gmb_est (NaN)."""
        c = self.record
        n = len(c.gyration)
        nan = [math.nan] * n
        data = {"specimen": [c.id] * n, "mix": [c.mix_id] * n, "gyration": [int(g) for g in c.gyration],
                "height_mm": nan if c.height_mm is None else [float(v) for v in c.height_mm],
                "gmb_est": nan if c.gmb_est is None else [float(v) for v in c.gmb_est],
                "pct_gmm": [float(v) for v in c.pct_gmm], "phi_mix": [float(v) for v in c.phi_mix]}
        df = pandas().DataFrame(data, columns=list(CURVE_COLUMNS))
        df["gyration"] = df["gyration"].astype("int64")
        return df

    def to_json_dict(self) -> dict:
        c = self.record
        rows = records(self.to_frame().drop(columns=["specimen", "mix"]))
        return {"specimen": c.id, "mix": c.mix_id, "gmb": c.gmb, "gmm": c.gmm, "correction": c.correction,
                "flags": list(c.flags), "rows": rows}


VOLUMETRIC_QUANTITIES = (
    ("pct_gmm_nini", "%Gmm at Nini", "% of Gmm"), ("pct_gmm_ndes", "%Gmm at Ndes", "% of Gmm"),
    ("pct_gmm_nmax", "%Gmm at Nmax", "% of Gmm"), ("va", "air voids Va", "%"), ("vma", "VMA", "%"),
    ("vfa", "VFA", "%"), ("dp", "dust proportion", "-"), ("n92", "N92", "gyrations"),
    ("n96", "N96", "gyrations"), ("k", "slope k", "%Gmm per decade"), ("c1", "C1", "% of Gmm"),
    ("cdi", "CDI", "%Gmm·gyrations"), ("tdi", "TDI", "%Gmm·gyrations"), ("locking_point", "locking point", "gyrations"))
"""(result key, label, unit) of the quantities :meth:`Volumetrics.to_frame` lists."""


@dataclass(frozen=True)
class Volumetrics:
    """Volumetrics of a specimen or a mix (``kind``): the result of
    :func:`labtool.volumetrics.specimen_volumetrics` / ``mix_volumetrics`` in ``result``
    (keys in docs/volumetrics.md); ``v["va"]`` reads one value."""

    kind: str
    target: str
    result: dict

    def __getitem__(self, key: str) -> Any:
        return self.result[key]

    def to_frame(self) -> pd.DataFrame:
        """One row per quantity: quantity (result key), label, value, unit, and why a value
        is missing (``note``)."""
        missing = self.result.get("not_available", {})
        rows = [{"quantity": key, "label": label, "value": self.result.get(key), "unit": unit,
                 "note": missing.get(key)} for key, label, unit in VOLUMETRIC_QUANTITIES]
        return frame(rows, ("quantity", "label", "value", "unit", "note"))

    def checks(self) -> pd.DataFrame:
        """The criteria checks: name, value, limit, pass (True, False, or None when it
        cannot be made) and the reason for None."""
        rows = [{"name": c["name"], "value": c.get("value"), "limit": c.get("limit"), "pass": c.get("pass"),
                 "reason": c.get("reason")} for c in self.result.get("checks", [])]
        return frame(rows, ("name", "value", "limit", "pass", "reason"))

    def to_json_dict(self) -> dict:
        return self.result


@dataclass(frozen=True)
class PredictionResult:
    """A model prediction of a mix (``prediction``: a
    :class:`labtool.calibration.MixPrediction`, with the calibration version and the phi0
    source it used)."""

    mix: str
    prediction: MixPrediction
    eq7_source: dict | None = None
    """Where Eq. 7's A, B, tau came from when taken from a DEM run (``eq7_from_dem``), else None."""

    @property
    def warnings(self) -> list[str]:
        return list(self.prediction.warnings)

    def eq7_label(self) -> str:
        """One line: where Eq. 7's A, B, tau came from (``labtool.dem.eq7.eq7_label``)."""
        return _eq7_label(self.eq7_source)

    def to_frame(self) -> pd.DataFrame:
        """One row per gyration: gyration, phi_vp, dphi_rp, xi, phi [-] (Eqs. 4-10 of the
        paper), pct_gmm [% of Gmm] = 100·phi, the 95 % band of the mean curve
        band_low_pct_gmm / band_high_pct_gmm (NaN without a calibration), and progress [-],
        the terminal reading's P(N), the share of the way from phi0 to the terminal density
        (NaN in the additive reading, where phi is phi_vp + xi·dphi_rp under the bound)."""
        rows = self.prediction.csv_rows()
        df = pandas().DataFrame(rows[1:], columns=rows[0]).replace({"": math.nan})
        df["gyration"] = df["gyration"].astype("int64")
        for name in ("band_low_pct_gmm", "band_high_pct_gmm"):
            df[name] = df[name].astype("float64")
        share = self.prediction.prediction.progress
        df["progress"] = math.nan if share is None else [float(v) for v in share]
        df.insert(0, "mix", self.mix)
        return df

    def to_json_dict(self) -> dict:
        return {**self.prediction.to_json_dict(), "eq7_source": self.eq7_source}


@dataclass(frozen=True)
class CalibrationResult:
    """What :meth:`Store.calibrate` did (``run``: a :class:`labtool.calibration.CalibrationRun`):
    the calibration, whether it was stored, and which version it equals when unchanged."""

    run: CalibrationRun
    eq7_source: dict | None = None
    """Where Eq. 7's A, B, tau came from when taken from a DEM run (``eq7_from_dem``), else None."""

    @property
    def calibration(self) -> Calibration:
        return self.run.calibration

    def eq7_label(self) -> str:
        """One line: where Eq. 7's A, B, tau came from (``labtool.dem.eq7.eq7_label``)."""
        return _eq7_label(self.eq7_source)

    @property
    def stored(self) -> bool:
        return self.run.stored

    @property
    def unchanged_from(self) -> int | None:
        return self.run.unchanged_from

    @property
    def activated(self) -> bool:
        return self.run.activated

    @property
    def not_activated(self) -> tuple:
        """Why the new version was not made active (the activation guards' reasons)."""
        return tuple(self.run.not_activated)

    def to_frame(self) -> pd.DataFrame:
        return calibration_frame(self.run.calibration)

    def report(self) -> str:
        return self.run.calibration.report()

    def to_json_dict(self) -> dict:
        return {**self.run.to_json_dict(), "eq7_source": self.eq7_source}


def calibration_frame(calibration: Calibration) -> pd.DataFrame:
    """One row per fitted specimen of a calibration: specimen, mix, r50_mm [mm], tau_rp
    [gyrations] with its standard error, phi0 [-], rmse_pct_gmm [% of Gmm], r2, the fitted
    range n_first..n_last [gyrations], and notes (bounds hit, not used in the curves)."""
    rows = []
    for s in calibration.specimens:
        tau = s.parameters.get("tau_rp")
        phi0 = s.parameters.get("phi0")
        rows.append({"specimen": s.specimen_id, "mix": s.mix_id, "r50_mm": s.r50_mm,
                     "tau_rp": None if tau is None else tau.value, "tau_rp_stderr": None if tau is None else tau.stderr,
                     "phi0": None if phi0 is None else phi0.value, "phi0_source": s.phi0_source,
                     "rmse_pct_gmm": s.rmse_pct_gmm, "r2": s.r2, "n_first": s.n_first, "n_last": s.n_last,
                     "used_in_curves": s.used_in_curves, "notes": "; ".join(s.notes)})
    return frame(rows, ("specimen", "mix", "r50_mm", "tau_rp", "tau_rp_stderr", "phi0", "phi0_source",
                        "rmse_pct_gmm", "r2", "n_first", "n_last", "used_in_curves", "notes"), ("n_first", "n_last"))


QC_POINT_COLUMNS = ("quantity", "label", "unit", "specimen", "date", "value", "moving_range", "target", "low",
                    "high", "centre", "lcl", "ucl", "flags")
"""Columns of :meth:`QCResult.to_frame`."""


@dataclass(frozen=True)
class QCResult:
    """Control charts of a production mix (:meth:`Store.qc`; docs/qc.md): the quantities'
    points, tolerance and control limits and run-rule flags, and the lots' PWL and pay.
    ``to_json_dict()`` is what ``labtool qc --json`` prints."""

    mix: str
    criteria: dict
    date_from: str | None
    date_to: str | None
    nini: int | None
    ndes: int | None
    n_specimens: int
    first_date: str | None
    last_date: str | None
    undated: list
    left_out: list
    rules: dict
    gmm_rule: dict
    specimens: list
    lots: list
    pay: dict
    quantities: list
    """Per quantity: key, label, unit, digits, limits (target, low, high), control (centre,
    sd, lcl, ucl, ...), points (specimen, date, value, moving_range), flags."""
    samples: list = field(default_factory=list)
    """Production samples (sample, date, lot, sublot, binder content [% by mass of mix],
    % passing per sieve), one per sample: the binder-content and gradation charts' data."""

    @classmethod
    def from_dict(cls, d: dict) -> QCResult:
        return cls(**{("date_" + k if k in ("from", "to") else k): v for k, v in d.items()})

    def to_frame(self) -> pd.DataFrame:
        """One row per charted point: quantity (key), label, unit, specimen (a Rice test's
        sample or day for Gmm), date, value [unit], moving_range [unit], the tolerance limits
        target, low, high and the control limits centre, lcl, ucl [unit] (NaN where the
        criteria set or too few points give none), and flags: the run rules the point is part
        of ('; '-joined, '' for none)."""
        rows = []
        for q in self.quantities:
            lim, c = q["limits"] or {}, q["control"]
            for k, p in enumerate(q["points"]):
                rules = [fl["rule"] for fl in q["flags"] if fl["first"] <= k <= fl["last"]]
                rows.append({"quantity": q["key"], "label": q["label"], "unit": q["unit"], "specimen": p["specimen"],
                             "date": p["date"], "value": p["value"], "moving_range": p["moving_range"],
                             "target": lim.get("target"), "low": lim.get("low"), "high": lim.get("high"),
                             "centre": c["centre"], "lcl": c["lcl"], "ucl": c["ucl"], "flags": "; ".join(rules)})
        df = frame(rows, QC_POINT_COLUMNS)
        for name in ("value", "moving_range", "target", "low", "high", "centre", "lcl", "ucl"):
            df[name] = df[name].astype("float64")
        return df

    def to_json_dict(self) -> dict:
        out = {}
        for name in self.__dataclass_fields__:
            out[name.removeprefix("date_") if name in ("date_from", "date_to") else name] = getattr(self, name)
        return out


DESIGN_TRIAL_COLUMNS = ("mix", "pb_pct", "n_specimens", "va", "vma", "vfa", "pct_gmm_nini", "pct_gmm_ndes",
                        "pct_gmm_nmax", "dp", "gmb", "gmm", "gmm_source")
"""Columns of :meth:`DesignResult.to_frame`."""


@dataclass(frozen=True)
class DesignResult:
    """A trial series (:meth:`Store.design`; docs/design.md): per trial the mean volumetrics
    at Ndes, the optimum Pb where Va is ``target_va``, the properties (``at_optimum``) and
    criteria checks there, the fits of each property on Pb, and with a calibration the
    model's predicted series. ``to_json_dict()`` is what ``labtool design --json`` prints."""

    design: str
    target_va: float
    criteria: dict
    levels: dict | None
    nmas_mm: float | None
    trials: list
    fits: dict
    optimum_pb: float
    extrapolated: bool
    at_optimum: dict
    checks: list
    gmm_method: str
    notes: list
    predicted: dict | None

    def to_frame(self) -> pd.DataFrame:
        """One row per trial: mix, pb_pct [% by mix mass], n_specimens, the means va, vma,
        vfa [%], pct_gmm_nini, pct_gmm_ndes, pct_gmm_nmax [% of Gmm], dp [-], gmb, gmm [-] and
        where the trial's Gmm came from (``at_optimum`` has the values at the optimum)."""
        return frame([{k: t.get(k) for k in DESIGN_TRIAL_COLUMNS} for t in self.trials], DESIGN_TRIAL_COLUMNS,
                     ("n_specimens",))

    def to_json_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class CrossValidationResult:
    """The held-out skill table (:meth:`Store.cross_validate`; docs/calibration.md): each
    mix held out in turn, the model against the log-linear and mean-curve baselines. Nothing
    is stored."""

    table: dict
    """``mixes`` (one dict per held-out mix), ``overall``, ``band``, ``notes``."""
    eq7_source: dict | None = None

    def to_frame(self) -> pd.DataFrame:
        """One row per held-out mix: mix, n_specimens, r50_mm [mm], rmse_hybrid,
        rmse_loglinear, rmse_mean_curve, rmse_mean_shape [% of Gmm], phi0_predicted,
        phi0_measured [-]."""
        columns = ("mix", "n_specimens", "r50_mm", "rmse_hybrid", "rmse_loglinear", "rmse_mean_curve",
                   "rmse_mean_shape", "phi0_predicted", "phi0_measured")
        return frame([{k: r.get(k) for k in columns} for r in self.table.get("mixes", [])], columns,
                     ("n_specimens",))

    def report(self) -> str:
        """The table as text (``labtool calibrate --cross-validate``)."""
        from labtool.calibration.result import skill_lines

        return "\n".join(skill_lines(self.table))

    def to_json_dict(self) -> dict:
        return self.table


# -------------------------------------------------------------------------------- store

def _input_files(paths: str | os.PathLike | Iterable[str | os.PathLike], expected: str,
                 in_folder: Callable[[Path], list[Path]]) -> list[Path]:
    """The files of one path or several, a folder giving ``in_folder(folder)``; InvalidInput
    naming a path that does not exist."""
    files: list[Path] = []
    for p in map(Path, [paths] if isinstance(paths, (str, os.PathLike)) else paths):
        if not p.exists():
            raise InvalidInput(f"{p}: no such file or folder; expected {expected}")
        files.extend(in_folder(p) if p.is_dir() else [p])
    return files


def open_store(path: str | os.PathLike | None = None, *, create: bool = False) -> "Store":
    """Open a labtool store (``labtool.open``).

    Parameters
    ----------
    path : str or path-like, optional
        The store file; default ``$LABTOOL_DB``, else ``./labtool.db``.
    create : bool
        Make a new, empty store when there is none at ``path``. Without it a missing file is
        an error (a mistyped path must not quietly become an empty store).

    Returns
    -------
    Store
        Open, with its schema brought up to date. Close it with ``.close()`` or use it in a
        ``with`` block.

    Raises
    ------
    labtool.errors.StoreError
        No store at ``path`` (and ``create`` is false), a folder, an unreadable file or a
        store newer than this labtool.
    """
    from labtool.store.db import connect, resolve_db_target

    resolved = resolve_db_target(path)
    return Store(connect(resolved, create=create), resolved)


class Store:
    """A labtool store: the SQLite file and everything computed from it.

    Tables come back as pandas DataFrames, results as typed objects with ``.to_frame()``.
    ``conn`` is the underlying ``sqlite3.Connection`` for the library's lower-level functions
    (``labtool.store.queries`` and the like).
    """

    def __init__(self, conn: sqlite3.Connection, path: PathLike) -> None:
        from labtool.store.engine import is_server_url, mask_url

        self.conn = conn
        self.url = str(path) if is_server_url(path) else None
        """The PostgreSQL URL of a store on a server (None: an SQLite file)."""
        self.path = Path(mask_url(str(path))) if self.url else Path(path)

    def __repr__(self) -> str:
        from labtool.store.engine import mask_url

        return f"labtool.Store({mask_url(self.url) if self.url else str(self.path)!r})"

    @overload
    def _id(self, text: str, *kinds: str) -> str: ...
    @overload
    def _id(self, text: None, *kinds: str) -> None: ...
    @overload
    def _id(self, text: str | None, *kinds: str) -> str | None: ...

    def _id(self, text: str | None, *kinds: str) -> str | None:
        """The stored id a user typed (``labtool.store.ids.resolve_id``)."""
        from labtool.store.ids import resolve_id

        return resolve_id(self.conn, text, *kinds)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    # ---- import -----------------------------------------------------------------------

    def import_files(self, paths: PathLike | Iterable[PathLike], replace: bool = False, dry_run: bool = False, *,
                     gmm_d2s: float | None = None, gmb_d2s: float | None = None,
                     date_format: str | None = None) -> ImportResult:
        """Import SGC height logs, gravities, mix designs or run workbooks, all in one
        transaction (on any problem nothing is written).

        Parameters
        ----------
        paths : path or iterable of paths
            Files, or folders (every workbook and text file in them, sorted by name).
        replace : bool
            Supersede stored records whose values changed (the old ones stay retrievable).
        dry_run : bool
            Check everything and report what would be written; write nothing.
        gmm_d2s, gmb_d2s : float, optional
            Acceptable range of two Rice results (default 0.014) and of replicate Gmb
            (default 0.02) [-]; beyond them the mix gets a warning (AASHTO T 209, T 166).
        date_format : str, optional
            How the logs write dates that can be read two ways: ``DMY``, ``MDY``, ``YMD``
            or a strftime pattern (dates are stored as ISO 8601).

        Returns
        -------
        ImportResult

        Raises
        ------
        labtool.errors.InvalidInput
            One problem per bad value, naming file, sheet, row and column (``ImportFailed``), or a path that does not exist.
        """
        from labtool.importers import limits
        from labtool.store.imports import import_files
        from labtool.store.watch import importable_files

        files = _input_files(paths, "a file to import", importable_files)
        outcomes = import_files(self.conn, files, replace=replace, dry_run=dry_run,
                                gmm_d2s=limits.GMM_D2S if gmm_d2s is None else gmm_d2s,
                                gmb_d2s=limits.GMB_D2S if gmb_d2s is None else gmb_d2s, date_format=date_format)
        return ImportResult(outcomes, [w for o in outcomes for w in o.replicate])

    # ---- reading ----------------------------------------------------------------------

    def mixes(self) -> pd.DataFrame:
        """The mixes in the store, one row each: id, nmas_mm [mm], pb_pct [% by mix mass],
        gsb, gb, gmm [-] (mean of the stored Rice results), binder_grade,
        binder_viscosity_pa_s [Pa·s] (and whether it was defaulted to 0.28), ndes
        [gyrations], traffic_mesal [million ESALs], r50_override_mm [mm], sieves, specimens,
        design_summary (the mix design's %Gmm at Nini / Ndes / Nmax as "N: %Gmm; ...", or
        None; docs/import-formats.md "Design summaries")."""
        from labtool.store.queries import load_mix, mix_ids, specimen_rows

        rows = []
        for mix_id in mix_ids(self.conn):
            m = load_mix(self.conn, mix_id)
            rows.append({"id": m.id, "nmas_mm": m.nmas_mm, "pb_pct": m.pb_pct, "gsb": m.gsb, "gb": m.gb, "gmm": m.gmm,
                         "binder_grade": m.binder_grade, "binder_viscosity_pa_s": m.binder_viscosity_pa_s,
                         "binder_viscosity_defaulted": m.binder_viscosity_defaulted, "ndes": m.ndes,
                         "traffic_mesal": m.traffic_mesal, "r50_override_mm": m.r50_override_mm,
                         "sieves": len(m.gradation.sieve_mm) if m.gradation else 0,
                         "specimens": len(specimen_rows(self.conn, m.id)),
                         "design_summary": summary_text(m)})
        return frame(rows, ("id", "nmas_mm", "pb_pct", "gsb", "gb", "gmm", "binder_grade", "binder_viscosity_pa_s",
                            "binder_viscosity_defaulted", "ndes", "traffic_mesal", "r50_override_mm", "sieves",
                            "specimens", "design_summary"), ("ndes", "sieves", "specimens"))

    def specimens(self, mix: str | None = None) -> pd.DataFrame:
        """Specimens (of ``mix``, or all) with %Gmm at Nini, Ndes and the final gyration.

        Columns: id, mix, curve_kind, mass_g [g], diameter_mm [mm], gmb, gmm [-],
        correction C [-], n_final, nini, ndes [gyrations] (levels from the default criteria
        set, AASHTO M 323), pct_gmm_nini, pct_gmm_ndes, pct_gmm_final [% of Gmm], flags
        (list of notes), metadata (the log's other label/value rows, a dict), excluded (the
        reason given to ``exclude``, or None), qc_gmm [-] and qc_gmm_source: the Gmm the
        specimen is judged against in production QC and where it comes from (``own``,
        ``day``, ``earlier``, ``design``; ``labtool.store.gmm``, default window), while gmm and
        the %Gmm columns use the mix's Gmm. Raises NotFound for an unknown mix.
        """
        mix = self._id(mix, 'mix')
        import json

        from labtool.store.gmm import specimen_gmms
        from labtool.store.queries import load_curve, load_mix, specimen_rows
        from labtool.store.status import exclusions
        from labtool.volumetrics import load_criteria
        from labtool.volumetrics.indices import pct_gmm_at

        def at(curve: SpecimenCurve, n: int | None) -> float | None:
            if n is None or not len(curve.gyration):
                return None
            value = pct_gmm_at(curve.gyration, curve.pct_gmm, n)
            return None if value is None or math.isnan(value) else value

        if mix is not None:
            load_mix(self.conn, mix)  # clear error for an unknown mix
        criteria = load_criteria(None)
        excluded = exclusions(self.conn, mix)
        rows, levels_of, qc_gmm_of = [], {}, {}
        for r in specimen_rows(self.conn, mix):
            if r["mix_id"] not in qc_gmm_of:
                qc_gmm_of[r["mix_id"]] = specimen_gmms(self.conn, r["mix_id"])
            qc_gmm = qc_gmm_of[r["mix_id"]][r["id"]]
            curve = load_curve(self.conn, r["id"])
            if r["mix_id"] not in levels_of:
                m = load_mix(self.conn, r["mix_id"])
                levels_of[r["mix_id"]] = criteria.levels(m.traffic_mesal, m.ndes,
                                                         None if m.ndes or m.traffic_mesal else r["gyration_target"])
            levels = levels_of[r["mix_id"]]
            nini, ndes = (levels.nini, levels.ndes) if levels else (None, None)
            n_final = int(curve.gyration[-1]) if len(curve.gyration) else None
            rows.append({"id": r["id"], "mix": r["mix_id"], "curve_kind": r["curve_kind"], "mass_g": r["mass_g"],
                         "diameter_mm": r["diameter_mm"], "gmb": r["gmb"], "gmm": curve.gmm,
                         "correction": curve.correction, "n_final": n_final, "nini": nini, "ndes": ndes,
                         "pct_gmm_nini": at(curve, nini), "pct_gmm_ndes": at(curve, ndes),
                         "pct_gmm_final": at(curve, n_final), "flags": list(curve.flags),
                         "metadata": json.loads(r["metadata"]),
                         "excluded": excluded[r["id"]]["reason"] if r["id"] in excluded else None,
                         "qc_gmm": qc_gmm.gmm, "qc_gmm_source": qc_gmm.kind})
        return frame(rows, ("id", "mix", "curve_kind", "mass_g", "diameter_mm", "gmb", "gmm", "correction", "n_final",
                            "nini", "ndes", "pct_gmm_nini", "pct_gmm_ndes", "pct_gmm_final", "flags", "metadata",
                            "excluded", "qc_gmm", "qc_gmm_source"),
                     ("n_final", "nini", "ndes"))

    def curve(self, specimen: str) -> Curve:
        """One specimen's curve, recomputed from its stored heights and gravities (AASHTO
        T 312 correction; docs/volumetrics.md). Raises NotFound for an unknown id."""
        specimen = self._id(specimen)
        from labtool.store.queries import load_curve

        return Curve(load_curve(self.conn, specimen))

    def curves(self, mix: str | None = None, *, specimen: str | None = None) -> pd.DataFrame:
        """Densification curves in long form, columns :data:`CURVE_COLUMNS`.

        Parameters
        ----------
        mix : str, optional
            Only this mix's specimens (default: every specimen in the store).
        specimen : str, optional
            Only this specimen (not together with ``mix``).

        Returns
        -------
        pandas.DataFrame
            specimen, mix, gyration, height_mm [mm], gmb_est [-], pct_gmm [% of Gmm],
            phi_mix [-]; ordered by mix, specimen and gyration.

        Raises
        ------
        NotFound
            Unknown mix or specimen (as :meth:`predict` raises for the same id).
        InvalidInput
            Both ``mix`` and ``specimen``.
        """
        mix, specimen = self._id(mix, 'mix'), self._id(specimen)
        from labtool.store.queries import load_mix, specimen_rows

        if specimen is not None:
            if mix is not None:
                raise InvalidInput("curves: give mix or specimen, not both")
            return self.curve(specimen).to_frame()
        if mix is not None:
            load_mix(self.conn, mix)
        parts = [self.curve(r["id"]).to_frame() for r in specimen_rows(self.conn, mix)]
        if not parts:
            return frame([], CURVE_COLUMNS)
        return pandas().concat(parts, ignore_index=True)

    def history(self, target: str | None = None) -> list[dict]:
        """The audit trail (of one specimen or mix, or of the store), oldest first: one
        entry per import, replace, calibration, activation, deletion and migration."""
        if target is not None and self.conn.execute("SELECT 1 FROM audit_log WHERE entity_id = ? LIMIT 1", (target,)).fetchone() is None:
            target = self._id(target, 'specimen', 'mix')  # an id deleted or renamed keeps its history under its own name
        from labtool.store.audit import history

        return history(self.conn, target)

    # ---- volumetrics, model, calibration ------------------------------------------------

    def volumetrics(self, target: str, ndes: int | None = None, criteria: str | None = None, *,
                    include_flagged: bool = False) -> Volumetrics:
        """Superpave volumetrics (AASHTO R 35), compaction indices and criteria checks of a
        mix (its specimens averaged) or of one specimen.

        Parameters
        ----------
        target : str
            A mix id or a specimen id.
        ndes : int, optional
            Design gyrations instead of the mix's; Nini and Nmax follow from the criteria set.
        criteria : str, optional
            Criteria set name or TOML path (default AASHTO M 323).
        include_flagged : bool
            Average specimens flagged for no measured Gmb or water absorption > 2 % too
            (excluded specimens are never averaged; ``result["left_out"]`` lists them).
        """
        target = self._id(target, 'mix', 'specimen')
        from labtool.store.gmm import specimen_gmms
        from labtool.qc.series import settings
        from labtool.store.queries import load_curve, load_curves, load_mix_as_used
        from labtool.store.status import split_specimens
        from labtool.volumetrics import CriteriaError, load_criteria, mix_volumetrics, specimen_volumetrics

        try:
            crit = load_criteria(criteria)
        except CriteriaError as exc:
            raise InvalidInput(str(exc)) from exc
        if self.conn.execute("SELECT 1 FROM mixes WHERE id = ?", (target,)).fetchone() is not None:
            every = load_curves(self.conn, target)
            if not every:
                raise InvalidInput(f"mix '{target}' has no specimens; expected compacted specimens to compute volumetrics")
            curves, left_out = split_specimens(self.conn, target, every, include_flagged=include_flagged)
            result = mix_volumetrics(load_mix_as_used(self.conn, target), curves, crit, ndes)
            result["left_out"] = left_out
            if not curves:  # every specimen left out: say which and why, not "no specimens"
                why = (f"not available: its {len(left_out)} specimen{'s are' if len(left_out) > 1 else ' is'} left out "
                       f"({'; '.join(sorted({x['reason'] for x in left_out}))}; --include-flagged averages flagged ones)")
                result["not_available"] = {k: why if v == "not available: mix has no specimens" else v
                                           for k, v in result["not_available"].items()}
            result["notes"] = result["notes"] + [f"specimen {x['id']} not averaged: {x['reason']}" for x in left_out]
            return Volumetrics("mix", target, result)
        if self.conn.execute("SELECT 1 FROM specimens WHERE id = ?", (target,)).fetchone() is None:
            raise NotFound(f"'{target}' is neither a mix nor a specimen in the store; "
                               "expected an id from 'labtool mixes' or 'labtool specimens'")
        curve = load_curve(self.conn, target)
        result = specimen_volumetrics(curve, load_mix_as_used(self.conn, curve.mix_id), crit, ndes)
        # design mode uses the mix's Gmm; say what production QC judges the specimen against
        own = specimen_gmms(self.conn, curve.mix_id, settings(crit)[0])[target]
        result["production_gmm"] = own.to_dict()
        if own.gmm is not None and curve.gmm is not None and abs(own.gmm - curve.gmm) > 1e-9:
            result["notes"] = list(result.get("notes", [])) + [
                f"production QC (labtool qc) judges this specimen against Gmm {own.gmm:.3f}, {own.source}; "
                f"these values use the mix's Gmm {curve.gmm:.4f}"]
        return Volumetrics("specimen", target, result)

    def qc(self, mix: str, date_from: str | None = None, date_to: str | None = None, *,
           criteria: str | None = None, ndes: int | None = None) -> QCResult:
        """Control charts of a production mix (docs/qc.md): per quantity (Va, %Gmm at Nini and
        Ndes, Gmb, Gmm, VMA) the points in compaction order, the target and tolerance limits,
        the individuals / moving-range control limits and the run-rule flags, and per lot the
        percent within limits and pay factor.

        Parameters
        ----------
        mix : str
        date_from, date_to : str, optional
            Compaction dates to chart, YYYY-MM-DD, both inclusive.
        criteria : str, optional
            Criteria set with the tolerances (default AASHTO M 323's design criteria).
        ndes : int, optional
            Design gyrations instead of the mix's.

        Raises
        ------
        NotFound
            Unknown mix.
        InvalidInput
            A date that is not YYYY-MM-DD, ``date_from`` after ``date_to``, a bad criteria set.
        """
        from labtool.qc import qc_charts

        date_from, date_to = iso_date(date_from, "qc: date_from"), iso_date(date_to, "qc: date_to")
        if date_from and date_to and date_from > date_to:
            raise InvalidInput(f"qc: date_from {date_from} is after date_to {date_to}; expected a date range")
        return QCResult.from_dict(qc_charts(self.conn, self._id(mix, "mix"), criteria, date_from, date_to, ndes))

    def predict(self, mix: str | None = None, gyrations: int | Iterable[float] = 300, phi0: float | None = None, *,
                specimen: str | None = None, options: Mapping[str, object] | None = None,
                calibration: int | None = None, eq7_from_dem: str | None = None) -> PredictionResult:
        """The model's compaction curve of a mix from its design (hybrid model, Eq. 10 of
        T. Man's paper) with the active calibration.

        Parameters
        ----------
        mix : str, optional
            The mix; optional with ``specimen``.
        gyrations : int or array_like
            N = 1..gyrations (default 300), or a list of gyration numbers >= 0.
        phi0 : float, optional
            Mixture volume fraction before the first gyration [-]; default the calibration's
            phi0 relation, else ``labtool.model.DEFAULT_PHI0``.
        specimen : str, optional
            A measured specimen: its mix, with phi0 from its own first record (N = 0 if
            logged) and the loading recorded on it (docs/model.md).
        options : mapping, optional
            Model options on top of the calibration, name to value, e.g.
            ``{"tau_rp": 26.3, "compaction": "additive"}`` (``labtool.model.option_names()``).
        calibration : int, optional
            A stored calibration version instead of the active one.
        eq7_from_dem : str, optional
            A stored DEM run: Eq. 7's A, B, tau from it (``options`` still win); the result's
            ``eq7_source`` says which.

        Raises
        ------
        NotFound
            Unknown mix, specimen, calibration version or DEM run.
        InvalidInput
            A bad option, or an input the model refuses.
        """
        mix, specimen = self._id(mix, 'mix'), self._id(specimen)
        from labtool.calibration.predict import predict_mix
        from labtool.model.params import option_assignments

        phi0_source = "--phi0"
        if specimen is not None:
            if phi0 is not None:
                raise InvalidInput("predict: a specimen gives phi0 itself; give phi0 without a specimen")
            curve = self.curve(specimen).record
            if mix is not None and mix != curve.mix_id:
                raise InvalidInput(f"predict: specimen '{specimen}' is of mix '{curve.mix_id}', not '{mix}'")
            mix = curve.mix_id
            finite = [k for k, v in enumerate(curve.pct_gmm) if not math.isnan(v)]
            if not finite:
                raise InvalidInput(f"predict: specimen '{specimen}' has no %Gmm (no Gmm for its mix); expected a Rice result")
            phi0 = float(curve.phi_mix[finite[0]])
            phi0_source = f"specimen {specimen} at N = {int(curve.gyration[finite[0]])}"
        elif mix is None:
            raise InvalidInput("predict: give a mix, or a specimen")
        merged, eq7_source = self._eq7_options(eq7_from_dem, options)
        mp = predict_mix(self.conn, mix, gyrations, phi0=phi0, phi0_source=phi0_source,
                         overrides=option_assignments(merged), calibration_version=calibration, specimen_id=specimen)
        return PredictionResult(mix, mp, eq7_source)

    def _fit_settings(self, free: Iterable[str], pool: Iterable[str] | None, eq7_from_dem: str | None,
                      options: Mapping[str, object] | None) -> tuple[tuple, tuple, list[str], dict | None]:
        """(free, pooled, model option assignments, Eq. 7 source) of a calibration or a
        cross-validation: the one reading of their settings."""
        from labtool.calibration.calibrate import DEFAULT_POOL, FREE_CHOICES, POOL_CHOICES, check_names
        from labtool.model.params import option_assignments

        if isinstance(free, str) or isinstance(pool, str):
            raise InvalidInput("calibrate: free and pool take a list of parameter names, e.g. free=['phi0']")
        free_list = check_names(free, FREE_CHOICES, "--free parameter")
        merged, eq7_source = self._eq7_options(eq7_from_dem, options)
        default: tuple[str, ...] = DEFAULT_POOL
        if pool is None and eq7_source is not None:
            from labtool.dem.eq7 import POOL_WITH_DEM

            default = POOL_WITH_DEM
        pooled = default if pool is None else check_names(pool, POOL_CHOICES, "--pool parameter")
        return free_list, pooled, option_assignments(merged), eq7_source

    def _eq7_options(self, run: str | None, options: Mapping[str, object] | None) -> tuple[dict, dict | None]:
        """(model options, Eq. 7 source) with Eq. 7 from DEM run ``run`` under ``options``
        (``labtool.dem.eq7.with_eq7_from_run``); ``options`` and None without a run."""
        if run is None:
            return dict(options or {}), None
        from labtool.dem.eq7 import with_eq7_from_run

        return with_eq7_from_run(self.conn, run, options or {})

    def calibrate(self, mixes: Iterable[str] = (), *, free: Iterable[str] = (), curve: str = "parabola",
                  pool: Iterable[str] | None = None, phi0_basis: str | None = None,
                  options: Mapping[str, object] | None = None, include_plateau: bool = False, dry_run: bool = False,
                  activate_anyway: bool = False, progress: Callable[[int], None] | None = None,
                  eq7_from_dem: str | None = None) -> CalibrationResult:
        """Calibrate the model on the measured specimens and store a new version, made active
        unless the activation guards object (docs/calibration.md). A rerun on unchanged data
        stores nothing new.

        Parameters
        ----------
        mixes : iterable of str
            Only these mixes (default all).
        free : iterable of str
            Per-specimen parameters besides tau_rp: ``phi0``, ``eta_scale``.
        curve : {"parabola", "line"}
            Form of tau_rp(r50) across specimens.
        pool : iterable of str, optional
            Parameters fitted across all specimens (default
            ``labtool.calibration.calibrate.DEFAULT_POOL``; with ``eq7_from_dem`` only
            eta_scale); ``()`` for none.
        phi0_basis : {"packing_index", "r50_mm", "fam_fraction"}, optional
            x of the phi0 relation used for mixes without specimens (default packing_index).
        options : mapping, optional
            Model readings, name to value, e.g. ``{"compaction": "additive"}``.
        include_plateau : bool
            Keep plateau curves (flat near 100 %Gmm) in the pooled fit and curves.
        dry_run : bool
            Fit and report; store nothing.
        activate_anyway : bool
            Make the new version active even when the guards object.
        progress : callable, optional
            Called with the step count (0..1000) as the fit proceeds.
        eq7_from_dem : str, optional
            A stored DEM run: Eq. 7's A, B, tau from it, held (``options`` still win),
            recorded in the version's settings.
        """
        from labtool.calibration.calibrate import DEFAULT_PHI0_BASIS, calibrate

        free_list, pooled, overrides, eq7_source = self._fit_settings(free, pool, eq7_from_dem, options)
        run = calibrate(self.conn, mix_ids=tuple(self._id(m, "mix") for m in mixes), free=free_list, curve=curve,
                        pooled=pooled, phi0_basis=phi0_basis or DEFAULT_PHI0_BASIS, overrides=overrides,
                        include_plateau=include_plateau, dry_run=dry_run, activate_anyway=activate_anyway,
                        progress=progress, eq7_source=eq7_source)
        return CalibrationResult(run, eq7_source)

    def cross_validate(self, mixes: Iterable[str] = (), *, free: Iterable[str] = (), curve: str = "parabola",
                       pool: Iterable[str] | None = None, phi0_basis: str | None = None,
                       options: Mapping[str, object] | None = None, include_plateau: bool = False,
                       progress: Callable[[int], None] | None = None,
                       eq7_from_dem: str | None = None) -> CrossValidationResult:
        """The held-out skill table alone (``labtool calibrate --cross-validate``): each mix
        held out of a calibration in turn and predicted, against the log-linear and
        mean-curve baselines (docs/calibration.md). Stores nothing. Parameters as
        :meth:`calibrate`; ``progress`` is called once per held-out mix."""
        from labtool.calibration.calibrate import DEFAULT_PHI0_BASIS, Settings, prepare
        from labtool.calibration.crossval import cross_validate

        free_list, pooled, overrides, eq7_source = self._fit_settings(free, pool, eq7_from_dem, options)
        mix_ids = tuple(self._id(m, "mix") for m in mixes)
        opts, specimens, _ = prepare(self.conn, mix_ids, overrides)
        settings = Settings(free=tuple(p for p in free_list if p != "tau_rp"), curve=curve, pooled=pooled,
                            phi0_basis=phi0_basis or DEFAULT_PHI0_BASIS, mixes=tuple(sorted(mix_ids)),
                            include_plateau=include_plateau)
        return CrossValidationResult(cross_validate(specimens, opts, settings, progress=progress), eq7_source)

    def calibrations(self) -> pd.DataFrame:
        """The stored calibration versions, oldest first: version, active, created_at (UTC),
        n_specimens, n_mixes, rmse_pct_gmm [% of Gmm], n_diagnostics, and the version's
        inputs_sha256, settings and summary (dicts)."""
        from labtool.calibration.store import list_calibrations

        rows = [{"version": r["version"], "active": r["active"], "created_at": r["created_at"],
                 "n_specimens": r["summary"].get("n_specimens", 0), "n_mixes": r["summary"].get("n_mixes", 0),
                 "rmse_pct_gmm": r["summary"].get("rmse_pct_gmm"), "n_diagnostics": r["n_diagnostics"],
                 "inputs_sha256": r["inputs_sha256"], "settings": r["settings"], "summary": r["summary"]}
                for r in list_calibrations(self.conn)]
        return frame(rows, ("version", "active", "created_at", "n_specimens", "n_mixes", "rmse_pct_gmm",
                            "n_diagnostics", "inputs_sha256", "settings", "summary"),
                     ("version", "n_specimens", "n_mixes", "n_diagnostics"))

    def calibration(self, version: int | None = None) -> Calibration | None:
        """A stored :class:`labtool.calibration.Calibration` (default the active one; None
        when there is none); ``.report()`` is its text, ``calibration_frame(cal)`` tabulates
        its specimens. Raises NotFound for a version that is not stored."""
        from labtool.calibration.predict import resolve_calibration

        return resolve_calibration(self.conn, version)

    def activate_calibration(self, version: int) -> None:
        """Make stored calibration ``version`` the one predictions and sheets use (audited).
        Raises NotFound for a version that is not stored."""
        from labtool.calibration.store import activate

        activate(self.conn, version)

    # ---- mix design from trial binder contents ------------------------------------------

    def design(self, design_id: str, *, target_va: float = 4.0, criteria: str | None = None,
               extrapolate: bool = False, include_flagged: bool = False) -> DesignResult:
        """A trial series (the mixes of one Design ID): per trial the mean volumetrics at
        Ndes, the optimum Pb where Va = ``target_va`` [%], the properties and criteria
        checks there, and with a calibration the model's predicted series (docs/design.md).

        Raises
        ------
        NotFound
            Unknown design.
        LabtoolError
            The target is not bracketed by the trials (unless ``extrapolate``), too few
            trials with specimens, or a bad ``target_va`` or criteria set.
        """
        design_id = self._id(design_id, 'design')
        from labtool.design import design_series, json_ready

        return DesignResult(**json_ready(design_series(self.conn, design_id, target_va=target_va, criteria=criteria,
                                                       extrapolate=extrapolate, include_flagged=include_flagged)))

    def exclude(self, specimen: str, reason: str) -> dict:
        """Leave ``specimen`` out of every mean, with the reason (audited)."""
        specimen = self._id(specimen)
        from labtool.store.status import exclude

        return exclude(self.conn, specimen, reason)

    def include(self, specimen: str) -> dict:
        """Count an excluded ``specimen`` again (audited)."""
        specimen = self._id(specimen)
        from labtool.store.status import include

        return include(self.conn, specimen)

    # ---- corrections (every one audited, every removed record kept; docs/store.md) -----

    def rename(self, specimen: str, new_id: str) -> dict:
        """Give a specimen imported under a wrong id its right id, with its gyrations, Gmb and
        exclusion; the old record is kept (:meth:`restore` undoes it)."""
        from labtool.store.correct import rename_specimen

        return rename_specimen(self.conn, specimen, new_id)

    def delete(self, target: str, *, reason: str, rice: str | None = None, gmb: bool = False,
               sample: str | None = None) -> dict:
        """Delete a specimen (with its Gmb), a mix without specimens or production samples
        (with its Rice results), one Rice result of mix ``target`` (``rice``: its sample), one
        production sample of mix ``target`` (``sample``: its id) or a specimen's Gmb (``gmb``);
        what is deleted is kept as superseded (:meth:`restore` puts it back)."""
        from labtool.store.correct import delete

        return delete(self.conn, target, reason, rice=rice, gmb=gmb, sample=sample)

    def restore(self, record: str | None = None, *, superseded: int | None = None) -> dict:
        """Put back the newest superseded version of mix or specimen ``record``, or exactly
        superseded version ``superseded`` (the N of "superseded #N" in :meth:`history`); the
        record it replaces is kept as superseded in turn."""
        from labtool.store.restore import latest_superseded, restore

        if (record is None) == (superseded is None):
            raise InvalidInput("restore: give a mix or specimen id, or superseded=N (one of them)")
        if superseded is None:
            assert record is not None  # one of the two, checked above
            superseded = latest_superseded(self.conn, record)
        return restore(self.conn, superseded)

    def approve(self, mix: str, by: str, role: str = "approved") -> dict:
        """Record that ``by`` reviewed (``role="reviewed"``) or approved the sheet of ``mix``
        (audited, dated UTC); the mix's sheets print the latest reviewer and approver."""
        from labtool.report.approvals import approve

        return approve(self.conn, mix, by, role)

    # ---- report -----------------------------------------------------------------------

    def report(self, mix: str | None = None, path: str | os.PathLike | None = None, *, specimen: str | None = None,
               design: str | None = None, all_mixes: bool = False, format: str | None = None,
               criteria: str | None = None, ndes: int | None = None, lab: str | None = None,
               config: str | os.PathLike | None = None, units: str = "si", target_va: float = 4.0,
               include_flagged: bool = False, date: str | None = None, linear: bool = False,
               page_size: str = "letter", specimens: str | None = None, force: bool = False,
               model: str | bool = "calibrated", model_details: bool = False,
               warn: Callable[[str], None] | None = None, progress: Callable[[str, int], None] | None = None
               ) -> WrittenSheet | list[WrittenSheet]:
        """Write the sheet of ``mix``, of a ``specimen`` or of a ``design`` (a trial series),
        or with ``all_mixes`` one sheet per mix: what ``labtool report`` does, with the same
        options and the same output rule (docs/report.md). Never over the store; an existing
        file only with ``force``, and only a sheet labtool wrote (docs/store.md).

        Parameters
        ----------
        mix, specimen, design : str, optional
            What the sheet is of (exactly one of them, or ``all_mixes``).
        path : path, optional
            A path ending in .pdf or .html is the file (its suffix is the format); any other
            path is a folder (made if missing) receiving ``<id>.pdf`` (``<id>.html`` with
            ``format="html"``). Default: the current folder; with ``all_mixes`` ``./reports``.
        all_mixes : bool
            One sheet per mix into the folder ``path``.
        format : {"pdf", "html"}, optional
            The format of sheets written into a folder (default pdf).
        criteria : str, optional
            Criteria set name or TOML path (default AASHTO M 323).
        ndes : int, optional
            Design gyrations instead of the mix's.
        lab : str, optional
            Laboratory name in the header; replaces the name in ``labtool.toml``.
        config : path, optional
            The ``labtool.toml`` with the laboratory's details and submittal defaults
            (default: the one beside the store, if any).
        units : {"si", "us"}
            ``us``: sieves in US designations, heights and diameters in inches, temperatures
            in °F, pressures in psi (masses stay in grams).
        target_va : float
            With ``design``: air voids at Ndes to design for, %.
        include_flagged : bool
            Average specimens flagged for an incomplete log, no measured Gmb or absorption
            above 2 % too.
        date : str, optional
            Date in the header (YYYY-MM-DD, default today).
        linear : bool
            Linear gyration axis on the compaction plot (default logarithmic).
        page_size : {"letter", "a4"}
        specimens : str, optional
            Specimens a mix sheet lists one by one: ``all``, ``latest:N`` or
            ``from:YYYY-MM-DD`` (default ``latest:12``; every specimen counts in the
            statistics, band and control charts).
        force : bool
            Replace an existing sheet that labtool wrote (never any other file).
        model : {"calibrated", "uncalibrated", "none"}
            ``calibrated``: the model's curve when a calibration is active, none (with the
            reason) otherwise; ``uncalibrated``: the curve even without a calibration,
            labelled so; ``none``: no curve (``report --no-model``). True and False stand
            for ``calibrated`` and ``none``.
        model_details : bool
            Add the appendix page with the model's inputs, readings and technical notes
            (``labtool report --model-details``).
        warn : callable, optional
            Receives each warning line (an undrawable logo, ...); default
            :func:`warnings.warn`.
        progress : callable, optional
            With ``all_mixes``: called with (mix id, number of sheets) after each mix.

        Returns
        -------
        WrittenSheet, or a list of them with ``all_mixes``.
        """
        from labtool.report.write import write_report

        written = write_report(self.conn, self._id(mix, "mix"), path, specimen=self._id(specimen),
                               design=self._id(design, "design"), all_mixes=all_mixes, fmt=format,
                               criteria=criteria, ndes=ndes, lab=lab, config=config, units=units,
                               target_va=target_va, include_flagged=include_flagged, linear=linear, model=model,
                               model_details=model_details, date=date, page_size=page_size,
                               specimens=specimens, force=force, warn=warn, progress=progress)
        return written if all_mixes else written[0]

    def export(self, mix: str | None = None, path: str | os.PathLike | None = None, *, design: str | None = None,
               target_va: float = 4.0, criteria: str | None = None, ndes: int | None = None, lab: str | None = None,
               date: str | None = None, force: bool = False) -> WrittenSheet:
        """Write the numbers of a mix's sheet (or of a trial series' design sheet) to an Excel
        workbook, one worksheet per section: unrounded values, curves gyration by gyration,
        every specimen (docs/report.md).

        Parameters
        ----------
        mix : str, optional
            The mix (or give ``design``).
        path : path
            The workbook to write; must end in .xlsx. An existing file only with ``force``,
            and only a workbook labtool exported.
        design : str, optional
            A Design ID: the design workbook (optimum with its checks, trials, the properties
            against Pb, the specimens).
        target_va : float
            With ``design``: air voids at Ndes to design for [%].
        criteria : str, optional
            Criteria set name or TOML path (default AASHTO M 323).
        ndes : int, optional
            Design gyrations instead of the mix's (mix workbooks).
        lab, date : str, optional
            Laboratory name, and the date recorded (YYYY-MM-DD, default today).
        force : bool
            Replace an existing workbook that labtool exported (never any other file).

        Returns
        -------
        WrittenSheet
            kind ``mix`` or ``design``, format ``xlsx``, pages None.
        """
        from labtool.files import OutputFile
        from labtool.report.design_sheet import design_sheet
        from labtool.report.export import write_design_workbook, write_workbook
        from labtool.report.sheet import mix_sheet
        from labtool.store.db import db_file

        if (mix is None) == (design is None):
            raise InvalidInput("export: give a mix or a design (one of them)")
        if path is None or Path(path).suffix.lower() != ".xlsx":
            raise InvalidInput(f"export: {path}: expected a .xlsx file name")
        target, date = Path(path), iso_date(date, "export: date") or today()
        ident: str
        if design is not None:
            ident, kind = self._id(design, "design"), "design"
            sheet = design_sheet(self.conn, ident, criteria=criteria, lab=lab, date=date, target_va=target_va)
            write = write_design_workbook
        else:
            assert mix is not None  # one of the two, checked above
            ident, kind = self._id(mix, "mix"), "mix"
            sheet = mix_sheet(self.conn, ident, criteria=criteria, lab=lab, date=date, ndes=ndes, specimens="all",
                              model="uncalibrated")  # the workbook keeps the model's inputs, calibrated or not
            write = write_workbook
        target.parent.mkdir(parents=True, exist_ok=True)
        with OutputFile(target, "xlsx", force=force, store=db_file(self.conn)) as tmp:
            write(sheet, tmp)
        return WrittenSheet(kind, ident, target, "xlsx", None)

    # ---- maintenance --------------------------------------------------------------------

    def check(self) -> CheckReport:
        """Check the store (integrity, foreign keys, derived values, the SQL views against
        the Python computation, orphans, audit trail; on a server its rows and catalog); a
        ``CheckReport`` with ``.ok`` and ``.problems``."""
        from labtool.store.maintenance import check

        return check(self.conn)

    def _sqlite_only(self, what: str, instead: str) -> None:
        """Refuse a command that only an SQLite store has, on a store on a server, in one line."""
        if self.url:
            from labtool.errors import Problem, StoreError
            from labtool.store.engine import mask_url

            raise StoreError([Problem(mask_url(self.url), f"'{what}' works on an SQLite store; on PostgreSQL {instead}")])

    def backup(self, path: str | os.PathLike, *, force: bool = False) -> dict:
        """Copy the store to ``path``: one consistent, self-contained SQLite file, checked
        before it gets its name, even while others import (docs/store.md). An existing file
        only with ``force``, and only an SQLite file (never the store itself).

        Returns
        -------
        dict
            backup, source (paths), schema_version, rows (row count per table).
        """
        from labtool.store.maintenance import backup

        if self.url:  # a store on a server: its SQLite copy, one consistent snapshot
            from labtool.store.maintenance import backup_server

            return backup_server(self.url, Path(path), force=force)
        return backup(self.conn, Path(path), force=force)

    def restore_backup(self, backup_file: str | os.PathLike) -> dict:
        """Make this store a copy of ``backup_file`` (written by :meth:`backup`); see
        :func:`restore_backup`. This connection sees the restored store afterwards."""
        return restore_backup(self.url or self.path, backup_file)

    # ---- DEM of the gyratory compactor (docs/dem.md) ------------------------------------

    def _dem_root(self) -> Path:
        from labtool.dem.run import work_root

        if self.url:  # nothing is beside a store on a server: the current folder, named after the
            # database the server says this is (a URL may name it in a parameter, or not at all)
            return Path.cwd() / f"{self.conn.raw.info.dbname}.dem"  # type: ignore[attr-defined]
        return work_root(self.path)

    def dem_runs(self) -> list[dict]:
        """The stored DEM runs (``status`` stored: run, source, grains, gyrations,
        pressure_kpa, mix, seed, ranks, wall_s [s], phi0, phi_final [-], dphi_final, c, escaped)
        and the unfinished ones (``unfinished``: done_gyrations of gyrations), oldest first; a
        run that fails the checks is listed as ``invalid`` with its ``problem``."""
        from labtool.dem.run import list_runs

        return list_runs(self.conn, self._dem_root())

    def dem_run(self, run: str) -> dict:
        """One stored DEM run as its record: settings, geometry, rows (phi(N), phi_core,
        height_mm per gyration), the Eq. 7 fits; the format :meth:`import_dem_runs` reads.
        Raises NotFound for a run that is not stored."""
        from labtool.dem.store import load_run

        return load_run(self.conn, run)

    def import_dem_runs(self, paths: str | os.PathLike | Iterable[str | os.PathLike]) -> list[str]:
        """Import DEM run files (a folder: its .json files), all or nothing; the run ids."""
        from labtool.dem.store import import_run_files

        names = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
        files = _input_files(names, "DEM run files", lambda folder: sorted(folder.glob("*.json")))
        if not files:
            raise InvalidInput(f"{names[0] if names else 'dem import'}: no .json run files; expected files written by "
                               "'labtool dem show RUN --json'")
        return import_run_files(self.conn, files)

    def delete_dem_run(self, run: str) -> dict:
        """Remove a stored DEM run; it is kept whole in the audit trail. Returns what was kept
        (row_count, rows)."""
        from labtool.dem.store import delete_run

        return delete_run(self.conn, run)

    def run_dem(self, *, grains: int = 700, gyrations: int = 20, pressure_kpa: float = 600.0,
                angle_deg: float = 1.25, mix: str | None = None, d_mm: float = 2.0, spread: float = 0.2,
                mould_diameters: float = 10.0, friction: float = 0.5, seed: int = 1, ranks: int = 1,
                period_s: float = 0.02, scene: str = "mould", name: str | None = None,
                progress: Callable[[str], None] | None = None) -> dict:
        """Generate, prepare under load, gyrate and store one DEM run with LAMMPS (docs/dem.md);
        its record (as :meth:`dem_run`).

        Parameters
        ----------
        grains, gyrations : int
            Number of grains (20 to 10000) and gyrations.
        pressure_kpa : float
            Dead load on the top plate [kPa].
        angle_deg : float
            Mould tilt [deg].
        mix : str, optional
            Grains from the coarse (> 2.36 mm) fraction of this stored mix, scaled to ``d_mm``.
        d_mm : float
            Grain diameter [mm] (with ``mix``: the scene's volume-mean diameter).
        spread : float
            Diameters uniform in [d(1-F), d(1+F)] (0 with ``mix``).
        mould_diameters : float
            Mould inner diameter in grain diameters.
        friction : float
            Coulomb friction of every contact [-].
        seed, ranks : int
            Random seed, and MPI ranks (at most the machine's cores).
        period_s : float
            Simulated time of one gyration [s].
        scene : {"mould", "periodic"}
            The gyrating particle mould, or a laterally periodic cell of the same cross-section
            between rough plates (no side wall; docs/dem.md).
        name : str, optional
            Run id (default ``MIX-700g-600kPa-s1``, ``mono`` without a mix, ``-periodic`` added
            for the periodic scene).
        progress : callable, optional
            Called with a line per gyration.

        Raises
        ------
        labtool.dem.run.Interrupted
            Ctrl-C or SIGTERM: the run is kept in ``.folder``, resumable (:meth:`resume_dem`).
        """
        from labtool.dem.engine import find_engine
        from labtool.dem.run import create_run, default_run_name, new_run_problem, new_settings
        from labtool.dem.store import run_ids

        settings = new_settings(self.conn, grains=grains, gyrations=gyrations, pressure_kpa=pressure_kpa,
                                angle_deg=angle_deg, mix=self._id(mix, "mix"), d_mm=d_mm, spread=spread,
                                mould_diameters=mould_diameters, friction=friction, seed=seed, ranks=ranks,
                                period_s=period_s, scene=scene)
        name = name or default_run_name(settings)
        if (bad := new_run_problem(settings, name)) is not None:
            raise InvalidInput(f"dem run: {bad}")
        if name in run_ids(self.conn):
            raise InvalidInput(f"DEM run '{name}' is already stored; expected a new --name")
        engine = find_engine()
        return self._advance_dem(create_run(self._dem_root(), name, settings, engine), engine, progress)

    def resume_dem(self, run: str, *, progress: Callable[[str], None] | None = None) -> dict:
        """Continue an interrupted DEM run from its last whole gyration and store it; its
        record. Raises NotFound when there is no unfinished run of that name."""
        from labtool.dem.engine import find_engine
        from labtool.dem.run import STATE, run_folder, unfinished_folders

        folder = run_folder(self._dem_root(), run)
        if not (folder / STATE).is_file():
            pending = [p.name for p in unfinished_folders(self._dem_root())]
            raise NotFound(f"{folder}: no unfinished DEM run '{run}'; expected one of: {', '.join(pending) or 'none'}")
        return self._advance_dem(folder, find_engine(), progress)

    def _advance_dem(self, folder: Path, engine: Engine, progress: Callable[[str], None] | None) -> dict:
        from labtool.dem.run import Interrupted, advance, finish_run

        try:
            state = advance(folder, engine, progress or (lambda line: None))
        except KeyboardInterrupt:
            raise Interrupted(folder) from None
        return finish_run(self.conn, folder, state)


def restore_backup(store: str | os.PathLike, backup_file: str | os.PathLike) -> dict:
    """Make the store at ``store`` a copy of ``backup_file`` (written by ``labtool backup``):
    a copy of the backup is migrated and checked first, and only a good one replaces the store,
    which is saved beside it as ``STORE.replaced-UTCTIME.db``; recorded in the history
    (docs/store.md). A function of the path, not of an open :class:`Store`: it restores onto
    a store this labtool cannot open (a newer schema, say), or where there is none. ``store``
    may be a PostgreSQL URL (role admin): the server's rows are saved as an SQLite copy beside
    the backup, ``DBNAME.replaced-UTCTIME.db``, and replaced in one transaction.

    Returns
    -------
    dict
        store, backup, sha256, previous_saved_as, schema_version_of_backup, rows.
    """
    from labtool.store.engine import is_server_url
    from labtool.store.maintenance import restore_backup as restore

    return restore(str(store) if is_server_url(store) else Path(store), Path(backup_file))
