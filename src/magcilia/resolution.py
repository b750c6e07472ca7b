"""A case's resolution levels and the extrapolation of its results to ``h -> 0``.

The levels refine the beam and the fluid together (``beam_elements = n``,
``fluid_elements`` scaled by ``n / n_case``, rounded up: :func:`level_elements`; the arcs'
nodes of the boundary integral follow ``n``, by their default or, where the case sets
them, scaled alike), with the time step of the case held (or, for an adaptive case, its
tolerance). Each of the net flow, effectiveness, ``Q_p`` and ``Q_n`` of the last complete
cycle is fitted with ``Q(h) = Q_inf + C h^p``, ``h = n_case / n``
(:func:`magcilia.validation.orders.extrapolate`). Running the levels and writing their
files is :mod:`magcilia.converge`; a sweep's error bars use the same levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import Case
from .cost import case_info
from .fluid.arcs import least_arc_nodes
from .summaries import METRICS, SweepCase, summary_value
from .validation.orders import Extrapolation, extrapolate

# the refinement factors of the levels, relative to the case's own resolution: two coarser,
# the case itself, two finer
DEFAULT_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5)
QUANTITIES = ("net_flow", "effectiveness", "Q_p", "Q_n")


def level_elements(case: Case, factor: float) -> tuple[int, tuple[int, int]]:
    """Beam elements and fluid elements ``(x, y)`` of the level refined by ``factor``: each
    count of the case times ``factor``, rounded up (to within 1e-9, so that exact products
    stay exact)."""
    nm = case.numerics

    def scaled(k: int) -> int:
        return max(2, math.ceil(k * factor - 1e-9))

    return scaled(nm.beam_elements), (scaled(nm.fluid_elements[0]), scaled(nm.fluid_elements[1]))


def level_id(beam_elements: int) -> str:
    return f"beam_elements-{beam_elements:03d}"


def level_case(case: Case, factor: float) -> Case:
    """The case at the resolution refined by ``factor`` (figures off: the levels are read,
    not looked at)."""
    n, mesh = level_elements(case, factor)
    data = case.model_dump()
    data["name"] = f"{case.name}:{level_id(n)}"
    data["numerics"].update(beam_elements=n, fluid_elements=mesh)
    nm = case.numerics
    if nm.arc_nodes is not None:  # the boundary integral's nodes set by the case: refined with the beam
        nodes = max(math.ceil(nm.arc_nodes * n / nm.beam_elements - 1e-9), least_arc_nodes(n))
        data["numerics"]["arc_nodes"] = nodes
        if nm.arc_fine_nodes is not None:
            data["numerics"]["arc_fine_nodes"] = max(math.ceil(nm.arc_fine_nodes * n / nm.beam_elements - 1e-9),
                                                     nodes)
    data["run"]["figures"] = False
    return Case(**data)


def levels(case: Case, factors: tuple[float, ...] = DEFAULT_FACTORS) -> list[SweepCase]:
    """The level cases of ``case``, coarse to fine, as cases of a sweep (id ``beam_elements-NNN``).
    ``factors``: at least four, in (0, 8], one of them 1 (the case's own resolution, whose
    error the extrapolation estimates)."""
    if len(factors) < 4:
        raise ValueError(f"factors: at least four levels are needed for an order and a band, got {len(factors)}")
    if any(not (0.0 < f <= 8.0) for f in factors) or 1.0 not in factors:
        raise ValueError(f"factors must lie in (0, 8] and include 1 (the case itself), got {list(factors)}")
    from pydantic import ValidationError

    from .config import describe_validation_error

    cases = []
    for f in sorted(factors):
        try:
            cases.append(level_case(case, f))
        except ValidationError as err:
            raise ValueError(f"the level at factor {f:g} ({level_elements(case, f)[0]} beam elements) is not a valid "
                             f"case:\n{describe_validation_error(err)}") from err
    ns = [c.numerics.beam_elements for c in cases]
    if len(set(ns)) != len(ns):
        raise ValueError(f"factors {sorted(factors)} give repeated levels (beam elements {ns}); spread them wider")
    return [SweepCase(level_id(n), (i,), (n,), c) for i, (n, c) in enumerate(zip(ns, cases))]


@dataclass(frozen=True)
class Convergence:
    """The levels' values and, per quantity, the :class:`~magcilia.validation.orders.Extrapolation`."""

    case: Case
    beam_elements: tuple[int, ...]
    fluid_elements: tuple[tuple[int, int], ...]
    values: dict[str, tuple[float, ...]]
    fits: dict[str, Extrapolation]
    wall_times: tuple[float, ...]
    memory_gib: tuple[float, ...]
    #: the beam elements of the levels whose last beat was not periodic to run.periodic_tolerance
    not_periodic: tuple[int, ...] = ()

    @property
    def h(self) -> NDArray:
        """Mesh size of each level relative to the case's, ``n_case / n``."""
        return self.case.numerics.beam_elements / np.asarray(self.beam_elements, dtype=float)

    def case_value(self, quantity: str) -> float:
        """The quantity at the case's own resolution (the level with ``h = 1``)."""
        return self.values[quantity][self.beam_elements.index(self.case.numerics.beam_elements)]

    def rows(self) -> list[dict]:
        """One row per quantity: the case's value, the limit with its band, the order, and the
        case's estimated error and its bound (relative)."""
        out = []
        for q, fit in self.fits.items():
            value = self.case_value(q)
            error, bound = fit.relative_error(value)
            out.append({"quantity": q, "case_value": value, "extrapolated": fit.value, "band": fit.band,
                        "order": fit.order, "asymptotic": fit.asymptotic, "case_error": error,
                        "case_error_bound": bound})
        return out


def convergence_of(case: Case, cases: list[SweepCase], results: dict[str, dict]) -> Convergence:
    """The extrapolation of the finished levels; raises ``RuntimeError`` naming the levels
    that did not finish ok."""
    failed = [c.id for c in cases if results.get(c.id, {}).get("status") != "ok"]
    if failed:
        raise RuntimeError(f"levels {', '.join(failed)} did not finish ok; run the command again to retry them")
    ns = tuple(c.case.numerics.beam_elements for c in cases)
    values = {}
    for q in QUANTITIES:
        key = METRICS[q][0]
        v = [results[c.id].get(key) for c in cases]
        if any(x is None for x in v):
            raise RuntimeError(f"{q}: a level completed no beat cycle; run more beats (run.beats)")
        values[q] = tuple(float(x) for x in v)
    h = case.numerics.beam_elements / np.asarray(ns, dtype=float)
    transient = tuple(n for n, c in zip(ns, cases) if not summary_value(results[c.id], "periodicity.periodic"))
    return Convergence(case, ns, tuple(c.case.numerics.fluid_elements for c in cases), values,
                       {q: extrapolate(h, values[q]) for q in QUANTITIES},
                       tuple(float(results[c.id].get("wall_time_s", np.nan)) for c in cases),
                       tuple(float(case_info(c.case)["estimated_memory_GiB"]) for c in cases), transient)
