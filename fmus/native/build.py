"""Build the native (C) railcosim FMUs: ``railcosim build-fmus --kind native``.

For each FMU the builder

1. takes the variables from the pythonfmu declaration (``fmus/bogie.py`` and the others: one
   list for both kinds), without the ``*_rate`` companions: a native FMU takes input
   derivatives through ``fmi2SetRealInputDerivatives`` instead;
2. writes ``config.h``: value references, start values, index names (``P_bogie_mass``,
   ``U_unit_force[]``, ``Y_velocity``...) and, for the body, the constants that need numerical
   analysis, computed by :mod:`railcosim.physics` (the beam's roots of Eq. 4-3 and the modal
   projections of the line-load shapes per unit length);
3. writes ``fmu.c`` (one translation unit: config, model, core, FMI wrapper), compiles it with
   the system C compiler (``$CC``, else ``cc``/``gcc``/``clang``) and zips the FMU with the
   binary, ``modelDescription.xml`` and the C sources in ``sources/``.

Value references are unique across types (FMI 3 requires it; FMI 2 allows it): Real
parameters, inputs and outputs, then Boolean and String parameters.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from ...physics.errors import ParameterError
from ..build import FMU_KINDS, BuildStructure
from ..framework import UNITS, Variable

__all__ = ["NATIVE_KINDS", "build_native_fmus", "ensure_native_fmus", "native_guid", "find_compiler",
           "NativeBuildError", "DEFAULT_NATIVE_OUT"]

#: The native FMUs, in build order (the same four as the pythonfmu ones).
NATIVE_KINDS = FMU_KINDS
#: Default output folder (ignored by git).
DEFAULT_NATIVE_OUT = Path("build") / "fmus" / "native"  # fmus.vehicle.fmu_folder(DEFAULT_OUT, "native")
C_DIR = Path(__file__).resolve().parent / "c"
#: The model file of each FMU kind, compiled with core.c and the FMI wrapper.
MODEL_FILES = {"VehicleBody": "body.c", "Bogie": "bogie.c", "HarvesterCircuit": "circuit.c",
               "Excitation": "excitation.c"}
COMMON_FILES = ("core.h", "core.c", "fmi2.c")
#: Compiler flags: C99, position-independent, optimised, every warning an error (the sources must
#: compile cleanly with other compilers too).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-D_POSIX_C_SOURCE=200809L")


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (no compiler, or the compiler failed)."""


def find_compiler() -> str | None:
    """The C compiler: ``$CC`` if set (``None`` if it names no executable), else the first of
    ``cc``, ``gcc``, ``clang`` on the PATH."""
    if os.environ.get("CC"):
        return shutil.which(os.environ["CC"])
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _fmi_headers() -> Path:
    """The FMI 2.0 / 3.0 standard headers (fmpy ships them in ``c-code/``)."""
    import fmpy
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"the FMI headers are missing from fmpy ({folder}); reinstall fmpy")
    return folder


def _declaration(kind: str, structure: BuildStructure) -> type:
    """The pythonfmu declaration class of ``kind`` (variables, docstring) for ``structure``."""
    from .. import slaves
    if kind == "VehicleBody":
        return slaves.vehicle_body_class(n_units=structure.n_units, n_modes=structure.n_modes)
    if kind == "Excitation":
        return slaves.excitation_class(n_units=structure.n_units)
    return getattr(slaves, kind)


