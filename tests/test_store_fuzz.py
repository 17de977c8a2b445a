"""Hostile and broken files: random and mutated content fed to ``labtool import`` — every
outcome is a clean import or a clean refusal (exit 1, the file named), never a traceback, a
hang or a partial write. Absurd sizes are refused with a clear message before being read."""

from __future__ import annotations

import io
import shutil
import signal
import sqlite3
import subprocess
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, example, given, settings, strategies as st

from conftest import ROOT, SAMPLE, dump_store
from labtool.cli import cli
from labtool.importers import tables
from labtool.store import audit
from labtool.store.db import connect, transaction
from labtool.store.imports import import_files
from labtool.store.maintenance import check

TEMPLATES = ROOT / "templates" / "import"
TEXT_SEEDS = [TEMPLATES / "sgc_log_template.csv", SAMPLE / "paper-3N" / "3N30-4_semicolon.csv",
              SAMPLE / "paper-3N" / "3N50-4_nmax.txt"]
XLSX_SEEDS = [TEMPLATES / "sgc_log_template.xlsx", TEMPLATES / "run_template.xlsx", SAMPLE / "paper-3N" / "run.xlsx"]
EXAMPLE_TIME_LIMIT_S = 20
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
LONG = settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def seed_store(tmp_path_factory) -> Path:
    """A store with the mixes the seed files refer to, but not the template's specimen, so
    that a mutated log is a new specimen (imported or refused on its own merits)."""
    path = tmp_path_factory.mktemp("fuzz") / "seed.db"
    conn = connect(path)
    import_files(conn, [TEMPLATES / "run_template.xlsx", SAMPLE / "paper-3N" / "run.xlsx"], command="seed")
    with transaction(conn):
        audit.record(conn, "delete", "specimen", "EXAMPLE-1", details={"reason": "fuzz seed"})
        audit.record(conn, "delete", "gmb", "EXAMPLE-1", details={"reason": "fuzz seed"})
        conn.execute("DELETE FROM specimens WHERE id = 'EXAMPLE-1'")
    conn.close()
    return path


