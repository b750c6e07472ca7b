"""Structured, graded quadrilateral mesh of the periodic channel and its Q2/Q1 numbering.

The periodic unit cell ``[0, W) x [0, H]`` holds ``n_cells`` identical cells of pitch
``a = W / n_cells``; each cell has ``nx x ny`` rectangular elements. Because every
element is a rectangle, the bilinear geometry map is affine and the Q2 basis is the
tensor product of 1-D quadratic Lagrange polynomials.

Structured numbering (used everywhere in :mod:`magcilia.fluid`)
----------------------------------------------------------------
* Q2 velocity nodes sit on the *fine* grid: vertices plus mid-sides plus centres,
  ``x_fine`` (``2 nx n_cells`` periodic columns ``i``) by ``y_fine`` (``2 ny + 1`` rows ``j``).
  The velocity DOF of component ``c`` (0 = x, 1 = y) at node ``(i, j)`` is
  ``2 (j * NXp + i) + c`` with ``NXp = 2 nx n_cells``.
* Q1 pressure nodes are the vertices, ``(i', j')``, numbered ``j' * nx n_cells + i'``.

Rows come first in the numbering, so the DOFs near the bottom wall -- the only ones the
cilia can reach -- form a contiguous prefix, and shifting by one cell is ``i -> i + 2 nx``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .._validate import in_range, non_negative, positive, positive_int


@dataclass(frozen=True)
class MeshGrading:
    """How the elements of one ``a x H`` cell are concentrated.

    The element density along x is ``1 + x_strength * exp(-(d / (x_width a))^8)`` (a
    smooth plateau of half-width ``x_width a``: the zone the cilium sweeps), with ``d``
    the periodic distance to ``x_center * a`` (where the cilium base sits);
    along y it is ``1 + y_strength * exp(-(y / (y_width H))^2)`` (towards the bottom
    wall). Vertices are placed at equal increments of the integrated density.
    ``x_strength = y_strength = 0`` gives a uniform mesh.
    """

    x_center: float = 0.5
    x_width: float = 0.25
    x_strength: float = 2.0
    y_width: float = 0.5
    y_strength: float = 1.5

    def __post_init__(self) -> None:
        in_range("grading.x_center", self.x_center, 0.0, 1.0)
        positive("grading.x_width", self.x_width)
        non_negative("grading.x_strength", self.x_strength)
        positive("grading.y_width", self.y_width)
        non_negative("grading.y_strength", self.y_strength)

    @classmethod
    def uniform(cls) -> MeshGrading:
        """A uniform mesh (no concentration anywhere)."""
        return cls(x_strength=0.0, y_strength=0.0)


def equidistributed_nodes(n_elements: int, length: float, density, n_samples: int = 4001) -> NDArray:
    """Vertices ``0 = x_0 < ... < x_n = length`` that equidistribute ``density(x)``.

    ``x_k`` solves ``int_0^{x_k} rho dx = (k / n) int_0^length rho dx``, computed with the
    cumulative trapezoidal rule on ``n_samples`` points and inverted by interpolation.
    """
    s = np.linspace(0.0, length, n_samples)
    rho = density(s)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(s))])
    nodes = np.interp(np.linspace(0.0, cum[-1], n_elements + 1), cum, s)
    nodes[0], nodes[-1] = 0.0, length
    return nodes


@dataclass(frozen=True)
class ChannelMesh:
    """The structured, graded, periodic Q2/Q1 mesh of the channel (see module docstring)."""

    width: float
    height: float
    n_cells: int
    nx: int
    ny: int
    grading: MeshGrading = MeshGrading()

    def __post_init__(self) -> None:
        positive("width", self.width)
        positive("height", self.height)
        positive_int("n_cells", self.n_cells)
        positive_int("elements_per_cell[0] (nx)", self.nx)
        positive_int("elements_per_cell[1] (ny)", self.ny)

    # --- geometry -------------------------------------------------------------------
    @property
    def pitch(self) -> float:
        """Cell pitch ``a = W / n_cells`` [m]."""
        return self.width / self.n_cells

    @cached_property
    def x_vertices(self) -> NDArray:
        """Vertex x-coordinates over the whole width, ``n_cells nx + 1`` values [m]."""
        g, a = self.grading, self.pitch

        def density(x):
            d = np.abs(x - g.x_center * a)
            d = np.minimum(d, a - d)
            return 1.0 + g.x_strength * np.exp(-((d / (g.x_width * a)) ** 8))

        one = equidistributed_nodes(self.nx, a, density)
        cells = [one[:-1] + c * a for c in range(self.n_cells)]
        return np.concatenate(cells + [[self.width]])

    @cached_property
    def y_vertices(self) -> NDArray:
        """Vertex y-coordinates, ``ny + 1`` values from 0 to H [m]."""
        g, h = self.grading, self.height
        return equidistributed_nodes(
            self.ny, h, lambda y: 1.0 + g.y_strength * np.exp(-((y / (g.y_width * h)) ** 2))
        )

    @staticmethod
    def _with_midpoints(v: NDArray) -> NDArray:
        fine = np.empty(2 * v.size - 1)
        fine[0::2] = v
        fine[1::2] = 0.5 * (v[1:] + v[:-1])
        return fine

    @cached_property
    def x_fine(self) -> NDArray:
        """Q2 node x-coordinates including x = W, ``2 n_cells nx + 1`` values [m]."""
        return self._with_midpoints(self.x_vertices)

    @cached_property
    def y_fine(self) -> NDArray:
        """Q2 node y-coordinates, ``2 ny + 1`` values [m]."""
        return self._with_midpoints(self.y_vertices)

    # --- counts ---------------------------------------------------------------------
    @property
    def n_elements_x(self) -> int:
        return self.n_cells * self.nx

    @property
    def nxp(self) -> int:
        """Periodic number of Q2 node columns, ``2 nx n_cells``."""
        return 2 * self.n_elements_x

    @property
    def n_rows(self) -> int:
        """Number of Q2 node rows, ``2 ny + 1``."""
        return 2 * self.ny + 1

    @property
    def n_velocity(self) -> int:
        return 2 * self.nxp * self.n_rows

    @property
    def n_pressure(self) -> int:
        return self.n_elements_x * (self.ny + 1)

    @property
    def min_element_width(self) -> float:
        return float(np.min(np.diff(self.x_vertices)))

    # --- point location -------------------------------------------------------------
    def locate(self, points: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Element indices and local coordinates of points already wrapped into [0, W) x [0, H].

        Returns ``(ex, ey, xi, eta)``: element column, element row, and local
        coordinates in [-1, 1]. Vectorised by binary search on the vertex coordinates.
        """
        xv, yv = self.x_vertices, self.y_vertices
        ex = np.clip(np.searchsorted(xv, points[:, 0], side="right") - 1, 0, self.n_elements_x - 1)
        ey = np.clip(np.searchsorted(yv, points[:, 1], side="right") - 1, 0, self.ny - 1)
        xi = 2.0 * (points[:, 0] - xv[ex]) / (xv[ex + 1] - xv[ex]) - 1.0
        eta = 2.0 * (points[:, 1] - yv[ey]) / (yv[ey + 1] - yv[ey]) - 1.0
        return ex, ey, xi, eta
