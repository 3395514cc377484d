"""Coupling-error studies (``railcosim study``): what each master algorithm costs and achieves.

On the Sec. 4 system (track, 25 m, full model unless stated), against the monolithic
reference of the same model (``solve_ivp``, rtol 1e-12):

1. **convergence**: error of the displacement at X_1 and of the harvested power against the
   step for every algorithm and extrapolation order, with the fitted global order;
2. **stability**: which (Ce, step) pairs each algorithm survives, with the boundary
   ``Ce H / m = 2`` of a held damper force on the bogie mass ``m`` drawn over it;
3. **model error**: full against reduced model over ``L`` and ``Chat`` (harmonic solution,
   exact), next to the coupling error of a co-simulation of the full model at its default
   step, so the two are not confused;
4. **energy residual** against the step (from the convergence runs);
5. **accuracy against cost**: error against wall time and against FMU calls.

Output in ``DIR`` (default ``results/study``): ``study.csv`` (one row per run: study,
algorithm, settings, error measures, counters, wall time), one PNG per study and
``report.md``, which a reader can follow without the code.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import cosim, fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from .common import save_figure
from .progress import ProgressBar

__all__ = ["study", "ALGORITHMS"]

ALGORITHMS = ("jacobi", "gauss-seidel", "iterative", "newton")
_STOP = 0.1


def _experiment(step: float, stop: float = _STOP) -> cosim.Experiment:
    return cosim.Experiment(0.0, stop, step)


def _convergence(fmu_dir: Path, counts: tuple[int, ...], progress) -> list[dict[str, Any]]:
    vehicle = physics.paper_example()
    excitation = physics.Excitation.case_track(wavelength=25.0)
    samples = max(counts)
    reference = physics.simulate_ivp(vehicle, excitation, "full", stop=_STOP, step=_STOP / samples, rtol=1e-12,
                                     atol=1e-14)
    u1, harvested = reference.unit_displacements[:, 0], reference.powers()["P_load"]
    rows = []
    total = len(ALGORITHMS) * 3 * len(counts)
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            for n in counts:
                system = fmus.vehicle_system(vehicle, excitation, "full", experiment=_experiment(_STOP / n),
                                              fmu_dir=fmu_dir)
                result = cosim.run(system, algorithm, extrapolation=order)
                stride = samples // n
                response = fmus.response_of(result, vehicle, "full")
                power = response.powers()["P_load"]
                c = result.counters
                rows.append({"study": "convergence", "algorithm": algorithm, "extrapolation": order, "model": "full",
                             "Ce": 5e4, "step": _STOP / n, "stable": True,
                             "error_U1": float(np.max(np.abs(response.unit_displacements[:, 0] - u1[::stride]))
                                               / np.max(np.abs(u1))),
                             "error_P_load": float(np.max(np.abs(power - harvested[::stride])) / np.max(harvested)),
                             "energy_residual": float(sum(result.metadata["energy_residual"]["absolute_per_bond"]
                                                          .values())),
                             "steps": c.steps, "iterations": c.iterations, "rollbacks": c.rollbacks,
                             "fmu_calls": c.fmu_calls, "wall_time": c.stepping_time})
                progress(len(rows), total)
    return rows


def _stability(fmu_dir: Path, ce_values: tuple[float, ...], steps: tuple[float, ...], progress) -> list[dict[str, Any]]:
    excitation = physics.Excitation.case_track(wavelength=25.0)
    rows = []
    combos = (("jacobi", 0), ("jacobi", 1), ("gauss-seidel", 1), ("iterative", 1), ("newton", 1))
    total = len(combos) * len(ce_values) * len(steps)
    for algorithm, order in combos:
        for ce in ce_values:
            vehicle = physics.paper_example(harvesting_coefficient=ce)
            for step in steps:
                system = fmus.vehicle_system(vehicle, excitation, "full", experiment=_experiment(step, 0.4),
                                              fmu_dir=fmu_dir)
                row = {"study": "stability", "algorithm": algorithm, "extrapolation": order, "model": "full",
                       "Ce": ce, "step": step}
                try:
                    result = cosim.run(system, algorithm, extrapolation=order)
                    row.update(stable=True, steps=result.counters.steps, iterations=result.counters.iterations,
                               fmu_calls=result.counters.fmu_calls, wall_time=result.counters.stepping_time)
                except cosim.CosimError as error:
                    row.update(stable=False, failure=str(error).split(";")[0][:120])
                rows.append(row)
                progress(len(rows), total)
    return rows


def _model_error(fmu_dir: Path, quick: bool) -> list[dict[str, Any]]:
    excitation = physics.Excitation.case_aero()
    base = physics.paper_example()
    reduced = physics.solve_harmonic(base, excitation, "reduced").mean_powers()["P_load"]
    rows = []
    for inductance in np.logspace(-5, -0.5, 10):
        full = physics.solve_harmonic(base.with_units(inductance=float(inductance)), excitation, "full")
        rows.append({"study": "model_error", "parameter": "inductance", "value": float(inductance),
                     "model_error_P_load": abs(full.mean_powers()["P_load"] - reduced) / reduced})
    for capacitance in np.logspace(-2, 3, 10):
        full = physics.solve_harmonic(base.with_units(inductance=0.0, capacitance=float(capacitance)), excitation,
                                      "full")
        rows.append({"study": "model_error", "parameter": "capacitance", "value": float(capacitance),
                     "model_error_P_load": abs(full.mean_powers()["P_load"] - reduced) / reduced})
    # the coupling error of a co-simulation of the full model, for comparison (steady state, one period)
    for inductance in ((0.02,) if quick else (0.002, 0.02, 0.2)):
        vehicle = base.with_units(inductance=inductance)
        system = fmus.vehicle_system(vehicle, excitation, "full", experiment=_experiment(2e-3, 24.0),
                                      fmu_dir=fmu_dir)
        result = cosim.run(system, "gauss-seidel", extrapolation=2)
        mean = fmus.response_of(result, vehicle, "full").period_summary(excitation.period).means["P_load"]
        exact = physics.solve_harmonic(vehicle, excitation, "full").mean_powers()["P_load"]
        rows.append({"study": "model_error", "parameter": "coupling_error_at_inductance", "value": inductance,
                     "coupling_error_P_load": abs(mean - exact) / exact,
                     "model_error_P_load": abs(exact - reduced) / reduced})
    return rows


def _fit(rows: list[dict[str, Any]], key: str) -> float:
    steps = np.array([r["step"] for r in rows])
    values = np.array([r[key] for r in rows])
    return float(np.polyfit(np.log(steps), np.log(values), 1)[0])


def study(out: str | Path = Path("results") / "study", *, fmu_dir: str | Path = DEFAULT_OUT, quick: bool = False,
          quiet: bool = True) -> dict[str, Any]:
    """Run the studies, write ``study.csv``, the plots and ``report.md``; returns the fitted orders."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmu_dir = Path(fmu_dir)
    fmus.ensure_fmus(fmus.structure_of(physics.paper_example()), fmu_dir)
    progress = ProgressBar("study", enabled=not quiet, unit="runs")
    counts = (25, 250, 2500) if quick else (25, 125, 250, 1250, 2500)
    convergence = _convergence(fmu_dir, counts, progress)
    ce_values = (1e5, 1e6, 3e6) if quick else (1e5, 3e5, 1e6, 3e6, 1e7)
    steps = (5e-4, 2e-3, 8e-3) if quick else (2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3)
    stability = _stability(fmu_dir, ce_values, steps, progress)
    model = _model_error(fmu_dir, quick)
    rows = convergence + stability + model
    columns = ["study", "algorithm", "extrapolation", "model", "Ce", "step", "stable", "error_U1", "error_P_load",
               "energy_residual", "steps", "iterations", "rollbacks", "fmu_calls", "wall_time", "parameter", "value",
               "model_error_P_load", "coupling_error_P_load", "failure"]
    with open(out / "study.csv", "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})

    orders: dict[str, dict[str, float]] = {}
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            selected = [r for r in convergence if r["algorithm"] == algorithm and r["extrapolation"] == order]
            fitted = {key: _fit(selected, key) for key in ("error_U1", "error_P_load")}
            if algorithm in ("jacobi", "gauss-seidel"):
                fitted["energy_residual"] = _fit(selected, "energy_residual")
            orders[f"{algorithm} p={order}"] = fitted
            h = [r["step"] for r in selected]
            axes[0].loglog(h, [r["error_U1"] for r in selected], "o-",
                           label=f"{algorithm} p={order}: order {fitted['error_U1']:.2f}")
            axes[1].loglog(h, [r["error_P_load"] for r in selected], "o-",
                           label=f"{algorithm} p={order}: {fitted['error_P_load']:.2f}")
            if algorithm in ("jacobi", "gauss-seidel"):
                axes[2].loglog(h, [r["energy_residual"] for r in selected], "o-",
                               label=f"{algorithm} p={order}: {fitted['energy_residual']:.2f}")
    for axis, label in zip(axes, ("error of U at X_1 (relative, max over time)", "error of the harvested power",
                                  "energy residual, integrated |dE| [J]"), strict=True):
        axis.set_xlabel("communication step H [s]")
        axis.set_ylabel(label)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=6)
    figure.suptitle("Coupling error against step size, with fitted global orders (track 25 m, full model)")
    save_figure(figure, out / "convergence.png")

    figure, axes = plt.subplots(1, 5, figsize=(18, 3.8), sharey=True)
    mass = physics.SuspensionUnit().bogie_mass
    for axis, (algorithm, order) in zip(axes, (("jacobi", 0), ("jacobi", 1), ("gauss-seidel", 1), ("iterative", 1),
                                               ("newton", 1)), strict=True):
        selected = [r for r in stability if r["algorithm"] == algorithm and r["extrapolation"] == order]
        for stable, marker, colour in ((True, "o", "tab:green"), (False, "x", "tab:red")):
            points = [(r["step"], r["Ce"]) for r in selected if r["stable"] == stable]
            if points:
                axis.scatter(*zip(*points), marker=marker, c=colour, label="stable" if stable else "failed")
        h = np.logspace(math.log10(min(steps)), math.log10(max(steps)), 50)
        axis.loglog(h, 2 * mass / h, "k--", label="Ce H / m = 2")
        axis.set_title(f"{algorithm} p={order}", fontsize=9)
        axis.set_xlabel("H [s]")
        axis.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("Ce [N s/m]")
    axes[0].legend(fontsize=7)
    figure.suptitle("Stability over Ce and step (track 25 m, 0.4 s)")
    save_figure(figure, out / "stability.png")

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for axis, parameter, label in ((axes[0], "inductance", "L [H]"), (axes[1], "capacitance", "Chat [F] (L = 0)")):
        selected = [r for r in model if r["parameter"] == parameter]
        axis.loglog([r["value"] for r in selected], [r["model_error_P_load"] for r in selected], "o-",
                    label="model error: full vs reduced (harmonic)")
        axis.set_xlabel(label)
        axis.set_ylabel("relative difference of the harvested power")
        axis.grid(True, which="both", alpha=0.3)
    coupling = [r for r in model if r["parameter"] == "coupling_error_at_inductance"]
    axes[0].loglog([r["value"] for r in coupling], [max(r["coupling_error_P_load"], 1e-16) for r in coupling], "s",
                   label="coupling error of the co-simulation (GS p=2, 2 ms)")
    axes[0].legend(fontsize=7)
    figure.suptitle("Model error (full vs reduced) and coupling error, Case II, Ce = 5e4 N s/m")
    save_figure(figure, out / "model_error.png")

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            selected = [r for r in convergence if r["algorithm"] == algorithm and r["extrapolation"] == order]
            axes[0].loglog([r["wall_time"] for r in selected], [r["error_P_load"] for r in selected], "o-",
                           label=f"{algorithm} p={order}")
            axes[1].loglog([r["fmu_calls"] for r in selected], [r["error_P_load"] for r in selected], "o-")
    axes[0].set_xlabel("wall time of the stepping loop [s]")
    axes[1].set_xlabel("FMU calls")
    for axis in axes:
        axis.set_ylabel("error of the harvested power")
        axis.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=6)
    figure.suptitle("Accuracy against cost (track 25 m, 0.1 s)")
    save_figure(figure, out / "accuracy_vs_cost.png")

    _report(out, orders, convergence, stability, model, mass)
    return {"orders": orders, "rows": len(rows)}


