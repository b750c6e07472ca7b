"""A case is data: a frozen, validated description of one simulation, loaded from TOML.

All values in SI units. Every section and key is optional; the defaults are the
reference in-phase case of SPEC section 5 at ``a / L = 1.67``. Unknown keys and values
out of range are refused before any work starts, with the key and the allowed range.

```toml
[geometry]   length = 100e-6, h0 = 2e-6, h1 = 1e-6, spacing = 167e-6, height = 200e-6
[material]   youngs_modulus = 1e6, density = 1600, chi_parallel = 4.6, chi_perpendicular = 0.8,
             chi_reading = "intrinsic"
[fluid]      viscosity = 1e-3, pressure_gradient = 0.0
[field]      amplitude = 22.6e-3, period = 20e-3, phase = "in-phase"   # or "10/3", or radians
[numerics]   beam_elements = 40, fluid_elements = [28, 30], dt = 1e-6, gamma = 1.0, beta = 0.5,
             magnetics = "integral", contact_gap = 1e-6, min_separation = 0.5e-6
[run]        beats = 3, output_every = 100, checkpoint_every = 2000, snapshots = [], snapshot_every = 0
```
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .cell import UnitCell, parse_phase_ratio, unit_cell_from_angle, unit_cell_from_ratio, wave_velocity
from .constants import MU0



class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Geometry(_Section):
    length: float = Field(100e-6, gt=0, le=1e-2, description="cilium length L [m]")
    h0: float = Field(2e-6, gt=0, description="thickness at the clamp [m]")
    h1: float = Field(1e-6, gt=0, description="thickness at the tip [m]")
    spacing: float = Field(167e-6, gt=0, description="pitch a between cilia [m]")
    height: float = Field(200e-6, gt=0, description="channel height H [m]")


class Material(_Section):
    youngs_modulus: float = Field(1e6, gt=0, description="E [Pa]")
    density: float = Field(1600.0, ge=0, description="rho [kg/m^3]")
    chi_parallel: float = Field(4.6, ge=0)
    chi_perpendicular: float = Field(0.8, ge=0)
    chi_reading: Literal["intrinsic", "apparent"] = "intrinsic"


class Fluid(_Section):
    viscosity: float = Field(1e-3, gt=0, description="mu [Pa s]")
    pressure_gradient: float = Field(0.0, description="imposed mean -dp/dx [Pa/m] (back pressure when < 0)")


class FieldSpec(_Section):
    amplitude: float = Field(22.6e-3, ge=0, description="B0 [T]")
    period: float = Field(20e-3, gt=0, description="t_ref [s], one field revolution")
    phase: str | float = Field("in-phase", description="'in-phase', 'p/q' (n = p/q > 2) or dphi [rad]")

    @field_validator("phase")
    @classmethod
    def _phase(cls, v):
        if isinstance(v, str) and v.strip() != "in-phase":
            parse_phase_ratio(v)
        return v


class Numerics(_Section):
    beam_elements: int = Field(40, ge=2, le=400)
    fluid_elements: tuple[int, int] = (28, 30)
    dt: float = Field(1e-6, gt=0, le=1e-3, description="time step [s]")
    gamma: float = Field(1.0, ge=0.5, le=2.0)
    beta: float = Field(0.5, gt=0, le=2.0)
    magnetics: Literal["integral", "local"] = "integral"
    adaptive: bool = Field(False, description="adapt dt to the local error estimate (dt is the first step)")
    tolerance: float = Field(5e-3, gt=0, le=1.0, description="adaptive: local velocity error per step, in units of L / t_beat")
    dt_min: float = Field(1e-8, gt=0, description="adaptive: smallest step [s]")
    dt_max: float = Field(5e-5, gt=0, description="adaptive: largest step [s]")
    contact_gap: float = Field(1e-6, gt=0, description="lowest height of the beam axis above the wall [m] "
                               "(default h0/2: the axis of a cilium lying on the wall)")
    min_separation: float = Field(0.5e-6, gt=0, description="closest allowed approach of two cilia [m]")
    mesh_x_width: float | None = Field(None, gt=0, description="half-width of the refined zone around each base, "
                                       "in units of L (default 1.2: the sweep with a margin)")
    mesh_x_strength: float = Field(20.0, ge=0, description="element density in the refined zone minus 1 "
                                   "(20: at a / L = 5 the 28 elements of a cell put <= 4 beam spacings per element "
                                   "where the cilium moves)")
    mesh_y_strength: float = Field(1.5, ge=0)

    @field_validator("fluid_elements")
    @classmethod
    def _elements(cls, v):
        if v[0] < 4 or v[1] < 4:
            raise ValueError(f"fluid_elements must be at least (4, 4), got {v}")
        return v


class Run(_Section):
    beats: float = Field(3.0, gt=0, le=1000, description="beat cycles to run (t_beat = t_ref / 2)")
    output_every: int = Field(100, ge=1, description="steps between recorded shapes")
    checkpoint_every: int = Field(2000, ge=1, description="steps between checkpoints")
    snapshots: tuple[float, ...] = Field((), description="times [s] of field snapshots (VTU, for ParaView)")
    snapshot_every: int = Field(0, ge=0, description="steps between field snapshots, for animations and "
                                "particle paths (0: none)")
    figures: bool = Field(True, description="write flux.png, tips.png, shapes.png at the end")


class Case(_Section):
    """One simulation case (see the module docstring for the TOML layout)."""

    name: str = "reference-in-phase"
    geometry: Geometry = Geometry()
    material: Material = Material()
    fluid: Fluid = Fluid()
    field: FieldSpec = FieldSpec()
    numerics: Numerics = Numerics()
    run: Run = Run()

    @model_validator(mode="after")
    def _consistent(self):
        g, nm = self.geometry, self.numerics
        if g.height <= 1.05 * g.length:
            raise ValueError(
                f"geometry.height = {g.height} must exceed the cilium's reach: > 1.05 * length = {1.05 * g.length}"
            )
        if g.spacing <= g.length * 1.02:
            raise ValueError(
                f"geometry.spacing = {g.spacing} must exceed 1.02 * length = {1.02 * g.length}: cilia lying "
                "along the wall would overlap at rest"
            )
        if nm.adaptive and nm.gamma <= 0.5:
            raise ValueError(
                f"numerics.gamma = {nm.gamma} must be > 0.5 with numerics.adaptive = true: the error estimate "
                "is the (gamma - 1/2) term of the Newmark velocity update (allowed: 0.5 < gamma <= 2)"
            )
        if nm.adaptive and nm.dt_min >= nm.dt_max:
            raise ValueError(f"numerics.dt_min = {nm.dt_min} must be < numerics.dt_max = {nm.dt_max}")
        if nm.contact_gap > g.h0:
            raise ValueError(f"numerics.contact_gap must be <= h0 = {g.h0}, got {nm.contact_gap}")
        widest = self.widest_fluid_element_in_reach()
        spacing = g.length / nm.beam_elements
        if widest > 4.0 * spacing:
            raise ValueError(
                f"the fluid mesh is too coarse for the beam: elements up to {widest:.3e} m wide where the cilia "
                f"move, more than 4 beam-node spacings ({4 * spacing:.3e} m); raise numerics.fluid_elements[0] "
                "or numerics.mesh_x_strength, or lower numerics.beam_elements"
            )
        return self

    # --- derived quantities -------------------------------------------------------------
    @property
    def unit_cell(self) -> UnitCell:
        phase, a = self.field.phase, self.geometry.spacing
        if isinstance(phase, str):
            if phase.strip() == "in-phase":
                return UnitCell(1, a, 0.0)
            return unit_cell_from_ratio(parse_phase_ratio(phase), a)
        return unit_cell_from_angle(phase, a)

    @property
    def beat_period(self) -> float:
        """t_beat = t_ref / 2 [s] (the couple is even in B)."""
        return 0.5 * self.field.period

    @property
    def n_steps(self) -> int:
        return int(round(self.run.beats * self.beat_period / self.numerics.dt))

    def dimensionless_groups(self) -> dict[str, float]:
        """Mn, Fn, In of SPEC section 5 (with h = h0)."""
        g, m = self.geometry, self.material
        tb = self.beat_period
        return {
            "Mn": 12 * self.field.amplitude**2 * g.length**2 / (MU0 * m.youngs_modulus * g.h0**2),
            "Fn": 12 * self.fluid.viscosity * g.length**3 / (m.youngs_modulus * g.h0**3 * tb),
            "In": 12 * m.density * g.length**4 / (m.youngs_modulus * g.h0**2 * tb**2),
        }

    def wave(self) -> tuple[float, str]:
        return wave_velocity(self.unit_cell.phase_difference, 2 * np.pi / self.field.period)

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
    return Case(**data)


def describe_validation_error(err: ValidationError) -> str:
    """One line per problem: ``section.key: message``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "case"
        lines.append(f"{loc}: {e['msg']}")
    return "\n".join(lines)
