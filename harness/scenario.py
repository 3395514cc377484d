"""Declarative scenarios: TOML files, validated with messages that name the key.

A scenario says what to simulate and how; every key is optional (an empty file is the
paper's Case I with the defaults of PHYSICS.md)::

    name = "case1_track"            # default: the file name
    description = "..."
    preset = "paper"                # vehicle preset: "paper", "four_unit", "beam_elastic"
    model = "full"                  # "full" (Eq. 2-17 circuits) or "reduced" (Eq. 2-21)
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
    options = {}                    # algorithm options (rtol, atol, max_iterations, order, base)

    [record]
    signals = []                    # instance.variable names; empty: all outputs

Overrides ``KEY=VALUE`` (``railcosim run --set``) use dotted keys, e.g.
``master.step=1e-3``, ``vehicle.unit_defaults.harvesting_coefficient=1e5``,
``excitation.track.wavelength=25``; values are parsed as TOML (``1e-3``, ``"jacobi"``,
``[1, 2]``), bare words as strings.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from railcosim import physics
from railcosim.physics import ParameterError
from railcosim.physics.errors import reject_unknown_keys

from .common import merge, nested, toml_value

__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_overrides", "SCENARIO_DIR", "shipped_scenarios",
           "PRESETS"]

#: Folder of the scenarios shipped with railcosim.
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

_TOP_KEYS = {"name", "description", "preset", "model", "periods", "duration", "vehicle", "excitation", "master",
             "record"}
_MASTER_KEYS = {"algorithm", "extrapolation", "step", "step_control", "rtol", "atol", "options"}
_RECORD_KEYS = {"signals"}


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the key and the value."""


