"""The four railcosim FMUs: declarations and the physics each one builds.

* :class:`Bogie` (one instance per unit): :class:`physics.subsystems.BogieSubsystem`.
* :class:`HarvesterCircuit` (one per unit): :class:`physics.subsystems.CircuitSubsystem`,
  full L/R/r/Chat dynamics or, with ``reduced = true``, the algebraic Eq. 2-6/2-7 circuit.
* ``VehicleBody`` (one per vehicle), made for a given number of units and modes by
  :func:`vehicle_body_class`: :class:`physics.subsystems.BodySubsystem`.
* ``Excitation`` (one per vehicle), made for a number of units by :func:`excitation_class`:
  Case I track and Case II aerodynamic load, or profiles from files, as outputs.

FMI variables are fixed when an FMU is built, so the number of units and modes is part of
the build (the structure string such as ``"u2m2"`` enters the GUID); everything else is a
parameter. Array indices in names are 1-based (``unit_force[1]`` is the front unit ``X_1``).

Capacitance is given as ``elastance = 1/Chat`` (1/F): 0 means no series capacitor
(``Chat = inf``), which a finite XML start value can express and ``inf`` cannot.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from ..physics.errors import ParameterError
from ..physics.excitation import AeroExcitation, Excitation, PressureHistory, TrackExcitation, TrackProfile
from ..physics.parameters import PAPER_CE, PAPER_FIRST_ELASTIC_HZ, BeamBody, FileModalBody, RigidBody, \
    SuspensionUnit, Vehicle
from ..physics.subsystems import BodySubsystem, BogieSubsystem, CircuitSubsystem, ExcitationSource
from .framework import RailcosimSlave, Variable

__all__ = ["Bogie", "HarvesterCircuit", "vehicle_body_class", "excitation_class", "default_unit_positions",
           "structure_name"]

_DEFAULT_UNIT = SuspensionUnit()


def structure_name(n_units: int, n_modes: int | None = None) -> str:
    """``"u2m2"``-style tag of a build structure."""
    return f"u{n_units}" + ("" if n_modes is None else f"m{n_modes}")


def default_unit_positions(n_units: int) -> list[tuple[float, float]]:
    """Default ``(x, y)`` of the units: the paper's layouts for 2 and 4 units, else evenly spaced."""
    a = 9.3
    if n_units == 2:
        return [(a, 0.0), (-a, 0.0)]
    if n_units == 4:
        return [(a, 1.0), (a, -1.0), (-a, 1.0), (-a, -1.0)]
    if n_units == 1:
        return [(0.0, 0.0)]
    return [(float(x), 0.0) for x in np.linspace(a, -a, n_units)]


def _renamed(error: ParameterError, mapping: dict[str, Any]) -> ParameterError:
    """The same error with the physics field path replaced by the FMU parameter name.

    ``mapping`` maps a regular expression matching the whole physics field to the FMU name,
    or to a function of the match (for 0-based physics indices that become 1-based).
    """
    field = error.field
    for pattern, replacement in mapping.items():
        match = re.fullmatch(pattern, field)
        if match:
            field = replacement(match) if callable(replacement) else match.expand(replacement)
            break
    return ParameterError(field, error.value, error.reason)


def _one_based(name: str):
    """Replacement turning the 0-based index in group 1 into ``name[index + 1]``."""
    return lambda match: f"{name}[{int(match[1]) + 1}]"


#: Typical magnitudes per unit in the Sec. 4 example (FMI ``nominal``: the floor of a signal's
#: scale in error control, so that signals starting from zero get a sensible absolute tolerance).
NOMINALS = {"m": 1e-2, "m/s": 1e-2, "N": 1e4, "N/m": 1e3, "W": 1.0, "J": 1.0, "A": 0.1, "V": 1.0, "C": 1e-3}


def _unit_outputs(pairs: list[tuple[str, str, str, tuple[str, ...]]]) -> tuple[Variable, ...]:
    return tuple(Variable(name, unit, description, depends_on=depends, nominal=NOMINALS.get(unit))
                 for name, unit, description, depends in pairs)


