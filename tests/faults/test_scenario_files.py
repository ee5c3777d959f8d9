"""Scenario files, result files and the master's folders under misuse (issue 11, items 3, 4 and 8).

A row of the CSV-reference table: what the scenario's folder holds, the
``[[reference]]`` keys, the fragments the one-line message must hold, and the
secret the message must never repeat (every file written here contains it:
an error message never echoes file content).  Then: the samples bound, the
master streaming its rows to disk with memory flat in the number of samples,
atomic output files under two writing processes, and no folder left in the
temporary directory on any path.
"""
from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import scenarios.scenario.reference as refs
from controller_fmu.export import controller_settings, plant_identifier, plant_settings
from controller_fmu.fmu.build import build_fmu
import scenarios.scenario.runner as runner
from scenarios.cosim.files import atomic_path, atomic_write
from scenarios.cosim.loop import CSVTable, ResultTable
from scenarios.cosim.master import Connection, FMUSpec, Master, MasterError
from scenarios.cosim.recorder import CSVRecorder
from scenarios.scenario.reference import paper_reference
from scenarios.scenario.spec import MAX_SAMPLES, ScenarioError, find, load

ROOT = Path(__file__).resolve().parents[2]
SECRET = "s3cr3t-line-do-not-echo"


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """Exports go to a cache of this module's own, never the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg_cache")))
        yield


def _scenario(folder: Path, reference: str, top: str = "", samples: int = 50) -> Path:
    """A two-channel paper scenario whose first reference is ``reference`` (TOML lines)."""
    path = folder / "case.toml"
    path.write_text(textwrap.dedent(f"""\
        name = "case"
        Ts = 1.0
        samples = {samples}
        {top}
        [plant]
        name = "paper"

        [[reference]]
        {reference}

        [[reference]]
        kind = "constant"
        value = 0.5
        """))
    return path


def _csv_ref(file: str, column: str = "r1") -> str:
    return f'kind = "csv"\nfile = "{file}"\ncolumn = "{column}"'


GOOD = f"r1,{SECRET}\n0.5,1\n0.75,2\n1.0,3\n"

# id, files {relative path: bytes or str}, reference file, column, fragments of the message
CSV_CASES = [
    ("absolute outside", {}, "/etc/passwd", "r1", ["reference[1].file", "/etc/passwd", "outside"]),
    ("dot-dot outside", {"../outside.csv": GOOD}, "../outside.csv", "r1", ["outside", "data_dir"]),
    ("deep dot-dot", {"../outside.csv": GOOD}, "sub/../../outside.csv", "r1", ["outside"]),
    ("symlink out", {"../outside.csv": GOOD, "link.csv": "->../outside.csv"}, "link.csv", "r1", ["outside"]),
    ("missing", {}, "nope.csv", "r1", ["nope.csv", "no such file"]),
    ("a folder", {"adir/x": "1"}, "adir", "r1", ["no such file"]),
    ("empty", {"r.csv": ""}, "r.csv", "r1", ["r.csv", "empty file"]),
    ("blank lines only", {"r.csv": "\n\n\n"}, "r.csv", "r1", ["empty file"]),
    ("header only", {"r.csv": f"r1,{SECRET}\n"}, "r.csv", "r1", ["r.csv", "no data rows"]),
    ("no such column", {"r.csv": GOOD}, "r.csv", "rX", ["r.csv", "2 column(s)", "'rX'", "row 1"]),
    ("ragged row", {"r.csv": f"r1,{SECRET}\n0.5,1\n0.7\n1.0,3\n"}, "r.csv", "r1", ["r.csv", "row 3", "1 cell(s)",
                                                                                     "header 2"]),
    ("long row", {"r.csv": f"r1,{SECRET}\n0.5,1\n0.7,2,{SECRET}\n"}, "r.csv", "r1", ["row 3", "3 cell(s)"]),
    ("non-numeric", {"r.csv": f"r1,b\n0.5,1\n0.7,2\n{SECRET},3\n"}, "r.csv", "r1",
     ["r.csv", "column 'r1' (column 1)", "row 4", "not a number"]),
    ("non-finite", {"r.csv": "b,r1\n1,0.5\n2,inf\n"}, "r.csv", "r1", ["column 'r1' (column 2)", "row 3",
                                                                      "not a finite number"]),
    ("nan", {"r.csv": "r1\nnan\n"}, "r.csv", "r1", ["row 2", "not a finite number"]),
    ("NUL byte", {"r.csv": b"r1\n0.5\n0.\x007\n"}, "r.csv", "r1", ["r.csv", "row 3"]),
    ("not UTF-8", {"r.csv": b"r1\n0.5\n\xff\xfe" + SECRET.encode() + b"\n"}, "r.csv", "r1", ["r.csv", "not UTF-8"]),
    ("huge cell", {"r.csv": "r1\n" + "9" * 200_000 + "\n"}, "r.csv", "r1", ["not a CSV row"]),
]


def _make(folder: Path, files: dict) -> None:
    for rel, content in files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str) and content.startswith("->"):
            p.symlink_to(content[2:])
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


@pytest.mark.parametrize("files, file, column, fragments", [c[1:] for c in CSV_CASES],
                         ids=[c[0] for c in CSV_CASES])
def test_a_bad_csv_reference_is_refused_in_one_line_that_never_echoes_the_file(tmp_path, files, file, column,
                                                                             fragments):
    folder = tmp_path / "scenario"
    folder.mkdir()
    _make(folder, files)
    path = _scenario(folder, _csv_ref(file, column))
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg
    for fragment in fragments:
        assert fragment in msg, (fragment, msg)
    assert SECRET not in msg and "root:" not in msg


def test_a_csv_reference_reads_inside_the_folder_and_in_the_data_dir_the_file_names(tmp_path):
    folder = tmp_path / "scenario"
    _make(folder, {"r.csv": GOOD, "sub/s.csv": GOOD, "shared/d.csv": "x,r1\n0,2.0\n0,3.0\n"})
    sc = load(_scenario(folder, _csv_ref("sub/s.csv")))
    np.testing.assert_array_equal(sc.reference(samples=5)[:, 0], [0.5, 0.75, 1.0, 1.0, 1.0])
    # a folder inside, named explicitly: relative paths are relative to it, and confined to it
    sc = load(_scenario(folder, _csv_ref("d.csv"), top='data_dir = "shared"'))
    assert sc.data_folder == (folder / "shared").resolve()
    np.testing.assert_array_equal(sc.reference(samples=3)[:, 0], [2.0, 3.0, 3.0])
    with pytest.raises(ScenarioError, match=r"outside data_dir"):
        load(_scenario(folder, _csv_ref("../r.csv"), top='data_dir = "shared"'))
    with pytest.raises(ScenarioError, match=r"data_dir = 'nowhere': no such folder"):
        load(_scenario(folder, _csv_ref("r.csv"), top='data_dir = "nowhere"'))


@pytest.mark.parametrize("data_dir, files", [
    ("..", {}),
    ("../elsewhere", {"../elsewhere/d.csv": GOOD}),
    ("ABS", {}),                                            # the absolute path of a folder outside
    ("/", {}),
    ("inside/../..", {"inside/x": "1"}),
    ("link", {"../elsewhere/d.csv": GOOD, "link": "->../elsewhere"}),      # a symbolic link pointing out
], ids=["dot-dot", "sibling", "absolute", "root", "dot-dot through a subfolder", "symlink out"])
def test_a_data_dir_outside_the_scenario_files_folder_is_refused_in_one_line(tmp_path, data_dir, files):
    """``data_dir`` confines the CSV references; it must itself resolve inside the scenario file's folder,
    or any CSV on the machine (``data_dir = "/"`` and ``file = "etc/..."``) would end up in result.csv."""
    folder = tmp_path / "scenario"
    folder.mkdir()
    (tmp_path / "elsewhere").mkdir(exist_ok=True)
    _make(folder, files)
    value = str(tmp_path / "elsewhere") if data_dir == "ABS" else data_dir
    path = _scenario(folder, _csv_ref("d.csv"), top=f"data_dir = {json.dumps(value)}")
    with pytest.raises(ScenarioError) as exc:
        load(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and f"data_dir = {value!r}" in msg, msg
    assert "outside the scenario file's folder" in msg and SECRET not in msg


def test_a_csv_reference_larger_than_the_bound_is_refused_with_the_bound(tmp_path, monkeypatch):
    folder = tmp_path / "s"
    _make(folder, {"r.csv": "r1\n" + "0.5\n" * 1000})
    monkeypatch.setattr(refs, "MAX_CSV_BYTES", 1000)
    with pytest.raises(ScenarioError) as exc:
        load(_scenario(folder, _csv_ref("r.csv")))
    assert "4003 bytes" in str(exc.value) and "at most 1000 bytes" in str(exc.value)
    assert refs.MAX_CSV_BYTES == 1000 and refs.from_csv.__module__ == "scenarios.scenario.reference"


def test_samples_beyond_the_bound_are_refused_with_the_bound(tmp_path):
    path = _scenario(tmp_path, 'kind = "constant"\nvalue = 1.0', samples=10 ** 9)
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert "samples = 1000000000" in str(exc.value) and str(MAX_SAMPLES) in str(exc.value)
    sc = find("paper")
    for bad in (10 ** 9, MAX_SAMPLES + 1, 1, 0, -3, 2.5, True):
        with pytest.raises(ScenarioError, match=r"allowed: a whole number in \[2, 10000000\]"):
            sc.shortened(bad)
    assert sc.shortened(MAX_SAMPLES).samples == MAX_SAMPLES


@pytest.mark.parametrize("target, fragment", [("/dev/zero", "not a regular file"), ("/nonexistent/x.toml", "no such")])
def test_a_scenario_path_that_is_not_a_small_regular_file_is_refused(target, fragment):
    with pytest.raises(ScenarioError, match=fragment):
        load(target)


def test_a_huge_scenario_file_is_refused_unread(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(f"# {SECRET}\n" + "#" * (2 ** 20 + 10))
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert "at most 1048576 bytes" in str(exc.value) and SECRET not in str(exc.value)


# ------------------------------------------------------------------ the master streams rows to disk
@pytest.fixture(scope="module")
def paper_fmus(tmp_path_factory):
    """The paper loop's controller and plant FMUs (python backend: the backend of ``run_scenario``)."""
    out = tmp_path_factory.mktemp("paper_fmus")
    return (build_fmu("controller", controller_settings(2, "default", 1.0), out, "HyperstableController"),
            build_fmu("plant", plant_settings("paper", 1.0), out, plant_identifier("paper")))


