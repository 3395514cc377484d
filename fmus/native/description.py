"""The ``modelDescription.xml`` of a native FMU, FMI 2.0 or 3.0, and the FMI 3.0 ``buildDescription.xml``.

Both are written from the pythonfmu declaration (variables, docstring) and the FMU's
:class:`~railcosim.fmus.native.layout.Layout`; FMI 3.0 declares arrays where FMI 2.0 has
``name[1]`` .. ``name[n]``.
"""

from __future__ import annotations

import re
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from ..framework import FMU_COPYRIGHT, FMU_LICENSE, RATE2_UNITS, RATE_UNITS, UNITS, Variable
from .layout import Fmi3Variable, Layout, fmi3_variables

__all__ = ["LOG_CATEGORIES", "build_description3", "model_description2", "model_description3"]

#: The log categories of the native FMUs, ``(name, description)``, in the order of their bits in
#: ``core.c`` (generated into ``config.h``): FMI's standard names for messages by status. Every message
#: an FMU sends carries one of them, and is sent only while it is on (``loggingOn``, ``SetDebugLogging``).
LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings: why a call returned Warning"),
    ("logStatusError", "Errors: why a call returned Discard or Error (an illegal call sequence, a parameter, "
                       "input, step or FMU state refused), naming the function, the variable and the value"),
)


def _unit_of(variable: Variable) -> str | None:
    return variable.unit if variable.unit in UNITS else None


