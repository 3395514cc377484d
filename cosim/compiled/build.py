"""Finding the C compiler, compiling ``loop.c`` (and ``crash.c``) once per source and compiler, and caching them."""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import warnings
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .structures import DOUBLE_P, PlanC

__all__ = ["find_compiler", "compiled_library", "crash_library"]

_FLAGS = ("-O2", "-std=gnu11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
_LIBRARY: Any = None  # the loaded library, or the reason it cannot be had (str)
_CRASH_LIBRARY: Any = None  # the same for the crash report's library


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set (``None`` if it names no executable), else the first of
    ``cc``, ``gcc``, ``clang`` on the PATH."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"])
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _cache_folders() -> list[Path]:
    """Where the compiled loop may be kept, in order: ``$RAILCOSIM_CACHE``, else
    ``$XDG_CACHE_HOME/railcosim``, else ``~/.cache/railcosim``; then a folder of this user's in the
    temporary folder."""
    folders = []
    if os.environ.get("RAILCOSIM_CACHE"):
        folders.append(Path(os.environ["RAILCOSIM_CACHE"]))
    else:
        try:
            base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
            folders.append(Path(base) / "railcosim")
        except RuntimeError:  # no HOME and no passwd entry: only the temporary folder
            pass
    folders.append(Path(tempfile.gettempdir()) / f"railcosim-{os.getuid()}")
    return folders


def _private(path: Path) -> bool:
    """Whether ``path`` belongs to this user and nobody else may write to it (a library loaded from
    it runs in this process: another user's file in a shared folder must not be taken)."""
    info = path.stat()
    return info.st_uid == os.getuid() and not info.st_mode & 0o022


def _record_of(target: Path) -> Path:
    """The file beside ``target`` that holds its size and SHA-256 as built (JSON)."""
    return target.with_suffix(".json")


def _digest(path: Path) -> tuple[int, str]:
    """``(size in bytes, SHA-256 hex digest)`` of a file's contents."""
    data = path.read_bytes()
    return len(data), hashlib.sha256(data).hexdigest()


def _damage(target: Path) -> str | None:
    """Why the cached ``target`` is not what was built (a truncated or replaced file, no record); ``None``: it is.

    Read before the library is loaded: a truncated library maps pages beyond the end of the file,
    and touching them ends the process with SIGBUS, with no message.
    """
    record = _record_of(target)
    try:
        expected = json.loads(record.read_text())
        size, sha256 = int(expected["size"]), str(expected["sha256"])
    except FileNotFoundError:
        return f"{target} has no record of its size and hash ({record.name})"
    except (OSError, ValueError, KeyError, TypeError) as error:
        return f"{target}'s record {record.name} cannot be read ({error})"
    actual_size, actual_sha256 = _digest(target)
    if actual_size != size:
        return f"{target} is {actual_size} bytes, {size} as built (truncated or replaced)"
    if actual_sha256 != sha256:
        return f"{target}'s SHA-256 differs from the one recorded when it was built (changed or replaced)"
    return None


@dataclass(frozen=True)
class _Source:
    """A C source compiled into the cache: its file, the library's name stem and what declares its functions."""

    path: Path
    stem: str
    declare: Callable[[Any], None]
    what: str  # for messages


def _load(path: Path, source: _Source) -> Any:
    """The library at ``path`` loaded and declared; raises _BuildError when it lacks one of its functions."""
    library = ctypes.PyDLL(str(path))  # PyDLL: the GIL stays held during the call
    released = ctypes.CDLL(str(path))
    try:
        source.declare(library)
        source.declare(released)
    except AttributeError as error:  # a valid library, but not this one (ctypes names the symbol)
        raise _BuildError(f"{path} lacks the {source.what}'s functions ({error})") from None
    library.released = released
    return library


