"""SSP 1.0 archives: write a :class:`~railcosim.cosim.system.SystemDescription` as ``.ssp``, read one back.

An SSP (System Structure and Parameterization 1.0) archive is a zip holding
``SystemStructure.ssd`` and the FMUs under ``resources/``. :func:`write_ssp` writes, for any
system description,

* one ``ssd:Component`` per instance, its FMU at ``resources/<file>.fmu`` (instances of one FMU
  share the file), its connectors and its parameter values: one ``ssd:ParameterBinding`` with
  an inline ``ssd:ParameterValues`` parameter set (``parameters="inline"``) or a
  ``resources/<instance>.ssv`` file (``parameters="ssv"``), each value typed as the FMU
  declares the variable (``ssv:Real``, ``ssv:Integer``, ``ssv:Boolean``, ``ssv:String``);
* connectors: every Real, Integer and Boolean output, and every connected input, each with
  its kind and type (``ssc:Real`` with the unit, declared in ``ssd:Units``);
* one ``ssd:Connection`` per connection;
* ``ssd:DefaultExperiment`` with start and stop time, and the step as the OSP annotation that
  libcosim reads (``osp:FixedStepAlgorithm baseStepSize``, with ``numWorkerThreads``);
* the power bonds, when the description gives them, as a railcosim annotation.

:func:`read_ssp` reads an archive (or an extracted folder, or its ``.ssd``) back into a
system description whose FMU paths point at extracted copies, so that a system edited in
another tool runs here: ``cosim.run(read_ssp(path), "jacobi")``.

Held inputs. The ``*_rate``/``*_rate2`` inputs of railcosim FMUs belong to our master (it
drives them from its extrapolation polynomials) and are not written as connectors. Another
tool leaves them at 0, so every coupled input is held over each step there: such a tool
computes what our master computes with ``extrapolation=0``.

What other importers accept (read from their sources):

* ``fmpy.ssp.simulate_ssp`` (fmpy 0.3) validates the SSD against the SSP 1.0 schema, runs a
  fixed-step Jacobi loop, and does not apply the components' parameter bindings: pass
  ``parameter_set=fmpy_parameter_set(system)``. It wires every declared input connector,
  and one without a connection silently takes the source of the connection found before it:
  inputs without a connection are therefore written as connectors only on request
  (``unconnected_inputs=True``). It cannot get or set String variables, so String outputs
  are not connectors.
* libcosim (``libcosimpy``) reads ``ssd:`` / ``ssv:`` / ``ssc:`` / ``osp:`` by their literal
  prefixes, which are the ones written here; it applies the first parameter binding of each
  component and needs a connector for both ends of every connection.
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote, urlparse

from ..rates import companion_of
from .system import Bond, Component, Connection, Experiment, SystemDescription, split_reference

__all__ = ["SSD_NAME", "NAMESPACES", "SspError", "write_ssp", "read_ssp", "fmpy_parameter_set", "format_value"]

#: The system structure description's name inside the archive.
SSD_NAME = "SystemStructure.ssd"
#: XML namespaces by the prefixes written (libcosim matches the prefixes literally).
NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "rc": "urn:railcosim:ssp:1",
}
_FMU_TYPE = "application/x-fmu-sharedlibrary"
_PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
_OSP_ANNOTATION = "com.opensimulationplatform"
_BONDS_ANNOTATION = "org.railcosim.bonds"
_CONNECTOR_TYPES = ("Real", "Integer", "Boolean")  # String outputs: fmpy.ssp cannot read them
_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class SspError(ValueError):
    """An SSP file that cannot be written or read; the message names what is wrong."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NAMESPACES[prefix]}}}{tag}"


# ---------------------------------------------------------------------- values

def _format_double(value: float) -> str:
    """``xs:double`` text that reads back to the same float (``repr`` is the shortest round trip)."""
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(float(value))


