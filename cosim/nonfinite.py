"""Which instance returned a non-finite output: the one blamed when a run meets an inf or a NaN.

Under Gauss-Seidel (and within the iterations of iterative and Newton coupling) a NaN that one
instance returns reaches the inputs of the instances stepped after it, and through them their
outputs, within the same step; the first non-finite value in the output vector is then often not
the culprit's. The instance that returned it is the one whose outputs are not finite although
every input it was given was: its inputs are the values it stepped on (the master's input array
keeps them until the next push), so no extra work is done on the stepping path.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .coupling import Coupling
from .errors import CosimError, FmuError

__all__ = ["non_finite_output", "non_finite_error", "refused_non_finite"]


def non_finite_output(coupling: Coupling, order: Sequence[int] | None = None) -> tuple[int, int, bool] | None:
    """``(slave index, index in Y, inputs finite)`` of the non-finite output to blame; ``None``: all are finite.

    Parameters
    ----------
    coupling : Coupling
        Right after the step (or the iteration's sweep) that produced the outputs.
    order : sequence of int, optional
        The stepping order (Gauss-Seidel's sequence); the declaration order by default. Among the
        instances with a non-finite output, the first in this order whose inputs were all finite is
        blamed; where every such instance was given a non-finite input too, the first of them. Slaves
        the order leaves out (sources an iteration steps first) come after it.
    """
    y = coupling.Y
    bad = ~np.isfinite(y)
    if not bad.any():
        return None
    offsets, in_offsets = getattr(coupling, "output_offsets", None), getattr(coupling, "input_offsets", None)
    if offsets is None or in_offsets is None:  # a coupling that does not say whose outputs are whose: the first
        return 0, int(np.flatnonzero(bad)[0]), True
    inputs = coupling.inputs
    first: tuple[int, int, bool] | None = None
    everyone = range(len(offsets) - 1)
    listed = list(everyone) if order is None else [int(i) for i in order]
    for i in listed + [i for i in everyone if i not in set(listed)]:  # any slave the order leaves out, last
        own = np.flatnonzero(bad[offsets[i]:offsets[i + 1]])
        if not own.size:
            continue
        finite_inputs = bool(np.isfinite(inputs[in_offsets[i]:in_offsets[i + 1]]).all())
        found = (int(i), int(offsets[i] + own[0]), finite_inputs)
        if finite_inputs:
            return found
        first = first or found
    return first


def non_finite_error(coupling: Coupling, t: float, order: Sequence[int] | None = None) -> CosimError | None:
    """The error naming the instance, the output and the time ``t`` (s) of the non-finite output to blame
    (:func:`non_finite_output`); ``None`` where every output is finite."""
    found = non_finite_output(coupling, order)
    if found is None:
        return None
    i, index, finite_inputs = found
    instance, variable = coupling.output_names[index].split(".", 1)
    count = int(np.count_nonzero(~np.isfinite(coupling.Y)))
    cause = ("check that FMU and its inputs, or whether the coupled system diverged before" if finite_inputs else
             "its inputs were not finite either: the coupled system diverged before, or an input came from outside "
             "the coupling")
    return CosimError(f"FMU instance {instance!r} returned {variable} = {float(coupling.Y[index])!r} at t = {t:.9g} s "
                      f"(a non-finite output; {count} in all): {cause}", time=t, instance=instance)


def refused_non_finite(coupling: Coupling, error: FmuError, t: float,
                       order: Sequence[int] | None = None) -> CosimError | None:
    """Where the instance whose call failed (``error``) was given a non-finite input that another
    instance returned, the error blaming that one (at ``t``, s) with the refusal appended; else ``None``."""
    names = [slave.name for slave in coupling.slaves]
    if error.instance not in names:
        return None
    failed = names.index(error.instance)
    start, stop = coupling.input_offsets[failed], coupling.input_offsets[failed + 1]
    if np.isfinite(coupling.inputs[start:stop]).all():
        return None  # it failed on finite inputs: its own error
    blamed = non_finite_error(coupling, t, order)
    if blamed is None or blamed.instance == error.instance:
        return None
    return CosimError(f"{blamed}; instance {error.instance!r}, given it as an input, then failed: {error}",
                      time=t, instance=blamed.instance, function=error.function, messages=error.messages)
