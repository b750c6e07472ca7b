"""The coupled magneto-mechanical solid-fluid step of beams in the periodic channel.

Per step, with the constraint geometry taken in the scheme's shape of the step (the start
of the step for the reference Newmark scheme, :mod:`magcilia.beam.newmark`; the
extrapolated end of the step for BDF2, :mod:`magcilia.beam.bdf`, which makes the coupled
step second order):

1. loads at ``t_{n+1}`` in that shape (:mod:`magcilia.coupling.loads`): the
   magnetic couple (field, magnetization, couple), an imposed flow;
2. beam step relation ``S (v - v*) = r + f`` (:func:`magcilia.beam.step_relation`);
3. fluid: the coupled system ``M + T`` of the constrained nodes (all beam nodes but the
   clamped ones) factorised by the fluid method (:class:`~magcilia.coupling.solve.FluidMethod`):
   the boundary integral of the cilia as arcs (:class:`magcilia.fluid.ArcMobility`, the
   default of a case) or point collocation on the finite-element mesh
   (:class:`magcilia.fluid.PointMobility`, the paper's);
4. the coupled solve ``(M + T) lam = P v' - u_d`` with wall contact
   (:func:`magcilia.coupling.solve.coupled_solve`);
5. the scheme's update; flux ``q = w . f + q_d`` of the forces ``f`` on the fluid; power into the
   fluid ``lam . P v``, power of the loads ``f . v``.

:class:`CoupledStep` is this step for any beams, fluid method and loads in the channel;
:class:`magcilia.model.CiliaModel` builds it for a magnetic-cilia case, and
:mod:`magcilia.validation.cantilever` for the flexible cantilever in pulsating flow.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validate import first_outside
from ..beam import BDF2, BeamState, CiliaBeams, ContactError, Newmark, advance, check_separation, step_relation
from ..fluid import ChannelSolution, PeriodicChannel
from .contact import velocity_bounds
from .loads import Load
from .solve import FluidMethod, coupled_solve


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


class CoupledStep:
    """Beams clamped in a periodic channel, coupled to the Stokes flow by the fluid method
    ``fluid`` (:class:`~magcilia.coupling.solve.FluidMethod`), under ``loads`` (module
    docstring).

    ``channel``: the finite-element channel, which reconstructs the flow fields and whose
    driving (an imposed pressure gradient or flux) must be one the fluid method couples
    to; ``gap``: the lowest allowed height of a beam node above the wall [m] (``-inf``: no
    wall contact); ``min_separation``: the closest allowed approach of two beams [m].

    Two pieces of state are kept between calls: ``contact_set``, the last contact set,
    where the next step's active set starts, and whatever the fluid method keeps (the
    point collocation's buffer layout). Neither changes the solution, only the order of
    its round-off, so a checkpoint saves both (:meth:`state_arrays`) for a resumed run to
    repeat the same bits.
    """

    def __init__(self, beams: CiliaBeams, scheme: Newmark | BDF2, fluid: FluidMethod, channel: PeriodicChannel,
                 loads: Sequence[Load], gap: float = -np.inf, min_separation: float = 0.0) -> None:
        self.beams, self.scheme, self.channel = beams, scheme, channel
        self.loads = tuple(loads)
        if channel.driving not in fluid.drivings:
            raise ValueError(f"the channel's driving {channel.driving!r} does not couple to "
                             f"{type(fluid).__name__} (it couples to: {', '.join(fluid.drivings)})")
        self.mobility = fluid
        self.gap, self.min_separation = gap, min_separation
        nodes = np.arange(beams.n_nodes - 1)
        #: the free DOFs of the node translations (x, y of each free node) (2n,)
        self.translations = np.stack([3 * nodes, 3 * nodes + 1], axis=1).reshape(-1)
        self.contact_set: NDArray | None = None

    def initial_state(self) -> BeamState:
        return BeamState.at_rest(self.beams)

    def constrained_points(self, q: NDArray) -> NDArray:
        """Positions of the constrained nodes (all but the clamped), (n_cilia * n, 2) [m]."""
        return q[:, 1:, :2].reshape(-1, 2)

    #: the prefix of the fluid method's arrays in :meth:`state_arrays`
    FLUID_PREFIX = "fluid_"

    def state_arrays(self) -> dict[str, NDArray]:
        """What the step keeps between calls, as named arrays for a checkpoint: the contact
        set (``contact_set``, empty: none) and the fluid method's state (``fluid_*``)."""
        contact = np.zeros(0, dtype=bool) if self.contact_set is None else self.contact_set
        return {"contact_set": contact,
                **{self.FLUID_PREFIX + k: v for k, v in self.mobility.state_arrays().items()}}

    def restore_state(self, saved) -> None:
        """The state :meth:`state_arrays` saved (a mapping holding at least its keys);
        ``ValueError`` naming the array that does not fit this model."""
        contact = np.asarray(saved["contact_set"])
        n = self.beams.n_cilia * (self.beams.n_nodes - 1)
        if contact.size and (contact.dtype != bool or contact.shape != (n,)):
            raise ValueError(f"contact_set has shape {contact.shape} and type {contact.dtype}, where this model's "
                             f"is ({n},) bool")
        self.contact_set = None if contact.size == 0 else contact.copy()
        fluid = {k[len(self.FLUID_PREFIX):]: v for k, v in saved.items() if k.startswith(self.FLUID_PREFIX)}
        expected = set(self.mobility.state_arrays())
        if set(fluid) != expected:
            missing = sorted(expected - set(fluid)) or sorted(set(fluid) - expected)
            raise ValueError(f"the fluid method's state {', '.join(self.FLUID_PREFIX + k for k in missing)} does "
                             f"not fit {type(self.mobility).__name__}")
        self.mobility.restore_state(fluid)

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

    def step_geometry(self, state: BeamState, dt: float | None = None):
        """The scheme of the step of ``dt`` [s] from ``state``, its step relation without
        loads (:func:`~magcilia.beam.step_relation`) and the shape (n_cilia, n_nodes, 3) in
        which the step takes its mobility and loads (the scheme's ``constraint_shape``)."""
        b = self.beams
        sc = self.scheme.for_step(state, dt)
        unloaded = step_relation(b, sc, state, np.zeros((b.n_cilia, b.n_free)))
        return sc, unloaded, sc.constraint_shape(state, unloaded.q_star)

    def step(self, state: BeamState, dt: float | None = None) -> tuple[BeamState, StepOutput]:
        """One coupled step (module docstring) of ``dt`` [s] (default: the scheme's)."""
        b = self.beams
        sc, unloaded, shape = self.step_geometry(state, dt)
        t_new = state.t + sc.dt
        points = self.constrained_points(shape)
        self._check_inside(points, state.t)
        Sinv_Pt = unloaded.unit_response(self.translations)  # S^-1 P^T
        T_blocks = Sinv_Pt[:, self.translations, :]  # T = P S^-1 P^T, one diagonal block per cilium
        try:
            factor = self.mobility.factor(points, T_blocks)
        except np.linalg.LinAlgError as err:
            raise DivergenceError(f"{err} (at t = {t_new:.6e} s)") from err
        external = self._beam_loads(shape, t_new)
        rel = unloaded.with_load(external)
        v_prime = rel.velocities()  # v' = v* + S^-1 r
        u_d, q_d, drive = self._imposed_flow(points, t_new)
        bounds = velocity_bounds(rel.q_star, rel.v_star, self.gap, sc.gain)
        try:
            v, lam, forces, contact = coupled_solve(factor, Sinv_Pt, v_prime, u_d, bounds, self.translations,
                                                    self.contact_set)
        except ContactError as err:
            raise DivergenceError(f"{err} at t = {t_new:.6e} s{self.mobility.contact_advice}") from err
        flux = float(factor.flux_weights @ forces) + q_d
        power = float(lam @ v[:, self.translations].reshape(-1))
        load_power = float(np.sum(external * v))
        new = advance(b, sc, state, v)
        if not np.isfinite(new.q).all():
            raise DivergenceError(f"the beam state became NaN/inf at t = {t_new:.6e} s")
        check_separation(new.q[..., :2], self.channel.width, self.min_separation, t_new)
        self.contact_set = contact  # only with a step that completed: the state between steps
        return new, StepOutput(flux, power, forces.reshape(-1, 2), factor.points, load_power, q_d, drive)

    def _check_inside(self, points: NDArray, t: float) -> None:
        reach = self.mobility.reach
        k = first_outside(points[:, 1], 0.0, reach)
        if k >= 0:
            raise DivergenceError(
                f"beam node {k} at y = {points[k, 1]:.3e} m left the region the mobility covers "
                f"(0 <= y <= {reach:.3e} m) at t = {t:.6e} s"
            )
