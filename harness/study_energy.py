"""``railcosim study energy``: does the energy correction ever make what a user reads worse?

Each shipped case runs to its steady state without and with ``master.energy_correction``; the
errors of the harvested power's mean and of the amplitude at X_1 against the harmonic solution
(Eq. 3-5..3-7) are compared as ``error with / error without``, and each case records whether a
run of it is warned that the correction can be worse (:mod:`.correction_warning`). Written as
``energy_correction.json``, ``energy_correction.csv`` and ``energy_correction.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from railcosim import cosim, fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from .correction_warning import correction_warning
from .plotstyle import save_figure
from .runner import scenario_system
from .scenario import ScenarioError, load_scenario, shipped_scenarios

__all__ = ["energy_rows", "main", "write_results", "CASES", "SCENARIOS", "STEPS", "FLOOR", "SelectedCorrection"]

#: The scenarios compared: the paper's two cases and the Table 2 wavelength of 25 m.
SCENARIOS: tuple[str, ...] = ("case1_track", "case2_aero", "table2_lambda25")
#: The steps of the study (s).
STEPS: tuple[float, ...] = (1e-3, 2e-3, 5e-3)
#: (scenario, extrapolation order, step in s): the 3 x 3 x 3 cases of the study (p = 0: refused).
CASES: tuple[tuple[str, int, float], ...] = tuple((name, p, step) for name in SCENARIOS for p in (0, 1, 2)
                                                  for step in STEPS)
#: Relative errors below this are at the accuracy of the comparison, not coupling error: the error of
#: the amplitude at X_1 on case1_track, p = 2, does not fall with the step (3.2e-12, 2.4e-12, 4.6e-12
#: at 1, 2, 5 ms, docs/studies.md); a corrected error below it does not count as worse.
FLOOR = 1e-11
#: The rows' keys, in the order of ``energy_correction.csv``.
COLUMNS = ("scenario", "extrapolation", "step", "status", "P_load_error_plain", "P_load_error_corrected",
           "P_load_ratio", "U1_error_plain", "U1_error_corrected", "U1_ratio", "P_load_signed_plain",
           "P_load_signed_corrected", "P_load_units_plain", "P_load_units_corrected", "residual_abs_plain",
           "residual_abs_corrected", "worse", "warned", "warning", "message", "wall")


class SelectedCorrection(cosim.Manipulator):
    """The master's :class:`railcosim.cosim.EnergyCorrection` with another choice of corrected signals.

    Created before the run (an observer), bound to the run's energy monitor at the first step.

    Parameters
    ----------
    signals : str or sequence of str
        As :class:`railcosim.cosim.EnergyCorrection` takes it (``"all"``, ``"bonds"``, ...).
    """

    def __init__(self, signals: str | Sequence[str]) -> None:
        self.signals = signals
        self.inner: cosim.EnergyCorrection | None = None

    def step_commencing(self, execution: cosim.Observable, t: float, h: float) -> None:
        if self.inner is None:
            self.inner = cosim.EnergyCorrection(execution.energy, self.signals)
        self.inner.step_commencing(execution, t, h)


def _errors(name: str, p: int, step: float, correction: bool | str | Callable[..., Any], fmu_dir: str | Path
            ) -> dict[str, float]:
    """One steady-state run: relative errors of the P_load mean and the U1 amplitude (dimensionless)."""
    scenario = load_scenario(shipped_scenarios()[name], {"master": {"extrapolation": p, "step": step},
                                                          "periods": "auto"})
    extra: dict[str, Any] = {}
    if isinstance(correction, str):  # the master's correction with another signal selection
        correction = (lambda signals=correction: SelectedCorrection(signals))
    if callable(correction):  # an experimental manipulator (a factory taking nothing)
        extra["observers"] = [correction()]
        correction = False
    start = time.perf_counter()
    result = cosim.run(scenario_system(scenario, fmu_dir), scenario.algorithm, extrapolation=p,
                       slaves="inprocess", energy_correction=bool(correction), **extra)
    wall = time.perf_counter() - start
    summary = fmus.response_of(result, scenario.vehicle, scenario.model).period_summary(scenario.period)
    exact = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model).period_summary()
    residual = result.metadata.get("energy_residual", {}).get("absolute_per_bond", {})
    p_load = summary.means["P_load"] / exact.means["P_load"] - 1.0
    u1 = summary.unit_amplitudes[0] / exact.unit_amplitudes[0] - 1.0
    units = [float(a / b - 1.0) for a, b in zip(summary.unit_means["P_load"], exact.unit_means["P_load"], strict=True)]
    return {"P_load": abs(p_load), "U1": abs(u1), "P_load_signed": p_load, "U1_signed": u1, "P_load_units": units,
            "residual_abs": float(sum(residual.values())), "wall": wall}


def energy_rows(cases: Sequence[tuple[str, int, float]] = CASES, *, fmu_dir: str | Path = DEFAULT_OUT,
                correction: bool | str | Callable[..., Any] = True,
                progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Errors with and without the energy correction on each case.

    Parameters
    ----------
    cases : sequence of (str, int, float)
        (shipped scenario name, extrapolation order, step in s); default :data:`CASES`.
    fmu_dir : path
        Where the FMUs are (built if missing).
    correction : bool or callable
        ``True``: the master's correction (``energy_correction=True``); a callable returning a
        :class:`railcosim.cosim.Manipulator`: that one instead (to compare formulations); a
        str: the master's correction with that ``signals`` selection
        (:class:`railcosim.cosim.EnergyCorrection`, e.g. ``"all"``).
    progress : callable(row), optional
        Called with every finished row.

    Returns
    -------
    list of dict
        Per case: ``scenario``, ``extrapolation``, ``step`` (s), ``status`` (``"corrected"`` or
        ``"refused"``), ``message`` (the refusal, else empty), ``P_load_error_plain``,
        ``P_load_error_corrected``, ``P_load_ratio``, ``U1_error_plain``, ``U1_error_corrected``,
        ``U1_ratio`` (relative errors against the harmonic solution and corrected / plain; for a
        refused case the corrected run is the plain run, ratio 1), ``residual_abs_plain``,
        ``residual_abs_corrected`` (integrated ``|energy residual|`` over all bonds, J), ``wall`` (s),
        ``P_load_signed_plain``, ``P_load_signed_corrected`` (signed relative errors),
        ``P_load_units_plain``, ``P_load_units_corrected`` (signed relative error of each unit's
        mean harvested power, a list), ``worse`` (a corrected error above the plain one and above
        :data:`FLOOR`), ``warning`` (what a run of this case with the correction is warned,
        :func:`~railcosim.harness.correction_warning.correction_warning`; empty: nothing) and
        ``warned`` (bool).
    """
    rows = []
    for name, p, step in cases:
        row: dict[str, Any] = {"scenario": name, "extrapolation": p, "step": step, "status": "corrected",
                               "message": ""}
        plain = _errors(name, p, step, False, fmu_dir)
        warning = None
        try:
            corrected_scenario = load_scenario(shipped_scenarios()[name], {
                "master": {"extrapolation": p, "step": step, "energy_correction": True}, "periods": "auto"})
        except ScenarioError as error:  # refused before the run: the user gets the plain run
            row["status"], row["message"], corrected = "refused", str(error), plain
        else:
            warning = correction_warning(corrected_scenario)
            corrected = _errors(name, p, step, correction, fmu_dir)
        for key in ("P_load", "U1"):
            row[f"{key}_error_plain"], row[f"{key}_error_corrected"] = plain[key], corrected[key]
            row[f"{key}_ratio"] = corrected[key] / plain[key] if plain[key] > 0 else 1.0
        row["residual_abs_plain"], row["residual_abs_corrected"] = plain["residual_abs"], corrected["residual_abs"]
        row["P_load_signed_plain"], row["P_load_signed_corrected"] = plain["P_load_signed"], corrected["P_load_signed"]
        row["P_load_units_plain"], row["P_load_units_corrected"] = plain["P_load_units"], corrected["P_load_units"]
        row["worse"] = any(corrected[k] > plain[k] and corrected[k] > FLOOR for k in ("P_load", "U1"))
        row["warning"], row["warned"] = warning or "", warning is not None
        row["wall"] = plain["wall"] + (corrected["wall"] if corrected is not plain else 0.0)
        rows.append(row)
        if progress is not None:
            progress(row)
    return rows


