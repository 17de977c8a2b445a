"""Who may do what in a store on PostgreSQL, enforced by the server (``labtool server init``).

Three group roles; a lab's users are login roles made members of one of them
(``CREATE ROLE ana LOGIN PASSWORD '...' IN ROLE technician``, docs/store.md):

- ``technician``: reads everything, imports files (with ``--replace`` too);
- ``engineer``: also calibrates, activates a calibration, excludes and includes specimens,
  approves sheets, deletes, renames and restores records, stores DEM runs;
- ``admin``: also migrates the schema and restores backups; it owns the schema's objects.

Each role is a member of the one below, so it holds that one's rights too. Rights are GRANTs
on tables and sequences (:data:`RIGHTS`), and for the audit trail, which every change writes,
a row-level policy naming the actions each role may record (:data:`AUDIT_ACTIONS`): a
technician's attempt to record an 'activate' row is refused by the server as much as the
write to ``active_calibration`` itself. The same tables say, in a refusal's message, which
right was missing and which role has it.
"""

from __future__ import annotations

import re

ROLES = ("technician", "engineer", "admin")
"""Lowest first: each role is a member of the one before it."""

IMPORT_TABLES = ("imports", "mixes", "gradations", "specimens", "gyrations", "gmm_results", "gmb_results",
                 "superseded", "production_samples", "production_sieves")

RIGHTS: tuple[tuple[str, str, tuple[str, ...], str], ...] = (
    # (what the right lets a user do, the lowest role holding it, tables, privileges)
    ("import files", "technician", IMPORT_TABLES, "INSERT, UPDATE, DELETE"),
    ("record changes in the audit trail", "technician", ("audit_log",), "INSERT"),
    ("calibrate", "engineer", ("calibrations", "calibration_parameters", "calibration_specimens"), "INSERT"),
    ("activate a calibration", "engineer", ("active_calibration",), "INSERT, UPDATE"),
    ("exclude or include specimens", "engineer", ("specimen_exclusions",), "INSERT, UPDATE, DELETE"),
    ("store DEM runs", "engineer", ("dem_runs", "dem_phi"), "INSERT"),
)
"""Write rights beyond reading (every role reads every table and view)."""

AUDIT_ACTIONS = {
    "technician": ("import", "replace"),
    "engineer": ("import", "replace", "calibrate", "activate", "exclude", "include", "approve", "delete", "rename",
                 "restore", "simulate"),
    "admin": None,  # any action (migrate, restore of a backup)
}
"""The actions each role may record in ``audit_log`` (row-level security; None: all)."""

ACTION_RIGHTS = {"calibrate": "calibrate", "activate": "activate a calibration", "exclude": "exclude specimens",
                 "include": "include specimens", "approve": "approve sheets", "delete": "delete records",
                 "rename": "rename records", "restore": "restore records", "simulate": "store DEM runs",
                 "migrate": "migrate the schema or a store"}


def grant_statements(tables: set[str]) -> list[str]:
    """The SQL that makes the roles' rights on the schema holding ``tables`` (run again after a
    migration: every statement can be repeated)."""
    sql = ["GRANT USAGE ON SCHEMA public TO technician",
            "GRANT SELECT ON ALL TABLES IN SCHEMA public TO technician",
            "GRANT USAGE ON ALL SEQUENCES IN SCHEMA public TO technician",
            "GRANT ALL ON ALL TABLES IN SCHEMA public TO admin",
            "GRANT ALL ON ALL SEQUENCES IN SCHEMA public TO admin"]
    for _what, role, rights_tables, privileges in RIGHTS:
        for table in rights_tables:
            if table in tables:
                sql.append(f"GRANT {privileges} ON {table} TO {role}")
    if "audit_log" not in tables:
        return sql
    sql.append("ALTER TABLE audit_log ENABLE ROW LEVEL SECURITY")
    sql.append("DROP POLICY IF EXISTS audit_read ON audit_log")
    sql.append("CREATE POLICY audit_read ON audit_log FOR SELECT TO technician USING (true)")
    for role, actions in AUDIT_ACTIONS.items():
        sql.append(f"DROP POLICY IF EXISTS audit_{role} ON audit_log")
        allowed = "true" if actions is None else "action IN (" + ", ".join(f"'{a}'" for a in actions) + ")"
        sql.append(f"CREATE POLICY audit_{role} ON audit_log FOR INSERT TO {role} WITH CHECK ({allowed})")
    return sql


