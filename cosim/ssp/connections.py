"""Units of SSP connections: the conversion a connection between connectors of different units makes.

Each end's unit is its connector's (``ssc:Real unit``, defined in the SSD's ``ssd:Units``), else
the unit the FMU declares for the variable (its ``UnitDefinitions``). A connection whose ends
have units of different factor or offset converts (:func:`connection_conversion`); one whose
units have different base-unit exponents (``m`` to ``s``), or whose unit is named but defined
nowhere, is refused naming the connection. An end with no unit at all (neither connector nor
FMU declares one) is not checked.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import SspError
from .units import Unit, conversion, fmu_unit

__all__ = ["ConnectionEnd", "UnitConversion", "connection_conversion", "connector_disagreement"]


@dataclass(frozen=True)
class ConnectionEnd:
    """One end of a connection: ``instance.variable``, its connector's unit (``None``: none) and the FMU model."""

    reference: str
    connector_unit: str | None
    model: Any  # FmuModel, or None when the FMU cannot be read (validation then names it)


@dataclass(frozen=True)
class UnitConversion:
    """A connection that converts units: the input receives ``factor * output + offset``."""

    source: str
    target: str
    source_unit: str
    target_unit: str
    factor: float
    offset: float

    def note(self) -> str:
        return (f"connection {self.source} -> {self.target}: {self.source_unit!r} to {self.target_unit!r}, "
                f"input = {self.factor!r} * output + {self.offset!r}")

    def as_dict(self) -> dict[str, Any]:
        return {"connection": f"{self.source} -> {self.target}", "from": self.source_unit, "to": self.target_unit,
                "factor": self.factor, "offset": self.offset}


def _end_unit(end: ConnectionEnd, ssd_units: Mapping[str, Unit], where: str) -> Unit | None:
    """The unit of one end (``None``: no unit declared anywhere, or the FMU cannot be read)."""
    variable = None
    if end.model is not None:
        variable = end.model.variables.get(end.reference.split(".", 1)[1])
    if end.connector_unit is not None:
        if end.connector_unit in ssd_units:
            return ssd_units[end.connector_unit]
        if variable is not None and variable.unit == end.connector_unit:
            declared = fmu_unit(end.model, variable)
            if declared is not None:
                return declared
            return Unit(end.connector_unit, ())  # named alike on both sides, defined nowhere: compared by name
        raise SspError(f"{where}: the connector {end.reference} has unit {end.connector_unit!r}, which ssd:Units "
                       "does not define: cannot tell whether the connection converts")
    if variable is None or not variable.unit:
        return None
    declared = fmu_unit(end.model, variable)
    return declared if declared is not None else Unit(variable.unit, ())


def connection_conversion(source: ConnectionEnd, target: ConnectionEnd, ssd_units: Mapping[str, Unit],
                          where: str) -> UnitConversion | None:
    """The unit conversion of the connection ``source -> target`` (``None``: none is needed).

    Raises
    ------
    SspError
        Units of different base-unit exponents, or a unit named without a definition where the
        other end's differs, naming the connection and both units.
    """
    text = f"{where}: connection {source.reference} -> {target.reference}"
    start, end = _end_unit(source, ssd_units, text), _end_unit(target, ssd_units, text)
    if start is None or end is None:
        return None
    if not start.exponents or not end.exponents:  # a unit known only by its name
        if start.name == end.name:
            return None
        raise SspError(f"{text}: unit {start.name!r} does not match {end.name!r} and "
                       f"{'neither is' if not start.exponents and not end.exponents else 'one is not'} defined "
                       "(ssd:Units or the FMU's UnitDefinitions): cannot convert")
    factor, offset = conversion(start, end, text)
    if factor == 1 and offset == 0:
        return None
    try:
        as_floats = float(factor), float(offset)
    except OverflowError:  # exact fractions of units whose scales are far apart (1e300 to 1e-300)
        raise SspError(f"{text}: unit {start.name!r} ({start.describe()}) to {end.name!r} ({end.describe()}): the "
                       "conversion's factor or offset is too large for a double") from None
    return UnitConversion(source.reference, target.reference, start.name, end.name, *as_floats)


def connector_disagreement(end: ConnectionEnd, ssd_units: Mapping[str, Unit]) -> str | None:
    """A warning when ``end``'s connector declares a unit other than the one its FMU declares for the variable.

    The connector's unit is the one taken (:func:`connection_conversion`), so the FMU's numbers are
    read in it; OMSimulator refuses such an archive ("Unit mismatch"). ``None``: they agree, or
    either is undeclared or undefined.
    """
    if end.connector_unit is None or end.connector_unit not in ssd_units or end.model is None:
        return None
    variable = end.model.variables.get(end.reference.split(".", 1)[1])
    declared = fmu_unit(end.model, variable) if variable is not None and variable.unit else None
    connector = ssd_units[end.connector_unit]
    if declared is None or (declared.exponents, declared.factor, declared.offset) == \
            (connector.exponents, connector.factor, connector.offset):
        return None
    return (f"the connector {end.reference} declares unit {connector.name!r} ({connector.describe()}) but its FMU "
            f"declares {declared.name!r} ({declared.describe()}) for the variable: the connector's unit is taken, "
            "so the FMU's values are read in it")
