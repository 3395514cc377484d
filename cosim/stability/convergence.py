"""Whether iterative coupling's fixed-point iteration meets its tolerance within ``max_iterations``, before a run.

The spectral radius of the macro-step map says whether a run grows; a run of iterative coupling
with ``on_nonconvergence = "error"`` stops earlier, at the first step whose iteration misses its
tolerance. :func:`iteration_check` measures both halves of that on the code that runs: the
spectral radius of the iteration matrix of one coupling iteration (its error map ``dY_{j+1}/dY_j``,
:meth:`~railcosim.cosim.stability.linalg.SweepMap.iteration_radius`; below 1 it contracts) and
the iterations the first steps of a short real run need to meet the tolerance, counted with the
limit raised; :func:`describe` words it for the pre-run warning.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import CosimError, FmuError
from ..master import IterativeCoupling, algorithm_by_name
from .stepmap import StepMap

__all__ = ["IterationCheck", "iteration_check", "describe", "COUNTED_STEPS", "RAISED_LIMIT"]

#: Steps of the counting run (at most; it stops after a step that misses the tolerance within the raised limit).
COUNTED_STEPS = 15
#: The counting run's iteration limit, as a multiple of ``max_iterations`` (at least 200 iterations).
RAISED_LIMIT = 10


@dataclass
class IterationCheck:
    """What :func:`iteration_check` found for one (algorithm, options, order, step).

    Attributes
    ----------
    contraction : float
        Spectral radius of the iteration matrix of one coupling iteration (dimensionless; < 1:
        the iteration contracts the error by about this factor per iteration; >= 1: it diverges).
    max_iterations : int
        The algorithm's limit.
    rtol, atol : float
        The algorithm's tolerances.
    counts : tuple of int
        Iterations each step of the counting run needed (with the limit raised to ``limit``).
    limit : int
        The counting run's limit; a count equal to it and ``needed`` None: not met within it.
    needed : int or None
        The largest count of the steps counted, None when a step did not meet the tolerance
        within ``limit``.
    failure_time : float or None
        Start time (s) of the first step that needs more than ``max_iterations`` (where a run
        stops), None when every counted step meets the tolerance within ``max_iterations``.
    failure_index : int or None
        That step's position in ``counts``.
    """

    contraction: float
    max_iterations: int
    rtol: float
    atol: float
    counts: tuple[int, ...]
    limit: int
    needed: int | None
    failure_time: float | None
    failure_index: int | None = None

    @property
    def converges(self) -> bool:
        """Whether every counted step met the tolerance within ``max_iterations``."""
        return self.failure_time is None


def iteration_check(step_map: StepMap, algorithm: str, extrapolation: int, step: float,
                    options: Mapping[str, Any] | None = None) -> IterationCheck | None:
    """The contraction and the iteration counts of iterative coupling at one point; None for other algorithms.

    Parameters
    ----------
    step_map : StepMap
        The system, set up.
    algorithm : str
        A registered algorithm name; only plain iterative coupling is checked.
    extrapolation : int
        0, 1 or 2.
    step : float
        Macro step, s.
    options : mapping, optional
        The algorithm's options (``base``, ``rtol``, ``atol``, ``max_iterations``, ...).

    Returns
    -------
    IterationCheck or None
        Counted from the state every measurement starts from (the slaves at rest at the
        experiment's start, :meth:`~railcosim.cosim.stability.statevector.StateVector.prepare`),
        over :data:`COUNTED_STEPS` steps (as many as the map's short real run takes), stopping
        after a step that does not meet the tolerance within the raised limit.
    """
    options = dict(options or {})
    instance = algorithm_by_name(algorithm, **options)
    if type(instance) is not IterativeCoupling:
        return None
    contraction = step_map.sweep_map(instance.base, extrapolation, step).iteration_radius()
    limit = max(RAISED_LIMIT * instance.max_iterations, 200)
    raised = {**options, "max_iterations": limit, "on_nonconvergence": "warn"}
    state = step_map.state
    counting, t = state.prepare(algorithm, extrapolation, step, raised)
    counters = state.sim.counters
    counts: list[int] = []
    failure_time, failure_index = None, None
    met = True
    with np.errstate(all="ignore"):
        for _ in range(COUNTED_STEPS):
            before, missed = counters.iterations, counters.nonconverged_steps
            start = t
            try:
                t = state.advance(counting, t, step)
            except (CosimError, FmuError):  # a diverging iteration overflows an FMU: not met within the limit
                counts.append(limit)
                met = False
            else:
                counts.append(counters.iterations - before)
                met = counters.nonconverged_steps == missed
            if failure_time is None and (not met or counts[-1] > instance.max_iterations):
                failure_time, failure_index = start, len(counts) - 1
            if not met:  # the iteration does not settle: later steps start from a state it never reached
                break
    return IterationCheck(contraction, instance.max_iterations, instance.rtol, instance.atol, tuple(counts), limit,
                          max(counts) if met else None, failure_time, failure_index)


def describe(check: IterationCheck, algorithm: str, extrapolation: int, step: float,
             largest: float | None) -> str:
    """The warning text for an iteration that misses its tolerance within ``max_iterations``.

    ``largest``: the largest step (s) at which the run is stable and its iteration converges
    (:meth:`~railcosim.cosim.StepMap.largest_stable_step`), None when none is.
    """
    rho = check.contraction
    if rho >= 1.0:
        how = (f"the fixed-point iteration diverges (spectral radius of its iteration matrix {rho:.6g} >= 1: "
               "each iteration multiplies the error)")
    else:
        how = (f"the fixed-point iteration contracts too slowly (spectral radius of its iteration matrix "
               f"{rho:.6g} < 1: each iteration shrinks the error only by that factor, "
               f"{_decades(rho, check.max_iterations)} decades in max_iterations = {check.max_iterations})")
    when = f"t = {check.failure_time:.9g} s" if check.failure_time is not None else "a later step"
    first = check.counts[-1 if check.failure_index is None else check.failure_index]
    if check.needed is not None:
        need = (f"the step from {when} needs {first} iterations to meet rtol = {check.rtol:g}, atol = {check.atol:g}, "
                f"more than max_iterations = {check.max_iterations}")
        fix = (f"set max_iterations to at least {check.needed} (the most any of the first {len(check.counts)} "
               "steps needs; later steps may need more)")
    else:
        need = (f"the step from {when} does not meet rtol = {check.rtol:g}, atol = {check.atol:g} "
                f"even in {check.limit} iterations")
        fix = "no max_iterations helps at this step"
    smaller = (f"a step of at most about {largest:.3g} s (the largest at which the iteration converges and the run "
               "is stable)" if largest is not None else "a smaller step")
    return (f"{algorithm} coupling with extrapolation {extrapolation} at step {step:g} s cannot meet its tolerance: "
            f"{how}; {need}, so the run will stop with a "
            f"non-convergence error at {when}; {fix}, or take {smaller}, or use newton coupling")


def _decades(rho: float, iterations: int) -> str:
    """How many decades ``iterations`` iterations of contraction ``rho`` gain, as text."""
    return f"{-iterations * math.log10(rho):.3g}" if rho > 0 else "unlimited"