def public_tables(conn) -> set[str]:
    """The tables of the store's schema."""
    return {r[0] for r in conn.execute("SELECT tablename FROM pg_tables WHERE schemaname = 'public'")}


def create_role_statements() -> list[str]:
    """Make the three group roles if the server has none of that name (roles are the
    server's, shared by its databases)."""
    return [f"DO $$ BEGIN IF NOT EXISTS (SELECT 1 FROM pg_roles WHERE rolname = '{r}') THEN "
            f"CREATE ROLE {r} NOLOGIN; END IF; END $$" for r in ROLES]


def held_role(conn) -> str | None:
    """The highest labtool role the connected user is a member of (None: none)."""
    for role in reversed(ROLES):
        row = conn.execute("SELECT pg_has_role(current_user, ?, 'MEMBER') FROM pg_roles WHERE rolname = ?",
                           (role, role)).fetchone()
        if row is not None and row[0]:
            return role
    return None


def _lowest_with_action(action: str) -> str:
    for role in ROLES:
        allowed = AUDIT_ACTIONS[role]
        if allowed is None or action in allowed:
            return role
    return "admin"


_TABLE = re.compile(r'(?:permission denied for (?:table|relation|sequence)|policy for table) "?(\w+)"?')


def right_refused(message: str, sql: str, params) -> tuple[str, str]:
    """(the right that was missing, the lowest role holding it) for a refusal's message and the
    statement it refused."""
    if re.match(r"\s*TRUNCATE\b", sql, re.IGNORECASE):  # only 'restore-backup' empties tables
        return "restore a backup (replace the store's contents)", "admin"
    m = _TABLE.search(message)
    table = m.group(1) if m else ""
    if table == "audit_log" and params is not None:
        cols = re.match(r"\s*INSERT\s+INTO\s+audit_log\s*\(([^)]*)\)", sql, re.IGNORECASE)
        if cols:
            names = [c.strip() for c in cols.group(1).split(",")]
            if "action" in names:
                action = str(list(params)[names.index("action")])
                return ACTION_RIGHTS.get(action, f"record '{action}' changes"), _lowest_with_action(action)
    for what, role, tables, _privileges in RIGHTS:
        if table in tables:
            return what, role
    if table == "labtool_schema_version" or "schema" in message:
        return "migrate the schema", "admin"
    return f"change {table or 'the store'}", "admin"


def membership_statements() -> list[str]:
    """Each role a member of the one below it (technician < engineer < admin)."""
    return [f"GRANT {low} TO {high}" for low, high in zip(ROLES, ROLES[1:])]


def init_server(url: str) -> dict:
    """``labtool server init URL``: make the three roles (if the server has none of those names),
    bring the database's labtool schema up to date with ``admin`` owning every object, and grant
    each role its rights. Run as a user who may create roles and owns the database (the server's
    superuser, typically); repeating it changes nothing that is already right.

    Returns ``{"store": masked URL, "schema_version": N, "roles": [...]}``."""
    from labtool.store.engine import PgConnection, connect_pg, migrate_pg, schema_version

    conn: PgConnection = connect_pg(url, migrate=False, create=True)
    try:
        for statement in create_role_statements() + membership_statements():
            conn.execute(statement)
        conn.execute("GRANT CREATE ON SCHEMA public TO admin")
        migrate_pg(conn)  # under SET LOCAL ROLE admin: admin owns what it creates
        conn.execute("BEGIN IMMEDIATE")
        for kind, name in conn.execute(
                "SELECT CASE c.relkind WHEN 'v' THEN 'VIEW' WHEN 'S' THEN 'SEQUENCE' ELSE 'TABLE' END, c.relname "
                "FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace WHERE n.nspname = 'public' "
                "AND c.relkind IN ('r', 'v') AND pg_get_userbyid(c.relowner) <> 'admin'").fetchall():
            conn.execute(f'ALTER {kind} "{name}" OWNER TO admin')  # a store made before the roles
        for statement in grant_statements(public_tables(conn)):
            conn.execute(statement)
        conn.execute("COMMIT")
        return {"store": conn.shown, "schema_version": schema_version(conn), "roles": list(ROLES)}
    finally:
        from labtool.store.db import rollback_quietly

        rollback_quietly(conn)  # type: ignore[arg-type]
        conn.close()
