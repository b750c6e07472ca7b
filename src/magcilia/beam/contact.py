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
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.optimize import nnls

from ..accel import kernel


class ContactError(RuntimeError):
    """Raised when the contact active set does not settle, or cilia come too close."""


class ResponseColumns:
    """Columns of a response matrix ``W``, computed on demand and kept.

    ``columns(idx)`` returns ``W[:, idx]`` (m x len(idx)). The active set only ever needs
    the columns of the nodes in contact, a handful of the m constrained nodes, so a
    coupled step forms those columns alone (one small solve each), not the whole ``W``.
    ``symmetric``: ``W`` is symmetric in exact arithmetic; its square blocks are
    symmetrised before they are solved with.

    What :func:`active_set_multipliers` asks of a response (any object with these three
    methods will do): :meth:`block` ``W[a][:, a]``, :meth:`response` ``W[:, a] mu_a`` and
    :meth:`full` ``W``.
    """

    def __init__(self, m: int, columns, symmetric: bool = False) -> None:
        self.m, self._columns, self.symmetric = m, columns, symmetric
        self._W = np.zeros((m, m))
        self._have = np.zeros(m, dtype=bool)

    @classmethod
    def dense(cls, W: NDArray) -> ResponseColumns:
        return cls(W.shape[0], lambda idx: W[:, idx])

    def __call__(self, idx: NDArray) -> NDArray:
        missing = idx[~self._have[idx]]
        if missing.size:
            self._W[:, missing] = self._columns(missing)
            self._have[missing] = True
        return self._W[:, idx]

    def full(self) -> NDArray:
        return self(np.arange(self.m))

    def block(self, a: NDArray) -> NDArray:
        """``W[a][:, a]``, symmetrised when ``W`` is symmetric."""
        Waa = self(a)[a]
        return 0.5 * (Waa + Waa.T) if self.symmetric else Waa

    def response(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """``W[:, a] mu_a``: the change of all constrained quantities (m,)."""
        return self(a) @ mu_a


def active_set_multipliers(
    z0: NDArray, W, bounds: NDArray, max_iterations: int | None = None, start: NDArray | None = None
) -> NDArray:
    """Multipliers ``mu >= 0`` with ``z = z0 + W mu >= bounds`` and ``mu (z - bounds) = 0``.

    Primal-dual active set for the linear complementarity problem of unilateral
    constraints whose constrained quantities depend affinely on the multipliers
    (``W`` the m x m response matrix, symmetric positive definite in the uses here, given
    as an array or as a response object such as :class:`ResponseColumns`). The iteration
    grows the set from the violated constraints (``z0 < bounds``), or first from ``start``
    (a mask of m, e.g. the previous time step's contact set: the solution is unique for SPD
    ``W``, so a start only changes how many iterations it takes). If it cycles, a
    non-negative least-squares solve settles it. (In the coupled step ``W`` is nearly
    singular where nodes in contact share fluid elements; a cycling warm start is
    abandoned for the cold one.)
    """
    cols = W if hasattr(W, "block") else ResponseColumns.dense(np.asarray(W))
    limit = max_iterations or 2 * z0.size + 2
    if start is not None:
        mu = _active_set(z0, cols, bounds, np.asarray(start, dtype=bool), limit)
        if mu is not None:
            return mu
    mu = _active_set(z0, cols, bounds, z0 < bounds, limit)
    if mu is not None:
        return mu
    return _nonnegative_least_squares(z0, cols.full(), bounds)


def _active_set(z0: NDArray, cols, bounds: NDArray, active: NDArray, max_iterations: int) -> NDArray | None:
    """The active-set iteration from ``active``; ``None`` when it cycles or runs out."""
    m = z0.size
    tol = 1e-12 * max(np.max(np.abs(bounds)), np.max(np.abs(z0)), 1e-300)
    seen = set()
    for _ in range(max_iterations):
        key = np.packbits(active).tobytes()
        if key in seen:  # the iteration cycles
            return None
        seen.add(key)
        a = np.flatnonzero(active)
        mu = np.zeros(m)
        z = z0
        if a.size:
            mu[a] = np.linalg.solve(cols.block(a), bounds[a] - z0[a])
            z = z0 + cols.response(a, mu[a])
        new_active = (active & (mu > 0.0)) | (~active & (z < bounds - tol))
        if np.array_equal(new_active, active):
            return mu
        active = new_active
    return None


def _nonnegative_least_squares(z0: NDArray, W: NDArray, bounds: NDArray) -> NDArray:
    """Fallback when the active set cycles: for symmetric positive (semi-)definite ``W`` the
    complementarity problem is the optimality condition of ``min_{mu >= 0} 1/2 mu^T W mu -
    (bounds - z0)^T mu``, i.e. a non-negative least-squares problem in the Cholesky factor
    of ``W`` (Lawson-Hanson, finite)."""
    Ws = 0.5 * (W + W.T)
    shift = 1e-13 * max(float(np.max(np.abs(np.diag(Ws)))), 1e-300)
    try:
        R = sla.cholesky(Ws + shift * np.eye(Ws.shape[0]))
    except np.linalg.LinAlgError as err:
        raise ContactError("the wall-contact problem is not positive definite") from err
    d = sla.solve_triangular(R, bounds - z0, trans="T")
    mu, _ = nnls(R, d, maxiter=50 * W.shape[0])
    z = z0 + W @ mu
    if np.any(z < bounds - 1e-9 * max(np.max(np.abs(bounds)), np.max(np.abs(z0)), 1e-300)):
        raise ContactError("the wall-contact active set did not settle")
    return mu


def solve_with_lower_bounds(
    S: NDArray, rhs: NDArray, dofs: NDArray, bounds: NDArray, max_iterations: int | None = None
) -> tuple[NDArray, NDArray]:
    """Solve ``S w = rhs + E^T mu`` subject to ``w[dofs] >= bounds``, ``mu >= 0``, complementarity.

    ``S`` (n, n) nonsingular, ``rhs`` (n,), ``dofs`` (m,) indices of constrained entries.
    Returns ``(w, mu)`` with ``mu`` (m,) the multipliers (zero where inactive).
    """
    w0 = np.linalg.solve(S, rhs)
    if dofs.size == 0 or np.all(w0[dofs] >= bounds):
        return w0, np.zeros(dofs.size)
    Sinv_E = np.linalg.solve(S, np.eye(S.shape[0])[:, dofs])  # (n, m)
    mu = active_set_multipliers(w0[dofs], Sinv_E[dofs], bounds, max_iterations)
    return w0 + Sinv_E @ mu, mu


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
    ``min_distance`` [m]: crossed beams are never simulated silently. Only the pairs (and
    images) whose bounding boxes come closer than ``min_distance`` have their node
    distances computed: any closer approach lies among them. One compiled pass
    (:func:`_closest_within_boxes`), in the part of the step that no second thread
    shortens."""
    d, i, j = _closest_within_boxes(np.ascontiguousarray(nodes, dtype=float), float(width), float(min_distance))
    if d < min_distance:
        raise ContactError(
            f"cilia {i} and {j} came within {d:.3e} m (< min_distance {min_distance:.3e} m) at t = {time:.6e} s"
        )


@kernel
def _closest_within_boxes(nodes, width, min_distance):
    """``(distance, i, j)``: the closest node approach over the cilium pairs ``i, j`` (and each
    cilium's images one cell away, ``j = i``) whose bounding boxes come closer than
    ``min_distance``; ``(inf, -1, -1)`` if none do. ``nodes`` (n_cilia, n_nodes, 2) [m]; cilium
    ``j`` is shifted by ``-width, 0, width`` in x. The distance between the boxes is a lower
    bound of the node distances, so no approach closer than ``min_distance`` is missed."""
    n, nn, _ = nodes.shape
    lo_x, lo_y = np.empty(n), np.empty(n)
    hi_x, hi_y = np.empty(n), np.empty(n)
    for c in range(n):
        lo_x[c], hi_x[c] = nodes[c, :, 0].min(), nodes[c, :, 0].max()
        lo_y[c], hi_y[c] = nodes[c, :, 1].min(), nodes[c, :, 1].max()
    best, bi, bj = np.inf, -1, -1
    for i in range(n):
        for j in range(n):
            gy = max(max(lo_y[j] - hi_y[i], lo_y[i] - hi_y[j]), 0.0)
            for image in range(3):
                if i == j and image == 1:
                    continue  # a cilium with itself
                shift = (image - 1) * width
                gx = max(max(lo_x[j] + shift - hi_x[i], lo_x[i] - hi_x[j] - shift), 0.0)
                if np.hypot(gx, gy) >= min_distance:
                    continue
                closest = np.inf
                for a in range(nn):
                    for b in range(nn):
                        closest = min(closest, np.hypot(nodes[i, a, 0] - nodes[j, b, 0] - shift,
                                                        nodes[i, a, 1] - nodes[j, b, 1]))
                if closest < best:
                    best, bi, bj = closest, i, j
    return best, bi, bj
