"""Step-size control as strategies: fixed steps, Richardson step doubling, energy-residual control."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from .coupling import Coupling
from .errors import CosimError
from .execution import Execution
from .summaryscales import DEFAULT_MEAN_FLOOR, MeanScales, output_positions, slaves_to_pull, validate_summary_means

__all__ = ["MAX_STEP_GROWTH", "StepController", "FixedStep", "RichardsonControl", "EnergyControl", "STEP_CONTROLLERS",
           "step_controller", "register_step_controller", "pi_factor", "ladder", "SignalScales", "HELD_INPUTS_REFUSAL"]

#: The default largest step of the error-controlled steppers, as a multiple of the experiment's step (``h_max``).
MAX_STEP_GROWTH = 16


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


class SignalScales:
    """The signals whose error a controller bounds, each with its own running magnitude.

    The error of signal ``i`` is measured against ``atol * s_i + rtol * |y_i|`` where ``s_i``
    is the largest ``|y_i|`` at the accepted points of the last ``window`` seconds (the whole
    run without a window), never below ``floor`` times the FMU's ``nominal`` of that output.
    A signal is measured against its *own* magnitude, not a norm shared with others: the
    harvester's em force (tens of N in the paper's Case I) is not drowned by the floor of a
    kN-scale nominal or by metre-scale displacements, and the window forgets a start
    transient (at t = 0 the track's step of 1 m makes the em force 2e5 N, three orders above
    its steady amplitude): a whole-run maximum would loosen the tolerance by that much for
    the rest of the run.

    Parameters
    ----------
    coupling : Coupling
        The run's coupling (its output names and buffers).
    names : sequence of str, optional
        ``instance.output`` names (any output of the system, coupled or not); default: every
        coupled signal.
    window : float, optional
        Memory of the running magnitude in s (half an excitation period covers a peak of any
        sinusoid at that frequency); ``None``: the whole run.
    floor : float
        Fraction of the FMU ``nominal`` below which a scale does not fall (a signal starting
        from zero still gets a finite absolute tolerance).

    Raises
    ------
    ValueError
        A name that is not an output of the system (naming ``error_signals[i]`` and the value).
    """

    #: Buckets per window: the magnitude covers between ``window`` and ``window * (1 + 1/BUCKETS)``.
    BUCKETS = 8

    def __init__(self, coupling: Coupling, names: Sequence[str] | None = None, window: float | None = None,
                 floor: float = 1e-3) -> None:
        self.coupling = coupling
        if names is None:
            self.index = np.asarray(coupling.source_index, dtype=np.intp)
        else:
            self.index = np.asarray(output_positions(coupling, names, "error_signals"), dtype=np.intp)
        self.names = tuple(coupling.output_names[k] for k in self.index)
        # outputs that are not connected are not read after every step: pull their slaves for the estimate
        self._pull = slaves_to_pull(coupling, self.index.tolist())
        offsets = np.asarray(coupling.output_offsets)
        nominals = []
        for k in self.index.tolist():
            slave = int(np.searchsorted(offsets, k, side="right")) - 1
            nominals.append(coupling.slaves[slave].nominal(coupling.output_names[k].split(".", 1)[1]))
        self.floor = floor * np.asarray(nominals, dtype=float)
        self.window = window
        self._buckets: list[tuple[int, np.ndarray]] = []

    def values(self) -> np.ndarray:
        """Current values of the controlled signals (a new array; unconnected outputs are read first)."""
        for i in self._pull:
            self.coupling.slaves[i].pull_outputs()
        return self.coupling.Y[self.index]

    def _bucket(self, t: float) -> int:
        return 0 if self.window is None else math.floor(t / (self.window / self.BUCKETS))

    def accept(self, t: float, values: np.ndarray) -> None:
        """Take the values at an accepted point ``t`` into the running magnitudes."""
        bucket, magnitude = self._bucket(t), np.abs(values)
        if self._buckets and self._buckets[-1][0] == bucket:
            np.maximum(self._buckets[-1][1], magnitude, out=self._buckets[-1][1])
        else:
            self._buckets.append((bucket, magnitude.copy()))
        oldest = bucket - self.BUCKETS
        while self._buckets[0][0] < oldest:
            self._buckets.pop(0)

    def scales(self, values: np.ndarray) -> np.ndarray:
        """``s_i``: the running magnitude, at least ``|values|`` and the floor."""
        scale = np.maximum(self.floor, np.abs(values))
        for _, magnitude in self._buckets:
            np.maximum(scale, magnitude, out=scale)
        return scale

    def norm(self, new: np.ndarray, old: np.ndarray, rtol: float, atol: float) -> float:
        """``max_i |new_i - old_i| / (atol * s_i + rtol * |new_i|)`` (0 without signals)."""
        if new.size == 0:
            return 0.0
        return float(np.max(np.abs(new - old) / (atol * self.scales(new) + rtol * np.abs(new) + 1e-300)))


class StepController:
    """Base of the step controllers: they decide the communication points of a run.

    The loop in :mod:`railcosim.cosim.run` knows nothing of the kinds. Per step it asks the controller to

    1. :meth:`~StepController.propose` the next step ``(h, t_end)`` from ``t`` (``None``: the run is over);
    2. :meth:`~StepController.attempt` it: advance the slaves from ``t`` to ``t_end`` through
       :meth:`Execution.advance <railcosim.cosim.execution.Execution.advance>` (one macro step, or
       several with rollbacks in between) and return a normalised error estimate;
    3. :meth:`~StepController.judge` the error: accept (the loop records ``t_end``) or reject (the
       loop rolls the whole coupling back to ``t``; only controllers with ``may_reject`` are
       given a checkpoint).

    :data:`STEP_CONTROLLERS` maps names to classes, like :data:`railcosim.cosim.master.ALGORITHMS`;
    :func:`step_controller` turns a name, ``None`` or an instance into a controller.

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

    def start(self, execution: Execution) -> None:
        """Called once, after initialisation and before the first step."""

    def propose(self, t: float) -> tuple[float, float] | None:  # pragma: no cover - abstract
        """The next step from ``t`` as ``(h, t_end)``, or ``None`` when the run is over."""
        raise NotImplementedError

    def attempt(self, execution: Execution, t: float, h: float) -> float:
        """Advance from ``t`` by ``h``; returns the normalised error (0 when not estimated)."""
        execution.advance(t, h)
        return 0.0

    def judge(self, t: float, h: float, error: float) -> bool:
        """Accept (True) or reject the step just attempted, and choose the next step size."""
        return True


