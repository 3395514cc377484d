"""The non-iterative algorithms: Jacobi (every slave at once) and Gauss-Seidel (one after another).

Extrapolation order ``p`` (0, 1, 2): the coupled inputs over ``[t, t + h]`` follow the
polynomial through the last ``p + 1`` communication points (held for ``p = 0``). Where the
producer's value at ``t + h`` is already known (Gauss-Seidel), it replaces the oldest point
(interpolation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..counters import Counters
from ..coupling import Coupling
from .base import MasterAlgorithm

__all__ = ["Jacobi", "GaussSeidel", "gauss_seidel_order", "stepping_order"]


@dataclass
class Jacobi(MasterAlgorithm):
    """All slaves step in parallel on extrapolated inputs."""

    name: ClassVar[str] = "jacobi"

    def _step_impl(self, coupling: Coupling, t: float, h: float) -> int:
        coupling.extrapolate(t)
        coupling.push_all()
        slaves = coupling.slaves
        for slave in slaves:
            slave.do_step(t, h)
        recording = coupling.recording
        for slave in slaves:
            slave.pull_coupled(recording)
        return 0


def gauss_seidel_order(n_slaves: int, producers_of: Sequence[set[int]]) -> list[int]:
    """Producers before consumers: Kahn's order, breaking cycles at the slave with fewest unmet inputs.

    ``producers_of[i]`` is the set of slaves whose outputs slave ``i`` consumes (through
    connections; the output dependencies decide nothing further here because every coupled
    output of a stepped slave is known at the end of the step, feedthrough or not).
    """
    remaining = list(range(n_slaves))
    order: list[int] = []
    while remaining:
        ready = [i for i in remaining if producers_of[i] <= set(order) | {i}]
        pick = ready[0] if ready else min(remaining, key=lambda i: (len(producers_of[i] - set(order)), i))
        order.append(pick)
        remaining.remove(pick)
    return order


def stepping_order(coupling: Coupling, names: list[str] | None) -> list[int]:
    """Stepping order: the given instance names, or derived from the connections."""
    all_names = [s.name for s in coupling.slaves]
    if names is not None:
        unknown = [n for n in names if n not in all_names]
        if unknown or sorted(names) != sorted(all_names):
            raise ValueError(f"gauss-seidel order {names} must list every instance once: {all_names}")
        return [all_names.index(n) for n in names]
    producers: list[set[int]] = [set() for _ in all_names]
    for signal, producer in enumerate(coupling.producer):
        for consumer in coupling.consumers_of_signal[signal]:
            producers[consumer].add(int(producer))
    return gauss_seidel_order(len(all_names), producers)


@dataclass
class GaussSeidel(MasterAlgorithm):
    """Slaves step one after another; each uses the new outputs of those before it.

    Parameters
    ----------
    order : list of str, optional
        Instance names in stepping order (default: derived from the connections).
    """

    name: ClassVar[str] = "gauss-seidel"

    order: list[str] | None = None

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        self.sequence = stepping_order(coupling, self.order)
        self.order_names = [coupling.slaves[i].name for i in self.sequence]
        # After slave i steps, only the signals that a slave later in the sequence reads need
        # their interpolated coefficients (the others are not read again in this step).
        position = {slave: k for k, slave in enumerate(self.sequence)}
        self._update = {i: np.array([c for c in coupling.signals_of_slave[i]
                                     if any(position[d] > position[i] for d in coupling.consumers_of_signal[c])],
                                    dtype=np.intp) for i in self.sequence}
        self.interpolation_plans = {i: coupling.interpolation_plan(signals) for i, signals in self._update.items()
                                    if signals.size}

    def resolved_settings(self) -> dict[str, Any]:
        return {"order": getattr(self, "order_names", self.order)}

    @property
    def stepping_order(self) -> list[int] | None:
        return getattr(self, "sequence", None)

    def _step_impl(self, coupling: Coupling, t: float, h: float) -> int:
        coupling.extrapolate(t)
        plans = self.interpolation_plans
        for i in self.sequence:
            coupling.step_slave(i, t, h)
            plan = plans.get(i)
            if plan is not None:
                coupling.interpolate_produced(t, h, plan)
        return 0

