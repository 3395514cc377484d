"""The paper's results (Figs. 4, 5 and the Table 2 wavelengths): ``railcosim reproduce``.

For Case I (track) and Case II (aerodynamic load):

* ``<case>_time_histories.png/.csv``: the displacement at X_1, the input power and the
  harvested power over time at ``Ce = 5e4 N s/m`` (Figs. 4, 5 left), co-simulation of the
  full model with the harmonic steady state drawn over it;
* ``<case>_vs_ce.png/.csv``: the amplitude at X_1, the mean input power and the mean
  harvested power against ``Ce`` (Figs. 4, 5 right): co-simulation points and the harmonic
  curve on the same axes.

And ``table2_vs_ce.png/.csv``: the amplitude at X_1 and the harvested power against ``Ce``
for the Table 2 wavelengths (harmonic curves, co-simulation points), where the effect of
``Ce`` is large. ``trends.json`` states the paper's trend (amplitude falls and harvested
power rises with ``Ce``) and whether the co-simulation points follow it.

Plots read results; they never simulate: every number drawn is in the CSV next to it.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from .common import save_figure
from .runner import DEFAULT_RESULTS, ProgressBar, run_scenario
from .scenario import SCENARIO_DIR, load_scenario
from .summary import summary_row
from .sweep import run_sweep

__all__ = ["reproduce", "CE_POINTS"]

#: Co-simulation points against Ce (N s/m); the harmonic curve uses a fine grid.
CE_POINTS = (0.0, 2.5e4, 5e4, 1e5, 1.5e5, 2e5)
_CASES = {"track": SCENARIO_DIR / "case1_track.toml", "aero": SCENARIO_DIR / "case2_aero.toml"}
_CE_KEY = "vehicle.unit_defaults.harvesting_coefficient"


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows([[repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row] for row in rows])


def _harmonic_curve(excitation: physics.Excitation, ce_values: np.ndarray) -> dict[str, np.ndarray]:
    """The harmonic solution's summary keys against ``Ce`` (the curves drawn behind the co-simulation points)."""
    rows = [summary_row(physics.solve_harmonic(physics.paper_example(harvesting_coefficient=float(ce)), excitation,
                                               "full").period_summary(), case="", model="full", ce=float(ce),
                        source="harmonic") for ce in ce_values]
    return {key: np.array([row[key] for row in rows]) for key in ("U1_amplitude", "P_in_mean", "P_load_mean")}


def _monotone(values: list[float], decreasing: bool) -> bool:
    diffs = np.diff(values)
    return bool(np.all(diffs < 0) if decreasing else np.all(diffs > 0))


