"""``railcosim study energy`` and the warning before a run where the energy correction can be worse.

Truths: the harmonic solution (``physics.solve_harmonic``) the study's errors are measured against;
the cases measured worse with the correction (docs/studies.md: table2_lambda25, Gauss-Seidel
p = 1, 5 ms; case2_aero, p = 2, 3, 4 and 5 ms) and those measured never worse (every case at 1 and
2 ms); the files on disk and the process's own output.
"""

from __future__ import annotations

import csv
import json
import warnings

import pytest

from railcosim import physics
from railcosim.harness import study_energy
from railcosim.harness.correction_warning import CorrectionWarning, correction_warning, fastest_angular_frequency
from railcosim.harness.scenario import load_scenario, shipped_scenarios

#: (scenario, extrapolation, step): measured worse with the correction (P_load; study energy and its 3, 4 ms runs).
MEASURED_WORSE = [("table2_lambda25", 1, 5e-3), ("case2_aero", 2, 3e-3), ("case2_aero", 2, 4e-3),
                  ("case2_aero", 2, 5e-3)]


def _scenario(name: str, extrapolation: int, step: float, correction: bool = True, **vehicle):
    overrides = {"master": {"extrapolation": extrapolation, "step": step, "energy_correction": correction},
                 "periods": "auto"}
    if vehicle:
        overrides["vehicle"] = {"unit_defaults": vehicle}
    return load_scenario(shipped_scenarios()[name], overrides)


def test_the_fastest_oscillation_is_the_bogie_mode() -> None:
    """``omega_max`` is the largest |Im| of the monolithic model's poles: the bogie mode (44.8 rad/s at
    Ce = 5e4, the frequency the exact stability map's eigenvalues show), or the excitation where faster."""
    assert fastest_angular_frequency(_scenario("case1_track", 2, 2e-3)) == pytest.approx(44.8, abs=0.05)
    fast_track = load_scenario({"excitation": {"track": {"wavelength": 5.0}}})  # 2 pi 83.3 / 5 = 104.7 rad/s
    assert fastest_angular_frequency(fast_track) == pytest.approx(2 * 3.141592653589793 * 83.33333333333333 / 5.0)


@pytest.mark.parametrize("case", MEASURED_WORSE, ids=lambda c: f"{c[0]}-p{c[1]}-{c[2] * 1e3:g}ms")
def test_a_run_is_warned_where_the_correction_was_measured_worse(case) -> None:
    """Every case measured worse with the correction is warned before its run, with the reason."""
    text = correction_warning(_scenario(*case))
    assert text is not None and "can make this run's results worse" in text
    assert "integral over a step" in text and "opposite signs" in text and "rad/s" in text


@pytest.mark.parametrize("name", study_energy.SCENARIOS)
def test_no_warning_where_it_was_measured_never_worse_or_without_the_correction(name) -> None:
    """At 1 and 2 ms (never worse on every case of the study) nothing is said, nor without the correction
    at any step, nor under step control (its steps are not known before the run)."""
    for order in (1, 2):
        for step in (1e-3, 2e-3):
            assert correction_warning(_scenario(name, order, step)) is None, (name, order, step)
        assert correction_warning(_scenario(name, order, 5e-3, correction=False)) is None
    controlled = load_scenario(shipped_scenarios()[name], {"master": {"energy_correction": True, "step": 5e-3,
                                                                      "step_control": "richardson"}})
    assert correction_warning(controlled) is None


def test_a_stiffer_harvester_moves_the_limit() -> None:
    """The criterion is the step against the fastest oscillation, not a fixed step: at Ce = 2e5 the fastest
    oscillation is 108 rad/s, so 2 ms (0.216 rad) is warned."""
    scenario = _scenario("case1_track", 2, 2e-3, harvesting_coefficient=2e5)
    assert fastest_angular_frequency(scenario) == pytest.approx(108.0, abs=0.5)
    assert correction_warning(scenario) is not None


