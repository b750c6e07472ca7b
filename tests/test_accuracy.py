"""Error bars: the extrapolation from levels, and ``magcilia converge`` on a coarse case."""

import json

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from magcilia.cli import app
from magcilia.config import Case
from magcilia.resolution import level_case, levels
from magcilia.validation.orders import extrapolate

H = 1.0 / np.array([0.5, 0.75, 1.0, 1.25, 1.5])  # the default levels' mesh sizes


@settings(max_examples=40, deadline=None)
@given(limit=st.floats(-10, 10), c=st.floats(0.05, 5.0), p=st.floats(0.7, 3.5), sign=st.sampled_from([-1, 1]))
def test_extrapolation_recovers_the_limit_and_the_order_of_an_exact_power_law(limit, c, p, sign):
    fit = extrapolate(H, limit + sign * c * H**p)
    assert fit.order == pytest.approx(p, rel=1e-5)
    assert fit.value == pytest.approx(limit, abs=1e-7 * c)
    assert fit.asymptotic
    assert all(t == pytest.approx(p, rel=1e-6) for t in fit.triple_orders)


@pytest.mark.parametrize("p, second", [(1.0, 0.3), (1.0, -0.3), (2.0, 0.5), (1.5, -0.4)])
def test_the_band_contains_the_limit_when_a_higher_order_term_bends_the_levels(p, second):
    """``q = 1 + h^p + b h^(p + 1)`` with the second term up to a third of the first: the
    one-term fit is biased; its band must cover the bias."""
    h = 0.5 * H
    q = 1.0 + h**p + second * h ** (p + 1)
    fit = extrapolate(H, q)
    assert abs(fit.value - 1.0) <= fit.band
    error, bound = fit.relative_error(q[2])
    assert error <= bound and abs(q[2] - 1.0) / abs(fit.value) <= bound


@pytest.mark.parametrize("p, second", [(0.5, -0.1), (0.6, -0.05), (0.7, -0.1)])
def test_a_slow_order_that_a_steep_term_hides_stays_inside_the_band(p, second):
    """``q = 1 - 0.1 h^p + b h^3``: over these levels the steep term makes the fit choose an
    order well above ``p`` (the finest levels look nearly converged); the levels are not
    asymptotic, and the band reaches the limit of the lowest order, which covers 1."""
    h = 0.5 * H
    fit = extrapolate(H, 1.0 - 0.1 * h**p + second * h**3)
    assert fit.order > p + 0.5 and not fit.asymptotic
    assert abs(fit.value - 1.0) <= fit.band


def test_levels_that_scatter_about_the_trend_are_not_called_asymptotic():
    rng = np.random.default_rng(3)
    q = 1.0 + 0.02 * H + 0.01 * rng.standard_normal(H.size)  # scatter comparable to the trend
    fit = extrapolate(H, q)
    assert not fit.asymptotic
    assert fit.band >= 2.0 * abs(q[-1] - fit.value)  # the widened band


def test_extrapolation_needs_four_levels():
    with pytest.raises(ValueError, match="at least four"):
        extrapolate(H[:3], H[:3])


def test_levels_refine_beam_and_fluid_together():
    case = Case()
    n, mesh = case.numerics.beam_elements, case.numerics.fluid_elements
    fine = level_case(case, 1.5)
    assert fine.numerics.beam_elements == int(np.ceil(1.5 * n - 1e-9))
    assert fine.numerics.fluid_elements == tuple(int(np.ceil(1.5 * m - 1e-9)) for m in mesh)
    assert fine.numerics.dt == case.numerics.dt and fine.field == case.field
    set_nodes = Case(numerics=dict(arc_nodes=100, arc_fine_nodes=300))  # nodes the case sets: refined alike
    fine_nodes = level_case(set_nodes, 1.5).numerics
    assert (fine_nodes.arc_nodes, fine_nodes.arc_fine_nodes) == (150, 450)
    coarse_nodes = level_case(Case(numerics=dict(arc_nodes=41)), 0.5).numerics  # 20.5 up, at least n + 1
    assert coarse_nodes.arc_nodes == 21
    with pytest.raises(ValueError, match="at least four"):
        levels(case, (0.5, 1.0, 1.5))
    with pytest.raises(ValueError, match="include 1"):
        levels(case, (0.5, 0.75, 1.25, 1.5))
    with pytest.raises(ValueError, match="repeated levels"):
        levels(case, (0.99, 1.0, 1.5, 2.0))


