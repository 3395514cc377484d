"""Shared fixtures: the paper's Sec. 4 example and its two load cases."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest

from railcosim import physics

#: The tests' folder, its data files and the repository's root (the tests live one folder below, by package).
TESTS = Path(__file__).resolve().parent
DATA = TESTS / "data"
ROOT = TESTS.parent

#: Excitation periods of the paper's cases, s: track 1000 m at 250/3 m/s, aero W = pi/4.
TRACK_PERIOD = 12.0
AERO_PERIOD = 8.0
CASES = {"track": (physics.Excitation.case_track(), TRACK_PERIOD),
         "aero": (physics.Excitation.case_aero(), AERO_PERIOD)}


@pytest.fixture(scope="session")
def paper_vehicle() -> physics.Vehicle:
    return physics.paper_example()


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """The four FMUs of the Sec. 4 example, built once per test session (about 2 s)."""
    from railcosim.fmus.build import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def fmus_dir(fmus) -> Path:
    """The folder of the session's FMUs (what ``vehicle_system(..., fmu_dir=...)`` takes)."""
    return next(iter(fmus.values())).parent


@pytest.fixture(scope="session")
def failing_fmu(tmp_path_factory) -> Path:
    """A pythonfmu FMU whose do_step raises once t reaches its ``fail_time`` (tests/data)."""
    out = tmp_path_factory.mktemp("failing")
    script = DATA / "railcosim_test_failing_fmu.py"
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out)],
                   check=True, capture_output=True, cwd=out)
    return out / "FailingSource.fmu"



def fastest_fmus() -> dict[str, str]:
    """``vehicle_system``/``cosim.run`` keywords for the fastest exact slaves here, for tests of the master
    algorithms (not of the FMI layer): the native FMUs when a C compiler builds them (about 2x faster than
    in-process slaves for Jacobi and Gauss-Seidel), else the in-process slaves. Both are the same physics
    to 1e-12 (tests/fmus/test_native_fmus.py) and step exactly for polynomial inputs."""
    from railcosim.fmus.native import find_compiler

    if find_compiler() is not None:
        return {"fmu_kind": "native", "slaves": "fmu"}
    return {"fmu_kind": "pythonfmu", "slaves": "inprocess"}


def end_of(process: subprocess.Popen, timeout: float) -> tuple[int, str]:
    """The exit status and stderr of a signalled command; the test fails (its session killed) if it does not
    end within ``timeout`` seconds."""
    import os
    import signal

    try:
        _, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        pytest.fail("the command did not end after the signal")
    return process.returncode, err


def wait_until_running(process: subprocess.Popen, metadata_files: Callable[[], Iterable[Path]],
                       timeout: float) -> Path:
    """The first ``metadata.json`` of ``metadata_files()`` whose status is ``running``, polled every 5 ms while
    ``process`` lives; the test fails (and ``process`` is killed) if it ends first or ``timeout`` s pass."""
    import json
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for path in metadata_files():
            try:
                if json.loads(path.read_text())["status"] == "running":
                    return path
            except (OSError, ValueError, KeyError):
                pass
        if process.poll() is not None:
            pytest.fail(f"the run ended before it was seen running: {process.returncode}\n"
                        f"{process.stderr.read() if process.stderr else ''}")
        time.sleep(0.005)
    process.kill()
    pytest.fail("the run did not start")
