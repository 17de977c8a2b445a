"""Store commands: ``history``, ``backup``, ``check``, ``browse``, ``exclude``, ``include``.

Registered on the main group by ``labtool.cli`` (``cli.add_command(history)`` etc., or
``register(cli)``). They use the group's context object (``obj.conn``, ``obj.db``).
"""

from __future__ import annotations

from pathlib import Path

import click

from labtool.errors import Problem, StoreError, terminal_safe
from labtool.files import removed_on_terminate
from labtool.output import echo_json
from labtool.store.audit import describe


@click.command("history")
@click.argument("target", required=False)
@click.option("--json", "as_json", is_flag=True, help="Print the entries as JSON (with superseded and deleted records).")
@click.pass_obj
def history(obj, target, as_json):
    """Who changed what: the audit trail of the store, or of one specimen or mix.

    Every import, replace, calibration, activation, deletion and schema migration, oldest
    first, with the time (UTC), the OS user, the command and the file's sha256. A replaced
    record stays retrievable: --json shows it in full.

    \b
    Example:
      labtool history 3N50-1
      labtool history 3N50 --json
    """
    entries = obj.store.history(target)
    if as_json:
        echo_json(entries)
        return
    for e in entries:
        click.echo(terminal_safe(describe(e)))


@click.command("backup")
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--force", is_flag=True, help="Overwrite PATH if it is an earlier backup (an SQLite file; never the store).")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def backup(obj, path, force, as_json):
    """Copy the store to PATH, consistently, even while others import.

    The copy is one SQLite file, checked before it gets its name; an existing PATH is kept
    unless --force. A store on a server is copied into a new SQLite file (one snapshot of its
    rows); the server's own pg_dump backs up the whole database (docs/store.md).

    \b
    Example:
      labtool backup backups/labtool-2026-05-01.db
    """
    with removed_on_terminate():
        summary = obj.store.backup(path, force=force)
    if as_json:
        echo_json(summary)
        return
    rows = summary["rows"]
    click.echo(f"{path}: backup of {summary['source']} (schema {summary['schema_version']}; "
               f"{rows.get('mixes', 0)} mixes, {rows.get('specimens', 0)} specimens, {rows.get('gyrations', 0)} gyrations, "
               f"{rows.get('audit_log', 0)} audit rows)")


@click.command("check")
@click.option("--json", "as_json", is_flag=True)
@click.option("--against", "other", default=None, metavar="STORE",
              help="Compare with another store (a file or a postgresql:// URL) table by table instead.")
@click.pass_obj
def check(obj, as_json, other):
    """Check the store: integrity, foreign keys, derived values, orphans, audit trail.

    Gmm, Gmb and water absorption are recomputed from the stored masses, and every mix,
    specimen and superseded record's content hash from its stored rows. On a store on a
    server the same checks run on its rows, with its catalog compared with labtool's schema
    (a server has no file for SQLite's integrity check). Exit 1 listing each problem.

    \b
    Example:
      labtool check
      labtool --db backups/labtool-2026-05-01.db check --json
      labtool check --against postgresql://dbhost/lab
    """
    if other is not None:
        _check_against(obj, other, as_json)
        return
    report = obj.store.check()
    if as_json:
        echo_json(report.to_json())
        if not report.ok:
            raise click.exceptions.Exit(1)
        return
    if not report.ok:
        raise StoreError(report.problems + [Problem(report.store, f"{len(report.problems)} problems found; expected none")])
    c = report.checked
    integrity = "integrity, " if "integrity_check" in c else ""  # an SQLite file's own check
    click.echo(f"{report.store}: ok ({integrity}foreign keys, schema and append-only triggers; "
               f"{c.get('gmm_recomputed', 0)} Gmm and {c.get('gmb_recomputed', 0)} Gmb recomputed from masses; "
               f"{c.get('mix_hash', 0)} mix and {c.get('specimen_hash', 0)} specimen hashes; no orphans; "
               f"{c.get('audit_rows', 0)} records with their audit rows; {c.get('view_curve_rows', 0)} rows of the "
               f"curves view agree with labtool's own %Gmm)")


