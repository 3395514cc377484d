"""Step control of the period means a run's summary reports (mean powers), against the mean, not the peak.

A power that mostly flows back and forth has a period mean far below its peak: the aerodynamic
input power of the paper's Case II at Ce = 0 has a mean 1/721 of its peak. A signal's error
measured against the signal's own magnitude then bounds the mean only to 721 x the tolerance.
:class:`MeanScales` measures the error of such an integrand against the magnitude of the mean
it feeds (its running mean over the last averaging window), so that the mean a user reads is
held to the tolerance; :meth:`MeanScales.report` says which means could not be held that way
(a mean below ``floor`` times the peak of its integrand, a zero mean).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["MeanScales", "DEFAULT_MEAN_FLOOR", "MIN_CANCELLATION", "validate_summary_means", "output_positions",
           "slaves_to_pull"]

#: Fraction of the peak of its integrand below which a mean's scale does not fall (``mean_floor``).
#: A mean below it is not held to the tolerance: its error is bounded by ``tol * floor * peak``.
DEFAULT_MEAN_FLOOR = 1e-4
#: Smallest cancellation factor :meth:`MeanScales.cancellation` credits: the signed local errors of a
#: window may cancel by chance, and the factor is measured on the past window, so it is never trusted further.
MIN_CANCELLATION = 1e-2


def output_positions(coupling: Any, names: Sequence[str], label: str) -> list[int]:
    """Positions of ``instance.output`` names among the coupling's outputs.

    Raises
    ------
    ValueError
        ``{label}[i] = 'name': not an output of the system`` (with close matches).
    """
    outputs = {name: k for k, name in enumerate(coupling.output_names)}
    positions = []
    for i, name in enumerate(names):
        if name not in outputs:
            import difflib

            close = difflib.get_close_matches(str(name), list(outputs), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ValueError(f"{label}[{i}] = {name!r}: not an output of the system{hint}")
        positions.append(outputs[name])
    return positions


def slaves_to_pull(coupling: Any, positions: Sequence[int]) -> list[int]:
    """The slaves whose outputs at ``positions`` are not coupled: they are not read after a step, so read them."""
    offsets = np.asarray(coupling.output_offsets)
    coupled = set(np.asarray(coupling.source_index).tolist())
    return sorted({int(np.searchsorted(offsets, k, side="right")) - 1 for k in positions if k not in coupled})


class _WindowMax:
    """The largest magnitude of a vector over the last window, kept in buckets of ``window / 8`` (as SignalScales)."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._buckets: list[tuple[int, np.ndarray]] = []

    def add(self, bucket: int, values: np.ndarray) -> None:
        magnitude = np.abs(values)
        if self._buckets and self._buckets[-1][0] == bucket:
            np.maximum(self._buckets[-1][1], magnitude, out=self._buckets[-1][1])
        else:
            self._buckets.append((bucket, magnitude.copy()))
        while self._buckets[0][0] < bucket - 8:
            self._buckets.pop(0)

    def largest(self) -> np.ndarray:
        largest = np.zeros(self._size)
        for _, magnitude in self._buckets:
            np.maximum(largest, magnitude, out=largest)
        return largest


def validate_summary_means(owner: str, means: Any, window: Any, floor: Any) -> dict[str, tuple[str, ...]] | None:
    """Check ``summary_means``, ``summary_window`` and ``mean_floor`` of a controller.

    Returns ``summary_means`` as a dict of tuples (``None`` when not given).

    Raises
    ------
    ValueError
        Naming the field and the value.
    """
    if window is not None and (isinstance(window, bool) or not isinstance(window, (int, float))
                               or not (math.isfinite(window) and window > 0)):
        raise ValueError(f"{owner} step control: summary_window = {window!r} must be a finite number > 0 (s)")
    if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not (math.isfinite(floor) and 0 < floor < 1):
        raise ValueError(f"{owner} step control: mean_floor = {floor!r} must be a number in (0, 1)")
    if means is None:
        return None
    if not isinstance(means, Mapping) or not means:
        raise ValueError(f"{owner} step control: summary_means = {means!r} must map quantity names to lists of "
                         "instance.output names")
    checked: dict[str, tuple[str, ...]] = {}
    for name, outputs in means.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{owner} step control: summary_means key {name!r} must be a non-empty string")
        if isinstance(outputs, str) or not isinstance(outputs, Sequence) or not outputs \
                or not all(isinstance(output, str) and output for output in outputs):
            raise ValueError(f"{owner} step control: summary_means[{name!r}] = {outputs!r} must be a non-empty list "
                             "of instance.output names")
        checked[name] = tuple(outputs)
    return checked


