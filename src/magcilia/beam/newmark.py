"""Newmark time stepping of the beams, written in the end-of-step velocities.

With parameters ``gamma``, ``beta`` and step ``dt`` (reference: gamma = 1, beta = 1/2):

    a_{n+1} = (v_{n+1} - v_n) / (gamma dt) - (1 - gamma) / gamma  a_n
    dq      = dt v_n + dt^2 [ (1/2 - beta) a_n + beta a_{n+1} ]          (= dt (v_n + v_{n+1}) / 2
                                                                           for the reference values)

so ``dq`` is affine in ``v_{n+1}`` with slope ``g = beta dt / gamma``. Linearising the
equation of motion ``M a + f_int(q) + D v = f_ext + f`` about a trial velocity ``v*``
(configuration ``q* = q_n + dq(v*)``) gives the *step relation*

    S (v_{n+1} - v*) = r + f,     S = M / (gamma dt) + g K_t(q*) + D,
                                  r = f_ext - M a(v*) - f_int(q*) - D v*,

affine between end-of-step velocities and the nodal forces ``f`` applied to the beam
(from the fluid, the contact). The coupled solver eliminates the beam with it exactly.
The first trial is the velocity with zero increment (``q* = q_n``); further trials are
Newton iterations. ``M`` is the consistent mass in the configuration at the start of the
step. Only free DOFs (all but the clamped node) appear in ``S``, ``r``, ``v``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .._validate import non_negative, positive
from ..accel import kernel
from .model import CiliaBeams


@dataclass(frozen=True)
class Newmark:
    """Newmark parameters: step ``dt`` [s], ``gamma`` >= 1/2, ``beta`` > 0."""

    dt: float
    gamma: float = 1.0
    beta: float = 0.5

    def __post_init__(self) -> None:
        positive("dt", self.dt)
        if not self.gamma >= 0.5:
            raise ValueError(f"gamma must be >= 0.5 (otherwise the scheme is unstable), got {self.gamma!r}")
        positive("beta", self.beta)

    @property
    def gain(self) -> float:
        """``d(dq)/d(v_{n+1}) = beta dt / gamma`` [s]."""
        return self.beta * self.dt / self.gamma

    def acceleration(self, v_new: NDArray, v: NDArray, a: NDArray) -> NDArray:
        """``a_{n+1} = (v_{n+1} - v_n) / (gamma dt) - (1 - gamma) / gamma a_n``."""
        return (v_new - v) / (self.gamma * self.dt) - (1.0 - self.gamma) / self.gamma * a

    def increment(self, v_new: NDArray, v: NDArray, a: NDArray) -> NDArray:
        """``dq = dt v_n + dt^2 ((1/2 - beta) a_n + beta a_{n+1})`` on the free DOFs."""
        dt = self.dt
        return dt * v + dt**2 * ((0.5 - self.beta) * a + self.beta * self.acceleration(v_new, v, a))

    def zero_increment_velocity(self, v: NDArray, a: NDArray) -> NDArray:
        """The ``v_{n+1}`` for which ``dq = 0`` (linearisation about the start of the step)."""
        dt, g, b = self.dt, self.gamma, self.beta
        return v + dt * (1.0 - g) * a - (g / (b * dt)) * (dt * v + dt**2 * (0.5 - b) * a)

    def end_of_step(self, q: NDArray, v: NDArray, a: NDArray, v_new: NDArray) -> tuple[NDArray, NDArray]:
        """The configuration ``q + dq(v_new)`` (the clamped node left in place, as
        :func:`configuration_update`) and the acceleration ``a(v_new)`` at the end of a step
        from ``q`` (n_cilia, n_nodes, 3), ``v``, ``a`` (n_cilia, n_free)."""
        acceleration = self.acceleration(v_new, v, a)
        dt = self.dt
        dq = dt * v + dt**2 * ((0.5 - self.beta) * a + self.beta * acceleration)
        q_new = q.copy()
        q_new[:, 1:, :] += dq.reshape(q.shape[0], -1, 3)
        return q_new, acceleration

    @property
    def mass_factor(self) -> float:
        """``d(a_{n+1})/d(v_{n+1}) = 1 / (gamma dt)`` [1/s]."""
        return 1.0 / (self.gamma * self.dt)

    def for_step(self, state: BeamState, dt: float | None = None) -> Newmark:
        """The scheme of one step of ``dt`` [s] (default: this one's) from ``state``."""
        return self if dt is None or dt == self.dt else Newmark(dt, self.gamma, self.beta)

    def trial(self, q: NDArray, v: NDArray, a: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The zero-increment trial of a step (:func:`step_relation`): ``v* =``
        :meth:`zero_increment_velocity`, and ``q* = q + dq(v*)``, ``a(v*)``."""
        v_star = self.zero_increment_velocity(v, a)
        q_star, acceleration = self.end_of_step(q, v, a, v_star)
        return v_star, q_star, acceleration

    def constraint_shape(self, state: BeamState, q_star: NDArray) -> NDArray:
        """The shape in which the step takes its mobility and loads: the start of the step
        (the reference's lagged geometry, first order)."""
        return state.q

    def previous_of(self, state: BeamState) -> None:
        """What the state after a step from ``state`` keeps of it: nothing (one step)."""
        return None


@dataclass
class BeamState:
    """Configuration ``q`` (n_cilia, n_nodes, 3), velocities ``v`` and accelerations ``a``
    (n_cilia, n_free) on the free DOFs, at time ``t`` [s]; ``previous``: the state one step
    before (its own ``previous`` dropped), which a two-step scheme
    (:class:`~magcilia.beam.BDF2`) steps from, or ``None`` (a start, or a one-step scheme)."""

    q: NDArray
    v: NDArray
    a: NDArray
    t: float = 0.0
    previous: BeamState | None = None

    @classmethod
    def at_rest(cls, beams: CiliaBeams, q: NDArray | None = None) -> BeamState:
        z = np.zeros((beams.n_cilia, beams.n_free))
        return cls(beams.q_rest.copy() if q is None else q.copy(), z, z.copy(), 0.0)


def nodal_drag_matrix(beams: CiliaBeams, coefficient: float) -> NDArray:
    """Linear drag ``c`` [N s / m^2] on translations, lumped with tributary lengths (n_free,)."""
    c = non_negative("drag", coefficient)
    trib = np.full(beams.n_nodes, beams.l0)
    trib[[0, -1]] = 0.5 * beams.l0
    d = np.zeros((beams.n_nodes, 3))
    d[:, :2] = c * trib[:, None]
    return d.reshape(-1)[3:]


BANDWIDTH = 5  # half-bandwidth of S on the free DOFs: the 6 DOFs of an element's two nodes


@dataclass(frozen=True)
class StepRelation:
    """``v_{n+1} = v_star + S^{-1} (r + f)`` on the free DOFs, per cilium.

    Shapes: ``v_star``, ``r`` (n_cilia, n_free); ``S`` (n_cilia, n_free, n_free);
    ``q_star`` (n_cilia, n_nodes, 3), the configuration of the trial velocity ``v_star``
    (``None`` where it was not formed).
    """

    v_star: NDArray
    S: NDArray
    r: NDArray
    q_star: NDArray | None = None

    def with_load(self, external: NDArray) -> StepRelation:
        """The same relation with the known load ``external`` (n_cilia, n_free) added to ``r``:
        ``S`` does not depend on the load, so it can be formed (and factorised) before the
        load is known."""
        loaded = StepRelation(self.v_star, self.S, self.r + external, self.q_star)
        if "_band_factor" in self.__dict__:  # the same S: its factor too
            loaded.__dict__["_band_factor"] = self._band_factor
        return loaded

    def velocities(self, forces: NDArray | None = None) -> NDArray:
        rhs = self.r if forces is None else self.r + forces
        return self.v_star + self.solve(rhs[..., None])[..., 0]

    @cached_property
    def _band_factor(self) -> NDArray | None:
        """The banded Cholesky factors of ``S`` (:func:`banded_cholesky_factor`), or ``None``
        where one is not positive definite; formed once for all the relation's solves."""
        L, definite = banded_cholesky_factor(self.S, min(BANDWIDTH, self.S.shape[1] - 1))
        return L if definite else None

    def solve(self, rhs: NDArray) -> NDArray:
        """``S^-1 rhs`` per cilium, ``rhs`` (n_cilia, n_free, k).

        An element couples two neighbouring nodes only, so ``S`` is banded with
        ``|i - j| <= 5`` (3 DOFs per node); it is symmetric positive definite for the time
        steps in use (the mass term ``M / (gamma dt)`` dominates), and solved by the banded
        Cholesky factorisation, O(n) instead of the O(n^3) dense LU. Where the factorisation
        fails (a step so large that the geometric stiffness makes ``S`` indefinite) the dense
        LU is used.
        """
        L = self._band_factor
        if L is None:
            return np.linalg.solve(self.S, rhs)
        return banded_factor_solve(L, np.asarray(rhs, dtype=float))

    def unit_response(self, dofs: NDArray) -> NDArray:
        """``S^-1 E`` (n_cilia, n_free, m) for the unit columns ``E[:, r] = e_{dofs[r]}``
        (``dofs`` increasing): the velocities' response to unit nodal forces. The same
        numbers as :meth:`solve` of ``E``, without its forward sweeps over the leading
        zeros of each column."""
        dofs = np.asarray(dofs, dtype=np.int64)
        L = self._band_factor
        if L is not None:
            out, increasing = banded_factor_unit_columns(L, dofs)
            if increasing:
                return out
        rhs = np.zeros(self.r.shape + (dofs.size,))
        rhs[:, dofs, np.arange(dofs.size)] = 1.0
        return self.solve(rhs)


def banded_cholesky_solve(S: NDArray, rhs: NDArray, bandwidth: int) -> tuple[NDArray, bool]:
    """``S_c^-1 rhs_c`` for each c of symmetric positive definite band matrices ``S`` (nc, n, n)
    (upper triangle read, half-bandwidth ``bandwidth``) and right-hand sides (nc, n, k), by
    the banded Cholesky factorisation ``S_c = L L^T`` (:func:`banded_cholesky_factor`,
    :func:`banded_factor_solve`): O(n b^2 + n b k) a matrix.

    Returns ``(x, True)``, or ``(rhs, False)`` where a matrix is not positive definite.
    """
    L, definite = banded_cholesky_factor(S, bandwidth)
    if not definite:
        return rhs.copy(), False
    return banded_factor_solve(L, rhs), True


@kernel
def banded_cholesky_factor(S: NDArray, bandwidth: int) -> tuple[NDArray, bool]:
    """Banded Cholesky factors ``L`` (nc, n, b + 1), ``L[c, i, d] = (L_c)_{i, i - d}``, of the
    symmetric band matrices ``S`` (nc, n, n) (upper triangle read, half-bandwidth ``b``),
    and whether all are positive definite (the factors are incomplete where not)."""
    nc, n, _ = S.shape
    b = bandwidth
    L = np.zeros((nc, n, b + 1))
    for c in range(nc):
        Lc = L[c]
        for i in range(n):
            for d in range(min(i, b), -1, -1):
                j = i - d
                acc = S[c, j, i]
                for m in range(max(0, i - b), j):
                    acc -= Lc[i, i - m] * Lc[j, j - m]
                if d > 0:
                    Lc[i, d] = acc / Lc[j, 0]
                elif acc > 0.0:
                    Lc[i, 0] = np.sqrt(acc)
                else:
                    return L, False
    return L, True


@kernel
def banded_factor_solve(L: NDArray, rhs: NDArray) -> NDArray:
    """``S_c^-1 rhs_c`` from the factors of :func:`banded_cholesky_factor`, ``rhs`` (nc, n, k).
    Compiled: the right-hand sides are swept together, row by row (LAPACK's banded
    ``pbtrs`` takes one pass per right-hand side; what this gains on the coupled step is
    measured by ``benchmarks/bench_kernels.py``)."""
    nc, n = L.shape[0], L.shape[1]
    k = rhs.shape[2]
    out = rhs.copy()
    for c in range(nc):
        Lc, x = L[c], out[c]
        for i in range(n):  # L y = rhs
            _forward_row(Lc, x, i, k)
        _back_substitute(Lc, x, k)
    return out


@kernel(inline=True)
def _forward_row(Lc: NDArray, x: NDArray, i: int, k: int) -> None:
    """Row ``i`` of ``x <- L^-1 x`` in place for one band factor ``Lc`` (n, b + 1), the first
    ``k`` columns (rows above ``i`` already solved)."""
    for d in range(1, min(i, Lc.shape[1] - 1) + 1):
        l = Lc[i, d]
        for r in range(k):
            x[i, r] -= l * x[i - d, r]
    inv = 1.0 / Lc[i, 0]
    for r in range(k):
        x[i, r] *= inv


@kernel
def _back_substitute(Lc: NDArray, x: NDArray, k: int) -> None:
    """``x <- L^-T x`` in place for one band factor ``Lc`` (n, b + 1), the first ``k`` columns."""
    n, b = Lc.shape[0], Lc.shape[1] - 1
    for i in range(n - 1, -1, -1):
        for d in range(1, min(n - 1 - i, b) + 1):
            l = Lc[i + d, d]
            for r in range(k):
                x[i, r] -= l * x[i + d, r]
        inv = 1.0 / Lc[i, 0]
        for r in range(k):
            x[i, r] *= inv


@kernel
def banded_factor_unit_columns(L: NDArray, dofs: NDArray) -> tuple[NDArray, bool]:
    """``S_c^-1 E`` (nc, n, m) from the factors of :func:`banded_cholesky_factor`, ``E[:, r] =
    e_{dofs[r]}``, and whether ``dofs`` is increasing within ``0 .. n - 1`` (nothing is
    solved where not). Column ``r`` of ``L^-1 E`` is zero above row ``dofs[r]``, so the
    forward sweep of row ``i`` takes only the columns with ``dofs[r] <= i`` (a leading run
    of them); the rest as :func:`banded_factor_solve`."""
    nc, n = L.shape[0], L.shape[1]
    m = dofs.size
    out = np.zeros((nc, n, m))
    if m > 0 and (dofs[0] < 0 or dofs[m - 1] >= n):
        return out, False
    for r in range(1, m):
        if dofs[r] <= dofs[r - 1]:
            return out, False
    for c in range(nc):
        Lc, x = L[c], out[c]
        for r in range(m):
            x[dofs[r], r] = 1.0
        active = 0
        for i in range(n):  # L y = E
            while active < m and dofs[active] <= i:
                active += 1
            _forward_row(Lc, x, i, active)
        _back_substitute(Lc, x, m)
    return out, True


def configuration_update(beams: CiliaBeams, q: NDArray, dq_free: NDArray) -> NDArray:
    """``q + dq`` with the clamped node left in place."""
    out = q.copy()
    out[:, 1:, :] += dq_free.reshape(q.shape[0], beams.n_nodes - 1, 3)
    return out


def step_relation(
    beams: CiliaBeams,
    scheme: Newmark,
    state: BeamState,
    external: NDArray,
    drag: NDArray | float = 0.0,
    v_star: NDArray | None = None,
) -> StepRelation:
    """The affine step relation of one Newmark step (module docstring).

    ``external`` (n_cilia, n_free) are the known loads at the end of the step (magnetic
    couple, ...); ``drag`` the diagonal of ``D`` (n_free,) or a scalar. ``S`` and ``r`` are
    formed in one compiled pass over the elements
    (:meth:`~magcilia.beam.model.CiliaBeams.step_system`).
    """
    if v_star is None:
        v_star, q_star, acceleration = scheme.trial(state.q, state.v, state.a)
    else:
        q_star, acceleration = scheme.end_of_step(state.q, state.v, state.a, v_star)
    S, f_int, Ma = beams.step_system(state.q, q_star, scheme.mass_factor, scheme.gain, acceleration)
    if isinstance(drag, (int, float)) and drag == 0.0:  # no drag (the coupled step): D adds nothing
        return StepRelation(v_star, S, external - Ma - f_int, q_star)
    D = np.broadcast_to(np.asarray(drag, dtype=float), (beams.n_free,))
    S[:, np.arange(beams.n_free), np.arange(beams.n_free)] += D
    r = external - Ma - f_int - D * v_star
    return StepRelation(v_star, S, r, q_star)


def advance(beams: CiliaBeams, scheme, state: BeamState, v_new: NDArray) -> BeamState:
    """The state at the end of the step of ``scheme`` (:class:`Newmark`, or one step of
    :class:`~magcilia.beam.BDF2`) for end-of-step velocities ``v_new``."""
    q, a = scheme.end_of_step(state.q, state.v, state.a, v_new)
    return BeamState(q, v_new, a, state.t + scheme.dt, scheme.previous_of(state))
