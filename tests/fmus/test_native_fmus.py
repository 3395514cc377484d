"""The native (C) FMUs against the pythonfmu FMUs, whose physics is railcosim.physics itself.

Every FMU kind, body kind, circuit mode and excitation is run side by side with the same
parameters and the same inputs, input derivatives included (the pythonfmu FMUs take them as
``*_rate``/``*_rate2`` inputs, the native ones through ``fmi2SetRealInputDerivatives``), and
every output must agree to 1e-12 of its largest magnitude over the run. Then what only the
native FMUs have: directional derivatives (against central differences), FMU state and its
serialisation, no Python in the binary, clear errors (the C hosts that run them: test_c_host.py).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from conftest import DATA, ROOT

from railcosim import physics
from railcosim.fmus.build import BuildStructure, build_fmus
from railcosim.fmus.native import NativeBuildError, build_native_fmus, find_compiler
from railcosim.rates import rate2_name, rate_name

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")

#: Structures the comparisons need: the paper's half vehicle, a beam with two elastic modes,
#: the rigid body (3 modes) with two and four units.
STRUCTURES = {"u2m2": BuildStructure(2, 2), "u2m4": BuildStructure(2, 4), "u2m3": BuildStructure(2, 3),
              "u4m3": BuildStructure(4, 3)}
AGREEMENT = 1e-12  # relative to each output's largest magnitude over the run
STEPS = 600  # per comparison run: 0.54 s simulated, the stiff beam modes through a hundred periods


@pytest.fixture(scope="module")
def built(fmus, tmp_path_factory) -> dict[tuple[str, str], dict[str, Path]]:
    """``{(structure, kind): {kind: path}}`` for "native" and "pythonfmu", built once per module (the
    paper's pythonfmu FMUs are the session's)."""
    out = {}
    for tag, structure in STRUCTURES.items():
        kinds = ("VehicleBody", "Excitation") if tag != "u2m2" else ("VehicleBody", "Bogie", "HarvesterCircuit",
                                                                       "Excitation")
        out[(tag, "native")] = build_native_fmus(tmp_path_factory.mktemp(f"native_{tag}"), structure, kinds)
        out[(tag, "pythonfmu")] = fmus if tag == "u2m2" else build_fmus(tmp_path_factory.mktemp(f"python_{tag}"),
                                                                          structure, kinds)
    return out


class Slave:
    """One FMU instance through fmpy's plain FMI 2.0 API (independent of railcosim.cosim)."""

    def __init__(self, path: Path, name: str = "instance", logger=None) -> None:
        self.model = read_model_description(str(path))
        self.refs = {v.name: v.valueReference for v in self.model.modelVariables}
        self.types = {v.name: v.type for v in self.model.modelVariables}
        self.inputs = [v.name for v in self.model.modelVariables if v.causality == "input"
                       and not v.name.split("[")[0].endswith(("_rate", "_rate2"))]
        self.outputs = [v.name for v in self.model.modelVariables if v.causality == "output"]
        self.native = self.model.coSimulation.canInterpolateInputs
        self.fmu = FMU2Slave(guid=self.model.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.model.coSimulation.modelIdentifier, instanceName=name,
                             fmiCallLogger=None)
        self.messages: list[str] = []
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)

    def set(self, values: dict) -> None:
        for name, value in values.items():
            setter = {"Boolean": self.fmu.setBoolean, "String": self.fmu.setString}.get(self.types[name],
                                                                                         self.fmu.setReal)
            setter([self.refs[name]], [value])

    def initialize(self) -> None:
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set_inputs(self, u: np.ndarray, rate: np.ndarray, rate2: np.ndarray) -> None:
        if not self.inputs:
            return
        refs = [self.refs[n] for n in self.inputs]
        self.fmu.setReal(refs, list(u))
        if self.native:
            self.fmu.setRealInputDerivatives(refs, [1] * len(refs), list(rate))
            self.fmu.setRealInputDerivatives(refs, [2] * len(refs), list(rate2))
        else:
            self.fmu.setReal([self.refs[rate_name(n)] for n in self.inputs] + [self.refs[rate2_name(n)]
                                                                               for n in self.inputs],
                             list(rate) + list(rate2))

    def get(self, names: list[str]) -> np.ndarray:
        return np.array(self.fmu.getReal([self.refs[n] for n in names]))

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _run(path: Path, parameters: dict, steps: int, seed: int = 7) -> tuple[list[str], np.ndarray]:
    """Outputs after every step of a run with smooth random inputs and derivatives, variable steps."""
    slave = Slave(path)
    try:
        slave.set(parameters)
        slave.initialize()
        rng = np.random.default_rng(seed)
        n = len(slave.inputs)
        scale = np.array([1e4 if "force" in name else (1e3 if "aero" in name else 1e-2) for name in slave.inputs])
        t, rows = 0.0, []
        u, rate = np.zeros(n), np.zeros(n)
        for k in range(steps):
            h = 1e-3 if k % 3 else 0.7e-3  # two step sizes: the step-matrix cache is exercised
            rate2 = rng.normal(size=n) * scale * 50.0
            slave.set_inputs(u, rate, rate2)
            slave.fmu.doStep(t, h)
            t += h
            u, rate = u + h * rate + 0.5 * h * h * rate2, rate + h * rate2  # continuous, piecewise-quadratic input
            rows.append(slave.get(slave.outputs))
        return slave.outputs, np.array(rows)
    finally:
        slave.close()


