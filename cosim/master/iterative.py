"""The iterative algorithms: fixed-point (iterative) and Newton coupling of the values at ``t + h``.

Both iterate with rollback through :meth:`MasterAlgorithm._iterate
<railcosim.cosim.master.base.MasterAlgorithm._iterate>` (step the sources once, checkpoint the
others, iterate the coupled values at ``t + h``); they differ only in how the next guess is made.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..counters import Counters
from ..coupling import Checkpoint, Coupling
from ..errors import CosimError
from .base import MasterAlgorithm
from .explicit import stepping_order

__all__ = ["IterativeCoupling", "NewtonCoupling"]


@dataclass
class IterativeCoupling(MasterAlgorithm):
    """Fixed-point iteration of Jacobi or Gauss-Seidel steps with rollback until the coupled
    signals at ``t + h`` stop changing (``atol * scale + rtol * |y|``).

    Parameters
    ----------
    base : str
        ``"jacobi"`` or ``"gauss-seidel"``: how slaves take each other's new values within an iteration.
    """

    name: ClassVar[str] = "iterative"
    needs_history: ClassVar[bool] = False
    needs_rollback: ClassVar[bool] = True

    base: str = "gauss-seidel"

    def __post_init__(self) -> None:
        if self.base not in ("jacobi", "gauss-seidel"):
            raise ValueError(f"iterative base = {self.base!r}: must be 'jacobi' or 'gauss-seidel'")
        super().__post_init__()

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        others = set(self.others)
        self._order = [i for i in stepping_order(coupling, None) if i in others]

    @property
    def _sequential_order(self) -> list[int]:
        return self._order

    @property
    def stepping_order(self) -> list[int] | None:
        return self.sources + self._order if self.base == "gauss-seidel" else None

    def _step_impl(self, coupling: Coupling, t: float, h: float) -> int:
        return self._iterate(coupling, t, h, self._fixed_point, sequential=self.base == "gauss-seidel")[0]


@dataclass
class NewtonCoupling(MasterAlgorithm):
    """Newton iteration on the coupled signals at ``t + h``: ``G(Y) = Y`` where ``G`` steps every
    slave (after rollback) with inputs interpolated to the end values ``Y``.

    The interface Jacobian ``dG/dY`` is reused while the iteration converges quickly and
    recomputed after a step-size change or a slow iteration. It comes from

    * finite differences: one rolled-back step of the consumers of each signal per column. It is
      the whole step map's Jacobian, ``C dx(t+h)/dY + D``, exact up to round-off for linear FMUs,
      so the iteration converges in one or two updates.
    * directional derivatives (``fmi2GetDirectionalDerivative``) at the start of the step,
      assembled through the connections. FMI defines them only at a communication point, as the
      feed-through ``D = dy/du``; no FMI function gives the state's sensitivity over a step,
      ``dx(t+h)/dY``. So this Jacobian is the exact one of the algebraic loop at a communication
      point and leaves out the state's part: a quasi-Newton iteration with the same fixed point and
      tolerance, which converges linearly and needs no extra slave steps. Where it converges
      slowly (:attr:`SLOW_ITERATION` iterations in a step) the run changes to finite differences
      for good. On the railway system it always does, at the first step: the body's outputs have
      no feed-through, so the missing part is the coupling itself (the co-simulation documentation).

    ``jacobian = "auto"`` (default) and ``"directional"`` take directional derivatives when every
    slave that is not a source provides them, finite differences otherwise;
    ``"finite-difference"`` always takes finite differences. ``Counters.newton_jacobian`` says
    which the run used, and why it changed.

    Parameters
    ----------
    reuse_jacobian : bool
        Keep the Jacobian between steps (modified Newton).
    jacobian : str
        ``"auto"``, ``"directional"`` or ``"finite-difference"`` (see above).
    """

    name: ClassVar[str] = "newton"
    needs_history: ClassVar[bool] = False
    needs_rollback: ClassVar[bool] = True

    reuse_jacobian: bool = True
    jacobian: str = "auto"

    JACOBIANS: ClassVar[tuple[str, ...]] = ("auto", "directional", "finite-difference")
    #: The iteration at which a reused or directional Jacobian counts as stale (a new finite-difference one).
    SLOW_ITERATION: ClassVar[int] = 4

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.jacobian not in self.JACOBIANS:
            raise ValueError(f"newton jacobian = {self.jacobian!r}: must be one of {', '.join(self.JACOBIANS)}")
        self._jacobian: np.ndarray | None = None
        self._jacobian_step: tuple[float, int] | None = None  # (step, history points) of the Jacobian
        self._directional = False

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        source_set = set(self.sources)
        self.unknown = np.array([s for s in range(coupling.n_signals) if int(coupling.producer[s]) not in source_set],
                                dtype=np.intp)
        self._directional = False
        counters.newton_jacobian = "finite-difference"
        if self.jacobian != "finite-difference":
            lacking = [coupling.slaves[i].name for i in self.others if not coupling.slaves[i].provides_feedthrough]
            if lacking:
                counters.newton_jacobian = f"finite-difference (no directional derivatives in {', '.join(lacking)})"
            elif coupling.conversions:  # the FMUs' derivatives are per unit of their own inputs: not scaled here
                counters.newton_jacobian = "finite-difference (connections convert units)"
            else:
                self._directional = True
                counters.newton_jacobian = "directional"
                position = {int(s): k for k, s in enumerate(self.unknown)}
                # per slave: (rows of the signals it produces, their output positions, [(input k, column)])
                self._feedthrough_blocks = []
                for i in self.others:
                    produced = [int(s) for s in coupling.signals_of_slave[i] if int(s) in position]
                    n_inputs = len(coupling.slaves[i].input_names)
                    fed = [(k, position[int(s)]) for k, s in enumerate(coupling.take_index[i][:n_inputs])
                           if int(s) in position]
                    if produced and fed:
                        outputs = [int(coupling.source_index[s] - coupling.output_offsets[i]) for s in produced]
                        self._feedthrough_blocks.append((i, [position[s] for s in produced], outputs, fed))

    def _step_impl(self, coupling: Coupling, t: float, h: float) -> int:
        self._recomputed = False
        return self._iterate(coupling, t, h, self._newton_update, sequential=False, signals=self.unknown,
                             prepare=self._prepare, hint="try a smaller step")[0]

    def _prepare(self, coupling: Coupling, t: float, h: float, guess: np.ndarray, saved: Checkpoint) -> bool:
        """A new Jacobian when there is none, reuse is off or the step changed; True when it stepped the slaves."""
        # The Jacobian depends on the step and on how many history points the input polynomials use (fewer in
        # the first steps). The step is compared to a relative 1e-9: a fixed step's t_end - t differs from h in
        # its last bits, and an exact comparison recomputed the Jacobian at a third to two thirds of the steps.
        key = self._jacobian_key(coupling, h)
        if (self._jacobian is None or not self.reuse_jacobian or self._jacobian_step is None
                or key[1] != self._jacobian_step[1] or abs(h - self._jacobian_step[0]) > 1e-9 * h):
            self._recomputed = True
            if self._directional:  # at the start of the step: the others have not stepped yet
                self._jacobian = self._directional_jacobian(coupling, h)
                return False
            self._jacobian = self._finite_difference_jacobian(coupling, t, h, guess, saved)
            return True
        return False

    def _newton_update(self, coupling: Coupling, t: float, h: float, guess: np.ndarray, result: np.ndarray,
                       iteration: int, saved: Checkpoint) -> np.ndarray:
        unknown = self.unknown
        change = result[unknown] - guess[unknown]
        slow = min(self.SLOW_ITERATION, max(self.max_iterations - 1, 1))  # so that a low max_iterations still falls back
        if iteration == slow and (self._directional or not self._recomputed):  # slow: the Jacobian is stale or partial
            if self._directional:  # the missing state term matters at this step: finite differences from now on
                self._directional = False
                self.counters.newton_jacobian = f"directional, then finite-difference from t = {t:.9g} s (slow iteration)"
            # the result was computed from ``guess``; the Jacobian's sweeps overwrite the outputs, not ``change``
            self._jacobian = self._finite_difference_jacobian(coupling, t, h, guess, saved)
            self._recomputed = True
        try:
            guess[unknown] -= np.linalg.solve(self._jacobian, change)
        except np.linalg.LinAlgError:
            raise CosimError(f"newton coupling: singular interface Jacobian at t = {t:.9g} s", time=t) from None
        return guess

    @staticmethod
    def _jacobian_key(coupling: Coupling, h: float) -> tuple[float, int]:
        """What the Jacobian depends on besides the state: the step and the interpolation's history points."""
        return h, min(coupling.history_count, coupling.order)

    def _directional_jacobian(self, coupling: Coupling, h: float) -> np.ndarray:
        """``dG/dY - I`` from the feed-through ``dy/du`` of each slave (its directional derivatives)."""
        jacobian = -np.eye(self.unknown.size)
        for i, rows, outputs, fed in self._feedthrough_blocks:
            block = coupling.slaves[i].feedthrough(outputs)
            for k, column in fed:
                jacobian[rows, column] += block[:, k]
        self.counters.jacobians += 1
        self.counters.directional_jacobians += 1
        self._jacobian_step = self._jacobian_key(coupling, h)
        return jacobian

    def _finite_difference_jacobian(self, coupling: Coupling, t: float, h: float, guess: np.ndarray,
                                    saved: Checkpoint) -> np.ndarray:
        """``dG/dY - I`` over the unknown signals, by forward differences with rollback."""
        unknown = self.unknown
        saved.restore(self.others)
        coupling.interpolate(t, h, guess)
        coupling.sweep_parallel(self.others, t, h)
        base = coupling.signals()[unknown]
        base_outputs = coupling.Y.copy()
        jacobian = -np.eye(unknown.size)
        for column, signal in enumerate(unknown):
            delta = 1e-7 * max(abs(guess[signal]), coupling.scale[signal], 1e-12)
            perturbed = guess.copy()
            perturbed[signal] += delta
            consumers = [i for i in coupling.consumers_of_signal[signal] if i in self.others]
            saved.restore(consumers)
            coupling.interpolate(t, h, perturbed)
            for i in consumers:
                coupling.step_slave(i, t, h)
            jacobian[:, column] += (coupling.signals()[unknown] - base) / delta
            # the next column starts from the unperturbed outputs; the slaves' states are restored
            # before every use, so only the output vector needs resetting
            coupling.Y[:] = base_outputs
        self.counters.jacobians += 1
        self._jacobian_step = self._jacobian_key(coupling, h)
        return jacobian

