"""Loads on the coupled system: small objects behind one protocol.

A load acts on the beams (nodal forces and moments on their free DOFs), on the fluid (an
imposed flow that the beams then move in), or both. The coupled step
(:class:`~magcilia.coupling.CoupledStep`) asks each of its loads, at the time ``t`` at the
end of the step and in the shape ``q`` at its start:

* :meth:`Load.on_beams` -- nodal load (n_cilia, n_free) on the free DOFs [N/m, N m/m], or
  ``None``;
* :meth:`Load.on_fluid` -- an :class:`ImposedFlow` value: the velocity of the flow without
  the beams at the constrained points, its flux, and the drive that reconstructs its
  field; or ``None``.

The static solver (:func:`magcilia.statics.static_shape`) and the dynamic run share the
same :class:`MagneticCouple`. A new actuation (another field protocol, a magnetic
material with another law, a body force) is a new load, not a change of the step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..beam import CiliaBeams
from ..fluid import PeriodicChannel
from ..magnetics import RemanentMagnetization, Strips, magnetic_couple


class FlowAtPoints(NamedTuple):
    """An imposed flow without the beams: its velocity at the constrained points (2k,) [m/s],
    its flux [m^2/s], and ``drive``, the channel's driving value (a mean pressure gradient
    [Pa/m] or a flux [m^2/s], :class:`~magcilia.fluid.PeriodicChannel`) that reconstructs
    its field."""

    velocity: NDArray
    flux: float
    drive: float


class Load:
    """The protocol: a load that does nothing. Subclasses override what they act on."""

    def on_beams(self, q: NDArray, t: float) -> NDArray | None:
        """Nodal load on the free DOFs (n_cilia, n_free) in shape ``q`` (n_cilia, n_nodes, 3) at ``t`` [s]."""
        return None

    def on_fluid(self, points: NDArray, t: float) -> FlowAtPoints | None:
        """The imposed flow at the constrained ``points`` (k, 2) [m] at ``t`` [s]."""
        return None


class MagneticCouple(Load):
    """The magnetic body couple ``N_z = (M x B0)_z`` per unit volume on every element, from
    the magnetization of the deformed cilia (``magnetization``: a model of
    :mod:`magcilia.magnetics`, and ``remanent``, a
    :class:`~magcilia.magnetics.RemanentMagnetization` fixed in the material, or None) in
    the applied field ``field(t)`` (n_cilia, 2) [T]; per unit length ``N_z h``, lumped half
    onto each node of the element."""

    def __init__(self, beams: CiliaBeams, magnetization, field: Callable[[float], NDArray],
                 remanent: RemanentMagnetization | None = None) -> None:
        self.beams, self.magnetization, self.field, self.remanent = beams, magnetization, field, remanent

    def couple_per_length(self, q: NDArray, B: NDArray) -> NDArray:
        """``(M x B0)_z h`` (n_cilia, ne) [N m/m] in shape ``q`` for the field ``B`` (n_cilia, 2) [T]."""
        strips = Strips.from_nodes(q[..., :2], self.beams.element_thickness)
        if self.remanent is None:
            return magnetic_couple(self.magnetization.magnetization(strips, B), B, strips)
        M = self.magnetization.magnetization(strips, B, self.remanent.in_shape(strips))
        return magnetic_couple(M, B, strips)

    def nodal_moments(self, q: NDArray, B: NDArray) -> NDArray:
        """The lumped couple on all DOFs (n_cilia, n_dofs) [N m/m] (the clamped node's included)."""
        return self.beams.couple_load(self.couple_per_length(q, B))

    def on_beams(self, q: NDArray, t: float) -> NDArray:
        return self.beams.free(self.nodal_moments(q, self.field(t)))


class ChannelDrive(Load):
    """The flow the channel's own driving imposes: a mean pressure gradient (a back pressure
    where it opposes the pumping) or a prescribed flux, ``drive(t)`` [Pa/m or m^2/s] as the
    channel was built (``driving`` of :class:`~magcilia.fluid.PeriodicChannel`). The flow is
    linear in the drive: one solve of the unit drive at construction, scaled per step."""

    def __init__(self, channel: PeriodicChannel, drive: Callable[[float], float]) -> None:
        none = np.zeros((0, 2))
        self.drive = drive
        self.unit_flow = channel.solve_point_forces(none, none, drive=1.0)
        self._unit_flux = self.unit_flow.flux()

    def on_fluid(self, points: NDArray, t: float) -> FlowAtPoints:
        d = float(self.drive(t))
        return FlowAtPoints(d * self.unit_flow.velocity(points).ravel(), d * self._unit_flux, d)
