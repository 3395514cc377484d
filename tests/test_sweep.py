"""Parameter sweeps: parallel equals serial, resuming skips finished cases, a Dask cluster works."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from railcosim.harness.common import map_in_workers
from railcosim.harness.scenario import SCENARIO_DIR, ScenarioError
from railcosim.harness.sweep import parse_vary, run_sweep, sweep_cases

SCENARIO = SCENARIO_DIR / "case2_aero.toml"
FAST = {"periods": 1, "master": {"step": 4e-3}}
GRID = {"vehicle.unit_defaults.harvesting_coefficient": [1e4, 3e4, 1e5]}


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return str(next(iter(fmus.values())).parent)


def _table(folder: Path) -> list[dict]:
    return json.loads((folder / "table.json").read_text())


def test_parse_vary_lists_and_ranges() -> None:
    grid = parse_vary(["a.b=1e4,5e4", "c=0:1:3", "d=log:1:100:3", "e=jacobi,newton"])
    assert grid == {"a.b": [1e4, 5e4], "c": [0.0, 0.5, 1.0], "d": pytest.approx([1.0, 10.0, 100.0]),
                    "e": ["jacobi", "newton"]}
    assert len(sweep_cases(grid)) == 2 * 3 * 3 * 2
    with pytest.raises(ScenarioError, match="expected KEY=V1,V2"):
        parse_vary(["nokey"])


def _square_late(job: int) -> tuple[int, int]:
    """``job ** 2`` and the process; the first jobs take longest, so they finish last."""
    time.sleep(0.05 * (4 - job))
    return job * job, os.getpid()


def _fail_on_two(job: int) -> int:
    if job == 2:
        raise ValueError(f"job {job} failed")
    return job


def test_map_in_workers_keeps_job_order_and_reports_progress() -> None:
    calls: list[tuple[float, float]] = []

    def progress(done: float, total: float) -> None:
        calls.append((done, total))

    results = map_in_workers(_square_late, range(4), workers=2, progress=progress)
    assert [value for value, _ in results] == [0, 1, 4, 9]
    assert os.getpid() not in {pid for _, pid in results}  # in worker processes
    assert calls[-1] == (4, 4) and len(calls) >= 2  # as jobs finish, not once at the end
    assert [done for done, _ in calls] == sorted({done for done, _ in calls})
    calls.clear()
    serial = map_in_workers(_square_late, [3, 1], workers=1, progress=progress)
    assert serial == [(9, os.getpid()), (1, os.getpid())] and calls == [(1, 2), (2, 2)]
    assert map_in_workers(_square_late, [3], workers=4) == [(9, os.getpid())]  # one job: no pool
    assert map_in_workers(_square_late, [], workers=4) == []
    for workers in (1, 2):
        with pytest.raises(ValueError, match="job 2 failed"):
            map_in_workers(_fail_on_two, range(4), workers=workers)


def test_sweep_in_two_processes_equals_the_serial_sweep_and_resumes(fmu_dir, tmp_path) -> None:
    serial_rows, serial = run_sweep(SCENARIO, GRID, overrides=FAST, out_root=tmp_path / "serial", fmu_dir=fmu_dir,
                                    workers=1)
    parallel_rows, parallel = run_sweep(SCENARIO, GRID, overrides=FAST, out_root=tmp_path / "parallel",
                                        fmu_dir=fmu_dir, workers=2)
    assert _table(serial) == _table(parallel)
    assert (serial / "table.csv").read_text() == (parallel / "table.csv").read_text()
    harvested = [row["P_load_mean"] for row in _table(serial)]
    assert harvested == sorted(harvested)  # more Ce, more harvested power (paper's trend)
    # stop after one case: remove the others' summaries, and run again
    for row in serial_rows[1:]:
        (Path(row["out_dir"]) / "summary.json").unlink()
    again, folder = run_sweep(SCENARIO, GRID, overrides=FAST, out_root=tmp_path / "serial", fmu_dir=fmu_dir,
                              workers=2)
    assert [row["resumed"] for row in again] == [True, False, False]
    assert _table(folder) == _table(serial)


def test_sweep_on_a_local_dask_cluster(fmu_dir, tmp_path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) \
            as cluster:
        _, dask_folder = run_sweep(SCENARIO, GRID, overrides=FAST, out_root=tmp_path / "dask", fmu_dir=fmu_dir,
                                   scheduler=cluster.scheduler_address)
    _, serial = run_sweep(SCENARIO, GRID, overrides=FAST, out_root=tmp_path / "serial", fmu_dir=fmu_dir, workers=1)
    assert _table(dask_folder) == _table(serial)


def test_sweep_command(fmu_dir, tmp_path) -> None:
    script = shutil.which("railcosim", path=str(Path(sys.executable).parent))
    result = subprocess.run([script, "sweep", "case2_aero", "--vary", "master.extrapolation=1,2", "--set", "periods=1",
                             "--set", "master.step=4e-3", "--json", "--out", str(tmp_path), "--fmu-dir", fmu_dir],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    table = json.loads(result.stdout)["table"]
    assert [row["master.extrapolation"] for row in table] == [1, 2] and all(row["steps"] == 2000 for row in table)
    bad = subprocess.run([script, "sweep", "case2_aero", "--vary", "master.algorithm=magic", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "master.algorithm = 'magic'" in bad.stderr
