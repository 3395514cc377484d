"""The FMI plumbing shared by every railcosim FMU (pythonfmu 0.7 co-simulation slaves).

A slave class declares its variables once, as :class:`Variable` lists (``PARAMETERS``,
``INPUTS``, ``OUTPUTS``), and says how to build its physics from the parameter values
(:meth:`RailcosimSlave.build_model`). Everything else is here and generated from those
declarations: variable registration, the complete model description (units, descriptions,
``Outputs`` with ``dependencies``, ``InitialUnknowns``, a GUID derived from the sources),
exact stepping with linearly varying inputs, state save/restore and error handling.

The call-order contract is :class:`RailcosimSlave`'s. The ``*_rate`` inputs pass the input's
first and second derivatives over the step, because pythonfmu returns fmi2Error for
``fmi2SetRealInputDerivatives``.
"""

from __future__ import annotations

import hashlib
import math
import pickle
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from ..physics.discretize import ExactStepper
from ..physics.errors import ParameterError
from ..rates import rate2_name, rate_name
from .lifecycle import INITIALIZATION, INSTANTIATED, FmiStates

__all__ = ["Variable", "RailcosimSlave", "UNITS", "FMU_COPYRIGHT", "FMU_LICENSE", "RUNTIME_FILES",
           "runtime_source", "source_token", "fmu_guid",
           "compute_source_token", "package_root"]

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 UnitDefinitions).
UNITS: dict[str, dict[str, int]] = {
    "1": {}, "s": {"s": 1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3},
    "N/m": {"kg": 1, "s": -2}, "N/(m.s)": {"kg": 1, "s": -3}, "N.s/m": {"kg": 1, "s": -1},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "A": {"A": 1}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "W": {"kg": 1, "m": 2, "s": -3},
    "J": {"kg": 1, "m": 2, "s": -2}, "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2}, "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "1/F": {"kg": 1, "m": 2, "s": -4, "A": -2}, "C": {"A": 1, "s": 1},
    "N/A": {"kg": 1, "m": 1, "s": -2, "A": -1}, "rad/s": {"rad": 1, "s": -1}, "Hz": {"s": -1}, "rad/m": {"rad": 1, "m": -1},
    "m/s3": {"m": 1, "s": -3}, "N/s2": {"kg": 1, "m": 1, "s": -4}, "N/(m.s2)": {"kg": 1, "s": -4},
}
#: ``license`` and ``copyright`` of every railcosim FMU's model description: the project's (pyproject.toml).
FMU_LICENSE = "MIT"
FMU_COPYRIGHT = "Copyright (c) the railcosim authors"
#: Units of the first and second time derivatives of an input with a given unit.
RATE_UNITS = {"m": "m/s", "m/s": "m/s2", "N": "N/s", "N/m": "N/(m.s)"}
RATE2_UNITS = {"m": "m/s2", "m/s": "m/s3", "N": "N/s2", "N/m": "N/(m.s2)"}


@dataclass(frozen=True)
class Variable:
    """One FMU variable, declared once and used for registration and the model description.

    Attributes
    ----------
    name : str
        FMI structured name (arrays 1-based, e.g. ``unit_force[1]``).
    unit : str or None
        A key of :data:`UNITS` (Real variables).
    description : str
    start : float, bool or str
        Start value (parameters and inputs); its type selects Real, Boolean or String.
    depends_on : tuple of str
        Outputs only: the inputs the output depends on directly (feedthrough).
    has_rate : bool
        Inputs only: declare the companion ``*_rate`` and ``*_rate2`` inputs (first and second
        time derivative over the next step).
    nominal : float or None
        Outputs: a typical magnitude (FMI ``nominal``), which error control uses as the floor
        of the signal's scale; ``None`` leaves FMI's default of 1.
    """

    name: str
    unit: str | None = None
    description: str = ""
    start: Any = 0.0
    depends_on: tuple[str, ...] = ()
    has_rate: bool = True
    nominal: float | None = None


def package_root() -> Path:
    """The folder holding ``physics/`` and ``fmus/`` (the repository, or the FMU's bundled package)."""
    return Path(__file__).resolve().parent.parent


def source_token() -> str:
    """SHA-256 over the physics and FMU runtime sources: identifies the code inside an FMU.

    A built FMU carries the token computed at build time (``_build_token.py``); in the
    repository it is computed from the files.
    """
    try:
        from .._build_token import SOURCE_TOKEN  # type: ignore[import-not-found]  # written by the builder
        return SOURCE_TOKEN
    except ImportError:
        pass
    return compute_source_token(package_root())


