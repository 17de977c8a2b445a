"""Writing parsed files into the store: one transaction per command, all or nothing.

Rules (README, docs/store.md):
- A file whose sha256 is already in the store is a no-op, reported as such.
- A record (mix, specimen, Gmm sample, Gmb result) whose content equals the stored one is
  left alone; a different content for an existing id is refused unless ``replace``, and a
  replace first copies the old record with its child rows into ``superseded``.
- Cross-references are checked before anything is written: a specimen's mix must be in the
  store or in the same command; a Gmb's specimen likewise.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from labtool import __version__
from labtool.errors import ImportFailed, Problem
from labtool.importers import limits, read_file
from labtool.importers.guards import check_records, incomplete_warnings, lookalike_warnings
from labtool.importers.tables import size_problem
from labtool.importers.parsed import OPTIONAL_GMB_FIELDS, ParsedFile, Where, content_hash
from labtool.records import DEFAULT_BINDER_VISCOSITY_PA_S, incomplete_sentence
from labtool.store import audit
from labtool.records import natural_sorted
from labtool.store.db import begin_immediate, connect, rollback_quietly, store_errors, utils_db


@dataclass
class FileOutcome:
    file: str
    kind: str
    sha256: str
    status: str  # 'imported', 'already imported', 'unchanged', 'would import'
    import_id: int | None = None
    added: dict = field(default_factory=dict)
    replaced: dict = field(default_factory=dict)
    unchanged: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    mixes: list[str] = field(default_factory=list)
    """Mixes this file touches (its own, its specimens', its gravities')."""
    replicate: list[str] = field(default_factory=list)
    """Replicate ranges beyond d2s that this file's records caused (given once, by this import)."""

    def to_json(self) -> dict:
        return self.__dict__.copy()


def read_files(paths: list[Path], date_format: str | None = None) -> list[ParsedFile]:
    """Read and check every file; raises ImportFailed listing every problem of every file.
    ``date_format`` says how the files write dates (``import --date-format``)."""
    parsed = [read_file(Path(p), date_format=date_format) for p in paths]  # each checks its size before reading anything
    for f in parsed:
        f.problems += check_records(f)  # id rules and ranges, whatever reader made the records
        f.warnings += incomplete_warnings(f)
    problems = [p for f in parsed for p in f.problems]
    if problems:
        raise ImportFailed(problems)
    return parsed


def import_files(conn: sqlite3.Connection, paths: list[Path], *, replace: bool = False,
                 dry_run: bool = False, command: str | None = None, parsed: list[ParsedFile] | None = None,
                 gmm_d2s: float = limits.GMM_D2S, gmb_d2s: float = limits.GMB_D2S,
                 date_format: str | None = None) -> list[FileOutcome]:
    """Read, check and store ``paths`` in one transaction (``parsed``: the files already read,
    one per path). Raises ImportFailed listing every problem of every file, having written nothing.

    Every file, record added and record replaced gets an audit row (``labtool.store.audit``)
    in the same transaction. Files are parsed before the write transaction starts, so the
    store is locked only for the short time the rows take to write. Replicate ranges beyond
    the d2s limits that this import causes (and only those) are in ``FileOutcome.replicate``
    of the last file touching the mix."""
    # with --replace a file imported before is read again: putting back an older version undoes a replace
    known = {} if replace else _already_imported(conn, [Path(p) for p in paths])
    if parsed is None:
        parsed = read_files([p for p in paths if str(p) not in known], date_format)
    else:
        parsed = [f for f, p in zip(parsed, paths) if str(p) not in known]
    command = command or audit.current_command()
    lookalike_warnings(parsed, {"mix": [r[0] for r in conn.execute("SELECT id FROM mixes")],
                                "specimen": [r[0] for r in conn.execute("SELECT id FROM specimens")]})
    begin_immediate(conn)
    try:
        with store_errors(conn, "cannot write the import"):
            _check_references(conn, parsed)
            mixes = _touched_mixes(conn, parsed)
            before = set(replicate_warnings(conn, mixes, gmm_d2s, gmb_d2s))
            stored = iter(_store_files(conn, parsed, replace=replace, command=command))
            outcomes = [known[str(p)] if str(p) in known else next(stored) for p in paths]
            _check_gmb_below_gmm(conn, parsed)
            for flag_mix, flag in replicate_flags(conn, mixes, gmm_d2s, gmb_d2s):
                if flag not in before:
                    owner = ([o for o in outcomes if flag_mix in o.mixes and (o.added or o.replaced)]
                             or [o for o in outcomes if flag_mix in o.mixes] or outcomes)
                    owner[-1].replicate.append(flag)
            if dry_run:
                conn.execute("ROLLBACK")
                for o in outcomes:
                    if o.status == "imported":
                        o.status, o.import_id = "would import", None
            else:
                conn.execute("COMMIT")
    except BaseException:
        rollback_quietly(conn)
        raise
    return outcomes


