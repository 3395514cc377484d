"""The main job's summary rows: the paper's two cases over a range of harvesting coefficients.

One row per (case, model, Ce) with the keys ``case``, ``model``, ``Ce`` (N s/m),
``U1_amplitude`` (m, at the front unit X_1), ``P_in_mean``, ``P_load_mean``, ``P_coil_mean``
(W, period means) and ``source`` (how the row was computed).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from railcosim import physics

from .random_track import format_random_track

__all__ = ["print_summary", "PAPER_CE_VALUES", "CASES", "case_excitation", "summary_row", "harmonic_summary", "format_table",
           "relative_difference", "coupling_error", "full_minus_reduced", "format_relative"]

#: Harvesting coefficients of the main job's table, N s/m (the paper's Figs. 4, 5 range).
PAPER_CE_VALUES = (0.0, 1.0e4, 5.0e4, 1.0e5, 2.0e5)
#: The paper's two load cases (Sec. 4.2).
CASES = ("track", "aero")


def case_excitation(case: str) -> physics.Excitation:
    """Case I (``"track"``) or Case II (``"aero"``) with the paper's settings."""
    if case == "track":
        return physics.Excitation.case_track()
    if case == "aero":
        return physics.Excitation.case_aero()
    raise physics.ParameterError("case", case, f"must be one of {', '.join(CASES)}")


def summary_row(summary: physics.PeriodSummary, *, case: str, model: str, ce: float | Sequence[float], source: str,
                scenario: str | None = None) -> dict[str, Any]:
    """The one summary row of a run, whatever computed it (co-simulation, reference, harmonic).

    Parameters
    ----------
    summary : physics.PeriodSummary
        From :meth:`railcosim.physics.Response.period_summary` or
        :meth:`railcosim.physics.HarmonicSolution.period_summary`.
    case, model, source : str
        ``"track"``/``"aero"``/..., ``"full"``/``"reduced"``, ``"cosim"``/``"harmonic"``/``"reference-full"``...
    ce : float or sequence of float
        ``Ce`` of the units (N s/m): one number when all units share it, else the list.
    scenario : str, optional
        Scenario name (added as ``scenario``).
    """
    values = [float(f"{value:.12g}") for value in np.atleast_1d(ce)]  # B l round-trip round-off
    row: dict[str, Any] = {"case": case, "model": model, "Ce": values[0] if len(set(values)) == 1 else values,
                           "U1_amplitude": float(summary.unit_amplitudes[0]), "P_in_mean": summary.means["P_in"],
                           "P_load_mean": summary.means["P_load"], "P_coil_mean": summary.means["P_coil"],
                           "source": source}
    if scenario is not None:
        row["scenario"] = scenario
    return row


def harmonic_summary(ce_values: Iterable[float] = PAPER_CE_VALUES, cases: Sequence[str] = CASES,
                     models: Sequence[str] = physics.MODELS) -> list[dict[str, object]]:
    """Rows of the summary from the harmonic solution (Eq. 3-4..3-7) of the Sec. 4 example."""
    rows: list[dict[str, object]] = []
    ce_values = tuple(ce_values)
    for case in cases:
        excitation = case_excitation(case)
        for model in models:
            for ce in ce_values:
                solution = physics.solve_harmonic(physics.paper_example(harvesting_coefficient=ce), excitation, model)
                rows.append(summary_row(solution.period_summary(), case=case, model=model, ce=float(ce),
                                        source="harmonic"))
    return rows


def format_table(rows: Sequence[dict[str, object]]) -> str:
    """A fixed-width text table of summary rows."""
    header = f"{'case':<6} {'model':<8} {'source':<10} {'Ce [N s/m]':>11} {'U1 amp [m]':>13} " \
             f"{'P_in [W]':>13} {'P_load [W]':>13} {'P_coil [W]':>13}"
    lines = [header, "-" * len(header)]
    for row in rows:
        lines.append(f"{row['case']:<6} {row['model']:<8} {row['source']:<10} {row['Ce']:>11.4g} "
                     f"{row['U1_amplitude']:>13.6e} {row['P_in_mean']:>13.6e} {row['P_load_mean']:>13.6e} "
                     f"{row['P_coil_mean']:>13.6e}")
    return "\n".join(lines)


def relative_difference(value: float, reference: float) -> float:
    """``(value - reference) / |reference|``, signed; 0 when both are 0, +-inf when only the reference is.

    Parameters
    ----------
    value, reference : float
        Two values of one quantity (m, W, ...).
    """
    if reference == 0.0:
        return 0.0 if value == 0.0 else float(np.copysign(np.inf, value))
    return (value - reference) / abs(reference)