@contextmanager
def time_limit(seconds: int):
    """A hang fails the example instead of stalling the suite."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"import took more than {seconds} s")
    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def assert_clean_outcome(seed_store: Path, name: str, content: bytes) -> int:
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        db = folder / "store.db"
        shutil.copy(seed_store, db)
        before = dump_store(db)
        path = folder / name
        path.write_bytes(content)
        with time_limit(EXAMPLE_TIME_LIMIT_S):
            result = CliRunner().invoke(cli, ["--db", str(db), "import", str(path)], catch_exceptions=False)
        assert result.exit_code in (0, 1), result.output
        assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
        if result.exit_code == 1:
            lines = result.stderr.strip().splitlines()
            assert lines and any(str(path) in ln for ln in lines), result.stderr
            assert dump_store(db) == before  # a refusal writes nothing
        else:
            conn = sqlite3.connect(db)
            report = check(conn)
            conn.close()
            assert report.ok, [str(p) for p in report.problems]
        return result.exit_code


# ------------------------------------------------------------------------------ mutations

def _mutate(data: bytes, ops: list[tuple[int, int, int, bytes]]) -> bytes:
    """Apply byte-level mutations: (kind, position, length, bytes)."""
    out = bytearray(data)
    for kind, pos, length, blob in ops:
        if not out:
            out.extend(blob)
            continue
        pos %= len(out)
        if kind == 0:  # flip bits
            out[pos] ^= (length % 255) + 1
        elif kind == 1:  # insert
            out[pos:pos] = blob
        elif kind == 2:  # delete a range
            del out[pos:pos + length]
        elif kind == 3:  # truncate
            del out[pos:]
        elif kind == 4:  # duplicate a chunk
            out[pos:pos] = out[pos:pos + length]
        else:  # overwrite
            out[pos:pos + len(blob)] = blob
    return bytes(out)


mutation_ops = st.lists(st.tuples(st.integers(0, 5), st.integers(0, 10**6), st.integers(0, 64),
                                  st.binary(min_size=0, max_size=16)), min_size=1, max_size=6)
# text-level tokens a lab file might really get wrong
tokens = st.sampled_from(["", ",", ";", "\t", "\n", "\r\n", "-1", "0", "1e308", "nan", "inf", "NaN", "9999999",
                          "1,5", "\"", "'", "Gyration", "Height (mm)", "Specimen ID", "Mix ID", "Gmb", "Gmm",
                          "\ufeff", "\x00", "é", "Ω", " " * 40, "=1+1", "#VALUE!", "10000", "10001"])


def _mutate_text(text: str, edits: list[tuple[int, str]]) -> str:
    out = text
    for pos, tok in edits:
        pos %= max(1, len(out))
        cut = pos + (len(out) - pos) % 7  # replace a short span by the token
        out = out[:pos] + tok + out[cut:]
    return out


def _mutate_xlsx_part(data: bytes, ops, which: int) -> bytes:
    """Mutate the bytes of one XML part inside the package (the zip stays valid), so the
    workbook reader itself meets the damage."""
    src = zipfile.ZipFile(io.BytesIO(data))
    names = [n for n in src.namelist() if n.endswith(".xml")]
    target = names[which % len(names)]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            part = src.read(info.filename)
            dst.writestr(info.filename, _mutate(part, ops) if info.filename == target else part)
    return buf.getvalue()


text_case = st.tuples(st.sampled_from(TEXT_SEEDS), st.lists(st.tuples(st.integers(0, 10**5), tokens), min_size=1, max_size=8),
                      st.sampled_from([".csv", ".txt", ".tsv", ".xlsx", ""]))
bytes_case = st.tuples(st.sampled_from(TEXT_SEEDS + XLSX_SEEDS), mutation_ops)
xlsx_case = st.tuples(st.sampled_from(XLSX_SEEDS), mutation_ops, st.integers(0, 100))
random_case = st.one_of(st.binary(max_size=2000), st.text(max_size=2000).map(lambda t: t.encode("utf-8", "surrogatepass")))


def _text_example(seed_store, case):
    src, edits, ext = case
    text = src.read_bytes().decode("cp1252" if "semicolon" in src.name else "utf-8")
    assert_clean_outcome(seed_store, "mutated" + ext, _mutate_text(text, edits).encode("utf-8", "surrogatepass"))


def _bytes_example(seed_store, case):
    src, ops = case
    assert_clean_outcome(seed_store, "mutated" + src.suffix, _mutate(src.read_bytes(), ops))


def _xlsx_example(seed_store, case):
    src, ops, which = case
    assert_clean_outcome(seed_store, "mutated.xlsx", _mutate_xlsx_part(src.read_bytes(), ops, which))


def _random_example(seed_store, content):
    assert_clean_outcome(seed_store, "random.csv", content)


@FAST
@given(case=text_case)
def test_mutated_text_logs(seed_store, case):
    _text_example(seed_store, case)


@FAST
@given(case=bytes_case)
@example(case=(TEMPLATES / "sgc_log_template.xlsx", [(0, 14351, 0, b"")]))  # found by the long run: zlib.error
def test_mutated_bytes_of_sample_files(seed_store, case):
    _bytes_example(seed_store, case)


@FAST
@given(case=xlsx_case)
def test_mutated_workbook_parts(seed_store, case):
    _xlsx_example(seed_store, case)


@FAST
@given(content=random_case)
def test_random_content(seed_store, content):
    _random_example(seed_store, content)


@pytest.mark.slow
@LONG
@given(case=st.one_of(text_case.map(lambda c: ("text", c)), bytes_case.map(lambda c: ("bytes", c)),
                      xlsx_case.map(lambda c: ("xlsx", c)), random_case.map(lambda c: ("random", c))))
def test_fuzz_long_run(seed_store, case):
    kind, c = case
    {"text": _text_example, "bytes": _bytes_example, "xlsx": _xlsx_example, "random": _random_example}[kind](seed_store, c)


def test_the_unmutated_seeds_import(seed_store):
    for src in TEXT_SEEDS[:1] + XLSX_SEEDS[:2]:
        assert assert_clean_outcome(seed_store, "seed" + src.suffix, src.read_bytes()) == 0


# ------------------------------------------------------------------------------ absurd sizes

def _refused(seed_store, path: Path, expected: str, folder: Path | None = None) -> str:
    db = (folder or path.parent) / "limits.db"
    shutil.copy(seed_store, db)
    before = dump_store(db)
    with time_limit(30):
        result = CliRunner().invoke(cli, ["--db", str(db), "import", str(path)], catch_exceptions=False)
    assert result.exit_code == 1, result.output
    assert str(path) in result.stderr and expected in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    assert dump_store(db) == before
    return result.stderr


def test_a_2_gb_file_is_refused_without_being_read(seed_store, tmp_path):
    big = tmp_path / "huge.csv"
    subprocess.run(["truncate", "-s", "2G", str(big)], check=True)  # sparse: no disk used
    err = _refused(seed_store, big, "expected at most 50 MiB")
    assert "2,048 MiB" in err


def test_a_million_gyrations_are_refused(seed_store, tmp_path):
    path = tmp_path / "million.csv"
    head = "Specimen ID,BIG-1\nMix ID,EXAMPLE-MIX\nMass (g),4800\nDiameter (mm),150\n\nGyration,Height (mm)\n"
    path.write_text(head + "".join(f"{n},{130 - n * 1e-5:.5f}\n" for n in range(1_000_000)))
    _refused(seed_store, path, "expected at most 200,000")


def test_too_many_gyrations_within_the_line_limit_are_refused(seed_store, tmp_path):
    path = tmp_path / "many.csv"
    head = "Specimen ID,BIG-2\nMix ID,EXAMPLE-MIX\nMass (g),4800\nDiameter (mm),150\n\nGyration,Height (mm)\n"
    path.write_text(head + "".join(f"{n},{130 - n * 1e-4:.4f}\n" for n in range(20_000)))
    _refused(seed_store, path, "0–10000")


def _zip_bomb(path: Path, mib: int) -> Path:
    """The template workbook with a part of ``mib`` MiB of zeros (packed to ~1/1000)."""
    src = zipfile.ZipFile(TEMPLATES / "sgc_log_template.xlsx")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for info in src.infolist():
            z.writestr(info.filename, src.read(info.filename))
        with z.open("xl/media/padding.bin", "w", force_zip64=True) as f:
            chunk = b"\0" * (1 << 20)
            for _ in range(mib):
                f.write(chunk)
    return path


def test_a_zip_bomb_workbook_is_refused(seed_store, tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "MAX_UNZIPPED_BYTES", 20 * 2**20)  # the same check at a size quick to build
    path = _zip_bomb(tmp_path / "bomb.xlsx", 40)
    assert path.stat().st_size < 1_000_000
    _refused(seed_store, path, "would unpack to 40 MiB; expected at most 20 MiB")


@pytest.mark.slow
def test_a_600_mib_zip_bomb_workbook_is_refused(seed_store, tmp_path):
    path = _zip_bomb(tmp_path / "bomb.xlsx", 600)
    _refused(seed_store, path, "would unpack to 600 MiB; expected at most 500 MiB")


def test_a_zip_whose_sizes_lie_is_refused(seed_store, tmp_path):
    """A package whose directory claims small parts that unpack to much more."""
    path = tmp_path / "liar.xlsx"
    data = bytearray((TEMPLATES / "sgc_log_template.xlsx").read_bytes())
    # shrink every declared uncompressed size in the central directory to 10 bytes
    pos = 0
    while (pos := data.find(b"PK\x01\x02", pos)) != -1:
        data[pos + 24:pos + 28] = (10).to_bytes(4, "little")
        pos += 4
    path.write_bytes(bytes(data))
    _refused(seed_store, path, str(path))


def test_a_text_file_without_line_breaks_is_refused(seed_store, tmp_path):
    path = tmp_path / "oneline.csv"
    path.write_text("Gyration," + "9" * 3_000_000)
    _refused(seed_store, path, "characters long")


def test_a_sheet_with_too_many_rows_is_refused(seed_store, tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "MAX_ROWS", 10)
    _refused(seed_store, TEMPLATES / "sgc_log_template.xlsx", "rows; expected at most 10", folder=tmp_path)


def test_a_folder_or_device_is_refused(seed_store, tmp_path):
    fifo = tmp_path / "pipe.csv"
    import os
    os.mkfifo(fifo)
    _refused(seed_store, fifo, "not a regular file")
