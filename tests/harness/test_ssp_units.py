"""Units of SSP connections: a connector in ``mm`` feeding an input in ``m`` converts (and says so in the
run's metadata), an offset unit converts exactly, incompatible units are refused with exit 2 naming the
connection, and the archive we export still declares its connectors' units.
"""

from __future__ import annotations

import json
import re
import zipfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from railcosim import cosim
from railcosim.cosim.ssp import read_ssp_details
from railcosim.cosim.ssp.units import Unit, conversion
from railcosim.harness.cli import main

#: Millimetre units added to the exported SSD's ssd:Units.
MM_UNITS = (b'<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
            b'<ssc:Unit name="mm/s"><ssc:BaseUnit m="1" s="-1" factor="0.001"/></ssc:Unit>')
STOP = "0.3"


@pytest.fixture(scope="module")
def archive(fmus_dir, tmp_path_factory) -> Path:
    """The exported SSP of the Sec. 4 example (pythonfmu FMUs), made once."""
    out = tmp_path_factory.mktemp("export")
    assert main(["export", "--out", str(out), "--fmu-dir", str(fmus_dir)]) == 0
    return out / "railcosim.ssp"


@pytest.fixture(scope="module")
def native_archive(tmp_path_factory) -> Path:
    """The exported SSP of the Sec. 4 example with native FMUs (about 6 s to build)."""
    from railcosim.fmus.native import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler: native FMUs cannot be built")
    out = tmp_path_factory.mktemp("export_native")
    assert main(["export", "--fmu-kind", "native", "--out", str(out), "--fmu-dir", str(out / "fmus")]) == 0
    return out / "railcosim.ssp"


def _ssd(archive: Path) -> bytes:
    with zipfile.ZipFile(archive) as source:
        return source.read("SystemStructure.ssd")


def _with_ssd(archive: Path, target: Path, ssd: bytes) -> Path:
    """A copy of ``archive`` at ``target`` whose SystemStructure.ssd is ``ssd``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(archive) as source, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as copy:
        for info in source.infolist():
            copy.writestr(info.filename, ssd if info.filename == "SystemStructure.ssd" else source.read(info))
    return target


def _track_connectors_in(ssd: bytes, height: bytes, velocity: bytes) -> bytes:
    """``ssd`` with the excitation's track connectors declared in ``height`` and ``velocity`` units."""
    ssd, heights = re.subn(rb'(<ssd:Connector name="track_height\[\d\]" kind="output">\s*<ssc:Real unit=")m"',
                           rb'\g<1>' + height + b'"', ssd)
    ssd, velocities = re.subn(rb'(<ssd:Connector name="track_velocity\[\d\]" kind="output">\s*<ssc:Real unit=")m/s"',
                              rb'\g<1>' + velocity + b'"', ssd)
    assert heights == velocities == 2
    return ssd.replace(b"<ssd:Units>", b"<ssd:Units>" + MM_UNITS, 1)


def _scaled_track(ssd: bytes) -> bytes:
    """``ssd`` with the excitation's track amplitude divided by 1000 (all connectors in metres)."""
    amplitude = re.search(rb'<ssv:Parameter name="track_amplitude">\s*<ssv:Real value="([^"]+)"', ssd)
    assert amplitude is not None
    return ssd.replace(amplitude[0], amplitude[0].replace(amplitude[1], repr(float(amplitude[1]) / 1000).encode()))


def _run(ssp: Path, out: Path, capsys) -> Path:
    assert main(["run", str(ssp), "--stop", STOP, "--quiet", "--json", "--out", str(out)]) == 0
    return Path(json.loads(capsys.readouterr().out)["out_dir"])


def test_a_connector_in_mm_feeding_an_input_in_m_is_converted_and_noted(archive, tmp_path, capsys) -> None:
    ssd = _ssd(archive)
    converted = _run(_with_ssd(archive, tmp_path / "mm" / "railcosim.ssp", _track_connectors_in(ssd, b"mm", b"mm/s")),
                     tmp_path / "out", capsys)
    # the truth: the all-metre archive with the track 1000 times smaller (the model is linear, from rest)
    scaled = _run(_with_ssd(archive, tmp_path / "scaled" / "railcosim.ssp", _scaled_track(ssd)), tmp_path / "out2",
                  capsys)
    plain = _run(archive, tmp_path / "out3", capsys)

    time, signals = cosim.load_signals(converted)
    time_scaled, truth = cosim.load_signals(scaled)
    _, metres = cosim.load_signals(plain)
    assert np.array_equal(time, time_scaled) and len(time) == 301
    coupled = [name for name in truth if not name.startswith("excitation.")]
    assert "body.displacement[1]" in coupled and "bogie1.displacement" in coupled
    for name in coupled:
        reach = max(np.max(np.abs(truth[name])), 1e-300)
        # round-off only: 0.001 * (A sin) here against (A / 1000) sin there, through the same linear steps
        assert np.max(np.abs(signals[name] - truth[name])) <= 1e-9 * reach, name
    body = "body.displacement[1]"
    assert np.max(np.abs(metres[body])) > 100 * np.max(np.abs(signals[body])) > 0  # not the all-metre run

    ssp = json.loads((converted / "metadata.json").read_text())["ssp"]
    conversions = {c["connection"]: c for c in ssp["unit_conversions"]}
    assert sorted(conversions) == sorted(f"excitation.track_{q}[{k}] -> bogie{k}.track_{q}"
                                         for k in (1, 2) for q in ("height", "velocity"))
    assert conversions["excitation.track_height[1] -> bogie1.track_height"] == {
        "connection": "excitation.track_height[1] -> bogie1.track_height", "from": "mm", "to": "m",
        "factor": 0.001, "offset": 0.0}
    assert any("excitation.track_velocity[2] -> bogie2.track_velocity: 'mm/s' to 'm/s'" in note for note in ssp["notes"])
    assert json.loads((plain / "metadata.json").read_text())["ssp"]["unit_conversions"] == []
    assert converted.name != plain.name  # the conversion is part of what the run computes (its id)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "newton"])
