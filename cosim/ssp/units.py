"""Units of SSP and FMI values: SI base-unit exponents with an exact factor and offset.

Read from an SSP's ``ssc:Unit`` definitions (:func:`read_units`) and from an FMU's unit
definitions (:func:`fmu_unit`), so that a value written in one unit is converted into the
unit the FMU declares, in exact decimal arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from ..errors import SspError
from .namespaces import qname

__all__ = ["BASE_UNIT_FIELDS", "DIMENSIONLESS", "Unit", "conversion", "fmu_unit", "read_units"]

BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class Unit:
    """An SSP or FMI unit: SI base-unit exponents (``BASE_UNIT_FIELDS`` order), factor and offset.

    A value ``v`` in this unit is ``factor * v + offset`` in SI base units (FMI 2.0 2.2.2, SSP
    ``ssc:BaseUnit``). Factor and offset are exact fractions of the decimal text, so that a
    conversion rounds once (``3000000 g`` -> ``3000.0 kg`` exactly, where ``3e6 * 0.001``
    would rely on luck).
    """

    name: str
    exponents: tuple[int, ...]
    factor: Fraction = Fraction(1)
    offset: Fraction = Fraction(0)

    def describe(self) -> str:
        parts = [f"{field}^{exponent}" for field, exponent in zip(BASE_UNIT_FIELDS, self.exponents) if exponent]
        scale = "" if self.factor == 1 and self.offset == 0 else \
            f" x {float(self.factor):g}" + (f" + {float(self.offset):g}" if self.offset else "")
        return (" ".join(parts) or "dimensionless") + scale


DIMENSIONLESS = Unit("1", (0,) * len(BASE_UNIT_FIELDS))


def read_units(container: Any, where: str) -> dict[str, Unit]:
    """``{name: unit}`` of an ``ssd:Units`` or ``ssv:Units`` element (``None``: none)."""
    units: dict[str, Unit] = {}
    for element in ([] if container is None else container.iterfind(qname("ssc", "Unit"))):
        name = element.get("name")
        if not name:
            raise SspError(f"{where}: ssc:Unit without a name")
        base = element.find(qname("ssc", "BaseUnit"))
        if base is None:
            raise SspError(f"{where}: unit {name!r} has no ssc:BaseUnit")
        try:
            exponents = tuple(int(base.get(field, "0")) for field in BASE_UNIT_FIELDS)
            factor, offset = Fraction(base.get("factor", "1").strip()), Fraction(base.get("offset", "0").strip())
        except (ValueError, ZeroDivisionError):
            raise SspError(f"{where}: unit {name!r}: ssc:BaseUnit {dict(base.attrib)} holds a value that is not a "
                           "number (integer exponents, decimal factor and offset)") from None
        if factor == 0:
            raise SspError(f"{where}: unit {name!r}: ssc:BaseUnit factor = 0")
        try:
            float(factor), float(offset)
        except OverflowError:  # a decimal beyond a double's range (1e400): no value could be converted with it
            raise SspError(f"{where}: unit {name!r}: ssc:BaseUnit factor {base.get('factor', '1')!r} or offset "
                           f"{base.get('offset', '0')!r} is too large for a double") from None
        units[name] = Unit(name, exponents, factor, offset)
    return units


def fmu_unit(model: Any, variable: Any) -> Unit | None:
    """The unit the FMU declares for ``variable`` (dimensionless without one; ``None``: named, not defined)."""
    if not variable.unit:
        return DIMENSIONLESS
    for definition in model.model_description.unitDefinitions or []:
        if definition.name == variable.unit:
            base = definition.baseUnit
            if base is None:
                return Unit(variable.unit, DIMENSIONLESS.exponents)
            # fmpy parses factor and offset as floats: their shortest repr is the decimal the FMU wrote
            return Unit(variable.unit, tuple(int(getattr(base, field, 0) or 0) for field in BASE_UNIT_FIELDS),
                         Fraction(repr(float(base.factor))), Fraction(repr(float(base.offset))))
    return None


def conversion(source: Unit, target: Unit, where: str) -> tuple[Fraction, Fraction]:
    """``(factor, offset)`` taking a value in ``source`` to ``target``: ``target = factor * source + offset``.

    Exact: ``factor = fs / ft``, ``offset = (os - ot) / ft`` from the units' factors and offsets to
    SI base units (``degC`` to ``K``: 1 and 273.15). Units of different base-unit exponents
    (``m`` to ``s``) raise :class:`SspError` naming ``where``.
    """
    if source.exponents != target.exponents:
        raise SspError(f"{where}: unit {source.name!r} ({source.describe()}) cannot be converted to "
                       f"{target.name!r} ({target.describe()}): different base units")
    return source.factor / target.factor, (source.offset - target.offset) / target.factor
