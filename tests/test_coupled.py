"""The coupled run end to end on coarse cases: identities, resume, refusals, divergence."""

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from pydantic import ValidationError
from typer.testing import CliRunner

from magcilia.analytical import point_force_flux
from magcilia.beam import BeamState
from magcilia.cell import unit_cell_from_ratio, wave_velocity
from magcilia.cli import app
from magcilia.config import Case, load_case
from magcilia.fluid.mobility import KINK_ISOLATION
from magcilia.model import CiliaModel
from magcilia.simulation import RunStopped, run_case
from magcilia.timestepping import ErrorEstimate
from magcilia.validation.orders import fixed_steps_from_rest

ROOT = Path(__file__).resolve().parents[1]
#: the paper's method (point collocation, a fixed step), whose features most tests here are
#: about; the boundary-integral coupling of the default has its own in test_arcs.py
COARSE = dict(numerics=dict(beam_elements=10, fluid_elements=(10, 10), dt=5e-6, magnetics="local",
                            coupling="points", adaptive=False, scheme="newmark"))


def coarse_case(beats=0.02, **run):
    return Case(name="test", **COARSE, run=dict(beats=beats, output_every=10, checkpoint_every=15, **run))


def test_unit_cell_rule_and_wave_velocity():
    from fractions import Fraction

    cell = unit_cell_from_ratio(Fraction(10, 3), 1.0)  # dphi = 3 pi / 5, W = 5 a
    assert cell.n_cilia == 5 and cell.phase_difference == pytest.approx(3 * np.pi / 5)
    assert unit_cell_from_ratio(Fraction(7, 2), 1.0).n_cilia == 7  # odd p: W = p a
    w = 2 * np.pi / 0.02
    assert wave_velocity(np.pi / 6, w) == (pytest.approx(6 * w / np.pi), "AM")
    assert wave_velocity(5 * np.pi / 6, w) == (pytest.approx(-6 * w / np.pi), "SM")
    assert wave_velocity(np.pi / 2, w)[1] == "standing"


def test_flux_of_every_step_satisfies_the_identity_and_the_field():
    model = CiliaModel(coarse_case())
    state = model.initial_state()
    g = model.case.geometry
    for _ in range(60):
        state, out = model.step(state)
    exact = point_force_flux(out.points, out.forces, model.cell.width, g.height, model.case.fluid.viscosity)
    field, identity = model.flux_checks(out)
    assert out.flux == pytest.approx(exact, rel=1e-9)
    assert field == pytest.approx(exact, rel=1e-9) and identity == pytest.approx(exact, rel=1e-12)
    assert np.min(state.q[:, :, 1]) >= model.gap - 1e-15  # contact held
    assert abs(out.flux) > 0  # the cilium pumps


def test_resume_gives_the_uninterrupted_result(tmp_path):
    case = coarse_case(beats=0.02)
    full = run_case(case, tmp_path / "full", progress=False)
    run_case(case, tmp_path / "cut", progress=False, max_steps=23)  # stops early, checkpoint at 23
    resumed = run_case(case, tmp_path / "cut", resume=True, progress=False)
    a = xr.open_dataset(tmp_path / "full" / "results.nc")
    b = xr.open_dataset(tmp_path / "cut" / "results.nc")
    assert resumed["steps"] == full["steps"] == case.n_steps
    # the checkpoint holds all a step reads (the contact set included): the same bits
    assert np.array_equal(a.flux.values, b.flux.values) and np.array_equal(a.nodes.values, b.nodes.values)


def test_cli_resume_reads_the_case_from_the_checkpoint(tmp_path):
    case = coarse_case(beats=0.02)
    full = run_case(case, tmp_path / "full", progress=False)
    run_case(case, tmp_path / "cut", progress=False, max_steps=17)  # as if killed after step 17
    res = CliRunner().invoke(app, ["run", "--resume", str(tmp_path / "cut"), "--no-progress"])
    assert res.exit_code == 0, res.output
    resumed = json.loads((tmp_path / "cut" / "summary.json").read_text())
    assert resumed["steps"] == full["steps"] == case.n_steps
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("full", "cut"))
    assert np.allclose(a.flux.values, b.flux.values, rtol=1e-9, atol=1e-9 * np.abs(a.flux.values).max())
    res = CliRunner().invoke(app, ["run", "--resume", str(tmp_path / "nothing"), "--no-progress"])
    assert res.exit_code == 2 and "no checkpoint" in res.output


