"""A case's own process (what a Dask worker thread hands its cases to): results, errors, crashes, cancellation.

The functions are the standard library's (the host imports them by name), so no cluster is needed.
"""

from __future__ import annotations

import math
import signal
import time

import pytest

from railcosim.harness.case_host import CaseCancelled, CaseHost


@pytest.fixture
def host():
    host = CaseHost()
    yield host
    host.stop()


def test_a_host_runs_cases_one_after_the_other_and_reports_their_errors(host) -> None:
    assert host.run(math.sqrt, 6.25, lambda: False) == 2.5
    with pytest.raises(ValueError, match="math domain error"):  # the case's own error, raised again here
        host.run(math.sqrt, -1.0, lambda: False)
    pid = host.process.pid
    assert host.run(math.fabs, -3.0, lambda: False) == 3.0
    assert host.alive() and host.process.pid == pid  # one process for every case of its thread


def test_a_case_that_crashes_its_process_is_reported_naming_the_signal(host) -> None:
    with pytest.raises(RuntimeError, match="ended with signal SIGSEGV during the case"):
        host.run(signal.raise_signal, signal.SIGSEGV, lambda: False)
    assert not host.alive()


def test_a_cancelled_case_is_stopped_by_sigterm_at_once(host) -> None:
    assert host.run(math.sqrt, 1.0, lambda: False) == 1.0  # started and serving
    asked = time.monotonic() + 0.3
    started = time.monotonic()
    with pytest.raises(CaseCancelled):
        host.run(time.sleep, 60.0, lambda: time.monotonic() > asked)
    # SIGTERM interrupts the sleep at once: the poll (0.1 s) and the process's exit, not the grace of 10 s
    assert time.monotonic() - started < 3.0
    assert not host.alive() and host.process.returncode == 130
