"""The master: couples slaves with Jacobi, Gauss-Seidel, iterative or Newton coupling.

Structure (libcosim/scipy ``_ivp`` style):

* :class:`Coupling` owns every buffer: the output vector ``Y`` of all slaves, each slave's
  input array (views into one ``inputs`` array), the history of the coupled signals at past
  communication points and the polynomial coefficients ``coef`` (value, rate, second
  derivative at the start of the step) from which every coupled input is taken. Inputs vary
  over a step as the extrapolation (or interpolation) polynomial says; railcosim FMUs take
  the rate and the second derivative through their ``*_rate``/``*_rate2`` inputs, other FMUs
  get the value held.
* :class:`MasterAlgorithm` is a small base class; :class:`Jacobi`, :class:`GaussSeidel`,
  :class:`IterativeCoupling` and :class:`NewtonCoupling` implement one macro step each;
  :data:`ALGORITHMS` maps names to classes.
* Step control (:class:`FixedStep`, :class:`RichardsonControl`, :class:`EnergyControl`) and
  energy monitoring (:class:`EnergyMonitor`, with the optional NEPCE-style correction) are
  separate from the algorithms; recording is an observer (:mod:`railcosim.cosim.recording`).

Call-order contract of an algorithm: ``setup(coupling)`` once, then ``step(coupling, t, h)``
per macro step, which leaves every slave at ``t + h`` with ``coupling.Y`` holding their
outputs there, and returns the number of iterations it used.

Extrapolation order ``p`` (0, 1, 2): the coupled inputs over ``[t, t + h]`` follow the
polynomial through the last ``p + 1`` communication points (held for ``p = 0``). Where the
producer's value at ``t + h`` is already known (Gauss-Seidel, iterations), it replaces the
oldest point (interpolation). The first ``p`` steps, which lack history, are iterated to the
coupling tolerance so that the start does not cost an order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .slaves import Slave

__all__ = ["Counters", "CosimError", "Coupling", "MasterAlgorithm", "Jacobi", "GaussSeidel", "IterativeCoupling",
           "NewtonCoupling", "ALGORITHMS", "FixedStep", "RichardsonControl", "EnergyControl", "EnergyMonitor",
           "algorithm_by_name"]


class CosimError(RuntimeError):
    """A co-simulation that cannot go on; the message says where, why and what to try."""

    def __init__(self, message: str, time: float | None = None, instance: str | None = None,
                 function: str | None = None, messages: list[str] | None = None) -> None:
        super().__init__(message)
        self.time, self.instance, self.function, self.messages = time, instance, function, messages or []


@dataclass
class Counters:
    """Counts and timings of a run (all reported in the metadata)."""

    steps: int = 0
    rejected_steps: int = 0
    iterations: int = 0
    rollbacks: int = 0
    jacobians: int = 0
    nonconverged_steps: int = 0
    init_iterations: int = 0
    fmu_calls: int = 0
    time_in_fmus: float = 0.0
    time_in_master: float = 0.0
    stepping_time: float = 0.0
    wall_time: float = 0.0

    @property
    def master_overhead(self) -> float:
        """Time of the stepping loop outside the FMU calls, relative to the time inside them."""
        return (self.stepping_time - self.time_in_fmus_stepping) / max(self.time_in_fmus_stepping, 1e-300)

    time_in_fmus_stepping: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain data."""
        return dict(self.__dict__)


