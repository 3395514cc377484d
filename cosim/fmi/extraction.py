"""The folders archives (FMUs, SSPs) are extracted into: bounded extraction, owners, and clean-up.

* **Bounded.** :func:`extract_members` writes only the members asked for, refuses one that would
  extract to more than :data:`MAX_EXTRACTED_BYTES` or that is compressed more than
  :data:`MAX_RATIO` times (above :data:`RATIO_FLOOR`), and stops a member whose data outgrows
  what its header says (:class:`~railcosim.cosim.errors.UnsafeArchiveError`, naming the archive
  and the member).
* **Owned.** A folder is ``railcosim-fmu-<pid>-*`` or ``railcosim-ssp-<pid>-*`` in the temp
  folder, and its process holds an ``fcntl.flock`` on ``.railcosim-owner`` in it while it lives.
* **Cleaned up.** A process-wide registry of the folders this process made: each is deleted by
  its model (:meth:`~railcosim.cosim.fmi.FmuModel.remove`) or its ``with`` block
  (:func:`temporary_folder`), or at the latest when the interpreter exits, also in
  multiprocessing's forked workers; only the process that made a folder deletes it. What a
  process killed by a signal or a crash left is removed by the next process that extracts
  (:func:`clear_dead_folders`): only folders whose process is gone and whose lock is free.
"""

from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
import threading
import zipfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path, PurePosixPath
from typing import IO

try:
    import fcntl
except ImportError:  # not POSIX: folders are owned by the pid in their name alone
    fcntl = None  # type: ignore[assignment]

from ..errors import UnsafeArchiveError
from ..processes import process_alive

__all__ = ["MAX_EXTRACTED_BYTES", "MAX_RATIO", "RATIO_FLOOR", "archive_problems", "clear_dead_folders",
           "delete_folder", "extract_members", "make_folder", "new_folder", "register_folder",
           "remove_extracted_folders", "temporary_folder"]

#: The most one archive may extract (the members used of an SSP, or a whole FMU), bytes.
MAX_EXTRACTED_BYTES = 2 * 1024 ** 3
#: The largest ratio of a member's size to its compressed size ...
MAX_RATIO = 200
#: ... for a member larger than this (bytes): a small file of repeated text is harmless at any ratio.
RATIO_FLOOR = 1 << 20

_KINDS = ("fmu", "ssp")
# tempfile's random suffixes are [a-z0-9_]: a folder of an older railcosim (no pid) never matches
_OWNED = re.compile(r"railcosim-(?:fmu|ssp)-([0-9]+)-[a-z0-9_]+")
_OWNER_FILE = ".railcosim-owner"
# Every folder made through this module, with the id of the process that did: a forked child inherits this
# registry (and the atexit hooks) but must never delete its parent's folders.
_EXTRACTED: dict[str, int] = {}
_LOCKS: dict[str, IO[bytes]] = {}  # folder -> the open owner file whose flock says the folder is in use
_EXTRACTED_LOCK = threading.Lock()
_CLEARED: list[int] = []  # the process ids that have cleared dead processes' folders (once per process)


# ---------------------------------------------------------------------------------------------- bounded extraction
def _member_problem(info: zipfile.ZipInfo, label: str) -> str | None:
    """Why ``info`` must not be extracted (its header's sizes), or ``None``."""
    size, packed = info.file_size, max(info.compress_size, 1)
    if size > MAX_EXTRACTED_BYTES:
        return (f"{label}: member {info.filename!r} would extract to {size} bytes, more than the limit of "
                f"{MAX_EXTRACTED_BYTES} bytes")
    if size > RATIO_FLOOR and size > MAX_RATIO * packed:
        return (f"{label}: member {info.filename!r} is compressed {size / packed:.0f} times ({packed} bytes to "
                f"{size}), more than the limit of {MAX_RATIO} (a zip bomb?); it is not extracted")
    return None


