"""Stored calibration versions (schema 002): write once, read, list, activate.

Stored rows are immutable: triggers in schemas/002_calibrations.sql refuse UPDATE and DELETE
on every calibration table. The one active version is a pointer row in ``active_calibration``.
Writing a version and activating one are recorded in the audit trail (labtool.store.audit).
"""

from __future__ import annotations

import json
import sqlite3

from labtool.errors import NotFound
from labtool.store import audit
from labtool.store.db import transaction

from .result import Calibration, Diagnostic, Parameter, Relation, SpecimenFit

def _dumps(value) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=False)


def save_calibration(conn: sqlite3.Connection, cal: Calibration, *, activate: bool = True) -> int:
    """Store ``cal`` as the next version (and make it active). Returns the version number."""
    d = cal.to_json_dict()
    with transaction(conn):
        version = conn.execute("SELECT coalesce(max(version), 0) + 1 FROM calibrations").fetchone()[0]
        conn.execute(
            "INSERT INTO calibrations (version, created_at, inputs_sha256, tool_version, libraries, "
            "command, settings, options, tau_rp_curve, phi0_relation, correlations, diagnostics, summary) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (version, cal.created_at, cal.inputs_sha256, cal.tool_version, _dumps(d["libraries"]),
             cal.command, _dumps(d["settings"]), _dumps(d["options"]), _dumps(d["tau_rp_curve"]),
             _dumps(d["phi0_relation"]), _dumps(d["correlations"]), _dumps(d["diagnostics"]),
             _dumps(d["summary"])))
        for name, p in d["parameters"].items():
            conn.execute(
                "INSERT INTO calibration_parameters (version, name, value, stderr, ci_low, ci_high, unit, status) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (version, name, p["value"], p["stderr"], p["ci_low"], p["ci_high"], p["unit"], p["status"]))
        for s in d["specimens"]:
            conn.execute(
                "INSERT INTO calibration_specimens (version, specimen_id, mix_id, import_sha256, "
                "content_sha256, r50_mm, n_points, n_first, n_last, parameters, rmse_pct_gmm, r2, "
                "bounds_hit, used_in_curves, notes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (version, s["specimen"], s["mix"], s["import_sha256"], s["content_sha256"], s["r50_mm"],
                 s["n_points"], s["n_first"], s["n_last"],
                 _dumps({"parameters": s["parameters"], "phi0_source": s["phi0_source"]}), s["rmse_pct_gmm"],
                 s["r2"], _dumps(s["bounds_hit"]), int(s["used_in_curves"]), _dumps(s["notes"])))
        audit.record(conn, "calibrate", "calibration", str(version),
                     details={"inputs_sha256": cal.inputs_sha256, "specimens": len(d["specimens"]),
                              "rmse_pct_gmm": d["summary"].get("rmse_pct_gmm")})
        if activate:
            _set_active(conn, version)
    return version


def _set_active(conn: sqlite3.Connection, version: int) -> None:
    from datetime import datetime, timezone
    previous = active_version(conn)
    if previous == version:
        return  # already active: nothing changes, nothing to record
    audit.record(conn, "activate", "calibration", str(version),
                 replaced=None if previous is None else {"active_version": previous})
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    conn.execute("INSERT INTO active_calibration (slot, version, activated_at) VALUES (1, ?, ?) "
                 "ON CONFLICT (slot) DO UPDATE SET version = excluded.version, "
                 "activated_at = excluded.activated_at", (version, now))


def active_version(conn: sqlite3.Connection) -> int | None:
    """The number of the active calibration version.

    Parameters
    ----------
    conn : sqlite3.Connection

    Returns
    -------
    int or None
        None when no version is active (predictions then use the model's defaults).
    """
    row = conn.execute("SELECT version FROM active_calibration WHERE slot = 1").fetchone()
    return None if row is None else int(row[0])


def calibration_versions(conn: sqlite3.Connection) -> list[int]:
    """The numbers of the stored calibration versions, oldest first.

    Parameters
    ----------
    conn : sqlite3.Connection

    Returns
    -------
    list of int
    """
    return [int(r[0]) for r in conn.execute("SELECT version FROM calibrations ORDER BY version")]


