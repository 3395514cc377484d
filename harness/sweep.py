"""Parameter sweeps: any scenario key over a list or a range, in parallel worker processes.

``railcosim sweep SCENARIO --vary KEY=VALUES`` runs the Cartesian product of the values, each
case a co-simulation in its own results folder (so a stopped sweep resumes), and writes one
table of the summaries (``sweep-<id>/table.csv`` and ``table.json``).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from railcosim.fmus.build import DEFAULT_OUT

from .cases import finished_result, map_jobs
from .cluster import DEFAULT_WORKER_TIMEOUT
from .overrides import merge, nested, parse_overrides, toml_value
from .run_folder import FolderBusyError, finished
from .runner import DEFAULT_RESULTS, check_system, run_folder, run_scenario, scenario_system
from .scenario import Scenario, ScenarioError, load_scenario

__all__ = ["parse_vary", "sweep_cases", "run_sweep", "sweep_command", "TABLE_COLUMNS", "MAX_CASES"]

#: Most cases a sweep runs unless told otherwise (``--max-cases``): each case is a co-simulation, and a
#: mistyped count (``0:1e5:100000000``) would otherwise take gigabytes before the first case starts.
MAX_CASES = 10000
#: Keys every finished case's summary has (a damaged ``summary.json`` lacks them).
_SUMMARY_KEYS = ("run_id", "U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean", "counters")

#: Summary columns of the sweep table, after the swept keys.
#: Seconds a case on a cluster waits for its folder held by another process (a lost worker's case still saving)
_FOLDER_WAIT = 20.0
_BUSY_POLL = 0.25

TABLE_COLUMNS = ("U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean", "steps", "iterations", "rollbacks",
                 "fmu_calls", "run_id")


def _number(key: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"--vary {key}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"--vary {key}: {text!r} must be a finite number")
    return value


def _count(key: str, text: str) -> int:
    """The count of ``start:stop:count``: a whole number >= 1 (``5``, ``1e3``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1 and value.is_integer()):
        raise ScenarioError(f"--vary {key}: the count {text.strip()!r} must be a whole number >= 1")
    return int(value)