def test_every_coupling_converts_alike(archive, request, tmp_path, capsys, algorithm) -> None:
    """Sequential coupling (interpolated inputs) and Newton on the native FMUs (which give directional
    derivatives, per unit of their own inputs: its Jacobian is taken by finite differences through the
    conversion) equal their all-metre runs with the track 1000 times smaller."""
    archive = request.getfixturevalue("native_archive") if algorithm == "newton" else archive
    capsys.readouterr()  # what the export printed, if it ran now
    ssd = _ssd(archive)
    flags = ["--stop", "0.1", "--set", f"master.algorithm={algorithm}", "--quiet", "--json"]
    runs = []
    for edited in (_track_connectors_in(ssd, b"mm", b"mm/s"), _scaled_track(ssd)):
        ssp = _with_ssd(archive, tmp_path / f"{len(runs)}" / "railcosim.ssp", edited)
        assert main(["run", str(ssp), *flags, "--out", str(tmp_path / "out")]) == 0
        summary = json.loads(capsys.readouterr().out)
        if algorithm == "newton":
            jacobian = summary["counters"]["newton_jacobian"]
            # the truth's Newton may go over to finite differences later (slow iteration): it starts directional
            assert (jacobian == "finite-difference (connections convert units)") if not runs else \
                jacobian.startswith("directional"), jacobian
        runs.append(cosim.load_signals(summary["out_dir"])[1])
    signals, truth = runs
    # the bonds' energy residuals are round-off of the energy balance in both runs (1e-18 J), not a response
    for name in (n for n in truth if not n.startswith(("excitation.", "energy_residual"))):
        # round-off, and for Newton its iteration tolerance relative to each signal's scale
        assert np.max(np.abs(signals[name] - truth[name])) <= 1e-7 * max(np.max(np.abs(truth[name])), 1e-300), name


def test_the_compiled_loop_steps_aside_for_a_converting_connection(archive, tmp_path, capsys) -> None:
    ssp = _with_ssd(archive, tmp_path / "mm.ssp", _track_connectors_in(_ssd(archive), b"mm", b"mm/s"))
    # asked for, it is refused as any run it does not apply to (a run that cannot be done as asked: exit 1)
    assert main(["run", str(ssp), "--stop", "0.01", "--loop", "compiled", "--quiet", "--out", str(tmp_path)]) == 1
    assert "connections into bogie1, bogie2 convert units" in capsys.readouterr().err
    out = _run(ssp, tmp_path / "auto", capsys)  # by default the Python loop runs, and the metadata says why
    loop = json.loads((out / "metadata.json").read_text())["loop"]
    assert loop["used"] == "python" and "convert units" in loop["reason"], loop


def test_an_offset_unit_converts_exactly() -> None:
    kelvin = Unit("K", (0, 0, 0, 0, 1, 0, 0, 0))
    celsius = Unit("degC", kelvin.exponents, Fraction(1), Fraction("273.15"))
    fahrenheit = Unit("degF", kelvin.exponents, Fraction(5, 9), Fraction("459.67") * Fraction(5, 9))
    assert conversion(celsius, kelvin, "c") == (1, Fraction("273.15"))
    assert conversion(kelvin, celsius, "c") == (1, Fraction("-273.15"))
    factor, offset = conversion(fahrenheit, celsius, "c")  # 212 degF is 100 degC, 32 degF is 0 degC, exactly
    assert (factor * 212 + offset, factor * 32 + offset) == (100, 0)
    millimetre = Unit("mm", (0, 1, 0, 0, 0, 0, 0, 0), Fraction("0.001"))
    assert conversion(millimetre, Unit("km", millimetre.exponents, Fraction(1000)), "c") == (Fraction(1, 10**6), 0)