def _modal_file(tmp_path: Path, structure: BuildStructure) -> str:
    """A modal data file holding the beam's modes (with frequencies, so that damping acts)."""
    vehicle = physics.Vehicle(body=physics.BeamBody(elastic_modes=structure.n_modes - 2),
                              units=physics.paper_example().units)
    modal = vehicle.modal
    modes = [{"name": name, "frequency_hz": float(omega / (2 * np.pi)), "modal_mass": float(mass),
              "unit_values": values.tolist(), "aero_load": float(load)}
             for name, omega, mass, values, load in zip(modal.mode_names, modal.angular_frequencies,
                                                        modal.modal_masses, modal.unit_mode_values.T,
                                                        modal.aero_load_shape)]
    path = tmp_path / "modes.json"
    path.write_text(json.dumps({"description": "the beam's modes", "modes": modes}, indent=1))
    return str(path)


def _profiles(tmp_path: Path) -> tuple[str, str]:
    rng = np.random.default_rng(3)
    distance = np.cumsum(rng.uniform(0.5, 2.0, 300)) - 50.0
    track = tmp_path / "track.csv"
    track.write_text("distance_m,height_m\n# a comment line\n"
                     + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(distance, rng.normal(size=300) * 1e-2)))
    time = np.linspace(0.0, 2.0, 40)
    aero = tmp_path / "aero.csv"
    aero.write_text("time_s,intensity_N_per_m\n" + "".join(f"{float(a)!r},{float(b)!r}\n"
                                                           for a, b in zip(time, 1e3 * np.sin(3 * time))))
    return str(track), str(aero)


def _random_track(tmp_path: Path, speed: float = 60.0, components: int = 400, n_units: int = 2
                  ) -> tuple[physics.RandomTrackExcitation, dict]:
    """A random track and the Excitation parameters that carry it (its component table in tmp_path)."""
    from railcosim.fmus.excitation import excitation_parameters

    track = physics.RandomTrackExcitation("german_high", speed=speed, wavelength_min=2.0, components=components,
                                          seed=4, offsets=tuple(7.5 * i for i in range(n_units)))
    vehicle = physics.paper_example() if n_units == 2 else physics.four_unit_vehicle()
    parameters = excitation_parameters(vehicle, physics.Excitation(track=track), table_folder=tmp_path / "tracks")
    return track, {k: v for k, v in parameters.items() if k.startswith(("track_", "train_"))}


CASES = [
    ("u2m2", "Bogie", {}),
    ("u2m2", "Bogie", {"secondary_damping": 2e4, "primary_damping": 0.0, "bogie_mass": 1800.0}),
    ("u2m2", "HarvesterCircuit", {}),
    ("u2m2", "HarvesterCircuit", {"reduced": True}),
    ("u2m2", "HarvesterCircuit", {"inductance": 0.0, "elastance": 50.0}),
    ("u2m2", "HarvesterCircuit", {"inductance": 1.0, "elastance": 100.0}),
    ("u2m2", "VehicleBody", {}),
    ("u2m2", "VehicleBody", {"aero_shape": "uniform", "coil_mass[1]": 40.0, "coil_mass[2]": 60.0, "unit_x[2]": -8.0}),
    ("u2m4", "VehicleBody", {"modal_damping_ratio": 0.02, "coil_mass[1]": 50.0}),
    ("u2m4", "VehicleBody", {"bending_stiffness": 3e9, "unit_x[1]": 10.0}),
    ("u2m4", "VehicleBody", {"body_kind": "file", "modal_damping_ratio": 0.02, "coil_mass[2]": 30.0,
                             "x_centre": -9.3}),
    ("u2m3", "VehicleBody", {}),
    ("u4m3", "VehicleBody", {"pitch_inertia": 9e5, "roll_inertia": 3e4, "coil_mass[3]": 20.0, "aero_shape": "uniform"}),
    ("u2m2", "Excitation", {}),
    ("u2m2", "Excitation", {"train_acceleration": 0.8, "track_wavelength": 25.0, "track_offset[2]": 17.0}),
    ("u2m2", "Excitation", {"track_kind": "none", "aero_kind": "harmonic", "aero_amplitude": 800.0}),
    ("u2m2", "Excitation", {"track_kind": "file", "aero_kind": "file", "aero_scale": 1.5, "train_speed": 40.0}),
    ("u4m3", "Excitation", {"aero_kind": "harmonic", "train_speed": 50.0}),
    ("u2m2", "Excitation", {"track_kind": "random", "aero_kind": "harmonic"}),
    ("u4m3", "Excitation", {"track_kind": "random"}),
]


