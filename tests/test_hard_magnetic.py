"""Hard-magnetic cilia and field protocols: the remanent couple against the elastica and
linear beam theory, the identity between a programmed magnetization and a field lag, the
protocols' waveforms and periods, and the refusals of their keys."""

import json

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import solve_bvp
from typer.testing import CliRunner

from magcilia.cli import app
from magcilia.config import Case
from magcilia.statics import static_shape_of_case

L, H0, H1, E = 100e-6, 2e-6, 1e-6, 1e6
HARD = dict(chi_parallel=0.0, chi_perpendicular=0.0)


def elastica_tip(Mr: float, B: float, psi: float, alpha: float = 0.0, steps: int = 20) -> np.ndarray:
    """Tip (x, y) [m] of the hard-magnetic elastica clamped at the origin along +x, in free
    space: ``(E I theta')' + M_r h B sin(psi - theta - alpha) = 0``, ``theta(0) = 0``,
    ``E I theta'(L) = 0``, the taper ``h(s) = h0 + (h1 - h0) s / L``; a boundary-value solve
    (scipy's collocation) in ``s / L``, the field raised in ``steps`` from zero, each solve
    starting from the last."""
    r = lambda x: 1.0 + (H1 / H0 - 1.0) * x  # noqa: E731 - h / h0
    k = Mr * H0 * B * L**2 / (E * H0**3 / 12)
    x = np.linspace(0.0, 1.0, 201)
    y = np.zeros((2, x.size))  # theta and the bending moment in units of E I0 / L
    for j in range(1, steps + 1):
        kj = k * j / steps
        def balance(x, y, kj=kj):  # theta' = m / (EI / EI0), m' = -k (h / h0) sin(psi - theta - alpha)
            return np.vstack([y[1] / r(x) ** 3, -kj * r(x) * np.sin(psi - y[0] - alpha)])

        sol = solve_bvp(balance, lambda ya, yb: np.array([ya[0], yb[1]]), x, y, tol=1e-10, max_nodes=200_000)
        assert sol.success, sol.message
        y = sol.sol(x)
    xx = np.linspace(0.0, 1.0, 20_001)
    theta = sol.sol(xx)[0]
    return L * np.array([np.trapezoid(np.cos(theta), xx), np.trapezoid(np.sin(theta), xx)])


@pytest.mark.parametrize("Mr", [1e3, 1e4])
@pytest.mark.parametrize("degrees", [45, 90, 120, 150])
def test_static_hard_magnetic_shapes_match_the_elastica(Mr, degrees):
    """40 elements, 22.6 mT: the tip within 1e-3 L of the elastica, from a small deflection
    to a tip turned past the vertical (150 degrees, M_r = 1e4 A/m)."""
    case = Case(material=dict(remanent_magnetization=Mr, **HARD))
    shape = static_shape_of_case(case, np.deg2rad(degrees), wall=False)
    assert shape.snapped_at is None
    assert np.linalg.norm(shape.tip - elastica_tip(Mr, 22.6e-3, np.deg2rad(degrees))) < 1e-3 * L
    if Mr == 1e4 and degrees == 150:
        assert shape.tip_angle > 0.5 * np.pi  # past the vertical


def test_a_small_remanent_couple_bends_the_cilium_as_linear_beam_theory_says_at_second_order():
    """A field of 1 uT across a cilium of M_r = 1e4 A/m: the couple ``c(s) = M_r h(s) B``,
    the moment ``M(s) = int_s^L c``, the deflection ``w(L) = int_0^L (L - s) M(s) / EI(s)``;
    the lumped couples converge to it at second order in the element size."""
    Mr, B = 1e4, 1e-6
    s = np.linspace(0.0, L, 200_001)
    h = H0 + (H1 - H0) * s / L
    c = Mr * h * B
    moment = np.concatenate([np.cumsum((0.5 * (c[1:] + c[:-1]) * np.diff(s))[::-1])[::-1], [0.0]])
    w = np.trapezoid((L - s) * moment / (E * h**3 / 12), s)
    errors = []
    for n in (10, 20, 40):
        case = Case(material=dict(remanent_magnetization=Mr, **HARD), numerics=dict(beam_elements=n))
        errors.append(abs(static_shape_of_case(case, 0.5 * np.pi, B, wall=False).tip[1] - w) / w)
    order = np.polyfit(np.log([10, 20, 40]), np.log(errors), 1)[0]
    assert order < -1.8 and errors[-1] < 1e-3


