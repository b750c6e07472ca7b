"""Magnetization of super-paramagnetic cilia in their deformed shape, and the magnetic couple.

Each beam element is a thin rectangular strip (length ``l``, thickness ``h``, tangent ``t``,
normal ``n``) with uniform magnetization ``M`` [A/m]; the susceptibility is anisotropic
in the local frame, ``chi = chi_par t t^T + chi_perp n n^T``. The couple per unit volume
is ``N_z = (M x B0)_z = M_x B_y - M_y B_x`` [N/m^2] with ``B0`` the applied field, so the
couple per unit length of cilium is ``N_z h`` [N m / m per unit depth].

Full model (integral equation). With ``H0 = B0 / mu0`` the applied field, magnetostatics
(``div B = 0``, ``curl H = 0``, ``B = mu0 (M + H)``) for piecewise-constant ``M`` reduces
to the field of the surface charges ``sigma = M . nu`` on the strips' sides. Collocating
at the element centres,

    M_e = chi_e (H0_e + sum_j T_ej M_j),

where ``T_ej`` (2x2) is the field at the centre of strip e of strip j with unit
magnetization, its periodic images in x summed in closed form:

* a side from ``a`` to ``b`` (direction ``e^{i alpha}``) with charge density ``sigma`` gives
  ``H_x - i H_y = sigma e^{-i alpha} / (2 pi) Log[ S(z - a) / S(z - b) ]``,
  ``S(u) = sin(pi u / W)`` (periodic, all images) or ``S(u) = u`` (single cell);
* far from the target (beyond ``near_factor`` strip lengths) the strip is a line dipole
  of moment ``mu = (M_x + i M_y) l h``: ``H_x - i H_y = mu (pi/W)^2 / (2 pi sin^2(pi z / W))``;
* the self term is the field of the strip's own charges at its centre,
  ``T_ee = -(2/pi) (atan(h/l) t t^T + atan(l/h) n n^T)`` (plus its periodic images),
  collocated like the neighbours so that the charges on a side shared by two strips
  of equal magnetization cancel exactly.

Local model: each element alone in the applied field with thin-plate demagnetisation
factors (``N_par = 0``, ``N_perp = 1``; or the finite factors of a rectangle of the
cilium's aspect), ``M_t = chi'_par H0_t``, ``M_n = chi'_perp H0_n``,
``chi' = chi / (1 + N chi)``. For a straight strip the couple is then
``(B0^2 / 2 mu0) (chi'_par - chi'_perp) sin 2 psi`` per unit volume.

Remanent magnetization (hard-magnetic particles, e.g. NdFeB in PDMS): a magnetization
``M_r`` [A/m] fixed in the material frame, at the angle ``alpha`` from the strip's tangent,
``M_r (cos alpha t + sin alpha n)``, turning with the strip (:class:`RemanentMagnetization`).
Its couple ``M_r h (e_M x B0)_z`` is linear in ``B0``. Where the material also has a
susceptibility, the induced part feels the remanent part's own field: the full model
solves ``M = chi (H0 + sum_j T_ej (M_j + M_r,j))`` for the induced ``M`` (a product with
the same ``T``), the local model ``M = chi' (H0 - N M_r)`` with its demagnetisation
factors ``N``. The couple is that of the applied field on the total magnetization, as for
the induced part alone.

Reading of the susceptibilities: ``"intrinsic"`` (material values; the demagnetisation
is added by the model; default, as in the reference) or ``"apparent"`` (the values
already include the thin-film demagnetisation; the full model converts them back with
the thin-plate factors, ``chi = chi' / (1 - N chi')``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._validate import choice, non_negative, positive
from ..accel import kernel
from ..constants import MU0

READINGS = ("intrinsic", "apparent")


def rectangle_demagnetisation_factors(thickness_over_length: NDArray | float) -> tuple[NDArray, NDArray]:
    """Average (magnetometric) demagnetisation factors of a 2-D rectangle (infinite prism).

    For a rectangle of extent ``2b`` along the magnetization and ``2a`` across it, with
    ``p = a / b``:  ``pi N = 2 atan(p) - ln(1 + p^2) / (2 p) + (p / 2) ln(1 + 1 / p^2)``.
    Returns ``(N_along_length, N_across)`` for ``p = h / l``; they sum to 1.
    """
    p = np.asarray(thickness_over_length, dtype=float)

    def factor(r):
        return (2 * np.arctan(r) - np.log1p(r * r) / (2 * r) + 0.5 * r * np.log1p(1 / (r * r))) / np.pi

    n_par = factor(p)
    return n_par, 1.0 - n_par


@dataclass(frozen=True)
class MagneticMaterial:
    """Susceptibilities along (``chi_parallel``) and across (``chi_perpendicular``) the cilium,
    and how to read them (``reading``: "intrinsic" or "apparent")."""

    chi_parallel: float = 4.6
    chi_perpendicular: float = 0.8
    reading: str = "intrinsic"

    def __post_init__(self) -> None:
        non_negative("chi_parallel", self.chi_parallel)
        non_negative("chi_perpendicular", self.chi_perpendicular)
        choice("reading", self.reading, READINGS)
        if self.reading == "apparent" and self.chi_perpendicular >= 1.0:
            raise ValueError(
                "chi_perpendicular must be < 1 when read as an apparent (demagnetised) thin-film value, "
                f"got {self.chi_perpendicular!r}"
            )

    def intrinsic(self) -> tuple[float, float]:
        """Material susceptibilities (parallel, perpendicular)."""
        if self.reading == "intrinsic":
            return self.chi_parallel, self.chi_perpendicular
        return self.chi_parallel, self.chi_perpendicular / (1.0 - self.chi_perpendicular)

    def apparent(self, n_par: float = 0.0, n_perp: float = 1.0) -> tuple[float, float]:
        """Demagnetised susceptibilities ``chi / (1 + N chi)`` for demagnetisation factors N."""
        if self.reading == "apparent":
            return self.chi_parallel, self.chi_perpendicular
        cp, cn = self.chi_parallel, self.chi_perpendicular
        return cp / (1.0 + n_par * cp), cn / (1.0 + n_perp * cn)


@dataclass(frozen=True)
class Strips:
    """Element strips of all cilia: ``centers`` (nc, ne, 2) [m], unit ``tangents`` (nc, ne, 2),
    ``lengths`` (nc, ne) [m], ``thickness`` (nc, ne) [m]."""

    centers: NDArray
    tangents: NDArray
    lengths: NDArray
    thickness: NDArray

    @classmethod
    def from_nodes(cls, nodes: NDArray, thickness: NDArray) -> Strips:
        """Strips along the chords between consecutive nodes (nc, nn, 2); ``thickness`` (ne,) or
        (nc, ne). Centres ``(x_e + x_{e+1}) / 2``, lengths ``|x_{e+1} - x_e|``, tangents
        ``(x_{e+1} - x_e) / l_e``."""
        nodes = np.asarray(nodes, dtype=float)
        chord = nodes[:, 1:] - nodes[:, :-1]
        length = np.hypot(chord[..., 0], chord[..., 1])
        if not np.all(length > 0):
            raise ValueError("strips must have positive length (coincident nodes)")
        centers = 0.5 * (nodes[:, 1:] + nodes[:, :-1])
        tangents = chord / length[..., None]
        h = np.empty_like(length)
        h[...] = thickness  # (ne,) or (nc, ne)
        return cls(centers, tangents, length, h)

    @property
    def normals(self) -> NDArray:
        t = self.tangents
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)


@dataclass(frozen=True)
class RemanentMagnetization:
    """A remanent magnetization fixed in the material frame of each element (module
    docstring): ``magnitude`` M_r [A/m] and ``angle`` alpha [rad] from the element's
    tangent (counter-clockwise, towards its normal ``n = (-t_y, t_x)``), each (nc, ne) or
    broadcastable to it."""

    magnitude: NDArray
    angle: NDArray

    def __post_init__(self) -> None:
        m, a = np.asarray(self.magnitude, dtype=float), np.asarray(self.angle, dtype=float)
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(a))) or np.any(m < 0.0):
            raise ValueError("a remanent magnetization must be finite and >= 0, its angle finite")

    def in_shape(self, strips: Strips) -> NDArray:
        """``M_r (cos alpha t + sin alpha n)`` (nc, ne, 2) [A/m] in the strips' current frame."""
        t, n = strips.tangents, strips.normals
        a = np.broadcast_to(np.asarray(self.angle, dtype=float), strips.lengths.shape)[..., None]
        m = np.broadcast_to(np.asarray(self.magnitude, dtype=float), strips.lengths.shape)[..., None]
        return m * (np.cos(a) * t + np.sin(a) * n)