@pytest.mark.parametrize("tag, kind, parameters", CASES, ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES)])
def test_native_fmus_match_the_pythonfmu_fmus(built, tmp_path, tag: str, kind: str, parameters: dict) -> None:
    parameters = dict(parameters)
    if parameters.get("body_kind") == "file":
        parameters["modal_file"] = _modal_file(tmp_path, STRUCTURES[tag])
    if parameters.get("track_kind") == "file":
        parameters["track_file"], parameters["aero_file"] = _profiles(tmp_path)
    if parameters.get("track_kind") == "random":
        parameters.update(_random_track(tmp_path, n_units=STRUCTURES[tag].n_units)[1])
    names, native = _run(built[(tag, "native")][kind], parameters, STEPS)
    python_names, python = _run(built[(tag, "pythonfmu")][kind], parameters, STEPS)
    assert names == python_names
    magnitude = np.max(np.abs(python), axis=0)
    moving = magnitude > 0.0
    assert moving.sum() >= (1 if parameters.get("track_kind") == "none" else 3), "the run must excite the FMU"
    error = np.max(np.abs(native - python), axis=0)[moving] / magnitude[moving]
    assert np.all(native[:, ~moving] == 0.0)
    assert error.max() <= AGREEMENT, dict(zip(np.array(names)[moving], error))


def test_directional_derivatives_are_the_output_jacobian(built) -> None:
    """fmi2GetDirectionalDerivative against central differences of the outputs, away from rest."""
    for kind, parameters in (("Bogie", {"secondary_damping": 1e4}), ("HarvesterCircuit", {"reduced": True}),
                             ("HarvesterCircuit", {}), ("VehicleBody", {})):
        slave = Slave(built[("u2m2", "native")][kind])
        try:
            slave.set(parameters)
            slave.initialize()
            rng = np.random.default_rng(5)
            n = len(slave.inputs)
            for k in range(20):  # move the state away from rest
                slave.set_inputs(rng.normal(size=n) * 1e2, np.zeros(n), np.zeros(n))
                slave.fmu.doStep(k * 1e-2, 1e-2)
            u = rng.normal(size=n)
            slave.set_inputs(u, np.zeros(n), np.zeros(n))
            inputs = [slave.refs[name] for name in slave.inputs]
            outputs = [slave.refs[name] for name in slave.outputs]
            exact = np.column_stack([slave.fmu.getDirectionalDerivative(outputs, inputs, list(np.eye(n)[j]))
                                     for j in range(n)])
            numeric = np.empty_like(exact)
            for j in range(n):
                delta = 1e-6 * max(1.0, abs(u[j]))
                columns = []
                for sign in (1.0, -1.0):
                    v = u.copy()
                    v[j] += sign * delta
                    slave.fmu.setReal(inputs, list(v))
                    columns.append(slave.get(slave.outputs))
                numeric[:, j] = (columns[0] - columns[1]) / (2 * delta)
            slave.fmu.setReal(inputs, list(u))
            assert np.abs(exact).max() > 0.0
            # central differences of quadratic outputs are exact up to round-off of the outputs
            scale = np.maximum(np.abs(exact).max(axis=1, keepdims=True), 1e-300)
            assert np.max(np.abs(exact - numeric) / scale) < 1e-6, kind
        finally:
            slave.close()


def test_fmu_state_get_set_and_serialisation(built) -> None:
    path = built[("u2m2", "native")]["HarvesterCircuit"]
    first, second = Slave(path, "first"), Slave(path, "second")
    try:
        for slave in (first, second):
            slave.set({"elastance": 10.0})
            slave.initialize()
        first.set_inputs(np.array([0.1, -0.05]), np.array([1.0, 0.0]), np.array([0.0, 3.0]))
        first.fmu.doStep(0.0, 1e-3)
        state = first.fmu.getFMUstate()
        first.fmu.doStep(1e-3, 1e-3)
        after = first.get(first.outputs)
        serialized = first.fmu.serializeFMUstate(state)
        first.fmu.setFMUstate(state)  # roll back and redo: the same result
        first.fmu.doStep(1e-3, 1e-3)
        assert np.array_equal(first.get(first.outputs), after)
        copied = second.fmu.deSerializeFMUstate(serialized)  # into another instance
        second.fmu.setFMUstate(copied)
        second.fmu.doStep(1e-3, 1e-3)
        assert np.array_equal(second.get(second.outputs), after)
        assert after[0] != 0.0
        second.fmu.freeFMUstate(copied)
        first.fmu.freeFMUstate(state)
        with pytest.raises(Exception):  # bytes of another FMU are refused, not read
            second.fmu.deSerializeFMUstate(b"\x00" * len(serialized))
    finally:
        first.close()
        second.close()


