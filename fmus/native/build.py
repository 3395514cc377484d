"""Build the native (C) railcosim FMUs: ``railcosim build-fmus --fmu-kind native``.

Each FMU takes its variables from the pythonfmu declaration (one list for both kinds, without
the ``*_rate`` companions: a native FMU takes input derivatives through
``fmi2SetRealInputDerivatives``), gets its C sources (:mod:`.sources`), is compiled by the
system C compiler and zipped with its ``modelDescription.xml`` (:mod:`.description`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Iterable
from pathlib import Path

from ...cosim.compiled import find_compiler  # one rule for the compiler: the native FMUs and the compiled loop
from ...physics.errors import ParameterError
from ..build import FMU_KINDS, BuildStructure, package_root
from ..framework import compute_source_token
from .description import build_description3, model_description2, model_description3
from .documentation import documentation_entry, documentation_html
from .layout import Layout
from .sources import C_DIR, write_sources

__all__ = ["NATIVE_KINDS", "build_native_fmus", "native_guid", "native_source_token", "find_compiler",
           "NativeBuildError", "DEFAULT_NATIVE_OUT"]

#: The native FMUs, in build order (the same four as the pythonfmu ones).
NATIVE_KINDS = FMU_KINDS
#: Default output folder (ignored by git).
DEFAULT_NATIVE_OUT = Path("build") / "fmus" / "native"  # fmus.vehicle.fmu_folder(DEFAULT_OUT, "native")
#: Compiler flags: C99, position-independent, optimised, every warning an error (the sources must
#: compile cleanly with other compilers too).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-D_POSIX_C_SOURCE=200809L")

#: GUID -> an FMU built with it in this process: the same GUID is the same sources, structure and FMI version,
#: so another folder gets a copy instead of a second compilation (tests and sweeps build the same FMUs often).
_BUILT: dict[str, Path] = {}


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (no compiler, or the compiler failed)."""


def _fmi_headers() -> Path:
    """The folder of the FMI 2.0 / 3.0 standard headers (fmpy ships them in ``c-code/``)."""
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


def _identifier(kind: str, structure: BuildStructure) -> str:
    tag = structure.tag(kind)
    return kind if tag == "unit" or structure.is_default else f"{kind}_{tag}"


def _platform() -> tuple[str, str, str]:
    """This platform's binaries folder for FMI 2 (``linux64``) and FMI 3 (``x86_64-linux``), and the library suffix."""
    import fmpy
    return fmpy.platform, fmpy.platform_tuple, fmpy.sharedLibraryExtension


def native_source_token() -> str:
    """SHA-256 over the C sources, this sub-package's modules that generate them, and the pythonfmu FMUs'
    token (:func:`~railcosim.fmus.framework.compute_source_token`: ``physics/*.py`` and the FMUs' declarations,
    where the start values, the beam's roots and the load projections written into the C come from)."""
    digest = hashlib.sha256(compute_source_token(package_root()).encode())
    for path in sorted(C_DIR.glob("*.[ch]")) + sorted(Path(__file__).resolve().parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def native_guid(kind: str, structure: BuildStructure, token: str | None = None, fmi_version: int = 2) -> str:
    """The GUID (FMI 3: instantiation token) of a native FMU: from its kind, structure, FMI version and
    :func:`native_source_token`."""
    token = native_source_token() if token is None else token
    version = "" if fmi_version == 2 else f":fmi{fmi_version}"
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"railcosim:native:{kind}:{structure.tag(kind)}{version}:{token}")


def _missing_compiler() -> NativeBuildError:
    """The error for no C compiler: what is missing, and what to install or set."""
    named = f"CC={os.environ['CC']!r} is not an executable" if os.environ.get("CC") else \
        "no C compiler (cc, gcc or clang) on the PATH"
    return NativeBuildError(f"{named}: native FMUs are compiled at build time. Install one (Debian/Ubuntu: "
                            "apt install gcc; macOS: xcode-select --install) or set CC to its path; the "
                            "pythonfmu FMUs (--fmu-kind pythonfmu) need none")


def _compile(compiler: str, unit: Path, binary: Path, kind: str, quiet: bool) -> None:
    """Compile the translation unit ``unit`` into the shared library ``binary``."""
    binary.parent.mkdir(parents=True)
    command = [compiler, *CFLAGS, "-o", str(binary), str(unit), "-lm"]
    if not quiet:
        print(" ".join(command))
    result = subprocess.run(command, capture_output=True, text=True, cwd=unit.parent)
    if result.returncode != 0:
        raise NativeBuildError(f"compiling the {kind} FMU failed ({' '.join(command)}):\n"
                               f"{result.stdout}{result.stderr}")


def _package(staging: Path, destination: Path) -> None:
    """Zip the folder ``staging`` into the FMU ``destination``, never leaving a half-written FMU under that name."""
    partial = destination.with_suffix(".fmu.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(staging.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(staging).as_posix())
    partial.replace(destination)


def _build_one(kind: str, structure: BuildStructure, guid: str, destination: Path, compiler: str, headers: Path,
               quiet: bool, fmi_version: int) -> None:
    """Generate, compile and package one FMU into ``destination`` (``headers``: the FMI headers' folder)."""
    declaration = _declaration(kind, structure)
    layout = Layout.of(declaration)
    identifier = _identifier(kind, structure)
    platform, platform_tuple, suffix = _platform()
    with tempfile.TemporaryDirectory(prefix="railcosim-native-") as tmp:
        staging = Path(tmp)
        unit = write_sources(staging / "sources", kind, structure, layout, guid, identifier, fmi_version, headers)
        folder = platform if fmi_version == 2 else platform_tuple  # linux64 / x86_64-linux
        _compile(compiler, unit, staging / "binaries" / folder / f"{identifier}{suffix}", kind, quiet)
        if fmi_version == 2:
            description = model_description2(kind, declaration, layout, guid, identifier, [unit.name])
        else:
            description = model_description3(kind, declaration, layout, guid, identifier)
            (staging / "sources" / "buildDescription.xml").write_text(build_description3(identifier))
        (staging / "modelDescription.xml").write_bytes(description)
        page = staging / documentation_entry(fmi_version)
        page.parent.mkdir()
        page.write_text(documentation_html(kind, fmi_version), encoding="utf-8")
        _package(staging, destination)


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
        2 (default; what the shipped scenarios run) or 3: the same model code behind the FMI 3.0 API,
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
        raise _missing_compiler()
    headers = _fmi_headers()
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
        else:
            _build_one(kind, structure, guid, destination, compiler, headers, quiet, fmi_version)
            _BUILT[guid] = destination
        paths[kind] = destination
    return paths
