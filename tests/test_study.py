"""railcosim study: the tidy table, the plots, the report, and orders that match the theory."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path


def test_study_writes_table_plots_and_report(fmus, tmp_path) -> None:
    script = shutil.which("railcosim", path=str(Path(sys.executable).parent))
    out = tmp_path / "study"
    result = subprocess.run([script, "study", "--quick", "--json", "--out", str(out), "--fmu-dir",
                             str(next(iter(fmus.values())).parent)], capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    orders = json.loads(result.stdout)["orders"]
    for name, fitted in orders.items():
        p = int(name.split("p=")[1])
        # quick mode fits three steps (4 ms .. 40 us) including the pre-asymptotic 4 ms one: jacobi p=2
        # measured 2.63 (2.9-3.0 over the finer steps of tests/test_cosim_convergence.py)
        assert p + 0.55 <= fitted["error_U1"] <= p + 1.5, (name, fitted)
    with open(out / "study.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    studies = {row["study"] for row in rows}
    assert studies == {"convergence", "stability", "model_error"}
    stability = [r for r in rows if r["study"] == "stability"]
    assert any(r["stable"] == "False" for r in stability if r["algorithm"] == "jacobi")
    assert all(r["stable"] == "True" for r in stability if r["algorithm"] == "newton")
    for name in ("convergence", "stability", "model_error", "accuracy_vs_cost"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    report = (out / "report.md").read_text()
    assert "| jacobi | 1 |" in report and "Model error against coupling error" in report
