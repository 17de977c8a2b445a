"""``labtool browse``: the store, read-only, in Datasette (the optional ``browse`` extra).

Every table, view and column gets a title, a unit and a description (Datasette metadata), and
the canned queries a lab asks for are ready: the specimens of a mix, %Gmm at Ndes, one
specimen's curve, the audit trail. The results come from the store's own views (``curves``,
``specimen_summary``, ``mix_gmm``; docs/store.md), so what the browser shows is what labtool
computes. Datasette reads the file through read-only connections; no query can write. A
visitor's own SQL is refused unless ``--allow-sql``; SQLite's memory in the server is bounded.
"""

from __future__ import annotations

from pathlib import Path

DEFAULT_PORT = 8001

# column -> (title, unit, description); unit "-" for dimensionless, "" for text and ids.
COMMON_COLUMNS: dict[str, tuple[str, str, str]] = {
    "mix_id": ("Mix", "", "Mix id, as in the mix design file"),
    "specimen_id": ("Specimen", "", "Specimen id, as in the height log"),
    "import_id": ("Import", "", "Number of the import (row of imports) that wrote this record"),
    "content_sha256": ("Content hash", "", "sha256 of the record's content as imported; 'labtool check' recomputes it"),
    "extra": ("Other values", "", "Other values the file carried for this row, as JSON"),
    "method": ("Method", "", "How the gravity was obtained"),
    "mass_dry_g": ("Dry mass A", "g", "Mass of the dry sample in air (A)"),
    "mass_in_water_g": ("Mass in water C", "g", "Mass of the sample in water (C)"),
    "gmm": ("Gmm", "-", "Theoretical maximum specific gravity (AASHTO T 209)"),
    "gmb": ("Gmb", "-", "Measured bulk specific gravity of the compacted specimen (AASHTO T 166)"),
    "absorption_pct": ("Water absorption", "% by volume", "100·(B − A)/(B − C); above 2 % the SSD method is not valid"),
    "curve_kind": ("Curve kind", "", "'heights' (a height log) or 'pct_gmm' (%Gmm already converted by the compactor)"),
    "mass_g": ("Specimen mass", "g", "Mass of the specimen W_m"),
    "diameter_mm": ("Mould diameter", "mm", "Mould diameter d"),
    "compacted_on": ("Compacted on", "", "Date of compaction, ISO 8601 (YYYY-MM-DD) for logs imported since schema 7"),
    "tool_version": ("labtool version", "", "Version of labtool that made the record"),
    "os_user": ("User", "", "Operating-system user who ran the command"),
    "command": ("Command", "", "The labtool command line that made the record"),
    "version": ("Calibration version", "", "Number of the stored calibration version"),
    "ndes": ("Ndes", "gyrations", "Design number of gyrations of the mix"),
    "gyration": ("Gyration N", "gyrations", "Gyration number (0: before the first gyration)"),
    "height_mm": ("Height h_N", "mm", "Specimen height at gyration N"),
    "gmb_est": ("Gmb_est(N)", "-", "W_m/(π·d²/4·h_N)/γ_w with γ_w = 1 g/cm³ (AASHTO T 312)"),
    "pct_gmm": ("%Gmm(N)", "% of Gmm", "Corrected density 100·C·Gmb_est(N)/Gmm (AASHTO T 312)"),
    "phi_mix": ("phi_mix(N)", "-", "Mixture volume fraction %Gmm/100"),
    "correction": ("Correction C", "-", "Gmb/Gmb_est(N_final), per specimen (NULL without a measured Gmb)"),
    "n_first": ("First N", "gyrations", "First recorded gyration"),
    "n_final": ("Final N", "gyrations", "Last recorded gyration"),
    "r50_mm": ("r50", "mm", "Median radius of the gradation (docs/model.md)"),
    "rmse_pct_gmm": ("RMSE", "% of Gmm", "Root-mean-square error of the fitted curve"),
    "notes": ("Notes", "", "Notes"),
    "sha256": ("File hash", "", "sha256 of the imported file"),
}