class MeanScales:
    """Running period means of sums of outputs, and the error of those sums against the mean's magnitude.

    Quantity ``k`` is ``P_k(t) = sum of its outputs``; the summary reports its mean over the
    last ``window`` seconds. At every accepted point the mean over exactly ``[t - window, t]``
    (the whole run while it is shorter) is updated from the trapezoidal integral of the accepted
    points. The error estimate ``e_k`` of ``P_k`` at the end of a step is measured against
    ``(atol + rtol) * m_k / c_k`` with ``m_k = max(|mean_k|, floor * peak_k)``, ``|mean_k|`` the
    largest magnitude of the running mean over the last window (a start transient's running mean
    crosses zero; the steady state's is constant), ``peak_k`` the largest ``|P_k|`` over the same
    window, and ``c_k`` the cancellation factor of the window's
    accepted estimates: ``|sum e h| / (span * max |e|)`` (in ``[MIN_CANCELLATION, 1]``). What
    the mean's error is made of is the signed sum of the samples' errors over the window, and
    most of a back-and-forth power's error oscillates with it and cancels: with every step's
    ``c |e| <= tol m`` the window's signed error ``|sum e h| / span`` is at most ``tol m``,
    whatever the peak.

    Parameters
    ----------
    coupling : Coupling
        The run's coupling (its output names and buffers).
    quantities : mapping of str -> sequence of str
        Quantity name -> the ``instance.output`` names summed (any outputs, coupled or not).
    window : float, optional
        Averaging window in s (the excitation period); ``None``: the whole run.
    floor : float
        Fraction of the peak below which a scale does not fall (:data:`DEFAULT_MEAN_FLOOR`).

    Raises
    ------
    ValueError
        An output that is not in the system (naming ``summary_means[name][i]`` and the value).
    """

    def __init__(self, coupling: Any, quantities: Mapping[str, Sequence[str]], window: float | None = None,
                 floor: float = DEFAULT_MEAN_FLOOR) -> None:
        self.coupling = coupling
        self.names = tuple(quantities)
        columns: list[int] = []
        rows: list[int] = []
        for row, (quantity, names) in enumerate(quantities.items()):
            positions = output_positions(coupling, names, f"summary_means[{quantity!r}]")
            rows += [row] * len(positions)
            columns += positions
        self._index = np.asarray(sorted(set(columns)), dtype=np.intp)
        position = {k: j for j, k in enumerate(self._index.tolist())}
        self._sum = np.zeros((len(self.names), self._index.size))
        for row, column in zip(rows, columns, strict=True):
            self._sum[row, position[column]] += 1.0
        self._pull = slaves_to_pull(coupling, self._index.tolist())
        self.window = window
        self.floor = floor
        self._start: float | None = None
        self._last: tuple[float, np.ndarray] | None = None
        self._integral = np.zeros(len(self.names))
        # accepted points (t, integral from the start to t): what the mean over [t - window, t] is read from
        self._points: deque[tuple[float, np.ndarray]] = deque()
        size = len(self.names)
        self._peaks = _WindowMax(size)  # the largest |P| over the window
        # the accepted steps' error estimates over the window: (t, h, h e); their signed sum and span
        self._errors: deque[tuple[float, float, np.ndarray]] = deque()
        self._signed = np.zeros(len(self.names))
        self._span = 0.0
        self._error_peaks = _WindowMax(size)  # the largest |e| over the window
        self._difference = np.zeros(len(self.names))
        self._mean_peaks = _WindowMax(size)  # the largest |running mean| over the window

    def values(self) -> np.ndarray:
        """Current values of the quantities (unconnected outputs are read first)."""
        for i in self._pull:
            self.coupling.slaves[i].pull_outputs()
        return self._sum @ self.coupling.Y[self._index]

    def _bucket(self, t: float) -> int:
        return 0 if self.window is None else math.floor(t / (self.window / 8))

    def accept(self, t: float, values: np.ndarray) -> None:
        """Take the values at an accepted point ``t`` (and the error :meth:`norm` last estimated) into the
        running means, peaks and error statistics."""
        if self._last is None:
            self._start = t
        else:
            t0, v0 = self._last
            self._integral = self._integral + 0.5 * (t - t0) * (v0 + values)
            self._accept_error(t, t - t0)
        self._last = (t, np.array(values, dtype=float))
        self._points.append((t, self._integral))
        if self.window is not None:  # keep one point at or before t - window, for the interpolation there
            while len(self._points) > 2 and self._points[1][0] <= t - self.window:
                self._points.popleft()
        bucket = self._bucket(t)
        self._peaks.add(bucket, values)
        self._mean_peaks.add(bucket, self.means())

    def _accept_error(self, t: float, h: float) -> None:
        error = self._difference
        weighted = h * error
        self._errors.append((t, h, weighted))
        self._signed = self._signed + weighted
        self._span += h
        if self.window is not None:
            while len(self._errors) > 1 and self._errors[0][0] <= t - self.window:
                _, old_h, old = self._errors.popleft()
                self._signed = self._signed - old
                self._span -= old_h
        self._error_peaks.add(self._bucket(t), error)

    def cancellation(self) -> np.ndarray:
        """``c_k = |sum e h| / (span max |e|)`` over the window's accepted steps, in ``[MIN_CANCELLATION, 1]``."""
        if not self._errors or not self._span > 0:
            return np.ones(len(self.names))
        largest = self._error_peaks.largest()
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = np.abs(self._signed) / (self._span * largest)
        return np.clip(np.where(largest > 0, factor, 1.0), MIN_CANCELLATION, 1.0)

    def means(self) -> np.ndarray:
        """The running means (over ``[t - window, t]``, or since the start while the run is shorter), W."""
        if self._last is None:
            return np.zeros(len(self.names))
        t, integral = self._last[0], self._integral
        first_t, first = self._points[0]
        if self.window is not None and first_t < t - self.window and len(self._points) > 1:
            next_t, following = self._points[1]
            fraction = (t - self.window - first_t) / (next_t - first_t)
            first_t, first = t - self.window, first + fraction * (following - first)
        span = t - first_t
        return (integral - first) / span if span > 0 else np.array(self._last[1])

    def peaks(self) -> np.ndarray:
        """The largest ``|P_k|`` over the window (at least its current value)."""
        peak = self._peaks.largest()
        return peak if self._last is None else np.maximum(peak, np.abs(self._last[1]))

    def scales(self, values: np.ndarray) -> np.ndarray:
        """``m_k = max(|mean_k|, floor * peak_k)`` (the largest running mean of the window; the peak at least
        ``|values|``)."""
        peak = np.maximum(self.peaks(), np.abs(values))
        mean = np.maximum(np.abs(self.means()), self._mean_peaks.largest())
        return np.maximum(mean, self.floor * peak)

    def norm(self, new: np.ndarray, old: np.ndarray, rtol: float, atol: float, divisor: float = 1.0) -> float:
        """``max_k c_k |e_k| / ((atol + rtol) m_k)`` with ``e = (new - old) / divisor`` (the step's error
        estimate, kept for :meth:`accept`); 0 where ``e_k`` is exactly 0 (a zero quantity)."""
        if new.size == 0:
            return 0.0
        self._difference = (new - old) / divisor
        difference = np.abs(self._difference) * self.cancellation()
        scale = (atol + rtol) * self.scales(new)
        return float(np.max(np.where(difference > 0, difference / np.maximum(scale, 1e-300), 0.0)))

    def report(self) -> dict[str, dict[str, Any]]:
        """Whether each mean was held to the tolerance over the last window, with its mean and peak (W).

        ``controlled`` is false when ``|mean| < floor * peak``: the scale was the floor, so the
        mean's error is bounded only by ``tol * floor * peak`` (a mean of zero, or a power that
        mostly flows back and forth); a quantity that is exactly zero throughout is controlled
        (its error is zero).
        """
        means, peaks = self.means(), self.peaks()
        report: dict[str, dict[str, Any]] = {}
        for name, mean, peak in zip(self.names, means.tolist(), peaks.tolist(), strict=True):
            controlled = peak == 0.0 or abs(mean) >= self.floor * peak
            entry: dict[str, Any] = {"controlled": bool(controlled), "mean": mean, "peak": peak}
            if not controlled:
                entry["reason"] = (f"its mean ({mean:.3g}) is below mean_floor = {self.floor:g} x the peak of "
                                   f"its integrand ({peak:.3g}): its error is bounded only by tol x {self.floor * peak:.3g}")
            report[name] = entry
        return report
