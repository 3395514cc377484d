"""Interrupting ``railcosim run`` while an FMU does not return from ``fmi2DoStep``, or has slowed down.

Real signals to real processes, in both stepping loops. The Excitation FMU of the run is rebuilt
from its own sources around a ``fmi2DoStep`` that stalls as the environment says
(``tests/data/railcosim_test_stalling_dostep.c``: hang for ever after N steps, ignoring every
signal, or sleep before each step after N), or, for pythonfmu, its Python class's ``do_step``
sleeps. Its model description (the GUID) is kept, so the run takes it as the FMU it built. The
FMU writes the communication point of each call that stalls to a trace file: the independent
record of where the run was when the signal came.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, end_of

pytestmark = [pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals as on Linux"),
              pytest.mark.slow]

SCRIPT = shutil.which("railcosim", path=str(Path(sys.executable).parent))
#: Seconds a command may take to reach the stalling step (imports, FMU loading) and, at most, to end.
START_TIMEOUT, END_TIMEOUT = 120.0, 60.0
#: The promise is "within about a second" (the watchdog's grace is 0.5 s, then the rows are written);
#: 2 s leaves a margin for a loaded CI machine (2 cores shared by several jobs, where a thread may wait
#: a few hundred ms for a core), and is still far below what the promise replaces (never, or 26 s).
PROMPT = 2.0
#: Communication step of case1_track (s).
STEP = 2e-3


def _rebuild_excitation(folder: Path, fmu: Path, source: Path) -> None:
    """Replace the Excitation FMU's binary by its own sources compiled with ``source`` around them."""
    from railcosim.fmus.native import find_compiler

    work = folder / "excitation"
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(work)
    (binary,) = (work / "binaries" / "linux64").glob("*.so")
    subprocess.run([find_compiler(), "-shared", "-fPIC", "-O2", "-I", str(work / "sources"), "-o", str(binary),
                    str(source), "-lm"], check=True, capture_output=True, text=True)
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(work.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(work).as_posix())
    shutil.rmtree(work)


@pytest.fixture(scope="module")
def stalling_native(tmp_path_factory) -> Path:
    """An FMU folder whose native Excitation FMU's fmi2DoStep stalls as the environment says."""
    from railcosim.fmus.native import build_native_fmus, find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler")
    folder = tmp_path_factory.mktemp("stalling_native")
    built = build_native_fmus(folder / "native")
    _rebuild_excitation(folder, built["Excitation"], DATA / "railcosim_test_stalling_dostep.c")
    return folder


#: Appended to the pythonfmu Excitation FMU's module: its do_step sleeps after N steps (the environment).
SLOW_PYTHON_STEP = '''
import os as _os, time as _time
_inner_do_step = Excitation.do_step
_taken = [0]
def _slow_do_step(self, current_time, step_size):
    after = int(_os.environ.get("RAILCOSIM_TEST_SLOW_AFTER", "-1"))
    if 0 <= after <= _taken[0]:
        with open(_os.environ["RAILCOSIM_TEST_TRACE"], "a") as trace:
            trace.write("slow %r %r\\n" % (current_time, step_size))
        _time.sleep(float(_os.environ["RAILCOSIM_TEST_SLOW_SECONDS"]))
    _taken[0] += 1
    return _inner_do_step(self, current_time, step_size)
Excitation.do_step = _slow_do_step
'''


@pytest.fixture(scope="module")
def slow_pythonfmu(fmus, tmp_path_factory) -> Path:
    """A folder of the pythonfmu FMUs whose Excitation's do_step sleeps as the environment says."""
    folder = tmp_path_factory.mktemp("slow_pythonfmu")
    for path in fmus.values():
        shutil.copy2(path, folder / path.name)
    fmu = folder / "Excitation.fmu"
    with zipfile.ZipFile(fmu) as archive:
        items = {item.filename: archive.read(item) for item in archive.infolist()}
    module = f"resources/{items['resources/slavemodule.txt'].decode().strip()}.py"
    items[module] += SLOW_PYTHON_STEP.encode()
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in items.items():
            archive.writestr(name, data)
    return folder


