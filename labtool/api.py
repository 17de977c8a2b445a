"""labtool as a library: one store object over the whole data flow.

``labtool.open(path)`` gives a :class:`Store`; its methods import files, read the store as
pandas DataFrames, compute volumetrics, predict, calibrate and write sheets. The command
line is a thin layer over these methods (docs/api.md has a walk-through)::

    import labtool
    store = labtool.open("labtool.db", create=True)
    store.import_files(["sample_data/paper-3N"])
    store.curves(specimen="3N50-1")          # DataFrame, one row per gyration

Units are in the column names (``height_mm``, ``pct_gmm`` in percent of Gmm, ``phi_mix``
dimensionless). Nothing here writes outside labtool's own transactions; pandas is imported
only by the methods that return DataFrames.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from labtool.errors import LabtoolError
from labtool.report.write import WrittenSheet  # what Store.report returns

CURVE_COLUMNS = ("specimen", "mix", "gyration", "height_mm", "gmb_est", "pct_gmm", "phi_mix")
"""Columns of :meth:`Store.curves` (long form: one row per specimen and gyration)."""


def _pd():
    import pandas

    return pandas


def frame(rows: list[dict], columns: Iterable[str], integer_columns: Iterable[str] = ()):
    """A DataFrame of ``rows`` with the given column order; ``integer_columns`` become the
    nullable ``Int64`` dtype, so a missing whole number stays a whole number (not 75.0)."""
    pd = _pd()
    df = pd.DataFrame(rows, columns=list(columns))
    for name in integer_columns:
        df[name] = df[name].astype("Int64")
    return df


def summary_text(mix) -> str | None:
    """A mix's design summary as "N: %Gmm; ..." (``N 7: 86.5 %Gmm; ...``), or None."""
    points = ((mix.extra or {}).get("design_summary") or {}).get("points") or []
    return "; ".join(f"N {int(n)}: {p:g} %Gmm" for n, p in points) or None


def records(df) -> list[dict]:
    """A DataFrame's rows as plain Python dicts for JSON: NaN and NA become None, numpy
    scalars Python numbers."""
    pd = _pd()
    out = []
    for row in df.to_dict(orient="records"):
        clean = {}
        for key, value in row.items():
            if isinstance(value, (list, tuple, dict)):
                clean[key] = value
                continue
            if value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value)):
                clean[key] = None
            elif hasattr(value, "item"):
                clean[key] = value.item()
            else:
                clean[key] = value
        out.append(clean)
    return out


# ------------------------------------------------------------------------------ results

@dataclass(frozen=True)
class ImportResult:
    """What :meth:`Store.import_files` did: one outcome per file, and replicate warnings
    (Gmm or Gmb ranges beyond their d2s limits) of the mixes it touched."""

    files: list
    warnings: list[str] = field(default_factory=list)
    """Replicate ranges beyond their d2s limit that this import caused."""

    def to_frame(self):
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

    record: object

    def to_frame(self):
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
        df = _pd().DataFrame(data, columns=list(CURVE_COLUMNS))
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

    def __getitem__(self, key: str):
        return self.result[key]

    def to_frame(self):
        """One row per quantity: quantity (result key), label, value, unit, and why a value
        is missing (``note``)."""
        missing = self.result.get("not_available", {})
        rows = [{"quantity": key, "label": label, "value": self.result.get(key), "unit": unit,
                 "note": missing.get(key)} for key, label, unit in VOLUMETRIC_QUANTITIES]
        return frame(rows, ("quantity", "label", "value", "unit", "note"))

    def checks(self):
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
    prediction: object

    @property
    def warnings(self) -> list[str]:
        return list(self.prediction.warnings)

    def to_frame(self):
        """One row per gyration: gyration, phi_vp, dphi_rp, xi, phi [-] (Eqs. 4-10 of the
        paper), pct_gmm [% of Gmm] = 100·phi, the 95 % band of the mean curve
        band_low_pct_gmm / band_high_pct_gmm (NaN without a calibration), and progress [-],
        the terminal reading's P(N), the share of the way from phi0 to the terminal density
        (NaN in the additive reading, where phi is phi_vp + xi·dphi_rp under the bound)."""
        pd = _pd()
        rows = self.prediction.csv_rows()
        df = pd.DataFrame(rows[1:], columns=rows[0]).replace({"": math.nan})
        df["gyration"] = df["gyration"].astype("int64")
        for name in ("band_low_pct_gmm", "band_high_pct_gmm"):
            df[name] = df[name].astype("float64")
        share = self.prediction.prediction.progress
        df["progress"] = math.nan if share is None else [float(v) for v in share]
        df.insert(0, "mix", self.mix)
        return df

    def to_json_dict(self) -> dict:
        return self.prediction.to_json_dict()


