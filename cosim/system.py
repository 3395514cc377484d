"""System descriptions: FMU instances, connections and the experiment, validated against the FMUs.

A :class:`SystemDescription` is plain data (it round-trips through ``to_dict``/``from_dict``
and JSON); :meth:`SystemDescription.validate` opens every FMU's model description (from the
zip: nothing is extracted), refuses FMUs that could not be instantiated
(:func:`~railcosim.cosim.fmi.check_fmu`) and checks the wiring, raising
:class:`SystemDescriptionError` with a message that names the offending component, file,
variable or connection, and returning warnings for inputs left unconnected.

Variable references are written ``"instance.variable"`` (split at the first dot; instance
names may not contain dots). The ``*_rate`` and ``*_rate2`` inputs of railcosim FMUs belong
to the master, which drives them for every connected input; they cannot be connected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..rates import companion_of
from .errors import FmuFileError, SystemDescriptionError
from .fmi import FmuModel

__all__ = ["Component", "Connection", "Experiment", "Bond", "SystemDescription", "SystemDescriptionError",
           "ValidatedSystem", "split_reference"]


def split_reference(reference: str) -> tuple[str, str]:
    """``"body.velocity[1]"`` -> ``("body", "velocity[1]")``."""
    if not isinstance(reference, str) or "." not in reference:
        raise SystemDescriptionError(f"variable reference {reference!r} must be 'instance.variable'")
    instance, variable = reference.split(".", 1)
    return instance, variable


@dataclass(frozen=True)
class Component:
    """One FMU instance: ``name``, the ``fmu`` file and parameter values to set before initialisation."""

    name: str
    fmu: str
    parameters: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``source`` output feeds ``target`` input (both ``"instance.variable"``).

    ``factor`` and ``offset`` convert the value between units: the input receives
    ``factor * output + offset`` (its rates ``factor * rate``). Both default to no conversion;
    an SSP connection between connectors of different units sets them
    (:func:`~railcosim.cosim.ssp.read_ssp`).
    """

    source: str
    target: str
    factor: float = 1.0
    offset: float = 0.0

    @property
    def converts(self) -> bool:
        """True when the connection changes the value (a unit conversion)."""
        return self.factor != 1.0 or self.offset != 0.0


@dataclass(frozen=True)
class Bond:
    """A power bond between two instances: an effort (force) one way, a flow (velocity) back.

    ``effort`` and ``flow`` are connections; the effort's source instance must be the flow's
    target instance and vice versa. The master reports the energy residual across every bond.
    """

    effort: Connection
    flow: Connection