def test_cli_static_reads_the_case_file(tmp_path):
    """``magcilia static CASE --angle`` takes the geometry, the material and the beam of the
    case: the same tip as the Python call on that case."""
    path = tmp_path / "hard.toml"
    path.write_text("[material]\nremanent_magnetization = 1e4\nchi_parallel = 0.0\nchi_perpendicular = 0.0\n"
                    "[numerics]\nbeam_elements = 20\n")
    res = CliRunner().invoke(app, ["static", str(path), "--angle", "120", "--no-wall", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output.strip().splitlines()[-1])
    ref = static_shape_of_case(Case(material=dict(remanent_magnetization=1e4, **HARD),
                                    numerics=dict(beam_elements=20)), np.deg2rad(120), wall=False)
    assert data["tip_x_m"] == pytest.approx(ref.tip[0], rel=1e-12) and data["continuous"]


COARSE = dict(beam_elements=10, fluid_elements=(10, 10), dt=5e-6, magnetics="local", adaptive=False)


def _hard_run(tmp_path, name, field, material, beats=0.15):
    from magcilia.simulation import run_case

    case = Case(name=name, field=field, material=dict(remanent_magnetization=1e4, **HARD, **material),
                numerics=COARSE, run=dict(beats=beats, figures=False, output_every=20))
    run_case(case, tmp_path / name, progress=False)
    with xr.open_dataset(tmp_path / name / "results.nc") as ds:
        return case, ds.flux.values.copy(), ds.nodes.values.copy()


def test_a_programmed_magnetization_is_a_field_lag_to_round_off(tmp_path):
    """Purely hard, local model: cilium i's magnetization turned by +i pi/2 from its axis in
    a rotating field in phase moves as cilium i does under a field lag of i pi/2 with no
    turn (the couple ``M_r h B0 sin(w t - phi_i - theta - alpha_i)`` is the same): the
    shapes to 1e-10 L."""
    lag, flux_a, nodes_a = _hard_run(tmp_path, "lag", dict(phase="4/1"), {})
    turn, flux_b, nodes_b = _hard_run(tmp_path, "turn", dict(phase="in-phase"), dict(remanent_phase="4/1"))
    assert lag.unit_cell.n_cilia == turn.unit_cell.n_cilia == 4  # a couple linear in B: W = p a
    assert np.max(np.abs(nodes_a - nodes_b)) < 1e-10 * L  # measured: 1e-15 L
    # the flux sums forces on the fluid that cancel to a few percent of them: its round-off
    # is the larger relative to it (measured: 6e-11 of its largest value)
    assert np.max(np.abs(flux_a - flux_b)) < 1e-9 * np.max(np.abs(flux_a))
    assert np.max(np.abs(nodes_a[-1, :, -1, 1] - nodes_a[-1, 0, -1, 1])) > 1e-3 * L  # the cilia differ


def test_the_beat_of_a_hard_magnetic_cilium_lasts_a_whole_field_period():
    """The remanent couple is linear in B: its beat is the field's period, not half of it,
    and its cell of the same lag holds twice the cilia where p is even."""
    soft = Case(field=dict(phase="4/1"))
    hard = Case(field=dict(phase="4/1"), material=dict(remanent_magnetization=1e4))
    assert soft.beat_period == 0.5 * soft.field.period and hard.beat_period == hard.field.period
    assert (soft.unit_cell.n_cilia, hard.unit_cell.n_cilia) == (2, 4)
    assert hard.dimensionless_groups()["Mr"] == pytest.approx(12 * 1e4 * 22.6e-3 * L**2 / (E * H0**2))


def _table_rows(period, n=24, wave=lambda a: (np.cos(a), np.sin(a))):
    t = np.arange(n) * period / n
    bx, by = wave(2 * np.pi * t / period)
    return tuple((float(a), float(b), float(c)) for a, b, c in zip(t, 0.02 * bx, 0.02 * by))


def test_the_protocols_give_their_waveforms_and_lag_by_a_time_shift():
    """Each protocol at cilium i is the protocol at cilium 0 a time phi_i / w later; a table
    of a rotating field follows it to the spline's accuracy; the oscillating field is along
    its direction, the elliptical one has its axis ratio."""
    period, phases = 20e-3, (0.0, 0.7)
    shift = 0.7 * period / (2 * np.pi)
    specs = [dict(protocol="rotating"), dict(protocol="oscillating", direction=0.3),
             dict(protocol="elliptical", axis_ratio=-0.4), dict(protocol="table", table=_table_rows(period))]
    for spec in specs:
        field = Case(field=spec).field.protocol_field(phases)
        for t in (0.0, 3.1e-3, 17e-3):
            assert np.allclose(field(t + shift)[1], field(t)[0], rtol=0, atol=1e-15)
    t = np.linspace(0, period, 97)
    table = Case(field=dict(protocol="table", table=_table_rows(period))).field.protocol_field()
    rotating = Case(field=dict(amplitude=0.02)).field.protocol_field()
    error = max(np.max(np.abs(table(x) - rotating(x))) for x in t)
    assert error < 2e-4 * 0.02  # a periodic cubic spline of 24 points: error ~ (2 pi / 24)^4 / 384
    osc = Case(field=dict(protocol="oscillating", direction=0.3)).field.protocol_field()
    b = osc(1e-3)[0]
    assert b[1] / b[0] == pytest.approx(np.tan(0.3))
    ell = Case(field=dict(protocol="elliptical", axis_ratio=-0.4)).field.protocol_field()
    assert ell(0.25 * period)[0, 1] == pytest.approx(-0.4 * 22.6e-3)


def test_a_table_without_the_half_period_symmetry_beats_at_its_full_period(tmp_path):
    """A table field whose second half is not the negative of the first: even the induced
    couple repeats only once a period; a rotating table beats twice. Read from a CSV beside
    the case file, with a header."""
    period = 20e-3
    lifted = _table_rows(period, wave=lambda a: (np.cos(a), 0.5 + 0.5 * np.sin(a)))
    csv = tmp_path / "waveform.csv"
    csv.write_text("t, Bx, By\n" + "".join(f"{t!r}, {bx!r}, {by!r}\n" for t, bx, by in lifted))
    path = tmp_path / "case.toml"
    path.write_text('[field]\nprotocol = "table"\ntable = "waveform.csv"\n')
    from magcilia.config import load_case

    case = load_case(path)
    assert case.field.table == lifted and case.beat_period == period
    assert Case(field=dict(protocol="table", table=_table_rows(period))).beat_period == 0.5 * period
    assert case.field_peak == pytest.approx(0.02 * np.sqrt(4 / 3), rel=1e-4)  # |B| peaks where sin a = 1/3


@pytest.mark.parametrize("toml, key", [
    ("[material]\nremanent_magnetization = -1.0", "remanent_magnetization"),
    ("[material]\nremanent_magnetization = nan", "remanent_magnetization"),
    ("[material]\nremanent_angle = inf", "remanent_angle"),
    ("[material]\nremanent_angle = [[0.0, 0.0], [0.5, 1.0]]", "remanent_angle"),         # not to s/L = 1
    ("[material]\nremanent_magnetization = [[0.0, 1e4], [1.0, -5.0]]", "remanent_magnetization"),
    ("[material]\nremanent_phase = 0.785", "remanent_phase"),
    ('[field]\nprotocol = "table"', "field.table"),                                      # no table
    ('[field]\nprotocol = "table"\ntable = [[0.0, 0.0, 0.01], [0.001, 0.0, 0.01]]', "field.table"),  # 2 rows
    ('[field]\nprotocol = "table"\ntable = [[0.0, 0, 1], [0.002, 0, 1], [0.001, 0, 1], [0.003, 0, 1]]',
     "field.table"),                                                                     # times not rising
    ('[field]\nprotocol = "table"\ntable = [[0.0, 0, 1], [0.01, 0, 1], [0.02, 0, 1], [0.03, 0, 1]]',
     "field.table"),                                                                     # beyond one period
    ('[field]\nprotocol = "table"\ntable = "missing.csv"', "field.table"),
    ('[field]\nprotocol = "table"\namplitude = 0.02\ntable = [[0, 0, 1], [0.005, 1, 0], [0.01, 0, -1], '
     '[0.015, -1, 0]]', "field.amplitude"),
    ('[field]\ntable = [[0, 0, 1], [0.005, 1, 0], [0.01, 0, -1], [0.015, -1, 0]]', "field.table"),  # not a table
    ('[field]\nprotocol = "elliptical"\naxis_ratio = 2.0', "axis_ratio"),
    ('[field]\nprotocol = "square"', "protocol"),
])
def test_bad_hard_magnetic_and_protocol_keys_are_refused_naming_the_key(tmp_path, toml, key):
    path = tmp_path / "case.toml"
    path.write_text(toml)
    res = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    assert res.exit_code == 2, res.output
    assert key in res.output.replace("\n", " ")
    assert not (tmp_path / "out" / "results.nc").exists()


def test_info_prints_the_beat_period_and_the_remanent_number(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text('[material]\nremanent_magnetization = 1e4\n[field]\nprotocol = "oscillating"\n')
    text = CliRunner().invoke(app, ["info", str(path)]).output
    assert "Mr = 6.78" in text and "t_beat = 0.02 s" in text and "oscillating" in text


@pytest.mark.slow
def test_an_oscillating_field_gives_a_nearly_reciprocal_beat_and_a_rotating_one_pumps(tmp_path):
    """One hard-magnetic cilium (M_r = 5e4 A/m), its field across the wall: oscillating, it
    lifts and falls back along nearly the same shapes, so it moves fluid back and forth
    (Q_p, Q_n of about a third of pi L^2 / 2) but pumps a percent of that, more as the
    amplitude grows and the fall differs from the lift; rotating, it sweeps over the top
    and back along the wall, a non-reciprocal beat with an effectiveness of tens of percent."""
    from magcilia.simulation import run_case

    def run(name, **field):
        case = Case(name=name, material=dict(remanent_magnetization=5e4, **HARD), field=field,
                    numerics=dict(beam_elements=20), run=dict(figures=False))
        return run_case(case, tmp_path / name, progress=False)

    weak = run("weak", protocol="oscillating", amplitude=5e-3)
    strong = run("strong", protocol="oscillating", amplitude=20e-3)
    rotating = run("rotating", protocol="rotating", amplitude=20e-3)
    area = np.pi * L**2 / 2
    for r in (weak, strong):
        assert (r["Q_p_m2"] + r["Q_n_m2"]) / area > 0.3  # it beats
        assert abs(r["effectiveness"]) < 0.05  # but nearly reciprocally
    assert 0.0 < weak["net_flow_normalised"] < strong["net_flow_normalised"]
    assert rotating["effectiveness"] > 5 * abs(strong["effectiveness"])
