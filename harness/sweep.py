"""Parameter sweeps: any scenario key over a list or a range, in parallel worker processes.

``railcosim sweep SCENARIO --vary KEY=VALUES [--vary ...]`` runs the Cartesian product of
the values (``KEY=1e4,5e4,1e5``; ``KEY=0:2e5:5`` for 5 evenly spaced values; ``KEY=log:1e3:1e5:3``
for 3 log-spaced values), each case a co-simulation of the scenario with those overrides.

* Cases run in worker processes (threads would not help: every pythonfmu call takes the
  GIL), or on a Dask cluster with ``--scheduler ADDRESS``.
* Each case lands in its own ``results/<scenario>/<run-id>/`` with its summary, so a
  sweep that is stopped resumes without redoing finished cases, and the table is the same
  whatever ran it: rows are in case order and every number comes from a deterministic run.
* The table ``results/<scenario>/sweep-<id>/table.csv`` (and ``table.json``) has one row per
  case: the swept values, the summary (``U1_amplitude``, ``P_in_mean``, ``P_load_mean``,
  ``P_coil_mean``) and the run's counters.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
from pathlib import Path
from typing import Any, Callable

import numpy as np

from railcosim.fmus.build import DEFAULT_OUT

from .common import map_in_workers, merge, nested, toml_value
from .runner import DEFAULT_RESULTS, run_folder, run_scenario
from .scenario import ScenarioError, load_scenario

__all__ = ["parse_vary", "sweep_cases", "run_sweep", "TABLE_COLUMNS"]

#: Summary columns of the sweep table, after the swept keys.
TABLE_COLUMNS = ("U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean", "steps", "iterations", "rollbacks",
                 "fmu_calls", "run_id")


def _number(key: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ScenarioError(f"--vary {key}: {text!r} is not a number") from None


def parse_vary(items: list[str]) -> dict[str, list[Any]]:
    """``["master.step=1e-3,2e-3", "vehicle.unit_defaults.harvesting_coefficient=0:2e5:5"]`` -> values per key."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise ScenarioError(f"--vary {item!r}: expected KEY=V1,V2,... or KEY=start:stop:count")
        text = text.strip()
        parts = text.split(":")
        if parts[0] == "log" and len(parts) == 4:
            count = int(_number(key, parts[3]))
            values: list[Any] = list(np.logspace(np.log10(_number(key, parts[1])), np.log10(_number(key, parts[2])),
                                                 count))
        elif len(parts) == 3:
            count = int(_number(key, parts[2]))
            if count < 1:
                raise ScenarioError(f"--vary {key}: the count {parts[2]!r} must be >= 1")
            values = list(np.linspace(_number(key, parts[0]), _number(key, parts[1]), count))
        else:
            values = [toml_value(piece) for piece in text.split(",")]
        grid[key] = [float(v) if isinstance(v, np.floating) else v for v in values]
    if not grid:
        raise ScenarioError("sweep: give at least one --vary KEY=VALUES")
    return grid


def sweep_cases(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The Cartesian product of the grid as flat ``{key: value}`` cases, in a fixed order."""
    keys = list(grid)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(grid[k] for k in keys))]


def _case_overrides(case: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    overrides = base
    for key, value in case.items():
        overrides = merge(overrides, nested(key, value))
    return overrides


def _run_case(job: tuple[str | None, dict[str, Any], str, str]) -> dict[str, Any]:
    """One case (a top-level function: worker processes and Dask need to pickle it)."""
    source, overrides, out_root, fmu_dir = job
    scenario = load_scenario(source, overrides)
    summary_file = run_folder(out_root, scenario) / "summary.json"
    if summary_file.is_file():  # finished in an earlier, interrupted sweep
        summary = json.loads(summary_file.read_text())
        summary["resumed"] = True
        return summary
    _, summary = run_scenario(scenario, out_root=out_root, fmu_dir=fmu_dir, quiet=True)
    summary["resumed"] = False
    return summary


def run_sweep(source: str | Path | None, grid: dict[str, list[Any]], *, overrides: dict[str, Any] | None = None,
              out_root: str | Path = DEFAULT_RESULTS, fmu_dir: str | Path = DEFAULT_OUT, workers: int | None = None,
              scheduler: str | None = None,
              progress: Callable[[float, float], None] | None = None) -> tuple[list[dict[str, Any]], Path]:
    """Run every case of ``grid`` on the scenario ``source``; returns the rows and the table's folder.

    Parameters
    ----------
    source : path or None
        Scenario file (``None``: the paper's defaults).
    grid : dict
        Values per dotted scenario key (:func:`parse_vary`).
    overrides : dict, optional
        Fixed overrides applied to every case.
    workers : int, optional
        Worker processes (default: the number of cores; 1 runs in this process).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``) to run the cases on instead.
    """
    from railcosim import fmus

    base = overrides or {}
    cases = sweep_cases(grid)
    scenarios = [load_scenario(source, _case_overrides(case, base)) for case in cases]  # validates every case first
    for scenario in {(s.vehicle.n_units, s.vehicle.n_modes): s for s in scenarios}.values():
        fmus.ensure_fmus(fmus.structure_of(scenario.vehicle), fmu_dir)  # build before the workers start
    source_text = None if source is None else str(source)
    jobs = [(source_text, _case_overrides(case, base), str(out_root), str(fmu_dir)) for case in cases]
    if scheduler:
        from dask.distributed import Client

        rows: list[dict[str, Any]] = []
        with Client(scheduler) as client:
            futures = client.map(_run_case, jobs, pure=False)
            for done, future in enumerate(futures, start=1):
                rows.append(future.result())
                if progress:
                    progress(done, len(jobs))
    else:
        rows = map_in_workers(_run_case, jobs, workers=workers, progress=progress)
    table = [{**case, **{k: row.get(k, row.get("counters", {}).get(k)) for k in TABLE_COLUMNS}}
             for case, row in zip(cases, rows, strict=True)]
    identity = hashlib.sha256(json.dumps([source_text, grid, base], sort_keys=True, default=str).encode()).hexdigest()
    folder = Path(out_root) / scenarios[0].name / f"sweep-{identity[:12]}"
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "table.csv", "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(grid) + list(TABLE_COLUMNS))
        writer.writeheader()
        for row in table:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    (folder / "table.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    return rows, folder
