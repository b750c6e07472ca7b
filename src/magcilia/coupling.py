"""The coupled magneto-mechanical solid-fluid step: where beam, magnetics and fluid meet.

Per step (constraint geometry and magnetization taken at the start of the step):

1. field ``B(t_{n+1})`` at every cilium; magnetization in the current shape; couple;
2. beam step relation ``S (v - v*) = r + f`` (:mod:`magcilia.beam.newmark`);
3. fluid: point mobility ``M`` and flux weights ``w`` at the constrained nodes
   (all beam nodes but the clamped one), background velocity ``u_d`` of an imposed
   flow (a back pressure; the pulsating flux of the cantilever validation);
4. fictitious-domain coupling: node velocities equal the fluid velocity there,
   ``P v = M lam + u_d``, with ``lam`` the point forces of the beams on the fluid (the
   fluid pushes the beams with ``-lam``). Eliminating the beams through their step
   relation (``T = P S^-1 P^T``, ``v' = v* + S^-1 r``):

       (M + T) lam = P v' - u_d      (+ contact multipliers)

   one small dense SPD solve; the wall contact (``y >= gap``) adds lower bounds on the
   node y-velocities, solved by an active set (:func:`magcilia.beam.active_set_multipliers`);
5. Newmark update; flux ``q = w . lam + q_d``; power into the fluid ``lam . P v``.

:class:`FictitiousDomainModel` is this step for any beams in the channel;
:class:`CoupledModel` builds it for a magnetic-cilia :class:`~magcilia.config.Case`, and
:mod:`magcilia.validation.cantilever` for the flexible cantilever in pulsating flow.
"""

from __future__ import annotations

import platform
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from .beam import (
    BeamState,
    CiliaBeams,
    CiliumGeometry,
    ContactError,
    Newmark,
    active_set_multipliers,
    advance,
    check_separation,
    step_relation,
)
from ._lapack import DPOTRF_POINTERS, dpotrf_lower, dpotrf_lower_compiled
from ._validate import first_outside
from .analytical import point_force_flux
from .config import Case
from .fluid import PeriodicChannel
from .magnetics import MagneticMaterial, RotatingField, Strips, magnetic_couple
from .statics import magnetization_model


# The fraction of the mobility product's work (its last rows) that the main thread does in
# a two-thread step, beside the fluid thread's rows (FictitiousDomainModel.step): without
# it the fluid thread's part (product and Cholesky factor) is the longer one, by 2.4-2.7 ms
# for six cilia (docs/performance.md).
MAIN_THREAD_SHARE = 0.2
# Whether this machine's cores see each other's stores in program order (await_factor).
_STORES_IN_ORDER = platform.machine().lower() in ("x86_64", "amd64")
CONTACT_COMPLIANCE = 1e-10  # relative regularisation of the wall-contact response (see _coupled_solve)
# A node crossing a fluid element edge is an isolated kink of its path (left out of the
# adaptive step's estimate, kinked_nodes) when it moves less than this fraction of the
# element's smaller side over the estimate's four states: then it takes a dozen steps or
# more to cross an element.
KINK_ISOLATION = 0.25


class DivergenceError(RuntimeError):
    """The run left the physically valid state (NaN, a node outside the channel, contact failure)."""


@dataclass(frozen=True)
class StepOutput:
    """What one step produced: flux [m^2/s], power into the fluid [W/m], point forces on the
    fluid (k, 2) [N/m] at ``points`` (k, 2) [m] (the constraint geometry of the step),
    field work rate [W/m]."""

    flux: float
    power: float
    forces: NDArray
    points: NDArray
    field_power: float


def _block_diagonal(blocks: NDArray) -> NDArray:
    """Dense block-diagonal matrix of ``blocks`` (nb, k, k)."""
    nb, k, _ = blocks.shape
    out = np.zeros((nb * k, nb * k))
    return add_block_diagonal(out, blocks)


def _apply_blocks(blocks: NDArray, x: NDArray) -> NDArray:
    """``blocks[c] @ x_c`` for each cilium c: ``blocks`` (nc, m, k), ``x`` (nc k,); (nc, m).
    (``matmul``: a third of the time of the equivalent ``einsum``.)"""
    nc = blocks.shape[0]
    return np.matmul(blocks, x.reshape(nc, -1, 1))[..., 0]


def add_block_diagonal(A: NDArray, blocks: NDArray) -> NDArray:
    """``A += blockdiag(blocks)`` in place for a C-ordered ``A`` (nb k, nb k) and ``blocks``
    (nb, k, k); returns ``A``. The coupled step adds the beams' ``T`` to the mobility this
    way: without the dense ``T`` and the new ``M + T``, two (2k)^2 arrays a step."""
    nb, k, _ = blocks.shape
    idx = np.arange(nb)
    A.reshape(nb, k, nb, k)[idx, :, idx, :] += blocks
    return A


