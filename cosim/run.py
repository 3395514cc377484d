"""Running a co-simulation: :func:`run` (and :class:`CoSimulation` behind it).

Validates the system, creates the slaves (FMUs through fmpy, or the same railcosim slave
classes in process), makes inputs and outputs consistent at the start, steps with the chosen
algorithm and step control, monitors the energy residual across the power bonds, records to
disk while it goes and returns a :class:`CosimResult`. Whatever happens, what was computed
before a failure is on disk and the metadata says how the run ended.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .fmi import FmuError
from .master import (Counters, CosimError, Coupling, EnergyControl, EnergyMonitor, FixedStep, MasterAlgorithm,
                     RichardsonControl, algorithm_by_name, ladder, pi_factor)
from .recording import Recorder, package_versions
from .slaves import Slave, make_slave
from .system import SystemDescription, split_reference

__all__ = ["CosimResult", "CoSimulation", "run"]


@dataclass
class CosimResult:
    """Signals, counters and metadata of a co-simulation run.

    Attributes
    ----------
    time : ndarray (K,)
    signals : dict of str -> ndarray (K,)
        Every recorded ``instance.variable``.
    counters : Counters
    metadata : dict
        What ``metadata.json`` holds.
    bond_residuals : dict of str -> float
        Integrated energy residual per power bond (J).
    status : str
        ``"completed"`` (only completed results are returned; failures raise).
    out_dir : Path or None
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    counters: Counters
    metadata: dict[str, Any]
    bond_residuals: dict[str, float] = field(default_factory=dict)
    status: str = "completed"
    out_dir: Path | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def _step_control(value: Any) -> Any:
    if value is None or value == "fixed":
        return FixedStep()
    if isinstance(value, (FixedStep, RichardsonControl, EnergyControl)):
        return value
    if value == "richardson":
        return RichardsonControl()
    if value == "energy":
        return EnergyControl()
    raise ValueError(f"step control {value!r}: must be 'fixed', 'richardson', 'energy' or a controller object")