def format_value(kind: str, value: Any, where: str) -> str:
    """The SSV text of ``value`` for an FMU variable of type ``kind``."""
    try:
        if kind == "Real":
            if isinstance(value, bool):
                raise TypeError("a bool is not a Real")
            return _format_double(float(value))
        if kind in ("Integer", "Enumeration"):
            if isinstance(value, bool) or int(value) != value:
                raise TypeError("not an integer")
            return str(int(value))
        if kind == "Boolean":
            if isinstance(value, str):
                if value.strip().lower() not in ("true", "false", "1", "0"):
                    raise TypeError("not a boolean")
                return "true" if value.strip().lower() in ("true", "1") else "false"
            return "true" if bool(value) else "false"
        if kind == "String":
            return str(value)
    except (TypeError, ValueError) as error:
        raise SspError(f"{where} = {value!r}: cannot be written as {kind} ({error})") from None
    raise SspError(f"{where}: variables of type {kind} cannot be written to an SSP parameter set")


def _parse_value(element: Any, where: str) -> Any:
    """Python value of one ``ssv:Parameter``'s typed child (float, int, bool or str)."""
    for child in element:
        if not isinstance(child.tag, str) or not child.tag.startswith(f"{{{NAMESPACES['ssv']}}}"):
            continue
        kind = child.tag.split("}", 1)[1]
        text = child.get("value")
        if kind in ("Real", "Integer", "Boolean", "String") and text is None:
            raise SspError(f"{where}: ssv:{kind} without a value")
        try:
            if kind == "Real":
                return float(text)
            if kind == "Integer":
                return int(text)
            if kind == "Boolean":
                lowered = text.strip().lower()
                if lowered not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return lowered in ("true", "1")
            if kind == "String":
                return text
        except ValueError:
            raise SspError(f"{where}: {text!r} is not a valid {kind}") from None
        raise SspError(f"{where}: parameters of type ssv:{kind} are not supported (Real, Integer, Boolean, String)")
    raise SspError(f"{where}: no typed value (ssv:Real, ssv:Integer, ssv:Boolean or ssv:String)")


# ---------------------------------------------------------------------- writing

