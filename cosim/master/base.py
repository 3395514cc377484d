"""The base of the master algorithms: one macro step, the start-up iteration and the shared iteration.

:class:`MasterAlgorithm` is a dataclass whose fields are the options (so ``settings()`` comes
from the declaration); its public :meth:`~MasterAlgorithm.step` does the shared work (counting,
the start-up iteration while the extrapolation history is short) and calls the subclass's
``_step_impl``. Call-order contract: ``setup(coupling, counters)`` once, then
``step(coupling, t, h)`` per macro step, which leaves every slave at ``t + h`` with
``coupling.Y`` holding their outputs there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from ..counters import Counters
from ..coupling import Checkpoint, Coupling
from ..errors import CosimError, FmuError
from ..nonfinite import non_finite_error, refused_non_finite

__all__ = ["MasterAlgorithm"]


@dataclass
class MasterAlgorithm:
    """Base of the master algorithms: one macro step at a time (see the module docstring).

    Parameters
    ----------
    rtol, atol : float
        Coupling tolerance of the iterations (iterative and Newton coupling, and the start-up
        steps of the others): the change of every coupled signal between iterations must be
        below ``atol * scale + rtol * |y|`` (``scale`` is the signal's largest magnitude so far).
    max_iterations : int
        Iteration limit per step.
    on_nonconvergence : str
        ``"error"`` (stop the run) or ``"warn"`` (count it and go on).
    """

    name: ClassVar[str] = ""
    #: Whether the first steps, without enough history for the extrapolation, are iterated
    #: (algorithms that iterate anyway interpolate and need no history).
    needs_history: ClassVar[bool] = True
    #: Whether every step repeats slave steps from a saved state (iterations with rollback).
    needs_rollback: ClassVar[bool] = False

    rtol: float = 1e-10
    atol: float = 1e-12
    max_iterations: int = 30
    on_nonconvergence: str = "error"

    def __post_init__(self) -> None:
        for key in ("rtol", "atol"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"algorithm {self.name}: {key} = {value!r} must be a finite number > 0")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ValueError(f"algorithm {self.name}: max_iterations = {self.max_iterations!r} must be an integer >= 1")
        if self.on_nonconvergence not in ("error", "warn"):
            raise ValueError(f"on_nonconvergence = {self.on_nonconvergence!r}: must be 'error' or 'warn'")
        self.counters: Counters | None = None
        self.sources: list[int] = []
        self.others: list[int] = []
        # False when a slave cannot save its state: the first steps are then taken plainly
        self.iterate_start_up = True

    def settings(self) -> dict[str, Any]:
        """The options (the dataclass fields) and what :meth:`setup` resolved, for the metadata."""
        return {**{f.name: getattr(self, f.name) for f in fields(self)}, **self.resolved_settings()}

    def resolved_settings(self) -> dict[str, Any]:
        """Settings derived in :meth:`setup` (for example the Gauss-Seidel order); none by default."""
        return {}

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        """Called once before the first step."""
        self.counters = counters
        # Slaves without coupled inputs are sources: their outputs at t + h are exact after one step.
        self.sources = [i for i, s in enumerate(coupling.slaves) if not s.has_inputs]
        self.others = [i for i, s in enumerate(coupling.slaves) if s.has_inputs]

    def step(self, coupling: Coupling, t: float, h: float) -> None:
        """Advance every slave from ``t`` to ``t + h`` (the public entry point; subclasses implement ``_step_impl``)."""
        self.counters.macro_steps += 1
        try:
            if self.needs_history and self.iterate_start_up and 0 < coupling.order \
                    and coupling.history_count <= coupling.order:
                iterations = self._start_up_step(coupling, t, h)
            else:
                iterations = self._step_impl(coupling, t, h)
        except FmuError as error:  # given another instance's NaN (Gauss-Seidel, iterations)? That one is to blame
            blamed = refused_non_finite(coupling, error, t + h, self.stepping_order)
            if blamed is None:
                raise
            raise blamed from None
        self.counters.iterations += iterations

    @property
    def stepping_order(self) -> list[int] | None:
        """The order in which the slaves step within a step (``None``: declaration order, or all at once)."""
        return None

    def _step_impl(self, coupling: Coupling, t: float, h: float) -> int:  # pragma: no cover - abstract
        """One macro step; returns the coupling iterations it made (0 for a non-iterative step)."""
        raise NotImplementedError

    def _start_up_step(self, coupling: Coupling, t: float, h: float) -> int:
        """A step without enough history for the extrapolation order.

        Iterates with known end values to the coupling tolerance, so that the missing history
        does not cost an order; where the iteration does not converge (stiff coupling) every
        slave goes back to ``t`` and the plain step is taken with the history there is.
        """
        iterations, converged = self._iterate(coupling, t, h, self._fixed_point, sequential=False, fallback=True)
        if converged:
            return iterations
        return iterations + self._step_impl(coupling, t, h)

    # ------------------------------------------------------------------ the shared iteration
    def _iterate(self, coupling: Coupling, t: float, h: float, update: Callable[..., np.ndarray], *,
                 sequential: bool, fallback: bool = False, signals: np.ndarray | None = None,
                 prepare: Callable[..., bool] | None = None,
                 hint: str = "try newton coupling or a smaller step") -> tuple[int, bool]:
        """Iterate the coupled values at ``t + h`` with rollback; returns ``(iterations, converged)``.

        The sources step once; the others are checkpointed at ``t`` and stepped, per
        iteration, on inputs interpolated to the current guess of the end values
        (``sequential``: Gauss-Seidel within the iteration, else Jacobi). The change of
        ``signals`` (default all) between guess and result decides convergence;
        ``update(coupling, t, h, guess, result, iteration, saved)`` makes the next guess.
        ``prepare(coupling, t, h, guess, saved)``, called once before the iterations, may step
        the others (returning True then), for example to compute a Jacobian. With
        ``fallback``, an iteration that does not converge returns every slave (sources too) to
        ``t`` instead of reporting the failure.
        """
        saved_slaves = self.others + self.sources if fallback else self.others
        with coupling.checkpoint(t, saved_slaves) as saved:
            for i in self.sources:
                coupling.slaves[i].do_step(t, h)
                coupling.pull(i)
            coupling.extrapolate(t)
            guess = coupling.end_values(h)
            for i in self.sources:
                produced = coupling.signals_of_slave[i]
                guess[produced] = coupling.Y[coupling.source_index[produced]]
            stepped = prepare(coupling, t, h, guess, saved) if prepare is not None else False
            order = self._sequential_order if sequential else self.others
            residual = math.inf
            for iteration in range(1, self.max_iterations + 1):
                if stepped:
                    saved.restore(self.others)
                stepped = True
                coupling.interpolate(t, h, guess)
                if sequential:
                    coupling.sweep_sequential(order, t, h)
                else:
                    coupling.sweep_parallel(order, t, h)
                result = coupling.signals()
                if signals is None:
                    residual = coupling.normalized_change(result, guess, self.rtol, self.atol)
                else:
                    residual = coupling.normalized_change(result[signals], guess[signals], self.rtol, self.atol,
                                                          signals) if signals.size else 0.0
                if residual <= 1.0:
                    return iteration, True
                if not math.isfinite(residual):  # a NaN or an inf: never converges; blame the instance returning it
                    not_finite = non_finite_error(coupling, t + h, self.stepping_order)
                    if not_finite is not None:
                        raise not_finite
                guess = update(coupling, t, h, guess, result, iteration, saved)
            if fallback:
                saved.restore()
                return self.max_iterations, False
            self._nonconverged(t, self.max_iterations, residual, hint)
            return self.max_iterations, False

    @staticmethod
    def _fixed_point(coupling: Coupling, t: float, h: float, guess: np.ndarray, result: np.ndarray, iteration: int,
                     saved: Checkpoint) -> np.ndarray:
        """Fixed-point update: the result is the next guess."""
        return result

    @property
    def _sequential_order(self) -> list[int]:
        return self.others

    def _nonconverged(self, t: float, iterations: int, residual: float, hint: str) -> None:
        self.counters.nonconverged_steps += 1
        if self.on_nonconvergence == "error":
            raise CosimError(f"{self.name} coupling did not converge in the step from t = {t:.9g} s after "
                             f"{iterations} iterations (normalised residual {residual:.3g}); {hint}", time=t)

