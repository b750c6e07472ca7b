"""Observed convergence orders from a sequence of refinements."""

from __future__ import annotations

import numpy as np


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