def _divided(t0: float, times: tuple[float, ...], values: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Value, first and second derivative at ``t0`` of the polynomial through the points (newest first)."""
    v0 = values[0]
    if len(times) == 1:
        return v0, np.zeros_like(v0), np.zeros_like(v0)
    a0, a1 = times[0], times[1]
    f01 = (v0 - values[1]) / (a0 - a1)
    if len(times) == 2:
        return v0 + f01 * (t0 - a0), f01, np.zeros_like(v0)
    a2 = times[2]
    f12 = (values[1] - values[2]) / (a1 - a2)
    f012 = (f01 - f12) / (a0 - a2)
    return (v0 + f01 * (t0 - a0) + f012 * (t0 - a0) * (t0 - a1),
            f01 + f012 * ((t0 - a0) + (t0 - a1)), 2.0 * f012)


class Coupling:
    """Buffers, connections and coupled-signal polynomials of one co-simulation.

    Parameters
    ----------
    slaves : list of Slave
        The participants, in declaration order.
    connections : list of (source slave, output name, target slave, input name)
        Indices into ``slaves`` and variable names; every slave's ``input_names`` must list
        its connected inputs in connection order.
    extrapolation : int
        Polynomial order 0, 1 or 2 of the coupled inputs.
    """

    def __init__(self, slaves: list[Slave], connections: list[tuple[int, str, int, str]], extrapolation: int) -> None:
        if extrapolation not in (0, 1, 2):
            raise ValueError(f"extrapolation = {extrapolation!r}: must be 0, 1 or 2")
        self.slaves = slaves
        self.order = extrapolation
        offsets = np.cumsum([0] + [len(s.output_names) for s in slaves])
        self.output_offsets = offsets
        self.Y = np.zeros(int(offsets[-1]))
        self.output_names = tuple(f"{s.name}.{n}" for s in slaves for n in s.output_names)
        widths = [s.input_width for s in slaves]
        in_offsets = np.cumsum([0] + widths)
        self.inputs = np.zeros(int(in_offsets[-1]))
        self.input_offsets = in_offsets
        for i, slave in enumerate(slaves):
            slave.bind(self.inputs[in_offsets[i]:in_offsets[i + 1]], self.Y[offsets[i]:offsets[i + 1]])

        # Coupled signals: unique source outputs; each connection reads one.
        sources: list[int] = []
        self.signal_of_output: dict[int, int] = {}
        self.producer: list[int] = []
        consumers: list[list[tuple[int, int]]] = [[] for _ in slaves]  # per slave: (input position, signal)
        for src, output, dst, name in connections:
            y_index = int(offsets[src]) + slaves[src].output_names.index(output)
            if y_index not in self.signal_of_output:
                self.signal_of_output[y_index] = len(sources)
                sources.append(y_index)
                self.producer.append(src)
            consumers[dst].append((slaves[dst].input_names.index(name), self.signal_of_output[y_index]))
        self.source_index = np.array(sources, dtype=np.intp)
        self.producer = np.array(self.producer, dtype=np.intp)
        n_signals = len(sources)
        self.n_signals = n_signals
        self.signal_names = tuple(self.output_names[i] for i in sources)
        self.coef = np.zeros(3 * n_signals)  # [value | rate | rate2] at the start of the step
        self.take_index: list[np.ndarray] = []  # per slave: where its input array comes from in coef
        for i, slave in enumerate(slaves):
            ordered = sorted(consumers[i])
            if [p for p, _ in ordered] != list(range(len(slave.input_names))):
                raise ValueError(f"slave {slave.name}: inputs and connections do not match")
            signals = np.array([c for _, c in ordered], dtype=np.intp)
            parts = [signals] + ([signals + n_signals, signals + 2 * n_signals] if slave.supports_rates else [])
            self.take_index.append(np.concatenate(parts) if parts[0].size else np.zeros(0, dtype=np.intp))
        self.take_all = np.concatenate(self.take_index) if self.take_index else np.zeros(0, dtype=np.intp)
        self.signals_of_slave = [np.flatnonzero(self.producer == i) for i in range(len(slaves))]
        self.consumers_of_signal = [sorted({dst for dst in range(len(slaves))
                                            for _, c in consumers[dst] if c == s}) for s in range(n_signals)]
        self.history = np.zeros((3, n_signals))
        self.history_times = [0.0, 0.0, 0.0]
        self.history_count = 0
        # Absolute tolerances are relative to each signal's scale: its largest magnitude so far,
        # and never below its nominal value (FMI `nominal`, 1 by default), so that a signal
        # starting from zero does not get an absolute tolerance of zero.
        nominals = [slaves[src].nominal(name) for src, name in
                    ((int(self.producer[c]), self.output_names[sources[c]].split(".", 1)[1]) for c in range(n_signals))]
        self.scale = np.array(nominals, dtype=float)
        self.value_offset = np.zeros(n_signals)  # added to every value (energy-conserving correction)

    # ------------------------------------------------------------------ signals
    def signals(self) -> np.ndarray:
        """Current values of the coupled signals (a new array)."""
        return self.Y[self.source_index]

    def record_history(self, t: float) -> None:
        """Push the current coupled values as the newest communication point ``t``."""
        self.history[1:] = self.history[:-1]
        np.take(self.Y, self.source_index, out=self.history[0])
        self.history_times = [t] + self.history_times[:2]
        self.history_count = min(self.history_count + 1, 3)
        np.maximum(self.scale, np.abs(self.history[0]), out=self.scale)

    def snapshot(self) -> tuple:
        """Copy of the history (for rollback)."""
        return self.history.copy(), list(self.history_times), self.history_count, self.Y.copy(), self.scale.copy()

    def restore(self, snapshot: tuple) -> None:
        """Undo everything since :meth:`snapshot`."""
        history, times, count, outputs, scale = snapshot
        self.history[:] = history
        self.history_times = list(times)
        self.history_count = count
        self.Y[:] = outputs
        self.scale[:] = scale

    def _points(self, limit: int) -> tuple[tuple[float, ...], tuple[np.ndarray, ...]]:
        n = min(self.history_count, limit)
        return tuple(self.history_times[:n]), tuple(self.history[k] for k in range(n))

    def extrapolate(self, t: float, order: int | None = None) -> None:
        """Coefficients from the history (polynomial through the last ``order + 1`` points).

        ``t`` is the newest history point (the start of the step), so the value is the newest
        sample; the derivatives come from divided differences, written into ``coef`` in place.
        """
        order = min(self.order if order is None else order, self.history_count - 1)
        n = self.n_signals
        value, rate, rate2 = self.coef[:n], self.coef[n:2 * n], self.coef[2 * n:]
        history, times = self.history, self.history_times
        np.add(history[0], self.value_offset, out=value)
        if order == 0:
            rate.fill(0.0)
            rate2.fill(0.0)
            return
        np.subtract(history[0], history[1], out=rate)
        rate *= 1.0 / (times[0] - times[1])
        if order == 1:
            rate2.fill(0.0)
            return
        # P'(t0) = f01 + f012 (t0 - t1), P'' = 2 f012 with f012 = (f01 - f12) / (t0 - t2)
        f12 = (history[1] - history[2]) / (times[1] - times[2])
        np.subtract(rate, f12, out=rate2)
        rate2 *= 1.0 / (times[0] - times[2])
        rate += rate2 * (times[0] - times[1])
        rate2 *= 2.0

    def interpolate(self, t: float, h: float, ends: np.ndarray, signals: np.ndarray | None = None,
                    order: int | None = None) -> None:
        """Coefficients of ``signals`` (all by default) whose values at ``t + h`` are ``ends``."""
        order = self.order if order is None else order
        n = self.n_signals
        index = slice(None) if signals is None else signals
        if order == 0:
            value, rate, rate2 = ends, 0.0, 0.0
        else:
            times, values = self._points(order)
            values = tuple(v[index] for v in values)
            value, rate, rate2 = _divided(t, (t + h,) + times, (ends,) + values)
        self.coef[:n][index], self.coef[n:2 * n][index], self.coef[2 * n:][index] = value, rate, rate2
        self.coef[:n][index] += self.value_offset[index]

    def end_values(self, h: float) -> np.ndarray:
        """Values of the current polynomials at ``t + h`` (the predicted end values)."""
        n = self.n_signals
        return self.coef[:n] + h * (self.coef[n:2 * n] + 0.5 * h * self.coef[2 * n:])

    def push_all(self) -> None:
        """Fill every slave's inputs from the coefficients (one gather) and send them."""
        if self.take_all.size:
            np.take(self.coef, self.take_all, out=self.inputs)
        for slave in self.slaves:
            if slave.input_names:
                slave.push_inputs()

    def push(self, i: int) -> None:
        """Fill slave ``i``'s inputs from the coefficients and send them."""
        slave = self.slaves[i]
        if self.take_index[i].size:
            start, stop = self.input_offsets[i], self.input_offsets[i + 1]
            np.take(self.coef, self.take_index[i], out=self.inputs[start:stop])
            slave.push_inputs()

    def step_slave(self, i: int, t: float, h: float) -> None:
        """Push inputs, step and pull outputs of slave ``i``."""
        self.push(i)
        self.slaves[i].do_step(t, h)
        self.slaves[i].pull_outputs()

    def normalized_change(self, new: np.ndarray, old: np.ndarray, rtol: float, atol: float,
                          signals: np.ndarray | None = None) -> float:
        """``max |new - old| / (atol * scale + rtol * |new|)`` over the coupled signals (or ``signals``)."""
        if new.size == 0:
            return 0.0
        scale = np.maximum(self.scale if signals is None else self.scale[signals], np.abs(new))
        return float(np.max(np.abs(new - old) / (atol * scale + rtol * np.abs(new) + 1e-300)))


class MasterAlgorithm:
    """Base of the master algorithms: one macro step at a time (see the module docstring).

    Parameters
    ----------
    rtol, atol : float
        Coupling tolerance of the iterative algorithms: the change of every coupled signal
        between iterations must be below ``atol * scale + rtol * |y|`` (``scale`` is the
        signal's largest magnitude so far).
    max_iterations : int
        Iteration limit per step (iterative and Newton coupling, and the start-up steps).
    on_nonconvergence : str
        ``"error"`` (stop the run) or ``"warn"`` (count it and go on).
    """

    name: ClassVar[str] = ""

    def __init__(self, rtol: float = 1e-10, atol: float = 1e-12, max_iterations: int = 30,
                 on_nonconvergence: str = "error", **options: Any) -> None:
        if options:
            raise ValueError(f"algorithm {self.name}: unknown option(s) {sorted(options)}")
        if on_nonconvergence not in ("error", "warn"):
            raise ValueError(f"on_nonconvergence = {on_nonconvergence!r}: must be 'error' or 'warn'")
        self.rtol, self.atol, self.max_iterations = rtol, atol, max_iterations
        self.on_nonconvergence = on_nonconvergence
        self.counters: Counters | None = None

    def settings(self) -> dict[str, Any]:
        """The algorithm's settings for the metadata."""
        return {"rtol": self.rtol, "atol": self.atol, "max_iterations": self.max_iterations,
                "on_nonconvergence": self.on_nonconvergence}

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        """Called once before the first step."""
        self.counters = counters
        self.sources = [i for i, s in enumerate(coupling.slaves) if not s.has_inputs]
        self.others = [i for i, s in enumerate(coupling.slaves) if s.has_inputs]

    def step(self, coupling: Coupling, t: float, h: float) -> int:  # pragma: no cover - abstract
        """Advance every slave from ``t`` to ``t + h``; return the iterations used."""
        raise NotImplementedError

    def start_up_step(self, coupling: Coupling, t: float, h: float) -> int:
        """A step without enough history for the extrapolation order.

        Iterates with known end values to the coupling tolerance, so that the missing history
        does not cost an order; where the iteration does not converge (stiff coupling) the
        plain step is taken with the history there is.
        """
        iterations = IterativeCoupling.iterate(self, coupling, t, h, gauss_seidel=False, fallback=True)
        if iterations is None:
            return self.step(coupling, t, h)
        return iterations

    def _nonconverged(self, t: float, iterations: int, residual: float, hint: str) -> None:
        self.counters.nonconverged_steps += 1
        if self.on_nonconvergence == "error":
            raise CosimError(f"{self.name} coupling did not converge in the step from t = {t:.9g} s after "
                             f"{iterations} iterations (normalised residual {residual:.3g}); {hint}", time=t)


class Jacobi(MasterAlgorithm):
    """All slaves step in parallel on extrapolated inputs."""

    name = "jacobi"

    def step(self, coupling: Coupling, t: float, h: float) -> int:
        coupling.extrapolate(t)
        coupling.push_all()
        for slave in coupling.slaves:
            slave.do_step(t, h)
        for slave in coupling.slaves:
            slave.pull_outputs()
        return 1


def gauss_seidel_order(slaves: list[Slave], producers_of: list[set[int]]) -> list[int]:
    """Producers before consumers: Kahn's order, breaking cycles at the slave with fewest unmet inputs.

    ``producers_of[i]`` is the set of slaves whose outputs slave ``i`` consumes (through
    connections; the output dependencies decide nothing further here because every coupled
    output of a stepped slave is known at the end of the step, feedthrough or not).
    """
    remaining = list(range(len(slaves)))
    order: list[int] = []
    while remaining:
        ready = [i for i in remaining if producers_of[i] <= set(order) | {i}]
        pick = ready[0] if ready else min(remaining, key=lambda i: (len(producers_of[i] - set(order)), i))
        order.append(pick)
        remaining.remove(pick)
    return order


class GaussSeidel(MasterAlgorithm):
    """Slaves step one after another; each uses the new outputs of those before it.

    Parameters
    ----------
    order : list of str, optional
        Instance names in stepping order (default: derived from the connections).
    """

    name = "gauss-seidel"

    def __init__(self, order: list[str] | None = None, **options: Any) -> None:
        super().__init__(**options)
        self.order_names = order

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "order": self.order_names}

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        names = [s.name for s in coupling.slaves]
        if self.order_names is not None:
            unknown = [n for n in self.order_names if n not in names]
            if unknown or sorted(self.order_names) != sorted(names):
                raise ValueError(f"gauss-seidel order {self.order_names} must list every instance once: {names}")
            self.sequence = [names.index(n) for n in self.order_names]
        else:
            producers = [set() for _ in names]
            for signal, producer in enumerate(coupling.producer):
                for consumer in coupling.consumers_of_signal[signal]:
                    producers[consumer].add(int(producer))
            self.sequence = gauss_seidel_order(coupling.slaves, producers)
        self.order_names = [names[i] for i in self.sequence]
        # After slave i steps, only the signals that a slave later in the sequence reads need
        # their interpolated coefficients (the others are not read again in this step).
        position = {slave: k for k, slave in enumerate(self.sequence)}
        self._update = {i: np.array([c for c in coupling.signals_of_slave[i]
                                     if any(position[d] > position[i] for d in coupling.consumers_of_signal[c])],
                                    dtype=np.intp) for i in self.sequence}

    def step(self, coupling: Coupling, t: float, h: float) -> int:
        coupling.extrapolate(t)
        for i in self.sequence:
            coupling.step_slave(i, t, h)
            produced = self._update[i]
            if produced.size:
                coupling.interpolate(t, h, coupling.Y[coupling.source_index[produced]], produced)
        return 1


