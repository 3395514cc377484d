"""Step control of the summary's period means (mean powers) against the mean's magnitude, not the peak; and the
run saying when a summary value is not controlled. Truths: closed-form means of sinusoids, the harmonic solution
(Eq. 3-4 .. 3-7) of the paper's Case II at Ce = 0."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from railcosim import cosim, physics
from railcosim.cosim.summaryscales import MIN_CANCELLATION, MeanScales
from railcosim.harness.cli import main
from railcosim.harness.runner import run_scenario, scenario_step_control, scenario_system
from railcosim.harness.scenario import SCENARIO_DIR, ScenarioError, load_scenario
from railcosim.harness.summary_control import SummaryControlWarning


class _Coupling:
    """What MeanScales reads of a coupling: outputs a.p, a.q (slave 0, not coupled), b.r (slave 1, coupled)."""

    output_names = ("a.p", "a.q", "b.r")
    source_index = np.array([2])
    output_offsets = np.array([0, 2, 3])

    def __init__(self) -> None:
        self.Y = np.zeros(3)
        self.pulls = 0
        self.slaves = [self, self]

    def pull_outputs(self) -> None:
        self.pulls += 1


def test_a_mean_is_measured_against_its_own_magnitude_and_a_zero_mean_is_reported_not_controlled() -> None:
    """P = a.p + a.q = 1 + 721 cos(2 t) has mean 1 and peak 722 over a period pi; b.r = 5 sin t has mean 0."""
    coupling = _Coupling()
    scales = MeanScales(coupling, {"P": ["a.p", "a.q"], "R": ["b.r"]}, window=math.pi, floor=1e-4)
    assert scales.values().tolist() == [0.0, 0.0] and coupling.pulls == 1  # a is not coupled: read first
    for t in np.linspace(0.0, 3 * math.pi, 3001):
        coupling.Y[:] = [1.0, 721.0 * math.cos(2 * t), 5.0 * math.sin(t)]
        scales.accept(float(t), scales.values())
    # the running mean over exactly [t - pi, t] (trapezoidal, 1000 points a period): 1 and, for sin over half its
    # period [2 pi, 3 pi], 10 / pi
    assert scales.means() == pytest.approx([1.0, 10 / math.pi], rel=1e-5)
    assert scales.peaks() == pytest.approx([722.0, 5.0], rel=1e-6)
    scale = scales.scales(np.zeros(2))
    assert scale[0] == pytest.approx(1.0, rel=1e-5)  # the mean, not the peak 722: 1/722 of the old scale
    # an error of 1e-3 on P is rtol 1e-3 of its mean (cancellation 1: no estimates accepted with an error yet)
    assert scales.norm(np.array([1.001, 0.0]), np.array([1.0, 0.0]), 5e-4, 5e-4) == pytest.approx(1.0, rel=1e-4)
    report = scales.report()
    assert report["P"]["controlled"] and report["R"]["controlled"]  # R's mean over half its period is 3.18 / 5


def test_a_quantity_with_zero_mean_is_not_controlled_and_one_exactly_zero_is() -> None:
    coupling = _Coupling()
    scales = MeanScales(coupling, {"zero_mean": ["b.r"], "zero": ["a.p"]}, window=2 * math.pi, floor=1e-4)
    for t in np.linspace(0.0, 4 * math.pi, 2001):
        coupling.Y[:] = [0.0, 0.0, 5.0 * math.sin(t)]
        scales.accept(float(t), scales.values())
    report = scales.report()
    assert abs(report["zero_mean"]["mean"]) < 1e-9 and report["zero_mean"]["peak"] == pytest.approx(5.0)
    assert not report["zero_mean"]["controlled"] and "below mean_floor = 0.0001" in report["zero_mean"]["reason"]
    assert report["zero"] == {"controlled": True, "mean": 0.0, "peak": 0.0}  # exact: its error is zero
    # its scale is the floor, 1e-4 x the peak: the mean is held only to tol x 5e-4
    assert scales.scales(np.zeros(2))[0] == pytest.approx(5e-4, rel=1e-6)


def test_the_cancellation_factor_credits_signed_errors_that_cancel_over_the_window() -> None:
    """Estimates e = 0.01 + cos(t): their signed mean over a whole period is 0.01 of their largest, 1.01."""
    coupling = _Coupling()
    scales = MeanScales(coupling, {"P": ["b.r"]}, window=2 * math.pi)
    for t in np.linspace(0.0, 4 * math.pi, 1001):
        coupling.Y[2] = 1.0 + math.cos(t)
        scales.norm(np.array([0.01 + math.cos(t)]), np.zeros(1), 1e-3, 1e-3)
        scales.accept(float(t), scales.values())
    assert scales.cancellation()[0] == pytest.approx(0.01 / 1.01, rel=2e-2)
    # an error that does not cancel is credited nothing; the factor never falls below MIN_CANCELLATION
    steady = MeanScales(coupling, {"P": ["b.r"]}, window=1.0)
    for t in np.linspace(0.0, 2.0, 201):
        steady.norm(np.array([0.5]), np.zeros(1), 1e-3, 1e-3)
        steady.accept(float(t), steady.values())
    assert steady.cancellation()[0] == pytest.approx(1.0)
    assert MIN_CANCELLATION == 1e-2


def test_summary_means_are_checked() -> None:
    for bad, message in (({"P": "a.p"}, "must be a non-empty list"), ({"P": []}, "must be a non-empty list"),
                         ([("P", ["a.p"])], "must map quantity names"), ({"": ["a.p"]}, "non-empty string")):
        with pytest.raises(ValueError, match=message):
            cosim.RichardsonControl(summary_means=bad)
    for key, value in (("summary_window", 0.0), ("mean_floor", 1.0), ("mean_floor", True)):
        with pytest.raises(ValueError, match=f"{key} = "):
            cosim.RichardsonControl(**{key: value})
    with pytest.raises(ValueError, match=r"summary_means\['P'\]\[1\] = 'a.x': not an output of the system"):
        MeanScales(_Coupling(), {"P": ["a.p", "a.x"]})
    with pytest.raises(ScenarioError, match=r"master.mean_floor = 2: must be a number in \(0, 1\)"):
        load_scenario(None, {"master": {"step_control": "richardson", "mean_floor": 2}})
    with pytest.raises(ScenarioError, match="master.mean_floor = 0.1: only with master.step_control = 'richardson'"):
        load_scenario(None, {"master": {"mean_floor": 0.1}})


def test_the_harness_controls_the_summary_means_by_default(fmus) -> None:
    """The default scenarios keep their run ids; a Richardson run of a vehicle gets the mean powers to control."""
    fmu_dir = next(iter(fmus.values())).parent
    scenario = load_scenario(SCENARIO_DIR / "case2_aero.toml", {"master": {"step_control": "richardson"}})
    control = scenario_step_control(scenario, scenario_system(scenario, fmu_dir))
    assert control.summary_means == {"P_in": ("body.aero_power", "bogie1.track_power", "bogie2.track_power"),
                                     "P_load": ("circuit1.load_power", "circuit2.load_power"),
                                     "P_coil": ("circuit1.coil_power", "circuit2.coil_power")}
    assert control.summary_window == pytest.approx(8.0) and control.mean_floor == 1e-4
    assert "mean_floor" not in scenario.data["master"]
    assert control.settings()["summary_means"]["P_in"][0] == "body.aero_power"  # in metadata.json


@pytest.mark.filterwarnings("ignore:.*the start transient")  # two periods from rest, deliberately
def test_the_run_says_when_a_summary_value_is_not_controlled(fmus, tmp_path, capsys) -> None:
    """``P_load = R I^2`` of a sinusoidal current has a mean of half its peak (two thirds here, with the start
    transient in the period), ``P_in`` 0.79 of its peak (measured): with ``mean_floor = 0.73`` neither ``P_load`` nor
    ``P_coil`` can be held against its mean, and the summary, stderr and metadata.json say so; energy control bounds
    no summary value and says that."""
    fmu_dir = next(iter(fmus.values())).parent
    args = ["run", "table2_lambda25", "--set", "periods=2", "--set", "master.step_control=richardson",
            "--set", "master.rtol=1e-2", "--set", "master.atol=1e-2", "--set", "master.mean_floor=0.73",
            "--slaves", "inprocess", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path), "--quiet"]
    with pytest.warns(SummaryControlWarning, match="did not hold these summary values to rtol/atol: P_load"):
        assert main(args) == 0  # the CLI prints the warning on stderr as "railcosim: warning: ..."
    out = capsys.readouterr().out
    assert "controlled     P_in, U1_amplitude" in out
    assert "not controlled P_load: its mean" in out and "not controlled P_coil: its mean" in out
    metadata = json.loads(next(tmp_path.glob("table2_lambda25/*/metadata.json")).read_text())
    control = metadata["summary_control"]
    assert control["P_in"]["controlled"] and not control["P_load"]["controlled"]
    ratio = control["P_load"]["mean"] / control["P_load"]["peak"]
    assert 0.5 < ratio < 0.73  # sin^2: one half, and the start transient's share
    summary = json.loads(next(tmp_path.glob("table2_lambda25/*/summary.json")).read_text())
    assert summary["summary_control"] == control
    scenario = load_scenario(SCENARIO_DIR / "table2_lambda25.toml", {"periods": 2, "master": {"step_control": "energy",
                                                                                               "rtol": 1e-2}})
    with pytest.warns(SummaryControlWarning, match="energy step control bounds the energy residual"):
        _, summary = run_scenario(scenario, out_root=None, fmu_dir=fmu_dir, slaves="inprocess")
    assert not any(entry["controlled"] for entry in summary["summary_control"].values())


# ---------------------------------------------------------------------------------------- the figure
@pytest.mark.long
@pytest.mark.parametrize("rtol", [1e-4, 1e-5])
def test_case2_at_ce_0_holds_the_mean_input_power_within_ten_times_rtol(fmus, tmp_path, rtol) -> None:
    """Case II at Ce = 0 from rest for its automatic 264 s: the mean input power (1/721 of the peak of P_in(t))
    against the harmonic solution. Before the summary control the error was 6.07e-4 at every rtol from 1e-3 to
    1e-5 (the controller sat at its largest step); measured now: see docs/benchmarks.md."""
    fmu_dir = next(iter(fmus.values())).parent
    scenario = load_scenario(SCENARIO_DIR / "case2_aero.toml",
                             {"vehicle": {"unit_defaults": {"harvesting_coefficient": 0.0}},
                              "master": {"step_control": "richardson", "rtol": rtol, "atol": rtol}})
    _, summary = run_scenario(scenario, out_root=tmp_path, fmu_dir=fmu_dir, slaves="inprocess")
    exact = physics.solve_harmonic(scenario.vehicle, scenario.excitation, scenario.model).period_summary()
    assert abs(summary["P_in_mean"] / exact.means["P_in"] - 1.0) <= 10 * rtol
    assert abs(summary["U1_amplitude"] / exact.unit_amplitudes[0] - 1.0) <= 10 * rtol
    assert summary["summary_control"]["P_in"]["controlled"]