def test_bad_parameters_and_inputs_give_clear_messages(built, tmp_path) -> None:
    from railcosim.cosim.fmi import FmuError, FmuInstance

    paths = built[("u2m2", "native")]
    for kind, values, message in [
        ("Bogie", {"bogie_mass": -5.0}, "Bogie 'bad': invalid parameter bogie_mass = -5: must be finite and > 0"),
        ("HarvesterCircuit", {"load_resistance": 0.0, "coil_resistance": 0.0},
         "invalid parameter load_resistance + coil_resistance = 0: must be > 0"),
        ("VehicleBody", {"unit_x[2]": 30.0}, "invalid parameter unit_x[2] = 30: unit lies outside the body"),
        ("VehicleBody", {"body_kind": "rigid"}, "a rigid body has 3 modes (heave, pitch, roll); this FMU was built for 2"),
        ("VehicleBody", {"body_kind": "file", "modal_file": str(tmp_path / "none.json")},
         "invalid parameter modal_file = '" + str(tmp_path / "none.json") + "': No such file or directory"),
        ("Excitation", {"track_wavelength": 0.0}, "invalid parameter track_wavelength = 0: must be finite and > 0"),
        ("Excitation", {"aero_kind": "gust"}, "invalid parameter aero_kind = 'gust': must be 'harmonic', 'file' or 'none'"),
    ]:
        instance = FmuInstance(paths[kind], "bad")
        try:
            instance.set_parameters(values)
            with pytest.raises(FmuError, match="fmi2ExitInitializationMode") as failure:
                instance.initialize(0.0)
            assert any(message in line for line in failure.value.messages), (message, failure.value.messages)
        finally:
            instance.free()
    bad_file = tmp_path / "broken.json"
    for content, message in [("not json", "is not valid JSON"),
                             (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": -1, "unit_values": [1, 1]}]}),
                              "modes[0].modal_mass must be > 0"),
                             (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1, "unit_values": [1]}]}),
                              "modes[0].unit_values must be a list of 2 numbers"),
                             (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1, "unit_values": [1, 1],
                                                     "damping": 2}]}), "unknown key 'damping'"),
                             (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1, "unit_values": [1, 1]}]}),
                              "has 1 modes; this FMU was built for 2")]:
        bad_file.write_text(content)
        instance = FmuInstance(paths["VehicleBody"], "bad")
        try:
            instance.set_parameters({"body_kind": "file", "modal_file": str(bad_file)})
            with pytest.raises(FmuError) as failure:
                instance.initialize(0.0)
            assert any(message in line for line in failure.value.messages), (message, failure.value.messages)
        finally:
            instance.free()
    # a non-finite input: the step is discarded with the input's name, and the instance stays usable
    instance = FmuInstance(paths["Bogie"], "nan")
    try:
        assert not instance.holds_gil  # compiled: called through fmpy's functions, which release the GIL
        instance.initialize(0.0)
        instance.set_real(["em_force"], [float("nan")])
        with pytest.raises(FmuError, match="discard") as failure:
            instance.do_step(0.0, 1e-3)
        assert any("input em_force = nan at t = 0 s is not finite" in line for line in failure.value.messages)
        instance.set_real(["em_force"], [1.0])
        instance.do_step(0.0, 1e-3)
    finally:
        instance.free()


def test_the_binary_needs_no_python(built, tmp_path) -> None:
    for kind, path in built[("u2m2", "native")].items():
        model = read_model_description(str(path))
        assert model.coSimulation.needsExecutionTool is False
        assert model.coSimulation.canInterpolateInputs and model.coSimulation.providesDirectionalDerivative
        assert model.coSimulation.canGetAndSetFMUstate and model.coSimulation.canSerializeFMUstate
        assert validate_fmu(str(path)) == [], kind
        folder = Path(extract(str(path), unzipdir=str(tmp_path / kind)))
        binary = folder / "binaries" / "linux64" / f"{model.coSimulation.modelIdentifier}.so"
        if shutil.which("ldd"):
            linked = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
            assert "python" not in linked.lower(), linked
        assert (folder / "sources" / "fmu.c").is_file() and (folder / "sources" / "config.h").is_file()


def test_the_matrix_exponential_matches_scipy_on_stiff_blocks(tmp_path) -> None:
    """core.c's expm (the step matrices) against scipy.linalg.expm, which the pythonfmu FMUs use.

    The block of a stiff beam mode is far from normal (||A h|| = omega^2 h, spectral radius
    omega h): scaling by the norm alone lost three digits there (2e-12); both are now within
    round-off of an exact (50-digit) reference, 7e-15 of the largest entry.
    """
    from scipy.linalg import expm

    from railcosim.physics.subsystems import BodySubsystem
    probe = tmp_path / "expm_probe"
    subprocess.run([find_compiler(), "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-O2", "-Wall", "-Wextra", "-Werror",
                    "-I", str(ROOT / "fmus" / "native" / "c"), "-o", str(probe),
                    str(DATA / "expm_probe.c"), "-lm"], check=True, capture_output=True)
    vehicle = physics.Vehicle(body=physics.BeamBody(elastic_modes=6, bending_stiffness=3e9),
                              units=physics.paper_example().units)
    body = BodySubsystem(vehicle)
    n, m = body.B.shape
    rng = np.random.default_rng(11)
    for h in (1e-4, 1e-3, 7e-3, 0.05):
        size = n + 3 * m
        block = np.zeros((size, size))
        block[:n, :n], block[:n, n:n + m] = body.A, body.B
        block[n:n + m, n + m:n + 2 * m] = block[n + m:n + 2 * m, n + 2 * m:] = np.eye(m)
        for matrix in (block * h, rng.normal(size=(9, 9)) * 3.0):
            text = f"{matrix.shape[0]}\n" + "\n".join(repr(float(x)) for x in matrix.ravel())
            out = subprocess.run([str(probe)], input=text, capture_output=True, text=True, check=True).stdout
            ours = np.array(out.split(), dtype=float).reshape(matrix.shape)
            reference = expm(matrix)
            for columns in (slice(0, n), slice(n, n + m), slice(n + m, n + 2 * m), slice(n + 2 * m, size)) \
                    if matrix.shape[0] == size else (slice(None),):
                scale = np.abs(reference[:n if matrix.shape[0] == size else None, columns]).max()
                error = np.abs(ours - reference)[:n if matrix.shape[0] == size else None, columns].max() / scale
                assert error < 1e-13, (h, columns, error)


