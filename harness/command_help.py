"""The texts of ``railcosim --help`` and ``railcosim COMMAND --help``: examples and each command's description."""

from __future__ import annotations

from railcosim.fmus.build import DEFAULT_OUT

__all__ = ["EPILOG", "ABOUT"]

#: The end of ``railcosim --help``: examples, where results go, the exit codes.
EPILOG = f"""\
examples:
  railcosim paper                             the main job (Case I and II, co-simulation vs harmonic)
  railcosim paper --ce 5e4 --fmu-kind native  the main job at one Ce, on the compiled FMUs
  railcosim run case2_aero --json             a shipped scenario, summary as JSON
  railcosim run my.toml --algorithm newton --step 1e-3 --set vehicle.unit_defaults.harvesting_coefficient=1e5
  railcosim reference case1_track --model harmonic
  railcosim validate my.toml                  check a scenario without running it
  railcosim sweep case2_aero --vary vehicle.unit_defaults.harvesting_coefficient=0:2e5:5
  railcosim reproduce                         the paper's Figs. 4, 5 and Table 2 (PNG + CSV)
  railcosim study --quick                     coupling-error studies: orders, stability, cost, report.md
  railcosim study ride --quick                harvested power against ride comfort on random track (Pareto front)
  railcosim study ride --quick --source cosim the same, co-simulated (each case against the exact reference)
  railcosim build-fmus --units 4 --modes 3    FMUs for the four-unit rigid vehicle
  railcosim info {DEFAULT_OUT / "Bogie.fmu"}         variables, units and validation of an FMU
  railcosim export case2_aero --out build/export   the FMUs and an SSP archive for other tools
  railcosim run build/export/railcosim.ssp    run an SSP system (edited elsewhere) with our master
  railcosim run model.ssp --set master.step=5e-4   an SSP 2.0 file (OMSimulator) at a step of our choice
  eval "$(railcosim env)"                     the environment a C host or another tool needs

--out: runs go under results/ (paper, run, reference, sweep: results/<scenario>/<run-id>/; reproduce
and study into a folder of their own below it); what is built goes under build/ (build-fmus, export).
exit codes: 0 success, 1 a run failed, 2 bad input or no command, 130 interrupted.
"""

