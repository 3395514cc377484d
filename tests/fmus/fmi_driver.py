"""One FMU instance driven through fmpy's low-level API (FMI 2.0 ``FMU2Slave`` or FMI 3.0 ``FMU3Slave``),
every call returning its FMI status and every log message kept: the driver of the state-machine tests
(test_fmi_state_machine.py, test_pythonfmu_states.py), independent of railcosim.cosim."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4
H = 1e-3  # the step, s, when none is given

# fmpy's logger proxy formats the variadic FMI 2 message and calls one Python logger for the whole
# process (the last registered): one logger here, routing by instance name.
_MESSAGES: dict[str, list[tuple[int, str | None, str]]] = {}


def _route(_environment, instance, status, category, message) -> None:
    name = instance.decode() if instance else ""
    _MESSAGES.setdefault(name, []).append((status, category.decode() if category else None,
                                           message.decode() if message else ""))


_LOGGER = fmi2CallbackLoggerTYPE(_route)


def status_of(call) -> int:
    """The FMI status of ``call()``: 0 when fmpy raised nothing, else the status it raised with."""
    try:
        call()
    except FMICallException as error:
        return error.status
    return OK


class Fmu:
    """One instance of a native FMU, FMI 2.0 or 3.0, with its log messages ``(status, category, text)``."""

    def __init__(self, path: Path, version: int, name: str, logging_on: bool = True, guid: str | None = None) -> None:
        from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback
        from fmpy.logging import addLoggerProxy

        self.version, self.name = version, name
        md = read_model_description(str(path))
        self.refs = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = _MESSAGES.setdefault(name, [])
        self.messages.clear()
        arguments = dict(guid=md.guid if guid is None else guid, unzipDirectory=extract(str(path)),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        if version == 2:
            self.fmu = FMU2Slave(**arguments)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = _LOGGER
            addLoggerProxy(ctypes.byref(self._callbacks))
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        else:
            self.fmu = FMU3Slave(**arguments)
            self._log = fmi3LogMessageCallback(
                lambda _env, status, category, message: self.messages.append(
                    (status, category.decode() if category else None, message.decode())))
            self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log)

    # the calls under test, in both versions' spelling; each returns the FMI status
    def setup(self, start: float = 0.0) -> int:
        return status_of(lambda: self.fmu.setupExperiment(startTime=start))

    def enter(self, start: float = 0.0) -> int:
        if self.version == 2:
            return status_of(self.fmu.enterInitializationMode)
        return status_of(lambda: self.fmu.enterInitializationMode(startTime=start))

    def exit(self) -> int:
        return status_of(self.fmu.exitInitializationMode)

    def initialize(self) -> None:
        if self.version == 2:
            assert self.setup() == OK
        assert (self.enter(), self.exit()) == (OK, OK)

    def step(self, t: float, h: float = H) -> int:
        return status_of(lambda: self.fmu.doStep(t, h))

    def terminate(self) -> int:
        return status_of(self.fmu.terminate)

    def set_real(self, name: str, value: float) -> int:
        setter = self.fmu.setReal if self.version == 2 else self.fmu.setFloat64
        return status_of(lambda: setter([self.refs[name]], [value]))

    def get_real(self, names: list[str]) -> np.ndarray:
        getter = self.fmu.getReal if self.version == 2 else self.fmu.getFloat64
        return np.array(getter([self.refs[n] for n in names]))

    def debug_logging(self, on: bool, categories: list[str]) -> int:
        return status_of(lambda: self.fmu.setDebugLogging(on, categories))

    def serialize(self, state) -> bytes:
        return bytes(self.fmu.serializeFMUstate(state) if self.version == 2 else self.fmu.serializeFMUState(state))

    def deserialize(self, data: bytes):
        return self.fmu.deSerializeFMUstate(data) if self.version == 2 else self.fmu.deserializeFMUState(data)

    def get_state(self):
        return self.fmu.getFMUstate() if self.version == 2 else self.fmu.getFMUState()

    def set_state(self, state) -> int:
        return status_of(lambda: self.fmu.setFMUstate(state) if self.version == 2 else self.fmu.setFMUState(state))

    def last_message(self) -> str:
        return self.messages[-1][2] if self.messages else ""

    def free(self) -> None:
        self.fmu.freeInstance()
