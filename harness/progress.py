"""Progress bars on stderr, drawn by tqdm.

:class:`ProgressBar` is a callable ``bar(t, stop)`` for :func:`railcosim.cosim.run` and for
counts of finished work; on a terminal it redraws one line, elsewhere it writes a few whole lines.
"""

from __future__ import annotations

import os
import sys
import time
from typing import IO, Any

from tqdm import tqdm

__all__ = ["ProgressBar"]

#: Seconds between two redraws on a terminal: fast enough to look live, cheap next to a co-simulation step.
_TTY_INTERVAL = 0.1
#: Lines a bar writes to a stream that is not a terminal (plus the last one).
_LOG_LINES = 10
#: Width of a line after the label (the bar takes what the text leaves, about 30 characters).
_WIDTH = 80


def _terminal_size(stream: IO[str]) -> tuple[int | None, int | None]:
    """Columns and lines of the terminal behind ``stream`` (``None`` where unknown)."""
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):  # no file descriptor, or not a terminal
        return None, None
    # A pseudo-terminal nobody sized says 0 x 0; tqdm would trim every line to nothing, or hide the bar.
    return size.columns or None, size.lines or None


class _Tqdm(tqdm):
    """tqdm without its monitor thread.

    The thread only tunes automatic ``miniters``, which these bars set themselves, and a
    thread is best not running when worker processes are forked.
    """

    monitor_interval = 0


class _Lines:
    """A stream for tqdm that turns its carriage-return redraws into whole lines.

    tqdm redraws with ``"\\r" + text + padding``; a log would keep all of it on one
    ever-growing line (or show the padding), so each redraw becomes one stripped line.
    """

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream

    def write(self, text: str) -> None:
        for piece in text.split("\r"):
            piece = piece.rstrip()
            if piece:
                self._stream.write(piece + "\n")

    def flush(self) -> None:
        self._stream.flush()


class ProgressBar:
    """A one-line progress bar with elapsed time and time left, on stderr.

    Parameters
    ----------
    label : str
        Shown first, e.g. the scenario's name.
    enabled : bool
        ``False``: the bar writes nothing (and creates no tqdm bar).
    stream : text stream, optional
        Where to write (default: ``sys.stderr`` at construction).
    unit : str
        Unit of ``t`` and ``stop``: ``"s"`` (simulated seconds, shown as ``t = 1.5/12 s``) or
        a count such as ``"runs"``, ``"cases"`` or ``"parts"`` (shown as ``3/10 runs``).

    Notes
    -----
    The bar opens at the first call and closes itself (final line and newline) when ``t``
    reaches ``stop``; a later call with ``t < stop`` opens a new bar, so one object can
    follow several phases of work. Call :meth:`close` to end a bar that stops early.
    """

    def __init__(self, label: str, enabled: bool = True, stream: IO[str] | None = None, unit: str = "s") -> None:
        self.label = label
        self.unit = unit
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar: _Tqdm | None = None
        self._closed_at_stop = False
        self._start = time.time()  # tqdm's clock; the work starts now, not at the first report

    def _open(self, stop: float) -> _Tqdm:
        where = "t = {n:.4g}/{total:.4g} s" if self.unit == "s" else "{n:g}/{total:g} " + self.unit
        options: dict[str, Any] = dict(
            total=stop, desc=self.label, leave=True, disable=False,  # enabled is ours; tqdm's None hides non-ttys
            smoothing=0.0,  # time left from the average rate: the first report may come long after the start
            bar_format="{desc} {percentage:5.1f}% |{bar}| " + where + ", {elapsed} elapsed, {remaining} left")
        # A fixed width, narrower on a narrow terminal: a line that wraps cannot be redrawn with "\r". One
        # column is kept free because some terminals wrap as soon as the last one is written.
        columns, lines = _terminal_size(self.stream) if self._tty else (None, None)
        options["ncols"] = len(self.label) + _WIDTH if columns is None else min(len(self.label) + _WIDTH, columns - 1)
        options["nrows"] = lines or 24  # tqdm hides bars below the last line
        if self._tty:
            options.update(file=self.stream, mininterval=_TTY_INTERVAL, miniters=0)
        else:
            # Redraw only every tenth of the way, whatever the time: a log keeps every line.
            options.update(file=_Lines(self.stream), mininterval=0.0, miniters=stop / _LOG_LINES)
        bar = _Tqdm(**options)
        bar.start_t = self._start  # elapsed and time left count from construction (or the end of the last bar)
        return bar

    def __call__(self, t: float, stop: float) -> None:
        """Show progress ``t`` of ``stop`` (in :attr:`unit`); closes the bar when ``t >= stop``."""
        if not self.enabled:
            return
        done = stop <= 0 or t >= stop
        if self._bar is None:
            if done and self._closed_at_stop:
                return  # the end was shown already (callers may report it twice)
            self._bar = self._open(stop if stop > 0 else 1.0)
        bar = self._bar
        if stop > 0 and bar.total != stop:
            bar.total = stop
            if not self._tty:
                bar.miniters = stop / _LOG_LINES
        if done:
            bar.n = bar.total  # close() draws the final state
            self.close()
            self._closed_at_stop = True
            return
        self._closed_at_stop = False
        bar.update(t - bar.n)  # tqdm decides whether to redraw (mininterval, miniters)

    def note(self, text: str) -> None:
        """Write ``text`` as a line of its own, labelled, above the bar if one is drawn (nothing if not enabled)."""
        if not self.enabled:
            return
        line = f"{self.label}: {text}"
        if self._bar is not None:
            self._bar.write(line, file=self.stream)  # tqdm clears the bar, writes the line and redraws it
        else:
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the bar: draw its last state and a newline (nothing if it is not open)."""
        if self._bar is not None:
            bar, self._bar = self._bar, None
            bar.close()
            self._start = time.time()  # a next phase of work starts now
