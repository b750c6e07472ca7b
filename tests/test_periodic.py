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
                            coupling="points", adaptive=False, scheme="newmark"))


def coarse(**run) -> Case:
    return Case(name="periodic", **COARSE, run=dict(output_every=200, checkpoint_every=1000, figures=False, **run))


def run_coarse_cli(tmp_path, name: str, extra: str) -> tuple:
    """``magcilia run`` of the coarse case with the TOML lines ``extra`` (sections and keys)
    into ``tmp_path/name``: the CLI's result and the run's summary."""
    numerics = "".join(f"{k} = {json.dumps(list(v) if isinstance(v, tuple) else v)}\n"
                       for k, v in COARSE["numerics"].items())
    case = tmp_path / f"{name}.toml"
    case.write_text(f'name = "{name}"\n{extra}\n[numerics]\n{numerics}')
    res = CliRunner().invoke(app, ["run", str(case), "--out", str(tmp_path / name), "--no-progress"])
    assert res.exit_code == 0, res.output
    return res, json.loads((tmp_path / name / "summary.json").read_text())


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
    res, summary = run_coarse_cli(tmp_path, "transient", '[run]\nbeats = "periodic"\nmax_beats = 2\n'
                                  'periodic_tolerance = 1e-2\nfigures = false')
    report = summary["periodicity"]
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


def test_phase_samples_are_the_motion_at_evenly_spaced_times_whatever_the_steps():
    """A motion linear in time within each step, ``q(t) = q_a + t q_b``, sampled through
    uneven steps: the samples are ``q`` at ``k t_beat / PHASES`` exactly, and a cycle's
    samples become the last cycle's when the next cycle starts."""
    from magcilia.recording import PHASES, Recorder

    T = 0.01
    qa, qb = np.random.default_rng(1).normal(size=(2, 1, 4, 3))
    times = np.sort(np.concatenate([[0.0, T, 2 * T], np.random.default_rng(2).uniform(0, 2 * T, 357)]))
    r = Recorder(10)
    r.record_phases(0.0, qa, 0.0, qa, T)
    for t0, t1 in zip(times, times[1:]):
        r.record_phases(t0, qa + t0 * qb, t1, qa + t1 * qb, T)
    expected = qa + (T + T * np.arange(PHASES) / PHASES)[:, None, None, None] * qb  # the second cycle
    assert r.last_cycle_states.shape == (PHASES, 1, 4, 3)
    assert np.allclose(r.last_cycle_states, expected, rtol=0, atol=1e-12)
    assert list(r.phase_states) == [0] and np.allclose(r.phase_states[0], qa + 2 * T * qb, atol=1e-12)


