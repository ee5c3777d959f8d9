"""Run folders under interrupts, kills and full disks (issue 24, point 6).

``hyperstable simulate`` writes a run folder as one transaction (:func:`scenarios.cosim.files.run_folder`):
every file is staged in a hidden folder inside ``--out`` and renamed into place between two writes of
``status.json``.  Whatever stops a run (SIGINT or SIGKILL at a random moment, a full file system, a file
size limit, an exception while the files are renamed), the folder afterwards is the previous complete
run or is marked incomplete, and none of its visible files is empty or cut short.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import scenarios.cosim.files as files
from hyperstable.cli import main
from scenarios.cosim.files import STAGING_PREFIX, STATUS_FILE, TRUSTED, folder_status
from scenarios.cosim.loop import ResultTable

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = 150
SIMULATE = ["simulate", "--samples", str(SAMPLES), "--backend", "inprocess"]
KILLS = 20


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")


def _visible(out: Path) -> list[Path]:
    """The folder's files a user sees: everything but the hidden lock and staging folders."""
    return sorted(p for p in out.rglob("*") if p.is_file()
                  and not any(part.startswith(".") for part in p.relative_to(out).parts))


def _whole(path: Path) -> str | None:
    """Why ``path`` is not a whole output file, or None: empty, a PNG without its end chunk, JSON that does
    not parse, a CSV with a ragged or cut row."""
    data = path.read_bytes()
    if not data:
        return "empty"
    if path.suffix == ".png" and not (data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82")):
        return "not a whole PNG"
    if path.suffix == ".json":
        try:
            json.loads(data)
        except ValueError:
            return "not whole JSON"
    if path.suffix == ".csv":
        rows = data.decode().splitlines()
        if not data.endswith(b"\n") or len({row.count(",") for row in rows}) != 1:
            return "a cut CSV"
    return None


def check_folder(out: Path, previous: dict | None) -> str:
    """Assert the folder's invariant; return what it holds: ``previous``, ``new`` or ``incomplete``.

    ``previous`` is ``{relative path: bytes}`` of the complete run that was there before.
    """
    for path in _visible(out):
        assert _whole(path) is None, (path, _whole(path))
    status = folder_status(out)
    if previous is not None:
        assert status is not None, "the previous run's status.json is gone"
    if status is None:
        return "empty"
    if status["status"] not in TRUSTED:
        assert status["status"] in ("running", "incomplete"), status
        return "incomplete"
    listed = status["files"]
    visible = {p.relative_to(out).as_posix(): p.stat().st_size for p in _visible(out)}
    visible.pop(STATUS_FILE)
    assert visible == listed, (visible, listed)          # exactly the run's files, at their sizes
    table = ResultTable.from_csv(out / "result.csv")
    assert len(table) == status["run"]["samples"]
    table.close()
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["controller"] == status["run"]["controller"]
    if previous is not None and {n: (out / n).read_bytes() for n in listed} == previous:
        return "previous"
    return "new"


def _snapshot(out: Path) -> dict:
    return {n: (out / n).read_bytes() for n in folder_status(out)["files"]}


@pytest.fixture
def previous_run(tmp_path):
    """A folder holding a complete ``simulate`` run (the pi controller: other files than the default's)."""
    out = tmp_path / "run"
    assert main([*SIMULATE, "--controller", "pi", "--out", str(out)]) == 0
    assert check_folder(out, None) == "new"
    return out


# ------------------------------------------------------------------ kills at random moments
_FORK_SERVER = """
import os, sys
from hyperstable.cli import main          # imported once: each run is a fork, so a kill hits the run itself
for line in sys.stdin:
    argv = line.split()
    pid = os.fork()
    if pid == 0:
        sys.stdin.close()
        sys.stdout = open(os.devnull, "w")       # the pipe carries only the server's pids and exit codes
        err = os.open(f"stderr-{os.getpid()}.txt", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(err, 2)                          # what the run said, for a failure's message
        os._exit(main(argv))
    print(pid, flush=True)
    _, status = os.waitpid(pid, 0)
    print(os.waitstatus_to_exitcode(status), flush=True)
"""


class ForkServer:
    """A child process that has imported the command line and forks one ``hyperstable`` run per request."""

    TIMEOUT = 600

    def __init__(self, cwd: Path):
        self.proc = subprocess.Popen([sys.executable, "-c", _FORK_SERVER], cwd=cwd, env=_env(), text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        # a run that hangs (a lock never released, say) fails the test instead of hanging it
        self.watchdog = threading.Timer(self.TIMEOUT, self._kill)
        self.watchdog.start()

    def _kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)

    def start(self, argv) -> int:
        self.proc.stdin.write(" ".join(argv) + "\n")
        self.proc.stdin.flush()
        return int(self.proc.stdout.readline())

    def wait(self) -> int:
        line = self.proc.stdout.readline()
        assert line, f"a run did not end within {self.TIMEOUT} s of the server's start"
        return int(line)

    def close(self) -> None:
        self.watchdog.cancel()
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        finally:
            self._kill()


def test_timed_interrupts_and_kills_leave_the_previous_run_or_a_folder_marked_incomplete(previous_run):
    """20 runs of the pi controller (seeds 1..20) into a folder holding another run, each stopped by SIGINT
    or SIGKILL at a seeded random moment of a run's duration (the loop, the figures, the renames); after
    each the folder is the previous run, the new run whole, or marked incomplete; never an empty or cut
    file."""
    out = previous_run
    server = ForkServer(out.parent)
    try:
        pi = [*SIMULATE, "--controller", "pi", "--out", str(out)]
        start = time.monotonic()
        server.start(pi)
        assert server.wait() == 0
        duration = time.monotonic() - start
        assert check_folder(out, None) == "new"
        rng = np.random.default_rng(24)
        seen, before = [], _snapshot(out)
        for i in range(KILLS):
            pid = server.start([*pi, "--seed", str(i + 1)])          # each run's metrics.json its own
            time.sleep(rng.uniform(0.0, 1.1) * duration)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGINT if i % 2 else signal.SIGKILL)
            status = server.wait()
            said = out.parent / f"stderr-{pid}.txt"
            assert status in (0, 130, -signal.SIGKILL), (      # 130: main's "interrupted"
                f"run {i} ({'SIGINT' if i % 2 else 'SIGKILL'}) ended with {status}: "
                f"{said.read_text() if said.is_file() else '(no stderr)'}")
            state = check_folder(out, before)
            seen.append(state)
            if state == "new":          # the run finished: the previous of the next one
                before = _snapshot(out)
    finally:
        server.close()
    print("folder states after the kills:", {k: seen.count(k) for k in sorted(set(seen))})
    assert "previous" in seen, seen
    # the next run cleans up the staging folders the killed runs left, and its folder is whole
    assert main([*SIMULATE, "--out", str(out)]) == 0
    assert check_folder(out, None) == "new"
    assert not list(out.glob(STAGING_PREFIX + "*"))


