"""Running scenarios through the co-simulation or a monolithic reference, and summarising them.

One runner, :func:`cosimulate`, configures :func:`railcosim.cosim.run` from a scenario's master
settings, for scenarios and SSP archives alike. Results land in
``results/<scenario>/<run-id>/`` (:func:`run_folder`; the id comes from the resolved scenario,
so the same inputs land in the same place), with a ``summary.json`` of the main job's keys
(:func:`railcosim.harness.summary.summary_row`) over the last excitation period.
"""

from __future__ import annotations

import difflib
import json
import math
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import cosim, fmus, physics
from railcosim.cosim.results import METADATA_FILE, record_files, write_atomic
from railcosim.cosim.stepcontrol import MAX_STEP_GROWTH
from railcosim.fmus.build import DEFAULT_OUT
from railcosim.fmus.vehicle import default_record

from .correction_warning import CorrectionWarning, correction_warning
from .fmu_folders import prepare_fmus
from .progress import ProgressBar
from .run_folder import claimed, record_finished
from .random_track import COMPARED_KEYS, POINTS, acceleration_signal, is_random_track, realization_fields, recorded_comfort, \
    reference_row
from .scenario import Scenario, ScenarioError
from .summary_control import summary_control_options, summary_control_report
from .summary import summary_row

__all__ = ["run_scenario", "reference_summary", "scenario_row", "scenario_system", "scenario_step_control",
           "cosimulate", "ProgressBar", "DEFAULT_RESULTS", "run_id", "run_folder", "check_system", "system_outputs",
           "TransientWarning", "transient_report"]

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


def scenario_system(scenario: Scenario, fmu_dir: str | Path = DEFAULT_OUT,
                    fmu_kind: str | None = None) -> cosim.SystemDescription:
    """The system of FMUs of a scenario (built into ``fmu_dir`` when missing or stale).

    ``fmu_kind`` (``"pythonfmu"`` or ``"native"``) overrides the scenario's ``fmu_kind``.
    """
    kind = fmu_kind or scenario.fmu_kind
    prepare_fmus(fmus.structure_of(scenario.vehicle), fmu_dir, kind)
    return fmus.vehicle_system(scenario.vehicle, scenario.excitation, scenario.model,
                               experiment=cosim.Experiment(scenario.start, scenario.stop, scenario.step),
                               fmu_dir=fmu_dir, fmu_kind=kind, build=False, points=scenario.points)


def scenario_step_control(scenario: Scenario, system: cosim.SystemDescription | None = None) -> cosim.StepController:
    """The scenario's step controller; error-controlled ones get its tolerances and steps up to
    :data:`~railcosim.cosim.stepcontrol.MAX_STEP_GROWTH` times its step.

    With the ``system`` (its FMUs' outputs read), Richardson control also holds the summary's
    mean powers to the tolerance (:func:`~railcosim.harness.summary_control.summary_control_options`).
    """
    if scenario.step_control == "fixed":
        return cosim.step_controller("fixed")
    options = {}
    if scenario.step_control == "richardson":
        # each signal is scaled by its own largest magnitude over the last half excitation period (a peak of
        # any sinusoid at that frequency), so that a start transient does not loosen the tolerance for the run
        options = {"error_signals": scenario.error_signals,
                   "scale_window": None if scenario.period is None else scenario.period / 2}
        if system is not None:
            options.update(summary_control_options(scenario, system_outputs(system)))
    return cosim.step_controller(scenario.step_control, rtol=scenario.tolerances[0], atol=scenario.tolerances[1],
                                 h_max=MAX_STEP_GROWTH * scenario.step, **options)


@lru_cache(maxsize=32)
def _fmu_outputs(path: str, modified: float) -> frozenset[str]:
    """Output names of one FMU file (cached per path and modification time: a rebuilt FMU is read again)."""
    from fmpy import read_model_description

    return frozenset(v.name for v in read_model_description(path).modelVariables if v.causality == "output")


