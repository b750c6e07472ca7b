"""Applied magnetic field protocols: the field B [T] at time t [s] at each cilium.

Each protocol is a frozen object with ``n_cilia`` and ``__call__(t) -> (n_cilia, 2)``.
The field is uniform over each cilium, so there are no gradient forces.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._validate import non_negative, positive, positive_int


@dataclass(frozen=True)
class RotatingField:
    """Counter-clockwise rotating field ``B_i = B0 (cos(w t - phi_i), sin(w t - phi_i))``.

    ``amplitude`` B0 [T], ``period`` t_ref [s] (``w = 2 pi / t_ref``), ``phases`` phi_i [rad].
    """

    amplitude: float
    period: float
    phases: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        non_negative("amplitude (B0)", self.amplitude)
        positive("period (t_ref)", self.period)
        if len(self.phases) < 1:
            raise ValueError("phases must hold one phase per cilium (at least one)")

    @classmethod
    def metachronal(cls, amplitude: float, period: float, n_cilia: int, phase_difference: float) -> RotatingField:
        """Phases ``phi_i = i * phase_difference``, i = 0 .. n_cilia - 1."""
        positive_int("n_cilia", n_cilia)
        return cls(amplitude, period, tuple(float(i * phase_difference) for i in range(n_cilia)))

    @property
    def n_cilia(self) -> int:
        return len(self.phases)

    @property
    def angular_frequency(self) -> float:
        return 2.0 * np.pi / self.period

    def angle(self, t: float) -> NDArray:
        """Field direction at each cilium (n_cilia,) [rad]."""
        return self.angular_frequency * t - np.asarray(self.phases)

    def __call__(self, t: float) -> NDArray:
        """``B0 (cos a_i, sin a_i)`` (n_cilia, 2) [T], ``a_i`` the :meth:`angle` at ``t`` [s]."""
        a = self.angle(t)
        out = np.empty((a.size, 2))
        np.cos(a, out=out[:, 0])
        np.sin(a, out=out[:, 1])
        out *= self.amplitude
        return out


@dataclass(frozen=True)
class UniformField:
    """A static field of strength ``amplitude`` [T] at ``angle`` [rad] from +x, on every cilium."""

    amplitude: float
    angle: float = 0.0
    n_cilia: int = 1

    def __post_init__(self) -> None:
        non_negative("amplitude", self.amplitude)
        positive_int("n_cilia", self.n_cilia)

    def __call__(self, t: float) -> NDArray:
        b = self.amplitude * np.array([np.cos(self.angle), np.sin(self.angle)])
        return np.tile(b, (self.n_cilia, 1))


@dataclass(frozen=True)
class FunctionField:
    """Any user protocol: ``function(t, i) -> (Bx, By)`` [T] for cilium ``i``."""

    function: Callable[[float, int], tuple[float, float]] = field(repr=False)
    n_cilia: int = 1

    def __post_init__(self) -> None:
        positive_int("n_cilia", self.n_cilia)

    def __call__(self, t: float) -> NDArray:
        out = np.array([self.function(t, i) for i in range(self.n_cilia)], dtype=float)
        if out.shape != (self.n_cilia, 2) or not np.all(np.isfinite(out)):
            raise ValueError("the field function must return two finite numbers (Bx, By) per cilium")
        return out