def susceptibility_tensors(strips: Strips, chi_par: float, chi_perp: float) -> NDArray:
    """``chi_par t t^T + chi_perp n n^T`` per element (nc, ne, 2, 2), ``n = (-t_y, t_x)``."""
    t = strips.tangents
    n = strips.normals
    return chi_par * t[..., :, None] * t[..., None, :] + chi_perp * n[..., :, None] * n[..., None, :]


def magnetic_couple(magnetization: NDArray, field: NDArray, strips: Strips) -> NDArray:
    """Couple per unit length ``(M x B0)_z h`` (nc, ne) [N m / m per unit depth].

    ``magnetization`` (nc, ne, 2) [A/m]; ``field`` the applied B0, (nc, 2) or (nc, ne, 2) [T].
    """
    B = field[:, None, :] if field.ndim == 2 else field
    nz = magnetization[..., 0] * B[..., 1] - magnetization[..., 1] * B[..., 0]
    return nz * strips.thickness


class LocalMagnetization:
    """Each element alone in the applied field, thin-strip demagnetisation (module docstring).

    ``demagnetisation``: "thin-plate" (``N_par = 0, N_perp = 1``) or "finite" (closed-form
    rectangle factors for ``aspect = h / L`` of the whole cilium).
    """

    def __init__(self, material: MagneticMaterial, demagnetisation: str = "thin-plate", aspect: float = 0.0):
        self.material = material
        choice("demagnetisation", demagnetisation, ("thin-plate", "finite"))
        if demagnetisation == "finite":
            n_par, n_perp = rectangle_demagnetisation_factors(positive("aspect", aspect))
        else:
            n_par, n_perp = 0.0, 1.0
        self.demagnetisation_factors = (float(n_par), float(n_perp))
        self.chi_par, self.chi_perp = material.apparent(float(n_par), float(n_perp))

    def magnetization(self, strips: Strips, field: NDArray, remanent: NDArray | None = None) -> NDArray:
        """M (nc, ne, 2) [A/m] for the applied field B0 (nc, 2) [T]: the induced
        ``chi' (H0 - N M_r)`` plus the remanent ``M_r`` (nc, ne, 2) [A/m] where one is given."""
        H = np.broadcast_to(field[:, None, :] / MU0, strips.centers.shape)
        if remanent is not None:
            t, n = strips.tangents, strips.normals
            n_par, n_perp = self.demagnetisation_factors
            along, across = np.sum(remanent * t, axis=-1), np.sum(remanent * n, axis=-1)
            H = H - (n_par * along)[..., None] * t - (n_perp * across)[..., None] * n
        chi = susceptibility_tensors(strips, self.chi_par, self.chi_perp)
        induced = np.einsum("ceij,cej->cei", chi, H)
        return induced if remanent is None else induced + remanent


