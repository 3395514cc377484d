"""Reading an SSP 1.0 or 2.0 system (archive, folder or ``.ssd``) into a system description that runs here.

Parameter values are converted to the types and units the FMUs declare (exactly or refused),
and the step comes from the argument or the step annotations of the tools that write one.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SspError, SspWarning
from ..fmi import FmuModel
from ..system import Bond, Component, Connection, Experiment, SystemDescription, split_reference
from .archive import SspSource
from .connections import ConnectionEnd, UnitConversion, connection_conversion, connector_disagreement
from .namespaces import BONDS_ANNOTATION, FMU_TYPE, NAMESPACES, OMS_ANNOTATION, OSP_ANNOTATION, PARAMETER_SET_TYPE, \
    local_name, qname
from .units import Unit, read_units
from .values import ParameterValue, as_declared, parse_value

__all__ = ["SspDetails", "read_ssp", "read_ssp_details"]

#: Major SSP versions read: SSP 2.0 is a superset of 1.0 in the same namespaces.
_VERSIONS = ("1", "2")


def _read_xml(path: Path, where: str) -> Any:
    from lxml import etree

    try:
        return etree.parse(str(path)).getroot()
    except OSError:
        raise SspError(f"{where}: file {str(path)!r} not found") from None
    except etree.XMLSyntaxError as error:
        raise SspError(f"{where}: {path.name} is not well-formed XML: {error}") from None


def _parameter_values(binding: Any, source_files: SspSource, where: str, ssd_units: Mapping[str, Unit]) -> dict[str, ParameterValue]:
    """``{name: value}`` of one ``ssd:ParameterBinding`` (inline or ``.ssv``), its prefix applied.

    A value's unit is looked up in its parameter set's ``ssv:Units``, and for an inline set
    also in the SSD's ``ssd:Units`` (the file that encloses it; OMSimulator reads both so).
    """
    kind = binding.get("type", PARAMETER_SET_TYPE)
    if kind != PARAMETER_SET_TYPE:
        raise SspError(f"{where}: parameter binding of type {kind!r} is not supported ({PARAMETER_SET_TYPE})")
    if binding.find(qname("ssd", "ParameterMapping")) is not None:
        raise SspError(f"{where}: parameter mappings (ssd:ParameterMapping) are not supported")
    source = binding.get("source")
    if source is not None:
        if binding.get("sourceBase", "SSD") != "SSD":
            raise SspError(f"{where}: parameter sources relative to the component (sourceBase="
                           f"{binding.get('sourceBase')!r}) are not supported")
        parameter_set = _read_xml(source_files.file(source, where), where)
        if parameter_set.tag != qname("ssv", "ParameterSet"):
            raise SspError(f"{where}: {source} is not an SSP parameter set (root {parameter_set.tag})")
        units = read_units(parameter_set.find(qname("ssv", "Units")), f"{where}: {source}")
        units_from = f"ssv:Units of {source}"
    else:
        values = binding.find(qname("ssd", "ParameterValues"))
        parameter_set = None if values is None else values.find(qname("ssv", "ParameterSet"))
        if parameter_set is None:
            raise SspError(f"{where}: parameter binding without a source or inline ssv:ParameterSet")
        units = {**ssd_units, **read_units(parameter_set.find(qname("ssv", "Units")), where)}
        units_from = "ssv:Units of its parameter set, ssd:Units"
    prefix = binding.get("prefix", "")
    result: dict[str, ParameterValue] = {}
    for parameter in parameter_set.iterfind(f"{qname('ssv', 'Parameters')}/{qname('ssv', 'Parameter')}"):
        name = parameter.get("name")
        if not name:
            raise SspError(f"{where}: ssv:Parameter without a name")
        result[prefix + name] = parse_value(parameter, f"{where}: parameter {prefix + name!r}", units, units_from)
    return result


def _connector_unit(connector: Any) -> str | None:
    """The ``unit`` of a connector's ``ssc:Real`` (``None``: none, or not a Real)."""
    typed = connector.find(qname("ssc", "Real"))
    return None if typed is None else typed.get("unit")


