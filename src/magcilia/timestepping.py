"""Time stepping of the coupled model: fixed steps, or adaptive steps from a local error
estimate, in one place.

A stepper advances a model (anything with ``step(state, dt) -> (state, output)``, such as
:class:`magcilia.coupling.CoupledStep`) and says when the run is complete:

* :class:`FixedSteps` -- ``n_steps`` steps of ``dt``, with either scheme (the reference
  Newmark step or BDF2);
* :class:`AdaptiveSteps` -- BDF2 on variable steps (:mod:`magcilia.beam.bdf`), the step
  size a smooth function of :class:`ErrorEstimate`, the local truncation error of the
  positions; steps land on every beat boundary (the cycle integrals need no
  interpolation) and on the end time; output times do not steer them (snapshots are
  interpolated between steps, :mod:`magcilia.simulation`).

Both save and restore what they need to continue exactly (:meth:`arrays`,
:meth:`restore`), so that a resumed run repeats the same steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .beam import BeamState
from .beam.bdf import MAX_RATIO, error_constant
from .coupling import on_wall

#: Step-size control: the safety factor on the step the estimate asks for, and the most
#: the step may grow from one step to the next (the variable-step BDF2 error stays near its
#: constant-step value, and the step sequence smooth).
SAFETY, GROWTH = 0.9, 1.2
#: A step is redone only where its estimate exceeds ``REJECT * tolerance`` (hysteresis: an
#: estimate near the tolerance shrinks the next step smoothly instead of flipping between
#: rejecting and accepting with round-off); a redone step is at least ``SHRINK`` of the
#: one rejected.
REJECT, SHRINK = 2.0, 0.2


class ErrorEstimate:
    """The local truncation error of the BDF2 positions per translational DOF of the free
    nodes, over the step, relative to ``velocity_scale`` ``U`` [m/s]::

        err = C(w) dt^2 |d^3 x / dt^3| / U,      C(w) = (1 + w)^2 / (6 w (1 + 2 w)),

    (:func:`~magcilia.beam.bdf.error_constant`; ``w`` the ratio of the step to the one
    before), with the third time derivative of the node positions from the third divided
    difference of the last four states, at any steps, over the nodes off the wall of the
    cilia whose contact set does not change within the four states. With ``U = L / t_beat``
    the sum of ``err dt / t_beat`` over a beat's steps is the sum of the beat's local
    position errors in units of ``L``. Positions, not velocities: wall contact constrains
    positions. ``kinks``: the fluid method's kinked nodes of paths
    (:meth:`~magcilia.coupling.solve.FluidMethod.kinked_nodes`); ``gap`` [m]: the wall
    contact's.
    """

    def __init__(self, kinks: Callable[[NDArray], NDArray], gap: float, velocity_scale: float) -> None:
        self.kinks, self.gap, self.velocity_scale = kinks, gap, velocity_scale

    def local_errors(self, history: Sequence[BeamState], new: BeamState) -> tuple[NDArray, NDArray]:
        """The estimate (n_cilia, n_free nodes, 2) of the step to ``new`` from the last three
        accepted states ``history`` (oldest first), and the mask (n_cilia, n_free nodes) of
        the nodes it estimates. It leaves out (estimate zero) the nodes on the wall in any of
        the four states (a node landing on or leaving the wall has a velocity jump that the
        constraint makes exact, not a truncation error), all nodes of a cilium with a node
        landing or leaving within the four states (the jump is a kink in the path of every
        node of the cilium), and a node whose path crosses a kink of the fluid method's
        mobility (with the point collocation, an isolated crossing of a fluid element edge,
        with its neighbours on the beam: :meth:`~magcilia.fluid.PointMobility.kinked_nodes`)."""
        t, x = self._window(history, new)
        d1 = np.diff(x, axis=0) / np.diff(t)[:, None, None, None]
        d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])[:, None, None, None]
        jerk = 6.0 * (d2[1] - d2[0]) / (t[3] - t[0])
        dt = t[3] - t[2]
        constant = error_constant(dt / (t[2] - t[1]))
        err = constant * dt**2 * np.abs(jerk) / self.velocity_scale
        seen = self._estimated(x)
        err[~seen] = 0.0
        return err, seen

    @staticmethod
    def _window(history: Sequence[BeamState], new: BeamState) -> tuple[NDArray, NDArray]:
        """Times (4,) [s] and free-node positions (4, n_cilia, n_free nodes, 2) [m] of the window."""
        states = [*history, new]
        if len(states) != 4:
            raise ValueError(f"the error estimate needs four states, got {len(states)}")
        return np.array([s.t for s in states]), np.stack([s.q[:, 1:, :2] for s in states])

    def _estimated(self, x: NDArray) -> NDArray:
        wall = on_wall(x[..., 1], self.gap)  # (4, n_cilia, n)
        switched = np.any(wall[1:] != wall[:-1], axis=(0, 2))  # a cilium whose contact set changes
        return ~(np.any(wall, axis=0) | self.kinks(x) | switched[:, None])


class FixedSteps:
    """``n_steps`` steps of ``dt`` [s], the model's own step (its scheme's ``dt``)."""

    def __init__(self, dt: float, n_steps: int) -> None:
        self.dt, self.n_steps = dt, n_steps
        self.rejected = 0

    def finished(self, step: int, t: float) -> bool:
        return step >= self.n_steps

    def step(self, model, state: BeamState):
        return model.step(state)

    def arrays(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, data, state: BeamState) -> None:
        pass


class AdaptiveSteps:
    """BDF2 steps whose size follows :class:`ErrorEstimate`, in units of ``L / t_beat``,
    against ``tolerance``.

    The step size is a continuous function of the estimate, so that round-off in the
    estimate moves the steps by round-off, not by a different sequence of decisions:

    * after an accepted step with an estimate ``err``, the next step is ``dt min(GROWTH,
      SAFETY (tol / err)^(1/2))`` (``err ~ dt^2``), within ``[dt_min, dt_max]``, and
      growing only where the estimate covered at least one node (an estimate that sees
      none, a cilium lying on the wall or peeling off it, is no ground for growth);
    * a step is redone only where ``err > REJECT tol``, at ``dt max(SHRINK, SAFETY (tol /
      err)^(1/2))``, at least ``dt_min``;
    * the estimate leaves out the cilia whose contact set changes within its window of four
      states (:class:`ErrorEstimate`), and grows the step only where it sees at least one
      node;
    * no step exceeds ``MAX_RATIO`` times the one before (variable-step BDF2 is zero-stable
      below ``1 + sqrt 2``), and there are no sliver steps before a landing.

    ``estimate``: the :class:`ErrorEstimate`; ``dt`` the first step, ``dt_min``, ``dt_max``
    [s]; ``beat`` [s]: the beat period, whose boundaries the steps land on, as on the end
    ``t_end`` [s]. Output times do not steer the steps: snapshots are interpolated between
    accepted steps (:mod:`magcilia.simulation`).
    """

    def __init__(self, estimate: ErrorEstimate, tolerance: float, dt: float, dt_min: float, dt_max: float,
                 beat: float, t_end: float) -> None:
        self.estimate = estimate
        self.tol, self.dt_min, self.dt_max = tolerance, dt_min, dt_max
        self.dt = min(dt, dt_max)
        self.beat, self.t_end = beat, t_end
        self.history: list[BeamState] = []  # the last three accepted states, for the error estimate
        self.rejected = 0

    def finished(self, step: int, t: float) -> bool:
        return t >= self.t_end * (1.0 - 1e-12)

    def arrays(self) -> dict[str, np.ndarray]:
        """What a checkpoint needs to continue exactly: the next dt, the history, and the
        steps rejected so far."""
        h = self.history
        return dict(adaptive_dt=np.float64(self.dt), adaptive_rejected=np.int64(self.rejected),
                    history_t=np.array([s.t for s in h]), history_q=np.array([s.q for s in h]),
                    history_v=np.array([s.v for s in h]), history_a=np.array([s.a for s in h]))

    def restore(self, data, state: BeamState) -> None:
        """Continue from :meth:`arrays` saved with ``state`` (the last state of the history)."""
        self.dt = float(data["adaptive_dt"])
        self.rejected = int(data["adaptive_rejected"])
        h = [BeamState(q, v, a, float(t)) for t, q, v, a in
             zip(data["history_t"], data["history_q"], data["history_v"], data["history_a"])]
        self.history = [*h[:-1], state]

    def _landing(self, t: float) -> float:
        """The next beat boundary or the end after ``t``."""
        k = np.floor(t / self.beat * (1.0 + 1e-12)) + 1.0
        return min(k * self.beat, self.t_end)

    def _next_step(self, state: BeamState, landing: float) -> float:
        """The step from ``state``: :attr:`dt`, at most ``MAX_RATIO`` times the step before,
        and the rest to ``landing`` in one or two even steps where it is shorter."""
        dt = self.dt
        if state.previous is not None:
            dt = min(dt, MAX_RATIO * (state.t - state.previous.t))
        remaining = landing - state.t
        return remaining if dt >= remaining else min(dt, 0.5 * remaining)

    def step(self, model, state: BeamState):
        if not self.history or self.history[-1] is not state:
            self.history = [state]
        landing = self._landing(state.t)
        est = self.estimate
        while True:
            dt = self._next_step(state, landing)
            new, output = model.step(state, dt)
            if len(self.history) < 3 or state.previous is None:
                self.history = [*self.history, new]
                return new, output
            errors, seen = est.local_errors(self.history, new)
            err = float(np.max(errors))
            factor = SAFETY * np.sqrt(self.tol / max(err, 1e-300))
            if err > REJECT * self.tol and dt > self.dt_min:
                self.rejected += 1
                self.dt = max(dt * max(SHRINK, factor), self.dt_min)
                continue
            if factor > 1.0 and not np.any(seen):  # an estimate that sees no node: no ground for growth
                factor = 1.0
            proposal = float(np.clip(dt * min(GROWTH, factor), self.dt_min, self.dt_max))
            # a step cut short by a landing says how large the next may be, not how small
            self.dt = proposal if dt >= self.dt else min(self.dt, max(proposal, dt))
            self.history = [*self.history[-2:], new]
            return new, output


def time_stepper(case, kinks: Callable[[NDArray], NDArray]) -> FixedSteps | AdaptiveSteps:
    """The stepper of a :class:`~magcilia.config.Case` (``numerics.adaptive``) for a model whose
    fluid method gives the kinked nodes of paths ``kinks`` (:class:`ErrorEstimate`)."""
    nm, t_end = case.numerics, case.run.most_beats * case.beat_period
    if not nm.adaptive:
        return FixedSteps(nm.dt, case.n_steps)
    estimate = ErrorEstimate(kinks, nm.contact_gap, case.geometry.length / case.beat_period)
    return AdaptiveSteps(estimate, nm.tolerance, nm.dt, nm.dt_min, nm.dt_max, case.beat_period, t_end)
