"""One instance of an FMI 3.0 co-simulation FMU, driven through fmpy behind :class:`FmuInstance`'s interface.

The master addresses every FMU by scalars (:mod:`.arrays` flattens FMI 3.0 arrays into ``name[i]``
elements), so :class:`Fmu3Instance` gives each scalar its own reference (its position among the
model's scalars) and translates: a batch of elements becomes one ``fmi3SetFloat64`` /
``fmi3GetFloat64`` of the arrays holding them, whole (FMI 3.0 sets and gets an array only whole;
the elements a batch does not name keep the values last set, at first their start values). Its
``raw_functions`` take FMI 2.0's arguments (``fmi2SetReal(component, references, size, values)``,
``fmi2DoStep(component, t, h, flag)``), so :class:`~railcosim.cosim.slaves.FmuSlave` steps both
versions alike; they are Python functions, which the compiled loop does not call (it refuses FMI 3.0
instances, saying so). Errors name the FMI 3.0 functions.
"""

from __future__ import annotations

import ctypes
from ctypes import byref
from typing import Any, Sequence

import numpy as np

from ..errors import FmuError
from .calls import CALLS, CODES
from .instance import FmuInstance, RealBatch

__all__ = ["Fmu3Instance", "fmi3_name", "open_instance"]

# the record of running calls (.calls) names the FMI 3.0 function; the slave's per-step code for the FMI 2.0
# name is overwritten inside the call
_INSTANTIATE, _SET, _GET, _STEP = (CODES[f] for f in ("fmi3InstantiateCoSimulation", "fmi3SetFloat64",
                                                        "fmi3GetFloat64", "fmi3DoStep"))
#: The FMI 3.0 function of each FMI 2.0 function that the slave and the master name.
_FMI3_NAMES = {"fmi2Instantiate": "fmi3InstantiateCoSimulation", "fmi2SetReal": "fmi3SetFloat64",
               "fmi2GetReal": "fmi3GetFloat64", "fmi2DoStep": "fmi3DoStep", "fmi2GetFMUstate": "fmi3GetFMUState",
               "fmi2SetFMUstate": "fmi3SetFMUState", "fmi2FreeFMUstate": "fmi3FreeFMUState",
               "fmi2SerializeFMUstate": "fmi3SerializeFMUState", "fmi2DeSerializeFMUstate": "fmi3DeserializeFMUState",
               "fmi2SetupExperiment": "fmi3EnterInitializationMode", "fmi2Terminate": "fmi3Terminate",
               "fmi2FreeInstance": "fmi3FreeInstance", "fmi2GetDirectionalDerivative": "fmi3GetDirectionalDerivative"}


def fmi3_name(function: str) -> str:
    """The FMI 3.0 name of ``function`` (an FMI 2.0 name such as ``fmi2DoStep``; others unchanged)."""
    return _FMI3_NAMES.get(function, function.replace("fmi2", "fmi3", 1) if function.startswith("fmi2") else function)


class _Transfer:
    """One batch of element references as whole-array FMI 3.0 transfers (made once per batch)."""

    def __init__(self, scalars: list[Any], indices: Sequence[int]) -> None:
        arrays: list[Any] = []  # the array (or scalar) variables holding the elements, in first-seen order
        for index in indices:
            first = scalars[index - scalars[index].offset]
            if first not in arrays:
                arrays.append(first)
        starts = {id(first): 0 for first in arrays}
        position = 0
        for first in arrays:
            starts[id(first)] = position
            position += first.size
        self.total = position
        self.references = (ctypes.c_uint * len(arrays))(*(first.variable.valueReference for first in arrays))
        self.n_arrays = len(arrays)
        self.full = (ctypes.c_double * max(position, 1))()
        self.full_view = np.ctypeslib.as_array(self.full)[:position]
        # every value of the arrays as a scalar index, and where each element of the batch lies among them
        self.all_indices = np.array([first.index + k for first in arrays for k in range(first.size)], dtype=np.intp)
        self.elements = np.array(list(indices), dtype=np.intp)
        self.positions = np.array([starts[id(scalars[i - scalars[i].offset])] + scalars[i].offset for i in indices],
                                  dtype=np.intp)
        # the batch is its arrays' values in order: transferred straight from and into the batch's buffer
        self.whole = len(indices) == position and bool(np.array_equal(self.positions, np.arange(position)))
        self._values: Any = None
        self._view: np.ndarray | None = None

    def view(self, values: Any, size: int) -> np.ndarray:
        if values is not self._values:
            self._values, self._view = values, np.ctypeslib.as_array(values, shape=(size,))
        return self._view  # type: ignore[return-value]