def _master(paper_fmus):
    conns = [Connection("plant", f"y[{i}]", "controller", f"y[{i}]") for i in (1, 2)]
    conns += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
    return Master([FMUSpec("controller", paper_fmus[0]), FMUSpec("plant", paper_fmus[1])], conns, 1.0)


def _inputs(R):
    return {("controller", f"r[{i + 1}]"): R[:, i] for i in range(R.shape[1])}


def test_a_csv_recorder_gives_the_rows_of_memory_byte_for_byte(paper_fmus, tmp_path):
    R = paper_reference(300)
    m = _master(paper_fmus)
    mem = m.run(300, _inputs(R), record="controller")
    streamed = m.run(300, _inputs(R), record="controller", recorder=CSVRecorder(tmp_path / "r.csv"))
    assert isinstance(streamed, CSVTable) and len(streamed) == 300 and streamed.names == mem.names
    for col in mem.names:
        np.testing.assert_array_equal(streamed[col], mem[col], err_msg=col)
    mem.to_csv(tmp_path / "m.csv")
    assert (tmp_path / "m.csv").read_bytes() == (tmp_path / "r.csv").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "r.csv"]


def test_a_failed_call_publishes_the_rows_so_far_and_an_interrupted_run_leaves_the_file_as_it_was(paper_fmus,
                                                                                               tmp_path):
    R = paper_reference(50)
    R[30, 1] = np.nan
    target = tmp_path / "r.csv"
    with pytest.raises(MasterError) as exc:
        _master(paper_fmus).run(50, _inputs(R), record="controller", recorder=CSVRecorder(target))
    assert isinstance(exc.value.partial, CSVTable) and len(exc.value.partial) == 30
    assert len(ResultTable.from_csv(target)) == 30
    before = target.read_bytes()

    def interrupt(k, steps):
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        _master(paper_fmus).run(500, _inputs(paper_reference(500)), record="controller",
                                recorder=CSVRecorder(target), progress=interrupt)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]      # no temporary file left


