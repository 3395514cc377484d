"""Where an SSP's files are read from: a folder, or an archive of which only the members used are extracted.

An archive's ``SystemStructure.ssd`` is extracted first; every other member is extracted when the
SSD names it (a component's FMU, a parameter set), within the limits of
:func:`railcosim.cosim.fmi.extraction.extract_members` (a member too large or compressed too
much is an :class:`~railcosim.cosim.errors.SspError` naming the archive and the member). Members
the SSD does not name are never written.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlparse

from ..errors import SspError, UnsafeArchiveError
from ..fmi.extraction import extract_members, new_folder, register_folder
from .namespaces import SSD_NAME

__all__ = ["SspSource"]


class SspSource:
    """The files of one SSP: an archive (extracted member by member as they are named), a folder, or an ``.ssd``.

    Parameters
    ----------
    path : path
        An ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an ``.ssd`` file.
    fmu_dir : path, optional
        Where an archive's members go (default: a new temporary folder ``railcosim-ssp-<pid>-*``,
        removed when the process exits; a caller that wants it gone sooner extracts into a
        :func:`~railcosim.cosim.fmi.extraction.temporary_folder`).

    Attributes
    ----------
    ssd : Path
        The ``SystemStructure.ssd`` (extracted, for an archive).
    base : Path
        The folder relative sources are resolved against (the SSD's).
    archive : Path or None
        The archive, if ``path`` is one.

    Raises
    ------
    SspError
        No such file, not a zip archive, no ``SystemStructure.ssd`` in it, or an SSD over the limits.
    """

    def __init__(self, path: str | Path, fmu_dir: str | Path | None = None) -> None:
        path = Path(path)
        self.archive: Path | None = None
        self._extracted: set[str] = set()
        if path.is_dir():
            self.ssd = path / SSD_NAME
        elif path.suffix.lower() == ".ssd":
            self.ssd = path
        elif not path.is_file():
            raise SspError(f"SSP file {str(path)!r} not found")
        else:
            try:
                with zipfile.ZipFile(path) as archive:
                    self._members = set(archive.namelist())
            except (zipfile.BadZipFile, OSError) as error:
                raise SspError(f"{path.name} is not an SSP archive: {error}") from None
            if SSD_NAME not in self._members:
                raise SspError(f"{path.name}: no {SSD_NAME} in the archive")
            self.archive = path
            if fmu_dir is not None:
                target = Path(fmu_dir)
                target.mkdir(parents=True, exist_ok=True)
            else:
                target = new_folder("ssp")
                register_folder(str(target), os.getpid())
            self.ssd = target / SSD_NAME
            self._extract(SSD_NAME)
        self.base = self.ssd.parent

    def _extract(self, member: str) -> None:
        """Extract one member of the archive into :attr:`base` (once)."""
        if member in self._extracted or member not in self._members:
            return  # absent: whoever opens the path says it is not found, naming the source
        assert self.archive is not None
        try:
            extract_members(self.archive, self.ssd.parent, [member], label=self.archive.name)
        except UnsafeArchiveError as error:
            raise SspError(str(error)) from None
        except (zipfile.BadZipFile, OSError, EOFError) as error:  # a damaged member (a bad CRC, a short file)
            raise SspError(f"{self.archive.name}: member {member!r} cannot be extracted: {error}") from None
        self._extracted.add(member)

    def file(self, uri: str, where: str) -> Path:
        """A component or parameter source URI (relative, or ``file:``) as a path; an archive's member is extracted.

        Raises
        ------
        SspError
            A URI scheme other than ``file:``, a relative path that leaves the SSP, or a member
            over the extraction limits, naming ``where`` (or the archive and the member).
        """
        parsed = urlparse(uri)
        if parsed.scheme == "file":
            return Path(unquote(parsed.path))
        if parsed.scheme and len(parsed.scheme) > 1:  # one letter: a Windows drive
            raise SspError(f"{where}: source {uri!r}: only relative and file: URIs are supported")
        relative = PurePosixPath(unquote(uri))
        if relative.is_absolute() or ".." in relative.parts:
            raise SspError(f"{where}: source {uri!r} must stay inside the SSP")
        parts = [part for part in relative.parts if part != "."]
        if self.archive is not None:
            self._extract("/".join(parts))
        return self.base.joinpath(*parts)