@click.command("browse")
@click.option("--port", type=click.IntRange(0, 65535), default=8001, show_default=True, help="Port to serve on.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on (127.0.0.1: this computer only).")
@click.option("--allow-sql", is_flag=True, help="Let visitors run their own (read-only) SQL, not only the canned queries.")
@click.pass_obj
def browse(obj, port, host, allow_sql):
    """Browse the store read-only in a web browser (Datasette): tables, the curves view with
    %Gmm per gyration, and ready queries (specimens of a mix, %Gmm at Ndes, audit trail).

    Every table, view and column carries its title, unit and description. A visitor's own
    SQL is refused unless --allow-sql; a --host other than 127.0.0.1 (or ::1) prints a
    warning naming what becomes reachable. Stop with Ctrl-C. Datasette reads SQLite files:
    for a store on a server, browse its copy ('labtool backup copy.db').

    \b
    Example:
      labtool browse                 # then open http://127.0.0.1:8001/labtool/curves
      labtool --db lab.db browse --port 8002
    """
    from labtool.store.browse import exposure_warning, serve, store_columns

    store = obj.store  # an existing store, migrated: the views are there
    store._sqlite_only("browse", "browse its SQLite copy ('labtool backup copy.db', then 'labtool --db copy.db "
                                 "browse') or read it with any PostgreSQL client")
    columns = store_columns(store.conn)
    store.close()
    warning = exposure_warning(store.path, host, port, allow_sql)
    if warning:
        click.echo(warning, err=True)
    click.echo(f"serving {store.path} read-only on http://{host}:{port}/{store.path.stem} (Ctrl-C stops)", err=True)
    serve(store.path, columns, host=host, port=port, allow_sql=allow_sql)


@click.command("restore")
@click.argument("record_id", required=False)
@click.option("--superseded", "superseded_id", type=click.IntRange(min=1), default=None,
              help="The superseded version to put back (the N of 'superseded #N' in 'labtool history').")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def restore(obj, record_id, superseded_id, as_json):
    """Put back a record that 'import --replace', 'rename' or 'delete' superseded: the newest
    superseded version of mix or specimen RECORD_ID, or exactly version --superseded N. The
    record it replaces (for a rename, the specimen under its new id) is kept as superseded in
    turn (a restore can itself be undone); recorded in the history.

    \b
    Example:
      labtool history 3N50-1          # ... replaced: superseded #4 ...
      labtool restore 3N50-1          # the newest superseded version
      labtool restore --superseded 4
    """
    if (record_id is None) == (superseded_id is None):
        raise click.UsageError("give a mix or specimen id, or --superseded N")
    result = obj.store.restore(record_id, superseded=superseded_id)
    if as_json:
        echo_json(result)
        return
    kept = f"; the version it replaced is kept as superseded #{result['kept_as']}" if result["kept_as"] else ""
    click.echo(f"{result['entity']} {result['id']}: restored superseded #{result['restored']}{kept}")


@click.command("rename")
@click.argument("specimen")
@click.argument("new_id")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def rename(obj, specimen, new_id, as_json):
    """Give a specimen imported under a wrong id its right id (with its gyrations, Gmb and
    exclusion). The old record is kept; 'labtool restore OLD_ID' undoes the rename.

    \b
    Example:
      labtool rename 3n50-1 3N50-1
    """
    result = obj.store.rename(specimen, new_id)
    if as_json:
        echo_json(result)
        return
    click.echo(f"specimen {result['renamed']} renamed {result['to']} (the old record is kept as superseded "
               f"#{result['superseded_id']}; 'labtool restore {result['renamed']}' undoes it)")


