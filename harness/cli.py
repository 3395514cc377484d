"""The ``railcosim`` command.

``railcosim`` with no arguments runs the main job: the paper's Case I (track) and Case II
(aerodynamic load) of Sec. 4 for ``Ce`` in {0, 1e4, 5e4, 1e5, 2e5} N s/m, full and reduced
model, and prints the amplitude at ``X_1`` and the period-averaged input, harvested and
coil powers. ``--json`` prints the same rows as a JSON list.

Subcommands:

``railcosim build-fmus [--out DIR] [--units N] [--modes M]``
    build the VehicleBody, Bogie, HarvesterCircuit and Excitation FMUs (default
    ``build/fmus``; the paper's 2 units and 2 modes).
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
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    build = commands.add_parser(
        "build-fmus", help="build the FMUs (VehicleBody, Bogie, HarvesterCircuit, Excitation)",
        description="Build the railcosim FMUs with pythonfmu. The number of units and body modes is fixed "
                    "when an FMU is built (FMI variables are static); everything else is a parameter. "
                    "The default is the paper's half vehicle: 2 units, 2 rigid modes. "
                    "Example: railcosim build-fmus --units 4 --modes 3 (the four-unit rigid vehicle).")
    build.add_argument("--out", default=None, metavar="DIR", help="output folder (default: build/fmus)")
    build.add_argument("--units", type=int, default=2, metavar="N", help="number of suspension units (default 2)")
    build.add_argument("--modes", type=int, default=2, metavar="M",
                       help="number of body modes (default 2: heave and pitch; 3 for the rigid body with roll; "
                            "2 + E for a beam with E elastic modes)")
    return parser


def _build_fmus(args: argparse.Namespace) -> int:
    from railcosim.fmus.build import DEFAULT_OUT, BuildStructure, build_fmus

    structure = BuildStructure(n_units=args.units, n_modes=args.modes)
    paths = build_fmus(args.out or DEFAULT_OUT, structure)
    for kind, path in paths.items():
        print(f"{kind:<17} {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "build-fmus":
            return _build_fmus(args)
        rows = harmonic_summary()
    except physics.ParameterError as error:
        print(f"railcosim: error: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:
        print(f"railcosim: error: {error}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print("Sec. 4 example, harmonic steady state (Eq. 3-4..3-7): amplitude at X_1 and period-averaged powers")
        print(format_table(rows))
    return 0