def archive_problems(archive: zipfile.ZipFile, label: str, names: Iterable[str] | None = None) -> list[str]:
    """What stops the members ``names`` (default: all) of ``archive`` from being extracted, from its listing.

    Parameters
    ----------
    archive : zipfile.ZipFile
    label : str
        The archive's name, for the messages.
    names : iterable of str, optional
        The members to extract (each must be in the archive).

    Returns
    -------
    list of str
        One message per member over :data:`MAX_EXTRACTED_BYTES` or :data:`MAX_RATIO`, and one if
        they add up to more than :data:`MAX_EXTRACTED_BYTES`, each naming the archive and the member.
    """
    infos = archive.infolist() if names is None else [archive.getinfo(name) for name in names]
    problems = [problem for problem in (_member_problem(info, label) for info in infos) if problem]
    total = sum(info.file_size for info in infos)
    if not problems and total > MAX_EXTRACTED_BYTES:
        largest = max(infos, key=lambda info: info.file_size)
        problems.append(f"{label}: its members would extract to {total} bytes together (the largest "
                        f"{largest.filename!r}), more than the limit of {MAX_EXTRACTED_BYTES} bytes")
    return problems


def _destination(target: Path, name: str, label: str) -> Path:
    """Where member ``name`` goes under ``target``; a name that would leave it is refused."""
    parts = PurePosixPath(name).parts
    if "\\" in name or ":" in name or name.startswith("/") or ".." in parts:
        raise UnsafeArchiveError(f"{label}: member {name!r} is not a relative path inside the archive")
    return target.joinpath(*[part for part in parts if part != "."])


def extract_members(path: str | Path, target: str | Path, names: Iterable[str] | None = None,
                    label: str | None = None) -> None:
    """Extract the members ``names`` (default: all) of the zip ``path`` into ``target``, within the limits.

    Parameters
    ----------
    path : path
        The archive.
    target : path
        An existing folder.
    names : iterable of str, optional
        The members to extract.
    label : str, optional
        The archive's name for the messages (default: its file name).

    Raises
    ------
    UnsafeArchiveError
        A member over the limits (:func:`archive_problems`, checked before anything is written,
        and again while writing: a member whose data outgrows its header is stopped there), or
        whose name leaves ``target``. What was written is left in ``target`` (the caller's folder
        to remove).
    KeyError
        A name that is not a member.
    zipfile.BadZipFile, OSError
        A damaged archive, a full disk.
    """
    label = label or Path(path).name
    target = Path(target)
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist() if names is None else [archive.getinfo(name) for name in names]
        problems = archive_problems(archive, label, [info.filename for info in infos])
        if problems:
            raise UnsafeArchiveError(problems[0])
        total = 0
        for info in infos:
            destination = _destination(target, info.filename, label)
            if info.is_dir():
                destination.mkdir(parents=True, exist_ok=True)
                continue
            destination.parent.mkdir(parents=True, exist_ok=True)
            written = 0
            with archive.open(info) as source, open(destination, "wb") as sink:
                while chunk := source.read(1 << 20):
                    written += len(chunk)
                    total += len(chunk)
                    if written > info.file_size or total > MAX_EXTRACTED_BYTES:
                        raise UnsafeArchiveError(f"{label}: member {info.filename!r} holds more data than its header "
                                                 f"says ({info.file_size} bytes); it is not extracted")
                    sink.write(chunk)


# ---------------------------------------------------------------------------------------------- owned folders
def _lock(folder: Path) -> None:
    """Hold an exclusive flock on the folder's owner file for this process's life (or the folder's)."""
    if fcntl is None:
        return
    stream = open(folder / _OWNER_FILE, "wb")
    fcntl.flock(stream.fileno(), fcntl.LOCK_EX)  # a new file nobody else knows yet: never waits
    stream.write(str(os.getpid()).encode())
    stream.flush()
    with _EXTRACTED_LOCK:
        previous = _LOCKS.pop(str(folder), None)
        _LOCKS[str(folder)] = stream
    if previous is not None:
        previous.close()


