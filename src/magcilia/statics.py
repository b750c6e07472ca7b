"""Static magneto-elastic equilibrium of cilia in a fixed uniform field (no fluid).

The same magnetic load as the dynamic run (:class:`magcilia.coupling.MagneticCouple`):
the couple per unit length on each element, ``(M x B0)_z h``, computed from the
magnetization in the current shape, is lumped onto the nodes and balanced against the
co-rotational internal forces by Newton's method (:func:`magcilia.beam.static_equilibrium`).
As in the dynamic run, the cilium is clamped at the height ``gap`` above a wall (default
``h0 / 2``: the axis of a cilium lying on it) that no node may go below; a field that
presses the cilium down lays it on the wall, held by contact forces. A hard-magnetic
cilium (a remanent magnetization) can turn past the vertical and snap: where the path
from the straight shape is lost, the shape beyond the snap is found and said to be so
(``snapped_at``). :func:`static_shape_of_case` takes all but the field from a case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .beam import CiliaBeams, CiliumGeometry, static_path
from .config import Case
from .coupling import MagneticCouple
from .magnetics import MagneticMaterial, RemanentMagnetization, UniformField, magnetization_model


@dataclass(frozen=True)
class StaticShape:
    """An equilibrium shape: nodes (n_nodes, 2) [m], tip position [m], tip angle [rad], the
    wall's contact force on each free node [N/m] (zeros without a wall), and the load
    factor where the shape snapped off the path from the straight one (None: the
    equilibrium was reached continuously, :func:`magcilia.beam.static_path`)."""

    nodes: NDArray
    tip: NDArray
    tip_angle: float
    contact_forces: NDArray
    snapped_at: float | None = None

    def as_dict(self) -> dict:
        return {"tip_x_m": float(self.tip[0]), "tip_y_m": float(self.tip[1]), "tip_angle_rad": self.tip_angle,
                "nodes_on_wall": self.nodes_on_wall, "continuous": self.snapped_at is None,
                "snapped_at_load_factor": self.snapped_at}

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
    remanent: tuple[ArrayLike, ArrayLike] | None = None,
    snap: bool = True,
) -> StaticShape:
    """Equilibrium of one cilium clamped at ``(0, gap)`` above a wall at ``y = 0`` that no
    node goes below (``gap`` [m] in ``(0, h0]``, default ``h0 / 2``; with ``wall=False``
    clamped at the origin in free space) in a uniform field of ``field_strength`` [T] at
    ``field_angle`` [rad] from +x, on the physical path: the field grows from zero and the
    shape is followed continuously from the straight one
    (:func:`magcilia.beam.static_path`), so that a fold onto the mirror branch is not
    taken. ``remanent``: a hard-magnetic material's remanent magnetization ``(M_r [A/m],
    angle from the axis [rad])``, each per element (n_elements,) or one value. Where the
    path is lost (a snap), with ``snap`` the shape beyond it is returned with
    ``snapped_at`` set; without, :class:`~magcilia.beam.ContactError`."""
    if wall and gap is not None and not 0.0 < gap <= geometry.h0:
        raise ValueError(f"gap = {gap} m must lie in (0, h0] = (0, {geometry.h0}] m: the clamp height above the wall")
    gap = (0.5 * geometry.h0 if gap is None else gap) if wall else None
    base = [[0.0, 0.0 if gap is None else gap]]
    beams = CiliaBeams(geometry, n_elements, base, clamp_angle)
    B = UniformField(field_strength, field_angle)(0.0)
    hard = None
    if remanent is not None:
        magnitude, angle = (np.broadcast_to(np.asarray(x, dtype=float), (1, n_elements)) for x in remanent)
        hard = RemanentMagnetization(magnitude, angle) if np.any(magnitude > 0.0) else None
    couple = MagneticCouple(beams, magnetization_model(material, model), lambda t: B, hard)
    path = static_path(beams, lambda q: couple.nodal_moments(q, B), load_steps=load_steps, gap=gap, snap=snap)
    q = path.q
    return StaticShape(q[0, :, :2].copy(), q[0, -1, :2].copy(), float(beams.tangent_angles(q)[0, -1]),
                       path.contact_forces[0], path.snapped_at)


def static_shape_of_case(case: Case, field_angle: float, field_strength: float | None = None,
                         clamp_angle: float = 0.0, wall: bool = True, load_steps: int = 4) -> StaticShape:
    """:func:`static_shape` of the first cilium of ``case``: its geometry, material (the
    remanent magnetization's profile included), beam elements, magnetization model and
    clamp height (``numerics.contact_gap``), in a uniform field of ``field_strength`` [T]
    (default: the case's field peak) at ``field_angle`` [rad] from +x."""
    g, m, nm = case.geometry, case.material, case.numerics
    geometry = CiliumGeometry(g.length, g.h0, g.h1, m.youngs_modulus, m.density)
    s = (np.arange(nm.beam_elements) + 0.5) / nm.beam_elements
    remanent = m.remanent_profile(s) if m.remanence > 0.0 else None
    strength = case.field_peak if field_strength is None else field_strength
    return static_shape(geometry, strength, field_angle, nm.beam_elements,
                        MagneticMaterial(m.chi_parallel, m.chi_perpendicular, m.chi_reading), nm.magnetics,
                        clamp_angle=clamp_angle, wall=wall, gap=nm.contact_gap, load_steps=load_steps,
                        remanent=remanent)
