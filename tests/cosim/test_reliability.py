"""Failure behaviour of a run (the master's side): interrupts, kills, full disks, memory, FMUs without state.

What is on disk after each kind of ending is checked against the file itself: rows up to the
failure, a consistent last line, and a metadata status that says how the run ended.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from railcosim import cosim, physics
from railcosim.fmus import vehicle_system


@pytest.fixture(scope="module")
def fmu_dir(fmus) -> Path:
    return Path(next(iter(fmus.values()))).parent


def _system(fmu_dir: Path, stop: float = 0.1, step: float = 1e-3):
    return vehicle_system(physics.paper_example(), physics.Excitation.case_track(wavelength=25.0), "full",
                          experiment=cosim.Experiment(0.0, stop, step), fmu_dir=fmu_dir)


def _rows(folder: Path) -> np.ndarray:
    return np.loadtxt(folder / "signals.csv", delimiter=",", skiprows=1, ndmin=2)


class SignalAt(cosim.Observer):
    """Sends a signal to this process at the k-th accepted point (as a user pressing Ctrl-C would)."""

    def __init__(self, k: int, number: int) -> None:
        self.k, self.number, self.seen = k, number, 0

    def step_complete(self, simulation, t, h) -> None:
        self.seen += 1
        if self.seen == self.k:
            os.kill(os.getpid(), self.number)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals need the main thread")
@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_stops_at_a_point_with_everything_flushed(fmu_dir, tmp_path, number) -> None:
    # what the process had (Python's default_int_handler, or SIG_IGN when started in the background by nohup)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    with pytest.raises(cosim.Interrupted, match=signal.Signals(number).name):
        cosim.run(_system(fmu_dir), "gauss-seidel", extrapolation=2, out_dir=tmp_path, observers=[SignalAt(10, number)])
    metadata = json.loads((tmp_path / "metadata.json").read_text())
    assert metadata["status"] == "interrupted" and signal.Signals(number).name in metadata["error"]
    rows = _rows(tmp_path)
    assert rows.shape[0] == 11 and rows[-1, 0] == pytest.approx(0.010)  # the start and the ten accepted points
    assert metadata["end_time"] == rows[-1, 0]
    # the handlers are back as they were: the next run is not interrupted by the flag of the last one
    assert cosim.run(_system(fmu_dir, stop=0.005), "jacobi").status == "completed"
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_a_killed_run_keeps_what_it_recorded_and_is_reported_unfinished(fmu_dir, tmp_path) -> None:
    """SIGKILL (or an FMU calling _exit) cannot be handled: the recorder flushes at least every second."""
    script = textwrap.dedent(f"""
        import os, signal, time
        from railcosim import cosim, physics
        from railcosim.fmus import vehicle_system

        class SlowThenKill(cosim.Observer):
            seen = 0
            def step_complete(self, simulation, t, h):
                self.seen += 1
                if self.seen == 5:
                    time.sleep(1.2)          # the next row is written more than a second after the last flush
                if self.seen == 6:
                    os.kill(os.getpid(), signal.SIGKILL)

        system = vehicle_system(physics.paper_example(), physics.Excitation.case_track(wavelength=25.0), "full",
                                experiment=cosim.Experiment(0.0, 1.0, 1e-3), fmu_dir={str(fmu_dir)!r})
        cosim.run(system, "jacobi", out_dir={str(tmp_path)!r}, observers=[SlowThenKill()])
        """)
    process = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert process.returncode == -signal.SIGKILL
    rows = _rows(tmp_path)
    # nothing older than a second is lost: the rows up to the sleep (t = 0.005 s) were written during it, by
    # the interrupt watchdog's periodic flush or by the next row's flush; that next row (t = 0.006 s, computed
    # just before the kill) is on disk only when the second flush came at that row
    assert rows.shape[0] in (6, 7) and rows[:, 0] == pytest.approx(np.arange(rows.shape[0]) * 1e-3)
    status = cosim.run_status(tmp_path)
    assert status["status"] == "running" and not status["finished"] and "is gone" in status["message"]
    from railcosim.harness.cli import main

    assert main(["info", str(tmp_path)]) == 1  # `railcosim info FOLDER` reports it as not finished
    # and the next run into the same folder says so in its metadata before overwriting it
    result = cosim.run(_system(fmu_dir, stop=0.002), "jacobi", out_dir=tmp_path)
    assert any("did not finish" in warning for warning in result.metadata["warnings"])
    assert main(["info", str(tmp_path)]) == 0


def test_info_reports_an_fmu_without_resources(fmu_dir, tmp_path, capsys) -> None:
    import zipfile

    from railcosim.harness.cli import main

    broken = tmp_path / "Bogie.fmu"
    with zipfile.ZipFile(fmu_dir / "Bogie.fmu") as source, zipfile.ZipFile(broken, "w") as target:
        for item in source.infolist():
            if not item.filename.startswith("resources/"):
                target.writestr(item, source.read(item))
    assert main(["info", str(broken)]) == 1  # a problem found: exit 1, as for a damaged results folder
    assert "resources/ is missing" in capsys.readouterr().out  # was "validation: clean"


def test_results_that_cannot_be_written_are_one_clear_error(fmu_dir, tmp_path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(cosim.RecordingError, match="cannot write the results to .*a_file"):
        cosim.run(_system(fmu_dir, stop=0.005), "jacobi", out_dir=blocker / "run")
    full = tmp_path / "full"  # /dev/full: every write fails with ENOSPC, as on a full disk
    full.mkdir()
    (full / "signals.csv").symlink_to("/dev/full")
    with pytest.raises(cosim.RecordingError, match="No space left on device"):
        cosim.run(_system(fmu_dir, stop=0.005), "jacobi", out_dir=full)


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MB tmpfs (needs root, as on these machines; skipped elsewhere)."""
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount_point)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], capture_output=True)


