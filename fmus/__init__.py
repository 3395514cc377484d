"""railcosim.fmus (see the issues; not built yet)."""
