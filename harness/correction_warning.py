"""The warning before a scenario run with the energy correction at a step where it can make results worse.

The correction (:class:`railcosim.cosim.EnergyCorrection`) removes the part of the coupling
error that comes from each coupled input's integral over a step; the rest (the input's shape
within the step, and whatever else the error is made of) it leaves. A quantity whose error is
the sum of parts of opposite signs (the two units' errors in the summed harvested power, or the
common and the differential motion in one unit's relative velocity) gets worse when the removed
part was cancelling the other. Measured with ``railcosim study energy`` (docs/studies.md): never
worse while the step is at most :data:`MEASURED_SAFE` of the fastest oscillation (the step times
its angular frequency), worse above it on two of the shipped scenarios.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from railcosim.physics.assembly import assemble, to_state_space

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["CorrectionWarning", "correction_warning", "fastest_angular_frequency", "MEASURED_SAFE"]

#: The largest ``h * omega_max`` (rad: the step times the fastest angular frequency of the free
#: oscillations and the excitation), rounded up, at which the study measured the correction never
#: worse: 2 ms on the shipped scenarios (omega_max = 44.8 rad/s, 0.090 rad); it is worse at 0.134 rad
#: (case2_aero, Gauss-Seidel p = 2, 3 ms) and 0.224 rad (5 ms; docs/studies.md).
MEASURED_SAFE = 0.1


class CorrectionWarning(UserWarning):
    """The energy correction is on at a step where it was measured to make a result worse."""


def fastest_angular_frequency(scenario: Scenario) -> float:
    """``omega_max`` (rad/s): the largest of the free oscillations' angular frequencies ``|Im lambda|`` of
    the monolithic model (the poles of Eq. 2-17 or 2-21 in state-space form) and the excitation's."""
    poles = np.linalg.eigvals(to_state_space(assemble(scenario.vehicle, scenario.model)).A)
    fastest = float(np.max(np.abs(poles.imag), initial=0.0))
    for source in (scenario.excitation.track, scenario.excitation.aero):
        # harmonic sources have one angular frequency; profiles and random track none (the modes decide)
        omega = getattr(source, "angular_frequency", None)
        if isinstance(omega, (int, float)) and math.isfinite(omega):
            fastest = max(fastest, abs(float(omega)))
    return fastest


def correction_warning(scenario: Scenario) -> str | None:
    """The warning text when ``scenario`` runs with the energy correction beyond the measured range, else None.

    Only for fixed steps (a step controller's steps vary; its largest step is not known before the
    run) and runs with the correction; the criterion is ``h * omega_max > MEASURED_SAFE``
    (:func:`fastest_angular_frequency`).
    """
    if not scenario.energy_correction or scenario.step_control != "fixed":
        return None
    omega = fastest_angular_frequency(scenario)
    angle = scenario.step * omega
    if angle <= MEASURED_SAFE:
        return None
    return (f"the energy correction can make this run's results worse than without it at step {scenario.step:g} s: "
            "it removes the part of the coupling error that comes from each coupled input's integral over a step "
            "and leaves the rest (the input's shape within the step), so a quantity whose error adds parts of "
            "opposite signs (the units' errors in the summed P_load, or the common and the differential motion "
            "in one unit) gets worse when the removed part was cancelling the other; the step is "
            f"{angle:.3g} rad of the fastest oscillation ({omega:.3g} rad/s), above the {MEASURED_SAFE:g} rad up to "
            "which railcosim study energy measured it never worse (case2_aero, Gauss-Seidel p = 2: P_load "
            "x12.6 at 3 ms, x1.42 at 5 ms); take a step of at most "
            f"{MEASURED_SAFE / omega:.3g} s, or compare with a run without the correction")
