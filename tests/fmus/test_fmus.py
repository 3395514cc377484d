"""The FMUs through fmpy: model descriptions, physics, closed forms, state, instances, errors."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import ROOT

from railcosim import physics
from railcosim.cosim.fmi import FmuError, FmuInstance
from railcosim.fmus.build import FMU_KINDS, BuildStructure, build_fmus, copy_sources
from railcosim.fmus.framework import compute_source_token
from railcosim.rates import rate_name
from railcosim.physics.discretize import ExactStepper
from railcosim.physics.subsystems import BodySubsystem, BogieSubsystem, CircuitSubsystem


@pytest.fixture(scope="session")
def fmus_four_units(tmp_path_factory) -> dict[str, Path]:
    return build_fmus(tmp_path_factory.mktemp("fmus4"), BuildStructure(n_units=4, n_modes=3),
                      kinds=("VehicleBody", "Excitation"))


def _instance(fmus, kind: str, name: str, parameters: dict | None = None) -> FmuInstance:
    instance = FmuInstance(fmus[kind], name)
    if parameters:
        instance.set_parameters(parameters)
    instance.initialize()
    return instance


def test_every_fmu_validates_clean(fmus, fmus_four_units) -> None:
    for path in list(fmus.values()) + list(fmus_four_units.values()):
        assert validate_fmu(str(path)) == [], path.name


def test_model_structure_declares_feedthrough_and_units(fmus) -> None:
    md = read_model_description(str(fmus["Bogie"]))
    by_name = {v.name: v for v in md.modelVariables}
    outputs = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert outputs["displacement"] == set() and outputs["velocity"] == set()  # state outputs
    assert outputs["body_force"] == {"body_displacement", "body_velocity", "em_force"}
    assert outputs["track_power"] == {"track_height", "track_velocity"}
    assert {u.variable.name for u in md.initialUnknowns} == set(outputs)
    assert by_name["body_force"].unit == "N" and by_name["primary_damping"].unit == "N.s/m"
    assert by_name["em_force_rate"].unit == "N/s" and by_name["bogie_mass"].variability == "fixed"
    circuit = read_model_description(str(fmus["HarvesterCircuit"]))
    circuit_outputs = {u.variable.name: {d.name for d in u.dependencies} for u in circuit.outputs}
    assert circuit_outputs["current"] == {"body_velocity", "bogie_velocity"}  # reduced mode is algebraic
    assert circuit_outputs["charge"] == set()
    units = {u.name for u in circuit.unitDefinitions}
    assert {"A", "V", "W", "ohm", "H", "1/F", "N", "m/s"} <= units
    body = read_model_description(str(fmus["VehicleBody"]))
    assert {v.name for v in body.modelVariables if v.causality == "input"} >= {
        "unit_force[1]", "unit_force[2]", "aero_intensity", "modal_force[1]", "unit_force_rate[1]"}
    assert all(v.description for v in body.modelVariables)


def test_guid_is_reproducible_and_follows_the_sources(fmus, tmp_path) -> None:
    again = build_fmus(tmp_path / "again", kinds=("Bogie",))
    assert read_model_description(str(again["Bogie"])).guid == read_model_description(str(fmus["Bogie"])).guid
    guids = {read_model_description(str(path)).guid for path in fmus.values()}
    assert len(guids) == len(FMU_KINDS)
    # a one-character change in the physics changes the token
    root = ROOT
    copy = copy_sources(tmp_path / "src")
    assert compute_source_token(copy) == compute_source_token(root)
    target = copy / "physics" / "energy.py"
    target.write_text(target.read_text() + "\n# changed\n")
    assert compute_source_token(copy) != compute_source_token(root)


def test_a_model_description_from_other_sources_is_caught(fmus, tmp_path) -> None:
    forged = tmp_path / "Bogie.fmu"
    with zipfile.ZipFile(fmus["Bogie"]) as source, zipfile.ZipFile(forged, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "modelDescription.xml":
                guid = read_model_description(str(fmus["Bogie"])).guid
                data = data.replace(guid.encode(), b"{00000000-0000-0000-0000-000000000000}")
            target.writestr(item, data)
    with pytest.raises(FmuError, match="does not belong to the code inside"):
        FmuInstance(forged, "forged")


def _drive_against_subsystem(instance: FmuInstance, subsystem, inputs: np.ndarray, rates: np.ndarray,
                             steps: np.ndarray, output_names) -> tuple[np.ndarray, np.ndarray]:
    """Step the FMU and the physics subsystem side by side; return both output histories."""
    stepper = ExactStepper(subsystem.A, subsystem.B)
    state = subsystem.initial_state()
    input_batch = instance.batch(list(subsystem.input_names) + [rate_name(n) for n in subsystem.input_names])
    output_batch = instance.batch(list(output_names))
    fmu_out, ref_out = [], []
    time = 0.0
    for u, rate, h in zip(inputs, rates, steps):
        instance.set_batch(input_batch, np.concatenate([u, rate]))
        instance.do_step(time, h)
        time += h
        state = stepper.step(state, u, rate, h)
        fmu_out.append(instance.get_batch(output_batch).copy())
        ref_out.append(subsystem.outputs(state, u + h * rate))
    return np.array(fmu_out), np.array(ref_out)


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


def test_each_fmu_matches_its_physics_subsystem(fmus) -> None:
    rng = np.random.default_rng(7)
    steps = rng.choice([5e-4, 1e-3, 2e-3], size=300)  # variable communication steps
    vehicle = physics.paper_example()
    unit = vehicle.units[0]
    cases = [
        ("Bogie", {}, BogieSubsystem(unit)),
        ("HarvesterCircuit", {"elastance": 5.0}, CircuitSubsystem(unit.replace(capacitance=0.2))),
        ("HarvesterCircuit", {"reduced": True}, CircuitSubsystem(unit, reduced=True)),
        ("VehicleBody", {}, BodySubsystem(vehicle)),
    ]
    for kind, parameters, subsystem in cases:
        instance = _instance(fmus, kind, f"{kind}-alone", parameters)
        n_in = len(subsystem.input_names)
        inputs = rng.normal(size=(steps.size, n_in)) * (1e4 if kind == "VehicleBody" else 1e-2)
        rates = rng.normal(size=(steps.size, n_in)) * (1e5 if kind == "VehicleBody" else 1e-1)
        fmu_out, ref_out = _drive_against_subsystem(instance, subsystem, inputs, rates, steps,
                                                    subsystem.output_names)
        assert _relative_error(fmu_out, ref_out) < 1e-10, kind
        instance.free()


def test_circuit_constant_velocity_closed_form(fmus) -> None:
    """I(t) = B l v/(R + r) (1 - exp(-(R + r) t/L)) with no capacitor (Chat = inf)."""
    bl, resistance, inductance, velocity = 632.4555320336759, 8.0, 0.02, 1e-3
    circuit = _instance(fmus, "HarvesterCircuit", "closed-form")
    circuit.set_real(["body_velocity", "bogie_velocity"], [velocity, 0.0])
    outputs = circuit.batch(["current", "em_force", "emf", "load_power"])
    time = 0.0
    for h in [1e-4] * 10 + [1e-3] * 20 + [3e-3] * 10:  # variable steps
        circuit.do_step(time, h)
        time += h
        current, force, emf, load = circuit.get_batch(outputs)
        expected = bl * velocity / resistance * (1 - math.exp(-resistance * time / inductance))
        assert current == pytest.approx(expected, rel=1e-12)
        assert force == pytest.approx(bl * expected, rel=1e-12) and emf == pytest.approx(bl * velocity, rel=1e-14)
        assert load == pytest.approx(6.0 * expected**2, rel=1e-12)


def test_bogie_static_deflection_and_feedthrough(fmus) -> None:
    bogie = _instance(fmus, "Bogie", "static")
    k, big_k, height, body = 4.935e6, 1.016e6, 0.01, 0.002
    bogie.set_real(["track_height", "body_displacement"], [height, body])
    for step in range(4000):  # 20 s: the bogie mode (48 rad/s, damping 20 1/s) has settled
        bogie.do_step(step * 5e-3, 5e-3)
    static = (k * height + big_k * body) / (k + big_k)
    assert bogie.get_real(["displacement"])[0] == pytest.approx(static, rel=1e-12)
    # feedthrough: the force on the body follows an input set after the step at once
    bogie.set_real(["em_force"], [123.0])
    force = bogie.get_real(["body_force"])[0]
    assert force == pytest.approx(big_k * (body - static) + 123.0, rel=1e-10)


def test_body_obeys_newtons_law_exactly_for_ramped_forces(fmus) -> None:
    """Rigid heave of the beam: total force -(2 F) on mass M, F ramped linearly: U = -r t^3/(3 M)."""
    body = _instance(fmus, "VehicleBody", "newton")
    mass, slope = 19000.0, 2.0e4  # N/s
    inputs = body.batch(["unit_force[1]", "unit_force[2]", "unit_force_rate[1]", "unit_force_rate[2]"])
    time = 0.0
    for h in [0.05] * 10 + [0.1] * 5:  # large steps: first-order hold is exact for a ramp
        body.set_batch(inputs, np.array([slope * time, slope * time, slope, slope]))
        body.do_step(time, h)
        time += h
        displacement, velocity = body.get_real(["displacement[1]", "velocity[1]"])
        assert displacement == pytest.approx(-slope * time**3 / (3 * mass), rel=1e-12)
        assert velocity == pytest.approx(-slope * time**2 / mass, rel=1e-12)
    kinetic = body.get_real(["kinetic_energy"])[0]
    assert kinetic == pytest.approx(0.5 * mass * (slope * time**2 / mass) ** 2, rel=1e-12)


def test_excitation_outputs_are_eq_4_5(fmus) -> None:
    excitation = _instance(fmus, "Excitation", "track", {"aero_kind": "harmonic"})
    names = ["aero_intensity", "track_height[1]", "track_height[2]", "track_velocity[1]", "track_velocity[2]"]
    batch = excitation.batch(names)
    speed, wavelength, offset = 250.0 / 3.0, 1000.0, 18.6
    time = 0.0
    for h in [0.01] * 50 + [0.37] * 10:
        excitation.do_step(time, h)
        time += h
        w, h1, h2, v1, v2 = excitation.get_batch(batch)
        omega = 2 * math.pi * speed / wavelength
        assert w == pytest.approx(1000.0 * math.cos(math.pi / 4 * time), rel=1e-12, abs=1e-9)
        assert h1 == pytest.approx(-math.cos(omega * time), rel=1e-12, abs=1e-12)
        assert h2 == pytest.approx(-math.cos(2 * math.pi * (speed * time - offset) / wavelength), rel=1e-12, abs=1e-12)
        assert v1 == pytest.approx(omega * math.sin(omega * time), rel=1e-12, abs=1e-12)
        assert v2 == pytest.approx(omega * math.sin(2 * math.pi * (speed * time - offset) / wavelength), abs=1e-12)


def test_state_restore_repeats_a_step_bit_identically(fmus) -> None:
    for kind in FMU_KINDS:
        instance = _instance(fmus, kind, f"{kind}-state")
        md = read_model_description(str(fmus[kind]))
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        outputs = instance.batch([u.variable.name for u in md.outputs])
        if inputs:
            instance.set_real(inputs, list(np.linspace(0.1, 1.0, len(inputs))))
        for step in range(5):
            instance.do_step(step * 1e-3, 1e-3)
        saved = instance.get_state()
        blob = instance.serialize_state(saved)
        instance.do_step(5e-3, 2e-3)
        first = instance.get_batch(outputs).copy()
        instance.set_state(saved)
        instance.do_step(5e-3, 2e-3)
        assert np.array_equal(instance.get_batch(outputs), first), kind
        # a serialised state moved into a fresh instance gives the same step too
        other = _instance(fmus, kind, f"{kind}-state-copy")
        other.set_state(other.deserialize_state(blob))
        other.do_step(5e-3, 2e-3)
        assert np.array_equal(other.get_batch(outputs), first), kind
        instance.free()
        other.free()


def test_instances_are_independent(fmus) -> None:
    heavy = _instance(fmus, "Bogie", "heavy", {"bogie_mass": 5000.0})
    light = _instance(fmus, "Bogie", "light", {"bogie_mass": 1000.0})
    for instance, height in ((heavy, 0.01), (light, -0.02)):
        instance.set_real(["track_height"], [height])
    for step in range(200):
        heavy.do_step(step * 1e-3, 1e-3)
        light.do_step(step * 1e-3, 1e-3)
    for instance, mass, height in ((heavy, 5000.0, 0.01), (light, 1000.0, -0.02)):
        subsystem = BogieSubsystem(physics.SuspensionUnit(bogie_mass=mass))
        stepper = ExactStepper(subsystem.A, subsystem.B)
        state = subsystem.initial_state()
        for _ in range(200):
            state = stepper.step(state, np.array([0, 0, 0, height, 0.0]), None, 1e-3)
        assert instance.get_real(["displacement"])[0] == pytest.approx(state[0], rel=1e-12)


def test_many_instances_in_one_process(fmus) -> None:
    """pythonfmu drops a reference to the script's globals per instantiation; the builder guards it."""
    instances = [FmuInstance(fmus["HarvesterCircuit"], f"circuit{i}") for i in range(60)]
    for instance in instances:
        instance.free()