def import_checked(open_store, store_exists: bool, paths: list[Path], *, dry_run: bool = False, **options) -> list[FileOutcome]:
    """``import_files`` that leaves no trace when it fails: the files are read and checked
    first, and a store that does not exist yet is tried in memory before it is created (a
    ``dry_run`` never creates it). ``open_store()`` returns the connection to write to."""
    if store_exists:
        return import_files(open_store(), paths, dry_run=dry_run, **options)
    parsed = read_files(paths, options.get("date_format"))
    trial = connect(":memory:")
    try:
        outcomes = import_files(trial, paths, parsed=parsed, dry_run=True, **options)
    finally:
        trial.close()
    if dry_run:
        return outcomes
    return import_files(open_store(), paths, parsed=parsed, **options)


def _touched_mixes(conn: sqlite3.Connection, parsed: list[ParsedFile]) -> list[str]:
    mixes = {m.id for f in parsed for m in f.mixes} | {s.mix_id for f in parsed for s in f.specimens}
    mixes |= {g.mix_id for f in parsed for g in f.gmm} | {g.mix_id for f in parsed for g in f.gmb if g.mix_id}
    mixes |= {p.mix_id for f in parsed for p in f.samples}
    for f in parsed:
        for g in f.gmb:
            mixes |= {r[0] for r in conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (g.specimen_id,))}
    return natural_sorted(mixes)


def _already_imported(conn: sqlite3.Connection, paths: list[Path]) -> dict[str, FileOutcome]:
    """Files whose sha256 the store already holds, by path: they are reported and not parsed
    (re-importing a folder of unchanged logs costs a hash per file). The check inside the
    write transaction still catches a file that another process imports meanwhile."""
    out: dict[str, FileOutcome] = {}
    for path in paths:
        if size_problem(path, str(path)) is not None:
            continue  # read_file reports it
        try:
            with open(path, "rb") as fh:
                sha = hashlib.file_digest(fh, "sha256").hexdigest()
        except OSError:
            continue
        earlier = conn.execute("SELECT id, kind, imported_at FROM imports WHERE sha256 = ? ORDER BY id LIMIT 1",
                               (sha,)).fetchone()
        if earlier is not None:
            out[str(path)] = FileOutcome(str(path), earlier["kind"], sha,
                                         f"already imported (#{earlier['id']}, {earlier['imported_at']})",
                                         import_id=earlier["id"])
    return out


def _check_references(conn: sqlite3.Connection, parsed: list[ParsedFile]) -> None:
    mixes = {m.id for f in parsed for m in f.mixes} | {r[0] for r in conn.execute("SELECT id FROM mixes")}
    specimens = {s.id: s.mix_id for f in parsed for s in f.specimens}
    logs = {s.id: s.metadata for f in parsed for s in f.specimens}
    stored = dict(conn.execute("SELECT id, mix_id FROM specimens").fetchall())
    problems = []
    for f in parsed:
        for s in f.specimens:
            if s.mix_id not in mixes:
                w = s.mix_where or s.where
                problems.append(Problem(w.file, f"specimen {s.id}: mix '{s.mix_id}' is not in the store or in this import; expected its mix design imported first or in the same command", w.sheet, w.row, w.column))
        for g in f.gmm:
            if g.mix_id not in mixes:
                w = g.where
                problems.append(Problem(w.file, f"Gmm for mix '{g.mix_id}': the mix is not in the store or in this import; expected its mix design first", w.sheet, w.row, w.column))
        for p in f.samples:
            if p.mix_id not in mixes:
                w = p.where
                problems.append(Problem(w.file, f"production sample '{p.sample}' of mix '{p.mix_id}': the mix is not in "
                                        "the store or in this import; expected its mix design first", w.sheet, w.row, w.column))
        for b in f.gmb:
            mix_of = specimens.get(b.specimen_id, stored.get(b.specimen_id))
            w = b.where
            if mix_of is None:
                problems.append(Problem(w.file, f"Gmb for specimen '{b.specimen_id}': the specimen is not in the store or in this import; expected its height log first or in the same command", w.sheet, w.row, w.column))
            elif b.mix_id is not None and b.mix_id != mix_of:
                problems.append(Problem(w.file, f"Gmb row says specimen '{b.specimen_id}' is of mix '{b.mix_id}', but the specimen is of mix '{mix_of}'", w.sheet, w.row, w.column))
            elif b.lot is not None or b.sublot is not None:
                problems += _lot_disagrees(conn, b, logs)
    if problems:
        raise ImportFailed(problems)