class Bogie(RailcosimSlave):
    """Bogie of one suspension unit: bogie mass on primary (k, c) and secondary (K, C) suspension (Eq. 2-15)."""

    STRUCTURE = "unit"
    PARAMETERS = (
        Variable("bogie_mass", "kg", "m_I + m_I^b: bogie and magnet mass", _DEFAULT_UNIT.bogie_mass),
        Variable("primary_stiffness", "N/m", "k_I: bogie to track", _DEFAULT_UNIT.primary_stiffness),
        Variable("primary_damping", "N.s/m", "c_I: bogie to track", _DEFAULT_UNIT.primary_damping),
        Variable("secondary_stiffness", "N/m", "K_I: body to bogie", _DEFAULT_UNIT.secondary_stiffness),
        Variable("secondary_damping", "N.s/m", "C_I: mechanical damper body to bogie", _DEFAULT_UNIT.secondary_damping),
    )
    INPUTS = (
        Variable("body_displacement", "m", "U_I: body displacement at the unit point", 0.0),
        Variable("body_velocity", "m/s", "U'_I: body velocity at the unit point", 0.0),
        Variable("em_force", "N", "Fem_I = B l I: electromagnetic force of the harvester", 0.0),
        Variable("track_height", "m", "h_I: track height under the wheel", 0.0),
        Variable("track_velocity", "m/s", "h'_I: rate of the track height along the path", 0.0),
    )
    OUTPUTS = _unit_outputs([
        ("displacement", "m", "Z_I: bogie displacement", ()),
        ("velocity", "m/s", "Z'_I: bogie velocity", ()),
        ("body_force", "N", "F_I = K (U - Z) + C (U' - Z') + Fem: force on the body, positive pulling it down",
         ("body_displacement", "body_velocity", "em_force")),
        ("track_power", "W", "Z' (k h + c h'): power delivered by the track excitation", ("track_height", "track_velocity")),
        ("kinetic_energy", "J", "m Z'^2 / 2", ()),
        ("potential_energy", "J", "K (U - Z)^2 / 2 + k Z^2 / 2", ("body_displacement",)),
        ("damper_power", "W", "C (U' - Z')^2 + c Z'^2: power dissipated by the dampers", ("body_velocity",)),
    ])

    def build_model(self) -> BogieSubsystem:
        """The bogie subsystem from the parameters."""
        unit = SuspensionUnit(**{v.name: self.parameter(v.name) for v in self.PARAMETERS})
        return BogieSubsystem(unit)


