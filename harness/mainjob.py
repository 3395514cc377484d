"""The main job: the paper's Case I and Case II through the co-simulation, next to the harmonic reference.

For ``Ce`` in {0, 1e4, 5e4, 1e5, 2e5} N s/m, each case runs as a co-simulation of the full
model (the FMUs, Gauss-Seidel coupling with second-order extrapolation, 2 ms steps, three
excitation periods) in parallel worker processes, and is summarised over its last period.
The harmonic solution of both models is computed alongside. Rows keep the keys of the
physics issue's JSON (``case``, ``model``, ``Ce``, ``U1_amplitude``, ``P_in_mean``,
``P_load_mean``, ``P_coil_mean``) plus ``source`` (``"cosim"`` or ``"harmonic"``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from railcosim import fmus
from railcosim.fmus.build import DEFAULT_OUT

from .common import map_in_workers
from .progress import ProgressBar
from .runner import DEFAULT_RESULTS, run_scenario
from .scenario import SCENARIO_DIR, load_scenario
from .summary import PAPER_CE_VALUES, harmonic_summary

__all__ = ["main_job", "format_comparison"]

_CASE_FILES = {"track": SCENARIO_DIR / "case1_track.toml", "aero": SCENARIO_DIR / "case2_aero.toml"}


def _one(job: tuple[str, float, str, str]) -> dict[str, Any]:
    case, ce, out_root, fmu_dir = job
    scenario = load_scenario(_CASE_FILES[case], {"vehicle": {"unit_defaults": {"harvesting_coefficient": ce}}},
                             name=f"{_CASE_FILES[case].stem}")
    _, summary = run_scenario(scenario, out_root=out_root, fmu_dir=fmu_dir, quiet=True)
    summary["case"] = case
    summary["Ce"] = ce  # the requested value (B l is derived from it, so Ce round-trips with round-off)
    return summary


def main_job(out_root: str | Path = DEFAULT_RESULTS, fmu_dir: str | Path = DEFAULT_OUT, workers: int | None = None,
             quiet: bool = False) -> list[dict[str, Any]]:
    """Run the main job; returns co-simulation rows followed by harmonic rows.

    Parameters
    ----------
    out_root : path
        Results folder; runs land in ``out_root/<scenario>/<run-id>/``.
    fmu_dir : path
        Where the FMUs are (built there first if missing or stale).
    workers : int, optional
        Worker processes (default: one per core, at most one per run; 1: in this process).
    quiet : bool
        No progress bar.
    """
    scenario = load_scenario(_CASE_FILES["track"])
    fmus.ensure_fmus(fmus.structure_of(scenario.vehicle), fmu_dir)  # build once, before the workers
    jobs = [(case, ce, str(out_root), str(fmu_dir)) for case in ("track", "aero") for ce in PAPER_CE_VALUES]
    rows = map_in_workers(_one, jobs, workers=workers,
                          progress=ProgressBar("main job", enabled=not quiet, unit="runs"))
    return rows + harmonic_summary()


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """Co-simulation next to the harmonic solution of the same (full) model."""
    harmonic = {(r["case"], r["Ce"]): r for r in rows if r["source"] == "harmonic" and r["model"] == "full"}
    header = (f"{'case':<6} {'Ce [N s/m]':>10}  {'U1 cosim [m]':>13} {'U1 harmonic':>13} {'rel.diff':>9}  "
              f"{'P_load cosim [W]':>16} {'P_load harmonic':>16} {'rel.diff':>9}  {'P_in cosim [W]':>14}")
    lines = [header, "-" * len(header)]
    for row in rows:
        if row["source"] != "cosim":
            continue
        ref = harmonic[(row["case"], row["Ce"])]

        def rel(key: str) -> str:
            if ref[key] == 0.0:
                return f"{'0' if row[key] == 0.0 else 'inf':>9}"
            return f"{abs(row[key] - ref[key]) / abs(ref[key]):9.1e}"

        lines.append(f"{row['case']:<6} {row['Ce']:>10.4g}  {row['U1_amplitude']:>13.7e} {ref['U1_amplitude']:>13.7e} "
                     f"{rel('U1_amplitude')}  {row['P_load_mean']:>16.7e} {ref['P_load_mean']:>16.7e} "
                     f"{rel('P_load_mean')}  {row['P_in_mean']:>14.6e}")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(format_comparison(main_job()), file=sys.stdout)
