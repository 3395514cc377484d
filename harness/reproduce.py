"""The paper's results (Figs. 4, 5 and the Table 2 wavelengths): ``railcosim reproduce``.

Co-simulates Case I and II (time histories at ``Ce = 5e4 N s/m``, amplitudes and mean powers
against ``Ce``) and the Table 2 wavelengths, and writes PNG plots with the CSV data behind each
and ``trends.json`` (does the paper's trend hold?). Plots read results; they never simulate.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from railcosim.cosim.results import load_signals
from railcosim.physics.response import fourier_amplitude

from . import plotstyle
from .plotstyle import save_figure
from .runner import DEFAULT_RESULTS, ProgressBar, run_scenario
from .scenario import SCENARIO_DIR, load_scenario
from .summary import summary_row
from .sweep import run_sweep

__all__ = ["reproduce", "reproduce_command", "table2_figure", "amplitude_scaling", "CE_POINTS", "REALISTIC_AMPLITUDE"]

#: Co-simulation points against Ce (N s/m); the harmonic curve uses a fine grid.
CE_POINTS = (0.0, 2.5e4, 5e4, 1e5, 1.5e5, 2e5)
_CASES = {"track": SCENARIO_DIR / "case1_track.toml", "aero": SCENARIO_DIR / "case2_aero.toml"}
_CE_KEY = "vehicle.unit_defaults.harvesting_coefficient"
#: A realistic track irregularity amplitude (m) for the note on the Table 2 plot: the paper's
#: Eq. 4-5 uses A = 1 m, which gives the short wavelengths' megawatts.
REALISTIC_AMPLITUDE = 1e-3


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows([[repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row] for row in rows])


#: Samples per period of the harmonic curves' power amplitudes (any number is exact: see below).
_HARMONIC_SAMPLES = 4096
#: Keys of a ``<case>_vs_ce`` row, in the order of the CSV columns.
_VS_CE_KEYS = ("U1_amplitude", "P_in_amplitude", "P_load_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean")


def _power_amplitudes(response: physics.Response, period: float) -> dict[str, float]:
    """Amplitude of the ``2 W`` oscillation of the input and harvested power over the last ``period`` (W).

    At steady state a power (a sum of products of two harmonics at ``W = 2 pi / period``) is
    its mean plus one harmonic at ``2 W``; that harmonic's amplitude is half the power's
    peak-to-peak swing. It is taken as the ``2 W`` Fourier coefficient over the last whole
    period (trapezoidal rule on uniform samples: exact for it, where reading the sampled
    crest would be low by up to ``(W h)^2 / 2``).
    """
    t = np.asarray(response.time)
    step = float(t[1] - t[0])
    window = t >= t[-1] - period - 0.5 * step
    powers = response.powers()
    return {f"{key}_amplitude": float(fourier_amplitude(t[window], np.asarray(powers[key])[window],
                                                        4.0 * math.pi / period))
            for key in ("P_in", "P_load")}


def _harmonic_curve(excitation: physics.Excitation, ce_values: np.ndarray) -> dict[str, np.ndarray]:
    """The harmonic solution's summary keys and power amplitudes against ``Ce`` (the curves behind the points)."""
    rows = []
    t = np.linspace(0.0, excitation.period, _HARMONIC_SAMPLES + 1)
    for ce in ce_values:
        solution = physics.solve_harmonic(physics.paper_example(harvesting_coefficient=float(ce)), excitation, "full")
        row = summary_row(solution.period_summary(), case="", model="full", ce=float(ce), source="harmonic")
        rows.append({**row, **_power_amplitudes(solution.response(t), excitation.period)})
    return {key: np.array([row[key] for row in rows]) for key in _VS_CE_KEYS}


class _Recorded:
    """A finished run read back from its results folder (what :func:`fmus.response_of` needs)."""

    def __init__(self, folder: str | Path) -> None:
        self.time, self.signals = load_signals(folder)


