"""A run's start from the periodic beat of another run (``run.start_from``).

From rest, a case takes three or four beats before its beat repeats (the cilium first
has to lift off the wall and find its beat). A related case that has run already knows
the beat: its results hold the configurations and their rates at
:data:`~magcilia.recording.PHASES` evenly spaced phases of its last beat
(``cycle_states``, ``cycle_rates``). The field turns every
cilium ``i`` of a cell by ``a_i(t) = w t - phi_i`` (:class:`~magcilia.magnetics.RotatingField`),
so, the cilia's interaction aside, cilium ``i`` beats as the source's first cilium does a
time ``(phi_i - phi_src) / w`` later (a hard-magnetic cilium whose magnetization is turned
by ``alpha_i`` from cilium 0's, as if its lag were ``phi_i + alpha_i``): it starts in the
source's shape at the fraction ``frac(-(phi_i - phi_src) / (w t_beat))`` of its cycle
(``w t_beat`` is a half-turn where the couple is even in ``B``, a turn otherwise), moved
to its own base and interpolated between the two nearest kept times (:func:`_between_shapes`),
with the source's rates there (``cycle_rates``, linearly interpolated, scaled by the ratio
of the beat periods). A start at rest in the right shapes is an impulse: the cilia's
inertia is small (``In``) and the fluid sets their velocities within a few steps, but those
steps move the flows of the first beat by a few 1e-3, more than a run's periodicity
tolerance. With the rates, a case started from its own periodic beat repeats it to a few
1e-4 from its first beat on.

Only the geometry of the beams must agree with the source's (their nodes and bases'
height); the field, the fluid and the numerics may differ: the source gives a start, not
a result, and the run's periodicity report says when its own beat repeats.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .beam import BeamState, CiliaBeams

if TYPE_CHECKING:
    from .config import Case

#: The keys whose values two cases must share for one to start from the other's beat: the
#: cilia themselves, their beam elements (the nodes) and the height of their bases.
CILIA_KEYS = ("geometry.length", "geometry.h0", "geometry.h1", "numerics.beam_elements", "numerics.contact_gap")


def cilia_difference(source: Case, case: Case) -> str | None:
    """The first key of :data:`CILIA_KEYS` on which ``source`` and ``case`` differ (numbers
    to 1e-12 relative), as ``"<key> = <source's>, this case's <case's>"``; ``None`` where
    one may start from the other's beat."""
    for key in CILIA_KEYS:
        section, name = key.split(".")
        theirs, ours = getattr(getattr(source, section), name), getattr(getattr(case, section), name)
        if not np.isclose(theirs, ours, rtol=1e-12, atol=0.0):
            return f"{key} = {theirs}, this case's {ours}"
    return None


def source_cycle(directory: str | Path) -> tuple[NDArray, NDArray | None, Case]:
    """The last beat of the finished run in ``directory``: configurations and
    their rates (phases, n_cilia, n_nodes, 3 each; the rates None where the results hold
    none) and its :class:`~magcilia.config.Case`; ``ValueError`` naming ``run.start_from``
    where there is none."""
    import xarray as xr

    path = Path(directory) / "results.nc"
    if not path.is_file():
        raise ValueError(f"run.start_from = {str(directory)!r}: no results.nc there (the directory of a finished "
                         "run is needed)")
    try:
        with xr.open_dataset(path) as ds:
            if "cycle_states" not in ds:
                raise ValueError(f"run.start_from = {str(directory)!r}: its results hold no complete beat cycle "
                                 "(cycle_states); run that case for at least one beat")
            states = ds["cycle_states"].values
            rates = ds["cycle_rates"].values if "cycle_rates" in ds else None
            config = json.loads(ds.attrs["config_json"])
    except (OSError, KeyError) as err:
        raise ValueError(f"run.start_from = {str(directory)!r}: {path} cannot be read ({err})") from err
    from .config import Case

    return states, rates, Case.model_validate(config)


def start_state(case, beams: CiliaBeams) -> BeamState:
    """The state (t = 0) in which ``case``'s beams ``beams`` start from the beat of the run
    in ``case.run.start_from`` (module docstring); ``ValueError`` naming the key where that
    run's beams do not match."""
    states, rates, source_case = source_cycle(case.run.start_from)
    phase0 = source_case.unit_cell.phases[0]
    n_phases = states.shape[0]
    difference = cilia_difference(source_case, case)
    if difference is not None:
        raise ValueError(f"run.start_from = {case.run.start_from!r}: its {difference} (the cilia must be the same)")
    source = states[:, 0]  # (phases, n_nodes, 3): the source's first cilium
    source_rates = None if rates is None else rates[:, 0] * (source_case.beat_period / case.beat_period)
    q = beams.q_rest.copy()
    v = np.zeros((beams.n_cilia, beams.n_nodes, 3))
    cell = case.unit_cell
    turned = cell.magnet_angles if case.material.remanence > 0.0 else (0.0,) * cell.n_cilia
    beat_angle = 2.0 * np.pi * case.beat_period / case.field.period
    for i, (phase, offset) in enumerate(zip(cell.phases, turned)):
        fraction = (-(phase + offset - phase0) / beat_angle) % 1.0
        k = fraction * n_phases
        j = int(np.floor(k)) % n_phases
        w = k - np.floor(k)
        q[i] = _between_shapes(source[j], source[(j + 1) % n_phases], w, beams.bases[i])
        if source_rates is not None:
            v[i] = (1.0 - w) * source_rates[j] + w * source_rates[(j + 1) % n_phases]
    return BeamState(q, beams.free(v.reshape(beams.n_cilia, -1)), np.zeros((beams.n_cilia, beams.n_free)), 0.0)


def _between_shapes(a: NDArray, b: NDArray, w: float, base: NDArray) -> NDArray:
    """The configuration (n_nodes, 3) a fraction ``w`` of the way from ``a`` to ``b``, clamped
    at ``base`` (2,) [m]: the elements' chords interpolated in direction and in length, and
    the nodes' rotations linearly, the nodes placed along the chords from the base, and held
    at or above the base's height (the wall's gap); ``a`` and ``b`` themselves at ``w = 0``
    and 1. Interpolating the positions instead would shorten the chords of a cilium turning
    fast between the two (by 13 % for a hard-magnetic cilium's flip), a shape the fluid's
    arcs cannot carry."""
    if w in (0.0, 1.0):  # a kept shape itself, moved to the base
        out = (a if w == 0.0 else b).copy()
        out[:, 0] += base[0] - out[0, 0]
        return out
    chord_a, chord_b = np.diff(a[:, :2], axis=0), np.diff(b[:, :2], axis=0)
    angle_a = np.arctan2(chord_a[:, 1], chord_a[:, 0])
    angle_b = angle_a + np.angle(np.exp(1j * (np.arctan2(chord_b[:, 1], chord_b[:, 0]) - angle_a)))
    angle = (1.0 - w) * angle_a + w * angle_b
    length = (1.0 - w) * np.hypot(*chord_a.T) + w * np.hypot(*chord_b.T)
    out = (1.0 - w) * a + w * b
    out[0, :2] = base
    out[1:, :2] = base + np.cumsum(length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1), axis=0)
    out[:, 1] = np.maximum(out[:, 1], base[1])
    return out
