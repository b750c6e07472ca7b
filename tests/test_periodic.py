"""Runs to periodicity: the cycle-to-cycle changes, the stop when a cycle repeats the one
before, and the report of every run on whether its last cycle was periodic."""

import json

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from magcilia.cli import app
from magcilia.config import Case
from magcilia.recording import cycle_metrics, periodicity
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
    periodic = (changes["flow_change"] < 0.12) & (changes["shape_change"] < 0.12)
    assert list(periodic) == [False, False, False, True, True]


def test_a_periodic_run_stops_at_the_first_beat_that_repeats_and_equals_the_fixed_run(tmp_path):
    """``beats = "periodic"`` runs the coarse case until the beat that ends at a phase sample
    repeats the one before it to 1 % (of at most eight beats). Its results are those of a
    fixed run of as many beats: the stop decides only where the run ends; and a fixed run
    one phase sample shorter is not yet periodic, so the stop is the first."""
    from magcilia.recording import PHASES

    summary = run_case(coarse(beats="periodic", max_beats=8, periodic_tolerance=1e-2), tmp_path / "p", progress=False)
    report = summary["periodicity"]
    assert report["periodic"] and report["flow_change"] < 1e-2 and report["shape_change"] < 1e-2
    end = report["ends_at_beat"]
    assert summary["metrics_of_beats"] == pytest.approx([end - 1, end]) and 2 <= end < 4
    assert summary["beats_run"] == pytest.approx(end, abs=1e-3)  # the step that took the sample
    fixed = run_case(coarse(beats=summary["beats_run"], periodic_tolerance=1e-2), tmp_path / "f", progress=False)
    assert fixed["periodicity"]["periodic"] and fixed["steps"] == summary["steps"]
    assert fixed["net_flow_normalised"] == summary["net_flow_normalised"]
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("p", "f"))
    assert np.array_equal(a.flux.values, b.flux.values) and np.array_equal(a.net_flow.values, b.net_flow.values)
    shorter = run_case(coarse(beats=end - 1.0 / PHASES, periodic_tolerance=1e-2), tmp_path / "s", progress=False)
    assert not shorter["periodicity"]["periodic"]
    assert shorter["periodicity"]["ends_at_beat"] == pytest.approx(end - 1.0 / PHASES)


def test_the_last_beat_of_a_steady_periodic_flux_between_any_two_phases():
    """A flux ``q = a + b sin(2 pi t / T)`` from t = 0, sampled at uneven steps: every beat,
    whatever its start, moves ``Q_p - Q_n = -a T`` and the same ``Q_p``, ``Q_n``, so the
    last beat ending between two steps repeats the one before to round-off, and its
    flows are those of the analytic integrals (``Q_n = int max(q, 0) dt``)."""
    from magcilia.recording import last_beat

    T, a, b = 0.01, 0.3, 1.0
    t = np.sort(np.concatenate([[0.0], np.random.default_rng(3).uniform(0, 3 * T, 30000)]))
    q = a + b * np.sin(2 * np.pi * t / T)
    beat = last_beat(t, q, 2.37 * T, None, T, 1e-4)
    alpha = np.arcsin(a / b)  # q < 0 for 2 pi t / T in (pi + alpha, 2 pi - alpha)
    qp = T / (2 * np.pi) * (2 * b * np.cos(alpha) - a * (np.pi - 2 * alpha))
    assert beat["Q_p"] == pytest.approx(qp, rel=1e-6)
    assert beat["Q_n"] - beat["Q_p"] == pytest.approx(a * T, rel=1e-6)
    assert beat["flow_change"] < 1e-6 and beat["shape_change"] is None