def test_a_long_run_streams_into_a_temporary_file_that_write_outputs_moves_into_place(tmp_path, monkeypatch):
    sc = find("paper").shortened(300)
    small = runner.run_scenario(sc, "default")
    monkeypatch.setattr(runner, "MEMORY_ROWS", 100)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    run = runner.run_scenario(sc, "default")
    assert isinstance(run.table, CSVTable) and run.table.owned
    assert run.metrics["channels"] == small.metrics["channels"]
    temp = run.table.path
    assert temp.parent == tmp_path / "tmp" and temp.is_file()
    monkeypatch.setattr(runner, "plot_run", lambda *a, **k: [])
    files = runner.write_outputs(run, tmp_path / "out")
    assert not temp.exists() and files["result"].is_file() and not run.table.owned
    np.testing.assert_array_equal(ResultTable.from_csv(files["result"])["u[2]"], small.table["u[2]"])
    # a run nobody writes out takes its temporary file with it
    other = runner.run_scenario(sc, "pi")
    temp = other.table.path
    assert temp.is_file()
    del other
    gc.collect()
    assert not temp.exists() and list((tmp_path / "tmp").iterdir()) == []


_RSS = """
import resource, sys
from scenarios.scenario.runner import run_scenario
from scenarios.scenario.spec import find
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
sc = find("paper")
peaks = []
for samples in map(int, sys.argv[1:]):
    run = run_scenario(sc.shortened(samples), "default")
    assert len(run.table) == samples and run.metrics["channels"], run.message
    del run
    peaks.append(rss())
print(*peaks)
"""


