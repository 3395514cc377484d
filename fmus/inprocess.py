"""In-process versions of the railcosim FMUs for :class:`railcosim.cosim.slaves.InProcessSlave`.

:func:`register` is the target of the ``railcosim.inprocess`` entry point (``pyproject.toml``):
the generic master calls it the first time an in-process slave is asked for, and it registers
one factory per FMU model name, which picks the class for the FMU's build structure (number
of units and modes, read from its variables).
"""

from __future__ import annotations

import re
from typing import Any

from .body import vehicle_body_class
from .bogie import Bogie
from .circuit import HarvesterCircuit
from .excitation import excitation_class

__all__ = ["register"]


def _count(model: Any, pattern: str) -> int:
    return sum(1 for name in model.variables if re.fullmatch(pattern, name))


def register() -> None:
    """Register VehicleBody, Excitation, Bogie and HarvesterCircuit with the generic master."""
    from ..cosim.slaves import register_inprocess

    register_inprocess("VehicleBody", lambda model: vehicle_body_class(
        n_units=_count(model, r"unit_force\[\d+\]"), n_modes=_count(model, r"modal_force\[\d+\]")))
    register_inprocess("Excitation", lambda model: excitation_class(n_units=_count(model, r"track_height\[\d+\]")))
    register_inprocess("Bogie", lambda model: Bogie)
    register_inprocess("HarvesterCircuit", lambda model: HarvesterCircuit)
