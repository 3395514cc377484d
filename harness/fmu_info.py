"""``railcosim info``: what an FMU file holds (variables, units, problems) or how a results folder's run ended."""

from __future__ import annotations

import argparse
import json
import re
import sys
import zipfile
from pathlib import Path

__all__ = ["guid_problems", "info_command", "results_status"]


def results_status(folder: Path, as_json: bool) -> int:
    """Print the status of the run whose results are in ``folder``; 0 finished, 1 not finished (killed, still
    going, or a result file damaged: its size or sha256 is not the one recorded), 2 no run there."""
    from railcosim.cosim import run_status

    status = run_status(folder)
    if as_json:
        print(json.dumps({"folder": str(folder), **status}, indent=2))
    else:
        print(f"{folder}: {status['message']}")
    if status["status"] is None:
        return 2
    return 0 if status["finished"] else 1


#: What the native FMUs' generationTool starts with: their binaries hold the GUID they were built with.
_NATIVE_TOOL = "railcosim build-fmus --fmu-kind native"
#: A GUID as the native FMUs write it (:func:`railcosim.fmus.native.native_guid`).
_GUID = re.compile(rb"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}")


def guid_problems(path: Path, md: object) -> list[str]:
    """Binaries of a native railcosim FMU that were not built with its model description's GUID.

    The native FMUs compile their GUID (FMI 3: instantiation token) into the binary and refuse an
    instantiation with another one; an FMU whose ``modelDescription.xml`` was edited or swapped
    cannot be instantiated. Read from the zip, nothing is loaded. Other FMUs: no check (``[]``).
    """
    if not str(getattr(md, "generationTool", "") or "").startswith(_NATIVE_TOOL):
        return []
    guid = str(getattr(md, "guid", "") or "")
    cosim = getattr(md, "coSimulation", None)
    identifier = getattr(cosim, "modelIdentifier", None)
    problems = []
    with zipfile.ZipFile(path) as archive:
        for member in archive.namelist():
            parts = member.split("/")
            if len(parts) != 3 or parts[0] != "binaries" or Path(parts[2]).stem != identifier:
                continue
            held = sorted({g.decode() for g in _GUID.findall(archive.read(member))})
            if guid not in held:
                built = f"built with {', '.join(held)}" if held else "holding no GUID"
                problems.append(f"{path.name}: the model description's guid {guid} is not the one its binary {member} "
                                f"was built with ({built}): the FMU refuses to be instantiated (a damaged or edited "
                                "modelDescription.xml?)")
    return problems


def info_command(args: argparse.Namespace) -> int:
    """``railcosim info FMU|FOLDER``: an FMU's description and every problem found, or a run's status."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(args.fmu)
    if path.is_dir():  # a results folder: how did its run end?
        return results_status(path, args.json)
    if not path.is_file():
        print(f"railcosim: error: FMU file {str(path)!r} not found", file=sys.stderr)
        return 2
    from railcosim.cosim.fmi import check_fmu

    broken = check_fmu(path)  # before fmpy: a missing binary or resources folder must not crash or pass as clean
    try:
        md = read_model_description(str(path))
    except Exception as error:  # not an FMU
        print(f"railcosim: error: {path} is not a readable FMU: {error}", file=sys.stderr)
        return 2
    mismatched = guid_problems(path, md)
    variables = [{"name": v.name, "causality": v.causality, "variability": v.variability, "type": v.type,
                  "unit": v.unit, "start": v.start, "description": v.description} for v in md.modelVariables]
    data = {"file": str(path), "model": md.modelName, "fmi_version": md.fmiVersion, "guid": md.guid,
            "description": md.description, "generation_tool": md.generationTool,
            "can_get_and_set_state": bool(md.coSimulation and md.coSimulation.canGetAndSetFMUstate),
            "problems": broken + mismatched + list(validate_fmu(str(path))), "variables": variables}
    damaged = 1 if data["problems"] else 0  # an FMU with a problem, as a damaged results folder: exit 1
    if args.json:
        print(json.dumps(data, indent=2, default=str))
        return damaged
    print(f"{data['model']} (FMI {data['fmi_version']}, {data['generation_tool']})\n  {data['description']}")
    print(f"  guid {data['guid']}; state save/restore: {data['can_get_and_set_state']}; "
          f"validation: {'clean' if not data['problems'] else data['problems']}")
    for causality in ("parameter", "input", "output"):
        selected = [v for v in variables if v["causality"] == causality]
        print(f"  {causality}s ({len(selected)}):")
        for v in selected:
            unit = f" [{v['unit']}]" if v["unit"] else ""
            start = f" = {v['start']}" if v["start"] is not None and causality != "output" else ""
            print(f"    {v['name']}{unit}{start}  {v['description'] or ''}")
    return damaged
