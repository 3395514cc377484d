"""A case's own process on a Dask worker, so that a cancelled case stops and a crashing one is reported.

A Dask worker runs its tasks in threads, where a co-simulation cannot be interrupted (signals
reach only the main thread) and cancelling a future does not stop the thread. So each worker
thread hands its cases to a process of its own, :class:`CaseHost` (``python -m
railcosim.harness.case_host``, started once per thread and kept for the next case): the case runs
in that process's main thread, where SIGTERM stops a co-simulation at its next communication
point with its rows saved and status ``interrupted``. The host ends with its worker (killed or
not) and stops its case when the task is cancelled.

Requests and replies are pickles, each preceded by its length, on the host's stdin and on a
copy of its stdout (its own ``print`` goes to stderr, with the worker's log).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import Any

from .workers import INTERRUPTED_EXIT, end_with_parent, exit_interrupted, run_job

__all__ = ["CaseHost", "CaseCancelled", "host_for_thread", "HOST_GRACE"]

#: Seconds a host gets to stop its case at a step boundary and save it, after SIGTERM, before it is killed.
HOST_GRACE = 10.0
#: Seconds between two looks at whether the waiting task was cancelled.
_POLL = 0.1
_HEADER = struct.Struct("!Q")

_hosts: dict[int, "CaseHost"] = {}
_hosts_lock = threading.Lock()


class CaseCancelled(Exception):
    """The task was cancelled (by its client, or because the client left) and its case was stopped."""


def _send(fd: int, value: Any) -> None:
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, size: int) -> bytes | None:
    chunks, left = [], size
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None  # the other side has gone
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _receive(fd: int) -> Any:
    """The next pickled value on ``fd``; ``None`` at end of file (the other process ended)."""
    header = _read_exactly(fd, _HEADER.size)
    data = None if header is None else _read_exactly(fd, _HEADER.unpack(header)[0])
    return None if data is None else pickle.loads(data)


class CaseHost:
    """A process of this worker thread's own that runs one case at a time (see the module's docstring)."""

    def __init__(self) -> None:
        self.process = subprocess.Popen([sys.executable, "-m", "railcosim.harness.case_host"],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.process.poll() is None

    def run(self, function: Callable[[Any], Any], job: Any, cancelled: Callable[[], bool]) -> Any:
        """``function(job)`` in the host; stops it (SIGTERM) as soon as ``cancelled()`` says so.

        Raises
        ------
        CaseCancelled
            ``cancelled()`` became true; the case was stopped (saved as interrupted) and the host has ended.
        RuntimeError
            The host ended during the case (a crash in an FMU, out of memory, a signal), or was
            interrupted by a signal that was not this task's doing.
        Exception
            What ``function`` raised.
        """
        assert self.process.stdin is not None and self.process.stdout is not None
        try:
            _send(self.process.stdin.fileno(), (function, job))
        except BrokenPipeError:
            pass  # the host ended meanwhile: reported below
        stdout = self.process.stdout.fileno()
        while not select.select([stdout], [], [], _POLL)[0]:
            if cancelled():
                self.stop()
                raise CaseCancelled("the case was cancelled; its process was stopped")
        reply = _receive(stdout)
        if reply is None:
            status = self.process.wait()
            how = f"signal {signal.Signals(-status).name}" if status < 0 else f"status {status}"
            raise RuntimeError(f"the case's process on the Dask worker ended with {how} during the case (a crash "
                               "in an FMU, or out of memory?)")
        kind, value = reply
        if kind == "result":
            return value
        if kind == "interrupted":
            self.process.wait()
            raise RuntimeError(f"the case was interrupted on the Dask worker ({value}); what it computed is saved")
        raise value

    def stop(self) -> None:
        """SIGTERM to the host (its case saves what it computed), SIGKILL after :data:`HOST_GRACE` seconds."""
        if self.alive():
            self.process.terminate()
            try:
                self.process.wait(HOST_GRACE)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for stream in (self.process.stdin, self.process.stdout):
            if stream is not None:
                stream.close()


def host_for_thread() -> CaseHost:
    """This thread's :class:`CaseHost`, started if it has none or its last one ended."""
    ident = threading.get_ident()
    with _hosts_lock:
        host = _hosts.get(ident)
        if host is None or not host.alive():
            if host is not None:
                host.stop()  # ended (a crash, or interrupted): only its pipes are left to close
            host = _hosts[ident] = CaseHost()
        return host


def _serve() -> int:
    """The host's loop: one request, one reply, until the worker closes the pipe (or the host is interrupted)."""
    requests, replies = os.dup(0), os.dup(1)
    os.dup2(2, 1)  # anything a case prints goes to the worker's log, not into the replies
    quiet = os.open(os.devnull, os.O_RDONLY)
    os.dup2(quiet, 0)
    os.close(quiet)
    # the worker's threads come and go: poll its pid as well as asking the kernel (which follows the thread)
    end_with_parent(os.getppid(), watch=True)
    from railcosim.cosim.compiled.crash import enable_crash_reports
    from railcosim.cosim.run import single_threaded_blas

    enable_crash_reports()  # a crash inside an FMU names the call in the worker's log, as in a command-line run

    with single_threaded_blas():  # the worker's threads are the parallelism
        while True:
            request = _receive(requests)
            if request is None:
                return 0
            function, job = request
            interrupted = False
            try:
                reply: tuple[str, Any] = ("result", run_job(function, job))
            except KeyboardInterrupt as error:
                reply, interrupted = ("interrupted", str(error) or "interrupted"), True
            except Exception as error:  # the case's own failure: the task raises it
                reply = ("error", error)
            try:
                _send(replies, reply)
            except (pickle.PicklingError, TypeError, AttributeError):
                _send(replies, ("error", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}")))
            except BrokenPipeError:
                interrupted = True  # nobody waits for this host any more
            if interrupted:
                sys.stdout.flush()
                sys.stderr.flush()
                exit_interrupted()
    return INTERRUPTED_EXIT  # unreachable: exit_interrupted ends the process


if __name__ == "__main__":
    sys.exit(_serve())
