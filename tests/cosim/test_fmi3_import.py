"""FMI 3.0 co-simulation FMUs in our master: the native FMI 3.0 export against the FMI 2.0 one.

The two builds are the same model code behind the two APIs (fmus/native/c/fmi2.c, fmi3.c); the
FMI 2.0 FMUs take the extrapolated inputs by fmi2SetRealInputDerivatives, the FMI 3.0 ones by
their ``*_rate`` input arrays, and both step exactly for a polynomial input, so the coupled Sec. 4
system must give the same signals (to rounding) in every master algorithm.
"""

from __future__ import annotations

import dataclasses
import io
import pickle
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from railcosim import cosim, fmus, physics
from railcosim.cosim.errors import CosimError, FmuError
from railcosim.cosim.fmi import Fmu3Instance, FmuInstance, FmuModel, check_fmu, open_instance
from railcosim.cosim.ssp import read_ssp, write_ssp
from railcosim.fmus.native import build_native_fmus, find_compiler
from railcosim.fmus.vehicle import structure_of

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")

STOP = 0.2  # s: 200 steps of 1 ms, a fifth of the 25 m track wavelength's period at 300 km/h and more


@pytest.fixture(scope="module")
def systems(tmp_path_factory) -> tuple[cosim.SystemDescription, cosim.SystemDescription]:
    """The Sec. 4 system (track, Ce = 5e4) of native FMI 2.0 FMUs, and the same of native FMI 3.0 FMUs."""
    out = tmp_path_factory.mktemp("fmi3_import")
    vehicle = physics.paper_example(harvesting_coefficient=5e4)
    fmi2 = fmus.vehicle_system(vehicle, physics.Excitation.case_track(wavelength=25.0), "full",
                               experiment=cosim.Experiment(start=0.0, stop=STOP, step=1e-3), fmu_dir=out,
                               fmu_kind="native")
    built = build_native_fmus(out / "fmi3", structure_of(vehicle), fmi_version=3)
    by_file = {path.name: path for path in built.values()}
    components = tuple(dataclasses.replace(c, fmu=str(by_file[Path(c.fmu).name])) for c in fmi2.components)
    return fmi2, dataclasses.replace(fmi2, components=components)


def _worst(reference: cosim.CosimResult, result: cosim.CosimResult) -> tuple[float, str]:
    """The largest difference of a recorded signal, relative to that signal's peak, and its name."""
    assert reference.signals.keys() == result.signals.keys()
    return max((float(np.max(np.abs(result.signals[k] - reference.signals[k])))
                / max(float(np.max(np.abs(reference.signals[k]))), 1e-300), k) for k in reference.signals)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel", "iterative", "newton"])
def test_fmi3_system_equals_the_fmi2_system(systems, algorithm: str) -> None:
    fmi2, fmi3 = systems
    reference = cosim.run(fmi2, algorithm, extrapolation=1)
    result = cosim.run(fmi3, algorithm, extrapolation=1)
    worst, name = _worst(reference, result)
    assert worst <= 1e-12, f"{name}: {worst:.3g} of its peak"
    assert len(result.time) == len(reference.time) == round(STOP / 1e-3) + 1
    assert np.max(np.abs(result.signals["body.displacement[1]"])) > 1e-4  # a moving system, not zeros
    # the FMI 3.0 FMUs got the extrapolated inputs as their *_rate arrays (FMI 3.0 has no input derivatives)
    assert result.counters.rate_companion_slaves == reference.counters.input_derivative_slaves == 5
    if algorithm == "newton":  # directional derivatives read from FMI 3.0's providesDirectionalDerivatives
        assert result.counters.directional_jacobians == reference.counters.directional_jacobians >= 1
        assert result.counters.iterations == reference.counters.iterations
    if algorithm in ("jacobi", "gauss-seidel"):
        assert reference.metadata["loop"]["used"] == "compiled"
        assert result.metadata["loop"]["used"] == "python"
        assert "FMI 3.0" in result.metadata["loop"]["reason"]


def test_fmi3_and_fmi2_fmus_mix_in_one_system(systems) -> None:
    """An FMI 3.0 body among FMI 2.0 bogies and circuits: each gets the extrapolation its way."""
    fmi2, fmi3 = systems
    body3 = next(c.fmu for c in fmi3.components if c.name == "body")
    mixed = dataclasses.replace(fmi2, components=tuple(dataclasses.replace(c, fmu=body3) if c.name == "body" else c
                                                       for c in fmi2.components))
    result = cosim.run(mixed, "gauss-seidel", extrapolation=2)
    worst, name = _worst(cosim.run(fmi2, "gauss-seidel", extrapolation=2), result)
    assert worst <= 1e-12, f"{name}: {worst:.3g} of its peak"
    assert (result.counters.rate_companion_slaves, result.counters.input_derivative_slaves) == (1, 4)


def test_compiled_loop_refuses_fmi3_saying_why(systems) -> None:
    with pytest.raises(CosimError, match=r"Excitation\.fmu is an FMI 3\.0 FMU; the compiled loop calls FMI 2\.0"):
        cosim.run(systems[1], "jacobi", extrapolation=1, loop="compiled")


def _body3(systems) -> FmuModel:
    return FmuModel.open(next(c.fmu for c in systems[1].components if c.name == "body"))