#: Vehicle presets as ``physics.Vehicle.from_dict`` data.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"body": {"kind": "beam"}, "units": [{"x": 9.3}, {"x": -9.3}]},
    "beam_elastic": {"body": {"kind": "beam", "elastic_modes": 4}, "units": [{"x": 9.3}, {"x": -9.3}]},
    "four_unit": {"body": {"kind": "rigid"},
                  "units": [{"x": 9.3, "y": 1.0}, {"x": 9.3, "y": -1.0}, {"x": -9.3, "y": 1.0}, {"x": -9.3, "y": -1.0}]},
}


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["master.step=1e-3", ...]`` -> nested dict; raises :class:`ScenarioError` on bad items."""
    result: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE, e.g. master.step=1e-3")
        value = toml_value(text)
        target: Any = result
        for part in key.split(".")[:-1]:  # merge would silently replace an earlier value by a table
            target = target.get(part, {})
            if not isinstance(target, dict):
                raise ScenarioError(f"--set {item!r}: {part!r} is not a table")
        result = merge(result, nested(key, value))
    return result


def _known_keys(where: str, data: dict[str, Any], allowed: set[str]) -> None:
    """Raise :class:`ScenarioError` naming the first key of ``data`` outside ``allowed``, and the allowed ones."""
    try:
        reject_unknown_keys(where, data, allowed)
    except ParameterError as error:
        # A ScenarioError, not the physics' error: the key is one of the file's, not a model parameter.
        raise ScenarioError(f"unknown key {error.field!r}; allowed {where + ' ' if where else 'top-level '}keys: "
                            f"{', '.join(sorted(allowed))}") from None


def _one_of(key: str, value: Any, choices: Iterable[Any]) -> Any:
    """``value`` if it is one of ``choices``; else :class:`ScenarioError` naming the key and the choices."""
    choices = list(choices)  # a list: an unhashable value (a table, an array) is simply not found
    if value not in choices:
        names = [repr(choice) for choice in choices]
        listed = names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"
        raise ScenarioError(f"{key} = {value!r}: must be {listed}")
    return value


def _expect(kind: type | tuple, key: str, value: Any) -> Any:
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        raise ScenarioError(f"{key} = {value!r}: must be a number")
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise ScenarioError(f"{key} = {value!r}: must be {names}")
    return value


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

    Raises
    ------
    ScenarioError
        Missing file, TOML syntax, unknown key, wrong type or impossible value, always
        naming the key.
    """
    if source is None:
        data: dict[str, Any] = {}
        default_name = name or "paper"
    elif isinstance(source, dict):
        data = copy.deepcopy(source)
        default_name = name or "scenario"
    else:
        path = Path(source)
        if not path.is_file():
            raise ScenarioError(f"scenario file {str(path)!r} not found")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as error:
            raise ScenarioError(f"{path}: not valid TOML: {error}") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not a text file") from None
        default_name = name or path.stem
    if overrides:
        data = merge(data, overrides)
    _known_keys("", data, _TOP_KEYS)

    preset = _one_of("preset", data.get("preset", "paper"), PRESETS)
    model = _one_of("model", data.get("model", "full"), physics.MODELS)
    vehicle_data = merge(PRESETS[preset], _expect(dict, "vehicle", data.get("vehicle", {})))
    excitation_data = _expect(dict, "excitation", data.get("excitation", {"track": {}}))
    try:
        vehicle = physics.Vehicle.from_dict(vehicle_data)
        excitation = physics.Excitation.from_dict(excitation_data)
        excitation.bind(vehicle)  # checks offsets against the units
    except ParameterError as error:
        raise ScenarioError(str(error)) from None

    master = _expect(dict, "master", data.get("master", {}))
    _known_keys("master", master, _MASTER_KEYS)
    from railcosim.cosim import ALGORITHMS
    # Gauss-Seidel by default: with second-order extrapolation at 2 ms it is stable up to Ce = 2e5 N s/m
    # (measured), where Jacobi diverges.
    algorithm = _one_of("master.algorithm", master.get("algorithm", "gauss-seidel"), ALGORITHMS)
    extrapolation = _one_of("master.extrapolation",
                            _expect(int, "master.extrapolation", master.get("extrapolation", 2)), (0, 1, 2))
    step = float(_expect((int, float), "master.step", master.get("step", 2e-3)))
    if not (math.isfinite(step) and step > 0):
        raise ScenarioError(f"master.step = {step!r}: must be > 0")
    step_control = _one_of("master.step_control", master.get("step_control", "fixed"),
                           ("fixed", "richardson", "energy"))
    tolerances = []
    for key, default in (("rtol", 1e-6), ("atol", 1e-6)):
        value = float(_expect((int, float), f"master.{key}", master.get(key, default)))
        if not value > 0:
            raise ScenarioError(f"master.{key} = {value!r}: must be > 0")
        tolerances.append(value)
    options = _expect(dict, "master.options", master.get("options", {}))

    period = excitation.period
    if "duration" in data:
        duration = float(_expect((int, float), "duration", data["duration"]))
    else:
        periods = data.get("periods", 3)
        if period is None:
            raise ScenarioError("duration: the excitation is not a single harmonic, so give duration in s "
                                "(periods need a period)")
        if periods == "auto":
            periods = math.ceil(settling_time(vehicle, model) / period) + 1
        periods = _expect((int, float), "periods", periods)
        duration = periods * period
    if not (math.isfinite(duration) and duration > 0):
        raise ScenarioError(f"duration = {duration!r}: must be > 0 s")
    if duration / step > 5e7:
        raise ScenarioError(f"master.step = {step!r}: {duration / step:.3g} steps for duration {duration:g} s is "
                            "too many; use a larger step")

    record = _expect(dict, "record", data.get("record", {}))
    _known_keys("record", record, _RECORD_KEYS)
    signals = _expect(list, "record.signals", record.get("signals", []))
    resolved = {"preset": preset, "model": model, "vehicle": vehicle_data, "excitation": excitation_data,
                "duration": duration, "master": {"algorithm": algorithm, "extrapolation": extrapolation, "step": step,
                                                 "step_control": step_control, "rtol": tolerances[0],
                                                 "atol": tolerances[1], "options": options},
                "record": {"signals": signals}}
    return Scenario(name=str(data.get("name", default_name)), description=str(data.get("description", "")),
                    data=resolved, vehicle=vehicle, excitation=excitation, model=model, start=0.0, stop=duration,
                    step=step, algorithm=algorithm, extrapolation=extrapolation, step_control=step_control,
                    tolerances=(tolerances[0], tolerances[1]), options=dict(options), record=tuple(signals))


def settling_time(vehicle: physics.Vehicle, model: str, decay: float = 1e-7) -> float:
    """Time (s) for the slowest free transient of the monolithic model to decay by ``decay``."""
    import numpy as np

    poles = np.linalg.eigvals(physics.to_state_space(physics.assemble(vehicle, model)).A)
    rates = -poles.real[np.abs(poles) > 1e-9]  # the charge integrators (Chat = inf) carry no transient
    return math.log(1.0 / decay) / float(np.min(rates))


def shipped_scenarios() -> dict[str, Path]:
    """The scenarios shipped with railcosim, by name."""
    return {path.stem: path for path in sorted(SCENARIO_DIR.glob("*.toml"))}
