"""One result interface for every way the vehicle is solved: co-simulation, monolithic reference, harmonic.

A :class:`Response` is a time history of the physical signals (:class:`~railcosim.physics.Signals`)
of one model; from it, and only here, come the paper's quantities:

* :meth:`Response.quantities`: the stored energies ``T`` and ``Pi`` (Eq. 2-22, with the
  magnetic and capacitor energy of the full model) and the power flows ``P_in``,
  ``D_mech``, ``D_elec``, ``P_load``, ``P_coil`` (Eq. 2-23, 2-9), per unit and in total;
* :meth:`Response.period_summary`: what a user reads: the amplitude of the displacement at
  every unit point at the excitation frequency and the period averages of the power flows,
  over the last excitation period.

A co-simulation becomes a Response through the FMU package's signal map
(:func:`railcosim.fmus.vehicle.response_of`), a monolithic run *is* one
(:class:`~railcosim.physics.simulate.Trajectory`), and a harmonic solution gives the same
:class:`PeriodSummary` exactly (:meth:`~railcosim.physics.harmonic.HarmonicSolution.period_summary`)
and samples as a Response (:meth:`~railcosim.physics.harmonic.HarmonicSolution.response`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .assembly import SecondOrderModel
from .energy import POWER_NAMES, Signals, power_flows, stored_energy, unit_power_flows

__all__ = ["Response", "SampledResponse", "Quantities", "PeriodSummary", "period_window", "fourier_amplitude"]



@dataclass(frozen=True, eq=False)
class Quantities:
    """The paper's quantities at every sample.

    Attributes
    ----------
    total : dict of str -> ndarray (K,)
        ``T``, ``Pi`` (J) and the power flows of :data:`POWER_NAMES` (W) of the whole vehicle.
    per_unit : dict of str -> ndarray (K, n)
        The unit parts of the power flows: ``P_track`` (the track's input through unit I),
        ``D_mech``, ``D_elec``, ``P_load``, ``P_coil`` (W); ``P_in`` adds the body's
        aerodynamic input ``P_aero`` in ``total``.
    """

    total: dict[str, np.ndarray]
    per_unit: dict[str, np.ndarray]


@dataclass(frozen=True)
class PeriodSummary:
    """What a run reports over one excitation period.

    Attributes
    ----------
    unit_amplitudes : ndarray (n,)
        Amplitude of the body displacement at every unit point ``X_I`` at the excitation
        frequency (m); the largest magnitude when the excitation is not a single harmonic.
    means : dict of str -> float
        Period averages of the power flows of :data:`POWER_NAMES` (W).
    unit_means : dict of str -> ndarray (n,)
        Period averages per unit of ``P_load`` and ``P_coil`` (W).
    window : tuple of float
        ``(start, end)`` of the averaged span (s).
    """

    unit_amplitudes: np.ndarray
    means: dict[str, float]
    unit_means: dict[str, np.ndarray]
    window: tuple[float, float]


def period_window(time: np.ndarray, period: float | None) -> slice:
    """Samples of the last whole period (both ends), or all samples.

    The window needs uniform samples spanning a whole number of steps per period; otherwise
    (or without a period) it is the whole run.
    """
    if period is None or time.size < 3:
        return slice(0, time.size)
    step = time[-1] - time[-2]
    samples = round(period / step)
    if samples < 2 or samples >= time.size or not np.allclose(np.diff(time[-samples - 1:]), step, rtol=1e-6):
        return slice(0, time.size)
    return slice(time.size - samples - 1, time.size)


def _trapezoid_mean(time: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Trapezoidal average over ``time`` (exact for the low harmonics of a periodic signal), column-wise."""
    span = time[-1] - time[0]
    if not span > 0:
        return values[-1]
    weights = np.diff(time)
    middle = 0.5 * (values[1:] + values[:-1])
    return np.tensordot(weights, middle, axes=(0, 0)) / span


def fourier_amplitude(time: np.ndarray, values: np.ndarray, angular_frequency: float) -> np.ndarray:
    """Amplitude of the ``angular_frequency`` component of ``values`` over whole periods.

    ``time`` must be uniform and span whole periods (last sample = first + n T); the
    trapezoidal rule is then exact for trigonometric polynomials of low degree.
    Works column-wise on 2-D ``values``.
    """
    t = time - time[0]
    weights = np.full(t.size, t[1] - t[0])
    weights[[0, -1]] *= 0.5
    span = t[-1]
    cos = np.cos(angular_frequency * t)[:, None]
    sin = np.sin(angular_frequency * t)[:, None]
    values2d = values.reshape(t.size, -1)
    a = 2.0 / span * (weights[:, None] * cos * values2d).sum(axis=0)
    b = 2.0 / span * (weights[:, None] * sin * values2d).sum(axis=0)
    return np.hypot(a, b).reshape(values.shape[1:])


class Response:
    """Time history of the physical signals of one model (see the module docstring).

    Subclasses provide the attributes ``model`` (the assembled :class:`SecondOrderModel`:
    vehicle parameters, full or reduced), ``time`` (K,) in s, ``signals`` (the physical
    :class:`Signals` at ``time``) and ``source`` (how it was computed: ``"cosim"``,
    ``"reference-full"``, ``"harmonic"``, ...); :class:`SampledResponse` holds them as given.
    """

    model: SecondOrderModel
    time: np.ndarray
    source: str

    @property
    def unit_displacements(self) -> np.ndarray:
        """Body displacement ``U_I(t)`` at every unit (K, n) in m."""  # noqa: D401
        return self.signals.q @ self.model.vehicle.modal.unit_mode_values.T

    def powers(self) -> dict[str, np.ndarray]:
        """Instantaneous power flows of the whole vehicle at the samples (W)."""
        return power_flows(self.model, self.signals)

    def stored_energy(self) -> np.ndarray:
        """``T + Pi`` at the samples (J)."""
        kinetic, potential = stored_energy(self.model, self.signals)
        return kinetic + potential

    def quantities(self) -> Quantities:
        """``T``, ``Pi`` and the power flows, per unit and in total (see :class:`Quantities`)."""
        signals = self.signals
        kinetic, potential = stored_energy(self.model, signals)
        return Quantities(total={"T": kinetic, "Pi": potential, **power_flows(self.model, signals)},
                          per_unit=unit_power_flows(self.model, signals))

    def period_summary(self, period: float | None) -> PeriodSummary:
        """Amplitudes at the unit points and mean power flows over the last ``period`` (s).

        The window is the last whole excitation period of uniformly sampled time (see
        :func:`period_window`); the amplitude is the Fourier amplitude at ``2 pi / period``
        there, the means are trapezoidal averages. Without a period (or with a window that
        does not fit), the whole run is averaged and the amplitude is the largest magnitude.
        """
        window = period_window(self.time, period)
        t = self.time[window]
        displacement = self.unit_displacements[window]
        if period is not None and math.isclose(t[-1] - t[0], period, rel_tol=1e-6):
            amplitudes = np.atleast_1d(fourier_amplitude(t, displacement, 2 * math.pi / period))
        else:
            amplitudes = np.max(np.abs(displacement), axis=0)
        signals = self.signals  # computed once: a Trajectory builds its Signals on every access
        units = unit_power_flows(self.model, signals)
        flows = power_flows(self.model, signals, units)
        means = {name: float(_trapezoid_mean(t, flows[name][window])) for name in POWER_NAMES}
        unit_means = {name: np.asarray(_trapezoid_mean(t, units[name][window])) for name in ("P_load", "P_coil")}
        return PeriodSummary(np.asarray(amplitudes, dtype=float), means, unit_means, (float(t[0]), float(t[-1])))


@dataclass(frozen=True, eq=False)
class SampledResponse(Response):
    """A :class:`Response` from given samples (a co-simulation's recorded signals, a sampled harmonic solution)."""

    model: SecondOrderModel
    time: np.ndarray
    signals: Signals
    source: str
