"""The compiled loop's driver: whether it applies to a run, and blocks of fixed steps taken in C.

It applies to fixed steps of Jacobi or Gauss-Seidel coupling without manipulators, where every
slave offers a binding (:meth:`~railcosim.cosim.slaves.protocol.Slave.compiled_binding`) and
every observer takes blocks of steps (:attr:`~railcosim.cosim.execution.Observer.takes_blocks`).
A block's steps are the Python loop's operations in the same order with the same arithmetic, so
the results are the same to the last bit; the observers are then told of the block at once, and
a step at which a signal passes an observer's bound, or a failure, is handled as the Python loop
handles it.
"""

from __future__ import annotations

import ctypes
import threading
import time
from typing import Any

import numpy as np

from ..errors import CompiledLoopError, CosimError, FmuError
from ..execution import Block, Execution, handles_blocks
from ..fmi.calls import track_loop
from ..master.explicit import GaussSeidel, Jacobi
from ..nonfinite import refused_non_finite
from ..slaves.binding import FmuBinding, InProcessBinding, LinearSteps
from ..stepcontrol import FixedStep
from .blas import check_gemv, numpy_blas, rows_product
from .build import compiled_library
from .structures import (DOUBLE_P, FMU_FAILED, FUNCTIONS, GUARD, INT64_P, NOT_FINITE, Binder, PlanC, SlaveC,
                         pointer)

__all__ = ["CompiledLoop", "LOOPS", "why_not_compiled", "BLOCK_STEPS", "BLOCK_SECONDS", "BLOCK_LONGEST",
           "BLOCK_STALLED", "FIRST_BLOCK_STEPS"]

#: The ``loop`` option of a run: the compiled loop where it applies ("auto"), always Python, or compiled
#: (refused with the reason where it does not apply).
LOOPS = ("auto", "python", "compiled")

#: The most steps per call into the compiled loop: enough that the Python around each block (a few
#: hundred microseconds) is a small share.
BLOCK_STEPS = 256
#: Wall-clock seconds a block should take at most, so that the progress display moves and the
#: observers hear of the steps within about this time however slow the slaves: each block takes as
#: many steps as the last one's time per step allows (the first :data:`FIRST_BLOCK_STEPS`). A signal
#: ends a block after the step in progress, whatever its size (the interrupt guard's ``stop_flag``).
BLOCK_SECONDS = 0.1
FIRST_BLOCK_STEPS = 32
#: Wall-clock seconds after which a block ends after the step in progress, whatever its size: the
#: slaves slowed down within it (its size came from faster steps before).
BLOCK_LONGEST = 2 * BLOCK_SECONDS
#: Wall-clock seconds after which a block still in the C loop is taken as stalled (a step that does not
#: return): the interrupt watchdog then records its steps so far (:meth:`CompiledLoop.record_progress`).
BLOCK_STALLED = 0.5

_clock = time.perf_counter


def why_not_compiled(execution: Execution, initialized: bool = True) -> str | None:
    """Why the compiled loop does not apply to a set-up run (``None``: it does).

    Before the run is initialised (``initialized`` false) what depends on the slaves' initialisation
    (the in-process slaves' physics) is not checked yet: it is when stepping starts.
    """
    algorithm = execution.algorithm
    if type(algorithm) not in (Jacobi, GaussSeidel):
        return f"{algorithm.name} coupling iterates within a step (the compiled loop takes jacobi and gauss-seidel)"
    if type(execution.control) is not FixedStep:
        return f"{execution.control.name} step control (the compiled loop takes fixed steps)"
    if execution.coupling.conversions:
        names = ", ".join(execution.slaves[i].name for i in sorted(execution.coupling.conversions))
        return f"connections into {names} convert units (the compiled loop passes values unchanged)"
    if execution.manipulators:
        names = ", ".join(type(m).__name__ for m in execution.manipulators)
        return f"a manipulator changes the exchanged values before every step ({names})"
    told = [type(o).__name__ for o in execution.observers if not handles_blocks(o)]
    if told:
        return f"observer(s) told of every step, not in blocks ({', '.join(told)})"
    for slave in execution.slaves:
        reason = slave.compiled_refusal(initialized)
        if reason:
            return reason
    if any(slave.compiled_products for slave in execution.slaves):
        blas = numpy_blas()
        if isinstance(blas, str):
            return blas
    library = compiled_library()
    if isinstance(library, str):
        return library
    return None


