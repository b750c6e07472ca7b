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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._atomic import atomic_path
from .._validate import first_outside, positive
from ..accel import kernel
from ..linalg import CholeskyFactor, factor_with_blocks
from .channel import PeriodicChannel

GREEN_FORMAT = 1  # raised whenever what the stored columns mean changes


class PointRows(NamedTuple):
    """Interpolation rows of 2k point components in the mobility's buffer (:meth:`PointMobility.prepare`):
    ``slots`` and ``weights`` (2k, 9) (``C[i, slot] = weight``), ``n_slots`` one past the
    highest slot in use, the flux weights ``w = C g`` (2k,) [m/(N s)], and ``first`` (2k,):
    the lowest slot of the rows from each row on (where the kernel's ``h`` starts)."""

    slots: NDArray
    weights: NDArray
    n_slots: int
    flux_weights: NDArray
    first: NDArray


#: A node crossing a fluid element edge is an isolated kink of its path (left out of the
#: error estimate, :meth:`PointMobility.kinked_nodes`) when it moves less than this
#: fraction of the element's smaller side over the estimate's four states: it then takes a
#: dozen steps or more to cross an element.
KINK_ISOLATION = 0.25


class PointMobility:
    """Fast mobility and flux weights for point forces below ``reach_height`` [m]; the fluid
    method of the point collocation (:meth:`factor`, :meth:`kinked_nodes`).

    Precompute cost: one solve per velocity DOF of one cell below the reach (in chunks
    of ``chunk`` right-hand sides); memory ``nbytes`` = 8 x (region DOFs of all cells) x
    (region DOFs of one cell).
    """

    #: the channel drivings the point collocation couples to: all
    drivings = ("none", "pressure_gradient", "flux")
    #: nothing of the mobility's numerics is known to make the contact response fail (its
    #: singular sets are regularised by the contact compliance)
    contact_advice = ""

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

    def _region_rows(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """The rows of ``C`` at the points (:meth:`PeriodicChannel.interpolation_rows`), the
        points checked to lie in the region."""
        cols, vals = self.channel.interpolation_rows(points)  # points checked finite, 0 <= y <= H
        y = np.asarray(points, dtype=float)[:, 1]
        k = first_outside(y, -np.inf, self.reach_height)
        if k >= 0:
            raise ValueError(f"points[{k}] has y = {y[k]} above the mobility's reach_height = {self.reach_height}")
        return cols, vals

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
        self._top = 0  # slots [0, top) hold a DOF each; the rest are free
        self._grouped_work = 0  # the kernel's first-loop work just after the last regrouping

    def _slots_for(self, cols: NDArray) -> tuple[NDArray, int, NDArray]:
        """The buffer slots (2k, 9) of the rows ``cols`` (free DOFs, -1 at wall nodes), one
        past the highest of them and the lowest of the rows from each row on
        (:class:`PointRows`), the Green's function entries between them gathered, only for
        DOFs new to the buffer.

        Between time steps the points move by a small fraction of an element, so the set
        of touched DOFs changes by a few entries; only their rows and columns of ``G`` are
        gathered, into the slots above the highest in use. The kernel's first loop forms,
        for the rows from ``i`` on, ``h`` only from the lowest slot they touch
        (:func:`congruence`), so its work depends on the layout: least when the slots
        follow the order in which the rows (cilium by cilium, node by node) first touch
        their DOFs. That is the layout of a fresh buffer, and the buffer is regrouped
        into it (:meth:`_regroup`, no gathering from ``G``) when the work has grown by
        ``REGROUP_AFTER`` of what it was just after the last regrouping (stale and new
        DOFs in between), or when there is no free slot left for the new DOFs. A wall
        node's entry (weight 0) gets a slot its row uses anyway.
        """
        order = _first_touched(cols, self.n_region)
        if not hasattr(self, "_buffer") or order.size > self._slot_dof.size:
            self._reset_slots(capacity=int(1.25 * order.size) + 32)
        held, new = _held_and_new(order, self._slot_of)
        if self._top + new.size > self._slot_dof.size:
            self._regroup(held)  # the DOFs new to the buffer stay the same
        self._gather(new)
        slots, work, n_slots, first = _row_slots(cols, self._slot_of)
        if self._grouped_work == 0:
            self._grouped_work = work
        elif work > (1.0 + self.REGROUP_AFTER) * self._grouped_work:
            self._regroup(order)
            slots, self._grouped_work, n_slots, first = _row_slots(cols, self._slot_of)
        return slots, n_slots, first

    #: relative growth of the mobility kernel's work (stale and new DOFs out of order) that
    #: makes the buffer regroup: 0.2 regroups about once in 100 steps of a periodic six-cilium beat
    REGROUP_AFTER = 0.2

    def _gather(self, new: NDArray) -> None:
        """``G`` between the DOFs ``new`` and all held ones, into the slots from the top on."""
        if new.size == 0:
            return
        target = self._top + np.arange(new.size)
        self._slot_dof[target] = new
        self._slot_of[new] = target
        self._top += new.size
        block = self._symmetric_block(new, self._slot_dof[: self._top])
        self._buffer[target, : self._top] = block
        self._buffer[: self._top, target] = block.T

    def _symmetric_block(self, rows: NDArray, cols: NDArray) -> NDArray:
        """``G[rows, cols]`` made exactly symmetric: each pair's entry taken as ``G[a, b]``
        with ``a <= b`` (the precomputed ``G`` is symmetric to round-off, its columns solved
        apart). The buffer's entries then depend on the DOFs alone, not on the order in
        which they were gathered, so a layout rebuilt from a checkpoint holds the same bits."""
        forward = self.green_block(rows, cols)
        backward = self.green_block(cols, rows).T
        return np.where(rows[:, None] <= cols[None, :], forward, backward)

    def _regroup(self, keep: NDArray) -> None:
        """Move the held DOFs ``keep`` into the slots ``0 .. keep.size - 1`` in that order,
        their ``G`` entries with them (a permuted copy in the buffer); the other DOFs are
        let go."""
        old = self._slot_of[keep]
        _permute_into(self._buffer, old)
        self._slot_of[self._slot_dof[: self._top]] = -1
        self._slot_dof[: self._top] = -1
        self._slot_dof[: keep.size] = keep
        self._slot_of[keep] = np.arange(keep.size)
        self._top = keep.size
        self._grouped_work = 0

    def matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """Mobility ``M`` (2k x 2k) [m/(N s)] and flux weights ``w`` (2k,) [m/(N s)].

        ``v = M F`` are the point velocities [m/s] and ``q = w . F`` the bulk flux [m^2/s]
        for point forces ``F`` (flattened (k, 2), [N/m]) on the fluid.
        """
        rows = self.prepare(points)
        return self.matrix(rows), rows.flux_weights

    def prepare(self, points: ArrayLike) -> PointRows:
        """The interpolation rows of ``points`` in the buffer's slots, the Green's function
        entries they touch gathered into the buffer, and the flux weights ``w`` (2k,): all
        of :meth:`matrix_and_flux_weights` but the compiled product :meth:`matrix`."""
        cols, vals = self._region_rows(points)
        slots, n_slots, first = self._slots_for(cols)  # the buffer now holds G at the DOFs C touches
        return PointRows(slots, vals, n_slots, _flux_weights(cols, vals, self.g), first)

    def matrix(self, rows: PointRows) -> NDArray:
        """``M = C G C^T`` (2k x 2k) [m/(N s)] for the rows of :meth:`prepare`: one compiled
        pass (:func:`congruence`)."""
        return congruence(rows.slots, rows.weights, self._buffer, rows.n_slots)

    def upper_rows(self, rows: PointRows, out: NDArray, r0: int, r1: int) -> NDArray:
        """Rows ``r0 .. r1 - 1`` of the upper triangle (``j >= i``) of :meth:`matrix` into
        ``out`` (2k, 2k), nothing else of it written; returns ``out``. ``r0`` and ``r1`` are
        multiples of four, or 2k (:func:`congruence_rows`, compiled): the coupled step needs
        only the upper triangle, for its Cholesky factor."""
        congruence_rows(rows.slots, rows.weights, self._buffer, rows.n_slots, rows.first, r0, r1, out)
        return out

    def factor(self, points: ArrayLike, T_blocks: NDArray) -> CholeskyFactor:
        """The coupled system ``M + T`` at ``points`` (k, 2) [m] with the beams' response
        ``T_blocks`` (c, 2n, 2n) [m/(N s)], Cholesky factorised
        (:class:`~magcilia.coupling.solve.FluidMethod`); ``numpy.linalg.LinAlgError`` where it
        is not positive definite (the time step too large for the shape)."""
        rows = self.prepare(points)
        k = rows.flux_weights.size
        M = self.upper_rows(rows, np.zeros((k, k)), 0, k)  # the lower triangle is not read, but added to
        try:
            L = factor_with_blocks(M, T_blocks)
        except np.linalg.LinAlgError as err:
            raise np.linalg.LinAlgError(f"the coupled system is not positive definite ({err}); the time step is "
                                        "too large for this shape") from err
        return CholeskyFactor(L, np.asarray(points, dtype=float), rows.flux_weights)

    def state_arrays(self) -> dict[str, NDArray]:
        """The buffer's layout for a checkpoint (:class:`~magcilia.coupling.solve.FluidMethod`):
        the DOF of each slot (-1: free), its capacity, and the kernel work at the last
        regrouping. The layout follows the history of the points and sets the order of the
        kernel's sums, so a resumed run needs it to repeat the same bits."""
        if not hasattr(self, "_buffer"):
            return {"slot_dof": np.zeros(0, dtype=np.int64), "grouped_work": np.int64(0)}
        return {"slot_dof": self._slot_dof.copy(), "grouped_work": np.int64(self._grouped_work)}

    def restore_state(self, saved: dict[str, NDArray]) -> None:
        """The buffer as :meth:`state_arrays` saved it: the same slots, ``G`` gathered into
        them afresh (the same entries). ``ValueError`` where ``saved`` is not a layout of
        this channel's DOFs."""
        slot_dof = np.asarray(saved["slot_dof"])
        if slot_dof.size == 0:
            if hasattr(self, "_buffer"):
                del self._buffer
            return
        top = int(np.count_nonzero(slot_dof >= 0))
        held = slot_dof[:top]
        if (slot_dof.ndim != 1 or slot_dof.dtype.kind not in "iu" or np.any(slot_dof[top:] != -1)
                or held.size and (held.min() < 0 or held.max() >= self.n_region)
                or np.unique(held).size != top):
            raise ValueError(f"slot_dof is not a buffer layout of this channel's {self.n_region} DOFs")
        self._reset_slots(capacity=slot_dof.size)
        self._slot_dof[:] = slot_dof
        self._slot_of[held] = np.arange(top)
        self._top = top
        self._grouped_work = int(saved["grouped_work"])
        self._buffer[:top, :top] = self._symmetric_block(held, held)

    @property
    def reach(self) -> float:
        """The highest a point may lie [m]: ``reach_height``."""
        return self.reach_height

    def kinked_nodes(self, paths: NDArray) -> NDArray:
        """Mask (n_cilia, n_free nodes) of the nodes whose paths have an isolated kink within
        ``paths``, the free nodes' positions in successive states (n_states, n_cilia, n_free
        nodes, 2) [m]: a node that changes fluid element while it moves less than
        :data:`KINK_ISOLATION` of that element's smaller side over the states, and its two
        neighbours on the beam.

        The Q2 velocity is only continuous across an element edge, so the mobility, and with
        it the acceleration of a node, jumps where the node crosses one (its neighbours
        follow through the beam's stiffness). A third divided difference across such a jump
        ``[a]`` reads ``[a] / dt``: an estimate ``|gamma - 1/2| dt [a]`` of one step's
        velocity error, where the error of the smooth path is ``O(dt^2)``. It does not
        accumulate (one step per crossing, and the position error it leaves is
        ``O(dt^2 [a])``), but a controller that heeds it cuts the step to a fraction of a
        microsecond while the tip sweeps across the mesh in the fast flip of every beat.
        A node that crosses an element in a few steps is not kinked at isolated steps: its
        path is resolved too coarsely for the mesh, and it keeps its estimate."""
        cells, size = self.channel.element_of(paths.reshape(-1, 2))
        cells, size = cells.reshape(paths.shape[:-1]), size.reshape(paths.shape[:-1])
        travel = np.hypot(*np.moveaxis(paths[-1] - paths[0], -1, 0))
        isolated = travel < KINK_ISOLATION * np.minimum(size[0], size[-1])
        crossed = np.any(cells[1:] != cells[0], axis=0) & isolated
        kinked = crossed.copy()
        kinked[:, 1:] |= crossed[:, :-1]
        kinked[:, :-1] |= crossed[:, 1:]
        return kinked

    def direct_matrix_and_flux_weights(self, points: ArrayLike) -> tuple[NDArray, NDArray]:
        """The same as :meth:`matrix_and_flux_weights` by a sparse solve per point DOF
        (the reference the fast route is tested against,
        :meth:`~magcilia.fluid.PeriodicChannel.point_mobility`)."""
        return self.channel.point_mobility(points)


@kernel
def _first_touched(cols: NDArray, n_dofs: int) -> NDArray:
    """The DOFs (>= 0) of ``cols`` (k, w) in the order rows ``0, 1, ...`` first touch them."""
    seen = np.zeros(n_dofs, dtype=np.bool_)
    order = np.empty(cols.size, dtype=np.int64)
    found = 0
    for i in range(cols.shape[0]):
        for p in range(cols.shape[1]):
            d = cols[i, p]
            if d >= 0 and not seen[d]:
                seen[d] = True
                order[found] = d
                found += 1
    return order[:found]


@kernel
def _held_and_new(order: NDArray, slot_of: NDArray) -> tuple[NDArray, NDArray]:
    """The DOFs of ``order`` that hold a slot (``slot_of[dof] >= 0``) and those that do not,
    each in the order given."""
    held = np.empty(order.size, dtype=np.int64)
    new = np.empty(order.size, dtype=np.int64)
    n_held = n_new = 0
    for d in order:
        if slot_of[d] >= 0:
            held[n_held] = d
            n_held += 1
        else:
            new[n_new] = d
            n_new += 1
    return held[:n_held], new[:n_new]


@kernel
def _flux_weights(cols: NDArray, vals: NDArray, g: NDArray) -> NDArray:
    """``w = C g`` (2k,) [m/(N s)] from the rows of ``C`` as (2k, 9) DOFs ``cols`` (-1 at a
    wall node, no term) and weights ``vals``: the flux of unit point forces."""
    w = np.zeros(cols.shape[0])
    for i in range(cols.shape[0]):
        for p in range(cols.shape[1]):
            if cols[i, p] >= 0:
                w[i] += vals[i, p] * g[cols[i, p]]
    return w


@kernel
def _row_slots(cols: NDArray, slot_of: NDArray) -> tuple[NDArray, int, int, NDArray]:
    """The slots (k, w) of the DOFs ``cols`` (``slot_of[dof]``); a wall entry (-1, weight 0)
    gets the highest slot of its row (0 in a row of wall entries only), so that it lies in
    the range the kernel forms. With it, the work of :func:`congruence`'s first loop: the
    entries of ``h`` it forms, ``sum`` over blocks of four rows of ``(n - lowest slot of
    the rows from the block on) x rows``; ``n``, one past the highest slot; and the lowest
    slot of the rows from each row on (:func:`_lowest_from`)."""
    k, width = cols.shape
    slots = np.empty((k, width), dtype=np.int64)
    n = 0
    for i in range(k):
        top = 0
        for p in range(width):
            if cols[i, p] >= 0:
                top = max(top, slot_of[cols[i, p]])
        for p in range(width):
            slots[i, p] = slot_of[cols[i, p]] if cols[i, p] >= 0 else top
        n = max(n, top + 1)
    first = _lowest_from(slots)
    work = 0
    for i in range(0, k, 4):
        work += (n - first[i]) * min(4, k - i)
    return slots, work, n, first


@kernel
def _lowest_from(cols: NDArray) -> NDArray:
    """``first[i]``: the lowest entry of the rows ``i, i+1, ...`` of ``cols`` (k, w)."""
    k, width = cols.shape
    first = np.empty(k, dtype=np.int64)
    low = np.iinfo(np.int64).max
    for i in range(k - 1, -1, -1):
        for p in range(width):
            low = min(low, cols[i, p])
        first[i] = low
    return first


@kernel
def _permute_into(B: NDArray, old: NDArray) -> None:
    """``B[:m, :m] = B[old][:, old]`` (m = old.size), through a temporary of the rows."""
    m = old.size
    rows = np.empty((m, m))
    for a in range(m):
        src = B[old[a]]
        dst = rows[a]
        for b in range(m):
            dst[b] = src[old[b]]
    for a in range(m):
        B[a, :m] = rows[a]


@kernel
def _combine_rows(cols: NDArray, vals: NDArray, B: NDArray, lo: int, n: int, i: int, h: NDArray) -> None:
    """``h[lo:n] = sum_p vals[i, p] B[cols[i, p], lo:n]``: entries ``lo .. n-1`` of ``B c_i``.

    For the nine nodes of a Q2 row, one pass over ``h`` with the nine rows of ``B`` read
    side by side (one store per entry instead of nine read-modify-writes); any other width
    row by row. (Slices that start at 0, so that the loop vectorises.)
    """
    g = h[lo:n]
    if cols.shape[1] == 9:
        r0, r1, r2 = B[cols[i, 0], lo:n], B[cols[i, 1], lo:n], B[cols[i, 2], lo:n]
        r3, r4, r5 = B[cols[i, 3], lo:n], B[cols[i, 4], lo:n], B[cols[i, 5], lo:n]
        r6, r7, r8 = B[cols[i, 6], lo:n], B[cols[i, 7], lo:n], B[cols[i, 8], lo:n]
        c0, c1, c2, c3, c4 = vals[i, 0], vals[i, 1], vals[i, 2], vals[i, 3], vals[i, 4]
        c5, c6, c7, c8 = vals[i, 5], vals[i, 6], vals[i, 7], vals[i, 8]
        for s in range(n - lo):
            g[s] = ((c0 * r0[s] + c1 * r1[s] + c2 * r2[s]) + (c3 * r3[s] + c4 * r4[s] + c5 * r5[s])
                    + (c6 * r6[s] + c7 * r7[s] + c8 * r8[s]))
        return
    g[:] = 0.0
    for p in range(cols.shape[1]):
        c = vals[i, p]
        row = B[cols[i, p], lo:n]
        for s in range(n - lo):
            g[s] += c * row[s]


@kernel
def _combine_two_rows(cols: NDArray, vals: NDArray, B: NDArray, lo: int, n: int, i: int, j: int,
                      hi: NDArray, hj: NDArray) -> None:
    """:func:`_combine_rows` for two Q2 rows ``i`` and ``j`` with the same nine columns (the
    same component at two points in one fluid element) in one pass over the nine rows of
    ``B``: half the reads of ``B``, each entry of ``h`` the same sum to the last bit."""
    gi, gj = hi[lo:n], hj[lo:n]
    r0, r1, r2 = B[cols[i, 0], lo:n], B[cols[i, 1], lo:n], B[cols[i, 2], lo:n]
    r3, r4, r5 = B[cols[i, 3], lo:n], B[cols[i, 4], lo:n], B[cols[i, 5], lo:n]
    r6, r7, r8 = B[cols[i, 6], lo:n], B[cols[i, 7], lo:n], B[cols[i, 8], lo:n]
    a0, a1, a2, a3, a4 = vals[i, 0], vals[i, 1], vals[i, 2], vals[i, 3], vals[i, 4]
    a5, a6, a7, a8 = vals[i, 5], vals[i, 6], vals[i, 7], vals[i, 8]
    b0, b1, b2, b3, b4 = vals[j, 0], vals[j, 1], vals[j, 2], vals[j, 3], vals[j, 4]
    b5, b6, b7, b8 = vals[j, 5], vals[j, 6], vals[j, 7], vals[j, 8]
    for s in range(n - lo):
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = r0[s], r1[s], r2[s], r3[s], r4[s], r5[s], r6[s], r7[s], r8[s]
        gi[s] = ((a0 * x0 + a1 * x1 + a2 * x2) + (a3 * x3 + a4 * x4 + a5 * x5) + (a6 * x6 + a7 * x7 + a8 * x8))
        gj[s] = ((b0 * x0 + b1 * x1 + b2 * x2) + (b3 * x3 + b4 * x4 + b5 * x5) + (b6 * x6 + b7 * x7 + b8 * x8))


@kernel
def _same_columns(cols: NDArray, i: int, j: int) -> bool:
    """Whether rows ``i`` and ``j`` of ``cols`` are equal, entry by entry."""
    for p in range(cols.shape[1]):
        if cols[i, p] != cols[j, p]:
            return False
    return True


@kernel
def congruence(cols: NDArray, vals: NDArray, B: NDArray, n: int) -> NDArray:
    """``C B C^T`` (k x k), exactly symmetric, for a symmetric dense ``B`` and a sparse ``C``
    given by its rows as fixed-width arrays (k, w): ``C[i, cols[i, p]] = vals[i, p]``, with
    every ``cols < n`` (only the leading ``n`` columns of ``B`` are read).

    The upper triangle by :func:`congruence_rows` (all rows), the lower one mirrored in
    tiles. Compiled, releasing the interpreter lock (for the fluid thread): through
    scipy's sparse-dense products the same needs the (k x slots) intermediate, a
    transposed copy of it and a symmetrising pass (``benchmarks/bench_kernels.py`` measures
    the dense-product route against it).
    """
    k = cols.shape[0]
    out = np.empty((k, k))
    congruence_rows(cols, vals, B, n, _lowest_from(cols), 0, k, out)
    tile = 32
    for i0 in range(0, k, tile):
        for j0 in range(0, i0 + 1, tile):
            for i in range(i0, min(i0 + tile, k)):
                for j in range(j0, min(j0 + tile, i)):
                    out[i, j] = out[j, i]
    return out


@kernel
def congruence_rows(cols: NDArray, vals: NDArray, B: NDArray, n: int, first: NDArray, r0: int, r1: int,
                    out: NDArray) -> None:
    """Rows ``r0 .. r1 - 1`` of the upper triangle (``j >= i``) of ``C B C^T`` into ``out``
    (k, k), as in :func:`congruence`; ``first = _lowest_from(cols)``, ``r0`` and ``r1``
    multiples of four (or ``>= k``: an empty range from ``r0 = k``). Nothing else of
    ``out`` is written, so that two threads can form disjoint row ranges of one matrix at
    once, with the same numbers as one call for all rows.

    Four rows at a time: ``h_m = B c_m`` for rows ``i .. i+3``, the combination of the few
    rows of ``B`` each touches (:func:`_combine_rows`), then ``M_mj = c_j . h_m`` for
    ``j >= m``, the four sums of a column ``j`` sharing its loads of ``c_j``. The rows from
    ``i`` on read ``h`` only at their own slots, so the block of rows ``i .. i+3`` forms
    ``h`` only from the lowest slot any row from ``i`` on touches (``first[i]``): about
    half of the first loop's work where the slots follow the order in which the rows
    first touch them (the step's buffer, :meth:`PointMobility._slots_for`), with the same
    result to the last bit in any layout. The rows ``i, i+2`` (and ``i+1, i+3``) are one
    component at two neighbouring points; where both lie in one fluid element (about half
    the pairs of a six-cilium step) they share their nine rows of ``B``, read once for
    both (:func:`_combine_two_rows`: 0.85 of the kernel's time, the same numbers).
    """
    if n > B.shape[1]:
        raise ValueError("congruence: n exceeds the columns of B")
    k, width = cols.shape
    if (r0 % 4 != 0 and r0 < k) or (r1 % 4 != 0 and r1 < k):
        raise ValueError("congruence_rows: r0 and r1 must be multiples of 4 (or >= k)")
    H = np.empty((4, n))
    h0, h1, h2, h3 = H[0], H[1], H[2], H[3]
    for i in range(r0, min(r1, k), 4):
        b = min(4, k - i)
        lo = first[i]
        if b == 4 and width == 9:  # rows i, i+2 (and i+1, i+3): one component at two points
            for m in range(2):
                if _same_columns(cols, i + m, i + m + 2):  # in one element: B read once for both
                    _combine_two_rows(cols, vals, B, lo, n, i + m, i + m + 2, H[m], H[m + 2])
                else:
                    _combine_rows(cols, vals, B, lo, n, i + m, H[m])
                    _combine_rows(cols, vals, B, lo, n, i + m + 2, H[m + 2])
        else:
            for m in range(b):
                _combine_rows(cols, vals, B, lo, n, i + m, H[m])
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
