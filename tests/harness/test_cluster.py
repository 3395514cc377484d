"""Sweeps on a real Dask cluster (a scheduler here, `dask worker` processes) that lose workers or are stopped.

Each test kills or interrupts real processes with real signals: a lost worker's case stops and is
started again on another worker, or, with no worker left, the sweep stops after --worker-timeout
naming the scheduler; Ctrl-C cancels the running case on the cluster.
"""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import fastest_fmus

distributed = pytest.importorskip("distributed")

# after the skip: Dask is optional
from railcosim.harness.cluster import WorkerWatch, WorkersLost, failure_of  # noqa: E402
from railcosim.harness.run_folder import finished, lock_path  # noqa: E402
from railcosim.harness.runner import scenario_system  # noqa: E402
from railcosim.harness.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

KIND = fastest_fmus()["fmu_kind"]
SCENARIO = SCENARIO_DIR / "case2_aero.toml"
#: A case that ends in well under a second, and one that steps for minutes unless stopped.
SHORT, LONG = 1, 300
SETTINGS = ["--set", "master.step=4e-3", "--set", f"fmu_kind={KIND}"]
RAILCOSIM = shutil.which("railcosim", path=str(Path(sys.executable).parent))
DASK = shutil.which("dask", path=str(Path(sys.executable).parent))


@pytest.fixture(scope="module")
def fmu_dir(fmus) -> str:
    folder = str(next(iter(fmus.values())).parent)
    scenario_system(load_scenario(SCENARIO, {"fmu_kind": KIND}), folder)  # built once, not in each sweep
    return folder


@pytest.fixture(scope="module")
def scheduler():
    """A scheduler in this process (no workers of its own) and a client to watch it."""
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        yield cluster.scheduler_address, client


def _worker(address: str, client, count: int) -> subprocess.Popen:
    """A `dask worker` process with one thread and no nanny (killing it loses it); returns once ``count`` are up."""
    process = subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client.wait_for_workers(count, timeout=60)
    return process


def _end(workers: list[subprocess.Popen], client) -> None:
    """Kill the workers and wait until the scheduler has seen them go (the next test counts its own)."""
    for worker in workers:
        worker.kill()
        worker.wait()
    deadline = time.monotonic() + 30
    while client.nthreads() and time.monotonic() < deadline:
        time.sleep(0.1)


