"""Bad input never ends in a traceback: exit 0, or exit 2 with one line naming the key.

A property-based test mutates the shipped scenarios (wrong types, missing and unknown keys,
signs, zero, NaN, inf, huge values, strings, lists and tables swapped, encodings) and runs
``railcosim validate FILE`` in this process (``railcosim.harness.cli.main``); explicit tests
cover every input of the reliability issue (sections C and D) through the same entry point,
with their messages.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from railcosim.harness.cli import main  # noqa: E402
from railcosim.harness.scenario import load_scenario, shipped_scenarios, summary_signals  # noqa: E402

SHIPPED = shipped_scenarios()


@pytest.fixture(scope="module")
def fmu_dir(fmus) -> str:
    return str(next(iter(fmus.values())).parent)


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``railcosim ARGV`` in this process: exit code, stdout, stderr."""
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, _without_build_progress(captured.err)


def _without_build_progress(err: str) -> str:
    """stderr without the lines that report FMUs being built (a mutated structure, e.g. more modes, builds
    its FMUs first): progress, not a message about the input, so it is left out of what these tests judge."""
    progress = re.compile(r"^railcosim: (building \d+ \w+ FMUs? into |  \S+\.fmu \(\d+/\d+\)$|built in )")
    return "".join(line for line in err.splitlines(keepends=True) if not progress.match(line))


