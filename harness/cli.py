"""The ``railcosim`` command: one console script whose subcommands delegate to the modules that do the work.

This module only parses the command line, hands the arguments to the command's function (in
the module that owns that work) and turns what goes wrong into one line and an exit code:
0 success, 1 a run failed (the message says where; partial results are on disk) or its
results cannot be written, 2 bad input (scenario, parameters, system, flags; also no command),
130 interrupted (SIGINT or SIGTERM; one line says where the results so far are).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from railcosim import __version__, physics
from railcosim.fmus.build import DEFAULT_OUT

from .command_help import ABOUT, EPILOG
from .folders import OutputFolderError, folder_problem
from .messages import one_line_warnings, tell
from .scenario_file import ScenarioError, did_you_mean
from .workers import INTERRUPTED_EXIT

__all__ = ["main", "build_parser", "COMMANDS"]

#: Default results folder: ``runner.DEFAULT_RESULTS``, spelled here so that ``--help`` does not import the master.
_RESULTS = "results"
_FMU_KINDS = ("pythonfmu", "native")
#: The main job's flags, which stood at the top level before it became ``railcosim paper``.
_PAPER_FLAGS = ("--ce", "--json", "--quiet", "--out", "--fmu-dir", "--fmu-kind")


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: still accepted, with a one-line warning naming the new one."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        tell(f"warning: {option_string} is deprecated; use {self.new}")
        setattr(namespace, self.dest, values)


def _parser(commands: Any, name: str, **options: Any) -> argparse.ArgumentParser:
    """The subparser of command ``name``, with its help and description from :data:`~railcosim.harness.command_help.ABOUT`."""
    summary, description = ABOUT[name]
    return commands.add_parser(name, help=summary, description=description or None, **options)


def _json(command: argparse.ArgumentParser, what: str) -> None:
    command.add_argument("--json", action="store_true", help=f"print {what} as JSON")


def _quiet_json(command: argparse.ArgumentParser, what: str) -> None:
    _json(command, what)
    command.add_argument("--quiet", action="store_true", help="no progress bar")


def _out(command: argparse.ArgumentParser, default: str | None, what: str, flag: str = "--out") -> None:
    command.add_argument(flag, default=default, metavar="DIR",
                         help=what if default is None else f"{what} (default: {default})")


_RUNS_LAND = "results folder; runs land in DIR/<scenario>/<run-id>/"


def _set(command: argparse.ArgumentParser) -> None:
    command.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                         help="override any scenario key (repeatable), e.g. master.step=1e-3 or "
                              "excitation.track.wavelength=25")


def _workers(command: argparse.ArgumentParser) -> None:
    command.add_argument("--workers", type=int, default=None, metavar="N",
                         help="worker processes, >= 1 (default: one per core; 1: serial)")


def _fmu_dir(command: argparse.ArgumentParser) -> None:
    command.add_argument("--fmu-dir", default=str(DEFAULT_OUT), metavar="DIR",
                         help=f"where the FMUs are (built there if missing or stale; default {DEFAULT_OUT}; "
                              "native ones in its native/ subfolder)")


def _fmu_kind(command: argparse.ArgumentParser, help: str, default: str | None = None,
              old: str | None = None) -> None:
    command.add_argument("--fmu-kind", choices=_FMU_KINDS, default=default, help=help)
    if old is not None:
        command.add_argument(old, dest="fmu_kind", choices=_FMU_KINDS, action=_DeprecatedAlias, new="--fmu-kind")


def _scenario_argument(command: argparse.ArgumentParser, scenario_help: str, nargs: str | None = None) -> None:
    command.add_argument("scenario", metavar="SCENARIO", help=scenario_help,
                         **({} if nargs is None else {"nargs": nargs, "default": None}))
    _set(command)


_SCENARIO_KIND = "the FMUs to run: pythonfmu or native (compiled C, no Python inside; the same physics); " \
                 "the same as --set fmu_kind=KIND (default: the scenario's fmu_kind, pythonfmu)"


def _add_paper(commands: Any) -> None:
    paper = _parser(commands, "paper")
    _quiet_json(paper, "the main job's rows (a list of objects)")
    _out(paper, _RESULTS, _RUNS_LAND)
    _fmu_dir(paper)
    paper.add_argument("--ce", nargs="+", type=float, default=None, metavar="CE",
                       help="the harvesting coefficients to co-simulate, N s/m (default: the paper's "
                            "0 1e4 5e4 1e5 2e5)")
    _fmu_kind(paper, "the FMUs to run, pythonfmu (default) or native (compiled C, no Python inside; the same "
                     "physics)")


def _add_scenario_commands(commands: Any, scenario_help: str) -> None:
    run = _parser(commands, "run")
    _scenario_argument(run, scenario_help + "; or an .ssp file (SSP 1.0 or 2.0) of a system of FMUs")
    _quiet_json(run, "the summary")
    _out(run, _RESULTS, _RUNS_LAND)
    run.add_argument("--algorithm", choices=("jacobi", "gauss-seidel", "iterative", "newton"),
                     help="master algorithm (default: the scenario's)")
    run.add_argument("--step", type=float, metavar="H", help="communication step in s")
    run.add_argument("--stop", type=float, metavar="T", help="duration in s")
    run.add_argument("--slaves", choices=("fmu", "inprocess"), default="fmu",
                     help="fmu (default): the FMUs through fmpy; inprocess: the same slave classes without FMI")
    run.add_argument("--loop", choices=("auto", "python", "compiled"), default="auto",
                     help="the stepping loop: auto (default): compiled (C) for fixed-step jacobi and gauss-seidel "
                          "(FMUs and in-process slaves), else Python; python; compiled (an error where it does not "
                          "apply). The results are the same to the last bit; metadata.json says which ran")
    _fmu_dir(run)
    _fmu_kind(run, _SCENARIO_KIND)

    reference = _parser(commands, "reference")
    _scenario_argument(reference, scenario_help)
    _quiet_json(reference, "the summary")
    _out(reference, _RESULTS, _RUNS_LAND)
    reference.add_argument("--model", choices=("full", "reduced", "harmonic"), required=True)
    reference.add_argument("--forcing", choices=("exact", "linear", "held"), default="exact",
                           help="full/reduced: the excitation exactly (default; its harmonic parts to round-off), "
                                "or held / varying linearly over a step")
    reference.add_argument("--start", choices=("steady", "rest"), default="steady",
                           help="full/reduced: start on the exact periodic steady state (default, where the "
                                "excitation has one and --forcing is exact: no start transient in the summary) "
                                "or at rest, as a co-simulation does")

    validate = _parser(commands, "validate")
    _scenario_argument(validate, scenario_help)
    _fmu_dir(validate)
    _fmu_kind(validate, _SCENARIO_KIND)

    sweep = _parser(commands, "sweep", epilog="example: railcosim sweep case2_aero --vary vehicle.unit_defaults.harvesting_coefficient=0:2e5:5 "
               "--vary master.step=1e-3,2e-3")
    _scenario_argument(sweep, scenario_help)
    _quiet_json(sweep, "the table and its folder")
    _out(sweep, _RESULTS, _RUNS_LAND)
    sweep.add_argument("--vary", action="append", default=[], required=True, metavar="KEY=VALUES",
                       help="values of a scenario key: V1,V2,... or start:stop:count or log:start:stop:count")
    _workers(sweep)
    sweep.add_argument("--max-cases", type=int, default=None, metavar="N",
                       help="most cases the grid may have (default 10000); a larger grid is refused before it starts")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on a Dask cluster, e.g. tcp://127.0.0.1:8786")
    sweep.add_argument("--worker-timeout", type=float, default=None, metavar="SECONDS",
                       help="with --scheduler: stop (exit 1) when the cluster has had no worker for this long "
                            "(default 60 s); finished cases are kept and the same command resumes")
    _fmu_dir(sweep)
    _fmu_kind(sweep, _SCENARIO_KIND)


def _add_studies(commands: Any) -> None:
    from .study import STUDIES

    reproduce = _parser(commands, "reproduce")
    _out(reproduce, f"{_RESULTS}/reproduce", "folder of the plots, their CSV data and trends.json")
    _out(reproduce, _RESULTS, "results folder of the runs; they land in DIR/<scenario>/<run-id>/", flag="--results")
    reproduce.add_argument("--quick", action="store_true", help="fewer points and larger steps (a few minutes less)")
    _workers(reproduce)
    _quiet_json(reproduce, "the trends")
    _fmu_dir(reproduce)

    study = _parser(commands, "study")
    study.add_argument("which", nargs="?", default="all", choices=STUDIES,
                       help="one study: 'stability' (exact spectral radius of every algorithm over step and Ce), "
                            "'model' (full minus reduced model through the FMUs, over L and Chat; and on random "
                            "track over L and speed, exact reference), 'energy' "
                            "(the energy correction against none on the shipped cases), 'cost' (step control "
                            "against fixed steps, error per doStep call), 'ride' (harvested power against ride "
                            "comfort on random track, over Ce and speed, exact reference); default all")
    _out(study, None, f"folder of study.csv, the plots and report.md (default: {_RESULTS}/study; ride: "
                      f"{_RESULTS}/study/ride, with --source cosim {_RESULTS}/study/ride-cosim)")
    study.add_argument("--quick", action="store_true", help="fewer step sizes and grid points")
    _quiet_json(study, "the fitted orders (all), or the study's rows (stability, model, energy, ride)")
    _fmu_dir(study)
    study.add_argument("--workers", type=int, default=None, metavar="N",
                       help="model, ride: worker processes, >= 1 (default: one per core; 1: serial)")
    study.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="ride, and the random-track part of model: run the cases on a Dask cluster, e.g. "
                            "tcp://127.0.0.1:8786")
    study.add_argument("--source", choices=("reference", "cosim"), default=None,
                       help="ride: how each case is computed, 'reference' (the exact periodic steady state, "
                            "default; about 0.1 s a case) or 'cosim' (a co-simulation of the FMUs per case, "
                            "3 to 25 s each, with its difference from the exact reference; default folder "
                            f"{_RESULTS}/study/ride-cosim)")


def _add_fmu_commands(commands: Any, names: str) -> None:
    build = _parser(commands, "build-fmus")
    _fmu_kind(build, "pythonfmu (default) or native (compiled C)", default="pythonfmu", old="--kind")
    build.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                       help="native FMUs: FMI 2.0 (default; what the shipped scenarios and the compiled loop run) "
                            "or 3.0 (array variables; our master runs them in the Python loop)")
    _out(build, None, f"output folder (default: {DEFAULT_OUT}, native: {DEFAULT_OUT}/native: where the other "
                      "commands look for the FMUs)")
    build.add_argument("--units", type=int, default=2, metavar="N", help="number of suspension units (default 2)")
    build.add_argument("--modes", type=int, default=2, metavar="M",
                       help="number of body modes (default 2: heave and pitch; 3 for the rigid body with roll; "
                            "2 + E for a beam with E elastic modes)")

    export = _parser(commands, "export")
    _scenario_argument(export, f"export this scenario's system (a file or one of {names}); default: Case I",
                       nargs="?")
    export.add_argument("--scenario", dest="scenario_flag", action=_DeprecatedAlias,
                        new="the first argument (railcosim export SCENARIO)")
    _out(export, "build/export", "output folder of the FMUs and railcosim.ssp: files to hand on, so under build/ "
                                 "beside the built FMUs, not under results/")
    _fmu_kind(export, "the FMUs to export: pythonfmu or native (compiled C, no Python needed by the importer); "
                      "default: the scenario's fmu_kind, pythonfmu without a scenario", old="--kind")
    export.add_argument("--parameters", choices=("inline", "ssv"), default="inline",
                        help="parameter values inline in the .ssd (default) or in .ssv files")
    _fmu_dir(export)

    env = _parser(commands, "env")
    _json(env, "the environment")

    info = _parser(commands, "info")
    info.add_argument("fmu", metavar="FMU|FOLDER", help="path of an .fmu file, or of a run's results folder")
    _json(info, "the description")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``railcosim``: ``--version``, ``--help`` and the subcommands."""
    from .scenario_file import shipped_scenarios

    names = ", ".join(shipped_scenarios())
    parser = argparse.ArgumentParser(
        prog="railcosim", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG + f"\nshipped scenarios: {names}\n",
        description="FMI co-simulation of a railway vehicle on electromagnetic energy-harvesting suspensions.\n"
                    "'railcosim paper' runs the main job; 'railcosim COMMAND --help' tells more.")
    parser.add_argument("--version", action="version", version=f"railcosim {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_paper(commands)
    scenario_help = f"a TOML scenario file, or the name of a shipped scenario ({names}); an empty file is " \
                    "the paper's defaults"
    _add_scenario_commands(commands, scenario_help)
    _add_studies(commands)
    _add_fmu_commands(commands, names)
    return parser


def _command(name: str) -> Callable[[argparse.Namespace], int]:
    """The function that does the work of subcommand ``name`` (imported when it runs: ``--help`` stays fast)."""
    module, function = COMMANDS[name]
    from importlib import import_module

    return getattr(import_module(f".{module}", __package__), function)


#: Each subcommand's function, as (module of this package, function name).
COMMANDS: dict[str, tuple[str, str]] = {
    "paper": ("mainjob", "paper_command"), "run": ("run_commands", "run_command"),
    "reference": ("run_commands", "reference_command"), "validate": ("run_commands", "validate_command"),
    "sweep": ("sweep", "sweep_command"), "reproduce": ("reproduce", "reproduce_command"),
    "study": ("study", "study_command"), "build-fmus": ("fmu_folders", "build_fmus_command"),
    "export": ("export", "export_command"), "env": ("export", "env_command"), "info": ("fmu_info", "info_command")}


@contextmanager
def _signals_interrupt() -> Iterator[None]:
    """SIGTERM (and SIGINT) raise ``KeyboardInterrupt`` naming the signal while a command runs.

    SIGTERM would otherwise end the process at once, without the one-line message and exit
    status 130 (and without stopping a sweep's workers); the co-simulation loop installs its own
    handlers while it runs (it stops at a step boundary) and puts these back afterwards.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupted(number: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"interrupted by {signal.Signals(number).name}")

    previous = {number: signal.signal(number, interrupted) for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _interrupted(args: argparse.Namespace, error: KeyboardInterrupt) -> str:
    """The one line for an interrupted command: how, and where the results so far are."""
    from pathlib import Path

    reason = str(error) or "interrupted"
    if not reason.startswith("interrupted"):
        reason = f"interrupted: {reason}"
    folder = getattr(error, "partial_results", None) or getattr(args, "partial_results", None)
    note = getattr(error, "resume_note", None) or getattr(args, "resume_note", "")
    if folder is None:
        return f"railcosim: {reason}"
    if not Path(folder).exists():
        return f"railcosim: {reason}, before any results were written to {folder}"
    return f"railcosim: {reason}; the results so far are in {folder}{note}"


def _check_flags(args: argparse.Namespace) -> None:
    """Flags every command shares: ``--workers`` >= 1, a ``--fmu-dir`` that can be a folder, a ``--scheduler`` that
    is an address (exit 2)."""
    from .arguments import count_flag

    count_flag("--workers", getattr(args, "workers", None))
    fmu_dir = getattr(args, "fmu_dir", None)
    problem = None if fmu_dir is None else folder_problem(fmu_dir, writable=False)
    if problem is not None:
        raise ScenarioError(f"--fmu-dir {fmu_dir!r} {problem}")
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None:
        from .cluster import scheduler_problem

        problem = scheduler_problem(scheduler)
        if problem is not None:
            raise ScenarioError(f"--scheduler {scheduler!r} {problem}")


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace | None:
    """The parsed arguments; ``None`` for no command (usage printed). Misspelt commands get a suggestion."""
    if not argv:
        parser.print_help(sys.stderr)
        return None
    first = argv[0]
    if not first.startswith("-") and first not in COMMANDS:
        parser.error(f"unknown command {first!r}{did_you_mean(first, COMMANDS)}; the commands: "
                     f"{', '.join(COMMANDS)}")
    if first.startswith("-") and first.split("=")[0] in _PAPER_FLAGS:
        parser.error(f"unrecognized arguments: {' '.join(argv)} (the main job is the command 'paper': "
                     f"railcosim paper {' '.join(argv)})")
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return None
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code.

    0 success, 1 a failed run or results that cannot be written, 2 bad input or no command (the
    usage is printed on stderr), 130 interrupted (SIGINT or SIGTERM: one line saying where the
    results so far are, no traceback). A command line argparse cannot read (an unknown flag or
    command) exits with status 2 as argparse does, by ``SystemExit``.
    """
    from railcosim.cosim import CosimError, SystemDescriptionError
    from railcosim.cosim.errors import SspError
    from railcosim.cosim.compiled.crash import enable_crash_reports
    from railcosim.cosim.run import single_threaded_blas

    args = _parse(build_parser(), list(sys.argv[1:] if argv is None else argv))
    if args is None:
        return 2
    try:
        # every command works on small matrices: BLAS on one thread (its idle threads spin; forked
        # workers inherit the setting)
        with _signals_interrupt(), single_threaded_blas(), one_line_warnings():
            enable_crash_reports()  # a crash inside an FMU prints the FMU call and the traceback on stderr
            _check_flags(args)
            return _command(args.command)(args)
    except KeyboardInterrupt as error:
        print(_interrupted(args, error), file=sys.stderr)
        return INTERRUPTED_EXIT
    except (ScenarioError, physics.ParameterError, SystemDescriptionError, SspError) as error:
        print(f"railcosim: error: {error}", file=sys.stderr)
        return 2
    except CosimError as error:
        print(f"railcosim: the run failed: {error}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # output piped into a pager or head that closed early
        sys.stderr.close()
        return 0
    except (OutputFolderError, RuntimeError, OSError, ModuleNotFoundError) as error:
        print(f"railcosim: error: {error}", file=sys.stderr)
        return 1
