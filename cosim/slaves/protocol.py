"""The slave protocol the master algorithms depend on (:class:`Slave`) and its call-order contract."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...rates import rate2_name, rate_name
from ..fmi import FmuModel
from .binding import FmuBinding, InProcessBinding

__all__ = ["Slave", "real_outputs", "has_rate_inputs"]


class Slave(ABC):
    """One co-simulation participant seen by the master.

    Call-order contract (every implementation):

    1. construction (instantiation, parameters set);
    2. ``bind(inputs, outputs)``: the master hands over the array the slave reads its inputs
       from, laid out ``[values, rates, rates2]`` (``[values]`` without rate support), and the
       array it writes its outputs to;
    3. ``initialize(start, stop)``;
    4. per step: ``push_inputs()``, ``do_step(t, h)``, ``pull_outputs()`` (or their lean forms
       ``push_coupled(level)`` and ``pull_coupled(recording)``, see below); ``save_state()`` /
       ``restore_state(s)`` / ``free_state(s)`` around steps that may be repeated, only on slaves
       whose ``can_save_state`` is true (an FMU slave without ``canGetAndSetFMUstate`` refuses them
       with :class:`~railcosim.cosim.errors.FmuError` instead of calling the binary);
    5. ``terminate()`` (an FMU slave's instance is then freed, also when terminating fails, so the
       run's owner can delete the extracted FMUs with :meth:`~railcosim.cosim.fmi.FmuModel.remove`).

    Exchanging only what is needed (what the master's loop calls, :class:`~railcosim.cosim.coupling.Coupling`):
    ``select_outputs(step, record)`` names the outputs read after every step (the connected ones)
    and those read at a recording point (the connected and the recorded ones);
    ``pull_coupled(recording)`` reads one of the two sets. ``push_coupled(level)`` sends the
    input values and, by ``level``, their rates (1) and second derivatives (2): the companions
    are sent only when they may differ from what the slave holds (rates that stay zero at
    extrapolation order 0 are sent once). The base class falls back to ``pull_outputs`` and
    ``push_inputs``, so a slave that implements only those still works (and exchanges everything).

    The compiled loop takes a slave's steps where it offers a binding (:meth:`Slave.compiled_refusal`,
    :meth:`Slave.compiled_binding`, :mod:`.binding`).

    Attributes
    ----------
    name : str
    input_names : tuple of str
        The coupled inputs, in the order of the master's input arrays.
    output_names : tuple of str
        All Real outputs, in the order of the master's output array.
    supports_rates : bool
        Whether the slave takes the inputs' rates and second derivatives over a step, as
        ``*_rate`` and ``*_rate2`` inputs or (``input_derivatives``) through
        ``fmi2SetRealInputDerivatives``; else its inputs are held.
    input_derivatives : bool
        The rates go through ``fmi2SetRealInputDerivatives`` (an FMU with ``canInterpolateInputs``).
    can_save_state : bool
        Whether :meth:`save_state` / :meth:`restore_state` work (rollbacks: iterative and Newton
        coupling, step controllers that reject steps).
    calls : int
        FMI (or slave-method) calls made.
    call_time : float
        Wall time spent inside those calls, s.
    """

    name: str
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    supports_rates: bool
    input_derivatives: bool = False
    calls: int = 0
    call_time: float = 0.0

    @abstractmethod
    def bind(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """Use these arrays (views into the master's buffers) for inputs and outputs."""

    @property
    def input_width(self) -> int:
        """Length of the bound input array."""
        return len(self.input_names) * (3 if self.supports_rates else 1)

    @abstractmethod
    def initialize(self, start: float, stop: float) -> None:
        """Set up the experiment and leave initialisation mode."""

    @abstractmethod
    def push_inputs(self) -> None:
        """Send the bound input values (and rates) to the slave."""

    @abstractmethod
    def pull_outputs(self) -> None:
        """Read all outputs into the bound output array."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` by ``h``; raises :class:`~railcosim.cosim.errors.FmuError` on failure."""

    @property
    def can_save_state(self) -> bool:
        """Whether the slave can save and restore its state (True unless an implementation says otherwise)."""
        return True

    @abstractmethod
    def save_state(self) -> Any:
        """An opaque copy of the slave's state."""

    @abstractmethod
    def restore_state(self, state: Any, t: float) -> None:
        """Return to a saved state (taken at time ``t``)."""

    def free_state(self, state: Any) -> None:
        """Release a saved state."""

    def terminate(self) -> None:
        """End the slave's life."""

    def nominal(self, output: str) -> float:
        """Nominal magnitude of an output (FMI ``nominal`` attribute, 1 when not declared)."""
        variable = self.model.variables.get(output)
        value = getattr(variable, "nominal", None)
        try:
            value = float(value) if value is not None else 1.0
        except (TypeError, ValueError):
            value = 1.0
        return value if value > 0 and np.isfinite(value) else 1.0

    @property
    def has_inputs(self) -> bool:
        """Whether any input is coupled (slaves without are sources: stepped once per step)."""
        return bool(self.input_names)

    # ------------------------------------------------------------------ lean exchange (defaults: everything)
    def select_outputs(self, step: Sequence[int], record: Sequence[int]) -> None:
        """Positions (in ``output_names``) read by :meth:`pull_coupled` after a step, and at a recording point.

        Call after :meth:`bind`. The base class ignores it and always reads every output.
        """

    @property
    def provides_feedthrough(self) -> bool:
        """Whether :meth:`feedthrough` works (FMUs declaring ``providesDirectionalDerivative``)."""
        return False

    def feedthrough(self, outputs: Sequence[int]) -> np.ndarray:
        """``d y / d u`` at the current communication point: the outputs at positions ``outputs`` by every
        coupled input, shape ``(len(outputs), len(input_names))``. Only where :attr:`provides_feedthrough`."""
        raise NotImplementedError(f"{self.name}: no directional derivatives")

    def pull_coupled(self, recording: bool = False) -> None:
        """Read the outputs selected for a step (``recording``: for a recording point) into the output array."""
        self.pull_outputs()

    def push_coupled(self, level: int = 2) -> None:
        """Send the input values and, for ``level`` 1 and 2, their rates and second derivatives.

        ``level`` 0 says the rates and second derivatives in the input array are zero, 1 that
        the second derivatives are; the slave sends a companion anyway when it may hold a
        non-zero value from before (after a restored state, or a step with a non-zero second
        derivative). The base class sends everything.
        """
        self.push_inputs()

    # ------------------------------------------------------------------ the compiled loop's capability
    #: Whether the compiled loop multiplies this slave's matrices by numpy's BLAS functions (it then needs them).
    compiled_products: bool = False

    def compiled_refusal(self, initialized: bool = True) -> str | None:
        """Why the compiled loop (:mod:`railcosim.cosim.compiled`) cannot take this slave's steps; ``None``: it can,
        through :meth:`compiled_binding`.

        Before the run is initialised (``initialized`` false) what depends on the slave's
        initialisation is not checked yet. The base class offers no binding.
        """
        return f"instance {self.name!r} ({type(self).__name__}) offers no binding for the compiled loop"

    def compiled_binding(self) -> FmuBinding | InProcessBinding:
        """What the compiled loop needs to make this slave's per-step calls (after :meth:`compiled_refusal`
        returned ``None`` for the initialised run)."""
        raise NotImplementedError(f"{self.name}: no binding for the compiled loop")


def real_outputs(model: FmuModel) -> tuple[str, ...]:
    """The names of the FMU's Real outputs, in the order of its model description."""
    return tuple(v.name for v in model.variables.values()  # FMI 3.0 arrays as their elements
                 if v.causality == "output" and v.type == "Real")


def has_rate_inputs(model: FmuModel, inputs: tuple[str, ...]) -> bool:
    """Whether the FMU has ``*_rate`` and ``*_rate2`` companion inputs of every one of ``inputs``."""
    return all(rate_name(n) in model.variables and rate2_name(n) in model.variables for n in inputs)