def cholesky_in_place(A: NDArray) -> NDArray:
    """Lower Cholesky factor ``L`` (``A = L L^T``) of the symmetric positive definite ``A``
    (C order, its upper triangle read), overwriting ``A``: ``L`` is returned as ``A.T``, in
    Fortran order, with only its lower triangle meaningful (as LAPACK, :func:`cholesky_solve`
    and ``scipy.linalg.cho_solve((L, True), ...)`` use it).

    The transposed view needs no copy, and OpenBLAS's lower factorisation is 1.6x faster
    than its upper one at the 480 rows of six cilia (docs/performance.md). LAPACK's
    ``dpotrf`` is called with the interpreter lock released (:mod:`magcilia._lapack`), so
    that it runs in the fluid thread beside the magnetics. Raises
    ``numpy.linalg.LinAlgError`` where ``A`` is not positive definite.
    """
    L = A.T
    info = dpotrf_lower(L)
    if info > 0:
        raise np.linalg.LinAlgError(f"leading minor {info} of the coupled matrix is not positive definite")
    return L


def factor_with_blocks(A: NDArray, blocks: NDArray, progress: NDArray | None = None) -> NDArray:
    """``cholesky_in_place(add_block_diagonal(A, blocks))``: the lower factor of ``A +
    blockdiag(blocks)`` (``A`` C-ordered, overwritten, its upper triangle read; ``blocks``
    (nb, k, k)), the same numbers. One compiled call that never takes the interpreter lock
    (:func:`~magcilia._lapack.dpotrf_lower_compiled`): in the fluid thread, numpy's block
    addition held the lock for 0.15 ms and waited for it while the main thread ran
    interpreter-bound code (docs/performance.md).

    ``progress``: an int64 array of two, zeros, that the compiled call fills in as it goes:
    ``progress[0] = 1`` as it starts, ``progress[1] = 1`` once the factor is complete (2 where
    the matrix is not positive definite); left as it was on the numpy route
    (:func:`await_factor`)."""
    nb, k, _ = blocks.shape
    compiled = DPOTRF_POINTERS is not None and A.flags.c_contiguous and A.dtype == np.float64
    if not (compiled and A.shape == (nb * k, nb * k)):
        return cholesky_in_place(add_block_diagonal(A, blocks))
    if progress is None:
        progress = np.zeros(2, dtype=np.int64)
    info = _add_blocks_and_factor(A, np.ascontiguousarray(blocks, dtype=np.float64), DPOTRF_POINTERS, progress)
    if info > 0:
        raise np.linalg.LinAlgError(f"leading minor {info} of the coupled matrix is not positive definite")
    return A.T


@numba.njit(nogil=True, cache=True)
def _add_blocks_and_factor(A, blocks, dpotrf, progress):
    """``A += blockdiag(blocks)`` on the upper triangle (all the factorisation reads), then
    LAPACK's lower Cholesky of ``A.T`` in place; ``info``, also in ``progress``
    (:func:`factor_with_blocks`)."""
    progress[0] = 1
    nb, k, _ = blocks.shape
    for c in range(nb):
        for i in range(k):
            row = A[c * k + i]
            for j in range(i, k):
                row[c * k + j] += blocks[c, i, j]
    info = dpotrf_lower_compiled(A, dpotrf)
    progress[1] = 1 if info == 0 else 2  # one store: what await_factor reads
    return info


def await_factor(task: Future, progress: NDArray, A: NDArray) -> NDArray:
    """The factor ``L`` of the fluid thread's ``task`` (:meth:`FictitiousDomainModel._rows_and_factor`),
    ``progress`` that of its :func:`factor_with_blocks` of ``A``, once the task is done with
    ``A`` and the mobility's buffer.

    While the task is inside the compiled factorisation (``progress = [1, 0]``), which needs
    no interpreter lock, this thread polls ``progress`` instead of sleeping on the task's
    future: a sleeping thread took 0.05-0.5 ms to wake on the 2-core machine
    (docs/performance.md). Only where stores become visible to other cores in program
    order (x86-64), so that the complete flag comes after the factor; elsewhere, before
    the factorisation has started, and on any failure, it waits for the future (and
    re-raises the task's exception)."""
    if _STORES_IN_ORDER:
        while progress[0] == 1 and progress[1] == 0 and not task.done():
            pass
        if progress[1] == 1:
            return A.T
    return task.result()


@numba.njit(cache=True, nogil=True)
def _couple_power(couple: NDArray, v: NDArray) -> float:
    """``sum_c,e m_ce (omega_e + omega_e+1) / 2`` [W/m per element length]: the rate of work of
    the element couples ``couple`` (n_cilia, ne) [N m / m] at the mean nodal rotation rate
    of each element, ``omega`` the free DOFs ``v[:, 2::3]`` (n_cilia, n_free) [rad/s] and 0
    at the clamped node; times the element length, the field's power into the cilia."""
    total = 0.0
    for c in range(couple.shape[0]):
        previous = 0.0  # the clamped node
        for e in range(couple.shape[1]):
            omega = v[c, 3 * e + 2]
            total += couple[c, e] * (0.5 * (previous + omega))
            previous = omega
    return total