def reproduce(out: str | Path = Path("results") / "reproduce", *, results: str | Path = DEFAULT_RESULTS,
              fmu_dir: str | Path = DEFAULT_OUT, quick: bool = False, quiet: bool = True,
              workers: int | None = None) -> dict[str, Any]:
    """Write the figures, their CSV data and ``trends.json`` into ``out``; returns the trends.

    ``quick`` uses fewer co-simulation points and shorter runs (for tests); the figures keep
    their form.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # quick: fewer points, larger steps, and no Ce = 0 (its slowest transient, 0.08 1/s, takes
    # 200 s to settle); every run still goes on until its transients have decayed by 1e-7.
    ce_points = (2.5e4, 1e5, 2e5) if quick else CE_POINTS
    ce_curve = np.linspace(0.0, 2e5, 41)
    fast = {"master": {"step": 4e-3}, "periods": "auto"} if quick else {"periods": "auto"}
    trends: dict[str, Any] = {}
    progress = ProgressBar("reproduce", enabled=not quiet, unit="parts")
    for done, (case, path) in enumerate(_CASES.items(), start=1):
        scenario = load_scenario(path, {**fast, "vehicle": {"unit_defaults": {"harvesting_coefficient": 5e4}}})
        result = run_scenario(scenario, out_root=results, fmu_dir=fmu_dir, quiet=True)[0].load()  # the whole run
        cosim_flows = fmus.response_of(result, scenario.vehicle, scenario.model)
        steady_flows = physics.solve_harmonic(scenario.vehicle, scenario.excitation, "full").response(result.time)
        series, steady = ({"U1": response.unit_displacements[:, 0], **response.powers()}
                          for response in (cosim_flows, steady_flows))
        _write_csv(out / f"{case}_time_histories.csv",
                   ["time_s", "U1_cosim_m", "U1_harmonic_m", "P_in_cosim_W", "P_in_harmonic_W", "P_load_cosim_W",
                    "P_load_harmonic_W"],
                   np.column_stack([result.time, series["U1"], steady["U1"], series["P_in"], steady["P_in"],
                                    series["P_load"], steady["P_load"]]).tolist())
        figure, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        for axis, key, label in ((axes[0], "U1", "displacement at X_1 [m]"), (axes[1], "P_in", "input power [W]"),
                                 (axes[2], "P_load", "harvested power [W]")):
            axis.plot(result.time, series[key], label="co-simulation (full model)")
            axis.plot(result.time, steady[key], "--", label="harmonic steady state")
            axis.set_ylabel(label)
            axis.grid(True, alpha=0.3)
            # the run starts from rest; its start-up transient (clipped here) would hide the steady state
            tail = series[key][len(series[key]) // 2:]
            low, high = float(np.min(tail)), float(np.max(tail))
            margin = 0.5 * (high - low) or abs(high) or 1.0
            axis.set_ylim(low - margin, high + margin)
        axes[0].legend(loc="upper right")
        axes[-1].set_xlabel("time [s]")
        figure.suptitle(f"Case {'I (track)' if case == 'track' else 'II (aerodynamic)'}: time histories, "
                        "Ce = 5e4 N s/m (Fig. " + ("4" if case == "track" else "5") + ", left)")
        save_figure(figure, out / f"{case}_time_histories.png")

        rows, _ = run_sweep(path, {_CE_KEY: list(ce_points)}, overrides=fast, out_root=results, fmu_dir=fmu_dir,
                            workers=workers)
        curve = _harmonic_curve(scenario.excitation, ce_curve)
        _write_csv(out / f"{case}_vs_ce.csv", ["source", "Ce_Ns_per_m", "U1_amplitude_m", "P_in_mean_W",
                                               "P_load_mean_W"],
                   [["cosim", ce, r["U1_amplitude"], r["P_in_mean"], r["P_load_mean"]]
                    for ce, r in zip(ce_points, rows, strict=True)]
                   + [["harmonic", ce, a, p, h] for ce, a, p, h in
                      zip(ce_curve, curve["U1_amplitude"], curve["P_in_mean"], curve["P_load_mean"], strict=True)])
        figure, axes = plt.subplots(1, 3, figsize=(13, 4))
        for axis, key, label in ((axes[0], "U1_amplitude", "amplitude at X_1 [m]"),
                                 (axes[1], "P_in_mean", "mean input power [W]"),
                                 (axes[2], "P_load_mean", "mean harvested power [W]")):
            axis.plot(ce_curve, curve[key], "-", label="harmonic solution")
            axis.plot(ce_points, [r[key] for r in rows], "o", label="co-simulation")
            axis.set_xlabel("Ce [N s/m]")
            axis.set_ylabel(label)
            axis.grid(True, alpha=0.3)
        axes[0].legend()
        figure.suptitle(f"Case {'I' if case == 'track' else 'II'} against Ce (Fig. {'4' if case == 'track' else '5'},"
                        " right)")
        save_figure(figure, out / f"{case}_vs_ce.png")
        trends[case] = {
            "amplitude_falls_with_Ce": _monotone([r["U1_amplitude"] for r in rows], decreasing=True),
            "harvested_power_rises_with_Ce": _monotone([r["P_load_mean"] for r in rows], decreasing=False),
            "Ce_range": [ce_points[0], ce_points[-1]],
            "amplitude_change": rows[-1]["U1_amplitude"] / rows[0]["U1_amplitude"] - 1.0,
            "max_relative_difference_to_harmonic": max(
                abs(r["U1_amplitude"] - a) / a for r, a in
                zip(rows, _harmonic_curve(scenario.excitation, np.array(ce_points))["U1_amplitude"], strict=True)),
        }
        progress(done, 3)

    wavelengths = (25.0, 1000.0) if quick else physics.TABLE2_WAVELENGTHS
    table_rows: list[list[Any]] = []
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    trends["table2"] = {}
    for wavelength in wavelengths:
        excitation = physics.Excitation.case_track(wavelength=wavelength)
        curve = _harmonic_curve(excitation, ce_curve)
        scenario_file = SCENARIO_DIR / f"table2_lambda{int(wavelength)}.toml"
        source = scenario_file if scenario_file.is_file() else _CASES["track"]
        overrides = {"periods": "auto", "excitation": {"track": {"wavelength": wavelength}}}
        if quick:
            overrides["master"] = {"step": 1e-3 if wavelength < 100 else 4e-3}
        points = (5e4, 2e5) if quick else (1e4, 5e4, 1e5, 2e5)
        rows, _ = run_sweep(source, {_CE_KEY: list(points)}, overrides=overrides, out_root=results, fmu_dir=fmu_dir,
                            workers=workers)
        line = axes[0].plot(ce_curve, curve["U1_amplitude"], label=f"lambda = {wavelength:g} m")[0]
        axes[0].plot(points, [r["U1_amplitude"] for r in rows], "o", color=line.get_color())
        axes[1].plot(ce_curve, curve["P_load_mean"], color=line.get_color())
        axes[1].plot(points, [r["P_load_mean"] for r in rows], "o", color=line.get_color())
        table_rows += [["harmonic", wavelength, ce, a, h] for ce, a, h in
                       zip(ce_curve, curve["U1_amplitude"], curve["P_load_mean"], strict=True)]
        table_rows += [["cosim", wavelength, ce, r["U1_amplitude"], r["P_load_mean"]] for ce, r in
                       zip(points, rows, strict=True)]
        trends["table2"][f"{wavelength:g}"] = {
            "Ce_range": [points[0], points[-1]],
            "amplitude_change": rows[-1]["U1_amplitude"] / rows[0]["U1_amplitude"] - 1.0,
            "amplitude_falls_with_Ce": _monotone([r["U1_amplitude"] for r in rows], decreasing=True),
            "harvested_power_rises_with_Ce": _monotone([r["P_load_mean"] for r in rows], decreasing=False)}
    for axis, label in ((axes[0], "amplitude at X_1 [m]"), (axes[1], "mean harvested power [W]")):
        axis.set_xlabel("Ce [N s/m]")
        axis.set_ylabel(label)
        axis.set_yscale("log")
        axis.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    figure.suptitle("Track excitation at the Table 2 wavelengths (lines: harmonic, points: co-simulation)")
    save_figure(figure, out / "table2_vs_ce.png")
    _write_csv(out / "table2_vs_ce.csv", ["source", "wavelength_m", "Ce_Ns_per_m", "U1_amplitude_m",
                                          "P_load_mean_W"], table_rows)
    progress(3, 3)
    trends["paper_trend_holds"] = all(trends[c]["amplitude_falls_with_Ce"] and trends[c]["harvested_power_rises_with_Ce"]
                                      for c in _CASES)
    (out / "trends.json").write_text(json.dumps(trends, indent=2) + "\n", encoding="utf-8")
    if not math.isfinite(sum(trends[c]["amplitude_change"] for c in _CASES)):
        raise RuntimeError("reproduce: non-finite results")
    return trends