@dataclass(frozen=True)
class CalibrationResult:
    """What :meth:`Store.calibrate` did (``run``: a :class:`labtool.calibration.CalibrationRun`):
    the calibration, whether it was stored, and which version it equals when unchanged."""

    run: object

    @property
    def calibration(self):
        return self.run.calibration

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

    def to_frame(self):
        return calibration_frame(self.run.calibration)

    def report(self) -> str:
        return self.run.calibration.report()

    def to_json_dict(self) -> dict:
        return self.run.to_json_dict()


def calibration_frame(calibration):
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


# -------------------------------------------------------------------------------- store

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
    labtool.errors.LabtoolError
        No store at ``path`` (and ``create`` is false), a folder, an unreadable file or a
        store newer than this labtool.
    """
    from labtool.store.db import connect, resolve_db_path

    resolved = resolve_db_path(path)
    return Store(connect(resolved, create=create), resolved)


class Store:
    """A labtool store: the SQLite file and everything computed from it.

    Tables come back as pandas DataFrames, results as typed objects with ``.to_frame()``.
    ``conn`` is the underlying ``sqlite3.Connection`` for the library's lower-level functions
    (``labtool.store.queries`` and the like).
    """

    def __init__(self, conn, path: Path):
        self.conn = conn
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"labtool.Store({str(self.path)!r})"

    def _id(self, text: str | None, *kinds: str) -> str | None:
        """The stored id a user typed (``labtool.store.ids.resolve_id``)."""
        from labtool.store.ids import resolve_id

        return resolve_id(self.conn, text, *kinds)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    # ---- import -----------------------------------------------------------------------

    def import_files(self, paths, replace: bool = False, dry_run: bool = False, *,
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
        labtool.errors.LabtoolError
            One problem per bad value, naming file, sheet, row and column.
        """
        from labtool.importers import limits
        from labtool.store.imports import import_files
        from labtool.store.watch import importable_files

        if isinstance(paths, (str, os.PathLike)):
            paths = [paths]
        files: list[Path] = []
        for p in map(Path, paths):
            if not p.exists():
                raise LabtoolError(f"{p}: no such file or folder; expected a file to import")
            files.extend(importable_files(p) if p.is_dir() else [p])
        outcomes = import_files(self.conn, files, replace=replace, dry_run=dry_run,
                                gmm_d2s=limits.GMM_D2S if gmm_d2s is None else gmm_d2s,
                                gmb_d2s=limits.GMB_D2S if gmb_d2s is None else gmb_d2s, date_format=date_format)
        return ImportResult(outcomes, [w for o in outcomes for w in o.replicate])

    # ---- reading ----------------------------------------------------------------------

    def mixes(self):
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

    def specimens(self, mix: str | None = None):
        """Specimens (of ``mix``, or all) with %Gmm at Nini, Ndes and the final gyration.

        Columns: id, mix, curve_kind, mass_g [g], diameter_mm [mm], gmb, gmm [-],
        correction C [-], n_final, nini, ndes [gyrations] (levels from the default criteria
        set, AASHTO M 323), pct_gmm_nini, pct_gmm_ndes, pct_gmm_final [% of Gmm], flags
        (list of notes), metadata (the log's other label/value rows, a dict), excluded (the
        reason given to ``exclude``, or None), qc_gmm [-] and qc_gmm_source: the Gmm the
        specimen is judged against in production QC and where it comes from (``own``,
        ``day``, ``earlier``, ``design``; ``labtool.qc.gmm``, default window), while gmm and
        the %Gmm columns use the mix's Gmm. Raises LabtoolError for an unknown mix.
        """
        mix = self._id(mix, 'mix')
        import json

        from labtool.qc.gmm import specimen_gmms
        from labtool.store.queries import load_curve, load_mix, specimen_rows
        from labtool.store.status import exclusions
        from labtool.volumetrics import load_criteria
        from labtool.volumetrics.indices import pct_gmm_at

        def at(curve, n):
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
        T 312 correction; docs/volumetrics.md). Raises LabtoolError for an unknown id."""
        specimen = self._id(specimen)
        from labtool.store.queries import load_curve

        return Curve(load_curve(self.conn, specimen))

    def curves(self, mix: str | None = None, *, specimen: str | None = None):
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
        """
        mix, specimen = self._id(mix, 'mix'), self._id(specimen)
        from labtool.store.queries import load_mix, specimen_rows

        if specimen is not None:
            if mix is not None:
                raise ValueError("curves: give mix or specimen, not both")
            return self.curve(specimen).to_frame()
        if mix is not None:
            load_mix(self.conn, mix)
        parts = [self.curve(r["id"]).to_frame() for r in specimen_rows(self.conn, mix)]
        if not parts:
            return frame([], CURVE_COLUMNS)
        return _pd().concat(parts, ignore_index=True)

    def history(self, target: str | None = None):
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
        from labtool.qc.gmm import specimen_gmms
        from labtool.qc.series import settings
        from labtool.store.queries import load_curve, load_curves, load_mix_as_used
        from labtool.store.status import split_specimens
        from labtool.volumetrics import CriteriaError, load_criteria, mix_volumetrics, specimen_volumetrics

        try:
            crit = load_criteria(criteria)
        except CriteriaError as exc:
            raise LabtoolError(str(exc)) from exc
        if self.conn.execute("SELECT 1 FROM mixes WHERE id = ?", (target,)).fetchone() is not None:
            every = load_curves(self.conn, target)
            if not every:
                raise LabtoolError(f"mix '{target}' has no specimens; expected compacted specimens to compute volumetrics")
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
            raise LabtoolError(f"'{target}' is neither a mix nor a specimen in the store; "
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
           criteria: str | None = None, ndes: int | None = None) -> dict:
        """Control charts of a production mix (docs/qc.md): per quantity (Va, %Gmm at Nini and
        Ndes, Gmb, Gmm, VMA) the points in compaction order, the target and tolerance limits,
        the individuals / moving-range control limits and the run-rule flags.

        Parameters
        ----------
        mix : str
        date_from, date_to : str, optional
            Compaction dates to chart, YYYY-MM-DD, both inclusive.
        criteria : str, optional
            Criteria set with the tolerances (default AASHTO M 323's design criteria).
        ndes : int, optional
            Design gyrations instead of the mix's.
        """
        mix = self._id(mix, 'mix')
        from labtool.qc import qc_charts

        return qc_charts(self.conn, mix, criteria, date_from, date_to, ndes)

    def predict(self, mix: str | None = None, gyrations=300, phi0: float | None = None, *,
                specimen: str | None = None, options: Iterable[str] = (),
                calibration: int | None = None) -> PredictionResult:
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
        options : iterable of str
            Model options ``NAME=VALUE`` on top of the calibration, e.g. ``tau_rp=26.3``.
        calibration : int, optional
            A stored calibration version instead of the active one.
        """
        mix, specimen = self._id(mix, 'mix'), self._id(specimen)
        from labtool.calibration.predict import predict_mix

        phi0_source = "--phi0"
        if specimen is not None:
            if phi0 is not None:
                raise LabtoolError("predict: a specimen gives phi0 itself; give phi0 without a specimen")
            curve = self.curve(specimen).record
            if mix is not None and mix != curve.mix_id:
                raise LabtoolError(f"predict: specimen '{specimen}' is of mix '{curve.mix_id}', not '{mix}'")
            mix = curve.mix_id
            finite = [k for k, v in enumerate(curve.pct_gmm) if not math.isnan(v)]
            if not finite:
                raise LabtoolError(f"predict: specimen '{specimen}' has no %Gmm (no Gmm for its mix); expected a Rice result")
            phi0 = float(curve.phi_mix[finite[0]])
            phi0_source = f"specimen {specimen} at N = {int(curve.gyration[finite[0]])}"
        elif mix is None:
            raise LabtoolError("predict: give a mix, or a specimen")
        mp = predict_mix(self.conn, mix, gyrations, phi0=phi0, phi0_source=phi0_source, overrides=list(options),
                         calibration_version=calibration, specimen_id=specimen)
        return PredictionResult(mix, mp)

    def calibrate(self, mixes: Iterable[str] = (), *, free: str | Iterable[str] = (), curve: str = "parabola",
                  pool: str | Iterable[str] | None = None, phi0_basis: str | None = None, options: Iterable[str] = (),
                  include_plateau: bool = False, dry_run: bool = False, activate_anyway: bool = False,
                  progress=None, eq7_source: dict | None = None) -> CalibrationResult:
        """Calibrate the model on the measured specimens and store a new version, made active
        unless the activation guards object (docs/calibration.md). A rerun on unchanged data
        stores nothing new.

        Parameters
        ----------
        mixes : iterable of str
            Only these mixes (default all).
        free : str or iterable of str
            Per-specimen parameters besides tau_rp: ``phi0``, ``eta_scale`` (a list, or
            comma-separated as on the command line).
        curve : {"parabola", "line"}
            Form of tau_rp(r50) across specimens.
        pool : str or iterable of str, optional
            Parameters fitted across all specimens (default
            ``labtool.calibration.calibrate.DEFAULT_POOL``); ``"none"`` or ``()`` for none.
        phi0_basis : {"packing_index", "r50_mm", "fam_fraction"}, optional
            x of the phi0 relation used for mixes without specimens (default packing_index).
        options : iterable of str
            Model readings ``NAME=VALUE``.
        include_plateau : bool
            Keep plateau curves (flat near 100 %Gmm) in the pooled fit and curves.
        dry_run : bool
            Fit and report; store nothing.
        activate_anyway : bool
            Make the new version active even when the guards object.
        eq7_source : dict, optional
            Where Eq. 7's A, B, tau in ``options`` came from (a DEM run, labtool.dem.eq7),
            stored in the version's settings.
        """
        from labtool.calibration.calibrate import (DEFAULT_PHI0_BASIS, DEFAULT_POOL, FREE_CHOICES, POOL_CHOICES,
                                                   calibrate, parse_list)

        def names(value):
            return value if value is None or isinstance(value, str) else ",".join(value) or "none"

        free_list = parse_list(names(free) if free else None, FREE_CHOICES, "--free parameter")
        pooled = DEFAULT_POOL if pool is None else parse_list(names(pool), POOL_CHOICES, "--pool parameter")
        run = calibrate(self.conn, mix_ids=tuple(self._id(m, "mix") for m in mixes), free=free_list, curve=curve, pooled=pooled,
                        phi0_basis=phi0_basis or DEFAULT_PHI0_BASIS, overrides=tuple(options),
                        include_plateau=include_plateau, dry_run=dry_run, activate_anyway=activate_anyway,
                        progress=progress, eq7_source=eq7_source)
        return CalibrationResult(run)

    def calibrations(self):
        """The stored calibration versions, oldest first: version, active, created_at (UTC),
        n_specimens, n_mixes, rmse_pct_gmm [% of Gmm], n_diagnostics."""
        from labtool.calibration.store import list_calibrations

        rows = [{"version": r["version"], "active": r["active"], "created_at": r["created_at"],
                 "n_specimens": r["summary"].get("n_specimens", 0), "n_mixes": r["summary"].get("n_mixes", 0),
                 "rmse_pct_gmm": r["summary"].get("rmse_pct_gmm"), "n_diagnostics": r["n_diagnostics"]}
                for r in list_calibrations(self.conn)]
        return frame(rows, ("version", "active", "created_at", "n_specimens", "n_mixes", "rmse_pct_gmm",
                            "n_diagnostics"), ("version", "n_specimens", "n_mixes", "n_diagnostics"))

    def calibration(self, version: int | None = None):
        """A stored :class:`labtool.calibration.Calibration` (default the active one; None
        when there is none). ``calibration_frame(cal)`` tabulates its specimens."""
        from labtool.calibration.predict import resolve_calibration

        return resolve_calibration(self.conn, version)

    # ---- mix design from trial binder contents ------------------------------------------

    def design(self, design_id: str, *, target_va: float = 4.0, criteria: str | None = None,
               extrapolate: bool = False, include_flagged: bool = False) -> dict:
        """A trial series (the mixes of one Design ID): per trial the mean volumetrics at
        Ndes, the optimum Pb where Va = ``target_va`` [%], the properties and criteria
        checks there, and with a calibration the model's predicted series (docs/design.md).
        JSON-ready dict; raises LabtoolError when the target is not bracketed (unless
        ``extrapolate``) or the design is unknown."""
        design_id = self._id(design_id, 'design')
        from labtool.design import design_series, json_ready

        return json_ready(design_series(self.conn, design_id, target_va=target_va, criteria=criteria,
                                        extrapolate=extrapolate, include_flagged=include_flagged))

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

    # ---- maintenance --------------------------------------------------------------------

    def check(self):
        """Check the store (integrity, foreign keys, derived values, the SQL views against
        the Python computation, orphans, audit trail); a ``CheckReport`` with ``.ok`` and
        ``.problems``."""
        from labtool.store.maintenance import check

        return check(self.conn)