@click.command("delete")
@click.argument("target")
@click.option("--reason", required=True, help="What was wrong (kept in the history).")
@click.option("--rice", "rice", default=None, metavar="SAMPLE", help="Delete this Rice (Gmm) result of mix TARGET.")
@click.option("--sample", "sample", default=None, metavar="SAMPLE",
              help="Delete this production sample (binder content, gradation) of mix TARGET.")
@click.option("--gmb", is_flag=True, help="Delete the Gmb result of specimen TARGET (the specimen stays).")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def delete(obj, target, reason, rice, sample, gmb, as_json):
    """Delete a specimen (with its Gmb), a mix without specimens or production samples (with
    its Rice results), one Rice result (--rice SAMPLE), one production sample (--sample
    SAMPLE) or a specimen's Gmb (--gmb). What is deleted is kept: 'labtool restore
    --superseded N' puts it back.

    \b
    Example:
      labtool delete 3N50-9 --reason "compacted from the wrong bag"
      labtool delete 3N50 --rice 2 --reason "bowl not de-aired"
      labtool delete PLANT-9.5 --sample P-04 --reason "sample split mislabelled"
    """
    if sum((rice is not None, sample is not None, gmb)) > 1:
        raise click.UsageError("give one of --rice, --sample or --gmb")
    result = obj.store.delete(target, reason=reason, rice=rice, gmb=gmb, sample=sample)
    if as_json:
        echo_json(result)
        return
    kept = ", ".join(f"#{i}" for i in result["superseded_ids"])
    click.echo(f"{result['deleted']} {result['id']} deleted (kept as superseded {kept}; "
               f"'labtool restore --superseded N' puts it back)")


