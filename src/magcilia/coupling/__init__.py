"""Where beams, magnetics and fluid meet: the coupled step, its solve, contact and loads.

* :class:`CoupledStep` -- one step of beams in the channel under loads (:mod:`.step`);
* :func:`coupled_solve` -- the solve of one step, plain arrays in, velocities and forces
  out, through the fluid method's factor (:class:`FluidMethod`, :class:`CoupledFactor`;
  :mod:`.solve`);
* :class:`WallResponse`, :func:`velocity_bounds` -- wall contact (:mod:`.contact`);
* :class:`Load`, :class:`MagneticCouple`, :class:`ChannelDrive` -- loads (:mod:`.loads`).

The physics packages (:mod:`magcilia.fluid`, :mod:`magcilia.beam`,
:mod:`magcilia.magnetics`) never import each other; this package is where they meet.
"""

from .contact import CONTACT_COMPLIANCE, WallResponse, on_wall, velocity_bounds
from .loads import ChannelDrive, FlowAtPoints, Load, MagneticCouple
from .solve import CoupledFactor, CoupledSolution, FluidMethod, apply_blocks, coupled_solve
from .step import CoupledStep, DivergenceError, StepOutput

__all__ = [
    "CONTACT_COMPLIANCE",
    "ChannelDrive",
    "CoupledFactor",
    "CoupledSolution",
    "CoupledStep",
    "DivergenceError",
    "FlowAtPoints",
    "FluidMethod",
    "Load",
    "MagneticCouple",
    "StepOutput",
    "WallResponse",
    "apply_blocks",
    "coupled_solve",
    "on_wall",
    "velocity_bounds",
]