def _model(fmu: str | None, models: dict[str, Any]) -> Any:
    """The FMU's model, opened once (``None``: it cannot be read; validation names it)."""
    if fmu is None:
        return None
    if fmu not in models:
        try:
            models[fmu] = FmuModel.open(fmu)
        except Exception:  # noqa: BLE001 - validate() says what is wrong with the file, naming the component
            models[fmu] = None
    return models[fmu]


def _number(element: Any, attribute: str, where: str, positive: bool = False) -> float | None:
    """A time attribute (s) of ``element`` as a float (``None``: absent); else :class:`SspError` naming it."""
    text = element.get(attribute)
    if text is None:
        return None
    name = f"{element.prefix}:{local_name(element)}" if element.prefix else local_name(element)
    try:
        value = float(text)
    except ValueError:
        raise SspError(f"{where}: {name} {attribute} = {text!r}: must be a number (s)") from None
    if not math.isfinite(value) or (positive and value <= 0):
        raise SspError(f"{where}: {name} {attribute} = {text!r}: must be a finite number{' > 0' if positive else ''} "
                       "(s)")
    return value


def _step_annotations(root: Any, system: Any, where: str) -> tuple[list[tuple[float, str]], list[str]]:
    """The steps that other tools' annotations give, with their names, and notes on those not usable.

    libcosim: ``ssd:DefaultExperiment`` / ``osp:FixedStepAlgorithm baseStepSize``. OMSimulator:
    the system's ``org.openmodelica`` annotation, ``oms:FixedStepMaster stepSize``; its elements
    are matched by local name, as OMSimulator ignores the namespace (it matches prefixes).
    """
    steps: list[tuple[float, str]] = []
    notes: list[str] = []
    default = root.find(qname("ssd", "DefaultExperiment"))
    if default is not None:
        fixed = default.find(f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}[@type='{OSP_ANNOTATION}']/"
                             f"{qname('osp', 'Algorithm')}/{qname('osp', 'FixedStepAlgorithm')}")
        value = None if fixed is None else _number(fixed, "baseStepSize", where, positive=True)
        if value is not None:
            steps.append((value, "libcosim's osp:FixedStepAlgorithm baseStepSize"))
    oms = f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}[@type='{OMS_ANNOTATION}']"
    for annotation in system.iterfind(oms):
        for element in annotation.iter():
            if local_name(element) == "FixedStepMaster" and element.get("stepSize") is not None:
                steps.append((_number(element, "stepSize", where, positive=True),  # type: ignore[arg-type]
                              "OMSimulator's oms:FixedStepMaster stepSize"))
            elif local_name(element) == "VariableStepMaster":
                notes.append(f"{where}: OMSimulator's oms:VariableStepMaster (variable steps) is not used: this run "
                             "steps as master.step_control says (default fixed)")
    return steps, notes


def _experiment(root: Any, system: Any, where: str, step: float | None,
                step_source: str | None) -> tuple[Experiment, str, list[str]]:
    """The experiment, where its step comes from, and notes on step annotations not used.

    The ``step`` argument wins; else the tools' step annotations, which must agree; else 1 ms.
    """
    start, stop = 0.0, None
    default = root.find(qname("ssd", "DefaultExperiment"))
    if default is not None:
        start = _number(default, "startTime", where) or 0.0
        stop = _number(default, "stopTime", where)
    annotated, notes = _step_annotations(root, system, where)
    if step is not None:
        source = step_source or "the step argument"
        notes += [f"{where}: {label} = {value!r} s is not used: the step is {step!r} s from {source}"
                  for value, label in annotated if value != step]
    elif len({value for value, _ in annotated}) > 1:
        said = ", ".join(f"{label} = {value!r} s" for value, label in annotated)
        raise SspError(f"{where}: the step annotations disagree ({said}); give the step (railcosim run --step H, "
                       "or --set master.step=H)")
    elif annotated:
        step, source = annotated[0][0], " and ".join(label for _, label in annotated)
    else:
        step, source = Experiment().step, "the default 1 ms (the SSP has no step annotation)"
    return Experiment(start=start, stop=stop if stop is not None else start + Experiment().stop, step=step), source, \
        notes


