"""Wall time of one `labtool report` sheet, start-up included (limit 2.5 s on an idle machine), and of
`report --all` per sheet against one-sheet processes run side by side (limit 0.4).

Builds a store from sample_data/ in a temporary folder (with a calibration, so the band is
drawn), then runs the command as a subprocess several times per mix and prints a table.
The batch rounds alternate with single-sheet runs of every mix, so both see the same load
on the machine. Beside the sheets it times two baselines on the same load (a bare
`python -c pass` and a one-page WeasyPrint PDF, each in its own process) and prints each
sheet as a multiple of them, with the 1-minute load average, so a reader can judge numbers
taken on a busy machine. Last, a fresh process per mix times one sheet stage by stage in CPU
seconds (``time.process_time``: the imports, the sheet's numbers, the plots, the HTML, WeasyPrint's
layout and its drawing and writing), which a loaded machine inflates much less than wall time.
Exit status 1 when even the fastest run of a mix is over its limit, or the best batch round is
over 0.4 of the median single sheet.

    .venv/bin/python bench/report_speed.py [--runs 5] [--batch-rounds 3] [--stage-runs 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 2.5
MIXES = ("3N50", "20RAP")
BATCH_RATIO_LIMIT = 0.4
"""`report --all` time per sheet over the median time of a one-sheet `report` process."""

# `labtool report` as installed; until the command is registered on the main group, the
# same entry point with it added (identical start-up work).
LAUNCH = ("from labtool.cli import cli\n"
          "from labtool.report.cli import report_cmd\n"
          "if 'report' not in cli.commands: cli.add_command(report_cmd)\n"
          "cli(prog_name='labtool')\n")


def build_store(folder: Path) -> Path:
    from labtool.calibration.calibrate import calibrate
    from labtool.store.db import connect
    from labtool.store.imports import import_files

    db = folder / "bench.db"
    conn = connect(db)
    import_files(conn, sorted((ROOT / "sample_data" / "paper-3N").iterdir())
                 + [ROOT / "sample_data" / "design-3N50" / "trials.xlsx"]
                 + [ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx"])
    calibrate(conn)
    conn.close()
    return db


BASELINES = {
    "python -c pass": "pass",
    "WeasyPrint one-page PDF": ("import weasyprint\n"
                                "weasyprint.HTML(string='<p>labtool</p>').write_pdf()\n"),
}
"""Processes timed beside the sheets, on the same load: a loaded machine slows them all, so
the ratio of a sheet to them says more than its seconds alone."""


def run_once(args: list[str], cwd: Path, code: str = LAUNCH) -> tuple[float, float]:
    """(wall s, CPU s of the process and its helpers: user + system)."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--batch-rounds", type=int, default=3)
    parser.add_argument("--stage-runs", type=int, default=3)
    args_ns = parser.parse_args()
    runs = args_ns.runs
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        db = build_store(folder)
        rows = []
        baselines: dict[str, list[tuple[float, float]]] = {}
        help_s = min(run_once(["--help"], folder)[0] for _ in range(3))
        for mix in MIXES:
            # --force: each run replaces the sheet the previous run wrote (labtool's own)
            args = ["--db", str(db), "report", mix, "-o", str(folder / f"{mix}.pdf"), "--date", "2024-05-01",
                    "--force"]
            loads, times, cpus = [load_now()], [], []
            for _ in range(runs):
                wall, cpu = run_once(args, folder)
                times.append(wall)
                cpus.append(cpu)
                for name, code in BASELINES.items():  # alternated with the sheets: the same load
                    baselines.setdefault(name, []).append(run_once([], folder, code))
                loads.append(load_now())
            rows.append((mix, times, max(loads), statistics.median(cpus)))
        batch = batch_rounds(db, folder, args_ns.batch_rounds)
        stages = {mix: [stage_times(db, mix) for _ in range(args_ns.stage_runs)] for mix in MIXES}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"labtool report: wall time per sheet, start-up included ({runs} runs; "
          f"{os.cpu_count()} CPUs, load {load:.2f}; `labtool --help` alone {help_s:.2f} s)")
    print(f"{'mix':<8} {'min s':>7} {'median s':>9} {'max s':>7} {'limit s':>8} {'max load':>8}  verdict"
          f"   {'median CPU s':>12}")
    worst = 0.0
    for mix, times, load_max, cpu in rows:
        best = min(times)
        worst = max(worst, best)
        verdict = "ok" if statistics.median(times) <= LIMIT_S else ("ok (best run)" if best <= LIMIT_S else "OVER")
        print(f"{mix:<8} {best:>7.2f} {statistics.median(times):>9.2f} {max(times):>7.2f} {LIMIT_S:>8.1f} "
              f"{load_max:>8.2f}  {verdict:<13} {cpu:>12.2f}")
    base = {name: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
            for name, v in baselines.items()}
    print()
    print("baselines run alternately with the sheets above (median wall s, median CPU s), and each mix's "
          "median sheet as a multiple of them")
    print(f"{'process':<26} {'wall s':>7} {'CPU s':>6}  " + "  ".join(f"{mix + ' ×wall':>11} {'×CPU':>5}"
                                                                   for mix, *_ in rows))
    for name, (wall, cpu) in base.items():
        ratios = "  ".join(f"{statistics.median(times) / wall:>11.1f} {mcpu / cpu:>5.1f}"
                           for _, times, _, mcpu in rows)
        print(f"{name:<26} {wall:>7.2f} {cpu:>6.2f}  {ratios}")
    ok = worst <= LIMIT_S
    n_sheets, rounds = batch
    print()
    print(f"report --all ({n_sheets} mix sheets, {workers_here()} worker processes) against one-sheet processes, "
          f"side by side, {len(rounds)} rounds")
    print(f"{'round':<6} {'--all s':>8} {'per sheet s':>12} {'single median s':>16} {'ratio':>6} {'limit':>6}  verdict"
          f"   {'CPU per sheet s':>15} {'single CPU s':>12} {'CPU ratio':>9} {'load':>5}")
    best = min(r[1] / r[2] for r in rounds)
    for i, (total, per_sheet, single, cpu_sheet, cpu_single, load) in enumerate(rounds, 1):
        ratio = per_sheet / single
        print(f"{i:<6} {total:>8.2f} {per_sheet:>12.2f} {single:>16.2f} {ratio:>6.2f} {BATCH_RATIO_LIMIT:>6.1f}  "
              f"{'ok  ' if ratio <= BATCH_RATIO_LIMIT else 'OVER'}   {cpu_sheet:>15.2f} {cpu_single:>12.2f} "
              f"{cpu_sheet / cpu_single:>9.2f} {load:>5.2f}")
    print("(wall time decides; CPU time, user + system of the process and its helpers, shows the work "
          "per sheet whatever the load; load: the 1-minute load average, highest seen around the runs; "
          "above the CPU count the runs wait for a core and the wall times say more about the machine)")
    print()
    print(f"one sheet in a fresh process, CPU s per stage (median of {args_ns.stage_runs} processes; "
          f"load {load_now():.2f})")
    print(f"{'stage':<48} " + " ".join(f"{mix:>7}" for mix in MIXES))
    for name in STAGES:
        print(f"{name:<48} " + " ".join(f"{statistics.median(run[name] for run in stages[mix]):>7.2f}"
                                        for mix in MIXES))
    print(f"{'total':<48} " + " ".join(f"{statistics.median(sum(run.values()) for run in stages[mix]):>7.2f}"
                                      for mix in MIXES))
    return 0 if ok and best <= BATCH_RATIO_LIMIT else 1


