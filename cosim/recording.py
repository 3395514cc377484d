"""Recording of a co-simulation (an observer): signals streamed to CSV, metadata to JSON, both while it runs.

``signals.csv`` has the header ``time,instance.variable,...`` and one row per communication
point, every number written with 17 significant digits (so two identical runs give
byte-identical files). Rows are flushed to disk every ``chunk`` rows and at the end, so a
run that fails keeps everything up to the failure. ``metadata.json`` is written when the run
starts (status ``"running"``) and rewritten when it ends (``"completed"``, ``"failed"`` with
the error, or ``"interrupted"``).
"""

from __future__ import annotations

import json
import os
import platform
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .observers import Observer

if TYPE_CHECKING:  # pragma: no cover
    from .run import CoSimulation

__all__ = ["Recorder", "package_versions", "SIGNALS_FILE", "METADATA_FILE"]

SIGNALS_FILE = "signals.csv"
METADATA_FILE = "metadata.json"


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on."""
    versions = {"python": platform.python_version()}
    for name in ("railcosim", "numpy", "scipy", "fmpy", "pythonfmu"):
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _atomic_write(path: Path, text: str) -> None:
    temporary = path.with_suffix(path.suffix + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, path)


class Recorder(Observer):
    """Keeps the recorded signals in memory and, with ``out_dir``, streams them to disk.

    As an observer of a run it records one row at the start and one per accepted
    communication point: ``time``, the outputs at ``index`` in the coupling's output vector,
    then the values of every column provider (objects with ``column_names`` and
    ``column_values()``, such as the energy monitor); at the end it writes the final metadata.

    Parameters
    ----------
    names : list of str
        Recorded signal names (``instance.variable``), after ``time``.
    out_dir : path or None
        Folder for ``signals.csv`` and ``metadata.json`` (created); ``None`` records in memory only.
    chunk : int
        Rows buffered before a write.
    index : array of int, optional
        Positions of the recorded outputs in ``simulation.coupling.Y`` (observer use).
    providers : list, optional
        Column providers recorded after the outputs (observer use); their ``column_names``
        must end ``names``.
    """

    def __init__(self, names: list[str], out_dir: str | Path | None = None, chunk: int = 2000,
                 index: np.ndarray | None = None, providers: list[Any] | None = None) -> None:
        self.names = list(names)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.chunk = chunk
        self.index = index
        self.providers = list(providers or [])
        self._rows = np.empty((chunk, 1 + len(names)))
        self._count = 0
        self._blocks: list[np.ndarray] = []
        self._file = None
        self.metadata: dict[str, Any] = {}

    # ------------------------------------------------------------------ observer hooks
    def _extra(self) -> np.ndarray | None:
        if not self.providers:
            return None
        values = [np.asarray(p.column_values(), dtype=float) for p in self.providers]
        return values[0] if len(values) == 1 else np.concatenate(values)

    def initialized(self, simulation: "CoSimulation") -> None:
        self.record(simulation.system.experiment.start, simulation.coupling.Y, self.index, self._extra())

    def step_complete(self, simulation: "CoSimulation", t: float, h: float) -> None:
        self.record(t, simulation.coupling.Y, self.index, self._extra())

    def finished(self, simulation: "CoSimulation", status: str, error: str | None) -> None:
        table_end = self._rows[self._count - 1, 0] if self._count else (self._blocks[-1][-1, 0] if self._blocks
                                                                          else None)
        extra = simulation.final_metadata()
        self.finish(status, error=error, counters=extra.pop("counters"),
                    end_time=None if table_end is None else float(table_end), **extra)

    def start(self, metadata: dict[str, Any]) -> None:
        """Open the files and write the first metadata (status ``running``)."""
        self.metadata = dict(metadata, status="running", signals_file=SIGNALS_FILE)
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._file = open(self.out_dir / SIGNALS_FILE, "w", encoding="utf-8", newline="\n")
            self._file.write(",".join(["time"] + self.names) + "\n")
            self._file.flush()
            self._write_metadata()

    def record(self, time: float, values: np.ndarray, index: np.ndarray | None = None,
               extra: np.ndarray | None = None) -> None:
        """Add one row: ``values`` (or ``values[index]``), then ``extra``, in the order of ``names``."""
        row = self._rows[self._count]
        row[0] = time
        stop = len(self.names) + 1 - (0 if extra is None else len(extra))
        if index is None:
            row[1:stop] = values
        else:
            np.take(values, index, out=row[1:stop])
        if extra is not None:
            row[stop:] = extra
        self._count += 1
        if self._count == self.chunk:
            self.flush()

    def flush(self) -> None:
        """Move buffered rows to memory and disk."""
        if not self._count:
            return
        block = self._rows[:self._count].copy()
        self._blocks.append(block)
        if self._file is not None:
            np.savetxt(self._file, block, fmt="%.17g", delimiter=",")
            self._file.flush()
        self._count = 0

    def finish(self, status: str, **extra: Any) -> None:
        """Flush, close and write the final metadata with ``status`` and ``extra`` entries."""
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None
        self.metadata.update(extra, status=status)
        if self.out_dir is not None:
            self._write_metadata()

    def _write_metadata(self) -> None:
        _atomic_write(self.out_dir / METADATA_FILE, json.dumps(self.metadata, indent=2, default=str) + "\n")

    def table(self) -> np.ndarray:
        """All rows recorded so far, ``(K, 1 + len(names))``."""
        blocks = self._blocks + ([self._rows[:self._count]] if self._count else [])
        return np.vstack(blocks) if blocks else np.empty((0, 1 + len(self.names)))