def _lot_disagrees(conn: sqlite3.Connection, g, logs: dict) -> list[Problem]:
    """A bench sheet's Lot/Sublot for a specimen whose log names another one: one of them is
    wrong, and the lot decides the specimen's percent within limits (docs/qc.md)."""
    from labtool.importers.vocabulary import lot_of

    if g.specimen_id in logs:
        metadata = logs[g.specimen_id]
    else:
        row = conn.execute("SELECT metadata FROM specimens WHERE id = ?", (g.specimen_id,)).fetchone()
        metadata = row[0] if row is not None else "{}"
    out = []
    w = g.where
    for what, given, logged in zip(("lot", "sublot"), (g.lot, g.sublot), lot_of(metadata)):
        if given is not None and logged is not None and given != logged:
            out.append(Problem(w.file, f"Gmb row of specimen '{g.specimen_id}' says {what} '{given}', but its log says "
                               f"{what} '{logged}'; expected the same {what} in both (or leave it out of one)",
                               w.sheet, w.row, w.column))
    return out


def _check_gmb_below_gmm(conn: sqlite3.Connection, parsed: list[ParsedFile]) -> None:
    """Air voids must stay positive: every Gmb of a mix the import touches below the mix's
    Gmm (the mean of its Rice results) as they are once the import is written. Run inside the
    write transaction; raising rolls it back."""
    gmb_at = {g.specimen_id: g.where for f in parsed for g in f.gmb}
    gmm_at: dict[str, Where] = {}
    for f in parsed:
        for g in f.gmm:
            gmm_at.setdefault(g.mix_id, g.where)
    mixes = set(gmm_at)
    for specimen_id in gmb_at:
        row = conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (specimen_id,)).fetchone()
        if row is not None:
            mixes.add(row[0])
    problems = []
    for mix_id in natural_sorted(mixes):
        gmm = conn.execute("SELECT avg(gmm) FROM gmm_results WHERE mix_id = ?", (mix_id,)).fetchone()[0]
        if gmm is None:
            continue
        for specimen_id, gmb in conn.execute(
                """SELECT s.id, b.gmb FROM specimens s JOIN gmb_results b ON b.specimen_id = s.id
                   WHERE s.mix_id = ? AND b.gmb >= ? ORDER BY s.id""", (mix_id, gmm)):
            w = gmb_at.get(specimen_id) or gmm_at.get(mix_id)
            if w is None:
                continue
            problems.append(Problem(w.file, f"Gmb {gmb:.3f} of specimen '{specimen_id}' is not below Gmm {gmm:.3f} of mix "
                                    f"'{mix_id}' (the mean of its Rice results); expected Gmb < Gmm (air voids > 0)",
                                    w.sheet, w.row, w.column))
    if problems:
        raise ImportFailed(problems)