COARSE = """
name = "coarse-converge"
[numerics]
beam_elements = 12
fluid_elements = [12, 12]
dt = 5e-6
magnetics = "local"
[run]
beats = 1.0
output_every = 20
"""


@pytest.mark.slow
def test_converge_runs_the_levels_and_writes_the_table_and_the_fit(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(COARSE)
    out = tmp_path / "conv"
    args = ["converge", str(case), "--out", str(out), "--workers", "1", "--no-progress",
            "--factors", "0.75,1,1.25,1.5,2"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    ds = xr.open_dataset(out / "converge.nc")
    assert list(ds.beam_elements.values) == [9, 12, 15, 18, 24]
    for n, v in zip(ds.beam_elements.values, ds.net_flow.values):  # each level is an ordinary run
        summary = json.loads((out / "cases" / f"beam_elements-{n:03d}" / "summary.json").read_text())
        assert summary["net_flow_normalised"] == v
    fit = extrapolate(ds.h.values, ds.net_flow.values)  # the table holds the fit of its own levels
    assert float(ds.net_flow_extrapolated) == pytest.approx(fit.value, rel=1e-12)
    assert float(ds.net_flow_band) == pytest.approx(fit.band, rel=1e-12)
    rows = {r["quantity"]: r for r in json.loads((out / "converge.json").read_text())["rows"]}
    assert set(rows) == {"net_flow", "effectiveness", "Q_p", "Q_n"}
    assert rows["net_flow"]["case_value"] == float(ds.net_flow.sel(level=1))
    assert (out / "converge.png").stat().st_size > 10_000
    assert len((out / "converge.csv").read_text().splitlines()) == 6
    # one beat from rest is not shown periodic: the levels' differences hold the transient too
    assert "NOT PERIODIC" in res.output and "[9, 12, 15, 18, 24]" in res.output
    header = next(line for line in res.output.splitlines() if "extrapolated" in line and "quantity" in line)
    assert all(name in header for name in ("order", "error", "bound", "asymptotic"))  # not cut at 80 columns
    again = CliRunner().invoke(app, args)  # finished levels are skipped, the table is the same
    assert again.exit_code == 0 and xr.open_dataset(out / "converge.nc").net_flow.equals(ds.net_flow)


def test_converge_refuses_too_few_levels_before_any_work(tmp_path):
    res = CliRunner().invoke(app, ["converge", "--out", str(tmp_path / "c"), "--factors", "1,2"])
    assert res.exit_code == 2 and "--factors" in res.output and "at least four" in res.output
    assert not (tmp_path / "c").exists()


def test_a_sweep_refuses_error_bars_on_a_case_it_does_not_have(tmp_path):
    from magcilia.study import Sweep

    path = tmp_path / "sweep.toml"
    path.write_text('name = "x"\n[axes]\n"field.amplitude" = [0.02]\n[error_bars]\ncases = ["nope"]\n')
    with pytest.raises(ValueError, match="error_bars.cases: no case 'nope'"):
        Sweep.load(path)
    path.write_text('name = "x"\n[axes]\n"field.amplitude" = [0.02]\n[error_bars]\ncases = "all"\n'
                    'factors = [0.5, 0.75, 1.25, 1.5]\n')
    with pytest.raises(ValueError, match="error_bars of case amplitude-0.02: factors .* include 1"):
        Sweep.load(path)
