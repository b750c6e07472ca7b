"""A case is data: a frozen, validated description of one simulation, loaded from TOML.

All values in SI units. Every section and key is optional; the defaults are the
reference in-phase case of Khaderi et al. (2011) at ``a / L = 1.67``, its numerics those
of magcilia's accuracy (the boundary-integral coupling and the adaptive second-order
step; the paper's own, point collocation on the fluid mesh with a fixed Newmark step, is
``coupling = "points"``, ``scheme = "newmark"``, ``adaptive = false``). Unknown keys,
non-finite numbers and values out of range are refused before any work starts, with the
key and the allowed range. :func:`case_keys` lists every key with its unit, default and
range (the documentation's reference of the case file is generated from it). The
sections and their keys::

    [geometry]   length = 100e-6, h0 = 2e-6, h1 = 1e-6, spacing = 167e-6, height = 200e-6
    [material]   youngs_modulus = 1e6, density = 1600, chi_parallel = 4.6, chi_perpendicular = 0.8,
                 chi_reading = "intrinsic", remanent_magnetization = 0, remanent_angle = 0,
                 remanent_phase = "in-phase"
    [fluid]      viscosity = 1e-3, pressure_gradient = 0.0
    [field]      protocol = "rotating", amplitude = 22.6e-3, period = 20e-3, phase = "in-phase"   # or "10/3"
    [numerics]   beam_elements = 40, fluid_elements = [28, 30], dt = 1e-6, scheme = "bdf2",
                 magnetics = "integral", coupling = "boundary-integral", adaptive = true,
                 tolerance = 1e-3, contact_gap = 1e-6, ...
    [run]        beats = "periodic", max_beats = 10, output_every = 100, checkpoint_every = 2000, snapshots = [], ...
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator, model_validator

from .cell import UnitCell, parse_phase_ratio, turn_fraction, unit_cell, wave_velocity
from .constants import MU0


def key(default, unit: str, description: str, allowed: str | None = None, **constraints):
    """A case key: its default, its SI unit (``"1"`` for a dimensionless number, ``""`` for
    a name or a switch), a one-line description, and the range (pydantic's ``gt``, ``ge``,
    ``lt``, ``le``, ``max_length``; ``allowed``: the range in words, for a key that a
    validator checks). The reference of the case file is generated from these."""
    extra = {"unit": unit} if allowed is None else {"unit": unit, "allowed": allowed}
    return Field(default, description=description, json_schema_extra=extra, **constraints)


# Numbers and switches of a case are strict: a number is not read from a string or from
# true/false, a switch not from a number (an int is a float).
StrictInt = Annotated[int, Strict()]
StrictFloat = Annotated[float, Strict()]
StrictBool = Annotated[bool, Strict()]


class _Section(BaseModel):
    # frozen: a case is data; extra="forbid": a misspelt key is refused, not ignored;
    # allow_inf_nan=False: NaN and infinity are refused for every number, naming the key.
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Geometry(_Section):
    """The cilium and the channel."""

    length: StrictFloat = key(100e-6, "m", "cilium length L", gt=0, le=1e-2)
    h0: StrictFloat = key(2e-6, "m", "thickness at the clamped end", gt=0)
    h1: StrictFloat = key(1e-6, "m", "thickness at the free end (linear taper from h0)", gt=0)
    spacing: StrictFloat = key(167e-6, "m", "pitch a between neighbouring cilia (more than 1.02 L)", gt=0)
    height: StrictFloat = key(200e-6, "m", "channel height H (more than 1.05 L)", gt=0)


class Material(_Section):
    """The cilia's material."""

    youngs_modulus: StrictFloat = key(1e6, "Pa", "Young's modulus E", gt=0)
    density: StrictFloat = key(1600.0, "kg/m^3", "density of the cilia", ge=0)
    chi_parallel: StrictFloat = key(4.6, "1", "magnetic susceptibility along the cilium", ge=0)
    chi_perpendicular: StrictFloat = key(0.8, "1", "magnetic susceptibility across the cilium", ge=0)
    chi_reading: Literal["intrinsic", "apparent"] = key(
        "intrinsic", "", "the susceptibilities as material values (the magnetostatics adds "
        "demagnetisation) or as apparent values of the thin film")
    remanent_magnetization: StrictFloat | tuple[tuple[StrictFloat, StrictFloat], ...] = key(
        0.0, "A/m", "remanent magnetization M_r of a hard-magnetic material (NdFeB in PDMS: about 1e4 to 1e5), "
        "or a table [[s/L, M_r], ...] along the cilium, linear between its rows",
        allowed=">= 0; a table from s/L = 0 to 1, s/L rising")
    remanent_angle: StrictFloat | tuple[tuple[StrictFloat, StrictFloat], ...] = key(
        0.0, "rad", "direction of the remanent magnetization from the cilium's axis (0: from base to tip; "
        "counter-clockwise), turning with the cilium, or a table [[s/L, angle], ...]",
        allowed="finite; a table from s/L = 0 to 1, s/L rising")
    remanent_phase: str | StrictFloat = key(
        "in-phase", "rad", "programmed magnetization: cilium i's remanent magnetization turned by a further "
        "i dalpha, as field.phase gives its lag: 'in-phase', 'p/q' (dalpha = 2 pi q / p) or dalpha in radians")

    @field_validator("remanent_magnetization", "remanent_angle")
    @classmethod
    def _profile(cls, v, info):
        if isinstance(v, tuple):
            s_over_l = [row[0] for row in v]
            if len(v) < 2 or s_over_l[0] != 0.0 or s_over_l[-1] != 1.0 or np.any(np.diff(s_over_l) <= 0.0):
                raise ValueError(f"a table of {info.field_name} needs at least two rows [s/L, value] with s/L rising "
                                 f"strictly from 0 to 1, got s/L = {s_over_l}")
            values = [row[1] for row in v]
        else:
            values = [v]
        if info.field_name == "remanent_magnetization" and min(values) < 0.0:
            raise ValueError(f"remanent_magnetization must be >= 0 A/m, got {min(values)}")
        return v

    @field_validator("remanent_phase")
    @classmethod
    def _remanent_phase(cls, v):
        from .cell import turn_fraction

        turn_fraction(v, "material.remanent_phase")
        return v

    @property
    def remanence(self) -> float:
        """The largest remanent magnetization along the cilium [A/m] (0: not hard-magnetic)."""
        v = self.remanent_magnetization
        return float(max(row[1] for row in v)) if isinstance(v, tuple) else float(v)

    def remanent_profile(self, s_over_length: NDArray) -> tuple[NDArray, NDArray]:
        """``M_r`` [A/m] and its angle from the axis [rad] at ``s / L`` (linear between the rows
        of a table)."""
        def at(v):
            if isinstance(v, tuple):
                rows = np.asarray(v, dtype=float)
                return np.interp(s_over_length, rows[:, 0], rows[:, 1])
            return np.full(np.shape(s_over_length), float(v))

        return at(self.remanent_magnetization), at(self.remanent_angle)