TABLES: dict[str, tuple[str, str, dict[str, tuple[str, str, str]]]] = {
    # name: (title, description, columns that differ from COMMON_COLUMNS or are the table's own)
    "curves": ("Compaction curves", "One row per specimen and gyration: height, Gmb_est, corrected %Gmm and "
               "phi_mix, computed from the stored heights and gravities (AASHTO T 312). A view: nothing is stored.", {}),
    "specimen_summary": ("Specimen summary", "One row per specimen: gravities, correction factor, range of the log, "
                         "%Gmm at the first and final gyration and at the mix's Ndes. A view.", {
        "n_rows": ("Rows", "", "Number of recorded gyrations"),
        "height_final_mm": ("Final height", "mm", "Height at the final recorded gyration"),
        "pct_gmm_first": ("%Gmm first", "% of Gmm", "%Gmm at the first recorded gyration"),
        "pct_gmm_final": ("%Gmm final", "% of Gmm", "%Gmm at the final recorded gyration"),
        "pct_gmm_ndes": ("%Gmm at Ndes", "% of Gmm", "%Gmm at the mix's own Ndes row (NULL without one)")}),
    "mix_gmm": ("Mix Gmm", "Gmm of each mix: the mean of its Rice results (AASHTO T 209). A view.", {
        "n_results": ("Rice results", "", "Number of Rice results"),
        "range_gmm": ("Range", "-", "Largest minus smallest Rice result (acceptable range d2s 0.014)")}),
    "mixes": ("Mixes", "Mix designs: gradation in gradations, gravities and binder as imported.", {
        "id": ("Mix", "", "Mix id"),
        "nmas_mm": ("NMAS", "mm", "Nominal maximum aggregate size"),
        "pb_pct": ("Pb", "% by mass of mix", "Binder content"),
        "gb": ("Gb", "-", "Binder specific gravity"),
        "gsb": ("Gsb", "-", "Aggregate bulk specific gravity"),
        "gse": ("Gse", "-", "Aggregate effective specific gravity, when the design gives it"),
        "binder_grade": ("Binder grade", "", "Performance grade of the binder"),
        "binder_viscosity_pa_s": ("Binder viscosity", "Pa·s", "Binder viscosity at compaction (default 0.28)"),
        "binder_viscosity_defaulted": ("Viscosity defaulted", "", "1 when the viscosity is the 0.28 Pa·s default"),
        "traffic_mesal": ("Traffic", "million ESALs", "Design traffic over 20 years"),
        "r50_override_mm": ("r50 override", "mm", "Median radius used instead of the computed one"),
        "notes": ("Notes", "", "Notes of the mix design"),
        "design_id": ("Design", "", "Trial series the mix belongs to (mixes of one design differ in Pb)")}),
    "gradations": ("Gradations", "Percent passing per sieve of each mix design.", {
        "sieve_mm": ("Sieve", "mm", "Sieve opening"),
        "pct_passing": ("Passing", "% by mass", "Percent passing the sieve")}),
    "specimens": ("Specimens", "Compacted specimens as imported from their height logs.", {
        "id": ("Specimen", "", "Specimen id"),
        "pressure_kpa": ("Pressure", "kPa", "Vertical pressure of the compactor (600 ± 18 kPa)"),
        "angle_deg": ("Angle", "degrees", "Gyration angle (1.16° internal, 1.25° older machines)"),
        "gyration_target": ("Gyration target", "gyrations", "Number of gyrations the compactor was set to"),
        "extra_columns": ("Other log columns", "", "Names of the other per-gyration columns of the log (JSON)"),
        "metadata": ("Other log rows", "", "Label/value rows of the log that name no column here (JSON)"),
        "compaction_temp_c": ("Compaction temperature", "°C", "Temperature of the mix at compaction, from the log"),
        "compactor_id": ("Compactor", "", "Id of the gyratory compactor, from the log"),
        "operator": ("Operator", "", "Who compacted the specimen, from the log")}),
    "specimen_exclusions": ("Excluded specimens", "Specimens left out of every mean with 'labtool exclude', "
                            "and why; 'labtool include' removes the row (both in the audit trail).", {
        "specimen_id": ("Specimen", "", "Specimen id"),
        "reason": ("Reason", "", "Why the specimen must not count"),
        "excluded_at": ("Excluded at", "UTC", "Time of the exclusion")}),
    "gyrations": ("Gyrations", "The raw height log: one row per specimen and gyration (see the curves view for %Gmm).", {
        "n": ("Gyration N", "gyrations", "Gyration number (0: before the first gyration)"),
        "pct_gmm_reported": ("%Gmm reported", "% of Gmm", "%Gmm as the compactor software reported it (curve-only)")}),
    "gmm_results": ("Rice results", "Theoretical maximum specific gravity per mix and sample (AASHTO T 209).", {
        "sample": ("Sample", "", "Sample id of the Rice test"),
        "mass_flask_water_g": ("Flask + water D", "g", "Flask filled with water (flask method)"),
        "mass_flask_sample_water_g": ("Flask + sample + water E", "g", "Flask, sample and water (flask method)")}),
    "gmb_results": ("Bulk gravities", "Bulk specific gravity of each compacted specimen (AASHTO T 166, SSD).", {
        "mass_ssd_g": ("SSD mass B", "g", "Saturated surface-dry mass (B)"),
        "lot": ("Lot", "", "The specimen's lot as its bench sheet names it (its log's Lot row, when given, agrees)"),
        "sublot": ("Sublot", "", "The specimen's sublot as its bench sheet names it")}),
    "production_samples": ("Production samples", "Per sample of a production mix: the ignition-oven binder content "
                           "as measured and the oven's calibration factor (AASHTO T 308; corrected = measured − factor, "
                           "computed by 'labtool qc'), with its date, lot and sublot.", {
        "sample": ("Sample", "", "Production sample id"),
        "sampled_on": ("Sampled on", "", "Sampling date, ISO 8601 (YYYY-MM-DD)"),
        "lot": ("Lot", "", "Lot the sample belongs to"),
        "sublot": ("Sublot", "", "Sublot the sample belongs to"),
        "binder_measured_pct": ("Binder content measured", "% by mass of mix", "As the ignition oven measured it"),
        "calibration_factor_pct": ("Calibration factor", "% by mass of mix",
                                   "The oven's calibration factor for the mix, subtracted from the measured value")}),
    "production_sieves": ("Production gradations", "Percent passing per sieve of each production sample.", {
        "sample": ("Sample", "", "Production sample id"),
        "sieve_mm": ("Sieve", "mm", "Sieve opening"),
        "pct_passing": ("Passing", "% by mass", "Percent passing the sieve")}),
    "imports": ("Imports", "One row per imported file (append-only).", {
        "id": ("Import", "", "Import number"),
        "file_name": ("File", "", "Name of the imported file"),
        "kind": ("Kind", "", "What the file held (sgc_log, run_workbook, ...)"),
        "imported_at": ("Imported at", "UTC", "Time of the import"),
        "row_counts": ("Rows", "", "Records per kind in the file (JSON)")}),
    "superseded": ("Superseded records", "Records an import --replace superseded, kept whole as JSON (append-only).", {
        "id": ("Number", "", "Number of the superseded record"),
        "entity": ("Kind", "", "mix, specimen, gmm, gmb or sample (a production sample)"),
        "entity_id": ("Id", "", "Id of the superseded record"),
        "replaced_by": ("Replaced by import", "", "Import that replaced it"),
        "snapshot": ("Old record", "", "The old record with its child rows (JSON)")}),
    "audit_log": ("Audit trail", "Who changed what: every import, replace, calibration, activation, deletion and "
                  "migration (append-only).", {
        "id": ("Number", "", "Number of the audit row"),
        "at": ("At", "UTC", "Time of the change"),
        "action": ("Action", "", "import, replace, calibrate, activate, delete, migrate, exclude or include"),
        "entity": ("Kind", "", "file, mix, specimen, gmm, gmb, calibration or store"),
        "entity_id": ("Id", "", "Id of what changed"),
        "mix_id": ("Mix", "", "The mix the changed record belongs to"),
        "file_sha256": ("File hash", "", "sha256 of the file that made the change"),
        "replaced": ("Replaced", "", "What the change replaced (JSON)"),
        "details": ("Details", "", "Anything else worth keeping (JSON)")}),
    "calibrations": ("Calibrations", "Stored calibration versions of the model (immutable; docs/calibration.md).", {
        "created_at": ("Created at", "UTC", "Time of the calibration"),
        "inputs_sha256": ("Inputs hash", "", "sha256 of the specimens and settings used"),
        "libraries": ("Libraries", "", "Versions of numpy, scipy, Python and SQLite (JSON)"),
        "settings": ("Settings", "", "Free parameters, curve form, fit range (JSON)"),
        "options": ("Model readings", "", "Model readings used (JSON)"),
        "tau_rp_curve": ("tau_rp(r50)", "", "Relation of tau_rp to r50: kind, coefficients, covariance, range (JSON)"),
        "phi0_relation": ("phi0 relation", "", "Relation used for phi0 of unmeasured mixes (JSON)"),
        "correlations": ("Correlations", "", "Correlations of the pooled parameters (JSON)"),
        "diagnostics": ("Diagnostics", "", "What the calibration found questionable (JSON)"),
        "summary": ("Summary", "", "Counts, overall RMSE, held-out skill (JSON)")}),
    "calibration_parameters": ("Calibration parameters", "Pooled parameters of each version, with uncertainty.", {
        "name": ("Parameter", "", "Parameter name (rp_a, rp_b, rp_tau: Eq. 7 of the paper)"),
        "value": ("Value", "see unit", "Fitted or fixed value"),
        "stderr": ("Standard error", "see unit", "NULL when not estimable"),
        "ci_low": ("95 % low", "see unit", "Lower end of the 95 % interval"),
        "ci_high": ("95 % high", "see unit", "Upper end of the 95 % interval"),
        "unit": ("Unit", "", "Unit of the value"),
        "status": ("Status", "", "fitted, fixed or at_bound")}),
    "calibration_specimens": ("Calibration specimens", "Each specimen a version used, and its own fit.", {
        "import_sha256": ("File hash", "", "sha256 of the file the specimen came from"),
        "n_points": ("Points", "", "Number of gyrations fitted"),
        "n_last": ("Last N", "gyrations", "Last gyration fitted"),
        "parameters": ("Parameters", "", "tau_rp [gyrations], phi0 [-], eta_scale [-] with uncertainties (JSON)"),
        "r2": ("R²", "-", "Coefficient of determination of the fit"),
        "bounds_hit": ("At bounds", "", "Parameters that ended at a bound (JSON)"),
        "used_in_curves": ("Used in the relations", "", "1 when the specimen entered tau_rp(r50) and phi0"),
        "notes": ("Notes", "", "Notes on the fit (JSON)")}),
    "active_calibration": ("Active calibration", "The version predictions and reports use.", {
        "slot": ("Slot", "", "Always 1"),
        "activated_at": ("Activated at", "UTC", "Time it was made active")}),
    "dem_runs": ("DEM runs", "Finished DEM runs of the gyratory scene (LAMMPS), stored whole; docs/dem.md.", {
        "id": ("Run", "", "Run id (--name)"),
        "created_at": ("Started at", "UTC", "When the run started"),
        "stored_at": ("Stored at", "UTC", "When the finished run was stored"),
        "source": ("Source", "", "'run', or the name of the imported run file"),
        "engine": ("Engine", "", "LAMMPS release and PyPI version"),
        "seed": ("Seed", "", "Random seed of the grain sizes and positions"),
        "ranks": ("MPI ranks", "", "Ranks the run used (same seed and ranks reproduce it)"),
        "grains": ("Grains", "", "Number of grains"),
        "gyrations": ("Gyrations", "gyrations", "Gyrations simulated"),
        "sessions": ("Sessions", "", "1, or more when resumed from restart files"),
        "wall_s": ("Wall time", "s", "Wall time of all sessions"),
        "settings": ("Settings", "", "Scene settings: pressure, angle, grain sizes, mould, friction, ... (JSON)"),
        "geometry": ("Geometry", "", "Derived sizes [m] and time step [s] (JSON)")}),
    "dem_phi": ("DEM phi(N)", "Volume fraction of a DEM run after each gyration (N = 0: prepared).", {
        "run_id": ("Run", "", "The DEM run"),
        "phi": ("phi", "-", "Grain volume over the mould volume between the plates"),
        "phi_core": ("phi core", "-", "Volume fraction 2.5 grain diameters away from every wall (NULL: no core)"),
        "height_mm": ("Height", "mm", "Sample height between the plates"),
        "escaped": ("Escaped", "grains", "Grains outside the mould (0 expected)"),
        "wall_s": ("Wall time", "s", "Wall time since the run started"),
        "cpu_s": ("CPU time", "s", "LAMMPS CPU time since the run started (one rank; NULL otherwise)")}),
}

