"""A plain C host (tests/data/c_conformance.c: libc and libdl, no FMI headers, no Python in its
environment) drives the native Bogie FMU, FMI 2.0 and 3.0, through the illegal call sequences of
issue 24 and the FMI 2.0 input-derivative semantics; the host asserts each status and logged message
and prints one line per check, which this test holds against the list of checks it must make."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from railcosim.fmus.build import BuildStructure
from railcosim.fmus.native import build_native_fmus, find_compiler

from conftest import DATA

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")

#: Every check the host must pass, by FMI version (its "ok NAME" lines; repeated calls are listed once).
CHECKS = {
    2: ["fmi2DoStep before fmi2EnterInitializationMode", "fmi2DoStep in initialization mode",
        "fmi2SetupExperiment after initialization",
        "fmi2DoStep from the start time (SetupExperiment refused: the time is unchanged)",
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
        "fmi3EnterInitializationMode after initialization", "fmi3DoStep from the start time",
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
    run = subprocess.run(_command(host, fmu, version, tmp_path / "bogie"), capture_output=True, text=True,
                         timeout=60, env={"PATH": "/usr/bin:/bin"})
    lines = run.stdout.splitlines()
    assert not [line for line in lines if not line.startswith("ok ")], run.stdout
    assert run.returncode == 0, run.stdout + run.stderr
    passed = {line[3:] for line in lines}
    assert [check for check in CHECKS[version] if check not in passed] == []
