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

from ...cosim.compiled import find_compiler  # one rule for the compiler: the native FMUs and the compiled loop
from ...physics.errors import ParameterError
from ..build import FMU_KINDS, BuildStructure
from ..framework import UNITS, Variable

__all__ = ["NATIVE_KINDS", "build_native_fmus", "native_guid", "find_compiler",
           "NativeBuildError", "DEFAULT_NATIVE_OUT"]

#: The native FMUs, in build order (the same four as the pythonfmu ones).
NATIVE_KINDS = FMU_KINDS
#: Default output folder (ignored by git).
DEFAULT_NATIVE_OUT = Path("build") / "fmus" / "native"  # fmus.vehicle.fmu_folder(DEFAULT_OUT, "native")
C_DIR = Path(__file__).resolve().parent / "c"
#: The model file of each FMU kind, compiled with core.c and the FMI wrapper.
MODEL_FILES = {"VehicleBody": "body.c", "Bogie": "bogie.c", "HarvesterCircuit": "circuit.c",
               "Excitation": "excitation.c"}
#: The FMI standard headers each version's sources need (copied from fmpy's c-code/ into sources/).
FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
#: Compiler flags: C99, position-independent, optimised, every warning an error (the sources must
#: compile cleanly with other compilers too).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-D_POSIX_C_SOURCE=200809L")


