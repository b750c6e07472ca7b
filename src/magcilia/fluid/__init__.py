"""Stokes flow in the periodic microchannel.

* :class:`PeriodicChannel` -- Taylor-Hood Q2/Q1 Stokes solver, factorised once;
* :class:`ChannelSolution` -- a solved field: flux, point values, ParaView output;
* :class:`PointMobility`   -- precomputed point-force mobility ``C A^-1 C^T`` and flux weights
  (:class:`PointRows`: the interpolation rows it prepares for its compiled product);
* :class:`ArcMobility`     -- the same interface by the boundary integral of the cilia as arcs
  in the channel's Green's function (:mod:`magcilia.fluid.arcs`), no mesh;
* :class:`MeshGrading`, :class:`ChannelMesh` -- the structured graded mesh;
* :class:`ChannelGreen` -- the channel's Green's function as a series (no mesh), and the
  boundary-integral flux of a moving arc (:mod:`magcilia.fluid.green`).
"""

from .arcs import ArcFactor, ArcMobility
from .channel import ChannelSolution, PeriodicChannel, write_grid_fields
from .green import ChannelGreen
from .mesh import ChannelMesh, MeshGrading
from .mobility import PointMobility, PointRows

__all__ = [
    "ArcFactor",
    "ArcMobility",
    "ChannelGreen",
    "ChannelMesh",
    "ChannelSolution",
    "MeshGrading",
    "PeriodicChannel",
    "PointMobility",
    "PointRows",
    "write_grid_fields",
]