@click.command("restore-backup")
@click.argument("backup_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def restore_backup(obj, backup_file, as_json):
    """Make the store a copy of BACKUP_FILE (written by 'labtool backup'). A copy of the
    backup is migrated and checked first ('labtool check', and its schema objects against
    labtool's own); only a good one replaces the store, which is saved beside it as
    STORE.replaced-UTCTIME.db (nothing is lost); the restore is recorded in the history.

    A store on a server (role admin only): its rows are saved as an SQLite copy beside
    BACKUP_FILE (DBNAME.replaced-UTCTIME.db), then replaced by the backup's in one
    transaction; a failure leaves the server as it was.

    \b
    Example:
      labtool restore-backup backups/labtool-2026-05-01.db
      labtool --db postgresql://labadmin@dbhost/lab restore-backup backups/lab.db
    """
    with removed_on_terminate():
        result = obj.restore_backup(backup_file)
    if as_json:
        echo_json(result)
    else:
        saved = f"; the store it replaced is saved as {result['previous_saved_as']}" if result["previous_saved_as"] else ""
        rows = result["rows"]
        click.echo(f"{result['store']}: restored from {backup_file} ({rows.get('mixes', 0)} mixes, "
                   f"{rows.get('specimens', 0)} specimens){saved}")


@click.command("exclude")
@click.argument("specimen")
@click.option("--reason", required=True, help="Why the specimen must not count (kept in the history).")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def exclude_cmd(obj, specimen, reason, as_json):
    """Leave SPECIMEN out of every mean (sheets show it as excluded). Audited; undo with
    'labtool include'.

    \b
    Example:
      labtool exclude 3N50-2 --reason "cracked on extrusion"
    """
    out = obj.store.exclude(specimen, reason)
    if as_json:
        echo_json(out)
        return
    was = f" (was: {out['was']})" if out["was"] else ""
    click.echo(f"specimen {out['specimen']} (mix {out['mix']}) excluded: {out['reason']}{was}")


@click.command("include")
@click.argument("specimen")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def include_cmd(obj, specimen, as_json):
    """Count an excluded SPECIMEN again. Audited.

    \b
    Example:
      labtool include 3N50-2
    """
    out = obj.store.include(specimen)
    if as_json:
        echo_json(out)
        return
    click.echo(f"specimen {out['specimen']} (mix {out['mix']}) included again (was excluded: {out['was']})")


COMMANDS = (history, backup, check, browse, exclude_cmd, include_cmd, restore, restore_backup)


def register(group: click.Group) -> None:
    """Add the store commands to ``group`` (the main ``labtool`` group)."""
    for command in COMMANDS:
        if command.name not in group.commands:
            group.add_command(command)


@click.group("server")
def server_group():
    """A store on a PostgreSQL server (docs/store.md, "Engines").

    \b
    Example:
      labtool server init postgresql://postgres@dbhost/lab
      labtool migrate --to postgresql://admin@dbhost/lab
    """


@server_group.command("init")
@click.argument("url")
def server_init(url):
    """Create the schema and the roles technician, engineer and admin in the database at URL.

    Run it as a user who may create roles and owns the database (the server's superuser).
    Then give each lab user a login in one role, e.g. in psql:
    CREATE ROLE ana LOGIN PASSWORD '...' IN ROLE technician;

    \b
    Example:
      labtool server init postgresql://postgres@dbhost/lab
    """
    from labtool.store.engine import is_server_url
    from labtool.store.roles import init_server

    if not is_server_url(url):
        raise click.UsageError("URL must be a PostgreSQL URL (postgresql://user@host/dbname)")
    done = init_server(url)
    click.echo(f"{done['store']}: labtool schema version {done['schema_version']}; roles "
               f"{', '.join(done['roles'])} (each also holds the rights of the one before)")


def _check_against(obj, other: str, as_json: bool) -> None:
    """``check --against``: both stores' tables, row counts and contents (labtool.store.transfer)."""
    from labtool.store.db import resolve_db_target
    from labtool.store.transfer import compare_stores

    tables = compare_stores(str(resolve_db_target(obj.db)), other)
    differ = [t for t in tables if not t["same"]]
    if as_json:
        echo_json({"ok": not differ, "tables": tables})
        if differ:
            raise click.exceptions.Exit(1)
        return
    for t in tables:
        a, b = t["rows"]
        click.echo(f"{t['table']:<24} {a:>9} {b:>9}  {'same' if t['same'] else 'DIFFERENT'}")
    if differ:
        raise StoreError(f"{len(differ)} of {len(tables)} tables differ ({', '.join(t['table'] for t in differ)}); "
                         "expected the same rows on both sides")
    click.echo(f"the two stores hold the same rows in all {len(tables)} tables (audit trail without migrations)")


@click.command("migrate")
@click.option("--to", "to_url", default=None, metavar="URL", help="Copy the --db store into this new store.")
@click.option("--from", "from_url", default=None, metavar="URL", help="Copy this store into the new --db store.")
@click.pass_obj
def migrate(obj, to_url, from_url):
    """Copy a store, with all its records, history and calibration versions, to another engine.

    --to copies the --db store (an SQLite file) into a new store on a server (after 'labtool
    server init URL'); --from copies a store on a server into a new --db file. The target must
    hold no data; the copy is one transaction. 'labtool check --against' compares the two.

    \b
    Example:
      labtool --db labtool.db migrate --to postgresql://dbhost/lab
      labtool --db copy.db migrate --from postgresql://dbhost/lab
    """
    from labtool.store.db import resolve_db_target
    from labtool.store.transfer import copy_store

    if (to_url is None) == (from_url is None):
        raise click.UsageError("give one of --to URL or --from URL")
    here = str(resolve_db_target(obj.db))
    done = copy_store(here, to_url) if to_url is not None else copy_store(from_url, here)
    total = sum(done["rows"].values())
    click.echo(f"copied {total} rows of {len(done['rows'])} tables from {done['from']} to {done['to']} "
               f"({done['rows'].get('specimens', 0)} specimens, {done['rows'].get('calibrations', 0)} calibration "
               f"versions, {done['rows'].get('audit_log', 0)} audit rows)")