def test_a_run_that_is_not_periodic_within_its_beats_says_so(tmp_path):
    """Two beats of the coarse case from rest: the second cycle pumps less than half the
    first. A periodic run with at most two beats stops there, and both the summary and the
    console say that the last cycle was not periodic."""
    res, summary = run_coarse_cli(tmp_path, "transient", '[run]\nbeats = "periodic"\nmax_beats = 2\n'
                                  'periodic_tolerance = 1e-2\nfigures = false')
    report = summary["periodicity"]
    assert not report["periodic"] and summary["cycles_completed"] == 2 and report["ends_at_beat"] == 2.0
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
    """A motion linear in time within each step, ``q(t) = q_a + t q_b`` (its rate ``q_b``),
    sampled through uneven steps up to 2.3 beats: the samples are ``q`` at ``k t_beat /
    PHASES`` exactly with the rate ``q_b``; the latest beat holds at each phase its latest
    sample (the third beat's up to 0.3 of it, the second's after), and the configurations
    a beat apart are those at the latest sample and a beat before."""
    from magcilia.recording import PHASES, Recorder

    T = 0.01
    qa, qb = np.random.default_rng(1).normal(size=(2, 1, 4, 3))
    times = np.sort(np.concatenate([[0.0, T, 2 * T, 2.3 * T], np.random.default_rng(2).uniform(0, 2.3 * T, 357)]))
    r = Recorder(10)
    r.record_phases(0.0, qa, qb, 0.0, qa, qb, T)
    for t0, t1 in zip(times, times[1:]):
        r.record_phases(t0, qa + t0 * qb, qb, t1, qa + t1 * qb, qb, T)
    k = int(np.floor(2.3 * PHASES))
    assert r.latest_sample == k
    phases = np.arange(PHASES)
    latest = np.where(phases <= k - 2 * PHASES, 2 * T, T) + T * phases / PHASES
    states, rates = r.latest_beat()
    assert states.shape == (PHASES, 1, 4, 3)
    assert np.allclose(states, qa + latest[:, None, None, None] * qb, rtol=0, atol=1e-12)
    assert np.allclose(rates, qb, rtol=0, atol=1e-12)
    now, before = r.beat_apart()
    assert np.allclose(now, qa + k * T / PHASES * qb, atol=1e-12)
    assert np.allclose(before, qa + (k - PHASES) * T / PHASES * qb, atol=1e-12)


def test_a_warm_start_from_the_in_phase_beat_shortens_the_transient(tmp_path):
    """Two cilia a quarter-beat apart (``4/1``) started from the in-phase case's last cycle:
    each cilium in the in-phase shape at its own phase (the second at mid-cycle), and the
    second cycle's net flow within 1 % of the periodic value, where from rest it is a
    fifth off (the coarse case's net flow per cycle from rest: 0.559, 0.586, 0.4894;
    started warm: 0.523, 0.4901). A case of other cilia is refused, naming the key."""
    from magcilia.recording import PHASES

    source = run_case(coarse(beats=2.0), tmp_path / "source", progress=False)
    assert source["cycles_completed"] == 2
    thicker = Case(name="thicker", **COARSE, geometry=dict(h0=3e-6),
                   run=dict(beats=1.0, figures=False, start_from=str(tmp_path / "source")))
    with pytest.raises(ValueError, match=r"run.start_from.*geometry.h0 = 2e-06, this case's 3e-06"):
        run_case(thicker, tmp_path / "thicker", progress=False)
    assert not (tmp_path / "thicker" / "results.nc").exists()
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


def test_a_start_from_its_own_periodic_beat_with_its_rates_repeats_it_at_once(tmp_path):
    """The coarse ``4/1`` case run to periodicity (its fourth beat repeats the third to
    1e-4), then started again from its own beat: with the source's rates its first beat
    repeats the source's last to 2.4e-4 (bound 5e-4), within the periodic tolerance; from
    rest in the same shapes the impulse moves it by 3.3e-3 (more than 2e-3)."""
    import shutil

    from magcilia.recording import flow_changes

    cell = dict(field=dict(phase="4/1"))
    def case(**run):
        return Case(name="self", **COARSE, **cell, run=dict(figures=False, checkpoint_every=100000, **run))

    run_case(case(beats=4.0), tmp_path / "source", progress=False)
    source = xr.load_dataset(tmp_path / "source" / "results.nc")
    assert source.flow_change.values[-1] < 2e-4
    (tmp_path / "no-rates").mkdir()
    source.drop_vars("cycle_rates").to_netcdf(tmp_path / "no-rates" / "results.nc")
    changes = {}
    for name, start in (("rates", "source"), ("rest", "no-rates")):
        run_case(case(beats=1.0, start_from=str(tmp_path / start)), tmp_path / name, progress=False)
        first = xr.load_dataset(tmp_path / name / "results.nc")
        qp = np.array([source.Q_p.values[-1], first.Q_p.values[0]])
        qn = np.array([source.Q_n.values[-1], first.Q_n.values[0]])
        changes[name] = flow_changes(qp, qn, np.zeros(2, dtype=bool))[1]
    shutil.rmtree(tmp_path / "no-rates")
    assert changes["rates"] < 5e-4 and changes["rest"] > 2e-3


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
