"""A run folder has one writer, a finished run is never overwritten, and damaged results are found.

Real ``railcosim run`` processes: the first is paused with SIGSTOP once its ``metadata.json`` says
``running`` (so that the second surely starts while the first holds the folder), then let go.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import wait_until_running
from railcosim.cosim.observers.recorder import Recorder
from railcosim.harness import sweep
from railcosim.harness.scenario_file import scenario_source

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="flock and signals as on Linux")

#: A short scenario (3 excitation periods, in-process slaves, the compiled loop: about a second of stepping).
RUN = ("run", "case2_aero", "--set", "periods=3", "--slaves", "inprocess", "--quiet")
FILES = ("signals.csv", "metadata.json", "summary.json")
TIMEOUT = 60.0


def _command(out: Path, fmu_dir: Path) -> list[str]:
    return [sys.executable, "-m", "railcosim", *RUN, "--out", str(out), "--fmu-dir", str(fmu_dir)]


def _run(out: Path, fmu_dir: Path) -> subprocess.CompletedProcess:
    return subprocess.run(_command(out, fmu_dir), capture_output=True, text=True, timeout=TIMEOUT)


def _start(out: Path, fmu_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(_command(out, fmu_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop_when_running(process: subprocess.Popen, metadata: Path) -> None:
    """Pause ``process`` (SIGSTOP) as soon as ``metadata`` says ``running``."""
    wait_until_running(process, lambda: [metadata], TIMEOUT)
    process.send_signal(signal.SIGSTOP)


def _folder(out: Path) -> Path:
    (folder,) = [path for path in (out / "case2_aero").iterdir() if path.is_dir() and not path.name.startswith(".")]
    return folder


def _contents(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in FILES}


@pytest.fixture(scope="module")
def finished(fmus_dir, tmp_path_factory) -> Path:
    """The results root of one finished run of the short scenario, made once (copy it before changing it)."""
    out = tmp_path_factory.mktemp("finished")
    done = _run(out, fmus_dir)
    assert done.returncode == 0, done.stderr
    return out


def _copy(finished: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the finished run's results root and its run folder."""
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    return out, _folder(out)


def test_a_second_run_into_the_same_folder_is_refused_naming_the_first(fmus_dir, finished, tmp_path) -> None:
    out = tmp_path / "out"
    first = _start(out, fmus_dir)
    try:
        _stop_when_running(first, out / "case2_aero" / _folder(finished).name / "metadata.json")
        second = _run(out, fmus_dir)
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=TIMEOUT)
    assert second.returncode == 2, second.stderr
    line = second.stderr.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line, line
    assert line.startswith("railcosim: error: ") and "is being written by" in line, line
    assert f"process {first.pid} on {socket.gethostname()}" in line and "started" in line, line
    assert first.returncode == 0, err
    folder = _folder(out)
    assert json.loads((folder / "metadata.json").read_text())["status"] == "completed"
    # the first run's results are whole: the same bytes as a run that had the folder to itself
    assert (folder / "signals.csv").read_bytes() == (_folder(finished) / "signals.csv").read_bytes()
    assert subprocess.run([sys.executable, "-m", "railcosim", "info", str(folder)], capture_output=True,
                          text=True).returncode == 0


def test_an_interrupted_rerun_leaves_the_finished_run_as_it_was(fmus_dir, finished, tmp_path) -> None:
    out, folder = _copy(finished, tmp_path)
    before = _contents(folder)
    rerun = _start(out, fmus_dir)
    _stop_when_running(rerun, folder.parent / f".{folder.name}.rerun" / "metadata.json")
    assert _contents(folder) == before  # the re-run writes beside the finished run
    rerun.send_signal(signal.SIGINT)
    rerun.send_signal(signal.SIGCONT)
    _, err = rerun.communicate(timeout=TIMEOUT)
    assert rerun.returncode == 130, err
    assert "Traceback" not in err and f"the finished run in {folder} is kept" in err, err
    assert _contents(folder) == before
    partial = folder.parent / f".{folder.name}.rerun"
    assert json.loads((partial / "metadata.json").read_text())["status"] == "interrupted"
    assert not (partial / "summary.json").exists()
    # a re-run that finishes takes the finished run's place, in the same folder
    again = _run(out, fmus_dir)
    assert again.returncode == 0, again.stderr
    assert _folder(out) == folder and not partial.exists()
    assert (folder / "signals.csv").read_bytes() == before["signals.csv"]
    assert json.loads((folder / "metadata.json").read_text())["status"] == "completed"


