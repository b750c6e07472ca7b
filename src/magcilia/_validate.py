"""Argument checks shared by the physics modules.

Every check raises :class:`ValueError` whose message names the argument and the
allowed range, so that bad input is refused before any work starts. Nothing is
silently clipped.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def positive(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite and > 0, else raise naming ``name``."""
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def non_negative(name: str, value: float) -> float:
    """Return ``value`` as float if it is finite and >= 0, else raise naming ``name``."""
    v = float(value)
    if not np.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def positive_int(name: str, value: int, minimum: int = 1) -> int:
    """Return ``value`` if it is an integer >= ``minimum``, else raise naming ``name``."""
    if isinstance(value, bool) or int(value) != value or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def in_range(name: str, value: float, low: float, high: float) -> float:
    """Return ``value`` if ``low <= value <= high``, else raise naming ``name`` and the range."""
    v = float(value)
    if not np.isfinite(v) or not (low <= v <= high):
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value!r}")
    return v


def choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming ``name``."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def vectors2d(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a finite float array of shape (k, 2), else raise naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (k, 2), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must contain only finite numbers")
    return arr


def first_outside(values: NDArray, low: float, high: float) -> int:
    """Index of the first entry of ``values`` (1-D) not in ``[low, high]`` (NaN included), or
    -1 if there is none."""
    outside = ~((values >= low) & (values <= high))
    return int(np.argmax(outside)) if outside.any() else -1