def coupling_error(cosim: dict[str, Any], harmonic: dict[str, Any], key: str = "P_load_mean") -> float:
    """A co-simulation's coupling error: ``|cosim - harmonic| / |harmonic|`` of ``key``, same model and settings.

    At steady state the harmonic solution (Eq. 3-4..3-7) is the exact answer of the model the
    co-simulation integrates, so what is left is the error the coupling (and the transient
    left in the last period) adds.
    """
    return abs(relative_difference(cosim[key], harmonic[key]))


def full_minus_reduced(cosim_full: dict[str, Any], cosim_reduced: dict[str, Any], harmonic_full: dict[str, Any],
                       harmonic_reduced: dict[str, Any]) -> dict[str, float]:
    """How much the full model (Eq. 2-17) differs from the reduced one (Eq. 2-21), co-simulated and harmonic.

    Parameters
    ----------
    cosim_full, cosim_reduced, harmonic_full, harmonic_reduced : dict
        Summary rows (:func:`summary_row`) of the same case and ``Ce``.

    Returns
    -------
    dict
        ``P_load_full_minus_reduced``, ``U1_full_minus_reduced``: ``(full - reduced) / |reduced|``
        of ``P_load_mean`` and ``U1_amplitude`` from the co-simulations;
        ``P_load_full_minus_reduced_harmonic``, ``U1_full_minus_reduced_harmonic``: the same from
        the harmonic solutions; ``coupling_error_full``, ``coupling_error_reduced``: each
        co-simulation's :func:`coupling_error` in ``P_load_mean``; ``coupling_error``: the larger
        of the two (what the co-simulated difference can be trusted to).
    """
    full_error = coupling_error(cosim_full, harmonic_full)
    reduced_error = coupling_error(cosim_reduced, harmonic_reduced)
    return {
        "P_load_full_minus_reduced": relative_difference(cosim_full["P_load_mean"], cosim_reduced["P_load_mean"]),
        "U1_full_minus_reduced": relative_difference(cosim_full["U1_amplitude"], cosim_reduced["U1_amplitude"]),
        "P_load_full_minus_reduced_harmonic": relative_difference(harmonic_full["P_load_mean"],
                                                                  harmonic_reduced["P_load_mean"]),
        "U1_full_minus_reduced_harmonic": relative_difference(harmonic_full["U1_amplitude"],
                                                              harmonic_reduced["U1_amplitude"]),
        "coupling_error_full": full_error,
        "coupling_error_reduced": reduced_error,
        "coupling_error": max(full_error, reduced_error),
    }


def format_relative(value: float, width: int = 10) -> str:
    """A relative difference for a table: ``+1.23e-04``; ``0`` and ``inf`` spelled out."""
    if value == 0.0:
        return f"{'0':>{width}}"
    if not np.isfinite(value):
        return f"{'inf' if value > 0 else '-inf':>{width}}"
    return f"{value:>+{width}.2e}"


def print_summary(summary: dict[str, Any], as_json: bool) -> None:
    """Print a run's summary: as JSON, or one ``key value`` line each with the counters indented."""
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    random_track = "spectrum" in summary
    for key in ("scenario", "ssp", "ssp_version", "case", "model", "source", "Ce", "U1_amplitude", "P_in_mean",
                "P_load_mean", "P_coil_mean", "algorithm", "extrapolation", "step", "step_source", "step_control",
                "out_dir"):
        # a random track has no amplitude at one frequency (its fundamental 2 pi / T is below the band):
        # its lines below give r.m.s. figures instead
        if key in summary and not (random_track and key == "U1_amplitude"):
            value = summary[key]
            print(f"{key:<14} {value:.9g}" if isinstance(value, float) else f"{key:<14} {value}")
    control = summary.get("summary_control")
    if control:  # which summary values the step control held to rtol/atol, and why not where it did not
        held = [name for name, entry in control.items() if entry["controlled"]]
        print(f"{'controlled':<14} {', '.join(held) or 'none'}")
        for name, entry in control.items():
            if not entry["controlled"]:
                print(f"{'not controlled':<14} {name}: {entry['reason']}")
    if random_track:  # a random track: per unit and per point, beside the exact reference
        for line in format_random_track(summary, summary.get("reference")):
            print(line)
    for key, value in summary.get("counters", {}).items():
        print(f"  {key:<22} {value:.4g}" if isinstance(value, float) else f"  {key:<22} {value}")
