"""Watching a folder (the compactor PC's export folder): each new or changed file is imported
on its own, in its own transaction, with one log line; a bad file is reported and skipped
until it changes, and a restart imports nothing twice (a file already in the store is
'already imported', by its sha256).

The folder is polled: a file is taken once its size and modification time are the same at two
polls in a row, so that a file still being written is not read half-way.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

from labtool.errors import NUMBER, SHOWN_PLACES, LabtoolError
from labtool.importers.tables import TEXT_EXTENSIONS, WORKBOOK_EXTENSIONS
from labtool.store.imports import FileOutcome, import_checked


def importable_files(folder: Path) -> list[Path]:
    """Workbooks and text files under ``folder``, sorted; hidden files and Office lock files
    (``~$…``) left out."""
    return sorted(q for q in Path(folder).rglob("*") if q.is_file() and not q.name.startswith((".", "~$"))
                  and q.suffix.lower() in (WORKBOOK_EXTENSIONS | TEXT_EXTENSIONS) - {""})


def outcome_line(o: FileOutcome) -> str:
    """The one-line report of an imported file: "FILE: STATUS (KIND): 2 specimen, 1 gmb".

    Parameters
    ----------
    o : FileOutcome

    Returns
    -------
    str
    """
    added = ", ".join(f"{v} {k}" for k, v in o.added.items()) or "nothing new"
    extra = "".join(f"; replaced {v} {k}" for k, v in o.replaced.items())
    return f"{o.file}: {o.status} ({o.kind}): {added}{extra}"


def warning_lines(outcomes: list[FileOutcome]) -> list[str]:
    """The warnings of an import, each kind once: a warning that repeats in other files (the
    same message but for its numbers and place) is given for the first file, with the count
    and the next few files (``labtool.errors.fold_repeats`` already folded repeats within a file)."""
    groups: dict[str, dict[str, list[str]]] = {}  # message with its numbers blanked -> file -> its warnings
    for o in outcomes:
        for w in o.warnings:
            rest = w[len(o.file):] if w.startswith(o.file) else w
            groups.setdefault(NUMBER.sub("#", rest), {}).setdefault(o.file, []).append(w)
    lines = []
    for by_file in groups.values():
        first, *others = by_file
        shown = ", ".join(others[:SHOWN_PLACES]) + (f" and {len(others) - SHOWN_PLACES} more" if len(others) > SHOWN_PLACES else "")
        own = by_file[first]  # the first file's own warnings (several mixes, say) each keep their line
        lines.append(own[0] + (f" [{len(by_file)} files: also {shown}]" if others else ""))
        lines.extend(own[1:])
    return lines + [w for o in outcomes for w in o.replicate]


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def watch_folder(folder: Path, open_store: Callable, store_exists: Callable[[], bool], *,
                 log: Callable[[str], None], stop: threading.Event, interval_s: float = 2.0,
                 **options) -> int:
    """Poll ``folder`` every ``interval_s`` seconds until ``stop`` is set; returns the number of
    files imported. ``options`` go to ``import_checked`` (replace, gmm_d2s, gmb_d2s, command)."""
    handled: dict[Path, tuple[int, int]] = {}
    """path -> (size, mtime) of the version last handled (imported, refused or already there)."""
    waiting: dict[Path, tuple[int, int]] = {}
    """path -> (size, mtime) at the last poll, for files not yet seen unchanged twice."""
    imported = 0
    log(f"{_now()} watching {folder} every {interval_s:g} s (stop with Ctrl+C)")
    while not stop.is_set():
        try:
            files = importable_files(folder)
        except OSError as exc:
            log(f"{_now()} {folder}: cannot list the folder ({exc.strerror}); trying again")
            files = []
        for path in files:
            if stop.is_set():
                break
            try:
                st = path.stat()
            except OSError:
                continue  # gone between listing and now
            sig = (st.st_size, st.st_mtime_ns)
            if handled.get(path) == sig:
                continue
            if waiting.get(path) != sig:
                waiting[path] = sig
                continue
            del waiting[path]
            handled[path] = sig
            imported += _import_one(path, open_store, store_exists, log, options)
        stop.wait(interval_s)
    log(f"{_now()} stopped watching {folder}; {imported} file{'s' if imported != 1 else ''} imported")
    return imported


def _import_one(path: Path, open_store, store_exists, log, options) -> int:
    try:
        outcomes = import_checked(open_store, store_exists(), [path], **options)
    except LabtoolError as exc:
        lines = exc.lines()
        log(f"{_now()} {path}: refused, nothing written ({len(exc.problems)} problem{'s' if len(exc.problems) != 1 else ''})")
        for line in lines:
            log(f"  {line}")
        return 0
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the watch
        log(f"{_now()} {path}: failed ({type(exc).__name__}: {exc}); nothing written")
        return 0
    count = 0
    for o in outcomes:
        log(f"{_now()} {outcome_line(o)}")
        for w in o.warnings + o.replicate:
            log(f"  warning: {w}")
        count += o.status == "imported"
    return count
