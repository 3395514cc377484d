"""Observers and manipulators: everything that watches or adjusts a run without being the loop.

The contract follows libcosim's observer and manipulator interfaces. An :class:`Observer`
is told, in the order the observers were given:

* ``initialized(simulation)``: the slaves are initialised and consistent at the start time;
* ``step_taken(simulation, t, h)``: the slaves completed a macro step from ``t`` to ``t + h``
  (also a trial step that step control may roll back; most observers ignore it);
* ``step_complete(simulation, t, h)``: ``t`` is an accepted communication point, reached by a
  step of ``h`` (``t`` is the new time);
* ``rolled_back(simulation, t)``: every slave and the coupling went back to ``t``, the last
  accepted point: what was taken since is undone;
* ``finished(simulation, status, error)``: the run ended as ``"completed"``, ``"failed"`` or
  ``"interrupted"`` (``error``: the message, or ``None``), always called once.

A :class:`Manipulator` is an observer that may also change the values the slaves exchange:
``step_commencing(simulation, t, h)`` is called before every macro step, where it may write
``simulation.coupling.offsets`` (added to every coupled value the consumers receive).

The built-in ones: :class:`DivergenceGuard`, :class:`ProgressObserver` here, the energy
monitor and correction in :mod:`railcosim.cosim.energy`, the recorder in
:mod:`railcosim.cosim.recording`. A user passes more with ``cosim.run(..., observers=[...])``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .master import CosimError

if TYPE_CHECKING:  # pragma: no cover
    from .run import CoSimulation

__all__ = ["Observer", "Manipulator", "DivergenceGuard", "ProgressObserver"]


class Observer:
    """Base class of observers: every hook is a no-op (see the module docstring for the contract)."""

    def initialized(self, simulation: "CoSimulation") -> None:
        """The slaves are initialised at the start time."""

    def step_taken(self, simulation: "CoSimulation", t: float, h: float) -> None:
        """A macro step from ``t`` to ``t + h`` was taken (possibly a trial step)."""

    def step_complete(self, simulation: "CoSimulation", t: float, h: float) -> None:
        """``t`` is an accepted communication point (reached by a step of ``h``)."""

    def rolled_back(self, simulation: "CoSimulation", t: float) -> None:
        """The slaves and the coupling are back at the accepted point ``t``."""

    def finished(self, simulation: "CoSimulation", status: str, error: str | None) -> None:
        """The run ended (``"completed"``, ``"failed"`` or ``"interrupted"``)."""


class Manipulator(Observer):
    """An observer that may change exchanged values before every macro step."""

    def step_commencing(self, simulation: "CoSimulation", t: float, h: float) -> None:
        """A macro step from ``t`` by ``h`` is about to be taken."""


class DivergenceGuard(Observer):
    """Stops the run at the first accepted point where a signal is not finite or beyond ``limit``.

    It runs before the recorder, so no inf or NaN reaches the results file.
    """

    def __init__(self, limit: float = 1e12) -> None:
        self.limit = limit

    def step_complete(self, simulation: "CoSimulation", t: float, h: float) -> None:
        y = simulation.coupling.Y
        if np.max(np.abs(y)) <= self.limit:  # False for NaN too: one reduction per step
            return
        bad = ~np.isfinite(y) | (np.abs(y) > self.limit)
        if bad.any():
            index = int(np.flatnonzero(bad)[0])
            raise CosimError(f"signal {simulation.coupling.output_names[index]} = {float(y[index])!r} at t = {t:.9g} s: "
                             f"the coupled system diverges (limit {self.limit:g}); try a smaller step, or iterative or "
                             "newton coupling", time=t)


class ProgressObserver(Observer):
    """Calls ``progress(t, stop)`` at every accepted point (and ``progress.close()``, if it has one, at the end)."""

    def __init__(self, progress: Callable[[float, float], None]) -> None:
        self.progress = progress

    def step_complete(self, simulation: "CoSimulation", t: float, h: float) -> None:
        self.progress(t, simulation.system.experiment.stop)

    def finished(self, simulation: "CoSimulation", status: str, error: str | None) -> None:
        close = getattr(self.progress, "close", None)
        if callable(close):
            close()
