"""One instance of an FMI 2.0 co-simulation FMU, driven through fmpy with clear errors.

Every failing FMI call becomes an :class:`~railcosim.cosim.errors.FmuError` naming the
instance, the FMI function, the simulation time and the FMU's own log messages; the per-step
calls go to fmpy's ctypes functions directly, with preallocated buffers (:class:`RealBatch`).
"""

from __future__ import annotations

import ctypes
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import FmuError
from .calls import CALLS, CODES, release_slot, take_slot
from .check import SLAVE_MODULE
from .model import FmuModel

__all__ = ["STATUS_NAMES", "DerivativeBatch", "FmuInstance", "RealBatch"]

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")
_SET_REAL, _GET_REAL, _DO_STEP, _SET_DERIVATIVES = (CODES[name] for name in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep",
                                                                              "fmi2SetRealInputDerivatives"))
_ANOTHER, _INSTANTIATE = CODES["an FMI function"], CODES["fmi2Instantiate"]

# fmpy's native logger proxy keeps a single Python logger for the whole process (the last one
# registered), so every instance shares one logger that routes messages by instance name.
_LOG_ROUTES: dict[str, list[str]] = {}
_UNROUTED: list[str] = []
_SHARED_LOGGER = None


def _shared_logger():
    global _SHARED_LOGGER
    if _SHARED_LOGGER is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        def logger(_env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            status_name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
            name = instance.decode("utf-8", "replace") if instance else ""
            _LOG_ROUTES.get(name, _UNROUTED).append(f"[{status_name}] {text}" if status else text)

        _SHARED_LOGGER = fmi2CallbackLoggerTYPE(logger)
    return _SHARED_LOGGER


@dataclass
class RealBatch:
    """Preallocated value references and values for one batched ``setReal``/``getReal``."""

    names: tuple[str, ...]
    references: Any
    values: Any
    size: int
    #: ``(buffer, numpy view of it)``: the view of :meth:`array`, remade when ``values`` is rebound
    _view: tuple[Any, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)

    def array(self) -> np.ndarray:
        """A numpy view on the values buffer (no copy); made once per buffer (``as_array`` costs a few
        microseconds, and ``get_batch`` returns it after every call)."""
        view = self._view
        if view is None or view[0] is not self.values:
            view = self._view = (self.values, np.ctypeslib.as_array(self.values, shape=(self.size,)))
        return view[1]


@dataclass
class DerivativeBatch(RealBatch):
    """A :class:`RealBatch` of input derivatives of one order, for ``fmi2SetRealInputDerivatives``."""

    orders: Any = None


def _holding_gil(function: Any) -> Any:
    """The ctypes function ``function`` (argtypes and restype declared) as one that keeps the GIL during the call."""
    prototype = ctypes.PYFUNCTYPE(function.restype, *function.argtypes)
    return prototype(ctypes.cast(function, ctypes.c_void_p).value)


class FmuInstance:
    """One instance of an FMU, driven through fmpy with clear errors.

    Parameters
    ----------
    model : FmuModel or path
        The FMU.
    name : str
        Instance name (shown in every error).
    logging : bool
        Ask the FMU to log (pythonfmu sends nothing, not even fatal messages, without it).
    check_source : bool
        Compare the FMU's ``source_guid`` (if it has one) with the model description's GUID.

    Raises
    ------
    FmuError
        Status ``"refused"`` (function ``fmi2Instantiate``) when :func:`check_fmu` found a problem
        (the binary is not loaded) or the binary does not load; the FMU's status and log messages
        when ``fmi2Instantiate`` fails; function ``"source check"`` when a railcosim FMU's
        ``source_guid`` differs from the model description's GUID.

    Notes
    -----
    * The FMU is refused before its binary is loaded if :func:`~railcosim.cosim.fmi.check_fmu`
      found a problem.
    * The FMU's log messages are collected (:attr:`messages`; logging is on by default:
      pythonfmu delivers nothing, not even fatal messages, with logging off), also those of a
      failing ``fmi2Instantiate``.
    * The model description's GUID is passed to ``fmi2Instantiate`` (the standard's check, which
      an FMU may or may not make: pythonfmu 0.7 ignores it); railcosim FMUs expose the GUID of
      their sources as the constant ``source_guid``, compared with the model description's.
    * After an ``fmi2Fatal`` the instance is never called again (calling a pythonfmu instance
      after a fatal error can crash the process); it is left to the process to reclaim.
    * While the instance is live (until :meth:`free`, or a fatal error) it keeps its model's
      extracted folder: :meth:`FmuModel.remove` leaves the folder in place until then.
    """

    #: the FMI functions that create and free an instance (named in errors and the record of running calls)
    INSTANTIATE, FREE_INSTANCE = "fmi2Instantiate", "fmi2FreeInstance"

    def __init__(self, model: FmuModel | str | Path, name: str, logging: bool = True,
                 check_source: bool = True) -> None:
        self.model = model if isinstance(model, FmuModel) else FmuModel.open(model)
        self.name = name
        self.messages: list[str] = []
        self.time: float | None = None
        self.dead = False  # set after fmi2Fatal or free: never call the instance again
        self.calls = 0  # FMI calls made (counter for the master)
        #: this instance's byte in the record of running FMU calls (:mod:`.calls`), read by the crash report
        self.call_slot = 0
        if self.model.problems:
            # Refused before its binary is loaded: pythonfmu's binary crashes the process on missing resources.
            self.dead = True
            raise FmuError(name, self.INSTANTIATE, None, "refused", [],
                           "the FMU cannot be loaded: " + "; ".join(self.model.problems))
        try:  # counted as live from now: FmuModel.remove keeps the folder
            unzip_dir = self.model.attach(self)
        except Exception as error:  # a changed file, a full disk (attach marked the instance dead)
            raise FmuError(name, self.INSTANTIATE, None, "refused", [],
                           f"{self.model.path.name} cannot be extracted: {error}") from None
        self.call_slot = take_slot(name)
        try:
            self._instantiate(unzip_dir, logging)
            if check_source and "source_guid" in self.model.variables:
                self._check_source()
        except BaseException:
            self.free()
            raise

    def _instantiate(self, unzip_dir: str, logging: bool) -> None:
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, \
            fmi2CallbackFunctions
        from fmpy.logging import addLoggerProxy
        import fmpy

        name, md = self.name, self.model.model_description
        _LOG_ROUTES[name] = self.messages  # instance names must be unique among live instances
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _shared_logger()
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        addLoggerProxy(byref(self._callbacks))
        try:
            # fmpy passes the model description's GUID to fmi2Instantiate, as the standard asks; the FMU is the
            # one to compare it. pythonfmu 0.7 does not: its fmi2Instantiate never reads fmuGUID (its fmi2.cpp),
            # and an FMU whose GUID was edited instantiates and runs (tests/cosim/test_faulty_fmus.py).
            CALLS[self.call_slot] = _INSTANTIATE  # loading the binary runs its code too (its constructors)
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as error:  # the binary does not load (check_fmu saw it present: a broken library)
            self.dead = True
            raise FmuError(name, "fmi2Instantiate", None, "refused", [],
                           f"{self.model.path.name}: the binary does not load: {error}") from None
        finally:
            CALLS[self.call_slot] = 0
        try:
            self._call("fmi2Instantiate", lambda: self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging))
        except FmuError as error:
            hint = "" if logging else " (logging was off: instantiate with logging=True to see the FMU's messages)"
            raise FmuError(name, "fmi2Instantiate", None, error.status, self.messages,
                           f"{self.model.path.name} (model {md.modelName!r}, guid {md.guid}) refused to instantiate"
                           f"{hint}") from None
        self.calls += 1
        # The per-step calls go to the raw ctypes functions (fmpy's wrappers cost about 1 us more each);
        # their status is checked here. fmpy's public ``dll`` (a ctypes CDLL) caches each function
        # object, so these are the very objects fmpy gave argtypes and restype (checked below).
        self._raw_set, self._raw_get, self._raw_step = (getattr(self._fmu.dll, function) for function in
                                                        ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep"))
        self._raw_derivatives = None  # fmi2SetRealInputDerivatives, looked up on first use
        if self._raw_step.argtypes is None:  # an fmpy that stopped configuring the DLL's functions
            raise FmuError(name, "fmi2Instantiate", None, "error", [], "fmpy did not declare the FMI function "
                           "signatures on its DLL; this fmpy version is not supported")
        # A pythonfmu FMU runs its Python in this interpreter: every call of its binary takes the GIL
        # (PyGILState_Ensure) that ctypes has just released for it. Its per-step functions are called
        # holding the GIL instead (the same addresses through ctypes.PYFUNCTYPE), which skips the two
        # hand-overs per call (about 0.7 us each of the 17 calls of a Sec. 4 step; no other thread can
        # run during such a call anyway). pythonfmu clears the Python error of a failed call before it
        # returns its status (PyErr_Fetch in handle_py_exception), so the status is what comes back.
        # A compiled FMU keeps the calls that release the GIL.
        self.holds_gil = (Path(unzip_dir) / SLAVE_MODULE).is_file()
        if self.holds_gil:
            self._raw_set, self._raw_get, self._raw_step = (_holding_gil(f) for f in
                                                            (self._raw_set, self._raw_get, self._raw_step))
        if logging:
            # pythonfmu forwards the FMU's own (non-fatal) messages only after fmi2SetDebugLogging.
            self._call("fmi2SetDebugLogging", lambda: self._fmu.setDebugLogging(True, []))
            self.calls += 1

    def _check_source(self) -> None:
        """railcosim FMUs: the model description's GUID must be the one compiled into the code (``source_guid``)."""
        guid = self.model.guid
        code_guid = self.get_string(["source_guid"])[0]
        if code_guid != guid:
            raise FmuError(self.name, "source check", None, "error", self.messages,
                           f"the model description (guid {guid}) does not belong to the code inside "
                           f"the FMU (source_guid {code_guid}); rebuild the FMU")

    # ------------------------------------------------------------------ calls
    def _call(self, function: str, thunk) -> Any:
        self.check_alive(function)
        from fmpy.fmi1 import FMICallException
        CALLS[self.call_slot] = CODES.get(function, _ANOTHER)
        try:
            return thunk()
        except FMICallException as error:
            status = STATUS_NAMES[error.status] if 0 <= error.status < len(STATUS_NAMES) else str(error.status)
            if status == "fatal":
                self.dead = True
            raise FmuError(self.name, function, self.time, status, self.messages) from None
        except Exception as error:  # fmpy raises a plain Exception when instantiation fails
            self.dead = True
            raise FmuError(self.name, function, self.time, "fatal", self.messages, str(error)) from None
        finally:
            CALLS[self.call_slot] = 0

    def raw_functions(self) -> tuple[Any, Any, Any, Any]:
        """``(fmi2SetReal, fmi2GetReal, fmi2DoStep, component)``: the ctypes functions and the instance handle.

        For a caller that makes the per-step calls itself (:class:`~railcosim.cosim.slaves.FmuSlave`):
        it checks :attr:`dead` before a call, sets :attr:`time` as :meth:`do_step` does, and raises
        through :meth:`fail` for a status above warning.
        """
        return self._raw_set, self._raw_get, self._raw_step, self._fmu.component

    def raw_derivatives(self) -> Any:
        """The ctypes function ``fmi2SetRealInputDerivatives`` (for FMUs with ``canInterpolateInputs``)."""
        if self._raw_derivatives is None:
            self._raw_derivatives = getattr(self._fmu.dll, "fmi2SetRealInputDerivatives")
        return self._raw_derivatives

    def check_alive(self, function: str) -> None:
        """Raise the :class:`FmuError` for a call to ``function`` on an instance that failed fatally."""
        if self.dead:
            raise FmuError(self.name, function, self.time, "fatal", self.messages,
                           "the instance failed fatally before and cannot be used again")

    def fail(self, function: str, status: int) -> None:
        """Raise the :class:`FmuError` for a call to ``function`` that returned ``status`` (above warning)."""
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        if name == "fatal":
            self.dead = True
        raise FmuError(self.name, function, self.time, name, self.messages)

    def _reference(self, name: str) -> int:
        return self.model.variable(name).valueReference

    def set_parameters(self, values: dict[str, Any]) -> None:
        """Set parameters (Real, Integer, Boolean or String by their declared type)."""
        setters = {"Real": (self._fmu.setReal, float, "fmi2SetReal"),
                   "Integer": (self._fmu.setInteger, int, "fmi2SetInteger"),
                   "Enumeration": (self._fmu.setInteger, int, "fmi2SetInteger"),
                   "Boolean": (self._fmu.setBoolean, bool, "fmi2SetBoolean"),
                   "String": (self._fmu.setString, str, "fmi2SetString")}
        for name, value in values.items():
            variable = self.model.variable(name)
            if variable.type not in setters:
                raise TypeError(f"{self.name}: cannot set {name} of type {variable.type}")
            setter, convert, function = setters[variable.type]
            references, converted = [variable.valueReference], [convert(value)]
            self._call(function, lambda: setter(references, converted))  # noqa: B023 (called at once)
            self.calls += 1

    def get_string(self, names: list[str]) -> list[str]:
        """String values."""
        vrs = [self._reference(n) for n in names]
        self.calls += 1
        return [v.decode("utf-8") if isinstance(v, bytes) else v
                for v in self._call("fmi2GetString", lambda: self._fmu.getString(vrs))]

    def initialize(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """``fmi2SetupExperiment``, ``fmi2EnterInitializationMode``, ``fmi2ExitInitializationMode``."""
        self.time = start_time
        self._call("fmi2SetupExperiment", lambda: self._fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)
        self.calls += 3

    def batch(self, names: list[str] | tuple[str, ...]) -> RealBatch:
        """Preallocated buffers for batched access to the Real variables ``names``."""
        refs = [self._reference(n) for n in names]
        n = len(refs)
        return RealBatch(tuple(names), (ctypes.c_uint * n)(*refs), (ctypes.c_double * n)(), n)

    def set_batch(self, batch: RealBatch, values: np.ndarray | None = None) -> None:
        """One ``fmi2SetReal`` for the whole batch (``values`` copied into the buffer first if given)."""
        if values is not None:
            batch.array()[:] = values
        if batch.size:
            if self.dead:
                self.check_alive("fmi2SetReal")
            CALLS[self.call_slot] = _SET_REAL
            status = self._raw_set(self._fmu.component, batch.references, batch.size, batch.values)
            CALLS[self.call_slot] = 0
            self.calls += 1
            if status > 1:
                self.fail("fmi2SetReal", status)

    def get_batch(self, batch: RealBatch) -> np.ndarray:
        """One ``fmi2GetReal`` for the whole batch; returns a view on the buffer (copy it to keep it)."""
        if batch.size:
            if self.dead:
                self.check_alive("fmi2GetReal")
            CALLS[self.call_slot] = _GET_REAL
            status = self._raw_get(self._fmu.component, batch.references, batch.size, batch.values)
            CALLS[self.call_slot] = 0
            self.calls += 1
            if status > 1:
                self.fail("fmi2GetReal", status)
        return batch.array()

    def derivative_batch(self, names: list[str] | tuple[str, ...], order: int) -> DerivativeBatch:
        """Preallocated buffers for the ``order``-th time derivatives of the inputs ``names``."""
        refs = [self._reference(n) for n in names]
        n = len(refs)
        return DerivativeBatch(tuple(names), (ctypes.c_uint * n)(*refs), (ctypes.c_double * n)(), n,
                               (ctypes.c_int * n)(*([order] * n)))

    def set_derivatives(self, batch: DerivativeBatch) -> None:
        """One ``fmi2SetRealInputDerivatives`` for the whole batch (FMUs with ``canInterpolateInputs``)."""
        if batch.size:
            if self.dead:
                self.check_alive("fmi2SetRealInputDerivatives")
            CALLS[self.call_slot] = _SET_DERIVATIVES
            status = self.raw_derivatives()(self._fmu.component, batch.references, batch.size, batch.orders,
                                            batch.values)
            CALLS[self.call_slot] = 0
            self.calls += 1
            if status > 1:
                self.fail("fmi2SetRealInputDerivatives", status)

    def feedthrough(self, outputs: Sequence[str], inputs: Sequence[str]) -> np.ndarray:
        """``d outputs / d inputs`` at the current communication point, shape ``(len(outputs), len(inputs))``.

        One ``fmi2GetDirectionalDerivative`` per input, seeded with its unit vector (FMUs declaring
        ``providesDirectionalDerivative``; others are refused by the caller).
        """
        unknown = [self._reference(n) for n in outputs]
        known = [self._reference(n) for n in inputs]
        jacobian = np.zeros((len(unknown), len(known)))
        if not unknown:
            return jacobian
        for column, reference in enumerate(known):
            jacobian[:, column] = self._call(
                "fmi2GetDirectionalDerivative",
                lambda r=reference: self._fmu.getDirectionalDerivative(unknown, [r], [1.0]))
            self.calls += 1
        return jacobian

    def set_real(self, names: list[str], values: list[float]) -> None:
        """Convenience: set Real variables by name (not for per-step use)."""
        self.set_batch(self.batch(names), np.asarray(values, dtype=float))

    def get_real(self, names: list[str]) -> np.ndarray:
        """Convenience: Real values by name (a copy)."""
        return self.get_batch(self.batch(names)).copy()

    def do_step(self, time: float, step: float) -> None:
        """``fmi2DoStep`` from ``time`` over ``step`` s; a refused step raises :class:`FmuError` (status discard)."""
        self.time = time
        if self.dead:
            self.check_alive("fmi2DoStep")
        CALLS[self.call_slot] = _DO_STEP
        status = self._raw_step(self._fmu.component, time, step, 1)
        CALLS[self.call_slot] = 0
        self.calls += 1
        if status > 1:
            self.fail("fmi2DoStep", status)
        self.time = time + step

    # ------------------------------------------------------------------ state
    def get_state(self) -> Any:
        """``fmi2GetFMUstate``: an opaque state to restore later."""
        self.calls += 1
        return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)

    def set_state(self, state: Any, time: float | None = None) -> None:
        """``fmi2SetFMUstate``; ``time`` is the state's simulation time (for error messages)."""
        self._call("fmi2SetFMUstate", lambda: self._fmu.setFMUstate(state))
        self.calls += 1
        self.time = time

    def free_state(self, state: Any) -> None:
        """``fmi2FreeFMUstate``."""
        if not self.dead:
            self._call("fmi2FreeFMUstate", lambda: self._fmu.freeFMUstate(state))
            self.calls += 1

    def serialize_state(self, state: Any) -> bytes:
        """``fmi2SerializeFMUstate``."""
        self.calls += 2
        return self._call("fmi2SerializeFMUstate", lambda: self._fmu.serializeFMUstate(state))

    def deserialize_state(self, data: bytes) -> Any:
        """``fmi2DeSerializeFMUstate``."""
        self.calls += 1
        return self._call("fmi2DeSerializeFMUstate", lambda: self._fmu.deSerializeFMUstate(data))

    # ------------------------------------------------------------------ end
    def terminate(self) -> None:
        """``fmi2Terminate`` (skipped after a fatal error)."""
        if not self.dead:
            self._call("fmi2Terminate", self._fmu.terminate)

    def free(self) -> None:
        """``fmi2FreeInstance`` (skipped after a fatal error: calling a dead instance may crash); idempotent.

        Afterwards the instance no longer keeps its model's extracted folder (:meth:`FmuModel.remove`).
        """
        fmu = getattr(self, "_fmu", None)
        if not self.dead and getattr(fmu, "component", None) is not None:
            CALLS[self.call_slot] = CODES[self.FREE_INSTANCE]
            fmu.freeInstance()
            CALLS[self.call_slot] = 0
            fmu.component = None
        self.dead = True
        release_slot(self.call_slot)
        self.call_slot = 0
        if _LOG_ROUTES.get(self.name) is self.messages:
            del _LOG_ROUTES[self.name]
