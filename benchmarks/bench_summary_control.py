"""Richardson step control against the harmonic solution: the summary values a user reads (docs/benchmarks.md).

For every shipped scenario that step control can run (the random track cannot: its summary reads
uniform samples), and for Case I and II at Ce = 0, at rtol = atol = 1e-3, 1e-4, 1e-5: the relative
errors of ``U1_amplitude``, ``P_in_mean``, ``P_load_mean``, ``P_coil_mean`` against the harmonic
solution (Eq. 3-4 .. 3-7; the absolute value where the exact value is 0), the accepted steps and,
where the run has it, ``summary_control``. In-process slaves (the FMUs' step maps, bit-identical).
One JSON line per run on stdout (and appended to ``--out``). To measure another checkout (the
figures before a change), run this file with that checkout's interpreter.

Run: ``.venv/bin/python benchmarks/bench_summary_control.py [--only case2_aero,...] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

from railcosim import physics
from railcosim.harness.runner import run_scenario
from railcosim.harness.scenario import SCENARIO_DIR, load_scenario

#: (scenario, Ce or None for the scenario's own) in the order of the table.
CONFIGS = (("case2_aero", 0.0), ("case1_track", 0.0), ("case2_aero", None), ("case1_track", None),
           ("table2_lambda100", None), ("table2_lambda500", None), ("table2_lambda50", None),
           ("four_unit_rigid", None), ("beam_elastic", None), ("table2_lambda25", None))
RTOLS = (1e-3, 1e-4, 1e-5)
KEYS = ("U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean")


def measure(name: str, ce: float | None, rtol: float, fmu_dir: str) -> dict[str, object]:
    """One run of ``name`` under Richardson control at ``rtol = atol``: its errors against the harmonic solution."""
    overrides: dict[str, object] = {"master": {"step_control": "richardson", "rtol": rtol, "atol": rtol}}
    if ce is not None:
        overrides["vehicle"] = {"unit_defaults": {"harvesting_coefficient": ce}}
    scenario = load_scenario(SCENARIO_DIR / f"{name}.toml", overrides)
    start = time.perf_counter()
    _, summary = run_scenario(scenario, out_root=None, fmu_dir=fmu_dir, slaves="inprocess")
    wall = time.perf_counter() - start
    exact = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model).period_summary()
    truth = {"U1_amplitude": float(exact.unit_amplitudes[0]),
             **{f"{key}_mean": exact.means[key] for key in ("P_in", "P_load", "P_coil")}}
    errors = {key: abs(summary[key] - value) / abs(value) if value else abs(summary[key])
              for key, value in truth.items()}
    return {"scenario": name, "Ce": ce, "rtol": rtol, "errors": errors, "steps": summary["counters"]["steps"],
            "wall": wall, "summary_control": summary.get("summary_control")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated scenario names (default: all)")
    parser.add_argument("--out", help="append the JSON lines to this file too")
    parser.add_argument("--fmu-dir", default="build/fmus")
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # the transient and summary-control warnings are in the rows
    only = set(args.only.split(",")) if args.only else None
    for name, ce in CONFIGS:
        if only is not None and name not in only:
            continue
        for rtol in RTOLS:
            line = json.dumps(measure(name, ce, rtol, args.fmu_dir))
            print(line, flush=True)
            if args.out:
                with open(args.out, "a", encoding="utf-8") as handle:
                    print(line, file=handle)


if __name__ == "__main__":
    main()