class HarvesterCircuit(RailcosimSlave):
    """Harvester circuit of one unit: coil (B l, r, L) in series with load R and capacitor (Eq. 2-5, 2-16); reduced: Eq. 2-6."""

    STRUCTURE = "unit"
    PARAMETERS = (
        Variable("force_factor", "N/A", "B_I l_I: EMF per velocity (V s/m) and force per current (N/A)",
                 math.sqrt(PAPER_CE * _DEFAULT_UNIT.total_resistance)),
        Variable("load_resistance", "ohm", "R_I: energy collector", _DEFAULT_UNIT.load_resistance),
        Variable("coil_resistance", "ohm", "r_I: coil resistance", _DEFAULT_UNIT.coil_resistance),
        Variable("inductance", "H", "L_I: coil inductance (0: current algebraic)", _DEFAULT_UNIT.inductance),
        Variable("elastance", "1/F", "1/Chat_I: inverse series capacitance (0: no capacitor, Chat = inf)", 0.0),
        Variable("reduced", None, "true: reduced model I = B l (U' - Z')/(R + r) (Eq. 2-6), algebraic", False),
    )
    INPUTS = (
        Variable("body_velocity", "m/s", "U'_I: body velocity at the unit point (coil)", 0.0),
        Variable("bogie_velocity", "m/s", "Z'_I: bogie velocity (magnet)", 0.0),
    )
    # The model structure is static while `reduced` is a parameter: outputs that are algebraic in
    # the reduced mode (or with L = 0) declare the velocities, which FMI 2.0 allows ("may depend").
    _VELOCITIES = ("body_velocity", "bogie_velocity")
    OUTPUTS = _unit_outputs([
        ("current", "A", "I_I: coil current", _VELOCITIES),
        ("em_force", "N", "Fem_I = B l I: force on the magnet (bogie), reaction on the coil (body)", _VELOCITIES),
        ("emf", "V", "e_I = B l (U' - Z'): induced voltage", _VELOCITIES),
        ("capacitor_voltage", "V", "Q / Chat", ()),
        ("charge", "C", "Q_I: charge through the circuit", ()),
        ("load_power", "W", "R I^2: harvested power", _VELOCITIES),
        ("coil_power", "W", "r I^2: power lost in the coil", _VELOCITIES),
        ("magnetic_energy", "J", "L I^2 / 2", _VELOCITIES),
        ("capacitor_energy", "J", "Q^2 / (2 Chat)", ()),
    ])

    def build_model(self) -> CircuitSubsystem:
        """The circuit subsystem from the parameters."""
        elastance = self.parameter("elastance")
        if not (isinstance(elastance, float) and math.isfinite(elastance) and elastance >= 0.0):
            raise ParameterError("elastance", elastance, "must be finite and >= 0 (1/Chat; 0 means no capacitor)")
        try:
            unit = SuspensionUnit(force_factor=self.parameter("force_factor"),
                                  load_resistance=self.parameter("load_resistance"),
                                  coil_resistance=self.parameter("coil_resistance"),
                                  inductance=self.parameter("inductance"),
                                  capacitance=math.inf if elastance == 0.0 else 1.0 / elastance)
        except ParameterError as error:
            raise _renamed(error, {"capacitance": "elastance"}) from None
        return CircuitSubsystem(unit, reduced=bool(self.parameter("reduced")))


