"""railcosim.cosim: importing FMI 2.0 co-simulation FMUs and coupling them with our own master algorithms.

Generic: nothing here knows the railway FMUs (those are one plug-in, :mod:`railcosim.fmus`).
Modules, in the order they import each other: ``errors``; ``fmi``, ``system``; ``slaves``;
``coupling``, ``counters``, ``results``; ``master``; ``execution`` (what plug-ins see of a run);
``observers``, ``stepcontrol``; ``compiled``; ``run``; ``stability``, ``ssp`` (the docs'
co-simulation page says what each holds).
"""

from .counters import Counters
from .coupling import Checkpoint, Coupling
from .errors import CompiledLoopError, CosimError, FmuError, FmuFileError, Interrupted, RecordingError, SspError, \
    SspWarning, StabilityError, StabilityWarning, SystemDescriptionError, UnsafeArchiveError
from .execution import Block, Execution, Manipulator, Observable, Observer
from .master import ALGORITHMS, MasterAlgorithm, algorithm_by_name, register_algorithm
from .observers import DivergenceGuard, EnergyCorrection, EnergyMonitor, InterruptGuard, ProgressObserver, Recorder
from .results import CosimResult, load_signals, run_status
from .run import CoSimulation, run
from .slaves import register_inprocess
from .ssp import read_ssp, write_ssp
from .stability import STABLE_MARGIN, StabilityResult, StepMap, \
    largest_stable_step, stability, stability_warning
from .stepcontrol import SignalScales  # noqa: F401  (per-signal running magnitudes of the error control)
from .stepcontrol import STEP_CONTROLLERS, EnergyControl, FixedStep, RichardsonControl, StepController, \
    register_step_controller, step_controller
from .system import Component, Connection, Experiment, SystemDescription

__all__ = ["ALGORITHMS", "STEP_CONTROLLERS", "Block", "Checkpoint", "Component", "Connection", "CosimError",
           "CosimResult", "CoSimulation", "Counters", "Coupling", "DivergenceGuard", "EnergyControl",
           "EnergyCorrection", "EnergyMonitor", "Execution", "Experiment", "FixedStep", "InterruptGuard",
           "Interrupted", "Manipulator", "MasterAlgorithm", "Observable", "Observer", "ProgressObserver", "Recorder",
           "RecordingError", "RichardsonControl", "StepController", "SspError", "SystemDescription",
           "SystemDescriptionError", "algorithm_by_name", "load_signals", "read_ssp", "register_algorithm",
           "register_inprocess", "register_step_controller", "run", "run_status", "step_controller", "write_ssp"]
__all__ += ["CompiledLoopError", "FmuError", "FmuFileError", "SspWarning", "UnsafeArchiveError"]
__all__ += ["STABLE_MARGIN", "StabilityError", "StabilityResult", "StabilityWarning", "StepMap", "largest_stable_step",
            "stability", "stability_warning"]