def activate(conn: sqlite3.Connection, version: int) -> None:
    """Make ``version`` the active calibration (the stored version itself is not touched)."""
    _require(conn, version)
    with transaction(conn):
        _set_active(conn, version)


def _require(conn: sqlite3.Connection, version: int) -> None:
    if conn.execute("SELECT 1 FROM calibrations WHERE version = ?", (version,)).fetchone() is None:
        known = ", ".join(f"v{v}" for v in calibration_versions(conn)) or "none yet (run 'labtool calibrate')"
        raise NotFound(f"calibration version {version} is not in the store; stored versions: {known}")


def load_calibration(conn: sqlite3.Connection, version: int) -> Calibration:
    """A stored version as a :class:`Calibration` (LabtoolError if it does not exist)."""
    _require(conn, version)
    row = conn.execute("SELECT * FROM calibrations WHERE version = ?", (version,)).fetchone()
    params = {r["name"]: Parameter(name=r["name"], value=r["value"], stderr=r["stderr"],
                                   ci_low=r["ci_low"], ci_high=r["ci_high"], unit=r["unit"],
                                   status=r["status"])
              for r in conn.execute("SELECT * FROM calibration_parameters WHERE version = ?", (version,))}
    order = ("eta_scale", "rp_a", "rp_b", "rp_tau")
    params = {k: params[k] for k in sorted(params, key=lambda k: (order.index(k) if k in order else 99, k))}
    specimens = []
    for r in conn.execute("SELECT * FROM calibration_specimens WHERE version = ? ORDER BY specimen_id", (version,)):
        stored = json.loads(r["parameters"])
        sp = {k: Parameter.from_json_dict(k, v) for k, v in stored["parameters"].items()}
        specimens.append(SpecimenFit(
            specimen_id=r["specimen_id"], mix_id=r["mix_id"], import_sha256=r["import_sha256"],
            content_sha256=r["content_sha256"], r50_mm=r["r50_mm"], n_points=r["n_points"],
            n_first=r["n_first"], n_last=r["n_last"], parameters=sp,
            phi0_source=stored["phi0_source"], rmse_pct_gmm=r["rmse_pct_gmm"], r2=r["r2"],
            bounds_hit=tuple(json.loads(r["bounds_hit"])), used_in_curves=bool(r["used_in_curves"]),
            notes=tuple(json.loads(r["notes"]))))
    return Calibration(
        version=version, created_at=row["created_at"], inputs_sha256=row["inputs_sha256"],
        settings=json.loads(row["settings"]), options=json.loads(row["options"]), parameters=params,
        correlations=json.loads(row["correlations"]),
        tau_rp_curve=Relation.from_json_dict(json.loads(row["tau_rp_curve"])),
        phi0_relation=Relation.from_json_dict(json.loads(row["phi0_relation"])),
        specimens=tuple(specimens),
        diagnostics=tuple(Diagnostic(**d) for d in json.loads(row["diagnostics"])),
        libraries=json.loads(row["libraries"]), summary=json.loads(row["summary"]),
        tool_version=row["tool_version"], command=row["command"],
        active=active_version(conn) == version)


def active_calibration(conn: sqlite3.Connection) -> Calibration | None:
    """The active calibration, or None when the store has none (predictions use the model
    defaults then)."""
    version = active_version(conn)
    return None if version is None else load_calibration(conn, version)


def find_identical(conn: sqlite3.Connection, inputs_sha256: str) -> int | None:
    """The latest stored version made from exactly these inputs and settings, if any."""
    row = conn.execute("SELECT max(version) FROM calibrations WHERE inputs_sha256 = ?",
                       (inputs_sha256,)).fetchone()
    return None if row[0] is None else int(row[0])


def list_calibrations(conn: sqlite3.Connection) -> list[dict]:
    """One summary dict per stored version, oldest first."""
    active = active_version(conn)
    out = []
    for r in conn.execute("SELECT version, created_at, inputs_sha256, settings, summary, diagnostics "
                          "FROM calibrations ORDER BY version"):
        summary = json.loads(r["summary"])
        out.append({"version": r["version"], "active": r["version"] == active,
                    "created_at": r["created_at"], "inputs_sha256": r["inputs_sha256"],
                    "settings": json.loads(r["settings"]), "summary": summary,
                    "n_diagnostics": len(json.loads(r["diagnostics"]))})
    return out