def _sweep(address: str, out: Path, fmu_dir: str, periods: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([RAILCOSIM, "sweep", "case2_aero", "--vary", f"periods={periods}", *SETTINGS,
                             "--out", str(out), "--fmu-dir", fmu_dir, "--scheduler", address, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _case_folder(out: Path, periods: int) -> Path:
    overrides = {"periods": periods, "master": {"step": 4e-3}, "fmu_kind": KIND}
    scenario = load_scenario(SCENARIO, overrides)
    return out / scenario.name / scenario.run_id


def _status(folder: Path) -> str | None:
    try:
        return json.loads((folder / "metadata.json").read_text())["status"]
    except (OSError, ValueError, KeyError):
        return None


def _rows(folder: Path) -> int:
    with open(folder / "signals.csv", "rb") as stream:
        return sum(1 for _ in stream)


def _wait_running(folder: Path, sweep: subprocess.Popen, timeout: float = 240.0) -> int:
    """Wait until the case in ``folder`` is stepping; returns the pid of the process running it.

    The bound is generous because the wait holds two Python start-ups (the sweep's and the case
    process's, about 2 s of CPU each) and one case's start, which took up to a minute when the
    test machine was loaded 7 times over; the case usually steps within 10 s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert sweep.poll() is None, sweep.communicate()
        if _status(folder) == "running" and _rows(folder) > 1:
            return json.loads(lock_path(folder).read_text())["pid"]
        time.sleep(0.1)
    raise AssertionError(f"the case in {folder} did not start within {timeout} s")


def _rows_or_zero(folder: Path) -> int:
    try:
        return _rows(folder)
    except OSError:
        return 0


def _holder(folder: Path) -> int | None:
    try:
        return json.loads(lock_path(folder).read_text())["pid"]
    except (OSError, ValueError, KeyError):
        return None


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().split(")")[-1].split()[0] == "Z"  # a zombie steps no more
    except FileNotFoundError:
        return True


def _parent(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as stream:
        return int(stream.read().split(")")[-1].split()[1])


# `long` (make test-long): real worker processes started, killed and waited for take 20-40 s of wall time each, most of
# it waiting on process start-up; the case process, the timeout and the message keep cheap tests in the default suite
@pytest.mark.long  # real processes: about 2 s of CPU for each of the sweep, the workers and the case processes
def test_a_lost_worker_s_case_runs_again_on_another_and_losing_the_last_stops_the_sweep(scheduler, fmu_dir,
                                                                                         tmp_path) -> None:
    address, client = scheduler
    workers = [_worker(address, client, 1), _worker(address, client, 2)]
    try:
        sweep = _sweep(address, tmp_path, fmu_dir, f"{SHORT},{LONG}", "--worker-timeout", "1")
        lost = _case_folder(tmp_path, LONG)
        first = _wait_running(lost, sweep)
        while not finished(_case_folder(tmp_path, SHORT)):  # on the other worker, meanwhile
            assert sweep.poll() is None, sweep.communicate()
            time.sleep(0.1)
        killed = next(worker for worker in workers if worker.pid == _parent(first))
        other = next(worker for worker in workers if worker is not killed)
        killed.send_signal(signal.SIGTERM)  # a worker shut down: its case stops at once, not at its end
        deadline = time.monotonic() + 240  # the lost case is started again (a new process) on the other worker
        while time.monotonic() < deadline and not (_gone(first) and _rows_or_zero(lost) > 1
                                                  and _holder(lost) not in (None, first)):
            assert sweep.poll() is None, sweep.communicate()
            time.sleep(0.1)
        second = _wait_running(lost, sweep)
        assert second != first and _parent(second) == other.pid and _gone(first)
        other.send_signal(signal.SIGKILL)  # now the only worker
        killed_at = time.monotonic()
        _, stderr = sweep.communicate(timeout=30)
        took = time.monotonic() - killed_at
    finally:
        _end(workers, client)
    assert sweep.returncode == 1, stderr
    assert f"a Dask worker left {address} (2 -> 1): the case it was running starts again on another worker" in stderr
    assert f"the Dask scheduler at {address} has no worker: waiting up to 1 s" in stderr  # the progress line
    assert re.search(rf"railcosim: error: the Dask scheduler at {re.escape(address)} had no worker for 1\.\d s "
                     r"\(--worker-timeout 1\); 1 of 2 cases had finished", stderr) and "Traceback" not in stderr
    # 1 s without a worker, seen within a poll (0.25 s) of the kill, then the cancel: within a few seconds
    assert 1.0 < took < 6.0, (took, stderr)
    deadline = time.monotonic() + 10  # the case process got SIGTERM when its worker died: it saves and ends
    while not (_gone(second) and _status(lost) == "interrupted") and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _gone(second) and _status(lost) == "interrupted" and not finished(lost)
    assert not any(client.processing().values())  # the scheduler holds no case
    # the finished case is kept and marked done: a later sweep reads it back instead of running it
    again = subprocess.run([RAILCOSIM, "sweep", "case2_aero", "--vary", f"periods={SHORT}", *SETTINGS,
                            "--out", str(tmp_path), "--fmu-dir", fmu_dir, "--workers", "1"],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "1 cases (1 from an earlier run)" in again.stdout, again.stderr


@pytest.mark.long  # as above: 20-40 s of wall time, in make test-long
def test_interrupting_a_sweep_on_a_cluster_cancels_and_stops_its_running_case(scheduler, fmu_dir, tmp_path) -> None:
    address, client = scheduler
    worker = _worker(address, client, 1)
    folder = _case_folder(tmp_path, LONG)
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):  # the second sweep runs the interrupted case again
            sweep = _sweep(address, tmp_path, fmu_dir, str(LONG))
            running = _wait_running(folder, sweep)
            assert _parent(running) == worker.pid  # the case runs in a process of the worker's own
            sweep.send_signal(signum)
            _, stderr = sweep.communicate(timeout=30)
            assert sweep.returncode == 130, stderr
            assert f"interrupted by {signal.Signals(signum).name}" in stderr and "Traceback" not in stderr
            # once the sweep has ended its case has stopped on the cluster: saved as interrupted, no longer stepping
            assert _status(folder) == "interrupted" and _gone(running)
            rows = _rows(folder)
            time.sleep(0.5)
            assert _rows(folder) == rows and rows < LONG * 2000  # the whole case is 2000 steps a period
            assert worker.poll() is None and len(client.nthreads()) == 1  # the worker itself goes on serving
            assert not any(client.run(lambda dask_worker: list(dask_worker.state.tasks)).values())  # no task left
            assert not any(client.processing().values())
    finally:
        _end([worker], client)


def test_the_timeout_counts_from_when_the_cluster_was_first_seen_without_a_worker() -> None:
    """The client side on its own, with a scheduler that says what it is told to (no cluster needed)."""

    class Scheduler:
        workers: dict = {}

        def nthreads(self) -> dict:
            return self.workers

    notes: list[str] = []
    fake = Scheduler()
    watch = WorkerWatch(fake, "tcp://here:1", 0.3, notes.append)
    fake.workers = {"a": 1, "b": 1}
    watch.check(0, 3)
    fake.workers = {"a": 1}
    watch.check(0, 3)
    fake.workers = {}
    watch.check(1, 3)
    time.sleep(0.2)
    watch.check(1, 3)  # 0.2 s without a worker: still waiting
    fake.workers = {"c": 1}
    watch.check(1, 3)  # one came back: the clock starts again
    fake.workers = {}
    watch.check(1, 3)
    time.sleep(0.2)
    watch.check(1, 3)
    time.sleep(0.2)
    with pytest.raises(WorkersLost, match=r"tcp://here:1 had no worker for 0\.\d s \(--worker-timeout 0.3\); 1 of 3"):
        watch.check(1, 3)
    assert notes == ["a Dask worker left tcp://here:1 (2 -> 1): the case it was running starts again on another "
                     "worker",
                     "the Dask scheduler at tcp://here:1 has no worker: waiting up to 0.3 s for a worker "
                     "(--worker-timeout); 1 of 3 cases done",
                     "1 Dask worker on tcp://here:1: going on",
                     "the Dask scheduler at tcp://here:1 has no worker: waiting up to 0.3 s for a worker "
                     "(--worker-timeout); 1 of 3 cases done"]


def test_a_case_lost_with_its_worker_too_often_is_named_with_the_scheduler_s_setting() -> None:
    from distributed.scheduler import KilledWorker

    class Future:
        def __init__(self, error: BaseException) -> None:
            self.error = error

        def exception(self) -> BaseException:
            return self.error

    lost = failure_of(Future(KilledWorker("run_on_worker-1", None, 5)), 6, "tcp://here:1")
    assert isinstance(lost, WorkersLost) and str(lost) == (
        "case 7 was lost with its Dask worker 6 times in a row on tcp://here:1 "
        "(distributed.scheduler.allowed-failures = 5): does it kill its worker (memory?)")
    own = ValueError("a case's own error")
    assert failure_of(Future(own), 0, "tcp://here:1") is own  # raised as it is
