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


def _run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    assert SCRIPT is not None, "the railcosim console script is not installed next to this Python"
    return subprocess.run([SCRIPT, *args], capture_output=True, text=True, timeout=900, cwd=cwd)


def test_main_job_cosimulates_both_cases_and_matches_the_harmonic_solution(tmp_path) -> None:
    """The main job (about a minute): co-simulation of the full model next to the harmonic reference."""
    result = _run("--json", "--out", str(tmp_path / "results"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)
    cosim_rows = [r for r in rows if r["source"] == "cosim"]
    harmonic_rows = [r for r in rows if r["source"] == "harmonic"]
    assert len(cosim_rows) == 10 and len(harmonic_rows) == 20
    assert {(r["case"], r["Ce"]) for r in cosim_rows} == {(c, ce) for c in ("track", "aero")
                                                        for ce in (0.0, 1e4, 5e4, 1e5, 2e5)}
    for row in rows:
        assert KEYS <= set(row)
    for row in cosim_rows:
        assert row["model"] == "full"
        ref = next(h for h in harmonic_rows if (h["case"], h["model"], h["Ce"]) == (row["case"], "full", row["Ce"]))
        # measured: 3e-13 .. 6e-10 on the amplitude, <= 1.1e-8 on the harvested power
        assert row["U1_amplitude"] == pytest.approx(ref["U1_amplitude"], rel=1e-7)
        assert row["P_load_mean"] == pytest.approx(ref["P_load_mean"], rel=1e-6, abs=1e-15)
        # The mean input power at Ce = 0 (aero) is 1/860 of the amplitude of the instantaneous power,
        # so a 5e-9 error of the signal shows as 4.5e-6 of its mean (measured); elsewhere <= 1e-8.
        assert row["P_in_mean"] == pytest.approx(ref["P_in_mean"], rel=1e-5)
    # spot-check one harmonic row against the physics core directly
    row = next(r for r in harmonic_rows if r["case"] == "aero" and r["model"] == "reduced" and r["Ce"] == 5e4)
    solution = physics.solve_harmonic(physics.paper_example(5e4), physics.Excitation.case_aero(), "reduced")
    assert row["U1_amplitude"] == pytest.approx(solution.unit_displacement_amplitudes[0], rel=1e-12)
    assert all(r["P_load_mean"] == 0.0 for r in rows if r["Ce"] == 0.0)
    # results land in results/<scenario>/<run-id>/
    assert {p.name for p in (tmp_path / "results").iterdir()} == {"case1_track", "case2_aero"}
    from railcosim.harness.mainjob import format_comparison
    table = format_comparison(rows).splitlines()
    assert "U1 cosim [m]" in table[0] and len(table) == 12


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
