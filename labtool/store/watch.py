"""Watching a folder (the compactor PC's export folder): each new or changed file is imported
on its own, in its own transaction, with one log line; a bad file is reported and skipped
until it changes, and a restart imports nothing twice (a file already in the store is
'already imported', by its sha256).

The folder is polled. A file is taken once its size, modification time and content (sha256)
have stayed the same for a quiet period (``quiet_s``, default :data:`DEFAULT_QUIET_S`), long
enough for a writer that pauses mid-file; they are checked once more right before the file
is read. A poll costs one directory walk and one ``stat`` per file: a file handled before
(imported, refused or already in the store) with the same size and time is not read again.
A log that still ends before its gyration target is stored flagged (``labtool.store.status``).

What the watch cannot read is said once in the log, not skipped in silence: the folder
gone (and back), a subfolder it cannot read, a link to a file outside the folder (never
followed).
"""

from __future__ import annotations

import hashlib
import math
import os
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from labtool.errors import InvalidInput, LabtoolError, NUMBER, Problem, SHOWN_PLACES, terminal_safe
from labtool.importers.tables import TEXT_EXTENSIONS, WORKBOOK_EXTENSIONS
from labtool.store.imports import FileOutcome, import_checked

DEFAULT_INTERVAL_S = 2.0
INTERVAL_RANGE_S = (0.05, 3600.0)
"""Seconds between two looks at the folder (``import --interval``)."""
DEFAULT_QUIET_S = 30.0
QUIET_RANGE_S = (0.0, 86400.0)
"""Seconds a file must stay unchanged before it is read (``import --quiet-period``)."""

_SUFFIXES = tuple(sorted((WORKBOOK_EXTENSIONS | TEXT_EXTENSIONS) - {""}))


def seconds_problem(value: float, low_high: tuple[float, float]) -> str | None:
    """Why ``value`` is no usable number of seconds in ``low_high`` (NaN and infinity are
    not), or None."""
    low, high = low_high
    if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
        return f"{value!r} is not a number of seconds in {low:g}–{high:g}"
    return None


@dataclass
class Scan:
    """One look at a folder: the importable files with their (size, mtime in ns), and a
    sentence for each thing under it that cannot be read or is refused."""

    files: dict[str, tuple[int, int]] = field(default_factory=dict)
    """path (as text: a poll of 5,000 files must not build 5,000 Path objects) -> (size, mtime)."""
    notes: list[str] = field(default_factory=list)


def scan_folder(folder: Path) -> Scan:
    """Workbooks and text files under ``folder`` with their size and time; hidden files and
    Office lock files (``~$…``) left out; links are followed only to files inside the folder.
    Raises OSError when ``folder`` itself cannot be listed."""
    root = os.fspath(folder)
    base = os.path.realpath(root)
    out = Scan()
    stack = [root]
    while stack:
        d = stack.pop()
        try:
            with os.scandir(d) as it:
                entries = list(it)
        except OSError as exc:
            if d is root:
                raise
            out.notes.append(f"{d}: cannot read this folder ({exc.strerror}); its files are not imported")
            continue
        for e in entries:
            if e.name.startswith((".", "~$")):
                continue
            try:
                if e.is_symlink():
                    target = os.path.realpath(e.path)
                    inside = _inside(base, target)
                    if e.is_dir():  # a folder is walked from the folder itself, never through a link
                        if not inside:
                            out.notes.append(f"{e.path}: a link to the folder {target}, outside {root}; not followed")
                        continue
                    if not e.name.lower().endswith(_SUFFIXES):
                        continue
                    if not inside:
                        out.notes.append(f"{e.path}: a link to {target}, outside {root}; not followed, not imported")
                        continue
                elif e.is_dir():
                    stack.append(e.path)
                    continue
                elif not e.name.lower().endswith(_SUFFIXES):
                    continue
                st = e.stat()
            except OSError:
                continue  # gone between listing and now
            if stat.S_ISREG(st.st_mode):
                out.files[e.path] = (st.st_size, st.st_mtime_ns)
    return out


def _inside(base: str, target: str) -> bool:
    try:
        return os.path.commonpath([base, target]) == base
    except ValueError:  # another drive
        return False


def importable_files(folder: Path) -> list[Path]:
    """The files ``import FOLDER`` reads (:func:`scan_folder`), sorted. Raises LabtoolError
    naming each subfolder that cannot be read and each link to a file outside the folder:
    a folder import reads all of it or nothing."""
    scan = scan_folder(folder)
    if scan.notes:
        raise InvalidInput([Problem(str(folder), note) for note in scan.notes])
    return sorted(map(Path, scan.files))


def outcome_line(o: FileOutcome) -> str:
    """The one-line report of an imported file: "FILE: STATUS (KIND): 2 specimen, 1 gmb"
    (control characters of the file name escaped).

    Parameters
    ----------
    o : FileOutcome

    Returns
    -------
    str
    """
    added = ", ".join(f"{v} {k}" for k, v in o.added.items()) or "nothing new"
    extra = "".join(f"; replaced {v} {k}" for k, v in o.replaced.items())
    return terminal_safe(f"{o.file}: {o.status} ({o.kind}): {added}{extra}")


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


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class _Waiting:
    sig: tuple[int, int]
    sha: str
    since: float


