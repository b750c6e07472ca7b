"""The periodic unit cell from the phase lags, and the metachronal wave.

The field at cilium i lags by ``phi_i = i dphi`` with ``dphi = 2 pi / n``, ``n = p / q``
(a time shift of the protocol by ``phi_i / w``); a hard-magnetic cilium's remanent
magnetization may also be turned from its axis by ``i dalpha`` (the programmed
magnetization of a carpet). The cell must hold a whole period of the couple's pattern
over the cilia:

* a couple even in ``B`` under a half-period-antisymmetric field (an induced
  magnetization in a rotating, oscillating or elliptical field) goes like ``sin(2 w t -
  2 phi_i)``, so it repeats when ``n_c dphi`` is a multiple of ``pi``: ``W = p a`` cilia
  pitches, or ``p a / 2`` when ``p`` is even (with ``p / q`` in lowest terms), and ``dphi =
  0`` or ``pi`` needs one cilium;
* otherwise (a remanent magnetization, whose couple is linear in ``B``, or a table field
  without that symmetry) ``n_c dphi`` must be a multiple of ``2 pi``: ``W = p a``, and
  ``dphi = pi`` needs two;
* with both lags, the cell holds a whole period of each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ._validate import positive

#: the most cilia a unit cell may hold
MAX_CILIA = 64


@dataclass(frozen=True)
class UnitCell:
    """``n_cilia`` cilia of pitch ``spacing`` [m] in a cell of ``width`` [m]; phase lag
    ``phase_difference`` [rad] of the field between neighbours, and ``magnet_offset`` [rad]
    between the remanent magnetizations of neighbours (0: all alike)."""

    n_cilia: int
    spacing: float
    phase_difference: float
    magnet_offset: float = 0.0

    @property
    def width(self) -> float:
        return self.n_cilia * self.spacing

    @property
    def phases(self) -> tuple[float, ...]:
        return tuple(i * self.phase_difference for i in range(self.n_cilia))

    @property
    def magnet_angles(self) -> tuple[float, ...]:
        """The turn of cilium i's remanent magnetization from cilium 0's, ``i dalpha`` [rad]."""
        return tuple(i * self.magnet_offset for i in range(self.n_cilia))


def parse_phase_ratio(text: str, key: str = "field.phase") -> Fraction:
    """``"p/q"`` (or an integer ``"p"``) as a reduced fraction ``n = p / q``; ``n > 2`` required."""
    try:
        n = Fraction(text.strip())
    except (ValueError, ZeroDivisionError) as err:
        raise ValueError(f"{key} must be 'in-phase', an angle in radians or 'p/q' with integers, got {text!r}") from err
    if n <= 2:
        raise ValueError(f"{key} n = p/q must be > 2 (0 < dphi < pi), got n = {n}")
    return n


def turn_fraction(phase: str | float, key: str = "field.phase", max_cilia: int = MAX_CILIA) -> Fraction:
    """A phase lag as the exact fraction of a turn it is, ``dphi / (2 pi)`` in ``[0, 1/2]``:
    ``"in-phase"`` 0, ``"p/q"`` ``q / p``, an angle in radians the ``q / p`` it equals to
    1e-9 with a cell of at most ``max_cilia`` cilia (``ValueError`` naming ``key`` and the
    nearest ``"p/q"`` otherwise)."""
    if isinstance(phase, str):
        return Fraction(0) if phase.strip() == "in-phase" else 1 / parse_phase_ratio(phase, key)
    d = float(phase)
    if not 0.0 <= d <= np.pi:
        raise ValueError(f"{key} as an angle must lie in [0, pi] radians, got {d!r}")
    if d < 1e-12:
        return Fraction(0)
    if abs(d - np.pi) < 1e-12:
        return Fraction(1, 2)
    n = Fraction(2.0 * np.pi / d).limit_denominator(max_cilia)
    if abs(2 * np.pi * n.denominator / n.numerator - d) > 1e-9 or n <= 2:
        nearest = _nearest_ratio(d, max_cilia)
        hint = "" if nearest is None else (f"; the nearest is '{nearest.numerator}/{nearest.denominator}' "
                                           f"({2 * np.pi / nearest:.6f} rad)")
        raise ValueError(
            f"{key} = {d!r} rad is not 2 pi q / p to 1e-9 with a cell of at most {max_cilia} cilia: give it as "
            f"'p/q'{hint}"
        )
    return 1 / n


def cell_cilia(field_turn: Fraction, magnet_turn: Fraction = Fraction(0), even_couple: bool = True) -> int:
    """The fewest cilia ``n_c`` over which both lag patterns repeat (module docstring):
    ``n_c field_turn`` a whole number of turns, or of half turns where ``even_couple``, and
    ``n_c magnet_turn`` a whole number of turns."""
    field = (2 * field_turn if even_couple else field_turn).denominator
    return field * magnet_turn.denominator // math.gcd(field, magnet_turn.denominator)


def unit_cell(field_turn: Fraction, spacing: float, magnet_turn: Fraction = Fraction(0), even_couple: bool = True,
              max_cilia: int | None = None) -> UnitCell:
    """The cell of the lags ``field_turn`` and ``magnet_turn`` (fractions of a turn,
    :func:`turn_fraction`) at pitch ``spacing`` [m]; ``ValueError`` beyond ``max_cilia``
    (None: any; a lag given as ``"p/q"`` may ask for a large cell, which the run's cost
    check then weighs)."""
    positive("spacing", spacing)
    n = cell_cilia(field_turn, magnet_turn, even_couple)
    if max_cilia is not None and n > max_cilia:
        raise ValueError(f"field.phase and material.remanent_phase together need a cell of {n} cilia, more than "
                         f"{max_cilia}: choose lags whose cells are shorter")
    return UnitCell(n, spacing, float(2.0 * np.pi * field_turn), float(2.0 * np.pi * magnet_turn))


def unit_cell_from_ratio(n: Fraction, spacing: float) -> UnitCell:
    """Cell for ``n = p / q`` of a couple even in B: ``dphi = 2 pi q / p``; ``W = p a``, or ``p a / 2`` for even p."""
    return unit_cell(1 / n, spacing)


def unit_cell_from_angle(phase_difference: float, spacing: float, max_cilia: int = MAX_CILIA) -> UnitCell:
    """Cell for a phase difference given as an angle [rad] in [0, pi], of a couple even in B:
    0 and pi give one cilium; otherwise the angle must be a rational multiple ``2 pi q / p``
    of the turn (to 1e-9) with a cell of at most ``max_cilia`` cilia."""
    return unit_cell(turn_fraction(phase_difference, max_cilia=max_cilia), spacing, max_cilia=max_cilia)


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


def wave_velocity(phase_difference: float, angular_frequency: float, even_couple: bool = True) -> tuple[float, str]:
    """Metachronal wave velocity [cilia per second] and type, for the couple's lag
    ``phase_difference`` [rad] between neighbours.

    A couple even in B (period ``pi`` in the lag): ``+w/dphi`` (antiplectic, AM, the
    effective stroke of the rotating field's beat being towards -x) for ``0 < dphi <
    pi/2``; ``-w/(pi - dphi)`` (symplectic, SM) for ``pi/2 < dphi < pi``; standing wave at
    ``pi/2``; in phase at 0 and pi. Otherwise (period ``2 pi``): ``+w/dphi`` towards +x
    for ``0 < dphi < pi`` (``"+x"``), ``-w/(2 pi - dphi)`` for ``pi < dphi < 2 pi``
    (``"-x"``), standing at ``pi``, in phase at 0: the AM/SM names need the direction of
    the effective stroke, which such a beat does not fix in advance.
    """
    d, w = float(phase_difference), float(angular_frequency)
    if not even_couple:
        d %= 2 * np.pi
        if d < 1e-12 or abs(d - 2 * np.pi) < 1e-12:
            return 0.0, "in-phase"
        if abs(d - np.pi) < 1e-12:
            return 0.0, "standing"
        return (w / d, "+x") if d < np.pi else (-w / (2 * np.pi - d), "-x")
    if d < 1e-12 or abs(d - np.pi) < 1e-12:
        return 0.0, "in-phase"
    if abs(d - np.pi / 2) < 1e-12:
        return 0.0, "standing"
    if d < np.pi / 2:
        return w / d, "AM"
    return -w / (np.pi - d), "SM"
