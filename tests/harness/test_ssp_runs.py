"""``railcosim run X.ssp``: names that stay labels, run ids from the content, one writer, bounded extraction, no
temp folder left however the run ends (real processes, real signals, ``TMPDIR`` pointed at the test's folder).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import wait_until_running
from railcosim.harness.cli import main

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="flock and signals as on Linux")

TIMEOUT = 90.0
#: What an SSP run may leave in the temp folder: nothing of these.
LEFTOVERS = ("railcosim-fmu-", "railcosim-ssp-")


@pytest.fixture(scope="module")
def archive(fmus_dir, tmp_path_factory) -> Path:
    """The exported SSP of the Sec. 4 example (pythonfmu FMUs), made once."""
    out = tmp_path_factory.mktemp("export")
    assert main(["export", "--out", str(out), "--fmu-dir", str(fmus_dir)]) == 0
    return out / "railcosim.ssp"


def _copy(archive: Path, target: Path, change: dict[str, bytes] | None = None,
          extra: dict[str, bytes] | None = None) -> Path:
    """``archive`` rewritten at ``target``: members replaced by ``change``, ``extra`` ones added (deflated)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(archive) as source, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as copy:
        for info in source.infolist():
            copy.writestr(info.filename, (change or {}).get(info.filename, source.read(info)))
        for name, data in (extra or {}).items():
            copy.writestr(name, data)
    return target


def _ssd(archive: Path) -> bytes:
    with zipfile.ZipFile(archive) as source:
        return source.read("SystemStructure.ssd")


def _with_mass(archive: Path, target: Path, factor: float) -> Path:
    """A copy of ``archive`` whose first ``mass`` parameter binding is multiplied by ``factor``."""
    ssd, count = re.subn(rb'(<ssv:Parameter name="mass">\s*<ssv:Real value=")([^"]+)',
                         lambda m: m[1] + repr(float(m[2]) * factor).encode(), _ssd(archive), count=1)
    assert count == 1
    return _copy(archive, target, {"SystemStructure.ssd": ssd})


def _environment(tmp: Path) -> dict[str, str]:
    tmp.mkdir(parents=True, exist_ok=True)
    return {**os.environ, "TMPDIR": str(tmp)}


def _command(ssp: Path, out: Path, *flags: str) -> list[str]:
    return [sys.executable, "-m", "railcosim", "run", str(ssp), "--quiet", "--out", str(out), *flags]