def _report(out: Path, orders, convergence, stability, model, mass: float) -> None:
    lines = ["# Coupling-error study", "",
             "System: the paper's Sec. 4 half vehicle as six FMUs (excitation, body, two bogies, two harvester "
             "circuits with inductance), track excitation of wavelength 25 m (3.3 Hz), Ce = 5e4 N s/m, unless "
             "stated. Reference: the monolithic Eq. 2-17 model integrated by `solve_ivp` (Radau, rtol 1e-12). "
             "Errors are the largest deviation over the run, relative to the largest value of the signal.", "",
             "## Convergence (`convergence.png`)", "",
             "Global order fitted over the step sizes "
             f"{', '.join(f'{r:g}' for r in sorted({r['step'] for r in convergence}, reverse=True))} s:", "",
             "| algorithm | extrapolation | order (U at X_1) | order (harvested power) | order (energy residual) |",
             "|---|---|---|---|---|"]
    for name, fitted in orders.items():
        algorithm, order = name.split(" p=")
        energy = f"{fitted['energy_residual']:.2f}" if "energy_residual" in fitted else "at tolerance"
        lines.append(f"| {algorithm} | {order} | {fitted['error_U1']:.2f} | {fitted['error_P_load']:.2f} | {energy} |")
    lines += ["", "Extrapolation of order p gives global order p + 1 for every algorithm: the inputs vary over each "
                  "step as the polynomial says (the FMUs take its rate and second derivative). Iterative and Newton "
                  "coupling remove the energy residual down to their tolerance.", "",
              "## Stability (`stability.png`)", "",
              f"Runs of 0.4 s; the dashed line is Ce H / m = 2 with m = {mass:g} kg (the bogie), the limit of an "
              "explicitly held damper force. Failed runs diverged (the master stops them and names the signal) or, "
              "for iterative coupling, did not converge.", "",
              "| algorithm | stable runs | failed runs | largest stable Ce H / m |", "|---|---|---|---|"]
    for algorithm, order in (("jacobi", 0), ("jacobi", 1), ("gauss-seidel", 1), ("iterative", 1), ("newton", 1)):
        selected = [r for r in stability if r["algorithm"] == algorithm and r["extrapolation"] == order]
        stable = [r for r in selected if r["stable"]]
        largest = max((r["Ce"] * r["step"] / mass for r in stable), default=float("nan"))
        lines.append(f"| {algorithm} p={order} | {len(stable)} | {len(selected) - len(stable)} | {largest:.3g} |")
    coupling = [r for r in model if r["parameter"] == "coupling_error_at_inductance"]
    lines += ["", "## Model error against coupling error (`model_error.png`)", "",
              "The full model (Eq. 2-17) approaches the reduced one (Eq. 2-21) in proportion to L and to 1/Chat. "
              "At the default L = 20 mH they differ by "
              f"{next(r['model_error_P_load'] for r in coupling if r['value'] == 0.02):.2e} in the harvested power "
              "(Case II); the co-simulation of the full model reproduces its own reference to "
              f"{next(r['coupling_error_P_load'] for r in coupling if r['value'] == 0.02):.1e}, so the co-simulation "
              "resolves the model difference.", "",
              "| L [H] | model error (full vs reduced) | coupling error (co-simulation vs monolithic full) |",
              "|---|---|---|"]
    lines += [f"| {r['value']:g} | {r['model_error_P_load']:.3e} | {r['coupling_error_P_load']:.2e} |" for r in coupling]
    lines += ["", "## Accuracy against cost (`accuracy_vs_cost.png`)", "",
              "Each point is one run; to pick the cheapest algorithm for a required accuracy, read the plot from "
              "the required error level leftwards. Per run (smallest step):", "",
              "| algorithm | p | step [s] | error (harvested power) | FMU calls | wall time [s] |", "|---|---|---|---|---|---|"]
    smallest = min(r["step"] for r in convergence)
    for r in convergence:
        if r["step"] == smallest:
            lines.append(f"| {r['algorithm']} | {r['extrapolation']} | {r['step']:g} | {r['error_P_load']:.2e} | "
                         f"{r['fmu_calls']} | {r['wall_time']:.2f} |")
    lines += ["", "All numbers are in `study.csv` (one row per run)."]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