#: Runtime files bundled into every FMU, as paths inside the bundled package.
RUNTIME_FILES = ("rates.py", "fmus/__init__.py", "fmus/framework.py", "fmus/lifecycle.py", "fmus/common.py",
                 "fmus/bogie.py", "fmus/circuit.py", "fmus/body.py", "fmus/excitation.py", "fmus/slaves.py")


def runtime_source(root: Path, bundled: str) -> Path:
    """Where the bundled file ``bundled`` (a :data:`RUNTIME_FILES` entry or ``physics/...``) is under ``root``.

    ``root`` holds ``physics/`` and ``fmus/``; ``rates.py`` belongs to the top-level package,
    which is ``root/railcosim/`` in the repository and ``root`` itself in an installed package
    or an FMU's bundle.
    """
    if "/" not in bundled:
        for candidate in (root / "railcosim" / bundled, root / bundled):
            if candidate.is_file():
                return candidate
    return root / bundled


def compute_source_token(root: Path) -> str:
    """Hash of ``physics/*.py`` and :data:`RUNTIME_FILES` under ``root``."""
    digest = hashlib.sha256()
    files = sorted(p.relative_to(root).as_posix() for p in (root / "physics").glob("*.py"))
    for relative in files + list(RUNTIME_FILES):
        digest.update(relative.encode())
        digest.update(runtime_source(root, relative).read_bytes())
    return digest.hexdigest()


def fmu_guid(model_name: str, structure: str, token: str) -> str:
    """The GUID of an FMU: derived from its name, its structure and the source token."""
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"railcosim:{model_name}:{structure}:{token}")


def _escape(message: str) -> str:
    # pythonfmu passes log messages to the C logger as a printf format string.
    return message.replace("%", "%%")


