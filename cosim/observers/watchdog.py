"""The interrupt watchdog: a thread that ends a run within about a second whatever its FMUs are doing.

Python runs signal handlers in the main thread between bytecodes, so while that thread is inside an
FMU call nothing Python-level happens there. The C-level handler still writes the signal's number to
the wakeup file (:func:`signal.set_wakeup_fd`); this thread, blocked on it, wakes at once. It also
flushes rows on a timer while the stepping thread does not (a step that hangs).
"""

from __future__ import annotations

import math
import os
import select
import signal
import threading
import time
from collections.abc import Callable

__all__ = ["Watchdog", "GRACE", "EXIT_STATUS"]

#: Seconds the stepping thread gets, after a second Ctrl-C or a SIGTERM, to stop at a communication
#: point by itself before the watchdog ends the process without it.
GRACE = 0.5
#: The exit status of a process the watchdog ends: 128 + SIGINT, as for an interrupted command.
EXIT_STATUS = 130


class Watchdog:
    """A daemon thread reading the signal wakeup file (main thread only: :meth:`start`, :meth:`stop`).

    Parameters
    ----------
    note : callable(name)
        Called for every SIGINT and SIGTERM, with the signal's name (``"SIGINT"``), at once.
    flush : callable()
        Called every ``tick`` seconds: writes the rows the stepping thread has not written for a while.
    save : callable(reason) -> str
        Called when the process is to end without the stepping thread: writes what was computed,
        returns the line to print (on stderr) before the process ends with :data:`EXIT_STATUS`.
    grace : float
        Seconds the stepping thread gets after an urgent signal: a second SIGINT, or SIGTERM.
    tick : float
        Seconds between calls of ``flush``.
    """

    def __init__(self, note: Callable[[str], None], flush: Callable[[], None], save: Callable[[str], str],
                 grace: float = GRACE, tick: float = 0.25) -> None:
        self.note, self.flush, self.save = note, flush, save
        self.grace, self.tick = grace, tick
        self._read = self._write = -1
        self._previous_fd = -1
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Take the wakeup file and start the thread (in the main thread)."""
        self._read, self._write = os.pipe()
        try:
            os.set_blocking(self._write, False)  # the C handler must never block
            self._previous_fd = signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        except (OSError, ValueError):
            os.close(self._read)
            os.close(self._write)
            raise
        self._thread = threading.Thread(target=self._watch, name="railcosim-interrupt-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Give the wakeup file back and end the thread (in the main thread)."""
        if self._thread is None:
            return
        signal.set_wakeup_fd(self._previous_fd)
        try:
            os.write(self._write, b"\0")  # no signal has number 0: the thread ends
        except OSError:
            pass
        self._thread.join(timeout=5.0)
        self._thread = None
        for fd in (self._read, self._write):
            try:
                os.close(fd)
            except OSError:
                pass

    def _watch(self) -> None:
        deadline, reason = math.inf, ""
        interrupts = 0
        last_flush = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= deadline:
                self._end(reason)
                return
            if now - last_flush >= self.tick:
                last_flush = now
                try:
                    self.flush()
                except Exception:  # the stepping thread finds a failing write itself
                    pass
            wait = max(0.0, min(deadline, last_flush + self.tick) - time.monotonic())
            try:
                ready, _, _ = select.select([self._read], [], [], wait)
                data = os.read(self._read, 256) if ready else b""
            except (OSError, ValueError):  # the file was closed: the run is over
                return
            for number in data:
                if number == 0:
                    return
                if self._previous_fd >= 0:  # whoever had the wakeup file (an event loop) still hears of it
                    try:
                        os.write(self._previous_fd, bytes([number]))
                    except OSError:
                        pass
                name = _name(number)
                if name not in ("SIGINT", "SIGTERM"):
                    continue
                interrupts += 1
                self.note(name)
                if (name == "SIGTERM" or interrupts >= 2) and deadline == math.inf:
                    # (a first Ctrl-C waits for the next point, however long that takes)
                    reason, deadline = f"interrupted by {name}", time.monotonic() + self.grace

    def _end(self, reason: str) -> None:
        """Save what was computed and end the process: the stepping thread did not stop within the grace."""
        try:
            line = self.save(reason)
        except BaseException as error:  # whatever happens, the process must end
            line = f"railcosim: {reason} (the results could not be saved: {error})"
        try:
            os.write(2, (line + "\n").encode("utf-8", "replace"))
        except OSError:
            pass
        try:
            from ..fmi import remove_extracted_folders

            remove_extracted_folders()  # os._exit skips atexit, which would do this
        finally:
            os._exit(EXIT_STATUS)


def _name(number: int) -> str | None:
    try:
        return signal.Signals(number).name
    except ValueError:
        return None
