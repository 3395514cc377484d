"""railcosim: FMI co-simulation of a railway vehicle on electromagnetic energy-harvesting suspensions.

Parts (each in its own top-level folder of the repository):

- :mod:`railcosim.physics`: the equations (numpy and scipy only; bundled into every FMU)
- :mod:`railcosim.fmus`: the FMU sources and their builder
- :mod:`railcosim.cosim`: the master algorithms
- :mod:`railcosim.harness`: scenarios, command line, studies and reports
"""

__version__ = "0.1.0"
