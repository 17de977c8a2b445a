"""The docs are tested: every `labtool CMD --flag` they show exists, docs/api.md's reference
table matches the `Store` signatures, the walk-through's outputs are the ones the code prints
(scripts/docs_outputs.py), and the README's everyday commands run against the demo store."""

from __future__ import annotations

import ast
import difflib
import inspect
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

import labtool
from conftest import ROOT
from labtool.api import Store
from labtool.cli import cli

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PLACEHOLDERS = {"...", "…", "CMD", "COMMAND"}


# ------------------------------------------------------------------------ commands in the docs

def code_texts(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of each piece of code in a Markdown file: the lines of fenced and
    indented blocks (not Python ones) and each inline code span."""
    out, fence, prev_blank = [], None, True
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        stripped = line.strip()
        if stripped.startswith("```"):
            fence = None if fence is not None else (stripped[3:].strip() or "text")
            continue
        if fence is not None:
            if fence != "python":
                out.append((number, line))
        elif line.startswith("    ") and (prev_blank or (out and out[-1][0] == number - 1)):
            out.append((number, line))
        else:
            out += [(number, span) for span in re.findall(r"`([^`]+)`", line)]
        prev_blank = not stripped
    return out


def mentions(text: str) -> list[list[str]]:
    """The argument lists of each `labtool ...` call in a piece of code, up to a shell comment."""
    calls = []
    for part in text.split(";"):
        match = re.search(r"(?<![\w./-])labtool[ \t]+(.*)", part)
        if not match:
            continue
        try:
            words = shlex.split(match.group(1), comments=True)
        except ValueError:  # an unbalanced quote in prose
            words = match.group(1).split("#")[0].split()
        words = [w for word in words for w in word.strip("[]").split("|") if w]
        if words and words[0] not in PLACEHOLDERS:
            calls.append(words)
    return calls


def resolve(words: list[str]) -> tuple[list[str], click.Command, list[str]]:
    """The command path the words name, the command, and the options given to it (checked
    against each level: the group's own options before its subcommand)."""
    ctx = click.Context(cli)
    command, path, problems = cli, [], []
    i = 0
    while i < len(words):
        word = words[i]
        if word.startswith("-") and not re.fullmatch(r"-[\d.]+", word):
            name = word.split("=", 1)[0]
            option = next((p for p in command.params if name in (*p.opts, *p.secondary_opts)), None)
            if option is None and name != "--help":
                problems.append(f"{' '.join(['labtool', *path])}: no option {name}")
            elif option is not None and not option.is_flag and "=" not in word and not option.count:
                i += 1  # its value
        elif isinstance(command, click.Group):
            sub = command.get_command(ctx, word)
            if sub is None:
                if command is cli or not getattr(command, "invoke_without_command", False):
                    problems.append(f"{' '.join(['labtool', *path])}: no command {word!r}")
                    break
            else:
                command, path = sub, [*path, word]
        i += 1
    return path, command, problems


def all_calls() -> list[tuple[str, list[str]]]:
    return [(f"{path.relative_to(ROOT)}:{number}", words)
            for path in DOCS for number, text in code_texts(path) for words in mentions(text)]


def test_the_docs_show_many_commands():
    calls = all_calls()
    named = {tuple(resolve(words)[0]) for _, words in calls}
    assert len(calls) > 100 and {("report",), ("qc",), ("dem", "run"), ("calibrations",)} <= named


def test_every_command_and_option_in_the_docs_exists():
    problems = [f"{where}: {p}  (in: labtool {' '.join(words)})"
                for where, words in all_calls() for p in resolve(words)[2]]
    assert not problems, "\n".join(problems)


def test_the_command_checker_finds_a_wrong_option_and_command():
    assert resolve(["report", "3N50", "--no-such-flag"])[2] == ["labtool report: no option --no-such-flag"]
    assert resolve(["reprot", "3N50"])[2] == ["labtool: no command 'reprot'"]
    assert resolve(["--db", "x.db", "calibrations", "show", "2", "--json"])[2] == []
    assert mentions("labtool backup copy.db; labtool check   # both") == [["backup", "copy.db"], ["check"]]
    assert mentions('labtool import --watch C:/SGC/export [--interval 2] # x --y') == \
        [["import", "--watch", "C:/SGC/export", "--interval", "2"]]


# ------------------------------------------------------------------- docs/api.md's reference

def reference_rows(text: str) -> dict[str, str]:
    """``{name: "(parameters)"}`` for each method the reference table of docs/api.md names:
    every code span in a row's first cell that looks like a call, ``.name(...)`` or
    ``labtool.name(...)``."""
    section = text.split("\n## Reference", 1)[1]
    rows = {}
    for line in section.splitlines():
        if not line.startswith("|") or set(line) <= set("|-: "):
            continue
        first = line.strip("|").split("|")[0]
        for span in re.findall(r"`([^`]+)`", first):
            match = re.fullmatch(r"(?:labtool)?\.(\w+)(\(.*\))", span.strip())
            if match:
                rows[match.group(1)] = match.group(2)
    return rows


def documented_signature(params: str) -> inspect.Signature:
    """The parameters as written in the table, parsed as a Python ``def`` (annotations and
    defaults as written; a default must be a literal)."""
    args = ast.parse(f"def f{params}: pass").body[0].args
    kinds = ([(a, inspect.Parameter.POSITIONAL_OR_KEYWORD) for a in args.posonlyargs + args.args]
             + [(a, inspect.Parameter.KEYWORD_ONLY) for a in args.kwonlyargs])
    defaults = [inspect.Parameter.empty] * (len(args.posonlyargs + args.args) - len(args.defaults)) + args.defaults
    defaults += [inspect.Parameter.empty if d is None else d for d in args.kw_defaults]  # None: no default
    return inspect.Signature([inspect.Parameter(a.arg, kind, default=d if d is inspect.Parameter.empty
                                                else ast.literal_eval(d))
                              for (a, kind), d in zip(kinds, defaults)])


def comparable(sig: inspect.Signature) -> list[tuple]:
    return [(p.name, p.kind, p.default) for p in sig.parameters.values() if p.name != "self"]


def public_methods() -> dict[str, object]:
    return {name: member for name, member in inspect.getmembers(Store, inspect.isfunction)
            if not name.startswith("_")}


def test_api_reference_lists_every_store_method_with_its_signature():
    rows = reference_rows((ROOT / "docs" / "api.md").read_text(encoding="utf-8"))
    assert "open" in rows
    expected = {"open": labtool.open, **public_methods()}
    missing = sorted(set(expected) - set(rows))
    assert not missing, f"docs/api.md's reference table has no row for {missing}"
    assert not set(rows) - set(expected), f"docs/api.md lists methods Store has not: {sorted(set(rows) - set(expected))}"
    wrong = [f".{name}{rows[name]} but the code has {name}{inspect.signature(fn)}"
             for name, fn in expected.items()
             if comparable(documented_signature(rows[name])) != comparable(inspect.signature(fn))]
    assert not wrong, "docs/api.md's reference differs from the code:\n" + "\n".join(wrong)


def test_the_reference_reader_sees_a_changed_default():
    table = "x\n## Reference\n\n| method | returns |\n|---|---|\n| `.curves(mix=None, *, specimen=1)` | x |\n"
    rows = reference_rows(table)
    assert comparable(documented_signature(rows["curves"])) != comparable(inspect.signature(Store.curves))
    assert comparable(documented_signature("(mix=None, *, specimen=None)")) == comparable(inspect.signature(Store.curves))


@pytest.mark.parametrize("spans", ["`.calibrations()` / `.calibration(version=None)`"])
def test_a_row_may_name_two_methods(spans):
    rows = reference_rows(f"\n## Reference\n| {spans} | DataFrame |\n")
    assert rows == {"calibrations": "()", "calibration": "(version=None)"}


# ------------------------------------------------------------- generated outputs and samples

def test_the_walkthrough_outputs_are_what_the_code_prints():
    """docs/api.md's printed outputs are written by scripts/docs_outputs.py: running the
    walk-through again gives the same file."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from docs_outputs import API_MD, render_walkthrough

    text = API_MD.read_text(encoding="utf-8")
    new = render_walkthrough(text)
    diff = "\n".join(difflib.unified_diff(text.splitlines(), new.splitlines(), "docs/api.md", "generated", lineterm=""))
    assert not diff, f"run .venv/bin/python scripts/docs_outputs.py:\n{diff}"


def test_the_shipped_production_sample_is_what_its_script_writes(tmp_path):
    """sample_data/production-9.5 is made by the command in scripts/make_production_logs.py's
    docstring, byte for byte."""
    script = ROOT / "scripts" / "make_production_logs.py"
    (line,) = [line.strip() for line in script.read_text(encoding="utf-8").splitlines()
               if "make_production_logs.py sample_data/production-9.5" in line]
    args = shlex.split(line)[2:]
    assert args[0] == "sample_data/production-9.5"
    subprocess.run([sys.executable, str(script), str(tmp_path / "made"), *args[1:]], check=True)
    shipped = ROOT / args[0]
    files = sorted(p.relative_to(shipped) for p in shipped.rglob("*") if p.is_file())
    assert len(files) == 26 and files == sorted(p.relative_to(tmp_path / "made") for p in (tmp_path / "made").rglob("*") if p.is_file())
    assert all((shipped / f).read_bytes() == (tmp_path / "made" / f).read_bytes() for f in files)


# ----------------------------------------------------------------- the README's everyday use

def everyday_commands() -> list[list[str]]:
    """The argument lists of the lines of the README's "Everyday use" blocks, in order."""
    section = (ROOT / "README.md").read_text(encoding="utf-8").split("\n## Everyday use", 1)[1].split("\n## ", 1)[0]
    return [words for number, line in enumerate(section.splitlines()) if line.startswith("    labtool ")
            for words in mentions(line)]


def browse_url() -> str:
    section = (ROOT / "README.md").read_text(encoding="utf-8").split("\n## Everyday use", 1)[1]
    (line,) = [line for line in section.splitlines() if line.startswith("    labtool browse")]
    return re.search(r"http://\S+", line).group(0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _started(args: list[str], env: dict, cwd: Path, ready: str) -> tuple[subprocess.Popen, str]:
    """labtool ARGS in its own process, and the first line it printed with ``ready`` in it."""
    proc = subprocess.Popen([sys.executable, "-m", "labtool.cli", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines = []
    for line in proc.stdout:  # ends when the process does
        lines.append(line)
        if ready in line:
            return proc, line
    raise AssertionError(f"labtool {' '.join(args)} ended ({proc.wait()}) before saying {ready!r}:\n{''.join(lines)}")


def _listening(port: int, proc: subprocess.Popen, timeout_s: float = 120) -> None:
    """Wait until something accepts connections on the port (polling it), or fail."""
    deadline = time.monotonic() + timeout_s
    while True:
        assert proc.poll() is None, "labtool browse ended"
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            assert time.monotonic() < deadline, f"nothing listens on port {port}"
            time.sleep(0.1)  # the next poll


def test_everyday_use_runs_against_the_demo_store(demo_store, tmp_path, monkeypatch):
    """Each line of the README's "Everyday use", in order, in a folder holding the demo's
    store at out/demo.db (LABTOOL_DB) and the repository's sample_data/."""
    (tmp_path / "out").mkdir()
    shutil.copy(demo_store, tmp_path / "out" / "demo.db")
    (tmp_path / "sample_data").symlink_to(ROOT / "sample_data")
    (tmp_path / "export").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LABTOOL_DB", "out/demo.db")
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    commands = everyday_commands()
    assert ["qc", "PLANT-9.5", "--from", "2026-05-01"] in commands and not any(c[0] == "dem" for c in commands)
    ran = []
    for words in commands:
        if words[:2] == ["import", "--watch"]:
            proc, _ = _started(words, env, tmp_path, "watching")
            proc.send_signal(signal.SIGINT)  # Ctrl+C
            assert proc.wait(timeout=60) == 0
        elif words[0] == "browse":
            port = free_port()
            proc, line = _started([*words, "--port", str(port)], env, tmp_path, "read-only on http")
            try:
                url = browse_url().replace(":8001/", f":{port}/")
                assert re.search(r"http://\S+", line).group(0) + "/curves" == url, line  # what browse says
                _listening(port, proc)
                with urllib.request.urlopen(url, timeout=60) as response:
                    assert response.status == 200 and "<title>demo: curves: " in response.read().decode()
            finally:
                proc.terminate()
                proc.wait(timeout=60)
        else:
            result = CliRunner().invoke(cli, words, catch_exceptions=False)
            assert result.exit_code == 0, f"labtool {' '.join(words)}: exit {result.exit_code}\n{result.output}"
        ran.append(words[0])
    # what the lines left: the sheets and the workbook, a restored specimen, the backup
    assert {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.pdf")} == \
        {"3N50.pdf", "sheets/3N50.pdf", "plain/3N50.pdf", "full/3N50.pdf", "3N50D.pdf"}
    assert (tmp_path / "3N50.xlsx").is_file() and (tmp_path / "copy.db").is_file()
    assert len(ran) == len(commands) > 25
