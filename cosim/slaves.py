"""The slave protocol the master algorithms depend on, and its two implementations.

:class:`FmuSlave` drives any FMI 2.0 co-simulation FMU through fmpy (one batched
``fmi2SetReal`` for inputs and their rates, one ``fmi2GetReal`` for outputs, per step, into
buffers the master owns). :class:`InProcessSlave` runs an FMU's own slave class in this
interpreter without FMI, for FMUs whose package registered one (:func:`register_inprocess`;
railcosim's FMUs do), so a difference between the two is FMI-wrapping error and a difference
to the monolithic reference with either is coupling error.

Call-order contract (both implementations):

1. construction (instantiation, parameters set);
2. ``bind(inputs, outputs)``: the master hands over the array the slave reads its inputs
   from, laid out ``[values, rates, rates2]`` (``[values]`` without rate support), and the
   array it writes its outputs to;
3. ``initialize(start, stop)``;
4. per step: ``push_inputs()``, ``do_step(t, h)``, ``pull_outputs()``; ``save_state()`` /
   ``restore_state(s)`` / ``free_state(s)`` around steps that may be repeated, only on slaves
   whose ``can_save_state`` is true (an FMU slave without ``canGetAndSetFMUstate`` refuses them
   with :class:`~railcosim.cosim.fmi.FmuError` instead of calling the binary);
5. ``terminate()`` (an FMU slave's instance is then freed, also when terminating fails, so the
   run's owner can delete the extracted FMUs with :meth:`~railcosim.cosim.fmi.FmuModel.remove`).
"""

from __future__ import annotations

import ctypes
import time
from abc import ABC, abstractmethod
from typing import Any, Callable

import numpy as np

from ..rates import rate2_name, rate_name
from .fmi import FmuError, FmuInstance, FmuModel

__all__ = ["Slave", "FmuSlave", "InProcessSlave", "make_slave", "register_inprocess", "inprocess_class",
           "INPROCESS_ENTRY_POINTS"]


class Slave(ABC):
    """One co-simulation participant seen by the master.

    Attributes
    ----------
    name : str
    input_names : tuple of str
        The coupled inputs, in the order of the master's input arrays.
    output_names : tuple of str
        All Real outputs, in the order of the master's output array.
    supports_rates : bool
        Whether the slave takes ``*_rate`` and ``*_rate2`` inputs (else inputs are held).
    can_save_state : bool
        Whether :meth:`save_state` / :meth:`restore_state` work (rollbacks: iterative and Newton
        coupling, step controllers that reject steps).
    calls : int
        FMI (or slave-method) calls made.
    call_time : float
        Wall time spent inside those calls, s.
    """

    name: str
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    supports_rates: bool
    calls: int = 0
    call_time: float = 0.0

    @abstractmethod
    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """Use these arrays (views into the master's buffers) for inputs and outputs."""

    @property
    def input_width(self) -> int:
        """Length of the bound input array."""
        return len(self.input_names) * (3 if self.supports_rates else 1)

    @abstractmethod
    def initialize(self, start: float, stop: float) -> None:
        """Set up the experiment and leave initialisation mode."""

    @abstractmethod
    def push_inputs(self) -> None:
        """Send the bound input values (and rates) to the slave."""

    @abstractmethod
    def pull_outputs(self) -> None:
        """Read all outputs into the bound output array."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` by ``h``; raises :class:`~railcosim.cosim.fmi.FmuError` on failure."""

    @property
    def can_save_state(self) -> bool:
        """Whether the slave can save and restore its state (True unless an implementation says otherwise)."""
        return True

    @abstractmethod
    def save_state(self) -> Any:
        """An opaque copy of the slave's state."""

    @abstractmethod
    def restore_state(self, state: Any, t: float) -> None:
        """Return to a saved state (taken at time ``t``)."""

    def free_state(self, state: Any) -> None:
        """Release a saved state."""

    def terminate(self) -> None:
        """End the slave's life."""

    def nominal(self, output: str) -> float:
        """Nominal magnitude of an output (FMI ``nominal`` attribute, 1 when not declared)."""
        variable = self.model.variables.get(output)
        value = getattr(variable, "nominal", None)
        try:
            value = float(value) if value is not None else 1.0
        except (TypeError, ValueError):
            value = 1.0
        return value if value > 0 and np.isfinite(value) else 1.0

    @property
    def has_inputs(self) -> bool:
        """Whether any input is coupled (slaves without are sources: stepped once per step)."""
        return bool(self.input_names)


