"""Co-rotational, geometrically nonlinear plane beams with a linearly tapered section.

Kinematics (Crisfield, *Non-linear finite element analysis of solids and structures*,
vol. 1, ch. 7): each 2-node element carries nodal DOFs ``(x, y, theta)`` at both ends
(theta = the absolute rotation of the cross-section, unbounded). Its chord has current
length ``l`` and angle ``beta``; the rigid rotation of the chord is removed and the
deformation is measured by three local quantities

    u_l = l - l0,    theta_1l = theta_1 - beta - (theta_1^0 - beta^0),    theta_2l = ...

which stay small (small strains), while the chord may rotate arbitrarily: the
formulation is exact for large rotations. The local forces follow linear Euler-Bernoulli
theory with the exact tapered stiffness,

    N = (E / l0^2) int A dx * u_l,          [M1, M2] = K_b [theta_1l, theta_2l],
    K_b[i, j] = int_0^l0 E I(x) phi_i''(x) phi_j''(x) dx   (Hermite rotation functions),

with ``A = h`` and ``I = h^3 / 12`` per unit depth and ``h`` linear in x (3-point Gauss
integrates the cubic ``E I`` times the quadratic ``phi'' phi''`` exactly). Global internal
forces ``f = B^T [N, M1, M2]``; the consistent tangent is

    K_t = B^T D B + (N / l) z z^T + ((M1 + M2) / l^2) (r z^T + z r^T),

``r = [-c, -s, 0, c, s, 0]``, ``z = [s, -c, 0, -s, c, 0]``. The consistent mass matrix
(linear axial, Hermite transverse interpolation, ``rho A(x)`` linear; 4-point Gauss, exact)
is rotated into the current chord frame at the start of each step.

Arrays are vectorised over all cilia and all elements: configurations have shape
``(n_cilia, n_nodes, 3)``; element arrays ``(n_cilia, n_elements, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import non_negative, positive, positive_int
from ..accel import kernel

_GAUSS3 = np.polynomial.legendre.leggauss(3)
_GAUSS4 = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class CiliumGeometry:
    """One cilium: length ``length`` [m], thickness ``h0`` at the clamp to ``h1`` at the tip [m],
    Young's modulus ``youngs_modulus`` [Pa], density ``density`` [kg/m^3].

    ``h1 > h0`` (thicker at the tip) is allowed; both must be > 0.
    """

    length: float = 100e-6
    h0: float = 2e-6
    h1: float = 1e-6
    youngs_modulus: float = 1e6
    density: float = 1600.0

    def __post_init__(self) -> None:
        positive("length", self.length)
        positive("h0", self.h0)
        positive("h1", self.h1)
        positive("youngs_modulus", self.youngs_modulus)
        non_negative("density", self.density)

    def thickness(self, s: ArrayLike) -> NDArray:
        """Thickness ``h(s) = h0 + (h1 - h0) s / L`` [m] at arc length ``s`` [m]."""
        return self.h0 + (self.h1 - self.h0) * np.asarray(s) / self.length

    def bending_stiffness(self, s: ArrayLike) -> NDArray:
        """``E I(s) = E h(s)^3 / 12`` per unit depth [N m]."""
        return self.youngs_modulus * self.thickness(s) ** 3 / 12.0


def _hermite(xi: NDArray, l0: NDArray) -> tuple[NDArray, NDArray]:
    """Hermite cubics and their second derivatives at ``xi`` in [0, 1] for element length ``l0``.

    Returns ``N`` with shape (..., 4) for (v1, theta1, v2, theta2), and ``d2N/dx2`` of the
    two rotation functions, shape (..., 2).
    """
    N = np.stack(
        [
            1 - 3 * xi**2 + 2 * xi**3,
            l0 * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3,
            l0 * (-(xi**2) + xi**3),
        ],
        axis=-1,
    )
    d2 = np.stack([(6 * xi - 4) / l0, (6 * xi - 2) / l0], axis=-1)
    return N, d2


class CiliaBeams:
    """``n_cilia`` identical cilia of ``n_elements`` co-rotational elements each.

    ``bases`` (n_cilia, 2) are the clamped base positions [m] and ``clamp_angle`` the
    clamp (rest tangent) angle [rad] measured from +x (0: lying along the wall in +x).
    The rest shape is straight. DOFs of node ``i`` are ``3 i + (0, 1, 2) = (x, y, theta)``;
    the clamped node 0 is fixed, so the free DOFs are ``3 .. 3 n_nodes - 1``.
    """

    def __init__(
        self,
        geometry: CiliumGeometry,
        n_elements: int,
        bases: ArrayLike,
        clamp_angle: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.n_elements = positive_int("n_elements", n_elements)
        b = np.atleast_2d(np.asarray(bases, dtype=float))
        if b.ndim != 2 or b.shape[1] != 2 or not np.all(np.isfinite(b)):
            raise ValueError(f"bases must have shape (n_cilia, 2), got {np.shape(bases)}")
        self.bases = b
        self.clamp_angle = float(clamp_angle)
        self.n_cilia = b.shape[0]
        self.n_nodes = self.n_elements + 1
        self.n_dofs = 3 * self.n_nodes
        self.n_free = self.n_dofs - 3
        self.l0 = geometry.length / self.n_elements
        self.s_nodes = np.linspace(0.0, geometry.length, self.n_nodes)
        self.q_rest = self.straight_configuration()
        beta0 = self.chords(self.q_rest)[3]  # rest rotations of the nodes against their chords
        self._rest_rotation = (self.q_rest[:, :-1, 2] - beta0, self.q_rest[:, 1:, 2] - beta0)

    # --- reference state ------------------------------------------------------------
    def straight_configuration(self) -> NDArray:
        """Straight rest configuration ``(n_cilia, n_nodes, 3)`` along the clamp angle."""
        q = np.empty((self.n_cilia, self.n_nodes, 3))
        c, s = np.cos(self.clamp_angle), np.sin(self.clamp_angle)
        q[..., 0] = self.bases[:, None, 0] + c * self.s_nodes[None, :]
        q[..., 1] = self.bases[:, None, 1] + s * self.s_nodes[None, :]
        q[..., 2] = self.clamp_angle
        return q

    @cached_property
    def element_thickness(self) -> NDArray:
        """Mid-element thickness (n_elements,) [m]."""
        return self.geometry.thickness(0.5 * (self.s_nodes[1:] + self.s_nodes[:-1]))

    @cached_property
    def element_area(self) -> NDArray:
        """Exact element volume per unit depth ``int h ds`` (n_elements,) [m^2]."""
        return self.element_thickness * self.l0  # h is linear: midpoint rule is exact

    @cached_property
    def axial_stiffness(self) -> NDArray:
        """``E int A dx / l0^2`` (n_elements,) [N/m]."""
        return self.geometry.youngs_modulus * self.element_area / self.l0**2

    @cached_property
    def bending_matrix(self) -> NDArray:
        """Local 2x2 bending stiffness ``int E I phi_i'' phi_j''`` (n_elements, 2, 2) [N m]."""
        xg, wg = _GAUSS3
        xi = 0.5 * (xg + 1.0)
        s = self.s_nodes[:-1, None] + xi[None, :] * self.l0  # (ne, 3)
        EI = self.geometry.bending_stiffness(s)
        _, d2 = _hermite(xi, self.l0)  # (3, 2)
        w = 0.5 * wg * self.l0
        return np.einsum("eg,g,gi,gj->eij", EI, w, d2, d2)

    @cached_property
    def local_mass(self) -> NDArray:
        """Consistent local mass (n_elements, 6, 6) for (u1, v1, t1, u2, v2, t2) [kg/m]."""
        xg, wg = _GAUSS4
        xi = 0.5 * (xg + 1.0)
        s = self.s_nodes[:-1, None] + xi[None, :] * self.l0
        rhoA = self.geometry.density * self.geometry.thickness(s)  # (ne, 4)
        Nh, _ = _hermite(xi, self.l0)  # (4, 4)
        Na = np.stack([1 - xi, xi], axis=-1)  # (4, 2)
        w = 0.5 * wg * self.l0
        axial = np.einsum("eg,g,gi,gj->eij", rhoA, w, Na, Na)
        trans = np.einsum("eg,g,gi,gj->eij", rhoA, w, Nh, Nh)
        m = np.zeros((self.n_elements, 6, 6))
        ia, it = np.array([0, 3]), np.array([1, 2, 4, 5])
        m[:, ia[:, None], ia[None, :]] = axial
        m[:, it[:, None], it[None, :]] = trans
        return m

    # --- element kinematics ---------------------------------------------------------
    def chords(self, q: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Chord length ``l``, cosine, sine and angle ``beta`` of every element, (n_cilia, ne)."""
        d = q[:, 1:, :2] - q[:, :-1, :2]
        l = np.hypot(d[..., 0], d[..., 1])
        c, s = d[..., 0] / l, d[..., 1] / l
        return l, c, s, np.arctan2(s, c)

    def local_deformation(self, q: NDArray, chords: tuple | None = None) -> tuple[NDArray, NDArray, NDArray]:
        """``(u_l, theta_1l, theta_2l)`` of every element, each (n_cilia, ne); ``chords`` of
        ``q`` if already computed."""
        l, c, s, beta = self.chords(q) if chords is None else chords
        t1 = _wrap(q[:, :-1, 2] - beta) - self._rest_rotation[0]
        t2 = _wrap(q[:, 1:, 2] - beta) - self._rest_rotation[1]
        return l - self.l0, t1, t2

    def _b_vectors(self, l, c, s):
        zero = np.zeros_like(c)
        r = np.stack([-c, -s, zero, c, s, zero], axis=-1)
        z = np.stack([s, -c, zero, -s, c, zero], axis=-1)
        return r, z

    def element_forces(self, q: NDArray, chords: tuple | None = None) -> tuple[NDArray, NDArray]:
        """Global element internal forces (n_cilia, ne, 6) and local forces (n_cilia, ne, 3)."""
        chords = self.chords(q) if chords is None else chords
        l, c, s, _ = chords
        ul, t1, t2 = self.local_deformation(q, chords)
        N = self.axial_stiffness * ul
        Mb = np.einsum("eij,cej->cei", self.bending_matrix, np.stack([t1, t2], axis=-1))
        r, z = self._b_vectors(l, c, s)
        e3 = np.zeros(6)
        e3[2], e6 = 1.0, np.zeros(6)
        e6[5] = 1.0
        B1 = -z / l[..., None] + e3  # row of theta_1l:  [-s/l, c/l, 1, s/l, -c/l, 0]
        B2 = -z / l[..., None] + e6
        f = r * N[..., None] + B1 * Mb[..., 0:1] + B2 * Mb[..., 1:2]
        return f, np.stack([N, Mb[..., 0], Mb[..., 1]], axis=-1)

    def element_tangents(self, q: NDArray) -> NDArray:
        """Consistent element tangent stiffness (n_cilia, ne, 6, 6) [N/m, N, N m]."""
        return self._forces_and_tangents(q)[1]

    def _forces_and_tangents(self, q: NDArray) -> tuple[NDArray, NDArray]:
        """Element internal forces (n_cilia, ne, 6) and tangents (n_cilia, ne, 6, 6) from one
        evaluation of the chords."""
        chords = self.chords(q)
        l, c, s, _ = chords
        fe, fl = self.element_forces(q, chords)
        r, z = self._b_vectors(l, c, s)
        B = np.empty(l.shape + (3, 6))
        B[..., 0, :] = r
        B[..., 1, :] = -z / l[..., None]
        B[..., 2, :] = -z / l[..., None]
        B[..., 1, 2] += 1.0
        B[..., 2, 5] += 1.0
        D = np.zeros(l.shape + (3, 3))
        D[..., 0, 0] = self.axial_stiffness
        D[..., 1:, 1:] = self.bending_matrix
        K = np.swapaxes(B, -1, -2) @ D @ B
        zz = z[..., :, None] * z[..., None, :]
        rz = r[..., :, None] * z[..., None, :]
        K += (fl[..., 0] / l)[..., None, None] * zz
        K += ((fl[..., 1] + fl[..., 2]) / l**2)[..., None, None] * (rz + np.swapaxes(rz, -1, -2))
        return fe, K

    def element_masses(self, q: NDArray) -> NDArray:
        """Consistent element mass in the current chord frame (n_cilia, ne, 6, 6) [kg/m]."""
        _, c, s, _ = self.chords(q)
        T = np.zeros(c.shape + (6, 6))
        for k in (0, 3):
            T[..., k, k], T[..., k, k + 1] = c, s
            T[..., k + 1, k], T[..., k + 1, k + 1] = -s, c
            T[..., k + 2, k + 2] = 1.0
        return np.swapaxes(T, -1, -2) @ self.local_mass @ T

    # --- assembly -------------------------------------------------------------------
    def assemble_vector(self, fe: NDArray) -> NDArray:
        """Sum element vectors (n_cilia, ne, 6) into nodal vectors (n_cilia, n_dofs)."""
        out = np.zeros((fe.shape[0], self.n_dofs))
        out[:, : 3 * self.n_elements] += fe[..., :3].reshape(fe.shape[0], -1)
        out[:, 3:] += fe[..., 3:].reshape(fe.shape[0], -1)
        return out

    @cached_property
    def _assembly_index(self) -> list[tuple[NDArray, NDArray]]:
        """Per parity of the elements (those of one parity share no node): the elements and
        the flat positions of their 6 x 6 entries in an (n_dofs, n_dofs) matrix."""
        out = []
        for parity in (0, 1):
            e = np.arange(parity, self.n_elements, 2)
            idx = 3 * e[:, None] + np.arange(6)[None, :]  # (ne', 6)
            out.append((e, (idx[:, :, None] * self.n_dofs + idx[:, None, :]).reshape(-1)))
        return out

    def assemble_matrix(self, ke: NDArray) -> NDArray:
        """Sum element matrices (n_cilia, ne, 6, 6) into dense (n_cilia, n_dofs, n_dofs)."""
        nc = ke.shape[0]
        out = np.zeros((nc, self.n_dofs * self.n_dofs))
        for e, flat in self._assembly_index:  # no repeated index within a parity: plain add
            out[:, flat] += ke[:, e].reshape(nc, -1)
        return out.reshape(nc, self.n_dofs, self.n_dofs)

    def internal_force(self, q: NDArray) -> NDArray:
        """Nodal internal forces (n_cilia, n_dofs) [N/m per unit depth; moments N m/m]."""
        return self.assemble_vector(self.element_forces(q)[0])

    def tangent_stiffness(self, q: NDArray) -> NDArray:
        return self.assemble_matrix(self.element_tangents(q))

    def internal_force_and_tangent(self, q: NDArray) -> tuple[NDArray, NDArray]:
        """Nodal internal forces (n_cilia, n_dofs) and tangent stiffness (n_cilia, n_dofs,
        n_dofs) at ``q``, sharing one evaluation of the element kinematics."""
        fe, ke = self._forces_and_tangents(q)
        return self.assemble_vector(fe), self.assemble_matrix(ke)

    def mass_matrix(self, q: NDArray) -> NDArray:
        return self.assemble_matrix(self.element_masses(q))

    def couple_load(self, couple_per_length: NDArray) -> NDArray:
        """Nodal moments of a distributed couple, piecewise constant per element.

        ``couple_per_length`` (n_cilia, ne) [N m / m per unit depth]: element e carries
        ``m_e l0``, lumped half to each of its nodes. Returns (n_cilia, n_dofs).
        """
        share = np.asarray(couple_per_length, dtype=float) * (0.5 * self.l0)
        out = np.zeros((share.shape[0], self.n_dofs))
        out[:, 2:-3:3] += share  # the rotation of node e
        out[:, 5::3] += share  # the rotation of node e + 1
        return out

    def point_force_load(self, forces: NDArray) -> NDArray:
        """Nodal forces (n_cilia, n_nodes, 2) [N/m] as a DOF vector (n_cilia, n_dofs)."""
        out = np.zeros((forces.shape[0], self.n_nodes, 3))
        out[..., :2] = forces
        return out.reshape(forces.shape[0], -1)

    def step_system(self, q: NDArray, q_star: NDArray, mass_factor: float, stiffness_factor: float,
                    acceleration: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """The free-DOF parts of one Newmark step's matrices, in one compiled pass over the
        elements (:func:`_step_system`):

            S = mass_factor M(q) + stiffness_factor K_t(q*)    (n_cilia, n_free, n_free),
            f_int(q*)   (n_cilia, n_free),       M(q) acceleration   (n_cilia, n_free),

        the same element arithmetic as :meth:`mass_matrix`, :meth:`internal_force_and_tangent`
        and their assembly (tested against them), without the dense intermediate arrays
        and the few dozen numpy calls that cost more than the arithmetic for a few cilia."""
        nc, nf = q.shape[0], self.n_free
        S = np.zeros((nc, nf, nf))
        f = np.zeros((nc, nf))
        Ma = np.zeros((nc, nf))
        _step_system(np.ascontiguousarray(q), np.ascontiguousarray(q_star), np.ascontiguousarray(acceleration),
                     self.l0, self.axial_stiffness, self.bending_matrix, self.local_mass,
                     np.ascontiguousarray(self._rest_rotation[0]), np.ascontiguousarray(self._rest_rotation[1]),
                     float(mass_factor), float(stiffness_factor), S, f, Ma)
        return S, f, Ma

    # --- handy views ----------------------------------------------------------------
    def free(self, vector: NDArray) -> NDArray:
        """Free part (drop the clamped node's three DOFs) of (..., n_dofs) vectors."""
        return vector[..., 3:]

    def node_rates(self, v: NDArray) -> NDArray:
        """The rates ``v`` (n_cilia, n_free) of the free DOFs as nodal rates (n_cilia,
        n_nodes, 3) [m/s, rad/s], the clamped node's zero (the layout of ``q``)."""
        v = np.asarray(v, dtype=float)
        return np.concatenate([np.zeros(v.shape[:-1] + (3,)), v], axis=-1).reshape(v.shape[:-1] + (self.n_nodes, 3))

    def free_matrix(self, matrix: NDArray) -> NDArray:
        return matrix[..., 3:, 3:]

    def tip(self, q: NDArray) -> NDArray:
        """Tip positions (n_cilia, 2) [m]."""
        return q[:, -1, :2]

    def tangent_angles(self, q: NDArray) -> NDArray:
        """Chord angles of the elements (n_cilia, ne) [rad], continuous along each cilium."""
        beta = self.chords(q)[3]
        return self.clamp_angle + np.cumsum(_wrap(np.diff(beta, prepend=self.clamp_angle, axis=1)), axis=1)


def _wrap(angle: NDArray) -> NDArray:
    """Angle wrapped into (-pi, pi]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


@kernel
def _step_system(q, q_star, acc, l0, axial, bending, local_mass, rest1, rest2, alpha, g, S, f, Ma):
    """Compiled core of :meth:`CiliaBeams.step_system`: per element, the consistent mass
    ``T^T m T`` in the chord frame of ``q`` and the co-rotational force and tangent of
    ``q_star`` (module docstring), ``alpha M_e + g K_e`` added into the free-DOF matrix
    ``S``, ``f_e`` into ``f`` and ``M_e acc`` into ``Ma`` (the clamped node's DOFs dropped)."""
    nc, nn = q.shape[0], q.shape[1]
    T = np.zeros((6, 6))
    Me = np.zeros((6, 6))
    Ke = np.zeros((6, 6))
    B = np.zeros((3, 6))
    r = np.zeros(6)
    z = np.zeros(6)
    fe = np.zeros(6)
    for c in range(nc):
        for e in range(nn - 1):
            # mass: rotate the local matrix into the chord frame at the start of the step
            dx = q[c, e + 1, 0] - q[c, e, 0]
            dy = q[c, e + 1, 1] - q[c, e, 1]
            l = np.hypot(dx, dy)
            co, si = dx / l, dy / l
            for k in (0, 3):
                T[k, k], T[k, k + 1], T[k + 1, k], T[k + 1, k + 1], T[k + 2, k + 2] = co, si, -si, co, 1.0
            for i in range(6):
                for j in range(6):
                    acc_ij = 0.0
                    for m in range(6):
                        if T[m, i] != 0.0:
                            for n in range(6):
                                acc_ij += T[m, i] * local_mass[e, m, n] * T[n, j]
                    Me[i, j] = acc_ij
            # force and tangent at the trial configuration
            dx = q_star[c, e + 1, 0] - q_star[c, e, 0]
            dy = q_star[c, e + 1, 1] - q_star[c, e, 1]
            l = np.hypot(dx, dy)
            co, si = dx / l, dy / l
            beta = np.arctan2(si, co)
            a1 = q_star[c, e, 2] - beta
            a2 = q_star[c, e + 1, 2] - beta
            t1 = np.arctan2(np.sin(a1), np.cos(a1)) - rest1[c, e]
            t2 = np.arctan2(np.sin(a2), np.cos(a2)) - rest2[c, e]
            N = axial[e] * (l - l0)
            M1 = bending[e, 0, 0] * t1 + bending[e, 0, 1] * t2
            M2 = bending[e, 1, 0] * t1 + bending[e, 1, 1] * t2
            r[0], r[1], r[2], r[3], r[4], r[5] = -co, -si, 0.0, co, si, 0.0
            z[0], z[1], z[2], z[3], z[4], z[5] = si, -co, 0.0, -si, co, 0.0
            for j in range(6):
                B[0, j] = r[j]
                B[1, j] = -z[j] / l
                B[2, j] = -z[j] / l
            B[1, 2] += 1.0
            B[2, 5] += 1.0
            for i in range(6):
                fe[i] = r[i] * N + B[1, i] * M1 + B[2, i] * M2
            kz = N / l
            krz = (M1 + M2) / (l * l)
            for i in range(6):
                for j in range(6):
                    Ke[i, j] = (axial[e] * B[0, i] * B[0, j]
                                + B[1, i] * (bending[e, 0, 0] * B[1, j] + bending[e, 0, 1] * B[2, j])
                                + B[2, i] * (bending[e, 1, 0] * B[1, j] + bending[e, 1, 1] * B[2, j])
                                + kz * z[i] * z[j] + krz * (r[i] * z[j] + z[i] * r[j]))
            # scatter into the free DOFs (node 0 is clamped: global DOF 3 e + i is free DOF 3 e + i - 3)
            for i in range(6):
                gi = 3 * e + i - 3
                if gi < 0:
                    continue
                f[c, gi] += fe[i]
                for j in range(6):
                    gj = 3 * e + j - 3
                    if gj < 0:
                        continue
                    S[c, gi, gj] += alpha * Me[i, j] + g * Ke[i, j]
                    Ma[c, gi] += Me[i, j] * acc[c, gj]
