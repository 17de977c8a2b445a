"""Hostile inputs to the sheet, the criteria sets and the design workflow: each refused with
one line naming the file and the key (or drawn safely), never an internal error."""

from __future__ import annotations

import json

import pytest

from conftest import PAPER_RUN
from labtool.volumetrics import CriteriaError, check_values, load_criteria

# ---- criteria numbers: one validation point -------------------------------------------------

HEAD = 'name = "lab"\nversion = "1"\nsource = "test"\nextends = "aashto-m323"\n'


def _criteria(tmp_path, body: str, name: str = "lab.toml"):
    path = tmp_path / name
    path.write_text(HEAD + body, encoding="utf-8")
    return path


@pytest.mark.parametrize("body, message", [
    ("[pct_gmm]\nndes_tolerance = inf\n", "[pct_gmm] ndes_tolerance = inf: expected a finite number from 0 to 10 %Gmm"),
    ("[pct_gmm]\nndes_tolerance = nan\n", "[pct_gmm] ndes_tolerance = nan: expected a finite number from 0 to 10"),
    ("[pct_gmm]\nndes_target = nan\n", "[pct_gmm] ndes_target = nan: expected a finite number from 50 to 100 %Gmm"),
    ("[pct_gmm]\nndes_tolerance = -1.0\n", "[pct_gmm] ndes_tolerance = -1.0: expected"),
    ("[pct_gmm]\nndes_target = \"96\"\n", "[pct_gmm] ndes_target = '96': expected a finite number"),
    ("[pct_gmm]\nnmax_max = 1e300\n", "[pct_gmm] nmax_max = 1e+300: expected"),
    ("pct_gmm = 5\n", "pct_gmm is not a table"),
    ("[dust_proportion]\nmin = 1.4\nmax = 0.6\n", "[dust_proportion] min = 1.4 is above max = 0.6"),
    ("[[gyration]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nnini = 7\nndes = 6.5\nnmax = 10\n",
     "[[gyration]] row 1 ndes = 6.5: expected a whole number from 1 to 1000 gyrations"),
    ("[[gyration]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nnini = 70\nndes = 60\nnmax = 100\n",
     "[[gyration]] row 1 nini = 70 is not below ndes = 60"),
    ("[[gyration]]\ntraffic_min_mesal = nan\ntraffic_max_mesal = inf\nnini = 7\nndes = 60\nnmax = 100\n",
     "[[gyration]] row 1 traffic_min_mesal = nan"),
    ("[[vma_min]]\nnmas_mm = 9.5\nmin_pct = inf\n", "[[vma_min]] row 1 min_pct = inf"),
    ("[[vfa]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nmin_pct = 80.0\nmax_pct = 70.0\n",
     "[[vfa]] row 1 min_pct = 80.0 is above max_pct = 70.0"),
    ("[[vfa_exception]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nmin_pct = 60.0\n",
     "[[vfa_exception]] row 1 lacks 'nmas_mm'"),
    ("gyration = 5\n", "gyration is not a list of tables"),
    ("[[tolerance]]\nquantity = \"va\"\ntarget = \"jmf\"\nminus = nan\nplus = 1.0\n",
     "[[tolerance]] row 1 minus = nan: expected a number from 0 to 100"),
    ("[jmf.\"M1\"]\nva = inf\n", "[jmf.'M1'] va = inf: expected a finite number"),
])
def test_criteria_values_outside_their_range_are_refused_naming_file_and_key(tmp_path, body, message):
    path = _criteria(tmp_path, body)
    with pytest.raises(CriteriaError) as info:
        load_criteria(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_deeply_nested_criteria_toml_is_a_clear_error(tmp_path):
    path = _criteria(tmp_path, "x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(CriteriaError, match="nested too deeply to read"):
        load_criteria(path)


def test_binary_criteria_file_is_a_clear_error(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"name = \"\xff\xfe\"\n")
    with pytest.raises(CriteriaError, match="not UTF-8 text"):
        load_criteria(path)


def test_valid_lab_set_still_checks_by_hand(tmp_path):
    """A set that moves the Ndes band: 96.5 +/- 0.5 gives [96.0, 97.0] (unrounded values)."""
    crit = load_criteria(_criteria(tmp_path, "[pct_gmm]\nndes_target = 96.5\nndes_tolerance = 0.5\n"))
    levels = crit.levels(ndes=100)
    checks = {c["name"]: c for c in check_values({"pct_gmm_ndes": 95.99}, crit, levels, 9.5)}
    assert (checks["pct_gmm_ndes"]["min"], checks["pct_gmm_ndes"]["max"]) == (96.0, 97.0)
    assert checks["pct_gmm_ndes"]["pass"] is False
    assert check_values({"pct_gmm_ndes": 96.0}, crit, levels, 9.5)[1]["pass"] is True


@pytest.mark.parametrize("command", [["volumetrics", "3N50", "--json"], ["report", "3N50", "--format", "html"]])
def test_cli_refuses_an_infinite_tolerance_with_one_line(run, tmp_path, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run("import", PAPER_RUN)
    path = _criteria(tmp_path, "[pct_gmm]\nndes_tolerance = inf\n")
    result = run(*command, "--criteria", path, expect=1)
    assert result.stdout == ""
    assert result.stderr.strip().splitlines() == [
        f"labtool: {path}: [pct_gmm] ndes_tolerance = inf: expected a finite number from 0 to 10 %Gmm "
        "(docs/volumetrics.md, criteria sets)"]
    assert not list(tmp_path.glob("*.html"))


def test_cli_json_of_a_valid_set_has_no_nan(run, tmp_path):
    run("import", PAPER_RUN)
    path = _criteria(tmp_path, "[pct_gmm]\nndes_tolerance = 0.5\n")
    out = run("volumetrics", "3N50", "--json", "--criteria", path).stdout
    assert "NaN" not in out and "Infinity" not in out
    json.loads(out)


# ---- design: extrapolation bounded ---------------------------------------------------------

from labtool.design.series import MAX_EXTRAPOLATION_PB_PCT, solve_optimum  # noqa: E402
from labtool.errors import LabtoolError  # noqa: E402

DESIGN = PAPER_RUN.parent.parent / "design-3N50" / "trials.xlsx"


def _linear(pb, va):
    import numpy as np
    return {"kind": "linear", "pb_pct": list(pb), "values": list(va), "coefficients": np.polyfit(pb, va, 1).tolist()}


def test_extrapolation_is_read_up_to_its_limit():
    """Va falls 0.3 % per 0.5 % Pb from 4.6 % at Pb 5.0: Va = 4 % at Pb 6.0, exactly
    MAX_EXTRAPOLATION_PB_PCT beyond the last trial (5.5)."""
    assert MAX_EXTRAPOLATION_PB_PCT == 0.5
    pb, extrapolated = solve_optimum(_linear([5.0, 5.5], [4.6, 4.3]), 4.0, extrapolate=True)
    assert pb == pytest.approx(6.0, abs=1e-9) and extrapolated


@pytest.mark.parametrize("va, where", [([4.7, 4.45], "at Pb 6.4 %, 0.9 % beyond"),
                                       ([3.0, 3.0 + 1e-15], "beyond the trials' Pb 5-5.5 %")])
def test_extrapolation_past_its_limit_is_refused(va, where):
    """A slope of -0.5 % Va per % Pb from 4.45 % at Pb 5.5 reaches 4 % at Pb 6.4 (0.9 beyond);
    a flat fit (the 5.2e14 % Pb optimum) is refused the same way."""
    with pytest.raises(LabtoolError) as info:
        solve_optimum(_linear([5.0, 5.5], va), 4.0, extrapolate=True)
    message = info.value.problems[0].message
    assert where in message and "at most 0.5 % of Pb beyond the trials" in message


def test_design_cli_refuses_a_far_extrapolation_and_keeps_a_near_one(run):
    import numpy as np
    run("import", DESIGN)
    far = run("design", "3N50D", "--target-va", "1", "--extrapolate", expect=1)
    assert "beyond the trials' Pb 5-6.5 %" in far.stderr and "expected a trial at higher Pb" in far.stderr
    near = json.loads(run("design", "3N50D", "--target-va", "2", "--extrapolate", "--json").stdout)
    fit = near["fits"]["va"]
    c = np.polyfit(fit["pb_pct"], fit["values"], 2)
    c[-1] -= 2.0
    expected = min((r.real for r in np.roots(c) if abs(r.imag) < 1e-9), key=lambda r: abs(r - 5.75))
    assert near["optimum_pb"] == pytest.approx(expected, abs=1e-9)
    assert 6.5 < near["optimum_pb"] <= 6.5 + MAX_EXTRAPOLATION_PB_PCT and near["extrapolated"] is True


# ---- the sheet: laboratory details, logo content, what the renderer may load ---------------

import base64  # noqa: E402
import os  # noqa: E402
import struct  # noqa: E402
import zlib  # noqa: E402

from labtool.report.config import MAX_NAME_CHARS, load_lab  # noqa: E402

SAFE_SVG = ('<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="100" height="40">'
            '<defs><linearGradient id="g"><stop offset="0" stop-color="red"/></linearGradient>'
            '<rect id="r" width="10" height="10"/></defs>'
            '<rect x="80" width="20" height="20" fill="url(#g)"/><use xlink:href="#r" x="5"/></svg>')


def _lab(tmp_path, logo_name=None, logo_bytes=None, body=""):
    if logo_bytes is not None:
        (tmp_path / logo_name).write_bytes(logo_bytes)
    text = "[lab]\n" + body + (f'logo = "{logo_name}"\n' if logo_name else "")
    config = tmp_path / "labtool.toml"
    config.write_text(text, encoding="utf-8")
    return config


def _png(width: int, height: int, rows: bytes | None = None) -> bytes:
    """A PNG by hand: signature, IHDR (8-bit greyscale), one IDAT, IEND."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    raw = rows if rows is not None else zlib.compress(b"".join(b"\0" + b"\x80" * width for _ in range(height)))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", raw) + chunk(b"IEND", b""))


def _refused(config, fragment):
    from labtool.errors import LabtoolError
    with pytest.raises(LabtoolError) as info:
        load_lab(config)
    line = info.value.lines()[0]
    assert str(config) in line and fragment in line, line


@pytest.mark.parametrize("svg, fragment", [
    ('<svg xmlns="http://www.w3.org/2000/svg"><image href="file:///etc/hostname" width="9" height="9"/></svg>',
     "an SVG with <image>"),
    ('<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink">'
     '<a xlink:href="http://127.0.0.1:9/"><rect width="9" height="9"/></a></svg>',
     "an SVG that references 'http://127.0.0.1:9/'"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><rect width="9" height="9" fill="url(file:///dev/zero)"/></svg>',
     "whose fill loads"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><style>@import "http://x/a.css";</style></svg>', "whose style loads"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><style>rect { fill: url("http://x/p.png") }</style></svg>',
     "whose style loads"),
    ('<!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa">]><svg xmlns="http://www.w3.org/2000/svg"><text>&a;</text></svg>',
     "DOCTYPE or entities"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><foreignObject><p>x</p></foreignObject></svg>', "<foreignObject>"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><script>x</script></svg>', "<script>"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><rect onload="x()"/></svg>', "event attribute onload"),
    ('<svg xmlns="http://www.w3.org/2000/svg"><rect', "not a well-formed SVG"),
    ('<html><body/></html>', "the root element is <html>"),
])
def test_svg_logo_that_reaches_outside_itself_is_refused(tmp_path, svg, fragment):
    _refused(_lab(tmp_path, "logo.svg", svg.encode()), fragment)


def test_svg_use_bomb_and_loop_are_refused(tmp_path):
    """Ten levels of ten <use> each draw 10**10 elements from a 1 kB file."""
    levels = ['<rect id="l0" width="1" height="1"/>'] + [
        f'<g id="l{k}">' + f'<use href="#l{k - 1}"/>' * 10 + "</g>" for k in range(1, 11)]
    bomb = '<svg xmlns="http://www.w3.org/2000/svg"><defs>' + "".join(levels) + '</defs><use href="#l10"/></svg>'
    _refused(_lab(tmp_path, "bomb.svg", bomb.encode()), "more than 20000 elements")
    loop = ('<svg xmlns="http://www.w3.org/2000/svg"><g id="a"><use href="#b"/></g>'
            '<g id="b"><use href="#a"/></g></svg>')
    _refused(_lab(tmp_path, "loop.svg", loop.encode()), "more than 20000 elements")


def test_safe_svg_logo_is_kept_as_given(tmp_path):
    lab = load_lab(_lab(tmp_path, "logo.svg", SAFE_SVG.encode(), 'name = "Lab"\n'))
    assert lab["logo_uri"] == "data:image/svg+xml;base64," + base64.b64encode(SAFE_SVG.encode()).decode()
    assert lab["warnings"] == []


def test_logo_must_be_a_regular_file(tmp_path):
    os.mkfifo(tmp_path / "fifo.png")
    _refused(_lab(tmp_path, "fifo.png"), "the logo is not a regular file")
    (tmp_path / "folder.png").mkdir()
    _refused(_lab(tmp_path, "folder.png"), "the logo is not a regular file")


def test_logo_size_is_checked_before_it_is_read(tmp_path):
    import tracemalloc

    big = tmp_path / "big.png"
    with open(big, "wb") as fh:
        fh.truncate(50_000_000)  # sparse: 50 MB long, nothing on disk
    config = _lab(tmp_path, "big.png")
    tracemalloc.start()
    try:
        _refused(config, "the logo is 50000 kB; expected at most 2000 kB")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000


def test_png_pixel_count_is_bounded_before_decoding(tmp_path):
    """A 20000 x 20000 PNG header (400 megapixels, 400 MB decoded) in a file of a few bytes."""
    _refused(_lab(tmp_path, "bomb.png", _png(20000, 20000, rows=zlib.compress(b"\0" * 1000))),
             "20000 x 20000 pixels; expected at most 16 megapixels")


def test_jpeg_pixel_count_is_read_from_its_frame_header(tmp_path):
    from io import BytesIO

    from PIL import Image
    buf = BytesIO()
    Image.new("RGB", (30, 20), (10, 20, 30)).save(buf, "JPEG")
    data = bytearray(buf.getvalue())
    sof = next(i for i in range(2, len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xC0)
    assert struct.unpack(">HH", data[sof + 5:sof + 9]) == (20, 30)
    data[sof + 5:sof + 9] = struct.pack(">HH", 60000, 60000)
    _refused(_lab(tmp_path, "bomb.jpg", bytes(data)), "60000 x 60000 pixels")
    assert load_lab(_lab(tmp_path, "ok.jpg", buf.getvalue()))["logo_uri"].startswith("data:image/jpeg;base64,")


@pytest.mark.parametrize("name, content, fragment", [
    ("text.png", b"hello, not an image", "not a PNG image"),
    ("text.jpg", b"hello, not an image", "not a JPEG image"),
])
def test_logo_content_must_match_its_name(tmp_path, name, content, fragment):
    _refused(_lab(tmp_path, name, content), fragment)


def test_undrawable_logo_gives_a_warning_and_no_logo(tmp_path):
    config = _lab(tmp_path, "broken.png", _png(10, 10, rows=b"not zlib data"), 'name = "Lab"\n')
    lab = load_lab(config)
    assert lab["logo_uri"] is None and lab["name"] == "Lab"
    assert len(lab["warnings"]) == 1
    assert lab["warnings"][0].startswith(f"{config}: [lab] logo broken.png cannot be drawn (")
    assert lab["warnings"][0].endswith("); the sheet has no logo")


def test_lab_name_length_is_limited(tmp_path):
    assert MAX_NAME_CHARS == 120
    ok = "L" * 120
    assert load_lab(_lab(tmp_path, body=f'name = "{ok}"\n'))["name"] == ok
    _refused(_lab(tmp_path, body=f'name = "{ok}x"\n'), "the laboratory name is 121 characters; expected at most 120")
    from labtool.errors import LabtoolError
    with pytest.raises(LabtoolError, match="--lab: the laboratory name is 5000000 characters"):
        load_lab(None, "x" * 5_000_000)
    _refused(_lab(tmp_path, body='address = "' + "\\n".join(["a"] * 7) + '"\n'), "[lab] address is too long")


def test_config_file_size_is_limited(tmp_path):
    config = tmp_path / "labtool.toml"
    config.write_text("[lab]\n" + "# padding\n" * 7000, encoding="utf-8")
    _refused(config, "the configuration is 70 kB; expected at most 64 kB")


def test_report_prints_the_undrawable_logo_warning_and_writes_the_sheet(run, tmp_path, db_path):
    run("import", PAPER_RUN)
    _lab(db_path.parent, "broken.png", _png(10, 10, rows=b"not zlib data"), 'name = "County Lab"\n')
    out = tmp_path / "s.html"
    result = run("report", "3N50", "--format", "html", "-o", out)
    assert "warning: " in result.stderr and "[lab] logo broken.png cannot be drawn" in result.stderr
    html = out.read_text(encoding="utf-8")
    assert "County Lab" in html and 'class="lab-logo"' not in html


def test_html_sheet_names_no_local_font_path(run, tmp_path):
    from labtool.report.render import FONT_FAMILY, font_dir
    run("import", PAPER_RUN)
    out = tmp_path / "s.html"
    run("report", "3N50", "--format", "html", "-o", out)
    html = out.read_text(encoding="utf-8")
    assert str(font_dir()) not in html and "file:" not in html
    assert html.count("labtool-font:DejaVuSans") == 4 and FONT_FAMILY in html


class _Server:
    """A local HTTP server that counts the requests it gets."""

    def __enter__(self):
        import http.server
        import threading
        hits = self.hits = []

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802
                hits.append(self.path)
                self.send_response(404)
                self.end_headers()

            def log_message(self, *args):
                pass

        self.httpd = http.server.HTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_port}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


def test_renderer_loads_only_data_uris_and_its_fonts(tmp_path, capfd):
    """Whatever reaches the HTML (an SVG's image, an <img>, a CSS url()), WeasyPrint gets
    nothing from http or file URLs: the server sees no request, the PDF holds no image, and
    each refused image is named on stderr."""
    from pypdf import PdfReader

    from labtool.report.render import _pdf_from_html, font_faces
    png = tmp_path / "local.png"
    png.write_bytes(_png(4, 4))
    with _Server() as server:
        svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="20" height="20"><image href="{server.url}/svg.png" '
               f'width="20" height="20"/><image href="{png.as_uri()}" width="9" height="9"/></svg>')
        faces = "".join(f'@font-face {{ font-family: "{f["family"]}"; font-weight: {f["weight"]}; '
                        f'font-style: {f["style"]}; src: url("{f["url"]}"); }}' for f in font_faces())
        html = (f'<html><head><style>{faces} body {{ font-family: "labtool-dejavu"; '
                f'background: url("{server.url}/bg.png"); }}</style></head><body><p>text</p>'
                f'<img src="{server.url}/img.png"><img src="{png.as_uri()}">'
                f'<img src="data:image/svg+xml;base64,{base64.b64encode(svg.encode()).decode()}"></body></html>')
        pdf, pages = _pdf_from_html(html, None)
    assert server.hits == [] and pages == 1
    err = capfd.readouterr().err
    assert err.count("warning: the sheet leaves out an image it cannot draw") >= 3
    page = PdfReader(__import__("io").BytesIO(pdf)).pages[0]
    xobjects = page["/Resources"].get("/XObject", {})
    assert not any(x.get_object().get("/Subtype") == "/Image" for x in xobjects.values())
    fonts = [f.get_object()["/BaseFont"] for f in page["/Resources"]["/Font"].values()]
    assert fonts and all("labtool-dejavu" in f for f in fonts)


def test_font_folder_is_removed_when_the_command_fails(tmp_path):
    """A sheet is rendered in the command's own process; when the command then fails (here a
    MemoryError), WeasyPrint's weasyprint-* font folder must not stay behind."""
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = ("import pathlib, sys\n"
            "from labtool.report.render import _pdf_from_html\n"
            "html = '<html><head><style>@font-face { font-family: \"x\"; src: url(\"labtool-font:DejaVuSans.ttf\"); }'"
            " ' body { font-family: \"x\"; }</style></head><body><p>x</p></body></html>'\n"
            "assert _pdf_from_html(html, None)[1] == 1\n"
            "assert list(pathlib.Path(sys.argv[1]).rglob('weasyprint-*')), 'the render made its font folder'\n"
            "raise MemoryError\n")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp)], env=dict(os.environ, TMPDIR=str(tmp)),
                          capture_output=True, text=True, timeout=300)
    assert "MemoryError" in proc.stderr and "AssertionError" not in proc.stderr, proc.stderr
    assert not list(tmp.rglob("weasyprint-*"))


