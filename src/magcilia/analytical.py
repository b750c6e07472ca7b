"""Analytic reference solutions the solver is tested and validated against.

Shipped with the package (as PyElastica ships ``systems/analytical.py``) so that users
can run the same checks on their own builds. Every function is in SI units, per unit
depth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# --- Stokes flow in the periodic channel -------------------------------------------------


def poiseuille_velocity(y: ArrayLike, height: float, viscosity: float, gradient: float, top: str = "no-slip"):
    """Plane Poiseuille ``u_x(y)`` [m/s] for a mean pressure gradient ``G = -dp/dx`` [Pa/m].

    no-slip top: ``u = G y (H - y) / (2 mu)``; free-slip top: ``u = G y (2H - y) / (2 mu)``.
    """
    y = np.asarray(y, dtype=float)
    if top == "no-slip":
        return gradient * y * (height - y) / (2.0 * viscosity)
    return gradient * y * (2.0 * height - y) / (2.0 * viscosity)


def point_force_flux_weights(points: ArrayLike, width: float, height: float, viscosity: float) -> NDArray:
    """The flux [m^2/s] per point force [N/m] at ``points`` (k, 2) [m] in a periodic channel
    between two no-slip walls, for the forces flattened (2k,): ``y_k (H - y_k) / (2 mu W)``
    on the x-components, 0 on the y-components (:func:`point_force_flux`)."""
    y = np.asarray(points, dtype=float)[:, 1]
    w = np.zeros(2 * y.size)
    w[0::2] = y * (height - y) / (2.0 * viscosity * width)
    return w


def point_force_flux(points: ArrayLike, forces: ArrayLike, width: float, height: float, viscosity: float) -> float:
    """Flux [m^2/s] of point forces in a periodic channel between two no-slip walls.

    Reciprocal theorem with the Poiseuille field of a unit body force:
    ``q = sum_k F_x,k y_k (H - y_k) / (2 mu W)``.
    """
    f = np.asarray(forces, dtype=float).reshape(-1)
    return float(point_force_flux_weights(points, width, height, viscosity) @ f)


class ManufacturedStokes:
    """A smooth periodic, wall-bounded Stokes solution with its body force.

    Stream function ``psi = sin(k x) f(y)``, ``f = y^2 (H - y)^2``, ``k = 2 pi / W``:
    ``u = sin(kx) f'``, ``v = -k cos(kx) f``, ``p = cos(kx) (y - H/2)`` (zero mean), and
    ``b = -mu lap u + grad p``. No slip at both walls, periodic in x, divergence-free.
    """

    def __init__(self, width: float, height: float, viscosity: float) -> None:
        self.W, self.H, self.mu = width, height, viscosity
        self.k = 2.0 * np.pi / width

    def _f(self, y: NDArray, order: int) -> NDArray:
        H = self.H
        return [
            y**2 * (H - y) ** 2,
            2 * H**2 * y - 6 * H * y**2 + 4 * y**3,
            2 * H**2 - 12 * H * y + 12 * y**2,
            -12 * H + 24 * y,
        ][order]

    def velocity(self, x: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
        k = self.k
        return np.sin(k * x) * self._f(y, 1), -k * np.cos(k * x) * self._f(y, 0)

    def pressure(self, x: NDArray, y: NDArray) -> NDArray:
        return np.cos(self.k * x) * (y - 0.5 * self.H)

    def body_force(self, x: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
        k, mu, f = self.k, self.mu, self._f
        bx = np.sin(k * x) * (mu * (k**2 * f(y, 1) - f(y, 3)) - k * (y - 0.5 * self.H))
        by = np.cos(k * x) * (mu * (k * f(y, 2) - k**3 * f(y, 0)) + 1.0)
        return bx, by


# --- beams -------------------------------------------------------------------------------


def end_couple_arc(turning_angle: float, length: float) -> tuple[float, float]:
    """Tip displacement of a straight cantilever bent by an end couple into a circular arc.

    With ``t = M L / EI`` the tip turns by ``t`` and moves by
    ``u = L (sin t / t - 1)``, ``v = (L / t)(1 - cos t)`` (along and across the rest axis).
    """
    t = float(turning_angle)
    return length * (np.sin(t) / t - 1.0), (length / t) * (1.0 - np.cos(t))


CANTILEVER_ROOTS = (1.8751040687, 4.6940911330, 7.8547574382, 10.9955407349)


def cantilever_frequencies(geometry, n_modes: int = 3) -> NDArray:
    """Bending natural angular frequencies [rad/s] of a uniform clamped-free beam,
    ``omega_n = (beta_n L)^2 sqrt(E I / (rho A L^4))`` with ``A = h``, ``I = h^3/12`` per unit depth."""
    h = geometry.h0
    EI = geometry.youngs_modulus * h**3 / 12.0
    rhoA = geometry.density * h
    roots = np.asarray(CANTILEVER_ROOTS[:n_modes])
    return roots**2 * np.sqrt(EI / (rhoA * geometry.length**4))


# --- magnetics ---------------------------------------------------------------------------


def straight_strip_couple(b0: float, chi_par: float, chi_perp: float, psi: ArrayLike) -> NDArray:
    """Couple per unit volume [N/m^2] on a straight strip at angle ``psi`` to the field:
    ``(B0^2 / 2 mu0) (chi'_par - chi'_perp) sin 2 psi`` (chi' the demagnetised values)."""
    from .constants import MU0

    return b0**2 / (2 * MU0) * (chi_par - chi_perp) * np.sin(2 * np.asarray(psi))
