"""Independent cases, resumable: each finished case's result is one JSON file, read back instead of redone.

:func:`map_jobs` runs jobs in worker processes (:mod:`railcosim.harness.workers`) or on a Dask
cluster; :func:`finished_result` reads a result file only when it is whole and names the same
case, :func:`write_result` writes one so that a kill never leaves half a file. ``railcosim sweep``
and the random-track studies share them.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from .cluster import DEFAULT_WORKER_TIMEOUT, map_on_cluster
from .workers import map_in_workers, map_longest_first

__all__ = ["map_jobs", "finished_result", "write_result"]

Job = TypeVar("Job")
Result = TypeVar("Result")


def map_jobs(function: Callable[[Job], Result], jobs: list[Job], *, workers: int | None = None,
             scheduler: str | None = None, costs: list[float] | None = None,
             progress: Callable[[float, float], None] | None = None,
             worker_timeout: float = DEFAULT_WORKER_TIMEOUT,
             note: Callable[[str], None] | None = None) -> list[Result]:
    """``[function(job) for job in jobs]`` in worker processes, or on the Dask scheduler at ``scheduler``.

    Parameters
    ----------
    function : callable
        A top-level function (pickled by name), as are the jobs and results.
    jobs : list
        One call each.
    workers : int, optional
        Worker processes (default one per core; 1: in this process). Not used with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``).
    costs : list of float, optional
        Expected cost of each job: the costliest start first (:func:`~railcosim.harness.workers.map_longest_first`).
    progress : callable(done, total), optional
        Called after each finished job.
    worker_timeout : float
        With ``scheduler``: seconds the cluster may have no worker (or its scheduler not answer)
        before the call stops with :class:`~railcosim.harness.cluster.WorkersLost`.
    note : callable(str), optional
        With ``scheduler``: told when the cluster waits for a worker, and when workers come or leave.

    Returns
    -------
    list
        The results in the order of ``jobs``.

    Raises
    ------
    railcosim.harness.cluster.WorkersLost
        On a cluster: no worker for ``worker_timeout`` seconds, or a case lost with its worker too often
        (:func:`~railcosim.harness.cluster.map_on_cluster`).
    KeyboardInterrupt
        Interrupted: no job goes on, in worker processes or on the cluster.
    """
    if scheduler:
        return map_on_cluster(function, jobs, scheduler, worker_timeout=worker_timeout, progress=progress, note=note)
    if costs is not None:
        return map_longest_first(function, jobs, costs, workers=workers, progress=progress)
    return map_in_workers(function, jobs, workers=workers, progress=progress)


def finished_result(path: str | Path, keys: Iterable[str], match: Mapping[str, Any]) -> dict[str, Any] | None:
    """The result stored in ``path`` by an earlier, finished case; ``None`` if there is none to trust.

    Parameters
    ----------
    path : path
        The case's JSON file.
    keys : iterable of str
        Keys every whole result has (a result cut short, or of an older format, lacks some).
    match : mapping
        Values the result must hold to be this case's (e.g. the run id, or every setting of the case).

    Returns
    -------
    dict or None
        The result, or ``None`` when the file is missing, unreadable, damaged, or another case's.
    """
    try:
        result = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):  # missing, or cut short by a kill while it was written
        return None
    if not isinstance(result, dict) or any(key not in result for key in keys) \
            or any(result.get(key) != value for key, value in match.items()):
        return None
    return result


def write_result(path: str | Path, result: Mapping[str, Any]) -> None:
    """Write ``result`` as JSON to ``path`` whole or not at all (a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            json.dump(dict(result), stream, indent=2)
            stream.write("\n")
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
