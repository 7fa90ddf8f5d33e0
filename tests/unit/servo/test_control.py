"""The cascaded Smith predictor against the seed: Table 6.4's gains, K_c2 and the ultimate gain, the FOPDT
set-point response, and disturbance rejection that the P controller does not have."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.ground.servo.control import CascadeSmith, PController, optimal_k_c2, tune, ultimate_gain
from teleview.ground.servo.simulate import figures, fopdt, simulate

T_D = 2.5


@pytest.mark.parametrize(("lam", "k_c", "t_c", "k_c1"), [(0.2, 1, 0.2, 5), (1, 1, 1, 1), (2, 1, 2, 0.5)])
def test_gains_are_table_6_4(lam: float, k_c: float, t_c: float, k_c1: float) -> None:
    g = tune(lam, T_D)
    assert (g.k_c, g.t_c, g.k_c1) == pytest.approx((k_c, t_c, k_c1))
    assert g.k_c2 == pytest.approx(0.2)


def test_k_c2_and_the_ultimate_gain() -> None:
    assert optimal_k_c2(T_D) == pytest.approx(0.2)
    assert ultimate_gain(T_D) == pytest.approx(math.pi / (2 * T_D))
    with pytest.raises(ValueError, match=r"K_c2 = 0\.7 must be within"):
        tune(1.0, T_D, k_c2=0.7)  # above π/5 ≈ 0.628: unstable
    with pytest.raises(ValueError, match="λ must be positive"):
        tune(0.0, T_D)


def test_with_an_exact_model_the_set_point_response_is_the_fopdt() -> None:
    resp = simulate(CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=T_D), t_d=T_D, duration=30.0)
    gap = np.max(np.abs(resp.y - fopdt(resp.t, lam=1.0, t_d=T_D, step_at=1.0)))
    assert gap < 0.01  # within 1 % of the step
    assert resp.y[resp.t < 1.0 + T_D].max() == 0.0  # nothing before the dead time has passed


def test_a_load_disturbance_is_rejected_by_the_smith_predictor_only() -> None:
    smith = simulate(
        CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=T_D), t_d=T_D, duration=80.0, disturbance_at=10.0
    )
    p = simulate(PController(0.18), t_d=T_D, duration=80.0, disturbance_at=10.0)
    assert figures(smith, step_at=1.0, disturbance_at=10.0).steady_state_error < 1e-3
    assert figures(p, step_at=1.0, disturbance_at=10.0).steady_state_error == pytest.approx(
        0.1 / 0.18, rel=0.01
    )


def test_an_underestimated_dead_time_overshoots_and_the_exact_one_does_not() -> None:
    exact = figures(simulate(CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=T_D), t_d=T_D), step_at=1.0)
    under = figures(simulate(CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=2.2), t_d=T_D), step_at=1.0)
    assert exact.overshoot_pct == 0.0 and under.overshoot_pct > 5.0
