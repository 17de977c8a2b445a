"""Writing output files (sheets, workbooks, backups) without ever destroying data.

Every file labtool writes goes through :class:`OutputFile`:

- The store and its ``-wal``, ``-shm`` and ``-journal`` files are never a target, with or
  without ``--force`` (writing over them destroys the store and its audit trail).
- An existing file is replaced only with ``--force``, and only when it is labtool's own
  output of the same kind (a sheet over a sheet, a workbook over an exported workbook, a
  backup over an SQLite file); a lab's input workbook or any other file is never replaced.
- The content goes to a hidden temporary file ``.NAME.partial-PID`` in the target's folder,
  is synced, and only then takes the name (a rename), so a crash, a kill or a full disk
  never leaves a half-written file under the name asked for, nor damages the old file.
- A failure to write (disk full, read-only folder, disk error) is one line naming the file.
- Temporary files left by a run that was killed (``kill -9``: its process is gone) are
  removed by the next write into the same folder; SIGTERM and Ctrl-C remove their own.
"""

from __future__ import annotations

import errno
import glob
import os
import signal
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Literal

from labtool.errors import InvalidInput, LabtoolError, Problem

STORE_SIDE_SUFFIXES = ("", "-wal", "-shm", "-journal")
"""The store file and the files SQLite keeps beside it."""
PARTIAL_MARK = ".partial-"

SQLITE_HEADER = b"SQLite format 3\x00"
PDF_MARK = b"/ID [(labtool-report)"
"""The fixed PDF identifier every labtool sheet carries in its trailer."""
HTML_MARK = b'<meta name="generator" content="labtool">'
XLSX_MARK = b"<cp:keywords>labtool export</cp:keywords>"
"""Keywords of every workbook ``labtool export`` writes (docProps/core.xml)."""

KIND_NAMES = {"pdf": "PDF sheet", "html": "HTML sheet", "xlsx": "exported workbook", "backup": "backup"}
_ARTICLE = {"pdf": "a", "html": "an", "xlsx": "an", "backup": "a"}


# ---------------------------------------------------------------------- what a file is

def _head_tail(path: Path, n: int = 4096) -> tuple[bytes, bytes]:
    with open(path, "rb") as f:
        head = f.read(n)
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - n))
        return head, f.read(n)


