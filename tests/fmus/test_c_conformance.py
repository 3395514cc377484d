"""A plain C host (tests/data/c_conformance.c: libc and libdl, no FMI headers, no Python in its
environment) drives the native Bogie FMU, FMI 2.0 and 3.0, through the illegal call sequences of
issue 24 and the FMI 2.0 input-derivative semantics; the host asserts each status and logged message
and prints one line per check, which this test holds against the list of checks it must make (and
runs again under valgrind where it is installed)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from railcosim.fmus.build import BuildStructure
from railcosim.fmus.native import build_native_fmus, find_compiler

from conftest import DATA

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")

#: Every check the host must pass, by FMI version (its "ok NAME" lines; repeated calls are listed once).
CHECKS = {
    2: ["fmi2DoStep before fmi2EnterInitializationMode", "fmi2DoStep in initialization mode",
        "fmi2SetupExperiment after initialization",
        "fmi2DoStep from the start time (the refused call left the time unchanged)",
        "fmi2DoStep from a communication point that is not the FMU's time", "the refused step changed nothing",
        "fmi2SetReal of a fixed parameter after initialization", "fmi2DoStep from the FMU's time",
        "fmi2DoStep after fmi2Terminate",
        "a derivative changes the step it was set for",
        "the FMU keeps the input's value as set (fmi2GetReal of the input after the step)",
        "the outputs after the step are at its end (the input's polynomial at t + h)",
        "setting the input recomputes the outputs",
        "a step without new derivatives holds the input (as with derivatives set to 0)",
        "a derivative set again acts again"],
    3: ["fmi3DoStep before fmi3EnterInitializationMode", "fmi3DoStep in initialization mode",
        "fmi3EnterInitializationMode after initialization",
        "fmi3DoStep from the start time (the refused call left the time unchanged)",
        "fmi3DoStep from a communication point that is not the FMU's time", "the refused step changed nothing",
        "fmi3SetFloat64 of a fixed parameter after initialization", "fmi3DoStep from the FMU's time",
        "fmi3DoStep after fmi3Terminate"],
}


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    """tests/data/c_conformance.c compiled (C99, every warning an error)."""
    binary = tmp_path_factory.mktemp("c_conformance") / "c_conformance"
    subprocess.run([find_compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(binary),
                    str(DATA / "c_conformance.c"), "-ldl"], check=True, capture_output=True, text=True)
    return binary


def _command(host: Path, fmu: Path, version: int, folder: Path) -> list[str]:
    from fmpy import extract, read_model_description

    description = read_model_description(str(fmu))
    extracted = Path(extract(str(fmu), unzipdir=str(folder)))
    platform = "linux64" if version == 2 else "x86_64-linux"
    library = extracted / "binaries" / platform / f"{description.coSimulation.modelIdentifier}.so"
    resources = (extracted / "resources").as_uri() if version == 2 else str(extracted / "resources") + "/"
    references = {v.name: v.valueReference for v in description.modelVariables}
    return [str(host), str(version), str(library), resources, description.guid,
            *(str(references[name]) for name in ("bogie_mass", "em_force", "body_force", "displacement"))]


@pytest.mark.parametrize("version", [2, 3])
def test_a_c_host_finds_every_illegal_call_refused_with_a_message(host, version: int, tmp_path) -> None:
    fmu = build_native_fmus(tmp_path / "fmus", BuildStructure(), ["Bogie"], fmi_version=version)["Bogie"]
    command = _command(host, fmu, version, tmp_path / "bogie")
    run = subprocess.run(command, capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    lines = run.stdout.splitlines()
    assert not [line for line in lines if not line.startswith("ok ")], run.stdout
    assert run.returncode == 0, run.stdout + run.stderr
    passed = {line[3:] for line in lines}
    assert [check for check in CHECKS[version] if check not in passed] == []
    if shutil.which("valgrind"):  # the refused calls leak nothing and touch no invalid memory
        checked = subprocess.run(["valgrind", "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=all",
                                  "--quiet", *command], capture_output=True, text=True, timeout=300,
                                 env={"PATH": "/usr/bin:/bin"})
        assert checked.returncode == 0, checked.stderr[-3000:]


def test_an_fmu_state_keeps_the_derivatives_not_yet_used_and_the_set_values(tmp_path) -> None:
    """Through fmpy: a state taken after fmi2SetRealInputDerivatives and before the step restores the
    pending derivative (plain and serialized: the step repeats bit for bit; without it the step
    differs), and a state taken after a step keeps the end-of-step outputs and the input as set."""
    from fmi_driver import OK, Fmu, status_of

    fmu = Fmu(build_native_fmus(tmp_path / "fmus", BuildStructure(), ["Bogie"])["Bogie"], 2, "pending")
    outputs = ["displacement", "velocity", "body_force"]
    try:
        fmu.initialize()
        assert fmu.step(0.0) == OK

        def derivative(value: float) -> int:
            return status_of(lambda: fmu.fmu.setRealInputDerivatives([fmu.refs["em_force"]], [1], [value]))

        assert derivative(1.0e4) == OK
        state = fmu.get_state()
        data = fmu.serialize(state)
        assert fmu.step(1e-3) == OK
        after, force = fmu.get_real(outputs), fmu.get_real(["em_force"])
        assert force[0] == 0.0  # the value set, not u + h u'
        later = fmu.get_state()
        for restored in (state, fmu.deserialize(data)):
            assert fmu.set_state(restored) == OK and fmu.step(1e-3) == OK
            assert np.array_equal(fmu.get_real(outputs), after)
        assert fmu.set_state(state) == OK and derivative(0.0) == OK and fmu.step(1e-3) == OK
        assert not np.array_equal(fmu.get_real(outputs), after)  # the pending derivative mattered
        assert fmu.set_state(later) == OK
        assert np.array_equal(fmu.get_real(outputs), after) and fmu.get_real(["em_force"])[0] == 0.0
    finally:
        fmu.free()


@pytest.mark.parametrize("version", [2, 3])
def test_each_native_fmu_documents_how_its_inputs_vary(version: int, tmp_path) -> None:
    """The FMU's documentation entry point (FMI 2.0: documentation/_main.html, FMI 3.0: index.html) states
    the semantics, FMI 2.0's with the standard's sentence they follow."""
    import zipfile

    from railcosim.fmus.native.documentation import FMI2_QUOTE

    fmu = build_native_fmus(tmp_path / "fmus", BuildStructure(), ["Bogie"], fmi_version=version)["Bogie"]
    with zipfile.ZipFile(fmu) as archive:
        page = archive.read("documentation/_main.html" if version == 2 else "documentation/index.html").decode()
    if version == 2:
        assert FMI2_QUOTE in page and "a step without new derivatives holds each input" in page
    else:
        assert "keep their values until set again" in page and "_rate2" in page