@dataclass(frozen=True)
class SspDetails:
    """What :func:`read_ssp_details` read: the system, and how its settings were found.

    Attributes
    ----------
    system : SystemDescription
    version : str
        The SSD's ``version`` (``"1.0"``, ``"2.0"``).
    step_source : str
        Where the step comes from: the ``step`` argument (``step_source`` named it), the
        annotations (``"libcosim's osp:FixedStepAlgorithm baseStepSize"``, ``"OMSimulator's
        oms:FixedStepMaster stepSize"``, or both), or the default.
    notes : tuple of str
        Unit conversions made (``... = 3000000 g: read as 3000.0 kg``) and step annotations
        not used.
    warnings : tuple of str
        Values converted to the type the FMU declares (``ssv:Real 1.0`` for a Boolean):
        :func:`read_ssp` warns with each (:class:`SspWarning`).
    conversions : tuple of UnitConversion
        The connections that convert units (each also a note), as the system's
        :class:`~railcosim.cosim.system.Connection` ``factor`` and ``offset`` apply them.
    """

    system: SystemDescription
    version: str
    step_source: str
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    conversions: tuple[UnitConversion, ...] = ()


def _typed_parameters(fmu: str, values: Mapping[str, ParameterValue], notes: list[str],
                      warned: list[str]) -> dict[str, Any]:
    """The values of one component as the FMU declares its variables (types and units), see :func:`as_declared`.

    A value the FMU does not declare, or an FMU that cannot be read, is left as written:
    :meth:`SystemDescription.validate` then refuses it, naming the component.
    """
    try:
        model = FmuModel.open(fmu)
    except Exception:  # noqa: BLE001 - validate() says what is wrong with the file, naming the component
        model = None
    result: dict[str, Any] = {}
    for variable, value in values.items():
        if model is None or variable not in model.variables:
            result[variable] = value.value
            continue
        result[variable], note, warning = as_declared(value, variable, model)
        notes += [note] if note else []
        warned += [warning] if warning else []
    return result


