"""railcosim.cosim: importing FMUs and coupling them with our own master algorithms.

- :mod:`.fmi`: FMU import through fmpy (errors with instance, function, time and FMU log).
- :mod:`.system`: system descriptions (instances, connections, experiment) and their validation.
- :mod:`.slaves`: the slave protocol; FMU slaves and in-process slaves.
- :mod:`.master`: the coupling buffers, the algorithms (Jacobi, Gauss-Seidel, iterative,
  Newton), step control and energy monitoring.
- :mod:`.run`: :func:`run`, the entry point.
- :mod:`.vehicle`: the railway vehicle as a system of railcosim FMUs.
"""

from .master import ALGORITHMS, Counters, CosimError, EnergyControl, RichardsonControl
from .run import CosimResult, CoSimulation, run
from .system import Component, Connection, Experiment, SystemDescription, SystemDescriptionError
from .vehicle import ensure_fmus, vehicle_system

__all__ = ["ALGORITHMS", "Component", "Connection", "CosimError", "CosimResult", "CoSimulation", "Counters",
           "EnergyControl", "Experiment", "RichardsonControl", "SystemDescription", "SystemDescriptionError",
           "ensure_fmus", "run", "vehicle_system"]
