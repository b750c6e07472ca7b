"""Where beams, magnetics and fluid meet: the coupled step, its solve, contact and loads.

* :class:`CoupledStep` -- one step of beams in the channel under loads (:mod:`.step`);
* :func:`coupled_solve` -- the fictitious-domain solve of one step, plain arrays in,
  velocities and forces out (:mod:`.solve`);
* :class:`WallResponse`, :func:`velocity_bounds` -- wall contact (:mod:`.contact`);
* :class:`Load`, :class:`MagneticCouple`, :class:`ChannelDrive` -- loads (:mod:`.loads`).

The physics packages (:mod:`magcilia.fluid`, :mod:`magcilia.beam`,
:mod:`magcilia.magnetics`) never import each other; this package is where they meet.
"""

from .contact import CONTACT_COMPLIANCE, WallResponse, on_wall, velocity_bounds
from .loads import ChannelDrive, FlowAtPoints, Load, MagneticCouple
from .solve import CoupledSolution, apply_blocks, coupled_solve
from .step import MAIN_THREAD_SHARE, CoupledStep, DivergenceError, StepOutput, check_threads

__all__ = [
    "CONTACT_COMPLIANCE",
    "MAIN_THREAD_SHARE",
    "ChannelDrive",
    "CoupledSolution",
    "CoupledStep",
    "DivergenceError",
    "FlowAtPoints",
    "Load",
    "MagneticCouple",
    "StepOutput",
    "WallResponse",
    "apply_blocks",
    "check_threads",
    "coupled_solve",
    "on_wall",
    "velocity_bounds",
]
