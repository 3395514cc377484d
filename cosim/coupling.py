"""The coupling: every buffer the master exchanges values through, and checkpoints of the slaves."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from .slaves.protocol import Slave

__all__ = ["Coupling", "Checkpoint"]


class Coupling:
    """Buffers, connections and coupled-signal polynomials of one co-simulation.

    :class:`Coupling` owns the output vector ``Y`` of all slaves, each slave's input array (views
    into one ``inputs`` array), the history of the coupled signals at past communication points
    and the polynomial coefficients ``coef`` (value, rate, second derivative at the start of the
    step) from which every coupled input is taken. Inputs vary over a step as the extrapolation
    (or interpolation) polynomial says; FMUs that follow the rate-companion convention
    (:mod:`railcosim.rates`) take the rate and the second derivative, other FMUs get the value
    held.

    ``offsets`` is added to every coupled value a consumer receives: it is zero unless a
    manipulator (:mod:`railcosim.cosim.observers`) changes the exchanged values, as the energy
    correction does.

    Only what is needed crosses the slave interface: after a step the connected outputs are read
    (``Y`` holds them; the others keep their last values), at a recording point (``recording``
    true, set by the run before the steps that end on one) the recorded outputs too
    (:meth:`Coupling.set_recorded`); the rate companions are sent only up to ``rate_level``, the
    highest derivative the current polynomials may have non-zero (0 at extrapolation order 0:
    the rates are sent once, then left at zero). :meth:`Coupling.pull_all` reads every output
    for a caller that needs them all.

    :meth:`Coupling.checkpoint` is the one way to save and restore slave states: a context
    manager that saves the states of some slaves (and, for step control, the coupling's own
    buffers), restores them on request (counted as a rollback) and frees them at the end.

    Parameters
    ----------
    slaves : list of Slave
        The participants, in declaration order.
    connections : list of (source slave, output name, target slave, input name)
        Indices into ``slaves`` and variable names; every slave's ``input_names`` must list
        its connected inputs in connection order.
    extrapolation : int
        Polynomial order 0, 1 or 2 of the coupled inputs.
    conversions : list of (float, float), optional
        ``(factor, offset)`` of each connection, in connection order: its input receives
        ``factor * value + offset`` and ``factor`` times the rates (a unit conversion). Default:
        none; only slaves with a converting input pay for it.
    """

    def __init__(self, slaves: list[Slave], connections: list[tuple[int, str, int, str]], extrapolation: int,
                 conversions: Sequence[tuple[float, float]] | None = None) -> None:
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
        # per slave with a converting input: (positions in its input array, factors, value positions, offsets)
        self.conversions: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        for (src, output, dst, name), (factor, offset) in zip(connections, conversions or ()):
            if factor == 1.0 and offset == 0.0:
                continue
            slave = slaves[dst]
            n_inputs, position = len(slave.input_names), slave.input_names.index(name)
            levels = 3 if slave.supports_rates else 1
            positions, factors, values, offsets_ = self.conversions.get(dst, (np.zeros(0, np.intp), np.zeros(0),
                                                                              np.zeros(0, np.intp), np.zeros(0)))
            self.conversions[dst] = (np.append(positions, [position + k * n_inputs for k in range(levels)]),
                                     np.append(factors, [factor] * levels), np.append(values, position),
                                     np.append(offsets_, offset))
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
        self._magnitude = np.zeros(n_signals)  # |newest values|, a buffer of record_history
        self.offsets = np.zeros(n_signals)  # added to every coupled value (set by manipulators)
        self.counters: Any = None  # the run's Counters (rollbacks), set by the master
        # Lean exchange: each slave reads its connected outputs after a step, and at a recording
        # point (``recording``) the recorded ones too; the inputs' companions up to ``rate_level``.
        self.recording = False
        self.rate_level = 2  # unknown until the first extrapolation: send everything
        self._step_outputs = [np.array(sorted(int(y) - int(offsets[i]) for y in sources if offsets[i] <= y
                                              < offsets[i + 1]), dtype=np.intp) for i in range(len(slaves))]
        self.set_recorded(np.arange(len(self.Y)))
        self._all_signals = np.arange(n_signals)

    def set_recorded(self, outputs: Sequence[int] | np.ndarray) -> None:
        """The positions in ``Y`` of the outputs a recording point needs (besides the connected ones)."""
        outputs = np.asarray(outputs, dtype=np.intp)
        offsets = self.output_offsets
        for i, slave in enumerate(self.slaves):
            own = outputs[(outputs >= offsets[i]) & (outputs < offsets[i + 1])] - offsets[i]
            slave.select_outputs(self._step_outputs[i].tolist(),
                                 sorted(set(self._step_outputs[i].tolist()) | set(own.tolist())))

    def pull(self, i: int) -> None:
        """Read slave ``i``'s connected outputs (and at a recording point its recorded ones) into ``Y``."""
        self.slaves[i].pull_coupled(self.recording)

    def pull_all(self) -> None:
        """Read every output of every slave into ``Y`` (for a caller that needs more than the connected ones)."""
        for slave in self.slaves:
            slave.pull_outputs()

    # ------------------------------------------------------------------ signals
    def signals(self) -> np.ndarray:
        """Current values of the coupled signals (a new array)."""
        return self.Y[self.source_index]

    def record_history(self, t: float) -> None:
        """Push the current coupled values as the newest communication point ``t``."""
        # Once a step, so written for numpy's per-call cost on these small arrays: row copies that do
        # not overlap (a shift of the whole block buffers it), method calls, no temporaries.
        history = self.history
        history[2] = history[1]
        history[1] = history[0]
        self.Y.take(self.source_index, out=history[0], mode="clip")  # clip: the indices are valid (no check)
        self.history_times = [t, self.history_times[0], self.history_times[1]]
        if self.history_count < 3:
            self.history_count += 1
        np.maximum(self.scale, np.abs(history[0], out=self._magnitude), out=self.scale)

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

    def extrapolate(self, t: float, order: int | None = None) -> None:
        """Coefficients from the history (polynomial through the last ``order + 1`` points).

        ``t`` is the newest history point (the start of the step), so the value is the newest
        sample; the derivatives come from divided differences, written into ``coef`` in place.
        """
        order = min(self.order if order is None else order, self.history_count - 1)
        n = self.n_signals
        value, rate, rate2 = self.coef[:n], self.coef[n:2 * n], self.coef[2 * n:]
        history, times = self.history, self.history_times
        np.add(history[0], self.offsets, out=value)
        self.rate_level = order  # every signal's coefficients are new: at most this derivative is non-zero
        if order == 0:
            self.coef[n:].fill(0.0)  # rates and second derivatives (one call)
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
        """Coefficients of ``signals`` (all by default) whose values at ``t + h`` are ``ends``.

        The polynomial through ``(t + h, ends)`` and the last ``order`` communication points, in
        Lagrange form at ``t``, which is the newest history point (the start of the step, as for
        :meth:`extrapolate`): the value is the newest sample, the derivatives weighted sums.
        """
        order = self.order if order is None else order
        n = self.n_signals
        coef = self.coef
        if signals is None:
            signals = self._all_signals
        value, rate, rate2 = coef[:n], coef[n:2 * n], coef[2 * n:]
        points = min(self.history_count, order)
        if points == 0:
            value[signals] = ends + self.offsets[signals]
            rate[signals] = 0.0
            rate2[signals] = 0.0
            return
        # the polynomial through points + 1 nodes: its derivatives up to ``points`` are non-zero
        self.rate_level = max(self.rate_level, min(points, 2))
        history = self.history
        v0 = history[0, signals]
        value[signals] = v0 + self.offsets[signals]
        if points == 1:
            rate[signals] = (ends - v0) * (1.0 / h)
            rate2[signals] = 0.0
            return
        v1 = history[1, signals]
        a0, a1, a2, b0, b1, b2 = self._lagrange_weights(h)
        rate[signals] = a0 * ends + a1 * v0 + a2 * v1
        rate2[signals] = b0 * ends + b1 * v0 + b2 * v1

    def _lagrange_weights(self, h: float) -> tuple[float, float, float, float, float, float]:
        """Weights of the first and second derivative at the node t of the nodes t + h, t, t - back
        (six divisions: cheaper than a cache)."""
        d1, d2 = h, self.history_times[0] - self.history_times[1]
        d02 = d1 + d2
        return (d2 / (d1 * d02), (d1 - d2) / (d1 * d2), -d1 / (d02 * d2),
                2.0 / (d1 * d02), -2.0 / (d1 * d2), 2.0 / (d02 * d2))

    def interpolation_plan(self, signals: np.ndarray) -> tuple:
        """Precomputed indices for :meth:`interpolate_produced` of ``signals`` (a sorted index array)."""
        signals = np.asarray(signals, dtype=np.intp)
        n, k = self.n_signals, signals.size
        return (signals, self.source_index[signals], np.concatenate([signals, n + signals]),
                np.concatenate([n + signals, 2 * n + signals]), np.zeros((3, k)), np.zeros((2, 3, k)),
                np.zeros((2, k)), np.zeros((2, 3, 1)))

    def interpolate_produced(self, t: float, h: float, plan: tuple) -> None:
        """:meth:`interpolate` of the plan's signals to their current outputs, right after :meth:`extrapolate`
        in the same step (Gauss-Seidel: after the producer stepped), with the same arithmetic.

        :meth:`extrapolate` at the start of the step left the values at the newest sample and the
        derivatives it does not use at zero, which is what :meth:`interpolate` would write again
        there; so only what changes is written, with a few whole-array calls per slave (the
        signals' end values and history rows gathered once, both derivatives in one product).
        """
        signals, sources, history_index, rate_index, nodes, products, derivatives, weights = plan
        points = min(self.history_count, self.order)
        coef = self.coef
        if points == 0:  # held inputs: the new value itself (the derivatives are zero already)
            coef[signals] = self.Y[sources] + self.offsets[signals]
            return
        self.rate_level = max(self.rate_level, min(points, 2))
        self.Y.take(sources, out=nodes[0], mode="clip")  # clip: indices built in interpolation_plan
        self.history.reshape(-1).take(history_index, out=nodes[1:].reshape(-1), mode="clip")
        if points == 1:
            coef[rate_index[:signals.size]] = (nodes[0] - nodes[1]) * (1.0 / h)
            return
        weights.reshape(-1)[:] = self._lagrange_weights(h)
        # [[a0 ends, a1 v0, a2 v1], [b0 ends, b1 v0, b2 v1]], summed in interpolate's order
        np.multiply(weights, nodes, out=products)
        np.add(products[:, 0], products[:, 1], out=derivatives)
        derivatives += products[:, 2]
        coef[rate_index] = derivatives.reshape(-1)

    def end_values(self, h: float) -> np.ndarray:
        """Values of the current polynomials at ``t + h`` (the predicted end values)."""
        n = self.n_signals
        return self.coef[:n] + h * (self.coef[n:2 * n] + 0.5 * h * self.coef[2 * n:])

    def push_all(self) -> None:
        """Fill every slave's inputs from the coefficients (one gather) and send them."""
        if self.take_all.size:
            self.coef.take(self.take_all, out=self.inputs, mode="clip")  # clip: valid indices, no check
            for i in self.conversions:
                self._convert(i)
        level = self.rate_level
        for slave in self.slaves:
            if slave.input_names:
                slave.push_coupled(level)

    def push(self, i: int) -> None:
        """Fill slave ``i``'s inputs from the coefficients and send them."""
        slave = self.slaves[i]
        if self.take_index[i].size:
            start, stop = self.input_offsets[i], self.input_offsets[i + 1]
            self.coef.take(self.take_index[i], out=self.inputs[start:stop], mode="clip")
            if i in self.conversions:
                self._convert(i)
            slave.push_coupled(self.rate_level)

    def _convert(self, i: int) -> None:
        """Slave ``i``'s gathered inputs into the units of its FMU: ``factor * value + offset``, ``factor * rate``."""
        positions, factors, values, offsets = self.conversions[i]
        own = self.inputs[self.input_offsets[i]:self.input_offsets[i + 1]]
        own[positions] *= factors
        own[values] += offsets

    def step_slave(self, i: int, t: float, h: float) -> None:
        """Push inputs, step and pull outputs of slave ``i``."""
        self.push(i)
        slave = self.slaves[i]
        slave.do_step(t, h)
        slave.pull_coupled(self.recording)

    def normalized_change(self, new: np.ndarray, old: np.ndarray, rtol: float, atol: float,
                          signals: np.ndarray | None = None) -> float:
        """``max |new - old| / (atol * scale + rtol * |new|)`` over the coupled signals (or ``signals``)."""
        if new.size == 0:
            return 0.0
        scale = np.maximum(self.scale if signals is None else self.scale[signals], np.abs(new))
        return float(np.max(np.abs(new - old) / (atol * scale + rtol * np.abs(new) + 1e-300)))

    # ------------------------------------------------------------------ sweeps
    def sweep_parallel(self, slaves: Sequence[int], t: float, h: float) -> None:
        """Jacobi-style: push every slave's inputs and step it, then pull all outputs."""
        for i in slaves:
            self.push(i)
            self.slaves[i].do_step(t, h)
        for i in slaves:
            self.slaves[i].pull_coupled(self.recording)

    def sweep_sequential(self, slaves: Sequence[int], t: float, h: float) -> None:
        """Gauss-Seidel-style: step the slaves in turn; each later one sees the new outputs of those before it."""
        for i in slaves:
            self.step_slave(i, t, h)
            produced = self.signals_of_slave[i]
            if produced.size:
                self.interpolate(t, h, self.Y[self.source_index[produced]], produced)

    # ------------------------------------------------------------------ checkpoints
    @contextmanager
    def checkpoint(self, t: float, slaves: Sequence[int] | None = None, *,
                   buffers: bool = False) -> Iterator["Checkpoint"]:
        """Save the states of ``slaves`` (all by default) at time ``t``; free them on leaving.

        With ``buffers`` the history, outputs and signal scales are saved too (a rollback of
        the whole coupling, as step control needs); without, only the slave states (the
        iterations within a step overwrite the buffers anyway).
        """
        saved = Checkpoint(self, t, range(len(self.slaves)) if slaves is None else slaves, buffers)
        try:
            yield saved
        finally:
            saved.free()


class Checkpoint:
    """Saved slave states (and optionally coupling buffers) at one time; see :meth:`Coupling.checkpoint`."""

    def __init__(self, coupling: Coupling, t: float, slaves: Sequence[int], buffers: bool) -> None:
        self.coupling, self.time = coupling, t
        self.slaves = list(slaves)
        self.states: dict[int, Any] = {}
        for i in self.slaves:
            self.states[i] = coupling.slaves[i].save_state()
        self.buffers = coupling.snapshot() if buffers else None

    def restore(self, slaves: Sequence[int] | None = None) -> None:
        """Return ``slaves`` (default: all saved ones, and the buffers if saved) to the checkpoint; one rollback."""
        for i in self.slaves if slaves is None else slaves:
            self.coupling.slaves[i].restore_state(self.states[i], self.time)
        if slaves is None and self.buffers is not None:
            self.coupling.restore(self.buffers)
        if self.coupling.counters is not None:
            self.coupling.counters.rollbacks += 1

    def free(self) -> None:
        """Release the saved states (called when the ``with`` block ends)."""
        for i, state in self.states.items():
            self.coupling.slaves[i].free_state(state)
        self.states = {}
