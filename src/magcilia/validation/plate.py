"""A rigid plate translating in the channel: the observed order of the fluid coupling.

The reference problem for the coupling the cilia use, with the motion prescribed. A
straight plate of length ``L = H / 2`` stands normal to the bottom wall of a square
periodic cell (``a = H``) and translates along the wall at speed ``U``; the fluid
velocity equals ``U e_x`` on the plate and zero on both walls. It drives the bulk flux
``q = (1/a) int u_x dA``, reported as ``q / (U H)`` (independent of the viscosity). Each
discretisation is the Q2/Q1 channel of :mod:`magcilia.fluid` on a uniform ``n x n`` mesh
(``h = H / n``), with point forces ``F`` at ``n`` points spaced ``h / 2`` along the plate
(the point on the wall is the wall's own) that give the fluid the plate's velocity there:
``M F = U``, ``M = C A^{-1} C^T`` the point mobility, ``q = w . F`` (as
:class:`magcilia.fluid.PointMobility` forms them, here by direct solves,
:meth:`~magcilia.fluid.PeriodicChannel.point_mobility`):

* ``collocation``: the plate at ``x = a/2 + 0.3 h``, inside a column of elements and off
  their node columns, so that the velocity is collocated at points between the nodes, as
  on a cilium. The flow's kink across the plate lies inside the elements.
* ``fitted``: the plate on a vertex line, ``x = a/2``: the points are Q2 nodes, the
  collocation holds the nodal velocities on the plate, and the kink lies on element
  edges (the pressure, continuous Q1, still cannot jump across the plate).

Both place the plate in the same position relative to the mesh at every ``n``, so the
error has a regular expansion in ``h``; the flux converges at about first order to one
limit. :data:`REFERENCE_FILE` holds the levels ``n = 16 ... 128`` of both and their
extrapolation (:func:`magcilia.validation.orders.extrapolate`), written by::

    python -m magcilia.validation.plate

The first order is that of the plate's foot: a plate that slides on a no-slip wall
scrapes it, and the stress is singular in the corner. Held clear of the wall
(``gap > 0``: both ends are free edges, as a cilium's are), the same plate has a
reference value from a second method with no mesh, the boundary integral of
:mod:`magcilia.fluid.green` (:func:`boundary_integral_plate_flux`), which the collocation
approaches within a few parts in ten thousand already at ``n = 32``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..fluid import MeshGrading, PeriodicChannel
from ..fluid.green import ChannelGreen, chebyshev_nodes
from .orders import Extrapolation, extrapolate

#: where the plate sits in its column of elements, as a fraction of ``h``
OFFSETS = {"collocation": 0.3, "fitted": 0.0}
#: the levels of the stored reference
REFERENCE_LEVELS = (16, 24, 32, 48, 64, 96, 128)
REFERENCE_FILE = Path(__file__).with_name("plate_reference.json")
#: the height of the plate held clear of the wall (``H / 16``: its foot on a row of vertices where 16 divides n)
CLEAR_GAP = 1.0 / 16.0


def plate_points(n: int, method: str = "collocation", gap: float = 0.0, length: float = 0.5) -> np.ndarray:
    """The constrained points of the plate on the ``n x n`` mesh of the unit cell, (m, 2): spaced
    ``h / 2`` from its lower end at height ``gap`` (left to the wall where it is 0) to its top."""
    if method not in OFFSETS:
        raise ValueError(f"method must be one of {sorted(OFFSETS)}, got {method!r}")
    h = 1.0 / n
    y = gap + 0.5 * h * np.arange(0 if gap > 0 else 1, int(round(2 * length / h)) + 1)
    return np.column_stack([np.full(y.size, 0.5 + OFFSETS[method] * h), y])


def plate_flux(n: int, method: str = "collocation", gap: float = 0.0) -> float:
    """``q / (U H)`` of the plate translating at ``U`` on the uniform ``n x n`` mesh (module
    docstring); ``gap``: the plate held that far above the wall, its length ``1/2 - gap``
    (a multiple of ``h / 2``, so that it sits alike at every ``n``)."""
    if n < 4 or n % 2:
        raise ValueError(f"n must be an even number of elements >= 4, got {n!r}")
    if not np.isclose(2 * n * gap, round(2 * n * gap)):
        raise ValueError(f"gap must be a multiple of h/2 = {0.5 / n!r}, got {gap!r}")
    channel = PeriodicChannel(1.0, 1.0, 1, 1.0, (n, n), grading=MeshGrading.uniform())
    points = plate_points(n, method, gap, 0.5 - gap)
    mobility, flux_weights = channel.point_mobility(points)
    velocity = np.tile([1.0, 0.0], points.shape[0])
    return float(flux_weights @ np.linalg.solve(mobility, velocity))


def boundary_integral_plate_flux(gap: float, nodes: int = 32) -> float:
    """``q / (U H)`` of the plate held ``gap`` above the wall (both its ends free edges), by the
    boundary-integral method (:class:`magcilia.fluid.green.ChannelGreen`), converged
    spectrally in the number of Chebyshev ``nodes``."""
    if not 0.0 < gap < 0.5:
        raise ValueError(f"gap must lie in (0, 0.5) for the boundary-integral plate, got {gap!r}")
    t = chebyshev_nodes(nodes)
    half = 0.5 * (0.5 - gap)
    x = np.column_stack([np.full(nodes, 0.5), gap + half * (t + 1.0)])
    x_t = np.column_stack([np.zeros(nodes), np.full(nodes, half)])
    return ChannelGreen(1.0, 1.0, 1.0).arc_flux(x, x_t, np.column_stack([np.ones(nodes), np.zeros(nodes)]))


def plate_levels(levels, method: str = "collocation") -> tuple[np.ndarray, Extrapolation]:
    """The fluxes at the meshes ``levels`` (n) and their extrapolation in ``h = 1 / n``."""
    n = np.asarray(levels, dtype=float)
    q = np.array([plate_flux(int(k), method) for k in levels])
    return q, extrapolate(1.0 / n, q)


def reference() -> dict:
    """The stored reference (:data:`REFERENCE_FILE`): per method its levels, fluxes and fit."""
    return json.loads(REFERENCE_FILE.read_text())


def write_reference(path: Path = REFERENCE_FILE) -> dict:
    """Compute the levels :data:`REFERENCE_LEVELS` of both methods and store them at ``path``,
    with the collocation of the plate held :data:`CLEAR_GAP` above the wall and its
    boundary-integral value (``clear``)."""
    out = {}
    for method in OFFSETS:
        q, fit = plate_levels(REFERENCE_LEVELS, method)
        out[method] = {"levels": list(REFERENCE_LEVELS), "flux": q.tolist(), "limit": fit.value, "band": fit.band,
                       "order": fit.order, "asymptotic": fit.asymptotic}
    clear = [n for n in REFERENCE_LEVELS if (n * CLEAR_GAP) % 1 == 0]  # the foot on a vertex row, as at n = 16
    out["clear"] = {"gap": CLEAR_GAP, "levels": clear, "flux": [plate_flux(n, "collocation", CLEAR_GAP) for n in clear],
                    "boundary_integral": boundary_integral_plate_flux(CLEAR_GAP, 32)}
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    stored = write_reference()
    for method in OFFSETS:
        r = stored[method]
        print(f"{method}: q/(UH) -> {r['limit']:.6f} ± {r['band']:.1e}, order {r['order']:.2f}, "
              f"asymptotic {r['asymptotic']}; n = {r['levels'][-1]}: {r['flux'][-1]:.6f}")
    clear = stored["clear"]
    print(f"held {clear['gap']:g} H above the wall: boundary integral {clear['boundary_integral']:.6f}, "
          f"collocation n = {clear['levels'][-1]}: {clear['flux'][-1]:.6f}")