#: Each subcommand's line in ``railcosim --help`` and its description in ``railcosim COMMAND --help``.
ABOUT: dict[str, tuple[str, str]] = {
    "paper": (
        "the main job: the paper's Case I and II, co-simulation next to the harmonic solution",
        "The paper's Case I (track) and Case II (aerodynamic load) of Sec. 4 for Ce in {0, 1e4, 5e4, "
        "1e5, 2e5} N s/m through the co-simulation of the full and the reduced model (the FMUs), next "
        "to the harmonic solution. --json prints the rows as a JSON list of objects with the keys "
        "case, model, Ce, U1_amplitude, P_in_mean, P_load_mean, P_coil_mean and source (cosim or "
        "harmonic). make run runs this."),
    "run": (
        "co-simulate a scenario",
        "Co-simulate a scenario with the FMUs and print a summary over the last "
        "excitation period (amplitude at X_1, mean input, harvested and coil "
        "power) with the run's counters. Signals and metadata are written to "
        "DIR/<scenario>/<run-id>/ while the run goes. SCENARIO may also be "
        "an .ssp file (SSP 1.0 or 2.0, e.g. from railcosim export or OMSimulator): "
        "its system runs with our master (default Jacobi, extrapolation 1), "
        "its step from --step, --set master.step or the SSP's step annotation "
        "(libcosim's or OMSimulator's), else 1 ms; --set then takes only master.* "
        "keys and name (default: the file's stem; results in DIR/<name>/<run-id>/)."),
    "reference": (
        "the monolithic reference of a scenario",
        "Summarise the monolithic reference: the time-domain full "
        "(Eq. 2-17) or reduced (Eq. 2-21) model by exact discretisation, "
        "or the harmonic steady state (Eq. 3-4..3-7). No FMUs run."),
    "validate": (
        "check a scenario (and its system of FMUs) without running it",
        "Read and check the scenario (every key, its values, the run's length and step), build "
        "its FMUs if missing or stale, and check the system of FMUs (instances, connections, "
        "causality, types, power bonds, the outputs the summary reads). Prints one line that describes the system, "
        "then its warnings; exit 2 names the first problem."),
    "sweep": (
        "run a scenario over a grid of parameter values, in parallel",
        "Run the Cartesian product of --vary values, each case a co-simulation, in worker "
        "processes (or on a Dask cluster with --scheduler). Cases already finished (their summary "
        "is on disk) are not run again, so a stopped sweep resumes. The table goes to "
        "DIR/<scenario>/sweep-<id>/table.csv and table.json."),
    "reproduce": (
        "the paper's Figs. 4 and 5 and the Table 2 wavelengths: PNG plots and their CSV data",
        "Co-simulate the paper's Case I and II (time histories at Ce = 5e4 N s/m; amplitude at X_1, "
        "input and harvested power against Ce) and the Table 2 wavelengths, with the harmonic "
        "solution on the same axes. Writes PNG plots, the CSV data behind them and trends.json "
        "(does the paper's trend hold?) into DIR."),
    "study": (
        "coupling-error studies: convergence orders, stability map, model error, cost",
        "Run every algorithm and extrapolation order on the Sec. 4 system against the monolithic "
        "reference: error against step size with fitted orders, the exact spectral radius of every "
        "algorithm's step map over Ce and step (boundary rho = 1), full-vs-reduced model error next "
        "to the coupling error, energy residual, accuracy against cost, and what other importers "
        "get (held inputs, importer.png). Writes study.csv (one row per run), PNG plots and "
        "report.md into DIR. WHICH runs one study on its own; 'ride' is the random-track study of "
        "harvested power against ride comfort (Sperling Wz, Wb-weighted r.m.s.) over Ce and speed on both German "
        "spectra, from the exact reference (--source reference, the default) into results/study/ride, or "
        "co-simulated (--source cosim, one run of the FMUs per case, with its difference from the exact reference) "
        "into results/study/ride-cosim (resumable, --workers or --scheduler)."),
    "build-fmus": (
        "build the FMUs (VehicleBody, Bogie, HarvesterCircuit, Excitation)",
        "Build the railcosim FMUs: with pythonfmu (--fmu-kind pythonfmu, the default: the physics in "
        "Python; the host needs Python with numpy and scipy) or compiled from C by the system C "
        "compiler (--fmu-kind native: FMI 2.0 FMUs with no Python at run time, input derivatives, "
        "directional derivatives, C sources in sources/). The number of units and body modes is fixed "
        "when an FMU is built (FMI variables are static); everything else is a parameter. "
        "The default is the paper's half vehicle: 2 units, 2 rigid modes."),
    "export": (
        "write the FMUs and an SSP archive of the coupled system for other tools",
        "Write the FMUs and an SSP 1.0 archive (SystemStructure.ssd: components, connectors, "
        "connections, parameter values, default experiment) of a scenario's system, by default the "
        "paper's Sec. 4 example on the track case, for SSP-capable tools (fmpy.ssp, libcosim, ...)."),
    "env": (
        "the environment a non-Python host needs to run the FMUs",
        "Print the exact environment (LD_PRELOAD, PYTHONHOME, PYTHONPATH) that a "
        "non-Python host (a C program, another tool) needs on this machine to "
        "load pythonfmu FMUs: eval \"$(railcosim env)\"."),
    "info": (
        "describe an FMU (variables, units, problems) or a results folder",
        "For an .fmu file: its variables, units, capabilities and every problem "
        "found (a missing binary or resources folder, a wrong modelIdentifier, "
        "fmpy's validation). For a results folder (results/<scenario>/<run-id>): "
        "how its run ended, including a run that was killed and never finished "
        "(exit 0 finished, 1 not finished, 2 no run recorded there)."),
}
