"""The FMU slave: any FMI 2.0 or 3.0 co-simulation FMU through fmpy, with buffers shared with the master.

Per step one batched ``fmi2SetReal`` for the inputs and their rates (or ``fmi2SetReal`` and
``fmi2SetRealInputDerivatives`` for an FMU that interpolates its inputs), ``fmi2DoStep`` and one
``fmi2GetReal`` for the outputs, straight from and into the master's arrays. An FMI 3.0 FMU's instance
(:class:`~railcosim.cosim.fmi.Fmu3Instance`) takes the same calls and makes ``fmi3SetFloat64``,
``fmi3DoStep`` and ``fmi3GetFloat64`` of them.
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...rates import rate2_name, rate_name
from ..errors import FmuError
from ..fmi import FmuModel, open_instance
from ..fmi.calls import CALLS, CODES
from .binding import FmuBinding, OutputReader
from .protocol import Slave, has_rate_inputs, real_outputs

_clock = time.perf_counter  # one global lookup per timed call instead of two
# the FMI functions' codes in the record of running calls that the crash report reads (fmi.calls)
_SET_REAL, _GET_REAL, _DO_STEP = CODES["fmi2SetReal"], CODES["fmi2GetReal"], CODES["fmi2DoStep"]

__all__ = ["FmuSlave"]


class FmuSlave(Slave):
    """An FMU instance through fmpy, with preallocated buffers shared with the master.

    Parameters
    ----------
    name : str
        Instance name.
    model : FmuModel
        The FMU.
    parameters : dict
        Parameter values set before initialisation.
    input_names : tuple of str
        The coupled inputs.
    """

    def __init__(self, name: str, model: FmuModel, parameters: dict[str, Any], input_names: tuple[str, ...]) -> None:
        self.name = name
        self.model = model
        self.instance = open_instance(model, name)  # FMI 2.0 or 3.0, by the model description
        try:
            self.instance.set_parameters(dict(parameters))
        except BaseException:
            self.instance.free()  # no live instance left behind (it would keep the model's extracted folder)
            raise
        self.input_names = tuple(input_names)
        self.output_names = real_outputs(model)
        self.supports_rates = has_rate_inputs(model, self.input_names)
        # An FMU that interpolates its inputs itself (canInterpolateInputs, railcosim's native FMUs) takes the
        # rates and second derivatives through fmi2SetRealInputDerivatives instead of *_rate companions.
        self.input_derivatives = (not self.supports_rates and bool(self.input_names)
                                  and model.can_interpolate_inputs)
        if self.input_derivatives:
            self.supports_rates = True  # the master's input array carries [values, rates, rates2] for it
        self.calls = 0
        self.call_time = 0.0
        # The per-step calls (push_coupled, do_step, pull_coupled) go to the ctypes functions directly:
        # one Python frame less per call than through FmuInstance, which checks and raises the same way.
        self._raw_set, self._raw_get, self._raw_step, self._component = self.instance.raw_functions()
        self._slot = self.instance.call_slot

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        n = len(self.input_names)
        names = list(self.input_names)
        # The level of companions the FMU may hold non-zero (2: unknown, as after instantiation or a
        # restored state); a push below it sends up to it, which writes the master's zeros over them.
        self._held_level = 2
        self._bind_outputs(inputs, outputs)
        if self.input_derivatives:
            self._bind_derivatives(inputs)
            return
        if self.supports_rates:
            names += [rate_name(n) for n in self.input_names] + [rate2_name(n) for n in self.input_names]
        # fmi2SetReal reads from, and fmi2GetReal writes into, the master's arrays: no copies per step.
        # Three input batches over the same buffer, [values], [values, rates], [values, rates, rates2]:
        # push_coupled sends the shortest one that carries every companion that may have changed.
        self._in = self.instance.batch(names)
        self._in_levels = [self._in] * 3
        if inputs.size:
            self._in.values = (ctypes.c_double * inputs.size).from_buffer(inputs)
            if self.supports_rates:
                self._in_levels = []
                for width in (n, 2 * n):
                    batch = self.instance.batch(names[:width])
                    batch.values = (ctypes.c_double * width).from_buffer(inputs)
                    self._in_levels.append(batch)
                self._in_levels.append(self._in)

    def _bind_outputs(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """The output batch over the master's output array (every output read until ``select_outputs``)."""
        self._out = self.instance.batch(list(self.output_names))
        if outputs.size:
            self._out.values = (ctypes.c_double * outputs.size).from_buffer(outputs)
        self._inputs, self._outputs = inputs, outputs
        every = range(len(self.output_names))
        self.select_outputs(every, every)

    def _bind_derivatives(self, inputs: np.ndarray) -> None:
        """The input batches of an FMU taking input derivatives: values by fmi2SetReal, then one
        fmi2SetRealInputDerivatives per order, all straight from the master's input array."""
        n = len(self.input_names)
        self._in = self.instance.batch(list(self.input_names))
        self._derivatives = [self.instance.derivative_batch(list(self.input_names), order) for order in (1, 2)]
        if n:
            self._in.values = (ctypes.c_double * n).from_buffer(inputs)
            for order, batch in enumerate(self._derivatives, start=1):
                batch.values = (ctypes.c_double * n).from_buffer(inputs, order * n * inputs.itemsize)
        self._in_levels = None  # push_coupled sends the derivatives batch by batch

    def _push_derivatives(self, top: int) -> None:
        self.instance.set_batch(self._in)
        if top >= 1:
            self.instance.set_derivatives(self._derivatives[0])
        if top >= 2:
            self.instance.set_derivatives(self._derivatives[1])

    def _output_reader(self, positions: Sequence[int]) -> tuple[int, Any, Any, np.ndarray | None, Any]:
        """``(size, references, values, buffer, positions)`` of one fmi2GetReal reading ``positions``.

        Straight into the output array when they are consecutive (all of them, or a block such as a
        bogie's motions and force), else into the reader's own buffer, scattered into the output array
        after the call (``buffer`` and ``positions`` then not None).
        """
        positions = sorted(set(int(p) for p in positions))
        batch = self.instance.batch([self.output_names[p] for p in positions])
        if not positions:
            return 0, batch.references, batch.values, None, None
        if positions == list(range(positions[0], positions[-1] + 1)):
            offset = positions[0] * self._outputs.itemsize
            values = (ctypes.c_double * len(positions)).from_buffer(self._outputs, offset)
            return len(positions), batch.references, values, None, None
        buffer = np.zeros(len(positions))
        values = (ctypes.c_double * len(positions)).from_buffer(buffer)
        return len(positions), batch.references, values, buffer, np.array(positions, dtype=np.intp)

    def select_outputs(self, step: Sequence[int], record: Sequence[int]) -> None:
        self._readers = (self._output_reader(step), self._output_reader(set(step) | set(record)))

    def pull_coupled(self, recording: bool = False) -> None:
        size, references, values, buffer, positions = self._readers[recording]
        if size:
            if self.instance.dead:
                self.instance.check_alive("fmi2GetReal")  # a fatal instance is not called again
            slot = self._slot
            CALLS[slot] = _GET_REAL
            begin = _clock()
            status = self._raw_get(self._component, references, size, values)
            self.call_time += _clock() - begin
            CALLS[slot] = 0
            self.calls += 1
            if status > 1:
                self.instance.fail("fmi2GetReal", status)
            if positions is not None:
                self._outputs[positions] = buffer

    def push_coupled(self, level: int = 2) -> None:
        if not self._inputs.size:
            return
        held = self._held_level
        top = level if level >= held else held
        # What the FMU holds after this push: the companions up to ``level`` as sent, zeros above;
        # a step with non-zero second derivatives changes the rates it holds (level 2 stays 2).
        self._held_level = level
        if self._in_levels is None:
            self._timed(self._push_derivatives, top)
            return
        batch = self._in_levels[top]
        if self.instance.dead:
            self.instance.check_alive("fmi2SetReal")  # a fatal instance is not called again
        slot = self._slot
        CALLS[slot] = _SET_REAL
        begin = _clock()
        status = self._raw_set(self._component, batch.references, batch.size, batch.values)
        self.call_time += _clock() - begin
        CALLS[slot] = 0
        self.calls += 1
        if status > 1:
            self.instance.fail("fmi2SetReal", status)

    def initialize(self, start: float, stop: float) -> None:
        self.instance.initialize(start, stop)

    @property
    def provides_feedthrough(self) -> bool:
        return self.model.provides_directional_derivatives

    def feedthrough(self, outputs: Sequence[int]) -> np.ndarray:
        """``fmi2GetDirectionalDerivative`` of the outputs at ``outputs`` by every coupled input."""
        if not self.provides_feedthrough:
            return super().feedthrough(outputs)
        return self._timed(self.instance.feedthrough, [self.output_names[p] for p in outputs], self.input_names)

    def _timed(self, call, *args) -> Any:
        begin = time.perf_counter()
        try:
            return call(*args)
        finally:
            self.call_time += time.perf_counter() - begin
            self.calls += 1

    def push_inputs(self) -> None:
        if self._inputs.size:
            self._held_level = 2
            if self._in_levels is None:
                self._timed(self._push_derivatives, 2)
            else:
                self._timed(self.instance.set_batch, self._in)

    def pull_outputs(self) -> None:
        if self._outputs.size:
            self._timed(self.instance.get_batch, self._out)

    def do_step(self, t: float, h: float) -> None:
        instance = self.instance
        instance.time = t  # the time an error or a message of this call is reported at
        if instance.dead:
            instance.check_alive("fmi2DoStep")  # a fatal instance is not called again
        slot = self._slot
        CALLS[slot] = _DO_STEP
        begin = _clock()  # timed inline: the per-step path makes no extra call
        status = self._raw_step(self._component, t, h, 1)
        self.call_time += _clock() - begin
        CALLS[slot] = 0
        self.calls += 1
        if status > 1:
            instance.fail("fmi2DoStep", status)
        instance.time = t + h

    @property
    def can_save_state(self) -> bool:
        """The model description's ``canGetAndSetFMUstate`` (False when absent)."""
        return self.model.can_save_state

    def _refuse_state(self, function: str) -> None:
        # Not called into the binary: an FMU that does not declare the capability may crash or return garbage.
        raise FmuError(self.name, function, self.instance.time, "refused", [],
                       f"{self.model.path.name} (model {self.model.name!r}) cannot save and restore its state: its "
                       "modelDescription.xml does not declare canGetAndSetFMUstate=\"true\"; use coupling and step "
                       "control without rollback (jacobi or gauss-seidel, fixed steps)")

    def save_state(self) -> Any:
        """``fmi2GetFMUstate``; raises :class:`FmuError` (status ``"refused"``) if the FMU cannot save its state."""
        if not self.model.can_save_state:
            self._refuse_state("fmi2GetFMUstate")
        return self._timed(self.instance.get_state)

    def restore_state(self, state: Any, t: float) -> None:
        """``fmi2SetFMUstate``; raises :class:`FmuError` (status ``"refused"``) if the FMU cannot save its state."""
        if not self.model.can_save_state:
            self._refuse_state("fmi2SetFMUstate")
        self._held_level = 2  # the restored state's rates may be anything: send them with the next push
        self._timed(self.instance.set_state, state, t)

    def free_state(self, state: Any) -> None:
        self._timed(self.instance.free_state, state)

    def terminate(self) -> None:
        if not self.instance.dead:
            try:
                self.instance.terminate()
            finally:
                self.instance.free()

    # ------------------------------------------------------------------ the compiled loop's capability
    def compiled_refusal(self, initialized: bool = True) -> str | None:
        """``None`` unless the per-step calls are wrapped (by a test or a tool that counts or changes them):
        those wrappers must be called, so the run takes the Python loop."""
        if self.model.fmi_version == 3:
            return (f"instance {self.name!r}: {self.model.path.name} is an FMI 3.0 FMU; the compiled loop calls "
                    "FMI 2.0 functions only (fmi2SetReal, fmi2DoStep, fmi2GetReal), so FMI 3.0 FMUs run in the "
                    "Python loop")
        changed = [name for name, method in _PER_STEP.items()
                   if getattr(type(self), name) is not method or name in vars(self)]
        changed += [name for name in ("_raw_set", "_raw_get", "_raw_step")
                    if not isinstance(getattr(self, name), ctypes._CFuncPtr)]
        if changed:
            return f"instance {self.name!r}: its per-step calls are wrapped ({', '.join(changed)})"
        return None

    def compiled_binding(self) -> FmuBinding:
        """The raw FMI functions and the batches and readers the per-step calls use (after :meth:`bind`)."""
        if not self.input_names:
            inputs, set_derivatives, derivatives = (), None, ()
        elif self.input_derivatives:  # values, then derivatives (as _push_derivatives sends them)
            inputs, derivatives = (self._in,), tuple(self._derivatives)
            set_derivatives = self.instance.raw_derivatives()
        else:
            inputs, set_derivatives, derivatives = tuple(self._in_levels), None, ()
        readers = tuple(OutputReader(*reader) for reader in self._readers)
        return FmuBinding(self._component, self._raw_set, self._raw_get, self._raw_step, inputs, set_derivatives,
                          derivatives, readers, self.instance.holds_gil, self._current_held_level, self._resume,
                          self._fail_at, self._slot)

    def _current_held_level(self) -> int:
        return self._held_level

    def _resume(self, held_level: int, time: float) -> None:
        """Where the compiled loop left the FMU: the companions it may hold, and its time."""
        self._held_level = held_level
        self.instance.time = time

    def _fail_at(self, function: str, status: int, time: float) -> None:
        """Raise the error of ``function`` returning ``status`` at ``time`` (a call the compiled loop made)."""
        self.instance.time = time
        self.instance.fail(function, status)


#: FmuSlave's per-step methods, whose work the compiled loop does: replaced ones make a run take the Python loop.
_PER_STEP = {name: getattr(FmuSlave, name) for name in ("push_coupled", "do_step", "pull_coupled")}