def system_outputs(system: cosim.SystemDescription) -> set[str]:
    """Every output of a system as ``instance.variable``, from its FMUs' model descriptions."""
    names: set[str] = set()
    for component in system.components:
        path = Path(component.fmu)
        names.update(f"{component.name}.{output}" for output in _fmu_outputs(str(path), path.stat().st_mtime))
    return names


def check_system(scenario: Scenario, system: cosim.SystemDescription) -> None:
    """Refuse scenario keys that name parts of the system it does not have, before a run.

    ``record.signals`` and ``master.error_signals`` must be outputs of the system (the scenario itself checked that the
    summary's signals are listed) and ``master.options.order`` (Gauss-Seidel's stepping order)
    must list every FMU instance once.

    Raises
    ------
    ScenarioError
        Naming the key and the value.
    """
    order = scenario.options.get("order")
    instances = [component.name for component in system.components]
    if order is not None and (not isinstance(order, list) or sorted(map(str, order)) != sorted(instances)
                              or not all(isinstance(name, str) for name in order)):
        raise ScenarioError(f"master.options.order = {order!r}: must list every FMU instance once, in stepping "
                            f"order ({', '.join(instances)})")
    if not scenario.record and not scenario.error_signals:
        return
    outputs = system_outputs(system)
    for key, names in (("master.error_signals", scenario.error_signals or ()), ("record.signals", scenario.record)):
        for index, name in enumerate(names):
            if name not in outputs:
                close = difflib.get_close_matches(name, sorted(outputs), n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                raise ScenarioError(f"{key}[{index}] = {name!r}: not an output of the system{hint}")


def _write_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    """``summary.json``, written whole or not at all: a sweep killed meanwhile must not find half a file.

    Raises
    ------
    OSError
        Naming the file (a full disk); no temporary file is left.
    """
    write_atomic(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")


def _finish_run_folder(run_dir: Path, summary: dict[str, Any]) -> None:
    """A co-simulated run's last writes: ``summary.json``, then its size and hash in ``metadata.json``.

    Raises
    ------
    railcosim.cosim.CosimError
        A write failed (naming the file); ``metadata.json`` then says ``failed`` where it can.
    """
    try:
        _write_summary(run_dir, summary)
        if "summary_control" in summary:  # the metadata says it too (what `railcosim info` reads)
            metadata = json.loads((run_dir / METADATA_FILE).read_text(encoding="utf-8"))
            metadata["summary_control"] = summary["summary_control"]
            write_atomic(run_dir / METADATA_FILE, json.dumps(metadata, indent=2) + "\n")
        record_files(run_dir, ["summary.json"])
    except (OSError, ValueError) as error:
        message = f"cannot write the results to {run_dir}: {error}"
        try:
            (run_dir / "summary.json").unlink(missing_ok=True)
            metadata = json.loads((run_dir / METADATA_FILE).read_text(encoding="utf-8"))
            metadata.update(status="failed", error=message)
            write_atomic(run_dir / METADATA_FILE, json.dumps(metadata, indent=2) + "\n")
        except (OSError, ValueError):
            pass
        raise cosim.CosimError(message) from None


def cosimulate(system: cosim.SystemDescription, scenario: Scenario, *, out_dir: Path | None,
               progress: ProgressBar, slaves: str = "fmu", loop: str = "auto", keep: float | None = None,
               metadata: dict[str, Any] | None = None,
               step_control: cosim.StepController | None = None) -> cosim.CosimResult:
    """:func:`railcosim.cosim.run` of ``system`` with the master settings of ``scenario``.

    The one place that turns a scenario's ``[master]`` and ``[record]`` tables into a run:
    algorithm and its options, extrapolation, step control, energy correction, the recorded
    signals and their interval.

    Parameters
    ----------
    system : SystemDescription
        The FMUs and connections (a scenario's vehicle, or an SSP's system).
    scenario : Scenario
        The master and record settings.
    out_dir : path or None
        Where ``signals.csv`` and ``metadata.json`` go (``None``: in memory only).
    progress : ProgressBar
    slaves, loop : str
        As :func:`railcosim.cosim.run`.
    keep : float, optional
        Seconds of the run's end kept in memory (default: everything).
    metadata : dict, optional
        More entries for ``metadata.json``.
    step_control : StepController, optional
        The controller to use (default: :func:`scenario_step_control` of the scenario, which controls no summary
        means: an SSP run reports none).

    Warns
    -----
    railcosim.cosim.StabilityWarning
        Before a fixed-step run whose step is unstable for its algorithm (the exact spectral
        radius, :func:`railcosim.cosim.stability_warning`; nothing where the system cannot be analysed).
    """
    if scenario.step_control == "fixed":  # say before the run when this step will diverge
        unstable = cosim.stability_warning(system, scenario.algorithm, scenario.extrapolation, scenario.step,
                                           options=scenario.options, energy_correction=scenario.energy_correction)
        if unstable:
            warnings.warn(unstable, cosim.StabilityWarning, stacklevel=2)
    return cosim.run(system, scenario.algorithm, extrapolation=scenario.extrapolation,
                     step_control=step_control or scenario_step_control(scenario), slaves=slaves,
                     record=recorded_signals(scenario, system), out_dir=out_dir, progress=progress,
                     algorithm_options=scenario.options, keep=keep, record_interval=scenario.record_interval,
                     energy_correction=scenario.energy_correction, loop=loop, metadata=metadata)


def recorded_signals(scenario: Scenario, system: cosim.SystemDescription) -> list[str] | None:
    """What a run of ``scenario`` records: ``record.signals``, else the default outputs (``None``: every output).

    The default (:func:`railcosim.fmus.vehicle.default_record`) leaves the body's accelerations out, so
    that the harmonic scenarios' ``signals.csv`` keep their columns; a random-track run adds them at
    the end, since its comfort figures are computed from them.
    """
    if scenario.record:
        return list(scenario.record)
    names = default_record(system)
    if names is not None and is_random_track(scenario.excitation):
        names += [acceleration_signal(point) for point in POINTS if acceleration_signal(point) not in names]
    return names


def run_scenario(scenario: Scenario, *, out_root: str | Path | None = DEFAULT_RESULTS,
                 fmu_dir: str | Path = DEFAULT_OUT, quiet: bool = True,
                 slaves: str = "fmu", loop: str = "auto") -> tuple[cosim.CosimResult, dict[str, Any]]:
    """Co-simulate a scenario; returns the result and its summary (also written to ``summary.json``).

    Parameters
    ----------
    scenario : Scenario
    out_root : path or None
        Results root (the run's folder below it); ``None`` keeps the results in memory only.
    fmu_dir : path
        Where the FMUs are built (when missing) and read.
    quiet : bool
        No progress bar.
    slaves : str
        ``"fmu"`` or ``"inprocess"`` (:func:`railcosim.cosim.run`).
    loop : str
        ``"auto"``, ``"python"`` or ``"compiled"``: the stepping loop (:mod:`railcosim.cosim.compiled`).

    The run folder is claimed for the run's life (:class:`~railcosim.harness.run_folder.RunFolder`):
    a re-run of a finished run is written beside it and takes its place only once it has finished.

    Raises
    ------
    ScenarioError
        ``record.signals`` or ``master.options.order`` name what the system does not have (before the run);
        :class:`~railcosim.harness.run_folder.FolderBusyError` if another process writes the same folder.
    railcosim.cosim.CosimError
        The run failed (what it computed is on disk).
    KeyboardInterrupt
        The run was interrupted (SIGINT, SIGTERM); what it computed is on disk, with status
        ``interrupted``, and there is no ``summary.json``.
    """
    system = scenario_system(scenario, fmu_dir)
    check_system(scenario, system)
    if out_root is None:
        return _run_scenario(scenario, system, None, None, quiet, slaves, loop)
    with claimed(run_folder(out_root, scenario)) as claim:
        result, summary = _run_scenario(scenario, system, claim.target, claim.folder, quiet, slaves, loop)
    result.out_dir = claim.folder
    return result, summary


def _run_scenario(scenario: Scenario, system: cosim.SystemDescription, run_dir: Path | None, final_dir: Path | None,
                  quiet: bool, slaves: str, loop: str) -> tuple[cosim.CosimResult, dict[str, Any]]:
    """:func:`run_scenario` writing into ``run_dir``, which becomes ``final_dir`` once it has finished."""
    # The summary reads the last excitation period: with the results on disk only that tail (and
    # a margin) stays in memory, so a long run's memory does not grow with its length.
    keep = None if run_dir is None or scenario.period is None else 1.01 * scenario.period + 4 * scenario.step
    if keep is not None and scenario.step_control != "fixed":
        # steps up to MAX_STEP_GROWTH x the step: the quadrature of the last period reads a few samples before it
        keep += (physics.response.QUADRATURE_DEGREE + 1) * MAX_STEP_GROWTH * scenario.step
    correction = correction_warning(scenario)  # the correction beyond the steps it was measured never worse at
    if correction:
        warnings.warn(f"{scenario.name}: {correction}", CorrectionWarning, stacklevel=3)
    control = scenario_step_control(scenario, system)
    result = cosimulate(system, scenario, out_dir=run_dir, progress=ProgressBar(scenario.name, enabled=not quiet),
                        slaves=slaves, loop=loop, keep=keep, step_control=control)
    try:
        response = fmus.response_of(result, scenario.vehicle, scenario.model)
    except KeyError as error:
        raise cosim.CosimError(f"the summary needs {error.args[0]} recorded; add it to record.signals (the "
                               f"summary reads {', '.join(fmus.vehicle.PHYSICS_SIGNALS)})") from None
    period_summary = response.period_summary(scenario.period)
    summary = scenario_row(scenario, period_summary, "cosim")
    if is_random_track(scenario.excitation):
        summary.update(_random_track_cosim(scenario, result, period_summary))
    summary.update(transient_report(scenario, scenario.model, period_summary.window))
    controlled = summary_control_report(scenario, control)
    if controlled is not None:  # which summary values the step control held to its tolerance
        summary["summary_control"] = controlled
    summary.update(run_id=scenario.run_id, algorithm=scenario.algorithm, extrapolation=scenario.extrapolation,
                   step=scenario.step, counters=result.counters.as_dict(),
                   out_dir=None if final_dir is None else str(final_dir))
    if run_dir is not None:
        _finish_run_folder(run_dir, summary)
    return result, summary


def _random_track_cosim(scenario: Scenario, result: cosim.CosimResult,
                        period_summary: physics.PeriodSummary) -> dict[str, Any]:
    """A random-track run's own keys: the realization, powers per unit and comfort over the last period."""
    row = _random_track_fields(scenario, scenario.model, period_summary)
    try:
        row.update(recorded_comfort(result.time, result.signals, scenario.period))
    except KeyError as error:
        raise cosim.CosimError(f"the random-track summary needs {error.args[0]} recorded; add it to record.signals "
                               f"({', '.join(acceleration_signal(point) for point in POINTS)})") from None
    # the exact steady state of the same realization beside it (sums over the components: a second or less)
    exact, _ = reference_row(scenario.vehicle, scenario.excitation.track, scenario.model,
                             scenario.harvesting_coefficients, _samples_per_period(scenario),
                             scenario.points)
    row["reference"] = {key: exact[key] for key in COMPARED_KEYS}
    return row


def _samples_per_period(scenario: Scenario) -> int:
    """How many recorded samples a period of a random-track run holds (its step, or its record interval)."""
    return round(scenario.period / (scenario.record_interval or scenario.step))


def _random_track_fields(scenario: Scenario, model: str, period_summary: physics.PeriodSummary) -> dict[str, Any]:
    """The realization's fields and the powers per unit over the summarised period."""
    row = realization_fields(scenario.excitation.track, model, scenario.harvesting_coefficients)
    row.update(P_load_units=period_summary.unit_means["P_load"].tolist(),
               P_coil_units=period_summary.unit_means["P_coil"].tolist(),
               P_in_units=period_summary.unit_means["P_track"].tolist(), period=scenario.period)
    return row


def _random_track_reference(scenario: Scenario, trajectory: physics.Trajectory,
                            period_summary: physics.PeriodSummary) -> dict[str, Any]:
    """A time-domain reference's random-track keys: as a run's, the accelerations from its equation of motion."""
    row = _random_track_fields(scenario, trajectory.model.model, period_summary)
    accelerations = physics.point_accelerations(trajectory.model, trajectory.outputs, trajectory.inputs,
                                                scenario.points)
    row.update(recorded_comfort(trajectory.time, {acceleration_signal(point): accelerations[point]
                                                  for point in POINTS}, scenario.period))
    return row


class TransientWarning(UserWarning):
    """A summary whose period still holds more than ``SETTLING_DECAY`` of the start transient (not a steady state)."""


def transient_report(scenario: Scenario, model: str, window: tuple[float, float]) -> dict[str, float | None]:
    """How much of the start transient a summary over ``window = (t0, t1)`` still holds.

    * ``transient_decay``: ``exp(-sigma_min t0)``, with ``sigma_min`` the slowest decay rate of the
      model (:func:`physics.assembly.slowest_decay_rate`, the charge integrators left out): how
      far the transient has fallen relative to its initial size.
    * ``transient_residue``: what is left of it in the summary values themselves, measured
      exactly (:func:`physics.settling.transient_residue`): the largest relative difference
      of the amplitudes and mean powers over the window from the steady state's, for the
      monolithic model started from rest. A small mean (the harvested power behind a
      capacitor, Case II's input power at ``Ce = 0``) can hold far more than the decay says.
      ``None`` when it does not apply (no single-harmonic excitation, or a run shorter than a period).

    Above :data:`~railcosim.physics.run_length.SETTLING_DECAY` (1e-7, what ``periods = "auto"``
    reaches) the summary is not the steady state, and a :class:`TransientWarning` says so on stderr.
    """
    from railcosim.physics.assembly import transient_decay
    from railcosim.physics.run_length import SETTLING_DECAY
    from railcosim.physics.settling import transient_residue

    window_start, window_end = window
    decay = transient_decay(physics.assemble(scenario.vehicle, model), window_start)
    residue: float | None = None
    period = scenario.period
    if period is not None and math.isclose(window_end - window_start, period, rel_tol=1e-6) \
            and not is_random_track(scenario.excitation):  # the residue search is for single harmonics
        residue = max(transient_residue(scenario.vehicle, scenario.excitation, model, window_start).values())
    level = decay if residue is None else residue
    if period is not None and level > SETTLING_DECAY:
        import warnings

        what = (f"holds {residue:.2g} of the steady summary values (relative)" if residue is not None
                else f"has decayed only to {decay:.2g} of its size")
        warnings.warn(f"{scenario.name}: the start transient {what} in the summarised period (from t = "
                      f"{window_start:g} s), above {SETTLING_DECAY:g}: the summary is not the steady state; run "
                      "longer (periods = 'auto')", TransientWarning, stacklevel=3)
    return {"transient_decay": decay, "transient_residue": residue}


#: Where a time-domain reference starts: on the exact periodic steady state, or at rest as a co-simulation does.
REFERENCE_STARTS = ("steady", "rest")


def steady_start(scenario: Scenario, model: str) -> np.ndarray | None:
    """The exact periodic steady state of ``model`` at the scenario's start, or ``None`` where it has none.

    A single-harmonic excitation (:func:`physics.solve_harmonic`) or a random track alone
    (:func:`physics.solve_random_track`, the sum of its components' states) has one; an accelerating
    train, a track from a file or a random track with an aerodynamic load do not.
    """
    if is_random_track(scenario.excitation):
        if scenario.excitation.aero is not None:
            return None
        track = scenario.excitation.track
        reference = physics.solve_random_track(scenario.vehicle, track.realization, track.speed, model,
                                               offsets=None if track.offsets is None else np.array(track.offsets))
        return reference.state_at(scenario.start)
    try:
        return physics.solve_harmonic(scenario.vehicle, scenario.excitation, model).state_at(scenario.start)
    except physics.ParameterError:  # no single frequency: nothing periodic to start on
        return None


def reference_summary(scenario: Scenario, kind: str, *, out_root: str | Path | None = DEFAULT_RESULTS,
                      forcing: str = "exact", start: str = "steady") -> dict[str, Any]:
    """Summary of the monolithic reference: ``"full"``, ``"reduced"`` (time domain) or ``"harmonic"``.

    ``forcing`` (time domain): ``"exact"``, ``"linear"`` or ``"held"`` (:func:`physics.simulate_exact`).
    ``start`` (time domain): ``"steady"`` (default) starts on the exact periodic steady state where
    the excitation has one (:func:`steady_start`), so that the summary holds no start transient and
    meets the harmonic solution to round-off; ``"rest"`` starts from rest, as a co-simulation does,
    and the summary then holds what is left of the transient (``transient_residue``). The summary
    says which (``start``: ``"steady"`` or ``"rest"``; also ``"rest"`` where no steady state exists, and
    with ``forcing`` ``"linear"`` or ``"held"``, whose own steady state is not the exact one).

    With ``out_root``, the folder ``<out_root>/<scenario>/<run-id>-reference-<label>/`` is claimed
    before the reference is computed, as a co-simulation's
    (:func:`~railcosim.harness.run_folder.claimed`: one writer, a finished reference replaced only
    by one that has finished) and gets ``summary.json`` and a ``metadata.json`` recording its size and
    sha256.
    """
    if start not in REFERENCE_STARTS:
        raise physics.ParameterError("start", start, f"must be one of {', '.join(REFERENCE_STARTS)}")
    if kind != "harmonic" and kind not in physics.MODELS:
        raise physics.ParameterError("model", kind, "must be 'full', 'reduced' or 'harmonic'")
    label = kind if kind == "harmonic" or forcing == "exact" else f"{kind}-{forcing}"  # own folder per forcing
    if kind in physics.MODELS and start == "rest":
        label += "-rest"  # its own folder: the default starts on the steady state
    if out_root is None:
        return {**_reference(scenario, kind, forcing, start), "run_id": run_id(scenario, label)}
    with claimed(run_folder(out_root, scenario, label)) as claim:
        summary = {**_reference(scenario, kind, forcing, start), "run_id": run_id(scenario, label)}
        claim.target.mkdir(parents=True, exist_ok=True)
        _write_summary(claim.target, summary)
        record_finished(claim.target, ["summary.json"], kind="reference", model=label, run_id=summary["run_id"])
    summary["out_dir"] = str(claim.folder)
    return summary


def _reference(scenario: Scenario, kind: str, forcing: str, start: str) -> dict[str, Any]:
    """:func:`reference_summary`'s summary, computed (without ``run_id`` and ``out_dir``)."""
    if kind == "harmonic" and is_random_track(scenario.excitation):
        summary, _ = reference_row(scenario.vehicle, scenario.excitation.track, scenario.model,
                                   scenario.harvesting_coefficients, _samples_per_period(scenario),
                                   scenario.points)
        summary = {"case": scenario.case, **summary, "source": "harmonic", "scenario": scenario.name,
                   "transient_decay": 0.0, "transient_residue": 0.0}
    elif kind == "harmonic":
        solution = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model)
        summary = scenario_row(scenario, solution.period_summary(), "harmonic")
        summary.update(transient_decay=0.0, transient_residue=0.0)  # the steady state itself
    else:  # a time-domain model
        # only the exact forcing has the exact steady state for its own: linear or held forcing started there
        # would carry a transient of their own error, which the summary could not measure, so they start at rest
        initial = steady_start(scenario, kind) if start == "steady" and forcing == "exact" else None
        trajectory = physics.simulate_exact(scenario.vehicle, scenario.excitation, kind, stop=scenario.stop,
                                            step=scenario.step, forcing=forcing, initial_state=initial)
        period_summary = trajectory.period_summary(scenario.period)
        summary = scenario_row(scenario, period_summary, trajectory.source, model=kind)
        if is_random_track(scenario.excitation):
            summary.update(_random_track_reference(scenario, trajectory, period_summary))
        if initial is None:
            summary.update(transient_report(scenario, kind, period_summary.window))
        else:  # started on the exact steady state with the exact forcing: no start transient
            summary.update(transient_decay=0.0, transient_residue=0.0)
        summary["start"] = "rest" if initial is None else "steady"
    return summary
