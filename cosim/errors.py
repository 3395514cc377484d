"""Every error and warning class of :mod:`railcosim.cosim`, in one module that imports nothing else of it.

Any module of the package may raise these without importing the modules that define algorithms,
slaves or runs; users catch them from ``railcosim.cosim`` (which re-exports them).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CosimError", "CompiledLoopError", "FmuError", "FmuFileError", "Interrupted", "RecordingError",
           "SspError", "SspWarning", "StabilityError", "StabilityWarning", "SystemDescriptionError", "UnsafeArchiveError"]


class CosimError(RuntimeError):
    """A co-simulation that cannot go on; the message says where, why and what to try.

    Attributes
    ----------
    time : float or None
        Simulation time at which the run stopped (s).
    instance : str or None
        The FMU instance concerned, if one is.
    function : str or None
        The FMI function that failed, if one did.
    messages : list of str
        The FMU's log messages up to the failure.
    """

    def __init__(self, message: str, time: float | None = None, instance: str | None = None,
                 function: str | None = None, messages: list[str] | None = None) -> None:
        super().__init__(message)
        self.time, self.instance, self.function, self.messages = time, instance, function, messages or []


class FmuError(RuntimeError):
    """A failing FMI call, or an FMU refused before a call (status ``"refused"``).

    Attributes
    ----------
    instance : str
        Instance name.
    function : str
        FMI function, e.g. ``"fmi2DoStep"``.
    time : float or None
        Simulation time of the call (s).
    status : str
        FMI status name (``"error"``, ``"fatal"``, ``"discard"``, ...), or ``"refused"`` when the
        function was not called because the FMU cannot take it (broken file, no state support).
    messages : list of str
        The FMU's log messages up to the failure.
    """

    def __init__(self, instance: str, function: str, time: float | None, status: str, messages: list[str],
                 detail: str = "") -> None:
        self.instance, self.function, self.time, self.status, self.messages = instance, function, time, status, messages
        where = f" at t = {time:.9g} s" if time is not None else ""
        if status == "refused":
            text = f"FMU instance '{instance}': {function}{where} not called"
        else:
            text = f"FMU instance '{instance}': {function}{where} returned {status}"
        if detail:
            text += f": {detail}"
        if messages:
            text += "\n  FMU log: " + "\n  FMU log: ".join(messages[-5:])
        super().__init__(text)


class FmuFileError(ValueError):
    """An FMU file whose model description cannot be used (the message names the file and every problem).

    Attributes
    ----------
    path : Path
    problems : list of str
        As :func:`railcosim.cosim.fmi.check_fmu` gives them.
    """

    def __init__(self, path: Path, problems: list[str]) -> None:
        self.path, self.problems = path, problems
        super().__init__("; ".join(problems))


class SystemDescriptionError(ValueError):
    """An invalid system description; the message names what is wrong."""


class RecordingError(CosimError):
    """The results could not be written (the message names the file and the reason)."""


class CompiledLoopError(RuntimeError):
    """The compiled loop cannot take a run after all (found when it is built); the run takes the Python loop."""


class Interrupted(KeyboardInterrupt):
    """The run was interrupted (SIGINT or SIGTERM) and stopped at a communication point; results are flushed."""


class StabilityError(CosimError):
    """The step map of a system cannot be measured (no in-process slaves, a state that is not numeric)."""


class StabilityWarning(UserWarning):
    """The chosen fixed step is unstable for the chosen algorithm (see :func:`railcosim.cosim.stability_warning`)."""


class UnsafeArchiveError(ValueError):
    """A zip member (of an SSP or an FMU) larger, or compressed more, than extraction allows, or whose path leaves
    the folder; the message names the archive and the member."""


class SspError(ValueError):
    """An SSP file that cannot be written or read; the message names what is wrong."""


class SspWarning(UserWarning):
    """A parameter value that :func:`railcosim.cosim.read_ssp` converted to the type the FMU declares (1.0 for true)."""
