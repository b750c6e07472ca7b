"""Static magneto-elastic equilibrium of cilia in a fixed uniform field (no fluid).

The same magnetic load as the dynamic run (:class:`magcilia.coupling.MagneticCouple`):
the couple per unit length on each element, ``(M x B0)_z h``, computed from the
magnetization in the current shape, is lumped onto the nodes and balanced against the
co-rotational internal forces by Newton's method (:func:`magcilia.beam.static_equilibrium`).
As in the dynamic run, the cilium is clamped at the height ``gap`` above a wall (default
``h0 / 2``: the axis of a cilium lying on it) that no node may go below; a field that
presses the cilium down lays it on the wall, held by contact forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .beam import CiliaBeams, CiliumGeometry, static_equilibrium
from .coupling import MagneticCouple
from .magnetics import MagneticMaterial, UniformField, magnetization_model


@dataclass(frozen=True)
class StaticShape:
    """An equilibrium shape: nodes (n_nodes, 2) [m], tip position [m], tip angle [rad] and the
    wall's contact force on each free node [N/m] (zeros without a wall)."""

    nodes: NDArray
    tip: NDArray
    tip_angle: float
    contact_forces: NDArray

    def as_dict(self) -> dict:
        return {"tip_x_m": float(self.tip[0]), "tip_y_m": float(self.tip[1]), "tip_angle_rad": self.tip_angle,
                "nodes_on_wall": self.nodes_on_wall}

    @property
    def nodes_on_wall(self) -> int:
        """Nodes the wall pushes on (contact force > 0)."""
        return int(np.count_nonzero(self.contact_forces > 0.0))


def static_shape(
    geometry: CiliumGeometry = CiliumGeometry(),
    field_strength: float = 22.6e-3,
    field_angle: float = np.pi / 4,
    n_elements: int = 40,
    material: MagneticMaterial = MagneticMaterial(),
    model: str = "integral",
    clamp_angle: float = 0.0,
    wall: bool = True,
    gap: float | None = None,
    load_steps: int = 4,
) -> StaticShape:
    """Equilibrium of one cilium clamped at ``(0, gap)`` above a wall at ``y = 0`` that no
    node goes below (``gap`` [m], default ``h0 / 2``; with ``wall=False`` clamped at the origin
    in free space) in a uniform field of ``field_strength`` [T] at ``field_angle`` [rad] from +x, on the
    physical path: the field grows from zero and the shape is followed continuously from
    the straight one (:func:`magcilia.beam.static_equilibrium`), so that a fold onto the
    mirror branch is not taken. Raises :class:`~magcilia.beam.ContactError` where no
    continuous path is found."""
    gap = (0.5 * geometry.h0 if gap is None else gap) if wall else None
    base = [[0.0, 0.0 if gap is None else gap]]
    beams = CiliaBeams(geometry, n_elements, base, clamp_angle)
    B = UniformField(field_strength, field_angle)(0.0)
    couple = MagneticCouple(beams, magnetization_model(material, model), lambda t: B)
    q, mu = static_equilibrium(beams, lambda q: couple.nodal_moments(q, B), load_steps=load_steps, gap=gap)
    return StaticShape(q[0, :, :2].copy(), q[0, -1, :2].copy(), float(beams.tangent_angles(q)[0, -1]), mu[0])