def _cosim_amplitudes(row: dict[str, Any], scenario_file: Path, overrides: dict[str, Any],
                      period: float) -> dict[str, float]:
    """Power amplitudes over the last period of a sweep case's run (read from its ``signals.csv``)."""
    scenario = load_scenario(scenario_file, {**overrides, "vehicle": {"unit_defaults": {
        "harvesting_coefficient": row["Ce"]}}})
    response = fmus.response_of(_Recorded(row["out_dir"]), scenario.vehicle, scenario.model)
    return _power_amplitudes(response, period)


def _power_unit(values: np.ndarray) -> tuple[float, str]:
    """(scale, unit) for drawing a power: kW when it reaches 10 kW (Case I's input power), else W."""
    return (1e-3, "kW") if float(np.max(np.abs(values))) >= 1e4 else (1.0, "W")


def _mark_clipped(axis: Any, time: np.ndarray, values: np.ndarray, unit: str) -> None:
    """Shade and say where the start-up transient leaves the (steady-state) y range of ``axis``."""
    low, high = axis.get_ylim()
    outside = np.flatnonzero((values < low) | (values > high))
    if outside.size == 0:
        return
    end = float(time[outside[-1]])
    axis.axvspan(float(time[0]), end, color="0.85", zorder=0)
    extreme = float(values[np.argmax(np.abs(values))])
    axis.text(0.01, 0.04, f"start-up transient from rest clipped until t = {end:.3g} s (reaches {extreme:.3g} {unit})",
              transform=axis.transAxes, fontsize=7, va="bottom",
              bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.9})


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
        figure, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
        # Case I's input power (MW swings around a kW mean) is drawn in kW: plain tick labels stay short
        in_scale, in_unit = _power_unit(steady["P_in"])
        for axis, key, label, unit, scale in ((axes[0], "U1", "displacement at X_1 [m]", "m", 1.0),
                                              (axes[1], "P_in", f"input power [{in_unit}]", in_unit, in_scale),
                                              (axes[2], "P_load", "harvested power [W]", "W", 1.0)):
            drawn = scale * np.asarray(series[key])
            axis.plot(result.time, drawn, color=plotstyle.algorithm_colour(scenario.algorithm),
                      label=f"co-simulation (full model, {scenario.algorithm} p={scenario.extrapolation}, from rest)")
            axis.plot(result.time, scale * np.asarray(steady[key]), "--", color=plotstyle.REFERENCE_COLOUR,
                      label="harmonic steady state")
            axis.set_ylabel(label)
            axis.grid(True, alpha=0.3)
            plotstyle.plain_axis(axis)
            # the y range is the steady state's (the second half of the run); the start-up transient
            # from rest can be orders of magnitude larger and is then clipped, shaded and stated
            tail = drawn[len(drawn) // 2:]
            low, high = float(np.min(tail)), float(np.max(tail))
            margin = 0.5 * (high - low) or abs(high) or 1.0
            axis.set_ylim(low - margin, high + margin)
            _mark_clipped(axis, result.time, drawn, unit)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("time [s]")
        figure.suptitle(f"Case {'I (track)' if case == 'track' else 'II (aerodynamic)'}: time histories, "
                        "Ce = 5e4 N s/m (Fig. " + ("4" if case == "track" else "5") + ", left)")
        save_figure(figure, out / f"{case}_time_histories.png")

        rows, _ = run_sweep(path, {_CE_KEY: list(ce_points)}, overrides=fast, out_root=results, fmu_dir=fmu_dir,
                            workers=workers)
        rows = [{**r, **_cosim_amplitudes(r, path, fast, scenario.period)} for r in rows]
        curve = _harmonic_curve(scenario.excitation, ce_curve)
        header = ["source", "Ce_Ns_per_m", "U1_amplitude_m", "P_in_amplitude_W", "P_load_amplitude_W",
                  "P_in_mean_W", "P_load_mean_W", "P_coil_mean_W"]
        _write_csv(out / f"{case}_vs_ce.csv", header,
                   [["cosim", ce, *(r[key] for key in _VS_CE_KEYS)] for ce, r in zip(ce_points, rows, strict=True)]
                   + [["harmonic", ce, *(curve[key][k] for key in _VS_CE_KEYS)] for k, ce in enumerate(ce_curve)])
        figure, axes, legend_axis = plotstyle.panels(3, nrows=2, figsize=(13, 8), legend_height=0.12)
        panels = (("U1_amplitude", "displacement amplitude at X_1 [m]", 1.0),
                  ("P_in_amplitude", f"input power amplitude [{in_unit}]", in_scale),
                  ("P_load_amplitude", "harvested power amplitude [W]", 1.0),
                  ("P_in_mean", f"mean input power [{in_unit}]", in_scale),
                  ("P_load_mean", "mean harvested power I^2 R [W]", 1.0),
                  ("P_coil_mean", "mean coil loss I^2 r [W]", 1.0))
        for axis, (key, label, scale) in zip(axes.reshape(-1), panels, strict=True):
            axis.plot(ce_curve, scale * curve[key], "-", color=plotstyle.REFERENCE_COLOUR, label="harmonic solution")
            axis.plot(ce_points, [scale * r[key] for r in rows], linestyle="none",
                      **{k: v for k, v in plotstyle.series_style(scenario.algorithm, scenario.extrapolation).items()
                         if k != "linestyle"},
                      label=f"co-simulation (full model, {scenario.algorithm} p={scenario.extrapolation})")
            axis.set_xlabel("Ce [N s/m]")
            axis.set_ylabel(label)
            axis.grid(True, alpha=0.3)
            plotstyle.plain_axis(axis)
            plotstyle.ce_ticks(axis)
        axes[0, 0].set_title("the paper's right panels: amplitudes", fontsize=9, loc="left")
        axes[1, 0].set_title("extra: period means", fontsize=9, loc="left")
        plotstyle.shared_legend(legend_axis, axes.reshape(-1)[:1], ncol=2,
                                title="amplitude of a power: of its oscillation at twice the excitation frequency "
                                      "(half its peak-to-peak swing), over the last period")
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
    table2: list[dict[str, Any]] = []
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
        table2.append({"wavelength": wavelength, "curve": curve, "points": points, "rows": rows})
        table_rows += [["harmonic", wavelength, ce, a, h] for ce, a, h in
                       zip(ce_curve, curve["U1_amplitude"], curve["P_load_mean"], strict=True)]
        table_rows += [["cosim", wavelength, ce, r["U1_amplitude"], r["P_load_mean"]] for ce, r in
                       zip(points, rows, strict=True)]
        trends["table2"][f"{wavelength:g}"] = {
            "Ce_range": [points[0], points[-1]],
            "amplitude_change": rows[-1]["U1_amplitude"] / rows[0]["U1_amplitude"] - 1.0,
            "amplitude_falls_with_Ce": _monotone([r["U1_amplitude"] for r in rows], decreasing=True),
            "harvested_power_rises_with_Ce": _monotone([r["P_load_mean"] for r in rows], decreasing=False)}
    save_figure(table2_figure(ce_curve, table2), out / "table2_vs_ce.png")
    _write_csv(out / "table2_vs_ce.csv", ["source", "wavelength_m", "Ce_Ns_per_m", "U1_amplitude_m",
                                          "P_load_mean_W"], table_rows)
    progress(3, 3)
    trends["paper_trend_holds"] = all(trends[c]["amplitude_falls_with_Ce"] and trends[c]["harvested_power_rises_with_Ce"]
                                      for c in _CASES)
    (out / "trends.json").write_text(json.dumps(trends, indent=2) + "\n", encoding="utf-8")
    if not math.isfinite(sum(trends[c]["amplitude_change"] for c in _CASES)):
        raise RuntimeError("reproduce: non-finite results")
    return trends


def amplitude_scaling(wavelength: float, ce: float, realistic: float = REALISTIC_AMPLITUDE) -> dict[str, float]:
    """The harmonic solution's harvested power and displacement amplitude at the paper's track amplitude and
    at ``realistic``, and their ratios: what the Table 2 plot's note says.

    Parameters
    ----------
    wavelength : float
        Track wavelength (m).
    ce : float
        Harvesting coefficient (N s/m).
    realistic : float
        The track amplitude to scale to (m).

    Returns
    -------
    dict
        ``amplitude`` (the paper's track amplitude, m), ``realistic`` (m), ``P_load_mean`` and
        ``P_load_mean_realistic`` (W), ``U1_amplitude`` and ``U1_amplitude_realistic`` (m),
        ``power_factor`` and ``displacement_factor`` (realistic over paper's; the model is linear in
        the track, so they are the amplitude ratio squared and the ratio, to round-off).
    """
    vehicle = physics.paper_example(harvesting_coefficient=ce)
    paper = physics.Excitation.case_track(wavelength=wavelength)
    scaled = physics.Excitation.case_track(wavelength=wavelength, amplitude=realistic)
    at = {name: summary_row(physics.solve_harmonic(vehicle, excitation, "full").period_summary(), case="",
                            model="full", ce=ce, source="harmonic")
          for name, excitation in (("paper", paper), ("realistic", scaled))}
    return {"amplitude": paper.track.amplitude, "realistic": realistic,
            "P_load_mean": at["paper"]["P_load_mean"], "P_load_mean_realistic": at["realistic"]["P_load_mean"],
            "U1_amplitude": at["paper"]["U1_amplitude"], "U1_amplitude_realistic": at["realistic"]["U1_amplitude"],
            "power_factor": at["realistic"]["P_load_mean"] / at["paper"]["P_load_mean"],
            "displacement_factor": at["realistic"]["U1_amplitude"] / at["paper"]["U1_amplitude"]}


def table2_figure(ce_curve: np.ndarray, series: list[dict[str, Any]]) -> Any:
    """The Table 2 figure: amplitude at X_1 and mean harvested power against ``Ce`` per wavelength.

    ``series`` has one dict per wavelength: ``wavelength`` (m), ``curve`` (the harmonic solution's
    ``U1_amplitude`` and ``P_load_mean`` over ``ce_curve``), ``points`` (the co-simulated ``Ce``) and
    ``rows`` (their summaries). The paper's track amplitude of 1 m makes the short wavelengths'
    powers megawatts: the figure says so, scales both quantities to :data:`REALISTIC_AMPLITUDE` on
    right-hand axes (factors from :func:`amplitude_scaling`) and names the largest power drawn.
    """
    figure, axes, legend_axis = plotstyle.panels(2, figsize=(11, 5.2), legend_height=0.3)
    for colour, entry in zip(plotstyle.EXTRA_COLOURS, series, strict=False):
        curve, points, rows = entry["curve"], entry["points"], entry["rows"]
        axes[0].plot(ce_curve, curve["U1_amplitude"], color=colour, label=f"lambda = {entry['wavelength']:g} m")
        axes[0].plot(points, [r["U1_amplitude"] for r in rows], "o", color=colour)
        harvesting = ce_curve > 0  # Ce = 0 harvests nothing: no point on the log axis
        axes[1].plot(ce_curve[harvesting], curve["P_load_mean"][harvesting], color=colour)
        axes[1].plot(points, [r["P_load_mean"] for r in rows], "o", color=colour)
    for axis, label in ((axes[0], "amplitude at X_1 [m]"), (axes[1], "mean harvested power [W]")):
        axis.set_xlabel("Ce [N s/m]")
        axis.set_ylabel(label)
        axis.set_yscale("log")
        axis.grid(True, which="both", alpha=0.3)
        plotstyle.ce_ticks(axis)
    plotstyle.log_ticks(axes[0], "y")  # the amplitudes span about one decade: label 1-2-5 plainly
    plotstyle.decade_ticks(axes[1], "y")
    # the largest power drawn, and the same point at a realistic amplitude (the model is linear in the track)
    top, k = max(((entry, int(np.argmax(entry["curve"]["P_load_mean"]))) for entry in series),
                 key=lambda pair: pair[0]["curve"]["P_load_mean"][pair[1]])
    scaling = amplitude_scaling(top["wavelength"], float(ce_curve[k]))
    power, displacement = scaling["power_factor"], scaling["displacement_factor"]
    from matplotlib.ticker import FixedLocator

    right = axes[1].secondary_yaxis("right", functions=(lambda p: p * power, lambda p: p / power))
    right.set_ylabel(f"at a track amplitude of {scaling['realistic'] * 1e3:g} mm [W]")
    plotstyle.decade_ticks(right, "y")
    right = axes[0].secondary_yaxis("right", functions=(lambda u: u * displacement * 1e3,
                                                        lambda u: u / displacement / 1e3))
    right.set_ylabel(f"at a track amplitude of {scaling['realistic'] * 1e3:g} mm [mm]")
    right.yaxis.set_major_locator(FixedLocator([t * displacement * 1e3 for t in axes[0].get_yticks()]))
    right.yaxis.set_major_formatter(axes[0].yaxis.get_major_formatter())
    right.yaxis.set_minor_formatter(axes[0].yaxis.get_minor_formatter())
    note = (f"Left axes: the paper's track amplitude A = {scaling['amplitude']:g} m (Eq. 4-5), not a physical one: "
            f"{_watts(scaling['P_load_mean'])} harvested at {top['wavelength']:g} m, Ce = {_ce(ce_curve[k])} N s/m.\n"
            f"The model is linear in A, the power goes with A^2: at A = {scaling['realistic'] * 1e3:g} mm multiply "
            f"the powers by {power:.3g} ({_watts(scaling['P_load_mean_realistic'])} there) and the displacements "
            f"by {displacement:.3g} (right axes).")
    plotstyle.shared_legend(legend_axis, axes, ncol=len(series),
                            title=f"lines: harmonic solution, points: co-simulation (full model)\n{note}")
    figure.suptitle("Track excitation at the Table 2 wavelengths (lines: harmonic, points: co-simulation)")
    return figure


def _ce(value: float) -> str:
    """A harvesting coefficient as the plots' ticks write it: ``"2e5"``, ``"5e4"``."""
    return f"{value:.3g}".replace("e+0", "e").replace("e+", "e")


def _watts(value: float) -> str:
    """A power with its prefix: ``"58.3 MW"``, ``"58.3 W"``."""
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m")):
        if abs(value) >= scale:
            return f"{value / scale:.3g} {prefix}W"
    return f"{value:.3g} W"


def reproduce_command(args: argparse.Namespace) -> int:
    """``railcosim reproduce``: the figures and their data written, the trends printed."""
    from .arguments import results_go
    from .folders import output_folder

    output_folder(args.out)
    output_folder(args.results, "--results")
    results_go(args, args.results)
    trends = reproduce(args.out, results=args.results, fmu_dir=args.fmu_dir, quick=args.quick,
                       quiet=args.quiet or args.json, workers=args.workers)
    if args.json:
        print(json.dumps(trends, indent=2))
        return 0
    for case in ("track", "aero"):
        t = trends[case]
        print(f"{case}: amplitude at X_1 {'falls' if t['amplitude_falls_with_Ce'] else 'does NOT fall'} with Ce "
              f"({100 * t['amplitude_change']:+.3g} % over Ce {t['Ce_range'][0]:g}..{t['Ce_range'][1]:g}), harvested "
              f"power {'rises' if t['harvested_power_rises_with_Ce'] else 'does NOT rise'}; co-simulation vs "
              f"harmonic {t['max_relative_difference_to_harmonic']:.1e}")
    for wavelength, t in trends["table2"].items():
        print(f"track lambda = {wavelength} m: amplitude {100 * t['amplitude_change']:+.3g} % over Ce "
              f"{t['Ce_range'][0]:g}..{t['Ce_range'][1]:g}")
    print(f"the paper's trend {'holds' if trends['paper_trend_holds'] else 'does NOT hold'}; files in {args.out}")
    return 0