def complex_sin_cos(u: NDArray) -> tuple[NDArray, NDArray]:
    """``sin u`` and ``cos u`` for complex ``u = a + ib`` from the four real functions they
    share: ``sin u = sin a cosh b + i cos a sinh b``, ``cos u = cos a cosh b - i sin a sinh b``
    (numpy's complex ``sin`` alone takes longer than both; the kernels of the integral
    equation need both, by the addition formula)."""
    a, b = np.real(u), np.imag(u)
    sa, ca, chb, shb = np.sin(a), np.cos(a), np.cosh(b), np.sinh(b)
    sin = np.empty(np.shape(u), dtype=complex)
    cos = np.empty(np.shape(u), dtype=complex)
    sin.real, sin.imag = sa * chb, ca * shb
    cos.real, cos.imag = ca * chb, -sa * shb
    return sin, cos


def complex_log(q: NDArray) -> NDArray:
    """Principal ``log q = ln|q| + i arg q`` from real functions, several times faster than
    numpy's complex ``log``; ``ln|q|`` through ``log1p`` where ``|q|`` is near 1 (the ratios of
    nearby corner sines), so that it keeps full relative precision there."""
    x, y = q.real, q.imag
    r2 = x * x + y * y
    near_one = np.abs(r2 - 1.0) < 0.5
    out = np.empty(np.shape(q), dtype=complex)
    out.real = 0.5 * np.where(near_one, np.log1p((x - 1.0) * (x + 1.0) + y * y), np.log(r2))
    out.imag = np.arctan2(y, x)
    return out