def test_fmi3_arrays_are_flattened_like_the_fmi2_export(systems) -> None:
    body2 = FmuModel.open(next(c.fmu for c in systems[0].components if c.name == "body"))
    body3 = _body3(systems)
    assert (body2.fmi_version, body3.fmi_version) == (2, 3)
    assert check_fmu(body3.path) == []
    fmi2_names = {name for name, v in body2.variables.items() if v.causality in ("input", "output", "parameter")}
    fmi3_names = {name for name, v in body3.variables.items() if v.causality in ("input", "output", "parameter")}
    assert fmi2_names <= fmi3_names  # and the FMI 3.0 body has the *_rate arrays besides
    assert {"unit_force_rate[1]", "unit_force_rate2[2]"} <= fmi3_names - fmi2_names
    for name in ("unit_force[1]", "displacement[2]", "velocity[1]"):
        assert body3.variables[name].type == body2.variables[name].type == "Real"
        assert body3.variables[name].start == body2.variables[name].start or \
            float(body3.variables[name].start) == float(body2.variables[name].start)
    copy = pickle.loads(pickle.dumps(body3))  # models travel to sweep workers
    assert copy.variables["unit_force[2]"].offset == 1 and copy.variables["unit_force[2]"].size == 2


def test_fmi3_instance_sets_elements_and_keeps_the_others(systems) -> None:
    """An element set alone keeps its array's other elements; state replays; the feed-through is FMI 2.0's."""
    body3 = _body3(systems)
    body2 = FmuModel.open(next(c.fmu for c in systems[0].components if c.name == "body"))
    three, two = open_instance(body3, "body3"), open_instance(body2, "body2")
    assert isinstance(three, Fmu3Instance) and type(two) is FmuInstance
    try:
        for instance in (three, two):
            instance.initialize(0.0, 1.0)
            instance.set_real(["unit_force[1]", "unit_force[2]"], [1e3, -2e3])
            instance.set_real(["unit_force[2]"], [5e3])  # unit_force[1] stays 1e3
        outputs = ["displacement[1]", "displacement[2]", "velocity[1]", "velocity[2]"]
        for instance in (three, two):
            instance.do_step(0.0, 1e-3)
        np.testing.assert_array_equal(three.get_real(outputs), two.get_real(outputs))
        assert np.all(three.get_real(outputs) != 0.0)
        state = three.get_state()
        data = three.serialize_state(state)
        after = [three.do_step(1e-3, 1e-3), three.get_real(outputs)][1]
        three.set_state(three.deserialize_state(data), 1e-3)
        three.do_step(1e-3, 1e-3)
        np.testing.assert_array_equal(three.get_real(outputs), after)  # replayed bit for bit
        three.free_state(state)
        inputs = ["unit_force[1]", "unit_force[2]"]
        np.testing.assert_allclose(three.feedthrough(outputs, inputs), two.feedthrough(outputs, inputs),
                                   rtol=1e-12, atol=0.0)
    finally:
        three.free()
        two.free()


def test_fmi3_errors_name_fmi3_functions(systems) -> None:
    three = open_instance(_body3(systems), "body3")
    try:
        three.initialize(0.0, 1.0)
        three.set_real(["unit_force[1]"], [float("nan")])
        with pytest.raises(FmuError) as caught:
            three.do_step(0.0, 1e-3)
        assert caught.value.function == "fmi3DoStep" and caught.value.status == "discard"
        assert any("unit_force" in m for m in caught.value.messages), caught.value.messages
    finally:
        three.free()


def _swap_fmus(archive: Path, out: Path, replace) -> Path:
    """A copy of the SSP ``archive`` whose FMU members are ``replace(member name, bytes)``."""
    with zipfile.ZipFile(archive) as source, zipfile.ZipFile(out, "w") as target:
        for info in source.infolist():
            data = source.read(info)
            target.writestr(info, replace(info.filename, data) if info.filename.endswith(".fmu") else data)
    return out


def test_ssp_archive_of_fmi3_fmus_runs(systems, tmp_path) -> None:
    fmi2, fmi3 = systems
    folder = Path(next(c.fmu for c in fmi3.components)).parent
    archive = _swap_fmus(write_ssp(tmp_path / "fmi2.ssp", fmi2), tmp_path / "fmi3.ssp",
                         lambda member, _data: (folder / Path(member).name).read_bytes())
    system = read_ssp(archive)
    assert {FmuModel.open(c.fmu).fmi_version for c in system.components} == {3}
    worst, name = _worst(cosim.run(fmi2, "jacobi", extrapolation=1), cosim.run(system, "jacobi", extrapolation=1))
    assert worst <= 1e-12, f"{name}: {worst:.3g} of its peak"


def test_fmi3_model_exchange_only_fmu_is_refused(systems, tmp_path) -> None:
    fmi2, fmi3 = systems
    folder = Path(next(c.fmu for c in fmi3.components)).parent

    def model_exchange_bogie(member: str, data: bytes) -> bytes:
        data = (folder / Path(member).name).read_bytes()
        if not member.endswith("Bogie.fmu"):
            return data
        buffer = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(data)) as fmu, zipfile.ZipFile(buffer, "w") as edited:
            for info in fmu.infolist():
                content = fmu.read(info)
                if info.filename == "modelDescription.xml":
                    content, n = re.subn(rb"<CoSimulation [^>]*/>", b'<ModelExchange modelIdentifier="Bogie"/>',
                                         content)
                    assert n == 1
                edited.writestr(info, content)
        return buffer.getvalue()

    archive = _swap_fmus(write_ssp(tmp_path / "fmi2.ssp", fmi2), tmp_path / "me.ssp", model_exchange_bogie)
    done = subprocess.run([sys.executable, "-m", "railcosim", "run", str(archive), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "Bogie.fmu: not a co-simulation FMU" in done.stderr and "model exchange only" in done.stderr
    assert "Traceback" not in done.stderr
