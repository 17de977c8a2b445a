"""`labtool import --watch DIR` run in the background: files dropped into the folder are
imported one by one with a log line each, a bad file is reported and skipped, and a restart
imports nothing twice; on an SQLite file and on a PostgreSQL database (tests/engines.py). The
test waits for the watcher's own log lines, never for a fixed time."""

from __future__ import annotations

import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time


from conftest import ROOT
from engines import db_path, pg_db, pg_server, rows  # noqa: F401
from labtool.store.db import connect
from labtool.store.queries import load_curve

MIX = ROOT / "tests" / "import_layouts" / "mix_lay.csv"
HEIGHTS = (130.0, 125.2, 122.4, 120.5)


def log_text(specimen: str, gmb: str = "2.370") -> str:
    return "\n".join([f"Specimen ID,{specimen}", "Mix ID,LAY", "Mass (g),4858.3", "Diameter (mm),150", f"Gmb,{gmb}", "",
                      "Gyration,Height (mm)"] + [f"{n},{h}" for n, h in enumerate(HEIGHTS)]) + "\n"


class Watcher:
    def __init__(self, folder, db):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "labtool.cli", "--db", str(db), "import", "--watch", str(folder),
                                      "--interval", "0.1", "--quiet-period", "0.3"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        for line in self.seen:
            if text in line:
                return line
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} within {timeout} s; got:\n" + "\n".join(self.seen))

    def stop(self, sig=signal.SIGTERM) -> int:
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout=60)
        self.wait_for("stopped watching")
        return code


def drop(folder, name: str, text: str) -> None:
    """Write the file under a hidden name, then rename it (as a copy into the folder appears)."""
    tmp = folder / f".{name}.part"
    tmp.write_text(text)
    tmp.rename(folder / name)


def imports_count(db) -> int:
    ((count,),) = rows(db, "SELECT count(*) FROM imports")
    return count


def test_watch_imports_dropped_files_survives_bad_ones_and_restarts(tmp_path, db_path):  # noqa: F811
    folder, db = tmp_path / "export", db_path
    folder.mkdir()
    w = Watcher(folder, db)
    try:
        w.wait_for("watching")
        shutil.copy(MIX, folder / "mix_lay.csv")
        assert "imported (mix_design): 1 mix, 1 gmm" in w.wait_for("mix_lay.csv:")
        drop(folder, "bad.csv", log_text("W-BAD").replace("2,122.4", "2,abc"))
        assert "refused, nothing written (1 problem)" in w.wait_for("bad.csv: refused")
        assert "bad.csv:10:B: height: 'abc' is not a number" in w.wait_for("bad.csv:10:B")
        drop(folder, "w1.csv", log_text("W-1"))
        assert "imported (sgc_log): 1 specimen, 1 gmb" in w.wait_for("w1.csv:")
    finally:
        code = w.stop()
    assert code == 0
    assert imports_count(db) == 2
    conn = connect(db)
    c = load_curve(conn, "W-1")
    by_hand = [100 * 2.370 * HEIGHTS[-1] / (2.486 * h) for h in HEIGHTS]
    assert max(abs(a - b) for a, b in zip(c.pct_gmm, by_hand)) < 0.01
    conn.close()

    # a restart: the files already in the store are not imported again, a new one is
    w = Watcher(folder, db)
    try:
        assert "already imported" in w.wait_for("mix_lay.csv:")
        assert "already imported" in w.wait_for("w1.csv:")
        w.wait_for("bad.csv: refused")
        drop(folder, "w2.csv", log_text("W-2"))
        assert "imported (sgc_log)" in w.wait_for("w2.csv:")
    finally:
        assert w.stop(signal.SIGINT) == 0  # Ctrl+C ends it the same way
    assert imports_count(db) == 3
    assert sum("w1.csv:" in line for line in w.seen) == 1
