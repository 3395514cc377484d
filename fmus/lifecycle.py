"""FMI 2.0's co-simulation states for the pythonfmu slaves: which call is legal when.

pythonfmu 0.7 gives a slave two ways to refuse a call (its C++ wrapper, ``fmi2.cpp`` and
``PySlaveInstance.cpp``): a Python exception, which the wrapper turns into ``fmi2Fatal`` (and
then releases the Python instance), and a falsy return of ``do_step``, which it turns into
``fmi2Discard``. There is no way to return ``fmi2Error``. So a call outside its states raises
here, except a step, which is refused with Discard and a logged message: the instance stays
usable, as after an Error of the native FMUs. What cannot be refused at all is on docs/fmus.md.
"""

from __future__ import annotations

__all__ = ["FmiStates", "INSTANTIATED", "INITIALIZATION", "STEP", "TERMINATED"]

#: FMI's state names (FMI 3.0 spelling, as the native FMUs' messages; FMI 2.0 calls Step Mode stepComplete).
INSTANTIATED, INITIALIZATION, STEP, TERMINATED = "Instantiated", "Initialization Mode", "Step Mode", "Terminated"


class FmiStates:
    """Mixed into :class:`~railcosim.fmus.framework.RailcosimSlave` (before pythonfmu's ``Fmi2Slave``).

    ``_mode`` is the state. The FMU state (``_get_fmu_state``, whose format the in-process slaves
    share) does not carry it: restoring a state changes the values, not the mode.
    """

    _mode: str = INSTANTIATED
    instance_name: str

    def _require(self, function: str, *modes: str) -> None:
        """Raise (pythonfmu: fmi2Fatal) unless the state is one of ``modes``: the Reference FMUs' check."""
        if self._mode not in modes:
            raise RuntimeError(f"{self.instance_name}: {function}: Illegal call sequence: the instance is in "
                               f"{self._mode}, the function is allowed in {' or '.join(modes)}")

    def _step_refusal(self) -> str | None:
        """Why a step may not be taken now (not in Step Mode), or None."""
        if self._mode == STEP:
            return None
        return f"fmi2DoStep: Illegal call sequence: the instance is in {self._mode}, the function is allowed in {STEP}"

    def _fixed(self, name: str) -> None:
        """Raise if parameter ``name`` (variability fixed) may not change now: after initialisation."""
        if self._mode in (STEP, TERMINATED):
            raise ValueError(f"{self.instance_name}: parameter {name} is fixed after initialisation")

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        """``fmi2SetupExperiment``: legal in Instantiated only."""
        self._require("fmi2SetupExperiment", INSTANTIATED)

    def enter_initialization_mode(self) -> None:
        """``fmi2EnterInitializationMode``: legal in Instantiated only."""
        self._require("fmi2EnterInitializationMode", INSTANTIATED)
        self._mode = INITIALIZATION

    def _exit_initialization(self) -> None:
        """Leave initialisation (the caller checked the state and built the physics)."""
        self._mode = STEP

    def terminate(self) -> None:
        """``fmi2Terminate``: afterwards nothing is stepped and no parameter set.

        Legal in Step Mode only, but accepted in every state: importers terminate every instance when
        a run ends, initialised or not (railcosim's own master does), and the one refusal pythonfmu
        has here is fmi2Fatal, after which the instance can no longer be freed.
        """
        self._mode = TERMINATED
