"""The second-order backward differentiation formula (BDF2) on variable steps, in the
end-of-step velocities, for the same step relation as :mod:`.newmark`.

With the step ``dt = t_{n+1} - t_n`` and the ratio ``w = dt / (t_n - t_{n-1})`` to the step
before, positions and velocities both follow

    y_{n+1} = a1 y_n + a2 y_{n-1} + b dt y'_{n+1},
    a1 = (1 + w)^2 / (1 + 2 w),   a2 = -w^2 / (1 + 2 w),   b = (1 + w) / (1 + 2 w),

(``w = 1``: ``y_{n+1} = (4 y_n - y_{n-1}) / 3 + (2/3) dt y'_{n+1}``), so that

    q_{n+1} = a1 q_n + a2 q_{n-1} + b dt v_{n+1},
    a_{n+1} = (v_{n+1} - a1 v_n - a2 v_{n-1}) / (b dt):

``dq`` is affine in ``v_{n+1}`` with slope ``gain = b dt`` and the acceleration with slope
``mass_factor = 1 / (b dt)``, which is all :func:`~magcilia.beam.step_relation` and the wall
contact need. The first step of a run (no state before, ``w = 0``) is the backward Euler
step. The scheme is A-stable and L-stable (the stiff modes of the beam are damped in one
step, with no Newmark parameters to choose), and zero-stable for ``w < 1 + sqrt 2``.

Second order for the coupled problem needs the geometry of the step at second order too:
the trial configuration ``q*`` is the linear extrapolation ``q_n + w (q_n - q_{n-1})``,
within ``O(dt^2)`` of ``q_{n+1}``, and the step takes its mobility, its magnetic loads and
the tangent stiffness of the beams there (:meth:`BDF2Step.constraint_shape`), where the
reference Newmark step lags them at ``q_n`` (first order whatever ``gamma``).

The local truncation error of the positions is ``C(w) dt^3 q'''`` with
``C(w) = (1 + w)^2 / (6 w (1 + 2 w))`` (2/9 at ``w = 1``), :func:`error_constant`; the
adaptive step estimates it (:class:`magcilia.timestepping.ErrorEstimate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validate import positive
from .newmark import BeamState

#: The largest ratio of one step to the one before that the adaptive step takes, well
#: inside the zero-stability bound ``1 + sqrt 2`` of variable-step BDF2.
MAX_RATIO = 2.0


def coefficients(ratio: float) -> tuple[float, float, float]:
    """``(a1, a2, b)`` of the variable-step BDF2 formula (module docstring) for the step
    ratio ``w`` (0: backward Euler, ``(1, 0, 1)``)."""
    w = ratio
    return (1.0 + w) ** 2 / (1.0 + 2.0 * w), -w * w / (1.0 + 2.0 * w), (1.0 + w) / (1.0 + 2.0 * w)


def error_constant(ratio: float | NDArray) -> float | NDArray:
    """``C(w) = (1 + w)^2 / (6 w (1 + 2 w))``: the local truncation error of a step of the
    variable-step BDF2 formula is ``-C(w) dt^3 y'''`` (the residual of ``y = t^3 / 6``)."""
    w = ratio
    return (1.0 + w) ** 2 / (6.0 * w * (1.0 + 2.0 * w))


@dataclass(frozen=True)
class BDF2:
    """The variable-step BDF2 scheme with a default step ``dt`` [s] (module docstring)."""

    dt: float

    def __post_init__(self) -> None:
        positive("dt", self.dt)

    def for_step(self, state: BeamState, dt: float | None = None) -> BDF2Step:
        """The scheme of one step of ``dt`` [s] (default: :attr:`dt`) from ``state``: BDF2
        from ``state.previous``, backward Euler where there is none."""
        dt = self.dt if dt is None else dt
        previous = state.previous
        if previous is None:
            return BDF2Step(dt, 0.0, state.q, state.v)
        ratio = dt / (state.t - previous.t)
        if not 0.0 < ratio <= 1.0 + np.sqrt(2.0):
            raise ValueError(f"a BDF2 step of {dt:.3e} s after one of {state.t - previous.t:.3e} s has the ratio "
                             f"{ratio:.3g}, outside the zero-stable range (0, 1 + sqrt 2)")
        return BDF2Step(dt, ratio, previous.q, previous.v)


@dataclass(frozen=True)
class BDF2Step:
    """One step of :class:`BDF2`: ``dt`` [s], the ratio ``w`` to the step before, and the
    configuration ``q_prev`` (n_cilia, n_nodes, 3) and velocities ``v_prev`` (n_cilia,
    n_free) of the state before the start (the start's own where ``w = 0``). The methods
    are those the step relation uses of :class:`~magcilia.beam.Newmark`."""

    dt: float
    ratio: float
    q_prev: NDArray
    v_prev: NDArray

    @property
    def _coefficients(self) -> tuple[float, float, float]:
        return coefficients(self.ratio)

    @property
    def gain(self) -> float:
        """``d(q_{n+1})/d(v_{n+1}) = b dt`` [s]."""
        return self._coefficients[2] * self.dt

    @property
    def mass_factor(self) -> float:
        """``d(a_{n+1})/d(v_{n+1}) = 1 / (b dt)`` [1/s]."""
        return 1.0 / self.gain

    def _history(self, q: NDArray, v: NDArray) -> tuple[NDArray, NDArray]:
        """``a1 q_n + a2 q_{n-1}`` on the free DOFs (n_cilia, n_free) and ``a1 v_n + a2 v_{n-1}``."""
        a1, a2, _ = self._coefficients
        nc = q.shape[0]
        return (a1 * q[:, 1:, :].reshape(nc, -1) + a2 * self.q_prev[:, 1:, :].reshape(nc, -1),
                a1 * v + a2 * self.v_prev)

    def end_of_step(self, q: NDArray, v: NDArray, a: NDArray, v_new: NDArray) -> tuple[NDArray, NDArray]:
        """The configuration ``q_{n+1}`` (the clamped node left in place) and the
        acceleration ``a_{n+1}`` of the step from ``q``, ``v`` for ``v_new`` (``a`` unused)."""
        q_base, v_base = self._history(q, v)
        q_new = q.copy()
        q_new[:, 1:, :] = (q_base + self.gain * v_new).reshape(q.shape[0], -1, 3)
        return q_new, (v_new - v_base) * self.mass_factor

    def trial(self, q: NDArray, v: NDArray, a: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The trial of the step: the velocities ``v*`` whose end configuration is the linear
        extrapolation ``q* = q_n + w (q_n - q_{n-1})`` (``q_n`` for the first step), ``q*``
        and ``a(v*)``."""
        q_base, v_base = self._history(q, v)
        q_star = q + self.ratio * (q - self.q_prev)
        v_star = (q_star[:, 1:, :].reshape(q.shape[0], -1) - q_base) / self.gain
        return v_star, q_star, (v_star - v_base) * self.mass_factor

    def constraint_shape(self, state: BeamState, q_star: NDArray) -> NDArray:
        """The shape in which the step takes its mobility and loads: the extrapolated trial
        configuration ``q*``, within ``O(dt^2)`` of the end of the step."""
        return q_star

    def previous_of(self, state: BeamState) -> BeamState:
        """What the state after a step from ``state`` keeps of it: ``state``, without its own
        ``previous``."""
        return BeamState(state.q, state.v, state.a, state.t)
