"""What a plug-in sees of a run: the :class:`Observable` and :class:`Execution` views, and the
:class:`Observer` and :class:`Manipulator` base classes.

Observers, manipulators and step controllers are typed on a view of the run: they read the
time, the coupled values, the counters and the slaves' names, and the few things they may
change are named here (the coupled values' offsets for a manipulator, :meth:`Execution.advance`
and :meth:`Execution.rollback` for a step controller). The run,
:class:`railcosim.cosim.run.CoSimulation`, implements both; a plug-in that keeps to them keeps
working whatever else of the run changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .counters import Counters
from .coupling import Coupling
from .slaves.protocol import Slave
from .system import Experiment

if TYPE_CHECKING:  # pragma: no cover
    from .master.base import MasterAlgorithm

__all__ = ["Observable", "Execution", "SlaveInfo", "StepControl", "BondEnergy", "Block", "Observer", "Manipulator", "handles_blocks"]


class SlaveInfo(Protocol):
    """What an observer may read of a slave: its instance name and its variables' names."""

    name: str
    input_names: Sequence[str]
    output_names: Sequence[str]


class Observable(Protocol):
    """What an observer may read of a run (and a manipulator change: ``coupling.offsets``).

    Attributes
    ----------
    experiment : Experiment
        Start, stop and step (s).
    coupling : Coupling
        The exchange buffers: ``coupling.Y`` holds every slave's outputs (named by
        ``coupling.output_names``), ``coupling.inputs`` what the slaves were given;
        ``coupling.offsets`` is added to every coupled value the consumers receive.
    counters : Counters
    slaves : sequence of SlaveInfo
        Their ``name``, ``input_names`` and ``output_names``.
    algorithm : MasterAlgorithm
        Its ``name`` and ``settings()``.
    extrapolation : int
        The order of the coupled inputs' polynomials (0, 1, 2).
    may_reject : bool
        Whether the step controller may reject steps (observers are then told of rollbacks).
    manipulators : sequence of Manipulator
        The manipulators of the run.
    energy : BondEnergy or None
        The energy monitor of the power bonds (what a manipulator such as the energy correction
        works from).
    """

    experiment: Experiment
    coupling: Coupling
    counters: Counters
    slaves: Sequence[SlaveInfo]
    extrapolation: int
    manipulators: Sequence["Manipulator"]
    algorithm: "MasterAlgorithm"
    energy: "BondEnergy | None"

    @property
    def may_reject(self) -> bool: ...  # pragma: no cover

    @property
    def time(self) -> float:
        """The last accepted communication point (s)."""

    def recorded(self) -> tuple[list[str], np.ndarray]:
        """The recorded names and the rows in memory (``time`` first), as the results will hold them."""

    def final_metadata(self) -> dict[str, Any]:
        """What a finished run adds to the metadata (counters, energy residuals, warnings)."""


class StepControl(Protocol):
    """What the loop and the compiled loop read of a step controller."""

    name: str
    may_reject: bool


class BondEnergy(Protocol):
    """What a step controller reads of the energy monitor: the residual of the last macro step and the
    energy exchanged since the last accepted point, per bond (J)."""

    names: list[str]
    last: np.ndarray

    @property
    def step_exchanged(self) -> np.ndarray: ...  # pragma: no cover


class Execution(Observable, Protocol):
    """What step controllers and the compiled loop may use of a run, beyond what observers see.

    Attributes
    ----------
    control : StepControl
    observers : sequence of Observer
        In the order they are told.
    slaves : sequence of Slave
        The slaves themselves (the compiled loop takes their bindings).
    """

    control: StepControl
    observers: Sequence["Observer"]
    slaves: Sequence[Slave]

    def advance(self, t: float, h: float) -> None:
        """One macro step of the algorithm from ``t`` by ``h``, with the manipulators before it."""

    def rollback(self) -> None:
        """Return every slave and the coupling to the last accepted point (controllers with ``may_reject``)."""

    def rows_due(self, times: np.ndarray) -> np.ndarray:
        """Which of the accepted points ``times`` get a recorded row (their recorded outputs are read)."""

    def notify_step_taken(self, t: float, h: float) -> None:
        """Tell the observers of a macro step the caller took itself (the compiled loop)."""

    def notify_step_complete(self, t: float, h: float) -> None:
        """Tell the observers of an accepted point the caller reached itself (the compiled loop)."""


