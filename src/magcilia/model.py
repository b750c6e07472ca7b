"""The coupled model of one magnetic-cilia case: the pieces of a :class:`~magcilia.config.Case`,
built once and tied together.

* the unit cell (:mod:`magcilia.cell`): cilia per cell, width, phases;
* the beams (:mod:`magcilia.beam`): one tapered cilium per ``a``, clamped at ``contact_gap``
  above the wall, lying along +x at rest;
* the fluid (:mod:`magcilia.fluid`): the fluid method of ``numerics.coupling``, the arcs'
  boundary integral in the channel's Green's function (:class:`~magcilia.fluid.ArcMobility`,
  the default) or the precomputed point mobility on the graded Taylor-Hood channel
  (:class:`~magcilia.fluid.PointMobility`); the channel, factorised once, reconstructs
  the flow fields;
* the loads (:mod:`magcilia.coupling.loads`): the magnetic couple of the case's field
  protocol on the magnetization model of the case (induced, and remanent where the
  material is hard-magnetic), and a mean pressure gradient where one is imposed.
"""

from __future__ import annotations

from pathlib import Path

from .analytical import point_force_flux
from .beam import BDF2, CiliaBeams, CiliumGeometry, Newmark
from .config import Case
from .coupling import ChannelDrive, CoupledStep, MagneticCouple, StepOutput
from .fluid import ArcMobility, ChannelGreen, PeriodicChannel, PointMobility
from .magnetics import MagneticMaterial, magnetization_model


class CiliaModel(CoupledStep):
    """All parts of one magnetic-cilia case, built once. ``green_cache``: a directory for the
    point collocation's precomputed Green's function, shared by cases with the same channel."""

    def __init__(self, case: Case, green_cache: str | Path | None = None) -> None:
        g, m, nm = case.geometry, case.material, case.numerics
        self.case, self.cell = case, case.unit_cell
        self.geometry = CiliumGeometry(g.length, g.h0, g.h1, m.youngs_modulus, m.density)
        bases = [[(i + 0.5) * self.cell.spacing, nm.contact_gap] for i in range(self.cell.n_cilia)]
        beams = CiliaBeams(self.geometry, nm.beam_elements, bases)
        self.field = case.field.protocol_field(self.cell.phases)
        material = MagneticMaterial(m.chi_parallel, m.chi_perpendicular, m.chi_reading)
        self.magnetics = magnetization_model(material, nm.magnetics, period=self.cell.width)
        self.remanent = case.remanent(0.5 * (beams.s_nodes[1:] + beams.s_nodes[:-1]) / g.length)
        gradient = case.fluid.pressure_gradient
        channel = PeriodicChannel(self.cell.width, g.height, self.cell.n_cilia, case.fluid.viscosity,
                                  nm.fluid_elements, grading=case.mesh_grading(),
                                  driving="pressure_gradient" if gradient != 0.0 else "none")
        loads = [MagneticCouple(beams, self.magnetics, self.field, self.remanent)]
        if gradient != 0.0:
            loads.append(ChannelDrive(channel, lambda t: gradient))
        if nm.coupling == "boundary-integral":
            green = ChannelGreen(self.cell.width, g.height, case.fluid.viscosity)
            fluid = ArcMobility(green, beams.bases, beams.s_nodes, *case.arc_nodes)
        else:
            reach = min(1.1 * g.length + nm.contact_gap, 0.5 * (g.length + g.height))
            fluid = PointMobility(channel, reach, green_cache=green_cache)
        scheme = BDF2(nm.dt) if nm.scheme == "bdf2" else Newmark(nm.dt, *nm.newmark_parameters)
        super().__init__(beams, scheme, fluid, channel, loads, gap=nm.contact_gap,
                         min_separation=nm.min_separation)

    def flux_checks(self, output: StepOutput) -> tuple[float, float]:
        """The step's flux recomputed two other ways: from the reconstructed velocity field
        (one sparse solve) and from the exact identity for point forces in a periodic
        channel between no-slip walls, ``sum lam_x y (H - y) / (2 mu W)``, plus the flux
        of the imposed flow."""
        field = self.flow_field(output).flux()
        case = self.case
        identity = point_force_flux(output.points, output.forces, self.cell.width, case.geometry.height,
                                    case.fluid.viscosity)
        return field, identity + output.imposed_flux
