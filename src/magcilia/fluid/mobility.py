"""The point-force mobility of the periodic channel, precomputed once for a whole run.

For point forces ``F`` (2k,) [N/m] applied to the fluid at points ``x_k`` the discrete
Stokes velocity at the same points is ``v = M F`` with the mobility

    M = C A^{-1} C^T     (2k x 2k, symmetric positive definite) [m/(N s)],

``A`` the (fixed) Stokes saddle-point matrix and ``C`` the Q2 interpolation at the points,
which change every time step. The bulk flux produced by the forces is ``q = w . F`` with
``w = C g`` and ``g = A^{-1} l`` for the flux functional ``l``.

Route: ``A^{-1}`` restricted to the velocity DOFs the points can reach (``y <= reach``) is
the discrete Green's function. Every cell is meshed identically, so
``G[a, b] = G[shift(a, -s), shift(b, -s)]`` for a shift by ``s`` cells: only the columns of
one cell are stored (``gt[col, row]``, each column contiguous). Per step the entries
touched by ``C`` are gathered cell shift by cell shift and contracted with the sparse
``C``: no factorisation and no sparse solve in the time loop.

The precompute (one solve per stored column: about 100 s for a six-cilium cell at the
reference resolution) can be kept on disk (``green_cache``): cases that share the channel
(the same Stokes matrix, flux functional and reach), e.g. the phase differences of a
sweep with the same number of cilia per cell, or any sweep over the field, the material
or a back pressure, load it instead of recomputing it.
"""

from __future__ import annotations

import hashlib
import zipfile
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._atomic import atomic_path
from .._validate import positive
from .channel import PeriodicChannel

GREEN_FORMAT = 1  # raised whenever what the stored columns mean changes


class PointRows(NamedTuple):
    """Interpolation rows of 2k point components in the mobility's buffer (:meth:`PointMobility.prepare`):
    ``slots`` and ``weights`` (2k, 9) (``C[i, slot] = weight``), ``n_slots`` one past the
    highest slot in use, and the flux weights ``w = C g`` (2k,) [m/(N s)]."""

    slots: NDArray
    weights: NDArray
    n_slots: int
    flux_weights: NDArray


