"""Figures. Plotting reads results (arrays or files); it never runs a simulation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._atomic import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_static_shape(shape, field_strength: float, field_angle: float, length: float, path: str | Path) -> Path:
    """The equilibrium shape with the field direction, axes in units of the cilium length."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    x, y = shape.nodes[:, 0] / length, shape.nodes[:, 1] / length
    ax.plot(x, y, "-", lw=2, color="C0", label="cilium")
    ax.plot(x[-1:], y[-1:], "o", color="C0")
    ax.annotate(
        "", xy=(0.25 * np.cos(field_angle), 0.25 * np.sin(field_angle)), xytext=(0, 0),
        arrowprops=dict(arrowstyle="->", color="C3"),
    )
    ax.text(0.27 * np.cos(field_angle), 0.27 * np.sin(field_angle), f"B = {field_strength * 1e3:.1f} mT", color="C3")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_aspect("equal")
    ax.legend(loc="best")
    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=150, bbox_inches="tight", format=target.suffix.lstrip(".") or "png")
    plt.close(fig)
    return target