CANNED_QUERIES = {
    "specimens_of_mix": {
        "title": "Specimens of a mix",
        "description": "Every specimen of one mix with its gravities and %Gmm at the first and final gyration and at Ndes.",
        "sql": "SELECT specimen_id, compacted_on, gmb, gmm, correction, n_final, pct_gmm_first, pct_gmm_ndes, "
               "pct_gmm_final FROM specimen_summary WHERE mix_id = :mix ORDER BY specimen_id",
    },
    "pct_gmm_at_ndes": {
        "title": "%Gmm at Ndes",
        "description": "%Gmm of each specimen at its mix's Ndes, and the mix mean (target 96.0 %Gmm, 4 % air voids, "
                       "AASHTO M 323). Leave mix empty for all mixes.",
        "sql": "SELECT mix_id, ndes, specimen_id, pct_gmm_ndes, round(100 - pct_gmm_ndes, 2) AS va_pct, "
               "round(avg(pct_gmm_ndes) OVER (PARTITION BY mix_id), 3) AS mix_mean_pct_gmm_ndes "
               "FROM specimen_summary WHERE ndes IS NOT NULL AND (:mix = '' OR mix_id = :mix) "
               "ORDER BY mix_id, specimen_id",
    },
    "curve_of_specimen": {
        "title": "Curve of a specimen",
        "description": "Height, Gmb_est, %Gmm and phi_mix at every gyration of one specimen.",
        "sql": "SELECT gyration, height_mm, gmb_est, pct_gmm, phi_mix FROM curves WHERE specimen_id = :specimen "
               "ORDER BY gyration",
    },
    "audit_trail": {
        "title": "Audit trail",
        "description": "Who changed what, oldest first; give a specimen or mix id, or leave it empty for the whole store.",
        "sql": "SELECT at, os_user, action, entity, entity_id, mix_id, command, file_sha256 FROM audit_log "
               "WHERE :target = '' OR entity_id = :target OR mix_id = :target ORDER BY id",
    },
}


