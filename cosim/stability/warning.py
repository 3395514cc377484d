"""The stability warning before a run: the text when the chosen fixed step is unstable, remembered per process.

Cheap enough to ask before every run: answers are cached per (system parameters, algorithm,
options, order, step), and Newton's short real run is skipped when the step is stable whatever
its iteration count. Iterative coupling always takes its short real run (a fraction of a second):
a run stops at the first step whose iteration misses its tolerance within ``max_iterations``,
which no map shows (:mod:`.convergence`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import CosimError, FmuError, StabilityError
from ..master import IterativeCoupling, algorithm_by_name
from ..system import SystemDescription
from .convergence import describe, iteration_check
from .linalg import STABLE_MARGIN
from .stepmap import StepMap, step_key

__all__ = ["stability_warning"]

#: The warnings already worked out in this process, per (system, algorithm, options, order, step).
_WARNINGS: dict[tuple[Any, ...], str | None] = {}
_WARNINGS_KEPT = 256  # answers remembered (each key holds the system's parameters as JSON, a few kB)
_CLEAR_MARGIN = 1e-5  # Newton's map is the converged one to its finite-difference Jacobian (~1e-7): 1e-5 is clear


def _warning_key(system: SystemDescription, algorithm: str, extrapolation: int, step: float,
                 options: Mapping[str, Any] | None, energy_correction: bool = False) -> tuple[Any, ...]:
    """What the map depends on: the system without its stop time (and the FMU files, as they are on disk)."""
    data = system.to_dict()
    data["experiment"].pop("stop", None)
    data["experiment"].pop("step", None)
    files = []
    for component in system.components:
        try:
            status = os.stat(component.fmu)
            files.append((str(component.fmu), status.st_mtime_ns, status.st_size))
        except OSError:
            files.append((str(component.fmu), None, None))
    return (json.dumps(data, sort_keys=True, default=repr), tuple(files), algorithm,
            repr(sorted(dict(options or {}).items())), extrapolation, step_key(step), energy_correction)


def _clearly_stable(step_map: StepMap, algorithm: str, extrapolation: int, step: float,
                    options: Mapping[str, Any]) -> bool:
    """True when ``step`` is stable whatever the iteration count of an iterating algorithm (no full analysis needed).

    Iterative coupling: the iteration contracts (its iteration matrix's spectral radius < 1), a
    short real run meets the tolerance within ``max_iterations`` in every step (with
    ``on_nonconvergence = "error"``: else the run stops there), and the composed map of every
    count ``1 .. max_iterations`` and the converged limit are stable. Newton coupling: on this
    linear system its first update lands on the fixed point, so its map is the one-iteration
    (Jacobi-sweep) map when the first iteration already meets the tolerance and the converged
    one otherwise: both clearly stable. Other algorithms: False (their one measured map is the
    answer, no cheaper test).
    """
    instance = algorithm_by_name(algorithm, **options)
    names = step_map.state.names(extrapolation)
    if type(instance) is IterativeCoupling:
        sweep = step_map.sweep_map(instance.base, extrapolation, step)
        if sweep.iteration_radius() >= 1.0:  # the iteration itself diverges: the full analysis says how
            return False
        # a contracting iteration can still be too slow for max_iterations (0.70 per iteration at
        # 2 ms, Ce = 2e6, p = 0 needs 54 of 30): the run would stop at its first step
        if instance.on_nonconvergence == "error" and not step_map.real_run(algorithm, extrapolation, step,
                                                                            options)[1]:
            return False
        counts, margin = range(2, instance.max_iterations + 1), STABLE_MARGIN
    elif algorithm == "newton":
        sweep = step_map.sweep_map("jacobi", extrapolation, step)
        counts, margin = range(0), -_CLEAR_MARGIN
    else:
        return False
    ends = [sweep.iterated(1), sweep.converged()]
    if not all(np.all(np.isfinite(m)) for m in ends):
        return False
    spectra = [step_map.spectrum(m, names, extrapolation) for m in ends]
    if any(spectrum.radius > 1.0 + margin for spectrum in spectra):
        return False
    # the counts in between on the union of both loops (a superset can only add an excluded
    # eigenvalue 1, which makes the answer "not clearly stable": the full analysis then decides)
    loop = spectra[0].loop | spectra[1].loop
    for k in counts:
        block = sweep.iterated(k)[np.ix_(loop, loop)]
        if not np.all(np.isfinite(block)) or np.max(np.abs(np.linalg.eigvals(block))) > 1.0 + margin:
            return False
    return True


def stability_warning(system: SystemDescription, algorithm: str, extrapolation: int, step: float, *,
                      options: Mapping[str, Any] | None = None, energy_correction: bool = False) -> str | None:
    """The warning text when ``step`` is unstable for ``algorithm`` on ``system``, else None.

    Says the spectral radius, the signals the growing mode lives in and the largest stable
    step (or, for an iteration that misses its tolerance, that the run will stop). Returns None
    (says nothing) for a stable step and for systems that cannot be analysed (FMUs without an
    in-process implementation, algorithms or options the run itself will refuse).

    Cheap before every run: the answer is remembered in this process per (system parameters,
    algorithm, options, order, step); for iterating algorithms the short real run that counts
    their iterations is skipped when the step is stable whatever the count
    (:func:`_clearly_stable`); the largest stable step is searched only for an unstable step.
    """
    try:
        key = _warning_key(system, algorithm, extrapolation, step, options, energy_correction)
    except (TypeError, ValueError):
        key = None
    if key is not None and key in _WARNINGS:
        return _WARNINGS[key]
    text = _stability_warning(system, algorithm, extrapolation, step, dict(options or {}), energy_correction)
    if key is not None:
        if len(_WARNINGS) >= _WARNINGS_KEPT:  # a long sweep in one worker: keep the newest answers only
            del _WARNINGS[next(iter(_WARNINGS))]
        _WARNINGS[key] = text
    return text


def _stability_warning(system: SystemDescription, algorithm: str, extrapolation: int, step: float,
                       options: dict[str, Any], energy_correction: bool = False) -> str | None:
    try:
        with StepMap(system) as step_map:
            with np.errstate(all="ignore"):
                if not energy_correction and _clearly_stable(step_map, algorithm, extrapolation, step, options):
                    return None
            result = step_map.analyse(algorithm, extrapolation, step, options=options, converged=False,
                                      energy_correction=energy_correction)
            if result.stable:
                return None
            if result.reason is not None and result.converges is False:
                check = iteration_check(step_map, algorithm, extrapolation, step, options)
                if check is not None and not check.converges:
                    largest = step_map.largest_stable_step(algorithm, extrapolation, step, options=options,
                                                           rtol=0.05)
                    return describe(check, algorithm, extrapolation, step, largest)
            if result.reason is not None and result.spectral_radius <= 1.0 + STABLE_MARGIN:
                return (f"{algorithm} coupling with extrapolation {extrapolation} at step {step:g} s: {result.reason}; "
                        f"try a smaller step, a larger max_iterations or newton coupling")
            # 5 %: the advice is a rough figure, and each bisection costs one measured map
            largest = step_map.largest_stable_step(algorithm, extrapolation, step, options=options, rtol=0.05,
                                                   energy_correction=energy_correction)
    except (StabilityError, ValueError, CosimError, FmuError):
        return None
    where = f" (the growing mode is in {', '.join(result.dominant_signals)})" if result.dominant_signals else ""
    iterated = f" with {result.iterations} iteration(s) per step" if result.iterations is not None else ""
    corrected = " with the energy correction" if energy_correction else ""
    advice = (f"the largest stable step is about {largest:.3g} s" if largest is not None
              else "no step down to 1e-7 s is stable")
    if energy_correction:
        advice += ("; or turn the energy correction off, without which this step is stable"
                   if _clearly_stable_uncorrected(system, algorithm, extrapolation, step, options)
                   else "; or turn the energy correction off")
    return (f"{algorithm} coupling with extrapolation {extrapolation}{corrected} is unstable at step {step:g} s"
            f"{iterated}: spectral radius {result.spectral_radius:.6g} per step > 1{where}, so the run will diverge; "
            f"{advice} (or use a more implicit algorithm)")


def _clearly_stable_uncorrected(system: SystemDescription, algorithm: str, extrapolation: int, step: float,
                                options: dict[str, Any]) -> bool:
    """Whether the same run without the energy correction is stable (for the warning's advice)."""
    return stability_warning(system, algorithm, extrapolation, step, options=options) is None
