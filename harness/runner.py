"""Running scenarios through the co-simulation or a reference, and summarising them.

Results land in ``results/<scenario>/<run-id>/`` (``signals.csv``, ``metadata.json``,
``summary.json``); the run id comes from the resolved scenario and the kind of run
(:func:`run_id`: the scenario's hash for a co-simulation, with ``-reference-<model>`` for a
reference), so the same inputs land in the same place.

The summary of a run is computed over its last full excitation period (the whole run for
non-harmonic excitations) and has the keys of the main job's rows: ``case``, ``model``,
``Ce``, ``U1_amplitude`` (m, the amplitude at the excitation frequency of the displacement
at the front unit X_1), ``P_in_mean``, ``P_load_mean``, ``P_coil_mean`` (W), plus
``source``, ``scenario``, ``run_id`` and, for co-simulation runs, the counters.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import cosim, fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from .scenario import Scenario

__all__ = ["run_scenario", "reference_summary", "summarize_signals", "ProgressBar", "DEFAULT_RESULTS", "run_id",
           "run_folder"]

DEFAULT_RESULTS = Path("results")


class ProgressBar:
    """A one-line progress bar with the time left, on stderr (plain lines when not a terminal)."""

    def __init__(self, label: str, enabled: bool = True, stream=None, unit: str = "s") -> None:
        self.label = label
        self.unit = unit
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self._last = 0.0
        self._last_fraction = -1.0
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, t: float, stop: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        fraction = min(1.0, t / stop) if stop > 0 else 1.0
        if self._tty and now - self._last < 0.1 and fraction < 1.0:
            return
        if not self._tty and fraction - self._last_fraction < 0.1 and fraction < 1.0:
            return
        self._last, self._last_fraction = now, fraction
        elapsed = now - self.start
        left = elapsed * (1.0 - fraction) / fraction if fraction > 0 else math.nan
        bar = "#" * int(30 * fraction) + "." * (30 - int(30 * fraction))
        where = f"t = {t:.4g}/{stop:.4g} s" if self.unit == "s" else f"{t:g}/{stop:g} {self.unit}"
        text = f"{self.label} [{bar}] {100 * fraction:5.1f}% {where}, {left:5.1f} s left"
        self.stream.write(("\r" + text) if self._tty else (text + "\n"))
        if self._tty and fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


def run_id(scenario: Scenario, kind: str = "cosim") -> str:
    """Id of a run of ``scenario``: ``kind`` is ``"cosim"`` or a reference model."""
    return scenario.run_id if kind == "cosim" else f"{scenario.run_id}-reference-{kind}"


def run_folder(out_root: str | Path, scenario: Scenario, kind: str = "cosim") -> Path:
    """``<out_root>/<scenario>/<run-id>/``."""
    return Path(out_root) / scenario.name / run_id(scenario, kind)


def _window(time_values: np.ndarray, period: float | None) -> slice:
    """Samples of the last whole period (both ends), or all samples."""
    if period is None or time_values.size < 3:
        return slice(0, time_values.size)
    step = time_values[-1] - time_values[-2]
    samples = round(period / step)
    if samples < 2 or samples >= time_values.size or not np.allclose(np.diff(time_values[-samples - 1:]), step,
                                                                        rtol=1e-6):
        return slice(0, time_values.size)
    return slice(time_values.size - samples - 1, time_values.size)


def summarize_signals(scenario: Scenario, time_values: np.ndarray, displacement: np.ndarray, power_in: np.ndarray,
                      power_load: np.ndarray, power_coil: np.ndarray, source: str) -> dict[str, Any]:
    """The summary row of a run from its time histories (see the module docstring)."""
    window = _window(time_values, scenario.period)
    t = time_values[window]
    span = t[-1] - t[0]
    def mean(values: np.ndarray) -> float:
        """Trapezoidal period average (exact for the low harmonics of a periodic signal)."""
        v = values[window]
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)) / span) if span > 0 else float(v[-1])

    if scenario.period is not None and window.start > 0:
        amplitude = float(physics.fourier_amplitude(t, displacement[window], 2 * math.pi / scenario.period))
    else:
        amplitude = float(np.max(np.abs(displacement[window])))
    return _row(scenario, amplitude, mean(power_in), mean(power_load), mean(power_coil), source)


def _row(scenario: Scenario, amplitude: float, power_in: float, power_load: float, power_coil: float,
         source: str) -> dict[str, Any]:
    """A summary row with the main job's keys."""
    ce = [float(f"{value:.12g}") for value in scenario.harvesting_coefficients]  # B l round-trip round-off
    return {"case": scenario.case, "model": scenario.model, "Ce": ce[0] if len(set(ce)) == 1 else ce,
            "U1_amplitude": amplitude, "P_in_mean": power_in, "P_load_mean": power_load, "P_coil_mean": power_coil,
            "source": source, "scenario": scenario.name}