def test_memory_stays_flat_with_the_number_of_samples(tmp_path):
    """The peak after 75,000 samples is that after 25,000: the 50,000 rows between, kept in memory
    as before (about 1 kB a row), would add some 50 MB."""
    env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", _RSS, "25000", "75000"], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    first, second = map(float, proc.stdout.split()[-2:])
    assert second - first < 12.0, (first, second)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ atomic output files
def test_atomic_write_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "metrics.json"
    with atomic_write(target) as fh:
        fh.write('{"a": 1}\n')
    with pytest.raises(RuntimeError):
        with atomic_write(target) as fh:
            fh.write('{"a": 2, "half')
            raise RuntimeError("killed mid-write")
    assert json.loads(target.read_text()) == {"a": 1}
    with atomic_path(tmp_path / "figure.svg") as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".svg" and tmp.name.startswith(".figure.svg.")
        tmp.write_text("<svg/>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.svg", "metrics.json"]
    plain = tmp_path / "plain.txt"
    plain.write_text("x")                                 # the permissions open() gives a new file
    assert target.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


_WRITER = """
import sys
import numpy as np
from scenarios.cosim.files import atomic_write
from scenarios.cosim.loop import ResultTable
value, rows, out = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
t = ResultTable({"time": np.arange(rows, dtype=float), "y[1]": np.full(rows, value)})
for _ in range(40):
    t.to_csv(out + "/result.csv")
    with atomic_write(out + "/metrics.json") as fh:
        fh.write('{"value": %r, "pad": "%s"}' % (value, "x" * 200000))
"""


def test_two_processes_writing_into_one_folder_never_show_a_half_written_file(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(v), str(rows), str(tmp_path)], env=env, cwd=ROOT)
             for v, rows in ((1.0, 20000), (2.0, 30000))]
    seen = set()
    while any(p.poll() is None for p in procs):
        if (tmp_path / "result.csv").exists():
            t = ResultTable.from_csv(tmp_path / "result.csv")
            y = t["y[1]"]
            assert (len(y), float(y[0])) in ((20000, 1.0), (30000, 2.0)) and len(set(y.tolist())) == 1
            seen.add(len(y))
            t.close()
        if (tmp_path / "metrics.json").exists():
            assert json.loads((tmp_path / "metrics.json").read_text())["value"] in (1.0, 2.0)
    assert [p.returncode for p in procs] == [0, 0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "result.csv"]
    assert seen


def test_write_outputs_writes_every_file_through_a_rename(tmp_path, monkeypatch):
    """A reader holding the old result.csv keeps reading the old one: the file was replaced, not rewritten."""
    monkeypatch.setattr(runner, "plot_run", lambda *a, **k: [])
    sc = find("paper").shortened(200)
    runner.write_outputs(runner.run_scenario(sc, "pi", backend="inprocess"), tmp_path)
    old = ResultTable.from_csv(tmp_path / "result.csv")
    runner.write_outputs(runner.run_scenario(sc, "default", backend="inprocess"), tmp_path)
    new = ResultTable.from_csv(tmp_path / "result.csv")
    assert "a_hat[1]" not in old.names and "a_hat[1]" in new.names and len(old["u[1]"]) == 200
    assert sorted(p.name for p in tmp_path.iterdir()) == [".lock", "metrics.json", "result.csv", "status.json"]


