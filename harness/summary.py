"""The main job's summary: the paper's two cases over a range of harvesting coefficients.

One row per (case, model, Ce) with the keys the issues fix as a contract:
``case`` ("track" or "aero"), ``model`` ("full" or "reduced"), ``Ce`` (N s/m),
``U1_amplitude`` (m, at the front unit X_1), ``P_in_mean``, ``P_load_mean``,
``P_coil_mean`` (W, period averages), plus ``source`` saying how the row was computed.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from railcosim import physics

__all__ = ["PAPER_CE_VALUES", "CASES", "case_excitation", "summary_row", "harmonic_summary", "format_table"]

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