#: GUID -> an FMU built with it in this process: the same GUID is the same sources, structure and FMI version,
#: so another folder gets a copy instead of a second compilation (tests and sweeps build the same FMUs often).
_BUILT: dict[str, Path] = {}


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (no compiler, or the compiler failed)."""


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
    lines.append(_fmi3_table(_fmi3_variables(layout)))
    return "".join(lines)


#: FMI 3 variable groups of fmi3.c (the core array each variable's elements are in).
_GROUPS = {"real": 0, "input": 1, "rate": 2, "rate2": 3, "output": 4, "bool": 5, "string": 6, "time": 7}


@dataclass(frozen=True)
class _Fmi3Variable:
    """One FMI 3 variable: a scalar, or the array of the FMI 2 variables ``name[1]`` .. ``name[n]``."""

    name: str
    group: str
    indices: tuple[int, ...]  # the core indices of its elements (position in the group's FMI 2 list)
    elements: tuple[Variable, ...]
    array: bool


def _fmi3_variables(layout: _Layout) -> list[_Fmi3Variable]:
    """The FMI 3 variables in value-reference order: time, parameters, inputs and their rates, outputs."""
    from ...rates import rate2_name, rate_name
    result = [_Fmi3Variable("time", "time", (0,), (Variable("time", "s", "simulation time"),), False)]
    groups = (("real", layout.real_parameters, None), ("input", layout.inputs, None),
              ("rate", layout.inputs, rate_name), ("rate2", layout.inputs, rate2_name),
              ("output", layout.outputs, None), ("bool", layout.bool_parameters, None),
              ("string", layout.string_parameters, None))
    for group, variables, naming in groups:
        members: dict[str, list[tuple[int, int, Variable]]] = {}
        for index, variable in enumerate(variables):
            match = _ELEMENT.match(variable.name)
            base = match[1] if match else variable.name
            members.setdefault(base, []).append((int(match[2]) if match else 0, index, variable))
        for base, elements in members.items():
            elements.sort()
            name = naming(base) if naming else base
            result.append(_Fmi3Variable(name, group, tuple(i for _, i, _ in elements),
                                        tuple(v for _, _, v in elements), bool(_ELEMENT.match(elements[0][2].name))))
    return result


def _fmi3_table(variables: list[_Fmi3Variable]) -> str:
    indices, entries = [], []
    for variable in variables:
        entries.append(f"{{{_GROUPS[variable.group]}, {len(indices)}, {len(variable.indices)}}}")
        indices.extend(str(i) for i in variable.indices)
    return ("typedef struct { int group; int offset; int count; } Rc3Variable; /* fmi3.c: value reference = position */\n"
            + f"#define N_FMI3_VARIABLES {len(variables)}u\n"
            + _array("int", "FMI3_INDEX", indices) + _array("Rc3Variable", "FMI3_VARIABLES", entries))


def _fmi3_stubs(implemented: str) -> str:
    """Every FMI 3.0 function that ``fmi3.c`` does not define, returning fmi3Error (importers such as fmpy
    look all of them up), from the function types in the standard header."""
    header = (_fmi_headers() / "fmi3FunctionTypes.h").read_text()
    text = ["/* Generated by railcosim build-fmus --kind native: the FMI 3.0 functions these FMUs do not support. */\n"]
    for result, name, parameters in re.findall(r"typedef\s+([\w\s\*]+?)\s*(fmi3\w+)TYPE\s*\(([^;]*?)\)\s*;", header,
                                               re.S):
        if re.search(rf"\b{name}\s*\(", implemented):
            continue
        parameters = " ".join(parameters.split())
        names = [part.strip().split()[-1].lstrip("*").split("[")[0] for part in parameters.split(",")
                 if part.strip() not in ("", "void")]
        unused = "".join(f" (void){n};" for n in names)
        result = " ".join(result.split())
        if result == "fmi3Instance":
            body = f"{unused} return NULL;"
        elif result == "void":
            body = unused
        else:
            body = f"{unused} return fmi3Error;"
        text.append(f"{result} {name}({parameters or 'void'}) {{{body} }}\n")
    return "".join(text)


def _unit_of(variable: Variable) -> str | None:
    return variable.unit if variable.unit in UNITS else None


def _units_and_experiment(root: Element, units: set[str]) -> None:
    """``UnitDefinitions`` (SI base-unit exponents, :data:`UNITS`) and the ``DefaultExperiment`` (both FMI versions)."""
    if units:
        definitions = SubElement(root, "UnitDefinitions")
        for name in sorted(units):
            unit = SubElement(definitions, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.001")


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
    _units_and_experiment(root, {_unit_of(v) for _, _, group in layout.groups for v in group if _unit_of(v)})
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


def _model_description3(kind: str, declaration: type, layout: _Layout, guid: str, identifier: str) -> bytes:
    """FMI 3.0 ``modelDescription.xml``: the same variables, arrays where FMI 2 has ``name[k]``."""
    from ..framework import RATE2_UNITS, RATE_UNITS
    description = (declaration.__doc__ or kind).strip().splitlines()[0]
    root = Element("fmiModelDescription", fmiVersion="3.0", modelName=kind, instantiationToken=guid,
                   description=description + " (native, FMI 3.0)", author="railcosim", version="0.1.0",
                   generationTool="railcosim build-fmus --kind native --fmi-version 3",
                   variableNamingConvention="structured")
    SubElement(root, "CoSimulation", modelIdentifier=identifier, needsExecutionTool="false",
               canBeInstantiatedOnlyOncePerProcess="false", canGetAndSetFMUState="true",
               canSerializeFMUState="true", providesDirectionalDerivatives="true",
               canHandleVariableCommunicationStepSize="true", maxOutputDerivativeOrder="0", hasEventMode="false",
               providesIntermediateUpdate="false", canReturnEarlyAfterIntermediateUpdate="false")
    variables = _fmi3_variables(layout)

    def unit_of(variable: _Fmi3Variable) -> str | None:
        unit = variable.elements[0].unit
        if variable.group == "rate":
            unit = RATE_UNITS.get(unit or "")
        elif variable.group == "rate2":
            unit = RATE2_UNITS.get(unit or "")
        return unit if unit in UNITS else None

    _units_and_experiment(root, {unit_of(v) for v in variables if unit_of(v)})
    model_variables = SubElement(root, "ModelVariables")
    reference_of = {}
    for vr, variable in enumerate(variables):
        for element in variable.elements:
            reference_of.setdefault((variable.group, element.name), vr)
    for vr, variable in enumerate(variables):
        first = variable.elements[0]
        text = first.description if not variable.array else re.sub(r"\b(unit|mode) \d+", r"each \1", first.description)
        if variable.group in ("rate", "rate2"):
            order = "first" if variable.group == "rate" else "second"
            text = f"{order} time derivative of the input over the next step (0: held input); FMI 3.0 has no " \
                   "input derivatives"
        attributes = {"name": variable.name, "valueReference": str(vr), "description": text}
        tag = {"bool": "Boolean", "string": "String"}.get(variable.group, "Float64")
        if variable.group == "time":
            attributes.update(causality="independent", variability="continuous")
        elif variable.group in ("real", "bool", "string"):
            attributes.update(causality="parameter", variability="fixed")
        elif variable.group in ("input", "rate", "rate2"):
            attributes.update(causality="input", variability="continuous")
        else:
            attributes.update(causality="output", variability="continuous", initial="calculated")
        if tag == "Float64" and unit_of(variable):
            attributes["unit"] = unit_of(variable)
        if variable.group == "output" and first.nominal is not None:
            attributes["nominal"] = repr(float(first.nominal))
        if variable.group in ("real", "input"):
            attributes["start"] = " ".join(repr(float(e.start)) for e in variable.elements)
        elif variable.group in ("rate", "rate2"):
            attributes["start"] = " ".join("0.0" for _ in variable.elements)
        elif variable.group == "bool":
            attributes["start"] = "true" if first.start else "false"
        element = SubElement(model_variables, tag, attributes)
        if variable.group == "string":
            SubElement(element, "Start", value=str(first.start))
        if variable.array:
            SubElement(element, "Dimension", start=str(len(variable.elements)))
    structure = SubElement(root, "ModelStructure")
    for vr, variable in enumerate(variables):
        if variable.group != "output":
            continue
        direct = sorted({reference_of[("input", name)] for e in variable.elements for name in e.depends_on})
        SubElement(structure, "Output", valueReference=str(vr), dependencies=" ".join(map(str, direct)))
    for vr, variable in enumerate(variables):
        if variable.group == "output":
            SubElement(structure, "InitialUnknown", valueReference=str(vr))
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def _identifier(kind: str, structure: BuildStructure) -> str:
    tag = structure.tag(kind)
    return kind if tag == "unit" or structure.is_default else f"{kind}_{tag}"


def _platform() -> tuple[str, str, str]:
    """This platform's binaries folder for FMI 2 (``linux64``) and FMI 3 (``x86_64-linux``), and the library suffix."""
    import fmpy
    return fmpy.platform, fmpy.platform_tuple, fmpy.sharedLibraryExtension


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