class IterativeCoupling(MasterAlgorithm):
    """Fixed-point iteration of Jacobi or Gauss-Seidel steps with rollback until the coupled
    signals at ``t + h`` stop changing (``atol * scale + rtol * |y|``).

    Parameters
    ----------
    base : str
        ``"jacobi"`` or ``"gauss-seidel"``: how slaves take each other's new values within an iteration.
    """

    name = "iterative"

    def __init__(self, base: str = "gauss-seidel", **options: Any) -> None:
        if base not in ("jacobi", "gauss-seidel"):
            raise ValueError(f"iterative base = {base!r}: must be 'jacobi' or 'gauss-seidel'")
        super().__init__(**options)
        self.base = base

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "base": self.base}

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        self._gs = GaussSeidel(order=None)
        self._gs.setup(coupling, counters)

    def step(self, coupling: Coupling, t: float, h: float) -> int:
        return self.iterate(self, coupling, t, h, gauss_seidel=self.base == "gauss-seidel")

    def start_up_step(self, coupling: Coupling, t: float, h: float) -> int:
        """Iterative coupling needs no history: its iterations interpolate."""
        return self.step(coupling, t, h)

    @staticmethod
    def iterate(algorithm: MasterAlgorithm, coupling: Coupling, t: float, h: float, gauss_seidel: bool,
                fallback: bool = False) -> int | None:
        """The fixed-point loop, shared with the start-up steps of every algorithm.

        With ``fallback``, a loop that does not converge restores every slave to ``t`` and
        returns ``None`` instead of reporting the failure.
        """
        counters = algorithm.counters
        source_states = [coupling.slaves[i].save_state() for i in algorithm.sources] if fallback else []
        for i in algorithm.sources:  # no inputs: their outputs at t + h are exact after one step
            coupling.slaves[i].do_step(t, h)
            coupling.slaves[i].pull_outputs()
        states = [coupling.slaves[i].save_state() for i in algorithm.others]
        coupling.extrapolate(t)
        ends = coupling.end_values(h)
        for i in algorithm.sources:
            produced = coupling.signals_of_slave[i]
            ends[produced] = coupling.Y[coupling.source_index[produced]]
        sequence = getattr(algorithm, "_gs", None)
        order = [i for i in (sequence.sequence if sequence else algorithm.others) if i in algorithm.others] \
            if gauss_seidel else algorithm.others
        residual = math.inf
        try:
            for iteration in range(1, algorithm.max_iterations + 1):
                if iteration > 1:
                    for i, state in zip(algorithm.others, states, strict=True):
                        coupling.slaves[i].restore_state(state, t)
                    counters.rollbacks += 1
                coupling.interpolate(t, h, ends)
                if gauss_seidel:  # later slaves see the new outputs of earlier ones within the iteration
                    for i in order:
                        coupling.step_slave(i, t, h)
                        produced = coupling.signals_of_slave[i]
                        if produced.size:
                            coupling.interpolate(t, h, coupling.Y[coupling.source_index[produced]], produced)
                else:
                    for i in order:
                        coupling.push(i)
                        coupling.slaves[i].do_step(t, h)
                    for i in order:
                        coupling.slaves[i].pull_outputs()
                new = coupling.signals()
                residual = coupling.normalized_change(new, ends, algorithm.rtol, algorithm.atol)
                counters.iterations += 1
                ends = new
                if residual <= 1.0:
                    return iteration
            if fallback:
                for i, state in zip(algorithm.others, states, strict=True):
                    coupling.slaves[i].restore_state(state, t)
                for i in algorithm.sources:  # stepped above; the plain step steps them again
                    coupling.slaves[i].restore_state(source_states[algorithm.sources.index(i)], t)
                counters.rollbacks += 1
                return None
            algorithm._nonconverged(t, algorithm.max_iterations, residual,
                                    "try newton coupling or a smaller step")
            return algorithm.max_iterations
        finally:
            for i, state in zip(algorithm.others, states, strict=True):
                coupling.slaves[i].free_state(state)
            for i, state in zip(algorithm.sources if fallback else [], source_states, strict=True):
                coupling.slaves[i].free_state(state)


