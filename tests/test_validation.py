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
