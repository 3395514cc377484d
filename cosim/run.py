"""Running a co-simulation: :func:`run`, and :class:`CoSimulation` behind it (the loop and its parts)."""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .compiled.loop import LOOPS, CompiledLoop, why_not_compiled
from .counters import Counters
from .coupling import Checkpoint, Coupling
from .ending import RunEnding
from .errors import CompiledLoopError, CosimError, FmuError
from .execution import Manipulator, Observer
from .master.base import MasterAlgorithm
from .master.registry import algorithm_by_name
from .observers.correction import EnergyCorrection
from .observers.energy import EnergyMonitor
from .observers.guard import DivergenceGuard
from .observers.interrupts import InterruptGuard
from .observers.progress import ProgressObserver
from .observers.recorder import Recorder
from .results import CosimResult, package_versions, run_status
from .slaves.factory import make_slave
from .slaves.protocol import Slave
from .stepcontrol import StepController, step_controller
from .system import Experiment, SystemDescription

__all__ = ["CoSimulation", "run"]


class CoSimulation:
    """One co-simulation run (see :func:`run` for the parameters).

    The loop is small because everything else is a part it calls:

    * the **algorithm** (:mod:`.master`) takes one macro step;
    * the **step controller** (:mod:`.stepcontrol`) proposes steps, attempts them through
      :meth:`CoSimulation.advance` and accepts or rejects them;
    * **manipulators** (the energy correction) adjust the exchanged values before every macro step;
    * **observers** (the divergence guard, the energy monitor, the recorder, the progress
      display, and any the user adds) watch: ``initialized``, ``step_taken``, ``step_complete``,
      ``rolled_back``, ``finished`` (:mod:`.observers`).

    Lifecycle (each step public, so a benchmark or a test can drive it): :meth:`CoSimulation.setup`
    (validate the system, create the slaves and the coupling), :meth:`~CoSimulation.initialize`
    (initialise the slaves and make inputs and outputs consistent at the start),
    :meth:`~CoSimulation.step_loop`, :meth:`~CoSimulation.finish`; :meth:`~CoSimulation.run` does all
    four and returns a :class:`CosimResult`. Whatever happens, what was computed before a failure
    is on disk and the metadata says how the run ended.

    It is the :class:`~railcosim.cosim.execution.Execution` its observers, manipulators, step
    controller and compiled loop are given.
    """

    def __init__(self, system: SystemDescription, algorithm: str | MasterAlgorithm = "jacobi", *,
                 extrapolation: int = 1, step_control: str | StepController | None = None, slaves: str = "fmu",
                 energy_correction: bool = False, record: list[str] | None = None,
                 out_dir: str | Path | None = None, progress: Callable[[float, float], None] | None = None,
                 divergence_limit: float = 1e12, algorithm_options: dict[str, Any] | None = None,
                 observers: Sequence[Observer] = (), keep: float | None = None,
                 record_interval: float | None = None, metadata: Mapping[str, Any] | None = None,
                 loop: str = "auto") -> None:
        self.system = system
        self.extra_metadata = dict(metadata or {})
        self.algorithm = algorithm if isinstance(algorithm, MasterAlgorithm) \
            else algorithm_by_name(algorithm, **(algorithm_options or {}))
        if extrapolation not in (0, 1, 2):
            raise ValueError(f"extrapolation = {extrapolation!r}: must be 0, 1 or 2")
        self.extrapolation = extrapolation
        self.control = step_controller(step_control)
        self.slave_kind = slaves
        self.energy_correction = energy_correction
        self.record_names = record
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.progress = progress
        self.divergence_limit = divergence_limit
        self.user_observers = list(observers)
        if keep is not None and not (isinstance(keep, (int, float)) and keep > 0):
            raise ValueError(f"keep = {keep!r}: must be a number of seconds > 0, or None to keep every row")
        self.keep = keep
        if record_interval is not None and (isinstance(record_interval, bool) or not isinstance(
                record_interval, (int, float)) or not (math.isfinite(record_interval) and record_interval > 0)):
            raise ValueError(f"record_interval = {record_interval!r}: must be a number of seconds > 0, or None to "
                             "record every step")
        self.record_interval = record_interval
        if loop not in LOOPS:
            raise ValueError(f"loop = {loop!r}: must be one of {', '.join(LOOPS)}")
        self.loop = loop
        self.loop_info: dict[str, Any] = {"requested": loop, "used": "python", "reason": ""}
        self.interrupts = InterruptGuard()
        self.counters = Counters()
        self.warnings: list[str] = []
        self.slaves: list[Slave] = []
        self.recorder: Recorder | None = None
        self.energy: EnergyMonitor | None = None
        self.observers: list[Observer] = []
        self.manipulators: list[Manipulator] = []
        self._checkpoint: Checkpoint | None = None
        self._started = False  # the recorder has opened the results: observers hear how the run ends
        #: the compiled loop while it steps (the interrupt watchdog records the steps of its block in progress)
        self.compiled: CompiledLoop | None = None
        #: how the run ends, told once: by :meth:`finish`, or by the interrupt watchdog's thread
        self.ending = RunEnding(self)
        self.wall_start: float | None = None
        self._on_step_taken: list[Callable[..., None]] = []
        self._on_step_complete: list[Callable[..., None]] = []

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        """Validate the system, create the slaves, the coupling and the observers; open the results."""
        validated = self.system.validate()
        self.models = validated.models  # set first: a setup that fails below still releases the extracted FMUs
        self.warnings = list(validated.warnings)
        names = [c.name for c in self.system.components]
        inputs_of: dict[str, list[str]] = {n: [] for n in names}
        for _, _, target, name in validated.connections:
            inputs_of[target].append(name)
        for component in self.system.components:
            try:
                self.slaves.append(make_slave(self.slave_kind, component.name, validated.models[component.name],
                                              dict(component.parameters), tuple(inputs_of[component.name])))
            except FmuError as error:
                raise CosimError(f"cannot create instance {component.name!r}: {error}", instance=component.name,
                                 function=error.function, messages=error.messages) from None
        for slave in self.slaves:
            if not slave.input_names:
                continue
            if slave.input_derivatives:
                self.counters.input_derivative_slaves += 1
            elif slave.supports_rates:
                self.counters.rate_companion_slaves += 1
            else:
                self.counters.held_input_slaves += 1
        connections = [(names.index(s), o, names.index(t), i) for s, o, t, i in validated.connections]
        self.coupling = Coupling(self.slaves, connections, self.extrapolation,
                                 [(c.factor, c.offset) for c in self.system.connections])
        self.coupling.counters = self.counters
        self.energy = EnergyMonitor(self.coupling, validated.bonds)
        recorded = self.record_names or list(self.coupling.output_names)
        unknown = [n for n in recorded if n not in self.coupling.output_names]
        if unknown:
            raise CosimError(f"cannot record {unknown}: not outputs of the system "
                             f"(outputs are instance.variable, e.g. {self.coupling.output_names[0]})")
        index = np.array([self.coupling.output_names.index(n) for n in recorded], dtype=np.intp)
        # the energy residual of every bond in each step is recorded after the signals
        self.recorder = Recorder(recorded + self.energy.column_names, self.out_dir, index=index,
                                 providers=[self.energy], keep=self.keep, interval=self.record_interval)
        self.coupling.set_recorded(index)  # read at recording points only; the connected outputs every step
        self.manipulators = [EnergyCorrection(self.energy)] if self.energy_correction else []
        self.manipulators += [o for o in self.user_observers if isinstance(o, Manipulator)]
        # Order matters: the guard stops a diverged run before the recorder writes the row, and
        # the energy monitor settles the step's residual before the recorder reads it.
        self.observers = [DivergenceGuard(self.divergence_limit), self.energy, self.recorder]
        if self.progress is not None:
            self.observers.append(ProgressObserver(self.progress))
        self.observers += self.user_observers
        self.observers.append(self.interrupts)  # last: a signal stops the run after the point is recorded
        self._check_state_support()
        self.algorithm.setup(self.coupling, self.counters)
        self._choose_loop()
        if self.out_dir is not None:  # a run killed here before leaves status "running": say so, then overwrite
            previous = run_status(self.out_dir)
            if previous["status"] == "running" and not previous["finished"]:
                self.warnings.append(f"the previous run in {self.out_dir}: {previous['message']}")
        self.recorder.start(self.metadata())
        self._started = True

    def _choose_loop(self) -> None:
        """The compiled loop where it applies and is wanted (:mod:`railcosim.cosim.compiled`), else Python."""
        if self.loop == "python":
            self.loop_info["reason"] = "loop = 'python' was asked for"
            return
        reason = why_not_compiled(self, initialized=False)
        if reason is None:
            self.loop_info.update(used="compiled", reason="")
            return
        if self.loop == "compiled":
            raise CosimError(f"loop = 'compiled' cannot be used for this run: {reason}; use loop = 'auto' (the Python "
                             "loop where the compiled one does not apply) or 'python'")
        self.loop_info["reason"] = reason

    def _check_state_support(self) -> None:
        """Refuse what needs rollbacks on FMUs that cannot save their state (``canGetAndSetFMUstate``)."""
        unable = [s.name for s in self.slaves if not getattr(s, "can_save_state", True)]
        if not unable:
            return
        names = ", ".join(repr(n) for n in unable)
        if self.algorithm.needs_rollback:
            raise CosimError(f"{self.algorithm.name} coupling repeats steps, but FMU instance(s) {names} cannot save "
                             "and restore their state (canGetAndSetFMUstate is not true): use jacobi or gauss-seidel")
        if self.control.may_reject:
            raise CosimError(f"{self.control.name} step control repeats steps, but FMU instance(s) {names} cannot "
                             "save and restore their state (canGetAndSetFMUstate is not true): use fixed steps")
        # the start-up iteration of the first steps needs rollbacks too: take plain steps instead
        self.algorithm.iterate_start_up = False
        self.warnings.append(f"FMU instance(s) {names} cannot save their state: the first {self.extrapolation} "
                             "step(s) are not iterated (the extrapolation starts with less history)")

    def metadata(self) -> dict[str, Any]:
        """What the run is: system, algorithm, step control, FMUs, bonds, versions (``metadata.json``)."""
        experiment = self.system.experiment
        return {
            "system": self.system.to_dict(),
            "algorithm": {"name": self.algorithm.name, **self.algorithm.settings(),
                          "extrapolation": self.extrapolation, "energy_correction": self.energy_correction},
            "step_control": self.control.settings(),
            "experiment": {"start": experiment.start, "stop": experiment.stop, "step": experiment.step},
            "slaves": self.slave_kind,
            "loop": dict(self.loop_info),
            "fmus": {name: {"path": str(model.path), "guid": model.guid, "model": model.name}
                     for name, model in self.models.items()},
            "bonds": self.energy.names,
            "warnings": self.warnings,
            "versions": package_versions(),
            **self.extra_metadata,
        }

    def final_metadata(self) -> dict[str, Any]:
        """What a finished run adds to the metadata: counters, energy residuals, warnings."""
        energy = self.energy
        return {"counters": self.counters.as_dict(), "loop": dict(self.loop_info),
                "energy_residual": {} if energy is None else
                {"per_bond": dict(zip(energy.names, energy.total.tolist(), strict=True)),
                 "absolute_per_bond": dict(zip(energy.names, energy.total_abs.tolist(), strict=True))},
                "warnings": self.warnings}

    def initialize(self) -> None:
        """Initialise the slaves and make coupled inputs consistent with the outputs at the start."""
        experiment = self.system.experiment
        for slave in self.slaves:
            slave.initialize(experiment.start, experiment.stop)
        # Consistent initialisation: feed outputs to inputs until the feedthrough paths settle.
        coupling = self.coupling
        n = coupling.n_signals
        previous = None
        for iteration in range(1, len(self.slaves) + 3):
            for slave in self.slaves:
                slave.pull_outputs()
            current = coupling.Y.copy()
            self.counters.init_iterations = iteration
            if previous is not None and np.all(np.abs(current - previous) <= 1e-14 * (1.0 + np.abs(current))):
                break
            previous = current
            coupling.coef[:n] = coupling.signals()
            coupling.coef[n:] = 0.0
            for i in range(len(self.slaves)):
                coupling.push(i)
        else:
            self.warnings.append("consistent initialisation did not settle: the feedthrough paths form a loop")
        coupling.record_history(experiment.start)
        self._notify("initialized")

    # ------------------------------------------------------------------ the view plug-ins are given
    @property
    def experiment(self) -> Experiment:
        """Start, stop and step of the run (s)."""
        return self.system.experiment

    @property
    def may_reject(self) -> bool:
        """Whether the step controller may reject steps."""
        return self.control.may_reject

    @property
    def time(self) -> float:
        """The last accepted communication point (s)."""
        return float(self.coupling.history_times[0])

    def recorded(self) -> tuple[list[str], np.ndarray]:
        """The recorded names and the rows in memory (``time`` first)."""
        return list(self.recorder.names), self.recorder.table()

    def rows_due(self, times: np.ndarray) -> np.ndarray:
        """Which of the accepted points ``times`` get a recorded row (the recorder's choice, not yet made)."""
        return self.recorder.rows_due(times)

    def notify_step_taken(self, t: float, h: float) -> None:
        """Tell the observers of a macro step the caller took itself (the compiled loop)."""
        for hook in self._on_step_taken:
            hook(self, t, h)

    def notify_step_complete(self, t: float, h: float) -> None:
        """Tell the observers of an accepted point the caller reached itself (the compiled loop)."""
        for hook in self._on_step_complete:
            hook(self, t, h)

    # ------------------------------------------------------------------ stepping
    def _notify(self, event: str, *args: Any) -> None:
        for observer in self.observers:
            getattr(observer, event)(self, *args)

    def _hooks(self, event: str) -> list[Callable[..., None]]:
        """The bound ``event`` methods of the observers that override it (the per-step events skip no-ops)."""
        return [getattr(o, event) for o in self.observers if getattr(type(o), event) is not getattr(Observer, event)]

    def advance(self, t: float, h: float) -> None:
        """One macro step of the algorithm from ``t`` by ``h``, with the manipulators before it."""
        for manipulator in self.manipulators:
            manipulator.step_commencing(self, t, h)
        self.coupling.recording = self.recorder.due(t + h)  # the recorded outputs are read only for a row
        self.algorithm.step(self.coupling, t, h)
        for hook in self._on_step_taken:
            hook(self, t, h)

    def rollback(self) -> None:
        """Return every slave and the coupling to the last accepted point (step controllers only)."""
        if self._checkpoint is None:
            raise CosimError("rollback without a checkpoint: only a step controller with may_reject can roll back")
        self._checkpoint.restore()
        self._notify("rolled_back", self._checkpoint.time)

    def _accept(self, t_end: float, h: float) -> None:
        self.coupling.record_history(t_end)
        self.counters.steps += 1
        for hook in self._on_step_complete:
            hook(self, t_end, h)

    def _python_loop_after_all(self, reason: str) -> None:
        """The compiled loop turned out not to apply: the Python loop goes on (or the run fails, if it was asked for)."""
        if self.loop == "compiled":
            raise CosimError(f"loop = 'compiled' cannot be used for this run: {reason}; use loop = 'auto' or 'python'")
        self.loop_info.update(used="python", reason=reason)

    def step_loop(self) -> None:
        """Step from the start to the stop time as the step controller says."""
        control, coupling = self.control, self.coupling
        self._on_step_taken, self._on_step_complete = self._hooks("step_taken"), self._hooks("step_complete")
        control.start(self)
        t = self.system.experiment.start
        compiled = None
        if self.loop_info["used"] == "compiled":
            # checked again: what set-up allowed may have changed since (a tool wrapped the slaves' calls)
            reason = why_not_compiled(self)
            if reason is None:
                try:
                    compiled = self.compiled = CompiledLoop(self)
                except CompiledLoopError as error:
                    reason = str(error)
            if reason is not None:
                self._python_loop_after_all(reason)
        while (proposal := control.propose(t)) is not None:
            if compiled is not None and compiled.ready():  # blocks of steps in C after the start-up steps
                try:
                    t = compiled.run_block(t)
                except CompiledLoopError as error:  # found before the block took a step: go on in Python
                    self._python_loop_after_all(str(error))
                    compiled = self.compiled = None
                else:
                    if compiled.limit_passed:
                        self.loop_info["reason"] = (f"at t = {t:.9g} s a signal passed an observer's block_limit "
                                                    "and the run went on: the Python loop took the rest")
                    continue
            h, t_end = proposal
            if not control.may_reject:  # no checkpoint: the step is accepted whatever it gives
                control.judge(t, h, control.attempt(self, t, h))
                self._accept(t_end, h)
                t = t_end
                continue
            with coupling.checkpoint(t, buffers=True) as self._checkpoint:
                if control.judge(t, h, control.attempt(self, t, h)):
                    self._accept(t_end, h)
                    t = t_end
                else:
                    self.rollback()
                    self.counters.rejected_steps += 1
            self._checkpoint = None

    @property
    def started(self) -> bool:
        """Whether the results are open (set up): the observers are told how the run ends."""
        return self._started

    def update_counters(self, wall_start: float | None = None) -> None:
        """The slaves' calls and times into the counters (and the wall time since ``wall_start``)."""
        counters = self.counters
        counters.fmu_calls = sum(s.calls for s in self.slaves)
        counters.time_in_fmus = sum(s.call_time for s in self.slaves)
        if wall_start is not None:
            counters.wall_time = _time.perf_counter() - wall_start
        counters.time_in_master = counters.wall_time - counters.time_in_fmus

    def finish(self, status: str, error: str | None = None, wall_start: float | None = None) -> None:
        """Count, terminate the slaves and tell every observer how the run ended."""
        self.update_counters(wall_start)
        for slave in self.slaves:
            try:
                slave.terminate()
            except Exception:  # a slave that failed may refuse to terminate; the run is over anyway
                pass
        for model in getattr(self, "models", {}).values():  # the extracted FMUs (kept while instances live)
            try:
                model.remove()
            except OSError:
                pass
        if self._started:
            self.ending.tell(status, error)

    def run(self) -> CosimResult:
        """Run the co-simulation; raises :class:`CosimError` (with the partial results on disk).

        BLAS runs on one thread meanwhile (:func:`single_threaded_blas`).
        """
        self.interrupts.flush, self.interrupts.save = self.ending.flush_in_background, self.ending.save_interrupted
        with self.interrupts, single_threaded_blas():
            return self._run()

    def _run(self) -> CosimResult:
        wall_start = self.wall_start = _time.perf_counter()
        status, error_text = "failed", None
        try:
            self.setup()
            self.initialize()
            self.interrupts.check(self.system.experiment.start)
            fmu_time_before = sum(s.call_time for s in self.slaves)
            loop_start = _time.perf_counter()
            try:
                self.step_loop()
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
        except KeyboardInterrupt as error:
            status, error_text = "interrupted", str(error) or "interrupted by the user"
            raise
        finally:
            self.finish(status, error_text, wall_start)
        table = self.recorder.table()
        signals = {name: table[:, k + 1].copy() for k, name in enumerate(self.recorder.names)}
        return CosimResult(table[:, 0].copy(), signals, self.counters, self.recorder.metadata,
                           dict(zip(self.energy.names, self.energy.total.tolist(), strict=True)), status,
                           self.out_dir, self.recorder.complete)


