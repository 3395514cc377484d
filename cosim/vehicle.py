"""The railway vehicle as a system of FMUs: physics parameters -> FMU instances and connections.

:func:`vehicle_system` wires, for a :class:`~railcosim.physics.Vehicle` and an
:class:`~railcosim.physics.Excitation`, one ``VehicleBody``, one ``Excitation`` and per unit I
a ``Bogie`` (``bogieI``) and a ``HarvesterCircuit`` (``circuitI``)::

    excitation.aero_intensity      -> body.aero_intensity
    excitation.track_height[I]     -> bogieI.track_height      (and track_velocity)
    bogieI.body_force              -> body.unit_force[I]
    body.displacement[I]           -> bogieI.body_displacement (and velocity -> body_velocity)
    circuitI.em_force              -> bogieI.em_force
    body.velocity[I]               -> circuitI.body_velocity
    bogieI.velocity                -> circuitI.bogie_velocity

``model = "reduced"`` sets every circuit's ``reduced`` parameter (Eq. 2-21); ``"full"`` keeps
the inductance and capacitance dynamics (Eq. 2-17). :func:`ensure_fmus` builds the FMUs a
vehicle needs when they are missing or were built from other sources.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..fmus.build import DEFAULT_OUT, BuildStructure, build_fmus, package_root
from ..fmus.framework import compute_source_token, fmu_guid
from ..physics.excitation import AeroExcitation, Excitation, PressureHistory, TrackExcitation, TrackProfile, \
    unit_offsets
from ..physics.parameters import BeamBody, FileModalBody, RigidBody, Vehicle
from .system import Component, Connection, Experiment, SystemDescription

__all__ = ["vehicle_system", "ensure_fmus", "structure_of"]


def structure_of(vehicle: Vehicle) -> BuildStructure:
    """The FMU build structure (units, modes) a vehicle needs."""
    return BuildStructure(n_units=vehicle.n_units, n_modes=vehicle.n_modes)


def ensure_fmus(structure: BuildStructure, fmu_dir: str | Path = DEFAULT_OUT) -> dict[str, Path]:
    """Paths of the FMUs for ``structure`` in ``fmu_dir``, (re)built if missing or stale."""
    from fmpy import read_model_description

    fmu_dir = Path(fmu_dir)
    token = compute_source_token(package_root())
    kinds = ("VehicleBody", "Bogie", "HarvesterCircuit", "Excitation")
    paths = {kind: fmu_dir / structure.file_name(kind) for kind in kinds}
    stale = []
    for kind, path in paths.items():
        try:
            current = path.is_file() and read_model_description(str(path)).guid == fmu_guid(kind, structure.tag(kind),
                                                                                             token)
        except Exception:  # unreadable: rebuild
            current = False
        if not current:
            stale.append(kind)
    if stale:
        build_fmus(fmu_dir, structure, kinds=stale)
    return paths


def _body_parameters(vehicle: Vehicle) -> dict[str, Any]:
    body = vehicle.body
    p: dict[str, Any] = {}
    if isinstance(body, BeamBody):
        p.update(body_kind="beam", mass=body.mass, length=body.length, aero_shape=body.aero_shape,
                 bending_stiffness=body.bending_stiffness or 0.0, first_elastic_frequency=body.first_elastic_frequency)
    elif isinstance(body, RigidBody):
        p.update(body_kind="rigid", mass=body.mass, length=body.length, width=body.width, aero_shape=body.aero_shape,
                 pitch_inertia=body.pitch_inertia or 0.0, roll_inertia=body.roll_inertia or 0.0)
    elif isinstance(body, FileModalBody):
        p.update(body_kind="file", modal_file=str(Path(body.path).resolve()), length=body.length)
    for i, unit in enumerate(vehicle.units, start=1):
        p[f"unit_x[{i}]"], p[f"unit_y[{i}]"], p[f"coil_mass[{i}]"] = unit.x, unit.y, unit.coil_mass
    return p


def _excitation_parameters(vehicle: Vehicle, excitation: Excitation) -> dict[str, Any]:
    p: dict[str, Any] = {"track_kind": "none", "aero_kind": "none"}
    track = excitation.track
    if track is not None:
        offsets = unit_offsets(vehicle, track.offsets)
        for i, offset in enumerate(offsets, start=1):
            p[f"track_offset[{i}]"] = float(offset)
        p.update(train_speed=track.speed, train_acceleration=track.acceleration)
        if isinstance(track, TrackExcitation):
            p.update(track_kind="harmonic", track_amplitude=track.amplitude, track_wavelength=track.wavelength)
        elif isinstance(track, TrackProfile):
            p.update(track_kind="file", track_file=str(Path(track.path).resolve()))
    aero = excitation.aero
    if isinstance(aero, AeroExcitation):
        p.update(aero_kind="harmonic", aero_amplitude=aero.amplitude, aero_angular_frequency=aero.angular_frequency)
    elif isinstance(aero, PressureHistory):
        p.update(aero_kind="file", aero_file=str(Path(aero.path).resolve()), aero_scale=aero.scale)
    return p


def vehicle_system(vehicle: Vehicle, excitation: Excitation, model: str = "full", *,
                   experiment: Experiment | None = None, fmu_dir: str | Path = DEFAULT_OUT,
                   build: bool = True) -> SystemDescription:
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
        Where the FMUs are (built there when ``build`` and missing or stale).
    """
    if model not in ("full", "reduced"):
        from ..physics.errors import ParameterError
        raise ParameterError("model", model, "must be 'full' or 'reduced'")
    structure = structure_of(vehicle)
    paths = ensure_fmus(structure, fmu_dir) if build else \
        {k: Path(fmu_dir) / structure.file_name(k) for k in ("VehicleBody", "Bogie", "HarvesterCircuit", "Excitation")}
    components = [Component("excitation", str(paths["Excitation"]), _excitation_parameters(vehicle, excitation)),
                  Component("body", str(paths["VehicleBody"]), _body_parameters(vehicle))]
    connections = [Connection("excitation.aero_intensity", "body.aero_intensity")]
    for i, unit in enumerate(vehicle.units, start=1):
        components.append(Component(f"bogie{i}", str(paths["Bogie"]), {
            "bogie_mass": unit.bogie_mass, "primary_stiffness": unit.primary_stiffness,
            "primary_damping": unit.primary_damping, "secondary_stiffness": unit.secondary_stiffness,
            "secondary_damping": unit.secondary_damping}))
    for i, unit in enumerate(vehicle.units, start=1):
        components.append(Component(f"circuit{i}", str(paths["HarvesterCircuit"]), {
            "force_factor": unit.force_factor, "load_resistance": unit.load_resistance,
            "coil_resistance": unit.coil_resistance, "inductance": unit.inductance,
            "elastance": 0.0 if math.isinf(unit.capacitance) else 1.0 / unit.capacitance,
            "reduced": model == "reduced"}))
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
