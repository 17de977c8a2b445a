"""Cost of one look at a watched folder once every file in it has been handled (the steady
state of ``labtool import --watch``), for folders of 500 to 5,000 logs in 10 subfolders.

Two ways of looking are timed in the same process: the one the watch used before
(``Path.rglob`` with ``is_file`` and a second ``stat`` per file) and ``FolderWatch.poll``
(one ``os.scandir`` walk, one ``stat`` per file; a file handled before with the same size and
time is skipped without being read or hashed). The median CPU time of ``--runs`` polls is
reported (user and system, ``time.process_time``, so that other load on the machine does not
count), with the share of one core it takes at the default interval of 2 s.

    .venv/bin/python bench/watch_poll.py [--runs 21]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from labtool.importers.tables import TEXT_EXTENSIONS, WORKBOOK_EXTENSIONS
from labtool.store.watch import DEFAULT_INTERVAL_S, FolderWatch

LOG = "Specimen ID,{sid}\nMix ID,B\nMass (g),4858.3\nDiameter (mm),150\n\nGyration,Height (mm)\n" + \
      "".join(f"{n},{130.0 - n * 0.1:.1f}\n" for n in range(101))


def make_folder(root: Path, n_files: int) -> None:
    for i in range(n_files):
        sub = root / f"day-{i % 10:02d}"
        sub.mkdir(exist_ok=True)
        (sub / f"log-{i:05d}.csv").write_text(LOG.format(sid=f"B-{i}"))


def rglob_poll(folder: Path, handled: dict) -> int:
    """The earlier look: rglob, is_file, then stat again for the (size, mtime) signature."""
    suffixes = (WORKBOOK_EXTENSIONS | TEXT_EXTENSIONS) - {""}
    files = sorted(q for q in folder.rglob("*") if q.is_file() and not q.name.startswith((".", "~$"))
                   and q.suffix.lower() in suffixes)
    fresh = 0
    for path in files:
        st = path.stat()
        if handled.get(path) != (st.st_size, st.st_mtime_ns):
            handled[path] = (st.st_size, st.st_mtime_ns)
            fresh += 1
    return fresh


def median_ms(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return 1000 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=21)
    args = ap.parse_args()
    print(f"{'files':>6} {'rglob CPU ms':>13} {'scandir CPU ms':>15} {'core % at 2 s (before)':>23} {'core % at 2 s (now)':>20}")
    for n_files in (500, 2000, 5000):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            make_folder(folder, n_files)
            handled: dict = {}
            rglob_poll(folder, handled)  # first look: every file is new
            watch = FolderWatch(folder, lambda p: 1, lambda line: None, quiet_s=0)
            watch.poll()
            watch.poll()  # every file seen, settled and handled
            assert len(watch.handled) == n_files
            before = median_ms(lambda: rglob_poll(folder, handled), args.runs)
            now = median_ms(watch.poll, args.runs)
        print(f"{n_files:>6} {before:>13.1f} {now:>15.1f} {100 * before / 1000 / DEFAULT_INTERVAL_S:>23.2f} "
              f"{100 * now / 1000 / DEFAULT_INTERVAL_S:>20.2f}")


if __name__ == "__main__":
    main()
