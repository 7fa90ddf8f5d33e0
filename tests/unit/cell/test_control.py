"""The cascaded Smith predictor against the seed: Table 6.4's gains, K_c2 and the ultimate gain, the FOPDT
set-point response, and disturbance rejection that the P controller does not have; the model dead time
measured per measurement (its capture time) follows a dead time longer than the one tuned for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleview.cell.control import CascadeSmith, PController, optimal_k_c2, tune, ultimate_gain
from teleview.cell.simulate import figures, fopdt, simulate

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


def test_with_the_measured_dead_time_the_set_point_response_is_the_fopdt_too() -> None:
    resp = simulate(CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=None), t_d=T_D, duration=30.0)
    exact = simulate(CascadeSmith(tune(1.0, T_D), dt=0.01, t_m=T_D), t_d=T_D, duration=30.0)
    assert np.max(np.abs(resp.y - fopdt(resp.t, lam=1.0, t_d=T_D, step_at=1.0))) < 0.01
    assert np.array_equal(resp.y, exact.y)  # the capture times say t_d: the same model as t_m = t_d


@pytest.mark.parametrize("lam", [1.0, 2.0])
def test_a_dead_time_longer_than_tuned_for_is_followed_by_the_measured_model(lam: float) -> None:
    """Tuned for 2.5 s, the plant's dead time 2.8 s: with the measured model the response is the FOPDT
    with the plant's dead time, 1/(λs + 1)·e^(-2.8 s); the fixed t_m = 2.5 s overshoots past 5 %."""
    auto = simulate(CascadeSmith(tune(lam, T_D), dt=0.01, t_m=None), t_d=2.8)
    fixed = simulate(CascadeSmith(tune(lam, T_D), dt=0.01, t_m=T_D), t_d=2.8)
    a, f = figures(auto, step_at=1.0), figures(fixed, step_at=1.0)
    assert a.overshoot_pct <= 5.0 < f.overshoot_pct
    assert np.max(np.abs(auto.y - fopdt(auto.t, lam=lam, t_d=2.8, step_at=1.0))) < 0.01


def test_the_model_is_looked_up_at_the_capture_time() -> None:
    smith = CascadeSmith(tune(1.0, T_D), dt=0.5, t_m=None, horizon_s=1.0)
    assert smith.model_at(-5.0) == 0.0  # at rest before the first step
    outputs = []
    for k in range(4):
        outputs.append(smith.model)
        smith.step(1.0, 0.0, now=k * 0.5, measured_at=-1.0)
    assert smith.dead_time_s == pytest.approx(2.5)  # the last step's measurement: 2.5 s old
    # The last three steps are kept (1 s at 0.5 s): linear between them, the oldest before, the newest after.
    assert smith.model_at(0.75) == pytest.approx((outputs[1] + outputs[2]) / 2)
    assert smith.model_at(0.0) == pytest.approx(outputs[1]) and smith.model_at(9.0) == outputs[3]
    with pytest.raises(ValueError, match="needs now and measured_at"):
        smith.step(1.0, 0.0)
