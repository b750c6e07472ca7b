"""Validation cases: the flexible cantilever in pulsating flow, a rigid plate translating
in the channel (the observed order of the fluid coupling), and the convergence of the
cilia model in the time step and the resolution."""
