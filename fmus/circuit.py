"""The ``HarvesterCircuit`` FMU (one instance per unit) and its parameter map, both directions.

* :class:`HarvesterCircuit`: coil (B l, r, L) in series with the load R and a capacitor
  (Eq. 2-5, 2-16), or with ``reduced = true`` the algebraic circuit of Eq. 2-6 (the reduced
  model, Eq. 2-21); physics from :class:`railcosim.physics.subsystems.CircuitSubsystem`.
* :func:`circuit_parameters`: physics -> FMU parameters.
* :func:`unit_fields_from_circuit`: FMU parameters -> the ``SuspensionUnit`` fields they define.

The capacitance is given as ``elastance = 1/Chat`` (1/F): 0 means no series capacitor
(``Chat = inf``), which a finite XML start value can express and ``inf`` cannot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ..physics.errors import ParameterError
from ..physics.parameters import PAPER_CE, SuspensionUnit
from ..physics.subsystems import CircuitSubsystem
from .common import renamed, unit_outputs
from .framework import RailcosimSlave, Variable

__all__ = ["HarvesterCircuit", "circuit_parameters", "unit_fields_from_circuit", "is_reduced"]

_DEFAULT_UNIT = SuspensionUnit()


def circuit_parameters(unit: SuspensionUnit, model: str = "full") -> dict[str, Any]:
    """FMU parameter values of a unit's circuit; ``model`` ``"full"`` (Eq. 2-17) or ``"reduced"`` (Eq. 2-21)."""
    return {"force_factor": unit.force_factor, "load_resistance": unit.load_resistance,
            "coil_resistance": unit.coil_resistance, "inductance": unit.inductance,
            "elastance": 0.0 if math.isinf(unit.capacitance) else 1.0 / unit.capacitance,
            "reduced": model == "reduced"}


def unit_fields_from_circuit(values: Mapping[str, Any]) -> dict[str, Any]:
    """``SuspensionUnit`` fields from HarvesterCircuit parameter values (missing ones keep the FMU defaults).

    Raises
    ------
    ParameterError
        For an elastance that is negative or not finite (named ``elastance``).
    """
    defaults = {v.name: v.start for v in HarvesterCircuit.PARAMETERS}
    value = {**defaults, **values}
    elastance = value["elastance"]
    if isinstance(elastance, bool) or not isinstance(elastance, (int, float)) or not math.isfinite(elastance) \
            or elastance < 0.0:
        raise ParameterError("elastance", elastance, "must be finite and >= 0 (1/Chat; 0 means no capacitor)")
    return {"force_factor": value["force_factor"], "load_resistance": value["load_resistance"],
            "coil_resistance": value["coil_resistance"], "inductance": value["inductance"],
            "capacitance": math.inf if elastance == 0.0 else 1.0 / elastance}


def is_reduced(values: Mapping[str, Any]) -> bool:
    """Whether HarvesterCircuit parameter values select the reduced model (Eq. 2-21)."""
    return bool(values.get("reduced", False))


class HarvesterCircuit(RailcosimSlave):
    """Harvester circuit of one unit: coil (B l, r, L) in series with load R and capacitor (Eq. 2-5, 2-16); reduced: Eq. 2-6."""

    STRUCTURE = "unit"
    PARAMETERS = (
        Variable("force_factor", "N/A", "B_I l_I: EMF per velocity (V s/m) and force per current (N/A)",
                 math.sqrt(PAPER_CE * _DEFAULT_UNIT.total_resistance)),
        Variable("load_resistance", "ohm", "R_I: energy collector", _DEFAULT_UNIT.load_resistance),
        Variable("coil_resistance", "ohm", "r_I: coil resistance", _DEFAULT_UNIT.coil_resistance),
        Variable("inductance", "H", "L_I: coil inductance (0: current algebraic)", _DEFAULT_UNIT.inductance),
        Variable("elastance", "1/F", "1/Chat_I: inverse series capacitance (0: no capacitor, Chat = inf)", 0.0),
        Variable("reduced", None, "true: reduced model I = B l (U' - Z')/(R + r) (Eq. 2-6), algebraic", False),
    )
    INPUTS = (
        Variable("body_velocity", "m/s", "U'_I: body velocity at the unit point (coil)", 0.0),
        Variable("bogie_velocity", "m/s", "Z'_I: bogie velocity (magnet)", 0.0),
    )
    # The model structure is static while `reduced` is a parameter: outputs that are algebraic in
    # the reduced mode (or with L = 0) declare the velocities, which FMI 2.0 allows ("may depend").
    _VELOCITIES = ("body_velocity", "bogie_velocity")
    OUTPUTS = unit_outputs([
        ("current", "A", "I_I: coil current", _VELOCITIES),
        ("em_force", "N", "Fem_I = B l I: force on the magnet (bogie), reaction on the coil (body)", _VELOCITIES),
        ("emf", "V", "e_I = B l (U' - Z'): induced voltage", _VELOCITIES),
        ("capacitor_voltage", "V", "Q / Chat", ()),
        ("charge", "C", "Q_I: charge through the circuit", ()),
        ("load_power", "W", "R I^2: harvested power", _VELOCITIES),
        ("coil_power", "W", "r I^2: power lost in the coil", _VELOCITIES),
        ("magnetic_energy", "J", "L I^2 / 2", _VELOCITIES),
        ("capacitor_energy", "J", "Q^2 / (2 Chat)", ()),
    ])

    def build_model(self) -> CircuitSubsystem:
        """The circuit subsystem from the parameters."""
        values = self.parameters()
        try:
            unit = SuspensionUnit(**unit_fields_from_circuit(values))
        except ParameterError as error:
            raise renamed(error, {"capacitance": "elastance"}) from None
        return CircuitSubsystem(unit, reduced=is_reduced(values))
