"""``railcosim reference`` claims its results folder as a run does: one writer, a summary recorded by size and hash."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

from railcosim.cosim.results import file_record
from railcosim.harness.cli import main
from railcosim.harness.run_folder import RunFolder

REFERENCE = ("reference", "case2_aero", "--model", "harmonic", "--json")


def test_a_reference_claims_its_folder_and_records_its_summary(capsys, tmp_path) -> None:
    out = tmp_path / "out"
    assert main([*REFERENCE, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    folder = Path(summary["out_dir"])
    assert folder == out / "case2_aero" / summary["run_id"] and summary["run_id"].endswith("-reference-harmonic")
    metadata = json.loads((folder / "metadata.json").read_text())
    assert metadata["status"] == "completed" and metadata["kind"] == "reference"
    assert metadata["files"] == {"summary.json": file_record(folder / "summary.json")}
    finished = (folder / "summary.json").read_bytes()
    assert json.loads(finished) == {k: v for k, v in summary.items() if k != "out_dir"}  # as before: no out_dir

    # a second writer while a process holds the folder (this one, as a running reference would) is refused
    with RunFolder(folder):
        assert main([*REFERENCE, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"railcosim: error: {folder} is being written by process {os.getpid()} on {socket.gethostname()}" in err
    assert (folder / "summary.json").read_bytes() == finished

    # a re-run replaces the finished one only once it has finished: the same bytes, nothing left beside it
    assert main([*REFERENCE, "--out", str(out)]) == 0
    capsys.readouterr()
    assert (folder / "summary.json").read_bytes() == finished
    assert sorted(p.name for p in folder.parent.iterdir()) == sorted([folder.name, f".{folder.name}.lock"])
    assert main(["info", str(folder)]) == 0
    capsys.readouterr()

    # a damaged summary is found (exit 1, naming the file)
    (folder / "summary.json").write_bytes(finished.replace(b"harmonic", b"harmonix"))
    assert main(["info", str(folder)]) == 1
    assert "summary.json is damaged" in capsys.readouterr().out + capsys.readouterr().err
