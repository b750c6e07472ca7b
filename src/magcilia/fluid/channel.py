"""Stokes flow in the periodic channel: Taylor-Hood Q2/Q1 assembly, boundary conditions, solves.

Weak form (per unit depth, SI units): find velocity ``u`` [m/s] and pressure ``p`` [Pa] with

    int 2 mu D(u):D(v) dA - int p div v dA = int f.v dA + sum_k F_k . v(x_k)
                          - int q div u dA = 0

for all test functions ``v`` (Q2, periodic in x, zero on no-slip walls) and ``q`` (Q1),
where ``D(u) = (grad u + grad u^T)/2``, ``f`` a body force [N/m^3] (an imposed mean
pressure gradient ``G = -d<p>/dx`` enters as ``f = G e_x``) and ``F_k`` point forces per
unit depth [N/m] acting on the fluid at ``x_k``.

Walls: no slip at ``y = 0``; at ``y = H`` no slip (default) or free slip (``u_y = 0`` and
zero tangential traction, which is the natural condition of the form above).

Pressure null space: with no stress boundary the pressure is fixed only up to a
constant. One pressure DOF (the vertex at the origin) is pinned to make the matrix
non-singular; since ``int div u = 0`` holds for every periodic, wall-bounded velocity the
dropped continuity row is implied, so velocities are unaffected. Reported pressures are
shifted to zero mean over the cell.

Driving: ``"none"`` (no mean pressure gradient; default), ``"pressure_gradient"`` (a given
``G`` [Pa/m]) or ``"flux"`` (a given bulk flux ``q`` [m^2/s], enforced with one global
Lagrange multiplier, which is the mean pressure gradient it takes).

Flux: the bulk flux is the exact linear functional ``q = (1/W) int_Omega u_x dA`` [m^2/s];
for an incompressible flow between walls it equals ``int_0^H u_x dy`` at every ``x``.
With this definition the reciprocal theorem (Poiseuille flow lies in Q2) makes the
identity ``q = sum_k F_x,k y_k (H - y_k) / (2 mu W)`` hold to round-off for point forces.
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray
from skfem import Basis, BilinearForm, ElementQuad1, ElementQuad2, ElementVector, LinearForm, MeshQuad, asm
from skfem.helpers import ddot, div, sym_grad

from .._atomic import atomic_path
from .._validate import choice, first_outside, positive, vectors2d
from ..accel import kernel
from .mesh import ChannelMesh, MeshGrading

TOP_CONDITIONS = ("no-slip", "free-slip")
DRIVINGS = ("none", "pressure_gradient", "flux")


def _structured_index(coords: NDArray, grid: NDArray, name: str) -> NDArray:
    """Index of each coordinate in the sorted ``grid`` (they must coincide to round-off)."""
    tol = 1e-9 * float(np.min(np.diff(grid)))
    idx = np.clip(np.searchsorted(grid, coords - tol), 0, grid.size - 1)
    if np.max(np.abs(grid[idx] - coords)) > tol:
        raise RuntimeError(f"internal error: {name} DOFs do not lie on the structured grid")
    return idx


class PeriodicChannel:
    """Stokes flow in a periodic channel cell of width ``width`` [m] and height ``height`` [m].

    The cell holds ``n_cells`` identical meshed strips of pitch ``a = width / n_cells``,
    each of ``elements_per_cell = (nx, ny)`` Taylor-Hood Q2/Q1 quadrilaterals, graded as
    ``grading`` says (:class:`MeshGrading`; default concentrates elements around the
    middle of each strip, where a cilium base sits, and towards the bottom wall).
    ``viscosity`` is the dynamic viscosity mu [Pa s]. The Stokes matrix is assembled with
    scikit-fem and factorised once, at construction.
    """

    def __init__(
        self,
        width: float,
        height: float,
        n_cells: int,
        viscosity: float,
        elements_per_cell: tuple[int, int] = (28, 30),
        top: str = "no-slip",
        grading: MeshGrading | None = None,
        driving: str = "none",
    ) -> None:
        if len(tuple(elements_per_cell)) != 2:
            raise ValueError(f"elements_per_cell must be a pair (nx, ny), got {elements_per_cell!r}")
        self.viscosity = positive("viscosity", viscosity)
        self.top = choice("top", top, TOP_CONDITIONS)
        self.driving = choice("driving", driving, DRIVINGS)
        nx, ny = elements_per_cell
        self.mesh = ChannelMesh(width, height, n_cells, nx, ny, grading or MeshGrading())
        self._assemble()
        self._factorise()

    # --- geometry shortcuts ---------------------------------------------------------
    @property
    def width(self) -> float:
        return self.mesh.width

    @property
    def height(self) -> float:
        return self.mesh.height

    @property
    def n_cells(self) -> int:
        return self.mesh.n_cells

    @property
    def n_unknowns(self) -> int:
        """Size of the factorised saddle-point system."""
        return self.n_free_velocity + self.n_free_pressure + (1 if self.driving == "flux" else 0)

    # --- assembly -------------------------------------------------------------------
    def _assemble(self) -> None:
        m = self.mesh
        self.skmesh = MeshQuad.init_tensor(m.x_vertices, m.y_vertices)
        self.velocity_basis = Basis(self.skmesh, ElementVector(ElementQuad2()), intorder=4)
        self.pressure_basis = Basis(self.skmesh, ElementQuad1(), intorder=4)
        self._build_periodic_maps()

        mu = self.viscosity
        stiffness = BilinearForm(lambda u, v, w: 2.0 * mu * ddot(sym_grad(u), sym_grad(v)))
        divergence = BilinearForm(lambda u, q, w: div(u) * q)
        x_mass = LinearForm(lambda v, w: v[0])
        K = self.Pu.T @ asm(stiffness, self.velocity_basis) @ self.Pu
        B = self.Pp.T @ asm(divergence, self.velocity_basis, self.pressure_basis) @ self.Pu
        ex = self.Pu.T @ asm(x_mass, self.velocity_basis)  # int v_x dA, structured numbering

        self.free_velocity = self._free_velocity_dofs()
        self.free_pressure = np.arange(1, m.n_pressure)  # vertex (0, 0) pinned
        self.n_free_velocity = self.free_velocity.size
        self.n_free_pressure = self.free_pressure.size
        self.velocity_to_free = np.full(m.n_velocity, -1, dtype=np.int64)
        self.velocity_to_free[self.free_velocity] = np.arange(self.n_free_velocity)

        Kf = K[self.free_velocity][:, self.free_velocity]
        Bf = B[self.free_pressure][:, self.free_velocity]
        blocks = [[Kf, -Bf.T], [-Bf, None]]
        self.pressure_weights = np.asarray(self.Pp.T @ asm(LinearForm(lambda q, w: q), self.pressure_basis))
        self.x_moment = np.asarray(ex)[self.free_velocity]  # int v_x dA on free DOFs [m^2]
        self.flux_functional = self.x_moment / m.width  # q = l . u  [1/m]
        if self.driving == "flux":
            col = sp.csr_matrix(self.flux_functional[:, None])
            zero = sp.csr_matrix((self.n_free_pressure, 1))
            blocks = [[Kf, -Bf.T, -col], [-Bf, None, zero], [-col.T, zero.T, None]]
        self.matrix = sp.bmat(blocks, format="csc")

    def _build_periodic_maps(self) -> None:
        """Sparse maps from structured (periodic) DOFs to scikit-fem's DOFs: ``u_skfem = Pu u``."""
        m = self.mesh
        ub, pb = self.velocity_basis, self.pressure_basis
        i = _structured_index(ub.doflocs[0], m.x_fine, "velocity") % m.nxp
        j = _structured_index(ub.doflocs[1], m.y_fine, "velocity")
        comp = np.empty(ub.N, dtype=np.int64)
        for c, idx in enumerate(ub.split_indices()):
            comp[idx] = c
        struct = 2 * (j * m.nxp + i) + comp
        self.Pu = sp.csr_matrix((np.ones(ub.N), (np.arange(ub.N), struct)), shape=(ub.N, m.n_velocity))
        ip = _structured_index(pb.doflocs[0], m.x_vertices, "pressure") % m.n_elements_x
        jp = _structured_index(pb.doflocs[1], m.y_vertices, "pressure")
        self.Pp = sp.csr_matrix(
            (np.ones(pb.N), (np.arange(pb.N), jp * m.n_elements_x + ip)), shape=(pb.N, m.n_pressure)
        )

    def _free_velocity_dofs(self) -> NDArray:
        """Structured velocity DOFs not fixed by the wall conditions, in increasing order."""
        m = self.mesh
        dofs = np.arange(m.n_velocity).reshape(m.n_rows, m.nxp, 2)
        interior = dofs[1:-1].ravel()
        if self.top == "no-slip":
            return interior
        return np.concatenate([interior, dofs[-1, :, 0]])  # free slip: u_x free on top

    def _factorise(self) -> None:
        # SuperLU with a symmetric-structure ordering and weak diagonal pivoting is about
        # ten times faster than its defaults on this saddle-point matrix.
        self.lu = spla.splu(
            self.matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )

    # --- operators ------------------------------------------------------------------
    def wrap_points(self, points: ArrayLike, name: str = "points") -> NDArray:
        """Validate points (k, 2) [m]; x is wrapped periodically into [0, W).

        Raises ``ValueError`` naming ``name`` when a point lies outside ``0 <= y <= H``.
        """
        pts = vectors2d(name, points)
        k = first_outside(pts[:, 1], 0.0, self.height)
        if k >= 0:
            raise ValueError(
                f"{name}[{k}] = {tuple(pts[k])} lies outside the channel: y must be in [0, {self.height}]"
            )
        return _wrapped_x(pts, self.width)

    def interpolation_rows(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """The rows of :meth:`interpolation_matrix` as fixed-width arrays (2k, 9): the free
        velocity DOF of each of the 9 Q2 nodes (-1 for a wall node, which carries no DOF)
        and its weight (0 for a wall node). Row ``2p + c`` is component c at point p.
        Compiled (:func:`_q2_rows`): a vectorised form takes two dozen array operations,
        which cost more than the arithmetic for the few hundred points of a step."""
        pts = self.wrap_points(points)
        m = self.mesh
        return _q2_rows(pts, m.x_vertices, m.y_vertices, m.nxp, self.velocity_to_free)

    def element_of(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """Index ``ex + n_x ey`` of the fluid element that holds each point (k, 2) [m], x
        wrapped, and that element's smaller side [m]. The interpolated velocity is only C0
        across element edges: a point that changes element crosses a kink of the mobility."""
        m = self.mesh
        ex, ey, _, _ = m.locate(self.wrap_points(points))
        size = np.minimum(np.diff(m.x_vertices)[ex], np.diff(m.y_vertices)[ey])
        return ex + m.n_elements_x * ey, size

    def interpolation_matrix(self, points: ArrayLike) -> sp.csr_matrix:
        """Sparse ``C`` (2k x free velocity DOFs): ``(C u)[2k + c]`` is ``u_c`` at point k.

        Its transpose spreads point forces onto the velocity DOFs (the Dirac load).
        Wall nodes carry zero velocity and are left out.
        """
        cols, vals = self.interpolation_rows(points)
        keep = cols >= 0
        indptr = np.zeros(cols.shape[0] + 1, dtype=np.int64)
        np.cumsum(keep.sum(axis=1), out=indptr[1:])
        return sp.csr_matrix((vals[keep], cols[keep], indptr), shape=(cols.shape[0], self.n_free_velocity))

    def _drive_vector(self, drive: float) -> NDArray:
        """The right-hand side of the driving: body force ``G e_x`` or flux row."""
        rhs = np.zeros(self.n_unknowns)
        if self.driving == "pressure_gradient":
            rhs[: self.n_free_velocity] = drive * self.x_moment
        elif self.driving == "flux":
            rhs[-1] = -drive
        elif drive != 0.0:
            raise ValueError("drive must be 0 when the channel was built with driving='none'")
        return rhs

    def solve_rhs(self, rhs: NDArray) -> NDArray:
        """Solve the factorised system for one or more right-hand sides (columns)."""
        return self.lu.solve(np.asarray(rhs, dtype=float))

    def point_mobility(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """The point mobility ``M = C A^{-1} C^T`` (2k, 2k) [m/(N s)] and the flux weights
        ``w = C A^{-1} l`` (2k,) of ``points`` (k, 2) [m], by one sparse solve per point DOF
        (and one for the flux functional ``l``): the direct route, for few points."""
        C = self.interpolation_matrix(points)
        rhs = np.zeros((self.n_unknowns, C.shape[0] + 1))
        rhs[: self.n_free_velocity, :-1] = C.T.toarray()
        rhs[: self.n_free_velocity, -1] = self.flux_functional
        solved = self.solve_rhs(rhs)[: self.n_free_velocity]
        return C @ solved[:, :-1], C @ solved[:, -1]

    def solve_point_forces(self, points: ArrayLike, forces: ArrayLike, drive: float = 0.0) -> ChannelSolution:
        """Stokes flow driven by point forces ``forces`` (k, 2) [N/m] on the fluid at ``points`` (k, 2) [m].

        ``drive`` is the mean pressure gradient ``G`` [Pa/m] or the bulk flux [m^2/s] when
        the channel was built with that driving.
        """
        pts = self.wrap_points(points)
        f = vectors2d("forces", forces)
        if f.shape != pts.shape:
            raise ValueError(f"forces must have the shape of points {pts.shape}, got {f.shape}")
        rhs = self._drive_vector(drive)
        rhs[: self.n_free_velocity] += self.interpolation_matrix(pts).T @ f.ravel()
        return self.solution(self.solve_rhs(rhs))

    def solve_body_force(self, force, drive: float = 0.0, intorder: int = 8) -> ChannelSolution:
        """Stokes flow driven by a body force ``force(x, y) -> (fx, fy)`` [N/m^3] (vectorised)."""
        basis = Basis(self.skmesh, ElementVector(ElementQuad2()), intorder=intorder)

        @LinearForm
        def load(v, w):
            fx, fy = force(w.x[0], w.x[1])
            return fx * v[0] + fy * v[1]

        rhs = self._drive_vector(drive)
        rhs[: self.n_free_velocity] += (self.Pu.T @ asm(load, basis))[self.free_velocity]
        return self.solution(self.solve_rhs(rhs))

    def solution(self, z: NDArray) -> ChannelSolution:
        """Wrap a solution vector of the factorised system."""
        m = self.mesh
        u = np.zeros(m.n_velocity)
        u[self.free_velocity] = z[: self.n_free_velocity]
        p = np.zeros(m.n_pressure)
        p[self.free_pressure] = z[self.n_free_velocity : self.n_free_velocity + self.n_free_pressure]
        p -= (self.pressure_weights @ p) / (m.width * m.height)
        return ChannelSolution(self, u, p)


class ChannelSolution:
    """A velocity [m/s] and pressure [Pa] field of a :class:`PeriodicChannel`.

    ``velocity_dofs`` holds all structured Q2 velocity DOFs (walls included, zero there),
    ``pressure_dofs`` the Q1 vertex pressures with zero cell mean (the periodic part of
    the pressure when a mean gradient drives the flow).
    """

    def __init__(self, channel: PeriodicChannel, velocity_dofs: NDArray, pressure_dofs: NDArray) -> None:
        self.channel = channel
        self.velocity_dofs = velocity_dofs
        self.pressure_dofs = pressure_dofs

    def flux(self) -> float:
        """Bulk flux ``q = (1/W) int u_x dA`` [m^2/s] (equals ``int_0^H u_x dy`` at any x)."""
        ch = self.channel
        return float(ch.flux_functional @ self.velocity_dofs[ch.free_velocity])

    def flux_through(self, x: float) -> float:
        """Flux through the cross-section at ``x``: ``int_0^H u_x(x, y) dy`` [m^2/s].

        Exact for the discrete field (Simpson's rule is exact for the Q2 velocity, which
        is quadratic in y on each element row).
        """
        m = self.channel.mesh
        y = m.y_fine
        pts = np.column_stack([np.full(y.size, float(x)), y])
        ux = self.velocity(pts)[:, 0]
        h = np.diff(m.y_vertices)
        return float(np.sum(h / 6.0 * (ux[0:-1:2] + 4.0 * ux[1::2] + ux[2::2])))

    def velocity(self, points: ArrayLike) -> NDArray:
        """Velocity (k, 2) [m/s] at ``points`` (k, 2) [m]."""
        ch = self.channel
        pts = ch.wrap_points(points)
        cols, weights = ch.interpolation_rows(pts)  # wall nodes: weight 0 (their velocity is 0)
        free = self.velocity_dofs[ch.free_velocity]
        return np.sum(weights * free[cols], axis=1).reshape(-1, 2)

    def pressure(self, points: ArrayLike) -> NDArray:
        """Pressure (k,) [Pa] at ``points`` (bilinear Q1 interpolation)."""
        ch = self.channel
        pts = ch.wrap_points(points)
        m = ch.mesh
        ex, ey, xi, eta = m.locate(pts)
        ne = m.n_elements_x
        p = self.pressure_dofs.reshape(m.ny + 1, ne)
        ex1 = (ex + 1) % ne
        wx0, wx1, wy0, wy1 = (1 - xi) / 2, (1 + xi) / 2, (1 - eta) / 2, (1 + eta) / 2
        return wy0 * (wx0 * p[ey, ex] + wx1 * p[ey, ex1]) + wy1 * (wx0 * p[ey + 1, ex] + wx1 * p[ey + 1, ex1])

    def to_skfem(self) -> tuple[NDArray, NDArray]:
        """The velocity and pressure as scikit-fem DOF vectors on ``channel.velocity_basis``
        and ``channel.pressure_basis`` (for post-processing with scikit-fem)."""
        ch = self.channel
        return ch.Pu @ self.velocity_dofs, ch.Pp @ self.pressure_dofs

    def write(self, path: str | Path) -> Path:
        """Write velocity and pressure on the Q2 node grid as a file ParaView opens.

        The format follows the suffix: ``.vtu`` or ``.xdmf`` (XML data, no HDF5 needed).
        Written atomically (a temporary file renamed into place).
        """
        m = self.channel.mesh
        xx, yy = np.meshgrid(m.x_fine, m.y_fine)  # includes x = W for a closed picture
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        vel = self.velocity(pts)
        fields = {"velocity": np.column_stack([vel, np.zeros(len(pts))]), "pressure": self.pressure(pts)}
        return write_grid_fields(path, pts, m.x_fine.size, m.y_fine.size, fields)


def write_grid_fields(path: str | Path, points: NDArray, nx: int, ny: int, fields: dict) -> Path:
    """Write node fields on a structured ``ny x nx`` grid of ``points`` as VTU or XDMF (atomic)."""
    target = Path(path)
    choice("path suffix", target.suffix, (".vtu", ".xdmf"))
    ids = np.arange(nx * ny).reshape(ny, nx)
    quads = np.stack([ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]], axis=-1).reshape(-1, 4)
    grid = meshio.Mesh(np.column_stack([points, np.zeros(len(points))]), [("quad", quads)], point_data=fields)
    with atomic_path(target) as tmp:
        if target.suffix == ".xdmf":
            meshio.xdmf.write(tmp, grid, data_format="XML")
        else:
            meshio.write(tmp, grid, file_format="vtu")
    return target


@kernel
def _wrapped_x(points: NDArray, width: float) -> NDArray:
    """A copy of ``points`` (k, 2) with x wrapped into ``[0, width)``: ``x mod W`` (as
    ``np.mod``), and 0 where the modulo rounds up to ``W``."""
    out = points.copy()
    for i in range(points.shape[0]):
        x = points[i, 0] % width
        out[i, 0] = 0.0 if x >= width else x
    return out


@kernel
def _q2_rows(points: NDArray, xv: NDArray, yv: NDArray, nxp: int, velocity_to_free: NDArray) -> tuple[NDArray, NDArray]:
    """Free DOFs (-1: wall) and weights (2k, 9) of the Q2 interpolation at ``points`` (k, 2),
    wrapped into the cell: the element by binary search on the vertex coordinates ``xv``,
    ``yv``, the weights ``N_a(eta) N_b(xi)`` with ``N_{-1} = t (t - 1) / 2``, ``N_0 = 1 - t^2``,
    ``N_{+1} = t (t + 1) / 2`` (the structured node ``j * nxp + i`` of row j, column i)."""
    k = points.shape[0]
    cols = np.empty((2 * k, 9), dtype=np.int64)
    vals = np.empty((2 * k, 9))
    nx, ny = np.empty(3), np.empty(3)
    for p in range(k):
        x, y = points[p, 0], points[p, 1]
        ex = min(max(np.searchsorted(xv, x, side="right") - 1, 0), xv.size - 2)
        ey = min(max(np.searchsorted(yv, y, side="right") - 1, 0), yv.size - 2)
        xi = 2.0 * (x - xv[ex]) / (xv[ex + 1] - xv[ex]) - 1.0
        eta = 2.0 * (y - yv[ey]) / (yv[ey + 1] - yv[ey]) - 1.0
        nx[0], nx[1], nx[2] = 0.5 * xi * (xi - 1.0), 1.0 - xi * xi, 0.5 * xi * (xi + 1.0)
        ny[0], ny[1], ny[2] = 0.5 * eta * (eta - 1.0), 1.0 - eta * eta, 0.5 * eta * (eta + 1.0)
        for a in range(3):
            for b in range(3):
                node = (2 * ey + a) * nxp + (2 * ex + b) % nxp
                for c in range(2):
                    col = velocity_to_free[2 * node + c]
                    cols[2 * p + c, 3 * a + b] = col
                    vals[2 * p + c, 3 * a + b] = ny[a] * nx[b] if col >= 0 else 0.0
    return cols, vals
