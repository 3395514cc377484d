"""The divergence guard: stops a run at the first accepted point where a signal is not finite or too large."""

from __future__ import annotations

import numpy as np

from ..errors import CosimError
from ..execution import Block, Observable, Observer
from ..nonfinite import non_finite_error

__all__ = ["DivergenceGuard"]


class DivergenceGuard(Observer):
    """Stops the run at the first accepted point where a signal is not finite or beyond ``limit``.

    It runs before the recorder, so no inf or NaN reaches the results file.
    """

    takes_blocks = True  # the compiled loop checks every step of a block against block_limit

    def __init__(self, limit: float = 1e12) -> None:
        self.limit = limit

    @property
    def block_limit(self) -> float:  # type: ignore[override]
        """The guard's bound: a step beyond it is told to :meth:`step_complete`, which stops the run."""
        return self.limit

    def step_complete(self, execution: Observable, t: float, h: float) -> None:
        y = execution.coupling.Y
        # One BLAS call per step: sum(y^2) <= limit^2 bounds every |y_i| by the limit, and is False for a
        # NaN, an inf or an overflow; the exact check below decides what this bound does not.
        if y.dot(y) <= self.limit * self.limit:
            return
        if np.all(np.abs(y) <= self.limit):  # False for NaN too
            return
        coupling = execution.coupling
        # an FMU returned inf or NaN: name it (under Gauss-Seidel the one whose inputs were finite), it is not
        # (necessarily) the coupling
        order = getattr(getattr(execution, "algorithm", None), "stepping_order", None)
        not_finite = non_finite_error(coupling, t, order)
        if not_finite is not None:
            raise not_finite
        index = int(np.flatnonzero(np.abs(y) > self.limit)[0])
        hint = "".join(f", or {m.divergence_hint}" for m in getattr(execution, "manipulators", ()) if m.divergence_hint)
        raise CosimError(f"signal {coupling.output_names[index]} = {float(y[index])!r} at t = {t:.9g} s: "
                         f"the coupled system diverges (limit {self.limit:g}); try a smaller step, or iterative or "
                         f"newton coupling{hint}", time=t)

    def block_taken(self, execution: Observable, block: Block) -> None:
        """Nothing to do: every step of the block was within :attr:`block_limit` (the compiled loop checked)."""