def _run(ssp: Path, out: Path, tmp: Path, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(_command(ssp, out, *flags), capture_output=True, text=True, timeout=TIMEOUT,
                          env=_environment(tmp))


def _leftovers(tmp: Path) -> list[str]:
    return sorted(path.name for path in tmp.iterdir() if path.name.startswith(LEFTOVERS))


def _used_bytes(tmp: Path) -> int:
    return sum(path.stat().st_size for path in tmp.rglob("*") if path.is_file())


def _run_folders(out: Path, name: str) -> list[Path]:
    return sorted(p for p in (out / name).iterdir() if p.is_dir() and not p.name.startswith("."))


def _start_running(ssp: Path, out: Path, tmp: Path, name: str = "railcosim") -> tuple[subprocess.Popen, Path]:
    """A long SSP run (60 s of simulated time), returned once its ``metadata.json`` says ``running``."""
    process = subprocess.Popen(_command(ssp, out, "--stop", "60"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=_environment(tmp))
    metadata = wait_until_running(process, lambda: (out / name).glob("*/metadata.json"), TIMEOUT)
    return process, metadata.parent


# ---------------------------------------------------------------------------------------------- names and run ids
@pytest.mark.parametrize("file_name", ["...ssp", "a\nb.ssp", "..ssp", "é.ssp", "x" * 200 + ".ssp"])
def test_an_archive_whose_stem_is_not_a_label_exits_2_naming_it_and_writes_nothing(capsys, tmp_path,
                                                                                     file_name) -> None:
    ssp = tmp_path / "in" / file_name
    ssp.parent.mkdir()
    ssp.write_bytes(b"not read: the name is refused first")
    out = tmp_path / "work" / "out"
    code = main(["run", str(ssp), "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    assert f"name (from the file name {file_name!r}" in err and "must be a label" in err, err
    assert not (tmp_path / "work").exists()  # neither --out nor anything beside it


def test_a_name_given_with_set_runs_an_archive_whose_stem_is_not_a_label(capsys, archive, tmp_path) -> None:
    ssp = _copy(archive, tmp_path / "in" / "...ssp")
    out = tmp_path / "work" / "out"
    code = main(["run", str(ssp), "--stop", "0.01", "--quiet", "--json", "--set", "name=renamed", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["name"] == "renamed" and Path(summary["out_dir"]) == out / "renamed" / summary["run_id"]
    assert sorted(p.name for p in (tmp_path / "work").iterdir()) == ["out"]
    assert json.loads((out / "renamed" / summary["run_id"] / "metadata.json").read_text())["status"] == "completed"
    assert main(["run", str(ssp), "--set", "name=../up", "--out", str(out)]) == 2
    assert "--set name = '../up': must be a label" in capsys.readouterr().err


def test_two_archives_of_one_file_name_land_in_different_folders(capsys, archive, tmp_path) -> None:
    first = _copy(archive, tmp_path / "a" / "railcosim.ssp")
    second = _with_mass(archive, tmp_path / "b" / "railcosim.ssp", 1.01)  # the body 1 % heavier
    out = tmp_path / "out"
    summaries = []
    for ssp in (first, second, first):
        assert main(["run", str(ssp), "--stop", "0.02", "--quiet", "--json", "--out", str(out)]) == 0
        summaries.append(json.loads(capsys.readouterr().out))
    ids = [summary["run_id"] for summary in summaries]
    assert ids[0] != ids[1] and ids[2] == ids[0]  # the content decides: a copy of the first is the first again
    folders = _run_folders(out, "railcosim")
    assert [folder.name for folder in folders] == sorted(ids[:2])
    signals = {folder.name: (folder / "signals.csv").read_bytes() for folder in folders}
    assert signals[ids[0]] != signals[ids[1]]  # each folder holds its own archive's run
    for folder in folders:
        metadata = json.loads((folder / "metadata.json").read_text())
        assert metadata["status"] == "completed" and metadata["ssp"]["run_id"] == folder.name
        assert metadata["files"]["signals.csv"]["size"] == (folder / "signals.csv").stat().st_size
    # a flag that changes what is computed changes the id
    assert main(["run", str(first), "--stop", "0.02", "--step", "2e-3", "--quiet", "--json", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["run_id"] not in ids


def test_a_second_ssp_run_into_the_same_folder_is_refused_with_exit_2(capsys, archive, tmp_path) -> None:
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    first, folder = _start_running(archive, out, tmp)
    try:
        first.send_signal(signal.SIGSTOP)  # holds the folder while the second starts (here, in this process)
        code = main(["run", str(archive), "--stop", "60", "--quiet", "--out", str(out)])
    finally:
        first.send_signal(signal.SIGCONT)
        first.send_signal(signal.SIGTERM)
    _, err = first.communicate(timeout=TIMEOUT)
    second = capsys.readouterr().err
    assert code == 2, second
    assert f"railcosim: error: {folder} is being written by process {first.pid}" in second, second
    assert "Traceback" not in second and len(second.strip().splitlines()) == 2, second  # the step line, the error
    assert first.returncode == 130, err
    assert json.loads((folder / "metadata.json").read_text())["status"] == "interrupted"
    assert _leftovers(tmp) == []


# ---------------------------------------------------------------------------------------------- extraction
@pytest.fixture
def tmp(tmp_path, monkeypatch) -> Path:
    """The temp folder of this process's runs (``tempfile.tempdir``; subprocesses get it as ``TMPDIR``)."""
    import tempfile

    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def test_a_zip_bomb_exits_2_naming_archive_and_member_and_leaves_nothing(capsys, archive, tmp_path, tmp) -> None:
    zeros = bytes(20 << 20)  # 20 MB of zeros deflate to about 20 kB: a ratio of about 1000
    bomb = _copy(archive, tmp_path / "bomb.ssp", {"resources/Bogie.fmu": zeros})
    assert bomb.stat().st_size < archive.stat().st_size
    assert main(["run", str(bomb), "--stop", "0.01", "--quiet", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "railcosim: error: bomb.ssp: member 'resources/Bogie.fmu' is compressed" in err, err
    assert "more than the limit of 200" in err and "Traceback" not in err, err
    assert _used_bytes(tmp) == 0 and list(tmp.iterdir()) == []


def test_a_zip_bomb_inside_an_fmu_exits_2_before_the_run(capsys, archive, tmp_path, tmp) -> None:
    with zipfile.ZipFile(archive) as source:
        fmu = source.read("resources/Bogie.fmu")
    inner = tmp_path / "Bogie.fmu"
    inner.write_bytes(fmu)
    with zipfile.ZipFile(inner, "a", zipfile.ZIP_DEFLATED) as bogie:
        bogie.writestr("resources/table.bin", bytes(20 << 20))
    bomb = _copy(archive, tmp_path / "fmubomb.ssp", {"resources/Bogie.fmu": inner.read_bytes()})
    out = tmp_path / "out"
    assert main(["run", str(bomb), "--stop", "0.01", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Bogie.fmu: member 'resources/table.bin' is compressed" in err, err
    assert f"component 'bogie1': FMU '{bomb}/resources/Bogie.fmu'" in err and "Traceback" not in err, err
    assert list(tmp.iterdir()) == [] and not out.exists()


def test_a_run_extracts_only_the_members_used_and_leaves_no_folder(capsys, archive, tmp_path, tmp) -> None:
    # a member the SSD does not name is never written, however large it would be
    ssp = _copy(archive, tmp_path / "railcosim.ssp", extra={"resources/unused.bin": bytes(50 << 20)})
    assert main(["run", str(ssp), "--stop", "0.02", "--quiet", "--json", "--out", str(tmp_path / "out")]) == 0
    assert json.loads(capsys.readouterr().out)["counters"]["steps"] == 20
    assert list(tmp.iterdir()) == []  # removed when the command ends, not only at the interpreter's exit
    # a failed run (exit 1): a negative mass fails the body's fmi2ExitInitializationMode, after the FMUs are extracted
    failing = _with_mass(archive, tmp_path / "failing.ssp", -1.0)
    assert main(["run", str(failing), "--stop", "0.02", "--quiet", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "railcosim: the run failed" in err and "fmi2ExitInitializationMode" in err, err
    assert list(tmp.iterdir()) == []


def test_no_folder_is_left_after_sigterm(archive, tmp_path) -> None:
    # SIGTERM in the middle of the run: exit 130, the rows so far on disk, nothing in the temp folder
    tmp = tmp_path / "tmp"
    process, folder = _start_running(archive, tmp_path / "out", tmp)
    assert any(name.startswith(f"railcosim-fmu-{process.pid}-") for name in _leftovers(tmp))
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 130, err
    assert json.loads((folder / "metadata.json").read_text())["status"] == "interrupted"
    assert _leftovers(tmp) == [], err


def test_the_folders_of_a_killed_run_are_cleared_at_the_next_start_and_a_live_ones_kept(archive, tmp_path) -> None:
    import fcntl

    tmp = tmp_path / "tmp"
    process, _ = _start_running(archive, tmp_path / "killed", tmp)
    killed_pid = process.pid
    process.send_signal(signal.SIGKILL)  # no handler, no atexit: its folders stay
    process.wait(timeout=TIMEOUT)
    left = _leftovers(tmp)
    assert any(name.startswith(f"railcosim-ssp-{killed_pid}-") for name in left), left
    assert any(name.startswith(f"railcosim-fmu-{killed_pid}-") for name in left), left
    # a live process's folder (a sleeping child), and one of a gone pid that a live process still holds locked
    # (as a process in another pid namespace would), are kept
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp / f"railcosim-fmu-{sleeper.pid}-live"
        live.mkdir()
        locked = tmp / f"railcosim-ssp-{killed_pid}-locked"
        locked.mkdir()
        with open(locked / ".railcosim-owner", "wb") as owner:
            fcntl.flock(owner.fileno(), fcntl.LOCK_EX)
            done = _run(archive, tmp_path / "out", tmp, "--stop", "0.01")
            assert done.returncode == 0, done.stderr
            assert _leftovers(tmp) == sorted([live.name, locked.name])
    finally:
        sleeper.kill()
        sleeper.wait()