STAGES = ("interpreter and `import labtool.cli`", "numpy", "labtool's sheet modules (store, model, QC)",
          "Jinja2", "WeasyPrint import", "the sheet's numbers and the model",
          "the plots as SVG", "the HTML (templates)", "WeasyPrint: parse and style",
          "WeasyPrint: layout", "WeasyPrint: drawing, fonts, writing")
"""The stages :data:`STAGE_PROBE` times, in its order."""

# Runs in a fresh interpreter: the steps of one `labtool report MIX` sheet (the same calls
# labtool.report.write makes), timed one by one in CPU seconds of this process.
STAGE_PROBE = r"""
import json, sys, time
marks = [0.0]  # the interpreter's start-up counts in the first stage
import labtool.cli; marks.append(time.process_time())
import numpy; marks.append(time.process_time())
import labtool.report.sheet, labtool.calibration.predict, labtool.store.imports, labtool.qc.series
marks.append(time.process_time())
import jinja2; marks.append(time.process_time())
from labtool.report import render
render._import_weasyprint(); marks.append(time.process_time())
from labtool.report.sheet import mix_sheet
from labtool.store.db import connect
sheet = mix_sheet(connect(sys.argv[1]), sys.argv[2], date="2024-05-01"); marks.append(time.process_time())
plots = render._plots(sheet, False); marks.append(time.process_time())
render._plots = lambda *a, **k: plots  # the HTML below embeds these plots, not drawn again
html = render.render_html(sheet); marks.append(time.process_time())
from weasyprint import HTML
from weasyprint.text.fonts import FontConfiguration
page = HTML(string=html, url_fetcher=render._sheet_fetcher())
config = FontConfiguration()
from weasyprint.document import Document
styled = {}
real = Document._build_layout_context
def timed(*a, **k):
    out = real(*a, **k)
    styled["at"] = time.process_time()
    return out
Document._build_layout_context = staticmethod(timed)
doc = page.render(font_config=config)
marks += [styled["at"], time.process_time()]
doc.write_pdf(pdf_identifier=render.PDF_IDENTIFIER); marks.append(time.process_time())
print(json.dumps([b - a for a, b in zip(marks, marks[1:])]))
"""


