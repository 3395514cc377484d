"""Coupling-error studies (``railcosim study``): what each master algorithm costs and achieves.

On the Sec. 4 system against the monolithic reference: convergence orders, the stability map,
model against coupling error, energy residual, accuracy against cost and what a plain importer
gets; written as ``study.csv``, one plot per study and ``report.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import cosim, fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from . import plotstyle
from .fmu_folders import prepare_fmus
from .plotstyle import save_figure
from .progress import ProgressBar
from .study_importer import (IMPORTER_STEPS, IMPORTER_TARGETS, QUICK_IMPORTER_STEPS, importer_report, importer_rows,
                             plot_importer)

__all__ = ["study", "study_command", "STUDIES", "ALGORITHMS", "IMPORTER_STEPS", "QUICK_IMPORTER_STEPS",
           "IMPORTER_TARGETS"]

#: ``railcosim study WHICH``: every study, or one of those with a module of its own.
STUDIES = ("all", "stability", "model", "energy", "cost", "ride")

#: Where ``railcosim study`` writes unless ``--out`` says otherwise; the ride study writes into its own folder.
DEFAULT_STUDY_OUT = Path("results") / "study"
RIDE_OUT = DEFAULT_STUDY_OUT / "ride"
#: ``railcosim study ride --source cosim``'s folder: its files do not replace the exact reference's.
RIDE_COSIM_OUT = DEFAULT_STUDY_OUT / "ride-cosim"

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


#: Largest step of the order fits (s): the asymptotic range. With the 4 ms and 0.8 ms steps in the
#: fit, the fitted orders fall visibly below the asymptotic ones.
_FIT_MAX_STEP = 4e-4


def _fit(rows: list[dict[str, Any]], key: str) -> float:
    """Global order: least-squares slope of log ``key`` against log step over steps <= :data:`_FIT_MAX_STEP`."""
    fit = [r for r in rows if r["step"] <= _FIT_MAX_STEP * (1 + 1e-9)]
    steps = np.array([r["step"] for r in fit])
    values = np.array([r[key] for r in fit])
    return float(np.polyfit(np.log(steps), np.log(values), 1)[0])


def study(out: str | Path = Path("results") / "study", *, fmu_dir: str | Path = DEFAULT_OUT, quick: bool = False,
          quiet: bool = True) -> dict[str, Any]:
    """Run the studies, write ``study.csv``, the plots and ``report.md``; returns the fitted orders.

    Returns
    -------
    dict
        ``orders`` (fitted global order per ``"<algorithm> p=<order>"`` and error measure),
        ``rows`` (rows written to ``study.csv``) and ``importer`` (signed relative error of the
        Case I P_load period mean per ``"<algorithm> p=0"`` and step in s, held inputs).
    """
    import matplotlib

    matplotlib.use("Agg")

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmu_dir = Path(fmu_dir)
    prepare_fmus(fmus.structure_of(physics.paper_example()), fmu_dir)
    progress = ProgressBar("study", enabled=not quiet, unit="runs")
    counts = (25, 250, 2500) if quick else (25, 125, 250, 1250, 2500)
    convergence = _convergence(fmu_dir, counts, progress)
    from . import study_stability

    # the exact step maps (a long run decides the same, a short one does not: README "Stability, exactly")
    stability = [{"study": "stability", "model": "full", **row, "dominant_signals": " ".join(row["dominant_signals"])}
                 for row in study_stability.stability_rows(
                     fmu_dir, steps=study_stability.QUICK_STEPS if quick else study_stability.STEPS,
                     ce_values=study_stability.QUICK_CE if quick else study_stability.CE_VALUES)]
    model = _model_error(fmu_dir, quick)
    # quick: 2 and 1 ms (the full study adds 0.5 ms, which costs more than both): two steps, so that the
    # plot shows a slope and the step needed can be extrapolated (cost on docs/studies.md)
    importer = importer_rows(fmu_dir, QUICK_IMPORTER_STEPS if quick else IMPORTER_STEPS, progress)
    rows = convergence + stability + model + importer
    columns = ["study", "algorithm", "extrapolation", "model", "Ce", "step", "stable", "error_U1", "error_P_load",
               "signed_error_P_load", "energy_residual", "steps", "iterations", "rollbacks", "fmu_calls", "wall_time",
               "parameter", "value", "order", "model_error_P_load", "coupling_error_P_load", "failure",
               "spectral_radius", "converged_spectral_radius", "converges", "dominant_signals", "reason"]
    with open(out / "study.csv", "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})

    orders = _plot_convergence(out, convergence)
    mass = physics.SuspensionUnit().bogie_mass
    study_stability.plot(stability, out / "stability.png")
    _plot_model_error(out, model)
    _plot_cost(out, convergence)
    plot_importer(out, importer)
    _report(out, orders, convergence, stability, model, mass, importer)
    held = [r for r in importer if "parameter" not in r]
    return {"orders": orders, "rows": len(rows),
            "importer": {f"{algorithm} p=0": {f"{r['step']:g}": r["signed_error_P_load"] for r in held
                                              if r["algorithm"] == algorithm}
                         for algorithm in ("gauss-seidel", "jacobi")}}


def _series(rows: list[dict[str, Any]], algorithm: str, order: int) -> list[dict[str, Any]]:
    return sorted((r for r in rows if r["algorithm"] == algorithm and r["extrapolation"] == order),
                  key=lambda r: r["step"])


def _plot_convergence(out: Path, convergence: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """``convergence.png`` (error and energy residual against the step); returns the fitted orders.

    Series that coincide with one drawn before them (iterative and Newton coupling, both at their
    tolerance) are drawn over it hollow (:func:`plotstyle.over_style`), and the legend says to what
    they agree.
    """
    orders: dict[str, dict[str, float]] = {}
    keys = ("error_U1", "error_P_load", "energy_residual")
    drawn: dict[str, list[tuple[str, list[float], list[float]]]] = {key: [] for key in keys}
    styles: dict[str, dict[str, Any]] = {}
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            selected = _series(convergence, algorithm, order)
            fitted = {key: _fit(selected, key) for key in ("error_U1", "error_P_load")}
            if algorithm in ("jacobi", "gauss-seidel"):
                fitted["energy_residual"] = _fit(selected, "energy_residual")
            orders[f"{algorithm} p={order}"] = fitted
            label = plotstyle.series_label(algorithm, order)
            styles[label] = plotstyle.series_style(algorithm, order)
            h = [r["step"] for r in selected]
            for key in keys if algorithm in ("jacobi", "gauss-seidel") else keys[:2]:
                drawn[key].append((label, h, [r[key] for r in selected]))
    hidden = {key: plotstyle.coinciding(series) for key, series in drawn.items()}
    hollow = {label for found in hidden.values() for label in found}  # on every panel: one legend entry
    figure, axes, legend_axis = plotstyle.panels(3, figsize=(15, 5.6), legend_height=0.34)
    for axis, key in zip(axes, keys, strict=True):
        for label, h, values in drawn[key]:
            style = plotstyle.over_style(styles[label]) if label in hollow else styles[label]
            axis.loglog(h, values, **style, label=label)
    for axis, label in zip(axes, ("error of U at X_1 (relative, max over time)", "error of the harvested power",
                                  "energy residual, integrated |dE| [J]"), strict=True):
        axis.set_xlabel("communication step H")
        axis.set_ylabel(label)
        axis.grid(True, which="both", alpha=0.3)
        plotstyle.step_ticks(axis, sorted({r["step"] for r in convergence}))
        plotstyle.decade_ticks(axis, "y")
    axes[2].set_title("Jacobi and Gauss-Seidel only (iterative, Newton: at tolerance)", fontsize=8)
    title = "colour: algorithm; line and marker: extrapolation order p (fitted orders in report.md)"
    note = plotstyle.coincidence_note(hidden)
    plotstyle.shared_legend(legend_axis, axes, ncol=4, title=f"{title}\n{note}" if note else title)
    figure.suptitle("Coupling error against step size (track 25 m, full model, 0.1 s from rest)")
    save_figure(figure, out / "convergence.png")
    return orders


def _plot_model_error(out: Path, model: list[dict[str, Any]]) -> None:
    """``model_error.png``: full against reduced model, next to the coupling error."""
    figure, axes, legend_axis = plotstyle.panels(2, figsize=(11, 4.8), legend_height=0.15)
    for axis, parameter, label in ((axes[0], "inductance", "L [H]"), (axes[1], "capacitance", "Chat [F] (L = 0)")):
        selected = [r for r in model if r["parameter"] == parameter]
        axis.loglog([r["value"] for r in selected], [r["model_error_P_load"] for r in selected], "o-",
                    color=plotstyle.REFERENCE_COLOUR, label="model error: full vs reduced (harmonic)")
        axis.set_xlabel(label)
        axis.set_ylabel("relative difference of the harvested power")
        axis.grid(True, which="both", alpha=0.3)
        plotstyle.decade_ticks(axis, "x")
        plotstyle.decade_ticks(axis, "y")
    coupling = [r for r in model if r["parameter"] == "coupling_error_at_inductance"]
    axes[0].loglog([r["value"] for r in coupling], [max(r["coupling_error_P_load"], 1e-16) for r in coupling],
                   linestyle="none", marker="s", color=plotstyle.algorithm_colour("gauss-seidel"),
                   label="coupling error of the co-simulation (gauss-seidel p=2, 2 ms)")
    plotstyle.shared_legend(legend_axis, axes, ncol=2)
    figure.suptitle("Model error (full vs reduced) and coupling error, Case II, Ce = 5e4 N s/m")
    save_figure(figure, out / "model_error.png")


def _plot_cost(out: Path, convergence: list[dict[str, Any]]) -> None:
    """``accuracy_vs_cost.png``: error of the harvested power against wall time and FMU calls."""
    figure, axes, legend_axis = plotstyle.panels(2, figsize=(11, 5.4), legend_height=0.3, sharey=True)
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            selected = _series(convergence, algorithm, order)
            style, label = plotstyle.series_style(algorithm, order), plotstyle.series_label(algorithm, order)
            axes[0].loglog([r["wall_time"] for r in selected], [r["error_P_load"] for r in selected], **style,
                           label=label)
            axes[1].loglog([r["fmu_calls"] for r in selected], [r["error_P_load"] for r in selected], **style,
                           label=label)
    axes[0].set_xlabel("wall time of the stepping loop [s]")
    axes[1].set_xlabel("FMU calls")
    axes[0].set_ylabel("error of the harvested power")
    for axis in axes:
        axis.grid(True, which="both", alpha=0.3)
        plotstyle.decade_ticks(axis, "x")
    plotstyle.decade_ticks(axes[0], "y")
    plotstyle.shared_legend(legend_axis, axes, ncol=4,
                            title="colour: algorithm; line and marker: extrapolation order p; points: steps")
    figure.suptitle("Accuracy against cost (track 25 m, 0.1 s)")
    save_figure(figure, out / "accuracy_vs_cost.png")


def _report(out: Path, orders, convergence, stability, model, mass: float, importer) -> None:
    lines = ["# Coupling-error study", "",
             "System: the paper's Sec. 4 half vehicle as six FMUs (excitation, body, two bogies, two harvester "
             "circuits with inductance), track excitation of wavelength 25 m (3.3 Hz), Ce = 5e4 N s/m, unless "
             "stated. Reference: the monolithic Eq. 2-17 model integrated by `solve_ivp` (Radau, rtol 1e-12). "
             "Errors are the largest deviation over the run, relative to the largest value of the signal.", "",
             "## Convergence (`convergence.png`)", "",
             "Runs at the steps "
             f"{', '.join(f'{r:g}' for r in sorted({r['step'] for r in convergence}, reverse=True))} s; the global "
             f"order is fitted over the asymptotic range, the steps up to {_FIT_MAX_STEP:g} s (larger steps are "
             "pre-asymptotic: with them Jacobi p=2 fits 2.66 on U instead of 3):", "",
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
              "Exact: every slave is linear and discretised exactly, so one macro step is a linear map on the "
              "slaves' states and the coupled signals' history, measured from the algorithm code that runs; the "
              "run is stable exactly when its spectral radius rho < 1 (`cosim.stability`; iterative coupling also "
              "needs its iteration to converge within its limit). Largest stable step of the grid per Ce:", "",
              "| algorithm | " + " | ".join(f"Ce = {ce:g}" for ce in sorted({r["Ce"] for r in stability})) + " |",
              "|---|" + "---|" * len({r["Ce"] for r in stability})]
    for algorithm in ALGORITHMS:
        for order in (0, 1, 2):
            cells = []
            for ce in sorted({r["Ce"] for r in stability}):
                stable = [r["step"] for r in stability if r["algorithm"] == algorithm and r["extrapolation"] == order
                          and r["Ce"] == ce and r["stable"]]
                cells.append(f"{max(stable) * 1e3:g} ms" if stable else "none")
            lines.append(f"| {algorithm} p={order} | " + " | ".join(cells) + " |")
    coupling = [r for r in model if r["parameter"] == "coupling_error_at_inductance"]
    lines += ["", "## Model error against coupling error (`model_error.png`)", "",
              "The full model (Eq. 2-17) approaches the reduced one (Eq. 2-21) in proportion to L and to 1/Chat. "
              "At the default L = 20 mH they differ by "
              f"{next(r['model_error_P_load'] for r in coupling if r['value'] == 0.02):.2e} in the harvested power "
              "(Case II); the co-simulation of the full model reproduces its own reference to "
              f"{next(r['coupling_error_P_load'] for r in coupling if r['value'] == 0.02):.1e}, so the co-simulation "
              "resolves the model difference. Both models co-simulated over a grid of L and Chat, both cases: "
              "`railcosim study model`.", "",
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
    lines += importer_report(importer)
    lines += ["", "All numbers are in `study.csv` (one row per run)."]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def study_command(args: argparse.Namespace) -> int:
    """``railcosim study [WHICH]``: every study (the fitted orders printed), or one study's own command."""
    from .arguments import results_go
    from .folders import output_folder
    from .scenario_file import ScenarioError

    source = getattr(args, "source", None)
    if source is not None and args.which != "ride":
        raise ScenarioError(f"--source {source}: only for 'railcosim study ride' (the {args.which!r} study has "
                            "one source)")
    if args.out is None:  # the ride study has a folder of its own: its study.csv and report.md are not the others'
        ride_out = RIDE_COSIM_OUT if source == "cosim" else RIDE_OUT
        args.out = str(ride_out if args.which == "ride" else DEFAULT_STUDY_OUT)
    output_folder(args.out)
    if args.which == "ride":
        from .study_ride import main as ride_main

        results_go(args, args.out, "; the same command resumes the study (finished cases are not computed again)")
        return ride_main(args)
    results_go(args, args.out)
    if args.which == "stability":
        from .study_stability import main as stability_main

        return stability_main(args)
    if args.which == "model":
        from .study_model import main as model_main

        return model_main(args)
    if args.which == "energy":
        from .study_energy import main as energy_main

        quick = ["--step", "2e-3", "--extrapolation", "1"] if args.quick else []
        return energy_main(["--fmu-dir", str(args.fmu_dir), "--out", str(args.out)] + quick
                           + (["--json"] if args.json else []) + (["--quiet"] if args.quiet else []))
    if args.which == "cost":
        from .study_cost import cost_command

        return cost_command(args)
    result = study(args.out, fmu_dir=args.fmu_dir, quick=args.quick, quiet=args.quiet or args.json)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{'algorithm':<18} {'order U1':>9} {'order P_load':>13}")
    for name, fitted in result["orders"].items():
        print(f"{name:<18} {fitted['error_U1']:>9.2f} {fitted['error_P_load']:>13.2f}")
    print(f"{result['rows']} runs; report: {Path(args.out) / 'report.md'}")
    return 0
