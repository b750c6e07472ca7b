"""Observed convergence orders from a sequence of refinements."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def order_from_differences(coarse_difference: float, fine_difference: float, ratio: float = 2.0) -> float:
    """``log(d_coarse / d_fine) / log(ratio)`` for differences between successive levels
    refined by ``ratio`` (``d ~ h^p``)."""
    return float(np.log(abs(coarse_difference) / abs(fine_difference)) / np.log(ratio))


def observed_order(coarse: float, medium: float, fine: float, ratio: float = 2.0) -> float:
    """Order from three values refined by ``ratio``: ``log(|c - m| / |m - f|) / log(ratio)``."""
    return order_from_differences(coarse - medium, medium - fine, ratio)


def observed_order_uneven(e: tuple[float, float, float], n: tuple[float, float, float]) -> float | None:
    """Order ``p`` from values ``e`` at resolutions ``n`` (coarse to fine) with ``e_i = e* + C n_i^-p``:
    the root of ``(e0 - e1) / (e1 - e2) = (n0^-p - n1^-p) / (n1^-p - n2^-p)``; ``None`` when the
    sequence is not monotone (no such p)."""
    from scipy.optimize import brentq

    r = (e[0] - e[1]) / (e[1] - e[2])
    if not np.isfinite(r) or r <= 0:
        return None

    def f(p):
        return (n[0] ** -p - n[1] ** -p) / (n[1] ** -p - n[2] ** -p) - r

    try:
        return float(brentq(f, 0.05, 8.0))
    except ValueError:
        return None


@dataclass(frozen=True)
class Extrapolation:
    """The limit ``h -> 0`` of values ``q(h) = q_inf + C h^p`` from four or more levels.

    ``value``: ``q_inf`` of the least-squares fit with the order free; ``band``: the
    half-width of the interval that ``q_inf`` is estimated to lie in; ``order``: the fitted
    ``p``; ``asymptotic``: whether the levels behave as the fit says (see
    :func:`extrapolate`); ``triple_orders``: the order from each three successive levels
    (``None`` where they are not monotone)."""

    value: float
    band: float
    order: float
    coefficient: float
    asymptotic: bool
    triple_orders: tuple[float | None, ...]

    def relative_error(self, q: float) -> tuple[float, float]:
        """``(|q - q_inf|, |q - q_inf| + band)`` relative to ``|q_inf|``: the estimated error of
        ``q`` and its bound."""
        e = abs(q - self.value) / abs(self.value)
        return e, e + self.band / abs(self.value)

    def at(self, h) -> NDArray:
        """The fitted ``q_inf + C h^p``."""
        return self.value + self.coefficient * np.asarray(h, dtype=float) ** self.order


def extrapolate(h, q, orders: tuple[float, float] = (0.5, 4.0), safety: float = 1.25) -> Extrapolation:
    """Extrapolate ``q`` at mesh sizes ``h`` (any order of the levels, at least four) to ``h = 0``.

    Fits ``q = q_inf + C h^p`` by least squares, the order ``p`` in ``orders`` (for each
    ``p`` the fit is linear in ``q_inf, C``). The band on ``q_inf`` follows Roache's grid
    convergence index: the distance of the finest level ``q_f`` from the limit, times the
    factor of safety less one, plus twice the residual standard deviation ``s`` of the fit
    (the scatter of the levels about a smooth trend; four levels leave it one degree of
    freedom):

        band = (F_s - 1) |q_f - q_inf| + 2 s,

    with ``F_s = safety`` (1.25) when the levels are asymptotic -- the order inside
    ``orders``, ``s`` below a quarter of ``|q_f - q_inf|`` and the orders of each three
    successive levels within a quarter of the fitted order (no drift, no reversal) -- and
    ``F_s = 3`` otherwise. Levels that are not asymptotic say little about the order, and
    the fitted one can be far too high (the finest levels then lie on the flat part of a
    steep fit): their band also reaches the limit of the fit at the lowest order,
    ``|q_inf(p_min) - q_inf| + 2 s``.
    """
    from scipy.optimize import minimize_scalar

    h, q = np.asarray(h, dtype=float), np.asarray(q, dtype=float)
    if h.size < 4:
        raise ValueError(f"extrapolation needs at least four levels, got {h.size}")
    order = np.argsort(-h)  # coarse to fine
    h, q = h[order], q[order]
    hn = h / h[-1]

    def linear_fit(p: float) -> tuple[float, float, float]:
        A = np.column_stack([np.ones_like(hn), hn**p])
        (q0, c), *_ = np.linalg.lstsq(A, q, rcond=None)
        return float(q0), float(c), float(np.sum((A @ [q0, c] - q) ** 2))

    scan = np.linspace(*orders, 36)
    best = scan[int(np.argmin([linear_fit(x)[2] for x in scan]))]  # then refined near the best
    step = scan[1] - scan[0]
    lo, hi = max(orders[0], best - step), min(orders[1], best + step)
    p = float(minimize_scalar(lambda x: linear_fit(x)[2], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-8}).x)
    q_inf, c, rss = linear_fit(p)
    s = float(np.sqrt(rss / (h.size - 3)))
    distance = abs(q[-1] - q_inf)
    triples = tuple(observed_order_uneven(tuple(q[i:i + 3]), tuple(1.0 / h[i:i + 3])) for i in range(h.size - 2))
    interior = orders[0] + 1e-3 < p < orders[1] - 1e-3
    steady = all(t is not None and abs(t - p) <= 0.25 * p for t in triples)
    asymptotic = bool(interior and steady and s < 0.25 * distance)
    band = ((safety if asymptotic else 3.0) - 1.0) * distance + 2.0 * s
    if not asymptotic:
        band = max(band, abs(linear_fit(orders[0])[0] - q_inf) + 2.0 * s)
    return Extrapolation(q_inf, float(band), p, c / h[-1] ** p, asymptotic, triples)


def fixed_steps_from_rest(model, duration: float, dt: float, start=None) -> tuple[NDArray, float]:
    """The tips (n_cilia, 2) [m] of a coupled model (:class:`~magcilia.coupling.CoupledStep`)
    and its flow ``int q dt`` [m^2] (trapezoidal) after ``duration`` [s] of fixed steps
    ``dt`` [s] from rest (or from the state ``start``): the quantities whose differences
    under halving ``dt`` give the observed order in time of the coupled step. From rest the
    flux at ``t = 0`` is zero; a moving ``start`` has a flux of its own that no step gives,
    taken as ``2 q(dt) - q(2 dt)`` (second order, as the trapezoidal rule: a zero there
    would be an error of ``q dt / 2``, first order in ``dt``)."""
    state = model.initial_state() if start is None else start
    model.contact_set = None
    fluxes = []
    for _ in range(int(round(duration / dt))):
        state, out = model.step(state, dt)
        fluxes.append(out.flux)
    q = np.array(fluxes)
    q0 = 0.0 if start is None else 2.0 * q[0] - q[1]
    return state.q[:, -1, :2].copy(), float(dt * (0.5 * q0 + q[:-1].sum() + 0.5 * q[-1]))
