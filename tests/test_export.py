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
import shutil
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from railcosim import cosim, physics
from railcosim.fmus import vehicle_system
from railcosim.cosim.ssp import NAMESPACES, SSD_NAME, SspError, fmpy_parameter_set, read_ssp, write_ssp
from railcosim.cosim.system import Bond
from railcosim.harness.export import export

#: Signals compared between the tools: a displacement and a relative-motion quantity (FMI_NOTES.md).
SIGNALS = ("body.displacement[1]", "circuit1.load_power", "circuit2.load_power", "bogie2.displacement",
           "body.velocity[2]")
TOLERANCE = 1e-9
STOP, STEP = 1.0, 1e-3


def _max_relative(a: np.ndarray, b: np.ndarray) -> float:
    """``max |a - b| / max |b|`` (signals pass through zero: relative to the signal's magnitude)."""
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def system(fmus) -> cosim.SystemDescription:
    """The Sec. 4 vehicle on a 25 m track, Ce = 1e5 N s/m, circuit 1 full and circuit 2 reduced; 1 s at 1 ms.

    The paper's own example sets every parameter to the FMUs' start values, so a tool that
    dropped the SSP's parameters would still agree; this system does not (checked below).
    """
    base = vehicle_system(physics.paper_example(harvesting_coefficient=1e5),
                                physics.Excitation.case_track(wavelength=25.0), "full",
                                experiment=cosim.Experiment(0.0, STOP, STEP), fmu_dir=next(iter(fmus.values())).parent)
    components = tuple(replace(c, parameters={**c.parameters, "reduced": True}) if c.name == "circuit2" else c
                       for c in base.components)
    return replace(base, components=components)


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


def test_an_edited_ssp_runs_with_our_master(system, exported, jacobi, tmp_path) -> None:
    """A system edited in another tool: same run as the original, and an edited value is used."""
    back = read_ssp(exported["ssp"], fmu_dir=tmp_path / "same")
    again = cosim.run(back, "jacobi", extrapolation=0)
    for name in SIGNALS:
        assert np.array_equal(again[name], jacobi[name]), name

    # Edit the SSD as another tool would (the secondary stiffness of bogie 1) and run it
    edited = tmp_path / "edited.ssp"
    with zipfile.ZipFile(exported["ssp"]) as source, zipfile.ZipFile(edited, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == SSD_NAME:
                from lxml import etree
                root = etree.fromstring(data)
                ns = {"ssd": NAMESPACES["ssd"], "ssv": NAMESPACES["ssv"]}
                (value,) = root.xpath("//ssd:Component[@name='bogie1']//ssv:Parameter"
                                      "[@name='secondary_stiffness']/ssv:Real", namespaces=ns)
                value.set("value", "2000000.0")
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            target.writestr(item, data)
    changed = read_ssp(edited, fmu_dir=tmp_path / "edited")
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

    for change, message in ((transformation, "transformations are not supported"),
                            (nested, "only components are supported"),
                            (outer, "system's own connectors are not supported"),
                            (mapping, "parameter mappings")):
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


def test_fmpy_ssp_matches_our_jacobi(exported, system, jacobi) -> None:
    from fmpy.ssp.simulation import simulate_ssp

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


def test_libcosim_matches_our_jacobi(exported, jacobi) -> None:
    pytest.importorskip("libcosimpy", reason="libcosimpy is not installed (pip install libcosimpy)")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    # The SSP's OSP annotation sets the fixed step and one worker thread (numWorkerThreads="1").
    execution = CosimExecution.from_ssp_file(str(exported["ssp"]))
    observer = CosimObserver.create_last_value()
    assert execution.add_observer(observer)
    references = []
    for name in SIGNALS:
        instance, variable = name.split(".", 1)
        index = execution.slave_index_from_instance_name(instance)
        (reference,) = [v.reference for v in execution.slave_variables(index) if v.name.decode() == variable]
        references.append((index, reference))
    values = []
    for _ in range(len(jacobi.time) - 1):
        assert execution.step(), execution.status()
        values.append([observer.last_real_values(index, [reference])[0] for index, reference in references])
    values = np.array(values)
    assert execution.status().current_time == round(STOP * 1e9)
    for k, name in enumerate(SIGNALS):
        assert _max_relative(values[:, k], jacobi[name][1:]) < TOLERANCE, name  # measured <= 2e-16


def _container_description(system: cosim.SystemDescription, signals: tuple[str, ...],
                           sequential: bool) -> dict:
    """fmu-manipulation-toolbox's JSON container description: one embedded FMU per instance.

    Its SSP import (alpha) ignores parameter bindings, so the description is written from the
    system: the instances' parameters become start values, the signals become outputs.
    """
    from railcosim.cosim.fmi import FmuModel
    from railcosim.cosim.ssp import format_value

    def port(reference: str) -> list[str]:
        instance, variable = reference.split(".", 1)
        return [f"{instance}.fmu", variable]

    start = []
    for component in system.components:
        model = FmuModel.open(component.fmu)
        for name, value in component.parameters.items():
            start.append([f"{component.name}.fmu", name, format_value(model.variable(name).type, value, name)])
    return {"name": "vehicle.fmu", "step_size": system.experiment.step, "mt": False, "sequential": sequential,
            "auto_link": False, "auto_input": False, "auto_output": False, "auto_parameter": False,
            "fmu": [f"{c.name}.fmu" for c in system.components],
            "path": {f"{c.name}.fmu": Path(c.fmu).name for c in system.components},
            "link": [port(c.source) + port(c.target) for c in system.connections],
            "output": [port(s) + [_container_name(s)] for s in signals],
            "start": start}


def _container_name(signal: str) -> str:
    return signal.replace(".", "__").replace("[", "_").replace("]", "")


@pytest.mark.parametrize("sequential", [False, True], ids=["parallel-jacobi", "sequential-gauss-seidel"])
def test_fmu_container_matches_our_master(exported, system, jacobi, tmp_path, sequential) -> None:
    pytest.importorskip("fmu_manipulation_toolbox",
                        reason="fmu-manipulation-toolbox is not installed (pip install fmu-manipulation-toolbox)")
    from fmpy import simulate_fmu

    folder = tmp_path / "container"
    folder.mkdir()
    for kind, path in exported.items():
        if kind != "ssp":
            shutil.copy2(path, folder / path.name)
    (folder / "vehicle.json").write_text(json.dumps(_container_description(system, SIGNALS, sequential)))
    build = subprocess.run([sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmucontainer", "-container",
                            "vehicle.json", "-fmu-directory", str(folder)] + (["-sequential"] if sequential else []),
                           check=False, capture_output=True, text=True, timeout=120)
    assert build.returncode == 0 and (folder / "vehicle.fmu").is_file(), build.stdout + build.stderr
    rows = simulate_fmu(str(folder / "vehicle.fmu"), start_time=0.0, stop_time=STOP, step_size=STEP,
                        output_interval=STEP)
    if sequential:  # each FMU steps with the outputs of the FMUs before it in the configuration
        reference = cosim.run(system, "gauss-seidel", extrapolation=0,
                              algorithm_options={"order": [c.name for c in system.components]})
    else:
        reference = jacobi
    assert len(rows) == len(reference.time)
    for name in SIGNALS:
        assert _max_relative(rows[_container_name(name)], reference[name]) < TOLERANCE, name  # measured: 0.0
    other = jacobi if sequential else cosim.run(system, "gauss-seidel", extrapolation=0,
                                                algorithm_options={"order": [c.name for c in system.components]})
    assert _max_relative(rows[_container_name("circuit1.load_power")], other["circuit1.load_power"]) > 1e-3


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
