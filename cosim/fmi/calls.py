"""A record of the FMU call running now, for the crash report (:mod:`railcosim.cosim.compiled.crash`).

One byte per live FMU instance (:data:`CALLS`, indexed by the instance's slot) holds the FMI
function it is in, 0 when none; writing it around a call costs two stores into a bytearray (tens
of nanoseconds), so the per-step calls keep it too. A fatal signal's handler, in C, reads it with
the instance names (:data:`RECORD`) and says on stderr which call was running; the compiled loop
keeps its own record (its slave and function) in C, which the same handler reads.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

__all__ = ["CALLS", "FUNCTIONS", "CODES", "RECORD", "CallRecord", "take_slot", "release_slot", "track_loop",
           "running_calls"]

#: The instances that can be recorded at once (one more is recorded as slot 0, without a name).
SLOTS = 4096
NAME_BYTES = 64
FUNCTION_BYTES = 40
#: The FMI functions by their code in :data:`CALLS` (0: no call).
FUNCTIONS = ("", "fmi2Instantiate", "fmi2SetDebugLogging", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
             "fmi2ExitInitializationMode", "fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2SetRealInputDerivatives",
             "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetString", "fmi2GetDirectionalDerivative",
             "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SerializeFMUstate",
             "fmi2DeSerializeFMUstate", "fmi2Terminate", "fmi2FreeInstance",
             # FMI 3.0 (railcosim.cosim.fmi.instance3)
             "fmi3InstantiateCoSimulation", "fmi3SetDebugLogging", "fmi3EnterInitializationMode",
             "fmi3ExitInitializationMode", "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep",
             "fmi3GetDirectionalDerivative", "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState",
             "fmi3SerializeFMUState", "fmi3DeserializeFMUState", "fmi3Terminate", "fmi3FreeInstance",
             "an FMI function")
#: FMI function name -> code (a name not listed is "an FMI function").
CODES = {name: code for code, name in enumerate(FUNCTIONS) if name}

#: Per slot: the code of the FMI function the instance is in, 0 when none.
CALLS = bytearray(SLOTS)
_NAMES = ctypes.create_string_buffer(SLOTS * NAME_BYTES)
_FUNCTION_NAMES = ctypes.create_string_buffer(b"".join(name.encode().ljust(FUNCTION_BYTES, b"\0")
                                                       for name in FUNCTIONS))
_CALLS_VIEW = (ctypes.c_uint8 * SLOTS).from_buffer(CALLS)  # its address for C (and CALLS is never resized)
_free = list(range(SLOTS - 1, 0, -1))


class CallRecord(ctypes.Structure):
    """What the crash handler reads (``CallRecord`` of crash.c, field for field)."""

    _fields_ = [("calls", ctypes.c_void_p), ("names", ctypes.c_void_p), ("slots", ctypes.c_int64),
                ("name_bytes", ctypes.c_int64), ("functions", ctypes.c_void_p), ("n_functions", ctypes.c_int64),
                ("function_bytes", ctypes.c_int64), ("loop_calling", ctypes.c_void_p), ("loop_slots", ctypes.c_void_p),
                ("n_loop", ctypes.c_int64), ("loop_functions", ctypes.c_void_p)]


#: The record the crash handler is given.
RECORD = CallRecord(ctypes.addressof(_CALLS_VIEW), ctypes.addressof(_NAMES), SLOTS, NAME_BYTES,
                    ctypes.addressof(_FUNCTION_NAMES), len(FUNCTIONS), FUNCTION_BYTES, None, None, 0, None)
_LOOP_FUNCTIONS = (ctypes.c_int64 * 4)(*(CODES[name] for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal",
                                                                   "fmi2SetRealInputDerivatives")))
RECORD.loop_functions = ctypes.addressof(_LOOP_FUNCTIONS)
_loop_slots: ctypes.Array | None = None  # kept alive while the record points to it


def _write_name(slot: int, name: str) -> None:
    data = name.encode("utf-8", "replace")[:NAME_BYTES - 1]
    ctypes.memmove(ctypes.addressof(_NAMES) + slot * NAME_BYTES, data.ljust(NAME_BYTES, b"\0"), NAME_BYTES)


def take_slot(name: str) -> int:
    """A slot of :data:`CALLS` for a new instance named ``name`` (0, shared and unnamed, when all are taken)."""
    if not _free:
        _write_name(0, "(one of several)")
        return 0
    slot = _free.pop()
    CALLS[slot] = 0
    _write_name(slot, name)
    return slot


def release_slot(slot: int) -> None:
    """Give back an instance's slot (after ``fmi2FreeInstance``)."""
    if slot:
        CALLS[slot] = 0
        _free.append(slot)


def track_loop(calling_address: int, slots: Sequence[int]) -> None:
    """The compiled loop about to run: the address of its record (loop.c's ``railcosim_calling``) and the
    instance slot of each of its slaves (0 for in-process ones, which make no FMU call)."""
    global _loop_slots
    table = (ctypes.c_int64 * max(len(slots), 1))(*slots)
    RECORD.loop_slots, RECORD.n_loop = ctypes.addressof(table), len(slots)
    RECORD.loop_calling = calling_address
    _loop_slots = table


def running_calls() -> list[tuple[str, str]]:
    """The FMU calls running now, as ``(instance name, FMI function)``: read by another thread while the
    stepping thread is inside one (the interrupt watchdog names the call that did not return)."""
    found = []
    table = _loop_slots
    if RECORD.loop_calling and table is not None:
        value = ctypes.c_int64.from_address(RECORD.loop_calling).value
        if 0 <= value and value // 4 < RECORD.n_loop:
            found.append((_read_name(table[value // 4]), FUNCTIONS[_LOOP_FUNCTIONS[value % 4]]))
    for slot in [slot for slot, code in enumerate(CALLS) if code]:
        code = CALLS[slot]
        found.append((_read_name(slot), FUNCTIONS[min(code, len(FUNCTIONS) - 1)]))
    return [call for call in found if call[1]]


def _read_name(slot: int) -> str:
    return ctypes.string_at(ctypes.addressof(_NAMES) + slot * NAME_BYTES).decode("utf-8", "replace")
