"""Writing a system description as an SSP 1.0 archive, for libcosim, OMSimulator, fmpy.ssp and our reader.

Every SSP 1.0 file is also a valid SSP 2.0 file. Besides the standard's elements the system
carries the step annotations of libcosim and OMSimulator, and the power bonds as a railcosim
annotation.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ...rates import companion_of
from ..errors import SspError
from ..system import Component, SystemDescription, split_reference
from .namespaces import BONDS_ANNOTATION, FMU_TYPE, NAMESPACES, OMS_ANNOTATION, OSP_ANNOTATION, PARAMETER_SET_TYPE, \
    SSD_NAME, format_double, qname
from .units import BASE_UNIT_FIELDS
from .values import format_value

__all__ = ["write_ssp"]

_CONNECTOR_TYPES = ("Real", "Integer", "Boolean")  # String outputs: fmpy.ssp cannot read them


def _parameter_set(component: Component, variables: Mapping[str, Any], standalone: bool) -> Any:
    from lxml import etree

    nsmap = {"ssv": NAMESPACES["ssv"], "ssc": NAMESPACES["ssc"]} if standalone else None
    parameter_set = etree.Element(qname("ssv", "ParameterSet"), nsmap=nsmap, version="1.0", name=component.name)
    parameters = etree.SubElement(parameter_set, qname("ssv", "Parameters"))
    for name, value in component.parameters.items():
        variable = variables[name]
        kind = "Integer" if variable.type == "Enumeration" else variable.type
        parameter = etree.SubElement(parameters, qname("ssv", "Parameter"), name=name)
        etree.SubElement(parameter, qname("ssv", kind),
                         value=format_value(variable.type, value, f"component {component.name!r}: {name}"))
    return parameter_set


def _resource_names(system: SystemDescription) -> dict[str, str]:
    """Archive name of every FMU file: ``resources/<file name>``, made unique where names clash."""
    names: dict[str, str] = {}
    used: set[str] = set()
    for component in system.components:
        source = str(Path(component.fmu).resolve())
        if source in names:
            continue
        stem, suffix = Path(source).stem, Path(source).suffix or ".fmu"
        candidate, n = f"resources/{stem}{suffix}", 1
        while candidate in used:
            n += 1
            candidate = f"resources/{stem}_{n}{suffix}"
        used.add(candidate)
        names[source] = candidate
    return names


def write_ssp(path: str | Path, system: SystemDescription, *, name: str = "railcosim",
              parameters: str = "inline", unconnected_inputs: bool = False,
              worker_threads: int | None = 1) -> Path:
    """Write ``system`` as an SSP 1.0 archive (for libcosim, OMSimulator, fmpy.ssp and our reader).

    Parameters
    ----------
    path : path
        The ``.ssp`` file to write (its folder is created).
    system : SystemDescription
        Validated first (its FMUs are opened; an invalid system raises
        :class:`~railcosim.cosim.system.SystemDescriptionError`).
    name : str
        Name of the system structure description and of its system.
    parameters : str
        ``"inline"`` (``ssd:ParameterValues`` inside the SSD) or ``"ssv"`` (one
        ``resources/<instance>.ssv`` parameter file per instance).
    unconnected_inputs : bool
        Also write connectors for inputs without a connection (``fmpy.ssp`` then wires them
        wrongly: it gives such an input the source of the connection found before it). Rate
        inputs (driven by our master's extrapolation) are never written.
    worker_threads : int or None
        ``numWorkerThreads`` of the OSP fixed-step annotation (libcosim); ``None`` leaves it
        to libcosim (one fewer than the number of cores). The step is written twice, equal:
        there and as OMSimulator's ``oms:FixedStepMaster stepSize``.

    Returns
    -------
    Path
        The archive written.

    Raises
    ------
    SspError
        A parameter value that the FMU's variable type cannot take, a bad option, or a connection
        that converts units (``Connection.factor``, ``offset``), which the file could not keep.
    """
    from lxml import etree

    if parameters not in ("inline", "ssv"):
        raise SspError(f"parameters = {parameters!r}: must be 'inline' or 'ssv'")
    if worker_threads is not None and (isinstance(worker_threads, bool) or not isinstance(worker_threads, int)
                                       or worker_threads < 1):
        raise SspError(f"worker_threads = {worker_threads!r}: must be a positive integer or None")
    validated = system.validate()
    converting = [c for c in system.connections if c.converts]
    if converting:  # its connectors carry the FMUs' units: a conversion would be lost in the file
        c = converting[0]
        raise SspError(f"connection {c.source} -> {c.target} converts (factor {c.factor!r}, offset {c.offset!r}): "
                       "write_ssp writes each connector in its FMU's unit and cannot say so; give the FMUs' "
                       "units or connect without conversion")
    path = Path(path)
    resources = _resource_names(system)
    connected_inputs = {c.target for c in system.connections}

    nsmap = {key: NAMESPACES[key] for key in ("ssd", "ssc", "ssv", "osp", "oms")}
    root = etree.Element(qname("ssd", "SystemStructureDescription"), nsmap=nsmap, version="1.0", name=name,
                         generationTool="railcosim")
    ssd_system = etree.SubElement(root, qname("ssd", "System"), name=name)
    elements = etree.SubElement(ssd_system, qname("ssd", "Elements"))
    units: dict[str, Any] = {}
    ssv_files: dict[str, bytes] = {}
    for component in system.components:
        model = validated.models[component.name]
        element = etree.SubElement(elements, qname("ssd", "Component"), name=component.name, type=FMU_TYPE,
                                   source=resources[str(Path(component.fmu).resolve())])
        connectors = etree.SubElement(element, qname("ssd", "Connectors"))
        definitions = {u.name: u for u in (model.model_description.unitDefinitions or [])}
        for variable in model.model_description.modelVariables:
            if variable.causality == "output":
                if variable.type not in _CONNECTOR_TYPES:
                    continue
            elif variable.causality == "input":
                if companion_of(variable.name, model.variables) is not None:
                    continue
                if f"{component.name}.{variable.name}" not in connected_inputs and not unconnected_inputs:
                    continue
                if variable.type not in _CONNECTOR_TYPES:
                    continue
            else:
                continue
            connector = etree.SubElement(connectors, qname("ssd", "Connector"), name=variable.name,
                                         kind=variable.causality)
            typed = etree.SubElement(connector, qname("ssc", variable.type))
            if variable.type == "Real" and variable.unit:
                typed.set("unit", variable.unit)
                units.setdefault(variable.unit, definitions.get(variable.unit))
        if not len(connectors):
            element.remove(connectors)
        if component.parameters:
            bindings = etree.SubElement(element, qname("ssd", "ParameterBindings"))
            parameter_set = _parameter_set(component, model.variables, standalone=parameters == "ssv")
            if parameters == "ssv":
                source = f"resources/{component.name}.ssv"
                etree.SubElement(bindings, qname("ssd", "ParameterBinding"), type=PARAMETER_SET_TYPE, source=source)
                ssv_files[source] = etree.tostring(parameter_set, xml_declaration=True, encoding="UTF-8",
                                                   pretty_print=True)
            else:
                binding = etree.SubElement(bindings, qname("ssd", "ParameterBinding"), type=PARAMETER_SET_TYPE)
                values = etree.SubElement(binding, qname("ssd", "ParameterValues"))
                values.append(parameter_set)
    if system.connections:
        connections = etree.SubElement(ssd_system, qname("ssd", "Connections"))
        for connection in system.connections:
            start_element, start_connector = split_reference(connection.source)
            end_element, end_connector = split_reference(connection.target)
            etree.SubElement(connections, qname("ssd", "Connection"), startElement=start_element,
                             startConnector=start_connector, endElement=end_element, endConnector=end_connector)
    annotations = etree.SubElement(ssd_system, qname("ssd", "Annotations"))
    # OMSimulator takes the system's type from this annotation (none: "[NewSystem] internal error") and reads
    # only the first ssc:Annotation of a system, so it comes first. "oms-ma" is its fixed-step master.
    oms = etree.SubElement(etree.SubElement(annotations, qname("ssc", "Annotation"), type=OMS_ANNOTATION),
                           qname("oms", "Annotations"))
    etree.SubElement(etree.SubElement(oms, qname("oms", "SimulationInformation")), qname("oms", "FixedStepMaster"),
                     description="oms-ma", stepSize=format_double(system.experiment.step), relativeTolerance="0.0001")
    if system.bonds is not None:
        annotation = etree.SubElement(annotations, qname("ssc", "Annotation"), type=BONDS_ANNOTATION)
        bonds = etree.SubElement(annotation, f"{{{NAMESPACES['rc']}}}Bonds", nsmap={"rc": NAMESPACES["rc"]})
        for bond in system.bonds:
            etree.SubElement(bonds, f"{{{NAMESPACES['rc']}}}Bond", effortSource=bond.effort.source,
                             effortTarget=bond.effort.target, flowSource=bond.flow.source,
                             flowTarget=bond.flow.target)
    if units:
        ssd_units = etree.SubElement(root, qname("ssd", "Units"))
        for unit_name in sorted(units):
            unit = etree.SubElement(ssd_units, qname("ssc", "Unit"), name=unit_name)
            base = getattr(units[unit_name], "baseUnit", None)
            attributes = {}
            if base is not None:
                attributes = {f: str(int(getattr(base, f))) for f in BASE_UNIT_FIELDS if getattr(base, f, 0)}
                if float(getattr(base, "factor", 1.0)) != 1.0:
                    attributes["factor"] = format_double(float(base.factor))
                if float(getattr(base, "offset", 0.0)) != 0.0:
                    attributes["offset"] = format_double(float(base.offset))
            etree.SubElement(unit, qname("ssc", "BaseUnit"), **attributes)
    experiment = system.experiment
    default = etree.SubElement(root, qname("ssd", "DefaultExperiment"), startTime=format_double(experiment.start),
                               stopTime=format_double(experiment.stop))
    annotations = etree.SubElement(default, qname("ssd", "Annotations"))
    annotation = etree.SubElement(annotations, qname("ssc", "Annotation"), type=OSP_ANNOTATION)
    algorithm = etree.SubElement(annotation, qname("osp", "Algorithm"))
    fixed = etree.SubElement(algorithm, qname("osp", "FixedStepAlgorithm"), baseStepSize=format_double(experiment.step))
    if worker_threads is not None:
        fixed.set("numWorkerThreads", str(worker_threads))

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(SSD_NAME, etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
        for source, arcname in resources.items():
            archive.write(source, arcname)
        for arcname, data in ssv_files.items():
            archive.writestr(arcname, data)
    tmp.replace(path)
    return path
