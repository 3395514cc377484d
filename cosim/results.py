"""A run's results: :class:`CosimResult`, and the results folder (its files, how its run ended, its signals).

Rows: one at the start and, with a recording interval (scenario key ``record.interval``), one
at the first accepted point at or after each multiple of it from the start and one at the last
point; without, one at every accepted point. A folder whose ``metadata.json`` still says
``"running"`` while that process is gone belongs to a run that was killed (:func:`run_status`).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import socket
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from .counters import Counters
from .errors import CosimError
from .processes import process_alive

__all__ = ["CosimResult", "SIGNALS_FILE", "METADATA_FILE", "package_versions", "run_status", "load_signals",
           "file_record", "record_files", "verify_files", "write_atomic"]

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


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all: a temporary file beside it, renamed into place.

    Raises
    ------
    OSError
        The write failed (a full disk, a folder gone); the message names ``path``, and no
        temporary file is left.
    """
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    try:
        temporary.write_text(text, encoding="utf-8")
        os.replace(temporary, path)
    except OSError as error:
        try:
            temporary.unlink()
        except OSError:
            pass
        raise OSError(error.errno, f"cannot write {path}: {error.strerror or error}") from None


def file_record(path: str | Path) -> dict[str, Any]:
    """``{"size": bytes, "sha256": hex}`` of a file, as ``metadata.json`` records its result files."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as stream:
        while chunk := stream.read(1 << 20):
            digest.update(chunk)
            size += len(chunk)
    return {"size": size, "sha256": digest.hexdigest()}


def record_files(folder: str | Path, names: list[str]) -> None:
    """Add the size and hash of the files ``names`` of ``folder`` to its ``metadata.json`` (``files``)."""
    path = Path(folder) / METADATA_FILE
    metadata = json.loads(path.read_text(encoding="utf-8"))
    files = dict(metadata.get("files") or {})
    files.update({name: file_record(Path(folder) / name) for name in names})
    metadata["files"] = files
    write_atomic(path, json.dumps(metadata, indent=2, default=str) + "\n")


def verify_files(folder: str | Path, metadata: dict[str, Any]) -> list[str]:
    """What is wrong with the result files ``metadata["files"]`` records (empty: every one as recorded)."""
    problems = []
    files = metadata.get("files") or {}
    if not isinstance(files, dict):
        return [f"{METADATA_FILE} has a malformed 'files' entry"]
    for name, expected in files.items():
        path = Path(folder) / name
        try:
            found = file_record(path)
        except OSError as error:
            problems.append(f"{name} is missing or unreadable ({error.strerror or error})")
            continue
        if not isinstance(expected, dict):
            problems.append(f"{name} has a malformed record in {METADATA_FILE}")
        elif found["size"] != expected.get("size"):
            problems.append(f"{name} is damaged: {found['size']} bytes, {expected.get('size')} recorded")
        elif found["sha256"] != expected.get("sha256"):
            problems.append(f"{name} is damaged: its sha256 is not the one recorded")
    return problems




def run_status(folder: str | Path) -> dict[str, Any]:
    """How the run whose results are in ``folder`` ended, from its ``metadata.json``.

    Returns ``{"status": ..., "finished": bool, "message": str, "damaged": list of str}``; a status
    ``"running"`` whose process is gone (same host) is reported as not finished: the run was killed;
    a result file whose size or sha256 is not the one ``metadata.json`` records (``files``) makes
    the run not finished, and ``damaged`` says which.
    """
    path = Path(folder) / METADATA_FILE
    try:
        metadata = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {"status": None, "finished": False, "message": f"{path} does not exist: no run recorded here",
                "damaged": []}
    except (OSError, ValueError) as error:
        return {"status": None, "finished": False, "message": f"{path} is unreadable: {error}", "damaged": []}
    if not isinstance(metadata, dict):
        return {"status": None, "finished": False, "message": f"{path} is not a run's metadata", "damaged": []}
    status = metadata.get("status")
    if status != "running":
        damaged = verify_files(folder, metadata)
        if damaged:
            return {"status": status, "finished": False, "damaged": damaged,
                    "message": f"the run ended as {status!r}, but its results are damaged: {'; '.join(damaged)}"}
        return {"status": status, "finished": True, "damaged": [], "message": f"the run ended as {status!r}"
                + (f": {metadata['error']}" if metadata.get("error") else "")}
    pid, host = metadata.get("pid"), metadata.get("host")
    if host == socket.gethostname() and isinstance(pid, int) and not process_alive(pid):
        return {"status": status, "finished": False, "damaged": [],
                "message": f"the run did not finish: its process {pid} is gone (killed?); the rows in "
                           f"{SIGNALS_FILE} are what it recorded up to about a second before"}
    return {"status": status, "finished": False, "damaged": [],
            "message": f"the run is still going (process {pid} on {host})"}


def load_signals(folder: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time and every recorded signal of a results folder's ``signals.csv`` (the whole run)."""
    path = Path(folder) / SIGNALS_FILE
    with open(path, encoding="utf-8") as stream:
        names = stream.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return table[:, 0].copy(), {name: table[:, k].copy() for k, name in enumerate(names) if k > 0}


@dataclass
class CosimResult:
    """Signals, counters and metadata of a co-simulation run.

    Attributes
    ----------
    time : ndarray (K,)
    signals : dict of str -> ndarray (K,)
        Every recorded ``instance.variable``.
    counters : Counters
    metadata : dict
        What ``metadata.json`` holds.
    bond_residuals : dict of str -> float
        Integrated energy residual per power bond (J).
    status : str
        ``"completed"`` (only completed results are returned; failures raise).
    out_dir : Path or None
    complete : bool
        Whether ``time`` and ``signals`` hold the whole run; a run with ``keep`` holds its last
        ``keep`` seconds in memory (:meth:`load` reads the rest from ``out_dir``).
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    counters: Counters
    metadata: dict[str, Any]
    bond_residuals: dict[str, float] = field(default_factory=dict)
    status: str = "completed"
    out_dir: Path | None = None
    complete: bool = True

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def load(self) -> "CosimResult":
        """The same result with every row read back from ``signals.csv`` (for a run with ``keep``)."""
        if self.complete:
            return self
        if self.out_dir is None:
            raise CosimError("this result has no results folder to load the whole run from")
        time, signals = load_signals(self.out_dir)
        return CosimResult(time, signals, self.counters, self.metadata, self.bond_residuals, self.status,
                           self.out_dir, True)
