"""The ``VehicleBody`` FMU (one per vehicle) and its parameter map, both directions.

* :func:`vehicle_body_class`: the FMU class for a number of units and body modes (fixed at
  build time: FMI variables are static), physics from
  :class:`railcosim.physics.subsystems.BodySubsystem` (modal body, Eq. 2-11, carrying the coils).
* :func:`body_parameters`: physics -> FMU parameters (a :class:`~railcosim.physics.Vehicle`).
* :func:`body_from_parameters` and :func:`unit_fields_from_body`: FMU parameters -> the body
  and the unit fields it holds (positions, coil masses).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..physics.errors import ParameterError
from ..physics.random_response import measurement_points
from ..physics.parameters import PAPER_FIRST_ELASTIC_HZ, BeamBody, FileModalBody, RigidBody, SuspensionUnit, \
    Vehicle
from ..physics.subsystems import BodySubsystem
from .common import NOMINALS, default_unit_positions, one_based, renamed, structure_name
from .framework import RailcosimSlave, Variable

__all__ = ["vehicle_body_class", "body_parameters", "body_from_parameters", "unit_fields_from_body",
           "ACCELERATION_POINTS", "points_from_parameters"]

#: The body FMU's acceleration points: output ``acceleration_<p>`` (m/s**2) at parameter ``x_<p>`` (m).
ACCELERATION_POINTS = ("front", "centre", "rear")


def body_parameters(vehicle: Vehicle, points: Mapping[str, float] | None = None) -> dict[str, Any]:
    """FMU parameter values of a vehicle's body and of the unit data it holds (positions, coil masses).

    ``points`` (name -> ``x`` in m, names among :data:`ACCELERATION_POINTS`) place the acceleration
    outputs (parameters ``x_front``, ``x_centre``, ``x_rear``); a point not given is placed by
    :func:`railcosim.physics.random_response.measurement_points` (above the front-most unit, at
    ``x = 0``, above the rear-most unit).

    Raises
    ------
    ParameterError
        Naming ``points`` for a point name the FMU does not have, ``points.<name>`` for a bad position.
    """
    placed = measurement_points(vehicle)
    if points is not None:
        unknown = [name for name in points if name not in ACCELERATION_POINTS] if isinstance(points, Mapping) else []
        if unknown:
            raise ParameterError("points", unknown[0], f"the body FMU has the points {', '.join(ACCELERATION_POINTS)}")
        placed.update(measurement_points(vehicle, points))
    body = vehicle.body
    p: dict[str, Any] = {}
    if isinstance(body, BeamBody):
        p.update(body_kind="beam", mass=body.mass, length=body.length, aero_shape=body.aero_shape,
                 bending_stiffness=body.bending_stiffness or 0.0, first_elastic_frequency=body.first_elastic_frequency,
                 modal_damping_ratio=body.modal_damping_ratio)
    elif isinstance(body, RigidBody):
        p.update(body_kind="rigid", mass=body.mass, length=body.length, width=body.width, aero_shape=body.aero_shape,
                 pitch_inertia=body.pitch_inertia or 0.0, roll_inertia=body.roll_inertia or 0.0)
    elif isinstance(body, FileModalBody):
        p.update(body_kind="file", modal_file=str(Path(body.path).resolve()), length=body.length,
                 modal_damping_ratio=body.modal_damping_ratio)
    for i, unit in enumerate(vehicle.units, start=1):
        p[f"unit_x[{i}]"], p[f"unit_y[{i}]"], p[f"coil_mass[{i}]"] = unit.x, unit.y, unit.coil_mass
    for name in ACCELERATION_POINTS:
        p[f"x_{name}"] = placed[name]
    return p


def points_from_parameters(values: Mapping[str, Any]) -> dict[str, float]:
    """The acceleration points (name -> ``x`` in m) from VehicleBody parameter values ``x_front``, ..."""
    return {name: values[f"x_{name}"] for name in ACCELERATION_POINTS}


def body_from_parameters(values: Mapping[str, Any], n_modes: int) -> BeamBody | RigidBody | FileModalBody:
    """The physics body from VehicleBody parameter values (``n_modes``: the FMU's build).

    Raises
    ------
    ParameterError
        Naming the FMU parameter (``body_kind``, ``mass``, ...).
    """
    p = values.get
    kind = p("body_kind")
    if kind == "beam":
        if n_modes < 2:
            raise ParameterError("body_kind", kind, f"a beam has at least 2 modes; this FMU has {n_modes}")
        return BeamBody(mass=p("mass"), length=p("length"), elastic_modes=n_modes - 2,
                        bending_stiffness=p("bending_stiffness") or None,
                        first_elastic_frequency=p("first_elastic_frequency"), aero_shape=p("aero_shape"),
                        modal_damping_ratio=p("modal_damping_ratio", 0.0))
    if kind == "rigid":
        if n_modes != 3:
            raise ParameterError("body_kind", kind, f"a rigid body has 3 modes (heave, pitch, roll); this FMU was "
                                 f"built for {n_modes} (build it with --modes 3)")
        if p("modal_damping_ratio", 0.0) != 0.0:
            raise ParameterError("modal_damping_ratio", p("modal_damping_ratio"),
                                 "must be 0 for a rigid body (it has no elastic modes to damp)")
        return RigidBody(mass=p("mass"), length=p("length"), width=p("width"),
                         pitch_inertia=p("pitch_inertia") or None, roll_inertia=p("roll_inertia") or None,
                         aero_shape=p("aero_shape"))
    if kind == "file":
        return FileModalBody(path=p("modal_file"), length=p("length"),
                             modal_damping_ratio=p("modal_damping_ratio", 0.0))
    raise ParameterError("body_kind", kind, "must be 'beam', 'rigid' or 'file'")


def unit_fields_from_body(values: Mapping[str, Any], n_units: int) -> list[dict[str, Any]]:
    """Per unit, the ``SuspensionUnit`` fields held by the body: ``x``, ``y``, ``coil_mass``."""
    return [{"x": values[f"unit_x[{i}]"], "y": values[f"unit_y[{i}]"], "coil_mass": values[f"coil_mass[{i}]"]}
            for i in range(1, n_units + 1)]


class _VehicleBodyBase(RailcosimSlave):
    """Vehicle body: modal body (beam, rigid or file modal data) carrying the units' coils (Eq. 2-11)."""

    N_UNITS = 2
    N_MODES = 2

    def build_model(self) -> BodySubsystem:
        """The body subsystem from the parameters; the mode count must match the build."""
        values = self.parameters()
        body = body_from_parameters(values, self.N_MODES)
        units = []
        for i, fields in enumerate(unit_fields_from_body(values, self.N_UNITS), start=1):
            try:
                units.append(SuspensionUnit(**fields))
            except ParameterError as error:
                raise renamed(error, {"x": f"unit_x[{i}]", "y": f"unit_y[{i}]", "coil_mass": f"coil_mass[{i}]"}) \
                    from None
        try:
            vehicle = Vehicle(body=body, units=tuple(units))
        except ParameterError as error:
            raise renamed(error, {r"units\[(\d+)\]\.x": one_based("unit_x"), r"units\[(\d+)\]\.y": one_based("unit_y"),
                                  r"body\.modal_file.*": "modal_file"}) from None
        if vehicle.n_modes != self.N_MODES:
            raise ParameterError("modal_file", values.get("modal_file"),
                                 f"has {vehicle.n_modes} modes; this FMU was built for {self.N_MODES}")
        try:
            return BodySubsystem(vehicle, points_from_parameters(values))
        except ParameterError as error:  # points.front(.x) -> x_front
            raise renamed(error, {r"points\.(\w+)(\.x)?": r"x_\1"}) from None


def vehicle_body_class(n_units: int = 2, n_modes: int = 2) -> type[RailcosimSlave]:
    """The ``VehicleBody`` FMU class for ``n_units`` units and ``n_modes`` body modes."""
    positions = default_unit_positions(n_units)
    parameters = [
        Variable("body_kind", None, "'beam' (free-free beam, Eq. 4-1..4-3), 'rigid' (heave, pitch, roll, "
                 "Eq. 2-14) or 'file' (modal data file)", "rigid" if n_modes == 3 else "beam"),
        Variable("mass", "kg", "M: body mass", 19000.0),
        Variable("length", "m", "L: body length", 22.0),
        Variable("width", "m", "b: body width (rigid body)", 3.0),
        Variable("pitch_inertia", "kg.m2", "J_pitch (rigid body; 0: uniform body M L^2/12)", 0.0),
        Variable("roll_inertia", "kg.m2", "J_roll (rigid body; 0: uniform body M b^2/12)", 0.0),
        Variable("bending_stiffness", "N.m2", "EJ (beam; 0: from first_elastic_frequency)", 0.0),
        Variable("first_elastic_frequency", "Hz", "first elastic beam mode when EJ = 0", PAPER_FIRST_ELASTIC_HZ),
        Variable("aero_shape", None, "aerodynamic line-load shape: 'linear' (x/L + 1/2) or 'uniform'", "linear"),
        Variable("modal_file", None, "modal data JSON file (body_kind = 'file')", ""),
        Variable("modal_damping_ratio", "1", "zeta: damping ratio of every elastic mode (beam, file; modal damping "
                 "2 zeta omega_n M_n, Eq. 2-11 extended; 0 <= zeta < 1; rigid modes get none)", 0.0),
    ]
    for i, (x, y) in enumerate(positions, start=1):
        parameters += [Variable(f"unit_x[{i}]", "m", f"X_{i}: longitudinal position of unit {i}", x),
                       Variable(f"unit_y[{i}]", "m", f"lateral position of unit {i}", y),
                       Variable(f"coil_mass[{i}]", "kg", f"m_c: coil mass of unit {i}, carried by the body", 0.0)]
    # the acceleration points' defaults: measurement_points for the default unit positions
    xs = [x for x, _ in positions]
    defaults = {"front": max(xs), "centre": 0.0, "rear": min(xs)}
    where = {"front": "above the front-most unit", "centre": "mid-car", "rear": "above the rear-most unit"}
    parameters += [Variable(f"x_{name}", "m", f"x of the acceleration point '{name}' (default {where[name]}; "
                            "a body from a modal file: at a unit)", defaults[name]) for name in ACCELERATION_POINTS]
    inputs = tuple(Variable(f"unit_force[{i}]", "N", f"F_{i}: force unit {i} applies to the body "
                            "(positive pulling it down)", 0.0) for i in range(1, n_units + 1))
    inputs += (Variable("aero_intensity", "N/m", "w: aerodynamic line-load intensity (times the load shape)", 0.0),)
    inputs += tuple(Variable(f"modal_force[{j}]", "N", f"modal load on mode {j}, given directly", 0.0)
                    for j in range(1, n_modes + 1))
    units = range(1, n_units + 1)
    modes = range(1, n_modes + 1)
    # Same order as physics.subsystems.BodySubsystem.output_names (checked by the tests).
    # The unit of a modal coordinate depends on the mode normalisation (U = Phi q): m for dimensionless
    # mode shapes (the beam's, a modal file's with modal_mass in kg), m kg^(1/2) for mass-normalised ones
    # (the rigid body's), which FMI's integer base-unit exponents cannot state; the FMU is one for both,
    # so it declares the beam's m (the paper's normalisation) and its description says the other.
    outputs = [Variable(f"displacement[{i}]", "m", f"U_{i}: body displacement at unit {i}", nominal=NOMINALS["m"])
               for i in units]
    outputs += [Variable(f"velocity[{i}]", "m/s", f"U'_{i}: body velocity at unit {i}", nominal=NOMINALS["m/s"])
                for i in units]
    outputs += [Variable(f"q[{j}]", "m", f"q_{j}: modal coordinate {j} (m for dimensionless mode shapes as the "
                         "beam's; m kg^(1/2) for mass-normalised modes, e.g. the rigid body's)") for j in modes]
    outputs += [Variable(f"qdot[{j}]", "m/s", f"q'_{j}: modal velocity {j} (m/s for dimensionless mode shapes as "
                         "the beam's; m kg^(1/2)/s for mass-normalised modes)") for j in modes]
    outputs += [Variable("kinetic_energy", "J", "q'^T (M + m_c) q' / 2: body kinetic energy", nominal=1.0),
                Variable("potential_energy", "J", "q^T Lambda q / 2: elastic energy of the body modes", nominal=1.0),
                Variable("aero_power", "W", "q'^T (S w + modal_force): power of the aerodynamic load",
                         depends_on=("aero_intensity",) + tuple(f"modal_force[{j}]" for j in modes), nominal=1.0)]
    # after the existing outputs (their order is kept): a_p = Phi(x_p) q'', with
    # q'' from the equation of motion at the current inputs, hence direct feedthrough from all of them
    outputs += [Variable(f"acceleration_{name}", "m/s2", f"a_{name}: vertical body acceleration at x_{name} "
                         "(positive like the displacements)", depends_on=tuple(v.name for v in inputs),
                         nominal=NOMINALS["m/s2"]) for name in ACCELERATION_POINTS]
    attributes = {"N_UNITS": n_units, "N_MODES": n_modes, "STRUCTURE": structure_name(n_units, n_modes),
                  "PARAMETERS": tuple(parameters), "INPUTS": inputs, "OUTPUTS": tuple(outputs),
                  "__doc__": _VehicleBodyBase.__doc__, "__module__": __name__}
    return type("VehicleBody", (_VehicleBodyBase,), attributes)