@dataclass(frozen=True)
class Experiment:
    """Start and stop time and the (initial, or fixed) communication step, all in s."""

    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("start", "stop", "step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SystemDescriptionError(f"experiment.{name} = {value!r}: must be a finite number")
        if not self.step > 0:
            raise SystemDescriptionError(f"experiment.step = {self.step!r}: must be > 0")
        if not self.stop > self.start:
            raise SystemDescriptionError(f"experiment.stop = {self.stop!r}: must be > start ({self.start})")


@dataclass(frozen=True)
class ValidatedSystem:
    """A system whose FMUs are open: models by instance, resolved connections, bonds, warnings."""

    description: "SystemDescription"
    models: dict[str, FmuModel]
    connections: tuple[tuple[str, str, str, str], ...]  # (source instance, output, target instance, input)
    bonds: tuple[Bond, ...]
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class SystemDescription:
    """FMU instances, connections and the experiment of a co-simulation."""

    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    experiment: Experiment = field(default_factory=Experiment)
    bonds: tuple[Bond, ...] | None = None  # None: detect force/velocity pairs automatically

    # ------------------------------------------------------------------ data
    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-compatible)."""
        data: dict[str, Any] = {
            "components": [{"name": c.name, "fmu": str(c.fmu), "parameters": dict(c.parameters)}
                           for c in self.components],
            "connections": [[c.source, c.target, *([c.factor, c.offset] if c.converts else [])]
                            for c in self.connections],
            "experiment": {"start": self.experiment.start, "stop": self.experiment.stop,
                           "step": self.experiment.step},
        }
        if self.bonds is not None:
            data["bonds"] = [{"effort": [b.effort.source, b.effort.target], "flow": [b.flow.source, b.flow.target]}
                             for b in self.bonds]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SystemDescription":
        """Inverse of :meth:`to_dict`; raises :class:`SystemDescriptionError` on malformed data."""
        unknown = set(data) - {"components", "connections", "experiment", "bonds"}
        if unknown:
            raise SystemDescriptionError(f"unknown system key(s) {sorted(unknown)}; allowed: components, "
                                         "connections, experiment, bonds")
        try:
            components = tuple(Component(name=c["name"], fmu=str(c["fmu"]), parameters=dict(c.get("parameters", {})))
                               for c in data["components"])
            connections = tuple(Connection(*pair) for pair in data.get("connections", []))
            experiment = Experiment(**data.get("experiment", {}))
            bonds = None
            if "bonds" in data:
                bonds = tuple(Bond(Connection(*b["effort"]), Connection(*b["flow"])) for b in data["bonds"])
        except (KeyError, TypeError) as error:
            raise SystemDescriptionError(f"malformed system description: {error}") from None
        return cls(components, connections, experiment, bonds)

    # ------------------------------------------------------------------ validation
    def validate(self, check_binaries: bool = True) -> ValidatedSystem:
        """Open the FMUs (their model descriptions, nothing is extracted or loaded) and check the wiring.

        Parameters
        ----------
        check_binaries : bool
            Refuse FMUs that could not be instantiated here (:func:`~railcosim.cosim.fmi.check_fmu`:
            no binary for this platform, a ``modelIdentifier`` naming no binary, pythonfmu resources
            missing). False for uses that only need the model descriptions (in-process slaves, export).

        Raises
        ------
        SystemDescriptionError
            Duplicate or malformed instance names, missing or broken FMU files (the message names the
            component, the file and what is missing), unknown parameters or variables, wrong causality,
            type mismatch, an input fed twice, a connected rate input.
        """
        models: dict[str, FmuModel] = {}
        for component in self.components:
            if not component.name or "." in component.name:
                raise SystemDescriptionError(f"component name {component.name!r} must be non-empty without '.'")
            if component.name in models:
                raise SystemDescriptionError(f"component name {component.name!r} is used twice")
            path = Path(component.fmu)
            if not path.is_file():
                raise SystemDescriptionError(f"component {component.name!r}: FMU file {str(path)!r} not found")
            try:
                models[component.name] = FmuModel.open(path)
            except FmuFileError as error:  # not a zip, no or a broken model description, not co-simulation
                raise SystemDescriptionError(f"component {component.name!r}: FMU {str(path)!r} cannot be used: "
                                             f"{error}") from None
            except Exception as error:  # anything else reading the file
                raise SystemDescriptionError(f"component {component.name!r}: cannot read {path}: {error}") from None
            if check_binaries and models[component.name].problems:
                raise SystemDescriptionError(f"component {component.name!r}: FMU {str(path)!r} cannot be "
                                             f"instantiated: {'; '.join(models[component.name].problems)}")
            for parameter in component.parameters:
                variable = models[component.name].variables.get(parameter)
                if variable is None or variable.causality not in ("parameter", "input"):
                    raise SystemDescriptionError(
                        f"component {component.name!r}: {parameter!r} is not a parameter of {path.name}")

        def resolve(reference: str, causality: str, role: str) -> tuple[str, str, Any]:
            instance, name = split_reference(reference)
            if instance not in models:
                raise SystemDescriptionError(f"connection {role} {reference!r}: unknown instance {instance!r}")
            variable = models[instance].variables.get(name)
            if variable is None:
                import difflib
                close = difflib.get_close_matches(name, models[instance].variables, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                raise SystemDescriptionError(f"connection {role} {reference!r}: {models[instance].path.name} has no "
                                             f"variable {name!r}{hint}")
            if variable.causality != causality:
                raise SystemDescriptionError(f"connection {role} {reference!r} has causality {variable.causality!r}; "
                                             f"a {role} must be an {causality}")
            return instance, name, variable

        resolved = []
        fed: dict[str, str] = {}
        for connection in self.connections:
            s_inst, s_name, s_var = resolve(connection.source, "output", "source")
            t_inst, t_name, t_var = resolve(connection.target, "input", "target")
            if s_var.type != t_var.type:
                raise SystemDescriptionError(f"connection {connection.source} -> {connection.target}: type "
                                             f"{s_var.type} does not match {t_var.type}")
            if companion_of(t_name, models[t_inst].variables) is not None:
                raise SystemDescriptionError(f"connection target {connection.target!r} is a rate input; the master "
                                             "drives it from the connected input's extrapolation")
            for attribute in ("factor", "offset"):
                value = getattr(connection, attribute)
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                        or (attribute == "factor" and value == 0):
                    raise SystemDescriptionError(f"connection {connection.source} -> {connection.target}: "
                                                 f"{attribute} = {value!r}: must be a finite number"
                                                 f"{' other than 0' if attribute == 'factor' else ''}")
            if connection.converts and s_var.type != "Real":
                raise SystemDescriptionError(f"connection {connection.source} -> {connection.target}: a unit "
                                             f"conversion (factor {connection.factor!r}, offset {connection.offset!r}) "
                                             f"needs Real variables, not {s_var.type}")
            if connection.target in fed:
                raise SystemDescriptionError(f"input {connection.target!r} is fed twice (by {fed[connection.target]} "
                                             f"and {connection.source})")
            fed[connection.target] = connection.source
            resolved.append((s_inst, s_name, t_inst, t_name))

        warnings = []
        for instance, model in models.items():
            for variable in model.variables.values():
                if variable.causality == "input" and f"{instance}.{variable.name}" not in fed \
                        and companion_of(variable.name, model.variables) is None:
                    warnings.append(f"input {instance}.{variable.name} is not connected (stays at its start value)")
        bonds = self.bonds if self.bonds is not None else _detect_bonds(resolved, models)
        for bond in bonds:
            e_src, _ = split_reference(bond.effort.source)
            e_dst, _ = split_reference(bond.effort.target)
            f_src, _ = split_reference(bond.flow.source)
            f_dst, _ = split_reference(bond.flow.target)
            if (e_src, e_dst) != (f_dst, f_src) or bond.effort.target not in fed or bond.flow.target not in fed:
                raise SystemDescriptionError(f"bond {bond}: effort and flow must be connections in opposite directions "
                                             "between the same two instances")
        return ValidatedSystem(self, models, tuple(resolved), tuple(bonds), tuple(warnings))


def _detect_bonds(resolved, models) -> tuple[Bond, ...]:
    """Force (N) one way and velocity (m/s) back between the same two instances, each pair unique."""
    def unit(instance: str, name: str) -> str | None:
        return models[instance].variables[name].unit

    forces = [(s, o, t, i) for s, o, t, i in resolved if unit(s, o) == "N"]
    velocities = [(s, o, t, i) for s, o, t, i in resolved if unit(s, o) == "m/s"]
    bonds = []
    for s, o, t, i in forces:
        back = [v for v in velocities if v[0] == t and v[2] == s]
        if len(back) == 1:
            v = back[0]
            bonds.append(Bond(Connection(f"{s}.{o}", f"{t}.{i}"), Connection(f"{v[0]}.{v[1]}", f"{v[2]}.{v[3]}")))
    return tuple(bonds)