def test_an_offset_connection_reaches_the_input_as_factor_and_offset(archive, tmp_path) -> None:
    """A made-up connector unit with an offset (height above a datum 2.5 mm below the rail): the system's
    connection carries factor and offset as the units' definitions give them."""
    ssd = _ssd(archive).replace(b'<ssd:Connector name="track_height[1]" kind="output">\n            <ssc:Real unit="m"/>',
                                b'<ssd:Connector name="track_height[1]" kind="output">\n            <ssc:Real unit="hmm"/>')
    ssd = ssd.replace(b"<ssd:Units>", b'<ssd:Units><ssc:Unit name="hmm"><ssc:BaseUnit m="1" factor="0.001" '
                      b'offset="-0.0025"/></ssc:Unit>', 1)
    details = read_ssp_details(_with_ssd(archive, tmp_path / "offset.ssp", ssd), fmu_dir=tmp_path / "x")
    (connection,) = [c for c in details.system.connections if c.converts]
    assert (connection.source, connection.target) == ("excitation.track_height[1]", "bogie1.track_height")
    assert (connection.factor, connection.offset) == (0.001, -0.0025)


@pytest.mark.parametrize("unit", [b"s", b"undefined_unit"])
def test_incompatible_connection_units_exit_2_naming_the_connection(archive, tmp_path, capsys, unit) -> None:
    ssd = _ssd(archive).replace(b'<ssd:Connector name="track_height[2]" kind="output">\n            <ssc:Real unit="m"/>',
                                b'<ssd:Connector name="track_height[2]" kind="output">\n            <ssc:Real unit="'
                                + unit + b'"/>')
    ssd = ssd.replace(b"<ssd:Units>", b'<ssd:Units><ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit>', 1)
    ssp = _with_ssd(archive, tmp_path / "bad.ssp", ssd)
    out = tmp_path / "out"
    assert main(["run", str(ssp), "--stop", "0.01", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "connection excitation.track_height[2] -> bogie2.track_height" in err, err
    assert ("'s' (s^1) cannot be converted to 'm' (m^1)" if unit == b"s" else "'undefined_unit', which ssd:Units "
            "does not define") in err, err
    assert "Traceback" not in err and not out.exists()


def test_the_exported_archive_declares_its_connectors_units(archive) -> None:
    ssd = _ssd(archive).decode()
    assert re.search(r'<ssd:Connector name="track_height\[1\]" kind="output">\s*<ssc:Real unit="m"/>', ssd)
    assert re.search(r'<ssd:Connector name="body_force" kind="output">\s*<ssc:Real unit="N"/>', ssd)
    assert '<ssc:Unit name="m">' in ssd and '<ssc:Unit name="N">' in ssd


def test_writing_a_converting_connection_is_refused_not_dropped(archive, tmp_path) -> None:
    from railcosim.cosim.errors import SspError
    from railcosim.cosim.ssp import write_ssp

    details = read_ssp_details(_with_ssd(archive, tmp_path / "mm.ssp", _track_connectors_in(_ssd(archive), b"mm",
                                                                                            b"mm/s")),
                               fmu_dir=tmp_path / "x")
    with pytest.raises(SspError, match=r"connection excitation\.track_height\[1\] -> bogie1\.track_height converts "
                                       r"\(factor 0\.001, offset 0\.0\)"):
        write_ssp(tmp_path / "again.ssp", details.system)
    assert not (tmp_path / "again.ssp").exists()


@pytest.mark.parametrize("attribute", [b'factor="1e400"', b'offset="1e400"'])
def test_a_unit_beyond_a_double_exits_2_naming_the_unit(archive, tmp_path, capsys, attribute) -> None:
    """A factor or offset that no double holds is refused as bad input (it was an OverflowError traceback)."""
    ssd = _ssd(archive).replace(b'<ssd:Connector name="track_height[2]" kind="output">\n            <ssc:Real unit="m"/>',
                                b'<ssd:Connector name="track_height[2]" kind="output">\n            '
                                b'<ssc:Real unit="huge"/>')
    ssd = ssd.replace(b"<ssd:Units>", b'<ssd:Units><ssc:Unit name="huge"><ssc:BaseUnit m="1" ' + attribute
                      + b'/></ssc:Unit>', 1)
    out = tmp_path / "out"
    assert main(["run", str(_with_ssd(archive, tmp_path / "huge.ssp", ssd)), "--stop", "0.01", "--quiet",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unit 'huge'" in err and "too large for a double" in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_connector_whose_unit_is_not_its_fmus_is_warned(archive, tmp_path) -> None:
    """The connector's unit is taken (the conversion test above relies on it), but where the FMU declares
    another unit for the variable the reader says so, as OMSimulator refuses such an archive."""
    ssp = _with_ssd(archive, tmp_path / "mm.ssp", _track_connectors_in(_ssd(archive), b"mm", b"mm/s"))
    details = read_ssp_details(ssp, fmu_dir=tmp_path / "x")
    said = [w for w in details.warnings if "declares unit 'mm'" in w]
    assert len(said) == 2 and all("but its FMU declares 'm'" in w for w in said), details.warnings
    assert any("excitation.track_height[1]" in w for w in said) and any("excitation.track_height[2]" in w for w in said)
    plain = read_ssp_details(archive, fmu_dir=tmp_path / "y")
    assert not [w for w in plain.warnings if "declares unit" in w]  # the exported archive agrees with its FMUs