def read_ssp_details(path: str | Path, *, fmu_dir: str | Path | None = None, step: float | None = None,
                     step_source: str | None = None) -> SspDetails:
    """Read an SSP 1.0 or 2.0 system, and say where its step came from and what was converted.

    Parameters
    ----------
    path, fmu_dir
        As for :func:`read_ssp`.
    step : float, optional
        Communication step (s); default: the step annotations (libcosim's, OMSimulator's),
        else 1 ms.
    step_source : str, optional
        What gave ``step``, for :attr:`SspDetails.step_source` (e.g. ``"--step"``).

    Returns
    -------
    SspDetails

    Raises
    ------
    SspError
        As :func:`read_ssp`.
    """
    path = Path(path)
    source_files = SspSource(path, fmu_dir)
    where = source_files.ssd.name
    root = _read_xml(source_files.ssd, where)
    if root.tag != qname("ssd", "SystemStructureDescription"):
        raise SspError(f"{where}: root element {root.tag} is not ssd:SystemStructureDescription (SSP 1.0 or 2.0)")
    version = str(root.get("version", ""))
    if version.split(".")[0] not in _VERSIONS or "." not in version:
        raise SspError(f"{where}: version {root.get('version')!r} is not SSP 1.x or 2.x")
    system = root.find(qname("ssd", "System"))
    if system is None:
        raise SspError(f"{where}: no ssd:System")
    ssd_units = read_units(root.find(qname("ssd", "Units")), f"{where}: ssd:Units")

    written: dict[str, dict[str, ParameterValue]] = {}  # instance -> variable -> value, bindings in order
    fmus: dict[str, str] = {}
    declared: dict[str, dict[str, str]] = {}
    connector_units: dict[str, dict[str, str | None]] = {}
    elements = system.find(qname("ssd", "Elements"))
    for element in ([] if elements is None else elements):
        if not isinstance(element.tag, str):
            continue
        if element.tag != qname("ssd", "Component"):
            raise SspError(f"{where}: element {local_name(element)} {element.get('name')!r}: only components are "
                           "supported (no nested systems or signal dictionaries)")
        name = element.get("name")
        context = f"{where}: component {name!r}"
        if element.get("type", FMU_TYPE) != FMU_TYPE:
            raise SspError(f"{context}: type {element.get('type')!r} is not an FMU ({FMU_TYPE})")
        if element.get("implementation", "any") not in ("any", "CoSimulation"):
            raise SspError(f"{context}: implementation {element.get('implementation')!r}: only co-simulation FMUs run")
        source = element.get("source")
        if not source:  # optional in SSP 2.0 (a design without implementations), needed to run
            raise SspError(f"{context}: no source")
        fmus[name] = str(source_files.file(source, context))
        connectors = list(element.iterfind(f"{qname('ssd', 'Connectors')}/{qname('ssd', 'Connector')}"))
        declared[name] = {c.get("name"): c.get("kind") for c in connectors}
        connector_units[name] = {c.get("name"): _connector_unit(c) for c in connectors}
        written[name] = {}
        for binding in element.iterfind(f"{qname('ssd', 'ParameterBindings')}/{qname('ssd', 'ParameterBinding')}"):
            written[name].update(_parameter_values(binding, source_files, context, ssd_units))

    for binding in system.iterfind(f"{qname('ssd', 'ParameterBindings')}/{qname('ssd', 'ParameterBinding')}"):
        for reference, value in _parameter_values(binding, source_files, f"{where}: system", ssd_units).items():
            instance, variable = split_reference(reference) if "." in reference else (None, reference)
            if instance not in written:
                raise SspError(f"{where}: system parameter {reference!r} does not name 'instance.variable' of a "
                               "component")
            written[instance][variable] = value  # type: ignore[index]  # instance is a component's name here

    notes: list[str] = []
    warned: list[str] = []
    components = tuple(Component(name=name, fmu=fmus[name],
                                 parameters=_typed_parameters(fmus[name], values, notes, warned))
                       for name, values in written.items())

    connections: list[Connection] = []
    conversions: list[UnitConversion] = []
    models: dict[str, Any] = {}
    for connection in system.iterfind(f"{qname('ssd', 'Connections')}/{qname('ssd', 'Connection')}"):
        start, end = connection.get("startElement"), connection.get("endElement")
        text = f"{start}.{connection.get('startConnector')} -> {end}.{connection.get('endConnector')}"
        if start is None or end is None:
            raise SspError(f"{where}: connection {text}: connections to the system's own connectors are not "
                           "supported")
        if any(local_name(child).endswith("Transformation") for child in connection):
            raise SspError(f"{where}: connection {text}: transformations are not supported")
        if connection.get("startIndices") is not None or connection.get("endIndices") is not None:
            raise SspError(f"{where}: connection {text}: array connections (SSP 2.0 startIndices/endIndices) are "
                           "not supported")
        ends = [(start, connection.get("startConnector")), (end, connection.get("endConnector"))]
        if declared.get(start, {}).get(ends[0][1]) == "input" and declared.get(end, {}).get(ends[1][1]) == "output":
            ends.reverse()  # SSP allows either direction
        source, target = (ConnectionEnd(f"{instance}.{connector}", connector_units.get(instance, {}).get(connector),
                                        _model(fmus.get(instance), models)) for instance, connector in ends)
        converted = connection_conversion(source, target, ssd_units, where)
        for either in (source, target):  # the connector's unit is taken: say so where the FMU declares another
            disagreement = connector_disagreement(either, ssd_units)
            if disagreement is not None and f"{where}: {disagreement}" not in warned:
                warned.append(f"{where}: {disagreement}")
        if converted is None:
            connections.append(Connection(source.reference, target.reference))
        else:
            conversions.append(converted)
            notes.append(converted.note())
            connections.append(Connection(source.reference, target.reference, converted.factor, converted.offset))

    bonds = None
    bond_list = system.find(f"{qname('ssd', 'Annotations')}/{qname('ssc', 'Annotation')}[@type='{BONDS_ANNOTATION}']/"
                            f"{{{NAMESPACES['rc']}}}Bonds")
    if bond_list is not None:
        bonds = tuple(Bond(Connection(b.get("effortSource"), b.get("effortTarget")),
                           Connection(b.get("flowSource"), b.get("flowTarget")))
                      for b in bond_list.iterfind(f"{{{NAMESPACES['rc']}}}Bond"))
    experiment, source, step_notes = _experiment(root, system, where, step, step_source)
    return SspDetails(SystemDescription(components, tuple(connections), experiment, bonds), version, source,
                      tuple(notes + step_notes), tuple(warned), tuple(conversions))