class NewtonCoupling(MasterAlgorithm):
    """Newton iteration on the coupled signals at ``t + h``: ``G(Y) = Y`` where ``G`` steps every
    slave (after rollback) with inputs interpolated to the end values ``Y``.

    The interface Jacobian ``dG/dY`` comes from finite differences, one rolled-back step of the
    consumers of each signal per column; it is reused while the iteration converges quickly
    and recomputed after a step-size change or a slow iteration.

    Parameters
    ----------
    reuse_jacobian : bool
        Keep the Jacobian between steps (modified Newton).
    """

    name = "newton"

    def __init__(self, reuse_jacobian: bool = True, **options: Any) -> None:
        super().__init__(**options)
        self.reuse_jacobian = reuse_jacobian
        self._jacobian: np.ndarray | None = None
        self._jacobian_step: float | None = None

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "reuse_jacobian": self.reuse_jacobian}

    def start_up_step(self, coupling: Coupling, t: float, h: float) -> int:
        """Newton coupling needs no history: its iterations interpolate."""
        return self.step(coupling, t, h)

    def setup(self, coupling: Coupling, counters: Counters) -> None:
        super().setup(coupling, counters)
        source_set = set(self.sources)
        self.unknown = np.array([s for s in range(coupling.n_signals) if int(coupling.producer[s]) not in source_set],
                                dtype=np.intp)

    def _evaluate(self, coupling: Coupling, t: float, h: float, ends: np.ndarray, states: list,
                  slaves: list[int], first: bool) -> np.ndarray:
        if not first:
            for i in slaves:
                coupling.slaves[i].restore_state(states[self.others.index(i)], t)
            self.counters.rollbacks += 1
        coupling.interpolate(t, h, ends)
        for i in slaves:
            coupling.push(i)
            coupling.slaves[i].do_step(t, h)
        for i in slaves:
            coupling.slaves[i].pull_outputs()
        return coupling.signals()

    def step(self, coupling: Coupling, t: float, h: float) -> int:
        for i in self.sources:
            coupling.slaves[i].do_step(t, h)
            coupling.slaves[i].pull_outputs()
        states = [coupling.slaves[i].save_state() for i in self.others]
        try:
            coupling.extrapolate(t)
            ends = coupling.end_values(h)
            known = np.setdiff1d(np.arange(coupling.n_signals), self.unknown)
            ends[known] = coupling.Y[coupling.source_index[known]]
            unknown = self.unknown
            first = True
            residual = math.inf
            recomputed = False
            if self._jacobian is None or not self.reuse_jacobian or self._jacobian_step != h:
                self._jacobian = self._finite_difference_jacobian(coupling, t, h, ends, states)
                recomputed = True
                first = False
            for iteration in range(1, self.max_iterations + 1):
                result = self._evaluate(coupling, t, h, ends, states, self.others, first)
                first = False
                self.counters.iterations += 1
                change = result[unknown] - ends[unknown]
                residual = coupling.normalized_change(result[unknown], ends[unknown], self.rtol, self.atol,
                                                      unknown) if unknown.size else 0.0
                if residual <= 1.0:
                    return iteration
                if iteration == 4 and not recomputed:  # slow: the Jacobian is stale
                    self._jacobian = self._finite_difference_jacobian(coupling, t, h, ends, states)
                    recomputed = True
                try:
                    ends[unknown] -= np.linalg.solve(self._jacobian, change)
                except np.linalg.LinAlgError:
                    raise CosimError(f"newton coupling: singular interface Jacobian at t = {t:.9g} s", time=t) from None
            self._nonconverged(t, self.max_iterations, residual, "try a smaller step")
            return self.max_iterations
        finally:
            for i, state in zip(self.others, states, strict=True):
                coupling.slaves[i].free_state(state)

    def _finite_difference_jacobian(self, coupling: Coupling, t: float, h: float, ends: np.ndarray,
                                    states: list) -> np.ndarray:
        """``dG/dY - I`` over the unknown signals, by forward differences with rollback."""
        unknown = self.unknown
        base = self._evaluate(coupling, t, h, ends, states, self.others, first=False)[unknown]
        base_outputs = coupling.Y.copy()
        jacobian = -np.eye(unknown.size)
        for column, signal in enumerate(unknown):
            delta = 1e-7 * max(abs(ends[signal]), coupling.scale[signal], 1e-12)
            perturbed = ends.copy()
            perturbed[signal] += delta
            consumers = [i for i in coupling.consumers_of_signal[signal] if i in self.others]
            for i in consumers:
                coupling.slaves[i].restore_state(states[self.others.index(i)], t)
            self.counters.rollbacks += 1
            coupling.interpolate(t, h, perturbed)
            for i in consumers:
                coupling.step_slave(i, t, h)
            jacobian[:, column] += (coupling.signals()[unknown] - base) / delta
            # the next column starts from the unperturbed outputs; the slaves' states are restored
            # before every use, so only the output vector needs resetting
            coupling.Y[:] = base_outputs
        self.counters.jacobians += 1
        self._jacobian_step = h
        return jacobian


