"""railcosim.fmus: the FMU sources (pythonfmu slaves) and their builder.

``framework`` holds the FMI plumbing shared by all FMUs, ``slaves`` the four FMUs
(VehicleBody, Bogie, HarvesterCircuit, Excitation), ``build`` the builder behind
``railcosim build-fmus``. The physics comes from :mod:`railcosim.physics`, bundled into every
FMU under a package name that includes the source token, so FMUs from different builds never
share (or shadow) each other's modules in one process.
"""
