"""A user's plant FMU that crashes, aborts, exits, overflows its stack, hangs or sleeps runs in a child process.

Every case builds ``faulty_plant.c`` (one channel, the fault chosen by its
parameters ``fault``/``where``/``at`` or, inside ``fmi2Instantiate``, by the
environment variable ``HS_FAULT_INSTANTIATE``) and runs ``hyperstable
simulate`` on it with ``[plant] timeout = 2``: one error line naming the FMU,
the call, the time and the cause, exit status 2 within the limit plus 10 s, the
rows up to the failure in ``result.csv`` (all of them when teardown failed),
``metrics.json`` saying ``complete`` and ``error``, and no process left.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import faulty_plant
import numpy as np
import psutil
import pytest

import scenarios.commands.cli
from hyperstable.cli import main
from scenarios.cosim.master import FMUSpec, Master, MasterError
from scenarios.scenario.runner import run_scenario
from scenarios.scenario.spec import ScenarioError, load

TIMEOUT = 2
SAMPLES = 300
AT = 100
SCENARIO = """name = "{name}"
Ts = 1.0
samples = {samples}

[plant]
fmu = "Faulty.fmu"
inputs = ["u"]
outputs = ["y"]
timeout = {timeout}
{extra}start = {{ fault = {fault}, where = {where}, at = {at} }}

[[reference]]
kind = "square"
high = 1.0
low = 0.5
period = 50
"""
SEGV = "crashed in {call} at t = {t} (signal 11, segmentation fault)"
TIMED_OUT = f"timed out in {{call}} at t = {{t}} (took longer than {TIMEOUT} s; its process was killed)"
FAULTS = {"segv": (1, SEGV), "abort": (2, "aborted in {call} at t = {t} (signal 6, aborted)"),
          "exit": (3, "exited in {call} at t = {t} (exit status 3)"), "stack": (4, SEGV),
          "loop": (5, TIMED_OUT), "sleep": (6, TIMED_OUT)}
WHERE = {"fmi2DoStep": 1, "fmi2Terminate": 2, "fmi2FreeInstance": 3}


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """The FMU, and the controller FMU of its scenarios exported once (the timed runs do not export)."""
    fmu = faulty_plant.build(tmp_path_factory.mktemp("faulty"))
    run_scenario(load(_scenario(tmp_path_factory.mktemp("warm"), fmu)))
    return fmu


def _scenario(folder: Path, fmu: Path, fault=0, where=0, at=AT, name="faulty", extra="") -> Path:
    shutil.copy(fmu, folder / "Faulty.fmu")
    path = folder / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name, samples=SAMPLES, timeout=TIMEOUT, fault=fault, where=where, at=at,
                                    extra=extra))
    return path


def _isolation_children() -> list:
    """Processes below this one running the isolation child (none may survive a run)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "scenarios.cosim.isolation_child" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _simulate(scenario: Path, out: Path, capsys, monkeypatch):
    """``hyperstable simulate`` in this process (no figures): exit status, stderr lines, seconds."""
    monkeypatch.setattr(scenarios.commands.cli, "plot_run", lambda *a, **k: [])
    start = time.monotonic()
    code = main(["simulate", str(scenario), "--out", str(out)])
    return code, capsys.readouterr().err.strip().splitlines(), time.monotonic() - start


def _rows(path: Path) -> int:
    with path.open(newline="") as fh:
        return sum(1 for _ in csv.reader(fh)) - 1


# ------------------------------------------------------------------ each fault in each call
CASES = ([("fmi2DoStep", f) for f in FAULTS] + [("fmi2Terminate", f) for f in ("segv", "loop", "exit")]
         + [("fmi2FreeInstance", f) for f in ("segv", "exit", "loop", "abort")])


@pytest.mark.parametrize("call,fault", CASES, ids=[f"{c[4:]}-{f}" for c, f in CASES])
def test_a_misbehaving_plant_is_one_error_line_and_the_rows_so_far(faulty, tmp_path, capsys, monkeypatch, call,
                                                                   fault):
    code_, expected = FAULTS[fault]
    sc = _scenario(tmp_path, faulty, code_, WHERE[call])
    code, err, seconds = _simulate(sc, tmp_path / "out", capsys, monkeypatch)
    in_loop = call == "fmi2DoStep"
    message = f"plant FMU 'Faulty' " + expected.format(call=call, t=AT if in_loop else SAMPLES)
    assert err == [f"hyperstable: error: {message}"]
    assert code == 2 and seconds < TIMEOUT + 10
    # the rows up to the failing step (the controller's row of t = 100 comes before the plant's step),
    # all of them when teardown failed: the result was published before fmi2Terminate
    assert _rows(tmp_path / "out" / "result.csv") == (AT + 1 if in_loop else SAMPLES)
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["complete"] is (not in_loop) and metrics["error"] == message
    assert metrics["diverged"] is in_loop and (metrics["channels"] != []) is (not in_loop)
    assert _isolation_children() == []


