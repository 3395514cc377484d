"""Independent jobs on a Dask cluster that neither wait for ever nor go on after the caller stopped.

:func:`map_on_cluster` is the Dask side of :func:`railcosim.harness.cases.map_jobs`. It watches
the scheduler while it waits: with no worker for longer than ``worker_timeout`` seconds it stops
with :class:`WorkersLost` naming the scheduler (exit 1 on the command line); a case whose worker
is lost is started again by the scheduler on another worker (up to
``distributed.scheduler.allowed-failures`` times, then :class:`WorkersLost` names the case);
interrupted (Ctrl-C, SIGTERM) or failed, it cancels its futures and waits until the running
cases have stopped on the workers. Each case runs in a process of its worker thread's own
(:mod:`railcosim.harness.case_host`), which is what a cancelled case's stop needs.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

from .case_host import HOST_GRACE, CaseCancelled, host_for_thread

__all__ = ["map_on_cluster", "run_on_worker", "scheduler_problem", "failure_of", "WorkerWatch", "WorkersLost",
           "DEFAULT_WORKER_TIMEOUT"]

#: Seconds a cluster may have no worker before a sweep on it stops (``--worker-timeout``): long enough for
#: a worker to be restarted by its nanny or by hand, short enough that a lost cluster is noticed.
DEFAULT_WORKER_TIMEOUT = 60.0
#: Seconds between two looks at the futures and at the scheduler's workers.
_POLL = 0.25
#: States of a task on a worker while its thread still runs it.
_RUNNING = ("executing", "long-running", "cancelled", "resumed")
#: States of a worker that is shutting down (``distributed.core.Status`` names).
_CLOSING = ("closing", "closed", "failed", "stopping", "stopped")


class WorkersLost(RuntimeError):
    """The cluster had no worker for too long, its scheduler could not be reached, or a case killed its workers."""


def scheduler_problem(address: str) -> str | None:
    """What is wrong with a scheduler address (``tcp://host:port``) before anything connects; ``None`` if nothing."""
    try:
        from distributed.comm import get_address_host_port
    except ImportError:
        return "needs Dask: pip install 'railcosim[dask]'"
    try:
        get_address_host_port(address)
    except ValueError as error:
        return f"is not a scheduler address ({error}); expected e.g. tcp://127.0.0.1:8786"
    return None


def run_on_worker(function: Callable[[Any], Any], job: Any) -> Any:
    """The task a Dask worker runs: ``function(job)`` in this thread's case process, stopped when the task is
    cancelled (or its client left: :class:`~railcosim.harness.case_host.CaseCancelled`) or the worker shuts
    down (SIGTERM to the worker: ``distributed.Reschedule``, the scheduler starts the case on another worker)."""
    try:
        from distributed import get_worker

        worker = get_worker()
        key = worker.get_current_task()
    except (ImportError, ValueError):  # not on a worker (called directly): nothing can cancel it
        return host_for_thread().run(function, job, lambda: False)
    closing = False

    def cancelled() -> bool:
        nonlocal closing
        if getattr(worker.status, "name", "running") in _CLOSING:
            closing = True  # a closing worker would wait for the case to end, minutes maybe
            return True
        task = worker.state.tasks.get(key)
        return task is None or task.state in ("cancelled", "released", "forgotten")

    try:
        return host_for_thread().run(function, job, cancelled)
    except CaseCancelled:
        if closing:
            from distributed import Reschedule

            raise Reschedule() from None
        raise


def _still_running(keys: list[str], dask_worker: Any = None) -> list[str]:
    """Run on every worker (``Client.run``): which of ``keys`` a thread of this worker still runs."""
    tasks = dask_worker.state.tasks
    return [key for key in keys if key in tasks and tasks[key].state in _RUNNING]


class WorkerWatch:
    """The scheduler's workers seen from the client: progress notes, and the timeout when there are none."""

    def __init__(self, client: Any, address: str, timeout: float, note: Callable[[str], None] | None) -> None:
        self.client, self.address, self.timeout = client, address, timeout
        self.note = note or (lambda text: None)
        self.workers: int | None = None
        self.since: float | None = None  # when the cluster was last seen without a worker

    def _count(self) -> int | None:
        """Workers on the scheduler; ``None`` if it does not answer."""
        try:
            return len(self.client.nthreads())
        except (OSError, TimeoutError):
            return None

    def check(self, done: int, total: int) -> None:
        """Look at the workers; raise :class:`WorkersLost` after ``timeout`` seconds without one."""
        count = self._count()
        now = time.monotonic()
        if not count:
            if self.since is None:
                self.since = now
                why = "does not answer" if count is None else "has no worker"
                self.note(f"the Dask scheduler at {self.address} {why}: waiting up to {self.timeout:g} s for a "
                          f"worker (--worker-timeout); {done} of {total} cases done")
            elif now - self.since > self.timeout:
                why = "could not be reached" if count is None else "had no worker"
                raise WorkersLost(f"the Dask scheduler at {self.address} {why} for {now - self.since:.1f} s "
                                  f"(--worker-timeout {self.timeout:g}); {done} of {total} cases had finished (kept: "
                                  "the same command runs only the others), the rest were cancelled")
        elif self.since is not None:
            self.note(f"{count} Dask worker{'s' if count > 1 else ''} on {self.address}: going on")
            self.since = None
        elif self.workers is not None and count < self.workers:
            self.note(f"a Dask worker left {self.address} ({self.workers} -> {count}): the case it was running "
                      "starts again on another worker")
        if count is not None:
            self.workers = count


def failure_of(future: Any, index: int, address: str) -> BaseException:
    """The error of the failed future of case ``index`` (from 0): the case's own, or :class:`WorkersLost` naming the
    case when it was lost with its worker more often than the scheduler allows (``KilledWorker``)."""
    from distributed.scheduler import KilledWorker

    error = future.exception()
    if isinstance(error, KilledWorker):
        tries = getattr(error, "allowed_failures", None)
        if tries is None:  # older Dask: the client's setting, which is usually the scheduler's
            import dask

            tries = dask.config.get("distributed.scheduler.allowed-failures")
        return WorkersLost(f"case {index + 1} was lost with its Dask worker {tries + 1} times in a row on "
                           f"{address} (distributed.scheduler.allowed-failures = {tries}): does it kill its "
                           "worker (memory?)")
    return error


def _stop(client: Any, futures: list[Any]) -> None:
    """Cancel ``futures`` and wait (at most the case processes' grace) until no worker runs one of them."""
    try:
        client.cancel(futures)
        keys = [future.key for future in futures]
        deadline = time.monotonic() + HOST_GRACE + 1.0
        while time.monotonic() < deadline and any(client.run(_still_running, keys).values()):
            time.sleep(_POLL)
    except Exception:  # the scheduler or a worker is gone: the error that brought us here is what matters,
        pass  # and closing the client releases whatever the scheduler still holds for it


def map_on_cluster(function: Callable[[Any], Any], jobs: list[Any], scheduler: str, *,
                   worker_timeout: float = DEFAULT_WORKER_TIMEOUT,
                   progress: Callable[[float, float], None] | None = None,
                   note: Callable[[str], None] | None = None) -> list[Any]:
    """``[function(job) for job in jobs]`` on the Dask scheduler at ``scheduler``.

    Parameters
    ----------
    function : callable
        A top-level function (pickled by name), as are the jobs and the results; the workers
        must import this package and read and write the same paths.
    jobs : list
        One case each.
    scheduler : str
        The scheduler's address (``tcp://host:8786``).
    worker_timeout : float
        Seconds (> 0) the scheduler may have no worker, or not answer, before the call stops.
    progress : callable(done, total), optional
        Called after each finished case.
    note : callable(str), optional
        Told when the cluster has no worker and waits for one, when one comes, when one leaves.

    Returns
    -------
    list
        One result per job, in the order of ``jobs`` whatever order the workers finished them in.

    Raises
    ------
    WorkersLost
        No worker (or no answer) for ``worker_timeout`` seconds, the scheduler unreachable at the
        start, or a case lost with its worker more often than the scheduler allows.
    KeyboardInterrupt
        Interrupted: the futures are cancelled and the running cases stopped (saved as
        interrupted) before this is raised.
    Exception
        The first error of a case (the others are cancelled).
    """
    from distributed import Client

    try:
        client = Client(scheduler, timeout=worker_timeout)
    except (OSError, TimeoutError) as error:
        raise WorkersLost(f"could not reach the Dask scheduler at {scheduler} within {worker_timeout:g} s "
                          f"(--worker-timeout): {error}") from None
    with client:
        futures = client.map(functools.partial(run_on_worker, function), jobs, pure=False)
        results: list[Any] = [None] * len(jobs)
        pending = dict(enumerate(futures))
        watch = WorkerWatch(client, scheduler, worker_timeout, note)
        try:
            while pending:
                ended = sorted(index for index, future in pending.items() if future.done())
                for index in ended:
                    future = pending.pop(index)
                    if future.status == "error":
                        raise failure_of(future, index, scheduler)
                    if future.status == "cancelled":
                        done = len(jobs) - len(pending) - 1
                        why = ("the connection to it was lost" if client.status != "running"
                               else "it was cancelled by another client, or the scheduler restarted")
                        raise WorkersLost(f"case {index + 1} did not finish on the Dask scheduler at {scheduler}: "
                                          f"{why}; {done} of {len(jobs)} cases had finished (kept: the same "
                                          "command runs only the others)")
                    results[index] = future.result()
                if ended and progress:
                    progress(len(jobs) - len(pending), len(jobs))
                if pending:
                    watch.check(len(jobs) - len(pending), len(jobs))
                    time.sleep(_POLL)
        except BaseException:  # interrupted, timed out or failed: the cluster must not go on with these cases
            _stop(client, futures)
            raise
    return results