class Fluid(_Section):
    """The fluid."""

    viscosity: StrictFloat = key(1e-3, "Pa s", "dynamic viscosity mu", gt=0)
    pressure_gradient: StrictFloat = key(0.0, "Pa/m", "imposed mean pressure gradient G = -d<p>/dx, which drives "
                                   "flow towards +x; the cilia pump towards -x, so G > 0 is a back pressure")


class FieldSpec(_Section):
    """The applied magnetic field: its protocol, strength, period and the lag between cilia."""

    protocol: Literal["rotating", "oscillating", "elliptical", "table"] = key(
        "rotating", "", "the field's waveform: rotating counter-clockwise, oscillating along field.direction, "
        "elliptical with field.axis_ratio, or a table of t, Bx, By over one period (field.table)")
    amplitude: StrictFloat = key(22.6e-3, "T", "field strength B0 (the peak of a table is its own)", ge=0)
    period: StrictFloat = key(20e-3, "s", "t_ref, one period of the field (a revolution of the rotating field)",
                              gt=0)
    phase: str | StrictFloat = key("in-phase", "rad", "phase lag between neighbours, a time shift of the "
                                   "protocol by phi / (2 pi) t_ref: 'in-phase', 'p/q' (n = p/q > 2, dphi = 2 pi / "
                                   "n), or dphi in radians")
    direction: StrictFloat = key(0.5 * np.pi, "rad", "oscillating: the field's direction from +x")
    axis_ratio: StrictFloat = key(0.5, "1", "elliptical: By over Bx amplitude (1: rotating, 0: oscillating along "
                                  "x, < 0: clockwise)", ge=-1.0, le=1.0)
    table: str | tuple[tuple[StrictFloat, StrictFloat, StrictFloat], ...] | None = key(
        None, "s, T", "table: a CSV file of rows t, Bx, By over one period (a path relative to the case file; "
        "read into the case), or the rows themselves; a periodic cubic spline between them",
        allowed="at least 4 rows, t rising strictly within [0, field.period), finite")

    @field_validator("phase")
    @classmethod
    def _phase(cls, v):
        if isinstance(v, str) and v.strip() != "in-phase":
            parse_phase_ratio(v)
        return v

    @field_validator("table", mode="before")
    @classmethod
    def _read_table(cls, v):
        if isinstance(v, str):
            return read_field_table(v)
        return v

    @model_validator(mode="after")
    def _protocol(self):
        if self.protocol == "table":
            if self.table is None:
                raise ValueError("field.table: protocol = \"table\" needs a table of t, Bx, By (a CSV file or rows)")
            if "amplitude" in self.model_fields_set:
                raise ValueError("field.amplitude: a table gives the field itself, in T; leave amplitude out")
            try:
                self.protocol_field()  # the table's own checks: rows, times, finiteness
            except ValueError as err:
                raise ValueError(f"field.table: {err}") from None
        elif self.table is not None:
            raise ValueError(f"field.table is read only with protocol = \"table\", not {self.protocol!r}")
        return self

    def protocol_field(self, phases: tuple[float, ...] = (0.0,)):
        """The field protocol (:mod:`magcilia.magnetics.fields`) with the lags ``phases`` [rad]."""
        from .magnetics import EllipticalField, OscillatingField, RotatingField, TableField

        if self.protocol == "rotating":
            return RotatingField(self.amplitude, self.period, phases)
        if self.protocol == "oscillating":
            return OscillatingField(self.amplitude, self.period, self.direction, phases)
        if self.protocol == "elliptical":
            return EllipticalField(self.amplitude, self.period, self.axis_ratio, phases)
        rows = np.asarray(self.table, dtype=float)
        return TableField(tuple(rows[:, 0]), tuple(map(tuple, rows[:, 1:])), self.period, phases)