def _compile(compiler: str, folder: Path, key: str, target: Path, source: _Source) -> Any:
    """Compile the library under a temporary name, load it from there, record its size and hash, and
    rename it to ``target``; returns the loaded library. Raises OSError or _BuildError.

    The process loads the very file it compiled and measured; the renames are atomic, so a process
    building it at the same time (sweep workers) never sees a half-written file or record.
    """
    partial = folder / f".{source.stem}-{key}.{os.getpid()}.so"
    record = _record_of(target)
    partial_record = partial.with_suffix(".json")
    try:
        done = subprocess.run([compiler, *_FLAGS, "-o", str(partial), str(source.path), "-lm"],
                              capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise _BuildError(f"the C compiler {compiler} failed on {source.path.name} in {folder}: "
                              f"{done.stderr.strip()[:500]}")
        size, sha256 = _digest(partial)
        library = _load(partial, source)
        partial_record.write_text(json.dumps({"size": size, "sha256": sha256}))
        os.replace(partial_record, record)  # the record first: the library it describes follows at once
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
        partial_record.unlink(missing_ok=True)
    return library


def _build(compiler: str, folder: Path, key: str, source: _Source) -> tuple[Any, str | None]:
    """The library of ``folder``, loaded: the cached one where it is whole, else compiled there.

    Returns ``(library, why it was rebuilt or None)``; raises OSError or _BuildError.
    """
    target = folder / f"{source.stem}-{key}.so"
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not _private(folder):
        raise OSError(f"{folder} is not private to this user")
    damage = None
    if target.is_file():
        if not _private(target):
            raise OSError(f"{target} is not private to this user")
        damage = _damage(target)
        if damage is None:
            try:
                return _load(target, source), None
            except _BuildError as error:  # its hash was right: the record was made for a wrong file
                damage = str(error)
    try:
        return _compile(compiler, folder, key, target, source), damage
    except (OSError, subprocess.SubprocessError, _BuildError) as error:
        if damage is None:
            raise
        raise _BuildError(f"the cached {source.what} could not be verified ({damage}) and rebuilding it in "
                          f"{folder} failed: {error}") from None


class _BuildError(RuntimeError):
    """The compiler failed (in one folder: a read-only one fails this way too), or its library is not the one."""


def _declare(library: Any) -> None:
    """The argument and result types of the loop library's functions."""
    library.railcosim_run_block.argtypes = [ctypes.POINTER(PlanC), ctypes.c_int64, ctypes.POINTER(ctypes.c_int64)]
    library.railcosim_run_block.restype = ctypes.c_int
    library.railcosim_gemv.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                       DOUBLE_P, DOUBLE_P, DOUBLE_P]
    library.railcosim_gemv.restype = None
    library.railcosim_gemv_rows.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                            DOUBLE_P, ctypes.c_int64, DOUBLE_P, DOUBLE_P]
    library.railcosim_gemv_rows.restype = None


def _declare_crash(library: Any) -> None:
    """The argument and result types of the crash report library's function."""
    library.railcosim_crash_install.argtypes = [ctypes.c_void_p]
    library.railcosim_crash_install.restype = ctypes.c_int


_LOOP = _Source(Path(__file__).with_name("loop.c"), "loop", _declare, "compiled loop")
_CRASH = _Source(Path(__file__).with_name("crash.c"), "crash", _declare_crash, "crash report")


def _cached(source: _Source) -> Any:
    """``source``'s library, loaded from the first cache folder that has or builds it; a ``str`` saying why not."""
    compiler = find_compiler()
    if compiler is None:
        return "no C compiler (cc, gcc or clang; or $CC) on the PATH"
    key = hashlib.sha256(source.path.read_bytes() + compiler.encode() + " ".join(_FLAGS).encode()).hexdigest()[:16]
    reasons = []
    for folder in _cache_folders():
        try:
            library, damage = _build(compiler, folder, key, source)
        except (OSError, subprocess.SubprocessError, _BuildError) as error:
            reasons.append(str(error) if isinstance(error, _BuildError) else
                           f"cannot build or load the {source.what} in {folder}: {error}")
            continue
        if damage is not None:
            warnings.warn(f"the {source.what}'s cached library could not be verified ({damage}); rebuilt it",
                          RuntimeWarning, stacklevel=3)
        return library
    return "; ".join(reasons)


def compiled_library() -> Any:
    """The loaded loop library (``ctypes.PyDLL``), compiled on first use; a ``str`` saying why not.

    The library's name carries a hash of the source, the compiler and the flags, so an edited
    ``loop.c`` or another compiler builds anew; it is written under a temporary name and renamed,
    so processes building it at once (sweep workers) never load a half-written file. Its size and
    SHA-256 are recorded beside it when it is built and checked before a later process loads it,
    and its functions after: a truncated, replaced or unrecorded library is rebuilt (with a
    ``RuntimeWarning`` saying why), and where that fails too the reason is returned. A folder
    that cannot be written, or that is not private to this user, is passed over for the next
    (:func:`_cache_folders`). ``library.released`` is the same library through ``ctypes.CDLL``,
    whose calls release the GIL.
    """
    global _LIBRARY
    if _LIBRARY is None:
        _LIBRARY = _cached(_LOOP)
    return _LIBRARY


def crash_library() -> Any:
    """The crash report's library (crash.c), cached and verified as :func:`compiled_library`'s; a ``str``
    saying why it cannot be had."""
    global _CRASH_LIBRARY
    if _CRASH_LIBRARY is None:
        _CRASH_LIBRARY = _cached(_CRASH)
    return _CRASH_LIBRARY