def _parameter_set(component: Component, variables: Mapping[str, Any], standalone: bool) -> Any:
    from lxml import etree

    nsmap = {"ssv": NAMESPACES["ssv"], "ssc": NAMESPACES["ssc"]} if standalone else None
    parameter_set = etree.Element(_q("ssv", "ParameterSet"), nsmap=nsmap, version="1.0", name=component.name)
    parameters = etree.SubElement(parameter_set, _q("ssv", "Parameters"))
    for name, value in component.parameters.items():
        variable = variables[name]
        kind = "Integer" if variable.type == "Enumeration" else variable.type
        parameter = etree.SubElement(parameters, _q("ssv", "Parameter"), name=name)
        etree.SubElement(parameter, _q("ssv", kind),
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
    """Write ``system`` as an SSP 1.0 archive.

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
        wrongly, see the module notes). Rate inputs are never written.
    worker_threads : int or None
        ``numWorkerThreads`` of the OSP fixed-step annotation (libcosim); ``None`` leaves it
        to libcosim (one fewer than the number of cores).

    Returns
    -------
    Path
        The archive written.

    Raises
    ------
    SspError
        A parameter value that the FMU's variable type cannot take, or a bad option.
    """
    from lxml import etree

    if parameters not in ("inline", "ssv"):
        raise SspError(f"parameters = {parameters!r}: must be 'inline' or 'ssv'")
    if worker_threads is not None and (isinstance(worker_threads, bool) or not isinstance(worker_threads, int)
                                       or worker_threads < 1):
        raise SspError(f"worker_threads = {worker_threads!r}: must be a positive integer or None")
    validated = system.validate()
    path = Path(path)
    resources = _resource_names(system)
    connected_inputs = {c.target for c in system.connections}

    nsmap = {key: NAMESPACES[key] for key in ("ssd", "ssc", "ssv", "osp")}
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=nsmap, version="1.0", name=name,
                         generationTool="railcosim")
    ssd_system = etree.SubElement(root, _q("ssd", "System"), name=name)
    elements = etree.SubElement(ssd_system, _q("ssd", "Elements"))
    units: dict[str, Any] = {}
    ssv_files: dict[str, bytes] = {}
    for component in system.components:
        model = validated.models[component.name]
        element = etree.SubElement(elements, _q("ssd", "Component"), name=component.name, type=_FMU_TYPE,
                                   source=resources[str(Path(component.fmu).resolve())])
        connectors = etree.SubElement(element, _q("ssd", "Connectors"))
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
            connector = etree.SubElement(connectors, _q("ssd", "Connector"), name=variable.name,
                                         kind=variable.causality)
            typed = etree.SubElement(connector, _q("ssc", variable.type))
            if variable.type == "Real" and variable.unit:
                typed.set("unit", variable.unit)
                units.setdefault(variable.unit, definitions.get(variable.unit))
        if not len(connectors):
            element.remove(connectors)
        if component.parameters:
            bindings = etree.SubElement(element, _q("ssd", "ParameterBindings"))
            parameter_set = _parameter_set(component, model.variables, standalone=parameters == "ssv")
            if parameters == "ssv":
                source = f"resources/{component.name}.ssv"
                etree.SubElement(bindings, _q("ssd", "ParameterBinding"), type=_PARAMETER_SET_TYPE, source=source)
                ssv_files[source] = etree.tostring(parameter_set, xml_declaration=True, encoding="UTF-8",
                                                   pretty_print=True)
            else:
                binding = etree.SubElement(bindings, _q("ssd", "ParameterBinding"), type=_PARAMETER_SET_TYPE)
                values = etree.SubElement(binding, _q("ssd", "ParameterValues"))
                values.append(parameter_set)
    if system.connections:
        connections = etree.SubElement(ssd_system, _q("ssd", "Connections"))
        for connection in system.connections:
            start_element, start_connector = split_reference(connection.source)
            end_element, end_connector = split_reference(connection.target)
            etree.SubElement(connections, _q("ssd", "Connection"), startElement=start_element,
                             startConnector=start_connector, endElement=end_element, endConnector=end_connector)
    if system.bonds is not None:
        annotations = etree.SubElement(ssd_system, _q("ssd", "Annotations"))
        annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=_BONDS_ANNOTATION)
        bonds = etree.SubElement(annotation, f"{{{NAMESPACES['rc']}}}Bonds", nsmap={"rc": NAMESPACES["rc"]})
        for bond in system.bonds:
            etree.SubElement(bonds, f"{{{NAMESPACES['rc']}}}Bond", effortSource=bond.effort.source,
                             effortTarget=bond.effort.target, flowSource=bond.flow.source,
                             flowTarget=bond.flow.target)
    if units:
        ssd_units = etree.SubElement(root, _q("ssd", "Units"))
        for unit_name in sorted(units):
            unit = etree.SubElement(ssd_units, _q("ssc", "Unit"), name=unit_name)
            base = getattr(units[unit_name], "baseUnit", None)
            attributes = {}
            if base is not None:
                attributes = {f: str(int(getattr(base, f))) for f in _BASE_UNIT_FIELDS if getattr(base, f, 0)}
                if float(getattr(base, "factor", 1.0)) != 1.0:
                    attributes["factor"] = _format_double(float(base.factor))
                if float(getattr(base, "offset", 0.0)) != 0.0:
                    attributes["offset"] = _format_double(float(base.offset))
            etree.SubElement(unit, _q("ssc", "BaseUnit"), **attributes)
    experiment = system.experiment
    default = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_format_double(experiment.start),
                               stopTime=_format_double(experiment.stop))
    annotations = etree.SubElement(default, _q("ssd", "Annotations"))
    annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=_OSP_ANNOTATION)
    algorithm = etree.SubElement(annotation, _q("osp", "Algorithm"))
    fixed = etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=_format_double(experiment.step))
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


