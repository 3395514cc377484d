"""The harness through the real console script: run, reference, validate, info, scenarios, errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from railcosim import physics
from railcosim.harness.overrides import merge, nested, toml_value
from railcosim.harness.plotstyle import save_figure
from railcosim.harness.scenario import ScenarioError, load_scenario, parse_overrides, shipped_scenarios

SCRIPT = shutil.which("railcosim", path=str(Path(sys.executable).parent))


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([SCRIPT, *args], capture_output=True, text=True, timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return str(next(iter(fmus.values())).parent)


def test_shipped_scenarios_load_and_cover_the_issue() -> None:
    shipped = shipped_scenarios()
    assert {"case1_track", "case2_aero", "four_unit_rigid", "beam_elastic", "table2_lambda25"} <= set(shipped)
    four = load_scenario(shipped["four_unit_rigid"])
    assert four.vehicle.n_units == 4 and four.vehicle.modal.mode_names == ("heave", "pitch", "roll")
    beam = load_scenario(shipped["beam_elastic"])
    assert beam.vehicle.n_modes == 6  # heave, pitch and four elastic modes
    assert load_scenario(shipped["case2_aero"]).case == "aero"


def test_empty_scenario_is_the_paper_default_and_run_ids_are_stable(tmp_path) -> None:
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    scenario = load_scenario(empty)
    assert scenario.case == "track" and scenario.model == "full"
    assert scenario.vehicle == physics.paper_example()
    assert load_scenario(empty).run_id == scenario.run_id
    assert load_scenario(empty, parse_overrides(["master.step=1e-3"])).run_id != scenario.run_id


@pytest.mark.parametrize("content, message", [
    ("colour = 1", "unknown key 'colour'"),
    ("model = 'fancy'", "model = 'fancy'"),
    ("[master]\nalgorithm = 'magic'", "master.algorithm = 'magic'"),
    ("[master]\nstep = -1.0", "master.step = -1.0"),
    ("[master]\nstep = 'fast'", "master.step = 'fast': must be"),
    ("[master]\nwibble = 1", "master.wibble"),
    ("[vehicle]\nunit_defaults = { inductance = -1.0 }", r"inductance = -1.0: must be >= 0"),
    ("[vehicle]\nunits = [{ x = 40.0 }]", "unit lies outside the body"),
    ("[excitation]\ntrack = { wavelength = 0.0 }", "wavelength = 0.0"),
    ("[excitation]\ntrack = { kind = 'file', path = '/no/such.csv' }", "cannot be read"),
    ("duration = 0", "duration = 0"),
    ("model = [", "not valid TOML"),
])
def test_broken_scenarios_give_one_clear_message_and_exit_2(tmp_path, content, message) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(content)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
    result = _run("validate", str(path))
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("railcosim: error:") and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unknown_keys_name_the_key_and_list_the_allowed_ones(tmp_path) -> None:
    for content, key, allowed in (("colour = 1", "'colour'", "allowed top-level keys: description, duration, "
                                                               "excitation, fmu_kind, master, model, name, "
                                                               "periods, preset, record, vehicle"),
                                  ("[master]\nwibble = 1", "'master.wibble'", "allowed master keys: algorithm, "
                                                                              "atol, energy_correction, "
                                                                              "error_signals, extrapolation, "
                                                                              "mean_floor, options, rtol, step, "
                                                                              "step_control"),
                                  ("[record]\nsignal = []", "'record.signal' (did you mean 'record.signals'?)",
                                   "allowed record keys: interval, points, signals")):
        path = tmp_path / "unknown.toml"
        path.write_text(content)
        with pytest.raises(ScenarioError) as caught:
            load_scenario(path)
        assert str(caught.value) == f"unknown key {key}; {allowed}"


def test_nested_and_merge_lay_dotted_overrides_over_a_scenario() -> None:
    assert nested("a.b.c", 1) == {"a": {"b": {"c": 1}}}
    assert nested("periods", [1, 2]) == {"periods": [1, 2]}
    base = {"master": {"algorithm": "jacobi", "step": 2e-3}, "model": "full", "record": {"signals": ["a"]}}
    merged = merge(base, nested("master.step", 1e-3))
    assert merged == {"master": {"algorithm": "jacobi", "step": 1e-3}, "model": "full", "record": {"signals": ["a"]}}
    assert merge(base, {"model": {"kind": "x"}, "master": 3})["master"] == 3  # not a table over a table: replaced
    merged["record"]["signals"].append("b")  # a copy: the base is left as it was
    assert base == {"master": {"algorithm": "jacobi", "step": 2e-3}, "model": "full", "record": {"signals": ["a"]}}
    assert (toml_value(" 1e-3 "), toml_value('"jacobi"'), toml_value("jacobi"), toml_value("[1, 2]")) == \
        (1e-3, "jacobi", "jacobi", [1, 2])
    assert parse_overrides(["master.step=1e-3", "master.algorithm=newton", "periods=2"]) == \
        {"master": {"step": 1e-3, "algorithm": "newton"}, "periods": 2}
    with pytest.raises(ScenarioError, match="'periods' is not a table"):
        parse_overrides(["periods=2", "periods.x=1"])


def test_save_figure_writes_a_png_into_a_new_folder_and_closes_the_figure(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots()
    axis.plot([0, 1], [1, 0])
    path = save_figure(figure, tmp_path / "plots" / "line.png")
    assert path == tmp_path / "plots" / "line.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 1000
    assert not plt.fignum_exists(figure.number)


def test_missing_scenario_file_exits_2() -> None:
    result = _run("run", "/no/such/scenario.toml")
    assert result.returncode == 2 and "not found" in result.stderr


def test_run_json_summary_matches_the_harmonic_reference(fmu_dir, tmp_path) -> None:
    result = _run("run", "case2_aero", "--json", "--set", "periods=2", "--set", "master.step=4e-3",
                  "--out", str(tmp_path), "--fmu-dir", fmu_dir)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    for key in ("case", "model", "Ce", "U1_amplitude", "P_in_mean", "P_load_mean", "P_coil_mean", "counters"):
        assert key in summary
    assert summary["case"] == "aero" and summary["Ce"] == 5e4 and summary["counters"]["steps"] == 4000
    reference = _run("reference", "case2_aero", "--model", "harmonic", "--json", "--out", str(tmp_path))
    harmonic = json.loads(reference.stdout)
    # Ce = 5e4 decays fast: after one period the co-simulation is on the steady state
    assert summary["U1_amplitude"] == pytest.approx(harmonic["U1_amplitude"], rel=1e-7)
    assert summary["P_load_mean"] == pytest.approx(harmonic["P_load_mean"], rel=1e-6)
    run_dir = Path(summary["out_dir"])
    assert run_dir == tmp_path / "case2_aero" / summary["run_id"] and (run_dir / "signals.csv").is_file()
    assert json.loads((run_dir / "metadata.json").read_text())["status"] == "completed"


def test_run_options_and_reference_models(fmu_dir, tmp_path) -> None:
    result = _run("run", "table2_lambda25", "--algorithm", "newton", "--step", "2e-3", "--stop", "0.1", "--json",
                  "--quiet", "--out", str(tmp_path), "--fmu-dir", fmu_dir)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["algorithm"] == "newton" and summary["step"] == 2e-3 and summary["counters"]["steps"] == 50
    for model in ("full", "reduced"):
        reference = _run("reference", "case2_aero", "--model", model, "--json", "--set", "periods=2",
                         "--set", "master.step=4e-3", "--out", str(tmp_path))
        assert reference.returncode == 0, reference.stderr
        assert json.loads(reference.stdout)["source"] == f"reference-{model}"


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_every_shipped_scenario_validates_and_runs(fmu_dir, tmp_path, name) -> None:
    scenario = load_scenario(shipped_scenarios()[name])
    out = Path(fmu_dir)  # the session's FMUs; other structures (4 units, 6 modes) are built next to them once
    validate = _run("validate", name, "--fmu-dir", out.as_posix())
    assert validate.returncode == 0 and "valid" in validate.stdout, validate.stderr
    steps, extra = 20, []
    if name == "random_track":  # its summary reads one whole period: one component (1-120 m), 36 steps of 0.5 ms
        extra = ["--set", "excitation.track.components=1"]
        scenario = load_scenario(shipped_scenarios()[name], {"excitation": {"track": {"components": 1}}})
        steps = round(scenario.period / scenario.step)
        assert steps == 36
    result = _run("run", name, "--stop", repr(steps * scenario.step), *extra, "--json", "--out", str(tmp_path),
                  "--fmu-dir", out.as_posix())
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["counters"]["steps"] == steps


def test_info_describes_an_fmu(fmus) -> None:
    result = _run("info", str(fmus["HarvesterCircuit"]), "--json")
    data = json.loads(result.stdout)
    assert data["model"] == "HarvesterCircuit" and data["problems"] == []
    assert {"name": "inductance", "unit": "H"}.items() <= next(v for v in data["variables"]
                                                                 if v["name"] == "inductance").items()
    text = _run("info", str(fmus["Bogie"])).stdout
    assert "validation: clean" in text and "body_force [N]" in text
    assert _run("info", "/no/such.fmu").returncode == 2


def test_help_teaches() -> None:
    text = _run("--help").stdout
    assert "examples:" in text and "shipped scenarios" in text
    run_help = _run("run", "--help").stdout
    assert "--set KEY=VALUE" in run_help
    words = " ".join(run_help.split())  # argparse wraps the lines
    assert "SCENARIO may also be an .ssp file (SSP 1.0 or 2.0" in words and "or an .ssp file" in words


def test_export_env_and_running_an_ssp(fmu_dir, tmp_path) -> None:
    export = _run("export", "--out", str(tmp_path / "export"), "--fmu-dir", fmu_dir)
    assert export.returncode == 0, export.stderr
    ssp = tmp_path / "export" / "railcosim.ssp"
    assert ssp.is_file() and all((tmp_path / "export" / f"{k}.fmu").is_file()
                                 for k in ("VehicleBody", "Bogie", "HarvesterCircuit", "Excitation"))
    run = _run("run", str(ssp), "--stop", "0.05", "--json", "--quiet", "--out", str(tmp_path / "runs"))
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["counters"]["steps"] == 50 and summary["end_time"] == pytest.approx(0.05)
    env = _run("env", "--json")
    variables = json.loads(env.stdout)
    assert Path(variables["LD_PRELOAD"]).is_file() and "site-packages" in variables["PYTHONPATH"]
    assert "export LD_PRELOAD=" in _run("env").stdout
    scenario = _run("export", "case2_aero", "--out", str(tmp_path / "aero"), "--fmu-dir", fmu_dir)
    assert scenario.returncode == 0, scenario.stderr


def test_a_folder_named_like_a_shipped_scenario_does_not_hide_it(tmp_path, monkeypatch, capsys, fmu_dir) -> None:
    from railcosim.harness.cli import main

    (tmp_path / "case2_aero").mkdir()  # e.g. a results folder in the working directory
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "case2_aero", "--fmu-dir", fmu_dir]) == 0
    assert capsys.readouterr().out.startswith("case2_aero: valid")
    assert main(["validate", "./case2_aero"]) == 2  # a path to the folder is a path: it says what it is
    assert "is a folder, not a scenario file" in capsys.readouterr().err


def test_overrides_that_are_not_tables_or_numbers_name_the_key(capsys, fmu_dir) -> None:
    from railcosim.harness.cli import main

    for setting, message in (("excitation.track=none", "excitation.track = 'none': must be a table"),
                             ("master.step=1" + "0" * 30, "master.step = 1" + "0" * 30 + ": too large"),
                             ("master.options={order = [9]}", "master.options.order = [9]: must list every FMU "
                                                              "instance once, in stepping order (excitation, body")):
        code = main(["validate", "case1_track", "--set", setting, "--fmu-dir", fmu_dir])
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, err
        assert code == 2 and message in err, err