@dataclass(frozen=True)
class Block:
    """Steps ``times[k] -> times[k + 1]`` taken and accepted at once (by the compiled loop).

    Attributes
    ----------
    times : ndarray (K + 1,)
        The start and the ``K`` accepted points (s).
    outputs : ndarray (K, outputs)
        ``coupling.Y`` after each step (the recorded-only outputs only where ``recorded``).
    inputs : ndarray (K, inputs)
        The input array each step was taken with.
    recorded : ndarray (K,)
        The steps that end on a recorded row.
    rows_product : callable or None
        ``rows_product(matrix, vectors, out)`` makes ``out[k] = matrix.dot(vectors[k])`` for every row,
        bit for bit as numpy's dot, and returns whether it did.
    """

    times: np.ndarray
    outputs: np.ndarray
    inputs: np.ndarray
    recorded: np.ndarray
    rows_product: Callable[[np.ndarray, np.ndarray, np.ndarray], bool] | None = None


class Observer:
    """Base class of observers: every hook is a no-op.

    An observer is told, in the order the observers were given:

    * ``initialized(execution)``: the slaves are initialised and consistent at the start time;
    * ``step_taken(execution, t, h)``: the slaves completed a macro step from ``t`` to ``t + h``
      (also a trial step that step control may roll back; most observers ignore it);
    * ``step_complete(execution, t, h)``: ``t`` is an accepted communication point, reached by a
      step of ``h`` (``t`` is the new time);
    * ``rolled_back(execution, t)``: every slave and the coupling went back to ``t``, the last
      accepted point: what was taken since is undone;
    * ``block_taken(execution, block)``: only for an observer that :attr:`takes_blocks`: the
      steps of a :class:`Block`, each taken and accepted, in place of their ``step_taken`` and
      ``step_complete`` (a step at which a signal passes :attr:`block_limit` is told by those; the
      steps of a block stalled in C by a step that does not return are told from the interrupt
      watchdog's thread, before the rest of the block);
    * ``finished(execution, status, error)``: the run ended as ``"completed"``, ``"failed"`` or
      ``"interrupted"`` (``error``: the message, or ``None``), always called once.

    Attributes
    ----------
    takes_blocks : bool
        Whether :meth:`block_taken` handles blocks of steps. A run with an observer that does
        not takes the Python loop, which tells it of every step; so does a subclass that
        overrides ``step_taken`` or ``step_complete`` of a class that takes blocks
        (:func:`handles_blocks`).
    block_limit : float
        The magnitude of a signal beyond which a step is told one by one, not in a block.
    """

    takes_blocks: bool = False
    block_limit: float = math.inf

    def initialized(self, execution: Observable) -> None:
        """The slaves are initialised at the start time."""

    def step_taken(self, execution: Observable, t: float, h: float) -> None:
        """A macro step from ``t`` to ``t + h`` was taken (possibly a trial step)."""

    def step_complete(self, execution: Observable, t: float, h: float) -> None:
        """``t`` is an accepted communication point (reached by a step of ``h``)."""

    def rolled_back(self, execution: Observable, t: float) -> None:
        """The slaves and the coupling are back at the accepted point ``t``."""

    def block_taken(self, execution: Observable, block: Block) -> None:
        """The steps of ``block`` were taken and accepted (only where :attr:`takes_blocks`)."""

    def finished(self, execution: Observable, status: str, error: str | None) -> None:
        """The run ended (``"completed"``, ``"failed"`` or ``"interrupted"``)."""


class Manipulator(Observer):
    """An observer that may change the exchanged values before every macro step.

    ``step_commencing(execution, t, h)`` is called before every macro step, where it may write
    ``execution.coupling.offsets`` (added to every coupled value the consumers receive).

    Attributes
    ----------
    divergence_hint : str
        What to try without, named in the message of a run that diverges with this manipulator
        (for example ``"without the energy correction"``); empty: nothing.
    """

    divergence_hint: str = ""

    def step_commencing(self, execution: Observable, t: float, h: float) -> None:
        """A macro step from ``t`` by ``h`` is about to be taken."""


def handles_blocks(observer: Any) -> bool:
    """Whether ``observer`` takes blocks of steps: it says so (:attr:`Observer.takes_blocks`), and no
    subclass of the class that defines its ``block_taken`` overrides ``step_taken`` or ``step_complete``
    (a subclass that changes what is done per step would miss the steps of a block)."""
    if not getattr(observer, "takes_blocks", False):  # (an object that is no Observer may lack it)
        return False
    mro = type(observer).__mro__
    owner = next((cls for cls in mro if "block_taken" in vars(cls)), None)
    if owner is None:
        return False
    for event in ("step_taken", "step_complete"):
        defining = next((cls for cls in mro if event in vars(cls)), owner)
        if defining is not owner and issubclass(defining, owner):
            return False
    return True