def _store_files(conn: sqlite3.Connection, files: list[ParsedFile], *, replace: bool, command: str) -> list[FileOutcome]:
    """Write every new file's records, all mixes first, then specimens, then gravities, so
    that a file may refer to a mix or specimen that a later file of the same command holds."""
    outcomes: list[FileOutcome] = []
    pending: list[tuple[ParsedFile, FileOutcome]] = []
    db = utils_db(conn)  # inserts and upserts from dicts, inside this command's transaction
    mix_in_command = {s.id: s.mix_id for other in files for s in other.specimens}
    """specimen id -> its mix, for the specimens of this command (one lookup per Gmb, not a
    scan of every file: thousands of logs with a Gmb each made that quadratic)."""
    for f in files:
        touched = {m.id for m in f.mixes} | {s.mix_id for s in f.specimens} | {g.mix_id for g in f.gmm}
        touched |= {p.mix_id for p in f.samples}
        touched |= {r[0] for g in f.gmb for r in conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (g.specimen_id,))}
        touched |= {mix_in_command[g.specimen_id] for g in f.gmb if g.specimen_id in mix_in_command}
        outcome = FileOutcome(f.file, f.kind, f.sha256, "imported", warnings=[str(w) for w in f.warnings],
                              mixes=natural_sorted(touched))
        outcomes.append(outcome)
        earlier = conn.execute("SELECT id, imported_at FROM imports WHERE sha256 = ? ORDER BY id LIMIT 1", (f.sha256,)).fetchone()
        if earlier is not None and (not replace or not _differs_from_store(conn, f)):
            outcome.import_id = earlier["id"]
            outcome.status = f"already imported (#{earlier['id']}, {earlier['imported_at']})"
            continue
        outcome.import_id = db["imports"].insert({
            "file_name": Path(f.file).name, "sha256": f.sha256, "kind": f.kind,
            "imported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"), "tool_version": __version__,
            "os_user": audit.os_user(), "command": command, "row_counts": json.dumps(f.row_counts())}).last_rowid
        pending.append((f, outcome))

    conflicts: list[Problem] = []
    events: dict[int | None, list[tuple]] = {}
    """Audit rows per import id, written once it is known which files changed anything."""

    written: dict[tuple[str, str], Where] = {}
    """(entity, key) -> where of the record this command wrote, to tell two files of one command apart."""

    def upsert(f: ParsedFile, outcome: FileOutcome, entity: str, key: str, table: str, where_sql: str,
               where_args: tuple, content: dict, insert, where, numbered: bool = False) -> None:
        sha = content_hash(content)
        row = conn.execute(f"SELECT * FROM {table} WHERE {where_sql}", where_args).fetchone()
        if row is None:
            insert(sha)
            written[(entity, key)] = where
            events.setdefault(outcome.import_id, []).append(("import", entity, key, None))
            outcome.added[entity] = outcome.added.get(entity, 0) + 1
            return
        old_sha = row["content_sha256"] if "content_sha256" in row.keys() else content_hash(_stored_content(conn, entity, row))
        if old_sha == sha:
            outcome.unchanged[entity] = outcome.unchanged.get(entity, 0) + 1
            return
        earlier = written.get((entity, key))
        if earlier is not None:
            # two files of this command disagree: neither is "the newer one", --replace or not
            at = ":".join(str(x) for x in (earlier.file, earlier.sheet, earlier.row) if x is not None)
            conflicts.append(Problem(f.file, f"{entity} '{key}' is also in {at} of this import, with different values; "
                                     "expected each id in one file of a command (import the newer file by itself, with --replace)",
                                     where.sheet, where.row, where.column))
            return
        if numbered:
            # the file gave no Sample id: replacing the stored sample of that number would
            # silently change a Rice result the user did not name
            conflicts.append(Problem(f.file, f"Gmm row has no Sample id, so it was numbered '{where_args[1]}', and mix "
                                     f"'{where_args[0]}' already has a Gmm sample '{where_args[1]}' with another value; "
                                     "expected a Sample id: a new one to add this result, or the stored one with --replace to correct it",
                                     where.sheet, where.row, where.column))
            return
        if not replace:
            changes = describe_changes(_stored_content(conn, entity, row), content)
            conflicts.append(Problem(f.file, f"{entity} '{key}' is already in the store with different values ({changes}); "
                                     "expected new ids, or --replace to supersede the stored record (it stays retrievable)",
                                     where.sheet, where.row, where.column))
            return
        snapshot = _snapshot(conn, entity, row)
        superseded_id = db["superseded"].insert({"entity": entity, "entity_id": key, "replaced_by": outcome.import_id,
                                                 "snapshot": json.dumps(snapshot, default=str)}).last_rowid
        _drop_child_rows(conn, entity, row)
        insert(sha)
        written[(entity, key)] = where
        events.setdefault(outcome.import_id, []).append(
            ("replace", entity, key, {"superseded_id": superseded_id, "import_id": row["import_id"], "content_sha256": old_sha}))
        outcome.replaced[entity] = outcome.replaced.get(entity, 0) + 1

    for f, o in pending:
        for m in f.mixes:
            upsert(f, o, "mix", m.id, "mixes", "id = ?", (m.id,), m.content(),
                   lambda sha, m=m, o=o: _insert_mix(db, m, o.import_id, sha), m.where)
    for f, o in pending:
        for s in f.specimens:
            upsert(f, o, "specimen", s.id, "specimens", "id = ?", (s.id,), s.content(),
                   lambda sha, s=s, o=o: _insert_specimen(db, s, o.import_id, sha), s.where)
    for f, o in pending:
        for g in f.gmm:
            upsert(f, o, "gmm", f"{g.mix_id} / {g.sample}", "gmm_results", "mix_id = ? AND sample = ?",
                   (g.mix_id, g.sample), g.content(), lambda sha, g=g, o=o: _insert_gmm(db, g, o.import_id), g.where,
                   g.sample_numbered)
        for b in f.gmb:
            upsert(f, o, "gmb", b.specimen_id, "gmb_results", "specimen_id = ?", (b.specimen_id,), b.content(),
                   lambda sha, b=b, o=o: _insert_gmb(db, b, o.import_id), b.where)
        for p in f.samples:
            upsert(f, o, "sample", f"{p.mix_id} / {p.sample}", "production_samples", "mix_id = ? AND sample = ?",
                   (p.mix_id, p.sample), p.content(), lambda sha, p=p, o=o: _insert_sample(db, p, o.import_id, sha),
                   p.where)
    if conflicts:
        raise ImportFailed(conflicts)
    _kept_gmb_warnings(conn, files, pending, events)
    _door_warnings(conn, pending)
    for f, o in pending:
        if not o.added and not o.replaced:
            o.status = "unchanged"  # the imports row records the file; the records did not change
            continue
        audit.record(conn, "import", "file", Path(f.file).name, file_sha256=f.sha256, import_id=o.import_id,
                     command=command, details={"kind": f.kind, "path": f.file, "added": o.added, "replaced": o.replaced})
        flagged = {sp.id: short for sp in f.specimens
                   if (short := incomplete_sentence(max((g.n for g in sp.gyrations), default=None), sp.gyration_target))}
        for action, entity, key, replaced in events.get(o.import_id, []):
            flag = flagged.get(key) if entity == "specimen" else None
            audit.record(conn, action, entity, key, file_sha256=f.sha256, import_id=o.import_id, command=command,
                         replaced=replaced, details={"flag": flag} if flag else None)
    return outcomes


