"""Benchmark: how much the master adds to the time spent in the FMU calls themselves.

Measured in one process, on the same FMUs (Sec. 4 example, full model, 1 ms steps):

* ``bare``: a loop that makes exactly the FMU calls a Jacobi step needs (one batched
  ``fmi2SetReal``, ``fmi2DoStep`` and one batched ``fmi2GetReal`` per FMU) and nothing else;
* ``master``: :func:`railcosim.cosim.run` with each algorithm; its counters give the wall
  time of the stepping loop and the part of it spent inside the FMU calls (timed around
  every call), so ``master time / time in FMU calls`` is measured within one run. Jacobi and
  Gauss-Seidel take the compiled loop (:mod:`railcosim.cosim.compiled`), which is faster than
  this Python ``bare`` loop itself (``x bare`` below 1).

The target is a master overhead of at most 15 % for Jacobi. Ratios, not seconds, are the
result: the machines are shared and noisy. Iterative and Newton coupling repeat FMU steps
(rollbacks), so their "x bare" includes the extra FMU work; their overhead column does not.

Run: ``.venv/bin/python benchmarks/bench_master.py [--steps N]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from railcosim import cosim, fmus, physics
from railcosim.cosim.run import CoSimulation


def _system(fmu_dir: str, steps: int, step: float = 1e-3) -> cosim.SystemDescription:
    return fmus.vehicle_system(physics.paper_example(), physics.Excitation.case_track(), "full",
                                experiment=cosim.Experiment(0.0, steps * step, step), fmu_dir=fmu_dir)


def bare_step_time(fmu_dir: str, steps: int) -> float:
    """Seconds per step of the FMU calls alone."""
    simulation = CoSimulation(_system(fmu_dir, steps), "jacobi")
    simulation.setup()
    simulation.initialize()
    slaves = simulation.slaves
    begin = time.perf_counter()
    for k in range(steps):
        t = k * 1e-3
        for slave in slaves:
            slave.push_inputs()
            slave.do_step(t, 1e-3)
            slave.pull_outputs()
    elapsed = time.perf_counter() - begin
    for slave in slaves:
        slave.terminate()
    return elapsed / steps


def master_run(fmu_dir: str, steps: int, algorithm: str, extrapolation: int) -> tuple[float, float]:
    """(seconds per step of the stepping loop, its time outside FMU calls / time inside them)."""
    result = cosim.run(_system(fmu_dir, steps), algorithm, extrapolation=extrapolation)
    counters = result.counters
    return counters.stepping_time / steps, counters.master_overhead


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as fmu_dir:
        fmus.ensure_fmus(fmus.structure_of(physics.paper_example()), fmu_dir)
        bare = statistics.median(bare_step_time(fmu_dir, args.steps) for _ in range(args.repeat))
        print(f"FMU calls alone: {bare * 1e6:8.1f} us/step (6 FMUs: set, doStep, get each)")
        print("algorithm        us/step  x bare FMU loop  master time / time in FMU calls (same run)")
        for algorithm, extrapolation in (("jacobi", 0), ("jacobi", 1), ("jacobi", 2), ("gauss-seidel", 1),
                                         ("iterative", 1), ("newton", 1)):
            runs = [master_run(fmu_dir, args.steps, algorithm, extrapolation) for _ in range(args.repeat)]
            per_step = statistics.median(r[0] for r in runs)
            overhead = statistics.median(r[1] for r in runs)
            print(f"{algorithm:>13} p={extrapolation} {per_step * 1e6:8.1f}  {per_step / bare:8.2f}"
                  f"         {100 * overhead:+6.1f} %")


if __name__ == "__main__":
    main()