def test_compare_on_a_crashing_plant_is_one_error_line_and_keeps_the_previous_folder(faulty, tmp_path, capsys,
                                                                                     monkeypatch):
    sc = _scenario(tmp_path, faulty, FAULTS["segv"][0], WHERE["fmi2DoStep"])
    sc.write_text(sc.read_text() + "\n[baseline]\nkp = [0.5]\nki = [0.3]\n")
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "compare.json").write_text("{}\n")        # a previous comparison's file, to be kept
    monkeypatch.setattr(scenarios.commands.cli, "plot_compare", lambda *a, **k: [])
    code = main(["compare", str(sc), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == ["hyperstable: error: compare, controller default, seed 0: plant FMU 'Faulty' "
                   + SEGV.format(call="fmi2DoStep", t=AT)]
    assert (out / "compare.json").read_text() == "{}\n" and not (out / "default").exists()
    assert _isolation_children() == []


@pytest.mark.parametrize("fault", ["segv", "loop"])
def test_a_plant_that_fails_in_instantiate_is_refused_at_load_time(faulty, tmp_path, capsys, monkeypatch, fault):
    monkeypatch.setenv("HS_FAULT_INSTANTIATE", str(FAULTS[fault][0]))
    code, err, seconds = _simulate(_scenario(tmp_path, faulty), tmp_path / "out", capsys, monkeypatch)
    expected = FAULTS[fault][1].format(call="fmi2Instantiate", t=0)
    assert err == [f"hyperstable: error: {tmp_path / 'faulty.toml'}: plant.fmu = 'Faulty.fmu': the FMU {expected}"]
    assert code == 2 and seconds < TIMEOUT + 10
    assert not (tmp_path / "out" / "result.csv").exists() and _isolation_children() == []


@pytest.mark.parametrize("fault,expected", [
    ("1", "plant FMU 'Faulty' crashed in fmi2Instantiate at t = 0 (signal 11, segmentation fault)"),
    ("7", "FMU 'plant': fmi2Instantiate at t = 0 failed (Failed to instantiate model): (no log message)")])
def test_the_master_survives_a_plant_that_fails_in_instantiate(faulty, monkeypatch, fault, expected):
    """The master's own path, past the load-time check: a crash or NULL in fmi2Instantiate."""
    monkeypatch.setenv("HS_FAULT_INSTANTIATE", fault)
    master = Master([FMUSpec("plant", faulty, isolation="process", timeout=TIMEOUT)], [], 1.0)
    with pytest.raises(MasterError) as info:
        master.run(10, {("plant", "u"): np.ones(10)}, record="plant")
    assert str(info.value) == expected and info.value.fatal and not info.value.complete
    assert len(info.value.partial) == 0 and _isolation_children() == []


@pytest.mark.parametrize("variant,expected", [
    ("truncated", "plant FMU 'Faulty' crashed while loading its library (signal 7, bus error)"),
    ("text", "plant FMU 'Faulty': binaries/linux64/Faulty.so is not a loadable library (invalid ELF header)")])
def test_the_master_survives_a_binary_that_does_not_load(tmp_path, variant, expected):
    fmu = faulty_plant.build(tmp_path, variant)
    master = Master([FMUSpec("plant", fmu, isolation="process", timeout=TIMEOUT)], [], 1.0)
    with pytest.raises(MasterError) as info:
        master.run(10, {("plant", "u"): np.ones(10)}, record="plant")
    assert str(info.value) == expected and info.value.fatal and _isolation_children() == []


def test_an_isolated_plant_gives_the_numbers_of_the_plant_in_process(faulty, tmp_path):
    runs = {}
    for isolation in ("process", "none"):
        folder = tmp_path / isolation
        folder.mkdir()
        sc = load(_scenario(folder, faulty, extra=f'isolation = "{isolation}"\n'))
        assert sc.plant_fmu.isolation == isolation and sc.plant_fmu.timeout == TIMEOUT
        runs[isolation] = run_scenario(sc)
        assert not runs[isolation].diverged and runs[isolation].error == ""
    for col in runs["none"].table.names:
        assert np.array_equal(runs["process"].table[col], runs["none"].table[col]), col
    assert runs["process"].metrics["complete"] is True and _isolation_children() == []


@pytest.mark.parametrize("line,key,value", [('isolation = "thread"\n', "isolation", "'thread'"),
                                            ("timeout = 0\n", "timeout", "0")])
def test_isolation_and_timeout_are_checked(faulty, tmp_path, line, key, value):
    text = _scenario(tmp_path, faulty).read_text().replace(f"timeout = {TIMEOUT}\n", "") + ""
    (tmp_path / "bad.toml").write_text(text.replace("[plant]\n", "[plant]\n" + line))
    with pytest.raises(ScenarioError, match=rf"plant\.{key} = {value}"):
        load(tmp_path / "bad.toml")


def test_the_command_exits_2_with_one_line_in_a_real_process(faulty, tmp_path):
    sc = _scenario(tmp_path, faulty, FAULTS["segv"][0], WHERE["fmi2DoStep"])
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "hyperstable", "simulate", str(sc), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [f"hyperstable: error: plant FMU 'Faulty' "
                                        f"{SEGV.format(call='fmi2DoStep', t=AT)}"]
    assert _rows(tmp_path / "o" / "result.csv") == AT + 1


# ------------------------------------------------------------------ in a sweep
def test_in_a_sweep_the_failing_run_is_a_failed_row_and_the_worker_lives(faulty, tmp_path):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from scenarios.studies import sweep as sweep_mod
    from scenarios.studies.sweep_spec import make_sweep
    crash = _scenario(tmp_path, faulty, FAULTS["segv"][0], WHERE["fmi2DoStep"], name="faulty_crash")
    fine = _scenario(tmp_path, faulty, name="faulty_fine")
    hang = _scenario(tmp_path, faulty, FAULTS["loop"][0], WHERE["fmi2Terminate"], name="faulty_hang")
    run_scenario(load(fine))           # the controller FMU is in the cache before the workers start
    spec = make_sweep({"scenarios": [str(crash), str(fine), str(hang)], "seeds": [0], "timeout": 120},
                      tmp_path / "s.toml")
    outcome, _summary, _files = sweep_mod.sweep(spec, tmp_path / "out", workers=1, progress=False)
    by = {r["scenario"]: r for r in outcome.rows}
    assert by["faulty_crash"]["status"] == "failed"
    assert by["faulty_crash"]["message"] == f"plant FMU 'Faulty' {SEGV.format(call='fmi2DoStep', t=AT)}"
    assert by["faulty_hang"]["status"] == "failed"
    assert by["faulty_hang"]["message"] == f"plant FMU 'Faulty' {TIMED_OUT.format(call='fmi2Terminate', t=SAMPLES)}"
    assert by["faulty_fine"]["status"] == "ok"
    # one worker ran all three: a crash had taken it down, the nanny would have started another one
    assert len({r["worker"] for r in outcome.rows}) == 1
    assert _isolation_children() == []


def test_an_isolated_plant_that_refuses_a_step_is_named_with_its_call_time_and_message(tmp_path):
    """A status worse than warning in a deferred call (the sub-steps go with the next getReal): its own
    call, time and log message, as in process; the run diverged (no error of the run itself)."""
    from scenarios.examples.tank2_fmu import build_tank2
    fmu = build_tank2(tmp_path / "Tank2.fmu")
    series = np.array([0.5, 0.5, np.nan, 0.5])
    for isolation in ("process", "none"):
        m = Master([FMUSpec("plant", fmu, {"A1": 4.0}, substeps=4, isolation=isolation, timeout=TIMEOUT)], [], 1.0)
        with pytest.raises(MasterError, match=r"^FMU 'plant': fmi2DoStep at t = 2 returned DISCARD: "
                                              r"fmi2DoStep at t = 2: pump1 = nan.*inputs must be finite$") as info:
            m.run(4, {("plant", "pump1"): series, ("plant", "pump2"): series}, record="plant")
        assert len(info.value.partial) == 2 and not info.value.fatal, isolation
    assert _isolation_children() == []


def test_the_child_ends_itself_when_its_master_is_killed(faulty, tmp_path):
    """A master killed while its plant loops (a Dask worker restarted after a sweep's timeout): the child
    process group, which SIGKILL of the master does not reach, ends by its watchdog."""
    code = (f"import sys, numpy as np; sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})\n"
            "from scenarios.cosim.master import FMUSpec, Master\n"
            f"m = Master([FMUSpec('plant', {str(faulty)!r}, {{'fault': 5.0, 'where': 1.0, 'at': 3.0}}, "
            "isolation='process', timeout=600)], [], 1.0)\n"
            "print('running', flush=True)\n"
            "m.run(10, {('plant', 'u'): np.ones(10)}, record='plant')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    children = []
    try:
        assert proc.stdout.readline().strip() == "running"
        master = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        while not children and time.monotonic() < deadline:   # the child is up and looping in fmi2DoStep
            children = [c for c in master.children() if "scenarios.cosim.isolation_child" in " ".join(c.cmdline())]
            time.sleep(0.2)
        (child,) = children
        while child.cpu_times().user < 1.0 and time.monotonic() < deadline:   # spinning in fmi2DoStep
            time.sleep(0.2)
        assert child.cpu_times().user >= 1.0
        proc.kill()
        proc.wait(timeout=30)
        gone, alive = psutil.wait_procs([child], timeout=10)
        assert alive == [] and gone == [child]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for child in children:     # whatever the outcome, nothing of this test keeps running
            if child.is_running():
                os.killpg(child.pid, 9)
        proc.stdout.close()
