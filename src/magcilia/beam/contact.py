"""Frictionless unilateral wall contact and the cilium-cilium proximity check.

Wall contact: no beam node may end a step below the gap ``delta`` above the wall,
``y_i^{n+1} = y_i^n + dq_i(v) >= delta``. Since ``dq`` is affine in the end-of-step
velocities (:mod:`.newmark`), this is a linear inequality on ``v``. It is enforced inside
the step with Lagrange multipliers ``mu_i >= 0`` (normal contact forces on the beam,
[N/m]) by a primal-dual active set: solve with the active nodes held at the gap, free
nodes whose multiplier would pull (``mu < 0``), add nodes that would penetrate, repeat
until both sets are consistent (complementarity ``mu_i (y_i - delta) = 0``). The same
routine serves the coupled solve, with the coupled system's matrix.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class ContactError(RuntimeError):
    """Raised when the contact active set does not settle, or cilia come too close."""


def solve_with_lower_bounds(
    S: NDArray, rhs: NDArray, dofs: NDArray, bounds: NDArray, max_iterations: int | None = None
) -> tuple[NDArray, NDArray]:
    """Solve ``S w = rhs + E^T mu`` subject to ``w[dofs] >= bounds``, ``mu >= 0``, complementarity.

    ``S`` (n, n) nonsingular, ``rhs`` (n,), ``dofs`` (m,) indices of constrained entries.
    Returns ``(w, mu)`` with ``mu`` (m,) the multipliers (zero where inactive).
    """
    w = np.linalg.solve(S, rhs)
    mu = np.zeros(dofs.size)
    if dofs.size == 0:
        return w, mu
    active = w[dofs] < bounds
    if not np.any(active):
        return w, mu
    Sinv_E = np.linalg.solve(S, np.eye(S.shape[0])[:, dofs])  # (n, m)
    w0 = w
    for _ in range(max_iterations or 2 * dofs.size + 2):
        a = np.flatnonzero(active)
        mu = np.zeros(dofs.size)
        if a.size:
            schur = Sinv_E[dofs[a]][:, a]
            mu[a] = np.linalg.solve(schur, bounds[a] - w0[dofs[a]])
        w = w0 + Sinv_E @ mu
        new_active = (active & (mu > 0.0)) | (~active & (w[dofs] < bounds - 1e-14 * np.abs(bounds).max()))
        if np.array_equal(new_active, active):
            return w, mu
        active = new_active
    raise ContactError("the wall-contact active set did not settle")


def closest_approach(nodes: NDArray, width: float) -> tuple[float, int, int]:
    """Smallest distance between nodes of different cilia, periodic images in x included.

    ``nodes`` (n_cilia, n_nodes, 2) [m]; ``width`` the periodic cell width [m]. A cilium
    is also compared with its own images one cell to either side (its neighbours when
    the cell holds one cilium). Returns ``(distance, cilium_i, cilium_j)``.
    """
    n = nodes.shape[0]
    pts = nodes.reshape(-1, 2)
    owner = np.repeat(np.arange(n), nodes.shape[1])
    best = (np.inf, 0, 0)
    for shift in (-width, 0.0, width):
        d = np.hypot(pts[:, None, 0] - pts[None, :, 0] - shift, pts[:, None, 1] - pts[None, :, 1])
        if shift == 0.0:
            d[owner[:, None] == owner[None, :]] = np.inf
        k = int(np.argmin(d))
        if d.flat[k] < best[0]:
            i, j = divmod(k, d.shape[1])
            best = (float(d.flat[k]), int(owner[i]), int(owner[j]))
    return best


def check_separation(nodes: NDArray, width: float, min_distance: float, time: float) -> None:
    """Raise :class:`ContactError` naming the cilia and the time when two come closer than
    ``min_distance`` [m]: crossed beams are never simulated silently."""
    d, i, j = closest_approach(nodes, width)
    if d < min_distance:
        raise ContactError(
            f"cilia {i} and {j} came within {d:.3e} m (< min_distance {min_distance:.3e} m) at t = {time:.6e} s"
        )