def single_threaded_blas() -> Any:
    """A context in which numpy's and scipy's BLAS (OpenBLAS) use one thread, restored after.

    The master's and the FMUs' matrices have a few to a few hundred elements: a second BLAS
    thread never speeds them up, and OpenBLAS's idle threads spin.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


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
    step_control : str or StepController
        ``"fixed"`` (default; ``experiment.step``), ``"richardson"`` or ``"energy"`` (see
        :data:`railcosim.cosim.stepcontrol.STEP_CONTROLLERS`), or a controller object such as
        :class:`~railcosim.cosim.stepcontrol.RichardsonControl`.
    slaves : str
        ``"fmu"`` (default) or ``"inprocess"``.
    energy_correction : bool
        NEPCE-style correction: every coupled input is offset by its integrated mismatch
        (:class:`~railcosim.cosim.EnergyCorrection`); refused with extrapolation 0.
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
    observers : sequence of Observer
        More observers (and manipulators), told after the built-in ones.
    record_interval : float, optional
        Seconds between recorded rows (the first accepted point at or after each multiple of it
        from the start, and the last point); default: every accepted point. The outputs that only
        the recording needs are read from the slaves only at those points.
    keep : float, optional
        Seconds of the run kept in memory (the rest is only in ``out_dir``; see
        :meth:`CosimResult.load`); default: everything. Bounds the memory of long runs.
    metadata : mapping, optional
        More top-level entries for ``metadata.json`` (and :attr:`CosimResult.metadata`), e.g.
        where the settings of an SSP run came from.
    loop : str
        The stepping loop: ``"auto"`` (default) takes the compiled one
        (:mod:`railcosim.cosim.compiled`: blocks of steps in C, the same results to the last bit)
        for fixed-step Jacobi and Gauss-Seidel on FMUs and railcosim's in-process slaves with the
        built-in observers, and the Python
        loop otherwise; ``"python"`` always the Python loop; ``"compiled"`` refuses a run it does
        not apply to, with the reason. ``metadata["loop"]`` says which ran and why.

    SIGINT and SIGTERM stop the run at the next communication point (in the main thread; the
    compiled loop's after its step in progress): what was computed is flushed, the metadata
    says ``"interrupted"`` and :class:`~railcosim.cosim.observers.Interrupted` (a
    ``KeyboardInterrupt``) is raised. A second SIGINT, or a SIGTERM, that the run does not
    answer within half a second (an FMU call that does not return) ends the process with
    status 130 once every row and the metadata are written
    (:class:`~railcosim.cosim.observers.InterruptGuard`).
    """
    return CoSimulation(system, algorithm, **options).run()
