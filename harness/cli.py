"""The ``railcosim`` command.

``railcosim`` with no arguments runs the main job: the paper's Case I (track) and Case II
(aerodynamic load) of Sec. 4 for ``Ce`` in {0, 1e4, 5e4, 1e5, 2e5} N s/m, full and reduced
model, and prints the amplitude at ``X_1`` and the period-averaged input, harvested and
coil powers. ``--json`` prints the same rows as a JSON list.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from railcosim import __version__, physics

from .summary import format_table, harmonic_summary

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``railcosim``."""
    parser = argparse.ArgumentParser(
        prog="railcosim",
        description="FMI co-simulation of a railway vehicle on electromagnetic energy-harvesting suspensions. "
                    "Without a subcommand: the paper's Case I and II summary table.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  railcosim            # the summary table\n  railcosim --json     # the same as JSON",
    )
    parser.add_argument("--version", action="version", version=f"railcosim {__version__}")
    parser.add_argument("--json", action="store_true", help="print the summary as a JSON list of objects")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        rows = harmonic_summary()
    except physics.ParameterError as error:
        print(f"railcosim: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print("Sec. 4 example, harmonic steady state (Eq. 3-4..3-7): amplitude at X_1 and period-averaged powers")
        print(format_table(rows))
    return 0