class Fmu3Instance(FmuInstance):
    """One instance of an FMI 3.0 co-simulation FMU, with :class:`FmuInstance`'s methods.

    Parameters and errors as :class:`FmuInstance`; function names in errors are FMI 3.0's.
    Every scalar of the model (``model.variables``, arrays flattened) is addressed by its position
    there; Real batches take ``Float64`` variables only.
    """

    holds_gil = False
    INSTANTIATE, FREE_INSTANCE = "fmi3InstantiateCoSimulation", "fmi3FreeInstance"

    def _instantiate(self, unzip_dir: str, logging: bool) -> None:
        from fmpy.fmi3 import FMU3Slave

        name, md = self.name, self.model.model_description
        self._scalars = list(self.model.variables.values())
        # the values last set per scalar (the elements a batch leaves out are sent as these)
        self._held = np.array([_float_start(v) for v in self._scalars])
        self._transfers: dict[int, tuple[Any, _Transfer]] = {}
        try:
            CALLS[self.call_slot] = _INSTANTIATE
            self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzip_dir,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as error:
            self.dead = True
            raise FmuError(name, "fmi3InstantiateCoSimulation", None, "refused", [],
                           f"{self.model.path.name}: the binary does not load: {error}") from None
        finally:
            CALLS[self.call_slot] = 0

        def log_message(_environment, status, category, message):
            status_name = ("ok", "warning", "discard", "error", "fatal")[status] if 0 <= status < 5 else str(status)
            text = message.decode("utf-8", "replace") if message else ""
            self.messages.append(f"[{status_name}] {text}" if status else text)

        try:
            self._call("fmi3InstantiateCoSimulation",
                       lambda: self._fmu.instantiate(loggingOn=logging, logMessage=log_message))
        except FmuError as error:
            raise FmuError(name, "fmi3InstantiateCoSimulation", None, error.status, self.messages,
                           f"{self.model.path.name} (model {md.modelName!r}, instantiationToken {md.guid}) refused "
                           "to instantiate") from None
        self.calls += 1
        # fmpy's public ``dll`` (a ctypes CDLL) caches each function object: these are the ones fmpy declared
        # argtypes and restype on (as FmuInstance takes the FMI 2.0 ones)
        self._set3, self._get3, self._step3 = (getattr(self._fmu.dll, f) for f in ("fmi3SetFloat64", "fmi3GetFloat64",
                                                                                   "fmi3DoStep"))
        if self._step3.argtypes is None:
            raise FmuError(name, "fmi3InstantiateCoSimulation", None, "error", [], "fmpy did not declare the FMI "
                           "function signatures on its DLL; this fmpy version is not supported")
        self._step_flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        self._step_refs = [byref(flag) for flag in self._step_flags]
        self._raw_set, self._raw_get, self._raw_step = self._set_elements, self._get_elements, self._do_step3
        self._raw_derivatives = None
        if logging:
            self._call("fmi3SetDebugLogging", lambda: self._fmu.setDebugLogging(True, []))
            self.calls += 1

    # ------------------------------------------------------------------ FMI 2.0-shaped per-step functions
    def _transfer(self, references: Any) -> _Transfer:
        entry = self._transfers.get(id(references))
        if entry is None or entry[0] is not references:
            entry = self._transfers[id(references)] = (references, _Transfer(self._scalars, list(references)))
        return entry[1]

    def _set_elements(self, _component: Any, references: Any, size: int, values: Any) -> int:
        """``fmi2SetReal``'s arguments: one ``fmi3SetFloat64`` of the arrays holding the elements."""
        CALLS[self.call_slot] = _SET
        transfer = self._transfer(references)
        held = self._held
        held[transfer.elements] = transfer.view(values, size)
        if transfer.whole:
            return self._set3(self._fmu.component, transfer.references, transfer.n_arrays, values, size)
        transfer.full_view[:] = held[transfer.all_indices]
        return self._set3(self._fmu.component, transfer.references, transfer.n_arrays, transfer.full, transfer.total)

    def _get_elements(self, _component: Any, references: Any, size: int, values: Any) -> int:
        """``fmi2GetReal``'s arguments: one ``fmi3GetFloat64`` of the arrays holding the elements."""
        CALLS[self.call_slot] = _GET
        transfer = self._transfer(references)
        if transfer.whole:
            return self._get3(self._fmu.component, transfer.references, transfer.n_arrays, values, size)
        status = self._get3(self._fmu.component, transfer.references, transfer.n_arrays, transfer.full,
                            transfer.total)
        if status <= 1:
            transfer.view(values, size)[:] = transfer.full_view[transfer.positions]
        return status

    def _do_step3(self, _component: Any, time: float, step: float, no_prior_state: int) -> int:
        """``fmi2DoStep``'s arguments: ``fmi3DoStep``; a step that ends early or asks to terminate is an error."""
        CALLS[self.call_slot] = _STEP
        flags = self._step_flags
        status = self._step3(self._fmu.component, time, step, bool(no_prior_state), *self._step_refs)
        if status <= 1 and (flags[1].value or flags[2].value):
            what = "asked to terminate the simulation" if flags[1].value else \
                f"returned early at t = {flags[3].value!r} s (early return was not allowed)"
            self.messages.append(f"[error] fmi3DoStep {what}")
            return 3
        return status

    # ------------------------------------------------------------------ calls by name
    def _call(self, function: str, thunk) -> Any:
        return super()._call(fmi3_name(function), thunk)

    def check_alive(self, function: str) -> None:
        super().check_alive(fmi3_name(function))

    def fail(self, function: str, status: int) -> None:
        super().fail(fmi3_name(function), status)

    def _reference(self, name: str) -> int:
        return self.model.variable(name).index

    def batch(self, names: list[str] | tuple[str, ...]) -> RealBatch:
        """Preallocated buffers for batched access to the ``Float64`` scalars ``names``."""
        for name in names:
            if self.model.variable(name).fmi3_type != "Float64":
                raise TypeError(f"{self.name}: {name} is {self.model.variable(name).fmi3_type}, not Float64: the "
                                "master exchanges Float64 variables only")
        return super().batch(names)

    def raw_derivatives(self) -> Any:
        raise FmuError(self.name, "fmi2SetRealInputDerivatives", self.time, "refused", [],
                       "FMI 3.0 has no SetRealInputDerivatives")

    def set_parameters(self, values: dict[str, Any]) -> None:
        """Set parameters by their declared type; an array's elements are set together, the array whole."""
        arrays: dict[int, tuple[Any, list[Any]]] = {}
        for name, value in values.items():
            scalar = self.model.variable(name)
            first = self._scalars[scalar.index - scalar.offset]
            if first.index not in arrays:
                arrays[first.index] = (first, [self._scalars[first.index + k].start for k in range(first.size)])
            arrays[first.index][1][scalar.offset] = value
        for first, elements in arrays.values():
            kind = first.fmi3_type
            setter = getattr(self._fmu, f"set{kind}", None)
            if setter is None or kind in ("Binary", "Clock"):
                raise TypeError(f"{self.name}: cannot set {first.variable.name} of type {kind}")
            convert = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": _boolean}.get(first.type, str)
            converted = [convert(v) for v in elements]
            if first.type == "Real":
                self._held[first.index:first.index + first.size] = converted
            self._call(f"fmi3Set{kind}", lambda s=setter, f=first, c=converted: s([f.variable.valueReference], c))
            self.calls += 1

    def get_string(self, names: list[str]) -> list[str]:
        """String values (scalars)."""
        references = [self.model.variable(n).variable.valueReference for n in names]
        self.calls += 1
        return [v.decode("utf-8") if isinstance(v, bytes) else v
                for v in self._call("fmi3GetString", lambda: self._fmu.getString(references))]

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """``fmi3EnterInitializationMode``, ``fmi3ExitInitializationMode``."""
        self.time = start_time
        self._call("fmi3EnterInitializationMode",
                   lambda: self._fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time))
        self._call("fmi3ExitInitializationMode", self._fmu.exitInitializationMode)
        self.calls += 2

    def feedthrough(self, outputs: Sequence[str], inputs: Sequence[str]) -> np.ndarray:
        """``d outputs / d inputs`` at the current communication point (one ``fmi3GetDirectionalDerivative``
        per input element, seeded with its unit vector over the array holding it)."""
        jacobian = np.zeros((len(outputs), len(inputs)))
        if not len(outputs):
            return jacobian
        unknown = _Transfer(self._scalars, [self.model.variable(n).index for n in outputs])
        unknown_references = list(unknown.references)
        for column, name in enumerate(inputs):
            scalar = self.model.variable(name)
            seed = [0.0] * scalar.size
            seed[scalar.offset] = 1.0
            sensitivity = self._call("fmi3GetDirectionalDerivative", lambda s=seed, v=scalar: self._fmu.
                                     getDirectionalDerivative(unknown_references, [v.variable.valueReference], s,
                                                              unknown.total))
            jacobian[:, column] = np.asarray(sensitivity)[unknown.positions]
            self.calls += 1
        return jacobian

    def deserialize_state(self, data: bytes) -> Any:
        """``fmi3DeserializeFMUState``."""
        self.calls += 1
        return self._call("fmi3DeserializeFMUState", lambda: self._fmu.deserializeFMUState(data))

    def get_state(self) -> Any:
        """``fmi3GetFMUState``: an opaque state to restore later."""
        self.calls += 1
        return self._call("fmi3GetFMUState", self._fmu.getFMUState)

    def set_state(self, state: Any, time: float | None = None) -> None:
        """``fmi3SetFMUState``; ``time`` is the state's simulation time (for error messages)."""
        self._call("fmi3SetFMUState", lambda: self._fmu.setFMUState(state))
        self.calls += 1
        self.time = time

    def free_state(self, state: Any) -> None:
        """``fmi3FreeFMUState``."""
        if not self.dead:
            self._call("fmi3FreeFMUState", lambda: self._fmu.freeFMUState(state))
            self.calls += 1

    def serialize_state(self, state: Any) -> bytes:
        """``fmi3SerializedFMUStateSize`` and ``fmi3SerializeFMUState``."""
        self.calls += 2
        return self._call("fmi3SerializeFMUState", lambda: self._fmu.serializeFMUState(state))


def _float_start(variable: Any) -> float:
    try:
        return float(variable.start) if variable.type == "Real" and variable.start is not None else 0.0
    except ValueError:
        return 0.0


def _boolean(value: Any) -> bool:
    return str(value).lower() in ("true", "1") if isinstance(value, str) else bool(value)


def open_instance(model: Any, name: str, logging: bool = True, check_source: bool = True) -> FmuInstance:
    """An instance of ``model`` (an :class:`~railcosim.cosim.fmi.FmuModel`) by its FMI version:
    :class:`FmuInstance` for FMI 2.0, :class:`Fmu3Instance` for FMI 3.0."""
    kind = Fmu3Instance if getattr(model, "fmi_version", 2) == 3 else FmuInstance
    return kind(model, name, logging=logging, check_source=check_source)