class CompiledLoop:
    """Blocks of fixed steps of one set-up, initialised run in C (see the module docstring).

    Parameters
    ----------
    execution : Execution
        After initialisation; :func:`why_not_compiled` must have returned ``None`` for it.
    """

    def __init__(self, execution: Execution) -> None:
        self.execution = execution
        if not isinstance(execution.control, FixedStep):
            raise CompiledLoopError(f"{execution.control.name} step control (the compiled loop takes fixed steps)")
        self.control: FixedStep = execution.control
        self.library = compiled_library()
        coupling = execution.coupling
        self.coupling = coupling
        binder = Binder(coupling, self._check_gemv)
        self._binder = binder  # keeps alive what the records point into
        slaves = execution.slaves
        self._slaves = (SlaveC * len(slaves))()
        self._fmus: dict[int, FmuBinding] = {}
        self._linear: list[tuple[int, Any]] = []  # (slave index, its stepper) of in-process slaves stepped by E z in C
        self._sources: list[tuple[int, Any, np.ndarray, Any]] = []  # (index, outputs_at, outputs per step, error)
        self._after_block: list[tuple[int, Any]] = []  # (index, after_block) of the in-process slaves
        self._checked: dict[int, np.ndarray] = {}  # the transition each linear slave's record points to
        self._energy_matrix: np.ndarray | None = None  # the energy monitor's weights, checked against numpy's dot
        algorithm = execution.algorithm
        plans = algorithm.interpolation_plans if isinstance(algorithm, GaussSeidel) else {}
        holding = True
        for i, slave in enumerate(slaves):
            record, binding = self._slaves[i], slave.compiled_binding()
            if isinstance(binding, FmuBinding):
                binder.fmu(record, i, binding, bool(slave.input_names))
                self._fmus[i] = binding
                holding = holding and binding.holds_gil
            elif isinstance(binding, InProcessBinding):
                record.held_level = 2
                steps = binding.steps
                block = binder.in_process(record, i, binding, slave.name, len(slave.output_names),
                                          bool(slave.input_names), BLOCK_STEPS)
                self._after_block.append((i, steps.after_block))
                if isinstance(steps, LinearSteps):
                    self._linear.append((i, steps.stepper))
                else:  # a source: its block of outputs is filled in Python before each block
                    self._sources.append((i, steps.outputs_at, block, binding.error))
            else:
                raise CompiledLoopError(f"instance {slave.name!r}: a binding the compiled loop does not know "
                                        f"({type(binding).__name__})")
            binder.plan(record, plans.get(i))
        plan = PlanC()
        if self._linear:
            plan.dgemv, plan.ddot, plan.blas_ilp64, _ = numpy_blas()
        plan.n_slaves, plan.slaves = len(slaves), self._slaves
        plan.gauss_seidel = int(isinstance(algorithm, GaussSeidel))
        sequence = np.array(getattr(algorithm, "sequence", range(len(slaves))), dtype=np.int64)
        plan.sequence = binder.array(sequence, INT64_P)
        plan.order, plan.n_signals = coupling.order, coupling.n_signals
        plan.n_y, plan.n_inputs = coupling.Y.size, coupling.inputs.size
        plan.Y, plan.inputs = binder.array(coupling.Y, DOUBLE_P), binder.array(coupling.inputs, DOUBLE_P)
        plan.coef, plan.offsets = binder.array(coupling.coef, DOUBLE_P), binder.array(coupling.offsets, DOUBLE_P)
        plan.history, plan.scale = binder.array(coupling.history, DOUBLE_P), binder.array(coupling.scale, DOUBLE_P)
        self._times3 = np.zeros(3)
        plan.history_times = binder.array(self._times3, DOUBLE_P)
        plan.source_index = binder.array(np.ascontiguousarray(coupling.source_index, dtype=np.int64), INT64_P)
        # a step at which a signal passes an observer's bound ends the block: it is told one by one
        plan.limit = float(min((getattr(o, "block_limit", np.inf) for o in execution.observers), default=np.inf))
        self.times = np.zeros(BLOCK_STEPS + 1)
        self.recording = np.zeros(BLOCK_STEPS, dtype=np.uint8)
        self.y_block = np.zeros((BLOCK_STEPS, max(coupling.Y.size, 1)))
        self.inputs_block = np.zeros((BLOCK_STEPS, max(coupling.inputs.size, 1)))
        plan.times = binder.array(self.times, DOUBLE_P)
        plan.recording = binder.array(self.recording, ctypes.POINTER(ctypes.c_uint8))
        plan.y_block, plan.inputs_block = binder.array(self.y_block, DOUBLE_P), binder.array(self.inputs_block,
                                                                                             DOUBLE_P)
        self.plan = plan
        self._completed = ctypes.c_int64(0)
        # an observer's stop flag (the interrupt guard's, set from its watchdog thread) ends a block early
        flag = next((o.stop_flag for o in execution.observers if getattr(o, "stop_flag", None) is not None), None)
        if flag is not None:
            plan.stop = ctypes.cast(ctypes.pointer(flag), INT64_P)
            binder.keep.append(flag)
        #: held while the observers are told of steps of a block: by the stepping thread after the block, by
        #: another (:meth:`record_progress`) while a block is in progress
        self.lock = threading.Lock()
        self._in_flight = False  # a block is in the C loop
        self._block_begin = 0.0
        self._told = 0  # steps of the block in flight the observers were told of (by record_progress)
        self._deferred: BaseException | None = None  # what an observer raised in record_progress
        self._block_steps = FIRST_BLOCK_STEPS
        #: a step passed an observer's block_limit and the run went on: the Python loop takes the rest
        self.limit_passed = False
        # The GIL stays held through a block (PyDLL) where every FMU takes it for each call anyway
        # (pythonfmu's) and the in-process slaves' products need none; with another compiled FMU it is
        # released (CDLL), as fmpy's calls release it: such an FMU may call back into Python (its
        # logger) from a thread of its own while its call waits for that thread.
        self._run = (self.library if holding else self.library.released).railcosim_run_block
        # what the crash report reads to name the FMU call running in a block (loop.c's railcosim_calling)
        try:
            calling = ctypes.addressof(ctypes.c_int64.in_dll(self.library, "railcosim_calling"))
        except ValueError:  # a loop without the record: the report then names no call within a block
            calling = None
        if calling is not None:
            track_loop(calling, [self._fmus[i].call_slot if i in self._fmus else 0 for i in range(len(slaves))])

    def _check_gemv(self, matrix: np.ndarray, name: str) -> None:
        check_gemv(self.library, matrix, name)

    def _rows_product(self, matrix: np.ndarray, vectors: np.ndarray, out: np.ndarray) -> bool:
        """``out[k] = matrix.dot(vectors[k])`` for every row by numpy's own BLAS function, once the matrix is
        checked against numpy's dot (the energy monitor's residuals of a block); False: not done."""
        if isinstance(numpy_blas(), str) or not (vectors.flags.c_contiguous and out.flags.c_contiguous):
            return False
        if self._energy_matrix is not matrix:
            try:
                self._check_gemv(matrix, "energy monitor")
            except CompiledLoopError:
                return False
            self._energy_matrix = matrix
        return rows_product(self.library, matrix, vectors, out)

    # ------------------------------------------------------------------ stepping
    def ready(self) -> bool:
        """Whether the next step can be compiled: the start-up steps (short history) are behind, and no
        observer's ``block_limit`` was passed without the run stopping (each block would then end after
        one step, slower than the Python loop: the rest of the run takes that)."""
        return not self.limit_passed and self.coupling.history_count > min(self.coupling.order, 2)

    def run_block(self, t: float) -> float:
        """Take the next block of fixed steps from ``t`` (at most :data:`BLOCK_STEPS`, about
        :data:`BLOCK_SECONDS` of wall-clock time); returns the time reached.

        Raises what the Python loop raises at the same step (:class:`~railcosim.cosim.errors.FmuError`,
        a guard's :class:`~railcosim.cosim.errors.CosimError`, an interrupt), after every step before
        it was told to the observers.
        """
        execution, coupling, plan = self.execution, self.coupling, self.plan
        points = self.control.next_points(self._block_steps)  # the ends of the next steps
        count = points.size
        times = self.times
        times[0] = t
        times[1:count + 1] = points
        count = self._in_process_block(count)
        self.recording[:count] = execution.rows_due(points[:count])  # (the recorder moves on after the block)
        # the coupling's Python-side state into the plan, and the slaves' counters
        self._times3[:] = coupling.history_times
        plan.history_count = coupling.history_count
        for i, binding in self._fmus.items():
            self._slaves[i].held_level = binding.held_level()
        for record in self._slaves:
            record.call_time, record.calls = 0.0, 0
        begin = _clock()
        plan.deadline = begin + BLOCK_LONGEST
        with self.lock:
            self._in_flight, self._block_begin, self._told = True, begin, 0
        try:
            outcome = self._run(ctypes.byref(plan), count, ctypes.byref(self._completed))
        finally:
            self.lock.acquire()  # released when the steps are told (record_progress may be telling some)
        try:
            self._in_flight = False
            return self._finish_block(outcome, begin)
        finally:
            self.lock.release()

    def _finish_block(self, outcome: int, begin: float) -> float:
        """:meth:`run_block` after the C loop returned ``outcome``, the lock held."""
        execution, coupling, plan, times = self.execution, self.coupling, self.plan, self.times
        done = int(self._completed.value)
        if done:  # the next block's size from this one's time per step
            per_step = (_clock() - begin) / done
            self._block_steps = int(min(BLOCK_STEPS, max(1.0, BLOCK_SECONDS / max(per_step, 1e-9))))
        coupling.history_times = self._times3.tolist()
        coupling.history_count = int(plan.history_count)
        coupling.rate_level = min(coupling.order, coupling.history_count - 1)
        for i, slave in enumerate(execution.slaves):
            record = self._slaves[i]
            slave.calls += int(record.calls)
            slave.call_time += float(record.call_time)
        for i, binding in self._fmus.items():
            binding.resume(int(self._slaves[i].held_level), float(times[done]))
        if done:  # the time lean_step leaves (t + h, not always the next point itself)
            for i, after_block in self._after_block:
                after_block(float(times[done - 1]) + (float(times[done]) - float(times[done - 1])))
        # the step at which a signal passed a bound is told one by one, as the Python loop tells it
        told = done - 1 if outcome == GUARD else done
        if told > self._told:
            self._tell_block(self._told, told)
        deferred, self._deferred = self._deferred, None
        if deferred is not None:  # raised by an observer told by record_progress: raised here, as in a block
            raise deferred
        if outcome == GUARD:
            self._tell_step(done)  # raises where the observer stops the run
            self.limit_passed = True
        if outcome in (FMU_FAILED, NOT_FINITE):
            execution.counters.macro_steps += 1  # the step that failed, counted as the Python loop counts it
            try:
                self._failed(outcome, done)  # raises
            except FmuError as error:  # given another instance's NaN? That one is to blame, as in the Python loop
                t_end = float(times[done]) + (float(times[done + 1]) - float(times[done]))
                blamed = refused_non_finite(coupling, error, t_end, execution.algorithm.stepping_order)
                if blamed is None:
                    raise
                raise blamed from None
        return float(times[done])

    def _failed(self, outcome: int, done: int) -> None:
        """Raise what the Python loop raises for the call that failed (FMU_FAILED) or the in-process step
        that would not be finite (NOT_FINITE) in step ``done`` of the block."""
        execution, plan, times = self.execution, self.plan, self.times
        if outcome == FMU_FAILED:
            function = FUNCTIONS[int(plan.failed_function)]
            at = float(times[done])
            if function == "fmi2GetReal":  # after its fmi2DoStep: the instance is at t + h, as do_step leaves it
                at += float(times[done + 1]) - float(times[done])
            self._fmus[int(plan.failed_slave)].fail(function, int(plan.failed_status), at)  # raises
        if outcome == NOT_FINITE:  # the slave's own step decides: it refuses as the Python loop's does
            slave = execution.slaves[int(plan.failed_slave)]
            h = float(times[done + 1]) - float(times[done])
            slave.do_step(float(times[done]), h)  # raises FmuError with the FMU's message
            raise CosimError(f"in-process instance {slave.name!r} reached a state beyond 1e154 in the step from "
                             f"t = {float(times[done]):.9g} s, which the compiled loop does not continue from; "
                             "run with loop = 'python'", time=float(times[done]), instance=slave.name)

    def _tell_block(self, start: int, stop: int) -> None:
        """Count steps ``start .. stop - 1`` of the block as accepted and tell every observer of them at once."""
        execution = self.execution
        counters = execution.counters
        steps = stop - start
        counters.compiled_steps += steps
        counters.steps += steps
        counters.macro_steps += steps
        self.control.skip(steps)
        block = Block(self.times[start:stop + 1], self.y_block[start:stop], self.inputs_block[start:stop],
                      self.recording[start:stop], self._rows_product)
        for observer in execution.observers:
            observer.block_taken(execution, block)

    def record_progress(self, older_than: float = 0.0, timeout: float = 1.0, keep_locked: bool = False) -> bool:
        """From another thread while a block is in the C loop: tell the observers of its steps stored so far.

        The stepping thread may be inside a step that does not return (a hung FMU): these steps'
        rows then reach the recorder anyway (the periodic flush, the exit after a second interrupt).
        What an observer raises is raised by the stepping thread when the block returns.

        Parameters
        ----------
        older_than : float
            Only a block that has been in the C loop at least this long (s).
        timeout : float
            Seconds to wait for the stepping thread to finish telling a block itself.
        keep_locked : bool
            Leave :attr:`lock` held (the process is about to end: no step is told after these).

        Returns
        -------
        bool
            Whether the lock was had within ``timeout``.
        """
        if not self.lock.acquire(timeout=timeout):
            return False
        try:
            if self._in_flight and _clock() - self._block_begin >= older_than:
                stored = int(self.plan.progress)
                if stored > self._told:
                    start, self._told = self._told, stored
                    try:
                        self._tell_block(start, stored)
                    except BaseException as error:  # (an interrupt the guard raises, a user's observer)
                        self._deferred = self._deferred or error
        finally:
            if not keep_locked:
                self.lock.release()
        return True

    def _tell_step(self, done: int) -> None:
        """Step ``done - 1`` of the block, the last taken, told one by one as the Python loop tells a step."""
        execution, counters = self.execution, self.execution.counters
        t, t_end = float(self.times[done - 1]), float(self.times[done])
        h = t_end - t
        counters.macro_steps += 1
        execution.notify_step_taken(t, h)
        counters.compiled_steps += 1
        counters.steps += 1
        self.control.skip(1)
        execution.notify_step_complete(t_end, h)

    def _in_process_block(self, count: int) -> int:
        """Prepare the in-process slaves for the next ``count`` steps; returns how many can be taken at once.

        A linear slave's transition is the one ``ExactStepper.transition`` gives for the first step,
        which it would give for every step within a relative 1e-9 of it; the block ends before a step
        that would get a new one. A source's outputs after each step are computed here, in Python,
        as ``lean_pull`` computes them (at the time ``lean_step`` leaves, ``t + h``).
        """
        times = self.times
        slaves = self.execution.slaves
        if self._linear:
            h = times[1:count + 1] - times[:count]
            for i, stepper in self._linear:
                transition = stepper.transition(float(h[0]))
                reused = stepper.reuses(h[1:count])
                if not reused.all():  # the first step that would get another matrix starts the next block
                    count = min(count, 1 + int(np.argmin(reused)))
                if self._checked.get(i) is not transition:
                    if i not in self._checked:  # numpy's way of multiplying depends on the shape only
                        self._check_gemv(transition, slaves[i].name)
                    if not transition.flags.c_contiguous:
                        raise CompiledLoopError(f"instance {slaves[i].name!r}: a transition that is not contiguous")
                    self._checked[i] = transition  # (keeps the matrix alive while the record points to it)
                    self._slaves[i].transition = pointer(transition, DOUBLE_P)
        for i, outputs_at, block, error_of in self._sources:
            slave = slaves[i]
            begin = _clock()
            for k in range(count):  # at the time lean_step leaves: t + h (not always the next point itself)
                t_end = float(times[k]) + (float(times[k + 1]) - float(times[k]))
                try:
                    block[k] = outputs_at(t_end)
                except Exception as error:  # the steps before it are taken first; then it fails as in Python
                    if k == 0:
                        raise error_of(error) from None  # as pull_coupled raises it
                    count = k
                    break
            slave.call_time += _clock() - begin
        return count
