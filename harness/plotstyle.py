"""One plot style for every study and reproduction figure: a reader can trust the legend.

One colour per algorithm (:data:`ALGORITHM_COLOURS`), one line style and marker per
extrapolation order (:data:`ORDER_STYLES`), black references, tick helpers that never overlap
or use offset labels, shared legends in a row of their own, and :func:`save_figure`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # matplotlib is imported only by the functions that draw
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["ALGORITHM_COLOURS", "ORDER_STYLES", "REFERENCE_COLOUR", "EXTRA_COLOURS", "algorithm_colour",
           "series_style", "series_label", "step_ticks", "decade_ticks", "plain_axis", "log_ticks", "ce_ticks", "panels", "shared_legend",
           "save_figure", "COINCIDE_RTOL", "coinciding", "over_style",
           "coincidence_note", "value_labels"]

#: Colour of each master algorithm (Okabe-Ito palette: distinct also for colour-blind readers).
ALGORITHM_COLOURS: dict[str, str] = {
    "jacobi": "#0072B2",        # blue
    "gauss-seidel": "#D55E00",  # vermilion
    "iterative": "#009E73",     # bluish green
    "newton": "#CC79A7",        # reddish purple
}
#: Colours for series that are not an algorithm (wavelengths, parameters), in order of use.
EXTRA_COLOURS: tuple[str, ...] = ("#E69F00", "#56B4E9", "#F0E442", "#000000", "#999999")
#: Colour of reference solutions (monolithic, harmonic).
REFERENCE_COLOUR = "black"
#: Line style and marker of each extrapolation order p (0: held inputs).
ORDER_STYLES: dict[int, dict[str, Any]] = {
    0: {"linestyle": ":", "marker": "s"},
    1: {"linestyle": "--", "marker": "^"},
    2: {"linestyle": "-", "marker": "o"},
}


def algorithm_colour(algorithm: str) -> str:
    """The colour of ``algorithm`` (a name of :data:`railcosim.cosim.ALGORITHMS`).

    Raises
    ------
    ValueError
        For an algorithm without a colour, naming it.
    """
    try:
        return ALGORITHM_COLOURS[algorithm]
    except KeyError:
        raise ValueError(f"algorithm = {algorithm!r}: no plot colour; known: {', '.join(ALGORITHM_COLOURS)}") from None


def series_style(algorithm: str, order: int | None = None, *, markersize: float = 5.0) -> dict[str, Any]:
    """Keyword arguments of ``Axes.plot`` for the series of ``algorithm`` at extrapolation ``order``.

    ``order=None`` gives a solid line with round markers in the algorithm's colour (for
    plots that do not vary the order).
    """
    if order is not None and order not in ORDER_STYLES:
        raise ValueError(f"extrapolation order = {order!r}: must be one of {sorted(ORDER_STYLES)}")
    style = dict(ORDER_STYLES[order]) if order is not None else {"linestyle": "-", "marker": "o"}
    return {"color": algorithm_colour(algorithm), "markersize": markersize, **style}


def series_label(algorithm: str, order: int | None = None, extra: str = "") -> str:
    """``"gauss-seidel p=1"`` (plus ``extra`` after a colon), the label every figure uses."""
    text = algorithm if order is None else f"{algorithm} p={order}"
    return f"{text}: {extra}" if extra else text


#: Two series whose values differ by less than this (relative, at every point) are drawn on top of each
#: other: on a log axis spanning decades that is well under a marker's size.
COINCIDE_RTOL = 0.02


def coinciding(series: Sequence[tuple[str, Sequence[float], Sequence[float]]],
               rtol: float = COINCIDE_RTOL) -> dict[str, tuple[str, float]]:
    """Which series, drawn in the given order, would hide an earlier one.

    Parameters
    ----------
    series : sequence of (label, x, y)
        In drawing order (a later series is drawn over an earlier one).
    rtol : float
        Largest relative difference ``|y_later / y_earlier - 1|`` at every point for two series to
        coincide; they must have the same x values.

    Returns
    -------
    dict
        ``{later label: (earlier label, largest relative difference)}``, each later series paired
        with the first earlier one it coincides with.
    """
    import numpy as np

    found: dict[str, tuple[str, float]] = {}
    for k, (label, x, y) in enumerate(series):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        for earlier, x0, y0 in series[:k]:
            x0, y0 = np.asarray(x0, dtype=float), np.asarray(y0, dtype=float)
            if x.size == 0 or x.shape != x0.shape or not np.array_equal(x, x0) or np.any(y0 == 0.0):
                continue
            difference = float(np.max(np.abs(y / y0 - 1.0)))
            if difference <= rtol:
                found[label] = (earlier, difference)
                break
    return found


def over_style(style: dict[str, Any]) -> dict[str, Any]:
    """``style`` for a series drawn over one it coincides with: hollow, larger markers and a thinner line,
    so that the series beneath still shows inside them."""
    return {**style, "markerfacecolor": "none", "markersize": 1.8 * float(style.get("markersize", 5.0)),
            "markeredgewidth": 1.3, "linewidth": 0.9}


def coincidence_note(hidden: dict[str, dict[str, tuple[str, float]]]) -> str:
    """One legend line per pair of algorithms whose series coincide: which, at which orders, to what.

    Parameters
    ----------
    hidden : dict
        Per panel, :func:`coinciding` of its series (labels as :func:`series_label` writes them).

    Returns
    -------
    str
        ``"newton p=0, 1 (hollow markers) lie on iterative p=0, 1: they differ by at most 7e-06
        (relative)"``, one line per pair; empty if nothing coincides.
    """
    groups: dict[tuple[str, str], tuple[list[tuple[str, str]], float]] = {}
    for found in hidden.values():
        for later, (earlier, difference) in found.items():
            (algorithm, order), (beneath, under) = (label.partition(" p=")[::2] for label in (later, earlier))
            pairs, largest = groups.get((algorithm, beneath), ([], 0.0))
            groups[(algorithm, beneath)] = (sorted(set(pairs) | {(order, under)}), max(largest, difference))

    def name(algorithm: str, orders: list[str]) -> str:
        return f"{algorithm} p={', '.join(orders)}" if any(orders) else algorithm

    return "\n".join(f"{name(algorithm, [p for p, _ in pairs])} (hollow markers) lie on "
                     f"{name(beneath, [q for _, q in pairs])}: they differ by at most {largest:.1g} (relative)"
                     for (algorithm, beneath), (pairs, largest) in groups.items())


def value_labels(axis: Axes, xs: Sequence[float], ys: Sequence[float], texts: Sequence[str], *,
                 offset: float = 8.0, edge: float = 0.15, **text_style: Any) -> list[Any]:
    """Write ``texts[i]`` next to the point ``(xs[i], ys[i])`` of ``axis``, inside the axes.

    A label goes above its point, or below it where the point is in the top ``edge`` of the y range;
    centred on it, or starting at it (ending at it) where the point is in the left (right) ``edge`` of
    the x range, so that no label crosses the frame. Call it after the limits are set; linear axes
    (a log quantity drawn as its log10 is linear).

    Parameters
    ----------
    axis : matplotlib.axes.Axes
        The axes.
    xs, ys : sequence of float
        The points, in data coordinates.
    texts : sequence of str
        One label per point.
    offset : float
        Distance from the point to the label, points (1/72 in).
    edge : float
        Fraction of each axis' range near its ends where the label turns inwards.
    **text_style
        Passed to ``Axes.annotate`` (``fontsize``, ``color``, ``bbox``, ``zorder``...).

    Returns
    -------
    list of matplotlib.text.Annotation
        The labels, in the order of the points.
    """
    (x0, x1), (y0, y1) = axis.get_xlim(), axis.get_ylim()
    labels = []
    for x, y, text in zip(xs, ys, texts, strict=True):
        fx, fy = (x - x0) / (x1 - x0), (y - y0) / (y1 - y0)
        below = fy > 1.0 - edge
        ha, dx = ("left", -0.5 * offset) if fx < edge else ("right", 0.5 * offset) if fx > 1.0 - edge else \
            ("center", 0.0)
        labels.append(axis.annotate(text, (x, y), textcoords="offset points", xytext=(dx, -offset if below else offset),
                                    ha=ha, va="top" if below else "bottom", **text_style))
    return labels


def _format_seconds(value: float) -> str:
    """A step in s as a short label: ``"40 µs"``, ``"0.8 ms"``, ``"4 ms"``, ``"0.1 s"``."""
    if value >= 0.1:
        return f"{value:.3g} s"
    if value >= 1e-4:
        return f"{value * 1e3:.3g} ms"
    return f"{value * 1e6:.3g} µs"


def step_ticks(axis: Axes, values: Iterable[float], which: str = "x") -> None:
    """Major ticks of a log axis at ``values`` (steps in s), labelled in s/ms/µs, no minor labels.

    Used on every step axis: matplotlib labels the minor ticks of a log axis spanning less
    than about two decades, and those labels overlap.
    """
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    ticks = sorted({float(v) for v in values})
    target = axis.xaxis if which == "x" else axis.yaxis
    target.set_major_locator(FixedLocator(ticks))
    target.set_major_formatter(_fixed_labels([_format_seconds(t) for t in ticks], ticks))
    target.set_minor_locator(NullLocator())
    target.set_minor_formatter(NullFormatter())
    if which == "x" and len(ticks) > 4:
        for label in axis.get_xticklabels():
            label.set_rotation(30)
            label.set_horizontalalignment("right")


def _fixed_labels(labels: Sequence[str], ticks: Sequence[float]) -> Any:
    """A formatter writing labels[i] at ticks[i] and nothing elsewhere."""
    from matplotlib.ticker import FuncFormatter

    table = dict(zip(ticks, labels, strict=True))
    return FuncFormatter(lambda value, _position: table.get(float(value), ""))


def decade_ticks(axis: Axes, which: str = "x") -> None:
    """Ticks of a log axis at whole decades only (``10^-3``), minor ticks unlabelled."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

    target = axis.xaxis if which == "x" else axis.yaxis
    target.set_major_locator(LogLocator(base=10.0, numticks=12))
    target.set_major_formatter(LogFormatterSciNotation(base=10.0))
    target.set_minor_locator(LogLocator(base=10.0, subs=tuple(range(2, 10)), numticks=12))
    target.set_minor_formatter(NullFormatter())