class PointMobility:
    """Fast mobility and flux weights for point forces below ``reach_height`` [m].

    Precompute cost: one solve per velocity DOF of one cell below the reach (in chunks
    of ``chunk`` right-hand sides); memory ``nbytes`` = 8 x (region DOFs of all cells) x
    (region DOFs of one cell).
    """

    def __init__(self, channel: PeriodicChannel, reach_height: float, chunk: int = 256,
                 green_cache: str | Path | None = None) -> None:
        self.channel = channel
        m = channel.mesh
        reach = positive("reach_height", reach_height)
        if reach >= m.height:
            raise ValueError(f"reach_height must be < the channel height {m.height}, got {reach_height!r}")
        self.reach_height = reach
        ey = int(np.searchsorted(m.y_vertices, reach, side="right")) - 1
        self.max_row = min(2 * ey + 2, m.n_rows - 1)  # highest Q2 node row a reachable point touches

        s = channel.free_velocity
        node, self._comp = s // 2, s % 2
        self._row, self._col = node // m.nxp, node % m.nxp
        self.n_region = int(np.count_nonzero(self._row <= self.max_row))  # a prefix of the free DOFs
        self._cell_columns = 2 * m.nx

        # table (row, column, component) -> free index, for the region
        self._table = np.full((self.max_row + 1, m.nxp, 2), -1, dtype=np.int64)
        r = slice(0, self.n_region)
        self._table[self._row[r], self._col[r], self._comp[r]] = np.arange(self.n_region)
        in_cell0 = self._col[r] < self._cell_columns
        self._cell0 = np.flatnonzero(in_cell0)  # free indices of cell 0 in the region
        self._col_table = np.full((self.max_row + 1, self._cell_columns, 2), -1, dtype=np.int64)
        c0 = self._cell0
        self._col_table[self._row[c0], self._col[c0], self._comp[c0]] = np.arange(c0.size)

        #: where the Green's function came from: "computed", or "loaded" from ``green_cache``
        self.source = "computed"
        loaded = None if green_cache is None else self._load(self.cache_path(green_cache))
        if loaded is None:
            self.gt, self.g = self._green_columns(chunk), self._flux_green()
            if green_cache is not None:
                with atomic_path(self.cache_path(green_cache)) as tmp:  # concurrent writers: last wins, both whole
                    np.savez(tmp, key=np.array(self.cache_key), gt=self.gt, g=self.g)
        else:
            (self.gt, self.g), self.source = loaded, "loaded"

    @cached_property
    def cache_key(self) -> str:
        """SHA-256 of everything the stored Green's function depends on: the saddle-point
        matrix (mesh, viscosity, wall conditions, driving), the flux functional, the free
        DOFs, the mesh vertices and the reach (which DOFs are stored)."""
        ch, m = self.channel, self.channel.mesh
        A = ch.matrix.tocsc()
        h = hashlib.sha256(f"magcilia-green-{GREEN_FORMAT}:{A.shape}:{m.n_cells}:{self.reach_height!r}".encode())
        for a in (A.data, A.indices, A.indptr, ch.flux_functional, ch.free_velocity, m.x_vertices, m.y_vertices):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def cache_path(self, green_cache: str | Path) -> Path:
        """The file in the directory ``green_cache`` that holds this channel's Green's function."""
        return Path(green_cache) / f"green-{self.cache_key[:24]}.npz"

    def _load(self, path: Path) -> tuple[NDArray, NDArray] | None:
        """``(gt, g)`` from ``path`` if it holds this channel's (same key, same shapes), else
        ``None`` (missing, foreign or unreadable: computed afresh and written over)."""
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) != self.cache_key:
                    return None
                gt, g = data["gt"], data["g"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        if gt.shape != (self._cell0.size, self.n_region) or g.shape != (self.channel.n_free_velocity,):
            return None
        return gt, g

    @property
    def nbytes(self) -> int:
        """Memory held by the stored Green's function columns [bytes]."""
        return int(self.gt.nbytes)

    @property
    def held_dofs(self) -> int:
        """Fluid velocity DOFs whose Green's function entries the step's buffer holds: those
        the points of the last call touched, and a few of earlier calls (0 before the first)."""
        return int(np.count_nonzero(self._slot_dof >= 0)) if hasattr(self, "_slot_dof") else 0

    @staticmethod
    def estimate_nbytes(channel: PeriodicChannel, reach_height: float) -> int:
        """Memory the Green's function columns would take [bytes], without computing them."""
        m = channel.mesh
        ey = int(np.searchsorted(m.y_vertices, reach_height, side="right")) - 1
        max_row = min(2 * ey + 2, m.n_rows - 1)
        rows = channel.free_velocity // 2 // m.nxp
        n_region = int(np.count_nonzero(rows <= max_row))
        return 8 * n_region * (n_region // m.n_cells)

    def _green_columns(self, chunk: int) -> NDArray:
        """``gt[col, row] = (A^{-1})[row, cell0[col]]`` for rows in the region."""
        ch = self.channel
        cols = self._cell0
        gt = np.empty((cols.size, self.n_region))
        for start in range(0, cols.size, chunk):
            block = cols[start : start + chunk]
            rhs = np.zeros((ch.n_unknowns, block.size))
            rhs[block, np.arange(block.size)] = 1.0
            gt[start : start + block.size] = ch.solve_rhs(rhs)[: self.n_region].T
        return gt

    def _flux_green(self) -> NDArray:
        """``g = A^{-1} l`` (velocity part): the flux of point forces is ``w . F`` with ``w = C g``."""
        ch = self.channel
        rhs = np.zeros(ch.n_unknowns)
        rhs[: ch.n_free_velocity] = ch.flux_functional
        return ch.solve_rhs(rhs)[: ch.n_free_velocity]

    def _region_rows(self, points: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """The rows of ``C`` at the points (:meth:`PeriodicChannel.interpolation_rows`) and
        the free DOFs they touch, the points checked to lie in the region."""
        cols, vals = self.channel.interpolation_rows(points)
        y = np.asarray(points, dtype=float)[:, 1]
        above = y > self.reach_height
        if np.any(above):
            k = int(np.flatnonzero(above)[0])
            raise ValueError(f"points[{k}] has y = {y[k]} above the mobility's reach_height = {self.reach_height}")
        touched = np.zeros(self.n_region, dtype=bool)  # the sorted unique DOFs, without a sort
        touched[cols[cols >= 0]] = True
        return cols, vals, np.flatnonzero(touched)

    def green_block(self, rows: NDArray, cols: NDArray) -> NDArray:
        """Dense ``G[rows, cols]`` for free velocity DOF indices in the region.

        Uses ``G[b, a] = gt[b shifted to cell 0, a shifted by the same cells]``: one flat
        ``take`` per cell shift of the row DOFs.
        """
        nxc, nxp, nr = self._cell_columns, self.channel.mesh.nxp, self.n_region
        flat = self.gt.reshape(-1)
        row, col, comp = self._row[cols], self._col[cols], self._comp[cols]
        shift = self._col[rows] // nxc
        out = np.empty((rows.size, cols.size))
        for s in np.unique(shift):
            sel = np.flatnonzero(shift == s)
            b = rows[sel]
            shifted_cols = self._table[row, (col - s * nxc) % nxp, comp]
            local_rows = self._col_table[self._row[b], self._col[b] % nxc, self._comp[b]]
            out[sel] = np.take(flat, local_rows[:, None] * nr + shifted_cols[None, :])
        return out

    def _reset_slots(self, capacity: int) -> None:
        self._buffer = np.zeros((capacity, capacity))
        self._slot_dof = np.full(capacity, -1, dtype=np.int64)
        self._slot_of = np.full(self.n_region, -1, dtype=np.int64)

    def _slots_for(self, dofs: NDArray) -> NDArray:
        """Slots of ``dofs`` in the buffer of ``G`` entries, gathering only DOFs new this call.

        Between time steps the points move by a small fraction of an element, so the set
        of touched DOFs changes by a few entries; only their rows and columns of ``G``
        are gathered. Slots no longer in use keep finite stale values, multiplied by zero
        columns of the interpolation.
        """
        if not hasattr(self, "_buffer"):
            self._reset_slots(capacity=int(1.25 * dofs.size) + 32)
        slot = self._slot_of[dofs]
        new = dofs[slot < 0]
        if new.size == 0:
            return slot
        in_use = np.zeros(self._slot_dof.size, dtype=bool)
        in_use[slot[slot >= 0]] = True
        free = np.flatnonzero(~in_use)
        if new.size > free.size:  # grow the buffer and gather everything anew
            self._reset_slots(capacity=int(1.25 * dofs.size) + 32)
            return self._slots_for(dofs)
        target = free[: new.size]
        stale = self._slot_dof[target]
        self._slot_of[stale[stale >= 0]] = -1
        self._slot_dof[target] = new
        self._slot_of[new] = target
        occupied = np.flatnonzero(self._slot_dof >= 0)
        block = self.green_block(new, self._slot_dof[occupied])
        self._buffer[np.ix_(target, occupied)] = block
        self._buffer[np.ix_(occupied, target)] = block.T
        return self._slot_of[dofs]

    def matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """Mobility ``M`` (2k x 2k) [m/(N s)] and flux weights ``w`` (2k,) [m/(N s)].

        ``v = M F`` are the point velocities [m/s] and ``q = w . F`` the bulk flux [m^2/s]
        for point forces ``F`` (flattened (k, 2), [N/m]) on the fluid.
        """
        rows = self.prepare(points)
        return self.matrix(rows), rows.flux_weights

    def prepare(self, points: ArrayLike) -> "PointRows":
        """The interpolation rows of ``points`` in the buffer's slots, the Green's function
        entries they touch gathered into the buffer, and the flux weights ``w`` (2k,): all
        of :meth:`matrix_and_flux_weights` but the compiled product :meth:`matrix`. The
        coupled step prepares in its main thread (interpreter-bound numpy calls) and
        multiplies in the fluid thread; the buffer must not be prepared for other points
        before :meth:`matrix` of these has returned."""
        cols, vals, dofs = self._region_rows(points)
        self._slots_for(dofs)  # the buffer now holds G at the DOFs C touches
        wall = cols < 0  # weight 0: any slot, any DOF will do
        slots = np.where(wall, 0, self._slot_of[cols])
        w = np.einsum("ij,ij->i", vals, np.where(wall, 0.0, self.g[cols]))
        return PointRows(slots, vals, int(slots.max()) + 1, w)

    def matrix(self, rows: "PointRows") -> NDArray:
        """``M = C G C^T`` (2k x 2k) [m/(N s)] for the rows of :meth:`prepare`: one compiled
        pass (:func:`congruence`) that releases the interpreter lock."""
        return congruence(rows.slots, rows.weights, self._buffer, rows.n_slots)

    def direct_matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """The same as :meth:`matrix_and_flux_weights` by a sparse solve per point DOF
        (the reference the fast route is tested against)."""
        ch = self.channel
        C = ch.interpolation_matrix(points)
        rhs = np.zeros((ch.n_unknowns, C.shape[0]))
        rhs[: ch.n_free_velocity] = C.T.toarray()
        X = ch.solve_rhs(rhs)[: ch.n_free_velocity]
        return C @ X, C @ self.g


@numba.njit(cache=True, nogil=True)
def _combine_rows(cols: NDArray, vals: NDArray, B: NDArray, n: int, i: int, h: NDArray) -> None:
    """``h[:n] = sum_p vals[i, p] B[cols[i, p], :n]``: the leading ``n`` entries of ``B c_i``.

    For the nine nodes of a Q2 row, one pass over ``h`` with the nine rows of ``B`` read
    side by side (one store per entry instead of nine read-modify-writes); any other width
    row by row.
    """
    if cols.shape[1] == 9:
        r0, r1, r2 = B[cols[i, 0]], B[cols[i, 1]], B[cols[i, 2]]
        r3, r4, r5 = B[cols[i, 3]], B[cols[i, 4]], B[cols[i, 5]]
        r6, r7, r8 = B[cols[i, 6]], B[cols[i, 7]], B[cols[i, 8]]
        c0, c1, c2, c3, c4 = vals[i, 0], vals[i, 1], vals[i, 2], vals[i, 3], vals[i, 4]
        c5, c6, c7, c8 = vals[i, 5], vals[i, 6], vals[i, 7], vals[i, 8]
        for s in range(n):
            h[s] = ((c0 * r0[s] + c1 * r1[s] + c2 * r2[s]) + (c3 * r3[s] + c4 * r4[s] + c5 * r5[s])
                    + (c6 * r6[s] + c7 * r7[s] + c8 * r8[s]))
        return
    h[:n] = 0.0
    for p in range(cols.shape[1]):
        c = vals[i, p]
        row = B[cols[i, p]]
        for s in range(n):
            h[s] += c * row[s]


@numba.njit(cache=True, nogil=True)
def congruence(cols: NDArray, vals: NDArray, B: NDArray, n: int) -> NDArray:
    """``C B C^T`` (k x k), exactly symmetric, for a symmetric dense ``B`` and a sparse ``C``
    given by its rows as fixed-width arrays (k, w): ``C[i, cols[i, p]] = vals[i, p]``, with
    every ``cols < n`` (only the leading ``n`` columns of ``B`` are read).

    Four rows at a time: ``h_m = B c_m`` for rows ``i .. i+3``, the combination of the few
    rows of ``B`` each touches (:func:`_combine_rows`), then ``M_mj = c_j . h_m`` for
    ``j >= m``, the four sums of a column ``j`` sharing its loads of ``c_j``; the lower
    triangle mirrored in tiles. Compiled (numba), releasing the interpreter lock (for the
    fluid thread): through scipy's sparse-dense products the same needs the (k x slots)
    intermediate, a transposed copy of it and a symmetrising pass, 2.6x the time of the
    first compiled form (docs/performance.md), which this one takes 0.60-0.65 of.
    The step's buffer fills its lowest free slots first, so ``n`` (one past the highest slot
    in use) stays near the number of DOFs in use, below the buffer's capacity (0.79-0.84 of
    it over 300 steps of a periodic beat of six cilia: the share of ``B`` the first loop
    reads, with the same result to the last bit).
    """
    if n > B.shape[1]:
        raise ValueError("congruence: n exceeds the columns of B")
    k, width = cols.shape
    out = np.empty((k, k))
    H = np.empty((4, n))
    h0, h1, h2, h3 = H[0], H[1], H[2], H[3]
    for i in range(0, k, 4):
        b = min(4, k - i)
        for m in range(b):
            _combine_rows(cols, vals, B, n, i + m, H[m])
        for m in range(b):  # the block's own upper triangle
            for j in range(i + m, i + b):
                acc = 0.0
                for p in range(width):
                    acc += vals[j, p] * H[m, cols[j, p]]
                out[i + m, j] = acc
        if b < 4:
            continue  # the last rows: nothing right of their block
        for j in range(i + 4, k):
            a0 = a1 = a2 = a3 = 0.0
            for p in range(width):
                v, c = vals[j, p], cols[j, p]
                a0 += v * h0[c]
                a1 += v * h1[c]
                a2 += v * h2[c]
                a3 += v * h3[c]
            out[i, j], out[i + 1, j], out[i + 2, j], out[i + 3, j] = a0, a1, a2, a3
    tile = 32
    for i0 in range(0, k, tile):
        for j0 in range(0, i0 + 1, tile):
            for i in range(i0, min(i0 + tile, k)):
                for j in range(j0, min(j0 + tile, i)):
                    out[i, j] = out[j, i]
    return out
