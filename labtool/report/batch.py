"""``report --all``: one sheet per mix, rendered in parallel by a pool of forked worker
processes (one per available core). WeasyPrint and the model are imported once,
before the fork, so the workers share them; each worker opens its own read connection to
the store (``labtool.report.write`` starts the pool; ``labtool report --all`` and
``Store.report(all_mixes=True)`` both use it). The start-up is paid once for
the whole batch, and the sheets are computed, drawn and written side by side
(bench/report_speed.py measures it against one-sheet ``report`` processes).

On platforms without ``fork``, or with ``LABTOOL_REPORT_WORKER=0``, the sheets are made one
after another in this process; the files are the same either way.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_CONN = None
"""This worker's own connection to the store (opened on its first sheet)."""
_CONN_DB: str | None = None
"""The store file ``_CONN`` is open on."""


def _warm() -> None:
    """Everything a sheet loads on first use, loaded once before the workers fork: the
    libraries, the fonts (WeasyPrint's, and the charts' font widths) and the templates."""
    import labtool.calibration.predict  # noqa: F401
    import labtool.report.sheet  # noqa: F401
    from labtool.report.render import warm_fonts

    warm_fonts()


def one_sheet(task: tuple) -> dict:
    """Compute, draw and write one mix sheet; ``{"pages"}`` or ``{"errors": [lines]}``."""
    global _CONN, _CONN_DB
    from labtool.errors import LabtoolError
    from labtool.report.render import _pdf_from_html, render_html
    from labtool.report.sheet import mix_sheet
    from labtool.store.db import connect

    db, ident, path, fmt, options, render = task
    try:
        if _CONN is None or db != _CONN_DB:
            _CONN = connect(db)
            _CONN_DB = db
        sheet = mix_sheet(_CONN, ident, **options)
        html = render_html(sheet, **render)
        if fmt == "html":
            Path(path).write_text(html, encoding="utf-8")
            return {"pages": None}
        return {"pages": _pdf_from_html(html, str(path))[1]}
    except LabtoolError as exc:
        return {"errors": exc.lines()}


def workers() -> int:
    """Worker processes for a batch: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class SheetPool:
    """The worker pool of a batch. Each worker opens its own connection to the store; one
    this process holds is inherited by the fork but never used there (SQLite forbids using a
    connection across a fork, not holding one), and the workers end with ``os._exit``, so it
    is never closed there either."""

    def __init__(self, enabled: bool | None = None):
        if enabled is None:
            enabled = sys.platform.startswith("linux") and os.environ.get("LABTOOL_REPORT_WORKER", "1") != "0"
        self._pool = None
        if enabled:
            import multiprocessing
            _warm()  # imported once here: the forked workers share the loaded modules
            self._pool = multiprocessing.get_context("fork").Pool(workers())

    def map(self, tasks: list[tuple]):
        """Results in task order, each as soon as it and those before it are done."""
        if self._pool is None:
            return map(one_sheet, tasks)
        return self._pool.imap(one_sheet, tasks)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            if exc[0] is not None:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
        return False
