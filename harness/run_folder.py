"""A run folder owned by one writer, and a finished run never overwritten: :class:`RunFolder`.

``DIR/<scenario>/<run-id>/`` is claimed with an exclusive ``fcntl.flock`` on the lock file
``DIR/<scenario>/.<run-id>.lock`` beside it, held for the run's life (the kernel drops it when the
process ends, so a killed run never blocks a later one); a second writer is refused with
:class:`FolderBusyError` (exit 2) naming the holder's process, host and start time. A run into a
folder that holds a finished (``completed``, undamaged) run is written into the sibling
``.<run-id>.rerun/`` and swapped in only when it has finished: until then the finished files stay
as they were; a re-run that does not finish leaves its rows in ``.<run-id>.rerun/``.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, IO

from railcosim.cosim.results import METADATA_FILE, file_record, verify_files, write_atomic

from .scenario import ScenarioError

__all__ = ["RunFolder", "FolderBusyError", "claimed", "lock_path", "record_finished"]


class FolderBusyError(ScenarioError):
    """Another process is writing the same run folder (the message names it)."""


def lock_path(folder: Path) -> Path:
    """The lock file of a run folder: ``.<name>.lock`` beside it (it survives the folder's swap)."""
    return folder.parent / f".{folder.name}.lock"


def _holder(path: Path) -> str:
    """Who holds the lock (as it wrote into the lock file), for the refusal message."""
    try:
        holder = json.loads(path.read_text(encoding="utf-8"))
        return f"process {holder['pid']} on {holder['host']}, started {holder['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (it has not said which yet)"


class RunFolder:
    """The claim on one run folder for one run (a context manager).

    Parameters
    ----------
    folder : path
        The run folder, ``DIR/<scenario>/<run-id>/``.

    Attributes
    ----------
    folder : Path
        The run folder.
    target : Path
        Where this run writes: ``folder``, or ``.<run-id>.rerun/`` beside it when ``folder``
        holds a finished run.
    rerun : bool
        Whether ``target`` is the re-run folder (swapped in by :meth:`commit`).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.rerun_folder = self.folder.parent / f".{self.folder.name}.rerun"
        self.old_folder = self.folder.parent / f".{self.folder.name}.old"
        self.target = self.folder
        self.rerun = False
        self._lock: IO[str] | None = None

    def __enter__(self) -> "RunFolder":
        self.acquire()
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.release()

    def acquire(self) -> None:
        """Take the lock (or refuse), put back a swap cut short, and choose where this run writes.

        Raises
        ------
        FolderBusyError
            Another process holds the folder.
        OSError
            The lock file cannot be created.
        """
        self.folder.parent.mkdir(parents=True, exist_ok=True)
        path = lock_path(self.folder)
        stream = open(path, "a+", encoding="utf-8")
        try:
            fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            stream.close()
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FolderBusyError(f"{self.folder} is being written by {_holder(path)}; wait for it to end "
                                      "or give another --out") from None
            raise
        self._lock = stream
        stream.seek(0)
        stream.truncate()
        stream.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "folder": str(self.folder)}))
        stream.flush()
        if not self.folder.exists() and self.old_folder.is_dir():  # killed between the two renames of a swap
            os.replace(self.old_folder, self.folder)
        shutil.rmtree(self.old_folder, ignore_errors=True)
        shutil.rmtree(self.rerun_folder, ignore_errors=True)  # a re-run that did not finish (we hold the lock)
        if finished(self.folder):
            self.rerun, self.target = True, self.rerun_folder

    def commit(self) -> None:
        """The run has finished: a re-run takes the finished run's place (the old one is removed)."""
        if not self.rerun:
            return
        os.replace(self.folder, self.old_folder)
        os.replace(self.rerun_folder, self.folder)
        shutil.rmtree(self.old_folder, ignore_errors=True)
        self.rerun, self.target = False, self.folder

    def release(self) -> None:
        """Give up the lock (the lock file stays: removing it would let two writers lock two files)."""
        if self._lock is not None:
            stream, self._lock = self._lock, None
            stream.close()


@contextmanager
def claimed(folder: str | Path) -> Iterator[RunFolder]:
    """Claim ``folder`` for one run (:class:`RunFolder`): write into the claim's ``target``; a block that ends
    normally commits it (a re-run takes the finished run's place).

    An interrupted re-run (``KeyboardInterrupt``) leaves the finished run as it was; the error then
    names the re-run's folder (``partial_results``) and says the finished run is kept
    (``resume_note``), for the command line's message. An error leaves the target uncommitted.

    Raises
    ------
    FolderBusyError
        Another process holds the folder (exit 2, naming it).
    """
    with RunFolder(folder) as claim:
        try:
            yield claim
        except KeyboardInterrupt as error:
            if claim.rerun:  # the finished run stays; the re-run's rows so far are beside it
                error.partial_results = claim.target  # type: ignore[attr-defined]
                error.resume_note = f" (the finished run in {claim.folder} is kept)"  # type: ignore[attr-defined]
            raise
        claim.commit()


def finished(folder: Path) -> bool:
    """Whether ``folder`` holds a completed run whose result files match the sizes and hashes recorded for them."""
    try:
        metadata: dict[str, Any] = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(metadata, dict) and metadata.get("status") == "completed" and not verify_files(folder, metadata)


def record_finished(folder: Path, names: list[str], **entries: Any) -> None:
    """Write the ``metadata.json`` of a run that wrote only the files ``names`` (a reference): ``completed``,
    ``entries``, and each file's size and sha256 (``files``), so that :func:`finished` and
    ``railcosim info`` check them as a co-simulation's."""
    metadata = {"status": "completed", **entries, "files": {name: file_record(folder / name) for name in names}}
    write_atomic(folder / METADATA_FILE, json.dumps(metadata, indent=2) + "\n")
