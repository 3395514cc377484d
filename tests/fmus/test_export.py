"""FMU export to other tools: the SSP archive of the Sec. 4 system, read back and run by other masters.

Every other tool leaves the FMUs' ``*_rate`` inputs at 0, so it holds each coupled input over
a step; our master does the same with ``extrapolation=0``. What differs between the tools
(measured here on the Sec. 4 vehicle on a 25 m track, 1 ms steps, 1 s; see the fixture ``system``):

* ``fmpy.ssp.simulate_ssp``: Jacobi, but every connector starts at 0.0 and the outputs after
  initialisation are never copied to the inputs, so the first step runs with all inputs 0
  (ours starts from consistent inputs: ``h_1(0) = -1 m`` under the front bogie); and row k of
  its result holds the outputs at ``t_k + h`` under the time ``t_k``. With the same start
  (inputs 0 in the first step) and the rows shifted by one, it equals our Jacobi to round-off.
* libcosim (fixed-step algorithm): consistent initialisation, then every simulator steps and
  all outputs are transferred: our Jacobi, to round-off.
* FMU container (fmu-manipulation-toolbox): the default (parallel) mode is our Jacobi; with
  ``-sequential`` the FMUs step in configuration order, each with the outputs just computed by
  the ones before it: our Gauss-Seidel with that order.
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from railcosim import cosim, physics
from railcosim.fmus import vehicle_system
from railcosim.fmus.peers import build_container, container_output_name, libcosim_references
from railcosim.cosim.ssp import NAMESPACES, SSD_NAME, SspError, SspWarning, fmpy_parameter_set, read_ssp, write_ssp
from railcosim.cosim.system import Bond
from railcosim.harness.export import export

#: Signals compared between the tools: a displacement and a relative-motion quantity.
SIGNALS = ("body.displacement[1]", "circuit1.load_power", "circuit2.load_power", "bogie2.displacement",
           "body.velocity[2]")
TOLERANCE = 1e-12  # between tools on the same FMUs (measured 4e-16 at most)
STOP, STEP = 1.0, 1e-3


def _max_relative(a: np.ndarray, b: np.ndarray) -> float:
    """``max |a - b| / max |b|`` (signals pass through zero: relative to the signal's magnitude)."""
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def _test_system(fmu_dir: Path, fmu_kind: str = "pythonfmu") -> cosim.SystemDescription:
    base = vehicle_system(physics.paper_example(harvesting_coefficient=1e5),
                          physics.Excitation.case_track(wavelength=25.0), "full",
                          experiment=cosim.Experiment(0.0, STOP, STEP), fmu_dir=fmu_dir, fmu_kind=fmu_kind)
    components = tuple(replace(c, parameters={**c.parameters, "reduced": True}) if c.name == "circuit2" else c
                       for c in base.components)
    return replace(base, components=components)


@pytest.fixture(scope="module")
def system(fmus) -> cosim.SystemDescription:
    """The Sec. 4 vehicle on a 25 m track, Ce = 1e5 N s/m, circuit 1 full and circuit 2 reduced; 1 s at 1 ms.

    The paper's own example sets every parameter to the FMUs' start values, so a tool that
    dropped the SSP's parameters would still agree; this system does not (checked below).
    """
    return _test_system(next(iter(fmus.values())).parent)


def test_the_system_needs_its_parameters(system) -> None:
    from railcosim.cosim.fmi import FmuModel

    changed = set()
    for component in system.components:
        model = FmuModel.open(component.fmu)
        for name, value in component.parameters.items():
            variable = model.variable(name)
            start = {"Real": float, "Boolean": lambda s: s in ("true", "1")}.get(variable.type, str)(variable.start)
            if value != start:
                changed.add(f"{component.name}.{name}")
    assert {"excitation.track_wavelength", "circuit1.force_factor", "circuit2.reduced"} <= changed


@pytest.fixture(scope="module")
def exported(system, tmp_path_factory) -> dict[str, Path]:
    return export(tmp_path_factory.mktemp("export"), system)


@pytest.fixture(scope="module")
def jacobi(system) -> cosim.CosimResult:
    return cosim.run(system, "jacobi", extrapolation=0)


@pytest.fixture(scope="module", params=["pythonfmu", "native"])
def peer_case(request, system, exported, jacobi, fmus, tmp_path_factory):
    """``(system, exported, jacobi)`` with the pythonfmu FMUs and with the native (C) ones: every peer
    tool must agree with our master on both kinds."""
    if request.param == "pythonfmu":
        return system, exported, jacobi
    from railcosim.fmus.native import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler: the native FMUs cannot be built")
    native = _test_system(next(iter(fmus.values())).parent, "native")
    return native, export(tmp_path_factory.mktemp("export_native"), native), cosim.run(native, "jacobi",
                                                                                        extrapolation=0)


def test_export_writes_the_fmus_and_an_ssp(exported, system) -> None:
    assert set(exported) == {"VehicleBody", "Bogie", "HarvesterCircuit", "Excitation", "ssp"}
    for kind, path in exported.items():
        assert path.is_file() and path.parent == exported["ssp"].parent, kind
    with zipfile.ZipFile(exported["ssp"]) as archive:
        names = set(archive.namelist())
        assert names == {SSD_NAME} | {f"resources/{kind}.fmu" for kind in exported if kind != "ssp"}
        for component in system.components:  # the archive holds the very FMUs of the system
            assert archive.read(f"resources/{Path(component.fmu).name}") == Path(component.fmu).read_bytes()


@pytest.mark.parametrize("parameters", ["inline", "ssv"])
def test_ssp_is_valid_and_round_trips(system, tmp_path, parameters) -> None:
    from fmpy.ssp.ssd import read_ssd

    bonds = (Bond(cosim.Connection("bogie1.body_force", "body.unit_force[1]"),
                  cosim.Connection("body.velocity[1]", "bogie1.body_velocity")),)
    original = cosim.SystemDescription(system.components, system.connections, cosim.Experiment(0.25, 0.5, 5e-4),
                                       bonds)
    path = write_ssp(tmp_path / "vehicle.ssp", original, parameters=parameters)
    ssd = read_ssd(str(path))  # validates SystemStructure.ssd (and every .ssv) against the SSP 1.0 schemas
    assert [c.name for c in ssd.system.elements] == [c.name for c in system.components]
    assert len(ssd.system.connections) == len(system.connections)

    back = read_ssp(path, fmu_dir=tmp_path / "extracted")
    expected, actual = original.to_dict(), back.to_dict()
    for component in expected["components"] + actual["components"]:
        component["fmu"] = Path(component["fmu"]).name
    assert actual == expected  # parameters keep their type: floats, bools ("reduced"), strings
    assert all(Path(c.fmu).is_relative_to(tmp_path / "extracted") for c in back.components)
    assert [type(v) for v in back.components[-1].parameters.values()] == \
        [type(v) for v in system.components[-1].parameters.values()]

    # No connector for the master's rate inputs; outputs and connected inputs with their unit
    with zipfile.ZipFile(path) as archive:
        text = archive.read(SSD_NAME).decode()
    assert "_rate" not in text and 'name="modal_force[1]"' not in text
    assert '<ssd:Connector name="body_force" kind="output">' in text and 'unit="N"' in text


_NS = {prefix: NAMESPACES[prefix] for prefix in ("ssd", "ssc", "ssv", "oms")}


def _edited(source: Path, target: Path, change, member: str = SSD_NAME) -> Path:
    """A copy of the archive ``source`` whose ``member`` (XML) ``change(root)`` has edited, as another tool would."""
    from lxml import etree

    with zipfile.ZipFile(source) as original, zipfile.ZipFile(target, "w") as edited:
        for item in original.infolist():
            data = original.read(item)
            if item.filename == member:
                root = etree.fromstring(data)
                change(root)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            edited.writestr(item, data)
    return target


def _value(root, instance: str | None, name: str):
    """The typed value element of parameter ``name`` of component ``instance`` (``None``: in a .ssv file)."""
    scope = "" if instance is None else f"//ssd:Component[@name='{instance}']"
    (parameter,) = root.xpath(f"{scope}//ssv:Parameter[@name='{name}']", namespaces=_NS)
    return parameter[0]


def test_an_edited_ssp_runs_with_our_master(system, exported, jacobi, tmp_path) -> None:
    """A system edited in another tool: same run as the original, and an edited value is used."""
    back = read_ssp(exported["ssp"], fmu_dir=tmp_path / "same")
    again = cosim.run(back, "jacobi", extrapolation=0)
    for name in SIGNALS:
        assert np.array_equal(again[name], jacobi[name]), name

    # Edit the SSD as another tool would (the secondary stiffness of bogie 1) and run it
    def stiffer(root) -> None:
        _value(root, "bogie1", "secondary_stiffness").set("value", "2000000.0")

    changed = read_ssp(_edited(exported["ssp"], tmp_path / "edited.ssp", stiffer), fmu_dir=tmp_path / "edited")
    assert changed.components[2].name == "bogie1" and changed.components[2].parameters["secondary_stiffness"] == 2e6
    short = cosim.SystemDescription(changed.components, changed.connections, cosim.Experiment(0.0, 0.1, STEP))
    result = cosim.run(short, "jacobi", extrapolation=0)
    assert _max_relative(result["bogie1.body_force"], jacobi["bogie1.body_force"][:101]) > 1e-3


def test_read_ssp_refuses_what_the_master_cannot_run(exported, tmp_path) -> None:
    from lxml import etree

    with zipfile.ZipFile(exported["ssp"]) as archive:
        original = archive.read(SSD_NAME)
    ns = {"ssd": NAMESPACES["ssd"], "ssc": NAMESPACES["ssc"]}

    def edited(change) -> Path:
        root = etree.fromstring(original)
        change(root)
        folder = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        (folder / SSD_NAME).write_bytes(etree.tostring(root))
        return folder

    def transformation(root) -> None:
        connection = root.xpath("//ssd:Connection", namespaces=ns)[0]
        etree.SubElement(connection, f"{{{NAMESPACES['ssc']}}}LinearTransformation", factor="2")

    def nested(root) -> None:
        elements = root.xpath("/ssd:SystemStructureDescription/ssd:System/ssd:Elements", namespaces=ns)[0]
        etree.SubElement(elements, f"{{{NAMESPACES['ssd']}}}System", name="inner")

    def outer(root) -> None:
        del root.xpath("//ssd:Connection", namespaces=ns)[0].attrib["startElement"]

    def mapping(root) -> None:
        binding = root.xpath("//ssd:ParameterBinding", namespaces=ns)[0]
        etree.SubElement(binding, f"{{{NAMESPACES['ssd']}}}ParameterMapping")

    def array(root) -> None:  # SSP 2.0
        root.xpath("//ssd:Connection", namespaces=ns)[0].set("startIndices", "1")

    def version(root) -> None:
        root.set("version", "Draft20180219")  # OMSimulator's pre-1.0 format

    for change, message in ((transformation, "transformations are not supported"),
                            (nested, "only components are supported"),
                            (outer, "system's own connectors are not supported"),
                            (mapping, "parameter mappings"),
                            (array, r"array connections \(SSP 2.0 startIndices/endIndices\) are not supported"),
                            (version, "version 'Draft20180219' is not SSP 1.x or 2.x")):
        with pytest.raises(SspError, match=message):
            read_ssp(edited(change))
    with pytest.raises(SspError, match="not found"):
        read_ssp(tmp_path / "missing.ssp")


class _FmpySspStart(cosim.Manipulator):
    """Our master with fmpy.ssp's start: every coupled input is 0 in the first step.

    ``fmpy.ssp.simulate_ssp`` sets every connector to 0.0, instantiates and initialises the
    FMUs and steps; it never copies the outputs after initialisation to the inputs (our master
    does: consistent initialisation). With ``extrapolation=0`` our Jacobi takes the held
    inputs of a step from the newest history point, so zeroing it after initialisation gives
    fmpy's first step; from the second step on the two are the same algorithm.
    """

    def initialized(self, simulation: cosim.CoSimulation) -> None:
        simulation.coupling.history[0][:] = 0.0


def test_fmpy_ssp_matches_our_jacobi(peer_case) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    system, exported, jacobi = peer_case
    parameter_set = fmpy_parameter_set(read_ssp(exported["ssp"]))  # simulate_ssp ignores the bindings
    rows = simulate_ssp(str(exported["ssp"]), start_time=0.0, stop_time=STOP, step_size=STEP,
                        parameter_set=parameter_set)
    n = len(jacobi.time) - 1
    assert len(rows) == n
    np.testing.assert_allclose(rows["time"], jacobi.time[:-1], rtol=0, atol=1e-12)  # outputs at t_k + h, stamped t_k
    same_start = cosim.run(system, "jacobi", extrapolation=0, observers=[_FmpySspStart()])
    for name in SIGNALS:
        assert _max_relative(rows[name], same_start[name][1:]) < TOLERANCE, name  # measured <= 4e-16
    # The start is the whole difference: against our consistent start it is 0.6 % on U_1
    assert _max_relative(rows["body.displacement[1]"], jacobi["body.displacement[1]"][1:]) > 1e-3


def test_fmpy_parameter_set_refuses_what_fmpy_cannot_set(system) -> None:
    aero = vehicle_system(physics.paper_example(), physics.Excitation.case_aero(), "full",
                                fmu_dir=Path(system.components[0].fmu).parent)
    with pytest.raises(SspError, match=r"excitation.track_kind = 'none': fmpy.ssp cannot set String parameters"):
        fmpy_parameter_set(aero)
    renamed = tuple(replace(c, name="bogie1x") if c.name == "circuit1" else c for c in system.components)
    with pytest.raises(SspError, match="'bogie1' is a prefix of 'bogie1x'"):
        fmpy_parameter_set(replace(system, components=renamed))


def test_libcosim_matches_our_jacobi(peer_case) -> None:
    pytest.importorskip("libcosimpy", reason="libcosimpy is not installed (pip install libcosimpy)")
    _, exported, jacobi = peer_case
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    # The SSP's OSP annotation sets the fixed step and one worker thread (numWorkerThreads="1").
    execution = CosimExecution.from_ssp_file(str(exported["ssp"]))
    observer = CosimObserver.create_last_value()
    assert execution.add_observer(observer)
    references = libcosim_references(execution, SIGNALS)
    values = []
    for _ in range(len(jacobi.time) - 1):
        assert execution.step(), execution.status()
        values.append([observer.last_real_values(index, [reference])[0] for index, reference in references])
    values = np.array(values)
    assert execution.status().current_time == round(STOP * 1e9)
    for k, name in enumerate(SIGNALS):
        assert _max_relative(values[:, k], jacobi[name][1:]) < TOLERANCE, name  # measured <= 2e-16


@pytest.mark.parametrize("sequential", [False, True], ids=["parallel-jacobi", "sequential-gauss-seidel"])
def test_fmu_container_matches_our_master(peer_case, tmp_path, sequential) -> None:
    pytest.importorskip("fmu_manipulation_toolbox",
                        reason="fmu-manipulation-toolbox is not installed (pip install fmu-manipulation-toolbox)")
    system, exported, jacobi = peer_case
    if sequential and "/native/" in Path(system.components[0].fmu).as_posix():
        pytest.skip("the native FMUs run in the parallel container; the sequential one tests the container's order")
    from fmpy import simulate_fmu

    fmu_files = [path for kind, path in exported.items() if kind != "ssp"]
    container = build_container(tmp_path / "container", system, fmu_files, SIGNALS, sequential, timeout=120)
    rows = simulate_fmu(str(container), start_time=0.0, stop_time=STOP, step_size=STEP, output_interval=STEP)
    if sequential:  # each FMU steps with the outputs of the FMUs before it in the configuration
        reference = cosim.run(system, "gauss-seidel", extrapolation=0,
                              algorithm_options={"order": [c.name for c in system.components]})
    else:
        reference = jacobi
    assert len(rows) == len(reference.time)
    for name in SIGNALS:
        assert _max_relative(rows[container_output_name(name)], reference[name]) < TOLERANCE, name  # measured: 0.0
    other = jacobi if sequential else cosim.run(system, "gauss-seidel", extrapolation=0,
                                                algorithm_options={"order": [c.name for c in system.components]})
    assert _max_relative(rows[container_output_name("circuit1.load_power")], other["circuit1.load_power"]) > 1e-3


@pytest.mark.parametrize("parameters", ["inline", "ssv"])
def test_pyssp_standard_reads_our_ssp_as_we_do(system, tmp_path, parameters) -> None:
    """An independent reader (pyssp-standard) sees in our archive what read_ssp sees, and its SSP 1.0 schema accepts it."""
    pyssp = pytest.importorskip("pyssp_standard", reason="pyssp-standard is not installed (pip install pyssp-standard)")
    from pyssp_standard.ssd import Component as SspComponent

    path = write_ssp(tmp_path / "vehicle.ssp", system, parameters=parameters)
    ours = read_ssp(path, fmu_dir=tmp_path / "ours")
    typed = {"Real": float, "Integer": int, "String": str, "Boolean": lambda text: text.strip().lower() in ("true", "1")}
    with pyssp.SSP(path, mode="r") as ssp:
        ssd = ssp.system_structure
        ssd.__check_compliance__()  # xmlschema against the SSP 1.0 schema (XSD 1.1); raises on any violation
        assert ssd.version == "1.0"
        elements = [e for e in ssd.system.elements if isinstance(e, SspComponent)]
        assert [(e.name, Path(e.source).name) for e in elements] == [(c.name, Path(c.fmu).name) for c in ours.components]
        for element, component in zip(elements, ours.components):
            values = {}
            for binding in element.parameter_bindings or []:  # pyssp neither opens .ssv sources nor types values
                found = pyssp.SSV(ssp.unpacked_path / binding.source).parameters if binding.source else binding.ssv.parameters
                values.update({(binding.prefix or "") + p["name"]: typed[p["type_name"]](p["type_value"].parameter["value"])
                               for p in found})
            assert values == dict(component.parameters), component.name
            # every connector is typed, and a Real one's unit is declared in ssd:Units
            assert all(c.type_ is not None and getattr(c.type_, "unit", None) in (None, *ssd.units.units)
                       for c in element.connectors), component.name
        assert [(f"{c.start_element}.{c.start_connector}", f"{c.end_element}.{c.end_connector}")
                for c in ssd.system.connections] == [(c.source, c.target) for c in ours.connections]
        assert ssd.check_connections(unconnected_inputs=True) == []  # kinds fit, one source per input, none left open
        experiment = ssd.default_experiment
        assert (experiment.start_time, experiment.stop_time) == (ours.experiment.start, ours.experiment.stop)
        (osp,) = [a for a in experiment.annotations.root if a.get("type") == "com.opensimulationplatform"]
        (fixed,) = osp.iter(f"{{{NAMESPACES['osp']}}}FixedStepAlgorithm")
        assert float(fixed.get("baseStepSize")) == ours.experiment.step


# ---------------------------------------------------------------------------------------------- SSP 2.0, OMSimulator

#: The prefix OMSimulator binds for its annotations (Snapshot.cpp), and matches literally when it reads.
OMS_NAMESPACE = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"


def _omsimulator_ssp(system: cosim.SystemDescription, path: Path, *, step_size: str = "0.001000",
                     float64: tuple[str, ...] = ()) -> Path:
    """``system`` as an SSP 2.0 archive in the form OMSimulator writes (its sources, src/OMSimulatorLib).

    ``Snapshot.cpp``: root ``version="2.0"`` with the SSP1 namespaces and ``oms``; the root system
    (``root``) holds the components (``ComponentFMUCS::exportToSSD``: type, source, a connector with
    ``ssc:Real unit`` and ``ssd:ConnectorGeometry`` for every input, output and parameter, an
    ``ssd:ElementGeometry``, an inline parameter set ``version="2.0"`` whose Real values carry the
    FMU's unit, undefined unless a connector uses it), the connections, and the system's
    simulation information (``SystemWC::exportToSSD_SimulationInformation``: ``oms:FixedStepMaster
    description="oms-ma" stepSize`` printed with ``%f``); ``ssd:Units`` from the connectors'
    units; ``ssd:DefaultExperiment`` with its own ``oms:SimulationInformation`` (result file). No
    libcosim annotation. Instances in ``float64`` use SSP 2.0's FMI 3.0 type names
    (``ssv:Float64``, ``ssc:Float64``) instead of ``ssv:Real``/``ssc:Real``.
    """
    from xml.sax.saxutils import quoteattr

    from railcosim.cosim.fmi import FmuModel

    files = {str(Path(c.fmu).resolve()): f"resources/{Path(c.fmu).name}" for c in system.components}
    units: dict[str, object] = {}
    elements = []
    for k, component in enumerate(system.components):
        model = FmuModel.open(component.fmu)
        real = "Float64" if component.name in float64 else "Real"
        connectors = []
        for n, variable in enumerate(v for v in model.model_description.modelVariables
                                     if v.causality in ("input", "output", "parameter")
                                     and v.type in ("Real", "Integer", "Boolean")):
            typed = f"<ssc:{real if variable.type == 'Real' else variable.type}" + \
                (f' unit="{variable.unit}"' if variable.unit else "") + "/>"
            if variable.unit:
                units[variable.unit] = next(u for u in model.model_description.unitDefinitions
                                            if u.name == variable.unit)
            connectors.append(f'<ssd:Connector name="{variable.name}" kind="{variable.causality}">{typed}'
                              f'<ssd:ConnectorGeometry x="{variable.causality == "output":d}" y="{n / 100:.6f}"/>'
                              "</ssd:Connector>")
        parameters = []
        for name, value in component.parameters.items():
            variable = model.variable(name)
            if variable.type == "Real":
                typed = f'<ssv:{real} value="{value!r}"' + (f' unit="{variable.unit}"' if variable.unit else "") + "/>"
            elif variable.type == "Boolean":
                typed = f'<ssv:Boolean value="{str(bool(value)).lower()}"/>'
            else:
                typed = f"<ssv:{variable.type} value={quoteattr(str(value))}/>"
            parameters.append(f'<ssv:Parameter name="{name}">{typed}</ssv:Parameter>')
        elements.append(
            f'<ssd:Component name="{component.name}" type="application/x-fmu-sharedlibrary" '
            f'source="{files[str(Path(component.fmu).resolve())]}">'
            f'<ssd:Connectors>{"".join(connectors)}</ssd:Connectors>'
            f'<ssd:ElementGeometry x1="{10 * k}.000000" y1="0.000000" x2="{10 * k + 10}.000000" y2="10.000000"/>'
            '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            f'<ssv:ParameterSet version="2.0" name="parameters"><ssv:Parameters>{"".join(parameters)}'
            '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>'
            "</ssd:Component>")
    connections = "".join(
        f'<ssd:Connection startElement="{c.source.split(".", 1)[0]}" startConnector="{c.source.split(".", 1)[1]}" '
        f'endElement="{c.target.split(".", 1)[0]}" endConnector="{c.target.split(".", 1)[1]}"/>'
        for c in system.connections)
    unit_list = "".join(f'<ssc:Unit name="{name}"><ssc:BaseUnit '
                        + " ".join(f'{f}="{getattr(u.baseUnit, f)}"' for f in ("kg", "m", "s", "A", "K", "mol", "cd",
                                                                              "rad"))
                        + f' factor="{u.baseUnit.factor}" offset="{u.baseUnit.offset}"/></ssc:Unit>'
                        for name, u in units.items())
    experiment = system.experiment
    ssd = f'''<?xml version="1.0"?>
<ssd:SystemStructureDescription xmlns:ssc="{NAMESPACES['ssc']}" xmlns:ssd="{NAMESPACES['ssd']}"
  xmlns:ssv="{NAMESPACES['ssv']}" xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
  xmlns:ssb="http://ssp-standard.org/SSP1/SystemStructureSignalDictionary" xmlns:oms="{OMS_NAMESPACE}"
  name="model" version="2.0">
  <ssd:System name="root">
    <ssd:Elements>{"".join(elements)}</ssd:Elements>
    <ssd:Connections>{connections}</ssd:Connections>
    <ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations><oms:SimulationInformation>
      <oms:FixedStepMaster description="oms-ma" stepSize="{step_size}" relativeTolerance="0.000100"/>
    </oms:SimulationInformation></oms:Annotations></ssc:Annotation></ssd:Annotations>
  </ssd:System>
  <ssd:Units>{unit_list}</ssd:Units>
  <ssd:DefaultExperiment startTime="{experiment.start:f}" stopTime="{experiment.stop:f}">
    <ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations>
      <oms:SimulationInformation resultFile="model_res.mat" loggingInterval="0.000000" bufferSize="10"
        signalFilter="resources/signalFilter.xml"/>
    </oms:Annotations></ssc:Annotation></ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
'''
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(SSD_NAME, ssd)
        for source, arcname in files.items():
            archive.write(source, arcname)
    return path


def _without_fmu_paths(system: cosim.SystemDescription) -> dict:
    data = system.to_dict()
    for component in data["components"]:
        component["fmu"] = Path(component["fmu"]).name
    return data


def test_an_omsimulator_ssp_2_runs_exactly_as_our_ssp_1(system, exported, jacobi, tmp_path) -> None:
    """OMSimulator's SSP 2.0 form (and SSP 2.0's Float64 names) of the system: the same system, the same run."""
    from railcosim.cosim.ssp import read_ssp_details

    path = _omsimulator_ssp(system, tmp_path / "oms.ssp", float64=("body",))
    details = read_ssp_details(path, fmu_dir=tmp_path / "oms")
    assert details.version == "2.0" and details.warnings == () and details.notes == ()
    assert details.step_source == "OMSimulator's oms:FixedStepMaster stepSize"
    assert details.system.experiment.step == STEP
    ours = read_ssp(exported["ssp"], fmu_dir=tmp_path / "ours")  # SSP 1.0, as we write it
    assert _without_fmu_paths(details.system) == _without_fmu_paths(ours)
    assert all(isinstance(v, float) for v in details.system.components[1].parameters.values()
               if not isinstance(v, (bool, str)))  # the body's ssv:Float64 values
    result = cosim.run(details.system, "jacobi", extrapolation=0)
    for name in SIGNALS:  # jacobi: the system itself, which our SSP 1.0 archive reproduces exactly (test above)
        assert np.array_equal(result[name], jacobi[name]), name


def _omsimulator_system_type(ssd: bytes) -> str | None:
    """The system type OMSimulator finds in an SSD (``Model::getSystemType``), by its literal-prefix lookups.

    It takes the *first* ``ssc:Annotation`` of the system's ``ssd:Annotations``; if that is
    ``org.openmodelica``, its ``oms:Annotations/oms:SimulationInformation`` names the master
    (``oms:FixedStepMaster`` or ``oms:VariableStepMaster``: a weakly coupled system, ``"wc"``).
    Without it the type stays ``oms_system_none``, and ``System::NewSystem`` fails with
    ``[NewSystem] internal error`` (``None`` here).
    """
    from lxml import etree

    def child(element, qualified: str):
        return next((c for c in element if isinstance(c.tag, str) and f"{c.prefix}:{etree.QName(c).localname}"
                     == qualified), None)

    system = child(etree.fromstring(ssd), "ssd:System")
    annotation = None if child(system, "ssd:Annotations") is None else child(child(system, "ssd:Annotations"),
                                                                               "ssc:Annotation")
    if annotation is None or annotation.get("type") != "org.openmodelica":
        return None
    information = child(child(annotation, "oms:Annotations"), "oms:SimulationInformation")
    for master in ("oms:FixedStepMaster", "oms:VariableStepMaster"):
        if information is not None and child(information, master) is not None and child(information, master).get(
                "description"):
            return "wc"
    return None


def test_our_ssp_carries_the_annotation_omsimulator_needs(system, exported, tmp_path) -> None:
    with zipfile.ZipFile(exported["ssp"]) as archive:
        ssd = archive.read(SSD_NAME)
    assert _omsimulator_system_type(ssd) == "wc"
    assert f'xmlns:oms="{OMS_NAMESPACE}"'.encode() in ssd
    assert b'<oms:FixedStepMaster description="oms-ma" stepSize="0.001" relativeTolerance="0.0001"/>' in ssd
    # with the bonds annotation too, OMSimulator's stays the first one (the only one it reads)
    bonds = (Bond(cosim.Connection("bogie1.body_force", "body.unit_force[1]"),
                  cosim.Connection("body.velocity[1]", "bogie1.body_velocity")),)
    path = write_ssp(tmp_path / "bonds.ssp", replace(system, bonds=bonds, experiment=cosim.Experiment(0, 1, 2.5e-4)))
    with zipfile.ZipFile(path) as archive:
        ssd = archive.read(SSD_NAME)
    assert _omsimulator_system_type(ssd) == "wc" and b'stepSize="0.00025"' in ssd and b"org.railcosim.bonds" in ssd
    # what the reader emulating OMSimulator says of an archive without it (as we wrote them before)
    assert _omsimulator_system_type(re.sub(rb'type="org.openmodelica"', b'type="x"', ssd)) is None


def test_the_step_comes_from_the_tools_annotations(system, exported, tmp_path) -> None:
    from railcosim.cosim.ssp import read_ssp_details

    ours = read_ssp_details(exported["ssp"], fmu_dir=tmp_path / "ours")  # both annotations, equal
    assert ours.system.experiment.step == STEP
    assert ours.step_source == "libcosim's osp:FixedStepAlgorithm baseStepSize and OMSimulator's oms:FixedStepMaster " \
                               "stepSize"
    oms = read_ssp_details(_omsimulator_ssp(system, tmp_path / "oms.ssp", step_size="0.002000"))
    assert oms.system.experiment.step == 0.002 and oms.step_source == "OMSimulator's oms:FixedStepMaster stepSize"
    given = read_ssp_details(tmp_path / "oms.ssp", step=5e-4, step_source="--step")
    assert given.system.experiment.step == 5e-4 and given.step_source == "--step"
    assert given.notes == ("SystemStructure.ssd: OMSimulator's oms:FixedStepMaster stepSize = 0.002 s is not used: the "
                           "step is 0.0005 s from --step",)

    def other_step(root) -> None:
        root.xpath("//oms:FixedStepMaster", namespaces=_NS)[0].set("stepSize", "0.002")

    disagree = _edited(exported["ssp"], tmp_path / "disagree.ssp", other_step)
    with pytest.raises(SspError, match=r"the step annotations disagree \(libcosim's osp:FixedStepAlgorithm "
                                       r"baseStepSize = 0.001 s, OMSimulator's oms:FixedStepMaster stepSize = "
                                       r"0.002 s\)"):
        read_ssp(disagree)
    assert read_ssp(disagree, step=0.002).experiment.step == 0.002
    for bad in ("0.000000", "fast"):  # OMSimulator prints steps with %f: below 1 us it writes 0
        with pytest.raises(SspError, match=rf"oms:FixedStepMaster stepSize = '{bad}': must be a"):
            read_ssp(_omsimulator_ssp(system, tmp_path / "bad.ssp", step_size=bad))


def test_run_reports_the_step_it_used_and_set_master_wins(system, tmp_path, capsys) -> None:
    from railcosim.harness.cli import main

    path = _omsimulator_ssp(system, tmp_path / "oms.ssp", step_size="0.002000")
    runs = tmp_path / "runs"
    for argv, step, source in (([], 0.002, "OMSimulator's oms:FixedStepMaster stepSize"),
                               (["--set", "master.step=1e-3"], 1e-3, "--set master.step"),
                               (["--set", "master.step=1e-3", "--step", "5e-4"], 5e-4, "--step")):
        assert main(["run", str(path), "--stop", "0.01", "--json", "--quiet", "--out", str(runs), *argv]) == 0
        captured = capsys.readouterr()
        summary = json.loads(captured.out)
        assert (summary["step"], summary["step_source"], summary["ssp_version"]) == (step, source, "2.0")
        assert summary["counters"]["steps"] == round(0.01 / step)
        assert f"railcosim: step {step!r} s from {source}" in captured.err
        assert Path(summary["out_dir"]) == runs / "oms" / summary["run_id"]  # each step its own run id
        metadata = json.loads((runs / "oms" / summary["run_id"] / "metadata.json").read_text())
        assert metadata["experiment"]["step"] == step and metadata["ssp"]["step_source"] == source
    # the other master settings apply too
    assert main(["run", str(path), "--stop", "0.01", "--json", "--quiet", "--out", str(runs), "--set",
                 "master.algorithm=gauss-seidel", "--set", "master.extrapolation=0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    metadata = json.loads((Path(summary["out_dir"]) / "metadata.json").read_text())
    assert len({path.name for path in (runs / "oms").iterdir() if not path.name.startswith(".")}) == 4
    assert (summary["algorithm"], summary["extrapolation"]) == ("gauss-seidel", 0)
    assert (metadata["algorithm"]["name"], metadata["algorithm"]["extrapolation"]) == ("gauss-seidel", 0)


@pytest.mark.parametrize("place", ["ssd:Units", "ssv:Units inline", "ssv:Units in the .ssv"])
def test_parameter_units_are_converted_into_the_fmus_units(system, tmp_path, place) -> None:
    """3000000 g for a bogie mass the FMU declares in kg is 3000 kg, exactly; the run equals the one given 3000 kg."""
    from lxml import etree

    from railcosim.cosim.ssp import read_ssp_details

    ssv = place.endswith(".ssv")
    path = write_ssp(tmp_path / "vehicle.ssp", system, parameters="ssv" if ssv else "inline")
    member = "resources/bogie1.ssv" if ssv else SSD_NAME

    def mass(text: str, unit: str | None = None, define: bool = True):
        def change(root) -> None:
            value = _value(root, None if ssv else "bogie1", "bogie_mass")
            value.set("value", text)
            if unit is not None:
                value.set("unit", unit)
            if unit is not None and define:
                if place == "ssd:Units":
                    units = root.find(f"{{{NAMESPACES['ssd']}}}Units")
                else:
                    parameter_set = root if ssv else value.xpath("ancestor::ssv:ParameterSet", namespaces=_NS)[0]
                    units = etree.SubElement(parameter_set, f"{{{NAMESPACES['ssv']}}}Units")
                unit_element = etree.SubElement(units, f"{{{NAMESPACES['ssc']}}}Unit", name="g")
                etree.SubElement(unit_element, f"{{{NAMESPACES['ssc']}}}BaseUnit", kg="1", factor="0.001")
        return _edited(path, tmp_path / f"{text}{unit}{define}.ssp", change, member)

    grams = read_ssp_details(mass("3000000", "g"))
    kilograms = read_ssp_details(mass("3000.0"))
    value = grams.system.components[2].parameters["bogie_mass"]
    assert value == 3000.0 and value == kilograms.system.components[2].parameters["bogie_mass"]
    assert grams.notes == (f"SystemStructure.ssd: component 'bogie1': parameter 'bogie_mass' = 3000000 g: read as "
                           "3000.0 kg",) if not ssv else len(grams.notes) == 1 and "read as 3000.0 kg" in grams.notes[0]
    assert _without_fmu_paths(grams.system) == _without_fmu_paths(kilograms.system)
    if place == "ssd:Units":  # one run each: the values are the same float, so the runs are the same
        short = cosim.Experiment(0.0, 0.05, STEP)
        a = cosim.run(replace(grams.system, experiment=short), "jacobi", extrapolation=0)
        b = cosim.run(replace(kilograms.system, experiment=short), "jacobi", extrapolation=0)
        assert np.array_equal(a["bogie1.displacement"], b["bogie1.displacement"])
    for text, unit, define, message in (
            ("3000000", "g", False, r"'bogie_mass' = 3000000 g \(ssv:Real\): unit 'g' is not defined in the SSP"),
            ("3000", "m", True, r"'bogie_mass' = 3000 m \(ssv:Real\): unit 'm' \(m\^1\) cannot be converted to 'kg' "
                                r"\(kg\^1\), the unit Bogie.fmu declares for 'bogie_mass'")):
        if unit == "m" and place != "ssd:Units":
            continue  # 'm' is one of the SSD's connector units
        with pytest.raises(SspError, match=message):
            read_ssp(mass(text, unit, define))


def test_values_typed_otherwise_than_the_fmu_declares(exported, system, tmp_path) -> None:
    """ssv:Real 1.0 for the Boolean 'reduced' is read as true, with a warning; 0.5, or text for a Real, is refused."""
    from lxml import etree

    def retyped(instance: str, name: str, kind: str, text: str):
        def change(root) -> None:
            value = _value(root, instance, name)
            value.getparent().replace(value, etree.Element(f"{{{NAMESPACES['ssv']}}}{kind}", value=text))
        return _edited(exported["ssp"], tmp_path / f"{name}-{kind}-{text}.ssp", change)

    with pytest.warns(SspWarning, match=r"component 'circuit2': parameter 'reduced' = 1.0 \(ssv:Real\): "
                                                  r"HarvesterCircuit.fmu declares 'reduced' Boolean: read as true"):
        back = read_ssp(retyped("circuit2", "reduced", "Real", "1.0"))
    assert back.components[-1].parameters["reduced"] is True
    assert _without_fmu_paths(back) == _without_fmu_paths(read_ssp(exported["ssp"]))
    with pytest.warns(SspWarning, match="'secondary_stiffness' = 2000000 \\(ssv:Int32\\).*read as 2000000.0"):
        assert read_ssp(retyped("bogie1", "secondary_stiffness", "Int32", "2000000")).components[2] \
            .parameters["secondary_stiffness"] == 2e6
    for instance, name, kind, text, message in (
            ("circuit2", "reduced", "Real", "0.5", r"'reduced' = 0.5 \(ssv:Real\): HarvesterCircuit.fmu declares "
                                                    r"'reduced' Boolean; write it as ssv:Boolean true or false"),
            ("circuit2", "reduced", "String", "true", r"'reduced' = true \(ssv:String\): .* write it as ssv:Boolean"),
            ("bogie1", "bogie_mass", "String", "heavy", r"'bogie_mass' = heavy \(ssv:String\): Bogie.fmu declares "
                                                        r"'bogie_mass' Real; write it as ssv:Real"),
            ("bogie1", "bogie_mass", "Boolean", "true", r"'bogie_mass' = true \(ssv:Boolean\)"),
            ("bogie1", "bogie_mass", "Int8", "300", r"'300' is outside the range of ssv:Int8 \(-128..127\)"),
            ("excitation", "track_kind", "Real", "1.0", r"'track_kind' = 1.0 \(ssv:Real\): Excitation.fmu declares "
                                                        r"'track_kind' String; write it as ssv:String")):
        with pytest.raises(SspError, match=message):
            read_ssp(retyped(instance, name, kind, text))
