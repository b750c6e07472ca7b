"""Static magneto-elastic equilibrium of cilia in a fixed uniform field (no fluid).

The same magnetic load as the dynamic run (:class:`magcilia.coupling.MagneticCouple`):
the couple per unit length on each element, ``(M x B0)_z h``, computed from the
magnetization in the current shape, is lumped onto the nodes and balanced against the
co-rotational internal forces by Newton's method (:func:`magcilia.beam.static_equilibrium`).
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
    """An equilibrium shape: nodes (n_nodes, 2) [m], tip position [m] and tip angle [rad]."""

    nodes: NDArray
    tip: NDArray
    tip_angle: float
    contact_forces: NDArray

    def as_dict(self) -> dict:
        return {"tip_x_m": float(self.tip[0]), "tip_y_m": float(self.tip[1]), "tip_angle_rad": self.tip_angle}


def static_shape(
    geometry: CiliumGeometry = CiliumGeometry(),
    field_strength: float = 22.6e-3,
    field_angle: float = np.pi / 4,
    n_elements: int = 40,
    material: MagneticMaterial = MagneticMaterial(),
    model: str = "integral",
    clamp_angle: float = 0.0,
    gap: float | None = None,
    load_steps: int = 4,
) -> StaticShape:
    """Equilibrium of one cilium clamped at the origin (or at ``(0, gap)`` with wall contact)
    in a uniform field of ``field_strength`` [T] at ``field_angle`` [rad] from +x, on the
    physical path: the field grows from zero and the shape is followed continuously from
    the straight one (:func:`magcilia.beam.static_equilibrium`), so that a fold onto the
    mirror branch is not taken. Raises :class:`~magcilia.beam.ContactError` where no
    continuous path is found."""
    base = [[0.0, 0.0 if gap is None else gap]]
    beams = CiliaBeams(geometry, n_elements, base, clamp_angle)
    B = UniformField(field_strength, field_angle)(0.0)
    couple = MagneticCouple(beams, magnetization_model(material, model), lambda t: B)
    q, mu = static_equilibrium(beams, lambda q: couple.nodal_moments(q, B), load_steps=load_steps, gap=gap)
    return StaticShape(q[0, :, :2].copy(), q[0, -1, :2].copy(), float(beams.tangent_angles(q)[0, -1]), mu[0])
