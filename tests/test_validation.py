"""The validation machinery: the cantilever in pulsating flow and the order estimates."""

import numpy as np
import pytest

from magcilia.validation.cantilever import (
    CantileverProblem,
    CantileverResult,
    release_time,
    run_cantilever,
)
from magcilia.validation.convergence import convergence_case
from magcilia.validation.orders import observed_order, observed_order_uneven
from magcilia.validation.plate import plate_levels, plate_points, reference


def test_order_estimates_recover_a_known_power_law():
    n = (30.0, 40.0, 60.0)
    e = tuple(0.25 + 3.0 * k**-1.5 for k in n)
    assert observed_order_uneven(e, n) == pytest.approx(1.5, rel=1e-8)
    assert observed_order_uneven((1.0, 2.0, 1.5), n) is None  # not monotone: no order
    assert observed_order(1.0 + 2**-2, 1.0 + 4**-2, 1.0 + 8**-2) == pytest.approx(2.0)


def test_convergence_levels_are_the_reference_resolutions():
    assert convergence_case("el30").numerics.fluid_elements == (21, 23)
    assert convergence_case("el60").numerics.beam_elements == 60
    assert convergence_case("dt0.5").numerics.dt == 0.5e-6
    assert convergence_case("dt0.5").run.output_every == 200  # shapes every 100 us at every level
    with pytest.raises(ValueError, match="convergence level"):
        convergence_case("dt3")


def test_cantilever_holds_the_prescribed_flux_and_responds_linearly_to_a_weak_flow():
    runs = [run_cantilever(CantileverProblem(beam_elements=8, periods=0.25, flux_amplitude=q0, steps_per_period=80))
            for q0 in (0.01, 0.02)]
    for r, q0 in zip(runs, (0.01, 0.02)):
        prescribed = q0 * np.sin(2 * np.pi * r.times[1:])
        assert np.allclose(r.flux[1:], prescribed, rtol=0, atol=1e-12 * q0)  # the flux multiplier holds q(t)
    d1, d2 = (r.tip[-1, 0] - 2.0 for r in runs)
    assert d1 > 1e-4  # the flow to +x bends it downstream
    assert d2 / d1 == pytest.approx(2.0, rel=2e-3)  # small deflections: linear in the load


def test_release_time_is_where_the_tip_first_passes_back_over_the_clamp_after_the_reversal():
    p = CantileverProblem(period=2.0)
    t = np.linspace(0.0, 4.0, 401)  # two periods, in time units (T = 2)
    x = 0.5 * p.width + np.sin(np.pi * (t - 0.3))  # back over the clamp first at t = 1.3, i.e. 0.65 T
    r = CantileverResult(12, t, np.column_stack([x, np.full_like(t, 0.5)]), np.zeros_like(t), np.zeros((1, 2)), 0.0)
    assert release_time(r, p) == pytest.approx(0.65, abs=1e-5)  # linear interpolation of a sine near its zero
    never = CantileverResult(12, t, np.column_stack([np.full_like(t, 3.0), x]), np.zeros_like(t), np.zeros((1, 2)), 0.0)
    assert release_time(never, p) is None


def test_point_collocation_converges_at_first_order_to_the_limit_of_finer_meshes():
    """The rigid plate in the channel: four coarse meshes give the order and the limit that
    the finer meshes of the stored reference (n = 16 ... 128) give, within their bands."""
    q, fit = plate_levels((8, 12, 16, 24, 32))
    assert np.all(np.diff(q) > 0)  # the flux rises monotonically with the resolution
    assert fit.asymptotic
    assert 0.7 <= fit.order <= 1.1  # about first order, as for an interface that cuts the elements
    fine = reference()["collocation"]
    assert abs(fit.value - fine["limit"]) <= fit.band + fine["band"]
    assert abs(fit.order - fine["order"]) <= 0.15


def test_the_fitted_plate_converges_more_slowly_to_the_limit_of_the_collocated_one():
    """A second discretisation of the same plate (on element edges, its points Q2 nodes):
    from the same coarse meshes a lower order, and a limit that agrees with the stored one
    of the collocation (n = 16 ... 128) within the two bands."""
    _, fitted = plate_levels((8, 12, 16, 24, 32), "fitted")
    _, collocated = plate_levels((8, 12, 16, 24, 32), "collocation")
    assert fitted.order < collocated.order - 0.1
    fine = reference()["collocation"]
    assert abs(fitted.value - fine["limit"]) <= fitted.band + fine["band"]


def test_plate_points_lie_on_the_plate_at_half_the_element_size():
    p = plate_points(16, "fitted")
    assert p.shape == (16, 2) and np.allclose(p[:, 0], 0.5) and np.allclose(np.diff(p[:, 1]), 1 / 32)
    assert p[-1, 1] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="method must be one of"):
        plate_points(16, "mortar")