def _units_and_experiment(root: Element, units: set[str]) -> None:
    """``UnitDefinitions`` (SI base-unit exponents, :data:`UNITS`), ``LogCategories`` (:data:`LOG_CATEGORIES`)
    and the ``DefaultExperiment``, in the order both FMI versions' schemas require."""
    if units:
        definitions = SubElement(root, "UnitDefinitions")
        for name in sorted(units):
            unit = SubElement(definitions, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    categories = SubElement(root, "LogCategories")
    for name, description in LOG_CATEGORIES:
        SubElement(categories, "Category", name=name, description=description)
    SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.001")


def _document(root: Element) -> bytes:
    """The indented XML document of ``root``, UTF-8, with its declaration."""
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def model_description2(kind: str, declaration: type, layout: Layout, guid: str, identifier: str,
                       sources: list[str]) -> bytes:
    """FMI 2.0 ``modelDescription.xml`` from the declarations."""
    description = (declaration.__doc__ or kind).strip().splitlines()[0]
    root = Element("fmiModelDescription", fmiVersion="2.0", modelName=kind, guid=guid,
                   description=description + " (native)", author="railcosim", version="0.1.0",
                   copyright=FMU_COPYRIGHT, license=FMU_LICENSE,
                   generationTool="railcosim build-fmus --fmu-kind native", variableNamingConvention="structured",
                   numberOfEventIndicators="0")
    cosim = SubElement(root, "CoSimulation", modelIdentifier=identifier, needsExecutionTool="false",
                       canHandleVariableCommunicationStepSize="true", canInterpolateInputs="true",
                       maxOutputDerivativeOrder="0", canRunAsynchronuously="false",
                       canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true",
                       canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                       providesDirectionalDerivative="true")
    files = SubElement(cosim, "SourceFiles")
    for name in sources:
        SubElement(files, "File", name=name)
    _units_and_experiment(root, {_unit_of(v) for _, _, group in layout.groups for v in group if _unit_of(v)})
    variables = SubElement(root, "ModelVariables")
    references = layout.value_references()
    index: dict[str, int] = {}
    for prefix, _, group in layout.groups:
        for variable in group:
            attributes = {"name": variable.name, "valueReference": str(references[variable.name]),
                          "description": variable.description}
            if prefix in ("P", "B", "S"):
                attributes.update(causality="parameter", variability="fixed", initial="exact")
            elif prefix == "U":
                attributes.update(causality="input", variability="continuous")
            else:
                attributes.update(causality="output", variability="continuous", initial="calculated")
            scalar = SubElement(variables, "ScalarVariable", attributes)
            index[variable.name] = len(index) + 1
            if prefix == "B":
                SubElement(scalar, "Boolean", start="true" if variable.start else "false")
            elif prefix == "S":
                SubElement(scalar, "String", start=str(variable.start))
            else:
                real: dict[str, str] = {}
                if _unit_of(variable):
                    real["unit"] = variable.unit
                if prefix != "Y":
                    real["start"] = repr(float(variable.start))
                elif variable.nominal is not None:
                    real["nominal"] = repr(float(variable.nominal))
                SubElement(scalar, "Real", real)
    structure = SubElement(root, "ModelStructure")
    outputs = SubElement(structure, "Outputs")
    initial = SubElement(structure, "InitialUnknowns")
    parameters = sorted(index[v.name] for _, p, group in layout.groups if "PARAMETERS" in p for v in group)
    for variable in layout.outputs:
        direct = sorted(index[name] for name in variable.depends_on)
        SubElement(outputs, "Unknown", index=str(index[variable.name]), dependencies=" ".join(map(str, direct)))
        SubElement(initial, "Unknown", index=str(index[variable.name]),
                   dependencies=" ".join(map(str, sorted(parameters + direct))))
    return _document(root)


def model_description3(kind: str, declaration: type, layout: Layout, guid: str, identifier: str) -> bytes:
    """FMI 3.0 ``modelDescription.xml``: the same variables, arrays where FMI 2 has ``name[k]``."""
    description = (declaration.__doc__ or kind).strip().splitlines()[0]
    root = Element("fmiModelDescription", fmiVersion="3.0", modelName=kind, instantiationToken=guid,
                   description=description + " (native, FMI 3.0)", author="railcosim", version="0.1.0",
                   copyright=FMU_COPYRIGHT, license=FMU_LICENSE,
                   generationTool="railcosim build-fmus --fmu-kind native --fmi-version 3",
                   variableNamingConvention="structured")
    SubElement(root, "CoSimulation", modelIdentifier=identifier, needsExecutionTool="false",
               canBeInstantiatedOnlyOncePerProcess="false", canGetAndSetFMUState="true",
               canSerializeFMUState="true", providesDirectionalDerivatives="true",
               canHandleVariableCommunicationStepSize="true", maxOutputDerivativeOrder="0", hasEventMode="false",
               providesIntermediateUpdate="false", canReturnEarlyAfterIntermediateUpdate="false")
    variables = fmi3_variables(layout)

    def unit_of(variable: Fmi3Variable) -> str | None:
        unit = variable.elements[0].unit
        if variable.group == "rate":
            unit = RATE_UNITS.get(unit or "")
        elif variable.group == "rate2":
            unit = RATE2_UNITS.get(unit or "")
        return unit if unit in UNITS else None

    _units_and_experiment(root, {unit_of(v) for v in variables if unit_of(v)})
    model_variables = SubElement(root, "ModelVariables")
    reference_of = {}
    for vr, variable in enumerate(variables):
        for element in variable.elements:
            reference_of.setdefault((variable.group, element.name), vr)
    for vr, variable in enumerate(variables):
        first = variable.elements[0]
        text = first.description if not variable.array else re.sub(r"\b(unit|mode) \d+", r"each \1", first.description)
        if variable.group in ("rate", "rate2"):
            order = "first" if variable.group == "rate" else "second"
            text = f"{order} time derivative of the input over the next step (0: held input); FMI 3.0 has no " \
                   "input derivatives"
        attributes = {"name": variable.name, "valueReference": str(vr), "description": text}
        tag = {"bool": "Boolean", "string": "String"}.get(variable.group, "Float64")
        if variable.group == "time":
            attributes.update(causality="independent", variability="continuous")
        elif variable.group in ("real", "bool", "string"):
            attributes.update(causality="parameter", variability="fixed")
        elif variable.group in ("input", "rate", "rate2"):
            attributes.update(causality="input", variability="continuous")
        else:
            attributes.update(causality="output", variability="continuous", initial="calculated")
        if tag == "Float64" and unit_of(variable):
            attributes["unit"] = unit_of(variable)
        if variable.group == "output" and first.nominal is not None:
            attributes["nominal"] = repr(float(first.nominal))
        if variable.group in ("real", "input"):
            attributes["start"] = " ".join(repr(float(e.start)) for e in variable.elements)
        elif variable.group in ("rate", "rate2"):
            attributes["start"] = " ".join("0.0" for _ in variable.elements)
        elif variable.group == "bool":
            attributes["start"] = "true" if first.start else "false"
        element = SubElement(model_variables, tag, attributes)
        if variable.group == "string":
            SubElement(element, "Start", value=str(first.start))
        if variable.array:
            SubElement(element, "Dimension", start=str(len(variable.elements)))
    structure = SubElement(root, "ModelStructure")
    for vr, variable in enumerate(variables):
        if variable.group != "output":
            continue
        direct = sorted({reference_of[("input", name)] for e in variable.elements for name in e.depends_on})
        SubElement(structure, "Output", valueReference=str(vr), dependencies=" ".join(map(str, direct)))
    for vr, variable in enumerate(variables):
        if variable.group == "output":
            SubElement(structure, "InitialUnknown", valueReference=str(vr))
    return _document(root)


def build_description3(identifier: str) -> str:
    """FMI 3.0 ``sources/buildDescription.xml``: ``fmu.c`` in C99, linked with ``libm``."""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{identifier}">\n'
            '    <SourceFileSet language="C99">\n      <SourceFile name="fmu.c"/>\n    </SourceFileSet>\n'
            '    <Library name="m"/>\n  </BuildConfiguration>\n</fmiBuildDescription>\n')
