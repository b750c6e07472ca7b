"""The coupled magneto-mechanical solid-fluid step of beams in the periodic channel.

Per step, with the constraint geometry taken at the start of the step:

1. loads at ``t_{n+1}`` in the current shape (:mod:`magcilia.coupling.loads`): the
   magnetic couple (field, magnetization, couple), an imposed flow;
2. beam step relation ``S (v - v*) = r + f`` (:mod:`magcilia.beam.newmark`);
3. fluid: mobility ``M`` and flux weights ``w`` at the constrained nodes (all beam
   nodes but the clamped ones): point collocation on the finite-element mesh
   (:class:`magcilia.fluid.PointMobility`, where no mobility is given) or the boundary
   integral of the cilia as arcs (:class:`magcilia.fluid.ArcMobility`, the default of a
   case, :class:`magcilia.model.CiliaModel`);
4. the coupled solve ``(M + T) lam = P v' - u_d`` with wall contact
   (:func:`magcilia.coupling.solve.coupled_solve`);
5. Newmark update; flux ``q = w . lam + q_d``; power into the fluid ``lam . P v``, power of
   the loads ``f . v``.

:class:`CoupledStep` is this step for any beams and loads in the channel;
:class:`magcilia.model.CiliaModel` builds it for a magnetic-cilia case, and
:mod:`magcilia.validation.cantilever` for the flexible cantilever in pulsating flow.

The fluid thread. ``M`` and the Cholesky factor of ``M + T`` depend on the node positions
only, the loads on the right-hand side only. With ``threads = 2`` the upper triangle of
``M`` (the compiled product with the stored Green's function) and the factor are formed
in a second thread while this one forms the beams' response and the loads. The compiled
product and the factorisation release the interpreter lock
(:mod:`magcilia.accel`, :mod:`magcilia.linalg`), so the two overlap on two cores. This
thread forms the last ``MAIN_THREAD_SHARE`` of the rows of ``M`` beside the fluid thread,
which balances the two parts for six cilia. The arithmetic is the same with one thread
or two, so the results are the same to the last bit (tested). Meant for one run of a
cell of several cilia; a sweep that runs one case per core leaves it at one. The
boundary-integral mobility runs in one thread.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._validate import first_outside
from ..beam import BeamState, CiliaBeams, ContactError, Newmark, advance, check_separation, step_relation
from ..fluid import ArcFactor, ArcMobility, ChannelSolution, PeriodicChannel, PointMobility
from ..linalg import factor_with_blocks
from .contact import velocity_bounds
from .loads import Load
from .solve import CholeskyFactor, coupled_solve

#: The share of the rows of the mobility that the main thread forms in a two-thread step.
MAIN_THREAD_SHARE = 0.2


class DivergenceError(RuntimeError):
    """The run left the physically valid state (NaN, a node outside the channel, contact failure)."""


@dataclass(frozen=True)
class StepOutput:
    """What one step produced: flux [m^2/s], power into the fluid [W/m], point forces on the
    fluid ``forces`` (k, 2) [N/m] at ``points`` (k, 2) [m] (the constraint geometry of the
    step: the beam nodes, or the quadrature nodes of the arcs with the boundary-integral
    mobility), power of the loads on the beams ``load_power`` [W/m]; of an imposed flow, its
    flux ``imposed_flux`` [m^2/s] (a part of ``flux``) and ``drive``, the channel's driving
    value that reconstructs it (:class:`~magcilia.coupling.FlowAtPoints`); 0 without one."""

    flux: float
    power: float
    forces: NDArray
    points: NDArray
    load_power: float
    imposed_flux: float = 0.0
    drive: float = 0.0


def check_threads(threads: int) -> int:
    """``threads`` if it is 1 or 2 (the step has two parts that can overlap), else ValueError."""
    if threads not in (1, 2):
        raise ValueError(f"threads must be 1 or 2, got {threads!r}")
    return threads


class CoupledStep:
    """Beams clamped in a periodic channel, coupled to the Stokes flow by point collocation,
    under ``loads`` (module docstring).

    ``reach``: the height [m] below which the mobility covers the beam nodes; ``gap``: the
    lowest allowed height of a beam node above the wall [m] (``-inf``: no wall contact);
    ``min_separation``: the closest allowed approach of two beams [m]; ``threads``: 1, or 2
    for the fluid thread; ``green_cache``: a directory where the mobility's precomputed
    Green's function is kept for other cases with the same channel
    (:class:`~magcilia.fluid.PointMobility`); ``mobility``: an
    :class:`~magcilia.fluid.ArcMobility` in place of the point collocation (one thread;
    an imposed pressure gradient adds its Poiseuille flow to the arcs' disturbance, a
    prescribed flux is refused).

    ``contact_set`` is the one piece of state the step keeps between calls: the last
    contact set, where the next step's active set starts. The contact problem has one
    solution whatever the start, but the start changes the order of its round-off, so a
    checkpoint saves it (:meth:`contact_state`) for a resumed run to repeat the same bits.
    """

    def __init__(self, beams: CiliaBeams, scheme: Newmark, channel: PeriodicChannel, loads: Sequence[Load],
                 reach: float, gap: float = -np.inf, min_separation: float = 0.0, threads: int = 1,
                 green_cache: str | Path | None = None, mobility: ArcMobility | None = None) -> None:
        self.beams, self.scheme, self.channel = beams, scheme, channel
        self.loads = tuple(loads)
        if mobility is not None and check_threads(threads) != 1:
            raise ValueError(f"threads must be 1 with the boundary-integral mobility, got {threads!r}")
        self._pool = (ThreadPoolExecutor(max_workers=1, thread_name_prefix="magcilia-fluid")
                      if check_threads(threads) == 2 else None)
        self.reach, self.gap, self.min_separation = reach, gap, min_separation
        self.mobility = PointMobility(channel, reach, green_cache=green_cache) if mobility is None else mobility
        if mobility is not None and channel.driving == "flux":
            raise ValueError("a prescribed flux (driving = 'flux') needs the point-collocation mobility: the "
                             "channel's Green's function of the boundary integral holds the mean pressure gradient")
        nodes = np.arange(beams.n_nodes - 1)
        #: the free DOFs of the node translations (x, y of each free node) (2n,)
        self.translations = np.stack([3 * nodes, 3 * nodes + 1], axis=1).reshape(-1)
        self.contact_set: NDArray | None = None

    def close(self) -> None:
        """Stop the fluid thread, if any (the model can still step, in one thread)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def initial_state(self) -> BeamState:
        return BeamState.at_rest(self.beams)

    def constrained_points(self, q: NDArray) -> NDArray:
        """Positions of the constrained nodes (all but the clamped), (n_cilia * n, 2) [m]."""
        return q[:, 1:, :2].reshape(-1, 2)

    def contact_state(self) -> NDArray:
        """The contact set as an array for a checkpoint (empty: none)."""
        return np.zeros(0, dtype=bool) if self.contact_set is None else self.contact_set

    def restore_contact_state(self, saved: NDArray) -> None:
        self.contact_set = None if saved.size == 0 else np.asarray(saved, dtype=bool)

    def _beam_loads(self, q: NDArray, t: float) -> NDArray:
        parts = [f for f in (load.on_beams(q, t) for load in self.loads) if f is not None]
        if not parts:
            return np.zeros((self.beams.n_cilia, self.beams.n_free))
        return parts[0] if len(parts) == 1 else np.sum(parts, axis=0)

    def _imposed_flow(self, points: NDArray, t: float) -> tuple[NDArray, float, float]:
        flows = [f for f in (load.on_fluid(points, t) for load in self.loads) if f is not None]
        if not flows:
            return np.zeros(points.size), 0.0, 0.0
        return (sum(f.velocity for f in flows), float(sum(f.flux for f in flows)), float(sum(f.drive for f in flows)))

    def flow_field(self, output: StepOutput) -> ChannelSolution:
        """The velocity and pressure field of a step (one sparse solve with its point forces)."""
        return self.channel.solve_point_forces(output.points, output.forces, drive=output.drive)

    def step(self, state: BeamState, dt: float | None = None) -> tuple[BeamState, StepOutput]:
        """One coupled step (module docstring) of ``dt`` [s] (default: the scheme's)."""
        b = self.beams
        sc = self.scheme if dt is None else Newmark(dt, self.scheme.gamma, self.scheme.beta)
        t_new = state.t + sc.dt
        points = self.constrained_points(state.q)
        self._check_inside(points, state.t)
        arcs = isinstance(self.mobility, ArcMobility)
        rows = None if arcs else self.mobility.prepare(points)
        M = None if arcs else np.empty((points.size, points.size))
        k = points.size
        handoff: Future | None = None  # T's blocks, once this thread's rows of M are formed too
        task: Future | None = None
        if self._pool is not None:
            split = self.mobility.split_rows(rows, MAIN_THREAD_SHARE)
            handoff = Future()
            task = self._pool.submit(self._rows_and_factor, rows, M, split, handoff)
        try:
            unloaded = step_relation(b, sc, state, np.zeros((b.n_cilia, b.n_free)))
            Sinv_Pt = unloaded.unit_response(self.translations)  # S^-1 P^T
            T_blocks = Sinv_Pt[:, self.translations, :]  # T = P S^-1 P^T, one diagonal block per cilium
            if arcs:
                factor = self._arc_factor(points, T_blocks, t_new)
            elif handoff is None:
                L = self._factor(lambda: factor_with_blocks(self.mobility.upper_rows(rows, M, 0, k), T_blocks), t_new)
            else:
                self.mobility.upper_rows(rows, M, split, k)  # this thread's rows
                handoff.set_result(T_blocks)
            external = self._beam_loads(state.q, t_new)
            rel = unloaded.with_load(external)
            v_prime = rel.velocities()  # v' = v* + S^-1 r
            u_d, q_d, drive = self._imposed_flow(points, t_new)
            bounds = velocity_bounds(rel.q_star, rel.v_star, self.gap, sc.gain)
        except BaseException:  # the fluid thread must be done with the mobility's buffer first
            if handoff is not None and not handoff.done():
                handoff.set_exception(RuntimeError("the coupled step was abandoned"))
            if task is not None:
                wait([task])
            raise
        if task is not None:
            try:
                L = self._factor(task.result, t_new)
            except BaseException:  # interrupted while waiting: the task must be done with the buffer
                wait([task])
                raise
        if not arcs:
            factor = CholeskyFactor(L, points, rows.flux_weights)
        try:
            v, lam, forces, contact = coupled_solve(factor, Sinv_Pt, v_prime, u_d, bounds, self.translations,
                                                    self.contact_set)
        except ContactError as err:
            raise DivergenceError(f"{err} at t = {t_new:.6e} s") from err
        flux = float(factor.flux_weights @ forces) + q_d
        power = float(lam @ v[:, self.translations].reshape(-1))
        load_power = float(np.sum(external * v))
        new = advance(b, sc, state, v)
        if not np.isfinite(new.q).all():
            raise DivergenceError(f"the beam state became NaN/inf at t = {t_new:.6e} s")
        check_separation(new.q[..., :2], self.channel.width, self.min_separation, t_new)
        self.contact_set = contact  # only with a step that completed: the state between steps
        return new, StepOutput(flux, power, forces.reshape(-1, 2), factor.points, load_power, q_d, drive)

    def _arc_factor(self, points: NDArray, T_blocks: NDArray, t: float) -> ArcFactor:
        """The arcs' coupled factor (:meth:`~magcilia.fluid.ArcMobility.coupled_factor`); a
        collocation that is not positive definite stops the run with its time."""
        try:
            return self.mobility.coupled_factor(points, T_blocks)
        except np.linalg.LinAlgError as err:
            raise DivergenceError(f"{err} at t = {t:.6e} s") from err

    @staticmethod
    def _factor(factorise, t: float) -> NDArray:
        """The Cholesky factor of ``M + T`` from ``factorise()``; a matrix that is not positive
        definite means the step is too large for the shape at ``t``."""
        try:
            return factorise()
        except np.linalg.LinAlgError as err:
            raise DivergenceError(
                f"the coupled system is not positive definite at t = {t:.6e} s ({err}); "
                "the time step is too large for this shape"
            ) from err

    def _rows_and_factor(self, rows, M: NDArray, split: int, handoff: Future) -> NDArray:
        """The fluid thread's task: rows ``0 .. split - 1`` of the upper triangle of ``M``, then
        the factor of ``M + T`` once ``handoff`` holds ``T``'s diagonal blocks (set when
        the main thread's rows of ``M`` are formed too)."""
        self.mobility.upper_rows(rows, M, 0, split)
        return factor_with_blocks(M, handoff.result())

    def _check_inside(self, points: NDArray, t: float) -> None:
        k = first_outside(points[:, 1], 0.0, self.reach)
        if k >= 0:
            raise DivergenceError(
                f"beam node {k} at y = {points[k, 1]:.3e} m left the region the mobility covers "
                f"(0 <= y <= {self.reach:.3e} m) at t = {t:.6e} s"
            )