def _differs_from_store(conn: sqlite3.Connection, f: ParsedFile) -> bool:
    """Whether any record of ``f`` differs from (or is missing in) the store: a file imported
    before and imported again with --replace changes something only then."""
    for entity, table, where_sql, records in (
            ("mix", "mixes", "id = ?", [((m.id,), m.content()) for m in f.mixes]),
            ("specimen", "specimens", "id = ?", [((s.id,), s.content()) for s in f.specimens]),
            ("gmm", "gmm_results", "mix_id = ? AND sample = ?", [((g.mix_id, g.sample), g.content()) for g in f.gmm]),
            ("gmb", "gmb_results", "specimen_id = ?", [((g.specimen_id,), g.content()) for g in f.gmb]),
            ("sample", "production_samples", "mix_id = ? AND sample = ?",
             [((p.mix_id, p.sample), p.content()) for p in f.samples])):
        for args, content in records:
            row = conn.execute(f"SELECT * FROM {table} WHERE {where_sql}", args).fetchone()
            if row is None:
                return True
            old = row["content_sha256"] if "content_sha256" in row.keys() else content_hash(_stored_content(conn, entity, row))
            if old != content_hash(content):
                return True
    return False


def _door_warnings(conn, pending) -> None:
    """What a wrong number at the door shows, said at import (docs/import-formats.md):
    a specimen whose correction factor C = Gmb measured/Gmb estimated is outside
    ``limits.CORRECTION_FACTOR_RANGE``, and a mix whose specimens have no Gmm (no Rice result
    stored or in this import), with what will not be computed."""
    from labtool.store.queries import load_curve

    lo, hi = limits.CORRECTION_FACTOR_RANGE
    no_gmm: dict[str, tuple[FileOutcome, list[str]]] = {}
    for f, o in pending:
        for s in f.specimens:
            if s.curve_kind != "heights":
                continue
            c = load_curve(conn, s.id)
            if c.correction is not None and c.gmb is not None and not lo <= c.correction <= hi:
                o.warnings.append(str(s.where.problem(
                    f"specimen {s.id}: correction factor C = Gmb measured/Gmb estimated = {c.gmb:.3f}/{c.gmb / c.correction:.3f} "
                    f"= {c.correction:.3f} is outside {lo:g}–{hi:g}; expected C near 1: check the mass, diameter, final "
                    "height and Gmb of this specimen")))
            if c.gmm is None:
                no_gmm.setdefault(s.mix_id, (o, []))[1].append(s.id)
    for mix_id, (o, ids) in no_gmm.items():
        o.warnings.append(f"{o.file}: mix {mix_id} has no Gmm (no Rice result in the store or this import): %Gmm, air voids "
                          f"and VFA of its specimen{'s' if len(ids) > 1 else ''} {', '.join(natural_sorted(ids))} will not be "
                          "computed (Gmb at Ndes and VMA still are, from a measured Gmb); import a Rice result for the mix")