def column_doc(table: str, column: str) -> tuple[str, str, str] | None:
    """(title, unit, description) of a column of a table or view, or None if undocumented."""
    own = TABLES.get(table, ("", "", {}))[2]
    return own.get(column) or COMMON_COLUMNS.get(column)


def describe(title: str, unit: str, text: str) -> str:
    """A column's Datasette description: 'Title [unit]: text'."""
    return f"{title} [{unit}]: {text}" if unit else f"{title}: {text}"


def metadata(database: str, columns_of: dict[str, list[str]]) -> dict:
    """Datasette metadata for a store named ``database`` whose tables and views have the given
    columns: titles, descriptions with units, and the canned queries."""
    tables = {}
    for name, columns in columns_of.items():
        title, text, _ = TABLES.get(name, (name, "", {}))
        docs = {c: column_doc(name, c) for c in columns}
        tables[name] = {"title": title, "description": text,
                        "columns": {c: describe(*d) for c, d in docs.items() if d is not None}}
    return {
        "title": "labtool store",
        "description": "SGC height logs, gravities and mix designs as imported; %Gmm and phi_mix per gyration in "
                       "the curves view (computed from the raw rows). Read-only.",
        "databases": {database: {"tables": tables, "queries": CANNED_QUERIES}},
    }


def store_columns(conn) -> dict[str, list[str]]:
    """Every table and view of the store with its column names (sqlite-utils introspection)."""
    from labtool.store.db import utils_db

    db = utils_db(conn)
    return {name: [c.name for c in db[name].columns] for name in db.table_names() + db.view_names()}


