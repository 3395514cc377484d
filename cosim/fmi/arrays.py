"""FMI 3.0 model variables as the scalar variables the master connects: arrays flattened into elements.

FMI 3.0 declares arrays (``<Float64 name="unit_force"><Dimension start="2"/></Float64>``) where
FMI 2.0 has one scalar per element; railcosim's FMI 2.0 export names them ``unit_force[1]``,
``unit_force[2]``. :func:`flatten_variables` gives every element of an FMI 3.0 array such a name
(1-based; ``a[i,j]`` for two dimensions, in FMI 3.0's row-major order), so that a system
description, an SSP archive and the master address FMI 2.0 and FMI 3.0 FMUs alike.
"""

from __future__ import annotations

import itertools
from typing import Any

__all__ = ["ElementVariable", "flatten_variables"]

#: FMI 3.0 variable types by the FMI 2.0 type the master treats them as.
_SCALAR_TYPES = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String",
                 "Enumeration": "Enumeration"}
_SCALAR_TYPES.update({f"{sign}Int{bits}": "Integer" for sign in ("", "U") for bits in (8, 16, 32, 64)})


class ElementVariable:
    """One scalar of an FMI 3.0 model: a scalar variable, or one element of an array variable.

    Reads like fmpy's ``ModelVariable`` of an FMI 2.0 model (``name``, ``type`` as FMI 2.0 names it,
    ``start`` of this element, every other attribute the array's own).

    Parameters
    ----------
    variable : fmpy ModelVariable
        The FMI 3.0 variable (``valueReference`` is its own: an array's elements share it).
    name : str
        ``variable.name``, or ``name[i]`` for an element.
    offset : int
        The element's position in the array's row-major values (0 for a scalar).
    size : int
        The number of values of the variable (1 for a scalar).
    index : int
        The element's position among all scalars of the model (the importer's own reference).
    """

    def __init__(self, variable: Any, name: str, offset: int, size: int, index: int) -> None:
        self.variable, self.name, self.offset, self.size, self.index = variable, name, offset, size, index
        self.fmi3_type = variable.type
        self.type = _SCALAR_TYPES.get(variable.type, variable.type)
        starts = variable.start.split() if isinstance(variable.start, str) and size > 1 else [variable.start]
        # one start value for an array gives every element (as fmpy's own start parsing reads it)
        self.start = starts[offset] if len(starts) == size else starts[0]

    def __getattr__(self, attribute: str) -> Any:
        variable = self.__dict__.get("variable")
        if variable is None or attribute.startswith("__"):  # unpickling asks before __dict__ is filled
            raise AttributeError(attribute)
        return getattr(variable, attribute)

    def __repr__(self) -> str:
        return f"ElementVariable({self.name!r}, {self.fmi3_type}, vr={self.variable.valueReference})"


def _shape(variable: Any, by_reference: dict[int, Any]) -> tuple[int, ...]:
    """The array's shape from its dimensions (fixed, or a structural parameter's start value)."""
    shape = []
    for dimension in variable.dimensions:
        if dimension.start is not None:
            shape.append(int(dimension.start))
        else:
            holder = by_reference.get(dimension.valueReference)
            if holder is None or holder.start is None:
                raise ValueError(f"variable {variable.name}: dimension value reference {dimension.valueReference} "
                                 "names no structural parameter with a start value")
            shape.append(int(holder.start))
    return tuple(shape)


def flatten_variables(model_variables: list[Any]) -> list[ElementVariable]:
    """The scalars of an FMI 3.0 model, arrays flattened into ``name[i]`` elements, in declaration order."""
    by_reference = {v.valueReference: v for v in model_variables}
    scalars: list[ElementVariable] = []
    for variable in model_variables:
        if not variable.dimensions:
            scalars.append(ElementVariable(variable, variable.name, 0, 1, len(scalars)))
            continue
        shape = _shape(variable, by_reference)
        size = 1
        for extent in shape:
            size *= extent
        for offset, element in enumerate(itertools.product(*(range(1, extent + 1) for extent in shape))):
            name = f"{variable.name}[{','.join(str(i) for i in element)}]"
            scalars.append(ElementVariable(variable, name, offset, size, len(scalars)))
    return scalars