class FolderWatch:
    """The state of a watch between polls. ``import_one(path)`` imports one file and returns
    the number of files imported; ``log`` takes one line; ``clock`` gives seconds (monotonic)."""

    def __init__(self, folder: Path, import_one: Callable[[Path], int], log: Callable[[str], None], *,
                 quiet_s: float = DEFAULT_QUIET_S, clock: Callable[[], float] = time.monotonic,
                 stop: threading.Event | None = None):
        self.folder, self.import_one, self.quiet_s, self.clock = Path(folder), import_one, quiet_s, clock
        self.stop = stop or threading.Event()
        """Set: the file being imported is finished, and the poll ends there."""
        self._log = log
        self.handled: dict[str, tuple[int, int]] = {}
        """path -> (size, mtime) of the version last handled (imported, refused or already there)."""
        self.waiting: dict[str, _Waiting] = {}
        """Files seen new or changed, waiting for their quiet period."""
        self.noted: set[str] = set()
        self.gone = False

    def log(self, text: str, stamped: bool = True) -> None:
        """One line of the watch's log, with the time (UTC) unless it continues the line before."""
        self._log(terminal_safe(f"{_now()} {text}" if stamped else text))

    def poll(self) -> int:
        """One look at the folder; returns the number of files imported."""
        try:
            scan = scan_folder(self.folder)
        except OSError as exc:
            if not self.gone:
                what = "is gone" if isinstance(exc, FileNotFoundError) else f"cannot be listed ({exc.strerror})"
                self.log(f"{self.folder}: the folder {what}; waiting for it to come back")
                self.gone = True
            return 0
        if self.gone:
            self.log(f"{self.folder}: the folder is back; watching it again")
            self.gone = False
        for note in scan.notes:
            if note not in self.noted:
                self.log(note)
        self.noted = set(scan.notes)  # a problem that goes away and comes back is said again
        for known in (self.waiting, self.handled):  # a file removed and put back is looked at again
            for path in [p for p in known if p not in scan.files]:
                del known[path]
        imported = 0
        handled = self.handled
        fresh = [path for path, sig in scan.files.items() if handled.get(path) != sig]
        for path in sorted(fresh, key=Path):
            if self.stop.is_set():
                break
            sig = scan.files[path]
            if self._settled(path, sig):
                handled[path] = sig
                del self.waiting[path]
                imported += self.import_one(Path(path))
        return imported

    def _settled(self, path: str, sig: tuple[int, int]) -> bool:
        """Whether ``path`` has kept its size, time and content for the quiet period; the
        checks are made again right before saying yes."""
        now = self.clock()
        w = self.waiting.get(path)
        try:
            if w is None or w.sig != sig:
                self.waiting[path] = _Waiting(sig, _sha256(path), now)
                return False
            if now - w.since < self.quiet_s:
                return False
            st = os.stat(path)
            sha = _sha256(path)
        except OSError:
            self.waiting.pop(path, None)
            return False
        if (st.st_size, st.st_mtime_ns) != sig or sha != w.sha:
            self.waiting[path] = _Waiting((st.st_size, st.st_mtime_ns), sha, now)
            return False
        return True


def watch_folder(folder: Path, open_store: Callable, store_exists: Callable[[], bool], *,
                 log: Callable[[str], None], stop: threading.Event, interval_s: float = DEFAULT_INTERVAL_S,
                 quiet_s: float = DEFAULT_QUIET_S, **options) -> int:
    """Poll ``folder`` every ``interval_s`` seconds until ``stop`` is set; returns the number of
    files imported. A file is read once unchanged for ``quiet_s`` seconds. ``options`` go to
    ``import_checked`` (replace, gmm_d2s, gmb_d2s, command)."""
    for name, value, bounds in (("interval", interval_s, INTERVAL_RANGE_S), ("quiet period", quiet_s, QUIET_RANGE_S)):
        if (msg := seconds_problem(value, bounds)) is not None:
            raise InvalidInput(f"watch: {name} {msg}")
    watch = FolderWatch(folder, lambda path: _import_one(path, open_store, store_exists, watch.log, options), log,
                        quiet_s=quiet_s, stop=stop)
    imported = 0
    watch.log(f"watching {folder} every {interval_s:g} s; a file is read once unchanged for {quiet_s:g} s "
              "(stop with Ctrl+C)")
    while not stop.is_set():
        imported += watch.poll()
        stop.wait(interval_s)
    watch.log(f"stopped watching {folder}; {imported} file{'s' if imported != 1 else ''} imported")
    return imported


def _import_one(path: Path, open_store, store_exists, log: Callable[..., None], options) -> int:
    """Import one file; every line through ``log(text, stamped)``."""
    try:
        outcomes = import_checked(open_store, store_exists(), [path], **options)
    except LabtoolError as exc:
        lines = exc.lines()
        log(f"{path}: refused, nothing written ({len(exc.problems)} problem{'s' if len(exc.problems) != 1 else ''})")
        for line in lines:
            log(f"  {line}", False)
        return 0
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the watch
        log(f"{path}: failed ({type(exc).__name__}: {exc}); nothing written")
        return 0
    count = 0
    for o in outcomes:
        log(outcome_line(o))
        for w in o.warnings + o.replicate:
            log(f"  warning: {w}", False)
        count += o.status == "imported"
    return count
