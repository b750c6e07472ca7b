"""Cilium mechanics: co-rotational tapered beams, Newmark stepping, wall contact.

* :class:`CiliumGeometry`, :class:`CiliaBeams` -- sections, element forces, tangent, mass;
* :class:`Newmark`, :func:`step_relation`, :func:`advance` -- the velocity-form time step;
* :func:`solve_with_lower_bounds`, :func:`check_separation` -- wall contact, proximity;
* :class:`BeamStepper`, :func:`static_equilibrium` -- standalone dynamics and statics.

Uses numpy and scipy (and compiled kernels for the step relation's element pass and the
banded solves, :mod:`magcilia.accel`); knows nothing of the fluid or the magnetics.
"""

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
