"""How a run ends, told once: by the stepping thread, or by the interrupt watchdog's thread when that one hangs."""

from __future__ import annotations

import threading
from typing import Any

from .compiled.loop import BLOCK_STALLED
from .fmi.calls import running_calls

__all__ = ["RunEnding"]


class RunEnding:
    """The end of one run: the observers' ``finished``, and the watchdog's flush and save (see
    :class:`~railcosim.cosim.observers.InterruptGuard`).

    Parameters
    ----------
    execution : railcosim.cosim.run.CoSimulation
        The run (it creates this object; typed loosely, as run.py imports this module); read are its ``recorder``, ``observers``, ``compiled``, ``out_dir``,
        ``interrupts``, ``started`` and ``update_counters``.
    """

    def __init__(self, execution: Any) -> None:
        self.execution = execution
        #: held while the observers are told how the run ended (the results are being written)
        self.lock = threading.Lock()
        self.told = False

    def tell(self, status: str, error: str | None) -> None:
        """Tell every observer how the run ended (the stepping thread; once)."""
        with self.lock:
            if self.told:
                return
            self.told = True
            for observer in self.execution.observers:
                observer.finished(self.execution, status, error)

    def flush_in_background(self) -> None:
        """The watchdog's periodic flush (its thread): the rows the stepping thread has not written for a
        second, with those of a compiled block stalled in the C loop (a step that does not return)."""
        execution = self.execution
        compiled, recorder = execution.compiled, execution.recorder
        if recorder is None or not execution.started:
            return
        if compiled is not None:
            compiled.record_progress(older_than=BLOCK_STALLED, timeout=0.1)
        recorder.flush_stale()

    def save_interrupted(self, reason: str) -> str:
        """The watchdog is ending the process (its thread; the stepping thread is inside a call that did
        not return): every row computed to disk, ``metadata.json`` with status ``interrupted``; returns
        the line to print.

        Nothing is released: no row is written after these, and the process ends.
        """
        execution = self.execution
        compiled, recorder = execution.compiled, execution.recorder
        calls = running_calls()
        call = f"instance {calls[0][0]!r} did not return from {calls[0][1]}" if calls else \
            "an FMU call did not return"
        why = f"{call} within {execution.interrupts.grace:g} s: ended without waiting for it"
        if compiled is not None:  # the steps of its block before the one in progress
            compiled.record_progress(timeout=1.0, keep_locked=True)
        if not self.lock.acquire(timeout=2.0) or recorder is None or not execution.started:
            return f"railcosim: {reason} ({why})"
        t = recorder.last_time
        at = "" if t is None else f" at t = {t:.9g} s"
        where = "" if execution.out_dir is None else f"; the results so far are in {execution.out_dir}"
        if self.told:  # the stepping thread has written how the run ended
            return f"railcosim: {reason}{at}{where}"
        self.told = True
        if not recorder.lock.acquire(timeout=2.0):  # a write that does not end (a disk that hangs)
            return f"railcosim: {reason}{at} ({why}; the last rows could not be written){where}"
        execution.update_counters(execution.wall_start)
        error = f"{reason}{at} ({why})"
        for observer in [recorder] + [o for o in execution.observers if o is not recorder]:
            try:
                observer.finished(execution, "interrupted", error)
            except Exception:  # (a user's observer) the results are written first
                pass
        return f"railcosim: {error}{where}"