def _in_use(folder: Path) -> bool:
    """Whether a live process holds the folder's owner file locked (in any pid namespace on this kernel)."""
    if fcntl is None:
        return False
    try:
        stream = open(folder / _OWNER_FILE, "rb")
    except OSError:  # no owner file (being made, or not ours): the pid decides
        return False
    with stream:
        try:
            fcntl.flock(stream.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
        return False


def clear_dead_folders(directory: str | Path | None = None) -> list[Path]:
    """Remove the extraction folders of processes that are gone (killed by a signal, crashed).

    A folder ``railcosim-fmu-<pid>-*`` or ``railcosim-ssp-<pid>-*`` is removed only when no
    process ``pid`` exists (a reused pid keeps it: never another live process's folder) and no
    process holds its owner file locked. Folders without a pid in their name (older railcosim
    versions) are left alone. Runs by itself once per process, at its first extraction.

    Parameters
    ----------
    directory : path, optional
        Where to look (default: the temp folder, ``TMPDIR``).

    Returns
    -------
    list of Path
        The folders removed.
    """
    root = Path(directory) if directory is not None else Path(tempfile.gettempdir())
    removed = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    for entry in entries:
        match = _OWNED.fullmatch(entry.name)
        if match is None or not entry.is_dir(follow_symlinks=False):
            continue
        pid = int(match[1])
        if pid == os.getpid() or process_alive(pid) or _in_use(Path(entry.path)):
            continue
        shutil.rmtree(entry.path, ignore_errors=True)
        removed.append(Path(entry.path))
    return removed


def new_folder(kind: str = "fmu") -> Path:
    """A new empty extraction folder ``railcosim-<kind>-<pid>-*`` in the temp folder, locked by this process.

    The first call in a process clears the folders dead processes left (:func:`clear_dead_folders`).
    The caller registers it (:func:`register_folder`) or removes it (:func:`delete_folder`).
    """
    if kind not in _KINDS:
        raise ValueError(f"kind {kind!r}: must be one of {', '.join(_KINDS)}")
    with _EXTRACTED_LOCK:
        first = os.getpid() not in _CLEARED
        _CLEARED.append(os.getpid())
    if first:
        clear_dead_folders()
    folder = Path(tempfile.mkdtemp(prefix=f"railcosim-{kind}-{os.getpid()}-"))
    _lock(folder)
    return folder


def make_folder(previous: Path | None) -> Path:
    """A new empty folder for an FMU's extraction: ``previous`` again if it can be made, else a fresh one."""
    if previous is not None:
        try:
            previous.mkdir()
            _lock(previous)
            return previous
        except OSError:  # taken meanwhile (or the temp folder moved): a fresh one
            pass
    return new_folder("fmu")


def register_folder(folder: str, owner: int) -> None:
    """Record ``folder``, made by process ``owner``, for deletion at exit."""
    with _EXTRACTED_LOCK:
        _EXTRACTED[folder] = owner


def delete_folder(folder: str, owner: int) -> None:
    """Delete an extraction folder if this process made it (safe to call twice, and from a forked child)."""
    name = Path(folder).name
    if owner != os.getpid() or not any(name.startswith(f"railcosim-{kind}-") for kind in _KINDS):
        return
    shutil.rmtree(folder, ignore_errors=True)
    with _EXTRACTED_LOCK:
        if _EXTRACTED.get(folder) == owner:
            del _EXTRACTED[folder]
        stream = _LOCKS.pop(folder, None)
    if stream is not None:
        stream.close()


@contextmanager
def temporary_folder(kind: str = "ssp") -> Iterator[Path]:
    """A new extraction folder (:func:`new_folder`), removed when the block ends however it ends
    (normally, by an error, ``KeyboardInterrupt`` or the SIGTERM the command line turns into one),
    and at the latest when the process exits."""
    folder = new_folder(kind)
    register_folder(str(folder), os.getpid())
    try:
        yield folder
    finally:
        delete_folder(str(folder), os.getpid())


def remove_extracted_folders() -> None:
    """Delete every folder this process made and has not removed yet.

    Runs by itself when the interpreter exits (``atexit``) and when a multiprocessing worker forked
    from it exits. Code that ends a process with ``os._exit`` (which skips both, e.g. an
    interrupted worker) calls it first. Only for the end of a process: the models' live instances
    are not asked (a model whose folder went extracts again if it is used after all).
    """
    with _EXTRACTED_LOCK:
        leftovers = list(_EXTRACTED.items())
    for folder, owner in leftovers:
        delete_folder(folder, owner)


atexit.register(remove_extracted_folders)


def _install_in_forked_child(_: object) -> None:
    # multiprocessing's forked workers (ProcessPoolExecutor on Linux) end with os._exit, which skips atexit; they
    # run multiprocessing's finalizers instead (the registry is cleared after the fork, so register again here).
    from multiprocessing import util
    util.Finalize(None, remove_extracted_folders, exitpriority=0)


class _ForkHook:
    """A weak-referenceable owner for multiprocessing's after-fork registry."""


_FORK_HOOK = _ForkHook()
try:
    from multiprocessing import util as _mp_util
    _mp_util.register_after_fork(_FORK_HOOK, _install_in_forked_child)
except ImportError:  # a Python without multiprocessing: nothing forks through it
    pass