@pytest.mark.parametrize("kind, parameters, message", [
    ("Bogie", {"bogie_mass": -1.0}, "bogie_mass = -1.0: must be > 0"),
    ("HarvesterCircuit", {"load_resistance": 0.0, "coil_resistance": 0.0}, "load_resistance \\+ coil_resistance"),
    ("HarvesterCircuit", {"inductance": -0.1}, "inductance = -0.1: must be >= 0"),
    ("HarvesterCircuit", {"elastance": -1.0}, "elastance = -1.0"),
    ("VehicleBody", {"unit_x[2]": -30.0}, r"unit_x\[2\] = -30.0: unit lies outside the body"),
    ("VehicleBody", {"body_kind": "rigid"}, "built for 2"),
    ("VehicleBody", {"mass": float("nan")}, "mass = nan"),
    ("Excitation", {"track_wavelength": 0.0}, "track_wavelength = 0.0: must be > 0"),
    ("Excitation", {"track_kind": "file", "track_file": "/no/such.csv"}, "track_file = '/no/such.csv': cannot be read"),
])
def test_bad_parameters_fail_initialisation_with_the_parameter_named(fmus, kind, parameters, message) -> None:
    instance = FmuInstance(fmus[kind], f"bad-{kind}")
    instance.set_parameters(parameters)
    with pytest.raises(FmuError, match=message) as caught:
        instance.initialize()
    assert caught.value.function == "fmi2ExitInitializationMode" and instance.dead