@numba.njit(cache=True, nogil=True)
def _lower_bounds(q_star: NDArray, v_star: NDArray, gap: float, gain: float) -> NDArray:
    """``v*_y + (gap - y*) / gain`` (n_cilia * n,) for the constrained nodes of the trial
    configuration ``q_star`` (n_cilia, n + 1, 3) and velocities ``v_star`` (n_cilia, 3 n)
    (:meth:`FictitiousDomainModel._contact_bounds`), cilium by cilium, node by node."""
    nc, n = q_star.shape[0], q_star.shape[1] - 1
    out = np.empty(nc * n)
    for c in range(nc):
        for i in range(n):
            out[c * n + i] = v_star[c, 3 * i + 1] + (gap - q_star[c, i + 1, 1]) / gain
    return out


def triangular_solve(L: NDArray, b: NDArray, transpose: bool = False) -> NDArray:
    """``L^-1 b`` (or ``L^-T b``) for the lower-triangular ``L`` of :func:`cholesky_in_place`
    (Fortran order), ``b`` (m,) or (m, k): LAPACK's ``dtrtrs`` called directly, the same
    numbers as ``scipy.linalg.solve_triangular`` without its argument checks (0.54 of its
    time at 480 rows, docs/performance.md)."""
    x, info = lapack.dtrtrs(L, b, lower=1, trans=int(transpose))
    if info != 0:
        raise ValueError(f"dtrtrs: {'singular factor' if info > 0 else 'illegal argument'} ({info})")
    return x


def cholesky_solve(L: NDArray, b: NDArray) -> NDArray:
    """``x`` with ``L L^T x = b`` for the factor of :func:`cholesky_in_place`, by two triangular
    solves (:func:`triangular_solve`; ``scipy.linalg.cho_solve`` checks and copies its
    arguments), the same as those of the contact response (:class:`_WallResponse`).
    LAPACK's ``dpotrs`` took 2.7x the time, and its different round-off, amplified by the
    contact compliance, made steps from different contact starts drift apart by 1.7e-10 L
    in 40 steps, against 3e-12 L (docs/performance.md)."""
    return triangular_solve(L, triangular_solve(L, b), transpose=True)


def check_threads(threads: int) -> int:
    """``threads`` if it is 1 or 2 (the step has two parts that can overlap), else ValueError."""
    if threads not in (1, 2):
        raise ValueError(f"threads must be 1 or 2, got {threads!r}")
    return threads


def _fluid_thread(threads: int) -> ThreadPoolExecutor | None:
    """A one-thread pool for the fluid's part of the step (``threads = 2``), or ``None``.

    The mobility (the compiled product with the stored Green's function) and the Cholesky
    factor of ``M + T`` depend on the node positions only, so they can be formed while the
    main thread computes the magnetization and the beams' load response. The compiled
    kernels (``nogil``), numpy's products and the Cholesky (:mod:`magcilia._lapack`)
    release the interpreter lock, so the two overlap on two cores (one BLAS thread each).
    Meant for one run of several cilia (docs/performance.md); a sweep that runs one case
    per core leaves it at 1.
    """
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="magcilia-fluid") if threads == 2 else None


