"""railcosim study: the tidy table, the plots, the report, and orders that match the theory."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.long  # 4 minutes on two cores (pytest -m long). Its parts but the importer rows (held inputs on Case I)
# are tested on their own in the default suite: test_cosim_convergence, test_stability, test_model_study
def test_study_writes_table_plots_and_report(fmus, tmp_path) -> None:
    script = shutil.which("railcosim", path=str(Path(sys.executable).parent))
    out = tmp_path / "study"
    result = subprocess.run([script, "study", "--quick", "--json", "--out", str(out), "--fmu-dir",
                             str(next(iter(fmus.values())).parent)], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    output = json.loads(result.stdout)
    orders = output["orders"]
    for name, fitted in orders.items():
        p = int(name.split("p=")[1])
        # quick mode fits the asymptotic range only (0.4 ms and 40 us; the 4 ms run is drawn, not fitted):
        # theory p + 1; the largest deviation measured there is 0.1 (gauss-seidel p=1 on U, 2.10), margin 0.2
        for key in ("error_U1", "error_P_load"):
            assert abs(fitted[key] - (p + 1)) <= 0.2, (name, key, fitted)
    # what another importer (held inputs) gets on Case I at 2 ms, against the harmonic solution:
    # measured +71 % (gauss-seidel) and +88 % (jacobi, which holds every input one step longer)
    importer = output["importer"]
    assert 0.5 < importer["gauss-seidel p=0"]["0.002"] < importer["jacobi p=0"]["0.002"] < 1.2, importer
    with open(out / "study.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    studies = {row["study"] for row in rows}
    assert studies == {"convergence", "stability", "model_error", "importer"}
    # quick: 2 and 1 ms (two steps: a slope, and the step needed extrapolated from it); at 1 ms measured
    # +16 % and +20 %, the full study's values (docs/other-tools.md)
    assert 0.1 < importer["gauss-seidel p=0"]["0.001"] < importer["jacobi p=0"]["0.001"] < 0.3, importer
    held = [r for r in rows if r["study"] == "importer" and not r["parameter"]]
    assert {(r["algorithm"], float(r["step"])) for r in held} == {(a, h) for a in ("gauss-seidel", "jacobi")
                                                                  for h in (2e-3, 1e-3)}
    assert all(float(r["signed_error_P_load"]) == importer[f"{r['algorithm']} p=0"][f"{float(r['step']):g}"]
               for r in held)
    needed = [r for r in rows if r["study"] == "importer" and r["parameter"] == "step_for_error"]
    assert len(needed) == 4 and all(5e-5 < float(r["step"]) < 5e-4 for r in needed)
    stability = [r for r in rows if r["study"] == "stability"]
    assert any(r["stable"] == "False" for r in stability if r["algorithm"] == "jacobi")
    # Newton is stable on the quick grid except where its converged interface, interpolated to second order
    # over a 32 ms step, is itself unstable: Ce = 1e6, p = 2 (rho 1.18; a real run of that point diverges at 2.0 s)
    newton = {(int(r["extrapolation"]), float(r["step"]), float(r["Ce"])): r["stable"] == "True"
              for r in stability if r["algorithm"] == "newton"}
    assert [point for point, stable in newton.items() if not stable] == [(2, 0.032, 1e6)], newton
    for name in ("convergence", "stability", "model_error", "accuracy_vs_cost", "importer"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    report = (out / "report.md").read_text()
    assert "| jacobi | 1 |" in report and "Model error against coupling error" in report
    assert "What other tools get with these FMUs" in report
    assert "| jacobi (fmpy, libcosim, FMU container) | 0.002 |" in report
