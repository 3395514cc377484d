"""The crash report: which FMU call was running when the process died of a fatal signal.

:func:`enable_crash_reports` turns on Python's :mod:`faulthandler` (the Python traceback of every
thread on SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT) and, before it, a handler in C (``crash.c``,
compiled and cached as the loop is) that writes which FMU instance was in which FMI function,
from the record the calls keep (:mod:`railcosim.cosim.fmi.calls`). The command line and the
sweep workers enable it; a library user may too.
"""

from __future__ import annotations

import ctypes
import faulthandler
import sys

from ..fmi.calls import RECORD
from .build import crash_library

__all__ = ["enable_crash_reports"]


def enable_crash_reports() -> str | None:
    """Enable :mod:`faulthandler` on stderr and the FMU call report; returns why the report is not
    available (no C compiler, a cache that cannot be written), ``None`` when it is.

    Without the report the traceback still shows the Python line that made the FMU call (not the
    instance, and nothing within a block of the compiled loop).
    """
    for stream in (sys.stderr, sys.__stderr__):
        if faulthandler.is_enabled():
            break
        try:
            faulthandler.enable(file=stream, all_threads=True)
        except (ValueError, OSError, AttributeError, RuntimeError):  # a stream without a file descriptor
            continue
    library = crash_library()
    if isinstance(library, str):
        return library
    if library.railcosim_crash_install(ctypes.addressof(RECORD)) != 0:
        return "sigaction refused the crash report's handler"
    return None
