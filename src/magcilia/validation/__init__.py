"""Validation cases: the flexible cantilever in pulsating flow, and the
convergence of the cilia model in the time step and the resolution."""
