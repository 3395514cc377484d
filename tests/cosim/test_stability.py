"""Exact stability of the master algorithms (cosim.stability): the spectral radius of one macro step.

Independent truths: the Jacobi p = 0 map assembled by hand from the subsystems' matrices
(physics.subsystems, exact discretisation with held inputs); identities between algorithms
(one iteration of Jacobi-based iterative coupling is Jacobi); long runs whose growth per step
is the measured spectral radius (unstable) or that stay bounded for 60 s (stable); the issue's
measured points.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import scipy.linalg

from railcosim import cosim, physics
from railcosim.fmus import vehicle_system
from railcosim.physics.subsystems import BodySubsystem, BogieSubsystem, CircuitSubsystem

BOGIE_MASS = physics.SuspensionUnit().bogie_mass


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def _system(fmu_dir, ce: float, stop: float = 1.0, step: float = 1e-3, amplitude: float = 1.0,
            **unit_fields) -> cosim.SystemDescription:
    vehicle = physics.paper_example(harvesting_coefficient=ce, **unit_fields)
    return vehicle_system(vehicle, physics.Excitation.case_track(wavelength=25.0, amplitude=amplitude), "full",
                          experiment=cosim.Experiment(0.0, stop, step), fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def maps(fmu_dir):
    """``maps(ce, **unit_fields)``: one StepMap per system, set up once for the whole module."""
    made: dict[tuple, cosim.StepMap] = {}

    def get(ce: float, **unit_fields) -> cosim.StepMap:
        key = (ce, tuple(sorted(unit_fields.items())))
        if key not in made:
            made[key] = cosim.StepMap(_system(fmu_dir, ce, **unit_fields))
        return made[key]

    yield get
    for step_map in made.values():
        step_map.close()


@pytest.fixture(scope="module")
def map_1e5(maps):
    return maps(1e5)


def _held_step(subsystem, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact step with inputs held: ``s' = Phi s + Gamma u``."""
    n, m = subsystem.B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = subsystem.A, subsystem.B
    exp = scipy.linalg.expm(block * h)
    return exp[:n, :n], exp[:n, n:]