def _kept_gmb_warnings(conn, files: list[ParsedFile], pending, events: dict) -> None:
    """A specimen replaced by a log without a Gmb keeps its stored Gmb: say so."""
    given = {g.specimen_id for f in files for g in f.gmb}
    for f, o in pending:
        for action, entity, key, _ in events.get(o.import_id, []):
            if action != "replace" or entity != "specimen" or key in given:
                continue
            row = conn.execute("SELECT gmb, import_id FROM gmb_results WHERE specimen_id = ?", (key,)).fetchone()
            if row is not None:
                o.warnings.append(f"{f.file}: specimen {key} replaced by a log without a Gmb: its stored Gmb "
                                  f"{row['gmb']:.3f} (import #{row['import_id']}) is kept for the new log; import its "
                                  "gravities with --replace if it changed")


def _insert_mix(db, m, import_id, sha) -> None:
    """Write a mix and its gradation (an existing mix row is updated in place: its children
    were dropped and its old content kept in ``superseded`` by the caller)."""
    defaulted = m.binder_viscosity_pa_s is None
    db["mixes"].upsert({
        "id": m.id, "import_id": import_id, "content_sha256": sha, "nmas_mm": m.nmas_mm, "pb_pct": m.pb_pct,
        "gb": m.gb, "gsb": m.gsb, "gse": m.gse, "binder_grade": m.binder_grade,
        "binder_viscosity_pa_s": DEFAULT_BINDER_VISCOSITY_PA_S if defaulted else m.binder_viscosity_pa_s,
        "binder_viscosity_defaulted": int(defaulted), "traffic_mesal": m.traffic_mesal, "ndes": m.ndes,
        "r50_override_mm": m.r50_override_mm, "notes": m.notes, "extra": json.dumps(m.extra, default=str),
        "design_id": m.design_id}, pk="id")
    db["gradations"].insert_all({"mix_id": m.id, "sieve_mm": size, "pct_passing": p} for size, p in m.sieves)


def _insert_specimen(db, s, import_id, sha) -> None:
    """Write a specimen and its gyration rows (upsert, as for mixes)."""
    db["specimens"].upsert({
        "id": s.id, "mix_id": s.mix_id, "import_id": import_id, "content_sha256": sha, "curve_kind": s.curve_kind,
        "mass_g": s.mass_g, "diameter_mm": s.diameter_mm, "pressure_kpa": s.pressure_kpa, "angle_deg": s.angle_deg,
        "compacted_on": s.compacted_on, "gyration_target": s.gyration_target,
        "extra_columns": json.dumps(s.extra_columns), "metadata": json.dumps(s.metadata),
        "compaction_temp_c": s.compaction_temp_c, "compactor_id": s.compactor_id, "operator": s.operator}, pk="id")
    db["gyrations"].insert_all({"specimen_id": s.id, "n": g.n, "height_mm": g.height_mm,
                                "pct_gmm_reported": g.pct_gmm_reported,
                                "extra": json.dumps(g.extra) if g.extra else None} for g in s.gyrations)