# ---------------------------------------------------------------------- reading

def _resolve(base: Path, uri: str, where: str) -> Path:
    """A component or parameter source URI (relative, or ``file:``) as a path under ``base``."""
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        return Path(unquote(parsed.path))
    if parsed.scheme and len(parsed.scheme) > 1:  # one letter: a Windows drive
        raise SspError(f"{where}: source {uri!r}: only relative and file: URIs are supported")
    relative = PurePosixPath(unquote(uri))
    if relative.is_absolute() or ".." in relative.parts:
        raise SspError(f"{where}: source {uri!r} must stay inside the SSP")
    return base.joinpath(*relative.parts)


def _read_xml(path: Path, where: str) -> Any:
    from lxml import etree

    try:
        return etree.parse(str(path)).getroot()
    except OSError:
        raise SspError(f"{where}: file {str(path)!r} not found") from None
    except etree.XMLSyntaxError as error:
        raise SspError(f"{where}: {path.name} is not well-formed XML: {error}") from None


def _parameter_values(binding: Any, base: Path, where: str) -> dict[str, Any]:
    """``{name: value}`` of one ``ssd:ParameterBinding`` (inline or ``.ssv``), its prefix applied."""
    kind = binding.get("type", _PARAMETER_SET_TYPE)
    if kind != _PARAMETER_SET_TYPE:
        raise SspError(f"{where}: parameter binding of type {kind!r} is not supported ({_PARAMETER_SET_TYPE})")
    if binding.find(_q("ssd", "ParameterMapping")) is not None:
        raise SspError(f"{where}: parameter mappings (ssd:ParameterMapping) are not supported")
    source = binding.get("source")
    if source is not None:
        if binding.get("sourceBase", "SSD") != "SSD":
            raise SspError(f"{where}: parameter sources relative to the component (sourceBase="
                           f"{binding.get('sourceBase')!r}) are not supported")
        parameter_set = _read_xml(_resolve(base, source, where), where)
        if parameter_set.tag != _q("ssv", "ParameterSet"):
            raise SspError(f"{where}: {source} is not an SSP parameter set (root {parameter_set.tag})")
    else:
        values = binding.find(_q("ssd", "ParameterValues"))
        parameter_set = None if values is None else values.find(_q("ssv", "ParameterSet"))
        if parameter_set is None:
            raise SspError(f"{where}: parameter binding without a source or inline ssv:ParameterSet")
    prefix = binding.get("prefix", "")
    result: dict[str, Any] = {}
    for parameter in parameter_set.iterfind(f"{_q('ssv', 'Parameters')}/{_q('ssv', 'Parameter')}"):
        name = parameter.get("name")
        if not name:
            raise SspError(f"{where}: ssv:Parameter without a name")
        result[prefix + name] = _parse_value(parameter, f"{where}: parameter {prefix + name!r}")
    return result


def _experiment(root: Any, step: float | None) -> Experiment:
    default = root.find(_q("ssd", "DefaultExperiment"))
    start, stop, annotated = 0.0, None, None
    if default is not None:
        start = float(default.get("startTime", "0"))
        stop = float(default.get("stopTime")) if default.get("stopTime") is not None else None
        fixed = default.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}[@type='{_OSP_ANNOTATION}']/"
                             f"{_q('osp', 'Algorithm')}/{_q('osp', 'FixedStepAlgorithm')}")
        if fixed is not None and fixed.get("baseStepSize") is not None:
            annotated = float(fixed.get("baseStepSize"))
    step = step if step is not None else annotated if annotated is not None else Experiment().step
    return Experiment(start=start, stop=stop if stop is not None else start + Experiment().stop, step=step)


