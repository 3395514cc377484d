"""railcosim reproduce: the promised files, the CSV behind every plot, and the paper's trend."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path


def test_reproduce_writes_the_figures_and_the_paper_trend(fmus, tmp_path) -> None:
    script = shutil.which("railcosim", path=str(Path(sys.executable).parent))
    fmu_dir = str(next(iter(fmus.values())).parent)
    out = tmp_path / "reproduce"
    result = subprocess.run([script, "reproduce", "--quick", "--json", "--out", str(out), "--results",
                             str(tmp_path / "results"), "--fmu-dir", fmu_dir], capture_output=True, text=True,
                            timeout=900)
    assert result.returncode == 0, result.stderr
    trends = json.loads(result.stdout)
    for name in ("track_time_histories", "track_vs_ce", "aero_time_histories", "aero_vs_ce", "table2_vs_ce"):
        png = out / f"{name}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        with open(out / f"{name}.csv", newline="") as stream:
            rows = list(csv.reader(stream))
        assert len(rows) > 3
    # the paper's headline for both cases: more Ce, less vibration at X_1 and more harvested power
    assert trends["paper_trend_holds"] is True
    for case in ("track", "aero"):
        assert trends[case]["amplitude_falls_with_Ce"] and trends[case]["harvested_power_rises_with_Ce"]
        assert trends[case]["max_relative_difference_to_harmonic"] < 1e-6
    # at the short Table 2 wavelength the effect of Ce is large (there: more damping, more transmission)
    assert abs(trends["table2"]["25"]["amplitude_change"]) > 0.1 > abs(trends["table2"]["1000"]["amplitude_change"])
    assert json.loads((out / "trends.json").read_text()) == trends