def read_field_table(path: str | Path) -> tuple[tuple[float, float, float], ...]:
    """The rows ``t, Bx, By`` [s, T, T] of the CSV file ``path`` (a first line that is not
    numbers, a header, is skipped; ``#`` starts a comment); ``ValueError`` naming
    ``field.table`` where it cannot be read or has not three columns."""
    try:
        with open(path) as fh:
            lines = [line.split("#", 1)[0].strip() for line in fh]
    except OSError as err:
        raise ValueError(f"field.table: cannot read {path}: {err.strerror or err}") from None
    rows = []
    for k, line in enumerate(lines):
        if not line:
            continue
        parts = [x.strip() for x in line.split(",")]
        try:
            values = tuple(float(x) for x in parts)
        except ValueError:
            if not rows and k == next(i for i, x in enumerate(lines) if x):
                continue  # the header
            raise ValueError(f"field.table: line {k + 1} of {path} is not three numbers: {line!r}") from None
        if len(values) != 3:
            raise ValueError(f"field.table: line {k + 1} of {path} has {len(values)} columns, not t, Bx, By")
        rows.append(values)
    return tuple(rows)


class Numerics(_Section):
    """Discretisation and solver settings."""

    beam_elements: StrictInt = key(40, "1", "beam elements per cilium",
                                   allowed=">= 2 (>= 3 with the boundary integral), <= 400", ge=2, le=400)
    fluid_elements: tuple[StrictInt, StrictInt] = key((28, 30), "1", "fluid elements (x, y) per a x H strip of the "
                                                      "cell (the point collocation's mesh, and the mesh that "
                                                      "reconstructs flow fields)", allowed="each in [4, 2000]")
    dt: StrictFloat = key(1e-6, "s", "time step (adaptive: the first step)", gt=0, le=1e-3)
    scheme: Literal["bdf2", "newmark"] = key(
        "bdf2", "", "time scheme: the second-order BDF2 with the geometry extrapolated to the end of the step, "
        "or the reference Newmark step with the geometry at its start (the paper's, first order)")
    gamma: StrictFloat | None = key(None, "1", "Newmark gamma (scheme = \"newmark\" only; default 1)", ge=0.5,
                                    le=2.0)
    beta: StrictFloat | None = key(None, "1", "Newmark beta (scheme = \"newmark\" only; default 1/2)", gt=0, le=2.0)
    magnetics: Literal["integral", "local"] = key("integral", "", "magnetization model: the integral "
                                                  "equation over all cilia, or the local thin strip")
    adaptive: StrictBool = key(True, "", "adapt dt to the local error estimate (false: a fixed step dt)")
    tolerance: StrictFloat = key(1e-3, "1", "adaptive: the local position error of a step over the step, in "
                                 "units of L / t_beat (weighted by dt / t_beat and summed over a beat: its local "
                                 "position errors in units of L)", gt=0, le=1.0)
    dt_min: StrictFloat = key(1e-8, "s", "adaptive: smallest step", gt=0)
    dt_max: StrictFloat = key(5e-5, "s", "adaptive: largest step", gt=0)
    contact_gap: StrictFloat = key(1e-6, "m", "lowest height of the beam axis above the wall (h0 / 2: the "
                             "axis of a cilium lying on the wall; at most h0)", allowed="[h0 / 4, h0]", gt=0)
    min_separation: StrictFloat = key(0.5e-6, "m", "closest allowed approach of two cilia", gt=0)
    mesh_x_width: StrictFloat | None = key(None, "1", "half-width of the refined zone around each base, in "
                                     "units of L (default 1.2: the sweep with a margin)", gt=0)
    mesh_x_strength: StrictFloat = key(20.0, "1", "element density in the refined zone minus 1", ge=0)
    mesh_y_strength: StrictFloat = key(1.5, "1", "element density at the bottom wall minus 1", ge=0)
    coupling: Literal["points", "boundary-integral"] = key(
        "boundary-integral", "", "beam-fluid coupling: the boundary integral of the cilia as arcs in the "
        "channel's Green's function, or point collocation at the beam nodes on the fluid mesh (the paper's)")
    arc_nodes: StrictInt | None = key(None, "1", "boundary-integral: Chebyshev nodes per cilium, at least "
                                      "beam_elements + 1 (default: beam_elements + 1)", le=4000)
    arc_fine_nodes: StrictInt | None = key(None, "1", "boundary-integral: nodes of the wall image's quadrature, "
                                           "at least arc_nodes (default: 4 arc_nodes)", le=16000)

    @field_validator("fluid_elements")
    @classmethod
    def _elements(cls, v):
        if not (4 <= v[0] <= 2000 and 4 <= v[1] <= 2000):
            raise ValueError(f"fluid_elements must be two integers in [4, 2000], got {v}")
        return v

    @property
    def newmark_parameters(self) -> tuple[float, float]:
        """``(gamma, beta)`` of the Newmark scheme: the keys, or the reference (1, 1/2)."""
        return (1.0 if self.gamma is None else self.gamma, 0.5 if self.beta is None else self.beta)