def native_guid(kind: str, structure: BuildStructure, token: str | None = None, fmi_version: int = 2) -> str:
    """The GUID (FMI 3: instantiation token) of a native FMU: from its kind, structure, FMI version and
    :func:`native_source_token`."""
    token = native_source_token() if token is None else token
    version = "" if fmi_version == 2 else f":fmi{fmi_version}"
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"railcosim:native:{kind}:{structure.tag(kind)}{version}:{token}")


def build_native_fmus(out: str | Path = DEFAULT_NATIVE_OUT, structure: BuildStructure = BuildStructure(),
                      kinds: Iterable[str] = NATIVE_KINDS, quiet: bool = True, fmi_version: int = 2) -> dict[str, Path]:
    """Build native FMI 2.0 (or 3.0) FMUs into ``out`` and return ``{kind: path}``.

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
    fmi_version : int
        2 (default; what railcosim's master runs) or 3: the same model code behind the FMI 3.0 API,
        with array variables where FMI 2 has ``name[1]`` .. ``name[n]``.

    Raises
    ------
    NativeBuildError
        No C compiler (the message says what to install or set), or the compiler failed (with its output).
    ParameterError
        An unknown kind.
    """
    kinds = tuple(kinds)
    if fmi_version not in (2, 3):
        raise ParameterError("fmi_version", fmi_version, "must be 2 or 3")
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
    platform, platform_tuple, suffix = _platform()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    token = native_source_token()
    paths = {}
    for kind in kinds:
        guid = native_guid(kind, structure, token, fmi_version)
        destination = out / structure.file_name(kind)
        built = _BUILT.get(guid)
        if built is not None and built.is_file():  # the same sources and structure, built before in this process
            if built.resolve() != destination.resolve():
                shutil.copy2(built, destination)
            paths[kind] = destination
            continue
        declaration = _declaration(kind, structure)
        layout = _Layout.of(declaration)
        identifier = _identifier(kind, structure)
        with tempfile.TemporaryDirectory(prefix="railcosim-native-") as tmp:
            staging = Path(tmp)
            sources = staging / "sources"
            sources.mkdir()
            (sources / "config.h").write_text(_config(kind, structure, layout, guid, identifier))
            wrapper = f"fmi{fmi_version}.c"
            for name in (MODEL_FILES[kind], "core.h", "core.c", wrapper):
                shutil.copy2(C_DIR / name, sources / name)
            for header in FMI_HEADERS[fmi_version]:
                shutil.copy2(headers / header, sources / header)
            stubs = ""
            if fmi_version == 3:
                (sources / "fmi3_stubs.c").write_text(_fmi3_stubs((C_DIR / wrapper).read_text()))
                stubs = '#include "fmi3_stubs.c"\n'
            (sources / "fmu.c").write_text(
                f"/* {kind} native FMU, FMI {fmi_version}.0: one translation unit. "
                "Build: cc -shared -fPIC fmu.c -lm */\n"
                '#include "config.h"\n'
                "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n"
                f'#include "{MODEL_FILES[kind]}"\n#include "core.c"\n#include "{wrapper}"\n{stubs}')
            folder = platform if fmi_version == 2 else platform_tuple  # linux64 / x86_64-linux
            binary = staging / "binaries" / folder / f"{identifier}{suffix}"
            binary.parent.mkdir(parents=True)
            command = [compiler, *CFLAGS, "-o", str(binary), str(sources / "fmu.c"), "-lm"]
            if not quiet:
                print(" ".join(command))
            result = subprocess.run(command, capture_output=True, text=True, cwd=sources)
            if result.returncode != 0:
                raise NativeBuildError(f"compiling the {kind} FMU failed ({' '.join(command)}):\n"
                                       f"{result.stdout}{result.stderr}")
            if fmi_version == 2:
                description = _model_description(kind, declaration, layout, guid, identifier, ["fmu.c"])
            else:
                description = _model_description3(kind, declaration, layout, guid, identifier)
                (staging / "sources" / "buildDescription.xml").write_text(
                    '<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
                    f'  <BuildConfiguration modelIdentifier="{identifier}">\n'
                    '    <SourceFileSet language="C99">\n      <SourceFile name="fmu.c"/>\n    </SourceFileSet>\n'
                    '    <Library name="m"/>\n  </BuildConfiguration>\n</fmiBuildDescription>\n')
            (staging / "modelDescription.xml").write_bytes(description)
            partial = destination.with_suffix(".fmu.partial")
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
                for path in sorted(staging.rglob("*")):
                    if path.is_file():
                        archive.write(path, path.relative_to(staging).as_posix())
            partial.replace(destination)  # never a half-written FMU under the final name
            paths[kind] = destination
            _BUILT[guid] = destination
    return paths