class _WallResponse:
    """The response ``W = E (T^-1 + M^-1)^-1 E^T`` of the wall nodes' y-velocities to their
    contact forces ``mu`` in the coupled step (:meth:`FictitiousDomainModel._coupled_solve`),
    in the form :func:`~magcilia.beam.active_set_multipliers` asks for.

    With ``M + T = L L^T`` (``L`` the lower Cholesky factor of the step, as from
    :func:`cholesky_in_place`) and ``Y = L^-1 T E^T``:
    ``W = E T E^T - Y^T Y`` (+ the contact compliance on the diagonal), formed from the
    well-scaled ``T``, not the near-singular ``M``, so it is symmetric positive definite
    to round-off. A contact force ``mu`` changes the net fluid forces by
    ``(A^-1 T - I) E^T mu`` and the y-velocities by ``E T (E^T - A^-1 T E^T) mu = W mu``.
    Only the columns of ``Y`` of the nodes the active set visits are formed (one
    triangular solve each); the response of all nodes to the active ones comes from one
    more triangular solve and a product with ``T``, not from all of ``W``.
    """

    def __init__(self, L: NDArray, T: NDArray, ydofs: NDArray, compliance: float) -> None:
        self.L, self.T, self.ydofs, self.compliance = L, T, ydofs, compliance
        self.m = ydofs.size
        self._Y = np.zeros((T.shape[0], self.m))
        self._gram = np.zeros((self.m, self.m))  # Y^T Y, for the columns formed so far
        self._have = np.zeros(self.m, dtype=bool)

    def _form(self, a: NDArray) -> None:
        """Form the columns of ``Y`` (and their Gram products) of the nodes ``a`` not yet formed."""
        missing = a[~self._have[a]]
        if missing.size == 0:
            return
        rhs = self.T[:, self.ydofs[missing]]
        Ynew = triangular_solve(self.L, rhs)
        self._Y[:, missing] = Ynew
        self._have[missing] = True
        have = np.flatnonzero(self._have)
        G = Ynew.T @ self._Y[:, have]
        self._gram[np.ix_(missing, have)] = G
        self._gram[np.ix_(have, missing)] = G.T

    def block(self, a: NDArray) -> NDArray:
        """``W[a][:, a]``."""
        self._form(a)
        ya = self.ydofs[a]
        W = self.T[np.ix_(ya, ya)] - self._gram[np.ix_(a, a)]
        W = 0.5 * (W + W.T)
        W[np.diag_indices_from(W)] += self.compliance
        return W

    def forces(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """Change of the net forces on the fluid, ``(A^-1 T - I) E^T mu``."""
        self._form(a)
        mu = np.zeros(self.m)
        mu[a] = mu_a
        d = triangular_solve(self.L, self._Y @ mu, transpose=True)
        d[self.ydofs] -= mu
        return d

    def response(self, a: NDArray, mu_a: NDArray) -> NDArray:
        """``W[:, a] mu_a``: the change of the y-velocities of all wall-constrained nodes."""
        dz = -(self.T @ self.forces(a, mu_a))[self.ydofs]
        dz[a] += self.compliance * mu_a
        return dz

    def full(self) -> NDArray:
        """All of ``W`` (the fallback of a cycling active set)."""
        every = np.arange(self.m)
        return self.block(every)


class FictitiousDomainModel:
    """Beams clamped in a periodic channel, coupled to the Stokes flow by point collocation:
    the generic coupled step (module docstring). Subclasses give the loads on the beams
    (:meth:`loads`) and any imposed background flow (:meth:`background`).

    ``reach``: the height [m] below which the mobility covers the beam nodes; ``gap``: the
    lowest allowed height of a beam node above the wall [m] (``-inf``: no wall contact);
    ``min_separation``: the closest allowed approach of two beams [m]; ``velocity_scale``:
    the velocity [m/s] the adaptive step's error is measured against; ``threads``: 2 forms
    the fluid mobility and the Cholesky factor of ``M + T`` in a second thread while the
    main thread does the magnetics and the beams' load response (:func:`_fluid_thread`;
    the same arithmetic, so the same results);
    ``green_cache``: a directory where the mobility's precomputed Green's function is
    kept for other cases with the same channel (:class:`~magcilia.fluid.PointMobility`).
    """

    def __init__(self, beams: CiliaBeams, scheme: Newmark, channel: PeriodicChannel, reach: float,
                 gap: float = -np.inf, min_separation: float = 0.0, velocity_scale: float = 1.0,
                 threads: int = 1, green_cache: str | Path | None = None) -> None:
        self.beams, self.scheme, self.channel = beams, scheme, channel
        self._pool = _fluid_thread(check_threads(threads))
        self.velocity_scale = velocity_scale
        self.reach, self.gap, self.min_separation = reach, gap, min_separation
        self.mobility = channel.mobility(reach, green_cache)
        nodes = np.arange(beams.n_nodes - 1)
        per = np.stack([3 * nodes, 3 * nodes + 1], axis=1).reshape(-1)  # (x, y) of free nodes
        self._per = per
        self._y_in_lambda = np.arange(1, beams.n_cilia * per.size, 2)  # y-components of the node forces
        # The last contact set found: where the next step's active set starts. A hint, not
        # state: the contact problem has one solution whatever the start (it changes the
        # iterations, ~9 to ~1 when few nodes land or lift in a step, not the result).
        self._contact_hint: NDArray | None = None

    # --- what a particular problem supplies ---------------------------------------------------
    def loads(self, q: NDArray, t: float) -> tuple[NDArray, NDArray | None]:
        """External nodal load on the free DOFs (n_cilia, n_free) at time ``t`` in shape ``q``,
        and the distributed couple per length (n_cilia, ne) [N m/m] (or ``None``) that makes it."""
        return np.zeros((self.beams.n_cilia, self.beams.n_free)), None

    def background(self, points: NDArray, t: float) -> tuple[NDArray | None, float]:
        """Imposed flow without the beams: its velocity at ``points`` (2k,) [m/s] (or ``None``)
        and its flux [m^2/s] at time ``t``."""
        return None, 0.0

    def close(self) -> None:
        """Stop the fluid thread, if any (the model can still step, in one thread)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # --- the step --------------------------------------------------------------------------------
    def initial_state(self) -> BeamState:
        return BeamState.at_rest(self.beams)

    def constrained_points(self, q: NDArray) -> NDArray:
        """Positions of the constrained nodes (all but the clamped), (n_cilia * n, 2) [m]."""
        return q[:, 1:, :2].reshape(-1, 2)

    def step(self, state: BeamState, dt: float | None = None) -> tuple[BeamState, StepOutput]:
        """One coupled step (module docstring) of ``dt`` [s] (default: the scheme's).

        The order follows what each part needs: the mobility ``M`` and the beams' ``T``
        depend on the shape at the start of the step only, the loads (the magnetics) on
        the right-hand side only. So the product ``M = C G C^T`` (its upper triangle) and
        the Cholesky factor of ``M + T`` are formed in the fluid thread, where there is
        one, while the magnetics and the beams' load response are computed. The
        interpolation rows they start from are prepared here first (interpreter-bound
        numpy calls), and this thread forms the last rows of ``M``, ``MAIN_THREAD_SHARE``
        of its work, beside the fluid thread's rows: the fluid thread's part would
        otherwise be the longer one. The fluid thread's rows and factor are one task
        (:meth:`_rows_and_factor`), handed ``T`` once this thread's rows are formed too,
        and this thread polls the factorisation's progress at the end (:func:`await_factor`):
        a wake-up of a sleeping thread cost up to 0.5 ms on the 2-core machine
        (docs/performance.md). Without a fluid thread, this thread forms all of ``M`` and
        its factor as soon as ``T`` is known, with no futures in between. The same
        arithmetic in either case.
        """
        b = self.beams
        sc = self.scheme if dt is None else Newmark(dt, self.scheme.gamma, self.scheme.beta)
        t_new = state.t + sc.dt
        points = self.constrained_points(state.q)
        self._check_inside(points, state.t)
        rows = self.mobility.prepare(points)  # the interpreter-bound part, here
        k = points.size
        M = np.empty((k, k))
        handoff: Future | None = None  # T's blocks, once this thread's rows of M are formed too
        submitted = []
        if self._pool is not None:
            split = self.mobility.split_rows(rows, MAIN_THREAD_SHARE)
            handoff = Future()
            progress = np.zeros(2, dtype=np.int64)  # of the factorisation (factor_with_blocks)
            submitted.append(self._pool.submit(self._rows_and_factor, rows, M, split, handoff, progress))
        try:
            unloaded = step_relation(b, sc, state, np.zeros((b.n_cilia, b.n_free)))
            Sinv_Pt = self._beam_response(unloaded)
            T_blocks = Sinv_Pt[:, self._per, :]  # T = P S^-1 P^T, one diagonal block per cilium
            if handoff is None:  # all of M and its factor here, in this thread
                L = self._factor(self.mobility.upper_rows(rows, M, 0, k), T_blocks, t_new)
            else:
                self.mobility.upper_rows(rows, M, split, k)  # this thread's rows
                handoff.set_result(T_blocks)
            external, couple = self.loads(state.q, t_new)
            rel = unloaded.with_load(external)
            v_prime = rel.velocities()  # v' = v* + S^-1 r
            u_d, q_d = self.background(points, t_new)
            bounds = self._contact_bounds(rel, state, sc)
        except BaseException:  # the fluid thread must be done with the mobility's buffer first
            if handoff is not None and not handoff.done():  # failed before handing T over: stop the fluid thread waiting
                handoff.set_exception(RuntimeError("the coupled step was abandoned"))
            wait(submitted)
            raise
        if u_d is None:
            u_d = np.zeros(points.size)
        if handoff is not None:
            L = self._factor(M, T_blocks, t_new, submitted[0], progress)  # then also done with the buffer
        v, lam = self._coupled_solve(state, L, Sinv_Pt, T_blocks, v_prime, u_d, bounds, sc)
        flux = float(rows.flux_weights @ lam) + q_d
        power = float(lam @ v[:, self._per].reshape(-1))
        field_power = 0.0 if couple is None else _couple_power(couple, v) * b.l0
        new = advance(b, sc, state, v)
        if not np.isfinite(new.q).all():
            raise DivergenceError(f"the beam state became NaN/inf at t = {t_new:.6e} s")
        check_separation(new.q[..., :2], self.channel.width, self.min_separation, t_new)
        return new, StepOutput(flux, power, lam.reshape(-1, 2), points, field_power)

    def _factor(self, M: NDArray, T_blocks: NDArray, t: float, task: Future | None = None,
                progress: NDArray | None = None) -> NDArray:
        """The Cholesky factor ``L`` of ``M + T`` (``M``'s upper triangle formed, overwritten;
        ``T_blocks`` its diagonal blocks): here (:func:`factor_with_blocks`), or from the
        fluid thread's ``task`` (:meth:`_rows_and_factor`, reporting to ``progress``;
        :func:`await_factor`). A matrix that is not positive definite means the step is
        too large for the shape at ``t``."""
        try:
            if task is not None:
                return await_factor(task, progress, M)
            return factor_with_blocks(M, T_blocks)
        except np.linalg.LinAlgError as err:
            raise DivergenceError(
                f"the coupled system is not positive definite at t = {t:.6e} s ({err}); "
                "the time step is too large for this shape"
            ) from err

    def _rows_and_factor(self, rows, M: NDArray, split: int, handoff: Future, progress: NDArray) -> NDArray:
        """Rows ``0 .. split - 1`` of the upper triangle of the mobility ``M`` (``rows`` from
        :meth:`PointMobility.prepare`), then the Cholesky factor ``L`` of ``M + T``
        (:func:`factor_with_blocks`, reporting to ``progress``) once ``handoff`` holds the
        diagonal blocks of ``T`` (n_cilia, 2n, 2n), set when the other rows of ``M`` are
        formed too."""
        self.mobility.upper_rows(rows, M, 0, split)
        return factor_with_blocks(M, handoff.result(), progress)

    def _beam_response(self, rel) -> NDArray:
        """``S^-1 P^T`` (n_cilia, n_free, 2n): the node velocities' response to unit node
        forces, one banded solve per cilium."""
        return rel.unit_response(self._per)

    def _contact_bounds(self, rel, state: BeamState, sc: Newmark) -> NDArray:
        """Lower bounds on the y-velocities of the constrained nodes (n_cilia * n,) [m/s] that
        keep them at least ``gap`` above the wall at the end of the step: ``y_{n+1} = y* +
        gain (v_y - v*_y) >= gap``, ``y*`` the height after the trial velocity ``v*`` of the
        step relation ``rel``. Independent of the fluid, so formed before its factor is ready."""
        q_star, _ = sc.end_of_step(state.q, state.v, state.a, rel.v_star)
        return _lower_bounds(q_star, rel.v_star, self.gap, sc.gain)

    def _coupled_solve(self, state: BeamState, L: NDArray, Sinv_Pt: NDArray, T_blocks: NDArray,
                       v_prime: NDArray, u_d: NDArray, bounds: NDArray, sc: Newmark) -> tuple[NDArray, NDArray]:
        """Node velocities (n_cilia, n_free) and forces on the fluid (2k,) of one step.

        The beams are eliminated through their step relation: with ``T = P S^-1 P^T``
        (block diagonal) and ``v' = v* + S^-1 r``, the net forces ``lam~`` solve the SPD
        system ``(M + T) lam~ = P v' - u_d`` (well posed even where the fluid mobility
        alone is nearly singular, e.g. several nodes in one element), here by the factor
        ``L`` of ``M + T`` (:meth:`_rows_and_factor`). Wall contact adds
        multipliers ``mu`` on the node y-velocities, found by the active set on
        ``z(mu) = z0 + W mu >= bounds`` (:meth:`_contact_bounds`) with
        ``W = E (T^-1 + M^-1)^-1 E^T``; ``lam = lam~ + E^T mu``.
        ``Sinv_Pt``: ``S^-1 P^T`` of the step relation, ``T_blocks`` its rows at the
        constrained DOFs (``T``'s diagonal blocks), ``v_prime``: ``v'`` of the step relation.
        """
        lam_net = cholesky_solve(L, v_prime[:, self._per].reshape(-1) - u_d)
        v = v_prime - _apply_blocks(Sinv_Pt, lam_net)
        z0 = v[:, 1::3].reshape(-1)
        if (z0 >= bounds).all():
            self._contact_hint = None
            return v, lam_net
        # W is singular where more wall nodes share a fluid element than its quadratic
        # velocity can distinguish (their contact forces are then not unique): a contact
        # compliance of 1e-10 of the largest diagonal entry of T makes every active set
        # solvable and moves the node velocities by that fraction of the contact response.
        compliance = CONTACT_COMPLIANCE * float(np.max(np.diagonal(T_blocks, axis1=1, axis2=2)))
        response = _WallResponse(L, _block_diagonal(T_blocks), self._y_in_lambda, compliance)
        try:
            mu = active_set_multipliers(z0, response, bounds, start=self._contact_hint)
        except ContactError as err:
            raise DivergenceError(f"{err} at t = {state.t + sc.dt:.6e} s") from err
        self._contact_hint = mu > 0.0
        a = np.flatnonzero(mu > 0.0)
        lam_net = lam_net + response.forces(a, mu[a])
        v = v_prime - _apply_blocks(Sinv_Pt, lam_net)
        lam = lam_net.copy()
        lam[self._y_in_lambda] += mu
        return v, lam

    def contact_nodes(self, q: NDArray) -> NDArray:
        """Mask (n_cilia, n_free nodes) of the nodes on the wall: at most 0.1 % of the gap above
        the lowest allowed height."""
        return self._on_wall(q[:, 1:, 1])

    def _on_wall(self, y: NDArray) -> NDArray:
        return y <= self.gap + 1e-3 * abs(self.gap)

    def local_errors(self, history: Sequence[BeamState], new: BeamState) -> NDArray:
        """Leading local error of the Newmark velocity update of the step to ``new``, per
        translational DOF of the free nodes (n_cilia, n_free nodes, 2), relative to
        ``velocity_scale`` ``U``: ``|gamma - 1/2| dt^2 |d^3 x / dt^3| / U``, with the third time
        derivative of the node positions from the third divided difference of ``history``
        (the last three accepted states, oldest first, at equal steps) and ``new``. Zero for
        the nodes on the wall in any of the four states (a node landing on or leaving the
        wall has a velocity jump that the constraint makes exact, not a truncation error),
        and for a node at an isolated crossing of a fluid element edge between them, with
        its neighbours on the beam (:meth:`kinked_nodes`).

        Positions, not accelerations: wall contact constrains positions, and under the
        trapezoidal position update (``beta = gamma / 2``) the velocities of the nodes on the
        wall and near it ring with period two, an oscillation that does not shrink with dt;
        the positions, ``x_{n+1} - x_n = dt (v_n + v_{n+1}) / 2``, do not carry it.
        """
        t, x = self._window(history, new)
        d1 = np.diff(x, axis=0) / np.diff(t)[:, None, None, None]
        d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])[:, None, None, None]
        jerk = 6.0 * (d2[1] - d2[0]) / (t[3] - t[0])
        dt = t[3] - t[2]
        err = abs(self.scheme.gamma - 0.5) * dt**2 * np.abs(jerk) / self.velocity_scale
        err[~self._estimated(x)] = 0.0
        return err

    def estimated_nodes(self, history: Sequence[BeamState], new: BeamState) -> NDArray:
        """Mask (n_cilia, n_free nodes) of the nodes that :meth:`local_errors` estimates over
        the window ``history`` + ``new``: off the wall in all four states and not at an
        isolated kink. A cilium with none of them is not seen by the estimate at all."""
        return self._estimated(self._window(history, new)[1])

    @staticmethod
    def _window(history: Sequence[BeamState], new: BeamState) -> tuple[NDArray, NDArray]:
        """Times (4,) [s] and free-node positions (4, n_cilia, n_free nodes, 2) [m] of the window."""
        states = [*history, new]
        if len(states) != 4:
            raise ValueError(f"the error estimate needs four states, got {len(states)}")
        return np.array([s.t for s in states]), np.stack([s.q[:, 1:, :2] for s in states])

    def _estimated(self, x: NDArray) -> NDArray:
        return ~(np.any(self._on_wall(x[..., 1]), axis=0) | self.kinked_nodes(x))

    def kinked_nodes(self, paths: NDArray) -> NDArray:
        """Mask (n_cilia, n_free nodes) of the nodes whose paths have an isolated kink within
        ``paths``, the free nodes' positions in successive states (n_states, n_cilia, n_free
        nodes, 2) [m]: a node that changes fluid element while it moves less than
        ``KINK_ISOLATION`` of that element's smaller side over the states, and its two
        neighbours on the beam.

        The Q2 velocity is only continuous across an element edge, so the mobility, and with
        it the acceleration of a node, jumps where the node crosses one (its neighbours
        follow through the beam's stiffness). A third divided difference across such a jump
        ``[a]`` reads ``[a] / dt``: an estimate ``|gamma - 1/2| dt [a]`` of one step's
        velocity error, where the error of the smooth path is ``O(dt^2)``. It does not
        accumulate (one step per crossing, and the position error it leaves is
        ``O(dt^2 [a])``), but a controller that heeds it cuts the step to a fraction of a
        microsecond while the tip sweeps across the mesh in the fast flip of every beat.
        A node that crosses an element in a few steps is not kinked at isolated steps: its
        path is resolved too coarsely for the mesh, and it keeps its estimate (without that
        rule, at tolerance 2e-2 the large steps over the slow recovery stroke left up to 90 %
        of the nodes out of the estimate; docs/coupling.md, "Adaptive step")."""
        cells, size = self.channel.element_of(paths.reshape(-1, 2))
        cells, size = cells.reshape(paths.shape[:-1]), size.reshape(paths.shape[:-1])
        travel = np.hypot(*np.moveaxis(paths[-1] - paths[0], -1, 0))
        isolated = travel < KINK_ISOLATION * np.minimum(size[0], size[-1])
        crossed = np.any(cells[1:] != cells[0], axis=0) & isolated
        kinked = crossed.copy()
        kinked[:, 1:] |= crossed[:, :-1]
        kinked[:, :-1] |= crossed[:, 1:]
        return kinked

    def _check_inside(self, points: NDArray, t: float) -> None:
        k = first_outside(points[:, 1], 0.0, self.reach)
        if k >= 0:
            raise DivergenceError(
                f"beam node {k} at y = {points[k, 1]:.3e} m left the region the mobility covers "
                f"(0 <= y <= {self.reach:.3e} m) at t = {t:.6e} s"
            )


class CoupledModel(FictitiousDomainModel):
    """All parts of one magnetic-cilia case, built once: channel (factorised), mobility,
    beams, field, magnetization model. ``threads``: 1, or 2 to form the fluid mobility and
    the Cholesky factor in a second thread; ``green_cache``: a directory for the
    precomputed Green's function, shared by cases with the same channel
    (:class:`FictitiousDomainModel`)."""

    def __init__(self, case: Case, threads: int = 1, green_cache: str | Path | None = None) -> None:
        self.case = case
        check_threads(threads)  # before the build
        g, m, nm = case.geometry, case.material, case.numerics
        cell = case.unit_cell
        self.cell = cell
        self.geometry = CiliumGeometry(g.length, g.h0, g.h1, m.youngs_modulus, m.density)
        beams = CiliaBeams(self.geometry, nm.beam_elements,
                           [[(i + 0.5) * cell.spacing, nm.contact_gap] for i in range(cell.n_cilia)])
        self.field = RotatingField(case.field.amplitude, case.field.period, cell.phases)
        material = MagneticMaterial(m.chi_parallel, m.chi_perpendicular, m.chi_reading)
        self.magnetics = magnetization_model(material, nm.magnetics, period=cell.width)
        driving = "pressure_gradient" if case.fluid.pressure_gradient != 0.0 else "none"
        channel = PeriodicChannel(cell.width, g.height, cell.n_cilia, case.fluid.viscosity,
                                  nm.fluid_elements, grading=case.mesh_grading(), driving=driving)
        reach = min(1.1 * g.length + nm.contact_gap, 0.5 * (g.length + g.height))
        super().__init__(beams, Newmark(nm.dt, nm.gamma, nm.beta), channel, reach, gap=nm.contact_gap,
                         min_separation=nm.min_separation, velocity_scale=g.length / case.beat_period,
                         threads=threads, green_cache=green_cache)
        self.pressure_driven = None
        if driving != "none":
            none = np.zeros((0, 2))
            self.pressure_driven = channel.solve_point_forces(none, none, drive=case.fluid.pressure_gradient)

    def magnetic_load(self, q: NDArray, t: float) -> tuple[NDArray, NDArray]:
        """Nodal couple load (n_cilia, n_free) and the couple per length (n_cilia, ne)."""
        B = self.field(t)
        strips = Strips.from_nodes(q[..., :2], self.beams.element_thickness)
        couple = magnetic_couple(self.magnetics.magnetization(strips, B), B, strips)
        return self.beams.free(self.beams.couple_load(couple)), couple

    def loads(self, q: NDArray, t: float) -> tuple[NDArray, NDArray]:
        """The magnetic couple is the only load on the cilia."""
        return self.magnetic_load(q, t)

    def background(self, points: NDArray, t: float) -> tuple[NDArray | None, float]:
        """The flow of the imposed mean pressure gradient (back pressure), steady."""
        if self.pressure_driven is None:
            return None, 0.0
        return self.pressure_driven.velocity(points).ravel(), self.pressure_driven.flux()

    def write_snapshot(self, directory, t: float, state: BeamState, output: StepOutput) -> None:
        """Velocity and pressure (``field_<t>.vtu``) and beam shapes (``beams_<t>.vtu``) for
        ParaView; ``<t>`` is the time in ms to 10 ns (:func:`magcilia.flow.snapshot_time`)."""
        import meshio
        from ._atomic import atomic_path

        directory = Path(directory)
        stamp = f"{t * 1e3:010.5f}ms"
        drive = self.case.fluid.pressure_gradient
        solution = self.channel.solve_point_forces(output.points, output.forces, drive=drive)
        solution.write(directory / f"field_{stamp}.vtu")
        nodes = state.q[..., :2].reshape(-1, 2)
        nn = self.beams.n_nodes
        first = (np.arange(self.beams.n_cilia)[:, None] * nn + np.arange(nn - 1)[None, :]).ravel()
        lines = np.column_stack([first, first + 1])
        beams = meshio.Mesh(np.column_stack([nodes, np.zeros(len(nodes))]), [("line", lines)])
        with atomic_path(directory / f"beams_{stamp}.vtu") as tmp:
            meshio.write(tmp, beams, file_format="vtu")

    def flux_checks(self, output: StepOutput) -> tuple[float, float]:
        """The step's flux recomputed two other ways: from the reconstructed velocity field
        (one sparse solve) and from the exact identity ``sum lam_x y (H - y) / (2 mu W)``
        (periodic channel between two no-slip walls, no imposed gradient)."""
        drive = self.case.fluid.pressure_gradient
        field = self.channel.solve_point_forces(output.points, output.forces, drive=drive).flux()
        identity = point_force_flux(output.points, output.forces, self.cell.width, self.case.geometry.height,
                                    self.case.fluid.viscosity)
        identity += self.background(output.points, 0.0)[1]
        return field, identity
