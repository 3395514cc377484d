"""What every railcosim FMU's model description says about itself: units of the modal coordinates, the
project's copyright and license, and (``railcosim info``) a GUID that is the one its native binary holds.
"""

from __future__ import annotations

import re
import tomllib
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import ROOT
from railcosim.fmus.build import BuildStructure
from railcosim.fmus.framework import FMU_LICENSE
from railcosim.fmus.native import build_native_fmus, find_compiler
from railcosim.harness.cli import main

needs_compiler = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")


@pytest.fixture(scope="module")
def native(tmp_path_factory) -> dict[int, dict[str, Path]]:
    """Native FMI 2.0 (body, bogie) and FMI 3.0 (body) FMUs of the paper's structure."""
    if find_compiler() is None:
        pytest.skip("no C compiler: native FMUs cannot be built")
    return {2: build_native_fmus(tmp_path_factory.mktemp("native2"), BuildStructure(2, 2), ("VehicleBody", "Bogie")),
            3: build_native_fmus(tmp_path_factory.mktemp("native3"), BuildStructure(2, 2), ("VehicleBody",),
                                 fmi_version=3)}


def _check_units_and_license(path: Path) -> None:
    md = read_model_description(str(path))
    with open(ROOT / "pyproject.toml", "rb") as stream:
        project = tomllib.load(stream)["project"]
    assert md.license == project["license"]["text"] == FMU_LICENSE, path
    assert md.copyright and "railcosim" in md.copyright, path
    assert validate_fmu(str(path)) == [], path  # fmpy: the FMI 2.0 / 3.0 schema and its own checks
    if "VehicleBody" not in path.name:
        return
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    names = {v.name: v for v in md.modelVariables}
    for j in (1, 2):  # U = Phi q with the beam's dimensionless shapes: q in m, like the displacements
        q, qdot = (names.get(f"q[{j}]") or names["q"]), (names.get(f"qdot[{j}]") or names["qdot"])
        assert (q.unit, qdot.unit) == ("m", "m/s"), path
        assert "mass-normalised" in q.description, path
    assert (units["m"].m, units["m/s"].m, units["m/s"].s) == (1, 1, -1)


def test_pythonfmu_model_descriptions_declare_modal_units_copyright_and_license(fmus) -> None:
    for path in fmus.values():
        _check_units_and_license(path)


@needs_compiler
def test_native_model_descriptions_declare_modal_units_copyright_and_license(native) -> None:
    for path in [*native[2].values(), *native[3].values()]:
        _check_units_and_license(path)


def _edited(path: Path, target: Path, attribute: bytes) -> Path:
    """``path`` with the first hex digit of its GUID (``attribute``) changed in ``modelDescription.xml``."""
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as copy:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "modelDescription.xml":
                data, count = re.subn(attribute + rb'="\{(.)', lambda m: m[0][:-1] + (b"0" if m[1] != b"0" else b"1"),
                                      data, count=1)
                assert count == 1
            copy.writestr(info, data)
    return target


@needs_compiler
@pytest.mark.parametrize("version, attribute", [(2, b"guid"), (3, b"instantiationToken")])
def test_info_reports_a_guid_that_is_not_the_binarys_and_exits_1(native, tmp_path, capsys, version, attribute) -> None:
    original = native[version]["VehicleBody"]
    assert main(["info", str(original)]) == 0
    out = capsys.readouterr().out
    assert "is not the one its binary" not in out
    if version == 2:  # (FMI 3.0 FMUs are reported as not run by our master until it imports them)
        assert "validation: clean" in out
    edited = _edited(original, tmp_path / original.name, attribute)
    guid = read_model_description(str(original)).guid
    assert main(["info", str(edited)]) == 1
    out = capsys.readouterr().out
    assert "validation: clean" not in out
    assert f"(built with {guid})" in out, out
    identifier = read_model_description(str(original)).coSimulation.modelIdentifier
    assert re.search(rf"its binary binaries/(linux64|x86_64-linux)/{identifier}\.so was built with", out), out
