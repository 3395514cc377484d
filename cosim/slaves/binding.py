"""What a slave hands the compiled loop so that it can make the slave's per-step calls itself.

A slave that the compiled loop (:mod:`railcosim.cosim.compiled`) can step offers one of these
through :meth:`~railcosim.cosim.slaves.protocol.Slave.compiled_binding`: an FMU its raw FMI
functions and the buffers its per-step calls use, an in-process slave the description of its
step arithmetic. The loop binds once per run and reads nothing else of the slave.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import FmuError

__all__ = ["OutputReader", "FmuBinding", "InProcessBinding", "LinearSteps", "SourceSteps"]


@dataclass(frozen=True)
class OutputReader:
    """One ``fmi2GetReal`` of some outputs: ``size`` values by ``references`` into ``values``.

    ``values`` lies in the master's output array where the outputs are consecutive; otherwise it is
    ``buffer``'s memory, scattered to the output array at ``positions`` (slave output positions)
    after the call.
    """

    size: int
    references: Any
    values: Any
    buffer: np.ndarray | None
    positions: np.ndarray | None


@dataclass(frozen=True)
class FmuBinding:
    """The per-step FMI calls of an FMU slave, as :class:`~railcosim.cosim.slaves.fmu.FmuSlave` makes them.

    Attributes
    ----------
    component : Any
        The FMU instance's ``fmi2Component``.
    set_real, get_real, do_step : ctypes function
        ``fmi2SetReal``, ``fmi2GetReal``, ``fmi2DoStep``.
    inputs : tuple of RealBatch
        ``fmi2SetReal`` batches over the master's input array by companion level (values; with
        rates; with second derivatives), or the values alone (one batch) with ``set_derivatives``.
    set_derivatives : ctypes function or None
        ``fmi2SetRealInputDerivatives`` for an FMU that interpolates its inputs.
    derivatives : tuple of DerivativeBatch
        The derivative batches of order 1 and 2 (with ``set_derivatives``).
    readers : tuple of OutputReader
        After a step, and at a recording point.
    holds_gil : bool
        Whether the FMU's functions take the GIL themselves (pythonfmu's).
    held_level : callable() -> int
        The companions the FMU may hold non-zero now (before a block's first push).
    resume : callable(held_level, time)
        Tells the slave where the loop left it (after a block).
    fail : callable(function, status, time)
        Raises the slave's :class:`~railcosim.cosim.errors.FmuError` for a failed call at ``time``.
    call_slot : int
        The instance's slot in the record of running FMU calls (:mod:`railcosim.cosim.fmi.calls`), which
        the crash report reads.
    """

    component: Any
    set_real: Any
    get_real: Any
    do_step: Any
    inputs: tuple[Any, ...]
    set_derivatives: Any
    derivatives: tuple[Any, ...]
    readers: tuple[OutputReader, OutputReader]
    holds_gil: bool
    held_level: Callable[[], int]
    resume: Callable[[int, float], None]
    fail: Callable[[str, int, float], None]
    call_slot: int = 0


@dataclass(frozen=True)
class LinearSteps:
    """An in-process slave whose step is one product by a transition matrix and whose outputs are a
    quadratic map (railcosim's bogie, circuit and body).

    Attributes
    ----------
    z, z_next : ndarray
        The vector ``z = [s, u, u', u'']`` and the buffer the next one is made in.
    n_states, n_x : int
        The number of states, and the length of ``x = [s, u]``.
    columns : ndarray of int
        Where each bound input goes in ``z[n_states:]``.
    stepper : ExactStepper
        ``transition(h)`` and ``reuses(steps)``.
    stacked, weights, map_buffer, products : ndarray
        The output map's ``[L; P; Q]``, ``W`` and its buffers
        (:meth:`railcosim.physics.subsystems.QuadraticMap.evaluation`).
    n_products : int
    outputs : ndarray
        The slave's output vector.
    after_block : callable(t)
        Leaves the slave as its own step leaves it at ``t``.
    tail : ndarray or None
        The map's ``tail`` rows (outputs ``tail @ x`` after the others; ``None`` or no rows: none).
    """

    z: np.ndarray
    z_next: np.ndarray
    n_states: int
    n_x: int
    columns: np.ndarray
    stepper: Any
    stacked: np.ndarray
    weights: np.ndarray
    map_buffer: np.ndarray
    products: np.ndarray
    n_products: int
    outputs: np.ndarray
    after_block: Callable[[float], None]
    tail: np.ndarray | None = None


@dataclass(frozen=True)
class SourceSteps:
    """An in-process slave without state or inputs (the excitation): its outputs are a function of time.

    Attributes
    ----------
    outputs : ndarray
        The slave's output vector.
    outputs_at : callable(t) -> ndarray
        Its outputs at ``t``, as its own step computes them.
    after_block : callable(t)
        Leaves the slave as its own step leaves it at ``t``.
    """

    outputs: np.ndarray
    outputs_at: Callable[[float], np.ndarray]
    after_block: Callable[[float], None]


@dataclass(frozen=True)
class InProcessBinding:
    """An in-process slave's step arithmetic (its class's ``lean_compiled()`` description).

    Attributes
    ----------
    steps : LinearSteps or SourceSteps
        As :meth:`railcosim.fmus.inprocess.LeanStepping.lean_compiled` gives it.
    error : callable(exception) -> FmuError
        The error the slave's ``pull_coupled`` raises for an exception of its outputs.
    """

    steps: LinearSteps | SourceSteps
    error: Callable[[Exception], FmuError]