def test_a_damaged_signals_file_is_reported_and_recomputed(fmus_dir, finished, tmp_path, monkeypatch) -> None:
    out, folder = _copy(finished, tmp_path)
    metadata = json.loads((folder / "metadata.json").read_text())
    assert set(metadata["files"]) == {"signals.csv", "summary.json"}
    assert metadata["files"]["signals.csv"]["size"] == (folder / "signals.csv").stat().st_size
    job = (str(scenario_source("case2_aero")), {"periods": 3}, str(out), str(fmus_dir))
    ran: list[str] = []

    def run_scenario(scenario, **options):  # noqa: ANN001, ANN003, ANN202 (stands in for the real run)
        ran.append(scenario.run_id)
        return None, {"run_id": scenario.run_id}

    monkeypatch.setattr(sweep, "run_scenario", run_scenario)
    assert sweep._run_case(job)["resumed"] is True and not ran  # intact: the sweep counts it done
    with open(folder / "signals.csv", "r+b") as stream:
        stream.truncate(stream.seek(0, os.SEEK_END) // 2)
    info = subprocess.run([sys.executable, "-m", "railcosim", "info", str(folder)], capture_output=True, text=True)
    assert info.returncode == 1, info.stdout + info.stderr
    assert "signals.csv is damaged" in info.stdout, info.stdout
    assert sweep._run_case(job)["resumed"] is False and ran == [folder.name]  # damaged: computed again


def test_signals_removed_during_a_run_end_it_failed(tmp_path) -> None:
    recorder = Recorder(["a"], tmp_path / "run")
    recorder.start({})
    recorder.record(0.0, [1.0])
    for name in os.listdir(tmp_path / "run"):
        os.unlink(tmp_path / "run" / name)
    os.rmdir(tmp_path / "run")
    with pytest.raises(Exception, match="removed or replaced during the run"):
        recorder.finish("completed")
    assert recorder.metadata["status"] == "failed"


def test_a_results_folder_removed_during_the_run_fails_it_naming_the_folder(fmus_dir, finished, tmp_path) -> None:
    out = tmp_path / "out"
    folder = out / "case2_aero" / _folder(finished).name
    process = _start(out, fmus_dir)
    try:
        _stop_when_running(process, folder / "metadata.json")
        shutil.rmtree(folder)
    finally:
        process.send_signal(signal.SIGCONT)
    _, err = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 1, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith("railcosim: the run failed: ") and f"the results folder {folder} was removed" in err, err
    assert not (folder / "summary.json").exists()


def test_a_results_folder_replaced_during_the_run_is_left_as_it_was_put_there(fmus_dir, finished, tmp_path) -> None:
    """The folder moved away and a finished run copied to its path: the run fails naming the folder and
    writes nothing into what is there now (it wrote its ``failed`` metadata.json over the copy before)."""
    out = tmp_path / "out"
    folder = out / "case2_aero" / _folder(finished).name
    process = _start(out, fmus_dir)
    try:
        _stop_when_running(process, folder / "metadata.json")
        folder.rename(tmp_path / "moved")
        shutil.copytree(_folder(finished), folder)
        before = {p.name: p.read_bytes() for p in folder.iterdir()}
    finally:
        process.send_signal(signal.SIGCONT)
    _, err = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 1 and f"the results folder {folder} was removed or replaced" in err, err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def _short_scenario():  # noqa: ANN202 (a Scenario)
    from railcosim.harness.scenario import load_scenario

    return load_scenario(scenario_source("case2_aero"), {"periods": 3})


@pytest.mark.parametrize("name", ["metadata.json", "summary.json"])
def test_a_full_disk_at_the_final_write_names_the_file_and_ends_failed(fmus_dir, tmp_path, monkeypatch,
                                                                       name) -> None:
    from railcosim.cosim import CosimError
    from railcosim.harness.runner import run_scenario

    write_text = Path.write_text

    def full(self: Path, text: str, *args: object, **options: object) -> int:
        if self.name == f"{name}.tmp" and (name == "summary.json" or '"counters"' in text):  # the final write
            Path(self).touch()  # what a full disk leaves: an empty file
            raise OSError(28, "No space left on device")
        return write_text(self, text, *args, **options)

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(CosimError, match=f"cannot write .*{name}: No space left on device"):
        run_scenario(_short_scenario(), out_root=tmp_path, fmu_dir=fmus_dir, slaves="inprocess")
    folder = _folder(tmp_path)
    assert json.loads((folder / "metadata.json").read_text())["status"] == "failed"
    assert not list(tmp_path.glob("**/*.tmp")) and not (folder / "summary.json").exists()
