"""Runs to periodicity: the cycle-to-cycle changes, the stop when a cycle repeats the one
before, and the report of every run on whether its last cycle was periodic."""

import json

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from magcilia.cli import app
from magcilia.config import Case
from magcilia.recording import cycle_metrics, periodic_cycles, periodicity
from magcilia.simulation import run_case

#: the coarse in-phase case of the paper's method (a beat in about two seconds), whose
#: first cycle is a start-up transient: its net flow per cycle runs 0.477, 0.2135, 0.2146,
#: 0.2135, 0.2135
COARSE = dict(numerics=dict(beam_elements=10, fluid_elements=(10, 10), dt=5e-6, magnetics="local",
                            coupling="points", adaptive=False))


def coarse(**run) -> Case:
    return Case(name="periodic", **COARSE, run=dict(output_every=200, checkpoint_every=1000, figures=False, **run))


def test_cycle_changes_of_a_decaying_transient():
    """A flux ``q = -c_k sin(2 pi t / T)`` with an amplitude ``c_k = 1 + 2^-k`` in cycle ``k``:
    ``Q_p = Q_n = c_k T / pi``, so the flows change by ``|c_k - c_(k-1)| / c_k`` and the net
    flow (zero) not at all; node shapes that move by ``3^-k L`` from one boundary to the next."""
    T, L, cycles = 0.01, 1e-4, 5
    t = np.linspace(0.0, cycles * T, cycles * 4000 + 1)
    c = 1.0 + 2.0 ** -np.arange(cycles)
    q = -c[np.minimum((t / T).astype(int), cycles - 1)] * np.sin(2 * np.pi * t / T)
    metrics = cycle_metrics(t, q, T, L)
    assert np.allclose(metrics["Q_p"], c * T / np.pi, rtol=1e-6)
    shapes = np.zeros((cycles + 1, 1, 3, 2))
    shapes[1:, 0, 2, 0] = L * np.cumsum(3.0 ** -np.arange(cycles))
    changes = periodicity(metrics, shapes, L)
    assert np.isnan(changes["flow_change"][0])
    assert np.allclose(changes["flow_change"][1:], np.abs(np.diff(c)) / c[1:], rtol=1e-5)
    assert np.allclose(changes["shape_change"], 3.0 ** -np.arange(cycles), rtol=1e-12)
    # periodic to 0.12 where both the flow (1 / (2^k + 1)) and the shape (3^-k) changes fall below it
    assert list(periodic_cycles(changes, 0.12)) == [False, False, False, True, True]


def test_a_periodic_run_stops_at_the_first_cycle_that_repeats_and_equals_the_fixed_run(tmp_path):
    """``beats = "periodic"`` runs the coarse case until a cycle repeats the one before to 1 %
    (the third, of at most eight), and its results are those of a run of that many beats:
    the stop decides only where the run ends."""
    summary = run_case(coarse(beats="periodic", max_beats=8, periodic_tolerance=1e-2), tmp_path / "p", progress=False)
    report = summary["periodicity"]
    assert report["periodic"] and report["cycles"] == summary["cycles_completed"] == 3
    assert report["first_periodic_cycle"] == 3 and report["flow_change"] < 1e-2 and report["shape_change"] < 1e-2
    fixed = run_case(coarse(beats=3.0, periodic_tolerance=1e-2), tmp_path / "f", progress=False)
    assert fixed["periodicity"]["periodic"] and fixed["steps"] == summary["steps"]
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("p", "f"))
    assert np.array_equal(a.flux.values, b.flux.values) and np.array_equal(a.net_flow.values, b.net_flow.values)


def test_a_run_that_is_not_periodic_within_its_beats_says_so(tmp_path):
    """Two beats of the coarse case from rest: the second cycle pumps less than half the
    first. A periodic run with at most two beats stops there, and both the summary and the
    console say that the last cycle was not periodic."""
    case = tmp_path / "case.toml"
    case.write_text('name = "transient"\n[numerics]\nbeam_elements = 10\nfluid_elements = [10, 10]\ndt = 5e-6\n'
                    'magnetics = "local"\ncoupling = "points"\nadaptive = false\n'
                    '[run]\nbeats = "periodic"\nmax_beats = 2\nperiodic_tolerance = 1e-2\nfigures = false\n')
    res = CliRunner().invoke(app, ["run", str(case), "--out", str(tmp_path / "out"), "--no-progress"])
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "out" / "summary.json").read_text())["periodicity"]
    assert not report["periodic"] and report["cycles"] == 2 and report["first_periodic_cycle"] is None
    assert report["flow_change"] > 0.1
    assert "NOT PERIODIC" in res.output and "run.periodic_tolerance = 0.01" in res.output


def test_periodic_keys_are_checked():
    with pytest.raises(ValueError, match="run.beats"):
        Case(run=dict(beats="periodical"))
    with pytest.raises(ValueError, match="run.beats"):
        Case(run=dict(beats=-1.0))
    with pytest.raises(ValueError, match="max_beats"):
        Case(run=dict(beats="periodic", max_beats=1))
    with pytest.raises(ValueError, match="periodic_tolerance"):
        Case(run=dict(periodic_tolerance=0.0))
    assert Case(run=dict(beats="periodic", max_beats=5)).run.most_beats == 5.0