def _real_outputs(model: FmuModel) -> tuple[str, ...]:
    return tuple(v.name for v in model.model_description.modelVariables
                 if v.causality == "output" and v.type == "Real")


def _has_rates(model: FmuModel, inputs: tuple[str, ...]) -> bool:
    return all(rate_name(n) in model.variables and rate2_name(n) in model.variables for n in inputs)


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
        self.instance = FmuInstance(model, name)
        try:
            self.instance.set_parameters(dict(parameters))
        except BaseException:
            self.instance.free()  # no live instance left behind (it would keep the model's extracted folder)
            raise
        self.input_names = tuple(input_names)
        self.output_names = _real_outputs(model)
        self.supports_rates = _has_rates(model, self.input_names)
        self.calls = 0
        self.call_time = 0.0

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        names = list(self.input_names)
        if self.supports_rates:
            names += [rate_name(n) for n in self.input_names] + [rate2_name(n) for n in self.input_names]
        # fmi2SetReal reads from, and fmi2GetReal writes into, the master's arrays: no copies per step.
        self._in = self.instance.batch(names)
        if inputs.size:
            self._in.values = (ctypes.c_double * inputs.size).from_buffer(inputs)
        self._out = self.instance.batch(list(self.output_names))
        if outputs.size:
            self._out.values = (ctypes.c_double * outputs.size).from_buffer(outputs)
        self._inputs, self._outputs = inputs, outputs

    def initialize(self, start: float, stop: float) -> None:
        self.instance.initialize(start, stop)

    def _timed(self, call, *args) -> Any:
        begin = time.perf_counter()
        try:
            return call(*args)
        finally:
            self.call_time += time.perf_counter() - begin
            self.calls += 1

    def push_inputs(self) -> None:
        if self._inputs.size:
            self._timed(self.instance.set_batch, self._in)

    def pull_outputs(self) -> None:
        if self._outputs.size:
            self._timed(self.instance.get_batch, self._out)

    def do_step(self, t: float, h: float) -> None:
        self._timed(self.instance.do_step, t, h)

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
        self._timed(self.instance.set_state, state, t)

    def free_state(self, state: Any) -> None:
        self._timed(self.instance.free_state, state)

    def terminate(self) -> None:
        if not self.instance.dead:
            try:
                self.instance.terminate()
            finally:
                self.instance.free()


#: Entry-point group through which packages register in-process slave classes (see :func:`register_inprocess`).
INPROCESS_ENTRY_POINTS = "railcosim.inprocess"
_INPROCESS: dict[str, Callable[[FmuModel], type]] = {}
_entry_points_loaded = False


def register_inprocess(model_name: str, factory: Callable[[FmuModel], type]) -> None:
    """Register the in-process implementation of the FMUs whose ``modelName`` is ``model_name``.

    ``factory(model)`` returns, for an opened FMU, the class to instantiate as
    ``cls(instance_name=..., resources=None)``; it must offer what pythonfmu's binary calls
    (``vars``, ``set_real``, ``get_real``, ``setup_experiment``, ``enter_initialization_mode``,
    ``exit_initialization_mode``, ``do_step``, ``_get_fmu_state``, ``_set_fmu_state``,
    ``log_queue``). Packages register from a function named in the entry-point group
    :data:`INPROCESS_ENTRY_POINTS`, loaded the first time an in-process slave is asked for.
    """
    _INPROCESS[model_name] = factory


