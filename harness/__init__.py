"""railcosim.harness: what users touch: the command line, scenarios, studies and reports."""
