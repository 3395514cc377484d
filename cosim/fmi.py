"""Importing FMI 2.0 co-simulation FMUs with fmpy: the layer the master algorithms use.

:class:`FmuModel` is one FMU file, extracted once and shared by its instances.
:class:`FmuInstance` is one instance with

* the FMU's log messages collected (logging is on by default: pythonfmu delivers nothing,
  not even fatal messages, with logging off);
* every failing FMI call turned into :class:`FmuError` naming the instance, the FMI
  function, the simulation time and the FMU's own messages;
* a check that the model description belongs to the code inside (railcosim FMUs expose the
  GUID of their sources as the constant ``source_guid``; pythonfmu does not check the GUID
  passed to ``fmi2Instantiate``);
* batched, preallocated ``setReal``/``getReal`` (:class:`RealBatch`);
* save, restore and (de)serialisation of the FMU state.

After an ``fmi2Fatal`` the instance is never called again (calling a pythonfmu instance after a
fatal error can crash the process); it is left to the process to reclaim.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import threading
from ctypes import byref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FmuError", "FmuModel", "FmuInstance", "RealBatch", "STATUS_NAMES"]

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")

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


class FmuError(RuntimeError):
    """A failing FMI call.

    Attributes
    ----------
    instance : str
        Instance name.
    function : str
        FMI function, e.g. ``"fmi2DoStep"``.
    time : float or None
        Simulation time of the call (s).
    status : str
        FMI status name (``"error"``, ``"fatal"``, ``"discard"``, ...).
    messages : list of str
        The FMU's log messages up to the failure.
    """

    def __init__(self, instance: str, function: str, time: float | None, status: str, messages: list[str],
                 detail: str = "") -> None:
        self.instance, self.function, self.time, self.status, self.messages = instance, function, time, status, messages
        where = f" at t = {time:.9g} s" if time is not None else ""
        text = f"FMU instance '{instance}': {function}{where} returned {status}"
        if detail:
            text += f": {detail}"
        if messages:
            text += "\n  FMU log: " + "\n  FMU log: ".join(messages[-5:])
        super().__init__(text)


class FmuModel:
    """One FMU file: its model description and its extracted folder, shared by instances.

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    """

    _cache: dict[tuple[str, float], "FmuModel"] = {}
    _lock = threading.Lock()

    def __init__(self, path: str | Path) -> None:
        from fmpy import extract, read_model_description

        self.path = Path(path).resolve()
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU file not found: {self.path}")
        self.model_description = read_model_description(str(self.path))
        if self.model_description.coSimulation is None:
            raise ValueError(f"{self.path} is not a co-simulation FMU")
        self.unzip_dir = extract(str(self.path), unzipdir=tempfile.mkdtemp(prefix="railcosim-fmu-"))
        self.variables = {v.name: v for v in self.model_description.modelVariables}

    @classmethod
    def open(cls, path: str | Path) -> "FmuModel":
        """The model for ``path``, extracted once per process (again if the file changed)."""
        resolved = Path(path).resolve()
        key = (str(resolved), resolved.stat().st_mtime if resolved.exists() else 0.0)
        with cls._lock:
            model = cls._cache.get(key)
            if model is None:
                model = cls._cache[key] = cls(resolved)
            return model

    @property
    def guid(self) -> str:
        """GUID of the model description."""
        return self.model_description.guid

    @property
    def name(self) -> str:
        """Model name."""
        return self.model_description.modelName

    def variable(self, name: str) -> Any:
        """The fmpy ``ScalarVariable`` named ``name``; ``KeyError`` lists near names."""
        try:
            return self.variables[name]
        except KeyError:
            import difflib
            close = difflib.get_close_matches(name, self.variables, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"{self.path.name} has no variable '{name}'{hint}") from None

    def remove(self) -> None:
        """Delete the extracted folder (only after every instance is freed)."""
        shutil.rmtree(self.unzip_dir, ignore_errors=True)


@dataclass
class RealBatch:
    """Preallocated value references and values for one batched ``setReal``/``getReal``."""

    names: tuple[str, ...]
    references: Any
    values: Any
    size: int

    def array(self) -> np.ndarray:
        """A numpy view on the values buffer (no copy)."""
        return np.ctypeslib.as_array(self.values, shape=(self.size,))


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
    """

    def __init__(self, model: FmuModel | str | Path, name: str, logging: bool = True,
                 check_source: bool = True) -> None:
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, \
            fmi2CallbackFunctions
        from fmpy.logging import addLoggerProxy
        import fmpy

        self.model = model if isinstance(model, FmuModel) else FmuModel.open(model)
        self.name = name
        self.messages: list[str] = []
        self.time: float | None = None
        self.dead = False  # set after fmi2Fatal: never call the instance again
        self.calls = 0  # FMI calls made (counter for the master)

        _LOG_ROUTES[name] = self.messages  # instance names must be unique among live instances
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _shared_logger()
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        addLoggerProxy(byref(self._callbacks))
        md = self.model.model_description
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.model.unzip_dir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._call("fmi2Instantiate", lambda: self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging))
        self.calls += 1
        # The per-step calls go to the raw ctypes functions (fmpy's wrappers cost about 1 us more each);
        # their status is checked here. fmpy's public ``dll`` (a ctypes CDLL) caches each function
        # object, so these are the very objects fmpy gave argtypes and restype (checked below).
        self._raw_set, self._raw_get, self._raw_step = (getattr(self._fmu.dll, name) for name in
                                                        ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep"))
        if self._raw_step.argtypes is None:  # an fmpy that stopped configuring the DLL's functions
            raise FmuError(name, "fmi2Instantiate", None, "error", [], "fmpy did not declare the FMI function "
                           "signatures on its DLL; this fmpy version is not supported")
        if logging:
            # pythonfmu forwards the FMU's own (non-fatal) messages only after fmi2SetDebugLogging.
            self._call("fmi2SetDebugLogging", lambda: self._fmu.setDebugLogging(True, []))
            self.calls += 1
        if check_source and "source_guid" in self.model.variables:
            code_guid = self.get_string(["source_guid"])[0]
            if code_guid != md.guid:
                self.free()
                raise FmuError(name, "source check", None, "error", self.messages,
                               f"the model description (guid {md.guid}) does not belong to the code inside "
                               f"the FMU (source_guid {code_guid}); rebuild the FMU")

    # ------------------------------------------------------------------ calls
    def _call(self, function: str, thunk) -> Any:
        if self.dead:
            raise FmuError(self.name, function, self.time, "fatal", self.messages,
                           "the instance failed fatally before and cannot be used again")
        from fmpy.fmi1 import FMICallException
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

    def _fail(self, function: str, status: int) -> None:
        """Raise the :class:`FmuError` for a raw call that returned ``status``."""
        name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        if name == "fatal":
            self.dead = True
        raise FmuError(self.name, function, self.time, name, self.messages)

    def _check_alive(self, function: str) -> None:
        if self.dead:
            raise FmuError(self.name, function, self.time, "fatal", self.messages,
                           "the instance failed fatally before and cannot be used again")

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
                self._check_alive("fmi2SetReal")
            status = self._raw_set(self._fmu.component, batch.references, batch.size, batch.values)
            self.calls += 1
            if status > 1:
                self._fail("fmi2SetReal", status)

    def get_batch(self, batch: RealBatch) -> np.ndarray:
        """One ``fmi2GetReal`` for the whole batch; returns a view on the buffer (copy it to keep it)."""
        if batch.size:
            if self.dead:
                self._check_alive("fmi2GetReal")
            status = self._raw_get(self._fmu.component, batch.references, batch.size, batch.values)
            self.calls += 1
            if status > 1:
                self._fail("fmi2GetReal", status)
        return batch.array()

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
            self._check_alive("fmi2DoStep")
        status = self._raw_step(self._fmu.component, time, step, 1)
        self.calls += 1
        if status > 1:
            self._fail("fmi2DoStep", status)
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
        """``fmi2FreeInstance`` (skipped after a fatal error: calling a dead instance may crash)."""
        if not self.dead and getattr(self._fmu, "component", None) is not None:
            self._fmu.freeInstance()
            self._fmu.component = None
            self.dead = True
        if _LOG_ROUTES.get(self.name) is self.messages:
            del _LOG_ROUTES[self.name]
