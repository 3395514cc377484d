"""What makes an FMU file unusable here, found without loading anything from it.

Reads only the zip's listing, ``modelDescription.xml`` and, for pythonfmu FMUs, the resources
its binary needs: a pythonfmu binary whose resources are missing dereferences a null pointer
(the process dies with SIGSEGV, without a message), so these are checked before it is loaded.
"""

from __future__ import annotations

import ast
import zipfile
from pathlib import Path
from typing import Any

from .extraction import archive_problems

__all__ = ["SLAVE_MODULE", "check_fmu", "inspect_fmu"]

def _platform(fmi_version: str = "2.0") -> tuple[str, str]:
    """fmpy's name of this platform's binaries folder (FMI 2.0: ``linux64``, ``win64``, ...; FMI 3.0:
    ``x86_64-linux``, ...) and its library suffix."""
    import fmpy

    folder = fmpy.platform_tuple if fmi_version.startswith("3.") else fmpy.platform
    return folder, fmpy.sharedLibraryExtension




#: What pythonfmu's binary reads from the resources folder: the module name of the FMU's script.
SLAVE_MODULE = "resources/slavemodule.txt"


def _binary_listing(names: set[str]) -> tuple[dict[str, list[str]], bool]:
    """Binary file names per platform folder (``binaries/<platform>/<file>``), and whether ``sources/`` exists."""
    platforms: dict[str, list[str]] = {}
    for name in names:
        parts = name.split("/")
        if len(parts) == 3 and parts[0] == "binaries" and parts[1] and parts[2]:
            platforms.setdefault(parts[1], []).append(parts[2])
    return {k: sorted(v) for k, v in sorted(platforms.items())}, any(n.startswith("sources/") for n in names)