@pytest.mark.filterwarnings("ignore::railcosim.harness.runner.TransientWarning")  # 0.05 s runs: not a steady state
def test_study_energy_quiet_writes_its_files_and_the_worse_case_is_warned(fmus_dir, tmp_path, monkeypatch,
                                                                           capsys) -> None:
    """``railcosim study energy --out DIR --quiet`` on the cheapest worse case (table2_lambda25, p = 1,
    5 ms): prints nothing, writes the JSON, the CSV and the plot; the case is worse against the harmonic
    solution (P_load x1.011, measured) and warned, so the study ends 0; a run of it warns, naming the reason."""
    from railcosim.harness import cli
    from railcosim.harness.runner import run_scenario

    monkeypatch.setattr(study_energy, "CASES", (("table2_lambda25", 1, 5e-3),))
    out = tmp_path / "study"
    assert cli.main(["study", "energy", "--out", str(out), "--quiet", "--fmu-dir", str(fmus_dir)]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
    rows = json.loads((out / "energy_correction.json").read_text(encoding="utf-8"))
    assert len(rows) == 1
    row = rows[0]
    assert row["worse"] is True and row["warned"] is True and "opposite signs" in row["warning"]
    assert row["P_load_ratio"] == pytest.approx(1.0115, abs=2e-3)  # worse, as measured
    assert row["U1_ratio"] < 0.3  # while the amplitude at X_1 is 3.8 x better
    # the explanation: each unit's error falls, their signed sum does not (the plain units' errors cancel)
    plain, corrected = row["P_load_units_plain"], row["P_load_units_corrected"]
    assert plain[0] > 0 > plain[1] and all(abs(c) < abs(p) for p, c in zip(plain, corrected, strict=True))
    scenario = _scenario("table2_lambda25", 1, 5e-3)
    exact = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model).period_summary()
    weights = exact.unit_means["P_load"] / exact.means["P_load"]
    assert sum(w * e for w, e in zip(weights, plain, strict=True)) == pytest.approx(row["P_load_signed_plain"],
                                                                                   rel=1e-6)
    with open(out / "energy_correction.csv", newline="", encoding="utf-8") as stream:
        table = list(csv.DictReader(stream))
    assert len(table) == 1 and tuple(table[0]) == study_energy.COLUMNS and table[0]["worse"] == "True"
    assert (out / "energy_correction.png").stat().st_size > 10_000
    short = load_scenario(shipped_scenarios()["table2_lambda25"], {
        "master": {"extrapolation": 1, "step": 5e-3, "energy_correction": True}, "duration": 0.05})
    with pytest.warns(CorrectionWarning, match="table2_lambda25: the energy correction can make"):
        run_scenario(short, out_root=None, fmu_dir=fmus_dir, slaves="inprocess")
    without = load_scenario(shipped_scenarios()["table2_lambda25"], {"master": {"extrapolation": 1, "step": 5e-3},
                                                                     "duration": 0.05})
    with warnings.catch_warnings():
        warnings.simplefilter("error", CorrectionWarning)
        run_scenario(without, out_root=None, fmu_dir=fmus_dir, slaves="inprocess")


def test_an_unwarned_worse_case_fails_the_study(tmp_path, monkeypatch, capsys) -> None:
    """The study's exit code holds the promise: a case worse with the correction and not warned makes it 1
    (its line says so); worse but warned, or below FLOOR, 0. The runs are replaced by their errors."""
    errors = {False: {"P_load": 1e-3, "U1": 1e-3}, True: {"P_load": 2e-3, "U1": 5e-4}}

    def fake(name, p, step, correction, fmu_dir):
        chosen = dict(errors[bool(correction)])
        return {**chosen, "P_load_signed": chosen["P_load"], "U1_signed": chosen["U1"], "P_load_units": [0.0, 0.0],
                "residual_abs": 1.0, "wall": 0.0}

    monkeypatch.setattr(study_energy, "_errors", fake)
    monkeypatch.setattr(study_energy, "CASES", (("table2_lambda25", 1, 2e-3),))  # never warned
    assert study_energy.main(["--out", str(tmp_path)]) == 1
    assert "WORSE, no warning" in capsys.readouterr().out
    monkeypatch.setattr(study_energy, "CASES", (("table2_lambda25", 1, 5e-3),))  # warned
    assert study_energy.main(["--out", str(tmp_path), "--quiet"]) == 0
    errors[True]["P_load"], errors[False]["P_load"] = 5e-12, 1e-12  # both at the accuracy of the comparison
    monkeypatch.setattr(study_energy, "CASES", (("table2_lambda25", 1, 2e-3),))
    assert study_energy.main(["--out", str(tmp_path), "--quiet"]) == 0


@pytest.mark.long
def test_the_whole_study_is_never_worse_unwarned(fmus_dir, tmp_path) -> None:
    """Every case of ``railcosim study energy`` (3 scenarios x p = 1, 2 x 1, 2, 5 ms; p = 0 refused) is
    never worse with the correction, or its run is warned (about 7 minutes)."""
    rows = study_energy.energy_rows(study_energy.CASES, fmu_dir=fmus_dir)
    unwarned = [(r["scenario"], r["extrapolation"], r["step"]) for r in rows if r["worse"] and not r["warned"]]
    assert not unwarned
    assert {(r["scenario"], r["extrapolation"], r["step"]) for r in rows if r["worse"]} >= {
        ("table2_lambda25", 1, 5e-3), ("case2_aero", 2, 5e-3)}