class CoSimulation:
    """One co-simulation run (see :func:`run` for the parameters)."""

    def __init__(self, system: SystemDescription, algorithm: str | MasterAlgorithm = "jacobi", *,
                 extrapolation: int = 1, step_control: Any = None, slaves: str = "fmu",
                 energy_correction: bool = False, record: list[str] | None = None,
                 out_dir: str | Path | None = None, progress: Callable[[float, float], None] | None = None,
                 divergence_limit: float = 1e12, algorithm_options: dict[str, Any] | None = None) -> None:
        self.system = system
        self.algorithm = algorithm if isinstance(algorithm, MasterAlgorithm) \
            else algorithm_by_name(algorithm, **(algorithm_options or {}))
        self.extrapolation = extrapolation
        self.control = _step_control(step_control)
        self.slave_kind = slaves
        self.energy_correction = energy_correction
        self.record_names = record
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.progress = progress
        self.divergence_limit = divergence_limit
        self.counters = Counters()

    # ------------------------------------------------------------------ setup
    def _create(self) -> None:
        validated = self.system.validate()
        self.warnings = list(validated.warnings)
        names = [c.name for c in self.system.components]
        inputs_of: dict[str, list[str]] = {n: [] for n in names}
        for _, _, target, name in validated.connections:
            inputs_of[target].append(name)
        self.slaves: list[Slave] = []
        for component in self.system.components:
            try:
                self.slaves.append(make_slave(self.slave_kind, component.name, validated.models[component.name],
                                              dict(component.parameters), tuple(inputs_of[component.name])))
            except FmuError as error:
                raise CosimError(f"cannot create instance {component.name!r}: {error}", instance=component.name,
                                 function=error.function, messages=error.messages) from None
        connections = [(names.index(s), o, names.index(t), i) for s, o, t, i in validated.connections]
        self.coupling = Coupling(self.slaves, connections, self.extrapolation)
        self.models = validated.models
        bonds = []
        for bond in validated.bonds:
            e_src, e_out = split_reference(bond.effort.source)
            e_dst, _ = split_reference(bond.effort.target)
            f_src, f_out = split_reference(bond.flow.source)
            y = self.coupling.output_offsets
            effort_signal = self.coupling.signal_of_output[int(y[names.index(e_src)])
                                                           + self.slaves[names.index(e_src)].output_names.index(e_out)]
            flow_signal = self.coupling.signal_of_output[int(y[names.index(f_src)])
                                                         + self.slaves[names.index(f_src)].output_names.index(f_out)]
            bonds.append((effort_signal, names.index(e_dst), flow_signal, names.index(e_src),
                          f"{bond.effort.source}/{bond.flow.source}"))
        self.monitor = EnergyMonitor(self.coupling, bonds, correct=self.energy_correction)
        recorded = self.record_names or list(self.coupling.output_names)
        unknown = [n for n in recorded if n not in self.coupling.output_names]
        if unknown:
            raise CosimError(f"cannot record {unknown}: not outputs of the system "
                             f"(outputs are instance.variable, e.g. {self.coupling.output_names[0]})")
        self.record_index = np.array([self.coupling.output_names.index(n) for n in recorded], dtype=np.intp)
        # the energy residual of every bond in each step is recorded after the signals
        self.residual_names = [f"energy_residual[{name}]" for name in self.monitor.names]
        self.recorder = Recorder(recorded + self.residual_names, self.out_dir)

    def _metadata(self) -> dict[str, Any]:
        experiment = self.system.experiment
        return {
            "system": self.system.to_dict(),
            "algorithm": {"name": self.algorithm.name, **self.algorithm.settings(),
                          "extrapolation": self.extrapolation, "energy_correction": self.energy_correction},
            "step_control": self.control.settings(),
            "experiment": {"start": experiment.start, "stop": experiment.stop, "step": experiment.step},
            "slaves": self.slave_kind,
            "fmus": {name: {"path": str(model.path), "guid": model.guid, "model": model.name}
                     for name, model in self.models.items()},
            "bonds": self.monitor.names,
            "warnings": self.warnings,
            "versions": package_versions(),
        }

    def _initialize(self) -> None:
        experiment = self.system.experiment
        for slave in self.slaves:
            slave.initialize(experiment.start, experiment.stop)
        # Consistent initialisation: feed outputs to inputs until the feedthrough paths settle.
        n = self.coupling.n_signals
        previous = None
        for iteration in range(1, len(self.slaves) + 3):
            for slave in self.slaves:
                slave.pull_outputs()
            current = self.coupling.Y.copy()
            self.counters.init_iterations = iteration
            if previous is not None and np.all(np.abs(current - previous) <= 1e-14 * (1.0 + np.abs(current))):
                break
            previous = current
            self.coupling.coef[:n] = self.coupling.signals()
            self.coupling.coef[n:] = 0.0
            for i in range(len(self.slaves)):
                self.coupling.push(i)
        else:
            self.warnings.append("consistent initialisation did not settle: the feedthrough paths form a loop")
        self.coupling.record_history(experiment.start)

    # ------------------------------------------------------------------ stepping
    def _advance(self, t: float, h: float) -> None:
        """One macro step of the algorithm (iterated while the history is too short)."""
        self.monitor.begin_step()
        self.monitor.apply_correction(h)
        if self.coupling.history_count <= self.extrapolation and self.extrapolation > 0:
            self.algorithm.start_up_step(self.coupling, t, h)
        else:
            self.algorithm.step(self.coupling, t, h)
        self.monitor.end_step(h)

    def _check(self, t: float) -> None:
        y = self.coupling.Y
        if np.max(np.abs(y)) <= self.divergence_limit:  # False for NaN too: one reduction per step
            return
        bad = ~np.isfinite(y) | (np.abs(y) > self.divergence_limit)
        if bad.any():
            index = int(np.flatnonzero(bad)[0])
            raise CosimError(f"signal {self.coupling.output_names[index]} = {float(y[index])!r} at t = {t:.9g} s: the "
                             f"coupled system diverges (limit {self.divergence_limit:g}); try a smaller step, or "
                             "iterative or newton coupling", time=t)

    def _save_all(self) -> tuple:
        return ([slave.save_state() for slave in self.slaves], self.coupling.snapshot(), self.monitor.snapshot())

    def _restore_all(self, saved: tuple, t: float) -> None:
        states, coupling, monitor = saved
        for slave, state in zip(self.slaves, states, strict=True):
            slave.restore_state(state, t)
        self.coupling.restore(coupling)
        self.monitor.restore(monitor)
        self.counters.rollbacks += 1

    def _free_all(self, saved: tuple) -> None:
        for slave, state in zip(self.slaves, saved[0], strict=True):
            slave.free_state(state)

    def _accept(self, t: float) -> None:
        self._check(t)
        self.coupling.record_history(t)
        self.counters.steps += 1
        step_residual = self.monitor.total - self._total_before
        self._total_before = self.monitor.total.copy()
        self.recorder.record(t, self.coupling.Y, self.record_index, step_residual)
        if self.progress is not None:
            self.progress(t, self.system.experiment.stop)

    def _run_fixed(self) -> None:
        experiment = self.system.experiment
        h = experiment.step
        n_steps = max(1, math.ceil((experiment.stop - experiment.start) / h - 1e-9))
        for k in range(n_steps):
            t = experiment.start + k * h
            t_next = min(experiment.start + (k + 1) * h, experiment.stop)
            self._advance(t, t_next - t)
            self._accept(t_next)

    def _run_adaptive(self) -> None:
        experiment, control = self.system.experiment, self.control
        h_max = control.h_max or experiment.step * 16
        h = ladder(experiment.step, h_max)
        t = experiment.start
        previous_error = 1.0
        order = self.extrapolation + 1
        while t < experiment.stop - 1e-12 * max(1.0, abs(experiment.stop)):
            h_step = min(h, experiment.stop - t)
            saved = self._save_all()
            try:
                if isinstance(control, RichardsonControl):
                    self._advance(t, h_step)
                    big = self.coupling.signals()
                    self._restore_all(saved, t)
                    self._advance(t, h_step / 2)
                    self.coupling.record_history(t + h_step / 2)
                    self._advance(t + h_step / 2, h_step / 2)
                    small = self.coupling.signals()
                    error = self.coupling.normalized_change(small, big, control.rtol, control.atol) / (2**order - 1)
                    accept = error <= 1.0
                else:
                    self._advance(t, h_step)
                    residual = np.abs(self.monitor.last)
                    scale = control.atol + control.rtol * np.abs(self.monitor.exchanged - self._exchanged_before)
                    error = float(np.max(residual / scale)) if residual.size else 0.0
                    accept = error <= control.reject
                if accept:
                    self._accept(t + h_step)
                    self._exchanged_before = self.monitor.exchanged.copy()
                    t += h_step
                    h = ladder(h_step * pi_factor(error, previous_error, order, control.safety), h_max)
                    previous_error = error
                else:
                    self._restore_all(saved, t)
                    self.counters.rejected_steps += 1
                    h = ladder(h_step * max(0.2, pi_factor(error, previous_error, order, control.safety)), h_max)
                    if h < control.h_min:
                        raise CosimError(f"step size control: the step fell below h_min = {control.h_min:g} s at "
                                         f"t = {t:.9g} s (error {error:.3g}); loosen the tolerance", time=t)
            finally:
                self._free_all(saved)

    def run(self) -> CosimResult:
        """Run the co-simulation; raises :class:`CosimError` (with the partial results on disk)."""
        wall_start = _time.perf_counter()
        self._start_time = self.system.experiment.start
        self._exchanged_before = None
        self.recorder = None
        status, error_text = "failed", None
        try:
            self._create()
            self.algorithm.setup(self.coupling, self.counters)
            self.recorder.start(self._metadata())
            self._initialize()
            self._exchanged_before = self.monitor.exchanged.copy()
            self._total_before = self.monitor.total.copy()
            self.recorder.record(self.system.experiment.start, self.coupling.Y, self.record_index,
                                 np.zeros(len(self.monitor.names)))
            fmu_time_before = sum(s.call_time for s in self.slaves)
            loop_start = _time.perf_counter()
            try:
                if isinstance(self.control, FixedStep):
                    self._run_fixed()
                else:
                    self._run_adaptive()
            finally:
                self.counters.stepping_time = _time.perf_counter() - loop_start
                self.counters.time_in_fmus_stepping = sum(s.call_time for s in self.slaves) - fmu_time_before
            status = "completed"
        except FmuError as error:
            error_text = str(error)
            raise CosimError(f"the co-simulation stopped: {error}", time=error.time, instance=error.instance,
                             function=error.function, messages=error.messages) from None
        except CosimError as error:
            error_text = str(error)
            raise
        except KeyboardInterrupt:
            status, error_text = "interrupted", "interrupted by the user"
            raise
        finally:
            self._finish(status, error_text, wall_start)
        table = self.recorder.table()
        signals = {name: table[:, k + 1].copy() for k, name in enumerate(self.recorder.names)}
        return CosimResult(table[:, 0].copy(), signals, self.counters, self.recorder.metadata,
                           dict(zip(self.monitor.names, self.monitor.total.tolist(), strict=True)), status,
                           self.out_dir)

    def _finish(self, status: str, error_text: str | None, wall_start: float) -> None:
        counters = self.counters
        slaves = getattr(self, "slaves", [])
        counters.fmu_calls = sum(s.calls for s in slaves)
        counters.time_in_fmus = sum(s.call_time for s in slaves)
        counters.wall_time = _time.perf_counter() - wall_start
        counters.time_in_master = counters.wall_time - counters.time_in_fmus
        for slave in slaves:
            try:
                slave.terminate()
            except Exception:  # a slave that failed may refuse to terminate; the run is over anyway
                pass
        if self.recorder is not None:
            monitor = getattr(self, "monitor", None)
            table = self.recorder.table()
            self.recorder.finish(status, error=error_text, counters=counters.as_dict(),
                                 end_time=float(table[-1, 0]) if len(table) else None,
                                 energy_residual={} if monitor is None else
                                 {"per_bond": dict(zip(monitor.names, monitor.total.tolist(), strict=True)),
                                  "absolute_per_bond": dict(zip(monitor.names, monitor.total_abs.tolist(),
                                                                strict=True))},
                                 warnings=getattr(self, "warnings", []))


