"""Cilium mechanics: co-rotational tapered beams, Newmark and BDF2 stepping, wall contact.

* :class:`CiliumGeometry`, :class:`CiliaBeams` -- sections, element forces, tangent, mass;
* :class:`Newmark`, :class:`BDF2`, :func:`step_relation`, :func:`advance` -- the
  velocity-form time step (the reference Newmark scheme, and the second-order BDF2);
* :func:`solve_with_lower_bounds`, :func:`check_separation` -- wall contact, proximity;
* :class:`BeamStepper`, :func:`static_equilibrium` -- standalone dynamics and statics.

Uses numpy and scipy (and compiled kernels for the step relation's element pass and the
banded solves, :mod:`magcilia.accel`); knows nothing of the fluid or the magnetics.
"""

from .bdf import BDF2, BDF2Step
from .contact import (
    ContactError,
    ResponseColumns,
    active_set_multipliers,
    check_separation,
    closest_approach,
    solve_with_lower_bounds,
)
from .model import CiliaBeams, CiliumGeometry
from .newmark import BeamState, Newmark, StepRelation, advance, nodal_drag_matrix, step_relation
from .stepper import BeamStepper, StaticPath, static_equilibrium, static_path, wall_dofs

__all__ = [
    "BDF2",
    "BDF2Step",
    "BeamState",
    "BeamStepper",
    "CiliaBeams",
    "CiliumGeometry",
    "ContactError",
    "Newmark",
    "StepRelation",
    "ResponseColumns",
    "active_set_multipliers",
    "advance",
    "check_separation",
    "closest_approach",
    "nodal_drag_matrix",
    "solve_with_lower_bounds",
    "static_equilibrium",
    "static_path",
    "StaticPath",
    "step_relation",
    "wall_dofs",
]
