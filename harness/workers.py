"""Independent jobs (co-simulations) in worker processes that never outlive their parent.

Threads would not help: every pythonfmu call takes the GIL. Workers end with their parent
(killed or interrupted), and an interrupted parent stops them and leaves no process behind.
"""

from __future__ import annotations

import ctypes
import functools
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

__all__ = ["map_in_workers", "map_longest_first", "end_with_parent", "run_job", "exit_interrupted", "INTERRUPTED_EXIT"]

#: Exit status of a process ended by an interruption (SIGINT or SIGTERM): 128 + SIGINT, as shells report Ctrl-C.
INTERRUPTED_EXIT = 130
#: Seconds an interrupted worker gets to stop at a step boundary and write its results before it is killed.
_WORKER_GRACE = 10.0
#: ``prctl`` option: the signal a process gets when its parent ends (linux/prctl.h).
_PR_SET_PDEATHSIG = 1

#: Per worker process: the parent's pid and whether a job is running (read by the signal handler).
_worker_state: dict[str, Any] = {}

Job = TypeVar("Job")
Result = TypeVar("Result")


def _end_worker(signum: int, frame: Any) -> None:
    """A worker's SIGTERM/SIGINT handler outside the co-simulation loop (which has its own while it runs)."""
    _worker_state["signalled"] = True  # whatever the job's code makes of the exception, no further job starts
    if _worker_state.get("in_job"):
        raise KeyboardInterrupt  # the job's code records how it ended; the wrapper then ends the worker
    _exit_interrupted()  # idle, waiting for a job: nothing to save, and no traceback from the pool's loop


