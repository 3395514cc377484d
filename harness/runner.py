"""Running scenarios through the co-simulation or a reference, and summarising them.

Results land in ``results/<scenario>/<run-id>/`` (``signals.csv``, ``metadata.json``,
``summary.json``); the run id comes from the resolved scenario and the kind of run
(:func:`run_id`: the scenario's hash for a co-simulation, with ``-reference-<model>`` for a
reference), so the same inputs land in the same place.

The summary of a run comes from its :class:`railcosim.physics.Response` (a co-simulation's
through :func:`railcosim.fmus.vehicle.response_of`, a reference's directly, the harmonic
solution's exactly): :meth:`~railcosim.physics.Response.period_summary` over the last full
excitation period (the whole run for non-harmonic excitations), turned into a row with the
main job's keys by :func:`railcosim.harness.summary.summary_row`: ``case``, ``model``, ``Ce``,
``U1_amplitude`` (m, the amplitude at the excitation frequency of the displacement at the
front unit X_1), ``P_in_mean``, ``P_load_mean``, ``P_coil_mean`` (W), plus ``source``,
``scenario``, ``run_id`` and, for co-simulation runs, the counters.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from railcosim import cosim, fmus, physics
from railcosim.fmus.build import DEFAULT_OUT

from .progress import ProgressBar
from .scenario import Scenario
from .summary import summary_row

__all__ = ["run_scenario", "reference_summary", "scenario_row", "scenario_system", "scenario_step_control",
           "ProgressBar", "DEFAULT_RESULTS", "run_id", "run_folder"]

DEFAULT_RESULTS = Path("results")


def run_id(scenario: Scenario, kind: str = "cosim") -> str:
    """Id of a run of ``scenario``: ``kind`` is ``"cosim"`` or a reference model."""
    return scenario.run_id if kind == "cosim" else f"{scenario.run_id}-reference-{kind}"


def run_folder(out_root: str | Path, scenario: Scenario, kind: str = "cosim") -> Path:
    """``<out_root>/<scenario>/<run-id>/``."""
    return Path(out_root) / scenario.name / run_id(scenario, kind)


def scenario_row(scenario: Scenario, summary: physics.PeriodSummary, source: str,
                 model: str | None = None) -> dict[str, Any]:
    """The summary row of a run of ``scenario`` (see :func:`railcosim.harness.summary.summary_row`)."""
    return summary_row(summary, case=scenario.case, model=model or scenario.model,
                       ce=scenario.harvesting_coefficients, source=source, scenario=scenario.name)


def scenario_system(scenario: Scenario, fmu_dir: str | Path = DEFAULT_OUT) -> cosim.SystemDescription:
    """The system of FMUs of a scenario (built into ``fmu_dir`` when missing or stale)."""
    return fmus.vehicle_system(scenario.vehicle, scenario.excitation, scenario.model,
                               experiment=cosim.Experiment(scenario.start, scenario.stop, scenario.step),
                               fmu_dir=fmu_dir)


def scenario_step_control(scenario: Scenario) -> cosim.StepController:
    """The scenario's step controller; error-controlled ones get its tolerances and steps up to 16 x its step."""
    if scenario.step_control == "fixed":
        return cosim.step_controller("fixed")
    return cosim.step_controller(scenario.step_control, rtol=scenario.tolerances[0], atol=scenario.tolerances[1],
                                 h_max=scenario.step * 16)


def run_scenario(scenario: Scenario, *, out_root: str | Path | None = DEFAULT_RESULTS,
                 fmu_dir: str | Path = DEFAULT_OUT, quiet: bool = True,
                 slaves: str = "fmu") -> tuple[cosim.CosimResult, dict[str, Any]]:
    """Co-simulate a scenario; returns the result and its summary (also written to ``summary.json``)."""
    system = scenario_system(scenario, fmu_dir)
    run_dir = None if out_root is None else run_folder(out_root, scenario)
    result = cosim.run(system, scenario.algorithm, extrapolation=scenario.extrapolation,
                       step_control=scenario_step_control(scenario), slaves=slaves,
                       record=list(scenario.record) or None, out_dir=run_dir,
                       progress=ProgressBar(scenario.name, enabled=not quiet), algorithm_options=scenario.options)
    try:
        response = fmus.response_of(result, scenario.vehicle, scenario.model)
    except KeyError as error:
        raise cosim.CosimError(f"the summary needs {error.args[0]} recorded; add it to record.signals (the "
                               f"summary reads {', '.join(fmus.vehicle.PHYSICS_SIGNALS)})") from None
    summary = scenario_row(scenario, response.period_summary(scenario.period), "cosim")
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
        summary = scenario_row(scenario, solution.period_summary(), "harmonic")
    elif kind in physics.MODELS:
        trajectory = physics.simulate_exact(scenario.vehicle, scenario.excitation, kind, stop=scenario.stop,
                                            step=scenario.step)
        summary = scenario_row(scenario, trajectory.period_summary(scenario.period), trajectory.source, model=kind)
    else:
        raise physics.ParameterError("model", kind, "must be 'full', 'reduced' or 'harmonic'")
    summary["run_id"] = run_id(scenario, kind)
    if out_root is not None:
        run_dir = run_folder(out_root, scenario, kind)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        summary["out_dir"] = str(run_dir)
    return summary
