"""``railcosim run FILE.ssp``: a system from an SSP archive (ours or another tool's) with our master.

The SSP gives the FMUs, connections and parameter values; the command line gives the master
settings (``--set master.*``, ``--algorithm``, ``--step``, ``--stop``), validated as a scenario's,
and the run goes through the same runner as a scenario's (:func:`railcosim.harness.runner.cosimulate`).
Its results go to ``<out>/<name>/<run-id>/`` as a scenario's: the name is the archive's file stem
(or ``--set name=...``) under the scenario name's label rule, the run id a hash of what the run
computes, and the folder is claimed for the run (one writer, a finished run never overwritten).
The archive's members are extracted into a temporary folder removed however the command ends.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path
from typing import Any

from railcosim import cosim
from railcosim.cosim.results import file_record

from .arguments import results_go
from .folders import output_folder
from .messages import tell
from .overrides import parse_overrides
from .run_folder import claimed
from .scenario import Scenario
from .scenario_file import ScenarioError, check_name, positive
from .summary import print_summary

__all__ = ["ssp_master", "ssp_name", "ssp_run_id", "run_ssp_command"]

#: What ``--set`` may give an SSP run besides ``master.*``.
_OTHER_KEYS = ("name",)


def ssp_master(items: list[str]) -> dict[str, Any]:
    """The ``master`` table of the ``--set`` items of an SSP run; any other key but ``name`` is refused (exit 2),
    naming it.

    The system and its parameter values are the SSP's (its parameter bindings), and the duration is
    ``--stop``: a vehicle or excitation key would have nothing to change.
    """
    from .scenario import MASTER_KEYS

    overrides = parse_overrides(items)  # malformed items first, with their own message
    for item in items:
        key = item.partition("=")[0].strip()
        if key.split(".")[0] != "master" and key not in _OTHER_KEYS:
            raise ScenarioError(f"--set {key}: a run of an .ssp file takes only master settings ("
                                f"{', '.join('master.' + k for k in sorted(MASTER_KEYS))}) and name; its system "
                                "and parameter values are the SSP's (edit its parameter bindings), the duration is "
                                "--stop")
    return overrides.get("master", {})


def ssp_name(path: str | Path, items: list[str]) -> str:
    """The name of an SSP run (its results folder): ``--set name=...``, else the archive's file stem.

    Either must be a scenario name's label (:func:`~railcosim.harness.scenario_file.check_name`):
    an archive called ``...ssp`` or with a newline in its name is refused (exit 2) naming the file,
    and never becomes a path outside ``--out``.
    """
    overrides = parse_overrides(items)
    if "name" in overrides:
        return check_name(overrides["name"], "--set name")
    return check_name(Path(path).stem, f"name (from the file name {Path(path).name!r}; or give --set name=LABEL)")


def _content_hash(path: str) -> str:
    """sha256 of a file (an FMU), or its path when it cannot be read (the run then refuses it, naming it)."""
    try:
        return str(file_record(path)["sha256"])
    except OSError:
        return f"unreadable {path}"


def ssp_run_id(system: cosim.SystemDescription, settings: Scenario) -> str:
    """12 hex digits from what an SSP run computes: same inputs, same id (and folder).

    The content of each component's FMU file (not its path: archives are extracted into a new
    temporary folder each time) with its instance name and parameter values, the connections,
    the bonds, the experiment (start, stop, step) and the master settings (``--set master.*`` and
    the flags). Two archives of the same file name that differ in any of these get different ids;
    the archive's own bytes (zip dates, members not used) do not count.
    """
    text = json.dumps({"components": [[c.name, _content_hash(c.fmu), dict(c.parameters)] for c in system.components],
                       "connections": [[c.source, c.target, *([c.factor, c.offset] if c.converts else [])]
                                       for c in system.connections],
                       "bonds": repr(system.bonds),
                       "experiment": [system.experiment.start, system.experiment.stop, system.experiment.step],
                       "master": settings.data}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def run_ssp_command(args: argparse.Namespace) -> int:
    """``railcosim run FILE.ssp``: the SSP's system with our master, ``--set master.*`` applied.

    The master's settings are validated as a scenario's (same messages); the defaults are Jacobi with
    first-order extrapolation and fixed steps. The step: ``--step``, else ``--set master.step``, else
    the SSP's step annotations, else 1 ms; where it came from is printed and written to the metadata.
    """
    from railcosim.cosim.fmi.extraction import temporary_folder

    if getattr(args, "fmu_kind", None) is not None:
        raise ScenarioError(f"--fmu-kind {args.fmu_kind}: an .ssp file names its own FMUs")
    master = ssp_master(args.set)
    name = ssp_name(args.scenario, args.set)  # before anything is read or written
    with temporary_folder("ssp") as extracted:  # removed on every exit: normal, error, Ctrl-C, SIGTERM
        return _run_ssp(args, master, name, extracted)


def _run_ssp(args: argparse.Namespace, master: dict[str, Any], name: str, extracted: Path) -> int:
    """:func:`run_ssp_command` with the archive's members extracted into ``extracted``."""
    from railcosim.cosim.ssp import read_ssp_details

    from .progress import ProgressBar
    from .runner import check_system, cosimulate
    from .scenario import load_scenario

    step, step_source = (args.step, "--step") if args.step is not None else (None, None)
    if step is None and "step" in master:
        step, step_source = positive("master.step", master["step"]), "--set master.step"
    details = read_ssp_details(args.scenario, fmu_dir=extracted, step=step, step_source=step_source)
    experiment = details.system.experiment
    if args.stop is not None:
        experiment = cosim.Experiment(experiment.start, args.stop, experiment.step)
    system = cosim.SystemDescription(details.system.components, details.system.connections, experiment,
                                     details.system.bonds)
    flags = {"step": experiment.step, **({"algorithm": args.algorithm} if args.algorithm else {})}
    # no excitation: no period, so an error-controlled step scales its signals over the whole run
    settings = load_scenario({"master": {"algorithm": "jacobi", "extrapolation": 1, **master, **flags},
                              "excitation": {}, "duration": experiment.stop - experiment.start}, name="ssp")
    try:  # its FMUs and connections (a zip bomb FMU too) before anything is written under --out
        system.validate()
    except cosim.SystemDescriptionError as error:  # name the FMU as a member of the archive, not the temp folder
        raise cosim.SystemDescriptionError(str(error).replace(str(extracted), str(args.scenario))) from None
    check_system(settings, system)  # master.error_signals and master.options.order name parts of this system
    for note in details.notes:
        tell(f"note: {note}")
    for warning in details.warnings:
        tell(f"warning: {warning}")
    tell(f"step {experiment.step!r} s from {details.step_source}")
    run_id = ssp_run_id(system, settings)
    out_dir = Path(args.out) / name / run_id
    output_folder(args.out)
    results_go(args, out_dir)
    ssp = {"file": str(args.scenario), "name": name, "run_id": run_id, "version": details.version,
           "step_source": details.step_source, "notes": list(details.notes), "warnings": list(details.warnings),
           "unit_conversions": [c.as_dict() for c in details.conversions]}
    with claimed(out_dir) as claim:  # one writer; a finished run is replaced only by one that has finished
        result = cosimulate(system, settings, out_dir=claim.target, slaves=args.slaves, loop=args.loop,
                            progress=ProgressBar(name, enabled=not (args.quiet or args.json)), metadata={"ssp": ssp})
    summary = {"ssp": str(args.scenario), "ssp_version": details.version, "name": name, "run_id": run_id,
               "algorithm": settings.algorithm, "extrapolation": settings.extrapolation, "step": experiment.step,
               "step_source": details.step_source, "step_control": settings.step_control, "out_dir": str(out_dir),
               "end_time": float(result.time[-1]), "counters": result.counters.as_dict()}
    print_summary(summary, args.json)
    return 0