class IntegralEquationMagnetization:
    """Full model: the collocated integral equation over all strips of the cell.

    ``period``: the periodic cell width W [m] (images summed in closed form), or ``None``
    for strips alone in space. ``near_factor``: strips closer than this many strip
    lengths (centre distance, nearest image) interact through their exact side charges;
    farther ones as line dipoles (``inf`` = exact everywhere).
    """

    # block-Jacobi sweeps above which the kept block inverses are refreshed (see magnetization)
    REFRESH_AFTER_SWEEPS = 10

    def __init__(self, material: MagneticMaterial, period: float | None = None, near_factor: float = 8.0):
        self.material = material
        self.period = None if period is None else positive("period", period)
        if not near_factor > 0:
            raise ValueError(f"near_factor must be > 0 (inf: exact everywhere), got {near_factor!r}")
        self.near_factor = float(near_factor)
        self.chi_par, self.chi_perp = material.intrinsic()
        # The last solve's block inverses and the last three magnetizations (newest first):
        # where the next solve starts. A hint, not state: the iteration converges to the
        # solution of the equations (to 1e-14) from any start; it changes the sweeps and
        # saves the inversion, not the result.
        self._jacobi_hint: tuple[NDArray | None, tuple[NDArray, ...]] = (None, ())

    def system_matrix(self, strips: Strips, chi: NDArray) -> NDArray:
        """``A = I - chi T`` (2n, 2n) of the integral equation, for the susceptibility tensors
        ``chi`` (n, 2, 2) of the n strips: rows (target e, component i), columns (source j,
        component l), the n = nc * ne strips flattened cilium-major.

        Compiled (numba): one pass over the strips forms their complex geometry and its
        sines (:func:`_strip_geometry`), one pass over all pairs
        forms the far pairs' dipole blocks times ``chi`` and finds the near pairs
        (:func:`_far_field_system`), a third writes the near pairs' exact blocks times
        ``chi`` (:func:`_near_field_into`), with no n x n temporaries. (A numpy form of
        ``T`` from the same formulas is the tests' reference.)
        """
        period = 0.0 if self.period is None else self.period
        points, sines, cosines, normals, moment, reach2 = _strip_geometry(
            np.ascontiguousarray(strips.centers, dtype=float).reshape(-1, 2),
            np.ascontiguousarray(strips.tangents, dtype=float).reshape(-1, 2),
            np.ascontiguousarray(strips.lengths, dtype=float).reshape(-1),
            np.ascontiguousarray(strips.thickness, dtype=float).reshape(-1), self.near_factor, period)
        zc, offsets = points[0], points[1:]
        A, ie, ij = _far_field_system(zc, sines[0], cosines[0], moment, chi, reach2, period)
        _near_field_into(A, ie, ij, zc, offsets, sines[1:], cosines[1:], normals, chi, period)
        return A

    def magnetization(self, strips: Strips, field: NDArray, remanent: NDArray | None = None) -> NDArray:
        """Solve ``(I - chi T) M = chi H0`` for M (nc, ne, 2) [A/m]; ``field`` B0 (nc, 2) [T].
        With a remanent magnetization ``remanent`` (nc, ne, 2) [A/m] the induced part also
        feels its field, ``chi T M_r = (I - A) M_r``, and the total is returned."""
        nc, ne = strips.lengths.shape
        n = nc * ne
        chi = susceptibility_tensors(strips, self.chi_par, self.chi_perp).reshape(n, 2, 2)
        if remanent is not None and self.chi_par == 0.0 and self.chi_perp == 0.0:
            return np.array(remanent, dtype=float)  # purely hard: nothing is induced
        A = self.system_matrix(strips, chi)
        H0 = np.repeat(field / MU0, ne, axis=0)  # (n, 2), one field per cilium
        rhs = (chi[:, :, 0] * H0[:, 0:1] + chi[:, :, 1] * H0[:, 1:2]).ravel()  # chi H0
        if remanent is not None:
            mr = np.asarray(remanent, dtype=float).reshape(-1)
            rhs = rhs + mr - A @ mr
        inverse, start = self._jacobi_start(rhs.size)
        M, inverse, sweeps = block_jacobi_solve(A, rhs, nc, inverse=inverse, start=start)
        # keep the block inverses while they converge in few sweeps (they stay good while
        # the shapes change by a small fraction of an element), refresh them otherwise
        previous = self._jacobi_hint[1] if start is not None else ()
        self._jacobi_hint = (inverse if sweeps <= self.REFRESH_AFTER_SWEEPS else None, (M, *previous[:2]))
        M = M.reshape(nc, ne, 2)
        return M if remanent is None else M + remanent

    def _jacobi_start(self, size: int) -> tuple[NDArray | None, NDArray | None]:
        """The kept block inverses, and the start extrapolated from the last magnetizations
        ``M1, M2, M3`` (newest first) where they fit this system: ``3 M1 - 3 M2 + M3``
        (quadratic), ``2 M1 - M2`` from two, ``M1`` from one. In a run the solves follow
        the beat one time step apart, so the quadratic start is off by ``O(dt^3)``: 3e-7 of
        ``M`` for six cilia at dt = 1 us, against 1.6e-3 for the last magnetization alone,
        and the solve takes about two block-Jacobi sweeps fewer. Unequal steps (the adaptive
        step) or unrelated shapes only make the start less good: the sweeps converge from any
        start."""
        inverse, last = self._jacobi_hint
        if not last or last[0].size != size:
            return None, None
        if len(last) == 3:
            return inverse, 3.0 * (last[0] - last[1]) + last[2]
        if len(last) == 2:
            return inverse, 2.0 * last[0] - last[1]
        return inverse, last[0]