def test_the_sources_compile_on_their_own(built, tmp_path) -> None:
    """An importer on another platform compiles sources/fmu.c alone into a working binary."""
    path = built[("u2m2", "native")]["Bogie"]
    folder = Path(extract(str(path), unzipdir=str(tmp_path / "bogie")))
    binary = tmp_path / "rebuilt.so"
    subprocess.run([find_compiler(), "-shared", "-fPIC", "-O2", "-o", str(binary), "fmu.c", "-lm"],
                   cwd=folder / "sources", check=True, capture_output=True, text=True)
    assert binary.stat().st_size > 0


def test_a_missing_compiler_is_named(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(NativeBuildError, match=r"CC='/nonexistent/cc' is not an executable.*apt install gcc"):
        build_native_fmus(tmp_path, kinds=["Bogie"])
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(NativeBuildError, match=r"no C compiler \(cc, gcc or clang\) on the PATH"):
        build_native_fmus(tmp_path, kinds=["Bogie"])


@pytest.fixture(scope="module")
def system_fmu_dir(tmp_path_factory) -> Path:
    """One FMU folder for the coupled runs (pythonfmu FMUs in it, native ones in its native/)."""
    return tmp_path_factory.mktemp("system_fmus")


@pytest.mark.parametrize("case", ["track", "aero"])
def test_the_coupled_system_runs_the_same_with_either_kind(system_fmu_dir, case: str) -> None:
    """The Sec. 4 system through our master (Gauss-Seidel, p = 2, the main job's algorithm), native
    FMUs (input derivatives) against pythonfmu FMUs (rate companions), 2 s from rest (the start transient
    and the coupling at work)."""
    from railcosim import cosim, fmus

    excitation = physics.Excitation.case_track() if case == "track" else physics.Excitation.case_aero()
    stop = 2.0
    results = {}
    for kind in ("pythonfmu", "native"):
        system = fmus.vehicle_system(physics.paper_example(), excitation, "full",
                                     experiment=cosim.Experiment(0.0, stop, 2e-3), fmu_dir=system_fmu_dir,
                                     fmu_kind=kind)
        results[kind] = cosim.run(system, "gauss-seidel", extrapolation=2)
    native, python = results["native"], results["pythonfmu"]
    assert native.counters.input_derivative_slaves == 5 and native.counters.rate_companion_slaves == 0
    assert python.counters.rate_companion_slaves == 5 and python.counters.input_derivative_slaves == 0
    for name in ("body.displacement[1]", "circuit1.load_power", "bogie2.body_force", "circuit2.current",
                 "body.aero_power" if case == "aero" else "bogie1.track_power"):
        a, b = np.asarray(python.signals[name]), np.asarray(native.signals[name])
        assert np.max(np.abs(a)) > 0.0
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a)), name


@pytest.mark.parametrize("name", ["case1_track", "case2_aero", "four_unit_rigid", "beam_elastic"])
def test_shipped_scenarios_run_with_native_fmus(system_fmu_dir, name: str) -> None:
    """``fmu_kind = "native"`` on the shipped scenarios (every body structure: 2 units 2 modes, 4 units
    rigid, the beam with 4 elastic modes): the first 0.3 s through our master with the scenario's
    algorithm against the in-process slaves (the pythonfmu FMUs' own Python classes, no FMI)."""
    from railcosim import cosim
    from railcosim.harness.runner import scenario_system
    from railcosim.harness.scenario import load_scenario, shipped_scenarios

    scenario = load_scenario(shipped_scenarios()[name], {"fmu_kind": "native"})
    assert scenario.fmu_kind == "native" and scenario.data["fmu_kind"] == "native"
    system = scenario_system(scenario, system_fmu_dir)
    assert all("/native/" in Path(c.fmu).as_posix() for c in system.components)
    short = cosim.SystemDescription(system.components, system.connections,
                                    cosim.Experiment(0.0, 150 * scenario.step, scenario.step))
    native = cosim.run(short, scenario.algorithm, extrapolation=scenario.extrapolation)
    python = cosim.run(short, scenario.algorithm, extrapolation=scenario.extrapolation, slaves="inprocess")
    assert native.counters.input_derivative_slaves == len(system.components) - 1  # all but the excitation
    for signal in ("body.displacement[1]", "circuit1.load_power", "bogie1.body_force"):
        a, b = np.asarray(python.signals[signal]), np.asarray(native.signals[signal])
        assert np.max(np.abs(a)) > 0.0, signal
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(a)), (signal, np.max(np.abs(a - b)) / np.max(np.abs(a)))


# ---------------------------------------------------------------- Newton's Jacobian from directional derivatives

