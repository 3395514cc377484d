"""The interrupt guard: SIGINT and SIGTERM stop a run cleanly at the next accepted point, or end it within a second."""

from __future__ import annotations

import ctypes
from collections.abc import Callable

from ..errors import Interrupted
from ..execution import Block, Observable, Observer
from .watchdog import GRACE, Watchdog

__all__ = ["InterruptGuard", "Interrupted"]


class InterruptGuard(Observer):
    """Turns SIGINT and SIGTERM into a clean stop at the next accepted communication point.

    Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the interpreter is,
    which is usually inside an FMU call (pythonfmu runs the FMU's Python code): the FMU then
    reports ``fmi2Fatal`` and the run looks like a crash. While the guard is installed
    (a context manager, main thread only) a signal only sets a flag, never raises; the guard,
    the last observer, raises :class:`Interrupted` after the point has been recorded, and
    :attr:`stop_flag` ends a block of the compiled loop after its step in progress.

    A :class:`~railcosim.cosim.observers.watchdog.Watchdog` thread hears every signal at once,
    even while the stepping thread is inside an FMU call. After a second SIGINT, or a SIGTERM,
    the stepping thread gets :data:`~railcosim.cosim.observers.watchdog.GRACE` seconds to stop
    by itself; then the watchdog calls :attr:`save` (what was computed to disk, status
    ``interrupted``) and ends the process with status 130 without waiting for the FMU. A first
    SIGINT waits for the next point however long that takes. The watchdog also calls
    :attr:`flush` four times a second.
    """

    SIGNALS = ("SIGINT", "SIGTERM")
    takes_blocks = True  # a signal stops the compiled loop at the end of the step in progress

    def __init__(self, grace: float = GRACE) -> None:
        self.received: str | None = None
        self.grace = grace
        #: non-zero once a signal arrived: read by the compiled loop after every step
        self.stop_flag = ctypes.c_int64(0)
        #: the watchdog's periodic flush and its save before it ends the process (set by the run)
        self.flush: Callable[[], None] = lambda: None
        self.save: Callable[[str], str] = lambda reason: f"railcosim: {reason}"
        self._previous: dict[int, object] = {}
        self._watchdog: Watchdog | None = None

    def __enter__(self) -> "InterruptGuard":
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                number = getattr(signal, name)
                self._previous[number] = signal.signal(number, self._handler)
            watchdog = Watchdog(self.note, lambda: self.flush(), lambda reason: self.save(reason), self.grace)
            try:
                watchdog.start()
            except (OSError, ValueError):  # no wakeup file (an embedded interpreter): signals between steps only
                pass
            else:
                self._watchdog = watchdog
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        if self._watchdog is not None:
            self._watchdog.stop()
            self._watchdog = None
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous.clear()

    def _handler(self, number: int, frame: object) -> None:
        import signal

        self.note(signal.Signals(number).name)

    def note(self, name: str) -> None:
        """A signal arrived (told by the handler and by the watchdog): stop at the next point."""
        if self.received is None:
            self.received = name
        self.stop_flag.value = 1

    def check(self, t: float) -> None:
        """Raise :class:`Interrupted` if a signal arrived."""
        if self.received is not None:
            raise Interrupted(f"interrupted by {self.received} at t = {t:.9g} s")

    def step_complete(self, execution: Observable, t: float, h: float) -> None:
        self.check(t)

    def block_taken(self, execution: Observable, block: Block) -> None:
        self.check(float(block.times[-1]))