def test_a_warm_start_from_the_in_phase_beat_shortens_the_transient(tmp_path):
    """Two cilia a quarter-beat apart (``4/1``) started from the in-phase case's last cycle:
    each cilium in the in-phase shape at its own phase (the second at mid-cycle), and the
    second cycle's net flow within 1 % of the periodic value, where from rest it is a
    fifth off (the coarse case's net flow per cycle from rest: 0.559, 0.586, 0.4894;
    started warm: 0.523, 0.4901)."""
    from magcilia.recording import PHASES

    source = run_case(coarse(beats=2.0), tmp_path / "source", progress=False)
    assert source["cycles_completed"] == 2
    cell = dict(field=dict(phase="4/1"))
    rest = run_case(coarse(beats=3.0).model_copy(update={"field": Case(**cell).field}), tmp_path / "rest",
                    progress=False)
    warm_case = Case(name="warm", **COARSE, **cell, run=dict(beats=2.0, figures=False,
                                                             start_from=str(tmp_path / "source")))
    warm = run_case(warm_case, tmp_path / "warm", progress=False)
    states = xr.open_dataset(tmp_path / "source" / "results.nc").cycle_states.values[:, 0]
    start = xr.open_dataset(tmp_path / "warm" / "results.nc").nodes.values[0]  # (cilium, node, xy)
    bases = start[:, 0, 0]
    for i, sample in enumerate((0, PHASES // 2)):
        expected = states[sample, :, :2].copy()
        expected[:, 0] += bases[i] - expected[0, 0]
        assert np.allclose(start[i], expected, rtol=0, atol=1e-12)
    periodic = rest["net_flow_normalised"]  # the third cycle from rest
    second_rest = float(xr.open_dataset(tmp_path / "rest" / "results.nc").net_flow[1])
    assert abs(second_rest / periodic - 1) > 0.1
    assert abs(warm["net_flow_normalised"] / periodic - 1) < 0.01


def test_a_start_from_a_run_that_is_not_there_is_refused_before_any_work(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(f'[run]\nstart_from = "{tmp_path / "nothing"}"\n')
    res = CliRunner().invoke(app, ["run", str(case), "--out", str(tmp_path / "out"), "--no-progress"])
    assert res.exit_code == 2 and "run.start_from" in res.output and "results.nc" in res.output
    assert not (tmp_path / "out" / "results.nc").exists()


def test_snapshots_do_not_steer_the_adaptive_step_and_lie_between_its_steps(tmp_path):
    """The default coupling and adaptive step with snapshots asked for at times no step
    lands on: the same steps and fluxes, to the last bit, as without them; each snapshot's
    beams lie on the line between the two accepted states around its time."""
    from magcilia.post.flow import FieldSeries

    numerics = dict(beam_elements=10, fluid_elements=(10, 10), magnetics="local")
    run = dict(beats=0.2, output_every=1, checkpoint_every=1000, figures=False)
    times = (0.00071, 0.00133)
    plain = run_case(Case(name="plain", numerics=numerics, run=run), tmp_path / "plain", progress=False)
    shot = run_case(Case(name="shot", numerics=numerics, run=dict(run, snapshots=times)), tmp_path / "shot",
                    progress=False)
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("plain", "shot"))
    assert plain["steps"] == shot["steps"] and np.array_equal(a.time.values, b.time.values)
    assert np.array_equal(a.flux.values, b.flux.values)
    series = FieldSeries.load(tmp_path / "shot")
    assert np.allclose(series.times, times, rtol=1e-6)
    t = b.shape_time.values
    for when, beams in zip(times, series.beams):
        k = int(np.searchsorted(t, when))  # t[k - 1] < when <= t[k]
        w = (when - t[k - 1]) / (t[k] - t[k - 1])
        assert 0 < w < 1
        expected = (1 - w) * b.nodes.values[k - 1] + w * b.nodes.values[k]
        assert np.allclose(beams, expected, rtol=0, atol=1e-12)


def test_a_case_that_pumps_nothing_has_no_net_flow_or_effectiveness(tmp_path):
    """No field: the flows of a beat are round-off (about 1e-13 of pi L^2 / 2), so the net
    flow and the effectiveness are null with a warning on the console and in the summary,
    not an effectiveness of -1; a field of 0.1 mT pumps little but really (1e-7), and keeps
    both. Two still cycles are periodic."""
    res, summary = run_coarse_cli(tmp_path, "still", "[field]\namplitude = 0.0\n[run]\nbeats = 2.0\nfigures = false")
    assert summary["net_flow_normalised"] is None and summary["effectiveness"] is None
    assert "round-off" in summary["warning"] and "warning:" in res.output
    assert summary["periodicity"]["periodic"]
    weak = run_case(coarse(beats=1.0).model_copy(update={"field": Case(field=dict(amplitude=1e-4)).field}),
                    tmp_path / "weak", progress=False)
    assert weak["effectiveness"] is not None and "warning" not in weak


def test_a_warm_start_between_two_kept_shapes_keeps_the_elements_length():
    """A straight cilium turning by 90 degrees between two kept phases: halfway, the warm
    start's shape is the straight cilium at 45 degrees, every chord its length, where the
    mean of the positions would shorten them by 29 %."""
    from magcilia.warm_start import _between_shapes

    s = np.linspace(0.0, 1e-4, 11)
    a = np.stack([s, np.full_like(s, 1e-6), np.zeros_like(s)], axis=1)
    b = np.stack([np.zeros_like(s), 1e-6 + s, np.full_like(s, 0.5 * np.pi)], axis=1)
    mid = _between_shapes(a, b, 0.5, np.array([0.0, 1e-6]))
    chords = np.hypot(*np.diff(mid[:, :2], axis=0).T)
    assert np.allclose(chords, 1e-5, rtol=1e-12)
    assert np.allclose(mid[-1, :2], [1e-4 / np.sqrt(2), 1e-6 + 1e-4 / np.sqrt(2)], rtol=1e-12)
    assert np.min(np.hypot(*np.diff(0.5 * (a + b)[:, :2], axis=0).T)) < 0.75e-5