#: Name -> class of every master algorithm.
ALGORITHMS: dict[str, type[MasterAlgorithm]] = {cls.name: cls for cls in
                                                 (Jacobi, GaussSeidel, IterativeCoupling, NewtonCoupling)}


def algorithm_by_name(name: str, **options: Any) -> MasterAlgorithm:
    """An algorithm instance from its registry name."""
    try:
        cls = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}") from None
    return cls(**options)


# ---------------------------------------------------------------------- energy monitoring

class EnergyMonitor:
    """Energy residual across every power bond, per step and integrated.

    For a bond with effort ``e`` (a force) from slave A to slave B and flow ``f`` (a velocity)
    back, A sees the power ``e_A f_in,A`` and B the power ``e_in,B f_B``, each with its own
    output and the input polynomial it was given; in a monolithic model they are equal. Their
    difference integrated over a step by the trapezoidal rule is the step's energy residual
    (ECCO, Sadjina et al. 2017).

    Parameters
    ----------
    coupling : Coupling
    bonds : list of (effort signal, effort consumer slave, flow signal, flow consumer slave, name)
    correct : bool
        Add each step's residual back through the effort input of the next step (NEPCE-style).
    """

    def __init__(self, coupling: Coupling, bonds: list[tuple[int, int, int, int, str]], correct: bool = False) -> None:
        self.coupling = coupling
        self.names = [b[4] for b in bonds]
        self.effort = np.array([b[0] for b in bonds], dtype=np.intp)
        self.flow = np.array([b[2] for b in bonds], dtype=np.intp)
        # positions of the effort input of B and the flow input of A in the master's input array
        self.effort_in = np.array([self._input_position(b[1], b[0]) for b in bonds], dtype=np.intp)
        self.flow_in = np.array([self._input_position(b[3], b[2]) for b in bonds], dtype=np.intp)
        # where the rate and second derivative of each bond input sit (-1: the slave holds inputs)
        self._rate_positions = [self._rate_offsets(positions, [b[1] for b in bonds]) for positions in
                                (self.effort_in,)] + [self._rate_offsets(self.flow_in, [b[3] for b in bonds])]
        self.correct = correct
        self.total = np.zeros(len(bonds))
        self.total_abs = np.zeros(len(bonds))
        self.exchanged = np.zeros(len(bonds))
        self.last = np.zeros(len(bonds))
        self._start = np.zeros((2, len(bonds)))
        # One gather each per step: the bond outputs in Y, and the bond inputs' polynomial coefficients.
        self._y_index = np.concatenate([coupling.source_index[self.effort], coupling.source_index[self.flow]])
        (has_e, rate_e, rate2_e), (has_f, rate_f, rate2_f) = self._rate_positions
        self._input_index = np.concatenate([self.effort_in, rate_e, rate2_e, self.flow_in, rate_f, rate2_f])
        self._has = np.stack([has_e, has_f])

    def _input_position(self, slave: int, signal: int) -> int:
        index = np.flatnonzero(self.coupling.take_index[slave] == signal)
        return int(self.coupling.input_offsets[slave] + index[0])

    def _rate_offsets(self, positions: np.ndarray, slaves: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        widths = np.array([len(self.coupling.slaves[i].input_names) if self.coupling.slaves[i].supports_rates else 0
                           for i in slaves], dtype=np.intp)
        has = widths > 0
        return has.astype(float), np.where(has, positions + widths, positions), np.where(has, positions + 2 * widths,
                                                                                           positions)

    def begin_step(self) -> None:
        """Remember the bond outputs at the start of the step."""
        np.take(self.coupling.Y, self._y_index, out=self._start.reshape(-1))

    def end_step(self, h: float) -> np.ndarray:
        """Residual energy of the step just taken, per bond (J)."""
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
        return residual

    def apply_correction(self, h: float) -> None:
        """NEPCE-style: deliver the last residual through the effort inputs of the coming step.

        The effort value seen by B over the next step is raised by ``dE / (h f_B)``, so that B
        receives the energy it missed; skipped where the flow is too small to carry it.
        """
        if not self.correct:
            return
        offset = self.coupling.value_offset
        coupling = self.coupling
        flow = coupling.Y[coupling.source_index[self.flow]]
        safe = np.abs(flow) > 1e-3 * coupling.scale[self.flow]
        correction = np.where(safe, self.last / (h * np.where(safe, flow, 1.0)), 0.0)
        # Near a zero of the flow the division would inject huge efforts: limit the correction
        # to a tenth of the effort's scale and leave the rest of the residual uncorrected.
        limit = 0.1 * coupling.scale[self.effort]
        offset[self.effort] = np.clip(correction, -limit, limit)

    def snapshot(self) -> tuple:
        """Copy of the accumulated residuals (for rollback)."""
        return self.total.copy(), self.total_abs.copy(), self.exchanged.copy(), self.last.copy()

    def restore(self, snapshot: tuple) -> None:
        """Undo the residuals accumulated since :meth:`snapshot`."""
        self.total[:], self.total_abs[:], self.exchanged[:], self.last[:] = snapshot


# ---------------------------------------------------------------------- step control

class FixedStep:
    """Constant communication step (times ``start + k h``, never accumulated)."""

    name = "fixed"

    def settings(self) -> dict[str, Any]:
        return {"kind": self.name}


@dataclass
class RichardsonControl:
    """Error control by step doubling with rollback and a PI step-size controller.

    One step of ``H`` and two of ``H/2`` from the same state; their difference divided by
    ``2**q - 1`` (``q``: the global order of the coupling, extrapolation order + 1) estimates
    the error of the two half steps, normalised per coupled signal by
    ``atol * scale + rtol * |y|``. Steps are taken from the ladder ``h_max / 2**k`` so that
    the FMUs' cached step matrices are reused.
    """

    rtol: float = 1e-6
    atol: float = 1e-6
    h_min: float = 1e-9
    h_max: float | None = None
    safety: float = 0.9
    name: str = field(default="richardson", init=False)

    def settings(self) -> dict[str, Any]:
        return {"kind": self.name, "rtol": self.rtol, "atol": self.atol, "h_min": self.h_min, "h_max": self.h_max}


@dataclass
class EnergyControl:
    """Step control from the energy residual across the power bonds (ECCO-style).

    The normalised residual ``max_b |dE_b| / (atol + rtol |E_exchanged,b|)`` of each step
    sets the next step by a PI controller; a step above ``reject`` times the tolerance is
    rolled back and repeated smaller.
    """

    rtol: float = 1e-3
    atol: float = 1e-6
    h_min: float = 1e-6
    h_max: float | None = None
    reject: float = 4.0
    safety: float = 0.9
    name: str = field(default="energy", init=False)

    def settings(self) -> dict[str, Any]:
        return {"kind": self.name, "rtol": self.rtol, "atol": self.atol, "h_min": self.h_min,
                "h_max": self.h_max, "reject": self.reject}


def pi_factor(error: float, previous: float, order: int, safety: float) -> float:
    """PI step-size factor (Gustafsson): ``safety * err^(-0.7/(q+1)) * prev^(0.4/(q+1))``, in [0.2, 4]."""
    error = max(error, 1e-10)
    previous = max(previous, 1e-10)
    factor = safety * error ** (-0.7 / (order + 1)) * previous ** (0.4 / (order + 1))
    return min(4.0, max(0.2, factor))


def ladder(h: float, h_max: float) -> float:
    """The largest ``h_max / 2**k`` not above ``h``."""
    if h >= h_max:
        return h_max
    k = math.ceil(math.log2(h_max / h) - 1e-12)
    return h_max / 2**k