def inprocess_class(model: FmuModel) -> type:
    """The in-process slave class registered for an FMU's ``modelName``."""
    global _entry_points_loaded
    if model.name not in _INPROCESS and not _entry_points_loaded:
        _entry_points_loaded = True
        from importlib.metadata import entry_points
        for entry in entry_points(group=INPROCESS_ENTRY_POINTS):
            entry.load()()
    try:
        factory = _INPROCESS[model.name]
    except KeyError:
        known = ", ".join(sorted(_INPROCESS)) or "none"
        raise ValueError(f"{model.path.name} ({model.name}) has no in-process implementation (registered: {known}); "
                         "it can only run as an FMU slave") from None
    return factory(model)


class InProcessSlave(Slave):
    """A railcosim slave class run directly in this interpreter (no FMI, no ctypes).

    Uses the same methods the pythonfmu binary calls (``set_real``, ``get_real``,
    ``do_step``, ``_get_fmu_state``), so it differs from :class:`FmuSlave` only by the FMI layer.
    """

    supports_rates = True

    @property
    def can_save_state(self) -> bool:
        """Always True: the slave class's own ``_get_fmu_state``/``_set_fmu_state`` are called."""
        return True

    def __init__(self, name: str, model: FmuModel, parameters: dict[str, Any], input_names: tuple[str, ...]) -> None:
        self.name = name
        self.model = model
        self.slave = inprocess_class(model)(instance_name=name, resources=None)
        self._vr = {v.name: v.value_reference for v in self.slave.vars.values()}
        for key, value in parameters.items():
            variable = self.slave.vars[self._vr[key]]
            variable.setter(value)
        self.input_names = tuple(input_names)
        self.output_names = _real_outputs(model)
        self.calls = 0
        self.call_time = 0.0

    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        names = list(self.input_names) + [rate_name(n) for n in self.input_names] \
            + [rate2_name(n) for n in self.input_names]
        self._in_refs = [self._vr[n] for n in names]
        self._out_refs = [self._vr[n] for n in self.output_names]
        self._inputs, self._outputs = inputs, outputs

    def _timed(self, call, *args) -> Any:
        begin = time.perf_counter()
        try:
            return call(*args)
        except Exception as error:
            messages = [m.msg for m in self.slave.log_queue]
            raise FmuError(self.name, getattr(call, "__name__", "call"), args[0] if args else None, "error",
                           messages, str(error)) from None
        finally:
            self.call_time += time.perf_counter() - begin
            self.calls += 1

    def initialize(self, start: float, stop: float) -> None:
        self._timed(self.slave.setup_experiment, start, stop, None)
        self._timed(self.slave.enter_initialization_mode)
        self._timed(self.slave.exit_initialization_mode)

    def push_inputs(self) -> None:
        if self.input_names:
            self._timed(self.slave.set_real, self._in_refs, self._inputs.tolist())

    def pull_outputs(self) -> None:
        if self._out_refs:
            self._outputs[:] = self._timed(self.slave.get_real, self._out_refs)

    def do_step(self, t: float, h: float) -> None:
        if not self._timed(self.slave.do_step, t, h):
            messages = [m.msg for m in self.slave.log_queue]
            raise FmuError(self.name, "do_step", t, "discard", messages)

    def save_state(self) -> Any:
        return self._timed(self.slave._get_fmu_state)

    def restore_state(self, state: Any, t: float) -> None:
        self._timed(self.slave._set_fmu_state, state)


def make_slave(kind: str, name: str, model: FmuModel, parameters: dict[str, Any],
               input_names: tuple[str, ...]) -> Slave:
    """``kind`` ``"fmu"`` (any FMU through fmpy) or ``"inprocess"`` (railcosim FMUs only)."""
    if kind == "fmu":
        return FmuSlave(name, model, parameters, input_names)
    if kind == "inprocess":
        return InProcessSlave(name, model, parameters, input_names)
    raise ValueError(f"slave kind {kind!r}: must be 'fmu' or 'inprocess'")
