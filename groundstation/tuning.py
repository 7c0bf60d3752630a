"""What the tuning plots draw: one quantity's estimate against its setpoint over the last seconds, from a
vehicle's telemetry series (groundstation.vehicle_state.SERIES). Pure: arrays in, arrays out."""

import math
from typing import NamedTuple

import numpy as np

MAX_GAP_S = 0.5  # a setpoint older than this at an estimate's time counts as absent (no flight commanded)


class Quantity(NamedTuple):
    label: str
    unit: str
    axes: tuple[str, ...]
    scale: float  # plotted value = telemetry value * scale


QUANTITIES = {
    "position": Quantity("position", "m", ("x", "y", "z"), 1.0),
    "velocity": Quantity("velocity", "m/s", ("x", "y", "z"), 1.0),
    "attitude": Quantity("attitude", "deg", ("roll", "pitch", "yaw"), math.degrees(1.0)),
    "thrust": Quantity("thrust", "fraction of max", ("collective",), 1.0),
}


def _column(samples, axis: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.fromiter((s[0] for s in samples), float, len(samples))
    v = np.fromiter((np.ravel(s[1])[axis] for s in samples), float, len(samples))
    return t, v


def tracking_window(series: dict, quantity: str, axis: int, span_s: float):
    """(t, estimate, setpoint) over the last `span_s` seconds of vehicle time, with t relative to the newest
    sample (<= 0), or None when there is no estimate to draw. The setpoint is interpolated onto the estimate's
    times; samples without a setpoint within MAX_GAP_S are left out (uPlot cannot scale NaN), and when no
    sample has one (a vehicle on the ground) the setpoint is None and the estimate is drawn alone. Angles are
    unwrapped so that a yaw crossing +-180 deg draws as one curve."""
    q = QUANTITIES[quantity]
    estimate, setpoint = list(series[quantity]), list(series[f"{quantity}_sp"])
    if len(estimate) < 2:
        return None
    t, y = _column(estimate, axis)
    keep = t >= t[-1] - span_s
    t, y = t[keep], y[keep]
    if quantity == "attitude":
        y = np.unwrap(y)
    if len(setpoint) < 2:
        return t - t[-1], y * q.scale, None
    ts, ys = _column(setpoint, axis)
    if quantity == "attitude":
        ys = np.unwrap(ys)
    nearest = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
    gap = np.minimum(np.abs(t - ts[nearest - 1]), np.abs(ts[nearest] - t))
    present = (gap <= MAX_GAP_S) & (t >= ts[0] - MAX_GAP_S) & (t <= ts[-1] + MAX_GAP_S)
    if present.sum() < 2:
        return t - t[-1], y * q.scale, None
    t, y = t[present], y[present]
    sp = np.interp(t, ts, ys)
    if quantity == "attitude":  # estimate and setpoint unwrapped independently: put them on the same turn
        sp += 2 * math.pi * np.round((y - sp) / (2 * math.pi))
    return t - t[-1], y * q.scale, sp * q.scale