def _system(scenario: Scenario, fmu_dir: str | Path) -> cosim.SystemDescription:
    return fmus.vehicle_system(scenario.vehicle, scenario.excitation, scenario.model,
                                experiment=cosim.Experiment(scenario.start, scenario.stop, scenario.step),
                                fmu_dir=fmu_dir)


def run_scenario(scenario: Scenario, *, out_root: str | Path | None = DEFAULT_RESULTS,
                 fmu_dir: str | Path = DEFAULT_OUT, quiet: bool = True,
                 slaves: str = "fmu") -> tuple[cosim.CosimResult, dict[str, Any]]:
    """Co-simulate a scenario; returns the result and its summary (also written to ``summary.json``)."""
    system = _system(scenario, fmu_dir)
    run_dir = None if out_root is None else run_folder(out_root, scenario)
    control: Any = scenario.step_control
    if control == "richardson":
        control = cosim.RichardsonControl(rtol=scenario.tolerances[0], atol=scenario.tolerances[1],
                                          h_max=scenario.step * 16)
    elif control == "energy":
        control = cosim.EnergyControl(rtol=scenario.tolerances[0], atol=scenario.tolerances[1],
                                      h_max=scenario.step * 16)
    result = cosim.run(system, scenario.algorithm, extrapolation=scenario.extrapolation, step_control=control,
                       slaves=slaves, record=list(scenario.record) or None, out_dir=run_dir,
                       progress=ProgressBar(scenario.name, enabled=not quiet), algorithm_options=scenario.options)
    n = scenario.vehicle.n_units
    signals = result.signals
    try:
        power_in = signals["body.aero_power"] + sum(signals[f"bogie{i}.track_power"] for i in range(1, n + 1))
        load = sum(signals[f"circuit{i}.load_power"] for i in range(1, n + 1))
        coil = sum(signals[f"circuit{i}.coil_power"] for i in range(1, n + 1))
        displacement = signals["body.displacement[1]"]
    except KeyError as error:
        raise cosim.CosimError(f"the summary needs {error.args[0]} recorded; add it to record.signals") from None
    summary = summarize_signals(scenario, result.time, displacement, power_in, load, coil, "cosim")
    summary.update(run_id=scenario.run_id, algorithm=scenario.algorithm, extrapolation=scenario.extrapolation,
                   step=scenario.step, counters=result.counters.as_dict(),
                   out_dir=None if run_dir is None else str(run_dir))
    if run_dir is not None:
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return result, summary


def reference_summary(scenario: Scenario, kind: str, *, out_root: str | Path | None = DEFAULT_RESULTS) -> dict[str, Any]:
    """Summary of the monolithic reference: ``"full"``, ``"reduced"`` (time domain) or ``"harmonic"``."""
    if kind == "harmonic":
        solution = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model)
        means = solution.mean_powers()
        summary = _row(scenario, float(solution.unit_displacement_amplitudes[0]), means["P_in"], means["P_load"],
                       means["P_coil"], "harmonic")
    elif kind in physics.MODELS:
        trajectory = physics.simulate_exact(scenario.vehicle, scenario.excitation, kind, stop=scenario.stop,
                                            step=scenario.step)
        powers = trajectory.powers()
        summary = summarize_signals(scenario, trajectory.time, trajectory.unit_displacements[:, 0], powers["P_in"],
                                    powers["P_load"], powers["P_coil"], f"reference-{kind}")
        summary["model"] = kind
    else:
        raise physics.ParameterError("model", kind, "must be 'full', 'reduced' or 'harmonic'")
    summary["run_id"] = run_id(scenario, kind)
    if out_root is not None:
        run_dir = run_folder(out_root, scenario, kind)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        summary["out_dir"] = str(run_dir)
    return summary
