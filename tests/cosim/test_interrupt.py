"""Interrupting ``railcosim run`` and ``railcosim sweep``: one line, exit 130, results kept, no process left.

Real commands in subprocesses get SIGINT or SIGTERM once they are stepping (``signals.csv``
has rows), or SIGKILL (the sweep's parent). Two kinds of checks:

* the command line's side (``harness``): exit status 130, one line on stderr saying that it
  was interrupted and where the results so far are, no traceback, and no worker process
  left behind, also when the sweep's parent is killed with SIGKILL;
* the co-simulation's side (the ``cosim.run`` interruption contract: on SIGINT or SIGTERM it
  stops at the next step boundary, flushes and writes ``metadata.json`` with status
  ``"interrupted"``): the asserts in :func:`_assert_saved_as_interrupted`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import end_of

psutil = pytest.importorskip("psutil")

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and prctl as on Linux")

SCRIPT = shutil.which("railcosim", path=str(Path(sys.executable).parent))
#: Seconds a command may take to start stepping (imports, FMU loading) and to end after a signal.
START_TIMEOUT, END_TIMEOUT = 120.0, 60.0


@pytest.fixture(scope="module")
def fmu_dir(fmus) -> str:
    return str(next(iter(fmus.values())).parent)


def _start(*args: str) -> subprocess.Popen:
    # a session of its own: a signal to the group reaches the command and its workers, as Ctrl-C in a terminal does
    return subprocess.Popen([SCRIPT, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_until_stepping(process: subprocess.Popen, out: Path, rows: int = 5) -> list[Path]:
    """Wait until a ``signals.csv`` below ``out`` has ``rows`` data rows; returns the run folders seen so far."""
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the command ended before it was interrupted: {process.returncode}\n{process.stderr.read()}")
        files = sorted(out.glob("**/signals.csv"))
        for path in files:
            with open(path, encoding="utf-8") as stream:
                if sum(1 for _ in stream) > rows:
                    return [f.parent for f in files]
        time.sleep(0.1)
    process.kill()
    pytest.fail("the command did not start stepping")


def _descendants(pid: int) -> list[psutil.Process]:
    return psutil.Process(pid).children(recursive=True)


def _assert_all_ended(processes: list[psutil.Process], timeout: float = 15.0) -> None:
    """Every process has ended (a zombie waiting for a reaper counts as ended: it runs no more code)."""
    deadline = time.monotonic() + timeout
    alive = processes
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.1)
    assert not alive, f"left behind: {[(p.pid, p.cmdline()) for p in alive]}"


def _end(process: subprocess.Popen) -> tuple[int, str]:
    return end_of(process, END_TIMEOUT)


def _assert_one_line(err: str, signame: str) -> str:
    """The command line's side: one line saying that it was interrupted (by which signal), no traceback."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"railcosim: interrupted by {signame}"), err
    return lines[0]


def _assert_saved_as_interrupted(run_dir: Path, stop: float) -> None:
    """The co-simulation's side (cosim.run's interruption contract): stopped at a step, flushed, status interrupted."""
    metadata = json.loads((run_dir / "metadata.json").read_text())
    assert metadata["status"] == "interrupted", f"cosim contract: metadata.json status of {run_dir}"
    rows = (run_dir / "signals.csv").read_text().splitlines()
    assert len(rows) > 2 and all(len(row.split(",")) == len(rows[0].split(",")) for row in rows), \
        "cosim contract: signals.csv holds whole rows up to the interruption"
    assert 0 < float(rows[-1].split(",")[0]) < stop, "cosim contract: the run stopped before its end"
    assert not (run_dir / "summary.json").exists()  # an interrupted run is not a finished case


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_an_interrupted_run_says_where_its_results_are_and_exits_130(fmu_dir, tmp_path, signame) -> None:
    out = tmp_path / "out"
    process = _start("run", "case1_track", "--stop", "60", "--out", str(out), "--fmu-dir", fmu_dir, "--quiet")
    (run_dir,) = _wait_until_stepping(process, out)
    children = _descendants(process.pid)
    process.send_signal(getattr(signal, signame))
    code, err = _end(process)
    assert code == 130, err
    line = _assert_one_line(err, signame)
    assert line.endswith(f"the results so far are in {run_dir}"), line
    _assert_all_ended(children)
    _assert_saved_as_interrupted(run_dir, stop=60.0)


SWEEP = ("sweep", "case2_aero", "--vary", "vehicle.unit_defaults.harvesting_coefficient=1e4,2e4,3e4,4e4",
         "--set", "duration=60", "--workers", "2", "--quiet")


@pytest.mark.parametrize("signame, to_group", [("SIGINT", False), ("SIGTERM", False), ("SIGINT", True)],
                         ids=["SIGINT", "SIGTERM", "SIGINT-to-the-group"])
def test_an_interrupted_sweep_stops_its_workers_and_exits_130(fmu_dir, tmp_path, signame, to_group) -> None:
    out = tmp_path / "out"
    process = _start(*SWEEP, "--out", str(out), "--fmu-dir", fmu_dir)
    _wait_until_stepping(process, out)
    workers = _descendants(process.pid)
    assert len(workers) >= 2
    if to_group:  # Ctrl-C in a terminal: the parent and its workers get SIGINT
        os.killpg(process.pid, getattr(signal, signame))
    else:
        process.send_signal(getattr(signal, signame))
    code, err = _end(process)
    assert code == 130, err
    line = _assert_one_line(err, signame)
    assert f"the results so far are in {out}" in line and "the same command resumes the sweep" in line, line
    _assert_all_ended(workers)
    started = sorted(path.parent for path in out.glob("case2_aero/*/metadata.json"))
    assert 1 <= len(started) <= 2  # queued cases did not start after the signal
    for run_dir in started:
        _assert_saved_as_interrupted(run_dir, stop=60.0)


def test_the_workers_of_a_killed_sweep_end_with_it(fmu_dir, tmp_path) -> None:
    out = tmp_path / "out"
    process = _start(*SWEEP, "--out", str(out), "--fmu-dir", fmu_dir)
    _wait_until_stepping(process, out)
    workers = _descendants(process.pid)
    assert len(workers) >= 2
    process.kill()  # SIGKILL: the parent can do nothing; the kernel tells the workers (PR_SET_PDEATHSIG)
    process.communicate(timeout=END_TIMEOUT)
    _assert_all_ended(workers)
    started = sorted(path.parent for path in out.glob("case2_aero/*/metadata.json"))
    assert 1 <= len(started) <= 2  # they did not go on with the queued cases
    for run_dir in started:  # each got SIGTERM from the kernel, which the co-simulation handles
        _assert_saved_as_interrupted(run_dir, stop=60.0)
