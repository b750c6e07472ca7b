"""Example 1: Stokes flow in the periodic channel driven by point forces (fluid model alone).

Run:  python examples/01_channel_point_forces.py [OUT_DIR]
Open OUT_DIR/field.vtu in ParaView to see the velocity and pressure.
"""

import sys

import numpy as np

from magcilia.analytical import point_force_flux
from magcilia.fluid import PeriodicChannel

L = 100e-6  # cilium length [m]


def main(out: str = "out/example01", elements_per_cell=(28, 30)) -> dict:
    channel = PeriodicChannel(width=1.67 * L, height=2 * L, n_cells=1, viscosity=1e-3,
                              elements_per_cell=elements_per_cell)
    points = np.column_stack([np.linspace(0.5, 1.5, 21) * L, np.full(21, 0.5 * L)])  # a horizontal row
    forces = np.tile([1e-6, 0.0], (21, 1))  # N/m on the fluid, along +x
    solution = channel.solve_point_forces(points, forces)
    solution.write(f"{out}/field.vtu")
    result = {
        "flux": solution.flux(),
        "identity": point_force_flux(points, forces, channel.width, channel.height, channel.viscosity),
        "velocity_at_first_point": solution.velocity(points[:1])[0].tolist(),
    }
    print(result)
    return result


if __name__ == "__main__":
    main(*sys.argv[1:2])