class _VehicleBodyBase(RailcosimSlave):
    """Vehicle body: modal body (beam, rigid or file modal data) carrying the units' coils (Eq. 2-11)."""

    N_UNITS = 2
    N_MODES = 2

    def build_model(self) -> BodySubsystem:
        """The body subsystem from the parameters; the mode count must match the build."""
        p = self.parameter
        kind = p("body_kind")
        if kind == "beam":
            if self.N_MODES < 2:
                raise ParameterError("body_kind", kind, f"a beam has at least 2 modes; this FMU has {self.N_MODES}")
            body: Any = BeamBody(mass=p("mass"), length=p("length"), elastic_modes=self.N_MODES - 2,
                                 bending_stiffness=p("bending_stiffness") or None,
                                 first_elastic_frequency=p("first_elastic_frequency"), aero_shape=p("aero_shape"))
        elif kind == "rigid":
            if self.N_MODES != 3:
                raise ParameterError("body_kind", kind,
                                     f"a rigid body has 3 modes (heave, pitch, roll); this FMU was built for "
                                     f"{self.N_MODES} (build it with --modes 3)")
            body = RigidBody(mass=p("mass"), length=p("length"), width=p("width"),
                             pitch_inertia=p("pitch_inertia") or None, roll_inertia=p("roll_inertia") or None,
                             aero_shape=p("aero_shape"))
        elif kind == "file":
            body = FileModalBody(path=p("modal_file"), length=p("length"))
        else:
            raise ParameterError("body_kind", kind, "must be 'beam', 'rigid' or 'file'")
        units = []
        for i in range(1, self.N_UNITS + 1):
            try:
                units.append(SuspensionUnit(x=p(f"unit_x[{i}]"), y=p(f"unit_y[{i}]"), coil_mass=p(f"coil_mass[{i}]")))
            except ParameterError as error:
                raise _renamed(error, {"x": f"unit_x[{i}]", "y": f"unit_y[{i}]", "coil_mass": f"coil_mass[{i}]"}) from None
        try:
            vehicle = Vehicle(body=body, units=tuple(units))
        except ParameterError as error:
            raise _renamed(error, {r"units\[(\d+)\]\.x": _one_based("unit_x"),
                                   r"units\[(\d+)\]\.y": _one_based("unit_y"),
                                   r"body\.modal_file.*": "modal_file"}) from None
        if vehicle.n_modes != self.N_MODES:
            raise ParameterError("modal_file", p("modal_file"),
                                 f"has {vehicle.n_modes} modes; this FMU was built for {self.N_MODES}")
        return BodySubsystem(vehicle)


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
    ]
    for i, (x, y) in enumerate(positions, start=1):
        parameters += [Variable(f"unit_x[{i}]", "m", f"X_{i}: longitudinal position of unit {i}", x),
                       Variable(f"unit_y[{i}]", "m", f"lateral position of unit {i}", y),
                       Variable(f"coil_mass[{i}]", "kg", f"m_c: coil mass of unit {i}, carried by the body", 0.0)]
    inputs = tuple(Variable(f"unit_force[{i}]", "N", f"F_{i}: force unit {i} applies to the body "
                            "(positive pulling it down)", 0.0) for i in range(1, n_units + 1))
    inputs += (Variable("aero_intensity", "N/m", "w: aerodynamic line-load intensity (times the load shape)", 0.0),)
    inputs += tuple(Variable(f"modal_force[{j}]", "N", f"modal load on mode {j}, given directly", 0.0)
                    for j in range(1, n_modes + 1))
    units = range(1, n_units + 1)
    modes = range(1, n_modes + 1)
    # Same order as physics.subsystems.BodySubsystem.output_names (checked by the tests);
    # modal coordinates carry no unit: it depends on the mode normalisation (m for the beam).
    outputs = [Variable(f"displacement[{i}]", "m", f"U_{i}: body displacement at unit {i}", nominal=NOMINALS["m"])
               for i in units]
    outputs += [Variable(f"velocity[{i}]", "m/s", f"U'_{i}: body velocity at unit {i}", nominal=NOMINALS["m/s"])
                for i in units]
    outputs += [Variable(f"q[{j}]", None, f"q_{j}: modal coordinate {j}") for j in modes]
    outputs += [Variable(f"qdot[{j}]", None, f"q'_{j}: modal velocity {j}") for j in modes]
    outputs += [Variable("kinetic_energy", "J", "q'^T (M + m_c) q' / 2: body kinetic energy", nominal=1.0),
                Variable("potential_energy", "J", "q^T Lambda q / 2: elastic energy of the body modes", nominal=1.0),
                Variable("aero_power", "W", "q'^T (S w + modal_force): power of the aerodynamic load",
                         depends_on=("aero_intensity",) + tuple(f"modal_force[{j}]" for j in modes), nominal=1.0)]
    attributes = {"N_UNITS": n_units, "N_MODES": n_modes, "STRUCTURE": structure_name(n_units, n_modes),
                  "PARAMETERS": tuple(parameters), "INPUTS": inputs, "OUTPUTS": tuple(outputs),
                  "__doc__": _VehicleBodyBase.__doc__, "__module__": __name__}
    return type("VehicleBody", (_VehicleBodyBase,), attributes)


