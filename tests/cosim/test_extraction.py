"""Bounded extraction and owned temp folders (:mod:`railcosim.cosim.fmi.extraction`)."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from railcosim.cosim import UnsafeArchiveError
from railcosim.cosim.fmi import FmuModel, extraction


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def _gone_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_only_the_members_asked_for_are_extracted_within_the_limits(tmp_path, monkeypatch) -> None:
    archive = _zip(tmp_path / "a.zip", {"x/used.txt": b"used", "zeros.bin": bytes(4 << 20), "text.txt": b"ab" * 1000})
    target = tmp_path / "out"
    target.mkdir()
    extraction.extract_members(archive, target, ["x/used.txt", "text.txt"])
    assert sorted(str(p.relative_to(target)) for p in target.rglob("*") if p.is_file()) == ["text.txt", "x/used.txt"]
    assert (target / "x" / "used.txt").read_bytes() == b"used"  # a small member of repeated text passes any ratio
    with pytest.raises(UnsafeArchiveError, match=r"a\.zip: member 'zeros\.bin' is compressed \d+ times .* limit of "
                                                 r"200"):
        extraction.extract_members(archive, target)
    assert not (target / "zeros.bin").exists()  # refused from the listing, before anything is written
    monkeypatch.setattr(extraction, "MAX_EXTRACTED_BYTES", 3000)
    with pytest.raises(UnsafeArchiveError, match=r"would extract to 4194304 bytes, more than the limit of 3000"):
        extraction.extract_members(archive, target, ["zeros.bin"])
    monkeypatch.setattr(extraction, "MAX_EXTRACTED_BYTES", 2005)  # each member passes; 4 + 2000 + 4 bytes do not
    with pytest.raises(UnsafeArchiveError, match=r"members would extract to 2008 bytes together \(the largest "
                                                 r"'text\.txt'\)"):
        extraction.extract_members(archive, target, ["x/used.txt", "text.txt", "x/used.txt"])


@pytest.mark.parametrize("name", ["../outside.txt", "a/../../outside.txt", "/abs.txt", "c:/drive.txt", "a\\b.txt"])
def test_a_member_whose_path_leaves_the_folder_is_refused(tmp_path, name) -> None:
    archive = _zip(tmp_path / "a.zip", {name: b"x"})
    target = tmp_path / "deep" / "out"
    target.mkdir(parents=True)
    with pytest.raises(UnsafeArchiveError, match="is not a relative path inside the archive"):
        extraction.extract_members(archive, target)
    assert [p for p in tmp_path.rglob("*") if p.is_file() and p != archive] == []


def test_clearing_removes_only_folders_of_gone_processes(tmp_path) -> None:
    gone = _gone_pid()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        folders = {kind: tmp_path / name for kind, name in (
            ("dead fmu", f"railcosim-fmu-{gone}-abc"), ("dead ssp", f"railcosim-ssp-{gone}-d_1"),
            ("live", f"railcosim-fmu-{sleeper.pid}-abc"), ("own", f"railcosim-ssp-{os.getpid()}-abc"),
            ("locked", f"railcosim-fmu-{gone}-locked"), ("no pid", "railcosim-fmu-x1y2z3"),
            ("other", f"something-{gone}-abc"))}
        for folder in folders.values():
            (folder / "sub").mkdir(parents=True)
            (folder / "sub" / "file").write_bytes(b"x")
        with open(folders["locked"] / ".railcosim-owner", "wb") as owner:
            fcntl.flock(owner.fileno(), fcntl.LOCK_EX)  # a live holder in a pid namespace where `gone` means another
            removed = extraction.clear_dead_folders(tmp_path)
        assert sorted(removed) == sorted([folders["dead fmu"], folders["dead ssp"]])
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
            folders[kind].name for kind in ("live", "own", "locked", "no pid", "other"))
    finally:
        sleeper.kill()
        sleeper.wait()


def test_an_fmu_folder_names_its_process_and_holds_its_lock(fmus) -> None:
    model = FmuModel(fmus["Bogie"])
    folder = Path(model.unzip_dir)
    assert folder.name.startswith(f"railcosim-fmu-{os.getpid()}-") and (folder / "modelDescription.xml").is_file()
    with open(folder / ".railcosim-owner", "rb") as other:
        with pytest.raises(BlockingIOError):
            fcntl.flock(other.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
    assert model.remove() and not folder.exists()
    again = Path(model.unzip_dir)  # extracted again into the same path, locked again
    assert again == folder and (folder / ".railcosim-owner").is_file()
    assert model.remove() and not folder.exists()
