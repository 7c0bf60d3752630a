"""What the tuning plot draws: the estimate always, the setpoint where the vehicle sent one."""

import math

import numpy as np
import pytest

from groundstation.tuning import MAX_GAP_S, plot_range, tracking_window
from groundstation.vehicle_state import SERIES


def series_with(estimate_times, setpoint_times, quantity="position"):
    s = {k: [] for k in SERIES}
    s[quantity] = [(t, np.array([0.0, 0.0, 0.1 * t])) for t in estimate_times]
    s[f"{quantity}_sp"] = [(t, np.array([0.0, 0.0, 1.5])) for t in setpoint_times]
    return s


def test_a_vehicle_on_the_ground_draws_its_estimate_alone():
    t, y, sp = tracking_window(series_with(np.arange(0.0, 10.0, 0.02), []), "position", 2, 30.0)
    assert len(t) == 500 and t[-1] == 0.0 and t[0] == pytest.approx(-9.98)
    assert y[-1] == pytest.approx(0.998) and np.all(np.isnan(sp))
    assert tracking_window(series_with([1.0], []), "position", 2, 30.0) is None  # one sample: no line


def test_the_setpoint_shows_only_where_it_was_sent():
    times = np.arange(0.0, 10.0, 0.02)
    t, y, sp = tracking_window(series_with(times, np.arange(4.0, 6.0, 0.04)), "position", 2, 8.0)
    absolute = t + 9.98
    present = ~np.isnan(sp)
    assert np.all(present == ((absolute >= 4.0 - MAX_GAP_S) & (absolute <= 5.96 + MAX_GAP_S)))
    assert sp[present] == pytest.approx(1.5) and t[0] == pytest.approx(-7.98)  # the last 8 s


def test_yaw_across_the_wrap_is_one_curve_on_the_setpoints_turn():
    s = {k: [] for k in SERIES}
    s["attitude"] = [(k * 0.02, np.array([0.0, 0.0, math.remainder(3.0 + 0.01 * k, 2 * math.pi)])) for k in range(100)]
    s["attitude_sp"] = [(k * 0.02, np.array([0.0, 0.0, -math.pi + 0.2])) for k in range(100)]
    t, y, sp = tracking_window(s, "attitude", 2, 30.0)
    assert np.all(np.diff(y) > 0) and abs(sp[-1] - y[-1]) < 180.0


def test_the_y_range_ignores_missing_setpoints_and_small_changes():
    low, high = plot_range(np.array([0.0, 0.998]), np.full(2, np.nan))
    assert low <= 0.0 - 0.04 and high >= 0.998 + 0.04 and high - low < 1.3
    assert plot_range(np.array([0.0, 0.9981]), np.full(2, np.nan)) == (low, high)  # 0.1 mm: the same range
    low, high = plot_range(np.array([1.5, 1.5]))
    assert low < 1.5 < high and high - low == pytest.approx(0.11, abs=0.02)  # a still vehicle: 10 cm span
    assert plot_range(np.full(3, np.nan)) is None
