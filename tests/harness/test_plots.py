"""The plots' logic: coinciding series, coarse grids as points, labels inside the axes, the Table 2 note.

No pixels are compared: each test builds a figure from small data and reads back what it draws.
"""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from railcosim import cosim, physics
from railcosim.harness import plotstyle, reproduce, study, study_importer, study_stability
from railcosim.harness.summary import summary_row

matplotlib.use("Agg")


@pytest.fixture(autouse=True)
def _close_figures():
    import matplotlib.pyplot as plt

    yield
    plt.close("all")


def _inside(artist, axis, renderer) -> bool:
    """Whether ``artist``'s drawn box lies within ``axis``' box (pixels, half a pixel of round-off)."""
    box, frame = artist.get_window_extent(renderer), axis.get_window_extent(renderer)
    return (box.x0 >= frame.x0 - 0.5 and box.x1 <= frame.x1 + 0.5 and box.y0 >= frame.y0 - 0.5
            and box.y1 <= frame.y1 + 0.5)


def test_coinciding_pairs_a_series_with_the_earlier_one_it_would_hide() -> None:
    h = [4e-3, 4e-4, 4e-5]
    iterative = [5.2e-2, 5.3e-3, 5.3e-4]
    newton = [v * (1 + 7e-6) for v in iterative]  # as measured: iterative and Newton agree to 7e-6
    shifted = [v * 1.5 for v in iterative]
    series = [("jacobi p=0", h, shifted), ("iterative p=0", h, iterative), ("newton p=0", h, newton),
              ("gauss-seidel p=0", h[:2], iterative[:2])]
    found = plotstyle.coinciding(series)
    assert list(found) == ["newton p=0"]  # other x values, or 50 % apart, are not hidden
    earlier, difference = found["newton p=0"]
    assert earlier == "iterative p=0" and difference == pytest.approx(7e-6, rel=1e-6)
    # the threshold is the relative difference at the worst point: 1.9 % coincides, 2.1 % does not
    close = [v * 1.019 if k == 1 else v for k, v in enumerate(iterative)]
    apart = [v * 1.021 if k == 1 else v for k, v in enumerate(iterative)]
    assert plotstyle.COINCIDE_RTOL == 0.02
    assert "b" in plotstyle.coinciding([("a", h, iterative), ("b", h, close)])
    assert plotstyle.coinciding([("a", h, iterative), ("b", h, apart)]) == {}


def test_a_series_drawn_over_another_is_hollow_and_the_note_names_both() -> None:
    style = plotstyle.over_style(plotstyle.series_style("newton", 1))
    assert style["markerfacecolor"] == "none" and style["markersize"] == pytest.approx(9.0)
    assert style["color"] == plotstyle.algorithm_colour("newton") and style["marker"] == "^"
    hidden = {"error_U1": {"newton p=0": ("iterative p=0", 6.6e-6), "newton p=2": ("iterative p=2", 3.5e-6)},
              "error_P_load": {"newton p=1": ("iterative p=1", 2.3e-7)}}
    assert plotstyle.coincidence_note(hidden) == ("newton p=0, 1, 2 (hollow markers) lie on iterative p=0, 1, 2: "
                                                  "they differ by at most 7e-06 (relative)")
    assert plotstyle.coincidence_note({"error_U1": {}}) == ""


def test_the_quick_importer_study_has_two_steps_of_the_full_one() -> None:
    steps = study_importer.QUICK_IMPORTER_STEPS
    assert len(set(steps)) >= 2 and set(steps) <= set(study_importer.IMPORTER_STEPS)
    assert study.QUICK_IMPORTER_STEPS == steps  # still importable where it was


def _importer_axis(steps: tuple[float, ...], tmp_path, monkeypatch):
    """The importer plot's axis for made-up rows at ``steps`` (error falling with the square of the step)."""
    captured = {}
    monkeypatch.setattr(study_importer, "save_figure", lambda figure, path: captured.setdefault("figure", figure))
    rows = [{"study": "importer", "algorithm": a, "step": h, "error_P_load": 0.7 * (h / 2e-3) ** 2}
            for a in ("gauss-seidel", "jacobi") for h in steps]
    if len(steps) >= 2:
        rows += [{"study": "importer", "algorithm": a, "parameter": "step_for_error", "value": target,
                  "step": 2e-3 * math.sqrt(target / 0.7)} for a in ("gauss-seidel", "jacobi")
                 for target in study_importer.IMPORTER_TARGETS]
    study_importer.plot_importer(tmp_path, rows)
    figure = captured["figure"]
    figure.tight_layout()  # as save_figure does
    figure.canvas.draw()
    return figure.axes[0], figure.canvas.get_renderer()