def test_a_diverging_run_stops_cleanly_and_keeps_its_data(tmp_path):
    # a field of 0.3 T bends the cilium faster than steps of a hundredth of a beat follow
    case = Case(name="diverge", numerics=dict(COARSE["numerics"], dt=1e-4), field=dict(amplitude=0.3),
                run=dict(beats=2.0, output_every=1))
    with pytest.raises(RunStopped, match="left the region|NaN|contact|not positive definite"):
        run_case(case, tmp_path, progress=False)
    ds = xr.open_dataset(tmp_path / "results.nc")
    assert ds.time.size >= 2
    assert json.loads((tmp_path / "summary.json").read_text())["status"].startswith("stopped")


@pytest.mark.parametrize(
    "data, match",
    [
        ({"geometry": {"lenght": 1e-4}}, "lenght"),
        ({"geometry": {"h0": -1e-6}}, "geometry.h0"),
        ({"field": {"phase": "2/1"}}, "p/q must be > 2"),
        ({"geometry": {"height": 100e-6}}, "height"),
        ({"geometry": {"spacing": 90e-6}}, "overlap"),
        ({"numerics": {"fluid_elements": [8, 8], "coupling": "points"}}, "too coarse"),
        ({"numerics": {"dt": 0}}, "numerics.dt"),
    ],
)
def test_bad_configs_are_refused_naming_the_key(data, match):
    with pytest.raises(ValidationError, match=match):
        Case(**data)


