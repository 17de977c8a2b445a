"""How labtool's costs grow with the size of a production mix: import, re-import, calibrate,
`specimens`, `qc` and `report` on one mix of 500 and 2,000 specimens (8,000 with --large),
each command a subprocess timed with its peak memory (max RSS), start-up included.

The logs are synthetic (scripts/make_production_logs.py, 8 specimens a day). Each store also
holds the sample paper mixes, so the 4-specimen sheet of 3N50 is measured in the same store
and run as the baseline of the summary sheet. Checks printed at the end, for 2,000 specimens:
the sheet has at most 6 pages, takes at most 5x the 4-specimen sheet, peaks at most at 600 MB;
re-importing the unchanged logs takes at most 0.3x the first import. Exit status 1 if a check
fails.

    .venv/bin/python bench/scale.py [--large] [--sizes 500 2000] [--engine postgresql]

With --engine postgresql every step runs on both engines, side by side: the SQLite file and a
database on a throw-away PostgreSQL server (scripts/pg_server.sh, on loopback in the temporary
folder; its fsync is off, so its commits cost less than a real server's). Both engines also
get the step "import, 4 at once": the logs split among four concurrent `labtool import`
processes into a store holding only the mix and its Rice results.

The 8,000 case takes long on a shared 2-core machine (calibrate is most of it: 13 minutes
for 2,000 specimens at a load average of 10), so it only runs with --large; --no-calibrate
leaves calibrate out.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from make_production_logs import MIX_ID, write_production_logs  # noqa: E402

LABTOOL = [sys.executable, "-m", "labtool.cli"]
CHECK_AT = 2000
MAX_PAGES, MAX_SHEET_RATIO, MAX_PEAK_MB, MAX_REIMPORT_RATIO = 6, 5.0, 600.0, 0.3


def timed(args: list[str], db: Path | str, cwd: Path) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, stdout) of one labtool command."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(LABTOOL + ["--db", str(db), *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"labtool {' '.join(args)} failed with exit {proc.returncode}")
    return wall, usage.ru_maxrss / 1024.0, out


REFUSALS: list[str] = []
"""Concurrent importers that stopped, with their message (printed under the table)."""


def concurrent_import(db: Path | str, logs_dir: Path, logs: list[Path], cwd: Path, writers: int = 4) -> tuple[float, float]:
    """(wall s, peak RSS MB of one importer) of ``writers`` concurrent imports of the logs."""
    timed(["import", str(logs_dir / "mix.csv"), str(logs_dir / "rice.csv")], db, cwd)
    t0 = time.perf_counter()
    errs = [tempfile.TemporaryFile(mode="w+") for _ in range(writers)]
    procs = [subprocess.Popen(LABTOOL + ["--db", str(db), "import", *map(str, logs[i::writers])], cwd=cwd,
                              stdout=subprocess.DEVNULL, stderr=errs[i]) for i in range(writers)]
    peaks, refused = [], []
    for proc, err in zip(procs, errs):
        _, status, usage = os.wait4(proc.pid, 0)
        peaks.append(usage.ru_maxrss / 1024.0)
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            refused.append(" | ".join(err.read().strip().splitlines()[-2:]))
    wall = time.perf_counter() - t0
    if refused:  # a refusal is a result (the store busy for longer than an importer waits), not a crash
        from labtool.store.engine import mask_url

        REFUSALS.append(mask_url(f"{db}: {len(refused)} of {writers} concurrent importers stopped: {refused[0]}"))
    return wall, max(peaks)


def measure(n: int, folder: Path, calibrate: bool = True, store=None, concurrent_store=None) -> dict:
    """Each step on one store: ``store()`` and ``concurrent_store()`` give a new one (a file
    path by default, a PostgreSQL URL with --engine postgresql)."""
    logs_dir = folder / f"n{n}"
    # 8 a day, ending before today: the importer refuses a compaction date in the future
    start = (datetime.date.today() - datetime.timedelta(days=n // 8 + 2)).isoformat()
    logs = write_production_logs(logs_dir, n, seed=n, start=start)
    db = store() if store else folder / f"n{n}.db"
    files = [str(logs_dir / "mix.csv"), str(logs_dir / "rice.csv"), str(logs_dir / "logs")]
    rows = {}
    if concurrent_store is not None:
        rows["import, 4 at once"] = concurrent_import(concurrent_store(), logs_dir, logs, folder)
    rows["import"] = timed(["import", *files], db, folder)[:2]
    rows["re-import"] = timed(["import", *files], db, folder)[:2]
    timed(["import", str(ROOT / "sample_data" / "paper-3N")], db, folder)
    if calibrate:
        rows["calibrate"] = timed(["calibrate"], db, folder)[:2]
    rows["specimens"] = timed(["specimens", "--mix", MIX_ID, "--json"], db, folder)[:2]
    rows["qc"] = timed(["qc", MIX_ID, "--json"], db, folder)[:2]
    wall, peak, out = timed(["report", MIX_ID, "-o", str(folder / f"n{n}.pdf"), "--json"], db, folder)
    rows["report"] = (wall, peak)
    pages = json.loads(out)[0]["pages"]
    rows["report 3N50 (4 specimens)"] = timed(["report", "3N50", "-o", str(folder / f"n{n}-3N50.pdf")], db, folder)[:2]
    del logs
    return {"n": n, "rows": rows, "pages": pages}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--large", action="store_true", help="also 8,000 specimens (several minutes)")
    ap.add_argument("--sizes", type=int, nargs="*", default=None)
    ap.add_argument("--no-calibrate", action="store_true",
                    help="skip calibrate (the slowest step: minutes for 2,000 specimens on a loaded machine)")
    ap.add_argument("--engine", choices=("sqlite", "postgresql"), default="sqlite",
                    help="postgresql: every step on both engines, side by side, and 4 concurrent importers")
    args = ap.parse_args()
    sizes = args.sizes or ([500, 2000, 8000] if args.large else [500, 2000])
    results = []
    with tempfile.TemporaryDirectory(prefix="labtool-scale-", dir="/tmp") as tmp:
        # the server's folder where its user (postgres, when run as root) reaches it
        server = Path(tempfile.mkdtemp(prefix="labtool-pg-", dir="/tmp")) if args.engine == "postgresql" else None
        if server is not None:
            started = subprocess.run(["bash", str(ROOT / "scripts" / "pg_server.sh"), "start", str(server)],
                                     capture_output=True, text=True)
            if started.returncode != 0:
                raise SystemExit(started.stderr.strip())
            port = started.stdout.split()[-1]
        try:
            for n in sizes:
                print(f"... {n} specimens", file=sys.stderr, flush=True)
                folder = Path(tmp) / f"sqlite-{n}"
                folder.mkdir()
                made = iter(range(1000))
                sqlite_concurrent = (lambda: folder / f"concurrent-{next(made)}.db") if server else None
                results.append(dict(measure(n, folder, calibrate=not args.no_calibrate, concurrent_store=sqlite_concurrent),
                                    engine="sqlite"))
                if server is not None:
                    folder = Path(tmp) / f"pg-{n}"
                    folder.mkdir()
                    results.append(dict(measure(n, folder, calibrate=not args.no_calibrate,
                                                store=lambda: _pg_database(server, port),
                                                concurrent_store=lambda: _pg_database(server, port)), engine="pg"))
        finally:
            if server is not None:
                subprocess.run(["bash", str(ROOT / "scripts" / "pg_server.sh"), "stop", str(server)], capture_output=True)
                shutil.rmtree(server, ignore_errors=True)
    steps = list(results[0]["rows"])
    label = {"sqlite": "", "pg": " pg"}
    head = f"{'step':<27}" + "".join(f"{str(r['n']) + label[r['engine']] + ' s':>12}{'MB':>7}" for r in results)
    same = [r for r in results if r["engine"] == "sqlite"]
    if len(same) > 1:
        head += "".join(f"{'x' + str(b['n'] // a['n']) + ' n':>9}" for a, b in zip(same, same[1:]))
    print(head)
    for step in steps:
        line = f"{step:<27}" + "".join(f"{r['rows'][step][0]:>12.2f}{r['rows'][step][1]:>7.0f}" for r in results)
        line += "".join(f"{b['rows'][step][0] / a['rows'][step][0]:>8.2f}x" for a, b in zip(same, same[1:]))
        print(line)
    for line in REFUSALS:
        print("refused: " + line)
    print("sheet pages: " + ", ".join(f"{r['n']:,}{label[r['engine']]}: {r['pages']}" for r in results))
    failed = []
    for r in same:
        if r["n"] != CHECK_AT:
            continue
        rows = r["rows"]
        sheet_ratio = rows["report"][0] / rows["report 3N50 (4 specimens)"][0]
        reimport_ratio = rows["re-import"][0] / rows["import"][0]
        checks = [(f"sheet pages {r['pages']} <= {MAX_PAGES}", r["pages"] <= MAX_PAGES),
                  (f"sheet time {sheet_ratio:.2f}x the 4-specimen sheet <= {MAX_SHEET_RATIO:g}x", sheet_ratio <= MAX_SHEET_RATIO),
                  (f"sheet peak memory {rows['report'][1]:.0f} MB <= {MAX_PEAK_MB:g} MB", rows["report"][1] <= MAX_PEAK_MB),
                  (f"re-import {reimport_ratio:.3f}x the first import <= {MAX_REIMPORT_RATIO:g}x",
                   reimport_ratio <= MAX_REIMPORT_RATIO)]
        for text, ok in checks:
            print(f"{'ok  ' if ok else 'FAIL'} {CHECK_AT:,} specimens: {text}")
            if not ok:
                failed.append(text)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    sys.exit(1 if failed else 0)


def _pg_database(server: Path, port: str) -> str:
    """A new database on the bench's server: its URL (the superuser's password, never printed)."""
    import uuid

    import psycopg

    password = (server / "superuser_password").read_text().strip()
    name = "bench_" + uuid.uuid4().hex[:10]
    with psycopg.connect(f"postgresql://postgres:{password}@127.0.0.1:{port}/postgres", autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")
    return f"postgresql://postgres:{password}@127.0.0.1:{port}/{name}"


if __name__ == "__main__":
    main()
