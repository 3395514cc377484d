"""The pre-run warning for iterative coupling that cannot meet its tolerance within ``max_iterations``.

Truths: the exact stability map (``StepMap.analyse``: a point whose short real run misses the
tolerance is not stable) and real runs through ``cosim.run``: one that stops with a
non-convergence error at t = 0 with the default ``max_iterations``, one that gets past the
first steps with the count the warning asks for and stops with one fewer.
"""

from __future__ import annotations

import warnings

import pytest

from railcosim import cosim, physics
from railcosim.fmus import vehicle_system


def _system(fmu_dir, ce: float, step: float, stop: float = 1.0) -> cosim.SystemDescription:
    """The paper's Case I vehicle (track 1000 m) at harvesting coefficient ``ce`` (N s/m)."""
    vehicle = physics.paper_example(harvesting_coefficient=ce)
    return vehicle_system(vehicle, physics.Excitation.case_track(), "full",
                          experiment=cosim.Experiment(0.0, stop, step), fmu_dir=fmu_dir)


def _number(text: str, before: str, after: str) -> float:
    return float(text.split(before, 1)[1].split(after, 1)[0])


@pytest.mark.parametrize(("ce", "step", "contraction", "needed"), [(2e6, 2e-3, 0.7048, 54), (5e5, 4e-3, 0.5993, 38)])
def test_the_warning_names_a_slow_iteration_before_the_run_stops_at_t0(fmus_dir, ce, step, contraction,
                                                                       needed) -> None:
    """Iterative coupling, extrapolation 0 (the issue's two points): the map says not stable (its real run
    misses the tolerance), the warning says so with the iteration matrix's spectral radius, the iterations
    the first step needs and where the run stops; a real run stops there, and the count it names is exact:
    with that many the first steps go through, with one fewer the run stops at t = 0 again."""
    system = _system(fmus_dir, ce, step)
    with cosim.StepMap(system) as step_map:
        truth = step_map.analyse("iterative", 0, step, converged=False)
    assert not truth.stable and truth.converges is False and truth.spectral_radius < 1
    text = cosim.stability_warning(system, "iterative", 0, step)
    assert text is not None and "cannot meet its tolerance" in text
    rho = _number(text, "spectral radius of its iteration matrix ", " ")
    assert rho == pytest.approx(truth.iteration_spectral_radius, rel=1e-5)
    assert rho == pytest.approx(contraction, abs=1e-4) and rho < 1
    assert f"needs {needed} iterations" in text and "max_iterations = 30" in text
    assert "stop with a non-convergence error at t = 0 s" in text
    assert "rtol = 1e-10, atol = 1e-12" in text
    largest = _number(text, "a step of at most about ", " s")
    assert largest < step
    with pytest.raises(cosim.CosimError, match="did not converge in the step from t = 0 s after 30 iterations"):
        cosim.run(system, "iterative", extrapolation=0, slaves="inprocess")
    short = _system(fmus_dir, ce, step, stop=15 * step)
    at_least = int(_number(text, "set max_iterations to at least ", " "))
    result = cosim.run(short, "iterative", extrapolation=0, slaves="inprocess",
                       algorithm_options={"max_iterations": at_least})
    assert result.counters.nonconverged_steps == 0 and result.counters.steps == 15
    with pytest.raises(cosim.CosimError, match="from t = 0 s"):
        cosim.run(short, "iterative", extrapolation=0, slaves="inprocess",
                  algorithm_options={"max_iterations": needed - 1})
    # the step it advises converges and is stable, by the map
    with cosim.StepMap(_system(fmus_dir, ce, largest)) as step_map:
        assert step_map.analyse("iterative", 0, largest * 0.999, converged=False).stable


def test_no_warning_where_the_map_says_stable(fmus_dir) -> None:
    """Where the map calls iterative coupling stable (extrapolation 1 at the same point, 18 iterations; a
    softer harvester at p = 0), the run is not warned; nor with ``max_iterations`` large enough, nor with
    ``on_nonconvergence = "warn"`` (the run does not stop there, and the map of 30 iterations contracts)."""
    for ce, order, step, options in ((2e6, 1, 2e-3, {}), (5e4, 0, 2e-3, {}), (2e6, 0, 2e-3, {"max_iterations": 60}),
                                     (2e6, 0, 2e-3, {"on_nonconvergence": "warn"})):
        system = _system(fmus_dir, ce, step)
        with cosim.StepMap(system) as step_map:
            assert step_map.analyse("iterative", order, step, options=options, converged=False).stable, (ce, order)
        assert cosim.stability_warning(system, "iterative", order, step, options=options) is None, (ce, order)


def test_a_scenario_run_is_warned_before_it_stops(fmus_dir) -> None:
    """Through the scenario runner (what ``railcosim run`` does): the StabilityWarning comes before the
    run's non-convergence error."""
    from railcosim.harness.runner import run_scenario
    from railcosim.harness.scenario import load_scenario

    scenario = load_scenario({"name": "slow_iteration", "duration": 0.1,
                              "vehicle": {"unit_defaults": {"harvesting_coefficient": 5e5}},
                              "master": {"algorithm": "iterative", "extrapolation": 0, "step": 4e-3}})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(cosim.CosimError, match="did not converge"):
            run_scenario(scenario, out_root=None, fmu_dir=fmus_dir, slaves="inprocess")
    texts = [str(w.message) for w in caught if issubclass(w.category, cosim.StabilityWarning)]
    assert len(texts) == 1 and "needs 38 iterations" in texts[0]