def test_cli_refuses_a_bad_toml_before_any_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[field]\nphase = '3/2'\n")
    res = CliRunner().invoke(app, ["run", str(bad), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "field.phase" in res.output
    assert not (tmp_path / "o").exists()


def test_cli_info_prints_groups_and_cell():
    res = CliRunner().invoke(app, ["info", str(ROOT / "examples" / "cases" / "reference_in_phase.toml")])
    assert res.exit_code == 0, res.output
    assert "Mn = 12.19" in res.output and "Fn = 0.15" in res.output and "in-phase" in res.output


@pytest.mark.slow
def test_full_beat_end_to_end(tmp_path):
    """One beat of the coarse in-phase case through the CLI: periodic pumping towards -x."""
    res = CliRunner().invoke(app, ["run", str(ROOT / "examples" / "cases" / "coarse_in_phase.toml"),
                                   "--out", str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["cycles_completed"] == 1 and summary["metrics_of_beats"] == [0.0, 1.0]
    ds = xr.open_dataset(tmp_path / "results.nc")
    assert summary["net_flow_normalised"] == pytest.approx(float(ds.net_flow[0]), rel=1e-15)
    checks = ds.flux_check.values
    assert np.allclose(checks[:, 1], checks[:, 0], rtol=1e-8, atol=1e-8 * np.abs(checks).max())
    assert np.allclose(checks[:, 2], checks[:, 0], rtol=1e-8, atol=1e-8 * np.abs(checks).max())
    # accumulated flow at the end equals Q_n - Q_p of the one cycle (+x convention)
    assert ds.accumulated_flow.values[-1] == pytest.approx(float(ds.Q_n[0] - ds.Q_p[0]), rel=1e-9)
    assert float(ds.Q_p[0]) > 0 and float(ds.Q_n[0]) > 0
    assert np.max(ds.tip_y.values) > 0.2 * 100e-6  # the cilium beats up from the wall


def test_example_case_files_are_valid():
    paths = list((ROOT / "examples" / "cases").glob("*.toml"))
    paths += list((ROOT / "examples" / "validation").glob("convergence_*.toml"))
    assert len(paths) >= 8
    for path in paths:
        assert load_case(path).name


def _fixed_and_adaptive(tmp_path, numerics, beats, tolerance, **setup):
    """The BDF2 step fixed at 1 us and adaptive at ``tolerance``: (steps, results) of each."""
    numerics = {k: v for k, v in numerics.items() if k != "scheme"}

    def run(name, **nm):
        case = Case(name=name, numerics=dict(numerics, scheme="bdf2", **nm), **setup,
                    run=dict(beats=beats, output_every=10**6, checkpoint_every=10**6, figures=False))
        summary = run_case(case, tmp_path / name, progress=False)
        return summary["steps"], xr.open_dataset(tmp_path / name / "results.nc")

    return run("fixed", dt=1e-6, adaptive=False), run("adaptive", dt=1e-6, adaptive=True, tolerance=tolerance)


def test_adaptive_step_follows_the_fixed_step_with_fewer_steps(tmp_path):
    """Coarse case from rest, 0.3 beats: tolerance 1e-3 against dt = 1 us, with fewer than
    a third of the steps, the nodes within 0.5 % of L at the end and the flux curve within
    6 % of its maximum (a fixed step of 4 us does about as well on this start from rest:
    the adaptive step pays off over the beats that follow, see the slow tests below)."""
    (n_fixed, fixed), (n_adapt, adapt) = _fixed_and_adaptive(tmp_path, COARSE["numerics"], 0.3, 1e-3)
    assert n_adapt < 0.35 * n_fixed
    assert fixed.shape_time.values[-1] == pytest.approx(adapt.shape_time.values[-1])  # both end at 0.3 beats
    assert np.max(np.abs(adapt.nodes.values[-1] - fixed.nodes.values[-1])) < 0.005 * 100e-6
    q_on_fixed_times = np.interp(fixed.time.values, adapt.time.values, adapt.flux.values)
    assert np.max(np.abs(q_on_fixed_times - fixed.flux.values)) < 0.06 * np.max(np.abs(fixed.flux.values))


@pytest.mark.slow
def test_adaptive_step_gives_the_net_flow_of_the_fixed_step_in_a_sixth_of_the_steps(tmp_path):
    """20 elements, 15 x 15, the point collocation, two beats: the adaptive BDF2 step at the
    default tolerance 1e-3 gives the second cycle's net flow and effectiveness within
    0.1 % of the same scheme at a fixed 1 us (measured: 0.01 %, in an eighth of the
    steps), in fewer than a sixth of the steps."""
    numerics = dict(beam_elements=20, fluid_elements=(15, 15), coupling="points")
    (n_fixed, fixed), (n_adapt, adapt) = _fixed_and_adaptive(tmp_path, numerics, 2.0, 1e-3)
    assert n_adapt < n_fixed / 6
    assert float(adapt.net_flow[1]) == pytest.approx(float(fixed.net_flow[1]), rel=1e-3)
    assert float(adapt.effectiveness[1]) == pytest.approx(float(fixed.effectiveness[1]), rel=1e-3)


@pytest.mark.slow
def test_adaptive_first_beat_from_rest_follows_the_fixed_step_through_the_wall_contact(tmp_path):
    """Four cilia (n = 8) start from rest on the wall and land on it and leave it over the
    first beat, a contact switch every few steps, where the estimate leaves the switching
    cilium out (20 elements, 15 x 15, the point collocation): at the default tolerance 1e-3
    the first beat's net flow and effectiveness within 0.1 % of BDF2 fixed at 1 us
    (measured: 0.02 %), in fewer than a third of the steps (a quarter)."""
    numerics = dict(beam_elements=20, fluid_elements=(15, 15), magnetics="local", coupling="points")
    (n_fixed, fixed), (n_adapt, adapt) = _fixed_and_adaptive(tmp_path, numerics, 1.0, 1e-3, field=dict(phase="8/1"))
    assert n_adapt < n_fixed / 3
    assert float(adapt.net_flow[0]) == pytest.approx(float(fixed.net_flow[0]), rel=1e-3)
    assert float(adapt.effectiveness[0]) == pytest.approx(float(fixed.effectiveness[0]), rel=1e-3)


def test_adaptive_run_resumed_gives_the_uninterrupted_result(tmp_path):
    """The checkpoint carries the next step size and the states of the error estimate."""
    numerics = dict(COARSE["numerics"], dt=1e-6, adaptive=True, tolerance=1e-3, scheme="bdf2")
    case = Case(name="adaptive", numerics=numerics, run=dict(beats=0.15, output_every=10, checkpoint_every=7,
                                                             figures=False))
    full = run_case(case, tmp_path / "full", progress=False)
    run_case(case, tmp_path / "cut", progress=False, max_steps=25)
    resumed = run_case(case, tmp_path / "cut", resume=True, progress=False)
    a, b = (xr.open_dataset(tmp_path / d / "results.nc") for d in ("full", "cut"))
    assert resumed["steps"] == full["steps"] > 25
    assert np.array_equal(a.time.values, b.time.values)
    assert np.array_equal(a.flux.values, b.flux.values) and np.array_equal(a.nodes.values, b.nodes.values)


def test_adaptive_error_estimate_is_the_third_derivative_of_the_node_paths():
    """Node paths prescribed analytically: y = h + B t^3 has d^3y/dt^3 = 6 B exactly, and
    x = A sin(w t) has -A w^3 cos(w t) to O(dt); the estimate is C(w) dt^2 |d^3x/dt^3| / U
    with the BDF2 error constant C(1) = 2/9 at equal steps, and zero for a node held on the
    wall."""
    model = CiliaModel(coarse_case())
    U = model.case.geometry.length / model.case.beat_period
    estimate = ErrorEstimate(model.mobility.kinked_nodes, model.gap, U)
    q0 = model.initial_state().q
    dt, A, w, B, h = 2e-6, 20e-6, 2 * np.pi / 0.01, 5e3, 30e-6

    def state(t):
        q = q0.copy()
        q[:, 1:, 0] = A * np.sin(w * t)
        q[:, 1:, 1] = h + B * t**3
        q[:, 1, 1] = model.gap  # node 1 held on the wall
        return BeamState(q, None, None, t)

    t0 = 3e-3
    states = [state(t0 + k * dt) for k in range(4)]
    err, seen = estimate.local_errors(states[:3], states[3])
    scale = 2.0 / 9.0 * dt**2 / U
    assert np.allclose(err[:, 1:, 1], scale * 6 * B, rtol=1e-6)
    t_mid = t0 + 1.5 * dt
    assert np.allclose(err[:, 1:, 0], scale * A * w**3 * abs(np.cos(w * t_mid)), rtol=1e-3)
    assert np.all(err[:, 0, :] == 0.0)
    assert not np.any(seen[:, 0]) and np.all(seen[:, 1:])


def test_adaptive_error_estimate_skips_a_node_crossing_a_fluid_element_edge():
    """One node's path crosses an x-edge of the fluid mesh slowly (the vertex coordinates
    are the reference): that node and its two beam neighbours are left out of the estimate.
    Another crosses an edge while moving a whole element over the four states: not an
    isolated kink, it keeps its estimate. The others keep the third divided difference of
    their (smooth) paths."""
    model = CiliaModel(coarse_case())
    U = model.case.geometry.length / model.case.beat_period
    estimate = ErrorEstimate(model.mobility.kinked_nodes, model.gap, U)
    q0 = model.initial_state().q
    xv = model.channel.mesh.x_vertices
    edge, width = xv[3], xv[3] - xv[2]
    dt, V, B, slow, fast = 1e-6, 1e-3, 5e3, 4, 8
    V_fast = width / (3 * dt)  # one element width over the three steps
    assert 3 * V * dt < KINK_ISOLATION * width

    def state(n):
        t = n * dt
        q = q0.copy()
        q[:, 1:, 0] = edge - 2.5 * V * dt + 10e-6 + V * t  # 10 um to the right of the edge: no crossing
        q[:, 1:, 1] = 30e-6 + B * t**3 + 2e-6 * np.arange(q.shape[1] - 1)
        q[:, 1 + slow, 0] = edge - 2.5 * V * dt + V * t  # crosses the edge between states 2 and 3
        q[:, 1 + fast, 0] = edge - 1.5 * V_fast * dt + V_fast * t  # crosses it in mid-window
        return BeamState(q, None, None, t)

    states = [state(n) for n in range(4)]
    kinked = model.mobility.kinked_nodes(np.stack([s.q[:, 1:, :2] for s in states]))
    expected = np.zeros_like(kinked)
    expected[:, slow - 1:slow + 2] = True
    assert np.array_equal(kinked, expected)
    err, seen = estimate.local_errors(states[:3], states[3])
    scale = 2.0 / 9.0 * dt**2 / U
    assert np.all(err[:, slow - 1:slow + 2, :] == 0.0)
    assert np.array_equal(seen, ~expected)
    assert np.allclose(err[~expected][:, 1], scale * 6 * B, rtol=1e-6)


def test_the_adaptive_step_is_bdf2_and_the_newmark_parameters_belong_to_newmark():
    with pytest.raises(ValidationError, match=r'numerics.adaptive = true needs numerics.scheme = "bdf2"'):
        Case(numerics=dict(adaptive=True, scheme="newmark"))
    with pytest.raises(ValidationError, match=r'numerics.gamma applies to numerics.scheme = "newmark" only'):
        Case(numerics=dict(adaptive=False, gamma=0.5, beta=0.25))
    assert Case(numerics=dict(adaptive=False, scheme="newmark", gamma=0.5, beta=0.25)).numerics.newmark_parameters \
        == (0.5, 0.25)


def test_metachronal_cell_with_many_cilia_in_contact_keeps_every_node_above_the_gap():
    """n = 12: six cilia with phases 30 degrees apart; those whose field points into the
    wall are pressed onto it at once (at the reference resolution this made the plain active set cycle)."""
    case = Case(name="six", field=dict(phase="12/1"), **COARSE, run=dict(beats=0.02))
    model = CiliaModel(case)
    assert model.cell.n_cilia == 6
    state = model.initial_state()
    for _ in range(60):
        state, out = model.step(state)
    assert np.min(state.q[:, :, 1]) >= model.gap - 1e-15
    field, identity = model.flux_checks(out)
    assert out.flux == pytest.approx(identity, rel=1e-9)


@pytest.mark.slow
def test_six_cilia_at_forty_elements_settle_their_wall_contact():
    """40 elements per cilium on a 28-wide mesh: many nodes of several cilia on the wall in
    one step (an ill-conditioned contact response matrix once made this fail at t = 1 us)."""
    case = Case(name="six40", field=dict(phase="12/1"),
                numerics=dict(beam_elements=40, fluid_elements=(28, 15), magnetics="local", coupling="points",
                              adaptive=False), run=dict(beats=0.01))
    model = CiliaModel(case)
    state = model.initial_state()
    for _ in range(20):
        state, out = model.step(state)
    assert np.min(state.q[:, :, 1]) >= model.gap - 1e-15
    assert out.flux == pytest.approx(model.flux_checks(out)[1], rel=1e-9)


def test_wall_response_is_the_contact_response_of_the_coupled_system():
    """``WallResponse`` (lower Cholesky factor of M + T, columns on demand) against the dense
    ``W = E (T^-1 + M^-1)^-1 E^T``, and the forces it returns against a direct solve of
    ``(M + T) lam = T E^T mu``."""
    from magcilia.coupling import WallResponse
    from magcilia.linalg import CholeskyFactor, block_diagonal, cholesky_in_place

    rng = np.random.default_rng(5)
    nc, k = 3, 8
    X = rng.normal(size=(nc * k, nc * k))
    Mob = X @ X.T + 1e-3 * np.eye(nc * k)
    B = rng.normal(size=(nc, k, k))
    T_blocks = B @ np.swapaxes(B, 1, 2) + k * np.eye(k)
    T = block_diagonal(T_blocks)
    ydofs = np.arange(1, nc * k, 2)
    c = 1e-10 * np.max(np.diag(T))
    resp = WallResponse(CholeskyFactor(cholesky_in_place(Mob + T), np.zeros((nc * k // 2, 2)), np.zeros(nc * k)),
                        T_blocks, ydofs, c)
    W = np.linalg.inv(np.linalg.inv(T) + np.linalg.inv(Mob))[np.ix_(ydofs, ydofs)] + c * np.eye(ydofs.size)
    a = np.array([0, 3, 4, 9])
    mu = rng.random(a.size)
    assert np.allclose(resp.block(a), W[np.ix_(a, a)], rtol=1e-9, atol=1e-9 * np.abs(W).max())
    assert np.allclose(resp.response(a, mu), W[:, a] @ mu, rtol=1e-9, atol=1e-9 * np.abs(W).max())
    assert np.allclose(resp.full(), W, rtol=1e-9, atol=1e-9 * np.abs(W).max())
    E_mu = np.zeros(nc * k)
    E_mu[ydofs[a]] = mu
    assert np.allclose(resp.forces(a, mu), np.linalg.solve(Mob + T, T @ E_mu) - E_mu, atol=1e-12)


def test_contact_hint_changes_the_iterations_not_the_result():
    """Six cilia pressed onto the wall: the steps started from the last contact set equal
    those that start every active set cold (to 1e-10 L: the 1e-10 contact compliance
    amplifies round-off; measured 4e-12 L after 40 steps)."""
    case = Case(name="six", field=dict(phase="12/1"), **COARSE, run=dict(beats=0.02))
    warm, cold = CiliaModel(case), CiliaModel(case)
    s_warm = s_cold = warm.initial_state()
    for _ in range(40):
        s_warm, out_warm = warm.step(s_warm)
        cold.contact_set = None
        s_cold, out_cold = cold.step(s_cold)
    assert warm.contact_set is not None and warm.contact_set.sum() > 5
    assert np.allclose(s_warm.q, s_cold.q, rtol=0, atol=1e-10 * case.geometry.length)
    assert out_warm.flux == pytest.approx(out_cold.flux, rel=1e-9)


@pytest.mark.parametrize("phase", ["in-phase", "6/1"])
def test_steps_with_an_odd_number_of_constrained_nodes(phase):
    """11 elements a cilium: 22 constrained DOFs a cilium, so the mobility's rows do not
    end on a block of four (one cilium: 22 rows; three: 66): the mobility's upper triangle
    is that of the direct sparse solves, and the step keeps the flux identity."""
    numerics = dict(COARSE["numerics"], beam_elements=11)
    case = Case(name="odd", numerics=numerics, field=dict(phase=phase), run=dict(beats=0.01))
    model = CiliaModel(case)
    s1 = model.initial_state()
    for _ in range(3):
        s1, out1 = model.step(s1)
    points = model.constrained_points(s1.q)
    M, _ = model.mobility.matrix_and_flux_weights(points)
    Md, _ = model.mobility.direct_matrix_and_flux_weights(points)
    assert np.allclose(np.triu(M), np.triu(Md), rtol=1e-9, atol=1e-9 * np.abs(Md).max())
    assert out1.flux == pytest.approx(model.flux_checks(out1)[1], rel=1e-9)


def test_power_of_the_magnetic_load_is_the_couple_times_the_mean_element_spin():
    """The step's ``load_power`` (nodal loads times node velocities) equals the rate of work
    of the element couples, ``sum_e m_e l0 (omega_e + omega_e+1) / 2`` (the clamped node's
    rotation rate 0), computed here from the couple per length of the step's shape: the
    lumping of half an element's couple onto each of its nodes makes the two equal."""
    from magcilia.coupling import MagneticCouple

    model = CiliaModel(Case(name="power", field=dict(phase="6/1"), **COARSE, run=dict(beats=0.01)))
    state = model.initial_state()
    for _ in range(30):
        previous = state
        state, out = model.step(state)
    couple = next(load for load in model.loads if isinstance(load, MagneticCouple))
    m = couple.couple_per_length(previous.q, model.field(state.t))
    omega = np.concatenate([np.zeros((m.shape[0], 1)), state.v[:, 2::3]], axis=1)
    expected = np.sum(m * 0.5 * (omega[:, 1:] + omega[:, :-1])) * model.beams.l0
    assert abs(expected) > 0
    assert out.load_power == pytest.approx(expected, rel=1e-12)


def test_a_coupled_matrix_that_is_not_positive_definite_stops_the_step_with_its_time(monkeypatch):
    """The factor of ``M + T`` failing (here forced) is a divergence naming the step's end
    time."""
    from magcilia.coupling import DivergenceError
    from magcilia.fluid import mobility

    def not_definite(A, blocks):
        raise np.linalg.LinAlgError("leading minor 3 of the coupled matrix is not positive definite")

    case = Case(name="indefinite", **COARSE, run=dict(beats=0.01))
    model = CiliaModel(case)
    monkeypatch.setattr(mobility, "factor_with_blocks", not_definite)
    state = model.initial_state()
    with pytest.raises(DivergenceError, match=r"not positive definite \(leading minor 3.*at t = 5\.000000e-06 s"):
        model.step(state)


@pytest.mark.parametrize("gamma, beta", [(1.0, 0.5), pytest.param(0.5, 0.25, marks=pytest.mark.slow)])
def test_the_coupled_step_converges_at_first_order_in_time(gamma, beta):
    """The tip position after 2 ms from rest (the cilium lifting off the wall) at dt = 8,
    4, 2, 1 us: the differences between successive steps halve, an observed order of 1.
    First order for the reference Newmark parameters (gamma = 1), and also for the
    trapezoidal ones (gamma = 1/2, second order alone): the constraint geometry and the
    magnetization are taken at the start of the step, a first-order splitting."""
    case = Case(name="order", numerics=dict(COARSE["numerics"], gamma=gamma, beta=beta))
    model = CiliaModel(case)
    tips = [fixed_steps_from_rest(model, 2e-3, dt)[0] for dt in (8e-6, 4e-6, 2e-6, 1e-6)]
    d = [np.linalg.norm(a - b) for a, b in zip(tips, tips[1:])]
    orders = np.log2(np.array(d[:-1]) / np.array(d[1:]))
    assert np.all(np.abs(orders - 1.0) < 0.15), orders
    assert d[-1] < 1e-4 * case.geometry.length  # converging, not drifting


@pytest.mark.parametrize("coupling", ["points", "boundary-integral"])
def test_the_bdf2_coupled_step_converges_at_second_order_in_time(coupling):
    """The same 2 ms from rest as the Newmark test, with BDF2 (the geometry extrapolated to
    the end of each step) at dt = 8, 4, 2, 1 us: the differences between successive steps
    in the tip position and in the flow fall by four, an observed order of 2, with either
    fluid method; nodes leave the wall throughout (contact switches do not spoil it). The
    arcs at 16 nodes: at the default 11 of these 10 elements the flow's differences fall
    below 1e-5 of it from the coarsest step on, too small to show an order."""
    numerics = {k: v for k, v in COARSE["numerics"].items() if k != "scheme"}
    numerics = dict(numerics, coupling=coupling, scheme="bdf2", **({"arc_nodes": 16} if coupling != "points" else {}))
    case = Case(name="order", numerics=numerics)
    model = CiliaModel(case)
    runs = [fixed_steps_from_rest(model, 2e-3, dt) for dt in (8e-6, 4e-6, 2e-6, 1e-6)]
    for quantity in (lambda r: r[0], lambda r: np.array([r[1]])):
        d = [np.linalg.norm(quantity(a) - quantity(b)) for a, b in zip(runs, runs[1:])]
        orders = np.log2(np.array(d[:-1]) / np.array(d[1:]))
        assert np.all(np.abs(orders - 2.0) < 0.25), orders
    assert np.linalg.norm(runs[-1][0] - runs[-2][0]) < 1e-5 * case.geometry.length