@dataclass(frozen=True)
class _Layout:
    """Value references and C index names of one FMU's variables."""

    real_parameters: tuple[Variable, ...]
    bool_parameters: tuple[Variable, ...]
    string_parameters: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]

    @classmethod
    def of(cls, declaration: type) -> "_Layout":
        parameters = declaration.PARAMETERS
        return cls(tuple(v for v in parameters if type(v.start) not in (bool, str)),
                   tuple(v for v in parameters if isinstance(v.start, bool)),
                   tuple(v for v in parameters if isinstance(v.start, str)),
                   tuple(declaration.INPUTS), tuple(declaration.OUTPUTS))

    @property
    def groups(self) -> tuple[tuple[str, str, tuple[Variable, ...]], ...]:
        """``(C prefix, macro base, variables)`` in value-reference order."""
        return (("P", "REAL_PARAMETERS", self.real_parameters), ("U", "INPUTS", self.inputs),
                ("Y", "OUTPUTS", self.outputs), ("B", "BOOL_PARAMETERS", self.bool_parameters),
                ("S", "STRING_PARAMETERS", self.string_parameters))

    def value_references(self) -> dict[str, int]:
        """Variable name -> value reference."""
        references, next_vr = {}, 0
        for _, _, variables in self.groups:
            for variable in variables:
                references[variable.name] = next_vr
                next_vr += 1
        return references


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _c_double(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else ("INFINITY" if value > 0 else "-INFINITY")


def _array(c_type: str, name: str, values: list[str]) -> str:
    return f"static const {c_type} {name}[] = {{{', '.join(values) if values else '0'}}};\n"


_ELEMENT = re.compile(r"^(\w+)\[(\d+)\]$")


def _index_names(prefix: str, variables: tuple[Variable, ...]) -> str:
    """``#define P_name index`` for scalars and ``static const int P_name[] = {...}`` for arrays ``name[k]``."""
    scalars, arrays = [], {}
    for index, variable in enumerate(variables):
        match = _ELEMENT.match(variable.name)
        if match:
            arrays.setdefault(match[1], {})[int(match[2])] = index
        else:
            scalars.append(f"#define {prefix}_{variable.name} {index}\n")
    text = "".join(scalars)
    for base, elements in arrays.items():
        ordered = [str(elements[k]) for k in sorted(elements)]
        text += f"static const int {prefix}_{base}[] = {{{', '.join(ordered)}}};\n"
    return text


def _body_constants(structure: BuildStructure) -> str:
    """The body's constants from physics: beam roots and load projections per unit length (Eq. 4-1..4-3)."""
    import numpy as np

    from ...physics import modal
    n_modes = structure.n_modes
    n_elastic = max(n_modes - 2, 0)
    roots = [modal.beam_root(j) for j in range(1, n_elastic + 1)]
    text = _array("double", "BEAM_ROOTS", [repr(r) for r in roots])
    text += f"#define BEAM_ROOT_1 {modal.beam_root(1)!r}\n"  # EJ from the first elastic frequency, even with 0 elastic modes
    # int phi_n(x) fhat(x) dx of the beam's modes for L = 1 (it scales with L: phi depends on x/L only)
    for shape in modal.LINE_LOAD_SHAPES:
        beam = modal.project_line_load(lambda x: modal.beam_mode_shapes(max(n_modes, 2), x, 1.0), shape, 1.0,
                                       max(n_modes, 2))
        text += _array("double", f"BEAM_LOAD_{shape.upper()}", [repr(float(v)) for v in beam])
        # rigid body: int fhat dx and int x fhat dx for L = 1 (scale with L and L^2)
        rigid = modal.project_line_load(lambda x: np.stack([np.ones_like(x), x], axis=-1), shape, 1.0, 2)
        text += _array("double", f"RIGID_LOAD_{shape.upper()}", [repr(float(v)) for v in rigid])
    return text


def _config(kind: str, structure: BuildStructure, layout: _Layout, guid: str, identifier: str) -> str:
    references = layout.value_references()
    lines = [f"/* Generated by railcosim build-fmus --kind native: {kind} ({structure.tag(kind)}). Do not edit. */\n",
             "#include <math.h>\n",
             f"#define MODEL_IDENTIFIER {identifier}\n", f"#define MODEL_NAME {_c_string(kind)}\n",
             f"#define MODEL_GUID {_c_string(guid)}\n",
             f"#define N_UNITS {structure.n_units}\n#define N_MODES {structure.n_modes}\n"]
    max_states = {"VehicleBody": 2 * structure.n_modes, "Bogie": 2, "HarvesterCircuit": 2, "Excitation": 0}[kind]
    lines.append(f"#define MAX_STATES {max_states}\n")
    for prefix, macro, variables in layout.groups:
        lines.append(f"#define N_{macro} {len(variables)}\n")
        first = references[variables[0].name] if variables else 0
        lines.append(f"#define VR_{macro} {first}\n")
        singular = macro[:-1] if macro.endswith("S") else macro  # INPUTS -> INPUT_NAMES, ...
        singular = singular.replace("PARAMETERS", "PARAMETER")
        lines.append(_array("char *", f"{singular}_NAMES", [_c_string(v.name) for v in variables]).replace(
            "static const char *", "static const char *const "))
        lines.append(_index_names(prefix, variables))
    lines.append(_array("double", "REAL_PARAMETER_START", [_c_double(v.start) for v in layout.real_parameters]))
    lines.append(_array("int", "BOOL_PARAMETER_START", ["1" if v.start else "0" for v in layout.bool_parameters]))
    lines.append(_array("char *", "STRING_PARAMETER_START", [_c_string(v.start) for v in layout.string_parameters])
                 .replace("static const char *", "static const char *const "))
    lines.append(_array("double", "INPUT_START", [_c_double(v.start) for v in layout.inputs]))
    if kind == "VehicleBody":
        lines.append(_body_constants(structure))
    return "".join(lines)


def _unit_of(variable: Variable) -> str | None:
    return variable.unit if variable.unit in UNITS else None


def _model_description(kind: str, declaration: type, layout: _Layout, guid: str, identifier: str,
                       sources: list[str]) -> bytes:
    """FMI 2.0 ``modelDescription.xml`` from the declarations."""
    description = (declaration.__doc__ or kind).strip().splitlines()[0]
    root = Element("fmiModelDescription", fmiVersion="2.0", modelName=kind, guid=guid,
                   description=description + " (native)", author="railcosim", version="0.1.0",
                   generationTool="railcosim build-fmus --kind native", variableNamingConvention="structured",
                   numberOfEventIndicators="0")
    cosim = SubElement(root, "CoSimulation", modelIdentifier=identifier, needsExecutionTool="false",
                       canHandleVariableCommunicationStepSize="true", canInterpolateInputs="true",
                       maxOutputDerivativeOrder="0", canRunAsynchronuously="false",
                       canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true",
                       canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                       providesDirectionalDerivative="true")
    files = SubElement(cosim, "SourceFiles")
    for name in sources:
        SubElement(files, "File", name=name)
    units = sorted({_unit_of(v) for _, _, group in layout.groups for v in group if _unit_of(v)})
    if units:
        definitions = SubElement(root, "UnitDefinitions")
        for name in units:
            unit = SubElement(definitions, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.001")
    variables = SubElement(root, "ModelVariables")
    references = layout.value_references()
    index: dict[str, int] = {}
    for prefix, _, group in layout.groups:
        for variable in group:
            attributes = {"name": variable.name, "valueReference": str(references[variable.name]),
                          "description": variable.description}
            if prefix in ("P", "B", "S"):
                attributes.update(causality="parameter", variability="fixed", initial="exact")
            elif prefix == "U":
                attributes.update(causality="input", variability="continuous")
            else:
                attributes.update(causality="output", variability="continuous", initial="calculated")
            scalar = SubElement(variables, "ScalarVariable", attributes)
            index[variable.name] = len(index) + 1
            if prefix == "B":
                SubElement(scalar, "Boolean", start="true" if variable.start else "false")
            elif prefix == "S":
                SubElement(scalar, "String", start=str(variable.start))
            else:
                real: dict[str, str] = {}
                if _unit_of(variable):
                    real["unit"] = variable.unit
                if prefix != "Y":
                    real["start"] = repr(float(variable.start))
                elif variable.nominal is not None:
                    real["nominal"] = repr(float(variable.nominal))
                SubElement(scalar, "Real", real)
    structure = SubElement(root, "ModelStructure")
    outputs = SubElement(structure, "Outputs")
    initial = SubElement(structure, "InitialUnknowns")
    parameters = sorted(index[v.name] for _, p, group in layout.groups if "PARAMETERS" in p for v in group)
    for variable in layout.outputs:
        direct = sorted(index[name] for name in variable.depends_on)
        SubElement(outputs, "Unknown", index=str(index[variable.name]), dependencies=" ".join(map(str, direct)))
        SubElement(initial, "Unknown", index=str(index[variable.name]),
                   dependencies=" ".join(map(str, sorted(parameters + direct))))
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def _identifier(kind: str, structure: BuildStructure) -> str:
    tag = structure.tag(kind)
    return kind if tag == "unit" or structure.is_default else f"{kind}_{tag}"


def _platform() -> tuple[str, str]:
    import fmpy
    return fmpy.platform, fmpy.sharedLibraryExtension


def native_source_token() -> str:
    """SHA-256 over the C sources and the Python declarations they are generated with."""
    digest = hashlib.sha256()
    package = Path(__file__).resolve().parent.parent
    files = sorted(C_DIR.glob("*.[ch]")) + [Path(__file__).resolve()] + [
        package / name for name in ("framework.py", "common.py", "bogie.py", "circuit.py", "body.py", "excitation.py")]
    for path in files:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def native_guid(kind: str, structure: BuildStructure, token: str | None = None) -> str:
    """The GUID of a native FMU: from its kind, structure and :func:`native_source_token`."""
    token = native_source_token() if token is None else token
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"railcosim:native:{kind}:{structure.tag(kind)}:{token}")


def ensure_native_fmus(structure: BuildStructure, fmu_dir: str | Path = DEFAULT_NATIVE_OUT) -> dict[str, Path]:
    """Paths of the native FMUs for ``structure`` in ``fmu_dir``, (re)built if missing or from other sources."""
    from fmpy import read_model_description

    fmu_dir = Path(fmu_dir)
    token = native_source_token()
    paths = {kind: fmu_dir / structure.file_name(kind) for kind in NATIVE_KINDS}
    stale = []
    for kind, path in paths.items():
        try:
            current = path.is_file() and read_model_description(str(path)).guid == native_guid(kind, structure, token)
        except Exception:  # unreadable: rebuild
            current = False
        if not current:
            stale.append(kind)
    if stale:
        build_native_fmus(fmu_dir, structure, kinds=stale)
    return paths


def build_native_fmus(out: str | Path = DEFAULT_NATIVE_OUT, structure: BuildStructure = BuildStructure(),
                      kinds: Iterable[str] = NATIVE_KINDS, quiet: bool = True) -> dict[str, Path]:
    """Build native FMI 2.0 FMUs into ``out`` and return ``{kind: path}``.

    Parameters
    ----------
    out : path
        Output folder (created). File names as for the pythonfmu FMUs (``Bogie.fmu``,
        ``VehicleBody_u4m3.fmu`` for other structures).
    structure : BuildStructure
        Number of units and body modes.
    kinds : iterable of str
        Which of :data:`NATIVE_KINDS` to build.
    quiet : bool
        Suppress the compiler command lines.

    Raises
    ------
    NativeBuildError
        No C compiler (the message says what to install or set), or the compiler failed (with its output).
    ParameterError
        An unknown kind.
    """
    kinds = tuple(kinds)
    unknown = [k for k in kinds if k not in NATIVE_KINDS]
    if unknown:
        raise ParameterError("kinds", unknown, f"must be among {', '.join(NATIVE_KINDS)}")
    compiler = find_compiler()
    if compiler is None:
        named = f"CC={os.environ['CC']!r} is not an executable" if os.environ.get("CC") else \
            "no C compiler (cc, gcc or clang) on the PATH"
        raise NativeBuildError(f"{named}: native FMUs are compiled at build time. Install one (Debian/Ubuntu: "
                               "apt install gcc; macOS: xcode-select --install) or set CC to its path; the "
                               "pythonfmu FMUs (--kind pythonfmu) need none")
    headers = _fmi_headers()
    platform, suffix = _platform()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    token = native_source_token()
    paths = {}
    for kind in kinds:
        declaration = _declaration(kind, structure)
        layout = _Layout.of(declaration)
        identifier = _identifier(kind, structure)
        guid = native_guid(kind, structure, token)
        with tempfile.TemporaryDirectory(prefix="railcosim-native-") as tmp:
            staging = Path(tmp)
            sources = staging / "sources"
            sources.mkdir()
            (sources / "config.h").write_text(_config(kind, structure, layout, guid, identifier))
            for name in (MODEL_FILES[kind],) + COMMON_FILES:
                shutil.copy2(C_DIR / name, sources / name)
            for header in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
                shutil.copy2(headers / header, sources / header)
            (sources / "fmu.c").write_text(
                f"/* {kind} native FMU, FMI 2.0: one translation unit. Build: cc -shared -fPIC fmu.c -lm */\n"
                '#include "config.h"\n'
                "#include <stdlib.h>\n#include <string.h>\n"
                f'#include "{MODEL_FILES[kind]}"\n#include "core.c"\n#include "fmi2.c"\n')
            binary = staging / "binaries" / platform / f"{identifier}{suffix}"
            binary.parent.mkdir(parents=True)
            command = [compiler, *CFLAGS, "-o", str(binary), str(sources / "fmu.c"), "-lm"]
            if not quiet:
                print(" ".join(command))
            result = subprocess.run(command, capture_output=True, text=True, cwd=sources)
            if result.returncode != 0:
                raise NativeBuildError(f"compiling the {kind} FMU failed ({' '.join(command)}):\n"
                                       f"{result.stdout}{result.stderr}")
            source_names = ["fmu.c"]
            (staging / "modelDescription.xml").write_bytes(
                _model_description(kind, declaration, layout, guid, identifier, source_names))
            destination = out / structure.file_name(kind)
            partial = destination.with_suffix(".fmu.partial")
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
                for path in sorted(staging.rglob("*")):
                    if path.is_file():
                        archive.write(path, path.relative_to(staging).as_posix())
            partial.replace(destination)  # never a half-written FMU under the final name
            paths[kind] = destination
    return paths
