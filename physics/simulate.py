"""Monolithic time-domain references of Eq. 2-17 (full) and Eq. 2-21 (reduced).

Two independent integrators of the same state-space system:

* :func:`simulate_exact`: exact discretisation (matrix exponential) for inputs held
  constant or varying linearly over each step (:mod:`physics.discretize`); the energy
  integrals are evaluated inside each step by Gauss-Legendre quadrature of the exact
  intra-step solution, so the energy balance closes to round-off.
* :func:`simulate_ivp`: ``scipy.integrate.solve_ivp`` (stiff ``Radau`` by default) with the
  excitation evaluated exactly at every stage; the energy integrals are integrated as
  extra states.

Both return a :class:`Trajectory`, the one result type of the references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .assembly import SecondOrderModel, StateSpace, assemble, to_state_space
from .discretize import ExactStepper
from .energy import POWER_NAMES, Signals, power_flows, signals_from_outputs, stored_energy
from .errors import ParameterError, check_finite, check_positive
from .excitation import BoundExcitation, Excitation
from .parameters import Vehicle
from .response import Response, fourier_amplitude

__all__ = ["Trajectory", "simulate_exact", "simulate_ivp", "time_grid", "fourier_amplitude"]


def time_grid(start: float, stop: float, step: float) -> np.ndarray:
    """``start + k * step`` for ``k = 0..K``; ``stop - start`` must be a whole number of steps.

    Times are computed as ``start + k h`` (never accumulated), so they cannot drift.
    """
    start = check_finite("start", start)
    stop = check_finite("stop", stop)
    step = check_positive("step", step)
    if not stop > start:
        raise ParameterError("stop", stop, f"must be > start ({start})")
    n_steps = round((stop - start) / step)
    if n_steps < 1 or not math.isclose(n_steps * step, stop - start, rel_tol=1e-9, abs_tol=1e-12):
        raise ParameterError("step", step, f"must divide stop - start = {stop - start} into whole steps")
    return start + step * np.arange(n_steps + 1)


@dataclass(frozen=True, eq=False)
class Trajectory(Response):
    """Time history of a monolithic reference run (a :class:`~railcosim.physics.response.Response`).

    Attributes
    ----------
    model : SecondOrderModel
    time : ndarray (K,)
        s.
    outputs : ndarray (K, n_y)
        ``y = [x, x', I]`` at every sample.
    inputs : ndarray (K, 1 + 2 n)
        ``u = [w, h, hdot]`` at every sample.
    energy : dict of ndarray (K,)
        Cumulative integrals from the start of every power flow of
        :data:`physics.energy.POWER_NAMES` (J).
    method : str
        How it was computed (``"exact-foh"``, ``"exact-zoh"``, ``"ivp-Radau"``, ...).
    """

    model: SecondOrderModel
    time: np.ndarray
    outputs: np.ndarray
    inputs: np.ndarray
    energy: dict[str, np.ndarray]
    method: str

    @property
    def signals(self) -> Signals:
        """The physical signals (:class:`physics.energy.Signals`)."""
        return signals_from_outputs(self.model, self.outputs, self.inputs)

    @property
    def source(self) -> str:
        """``"reference-full"`` or ``"reference-reduced"``."""
        return f"reference-{self.model.model}"

    def balance_residual(self) -> np.ndarray:
        """``(T + Pi)(t) - (T + Pi)(0) + int D' dt - int P dt`` (J): zero for an exact solution."""
        stored = self.stored_energy()
        return (stored - stored[0] + self.energy["D_mech"] + self.energy["D_elec"] - self.energy["P_in"])

    def last_period(self, period: float) -> slice:
        """Samples covering the last whole ``period`` (s), both ends included."""
        step = self.time[1] - self.time[0]
        per = round(period / step)
        if not math.isclose(per * step, period, rel_tol=1e-9) or per >= self.time.size:
            raise ParameterError("period", period, f"must be a whole number of steps ({step} s) within the run")
        return slice(self.time.size - 1 - per, self.time.size)

    def period_means(self, period: float) -> dict[str, float]:
        """Period averages of the power flows over the last ``period`` (from the exact energy integrals)."""
        window = self.last_period(period)
        first, last = window.start, window.stop - 1
        return {name: float((self.energy[name][last] - self.energy[name][first]) / period) for name in POWER_NAMES}


def _bound(vehicle: Vehicle, excitation: Excitation | BoundExcitation) -> BoundExcitation:
    return excitation if isinstance(excitation, BoundExcitation) else excitation.bind(vehicle)


def _initial_state(system: StateSpace, initial_state: np.ndarray | None) -> np.ndarray:
    if initial_state is None:
        return np.zeros(system.n_states)
    state = np.array(initial_state, dtype=float).reshape(-1)
    if state.shape != (system.n_states,) or not np.all(np.isfinite(state)):
        raise ParameterError("initial_state", state.tolist(), f"must be {system.n_states} finite numbers")
    return state


def simulate_exact(vehicle: Vehicle, excitation: Excitation | BoundExcitation, model: str = "full", *,
                   stop: float, step: float, start: float = 0.0, hold: str = "linear",
                   initial_state: np.ndarray | None = None, quadrature_nodes: int = 5) -> Trajectory:
    """Exact discretisation of the monolithic model with held or linearly varying inputs.

    Parameters
    ----------
    vehicle, excitation
        The system and its excitation (bound to the vehicle here if needed).
    model : str
        ``"full"`` (Eq. 2-17) or ``"reduced"`` (Eq. 2-21).
    stop, step, start : float
        Time span and step in s; ``stop - start`` must be a whole number of steps.
    hold : str
        ``"linear"`` (first-order hold between samples of ``u``: exact for piecewise-linear
        inputs, O(h^2) for smooth ones) or ``"constant"`` (zero-order hold).
    initial_state : ndarray, optional
        State ``s(start)``; zero (rest) by default.
    quadrature_nodes : int
        Gauss-Legendre nodes per step for the energy integrals.
    """
    if hold not in ("linear", "constant"):
        raise ParameterError("hold", hold, "must be 'linear' or 'constant'")
    second_order = assemble(vehicle, model)
    system = to_state_space(second_order)
    source = _bound(vehicle, excitation)
    time = time_grid(start, stop, step)
    h = time[1] - time[0]
    inputs = source(time)
    rates = np.diff(inputs, axis=0) / h if hold == "linear" else np.zeros_like(inputs[:-1])
    held = inputs[:-1]

    stepper = ExactStepper(system.A, system.B)
    phi, gamma0, gamma1, _ = stepper.matrices(h)
    forcing = held @ gamma0.T + rates @ gamma1.T
    states = np.empty((time.size, system.n_states))
    states[0] = _initial_state(system, initial_state)
    phi_t = phi.T
    for k in range(time.size - 1):
        states[k + 1] = states[k] @ phi_t + forcing[k]
    # With a zero-order hold the input is u_k on the whole step, also at its end.
    output_inputs = inputs if hold == "linear" else np.vstack([held, held[-1:]])
    outputs = states @ system.C.T + output_inputs @ system.D.T

    nodes, weights = np.polynomial.legendre.leggauss(quadrature_nodes)
    per_step = {name: np.zeros(time.size - 1) for name in POWER_NAMES}
    for node, weight in zip(0.5 * (nodes + 1.0), 0.5 * weights):
        phi_n, gamma0_n, gamma1_n, _ = stepper.matrices(node * h)
        inner_states = states[:-1] @ phi_n.T + held @ gamma0_n.T + rates @ gamma1_n.T
        inner_inputs = held + node * h * rates
        inner = signals_from_outputs(second_order, inner_states @ system.C.T + inner_inputs @ system.D.T,
                                     inner_inputs)
        for name, value in power_flows(second_order, inner).items():
            per_step[name] += weight * h * value
    energy = {name: np.concatenate([[0.0], np.cumsum(values)]) for name, values in per_step.items()}
    return Trajectory(second_order, time, outputs, output_inputs, energy, f"exact-{'foh' if hold == 'linear' else 'zoh'}")


def simulate_ivp(vehicle: Vehicle, excitation: Excitation | BoundExcitation, model: str = "full", *,
                 stop: float, step: float, start: float = 0.0, method: str = "Radau", rtol: float = 1e-10,
                 atol: float = 1e-12, initial_state: np.ndarray | None = None,
                 max_step: float = np.inf, quadrature_nodes: int = 5) -> Trajectory:
    """``solve_ivp`` reference for arbitrary excitations, sampled every ``step`` s.

    The excitation is evaluated exactly at every solver stage. The energy integrals are
    Gauss-Legendre quadratures of the solver's dense output over every solver step (split at
    the sample times), so the right-hand side stays the plain linear system and the exact
    Jacobian ``A`` can be passed to the implicit methods. ``method`` is any ``solve_ivp``
    method (``"Radau"`` and ``"BDF"`` are stiff, for small ``L``).
    """
    second_order = assemble(vehicle, model)
    system = to_state_space(second_order)
    source = _bound(vehicle, excitation)
    time = time_grid(start, stop, step)
    a, b, c, d = system.A, system.B, system.C, system.D

    def rhs(t: float, state: np.ndarray) -> np.ndarray:
        return a @ state + b @ source(t)

    options = {"jac": a} if method in ("Radau", "BDF", "LSODA") else {}
    solution = solve_ivp(rhs, (time[0], time[-1]), _initial_state(system, initial_state), method=method,
                         dense_output=True, rtol=rtol, atol=atol, max_step=max_step, **options)
    if not solution.success:
        raise RuntimeError(f"solve_ivp ({method}) failed at t = {solution.t[-1]:g} s: {solution.message}")
    inputs = source(time)
    outputs = solution.sol(time).T @ c.T + inputs @ d.T

    # Energy integrals over the union of solver steps and sample times.
    breaks = np.union1d(solution.t, time)
    widths = np.diff(breaks)
    nodes, weights = np.polynomial.legendre.leggauss(quadrature_nodes)
    node_times = (breaks[:-1, None] + 0.5 * (nodes[None, :] + 1.0) * widths[:, None]).reshape(-1)
    node_inputs = source(node_times)
    node_signals = signals_from_outputs(second_order, solution.sol(node_times).T @ c.T + node_inputs @ d.T,
                                        node_inputs)
    sample_index = np.searchsorted(breaks, time)
    energy = {}
    for name, values in power_flows(second_order, node_signals).items():
        per_interval = (values.reshape(-1, quadrature_nodes) @ (0.5 * weights)) * widths
        energy[name] = np.concatenate([[0.0], np.cumsum(per_interval)])[sample_index]
    return Trajectory(second_order, time, outputs, inputs, energy, f"ivp-{method}")