def _script_defines(source: str) -> tuple[set[str], set[str], list[str], bool]:
    """Top-level names a pythonfmu script binds, the string constants in it, its classes, and a star import."""
    tree = ast.parse(source)
    bound: set[str] = set()
    classes: list[str] = []
    star = False
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            bound.add(node.name)
            classes.append(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                bound.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for alias in node.names:
                if alias.name == "*":
                    star = True
                else:
                    bound.add(alias.asname or alias.name.split(".")[0])
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    return bound, strings, classes, star


def _check_pythonfmu(label: str, archive: zipfile.ZipFile, names: set[str], md: Any, why: str) -> list[str]:
    """The resources a pythonfmu binary needs; without them it crashes the process (it does not report)."""
    if not any(n.startswith("resources/") for n in names):
        return [f"{label}: resources/ is missing: this pythonfmu FMU ({why}) needs {SLAVE_MODULE} and the Python "
                "script it names (its binary crashes the process without them)"]
    if SLAVE_MODULE not in names:
        return [f"{label}: {SLAVE_MODULE} is missing: this pythonfmu FMU ({why}) needs it to find its Python script "
                "(its binary crashes the process without it)"]
    module = archive.read(SLAVE_MODULE).decode("utf-8", "replace").splitlines()
    module = module[0].strip() if module else ""
    if not module:
        return [f"{label}: {SLAVE_MODULE} is empty: it must name the module of the FMU's Python script"]
    script = f"resources/{module}.py"
    if script not in names:
        return [f"{label}: {script} is missing: {SLAVE_MODULE} names the module {module!r}, whose script is not in "
                "the FMU (its binary crashes the process without it)"]
    # pythonfmu's binary runs the script and instantiates the class deriving deepest from Fmi2Slave; neither the
    # binary nor the script knows the model description's GUID (a fresh uuid1 per build). The standards-compatible
    # check left is that the model description's modelName (pythonfmu's default: the class name) is a class of
    # this script, so a model description taken from another FMU is caught. A modelName set in the script as a
    # string, or a script with a star import (whose names we cannot see), passes.
    try:
        bound, strings, classes, star = _script_defines(archive.read(script).decode("utf-8", "replace"))
    except SyntaxError as error:
        return [f"{label}: {script} is not valid Python (line {error.lineno}: {error.msg})"]
    if not star and md.modelName not in bound and md.modelName not in strings:
        defined = ", ".join(classes) if classes else "no class"
        return [f"{label}: modelName {md.modelName!r} (modelDescription.xml) is not a class of the script {script} "
                f"(it defines {defined}): the model description does not belong to this script"]
    return []


def inspect_fmu(path: Path) -> tuple[list[str], Any]:
    """The problems of an FMU file and its model description (None when it cannot be read)."""
    from fmpy import read_model_description

    label = path.name
    if not path.is_file():
        return [f"{label}: file not found ({path})"], None
    if not zipfile.is_zipfile(path):
        return [f"{label}: not a zip archive (an FMU is a zip file with modelDescription.xml at its top)"], None
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "modelDescription.xml" not in names:
                return [f"{label}: no modelDescription.xml at the top of the archive"], None
            try:
                md = read_model_description(str(path))
            except Exception as error:  # fmpy raises plain exceptions for XML and schema errors
                return [f"{label}: modelDescription.xml cannot be read: {error}"], None
            if md.fmiVersion != "2.0" and not md.fmiVersion.startswith("3."):
                return [f"{label}: fmiVersion {md.fmiVersion!r}: only FMI 2.0 and 3.0 co-simulation FMUs are "
                        "supported"], None
            if md.coSimulation is None:
                offers = "model exchange only" if md.modelExchange is not None else "neither interface"
                return [f"{label}: not a co-simulation FMU (modelDescription.xml has no <CoSimulation>; it offers "
                        f"{offers})"], None
            return _check_content(label, archive, names, md), md
    except (zipfile.BadZipFile, OSError) as error:
        return [f"{label}: cannot read the archive: {error}"], None


def _check_content(label: str, archive: zipfile.ZipFile, names: set[str], md: Any) -> list[str]:
    """Binary and (pythonfmu) resources of a readable FMI 2.0 or 3.0 co-simulation FMU."""
    # fmpy refuses to extract these (and a zip tool could write them outside the folder)
    problems = [f"{label}: illegal path {name!r} in the archive (FMI requires relative paths with forward slashes)"
                for name in sorted(names) if "\\" in name or ":" in name or name.startswith("/")]
    problems += archive_problems(archive, label)  # a zip bomb is refused before extraction is tried
    platform, suffix = _platform(md.fmiVersion)
    identifier = md.coSimulation.modelIdentifier
    binary = f"binaries/{platform}/{identifier}{suffix}"
    platforms, has_sources = _binary_listing(names)
    if binary not in names:
        here = [n for n in platforms.get(platform, []) if n.endswith(suffix)]
        if here:
            problems.append(f"{label}: modelIdentifier {identifier!r} (modelDescription.xml) does not match a binary: "
                            f"{binary} is missing; binaries/{platform}/ has {', '.join(here)} (the binary's file "
                            "name must be the modelIdentifier)")
        else:
            has = [f"{p} ({', '.join(files)})" for p, files in platforms.items()]
            if has_sources:
                has.append("sources/ (compile a binary for this platform first)")
            problems.append(f"{label}: {binary} is missing: this FMU has no binary for this platform ({platform}); "
                            f"it has: {', '.join(has) if has else 'no binaries'}")
    # pythonfmu FMUs: slavemodule.txt is pythonfmu's own marker; without resources/ the generation tool or the
    # binary (pythonfmu's loader reads "/slavemodule.txt") still tell.
    why = ""
    if SLAVE_MODULE in names:
        why = f"it has {SLAVE_MODULE}"
    elif (md.generationTool or "").lower().startswith("pythonfmu"):
        why = f"generationTool {md.generationTool!r}"
    elif binary in names and archive.getinfo(binary).file_size < 64 * 2**20 \
            and b"/slavemodule.txt" in archive.read(binary):
        why = "its binary is pythonfmu's loader"
    if why:
        problems += _check_pythonfmu(label, archive, names, md, why)
    return problems


def check_fmu(path: str | Path) -> list[str]:
    """What makes an FMU file unusable here, without loading anything from it.

    Reads only the zip's listing, ``modelDescription.xml`` and, for pythonfmu FMUs,
    ``resources/slavemodule.txt`` and the script it names (and the binary's bytes when the generation
    tool does not say pythonfmu and ``slavemodule.txt`` is absent).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.

    Returns
    -------
    list of str
        Human-readable problems, each starting with the file's name and naming what is missing or
        wrong (e.g. ``"Bogie.fmu: binaries/linux64/Bogie.so is missing: this FMU has no binary for
        this platform (linux64); it has: win64 (Bogie.dll)"``); empty when the FMU can be loaded.
        Covered: not a file, not a zip, no ``modelDescription.xml``, an unreadable model description,
        not FMI 2.0 or 3.0, not co-simulation, illegal member paths, no binary for this platform, a
        ``modelIdentifier`` naming no binary, and for pythonfmu FMUs (``resources/slavemodule.txt``,
        or ``generationTool`` PythonFMU, or pythonfmu's loader as binary) a missing ``resources/``,
        ``slavemodule.txt`` or script, and a ``modelName`` that is not a class of the script.
    """
    return inspect_fmu(Path(path))[0]