def _line(row: dict[str, Any]) -> str:
    head = f"{row['scenario']:16s} p={row['extrapolation']} {row['step'] * 1e3:g} ms"
    if row["status"] == "refused":
        return f"{head}: refused (plain run: P_load error {row['P_load_error_plain']:.3g}, U1 {row['U1_error_plain']:.3g})"
    verdict = (" WORSE, the run warns" if row["worse"] and row["warned"] else " WORSE, no warning" if row["worse"]
               else ", the run warns" if row["warned"] else "")
    return (f"{head}: P_load {row['P_load_error_plain']:.3g} -> {row['P_load_error_corrected']:.3g} "
            f"(x{row['P_load_ratio']:.3g}), U1 {row['U1_error_plain']:.3g} -> {row['U1_error_corrected']:.3g} "
            f"(x{row['U1_ratio']:.3g}), |residual| "
            f"x{row['residual_abs_corrected'] / max(row['residual_abs_plain'], 1e-300):.3g}"
            f"{verdict}")


def _plot(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """``energy_correction.png``: the error with the correction against the error without, P_load and U1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    figure, axes = plt.subplots(1, 2, figsize=(11.0, 4.8))
    markers = {name: marker for name, marker in zip(SCENARIOS, ("o", "s", "^"), strict=False)}
    colours = {1: "tab:blue", 2: "tab:orange"}
    done = [r for r in rows if r["status"] == "corrected"]
    for axis, key in zip(axes, ("P_load", "U1"), strict=True):
        values = [v for r in done for v in (r[f"{key}_error_plain"], r[f"{key}_error_corrected"]) if v > 0]
        low, high = (min(values) / 3, max(values) * 3) if values else (1e-12, 1.0)
        axis.loglog([low, high], [low, high], "k-", lw=0.8, label="equal (above: worse with the correction)")
        axis.axhspan(low, FLOOR, color="0.9", label=f"below {FLOOR:g}: accuracy of the comparison")
        for r in done:
            x, y = r[f"{key}_error_plain"], r[f"{key}_error_corrected"]
            if x <= 0 or y <= 0:
                continue
            axis.loglog(x, y, markers.get(r["scenario"], "x"), color=colours.get(r["extrapolation"], "k"),
                        markersize=4 + 1.2 * r["step"] * 1e3, markerfacecolor="none" if not r["warned"] else None)
            if y > x and y > FLOOR:
                axis.annotate(f"{r['scenario']} p={r['extrapolation']} {r['step'] * 1e3:g} ms", (x, y),
                              textcoords="offset points", xytext=(4, 4), fontsize=7)
        for name, marker in markers.items():
            axis.plot([], [], marker, color="0.4", markerfacecolor="none", label=name)
        for order, colour in colours.items():
            axis.plot([], [], "o", color=colour, label=f"Gauss-Seidel p = {order}")
        axis.plot([], [], "o", color="0.4", label="filled: the run warns")
        axis.set_xlim(low, high)
        axis.set_ylim(low, high)
        axis.set_xlabel(f"relative error of {key} without the correction")
        axis.set_ylabel(f"relative error of {key} with the correction")
        axis.set_title(f"{'period mean of P_load' if key == 'P_load' else 'amplitude at X_1'} (marker size: step)")
        axis.grid(True, which="both", alpha=0.3)
        for scale in (axis.xaxis, axis.yaxis):  # minor labels overlap on ranges under a decade
            scale.set_minor_formatter(NullFormatter())
    axes[0].legend(fontsize=7, loc="upper left")
    return save_figure(figure, path)


def write_results(rows: Sequence[dict[str, Any]], out: str | Path) -> list[Path]:
    """Write ``energy_correction.json``, ``energy_correction.csv`` and ``energy_correction.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "energy_correction.json", out / "energy_correction.csv"]
    written[0].write_text(json.dumps(list(rows), indent=1) + "\n", encoding="utf-8")
    with open(written[1], "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (" ".join(f"{v:.6g}" for v in row[k]) if isinstance(row.get(k), list) else row.get(k))
                             for k in COLUMNS})
    written.append(_plot(rows, out / "energy_correction.png"))
    return written