def log_ticks(axis: Axes, which: str = "y") -> None:
    """Ticks of a log axis spanning a decade or two at 1, 2, 5 x 10^k (within a decade also 1.5, 3, 7),
    labelled as plain numbers.

    Call it after drawing: the ticks are placed within the axis' current limits.
    """
    import math

    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    target = axis.yaxis if which == "y" else axis.xaxis
    low, high = axis.get_ylim() if which == "y" else axis.get_xlim()
    mantissas = (1.0, 2.0, 5.0) if high / low > 10.0 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0)  # >= 3 labels
    ticks = [m * 10.0 ** k for k in range(math.floor(math.log10(low)) - 1, math.ceil(math.log10(high)) + 1)
             for m in mantissas if low <= m * 10.0 ** k <= high]
    target.set_major_locator(FixedLocator(ticks))
    target.set_major_formatter(FuncFormatter(lambda value, _position: f"{value:g}"))
    target.set_minor_formatter(NullFormatter())


def ce_ticks(axis: Axes, step: float = 5e4) -> None:
    """x ticks of a ``Ce`` axis every ``step`` N s/m, labelled ``0, 5e4, 1e5, ...`` (no overlap, no offset)."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    axis.xaxis.set_major_locator(MultipleLocator(step))
    axis.xaxis.set_major_formatter(FuncFormatter(lambda value, _position: "0" if value == 0 else f"{value:.2g}"
                                                 .replace("e+0", "e")))


def plain_axis(axis: Axes, which: str = "y") -> None:
    """No offset or scientific multiplier on a linear axis: every tick label is the value itself."""
    from matplotlib.ticker import ScalarFormatter

    formatter = ScalarFormatter(useOffset=False)
    formatter.set_scientific(False)
    (axis.yaxis if which == "y" else axis.xaxis).set_major_formatter(formatter)


def panels(ncols: int, nrows: int = 1, *, figsize: tuple[float, float], legend_height: float = 0.22,
           sharex: bool = False, sharey: bool = False) -> tuple[Figure, Any, Axes]:
    """A figure of ``nrows x ncols`` panels with a row below them for one shared legend.

    The legend row is an ordinary (invisible) subplot, so ``tight_layout`` (which
    :func:`save_figure` calls) makes room for the legend instead
    of drawing it over the x labels. ``legend_height`` is the legend row's height relative
    to one panel row.

    Returns
    -------
    figure, axes, legend_axis
        ``axes`` is a 1-d array for one row (or one column), 2-d otherwise, as
        ``plt.subplots`` gives; fill the legend with :func:`shared_legend`.
    """
    import matplotlib.pyplot as plt
    import numpy as np

    figure = plt.figure(figsize=figsize)
    grid = figure.add_gridspec(nrows + 1, ncols, height_ratios=[1.0] * nrows + [legend_height])
    axes = np.empty((nrows, ncols), dtype=object)
    for row in range(nrows):
        for column in range(ncols):
            shared = {}
            if sharex and (row or column):
                shared["sharex"] = axes[0, 0]
            if sharey and (row or column):
                shared["sharey"] = axes[0, 0]
            axes[row, column] = figure.add_subplot(grid[row, column], **shared)
    legend_axis = figure.add_subplot(grid[nrows, :])
    legend_axis.axis("off")
    if nrows == 1 or ncols == 1:
        axes = axes.reshape(-1)
    return figure, axes, legend_axis


def shared_legend(legend_axis: Axes, axes: Iterable[Axes], *, ncol: int | None = None, fontsize: float = 8,
                  title: str | None = None) -> None:
    """One legend for the whole figure, in the legend row of :func:`panels`.

    Labels are taken once each from the labelled artists of all ``axes``, in the order first
    drawn (so every series drawn on any panel is in it).
    """
    handles, labels = [], []
    for axis in axes:
        for handle, label in zip(*axis.get_legend_handles_labels(), strict=True):
            if label not in labels and not label.startswith("_"):
                handles.append(handle)
                labels.append(label)
    if handles:
        legend_axis.legend(handles, labels, loc="center", ncol=ncol or min(len(labels), 4), fontsize=fontsize,
                           frameon=False, title=title, title_fontsize=fontsize)


def save_figure(figure: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write and close a matplotlib figure.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        The figure; it is closed afterwards (also if writing fails), so loops that draw many
        plots do not keep them all in memory.
    path : path
        Output file; its format follows the suffix (``.png``). Missing folders are created.
    dpi : int
        Resolution (110: readable plots of a few hundred kB).

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        figure.tight_layout()
        figure.savefig(path, dpi=dpi)
    finally:
        plt.close(figure)
    return path
