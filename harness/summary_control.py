"""Step control of the summary a user reads: which quantities a Richardson run holds to its tolerance.

A scenario run under ``master.step_control = "richardson"`` controls, besides its signals, the
period means of the powers its summary reports (``P_in``, ``P_load``, ``P_coil``: the FMU power
outputs of :func:`railcosim.fmus.vehicle.summary_power_outputs`, against the magnitude of their
mean over the last excitation period) by default. After the run :func:`summary_control_report`
says, per summary quantity, whether it was controlled; the run's summary, its ``metadata.json``
and a :class:`SummaryControlWarning` on stderr say when one was not.
"""

from __future__ import annotations

import warnings
from typing import Any

from railcosim import cosim
from railcosim.fmus.vehicle import summary_power_outputs

from .scenario import Scenario

__all__ = ["SummaryControlWarning", "summary_control_options", "summary_control_report", "AMPLITUDE_SIGNAL"]

#: The signal whose amplitude is the summary's ``U1_amplitude`` (the body at the front unit, X_1).
AMPLITUDE_SIGNAL = "body.displacement[1]"


class SummaryControlWarning(UserWarning):
    """A summary quantity of a step-controlled run that the step control did not hold to its tolerance."""


def summary_control_options(scenario: Scenario, outputs: set[str]) -> dict[str, Any]:
    """The Richardson options that control the summary's mean powers in a run of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Its period is the averaging window, its ``master.mean_floor`` the floor.
    outputs : set of str
        Every ``instance.output`` of the system (:func:`railcosim.harness.runner.system_outputs`);
        a sum whose outputs the system lacks (a foreign SSP system) is left out.
    """
    instances = {name.split(".", 1)[0] for name in outputs}
    names = {quantity: parts for quantity, parts in summary_power_outputs(instances).items()
             if parts and all(part in outputs for part in parts)}
    if not names:
        return {}
    return {"summary_means": names, "summary_window": scenario.period, "mean_floor": scenario.mean_floor}


def summary_control_report(scenario: Scenario, control: cosim.StepController) -> dict[str, dict[str, Any]] | None:
    """Per summary quantity, whether the run's step control held it to the tolerance (``None``: fixed steps).

    ``P_in``, ``P_load``, ``P_coil`` (the means): from the controller's running means over the
    last period (:meth:`railcosim.cosim.RichardsonControl.summary_report`), ``controlled: false``
    with a ``reason`` where the mean is below ``mean_floor`` times its integrand's peak or the
    controller did not control it. ``U1_amplitude``: controlled when its signal
    (:data:`AMPLITUDE_SIGNAL`) is one of the controlled signals. Energy control bounds the energy
    residual, no summary quantity: every one is reported not controlled. A
    :class:`SummaryControlWarning` names every quantity that was not.
    """
    if scenario.step_control == "fixed":
        return None
    report: dict[str, dict[str, Any]] = {}
    if isinstance(control, cosim.RichardsonControl):
        report.update(control.summary_report())
        for quantity in ("P_in", "P_load", "P_coil"):
            report.setdefault(quantity, {"controlled": False, "reason": "the system has no outputs to control it by"})
        signals = control.error_signals
        if signals is None or AMPLITUDE_SIGNAL in signals:
            report["U1_amplitude"] = {"controlled": True}
        else:
            report["U1_amplitude"] = {"controlled": False,
                                      "reason": f"master.error_signals leaves out {AMPLITUDE_SIGNAL}"}
    else:
        reason = f"{scenario.step_control} step control bounds the energy residual, not this quantity"
        report = {name: {"controlled": False, "reason": reason} for name in ("U1_amplitude", "P_in", "P_load", "P_coil")}
    reasons: dict[str, list[str]] = {}  # one reason for several values is said once
    for name, entry in report.items():
        if not entry["controlled"]:
            reasons.setdefault(entry["reason"], []).append(name)
    if reasons:
        warnings.warn(f"{scenario.name}: step control did not hold these summary values to rtol/atol: "
                      + "; ".join(f"{', '.join(names)} ({reason})" for reason, names in reasons.items()),
                      SummaryControlWarning, stacklevel=3)
    return report
