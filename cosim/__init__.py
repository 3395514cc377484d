"""railcosim.cosim (see the issues; not built yet)."""
