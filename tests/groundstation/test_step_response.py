"""Step-response metrics against analytic first- and second-order responses sampled at 50 Hz. Tolerances
follow from the sample period: a linearly interpolated crossing is off by at most dt^2 max|y''| / (8 min|y'|)
around it, a sampled peak lies within dt of the true one and below it by at most dt^2 max|y''| / 8."""

import math

import numpy as np
import pytest

from groundstation.step_response import StepMetrics, analyse_step

DT = 0.02  # 50 Hz
T_STEP = 1.0
T = 0.0037 + np.arange(0.0, 12.0, DT)  # samples do not fall on the step time
FINE = 1e-5  # grid of the brute-force references, s
TAU = 0.5  # first order, s
ZETA, WN = 0.25, 4.0  # second order: its 3rd and 4th extrema (8.8 %, 3.9 %) straddle the 5 % band
WD = WN * math.sqrt(1.0 - ZETA**2)


def first_order(t):
    return 1.0 - np.exp(-t / TAU)


def first_order_d(t):
    return np.exp(-t / TAU) / TAU


def first_order_dd(t):
    return -np.exp(-t / TAU) / TAU**2


def second_order(t):
    return 1.0 - np.exp(-ZETA * WN * t) / math.sqrt(1.0 - ZETA**2) * np.sin(WD * t + math.acos(ZETA))


def second_order_d(t):
    return WN / math.sqrt(1.0 - ZETA**2) * np.exp(-ZETA * WN * t) * np.sin(WD * t)


def second_order_dd(t):
    return WN / math.sqrt(1.0 - ZETA**2) * np.exp(-ZETA * WN * t) * (WD * np.cos(WD * t) - ZETA * WN * np.sin(WD * t))


def sampled(response, t=T):
    """The unit step response commanded at T_STEP, zero before."""
    return np.where(t >= T_STEP, response(np.maximum(t - T_STEP, 0.0)), 0.0)


def crossing_tol(d, dd, t_cross: float) -> float:
    """Linear interpolation's bound on a crossing time error at t_cross (after the step), s."""
    near = np.linspace(t_cross - DT, t_cross + DT, 201)
    return DT**2 * np.max(np.abs(dd(near))) / (8.0 * np.min(np.abs(d(near))))


def brute_force(response, band=0.05):
    """Rise and settling time of the continuous response on a fine grid, s."""
    t = np.arange(0.0, T[-1] - T_STEP, FINE)
    s = response(t)
    rise = t[np.argmax(s >= 0.9)] - t[np.argmax(s >= 0.1)]
    return rise, t[np.flatnonzero(np.abs(s - 1.0) > band)[-1]]


def test_first_order_matches_the_analytic_values():
    m = analyse_step(T, sampled(first_order), T_STEP, 0.0, 1.0)
    t10, t90, t95 = TAU * math.log(10 / 9), TAU * math.log(10), TAU * math.log(20)
    rise_tol = crossing_tol(first_order_d, first_order_dd, t10) + crossing_tol(first_order_d, first_order_dd, t90)
    assert m.rise_time_s == pytest.approx(TAU * math.log(9), abs=rise_tol)
    assert m.settling_time_s == pytest.approx(t95, abs=crossing_tol(first_order_d, first_order_dd, t95))
    assert m.overshoot_pct == 0.0
    assert m.peak_time_s == pytest.approx(T[-1] - T_STEP)
    last = T >= T[-1] - 0.1 * (T[-1] - T_STEP)
    assert m.final_error == pytest.approx(-np.mean(np.exp(-(T[last] - T_STEP) / TAU)), rel=1e-12)
    assert rise_tol < 1e-3  # the interpolation is what makes the bound this tight


def test_second_order_matches_the_analytic_overshoot_and_peak_and_the_brute_force_times():
    m = analyse_step(T, sampled(second_order), T_STEP, 0.0, 1.0)
    overshoot = math.exp(-ZETA * math.pi / math.sqrt(1.0 - ZETA**2))
    t_peak = math.pi / WD
    peak_drop = DT**2 * np.max(np.abs(second_order_dd(np.linspace(t_peak - DT, t_peak + DT, 201)))) / 8.0
    assert 0.0 <= overshoot * 100.0 - m.overshoot_pct <= peak_drop * 100.0
    assert m.peak_time_s == pytest.approx(t_peak, abs=DT)

    rise, settling = brute_force(second_order)
    t10 = np.argmax(second_order(np.arange(0.0, 1.0, FINE)) >= 0.1) * FINE
    rise_tol = crossing_tol(second_order_d, second_order_dd, t10) + crossing_tol(second_order_d, second_order_dd,
                                                                                 t10 + rise)
    assert m.rise_time_s == pytest.approx(rise, abs=rise_tol + 2 * FINE)
    assert m.settling_time_s == pytest.approx(settling, abs=crossing_tol(second_order_d, second_order_dd,
                                                                         settling) + FINE)
    assert abs(m.final_error) < 1e-4


