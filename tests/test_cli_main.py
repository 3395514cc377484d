"""The main job through the real console script."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from railcosim import physics

SCRIPT = shutil.which("railcosim", path=str(Path(sys.executable).parent))
KEYS = {"case", "model", "Ce", "U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean"}


def _run(*args: str) -> subprocess.CompletedProcess:
    assert SCRIPT is not None, "the railcosim console script is not installed next to this Python"
    return subprocess.run([SCRIPT, *args], capture_output=True, text=True, timeout=300)


def test_main_job_json_has_the_contract_keys_and_harmonic_numbers() -> None:
    result = _run("--json")
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)
    assert len(rows) == 2 * 2 * 5
    assert {(r["case"], r["model"]) for r in rows} == {(c, m) for c in ("track", "aero") for m in ("full", "reduced")}
    assert sorted({r["Ce"] for r in rows}) == [0.0, 1e4, 5e4, 1e5, 2e5]
    for row in rows:
        assert KEYS <= set(row)
    # spot-check one row against the physics core directly
    row = next(r for r in rows if r["case"] == "aero" and r["model"] == "reduced" and r["Ce"] == 5e4)
    solution = physics.solve_harmonic(physics.paper_example(5e4), physics.Excitation.case_aero(), "reduced")
    assert row["U1_amplitude"] == pytest.approx(solution.unit_displacement_amplitudes[0], rel=1e-12)
    assert row["P_load_mean"] == pytest.approx(solution.mean_powers()["P_load"], rel=1e-12)
    zero = [r for r in rows if r["Ce"] == 0.0]
    assert all(r["P_load_mean"] == 0.0 and r["P_coil_mean"] == 0.0 for r in zero)


def test_main_job_table() -> None:
    result = _run()
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "U1 amp [m]" in lines[1] and len([line for line in lines if line.startswith(("track", "aero"))]) == 20


def test_unknown_option_exits_2() -> None:
    result = _run("--no-such-option")
    assert result.returncode == 2 and "unrecognized arguments" in result.stderr


def test_build_fmus_command(tmp_path) -> None:
    result = _run("build-fmus", "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    built = sorted(p.name for p in (tmp_path / "out").glob("*.fmu"))
    assert built == ["Bogie.fmu", "Excitation.fmu", "HarvesterCircuit.fmu", "VehicleBody.fmu"]
    result = _run("build-fmus", "--out", str(tmp_path / "four"), "--units", "4", "--modes", "3")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "four" / "VehicleBody_u4m3.fmu").is_file() and (tmp_path / "four" / "Excitation_u4.fmu").is_file()


def test_build_fmus_rejects_bad_structure(tmp_path) -> None:
    result = _run("build-fmus", "--out", str(tmp_path), "--units", "0")
    assert result.returncode == 2 and "n_units = 0" in result.stderr
