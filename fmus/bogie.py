"""The ``Bogie`` FMU (one instance per suspension unit) and its parameter map, both directions.

* :class:`Bogie`: bogie mass on the primary (k, c) and secondary (K, C) suspension (Eq. 2-15),
  physics from :class:`railcosim.physics.subsystems.BogieSubsystem`.
* :func:`bogie_parameters`: physics -> FMU parameters (a :class:`~railcosim.physics.SuspensionUnit`).
* :func:`unit_fields_from_bogie`: FMU parameters -> the ``SuspensionUnit`` fields they define.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..physics.parameters import SuspensionUnit
from ..physics.subsystems import BogieSubsystem
from .common import unit_outputs
from .framework import RailcosimSlave, Variable

__all__ = ["Bogie", "BOGIE_FIELDS", "bogie_parameters", "unit_fields_from_bogie"]

_DEFAULT_UNIT = SuspensionUnit()
#: The SuspensionUnit fields that are Bogie parameters (same names on both sides).
BOGIE_FIELDS = ("bogie_mass", "primary_stiffness", "primary_damping", "secondary_stiffness", "secondary_damping")


def bogie_parameters(unit: SuspensionUnit) -> dict[str, Any]:
    """FMU parameter values of a unit's bogie."""
    return {name: getattr(unit, name) for name in BOGIE_FIELDS}


def unit_fields_from_bogie(values: Mapping[str, Any]) -> dict[str, Any]:
    """``SuspensionUnit`` fields from Bogie parameter values (missing ones keep the defaults)."""
    return {name: values.get(name, getattr(_DEFAULT_UNIT, name)) for name in BOGIE_FIELDS}


class Bogie(RailcosimSlave):
    """Bogie of one suspension unit: bogie mass on primary (k, c) and secondary (K, C) suspension (Eq. 2-15)."""

    STRUCTURE = "unit"
    PARAMETERS = (
        Variable("bogie_mass", "kg", "m_I + m_I^b: bogie and magnet mass", _DEFAULT_UNIT.bogie_mass),
        Variable("primary_stiffness", "N/m", "k_I: bogie to track", _DEFAULT_UNIT.primary_stiffness),
        Variable("primary_damping", "N.s/m", "c_I: bogie to track", _DEFAULT_UNIT.primary_damping),
        Variable("secondary_stiffness", "N/m", "K_I: body to bogie", _DEFAULT_UNIT.secondary_stiffness),
        Variable("secondary_damping", "N.s/m", "C_I: mechanical damper body to bogie", _DEFAULT_UNIT.secondary_damping),
    )
    INPUTS = (
        Variable("body_displacement", "m", "U_I: body displacement at the unit point", 0.0),
        Variable("body_velocity", "m/s", "U'_I: body velocity at the unit point", 0.0),
        Variable("em_force", "N", "Fem_I = B l I: electromagnetic force of the harvester", 0.0),
        Variable("track_height", "m", "h_I: track height under the wheel", 0.0),
        Variable("track_velocity", "m/s", "h'_I: rate of the track height along the path", 0.0),
    )
    OUTPUTS = unit_outputs([
        ("displacement", "m", "Z_I: bogie displacement", ()),
        ("velocity", "m/s", "Z'_I: bogie velocity", ()),
        ("body_force", "N", "F_I = K (U - Z) + C (U' - Z') + Fem: force on the body, positive pulling it down",
         ("body_displacement", "body_velocity", "em_force")),
        ("track_power", "W", "Z' (k h + c h'): power delivered by the track excitation", ("track_height", "track_velocity")),
        ("kinetic_energy", "J", "m Z'^2 / 2", ()),
        ("potential_energy", "J", "K (U - Z)^2 / 2 + k Z^2 / 2", ("body_displacement",)),
        ("damper_power", "W", "C (U' - Z')^2 + c Z'^2: power dissipated by the dampers", ("body_velocity",)),
    ])

    def build_model(self) -> BogieSubsystem:
        """The bogie subsystem from the parameters."""
        return BogieSubsystem(SuspensionUnit(**unit_fields_from_bogie(self.parameters())))