def _linear_outputs(subsystem, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``y = C s + D u`` of the (linear) outputs ``names``, read off at unit vectors."""
    rows = [subsystem.output_names.index(n) for n in names]
    ns, nu = subsystem.A.shape[0], subsystem.B.shape[1]
    c = np.column_stack([subsystem.outputs(e, np.zeros(nu))[rows] for e in np.eye(ns)]) if ns else np.zeros((len(rows), 0))
    d = np.column_stack([subsystem.outputs(np.zeros(ns), e)[rows] for e in np.eye(nu)])
    return c, d


def _jacobi_p0_reference(vehicle: physics.Vehicle, h: float) -> np.ndarray:
    """The Jacobi p = 0 map on (states without the charges, coupled signals), assembled from physics.subsystems.

    Every slave steps exactly with its inputs held at the coupled values of the start of the
    step; the new coupled values are the outputs at the end (feedthrough from the same held
    inputs). The charges Q are left out: nothing depends on them without a capacitor.
    """
    units = vehicle.n_units
    body = BodySubsystem(vehicle)
    bogies = [BogieSubsystem(u) for u in vehicle.units]
    circuits = [CircuitSubsystem(u) for u in vehicle.units]
    # coupled signals: body displacement[I], velocity[I]; bogie I body_force, velocity; circuit I em_force
    n_y = 5 * units
    y_disp, y_vel = np.arange(units), units + np.arange(units)
    y_force, y_zdot, y_fem = 2 * units + np.arange(units), 3 * units + np.arange(units), 4 * units + np.arange(units)
    parts = [(body, [f"displacement[{i}]" for i in range(1, units + 1)] + [f"velocity[{i}]" for i in range(1, units + 1)])]
    parts += [(b, ["body_force", "velocity"]) for b in bogies] + [(c, ["em_force"]) for c in circuits]
    keep = [np.arange(body.n_states)] + [np.arange(2)] * units + [np.array([1])] * units  # drop Q (state 0)
    sizes = [k.size for k in keep]
    offsets = np.cumsum([0] + sizes)
    n_s = offsets[-1]
    matrix = np.zeros((n_s + n_y, n_s + n_y))
    # which signal feeds which input of each slave (None: an excitation input, forcing only)
    feeds = [list(y_force) + [None] * (1 + vehicle.n_modes)]  # unit_force[I]; aero_intensity, modal_force: none
    for i in range(units):
        feeds.append([y_disp[i], y_vel[i], y_fem[i], None, None])
    for i in range(units):
        feeds.append([y_vel[i], y_zdot[i]])
    out_rows = [np.concatenate([y_disp, y_vel])] + [np.array([y_force[i], y_zdot[i]]) for i in range(units)] \
        + [np.array([y_fem[i]]) for i in range(units)]
    for k, ((sub, outputs), rows, feed) in enumerate(zip(parts, out_rows, feeds, strict=True)):
        phi, gamma = _held_step(sub, h)
        c, d = _linear_outputs(sub, outputs)
        select = keep[k]
        wiring = np.zeros((sub.B.shape[1], n_y))
        for position, signal in enumerate(feed):
            if signal is not None:
                wiring[position, signal] = 1.0
        s = slice(offsets[k], offsets[k + 1])
        matrix[s, s] = phi[np.ix_(select, select)]
        matrix[s, n_s:] = (gamma @ wiring)[select]
        matrix[n_s + rows, s] = (c @ phi)[:, select]
        matrix[np.ix_(n_s + rows, n_s + np.arange(n_y))] = c @ gamma @ wiring + d @ wiring
    return matrix


@pytest.mark.parametrize("step", [2e-3, 8e-3, 16e-3])
def test_jacobi_p0_equals_the_map_assembled_from_the_subsystems(map_1e5, step) -> None:
    """The measured spectrum of Jacobi p = 0 is that of the hand-assembled map (to 1e-10)."""
    measured = map_1e5.analyse("jacobi", 0, step)
    reference = _jacobi_p0_reference(physics.paper_example(harvesting_coefficient=1e5), step)
    values = np.linalg.eigvals(reference)
    assert measured.spectral_radius == pytest.approx(np.max(np.abs(values)), rel=1e-10, abs=0)
    # the whole spectrum of the loop matches, not only its largest modulus
    assert np.sort(np.abs(values))[-12:] == pytest.approx(np.sort(np.abs(measured.eigenvalues))[-12:], rel=1e-9)


def test_the_charge_without_capacitor_is_excluded_with_eigenvalue_one(maps, map_1e5) -> None:
    """Q feeds nothing back: its eigenvalue 1 is excluded; with a capacitor it drives the current and counts."""
    result = map_1e5.analyse("gauss-seidel", 1, 2e-3)
    assert {"circuit1.state[0]", "circuit2.state[0]"} <= set(result.excluded_states)
    ones = result.excluded_eigenvalues[np.abs(result.excluded_eigenvalues - 1) < 1e-9]
    assert ones.size >= 2  # the two charges (and the held modal-force inputs nothing is connected to)
    assert result.spectral_radius < 1
    with_capacitor = maps(1e5, capacitance=0.05).analyse("gauss-seidel", 1, 2e-3)
    assert not any(name.startswith("circuit") for name in with_capacitor.excluded_states)
    assert with_capacitor.size == result.size


def test_the_issues_measured_points(maps, map_1e5) -> None:
    """Jacobi p=1 at Ce 1e5, 8 ms unstable and p=0 stable there; Jacobi p=2 at 4 ms, Ce 5e4 unstable;
    the Gauss-Seidel p=2 boundary below Ce H/m = 0.32, far below the old line Ce H/m = 2."""
    assert map_1e5.analyse("jacobi", 1, 8e-3).spectral_radius > 1.05
    p0 = map_1e5.analyse("jacobi", 0, 8e-3)
    assert 0.9 < p0.spectral_radius < 1
    result = maps(5e4).analyse("jacobi", 2, 4e-3)
    assert result.spectral_radius > 1.01 and not result.stable
    assert set(result.dominant_signals) & {"bogie1.body_force", "bogie2.body_force"}
    boundary = map_1e5.largest_stable_step("gauss-seidel", 2, 8e-3, rtol=0.01)
    assert 0.25 < 1e5 * boundary / BOGIE_MASS < 0.32
    assert map_1e5.analyse("gauss-seidel", 2, boundary).stable
    assert not map_1e5.analyse("gauss-seidel", 2, boundary * 1.02).stable


def test_one_jacobi_based_iteration_is_jacobi(map_1e5) -> None:
    """Iterative coupling (base Jacobi) with one iteration interpolates to the extrapolated end values:
    the same polynomial as Jacobi's extrapolation, so the same loop (the sources differ only in forcing)."""
    for order in (0, 2):
        jacobi = map_1e5.analyse("jacobi", order, 8e-3).spectral_radius
        once = map_1e5.analyse("iterative", order, 8e-3, options={"base": "jacobi"}, iterations=1,
                               converged=False).spectral_radius
        assert once == pytest.approx(jacobi, rel=1e-9)


def test_iterating_algorithms_report_the_iterations_done_and_the_converged_limit(map_1e5) -> None:
    """Newton reaches the converged limit in its few iterations; iterative coupling at its real count too,
    where the iteration contracts; the limit is stable where Jacobi p = 1 diverges."""
    newton = map_1e5.analyse("newton", 1, 8e-3)
    assert newton.iterations in (2, 3, 4) and newton.mean_iterations > 1
    assert newton.spectral_radius == pytest.approx(newton.converged_spectral_radius, rel=1e-6)
    assert newton.converged_spectral_radius < 1
    iterative = map_1e5.analyse("iterative", 1, 8e-3)
    assert iterative.iterations >= 3
    assert iterative.converged_spectral_radius == pytest.approx(newton.converged_spectral_radius, rel=1e-12)
    assert iterative.spectral_radius == pytest.approx(iterative.converged_spectral_radius, rel=1e-4)


def _envelope(values: np.ndarray, width: int) -> np.ndarray:
    m = (values.size // width) * width
    return np.abs(values[:m]).reshape(-1, width).max(axis=1)


@pytest.mark.parametrize("algorithm, order, ce, boundary", [("jacobi", 0, 1e5, 14.67e-3),
                                                            ("gauss-seidel", 2, 2e4, 25.49e-3)])
def test_long_runs_grow_or_stay_bounded_as_rho_says(fmu_dir, maps, tmp_path, algorithm, order, ce,
                                                    boundary) -> None:
    """On both sides of the boundary (20 % off): 60 s runs (200 excitation periods) stay bounded when
    rho < 1; when rho > 1 they diverge, growing per step by the measured spectral radius (to 3 %).

    In-process slaves (the FMI layer is not what is tested; the map is measured on them too),
    at the largest steps that keep each side 20 % from the boundary."""
    signal = "bogie1.body_force"
    step_map = maps(ce)
    # the boundary (found with largest_stable_step) is where rho crosses 1
    assert step_map.analyse(algorithm, order, 0.99 * boundary, converged=False).stable
    assert not step_map.analyse(algorithm, order, 1.01 * boundary, converged=False).stable
    stable, unstable = (step_map.analyse(algorithm, order, f * boundary, converged=False) for f in (0.8, 1.2))
    assert stable.spectral_radius < 0.99 and unstable.spectral_radius > 1.02
    # rho < 1: bounded over 60 s (the last 10 s do not exceed the 10 s after the start transient)
    step = 0.8 * boundary
    result = cosim.run(_system(fmu_dir, ce, stop=60.0, step=step), algorithm, extrapolation=order,
                       slaves="inprocess", record=[signal])
    envelope = _envelope(result[signal], int(10.0 / step))
    assert result.time[-1] == pytest.approx(60.0) and np.all(np.isfinite(envelope))
    assert envelope[-1] <= 1.02 * envelope[1]
    # rho > 1: the run diverges; late in it, the growth per step is rho
    step = 1.2 * boundary
    # a 1 mm track (the map does not depend on the excitation): the growth spans more decades before the guard
    with pytest.raises(cosim.CosimError, match="diverges"):
        cosim.run(_system(fmu_dir, ce, stop=60.0, step=step, amplitude=1e-3), algorithm, extrapolation=order, slaves="inprocess",
                  record=[signal], out_dir=tmp_path / "unstable")
    _, signals = cosim.load_signals(tmp_path / "unstable")
    # envelope over one turn of the dominant mode, fitted where it is 1e3 x the forced response of the first second
    angle = abs(np.angle(unstable.dominant_eigenvalue))
    width = max(4, math.ceil(2 * math.pi / angle)) if angle > 0 else 4
    envelope = _envelope(signals[signal], width)
    late = np.flatnonzero(envelope > 1e3 * envelope[:max(1, int(1.0 / (width * step)))].max())
    assert late.size >= 5
    growth = np.polyfit(width * late, np.log(envelope[late]), 1)[0]
    assert growth == pytest.approx(math.log(unstable.spectral_radius), rel=0.03)


def test_other_vehicles_any_number_of_units_and_modes(fmus, tmp_path) -> None:
    """four_unit_rigid (4 units, 3 rigid modes) and beam_elastic (6 modes) at their scenario settings."""
    import shutil

    from railcosim.harness.runner import scenario_system
    from railcosim.harness.scenario import load_scenario, shipped_scenarios

    # one folder for both: the Bogie and HarvesterCircuit FMUs do not depend on the number of units
    # or modes, so the session's are copied and only the two bodies and excitations are built
    for path in fmus.values():
        if path.name in ("Bogie.fmu", "HarvesterCircuit.fmu"):
            shutil.copy2(path, tmp_path / path.name)
    for name, units, modes in (("four_unit_rigid", 4, 3), ("beam_elastic", 2, 6)):
        scenario = load_scenario(shipped_scenarios()[name])
        system = scenario_system(scenario, tmp_path)
        with cosim.StepMap(system) as step_map:
            result = step_map.analyse(scenario.algorithm, scenario.extrapolation, scenario.step)
            coarse = step_map.analyse("jacobi", 2, 32e-3)
        assert result.stable and 0.99 < result.spectral_radius < 1, name
        assert {f"circuit{i}.state[0]" for i in range(1, units + 1)} <= set(result.excluded_states), name
        assert sum(n.startswith("body.state[") for n in result.names) == 2 * modes, name
        assert not coarse.stable, name


def test_the_warning_before_an_unstable_run(fmu_dir, capsys) -> None:
    """An unstable fixed step is announced (rho, largest stable step) as a StabilityWarning; a stable one is not."""
    from railcosim.harness.runner import run_scenario
    from railcosim.harness.scenario import load_scenario

    text = cosim.stability_warning(_system(fmu_dir, 1e5), "jacobi", 1, 8e-3)
    assert "spectral radius 1.10" in text and "largest stable step is about" in text
    largest = float(text.split("largest stable step is about ")[1].split(" s")[0])
    assert 3e-3 < largest < 8e-3
    assert cosim.stability_warning(_system(fmu_dir, 1e5), "jacobi", 0, 8e-3) is None
    scenario = load_scenario({"name": "unstable", "duration": 0.2,
                              "vehicle": {"unit_defaults": {"harvesting_coefficient": 1e5}},
                              "excitation": {"track": {"wavelength": 25.0}},
                              "master": {"algorithm": "jacobi", "extrapolation": 1, "step": 8e-3}})
    with pytest.warns(cosim.StabilityWarning, match="jacobi coupling with extrapolation 1 is unstable"):
        run_scenario(scenario, out_root=None, fmu_dir=fmu_dir, slaves="inprocess")
    stable = load_scenario({"name": "stable", "duration": 0.05, "master": {"step": 1e-3}})
    with warnings.catch_warnings():
        warnings.simplefilter("error", cosim.StabilityWarning)
        run_scenario(stable, out_root=None, fmu_dir=fmu_dir, slaves="inprocess")


def test_composed_iterative_map_equals_the_measured_one_and_the_limit(map_1e5) -> None:
    """Iterative coupling's map composed from the one-iteration map equals the map measured through
    ``iterations`` whole macro steps (to 1e-12 of its largest entry); the converged limit solved
    directly equals the map of 25 iterations measured whole and Newton's measured map (to 1e-9)."""
    tight = {"rtol": 1e-30, "atol": 1e-30, "on_nonconvergence": "warn"}
    for base, order, step, k in (("gauss-seidel", 1, 8e-3, 5), ("jacobi", 2, 4e-3, 3)):
        measured = map_1e5.measure("iterative", order, step, {**tight, "base": base, "max_iterations": k})[0]
        composed = map_1e5.sweep_map(base, order, step).iterated(k)
        assert np.max(np.abs(composed - measured)) <= 1e-12 * np.max(np.abs(measured)), (base, order)
    limit = map_1e5.converged_matrix(1, 8e-3)
    # one Gauss-Seidel iteration shrinks the error by about 0.25: 25 of them reach the limit to ~1e-15
    iterated = map_1e5.measure("iterative", 1, 8e-3, {**tight, "base": "gauss-seidel", "max_iterations": 25})[0]
    assert map_1e5.sweep_map("gauss-seidel", 1, 8e-3).iteration_radius() < 0.3
    scale = np.max(np.abs(limit))
    assert np.max(np.abs(limit - iterated)) <= 1e-9 * scale
    assert np.max(np.abs(limit - map_1e5.newton_matrix(1, 8e-3))) <= 1e-9 * scale


def test_grouped_columns_equal_column_by_column(fmu_dir, map_1e5) -> None:
    """Columns measured in groups from an earlier step's sparsity pattern equal the columns measured one
    by one on a fresh set-up (exactly: the same arithmetic)."""
    map_1e5.measure("gauss-seidel", 2, 2e-3)  # leaves the pattern
    grouped = map_1e5.measure("gauss-seidel", 2, 16e-3)[0]
    with cosim.StepMap(_system(fmu_dir, 1e5)) as fresh:
        single = fresh.measure("gauss-seidel", 2, 16e-3)[0]
    assert np.array_equal(grouped, single)


def test_an_iteration_that_does_not_converge_is_not_stable(fmu_dir, map_1e5) -> None:
    """Iterative coupling p = 2 at 32 ms (Ce = 1e5): the map of its 30 iterations contracts, but a real
    run stops with a non-convergence error, so the point is not stable; at 8 ms it converges."""
    from railcosim.harness.study_stability import row_of

    result = map_1e5.analyse("iterative", 2, 32e-3)
    assert result.spectral_radius < 1 and result.iterations == 30
    assert result.converges is False and not result.stable and "does not converge" in result.reason
    assert 0 < result.iteration_spectral_radius < 1  # contracting, but too slowly for 30 iterations
    row = row_of(result, 1e5)
    assert row["converges"] is False and row["stable"] is False and row["reason"] == result.reason
    with pytest.raises(cosim.CosimError, match="did not converge"):
        cosim.run(_system(fmu_dir, 1e5, stop=0.5, step=32e-3), "iterative", extrapolation=2, slaves="inprocess")
    fine = row_of(map_1e5.analyse("iterative", 2, 8e-3), 1e5)
    assert fine["converges"] is True and fine["stable"] is True and fine["reason"] is None


def test_the_warning_is_remembered_and_skips_the_real_run_when_clearly_stable(fmu_dir, monkeypatch) -> None:
    """The same (system, algorithm, options, order, step) is answered from memory (no set-up at all);
    Newton at a step stable for every iteration count needs no short real run; iterative coupling takes
    one (whether its iteration meets the tolerance within max_iterations: tests/cosim/test_stability_convergence.py)
    and no other measurement when it converges and its maps are stable."""
    from railcosim.cosim.stability import warning as module

    system = _system(fmu_dir, 2e5)
    calls = []
    monkeypatch.setattr(module.StepMap, "real_run", lambda *a, **k: calls.append(a) or (5.0, True))
    assert cosim.stability_warning(system, "iterative", 1, 2e-3) is None
    # Newton: its first update lands on the fixed point, so its map is the one-iteration map (where
    # Jacobi p = 0 is stable at 2 ms) or the converged one, whatever its iteration count
    assert cosim.stability_warning(system, "newton", 0, 2e-3) is None
    assert [call[1:] for call in calls] == [("iterative", 1, 2e-3, {})]
    text = cosim.stability_warning(system, "jacobi", 2, 16e-3)
    assert text and "unstable" in text
    monkeypatch.setattr(module, "StepMap", None)  # any set-up would fail now
    assert cosim.stability_warning(_system(fmu_dir, 2e5, stop=9.0), "jacobi", 2, 16e-3) == text
    assert cosim.stability_warning(system, "iterative", 1, 2e-3) is None


def test_study_stability_cli_on_a_tiny_grid(fmu_dir, tmp_path, monkeypatch, capsys) -> None:
    """``railcosim study stability --json`` prints the rows with the contract's keys; the files are written."""
    from railcosim.harness import cli, study_stability

    monkeypatch.setattr(study_stability, "QUICK_STEPS", (2e-3, 32e-3))
    monkeypatch.setattr(study_stability, "QUICK_CE", (1e4, 1e6))
    monkeypatch.setattr(study_stability, "ALGORITHMS", ("jacobi", "iterative"))
    monkeypatch.setattr(study_stability.os, "cpu_count", lambda: 1)
    code = cli.main(["study", "stability", "--quick", "--json", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)])
    assert code == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 2 * 3 * 2 * 2
    for row in rows:
        assert {"algorithm", "extrapolation", "step", "Ce", "spectral_radius", "stable", "converges"} <= set(row)
        assert row["stable"] == (row["spectral_radius"] <= 1 + cosim.STABLE_MARGIN and row["converges"] is not False)
    jacobi = {(r["extrapolation"], r["step"], r["Ce"]): r for r in rows if r["algorithm"] == "jacobi"}
    assert jacobi[(0, 2e-3, 1e4)]["stable"] and not jacobi[(2, 32e-3, 1e6)]["stable"]
    iterative = {(r["extrapolation"], r["step"], r["Ce"]): r for r in rows if r["algorithm"] == "iterative"}
    assert all(r["iterations"] is not None for r in iterative.values())
    # Ce = 1e6 at 32 ms: the iteration misses its tolerance in 30 iterations, the run would stop
    assert iterative[(2, 32e-3, 1e6)]["converges"] is False and not iterative[(2, 32e-3, 1e6)]["stable"]
    assert iterative[(2, 2e-3, 1e4)]["converges"] is True and iterative[(2, 2e-3, 1e4)]["stable"]
    assert json.loads((tmp_path / "stability.json").read_text()) == rows
    assert (tmp_path / "stability.csv").read_text().count("\n") == len(rows) + 1
    assert (tmp_path / "stability.png").stat().st_size > 10_000


def test_the_energy_correction_is_in_the_map_and_its_divergence_is_predicted(fmu_dir, tmp_path) -> None:
    """The correction feeds each signal's integrated mismatch back (a state of its own): with it in the map,
    the reduced model at Ce = 2e5 (Gauss-Seidel p = 2, 2 ms), stable without it (rho 0.9885), has rho 1.2424,
    and a real corrected run grows per step by that rho; where the correction is harmless the radius is
    unchanged (full model, same point: 0.98868 both). The warning before the run says so."""
    signal = "bogie1.body_force"

    def system(model: str, stop: float, amplitude: float = 1.0) -> cosim.SystemDescription:
        return vehicle_system(physics.paper_example(harvesting_coefficient=2e5),
                              physics.Excitation.case_track(amplitude=amplitude), model,
                              experiment=cosim.Experiment(0.0, stop, 2e-3), fmu_dir=fmu_dir)

    with cosim.StepMap(system("reduced", 1.0)) as step_map:
        plain = step_map.analyse("gauss-seidel", 2, 2e-3)
        corrected = step_map.analyse("gauss-seidel", 2, 2e-3, energy_correction=True)
        assert corrected.names[-1].startswith("deficit.") and corrected.size > plain.size
        with pytest.raises(ValueError, match="extrapolated inputs"):
            step_map.analyse("gauss-seidel", 0, 2e-3, energy_correction=True)
    assert plain.stable and plain.spectral_radius == pytest.approx(0.98846, abs=1e-4)
    assert not corrected.stable and corrected.spectral_radius == pytest.approx(1.2424, abs=1e-3)
    full = cosim.stability(system("full", 1.0), "gauss-seidel", 2, 2e-3, energy_correction=True)
    assert full.stable and full.spectral_radius == pytest.approx(0.98868, abs=1e-4)
    # the real corrected run: a 1 nm track so that the growth spans decades before the divergence guard (at
    # 1 mm it reaches the guard within 117 steps, while the start transient still shows: growth 1.222)
    with pytest.raises(cosim.CosimError, match="diverges.*or without the energy correction"):
        cosim.run(system("reduced", 1.0, amplitude=1e-9), "gauss-seidel", extrapolation=2, slaves="inprocess",
                  record=[signal], out_dir=tmp_path / "corrected", energy_correction=True)
    _, signals = cosim.load_signals(tmp_path / "corrected")
    angle = abs(np.angle(corrected.dominant_eigenvalue))
    width = max(4, math.ceil(2 * math.pi / angle)) if angle > 0 else 4
    envelope = _envelope(signals[signal], width)
    late = np.flatnonzero(envelope > 1e3 * envelope[:max(1, int(0.1 / (width * 2e-3)))].max())
    assert late.size >= 5
    growth = np.polyfit(width * late, np.log(envelope[late]), 1)[0]
    assert growth == pytest.approx(math.log(corrected.spectral_radius), rel=0.01)  # measured 1.2423 per step
    # the warning before such a run names the correction and says that without it the step is stable
    text = cosim.stability_warning(system("reduced", 1.0), "gauss-seidel", 2, 2e-3, energy_correction=True)
    assert text is not None and "with the energy correction" in text and "without which this step is stable" in text
    assert cosim.stability_warning(system("reduced", 1.0), "gauss-seidel", 2, 2e-3) is None