class Run(_Section):
    """What a run does and writes."""

    beats: StrictFloat | Literal["periodic"] = key(
        "periodic", "1", "beat cycles to run (t_beat = t_ref / 2), a number in (0, 1000], or \"periodic\": until the "
        "last beat repeats the one before to run.periodic_tolerance (checked every 1/64 of a beat), at most "
        "run.max_beats",
        allowed='> 0, <= 1000, or "periodic"')
    max_beats: StrictInt = key(10, "1", "with beats = \"periodic\": the most beat cycles to run", ge=2, le=1000)
    periodic_tolerance: StrictFloat = key(1e-3, "1", "a beat is periodic when its Q_p, Q_n and net flow change "
                                          "by less than this from the beat before (relative) and its end shape "
                                          "lies this close to its start shape (in units of L)", gt=0, lt=1)
    output_every: StrictInt = key(100, "1", "steps between recorded shapes and flux checks", ge=1)
    checkpoint_every: StrictInt = key(2000, "1", "steps between checkpoints", ge=1)
    snapshots: tuple[StrictFloat, ...] = key((), "s", "times of flow field snapshots (VTU, for ParaView), "
                                              "within the run", max_length=100_000)
    snapshot_every: StrictInt = key(0, "1", "steps between flow field snapshots, for animations and particle "
                              "paths (0: none)", ge=0)
    figures: StrictBool = key(True, "", "write flux.png, tips.png, shapes.png at the end")
    start_from: str | None = key(None, "", "a finished run's directory (its results.nc) whose last beat gives "
                                 "the start: each cilium in the shape, and with the rates, of that run's first "
                                 "cilium at the time of the beat its phase lag asks for (default: the straight "
                                 "cilia at rest)")

    @field_validator("beats")
    @classmethod
    def _beats(cls, v):
        if v != "periodic" and not 0 < v <= 1000:
            raise ValueError(f"run.beats must be a number in (0, 1000] or \"periodic\", got {v!r}")
        return v

    @property
    def periodic(self) -> bool:
        """Whether the run goes on until its cycle is periodic (``beats = "periodic"``)."""
        return self.beats == "periodic"

    @property
    def most_beats(self) -> float:
        """The beat cycles the run lasts at most: ``beats``, or ``max_beats`` when periodic."""
        return float(self.max_beats) if self.periodic else self.beats


