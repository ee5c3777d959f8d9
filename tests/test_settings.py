"""The one declaration of the settings, state arrays and signals (controller_fmu/core/settings.toml).

What is built from it agrees with it: ControllerConfig's fields, presets and ranges; the
core's state keys and shapes; the generated C header (compiled here, its X-macros printing
every row back); the settings table of docs/algorithm.md.  A wrong declaration is refused
in one line naming the entry.
"""
import math
import re
import shutil
import subprocess
from dataclasses import fields
from pathlib import Path

import pytest

from controller_fmu.core import ControllerConfig, HyperstableController
from controller_fmu.core.settings import (SETTINGS, SIGNALS, STATE, STATE_VERSION, TABLE_PATH, load,
                                          markdown_table)
from controller_fmu.native import tables

ROOT = Path(__file__).resolve().parents[1]


def test_the_config_has_the_tables_settings_in_order_with_their_presets():
    assert [f.name for f in fields(ControllerConfig)] == ["n", *(s.name for s in SETTINGS)]
    d, p = ControllerConfig.default(3), ControllerConfig.paper(3)
    for s in SETTINGS:
        want_d, want_p = ((s.default,) * 3, (s.paper,) * 3) if s.per_channel else (s.default, s.paper)
        assert getattr(d, s.name) == want_d, s.name
        assert getattr(p, s.name) == want_p, s.name
        assert ControllerConfig.describe(s.name)["description"] == s.description
    assert sum(s.paper != s.default for s in SETTINGS) >= 20      # the paper preset is not the default


def test_the_cores_state_is_the_tables_arrays_with_their_shapes_and_version():
    c = HyperstableController(ControllerConfig.default(2, input_delay=3, hidden=5))
    state = c.get_state()
    assert state["version"] == STATE_VERSION
    assert {a.key for a in STATE} <= set(state)
    for a in STATE:
        arr = state[a.key]
        got = (len(arr), len(arr[0])) if isinstance(arr[0], list) else (len(arr),)
        assert got == a.dims(2, 5, c.config.inputs, max(3, c.config.delay_max)), a.key   # d: the depth
    assert state["g"] == [1.0, 1.0] and state["p11"] == [100.0, 100.0]     # the table's init values


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('name = "eta"\ntype = "float"', 'name = "eta"\ntype = "complex"'),
     r"\(\'eta\'\): type = 'complex'; allowed: int, float, bool, choice, seed"),
    (lambda t: t.replace('name = "rho"', 'name = "eta"'), r"declares the setting 'eta' twice"),
    (lambda t: t.replace('name = "backoff"\ntype = "float"\ndefault = 0.5', 'name = "backoff"\ntype = "float"\ndefault = 1.5'),
     r"\('backoff'\): default = 1.5 is not an allowed value"),
    (lambda t: t.replace('shape = ["max(2, d)", "n"]', 'shape = ["pow(2, d)", "n"]'),
     r"\('uh'\): 'pow\(2, d\)' is not allowed in a shape"),
    (lambda t: t.replace("state_version = ", "state_version = -"), r"state_version = -\d+ must be a positive"),
    (lambda t: t.replace('init = "a0"', 'init = "output"'), r"\('a'\): init = 'output' is not a float setting"),
    (lambda t: t + "\n[[setting\n", r"settings.toml is not valid TOML"),
])
def test_a_wrong_declaration_is_refused_in_one_line_naming_the_entry(tmp_path, edit, message):
    path = tmp_path / "settings.toml"
    path.write_text(edit(TABLE_PATH.read_text(encoding="utf-8")), encoding="utf-8")
    with pytest.raises(ValueError, match=message) as info:
        load(path)
    assert "\n" not in str(info.value)


def test_the_signals_are_u_then_the_diagnostics():
    from controller_fmu.core import DIAGNOSTICS
    assert SIGNALS[0].name == "u"
    assert DIAGNOSTICS == tuple((g.name, g.type, g.description) for g in SIGNALS[1:])