def _interface_jacobians(fmu_dir: Path, model: str, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Newton's two interface Jacobians at the same point (5 steps into the Sec. 4 system, track): from
    the native FMUs' directional derivatives, and from finite differences of the step map."""
    from railcosim import cosim, fmus
    from railcosim.cosim.master import NewtonCoupling

    system = fmus.vehicle_system(physics.paper_example(), physics.Excitation.case_track(), model,
                                 experiment=cosim.Experiment(0.0, 1.0, h), fmu_dir=fmu_dir, fmu_kind="native")
    finite = NewtonCoupling(jacobian="finite-difference")
    simulation = cosim.CoSimulation(system, finite, extrapolation=2)
    simulation.setup()
    try:
        simulation.initialize()
        for k in range(5):
            simulation.advance(k * h, h)
            simulation._accept((k + 1) * h, h)
        coupling, t = simulation.coupling, 5 * h
        directional = NewtonCoupling(jacobian="directional")
        directional.setup(coupling, simulation.counters)
        assert simulation.counters.newton_jacobian == "directional"
        with coupling.checkpoint(t, finite.others) as saved:
            for i in finite.sources:
                coupling.slaves[i].do_step(t, h)
                coupling.pull(i)
            coupling.extrapolate(t)
            by_derivatives = directional._directional_jacobian(coupling, h)
            by_differences = finite._finite_difference_jacobian(coupling, t, h, coupling.end_values(h), saved)
    finally:
        simulation.finish("done")
    return by_derivatives, by_differences


@pytest.mark.parametrize("model", ["full", "reduced"])
def test_the_directional_jacobian_is_the_step_maps_jacobian_as_the_step_vanishes(system_fmu_dir, model: str) -> None:
    """FMI's directional derivatives are the feed-through ``dy/du`` at a communication point; the step
    map's Jacobian adds the state's response over the step, which vanishes with the step (order h).
    So the finite-difference Jacobian must tend to the directional one as h -> 0, and the quasi-Newton
    error factor ``I - J_dir^-1 J_fd`` must shrink like h (a known limit, checked at three steps)."""
    errors, factors = [], []
    for h in (2e-3, 1e-4, 1e-6):
        by_derivatives, by_differences = _interface_jacobians(system_fmu_dir, model, h)
        off_diagonal = by_derivatives + np.eye(len(by_derivatives))
        assert np.count_nonzero(np.abs(off_diagonal) > 1e-3) >= 4  # real feed-through, not just -I
        errors.append(np.max(np.abs(by_differences - by_derivatives)) / np.max(np.abs(by_differences)))
        factor = np.linalg.solve(by_derivatives, by_differences) - np.eye(len(by_derivatives))
        factors.append(max(abs(np.linalg.eigvals(factor))))
    # measured (full / reduced): relative difference 1.3e-2 / 2.0e-4, 8.1e-4 / 5.1e-7, 8.2e-6 / 1.7e-10;
    # error factor 0.083 / 0.026, 4.6e-3 / 1.3e-3, 4.7e-5 / 1.3e-5
    assert errors[0] > errors[1] > 50 * errors[2] and errors[2] < 2e-3
    # from 1e-4 to 1e-6 s the factor falls by the step's ratio, 100 (order h), and from 2e-3 s by at least 10
    assert factors[1] < factors[0] / 10 and 0.005 < factors[2] / factors[1] < 0.02 and factors[2] < 1e-4


def test_newton_takes_directional_derivatives_when_every_fmu_gives_them(system_fmu_dir) -> None:
    """``jacobian = "auto"`` (the default): directional derivatives on the native FMUs, finite differences
    on slaves without them; the counters say which. At the main job's step the directional (partial)
    Jacobian is slow at the first step and the run changes to finite differences; at 2 us it runs whole.
    Either way the result is Newton's fixed point: equal to finite-difference Newton to the tolerance."""
    from railcosim import cosim, fmus

    def run(h: float, steps: int, **options):
        system = fmus.vehicle_system(physics.paper_example(), physics.Excitation.case_track(), "reduced",
                                     experiment=cosim.Experiment(0.0, steps * h, h), fmu_dir=system_fmu_dir,
                                     fmu_kind="native")
        return cosim.run(system, "newton", extrapolation=2, **options)

    for h, steps, used in ((2e-3, 100, "directional, then finite-difference from t = 0 s (slow iteration)"),
                           (2e-6, 100, "directional")):
        auto = run(h, steps)
        finite = run(h, steps, algorithm_options={"jacobian": "finite-difference"})
        assert auto.counters.newton_jacobian == used and auto.counters.directional_jacobians >= 1
        assert finite.counters.newton_jacobian == "finite-difference" and finite.counters.directional_jacobians == 0
        # a Jacobian per step size and history length (2 here), not per step
        assert finite.counters.jacobians == 2
        for name in ("circuit1.load_power", "body.displacement[1]"):
            a, b = np.asarray(finite.signals[name]), np.asarray(auto.signals[name])
            assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), name  # both converged to rtol 1e-10
    inprocess = run(2e-3, 20, slaves="inprocess")
    assert inprocess.counters.newton_jacobian.startswith("finite-difference (no directional derivatives in ")
    assert inprocess.counters.directional_jacobians == 0
    with pytest.raises(ValueError, match="newton jacobian = 'exact': must be one of auto, directional"):
        run(2e-3, 2, algorithm_options={"jacobian": "exact"})