#: The runs a test started: killed after it, so that a failing assertion never leaves a run hung in its FMU for ever.
_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_run_outlives_its_test():
    yield
    while _STARTED:
        process = _STARTED.pop()
        if process.poll() is None:
            process.kill()
            process.wait()


def _start(fmu_dir: Path, out: Path, loop: str, *flags: str, **environment: str) -> subprocess.Popen:
    # a session of its own, as in test_interrupt: the signal reaches the command alone
    process = subprocess.Popen([SCRIPT, "run", "case1_track", "--stop", "60", "--out", str(out), "--fmu-dir",
                                str(fmu_dir), "--quiet", "--loop", loop, *flags], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True,
                               env={**os.environ, **environment})
    _STARTED.append(process)
    return process


def _trace(path: Path) -> list[tuple[str, float, float]]:
    if not path.exists():
        return []
    lines = [line.split() for line in path.read_text().splitlines()]
    return [(what, float(t), float(h)) for what, t, h in lines]


def _wait_for(process: subprocess.Popen, trace: Path, what: str, count: int = 1) -> list[tuple[str, float, float]]:
    """Wait until the FMU traced ``count`` calls of kind ``what``; returns the trace."""
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the command ended before it stalled: {process.returncode}\n{process.stderr.read()}")
        lines = _trace(trace)
        if sum(1 for line in lines if line[0] == what) >= count:
            return lines
        time.sleep(0.02)
    process.kill()
    pytest.fail(f"the FMU did not {what}")


def _end(process: subprocess.Popen, sent: float) -> tuple[int, str, float]:
    """The exit status, stderr and the seconds from ``sent`` to the end."""
    code, err = end_of(process, END_TIMEOUT)
    return code, err, time.monotonic() - sent


def _rows(run_dir: Path) -> np.ndarray:
    lines = (run_dir / "signals.csv").read_text().splitlines()
    assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines), "whole rows only"
    return np.array([[float(x) for x in line.split(",")] for line in lines[1:]])


def _one_line(err: str, signame: str, run_dir: Path) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"railcosim: interrupted by {signame}") and \
        lines[0].endswith(f"the results so far are in {run_dir}"), err
    return lines[0]


@pytest.mark.parametrize("loop", ["python", "compiled"])
@pytest.mark.parametrize("signals", [("SIGINT", "SIGINT"), ("SIGTERM",)], ids=["ctrl-c-twice", "sigterm"])
def test_a_run_stuck_inside_fmi2dostep_ends_within_a_second_with_its_rows(stalling_native, tmp_path, loop,
                                                                          signals) -> None:
    out, trace = tmp_path / "out", tmp_path / "trace"
    process = _start(stalling_native, out, loop, "--fmu-kind", "native", RAILCOSIM_TEST_HANG_AFTER="400",
                     RAILCOSIM_TEST_TRACE=str(trace))
    ((_, t_hang, h),) = _wait_for(process, trace, "hang")
    assert h == pytest.approx(STEP, rel=1e-12) and t_hang > 0.5  # (400 calls: start-up iterations, then steps)
    (run_dir,) = [path.parent for path in out.glob("case1_track/*/signals.csv")]
    # what a SIGKILL now would leave: every row before the stuck step, flushed within a second by the
    # watchdog thread while the stepping thread is stuck (the compiled loop's block in progress too)
    time.sleep(1.6)
    before = _rows(run_dir)
    assert before[-1, 0] == t_hang and before[:, 0] == pytest.approx(np.arange(before.shape[0]) * STEP, abs=1e-12)
    if signals == ("SIGINT", "SIGINT"):
        process.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert process.poll() is None  # a first Ctrl-C only asks for a stop at the next point, however long
    sent = time.monotonic()
    process.send_signal(getattr(signal, signals[-1]))
    code, err, elapsed = _end(process, sent)
    assert code == 130, err
    assert elapsed < PROMPT, elapsed
    line = _one_line(err, signals[0], run_dir)
    assert f"at t = {t_hang:.9g} s" in line and "instance 'excitation' did not return from fmi2DoStep within 0.5 s" \
        in line, line
    metadata = json.loads((run_dir / "metadata.json").read_text())
    assert metadata["status"] == "interrupted" and metadata["end_time"] == t_hang
    assert metadata["loop"]["used"] == loop
    rows = _rows(run_dir)
    assert np.array_equal(rows, before)  # every row up to the stuck step, each once
    assert metadata["files"]["signals.csv"]["size"] == (run_dir / "signals.csv").stat().st_size
    assert not (run_dir / "summary.json").exists()