class _ExcitationBase(RailcosimSlave):
    """Excitation source: Case I track (Eq. 4-4, 4-5) and Case II aerodynamic load (Eq. 4-6, 4-7), or file profiles."""

    N_UNITS = 2

    def build_model(self) -> ExcitationSource:
        """The excitation source from the parameters."""
        p = self.parameter
        offsets = tuple(p(f"track_offset[{i}]") for i in range(1, self.N_UNITS + 1))
        parts: dict[str, Any] = {}
        track_names = {"amplitude": "track_amplitude", "wavelength": "track_wavelength", "speed": "train_speed",
                       "acceleration": "train_acceleration", "path": "track_file",
                       r"offsets\[(\d+)\]": _one_based("track_offset")}
        try:
            kind = p("track_kind")
            if kind == "harmonic":
                parts["track"] = TrackExcitation(amplitude=p("track_amplitude"), wavelength=p("track_wavelength"),
                                                 speed=p("train_speed"), acceleration=p("train_acceleration"),
                                                 offsets=offsets)
            elif kind == "file":
                parts["track"] = TrackProfile(path=p("track_file"), speed=p("train_speed"),
                                              acceleration=p("train_acceleration"), offsets=offsets)
            elif kind != "none":
                raise ParameterError("track_kind", kind, "must be 'harmonic', 'file' or 'none'")
        except ParameterError as error:
            raise _renamed(error, track_names) from None
        aero_names = {"amplitude": "aero_amplitude", "angular_frequency": "aero_angular_frequency",
                      "path": "aero_file", "scale": "aero_scale"}
        try:
            kind = p("aero_kind")
            if kind == "harmonic":
                parts["aero"] = AeroExcitation(amplitude=p("aero_amplitude"),
                                               angular_frequency=p("aero_angular_frequency"))
            elif kind == "file":
                parts["aero"] = PressureHistory(path=p("aero_file"), scale=p("aero_scale"))
            elif kind != "none":
                raise ParameterError("aero_kind", kind, "must be 'harmonic', 'file' or 'none'")
        except ParameterError as error:
            raise _renamed(error, aero_names) from None
        try:
            return ExcitationSource(Excitation(**parts), offsets)
        except ParameterError as error:
            raise _renamed(error, {r"excitation\.track\.offsets\[(\d+)\]": _one_based("track_offset")}) from None

    def compute_outputs(self) -> np.ndarray:
        """The excitation at the current communication point."""
        return self._model.outputs(self._time)


def excitation_class(n_units: int = 2) -> type[RailcosimSlave]:
    """The ``Excitation`` FMU class for ``n_units`` units."""
    x = [position[0] for position in default_unit_positions(n_units)]
    parameters = [
        Variable("track_kind", None, "'harmonic' (Eq. 4-4, 4-5), 'file' (track_file) or 'none'", "harmonic"),
        Variable("track_amplitude", "m", "A: track amplitude", 1.0),
        Variable("track_wavelength", "m", "lambda: track wavelength", 1000.0),
        Variable("train_speed", "m/s", "V (or V_0 when accelerating)", 250.0 / 3.0),
        Variable("train_acceleration", "m/s2", "train acceleration (0: constant speed)", 0.0),
        Variable("track_file", None, "CSV track profile distance_m,height_m (track_kind = 'file')", ""),
    ]
    parameters += [Variable(f"track_offset[{i}]", "m", f"d_{i}: distance of unit {i} behind the leading unit",
                            max(x) - xi) for i, xi in enumerate(x, start=1)]
    parameters += [
        Variable("aero_kind", None, "'harmonic' (Eq. 4-6, 4-7), 'file' (aero_file) or 'none'", "none"),
        Variable("aero_amplitude", "N/m", "beta: aerodynamic load intensity amplitude", 1000.0),
        Variable("aero_angular_frequency", "rad/s", "W_2: aerodynamic load frequency", math.pi / 4.0),
        Variable("aero_file", None, "CSV load history time_s,intensity_N_per_m (aero_kind = 'file')", ""),
        Variable("aero_scale", "1", "factor on the aero_file values", 1.0),
    ]
    outputs = [Variable("aero_intensity", "N/m", "w: aerodynamic line-load intensity", nominal=NOMINALS["N/m"])]
    outputs += [Variable(f"track_height[{i}]", "m", f"h_{i}: track height under unit {i}", nominal=NOMINALS["m"])
                for i in range(1, n_units + 1)]
    outputs += [Variable(f"track_velocity[{i}]", "m/s", f"h'_{i}: track height rate under unit {i}",
                         nominal=NOMINALS["m/s"]) for i in range(1, n_units + 1)]
    attributes = {"N_UNITS": n_units, "STRUCTURE": structure_name(n_units), "PARAMETERS": tuple(parameters),
                  "INPUTS": (), "OUTPUTS": tuple(outputs), "__doc__": _ExcitationBase.__doc__, "__module__": __name__}
    return type("Excitation", (_ExcitationBase,), attributes)
