"""Scenarios: a validated :class:`Scenario` built from a TOML file, parsed data or the defaults.

:func:`load_scenario` merges the file, the overrides and the defaults, builds the vehicle and
the excitation through the physics and checks the master, record and duration keys, each
message naming the key; the file format is in its docstring.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from railcosim import physics
from railcosim.physics import ParameterError
from railcosim.cosim.summaryscales import DEFAULT_MEAN_FLOOR
from railcosim.physics.run_length import (MAX_AUTO_PERIODS, MAX_SETTLING_TIME, SETTLING_DECAY, auto_periods,
                                          settling_time)

from .overrides import merge, parse_overrides
from .random_track import POINTS, acceleration_signal, is_random_track, random_track_step
from .scenario_file import (SCENARIO_DIR, ScenarioError, check_integers, check_name, expect, known_keys, one_of,
                            positive, read_scenario_file, shipped_scenarios, shown, tables)

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_overrides", "SCENARIO_DIR", "shipped_scenarios",
           "PRESETS", "summary_signals", "check_name", "TOP_KEYS", "MASTER_KEYS", "RECORD_KEYS"]

#: The keys a scenario may have: at the top level, in ``[master]`` and in ``[record]``.
TOP_KEYS = {"name", "description", "preset", "model", "fmu_kind", "periods", "duration", "vehicle", "excitation",
            "master", "record"}
MASTER_KEYS = {"algorithm", "extrapolation", "step", "step_control", "rtol", "atol", "options", "error_signals",
               "energy_correction", "mean_floor"}
RECORD_KEYS = {"signals", "interval", "points"}
#: The unit key that replaces the other one (``harvesting_coefficient`` derives ``force_factor``).
_ALTERNATIVE_UNIT_KEYS = {"harvesting_coefficient": "force_factor", "force_factor": "harvesting_coefficient"}


#: Vehicle presets as ``physics.Vehicle.from_dict`` data.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"body": {"kind": "beam"}, "units": [{"x": 9.3}, {"x": -9.3}]},
    # 2 % structural damping on the elastic modes (a typical car-body value): without it they decay only through
    # the suspension, far too slowly to reach a steady state.
    "beam_elastic": {"body": {"kind": "beam", "elastic_modes": 4, "modal_damping_ratio": 0.02},
                     "units": [{"x": 9.3}, {"x": -9.3}]},
    "four_unit": {"body": {"kind": "rigid"},
                  "units": [{"x": 9.3, "y": 1.0}, {"x": 9.3, "y": -1.0}, {"x": -9.3, "y": 1.0}, {"x": -9.3, "y": -1.0}]},
}


def _check_unit_defaults(vehicle_data: Mapping[str, Any], origin: str) -> None:
    """Refuse a ``unit_defaults`` key that every unit sets itself: it would be ignored without a word.

    ``origin`` says where the units come from (``vehicle.units`` or the preset), for the message.
    """
    defaults, units = vehicle_data.get("unit_defaults"), vehicle_data.get("units")
    if not isinstance(defaults, Mapping) or not isinstance(units, list) or not units \
            or not all(isinstance(unit, Mapping) for unit in units):
        return  # the physics names the malformed part
    for key, value in defaults.items():
        alternative = _ALTERNATIVE_UNIT_KEYS.get(key)
        if all(key in unit or alternative in unit for unit in units):
            given = ", ".join(repr(unit.get(key, unit.get(alternative))) for unit in units)
            raise ScenarioError(f"vehicle.unit_defaults.{key} = {shown(value)}: ignored, because every unit of "
                                f"{origin} sets its own {key if all(key in u for u in units) else alternative} "
                                f"({given}); set it per unit in vehicle.units instead")


def summary_signals(vehicle: physics.Vehicle) -> list[str]:
    """The recorded signals a run's summary reads, for this vehicle.

    :data:`railcosim.fmus.vehicle.PHYSICS_SIGNALS` with ``I`` (units) and ``j`` (modes)
    expanded: a ``record.signals`` list must hold them all.
    """
    from railcosim.fmus.vehicle import PHYSICS_SIGNALS

    names: list[str] = []
    for template in PHYSICS_SIGNALS:
        per_unit = [template.replace("I", str(i)) for i in range(1, vehicle.n_units + 1)] if "I" in template \
            else [template]
        for name in per_unit:
            names += [name.replace("[j]", f"[{j}]") for j in range(1, vehicle.n_modes + 1)] if "[j]" in name \
                else [name]
    return names


def _signals(record: Mapping[str, Any], vehicle: physics.Vehicle, excitation: physics.Excitation) -> list[str]:
    """``record.signals``: ``instance.variable`` names, each once, holding what the summary needs (or empty)."""
    signals = expect(list, "record.signals", record.get("signals", []))
    for index, name in enumerate(signals):
        instance, dot, variable = name.partition(".") if isinstance(name, str) else ("", "", "")
        if not (instance and dot and variable):
            raise ScenarioError(f"record.signals[{index}] = {shown(name)}: must be an output name "
                                "'instance.variable', e.g. 'body.q[1]'")
        if name in signals[:index]:
            raise ScenarioError(f"record.signals[{index}] = {name!r}: listed twice")
    needed = summary_signals(vehicle)
    if is_random_track(excitation):  # the comfort figures read the body's accelerations
        needed += [acceleration_signal(point) for point in POINTS]
    missing = [name for name in needed if name not in signals] if signals else []
    if missing:
        raise ScenarioError(f"record.signals: the summary needs {', '.join(missing)} too (add them, or leave "
                            "record.signals empty to record every output)")
    return signals


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format).

    Attributes
    ----------
    name, description : str
    data : dict
        The resolved scenario (defaults, file and overrides merged): it determines the run id.
    vehicle : physics.Vehicle
    excitation : physics.Excitation
    model : str
    start, stop, step : float
        Experiment in s.
    algorithm : str
    extrapolation : int
    step_control : str
    tolerances : tuple of float
        ``(rtol, atol)`` of the step control.
    options : dict
        Algorithm options.
    record : tuple of str
        Signals to record (empty: all).
    record_interval : float or None
        Seconds between recorded rows (``record.interval``; ``None``: every step).
    energy_correction : bool
        ``master.energy_correction``: offset the coupled inputs by their integrated mismatch
        (:class:`railcosim.cosim.EnergyCorrection`; not with held inputs).
    error_signals : tuple of str or None
        ``master.error_signals``: the outputs whose error step control bounds (``None``: the default set).
    mean_floor : float
        ``master.mean_floor``: under Richardson step control a summary mean below this fraction of
        its integrand's peak is not held to the tolerance (and the run says so).
    fmu_kind : str
        ``fmu_kind``: ``"pythonfmu"`` (default) or ``"native"`` (compiled C FMUs, the same variables
        and physics; :func:`railcosim.fmus.vehicle_system`).
    points : dict of str -> float or None
        ``record.points``: where the body's accelerations are measured (front, centre, rear -> ``x``
        in m); ``None``: the default places (above the outer units and at ``x = 0``).
    """

    name: str
    description: str
    data: dict[str, Any]
    vehicle: physics.Vehicle
    excitation: physics.Excitation
    model: str
    start: float
    stop: float
    step: float
    algorithm: str
    extrapolation: int
    step_control: str
    tolerances: tuple[float, float]
    options: dict[str, Any]
    record: tuple[str, ...]
    record_interval: float | None = None
    error_signals: tuple[str, ...] | None = None
    energy_correction: bool = False
    fmu_kind: str = "pythonfmu"
    points: dict[str, float] | None = None
    mean_floor: float = DEFAULT_MEAN_FLOOR

    @property
    def period(self) -> float | None:
        """Excitation period in s (``None`` if not a single harmonic)."""
        return self.excitation.period

    @property
    def run_id(self) -> str:
        """12 hex digits derived from the resolved scenario: same inputs, same id."""
        text = json.dumps(self.data, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def harvesting_coefficients(self) -> list[float]:
        """``Ce`` of every unit, N s/m."""
        return [unit.harvesting_coefficient for unit in self.vehicle.units]

    @property
    def case(self) -> str:
        """``"track"``, ``"aero"``, ``"track+aero"`` or ``"none"``."""
        parts = [name for name in ("track", "aero") if getattr(self.excitation, name) is not None]
        return "+".join(parts) or "none"


def load_scenario(source: str | Path | dict[str, Any] | None = None, overrides: dict[str, Any] | None = None,
                  name: str | None = None) -> Scenario:
    """Read, merge and validate a scenario.

    Parameters
    ----------
    source : path, dict or None
        A TOML file, already-parsed data, or ``None`` for the paper's defaults.
    overrides : dict, optional
        Nested overrides (see :func:`parse_overrides`).
    name : str, optional
        Name when ``source`` has none (default: the file stem, or ``"paper"``).

    Notes
    -----
    A scenario says what to simulate and how; every key is optional (an empty file is the
    paper's Case I with the defaults of PHYSICS.md)::

        name = "case1_track"            # default: the file name; a label (letters, digits, _ - .), it names a folder
        description = "..."
        preset = "paper"                # vehicle preset: "paper", "four_unit", "beam_elastic"
        model = "full"                  # "full" (Eq. 2-17 circuits) or "reduced" (Eq. 2-21)
        fmu_kind = "pythonfmu"          # the FMUs: "pythonfmu" (Python physics) or "native" (compiled C, no Python)
        periods = 3                     # duration in excitation periods (harmonic excitations), or
                                        # "auto": until the slowest transient has decayed by 1e-7, plus one
        duration = 36.0                 # ... or in seconds (wins over periods)

        [vehicle]                       # overrides of the preset (physics.Vehicle.from_dict keys)
        unit_defaults = { harvesting_coefficient = 5e4 }   # applied to every unit
        # body = { kind = "beam", elastic_modes = 4 }  units = [{ x = 9.3 }, { x = -9.3 }]

        [excitation]                    # physics.Excitation.from_dict keys; default: Case I track
        track = { wavelength = 1000.0 }
        # aero = { amplitude = 1000.0, angular_frequency = 0.785 }

        [master]
        algorithm = "gauss-seidel"      # jacobi, gauss-seidel, iterative, newton
        extrapolation = 2               # 0, 1, 2
        step = 2e-3                     # communication step (initial step for step control), s
        step_control = "fixed"          # fixed, richardson, energy
        rtol = 1e-6                     # step-control tolerances (richardson, energy)
        atol = 1e-6
        # error_signals = ["circuit1.current"]   # outputs whose error richardson bounds (default: every coupled signal)
        # mean_floor = 1e-4             # richardson: a summary mean below this x its power's peak is not controlled
        options = {}                    # algorithm options (rtol, atol, max_iterations, order, base, jacobian)
        energy_correction = false       # offset the coupled inputs by their integrated mismatch (extrapolation 1, 2)

        [record]
        signals = []                    # instance.variable names; empty: all outputs (else with the summary's)
        # interval = 0.01               # s between recorded rows (default: every step); the summary reads them
        # points = { front = 9.3, centre = 0.0, rear = -9.3 }  # m: where the body's accelerations are measured

    Overrides ``KEY=VALUE`` (``railcosim run --set``) use dotted keys, e.g.
    ``master.step=1e-3``, ``vehicle.unit_defaults.harvesting_coefficient=1e5``,
    ``excitation.track.wavelength=25``; values are parsed as TOML (``1e-3``, ``"jacobi"``,
    ``[1, 2]``), bare words as strings.

    Raises
    ------
    ScenarioError
        Missing file (or a folder, a device), not UTF-8 (a byte-order mark is fine), TOML
        syntax, unknown key, wrong type, an integer beyond 64 bits, an impossible value, a
        ``name`` that is not a label, a ``unit_defaults`` key every unit overrides, algorithm
        options the algorithm refuses, a step longer than the run, ``record.signals`` without
        the summary's signals: always naming the key and the value.
    """
    if source is None:
        data: dict[str, Any] = {}
        default_name = name or "paper"
    elif isinstance(source, dict):
        data = copy.deepcopy(source)
        default_name = name or "scenario"
    else:
        path = Path(source)
        data = read_scenario_file(path)
        default_name = name or path.stem
    if overrides:
        data = merge(data, overrides)
    check_integers(data)
    known_keys("", data, TOP_KEYS)
    if "name" in data:
        scenario_name = check_name(data["name"])
    elif source is not None and not isinstance(source, dict) and not name:
        # the file's stem names the results folder: the same label rule as a name (no '..', newline, 250 characters)
        scenario_name = check_name(default_name, f"name (from the file name {Path(source).name!r}; or give "
                                                 "name = \"...\" in the file)")
    else:
        scenario_name = check_name(default_name)
    description = expect(str, "description", data.get("description", ""))

    preset = one_of("preset", data.get("preset", "paper"), PRESETS)
    model = one_of("model", data.get("model", "full"), physics.MODELS)
    from railcosim.fmus.vehicle import FMU_BUILD_KINDS
    fmu_kind = one_of("fmu_kind", data.get("fmu_kind", "pythonfmu"), FMU_BUILD_KINDS)
    user_vehicle = expect(dict, "vehicle", data.get("vehicle", {}))
    tables("vehicle", user_vehicle, ("body", "unit_defaults"))
    vehicle_data = merge(PRESETS[preset], user_vehicle)
    _check_unit_defaults(vehicle_data, "vehicle.units" if "units" in user_vehicle else f"the preset {preset!r}")
    excitation_data = expect(dict, "excitation", data.get("excitation", {"track": {}}))
    tables("excitation", excitation_data, ("track", "aero"))
    vehicle = _vehicle(vehicle_data)
    excitation = _physics("excitation", physics.Excitation.from_dict, excitation_data)
    _physics("excitation", excitation.bind, vehicle)  # checks offsets against the units

    master = expect(dict, "master", data.get("master", {}))
    known_keys("master", master, MASTER_KEYS)
    from railcosim.cosim import ALGORITHMS, algorithm_by_name
    # Gauss-Seidel by default: with second-order extrapolation at 2 ms it is stable up to Ce = 2e5 N s/m
    # (measured), where Jacobi diverges.
    algorithm = one_of("master.algorithm", master.get("algorithm", "gauss-seidel"), ALGORITHMS)
    extrapolation = one_of("master.extrapolation",
                            expect(int, "master.extrapolation", master.get("extrapolation", 2)), (0, 1, 2))
    step = positive("master.step", master.get("step", 2e-3))
    step_control = one_of("master.step_control", master.get("step_control", "fixed"),
                           ("fixed", "richardson", "energy"))
    tolerances = [positive(f"master.{key}", master.get(key, default)) for key, default in (("rtol", 1e-6),
                                                                                            ("atol", 1e-6))]
    if step_control == "richardson" and extrapolation == 0:
        from railcosim.cosim.stepcontrol import HELD_INPUTS_REFUSAL
        raise ScenarioError(f"master.extrapolation = 0: {HELD_INPUTS_REFUSAL}")
    # the signals whose error step control bounds (instance.output; checked against the system before a run)
    error_signals = master.get("error_signals")
    if error_signals is not None:
        expect(list, "master.error_signals", error_signals)
        for index, name in enumerate(error_signals):
            if not isinstance(name, str) or "." not in name:
                raise ScenarioError(f"master.error_signals[{index}] = {name!r}: must be an instance.output name")
        error_signals = tuple(error_signals)
        if step_control != "richardson":
            raise ScenarioError(f"master.error_signals = {shown(list(error_signals))}: only with master.step_control "
                                f"= 'richardson' (given {step_control!r})")
    mean_floor = master.get("mean_floor")
    if mean_floor is not None:
        if isinstance(mean_floor, bool) or not isinstance(mean_floor, (int, float)) or not 0 < mean_floor < 1:
            raise ScenarioError(f"master.mean_floor = {shown(mean_floor)}: must be a number in (0, 1)")
        if step_control != "richardson":
            raise ScenarioError(f"master.mean_floor = {shown(mean_floor)}: only with master.step_control = "
                                f"'richardson' (given {step_control!r})")
    energy_correction = master.get("energy_correction", False)
    if not isinstance(energy_correction, bool):
        raise ScenarioError(f"master.energy_correction = {shown(energy_correction)}: must be true or false")
    if energy_correction and extrapolation == 0:
        from railcosim.cosim.observers.correction import HELD_INPUTS_REFUSAL
        raise ScenarioError(f"master.energy_correction = true with master.extrapolation = 0: {HELD_INPUTS_REFUSAL}")
    options = expect(dict, "master.options", master.get("options", {}))
    try:  # the algorithm checks its own options; here, so that a bad one is bad input and not a failed run
        algorithm_by_name(algorithm, **options)
    except (ValueError, TypeError) as error:
        raise ScenarioError(f"master.options = {shown(options)}: {error}") from None

    record = expect(dict, "record", data.get("record", {}))
    known_keys("record", record, RECORD_KEYS)
    if is_random_track(excitation):  # a whole number of steps per period: the summary reads exactly one
        step = random_track_step(excitation.track, step, step_control, record.get("interval"))
    duration, source_key = _duration(data, vehicle, model, excitation)
    if is_random_track(excitation) and duration < excitation.period * (1 - 1e-12):
        raise ScenarioError(f"{source_key}: shorter than one period of the random track ({excitation.period:g} s), "
                            "which its summary reads whole; run at least that long (periods = 'auto' settles too)")
    if duration / step > 5e7:
        raise ScenarioError(f"master.step = {step!r}: {duration / step:.3g} steps for the run of {duration:g} s "
                            f"({source_key}) is too many; use a larger step")
    if step > duration:
        raise ScenarioError(f"master.step = {step!r}: longer than the run ({duration:g} s, {source_key}); the "
                            "summary needs steps within it")

    signals = _signals(record, vehicle, excitation)
    interval = positive("record.interval", record["interval"]) if "interval" in record else None
    points = _points(record["points"], vehicle) if "points" in record else None
    resolved = {"preset": preset, "model": model,
                # in the run id only when native: default runs keep their ids
                **({"fmu_kind": fmu_kind} if fmu_kind != "pythonfmu" else {}),
                "vehicle": vehicle_data, "excitation": excitation_data,
                "duration": duration, "master": {"algorithm": algorithm, "extrapolation": extrapolation, "step": step,
                                                 "step_control": step_control, "rtol": tolerances[0],
                                                 "atol": tolerances[1], "options": options,
                                                 # in the run id only when on: default runs keep their ids
                                                 **({"energy_correction": True} if energy_correction else {}),
                                                 # in the run id only when given: default runs keep their ids
                                                 **({} if error_signals is None else
                                                    {"error_signals": list(error_signals)}),
                                                 **({} if mean_floor is None else {"mean_floor": mean_floor})},
                # the interval enters the run id only when given: default runs keep their ids
                "record": {"signals": signals, **({} if interval is None else {"interval": interval}),
                           **({} if points is None else {"points": points})}}
    return Scenario(name=scenario_name, description=description,
                    data=resolved, vehicle=vehicle, excitation=excitation, model=model, start=0.0, stop=duration,
                    step=step, algorithm=algorithm, extrapolation=extrapolation, step_control=step_control,
                    tolerances=(tolerances[0], tolerances[1]), options=dict(options), record=tuple(signals),
                    record_interval=interval, error_signals=error_signals, energy_correction=energy_correction,
                    fmu_kind=fmu_kind, points=points,
                    mean_floor=DEFAULT_MEAN_FLOOR if mean_floor is None else float(mean_floor))


def _points(value: Any, vehicle: physics.Vehicle) -> dict[str, float]:
    """``record.points``: every measurement point (name -> ``x`` in m), those not given where they are by default.

    Names among the body's acceleration outputs (front, centre, rear); a body from a modal file has its
    mode values at the units only, so each point must lie at a unit.
    """
    from railcosim.fmus.body import ACCELERATION_POINTS
    from railcosim.physics.random_response import measurement_points, point_mode_values

    given = expect(dict, "record.points", value)
    for name in given:
        if name not in ACCELERATION_POINTS:
            raise ScenarioError(f"record.points.{name}: not a point of the body; it has "
                                f"{', '.join(ACCELERATION_POINTS)}")
    placed = measurement_points(vehicle)
    for name, x in given.items():
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ScenarioError(f"record.points.{name} = {shown(x)}: must be a finite position x in m")
        placed[name] = float(x)
    try:
        point_mode_values(vehicle, placed)
    except ParameterError as error:
        raise ScenarioError(f"record.points = {shown(given)}: {error}") from None
    return {name: placed[name] for name in ACCELERATION_POINTS}


def _physics(key: str, build: Callable[[Any], Any], data: Any) -> Any:
    """``build(data)`` with the physics' errors as :class:`ScenarioError` (they name the field already)."""
    try:
        return build(data)
    except ParameterError as error:
        raise ScenarioError(str(error)) from error  # the cause keeps the field (see _vehicle)
    except (TypeError, ValueError, ArithmeticError) as error:  # a value of a type the physics does not check
        raise ScenarioError(f"{key}: {error}") from None


def _vehicle(vehicle_data: Mapping[str, Any]) -> physics.Vehicle:
    """The vehicle; an error in a unit that comes from ``unit_defaults`` names ``unit_defaults``, as the user wrote."""
    try:
        return _physics("vehicle", physics.Vehicle.from_dict, vehicle_data)
    except ScenarioError as error:
        cause = error.__cause__ or error.__context__
        if not isinstance(cause, ParameterError):
            raise
        match = re.fullmatch(r"vehicle\.units\[(\d+)\]\.(\w+)", cause.field)
        defaults, units = vehicle_data.get("unit_defaults", {}), vehicle_data.get("units", [])
        if match is None or match[2] not in defaults or match[2] in units[int(match[1])]:
            raise
        raise ScenarioError(f"vehicle.unit_defaults.{match[2]} = {shown(cause.value)}: {cause.reason}") from None


def _duration(data: Mapping[str, Any], vehicle: physics.Vehicle, model: str,
              excitation: physics.Excitation) -> tuple[float, str]:
    """The run's duration in s and what the user wrote that gives it (for messages): ``duration`` or ``periods``."""
    period = excitation.period
    periods = data.get("periods", 3)
    if periods != "auto":  # checked even when duration wins, so that a typo is never silently ignored
        if isinstance(periods, bool) or not isinstance(periods, (int, float)) \
                or not (math.isfinite(periods) and periods > 0):
            raise ScenarioError(f"periods = {shown(periods)}: must be a number > 0 or 'auto'")
    if "duration" in data:
        duration = data["duration"]
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
                or not (math.isfinite(duration) and duration > 0):
            raise ScenarioError(f"duration = {shown(duration)}: must be a number > 0 (s)")
        return float(duration), f"duration = {duration!r}"
    if period is None:
        raise ScenarioError("duration: the excitation is not a single harmonic, so give duration in s "
                            "(periods need a period)")
    if not (math.isfinite(period) and period > 0.0):  # e.g. a wavelength of 5e-324 m: 2 pi V / lambda = inf
        raise ScenarioError(f"periods = {shown(periods)}: the excitation's period is {period!r} s, not a positive "
                            "number of seconds (check excitation.track.wavelength and speed, "
                            "excitation.aero.angular_frequency); or give duration in s")
    if periods == "auto":
        settling = settling_time(vehicle, model)
        if not (math.isfinite(settling) and settling > 0):
            raise ScenarioError("periods = 'auto': the vehicle has a mode that does not decay (no damping), so the "
                                "transients never settle; give periods as a number, or duration in s")
        if settling > MAX_SETTLING_TIME:
            rate = math.log(1.0 / SETTLING_DECAY) / settling
            raise ScenarioError(f"periods = 'auto': the slowest mode decays with a time constant of {1.0 / rate:.3g} s "
                                f"(rate {rate:.3g} 1/s), so the start transient needs {settling:.3g} s to decay by "
                                f"{SETTLING_DECAY:g}, more than the limit of {MAX_SETTLING_TIME:g} s simulated; add "
                                "damping (e.g. vehicle.body.modal_damping_ratio), or give periods as a number or "
                                "duration in s")
        estimate = math.ceil(settling / period) + 1
        if estimate > MAX_AUTO_PERIODS:  # refused before the residue search, whose cost grows with the periods
            raise ScenarioError(f"periods = 'auto': the start transient needs about {estimate} periods of {period:g} s "
                                f"({settling:.3g} s) to decay by {SETTLING_DECAY:g}, more than the {MAX_AUTO_PERIODS} "
                                "periods 'auto' examines; give periods as a number or duration in s")
        try:
            periods = auto_periods(vehicle, excitation, model)
        except ParameterError as error:  # the residue search's bound (MAX_SEARCHED_PERIODS)
            raise ScenarioError(f"{error}; give periods as a number or duration in s") from None
        if periods * period > MAX_SETTLING_TIME:  # the summary values can need longer than the slowest decay
            raise ScenarioError(f"periods = 'auto': the start transient needs {periods} periods of {period:g} s "
                                f"({periods * period:.3g} s) to leave less than {SETTLING_DECAY:g} in every summary "
                                f"value, more than the limit of {MAX_SETTLING_TIME:g} s simulated; add damping, or "
                                "give periods as a number or duration in s")
        written = f"periods = 'auto' ({periods} periods of {period:g} s)"
    else:
        written = f"periods = {periods!r} of {period:g} s"
    duration = periods * period
    if not math.isfinite(duration):
        raise ScenarioError(f"{written}: the duration is not finite")
    return float(duration), written