class FixedStep(StepController):
    """Constant communication step: times ``start + k h`` (never accumulated), the last one clipped to stop."""

    name: ClassVar[str] = "fixed"

    def start(self, execution: Execution) -> None:
        experiment = execution.experiment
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

    def next_points(self, count: int) -> np.ndarray:
        """The ends of the next ``count`` steps (fewer at the end of the run), as :meth:`propose` computes them.

        For a loop that takes several steps at once (:mod:`railcosim.cosim.compiled`); :meth:`skip`
        then accepts those it took.
        """
        k = np.arange(self._k + 1, min(self._k + count, self._steps) + 1, dtype=np.int64)
        # the same float operations as propose: (k + 1) * h in double, plus the start, clipped to the stop
        return np.minimum(self._start + k.astype(float) * self._h, self._stop)

    def skip(self, count: int) -> None:
        """Accept ``count`` steps taken without :meth:`judge` (after :meth:`next_points`)."""
        self._k += count


@dataclass
class _AdaptiveStep(StepController):
    """Shared part of the error-controlled steppers: the tolerances, the step ladder and the PI controller."""

    may_reject: ClassVar[bool] = True

    rtol: float = 1e-6
    atol: float = 1e-6
    h_min: float = 1e-9
    h_max: float | None = None
    # ``safety`` (the PI controller's factor) is declared by each subclass, where its constructors have always
    # had it: the fields' order is their positional signature and their order in metadata.json.

    def _validate(self) -> None:
        for key in ("rtol", "atol", "h_min", "safety"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.name} step control: {key} = {value!r} must be a finite number > 0")
        if self.h_max is not None and not (isinstance(self.h_max, (int, float)) and math.isfinite(self.h_max)
                                           and self.h_max > self.h_min):
            raise ValueError(f"{self.name} step control: h_max = {self.h_max!r} must be a finite number > h_min "
                             f"({self.h_min:g})")

    def start(self, execution: Execution) -> None:
        experiment = execution.experiment
        self._stop = experiment.stop
        self._h_max = self.h_max or experiment.step * MAX_STEP_GROWTH
        self._h = ladder(experiment.step, self._h_max)
        self._previous_error = 1.0
        self._order = execution.extrapolation + 1  # global order of the coupling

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
    the error of the two half steps, normalised per controlled signal by
    ``atol * s_i + rtol * |y_i|`` with ``s_i`` the signal's own running magnitude
    (:class:`SignalScales`). Steps are taken from the ladder ``h_max / 2**k`` so that the
    FMUs' cached step matrices are reused.

    Parameters
    ----------
    rtol, atol : float
        Relative tolerance, and absolute tolerance relative to each signal's running magnitude.
    h_min, h_max : float
        Step limits in s (``h_max`` default: :data:`MAX_STEP_GROWTH` x the experiment's step).
    safety : float
        Safety factor of the PI controller.
    error_signals : sequence of str, optional
        ``instance.output`` names whose error is controlled (any outputs, coupled or not);
        default: every coupled signal.
    scale_window : float, optional
        Memory of the running magnitudes in s (default: the whole run; the harness passes
        half an excitation period, so that a start transient is forgotten).
    scale_floor : float
        Fraction of each output's FMU ``nominal`` below which its scale does not fall.
    summary_means : dict of str -> sequence of str, optional
        Period means a run's summary reports: quantity name -> the ``instance.output`` names
        whose sum is averaged (the harness gives the mean powers ``P_in``, ``P_load``,
        ``P_coil``). The error of each sum is measured against the magnitude of its running
        mean, not its peak (:class:`~railcosim.cosim.summaryscales.MeanScales`), so that the mean
        is held to the tolerance; :meth:`summary_report` says which were not.
    summary_window : float, optional
        Averaging window of ``summary_means`` in s (the excitation period); default: the whole run.
    mean_floor : float
        Fraction of the peak of a mean's integrand below which the mean's scale does not fall
        (:data:`~railcosim.cosim.summaryscales.DEFAULT_MEAN_FLOOR`); a mean below it is not
        held to the tolerance and is reported so.
    """

    name: ClassVar[str] = "richardson"

    safety: float = 0.9
    error_signals: tuple[str, ...] | None = None
    scale_window: float | None = None
    scale_floor: float = 1e-3
    summary_means: dict[str, tuple[str, ...]] | None = None
    summary_window: float | None = None
    mean_floor: float = DEFAULT_MEAN_FLOOR

    def __post_init__(self) -> None:
        self._validate()
        _validate_scaling(self)
        self.summary_means = validate_summary_means(self.name, self.summary_means, self.summary_window,
                                                    self.mean_floor)
        self._means: MeanScales | None = None

    def start(self, execution: Execution) -> None:
        if execution.extrapolation == 0:
            raise ValueError(f"richardson step control: extrapolation = 0: {HELD_INPUTS_REFUSAL}")
        super().start(execution)
        self._scales = SignalScales(execution.coupling, self.error_signals, self.scale_window, self.scale_floor)
        self._scales.accept(execution.experiment.start, self._scales.values())
        self._candidate = np.zeros(0)
        self._means = None
        if self.summary_means is not None:
            self._means = MeanScales(execution.coupling, self.summary_means, self.summary_window, self.mean_floor)
            self._means.accept(execution.experiment.start, self._means.values())
        self._mean_candidate = np.zeros(0)

    def attempt(self, execution: Execution, t: float, h: float) -> float:
        coupling, scales, means = execution.coupling, self._scales, self._means
        execution.advance(t, h)
        big = scales.values()
        big_means = None if means is None else means.values()
        execution.rollback()
        execution.advance(t, h / 2)
        coupling.record_history(t + h / 2)  # the second half step extrapolates from the half point
        execution.advance(t + h / 2, h / 2)
        self._candidate = small = scales.values()
        divisor = 2**self._order - 1
        error = scales.norm(small, big, self.rtol, self.atol) / divisor
        if means is not None:
            self._mean_candidate = means.values()
            error = max(error, means.norm(self._mean_candidate, big_means, self.rtol, self.atol, divisor))
        return error

    def judge(self, t: float, h: float, error: float) -> bool:
        accepted = super().judge(t, h, error)
        if accepted:
            self._scales.accept(t + h, self._candidate)
            if self._means is not None:
                self._means.accept(t + h, self._mean_candidate)
        return accepted

    def summary_report(self) -> dict[str, dict[str, Any]]:
        """Per ``summary_means`` quantity, after a run: ``controlled`` (bool), ``mean``, ``peak`` and, when not
        controlled, ``reason`` (:meth:`MeanScales.report <railcosim.cosim.summaryscales.MeanScales.report>`);
        empty without ``summary_means`` or before a run."""
        return {} if self._means is None else self._means.report()


#: Why Richardson step control refuses held inputs (:meth:`RichardsonControl.start`, and the scenario check).
HELD_INPUTS_REFUSAL = (
    "richardson step control needs extrapolation 1 or 2. With held inputs an output that feeds through from an "
    "input (the bogie's body force K (U - Z) from the held body displacement) is wrong by O(h) at the end of "
    "every step, relative to the input's magnitude and not the output's: step doubling then asks for steps of "
    "about rtol |F| / |K U'| (nanoseconds on case1_track at rtol 1e-6). "
    "Use extrapolation 1 or 2, or fixed steps")


def _validate_scaling(control: Any) -> None:
    """Check ``error_signals``, ``scale_window`` and ``scale_floor`` of a controller (ValueError naming the field)."""
    signals = control.error_signals
    if signals is not None:
        if isinstance(signals, str) or not all(isinstance(name, str) and name for name in signals):
            raise ValueError(f"{control.name} step control: error_signals = {signals!r} must be a list of "
                             "instance.output names")
        control.error_signals = tuple(signals)
        if not control.error_signals:
            raise ValueError(f"{control.name} step control: error_signals = [] must name at least one signal "
                             "(leave it out for every coupled signal)")
    window = control.scale_window
    if window is not None and (isinstance(window, bool) or not isinstance(window, (int, float))
                               or not (math.isfinite(window) and window > 0)):
        raise ValueError(f"{control.name} step control: scale_window = {window!r} must be a finite number > 0 (s)")
    floor = control.scale_floor
    if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not (math.isfinite(floor) and floor > 0):
        raise ValueError(f"{control.name} step control: scale_floor = {floor!r} must be a finite number > 0")


@dataclass
class EnergyControl(_AdaptiveStep):
    """Step control from the energy residual across the power bonds (ECCO-style).

    The normalised residual ``max_b |dE_b| / (atol + rtol |E_exchanged,b|)`` of each step
    sets the next step by a PI controller; a step above ``reject`` times the tolerance is
    rolled back and repeated smaller.
    """

    name: ClassVar[str] = "energy"

    rtol: float = 1e-3
    h_min: float = 1e-6
    reject: float = 4.0
    safety: float = 0.9

    def __post_init__(self) -> None:
        self._validate()
        if isinstance(self.reject, bool) or not isinstance(self.reject, (int, float)) or not self.reject >= 1.0:
            raise ValueError(f"energy step control: reject = {self.reject!r} must be a number >= 1")

    def start(self, execution: Execution) -> None:
        super().start(execution)
        self._energy = execution.energy

    def attempt(self, execution: Execution, t: float, h: float) -> float:
        execution.advance(t, h)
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