def run(system: SystemDescription, algorithm: str | MasterAlgorithm = "jacobi", **options: Any) -> CosimResult:
    """Run a co-simulation.

    Parameters
    ----------
    system : SystemDescription
    algorithm : str or MasterAlgorithm
        ``"jacobi"``, ``"gauss-seidel"``, ``"iterative"`` or ``"newton"`` (see
        :data:`railcosim.cosim.master.ALGORITHMS`), or an instance.
    extrapolation : int
        Order 0, 1 or 2 of the coupled inputs' polynomials (default 1).
    step_control : str or controller
        ``"fixed"`` (default; ``experiment.step``), ``"richardson"`` or ``"energy"``, or a
        :class:`~railcosim.cosim.master.RichardsonControl` / :class:`~railcosim.cosim.master.EnergyControl`.
    slaves : str
        ``"fmu"`` (default) or ``"inprocess"``.
    energy_correction : bool
        NEPCE-style correction of the effort inputs by the last step's energy residual.
    record : list of str, optional
        Outputs to record (default: all).
    out_dir : path, optional
        Where ``signals.csv`` and ``metadata.json`` go (streamed while running).
    progress : callable(t, stop), optional
        Called after every accepted step.
    divergence_limit : float
        A signal beyond this magnitude stops the run as diverged.
    algorithm_options : dict
        Passed to the algorithm (``rtol``, ``atol``, ``max_iterations``, ``order``, ``base``, ...).
    """
    return CoSimulation(system, algorithm, **options).run()