PRINTER = r"""
#include <math.h>
#include <stdio.h>
#include "hs_controller.h"
#include "hs_settings.h"
#define ROW(name, ctype, kind, pc, dflt, paper, lo, hi, lo_open, hi_open, has_off, off) \
    { ctype d_ = dflt, p_ = paper; printf("S %s %d %d %.17g %.17g %.17g %.17g %d %d %d %.17g\n", #name, kind, pc, \
      (double)d_, (double)p_, (double)(lo), (double)(hi), lo_open, hi_open, has_off, (double)(off)); }
#define ARR(e, key, count, init) { int n = 3, m = 5, L = 7, d = 4; (void)n; (void)m; (void)L; (void)d; \
      printf("A %s %s %d\n", #e, key, (int)(count)); }
#define SIG(e, key, type) printf("G %s %s %s\n", #e, key, #type);
int main(void) {
    HS_SETTINGS(ROW)
    HS_STATE_ARRAYS(ARR)
    HS_SIGNALS(SIG)
    printf("V %u %d %d %d\n", HS_CONTROLLER_STATE_VERSION, HS_SETTING_COUNT, HS_STATE_ARRAY_COUNT, HS_SIGNAL_COUNT);
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_generated_c_header_compiles_and_holds_every_row_of_the_table(tmp_path):
    header = tables.write_settings_header(tmp_path)
    assert header.read_text(encoding="utf-8") == tables.settings_header(tables.load_table())
    (tmp_path / "p.c").write_text(PRINTER, encoding="utf-8")
    src = ROOT / "controller_fmu" / "native" / "src"
    exe = tmp_path / "p"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Werror", "-I", str(tmp_path), "-I", str(src), "-o", str(exe),
                    str(tmp_path / "p.c"), "-lm"], check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines()
    rows = [line.split() for line in out]
    settings = [r for r in rows if r[0] == "S"]
    assert [r[1] for r in settings] == [s.name for s in SETTINGS]
    for r, s in zip(settings, SETTINGS):
        default, paper = float(r[4]), float(r[5])
        code = (lambda v: s.choices.index(v)) if s.type == "choice" else float
        assert (default, paper) == (code(s.default), code(s.paper)), s.name
        if s.type in ("int", "float", "seed"):
            assert float(r[6]) == (-math.inf if s.low is None else float(s.low)), s.name
            assert float(r[7]) == (math.inf if s.high is None else float(s.high)), s.name
            assert (int(r[8]), int(r[9])) == (s.low_open, s.high_open), s.name
        assert bool(int(r[10])) == (s.off is not None), s.name
        if s.off is not None:
            assert float(r[11]) == s.off, s.name
    arrays = [r for r in rows if r[0] == "A"]
    assert [r[2].strip('"') for r in arrays] == [a.key for a in STATE]
    for r, a in zip(arrays, STATE):
        assert int(r[3]) == math.prod(a.dims(3, 5, 7, 4)), a.key
        assert r[1] == a.key.upper()
    assert [r[2].strip('"') for r in rows if r[0] == "G"] == [g.name for g in SIGNALS]
    assert rows[-1] == ["V", str(STATE_VERSION), str(len(SETTINGS)), str(len(STATE)), str(len(SIGNALS))]


def test_the_header_in_the_sources_is_the_tables():
    text = ROOT / "controller_fmu" / "native" / "src" / tables.SETTINGS_HEADER    # every build writes it first
    assert text.read_text(encoding="utf-8") == tables.settings_header(tables.load_table())
    assert re.search(r"^controller_fmu/native/src/hs_settings\.h$", (ROOT / ".gitignore").read_text(), re.M)


def test_the_settings_table_of_the_algorithm_document_is_current():
    text = (ROOT / "docs" / "algorithm.md").read_text(encoding="utf-8")
    block = text.split("<!-- settings-table -->\n", 1)[1].split("\n<!-- /settings-table -->", 1)[0]
    assert block == markdown_table(SETTINGS), (
        "docs/algorithm.md's settings table is stale: replace the block between its markers with "
        "controller_fmu.core.settings.markdown_table(SETTINGS)")