def test_report_killed_with_sigterm_leaves_no_font_folder(run, tmp_path, db_path):
    import signal
    import subprocess
    import sys
    import time
    run("import", PAPER_RUN)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    proc = subprocess.Popen([sys.executable, "-m", "labtool.cli", "--db", str(db_path), "report", "3N50",
                             "-o", str(tmp_path / "k.pdf")], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list(tmp.rglob("weasyprint-*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # polling for the folder to appear, not a synchronisation by delay
    assert list(tmp.rglob("weasyprint-*")), "the render started"
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)
    assert not list(tmp.rglob("weasyprint-*"))


def test_export_lab_name_is_limited_the_same_way(run, tmp_path):
    run("import", PAPER_RUN)
    result = run("export", "3N50", "-o", tmp_path / "x.xlsx", "--lab", "x" * 121, expect=1)
    assert "--lab: the laboratory name is 121 characters; expected at most 120" in result.stderr
    assert not (tmp_path / "x.xlsx").exists()


def test_the_font_folder_is_gone_when_the_report_command_returns(run, tmp_path, db_path):
    """The command removes WeasyPrint's font folder before it returns, while its SIGTERM
    handler still unwinds: a signal between the command's end and the process's exit (the
    default handler, no exit code run) cannot leave the folder behind."""
    import subprocess
    import sys

    run("import", PAPER_RUN)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = ("import pathlib, sys\n"
            "from labtool.cli import cli\n"
            "cli(['--db', sys.argv[1], 'report', '3N50', '-o', sys.argv[2]], standalone_mode=False)\n"
            "print(sorted(p.name for p in pathlib.Path(sys.argv[3]).iterdir() if p.name.startswith('weasyprint-')))\n")
    done = subprocess.run([sys.executable, "-c", code, str(db_path), str(tmp_path / "k.pdf"), str(tmp)],
                          env=dict(os.environ, TMPDIR=str(tmp)), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "k.pdf").read_bytes().startswith(b"%PDF")
    assert done.stdout.strip().splitlines()[-1] == "[]"