_EARLY_INTERRUPT = """
import os, signal, sys
from hyperstable.cli import main
# SIGINT to this process `delay` seconds from now: the parser takes about 10 ms to build, so the
# first delays land while it is built (the commands' modules and options), the last in the run
signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
signal.setitimer(signal.ITIMER_REAL, float(sys.argv[1]))
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("delay", [0.0005, 0.002, 0.005, 0.5])
def test_an_interrupt_while_the_command_line_is_built_is_reported_as_one(tmp_path, delay):
    """A SIGINT at any moment of a command, also before its options are parsed, ends it with main's one
    line and exit status 130 (an interrupt that escaped main was a traceback and death by SIGINT, -2)."""
    proc = subprocess.run([sys.executable, "-c", _EARLY_INTERRUPT, str(delay), *SIMULATE, "--out",
                           str(tmp_path / "run")], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines() == ["hyperstable: interrupted"], proc.stderr


# ------------------------------------------------------------------ full disks and file size limits
@contextlib.contextmanager
def _tmpfs(folder: Path, size: str):
    folder.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                                           capture_output=True).returncode != 0:
        pytest.skip("no small file system to fill here (mounting a tmpfs needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=True)


@pytest.mark.parametrize("free_kb", [0, 8, 40, 120, 300])
def test_a_full_disk_at_any_moment_leaves_the_previous_run_whole(tmp_path, free_kb, capsys):
    """On a 2 MB tmpfs holding a complete run, a filler leaves ``free_kb`` kB: the new run fails with one
    error line naming the full disk, and the folder is the previous run, byte for byte."""
    with _tmpfs(tmp_path / "disk", "2m") as disk:
        out = disk / "run"
        assert main([*SIMULATE, "--controller", "pi", "--out", str(out)]) == 0
        before = _snapshot(out)
        free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
        with open(disk / "filler", "wb") as fh:
            fh.write(b"\0" * max(0, free - free_kb * 1024))
        capsys.readouterr()
        assert main([*SIMULATE, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("hyperstable: error: ") and "no space left" in err[0], err
        assert check_folder(out, before) == "previous"
        assert not list(out.glob(STAGING_PREFIX + "*"))
        (disk / "filler").unlink()


_LIMITED = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)     # a write past the limit fails with EFBIG
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from hyperstable.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("limit", [0, 1000, 30_000, 70_000])
def test_a_write_that_fails_at_any_size_leaves_the_previous_run_whole(previous_run, limit):
    """A file size limit (RLIMIT_FSIZE in a child process) makes every write past ``limit`` bytes fail, a
    real write failure at a chosen point: metrics.json, result.csv or the first figures."""
    before = _snapshot(previous_run)
    proc = subprocess.run([sys.executable, "-c", _LIMITED, str(limit), *SIMULATE, "--out", str(previous_run)],
                          capture_output=True, text=True, env=_env(), cwd=previous_run.parent, timeout=600)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and "file too large" in err[0], proc.stderr
    assert check_folder(previous_run, before) == "previous"
    assert not list(previous_run.glob(STAGING_PREFIX + "*"))


# ------------------------------------------------------------------ stopped while renaming
def test_a_run_stopped_while_its_files_are_renamed_leaves_the_folder_marked_incomplete(previous_run, monkeypatch,
                                                                                     capsys):
    calls = []
    real = os.replace

    def stop_at_the_third(src, dst):
        if STAGING_PREFIX in str(src) and STAGING_PREFIX not in str(dst):     # the commit's renames only
            calls.append(dst)
            if len(calls) == 3:
                raise KeyboardInterrupt
        return real(src, dst)
    monkeypatch.setattr(files.os, "replace", stop_at_the_third)
    assert main([*SIMULATE, "--out", str(previous_run)]) == 130
    monkeypatch.undo()
    status = folder_status(previous_run)
    assert status["status"] == "incomplete" and "KeyboardInterrupt" in status["message"]
    assert check_folder(previous_run, None) == "incomplete"
    capsys.readouterr()
    assert main(["plot", str(previous_run)]) == 2
    line = capsys.readouterr().err.strip()
    assert "marked 'incomplete' in status.json" in line and "\n" not in line
    assert main([*SIMULATE, "--out", str(previous_run)]) == 0      # the next run makes it whole
    assert check_folder(previous_run, None) == "new"


def test_plot_adds_its_figures_to_the_runs_files(previous_run):
    assert main(["plot", str(previous_run), "--format", "svg"]) == 0
    status = folder_status(previous_run)
    assert status["status"] == "ok" and "outputs.svg" in status["files"] and "outputs.png" in status["files"]
    assert status["run"]["controller"] == "pi"
    assert check_folder(previous_run, None) == "new"


def test_a_staging_folder_of_a_live_run_is_kept_and_that_of_a_dead_one_removed(tmp_path):
    out = tmp_path / "run"
    with files.run_folder(out) as live:
        (live.stage / "result.csv").write_text("time\n0.0\n")
        dead = out / (STAGING_PREFIX + "dead")
        dead.mkdir()
        (dead / ".lock").write_bytes(b"")                     # nobody holds its lock
        with files.run_folder(out) as other:
            assert live.stage.is_dir() and not dead.exists()
            other.commit()
        live.commit()
    assert sorted(p.name for p in out.iterdir()) == [".lock", "result.csv", "status.json"]
    assert folder_status(out)["files"] == {"result.csv": 9}


# ------------------------------------------------------------------ --out checked before any run
@contextlib.contextmanager
def _unwritable(folder: Path):
    """``folder`` made unwritable for this process: a read-only bind mount when root (permission bits do
    not stop root), the permission bits otherwise."""
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            yield "permission denied"
        finally:
            folder.chmod(0o755)
        return
    if subprocess.run(["mount", "--bind", "-o", "ro", str(folder), str(folder)], capture_output=True).returncode:
        pytest.skip("no read-only bind mount here (root, and mount refused)")
    try:
        yield "read-only file system"
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def _one_error_line(capsys, argv) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hyperstable: error: ") and "Traceback" not in cap.err, cap
    assert "scenario paper" not in cap.out and "PI baseline" not in cap.out     # nothing ran
    return lines[0]


@pytest.mark.parametrize("command", [SIMULATE, ["compare", "--samples", "150", "--backend", "inprocess"]],
                         ids=["simulate", "compare"])
def test_an_unwritable_out_is_one_error_line_before_any_run(tmp_path, capsys, command):
    with _unwritable(tmp_path / "ro") as reason:
        line = _one_error_line(capsys, [*command, "--out", str(tmp_path / "ro")])
        assert f"--out {tmp_path / 'ro'}: is not writable: {reason}" in line, line
        line = _one_error_line(capsys, [*command, "--out", str(tmp_path / "ro" / "sub")])
        assert f"--out {tmp_path / 'ro' / 'sub'}: cannot be created: {reason}" in line, line
    (tmp_path / "file").write_text("")
    line = _one_error_line(capsys, [*command, "--out", str(tmp_path / "file")])
    assert f"--out {tmp_path / 'file'}: is a file, not a folder" in line
    line = _one_error_line(capsys, [*command, "--out", str(tmp_path / "file" / "sub")])
    assert f"--out {tmp_path / 'file' / 'sub'}: cannot be created: not a directory" in line


def test_sweep_and_compare_all_check_their_out_before_any_run(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    line = _one_error_line(capsys, ["sweep", str(ROOT / "scenarios" / "sweeps" / "smoke.toml"), "--out",
                                    str(tmp_path / "file")])
    assert f"--out {tmp_path / 'file'}: is a file" in line
    line = _one_error_line(capsys, ["compare", "--all", "--out", str(tmp_path / "file")])
    assert f"--out {tmp_path / 'file'}: is a file" in line