def stage_times(db: Path, mix: str) -> dict[str, float]:
    """CPU s of each of :data:`STAGES` in one fresh process rendering ``mix``'s sheet (the
    interpreter's own start-up counted in the first)."""
    import json

    done = subprocess.run([sys.executable, "-c", STAGE_PROBE, str(db), mix], check=True, capture_output=True, text=True)
    times = json.loads(done.stdout.strip().splitlines()[-1])
    return dict(zip(STAGES, times))


def load_now() -> float:
    """The 1-minute load average (runnable processes; on 2 cores, above 2 the runs queue)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def workers_here() -> int:
    sys.path.insert(0, str(ROOT))
    from labtool.report.batch import workers
    return workers()


def batch_rounds(db: Path, folder: Path, rounds: int) -> tuple[int, list[tuple]]:
    """Per round: one `report --all`, then one single-sheet process per mix; returns the
    number of sheets and, per round, (batch s, batch s per sheet, median single-sheet s,
    batch CPU s per sheet, median single-sheet CPU s, load average after the round)."""
    from labtool.store.db import connect
    from labtool.store.queries import mix_ids

    conn = connect(db)
    ids = mix_ids(conn)
    conn.close()
    out = []
    for r in range(rounds):
        total, cpu = run_once(["--db", str(db), "report", "--all", "-o", str(folder / f"all-{r}"),
                               "--date", "2024-05-01"], folder)
        singles = [run_once(["--db", str(db), "report", mix, "-o", str(folder / f"one-{mix}.pdf"),
                             "--date", "2024-05-01", "--force"], folder) for mix in ids]
        out.append((total, total / len(ids), statistics.median(w for w, _ in singles),
                    cpu / len(ids), statistics.median(c for _, c in singles), load_now()))
    return len(ids), out


if __name__ == "__main__":
    sys.exit(main())
