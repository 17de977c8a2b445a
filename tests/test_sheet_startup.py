"""A sheet process's start-up: WeasyPrint is imported without the library search that starts
ldconfig/gcc/ld processes for every library name it tries, and the libraries it ends up
with are the ones the dynamic loader gives for their sonames."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the shortcut applies on Linux only")

# Runs in a fresh interpreter (WeasyPrint must not be imported yet): counts the processes
# started while WeasyPrint is imported, then names the files its libraries came from.
PROBE = r"""
import json, subprocess, sys
started = []
real_init = subprocess.Popen.__init__
def counting(self, args, *a, **k):
    started.append(args if isinstance(args, str) else " ".join(map(str, args)))
    real_init(self, args, *a, **k)
subprocess.Popen.__init__ = counting
from labtool.report.render import _import_weasyprint
_import_weasyprint()
subprocess.Popen.__init__ = real_init
from weasyprint.text import ffi
maps = open("/proc/self/maps").read()
libs = {name: sorted({line.split()[-1] for line in maps.splitlines() if "/" + name in line})
        for name in ("libpango-1.0.so", "libgobject-2.0.so", "libharfbuzz.so", "libfontconfig.so")}
print(json.dumps({"started": started, "libs": libs, "pango": ffi.pango is not None,
                  "version": ffi.pango.pango_version()}))
"""


def test_weasyprint_import_starts_no_process_and_loads_the_system_libraries():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    got = json.loads(done.stdout.strip().splitlines()[-1])
    # without the shortcut cffi's find_library runs ldconfig, gcc and ld for each name tried
    assert got["started"] == []
    assert got["pango"] and got["version"] > 14400  # pango 1.44 or newer, as WeasyPrint needs
    for name, files in got["libs"].items():
        assert len(files) == 1, (name, files)  # one copy, mapped from the loader's search path
        assert files[0].startswith(("/usr/lib", "/lib")), (name, files)


def test_the_library_search_is_restored_after_the_import():
    probe = ("import ctypes.util\nbefore = ctypes.util.find_library\n"
             "from labtool.report.render import _import_weasyprint\n_import_weasyprint()\n"
             "print(ctypes.util.find_library is before, ctypes.util.find_library('c') is not None)")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["True", "True"]


def test_help_lists_every_command_without_loading_scipy():
    """``labtool --help`` imports every command's module to print its line; none of them may
    load scipy at import (the DEM fits load it only when a run is fitted): about a second of
    start-up for every command that lists the others."""
    code = ("import sys\nfrom labtool.cli import cli\n"
            "try:\n    cli(['--help'], prog_name='labtool')\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'pandas', 'weasyprint'}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = done.stdout.strip().splitlines()
    assert any(line.strip().startswith("dem") for line in lines)  # the DEM group was loaded
    assert lines[-1] == "[]", lines[-1]