def test_a_disk_that_fills_during_the_run_leaves_a_consistent_file_and_a_failed_status(fmu_dir, small_disk) -> None:
    folder = small_disk / "run"
    with pytest.raises(cosim.RecordingError, match="No space left on device") as raised:
        cosim.run(_system(fmu_dir, stop=10.0), "jacobi", extrapolation=0, out_dir=folder)
    lines = (folder / "signals.csv").read_text().splitlines()
    width = len(lines[0].split(","))
    assert len(lines) > 10 and all(len(line.split(",")) == width for line in lines[1:])  # no torn last line
    rows = _rows(folder)
    assert "before t = " in str(raised.value) and np.all(np.diff(rows[:, 0]) > 0)
    metadata = json.loads((folder / "metadata.json").read_text())  # the small metadata file still fits
    assert metadata["status"] == "failed" and "No space left on device" in metadata["error"]


_MEMORY_SCRIPT = textwrap.dedent("""
    import sys, tempfile
    from railcosim import cosim, physics
    from railcosim.fmus import vehicle_system
    stop, keep, fmu_dir = float(sys.argv[1]), (None if sys.argv[2] == "none" else float(sys.argv[2])), sys.argv[3]
    system = vehicle_system(physics.paper_example(), physics.Excitation.case_track(wavelength=25.0), "full",
                            experiment=cosim.Experiment(0.0, stop, 1e-3), fmu_dir=fmu_dir)
    cosim.run(system, "jacobi", extrapolation=0, slaves="inprocess", out_dir=tempfile.mkdtemp(), keep=keep)
    # VmHWM: this process's own peak (ru_maxrss would include the parent's peak at the fork, on Linux)
    print(next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")))
    """)


def _peak_rss_kb(fmu_dir: Path, stop: float, keep: float | None) -> int:
    """Peak resident memory (kB) of a fresh process that runs ``stop`` s in 1 ms steps."""
    done = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, str(stop), str(keep).lower(), str(fmu_dir)],
                          capture_output=True, text=True, timeout=300, check=True)
    return int(done.stdout.split()[-1])


@pytest.mark.long  # 105,000 steps in three processes, 2 minutes on two cores: pytest -m long
def test_memory_does_not_grow_with_the_run_length_when_the_results_are_on_disk(fmu_dir) -> None:
    """Peak memory of a run ten times as long (50,000 steps against 5,000) is at most 1.2 times as high."""
    short = _peak_rss_kb(fmu_dir, 5.0, keep=0.1)
    long = _peak_rss_kb(fmu_dir, 50.0, keep=0.1)
    assert long <= 1.2 * short, (short, long)
    # without keep every row stays in memory: the same measure sees the growth (the test can fail)
    everything = _peak_rss_kb(fmu_dir, 50.0, keep=None)
    assert everything > 1.2 * short, (short, everything)


def test_a_run_with_keep_holds_its_tail_and_loads_the_rest(fmu_dir, tmp_path) -> None:
    result = cosim.run(_system(fmu_dir, stop=0.3), "jacobi", out_dir=tmp_path, keep=0.05)
    assert not result.complete and result.time[-1] == pytest.approx(0.3) and result.time[0] >= 0.3 - 0.05 - 1e-9
    whole = result.load()
    assert whole.complete and whole.time.size == 301
    assert np.array_equal(whole["body.displacement[1]"][-result.time.size:], result["body.displacement[1]"])
    full = cosim.run(_system(fmu_dir, stop=0.3), "jacobi")
    assert np.array_equal(whole["body.displacement[1]"], full["body.displacement[1]"])
    with pytest.raises(ValueError, match="keep"):
        cosim.run(_system(fmu_dir, stop=0.3), "jacobi", keep=-1.0)


@pytest.mark.parametrize("algorithm, control", [("iterative", "fixed"), ("newton", "fixed"),
                                                ("gauss-seidel", "richardson")])
def test_what_needs_rollbacks_is_refused_on_fmus_that_cannot_save_state(fmu_dir, algorithm, control,
                                                                        monkeypatch) -> None:
    from railcosim.cosim.slaves import FmuSlave

    monkeypatch.setattr(FmuSlave, "can_save_state", property(lambda self: self.name != "bogie2"), raising=False)
    with pytest.raises(cosim.CosimError, match="'bogie2' cannot save and restore their state"):
        cosim.run(_system(fmu_dir, stop=0.01), algorithm, step_control=control)


def test_fixed_steps_run_on_fmus_that_cannot_save_state_without_rollbacks(fmu_dir, monkeypatch) -> None:
    from railcosim.cosim.slaves import FmuSlave

    monkeypatch.setattr(FmuSlave, "can_save_state", property(lambda self: False), raising=False)
    result = cosim.run(_system(fmu_dir, stop=0.01), "gauss-seidel", extrapolation=2)
    assert result.counters.rollbacks == 0 and result.counters.steps == 10
    assert any("cannot save their state" in warning for warning in result.metadata["warnings"])


def test_a_non_finite_output_names_the_fmu(fmu_dir) -> None:
    class NaNFromCircuit(cosim.Observer):  # a foreign FMU's NaN, as the master sees it after a step
        def step_taken(self, simulation, t, h) -> None:
            if t >= 0.004:
                index = simulation.coupling.output_names.index("circuit2.em_force")
                simulation.coupling.Y[index] = float("nan")

    with pytest.raises(cosim.CosimError, match=r"FMU instance 'circuit2' returned em_force = nan"):
        cosim.run(_system(fmu_dir, stop=0.01), "jacobi", observers=[NaNFromCircuit()])
