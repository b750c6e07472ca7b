"""Time stepping of the coupled model: fixed steps, or adaptive steps from a local error
estimate, in one place.

A stepper advances a model (anything with ``step(state, dt) -> (state, output)``, such as
:class:`magcilia.coupling.CoupledStep`) and says when the run is complete:

* :class:`FixedSteps` -- ``n_steps`` steps of ``dt``;
* :class:`AdaptiveSteps` -- the step size controlled by :class:`ErrorEstimate`, the leading
  local error of the Newmark velocity update; steps land on every beat boundary (the
  cycle integrals need no interpolation) and on the end time; output times do not steer
  them (snapshots are interpolated between steps, :mod:`magcilia.simulation`).

Both save and restore what they need to continue exactly (:meth:`arrays`,
:meth:`restore`), so that a resumed run repeats the same steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .beam import BeamState
from .coupling import on_wall

#: Step-size control: a safety factor, the largest growth and the least growth worth a
#: change of the step (each change restarts the window of equal steps the estimate needs).
SAFETY, GROWTH, MIN_GROWTH = 0.8, 2.0, 1.25
#: The accepted steps at one dt before its estimate counts (at least two: the window of
#: four equal states is then full). Waiting longer, past the transient that a change of dt
#: excites, takes fewer steps but lets the periodic net flow drift by 1-2 %.
SETTLE = 2
#: The factor on dt after a step with a contact switch (not below the first step, and
#: never raising dt). The estimate cannot see across a switch; while nodes land on and
#: leave the wall every few steps it sees nothing, and a dt kept through that runs the
#: first beat from rest with its net flow 15 % low.
CONTACT_CUT = 0.5

class ErrorEstimate:
    """The leading local error of the Newmark velocity update, per translational DOF of the
    free nodes, relative to ``velocity_scale`` ``U`` [m/s]::

        err = |gamma - 1/2| dt^2 |d^3 x / dt^3| / U,

    second order in dt, with the third time derivative of the node positions from the
    third divided difference of four states at equal steps. Positions, not accelerations:
    wall contact constrains positions, and under the trapezoidal position update the
    velocities of the nodes on and near the wall ring with period two, an oscillation that
    does not shrink with dt; the positions, ``x_{n+1} - x_n = dt (v_n + v_{n+1}) / 2``, do
    not carry it. ``kinks``: the fluid method's kinked nodes of paths
    (:meth:`~magcilia.coupling.solve.FluidMethod.kinked_nodes`); ``gap`` [m]: the wall
    contact's.
    """

    def __init__(self, kinks: Callable[[NDArray], NDArray], gap: float, gamma: float, velocity_scale: float) -> None:
        self.kinks, self.gap, self.gamma, self.velocity_scale = kinks, gap, gamma, velocity_scale

    def local_errors(self, history: Sequence[BeamState], new: BeamState) -> NDArray:
        """The estimate (n_cilia, n_free nodes, 2) of the step to ``new`` from the last three
        accepted states ``history`` (oldest first, at equal steps). Zero for the nodes on
        the wall in any of the four states (a node landing on or leaving the wall has a
        velocity jump that the constraint makes exact, not a truncation error), and for a
        node whose path crosses a kink of the fluid method's mobility (with the point
        collocation, an isolated crossing of a fluid element edge, with its neighbours on
        the beam: :meth:`~magcilia.fluid.PointMobility.kinked_nodes`)."""
        t, x = self._window(history, new)
        d1 = np.diff(x, axis=0) / np.diff(t)[:, None, None, None]
        d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])[:, None, None, None]
        jerk = 6.0 * (d2[1] - d2[0]) / (t[3] - t[0])
        dt = t[3] - t[2]
        err = abs(self.gamma - 0.5) * dt**2 * np.abs(jerk) / self.velocity_scale
        err[~self._estimated(x)] = 0.0
        return err

    def estimated_nodes(self, history: Sequence[BeamState], new: BeamState) -> NDArray:
        """Mask (n_cilia, n_free nodes) of the nodes that :meth:`local_errors` estimates over
        the window ``history`` + ``new``: off the wall in all four states and not at a
        kink of the mobility. A cilium with none of them is not seen by the estimate at all."""
        return self._estimated(self._window(history, new)[1])

    @staticmethod
    def _window(history: Sequence[BeamState], new: BeamState) -> tuple[NDArray, NDArray]:
        """Times (4,) [s] and free-node positions (4, n_cilia, n_free nodes, 2) [m] of the window."""
        states = [*history, new]
        if len(states) != 4:
            raise ValueError(f"the error estimate needs four states, got {len(states)}")
        return np.array([s.t for s in states]), np.stack([s.q[:, 1:, :2] for s in states])

    def _estimated(self, x: NDArray) -> NDArray:
        return ~(np.any(on_wall(x[..., 1], self.gap), axis=0) | self.kinks(x))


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
    """Adaptive step size from :class:`ErrorEstimate`, in units of ``L / t_beat``, compared
    with ``tolerance``.

    The four states of the estimate must lie at equal steps with no contact switch between
    them: a change of dt moves the first-order velocity error of the scheme (and a node
    landing on or leaving the wall moves every node's velocity) at once, a kink in the
    paths that a divided difference across it reads as a large error. So:

    * the first :data:`SETTLE` steps after a change of dt, a contact switch or a start are
      taken without an estimate (the third step's estimate covers them);
    * a step above ``tolerance`` is redone with ``dt <- dt max(0.2, SAFETY (tol /
      err)^(1/2))``, at least ``dt_min``; a step with a contact switch is accepted at any
      estimate (the jump is the constraint, not an error), and the next dt is
      ``CONTACT_CUT dt``, but not below the first step ``dt`` (a dt already below it is
      kept): no estimate sees across the switch;
    * after an accepted step dt grows to ``dt min(GROWTH, SAFETY (tol / err)^(1/2))`` (at
      most ``dt_max``) only where that is at least ``MIN_GROWTH``, and only where the
      estimate covered at least one node of every cilium (an estimate that sees none of a
      cilium, all on the wall, is no ground for growth), so that dt changes seldom.

    ``estimate``: the :class:`ErrorEstimate`; ``dt`` the first step, ``dt_min``, ``dt_max``
    [s]; ``beat`` [s]: the beat period, whose boundaries the steps land on, as on the
    the end ``t_end`` [s]. Output times do not steer the steps: snapshots are interpolated
    between accepted steps (:mod:`magcilia.simulation`).
    """

    def __init__(self, estimate: ErrorEstimate, tolerance: float, dt: float, dt_min: float, dt_max: float,
                 beat: float, t_end: float) -> None:
        self.estimate = estimate
        self.tol, self.dt_min, self.dt_max = tolerance, dt_min, dt_max
        self.dt = self.dt_floor = min(dt, dt_max)
        self.beat, self.t_end = beat, t_end
        self.history: list[BeamState] = []  # the last three accepted states, for the error estimate
        self.steady = 0  # accepted steps since the last change of dt or contact switch
        self.rejected = 0

    def finished(self, step: int, t: float) -> bool:
        return t >= self.t_end * (1.0 - 1e-12)

    def arrays(self) -> dict[str, np.ndarray]:
        """What a checkpoint needs to continue exactly: the next dt and the history."""
        h = self.history
        return dict(adaptive_dt=np.float64(self.dt), history_t=np.array([s.t for s in h]),
                    history_q=np.array([s.q for s in h]), history_v=np.array([s.v for s in h]),
                    history_a=np.array([s.a for s in h]), steady=self.steady)

    def restore(self, data, state: BeamState) -> None:
        """Continue from :meth:`arrays` saved with ``state`` (the last state of the history)."""
        self.dt = float(data["adaptive_dt"])
        h = [BeamState(q, v, a, float(t)) for t, q, v, a in
             zip(data["history_t"], data["history_q"], data["history_v"], data["history_a"])]
        self.history = [*h[:-1], state]
        self.steady = int(data["steady"])

    def _landing(self, t: float) -> float:
        """The next beat boundary or the end after ``t``."""
        k = np.floor(t / self.beat * (1.0 + 1e-12)) + 1.0
        return min(k * self.beat, self.t_end)

    def step(self, model, state: BeamState):
        if not self.history or self.history[-1] is not state:
            self.history, self.steady = [state], 0
        landing = self._landing(state.t)
        est = self.estimate
        while True:
            remaining = landing - state.t
            # no sliver steps before a landing: take it in one or two even steps
            dt = remaining if self.dt >= remaining else min(self.dt, 0.5 * remaining)
            new, output = model.step(state, dt)
            settled = dt == self.dt and self.steady >= SETTLE
            err = float(np.max(est.local_errors(self.history, new))) if settled else 0.0
            switched = bool(np.any(on_wall(state.q[:, 1:, 1], est.gap) != on_wall(new.q[:, 1:, 1], est.gap)))
            factor = SAFETY * np.sqrt(self.tol / max(err, 1e-300))
            if err > self.tol and dt > self.dt_min and not switched:
                self.rejected += 1
                self.dt = max(dt * max(0.2, factor), self.dt_min)
                self.history, self.steady = [state], 0
                continue
            if switched or dt != self.dt:  # a kink in the paths, or a step cut short by a landing
                if switched:  # unseen by the estimate: fall back towards the first step, never up
                    self.dt = min(self.dt, max(CONTACT_CUT * self.dt, self.dt_floor))
                self.history, self.steady = [new], 0
            elif settled and factor >= MIN_GROWTH and self.dt < self.dt_max and self._sees_all(new):
                self.dt = min(dt * min(GROWTH, factor), self.dt_max)
                self.history, self.steady = [new], 0
            else:
                self.history, self.steady = [*self.history[-2:], new], self.steady + 1
            return new, output

    def _sees_all(self, new: BeamState) -> bool:
        """Whether the estimate of the step to ``new`` covers at least one node of every cilium."""
        return bool(np.all(np.any(self.estimate.estimated_nodes(self.history, new), axis=1)))


def time_stepper(case, kinks: Callable[[NDArray], NDArray]) -> FixedSteps | AdaptiveSteps:
    """The stepper of a :class:`~magcilia.config.Case` (``numerics.adaptive``) for a model whose
    fluid method gives the kinked nodes of paths ``kinks`` (:class:`ErrorEstimate`)."""
    nm, t_end = case.numerics, case.run.most_beats * case.beat_period
    if not nm.adaptive:
        return FixedSteps(nm.dt, case.n_steps)
    estimate = ErrorEstimate(kinks, nm.contact_gap, nm.gamma, case.geometry.length / case.beat_period)
    return AdaptiveSteps(estimate, nm.tolerance, nm.dt, nm.dt_min, nm.dt_max, case.beat_period, t_end)
