"""The C sources of one native FMU: the generated ``config.h`` and FMI 3 stubs, and ``fmu.c``.

``config.h`` tells the hand-written code in ``c/`` one FMU's value references, start values, index
names (``P_bogie_mass``, ``U_unit_force[]``...) and, for the body, constants computed by
:mod:`railcosim.physics` (Eq. 4-1..4-3). ``fmu.c`` includes everything: one translation unit.
"""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

from ..build import BuildStructure
from ..framework import Variable
from .description import LOG_CATEGORIES
from .layout import ELEMENT, FMI3_GROUPS, Fmi3Variable, Layout, fmi3_variables

__all__ = ["C_DIR", "FMI_HEADERS", "MODEL_FILES", "config_header", "fmi3_stubs", "write_sources"]

#: The hand-written C sources (model files, core, FMI wrappers).
C_DIR = Path(__file__).resolve().parent / "c"
#: The model file of each FMU kind, compiled with core.c and the FMI wrapper.
MODEL_FILES = {"VehicleBody": "body.c", "Bogie": "bogie.c", "HarvesterCircuit": "circuit.c",
               "Excitation": "excitation.c"}
#: The FMI standard headers each version's sources need (copied from fmpy's c-code/ into sources/).
FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _c_double(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else ("INFINITY" if value > 0 else "-INFINITY")


def _array(c_type: str, name: str, values: list[str]) -> str:
    return f"static const {c_type} {name}[] = {{{', '.join(values) if values else '0'}}};\n"


def _string_array(name: str, values: list[str]) -> str:
    """A constant array of C string literals (the pointers constant too)."""
    return _array("char *", name, values).replace("static const char *", "static const char *const ")


def _index_names(prefix: str, variables: tuple[Variable, ...]) -> str:
    """``#define P_name index`` for scalars and ``static const int P_name[] = {...}`` for arrays ``name[k]``."""
    scalars, arrays = [], {}
    for index, variable in enumerate(variables):
        match = ELEMENT.match(variable.name)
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
    # EJ comes from the first elastic frequency, even with 0 elastic modes
    text += f"#define BEAM_ROOT_1 {modal.beam_root(1)!r}\n"
    # int phi_n(x) fhat(x) dx of the beam's modes for L = 1 (it scales with L: phi depends on x/L only)
    for shape in modal.LINE_LOAD_SHAPES:
        beam = modal.project_line_load(lambda x: modal.beam_mode_shapes(max(n_modes, 2), x, 1.0), shape, 1.0,
                                       max(n_modes, 2))
        text += _array("double", f"BEAM_LOAD_{shape.upper()}", [repr(float(v)) for v in beam])
        # rigid body: int fhat dx and int x fhat dx for L = 1 (scale with L and L^2)
        rigid = modal.project_line_load(lambda x: np.stack([np.ones_like(x), x], axis=-1), shape, 1.0, 2)
        text += _array("double", f"RIGID_LOAD_{shape.upper()}", [repr(float(v)) for v in rigid])
    return text


def _fmi3_table(variables: list[Fmi3Variable]) -> str:
    """The FMI 3 value reference -> core elements table of ``fmi3.c``."""
    indices, entries = [], []
    for variable in variables:
        entries.append(f"{{{FMI3_GROUPS[variable.group]}, {len(indices)}, {len(variable.indices)}}}")
        indices.extend(str(i) for i in variable.indices)
    return ("typedef struct { int group; int offset; int count; } Rc3Variable; "
            "/* fmi3.c: value reference = position */\n"
            + f"#define N_FMI3_VARIABLES {len(variables)}u\n"
            + _array("int", "FMI3_INDEX", indices) + _array("Rc3Variable", "FMI3_VARIABLES", entries))


def _log_categories() -> str:
    """The log categories for ``core.c``: names, one index macro each (``RC_LOG_STATUS_ERROR``), all bits."""
    names = [name for name, _ in LOG_CATEGORIES]
    text = f"#define N_LOG_CATEGORIES {len(names)}\n" + _string_array("LOG_CATEGORIES", [_c_string(n) for n in names])
    for index, name in enumerate(names):  # logStatusError -> RC_LOG_STATUS_ERROR
        text += f"#define RC_LOG_{re.sub(r'(?<!^)(?=[A-Z])', '_', name[3:]).upper()} {index}\n"
    text += f"#define RC_LOG_ALL {(1 << len(names)) - 1}u\n#define LOG_CATEGORY_LIST {_c_string(', '.join(names))}\n"
    return text


def config_header(kind: str, structure: BuildStructure, layout: Layout, guid: str, identifier: str) -> str:
    """``config.h`` of one FMU: identity, value references, start values, index names, constants."""
    references = layout.value_references()
    lines = [f"/* Generated by railcosim build-fmus --fmu-kind native: {kind} ({structure.tag(kind)}). Do not edit. */\n",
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
        lines.append(_string_array(f"{singular}_NAMES", [_c_string(v.name) for v in variables]))
        lines.append(_index_names(prefix, variables))
    lines.append(_array("double", "REAL_PARAMETER_START", [_c_double(v.start) for v in layout.real_parameters]))
    lines.append(_array("int", "BOOL_PARAMETER_START", ["1" if v.start else "0" for v in layout.bool_parameters]))
    lines.append(_string_array("STRING_PARAMETER_START", [_c_string(v.start) for v in layout.string_parameters]))
    lines.append(_array("double", "INPUT_START", [_c_double(v.start) for v in layout.inputs]))
    if kind == "VehicleBody":
        lines.append(_body_constants(structure))
    lines.append(_fmi3_table(fmi3_variables(layout)))
    lines.append(_log_categories())
    return "".join(lines)


def fmi3_stubs(function_types: str, implemented: str) -> str:
    """Every FMI 3.0 function that ``fmi3.c`` does not define, returning fmi3Error.

    Importers such as fmpy look all of them up. ``function_types`` is the text of the standard
    header ``fmi3FunctionTypes.h``, ``implemented`` that of ``fmi3.c``.
    """
    text = ["/* Generated by railcosim build-fmus --fmu-kind native: the FMI 3.0 functions these FMUs do not support. */\n"]
    for result, name, parameters in re.findall(r"typedef\s+([\w\s\*]+?)\s*(fmi3\w+)TYPE\s*\(([^;]*?)\)\s*;",
                                               function_types, re.S):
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


def write_sources(sources: Path, kind: str, structure: BuildStructure, layout: Layout, guid: str, identifier: str,
                  fmi_version: int, headers: Path) -> Path:
    """Write the C sources of one FMU into the folder ``sources``; returns ``fmu.c``, the file to compile.

    ``headers`` is the folder of the FMI standard headers (copied in, so the sources compile anywhere).
    """
    sources.mkdir(parents=True, exist_ok=True)
    (sources / "config.h").write_text(config_header(kind, structure, layout, guid, identifier))
    wrapper = f"fmi{fmi_version}.c"
    for name in (MODEL_FILES[kind], "core.h", "core.c", wrapper):
        shutil.copy2(C_DIR / name, sources / name)
    for header in FMI_HEADERS[fmi_version]:
        shutil.copy2(headers / header, sources / header)
    stubs = ""
    if fmi_version == 3:
        (sources / "fmi3_stubs.c").write_text(fmi3_stubs((headers / "fmi3FunctionTypes.h").read_text(),
                                                         (C_DIR / wrapper).read_text()))
        stubs = '#include "fmi3_stubs.c"\n'
    unit = sources / "fmu.c"
    unit.write_text(f"/* {kind} native FMU, FMI {fmi_version}.0: one translation unit. "
                    "Build: cc -shared -fPIC fmu.c -lm */\n"
                    '#include "config.h"\n'
                    "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n"
                    f'#include "{MODEL_FILES[kind]}"\n#include "core.c"\n#include "{wrapper}"\n{stubs}')
    return unit
