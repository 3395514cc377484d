"""The rate-companion convention: polynomial inputs through extra FMU inputs.

pythonfmu cannot provide ``fmi2SetRealInputDerivatives``, so an FMU that can follow an input
varying over the step declares, for an input ``x``, two companion inputs: ``x_rate`` (the
first time derivative over the next step) and ``x_rate2`` (the second), both 0 by default so
that an importer that knows nothing of them gets the input held. The index of an array
element stays at the end: ``unit_force[2]`` -> ``unit_force_rate[2]``.

This module is the one place where the naming rule lives: the FMU framework
(:mod:`railcosim.fmus.framework`) declares the companions with it, the master
(:mod:`railcosim.cosim`) drives them with it. It imports nothing, because it is bundled into
every FMU.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["RATE_SUFFIXES", "rate_name", "rate2_name", "companion_of"]

#: Suffixes of the first and second derivative companions (the longer one first, for matching).
RATE_SUFFIXES = ("_rate2", "_rate")


def _with_suffix(input_name: str, suffix: str) -> str:
    base, bracket, index = input_name.partition("[")
    return f"{base}{suffix}{bracket}{index}"


def rate_name(input_name: str) -> str:
    """``unit_force[2]`` -> ``unit_force_rate[2]``; ``aero_intensity`` -> ``aero_intensity_rate``."""
    return _with_suffix(input_name, "_rate")


def rate2_name(input_name: str) -> str:
    """``unit_force[2]`` -> ``unit_force_rate2[2]``: the second time derivative over the step."""
    return _with_suffix(input_name, "_rate2")


def companion_of(name: str, variables: Mapping[str, Any]) -> str | None:
    """The input that ``name`` is the ``*_rate``/``*_rate2`` companion of, if that input exists.

    ``variables`` maps variable names to objects with a ``causality`` attribute (fmpy's model
    variables); ``None`` when ``name`` is not a companion.
    """
    base, bracket, index = name.partition("[")
    for suffix in RATE_SUFFIXES:
        if base.endswith(suffix):
            original = f"{base[:-len(suffix)]}{bracket}{index}"
            variable = variables.get(original)
            if variable is not None and getattr(variable, "causality", None) == "input":
                return original
    return None