# ---------------------------------------------------------------------------------------------- FMI 3.0


#: The cases run through FMI 3.0 as well: every FMU kind, body kind, circuit mode and excitation kind.
CASES3 = [CASES[i] for i in (0, 3, 4, 6, 10, 12, 13, 16)]
#: What they need built (the FMI 3.0 build of the other structures is the same code).
BUILT3 = {"u2m2": ("VehicleBody", "Bogie", "HarvesterCircuit", "Excitation"), "u2m4": ("VehicleBody",),
          "u4m3": ("VehicleBody", "Excitation")}


@pytest.fixture(scope="module")
def built3(tmp_path_factory) -> dict[str, dict[str, Path]]:
    """The FMI 3.0 native FMUs of :data:`BUILT3`."""
    return {tag: build_native_fmus(tmp_path_factory.mktemp(f"native3_{tag}"), STRUCTURES[tag], kinds, fmi_version=3)
            for tag, kinds in BUILT3.items()}


class Slave3:
    """One FMI 3.0 instance through fmpy's FMU3Slave, addressed with the FMI 2 names (``unit_x[2]``)."""

    def __init__(self, path: Path, name: str = "instance") -> None:
        from fmpy.fmi3 import FMU3Slave

        self.model = read_model_description(str(path))
        self.variables = {v.name: v for v in self.model.modelVariables}
        self.fmu = FMU3Slave(guid=self.model.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.model.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.inputs = [v for v in self.model.modelVariables if v.causality == "input"
                       and not v.name.endswith(("_rate", "_rate2"))]
        self.outputs = [v for v in self.model.modelVariables if v.causality == "output"]

    @staticmethod
    def size(variable) -> int:
        return int(np.prod([int(d.start) for d in variable.dimensions])) if variable.dimensions else 1

    def set(self, values: dict) -> None:
        arrays: dict[str, dict[int, object]] = {}
        for name, value in values.items():
            base, _, index = name.partition("[")
            arrays.setdefault(base, {})[int(index[:-1]) - 1 if index else 0] = value
        for base, elements in arrays.items():
            variable = self.variables[base]
            if variable.type == "Boolean":
                self.fmu.setBoolean([variable.valueReference], [elements[0]])
            elif variable.type == "String":
                self.fmu.setString([variable.valueReference], [elements[0]])
            else:
                current = self.fmu.getFloat64([variable.valueReference], self.size(variable))
                for k, value in elements.items():
                    current[k] = value
                self.fmu.setFloat64([variable.valueReference], current)

    def flat(self, variables) -> list[int]:
        return [v.valueReference for v in variables]

    def set_inputs(self, u, rate, rate2) -> None:
        if not self.inputs:
            return
        for suffix, values in (("", u), ("_rate", rate), ("_rate2", rate2)):
            self.fmu.setFloat64([self.variables[v.name + suffix].valueReference for v in self.inputs], list(values))

    def get_outputs(self) -> np.ndarray:
        return np.array(self.fmu.getFloat64(self.flat(self.outputs), sum(self.size(v) for v in self.outputs)))


def _run3(path: Path, parameters: dict, steps: int, seed: int = 7) -> np.ndarray:
    """As :func:`_run`, through FMI 3.0 (the rates as *_rate / *_rate2 inputs)."""
    slave = Slave3(path)
    try:
        slave.set(parameters)
        slave.fmu.enterInitializationMode(startTime=0.0)
        slave.fmu.exitInitializationMode()
        rng = np.random.default_rng(seed)
        names = [f"{v.name}[{k}]" if v.dimensions else v.name for v in slave.inputs
                 for k in range(1, slave.size(v) + 1)]
        n = len(names)
        scale = np.array([1e4 if "force" in name else (1e3 if "aero" in name else 1e-2) for name in names])
        t, rows = 0.0, []
        u, rate = np.zeros(n), np.zeros(n)
        for k in range(steps):
            h = 1e-3 if k % 3 else 0.7e-3
            rate2 = rng.normal(size=n) * scale * 50.0
            slave.set_inputs(u, rate, rate2)
            slave.fmu.doStep(t, h)
            t += h
            u, rate = u + h * rate + 0.5 * h * h * rate2, rate + h * rate2
            rows.append(slave.get_outputs())
        return np.array(rows)
    finally:
        slave.fmu.terminate()
        slave.fmu.freeInstance()


@pytest.mark.parametrize("tag, kind, parameters", CASES3, ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES3)])
def test_fmi3_fmus_equal_the_fmi2_fmus(built, built3, tmp_path, tag: str, kind: str, parameters: dict) -> None:
    """The same model code behind both APIs: the same inputs give the same outputs, bit for bit."""
    parameters = dict(parameters)
    if parameters.get("body_kind") == "file":
        parameters["modal_file"] = _modal_file(tmp_path, STRUCTURES[tag])
    if parameters.get("track_kind") == "file":
        parameters["track_file"], parameters["aero_file"] = _profiles(tmp_path)
    _, fmi2 = _run(built[(tag, "native")][kind], parameters, 400)
    fmi3 = _run3(built3[tag][kind], parameters, 400)
    assert np.abs(fmi2).max() > 0.0
    assert np.array_equal(fmi2, fmi3)


