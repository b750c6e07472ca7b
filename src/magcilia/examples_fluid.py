"""The standalone fluid example: point forces on cilium-like rows in the reference channel."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .analytical import point_force_flux
from .fluid import PeriodicChannel

REFERENCE_LENGTH = 100e-6  # cilium length L [m]


def run_point_force_example(out: str | Path, n_cells: int = 2, elements_per_cell=(28, 30)) -> dict:
    """Solve the channel for 41 point forces per cell along a tilted line and report the flux.

    Each row mimics a cilium of length L tilted by 30 degrees, pushing the fluid in -x
    with 1e-6 N/m per point (the size of the fluid forces in the reference study).
    Writes ``field.vtu`` into ``out`` and returns the fluxes [m^2/s] and timings [s].
    """
    L = REFERENCE_LENGTH
    height, pitch, mu = 2 * L, 1.67 * L, 1e-3
    t0 = time.perf_counter()
    ch = PeriodicChannel(n_cells * pitch, height, n_cells, mu, elements_per_cell)
    t_build = time.perf_counter() - t0
    s = np.linspace(0.0, L, 41)[1:]
    angle = np.deg2rad(30.0)
    pts = np.vstack(
        [np.column_stack([(c + 0.5) * pitch + s * np.cos(angle), s * np.sin(angle)]) for c in range(n_cells)]
    )
    forces = np.tile([-1e-6, 0.0], (pts.shape[0], 1))
    sol = ch.solve_point_forces(pts, forces)
    path = sol.write(Path(out) / "field.vtu")
    return {
        "unknowns": ch.n_unknowns,
        "flux_m2_per_s": sol.flux(),
        "flux_cross_section_m2_per_s": sol.flux_through(0.0),
        "flux_identity_m2_per_s": point_force_flux(pts, forces, ch.width, height, mu),
        "assemble_and_factorise_s": t_build,
        "field_file": str(path),
    }
