"""The recorder (an observer): the recorded signals in memory and streamed to ``signals.csv``, and the metadata.

``signals.csv`` has the header ``time,instance.variable,...`` and one row per recorded point,
every number with 17 significant digits (two identical runs give byte-identical files). Rows
are flushed every ``chunk`` rows, at least every ``flush_interval`` seconds and at the end, so
a run that fails or is killed keeps everything up to a bounded time before; ``metadata.json``
is written when the run starts (status ``"running"``) and when it ends. A failed write is cut
back to the last whole row and ends the run with a :class:`RecordingError`. The rows are
written under :attr:`Recorder.lock`, so that another thread (the interrupt watchdog) can flush
them while the stepping thread is inside a step that does not return.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import threading
import time as _time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError
from ..execution import Block, Observable, Observer
from ..results import METADATA_FILE, SIGNALS_FILE, write_atomic

__all__ = ["Recorder", "RecordingError"]


class Recorder(Observer):
    """Keeps the recorded signals in memory and, with ``out_dir``, streams them to disk.

    As an observer of a run it records one row at the start and one per accepted
    communication point: ``time``, the outputs at ``index`` in the coupling's output vector,
    then the values of every column provider (objects with ``column_names`` and
    ``column_values()``, such as the energy monitor, and ``column_block()``, the values of each
    step of the last block, for blocks of steps); at the end it writes the final metadata.

    Parameters
    ----------
    names : list of str
        Recorded signal names (``instance.variable``), after ``time``.
    out_dir : path or None
        Folder for ``signals.csv`` and ``metadata.json`` (created); ``None`` records in memory only.
    chunk : int
        Rows buffered before a write.
    index : array of int, optional
        Positions of the recorded outputs in ``execution.coupling.Y`` (observer use).
    providers : list, optional
        Column providers recorded after the outputs (observer use); their ``column_names``
        must end ``names``.
    flush_interval : float
        Wall-clock seconds after which buffered rows are written even if the chunk is not full.
    keep : float or None
        Seconds of simulated time kept in memory (at least the last flushed block); ``None``
        keeps every row. Only with ``out_dir`` (the file holds everything).
    interval : float or None
        Seconds between rows (see :mod:`railcosim.cosim.results`); ``None``: every accepted point.
    """

    def __init__(self, names: list[str], out_dir: str | Path | None = None, chunk: int = 2000,
                 index: np.ndarray | None = None, providers: list[Any] | None = None,
                 flush_interval: float = 1.0, keep: float | None = None, interval: float | None = None) -> None:
        if interval is not None and not (isinstance(interval, (int, float)) and not isinstance(interval, bool)
                                         and np.isfinite(interval) and interval > 0):
            raise ValueError(f"interval = {interval!r}: must be a number of seconds > 0, or None for every step")
        self.names = list(names)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.chunk = chunk
        self.index = index
        self.providers = list(providers or [])
        self.flush_interval = flush_interval
        self.keep = keep if self.out_dir is not None else None
        self._rows = np.empty((chunk, 1 + len(names)))
        self._count = 0
        self._blocks: list[np.ndarray] = []
        self._dropped = 0  # rows no longer in memory (on disk only)
        self._file = None
        self._written = 0  # bytes of signals.csv known to be written
        self._digest: Any = None  # sha256 of those bytes (None once the file was cut back)
        self._identity: tuple[int, int] | None = None  # device and inode of signals.csv as opened
        self._first_metadata: dict[str, Any] = {}  # what start() wrote
        self._last_flush = _time.monotonic()
        self.metadata: dict[str, Any] = {}
        self.interval = None if interval is None else float(interval)
        # the next row's time and the run's start and stop (set when the run is initialised)
        self._start_time, self._stop_time, self._next = 0.0, math.inf, -math.inf
        self._slack = 0.0
        #: held while rows are added or written: the stepping thread and the watchdog's thread
        #: (:meth:`flush_stale`, and the final write of a process ended by an interrupt) both write
        self.lock = threading.RLock()
        self._deferred: RecordingError | None = None  # a background flush's failure, raised by the next flush
        self._on_disk = 0  # buffered rows flush_stale has written

    # ------------------------------------------------------------------ observer hooks
    def _extra(self) -> np.ndarray | None:
        if not self.providers:
            return None
        if len(self.providers) == 1:  # the usual case (the energy monitor): its array as it is, once a row
            return self.providers[0].column_values()
        return np.concatenate([np.asarray(p.column_values(), dtype=float) for p in self.providers])

    def initialized(self, execution: Observable) -> None:
        experiment = execution.experiment
        self._start_time, self._stop_time = float(experiment.start), float(experiment.stop)
        if self.interval is not None:
            # communication points are sums of steps: a point meant to fall on a multiple of the
            # interval may come out a few ulps before it, and must still count as that row's time
            self._slack = 1e-9 * self.interval
            self._next = self._start_time + self.interval
        self.record(experiment.start, execution.coupling.Y, self.index, self._extra())

    def due(self, t: float) -> bool:
        """Whether an accepted point at ``t`` gets a row (every point without an interval)."""
        return self.interval is None or t >= self._next - self._slack or t >= self._stop_time - self._slack

    def step_complete(self, execution: Observable, t: float, h: float) -> None:
        if self.interval is not None:
            if not self.due(t):
                return
            # the next multiple of the interval after t (counted from the start: no drift)
            k = math.floor((t - self._start_time + self._slack) / self.interval) + 1
            self._next = self._start_time + k * self.interval
        self.record(t, execution.coupling.Y, self.index, self._extra())

    def rows_due(self, times: np.ndarray) -> np.ndarray:
        """Which of the accepted points ``times`` (of a block of steps, in order) would get a row, as
        :meth:`due` and :meth:`step_complete` decide them one by one (the compiled loop's blocks);
        :meth:`block_taken` then moves on past the points the block reached."""
        return self._walk(times, commit=False)

    def _walk(self, times: np.ndarray, commit: bool) -> np.ndarray:
        if self.interval is None:
            return np.ones(times.size, dtype=bool)
        flags = np.zeros(times.size, dtype=bool)
        saved = self._next
        for k, t in enumerate(times.tolist()):
            if self.due(t):
                flags[k] = True
                self._next = self._start_time + (math.floor((t - self._start_time + self._slack)
                                                            / self.interval) + 1) * self.interval
        if not commit:
            self._next = saved
        return flags

    def record_block(self, times: np.ndarray, outputs: np.ndarray, extra: np.ndarray, due: np.ndarray) -> None:
        """The rows of a block of steps: ``times[k]``, ``outputs[k, index]`` and ``extra[k]`` where ``due[k]``.

        ``outputs`` holds the coupling's output vector after each step, ``extra`` the providers'
        column values (the energy monitor's residual of each step); written as :meth:`record` writes
        row by row, with the same flushes.
        """
        rows = np.flatnonzero(due)
        if not rows.size:
            return
        table = np.empty((rows.size, 1 + len(self.names)))
        table[:, 0] = times[rows]
        stop = 1 + len(self.names) - extra.shape[1]
        selected = outputs[rows]
        table[:, 1:stop] = selected if self.index is None else selected[:, self.index]
        table[:, stop:] = extra[rows]
        start = 0
        while start < rows.size:
            take = min(self.chunk - self._count, rows.size - start)
            self._rows[self._count:self._count + take] = table[start:start + take]
            self._count += take
            start += take
            self._flush_when_due()

    @property
    def takes_blocks(self) -> bool:  # type: ignore[override]
        """Blocks of steps where every column provider gives its columns for a block (``column_block()``)."""
        return all(callable(getattr(p, "column_block", None)) for p in self.providers)

    def block_taken(self, execution: Observable, block: Block) -> None:
        """The rows of the block's accepted points that are due by this recorder's own interval (for the run's
        recorder the points :meth:`rows_due` chose before the block, whose recorded-only outputs were read)."""
        times = block.times[1:]
        due = self._walk(times, commit=True)
        if len(self.providers) == 1:
            extra = self.providers[0].column_block()
        else:
            extra = np.hstack([np.asarray(p.column_block(), dtype=float).reshape(times.size, -1)
                               for p in self.providers]) if self.providers else np.zeros((times.size, 0))
        self.record_block(times, block.outputs, extra, due)

    def finished(self, execution: Observable, status: str, error: str | None) -> None:
        table_end = self.last_time
        extra = execution.final_metadata()
        self.finish(status, error=error, counters=extra.pop("counters"), end_time=table_end, **extra)

    @property
    def last_time(self) -> float | None:
        """The time of the last row recorded (s), ``None`` before the first."""
        with self.lock:
            if self._count:
                return float(self._rows[self._count - 1, 0])
            return float(self._blocks[-1][-1, 0]) if self._blocks else None

    # ------------------------------------------------------------------ files
    def start(self, metadata: dict[str, Any]) -> None:
        """Open the files and write the first metadata (status ``running``).

        Raises
        ------
        RecordingError
            If the folder cannot be created or written (a file in the way, no permission).
        """
        self.metadata = dict(metadata, status="running", signals_file=SIGNALS_FILE, record_interval=self.interval,
                             pid=os.getpid(), host=socket.gethostname())
        self._first_metadata = dict(self.metadata)
        if self.out_dir is None:
            return
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            # binary, with our own byte count: a failed write is cut back to the last whole row
            # (text-mode tell() is slow and keeps decoder snapshots alive)
            self._file = open(self.out_dir / SIGNALS_FILE, "wb")
            header = (",".join(["time"] + self.names) + "\n").encode("utf-8")
            self._file.write(header)
            self._file.flush()
            self._written = len(header)
            self._digest = hashlib.sha256(header)
            opened = os.fstat(self._file.fileno())
            self._identity = (opened.st_dev, opened.st_ino)
            self._write_metadata()
        except OSError as error:
            if self._file is not None:
                file, self._file = self._file, None
                try:
                    file.close()  # retries the failed write, and fails again: nothing more to save
                except OSError:
                    pass
            raise RecordingError(f"cannot write the results to {self.out_dir}: "
                                 f"{error.strerror or error} ({getattr(error, 'filename', None) or self.out_dir})") \
                from None

    def record(self, time: float, values: np.ndarray, index: np.ndarray | None = None,
               extra: np.ndarray | None = None) -> None:
        """Add one row: ``values`` (or ``values[index]``), then ``extra``, in the order of ``names``."""
        # (no lock: the row is whole before it is counted, and only the counted rows are read by flush_stale)
        row = self._rows[self._count]
        row[0] = time
        stop = len(self.names) + 1 - (0 if extra is None else len(extra))
        if index is None:
            row[1:stop] = values
        else:
            values.take(index, out=row[1:stop], mode="clip")  # clip: valid indices (no check, once a row)
        if extra is not None:
            row[stop:] = extra
        self._count += 1
        self._flush_when_due()

    def _flush_when_due(self) -> None:
        """Flush when the buffer is full, or a second (``flush_interval``) has passed since the last write."""
        if self._count == self.chunk or self._deferred is not None or (
                self._file is not None and _time.monotonic() - self._last_flush >= self.flush_interval):
            self.flush()

    def flush_stale(self, timeout: float = 0.1) -> None:
        """From another thread: write the buffered rows if none were written for :attr:`flush_interval`
        (the stepping thread is inside a step that does not return).

        It only reads the rows counted so far (the stepping thread may be adding one) and writes
        them to the file, which the stepping thread's next flush then skips. A failure is raised
        by that flush, as its own would be.
        """
        if not self.lock.acquire(timeout=timeout):
            return
        try:
            count = self._count
            if self._file is not None and count > self._on_disk and \
                    _time.monotonic() - self._last_flush >= self.flush_interval:
                self._last_flush = _time.monotonic()
                block, self._on_disk = self._rows[self._on_disk:count].copy(), count
                try:
                    self._write(block)
                except RecordingError as error:
                    self._deferred = error
        finally:
            self.lock.release()

    def flush(self) -> None:
        """Move buffered rows to memory and disk.

        Raises
        ------
        RecordingError
            If the write fails; the file is cut back to its last whole row.
        """
        with self.lock:
            self._flush()

    def _flush(self) -> None:
        if self._deferred is not None:  # found by flush_stale: the stepping thread's run ends with it
            error, self._deferred = self._deferred, None
            raise error
        self._last_flush = _time.monotonic()
        if not self._count:
            return
        block = self._rows[:self._count].copy()
        self._count = 0
        written, self._on_disk = self._on_disk, 0
        self._blocks.append(block)
        if self.keep is not None:  # keep the last `keep` seconds (and the newest block) in memory
            while len(self._blocks) > 1 and self._blocks[0][-1, 0] < block[-1, 0] - self.keep:
                self._dropped += len(self._blocks.pop(0))
        if written < block.shape[0]:
            self._write(block[written:])

    def _write(self, block: np.ndarray) -> None:
        """Append rows to ``signals.csv`` (the lock held)."""
        if self._file is not None:
            # what np.savetxt(fmt="%.17g", delimiter=",") writes, without its text/bytes probing, whose
            # caught exceptions keep frames (and these buffers) alive until the cyclic GC runs
            row = ",".join(["%.17g"] * block.shape[1]) + "\n"
            data = "".join([row % tuple(values) for values in block.tolist()]).encode("ascii")
            try:
                self._file.write(data)
                self._file.flush()
                self._written += len(data)
                self._digest.update(data)
            except OSError as error:
                self._cut_back(self._written)
                raise RecordingError(f"cannot write the results to {self.out_dir / SIGNALS_FILE}: "
                                     f"{error.strerror or error}; the file holds the rows before t = "
                                     f"{block[0, 0]:.9g} s") from None
            self._check_in_place()

    #: Set when the results folder was found removed or replaced: the run then writes nothing more into it.
    _folder_lost = False

    def _check_in_place(self) -> None:
        """The file written is still ``signals.csv`` in the results folder (not removed, moved or replaced).

        Raises
        ------
        RecordingError
            It is not (the file is closed, and nothing at that path is touched: it may be another run's).
        """
        try:
            found = os.stat(self.out_dir / SIGNALS_FILE)
        except OSError:
            found = None
        if found is None or (found.st_dev, found.st_ino) != self._identity:
            self._digest = None
            self._folder_lost = True  # what is at that path now is not this run's: write nothing more there
            file, self._file = self._file, None
            if file is not None:
                try:
                    file.close()
                except OSError:
                    pass
            raise RecordingError(f"cannot write the results to {self.out_dir / SIGNALS_FILE}: the results folder "
                                 f"{self.out_dir} was removed or replaced during the run")

    def _cut_back(self, position: int) -> None:
        """After a failed write: drop the torn row (truncate to ``position``) and close the file."""
        self._digest = None
        file, self._file = self._file, None
        try:
            file.close()
        except OSError:
            pass
        try:
            found = os.stat(self.out_dir / SIGNALS_FILE)
            if (found.st_dev, found.st_ino) == self._identity:  # never another run's file at the same path
                os.truncate(self.out_dir / SIGNALS_FILE, position)
        except OSError:  # gone, or a device that cannot be truncated: nothing more to do
            pass

    def finish(self, status: str, **extra: Any) -> None:
        """Flush, close and write the final metadata with ``status`` and ``extra`` entries.

        A write that fails here (the run's own failure may be the full disk) is recorded in
        the metadata's ``error`` where that can still be written, never raised over the
        error that ended the run.
        """
        with self.lock:
            self._finish(status, extra)

    def _finish(self, status: str, extra: dict[str, Any]) -> None:
        problems = []
        try:
            self._flush()
        except RecordingError as error:
            problems.append(str(error))
        if self._file is not None:
            try:
                self._file.close()
                self._check_in_place()
            except OSError as error:
                self._digest = None
                problems.append(f"cannot write the results to {self.out_dir / SIGNALS_FILE}: "
                                f"{error.strerror or error}")
            except RecordingError as error:
                problems.append(str(error))
            self._file = None
        self.metadata.update(extra, status=status)
        if self._digest is not None and not problems:
            self.metadata["files"] = {SIGNALS_FILE: {"size": self._written, "sha256": self._digest.hexdigest()}}
        if problems:
            self.metadata["status"] = "failed"
            self.metadata["error"] = "; ".join(filter(None, [self.metadata.get("error"), *problems]))
        if self.out_dir is not None and not self._folder_lost:
            try:
                self._write_metadata()
            except OSError as error:  # the folder is gone or the disk is full: the signals file is consistent anyway
                # a started recorder's run went well, but must not pass as completed (one never started: as before)
                if status == "completed" and not problems and self._identity is not None:
                    problems.append(str(error))  # names the file
                    self.metadata.update(status="failed", error=problems[0])
                    self._write_metadata_in_place()
        if problems and status == "completed":
            raise RecordingError(problems[0])

    def _write_metadata(self) -> None:
        write_atomic(self.out_dir / METADATA_FILE, json.dumps(self.metadata, indent=2, default=str) + "\n")

    def _write_metadata_in_place(self) -> None:
        """Status ``failed`` over the first ``metadata.json`` where a new file could not be written (a full disk):
        the first metadata with the error, compact, only if it fits in the bytes the file already has."""
        path = self.out_dir / METADATA_FILE
        text = (json.dumps(dict(self._first_metadata, status="failed", error=self.metadata["error"]),
                           default=str) + "\n").encode("utf-8")
        try:
            if len(text) > path.stat().st_size:
                return
            with open(path, "r+b") as stream:
                stream.write(text)
                stream.truncate(len(text))
        except OSError:
            pass

    def table(self) -> np.ndarray:
        """The rows in memory, ``(K, 1 + len(names))``: all of them, or with ``keep`` those of the last ``keep`` s."""
        blocks = self._blocks + ([self._rows[:self._count]] if self._count else [])
        table = np.vstack(blocks) if blocks else np.empty((0, 1 + len(self.names)))
        if self.keep is not None and len(table):
            first = int(np.searchsorted(table[:, 0], table[-1, 0] - self.keep * (1 + 1e-12), side="left"))
            self._trimmed = first
            table = table[first:]
        return table

    @property
    def complete(self) -> bool:
        """Whether every recorded row is in :meth:`table`."""
        return self._dropped == 0 and getattr(self, "_trimmed", 0) == 0