def read_ssp(path: str | Path, *, fmu_dir: str | Path | None = None, step: float | None = None) -> SystemDescription:
    """Read an SSP 1.0 system into a :class:`~railcosim.cosim.system.SystemDescription`.

    Parameters
    ----------
    path : path
        An ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an ``.ssd`` file
        (component sources relative to its folder).
    fmu_dir : path, optional
        Where an archive is extracted (default: a new temporary folder, left for the process
        to use). The returned components' FMU paths point there.
    step : float, optional
        Communication step (s); default the OSP annotation's ``baseStepSize``, else 1 ms.

    Returns
    -------
    SystemDescription
        Components with their FMU and parameter values (component bindings in order, then
        system bindings naming ``instance.variable``; later values win), the connections,
        start and stop from ``ssd:DefaultExperiment``, and the bonds if annotated. Connectors
        of railcosim rate inputs are ignored (the master drives them).

    Raises
    ------
    SspError
        A file that is not an SSP 1.0 system, or that uses what the master cannot run: nested
        systems, signal dictionaries, connections to the system's own connectors, connection
        transformations, parameter mappings, non-FMU components.
    """
    path = Path(path)
    if path.is_dir():
        ssd_path = path / SSD_NAME
    elif path.suffix.lower() == ".ssd":
        ssd_path = path
    else:
        if not path.is_file():
            raise SspError(f"SSP file {str(path)!r} not found")
        target = Path(fmu_dir) if fmu_dir is not None else Path(tempfile.mkdtemp(prefix="railcosim-ssp-"))
        try:
            with zipfile.ZipFile(path) as archive:
                if SSD_NAME not in archive.namelist():
                    raise SspError(f"{path.name}: no {SSD_NAME} in the archive")
                archive.extractall(target)  # zipfile drops absolute and '..' parts of member names
        except zipfile.BadZipFile as error:
            raise SspError(f"{path.name} is not an SSP archive: {error}") from None
        ssd_path = target / SSD_NAME
    where = ssd_path.name
    root = _read_xml(ssd_path, where)
    base = ssd_path.parent
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspError(f"{where}: root element {root.tag} is not ssd:SystemStructureDescription (SSP 1.0)")
    if not str(root.get("version", "")).startswith("1."):
        raise SspError(f"{where}: version {root.get('version')!r} is not SSP 1.x")
    system = root.find(_q("ssd", "System"))
    if system is None:
        raise SspError(f"{where}: no ssd:System")

    components: list[Component] = []
    declared: dict[str, dict[str, str]] = {}
    elements = system.find(_q("ssd", "Elements"))
    for element in ([] if elements is None else elements):
        if not isinstance(element.tag, str):
            continue
        tag = element.tag.split("}", 1)[-1]
        if element.tag != _q("ssd", "Component"):
            raise SspError(f"{where}: element {tag} {element.get('name')!r}: only components are supported "
                           "(no nested systems or signal dictionaries)")
        name = element.get("name")
        context = f"{where}: component {name!r}"
        if element.get("type", _FMU_TYPE) != _FMU_TYPE:
            raise SspError(f"{context}: type {element.get('type')!r} is not an FMU ({_FMU_TYPE})")
        if element.get("implementation", "any") not in ("any", "CoSimulation"):
            raise SspError(f"{context}: implementation {element.get('implementation')!r}: only co-simulation FMUs run")
        source = element.get("source")
        if not source:
            raise SspError(f"{context}: no source")
        fmu = _resolve(base, source, context)
        declared[name] = {c.get("name"): c.get("kind") for c in
                          element.iterfind(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}")}
        values: dict[str, Any] = {}
        for binding in element.iterfind(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            values.update(_parameter_values(binding, base, context))
        components.append(Component(name=name, fmu=str(fmu), parameters=values))

    by_name = {c.name: c for c in components}
    for binding in system.iterfind(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
        for reference, value in _parameter_values(binding, base, f"{where}: system").items():
            instance, variable = split_reference(reference) if "." in reference else (None, reference)
            if instance not in by_name:
                raise SspError(f"{where}: system parameter {reference!r} does not name 'instance.variable' of a "
                               "component")
            by_name[instance].parameters[variable] = value  # type: ignore[index]  # a plain dict built above

    connections: list[Connection] = []
    for connection in system.iterfind(f"{_q('ssd', 'Connections')}/{_q('ssd', 'Connection')}"):
        start, end = connection.get("startElement"), connection.get("endElement")
        text = f"{start}.{connection.get('startConnector')} -> {end}.{connection.get('endConnector')}"
        if start is None or end is None:
            raise SspError(f"{where}: connection {text}: connections to the system's own connectors are not "
                           "supported")
        if any(isinstance(child.tag, str) and child.tag.split("}", 1)[-1].endswith("Transformation")
               for child in connection):
            raise SspError(f"{where}: connection {text}: transformations are not supported")
        source = f"{start}.{connection.get('startConnector')}"
        target = f"{end}.{connection.get('endConnector')}"
        if declared.get(start, {}).get(connection.get("startConnector")) == "input" \
                and declared.get(end, {}).get(connection.get("endConnector")) == "output":
            source, target = target, source  # SSP allows either direction
        connections.append(Connection(source, target))

    bonds = None
    bond_list = system.find(f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}[@type='{_BONDS_ANNOTATION}']/"
                            f"{{{NAMESPACES['rc']}}}Bonds")
    if bond_list is not None:
        bonds = tuple(Bond(Connection(b.get("effortSource"), b.get("effortTarget")),
                           Connection(b.get("flowSource"), b.get("flowTarget")))
                      for b in bond_list.iterfind(f"{{{NAMESPACES['rc']}}}Bond"))
    return SystemDescription(tuple(components), tuple(connections), _experiment(root, step), bonds)


# ---------------------------------------------------------------------- fmpy

def fmpy_parameter_set(system: SystemDescription) -> Any:
    """The components' parameters as an ``fmpy.ssp`` parameter set, for ``simulate_ssp(parameter_set=...)``.

    ``fmpy.ssp.simulate_ssp`` reads but does not apply the SSD's parameter bindings; it sets
    the values of a parameter set named ``instance.variable`` after ``fmi2SetupExperiment``.
    Its setter compares Booleans with ``0.0`` and cannot set Strings, so Booleans are given
    as 1.0/0.0 and String parameters are left out where they equal the FMU's start value.

    Parameters
    ----------
    system : SystemDescription
        Typically ``read_ssp(path)`` of the archive that fmpy runs.

    Returns
    -------
    fmpy.ssp.ssd.ParameterSet

    Raises
    ------
    SspError
        A String parameter that differs from its start value (fmpy cannot set it), or an
        instance name that is a prefix of another's (fmpy matches names by prefix).
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet

    from .fmi import FmuModel

    names = [c.name for c in system.components]
    for a in names:
        for b in names:
            if a != b and b.startswith(a):
                raise SspError(f"instance {a!r} is a prefix of {b!r}: fmpy.ssp would give {b}'s parameters to {a}")
    parameter_set = ParameterSet(name="railcosim")
    for component in system.components:
        model = FmuModel.open(component.fmu)
        for name, value in component.parameters.items():
            variable = model.variable(name)
            if variable.type == "String":
                if str(value) != (variable.start or ""):
                    raise SspError(f"{component.name}.{name} = {value!r}: fmpy.ssp cannot set String parameters "
                                   f"(start value {variable.start!r})")
                continue
            if variable.type == "Boolean":
                value = 1.0 if value in (True, 1, "true", "1") else 0.0
            parameter_set.parameters.append(Parameter(name=f"{component.name}.{name}", type=variable.type, value=value))
    return parameter_set