def test_a_ctrl_c_stops_the_compiled_loop_within_a_step_when_an_fmu_slows_down(stalling_native, tmp_path) -> None:
    """The compiled loop's block is sized from the fast steps before (256 steps of 1 ms here); at 50 ms a
    step that block would take 13 s. The C loop reads the stop flag after every step."""
    out, trace = tmp_path / "out", tmp_path / "trace"
    process = _start(stalling_native, out, "compiled", "--fmu-kind", "native", RAILCOSIM_TEST_SLOW_AFTER="300",
                     RAILCOSIM_TEST_SLOW_SECONDS="0.05", RAILCOSIM_TEST_TRACE=str(trace))
    _wait_for(process, trace, "slow", count=4)
    begun = len(_trace(trace))
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    code, err, elapsed = _end(process, sent)
    assert code == 130, err
    lines = _trace(trace)
    assert len(lines) - begun <= 1, lines[begun - 1:]  # the step in progress (or begun as the signal came)
    (run_dir,) = [path.parent for path in out.glob("case1_track/*/signals.csv")]
    rows = _rows(run_dir)
    _, t_last, h = lines[-1]
    assert rows[-1, 0] == pytest.approx(t_last + h, rel=1e-12)  # that step completed, and the run stopped
    assert elapsed < PROMPT, elapsed  # a step of 50 ms, then the clean stop (before: the block's 13 s)
    metadata = json.loads((run_dir / "metadata.json").read_text())
    assert metadata["status"] == "interrupted" and metadata["loop"]["used"] == "compiled"
    _one_line(err, "SIGINT", run_dir)
    assert "did not return" not in err  # a clean stop at the point


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_a_double_ctrl_c_on_a_pythonfmu_run_is_an_interruption_not_an_fmu_failure(slow_pythonfmu, tmp_path,
                                                                                  loop) -> None:
    """Both SIGINTs come while the FMU's Python do_step runs: a handler that raised there made the FMU
    report an error (the run ``failed``, exit 1)."""
    out, trace = tmp_path / "out", tmp_path / "trace"
    process = _start(slow_pythonfmu, out, loop, RAILCOSIM_TEST_SLOW_AFTER="50", RAILCOSIM_TEST_SLOW_SECONDS="0.2",
                     RAILCOSIM_TEST_TRACE=str(trace))
    _wait_for(process, trace, "slow")
    time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    time.sleep(0.05)
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    code, err, elapsed = _end(process, sent)
    assert code == 130, err
    assert elapsed < PROMPT, elapsed
    (run_dir,) = [path.parent for path in out.glob("case1_track/*/signals.csv")]
    _one_line(err, "SIGINT", run_dir)
    metadata = json.loads((run_dir / "metadata.json").read_text())
    assert metadata["status"] == "interrupted", metadata.get("error")
    _, t_slow, h = _trace(trace)[0]
    rows = _rows(run_dir)
    # stopped after the step in progress (or, had it not returned within the grace, before it)
    assert rows[-1, 0] == pytest.approx(t_slow + h, rel=1e-12) or rows[-1, 0] == t_slow
