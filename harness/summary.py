"""The main job's summary: the paper's two cases over a range of harvesting coefficients.

One row per (case, model, Ce) with the keys the issues fix as a contract:
``case`` ("track" or "aero"), ``model`` ("full" or "reduced"), ``Ce`` (N s/m),
``U1_amplitude`` (m, at the front unit X_1), ``P_in_mean``, ``P_load_mean``,
``P_coil_mean`` (W, period averages), plus ``source`` saying how the row was computed.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from railcosim import physics

__all__ = ["PAPER_CE_VALUES", "CASES", "case_excitation", "harmonic_summary", "format_table"]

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
                means = solution.mean_powers()
                rows.append({
                    "case": case, "model": model, "Ce": float(ce),
                    "U1_amplitude": float(solution.unit_displacement_amplitudes[0]),
                    "P_in_mean": means["P_in"], "P_load_mean": means["P_load"], "P_coil_mean": means["P_coil"],
                    "source": "harmonic",
                })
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
