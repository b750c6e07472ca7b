"""The periodic unit cell from the phase difference, and the metachronal wave.

The field at cilium i lags by ``phi_i = i dphi`` with ``dphi = 2 pi / n``, ``n = p / q``.
The magnetic couple goes like ``sin(2 w t - 2 phi_i)``, so the cell must hold a whole
period of ``2 dphi``: ``W = p a`` cilia pitches, or ``p a / 2`` when ``p`` is even (with
``p / q`` in lowest terms). ``dphi = 0`` or ``pi`` (all cilia beating in phase) needs
one cilium per cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ._validate import positive


@dataclass(frozen=True)
class UnitCell:
    """``n_cilia`` cilia of pitch ``spacing`` [m] in a cell of ``width`` [m]; phase difference
    ``phase_difference`` [rad] between neighbours (of the field)."""

    n_cilia: int
    spacing: float
    phase_difference: float

    @property
    def width(self) -> float:
        return self.n_cilia * self.spacing

    @property
    def phases(self) -> tuple[float, ...]:
        return tuple(i * self.phase_difference for i in range(self.n_cilia))


def parse_phase_ratio(text: str) -> Fraction:
    """``"p/q"`` (or an integer ``"p"``) as a reduced fraction ``n = p / q``; ``n > 2`` required."""
    try:
        n = Fraction(text.strip())
    except (ValueError, ZeroDivisionError) as err:
        raise ValueError(
            f"field.phase must be 'in-phase', an angle in radians or 'p/q' with integers, got {text!r}"
        ) from err
    if n <= 2:
        raise ValueError(f"field.phase n = p/q must be > 2 (0 < dphi < pi), got n = {n}")
    return n


def unit_cell_from_ratio(n: Fraction, spacing: float) -> UnitCell:
    """Cell for ``n = p / q``: ``dphi = 2 pi q / p``; ``W = p a``, or ``p a / 2`` for even p."""
    positive("spacing", spacing)
    p, q = n.numerator, n.denominator
    cilia = p // 2 if p % 2 == 0 else p
    return UnitCell(cilia, spacing, 2.0 * np.pi * q / p)


def unit_cell_from_angle(phase_difference: float, spacing: float, max_cilia: int = 64) -> UnitCell:
    """Cell for a phase difference given as an angle [rad] in [0, pi]: 0 and pi give one
    cilium; otherwise the angle must be a rational multiple ``2 pi q / p`` of the turn
    (to 1e-9) with a cell of at most ``max_cilia`` cilia."""
    positive("spacing", spacing)
    d = float(phase_difference)
    if not 0.0 <= d <= np.pi:
        raise ValueError(f"field.phase as an angle must lie in [0, pi] radians, got {d!r}")
    if d < 1e-12 or abs(d - np.pi) < 1e-12:
        return UnitCell(1, spacing, d)
    n = Fraction(2.0 * np.pi / d).limit_denominator(max_cilia)
    if abs(2 * np.pi * n.denominator / n.numerator - d) > 1e-9 or n <= 2:
        nearest = _nearest_ratio(d, max_cilia)
        hint = "" if nearest is None else (f"; the nearest is '{nearest.numerator}/{nearest.denominator}' "
                                           f"({2 * np.pi / nearest:.6f} rad)")
        raise ValueError(
            f"field.phase = {d!r} rad is not 2 pi q / p to 1e-9 with a cell of at most {max_cilia} cilia: give it as "
            f"'p/q'{hint}"
        )
    return unit_cell_from_ratio(n, spacing)


def _nearest_ratio(phase_difference: float, max_cilia: int) -> Fraction | None:
    """The ratio ``n = p/q > 2`` whose lag ``2 pi / n`` lies nearest ``phase_difference``
    [rad] among those with a cell of at most ``max_cilia`` cilia (None: none, lag >= pi)."""
    best = None
    for p in range(3, 2 * max_cilia + 1):
        for q in range(1, (p - 1) // 2 + 1):
            n = Fraction(p, q)
            if n.numerator != p or (p // 2 if p % 2 == 0 else p) > max_cilia:
                continue
            if best is None or abs(2 * np.pi / n - phase_difference) < abs(2 * np.pi / best - phase_difference):
                best = n
    return best


def wave_velocity(phase_difference: float, angular_frequency: float) -> tuple[float, str]:
    """Metachronal wave velocity [cilia per second] and type.

    ``+w/dphi`` (antiplectic, AM) for ``0 < dphi < pi/2``; ``-w/(pi - dphi)`` (symplectic,
    SM) for ``pi/2 < dphi < pi``; standing wave at ``pi/2``; in phase at 0 and pi.
    """
    d, w = float(phase_difference), float(angular_frequency)
    if d < 1e-12 or abs(d - np.pi) < 1e-12:
        return 0.0, "in-phase"
    if abs(d - np.pi / 2) < 1e-12:
        return 0.0, "standing"
    if d < np.pi / 2:
        return w / d, "AM"
    return -w / (np.pi - d), "SM"