def _vary_item(item: str) -> tuple[str, list[str], int]:
    """``KEY=VALUES`` split into the key, the parts of its values and how many values they give (nothing made yet)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key or not text.strip():
        raise ScenarioError(f"--vary {item!r}: expected KEY=V1,V2,... or KEY=start:stop:count")
    text = text.strip()
    parts = text.split(":")
    if parts[0] == "log" and len(parts) == 4:
        return key, parts, _count(key, parts[3])
    if len(parts) == 3:
        return key, parts, _count(key, parts[2])
    pieces = text.split(",")
    return key, pieces, len(pieces)


def parse_vary(items: list[str], max_cases: int = MAX_CASES) -> dict[str, list[Any]]:
    """``["master.step=1e-3,2e-3", "vehicle.unit_defaults.harvesting_coefficient=0:2e5:5"]`` -> values per key.

    Parameters
    ----------
    items : list of str
        ``KEY=V1,V2,...`` (TOML values), ``KEY=start:stop:count`` (evenly spaced) or
        ``KEY=log:start:stop:count`` (log-spaced, start and stop > 0).
    max_cases : int
        Most cases the grid (the product of the counts) may have.

    Raises
    ------
    ScenarioError
        A malformed item, a count that is not a whole number >= 1, a key given twice, or a
        grid beyond ``max_cases``: checked on the counts, before any value is made.
    """
    parsed = [_vary_item(item) for item in items]
    if not parsed:
        raise ScenarioError("sweep: give at least one --vary KEY=VALUES")
    keys = [key for key, _, _ in parsed]
    for index, key in enumerate(keys):
        if key in keys[:index]:
            raise ScenarioError(f"--vary {key}: given twice (give all its values in one --vary)")
    cases = math.prod(count for _, _, count in parsed)
    if cases > max_cases:
        counts = f" ({' x '.join(f'{count} {key}' for key, _, count in parsed)})" if len(parsed) > 1 else ""
        raise ScenarioError(f"--vary: {cases} cases{counts} is more than the limit of {max_cases}; give fewer "
                            "values, or raise the limit with --max-cases N")
    grid: dict[str, list[Any]] = {}
    for key, parts, count in parsed:
        if parts[0] == "log" and len(parts) == 4:
            start, stop = _number(key, parts[1]), _number(key, parts[2])
            if not (start > 0 and stop > 0):
                raise ScenarioError(f"--vary {key}: log:{parts[1]}:{parts[2]}:{parts[3]} needs start and stop > 0")
            values: list[Any] = list(np.logspace(np.log10(start), np.log10(stop), count))
        elif len(parts) == 3:
            values = list(np.linspace(_number(key, parts[0]), _number(key, parts[1]), count))
        else:
            values = [toml_value(piece) for piece in parts]
        grid[key] = [float(v) if isinstance(v, np.floating) else v for v in values]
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


def _finished(summary_file: Path, scenario: Scenario) -> dict[str, Any] | None:
    """The summary of a case finished in an earlier sweep, or ``None`` if there is none or it is damaged (the
    caller checks the folder's files against the sizes and hashes ``metadata.json`` records for them)."""
    return finished_result(summary_file, _SUMMARY_KEYS, {"run_id": scenario.run_id})


def _run_case(job: tuple[Any, ...]) -> dict[str, Any]:
    """One case (a top-level function: worker processes and Dask need to pickle it).

    ``job`` is ``(source, overrides, out_root, fmu_dir)``, and optionally the seconds to wait for
    the case's folder while another process holds it (on a cluster: a case started again after
    its worker was lost may start while the lost one's process is still saving what it computed).
    """
    source, overrides, out_root, fmu_dir = job[:4]
    wait = float(job[4]) if len(job) > 4 else 0.0
    scenario = load_scenario(source, overrides)
    folder = run_folder(out_root, scenario)
    deadline = time.monotonic() + wait
    while True:
        summary = _finished(folder / "summary.json", scenario) if finished(folder) else None
        if summary is not None:  # finished in an earlier, interrupted sweep
            summary["resumed"] = True
            return summary
        try:
            _, summary = run_scenario(scenario, out_root=out_root, fmu_dir=fmu_dir, quiet=True)
        except FolderBusyError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(_BUSY_POLL)
            continue
        summary["resumed"] = False
        return summary


def run_sweep(source: str | Path | None, grid: dict[str, list[Any]], *, overrides: dict[str, Any] | None = None,
              out_root: str | Path = DEFAULT_RESULTS, fmu_dir: str | Path = DEFAULT_OUT, workers: int | None = None,
              scheduler: str | None = None, worker_timeout: float = DEFAULT_WORKER_TIMEOUT,
              progress: Callable[[float, float], None] | None = None,
              note: Callable[[str], None] | None = None) -> tuple[list[dict[str, Any]], Path]:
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
    worker_timeout : float
        With ``scheduler``: seconds the cluster may have no worker before the sweep stops
        (:func:`~railcosim.harness.cluster.map_on_cluster`).
    progress : callable(done, total), optional
        Called after each finished case.
    note : callable(str), optional
        With ``scheduler``: told when the sweep waits for a worker, and when workers come or leave.

    Raises
    ------
    ScenarioError
        A case that is not a valid scenario (or records signals its system does not have),
        before any case runs.
    KeyboardInterrupt
        Interrupted: finished cases keep their summaries, running ones are saved as
        interrupted (see :func:`~railcosim.harness.workers.map_in_workers`; on a cluster the
        futures are cancelled and the running cases stopped); the same call resumes.
    railcosim.harness.cluster.WorkersLost
        On a cluster: no worker for ``worker_timeout`` seconds; finished cases are kept, the
        same call resumes.
    """
    base = overrides or {}
    cases = sweep_cases(grid)
    scenarios = [load_scenario(source, _case_overrides(case, base)) for case in cases]  # validates every case first
    checked: set[tuple[Any, ...]] = set()
    for scenario in scenarios:  # FMUs built before the workers start, recorded signals checked against them
        structure = (scenario.vehicle.n_units, scenario.vehicle.n_modes, scenario.model, scenario.record)
        if structure not in checked:
            check_system(scenario, scenario_system(scenario, fmu_dir))
            checked.add(structure)
    source_text = None if source is None else str(source)
    wait, paths = 0.0, (source_text, str(out_root), str(fmu_dir))
    if scheduler:  # a worker's working folder is its own: relative paths would land wherever each worker started
        wait = _FOLDER_WAIT
        paths = (None if source is None else str(Path(source).resolve()), str(Path(out_root).resolve()),
                 str(Path(fmu_dir).resolve()))
    jobs = [(paths[0], _case_overrides(case, base), paths[1], paths[2], wait) for case in cases]
    rows = map_jobs(_run_case, jobs, workers=workers, scheduler=scheduler, progress=progress,
                    worker_timeout=worker_timeout, note=note)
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


def sweep_command(args: argparse.Namespace) -> int:
    """``railcosim sweep SCENARIO --vary KEY=VALUES``: the grid's cases, their table printed and written."""
    from .arguments import count_flag, results_go
    from .folders import output_folder
    from .progress import ProgressBar
    from .scenario_file import scenario_source

    count_flag("--max-cases", args.max_cases)
    worker_timeout = getattr(args, "worker_timeout", None)
    if worker_timeout is not None and not (math.isfinite(worker_timeout) and worker_timeout > 0):
        raise ScenarioError(f"--worker-timeout {worker_timeout!r}: must be a finite number of seconds > 0")
    grid = parse_vary(args.vary, max_cases=args.max_cases or MAX_CASES)
    overrides = parse_overrides(args.set)
    if args.fmu_kind is not None:
        overrides = merge(overrides, {"fmu_kind": args.fmu_kind})
    output_folder(args.out)
    results_go(args, args.out, "; the same command resumes the sweep (finished cases are not run again)")
    progress = ProgressBar("sweep", enabled=not (args.quiet or args.json), unit="cases")
    try:
        rows, folder = run_sweep(scenario_source(args.scenario), grid, overrides=overrides, out_root=args.out,
                                 fmu_dir=args.fmu_dir, workers=args.workers, scheduler=args.scheduler,
                                 worker_timeout=worker_timeout or DEFAULT_WORKER_TIMEOUT, progress=progress,
                                 note=progress.note)
    finally:
        progress.close()  # an interrupted sweep: the message goes on a line of its own
    table = json.loads((folder / "table.json").read_text())
    if args.json:
        print(json.dumps({"table": table, "folder": str(folder)}, indent=2))
        return 0
    columns = list(grid) + ["U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean", "steps"]
    print("  ".join(f"{c.split('.')[-1]:>14}" for c in columns))
    for row in table:
        print("  ".join(f"{row[c]:>14.6g}" if isinstance(row[c], float) else f"{row[c]!s:>14}" for c in columns))
    resumed = sum(1 for r in rows if r.get("resumed"))
    print(f"{len(rows)} cases ({resumed} from an earlier run); table: {folder / 'table.csv'}")
    return 0
