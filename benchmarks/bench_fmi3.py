"""Benchmark: the Sec. 4 system of native FMI 3.0 FMUs in our master against the FMI 2.0 build.

Jacobi, first-order extrapolation, 1 ms steps: the FMI 2.0 FMUs in the compiled loop and in the
Python loop, the FMI 3.0 FMUs in the Python loop (the compiled loop does not take them); the
best wall time of ``--repeat`` runs each (docs/fmus.md, "FMI 3.0 FMUs in our master").

Run: ``.venv/bin/python benchmarks/bench_fmi3.py [--steps N] [--repeat N]``
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

from railcosim import cosim, fmus, physics
from railcosim.fmus.native import build_native_fmus
from railcosim.fmus.vehicle import structure_of


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2500)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        vehicle = physics.paper_example(harvesting_coefficient=5e4)
        fmi2 = fmus.vehicle_system(vehicle, physics.Excitation.case_track(wavelength=25.0), "full",
                                   experiment=cosim.Experiment(0.0, args.steps * 1e-3, 1e-3), fmu_dir=folder,
                                   fmu_kind="native")
        built = {p.name: p for p in build_native_fmus(Path(folder) / "fmi3", structure_of(vehicle),
                                                       fmi_version=3).values()}
        fmi3 = dataclasses.replace(fmi2, components=tuple(dataclasses.replace(c, fmu=str(built[Path(c.fmu).name]))
                                                          for c in fmi2.components))
        for label, system, loop in (("FMI 2.0, compiled loop", fmi2, "compiled"), ("FMI 2.0, Python loop", fmi2,
                                                                                  "python"),
                                    ("FMI 3.0, Python loop", fmi3, "python")):
            best = min(cosim.run(system, "jacobi", extrapolation=1, loop=loop).counters.wall_time
                       for _ in range(args.repeat))
            print(f"{label:24s} {best:.3f} s ({args.steps} steps)")


if __name__ == "__main__":
    main()