class Case(_Section):
    """One simulation case (see the module docstring for the TOML layout)."""

    name: str = key("reference-in-phase", "", "a name for the case, written into its results")
    geometry: Geometry = Geometry()
    material: Material = Material()
    fluid: Fluid = Fluid()
    field: FieldSpec = FieldSpec()
    numerics: Numerics = Numerics()
    run: Run = Run()

    @model_validator(mode="after")
    def _consistent(self):
        g, nm = self.geometry, self.numerics
        self.unit_cell  # noqa: B018 - field.phase must give a unit cell (raises naming the key)
        if g.height <= 1.05 * g.length:
            raise ValueError(
                f"geometry.height = {g.height} must exceed the cilium's reach: > 1.05 * length = {1.05 * g.length}"
            )
        if g.spacing <= g.length * 1.02:
            raise ValueError(
                f"geometry.spacing = {g.spacing} must exceed 1.02 * length = {1.02 * g.length}: cilia lying "
                "along the wall would overlap at rest"
            )
        if nm.adaptive and nm.scheme != "bdf2":
            raise ValueError(
                f"numerics.adaptive = true needs numerics.scheme = \"bdf2\" (got {nm.scheme!r}): the adaptive step "
                "estimates the error of the BDF2 step; the Newmark scheme runs at a fixed step (adaptive = false)"
            )
        newmark_keys = [k for k in ("gamma", "beta") if getattr(nm, k) is not None]
        if nm.scheme != "newmark" and newmark_keys:
            raise ValueError(f"numerics.{newmark_keys[0]} applies to numerics.scheme = \"newmark\" only (got "
                             f"scheme = {nm.scheme!r}); remove it or set scheme = \"newmark\"")
        if nm.coupling == "boundary-integral":
            self._check_arc_nodes()
        if nm.adaptive and nm.dt_min >= nm.dt_max:
            raise ValueError(f"numerics.dt_min = {nm.dt_min} must be < numerics.dt_max = {nm.dt_max}")
        if not (0.25 * g.h0 <= nm.contact_gap <= g.h0):
            raise ValueError(
                f"numerics.contact_gap = {nm.contact_gap} must lie in [h0 / 4, h0] = [{0.25 * g.h0}, {g.h0}]: the "
                "beam axis of a cilium lying on the wall is h0 / 2 above it, and nodes held much closer lie in the "
                "discrete no-slip layer of the wall, which holds the cilium there"
            )
        beat = self.beat_period
        for name, step in (("dt", nm.dt), ("dt_max", nm.dt_max if nm.adaptive else 0.0)):
            if step > beat / 100:
                raise ValueError(
                    f"numerics.{name} = {step} must be <= t_beat / 100 = {beat / 100} (t_beat = field.period / 2): "
                    "a beat needs at least a hundred steps"
                )
        if self.run.most_beats * beat < nm.dt:
            raise ValueError(
                f"run.beats = {self.run.beats} is shorter than one time step (numerics.dt = {nm.dt} s, t_beat = "
                f"{beat} s): allowed run.beats >= {nm.dt / beat}"
            )
        end = self.run.most_beats * beat
        late = [t for t in self.run.snapshots if not (0.0 <= t <= end)]
        if late:
            raise ValueError(f"run.snapshots must lie in [0, run.beats * t_beat] = [0, {end}] s, got {late[:3]}")
        widest = self.widest_fluid_element_in_reach()
        spacing = g.length / nm.beam_elements
        if nm.coupling == "points" and widest > 4.0 * spacing:  # the point mobility's condition
            raise ValueError(
                f"the fluid mesh is too coarse for the beam: elements up to {widest:.3e} m wide where the cilia "
                f"move, more than 4 beam-node spacings ({4 * spacing:.3e} m); raise numerics.fluid_elements[0] "
                "or numerics.mesh_x_strength, or lower numerics.beam_elements"
            )
        return self

    def _check_arc_nodes(self) -> None:
        from .fluid.arcs import least_arc_nodes

        nm = self.numerics
        if nm.beam_elements < 3:
            raise ValueError(f"numerics.beam_elements = {nm.beam_elements} must be >= 3 with numerics.coupling = "
                             "\"boundary-integral\": the arcs are splines through the beam nodes, and through three "
                             "nodes of a cilium lying along the wall they dip below it (allowed: 3 to 400)")
        least = least_arc_nodes(nm.beam_elements)
        if nm.arc_nodes is not None and nm.arc_nodes < least:
            raise ValueError(f"numerics.arc_nodes = {nm.arc_nodes} must be >= beam_elements + 1 = {least} "
                             "(with fewer the arcs do not see every beam node's motion), at most 4000")
        if nm.arc_fine_nodes is not None and nm.arc_fine_nodes < self.arc_nodes[0]:
            raise ValueError(f"numerics.arc_fine_nodes = {nm.arc_fine_nodes} must be >= numerics.arc_nodes = "
                             f"{self.arc_nodes[0]}, at most 16000")

    # --- derived quantities -------------------------------------------------------------
    @property
    def arc_nodes(self) -> tuple[int, int]:
        """The boundary-integral coupling's Chebyshev nodes per cilium and the nodes of its
        wall-image quadrature (``numerics.arc_nodes``, ``numerics.arc_fine_nodes`` or their
        defaults)."""
        from .fluid.arcs import FINE_PER_NODE, least_arc_nodes

        nm = self.numerics
        nodes = least_arc_nodes(nm.beam_elements) if nm.arc_nodes is None else nm.arc_nodes
        return nodes, FINE_PER_NODE * nodes if nm.arc_fine_nodes is None else nm.arc_fine_nodes

    @property
    def unit_cell(self) -> UnitCell:
        """The cell of ``field.phase`` and ``material.remanent_phase`` (:mod:`magcilia.cell`)."""
        return unit_cell(turn_fraction(self.field.phase), self.geometry.spacing,
                         turn_fraction(self.material.remanent_phase, "material.remanent_phase"), self.even_couple)

    @property
    def even_couple(self) -> bool:
        """Whether the couple repeats every half period of the field: a couple even in B
        (no remanent magnetization) under a field with ``B(t + t_ref/2) = -B(t)``."""
        return self.material.remanence == 0.0 and self.field.protocol_field().half_period_antisymmetric

    @property
    def beat_period(self) -> float:
        """t_beat [s]: the period of the couple, ``t_ref / 2`` where it is even in B over a
        half-period-antisymmetric field (:attr:`even_couple`), ``t_ref`` otherwise."""
        return 0.5 * self.field.period if self.even_couple else self.field.period

    @property
    def field_peak(self) -> float:
        """B0 [T]: ``field.amplitude``, or the peak ``|B|`` of a table."""
        return self.field.protocol_field().peak

    @property
    def n_steps(self) -> int:
        return int(round(self.run.most_beats * self.beat_period / self.numerics.dt))

    def dimensionless_groups(self) -> dict[str, float]:
        """The magneto-elastic number ``Mn = 12 B0^2 L^2 / (mu0 E h0^2)`` (induced couple over
        bending), the remanent one ``Mr = 12 M_r B0 L^2 / (E h0^2)`` (``M_r B0 L^2 h / (E I)``,
        the remanent couple over bending, ``M_r`` the largest along the cilium), the fluid
        number ``Fn = 12 mu L^3 / (E h0^3 t_beat)`` and the inertia number
        ``In = 12 rho L^4 / (E h0^2 t_beat^2)``; ``B0`` the field's peak."""
        g, m = self.geometry, self.material
        tb, b0 = self.beat_period, self.field_peak
        return {
            "Mn": 12 * b0**2 * g.length**2 / (MU0 * m.youngs_modulus * g.h0**2),
            "Mr": 12 * m.remanence * b0 * g.length**2 / (m.youngs_modulus * g.h0**2),
            "Fn": 12 * self.fluid.viscosity * g.length**3 / (m.youngs_modulus * g.h0**3 * tb),
            "In": 12 * m.density * g.length**4 / (m.youngs_modulus * g.h0**2 * tb**2),
        }

    def wave(self) -> tuple[float, str]:
        """The wave of the couple's pattern over the cilia (:func:`magcilia.cell.wave_velocity`):
        the field's lag, plus the magnetization's turn where the material is hard-magnetic."""
        cell = self.unit_cell
        lag = cell.phase_difference + (cell.magnet_offset if self.material.remanence > 0.0 else 0.0)
        return wave_velocity(lag, 2 * np.pi / self.field.period, self.even_couple)

    def remanent(self, s_over_length: NDArray):
        """The :class:`~magcilia.magnetics.RemanentMagnetization` of the cell's cilia at the
        element midpoints ``s / L`` (ne,): the profile along the cilium, each cilium's turned
        by its programmed angle; None where the material is not hard-magnetic."""
        if self.material.remanence == 0.0:
            return None
        from .magnetics import RemanentMagnetization

        magnitude, angle = self.material.remanent_profile(np.asarray(s_over_length, dtype=float))
        turns = np.asarray(self.unit_cell.magnet_angles)[:, None]
        return RemanentMagnetization(np.broadcast_to(magnitude, (turns.size, magnitude.size)).copy(),
                                     angle[None, :] + turns)

    def mesh_grading(self):
        from .fluid import MeshGrading

        nm, g = self.numerics, self.geometry
        half = (1.2 if nm.mesh_x_width is None else nm.mesh_x_width) * g.length / g.spacing
        if half >= 0.5:  # the cilia sweep the whole cell: uniform in x
            return MeshGrading(x_center=0.5, x_width=0.5, x_strength=0.0, y_width=g.length / g.height,
                               y_strength=nm.mesh_y_strength)
        return MeshGrading(x_center=0.5, x_width=half, x_strength=nm.mesh_x_strength, y_width=g.length / g.height,
                           y_strength=nm.mesh_y_strength)

    def widest_fluid_element_in_reach(self) -> float:
        """Widest fluid element whose x-range meets the cilium's sweep ``|x - x_base| <= L`` [m]."""
        from .fluid import ChannelMesh

        g = self.geometry
        mesh = ChannelMesh(g.spacing, g.height, 1, *self.numerics.fluid_elements, self.mesh_grading())
        xv = mesh.x_vertices
        base = 0.5 * g.spacing
        d = np.abs(0.5 * (xv[1:] + xv[:-1]) - base)
        d = np.minimum(d, g.spacing - d)
        inside = d <= g.length
        return float(np.max(np.diff(xv)[inside]))