def _is_labtool_xlsx(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            info = zf.getinfo("docProps/core.xml")
            if info.file_size > 65536:
                return False
            return XLSX_MARK in zf.read(info)
    except (OSError, KeyError, zipfile.BadZipFile, ValueError, RuntimeError, EOFError):
        return False


def is_labtool_output(path: Path, kind: str) -> bool:
    """Whether the existing file at ``path`` is labtool's own output of ``kind``."""
    try:
        head, tail = _head_tail(path)
    except OSError:
        return False
    if kind == "pdf":
        return head.startswith(b"%PDF-") and PDF_MARK in tail
    if kind == "html":
        return HTML_MARK in head
    if kind == "xlsx":
        return head.startswith(b"PK\x03\x04") and _is_labtool_xlsx(path)
    if kind == "backup":
        return head.startswith(SQLITE_HEADER)
    raise ValueError(f"unknown output kind {kind!r}")


# ---------------------------------------------------------------------- the store's files

def store_files(store: str | os.PathLike | None) -> list[Path]:
    """The store and the names SQLite uses beside it (whether they exist or not)."""
    if not store or str(store) in (":memory:", "store"):
        return []
    base = str(Path(store))
    return [Path(base + suffix) for suffix in STORE_SIDE_SUFFIXES]


def store_file_role(target: Path, store: str | os.PathLike | None) -> str | None:
    """Which of the store's files ``target`` names ('the store itself', "the store's -wal
    file", ...), by name, through a symlink or as a hard link; None when none."""
    resolved = Path(os.path.realpath(target))
    for suffix, side in zip(STORE_SIDE_SUFFIXES, store_files(store)):
        same = Path(os.path.realpath(side)) == resolved
        if not same:
            try:
                same = target.exists() and side.exists() and os.path.samefile(target, side)
            except OSError:
                same = False
        if same:
            return "the store itself" if not suffix else f"the store's {suffix} file"
    return None


def check_target(target: Path, kind: str, *, force: bool, store: str | os.PathLike | None) -> None:
    """Refuse a target that is the store, a folder, or an existing file without ``force`` or
    that is not labtool's own output of ``kind``."""
    what = KIND_NAMES[kind]
    a_what = f"{_ARTICLE[kind]} {what}"
    role = store_file_role(target, store)
    if role is not None:
        raise InvalidInput([Problem(str(target), f"is {role} ({store}); expected another file name for the {what} "
                                    "(the store and its -wal/-shm files are never written over, even with --force)")])
    if target.is_dir():
        raise InvalidInput([Problem(str(target), f"is a folder; expected a file name for the {what}")])
    if not target.exists() and not target.is_symlink():
        return
    if not force:
        raise InvalidInput([Problem(str(target), f"already exists; expected a new file name (or --force to replace "
                                    f"{a_what} labtool wrote)")])
    if not target.is_file() or not is_labtool_output(target, kind):
        raise InvalidInput([Problem(str(target), f"already exists and is not {a_what} written by labtool; expected a new "
                                    "file name (labtool never replaces other files, even with --force)")])


# ---------------------------------------------------------------------- temporary files

def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True
    return True


def partial_name(target: Path) -> Path:
    return target.with_name(f".{target.name}{PARTIAL_MARK}{os.getpid()}")


def sweep_partials(target: Path) -> list[Path]:
    """Remove ``.NAME.partial-PID`` files (and their -journal) of ``target`` whose process
    is gone (a write killed with kill -9). Returns what was removed."""
    removed = []
    pattern = str(target.with_name(f".{glob.escape(target.name)}{PARTIAL_MARK}*"))
    for leftover in glob.glob(pattern):
        tail = leftover.rsplit(PARTIAL_MARK, 1)[1]
        pid_text = tail.removesuffix("-journal")
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        try:
            os.unlink(leftover)
            removed.append(Path(leftover))
        except OSError:
            pass
    return removed


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_error(target: Path, exc: OSError, what: str) -> LabtoolError:
    """One line for a failed write: disk full, read-only, or a disk error."""
    folder = os.path.abspath(target.parent)
    code = getattr(exc, "errno", None)
    if code in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        hint = f"the disk holding {folder} is full; expected free space"
    elif code in (errno.EACCES, errno.EPERM, errno.EROFS):
        hint = f"the folder {folder} is not writable; expected write permission"
    elif code == errno.EIO:
        hint = "the disk reported an I/O error; expected a working disk"
    else:
        hint = "expected a writable folder with free space"
    return LabtoolError([Problem(str(target), f"cannot write the {what} ({exc.strerror or exc}); {hint} "
                                 "(nothing was written under this name)")])


@contextmanager
def removed_on_terminate() -> Iterator[None]:
    """SIGTERM and SIGHUP end the command like Ctrl-C (unwinding, so temporary files are
    removed and transactions rolled back) instead of stopping it where it stands."""
    def stop(signum, frame):
        raise SystemExit(128 + signum)

    saved = {}
    try:
        for sig in (signal.SIGTERM, signal.SIGHUP):
            saved[sig] = signal.signal(sig, stop)
    except (ValueError, AttributeError):  # not the main thread, or no such signal here
        pass
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


class OutputFile:
    """One output file: checked at creation, written to :attr:`tmp` by the caller, then
    :meth:`commit` gives it its name (or :meth:`discard` drops it).

    >>> out = OutputFile(Path("3N50.pdf"), "pdf", force=False, store="labtool.db")
    >>> write_pdf_to(out.tmp); out.commit()
    """

    def __init__(self, target: Path, kind: str, *, force: bool = False, store: str | os.PathLike | None = None):
        self.target = Path(target)
        self.kind = kind
        self.force = force
        self.what = KIND_NAMES[kind]
        check_target(self.target, kind, force=force, store=store)
        if not self.target.parent.is_dir():
            raise InvalidInput([Problem(str(self.target), f"folder {self.target.parent} does not exist; "
                                        f"expected an existing folder for the {self.what}")])
        sweep_partials(self.target)
        self.tmp = partial_name(self.target)

    def commit(self) -> Path:
        """Sync the temporary file and give it the target's name. Without ``force`` the
        name is taken only if it is still free (another process may have written it)."""
        try:
            _fsync(self.tmp)
            if self.force:
                os.replace(self.tmp, self.target)
            else:
                try:
                    os.link(self.tmp, self.target)  # fails if the name appeared meanwhile
                except FileExistsError:
                    raise InvalidInput([Problem(str(self.target), "already exists (written meanwhile); expected a new "
                                                f"file name (or --force to replace a {self.what} labtool wrote)")]) from None
                except OSError as exc:
                    if exc.errno in (errno.ENOSPC, errno.EIO, errno.EROFS, errno.EACCES):
                        raise
                    if self.target.exists():  # a file system without hard links
                        raise InvalidInput([Problem(str(self.target), "already exists; expected a new file name")]) from None
                    os.replace(self.tmp, self.target)
            fsync_dir(self.target.parent)
        except OSError as exc:
            raise write_error(self.target, exc, self.what) from exc
        finally:
            self.discard()
        return self.target

    def discard(self) -> None:
        """Remove the temporary file (and an SQLite journal beside it), if any."""
        for leftover in (self.tmp, self.tmp.with_name(self.tmp.name + "-journal")):
            try:
                leftover.unlink()
            except OSError:
                pass

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        if exc_type is None:
            self.commit()
            return False
        self.discard()
        if isinstance(exc, OSError):
            raise write_error(self.target, exc, self.what) from exc
        return False