def test_the_importer_plot_says_when_it_has_one_step_and_keeps_its_labels_inside(tmp_path, monkeypatch) -> None:
    axis, renderer = _importer_axis((2e-3,), tmp_path, monkeypatch)
    assert "one step only" in axis.get_title()
    axis, renderer = _importer_axis(study_importer.QUICK_IMPORTER_STEPS, tmp_path, monkeypatch)
    assert "one step only" not in axis.get_title()
    labels = [text for text in axis.texts if text.get_text().endswith(" ms")]  # the step needed, at each star
    assert len(labels) == 4 and all(_inside(text, axis, renderer) for text in labels)


def _stability_rows(steps, ces) -> list[dict]:
    """Rows of two algorithms over a grid: rho grows with Ce H (stable below Ce H = 40 N s/m ... an
    illustration, not the vehicle), one point whose radius could not be measured, one that stops."""
    rows = []
    for algorithm in ("jacobi", "iterative"):
        for order in (2,):
            for h in steps:
                for ce in ces:
                    rho = 0.95 + 0.1 * math.log10(ce * h / 4.0)
                    rows.append({"algorithm": algorithm, "extrapolation": order, "step": h, "Ce": ce,
                                 "spectral_radius": None if (h, ce) == (steps[-1], ces[-1]) else rho,
                                 "converges": not (algorithm == "iterative" and h == steps[-1])})
    return rows


def test_a_coarse_stability_grid_is_drawn_as_labelled_points_and_a_fine_one_as_contours() -> None:
    from matplotlib.collections import PathCollection
    from matplotlib.contour import ContourSet

    assert not study_stability.draws_contours(study_stability.QUICK_STEPS, study_stability.QUICK_CE)
    assert study_stability.draws_contours(study_stability.STEPS, study_stability.CE_VALUES)  # 8 x 10
    assert not study_stability.draws_contours(study_stability.STEPS, study_stability.CE_VALUES[:7])
    assert study_stability.point_label(0.99955) == "0.9996" and study_stability.point_label(1.0012) == "1.001"
    assert study_stability.point_label(12.6) == "12.6" and study_stability.point_label(None) == "overflow"

    steps, ces = study_stability.QUICK_STEPS, study_stability.QUICK_CE
    rows = _stability_rows(steps, ces)
    figure = study_stability.stability_figure(rows)
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    panels = [axis for axis in figure.axes if axis.get_title()]
    assert len(panels) == 2
    for axis in panels:
        assert not [c for c in axis.collections if isinstance(c, ContourSet)]  # nothing interpolated
        algorithm, order = axis.get_title().split(", p = ")
        expected = sorted(study_stability.point_label(r["spectral_radius"]) for r in rows
                          if r["algorithm"] == algorithm and r["extrapolation"] == int(order))
        assert sorted(text.get_text() for text in axis.texts) == expected  # every point, with its value
        assert all(_inside(text, axis, renderer) for text in axis.texts)
        points = [c for c in axis.collections if isinstance(c, PathCollection)]
        assert sum(len(c.get_offsets()) for c in points[:1]) == len(steps) * len(ces)
        stops = len(points[1].get_offsets()) if len(points) > 1 else 0  # the iteration does not converge
        assert stops == (len(ces) if algorithm == "iterative" else 0)
        # bold: not stable, by its radius or because the iteration stops the run (iterative at 32 ms)
        mine = {(1e3 * r["step"], r["Ce"]): r for r in rows if r["algorithm"] == algorithm}
        for text in axis.texts:
            row = mine[tuple(float(v) for v in text.xy)]
            rho = row["spectral_radius"]
            unstable = rho is None or rho > 1.0 + cosim.STABLE_MARGIN or not row["converges"]
            assert (text.get_fontweight() == "bold") == unstable, (row, text.get_text())
    fine_rows = _stability_rows(study_stability.STEPS, study_stability.CE_VALUES)
    fine = study_stability.stability_figure([r for r in fine_rows if r["algorithm"] == "jacobi"])
    for axis in (a for a in fine.axes if a.get_title()):
        assert [c for c in axis.collections if isinstance(c, ContourSet)] and not axis.texts