def load_case(path: str | Path | None) -> Case:
    """The case in TOML file ``path`` (``None``: the reference in-phase case)."""
    if path is None:
        return Case()
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    table = data.get("field", {}).get("table") if isinstance(data.get("field"), dict) else None
    if isinstance(table, str) and not Path(table).is_absolute():  # relative to the case file
        data["field"] = {**data["field"], "table": str(Path(path).parent / table)}
    return Case(**data)


def changed_keys(a: Case, b: Case) -> list[str]:
    """The dotted keys whose values differ between two cases, e.g. ``["field.amplitude"]``."""
    da, db = a.model_dump(), b.model_dump()
    keys = []
    for section in ("name", *SECTIONS):
        if isinstance(da[section], dict):
            keys += [f"{section}.{k}" for k in da[section] if da[section][k] != db[section][k]]
        elif da[section] != db[section]:
            keys.append(section)
    return keys


#: the models whose errors name them (``ValidationError.title``), for the closest-key hint
_MODELS: dict[str, type[BaseModel]] = {"Case": Case}


def describe_validation_error(err: ValidationError, model: type[BaseModel] | None = None) -> str:
    """One line per problem: ``section.key: message``; an unknown key with the closest valid
    key of its table where one is close (``model``: the model validated, default the one
    named by the error, :class:`Case` or a sweep's)."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "not a key of this table" + _closest_key(model or _MODELS.get(err.title), e["loc"])
        lines.append(f"{loc}: {msg}" if loc else msg)  # a check across keys names its keys itself
    return "\n".join(lines)


def _closest_key(model: type[BaseModel] | None, loc: tuple) -> str:
    """``"; did you mean 'length'?"`` for the unknown key at ``loc`` of ``model``, with the
    valid keys of its table where none is close."""
    import difflib
    import typing

    for part in loc[:-1]:
        field = model.model_fields.get(str(part)) if model is not None else None
        annotation = None if field is None else field.annotation
        model = annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else next(
            (a for a in typing.get_args(annotation) if isinstance(a, type) and issubclass(a, BaseModel)), None)
    if model is None:
        return ""
    keys = list(model.model_fields)
    close = difflib.get_close_matches(str(loc[-1]), keys, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else f"; its keys are {', '.join(keys)}"


SECTIONS = ("geometry", "material", "fluid", "field", "numerics", "run")


def _allowed(info) -> str:
    """The allowed range of a field, from its pydantic constraints and type."""
    import typing

    if "allowed" in (info.json_schema_extra or {}):
        return info.json_schema_extra["allowed"]
    bounds = []
    for meta in info.metadata:
        for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            value = getattr(meta, attr, None)
            if value is not None:
                bounds.append(f"{sign} {value:g}")
    if typing.get_origin(info.annotation) is Literal:
        return " or ".join(f'"{a}"' for a in typing.get_args(info.annotation))
    return ", ".join(bounds)


def case_keys() -> list[dict]:
    """Every key of a case file: ``section``, ``key``, ``unit``, ``default``, ``allowed``
    (the range, or the choices), ``description``; in the order of the sections."""
    rows = [{"section": "", "key": "name", "unit": "", "default": Case().name, "allowed": "",
             "description": Case.model_fields["name"].description}]
    for section in SECTIONS:
        model = Case.model_fields[section].annotation
        for name, info in model.model_fields.items():
            rows.append({"section": section, "key": name, "unit": (info.json_schema_extra or {}).get("unit", ""),
                         "default": info.default, "allowed": _allowed(info), "description": info.description})
    return rows