def _watch_parent(parent: int) -> None:
    """Fallback where prctl is not available: poll the parent's pid and end the worker when it changes."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)


def _worker_started(parent: int, stopping: Any = None) -> None:
    """Initializer of the worker processes: they end when their parent ends, however it ends.

    ``stopping`` is the parent's ``multiprocessing.Event``, set when it stops the workers: a
    worker that finishes a job at that moment does not start a queued one.
    """
    _worker_state["parent"] = parent
    _worker_state["stopping"] = stopping
    # one BLAS thread per worker (the workers are the parallelism; see cosim.run.single_threaded_blas)
    from ..cosim.run import single_threaded_blas

    _worker_state["blas"] = single_threaded_blas()
    from ..cosim.compiled.crash import enable_crash_reports

    enable_crash_reports()  # a crash inside an FMU names the call on stderr, as in a command-line run
    end_with_parent(parent)


def end_with_parent(parent: int, *, watch: bool = False) -> None:
    """Make this process stop its job and end when its parent process ``parent`` ends, however it ends.

    SIGTERM and SIGINT raise ``KeyboardInterrupt`` in a job (a co-simulation then saves what it
    computed, status ``interrupted``) and end the process at once between jobs; the parent's
    death sends SIGTERM (``prctl(PR_SET_PDEATHSIG)`` on Linux, else a thread polling the
    parent's pid). ``watch`` starts the polling thread in any case: the kernel's signal follows
    the parent's *thread*, which is not enough for a parent with a pool of threads. Jobs run
    through :func:`run_job` (or the pool's own wrapper) so that the handler knows one is running.
    """
    signal.signal(signal.SIGTERM, _end_worker)
    signal.signal(signal.SIGINT, _end_worker)  # Ctrl-C reaches the whole process group; the parent decides
    watched = False
    if sys.platform.startswith("linux"):
        try:  # the kernel sends SIGTERM when the parent dies, even by SIGKILL
            watched = ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
        except (OSError, AttributeError):
            watched = False
    if os.getppid() != parent:  # the parent died before prctl took effect
        _exit_interrupted()
    if watch or not watched:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()


def run_job(function: Callable[[Job], Result], job: Job) -> Result:
    """``function(job)`` in a process set up by :func:`end_with_parent`: a signal now interrupts the job.

    Raises
    ------
    KeyboardInterrupt
        SIGTERM or SIGINT arrived during the job (also when the job's own code turned it into
        another error, as pythonfmu does inside an FMU call): the caller ends the process with
        :func:`exit_interrupted` once it has reported the job.
    """
    _worker_state["in_job"] = True
    try:
        result = function(job)
    except KeyboardInterrupt:
        _worker_state["signalled"] = True
        raise
    except BaseException:
        if _worker_state.get("signalled"):
            raise KeyboardInterrupt("interrupted by a signal") from None
        raise
    finally:
        _worker_state["in_job"] = False
    if _worker_state.get("signalled"):
        raise KeyboardInterrupt("interrupted by a signal")
    return result


def exit_interrupted() -> None:
    """End an interrupted process at once with status 130 (``os._exit``: no FMU library destructors), its FMU
    folders removed."""
    _exit_interrupted()


def _in_worker(function: Callable[[Job], Result], job: Job) -> Result:
    """Run one job in a worker; an interrupted job ends the worker, so that it starts no queued job."""
    stopping = _worker_state.get("stopping")
    if os.getppid() != _worker_state.get("parent", os.getppid()) or _worker_state.get("signalled") \
            or (stopping is not None and stopping.is_set()):
        _exit_interrupted()  # the parent is gone, or this worker or all of them were told to stop
    _worker_state["in_job"] = True
    try:
        result = function(job)
    except KeyboardInterrupt:
        _worker_state["signalled"] = True
    except BaseException:
        # a signal that reached FMU code during loading (pythonfmu turns the KeyboardInterrupt into an FMI
        # error) comes back as an ordinary failure: the worker must still not go on to a queued job
        if not _worker_state.get("signalled"):
            raise
    else:
        if not _worker_state.get("signalled"):
            return result
    finally:
        _worker_state["in_job"] = False
    sys.stdout.flush()
    sys.stderr.flush()
    _exit_interrupted()  # the job has written what it had; _exit skips the FMU libraries' destructors
    raise AssertionError("unreachable: _exit_interrupted ends the process")


def _stop_workers(pool: ProcessPoolExecutor, stopping: Any) -> None:
    """Interrupt the running jobs (SIGTERM: they stop at a step boundary and save), then make sure no worker is left."""
    stopping.set()  # jobs already handed to the pool's queue must not start either
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()  # SIGTERM (a process that has ended meanwhile is skipped)
    deadline = time.monotonic() + _WORKER_GRACE
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()


def _pool_context() -> multiprocessing.context.BaseContext:
    """Fork on Linux (the workers' parent is this process, which prctl and the pid check rely on); else the default."""
    if sys.platform.startswith("linux"):
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context()


def _exit_interrupted() -> None:
    """End an interrupted worker at once (``os._exit`` skips the FMU libraries' destructors), its FMU folders removed."""
    from railcosim.cosim.fmi import remove_extracted_folders

    try:
        remove_extracted_folders()  # os._exit skips atexit, which would do this
    finally:
        os._exit(INTERRUPTED_EXIT)


def map_longest_first(function: Callable[[Job], Result], jobs: list[Job], costs: list[float],
                      workers: int | None = None, progress: Callable[[float, float], None] | None = None) -> list[Result]:
    """:func:`map_in_workers` with the costliest jobs started first; results in the order of ``jobs``.

    Starting the long runs first keeps a worker from being left alone with one at the end.
    """
    order = sorted(range(len(jobs)), key=lambda k: -costs[k])
    results: list[Any] = [None] * len(jobs)
    for k, result in zip(order, map_in_workers(function, [jobs[k] for k in order], workers=workers,
                                               progress=progress), strict=True):
        results[k] = result
    return results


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
    KeyboardInterrupt
        On SIGINT (or a SIGTERM handler that raises it): queued jobs are cancelled, running
        ones are interrupted (SIGTERM to their worker; a co-simulation saves what it computed
        with status ``interrupted``) and every worker has ended when this is raised.
    RuntimeError
        A worker process died (killed, out of memory); finished jobs keep their results on disk.
    ValueError
        ``workers`` < 1.

    Notes
    -----
    Worker processes end with their parent: on Linux through ``prctl(PR_SET_PDEATHSIG,
    SIGTERM)`` (also when the parent is killed with SIGKILL), elsewhere by watching the
    parent's pid; a worker checks the pid again before each job.
    """
    jobs = list(jobs)
    total = len(jobs)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    count = min(total, workers or os.cpu_count() or 1)
    if count <= 1:
        results = []
        for done, job in enumerate(jobs, start=1):
            results.append(function(job))
            if progress:
                progress(done, total)
        return results
    context = _pool_context()
    stopping = context.Event()
    pool = ProcessPoolExecutor(max_workers=count, mp_context=context, initializer=_worker_started,
                               initargs=(os.getpid(), stopping))
    try:
        futures = [pool.submit(functools.partial(_in_worker, function), job) for job in jobs]
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=futures.index):  # of two failures, the earlier job's
                error = future.exception()
                if isinstance(error, BrokenProcessPool):
                    raise RuntimeError("a worker process ended unexpectedly (killed, or out of memory?); the jobs "
                                       "that finished are kept, the others did not run") from None
                if error is not None:
                    pool.shutdown(cancel_futures=True)  # don't start the remaining jobs after a failure
                    raise error
            if progress:
                progress(total - len(pending), total)
        pool.shutdown()
        return [future.result() for future in futures]
    except BaseException:  # interrupted (or failed): no worker may outlive this call, nor start a queued job
        _stop_workers(pool, stopping)
        raise