@kernel
def _strip_geometry(centers: NDArray, tangents: NDArray, lengths: NDArray, thickness: NDArray,
                    near_factor: float, period: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """What the system matrix needs of the n strips (centres, tangents (n, 2), lengths and
    thicknesses (n,) [m]), in one compiled pass: ``points`` (5, n) complex, the centres
    ``z_c`` and below them the corner offsets ``o_k`` of :func:`_side_geometry`, and their
    ``sin`` and ``cos (pi z / W)`` (5, n) (:func:`complex_sin_cos`; the points themselves
    where ``period`` W is 0, alone in space); the side normals (4, n) of
    :func:`_side_geometry`; the dipole moments per unit magnetization ``l h`` and the
    squared near reach ``(near_factor max(l, h))^2`` (n,). The same formulas as the numpy
    forms; the sines from the C library's ``sin``, ``cos``, ``cosh``, ``sinh``, which differ
    from numpy's vectorised ``cosh`` and ``sinh`` by at most an ulp (the numpy calls on
    these 5 n values took longer than the rest of the pass)."""
    n = lengths.size
    points = np.empty((5, n), dtype=np.complex128)
    normals = np.empty((4, n), dtype=np.complex128)
    moment = np.empty(n)
    reach2 = np.empty(n)
    for e in range(n):
        tx, ty = tangents[e, 0], tangents[e, 1]
        l, h = lengths[e], thickness[e]
        points[0, e] = complex(centers[e, 0], centers[e, 1])
        a, b = 0.5 * l, 0.5 * h
        lx, ly = a * tx, a * ty  # l tau / 2
        hx, hy = -b * ty, b * tx  # i h tau / 2
        points[1, e] = complex(lx - hx, ly - hy)
        points[2, e] = complex(lx + hx, ly + hy)
        points[3, e] = complex(-lx + hx, -ly + hy)
        points[4, e] = complex(-lx - hx, -ly - hy)
        normals[0, e] = complex(tx, ty)
        normals[1, e] = complex(-ty, tx)
        normals[2, e] = complex(-tx, -ty)
        normals[3, e] = complex(ty, -tx)
        moment[e] = l * h
        r = near_factor * max(l, h)
        reach2[e] = r * r
    if period == 0.0:
        return points, points, points, normals, moment, reach2
    sines = np.empty((5, n), dtype=np.complex128)
    cosines = np.empty((5, n), dtype=np.complex128)
    scale = np.pi / period
    for k in range(5):
        for e in range(n):
            a, b = scale * points[k, e].real, scale * points[k, e].imag
            sa, ca, chb, shb = np.sin(a), np.cos(a), np.cosh(b), np.sinh(b)
            sines[k, e] = complex(sa * chb, ca * shb)
            cosines[k, e] = complex(ca * chb, -sa * shb)
    return points, sines, cosines, normals, moment, reach2


def _side_geometry(tau: NDArray, l: NDArray, h: NDArray) -> tuple[NDArray, NDArray]:
    """Corner offsets ``o_k = (+-l tau +- i h tau) / 2`` from the strip centres and outward
    unit normals of sides k -> k+1 (0-1, 1-2, 2-3, 3-0), both (4, n) complex, of strips with
    directions ``tau``, lengths ``l`` and thicknesses ``h``."""
    half_l, half_h = 0.5 * l * tau, 0.5 * h * 1j * tau
    offsets = np.stack([half_l - half_h, half_l + half_h, -half_l + half_h, -half_l - half_h])
    normals = np.array([1.0, 1j, -1.0, -1j])[:, None] * tau
    return offsets, normals


def _near_field_into(A, near_e, near_j, zc, offsets, sin_b, cos_b, normals, chi, period):
    """Write the blocks ``delta_ej I - chi_e T_ej`` of the near pairs ``(near_e, near_j)`` into
    ``A`` (2n, 2n), ``T_ej`` from the exact side charges of source strip j (the formulas of
    :func:`_side_geometry`): the side k -> k+1 gives the field
    ``conj(i nu_k) log(s_k / s_{k+1}) / (2 pi)`` with ``s_k = sin a cos b_k - cos a sin b_k``,
    ``a = pi (z_e - z_j) / W``, ``b_k = pi o_k / W`` (``s_k = z_e - z_j - o_k`` alone in space,
    ``period = 0``). ``offsets``, ``normals`` (4, n) from :func:`_side_geometry`, ``sin_b``,
    ``cos_b`` their sines.

    In three passes: the compiled :func:`_near_side_ratios` forms, for every pair and side,
    ``q = s_k / s_{k+1}`` as ``s_k conj(s_{k+1})`` (for its argument) and ``|q|^2`` (and
    ``|q|^2 - 1`` from the squared moduli, for ``log1p`` near 1); numpy's vectorised
    ``arctan2``, ``log1p`` and ``log`` take the logarithms of all of them at once, 4-10x
    faster than one call each from compiled code (within 1 ulp of them); the compiled
    :func:`_near_blocks_into` sums the sides and writes the blocks.
    """
    wr, wi, d, q2 = _near_side_ratios(near_e, near_j, zc, offsets, sin_b, cos_b, period)
    arg = np.arctan2(wi, wr)
    log_abs = np.where(np.abs(d) < 0.5, np.log1p(d), np.log(q2))
    log_abs *= 0.5
    _near_blocks_into(A, near_e, near_j, normals, chi, arg, log_abs)


@kernel
def _near_side_ratios(near_e, near_j, zc, offsets, sin_b, cos_b, period):
    """For the near pairs ``p`` and sides ``k`` (:func:`_near_field_into`), ``q = s_k /
    s_{k+1}`` in the pieces its logarithm needs, each (pairs, 4): ``s_k conj(s_{k+1})``
    (real and imaginary part; the argument of ``q``, no complex division), ``|q|^2 - 1``
    from the squared moduli and ``|q|^2``.

    A pair right after its mirror (as :func:`_far_field_system` lists them) takes ``sin a``
    and ``cos a`` from it (``a`` changes sign, exactly), and a self pair those of 0: the
    four transcendental functions of ``a`` once per pair of strips, not per block.
    """
    pairs = near_e.size
    wr, wi = np.empty((pairs, 4)), np.empty((pairs, 4))
    d, q2 = np.empty((pairs, 4)), np.empty((pairs, 4))
    s = np.empty(4, dtype=np.complex128)
    m = np.empty(4)  # |s_k|^2
    sin_a = cos_a = 0j
    for p in range(pairs):
        e, j = near_e[p], near_j[p]
        dz = zc[e] - zc[j]
        if period > 0.0:
            if e == j:  # sin and cos of a = 0, as the formulas below give them
                sin_a, cos_a = complex(0.0, 0.0), complex(1.0, -0.0)
            elif p > 0 and near_e[p - 1] == j and near_j[p - 1] == e:
                sin_a = -sin_a  # the mirrored pair just before: a -> -a, sin odd, cos even, exactly
            else:
                ar, ai = np.pi * dz.real / period, np.pi * dz.imag / period
                cosh, sinh = np.cosh(ai), np.sinh(ai)
                sin_a = complex(np.sin(ar) * cosh, np.cos(ar) * sinh)
                cos_a = complex(np.cos(ar) * cosh, -np.sin(ar) * sinh)
            for k in range(4):
                s[k] = sin_a * cos_b[k, j] - cos_a * sin_b[k, j]
        else:
            for k in range(4):
                s[k] = dz - offsets[k, j]
        for k in range(4):
            m[k] = s[k].real * s[k].real + s[k].imag * s[k].imag
        for k in range(4):
            k1 = (k + 1) % 4
            wr[p, k] = s[k].real * s[k1].real + s[k].imag * s[k1].imag
            wi[p, k] = s[k].imag * s[k1].real - s[k].real * s[k1].imag
            d[p, k] = (m[k] - m[k1]) / m[k1]
            q2[p, k] = m[k] / m[k1]
    return wr, wi, d, q2


@kernel
def _near_blocks_into(A, near_e, near_j, normals, chi, arg, log_abs):
    """Write ``delta_ej I - chi_e T_ej`` of the near pairs into ``A`` from ``log q = log_abs +
    i arg`` of their sides (pairs, 4) (:func:`_near_field_into`): the side field
    ``g = conj(i nu) log q / (2 pi)`` has components ``(Re g, -Im g)``, its charge density
    per unit magnetization is ``nu . M``."""
    for p in range(near_e.size):
        e, j = near_e[p], near_j[p]
        t00 = t01 = t10 = t11 = 0.0
        for k in range(4):
            nr, ni = normals[k, j].real, normals[k, j].imag
            # conj(i nu) = -ni - i nr
            hx = (nr * arg[p, k] - ni * log_abs[p, k]) / (2.0 * np.pi)
            hy = (nr * log_abs[p, k] + ni * arg[p, k]) / (2.0 * np.pi)
            t00 += hx * nr
            t01 += hx * ni
            t10 += hy * nr
            t11 += hy * ni
        c00, c01, c10, c11 = chi[e, 0, 0], chi[e, 0, 1], chi[e, 1, 0], chi[e, 1, 1]
        diagonal = 1.0 if e == j else 0.0
        A[2 * e, 2 * j] = diagonal - (c00 * t00 + c01 * t10)
        A[2 * e, 2 * j + 1] = -(c00 * t01 + c01 * t11)
        A[2 * e + 1, 2 * j] = -(c10 * t00 + c11 * t10)
        A[2 * e + 1, 2 * j + 1] = diagonal - (c10 * t01 + c11 * t11)


@kernel
def _far_field_system(zc, sin_c, cos_c, moment, chi, reach2, period):
    """``I - chi T`` (2n, 2n) with ``T`` the line-dipole kernel of every pair (the far field of
    the interaction matrix, :meth:`IntegralEquationMagnetization.system_matrix`), and the
    near pairs ``(e, j)``
    (nearest-image centre distance below ``sqrt(reach2[j])``, self pairs included) whose
    blocks are left for the exact side charges.

    ``zc`` the centres (complex), ``sin_c``, ``cos_c`` their ``sin``, ``cos (pi z / W)``,
    ``moment`` ``l h`` of each strip, ``period`` W (0: alone in space). Dipole kernel
    ``K = (pi/W)^2 / (2 pi sin^2(u_e - u_j))`` (``1 / (2 pi dz^2)`` alone in space), the
    pair sine by the addition formula; block ``[[Re K, -Im K], [-Im K, -Re K]] l_j h_j``,
    ``1 / s^2 = conj(s^2) / |s^2|^2`` without a complex division.

    Row by row: for target ``e``, first the near pairs ``(e, j)`` and their mirrors
    ``(j, e)`` for ``j > e``, each mirror listed right after its pair (the order
    :func:`_near_field_into` reuses the sines in), then the dipole blocks of row ``e``
    for every source, near ones included (the near pass writes over them; the self block
    is 0): a branch-free loop that writes along the row and vectorises. Visiting each
    pair once for both its blocks takes longer, for its writes down a column of ``A``;
    the blocks are the same to the last bit (``s`` of
    ``(j, e)`` is ``-s`` of ``(e, j)``, exactly, and ``s^2`` is even).
    """
    n = zc.size
    A = np.empty((2 * n, 2 * n))
    near_e = np.empty(n * n, dtype=np.int64)
    near_j = np.empty(n * n, dtype=np.int64)
    found = 0
    scale = (np.pi / period) ** 2 / (2.0 * np.pi) if period > 0.0 else 1.0 / (2.0 * np.pi)
    x, y = zc.real.copy(), zc.imag.copy()
    if period > 0.0:
        sr, si, cr, ci = sin_c.real.copy(), sin_c.imag.copy(), cos_c.real.copy(), cos_c.imag.copy()
    else:
        sr, si, cr, ci = x, y, x, y
    for e in range(n):
        near_e[found] = e  # the self pair
        near_j[found] = e
        found += 1
        for j in range(e + 1, n):
            dx = x[e] - x[j]
            if period > 0.0:
                dx -= period * np.rint(dx / period)
            dy = y[e] - y[j]
            d2 = dx * dx + dy * dy
            if d2 < reach2[j]:
                near_e[found] = e
                near_j[found] = j
                found += 1
            if d2 < reach2[e]:
                near_e[found] = j
                near_j[found] = e
                found += 1
        c00, c01, c10, c11 = chi[e, 0, 0], chi[e, 0, 1], chi[e, 1, 0], chi[e, 1, 1]
        row0, row1 = A[2 * e], A[2 * e + 1]
        ser, sei, cer, cei = sr[e], si[e], cr[e], ci[e]
        for j in range(n):
            if period > 0.0:  # s = sin u_e cos u_j - cos u_e sin u_j
                s_r = (ser * cr[j] - sei * ci[j]) - (cer * sr[j] - cei * si[j])
                s_i = (ser * ci[j] + sei * cr[j]) - (cer * si[j] + cei * sr[j])
            else:
                s_r, s_i = x[e] - x[j], y[e] - y[j]
            s2r, s2i = s_r * s_r - s_i * s_i, 2.0 * s_r * s_i
            size = s2r * s2r + s2i * s2i
            w = scale / size if size > 0.0 else 0.0
            kr, ki = w * moment[j] * s2r, -w * moment[j] * s2i  # K l_j h_j = kr + i ki
            row0[2 * j] = -(c00 * kr - c01 * ki)
            row0[2 * j + 1] = c00 * ki + c01 * kr
            row1[2 * j] = -(c10 * kr - c11 * ki)
            row1[2 * j + 1] = c10 * ki + c11 * kr
    return A, near_e[:found], near_j[:found]


def block_jacobi_solve(
    A: NDArray, b: NDArray, n_blocks: int, rtol: float = 1e-14, max_iterations: int = 50,
    inverse: NDArray | None = None, start: NDArray | None = None,
) -> tuple[NDArray, NDArray | None, int]:
    """Solve ``A x = b`` by block Jacobi iteration, ``x <- x + D^-1 (b - A x)`` with ``D`` the
    ``n_blocks`` equal diagonal blocks of ``A`` (one cilium each).

    The strips of one cilium interact strongly (neighbours' side charges cancel); those of
    different cilia weakly (dipoles a spacing apart: the coupling is ~``chi h / a`` of the
    self term), so the iteration contracts by about that factor per sweep and costs a few
    matrix-vector products instead of the dense LU (2/3 (2n)^3).

    ``inverse`` (n_blocks, k, k): block inverses to iterate with instead of inverting ``D``,
    e.g. those of the last time step, whose shapes differ by a small fraction of an element.
    Any such approximation of ``D^-1`` still converges to the solution of ``A x = b``, only
    in more sweeps; if it has not converged in ``max_iterations``, ``D`` is inverted afresh.
    ``start``: the first iterate (default ``D^-1 b``). Stops when the update is below
    ``rtol`` of the solution; falls back to the dense LU if the fresh inverse has not
    converged either (cilia almost touching).

    One block (one cilium) is solved the same way: with a fresh inverse the first sweep is
    the direct solve, and with the last step's inverse about seven sweeps of two
    matrix-vector products take less time than the dense LU in a one-cilium step.

    Returns ``(x, inverse, sweeps)``: the inverse iterated with last (``None`` after the
    dense fallback) and the number of sweeps it took.
    """
    if inverse is not None:
        x, sweeps = _jacobi_sweeps(A, b, inverse, start, rtol, max_iterations)
        if x is not None:
            return x, inverse, sweeps
    k = A.shape[0] // n_blocks
    idx = np.arange(n_blocks)
    inverse = np.linalg.inv(A.reshape(n_blocks, k, n_blocks, k)[idx, :, idx, :])
    x, sweeps = _jacobi_sweeps(A, b, inverse, start, rtol, max_iterations)
    if x is not None:
        return x, inverse, sweeps
    return np.linalg.solve(A, b), None, max_iterations


def _jacobi_sweeps(A: NDArray, b: NDArray, inverse: NDArray, start: NDArray | None, rtol: float,
                   max_iterations: int) -> tuple[NDArray | None, int]:
    """Block-Jacobi sweeps with the block inverses ``inverse`` from ``start`` (default
    ``D^-1 b``): ``(x, sweeps)`` once the update is below ``rtol`` of ``x``, ``(None, sweeps)``
    if that has not happened in ``max_iterations`` sweeps or the iterate is not finite.
    The sweeps are one compiled call (:func:`_sweeps`)."""
    n_blocks, k, _ = inverse.shape
    x = np.matmul(inverse, b.reshape(n_blocks, k, 1)).reshape(-1) if start is None else start.copy()
    converged, sweeps = _sweeps(np.ascontiguousarray(A), np.ascontiguousarray(b), np.ascontiguousarray(inverse),
                                x, rtol, max_iterations)
    return (x, sweeps) if converged else (None, sweeps)


@kernel
def _sweeps(A: NDArray, b: NDArray, inverse: NDArray, x: NDArray, rtol: float, max_iterations: int) -> tuple[bool, int]:
    """``x <- x + D^-1 (b - A x)`` in place until ``max |dx| <= rtol max |x|``: ``(True,
    sweeps)``, or ``(False, sweeps)`` after ``max_iterations`` or at an iterate that is not
    finite. The products by BLAS (numba's ``np.dot``), the update, the stopping test and
    the finiteness check in one pass: as numpy calls, their overhead and temporaries cost
    a third of each sweep of six cilia."""
    n_blocks, k, _ = inverse.shape
    dx = np.empty_like(x)
    sweep = 0
    for sweep in range(1, max_iterations + 1):
        r = b - np.dot(A, x)
        for c in range(n_blocks):
            dx[c * k:(c + 1) * k] = np.dot(inverse[c], r[c * k:(c + 1) * k])
        update = size = 0.0
        finite = True
        for i in range(x.size):
            x[i] += dx[i]
            update = max(update, abs(dx[i]))
            size = max(size, abs(x[i]))
            finite = finite and np.isfinite(x[i])
        if not finite:
            return False, sweep
        if update <= rtol * size:
            return True, sweep
    return False, sweep


MAGNETIZATION_MODELS = ("local", "integral")


def magnetization_model(material: MagneticMaterial, model: str, period: float | None = None):
    """The magnetization model named ``model``: ``"integral"``, the integral equation over all
    strips (with the periodic images of a cell of width ``period`` [m]), or ``"local"``, the
    thin-strip model (:class:`IntegralEquationMagnetization`, :class:`LocalMagnetization`)."""
    if model == "local":
        return LocalMagnetization(material)
    if model == "integral":
        return IntegralEquationMagnetization(material, period=period)
    raise ValueError(f"magnetic model must be one of {MAGNETIZATION_MODELS}, got {model!r}")