def read_ssp(path: str | Path, *, fmu_dir: str | Path | None = None, step: float | None = None) -> SystemDescription:
    """Read an SSP 1.0 or 2.0 system into a :class:`~railcosim.cosim.system.SystemDescription`.

    Parameters
    ----------
    path : path
        An ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an ``.ssd`` file
        (component sources relative to its folder).
    fmu_dir : path, optional
        Where an archive's members are extracted: only those the SSD names (its FMUs and
        parameter sets), each within the size and ratio limits of
        :func:`~railcosim.cosim.fmi.extraction.extract_members` (default: a new temporary folder
        ``railcosim-ssp-<pid>-*``, removed when the process exits). The returned components' FMU
        paths point there.
    step : float, optional
        Communication step (s); default the step annotations (libcosim's ``osp:FixedStepAlgorithm
        baseStepSize``, OMSimulator's ``oms:FixedStepMaster stepSize``; refused if they differ),
        else 1 ms. :func:`read_ssp_details` says which was used.

    Returns
    -------
    SystemDescription
        Components with their FMU and parameter values (component bindings in order, then
        system bindings naming ``instance.variable``; later values win) in the types and
        units the FMUs declare, the connections, start and stop from
        ``ssd:DefaultExperiment``, and the bonds if annotated. A connection between connectors of
        different units converts (its ``factor`` and ``offset``). Connectors of railcosim rate
        inputs are ignored (the master drives them).

    Warns
    -----
    SspWarning
        A value converted to the type the FMU declares (``ssv:Real 1.0`` for a Boolean: true).

    Raises
    ------
    SspError
        A file that is not an SSP 1.x/2.x system, or that uses what the master cannot run:
        nested systems, signal dictionaries, connections to the system's own connectors,
        connection transformations, parameter mappings, non-FMU components; a connection between
        units of different base units (``m`` to ``s``: see
        :func:`~railcosim.cosim.ssp.connections.connection_conversion`; units that differ only in
        factor and offset are converted); a value whose type
        or unit does not fit the FMU's variable (see :func:`~railcosim.cosim.ssp.values.as_declared`); step
        annotations that disagree; a time that is not a number; a member too large or compressed
        too much to extract (a zip bomb), naming the archive and the member.
    """
    details = read_ssp_details(path, fmu_dir=fmu_dir, step=step)
    for warning in details.warnings:
        warnings.warn(warning, SspWarning, stacklevel=2)
    return details.system
