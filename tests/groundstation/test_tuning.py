"""What the tuning plot draws: the estimate always, the setpoint where the vehicle sent one."""

import math

import numpy as np
import pytest

from groundstation.tuning import MAX_GAP_S, tracking_window
from groundstation.vehicle_state import SERIES


def series_with(estimate_times, setpoint_times, quantity="position"):
    s = {k: [] for k in SERIES}
    s[quantity] = [(t, np.array([0.0, 0.0, 0.1 * t])) for t in estimate_times]
    s[f"{quantity}_sp"] = [(t, np.array([0.0, 0.0, 1.5])) for t in setpoint_times]
    return s


def test_a_vehicle_on_the_ground_draws_its_estimate_alone():
    t, y, sp = tracking_window(series_with(np.arange(0.0, 10.0, 0.02), []), "position", 2, 30.0)
    assert len(t) == 500 and t[-1] == 0.0 and t[0] == pytest.approx(-9.98)
    assert y[-1] == pytest.approx(0.998) and sp is None
    t, y, sp = tracking_window(series_with(np.arange(0.0, 10.0, 0.02), [9.0]), "position", 2, 30.0)
    assert len(t) == 500 and sp is None  # one setpoint sample is no line either
    assert tracking_window(series_with([1.0], []), "position", 2, 30.0) is None  # one sample: no line


def test_the_setpoint_window_keeps_the_samples_that_have_one():
    times = np.arange(0.0, 10.0, 0.02)
    t, y, sp = tracking_window(series_with(times, np.arange(4.0, 6.0, 0.04)), "position", 2, 8.0)
    span = 5.96 - 4.0 + 2 * MAX_GAP_S  # s: the setpoints' and the gap allowed either side
    assert t[-1] == 0.0 and -span - 0.02 <= t[0] and len(t) == len(sp) == pytest.approx(span / 0.02, abs=2)
    assert sp == pytest.approx(1.5) and np.diff(y) == pytest.approx(0.002)


def test_yaw_across_the_wrap_is_one_curve_on_the_setpoints_turn():
    s = {k: [] for k in SERIES}
    s["attitude"] = [(k * 0.02, np.array([0.0, 0.0, math.remainder(3.0 + 0.01 * k, 2 * math.pi)])) for k in range(100)]
    s["attitude_sp"] = [(k * 0.02, np.array([0.0, 0.0, -math.pi + 0.2])) for k in range(100)]
    t, y, sp = tracking_window(s, "attitude", 2, 30.0)
    assert np.all(np.diff(y) > 0) and abs(sp[-1] - y[-1]) < 180.0
