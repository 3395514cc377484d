"""Energy across the power bonds: the residual monitor (an observer) and the NEPCE-style correction (a manipulator).

For a bond with effort ``e`` (a force) from slave A to slave B and flow ``f`` (a velocity)
back, A sees the power ``e_A f_in,A`` and B the power ``e_in,B f_B``, each with its own
output and the input polynomial it was given; in a monolithic model they are equal. Their
difference integrated over a step by the trapezoidal rule is the step's energy residual
(ECCO, Sadjina et al. 2017). :class:`EnergyMonitor` computes it for every macro step, keeps
what belongs to accepted steps (a rolled-back trial step is undone) and gives the recorder one
column per bond. :class:`EnergyCorrection` feeds the last residual back through the effort
inputs of the next step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .coupling import Coupling
from .observers import Manipulator, Observer
from .system import Bond, split_reference

if TYPE_CHECKING:  # pragma: no cover
    from .run import CoSimulation

__all__ = ["EnergyMonitor", "EnergyCorrection"]


class EnergyMonitor(Observer):
    """Energy residual across every power bond, per step and integrated.

    Parameters
    ----------
    coupling : Coupling
    bonds : sequence of Bond
        The validated bonds of the system (effort and flow connections).

    Attributes
    ----------
    names : list of str
        ``"effort source/flow source"`` per bond.
    total, total_abs : ndarray
        Integrated residual and integrated absolute residual per bond (J), accepted steps
        plus the steps taken since the last accepted point.
    last : ndarray
        Residual of the last macro step taken (J).
    step_residual : ndarray
        Residual of the last accepted step (J; a step-controlled step may be several macro steps).
    """

    def __init__(self, coupling: Coupling, bonds: tuple[Bond, ...] | list[Bond]) -> None:
        self.coupling = coupling
        names = [s.name for s in coupling.slaves]
        resolved = []
        for bond in bonds:
            e_src, e_out = split_reference(bond.effort.source)
            e_dst, _ = split_reference(bond.effort.target)
            f_src, f_out = split_reference(bond.flow.source)
            resolved.append((self._signal(names.index(e_src), e_out), names.index(e_dst),
                             self._signal(names.index(f_src), f_out), names.index(e_src),
                             f"{bond.effort.source}/{bond.flow.source}"))
        self.names = [b[4] for b in resolved]
        self.effort = np.array([b[0] for b in resolved], dtype=np.intp)
        self.flow = np.array([b[2] for b in resolved], dtype=np.intp)
        # positions of the effort input of B and the flow input of A in the master's input array
        self.effort_in = np.array([self._input_position(b[1], b[0]) for b in resolved], dtype=np.intp)
        self.flow_in = np.array([self._input_position(b[3], b[2]) for b in resolved], dtype=np.intp)
        # where the rate and second derivative of each bond input sit (-1: the slave holds inputs)
        has_e, rate_e, rate2_e = self._rate_offsets(self.effort_in, [b[1] for b in resolved])
        has_f, rate_f, rate2_f = self._rate_offsets(self.flow_in, [b[3] for b in resolved])
        n = len(resolved)
        self.total, self.total_abs, self.exchanged, self.last = (np.zeros(n) for _ in range(4))
        self._committed = [np.zeros(n) for _ in range(4)]  # the same at the last accepted point
        self.step_residual = np.zeros(n)
        self._start = np.zeros((2, n))
        # One gather each per step: the bond outputs in Y, and the bond inputs' polynomial coefficients.
        self._y_index = np.concatenate([coupling.source_index[self.effort], coupling.source_index[self.flow]])
        self._input_index = np.concatenate([self.effort_in, rate_e, rate2_e, self.flow_in, rate_f, rate2_f])
        self._has = np.stack([has_e, has_f])

    def _signal(self, slave: int, output: str) -> int:
        y = self.coupling.output_offsets
        return self.coupling.signal_of_output[int(y[slave]) + self.coupling.slaves[slave].output_names.index(output)]

    def _input_position(self, slave: int, signal: int) -> int:
        index = np.flatnonzero(self.coupling.take_index[slave] == signal)
        return int(self.coupling.input_offsets[slave] + index[0])

    def _rate_offsets(self, positions: np.ndarray, slaves: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        widths = np.array([len(self.coupling.slaves[i].input_names) if self.coupling.slaves[i].supports_rates else 0
                           for i in slaves], dtype=np.intp)
        has = widths > 0
        return has.astype(float), np.where(has, positions + widths, positions), np.where(has, positions + 2 * widths,
                                                                                           positions)

    # ------------------------------------------------------------------ recorder columns
    @property
    def column_names(self) -> list[str]:
        """Recorded after the signals: the residual of each accepted step per bond."""
        return [f"energy_residual[{name}]" for name in self.names]

    def column_values(self) -> np.ndarray:
        """The residual of the last accepted step per bond (J)."""
        return self.step_residual

    @property
    def step_exchanged(self) -> np.ndarray:
        """Energy exchanged through each bond since the last accepted point (J)."""
        return self.exchanged - self._committed[2]

    # ------------------------------------------------------------------ observer hooks
    def _remember_start(self) -> None:
        """Bond outputs at the start of the next step (the current outputs)."""
        np.take(self.coupling.Y, self._y_index, out=self._start.reshape(-1))

    def initialized(self, simulation: "CoSimulation") -> None:
        self._remember_start()

    def step_taken(self, simulation: "CoSimulation", t: float, h: float) -> None:
        n = self.effort.size
        effort_end, flow_end = self.coupling.Y[self._y_index].reshape(2, n)
        v = self.coupling.inputs[self._input_index].reshape(2, 3, n)  # [effort | flow] x [value, rate, rate2]
        start = v[:, 0]
        end = start + self._has * h * (v[:, 1] + 0.5 * h * v[:, 2])  # input polynomials at t + h
        side_a = 0.5 * h * (self._start[0] * start[1] + effort_end * end[1])
        side_b = 0.5 * h * (start[0] * self._start[1] + end[0] * flow_end)
        residual = side_a - side_b
        self.last = residual
        self.total += residual
        self.total_abs += np.abs(residual)
        self.exchanged += np.abs(side_a)
        self._remember_start()

    def step_complete(self, simulation: "CoSimulation", t: float, h: float) -> None:
        committed = self._committed
        np.subtract(self.total, committed[0], out=self.step_residual)
        for target, value in zip(committed, (self.total, self.total_abs, self.exchanged, self.last)):
            np.copyto(target, value)

    def rolled_back(self, simulation: "CoSimulation", t: float) -> None:
        self.total[:], self.total_abs[:], self.exchanged[:], self.last[:] = self._committed
        self._remember_start()


class EnergyCorrection(Manipulator):
    """NEPCE-style: deliver the last step's residual through the effort inputs of the coming step.

    The effort value seen by B over the next step is raised by ``dE / (h f_B)``, so that B
    receives the energy it missed; skipped where the flow is too small to carry it.

    Parameters
    ----------
    monitor : EnergyMonitor
        Where the residuals come from.
    """

    def __init__(self, monitor: EnergyMonitor) -> None:
        self.monitor = monitor

    def step_commencing(self, simulation: "CoSimulation", t: float, h: float) -> None:
        monitor, coupling = self.monitor, simulation.coupling
        flow = coupling.Y[coupling.source_index[monitor.flow]]
        safe = np.abs(flow) > 1e-3 * coupling.scale[monitor.flow]
        correction = np.where(safe, monitor.last / (h * np.where(safe, flow, 1.0)), 0.0)
        # Near a zero of the flow the division would inject huge efforts: limit the correction
        # to a tenth of the effort's scale and leave the rest of the residual uncorrected.
        limit = 0.1 * coupling.scale[monitor.effort]
        coupling.offsets[monitor.effort] = np.clip(correction, -limit, limit)
