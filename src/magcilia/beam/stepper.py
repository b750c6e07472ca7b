"""Standalone use of the beams: time stepping in vacuum (or a linear drag) and statics.

Both run the same code path as the coupled solver: the step relation of
:mod:`.newmark` and the wall contact of :mod:`.contact`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._validate import non_negative, positive_int
from .contact import ContactError, solve_with_lower_bounds
from .model import CiliaBeams
from .newmark import BeamState, Newmark, advance, nodal_drag_matrix, step_relation

# load(t, q) -> nodal loads on all DOFs (n_cilia, n_dofs)
Load = Callable[[float, NDArray], NDArray]


def wall_dofs(beams: CiliaBeams) -> NDArray:
    """Free-vector indices of the y-DOFs of the free nodes (1 .. n_nodes - 1)."""
    return 3 * np.arange(beams.n_nodes - 1) + 1


@dataclass
class BeamStepper:
    """Newmark stepping of beams under ``load``, optional linear ``drag`` [N s/m^2] and wall
    contact at ``gap`` [m] above ``y = 0`` (``None``: no wall).

    ``newton_iterations = 1`` is the reference's linearised step; more iterate the step
    to equilibrium (stopping early when the velocity update is below ``tolerance``
    relative).
    """

    beams: CiliaBeams
    scheme: Newmark
    load: Load
    drag: float = 0.0
    gap: float | None = None
    newton_iterations: int = 1
    tolerance: float = 1e-10

    def __post_init__(self) -> None:
        non_negative("drag", self.drag)
        positive_int("newton_iterations", self.newton_iterations)
        if self.gap is not None:
            non_negative("gap", self.gap)
        self._drag = nodal_drag_matrix(self.beams, self.drag)
        self.contact_forces = np.zeros((self.beams.n_cilia, self.beams.n_nodes - 1))

    def step(self, state: BeamState) -> BeamState:
        b, sc = self.beams, self.scheme
        t_new = state.t + sc.dt
        v_star = sc.zero_increment_velocity(state.v, state.a)
        for _ in range(self.newton_iterations):
            q_guess = advance(b, sc, state, v_star).q
            external = b.free(self.load(t_new, q_guess))
            rel = step_relation(b, sc, state, external, self._drag, v_star)
            v_new = self._solve(rel, state, v_star)
            change = np.max(np.abs(v_new - v_star))
            v_star = v_new
            if change <= self.tolerance * max(np.max(np.abs(v_new)), 1e-300):
                break
        return advance(b, sc, state, v_new)

    def _solve(self, rel, state: BeamState, v_star: NDArray) -> NDArray:
        if self.gap is None:
            return rel.velocities()
        b, sc = self.beams, self.scheme
        dofs = wall_dofs(b)
        y_star = advance(b, sc, state, v_star).q[:, 1:, 1]
        out = np.empty_like(v_star)
        for c in range(b.n_cilia):
            bounds = (self.gap - y_star[c]) / sc.gain  # on w = v - v_star
            w, mu = solve_with_lower_bounds(rel.S[c], rel.r[c], dofs, bounds)
            out[c] = rel.v_star[c] + w
            self.contact_forces[c] = mu
        return out

    def run(self, state: BeamState, n_steps: int, every: int = 1) -> tuple[BeamState, list[BeamState]]:
        """Advance ``n_steps``; returns the final state and the states every ``every`` steps."""
        history = [state]
        for k in range(1, n_steps + 1):
            state = self.step(state)
            if k % every == 0:
                history.append(state)
        return state, history


class StaticPath(NamedTuple):
    """An equilibrium found by load continuation: the configuration ``q``, the wall's
    ``contact_forces`` [N/m], and ``snapped_at``, the load factor where the path from the
    unloaded shape was lost and the shape jumped to another branch (None: reached
    continuously)."""

    q: NDArray
    contact_forces: NDArray
    snapped_at: float | None


def static_equilibrium(
    beams: CiliaBeams,
    load: Callable[[NDArray], NDArray],
    q0: NDArray | None = None,
    load_steps: int = 10,
    gap: float | None = None,
    tolerance: float = 1e-9,
    max_iterations: int = 30,
    max_bisections: int = 12,
    max_rotation: float = 0.2,
) -> tuple[NDArray, NDArray]:
    """Equilibrium ``f_int(q) = load(q)`` by Newton's method with adaptive load stepping,
    on the path from the unloaded shape (:func:`static_path`); raises
    :class:`ContactError` where that path is lost. Returns ``(q, contact_forces)``."""
    path = static_path(beams, load, q0, load_steps, gap, tolerance, max_iterations, max_bisections, max_rotation)
    return path.q, path.contact_forces


def static_path(
    beams: CiliaBeams,
    load: Callable[[NDArray], NDArray],
    q0: NDArray | None = None,
    load_steps: int = 10,
    gap: float | None = None,
    tolerance: float = 1e-9,
    max_iterations: int = 30,
    max_bisections: int = 12,
    max_rotation: float = 0.2,
    snap: bool = False,
) -> StaticPath:
    """Equilibrium ``f_int(q) = load(q)`` by Newton's method with adaptive load stepping.

    ``load(q)`` gives the nodal loads (n_cilia, n_dofs) and may depend on the shape (a
    magnetic couple does); its Jacobian is taken by finite differences, so the iteration
    converges quadratically for follower loads too. The load factor rises from 0 in
    increments of at most ``1 / load_steps``, following the equilibrium path continuously
    from the unloaded shape: an increment whose Newton iteration does not converge, or
    that turns a node by more than ``max_rotation`` [rad] (a jump to another branch, e.g.
    the mirror shape of a cilium that the field folds back), is halved, at most
    ``max_bisections`` times in a row. Converged when the increment
    is below ``tolerance`` (relative to the element length for translations). With
    ``gap``, nodes stay at or above it; the contact multipliers [N/m] are returned
    (zeros otherwise).

    Where the path is lost (a limit point: the shape snaps), :class:`ContactError` names
    the load factor; with ``snap`` the continuation goes on from the last shape on the
    path, jumps allowed, and the result says where it snapped (``snapped_at``).
    """
    q = beams.q_rest.copy() if q0 is None else q0.copy()
    mu = np.zeros((beams.n_cilia, beams.n_nodes - 1))
    lam, step, depth, snapped_at, lost = 0.0, 1.0 / load_steps, 0, None, None
    limit = max_rotation
    while lam < 1.0 - 1e-12:
        target = min(1.0, lam + step)
        result = _newton(beams, load, q, mu, target, gap, tolerance, max_iterations)
        turned = np.inf if result is None else float(np.max(np.abs(result[0][..., 2] - q[..., 2])))
        if result is None or turned > limit:  # not converged, or a jump off the followed branch
            depth += 1
            if depth > max_bisections:
                why = "did not converge" if result is None else f"turns a node by {turned:.3f} rad in an increment"
                lost = f"static equilibrium {why} at load factor {target:.4f}: no continuous path from the " \
                       "unloaded shape was found"
                if snap and snapped_at is None:  # the path is lost here: look for a jump beyond it
                    snapped_at, limit, step, depth = lam, np.inf, 1.0 / load_steps, 0
                    continue
                raise ContactError(lost)
            step *= 0.5
            continue
        if snapped_at is not None and lam == snapped_at and turned <= max_rotation:
            # no jump: the shape stays on its branch through a singular point (a bifurcation
            # of a symmetric shape, not a snap), where the physical path is not defined
            raise ContactError(lost + " (the shape reaches a bifurcation, not a snap)")
        q, mu = result
        lam, depth = target, 0
    return StaticPath(q, mu, snapped_at)


def _newton(beams, load, q, mu, lam, gap, tolerance, max_iterations):
    """Newton iterations at load factor ``lam`` from the shape ``q`` and contact forces ``mu``
    of the last converged increment; ``None`` if they do not converge.

    With a wall, a semismooth Newton method on the complementarity conditions (the
    primal-dual active set of Hintermueller, Ito and Kunisch 2002): each iteration holds
    the nodes of ``A = {i : mu_i + c (gap - y_i) > 0}`` at the gap and frees the others,
    solving the bordered system ``[K -E_A^T; E_A 0] [dq; mu_A] = [r; gap - y_A]``. ``K``
    need not be symmetric or definite (the magnetic couple is a follower load that can
    soften it), and converged iterates satisfy ``mu >= 0``, ``y >= gap`` and
    ``mu (y - gap) = 0``.
    """
    from .newmark import configuration_update

    dofs = wall_dofs(beams)
    scale = np.array([beams.l0, beams.l0, 1.0] * (beams.n_nodes - 1))
    mu = mu.copy()
    active = mu > 0.0
    frozen, previous = False, np.inf
    for _ in range(max_iterations):
        residual = beams.free(lam * load(q) - beams.internal_force(q))
        K = beams.free_matrix(beams.tangent_stiffness(q)) - lam * _load_jacobian(beams, load, q)
        dq = np.empty_like(residual)
        for c in range(beams.n_cilia):
            if gap is None:
                dq[c] = np.linalg.solve(K[c], residual[c])
                continue
            if not frozen:
                weight = float(np.median(np.abs(np.diagonal(K[c])[dofs])))
                active[c] = mu[c] + weight * (gap - q[c, 1:, 1]) > 0.0
            dq[c], mu[c] = _solve_holding_nodes(K[c], residual[c], dofs[active[c]], gap - q[c, 1:, 1][active[c]])
        if not np.all(np.isfinite(dq)) or np.max(np.abs(dq[:, 2::3])) > 2.0:
            return None  # diverging: let the caller take a smaller load increment
        q = configuration_update(beams, q, dq)
        change = np.max(np.abs(dq) / scale)
        # converged: the update is below tolerance, or it has reached the round-off floor of
        # the nearly flat, wall-supported beam, where it no longer shrinks
        if change < tolerance or (change < _ROUND_OFF and change > 0.5 * previous):
            if gap is None or _complementary(q, mu, gap, beams.l0):
                return q, mu
            frozen = False
        elif gap is not None and change < _FREEZE:
            # a node at the edge of the contact zone (mu and y - gap both near zero) can flip
            # in and out of the set at each iteration and stall the iteration; near the
            # solution the set is held, Newton's method converges on it, and the result is
            # accepted only if it satisfies the complementarity conditions
            frozen = True
        previous = change
    return None


_FREEZE = 1e-5  # update size (relative) below which the contact set is held fixed
_ROUND_OFF = 1e-7  # update size (relative) below which a stalled iteration has converged


def _complementary(q: NDArray, mu: NDArray, gap: float, l0: float, rtol: float = 1e-6) -> bool:
    """``mu >= 0`` and ``y >= gap`` to within ``rtol`` of the largest contact force and of the
    element length ``l0`` [m]."""
    return bool(np.min(mu) >= -rtol * max(float(np.max(mu)), 1e-300)
                and np.min(q[:, 1:, 1]) >= gap - rtol * l0)


def _solve_holding_nodes(K: NDArray, r: NDArray, held: NDArray, lift: NDArray) -> tuple[NDArray, NDArray]:
    """``dq`` and the multipliers of ``K dq - E^T mu = r`` with ``dq[held] = lift``.

    ``held`` indices into ``dq`` of the constrained y-DOFs; returns ``(dq, mu)`` with ``mu``
    (one per free node) nonzero on the held nodes only: the wall's reaction [N/m]."""
    n, m = K.shape[0], held.size
    mu = np.zeros(K.shape[0] // 3)
    if m == 0:
        return np.linalg.solve(K, r), mu
    A = np.zeros((n + m, n + m))
    A[:n, :n] = K
    A[held, n + np.arange(m)] = -1.0
    A[n + np.arange(m), held] = 1.0
    x = np.linalg.solve(A, np.concatenate([r, lift]))
    mu[held // 3] = x[n:]
    return x[:n], mu


def _load_jacobian(beams: CiliaBeams, load, q: NDArray, eps: float = 1e-7) -> NDArray:
    """``d load / d q`` on the free DOFs by central differences (n_cilia, n_free, n_free).

    Columns of the nodal rotations are skipped when the load does not change with them
    (a magnetic couple depends on the node positions only), which is probed once.
    """
    nf = beams.n_free
    J = np.zeros((beams.n_cilia, nf, nf))
    scale = np.array([beams.l0, beams.l0, 1.0] * (beams.n_nodes - 1))
    base = beams.free(load(q))
    probe = q.copy()
    probe[:, 1:, 2] += 1e-3
    columns = range(nf) if not np.allclose(beams.free(load(probe)), base, rtol=0, atol=0) else [
        k for k in range(nf) if k % 3 != 2
    ]
    for k in columns:
        h = eps * scale[k]
        qp, qm = q.copy(), q.copy()
        node, comp = divmod(k, 3)
        qp[:, node + 1, comp] += h
        qm[:, node + 1, comp] -= h
        J[:, :, k] = beams.free(load(qp) - load(qm)) / (2 * h)
    return J