def test_non_finite_input_refuses_the_step_and_the_instance_survives(fmus) -> None:
    circuit = _instance(fmus, "HarvesterCircuit", "nan-input")
    circuit.do_step(0.0, 1e-3)
    saved = circuit.get_state()
    circuit.set_real(["bogie_velocity"], [float("nan")])
    with pytest.raises(FmuError, match=r"input bogie_velocity = nan at t = 0.001 s is not finite") as caught:
        circuit.do_step(1e-3, 1e-3)
    assert caught.value.status == "discard" and not circuit.dead
    circuit.set_state(saved)
    circuit.set_real(["bogie_velocity"], [0.0])
    circuit.do_step(1e-3, 1e-3)
    assert np.isfinite(circuit.get_real(["current"])[0])


def test_four_unit_rigid_body_fmu_matches_its_subsystem(fmus_four_units) -> None:
    vehicle = physics.four_unit_vehicle()
    subsystem = BodySubsystem(vehicle)
    instance = _instance(fmus_four_units, "VehicleBody", "rigid4")
    rng = np.random.default_rng(3)
    steps = np.full(50, 1e-3)
    inputs = rng.normal(size=(50, len(subsystem.input_names))) * 1e4
    fmu_out, ref_out = _drive_against_subsystem(instance, subsystem, inputs, np.zeros_like(inputs), steps,
                                                subsystem.output_names)
    assert _relative_error(fmu_out, ref_out) < 1e-10