def _one_error(code: int, err: str, *needles: str) -> str:
    """Assert exit 2 with a single ``railcosim: error:`` line holding every needle; return the line."""
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("railcosim: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------------------------------------- TOML writing

def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml_value(value: Any) -> str:
    """An inline TOML value (strings as JSON, whose escapes TOML basic strings share)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def _toml(data: dict[str, Any]) -> str:
    return "".join(f"{_toml_key(key)} = {_toml_value(value)}\n" for key, value in data.items())


# ---------------------------------------------------------------------------------------------- mutations

def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path into ``data`` (tables by key, lists by index), the root excluded."""
    paths = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        paths.append(prefix + (key,))
        paths += _paths(value, prefix + (key,))
    return paths


def _tables(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths of every table in ``data``, the root ``()`` included."""
    found = [prefix] if isinstance(data, dict) else []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        found += _tables(value, prefix + (key,))
    return found


def _get(data: Any, path: tuple) -> Any:
    for part in path:
        data = data[part]
    return data


#: Keys of the scenario format that a mutation may add where they are missing (known names in the wrong place too).
_KNOWN_KEYS = ["name", "periods", "duration", "preset", "model", "vehicle", "excitation", "master", "record", "body",
               "units", "unit_defaults", "kind", "elastic_modes", "mass", "x", "y", "harvesting_coefficient",
               "force_factor", "inductance", "capacitance", "track", "aero", "wavelength", "speed", "amplitude",
               "angular_frequency", "offsets", "algorithm", "extrapolation", "step", "step_control", "rtol", "atol",
               "options", "max_iterations", "order", "base", "on_nonconvergence", "reuse_jacobian", "jacobian", "signals",
               "colour"]

_weird_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-10, max_value=10),
    st.integers(min_value=-2**64, max_value=2**64),
    st.sampled_from([0, -1, 10**400, -10**400, 2**63, 2**63 - 1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e-3, math.nan, math.inf, -math.inf]),
    st.text(max_size=8),
    st.sampled_from(["auto", "none", "", "full", "paper", "jacobi", "../x", "/tmp/x", "body.q[1]", "1e-3"]),
    st.datetimes(min_value=datetime.datetime(1, 1, 1), max_value=datetime.datetime(9999, 1, 1)),
)
_weird_values = st.one_of(
    _weird_scalars,
    st.lists(_weird_scalars, max_size=3),
    st.dictionaries(st.sampled_from(_KNOWN_KEYS), _weird_scalars, max_size=2),
)


@st.composite
def _mutated(draw: st.DrawFn) -> tuple[str, bytes, tuple]:
    """A shipped scenario with one mutation: (scenario name, file bytes, the mutated key path or ``()``)."""
    name = draw(st.sampled_from(sorted(SHIPPED)))
    data = tomllib.loads(SHIPPED[name].read_text(encoding="utf-8"))
    kind = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "negate", "swap", "encoding"]))
    path: tuple = ()
    if kind in ("replace", "delete", "negate", "swap"):
        path = draw(st.sampled_from(_paths(data)))
        parent, last = _get(data, path[:-1]), path[-1]
        value = parent[last]
        if kind == "delete":
            del parent[last]
        elif kind == "negate" and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[last] = draw(st.sampled_from([-value, 0, value * 1e300, value * 10**30, math.nan, -math.inf]))
        elif kind == "swap":  # a string, a list or a table where something else is expected
            parent[last] = draw(st.sampled_from([str(value), [value], {"value": value}, [], {}, "x"]))
        else:
            parent[last] = draw(_weird_values)
    elif kind == "add":
        table = draw(st.sampled_from(_tables(data)))
        key = draw(st.sampled_from(_KNOWN_KEYS))
        _get(data, table)[key] = draw(_weird_values)
        path = table + (key,)
    text = _toml(data)
    if kind != "encoding":
        return name, text.encode("utf-8"), path
    encoding = draw(st.sampled_from(["utf-8-sig", "utf-16", "latin-1", "crlf", "nul", "truncated"]))
    text = text.replace('description = "', 'description = "Fahrzeug über Brücke ')  # non-ASCII in a string
    if encoding == "crlf":
        return name, text.replace("\n", "\r\n").encode("utf-8"), path
    if encoding == "nul":
        return name, text.encode("utf-8") + b"\x00", path
    if encoding == "truncated":
        raw = text.encode("utf-8")
        return name, raw[:draw(st.integers(min_value=0, max_value=len(raw)))], path
    return name, text.encode(encoding), path


#: What an error about the run's length names: every key changes it through the period or the settling time.
_RUN_LENGTH = ("periods", "duration", "master.step")


# 100 fresh examples in every run (no database): each CI run explores new mutations
@settings(max_examples=100, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(_mutated())
def test_mutated_shipped_scenarios_validate_or_fail_with_one_line_naming_the_key(fmu_dir, tmp_path_factory, capsys,
                                                                                 case) -> None:
    name, raw, path = case
    scenario = tmp_path_factory.getbasetemp() / "mutated" / f"{name}.toml"
    scenario.parent.mkdir(exist_ok=True)
    scenario.write_bytes(raw)
    code, out, err = _cli(capsys, "validate", str(scenario), "--fmu-dir", fmu_dir)
    assert "Traceback" not in err + out
    if code == 0:
        assert "valid" in out and not err
        return
    line = _one_error(code, err)
    keys = [str(part) for part in path if not isinstance(part, int)]
    names = keys + [".".join(keys)] + list(_RUN_LENGTH)
    # a file that is not UTF-8 TOML has no key to name: the message names the file
    if not any(key in line for key in names) and str(scenario) not in line and scenario.name not in line:
        # a change of one key may make another one wrong (a preset with four units and the offsets of two):
        # the message must still name a key of the file with its value
        assert re.search(r"[a-z_\]]+ = ", line) or "unknown key" in line, line


# ---------------------------------------------------------------------------------------------- section D

@pytest.mark.parametrize("setting, message", [
    ("excitation.track=none", "excitation.track = 'none': must be a table"),
    ("vehicle.body=beam", "vehicle.body = 'beam': must be a table"),
    ("vehicle.body=[1]", "vehicle.body = [1]: must be a table"),
    ("vehicle.unit_defaults=5e4", "vehicle.unit_defaults = 50000.0: must be a table"),
    ("vehicle.unit_defaults=[1, 2]", "vehicle.unit_defaults = [1, 2]: must be a table"),
    ("excitation.aero=strong", "excitation.aero = 'strong': must be a table"),
    ("excitation.aero=[1000.0]", "excitation.aero = [1000.0]: must be a table"),
    ("master.options={foo = 1}", "unknown option(s) ['foo']"),
    ("master.options.rtol=tight", "rtol = 'tight' must be a finite number > 0"),
    ("master.options=3", "master.options = 3: must be a table"),
    ("master.step=1" + "0" * 400, "master.step = 100000...000 (401 digits): too large"),
    ("master.rtol=inf", "master.rtol = inf: must be a finite number > 0"),
    ("master.step=0", "master.step = 0: must be a finite number > 0"),
    ("duration=0", "duration = 0: must be a number > 0"),
    ("periods=-3", "periods = -3: must be a number > 0 or 'auto'"),
    ("periods=0", "periods = 0: must be a number > 0 or 'auto'"),
    ("periods=soon", "periods = 'soon': must be a number > 0 or 'auto'"),
    ("description=[1]", "description = [1]: must be a string"),
    ("vehicle.unit_defaults.x=100", "vehicle.unit_defaults.x = 100: ignored, because every unit of the preset "
                                    "'paper' sets its own x (9.3, -9.3)"),
])
def test_bad_settings_exit_2_with_one_line_naming_the_key(capsys, fmu_dir, setting, message) -> None:
    code, _, err = _cli(capsys, "validate", "case1_track", "--set", setting, "--fmu-dir", fmu_dir)
    _one_error(code, err, message)


def test_periods_auto_on_an_undamped_vehicle_names_periods(capsys, tmp_path) -> None:
    path = tmp_path / "undamped.toml"
    path.write_text('periods = "auto"\n[vehicle]\nunit_defaults = { harvesting_coefficient = 0, primary_damping = 0, '
                    'secondary_damping = 0 }\n')
    code, _, err = _cli(capsys, "validate", str(path))
    line = _one_error(code, err, "periods = 'auto'", "does not decay")
    assert "duration" not in line.split(":")[1]  # not a derived duration = -2.07e16 the user never wrote


def test_step_and_stop_zero_and_a_step_longer_than_the_run_are_refused(capsys, tmp_path) -> None:
    for flag in ("--step", "--stop"):
        code, _, err = _cli(capsys, "run", "case1_track", flag, "0", "--out", str(tmp_path))
        _one_error(code, err, f"{flag} 0.0: must be a finite number > 0")
    code, _, err = _cli(capsys, "run", "case1_track", "--step", "1", "--stop", "0.5", "--out", str(tmp_path))
    _one_error(code, err, "master.step = 1.0: longer than the run (0.5 s")
    code, _, err = _cli(capsys, "validate", "case2_aero", "--set", "master.step=30", "--set", "periods=1")
    _one_error(code, err, "master.step = 30", "longer than the run (8 s, periods = 1")
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_a_folder_or_a_device_as_scenario_says_what_it_is(capsys, tmp_path) -> None:
    code, _, err = _cli(capsys, "validate", str(tmp_path))
    _one_error(code, err, f"scenario {str(tmp_path)!r} is a folder, not a scenario file")
    code, _, err = _cli(capsys, "validate", os.devnull)
    _one_error(code, err, "'/dev/null' is a character device, not a scenario file")
    code, _, err = _cli(capsys, "validate", str(tmp_path / "missing.toml"))
    _one_error(code, err, "not found")


def test_a_utf8_byte_order_mark_is_accepted_and_other_encodings_are_named(capsys, tmp_path, fmu_dir) -> None:
    text = 'name = "bom"\ndescription = "Brücke"\n'
    path = tmp_path / "bom.toml"
    path.write_bytes(text.encode("utf-8-sig"))
    code, out, err = _cli(capsys, "validate", str(path), "--fmu-dir", fmu_dir)
    assert code == 0 and out.startswith("bom: valid"), err
    assert load_scenario(path).description == "Brücke"
    path.write_bytes(text.encode("utf-16"))
    _one_error(*_cli(capsys, "validate", str(path))[::2], "UTF-16 text; TOML files are UTF-8")
    path.write_bytes(text.encode("latin-1"))
    _one_error(*_cli(capsys, "validate", str(path))[::2], "not UTF-8 text (line 2: byte 0xfc); TOML files are UTF-8")


def test_record_signals_are_checked_before_the_run(capsys, tmp_path, fmu_dir) -> None:
    needed = summary_signals(load_scenario(SHIPPED["case1_track"]).vehicle)
    assert len(needed) == 17 and "body.qdot[2]" in needed and "excitation.track_velocity[2]" in needed
    code, _, err = _cli(capsys, "run", "case1_track", "--set", 'record.signals=["body.q[1]"]', "--out", str(tmp_path),
                        "--fmu-dir", fmu_dir)
    _one_error(code, err, "record.signals: the summary needs body.q[2], body.qdot[1]")
    listed = json.dumps(needed + ["body.velocityy[1]"])
    code, _, err = _cli(capsys, "run", "case1_track", "--set", f"record.signals={listed}", "--out", str(tmp_path),
                        "--fmu-dir", fmu_dir)
    _one_error(code, err, "record.signals[17] = 'body.velocityy[1]': not an output of the system (did you mean "
                          "body.velocity[1]")
    code, _, err = _cli(capsys, "validate", "case1_track", "--set", "record.signals=[1]")
    _one_error(code, err, "record.signals[0] = 1: must be an output name 'instance.variable'")
    assert not any(tmp_path.iterdir())  # refused before the run: nothing written
    code, out, err = _cli(capsys, "validate", "case1_track", "--set", f"record.signals={json.dumps(needed)}",
                          "--fmu-dir", fmu_dir)
    assert code == 0, err


def test_sweep_flags_are_checked(capsys, tmp_path) -> None:
    vary = ("sweep", "case2_aero", "--out", str(tmp_path), "--vary")
    code, _, err = _cli(capsys, *vary, "master.step=0:1e5:100000000")
    _one_error(code, err, "--vary: 100000000 cases is more than the limit of 10000", "--max-cases N")
    code, _, err = _cli(capsys, *vary, "master.step=1e-3,2e-3", "--vary", "periods=1:2:10000")
    _one_error(code, err, "20000 cases (2 master.step x 10000 periods) is more than the limit of 10000")
    code, _, err = _cli(capsys, *vary, "master.step=1e-3,2e-3", "--vary", "periods=1:2:10000", "--max-cases", "1")
    _one_error(code, err, "is more than the limit of 1;")
    for count in ("-1", "0", "2.5", "nan", "many"):
        code, _, err = _cli(capsys, *vary, f"master.step=log:1:10:{count}")
        _one_error(code, err, f"--vary master.step: the count {count!r} must be a whole number >= 1")
    code, _, err = _cli(capsys, *vary, "master.step=log:0:10:3")
    _one_error(code, err, "log:0:10:3 needs start and stop > 0")
    code, _, err = _cli(capsys, *vary, "master.step=1e-3", "--vary", "master.step=2e-3")
    _one_error(code, err, "--vary master.step: given twice")
    for workers in ("-1", "0"):
        code, _, err = _cli(capsys, *vary, "master.step=1e-3", "--workers", workers)
        _one_error(code, err, f"--workers {workers}: must be >= 1")
    code, _, err = _cli(capsys, *vary, "master.step=1e-3", "--max-cases", "0")
    _one_error(code, err, "--max-cases 0: must be >= 1")
    for timeout in ("0", "-1", "nan", "inf"):
        code, _, err = _cli(capsys, *vary, "master.step=1e-3", "--scheduler", "tcp://127.0.0.1:1",
                            "--worker-timeout", timeout)
        _one_error(code, err, f"--worker-timeout {float(timeout)!r}: must be a finite number of seconds > 0")
    for address in ("nonsense", "tcp://host:port", ""):
        code, _, err = _cli(capsys, *vary, "master.step=1e-3", "--scheduler", address)
        _one_error(code, err, f"--scheduler {address!r} is not a scheduler address")
    assert not any(tmp_path.iterdir())


def test_fmu_dir_naming_a_file_exits_2(capsys, tmp_path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    code, _, err = _cli(capsys, "validate", "case1_track", "--fmu-dir", str(afile))
    _one_error(code, err, f"--fmu-dir {str(afile)!r} is a file, not a folder")
    code, _, err = _cli(capsys, "run", "case1_track", "--fmu-dir", str(afile / "sub"))
    _one_error(code, err, f"cannot be created: {str(afile)!r} is a file")


def test_ssp_runs_refuse_bad_numbers_and_settings_with_exit_2(capsys, tmp_path, fmu_dir) -> None:
    import zipfile

    code, _, err = _cli(capsys, "export", "--out", str(tmp_path / "export"), "--fmu-dir", fmu_dir)
    assert code == 0, err
    good, bad = tmp_path / "export" / "railcosim.ssp", tmp_path / "soon.ssp"
    with zipfile.ZipFile(good) as source, zipfile.ZipFile(bad, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "SystemStructure.ssd":
                data = re.sub(rb'stopTime="[^"]*"', b'stopTime="soon"', data)
            target.writestr(item, data)
    code, _, err = _cli(capsys, "run", str(bad), "--out", str(tmp_path / "runs"))
    _one_error(code, err, "ssd:DefaultExperiment stopTime = 'soon': must be a number")

    # --set on an SSP run: master settings only, each checked as a scenario's, before anything runs
    runs = tmp_path / "runs"
    for setting, needles in (("vehicle.unit_defaults.harvesting_coefficient=1e5",
                              ("--set vehicle.unit_defaults.harvesting_coefficient: a run of an .ssp file takes only "
                               "master settings", "master.step", "parameter bindings")),
                             ("excitation.track.wavelength=25", ("--set excitation.track.wavelength",)),
                             ("master.bogus=1", ("unknown key 'master.bogus'",)),
                             ("master.step=fast", ("master.step = 'fast'",)),
                             ("master.algorithm=euler", ("master.algorithm = 'euler'",)),
                             ("master.step=20", ("master.step = 20", "longer than the run"))):
        code, _, err = _cli(capsys, "run", str(good), "--set", setting, "--out", str(runs))
        _one_error(code, err, *needles)
    assert not runs.exists()
    # export's default system is not a scenario: --set needs one
    code, _, err = _cli(capsys, "export", "--out", str(tmp_path / "other"), "--set", "master.step=2e-3")
    _one_error(code, err, "--set 'master.step=2e-3': export takes --set only with a scenario")
    assert not (tmp_path / "other").exists()


# ---------------------------------------------------------------------------------------------- section C

@pytest.mark.parametrize("name", ["../../somewhere", "/tmp/railcosim-absolute", "..", ".hidden", "a/b", "", "a b",
                                  "x" * 129])
def test_a_scenario_name_is_a_label_not_a_path(capsys, tmp_path, name) -> None:
    out = tmp_path / "out"
    code, _, err = _cli(capsys, "run", "case1_track", "--set", f"name={json.dumps(name)}", "--stop", "0.01",
                        "--out", str(out))
    _one_error(code, err, f"name = {name!r}" if len(name) < 50 else "name = 'xxxx", "must be a label")
    assert not out.exists() and not (tmp_path / "somewhere").exists() and not Path("/tmp/railcosim-absolute").exists()


def test_scenario_names_that_are_labels_are_accepted() -> None:
    for name in ("case1_track", "run-2.v3", "A", "_x"):
        assert load_scenario(None, {"name": name}).name == name


def test_out_that_cannot_be_a_results_folder_exits_1_before_the_run(capsys, tmp_path, fmu_dir) -> None:
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    for out, reason in ((afile, "is a file, not a folder"), (afile / "sub", f"cannot be created: {str(afile)!r} "
                                                                           "is a file")):
        for command in (("run", "case1_track", "--stop", "0.01", "--fmu-dir", fmu_dir),
                        ("reference", "case1_track", "--model", "harmonic"),
                        ("sweep", "case2_aero", "--vary", "master.step=1e-3", "--fmu-dir", fmu_dir)):
            code, _, err = _cli(capsys, *command, "--out", str(out))
            assert code == 1 and "Traceback" not in err, err
            assert err.strip() == f"railcosim: error: --out {str(out)!r} {reason}"


def test_a_read_only_out_folder_is_refused(tmp_path, monkeypatch) -> None:
    from railcosim.harness import folders

    folder = tmp_path / "readonly"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):  # root: chmod does not stop it, so have the write probe fail as it would
            def refuse(*args: Any, **kwargs: Any) -> Any:
                raise PermissionError(13, "Permission denied")

            monkeypatch.setattr(folders.tempfile, "TemporaryFile", refuse)
        with pytest.raises(folders.OutputFolderError, match=r"--out '.*readonly' is not writable"):
            folders.output_folder(folder)
    finally:
        folder.chmod(0o755)
    monkeypatch.undo()
    assert folders.output_folder(folder / "new" / "deeper") == folder / "new" / "deeper"  # created, writable
    assert not list((folder / "new" / "deeper").iterdir())  # the write probe leaves nothing behind


def test_auto_periods_refuses_an_excitation_period_that_would_take_hours_to_examine() -> None:
    """Found by the mutation test: a 1 mm track wavelength (period 1.2e-5 s) with the paper's slowest decay needs
    about 1.6e7 periods; ``periods = "auto"`` refused it only after stepping the transient through them (hours).
    Now it is refused from the decay estimate, before the residue search."""
    from railcosim.harness.scenario import ScenarioError
    from railcosim.physics.run_length import MAX_AUTO_PERIODS

    with pytest.raises(ScenarioError, match=rf"periods = 'auto'.*more than the {MAX_AUTO_PERIODS} periods"):
        load_scenario(SHIPPED["case1_track"], {"excitation": {"track": {"wavelength": 1e-3}}})
    # the shipped scenarios are far inside the limit (at most 33 periods)
    assert all(load_scenario(path).stop > 0 for path in SHIPPED.values())


@pytest.mark.parametrize("periods", ["auto", 3])
def test_a_zero_excitation_period_is_bad_input(periods) -> None:
    """Found by the mutation test in CI: a track wavelength of 5e-324 m makes the frequency 2 pi V / lambda
    infinite and the period 0 s; ``periods = "auto"`` divided by it (a ZeroDivisionError traceback)."""
    from railcosim.harness.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=rf"periods = '?{periods}'?: the excitation's period is 0.0 s.*"
                                            r"excitation.track.wavelength"):
        load_scenario(SHIPPED["beam_elastic"], {"periods": periods, "excitation": {"track": {"wavelength": 5e-324}}})


@pytest.mark.parametrize("stem", ["bad\nname", "ünï", "x" * 250, "..."])
def test_a_file_name_that_is_no_label_is_refused_as_a_name_would_be(capsys, tmp_path, stem) -> None:
    """The stem of a scenario file without ``name`` names the results folder: the label rule applies to it."""
    path = tmp_path / f"{stem}.toml"
    path.write_text("")
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("railcosim: error: name (from the file name") and "Traceback" not in err, err
    path.write_text('name = "fine"\n')  # a name of its own is fine, whatever the file is called
    assert load_scenario(path).name == "fine"


def test_a_scenario_nested_too_deeply_exits_2_naming_the_file(capsys, tmp_path) -> None:
    """tomllib parses nesting recursively: 5000 nested arrays exceed Python's recursion limit (was exit 1)."""
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "deep.toml" in err and "nested too deeply" in err and "recursion" not in err, err


@pytest.mark.parametrize("source", ["x" * 260, "x" * 260 + ".toml", "/tmp/" + "y" * 300])
def test_a_scenario_path_too_long_for_the_file_system_exits_2(capsys, source) -> None:
    """A name longer than the file system's limit is bad input like a missing file (was exit 1, Errno 36)."""
    assert main(["validate", source]) == 2
    err = capsys.readouterr().err
    assert err.startswith("railcosim: error: scenario file") and "cannot be read" in err and "Errno" not in err, err
