"""tdu-viewer: the interactive web debugger (viser) for Target-dependent UNITER."""
