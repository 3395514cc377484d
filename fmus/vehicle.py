"""The railway vehicle as a system of railcosim FMUs, both ways.

:func:`vehicle_system` wires the FMUs of a :class:`~railcosim.physics.Vehicle` under an
:class:`~railcosim.physics.Excitation` into a system description, building them when missing or
stale (:func:`ensure_fmus`); :func:`vehicle_from_system` reads the physics back from a system's
parameter values, and :func:`physics_signals` maps a run's signals to
:class:`railcosim.physics.Signals`. This is where the railway meets the generic master; it is not
bundled into the FMUs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

from ..cosim.system import Component, Connection, Experiment, SystemDescription
from ..physics.errors import ParameterError
from ..physics.excitation import Excitation
from ..physics.parameters import SuspensionUnit, Vehicle
from ..physics.assembly import assemble
from ..physics.energy import Signals
from ..physics.response import SampledResponse
from .body import ACCELERATION_POINTS, body_from_parameters, body_parameters, unit_fields_from_body
from .bogie import bogie_parameters, unit_fields_from_bogie
from .build import DEFAULT_OUT, FMU_KINDS, BuildStructure, build_fmus, package_root
from .circuit import circuit_parameters, is_reduced, unit_fields_from_circuit
from .excitation import excitation_from_parameters, excitation_parameters
from .framework import compute_source_token, fmu_guid

__all__ = ["vehicle_system", "vehicle_from_system", "physics_signals", "response_of", "ensure_fmus", "stale_fmus", "fmu_builder", "structure_of",
           "PHYSICS_SIGNALS", "FMU_BUILD_KINDS", "fmu_folder", "ON_REQUEST_OUTPUTS", "acceleration_signals",
           "default_record", "summary_power_outputs"]

#: How the FMUs are made: "pythonfmu" (the physics in Python, pythonfmu's binary) or "native"
#: (compiled C, no Python at run time; railcosim.fmus.native).
FMU_BUILD_KINDS = ("pythonfmu", "native")


def fmu_folder(fmu_dir: str | Path, fmu_kind: str = "pythonfmu") -> Path:
    """Where the FMUs of ``fmu_kind`` live under ``fmu_dir``: the folder itself, or its ``native/`` subfolder
    (the two kinds share file names, ``Bogie.fmu``, so they never share a folder)."""
    if fmu_kind not in FMU_BUILD_KINDS:
        raise ParameterError("fmu_kind", fmu_kind, f"must be one of {', '.join(FMU_BUILD_KINDS)}")
    return Path(fmu_dir) / "native" if fmu_kind == "native" else Path(fmu_dir)


def structure_of(vehicle: Vehicle) -> BuildStructure:
    """The FMU build structure (units, modes) a vehicle needs."""
    return BuildStructure(n_units=vehicle.n_units, n_modes=vehicle.n_modes)


def fmu_builder(fmu_kind: str = "pythonfmu") -> Callable[..., dict[str, Path]]:
    """The builder of FMUs of ``fmu_kind``: ``build(folder, structure, kinds=[...], **options) -> {kind: path}``."""
    if fmu_kind == "native":
        from .native.build import build_native_fmus

        return build_native_fmus
    return build_fmus


def stale_fmus(structure: BuildStructure, fmu_dir: str | Path = DEFAULT_OUT, fmu_kind: str = "pythonfmu") -> list[str]:
    """The kinds of FMU (:data:`~railcosim.fmus.build.FMU_KINDS`) missing or stale under ``fmu_dir``.

    The GUIDs derive from the sources, for either kind: a file whose GUID is not the one the
    current sources give (or that cannot be read) is stale.
    """
    from fmpy import read_model_description

    folder = fmu_folder(fmu_dir, fmu_kind)
    if fmu_kind == "native":
        from .native.build import native_guid, native_source_token

        native_token = native_source_token()
        expected = {kind: native_guid(kind, structure, native_token) for kind in FMU_KINDS}
    else:
        token = compute_source_token(package_root())
        expected = {kind: fmu_guid(kind, structure.tag(kind), token) for kind in FMU_KINDS}
    stale = []
    for kind in FMU_KINDS:
        path = folder / structure.file_name(kind)
        try:
            current = path.is_file() and read_model_description(str(path)).guid == expected[kind]
        except Exception:  # unreadable: rebuild
            current = False
        if not current:
            stale.append(kind)
    return stale


def ensure_fmus(structure: BuildStructure, fmu_dir: str | Path = DEFAULT_OUT, fmu_kind: str = "pythonfmu",
                build: Callable[..., object] | None = None) -> dict[str, Path]:
    """Paths of the FMUs for ``structure`` under ``fmu_dir`` (:func:`fmu_folder`), (re)built if missing or stale.

    Parameters
    ----------
    build : callable, optional
        Called as ``build(folder, structure, kinds=[...])`` for the stale kinds (default:
        :func:`fmu_builder` of ``fmu_kind``); the command line passes one that reports progress.
    """
    folder = fmu_folder(fmu_dir, fmu_kind)
    stale = stale_fmus(structure, fmu_dir, fmu_kind)
    if stale:
        (build or fmu_builder(fmu_kind))(folder, structure, kinds=stale)
    return {kind: folder / structure.file_name(kind) for kind in FMU_KINDS}


def vehicle_system(vehicle: Vehicle, excitation: Excitation, model: str = "full", *,
                   experiment: Experiment | None = None, fmu_dir: str | Path = DEFAULT_OUT,
                   build: bool = True, fmu_kind: str = "pythonfmu",
                   points: Mapping[str, float] | None = None) -> SystemDescription:
    """The system description of ``vehicle`` under ``excitation`` as FMUs.

    Parameters
    ----------
    vehicle, excitation
        The physics.
    model : str
        ``"full"`` (Eq. 2-17 circuits) or ``"reduced"`` (Eq. 2-21).
    experiment : Experiment, optional
        Start, stop, step (default 0 to 1 s, 1 ms).
    fmu_dir : path
        Where the FMUs are (built there when ``build`` and missing or stale); native ones in
        its ``native/`` subfolder (:func:`fmu_folder`).
    build : bool
        Build missing or stale FMUs.
    fmu_kind : str
        ``"pythonfmu"`` (default) or ``"native"`` (:data:`FMU_BUILD_KINDS`): the same variables
        and physics either way.
    points : mapping of str -> float, optional
        Where the body's acceleration outputs are (:func:`~railcosim.fmus.body.body_parameters`;
        names among ``front``, ``centre``, ``rear``, positions ``x`` in m).

    A random track (:class:`~railcosim.physics.random_track.RandomTrackExcitation`) is handed to the
    Excitation FMU as a component table file in ``fmu_dir/tracks/`` (:func:`excitation_parameters`).

    Notes
    -----
    One ``VehicleBody`` (``body``), one ``Excitation`` (``excitation``) and per unit I a ``Bogie``
    (``bogieI``) and a ``HarvesterCircuit`` (``circuitI``), connected so::

        excitation.aero_intensity      -> body.aero_intensity
        excitation.track_height[I]     -> bogieI.track_height      (and track_velocity)
        bogieI.body_force              -> body.unit_force[I]
        body.displacement[I]           -> bogieI.body_displacement (and velocity -> body_velocity)
        circuitI.em_force              -> bogieI.em_force
        body.velocity[I]               -> circuitI.body_velocity
        bogieI.velocity                -> circuitI.bogie_velocity

    ``model = "reduced"`` sets every circuit's ``reduced`` parameter (Eq. 2-21); ``"full"`` keeps
    the inductance and capacitance dynamics (Eq. 2-17).
    """
    if model not in ("full", "reduced"):
        raise ParameterError("model", model, "must be 'full' or 'reduced'")
    structure = structure_of(vehicle)
    paths = ensure_fmus(structure, fmu_dir, fmu_kind) if build else \
        {k: fmu_folder(fmu_dir, fmu_kind) / structure.file_name(k) for k in FMU_KINDS}
    # a random track's component table goes to tracks/ beside the FMUs (content-addressed, shared by both kinds)
    components = [Component("excitation", str(paths["Excitation"]),
                            excitation_parameters(vehicle, excitation, table_folder=Path(fmu_dir) / "tracks")),
                  Component("body", str(paths["VehicleBody"]), body_parameters(vehicle, points))]
    connections = [Connection("excitation.aero_intensity", "body.aero_intensity")]
    for i, unit in enumerate(vehicle.units, start=1):
        components.append(Component(f"bogie{i}", str(paths["Bogie"]), bogie_parameters(unit)))
    for i, unit in enumerate(vehicle.units, start=1):
        components.append(Component(f"circuit{i}", str(paths["HarvesterCircuit"]), circuit_parameters(unit, model)))
    for i in range(1, vehicle.n_units + 1):
        connections += [
            Connection(f"excitation.track_height[{i}]", f"bogie{i}.track_height"),
            Connection(f"excitation.track_velocity[{i}]", f"bogie{i}.track_velocity"),
            Connection(f"bogie{i}.body_force", f"body.unit_force[{i}]"),
            Connection(f"body.displacement[{i}]", f"bogie{i}.body_displacement"),
            Connection(f"body.velocity[{i}]", f"bogie{i}.body_velocity"),
            Connection(f"circuit{i}.em_force", f"bogie{i}.em_force"),
            Connection(f"body.velocity[{i}]", f"circuit{i}.body_velocity"),
            Connection(f"bogie{i}.velocity", f"circuit{i}.bogie_velocity"),
        ]
    return SystemDescription(tuple(components), tuple(connections), experiment or Experiment())


def _parameter_values(system: SystemDescription, name: str) -> dict[str, object]:
    """Start values of an instance's FMU parameters, overridden by the component's values."""
    from ..cosim.fmi import FmuModel

    component = next((c for c in system.components if c.name == name), None)
    if component is None:
        raise ParameterError("system", name, "is not an instance of this system (not a railcosim vehicle system)")
    model = FmuModel.open(component.fmu)
    values = {}
    for variable in model.model_description.modelVariables:
        if variable.causality == "parameter" and variable.start is not None:
            start = variable.start
            values[variable.name] = {"Real": float, "Boolean": lambda s: str(s).lower() in ("true", "1"),
                                     "String": str}.get(variable.type, str)(start)
    values.update(component.parameters)
    return values


def vehicle_from_system(system: SystemDescription) -> tuple[Vehicle, Excitation, str]:
    """The physics of a system of railcosim FMUs wired as :func:`vehicle_system` wires it (an SSP
    edited in another tool, say).

    Returns the vehicle, the excitation and the model (``"full"`` or ``"reduced"``), read from
    the FMUs' start values and the components' parameter values.

    Raises
    ------
    ParameterError
        If an instance is missing, the circuits mix models, or a value is invalid.
    """
    body_values = _parameter_values(system, "body")
    n_units = sum(1 for c in system.components if c.name.startswith("bogie"))
    from ..cosim.fmi import FmuModel

    body_model = FmuModel.open(next(c.fmu for c in system.components if c.name == "body"))
    n_modes = sum(1 for v in body_model.model_description.modelVariables if v.name.startswith("modal_force["))
    body_fields = unit_fields_from_body(body_values, n_units)
    units, models = [], set()
    for i in range(1, n_units + 1):
        circuit = _parameter_values(system, f"circuit{i}")
        models.add("reduced" if is_reduced(circuit) else "full")
        units.append(SuspensionUnit(**body_fields[i - 1], **unit_fields_from_bogie(_parameter_values(system, f"bogie{i}")),
                                    **unit_fields_from_circuit(circuit)))
    if len(models) != 1:
        raise ParameterError("circuit.reduced", sorted(models), "all circuits must use the same model")
    vehicle = Vehicle(body=body_from_parameters(body_values, n_modes), units=tuple(units))
    excitation, _ = excitation_from_parameters(_parameter_values(system, "excitation"), n_units)
    return vehicle, excitation, models.pop()


#: Outputs, per FMU model name, that a run records only when asked (``record.signals``), not by default:
#: the body's accelerations came after the shipped scenarios, whose ``signals.csv`` keep their columns.
ON_REQUEST_OUTPUTS = {"VehicleBody": tuple(f"acceleration_{name}" for name in ACCELERATION_POINTS)}


def acceleration_signals(points: tuple[str, ...] | list[str] = ACCELERATION_POINTS, instance: str = "body") -> list[str]:
    """The recorded names of the body's accelerations at ``points`` (m/s**2): ``["body.acceleration_front", ...]``.

    Add them to a run's recorded signals (they are :data:`ON_REQUEST_OUTPUTS`, not recorded by default).

    Raises
    ------
    ParameterError
        For a point the body FMU does not have (it has :data:`~railcosim.fmus.body.ACCELERATION_POINTS`).
    """
    for name in points:
        if name not in ACCELERATION_POINTS:
            raise ParameterError("points", name, f"the body FMU has the points {', '.join(ACCELERATION_POINTS)}")
    return [f"{instance}.acceleration_{name}" for name in points]


def default_record(system: SystemDescription) -> list[str] | None:
    """What a run of ``system`` records when no signals are named: every Real output but :data:`ON_REQUEST_OUTPUTS`.

    ``None`` (record every output, :func:`railcosim.cosim.run`'s default) when the system has none of
    them; otherwise every output in the coupling's order (instances in order, outputs in model
    description order) without them, so the columns are those recorded before they existed.
    """
    from ..cosim.fmi import FmuModel
    from ..cosim.slaves.protocol import real_outputs

    names, excluded = [], False
    for component in system.components:
        model = FmuModel.open(component.fmu)
        skip = ON_REQUEST_OUTPUTS.get(model.model_description.modelName, ())
        for output in real_outputs(model):
            if output in skip:
                excluded = True
            else:
                names.append(f"{component.name}.{output}")
    return names if excluded else None


def summary_power_outputs(instances: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """The FMU outputs whose sums are the instantaneous powers a run's summary averages (names only, not checked).

    ``P_in``: ``body.aero_power`` plus every ``bogieI.track_power``; ``P_load``, ``P_coil``: every
    ``circuitI.load_power``, ``circuitI.coil_power`` (W; Eq. 2-23, the same sums
    :func:`railcosim.physics.energy.power_flows` forms from the signals). Empty for
    ``instances`` (the FMU instance names of a system) that are not :func:`vehicle_system`'s
    (no ``body`` and ``bogie1``).
    """
    instances = set(instances)
    if "body" not in instances or "bogie1" not in instances:
        return {}
    units = range(1, 1 + sum(1 for name in instances if name.startswith("bogie") and name[5:].isdigit()))
    return {"P_in": ("body.aero_power", *(f"bogie{i}.track_power" for i in units)),
            "P_load": tuple(f"circuit{i}.load_power" for i in units if f"circuit{i}" in instances),
            "P_coil": tuple(f"circuit{i}.coil_power" for i in units if f"circuit{i}" in instances)}


#: The recorded signals :func:`physics_signals` reads, per unit I and mode j.
PHYSICS_SIGNALS = ("body.q[j]", "body.qdot[j]", "bogieI.displacement", "bogieI.velocity", "circuitI.current",
                   "circuitI.charge", "excitation.aero_intensity", "excitation.track_height[I]",
                   "excitation.track_velocity[I]")


def physics_signals(signals: Mapping[str, np.ndarray], vehicle: Vehicle, model: str) -> Signals:
    """The physical signals (:class:`railcosim.physics.Signals`) of a run of :func:`vehicle_system`'s system.

    The paper's quantities are computed from them (:mod:`railcosim.physics.response`).

    Raises
    ------
    KeyError
        Naming the first signal of :data:`PHYSICS_SIGNALS` that was not recorded.
    """
    n, modes = vehicle.n_units, range(1, vehicle.n_modes + 1)
    units = range(1, n + 1)

    def column(names: list[str]) -> np.ndarray:
        return np.column_stack([np.asarray(signals[name], dtype=float) for name in names])

    inputs = column(["excitation.aero_intensity"] + [f"excitation.track_height[{i}]" for i in units]
                    + [f"excitation.track_velocity[{i}]" for i in units])
    return Signals(q=column([f"body.q[{j}]" for j in modes]), qdot=column([f"body.qdot[{j}]" for j in modes]),
                   z=column([f"bogie{i}.displacement" for i in units]),
                   zdot=column([f"bogie{i}.velocity" for i in units]),
                   charge=column([f"circuit{i}.charge" for i in units]) if model == "full" else None,
                   current=column([f"circuit{i}.current" for i in units]), inputs=inputs)


def response_of(result: object, vehicle: Vehicle | None = None, model: str | None = None,
                system: SystemDescription | None = None) -> SampledResponse:
    """A co-simulation result of :func:`vehicle_system`'s system as a :class:`railcosim.physics.Response`.

    Parameters
    ----------
    result : railcosim.cosim.CosimResult
        Its ``time`` and ``signals`` (which must hold :data:`PHYSICS_SIGNALS`).
    vehicle, model : optional
        The physics it was built from; without them they are read back from ``system``
        (:func:`vehicle_from_system`).

    Raises
    ------
    KeyError
        Naming a signal the summary needs that was not recorded.
    """
    if vehicle is None or model is None:
        if system is None:
            raise ParameterError("system", None, "give the vehicle and the model, or the system to read them from")
        vehicle, _, model = vehicle_from_system(system)
    return SampledResponse(assemble(vehicle, model), result.time, physics_signals(result.signals, vehicle, model),
                           "cosim")