def test_fmus_from_different_sources_run_their_own_code_in_one_process(fmus, tmp_path) -> None:
    """Module names carry the source token: a changed build never runs (or shadows) the other's code."""
    copy = copy_sources(tmp_path / "src")
    target = copy / "physics" / "subsystems.py"
    original = "u.secondary_stiffness * spring + u.secondary_damping * damper + row(em_force=1.0),"
    assert original in target.read_text()
    target.write_text(target.read_text().replace(original, f"2.0 * ({original[:-1]}),"))
    changed = build_fmus(tmp_path / "changed", kinds=("Bogie",), source_root=copy)
    assert read_model_description(str(changed["Bogie"])).guid != read_model_description(str(fmus["Bogie"])).guid
    bogies = [_instance({"Bogie": path}, "Bogie", f"bogie-{i}") for i, path in enumerate((fmus["Bogie"], changed["Bogie"]))]
    forces = []
    for bogie in bogies:
        bogie.set_real(["body_displacement"], [0.01])
        forces.append(bogie.get_real(["body_force"])[0])
    assert forces[0] == pytest.approx(1.016e6 * 0.01, rel=1e-12)
    assert forces[1] == pytest.approx(2 * forces[0], rel=1e-12)


def test_vehicle_body_from_a_modal_file_equals_the_beam(fmus, tmp_path) -> None:
    import json
    reference = physics.paper_example().modal
    modes = [{"name": n, "frequency_hz": 0.0, "modal_mass": float(m), "unit_values": v.tolist(), "aero_load": float(a)}
             for n, m, v, a in zip(reference.mode_names, reference.modal_masses, reference.unit_mode_values.T,
                                   reference.aero_load_shape, strict=True)]
    path = tmp_path / "modes.json"
    path.write_text(json.dumps({"modes": modes}))
    beam = _instance(fmus, "VehicleBody", "beam")
    # a body from a modal file has mode values at its units only: every acceleration point sits at one
    from_file = _instance(fmus, "VehicleBody", "file", {"body_kind": "file", "modal_file": str(path), "x_centre": 9.3})
    for body in (beam, from_file):
        body.set_real(["unit_force[1]", "aero_intensity", "unit_force_rate[2]"], [1e3, 500.0, 2e4])
        for step in range(20):
            body.do_step(step * 1e-2, 1e-2)
    names = ["displacement[1]", "velocity[2]", "q[2]", "kinetic_energy", "aero_power", "acceleration_front",
             "acceleration_rear"]
    assert np.array_equal(beam.get_real(names), from_file.get_real(names))
    assert from_file.get_real(["acceleration_centre"]) == beam.get_real(["acceleration_front"])