def _insert_sample(db, p, import_id, sha) -> None:
    """Write a production sample and its gradation (upsert, as for mixes)."""
    db["production_samples"].upsert({"import_id": import_id, "content_sha256": sha,
                                     **{k: getattr(p, k) for k in _SAMPLE_FIELDS}}, pk=("mix_id", "sample"))
    db["production_sieves"].insert_all({"mix_id": p.mix_id, "sample": p.sample, "sieve_mm": size, "pct_passing": pct}
                                       for size, pct in p.sieves)


def _insert_gmm(db, g, import_id) -> None:
    db["gmm_results"].upsert({"import_id": import_id, **{k: getattr(g, k) for k in _GMM_FIELDS}}, pk=("mix_id", "sample"))


def _insert_gmb(db, g, import_id) -> None:
    db["gmb_results"].upsert({"import_id": import_id, **{k: getattr(g, k) for k in _GMB_FIELDS}}, pk="specimen_id")


_GMM_FIELDS = ("mix_id", "sample", "method", "gmm", "mass_dry_g", "mass_in_water_g", "mass_flask_water_g", "mass_flask_sample_water_g")
_SAMPLE_FIELDS = ("mix_id", "sample", "sampled_on", "lot", "sublot", "binder_measured_pct", "calibration_factor_pct")
_GMB_FIELDS = ("specimen_id", "method", "gmb", "mass_dry_g", "mass_ssd_g", "mass_in_water_g", "absorption_pct",
               "lot", "sublot")


def _stored_content(conn: sqlite3.Connection, entity: str, row: sqlite3.Row) -> dict:
    """The content dict of a stored record, shaped like the parsed record's content()."""
    from labtool.store.maintenance import mix_content, specimen_content

    if entity == "mix":
        return mix_content(conn, row)
    if entity == "specimen":
        return specimen_content(conn, row)
    if entity == "sample":
        return {**{k: row[k] for k in _SAMPLE_FIELDS}, "sieves": [list(r) for r in conn.execute(
            "SELECT sieve_mm, pct_passing FROM production_sieves WHERE mix_id = ? AND sample = ? ORDER BY sieve_mm DESC",
            (row["mix_id"], row["sample"]))]}
    if entity == "gmm":
        return {k: row[k] for k in _GMM_FIELDS}
    return {k: row[k] for k in _GMB_FIELDS if k in row.keys() and (k not in OPTIONAL_GMB_FIELDS or row[k] is not None)}


MAX_CHANGES_SHOWN = 4


def describe_changes(old: dict, new: dict) -> str:
    """What differs between a stored record and the file's, field by field: 'mass_g 4858.3 ->
    4860.1; gyration 5 height_mm 113.6 -> 113.5' (gyrations by N, sieves by size)."""
    changes: list[str] = []
    for key in list(new) + [k for k in old if k not in new]:
        a, b = old.get(key), new.get(key)
        if _same(a, b):
            continue
        if key == "gyrations":
            changes += _row_changes("gyration", {g["n"]: g for g in a or []}, {g["n"]: g for g in b or []})
        elif key == "sieves":
            changes += _row_changes("sieve", {s[0]: {"pct_passing": s[1]} for s in a or []},
                                    {s[0]: {"pct_passing": s[1]} for s in b or []}, " mm")
        else:
            changes.append(f"{key} {_show(a)} -> {_show(b)}")
    shown = changes[:MAX_CHANGES_SHOWN]
    if len(changes) > len(shown):
        shown.append(f"and {len(changes) - len(shown)} more changes")
    return "; ".join(shown) or "stored differently"


def _row_changes(label: str, old: dict, new: dict, unit: str = "") -> list[str]:
    out = []
    for k in sorted(old.keys() | new.keys()):
        if k not in old:
            out.append(f"{label} {k:g}{unit} added")
        elif k not in new:
            out.append(f"{label} {k:g}{unit} removed")
        else:
            out += [f"{label} {k:g}{unit} {f} {_show(old[k].get(f))} -> {_show(v)}"
                    for f, v in new[k].items() if f != "n" and not _same(old[k].get(f), v)]
    return out