def datasette_app(path: Path, columns_of: dict[str, list[str]], *, allow_sql: bool = False):
    """A Datasette instance over the store file, read-only, with labtool's metadata. Tables,
    views and the canned queries only; queries of the visitor's own SQL only with
    ``allow_sql``."""
    try:
        from datasette.app import Datasette
    except ImportError as exc:  # the optional extra is not installed
        from labtool.errors import LabtoolError

        raise LabtoolError("labtool browse needs Datasette; expected it installed "
                           "(pip install 'labtool[browse]', or bash scripts/setup.sh)") from exc
    path = Path(path)
    return Datasette([str(path)], metadata=metadata(path.stem, columns_of),
                     settings={"allow_download": False, "default_page_size": 120, "default_allow_sql": allow_sql})


LOOPBACK_NAMES = ("localhost",)
SQLITE_HEAP_LIMIT_BYTES = 256 * 1024 * 1024
"""What SQLite may allocate in the browse server at most (``PRAGMA hard_heap_limit``, for the
whole process): a query asking for more (``randomblob(450000000)``) fails instead of taking
the machine's memory."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this computer only (127.0.0.0/8, ::1, localhost)."""
    import ipaddress

    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def exposure_warning(path: Path, host: str, port: int, allow_sql: bool) -> str | None:
    """The warning ``labtool browse`` prints for a host other than loopback (None for loopback)."""
    if is_loopback(host):
        return None
    sql = (" and anyone there can run their own SQL on it (--allow-sql)" if allow_sql else "")
    return (f"warning: --host {host} makes the store {path} reachable from other computers on port {port}, without "
            f"a password: every mix, specimen and gravity, the audit trail with user names and command lines, "
            f"and the canned queries{sql}; use --host 127.0.0.1 to keep it on this computer")


def limit_sqlite_memory(limit_bytes: int = SQLITE_HEAP_LIMIT_BYTES) -> None:
    """Bound what SQLite may allocate in this process (it can only be lowered afterwards)."""
    import sqlite3

    conn = sqlite3.connect(":memory:")
    try:
        conn.execute(f"PRAGMA hard_heap_limit = {int(limit_bytes)}").fetchone()
    finally:
        conn.close()


def serve(path: Path, columns_of: dict[str, list[str]], host: str = "127.0.0.1", port: int = DEFAULT_PORT,
          *, allow_sql: bool = False) -> None:
    """Serve the store with Datasette until interrupted (SQLite's memory bounded by
    :data:`SQLITE_HEAP_LIMIT_BYTES`)."""
    import asyncio

    import uvicorn

    limit_sqlite_memory()
    ds = datasette_app(path, columns_of, allow_sql=allow_sql)
    asyncio.run(ds.invoke_startup())
    uvicorn.run(ds.app(), host=host, port=port, log_level="warning")
