"""``railcosim study stability``: the exact stability map of every master algorithm.

For the Sec. 4 vehicle, every algorithm, extrapolation order, macro step and ``Ce``: the
spectral radius of one macro step (:func:`railcosim.cosim.stability`), stable exactly when it
is below 1, written as ``stability.json``, ``stability.csv`` and ``stability.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from railcosim import cosim, fmus, physics

from .fmu_folders import prepare_fmus
from .progress import ProgressBar

__all__ = ["main", "stability_rows", "row_of", "plot", "stability_figure", "draws_contours", "point_label",
           "ALGORITHMS", "ORDERS", "STEPS", "CE_VALUES", "MIN_CONTOUR_POINTS"]

ALGORITHMS = ("jacobi", "gauss-seidel", "iterative", "newton")
ORDERS = (0, 1, 2)
#: macro steps, s (0.25 ms .. 32 ms, doubling)
STEPS = (2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3, 32e-3)
#: harvesting coefficients, N s/m
CE_VALUES = (1e4, 2e4, 5e4, 1e5, 2e5, 5e5, 1e6, 2e6, 5e6, 1e7)
QUICK_STEPS = (1e-3, 8e-3, 32e-3)
QUICK_CE = (1e4, 1e5, 1e6)
#: The fewest distinct values along each axis of the (H, Ce) grid for which :func:`plot` draws contours.
MIN_CONTOUR_POINTS = 8
#: Marker area of a point of a coarse grid (pt^2): a square that holds its value.
_POINT_SIZE = 1000.0


def _system(ce: float, fmu_dir: Path) -> cosim.SystemDescription:
    vehicle = physics.paper_example(harvesting_coefficient=ce)
    return fmus.vehicle_system(vehicle, physics.Excitation.case_track(), "full",
                               experiment=cosim.Experiment(0.0, 1.0, 1e-3), fmu_dir=fmu_dir)


def _rows_for_ce(ce: float, fmu_dir: str, steps: tuple[float, ...], algorithms: tuple[str, ...],
                 orders: tuple[int, ...]) -> list[dict[str, Any]]:
    """Every (algorithm, order, step) at one Ce, from one in-process set-up."""
    rows = []
    with cosim.StepMap(_system(ce, Path(fmu_dir))) as step_map:
        for algorithm in algorithms:
            for order in orders:
                for step in steps:
                    rows.append(row_of(step_map.analyse(algorithm, order, step), ce))
    return rows


def row_of(result: cosim.StabilityResult, ce: float) -> dict[str, Any]:
    """The study's row of one analysed point (the keys of the module docstring).

    ``stable`` is :attr:`~railcosim.cosim.StabilityResult.stable`: the spectral radius is at most
    1 *and* a run with these settings goes on (an iteration that misses its tolerance within
    ``max_iterations`` stops the run: ``converges`` false, ``reason`` says so).
    """
    rho = result.spectral_radius
    return {"algorithm": result.algorithm, "extrapolation": result.extrapolation, "step": result.step, "Ce": ce,
            "spectral_radius": rho if math.isfinite(rho) else None,
            "stable": result.stable, "iterations": result.iterations,
            "converged_spectral_radius": result.converged_spectral_radius,
            "dominant_signals": list(result.dominant_signals), "converges": result.converges,
            "iteration_spectral_radius": result.iteration_spectral_radius, "reason": result.reason}


def stability_rows(fmu_dir: Path, *, steps: tuple[float, ...] = STEPS, ce_values: tuple[float, ...] = CE_VALUES,
                   algorithms: tuple[str, ...] = ALGORITHMS, orders: tuple[int, ...] = ORDERS,
                   progress=None, workers: int | None = None) -> list[dict[str, Any]]:
    """One row per (algorithm, order, step, Ce), sorted so; one worker process per core.

    Processes, not threads: every slave call holds the GIL. The rows do not depend on the
    number of workers (each point is measured on its own).
    """
    workers = max(1, min(len(ce_values) * len(algorithms), workers or os.cpu_count() or 1))
    per_ce = len(algorithms) * len(orders) * len(steps)
    total = per_ce * len(ce_values)
    rows: list[dict[str, Any]] = []
    arguments = (str(fmu_dir), tuple(steps), tuple(algorithms), tuple(orders))
    if workers == 1:  # one set-up per Ce serves every algorithm
        for ce in ce_values:
            rows += _rows_for_ce(ce, *arguments)
            if progress is not None:
                progress(len(rows), total)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # One task per Ce (one set-up and one converged limit per (p, H) serve every algorithm) when
        # there are enough of them to keep the workers busy; else one per (Ce, algorithm), the
        # costly iterating algorithms first (longest first keeps the workers busy to the end).
        if len(ce_values) >= 2 * workers:
            tasks = [(ce, tuple(algorithms)) for ce in ce_values]
        else:
            heavy = sorted(algorithms, key=lambda a: a not in ("iterative", "newton"))
            tasks = [(ce, (algorithm,)) for algorithm in heavy for ce in ce_values]
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_rows_for_ce, ce, arguments[0], arguments[1], chosen, arguments[3])
                       for ce, chosen in tasks]
            for future in as_completed(futures):
                rows += future.result()
                if progress is not None:
                    progress(len(rows), total)
    rank = {name: k for k, name in enumerate(algorithms)}
    return sorted(rows, key=lambda r: (rank[r["algorithm"]], r["extrapolation"], r["step"], r["Ce"]))


def draws_contours(steps: Sequence[float], ce_values: Sequence[float]) -> bool:
    """Whether :func:`plot` draws contours over a grid of these ``steps`` and ``ce_values``.

    Only on a grid of at least :data:`MIN_CONTOUR_POINTS` distinct values along each axis: between
    fewer points a contour is made up by the interpolation, so a coarse grid (``--quick``: 3 x 3) is
    drawn as its points, coloured by the spectral radius and labelled with it.
    """
    return min(len(set(steps)), len(set(ce_values))) >= MIN_CONTOUR_POINTS


def point_label(rho: float | None) -> str:
    """The value written at a point of a coarse grid: 4 significant digits below 10 (the colour levels
    0.999 and 1.001 must be told apart), ``"overflow"`` where the radius could not be measured."""
    if rho is None or not math.isfinite(rho):
        return "overflow"
    return f"{rho:.4g}" if rho < 10.0 else f"{rho:.3g}"


def plot(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write :func:`stability_figure` of ``rows`` to ``path`` (PNG); returns ``path``."""
    import matplotlib.pyplot as plt

    figure = stability_figure(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        figure.savefig(path, dpi=110)
    finally:
        plt.close(figure)
    return path


def stability_figure(rows: list[dict[str, Any]]) -> Any:
    """The spectral radius over (H, Ce), one panel per algorithm and order: contours with the boundary
    rho = 1 on a fine grid, coloured points labelled with their value on a coarse one (:func:`draws_contours`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm

    algorithms = [a for a in ALGORITHMS if any(r["algorithm"] == a for r in rows)]
    orders = sorted({r["extrapolation"] for r in rows})
    steps = sorted({r["step"] for r in rows})
    ces = sorted({r["Ce"] for r in rows})
    contours = draws_contours(steps, ces)
    levels = [0.0, 0.9, 0.97, 0.99, 0.999, 1.0, 1.001, 1.01, 1.1, 2.0, 10.0]
    cmap = plt.get_cmap("RdYlGn_r", len(levels) - 1)
    norm = BoundaryNorm(levels, cmap.N)
    mass = physics.SuspensionUnit().bogie_mass
    figure, axes = plt.subplots(len(algorithms), len(orders), figsize=(4.2 * len(orders) + 1.2, 3.3 * len(algorithms)),
                                sharex=True, sharey=True, squeeze=False)
    h_ms = np.array(steps) * 1e3
    for i, algorithm in enumerate(algorithms):
        for j, order in enumerate(orders):
            axis = axes[i, j]
            grid = np.full((len(ces), len(steps)), np.nan)
            stops = np.zeros((len(ces), len(steps)), dtype=bool)  # the iteration misses its tolerance: a run stops
            for r in rows:
                if r["algorithm"] == algorithm and r["extrapolation"] == order:
                    rho = r["spectral_radius"]
                    grid[ces.index(r["Ce"]), steps.index(r["step"])] = 1e3 if rho is None else rho
                    stops[ces.index(r["Ce"]), steps.index(r["step"])] = r.get("converges") is False
            hh, cc = np.meshgrid(h_ms, ces)
            draw = _contour_panel if contours else _point_panel
            mesh = draw(axis, h_ms, np.array(ces), grid, stops, cmap, norm, levels)
            if stops.any():
                axis.scatter(hh[stops], cc[stops], s=40 if contours else _POINT_SIZE, facecolors="none", edgecolors="b",
                             marker="s", linewidths=1.0 if contours else 1.6, clip_on=False, zorder=4)
            axis.set_xscale("log")
            axis.set_yscale("log")
            if not contours:  # room around the points on the edges and their labels
                axis.set_xlim(h_ms[0] / 1.8, h_ms[-1] * 1.8)
                axis.set_ylim(ces[0] / 2.5, ces[-1] * 2.5)
            axis.set_xticks(h_ms)
            axis.set_xticklabels([f"{h:g}" for h in h_ms], fontsize=7)
            axis.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
            axis.tick_params(axis="y", labelsize=7)
            axis.set_title(f"{algorithm}, p = {order}", fontsize=9)
            if i == len(algorithms) - 1:
                axis.set_xlabel("macro step H [ms]", fontsize=8)
            if j == 0:
                axis.set_ylabel("Ce [N s/m]", fontsize=8)
    figure.tight_layout(rect=(0.0, 0.0, 0.9, 0.96))  # room for the colour bar on the right and the title
    bar = figure.colorbar(mesh, cax=figure.add_axes((0.915, 0.15, 0.015, 0.7)), ticks=levels)
    bar.ax.set_yticklabels([f"{level:g}" for level in levels])
    bar.set_label("spectral radius of one macro step (" + (
        "black line: rho = 1; x: unstable point, dot: stable" if contours else
        f"coarse grid, each point with its rho, bold: unstable; no contours between fewer than "
        f"{MIN_CONTOUR_POINTS} x {MIN_CONTOUR_POINTS} points") + "; blue square: iteration does not converge, "
        "run stops)", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    figure.suptitle("Exact stability of the master algorithms (Sec. 4 vehicle, full model; iterative and newton: "
                    f"the iterations a run does); bogie mass m = {mass:g} kg", fontsize=10)
    return figure


def _contour_panel(axis: Any, h_ms: np.ndarray, ces: np.ndarray, grid: np.ndarray, stops: np.ndarray, cmap: Any,
                   norm: Any, levels: list[float]) -> Any:
    """A fine grid: filled contours of rho, the line rho = 1, a dot at each stable point, x at each unstable one
    (the caller marks the ``stops``, as on a coarse grid)."""
    mesh = axis.contourf(h_ms, ces, np.clip(grid, 0.0, 9.99), levels=levels, cmap=cmap, norm=norm)
    if len(h_ms) > 1 and len(ces) > 1 and np.nanmin(grid) < 1.0 < np.nanmax(grid):
        axis.contour(h_ms, ces, grid, levels=[1.0], colors="k", linewidths=2.0)
    unstable = grid > 1.0 + cosim.STABLE_MARGIN
    hh, cc = np.meshgrid(h_ms, ces)
    # clip_on=False: the grid's points lie on the axes' edges too
    axis.scatter(hh[~unstable], cc[~unstable], s=6, c="k", marker="o", linewidths=0, clip_on=False)
    axis.scatter(hh[unstable], cc[unstable], s=14, c="k", marker="x", linewidths=0.8, clip_on=False)
    return mesh


def _point_panel(axis: Any, h_ms: np.ndarray, ces: np.ndarray, grid: np.ndarray, stops: np.ndarray, cmap: Any,
                 norm: Any, levels: list[float]) -> Any:
    """A coarse grid: one square per point in the colour of its rho, the value written in it (bold: unstable,
    also where rho < 1 but the iteration stops the run: ``stops``)."""
    hh, cc = np.meshgrid(h_ms, ces)
    mesh = axis.scatter(hh.ravel(), cc.ravel(), c=np.clip(grid, 0.0, 9.99).ravel(), cmap=cmap, norm=norm, s=_POINT_SIZE,
                        marker="s", edgecolors="0.3", linewidths=0.5, zorder=3)
    for h, ce, rho, stop in zip(hh.ravel(), cc.ravel(), grid.ravel(), stops.ravel(), strict=True):
        value = None if rho >= 1e3 else float(rho)  # 1e3: the radius could not be measured (see plot)
        dark = value is None or value < levels[1] or value >= levels[-2]  # the darkest colours of the map
        text = point_label(value)
        axis.annotate(text, (h, ce), ha="center", va="center", fontsize=6.5 if len(text) <= 6 else 5.5, zorder=5,
                      color="white" if dark else "black",
                      fontweight="bold" if stop or value is None or value > 1.0 + cosim.STABLE_MARGIN else "normal")
    return mesh


def _write(rows: list[dict[str, Any]], out: Path) -> None:
    (out / "stability.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    columns = ["algorithm", "extrapolation", "step", "Ce", "spectral_radius", "stable", "iterations",
               "converged_spectral_radius", "dominant_signals", "converges", "iteration_spectral_radius", "reason"]
    with open(out / "stability.csv", "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({**{k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()},
                             "dominant_signals": " ".join(row["dominant_signals"])})


def main(args: argparse.Namespace) -> int:
    """``railcosim study stability [--quick] [--json] [--quiet] [--out DIR] [--fmu-dir DIR]``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fmu_dir = Path(args.fmu_dir)
    prepare_fmus(fmus.structure_of(physics.paper_example()), fmu_dir)
    steps, ce_values = (QUICK_STEPS, QUICK_CE) if args.quick else (STEPS, CE_VALUES)
    progress = ProgressBar("stability", enabled=not (args.quiet or args.json), unit="points")
    begin = time.perf_counter()
    rows = stability_rows(fmu_dir, steps=steps, ce_values=ce_values, algorithms=ALGORITHMS, progress=progress)
    _write(rows, out)
    plot(rows, out / "stability.png")
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    mass = physics.SuspensionUnit().bogie_mass
    print(f"{'algorithm':<14} {'p':>2} {'stable':>7} {'unstable':>9} {'largest stable Ce H/m':>22}")
    for algorithm in ALGORITHMS:
        for order in ORDERS:
            selected = [r for r in rows if r["algorithm"] == algorithm and r["extrapolation"] == order]
            stable = [r for r in selected if r["stable"]]
            largest = max((r["Ce"] * r["step"] / mass for r in stable), default=float("nan"))
            print(f"{algorithm:<14} {order:>2} {len(stable):>7} {len(selected) - len(stable):>9} {largest:>22.3g}")
    print(f"{len(rows)} points in {time.perf_counter() - begin:.0f} s; files in {out}", file=sys.stderr)
    return 0