class RailcosimSlave(FmiStates, Fmi2Slave):
    """Base of the railcosim FMUs: declarations in, a complete FMI 2.0 slave out.

    Subclasses set ``PARAMETERS``, ``INPUTS``, ``OUTPUTS``, ``STRUCTURE`` (a short string such
    as ``"u2m2"`` that enters the GUID) and implement :meth:`build_model`, returning an object
    with ``A``, ``B``, ``initial_state()`` and ``outputs(state, u)`` (a physics subsystem), or
    override :meth:`compute_outputs` for stateless sources.

    Call-order contract (FMI 2.0 co-simulation, as pythonfmu maps it):

    1. ``__init__`` (fmi2Instantiate): variables registered, parameters at their defaults.
    2. ``set*`` of parameters and inputs; ``enter_initialization_mode``.
    3. ``exit_initialization_mode``: the physics is built from the parameters; an invalid
       parameter raises, which pythonfmu turns into fmi2Fatal with the message (naming the
       parameter) sent to the logger. The instance must not be used after that.
    4. ``do_step(t, h)`` repeatedly: the state is advanced exactly for inputs
       ``u(t + tau) = u + tau * rate + tau**2/2 * rate2`` (``rate`` and ``rate2`` from the
       ``*_rate`` and ``*_rate2`` inputs, zero by default so that other importers get plain held
       inputs). At the end of the step each input holds its extrapolated value ``u(t + h)`` and
       each rate ``rate + h * rate2``, so a polynomial set once continues. A NaN or inf input,
       or a state that stops being finite, makes the step return fmi2Discard with a logged
       message; the instance stays usable (restore a saved state and retry).

    Outputs are computed on demand from the state and the current inputs, so an output with
    direct feedthrough (declared in its ``dependencies``) reflects inputs set after the step.

    FMI's state machine is kept as far as pythonfmu lets a slave answer (docs/fmus.md): a call
    outside its states raises (pythonfmu: fmi2Fatal, the message logged), except ``do_step``,
    which refuses with fmi2Discard (a falsy return is the one refusal pythonfmu has short of fatal).
    """

    PARAMETERS: ClassVar[tuple[Variable, ...]] = ()
    INPUTS: ClassVar[tuple[Variable, ...]] = ()
    OUTPUTS: ClassVar[tuple[Variable, ...]] = ()
    STRUCTURE: ClassVar[str] = ""
    author = "railcosim"
    version = "0.1.0"
    license = FMU_LICENSE
    copyright = FMU_COPYRIGHT
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.guid = fmu_guid(type(self).__name__, self.STRUCTURE, source_token())
        self._parameters: dict[str, Any] = {v.name: v.start for v in self.PARAMETERS}
        # The state, the inputs, their rates and second derivatives in one vector z = [s, u, u', u'']
        # (_state, _input_block and its rows are views of it; see _bind_vector), so that one check and
        # one matrix-vector product per step (ExactStepper.transition) cover them all.
        self._bind_vector(0, np.zeros(0), np.array([float(v.start) for v in self.INPUTS]).reshape(1, -1))
        self._state: np.ndarray | None = None  # None until the physics is built (then a view of z)
        self._time = 0.0
        self._model: Any = None
        self._model_stale = True  # parameters changed since the physics was built
        self._stepper: ExactStepper | None = None
        self._outputs: np.ndarray | None = None
        self._output_buffer = np.zeros(len(self.OUTPUTS))
        self._units: dict[str, str] = {}
        # Batched access (get_real / set_real below): value reference -> position in the output
        # vector, and -> flat position in the input block; filled as the variables are registered.
        self._output_position: dict[int, int] = {}
        self._block_position: dict[int, int] = {}
        self._plans: dict[tuple[str, tuple[int, ...]], np.ndarray | None] = {}
        self._mode = INSTANTIATED
        self._register_all()

    # ------------------------------------------------------------------ registration
    def _register_all(self) -> None:
        for variable in self.PARAMETERS:
            self._register_parameter(variable)
        for index, variable in enumerate(self.INPUTS):
            self._register_real(variable, Fmi2Causality.input, getter=lambda i=index: float(self._inputs[i]),
                                setter=lambda value, i=index: self._set_input(i, value))
            self._block_position[len(self.vars) - 1] = index
        companions = ((1, rate_name, RATE_UNITS, "rate of change of {} over the next step (0: held input)"),
                      (2, rate2_name, RATE2_UNITS, "second time derivative of {} over the next step (0: linear)"))
        for row, naming, units, text in companions:  # rows of the input block: 1 rates, 2 second derivatives
            for index, variable in enumerate(self.INPUTS):
                if variable.has_rate:
                    companion = Variable(naming(variable.name), units.get(variable.unit or ""),
                                         text.format(variable.name), 0.0)
                    self._register_real(companion, Fmi2Causality.input,
                                        getter=lambda r=row, i=index: float(self._input_block[r, i]),
                                        setter=lambda value, r=row, i=index: self._set_block(r, i, value))
                    self._block_position[len(self.vars) - 1] = row * len(self.INPUTS) + index
        for index, variable in enumerate(self.OUTPUTS):
            self._register_real(variable, Fmi2Causality.output, getter=lambda i=index: self._output(i))
            self._output_position[len(self.vars) - 1] = index
        guid = self.guid
        self.register_variable(String("source_guid", causality=Fmi2Causality.local,
                                      variability=Fmi2Variability.constant, initial=Fmi2Initial.exact,
                                      description="GUID of the sources this FMU runs; must equal the model "
                                                  "description's guid", getter=lambda: guid))

    def _register_real(self, variable: Variable, causality: Fmi2Causality, getter, setter=None) -> None:
        options: dict[str, Any] = {"causality": causality, "description": variable.description,
                                   "getter": getter, "setter": setter}
        if causality == Fmi2Causality.output:
            options.update(variability=Fmi2Variability.continuous, initial=Fmi2Initial.calculated)
        else:
            options.update(variability=Fmi2Variability.continuous, start=float(variable.start))
        self.register_variable(Real(variable.name, **options), nested=False)
        if variable.unit is not None:
            self._units[variable.name] = variable.unit

    def _register_parameter(self, variable: Variable) -> None:
        name = variable.name
        kind = {bool: Boolean, str: String}.get(type(variable.start), Real)
        convert = {Boolean: bool, String: str, Real: float}[kind]
        self.register_variable(kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description=variable.description,
                                    start=variable.start,
                                    getter=lambda: self._parameters[name],
                                    setter=lambda value: self._set_parameter(name, convert(value))),
                               nested=False)
        if kind is Real and variable.unit is not None:
            self._units[name] = variable.unit

    # ------------------------------------------------------------------ values
    def _set_input(self, index: int, value: float) -> None:
        self._inputs[index] = value
        self._outputs = None

    def _set_block(self, row: int, index: int, value: float) -> None:
        self._input_block[row, index] = value

    def _set_parameter(self, name: str, value: Any) -> None:
        self._fixed(name)
        self._parameters[name] = value
        self._model_stale = True
        self._outputs = None

    def parameter(self, name: str) -> Any:
        """Current value of a parameter."""
        return self._parameters[name]

    def parameters(self) -> dict[str, Any]:
        """Current values of every parameter, by name (a copy)."""
        return dict(self._parameters)

    def _bind_vector(self, n_states: int, state: np.ndarray, inputs: np.ndarray) -> None:
        """Make ``z = [state, inputs block]`` and the views into it (the input block's rows from ``inputs``)."""
        m = len(self.INPUTS)
        z = np.zeros(n_states + 3 * m)
        z[:n_states] = state
        block = z[n_states:].reshape(3, m)
        block[:len(inputs)] = inputs
        self._z, self._z_next = z, np.zeros_like(z)
        self._state = z[:n_states]
        self._input_block = block
        self._inputs, self._rates, self._rates2 = block
        self._input_flat = z[n_states:]  # for set_real's scatter
        self._x = z[:n_states + m]  # [state, inputs]: what the outputs depend on

    # ------------------------------------------------------------------ physics
    def build_model(self) -> Any:  # pragma: no cover - abstract
        """Build the physics from the parameters; raise :class:`ParameterError` for bad values."""
        raise NotImplementedError

    def _ensure_model(self) -> None:
        if not self._model_stale:
            return
        try:
            model = self.build_model()
        except ParameterError as error:
            raise ValueError(f"{type(self).__name__} '{self.instance_name}': invalid parameter {error}") from None
        self._model = model
        self._model_stale = False
        a = getattr(model, "A", None)
        if a is not None:
            self._stepper = ExactStepper(model.A, model.B)
            if self._state is None or self._state.shape != (model.A.shape[0],):
                self._bind_vector(model.A.shape[0], model.initial_state(), self._input_block.copy())
        self._outputs = None

    def compute_outputs(self) -> np.ndarray:
        """Outputs at the current time from the state and inputs (stateless FMUs override this).

        The subsystem's output map into a buffer made once (valid until the next change).
        """
        return self._model.output_map(self._x, out=self._output_buffer)

    def _output(self, index: int) -> float:
        return float(self._current_outputs()[index])

    def _current_outputs(self) -> np.ndarray:
        """The output vector at the current time and inputs (computed once after any change)."""
        if self._outputs is None:
            self._ensure_model()
            self._outputs = np.asarray(self.compute_outputs(), dtype=float)
        return self._outputs

    # ------------------------------------------------------------------ batched access
    # pythonfmu's get_real and set_real call one Python getter or setter per value reference
    # (a lookup, a type check and a lambda each); a master exchanges the same lists every step.
    # For a list of outputs only, or of inputs and their companions only, one gather or one
    # scatter does the same; any other list (parameters, mixed) goes through pythonfmu.
    def _plan(self, kind: str, vrs: list[int]) -> np.ndarray | None:
        key = (kind, tuple(vrs))
        try:
            return self._plans[key]
        except KeyError:
            positions = self._output_position if kind == "get" else self._block_position
            plan = (np.array([positions[vr] for vr in vrs], dtype=np.intp)
                    if vrs and all(vr in positions for vr in vrs) else None)
            if len(self._plans) < 256:  # a master uses a handful of lists; never grow without bound
                self._plans[key] = plan
            return plan

    def get_real(self, vrs: list[int]) -> list[float]:
        """``fmi2GetReal``: one gather from the output vector when ``vrs`` are all outputs."""
        plan = self._plan("get", vrs)
        if plan is None:
            return super().get_real(vrs)
        return self._current_outputs()[plan].tolist()

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """``fmi2SetReal``: one scatter into the input block when ``vrs`` are all inputs or companions."""
        plan = self._plan("set", vrs)
        if plan is None:
            super().set_real(vrs, values)
            return
        self._input_flat[plan] = values
        if plan.min() < len(self.INPUTS):  # an input value changed (not only companions): outputs may follow
            self._outputs = None

    # ------------------------------------------------------------------ FMI hooks
    def exit_initialization_mode(self) -> None:
        """Build the physics; an invalid parameter fails initialisation with its name and value."""
        self._require("fmi2ExitInitializationMode", INITIALIZATION)
        self._ensure_model()
        self._exit_initialization()

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance ``step_size`` s exactly for inputs varying as ``u + tau rate + tau^2/2 rate2``.

        One product ``z(t + h) = E z(t)`` (:meth:`~railcosim.physics.discretize.ExactStepper.transition`)
        moves the state and the input polynomial; a non-finite input or result refuses the step
        with the state unchanged.
        """
        refusal = self._step_refusal()
        if refusal is not None:
            self._log_error(refusal)
            return False
        try:
            self._ensure_model()
            if not (step_size > 0.0 and math.isfinite(step_size)):
                self._log_error(f"step size {step_size!r} at t = {current_time:.9g} s must be finite and > 0")
                return False
            if self._stepper is not None:
                new = self._z_next
                self._stepper.transition(step_size).dot(self._z, out=new)
                # One cheap test: a sum of squares is not finite for a NaN, an inf or values beyond 1e154;
                # only then is every element looked at (a huge but finite state still steps).
                if not math.isfinite(new.dot(new)) and not np.isfinite(new).all():
                    return self._refuse(current_time)
                self._z[:] = new
            elif self._inputs.size:  # a stateless slave with inputs: only the input polynomial moves
                if not np.isfinite(self._input_block).all():
                    return self._refuse(current_time)
                self._inputs += step_size * (self._rates + 0.5 * step_size * self._rates2)
                self._rates += step_size * self._rates2
            self._time = current_time + step_size
            self._outputs = None
            return True
        except Exception as error:  # never let an exception become fmi2Fatal inside a run
            self._log_error(f"do_step at t = {current_time:.9g} s failed: {error}")
            return False

    def _refuse(self, current_time: float) -> bool:
        """Log why the step from ``current_time`` is refused (a non-finite input, else the state); False (refused)."""
        for values, naming in ((self._inputs, str), (self._rates, rate_name), (self._rates2, rate2_name)):
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                name = naming(self.INPUTS[bad[0]].name)
                self._log_error(f"input {name} = {float(values[bad[0]])!r} at "
                                f"t = {current_time:.9g} s is not finite; step refused")
                return False
        self._log_error(f"state became non-finite in the step from t = {current_time:.9g} s; "
                        "step refused (the coupled system is unstable at this step size)")
        return False

    def _log_error(self, message: str) -> None:
        self.log(_escape(f"{self.instance_name}: {message}"), Fmi2Status.error)

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        return {"parameters": dict(self._parameters), "inputs": self._inputs.copy(), "rates": self._rates.copy(),
                "rates2": self._rates2.copy(),
                "time": self._time, "state": None if self._state is None else self._state.copy()}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if state["parameters"] != self._parameters:
            self._model_stale = True  # rebuilt lazily; unchanged parameters keep the cached step matrices
        self._parameters = dict(state["parameters"])
        self._inputs[:] = state["inputs"]  # in place: the rows are views of the input block
        self._rates[:] = state["rates"]
        self._rates2[:] = state["rates2"]
        self._time = float(state["time"])
        if state["state"] is not None:
            saved = np.asarray(state["state"], dtype=float)
            if self._state is not None and self._state.shape == saved.shape:
                self._state[:] = saved  # in place: a view of z
            else:
                self._bind_vector(saved.size, saved, self._input_block.copy())
        self._outputs = None

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        return pickle.loads(data)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """The model description, completed from the declarations (see the module docstring)."""
        root = super().to_xml(model_options or {})
        root.set("guid", self.guid)
        root.attrib.pop("generationDateAndTime", None)  # reproducible builds
        root.set("description", type(self).__doc__.strip().splitlines()[0] if type(self).__doc__ else "")
        cosim = root.find("CoSimulation")
        for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate", "canHandleVariableCommunicationStepSize"):
            cosim.set(flag, "true")
        units = Element("UnitDefinitions")
        for name in sorted(set(self._units.values())):
            unit = SubElement(units, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
        root.insert(list(root).index(cosim) + 1, units)

        index: dict[str, int] = {}
        nominals = {v.name: v.nominal for v in self.OUTPUTS if v.nominal is not None}
        for position, scalar in enumerate(root.find("ModelVariables").findall("ScalarVariable"), start=1):
            index[scalar.get("name")] = position
            if scalar.get("name") in self._units:
                scalar[0].set("unit", self._units[scalar.get("name")])
            if scalar.get("name") in nominals:
                scalar[0].set("nominal", repr(float(nominals[scalar.get("name")])))
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        parameters = sorted(index[v.name] for v in self.PARAMETERS)
        outputs = SubElement(structure, "Outputs")
        initial = SubElement(structure, "InitialUnknowns")
        for variable in self.OUTPUTS:
            direct = sorted(index[name] for name in variable.depends_on)
            SubElement(outputs, "Unknown", index=str(index[variable.name]),
                       dependencies=" ".join(map(str, direct)))
            SubElement(initial, "Unknown", index=str(index[variable.name]),
                       dependencies=" ".join(map(str, sorted(parameters + direct))))
        return root
