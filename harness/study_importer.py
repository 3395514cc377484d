"""The importer study of ``railcosim study``: what another FMI importer (held inputs) gets on Case I.

Other tools hold every input over a step (our ``extrapolation=0``); this runs Case I so, at a few
steps, against the harmonic solution, and draws ``importer.png`` and the report's section on it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from railcosim import cosim, fmus, physics
from railcosim.physics.run_length import settling_time

from . import plotstyle
from .plotstyle import save_figure

__all__ = ["importer_rows", "plot_importer", "importer_report", "IMPORTER_STEPS", "QUICK_IMPORTER_STEPS",
           "IMPORTER_TARGETS"]

#: Steps of the importer study (s): what a user of another tool would try first.
IMPORTER_STEPS = (2e-3, 1e-3, 5e-4)
#: Steps of the importer study under ``--quick`` (s): the two largest, still a slope and a step needed.
QUICK_IMPORTER_STEPS = IMPORTER_STEPS[:2]
#: Relative errors of the P_load period mean for which the importer study gives the step needed.
IMPORTER_TARGETS = (1e-2, 1e-3)


def importer_rows(fmu_dir: Path, steps: tuple[float, ...], progress) -> list[dict[str, Any]]:
    """Case I with held inputs, as every other FMI importer runs these FMUs.

    Other tools leave the ``*_rate`` inputs at zero, so the inputs are constant over each
    step: our ``extrapolation=0``, Gauss-Seidel (FMU container ``-sequential``) or Jacobi
    (fmpy, libcosim, FMU container). Each run lasts :func:`~railcosim.physics.run_length.settling_time`
    (transients decayed by 1e-7) plus one period (12 s), and its last period's mean harvested
    power is compared with the harmonic solution of the same model (Eq. 3-7 with the 1/2 of
    PHYSICS.md). With two or more steps, the step needed for each of :data:`IMPORTER_TARGETS`
    is extrapolated from the local order over the two finest steps (``e ~ H^k``).

    Returns
    -------
    list of dict
        One row per run (``study="importer"``, ``error_P_load``: the relative error's magnitude,
        ``signed_error_P_load``), then one per algorithm and target with ``parameter =
        "step_for_error"``, ``value`` = the target and ``step`` = the step it needs (s).
    """
    vehicle = physics.paper_example()
    excitation = physics.Excitation.case_track()
    period = excitation.period
    exact = physics.solve_harmonic(vehicle, excitation, "full").period_summary().means["P_load"]
    duration = settling_time(vehicle, "full") + period
    rows: list[dict[str, Any]] = []
    for algorithm in ("gauss-seidel", "jacobi"):
        runs = []
        for step in steps:
            stop = math.ceil(duration / step - 1e-9) * step  # whole steps: the last period ends on a sample
            system = fmus.vehicle_system(vehicle, excitation, "full", experiment=cosim.Experiment(0.0, stop, step),
                                          fmu_dir=fmu_dir)
            # in-process slaves: the same slave code without the FMI layer (agrees to round-off), 2-3x faster
            result = cosim.run(system, algorithm, extrapolation=0, slaves="inprocess")
            mean = fmus.response_of(result, vehicle, "full").period_summary(period).means["P_load"]
            c = result.counters
            runs.append({"study": "importer", "algorithm": algorithm, "extrapolation": 0, "model": "full",
                         "Ce": 5e4, "step": step, "stable": True, "error_P_load": abs(mean / exact - 1.0),
                         "signed_error_P_load": mean / exact - 1.0, "steps": c.steps, "fmu_calls": c.fmu_calls,
                         "wall_time": c.stepping_time})
            progress(len(rows) + len(runs), 2 * len(steps))
        rows += runs
        if len(runs) >= 2:
            fine, finer = sorted(runs, key=lambda r: r["step"])[1::-1]
            order = math.log(fine["error_P_load"] / finer["error_P_load"]) / math.log(fine["step"] / finer["step"])
            for target in IMPORTER_TARGETS:
                rows.append({"study": "importer", "algorithm": algorithm, "extrapolation": 0, "model": "full",
                             "Ce": 5e4, "parameter": "step_for_error", "value": target,
                             "step": finer["step"] * (target / finer["error_P_load"]) ** (1.0 / order),
                             "order": order})
    return rows


def plot_importer(out: Path, importer: list[dict[str, Any]]) -> None:
    """``importer.png``: what another importer (held inputs) gets on Case I, against the step."""
    figure, axes, legend_axis = plotstyle.panels(1, figsize=(6.5, 5.0), legend_height=0.25)
    axis = axes[0]
    runs = [r for r in importer if "parameter" not in r]
    for algorithm in ("gauss-seidel", "jacobi"):
        selected = sorted((r for r in runs if r["algorithm"] == algorithm), key=lambda r: r["step"])
        axis.loglog([r["step"] for r in selected], [r["error_P_load"] for r in selected],
                    **plotstyle.series_style(algorithm, 0), label=plotstyle.series_label(algorithm, 0))
        needed = [r for r in importer if r["algorithm"] == algorithm and r.get("parameter") == "step_for_error"]
        if needed:
            axis.loglog([r["step"] for r in needed], [r["value"] for r in needed], linestyle="none", marker="*",
                        markersize=10, color=plotstyle.algorithm_colour(algorithm),
                        label=f"{algorithm}: step needed (extrapolated)")
            for r in needed:  # the value next to its star (the ticks stay at round steps)
                axis.annotate(f"{r['step'] * 1e3:.2g} ms", (r["step"], r["value"]), textcoords="offset points",
                              xytext=(0, 7 if algorithm == "gauss-seidel" else -13), ha="center", fontsize=7,
                              color=plotstyle.algorithm_colour(algorithm))
    for target in IMPORTER_TARGETS:
        axis.axhline(target, color="0.5", linewidth=0.8, linestyle="--")
        axis.annotate(f"{target:.1%}", (1.0, target), xycoords=("axes fraction", "data"), fontsize=8,
                      ha="right", va="bottom", color="0.4")
    axis.set_xlabel("communication step H")
    axis.set_ylabel("relative error of the P_load period mean")
    axis.margins(x=0.08)  # room for the leftmost star's label
    axis.grid(True, which="both", alpha=0.3)
    shortest = min(r["step"] for r in importer)
    plotstyle.step_ticks(axis, [h for h in (5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3) if h >= 0.7 * shortest]
                         + [r["step"] for r in runs])
    plotstyle.decade_ticks(axis, "y")
    axis.set_ylim(bottom=min(IMPORTER_TARGETS) / 2.5)  # room for the labels below the lowest stars
    plotstyle.shared_legend(legend_axis, axes, ncol=2)
    title = "Held inputs (what other FMI importers do), Case I steady state"
    if len({r["step"] for r in runs}) < 2:  # no slope: say so rather than let a lone point look like a result
        title += (f"\none step only: no order, no step needed (the full study runs "
                  f"{', '.join(f'{h * 1e3:g}' for h in IMPORTER_STEPS)} ms)")
    axis.set_title(title, fontsize=9)
    save_figure(figure, out / "importer.png")


def importer_report(importer: list[dict[str, Any]]) -> list[str]:
    """The report's section on what other importers (held inputs) get on Case I."""
    runs = sorted((r for r in importer if "parameter" not in r), key=lambda r: (r["algorithm"], -r["step"]))
    needed = [r for r in importer if r.get("parameter") == "step_for_error"]
    lines = ["", "## What other tools get with these FMUs (`importer.png`)", "",
             "Other FMI importers (fmpy, libcosim, FMU container, a C host) hold every input constant over a step: "
             "they leave the `*_rate` inputs at zero, which is our `extrapolation=0`. On the paper's Case I "
             "(track, 1000 m, Ce = 5e4 N s/m, full model), after the start-up transient has decayed by 1e-7, the "
             "mean harvested power over the last period then deviates from the harmonic solution by:", "",
             "| algorithm (as in) | step [s] | P_load period mean, relative error |", "|---|---|---|"]
    tools = {"gauss-seidel": "gauss-seidel (FMU container -sequential)",
             "jacobi": "jacobi (fmpy, libcosim, FMU container)"}
    lines += [f"| {tools[r['algorithm']]} | {r['step']:g} | {r['signed_error_P_load']:+.1%} |" for r in runs]
    if needed:
        lines += ["", "Step needed (extrapolated from the local order over the two finest steps):", "",
                  "| algorithm | local order | step for 1 % [s] | step for 0.1 % [s] |", "|---|---|---|---|"]
        for algorithm in ("gauss-seidel", "jacobi"):
            mine = {r["value"]: r for r in needed if r["algorithm"] == algorithm}
            if mine:
                lines.append(f"| {algorithm} | {mine[IMPORTER_TARGETS[0]]['order']:.2f} | "
                             f"{mine[IMPORTER_TARGETS[0]]['step']:.2g} | {mine[IMPORTER_TARGETS[1]]['step']:.2g} |")
    lines += ["", "The harvested power is small against the input power (the harvester sees only the small relative "
                  "velocity of body and bogie), so a coupling error that is small on the motion is large on it. "
                  "Our master's default (Gauss-Seidel with second-order extrapolation through the `*_rate` inputs, "
                  "2 ms) reproduces the same mean to about 1e-8."]
    return lines