def test_fmi3_fmus_validate_and_declare_their_arrays(built3) -> None:
    for tag, paths in built3.items():
        for kind, path in paths.items():
            assert validate_fmu(str(path)) == [], (tag, kind)
            model = read_model_description(str(path))
            assert model.fmiVersion == "3.0" and model.coSimulation.needsExecutionTool is False
            assert model.coSimulation.canGetAndSetFMUstate and model.coSimulation.canSerializeFMUstate
            import zipfile
            with zipfile.ZipFile(path) as archive:  # fmpy reads FMI 2's singular name; FMI 3's is plural
                assert 'providesDirectionalDerivatives="true"' in archive.read("modelDescription.xml").decode()
                assert {"sources/fmu.c", "sources/buildDescription.xml"} <= set(archive.namelist())
    body = read_model_description(str(built3["u4m3"]["VehicleBody"]))
    dimensions = {v.name: [int(d.start) for d in v.dimensions] for v in body.modelVariables}
    assert dimensions["unit_force"] == [4] and dimensions["q"] == [3] and dimensions["unit_x"] == [4]
    assert dimensions["unit_force_rate2"] == [4] and dimensions["aero_intensity"] == []


def test_fmi3_directional_derivatives_and_state(built3) -> None:
    slave = Slave3(built3["u2m2"]["HarvesterCircuit"])
    try:
        slave.set({"reduced": True})
        slave.fmu.enterInitializationMode(startTime=0.0)
        slave.fmu.exitInitializationMode()
        slave.set_inputs([0.2, -0.1], [0.0, 0.0], [0.0, 0.0])
        outputs = {v.name: v.valueReference for v in slave.outputs}
        inputs = {v.name: v.valueReference for v in slave.inputs}
        # d(load_power)/d(body_velocity) = 2 R I dI/dU' with I = B l (U' - Z')/(R + r)
        (derivative,) = slave.fmu.getDirectionalDerivative([outputs["load_power"]], [inputs["body_velocity"]], [1.0])
        current = slave.fmu.getFloat64([outputs["current"]])[0]
        defaults = {v.name: v.start for v in read_model_description(str(built3["u2m2"]["HarvesterCircuit"]))
                    .modelVariables if v.causality == "parameter"}
        bl, big_r, small_r = (float(defaults[n]) for n in ("force_factor", "load_resistance", "coil_resistance"))
        assert derivative == pytest.approx(2 * big_r * current * bl / (big_r + small_r), rel=1e-14)
        slave.fmu.doStep(0.0, 1e-3)
        state = slave.fmu.getFMUState()
        data = slave.fmu.serializeFMUState(state)
        slave.fmu.doStep(1e-3, 1e-3)
        after = slave.get_outputs()
        slave.fmu.setFMUState(slave.fmu.deserializeFMUState(data))
        slave.fmu.doStep(1e-3, 1e-3)
        assert np.array_equal(slave.get_outputs(), after)
    finally:
        slave.fmu.terminate()
        slave.fmu.freeInstance()


def test_random_track_excitation_of_both_kinds_follows_physics_over_many_steps(built, tmp_path) -> None:
    """20000 steps of 1 ms (t_n = n h, as the masters form it), a repeated time and a rollback by FMU
    state: both kinds' track outputs against the direct evaluation of the realization."""
    track, parameters = _random_track(tmp_path, speed=250.0 / 3.0, components=2000)
    steps, h = 20_000, 1e-3
    offsets = np.array(track.offsets)
    times = h * np.arange(1, steps + 1)
    exact_h, exact_hdot = track.heights(times, offsets)
    names = [f"track_height[{i}]" for i in (1, 2)] + [f"track_velocity[{i}]" for i in (1, 2)]
    for fmu_kind in ("native", "pythonfmu"):
        slave = Slave(built[("u2m2", fmu_kind)]["Excitation"])
        try:
            slave.set(parameters)
            slave.initialize()
            rows = []
            for n in range(steps):
                if n == 5000:  # a rollback: the state at t_5000, two steps, back, and on
                    state = slave.fmu.getFMUstate()
                    slave.fmu.doStep(n * h, h)
                    slave.fmu.doStep((n + 1) * h, 2 * h)
                    slave.get(names)
                    slave.fmu.setFMUstate(state)
                    slave.fmu.freeFMUstate(state)
                slave.fmu.doStep(n * h, h)
                rows.append(slave.get(names))
                if n % 1000 == 0:
                    assert np.array_equal(slave.get(names), rows[-1])  # the same time again: the same values
        finally:
            slave.close()
        rows = np.array(rows)
        error_h = np.abs(rows[:, :2] - exact_h).max() / track.realization.rms
        error_hdot = np.abs(rows[:, 2:] - exact_hdot).max() / np.sqrt(np.mean(exact_hdot ** 2))
        # measured (native, pythonfmu): see docs/random-track.md; both about 1e-13 .. 1e-12 at t <= 20 s
        assert error_h < 1e-12 and error_hdot < 2e-12, (fmu_kind, error_h, error_hdot)