def test_excitation_from_a_track_file_with_an_accelerating_train(fmus, tmp_path) -> None:
    distance = np.linspace(-50.0, 500.0, 5501)
    path = tmp_path / "track.csv"
    np.savetxt(path, np.column_stack([distance, 0.01 * np.sin(2 * np.pi * distance / 50.0)]), delimiter=",",
               header="distance_m,height_m", comments="")
    excitation = _instance(fmus, "Excitation", "file", {"track_kind": "file", "track_file": str(path),
                                                        "train_speed": 20.0, "train_acceleration": 1.5})
    batch = excitation.batch(["track_height[1]", "track_height[2]", "track_velocity[1]"])
    time = 0.0
    for _ in range(30):
        excitation.do_step(time, 0.1)
        time += 0.1
        x = 0.75 * time**2 + 20.0 * time
        h1, h2, v1 = excitation.get_batch(batch)
        assert h1 == pytest.approx(0.01 * np.sin(2 * np.pi * x / 50.0), abs=1e-8)
        assert h2 == pytest.approx(0.01 * np.sin(2 * np.pi * (x - 18.6) / 50.0), abs=1e-8)
        assert v1 == pytest.approx(0.01 * 2 * np.pi / 50.0 * np.cos(2 * np.pi * x / 50.0) * (1.5 * time + 20.0),
                                   abs=1e-7)


