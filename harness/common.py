"""Small helpers the harness modules share: dotted keys, deep merges, worker processes, figures.

* :func:`toml_value`, :func:`nested` and :func:`merge` turn ``KEY=VALUE`` overrides
  (``master.step=1e-3``) into scenario data and lay them over a scenario (``--set``,
  ``--vary``, the command's own flags);
* :func:`map_in_workers` runs independent jobs (co-simulations) in worker processes: threads
  would not help, every pythonfmu call takes the GIL;
* :func:`save_figure` writes a matplotlib figure as the reproduction and study plots want it.
"""

from __future__ import annotations

import copy
import os
import tomllib
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["nested", "merge", "toml_value", "map_in_workers", "save_figure"]

Job = TypeVar("Job")
Result = TypeVar("Result")


def nested(key: str, value: Any) -> dict[str, Any]:
    """A dotted key and its value as nested tables.

    Parameters
    ----------
    key : str
        Dotted scenario key, e.g. ``"vehicle.unit_defaults.harvesting_coefficient"``.
    value : object
        The value of the last part.

    Returns
    -------
    dict
        ``nested("a.b.c", 1) == {"a": {"b": {"c": 1}}}``.
    """
    result: Any = value
    for part in reversed(key.split(".")):
        result = {part: result}
    return result


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``override`` laid over ``base``, table by table.

    Parameters
    ----------
    base, override : mapping
        Nested tables (scenario data). Neither is modified.

    Returns
    -------
    dict
        A deep copy of ``base`` in which every key of ``override`` replaces the value of
        ``base``, except that a table laid over a table is merged into it (so
        ``master.step=1e-3`` keeps the scenario's ``master.algorithm``).
    """
    merged = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def toml_value(text: str) -> Any:
    """The value of ``KEY=VALUE`` text: TOML (``1e-3``, ``"jacobi"``, ``[1, 2]``), or a bare word as a string.

    Parameters
    ----------
    text : str
        The text after ``=`` (surrounding blanks are ignored).

    Returns
    -------
    object
        ``toml_value("1e-3") == 0.001``, ``toml_value("jacobi") == "jacobi"``.
    """
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word (quotes are a nuisance on a command line)


def map_in_workers(function: Callable[[Job], Result], jobs: Iterable[Job], workers: int | None = None,
                   progress: Callable[[float, float], None] | None = None) -> list[Result]:
    """``[function(job) for job in jobs]``, computed in worker processes.

    Parameters
    ----------
    function : callable
        A top-level function (worker processes pickle it by name), as are its jobs and results.
    jobs : iterable
        The arguments, one call each.
    workers : int, optional
        Worker processes (default: one per core, never more than jobs). With 1, or a single
        job, everything runs in this process: no start-up cost and plain tracebacks.
    progress : callable(done, total), optional
        Called after every finished job (in the order they finish), e.g. a
        :class:`~railcosim.harness.progress.ProgressBar`.

    Returns
    -------
    list
        The results in the order of ``jobs``, whatever order they finished in.

    Raises
    ------
    Exception
        The first error a job raised; jobs that had not started are cancelled.
    """
    jobs = list(jobs)
    total = len(jobs)
    count = min(total, workers or os.cpu_count() or 1)
    if count <= 1:
        results = []
        for done, job in enumerate(jobs, start=1):
            results.append(function(job))
            if progress:
                progress(done, total)
        return results
    with ProcessPoolExecutor(max_workers=count) as pool:
        futures = [pool.submit(function, job) for job in jobs]
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=futures.index):  # of two failures, the earlier job's
                error = future.exception()
                if error is not None:
                    pool.shutdown(cancel_futures=True)  # don't start the remaining jobs after a failure
                    raise error
            if progress:
                progress(total - len(pending), total)
        return [future.result() for future in futures]


def save_figure(figure: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write and close a matplotlib figure.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        The figure; it is closed afterwards (also if writing fails), so loops that draw many
        plots do not keep them all in memory.
    path : path
        Output file; its format follows the suffix (``.png``). Missing folders are created.
    dpi : int
        Resolution (110: readable plots of a few hundred kB).

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        figure.tight_layout()
        figure.savefig(path, dpi=dpi)
    finally:
        plt.close(figure)
    return path
