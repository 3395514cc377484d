"""One FMU file: its model description, read from the zip, and its extracted folder while instances need it.

:meth:`FmuModel.open` reads a file once per process; :class:`~railcosim.cosim.fmi.FmuInstance`
asks for the extracted folder (:meth:`FmuModel.attach`), which the model shares among its
instances and deletes when none is live any more (:meth:`FmuModel.remove`).
"""

from __future__ import annotations

import os
import threading
import weakref
from pathlib import Path
from typing import Any, Protocol

from ..errors import FmuFileError
from .arrays import flatten_variables
from .check import inspect_fmu
from .extraction import delete_folder, extract_members, make_folder, register_folder

__all__ = ["FmuModel"]


def _co_simulation_flag(path: Path, attribute: str) -> bool:
    """Whether ``<CoSimulation>`` of the FMU's model description sets ``attribute`` to true."""
    import zipfile
    from xml.etree import ElementTree

    with zipfile.ZipFile(path) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    element = root.find("CoSimulation")
    return element is not None and element.get(attribute) in ("true", "1")


class _Instance(Protocol):
    """What a model needs of its instances: their name and whether they are dead (freed or failed fatally)."""

    name: str
    dead: bool


class FmuModel:
    """One FMU file: its model description, and its extracted folder while instances need it.

    The model description is read from the zip (no extraction), so opening and validating an FMU
    writes nothing. The folder is extracted the first time :attr:`unzip_dir` is asked for (by
    :class:`~railcosim.cosim.fmi.FmuInstance`), into the system temp folder within the limits of
    :func:`~railcosim.cosim.fmi.extraction.extract_members`, and shared by every instance of the model.

    Contract for the folder:

    * :meth:`remove` deletes it once every instance of this model in this
      process is freed (:meth:`~railcosim.cosim.fmi.FmuInstance.free`) or dead (failed fatally); it is idempotent, never
      raises for a missing folder, and keeps the folder (returning False) while an instance is
      still live, so calling it after a failed run is safe.
    * A removed model stays usable: the next :attr:`unzip_dir` extracts again, into the same path
      when it can (pythonfmu keeps the script's folder on ``sys.path`` and its modules in
      ``sys.modules``, so the same path keeps them valid). The same holds when something else
      deleted the folder: :attr:`unzip_dir` checks that it is still there.
    * Folders not removed are deleted when the interpreter exits (``atexit``, and in
      multiprocessing's forked workers at their exit), and when the model is garbage-collected;
      a process ended with ``os._exit`` calls :func:`~railcosim.cosim.fmi.remove_extracted_folders` first; what a
      process killed by a signal or a crash left is removed by the next process that extracts
      (:func:`~railcosim.cosim.fmi.extraction.clear_dead_folders`). Only the process that extracted a folder deletes it;
      a forked child extracts its own.

    Parameters
    ----------
    path : path
        The ``.fmu`` file.

    Attributes
    ----------
    path : Path
    model_description : fmpy ModelDescription
    fmi_version : int
        2 or 3.
    variables : dict of str -> fmpy ModelVariable or ElementVariable
        Every scalar by name; an FMI 3.0 array's elements as ``name[1]``, ``name[2]`` (:mod:`.arrays`).
    problems : list of str
        What :func:`check_fmu` found (an FMU with problems is described but never instantiated).

    Raises
    ------
    FileNotFoundError
        No such file.
    FmuFileError
        The model description cannot be read, or the FMU is not FMI 2.0 or 3.0 co-simulation.
    """

    _cache: dict[tuple[str, float], "FmuModel"] = {}
    _lock = threading.Lock()

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path).resolve()
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU file not found: {self.path}")
        stat = self.path.stat()
        self._stamp = (stat.st_mtime_ns, stat.st_size)  # the file the description was read from
        self.problems, self.model_description = inspect_fmu(self.path)
        if self.model_description is None:
            raise FmuFileError(self.path, self.problems)
        #: 2 or 3 (the model description's fmiVersion)
        self.fmi_version = 3 if self.model_description.fmiVersion.startswith("3.") else 2
        scalars = self.model_description.modelVariables if self.fmi_version == 2 else \
            flatten_variables(self.model_description.modelVariables)
        # FMI 3.0 spells it providesDirectionalDerivatives, which fmpy 0.3 does not read (it leaves False)
        self._fmi3_directional = self.fmi_version == 3 and _co_simulation_flag(self.path, "providesDirectionalDerivatives")
        #: every scalar by name, in declaration order; an FMI 3.0 array's elements as ``name[i]`` (:mod:`.arrays`)
        self.variables = {v.name: v for v in scalars}
        self._folder: Path | None = None  # the extracted folder (None: not extracted)
        self._owner = 0  # id of the process that extracted it
        self._finalizer: weakref.finalize | None = None
        self._instances: weakref.WeakSet[_Instance] = weakref.WeakSet()
        self._folder_lock = threading.RLock()

    def __getstate__(self) -> dict[str, Any]:
        # Pickled (to a worker process, or deep-copied): the description travels, the folder stays with its owner.
        state = {k: v for k, v in self.__dict__.items() if k not in ("_finalizer", "_instances", "_folder_lock")}
        state["_folder"], state["_owner"] = None, 0
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._finalizer, self._instances, self._folder_lock = None, weakref.WeakSet(), threading.RLock()

    @classmethod
    def open(cls, path: str | Path) -> "FmuModel":
        """The model for ``path``, read once per process (again if the file changed).

        The cached model may have been removed (:meth:`remove`): it extracts again when an instance
        needs it, so it is always safe to use.
        """
        resolved = Path(path).resolve()
        key = (str(resolved), resolved.stat().st_mtime if resolved.exists() else 0.0)
        with cls._lock:
            model = cls._cache.get(key)
            if model is None:
                model = cls._cache[key] = cls(resolved)
                # Earlier versions of the same file are stale: drop those no instance uses any more.
                for old in [k for k in cls._cache if k[0] == key[0] and k != key]:
                    if cls._cache[old].remove():
                        del cls._cache[old]
            return model

    @property
    def guid(self) -> str:
        """GUID of the model description."""
        return self.model_description.guid

    @property
    def name(self) -> str:
        """Model name."""
        return self.model_description.modelName

    @property
    def can_save_state(self) -> bool:
        """Whether the model description declares ``canGetAndSetFMUstate="true"`` (False when absent)."""
        return bool(self.model_description.coSimulation.canGetAndSetFMUstate)

    @property
    def can_interpolate_inputs(self) -> bool:
        """Whether the model description declares ``canInterpolateInputs="true"``: ``fmi2SetRealInputDerivatives``
        takes effect (railcosim's native FMUs take orders 1 and 2)."""
        # FMI 3.0 has no SetRealInputDerivatives (railcosim's FMI 3.0 FMUs take *_rate input arrays instead)
        return self.fmi_version == 2 and bool(self.model_description.coSimulation.canInterpolateInputs)

    @property
    def provides_directional_derivatives(self) -> bool:
        """Whether the model description declares ``providesDirectionalDerivative="true"``: at a communication
        point, ``fmi2GetDirectionalDerivative`` gives the partial derivatives of outputs by inputs (the
        feed-through; FMI 2.0 co-simulation has no derivative over a step)."""
        if self.fmi_version == 3:
            return self._fmi3_directional
        return bool(self.model_description.coSimulation.providesDirectionalDerivative)

    def variable(self, name: str) -> Any:
        """The fmpy ``ScalarVariable`` named ``name``; ``KeyError`` lists near names."""
        try:
            return self.variables[name]
        except KeyError:
            import difflib
            close = difflib.get_close_matches(name, self.variables, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"{self.path.name} has no variable '{name}'{hint}") from None

    # ------------------------------------------------------------------ the extracted folder
    @property
    def extracted(self) -> bool:
        """Whether this process holds an extracted folder of the FMU right now."""
        with self._folder_lock:
            return self._folder is not None and self._owner == os.getpid() and self._folder.is_dir()

    @property
    def unzip_dir(self) -> str:
        """The extracted folder, extracted now if it is not there (first use, removed, or deleted by others).

        Raises
        ------
        FmuFileError
            The file changed since the model description was read (open it again).
        """
        with self._folder_lock:
            folder = self._folder
            if folder is not None and self._owner == os.getpid() and (folder / "modelDescription.xml").is_file():
                return str(folder)
            stat = self.path.stat()
            if (stat.st_mtime_ns, stat.st_size) != self._stamp:
                # extracting now would pair this model description with another file's binary and script
                raise FmuFileError(self.path, [f"{self.path.name}: the file changed after its model description was "
                                               "read; open it again (FmuModel.open)"])
            previous = folder if folder is not None and self._owner == os.getpid() else None
            if self._finalizer is not None and previous is not None:
                self._finalizer()  # a partly deleted folder of ours: clear it before extracting again
            folder = make_folder(previous)
            try:  # within the size and ratio limits (a zip bomb is refused, naming the FMU and the member)
                extract_members(self.path, folder)
            except BaseException:
                delete_folder(str(folder), os.getpid())
                raise
            self._folder, self._owner = folder, os.getpid()
            register_folder(str(folder), self._owner)
            # also when the model is garbage-collected (models made directly, not through open())
            self._finalizer = weakref.finalize(self, delete_folder, str(folder), self._owner)
            self._finalizer.atexit = False  # remove_extracted_folders handles the exit
            return str(folder)

    def live_instances(self) -> list[str]:
        """Names of this model's instances that are neither freed nor dead (they keep the folder)."""
        return sorted(i.name for i in list(self._instances) if not i.dead)

    def attach(self, instance: _Instance) -> str:
        """Count ``instance`` as live from now (:meth:`remove` keeps the folder) and return the extracted folder.

        An instance whose folder cannot be extracted is marked dead (it keeps nothing) and the
        error (:attr:`unzip_dir`'s, or the disk's) is raised.
        """
        with self._folder_lock:
            self._instances.add(instance)
            try:
                return self.unzip_dir
            except Exception:
                instance.dead = True
                raise

    def remove(self) -> bool:
        """Delete the extracted folder once no instance of this model is live; idempotent.

        Call it when a run ends, after every instance is freed (also after a failure: dead
        instances do not count). The model stays usable and extracts again when needed.

        Returns
        -------
        bool
            True when no folder of this process is left (removed now, before, or never extracted);
            False when live instances (:meth:`live_instances`) keep it (it is then removed at exit).
        """
        with self._folder_lock:
            if self._folder is None:
                return True
            if self._owner != os.getpid():  # inherited through fork: the parent's folder, not ours to delete
                self._folder, self._finalizer = None, None
                return True
            if self.live_instances():
                return False
            if self._finalizer is not None:
                self._finalizer()
            else:
                delete_folder(str(self._folder), self._owner)
            # keep self._folder: extracting again reuses the path (see the class docstring)
            return not self._folder.exists()