def test_the_table2_note_scales_the_paper_s_1_m_track_to_1_mm_with_the_square_of_the_amplitude() -> None:
    scaling = reproduce.amplitude_scaling(25.0, 5e4)
    assert scaling["amplitude"] == 1.0 and scaling["realistic"] == reproduce.REALISTIC_AMPLITUDE == 1e-3
    # the model is linear in the track: powers with A^2, displacements with A (to round-off)
    assert scaling["power_factor"] == pytest.approx(1e-6, rel=1e-12)
    assert scaling["displacement_factor"] == pytest.approx(1e-3, rel=1e-12)
    assert scaling["P_load_mean_realistic"] == pytest.approx(1e-6 * scaling["P_load_mean"], rel=1e-12)
    assert 2e7 < scaling["P_load_mean"] < 4e7  # "about 30 MW at 25 m": the reading of the plot


def test_the_table2_figure_carries_the_note_and_the_realistic_axes() -> None:
    ce_curve = np.array([0.0, 5e4, 2e5])
    series = []
    for wavelength in (25.0, 1000.0):
        curve = {key: [] for key in ("U1_amplitude", "P_load_mean")}
        for ce in ce_curve:
            solution = physics.solve_harmonic(physics.paper_example(harvesting_coefficient=float(ce)),
                                              physics.Excitation.case_track(wavelength=wavelength), "full")
            row = summary_row(solution.period_summary(), case="track", model="full", ce=float(ce), source="harmonic")
            for key, values in curve.items():
                values.append(row[key])
        curve = {key: np.array(values) for key, values in curve.items()}
        series.append({"wavelength": wavelength, "curve": curve, "points": (5e4, 2e5),
                       "rows": [{"U1_amplitude": curve["U1_amplitude"][k], "P_load_mean": curve["P_load_mean"][k]}
                                for k in (1, 2)]})
    figure = reproduce.table2_figure(ce_curve, series)
    figure.canvas.draw()
    texts = " ".join(t.get_text() for axis in figure.axes for legend in [axis.get_legend()] if legend
                     for t in [legend.get_title()])
    largest = max(series[0]["curve"]["P_load_mean"])
    assert "A = 1 m" in texts and "not a physical one" in texts and "A^2" in texts
    assert f"{largest / 1e6:.3g} MW harvested at 25 m, Ce = 2e5" in texts  # the largest power drawn
    assert f"by 1e-06 ({largest * 1e-6:.3g} W there)" in texts and "displacements by 0.001" in texts
    labels = [axis.get_ylabel() for axis in figure.axes] + [
        child.get_ylabel() for axis in figure.axes for child in axis.child_axes]
    assert labels.count("at a track amplitude of 1 mm [W]") == 1
    assert labels.count("at a track amplitude of 1 mm [mm]") == 1


def test_value_labels_stay_inside_the_axes_where_centred_labels_above_the_points_would_not() -> None:
    """The model study's layout: a panel of its size (2.6 x 2.7 in), points on the grid's corners and
    edges (log10 L from -3 to 0, log10 Chat from -2 to 2 and "none" at 2.75), labels of 6.5 pt."""
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(4.0, 4.0), dpi=110)
    axis = figure.add_axes((0.2, 0.2, 0.66, 0.68))
    axis.set_xlim(-2.35, 3.1)
    axis.set_ylim(-3.15, 0.15)
    xs, ys = np.meshgrid([-2.0, -1.0, 2.75], [-3.0, -1.52, 0.0])
    texts = [f"{v:.1e}" for v in np.logspace(-8, 0, xs.size)]
    labels = plotstyle.value_labels(axis, xs.ravel(), ys.ravel(), texts, fontsize=6.5)
    naive = [axis.annotate(text, (x, y), textcoords="offset points", xytext=(0, 8), ha="center", fontsize=6.5)
             for x, y, text in zip(xs.ravel(), ys.ravel(), texts, strict=True)]  # how model_study.png placed them
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    assert [text.get_text() for text in labels] == texts
    assert all(_inside(text, axis, renderer) for text in labels)
    # the check sees what the issue saw: labels above the top row cross the top of the frame
    outside = {(float(x), float(y)) for x, y, text in zip(xs.ravel(), ys.ravel(), naive, strict=True)
               if not _inside(text, axis, renderer)}
    assert {(-2.0, 0.0), (-1.0, 0.0), (2.75, 0.0)} <= outside
    # each label is next to its point: above it (below it on the top row), turned inwards at the sides
    for label, x, y in zip(labels, xs.ravel(), ys.ravel(), strict=True):
        assert label.get_va() == ("top" if y == 0.0 else "bottom")
        assert label.get_ha() == {-2.0: "left", -1.0: "center", 2.75: "right"}[float(x)]
