"""Step-size control as strategies: fixed steps, Richardson step doubling, energy-residual control.

A :class:`StepController` decides the communication points of a run; the loop in
:mod:`railcosim.cosim.run` knows nothing of the kinds. Per step it asks the controller to

1. :meth:`~StepController.propose` the next step ``(h, t_end)`` from ``t`` (``None``: the run is over);
2. :meth:`~StepController.attempt` it: advance the slaves from ``t`` to ``t_end`` through
   :meth:`CoSimulation.advance <railcosim.cosim.run.CoSimulation.advance>` (one macro step, or
   several with rollbacks in between) and return a normalised error estimate;
3. :meth:`~StepController.judge` the error: accept (the loop records ``t_end``) or reject (the
   loop rolls the whole coupling back to ``t``; only controllers with ``may_reject`` are
   given a checkpoint).

:data:`STEP_CONTROLLERS` maps names to classes, like :data:`railcosim.cosim.master.ALGORITHMS`;
:func:`step_controller` turns a name, ``None`` or an instance into a controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .master import CosimError

if TYPE_CHECKING:  # pragma: no cover
    from .run import CoSimulation

__all__ = ["StepController", "FixedStep", "RichardsonControl", "EnergyControl", "STEP_CONTROLLERS",
           "step_controller", "register_step_controller", "pi_factor", "ladder"]


def pi_factor(error: float, previous: float, order: int, safety: float) -> float:
    """PI step-size factor (Gustafsson): ``safety * err^(-0.7/(q+1)) * prev^(0.4/(q+1))``, in [0.2, 4]."""
    error = max(error, 1e-10)
    previous = max(previous, 1e-10)
    factor = safety * error ** (-0.7 / (order + 1)) * previous ** (0.4 / (order + 1))
    return min(4.0, max(0.2, factor))


def ladder(h: float, h_max: float) -> float:
    """The largest ``h_max / 2**k`` not above ``h``."""
    if h >= h_max:
        return h_max
    k = math.ceil(math.log2(h_max / h) - 1e-12)
    return h_max / 2**k


class StepController:
    """Base of the step controllers (see the module docstring for the protocol).

    Attributes
    ----------
    name : str
        Registry name.
    may_reject : bool
        Whether :meth:`judge` can reject a step; the loop then checkpoints every slave and
        the coupling before each attempt.
    """

    name: ClassVar[str] = ""
    may_reject: ClassVar[bool] = False

    def settings(self) -> dict[str, Any]:
        """Kind and settings for the metadata."""
        values = {f.name: getattr(self, f.name) for f in fields(self)} if hasattr(self, "__dataclass_fields__") else {}
        return {"kind": self.name, **values}

    def start(self, simulation: "CoSimulation") -> None:
        """Called once, after initialisation and before the first step."""

    def propose(self, t: float) -> tuple[float, float] | None:  # pragma: no cover - abstract
        """The next step from ``t`` as ``(h, t_end)``, or ``None`` when the run is over."""
        raise NotImplementedError

    def attempt(self, simulation: "CoSimulation", t: float, h: float) -> float:
        """Advance from ``t`` by ``h``; returns the normalised error (0 when not estimated)."""
        simulation.advance(t, h)
        return 0.0

    def judge(self, t: float, h: float, error: float) -> bool:
        """Accept (True) or reject the step just attempted, and choose the next step size."""
        return True


class FixedStep(StepController):
    """Constant communication step: times ``start + k h`` (never accumulated), the last one clipped to stop."""

    name: ClassVar[str] = "fixed"

    def start(self, simulation: "CoSimulation") -> None:
        experiment = simulation.system.experiment
        self._start, self._stop, self._h = experiment.start, experiment.stop, experiment.step
        self._steps = max(1, math.ceil((experiment.stop - experiment.start) / experiment.step - 1e-9))
        self._k = 0

    def propose(self, t: float) -> tuple[float, float] | None:
        if self._k >= self._steps:
            return None
        t_end = min(self._start + (self._k + 1) * self._h, self._stop)
        return t_end - t, t_end

    def judge(self, t: float, h: float, error: float) -> bool:
        self._k += 1
        return True


class _AdaptiveStep(StepController):
    """Shared part of the error-controlled steppers: the step ladder and the PI controller."""

    may_reject: ClassVar[bool] = True

    def _validate(self) -> None:
        for key in ("rtol", "atol", "h_min", "safety"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.name} step control: {key} = {value!r} must be a finite number > 0")
        if self.h_max is not None and not (isinstance(self.h_max, (int, float)) and math.isfinite(self.h_max)
                                           and self.h_max > self.h_min):
            raise ValueError(f"{self.name} step control: h_max = {self.h_max!r} must be a finite number > h_min "
                             f"({self.h_min:g})")

    def start(self, simulation: "CoSimulation") -> None:
        experiment = simulation.system.experiment
        self._stop = experiment.stop
        self._h_max = self.h_max or experiment.step * 16
        self._h = ladder(experiment.step, self._h_max)
        self._previous_error = 1.0
        self._order = simulation.extrapolation + 1  # global order of the coupling

    def propose(self, t: float) -> tuple[float, float] | None:
        if not t < self._stop - 1e-12 * max(1.0, abs(self._stop)):
            return None
        h = min(self._h, self._stop - t)
        return h, t + h

    def _accept_limit(self) -> float:
        return 1.0

    def judge(self, t: float, h: float, error: float) -> bool:
        factor = pi_factor(error, self._previous_error, self._order, self.safety)
        if error <= self._accept_limit():
            self._h = ladder(h * factor, self._h_max)
            self._previous_error = error
            return True
        self._h = ladder(h * max(0.2, factor), self._h_max)
        if self._h < self.h_min:
            raise CosimError(f"step size control: the step fell below h_min = {self.h_min:g} s at t = {t:.9g} s "
                             f"(error {error:.3g}); loosen the tolerance", time=t)
        return False


@dataclass
class RichardsonControl(_AdaptiveStep):
    """Error control by step doubling with rollback and a PI step-size controller.

    One step of ``H`` and two of ``H/2`` from the same state; their difference divided by
    ``2**q - 1`` (``q``: the global order of the coupling, extrapolation order + 1) estimates
    the error of the two half steps, normalised per coupled signal by
    ``atol * scale + rtol * |y|``. Steps are taken from the ladder ``h_max / 2**k`` so that
    the FMUs' cached step matrices are reused.
    """

    name: ClassVar[str] = "richardson"

    rtol: float = 1e-6
    atol: float = 1e-6
    h_min: float = 1e-9
    h_max: float | None = None
    safety: float = 0.9

    def __post_init__(self) -> None:
        self._validate()

    def attempt(self, simulation: "CoSimulation", t: float, h: float) -> float:
        coupling = simulation.coupling
        simulation.advance(t, h)
        big = coupling.signals()
        simulation.rollback()
        simulation.advance(t, h / 2)
        coupling.record_history(t + h / 2)  # the second half step extrapolates from the half point
        simulation.advance(t + h / 2, h / 2)
        small = coupling.signals()
        return coupling.normalized_change(small, big, self.rtol, self.atol) / (2**self._order - 1)


@dataclass
class EnergyControl(_AdaptiveStep):
    """Step control from the energy residual across the power bonds (ECCO-style).

    The normalised residual ``max_b |dE_b| / (atol + rtol |E_exchanged,b|)`` of each step
    sets the next step by a PI controller; a step above ``reject`` times the tolerance is
    rolled back and repeated smaller.
    """

    name: ClassVar[str] = "energy"

    rtol: float = 1e-3
    atol: float = 1e-6
    h_min: float = 1e-6
    h_max: float | None = None
    reject: float = 4.0
    safety: float = 0.9

    def __post_init__(self) -> None:
        self._validate()
        if isinstance(self.reject, bool) or not isinstance(self.reject, (int, float)) or not self.reject >= 1.0:
            raise ValueError(f"energy step control: reject = {self.reject!r} must be a number >= 1")

    def start(self, simulation: "CoSimulation") -> None:
        super().start(simulation)
        self._energy = simulation.energy

    def attempt(self, simulation: "CoSimulation", t: float, h: float) -> float:
        simulation.advance(t, h)
        residual = np.abs(self._energy.last)
        scale = self.atol + self.rtol * np.abs(self._energy.step_exchanged)
        return float(np.max(residual / scale)) if residual.size else 0.0

    def _accept_limit(self) -> float:
        return self.reject


#: Name -> class of every step controller (:func:`register_step_controller` adds to it).
STEP_CONTROLLERS: dict[str, type[StepController]] = {cls.name: cls for cls in
                                                      (FixedStep, RichardsonControl, EnergyControl)}


def register_step_controller(cls: type[StepController]) -> type[StepController]:
    """Add a controller class to :data:`STEP_CONTROLLERS` under its ``name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, StepController)) or not cls.name:
        raise ValueError(f"{cls!r}: a step controller must subclass StepController and set a name")
    STEP_CONTROLLERS[cls.name] = cls
    return cls


def step_controller(value: str | StepController | None, **options: Any) -> StepController:
    """A controller from its registry name (with ``options``), ``None`` (fixed steps) or an instance."""
    if value is None:
        value = "fixed"
    if isinstance(value, StepController):
        return value
    try:
        cls = STEP_CONTROLLERS[value]
    except (KeyError, TypeError):
        raise ValueError(f"step control {value!r}: must be one of {', '.join(STEP_CONTROLLERS)} or a StepController "
                         "object") from None
    return cls(**options)
