"""What a case's run reports, as the layers above read it: the keys of its summary
(:data:`METRICS`, :func:`summary_value`) and one case of a set of runs, a sweep's or a
case's resolution levels (:class:`SweepCase`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .config import Case


@dataclass(frozen=True)
class SweepCase:
    """One case of a set of runs: its id (its directory's name), its position on the axes of a
    sweep (a level's index, for resolution levels), the values there, the validated case."""

    id: str
    index: tuple[int, ...]
    values: tuple[Any, ...]
    case: Case


#: The results of a case in a study's table: name -> (key in its summary, description, units).
METRICS = {
    "net_flow": ("net_flow_normalised", "(Q_p - Q_n) / (pi L^2 / 2), last beat", "1"),
    "effectiveness": ("effectiveness", "(Q_p - Q_n) / (Q_p + Q_n), last beat", "1"),
    "Q_p": ("Q_p_m2", "flow along the effective stroke in the last beat", "m2"),
    "Q_n": ("Q_n_m2", "flow against the effective stroke in the last beat", "m2"),
    "beats": ("beats_run", "beats run (simulated time / t_beat)", "1"),
    "cycles": ("cycles_completed", "complete beat cycles run", "1"),
    "steps": ("steps", "time steps taken (accepted)", "1"),
    "rejected": ("rejected_steps", "time steps rejected and redone by the adaptive step", "1"),
    "periodic": ("periodicity.periodic", "1 where the last beat repeats the one before within "
                 "run.periodic_tolerance, else 0", "1"),
    "flow_change": ("periodicity.flow_change", "largest relative change of Q_p, Q_n, Q_p - Q_n from the beat "
                    "before, last beat", "1"),
    "shape_change": ("periodicity.shape_change", "largest node distance between the shapes at the last beat's end "
                     "and start / L", "1"),
    "wall_time": ("wall_time_s", "wall time of the case", "s"),
    "Mn": ("dimensionless.Mn", "magneto-elastic number of the induced couple, 12 B0^2 L^2 / (mu0 E h0^2)", "1"),
    "Mr": ("dimensionless.Mr", "magneto-elastic number of the remanent couple, 12 M_r B0 L^2 / (E h0^2)", "1"),
}


def summary_value(summary: dict, key: str):
    """The value of ``key`` in a case's summary, ``a.b`` for ``summary[a][b]``; None where absent."""
    for part in key.split("."):
        if not isinstance(summary, dict):
            return None
        summary = summary.get(part)
    return summary
