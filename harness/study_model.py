"""``railcosim study model``: where the reduced model (Eq. 2-21) is good enough, through the FMUs.

Over a grid of coil inductance ``L`` and series capacitor ``Chat`` at the paper's ``Ce``, for
both cases: the full model (Eq. 2-17) co-simulated against the reduced one, each until its
transient has settled, next to the exact difference of their harmonic solutions (Eq. 3-4..3-7).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import fmus, physics
from railcosim.fmus.build import DEFAULT_OUT
from railcosim.fmus.vehicle import PHYSICS_SIGNALS
from railcosim.physics.parameters import PAPER_CE

from .fmu_folders import prepare_fmus
from . import plotstyle
from .plotstyle import save_figure
from .progress import ProgressBar
from .runner import run_scenario
from .scenario import SCENARIO_DIR, load_scenario
from .summary import CASES, case_excitation, full_minus_reduced, summary_row
from .workers import map_longest_first

__all__ = ["main", "model_study", "grid", "INDUCTANCES", "CAPACITANCES", "QUICK_INDUCTANCES", "QUICK_CAPACITANCES",
           "KEYS", "THRESHOLD"]

_CASE_FILES = {"track": SCENARIO_DIR / "case1_track.toml", "aero": SCENARIO_DIR / "case2_aero.toml"}
#: Coil inductances L of the co-simulated grid, H.
INDUCTANCES = (1e-3, 1e-2, 1e-1, 0.3, 1.0)
#: Series capacitances Chat of the co-simulated grid, F (``None``: no capacitor, Chat = inf). Larger
#: capacitors settle slowly (the charge relaxes with (R + r) Chat: 128 s at 1 F, 1290 s at 10 F), so
#: the co-simulated grid stops at 1 F; the harmonic background reaches 100 F.
CAPACITANCES = (0.01, 0.1, 1.0, None)
#: The ``--quick`` grid (3 x 3 per case; runs of at most 48 s).
QUICK_INDUCTANCES = (1e-3, 3e-2, 1.0)
QUICK_CAPACITANCES = (0.01, 0.1, None)
#: The relative model difference a user may accept: the contour drawn on the plot.
THRESHOLD = 0.01
#: The keys every row has (the contract), in this order; the CSV columns start with them.
KEYS = ("case", "Ce", "inductance", "capacitance", "P_load_full_minus_reduced", "U1_full_minus_reduced",
        "P_load_full_minus_reduced_harmonic", "U1_full_minus_reduced_harmonic", "coupling_error")
_EXTRA_KEYS = ("P_load_full", "P_load_reduced", "U1_full", "U1_reduced", "coupling_error_full",
               "coupling_error_reduced", "duration_full", "duration_reduced")
#: Grid of the harmonic background of the plot (quarter decades: building a vehicle costs about
#: 30 ms, so a finer one would make the plot slower than the quick study's runs).
_FINE_INDUCTANCES = np.logspace(-3.0, 0.0, 13)
_FINE_CAPACITANCES = np.logspace(-2.0, 2.0, 17)


def grid(quick: bool = False) -> tuple[tuple[float, ...], tuple[float | None, ...]]:
    """The co-simulated ``(inductances in H, capacitances in F or None)``."""
    return (QUICK_INDUCTANCES, QUICK_CAPACITANCES) if quick else (INDUCTANCES, CAPACITANCES)


def _vehicle(ce: float, inductance: float | None = None, capacitance: float | None = None) -> physics.Vehicle:
    vehicle = physics.paper_example(harvesting_coefficient=ce)
    if inductance is None:
        return vehicle
    return vehicle.with_units(inductance=inductance, capacitance=math.inf if capacitance is None else capacitance)


@functools.lru_cache(maxsize=4096)
def _harmonic(case: str, model: str, ce: float, inductance: float | None = None,
              capacitance: float | None = None) -> dict[str, Any]:
    solution = physics.solve_harmonic(_vehicle(ce, inductance, capacitance), case_excitation(case), model)
    return summary_row(solution.period_summary(), case=case, model=model, ce=ce, source="harmonic")


def _signals(n_units: int, n_modes: int) -> list[str]:
    """What the summary reads (:data:`railcosim.fmus.vehicle.PHYSICS_SIGNALS`), and nothing else: smaller files."""
    names: list[str] = []
    for template in PHYSICS_SIGNALS:
        if "[j]" in template:
            names += [template.replace("[j]", f"[{j}]") for j in range(1, n_modes + 1)]
        elif "I" in template.split(".")[0] or "[I]" in template:
            names += [template.replace("[I]", f"[{i}]").replace("I.", f"{i}.") for i in range(1, n_units + 1)]
        else:
            names.append(template)
    return names


def _run(job: tuple[str, str, float, float | None, float | None, str, str, str]) -> dict[str, Any]:
    """One co-simulation from rest to steady state (``periods = "auto"``), summarised over its last period."""
    case, model, ce, inductance, capacitance, out_root, fmu_dir, slaves, fmu_kind = job
    units: dict[str, Any] = {"harvesting_coefficient": ce}
    if inductance is not None:
        units["inductance"] = inductance
    if capacitance is not None:
        units["capacitance"] = capacitance
    overrides = {"model": model, "periods": "auto", "vehicle": {"unit_defaults": units},
                 "record": {"signals": _signals(2, 2)}, "fmu_kind": fmu_kind}
    scenario = load_scenario(_CASE_FILES[case], overrides)
    _, summary = run_scenario(scenario, out_root=out_root, fmu_dir=fmu_dir, quiet=True, slaves=slaves)
    summary.update(case=case, Ce=ce, duration=scenario.stop - scenario.start)
    return summary


def model_study(out: str | Path, *, fmu_dir: str | Path = DEFAULT_OUT, quick: bool = False, quiet: bool = False,
                workers: int | None = None, slaves: str = "fmu", ce: float = PAPER_CE,
                inductances: tuple[float, ...] | None = None,
                capacitances: tuple[float | None, ...] | None = None,
                fmu_kind: str = "pythonfmu") -> list[dict[str, Any]]:
    """Run the study; writes ``model_study.csv``, ``model_study.json`` and ``model_study.png`` into ``out``.

    Parameters
    ----------
    out : path
        Results folder (the runs go to ``out/runs/<scenario>/<run-id>/``).
    fmu_dir : path
        Where the FMUs are (built there first if missing or stale).
    quick : bool
        The 3 x 3 grid per case (:data:`QUICK_INDUCTANCES`, :data:`QUICK_CAPACITANCES`).
    quiet : bool
        No progress bar.
    workers : int, optional
        Worker processes (default: one per core).
    slaves : str
        ``"fmu"`` (the FMUs through FMI, default) or ``"inprocess"`` (the same slave classes
        without FMI: the same numbers to round-off, faster; for tests).
    ce : float
        Harvesting coefficient of every unit (N s/m).
    inductances, capacitances : tuple, optional
        Another grid (H; F, ``None`` for no capacitor) instead of :func:`grid`'s.
    fmu_kind : str
        ``"pythonfmu"`` (default) or ``"native"`` FMUs (with ``slaves = "fmu"``): the same numbers to 1e-12.

    Returns
    -------
    list of dict
        One row per case, inductance and capacitance (keys :data:`KEYS`, then the extra ones).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    default_inductances, default_capacitances = grid(quick)
    inductances = default_inductances if inductances is None else tuple(inductances)
    capacitances = default_capacitances if capacitances is None else tuple(capacitances)
    prepare_fmus(fmus.structure_of(physics.paper_example()), fmu_dir, fmu_kind)  # build once, before the workers
    runs = str(out / "runs")
    jobs = [(case, "reduced", ce, None, None, runs, str(fmu_dir), slaves, fmu_kind) for case in CASES]
    jobs += [(case, "full", ce, inductance, capacitance, runs, str(fmu_dir), slaves, fmu_kind)
             for case in CASES for inductance in inductances for capacitance in capacitances]
    # longest first (the slowest transients: large capacitors), so that the workers finish together
    expected = [_expected_duration(job) for job in jobs]
    results = map_longest_first(_run, jobs, expected, workers=workers,
                                progress=ProgressBar("model study", enabled=not quiet, unit="runs"))
    reduced = {job[0]: result for job, result in zip(jobs, results, strict=True) if job[1] == "reduced"}
    rows = []
    for job, full in zip(jobs, results, strict=True):
        case, model, _, inductance, capacitance = job[:5]
        if model != "full":
            continue
        differences = full_minus_reduced(full, reduced[case], _harmonic(case, "full", ce, inductance, capacitance),
                                         _harmonic(case, "reduced", ce))
        row: dict[str, Any] = {"case": case, "Ce": ce, "inductance": inductance, "capacitance": capacitance}
        row.update({key: differences[key] for key in KEYS[4:]})
        row.update(P_load_full=full["P_load_mean"], P_load_reduced=reduced[case]["P_load_mean"],
                   U1_full=full["U1_amplitude"], U1_reduced=reduced[case]["U1_amplitude"],
                   coupling_error_full=differences["coupling_error_full"],
                   coupling_error_reduced=differences["coupling_error_reduced"],
                   duration_full=full["duration"], duration_reduced=reduced[case]["duration"])
        rows.append(row)
    _write_csv(out / "model_study.csv", rows)
    (out / "model_study.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    _plot(out / "model_study.png", rows, ce)
    return rows


def _expected_duration(job: tuple) -> float:
    from railcosim.physics.run_length import auto_periods

    case, model, ce, inductance, capacitance = job[:5]
    period = case_excitation(case).period
    return auto_periods(_vehicle(ce, inductance, capacitance), case_excitation(case), model) * period


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(KEYS + _EXTRA_KEYS)
        for row in rows:
            writer.writerow(["" if row[key] is None else row[key] for key in KEYS + _EXTRA_KEYS])


def _capacitance_position(capacitance: float | None) -> float:
    """x of a capacitance on the maps: log10(Chat), and one step past the largest for "none"."""
    return math.log10(_FINE_CAPACITANCES[-1]) + 0.75 if capacitance is None else math.log10(capacitance)


def _background(case: str, ce: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The harmonic full-minus-reduced differences on the fine grid (rows: L, columns: Chat then none)."""
    reduced = _harmonic(case, "reduced", ce)
    capacitances: list[float | None] = [*map(float, _FINE_CAPACITANCES), None]
    x = np.array([_capacitance_position(c) for c in capacitances])
    y = np.log10(_FINE_INDUCTANCES)
    values = {key: np.empty((y.size, x.size)) for key in ("P_load_mean", "U1_amplitude")}
    for i, inductance in enumerate(_FINE_INDUCTANCES):
        for j, capacitance in enumerate(capacitances):
            full = _harmonic(case, "full", ce, float(inductance), capacitance)
            for key, grid_values in values.items():
                grid_values[i, j] = abs(full[key] - reduced[key]) / abs(reduced[key])
    return x, y, values


def _plot(path: Path, rows: list[dict[str, Any]], ce: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    colours = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")  # Okabe-Ito
    norm = LogNorm(1e-8, 1.0)
    figure, axes = plt.subplots(2, 3, figsize=(17, 10))
    for row_axes, case in zip(axes, CASES, strict=True):
        x, y, background = _background(case, ce)
        selected = [r for r in rows if r["case"] == case]
        ticks = sorted({_capacitance_position(r["capacitance"]) for r in selected} | {-2.0, -1.0, 0.0, 1.0, 2.0})
        for axis, key, cosim_key, label in ((row_axes[0], "P_load_mean", "P_load_full_minus_reduced", "P_load"),
                                            (row_axes[1], "U1_amplitude", "U1_full_minus_reduced", "U1 amplitude")):
            values = np.clip(background[key], 1e-12, None)
            mesh = axis.pcolormesh(x, y, values, norm=norm, cmap="viridis", shading="nearest")
            contour = axis.contour(x, y, values, levels=[THRESHOLD], colors="white", linewidths=2.0)
            axis.clabel(contour, fmt={THRESHOLD: "1 %"}, fontsize=9)
            px = [_capacitance_position(r["capacitance"]) for r in selected]
            py = [math.log10(r["inductance"]) for r in selected]
            pv = [max(abs(r[cosim_key]), 1e-12) for r in selected]
            axis.scatter(px, py, c=pv, norm=norm, cmap="viridis", s=90, edgecolors="white", linewidths=1.5,
                         zorder=3)
            axis.set_xlim(x[0] - 0.35, x[-1] + 0.35)
            axis.set_ylim(y[0] - 0.15, y[-1] + 0.15)  # the top row's labels go below it
            # inside the frame, on a dark box: the background runs from dark blue to bright yellow
            plotstyle.value_labels(axis, px, py, [f"{value:.1e}" for value in pv], fontsize=6.5, color="white",
                                   zorder=4, bbox={"boxstyle": "round,pad=0.15", "facecolor": "black", "alpha": 0.55,
                                                   "linewidth": 0})
            axis.axvline(math.log10(_FINE_CAPACITANCES[-1]) + 0.375, color="white", linewidth=0.8, linestyle=":")
            axis.set_xticks(ticks)
            axis.set_xticklabels(["none" if t > math.log10(_FINE_CAPACITANCES[-1]) else f"{10 ** t:g}"
                                  for t in ticks], fontsize=8)
            axis.set_yticks(np.log10([1e-3, 1e-2, 1e-1, 1.0]))
            axis.set_yticklabels(["1 mH", "10 mH", "0.1 H", "1 H"])
            axis.set_xlabel("series capacitance Chat [F]")
            axis.set_ylabel("coil inductance L")
            axis.set_title(f"{case}: |full - reduced| / reduced of {label}\n"
                           "background: harmonic; circles: co-simulation (values)", fontsize=10)
            figure.colorbar(mesh, ax=axis, label="relative difference")
        axis = row_axes[2]
        capacitances = sorted({r["capacitance"] for r in selected}, key=lambda c: math.inf if c is None else c)
        for colour, capacitance in zip(colours, capacitances, strict=False):
            name = "no capacitor" if capacitance is None else f"Chat = {capacitance:g} F"
            column = int(np.argmin(np.abs(x - _capacitance_position(capacitance))))
            if math.isclose(x[column], _capacitance_position(capacitance), abs_tol=1e-9):
                axis.loglog(_FINE_INDUCTANCES, background["P_load_mean"][:, column], "-", color=colour,
                            label=f"{name}: harmonic")
            points = sorted((r for r in selected if r["capacitance"] == capacitance), key=lambda r: r["inductance"])
            axis.loglog([r["inductance"] for r in points], [abs(r["P_load_full_minus_reduced"]) for r in points],
                        "o", color=colour, markersize=7, label=f"{name}: co-simulation")
            axis.loglog([r["inductance"] for r in points], [max(r["coupling_error"], 1e-16) for r in points],
                        "x--", color=colour, linewidth=0.8, markersize=7, label=f"{name}: coupling error")
        axis.axhline(THRESHOLD, color="black", linestyle=":", linewidth=1.0)
        axis.set_xlabel("coil inductance L [H]")
        axis.set_ylabel("relative value")
        axis.set_title(f"{case}: |full - reduced| / reduced of P_load, and the coupling error\n"
                       "(largest P_load error of the two co-simulations vs harmonic; dotted: 1 %)", fontsize=10)
        axis.grid(True, which="major", alpha=0.3)
        # below the panel: the curves fill it from top (differences) to bottom (coupling errors)
        axis.legend(fontsize=6.5, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    figure.suptitle(f"Full model (Eq. 2-17) against the reduced model (Eq. 2-21), Ce = {ce:g} N s/m, R = 6 ohm, "
                    "r = 2 ohm: co-simulated (GS p=2, 2 ms; each run from rest to steady state, summary over the "
                    "last period) and harmonic", fontsize=11)
    save_figure(figure, path)
    plt.close(figure)


def _format(rows: list[dict[str, Any]]) -> str:
    header = (f"{'case':<6} {'L [H]':>7} {'Chat [F]':>8}  {'dP_load cosim':>13} {'dP_load harm.':>13}  "
              f"{'dU1 cosim':>10} {'dU1 harm.':>10}  {'coupl.err':>9} {'ratio':>8}")
    lines = [header, "-" * len(header)]
    for r in rows:
        difference = abs(r["P_load_full_minus_reduced_harmonic"])
        ratio = r["coupling_error"] / difference if difference > 0 else math.inf
        chat = "none" if r["capacitance"] is None else f"{r['capacitance']:g}"
        lines.append(f"{r['case']:<6} {r['inductance']:>7g} {chat:>8}  {r['P_load_full_minus_reduced']:>+13.4e} "
                     f"{r['P_load_full_minus_reduced_harmonic']:>+13.4e}  {r['U1_full_minus_reduced']:>+10.2e} "
                     f"{r['U1_full_minus_reduced_harmonic']:>+10.2e}  {r['coupling_error']:>9.1e} {ratio:>8.1e}")
    return "\n".join(lines)


def resolution(rows: list[dict[str, Any]]) -> float:
    """The largest ``coupling_error / |harmonic model difference in P_load|`` over the rows (0 if none differ)."""
    ratios = [r["coupling_error"] / abs(r["P_load_full_minus_reduced_harmonic"]) for r in rows
              if r["P_load_full_minus_reduced_harmonic"] != 0.0]
    return max(ratios, default=0.0)


def _report(path: Path, rows: list[dict[str, Any]], random_rows: list[dict[str, Any]]) -> None:
    """``model_study.md``: what each part computed and where its files are."""
    from .study_model_random import report_lines

    inside = [r for r in rows if abs(r["P_load_full_minus_reduced_harmonic"]) < THRESHOLD]
    lines = ["# Model study: where the reduced model (Eq. 2-21) is good enough", "",
             "## One sinusoid, through the FMUs (`model_study.png`)", "",
             f"The full model co-simulated against the reduced one over L and Chat at Ce = {rows[0]['Ce']:g} N s/m, "
             f"both cases, next to the harmonic solution (`model_study.csv`, `.json`): Eq. 2-21 is within "
             f"{100 * THRESHOLD:g} % in P_load at {len(inside)} of {len(rows)} grid points; coupling error / model "
             f"difference at most {resolution(rows):.1e}.", ""]
    path.write_text("\n".join(lines + report_lines(random_rows)) + "\n", encoding="utf-8")


def main(args: argparse.Namespace) -> int:
    """``railcosim study model [--quick] [--json]``: run, write the files, print the rows or a table.

    Two parts: the co-simulated one over L and Chat (:func:`model_study`), then the random-track one
    from the exact reference over L and speed (:mod:`railcosim.harness.study_model_random`), and
    ``model_study.md`` on both. ``--json`` prints the co-simulated rows, then the random-track ones
    (``case = "random_track"``).
    """
    from .study_model_random import random_track_study

    rows = model_study(args.out, fmu_dir=args.fmu_dir, quick=args.quick, quiet=args.quiet or args.json,
                       workers=getattr(args, "workers", None), slaves=getattr(args, "slaves", "fmu"),
                       fmu_kind=getattr(args, "fmu_kind", None) or "pythonfmu",
                       # another grid: not a command-line flag (the tests use a small one)
                       inductances=getattr(args, "inductances", None), capacitances=getattr(args, "capacitances", None))
    random_rows = random_track_study(args.out, quick=args.quick, workers=getattr(args, "workers", None),
                                     scheduler=getattr(args, "scheduler", None), quiet=args.quiet or args.json)
    _report(Path(args.out) / "model_study.md", rows, random_rows)
    if args.json:
        print(json.dumps(rows + random_rows, indent=2))
        return 0
    print(f"Full minus reduced model, relative to the reduced model (Ce = {rows[0]['Ce']:g} N s/m): "
          "co-simulation next to the harmonic solution, and the coupling error (the larger relative P_load error "
          "of the two co-simulations against the harmonic solution of their model). Each run starts from rest and "
          "lasts until the start transient leaves less than 1e-7 in every summary value (measured exactly, "
          "periods = 'auto'); the summary is over that last period.")
    print(_format(rows))
    inside = [r for r in rows if abs(r["P_load_full_minus_reduced_harmonic"]) < THRESHOLD]
    ratio = resolution(rows)
    verdict = "resolves the difference everywhere" if ratio < 0.1 else "does NOT resolve the difference everywhere"
    print(f"\nEq. 2-21 is within {100 * THRESHOLD:g} % in P_load at {len(inside)} of {len(rows)} grid points; the "
          f"co-simulation {verdict}: coupling error / model difference at most {ratio:.1e}.")
    print("\nRandom track (German low interference, exact reference of both models): full minus reduced, relative "
          "to the reduced model")
    print(_format_random(random_rows))
    print(f"Files: {Path(args.out) / 'model_study.csv'}, model_study.json, model_study.png, "
          "model_study_random_track.csv, .json, .png, model_study.md")
    return 0


def _format_random(rows: list[dict[str, Any]]) -> str:
    header = (f"{'km/h':>5} {'L [H]':>7}  {'P_load/unit':>11} {'P_load front':>12} {'Wz front':>9} {'Wz centre':>9} "
              f"{'a_wb centre':>11}")
    lines = [header, "-" * len(header)]
    for r in sorted(rows, key=lambda r: (r["speed_kmh"], r["inductance"])):
        lines.append(f"{r['speed_kmh']:>5g} {r['inductance']:>7g}  {r['P_load_full_minus_reduced']:>+11.3%} "
                     f"{r['P_load_front_full_minus_reduced']:>+12.3%} {r['Wz_front_full_minus_reduced']:>+9.3%} "
                     f"{r['Wz_centre_full_minus_reduced']:>+9.3%} {r['a_wb_rms_centre_full_minus_reduced']:>+11.3%}")
    return "\n".join(lines)
