"""Applied magnetic field protocols: the field B [T] at time t [s] at each cilium.

Each protocol is a frozen object with ``n_cilia`` and ``__call__(t) -> (n_cilia, 2)``.
The field is uniform over each cilium, so there are no gradient forces.

The periodic protocols (:class:`RotatingField`, :class:`OscillatingField`,
:class:`EllipticalField`, :class:`TableField`) have a period ``t_ref`` and give every
cilium the same waveform shifted in time: cilium ``i`` with phase lag ``phi_i`` [rad]
sees ``B_i(t) = B(t - phi_i t_ref / (2 pi))``. Each says whether ``B(t + t_ref / 2) =
-B(t)`` (:attr:`half_period_antisymmetric`): a couple even in ``B`` (an induced
magnetization's) then repeats every half period, a couple linear in ``B`` (a remanent
magnetization's) only every period.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import non_negative, positive, positive_int


class _PeriodicProtocol:
    """What the periodic protocols share (module docstring): ``period`` t_ref [s] and
    ``phases`` phi_i [rad], one per cilium; an analytic waveform of strength ``amplitude``
    B0 [T] that is antisymmetric over a half period."""

    def _check(self) -> None:
        non_negative("amplitude (B0)", getattr(self, "amplitude", 0.0))
        positive("period (t_ref)", self.period)
        if len(self.phases) < 1 or not np.all(np.isfinite(self.phases)):
            raise ValueError("phases must hold one finite phase per cilium (at least one)")

    @property
    def n_cilia(self) -> int:
        return len(self.phases)

    @property
    def angular_frequency(self) -> float:
        return 2.0 * np.pi / self.period

    def angle(self, t: float) -> NDArray:
        """The protocol's phase at each cilium, ``w t - phi_i`` (n_cilia,) [rad]."""
        return self.angular_frequency * t - np.asarray(self.phases)

    half_period_antisymmetric = True

    @property
    def peak(self) -> float:
        """The largest ``|B|`` over a period [T]."""
        return float(self.amplitude)


@dataclass(frozen=True)
class RotatingField(_PeriodicProtocol):
    """Counter-clockwise rotating field ``B_i = B0 (cos(w t - phi_i), sin(w t - phi_i))``.

    ``amplitude`` B0 [T], ``period`` t_ref [s] (``w = 2 pi / t_ref``), ``phases`` phi_i [rad].
    """

    amplitude: float
    period: float
    phases: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        self._check()

    @classmethod
    def metachronal(cls, amplitude: float, period: float, n_cilia: int, phase_difference: float) -> RotatingField:
        """Phases ``phi_i = i * phase_difference``, i = 0 .. n_cilia - 1."""
        positive_int("n_cilia", n_cilia)
        return cls(amplitude, period, tuple(float(i * phase_difference) for i in range(n_cilia)))

    def __call__(self, t: float) -> NDArray:
        """``B0 (cos a_i, sin a_i)`` (n_cilia, 2) [T], ``a_i`` the :meth:`angle` at ``t`` [s]."""
        a = self.angle(t)
        out = np.empty((a.size, 2))
        np.cos(a, out=out[:, 0])
        np.sin(a, out=out[:, 1])
        out *= self.amplitude
        return out


@dataclass(frozen=True)
class OscillatingField(_PeriodicProtocol):
    """A field along one direction, ``B_i = B0 cos(w t - phi_i) (cos d, sin d)``.

    ``amplitude`` B0 [T], ``period`` t_ref [s], ``direction`` d [rad] from +x, ``phases``
    phi_i [rad] (module docstring)."""

    amplitude: float
    period: float
    direction: float = 0.5 * np.pi
    phases: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        self._check()
        if not np.isfinite(self.direction):
            raise ValueError(f"direction must be a finite angle [rad], got {self.direction!r}")

    def __call__(self, t: float) -> NDArray:
        a = 2.0 * np.pi * t / self.period - np.asarray(self.phases)
        return self.amplitude * np.cos(a)[:, None] * np.array([np.cos(self.direction), np.sin(self.direction)])


@dataclass(frozen=True)
class EllipticalField(_PeriodicProtocol):
    """A field turning on an ellipse, ``B_i = B0 (cos a_i, r sin a_i)``, ``a_i = w t - phi_i``:
    ``r = 1`` the rotating field, ``0 < r < 1`` a flattened one, ``r = 0`` an oscillating
    field along x, ``r < 0`` turning clockwise. ``axis_ratio`` r in [-1, 1]."""

    amplitude: float
    period: float
    axis_ratio: float = 0.5
    phases: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        self._check()
        if not -1.0 <= self.axis_ratio <= 1.0:
            raise ValueError(f"axis_ratio must lie in [-1, 1], got {self.axis_ratio!r}")

    def __call__(self, t: float) -> NDArray:
        a = 2.0 * np.pi * t / self.period - np.asarray(self.phases)
        return self.amplitude * np.stack([np.cos(a), self.axis_ratio * np.sin(a)], axis=1)


@dataclass(frozen=True)
class TableField(_PeriodicProtocol):
    """A measured or designed waveform: ``B(t)`` [T] given at ``times`` [s] (k,) over one
    ``period`` [s] as ``values`` (k, 2), interpolated by a periodic cubic spline (its value
    and first two derivatives continuous across the period's end), each cilium shifted by
    its phase lag (module docstring). The times rise strictly within ``[0, period)``; at
    least 4 of them."""

    times: tuple[float, ...]
    values: tuple[tuple[float, float], ...]
    period: float
    phases: tuple[float, ...] = (0.0,)
    spline: object = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        t, b = np.asarray(self.times, dtype=float), np.asarray(self.values, dtype=float)
        self._check()
        if t.ndim != 1 or t.size < 4 or b.shape != (t.size, 2):
            raise ValueError(f"a field table needs at least 4 rows of t, Bx, By, got times {t.shape}, values "
                             f"{b.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(b))):
            raise ValueError("a field table's times and values must be finite")
        if t[0] < 0.0 or t[-1] >= self.period or np.any(np.diff(t) <= 0.0):
            raise ValueError(f"a field table's times must rise strictly within [0, period) = [0, {self.period}) s")
        closed = CubicSpline(np.append(t, t[0] + self.period), np.vstack([b, b[:1]]), bc_type="periodic")
        object.__setattr__(self, "spline", closed)

    def waveform(self, t: ArrayLike) -> NDArray:
        """``B(t)`` (..., 2) [T] of the table, periodic, without a phase lag."""
        t0 = self.times[0]
        return self.spline(t0 + (np.asarray(t, dtype=float) - t0) % self.period)

    def __call__(self, t: float) -> NDArray:
        return self.waveform(t - np.asarray(self.phases) * self.period / (2.0 * np.pi))

    @property
    def half_period_antisymmetric(self) -> bool:
        """Whether ``B(t + T/2) = -B(t)`` to 1e-9 of the peak (on 257 points of a half period)."""
        t = np.linspace(0.0, 0.5 * self.period, 257)
        return bool(np.max(np.abs(self.waveform(t) + self.waveform(t + 0.5 * self.period))) <= 1e-9 * self.peak)

    @property
    def peak(self) -> float:
        """The largest ``|B|`` of the interpolated waveform [T] (on 2049 points of a period)."""
        return float(np.max(np.linalg.norm(self.waveform(np.linspace(0.0, self.period, 2049)), axis=1)))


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
