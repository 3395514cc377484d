"""railcosim.cosim: importing FMUs and coupling them with our own master algorithms.

- :mod:`.fmi`: FMU import through fmpy (errors with instance, function, time and FMU log).
- :mod:`.system`: system descriptions (instances, connections, experiment) and their validation.
- :mod:`.slaves`: the slave protocol; FMU slaves and in-process slaves.
- :mod:`.master`: the coupling buffers, the algorithms (Jacobi, Gauss-Seidel, iterative,
  Newton), step control and energy monitoring.
- :mod:`.run`: :func:`run`, the entry point.
- :mod:`.ssp`: SSP 1.0 archives of a system (write, and read back to run here).
"""

from .master import ALGORITHMS, Counters, CosimError, EnergyControl, RichardsonControl
from .run import CosimResult, CoSimulation, run
from .ssp import SspError, read_ssp, write_ssp
from .system import Component, Connection, Experiment, SystemDescription, SystemDescriptionError

__all__ = ["ALGORITHMS", "Component", "Connection", "CosimError", "CosimResult", "CoSimulation", "Counters",
           "EnergyControl", "Experiment", "RichardsonControl", "SystemDescription", "SystemDescriptionError",
           "SspError", "read_ssp", "run", "write_ssp"]