def test_body_is_exact_for_quadratic_forces_through_rate2(fmus) -> None:
    """F = s t^2/2 on both units (set once, continued by the FMU): U = -s t^4/(12 M)."""
    body = _instance(fmus, "VehicleBody", "quadratic")
    mass, curvature = 19000.0, 3.0e4  # N/s^2
    body.set_real(["unit_force_rate2[1]", "unit_force_rate2[2]"], [curvature, curvature])
    time = 0.0
    for h in [0.1] * 8 + [0.25] * 4:
        body.do_step(time, h)
        time += h
        displacement, velocity = body.get_real(["displacement[2]", "velocity[2]"])
        assert displacement == pytest.approx(-curvature * time**4 / (12 * mass), rel=1e-11)
        assert velocity == pytest.approx(-curvature * time**3 / (3 * mass), rel=1e-11)
    assert body.get_real(["unit_force[1]"])[0] == pytest.approx(curvature * time**2 / 2, rel=1e-12)


def test_batched_get_and_set_real_equal_pythonfmus_one_variable_at_a_time() -> None:
    """The framework's ``get_real``/``set_real`` (one gather, one scatter) against pythonfmu's per-variable loop.

    Two instances of the same FMU class get the same values, one through each path, in varying orders and
    subsets; the outputs must be identical, before and after a step, and a list that is not all inputs (a
    parameter among them) or not all outputs still goes through pythonfmu, type errors included.
    """
    from pythonfmu import Fmi2Slave

    from railcosim.fmus.bogie import Bogie

    batched, reference = Bogie(instance_name="a", resources=None), Bogie(instance_name="b", resources=None)
    for slave in (batched, reference):
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
    inputs, outputs = list(batched._block_position), list(batched._output_position)
    assert len(inputs) == 3 * len(Bogie.INPUTS) and len(outputs) == len(Bogie.OUTPUTS)
    rng = np.random.default_rng(7)
    for trial in range(6):
        chosen = list(rng.permutation(inputs)[: len(inputs) - trial])  # subsets, shuffled
        values = list(rng.normal(size=len(chosen)))
        batched.set_real(chosen, values)
        Fmi2Slave.set_real(reference, chosen, values)
        np.testing.assert_array_equal(batched._input_block, reference._input_block)
        picked = list(rng.permutation(outputs))[: len(outputs) - trial] * 2  # repeats are allowed in FMI
        assert batched.get_real(picked) == Fmi2Slave.get_real(reference, picked)
        for slave in (batched, reference):
            assert slave.do_step(0.01 * trial, 1e-3)
        assert batched.get_real(outputs) == Fmi2Slave.get_real(reference, outputs)
    # companions only: the outputs (which depend on the values, not the rates) are not recomputed
    before = batched._current_outputs()
    batched.set_real([vr for vr, pos in batched._block_position.items() if pos >= len(Bogie.INPUTS)][:2], [1.0, 2.0])
    assert batched._current_outputs() is before
    # anything else is pythonfmu's: a parameter among the inputs, an output among the inputs
    parameter = next(vr for vr, var in batched.vars.items() if var.name == Bogie.PARAMETERS[0].name)
    assert batched._plan("set", inputs[:2] + [parameter]) is None
    with pytest.raises(TypeError, match="not of type Real"):
        batched.get_real([next(vr for vr, var in batched.vars.items() if var.name == "source_guid")])