def test_noise_small_against_the_band_moves_the_times_by_little():
    sigma = 0.05 / 25
    y = sampled(first_order) + np.random.default_rng(11).normal(0.0, sigma, T.size)
    m = analyse_step(T, y, T_STEP, 0.0, 1.0)
    t10, t90, t95 = TAU * math.log(10 / 9), TAU * math.log(10), TAU * math.log(20)

    def noise_tol(t_cross):  # a 5 sigma excursion at the crossing's slope, plus a sample
        return 5.0 * sigma / first_order_d(t_cross) + DT

    assert m.rise_time_s == pytest.approx(t90 - t10, abs=noise_tol(t10) + noise_tol(t90))
    assert m.settling_time_s == pytest.approx(t95, abs=noise_tol(t95))
    assert m.overshoot_pct <= 5.0 * sigma * 100.0
    assert abs(m.final_error) < 5.0 * sigma / math.sqrt(np.sum(T >= T[-1] - 0.1 * (T[-1] - T_STEP)))


def test_negative_step_is_the_mirror_image():
    up = analyse_step(T, sampled(second_order), T_STEP, 0.0, 1.0)
    down = analyse_step(T, 2.0 - 3.0 * sampled(second_order), T_STEP, 2.0, -1.0)
    assert down.rise_time_s == pytest.approx(up.rise_time_s, rel=1e-9)
    assert down.overshoot_pct == pytest.approx(up.overshoot_pct, rel=1e-9)
    assert down.settling_time_s == pytest.approx(up.settling_time_s, rel=1e-9)
    assert down.peak_time_s == pytest.approx(up.peak_time_s, rel=1e-9)
    assert down.final_error == pytest.approx(-3.0 * up.final_error, rel=1e-6, abs=1e-12)


def test_undamped_oscillation_never_settles():
    m = analyse_step(T, sampled(lambda t: 1.0 - np.cos(2.0 * t)), T_STEP, 0.0, 1.0)
    assert m.settling_time_s is None
    assert m.overshoot_pct == pytest.approx(100.0, abs=0.1)
    assert m.rise_time_s == pytest.approx((math.acos(0.1) - math.acos(0.9)) / 2.0, abs=1e-3)


def test_leaving_the_band_at_the_end_is_not_settled_and_a_late_excursion_restarts_settling():
    y = sampled(first_order)
    y[-1] += 0.1
    assert analyse_step(T, y, T_STEP, 0.0, 1.0).settling_time_s is None
    y[-1] -= 0.1
    y[-100] += 0.1  # one sample outside, 2 s before the end
    assert analyse_step(T, y, T_STEP, 0.0, 1.0).settling_time_s == pytest.approx(T[-99] - T_STEP, abs=DT)


def test_response_short_of_90_percent_has_no_rise_and_no_settling():
    m = analyse_step(T, 0.8 * sampled(first_order), T_STEP, 0.0, 1.0)
    assert m.rise_time_s is None and m.settling_time_s is None
    assert m.overshoot_pct == 0.0
    assert m.final_error == pytest.approx(-0.2, abs=1e-6)
    assert m.summary() == "rise not reached, overshoot 0.0 %, not settled (5 % band)"


def test_the_band_is_a_fraction_of_the_step():
    m = analyse_step(T, 5.0 + 2.0 * sampled(first_order), T_STEP, 5.0, 7.0, band=0.02)
    assert m.settling_time_s == pytest.approx(TAU * math.log(50), abs=1e-3)


def test_summary_line():
    m = StepMetrics(rise_time_s=0.82, overshoot_pct=3.14, settling_time_s=2.4, peak_time_s=1.1, final_error=0.0,
                    band=0.05)
    assert m.summary() == "rise 0.82 s, overshoot 3.1 %, settling 2.40 s (5 % band)"


@pytest.mark.parametrize("t, y, y_target, match", [
    (T, sampled(first_order), 0.0, "zero step"),
    (T[:10], np.zeros(10), 1.0, "no samples"),
    (T, sampled(first_order)[:-1], 1.0, "same length"),
    (T[::-1], sampled(first_order), 1.0, "increasing"),
])
def test_unusable_input_is_refused(t, y, y_target, match):
    with pytest.raises(ValueError, match=match):
        analyse_step(t, y, T_STEP, 0.0, y_target)


def test_non_positive_band_is_refused():
    with pytest.raises(ValueError, match="band"):
        analyse_step(T, sampled(first_order), T_STEP, 0.0, 1.0, band=0.0)