def _same(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _show(x) -> str:
    if x is None:
        return "empty"
    if isinstance(x, float):
        return f"{x:g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.6g}"
    return str(x)


def _snapshot(conn, entity: str, row: sqlite3.Row) -> dict:
    snap: dict[str, object] = {"row": dict(row)}
    if entity == "mix":
        snap["gradations"] = [dict(r) for r in conn.execute("SELECT * FROM gradations WHERE mix_id = ?", (row["id"],))]
    elif entity == "specimen":
        snap["gyrations"] = [dict(r) for r in conn.execute("SELECT * FROM gyrations WHERE specimen_id = ? ORDER BY n", (row["id"],))]
    elif entity == "sample":
        snap["sieves"] = [dict(r) for r in conn.execute(
            "SELECT * FROM production_sieves WHERE mix_id = ? AND sample = ? ORDER BY sieve_mm DESC", (row["mix_id"], row["sample"]))]
    return snap


def _drop_child_rows(conn, entity: str, row: sqlite3.Row) -> None:
    """Remove what the replacing record rewrites. Every record is updated in place (mixes
    and specimens have gravities and specimens referring to them; no record is ever
    DELETEd, which the audit trail would count as a deletion), so only the child rows
    (gradation, gyrations) go; the snapshot in ``superseded`` holds them."""
    if entity == "mix":
        conn.execute("DELETE FROM gradations WHERE mix_id = ?", (row["id"],))
    elif entity == "specimen":
        conn.execute("DELETE FROM gyrations WHERE specimen_id = ?", (row["id"],))
    elif entity == "sample":
        conn.execute("DELETE FROM production_sieves WHERE mix_id = ? AND sample = ?", (row["mix_id"], row["sample"]))


def replicate_warnings(conn: sqlite3.Connection, mix_ids: list[str], gmm_d2s: float, gmb_d2s: float) -> list[str]:
    """Replicate ranges above the d2s limits: Rice results of a mix, and Gmb of its specimens
    compacted to the same gyration count."""
    return [flag for _, flag in replicate_flags(conn, mix_ids, gmm_d2s, gmb_d2s)]


def replicate_flags(conn: sqlite3.Connection, mix_ids: list[str], gmm_d2s: float, gmb_d2s: float) -> list[tuple[str, str]]:
    """(mix id, warning) for each replicate range above its d2s limit. Replicates are the
    results of one production day or sample (``labtool.store.gmm.replicate_groups``; the design
    Rice results are one group), and the Gmb of specimens compacted to the same gyration
    count on the same date: a season's spread is not a replicate range."""
    from labtool.store.gmm import replicate_groups  # gmm reads the store through queries

    out = []
    for mix_id in mix_ids:
        for what, values in replicate_groups(conn, mix_id):
            lo, hi = min(values), max(values)
            if len(values) > 1 and hi - lo > gmm_d2s + 1e-12:
                out.append((mix_id, f"mix {mix_id}: Gmm {what} range {lo:.3f}–{hi:.3f} ({hi - lo:.3f}) exceeds d2s {gmm_d2s:g}"))
        rows = conn.execute(
            """SELECT max(g.n) AS n_final, b.gmb, substr(s.compacted_on, 1, 10) AS day FROM specimens s
               JOIN gmb_results b ON b.specimen_id = s.id
               JOIN gyrations g ON g.specimen_id = s.id WHERE s.mix_id = ? GROUP BY s.id, b.gmb, s.compacted_on""", (mix_id,)).fetchall()
        by_n: dict[tuple, list[float]] = {}
        for r in rows:
            by_n.setdefault((r["n_final"], r["day"] or ""), []).append(r["gmb"])
        for (n_final, day), values in sorted(by_n.items()):
            if len(values) > 1 and max(values) - min(values) > gmb_d2s + 1e-12:
                on = f" on {day}" if day else ""
                out.append((mix_id, f"mix {mix_id}: Gmb of specimens compacted to N = {n_final}{on} range "
                           f"{min(values):.3f}–{max(values):.3f} ({max(values) - min(values):.3f}) exceeds d2s {gmb_d2s:g}"))
    return out