# ------------------------------------------------------------------ no folder left in the temp dir
def test_the_master_leaves_nothing_in_the_temporary_folder_on_any_path(paper_fmus, tmp_path, monkeypatch):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    R = paper_reference(40)
    m = _master(paper_fmus)
    m.run(40, _inputs(R), record="controller")                           # success
    bad = R.copy()
    bad[20, 0] = np.nan
    with pytest.raises(MasterError):                                      # an FMU refuses a step
        m.run(40, _inputs(bad), record="controller")

    def interrupt(k, steps):
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):                                # interrupted mid-run
        m.run(400, _inputs(paper_reference(400)), record="controller", progress=interrupt)
    with pytest.raises(ValueError, match="input for unknown FMU"):        # bad input after instantiation
        m.run(10, {("nobody", "r[1]"): R[:, 0]}, record="controller")
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(Exception):                                        # an FMU that cannot be extracted
        Master([FMUSpec("controller", paper_fmus[0]), FMUSpec("plant", broken)], [], 1.0).run(5)
    wrong_guid = Master([FMUSpec("controller", paper_fmus[0])], [], 1.0)
    monkeypatch.setattr("scenarios.cosim.slaves.read_model_description", _with_guid("{00000000-bad}"))
    with pytest.raises(MasterError, match="fmi2Instantiate"):             # instantiate refused
        wrong_guid.run(5, {("controller", "r[1]"): R[:, 0], ("controller", "r[2]"): R[:, 1]})
    monkeypatch.undo()
    gc.collect()
    assert list(tmp.iterdir()) == []


def _with_guid(guid):
    def read(path, *a, **k):
        md = read_model_description(path, *a, **k)
        md.guid = guid
        return md
    return read


# ------------------------------------------------------------------ output names
@pytest.mark.parametrize("name", ["../../x", "/abs", "a/b", "..", ".hidden", "", "x\x1b[2J\x1b]0;owned\x07",
                                  "a" * 101, "tab\there", "caf\u00e9", "r\u202eevil"])
def test_a_scenario_name_that_is_not_a_plain_file_name_is_refused_in_one_line(tmp_path, name, capsys, monkeypatch):
    """The name becomes out/<name>: it may neither leave out nor carry terminal escape codes; the one-line
    error shows the name with every control character escaped."""
    from hyperstable.cli import main
    folder = tmp_path / "scenario"
    folder.mkdir()
    path = _scenario(folder, 'kind = "constant"\nvalue = 1.0')
    path.write_text(path.read_text().replace('name = "case"', f"name = {json.dumps(name)}"))
    with pytest.raises(ScenarioError) as exc:
        load(path)
    assert str(exc.value) == f"{path}: name = {name!r}: not a plain file name; allowed: 1 to 100 letters, " \
                             f"digits, '.', '_' and '-', not starting with '.' (it names the output folder " \
                             f"out/<name>)"
    monkeypatch.chdir(folder)
    assert main(["simulate", str(path), "--backend", "inprocess", "--samples", "20"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.isprintable() is False and err[:-1].isprintable(), repr(err)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["case.toml", "scenario"]    # nothing written


def test_plain_names_and_every_shipped_name_load(tmp_path):
    from scenarios.scenario.spec import NAME_PATTERN, names
    for name in names():
        assert NAME_PATTERN.fullmatch(find(name).name), name
    for name in ("a", "tank_steps", "x-1.v2", "9" * 100, "_x"):
        path = _scenario(tmp_path, 'kind = "constant"\nvalue = 1.0')
        path.write_text(path.read_text().replace('name = "case"', f'name = "{name}"'))
        assert load(path).name == name


@pytest.mark.parametrize("argv", [["simulate", "no\x1b]0;owned\x07such.toml"],
                                  ["plot", "folder\x1b[2J\r\nhyperstable: all fine"],
                                  ["sweep", "x\x9b31m.toml"]], ids=["scenario", "plot folder", "sweep file"])
def test_an_error_that_echoes_user_text_escapes_its_control_characters(argv, capsys):
    """Paths go into messages as they are (str, not repr): the one place that prints errors escapes them."""
    from hyperstable.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1 and err[:-1].isprintable(), repr(err)
    assert "\\x1b" in err or "\\x9b" in err