def main(args: Sequence[str] | None = None) -> int:
    """``railcosim study energy``: run the cases, print one line per case (or ``--json``), write the files.

    Returns 0 when the correction is never worse on the cases run or every case where it is worse
    is warned before its run, 1 otherwise.
    """
    parser = argparse.ArgumentParser(prog="railcosim study energy", description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default=str(DEFAULT_OUT), help="where the FMUs are (built if missing)")
    parser.add_argument("--scenario", action="append", choices=SCENARIOS, help="only these (repeatable)")
    parser.add_argument("--extrapolation", type=int, action="append", choices=(0, 1, 2), help="only these orders")
    parser.add_argument("--step", type=float, action="append", help="these steps (s) instead of the study's")
    parser.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    parser.add_argument("--quiet", action="store_true", help="print nothing (the files are still written)")
    parser.add_argument("--out", default=None, help="write energy_correction.json, .csv and .png into this folder")
    parser.add_argument("--signals", choices=cosim.EnergyCorrection.SELECTIONS,
                        help="which coupled signals the correction shifts (default: the master's)")
    options = parser.parse_args(args)
    for step in options.step or ():
        if not (math.isfinite(step) and step > 0):
            parser.error(f"--step {step!r}: must be a finite number > 0 (s)")
    cases = [c for c in CASES if (options.scenario is None or c[0] in options.scenario)
             and (options.extrapolation is None or c[1] in options.extrapolation)]
    if options.step:  # any step, not only the study's: each selected (scenario, order) at each
        pairs = dict.fromkeys((name, p) for name, p, _ in cases)
        cases = [(name, p, step) for name, p in pairs for step in options.step]
    talk = not (options.json or options.quiet)
    rows = energy_rows(cases, fmu_dir=options.fmu_dir, correction=options.signals or True,
                       progress=(lambda row: print(_line(row), flush=True)) if talk else None)
    if options.out is not None:
        written = write_results(rows, options.out)
        if talk:
            print(f"written: {', '.join(str(p) for p in written)}")
    if options.json and not options.quiet:
        print(json.dumps(rows, indent=1))
    unwarned = [r for r in rows if r["worse"] and not r["warned"]]
    return 1 if unwarned else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
